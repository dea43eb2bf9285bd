"""The ``uavqirl`` console script (and ``python -m uavqirl``).

It lives outside the package so that it runs before the package is imported: a Ctrl-C while
Python imports NumPy, Gymnasium and the package (the first tenth of a second or so) then ends
the command as a Ctrl-C at any later moment does (`uavqirl.cli.app`: exit status 130 and one line
on stderr), instead of with Python's traceback.

Inside the package the guard would come too late: ``import uavqirl`` registers the Gymnasium
environment, so it imports Gymnasium and NumPy. A package that imported nothing heavy would have
to register the environment from a hook into Gymnasium's own import (Gymnasium 1.x has no plugin
entry points): more machinery than this one small module.
"""

from __future__ import annotations

# `typing` costs milliseconds that would come before the guard: its names are for annotations
# only (postponed by the `__future__` import).
TYPE_CHECKING = False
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
    import _thread  # noqa: PLC2701 - threading has no interrupt_main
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
    """Import the command line and run it (`uavqirl.cli.app.main`).

    Then ignore SIGINT while the interpreter exits, so that a Ctrl-C after the command has
    finished (its output written) cannot turn its exit status into death by signal.
    """
    # Only built-in modules before the guard (``signal`` alone takes milliseconds): the moments
    # left unguarded are Python's own start-up and the import of this small module.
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
