"""Durable results directories for sweeps and reproductions: `ResultsDir` and its readers.

A results directory (`uavqirl.experiments.storage.layout`; docs/sweep.md) holds a sweep's or a
reproduction's finished runs, in shards (`uavqirl.experiments.storage.shards`). `ResultsDir` is one
held for writing; `finished_runs`, `finished_ids` and `count_finished` read one. Readers give
back each run's record as a dict of plain JSON values. Directories of the per-run format that
came before shards (one ``runs/ID.json`` per run) are not read.

Rules:

- Every file appears whole or not at all (`uavqirl.experiments.storage.atomic`). The bookkeeping
files
  are also flushed to disk before their rename, and the folder synced after it. Shards are not:
  instead the sweep syncs the filesystem once when it stops (`ResultsDir.close`, before
  ``state.json`` records the outcome). A damaged shard (a power loss left it empty or cut
  short, a bit flipped: each carries a checksum) is skipped by every reader and reported
  (`DamagedShardWarning`); its runs are not done, so ``--resume`` redoes them, and moves the
  file into ``DIR/damaged/`` once the sweep has finished.
- One live sweep per directory, and generations (`uavqirl.experiments.storage.locks`): the sweep
holds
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
import hashlib
import json
import os
import shutil
import warnings
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from uavqirl.experiments.storage.atomic import (
    atomic_write,
    atomic_write_bytes,
    atomic_write_text,
    fsync_dir,
    is_temporary,
    read_json,
    sync_filesystem,
    write_json,
)
from uavqirl.experiments.storage.layout import (
    DAMAGED_DIR,
    LOCK_FILE,
    POLICIES_DIR,
    RUNS_DIR,
    SPEC_FILE,
    STATE_FILE,
    WRITERS_LOCK_FILE,
)
from uavqirl.experiments.storage.locks import (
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
from uavqirl.experiments.storage.shards import (
    DamagedShardError,
    DamagedShardWarning,
    decode_shard,
    encode_shard,
    is_complete_shard,
    read_run_shard,
    shard_count,
    shard_files,
    shard_run_ids,
    write_run_shard,
)

if TYPE_CHECKING:
    from uavqirl.model.scenarios.scenario import Scenario

# What a results directory holds before its spec.json is written (a creator that died at once).
_BOOKKEEPING = frozenset({STATE_FILE, LOCK_FILE, WRITERS_LOCK_FILE, RUNS_DIR})


class StoreError(ValueError):
    """A results directory cannot be used as asked (in use, different sweep, not ours, ...)."""


def _read_object(path: Path, remedy: str) -> dict[str, Any]:
    """A bookkeeping file's JSON object; `StoreError` naming the file and ``remedy`` if damaged."""
    try:
        data = read_json(path)
    except (ValueError, UnicodeDecodeError) as err:  # JSONDecodeError is a ValueError
        if isinstance(err, json.JSONDecodeError):
            why = ("empty file" if not err.doc.strip() else
                   f"not JSON: {err.msg} at line {err.lineno} column {err.colno}")
        else:
            why = "not UTF-8 text"
        raise StoreError(f"{path}: damaged ({why}); {remedy}") from None
    if not isinstance(data, dict):
        raise StoreError(f"{path}: damaged (not a JSON object); {remedy}")
    return data


def _state_generation(directory: Path) -> int:
    """The generation ``state.json`` records (0 where there is none); `StoreError` if damaged."""
    path = directory / STATE_FILE
    if not path.is_file():
        return 0
    remedy = (f"delete it and run again with --resume (the finished runs in {directory} are "
              "kept)")
    state = _read_object(path, remedy)
    generation = state.get("generation", 0)
    if isinstance(generation, bool) or not isinstance(generation, int) or generation < 0:
        raise StoreError(f"{path}: damaged (generation = {generation!r}, not an integer >= 0); "
                         f"{remedy}")
    return generation


def _skip(err: DamagedShardError, path: Path, damaged: list[Path] | None) -> None:
    """Report a damaged shard: into ``damaged`` where given, else as a `DamagedShardWarning`."""
    if damaged is None:
        warnings.warn(DamagedShardWarning(str(err)), stacklevel=3)
    else:
        damaged.append(path)


