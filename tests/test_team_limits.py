"""A team's memory, estimated before it is taken: ``plan``, ``train``, runs and sweeps of teams.

Every team command goes through `uavqirl.model.planners.team_planning.check_team_memory` before it
builds the team model, the learners' tables or the exact planner's tables: over the limit it
refuses in one line with the estimate and the limit, and a sweep refuses before it makes its
results directory. The estimates are checked against the real allocation (tracemalloc): never
below it, at most twice it.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

import uavqirl.agents.team as team_module
from tests.cli_errors import assert_one_error_line
from tests.shared import traced_peak
from tests.test_limits import assert_refused, grid_scenario, run_limited
from uavqirl.agents.team import train_team
from uavqirl.cli import app as cli
from uavqirl.experiments.runs import RunSpec, resolve_params
from uavqirl.experiments.sweeps.sweep import run_specs
from uavqirl.model import limits
from uavqirl.model.planners.team_planning import plan_team, team_planner_bytes
from uavqirl.model.scenarios.scenario import Scenario


def team_scenario(tmp_path: Path, n: int, steps: int, formulation: str = "paper") -> Path:
    """An n x n team of two UAVs crossing the area (20 m cells), floor(E/T) = ``steps``."""
    side = 20 * n
    text = _team_toml(n, side, steps, formulation)
    path = tmp_path / f"team{n}-{steps}-{formulation}.toml"
    path.write_text(text, encoding="utf-8")
    return path


def _team_toml(n: int, side: int, steps: int, formulation: str) -> str:
    users = "".join(f"[[users]]\nposition_m = [{(37 * i) % side}, {(53 * i) % side}]\n"
                    "power_w = 1.0\nnoise_w = 1.0\nbandwidth_hz = 1e5\n" for i in range(3))
    return (f'name = "team{n}"\n[area]\nx_m = [0, {side}]\ny_m = [0, {side}]\n'
            f"cells = [{n}, {n}]\n[uav]\naltitude_m = 100\nspeed_mps = 10\nslot_s = 2\n"
            f"max_flight_s = {2 * steps}\n"
            f"start_m = [[10, {side - 10}], [{side - 10}, {side - 10}]]\n"
            f"destination_m = [[{side - 10}, 10], [10, 10]]\n"
            "[channel]\ncarrier_hz = 2e9\nbandwidth_hz = 10e6\n"
            f'[mdp]\nformulation = "{formulation}"\n' + users)


def needs_mib(line: str) -> float:
    """The estimate a refusal names, in MiB."""
    m = re.search(r"needs about ([0-9.]+) (MiB|GiB)", line)
    assert m, line
    return float(m.group(1)) * (1024 if m.group(2) == "GiB" else 1)


@pytest.fixture
def nothing_built(monkeypatch: pytest.MonkeyPatch) -> None:
    """Building a team model fails the test: a refusal must come before any allocation."""
    def boom(*args: object, **kwargs: object) -> None:
        raise AssertionError("the team model was built before the memory check")

    monkeypatch.setattr(team_module, "build_team_model", boom)


# ---------------------------------------------------------------------------------------------
# Refused before anything is allocated
# ---------------------------------------------------------------------------------------------
def test_train_of_a_team_too_large_to_plan_is_refused_first(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
        nothing_built: None) -> None:
    # 30 x 30 cells, 900 steps: the planner's int8 table alone is 901 x 901^2 bytes (697 MiB)
    path = team_scenario(tmp_path, 30, 900)
    monkeypatch.setenv(limits.MEMORY_LIMIT_ENV, "200MB")
    code = cli.main(["train", str(path), "--algorithm", "qirl", "--episodes", "1"])
    out, err = capsys.readouterr()
    assert_one_error_line(code, out, err, str(path), "area.cells = [30, 30]",
                          "floor(E/T) = 900", "planner", "memory limit", "UAVQIRL_MEMORY_LIMIT")
    assert needs_mib(err) >= 901 * 901**2 / 2**20


def test_a_100_by_100_team_is_refused_in_one_line(tmp_path: Path) -> None:
    # the planner's table would be 901 x 10001^2 bytes (84 GiB): refused under the address
    # space limit instead of an ArrayMemoryError after training
    path = team_scenario(tmp_path, 100, 900)
    res = run_limited("train", str(path), "--algorithm", "qlearning-egreedy", "--episodes", "1")
    assert_refused(res, str(path), "area.cells = [100, 100]", "GiB", "memory limit")
    assert needs_mib(res.stderr) >= 901 * 10001**2 / 2**20


def test_the_others_tables_are_counted(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                       nothing_built: None) -> None:
    # 'others' on 30 x 30 under arrive: each UAV's table has 1800 x 901 states of 4 actions
    sc = Scenario.load(team_scenario(tmp_path, 30, 120, "arrive"))
    monkeypatch.setenv(limits.MEMORY_LIMIT_ENV, "200MB")
    with pytest.raises(limits.MemoryLimitError, match="observation others") as err:
        train_team(sc, "qlearning-egreedy", 0, 1, observation="others", plan=False)
    assert needs_mib(str(err.value)) >= 2 * 1800 * 901 * 4 * 8 / 2**20


def _team_spec(scenario: Scenario) -> RunSpec:
    return RunSpec(algorithm="qlearning-egreedy", scenario=scenario, formulation="paper",
                   seed=0, episodes=5, params=resolve_params("qlearning-egreedy", {}))


def test_a_sweep_refuses_a_team_run_before_making_its_directory(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    path = team_scenario(tmp_path, 30, 900)
    monkeypatch.setenv(limits.MEMORY_LIMIT_ENV, "200MB")
    out = tmp_path / "out"
    with pytest.raises(limits.MemoryLimitError, match="needs about"):
        run_specs([_team_spec(Scenario.load(path))], out, {"kind": "sweep", "source": "s"},
                  workers=1, progress=False)
    assert not out.exists()
    sweep = tmp_path / "sw.toml"
    sweep.write_text(f'[sweep]\nepisodes = 5\nseeds = 1\nscenarios = ["{path}"]\n'
                     '[[sweep.algorithm]]\nname = "qlearning-egreedy"\n', encoding="utf-8")
    code = cli.main(["sweep", str(sweep), "--out", str(out), "--workers", "1",
                     "--no-progress"])
    stdout, err = capsys.readouterr()
    assert_one_error_line(code, stdout, err, str(path), "area.cells = [30, 30]", "memory limit")
    assert not out.exists()
    # the same command again is refused the same way, not as "an interrupted sweep"
    code = cli.main(["sweep", str(sweep), "--out", str(out), "--workers", "1",
                     "--no-progress"])
    stdout, err2 = capsys.readouterr()
    assert (code, err2) == (2, err)


def test_a_sweep_refuses_a_one_uav_run_over_the_limit_up_front(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # 200 x 200 cells, 2000 steps: the one-UAV planner's table alone is 2001 x 40000 bytes
    sc = Scenario.load(grid_scenario(tmp_path, 200, 2000))
    monkeypatch.setenv(limits.MEMORY_LIMIT_ENV, "50MB")
    spec = RunSpec(algorithm="qirl", scenario=sc, formulation="paper", seed=0, episodes=1,
                   params=resolve_params("qirl", {}))
    out = tmp_path / "out"
    with pytest.raises(limits.MemoryLimitError, match=r"area.cells = \[200, 200\]"):
        run_specs([spec], out, {"kind": "sweep", "source": "s"}, workers=1, progress=False)
    assert not out.exists()


# ---------------------------------------------------------------------------------------------
# The estimates are honest: never below the real peak, at most twice it
# ---------------------------------------------------------------------------------------------
FACTOR = 2.0


def _warm(tmp_path: Path) -> None:
    """Compile and import first: keep that out of the peaks."""
    small = Scenario.load(team_scenario(tmp_path, 3, 8, "arrive"))
    plan_team(small)
    for algorithm in team_module.TEAM_ALGORITHMS:
        for observation in team_module.TEAM_OBSERVATIONS:
            train_team(small, algorithm, 0, 3, observation=observation)


@pytest.mark.slow
@pytest.mark.parametrize(("n", "steps", "formulation", "observation", "episodes"), [
    (12, 30, "paper", "others", 10), (40, 160, "paper", "own", 200_000),
    (30, 120, "arrive", "own", 10)])
@pytest.mark.parametrize("algorithm", ["qirl", "qlearning-egreedy"])
def test_team_learner_estimate(tmp_path: Path, n: int, steps: int, formulation: str,
                               observation: str, episodes: int, algorithm: str) -> None:
    _warm(tmp_path)
    sc = Scenario.load(team_scenario(tmp_path, n, steps, formulation))
    cells = sc.n_cells
    own = cells if formulation == "paper" else 2 * cells
    estimate = (limits.team_model_bytes(2, cells, 3, cells**2 <= 1 << 20, False)
                + limits.team_learner_bytes(2, own, cells + 1 if observation == "others"
                                            else 1, cells, 3, episodes, 50, steps))
    ratio = estimate / traced_peak(lambda: train_team(sc, algorithm, 0, episodes,
                                                observation=observation, every=50,
                                                plan=False))
    assert 1.0 <= ratio <= FACTOR, ratio


@pytest.mark.slow
@pytest.mark.parametrize(("n", "steps"), [(12, 30), (16, 32)])
def test_team_planner_estimate(tmp_path: Path, n: int, steps: int) -> None:
    _warm(tmp_path)
    sc = Scenario.load(team_scenario(tmp_path, n, steps))
    cells = sc.n_cells
    estimate = (limits.team_model_bytes(2, cells, 3, True, False)
                + team_planner_bytes(cells, steps))
    ratio = estimate / traced_peak(lambda: plan_team(sc))
    assert 1.0 <= ratio <= FACTOR, ratio
