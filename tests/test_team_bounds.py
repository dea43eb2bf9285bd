"""The upper bounds on the team optimum against exact optima (two UAVs) and brute force (three)."""

from __future__ import annotations

from functools import cache
from typing import Any

import numpy as np
import pytest

from tests.shared import team_grid
from uavqirl.model.planners.planning import plan
from uavqirl.model.planners.team_bounds import (
    TeamBounds,
    per_user_bound,
    relaxed_team,
    serving_caps,
    team_upper_bound,
)
from uavqirl.model.planners.team_planning import plan_team
from uavqirl.model.teams.team import FLYING, TeamModel, build_team_model, new_buffers, team_step


def brute_force(team: TeamModel) -> float:
    """The best team return over every joint action sequence (the Python joint step).

    Exhaustive: every joint action of every flying UAV at every step, the search over the
    sequences remembering the best continuation of each (cells, statuses, steps left) already
    met (the same sequences, each continuation searched once).
    """
    u = team.n_uavs
    out = new_buffers(u, team.arrays.user_rates.shape[1])
    unused = np.random.default_rng(0)  # expected rewards: nothing is drawn

    @cache
    def best(cells: tuple[int, ...], status: tuple[int, ...], left: int) -> float:
        flying = [j for j in range(u) if status[j] == FLYING]
        top = -np.inf
        for code in range(4 ** len(flying)):
            actions = np.zeros(u, np.int64)
            for q, j in enumerate(flying):
                actions[j] = (code >> (2 * q)) & 3
            r, done, truncated = team_step(team.arrays, np.array(cells, np.int64),
                                           np.array(status, np.int8), left, actions, out,
                                           unused)
            if not (done or truncated):
                r += best(tuple(int(c) for c in out.cell),
                          tuple(int(s) for s in out.status), left - 1)
            top = max(top, r)
        return float(top)

    return best(tuple(int(c) for c in team.starts), (FLYING,) * u, team.max_steps)


def check_bounds(b: TeamBounds, optimum: float) -> None:
    """Each bound at or above the optimum, and the fields consistent."""
    assert b.per_uav >= optimum
    assert b.per_user >= optimum
    assert b.lagrangian >= optimum
    assert b.upper_bound == min(b.per_uav, b.per_user, b.lagrangian)
    assert b.lagrangian <= b.lagrangian_constant <= b.per_uav


