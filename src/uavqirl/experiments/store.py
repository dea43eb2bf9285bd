"""Durable results directories for sweeps and reproductions: atomic files, a lock, generations.

Layout of a results directory (docs/sweep.md)::

    DIR/spec.json        what the directory is for (kind, fingerprint and source of the sweep)
    DIR/state.json       {"generation": g, "finished": bool, "owner": {pid, host, started}}
    DIR/lock             held with flock(2) by the live sweep; holds its owner as JSON
    DIR/writers.lock     held shared by each run writer, exclusively by a takeover (briefly)
    DIR/runs/shard-TOKEN-N.npz   N finished runs, written atomically, tagged with a generation
    DIR/policies/ID.npz  saved policies, where the runs save them

Finished runs are written in shards: a worker writes the runs it finished since its last
write in one NumPy archive (`write_run_shard`; at most about a second of work apart, and at the
end of each batch), their curves and trajectories as arrays and the rest of each record as one
JSON document (`encode_shard`). For short runs a file per run, and curves written as JSON
text, cost more than the learning itself. Readers (`finished_runs`) give back each run's
record as a dict of plain JSON values, whichever file holds it; single-run files
``runs/ID.json`` (what earlier versions wrote) are read too.

Rules:

- Every file appears whole or not at all: it is written to a temporary file in the same folder
  and renamed into place with ``os.replace`` (atomic for readers and whatever happens to the
  writing process: its data is in the kernel's page cache). The bookkeeping files are also
  flushed to disk before the rename, and the folder synced after it. Shards are not: a sync
  costs milliseconds on a disk and would dominate a sweep of short runs. Instead the sweep
  syncs the filesystem once when it stops (`ResultsDir.close`, before ``state.json`` records
  the outcome), and a shard that a power loss or a kernel crash left empty or cut short is
  recognised (`is_complete_shard`) and removed when the directory is next opened, so that
  its runs are done again.
- One live sweep per directory: the sweep holds an exclusive ``flock`` on ``DIR/lock`` for its
  whole life, and the kernel releases it when the process dies, however it dies. A second sweep
  is refused with the owner's pid, host and start time, read from the lock file.
- Each opening of the directory raises the generation in ``state.json`` before any work starts.
  A run writer (a worker process, which does not hold the lock) holds ``DIR/writers.lock``
  shared while it checks that the generation is still its own and renames its file into place;
  the opening raises the generation under the same lock held exclusively. So once a takeover
  (``--resume`` after a killed sweep) has raised the generation, no worker of an older one can
  add a shard: it gets `StaleGenerationError` and writes nothing.
- A directory made for a different sweep (another fingerprint) is refused; so is a folder that
  holds anything but a results directory's own files.
"""

from __future__ import annotations

import contextlib
import ctypes
import fcntl
import json
import os
import secrets
import shutil
import socket
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
import orjson
from numpy.typing import NDArray

SPEC_FILE = "spec.json"
STATE_FILE = "state.json"
LOCK_FILE = "lock"
WRITERS_LOCK_FILE = "writers.lock"
RUNS_DIR = "runs"
POLICIES_DIR = "policies"

# What a results directory holds before its spec.json is written (a creator that died at once).
_BOOKKEEPING = frozenset({STATE_FILE, LOCK_FILE, WRITERS_LOCK_FILE, RUNS_DIR})
_LOCK_MODE = 0o644


class StoreError(ValueError):
    """A results directory cannot be used as asked (in use, different sweep, not ours, ...)."""


class StaleGenerationError(RuntimeError):
    """The directory was taken over by a newer generation: this writer must stop."""


# ---------------------------------------------------------------------------------------------
# Atomic files
# ---------------------------------------------------------------------------------------------
def _is_temporary(path: Path) -> bool:
    """A temporary file of `atomic_write` (``.NAME.XXXX.tmp``; also tempfile.mkstemp's with
    that prefix and suffix)."""
    return path.name.startswith(".") and path.name.endswith(".tmp")


