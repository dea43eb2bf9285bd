"""Running sweeps through the command line: durable against kills, resumable, refused where
they must be, equal to ``uavqirl train`` run by run (docs/sweep.md).

The sweep here is small (2 algorithms x 2 settings x 2 formulations x 3 seeds = 24 runs of a
few thousand episodes, about a second of learning in all), so that a sweep can be killed at
several moments while it runs and the whole file stays well under a minute.
"""

from __future__ import annotations

import dataclasses
import json
import os
import random
import shutil
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.sweep_processes import (
    TIMEOUT_S,
    UAVQIRL,
    finish,
    run_ids,
    start,
    wait_for_runs,
)
from uavqirl.experiments.runs import (
    CONVERGENCE_KEYS,
    RunSpec,
    comparable,
    execute,
    execute_batch,
    resolve_params,
)
from uavqirl.experiments.storage.store import (
    DamagedShardWarning,
    ResultsDir,
    StaleGenerationError,
    count_finished,
    decode_shard,
    encode_shard,
    finished_runs,
    is_complete_shard,
    read_json,
    write_run_shard,
)
from uavqirl.experiments.sweeps.sweep import (
    RESULT_KEYS,
    SERIES_KEYS,
    load_sweep,
    run_specs,
    sweep_spec_info,
)
from uavqirl.model.planners.planning import plan
from uavqirl.model.scenarios.scenario import Scenario
from uavqirl.model.uav.mdp import build_model, evaluate_trajectory, greedy_rollout

EPISODES = 5000
SWEEP = f"""\
[sweep]
episodes = {EPISODES}
seeds = 3
formulations = ["paper", "arrive"]
scenarios = ["paper-env1"]

[[sweep.algorithm]]
name = "qirl"
grid = {{k = [0.01, 0.1]}}

[[sweep.algorithm]]
name = "qlearning-egreedy"
grid = {{epsilon_final = [0.01, 0.05]}}
"""
TOTAL = 24


# ---------------------------------------------------------------------------------------------
# Helpers
# ---------------------------------------------------------------------------------------------
def cli(*args: str | Path) -> subprocess.CompletedProcess[str]:
    """Run ``uavqirl ARGS`` to the end."""
    return subprocess.run([*UAVQIRL, *map(str, args)], capture_output=True, text=True,
                          timeout=TIMEOUT_S, check=False)


def sweep_args(file: Path, out: Path, *extra: str) -> list[str | Path]:
    return ["sweep", file, "--out", out, "--workers", "2", *extra]


def temporaries(out: Path) -> list[Path]:
    return [p for folder in (out, out / "runs", out / "policies") if folder.is_dir()
            for p in folder.iterdir() if p.name.startswith(".") and p.name.endswith(".tmp")]


def results_json(out: Path) -> list[dict[str, Any]]:
    done = cli("results", out, "--json")
    assert done.returncode == 0, done.stderr
    rows = json.loads(done.stdout)
    assert isinstance(rows, list)
    return rows


@dataclass
class Reference:
    """The sweep file and an uninterrupted sweep of it."""

    file: Path
    out: Path
    rc: int
    stdout: str
    stderr: str
    rows: list[dict[str, Any]]
    records: dict[str, dict[str, Any]]


@pytest.fixture(scope="module")
def ref(tmp_path_factory: pytest.TempPathFactory) -> Reference:
    root = tmp_path_factory.mktemp("sweep-run")
    file = root / "small.toml"
    file.write_text(SWEEP, encoding="utf-8")
    out = root / "reference"
    done = cli(*sweep_args(file, out))
    return Reference(file, out, done.returncode, done.stdout, done.stderr, results_json(out),
                     finished_runs(out))