@pytest.mark.parametrize("formulation", ["paper", "arrive"])
@pytest.mark.parametrize("seed", range(4))
def test_at_or_above_the_exact_two_uav_optimum_on_random_small_cases(formulation: str,
                                                                      seed: int) -> None:
    rng = np.random.default_rng(seed)
    cells = (4, 4) if seed % 2 else (5, 4)
    picks = rng.choice(cells[0] * cells[1], size=4, replace=False)
    flat = [(int(p) // cells[1], int(p) % cells[1]) for p in picks]
    users = [tuple(float(x) for x in rng.uniform(0, 20 * np.array(cells)))
             for _ in range(int(rng.integers(1, 4)))]
    steps = int(rng.integers(6, 11))
    boundary = float(rng.choice([0.0, -0.01, 0.02]))
    sc = team_grid(cells, steps, boundary, users, flat[:2], flat[2:])
    exact = plan_team(sc, "return", formulation).value
    b = team_upper_bound(sc, formulation, steps=40)
    check_bounds(b, exact)
    assert b.n_uavs == 2
    assert b.formulation == formulation


def test_at_or_above_the_two_uav_optimum_on_a_map_with_a_street_to_share() -> None:
    sc = team_grid((3, 2), 5, -0.01, [(30, 30), (55, 5)], [(0, 0), (2, 1)], [(2, 0), (0, 1)],
              buildings=[(1, 1)])
    for formulation in ("paper", "arrive"):
        check_bounds(team_upper_bound(sc, formulation, steps=40),
                     plan_team(sc, "return", formulation).value)


CORNERS = [(0, 0), (2, 2), (0, 2)]


@pytest.mark.parametrize("formulation", ["paper", "arrive"])
@pytest.mark.parametrize(("steps", "boundary", "users", "starts"), [
    pytest.param(3, 0.0, [(30, 30)], CORNERS, id="3 steps, one user"),
    pytest.param(4, -0.01, [(10, 50), (50, 10)], CORNERS, id="4 steps, two users"),
    pytest.param(4, 0.01, [(30, 10), (50, 50)], CORNERS, id="4 steps, rewarded rebounds"),
    # UAV 0 starts in the centre, where only a collision makes it stay: two UAVs aiming at
    # one cell both rebound, and a rebound pays far more than any rate
    pytest.param(3, 1.0, [(30, 30)], [(1, 1), (0, 0), (0, 2)], id="3 steps, stays pay"),
])
def test_at_or_above_brute_force_on_tiny_three_uav_cases(formulation: str, steps: int,
                                                         boundary: float, users: Any,
                                                         starts: Any) -> None:
    sc = team_grid((3, 3), steps, boundary, users, starts, [(2, 0), (0, 1), (2, 2)])
    team = build_team_model(sc, formulation)
    optimum = brute_force(team)
    b = team_upper_bound(team, steps=60)
    check_bounds(b, optimum)
    assert b.n_uavs == 3


def test_the_brute_force_sees_collisions() -> None:
    """Two UAVs that must pass each other in a one-cell corridor: the brute force (and the
    exact planner) earn less than the relaxed bound, so the check above can fail."""
    sc = team_grid((3, 1), 3, -1.0, [(30, 10)], [(0, 0), (2, 0)], [(2, 0), (0, 0)])
    team = build_team_model(sc, "paper")
    optimum = brute_force(team)
    assert optimum == pytest.approx(plan_team(sc, "return", "paper").value, rel=1e-12)
    b = team_upper_bound(team, steps=20)
    assert b.upper_bound > optimum + 0.5  # the UAVs cannot swap: each rebounds at least once


def test_lambda_zero_is_the_per_uav_bound_and_the_subgradient_is_one() -> None:
    sc = team_grid((4, 4), 8, -0.01, [(30, 30), (70, 10)], [(0, 0), (3, 3)], [(3, 0), (0, 3)])
    relaxed = relaxed_team(sc, "paper")
    ub0, grad0, values = relaxed.evaluate(np.zeros(2))
    b = team_upper_bound(sc, "paper", steps=20)
    assert ub0 == pytest.approx(b.per_uav, rel=1e-11)
    assert ub0 <= b.per_uav
    assert ub0 == pytest.approx(float(values.sum()), rel=1e-15)
    # the subgradient inequality UB(mu) >= UB(lam) + g . (mu - lam), at random points
    rng = np.random.default_rng(3)
    rmax = relaxed.rates.max(axis=0)
    for _ in range(20):
        lam = rng.uniform(0, 1, 2) * rmax
        ub, grad, _ = relaxed.evaluate(lam)
        for _ in range(5):
            mu = rng.uniform(0, 1, 2) * rmax
            assert relaxed.evaluate(mu)[0] >= ub + grad @ (mu - lam) - 1e-9 * abs(ub)
    # one multiplier per user and step, all rows equal: the same bound
    lam = 0.5 * rmax
    rows = np.tile(lam, (relaxed.max_steps + 1, 1))
    rows[0] = 0.0
    assert relaxed.evaluate(rows)[0] == pytest.approx(relaxed.evaluate(lam)[0], rel=1e-12)
    assert grad0.shape == (2,)


def test_the_per_user_bound_is_the_lagrangian_at_its_caps() -> None:
    """With lambda per user and step at the per-user bound's rates, UB is at most that bound."""
    sc = team_grid((4, 4), 8, 0.0, [(30, 30), (70, 10)], [(0, 0), (3, 3)], [(3, 0), (0, 3)])
    for formulation in ("paper", "arrive"):
        relaxed = relaxed_team(sc, formulation)
        caps = serving_caps(relaxed.team)
        ub, _, _ = relaxed.evaluate(caps)
        assert ub <= per_user_bound(relaxed.team) * (1 + 1e-12)
        assert caps[0].sum() == 0.0


@pytest.mark.parametrize("formulation", ["paper", "arrive"])
def test_one_uav_gets_its_exact_optimum(formulation: str) -> None:
    """No collision makes a lone UAV stay: its per-UAV bound is the one-UAV DP's optimum."""
    exact = plan("paper-env1", "return", formulation).value
    b = team_upper_bound("paper-env1", formulation, cuts=20, steps=0)
    assert exact <= b.upper_bound <= exact * (1 + 1e-9)
    assert b.per_uav == pytest.approx(exact, rel=1e-11)
    assert b.n_uavs == 1


@pytest.mark.slow
@pytest.mark.parametrize("formulation", ["paper", "arrive"])
@pytest.mark.parametrize(("preset", "gap"), [("team-paper-env1", 0.002),
                                             ("team-city-16", 0.002)])
def test_at_or_above_the_exact_optimum_of_the_two_uav_presets(preset: str, gap: float,
                                                              formulation: str) -> None:
    exact = plan_team(preset, "return", formulation).value
    b = team_upper_bound(preset, formulation)
    check_bounds(b, exact)
    assert b.upper_bound <= exact * (1 + gap)  # and close to it
    assert b.per_uav > 1.5 * exact  # the per-UAV bound alone is far above


def test_tables_over_the_memory_limit_are_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    from uavqirl.model import limits
    from uavqirl.model.planners.team_bounds import bounds_bytes

    sc = team_grid((4, 4), 8, 0.0, [(30, 30)], [(0, 0), (3, 3)], [(3, 0), (0, 3)])
    assert bounds_bytes(16, 8, 1) < 10_000
    team = build_team_model(sc, "paper")  # built first: its own check passes
    monkeypatch.setenv(limits.MEMORY_LIMIT_ENV, "1KB")
    with pytest.raises(limits.MemoryLimitError, match="team bounds"):
        team_upper_bound(team)
