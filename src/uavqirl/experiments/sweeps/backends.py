"""Backends that execute batches of runs: a local process pool (default) and Ray (optional).

Both call the same task function, `uavqirl.experiments.runs.execute_batch`, which trains each
run of a batch and writes the finished runs into the results directory (in shards); a backend
only schedules batches and reports progress. Results are therefore identical, bitwise,
whichever backend ran them, and however many workers.

- `run_local`: a `ProcessPoolExecutor` of ``workers`` processes, forked on Linux from the
  sweep once it has loaded the kernels (``spawn`` elsewhere); a worker closes its copy of the
  sweep's lock. Workers ignore SIGINT (a Ctrl-C in a
  terminal reaches the whole process group): the sweep stops them itself, at once, so that
  nothing prints a traceback; and they die with the sweep if it is killed (Linux:
  ``PR_SET_PDEATHSIG``), so no worker outlives it.
- `run_ray`: one Ray task of one CPU per batch, on the cluster at ``address`` or on a local
  cluster of ``workers`` CPUs started for the sweep and stopped at its end.

Progress: the backends call ``progress(n)`` when a batch reports ``n`` finished runs, and
``progress(0)`` at least every `POLL_S` seconds while they wait; `ProgressBar` counts the runs
in the directory's shards then (a batch writes one about every second), so that it moves even
when batches are long.
"""

from __future__ import annotations

import contextlib
import ctypes
import gc
import logging
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from uavqirl.experiments.runs import RunSpec, execute_batch, prepare_workers
from uavqirl.experiments.sweeps.signals import sigint_deferred, sigint_ignored

BACKENDS = ("local", "ray")

POLL_S = 0.25
"""How often, at most, a waiting backend calls ``progress(0)``."""

Progress = Callable[[int], None]
"""Called with the number of runs that just finished (0: nothing new, look again)."""

BatchResult = list[tuple[str, float, float]]
"""What `execute_batch` returns: (run id, kernel seconds, wall seconds) per run it wrote."""


@dataclass
class BatchStats:
    """What the batches reported: per run (id, kernel seconds, wall seconds)."""

    runs: list[tuple[str, float, float]] = field(default_factory=list)

    @property
    def kernel_s(self) -> float:
        """Seconds spent learning, summed over runs."""
        return sum(r[1] for r in self.runs)

    def add(self, finished: Iterable[BatchResult], progress: Progress | None) -> None:
        """Take the batches that just finished, and tell ``progress``.

        ``progress(0)`` when there are none: the bar's clock moves on.
        """
        none = True
        for done in finished:
            none = False
            self.runs.extend(done)
            if progress:
                progress(len(done))
        if progress and none:
            progress(0)


