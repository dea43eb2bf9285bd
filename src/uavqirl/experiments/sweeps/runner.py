"""The sweep runner: runs executed into a results directory, durably, on a backend.

`run_specs` skips the runs the directory already holds, splits the others into batches and
has a backend (`uavqirl.experiments.sweeps.backends`) execute them into the directory
(`uavqirl.experiments.storage.store`); `SweepSummary` is what it did.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from uavqirl.experiments.runs import RunSpec, check_runs_memory, failed_runs
from uavqirl.experiments.storage.store import ResultsDir


class RunsFailedError(RuntimeError):
    """Some runs of a sweep failed (each recorded with its error); the others were kept.

    On the command line: exit status 1 and this one line.
    """


@dataclass
class SweepSummary:
    """What a sweep run did.

    ``total`` runs, of which ``skipped`` were already done and ``ran`` were run now, in
    ``wall_s`` seconds, ``kernel_s`` of them (summed over runs) learning.
    """

    directory: str
    total: int
    skipped: int
    ran: int
    wall_s: float
    kernel_s: float
    workers: int
    backend: str

    @property
    def kernel_share(self) -> float:
        """Share of the workers' wall time spent inside the learning kernels."""
        denom = self.wall_s * max(1, min(self.workers, self.ran))
        return self.kernel_s / denom if denom > 0 else 0.0


def _plan_team_optima(specs: Sequence[RunSpec], progress: bool) -> None:
    """The team references of the team runs to do, each computed once, with a stage bar.

    Per (scenario, formulation) of a team: the exact optimum of two UAVs
    (`uavqirl.experiments.team_runs.team_plan`) and, for any team, the certified interval and
    its best-response plan (`team_bounds`). ``planning team optima k/n`` on stderr while they
    are computed (minutes on large teams), before the runs' bar; they stay in those functions'
    caches, which the forked workers inherit.
    """
    from uavqirl.experiments.sweeps.backends import ProgressBar
    from uavqirl.experiments.team_runs import team_bounds, team_plan

    pairs = list(dict.fromkeys((s.scenario, s.formulation) for s in specs
                               if s.scenario.n_uavs >= 2))
    if not pairs:
        return
    bar = ProgressBar(total=len(pairs), desc="planning team optima") if progress else None
    try:
        for scenario, formulation in pairs:
            team_plan(scenario, formulation)
            team_bounds(scenario, formulation)
            if bar:
                bar(1)
    finally:
        if bar:
            bar.close()


def run_specs(specs: Sequence[RunSpec], out: str | Path, spec_info: dict[str, Any], *,
              backend: str = "local", address: str | None = None, workers: int | None = None,
              resume: bool = False, force: bool = False, progress: bool = True) -> SweepSummary:
    """Execute runs into a results directory, durably (see `uavqirl.experiments.storage.store`).

    Every run's memory is estimated first (`uavqirl.experiments.runs.check_runs_memory`):
    over the limit, `uavqirl.model.limits.MemoryLimitError` before ``out`` is touched.
    Runs already finished in ``out`` are skipped (``resume``); ``spec_info`` is what the
    directory records about what made it (`sweep_spec_info`). ``workers`` defaults to every
    core this process may use, and is capped at the number of runs to do. Raises
    `uavqirl.experiments.storage.store.StoreError` when ``out`` may
    not be used, ValueError for a bad backend or worker count, `RunsFailedError` when some
    runs failed (recorded with their errors, `uavqirl.experiments.runs.failed_runs`; the
    others are kept, and ``resume`` runs the failed ones again).
    """
    # Looked up at each call (not at import): importing the runner stays light, and a
    # backend function replaced on its module (as tests do) is the one that runs.
    from uavqirl.experiments.sweeps.backends import (
        BACKENDS,
        ProgressBar,
        default_workers,
        make_batches,
        ray_connect_timeout,
        run_local,
        run_ray,
        wait_for_ray_address,
    )
    if backend not in BACKENDS:
        raise ValueError(f"--backend {backend}: must be one of " + ", ".join(BACKENDS))
    n_workers = default_workers() if workers is None else workers
    if isinstance(n_workers, bool) or not isinstance(n_workers, int) or n_workers < 1:
        raise ValueError(f"--workers {n_workers}: must be an integer >= 1")
    if backend == "ray" and address:  # before the directory is touched: nothing half-made
        wait_for_ray_address(address, ray_connect_timeout())
    unique = list({s.run_id: s for s in specs}.items())
    check_runs_memory(s for _, s in unique)  # before the directory is made: nothing half-made
    start = time.perf_counter()
    with ResultsDir(out, spec_info, resume=resume, force=force) as store:
        done = store.done()
        todo = [s for run_id, s in unique if run_id not in done]
        skipped = len(unique) - len(todo)
        # never more workers than runs to do: each would be a process (or a Ray CPU) idle
        n_workers = min(n_workers, max(1, len(todo)))
        batches = make_batches(todo, n_workers)
        if backend == "local":  # the workers fork with the optima (prepare_workers)
            _plan_team_optima(todo, progress)
        bar = (ProgressBar(total=len(unique), initial=skipped, directory=store.directory)
               if progress else None)
        try:
            if backend == "local":
                stats = run_local(batches, str(store.directory), store.generation, n_workers,
                                  bar)
            else:
                stats = run_ray(batches, str(store.directory), store.generation, n_workers,
                                address, bar)
        finally:
            if bar:
                bar.close()
        # the runs the batches wrote (each shard is whole once written): no second listing
        missing = {run_id for run_id, _ in unique} - done - {r[0] for r in stats.runs}
        failed = missing & set(failed_runs(store.directory)) if missing else set()
        if failed:
            others = len(missing) - len(failed)
            raise RunsFailedError(
                f"{out}: {len(failed)} of {len(unique)} runs failed"
                + (f" and {others} did not finish" if others else "")
                + f" (the others are kept; why: uavqirl results {out} --failed); "
                "--resume runs them again")
        if missing:
            raise RuntimeError(f"{out}: {len(missing)} runs did not finish; run again with "
                               "--resume")
    return SweepSummary(directory=str(out), total=len(unique), skipped=skipped,
                        ran=len(stats.runs), wall_s=time.perf_counter() - start,
                        kernel_s=stats.kernel_s, workers=n_workers, backend=backend)
