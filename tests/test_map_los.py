"""Geometric line of sight over a city map, on a non-square grid (6 x 4 cells of 20 m).

References: hand cases worked out on paper (a wall between, a corner touch, a user inside a
building, a building lower than the UAV, a roof edge touch) and a dense-sampling
implementation written here in metres, bracketed: a link the sampling finds blocked with
every building shrunk (squares by 1 % of a cell, heights by 1 %) must be NLoS, and an NLoS link
must be found blocked with every building grown by as much.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from uavqirl.model.scenarios.scenario import Scenario, ScenarioError
from uavqirl.model.world import channel

N1, N2, SIDE = 6, 4, 20.0
H = 60.0


def scenario(users: list[list[float]], buildings: list[list[int]], height: float | None = None,
             model: str = "al-hourani", los: str | None = None, altitude_m: float = H,
             start: tuple[int, int] = (0, 0), dest: tuple[int, int] = (5, 3)) -> Scenario:
    table: dict[str, Any] = {"buildings": buildings}
    if height is not None:
        table["building_height_m"] = height
    chan: dict[str, Any] = {"model": model, "carrier_hz": 2e9, "bandwidth_hz": 10e6}
    if model == "al-hourani":
        chan["environment"] = "urban"
    if los is not None:
        chan["los"] = los
    return Scenario.from_dict({
        "area": {"x_m": [0.0, N1 * SIDE], "y_m": [0.0, N2 * SIDE], "cells": [N1, N2]},
        "uav": {"altitude_m": altitude_m, "speed_mps": 10.0, "slot_s": 2.0,
                "max_flight_s": 200.0, "start_m": [(start[0] + 0.5) * SIDE,
                                                   (start[1] + 0.5) * SIDE],
                "destination_m": [(dest[0] + 0.5) * SIDE, (dest[1] + 0.5) * SIDE]},
        "channel": chan,
        "users": [{"position_m": p, "power_w": 0.1, "noise_psd_dbm_hz": -174.0,
                   "noise_figure_db": 9.0, "bandwidth_hz": 1e6} for p in users],
        "map": table,
    })


def los_of(users: list[list[float]], buildings: list[list[int]], height: float | None = None,
           altitude_m: float = H) -> np.ndarray:
    return scenario(users, buildings, height, altitude_m=altitude_m).los()


# ---------------------------------------------------------------------------------------------
# Hand cases
# ---------------------------------------------------------------------------------------------
def test_a_wall_between_blocks_and_a_line_past_it_does_not() -> None:
    # building (2, 1): x in [40, 60], y in [20, 40]; UAV over cell (0, 1) = (10, 30)
    los = los_of([[90.0, 30.0], [90.0, 70.0]], [[2, 1]])
    assert los.shape == (N1, N2, 2)
    assert not los[0, 1, 0]  # along y = 30, straight through the building
    assert los[0, 1, 1]  # at x = 40 the line is at y = 45, above the building's y = 40
    assert los[4, 1, 0]  # right of the building, nothing between


def test_a_corner_touch_is_not_blocked() -> None:
    # UAV over (1, 1) = (30, 30), user at (50, 10): the line passes exactly through the
    # building's corner (40, 20) with the building on one side only.
    los = los_of([[50.0, 10.0], [50.5, 10.0], [49.5, 10.0]], [[2, 1]])
    assert los[1, 1, 0]  # the touch
    assert not los[1, 1, 1]  # half a metre further: at x = 40 the line is at y = 20.24
    assert los[1, 1, 2]  # half a metre nearer: at x = 40 it is at y = 19.74, below the corner


def test_a_user_inside_a_building_is_nlos_from_everywhere() -> None:
    los = los_of([[50.0, 30.0], [5.0, 75.0]], [[2, 1]], height=30.0)
    assert not los[:, :, 0].any()  # also from straight above, and from over the building
    assert los[:, :, 1].sum() > 0


def test_a_building_lower_than_the_uav() -> None:
    users = [[90.0, 30.0], [115.0, 30.0], [110.0, 30.0]]
    # h = 30 under H = 60: the line from (10, 30) to (90, 30) is at 60 (1 - t) with t in
    # (0.375, 0.625) over the building, below 30 for t > 0.5: blocked.
    low = los_of(users, [[2, 1]], height=30.0)
    assert not low[0, 1, 0]
    assert low[0, 1, 1]  # to (115, 30): over the building t < 50/105, height > 31.4
    assert low[0, 1, 2]  # to (110, 30): leaves the square at exactly 30 m, a roof-edge touch
    # h = 20: the line never dips below 22.5 m over the building
    assert los_of(users, [[2, 1]], height=20.0)[0, 1, 0]
    # a UAV over the low building itself sees past it
    assert low[2, 1, 1]
    # without a height the building is unbounded: every line through it is blocked
    assert not los_of(users, [[2, 1]])[0, 1, 1]


def test_adjacent_buildings_leave_no_gap() -> None:
    # buildings (2, 1) and (2, 2) share the face y = 40; a line crossing it obliquely is
    # blocked on both sides; the UAV never flies over a grid line, so no line runs along it.
    los = los_of([[90.0, 50.0], [90.0, 40.0]], [[2, 1], [2, 2]])
    assert not los[0, 1, 0]
    assert not los[0, 1, 1]
    assert not los[0, 2, 1]


def test_the_map_is_not_transposed() -> None:
    # cell (4, 1) is a building: ix = 4 along x. A transposed map would have no cell (4, 1).
    los = los_of([[90.0, 30.0]], [[4, 1]])
    assert not los[:, :, 0].any()
    assert los_of([[30.0, 90.0 - 20.0]], [[4, 1]])[0, 3, 0]


# ---------------------------------------------------------------------------------------------
# Against dense sampling
# ---------------------------------------------------------------------------------------------
def sampled_los(s: Scenario, grow: float, samples: int = 20001) -> np.ndarray:
    """LoS by sampling t on [0, 1], in metres; squares grown by ``grow`` cells (shrunk if < 0)
    and heights scaled by (1 + grow)."""
    assert s.city_map is not None
    t = np.linspace(0.0, 1.0, samples)
    z = s.altitude_m * (1.0 - t)
    height = s.city_map.building_height_m
    h = math.inf if height is None else height * (1.0 + grow)
    squares = [(ix * SIDE - grow * SIDE, (ix + 1) * SIDE + grow * SIDE,
                iy * SIDE - grow * SIDE, (iy + 1) * SIDE + grow * SIDE)
               for ix, iy in np.argwhere(s.city_map.buildings)]
    out = np.ones((N1, N2, len(s.users)), dtype=bool)
    for i in range(N1):
        for j in range(N2):
            cx, cy = (i + 0.5) * SIDE, (j + 0.5) * SIDE
            for k, user in enumerate(s.users):
                px = cx + t * (user.position_m[0] - cx)
                py = cy + t * (user.position_m[1] - cy)
                for x0, x1, y0, y1 in squares:
                    if np.any((x0 < px) & (px < x1) & (y0 < py) & (py < y1) & (z < h)):
                        out[i, j, k] = False
                        break
    return out


@pytest.mark.parametrize("seed", range(6))
def test_los_matches_dense_sampling(seed: int) -> None:
    rng = np.random.default_rng(seed)
    buildings = [[int(ix), int(iy)] for ix, iy in np.argwhere(rng.random((N1, N2)) < 0.3)]
    users = [[float(rng.uniform(-10, N1 * SIDE + 10)), float(rng.uniform(-10, N2 * SIDE + 10))]
             for _ in range(5)]
    height = [None, 25.0, 45.0][seed % 3]
    free = {c for c in np.ndindex(N1, N2)  # buildings below H = 60 m are flown over
            if height is not None or list(c) not in buildings}
    start = min(free)
    reached, frontier = {start}, [start]  # a flood fill: the destination must be reachable
    while frontier:
        x, y = frontier.pop()
        for c in ((x + 1, y), (x - 1, y), (x, y + 1), (x, y - 1)):
            if c in free and c not in reached:
                reached.add(c)
                frontier.append(c)
    s = scenario(users, buildings, height, start=start, dest=max(reached - {start}))
    exact = s.los()
    strict = sampled_los(s, grow=-0.01)  # blocked here => blocked exactly
    lenient = sampled_los(s, grow=0.01)  # blocked exactly => blocked here
    assert np.all(exact <= strict)
    assert np.all(lenient <= exact)
    plain = sampled_los(s, grow=0.0, samples=4001)
    assert np.mean(plain == exact) > 0.97
    assert 0 < exact.sum() < exact.size  # both kinds of links occur


# ---------------------------------------------------------------------------------------------
# The map LoS mode in the rate
# ---------------------------------------------------------------------------------------------
def test_map_mode_is_the_default_over_buildings_and_picks_the_loss_per_link() -> None:
    users = [[90.0, 30.0], [90.0, 70.0]]
    s = scenario(users, [[2, 1]])
    assert s.los_mode == "map"
    assert s.channel_los is None
    los = s.los()
    params = s.channel_parameters
    model = channel.LOS_CHANNEL_MODELS["al-hourani"]
    uav = np.array([[(i + 0.5) * SIDE, (j + 0.5) * SIDE, H] for i in range(N1)
                    for j in range(N2)])
    gus = np.array([[*u, 0.0] for u in users])
    loss = np.where(los.reshape(-1, 2), model.los_db(uav, gus, 2e9, params),
                    model.nlos_db(uav, gus, 2e9, params))
    noise = s.users[0].noise_w
    want = 1e6 * np.log1p(0.1 / (noise * 10 ** (loss / 10))) / math.log(2)
    np.testing.assert_allclose(s.user_rate_field().reshape(-1, 2), want, rtol=1e-12)
    # written back, the default mode stays implicit; naming it gives the same scenario
    assert "los" not in s.to_dict()["channel"]
    assert scenario(users, [[2, 1]], los="map") == s


def test_los_under_the_other_modes() -> None:
    s = scenario([[90.0, 30.0]], [[2, 1]], los="los")
    assert s.los().all()
    with pytest.raises(ValueError, match="expected-path-loss"):
        scenario([[90.0, 30.0]], [[2, 1]], los="expected-path-loss").los()
    # a map without buildings keeps the model's default
    assert scenario([[90.0, 30.0]], []).los_mode == "expected-path-loss"
    # a model without an NLoS path loss keeps "los" over buildings
    assert scenario([[90.0, 30.0]], [[2, 1]], model="free-space").los_mode == "los"
    with pytest.raises(ScenarioError, match="has no NLoS path loss"):
        scenario([[90.0, 30.0]], [[2, 1]], model="free-space", los="map")