def make_batches(specs: Sequence[RunSpec], workers: int, max_batch: int = 256
                 ) -> list[list[RunSpec]]:
    """Split runs into tasks, few enough to amortise their cost, smaller towards the end.

    Small enough at the end that the workers finish together.

    A deep learner's runs of one setting (all but the seed) make one task, first: its seeds
    train vmapped in one compiled call (`uavqirl.experiments.runs.train_deep_groups`).

    Guided sizes: each task takes an eighth of the remaining runs per worker, at least one and
    at most ``max_batch`` (so about four tasks per worker at first, then smaller and smaller
    ones, so that no worker is left with a long task while the others sit idle, and progress
    keeps moving). Runs of the same scenario and formulation stay together (sorted by
    scenario, formulation, algorithm and seed, a stable sort) so that a task builds the model
    and the exact optimum once.
    """
    if not specs:
        return []
    from uavqirl.agents.deep.learners import is_deep

    out: list[list[RunSpec]] = []
    deep: dict[tuple[Any, ...], list[RunSpec]] = {}
    for spec in specs:  # a deep learner's seeds of one setting: one task, one vmapped call
        if is_deep(spec.algorithm):
            deep.setdefault(spec.setting, []).append(spec)
    out.extend(sorted(group, key=lambda s: s.seed) for group in deep.values())
    specs = [s for s in specs if not is_deep(s.algorithm)]
    ordered = sorted(specs, key=lambda s: (s.scenario.name, s.formulation, s.algorithm, s.seed))
    i = 0
    while i < len(ordered):
        size = max(1, min(max_batch, (len(ordered) - i) // (8 * max(1, workers))))
        out.append(list(ordered[i:i + size]))
        i += size
    return out


def default_workers() -> int:
    """All the cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


# ---------------------------------------------------------------------------------------------
# Local process pool
# ---------------------------------------------------------------------------------------------
_PR_SET_PDEATHSIG = 1


def start_method() -> str:
    """How the local pool starts its workers: ``fork`` or ``spawn``.

    ``fork`` on Linux in a process that runs no other thread of its own, ``spawn`` otherwise:
    elsewhere fork is unsafe or absent, and a child forked while another thread holds a lock
    (a caller's thread, a Ray driver's, JAX's once a deep learner has run) could wait for it
    forever.
    """
    if not sys.platform.startswith("linux") or threading.active_count() > 1:
        return "spawn"
    if "jax" in sys.modules:  # JAX runs threads of its own (not Python's) once imported
        return "spawn"
    ray = sys.modules.get("ray")
    if ray is not None and getattr(ray, "is_initialized", lambda: False)():
        return "spawn"
    return "fork"


def _worker_init(sweep_pid: int, directory: str) -> None:
    """Set up a pool worker.

    Ignore SIGINT (the sweep stops its workers itself), die with the sweep, process
    ``sweep_pid`` (Linux; elsewhere a worker ends when it next talks to the dead sweep), and
    close a forked copy of the directory's lock (the sweep's alone to hold).
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        if os.getppid() != sweep_pid:  # the sweep died before the line above
            os._exit(1)
        _close_inherited_lock(directory)
    # What the worker inherited or imported lives as long as it does: out of the garbage
    # collector's sight, collections stay short (and forked pages stay shared).
    gc.freeze()


def _close_inherited_lock(directory: str) -> None:
    """Close this process's descriptors of ``DIR/lock`` (inherited through fork).

    Closing a duplicate does not release the sweep's flock; it keeps a worker from holding the
    lock a moment past a killed sweep, which would refuse an immediate ``--resume``.
    """
    from uavqirl.experiments.storage.layout import LOCK_FILE

    lock = os.path.realpath(os.path.join(directory, LOCK_FILE))
    with contextlib.suppress(OSError):
        for name in os.listdir("/proc/self/fd"):
            with contextlib.suppress(OSError, ValueError):
                if os.readlink(f"/proc/self/fd/{name}") == lock:
                    os.close(int(name))


def run_local(batches: Sequence[list[RunSpec]], directory: str, generation: int,
              workers: int, progress: Progress | None = None) -> BatchStats:
    """Execute batches on a pool of ``workers`` processes.

    On Linux the workers are forked from this process after it has loaded the kernels the
    batches need (`uavqirl.experiments.runs.prepare_workers`): they start in milliseconds with the
    kernels in memory, where a fresh interpreter spends about a second importing NumPy and
    Numba and loading them. The sweep starts no thread before the pool has started (so
    nothing is forked in the middle of a lock), and each worker closes its copy of the
    directory's lock. Elsewhere, and in a process that runs threads of its own (or a Ray
    driver), they are started with ``spawn`` (`start_method`). A KeyboardInterrupt (Ctrl-C)
    or a failed batch stops every worker at once and is raised; the runs already written stay
    (``--resume`` continues).
    """
    stats = BatchStats()
    if not batches:
        return stats
    method = start_method()
    if method == "fork":
        prepare_workers([spec for batch in batches for spec in batch])
    ctx = multiprocessing.get_context(method)
    pool = ProcessPoolExecutor(max_workers=min(workers, len(batches)), mp_context=ctx,
                               initializer=_worker_init, initargs=(os.getpid(), directory))
    pending: set[Future[BatchResult]] = set()
    try:
        with sigint_ignored():
            pending = {pool.submit(execute_batch, batch, directory, generation)
                       for batch in batches}
        while pending:
            # Deferred, a Ctrl-C takes effect within POLL_S: raised inside wait() (which holds
            # every future's lock) or inside the progress bar, it could leave a lock held, and
            # the executor's thread then waits for it forever as the interpreter exits.
            with sigint_deferred():
                finished, pending = wait(pending, timeout=POLL_S, return_when=FIRST_COMPLETED)
                stats.add((fut.result() for fut in finished), progress)
    except BaseException:
        with sigint_ignored():  # a second Ctrl-C cannot cut the stop short
            _terminate(pool)
        raise
    with sigint_deferred():  # every run is in: the pool's exit, then the Ctrl-C (same reason)
        pool.shutdown(wait=True)
    return stats


def _terminate(pool: ProcessPoolExecutor) -> None:
    """Stop a pool now (Ctrl-C or an error): no worker outlives the sweep.

    The executor's own thread is left to change the futures' states: it cancels the pending
    ones on ``shutdown(cancel_futures=True)`` and fails the running ones when it sees their
    workers killed. Cancelling them from here as well races with it (Python 3.11 then prints
    an ``InvalidStateError`` traceback from that thread, for a future cancelled here that it
    tries to fail).
    """
    procs = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        with contextlib.suppress(OSError, ValueError):
            p.kill()  # SIGKILL: a shard is renamed into place whole or not at all
    for p in procs:
        with contextlib.suppress(OSError, ValueError, AssertionError):
            p.join(timeout=5)
    thread = getattr(pool, "_executor_manager_thread", None)
    if thread is not None:
        thread.join(timeout=5)  # it has failed the futures and printed nothing


# ---------------------------------------------------------------------------------------------
# Ray
# ---------------------------------------------------------------------------------------------
def ray_worker_setup() -> None:
    """Ray's ``worker_process_setup_hook`` for sweeps: load the kernels, ignore SIGINT.

    The learners' kernels are loaded as soon as a worker process starts (about a second of
    imports and loading from Numba's cache), instead of in its first task. SIGINT is ignored,
    as a local worker does: the workers of a local cluster are in the sweep's process group,
    and a Ctrl-C in the terminal must reach the sweep alone, which stops them (a worker
    interrupted in the middle of a task raced with that stop, and Ray's driver once aborted on
    it). The sweep cancels its tasks with ``force=True``, which does not rely on SIGINT.
    """
    from uavqirl.agents.training import warm_up

    with contextlib.suppress(ValueError):  # not the main thread: signals are not ours
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    warm_up()
    gc.freeze()  # as in a local worker: what is loaded now stays, out of the collector's sight


RAY_RUNTIME_ENV: dict[str, Any] = {
    "worker_process_setup_hook": "uavqirl.experiments.sweeps.backends.ray_worker_setup"}
"""The runtime environment `run_ray` gives the sweep's job: `ray_worker_setup` at the start of
every worker process."""

RAY_INIT_OPTIONS: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False,
                                    "logging_level": logging.WARNING,
                                    "runtime_env": RAY_RUNTIME_ENV}
"""What `run_ray` passes to ``ray.init`` for a local cluster (besides ``num_cpus``): no
dashboard, no worker output copied to the sweep's terminal, Ray's own messages at WARNING,
and `RAY_RUNTIME_ENV`."""


def _ray_task(batch: list[RunSpec], directory: str, generation: int) -> BatchResult:
    return execute_batch(batch, directory, generation)


RAY_CONNECT_TIMEOUT_S = 10.0
"""How long `run_ray` waits, by default, for something to answer at ``--address`` before it
gives up with one line; the environment variable `RAY_CONNECT_TIMEOUT_ENV` changes it."""

RAY_CONNECT_TIMEOUT_ENV = "UAVQIRL_RAY_CONNECT_TIMEOUT_S"
"""The environment variable that sets `RAY_CONNECT_TIMEOUT_S` (seconds, a number > 0)."""


def ray_connect_timeout() -> float:
    """The wait for a Ray address: `RAY_CONNECT_TIMEOUT_ENV` if set, else the default."""
    raw = os.environ.get(RAY_CONNECT_TIMEOUT_ENV)
    if raw is None or raw.strip() == "":
        return RAY_CONNECT_TIMEOUT_S
    try:
        value = float(raw)
    except ValueError:
        value = float("nan")
    if not 0 < value < float("inf"):
        raise ValueError(f"{RAY_CONNECT_TIMEOUT_ENV}={raw}: must be a number of seconds > 0")
    return value


def _host_port(address: str) -> tuple[str, int] | None:
    """The ``host:port`` an address names (``ray://`` stripped); None for ``auto`` and the like."""
    text = address.strip()
    if "://" in text:
        text = text.split("://", 1)[1]
    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit() or not host:
        return None
    return host.strip("[]"), int(port)


def wait_for_ray_address(address: str, timeout_s: float) -> None:
    """Wait until something accepts a connection at ``address``, at most ``timeout_s`` seconds.

    ``ray.init`` on an address with nothing behind it retries for minutes, logging as it
    goes; this gives up first, with one line (ValueError: exit status 2 on the command line).
    """
    import socket

    target = _host_port(address)
    if target is None:
        return
    deadline = time.monotonic() + timeout_s
    reason = "no answer"
    while True:
        left = deadline - time.monotonic()
        try:
            with socket.create_connection(target, timeout=max(0.05, min(1.0, left))):
                return
        except OSError as err:
            reason = err.strerror or type(err).__name__
        if time.monotonic() >= deadline:
            raise ValueError(f"--address {address}: no Ray cluster answers there ({reason}) "
                             f"after {timeout_s:g} s; start one (ray start --head) or set "
                             f"{RAY_CONNECT_TIMEOUT_ENV} to wait longer")
        time.sleep(min(0.2, max(0.0, deadline - time.monotonic())))


def _init_ray(address: str | None, workers: int) -> None:
    """Join the cluster at ``address``, or start a local one of ``workers`` CPUs."""
    import ray

    if not address:
        ray.init(num_cpus=workers, **RAY_INIT_OPTIONS)
        return
    wait_for_ray_address(address, ray_connect_timeout())
    try:
        ray.init(address=address, log_to_driver=False, logging_level=logging.WARNING,
                 runtime_env=RAY_RUNTIME_ENV)
    except (ConnectionError, RuntimeError) as err:
        raise ValueError(f"--address {address}: cannot join the Ray cluster: "
                         f"{str(err).splitlines()[0] if str(err) else err}") from None


def run_ray(batches: Sequence[list[RunSpec]], directory: str, generation: int,
            workers: int, address: str | None = None, progress: Progress | None = None
            ) -> BatchStats:
    """Execute batches as Ray tasks of one CPU each.

    ``address``: an existing cluster to join; none: start a local one with ``workers`` CPUs,
    stopped at the end. Where Ray is already initialised in this process (a caller's own
    ``ray.init``), that cluster is used and left running. The results directory must be
    reachable under the same path from every node (a shared filesystem); a local cluster always
    satisfies this. A KeyboardInterrupt cancels the tasks still pending and is raised; one
    while Ray starts takes effect once it has started (an interrupted start left some of Ray's
    processes running), and one while Ray is stopped is ignored.
    """
    try:
        import ray
    except ImportError:
        raise ValueError('--backend ray needs Ray: pip install "uavqirl[ray]"') from None
    stats = BatchStats()
    if not batches:
        return stats
    started_here = not ray.is_initialized()
    pending: list[Any] = []
    try:
        if started_here:
            with sigint_deferred():  # a Ctrl-C now takes effect once Ray has started
                _init_ray(address, workers)
        # max_retries=0: a batch that dies with its worker is not run twice behind the
        # sweep's back; its missing runs are reported (and --resume runs them).
        task = ray.remote(num_cpus=1, max_retries=0)(_ray_task)
        pending = [task.remote(batch, directory, generation) for batch in batches]
        while pending:
            ready, pending = ray.wait(pending, num_returns=1, timeout=POLL_S)
            stats.add((ray.get(ref) for ref in ready), progress)
    except BaseException:
        if not started_here:  # a cluster that lives on: stop the tasks there
            with sigint_ignored():  # a second Ctrl-C cannot cut the stop short
                for ref in pending:
                    with contextlib.suppress(Exception):
                        ray.cancel(ref, force=True)
        # A cluster started here is stopped whole below: cancelling its tasks first raced with
        # their completion (Ray's driver aborted: "Tried to complete task that was not pending").
        raise
    finally:
        if started_here:
            with sigint_ignored():  # a Ctrl-C in the middle would leave Ray's processes
                ray.shutdown()
    return stats


# ---------------------------------------------------------------------------------------------
# Progress
# ---------------------------------------------------------------------------------------------
class ProgressBar:
    """A one-line progress bar on stderr: runs done of all, elapsed time, ETA (tqdm).

    ``initial`` runs were done before (a resumed sweep); the ETA counts only the runs done
    now. With ``directory`` (a results directory), the bar counts the runs its shards hold
    whenever it is called, at most every `POLL_S` seconds, so that it moves while batches run.
    """

    def __init__(self, total: int, initial: int = 0, desc: str = "runs",
                 directory: str | Path | None = None) -> None:
        from tqdm import tqdm

        # A subclass with no monitor thread (the local pool forks its workers), made with
        # type(): tqdm has no type information, and a class statement cannot subclass Any.
        bar_class = type("_Bar", (tqdm,), {"monitor_interval": 0})

        self.total = total
        self.done = initial
        self.directory = None if directory is None else Path(directory)
        self._counted_at = 0.0
        self.bar = bar_class(total=total, initial=initial, desc=desc, unit="run",
                             dynamic_ncols=True, file=sys.stderr, mininterval=POLL_S, smoothing=0.1,
                             bar_format="{desc}: {n_fmt}/{total_fmt} |{bar}| "
                                        "elapsed {elapsed}, ETA {remaining}")

    def __call__(self, n: int) -> None:
        """Count ``n`` more finished runs (0: none, look again) and redraw the bar."""
        self.done += n
        now = time.perf_counter()
        if self.directory is not None and now - self._counted_at >= POLL_S:
            self._counted_at = now
            self.done = max(self.done, self._count())
        self.done = min(self.done, self.total)
        if self.done > self.bar.n:
            self.bar.update(self.done - self.bar.n)

    def _count(self) -> int:
        """Runs in the directory's shards (from their names)."""
        from uavqirl.experiments.storage.store import count_finished

        return count_finished(self.directory) if self.directory is not None else 0

    def close(self) -> None:
        """Finish the bar."""
        self.bar.close()
