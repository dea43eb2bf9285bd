"""Run shards: many finished runs in one file, ``DIR/runs/shard-TOKEN-N.npz``.

A worker writes the runs it finished since its last write in one NumPy archive
(`write_run_shard`; at most about a second of work apart, and at the end of each batch), their
curves and trajectories as arrays and the rest of each record as one JSON document
(`encode_shard`). For short runs a file per run, and curves written as JSON text, cost more
than the learning itself. `read_run_shard` gives each record back as a dict of plain JSON
values.

Shards are written atomically (`uavqirl.experiments.storage.atomic`) but not synced one by one: a
sync costs milliseconds on a disk and would dominate a sweep of short runs. The sweep syncs
the filesystem once when it stops, and a shard that a power loss or a kernel crash left empty
or cut short is recognised (`DamagedShardError`), so that its runs are done again. Each shard
is written only while its writer's generation is current (`uavqirl.experiments.storage.locks`).

Each shard carries a SHA-256 checksum of its whole file, in the archive's zip comment (the last
79 bytes: `CHECKSUM_TAG` and 64 hex digits of the digest of every byte before them), and every
read checks it: a flipped bit or a cut anywhere in the file is found before anything is
decoded (`DamagedShardError`). Shards written before the checksums (their archive ends without
a comment) still read, unverified: only the zip format's own CRC-32 of each array guards them.
"""

from __future__ import annotations

import hashlib
import io
import secrets
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import orjson
from numpy.typing import NDArray

from uavqirl.experiments.storage.atomic import atomic_write
from uavqirl.experiments.storage.layout import RUNS_DIR
from uavqirl.experiments.storage.locks import StaleGenerationError, read_generation, writers_lock

_ORJSON_OPTIONS = orjson.OPT_SERIALIZE_NUMPY | orjson.OPT_NON_STR_KEYS
"""NumPy scalars and arrays as numbers and lists, non-string keys as strings (as `json` does)."""


SHARD_PREFIX = "shard-"
SHARD_SUFFIX = ".npz"
_BINARY = "_binary"  # where a shard's JSON says which arrays hold a record's curves, trajectory
_FIELD = "field/"  # the arrays of the top-level numbers and booleans, one per key


CHECKSUM_TAG = b"uavqirl-sha256:"
"""What starts a shard's zip comment; 64 hex digits of the file's SHA-256 follow."""

_DIGEST_HEX = 64
_TRAILER = len(CHECKSUM_TAG) + _DIGEST_HEX
_EOCD = b"PK\x05\x06"  # the zip format's end-of-central-directory record, 22 bytes
_EOCD_SIZE = 22


class DamagedShardError(ValueError):
    """A shard file cannot be trusted: its checksum does not match, or it does not decode."""


class DamagedShardWarning(UserWarning):
    """A damaged shard was skipped: its runs do not count as finished (``--resume`` redoes them)."""


def _seal(archive: bytes) -> bytes:
    """``archive`` (a zip without a comment) with its checksum appended as its zip comment."""
    if archive[-_EOCD_SIZE:-_EOCD_SIZE + 4] != _EOCD or archive[-2:] != b"\x00\x00":
        raise ValueError("not a zip archive without a comment")  # pragma: no cover - NumPy's
    body = archive[:-2] + _TRAILER.to_bytes(2, "little") + CHECKSUM_TAG
    return body + hashlib.sha256(body).hexdigest().encode("ascii")


def _damage(path: Path | str, why: str) -> str:
    """The one-line message for a damaged shard: the file, why, what becomes of its runs."""
    count = shard_count(Path(path).name)
    runs = (f"its {count} run does" if count == 1 else f"its {count} runs do" if count
            else "its runs do")
    return (f"{path}: damaged shard ({why}); {runs} not count as finished and "
            "'sweep --resume' runs them again")


def _unseal(path: Path | str, raw: bytes) -> bool:
    """Check a shard file's bytes: True where its checksum matches, False for an old shard.

    Raises `DamagedShardError` for a checksum that does not match and for a file that is
    neither a sealed shard nor a zip archive without a comment (a file cut short).
    """
    if not raw:
        raise DamagedShardError(_damage(path, "empty file"))
    tail = raw[-_TRAILER:]
    if tail.startswith(CHECKSUM_TAG):
        body, digest = raw[:-_DIGEST_HEX], tail[len(CHECKSUM_TAG):]
        if hashlib.sha256(body).hexdigest().encode("ascii") != digest:
            raise DamagedShardError(_damage(path, "SHA-256 checksum mismatch"))
        return True
    if raw[-_EOCD_SIZE:-_EOCD_SIZE + 4] == _EOCD and raw[-2:] == b"\x00\x00":
        return False  # written before the checksums
    raise DamagedShardError(_damage(path, f"cut short or overwritten at its end, {len(raw)} "
                                   "bytes"))


