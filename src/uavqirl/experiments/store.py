"""Durable results directories for sweeps and reproductions: `ResultsDir` and its readers.

A results directory (`uavqirl.experiments.layout`; docs/sweep.md) holds a sweep's or a
reproduction's finished runs, in shards (`uavqirl.experiments.shards`). `ResultsDir` is one
held for writing; `finished_runs`, `finished_ids` and `count_finished` read one. Readers give
back each run's record as a dict of plain JSON values. Directories of the per-run format that
came before shards (one ``runs/ID.json`` per run) are not read.

Rules:

- Every file appears whole or not at all (`uavqirl.experiments.atomic`). The bookkeeping files
  are also flushed to disk before their rename, and the folder synced after it. Shards are not:
  instead the sweep syncs the filesystem once when it stops (`ResultsDir.close`, before
  ``state.json`` records the outcome), and a shard that a power loss or a kernel crash left
  empty or cut short is removed when the directory is next opened, so that its runs are done
  again.
- One live sweep per directory, and generations (`uavqirl.experiments.locks`): the sweep holds
  ``DIR/lock`` for its whole life; a second sweep is refused with the owner's pid, host and
  start time. Each opening raises the generation before any work starts, so that no worker of
  an older sweep adds a shard once a takeover (``--resume`` after a killed sweep) has begun.
- A directory made for a different sweep (another fingerprint) is refused; so is a folder that
  holds anything but a results directory's own files.

The names of the modules this one gathers (atomic files, locks, shards, the layout) can be
imported from here as well.
"""

from __future__ import annotations

import contextlib
import os
import shutil
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from uavqirl.experiments.atomic import (
    atomic_write,
    atomic_write_bytes,
    atomic_write_text,
    is_temporary,
    read_json,
    sync_filesystem,
    write_json,
)
from uavqirl.experiments.layout import (
    LOCK_FILE,
    POLICIES_DIR,
    RUNS_DIR,
    SPEC_FILE,
    STATE_FILE,
    WRITERS_LOCK_FILE,
)
from uavqirl.experiments.locks import (
    LOCK_MODE,
    LockHeldError,
    StaleGenerationError,
    describe_owner,
    lock_exclusively,
    owner_info,
    read_generation,
    write_owner,
    writers_lock,
)
from uavqirl.experiments.shards import (
    decode_shard,
    encode_shard,
    is_complete_shard,
    read_run_shard,
    shard_count,
    shard_files,
    shard_run_ids,
    write_run_shard,
)

# What a results directory holds before its spec.json is written (a creator that died at once).
_BOOKKEEPING = frozenset({STATE_FILE, LOCK_FILE, WRITERS_LOCK_FILE, RUNS_DIR})


class StoreError(ValueError):
    """A results directory cannot be used as asked (in use, different sweep, not ours, ...)."""


def finished_runs(directory: Path | str, series: bool = True) -> dict[str, dict[str, Any]]:
    """Every finished run in a directory, by run id, in run-id order (temporary files ignored).

    Without ``series``, the records lack their per-episode ``curves`` and their
    ``trajectory`` (much quicker for a summary of many runs). A run found twice (which a
    sweep never writes) is kept once: its records are equal but for timings and generation,
    and the first shard in name order wins.
    """
    out: dict[str, dict[str, Any]] = {}
    for path in shard_files(Path(directory)):
        for record in read_run_shard(path, series):
            out.setdefault(record["run_id"], record)
    return dict(sorted(out.items()))


def finished_ids(directory: Path | str) -> set[str]:
    """Run ids already finished (from the id lists of the shards)."""
    ids: set[str] = set()
    for path in shard_files(Path(directory)):
        ids.update(shard_run_ids(path))
    return ids


def count_finished(directory: Path | str) -> int:
    """How many runs the directory holds, from file names alone (cheap, for progress).

    Each shard counts what its name says.
    """
    runs = Path(directory) / RUNS_DIR
    try:
        with os.scandir(runs) as entries:
            return sum(shard_count(e.name) for e in entries)
    except OSError:
        return 0


