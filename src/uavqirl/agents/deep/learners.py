"""The deep learners ``dqn``, ``ppo``, ``dqn-view`` and ``ppo-view``, registered like the others.

Importing this module needs no JAX: the classes, their hyperparameters (defaults, ranges,
searches) and the registry entries are plain Python, so ``uavqirl algorithms``, hyperparameter
sets and ``tune``'s search space see them without the ``deep`` extra. Building one (to train,
or to load a policy file) calls `uavqirl.agents.deep.requirements.require_deep`, which says in
one line what to install.

A deep learner learns in env steps, not episodes. Its budget is the tabular runs' one
converted: ``episodes`` x ``steps_per_episode`` env steps (0, the default: the scenario's step
budget floor(E/T)); ``uavqirl reproduce --suite deep`` sets ``steps_per_episode`` to the
tabular runs' mean episode length, so every learner gets the same env steps. Its checkpoints
fall every ``checkpoint_every`` budget episodes; their ``episode`` column counts budget
episodes (env steps / ``steps_per_episode``), while the per-episode records count the real
episodes played, in the order they ended. Seeds are trained vmapped in one compiled call
(`uavqirl.agents.deep.runs.train_deep`); the learned state saved in a policy file is the
network parameters (the greedy policy's and, for PPO, the critic's).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from uavqirl.agents.base import Agent, register_algorithm
from uavqirl.agents.hyperparameters import GAMMA_SEARCH, Hyperparameter, Search
from uavqirl.agents.kernels import RolloutFigures
from uavqirl.model.arrays import BoolArray, FloatArray, IntArray
from uavqirl.model.uav.mdp import Model

__all__ = ["DEEP_ALGORITHMS", "DQNLearner", "DQNViewLearner", "DeepAgent", "PPOLearner",
           "PPOViewLearner", "is_deep"]


def _common(lr: float) -> tuple[Hyperparameter, ...]:
    return (
        Hyperparameter("learning_rate", lr, "float", low=0.0, low_inclusive=False,
                       doc="Adam's step size", search=Search(1e-5, 1e-2)),
        Hyperparameter("gamma", 0.99, "float", low=0.0, high=1.0,
                       doc="discount factor", search=GAMMA_SEARCH),
        Hyperparameter("hidden", 64, "int", low=1, high=4096,
                       doc="units per hidden layer (ReLU)",
                       search=Search(values=(32, 64, 128, 256))),
        Hyperparameter("layers", 2, "int", low=1, high=8, doc="hidden layers of the MLP"),
        Hyperparameter("max_grad_norm", 0.5, "float", low=0.0, low_inclusive=False,
                       doc="gradients clipped to this global norm"),
        Hyperparameter("steps_per_episode", 0, "int", low=0,
                       doc="env steps per budget episode (0: the step budget floor(E/T))"),
    )


class DeepAgent(Agent):
    """A deep learner: rejax's algorithm on the JAX environment (module docstring).

    ``tables`` are the network parameters, flattened (``actor/...``, ``critic/...`` or
    ``q/...``), as a policy file stores them. The greedy policy is the network's argmax at
    the observation (`observation`: ``onehot`` or ``view``), which includes the time left, so
    it is no function of the tabular state alone: `greedy_table` is refused, and greedy flights
    are flown by the network (`rollout_greedy`).
    """

    kind: ClassVar[str] = ""  # "ppo" or "dqn"
    observation: ClassVar[str] = "onehot"

    def __init__(self, model: Model, hyperparameters: Mapping[str, Any] | None,
                 rng: np.random.Generator, *,
                 fading_rng: np.random.Generator | None = None) -> None:
        from uavqirl.agents.deep.requirements import require_deep

        require_deep()
        if model.fading.sampled:
            raise ValueError(f"{model.scenario.source}: the deep learners take expected "
                             "rewards only (channel.fading_rewards = \"sampled\" is refused)")
        super().__init__(model, hyperparameters, rng, fading_rng=fading_rng)

    def _initial_tables(self) -> dict[str, NDArray[Any]]:
        from uavqirl.agents.deep.runs import initial_parameters

        return initial_parameters(self)

    def _run(self, first_episode: int, returns: FloatArray, lengths: IntArray,
             reached: BoolArray, trace: IntArray, trace_rewards: FloatArray) -> None:
        raise ValueError(f"{self.name}: a deep learner trains through uavqirl.agents.training."
                         "train (all its episodes in one call), not Agent.learn")

    def greedy_table(self) -> FloatArray:
        """Refused: the greedy policy is no table (the class docstring)."""
        raise ValueError(f"{self.name}: the greedy policy reads the time left, so it has no "
                         "table over the tabular states; use rollout_greedy")

    def behaviour_probabilities(self) -> FloatArray:
        """Refused: the behaviour policy is no table (the class docstring)."""
        raise ValueError(f"{self.name}: the behaviour policy reads the time left, so it has no "
                         "table over the tabular states")

    def rollout_greedy(self, model: Model | None = None) -> tuple[RolloutFigures, IntArray]:
        """The network's greedy flight, flown in JAX, its figures replayed in float64."""
        from uavqirl.agents.deep.runs import fly_greedy

        return fly_greedy(self, self.model if model is None else model)