def _fsync_dir(folder: Path) -> None:
    """Make a rename in ``folder`` durable (a no-op where directories cannot be opened)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # pragma: no cover - not POSIX
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover - some filesystems refuse fsync on a directory
        pass
    finally:
        os.close(fd)


def _sync_filesystem(folder: Path) -> None:
    """Flush the filesystem that holds ``folder`` to disk (``syncfs(2)``; ``sync(2)`` where it
    is unavailable)."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        syncfs = libc.syncfs
    except (OSError, AttributeError):  # pragma: no cover - not Linux
        os.sync()
        return
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # pragma: no cover - the folder went away
        return
    try:
        if syncfs(fd) != 0:  # pragma: no cover - an error from the filesystem
            os.sync()
    finally:
        os.close(fd)


def atomic_write(path: Path | str, write: Callable[[BinaryIO], object], *,
                 durable: bool = True) -> Path:
    """Write a file atomically: readers see the old file or the new one, whole. Returns the path.

    ``write(fh)`` fills a temporary file in the same folder (created if absent; the file gets the
    usual permissions, 0o666 & ~umask), which is renamed over ``path``; with ``durable`` (the
    default) the file is flushed to disk before the rename and the folder is synced after it.
    On any error the temporary file is removed and ``path`` is left as it was (absent, or its
    old content). Streams can be written directly (``np.savez(fh, ...)``,
    ``fig.savefig(fh, format="png")``).

    The rename alone makes the write atomic for every reader and against the death of the
    writing process, however it dies: the data is in the kernel's page cache, which outlives
    the process. ``durable`` adds safety against a power loss or a kernel crash (without it, a
    file renamed in the last seconds before one may come back empty or cut short), at the price
    of two syncs per file (milliseconds each on a disk).
    """
    path = Path(path)
    if not path.parent.is_dir():
        path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.parent / f".{path.name}.{secrets.token_hex(6)}.tmp"
    try:
        with open(tmp, "xb") as fh:
            write(fh)
            if durable:
                fh.flush()
                os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    if durable:
        _fsync_dir(path.parent)
    return path


def atomic_write_bytes(path: Path | str, data: bytes, *, durable: bool = True) -> None:
    """`atomic_write` of bytes."""
    atomic_write(path, lambda fh: fh.write(data), durable=durable)


def atomic_write_text(path: Path | str, text: str) -> None:
    """`atomic_write_bytes` for UTF-8 text."""
    atomic_write_bytes(path, text.encode("utf-8"))


def write_json(path: Path | str, obj: Any) -> None:
    """Write JSON atomically (strict: NaN and infinity are refused, with ValueError)."""
    atomic_write_text(path, json.dumps(obj, indent=1, allow_nan=False) + "\n")


def read_json(path: Path | str) -> Any:
    """Read a JSON file."""
    with open(path, encoding="utf-8") as fh:
        return json.load(fh)


# ---------------------------------------------------------------------------------------------
# Generations
# ---------------------------------------------------------------------------------------------
def read_generation(directory: Path | str) -> int:
    """The directory's current generation (0 if it has none yet)."""
    # Read with plain system calls: a run writer checks the generation before every shard
    # it writes, and a text stream costs several times as much as the read.
    try:
        fd = os.open(os.path.join(directory, STATE_FILE), os.O_RDONLY)
    except FileNotFoundError:
        return 0
    try:
        chunks = []
        while chunk := os.read(fd, 65536):
            chunks.append(chunk)
    finally:
        os.close(fd)
    return int(json.loads(b"".join(chunks))["generation"])


