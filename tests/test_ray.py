"""The Ray backend (``--backend ray``): the same sweep gives the local pool's results, bitwise.

Ray is an optional extra (``pip install "uavqirl[ray]"``); these tests need it and start a
local Ray of 2 CPUs themselves (no outside service, no dashboard, no usage statistics), with its
session files in a temporary folder of their own.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

ray = pytest.importorskip("ray", reason='Ray is an optional extra: pip install "uavqirl[ray]"')

from tests.sweep_processes import UAVQIRL, finish, start, wait_for_runs  # noqa: E402
from uavqirl.experiments.runs import comparable  # noqa: E402
from uavqirl.experiments.storage.store import finished_runs  # noqa: E402
from uavqirl.experiments.sweeps.backends import RAY_INIT_OPTIONS  # noqa: E402
from uavqirl.experiments.sweeps.sweep import load_sweep, results, run_specs, sweep_spec_info  # noqa: E402

pytestmark = pytest.mark.slow  # a Ray cluster per test: `make test-fast` leaves them out

SWEEP = """\
[sweep]
episodes = 1500
seeds = 3
formulations = ["paper", "arrive"]
scenarios = ["paper-env1", {random = 1, users = 4, seed = 3}]

[[sweep.algorithm]]
name = "qirl"
grid = {k = [0.01, 0.1]}

[[sweep.algorithm]]
name = "qlearning-boltzmann"
"""
TOTAL = 2 * 2 * 3 * 3  # scenarios x formulations x settings x seeds
TIMEOUT_S = 300



@pytest.fixture(scope="module")
def ray_tmp() -> Iterator[Path]:
    """A short private folder for Ray's session files (its socket paths must stay short), and
    the environment that keeps Ray local and quiet (inherited by the command-line test)."""
    folder = Path(tempfile.mkdtemp(prefix="uq-ray-", dir="/tmp"))
    saved = {k: os.environ.get(k) for k in ("RAY_USAGE_STATS_ENABLED", "RAY_TMPDIR")}
    os.environ["RAY_USAGE_STATS_ENABLED"] = "0"
    os.environ["RAY_TMPDIR"] = str(folder)
    try:
        yield folder
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        shutil.rmtree(folder, ignore_errors=True)


def local_reference(root: Path, text: str, total: int) -> dict[str, Any]:
    """Write the sweep file ``text`` into ``root`` and run it on the local process pool with 2
    workers (into ``root/local``): the reference the other backend must give."""
    file = root / "sweep.toml"
    file.write_text(text, encoding="utf-8")
    sweep = load_sweep(file)
    specs, info = sweep.runs(), sweep_spec_info(sweep)
    assert len(specs) == total
    summary = run_specs(specs, root / "local", info, backend="local", workers=2, progress=False)
    assert summary.ran == total
    return {"root": root, "file": file, "specs": specs, "info": info,
            "records": finished_runs(root / "local"), "rows": results(root / "local")}


@pytest.fixture(scope="module")
def local(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The sweep, run on the local process pool with 2 workers."""
    return local_reference(tmp_path_factory.mktemp("ray-vs-local"), SWEEP, TOTAL)


def test_ray_gives_the_local_results_bitwise(local: dict[str, Any], ray_tmp: Path) -> None:
    out = local["root"] / "ray"
    ray.init(num_cpus=2, _temp_dir=str(ray_tmp), **RAY_INIT_OPTIONS)
    try:
        assert ray.cluster_resources()["CPU"] == 2
        summary = run_specs(local["specs"], out, local["info"], backend="ray", workers=2,
                            progress=False)
        assert ray.is_initialized()  # a cluster the caller started is left to the caller

        @ray.remote(num_cpus=1)
        def sigint_disposition() -> Any:
            import signal

            return signal.getsignal(signal.SIGINT)

        # the setup hook made the workers deaf to the terminal's Ctrl-C, as local workers are
        assert ray.get(sigint_disposition.remote()) == signal.SIG_IGN
    finally:
        ray.shutdown()
    assert (summary.backend, summary.workers, summary.ran, summary.total) == (
        "ray", 2, TOTAL, TOTAL)
    records = finished_runs(out)
    assert set(records) == set(local["records"])
    for run_id, rec in records.items():
        assert comparable(rec) == comparable(local["records"][run_id]), run_id
    assert results(out) == local["rows"]


