"""Timing of the city-map computations on a 50 x 50 map with 100 users.

    .venv/bin/python benchmarks/maps.py [--users 100] [--repeats 5]

The map is the city-mixed-50 preset's (its buildings at 40 m and, for the second row,
unbounded); the users are drawn uniformly over the area (seed 0). Prints the best of
``--repeats`` (seconds) for: the geometric line of sight of every link
(`uavqirl.model.world.maps.line_of_sight`, after one call that compiles or loads it), the whole
rate field of a fresh scenario (LoS included, as loading computes it), and the breadth-first
distance through free cells. Target: the rate field, LoS included, well under a second.
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from uavqirl.model.scenarios.scenario import Scenario
from uavqirl.model.world import maps


def best_of(repeats: int, fn: Callable[[], Any]) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def scenario_dict(users: int) -> dict[str, Any]:
    data = Scenario.load("city-mixed-50").to_dict()
    rng = np.random.default_rng(np.random.SeedSequence(0))
    proto = data["users"][0]
    data["users"] = [{**proto, "position_m": [float(x), float(y)],
                      "bandwidth_hz": data["channel"]["bandwidth_hz"] / users}
                     for x, y in rng.uniform(0.0, 1000.0, size=(users, 2))]
    return data


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--users", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()

    data = scenario_dict(args.users)
    s = Scenario.from_dict(data)
    assert s.city_map is not None
    users_m = np.array([u.position_m for u in s.users])
    tall = dataclasses.replace(s.city_map, building_height_m=None)
    print("uavqirl city-map benchmark")
    print(f"  map city-mixed-50: {s.cells[0]} x {s.cells[1]} cells, "
          f"{int(s.city_map.buildings.sum())} building cells; {args.users} users; "
          f"python {platform.python_version()}, numpy {np.__version__}; best of "
          f"{args.repeats}, seconds")
    t0 = time.perf_counter()
    maps.line_of_sight(s.city_map, s.altitude_m, (0.0, 0.0), s.cell_size_m, users_m)
    print(f"  first call (compile, or load from the cache): {time.perf_counter() - t0:.3f}")
    for label, city in (("LoS, buildings 40 m, H = 60 m", s.city_map),
                        ("LoS, buildings unbounded", tall)):
        t = best_of(args.repeats, lambda city=city: maps.line_of_sight(
            city, s.altitude_m, (0.0, 0.0), s.cell_size_m, users_m))
        los = maps.line_of_sight(city, s.altitude_m, (0.0, 0.0), s.cell_size_m, users_m)
        print(f"  {label:<42}{t:>8.4f}   ({los.mean():.1%} of the links LoS)")
    t = best_of(args.repeats, lambda: Scenario.from_dict(data).reward_field())
    print(f"  {'rate field of a fresh scenario (LoS incl.)':<42}{t:>8.4f}   (target: well "
          "under 1 s)")
    free = s.free_cells()
    t = best_of(args.repeats, lambda: maps.bfs_distance(free, s.destination_cell))
    print(f"  {'breadth-first distance, free cells':<42}{t:>8.4f}")


if __name__ == "__main__":
    main()