@contextlib.contextmanager
def _writers_lock(directory: Path, *, exclusive: bool, create: bool = False) -> Iterator[None]:
    """Hold ``DIR/writers.lock``: shared by run writers, exclusive while the generation rises."""
    flags = os.O_RDWR | (os.O_CREAT if create else 0)
    try:
        fd = os.open(directory / WRITERS_LOCK_FILE, flags, _LOCK_MODE)
    except FileNotFoundError:
        raise StaleGenerationError(f"{directory}: is not a results directory any more") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH)
        yield
    finally:
        os.close(fd)  # releases the lock


_ORJSON_OPTIONS = orjson.OPT_SERIALIZE_NUMPY | orjson.OPT_NON_STR_KEYS
"""NumPy scalars and arrays as numbers and lists, non-string keys as strings (as `json` does)."""


# ---------------------------------------------------------------------------------------------
# Run shards: many finished runs in one file
# ---------------------------------------------------------------------------------------------
SHARD_PREFIX = "shard-"
SHARD_SUFFIX = ".npz"
_BINARY = "_binary"  # where a shard's JSON says which arrays hold a record's curves, trajectory
_FIELD = "field/"  # the arrays of the top-level numbers and booleans, one per key


def _shard_name(count: int) -> str:
    """``shard-TOKEN-COUNT.npz``: COUNT (the runs inside) lets progress count without reading."""
    return f"{SHARD_PREFIX}{secrets.token_hex(8)}-{count}{SHARD_SUFFIX}"


def shard_count(name: str) -> int:
    """The number of runs a shard's file name announces (0 for a name that is not a shard's)."""
    if not (name.startswith(SHARD_PREFIX) and name.endswith(SHARD_SUFFIX)):
        return 0
    tail = name[len(SHARD_PREFIX):-len(SHARD_SUFFIX)].rpartition("-")[2]
    return int(tail) if tail.isdigit() else 0


