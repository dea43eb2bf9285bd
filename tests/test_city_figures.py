"""Figures over a city map: every map figure draws the map, read back from the artists.

On a small non-square map (6 x 4 cells, so that a transposed layer cannot pass): every blocked
cell is covered by the map's layers in each figure kind (rate field, trajectories, seed visits,
policy maps) and no other cell is; no trajectory vertex and no policy arrow lies in a blocked
cell; the legend names each layer present; labels cover no marker. The environment's frames
and the text maps mark the same cells. Without a map nothing of the map is drawn.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from PIL import Image

from tests.cli_errors import assert_one_error_line
from tests.test_figures import by_gid, check_labels_cover_no_marker
from uavqirl import Scenario, train
from uavqirl.cli import app as cli
from uavqirl.model.planners.planning import plan
from uavqirl.model.uav import env as env_module
from uavqirl.reporting.figures import citymaps, plots
from uavqirl.reporting.figures.fieldmaps import field_norm
from uavqirl.reporting.figures.textmap import render_map

SIDE_M = 20.0
N1, N2 = 6, 4
WALL = [[2, 0], [2, 1], [2, 2]]  # a wall with a gap at (2, 3)
NO_FLY = [[4, 1], [4, 2]]
LANDING = [[0, 0], [0, 1], [5, 3]]
ALTITUDE_M = 100.0


def centre(cell: tuple[int, int]) -> tuple[float, float]:
    return ((cell[0] + 0.5) * SIDE_M, (cell[1] + 0.5) * SIDE_M)


def city(height_m: float | None = None, formulation: str = "paper",
         users: list[list[float]] | None = None) -> Scenario:
    """The 6 x 4 map: tall buildings (no height) or buildings of ``height_m``."""
    table: dict[str, Any] = {"buildings": WALL, "no_fly": NO_FLY, "landing": LANDING}
    if height_m is not None:
        table["building_height_m"] = height_m
    return Scenario.from_dict({
        "name": "city-test",
        "area": {"x_m": [0.0, SIDE_M * N1], "y_m": [0.0, SIDE_M * N2], "cells": [N1, N2]},
        "uav": {"altitude_m": ALTITUDE_M, "speed_mps": 10.0, "slot_s": 2.0,
                "max_flight_s": 2.0 * 16, "start_m": list(centre((0, 0))),
                "destination_m": list(centre((5, 3)))},
        "channel": {"carrier_hz": 2e9, "bandwidth_hz": 10e6},
        "mdp": {"formulation": formulation},
        "users": [{"position_m": p, "power_w": 1.0, "noise_w": 1e-12, "bandwidth_hz": 1e6}
                  for p in (users or [[50.0, 30.0], [70.0, 70.0], [110.0, 10.0]])],
        "map": table,
    })


def expected_layers(height_m: float | None) -> dict[str, set[tuple[int, int]]]:
    """The cells of each drawn layer, read off the lists: buildings blocked iff h >= H."""
    tall = height_m is None or height_m >= ALTITUDE_M
    walls = {(ix, iy) for ix, iy in WALL}
    return {"map-blocked": walls if tall else set(), "map-below": set() if tall else walls,
            "map-no-fly": {(ix, iy) for ix, iy in NO_FLY},
            "map-landing": {(ix, iy) for ix, iy in LANDING}}


def blocked_cells(height_m: float | None) -> set[tuple[int, int]]:
    layers = expected_layers(height_m)
    return layers["map-blocked"] | layers["map-no-fly"]


ALL_CELLS = [(ix, iy) for ix in range(N1) for iy in range(N2)]


def covered(ax: Axes, gid: str) -> set[tuple[int, int]]:
    """The cells whose centre the layer's patch contains (data coordinates)."""
    patches = by_gid(ax, gid)
    assert len(patches) <= 1, gid
    if not patches:
        return set()
    path = patches[0].get_path()
    return {c for c in ALL_CELLS if path.contains_point(centre(c))}


def outlined(ax: Axes, gid: str) -> set[tuple[int, int]]:
    """The cells a layer's border encloses: inside an odd number of its vertical edges left."""
    (lines,) = by_gid(ax, gid)
    edges = [seg for seg in lines.get_segments() if math.isclose(seg[0][0], seg[1][0])]
    inside = set()
    for cell in ALL_CELLS:
        x, y = centre(cell)
        crossings = sum(seg[0][0] < x and min(seg[0][1], seg[1][1]) < y < max(seg[0][1],
                                                                              seg[1][1])
                        for seg in edges)
        if crossings % 2:
            inside.add(cell)
    return inside


