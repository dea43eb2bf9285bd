"""The best-response team planner: a real joint flight, at most the optimum, reproducible."""

from __future__ import annotations

from typing import Any

import numba
import numpy as np
import pytest

from tests.shared import team_grid
from uavqirl.model.planners.best_response import (
    TeamResponsePlan,
    plan_team_best_response,
    replay_team,
)
from uavqirl.model.planners.team_planning import plan_team
from uavqirl.model.scenarios.scenario import Scenario
from uavqirl.model.teams.team import (
    FLYING,
    TeamArrays,
    TeamBuffers,
    build_team_model,
    new_buffers,
    team_step_nb,
)
from uavqirl.multi import parallel_env


def env_replay(sc: Scenario, formulation: str, plan: TeamResponsePlan
               ) -> tuple[float, list[list[tuple[int, int]]]]:
    """The plan's actions stepped in `uavqirl.multi.parallel_env`: (rewards summed, cells)."""
    env = parallel_env(sc, formulation)
    env.reset(seed=0)
    paths = [[tuple(c)] for c in sc.uav_start_cells()]
    total, step = 0.0, 0
    while env.agents:
        _, rewards, _, _, infos = env.step(
            {a: plan.actions[int(a[4:])][step] for a in env.agents})
        for agent, r in rewards.items():
            total += r
            paths[int(agent[4:])].append(tuple(infos[agent]["cell"]))
        step += 1
    return total, paths


def check_real_flight(sc: Scenario, formulation: str, plan: TeamResponsePlan) -> None:
    """The plan replays in the env to its value, along its trajectories, from the starts."""
    total, paths = env_replay(sc, formulation, plan)
    assert total == pytest.approx(plan.value, rel=1e-9, abs=1e-12)
    assert [tuple(p) for p in paths] == [tuple(t) for t in plan.trajectories]
    assert [len(a) for a in plan.actions] == [len(t) - 1 for t in plan.trajectories]
    team = build_team_model(sc, formulation)
    value, trajectories = replay_team(team, plan.actions)
    assert value == plan.value
    assert trajectories == plan.trajectories
    assert sum(plan.returns) == pytest.approx(plan.value, rel=1e-12, abs=1e-12)


@numba.njit(cache=True)
def _brute(t: TeamArrays, starts: Any, m: int, out: TeamBuffers, rng: Any) -> float:
    """The best team return over every joint action sequence (depth first, compiled)."""
    u = starts.shape[0]
    cells = np.zeros((m + 1, u), np.int64)
    status = np.zeros((m + 1, u), np.int8)
    acc = np.zeros(m + 1)
    code = np.full(m + 1, -1, np.int64)
    acts = np.zeros(u, np.int64)
    cells[0, :] = starts
    best = -np.inf
    d = 0
    while d >= 0:
        code[d] += 1
        if code[d] >= 4 ** u:
            code[d] = -1
            d -= 1
            continue
        x = code[d]
        skip = False
        for i in range(u):
            acts[i] = x % 4
            x //= 4
            skip = skip or (status[d, i] != FLYING and acts[i] != 0)
        if skip:
            continue
        r, done, truncated = team_step_nb(t, cells[d], status[d], m - d, acts, out, rng)
        if done or truncated:
            best = max(best, acc[d] + r)
        else:
            cells[d + 1, :] = out.cell
            status[d + 1, :] = out.status
            acc[d + 1] = acc[d] + r
            d += 1
    return best


def brute_force(sc: Scenario, formulation: str) -> float:
    team = build_team_model(sc, formulation)
    out = new_buffers(team.n_uavs, len(sc.users))
    return float(_brute(team.arrays, team.starts, team.max_steps, out, np.random.default_rng(0)))


THREE = [  # 3 x 3 grids of three UAVs: (steps, users, starts, destinations, boundary, buildings)
    pytest.param(3, [(30, 30)], [(0, 0), (2, 2), (0, 2)], [(2, 0), (0, 1), (0, 0)], 0.0, (),
                 id="3 steps, crossing, one start another's destination"),
    pytest.param(3, [(10, 50), (50, 10)], [(0, 1), (1, 1), (2, 1)], [(2, 1), (1, 0), (0, 1)],
                 -0.01, (), id="3 steps, a row of three"),
    pytest.param(3, [(30, 50)], [(0, 0), (1, 0), (2, 0)], [(0, 2), (2, 1), (1, 2)], 0.05,
                 [(1, 1)], id="3 steps, a building, rebounds pay"),
    pytest.param(4, [(30, 30), (55, 5)], [(0, 0), (2, 2), (0, 2)], [(2, 2), (0, 0), (2, 0)],
                 -0.01, (), id="4 steps, both diagonals", marks=pytest.mark.slow),
    pytest.param(4, [(50, 50)], [(0, 1), (1, 0), (2, 1)], [(2, 1), (1, 2), (0, 1)], 0.0,
                 [(1, 1)], id="4 steps, round a building", marks=pytest.mark.slow),
]


@pytest.mark.parametrize("formulation", ["paper", "arrive"])
@pytest.mark.parametrize(("steps", "users", "starts", "destinations", "boundary", "buildings"),
                         THREE)
def test_three_uavs_at_most_brute_force_and_a_real_flight(
        formulation: str, steps: int, users: Any, starts: Any, destinations: Any,
        boundary: float, buildings: Any) -> None:
    sc = team_grid((3, 3), steps, boundary, users, starts, destinations, buildings)
    plan = plan_team_best_response(sc, formulation)
    best = brute_force(sc, formulation)
    assert plan.value <= best + 1e-12 * abs(best) + 1e-15
    check_real_flight(sc, formulation, plan)
    assert all(c not in buildings for t in plan.trajectories for c in t)


