"""The ``uavqirl`` console script (and ``python -m uavqirl``): `main`.

A Ctrl-C while Python imports NumPy, Gymnasium and the package (the first tenth of a second or
so) ends the command as a Ctrl-C at any later moment does (`uavqirl.cli.app`: exit status 130 and
one line on stderr), instead of with Python's traceback: `main` catches it around those imports.
That needs the modules imported before `main` runs (``uavqirl``, ``uavqirl.cli`` and this one) to
be light: none of them imports NumPy, Gymnasium or another part of the package.
"""

from __future__ import annotations

TYPE_CHECKING = False  # `typing` would cost more than this whole module: annotations only
if TYPE_CHECKING:
    from typing import Any

EXIT_INTERRUPTED = 130


def resending_interrupts(hook: Any) -> Any:
    """A ``sys.unraisablehook`` that sends again a Ctrl-C that was lost in a finalizer.

    A KeyboardInterrupt raised while a weakref callback or a ``__del__`` runs (the import
    system's own module locks have such callbacks) cannot leave it: Python prints "Exception
    ignored in ..." with a traceback and goes on as if there had been no Ctrl-C. This hook
    prints nothing for it and interrupts the main thread again 10 ms later, from a short-lived
    thread, so that it lands outside the finalizer and this hook (should it land in another
    finalizer, it is sent again). An ignored SIGINT stays ignored (``_thread.interrupt_main``
    does nothing then). Other unraisable errors go to ``hook``.
    """
    # `_thread.interrupt_main` is the documented way to simulate a SIGINT as Python delivers it
    # (nothing where it is ignored); `threading` has no counterpart.
    import _thread  # noqa: PLC2701
    import time

    def resend_later() -> None:
        time.sleep(0.01)
        _thread.interrupt_main()

    def resend(unraisable: Any) -> Any:
        kind = unraisable.exc_type
        if kind is not None and issubclass(kind, KeyboardInterrupt):
            _thread.start_new_thread(resend_later, ())
            return None
        return hook(unraisable)

    return resend


def main() -> int:
    """Import the command line and run it (`uavqirl.cli.app.main`); return its exit status.

    Then SIGINT is ignored while the interpreter exits, so that a Ctrl-C after the command has
    finished (its output written) cannot turn its exit status into death by signal.
    """
    # Only built-in modules before the guard (``signal`` alone takes milliseconds): the moments
    # left unguarded are Python's own start-up and the import of this small module (with the
    # package's light ``__init__``).
    try:
        import sys

        sys.unraisablehook = resending_interrupts(sys.unraisablehook)
        from uavqirl.cli.app import main as run

        status = run()  # handles a Ctrl-C itself; this guard is for the moments around it
        _ignore_sigint()
        return status
    except KeyboardInterrupt:
        import sys

        _ignore_sigint()
        print("uavqirl: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


def _ignore_sigint() -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
