"""Sweep throughput: many short runs through the real sweep machinery, on each backend.

    nice .venv/bin/python benchmarks/sweep.py [--runs 10000] [--episodes 200]
        [--scenario paper-env1] [--algorithms qirl,qlearning-egreedy] [--backends local,ray]
        [--workers N] [--out DIR]

Builds a sweep of ``--runs`` runs of ``--episodes`` episodes on one scenario (default: 10,000
runs of 200 episodes of paper-env1, its own formulation), half QiRL and half epsilon-greedy
Q-learning by default, over a small grid of hyperparameters and as many seeds as it takes. It
runs the whole sweep with `uavqirl.experiments.sweeps.sweep.run_specs` (the code ``uavqirl sweep``
runs: batches, workers, shards written atomically and generation-checked, progress) into a
fresh results directory, once per backend, and prints for each:

- its configuration (workers, runs, batches, the machine and its load);
- the wall time, and runs per second;
- the share of wall time spent inside the learning kernels: the kernel seconds summed over runs
  (each run's ``kernel_s``, what `uavqirl.agents.training.train` reports as ``wall_s``: the one
  compiled call that plays the run's episodes and, at its checkpoints, the greedy rollouts,
  at most 900 steps each, against the run's tens of thousands of learning steps) divided by
  wall time x workers. Target: at least 90 %. The rest is per-run overhead in Python (the
  generator, the agent, the record), the shards (JSON, the archive, the file), per-task
  scheduling and the workers' idle time at the end;
- the overhead per run, (wall x workers - kernel seconds) / runs.

Start-up is printed apart, with the share it would give if it were counted: for the local
backend, the sweep process loading the kernels (from Numba's on-disk cache) before it forks its
workers; for Ray, a local Ray cluster of ``--workers`` CPUs that this script starts before it
measures (as a sweep given ``--address`` of a running cluster would) and whose workers load the
kernels in their setup hook.

Timings depend on the machine and on what else runs on it (the load average is printed); the
script prints figures and asserts nothing about them. ``--runs 500`` is a quick check.
"""

from __future__ import annotations

import argparse
import hashlib
import math
import os
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numba
import numpy as np

from machine import cpu_name  # benchmarks/machine.py
from uavqirl.agents.training import warm_up
from uavqirl.experiments.runs import RunSpec
from uavqirl.experiments.storage.store import finished_runs
from uavqirl.experiments.sweeps.backends import default_workers, make_batches
from uavqirl.experiments.sweeps.sweep import SweepSummary, parse_sweep, run_specs

GRIDS: dict[str, dict[str, list[Any]]] = {
    "qirl": {"k": [0.005, 0.01, 0.02, 0.05, 0.1]},
    "qirl-grover": {"k": [0.005, 0.01, 0.02, 0.05, 0.1]},
    "qlearning-egreedy": {"epsilon_final": [0.001, 0.005, 0.01, 0.05, 0.1]},
    "qlearning-boltzmann": {"tau_final": [0.001, 0.005, 0.01, 0.05, 0.1]},
}
"""Five settings per algorithm: the runs vary hyperparameters as well as seeds."""


def build_runs(runs: int, episodes: int, scenario: str, algorithms: list[str]) -> list[RunSpec]:
    """``runs`` runs: the algorithms' grids x seeds 0, 1, ..., interleaved, cut to ``runs``."""
    settings = sum(len(next(iter(GRIDS[a].values()))) for a in algorithms)
    seeds = math.ceil(runs / settings)
    sweep = parse_sweep({"sweep": {
        "episodes": episodes, "seeds": seeds, "scenarios": [scenario],
        "algorithm": [{"name": a, "grid": GRIDS[a]} for a in algorithms],
    }}, source="benchmarks/sweep.py")
    every = sweep.runs()
    # Every setting and seed in proportion however many runs are kept: take them seed by seed.
    by_seed = sorted(every, key=lambda s: (s.seed, s.algorithm, s.params))
    return by_seed[:runs]


def spec_info(runs: list[RunSpec]) -> dict[str, Any]:
    """What the results directory records about this benchmark's sweep."""
    ids = sorted(s.run_id for s in runs)
    return {"kind": "sweep", "source": "benchmarks/sweep.py", "runs": len(runs),
            "fingerprint": hashlib.sha256("\n".join(ids).encode()).hexdigest()[:24]}


def wait_for_ray_workers(workers: int) -> None:
    """Return once ``workers`` Ray worker processes have started and loaded the kernels (their
    setup hook, `uavqirl.experiments.sweeps.backends.ray_worker_setup`, runs before their first
    task)."""
    import ray

    @ray.remote(num_cpus=1)
    def hold() -> int:
        time.sleep(0.2)  # keep the slot, so that the next task starts on another worker
        return os.getpid()

    seen: set[int] = set()
    while len(seen) < workers:
        seen.update(ray.get([hold.remote() for _ in range(workers)]))


