"""The exact two-UAV planner against brute force over every joint action sequence."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from uavqirl.model.planners.planning import plan
from uavqirl.model.planners.team_interval import TeamInterval
from uavqirl.model.planners.team_planning import TeamPlan, plan_team
from uavqirl.model.scenarios.scenario import Scenario
from uavqirl.model.teams.team import FLYING, TeamModel, build_team_model, new_buffers, team_step


def tiny(max_flight_s: float, boundary: float, users: Any, starts: Any = ((10, 10), (50, 30)),
         destinations: Any = ((50, 10), (10, 30)), cells: tuple[int, int] = (3, 2)
         ) -> Scenario:
    """A grid of 20 m cells, T = 2 s (floor(E/T) = max_flight_s / 2 steps)."""
    return Scenario.from_dict({
        "name": "tiny",
        "area": {"x_m": [0.0, 20.0 * cells[0]], "y_m": [0.0, 20.0 * cells[1]],
                 "cells": list(cells)},
        "uav": {"altitude_m": 100.0, "speed_mps": 10.0, "slot_s": 2.0,
                "max_flight_s": max_flight_s, "start_m": [list(p) for p in starts],
                "destination_m": [list(p) for p in destinations]},
        "channel": {"carrier_hz": 2e9, "bandwidth_hz": 20e6},
        "rewards": {"boundary": boundary, "destination_factor": 2.0},
        "users": [{"position_m": list(p), "power_w": 1.0, "noise_w": 1.0,
                   "bandwidth_hz": 1e6} for p in users],
    })


def brute_force(team: TeamModel) -> float:
    """The best team return over every joint action sequence (the Python joint step)."""
    out = new_buffers(2, team.arrays.user_rates.shape[1])
    unused = np.random.default_rng(0)  # expected rewards: nothing is drawn
    best = -np.inf

    def fly(cells: np.ndarray, status: np.ndarray, left: int, acc: float) -> None:
        nonlocal best
        for a0 in range(4 if status[0] == FLYING else 1):
            for a1 in range(4 if status[1] == FLYING else 1):
                r, done, truncated = team_step(team.arrays, cells, status, left,
                                               np.array([a0, a1]), out, unused)
                if done or truncated:
                    best = max(best, acc + r)
                else:
                    fly(out.cell.copy(), out.status.copy(), left - 1, acc + r)

    fly(team.starts.copy(), np.zeros(2, np.int8), team.max_steps, 0.0)
    return float(best)


CASES = [
    pytest.param(8.0, -0.01, [(30, 30)], id="4 steps, one user"),
    pytest.param(8.0, 0.0, [(30, 30), (55, 5)], id="4 steps, two users, boundary 0"),
    pytest.param(10.0, -0.02, [(50, 30), (5, 5)], id="5 steps, a user by UAV 1's start",
                 marks=pytest.mark.slow),
    pytest.param(12.0, -1.0, [(30, 10)], id="6 steps, penalised rebounds",
                 marks=pytest.mark.slow),
]


@pytest.mark.slow
@pytest.mark.parametrize("formulation", ["paper", "arrive"])
@pytest.mark.parametrize("flight", [8.0, 10.0])
def test_the_dp_on_a_map_is_the_brute_force_optimum(formulation: str, flight: float) -> None:
    """A building in the middle of the top row: UAV 1 must go round through the bottom row,
    where UAV 0 flies (the planner skips joint states in blocked cells)."""
    data = tiny(flight, -0.01, [(30, 30), (55, 5)]).to_dict()
    data["map"] = {"buildings": [[1, 1]]}
    sc = Scenario.from_dict(data)
    assert not sc.free_cells()[1, 1]
    team = build_team_model(sc, formulation)
    result = plan_team(sc, "return", formulation)
    assert result.value == pytest.approx(brute_force(team), rel=1e-12, abs=1e-15)
    assert all(tuple(c) != (1, 1) for path in result.trajectories for c in path)


@pytest.mark.parametrize("formulation", ["paper", "arrive"])
@pytest.mark.parametrize(("flight", "boundary", "users"), CASES)
def test_the_dp_is_the_brute_force_optimum(formulation: str, flight: float, boundary: float,
                                           users: Any) -> None:
    sc = tiny(flight, boundary, users)
    team = build_team_model(sc, formulation)
    result = plan_team(sc, "return", formulation)
    assert result.value == pytest.approx(brute_force(team), rel=1e-12, abs=1e-15)
    # the joint trajectory flies to the reported value
    assert len(result.trajectories) == 2
    for j, path in enumerate(result.trajectories):
        assert path[0] == sc.uav_start_cells()[j]
        if result.arrived[j]:
            assert path[-1] == sc.uav_destination_cells()[j]


def test_arrive_fails_are_counted_with_their_rewards() -> None:
    """Under arrive with no slack at all, the optimum flies both UAVs straight home."""
    sc = tiny(6.0, 0.0, [(30, 30)], starts=((10, 10), (10, 30)),
              destinations=((70, 10), (70, 30)), cells=(4, 2))
    result = plan_team(sc, "return", "arrive")
    assert result.arrived == (True, True)
    assert result.steps == 3
    team = build_team_model(sc, "arrive")
    assert result.value == pytest.approx(brute_force(team), rel=1e-12)


def test_plan_dispatches_a_team_and_refuses_what_it_cannot_plan() -> None:
    sc = tiny(8.0, 0.0, [(30, 30)])
    result = plan(sc, "return")
    assert isinstance(result, TeamPlan)
    assert result.trajectory == []
    with pytest.raises(ValueError, match="'return' only"):
        plan(sc, "esutr")
    three = tiny(8.0, 0.0, [(30, 30)], starts=((10, 10), (50, 30), (30, 10)),
                 destinations=((50, 10), (10, 30), (30, 30)))
    with pytest.raises(ValueError, match=r"3 UAV.*two UAVs"):
        plan_team(three, "return")
    interval = plan(three, "return")  # three UAVs: the best-response plan and its interval
    assert isinstance(interval, TeamInterval)
    assert interval.value == interval.lower_bound <= interval.upper_bound
    with pytest.raises(ValueError, match="1 UAV"):
        plan_team(Scenario.load("paper-env1"))


@pytest.mark.slow
def test_cli_plan_json_keeps_value(tmp_path: Path) -> None:
    path = tmp_path / "team.toml"
    path.write_text(tiny(8.0, 0.0, [(30, 30)]).to_toml())
    run = subprocess.run([sys.executable, "-m", "uavqirl", "plan", str(path), "--objective",
                          "return", "--json"], capture_output=True, text=True, check=True)
    data = json.loads(run.stdout)
    assert data["value"] == plan_team(tiny(8.0, 0.0, [(30, 30)])).value
    assert data["n_uavs"] == 2
    text = subprocess.run([sys.executable, "-m", "uavqirl", "plan", str(path), "--objective",
                           "return"], capture_output=True, text=True, check=True).stdout
    assert "UAV 1:" in text
