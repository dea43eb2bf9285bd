"""A reproduction's options: the checkpoint interval and the hyperparameter sets (tunings).

`ReproduceConfig` checks them, `tuned_runs` pairs every run with its set, a run both sets share
runs once, and the tables carry a ``tuning`` column; the paper-faithful runs use exactly the
learners' `paper_hyperparameters` on top of their defaults.
"""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from tests.shared import ALGORITHMS
from uavqirl.agents import get_algorithm
from uavqirl.cli.app import main
from uavqirl.model.scenarios.scenario import Scenario
from uavqirl.studies.reproduce import ReproduceConfig, reproduce


def test_the_defaults_checkpoint_every_10_episodes_with_the_tuned_set() -> None:
    config = ReproduceConfig.make(seeds=1, episodes=30)
    assert config.checkpoint_every == 10
    assert config.tunings == ("tuned",)
    assert {r.checkpoint_every for r in config.runs()} == {10}
    assert config.command() == "uavqirl reproduce --seeds 1 --episodes 30"


@pytest.mark.parametrize(("kwargs", "needle"), [
    ({"tunings": "tuned,tuned"}, "--hyperparameters tuned,tuned"),
    ({"tunings": "paper,best"}, "--hyperparameters paper,best"),
    ({"tunings": ""}, "--hyperparameters "),
    ({"checkpoint_every": 0}, "--checkpoint-every 0"),
])
def test_bad_options_are_refused_naming_the_option_and_value(kwargs: dict[str, object],
                                                               needle: str) -> None:
    with pytest.raises(ValueError, match=needle):
        ReproduceConfig.make(seeds=1, episodes=10, **kwargs)  # type: ignore[arg-type]


@pytest.mark.parametrize("argv", [["--hyperparameters", "fast"], ["--checkpoint-every", "-5"]])
def test_the_cli_refuses_bad_options_in_one_line(argv: list[str], tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    assert main(["reproduce", "--out", str(out), "--no-progress", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err
    assert argv[0] in err
    assert argv[1] in err
    assert not out.exists()


def test_paper_runs_use_the_paper_faithful_overrides_on_top_of_the_defaults() -> None:
    config = ReproduceConfig.make(seeds=2, episodes=40, tunings="paper,tuned")
    assert config.command().endswith("--hyperparameters paper,tuned")
    pairs = config.tuned_runs()
    assert [t for t, _ in pairs] == ["paper"] * (len(pairs) // 2) + ["tuned"] * (len(pairs) // 2)
    for tuning, spec in pairs:
        cls = get_algorithm(spec.algorithm)
        expected = {h.name: h.default for h in cls.hyperparameters}
        if tuning == "paper":
            expected.update(cls.paper_hyperparameters)
        if "anneal_episodes" in expected:
            expected["anneal_episodes"] = 40  # the baselines anneal over the run
        assert spec.hyperparameters == cls.resolve_hyperparameters(expected)
        assert spec.checkpoint_every == 10
    # a run both sets name (the same hyperparameters) is one run
    ids = [spec.run_id for _, spec in pairs]
    assert [r.run_id for r in config.runs()] == list(dict.fromkeys(ids))
    # the policy saved for the map is the first set's QiRL seed 0, once per setting
    saved = [(t, s.scenario.name, s.formulation) for t, s in pairs if s.save_policy]
    assert saved
    assert {t for t, *_ in saved} == {"paper"}
    assert len(saved) == len(set(saved))


@pytest.mark.slow
def test_a_reproduction_of_both_sets_tables_every_run_under_each(
        tiny: Scenario, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # Boltzmann's paper-faithful set made its defaults here, so that one learner's two sets
    # name the same runs (as a learner whose paper_hyperparameters are empty does)
    overrides = ReproduceConfig.overrides

    def same_for_boltzmann(self: ReproduceConfig, algorithm: str, tuning: str = "tuned"
                           ) -> dict[str, object]:
        return overrides(self, algorithm, "tuned" if algorithm == "qlearning-boltzmann"
                         else tuning)

    monkeypatch.setattr(ReproduceConfig, "overrides", same_for_boltzmann)
    config = ReproduceConfig(seeds=2, episodes=30, algorithms=ALGORITHMS, scenarios=(tiny,),
                             formulations=("arrive",), checkpoint_every=7,
                             tunings=("paper", "tuned"))
    summary = reproduce(tmp_path / "r", config, workers=1, progress=False)
    distinct = len(config.runs())
    assert summary["runs"] == summary["ran"] == distinct < len(config.tuned_runs())
    runs = pd.read_parquet(tmp_path / "r" / "runs.parquet")
    cp = pd.read_parquet(tmp_path / "r" / "checkpoints.parquet")
    ep = pd.read_parquet(tmp_path / "r" / "episodes.parquet")
    keys = ["algorithm", "scenario", "formulation", "tuning", "seed"]
    assert len(runs) == len(config.tuned_runs()) == len(runs.drop_duplicates(keys))
    assert sorted(runs["tuning"].unique()) == ["paper", "tuned"]
    assert set(ep.groupby(keys).size()) == {30}
    assert set(cp.groupby(keys)["episode"].apply(tuple)) == {(7, 14, 21, 28, 30)}
    for _, row in runs.iterrows():
        cls = get_algorithm(row["algorithm"])
        params = json.loads(row["hyperparameters"])
        for name, value in cls.paper_hyperparameters.items():
            if row["tuning"] == "paper" and row["algorithm"] != "qlearning-boltzmann":
                assert params[name] == value
    # the learner whose two sets agree ran once, and its rows are the same under both
    by = runs.set_index(keys)
    shared = 0
    for algorithm in ALGORITHMS:
        a = by.xs((algorithm, "tiny", "arrive", "paper"), level=keys[:4])
        b = by.xs((algorithm, "tiny", "arrive", "tuned"), level=keys[:4])
        if (a["hyperparameters"] == b["hyperparameters"]).all():
            shared += 1
            pd.testing.assert_frame_equal(a, b)
    assert shared == 1
    assert distinct == len(config.tuned_runs()) - config.seeds
    meta = json.loads((tmp_path / "r" / "meta.json").read_text())
    assert meta["tunings"] == ["paper", "tuned"]
    assert meta["checkpoint_every"] == 7
    assert set(meta["hyperparameters_by_tuning"]) == {"paper", "tuned"}
