"""The ``uavqirl`` command line: output contracts (docs/design.md, "Interfaces"), errors, text."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import tomli_w

from tests.cli_errors import assert_one_error_line
from uavqirl import __version__
from uavqirl.cli import app as cli
from uavqirl.model.scenarios.scenario import Scenario, preset_names, preset_text
from uavqirl.model.uav.mdp import build_model, evaluate_trajectory
from uavqirl.reporting.figures import textmap

PRESET = "paper-env1"
ROW = re.compile(r"^ *(\d+) \|(.*)\|$")


# ---------------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------------
def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def preset_dict(name: str = PRESET) -> dict[str, Any]:
    return Scenario.load(name).to_dict()


def write_toml(path: Path, data: dict[str, Any]) -> Path:
    path.write_text(tomli_w.dumps(data), encoding="utf-8")
    return path


def small_grid(tmp_path: Path) -> Path:
    """A 7 x 4 grid with origin (-100, 40), cell side V*T = 20 m, one user outside the area."""
    data = preset_dict()
    data["name"] = "small"
    data["area"] = {"x_m": [-100, 40], "y_m": [40, 120], "cells": [7, 4]}
    data["uav"]["start_m"] = [-95, 45]
    data["uav"]["destination_m"] = [35, 115]
    data["uav"]["max_flight_s"] = 60
    data["users"] = [
        {"position_m": [-30, 70], "power_w": 1.0, "noise_w": 1.0, "bandwidth_hz": 2e6},
        {"position_m": [10, 100], "power_w": 2.0, "noise_w": 0.5, "bandwidth_hz": 3e6},
        {"position_m": [500, 500], "power_w": 1.0, "noise_w": 1.0, "bandwidth_hz": 1e6},
    ]
    return write_toml(tmp_path / "small.toml", data)


def map_rows(text: str) -> list[tuple[int, str]]:
    """(iy, cells) of the map rows in a readable output, top row first."""
    rows = []
    for line in text.splitlines():
        m = ROW.match(line)
        if m:
            rows.append((int(m.group(1)), m.group(2)))
    return rows


def cell_text(rows: list[tuple[int, str]], n1: int, ix: int, iy: int) -> str:
    inner = dict(rows)[iy]
    width = len(inner) // n1
    return inner[ix * width:(ix + 1) * width]


def independent_user_rates(scenario: Scenario, cells: list[tuple[int, int]]) -> np.ndarray:
    """Rates (bit/s) of each user over each cell centre, from eqs. (1)-(2) directly."""
    w = (scenario.x_m[1] - scenario.x_m[0]) / scenario.cells[0]
    h = (scenario.y_m[1] - scenario.y_m[0]) / scenario.cells[1]
    out = np.empty((len(cells), len(scenario.users)))
    for i, (ix, iy) in enumerate(cells):
        x = scenario.x_m[0] + (ix + 0.5) * w
        y = scenario.y_m[0] + (iy + 0.5) * h
        for k, u in enumerate(scenario.users):
            d = math.sqrt((x - u.position_m[0]) ** 2 + (y - u.position_m[1]) ** 2
                          + scenario.altitude_m ** 2)
            pl_db = 20 * math.log10(d) + 20 * math.log10(scenario.carrier_hz) - 147.55
            gamma = u.power_w / (u.noise_w * 10 ** (pl_db / 10))
            out[i, k] = u.bandwidth_hz * math.log1p(gamma) / math.log(2)  # gamma ~ 1e-8
    return out


# ---------------------------------------------------------------------------------------------
# scenario show
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", preset_names())
def test_show_json_matches_scenario(capsys: pytest.CaptureFixture[str], name: str) -> None:
    code, out, err = run(capsys, "scenario", "show", name, "--json")
    assert (code, err) == (0, "")
    data = json.loads(out, parse_constant=lambda c: pytest.fail(f"non-JSON constant {c}"))
    s = Scenario.load(name)
    ends = ({"start_cell", "destination_cell"} if s.n_uavs == 1
            else {"start_cells", "destination_cells"})
    assert set(data) == {"name", "cells", "max_steps", "users", "radio", "reward_field", *ends}
    assert data["name"] == s.name
    assert data["cells"] == list(s.cells)
    if s.n_uavs == 1:
        assert data["start_cell"] == list(s.start_cell)
        assert data["destination_cell"] == list(s.destination_cell)
    else:
        assert data["start_cells"] == [list(c) for c in s.uav_start_cells()]
        assert data["destination_cells"] == [list(c) for c in s.uav_destination_cells()]
    assert data["max_steps"] == s.max_steps == (300 if name in ("team-city-16", "team3-city-16",
                                                                "team4-city-16", "team8-city")
                                                else 900)
    assert data["reward_field"] == s.reward_field().tolist()
    assert len(data["reward_field"]) == s.cells[0]
    assert all(len(col) == s.cells[1] for col in data["reward_field"])
    # users exactly as in the file
    import tomllib

    assert data["users"] == tomllib.loads(preset_text(name))["users"]


def test_show_readable(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(capsys, "scenario", "show", PRESET)
    assert (code, err) == (0, "")
    s = Scenario.load(PRESET)
    for needle in ("paper-env1", "preset:paper-env1", "10 x 10 cells", "cell 20 x 20 m",
                   "max_steps    900", "(10, 190) m, cell [0, 9]", "(190, 10) m, cell [9, 0]",
                   "formulation  paper", "users (5)", "bit/s"):
        assert needle in out, needle
    rows = map_rows(out)
    assert [iy for iy, _ in rows] == list(range(s.cells[1] - 1, -1, -1))  # y up
    assert len({len(r) for _, r in rows}) == 1
    assert len(rows[0][1]) % s.cells[0] == 0
    assert "S" in cell_text(rows, 10, *s.start_cell)
    assert "D" in cell_text(rows, 10, *s.destination_cell)
    for u in s.users:
        assert "U" in cell_text(rows, 10, *s.cell_of(u.position_m))
    # the best cell is shaded darkest, the worst lightest (where no marker covers them)
    field = s.reward_field()
    best = np.unravel_index(np.argmax(field), field.shape)
    worst = np.unravel_index(np.argmin(field), field.shape)
    assert textmap.RAMP[-1] in cell_text(rows, 10, int(best[0]), int(best[1]))
    assert textmap.RAMP[0] in cell_text(rows, 10, int(worst[0]), int(worst[1]))
    assert f"min {field.min():.4g}" in out
    assert f"max {field.max():.4g} bit/s" in out
    # the users table: one row per user, its position and bandwidth
    for k, u in enumerate(s.users):
        assert re.search(rf"^ +{k} +\({u.position_m[0]:g}, {u.position_m[1]:g}\) .*2e\+06$",
                         out, re.M), k
    assert max(len(line) for line in out.splitlines()) <= 100


def test_other_grid_shape_renders(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    path = small_grid(tmp_path)
    s = Scenario.load(path)
    assert s.start_cell == (0, 0)
    assert s.destination_cell == (6, 3)
    code, out, err = run(capsys, "scenario", "show", str(path))
    assert (code, err) == (0, "")
    rows = map_rows(out)
    assert [iy for iy, _ in rows] == [3, 2, 1, 0]
    assert all(len(r) == len(rows[0][1]) and len(r) % 7 == 0 for _, r in rows)
    assert "S" in cell_text(rows, 7, 0, 0)  # bottom left
    assert "D" in cell_text(rows, 7, 6, 3)  # top right
    assert "U" in cell_text(rows, 7, *s.cell_of((-30, 70)))
    assert "U" in cell_text(rows, 7, *s.cell_of((10, 100)))
    assert "x -100 .. 40 m" in out
    assert "y 40 .. 120 m" in out
    assert "1 user(s) outside the area" in out
    assert "outside" in out  # users table
    code, out, err = run(capsys, "scenario", "show", str(path), "--json")
    assert code == 0
    data = json.loads(out)
    assert data["cells"] == [7, 4]
    assert np.array(data["reward_field"]).shape == (7, 4)
    assert data["reward_field"] == s.reward_field().tolist()


def test_wide_grid_stays_within_100_columns(capsys: pytest.CaptureFixture[str],
                                            tmp_path: Path,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    data = preset_dict()
    data["area"] = {"x_m": [0, 1200], "y_m": [0, 60], "cells": [60, 3]}
    data["uav"]["start_m"], data["uav"]["destination_m"] = [10, 10], [1190, 50]
    monkeypatch.chdir(tmp_path)  # the output names the file: keep its path short
    path = write_toml(Path("wide.toml"), data)
    code, out, err = run(capsys, "scenario", "show", str(path))
    assert (code, err) == (0, "")
    rows = map_rows(out)
    assert len(rows) == 3
    assert all(len(r) == 60 for _, r in rows)  # one character per cell
    assert max(len(line) for line in out.splitlines()) <= 100
    code, out, err = run(capsys, "plan", str(path), "--objective", "esutr")
    assert code == 0
    assert max(len(line) for line in out.splitlines()) <= 100


def test_textmap_helpers() -> None:
    field = np.array([[1.0, 2.0], [3.0, 5.0]])
    levels = textmap.shade_levels(field)
    assert levels[0, 0] == 0
    assert levels[1, 1] == len(textmap.RAMP) - 1
    assert levels[1, 0] == round(2 / 4 * (len(textmap.RAMP) - 1))
    assert (textmap.shade_levels(np.ones((3, 2))) == 0).all()
    assert [textmap.visit_mark(n) for n in (1, 2, 9, 10, 500)] == ["o", "2", "9", "+", "+"]
    assert not set(textmap.RAMP) & set("SDUo+0123456789")


# ---------------------------------------------------------------------------------------------
# scenario export / validate
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", preset_names())
def test_export_round_trip(capsys: pytest.CaptureFixture[str], tmp_path: Path, name: str
                           ) -> None:
    code, out, err = run(capsys, "scenario", "export", name)
    assert (code, err) == (0, "")
    assert out == preset_text(name)
    path = tmp_path / "x.toml"
    path.write_text(out, encoding="utf-8")
    assert Scenario.load(path) == Scenario.load(name)


def test_validate_ok(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    path = small_grid(tmp_path)
    code, out, err = run(capsys, "scenario", "validate", str(path), PRESET)
    assert (code, err) == (0, "")
    assert out.splitlines() == [f"OK: {path} (small)", f"OK: {PRESET} ({PRESET})"]


def test_validate_stops_at_first_bad(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    good = small_grid(tmp_path)
    data = preset_dict()
    data["users"][2]["power_w"] = -1.0
    bad = write_toml(tmp_path / "bad.toml", data)
    code, out, err = run(capsys, "scenario", "validate", str(good), str(bad), "missing.toml")
    assert_one_error_line(code, out, err, str(bad), "users[2].power_w", "-1.0")


def test_validate_warning_is_one_line(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    data = preset_dict()
    data["area"]["cells"] = [8, 10]  # cell side 25 m, V*T = 20 m
    path = write_toml(tmp_path / "warn.toml", data)
    code, out, err = run(capsys, "scenario", "validate", str(path))
    assert code == 0
    assert out == f"OK: {path} (paper-env1)\n"
    lines = err.splitlines()
    assert len(lines) == 1
    assert lines[0].startswith("warning: ")
    assert str(path) in lines[0]
    assert "area.cells" in lines[0]


# ---------------------------------------------------------------------------------------------
# plan
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize(("objective", "formulation"),
                         [("esutr", None), ("return", None), ("return", "arrive")])
def test_plan_json_reevaluates(capsys: pytest.CaptureFixture[str], objective: str,
                               formulation: str | None) -> None:
    argv = ["plan", PRESET, "--objective", objective, "--json"]
    if formulation:
        argv += ["--formulation", formulation]
    code, out, err = run(capsys, *argv)
    assert (code, err) == (0, "")
    data = json.loads(out, parse_constant=lambda c: pytest.fail(f"non-JSON constant {c}"))
    assert {"objective", "value", "steps", "reached_destination", "trajectory"} <= set(data)
    assert data["objective"] == objective
    assert data["formulation"] == (formulation or "paper")
    s = Scenario.load(PRESET)
    assert data["trajectory"][0] == list(s.start_cell)
    assert data["steps"] == len(data["trajectory"]) - 1
    ev = evaluate_trajectory(build_model(s, data["formulation"]),
                             [tuple(c) for c in data["trajectory"]])
    assert ev.steps == data["steps"]
    assert ev.reached_destination == data["reached_destination"]
    measured = ev.esutr if objective == "esutr" else ev.total_return
    assert measured == pytest.approx(data["value"], rel=1e-12)
    if objective == "esutr":
        assert data["reached_destination"]
        assert data["trajectory"][-1] == list(s.destination_cell)


def test_plan_formulation_changes_return_only(capsys: pytest.CaptureFixture[str],
                                              tmp_path: Path) -> None:
    # A small bonus: under `paper` loitering to the end beats flying to the destination; under
    # `arrive` the mission must arrive, so the two return optima differ.
    data = preset_dict()
    data["rewards"]["destination_factor"] = 0.5
    path = write_toml(tmp_path / "small-bonus.toml", data)
    got = {}
    for objective in ("return", "esutr"):
        for formulation in ("paper", "arrive"):
            code, out, _ = run(capsys, "plan", str(path), "--objective", objective,
                               "--formulation", formulation, "--json")
            assert code == 0
            got[objective, formulation] = json.loads(out)
    assert got["esutr", "paper"]["value"] == got["esutr", "arrive"]["value"]
    assert got["esutr", "paper"]["trajectory"] == got["esutr", "arrive"]["trajectory"]
    paper, arrive = got["return", "paper"], got["return", "arrive"]
    assert (paper["formulation"], arrive["formulation"]) == ("paper", "arrive")
    assert not paper["reached_destination"]
    assert arrive["reached_destination"]
    assert paper["value"] > arrive["value"]


def test_plan_formulation_precedence(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    data = preset_dict()
    data["mdp"]["formulation"] = "arrive"
    path = write_toml(tmp_path / "arrive.toml", data)
    code, out, _ = run(capsys, "plan", str(path), "--objective", "return", "--json")
    assert code == 0
    assert json.loads(out)["formulation"] == "arrive"  # the scenario's [mdp]
    code, out, _ = run(capsys, "plan", str(path), "--objective", "return", "--json",
                       "--formulation", "paper")
    assert code == 0
    assert json.loads(out)["formulation"] == "paper"  # the option wins


@pytest.mark.parametrize("objective", ["esutr", "return"])
def test_plan_readable(capsys: pytest.CaptureFixture[str], objective: str) -> None:
    code, out, err = run(capsys, "plan", PRESET, "--objective", objective)
    assert (code, err) == (0, "")
    s = Scenario.load(PRESET)
    code_j, out_j, _ = run(capsys, "plan", PRESET, "--objective", objective, "--json")
    assert code_j == 0
    data = json.loads(out_j)
    trajectory = [tuple(c) for c in data["trajectory"]]

    header = dict(re.findall(r"^(\w+) +(.*)$", out, re.M))
    assert header["scenario"].startswith(PRESET)
    assert header["objective"].startswith(objective)
    assert header["value"].startswith(f"{data['value']:.4g} bit/s")
    assert header["steps"].startswith(f"{data['steps']} of at most 900")
    assert header["arrived"] == ("yes" if data["reached_destination"] else "no")
    ev = evaluate_trajectory(build_model(s, data["formulation"]), trajectory)
    if ev.esutr is None:
        assert header["ESUTR"].startswith("undefined")
    else:
        assert header["ESUTR"] == f"{ev.esutr:.4g} bit/s"

    # the data summary against an independent computation from eqs. (1)-(2)
    rates = independent_user_rates(s, trajectory[1:])
    mean, data_bits = rates.mean(axis=0), rates.sum(axis=0) * s.slot_s
    table = {m.group(1): (float(m.group(2)), float(m.group(3))) for m in re.finditer(
        r"^ +(\d+|total) +(?:\(\S+ \S+\) +)?(\S+) +(\S+) +[\d.]+ %$", out, re.M)}
    assert len(table) == len(s.users) + 1
    for k in range(len(s.users)):
        assert table[str(k)] == pytest.approx((mean[k], data_bits[k]), rel=1e-3)
    assert table["total"] == pytest.approx((mean.sum(), data_bits.sum()), rel=1e-3)

    # the map: N2 rows of N1 cells, S, D, and each visited cell's count
    rows = map_rows(out)
    assert [iy for iy, _ in rows] == list(range(9, -1, -1))
    assert len(rows[0][1]) % 10 == 0
    visits = Counter(trajectory)
    users = {s.cell_of(u.position_m) for u in s.users}
    for ix in range(10):
        for iy in range(10):
            text = cell_text(rows, 10, ix, iy)
            if (ix, iy) == s.start_cell:
                assert "S" in text
            elif (ix, iy) == s.destination_cell:
                assert "D" in text
            elif visits[ix, iy]:
                assert textmap.visit_mark(visits[ix, iy]) in text, (ix, iy, text)
            else:
                assert set(text) <= set(textmap.RAMP) | ({"U"} if (ix, iy) in users else set())
    assert max(len(line) for line in out.splitlines()) <= 100


def test_collected_data_matches_independent(tmp_path: Path) -> None:
    s = Scenario.load(small_grid(tmp_path))
    trajectory = [(0, 0), (1, 0), (1, 1), (1, 1), (2, 1), (2, 2)]  # a rebound repeats a cell
    mean, data = cli.collected_data(s, trajectory)
    rates = independent_user_rates(s, trajectory[1:])
    np.testing.assert_allclose(mean, rates.mean(axis=0), rtol=1e-9)
    np.testing.assert_allclose(data, rates.sum(axis=0) * s.slot_s, rtol=1e-9)


def test_plan_other_grid(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    path = small_grid(tmp_path)
    code, out, err = run(capsys, "plan", str(path), "--objective", "esutr")
    assert (code, err) == (0, "")
    rows = map_rows(out)
    assert [iy for iy, _ in rows] == [3, 2, 1, 0]
    assert all(len(r) % 7 == 0 for _, r in rows)
    assert "arrived      yes" in out
    # three users: the one outside the area still has a row in the data table
    assert re.search(r"^ +2 +\(500, 500\) ", out, re.M)


# ---------------------------------------------------------------------------------------------
# errors
# ---------------------------------------------------------------------------------------------
def test_error_missing_file(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    missing = str(tmp_path / "nope.toml")
    for argv in (["scenario", "show", missing], ["scenario", "show", missing, "--json"],
                 ["plan", missing, "--objective", "esutr", "--json"]):
        assert_one_error_line(*run(capsys, *argv), missing, "no such file")


def test_error_bad_key(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    data = preset_dict()
    data["uav"]["altitud_m"] = 100
    path = write_toml(tmp_path / "badkey.toml", data)
    for argv in (["scenario", "show", str(path)], ["plan", str(path), "--objective", "return"]):
        assert_one_error_line(*run(capsys, *argv), str(path), "uav.altitud_m")


def test_error_bad_value(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    data = preset_dict()
    data["uav"]["altitude_m"] = -7.5
    path = write_toml(tmp_path / "badvalue.toml", data)
    for argv in (["scenario", "show", str(path), "--json"],
                 ["plan", str(path), "--objective", "esutr"]):
        assert_one_error_line(*run(capsys, *argv), str(path), "uav.altitude_m", "-7.5")


@pytest.mark.parametrize(("argv", "needles"), [
    (["plan", PRESET, "--objective", "speed"], ["--objective", "speed"]),
    (["plan", PRESET, "--objective", "return", "--formulation", "lazy"],
     ["--formulation", "lazy"]),
    (["plan", PRESET], ["--objective"]),
    (["scenario", "export", "no-such-preset"], ["no-such-preset"]),
    (["frobnicate"], ["frobnicate"]),
    ([], ["COMMAND"]),
])
def test_usage_errors(capsys: pytest.CaptureFixture[str], argv: list[str], needles: list[str]
                      ) -> None:
    assert_one_error_line(*run(capsys, *argv), *needles)


def test_value_error_from_handler_is_one_line(capsys: pytest.CaptureFixture[str],
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    def bad_plan(*args: object, **kwargs: object) -> None:
        raise ValueError("objective = 'x':\nmust be one of 'return', 'esutr'")

    monkeypatch.setattr("uavqirl.model.planners.planning.plan", bad_plan)
    assert_one_error_line(*run(capsys, "plan", PRESET, "--objective", "esutr"),
                          "objective = 'x': must be one of")


def test_keyboard_interrupt(capsys: pytest.CaptureFixture[str],
                            monkeypatch: pytest.MonkeyPatch) -> None:
    def interrupted(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr("uavqirl.model.planners.planning.plan", interrupted)
    code, out, err = run(capsys, "plan", PRESET, "--objective", "esutr")
    assert (code, out) == (130, "")
    assert err.splitlines() == ["uavqirl: interrupted"]


@pytest.mark.parametrize("where", ["parser", "output"])
def test_keyboard_interrupt_outside_the_work(where: str, capsys: pytest.CaptureFixture[str],
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    """Ctrl-C while the command line is built, or while the output is written."""
    def interrupted(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "build_parser" if where == "parser" else "_write_stdout",
                        interrupted)
    code, out, err = run(capsys, "algorithms")
    assert (code, out) == (130, "")
    assert err.splitlines() == ["uavqirl: interrupted"]


def test_the_console_script_ignores_a_ctrl_c_once_finished(
        capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    """After the command (its output written), the interpreter's exit cannot be cut short by
    a Ctrl-C: the exit status stays the command's."""
    import signal

    import uavqirl_console

    monkeypatch.setattr(sys, "argv", ["uavqirl", "algorithms"])
    monkeypatch.setattr(sys, "unraisablehook", sys.unraisablehook)  # main sets its own
    before = signal.getsignal(signal.SIGINT)
    try:
        assert uavqirl_console.main() == 0
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, before)
    assert "qirl" in capsys.readouterr().out