# ---------------------------------------------------------------------------------------------
# An uninterrupted sweep, its summary, progress and results
# ---------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_sweep_summary_progress_and_results_json(ref: Reference) -> None:
    assert ref.rc == 0, ref.stderr
    assert ref.stdout.startswith(f"{TOTAL} runs: {TOTAL} run now, 0 already done; ")
    assert "on 2 local workers" in ref.stdout
    assert f"uavqirl results {ref.out}" in ref.stdout
    # the progress bar, on stderr: runs done of all, elapsed time and ETA
    assert f"runs: {TOTAL}/{TOTAL}" in ref.stderr
    assert "ETA" in ref.stderr
    assert "elapsed" in ref.stderr
    assert "Traceback" not in ref.stderr
    state = read_json(ref.out / "state.json")
    assert state["generation"] == 1
    assert state["finished"] is True

    specs = {s.run_id: s for s in load_sweep(ref.file).runs()}
    rows = ref.rows
    assert len(rows) == TOTAL
    assert {r["run_id"] for r in rows} == set(specs)
    types: dict[str, Any] = {
        "run_id": str, "algorithm": str, "scenario": str, "scenario_path": type(None),
        "formulation": str, "seed": int, "hyperparameters": dict, "final_return": float,
        "optimum_return": float, "quality": float, "reached_destination": bool}
    optimum = {f: plan(Scenario.load("paper-env1"), "return", f).value
               for f in ("paper", "arrive")}
    for r in rows:
        assert list(r) == list(RESULT_KEYS)  # exactly the keys
        for key, kind in types.items():
            assert type(r[key]) is kind, (key, r[key])
        spec = specs[r["run_id"]]
        assert (r["algorithm"], r["scenario"], r["formulation"], r["seed"]) == (
            spec.algorithm, "paper-env1", spec.formulation, spec.seed)
        assert r["hyperparameters"] == dict(resolve_params(r["algorithm"],
                                                           r["hyperparameters"]))
        assert set(r["hyperparameters"]) >= {"alpha", "gamma"}  # defaults included
        assert 0.0 <= r["quality"] <= 1.0
        e2t = r["episodes_to_threshold"]
        assert e2t is None or (type(e2t) is int and e2t % 50 == 0 and 0 < e2t <= EPISODES)
        assert r["greedy_esutr"] is None or type(r["greedy_esutr"]) is float
        if not r["reached_destination"]:
            assert r["greedy_esutr"] is None  # ESUTR is defined for an arriving path only
        assert r["optimum_return"] == optimum[r["formulation"]]
    # sorted by scenario, formulation, algorithm, hyperparameters and seed
    order = [(r["scenario"], r["formulation"], r["algorithm"],
            json.dumps(r["hyperparameters"], sort_keys=True), r["seed"]) for r in rows]
    assert order == sorted(order)
    # the plain listing names every run
    listing = cli("results", ref.out)
    assert listing.returncode == 0
    assert listing.stdout.rstrip().endswith(f"{TOTAL} finished runs")


@pytest.mark.slow
def test_resuming_a_finished_sweep_runs_nothing(ref: Reference, tmp_path: Path) -> None:
    out = tmp_path / "finished"
    shutil.copytree(ref.out, out)
    done = cli(*sweep_args(ref.file, out, "--resume"))
    assert done.returncode == 0, done.stderr
    assert done.stdout == (f"{TOTAL} runs: 0 run now, {TOTAL} already done (nothing left to "
                           f"run)\nresults: uavqirl results {out}\n")
    assert results_json(out) == ref.rows


@pytest.mark.slow
def test_results_with_series_add_the_curves_checkpoints_and_trajectory(ref: Reference) -> None:
    done = cli("results", ref.out, "--json", "--series")
    assert done.returncode == 0, done.stderr
    rows = json.loads(done.stdout)
    # one JSON style with or without the series: indented by one space, as --json is
    plain = cli("results", ref.out, "--json").stdout
    for text in (plain, done.stdout):
        assert text == json.dumps(json.loads(text), indent=1) + "\n"
    assert done.stdout.count("\n") > len(rows) * EPISODES  # each curve's entries on lines
    assert [{k: v for k, v in r.items() if k in RESULT_KEYS} for r in rows] == ref.rows
    for r in rows:
        assert list(r) == [*RESULT_KEYS, *SERIES_KEYS]
        rec = ref.records[r["run_id"]]
        assert (r["checkpoints"], r["curves"], r["trajectory"]) == (
            rec["checkpoints"], rec["curves"], rec["trajectory"])
        assert [len(r["curves"][k]) for k in ("return", "length", "reached")] == [EPISODES] * 3
        assert r["checkpoints"][-1]["quality"] == r["quality"]
    refused = cli("results", ref.out, "--series")
    assert (refused.returncode, refused.stdout) == (2, "")
    assert refused.stderr == ("uavqirl: error: --series: only with --json (the curves do not "
                              "fit a table)\n")


def test_run_files_agree_with_an_independent_evaluation(ref: Reference) -> None:
    scenario = Scenario.load("paper-env1")
    models = {f: build_model(scenario, f) for f in ("paper", "arrive")}
    for r in ref.records.values():
        # the greedy trajectory, flown again by the Python model: the same figures
        ev = evaluate_trajectory(models[r["formulation"]], [tuple(c) for c in r["trajectory"]])
        assert (ev.total_return, ev.esutr, ev.reached_destination) == (
            r["final_return"], r["greedy_esutr"], r["reached_destination"])
        assert len(r["curves"]["return"]) == len(r["curves"]["length"]) == EPISODES
        assert r["steps_total"] == sum(r["curves"]["length"])
        assert [c["episode"] for c in r["checkpoints"]] == list(range(50, EPISODES + 1, 50))
        assert r["quality"] == r["checkpoints"][-1]["quality"]
        assert r["final_return"] == r["checkpoints"][-1]["greedy_return"]
        assert r["generation"] == 1
        assert r["kernel_s"] > 0
        assert r["wall_s"] >= r["kernel_s"]


