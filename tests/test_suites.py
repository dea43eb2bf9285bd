"""`uavqirl reproduce --suite`: the suites' scenarios and runs, the thermal-noise presets, the
option's errors, and a tiny reproduction of the realistic suite."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pandas as pd
import pytest

from tests.cli_errors import assert_one_error_line
from tests.shared import ALGORITHMS, FORMULATIONS
from uavqirl.cli.app import main
from uavqirl.model.scenarios.scenario import Scenario
from uavqirl.studies.reproduce import ReproduceConfig, reproduce
from uavqirl.studies.suites import SUITES, SuiteError, get_suite

REALISTIC = ("paper-env1", "paper-env2", "paper-env1-thermal", "paper-env2-thermal", "urban-env1",
             "urban-env1-rayleigh", "urban-env1-rayleigh-sampled", "uma-av-env1",
             "uma-av-env1-sampled")


def test_the_paper_suite_is_todays_reproduction() -> None:
    config = ReproduceConfig.make(seeds=2, episodes=30)
    assert config.suite == "paper"
    assert config.scenarios == ("paper-env1", "paper-env2")
    assert config.command() == "uavqirl reproduce --seeds 2 --episodes 30"
    assert config == ReproduceConfig.make(seeds=2, episodes=30, suite="paper")
    assert config.runs() == ReproduceConfig(seeds=2, episodes=30).runs()
    assert get_suite("paper").out == "results/reproduce"


def test_the_realistic_suite_runs_every_learner_on_its_worlds_both_formulations() -> None:
    config = ReproduceConfig.make(seeds=2, episodes=30, suite="realistic")
    assert config.scenarios == REALISTIC
    assert config.command() == "uavqirl reproduce --seeds 2 --episodes 30 --suite realistic"
    runs = config.runs()
    expected = [(s, f, a, seed) for s in REALISTIC for f in FORMULATIONS for a in ALGORITHMS
                for seed in range(2)]
    assert [(r.scenario.name, r.formulation, r.algorithm, r.seed) for r in runs] == expected
    assert len({r.run_id for r in runs}) == len(expected)
    assert get_suite("realistic").out == "results/reproduce-realistic"
    assert "sampled" in get_suite("realistic").note


def test_the_city_suite_runs_longer_with_sparser_checkpoints_unless_told() -> None:
    city = get_suite("city")
    assert city.scenarios == ("city-manhattan-32", "city-mixed-50")
    for name in city.scenarios:
        assert Scenario.load(name).city_map is not None
    config = ReproduceConfig.make(seeds=2, suite="city")
    assert (config.episodes, config.checkpoint_every) == (20000, 100)
    assert config.command() == ("uavqirl reproduce --seeds 2 --episodes 20000 --suite city "
                                "--checkpoint-every 100")
    quick = ReproduceConfig.make(quick=True, suite="city")
    assert quick.episodes == 2000
    told = ReproduceConfig.make(seeds=1, episodes=300, checkpoint_every=30, suite="city")
    assert (told.episodes, told.checkpoint_every) == (300, 30)
    paper = ReproduceConfig.make(seeds=1)
    assert (paper.episodes, paper.checkpoint_every) == (2000, 10)  # the paper's suite unchanged


@pytest.mark.slow
@pytest.mark.parametrize("name", list(SUITES))
def test_a_suites_report_states_the_budget_that_ran_not_the_suites_defaults(
        name: str, tiny: Scenario, tmp_path: Path) -> None:
    """``reproduce --quick`` or ``--episodes`` runs another budget than a suite's default: the
    report's introduction says what the tables hold (here 100 episodes, checkpoints every
    10), and the suite's note, which it repeats, names no budget at all."""
    from tests.test_report import BUDGET, make_data
    from uavqirl.reporting.documents.report import ReportData, build_report
    from uavqirl.studies.reproduce import DEFAULT_EPISODES, QUICK_EPISODES

    suite = get_suite(name)
    assert "episode" not in suite.note.lower()
    assert "measured every" not in suite.note
    data = make_data(tiny)
    data = ReportData(data.episodes, data.checkpoints, data.runs, data.optima, data.scenarios,
                      data.policies, {**data.meta, "suite": name, "suite_note": suite.note})
    text = build_report(data, tmp_path).markdown.read_text(encoding="utf-8")
    intro = text.split("\n## Verdicts", 1)[0]
    assert f"Each run learned for {BUDGET} episodes, its greedy policy measured every 10 " \
           "episodes and after the last." in intro
    for default in {suite.episodes, suite.quick_episodes, DEFAULT_EPISODES, QUICK_EPISODES,
                    suite.checkpoint_every} - {None, BUDGET, 10}:
        assert str(default) not in intro, default


