"""``uavqirl plan`` and ``uavqirl.plan`` for any team: the plan, its interval, the refusals.

Three UAVs or more get the best-response plan with the certified interval on the optimum; two
UAVs the exact optimum with the bounds beside it. The plan is checked as a real joint flight
(replayed in `uavqirl.multi.parallel_env`), the interval against the exact optimum, and the
readable output against the JSON of the same plan.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

import uavqirl
from tests.cli_errors import assert_one_error_line
from tests.shared import plan_cells
from tests.test_best_response import env_replay
from tests.test_team_runs import TEAM_TOML
from uavqirl.cli import app as cli
from uavqirl.cli.output import TEXT_WIDTH
from uavqirl.model.planners.team_interval import MAX_TEAM_UAVS, TeamInterval
from uavqirl.model.planners.team_planning import TeamPlan, plan_team
from uavqirl.model.scenarios.scenario import Scenario

THREE_TOML = TEAM_TOML.replace('name = "tiny-team"', 'name = "tiny-three"').replace(
    "start_m = [[10, 70], [70, 70]]", "start_m = [[10, 70], [70, 70], [30, 70]]").replace(
    "destination_m = [[70, 10], [10, 10]]", "destination_m = [[70, 10], [10, 10], [50, 10]]")
"""The tiny two-UAV team of tests/test_team_runs.py with a third UAV (4 x 4 cells, 12 steps)."""

INTERVAL_FIELDS = ("value", "lower_bound", "upper_bound", "gap", "exact", "trajectories")


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("teams")
    out = {}
    for name, text in (("two", TEAM_TOML), ("three", THREE_TOML)):
        out[name] = folder / f"{name}.toml"
        out[name].write_text(text, encoding="utf-8")
    return out


def check_interval(sc: Scenario, formulation: str, result: TeamInterval) -> None:
    """The plan is a real joint flight worth ``value``; the interval is ordered."""
    assert result.lower_bound <= result.upper_bound
    assert result.gap == pytest.approx(
        (result.upper_bound - result.lower_bound) / result.upper_bound, rel=1e-12)
    total, paths = env_replay(sc, formulation, result.response)
    assert total == pytest.approx(result.response.value, rel=1e-9, abs=1e-12)
    if result.plan is None:
        assert result.value == result.lower_bound
        assert [tuple(p) for p in paths] == [tuple(t) for t in result.trajectories]


def test_a_three_uav_plan_has_its_interval(files: dict[str, Path]) -> None:
    sc = Scenario.load(str(files["three"]))
    for formulation in ("paper", "arrive"):
        result = uavqirl.plan(sc, "return", formulation)
        assert isinstance(result, TeamInterval)
        assert result.n_uavs == 3
        assert not result.exact
        assert result.plan is None
        check_interval(sc, formulation, result)


def test_the_three_uav_json_and_text_agree(files: dict[str, Path],
                                           capsys: pytest.CaptureFixture[str]) -> None:
    code, js, err = run(capsys, "plan", str(files["three"]), "--objective", "return", "--json",
                        "--no-progress")
    assert (code, err) == (0, "")
    doc = json.loads(js)
    for field in INTERVAL_FIELDS:
        assert field in doc, field
    assert doc["exact"] is False
    assert doc["value"] == doc["lower_bound"] <= doc["upper_bound"]
    assert len(doc["trajectories"]) == 3
    sc = Scenario.load(str(files["three"]))
    assert [t[0] for t in doc["trajectories"]] == [list(c) for c in sc.uav_start_cells()]
    result = uavqirl.plan(sc, "return")
    assert isinstance(result, TeamInterval)
    assert doc == json.loads(json.dumps(result.to_json_dict()))
    code, out, err = run(capsys, "plan", str(files["three"]), "--objective", "return",
                         "--no-progress")
    assert (code, err) == (0, "")
    assert max(len(line) for line in out.splitlines()) <= TEXT_WIDTH, out
    assert plan_cells(out) == doc["trajectories"]
    fields = dict(re.findall(r"^(lower bound|upper bound|gap|exact) +(\S+)", out, re.M))
    assert float(fields["lower bound"]) == pytest.approx(doc["lower_bound"], rel=1e-6)
    assert float(fields["upper bound"]) == pytest.approx(doc["upper_bound"], rel=1e-6)
    assert float(fields["gap"]) == pytest.approx(100 * doc["gap"], rel=1e-2, abs=1e-9)
    assert fields["exact"] == "no"



def test_two_uavs_keep_the_exact_plan_and_gain_the_bounds(
        files: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    sc = Scenario.load(str(files["two"]))
    exact = plan_team(sc, "return")
    assert isinstance(uavqirl.plan(sc, "return"), TeamPlan)  # the Python API as before
    code, js, err = run(capsys, "plan", str(files["two"]), "--objective", "return", "--json",
                        "--no-progress")
    assert (code, err) == (0, "")
    doc = json.loads(js)
    today = exact.to_json_dict()
    assert {k: doc[k] for k in today} == json.loads(json.dumps(today))  # today's fields kept
    assert doc["exact"] is True
    assert doc["lower_bound"] <= doc["value"] <= doc["upper_bound"]
    assert doc["value"] == exact.value
    for formulation in ("paper", "arrive"):
        result = uavqirl.team_interval(sc, formulation)
        assert result.exact
        assert result.plan is not None
        assert result.lower_bound <= result.plan.value <= result.upper_bound
        check_interval(sc, formulation, result)
    code, out, _ = run(capsys, "plan", str(files["two"]), "--objective", "return",
                       "--no-progress")
    assert "the exact optimum" in out
    assert re.search(r"^exact +yes$", out, re.M)
    assert max(len(line) for line in out.splitlines()) <= TEXT_WIDTH, out


def test_a_team_plan_shows_its_progress_on_stderr_only(
        files: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    code, quiet, err = run(capsys, "plan", str(files["three"]), "--objective", "return",
                           "--json", "--no-progress")
    assert (code, err) == (0, "")
    code, out, err = run(capsys, "plan", str(files["three"]), "--objective", "return",
                         "--json")
    assert code == 0
    assert out == quiet
    assert "planning tiny-three" in err


@pytest.mark.slow
@pytest.mark.parametrize("formulation", ["paper", "arrive"])
def test_a_three_uav_preset_plans_a_real_flight(formulation: str) -> None:
    sc = Scenario.load("team3-paper-env1")
    result = uavqirl.plan(sc, "return", formulation)
    assert isinstance(result, TeamInterval)
    check_interval(sc, formulation, result)
    doc = result.to_json_dict()
    assert all(field in doc for field in INTERVAL_FIELDS)
    assert len(doc["trajectories"]) == 3


def _team_toml(starts: list[list[float]], destinations: list[list[float]]) -> str:
    """TEAM_TOML's team with other starts and destinations (4 x 4 cells of 20 m)."""
    return TEAM_TOML.replace("start_m = [[10, 70], [70, 70]]", f"start_m = {starts}").replace(
        "destination_m = [[70, 10], [10, 10]]", f"destination_m = {destinations}")