LEGEND_WORDS = {"map-blocked": "blocks flight", "map-below": "flown over",
                "map-no-fly": "no-fly zone", "map-landing": "landing zone"}


def check_map_panel(ax: Axes, height_m: float | None) -> None:
    """The panel draws exactly the expected layers, and every blocked cell is covered."""
    expected = expected_layers(height_m)
    for gid in ("map-blocked", "map-below", "map-no-fly"):
        assert covered(ax, gid) == expected[gid], (gid, ax.get_title())
    assert outlined(ax, "map-landing") == expected["map-landing"]
    assert covered(ax, "map-blocked") | covered(ax, "map-no-fly") == blocked_cells(height_m)


def legend_texts(fig: Figure) -> list[str]:
    legends = list(fig.legends) + [a.get_legend() for a in fig.axes if a.get_legend()]
    return [t.get_text() for legend in legends for t in legend.get_texts()]


def check_legend(fig: Figure, height_m: float | None) -> None:
    texts = " | ".join(legend_texts(fig))
    for gid, cells in expected_layers(height_m).items():
        assert (LEGEND_WORDS[gid] in texts) == bool(cells), (gid, texts)


def test_map_layers_from_the_lists() -> None:
    for height in (None, 150.0, 100.0, 50.0):
        layers = citymaps.map_layers(city(height))
        got = {gid: {(int(ix), int(iy)) for ix, iy in np.argwhere(layer)}
               for gid, layer in layers.items()}
        assert got == expected_layers(height), height
        assert all(layer.shape == (N1, N2) for layer in layers.values())


@pytest.mark.parametrize("height", [None, 50.0])
def test_rate_field_figure_covers_the_blocked_cells(height: float | None) -> None:
    s = city(height)
    fig = citymaps.rate_field_figure(s)
    (ax,) = [a for a in fig.axes if by_gid(a, "reward-field")]
    check_map_panel(ax, height)
    check_legend(fig, height)
    assert check_labels_cover_no_marker(fig, s) == len(s.users)


def map_runs(s: Scenario) -> tuple[pd.DataFrame, list[list[int]]]:
    """Two learners' greedy trajectories on the map (two seeds each), and the exact optimum."""
    rows = []
    for algorithm in ("qirl", "qlearning-egreedy"):
        for seed in (0, 1):
            result = train(s, algorithm, 40, seed=seed, checkpoint_every=None)
            rows.append({"algorithm": algorithm, "seed": seed, "quality": 0.5,
                         "reached": bool(result.greedy["reached_destination"]),
                         "trajectory": json.dumps(result.greedy["trajectory"])})
    optimum = [list(c) for c in plan(s, "return").trajectory]
    return pd.DataFrame(rows), optimum


@pytest.mark.parametrize("height", [None, 50.0])
def test_trajectories_and_visit_maps_draw_the_map(height: float | None) -> None:
    s = city(height)
    runs, optimum = map_runs(s)
    fig = plots.fig3_trajectories(s, runs, optimum)
    blocked = blocked_cells(height)
    panels = [a for a in fig.axes if by_gid(a, "reward-field") or
              any(str(c.get_gid()).startswith("seed-visits:") for c in a.get_children())]
    assert len(panels) == 5  # two trajectories, two visit maps, the optimum
    lines = 0
    for ax in panels:
        check_map_panel(ax, height)
        for artist in ax.get_lines():
            if str(artist.get_gid()).startswith("trajectory:"):
                lines += 1
                for x, y in zip(artist.get_xdata(), artist.get_ydata(), strict=True):
                    cell = (math.floor(x / SIDE_M), math.floor(y / SIDE_M))
                    assert cell not in blocked, (artist.get_gid(), cell)
    assert lines == 3
    check_legend(fig, height)
    assert check_labels_cover_no_marker(fig, s) >= 5 * len(s.users)


