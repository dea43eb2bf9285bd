"""The team's joint step: one UAV is the single-UAV MDP bit for bit; collisions by hand."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from tests.shared import two_uavs
from uavqirl.model.scenarios.scenario import Scenario
from uavqirl.model.teams.team import (
    ARRIVED,
    FAILED,
    FLYING,
    MAX_TEAM_USERS,
    build_team_model,
    new_buffers,
    served_rate,
    team_step,
)
from uavqirl.model.uav.env import UAVUplinkEnv
from uavqirl.multi import parallel_env


def grid_team(starts: Any, destinations: Any, cells: int = 5, boundary: float = -1.0,
              max_flight_s: float = 200.0, users: Any = ((50, 50), (10, 90))) -> Scenario:
    """A square of ``cells`` x ``cells`` cells of 20 m (V T), one UAV per start."""
    side = 20.0 * cells
    return Scenario.from_dict({
        "name": "team",
        "area": {"x_m": [0.0, side], "y_m": [0.0, side], "cells": [cells, cells]},
        "uav": {"altitude_m": 100.0, "speed_mps": 10.0, "slot_s": 2.0,
                "max_flight_s": max_flight_s, "start_m": [list(p) for p in starts],
                "destination_m": [list(p) for p in destinations]},
        "channel": {"carrier_hz": 2e9, "bandwidth_hz": 20e6},
        "rewards": {"boundary": boundary, "destination_factor": 10.0},
        "users": [{"position_m": list(p), "power_w": 1.0, "noise_w": 1.0,
                   "bandwidth_hz": 1e6} for p in users],
    })


def c(ix: int, iy: int) -> int:
    """Flat index of a cell of the 5 x 5 grid."""
    return ix * 5 + iy


THREE = grid_team([(10, 10), (30, 10), (50, 10)], [(90, 90), (70, 90), (50, 90)])
# 0 forward (+y), 1 backward (-y), 2 left (-x), 3 right (+x); UAV 2's destination is (2, 4)
UP, DOWN, LEFT, RIGHT = 0, 1, 2, 3
COLLISIONS = [
    # name, cells, statuses, actions, expected cells, expected rebounds, expected arrivals
    ("swap", [c(1, 1), c(2, 1), c(4, 4)], [0, 0, 0], [RIGHT, LEFT, LEFT],
     [c(1, 1), c(2, 1), c(3, 4)], [True, True, False], [False, False, False]),
    ("same target", [c(1, 1), c(3, 1), c(2, 3)], [0, 0, 0], [RIGHT, LEFT, DOWN],
     [c(1, 1), c(3, 1), c(2, 2)], [True, True, False], [False, False, False]),
    ("chain behind a UAV at the edge", [c(2, 2), c(3, 2), c(4, 2)], [0, 0, 0],
     [RIGHT, RIGHT, RIGHT], [c(2, 2), c(3, 2), c(4, 2)], [True, True, True],
     [False, False, False]),
    ("into cells being vacated", [c(1, 1), c(2, 1), c(3, 1)], [0, 0, 0], [RIGHT, RIGHT, UP],
     [c(2, 1), c(3, 1), c(3, 2)], [False, False, False], [False, False, False]),
    ("an arrived UAV occupies nothing", [c(1, 1), c(2, 1), c(0, 0)], [0, ARRIVED, 0],
     [RIGHT, LEFT, UP], [c(2, 1), c(2, 1), c(0, 1)], [False, False, False],
     [False, False, False]),
    ("a failed UAV occupies nothing", [c(1, 1), c(2, 1), c(0, 0)], [0, FAILED, 0],
     [RIGHT, LEFT, UP], [c(2, 1), c(2, 1), c(0, 1)], [False, False, False],
     [False, False, False]),
    ("arriving vacates the cell", [c(0, 0), c(2, 2), c(2, 3)], [0, 0, 0], [UP, UP, UP],
     [c(0, 1), c(2, 3), c(2, 4)], [False, False, False], [False, False, True]),
    ("two UAVs into one's destination: no arrival", [c(0, 0), c(1, 4), c(2, 3)], [0, 0, 0],
     [UP, RIGHT, UP], [c(0, 1), c(1, 4), c(2, 3)], [False, True, True],
     [False, False, False]),
    ("into a UAV that rebounds at the edge", [c(0, 0), c(1, 0), c(0, 4)], [0, 0, 0],
     [DOWN, LEFT, UP], [c(0, 0), c(1, 0), c(0, 4)], [True, True, True],
     [False, False, False]),
]


@pytest.mark.slow
@pytest.mark.parametrize(("name", "cells", "status", "actions", "want_cells", "want_rebound",
                          "want_arrived"), COLLISIONS, ids=[row[0] for row in COLLISIONS])
def test_collision_examples_worked_by_hand(name: str, cells: list[int], status: list[int],
                                           actions: list[int], want_cells: list[int],
                                           want_rebound: list[bool],
                                           want_arrived: list[bool]) -> None:
    team = build_team_model(THREE, "paper")
    out = new_buffers(3, len(THREE.users))
    st = np.array(status, np.int8)
    for compiled in (False, True):  # as Python and compiled: the same function
        if compiled:
            team.step(np.array(cells), st, 50, np.array(actions), out)
        else:
            team_step(team.arrays, np.array(cells), st, 50, np.array(actions), out,
                      np.random.default_rng(0))
        flying = st == FLYING
        assert list(out.cell[flying]) == list(np.array(want_cells)[flying])
        assert list(out.rebounded[flying]) == list(np.array(want_rebound)[flying])
        assert list(out.arrived) == want_arrived
        for j in range(3):
            if not flying[j]:
                assert out.reward[j] == 0.0
            elif want_arrived[j]:
                assert out.reward[j] == team.bonus
            elif want_rebound[j]:
                assert out.reward[j] == -1.0  # rewards.boundary, a collision included


def test_a_collision_rebound_can_fail_the_mission() -> None:
    """Under arrive, UAV 0 one step from home with one step left is blocked: it fails."""
    team = build_team_model(THREE, "arrive")
    out = new_buffers(3, len(THREE.users))
    # UAV 0 (home (4, 4)) at (4, 3) and UAV 1 (home (3, 4), where it is) both move into
    # (4, 4): both rebound. With 1 step left UAV 0 can no longer reach home: it fails; UAV 1 is
    # home-distance 0 and is truncated; UAV 2 (home (2, 4)) fails wherever it goes.
    cells = np.array([c(4, 3), c(3, 4), c(0, 0)])
    total, done, truncated = team.step(cells, np.zeros(3, np.int8), 1, np.array([UP, RIGHT, UP]),
                                       out)
    assert list(out.rebounded) == [True, True, False]
    assert list(out.status) == [FAILED, FLYING, FAILED]
    assert list(out.reward) == [-team.bonus, -1.0, -team.bonus]
    assert not done
    assert truncated
    assert total == (-team.bonus + -1.0) + -team.bonus


def _association(rates: np.ndarray, cells: list[int], serving: list[int]) -> np.ndarray:
    """Plain loops: each user's serving UAV of highest rate, ties to the lower index."""
    out = np.full(rates.shape[1], -1)
    for k in range(rates.shape[1]):
        best = None
        for j in serving:
            if best is None or rates[cells[j], k] > best:
                best, out[k] = rates[cells[j], k], j
    return out


