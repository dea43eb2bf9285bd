"""The ``uavqirl`` console script.

It lives outside the package so that it runs before the package is imported: a Ctrl-C while
Python imports NumPy, Gymnasium and the package (the first tenth of a second or so) then ends
the command as a Ctrl-C at any later moment does (`uavqirl.cli`: exit status 130 and one line
on stderr), instead of with Python's traceback.
"""

from __future__ import annotations

EXIT_INTERRUPTED = 130


def main() -> int:
    """Import the command line and run it (`uavqirl.cli.entry`)."""
    # Nothing is imported before the guard (``signal`` alone takes milliseconds): the moments
    # left unguarded are Python's own start-up and the import of this small module.
    try:
        from uavqirl.cli import entry

        return entry()  # handles a Ctrl-C itself; this guard is for the moments around it
    except KeyboardInterrupt:
        import signal
        import sys

        signal.signal(signal.SIGINT, signal.SIG_IGN)  # as `entry` does once finished
        print("uavqirl: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