def _a(word: str) -> str:
    return ("an " if word[:1] in "aeiou" else "a ") + word


def _is_fresh(directory: Path) -> bool:
    """Whether a folder holds nothing but what a results directory's creator writes first.

    True for an empty folder and for one whose creator died before writing ``spec.json`` (no
    shards then): there is nothing in it to keep or to refuse.
    """
    for entry in directory.iterdir():
        if is_temporary(entry):
            continue
        if entry.name not in _BOOKKEEPING:
            return False
    return not shard_files(directory)


class ResultsDir:
    """A results directory held by this process, for writing (a context manager).

    ``with ResultsDir(out, spec) as store:`` creates or takes over the directory, holds its lock
    and raises its generation; leaving the block records whether the work finished (no
    exception) and releases the lock.

    Parameters
    ----------
    directory:
        The folder (created if absent; an existing one must be empty or a results directory).
    spec:
        A JSON-able description of what produces the directory: ``kind`` ("sweep",
        "reproduce"), ``fingerprint`` (what it computes) and ``source`` (where it came from,
        for messages), and anything else worth keeping. A directory made for another
        fingerprint is refused.
    resume:
        Continue an existing directory of the same fingerprint (finished, or interrupted: its
        owner died) instead of refusing it.
    force:
        Start afresh: delete the runs and policies of an existing directory, whatever made it
        (``reproduce --force``; never one held by a live process).

    Attributes: ``generation`` (this holder's generation, set by `open`).
    """

    def __init__(self, directory: Path | str, spec: dict[str, Any], *, resume: bool = False,
                 force: bool = False) -> None:
        self.directory = Path(directory)
        self.spec = spec
        self.resume = resume
        self.force = force
        self.generation = 0
        self._owner: dict[str, Any] = {}
        self._lock_fd: int | None = None

    # -- context manager ------------------------------------------------------------------
    def __enter__(self) -> ResultsDir:
        """Open the directory (`open`) and return this holder."""
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        """Close it (`close`): finished where the block raised nothing."""
        self.close(finished=exc[0] is None)

    def open(self) -> None:
        """Create or take over the directory; raises `StoreError` when it may not be used."""
        d = self.directory
        if d.exists() and not d.is_dir():
            raise StoreError(f"{d}: exists and is not a directory; choose another --out")
        if d.is_dir() and not (d / SPEC_FILE).is_file() and not _is_fresh(d):
            raise StoreError(f"{d}: exists, is not empty and is not a uavqirl results "
                             "directory; choose another --out")
        try:
            d.mkdir(parents=True, exist_ok=True)
            fd = os.open(d / LOCK_FILE, os.O_RDWR | os.O_CREAT, LOCK_MODE)
        except OSError as err:
            raise StoreError(f"{d}: cannot create the results directory or its lock: "
                             f"{err.strerror or err}") from None
        try:
            lock_exclusively(fd)
        except LockHeldError as held:
            os.close(fd)
            raise StoreError(f"{d}: in use by a live sweep ({describe_owner(held.owner)}); "
                             "wait for it to finish or choose another --out") from None
        except OSError as err:  # e.g. a filesystem without flock
            os.close(fd)
            raise StoreError(f"{d}: cannot lock {LOCK_FILE}: {err.strerror or err}") from None
        self._lock_fd = fd
        try:
            self._owner = owner_info()
            write_owner(fd, self._owner)
            self._take()
        except BaseException:
            self._release()
            raise

    def _take(self) -> None:
        """With the lock held: check the directory, raise its generation, set it up."""
        d = self.directory
        has_spec = (d / SPEC_FILE).is_file()
        if has_spec and not self.force:
            self._check_reusable(read_json(d / SPEC_FILE))
        state = read_json(d / STATE_FILE) if (d / STATE_FILE).is_file() else {}
        self.generation = int(state.get("generation", 0)) + 1
        # Raise the generation first: from here on, writers of older generations give up.
        with writers_lock(d, exclusive=True, create=True):
            self._write_state(finished=False)
        if has_spec and self.force:
            for sub in (RUNS_DIR, POLICIES_DIR):
                shutil.rmtree(d / sub, ignore_errors=True)
        write_json(d / SPEC_FILE, self.spec)
        (d / RUNS_DIR).mkdir(exist_ok=True)
        # Temporary files of killed writers are garbage (no writer of this generation runs yet).
        for folder in (d, d / RUNS_DIR, d / POLICIES_DIR):
            if folder.is_dir():
                for p in folder.iterdir():
                    if is_temporary(p):
                        with contextlib.suppress(FileNotFoundError):
                            p.unlink()
        # A shard damaged by a power loss (empty or cut short) holds no runs: remove it, so that
        # its runs are done again.
        for p in shard_files(d):
            if not is_complete_shard(p):
                with contextlib.suppress(FileNotFoundError):
                    p.unlink()

    def _check_reusable(self, old_spec: dict[str, Any]) -> None:
        """Refuse a directory made for something else, or one not to be resumed."""
        d = self.directory
        kind = str(old_spec.get("kind", "sweep"))
        force_hint = " (or --force to replace it)" if self.spec.get("kind") == "reproduce" else ""
        if old_spec.get("fingerprint") != self.spec.get("fingerprint"):
            raise StoreError(
                f"{d}: holds the results of a different {kind} (made by "
                f"{old_spec.get('source', 'an unknown source')}, whose runs differ from "
                f"{self.spec.get('source', 'these')}'s); choose another --out{force_hint}")
        if not self.resume:
            state = read_json(d / STATE_FILE) if (d / STATE_FILE).is_file() else {}
            status = "finished" if state.get("finished") else "interrupted"
            raise StoreError(f"{d}: holds {_a(status)} {kind} of this file; use --resume to "
                             f"continue it{force_hint}, or choose another --out")

    def _write_state(self, finished: bool) -> None:
        write_json(self.directory / STATE_FILE,
                   {"generation": self.generation, "finished": finished, "owner": self._owner})

    def close(self, finished: bool) -> None:
        """Record whether the work finished, then release the lock (idempotent)."""
        if self._lock_fd is None:
            return
        try:
            if read_generation(self.directory) == self.generation:
                # Run files are not synced one by one: make them durable before the state that
                # says the work finished.
                sync_filesystem(self.directory)
                self._write_state(finished)
        finally:
            self._release()

    def _release(self) -> None:
        if self._lock_fd is not None:
            os.close(self._lock_fd)  # releases the flock
            self._lock_fd = None

    # -- contents -------------------------------------------------------------------------
    def done(self) -> set[str]:
        """Ids of the runs already finished."""
        return finished_ids(self.directory)

    def write_runs(self, records: Sequence[Mapping[str, Any]]) -> None:
        """Write finished runs as one shard (atomically, generation-checked)."""
        write_run_shard(self.directory, self.generation, records)

    def runs(self) -> Iterator[dict[str, Any]]:
        """The finished runs, in run-id order."""
        yield from finished_runs(self.directory).values()


__all__ = [
    "LOCK_FILE",
    "POLICIES_DIR",
    "RUNS_DIR",
    "SPEC_FILE",
    "STATE_FILE",
    "WRITERS_LOCK_FILE",
    "ResultsDir",
    "StaleGenerationError",
    "StoreError",
    "atomic_write",
    "atomic_write_bytes",
    "atomic_write_text",
    "count_finished",
    "decode_shard",
    "encode_shard",
    "finished_ids",
    "finished_runs",
    "is_complete_shard",
    "read_generation",
    "read_json",
    "read_run_shard",
    "shard_count",
    "shard_run_ids",
    "write_json",
    "write_run_shard",
]
