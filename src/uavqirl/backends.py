"""Backends that execute batches of runs: a local process pool (default) and Ray (optional).

Both call the same task function, `uavqirl.experiments.execute_batch`, which trains each run of a
batch and writes its file into the results directory; a backend only schedules batches and reports
progress. Results are therefore identical, bitwise, whichever backend ran them.
"""

from __future__ import annotations

import multiprocessing
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field

from uavqirl.experiments import RunSpec, execute_batch

BACKENDS = ("local", "ray")

Progress = Callable[[int], None]
"""Called with the number of runs that just finished."""


@dataclass
class BatchStats:
    """What the batches reported: per run (id, kernel seconds, wall seconds)."""

    runs: list[tuple[str, float, float]] = field(default_factory=list)

    @property
    def kernel_s(self) -> float:
        """Seconds spent learning, summed over runs."""
        return sum(r[1] for r in self.runs)


def make_batches(specs: Sequence[RunSpec], workers: int, max_batch: int = 64
                 ) -> list[list[RunSpec]]:
    """Split runs into tasks: few enough to amortise start-up, enough to balance the workers.

    Runs of the same scenario and formulation stay together so that a task builds the model and
    the exact optimum once.
    """
    if not specs:
        return []
    target = max(1, min(max_batch, len(specs) // max(1, 4 * workers)))
    ordered = sorted(specs, key=lambda s: (s.scenario.name, s.formulation, s.algorithm, s.seed))
    return [list(ordered[i:i + target]) for i in range(0, len(ordered), target)]


def default_workers() -> int:
    """All the cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def run_local(batches: Sequence[list[RunSpec]], directory: str, generation: int,
              workers: int, progress: Progress | None = None) -> BatchStats:
    """Execute batches on a pool of ``workers`` processes (started with ``spawn``)."""
    stats = BatchStats()
    if not batches:
        return stats
    # spawn: workers do not inherit the directory's lock or any other file descriptor.
    ctx = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx)
    pending: set[Future[list[tuple[str, float, float]]]] = {
        pool.submit(execute_batch, batch, directory, generation) for batch in batches
    }
    try:
        while pending:
            finished, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in finished:
                done = fut.result()
                stats.runs.extend(done)
                if progress:
                    progress(len(done))
    except BaseException:
        for fut in pending:
            fut.cancel()
        _terminate(pool)
        raise
    pool.shutdown(wait=True)
    return stats


def _terminate(pool: ProcessPoolExecutor) -> None:
    """Stop a pool now (Ctrl-C or an error): no worker outlives the sweep."""
    procs = list(getattr(pool, "_processes", {}).values())
    for p in procs:
        p.terminate()
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        p.join(timeout=5)


def run_ray(batches: Sequence[list[RunSpec]], directory: str, generation: int,
            workers: int, address: str | None = None, progress: Progress | None = None
            ) -> BatchStats:
    """Execute batches as Ray tasks (``address``: an existing cluster; none: start a local one).

    The results directory must be reachable from every node (a shared filesystem); a local
    cluster always satisfies this.
    """
    try:
        import ray
    except ImportError:
        raise ValueError('--backend ray needs Ray: pip install "uavqirl[ray]"') from None
    stats = BatchStats()
    started_here = not ray.is_initialized()
    if started_here:
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
    try:
        task = ray.remote(num_cpus=1)(_ray_task)
        pending = [task.remote(batch, directory, generation) for batch in batches]
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for ref in ready:
                done = ray.get(ref)
                stats.runs.extend(done)
                if progress:
                    progress(len(done))
    except BaseException:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise
    finally:
        if started_here:
            ray.shutdown()
    return stats


def _ray_task(batch: list[RunSpec], directory: str, generation: int
              ) -> list[tuple[str, float, float]]:
    return execute_batch(batch, directory, generation)


class ProgressBar:
    """A one-line progress bar on stderr: runs done, elapsed, ETA (tqdm)."""

    def __init__(self, total: int, initial: int = 0, desc: str = "runs") -> None:
        from tqdm import tqdm

        self.start = time.perf_counter()
        self.bar = tqdm(total=total, initial=initial, desc=desc, unit="run", dynamic_ncols=True,
                        bar_format="{desc}: {n_fmt}/{total_fmt} |{bar}| "
                                   "elapsed {elapsed}, ETA {remaining}")

    def __call__(self, n: int) -> None:
        self.bar.update(n)

    def close(self) -> None:
        """Finish the bar."""
        self.bar.close()
