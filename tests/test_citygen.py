"""The city-layout generator, ``uavqirl map generate`` and the city presets.

References: the layouts' stated properties checked cell by cell (landing corners, streets,
connectivity by a flood fill written here), the shipped PNGs read with Pillow, and the
presets' users and links checked against the map.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from tests.cli_errors import assert_one_error_line
from uavqirl.cli import app as cli
from uavqirl.model.planners.planning import plan
from uavqirl.model.scenarios.scenario import Scenario, preset_names
from uavqirl.model.world import maps
from uavqirl.model.world.citygen import MAP_KINDS, generate_map

PRESETS = {"city-manhattan-32": ("manhattan", 32, 1), "city-mixed-50": ("mixed", 50, 2)}
PRESET_MAPS = Path(__file__).resolve().parents[1] / "src/uavqirl/model/scenarios/presets/maps"


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def flood(free: np.ndarray, start: tuple[int, int]) -> set[tuple[int, int]]:
    seen, todo = {start}, [start]
    while todo:
        x, y = todo.pop()
        for c in ((x + 1, y), (x - 1, y), (x, y + 1), (x, y - 1)):
            if 0 <= c[0] < free.shape[0] and 0 <= c[1] < free.shape[1] and free[c] \
                    and c not in seen:
                seen.add(c)
                todo.append(c)
    return seen


# ---------------------------------------------------------------------------------------------
# The generator
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", MAP_KINDS)
@pytest.mark.parametrize(("cells", "seed"), [((32, 32), 1), ((50, 50), 2), ((20, 13), 5),
                                              ((8, 8), 0)])
def test_layouts_keep_their_promises(kind: str, cells: tuple[int, int], seed: int) -> None:
    city = generate_map(kind, cells, seed)
    n1, n2 = cells
    assert city.cells == cells
    assert city.building_height_m is None
    corners = [(0, 0), (1, 0), (0, 1), (1, 1), (n1 - 1, n2 - 1), (n1 - 2, n2 - 1),
               (n1 - 1, n2 - 2), (n1 - 2, n2 - 2)]
    assert sorted(map(tuple, np.argwhere(city.landing))) == sorted(corners)
    assert not (city.buildings | city.no_fly)[city.landing].any()
    free = ~(city.buildings | city.no_fly)
    assert (n1 - 1, n2 - 1) in flood(free, (0, 0))
    # streets along the outer rows and columns (the landing corners aside)
    assert not city.buildings[0, :].any()
    assert not city.buildings[:, 0].any()
    assert not city.buildings[-1, :].any()
    assert not city.buildings[:, -1].any()
    if cells[0] >= 20:
        assert 0.1 < city.buildings.mean() < 0.7
        assert city.no_fly.any()


def test_a_seed_gives_one_map_and_seeds_differ() -> None:
    for kind in MAP_KINDS:
        assert generate_map(kind, (32, 24), 3) == generate_map(kind, (32, 24), 3)
        assert generate_map(kind, (32, 24), 3) != generate_map(kind, (32, 24), 4)


def test_manhattan_blocks_are_rectangles_between_streets() -> None:
    city = generate_map("manhattan", (32, 32), 1)
    street_cols = [ix for ix in range(32) if not city.buildings[ix, :].any()]
    street_rows = [iy for iy in range(32) if not city.buildings[:, iy].any()]
    # every building cell lies between a street column and a street row on each side
    for ix, iy in np.argwhere(city.buildings):
        assert any(c < ix for c in street_cols)
        assert any(c > ix for c in street_cols)
        assert any(r < iy for r in street_rows)
        assert any(r > iy for r in street_rows)
    gaps = np.diff(street_cols)
    assert set(gaps[gaps > 1]) <= {4, 5}  # blocks 3 or 4 cells wide (parks widen none)


@pytest.mark.parametrize(("kind", "cells", "seed", "fragment"), [
    ("city", (32, 32), 0, "kind = 'city'"),
    ("mixed", (7, 32), 0, "both sides must be >= 8"),
    ("manhattan", (32, 32), -1, "seed = -1"),
])
def test_generator_refuses_bad_input(kind: str, cells: tuple[int, int], seed: int,
                                     fragment: str) -> None:
    with pytest.raises(ValueError, match=fragment):
        generate_map(kind, cells, seed)


# ---------------------------------------------------------------------------------------------
# The command
# ---------------------------------------------------------------------------------------------
def test_map_generate_writes_the_generators_png(capsys: pytest.CaptureFixture[str],
                                                tmp_path: Path) -> None:
    out = tmp_path / "city.png"
    code, text, err = run(capsys, "map", "generate", "--kind", "mixed", "--cells", "24", "16",
                          "--seed", "9", "--out", str(out))
    assert (code, err) == (0, "")
    assert text.startswith(f"wrote {out}: mixed map, 24 x 16 cells, seed 9")
    with Image.open(out) as image:
        assert image.size == (24, 16)
    assert maps.read_png(out, (24, 16)) == generate_map("mixed", (24, 16), 9)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["city.png"]


@pytest.mark.parametrize(("args", "needles"), [
    (["--cells", "4", "32"], ["--cells 4 32", ">= 8"]),
    (["--seed", "-3"], ["--seed -3"]),
    (["--out", "NOWHERE/m.png"], ["--out NOWHERE/m.png", "does not exist"]),
    (["--out", "m.txt"], ["--out m.txt", ".png"]),
    (["--kind", "downtown"], ["--kind", "downtown"]),
])
def test_map_generate_bad_input_exits_2(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                        monkeypatch: pytest.MonkeyPatch, args: list[str],
                                        needles: list[str]) -> None:
    monkeypatch.chdir(tmp_path)
    base = {"--kind": "manhattan", "--cells": ["32", "32"], "--out": "m.png"}
    argv = ["map", "generate", *args]
    for option, value in base.items():
        if option not in args:
            argv += [option, *([value] if isinstance(value, str) else value)]
    code, out, err = run(capsys, *argv)
    assert_one_error_line(code, out, err, *needles)
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------------------------------
# The presets
# ---------------------------------------------------------------------------------------------
def test_the_city_presets_are_listed() -> None:
    assert set(PRESETS) <= set(preset_names())


@pytest.mark.parametrize("name", PRESETS)
def test_preset_map_is_the_shipped_png_and_the_generators(name: str) -> None:
    kind, n, seed = PRESETS[name]
    s = Scenario.load(name)
    assert s.city_map is not None
    shipped = maps.read_png(PRESET_MAPS / f"{name}.png", (n, n))
    generated = generate_map(kind, (n, n), seed)
    assert shipped == generated
    for layer in ("buildings", "no_fly", "landing"):
        assert np.array_equal(getattr(s.city_map, layer), getattr(shipped, layer))
    assert s.start_cell == (0, 0)
    assert s.destination_cell == (n - 1, n - 1)


@pytest.mark.parametrize("name", PRESETS)
def test_preset_users_radio_and_links(name: str) -> None:
    s = Scenario.load(name)
    assert s.city_map is not None
    street = ~s.city_map.buildings & ~s.city_map.no_fly
    assert all(street[s.cell_of(u.position_m)] for u in s.users)
    assert (s.channel_model, s.channel_environment, s.los_mode) == ("al-hourani", "urban", "map")
    assert all(u.power_w == 0.1 and u.noise_psd_dbm_hz == -174.0 and u.noise_figure_db == 9.0
               for u in s.users)
    los = s.los()[s.free_cells()]  # links from where the UAV can fly
    assert 0.02 < los.mean() < 0.9  # LoS matters: both kinds of links are common
    assert los.any(axis=0).all()  # every user is seen from somewhere
    assert s.max_steps == 900
    assert int(s.free_distance()[s.start_cell]) <= s.max_steps


@pytest.mark.parametrize("name", PRESETS)
def test_preset_optimum_flies_through_free_cells(name: str) -> None:
    s = Scenario.load(name)
    free = s.free_cells()
    for objective in ("return", "esutr"):
        p = plan(s, objective, "arrive")
        assert p.reached_destination
        assert all(free[c] for c in p.trajectory)


def test_show_prints_the_city_map(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(capsys, "scenario", "show", "city-manhattan-32")
    assert (code, err) == (0, "")
    lines = out.splitlines()
    top = lines.index("city map (north up)")
    rows = lines[top + 1: top + 33]
    s = Scenario.load("city-manhattan-32")
    assert s.city_map is not None
    for r, line in enumerate(rows):
        iy = 31 - r
        cells = line.split("|")[1]
        assert len(cells) == 2 * 32
        for ix in range(32):
            mark = cells[2 * ix]
            if s.city_map.no_fly[ix, iy]:
                assert mark in "XU"
            elif s.city_map.buildings[ix, iy]:
                assert mark == "#"
    assert rows[31].split("|")[1][:2] == "SS"
    assert rows[0].split("|")[1][-2:] == "DD"
    assert any(line.startswith("map ") and "blocking H = 60 m" in line for line in lines)