# ---------------------------------------------------------------------------------------------
# help, version, real processes
# ---------------------------------------------------------------------------------------------
def test_version_and_help(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "--version")
    assert (code, out) == (0, f"uavqirl {__version__}\n")
    code, out, _ = run(capsys, "--help")
    assert code == 0
    assert "scenario" in out
    assert "plan" in out
    code, out, _ = run(capsys, "plan", "--help")
    assert code == 0
    assert "--objective" in out
    assert "--formulation" in out
    assert "esutr" in out
    for sub in ("show", "validate", "export"):
        code, out, _ = run(capsys, "scenario", sub, "--help")
        assert code == 0
        assert f"uavqirl scenario {sub}" in out


def test_console_script_subprocess(tmp_path: Path) -> None:
    script = Path(sys.executable).with_name("uavqirl")
    assert script.exists(), "the console script is installed with the package"
    proc = subprocess.run([str(script), "plan", PRESET, "--objective", "esutr", "--json"],
                          capture_output=True, text=True, timeout=120, check=False)
    assert (proc.returncode, proc.stderr) == (0, "")
    assert json.loads(proc.stdout)["objective"] == "esutr"


@pytest.fixture
def python_sigint() -> Iterator[None]:
    """Python's own SIGINT handler while a test runs.

    A process started in the background of a shell ignores SIGINT, and so (by design) does the
    resent Ctrl-C; the test of the hook must not depend on how pytest was started.
    """
    import signal

    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


