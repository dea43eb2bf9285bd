"""The paper-faithful hyperparameter sets (`Agent.paper_hyperparameters`).

What the paper states, checked against the text's own values: gamma = 1 for every learner
(Section III and Algorithm 1's input), one constant learning rate, and Q-learning's exploration
annealed towards greedy (from uniform for epsilon-greedy).
"""

from __future__ import annotations

from types import MappingProxyType

import pytest

from uavqirl.agents import ALGORITHMS, Agent, get_algorithm
from uavqirl.agents.base import register_algorithm

BUILTIN = ("qirl", "qirl-grover", "qlearning-egreedy", "qlearning-boltzmann")


def test_the_base_class_has_an_empty_read_only_set() -> None:
    assert dict(Agent.paper_hyperparameters) == {}
    assert isinstance(Agent.paper_hyperparameters, MappingProxyType)


@pytest.mark.parametrize("name", BUILTIN)
def test_every_learner_runs_the_paper_with_gamma_one_and_a_constant_rate(name: str) -> None:
    cls = get_algorithm(name)
    paper = cls.resolve_hyperparameters(cls.paper_hyperparameters)
    assert paper["gamma"] == 1.0
    assert paper["alpha_schedule"] == "constant"
    # only overrides of existing hyperparameters, and read-only
    assert set(cls.paper_hyperparameters) <= {h.name for h in cls.hyperparameters}
    with pytest.raises(TypeError):
        cls.paper_hyperparameters["gamma"] = 0.5  # type: ignore[index]


def test_qirl_forms_share_one_paper_set() -> None:
    assert (dict(get_algorithm("qirl").paper_hyperparameters)
            == dict(get_algorithm("qirl-grover").paper_hyperparameters))


@pytest.mark.parametrize(("name", "explore"), [("qlearning-egreedy", "epsilon"),
                                               ("qlearning-boltzmann", "tau")])
def test_exploration_anneals_towards_greedy(name: str, explore: str) -> None:
    paper = get_algorithm(name).resolve_hyperparameters(get_algorithm(name).paper_hyperparameters)
    assert paper[f"{explore}_final"] == 0.01
    assert paper[f"{explore}_initial"] > paper[f"{explore}_final"]
    if explore == "epsilon":
        assert paper["epsilon_initial"] == 1.0  # uniform at the start


def test_registration_refuses_an_invalid_paper_set() -> None:
    base = get_algorithm("qirl")

    class Broken(base):  # type: ignore[valid-type, misc]
        name = "broken-paper-set"
        paper_hyperparameters = MappingProxyType({"gamma": 2.0})

    with pytest.raises(ValueError, match="gamma"):
        register_algorithm(Broken)
    assert "broken-paper-set" not in ALGORITHMS