@pytest.mark.parametrize(("name", "needle"), [("bogus", "unknown suite"),
                                              ("Multi", "unknown suite")])
def test_unknown_suites_are_refused_naming_the_option_and_value(name: str, needle: str) -> None:
    with pytest.raises(SuiteError, match=f"^--suite '?{name}'?: {needle}"):
        ReproduceConfig.make(seeds=1, episodes=10, suite=name)
    with pytest.raises(SuiteError, match=f"--suite '?{name}"):
        ReproduceConfig(suite=name)
    assert name not in SUITES


@pytest.mark.parametrize("name", ["multi-uav", "nowhere"])
def test_the_cli_refuses_an_unknown_suite_in_one_line(name: str, tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    code = main(["reproduce", "--suite", name, "--out", str(out), "--no-progress"])
    captured = capsys.readouterr()
    assert_one_error_line(code, captured.out, captured.err, "--suite", name)
    assert not out.exists()


@pytest.mark.parametrize(("argv", "folder", "suite"), [
    ([], "results/reproduce", "paper"),
    (["--suite", "paper"], "results/reproduce", "paper"),
    (["--suite", "realistic"], "results/reproduce-realistic", "realistic"),
    (["--suite", "realistic", "--out", "mine"], "mine", "realistic"),
    (["--suite", "city"], "results/reproduce-city", "city"),
])
def test_the_cli_passes_the_suite_and_its_default_folder(
        argv: list[str], folder: str, suite: str, monkeypatch: pytest.MonkeyPatch) -> None:
    import uavqirl.studies.reproduce as module

    seen: dict[str, object] = {}

    def fake(out: str, config: ReproduceConfig, **_: object) -> dict[str, object]:
        seen.update(out=out, config=config)
        raise SystemExit(0)

    monkeypatch.setattr(module, "reproduce", fake)
    with pytest.raises(SystemExit):
        main(["reproduce", "--seeds", "1", "--episodes", "5", "--no-progress", *argv])
    config = seen["config"]
    assert isinstance(config, ReproduceConfig)
    assert seen["out"] == folder
    assert config.suite == suite
    assert config.scenarios == get_suite(suite).scenarios


# ---------------------------------------------------------------------------------------------
# The thermal-noise presets: the paper's layouts, sigma^2 from -174 dBm/Hz over w_k
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize(("name", "paper"), [("paper-env1-thermal", "paper-env1"),
                                             ("paper-env2-thermal", "paper-env2")])
@pytest.mark.parametrize("cell", [(0, 9), (6, 3)])
def test_thermal_presets_rate_field_is_free_space_over_thermal_noise(
        name: str, paper: str, cell: tuple[int, int]) -> None:
    thermal, base = Scenario.load(name), Scenario.load(paper)
    ix, iy = cell
    x, y = 10.0 + 20.0 * ix, 10.0 + 20.0 * iy  # cell centres of the 200 m x 200 m, 10 x 10 grid
    rates = thermal.user_rate_field()[ix, iy]
    assert len(thermal.users) == len(base.users) == 5
    total = 0.0
    for k, (mine, theirs) in enumerate(zip(thermal.users, base.users, strict=True)):
        assert tuple(mine.position_m) == tuple(theirs.position_m)
        gx, gy = mine.position_m
        d = math.sqrt((x - gx) ** 2 + (y - gy) ** 2 + 100.0 ** 2)
        path_loss_db = 20 * math.log10(d) + 20 * math.log10(2e9) - 147.55  # free space
        w = 2e6
        sigma2 = 10 ** ((-174 - 30) / 10) * w
        rate = w * math.log2(1 + 1.0 * 10 ** (-path_loss_db / 10) / sigma2)
        assert rates[k] == pytest.approx(rate, rel=1e-12)
        total += rate
    assert thermal.reward_field()[ix, iy] == pytest.approx(total, rel=1e-12)


def test_thermal_noise_flattens_the_paper_field() -> None:
    for env in ("paper-env1", "paper-env2"):
        paper = Scenario.load(env).reward_field()
        thermal = Scenario.load(f"{env}-thermal").reward_field()
        assert thermal.min() / thermal.max() > paper.min() / paper.max()


# ---------------------------------------------------------------------------------------------
# A tiny realistic reproduction
# ---------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_a_tiny_realistic_reproduction_writes_its_report_and_verdicts(tmp_path: Path) -> None:
    config = ReproduceConfig(seeds=1, episodes=30, suite="realistic",
                             algorithms=("qirl", "qlearning-egreedy"),
                             scenarios=get_suite("realistic").scenarios)
    out = tmp_path / "realistic"
    summary = reproduce(out, config, workers=1, progress=False)
    assert summary["runs"] == len(REALISTIC) * 2 * 2
    meta = json.loads((out / "meta.json").read_text(encoding="utf-8"))
    assert meta["scenarios"] == list(REALISTIC)
    assert meta["suite"] == "realistic"
    assert meta["command"].startswith("uavqirl reproduce --seeds 1 --episodes 30 --suite "
                                      "realistic (algorithms qirl,qlearning-egreedy")
    report = (out / "report.md").read_text(encoding="utf-8")
    assert get_suite("realistic").note in report
    for name in REALISTIC:
        assert f"{name} · paper" in report
        assert f"{name} · arrive" in report
        assert (out / "scenarios" / f"{name}.toml").is_file()
    verdicts = json.loads((out / "verdicts.json").read_text(encoding="utf-8"))
    assert verdicts
    runs = pd.read_parquet(out / "runs.parquet")
    assert sorted(set(runs["scenario"])) == sorted(REALISTIC)
    # beside the paper's world: every twin pair in the meta and a row of each table
    assert meta["suite_twins"] == dict(get_suite("realistic").twins)
    assert "## Beside the paper's world" in report
    section = report.split("## Beside the paper's world")[1].split("\n## ")[0]
    for name, twin in get_suite("realistic").twins:
        assert twin in meta["scenarios"]
        assert f"| {name} |" in section
        assert f"| {name} · arrive |" in section
    assert "differ from the twin's" in section
    assert set(runs["formulation"]) == set(FORMULATIONS)


@pytest.mark.slow
def test_a_tiny_city_reproduction_flies_around_the_buildings(tmp_path: Path) -> None:
    config = ReproduceConfig(seeds=1, episodes=40, suite="city", checkpoint_every=20,
                             algorithms=("qirl", "qlearning-egreedy"),
                             scenarios=get_suite("city").scenarios)
    out = tmp_path / "city"
    summary = reproduce(out, config, workers=1, progress=False)
    assert summary["runs"] == 2 * 2 * 2
    runs = pd.read_parquet(out / "runs.parquet")
    for _, run in runs.iterrows():
        sc = Scenario.load(str(run["scenario"]))
        free = sc.free_cells()
        cells = json.loads(run["trajectory"]) if isinstance(run["trajectory"], str) \
            else run["trajectory"]
        assert all(free[int(c[0]), int(c[1])] for c in cells)  # never inside a blocked cell
    optima = pd.read_parquet(out / "optima.parquet")
    assert set(optima["scenario"]) == set(get_suite("city").scenarios)
    report = (out / "report.md").read_text(encoding="utf-8")
    assert get_suite("city").note in report
    assert "Each run learned for 40 episodes, its greedy policy measured every 20 episodes" \
        in report  # what ran, not the suite's 20000 and 100
    assert "20000" not in report
    assert "city-mixed-50 · arrive" in report