def _load(path: Path | str, series: bool) -> tuple[dict[str, NDArray[Any]], bool]:
    """The arrays of a shard file (all read, so that the zip CRC of each is checked), verified.

    Returns them (without the curves and trajectories unless ``series``) and whether the
    checksum verified them (False: an old shard). Raises `DamagedShardError`; OSError where the
    file cannot be read at all.
    """
    raw = Path(path).read_bytes()
    verified = _unseal(path, raw)
    try:
        with np.load(io.BytesIO(raw), allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except Exception as err:  # a damaged archive raises whatever zipfile or NumPy meets first
        raise DamagedShardError(_damage(path, f"unreadable archive: {type(err).__name__}")
                                ) from None
    if not series:
        arrays = {k: v for k, v in arrays.items()
                  if not (k.startswith("curve/") or k == "trajectories")}
    return arrays, verified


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
    """Take out of ``docs`` the top-level values of one type in every record, as arrays.

    One array per key whose values are floats in every record (or ints, or bools): writing
    floats as JSON text (their shortest decimal form) costs a short run as much as the rest
    of its record.
    """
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
    """Integers in the narrowest of int16 and int32 that holds them.

    Fewer bytes to write and check; they are read back as Python ints all the same.
    """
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
    """The records of a shard (`encode_shard`'s inverse).

    Curves and trajectories come back as lists of plain Python numbers, as JSON would give
    them back. Without ``series`` the records come back without their ``curves`` and
    ``trajectory`` (and ``arrays`` need not hold them): a summary of thousands of runs need
    not build millions of Python numbers.
    """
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
    """The records of a shard file (without curves and trajectories unless ``series``).

    The whole file is read and checked (its checksum; for an old shard, each array's CRC-32 and
    the records' decoding): `DamagedShardError` where it cannot be trusted.
    """
    arrays, _ = _load(path, series)
    try:
        records = decode_shard(arrays, series=series)
        ids = [str(x) for x in arrays["run_ids"].tolist()]
        if [str(r["run_id"]) for r in records] != ids:
            raise ValueError("records and run ids differ")
    except Exception as err:  # an old shard damaged inside its arrays decodes to nonsense
        raise DamagedShardError(_damage(path, f"records do not decode: {type(err).__name__}")
                                ) from None
    return records


def shard_run_ids(path: Path | str) -> list[str]:
    """The run ids in a shard file, once the whole file is checked (`read_run_shard`)."""
    return [str(r["run_id"]) for r in read_run_shard(path, series=False)]


def is_complete_shard(path: Path | str) -> bool:
    """Whether a shard file is whole and undamaged (`read_run_shard` reads it back).

    A file cut short or emptied by a power loss (shards are not synced one by one), or one with
    a flipped bit, is not; nor is a file that cannot be read.
    """
    try:
        read_run_shard(path, series=True)
    except (DamagedShardError, OSError):
        return False
    return True


def shard_is_verified(path: Path | str) -> bool:
    """Whether a shard file carries a checksum that matches (False: an old, unverified shard).

    Raises `DamagedShardError` for a damaged one.
    """
    return _unseal(path, Path(path).read_bytes())


def write_run_shard(directory: Path | str, generation: int,
                    records: Sequence[Mapping[str, Any]]) -> Path | None:
    """Write finished runs as one shard, ``runs/shard-TOKEN-N.npz``, atomically.

    Only while ``generation`` is current: else `StaleGenerationError`, and nothing is written
    (`uavqirl.experiments.storage.locks`). Each record is stored with ``"generation": generation``
    added. Returns the file (None for no records).
    """
    if not records:
        return None
    directory = Path(directory)
    arrays = encode_shard([{**r, "generation": generation} for r in records])
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    sealed = _seal(buffer.getvalue())
    final = directory / RUNS_DIR / _shard_name(len(records))
    with writers_lock(directory, exclusive=False):
        current = read_generation(directory)
        if current != generation:
            raise StaleGenerationError(
                f"{directory}: generation {generation} was superseded by {current}")
        atomic_write(final, lambda fh: fh.write(sealed), durable=False)
    return final



def shard_files(directory: Path) -> list[Path]:
    """The shards of a results directory (``runs/shard-*.npz``), in name order."""
    runs = directory / RUNS_DIR
    if not runs.is_dir():
        return []
    return sorted(p for p in runs.iterdir() if not p.name.startswith(".")
                  and shard_count(p.name) > 0)


__all__ = [
    "CHECKSUM_TAG",
    "SHARD_PREFIX",
    "SHARD_SUFFIX",
    "DamagedShardError",
    "DamagedShardWarning",
    "decode_shard",
    "encode_shard",
    "is_complete_shard",
    "read_run_shard",
    "shard_count",
    "shard_files",
    "shard_is_verified",
    "shard_run_ids",
    "write_run_shard",
]