def test_association_and_rewards_against_plain_loops() -> None:
    users = [(x, y) for x in (5, 37, 71, 99) for y in (13, 50, 88)]
    team_sc = grid_team([(10, 10), (30, 10), (50, 10)], [(90, 90), (70, 90), (50, 90)],
                        users=users)
    team = build_team_model(team_sc, "paper", pair_table=False)  # associates every step
    rates = team_sc.user_rate_field().reshape(25, -1)
    out = new_buffers(3, len(users))
    rng = np.random.default_rng(7)
    checked = 0
    for _ in range(3000):
        cells = rng.choice(25, size=3, replace=False)
        acts = rng.integers(0, 4, size=3)
        team.step(cells, np.zeros(3, np.int8), 100, acts, out)
        serving = [j for j in range(3) if not out.rebounded[j] and not out.arrived[j]]
        assoc = _association(rates, list(out.cell), serving)
        assert list(out.serving) == list(assoc)
        for j in serving:
            want = np.sum(np.where(assoc == j, rates[out.cell[j]], 0.0))
            assert out.reward[j] == want
            checked += 1
    assert checked > 3000


def test_equal_rates_go_to_the_lower_index() -> None:
    """One user at the centre of (2, 2); UAVs in (1, 2) and (3, 2) are equally far."""
    team_sc = grid_team([(10, 10), (30, 10)], [(90, 90), (70, 90)], users=[(50, 50)])
    team = build_team_model(team_sc, "paper", pair_table=False)
    out = new_buffers(2, 1)
    for order in ([c(0, 2), c(4, 2)], [c(4, 2), c(0, 2)]):
        acts = np.array([RIGHT, LEFT] if order[0] == c(0, 2) else [LEFT, RIGHT])
        team.step(np.array(order), np.zeros(2, np.int8), 100, acts, out)
        assert out.serving[0] == 0
        assert out.reward[1] == 0.0
        assert out.reward[0] == team_sc.reward_field().ravel()[out.cell[0]]


