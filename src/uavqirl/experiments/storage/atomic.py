"""Atomic files: every file appears whole or not at all.

A file is written to a temporary file in the same folder (``.NAME.XXXX.tmp``) and renamed into
place with ``os.replace``: atomic for readers and whatever happens to the writing process (its
data is in the kernel's page cache). With ``durable`` (the default) the file is also flushed to
disk before the rename and the folder synced after it, against a power loss or a kernel crash.
The results directories (`uavqirl.experiments.storage.store`) write every file this way; the reports
and figures of the layers above too.
"""

from __future__ import annotations

import ctypes
import json
import os
import secrets
from collections.abc import Callable
from pathlib import Path
from typing import Any, BinaryIO


def is_temporary(path: Path) -> bool:
    """Whether ``path`` is a temporary file of `atomic_write` (``.NAME.XXXX.tmp``).

    Also true of tempfile.mkstemp's files with that prefix and suffix.
    """
    return path.name.startswith(".") and path.name.endswith(".tmp")


def fsync_dir(folder: Path) -> None:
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


def sync_filesystem(folder: Path) -> None:
    """Flush the filesystem that holds ``folder`` to disk.

    ``syncfs(2)``; ``sync(2)`` where it is unavailable.
    """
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
        fsync_dir(path.parent)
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


__all__ = [
    "atomic_write",
    "atomic_write_bytes",
    "atomic_write_text",
    "fsync_dir",
    "is_temporary",
    "read_json",
    "sync_filesystem",
    "write_json",
]
