"""Benchmark of the rate field under the channel models (uavqirl.model.world.channel) on a large
grid.

A 2 km x 2 km area of 100 x 100 cells (20 m), UAV at 100 m, 100 users placed uniformly at
random (seed 1), P = 0.1 W, -174 dBm/Hz with a 9 dB noise figure over 1 MHz each. Each figure
is the best of a few repeats (seconds, one process, warm) of loading the scenario, which
validates it and computes its rate field. Run it on one core for the one-core figure:

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/channel.py [--repeats N]
"""

from __future__ import annotations

import argparse
import platform
import time
from typing import Any

import numpy as np

from uavqirl.model.scenarios.scenario import Scenario

CASES: tuple[dict[str, Any], ...] = (
    {},
    {"model": "al-hourani", "environment": "urban"},
    {"model": "al-hourani", "environment": "urban", "los": "expected-rate", "fading": "rayleigh"},
    {"model": "3gpp-uma-av", "los": "expected-rate", "fading": "rician", "rician_k_db": 10.0},
    {"model": "3gpp-uma-av", "los": "expected-rate", "fading": "rician", "rician_k_db": 10.0,
     "shadowing_db": 6.0, "shadowing_correlation_m": 50.0},
)


def scenario_data(channel: dict[str, Any]) -> dict[str, Any]:
    """The benchmark's scenario with the given [channel] keys."""
    rng = np.random.default_rng(1)
    data = Scenario.load("paper-env1").to_dict()
    data["area"] = {"x_m": [0.0, 2000.0], "y_m": [0.0, 2000.0], "cells": [100, 100]}
    data["uav"].update(speed_mps=20.0, slot_s=1.0, max_flight_s=1000.0, start_m=[10.0, 10.0],
                       destination_m=[1990.0, 1990.0])
    data["channel"].update(channel, bandwidth_hz=2e8)
    data["users"] = [{"position_m": [float(x), float(y)], "power_w": 0.1,
                      "noise_psd_dbm_hz": -174.0, "noise_figure_db": 9.0, "bandwidth_hz": 1e6}
                     for x, y in rng.uniform(0.0, 2000.0, (100, 2))]
    return data


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print(f"{platform.processor() or platform.machine()}, python {platform.python_version()}")
    for channel in CASES:
        data = scenario_data(channel)
        best = float("inf")
        for _ in range(args.repeats):
            start = time.perf_counter()
            Scenario.from_dict(data, source="benchmark").reward_field()
            best = min(best, time.perf_counter() - start)
        label = ", ".join(f"{k}={v}" for k, v in channel.items()) or "free-space (paper)"
        print(f"{best:7.3f} s  {label}")


if __name__ == "__main__":
    main()
