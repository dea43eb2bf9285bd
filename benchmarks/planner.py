"""Benchmark of the exact planner (uavqirl.model.planners.planning) on a large grid.

A 2 km x 2 km area of 100 x 100 cells (20 m = V*T), 900 steps (E = 1800 s, T = 2 s), eight
ground users; both objectives under both formulations; then the same rows on a 50 x 50 city
map (the city-mixed-50 preset) with a 300-step budget; the last rows time the exact team planner
for two UAVs (uavqirl.model.planners.team_planning) on the 10 x 10 paper grid with 900 steps. Each
figure is the best of a few repeats (seconds): "plan" times `plan_model` on a built model;
"build + plan" also builds the model (rate field included) from a fresh `Scenario`, as
`plan(scenario, ...)` does.

    .venv/bin/python benchmarks/planner.py [--repeats N]
"""

from __future__ import annotations

import argparse
import functools
import platform
import time
from collections.abc import Callable
from typing import Any

import numpy as np

import figures  # benchmarks/figures.py
from uavqirl.model.planners.planning import Plan, best_shortest_path_esutr, plan_model
from uavqirl.model.scenarios.scenario import Scenario
from uavqirl.model.uav.mdp import Model, build_model

N_CELLS = 100
SIDE_M = 2000.0
USERS_M = [(300, 1500), (700, 400), (1100, 900), (1500, 1700), (1700, 300), (400, 900),
           (1300, 1300), (1900, 1000)]


def scenario_dict() -> dict[str, Any]:
    """The benchmark scenario (a fresh dict each call)."""
    return {
        "name": "bench-100x100",
        "area": {"x_m": [0.0, SIDE_M], "y_m": [0.0, SIDE_M], "cells": [N_CELLS, N_CELLS]},
        "uav": {"altitude_m": 100.0, "speed_mps": 10.0, "slot_s": 2.0, "max_flight_s": 1800.0,
                "start_m": [10.0, SIDE_M - 10.0], "destination_m": [SIDE_M - 10.0, 10.0]},
        "channel": {"carrier_hz": 2e9, "bandwidth_hz": 20e6},
        "rewards": {"boundary": 0.0, "destination_factor": 10.0},
        "users": [{"position_m": [float(x), float(y)], "power_w": 1.0, "noise_w": 1.0,
                   "bandwidth_hz": 2e6} for x, y in USERS_M],
    }


def best_of(repeats: int, fn: Callable[[], Plan | Model]) -> tuple[float, Any]:
    best, out = float("inf"), None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def planner(objective: str, model: Model) -> Plan:
    return plan_model(model, objective)


def build_and_plan(fn: Callable[[Model], Plan], formulation: str) -> Plan:
    """Build the model from a fresh Scenario (its rate field is not cached yet), then plan."""
    return fn(build_model(Scenario.from_dict(scenario_dict()), formulation))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="repeats per figure (best of)")
    parser.add_argument("--teams-only", action="store_true",
                        help="only the team interval rows (bounds and plan of every team preset)")
    args = parser.parse_args()
    if args.teams_only:
        team_interval_rows()
        figures.save()
        return

    scenario = Scenario.from_dict(scenario_dict())
    n1, n2 = scenario.cells
    m = scenario.max_steps
    table_mb = (m + 1) * scenario.n_cells / 1e6  # one int8 per (steps, cell)
    print("uavqirl exact planner benchmark")
    print(f"  grid {n1} x {n2} cells ({SIDE_M / 1000:g} km square, cell "
          f"{scenario.cell_size_m[0]:g} m), max_steps {m}, {len(scenario.users)} users, "
          f"start {list(scenario.start_cell)}, destination {list(scenario.destination_cell)}")
    print(f"  argmax / predecessor table: ({m + 1} x {scenario.n_cells}) int8 = "
          f"{table_mb:.1f} MB per DP")
    print(f"  numpy {np.__version__}, python {platform.python_version()}, "
          f"best of {args.repeats} repeats, seconds")

    t_build, _ = best_of(args.repeats,
                         lambda: build_model(Scenario.from_dict(scenario_dict())))
    print(f"  model build alone (fresh Scenario, rate field included): {t_build:.3f} s")
    print()
    header = (f"  {'objective':<22} {'formulation':<11} {'plan':>8} {'build+plan':>11} "
              f"{'value':>14} {'steps':>6} {'arrives':>8}")
    print(header)
    print("  " + "-" * (len(header) - 2))
    cases: list[tuple[str, str, Callable[[Model], Plan]]] = []
    for formulation in ("paper", "arrive"):
        for objective in ("return", "esutr"):
            cases.append((objective, formulation, functools.partial(planner, objective)))
    cases.append(("best shortest esutr", "-", best_shortest_path_esutr))
    for objective, formulation, fn in cases:
        form = "paper" if formulation == "-" else formulation
        model = build_model(scenario, form)
        t_plan, p = best_of(args.repeats, functools.partial(fn, model))
        t_total, _ = best_of(args.repeats, functools.partial(build_and_plan, fn, form))
        print(f"  {objective:<22} {formulation:<11} {t_plan:>8.3f} {t_total:>11.3f} "
              f"{p.value:>14.6g} {p.steps:>6d} {p.reached_destination!s:>8}")
        figures.note("planner", f"grid100_{objective.replace(' ', '_')}_{formulation}_plan_s",
                     t_plan, "s")
    city_map_rows(args.repeats, cases)
    team_rows(args.repeats)
    team_interval_rows()
    figures.save()