@pytest.mark.slow
def test_sweep_seed_is_train_seed(ref: Reference) -> None:
    rec = next(r for r in ref.records.values() if r["algorithm"] == "qirl"
               and r["formulation"] == "arrive" and r["seed"] == 2
               and r["hyperparameters"]["k"] == 0.1)
    done = cli("train", "paper-env1", "--algorithm", "qirl", "--episodes", str(EPISODES),
               "--seed", "2", "--param", "k=0.1", "--formulation", "arrive", "--json")
    assert done.returncode == 0, done.stderr
    trained = json.loads(done.stdout)
    assert trained["hyperparameters"] == rec["hyperparameters"]
    assert trained["greedy"]["return"] == rec["final_return"]
    assert trained["greedy"]["trajectory"] == rec["trajectory"]
    assert trained["greedy"]["esutr"] == rec["greedy_esutr"]
    assert trained["episode_returns"] == rec["curves"]["return"]
    assert trained["episode_lengths"] == rec["curves"]["length"]
    assert trained["checkpoints"] == rec["checkpoints"]


@pytest.mark.slow
@pytest.mark.parametrize("workers", [1, 3])
def test_the_worker_count_changes_nothing(workers: int, ref: Reference, tmp_path: Path) -> None:
    """The reference ran on 2 workers; 1 and 3 (so other batches) give the same runs."""
    sweep = load_sweep(ref.file)
    summary = run_specs(sweep.runs(), tmp_path / "out", sweep_spec_info(sweep),
                        workers=workers, progress=False)
    assert (summary.workers, summary.ran) == (workers, TOTAL)
    records = finished_runs(tmp_path / "out")
    assert {k: comparable(v) for k, v in records.items()} == {
        k: comparable(v) for k, v in ref.records.items()}


# ---------------------------------------------------------------------------------------------
# Kills, Ctrl-C, refusals
# ---------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_killed_at_random_moments_then_resumed_equals_uninterrupted(
        ref: Reference, tmp_path: Path) -> None:
    rng = random.Random(20260101)
    out = tmp_path / "killed"
    kills = 3
    seen: set[str] = set()
    generation_of: dict[str, int] = {}
    for i in range(kills):
        proc = start(*sweep_args(ref.file, out, *(["--resume"] if i else [])))
        # a random moment after at least one more run finished, and well before all did
        room = (TOTAL - 6 - len(seen)) // (kills - i)
        target = len(seen) + rng.randint(1, max(1, room))
        wait_for_runs(proc, out, target)
        os.killpg(proc.pid, signal.SIGKILL)  # the sweep and its workers, at once
        rc, _, _ = finish(proc)
        assert rc == -signal.SIGKILL
        now = run_ids(out)
        assert seen < now  # killed after some runs,
        assert len(now) < TOTAL  # before all
        for run_id in now - seen:  # written by this sweep, under its own generation
            generation_of[run_id] = i + 1
        seen = now
    proc = start(*sweep_args(ref.file, out, "--resume"))
    rc, stdout, stderr = finish(proc)
    assert rc == 0, stderr
    assert stdout.startswith(f"{TOTAL} runs: {TOTAL - len(seen)} run now, {len(seen)} "
                             "already done")
    state = read_json(out / "state.json")
    assert state["generation"] == kills + 1  # +1 per takeover
    assert state["finished"] is True
    records = finished_runs(out)
    for run_id, rec in records.items():
        assert rec["generation"] == generation_of.get(run_id, kills + 1)
    assert temporaries(out) == []
    # nothing lost, nothing duplicated, and the same numbers as the uninterrupted sweep
    rows = results_json(out)
    assert [r["run_id"] for r in rows] == [r["run_id"] for r in ref.rows]
    assert rows == ref.rows
    assert {k: comparable(v) for k, v in records.items()} == {
        k: comparable(v) for k, v in ref.records.items()}


@pytest.mark.slow
def test_ctrl_c_stops_cleanly_a_live_sweep_is_refused_and_resume_finishes(
        ref: Reference, tmp_path: Path) -> None:
    out = tmp_path / "interrupted"
    proc = start(*sweep_args(ref.file, out))
    try:
        assert wait_for_runs(proc, out, 1) < TOTAL
        os.killpg(proc.pid, signal.SIGSTOP)  # hold the live sweep where it is
        second = cli(*sweep_args(ref.file, out, "--resume"))
        os.killpg(proc.pid, signal.SIGCONT)
    except BaseException:
        os.killpg(proc.pid, signal.SIGKILL)
        raise
    assert second.returncode == 2
    assert second.stdout == ""
    assert second.stderr.count("\n") == 1
    assert (f"uavqirl: error: {out}: in use by a live sweep (pid {proc.pid} on "
            f"{socket.gethostname()}, started ") in second.stderr
    assert "wait for it to finish or choose another --out" in second.stderr

    os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C in a terminal reaches the whole group
    rc, stdout, stderr = finish(proc)
    assert rc == 130
    assert stdout == ""
    assert stderr.rstrip("\n").splitlines()[-1] == "uavqirl: interrupted"
    assert "Traceback" not in stderr
    assert "Error" not in stderr
    assert len(run_ids(out)) < TOTAL
    assert read_json(out / "state.json")["finished"] is False

    refused = cli(*sweep_args(ref.file, out))  # an interrupted sweep needs --resume
    assert refused.returncode == 2
    assert "holds an interrupted sweep of this file; use --resume" in refused.stderr
    resumed = cli(*sweep_args(ref.file, out, "--resume"))
    assert resumed.returncode == 0, resumed.stderr
    assert read_json(out / "state.json") | {"owner": None} == {
        "generation": 2, "finished": True, "owner": None}
    assert results_json(out) == ref.rows
    assert temporaries(out) == []