def encode_shard(records: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The arrays of a shard file holding ``records`` (what `write_run_shard` saves).

    Each record is JSON-able except for two optional keys, which go into binary arrays (a
    per-episode curve in JSON costs a short run more than its learning): ``curves``, a dict
    of 1-D sequences (NumPy arrays or lists of floats, ints or bools), and ``trajectory``, a
    sequence of ``[ix, iy]`` (an (n, 2) integer array or a list) or None. Top-level values
    that are floats in every record (ints, bools) go into one array per key (``field/KEY``);
    the rest is one JSON document (``records``, UTF-8 bytes), with ``key_order`` (the first
    record's keys, in order) and ``run_ids`` (the ids, for cheap listing). A top-level NaN or
    infinity is refused (ValueError), as strict JSON refuses them; nested ones (which no run
    record holds: its nested numbers are hyperparameters, rates and checkpoint figures, all
    finite) would be written as null by orjson.
    """
    docs: list[dict[str, Any]] = []
    curves: dict[str, list[NDArray[Any]]] = {}
    paths: list[NDArray[Any]] = []
    for record in records:
        doc = {k: v for k, v in record.items() if k not in ("curves", "trajectory")}
        binary: dict[str, Any] = {}
        if "curves" in record:
            lengths = {}
            for name, values in record["curves"].items():
                arr = np.asarray(values)
                if arr.ndim != 1:
                    raise ValueError(f"run {record.get('run_id')}: curve {name!r} is not 1-D")
                curves.setdefault(str(name), []).append(arr)
                lengths[str(name)] = int(arr.size)
            binary["curves"] = lengths
        if "trajectory" in record:
            path = record["trajectory"]
            if path is None:
                binary["trajectory"] = None
            else:
                arr = np.asarray(path, dtype=np.int64).reshape(-1, 2)
                paths.append(arr)
                binary["trajectory"] = int(arr.shape[0])
        if binary:
            doc[_BINARY] = binary
        docs.append(doc)
    order = list(records[0]) if records else []
    out: dict[str, Any] = {"run_ids": np.array([str(r["run_id"]) for r in records])}
    for key, column in _columns(docs).items():
        out[f"{_FIELD}{key}"] = column
    # orjson: the standard library spends a microsecond on each float's shortest form. It
    # writes a NaN or an infinity as null: the top-level floats were checked above (columns);
    # the nested ones of a run's record (checkpoints, hyperparameters, user rates) are finite
    # by construction.
    out["records"] = np.frombuffer(orjson.dumps(docs, option=_ORJSON_OPTIONS), dtype=np.uint8)
    out["key_order"] = np.frombuffer(orjson.dumps(order, option=_ORJSON_OPTIONS),
                                     dtype=np.uint8)
    for name, parts in curves.items():
        full = [a for a in parts if a.size]
        kinds = {a.dtype.kind for a in full}
        if len(kinds) > 1:
            raise ValueError(f"curve {name!r}: values of different kinds ({sorted(kinds)}) "
                             "in one shard")
        dtype = full[0].dtype if full else np.float64  # an empty list has no kind of its own
        out[f"curve/{name}"] = _compact(np.concatenate([a.astype(dtype, copy=False)
                                                        for a in parts]))
    if paths:
        out["trajectories"] = _compact(np.concatenate(paths))
    return out


def _columns(docs: list[dict[str, Any]]) -> dict[str, NDArray[Any]]:
    """Take out of ``docs`` the top-level values that are floats in every record (or ints,
    or bools) as arrays, one per key: writing floats as JSON text (their shortest decimal
    form) costs a short run as much as the rest of its record."""
    columns: dict[str, NDArray[Any]] = {}
    if not docs:
        return columns
    for key in list(docs[0]):
        if key == _BINARY or not all(key in d for d in docs):
            continue
        values = [d[key] for d in docs]
        kind = type(values[0])
        if kind not in (float, int, bool) or any(type(v) is not kind for v in values):
            continue
        if kind is float:
            arr = np.array(values, dtype=np.float64)
            if not np.isfinite(arr).all():
                raise ValueError(f"Out of range float values are not JSON compliant: {key}")
        elif kind is int:
            try:
                arr = np.array(values, dtype=np.int64)
            except OverflowError:  # beyond 64 bits: JSON keeps it exact
                continue
        else:
            arr = np.array(values, dtype=np.bool_)
        columns[key] = arr
        for d in docs:
            del d[key]
    return columns


def _compact(arr: NDArray[Any]) -> NDArray[Any]:
    """Integers in the narrowest of int16 and int32 that holds them (fewer bytes to write and
    check; they are read back as Python ints all the same)."""
    if arr.dtype.kind in "iu" and arr.size:
        lo, hi = arr.min(), arr.max()
        for narrow in (np.int16, np.int32):
            info = np.iinfo(narrow)
            if np.dtype(narrow).itemsize < arr.dtype.itemsize and info.min <= lo \
                    and hi <= info.max:
                return arr.astype(narrow)
    return arr


def decode_shard(arrays: Mapping[str, NDArray[Any]], series: bool = True
                 ) -> list[dict[str, Any]]:
    """The records of a shard (`encode_shard`'s inverse): curves and trajectories as lists of
    plain Python numbers, as JSON would give them back. Without ``series`` the records come
    back without their ``curves`` and ``trajectory`` (and ``arrays`` need not hold them): a
    summary of thousands of runs need not build millions of Python numbers."""
    docs = orjson.loads(bytes(arrays["records"]))
    for name in arrays:
        if name.startswith(_FIELD):
            key = name[len(_FIELD):]
            for doc, value in zip(docs, arrays[name].tolist(), strict=True):
                doc[key] = value
    order = orjson.loads(bytes(arrays["key_order"])) if "key_order" in arrays else []
    cursor: dict[str, int] = {}
    flat: dict[str, list[Any]] = {}
    trajectories = arrays["trajectories"].tolist() if "trajectories" in arrays else []
    t = 0
    for doc in docs:
        binary = doc.pop(_BINARY, None)
        if not binary or not series:
            continue
        if "curves" in binary:
            curves = {}
            for name, n in binary["curves"].items():
                if name not in flat:
                    flat[name] = arrays[f"curve/{name}"].tolist()
                i = cursor.get(name, 0)
                curves[name] = flat[name][i:i + n]
                cursor[name] = i + n
            doc["curves"] = curves
        if "trajectory" in binary:
            n = binary["trajectory"]
            if n is None:
                doc["trajectory"] = None
            else:
                doc["trajectory"] = trajectories[t:t + n]
                t += n
    if not order:
        return list(docs)
    # the keys in the order the records had (the first record's), the others after them
    return [{**{k: doc[k] for k in order if k in doc}, **doc} for doc in docs]


def read_run_shard(path: Path | str, series: bool = True) -> list[dict[str, Any]]:
    """The records of a shard file (without curves and trajectories unless ``series``)."""
    with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as data:
        names = [k for k in data.files
                 if series or not (k.startswith("curve/") or k == "trajectories")]
        return decode_shard({k: data[k] for k in names}, series=series)


def shard_run_ids(path: Path | str) -> list[str]:
    """The run ids in a shard file (reads only their list)."""
    with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as data:
        return [str(x) for x in data["run_ids"].tolist()]


def is_complete_shard(path: Path | str) -> bool:
    """Whether a shard file is whole (its archive and its two index entries read back). A file
    cut short or emptied by a power loss (shards are not synced one by one) is not."""
    try:
        with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as data:
            ids = data["run_ids"]
            records = data["records"]
            return len(orjson.loads(bytes(records))) == len(ids)
    except Exception:  # a damaged archive raises whatever zipfile or NumPy meets first
        return False


def write_run_shard(directory: Path | str, generation: int,
                    records: Sequence[Mapping[str, Any]]) -> Path | None:
    """Write finished runs as one shard, ``runs/shard-TOKEN-N.npz``, atomically, if
    ``generation`` is current (else `StaleGenerationError`, nothing written, as
    see the module docstring). Each record is stored with ``"generation": generation``
    added. Returns the file (None for no records)."""
    if not records:
        return None
    directory = Path(directory)
    arrays = encode_shard([{**r, "generation": generation} for r in records])
    final = directory / RUNS_DIR / _shard_name(len(records))
    with _writers_lock(directory, exclusive=False):
        current = read_generation(directory)
        if current != generation:
            raise StaleGenerationError(
                f"{directory}: generation {generation} was superseded by {current}")
        atomic_write(final, lambda fh: np.savez(fh, **arrays), durable=False)
    return final


def is_complete_run_file(path: Path | str) -> bool:
    """Whether a single-run JSON file is whole: a JSON object and its final newline, as
    earlier versions wrote them. A file cut short or emptied by a power loss is not; neither is
    a missing one."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        size = os.fstat(fd).st_size
        return size >= 3 and os.pread(fd, 1, 0) == b"{" and os.pread(fd, 2, size - 2) == b"}\n"
    except OSError:
        return False
    finally:
        os.close(fd)


def _run_files(directory: Path) -> list[Path]:
    """The run files (``runs/ID.json``, one run each) and shards (``runs/shard-*.npz``)."""
    runs = directory / RUNS_DIR
    if not runs.is_dir():
        return []
    return sorted(p for p in runs.iterdir() if not p.name.startswith(".")
                  and (p.suffix == ".json" or shard_count(p.name) > 0))


def finished_runs(directory: Path | str, series: bool = True) -> dict[str, dict[str, Any]]:
    """Every finished run in a directory, by run id, in run-id order (temporary files ignored).

    Without ``series``, the records lack their per-episode ``curves`` and their
    ``trajectory`` (much quicker for a summary of many runs). A run found twice (which a
    sweep never writes) is kept once: its records are equal but for timings and generation,
    and the first file in name order wins."""
    out: dict[str, dict[str, Any]] = {}
    for path in _run_files(Path(directory)):
        if path.suffix == SHARD_SUFFIX:
            found = read_run_shard(path, series)
        else:
            found = [read_json(path)]
            if not series:
                for record in found:
                    record.pop("curves", None)
                    record.pop("trajectory", None)
        for record in found:
            out.setdefault(record["run_id"], record)
    return dict(sorted(out.items()))


def finished_ids(directory: Path | str) -> set[str]:
    """Run ids already finished (from the file names of run files, the id lists of shards)."""
    ids: set[str] = set()
    for path in _run_files(Path(directory)):
        if path.suffix == SHARD_SUFFIX:
            ids.update(shard_run_ids(path))
        else:
            ids.add(path.name[: -len(".json")])
    return ids


def count_finished(directory: Path | str) -> int:
    """How many runs the directory holds, from file names alone (cheap, for progress): run
    files count one, shards what their names say."""
    runs = Path(directory) / RUNS_DIR
    try:
        with os.scandir(runs) as entries:
            return sum(shard_count(e.name) or (e.name.endswith(".json")
                                               and not e.name.startswith("."))
                       for e in entries)
    except OSError:
        return 0


# ---------------------------------------------------------------------------------------------
# The directory and its lock
# ---------------------------------------------------------------------------------------------
def _owner() -> dict[str, Any]:
    return {"pid": os.getpid(), "host": socket.gethostname(),
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}


def _describe(owner: Any) -> str:
    if not isinstance(owner, dict) or "pid" not in owner:
        return "an unknown process"
    return f"pid {owner.get('pid')} on {owner.get('host')}, started {owner.get('started')}"


def _a(word: str) -> str:
    return ("an " if word[:1] in "aeiou" else "a ") + word


def _is_fresh(directory: Path) -> bool:
    """Whether a folder holds nothing but what a results directory's creator writes first.

    True for an empty folder and for one whose creator died before writing ``spec.json`` (no
    run files then): there is nothing in it to keep or to refuse.
    """
    for entry in directory.iterdir():
        if _is_temporary(entry):
            continue
        if entry.name not in _BOOKKEEPING:
            return False
    return not _run_files(directory)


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
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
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
            fd = os.open(d / LOCK_FILE, os.O_RDWR | os.O_CREAT, _LOCK_MODE)
        except OSError as err:
            raise StoreError(f"{d}: cannot create the results directory or its lock: "
                             f"{err.strerror or err}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            owner: Any = None
            with contextlib.suppress(ValueError, OSError):
                owner = json.loads(os.pread(fd, 4096, 0) or b"null")
            os.close(fd)
            raise StoreError(f"{d}: in use by a live sweep ({_describe(owner)}); wait for it "
                             "to finish or choose another --out") from None
        except OSError as err:  # e.g. a filesystem without flock
            os.close(fd)
            raise StoreError(f"{d}: cannot lock {LOCK_FILE}: {err.strerror or err}") from None
        self._lock_fd = fd
        try:
            self._owner = _owner()
            data = json.dumps(self._owner).encode("utf-8")
            os.ftruncate(fd, 0)
            os.pwrite(fd, data, 0)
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
        with _writers_lock(d, exclusive=True, create=True):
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
                    if _is_temporary(p):
                        with contextlib.suppress(FileNotFoundError):
                            p.unlink()
        # A run file damaged by a power loss (empty or cut short) is no run: remove it, so that
        # the run is done again.
        for p in _run_files(d):
            whole = is_complete_shard(p) if p.suffix == SHARD_SUFFIX else is_complete_run_file(p)
            if not whole:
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
                _sync_filesystem(self.directory)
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
    "is_complete_run_file",
    "is_complete_shard",
    "read_generation",
    "read_json",
    "read_run_shard",
    "shard_count",
    "shard_run_ids",
    "write_json",
    "write_run_shard",
]