def test_teams_beyond_the_limit_and_bad_team_files_get_one_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cells = [[10.0 + 20 * i, 10.0 + 20 * j] for j in range(4) for i in range(4)]
    n = MAX_TEAM_UAVS + 1
    cases = {
        "many": (_team_toml(cells[:n], cells[16 - n:][::-1]), ("9 UAVs", "at most 8")),
        "lengths": (_team_toml(cells[:3], cells[3:5]), ("2 destination(s) for 3 start(s)",)),
        "same": (_team_toml([cells[0], cells[1], cells[0]], cells[5:8]),
                 ("uav.start_m[2]", "distinct cells")),
    }
    for name, (text, needles) in cases.items():
        path = tmp_path / f"{name}.toml"
        path.write_text(text, encoding="utf-8")
        for extra in ((), ("--json",)):
            code, out, err = run(capsys, "plan", str(path), "--objective", "return", *extra)
            assert_one_error_line(code, out, err, *needles)
    three = tmp_path / "three.toml"
    three.write_text(THREE_TOML, encoding="utf-8")
    code, out, err = run(capsys, "plan", str(three), "--objective", "esutr")
    assert_one_error_line(code, out, err, "'return' only")
    with pytest.raises(ValueError, match="'return' only"):
        uavqirl.plan(Scenario.from_toml(THREE_TOML), "esutr")


def test_a_team_over_the_memory_limit_is_refused_before_any_work(
        files: dict[str, Path], capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("UAVQIRL_MEMORY_LIMIT", "20kB")
    code, out, err = run(capsys, "plan", str(files["three"]), "--objective", "return")
    assert_one_error_line(code, out, err, "memory")
    assert "planning" not in err
