"""Commands run as real processes for the sweep tests (test_sweep_run.py, test_ray.py): start
one in a process group of its own, wait for its first finished runs, and finish it, checking
that no process of its group (no orphaned worker) outlives it."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

from uavqirl.experiments.storage.store import finished_ids

TIMEOUT_S = 180  # per command: generous, for a loaded CI machine

_SCRIPT = Path(sys.executable).with_name("uavqirl")
UAVQIRL = [str(_SCRIPT)] if _SCRIPT.is_file() else [sys.executable, "-m", "uavqirl"]


def start(*args: str | Path) -> subprocess.Popen[str]:
    """Start ``uavqirl ARGS`` in a session (and process group) of its own."""
    return subprocess.Popen([*UAVQIRL, *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def run_ids(out: Path) -> set[str]:
    """The finished runs present (in the shards; temporary files excluded)."""
    return finished_ids(out) if (out / "runs").is_dir() else set()


def wait_for_runs(proc: subprocess.Popen[str], out: Path, at_least: int,
                  timeout_s: float = TIMEOUT_S) -> int:
    """Poll until ``out`` holds ``at_least`` run files (or the process ends); their count."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        n = len(run_ids(out))
        if n >= at_least or proc.poll() is not None:
            return n
        time.sleep(0.005)
    raise AssertionError(f"{out}: {at_least} run files did not appear")


def finish(proc: subprocess.Popen[str], timeout_s: float = TIMEOUT_S) -> tuple[int, str, str]:
    """Wait for a started command; then no process of its group may be left (no orphaned
    worker outlives the sweep)."""
    out, err = proc.communicate(timeout=timeout_s)
    deadline = time.monotonic() + 10
    while True:
        try:
            os.killpg(proc.pid, 0)
        except ProcessLookupError:
            break
        assert time.monotonic() < deadline, "processes of the sweep outlived it"
        time.sleep(0.02)
    return proc.returncode, out, err