def city_map_dict() -> dict[str, Any]:
    """The 50 x 50 city preset (city-mixed-50) with a 300-step budget (E = 600 s)."""
    data = Scenario.load("city-mixed-50").to_dict()
    data["uav"]["max_flight_s"] = 300 * data["uav"]["slot_s"]
    return data


def city_map_rows(repeats: int, cases: list[tuple[str, str, Callable[[Model], Plan]]]) -> None:
    """The rows "50 x 50 map, 300-step budget": city-mixed-50 (20 users, its buildings, a
    no-fly zone, geometric LoS); "build+plan" includes the LoS and the rate field."""
    scenario = Scenario.from_dict(city_map_dict())
    print()
    print(f"  50 x 50 map, 300-step budget (city-mixed-50: {len(scenario.users)} users, "
          f"{int(scenario.free_cells().sum())} free cells, max_steps {scenario.max_steps})")
    t_build, _ = best_of(repeats, lambda: build_model(Scenario.from_dict(city_map_dict())))
    print(f"  model build alone (fresh Scenario, LoS and rate field included): {t_build:.3f} s")
    for objective, formulation, fn in cases:
        form = "paper" if formulation == "-" else formulation
        model = build_model(scenario, form)
        t_plan, p = best_of(repeats, functools.partial(fn, model))
        t_total, _ = best_of(repeats, lambda fn=fn, form=form: fn(
            build_model(Scenario.from_dict(city_map_dict()), form)))
        print(f"  {objective:<22} {formulation:<11} {t_plan:>8.3f} {t_total:>11.3f} "
              f"{p.value:>14.6g} {p.steps:>6d} {p.reached_destination!s:>8}")


def team_dict() -> dict[str, Any]:
    """The two-UAV row's scenario: paper-env1 (10 x 10, 900 steps) with a second UAV."""
    data = Scenario.load("paper-env1").to_dict()
    data["uav"]["start_m"] = [[10.0, 190.0], [190.0, 190.0]]
    data["uav"]["destination_m"] = [[190.0, 10.0], [10.0, 10.0]]
    return data


def team_rows(repeats: int) -> None:
    """The row "two UAVs, 10 x 10, 900 steps": the exact team planner (one core, compiled)."""
    from uavqirl.model.planners.team_planning import plan_team_model
    from uavqirl.model.teams.team import build_team_model

    scenario = Scenario.from_dict(team_dict())
    print()
    print(f"  two UAVs, {scenario.cells[0]} x {scenario.cells[1]}, {scenario.max_steps} steps "
          f"(paper-env1 users, starts {[list(c) for c in scenario.uav_start_cells()]}, "
          f"destinations {[list(c) for c in scenario.uav_destination_cells()]})")
    for formulation in ("paper", "arrive"):
        team = build_team_model(scenario, formulation)
        plan_team_model(team)  # compiles (cached on disk after the first run)
        t_plan, p = best_of(repeats, functools.partial(plan_team_model, team))
        print(f"  {'team return':<22} {formulation:<11} {t_plan:>8.3f} {'':>11} "
              f"{p.value:>14.6g} {p.steps:>6d} {p.reached_destination!s:>8}")
        if formulation == "paper":
            figures.note("planner", "team_paper_env1_plan_s", t_plan, "s")


TEAM_PRESETS = ("team-paper-env1", "team-city-16", "team3-paper-env1", "team3-city-16",
                "team4-paper-env1", "team4-city-16", "team8-city")
"""The team presets whose bounds and plan are timed (`team_interval_rows`)."""
TEAM_TARGETS_S = {"team4-paper-env1": 10.0, "team8-city": 60.0}
"""The time each preset's bounds and plan must stay within on one core (docs/multi.md)."""


def team_interval_rows() -> None:
    """The rows "bounds and plan": `team_interval` (best response and upper bound; for two
    UAVs without the exact optimum, which `team_rows` times) of every team preset, both
    formulations, on one core, compiled first: seconds and the relative gap."""
    from machine import pin_to_one_core  # benchmarks/machine.py
    from uavqirl.model.planners.team_interval import team_interval

    pinned = pin_to_one_core()
    print()
    print(f"  bounds and plan of every team preset ({pinned}; best response + upper bound, "
          "seconds; gap = (upper - lower) / upper)")
    team_interval("team-paper-env1", "paper", exact=False)  # compiles (cached on disk)
    print(f"  {'preset':<18} {'UAVs':>4} {'formulation':<11} {'seconds':>8} {'target':>7} "
          f"{'lower':>14} {'upper':>14} {'gap':>8}")
    for name in TEAM_PRESETS:
        for formulation in ("paper", "arrive"):
            scenario = Scenario.load(name)
            t0 = time.perf_counter()
            result = team_interval(scenario, formulation, exact=False)
            seconds = time.perf_counter() - t0
            target = TEAM_TARGETS_S.get(name)
            print(f"  {name:<18} {scenario.n_uavs:>4} {formulation:<11} {seconds:>8.2f} "
                  f"{'-' if target is None else f'{target:g}':>7} {result.lower_bound:>14.7g} "
                  f"{result.upper_bound:>14.7g} {100 * result.gap:>7.3f}%")
            key = name.replace("-", "_")
            figures.note("planner", f"{key}_{formulation}_interval_s", seconds, "s")
            figures.note("planner", f"{key}_{formulation}_gap", result.gap, "ratio")


if __name__ == "__main__":
    main()