def _without_series(record: dict[str, Any]) -> dict[str, Any]:
    """``record`` without its ``curves`` and ``trajectory`` (as a read without series)."""
    record.pop("curves", None)
    record.pop("trajectory", None)
    return record


def finished_runs(directory: Path | str, series: bool = True, *,
                  damaged: list[Path] | None = None) -> dict[str, dict[str, Any]]:
    """Every finished run in a directory, by run id, in run-id order (temporary files ignored).

    Without ``series``, the records lack their per-episode ``curves`` and their
    ``trajectory`` (much quicker for a summary of many runs). A run found twice (which a
    sweep never writes) is kept once: its records are equal but for timings and generation,
    and the first shard in name order wins. A damaged shard (`DamagedShardError`) is skipped:
    its runs are not finished; it is appended to ``damaged`` where given, else reported with a
    `DamagedShardWarning` (one line naming the file). A record written before the convergence
    figures (`uavqirl.experiments.records.CONVERGENCE_KEYS`) gets them computed from what it holds
    (`uavqirl.experiments.records.with_convergence`; None where it lacks what one needs).
    """
    from uavqirl.experiments.records import CONVERGENCE_KEYS, with_convergence

    out: dict[str, dict[str, Any]] = {}
    for path in shard_files(Path(directory)):
        try:
            records = read_run_shard(path, series)
            if not series and any(k not in r for r in records for k in CONVERGENCE_KEYS):
                # written before the convergence figures: they need the curves (read once)
                records = [_without_series(with_convergence(r))
                           for r in read_run_shard(path, True)]
        except DamagedShardError as err:
            _skip(err, path, damaged)
            continue
        for record in records:
            with_convergence(record)
            out.setdefault(record["run_id"], record)
    return dict(sorted(out.items()))


def finished_ids(directory: Path | str, *, damaged: list[Path] | None = None) -> set[str]:
    """Run ids already finished: those of the undamaged shards (each read whole and checked).

    Damaged shards are skipped and reported as `finished_runs` does.
    """
    ids: set[str] = set()
    for path in shard_files(Path(directory)):
        try:
            ids.update(shard_run_ids(path))
        except DamagedShardError as err:
            _skip(err, path, damaged)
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


def _digest(data: Any) -> str:
    return hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()[:16]


def scenario_digest(scenario: Scenario) -> dict[str, Any]:
    """What a results directory records of a sweep's scenario, to say later what changed.

    Its name, file (``source``), a digest of everything but the map and one of the map (its
    cells as read: a PNG's contents), and the map's image file where it has one.
    """
    data = scenario.to_dict()
    city = scenario.city_map
    return {"name": scenario.name, "source": scenario.source,
            "digest": _digest({k: v for k, v in data.items() if k != "map"}),
            "map_digest": _digest(data.get("map")),
            "map_image": None if city is None else city.image}


