"""Benchmark of `uavqirl reproduce`: wall time of the command, as a user runs it.

Each case runs the command line (``python -m uavqirl reproduce``) in a subprocess, into a fresh
temporary folder, and times it from start to exit (interpreter start, imports, the worker pool,
the runs, the tables, figures and report):

- warm-up: ``--quick`` once, so that Numba's compilation cache (``__pycache__`` beside the
  package) is filled; not a figure to report, but printed;
- ``--quick`` with a warm cache (target: under 30 s on 2 cores);
- the default run (20 seeds x 2000 episodes) with a warm cache (target: under 2 minutes);
- ``--quick`` with a cold cache: ``NUMBA_CACHE_DIR`` pointing at an empty folder, so that every
  learner's kernels are compiled again, in each worker (the first run after an install).

"learn" is the time until the runs are done and "outputs" the time of the tables, figures and
report (from the command's own status lines on stderr). It prints the figures; it asserts
nothing. Other processes on the machine slow it down: the load average is printed with it.

    .venv/bin/python benchmarks/reproduce.py [--workers N] [--skip-default] [--skip-cold]
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import uavqirl
from uavqirl.experiments.sweeps.backends import default_workers
from uavqirl.studies.reproduce import (
    DEFAULT_EPISODES,
    DEFAULT_SEEDS,
    FORMULATIONS,
    QUICK_EPISODES,
    QUICK_SEEDS,
    SCENARIOS,
    default_algorithms,
)

ALGORITHMS = default_algorithms()


def run_case(label: str, args: list[str], workers: int | None, env: dict[str, str] | None = None
             ) -> dict[str, Any]:
    """Run ``uavqirl reproduce ARGS`` into a fresh folder; its wall time and split."""
    with tempfile.TemporaryDirectory(prefix="uavqirl-bench-") as tmp:
        command = [sys.executable, "-m", "uavqirl", "reproduce", "--out", f"{tmp}/out", *args]
        if workers is not None:
            command += ["--workers", str(workers)]
        start = time.perf_counter()
        proc = subprocess.run(command, capture_output=True, text=True, env=env, check=False)
        wall = time.perf_counter() - start
    outputs = re.findall(r"done in ([0-9.]+) s", proc.stderr)
    out_s = float(outputs[-1]) if outputs else float("nan")
    return {"case": label, "args": " ".join(args), "rc": proc.returncode, "wall_s": wall,
            "outputs_s": out_s, "learn_s": wall - out_s,
            "error": proc.stderr.strip().splitlines()[-1] if proc.returncode else "",
            "load": os.getloadavg()[0]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--workers", type=int, default=None,
                        help="worker processes (default: the command's, every core)")
    parser.add_argument("--skip-default", action="store_true", help="no default-run case")
    parser.add_argument("--skip-cold", action="store_true", help="no cold-cache case")
    opts = parser.parse_args()

    cores = default_workers()
    print(f"uavqirl {uavqirl.__version__}, Python {platform.python_version()}, "
          f"{platform.machine()}, {cores} cores usable, load average "
          + " ".join(f"{v:.2f}" for v in os.getloadavg()))
    grid = (f"{len(ALGORITHMS)} algorithms x {len(SCENARIOS)} scenarios x "
            f"{len(FORMULATIONS)} formulations")
    per_setting = len(ALGORITHMS) * len(SCENARIOS) * len(FORMULATIONS)
    print(f"--quick: {grid} x {QUICK_SEEDS} seeds = {per_setting * QUICK_SEEDS} runs of "
          f"{QUICK_EPISODES} episodes")
    print(f"default: {grid} x {DEFAULT_SEEDS} seeds = {per_setting * DEFAULT_SEEDS} runs of "
          f"{DEFAULT_EPISODES} episodes")
    print(f"workers: {opts.workers or cores}; each case in a fresh folder, via the command line")
    print()

    cases: list[tuple[str, list[str], dict[str, str] | None]] = [
        ("warm-up (fills the cache)", ["--quick"], None),
        ("--quick, warm cache", ["--quick"], None)]
    if not opts.skip_default:
        cases.append(("default, warm cache", [], None))
    if not opts.skip_cold:
        cold = tempfile.mkdtemp(prefix="uavqirl-numba-cold-")
        cases.append(("--quick, cold cache", ["--quick"], {**os.environ,
                                                          "NUMBA_CACHE_DIR": cold}))
    header = f"{'case':<28} {'wall s':>8} {'learn s':>8} {'outputs s':>9} {'load':>5}"
    print(header)
    print("-" * len(header))
    for label, args, env in cases:
        r = run_case(label, args, opts.workers, env)
        status = "" if r["rc"] == 0 else f"  FAILED (exit {r['rc']}): {r['error']}"
        print(f"{label:<28} {r['wall_s']:8.1f} {r['learn_s']:8.1f} {r['outputs_s']:9.1f} "
              f"{r['load']:5.2f}{status}", flush=True)
    if not opts.skip_cold:
        for p in sorted(Path(cold).rglob("*"), reverse=True):
            p.unlink() if p.is_file() else p.rmdir()
        Path(cold).rmdir()


if __name__ == "__main__":
    main()
