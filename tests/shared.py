"""What several test files share: the built-in names, typed out, and hand-written scenarios.

The names are written here by hand, not read from the package, so that the tests check the
registry and the presets against them. Fixtures built on these live in ``tests/conftest.py``.
"""

from __future__ import annotations

import gc
import tracemalloc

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