@pytest.mark.parametrize("formulation", ["paper", "arrive"])
def test_policy_map_arrows_on_free_cells_and_blocked_cells_drawn_as_blocked(
        formulation: str) -> None:
    s = city(None, formulation)
    n = s.n_cells
    rows = n if formulation == "paper" else 2 * n
    p = np.random.default_rng(3).dirichlet(np.ones(4), size=rows)
    visits = np.ones(rows, dtype=np.int64)
    visits[::5] = 0  # some states never visited
    fig = plots.qirl_policy_map(s, p, formulation, visits=visits)
    blocked = blocked_cells(None)
    parts = [ax for ax in fig.axes if by_gid(ax, "policy")]
    assert len(parts) == (1 if formulation == "paper" else 2)
    for part, ax in enumerate(parts):
        check_map_panel(ax, None)
        (quiver,) = by_gid(ax, "policy")
        arrows = {(math.floor(x / SIDE_M), math.floor(y / SIDE_M))
                  for x, y in quiver.get_offsets()}
        grey = set()
        for collection in by_gid(ax, "not-visited"):
            for path in collection.get_paths():
                x0, y0 = path.vertices.min(axis=0)
                grey.add((round(x0 / SIDE_M), round(y0 / SIDE_M)))
        never = {divmod(state, N2) for state in range(n) if visits[part * n + state] == 0}
        free = {c for c in ALL_CELLS if c not in blocked and c != s.destination_cell}
        assert arrows == free - never
        assert grey == free & never
    check_legend(fig, None)
    assert check_labels_cover_no_marker(fig, s) == len(parts) * len(s.users)


