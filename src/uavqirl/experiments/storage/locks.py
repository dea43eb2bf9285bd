"""The locks and the generation of a results directory.

- ``DIR/lock``: one live sweep per directory. The sweep holds an exclusive ``flock`` on it for
  its whole life, and the kernel releases it when the process dies, however it dies. The file
  holds its owner (pid, host, start time) as JSON, for the message that refuses a second sweep.
- The generation, in ``DIR/state.json``: each opening of the directory raises it before any
  work starts.
- ``DIR/writers.lock``: a run writer (a worker process, which does not hold ``DIR/lock``) holds
  it shared while it checks that the generation is still its own and renames its file into
  place; the opening raises the generation under the same lock held exclusively. So once a
  takeover (``--resume`` after a killed sweep) has raised the generation, no worker of an older
  one can add a file: it gets `StaleGenerationError` and writes nothing.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import socket
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from uavqirl.experiments.storage.layout import STATE_FILE, WRITERS_LOCK_FILE

LOCK_MODE = 0o644
"""The permissions of a lock file the store creates."""


class StaleGenerationError(RuntimeError):
    """The directory was taken over by a newer generation: this writer must stop."""


class LockHeldError(Exception):
    """Another live process holds the lock; ``owner`` is what its lock file says of it.

    ``owner``: the JSON the holder wrote (see `owner_info`), or None where it is unreadable.
    """

    def __init__(self, owner: Any) -> None:
        self.owner = owner
        super().__init__(describe_owner(owner))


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
def writers_lock(directory: Path, *, exclusive: bool, create: bool = False) -> Iterator[None]:
    """Hold ``DIR/writers.lock``: shared by run writers, exclusive while the generation rises.

    Raises `StaleGenerationError` where the lock file is gone (and ``create`` is false): the
    directory is not a results directory any more.
    """
    flags = os.O_RDWR | (os.O_CREAT if create else 0)
    try:
        fd = os.open(directory / WRITERS_LOCK_FILE, flags, LOCK_MODE)
    except FileNotFoundError:
        raise StaleGenerationError(f"{directory}: is not a results directory any more") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH)
        yield
    finally:
        os.close(fd)  # releases the lock


def owner_info() -> dict[str, Any]:
    """What a lock's holder writes into its lock file: this process's pid, host, start time."""
    return {"pid": os.getpid(), "host": socket.gethostname(),
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}


def describe_owner(owner: Any) -> str:
    """An owner (`owner_info`'s JSON, or anything read from a lock file) in words."""
    if not isinstance(owner, dict) or "pid" not in owner:
        return "an unknown process"
    return f"pid {owner.get('pid')} on {owner.get('host')}, started {owner.get('started')}"


def lock_exclusively(fd: int) -> None:
    """Take an exclusive ``flock`` on the open lock file ``fd`` without waiting.

    Raises `LockHeldError` (naming the owner its file holds) where a live process holds it, and
    OSError where the filesystem cannot lock (e.g. one without flock). ``fd`` stays open.
    """
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        owner: Any = None
        with contextlib.suppress(ValueError, OSError):
            owner = json.loads(os.pread(fd, 4096, 0) or b"null")
        raise LockHeldError(owner) from None


def write_owner(fd: int, owner: dict[str, Any]) -> None:
    """Replace the content of the lock file ``fd`` (held) with ``owner`` as JSON."""
    data = json.dumps(owner).encode("utf-8")
    os.ftruncate(fd, 0)
    os.pwrite(fd, data, 0)


__all__ = [
    "LOCK_MODE",
    "LockHeldError",
    "StaleGenerationError",
    "describe_owner",
    "lock_exclusively",
    "owner_info",
    "read_generation",
    "write_owner",
    "writers_lock",
]
