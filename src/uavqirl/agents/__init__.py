"""The learners: QiRL (exp and Grover forms) and Q-learning baselines, behind one registry.

``ALGORITHMS`` maps a name to an `Agent` subclass; `get_algorithm` looks one up (an unknown
name raises `HyperparameterError`, a ValueError); `register_algorithm` adds one (see
`uavqirl.agents.base` for how to write a learner). Built in:

``qirl``                 QiRL, Algorithm 1 (`QiRL`)
``qirl-grover``          QiRL, exact Grover form (`QiRLGrover`)
``qlearning-egreedy``    Q-learning, annealed epsilon-greedy (`QLearningEpsilonGreedy`)
``qlearning-boltzmann``  Q-learning, annealed Boltzmann (`QLearningBoltzmann`)
``dqn``, ``ppo``         deep RL (rejax, JAX; the ``deep`` extra) on the one-hot state + time
``dqn-view``, ``ppo-view``  the same on the map-centred view (`uavqirl.agents.deep.learners`)

Hyperparameter sets (`uavqirl.agents.hyperparameter_sets`): `load_set` reads ``tuned`` (the
defaults), ``paper`` (`Agent.paper_hyperparameters`), a shipped set (`set_names`) or a set file
into a `HyperparameterSet`, whose ``overrides`` are what a run changes from the defaults;
`set_to_toml` writes a set file's text.

Every learner runs its episodes in a compiled Numba kernel built on the one shared episode loop
(`uavqirl.agents.kernels.episode_loop`) and draws all randomness from its own generator.
"""

from __future__ import annotations

from uavqirl.agents.base import (
    ALGORITHMS,
    TRACE_COLUMNS,
    Agent,
    EpisodeStats,
    Hyperparameter,
    HyperparameterError,
    KernelAgent,
    Trace,
    get_algorithm,
    register_algorithm,
)
from uavqirl.agents.generators import generator_from_state
from uavqirl.agents.hyperparameter_sets import (
    SET_FORMAT,
    SET_VERSION,
    SHARES,
    HyperparameterSet,
    HyperparameterSetError,
    is_set_file,
    load_set,
    set_names,
    set_to_toml,
)
from uavqirl.agents.hyperparameters import Search
from uavqirl.agents.qirl import QIRL_HYPERPARAMETERS, QiRL, QiRLGrover
from uavqirl.agents.qlearning import QLearningBoltzmann, QLearningEpsilonGreedy

BUILT_IN: tuple[str, ...] = tuple(ALGORITHMS)
"""The paper's learners (tabular), in registration order: what ``reproduce`` runs by default."""

# The deep learners register after the paper's (the registry's order); no JAX is imported.
from uavqirl.agents.deep.learners import DEEP_ALGORITHMS, is_deep  # noqa: E402

__all__ = [
    "ALGORITHMS",
    "BUILT_IN",
    "DEEP_ALGORITHMS",
    "QIRL_HYPERPARAMETERS",
    "SET_FORMAT",
    "SET_VERSION",
    "SHARES",
    "TRACE_COLUMNS",
    "Agent",
    "EpisodeStats",
    "Hyperparameter",
    "HyperparameterError",
    "HyperparameterSet",
    "HyperparameterSetError",
    "KernelAgent",
    "QLearningBoltzmann",
    "QLearningEpsilonGreedy",
    "QiRL",
    "QiRLGrover",
    "Search",
    "Trace",
    "generator_from_state",
    "get_algorithm",
    "is_deep",
    "is_set_file",
    "load_set",
    "register_algorithm",
    "set_names",
    "set_to_toml",
]