def test_sweep_command_with_backend_ray_starts_and_stops_a_local_cluster(
        local: dict[str, Any], ray_tmp: Path) -> None:
    out = local["root"] / "ray-cli"
    done = subprocess.run([*UAVQIRL, "sweep", str(local["file"]), "--out", str(out),
                           "--backend", "ray", "--workers", "2"],
                          capture_output=True, text=True, timeout=TIMEOUT_S, check=False)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith(f"{TOTAL} runs: {TOTAL} run now, 0 already done; ")
    assert "on 2 ray workers" in done.stdout
    assert f"runs: {TOTAL}/{TOTAL}" in done.stderr
    assert "Traceback" not in done.stderr
    # the cluster it started lived under RAY_TMPDIR, and is gone with the sweep
    assert len(list(ray_tmp.glob("ray/session_2*"))) == 1  # RAY_TMPDIR/ray: the CLI's cluster
    deadline = time.monotonic() + 30
    while subprocess.run(["pgrep", "-f", str(ray_tmp)], capture_output=True,
                         check=False).returncode == 0:
        assert time.monotonic() < deadline, "Ray processes outlived the sweep"
        time.sleep(0.2)
    rows = json.loads(subprocess.run([*UAVQIRL, "results", str(out), "--json"],
                                     capture_output=True, text=True, timeout=TIMEOUT_S,
                                     check=True).stdout)
    assert rows == local["rows"]
    records = finished_runs(out)
    assert {k: comparable(v) for k, v in records.items()} == {
        k: comparable(v) for k, v in local["records"].items()}



def test_a_ctrl_c_while_the_sweep_stops_its_ray_cannot_leave_ray_running(
        local: dict[str, Any], ray_tmp: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The runs are done and the sweep stops the Ray it started: a Ctrl-C then is ignored
    (it once cut the stop short, and Ray's processes outlived the sweep)."""
    real_shutdown = ray.shutdown

    def interrupted_shutdown(*args: Any, **kwargs: Any) -> None:
        os.kill(os.getpid(), signal.SIGINT)
        real_shutdown(*args, **kwargs)

    monkeypatch.setattr(ray, "shutdown", interrupted_shutdown)
    out = local["root"] / "ray-ctrl-c-at-the-end"
    try:
        summary = run_specs(local["specs"], out, local["info"], backend="ray", workers=2,
                            progress=False)
    except KeyboardInterrupt:
        pytest.fail("the Ctrl-C cut the stop of Ray short")
    assert summary.ran == TOTAL
    assert not ray.is_initialized()
    assert results(out) == local["rows"]


def test_a_ctrl_c_while_ray_starts_stops_the_sweep_and_its_ray(
        local: dict[str, Any], ray_tmp: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A Ctrl-C during ``ray.init`` (here: at its very end) takes effect once Ray has started:
    the sweep stops, and stops its Ray (an interrupted start once left Ray running)."""
    real_init = ray.init

    def interrupted_init(*args: Any, **kwargs: Any) -> Any:
        started = real_init(*args, **kwargs)
        os.kill(os.getpid(), signal.SIGINT)
        return started

    monkeypatch.setattr(ray, "init", interrupted_init)
    out = local["root"] / "ray-ctrl-c-at-the-start"
    with pytest.raises(KeyboardInterrupt):
        run_specs(local["specs"], out, local["info"], backend="ray", workers=2,
                  progress=False)
    assert not ray.is_initialized()
    assert finished_runs(out, series=False) == {}  # stopped before any task ran


# ---------------------------------------------------------------------------------------------
# Killed on one backend, resumed on the other
# ---------------------------------------------------------------------------------------------
LONG_SWEEP = """\
[sweep]
episodes = 30000
seeds = 3
formulations = ["paper", "arrive"]
scenarios = ["paper-env1"]

[[sweep.algorithm]]
name = "qirl"
grid = {k = [0.01, 0.1]}
"""
LONG_TOTAL = 12


@pytest.fixture(scope="module")
def long_local(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """A sweep of longer runs (a kill can fall in the middle), run uninterrupted locally."""
    return local_reference(tmp_path_factory.mktemp("killed-and-resumed"), LONG_SWEEP,
                           LONG_TOTAL)


def _kill_midway(args: list[str], out: Path) -> None:
    """Start ``uavqirl sweep ARGS`` in a process group of its own; SIGKILL the group once some
    of its runs, not all, are written."""
    proc = start("sweep", *args)
    try:
        wait_for_runs(proc, out, 1, timeout_s=TIMEOUT_S)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        finish(proc, timeout_s=TIMEOUT_S)
    assert 0 < len(finished_runs(out, series=False)) < LONG_TOTAL


@pytest.mark.parametrize(("first", "then"), [("ray", "local"), ("local", "ray")])
def test_killed_on_one_backend_and_resumed_on_the_other(
        first: str, then: str, long_local: dict[str, Any], ray_tmp: Path) -> None:
    out = long_local["root"] / f"{first}-then-{then}"
    common = [str(long_local["file"]), "--out", str(out), "--workers", "2"]
    _kill_midway([*common, "--backend", first], out)
    deadline = time.monotonic() + 30
    while subprocess.run(["pgrep", "-f", str(ray_tmp)], capture_output=True,
                         check=False).returncode == 0:  # a killed sweep's Ray goes with it
        assert time.monotonic() < deadline, "Ray processes outlived the killed sweep"
        time.sleep(0.2)
    done = subprocess.run([*UAVQIRL, "sweep", *common, "--backend", then, "--resume"],
                          capture_output=True, text=True, timeout=TIMEOUT_S, check=False)
    assert done.returncode == 0, done.stderr
    assert results(out) == long_local["rows"]
    records = finished_runs(out)
    assert {k: comparable(v) for k, v in records.items()} == {
        k: comparable(v) for k, v in long_local["records"].items()}