@pytest.mark.parametrize("k", [*range(1, 40), 127, 128, 129, 255, 256, 257, 300, 1000, 1031,
                               4096, MAX_TEAM_USERS])
def test_served_rate_sums_as_numpy_sums_a_row(k: int) -> None:
    rng = np.random.default_rng(k)
    rates = rng.random((3, k)) * 10.0 ** rng.uniform(-9, 9, (3, k))
    everyone = np.zeros(k, np.int64)
    some = rng.integers(0, 2, k)
    for cell in range(3):
        assert served_rate(rates, cell, everyone, 0) == np.sum(rates, axis=-1)[cell]
        assert served_rate(rates, cell, some, 1) == np.sum(np.where(some == 1, rates[cell], 0.0))


@pytest.mark.parametrize("formulation", ["paper", "arrive"])
@pytest.mark.parametrize("scenario", ["paper-env1", "short"])
def test_one_uav_is_the_single_env_bit_for_bit(formulation: str, scenario: str) -> None:
    sc = (Scenario.load("paper-env1") if scenario == "paper-env1" else
          grid_team([(10, 10)], [(90, 90)], max_flight_s=24.0))
    single = UAVUplinkEnv(sc, formulation)
    team = parallel_env(sc, formulation)
    rng = np.random.default_rng(3)
    ends = set()
    for episode in range(30):
        obs1, _ = single.reset(seed=episode)
        obs, _ = team.reset(seed=episode)
        assert obs["uav_0"] == obs1
        while team.agents:
            a = int(rng.integers(4)) if episode % 3 else int(rng.integers(2)) * 3  # some drift
            o1, r1, term1, trunc1, info1 = single.step(a)
            o, r, term, trunc, info = team.step({"uav_0": a})
            assert (o["uav_0"], r["uav_0"], term["uav_0"], trunc["uav_0"]) == (
                o1, r1, term1, trunc1)
            assert info["uav_0"]["team_reward"] == r1
            for key in ("cell", "bumped", "arrived"):
                assert info["uav_0"][key] == info1[key]
            assert (term1 or trunc1) == (not team.agents)
        ends.add((term1, trunc1, info1["arrived"]))
    assert len(ends) >= 2  # the episodes end in more than one way


def two_sampled() -> Scenario:
    """A preset with sampled Rayleigh fading rewards, flown by two UAVs."""
    return two_uavs("urban-env1-rayleigh-sampled")


@pytest.mark.parametrize("formulation", ["paper", "arrive"])
def test_one_uav_with_sampled_fading_is_the_single_env_bit_for_bit(formulation: str) -> None:
    sc = Scenario.load("urban-env1-rayleigh-sampled")
    single = UAVUplinkEnv(sc, formulation)
    team = parallel_env(sc, formulation)
    rng = np.random.default_rng(5)
    for episode in range(3):
        single.reset(seed=episode)
        team.reset(seed=episode)
        while team.agents:
            a = int(rng.integers(4))
            _, r1, term1, trunc1, info1 = single.step(a)
            _, r, term, trunc, info = team.step({"uav_0": a})
            assert (r["uav_0"], term["uav_0"], trunc["uav_0"]) == (r1, term1, trunc1)
            if not info1["bumped"] and not term1:
                assert info["uav_0"]["rate_bps"] == info1["rate_bps"]