@pytest.mark.usefixtures("python_sigint")
def test_a_ctrl_c_lost_in_a_finalizer_is_sent_again(monkeypatch: pytest.MonkeyPatch) -> None:
    """Python cannot raise a KeyboardInterrupt out of a weakref callback (it prints "Exception
    ignored" and goes on); the console script's hook sends it again, outside."""
    import gc
    import weakref

    others: list[Any] = []
    import uavqirl_console

    monkeypatch.setattr(sys, "unraisablehook",
                        uavqirl_console.resending_interrupts(others.append))

    class Thing:
        pass

    def interrupted(_: object) -> None:
        raise KeyboardInterrupt  # as if the Ctrl-C had come while the callback ran

    thing = Thing()
    ref = weakref.ref(thing, interrupted)

    def drop_and_wait() -> None:
        nonlocal thing
        del thing  # the callback runs here; its KeyboardInterrupt is lost
        gc.collect()
        for _ in range(100):  # ... and comes again, in this loop
            time.sleep(0.01)

    with pytest.raises(KeyboardInterrupt):
        drop_and_wait()
    assert ref() is None
    assert others == []

    def failed(_: object) -> None:
        raise ValueError("another error of a finalizer")

    thing = Thing()
    ref = weakref.ref(thing, failed)
    del thing
    assert [u.exc_type for u in others] == [ValueError]  # passed on, as before


