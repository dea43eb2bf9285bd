"""Ctrl-C (SIGINT) around the backends' delicate steps: ignored, or held back.

A Ctrl-C in a terminal reaches the whole process group: the sweep and its workers. The sweep
stops its workers itself; while it starts or stops them, a SIGINT is kept from cutting the step
short (`sigint_ignored`) or held back until the step is done (`sigint_deferred`).
"""

from __future__ import annotations

import contextlib
import signal
from collections.abc import Iterator


@contextlib.contextmanager
def sigint_ignored() -> Iterator[None]:
    """Ignore SIGINT for the block; a no-op outside the main thread.

    Around the start of worker processes: they inherit the disposition (Python keeps an
    ignored SIGINT ignored), so a Ctrl-C that arrives while they boot cannot interrupt them
    with a traceback before their set-up runs. Around a stop: a second Ctrl-C cannot cut it
    short.
    """
    try:
        old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread: signals are not ours to handle
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


@contextlib.contextmanager
def sigint_deferred() -> Iterator[None]:
    """Hold a Ctrl-C back until the block is done, then raise it (KeyboardInterrupt).

    Raised also in place of an error the block raised meanwhile: for Ray's start, which a
    KeyboardInterrupt in the middle leaves with processes that outlive the sweep (and whose
    processes, in the sweep's process group, get the terminal's SIGINT too). A no-op outside
    the main thread.
    """
    caught: list[int] = []
    try:
        old = signal.signal(signal.SIGINT, lambda signum, _frame: caught.append(signum))
    except ValueError:  # not the main thread: signals are not ours to handle
        yield
        return
    try:
        yield
    except BaseException:
        if caught:
            raise KeyboardInterrupt from None
        raise
    finally:
        signal.signal(signal.SIGINT, old)
    if caught:
        raise KeyboardInterrupt


__all__ = ["sigint_deferred", "sigint_ignored"]