def test_sampled_fading_every_user_draws_and_served_users_send_at_the_drawn_rate() -> None:
    """Two serving UAVs: a plain loop over the users with a copy of the fading stream."""
    from uavqirl.model.world.fading import draw_link, link_rate

    sc = two_sampled()
    team = build_team_model(sc, "paper")
    assert team.arrays.pair_reward.shape[0] == 0  # association every step
    out = new_buffers(2, len(sc.users))
    rng = np.random.default_rng(9)
    stream = np.random.default_rng(17)
    for _ in range(200):
        cells = rng.choice(100, size=2, replace=False)
        acts = rng.integers(0, 4, size=2)
        replay = np.random.default_rng(17)
        replay.bit_generator.state = stream.bit_generator.state
        team.step(cells, np.zeros(2, np.int8), 100, acts, out, stream)
        want = [0.0, 0.0]
        for k in range(len(sc.users)):
            u, g = draw_link(team.arrays.fading, k, replay)
            j = out.serving[k]
            if j >= 0:
                want[j] += link_rate(team.arrays.fading, int(out.cell[j]), k, u, g)
        assert replay.bit_generator.state == stream.bit_generator.state
        for j in range(2):
            if not out.rebounded[j] and not out.arrived[j]:  # the serving UAVs
                assert out.reward[j] == want[j]


def test_the_planner_and_greedy_rollouts_use_the_expected_field() -> None:
    sc = two_sampled()
    team = build_team_model(sc, "paper")
    assert team.arrays.fading.sampled
    assert not team.expected().arrays.fading.sampled
    with pytest.raises(ValueError, match="fading stream"):
        team.step(team.starts, np.zeros(2, np.int8), 10, np.zeros(2, np.int64),
                  new_buffers(2, len(sc.users)))


@pytest.mark.parametrize("formulation", ["paper", "arrive"])
def test_the_pair_table_gives_the_rewards_of_associating_every_step(formulation: str) -> None:
    users = [(x, y) for x in (5, 37, 71, 99) for y in (13, 50, 88)]
    sc = grid_team([(10, 10), (30, 10), (50, 10)], [(90, 90), (70, 90), (50, 90)], users=users)
    looked_up = build_team_model(sc, formulation)
    associated = build_team_model(sc, formulation, pair_table=False)
    assert looked_up.arrays.pair_reward.shape == (625, 2)
    assert associated.arrays.pair_reward.shape == (0, 2)
    out_a, out_b = new_buffers(3, len(users)), new_buffers(3, len(users))
    rng = np.random.default_rng(11)
    for _ in range(3000):
        cells = rng.choice(25, size=3, replace=False)
        status = rng.choice(np.array([FLYING, FLYING, ARRIVED], np.int8), size=3)
        acts = rng.integers(0, 4, size=3)
        left = int(rng.integers(1, 12))
        ra = looked_up.step(cells, status, left, acts, out_a)
        rb = associated.step(cells, status, left, acts, out_b)
        assert ra == rb
        assert list(out_a.reward) == list(out_b.reward)
        assert list(out_a.cell) == list(out_b.cell)
        assert list(out_a.state) == list(out_b.state)


def test_four_uavs_rotating_round_a_block_all_move() -> None:
    """No two swap, no two share a target, none stays: the rule lets a rotation through."""
    four = grid_team([(10, 10), (30, 10), (50, 10), (70, 10)],
                     [(90, 90), (70, 90), (50, 90), (30, 90)])
    team = build_team_model(four, "paper")
    out = new_buffers(4, len(four.users))
    cells = np.array([c(1, 1), c(2, 1), c(2, 2), c(1, 2)])
    team.step(cells, np.zeros(4, np.int8), 50, np.array([RIGHT, UP, LEFT, DOWN]), out)
    assert list(out.cell) == [c(2, 1), c(2, 2), c(1, 2), c(1, 1)]
    assert not out.rebounded.any()
    # one UAV of the four stays (its move out of the area): the ring behind it rebounds
    cells = np.array([c(0, 0), c(1, 0), c(1, 1), c(0, 1)])
    team.step(cells, np.zeros(4, np.int8), 50, np.array([LEFT, LEFT, DOWN, DOWN]), out)
    assert out.rebounded.all()