def test_env_frames_mark_the_map() -> None:
    s = city(None)
    env = env_module.UAVUplinkEnv(s, render_mode="rgb_array")
    env.reset(seed=0)
    frame = np.asarray(env.render())
    px = env_module.CELL_PX
    assert frame.shape == (N2 * px, N1 * px, 3)

    def tile(cell: tuple[int, int]) -> np.ndarray:
        row = (N2 - 1 - cell[1]) * px  # north up: the top row of pixels is iy = N2 - 1
        return frame[row:row + px, cell[0] * px:(cell[0] + 1) * px]

    users = {(2, 1), (3, 3), (5, 0)}  # a user's square is drawn over its cell
    for gid, colour in (("map-blocked", env_module.BLOCKED_RGB),
                        ("map-no-fly", env_module.NO_FLY_RGB)):
        for cell in expected_layers(None)[gid]:
            part = tile(cell)[:6] if cell in users else tile(cell)
            assert np.all(part == colour), cell
    map_colours = {env_module.BLOCKED_RGB, env_module.NO_FLY_RGB}
    for cell in ALL_CELLS:
        if cell not in blocked_cells(None):
            centre_px = tuple(int(v) for v in tile(cell)[px // 2 - 4, px // 2 - 4])
            assert centre_px not in map_colours, cell
    # the landing zone (0, 0)-(0, 1), the start's frame over (0, 0): blue on its outer
    # edges, not between its two cells
    assert np.all(tile((0, 1))[:2, 6:-6] == env_module.LANDING_RGB)
    assert not np.any(np.all(tile((0, 1))[-2:, 6:-6] == env_module.LANDING_RGB, axis=-1))
    assert np.all(tile((0, 1))[6:-6, -2:] == env_module.LANDING_RGB)  # (1, 1) is outside
    # a lower building is outlined, its inside left to the heat map
    low = env_module.UAVUplinkEnv(city(50.0), render_mode="rgb_array")
    low.reset(seed=0)
    frame = np.asarray(low.render())
    assert np.all(tile((2, 1))[0] == env_module.LOW_BUILDING_RGB)
    assert tuple(tile((2, 1))[px // 2, px // 2]) != env_module.LOW_BUILDING_RGB


def ansi_marks(s: Scenario) -> dict[tuple[int, int], str]:
    env = env_module.UAVUplinkEnv(s, render_mode="ansi")
    env.reset(seed=0)
    lines = str(env.render()).splitlines()[:N2]
    return {(ix, N2 - 1 - r): line[3 * ix + 1] for r, line in enumerate(lines)
            for ix in range(N1)}


def test_env_ansi_marks_the_map() -> None:
    marks = ansi_marks(city(None))
    users = {(2, 1), (3, 3), (5, 0)}
    for cell in ALL_CELLS:
        want = ("S" if cell == (0, 0) else "D" if cell == (5, 3) else "*" if cell in users
                else "X" if list(cell) in NO_FLY else "#" if list(cell) in WALL
                else "L" if list(cell) in LANDING else ".")
        assert marks[cell] == want, cell
    low = ansi_marks(city(50.0))
    assert low[(2, 0)] == "b"
    assert low[(2, 1)] == "*"


def test_text_map_marks_blocked_cells() -> None:
    s = city(None)
    lines = render_map(s)
    rows = {N2 - 1 - r: line.split("|")[1] for r, line in enumerate(lines[:N2])}
    width = len(rows[0]) // N1
    for ix, iy in ALL_CELLS:
        text = rows[iy][ix * width:(ix + 1) * width]
        if (ix, iy) in blocked_cells(None) and (ix, iy) != (2, 1):  # (2, 1) holds a user
            assert set(text) == {"/"}, (ix, iy, text)
        elif (ix, iy) not in blocked_cells(None):
            assert "/" not in text, (ix, iy, text)
    assert any(line.startswith("/ blocked") for line in lines)
    low = render_map(city(50.0))
    assert "/" in "".join(low[:N2])  # the no-fly cells only
    assert not any(line.startswith("/ blocked") for line in render_map(Scenario.load(
        "paper-env1")))


def test_no_map_draws_nothing_of_a_map(tiny: Scenario) -> None:
    assert citymaps.map_layers(tiny) == {}
    fig = citymaps.rate_field_figure(tiny)
    runs = pd.DataFrame([{"algorithm": "qirl", "seed": 0, "quality": 0.5, "reached": True,
                          "trajectory": json.dumps([[0, 2], [1, 2], [2, 2], [2, 1], [2, 0]])}])
    figures = [fig, plots.fig3_trajectories(tiny, runs, [[0, 2], [1, 2], [2, 2], [2, 1],
                                                         [2, 0]]),
               plots.qirl_policy_map(tiny, np.full((tiny.n_cells, 4), 0.25), "paper")]
    for figure in figures:
        for ax in figure.axes:
            gids = {str(a.get_gid()) for a in ax.get_children()}
            assert not any(g.startswith("map-") for g in gids), gids
        texts = " | ".join(legend_texts(figure))
        assert not any(word in texts for word in LEGEND_WORDS.values())
    frame = env_module.UAVUplinkEnv(tiny, render_mode="rgb_array")
    frame.reset(seed=0)
    colours = {tuple(int(v) for v in p) for p in np.asarray(frame.render()).reshape(-1, 3)}
    assert not colours & {env_module.BLOCKED_RGB, env_module.NO_FLY_RGB,
                          env_module.LANDING_RGB, env_module.LOW_BUILDING_RGB}


def test_user_numbers_stay_clear_of_the_stars_on_a_large_grid() -> None:
    s = Scenario.load("city-mixed-50")
    fig = citymaps.rate_field_figure(s)
    assert check_labels_cover_no_marker(fig, s) == len(s.users)


def test_scenario_show_figure(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    s = city(None)
    source = tmp_path / "city.toml"
    source.write_text(s.to_toml(), encoding="utf-8")
    out_png = tmp_path / "field.png"
    code = cli.main(["scenario", "show", str(source), "--figure", str(out_png)])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert out_png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert f"wrote {out_png}" in out
    assert "/ blocked cell" in out  # the text map beside it
    with Image.open(out_png) as image:
        assert image.size[0] > 300
    bad = tmp_path / "field.gif"
    code = cli.main(["scenario", "show", str(source), "--figure", str(bad)])
    out, err = capsys.readouterr()
    assert_one_error_line(code, out, err, "--figure", "field.gif", ".png")
    assert not bad.exists()
    missing = tmp_path / "nowhere" / "field.svg"
    code = cli.main(["scenario", "show", str(source), "--figure", str(missing)])
    out, err = capsys.readouterr()
    assert_one_error_line(code, out, err, "--figure", "does not exist")
    # a folder where no file can be created is refused up front, naming the path asked for
    code = cli.main(["scenario", "show", str(source), "--figure", "/proc/field.png"])
    out, err = capsys.readouterr()
    assert_one_error_line(code, out, err, "--figure /proc/field.png", "cannot write")
    assert ".tmp" not in err


def test_field_colour_scale_runs_over_the_free_cells(tiny: Scenario) -> None:
    field = tiny.reward_field()
    norm = field_norm(tiny)
    assert (norm.vmin, norm.vmax) == (float(field.min()), float(field.max()))  # open field
    s = city(None, users=[[50.0, 30.0]])  # the one user inside the wall: the peak is blocked
    field = s.reward_field()
    free = [field[c] for c in ALL_CELLS if c not in blocked_cells(None)]
    norm = field_norm(s)
    assert (norm.vmin, norm.vmax) == (min(free), max(free))
    assert (norm.vmin, norm.vmax) != (float(field.min()), float(field.max()))  # it matters here