@pytest.mark.slow
def test_a_ctrl_c_as_a_sweep_finishes_is_no_failure(ref: Reference, tmp_path: Path) -> None:
    """Ctrl-C just after the results are complete: the sweep exits 0 with its summary (or,
    caught while writing it, 130 with one line), never killed by the signal mid-exit."""
    out = tmp_path / "late"
    proc = start(*sweep_args(ref.file, out))
    try:
        deadline = time.monotonic() + TIMEOUT_S
        while not ((out / "state.json").is_file() and read_json(out / "state.json")["finished"]):
            assert proc.poll() is None
            assert time.monotonic() < deadline
            time.sleep(0.002)
        os.killpg(proc.pid, signal.SIGINT)
    except BaseException:
        os.killpg(proc.pid, signal.SIGKILL)
        raise
    rc, stdout, stderr = finish(proc)
    assert rc in (0, 130)
    assert "Traceback" not in stderr
    if rc == 0:
        assert stdout.startswith(f"{TOTAL} runs: {TOTAL} run now, 0 already done; ")
    else:
        assert stderr.rstrip("\n").splitlines()[-1] == "uavqirl: interrupted"
    assert results_json(out) == ref.rows


@pytest.mark.slow
def test_workers_die_with_a_killed_sweep(ref: Reference, tmp_path: Path) -> None:
    out = tmp_path / "orphans"
    proc = start(*sweep_args(ref.file, out))
    assert wait_for_runs(proc, out, 1) < TOTAL
    os.kill(proc.pid, signal.SIGKILL)  # the sweep alone: its workers must not go on
    finish(proc)  # ... and the whole group is gone
    time.sleep(0.2)
    written = run_ids(out)
    time.sleep(1.0)  # a worker that lived on would finish runs of its batch meanwhile
    assert run_ids(out) == written
    assert len(written) < TOTAL


