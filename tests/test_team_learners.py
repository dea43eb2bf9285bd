"""Team learners: one UAV learns what the single learner learns; two UAVs learn and are scored."""

from __future__ import annotations

import numpy as np
import pytest

from tests.shared import two_uavs
from uavqirl.agents.base import get_algorithm
from uavqirl.agents.team import TEAM_ALGORITHMS, train_team
from uavqirl.model.objectives import team_quality
from uavqirl.model.scenarios.scenario import Scenario
from uavqirl.model.teams.team import build_team_model
from uavqirl.model.uav.mdp import build_model


@pytest.mark.parametrize("preset", ["paper-env1", "urban-env1-rayleigh-sampled"])
@pytest.mark.parametrize("formulation", ["paper", "arrive"])
@pytest.mark.parametrize("algorithm", TEAM_ALGORITHMS)
def test_a_team_of_one_learns_the_single_learners_tables(algorithm: str, formulation: str,
                                                         preset: str) -> None:
    sc = Scenario.load(preset)
    agent = get_algorithm(algorithm)(build_model(sc, formulation), None,
                                     np.random.default_rng(np.random.SeedSequence(4)))
    stats = agent.learn(30)
    team = train_team(sc, algorithm, seed=4, episodes=30, formulation=formulation, every=0,
                      plan=False)
    for name, table in agent.tables.items():
        if name in team.tables[0]:
            assert np.array_equal(team.tables[0][name], table), name
    assert list(team.lengths) == list(stats.lengths)


def test_two_uavs_learn_and_are_scored_against_the_team_optimum() -> None:
    team = build_team_model(two_uavs(), "arrive")
    result = train_team(team, "qlearning-egreedy", seed=0, episodes=400, every=100,
                        optimum=150.0)
    assert list(result.checkpoints[:, 0]) == [100, 200, 300, 400]
    assert result.returns.shape == (400,)
    for row, q in zip(result.checkpoints, result.qualities, strict=True):
        assert q == team_quality(row[1], bool(row[3]), 150.0)
        assert q >= 0.0
    assert result.final_quality == result.qualities[-1]


def test_the_others_observation_indexes_a_larger_table() -> None:
    result = train_team(two_uavs(), "qirl", seed=1, episodes=3, every=0, observation="others",
                        plan=False)
    n_states = 100  # paper: the cell
    assert result.tables[0]["probabilities"].shape == (n_states * 101, 4)
    assert np.isnan(result.qualities).all()


def test_team_quality_rule() -> None:
    assert team_quality(75.0, False, 150.0) == 0.5
    assert team_quality(75.0, True, 150.0) == 0.0
    assert team_quality(-5.0, False, 150.0) == 0.0
    assert team_quality(5.0, False, 0.0) == 0.0


@pytest.mark.parametrize(("kwargs", "text"), [
    ({"algorithm": "qirl-grover"}, "algorithm"),
    ({"observation": "all"}, "observation"),
    ({"episodes": 0}, "episodes"),
    ({"every": -1}, "every"),
])
def test_bad_arguments_are_refused(kwargs: dict[str, object], text: str) -> None:
    with pytest.raises(ValueError, match=text):
        train_team(two_uavs(), **kwargs)  # type: ignore[arg-type]


def test_uavqirl_multi_train_is_train_team() -> None:
    import uavqirl.multi

    a = uavqirl.multi.train(two_uavs(), "qlearning-egreedy", seed=2, episodes=5, every=0,
                            plan=False)
    b = train_team(two_uavs(), "qlearning-egreedy", seed=2, episodes=5, every=0, plan=False)
    assert np.array_equal(a.returns, b.returns)
    assert np.array_equal(a.tables[1]["q"], b.tables[1]["q"])