def report(name: str, summary: SweepSummary, out: Path, extra_s: float = 0.0) -> None:
    """Print one backend's figures (``out``: its results directory)."""
    w, k, n, workers = summary.wall_s, summary.kernel_s, summary.ran, summary.workers
    records = finished_runs(out, series=False).values()  # timings only: no curves needed
    in_runs = sum(r["wall_s"] for r in records)  # each run's own wall time, in its worker
    by_alg: dict[str, list[float]] = {}
    for r in records:
        by_alg.setdefault(r["algorithm"], []).append(r["kernel_s"])
    share = k / (w * workers) if w > 0 else 0.0
    per = 1e3 / max(n, 1)
    print(f"\n[{name}] {n} runs on {workers} workers")
    print(f"  wall time            {w:10.2f} s")
    print(f"  runs per second      {n / w:10.1f}")
    print(f"  kernel time (sum)    {k:10.2f} s  ({k * per:.2f} ms per run: "
          + ", ".join(f"{a} {np.mean(v) * 1e3:.2f}" for a, v in sorted(by_alg.items())) + ")")
    print(f"  overhead per run     {(w * workers - k) * per:10.3f} ms  (wall x workers - kernel, "
          f"per run): {(in_runs - k) * per:.3f} ms inside the runs (generator, agent, "
          f"record), {(w * workers - in_runs) * per:.3f} ms outside them (shards, tasks, "
          "idle at the end)")
    print(f"  share in kernels     {share * 100:10.1f} %  (target >= 90 %)")
    if extra_s:
        with_start = k / ((w + extra_s) * summary.workers)
        what = "cluster start-up" if name == "ray" else "kernel loading"
        print(f"  {what:<20} {extra_s:10.2f} s  (not in the wall time above; "
              f"counted, the share would be {with_start * 100:.1f} %)")


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; returns the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=10_000, help="runs per backend")
    parser.add_argument("--episodes", type=int, default=200, help="episodes per run")
    parser.add_argument("--scenario", default="paper-env1")
    parser.add_argument("--algorithms", default="qirl,qlearning-egreedy",
                        help="comma-separated, from: " + ", ".join(GRIDS))
    parser.add_argument("--backends", default="local,ray", help="comma-separated: local, ray")
    parser.add_argument("--workers", type=int, default=None,
                        help="workers (default: every core this process may use)")
    parser.add_argument("--out", default=None,
                        help="where the results directories go (default: a temporary folder, "
                             "deleted at the end)")
    args = parser.parse_args(argv)
    algorithms = [a.strip() for a in args.algorithms.split(",") if a.strip()]
    backends = [b.strip() for b in args.backends.split(",") if b.strip()]
    unknown = [a for a in algorithms if a not in GRIDS]
    if unknown or not algorithms:
        parser.error(f"--algorithms: unknown {unknown}; choose from {', '.join(GRIDS)}")
    workers = args.workers or default_workers()

    runs = build_runs(args.runs, args.episodes, args.scenario, algorithms)
    batches = make_batches(runs, workers)
    print("Sweep throughput benchmark (benchmarks/sweep.py)")
    print(f"  machine     {cpu_name()}, {os.cpu_count()} logical CPUs "
          f"({default_workers()} usable), load average "
          + " ".join(f"{v:.2f}" for v in os.getloadavg()))
    print(f"  software    Python {platform.python_version()}, NumPy {np.__version__}, "
          f"Numba {numba.__version__}")
    print(f"  sweep       {len(runs)} runs x {args.episodes} episodes of {args.scenario} "
          f"({runs[0].formulation}); algorithms {', '.join(algorithms)}; "
          f"{sum(len(next(iter(GRIDS[a].values()))) for a in algorithms)} settings; "
          f"seeds 0..{max(s.seed for s in runs)}; checkpoint every {runs[0].checkpoint_every}")
    print(f"  tasks       {len(batches)} batches of up to {max(len(b) for b in batches)} runs, "
          f"{workers} workers per backend")
    # Fill Numba's on-disk cache (nothing compiles while measuring) and load the kernels into
    # this process, from which the local backend forks its workers.
    t = time.perf_counter()
    warm_up()
    local_start_s = time.perf_counter() - t

    root = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="uavqirl-bench-"))
    try:
        for backend in backends:
            out = root / f"sweep-{backend}"
            shutil.rmtree(out, ignore_errors=True)
            start_s = local_start_s
            if backend == "ray":
                try:
                    import ray
                except ImportError:
                    print("\n[ray] skipped: Ray is not installed (pip install \"uavqirl[ray]\")")
                    continue
                from uavqirl.experiments.sweeps.backends import RAY_INIT_OPTIONS

                os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
                t = time.perf_counter()
                ray.init(num_cpus=workers, **RAY_INIT_OPTIONS)
                wait_for_ray_workers(workers)
                start_s = time.perf_counter() - t
            try:
                summary = run_specs(runs, out, spec_info(runs), backend=backend,
                                    workers=workers, progress=sys.stderr.isatty())
            finally:
                if backend == "ray":
                    ray.shutdown()
            report(backend, summary, out, start_s)
    finally:
        if not args.out:
            shutil.rmtree(root, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