def random_two(seed: int) -> Scenario:
    """A random small team of two: 3 x 3 or 4 x 3 cells, 4 to 7 steps, one or two users."""
    rng = np.random.default_rng(seed)
    cells = (3 + int(rng.integers(2)), 3)
    n = cells[0] * cells[1]
    picks = rng.choice(n, size=4, replace=False)
    where = [(int(p) // cells[1], int(p) % cells[1]) for p in picks]
    starts, destinations = where[:2], [where[2], where[3]]
    if rng.random() < 0.3:  # one start is the other UAV's destination
        destinations[1] = starts[0]
    far = max(abs(s[0] - d[0]) + abs(s[1] - d[1])
              for s, d in zip(starts, destinations, strict=True))
    steps = max(far, 4) + int(rng.integers(3))
    users = [(float(rng.uniform(0, 20 * cells[0])), float(rng.uniform(0, 60)))
             for _ in range(1 + int(rng.integers(2)))]
    boundary = float(rng.choice([0.0, -0.02, 0.03]))
    return team_grid(cells, steps, boundary, users, starts, destinations)


@pytest.mark.parametrize("formulation", ["paper", "arrive"])
@pytest.mark.parametrize("seed", range(6))
def test_random_two_uav_cases_at_most_the_exact_optimum(formulation: str, seed: int) -> None:
    sc = random_two(seed)
    plan = plan_team_best_response(sc, formulation, orders=2, seed=seed)
    exact = plan_team(sc, "return", formulation).value
    assert plan.value <= exact + 1e-12 * abs(exact) + 1e-15
    check_real_flight(sc, formulation, plan)


@pytest.mark.slow
@pytest.mark.parametrize("formulation", ["paper", "arrive"])
@pytest.mark.parametrize("name", ["team-paper-env1", "team-city-16"])
def test_two_uav_presets_at_most_and_close_to_the_exact_optimum(name: str, formulation: str
                                                                ) -> None:
    sc = Scenario.load(name)
    plan = plan_team_best_response(sc, formulation)
    exact = plan_team(sc, "return", formulation).value
    assert plan.value <= exact * (1 + 1e-12)
    assert plan.value >= 0.999 * exact  # measured: within 1e-5 of the optimum on both
    check_real_flight(sc, formulation, plan)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["team3-paper-env1", "team4-paper-env1"])
def test_three_and_four_uav_presets_fly_home_for_real(name: str) -> None:
    sc = Scenario.load(name)
    plan = plan_team_best_response(sc, "arrive", orders=1)
    assert plan.arrived == (True,) * sc.n_uavs
    check_real_flight(sc, "arrive", plan)


def test_the_loop_ends_at_a_fixed_point_and_is_reproducible() -> None:
    sc = team_grid((3, 3), 4, 0.0, [(30, 30)], [(0, 0), (2, 2), (0, 2)],
                   [(2, 0), (0, 1), (0, 0)])
    first = plan_team_best_response(sc, "paper", orders=3, seed=5)
    again = plan_team_best_response(sc, "paper", orders=3, seed=5)
    assert (first.value, first.actions, first.trajectories, first.start) == (
        again.value, again.actions, again.trajectories, again.start)
    assert [s[:5] for s in first.starts] == [s[:5] for s in again.starts]
    labels = [s.label for s in first.starts]
    assert labels[:2] == ["index order", "reversed order"]
    assert len(labels) == len(set(labels)) <= 5
    assert all(s.value >= s.initial_value and s.passes >= 1 for s in first.starts)
    assert first.value == max(s.value for s in first.starts)
    # the plan is a fixed point: started from it, no UAV's best response improves it
    fixed = plan_team_best_response(sc, "paper", orders=0, starts=[first.actions])
    given = fixed.starts[-1]
    assert given.label == "given start 0"
    assert (given.initial_value, given.value, given.passes, given.improvements) == (
        first.value, first.value, 1, 0)


def test_a_given_start_is_improved_and_the_team_model_may_be_given() -> None:
    sc = team_grid((3, 3), 6, -0.01, [(30, 30), (55, 5)], [(0, 0), (2, 2)], [(2, 0), (0, 2)])
    team = build_team_model(sc, "arrive")
    bumping = [[1] * 6, [0] * 6]  # UAV 0 rebounds at the edge, UAV 1 too: both fail
    plan = plan_team_best_response(team, orders=0, starts=[bumping])
    given = plan.starts[-1]
    assert given.initial_value == replay_team(team, bumping)[0]
    assert given.value > given.initial_value
    assert plan.formulation == "arrive"
    assert plan.to_json_dict()["trajectories"][0][0] == [0, 0]


def test_bad_arguments_are_refused() -> None:
    sc = team_grid((3, 3), 4, 0.0, [(30, 30)], [(0, 0), (2, 2)], [(2, 0), (0, 2)])
    team = build_team_model(sc, "paper")
    with pytest.raises(ValueError, match="orders"):
        plan_team_best_response(sc, orders=-1)
    with pytest.raises(ValueError, match="formulation"):
        plan_team_best_response(team, "arrive")
    with pytest.raises(ValueError, match=r"starts\[0\]: 1 action sequences for 2 UAVs"):
        plan_team_best_response(sc, starts=[[[0, 0]]])
    with pytest.raises(ValueError, match=r"0\.\.3"):
        replay_team(team, [[0, 4], [0]])
