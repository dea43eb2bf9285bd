"""What a person reads of teams at the command line: throughput, the planned flight, users from 0.

The figures are checked against what the same output states elsewhere (the steps and seconds a
throughput is the ratio of, the JSON of the same plan), never against the formatter itself.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from tests.shared import plan_cells
from tests.test_team_runs import TEAM_TOML
from uavqirl.cli import app as cli
from uavqirl.cli.output import TEXT_WIDTH, throughput_text
from uavqirl.model.planners.team_interval import interval_stages
from uavqirl.model.planners.team_planning import plan_team
from uavqirl.model.scenarios.scenario import Scenario

SCALE = {"": 1.0, "k ": 1e3, "M ": 1e6, "G ": 1e9}


@pytest.fixture(scope="module")
def team_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("team") / "tiny-team.toml"
    path.write_text(TEAM_TOML, encoding="utf-8")
    return path


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize(("count", "seconds", "text"), [
    (12_345_678, 1.0, "12.3 M steps/s"), (45_600, 0.1, "456 k steps/s"),
    (999_999, 1.0, "1 M steps/s"), (5, 2.0, "2.5 steps/s"), (0, 1.0, "0 steps/s"),
    (3e9, 1.0, "3 G steps/s"), (10, 0.0, "not measured")])
def test_throughput_text(count: float, seconds: float, text: str) -> None:
    assert throughput_text(count, seconds) == text


def _check_throughput(line: str, unit: str) -> None:
    """The throughput in ``line``: nonzero, three significant digits at most, with its unit;
    where the seconds are printed to three digits or more, their ratio to the count."""
    m = re.search(r"(\d+) in ([0-9.]+) s .*\(([0-9.]+) (k |M |G )?" + unit + r"/s", line)
    assert m, line
    count, seconds = int(m.group(1)), float(m.group(2))
    assert len(m.group(3).replace(".", "").lstrip("0")) <= 3, line
    shown = float(m.group(3)) * SCALE[m.group(4) or ""]
    assert shown > 0, line
    if seconds >= 0.1:  # printed in ms: to 1 %
        assert shown == pytest.approx(count / seconds, rel=0.01), line


def test_a_team_train_prints_a_throughput_with_its_figure(
        team_file: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(capsys, "train", str(team_file), "--algorithm", "qlearning-egreedy",
                         "--episodes", "30")
    assert (code, err) == (0, "")
    line = next(x for x in out.splitlines() if x.startswith("joint steps"))
    _check_throughput(line, "joint steps")


def test_a_one_uav_train_prints_its_throughput_the_same_way(
        capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(capsys, "train", "paper-env1", "--algorithm", "qirl", "--episodes",
                         "20")
    assert (code, err) == (0, "")
    line = next(x for x in out.splitlines() if x.startswith("agent-steps"))
    _check_throughput(line, "steps")


def test_a_team_train_numbers_users_from_0(team_file: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "train", str(team_file), "--algorithm", "qlearning-egreedy",
                       "--episodes", "30")
    assert code == 0
    code, js, _ = run(capsys, "train", str(team_file), "--algorithm", "qlearning-egreedy",
                      "--episodes", "30", "--json")
    serving = json.loads(js)["greedy"]["serving"]
    rows = [x for x in out.splitlines() if x.startswith("user ")]
    assert [r.split()[1] for r in rows] == ["0", "1", "2"]  # the three [[users]] of the file
    for k, row in enumerate(rows):
        counts = [sum(1 for step in serving if step[k] == j) for j in range(2)]
        assert f"served {counts[0]} steps by UAV 0, {counts[1]} steps by UAV 1" in row



def test_a_team_plan_is_readable_within_the_text_width(
        team_file: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(capsys, "plan", str(team_file), "--objective", "return",
                         "--no-progress")
    assert (code, err) == (0, "")
    assert max(len(line) for line in out.splitlines()) <= TEXT_WIDTH, out
    code, js, _ = run(capsys, "plan", str(team_file), "--objective", "return", "--json",
                      "--no-progress")
    doc = json.loads(js)
    assert plan_cells(out) == doc["trajectories"]
    assert f"UAV 0: {len(doc['trajectories'][0]) - 1} steps" in out


def test_a_team_plan_shows_its_progress_on_stderr_only(
        team_file: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, quiet, err = run(capsys, "plan", str(team_file), "--objective", "return", "--json",
                           "--no-progress")
    assert (code, err) == (0, "")
    code, out, err = run(capsys, "plan", str(team_file), "--objective", "return", "--json")
    assert code == 0
    assert out == quiet  # --json's stdout unchanged
    # the best-response starts, the bounds and the exact planner's steps
    units = interval_stages(Scenario.from_toml(TEAM_TOML))
    assert units > Scenario.from_toml(TEAM_TOML).max_steps
    assert "planning tiny-team" in err
    assert f"{units}/{units}" in err


def test_planning_in_parts_gives_the_same_plan() -> None:
    sc = Scenario.from_toml(TEAM_TOML)
    done: list[int] = []
    for formulation in ("paper", "arrive"):
        whole = plan_team(sc, "return", formulation)
        parts = plan_team(sc, "return", formulation, progress=done.append)
        assert parts == whole
    assert sum(done) == 2 * sc.max_steps


def test_a_sweep_of_teams_says_it_plans_their_optima_before_the_runs(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from uavqirl.experiments.runs import RunSpec, resolve_params
    from uavqirl.experiments.sweeps.sweep import run_specs

    sc = Scenario.from_toml(TEAM_TOML)
    specs = [RunSpec(algorithm="qlearning-egreedy", scenario=sc, formulation=f, seed=0,
                     episodes=5, params=resolve_params("qlearning-egreedy", {}))
             for f in ("paper", "arrive")]
    capsys.readouterr()
    run_specs(specs, tmp_path / "out", {"kind": "sweep", "source": "s"}, workers=1)
    err = capsys.readouterr().err
    assert "planning team optima: 2/2" in err, err
    assert err.index("planning team optima") < err.index("runs:"), err