def test_a_ctrl_c_while_the_package_is_imported(capsys: pytest.CaptureFixture[str],
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    import builtins
    import signal

    import uavqirl_console

    real_import = builtins.__import__

    def interrupted(name: str, *args: Any, **kwargs: Any) -> Any:
        if name == "uavqirl.cli.app":
            raise KeyboardInterrupt
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", interrupted)
    monkeypatch.setattr(sys, "unraisablehook", sys.unraisablehook)  # main sets its own
    before = signal.getsignal(signal.SIGINT)
    try:
        assert uavqirl_console.main() == 130
    finally:
        signal.signal(signal.SIGINT, before)
    assert capsys.readouterr() == ("", "uavqirl: interrupted\n")


@pytest.mark.slow
def test_the_console_script_at_any_moment_of_a_ctrl_c() -> None:
    """A Ctrl-C from start-up to exit: the command's output, or exit 130 with one line (or,
    before Python has started, death by the signal); never a traceback but Python's own, in
    its start-up before the first line of the package runs (``site``, or the console script
    importing its small entry module: milliseconds that nothing can guard)."""
    import signal

    script = Path(sys.executable).with_name("uavqirl")
    for delay in np.linspace(0.0, 0.4, 9):
        proc = subprocess.Popen([str(script), "algorithms"], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        time.sleep(delay)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
        if "init_import_site" in err or "from uavqirl_console import main" in err:
            continue  # Python's own start-up
        assert "Traceback" not in err, (delay, err)
        assert proc.returncode in (0, 130, -signal.SIGINT), (delay, proc.returncode, err)
        if proc.returncode == 130:  # (out may hold the listing: caught as it was written)
            assert err == "uavqirl: interrupted\n", delay
        elif proc.returncode == 0:
            assert "qirl" in out, delay
            assert err == "", delay


@pytest.mark.slow
def test_module_subprocess_warning_and_error(tmp_path: Path) -> None:
    """In a real process (default warning filters) a warning is one line, an error one line."""
    data = preset_dict()
    data["area"]["cells"] = [8, 10]
    warn = write_toml(tmp_path / "warn.toml", data)
    proc = subprocess.run([sys.executable, "-m", "uavqirl", "scenario", "show", str(warn)],
                          capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0
    assert len(proc.stderr.splitlines()) == 1
    assert proc.stderr.startswith("warning: ")
    assert "ScenarioWarning" not in proc.stderr
    assert "warnings.warn" not in proc.stderr
    proc = subprocess.run([sys.executable, "-m", "uavqirl", "scenario", "show",
                           str(tmp_path / "nope.toml")],
                          capture_output=True, text=True, timeout=120, check=False)
    assert (proc.returncode, proc.stdout) == (2, "")
    assert len(proc.stderr.splitlines()) == 1
    assert "nope.toml" in proc.stderr


# ---------------------------------------------------------------------------------------------
# Hostile input: extreme rates on every verb, empty paths, terminal escapes
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("change", [("uav", "altitude_m", 1e-300),
                                    ("channel", "carrier_hz", 1e-300),
                                    ("rewards", "destination_factor", 1e300)])
@pytest.mark.parametrize("verb", [["scenario", "show"], ["scenario", "show", "--json"],
                                  ["plan", "--objective", "esutr"],
                                  ["train", "--algorithm", "qirl", "--episodes", "2"]])
def test_unusable_rates_are_one_error_line_on_every_verb(
        capsys: pytest.CaptureFixture[str], tmp_path: Path, change: tuple[str, str, float],
        verb: list[str]) -> None:
    data = preset_dict()
    data[change[0]][change[1]] = change[2]
    path = write_toml(tmp_path / "x.toml", data)
    argv = [*verb[:2], str(path), *verb[2:]] if verb[0] == "scenario" else \
        [verb[0], str(path), *verb[1:]]
    code, out, err = run(capsys, *argv)
    assert_one_error_line(code, out, err, str(path), "must be finite")


HUGE = "1" + "0" * 300  # 10**300 as an option's text


@pytest.mark.parametrize("argv", [
    ["train", PRESET, "--algorithm", "qirl", "--episodes", HUGE],
    ["train", PRESET, "--algorithm", "qirl", "--episodes", "-" + HUGE],
    ["train", PRESET, "--algorithm", "qirl", "--episodes", "1", "--seed", HUGE],
    ["train", PRESET, "--algorithm", "qlearning-egreedy", "--episodes", "1", "--param",
     f"anneal_episodes=-{HUGE}"],
    ["reproduce", "--seeds", HUGE],
], ids=["episodes", "negative-episodes", "seed", "param", "reproduce-seeds"])
def test_huge_numbers_are_written_compactly_in_errors(
        capsys: pytest.CaptureFixture[str], tmp_path: Path, argv: list[str]) -> None:
    if argv[0] == "reproduce":
        argv = [*argv, "--out", str(tmp_path / "out")]
    code, out, err = run(capsys, *argv)
    assert_one_error_line(code, out, err, "1e+300")
    assert not re.search(r"[0-9]{21}", err), err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(("value", "text"), [
    (0, "0"), (-5, "-5"), (2**63, "9223372036854775808"), (10**20 - 1, "9" * 20),
    (10**20, "1e+20"), (10**300, "1e+300"), (-(10**300), "-1e+300"),
    (3 * 10**400 + 7, "3.0000000000000000e+400"), (1e300, "1e+300"), (0.5, "0.5"),
])
def test_format_number_keeps_64_bit_integers_and_shortens_the_rest(value: float,
                                                                 text: str) -> None:
    from uavqirl.model.numbers import format_input, format_number

    assert format_number(value) == text
    assert format_input(value) == text
    if isinstance(value, int) and abs(value) >= 10**20:
        assert format_input(str(value)) == text  # the same number given as text


def test_an_empty_save_path_is_refused(capsys: pytest.CaptureFixture[str], tmp_path: Path
                                       ) -> None:
    code, out, err = run(capsys, "train", PRESET, "--algorithm", "qirl", "--episodes", "1",
                         "--save", "")
    assert_one_error_line(code, out, err, '--save "": must name a file')


def test_a_name_with_escape_codes_is_refused_not_printed(capsys: pytest.CaptureFixture[str],
                                                         tmp_path: Path) -> None:
    data = preset_dict()
    data["name"] = "\x1b]0;owned\x07\x1b[2J"
    path = write_toml(tmp_path / "x.toml", data)
    code, out, err = run(capsys, "scenario", "show", str(path))
    assert_one_error_line(code, out, err, "name = ", "must not contain control characters")
    assert "\x1b" not in err
    assert "\x07" not in err


# ---------------------------------------------------------------------------------------------
# reproduce's terminal summary
# ---------------------------------------------------------------------------------------------
def test_reproduce_summary_medians_count_never_as_infinity(tmp_path: Path) -> None:
    """The summary's medians of episodes to θ follow the report's rule: a seed that never
    reaches θ (null in runs.parquet) counts as +inf, an even count averages the middle two;
    the expected cells are worked by hand."""
    import pandas as pd

    from uavqirl.cli.experiment_commands import reproduce_summary

    greedy = {"qirl": [1400, 1501, None, 1300], "qlearning-egreedy": [60, None, None, None]}
    behaviour = {"qirl": [None, None, 10, 20], "qlearning-egreedy": [5, 7, 9, 11]}
    rows = [{"scenario": "s", "formulation": "paper", "algorithm": a, "seed": i,
             "quality": 0.5, "reached": False, "wall_s": 1.0,
             "greedy_episodes": greedy[a][i], "behaviour_episodes": behaviour[a][i]}
            for a in greedy for i in range(4)]
    frame = pd.DataFrame(rows).astype({"greedy_episodes": "Int64",
                                       "behaviour_episodes": "Int64"})
    frame.to_parquet(tmp_path / "runs.parquet")
    text = reproduce_summary({"directory": str(tmp_path), "runs": 8, "ran": 8, "skipped": 0,
                              "total_wall_s": 1.0, "report_md": "r.md", "report_html": "r.html"})
    lines = {line.split()[2]: line for line in text.splitlines()[1:3]}
    # qirl greedy: 1300, 1400, 1501, inf -> (1400 + 1501) / 2; behaviour: 10, 20, inf, inf
    assert "1450.5 (3/4 reached)" in lines["qirl"]
    assert "never (2/4 reached)" in lines["qirl"]
    # ε-greedy greedy: 60, inf, inf, inf -> never; behaviour 5, 7, 9, 11 -> 8
    assert "never (1/4 reached)" in lines["qlearning-egreedy"]
    assert "8 (4/4 reached)" in lines["qlearning-egreedy"]
# scenario list
# ---------------------------------------------------------------------------------------------
def _preset_facts(name: str) -> tuple[list[int], int, int]:
    """(cells, users, UAVs) read from the preset's TOML text with tomllib alone."""
    import tomllib

    data = tomllib.loads(preset_text(name))
    start = data["uav"]["start_m"]
    uavs = len(start) if isinstance(start[0], list) else 1
    return list(data["area"]["cells"]), len(data["users"]), uavs


def test_scenario_list_names_every_preset_with_its_sizes(
        capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(capsys, "scenario", "list", "--json")
    assert (code, err) == (0, "")
    rows = json.loads(out)["presets"]
    assert [r["name"] for r in rows] == sorted(preset_names())
    assert "team-city-16" in [r["name"] for r in rows]
    for r in rows:
        assert set(r) == {"name", "cells", "users", "uavs", "description"}
        assert (r["cells"], r["users"], r["uavs"]) == _preset_facts(r["name"]), r["name"]
        assert r["description"]
        assert "\n" not in r["description"]
    assert {r["name"]: r["uavs"] for r in rows}["team-paper-env1"] == 2
    code, out, err = run(capsys, "scenario", "list")
    assert (code, err) == (0, "")
    lines = out.splitlines()
    assert len(lines) == len(rows) + 1
    assert max(len(line) for line in lines) <= 100
    for r, line in zip(rows, lines[1:], strict=True):
        cells = "{} x {}".format(*r["cells"])
        assert line.split()[0] == r["name"]
        assert cells in line
        assert line.endswith(r["description"])
