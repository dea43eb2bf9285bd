"""What several test files share: the built-in names, typed out, and hand-written scenarios.

The names are written here by hand, not read from the package, so that the tests check the
registry and the presets against them. Fixtures built on these live in ``tests/conftest.py``.
"""

from __future__ import annotations

import gc
import re
import tracemalloc
from typing import Any

from uavqirl.model.scenarios.scenario import Scenario

ALGORITHMS = ("qirl", "qirl-grover", "qlearning-egreedy", "qlearning-boltzmann")
"""The built-in learners, in registration order."""
PRESETS = ("paper-env1", "paper-env2")
FORMULATIONS = ("paper", "arrive")

TINY_TOML = """
name = "tiny"
[area]
x_m = [0, 60]
y_m = [0, 60]
cells = [3, 3]
[uav]
altitude_m = 10
speed_mps = 10
slot_s = 2
max_flight_s = 20
start_m = [10, 50]
destination_m = [50, 10]
[channel]
carrier_hz = 2e9
bandwidth_hz = 10e6
[[users]]
position_m = [10, 10]
power_w = 1.0
noise_w = 1.0
bandwidth_hz = 2e6
[[users]]
position_m = [50, 30]
power_w = 1.0
noise_w = 1.0
bandwidth_hz = 2e6
"""
"""3 x 3 cells of 20 m: start (0, 2) top left, destination (2, 0) bottom right, 10 steps, two
users (the figure and report tests)."""


def two_uavs(preset: str = "paper-env1", max_flight_s: float | None = None) -> Scenario:
    """``preset`` flown by two UAVs: UAV 0 from (10, 190) to (190, 10), as one UAV flies the
    paper's presets, UAV 1 from (190, 190) to (10, 10); ``max_flight_s`` replaces E if given."""
    data = Scenario.load(preset).to_dict()
    data["uav"]["start_m"] = [[10, 190], [190, 190]]
    data["uav"]["destination_m"] = [[190, 10], [10, 10]]
    if max_flight_s is not None:
        data["uav"]["max_flight_s"] = max_flight_s
    return Scenario.from_dict(data)


def traced_peak(fn: object) -> int:
    """The peak of memory Python's allocators traced while ``fn()`` ran (bytes): what the
    memory estimates are checked against (at or above it, at most twice it)."""
    assert callable(fn)
    gc.collect()
    tracemalloc.start()
    try:
        fn()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def team_grid(cells: tuple[int, int], steps: int, boundary: float, users: Any, starts: Any,
              destinations: Any, buildings: Any = ()) -> Scenario:
    """A small team's grid: 20 m cells, one cell per slot of 2 s, ``steps`` joint steps, one
    UAV per start, its cells given as [ix, iy]; users at their positions (m), unit noise."""
    def centre(c: Any) -> list[float]:
        return [20.0 * c[0] + 10.0, 20.0 * c[1] + 10.0]

    data: dict[str, Any] = {
        "name": "small-team",
        "area": {"x_m": [0.0, 20.0 * cells[0]], "y_m": [0.0, 20.0 * cells[1]],
                 "cells": list(cells)},
        "uav": {"altitude_m": 100.0, "speed_mps": 10.0, "slot_s": 2.0,
                "max_flight_s": 2.0 * steps, "start_m": [centre(c) for c in starts],
                "destination_m": [centre(c) for c in destinations]},
        "channel": {"carrier_hz": 2e9, "bandwidth_hz": 20e6},
        "rewards": {"boundary": boundary, "destination_factor": 2.0},
        "users": [{"position_m": list(p), "power_w": 1.0, "noise_w": 1.0,
                   "bandwidth_hz": 1e6} for p in users],
    }
    if buildings:
        data["map"] = {"buildings": [list(b) for b in buildings]}
    return Scenario.from_dict(data)


def plan_cells(text: str) -> list[list[list[int]]]:
    """Each UAV's cells as the readable team plan lists them (the rows under ``UAV j: ...``)."""
    paths: list[list[list[int]]] = []
    for line in text.splitlines():
        if line.startswith("UAV "):
            paths.append([])
        elif paths and line.startswith("  "):
            paths[-1] += [[int(a), int(b)] for a, b in re.findall(r"\[(\d+), (\d+)\]", line)]
    return paths
