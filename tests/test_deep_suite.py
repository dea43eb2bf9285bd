"""`uavqirl reproduce --suite deep`: equal env-step budgets and the cost to the threshold.

The budget rule (`uavqirl.studies.budgets`) on hand-made records; the cost table
(`uavqirl.reporting.numbers.costs`) against sums done here by hand; and a tiny deep
reproduction whose recorded budgets are recomputed from its own episodes table.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from tests.shared import TINY_TOML
from uavqirl import Scenario
from uavqirl.experiments.runs import RunSpec, resolve_params
from uavqirl.reporting.numbers.costs import cost_table
from uavqirl.studies.budgets import apply_step_budgets, needs_step_budgets, step_budgets
from uavqirl.studies.reproduce import ReproduceConfig
from uavqirl.studies.suites import get_suite


def _spec(algorithm: str, seed: int, formulation: str = "paper", **params: Any) -> RunSpec:
    return RunSpec(algorithm, Scenario.from_toml(TINY_TOML), formulation, seed, 4,
                   resolve_params(algorithm, params or None))


def test_the_deep_suite_runs_both_observations_of_both_deep_learners_beside_the_paper_s() -> None:
    suite = get_suite("deep")
    assert suite.scenarios == ("paper-env1", "paper-env2", "city-manhattan-32")
    config = ReproduceConfig.make(seeds=2, suite="deep")
    assert set(config.algorithms) == {"qirl", "qlearning-egreedy", "qlearning-boltzmann",
                                      "ppo", "ppo-view", "dqn", "dqn-view"}
    assert config.formulations == ("paper", "arrive")
    assert config.episodes == suite.episodes
    assert config.command() == f"uavqirl reproduce --seeds 2 --episodes {suite.episodes} " \
                               "--suite deep"
    assert needs_step_budgets(config.tuned_runs())


def test_a_deep_run_gets_the_mean_episode_length_of_its_setting_s_tabular_runs() -> None:
    runs = [("tuned", _spec("qirl", 0)), ("tuned", _spec("qlearning-egreedy", 1)),
            ("tuned", _spec("qirl", 0, "arrive")), ("tuned", _spec("ppo", 0)),
            ("tuned", _spec("ppo", 0, "arrive")), ("tuned", _spec("dqn", 0, steps_per_episode=7))]
    records = {runs[0][1].run_id: {"curves": {"length": [10, 10, 3, 2]}},
               runs[1][1].run_id: {"curves": {"length": [9, 1, 1, 1]}},
               runs[2][1].run_id: {"curves": {"length": [4, 4, 3, 4]}}}
    budgets = step_budgets(runs, records)
    # paper: 37 steps over 8 episodes = 4.625 -> 5; arrive: 15 / 4 = 3.75 -> 4
    assert budgets == {("tiny", "paper", "tuned"): 5, ("tiny", "arrive", "tuned"): 4}
    half = {runs[0][1].run_id: {"curves": {"length": [3, 4]}}, runs[1][1].run_id:
            {"curves": {"length": [1]}}, runs[2][1].run_id: {"curves": {"length": [1]}}}
    assert step_budgets(runs, half)[("tiny", "paper", "tuned")] == 3  # 8 / 3 = 2.67 -> 3
    out = dict((s.algorithm + s.formulation, s) for _, s in apply_step_budgets(runs, budgets))
    assert out["ppopaper"].hyperparameters["steps_per_episode"] == 5
    assert out["ppoarrive"].hyperparameters["steps_per_episode"] == 4
    assert out["dqnpaper"].hyperparameters["steps_per_episode"] == 7  # given: kept
    assert out["qirlpaper"] == runs[0][1]
    assert out["ppopaper"].run_id != runs[3][1].run_id
    with pytest.raises(RuntimeError, match="not finished"):
        step_budgets(runs, {})
    assert not needs_step_budgets([r for r in runs if r[1].algorithm == "ppo"])
    assert not needs_step_budgets([r for r in runs if r[1].algorithm == "qirl"])


def test_the_cost_to_theta_is_counted_in_env_steps_and_seconds() -> None:
    keys = {"scenario": "tiny", "formulation": "paper", "tuning": "tuned", "seed": 0}
    runs = pd.DataFrame([
        {"algorithm": "qirl", **keys, "episodes": 4, "wall_s": 2.0, "hyperparameters": "{}"},
        {"algorithm": "ppo", **keys, "episodes": 4, "wall_s": 3.0,
         "hyperparameters": json.dumps({"steps_per_episode": 6})},
        {"algorithm": "dqn", **keys, "episodes": 4, "wall_s": 1.0,
         "hyperparameters": json.dumps({"steps_per_episode": 0})}])
    episodes = pd.DataFrame([{"algorithm": "qirl", **keys, "episode": e, "length": n}
                             for e, n in zip([1, 2, 3, 4], [10, 6, 3, 1], strict=True)])
    checkpoints = pd.DataFrame(
        [{"algorithm": a, **keys, "episode": e, "quality": q}
         for a, qs in (("qirl", (0.5, 0.95)), ("ppo", (0.2, 0.92)), ("dqn", (0.1, 0.3)))
         for e, q in zip((2, 4), qs, strict=True)])
    costs = cost_table(runs, episodes, checkpoints, {"tiny": Scenario.from_toml(TINY_TOML)},
                       0.9).set_index("algorithm")
    assert costs.loc["qirl", "env_steps"] == 20
    assert costs.loc["qirl", "greedy_episodes"] == 4
    assert costs.loc["qirl", "steps_to_theta"] == 20
    assert costs.loc["qirl", "seconds_to_theta"] == pytest.approx(2.0)
    assert costs.loc["ppo", "env_steps"] == 24
    assert costs.loc["ppo", "steps_to_theta"] == 24
    assert costs.loc["ppo", "seconds_to_theta"] == pytest.approx(3.0)
    assert math.isinf(costs.loc["dqn", "steps_to_theta"])
    assert costs.loc["dqn", "env_steps"] == 4 * Scenario.from_toml(TINY_TOML).max_steps
    at_half = cost_table(runs, episodes, checkpoints, {"tiny": Scenario.from_toml(TINY_TOML)},
                         0.5).set_index("algorithm")
    assert at_half.loc["qirl", "steps_to_theta"] == 16  # episode 2: 10 + 6 steps
    assert at_half.loc["qirl", "seconds_to_theta"] == pytest.approx(2.0 * 16 / 20)


@pytest.mark.slow
def test_a_deep_reproduction_records_the_budgets_its_tabular_runs_gave(tmp_path: Path) -> None:
    pytest.importorskip("jax", reason="the deep extra is not installed")
    from uavqirl.studies.reproduce import reproduce

    config = ReproduceConfig(seeds=2, episodes=20, checkpoint_every=10,
                             algorithms=("qirl", "qlearning-egreedy", "ppo"),
                             scenarios=(Scenario.from_toml(TINY_TOML),), formulations=("paper",),
                             suite="deep")
    out = tmp_path / "deep"
    summary = reproduce(out, config, progress=False, workers=1)
    assert summary["runs"] == summary["ran"] == 6
    episodes = pd.read_parquet(out / "episodes.parquet")
    tabular = episodes[episodes["algorithm"] != "ppo"]
    expected = math.floor(tabular["length"].sum() / len(tabular) + 0.5)
    meta = json.loads((out / "meta.json").read_text())
    assert meta["step_budgets"] == [{"scenario": "tiny", "formulation": "paper",
                                     "tuning": "tuned", "steps_per_episode": expected,
                                     "env_steps_per_run": 20 * expected}]
    runs = pd.read_parquet(out / "runs.parquet")
    ppo = runs[runs["algorithm"] == "ppo"]
    assert len(ppo) == 2
    assert {json.loads(h)["steps_per_episode"] for h in ppo["hyperparameters"]} == {expected}
    report = (out / "report.md").read_text()
    assert "## Cost to the threshold" in report
    assert f"tiny · paper: {expected}" in report
    again = reproduce(out, config, progress=False, resume=True, workers=1)
    assert again["ran"] == 0
    assert again["skipped"] == 6
    assert np.isfinite(runs["wall_s"]).all()