PPO_HYPERPARAMETERS: tuple[Hyperparameter, ...] = (
    *_common(3e-4),
    Hyperparameter("gae_lambda", 0.95, "float", low=0.0, high=1.0,
                   doc="GAE's lambda", search=Search(0.8, 0.99)),
    Hyperparameter("clip_eps", 0.2, "float", low=0.0, high=1.0, low_inclusive=False,
                   doc="PPO's clipping of the probability ratio", search=Search(0.05, 0.4)),
    Hyperparameter("ent_coef", 0.01, "float", low=0.0, doc="entropy bonus coefficient",
                   search=Search(1e-4, 0.1)),
    Hyperparameter("vf_coef", 0.5, "float", low=0.0, doc="value loss coefficient"),
    Hyperparameter("num_envs", 16, "int", low=1, high=4096, doc="environments per seed"),
    Hyperparameter("num_steps", 128, "int", low=1, high=65536,
                   doc="steps per environment and update"),
    Hyperparameter("num_epochs", 4, "int", low=1, high=100, doc="epochs per update",
                   search=Search(1, 10)),
    Hyperparameter("num_minibatches", 4, "int", low=1, high=4096,
                   doc="minibatches per epoch (must divide num_envs x num_steps)"),
)

DQN_HYPERPARAMETERS: tuple[Hyperparameter, ...] = (
    *_common(5e-4),
    Hyperparameter("eps_start", 1.0, "float", low=0.0, high=1.0,
                   doc="exploration epsilon at the start"),
    Hyperparameter("eps_end", 0.05, "float", low=0.0, high=1.0,
                   doc="exploration epsilon at the end of its schedule",
                   search=Search(0.01, 0.2)),
    Hyperparameter("exploration_fraction", 0.5, "float", low=0.0, high=1.0,
                   low_inclusive=False, doc="share of the budget over which epsilon falls",
                   search=Search(0.05, 0.95)),
    Hyperparameter("buffer_size", 50_000, "int", low=1, doc="replay buffer transitions"),
    Hyperparameter("fill_buffer", 1_000, "int", low=0,
                   doc="env steps of uniform actions before learning starts"),
    Hyperparameter("batch_size", 64, "int", low=1, doc="minibatch size",
                   search=Search(values=(32, 64, 128, 256))),
    Hyperparameter("target_update_freq", 500, "int", low=1,
                   doc="env steps between copies into the target network",
                   search=Search(50, 5000)),
    Hyperparameter("num_envs", 4, "int", low=1, high=4096, doc="environments per seed"),
    Hyperparameter("num_epochs", 1, "int", low=1, high=100,
                   doc="gradient steps per collection of num_envs steps"),
    Hyperparameter("ddqn", "yes", "choice", choices=("yes", "no"),
                   doc="double DQN's target (yes) or plain DQN's (no)"),
)


@register_algorithm
class PPOLearner(DeepAgent):
    """PPO (rejax) on the one-hot tabular state and the time left."""

    name = "ppo"
    summary = "PPO (rejax, JAX), one-hot tabular state + time left, seeds vmapped"
    label = "PPO"
    colour = "#009e73"
    kind = "ppo"
    observation = "onehot"
    hyperparameters = PPO_HYPERPARAMETERS

    @classmethod
    def _check_combination(cls, params: dict[str, Any]) -> None:
        from uavqirl.agents.hyperparameters import HyperparameterError

        batch = params["num_envs"] * params["num_steps"]
        if batch % params["num_minibatches"]:
            raise HyperparameterError(
                f"{cls.name}: num_minibatches = {params['num_minibatches']} must divide "
                f"num_envs x num_steps = {batch}")


@register_algorithm
class PPOViewLearner(PPOLearner):
    """PPO on the map-centred view and the time left."""

    name = "ppo-view"
    summary = "PPO (rejax, JAX), map-centred view + time left, seeds vmapped"
    label = "PPO (view)"
    colour = "#b8860b"
    observation = "view"


@register_algorithm
class DQNLearner(DeepAgent):
    """Double DQN (rejax) on the one-hot tabular state and the time left."""

    name = "dqn"
    summary = "double DQN (rejax, JAX), one-hot tabular state + time left, seeds vmapped"
    label = "DQN"
    colour = "#000000"
    kind = "dqn"
    observation = "onehot"
    hyperparameters = DQN_HYPERPARAMETERS


@register_algorithm
class DQNViewLearner(DQNLearner):
    """Double DQN on the map-centred view and the time left."""

    name = "dqn-view"
    summary = "double DQN (rejax, JAX), map-centred view + time left, seeds vmapped"
    label = "DQN (view)"
    colour = "#999999"
    observation = "view"


DEEP_ALGORITHMS: tuple[str, ...] = ("dqn", "dqn-view", "ppo", "ppo-view")
"""The deep learners' names."""


def is_deep(algorithm: str | type[Agent] | Agent) -> bool:
    """Whether a learner (a name, a class or an agent) is one of the deep learners."""
    if isinstance(algorithm, str):
        return algorithm in DEEP_ALGORITHMS
    cls = algorithm if isinstance(algorithm, type) else type(algorithm)
    return issubclass(cls, DeepAgent)
