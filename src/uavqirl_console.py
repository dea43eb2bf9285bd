"""The console script's former module: ``uavqirl_console.main`` is `uavqirl.cli.console.main`.

Kept for a ``uavqirl`` script installed before the console script moved into the package (its
wrapper still says ``from uavqirl_console import main``); a fresh install runs
``uavqirl.cli.console:main`` directly.
"""

from __future__ import annotations

from uavqirl.cli.console import EXIT_INTERRUPTED, main, resending_interrupts

__all__ = ["EXIT_INTERRUPTED", "main", "resending_interrupts"]