@pytest.mark.parametrize("slow", ["shutdown", "kill"])
def test_a_stopped_pool_leaves_no_worker_and_prints_nothing_whatever_the_timing(
        slow: str, short_specs: list[RunSpec], tmp_path: Path,
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Ctrl-C in the middle of a local pool, with the stop slowed at either step so that the
    executor's own thread sees the killed workers first (Python 3.11 once printed an
    ``InvalidStateError`` traceback from that thread here)."""
    import multiprocessing.process
    import threading
    from concurrent.futures import ProcessPoolExecutor

    from uavqirl.experiments.sweeps.backends import run_local

    owner = ProcessPoolExecutor if slow == "shutdown" else multiprocessing.process.BaseProcess
    original = getattr(owner, slow)

    def slowly(self: Any, *args: Any, **kwargs: Any) -> Any:
        time.sleep(0.2)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(owner, slow, slowly)
    thread_errors: list[str] = []
    monkeypatch.setattr(threading, "excepthook",
                        lambda a: thread_errors.append(f"{a.thread}: {a.exc_type}"))
    children_before = set(multiprocessing.active_children())

    def interrupt(_: int) -> None:
        raise KeyboardInterrupt

    batches = [[spec] for spec in short_specs] * 3  # more tasks than the pool takes at once
    info = {"kind": "sweep", "fingerprint": "stop", "source": "test"}
    with ResultsDir(tmp_path / "out", info) as store, pytest.raises(KeyboardInterrupt):
        run_local(batches, str(store.directory), store.generation, 2, interrupt)
    assert thread_errors == []
    assert set(multiprocessing.active_children()) <= children_before


def test_a_deferred_ctrl_c_comes_after_the_block_and_in_place_of_its_error() -> None:
    from uavqirl.experiments.sweeps.signals import sigint_deferred

    before = signal.getsignal(signal.SIGINT)
    finished = []

    def interrupted(then_fail: bool) -> None:
        with sigint_deferred():
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)  # the handler has run: the block goes on
            if then_fail:
                raise RuntimeError("a start that failed because of the Ctrl-C")
            finished.append(True)

    with pytest.raises(KeyboardInterrupt):
        interrupted(then_fail=False)
    assert finished == [True]
    with pytest.raises(KeyboardInterrupt):
        interrupted(then_fail=True)
    with pytest.raises(RuntimeError), sigint_deferred():  # no Ctrl-C: the error itself
        raise RuntimeError("a start that failed")
    assert signal.getsignal(signal.SIGINT) is before


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc and fork: Linux")
def test_forked_workers_do_not_hold_the_lock(ref: Reference, tmp_path: Path) -> None:
    out = tmp_path / "forked"
    proc = start(*sweep_args(ref.file, out))
    try:
        assert wait_for_runs(proc, out, 1) < TOTAL
        lock = os.path.realpath(out / "lock")

        def holds_lock(pid: int) -> bool:
            fds = Path(f"/proc/{pid}/fd")
            return any(os.path.realpath(fd) == lock for fd in fds.iterdir())

        children = Path(f"/proc/{proc.pid}/task/{proc.pid}/children").read_text().split()
        workers = [int(c) for c in children]
        assert len(workers) >= 2  # the pool's two workers, forked from the sweep
        assert holds_lock(proc.pid)
        assert not any(holds_lock(w) for w in workers)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        finish(proc)
    resumed = cli(*sweep_args(ref.file, out, "--resume"))  # at once: nobody holds the lock
    assert resumed.returncode == 0, resumed.stderr
    assert results_json(out) == ref.rows


@pytest.mark.slow
def test_a_directory_of_another_sweep_file_is_refused(ref: Reference, tmp_path: Path) -> None:
    other = tmp_path / "other.toml"
    other.write_text(SWEEP.replace("seeds = 3", "seeds = [0, 1, 7]"), encoding="utf-8")
    before = {p.name: p.stat().st_mtime_ns for p in (ref.out / "runs").iterdir()}
    for extra in ([], ["--resume"]):
        done = cli(*sweep_args(other, ref.out, *extra))
        assert done.returncode == 2
        assert done.stdout == ""
        assert done.stderr == (f"uavqirl: error: {ref.out}: holds the results of a different "
                               f"sweep (made by {ref.file}, whose runs differ from {other}'s); "
                               "choose another --out\n")
    assert {p.name: p.stat().st_mtime_ns for p in (ref.out / "runs").iterdir()} == before
    assert read_json(ref.out / "state.json")["generation"] == 1


# ---------------------------------------------------------------------------------------------
# What the workers write (in this process, no pool)
# ---------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def short_specs() -> list[RunSpec]:
    sc = Scenario.load("paper-env1")
    return [RunSpec(a, sc, f, s, 60, resolve_params(a, {}), checkpoint_every=25)
            for a in ("qirl", "qlearning-boltzmann") for f in ("paper", "arrive")
            for s in (0, 1)]


def test_a_batch_writes_exactly_the_records_of_execute(short_specs: list[RunSpec],
                                                       tmp_path: Path) -> None:
    info = {"kind": "sweep", "fingerprint": "short", "source": "test"}
    with ResultsDir(tmp_path / "out", info) as store:
        done = execute_batch(short_specs, str(store.directory), store.generation)
        # a batch of an older generation (an orphaned worker) writes nothing
        assert execute_batch(short_specs[:2], str(store.directory), store.generation - 1) == []
    assert [d[0] for d in done] == [s.run_id for s in short_specs]
    files = finished_runs(tmp_path / "out")
    assert list(files) == sorted(s.run_id for s in short_specs)
    summaries = finished_runs(tmp_path / "out", series=False)  # what `results` reads
    assert summaries == {k: {f: v for f, v in r.items() if f not in ("curves", "trajectory")}
                         for k, r in files.items()}
    assert count_finished(tmp_path / "out") == len(short_specs)
    for spec in short_specs:
        rec = execute(spec)
        assert comparable(files[spec.run_id]) == comparable(rec)
        assert json.loads(json.dumps(rec)) == rec  # plain JSON values, as a shard gives back
        assert files[spec.run_id]["generation"] == 1
    shards = list((tmp_path / "out" / "runs").iterdir())
    assert shards
    assert all(is_complete_shard(p) for p in shards)


def test_a_shard_gives_back_what_was_written() -> None:
    records: list[dict[str, Any]] = [
        {"run_id": "a", "x": 1.5, "curves": {"return": np.array([1.0, -2.5]),
                                             "length": np.array([3, 4]),
                                             "reached": np.array([True, False])},
         "trajectory": np.array([[0, 9], [1, 9]])},
        {"run_id": "b", "nested": {"k": [None, "é"]}, "trajectory": None,
         "curves": {"return": [0.25], "length": [7], "reached": [True]}},
        {"run_id": "c", "curves": {"return": [], "length": [], "reached": []},
         "trajectory": [[2, 3]]},
        {"run_id": "d"},  # neither curves nor a trajectory: none come back
    ]
    back = decode_shard(encode_shard(records))
    numpy_values = decode_shard(encode_shard([{"run_id": "e", "x": np.float64(2.5),
                                                 "flag": np.bool_(True), "n": np.int64(3),
                                                 "nested": {1: [np.float32(0.5)]}}]))
    assert numpy_values == [{"run_id": "e", "x": 2.5, "flag": True, "n": 3,
                             "nested": {"1": [0.5]}}]  # as json.dumps would have them
    mixed = [{"run_id": "f", "v": 1.5, "w": 2, "o": None}, {"run_id": "g", "v": 2, "w": 3,
                                                            "o": 0.5}]
    assert decode_shard(encode_shard(mixed)) == mixed  # an int among floats stays an int
    assert back == [
        {"run_id": "a", "x": 1.5, "curves": {"return": [1.0, -2.5], "length": [3, 4],
                                             "reached": [True, False]},
         "trajectory": [[0, 9], [1, 9]]},
        {"run_id": "b", "nested": {"k": [None, "é"]}, "trajectory": None,
         "curves": {"return": [0.25], "length": [7], "reached": [True]}},
        {"run_id": "c", "curves": {"return": [], "length": [], "reached": []},
         "trajectory": [[2, 3]]},
        {"run_id": "d"},
    ]
    assert [type(v) for v in back[0]["curves"]["reached"] + back[0]["curves"]["length"]] == [
        bool, bool, int, int]
    with pytest.raises(ValueError, match="not JSON compliant"):
        encode_shard([{"run_id": "n", "x": float("nan")}])


def test_a_shard_damaged_by_a_power_loss_is_removed_on_open(tmp_path: Path) -> None:
    # Shards are not synced one by one: after a power loss one may come back empty or cut
    # short. The next opening removes it, so that its runs are done again; whole ones stay.
    info = {"kind": "sweep", "fingerprint": "f", "source": "test"}
    with ResultsDir(tmp_path, info) as store:
        whole = write_run_shard(tmp_path, store.generation, [{"run_id": "whole", "x": 1}])
        cut = write_run_shard(tmp_path, store.generation,
                              [{"run_id": "cut", "curves": {"return": [1.0] * 100}}])
        empty = write_run_shard(tmp_path, store.generation, [{"run_id": "empty", "x": 2}])
        with pytest.raises(StaleGenerationError):
            write_run_shard(tmp_path, store.generation + 1, [{"run_id": "late"}])
    assert whole
    assert cut
    assert empty
    data = cut.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    empty.write_bytes(b"")
    assert [is_complete_shard(p) for p in (whole, cut, empty)] == [True, False, False]
    assert not is_complete_shard(tmp_path / "runs" / "absent.npz")
    # A single-run JSON file (the per-run format before shards) is no run: not read, left as is.
    (tmp_path / "runs" / "legacy.json").write_text('{"run_id":"legacy","x":3}\n')
    with ResultsDir(tmp_path, info, resume=True) as store, \
            pytest.warns(DamagedShardWarning, match="damaged shard") as caught:
        assert store.done() == {"whole"}
    assert sorted(str(w.message).split(":")[0] for w in caught) == sorted([str(cut), str(empty)])
    # (the read adds the convergence figures this bare record lacks, null: no inputs)
    assert finished_runs(tmp_path) == {"whole": {"run_id": "whole", "x": 1, "generation": 1,
                                                 **dict.fromkeys(CONVERGENCE_KEYS)}}
    assert finished_runs(tmp_path, series=False) == finished_runs(tmp_path)
    assert count_finished(tmp_path) == 1
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == sorted(
        [whole.name, "legacy.json"])


def test_the_compiled_greedy_rollout_is_the_python_one() -> None:
    # `uavqirl.agents.training` rolls greedy policies out in a compiled loop (checkpoints, the final
    # rollout); `uavqirl.model.uav.mdp.greedy_rollout` is the plain Python definition.
    from uavqirl.agents.training import compiled_greedy_rollout
    from uavqirl.experiments.sweeps.sweep import random_layouts

    rng = np.random.default_rng(5)
    base = Scenario.load("paper-env1")
    scenarios = [base, Scenario.load("paper-env2"), *random_layouts(base, 3, 4, 11)]
    outcomes = set()
    for scenario in scenarios:
        for formulation in ("paper", "arrive"):
            model = build_model(scenario, formulation)
            cells_of = np.arange(model.n_states) % model.n_cells
            homing = -model.distance[model.next_cell[cells_of]].astype(float)  # flies home
            for k in range(40):
                table = rng.integers(0, 3, size=(model.n_states, 4)).astype(float)  # ties
                if k % 4 == 0:
                    table[rng.random(table.shape) < 0.05] = np.nan  # np.argmax: NaN wins
                if k % 2:
                    table = homing + (rng.random(table.shape) < 0.1)  # arrives, mostly
                want = greedy_rollout(model, table)
                got, cells = compiled_greedy_rollout(model, table)
                assert got._replace(trajectory=[scenario.unflat(c) for c in cells]) == want
                outcomes.add((want.reached_destination, want.rebounds > 0))
    assert len(outcomes) >= 3  # arrivals, rebounds and loops were all exercised
    model = build_model(base, "arrive")
    with pytest.raises(ValueError, match="shape"):  # the compiled loop checks no index itself
        compiled_greedy_rollout(model, np.zeros((model.n_cells, 4)))


# ---------------------------------------------------------------------------------------------
# One bad run does not sink its sweep
# ---------------------------------------------------------------------------------------------
def overflowing_scenario() -> Scenario:
    """paper-env1 with a finite boundary reward whose returns overflow (-inf): a run of it
    trains, but its record cannot be stored. The loader refuses it; made past the loader
    (`dataclasses.replace`), it reaches the runner, as a run failing for a reason no check
    foresaw would."""
    return dataclasses.replace(Scenario.load("paper-env1"), name="overflowing", boundary=-1e308)


@pytest.mark.slow
def test_a_failed_run_is_recorded_the_others_kept_and_resume_retries_it(tmp_path: Path) -> None:
    from uavqirl.experiments.runs import failed_runs
    from uavqirl.experiments.sweeps.runner import RunsFailedError

    good, bad = Scenario.load("paper-env1"), overflowing_scenario()
    specs = [RunSpec("qirl", sc, "paper", s, 40, resolve_params("qirl", {}))
             for sc in (good, bad) for s in (0, 1)]
    info = {"kind": "sweep", "fingerprint": "bad-run", "source": "test"}
    out = tmp_path / "out"
    with pytest.raises(RunsFailedError) as caught:
        run_specs(specs, out, info, workers=2, progress=False)
    message = str(caught.value)
    assert "\n" not in message
    assert "2 of 4 runs failed" in message
    assert f"uavqirl results {out} --failed" in message
    # the good runs are kept, whole, as an uninterrupted run gives them
    kept = finished_runs(out)
    assert sorted(kept) == sorted(s.run_id for s in specs[:2])
    for spec in specs[:2]:
        assert comparable(kept[spec.run_id]) == comparable(execute(spec))
    failed = failed_runs(out)
    assert sorted(failed) == sorted(s.run_id for s in specs[2:])
    for spec in specs[2:]:
        record = failed[spec.run_id]
        assert record["scenario"] == "overflowing"
        assert record["seed"] == spec.seed
        assert record["generation"] == 1
        assert record["error"]  # what went wrong, in one line
        assert "\n" not in record["error"]
    # `results` lists the finished runs; the failed ones apart, with --failed
    assert sorted(r["run_id"] for r in results_json(out)) == sorted(kept)
    table = cli("results", out)
    assert table.returncode == 0, table.stderr
    assert f"2 failed runs, not listed above (why: uavqirl results {out} --failed" in table.stdout
    listed = cli("results", out, "--failed", "--json")
    assert listed.returncode == 0, listed.stderr
    assert sorted(r["run_id"] for r in json.loads(listed.stdout)) == sorted(failed)
    # --resume runs the failed runs again (and only them)
    with pytest.raises(RunsFailedError):
        run_specs(specs, out, info, workers=1, resume=True, progress=False)
    assert {r["generation"] for r in failed_runs(out).values()} == {2}
    assert {r["generation"] for r in finished_runs(out).values()} == {1}


def test_a_shard_that_refuses_one_record_keeps_the_others(short_specs: list[RunSpec],
                                                         tmp_path: Path,
                                                         monkeypatch: pytest.MonkeyPatch
                                                         ) -> None:
    """A record the shard format refuses, in a batch written as one shard, fails alone."""
    from uavqirl.experiments import runs
    from uavqirl.experiments.runs import failed_runs

    monkeypatch.setattr(runs, "SHARD_EVERY_S", 1e9)  # the whole batch in one shard
    real = getattr(runs, "_execute")  # noqa: B009 - the one function a batch calls per run

    def poisoned(spec: RunSpec, *args: Any) -> dict[str, Any]:
        record = real(spec, *args)
        if spec is short_specs[1]:
            record["final_return"] = float("inf")
        return record

    monkeypatch.setattr(runs, "_execute", poisoned)
    info = {"kind": "sweep", "fingerprint": "poisoned", "source": "test"}
    with ResultsDir(tmp_path / "out", info) as store:
        done = execute_batch(short_specs, str(store.directory), store.generation)
    ids = [s.run_id for s in short_specs]
    assert [d[0] for d in done] == ids[:1] + ids[2:]
    assert sorted(finished_runs(tmp_path / "out")) == sorted(ids[:1] + ids[2:])
    assert list(failed_runs(tmp_path / "out")) == [ids[1]]


def test_reproduce_force_refuses_a_sweeps_directory(ref: Reference, tmp_path: Path) -> None:
    """--force replaces a reproduction's folder only: a sweep's runs are never deleted."""
    from tests.cli_errors import assert_one_error_line

    out = tmp_path / "sweep-out"
    shutil.copytree(ref.out, out)
    before = sorted(p.name for p in (out / "runs").iterdir())
    done = cli("reproduce", "--quick", "--force", "--out", out, "--seeds", "1", "--episodes",
               "5", "--no-progress")
    assert_one_error_line(done.returncode, done.stdout, done.stderr, str(out),
                          "holds the results of a sweep, not a reproduction",
                          "--force replaces only a reproduction's folder")
    assert sorted(p.name for p in (out / "runs").iterdir()) == before
    assert finished_runs(out).keys() == ref.records.keys()


@pytest.mark.slow
def test_workers_are_capped_at_the_runs_and_a_count_above_the_cores_warns(
        ref: Reference, tmp_path: Path) -> None:
    file = tmp_path / "three.toml"
    file.write_text('[sweep]\nepisodes = 20\nseeds = 3\nscenarios = ["paper-env1"]\n'
                    '[[sweep.algorithm]]\nname = "qirl"\n', encoding="utf-8")
    many = os.cpu_count() or 1
    many = max(500, 4 * many)
    done = cli("sweep", file, "--out", tmp_path / "out", "--workers", str(many), "--no-progress")
    assert done.returncode == 0, done.stderr
    assert "on 3 local workers" in done.stdout
    lines = done.stderr.splitlines()
    assert len(lines) == 1, done.stderr
    assert lines[0].startswith(f"warning: WorkersWarning: --workers {many} is above the ")
    # in Python: the summary says how many ran
    sweep = load_sweep(file)
    summary = run_specs(sweep.runs(), tmp_path / "py", sweep_spec_info(sweep), workers=many,
                        progress=False)
    assert summary.workers == 3


@pytest.mark.slow
def test_a_ray_address_with_nothing_behind_it_gives_up_after_the_set_wait(
        ref: Reference, tmp_path: Path) -> None:
    pytest.importorskip("ray")
    from tests.cli_errors import assert_one_error_line

    with socket.socket() as probe:  # a port with nothing listening
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    out = tmp_path / "out"
    start_s = time.monotonic()
    done = subprocess.run(
        [*UAVQIRL, "sweep", str(ref.file), "--out", str(out), "--backend", "ray", "--address",
         f"127.0.0.1:{port}", "--no-progress"], capture_output=True, text=True,
        timeout=TIMEOUT_S, check=False,
        env={**os.environ, "UAVQIRL_RAY_CONNECT_TIMEOUT_S": "1.5"})
    elapsed = time.monotonic() - start_s
    assert_one_error_line(done.returncode, done.stdout, done.stderr,
                          f"--address 127.0.0.1:{port}: no Ray cluster answers there",
                          "after 1.5 s", "UAVQIRL_RAY_CONNECT_TIMEOUT_S")
    assert elapsed < TIMEOUT_S
    assert not out.exists()  # nothing half-made


def test_the_ray_wait_is_a_positive_number_of_seconds(monkeypatch: pytest.MonkeyPatch) -> None:
    from uavqirl.experiments.sweeps.backends import RAY_CONNECT_TIMEOUT_S, ray_connect_timeout

    monkeypatch.delenv("UAVQIRL_RAY_CONNECT_TIMEOUT_S", raising=False)
    assert ray_connect_timeout() == RAY_CONNECT_TIMEOUT_S == 10.0
    monkeypatch.setenv("UAVQIRL_RAY_CONNECT_TIMEOUT_S", "2.5")
    assert ray_connect_timeout() == 2.5
    for bad in ("nan", "0", "-1", "inf", "soon"):
        monkeypatch.setenv("UAVQIRL_RAY_CONNECT_TIMEOUT_S", bad)
        with pytest.raises(ValueError, match="must be a number of seconds > 0"):
            ray_connect_timeout()


def test_resume_after_a_map_png_changed_names_the_scenario_and_its_map(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from tests.cli_errors import assert_one_error_line
    from uavqirl.cli import app as cli
    from uavqirl.model.world import maps

    def draw(buildings: list[list[int]]) -> None:
        png.write_bytes(maps.png_bytes(maps.CityMap.from_cells((4, 4), buildings)))

    png = tmp_path / "city.png"
    draw([[1, 1]])
    scenario = tmp_path / "city.toml"
    scenario.write_text(
        'name = "city4"\n[area]\nx_m = [0, 80]\ny_m = [0, 80]\ncells = [4, 4]\n'
        "[uav]\naltitude_m = 100\nspeed_mps = 10\nslot_s = 2\nmax_flight_s = 24\n"
        "start_m = [10, 70]\ndestination_m = [70, 10]\n"
        "[channel]\ncarrier_hz = 2e9\nbandwidth_hz = 10e6\n"
        "[[users]]\nposition_m = [30, 30]\npower_w = 1.0\nnoise_w = 1.0\n"
        'bandwidth_hz = 2e6\n[map]\nimage = "city.png"\n', encoding="utf-8")
    assert Scenario.load(scenario).city_map is not None
    sweep = tmp_path / "sw.toml"
    sweep.write_text('[sweep]\nepisodes = 3\nseeds = 1\nscenarios = ["city.toml"]\n'
                     '[[sweep.algorithm]]\nname = "qirl"\n', encoding="utf-8")
    out = tmp_path / "out"
    argv = ["sweep", str(sweep), "--out", str(out), "--workers", "1", "--no-progress"]
    assert cli.main(argv) == 0
    capsys.readouterr()
    draw([[2, 2]])  # the same file name, other contents
    code = cli.main([*argv, "--resume"])
    stdout, err = capsys.readouterr()
    assert_one_error_line(code, stdout, err, str(out), "scenario city4", str(scenario),
                          f"its map file {png}", "contents changed", "since the sweep")
    assert "whose runs differ from" not in err