def _changed_scenario(old: dict[str, Any], new: dict[str, Any]) -> str | None:
    """Which scenario of a sweep changed since its directory was made, in words; None if none.

    Read from the ``scenarios`` both specs record (`uavqirl.experiments.sweeps.sweepfile.
    scenario_digest`): the same name and file, another digest.
    """
    before = {(s.get("name"), s.get("source")): s for s in old.get("scenarios") or []
              if isinstance(s, dict)}
    for now in new.get("scenarios") or []:
        was = before.get((now.get("name"), now.get("source")))
        if was is None or was == now:
            continue
        what = f"scenario {now['name']} ({now['source']})"
        if was.get("digest") == now.get("digest") and now.get("map_image"):
            return f"{what}: its map file {now['map_image']}'s contents changed"
        if was.get("digest") == now.get("digest"):
            return f"{what}: its city map changed"
        return f"{what}: its file's contents changed"
    return None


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
        self._damaged: list[Path] = []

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
            force_hint = "; or --force to replace it" if self.spec.get("kind") == "reproduce" \
                else ""
            self._check_reusable(_read_object(
                d / SPEC_FILE, f"it no longer says which sweep made {d}: restore it from a "
                f"copy, or choose another --out{force_hint}"))
        self.generation = _state_generation(d) + 1
        # Raise the generation first: from here on, writers of older generations give up.
        with writers_lock(d, exclusive=True, create=True):
            self._write_state(finished=False)
        if has_spec and self.force:
            for sub in (RUNS_DIR, POLICIES_DIR, DAMAGED_DIR):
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
        # A damaged shard (a power loss left it empty or cut short, a bit flipped) holds no
        # runs: `done` skips it, so that its runs are done again, and `close` moves it away
        # once they are (never before: a sweep never deletes runs).

    def _check_reusable(self, old_spec: dict[str, Any]) -> None:
        """Refuse a directory made for something else, or one not to be resumed."""
        d = self.directory
        kind = str(old_spec.get("kind", "sweep"))
        force_hint = " (or --force to replace it)" if self.spec.get("kind") == "reproduce" else ""
        if old_spec.get("fingerprint") != self.spec.get("fingerprint"):
            changed = _changed_scenario(old_spec, self.spec)
            if changed:
                raise StoreError(f"{d}: {changed} since the sweep in it started, so its runs "
                                 f"differ; restore it to --resume, or choose another "
                                 f"--out{force_hint}")
            raise StoreError(
                f"{d}: holds the results of a different {kind} (made by "
                f"{old_spec.get('source', 'an unknown source')}, whose runs differ from "
                f"{self.spec.get('source', 'these')}'s); choose another --out{force_hint}")
        if not self.resume:
            _state_generation(d)  # a damaged state.json is named first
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
                if finished:
                    self._set_damaged_aside()
                self._write_state(finished)
        finally:
            self._release()

    def _set_damaged_aside(self) -> None:
        """Move the damaged shards `done` found into ``DIR/damaged/`` (their runs are redone).

        Called once the sweep finished and its shards are synced: every run of the damaged
        shards is safe in another shard by then.
        """
        if not self._damaged:
            return
        aside = self.directory / DAMAGED_DIR
        aside.mkdir(exist_ok=True)
        for path in self._damaged:
            with contextlib.suppress(FileNotFoundError):
                os.replace(path, aside / path.name)
        fsync_dir(aside)
        fsync_dir(self.directory / RUNS_DIR)
        self._damaged = []

    def _release(self) -> None:
        if self._lock_fd is not None:
            os.close(self._lock_fd)  # releases the flock
            self._lock_fd = None

    # -- contents -------------------------------------------------------------------------
    def done(self) -> set[str]:
        """Ids of the runs already finished (damaged shards skipped and reported).

        Each damaged shard is reported with a `DamagedShardWarning` (one line naming the file);
        a finished sweep moves it into ``DIR/damaged/`` when it closes.
        """
        damaged: list[Path] = []
        ids = finished_ids(self.directory, damaged=damaged)
        for path in damaged:
            if path not in self._damaged:
                self._damaged.append(path)
        for path in damaged:
            try:
                read_run_shard(path, series=False)
            except DamagedShardError as err:
                warnings.warn(DamagedShardWarning(f"{err}; once they are, the file is moved "
                                                  f"into {self.directory / DAMAGED_DIR}"),
                              stacklevel=2)
        return ids

    def write_runs(self, records: Sequence[Mapping[str, Any]]) -> None:
        """Write finished runs as one shard (atomically, generation-checked)."""
        write_run_shard(self.directory, self.generation, records)

    def runs(self) -> Iterator[dict[str, Any]]:
        """The finished runs, in run-id order."""
        yield from finished_runs(self.directory).values()


__all__ = [
    "DAMAGED_DIR",
    "LOCK_FILE",
    "POLICIES_DIR",
    "RUNS_DIR",
    "SPEC_FILE",
    "STATE_FILE",
    "WRITERS_LOCK_FILE",
    "DamagedShardError",
    "DamagedShardWarning",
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
    "scenario_digest",
    "shard_count",
    "shard_run_ids",
    "write_json",
    "write_run_shard",
]
