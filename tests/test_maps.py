"""City maps: the PNG convention, the [map] keys, blocked cells and rebounds, breadth-first
distances, and the planner, the environment and the learners on a map.

References are independent of the code: pixels written with Pillow directly, an all-pairs
shortest path by repeated relaxation, rebounds read off the map's cell lists, and every action
sequence (or every rebound-free walk) flown over the map in plain Python.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from PIL import Image

from uavqirl.agents import get_algorithm
from uavqirl.model.planners.planning import best_shortest_path_esutr, plan
from uavqirl.model.scenarios.scenario import Scenario, ScenarioError
from uavqirl.model.uav.mdp import ACTION_DELTAS, build_model
from uavqirl.model.world import maps

SIDE_M = 20.0


def centre(cell: tuple[int, int]) -> list[float]:
    return [(cell[0] + 0.5) * SIDE_M, (cell[1] + 0.5) * SIDE_M]


def map_data(cells: tuple[int, int] = (5, 3), start: tuple[int, int] = (0, 0),
             dest: tuple[int, int] = (4, 2), max_steps: int = 12,
             map_table: dict[str, Any] | None = None, boundary: float = 0.0,
             formulation: str = "paper", users: list[list[float]] | None = None,
             altitude_m: float = 100.0) -> dict[str, Any]:
    """A scenario mapping on a small non-square grid (free-space channel, LoS everywhere)."""
    n1, n2 = cells
    data: dict[str, Any] = {
        "name": "map-test",
        "area": {"x_m": [0.0, SIDE_M * n1], "y_m": [0.0, SIDE_M * n2], "cells": [n1, n2]},
        "uav": {"altitude_m": altitude_m, "speed_mps": 10.0, "slot_s": 2.0,
                "max_flight_s": 2.0 * max_steps, "start_m": centre(start),
                "destination_m": centre(dest)},
        "channel": {"carrier_hz": 2e9, "bandwidth_hz": 10e6},
        "rewards": {"boundary": boundary},
        "mdp": {"formulation": formulation},
        "users": [{"position_m": p, "power_w": 1.0, "noise_w": 1e-12, "bandwidth_hz": 1e6}
                  for p in (users or [[10.0, 50.0], [90.0, 10.0]])],
    }
    if map_table is not None:
        data["map"] = map_table
    return data


WALL = {"buildings": [[2, 0], [2, 1]], "no_fly": [[4, 0]]}  # a wall with a gap at (2, 2)


def blocked_set(table: dict[str, Any], altitude_m: float = 100.0) -> set[tuple[int, int]]:
    """The blocked cells read off the cell lists: no-fly, and buildings not lower than H."""
    height = table.get("building_height_m", math.inf)
    out = {tuple(c) for c in table.get("no_fly", [])}
    if height >= altitude_m:
        out |= {tuple(c) for c in table.get("buildings", [])}
    return out  # type: ignore[return-value]


# ---------------------------------------------------------------------------------------------
# PNG convention
# ---------------------------------------------------------------------------------------------
def test_read_png_is_north_up_with_x_along_columns(tmp_path: Path) -> None:
    # A 5 x 3 image (width N1 = 5, height N2 = 3): pixel (row r, column c) is cell (c, 2 - r).
    pixels = np.zeros((3, 5, 3), dtype=np.uint8)
    pixels[0, 1] = (200, 0, 0)  # top row, column 1: cell (1, 2), no-fly
    pixels[2, 4] = (0, 7, 0)  # bottom row, column 4: cell (4, 0), building
    pixels[1, 0] = (0, 0, 1)  # middle row, column 0: cell (0, 1), landing
    pixels[0, 3] = (255, 255, 0)  # yellow: a building in a no-fly zone, cell (3, 2)
    path = tmp_path / "m.png"
    Image.fromarray(pixels, mode="RGB").save(path)
    city = maps.read_png(path, (5, 3))
    assert city.cells == (5, 3)
    assert sorted(map(tuple, np.argwhere(city.no_fly))) == [(1, 2), (3, 2)]
    assert sorted(map(tuple, np.argwhere(city.buildings))) == [(3, 2), (4, 0)]
    assert sorted(map(tuple, np.argwhere(city.landing))) == [(0, 1)]
    assert city.building_height_m is None


def test_png_bytes_round_trip_and_pixels(tmp_path: Path) -> None:
    city = maps.CityMap.from_cells((4, 2), buildings=[[0, 0], [3, 1]], no_fly=[[1, 1]],
                                   landing=[[2, 0]])
    path = tmp_path / "w.png"
    path.write_bytes(maps.png_bytes(city))
    assert maps.read_png(path, (4, 2)) == city
    with Image.open(path) as image:
        assert image.size == (4, 2)
        rgb = np.asarray(image.convert("RGB"))
    assert tuple(rgb[1, 0]) == (0, 255, 0)  # cell (0, 0): bottom-left, green
    assert tuple(rgb[0, 3]) == (0, 255, 0)  # cell (3, 1): top-right
    assert tuple(rgb[0, 1]) == (255, 0, 0)  # cell (1, 1)
    assert tuple(rgb[1, 2]) == (0, 0, 255)  # cell (2, 0)
    assert not list(tmp_path.glob(".*"))  # no temporary left behind


def test_wrong_image_size_names_both_sizes(tmp_path: Path) -> None:
    Image.new("RGB", (3, 5)).save(tmp_path / "m.png")
    with pytest.raises(ValueError, match=r"3 x 5 pixels .* 5 x 3 cells"):
        maps.read_png(tmp_path / "m.png", (5, 3))


def test_blocked_depends_on_the_height() -> None:
    city = maps.CityMap.from_cells((3, 1), buildings=[[0, 0]], no_fly=[[2, 0]],
                                   building_height_m=50.0)
    assert city.blocked(40.0).tolist() == [[True], [False], [True]]
    assert city.blocked(50.0).tolist() == [[True], [False], [True]]  # h >= H blocks
    assert city.blocked(60.0).tolist() == [[False], [False], [True]]
    tall = maps.CityMap.from_cells((3, 1), buildings=[[0, 0]])
    assert tall.blocked(1e6).tolist() == [[True], [False], [False]]


# ---------------------------------------------------------------------------------------------
# [map] keys
# ---------------------------------------------------------------------------------------------
def test_image_and_lists_give_the_same_scenario(tmp_path: Path) -> None:
    pixels = np.zeros((3, 5, 3), dtype=np.uint8)
    for ix, iy in WALL["buildings"]:
        pixels[2 - iy, ix, 1] = 255
    for ix, iy in WALL["no_fly"]:
        pixels[2 - iy, ix, 0] = 255
    Image.fromarray(pixels, mode="RGB").save(tmp_path / "city.png")
    (tmp_path / "s.toml").write_text(
        Scenario.from_dict(map_data(map_table=WALL)).to_toml().split("[map]")[0]
        + '[map]\nimage = "city.png"\n', encoding="utf-8")
    from_image = Scenario.load(tmp_path / "s.toml")
    from_lists = Scenario.from_dict(map_data(map_table=WALL))
    assert from_image.city_map == from_lists.city_map
    # an image map is written as its inline lists: the file stands alone
    assert from_image.to_dict()["map"] == {"buildings": [[2, 0], [2, 1]], "no_fly": [[4, 0]]}
    assert Scenario.from_toml(from_image.to_toml()) == from_image


def test_to_toml_round_trip_with_height_and_landing() -> None:
    table = {**WALL, "landing": [[0, 0], [4, 2]], "building_height_m": 30.0}
    s = Scenario.from_dict(map_data(map_table=table))
    back = Scenario.from_toml(s.to_toml())
    assert back == s
    assert hash(back) == hash(s)
    assert back.city_map is not None
    assert back.city_map.building_height_m == 30.0
    assert back.to_dict()["map"] == table


def test_no_map_means_no_map_table() -> None:
    s = Scenario.from_dict(map_data())
    assert s.city_map is None
    assert "map" not in s.to_dict()
    assert s.free_cells().all()
    assert Scenario.from_dict(map_data(map_table={})).city_map is None


@pytest.mark.parametrize(("table", "key", "fragment"), [
    ({"buildings": [[5, 0]]}, "map.buildings[0]",
     "[5, 0]: outside the grid (ix in 0..4, iy in 0..2)"),
    ({"no_fly": [[0, -1]]}, "map.no_fly[0]", "outside the grid"),
    ({"landing": [[1, 2, 3]]}, "map.landing[0]", "must be a cell [ix, iy]"),
    ({"buildings": "x"}, "map.buildings", "must be a list of cells"),
    ({"image": "a.png", "buildings": []}, "map.image", "not both"),
    ({"building_height_m": 0}, "map.building_height_m", "must be > 0"),
    ({"image": "missing.png"}, "map.image", "cannot read the image"),
    ({"colour": 1}, "map.colour", "unknown key"),
])
def test_bad_map_keys_are_one_line_errors(table: dict[str, Any], key: str, fragment: str
                                          ) -> None:
    with pytest.raises(ScenarioError) as err:
        Scenario.from_dict(map_data(map_table=table), source="f.toml")
    assert err.value.key == key
    assert fragment in str(err.value)
    assert "\n" not in str(err.value)


def test_image_of_the_wrong_size_in_a_scenario(tmp_path: Path) -> None:
    Image.new("RGB", (3, 5)).save(tmp_path / "small.png")
    path = tmp_path / "s.toml"
    path.write_text(Scenario.from_dict(map_data()).to_toml() + '[map]\nimage = "small.png"\n',
                    encoding="utf-8")
    with pytest.raises(ScenarioError, match=r"map.image = \"small.png\": the image is 3 x 5 "
                       r"pixels .* 5 x 3 cells"):
        Scenario.load(path)


@pytest.mark.parametrize(("changes", "key", "fragment"), [
    ({"start": (2, 0)}, "uav.start_m", "cell [2, 0], which is blocked by a building"),
    ({"dest": (4, 0)}, "uav.destination_m", "blocked by a no-fly zone"),
    ({"map_table": {"buildings": [[2, 0], [2, 1], [2, 2]]}}, "uav.destination_m",
     "cannot be reached from the start"),
    # Manhattan distance 6, but 8 steps around the wall
    ({"map_table": {"buildings": [[2, 0], [2, 1]]}, "dest": (4, 0), "max_steps": 7},
     "uav.max_flight_s", "8 steps from the start through free cells"),
])
def test_flight_rules_on_a_map(changes: dict[str, Any], key: str, fragment: str) -> None:
    args: dict[str, Any] = {"map_table": WALL, **changes}
    with pytest.raises(ScenarioError) as err:
        Scenario.from_dict(map_data(**args))
    assert err.value.key == key
    assert fragment in str(err.value)


def test_a_low_building_is_free_and_blocks_no_start() -> None:
    s = Scenario.from_dict(map_data(start=(2, 0), map_table={
        **WALL, "building_height_m": 99.0}))
    assert s.free_cells()[2, 0]
    assert not s.free_cells()[4, 0]


def test_los_map_needs_a_map_and_an_nlos_model() -> None:
    data = map_data()
    data["channel"]["los"] = "map"
    with pytest.raises(ScenarioError, match=r'channel.los = "map": needs a \[map\]'):
        Scenario.from_dict(data)
    data["map"] = WALL
    with pytest.raises(ScenarioError, match="has no NLoS path loss"):
        Scenario.from_dict(data)


# ---------------------------------------------------------------------------------------------
# Breadth-first distance
# ---------------------------------------------------------------------------------------------
def relaxed_distances(free: np.ndarray, target: tuple[int, int]) -> np.ndarray:
    """All distances to ``target`` by relaxing d(c) = 1 + min over free neighbours until fixed."""
    n1, n2 = free.shape
    inf = 10 ** 9
    d = np.full((n1, n2), inf)
    if free[target]:
        d[target] = 0
    changed = True
    while changed:
        changed = False
        for ix, iy in itertools.product(range(n1), range(n2)):
            if not free[ix, iy]:
                continue
            for dx, dy in ACTION_DELTAS:
                jx, jy = ix + dx, iy + dy
                if 0 <= jx < n1 and 0 <= jy < n2 and d[jx, jy] + 1 < d[ix, iy]:
                    d[ix, iy] = d[jx, jy] + 1
                    changed = True
    return np.where(d >= inf, maps.UNREACHABLE, d)


@pytest.mark.parametrize("seed", range(8))
def test_bfs_matches_relaxation(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n1, n2 = int(rng.integers(1, 9)), int(rng.integers(1, 9))
    free = rng.random((n1, n2)) > 0.35
    target = (int(rng.integers(n1)), int(rng.integers(n2)))
    got = maps.bfs_distance(free, target)
    assert got.shape == (n1, n2)
    np.testing.assert_array_equal(got, relaxed_distances(free, target))


def test_bfs_on_an_open_grid_is_manhattan() -> None:
    free = np.ones((6, 4), dtype=bool)
    d = maps.bfs_distance(free, (1, 3))
    assert d[5, 0] == 4 + 3
    assert d[1, 3] == 0
    np.testing.assert_array_equal(d, relaxed_distances(free, (1, 3)))


def test_model_distance_goes_around_the_wall() -> None:
    s = Scenario.from_dict(map_data(map_table=WALL, formulation="arrive", dest=(4, 1)))
    m = build_model(s)
    d = m.distance.reshape(s.cells)
    assert d[0, 0] == 7  # up to the gap at (2, 2), across, down: Manhattan would say 5
    assert d[2, 0] == maps.UNREACHABLE
    assert d[4, 0] == maps.UNREACHABLE
    np.testing.assert_array_equal(d, relaxed_distances(s.free_cells(), s.destination_cell))


# ---------------------------------------------------------------------------------------------
# Rebounds: model, environment, learners
# ---------------------------------------------------------------------------------------------
def expected_move(cells: tuple[int, int], blocked: set[tuple[int, int]],
                  cell: tuple[int, int], action: int) -> tuple[tuple[int, int], bool]:
    dx, dy = ACTION_DELTAS[action]
    nxt = (cell[0] + dx, cell[1] + dy)
    if not (0 <= nxt[0] < cells[0] and 0 <= nxt[1] < cells[1]) or nxt in blocked:
        return cell, True
    return nxt, False


def test_model_rebounds_into_blocked_cells() -> None:
    s = Scenario.from_dict(map_data(map_table=WALL, boundary=-0.5))
    m = build_model(s)
    blocked = blocked_set(WALL)
    field = s.reward_field()
    free_max = max(float(field[c]) for c in np.ndindex(*s.cells) if c not in blocked)
    assert m.bonus == pytest.approx(10 * free_max, rel=1e-15)
    for cell in np.ndindex(*s.cells):
        for a in range(4):
            nxt, bumped = expected_move(s.cells, blocked, cell, a)
            flat = s.flat(cell)
            assert m.next_cell[flat, a] == s.flat(nxt)
            assert m.bumped[flat, a] == bumped
            if bumped:
                assert m.reward[flat, a] == -0.5


def test_env_rebounds_off_a_building() -> None:
    s = Scenario.from_dict(map_data(start=(1, 0), map_table=WALL, boundary=-0.25))
    env = gym.make("uavqirl/UAVUplink-v0", scenario=s)
    env.reset(seed=0)
    _, reward, terminated, truncated, info = env.step(3)  # right, into the building (2, 0)
    assert info["cell"] == [1, 0]
    assert info["bumped"]
    assert reward == -0.25
    assert not terminated
    assert not truncated
    _, _, _, _, info = env.step(0)  # forward to (1, 1): free
    assert info["cell"] == [1, 1]
    assert not info["bumped"]


@pytest.mark.parametrize("algorithm", ["qirl", "qirl-grover", "qlearning-egreedy",
                                       "qlearning-boltzmann"])
@pytest.mark.parametrize("formulation", ["paper", "arrive"])
def test_learners_never_enter_a_blocked_cell(algorithm: str, formulation: str) -> None:
    s = Scenario.from_dict(map_data(map_table=WALL, formulation=formulation, max_steps=14))
    m = build_model(s)
    blocked = blocked_set(WALL)
    agent = get_algorithm(algorithm)(m, None, np.random.default_rng(5))
    into_blocked = 0
    for _ in range(30):
        _, trace = agent.learn_traced()
        for cell, action, nxt, bumped in zip(trace.column("cell"), trace.column("action"),
                                             trace.column("next_cell"), trace.column("bumped"),
                                             strict=True):
            want, want_bumped = expected_move(s.cells, blocked, s.unflat(int(cell)), int(action))
            assert s.unflat(int(nxt)) == want
            assert bool(bumped) == want_bumped
            dx, dy = ACTION_DELTAS[int(action)]
            x, y = s.unflat(int(cell))
            into_blocked += (x + dx, y + dy) in blocked
    assert into_blocked > 0  # the learners did try the buildings


# ---------------------------------------------------------------------------------------------
# The exact planner on a tiny map against brute force over the map itself
# ---------------------------------------------------------------------------------------------
def brute_force_return_on_map(s: Scenario, blocked: set[tuple[int, int]], arrive: bool
                              ) -> float:
    """Every action sequence flown over the map in plain Python (rules of docs/maps.md)."""
    field = s.reward_field()
    dest = s.destination_cell
    free_max = max(float(field[c]) for c in np.ndindex(*s.cells) if c not in blocked)
    bonus = s.destination_factor * free_max
    dist = relaxed_distances(s.free_cells(), dest)
    best = -math.inf

    def fly(cell: tuple[int, int], left: int, total: float) -> None:
        nonlocal best
        for a in range(4):
            nxt, bumped = expected_move(s.cells, blocked, cell, a)
            r = s.boundary if bumped else (bonus if nxt == dest else float(field[nxt]))
            if not bumped and nxt == dest:
                best = max(best, total + r)
                continue
            if arrive and left - 1 < dist[nxt]:
                best = max(best, total - bonus)
                continue
            if left - 1 == 0:
                best = max(best, total + r)
                continue
            fly(nxt, left - 1, total + r)

    fly(s.start_cell, s.max_steps, 0.0)
    return best


def walks_on_map(s: Scenario, blocked: set[tuple[int, int]]) -> list[list[tuple[int, int]]]:
    out: list[list[tuple[int, int]]] = []
    dest = s.destination_cell

    def walk(path: list[tuple[int, int]]) -> None:
        if path[-1] == dest:
            out.append(list(path))
            return
        if len(path) - 1 == s.max_steps:
            return
        for a in range(4):
            nxt, bumped = expected_move(s.cells, blocked, path[-1], a)
            if not bumped:
                path.append(nxt)
                walk(path)
                path.pop()

    walk([s.start_cell])
    return out


TINY = {"buildings": [[1, 0], [1, 1]], "no_fly": [[3, 1]]}  # on 4 x 3: 7 steps around


@pytest.mark.parametrize("formulation", ["paper", "arrive"])
@pytest.mark.parametrize("boundary", [0.0, -1e-3])
def test_planner_return_matches_brute_force_on_a_map(formulation: str, boundary: float) -> None:
    s = Scenario.from_dict(map_data(cells=(4, 3), dest=(3, 0), max_steps=8, map_table=TINY,
                                    formulation=formulation, boundary=boundary))
    p = plan(s, "return")
    want = brute_force_return_on_map(s, blocked_set(TINY), formulation == "arrive")
    assert math.isclose(p.value, want, rel_tol=1e-12)
    assert not any(tuple(c) in blocked_set(TINY) for c in p.trajectory)


def test_planner_esutr_and_shortest_path_match_the_walks() -> None:
    s = Scenario.from_dict(map_data(cells=(4, 3), dest=(3, 0), max_steps=9, map_table=TINY))
    walks = walks_on_map(s, blocked_set(TINY))
    field = s.reward_field()

    def esutr(w: list[tuple[int, int]]) -> float:
        return sum(float(field[c]) for c in w[1:]) / (len(w) - 1)

    assert math.isclose(plan(s, "esutr").value, max(map(esutr, walks)), rel_tol=1e-12)
    fewest = min(len(w) - 1 for w in walks)
    assert fewest == 7  # up the left column, across the top, down the third column
    shortest = best_shortest_path_esutr(s)
    assert shortest.steps == fewest
    best_short = max(esutr(w) for w in walks if len(w) - 1 == fewest)
    assert math.isclose(shortest.value, best_short, rel_tol=1e-12)


# ---------------------------------------------------------------------------------------------
# Random layouts (sweeps) on a map
# ---------------------------------------------------------------------------------------------
def test_random_layouts_place_users_in_free_cells_only() -> None:
    from uavqirl.experiments.sweeps.sweepfile import random_layouts

    table = {"buildings": [[1, 0], [1, 1], [2, 1], [3, 1]], "no_fly": [[4, 0]]}
    base = Scenario.from_dict(map_data(map_table=table))
    blocked = blocked_set(table)
    layouts = random_layouts(base, 4, 30, seed=3)
    cells = [s.cell_of(u.position_m) for s in layouts for u in s.users]
    assert len(cells) == 120
    assert not set(cells) & blocked
    assert len(set(cells)) > 5  # spread over the free cells
    assert all(s.city_map == base.city_map for s in layouts)
    # the same draws as on the open field wherever the first draw was free
    open_field = random_layouts(Scenario.from_dict(map_data()), 4, 30, seed=3)
    kept = [(a.position_m, b.position_m) for s, t in zip(layouts, open_field, strict=True)
            for a, b in zip(s.users, t.users, strict=True)
            if s.cell_of(b.position_m) not in blocked]
    assert kept
    assert all(a == b for a, b in kept)


def test_a_scenario_with_a_map_pickles() -> None:
    import pickle

    s = Scenario.from_dict(map_data(map_table={**WALL, "building_height_m": 120.0}))
    back = pickle.loads(pickle.dumps(s))
    assert back == s
    assert hash(back) == hash(s)
    assert back.city_map is not None
    assert not back.city_map.buildings.flags.writeable
    np.testing.assert_array_equal(back.free_cells(), s.free_cells())


@pytest.mark.parametrize("formulation", ["paper", "arrive"])
def test_planner_matches_the_shared_brute_force_on_a_map(formulation: str) -> None:
    from tests.test_planning import brute_force_return, memo_return

    s = Scenario.from_dict(map_data(cells=(4, 3), dest=(3, 0), max_steps=8, map_table=TINY,
                                    formulation=formulation, boundary=-2e-4))
    m = build_model(s)
    assert math.isclose(plan(s, "return").value, brute_force_return(m), rel_tol=1e-12)
    assert math.isclose(memo_return(m), brute_force_return(m), rel_tol=1e-12)
