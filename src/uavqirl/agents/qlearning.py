"""Tabular Q-learning with annealed epsilon-greedy or Boltzmann exploration (the paper's baselines).

One update (`q_update`: ``Q(s,a) += alpha [R + gamma max_a' Q(s',a') - Q(s,a)]``, with
``max Q(s') = 0`` where the episode terminated, and bootstrapping at truncation) and one
annealing schedule (`uavqirl.agents.kernels.schedule_value`) serve both explorations; they
differ only in their ``select``.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import Any, ClassVar, NamedTuple

import numba
import numpy as np
from numpy.typing import NDArray

from uavqirl.agents.base import (
    Hyperparameter,
    HyperparameterError,
    KernelAgent,
    register_algorithm,
)
from uavqirl.agents.hyperparameters import GAMMA_SEARCH, Search
from uavqirl.agents.kernels import (
    N_ACTIONS,
    KernelModel,
    compiled_kernel,
    copy_first_table,
    exp_nonpositive,
    greedy_action,
    inverse_cdf,
    learning_rate,
    schedule_value,
    train_loop,
)
from uavqirl.model.arrays import BoolArray, FloatArray, IntArray

__all__ = ["QLearningBoltzmann", "QLearningEpsilonGreedy", "QTables", "boltzmann_select",
           "egreedy_select", "q_begin", "q_learner_update", "q_update"]


def _common(explore: str, initial: float, final: float, low: float, high: float | None,
            low_inclusive: bool, what: str, alpha: float, gamma: float,
            initial_search: Search | None, final_search: Search | None
            ) -> tuple[Hyperparameter, ...]:
    # Searched by ``uavqirl tune`` (`Search`): alpha, gamma (a ladder up to 1, the paper's),
    # the exploration parameter named by the caller and the schedule's length and shape.
    return (
        Hyperparameter("alpha", alpha, "float", low=0.0, high=1.0, low_inclusive=False,
                       doc="learning rate (its initial value under robbins-monro)",
                       search=Search(0.01, 0.99)),
        Hyperparameter("alpha_schedule", "constant", "choice",
                       choices=("constant", "robbins-monro"),
                       doc="constant alpha, or alpha / (1 + n(s,a))^omega with n(s,a) the "
                           "earlier updates of (s, a)"),
        Hyperparameter("omega", 0.8, "float", low=0.5, high=1.0, low_inclusive=False,
                       doc="exponent of the robbins-monro learning rate"),
        Hyperparameter("gamma", gamma, "float", low=0.0, high=1.0,
                       doc="discount factor (the paper: 1; the tuned default discounts, see "
                           "docs/learners.md)", search=GAMMA_SEARCH),
        Hyperparameter(f"{explore}_initial", initial, "float", low=low, high=high,
                       low_inclusive=low_inclusive, doc=f"{what} at episode 0",
                       search=initial_search),
        Hyperparameter(f"{explore}_final", final, "float", low=low, high=high,
                       low_inclusive=low_inclusive,
                       doc=f"{what} from episode anneal_episodes on", search=final_search),
        Hyperparameter("schedule", "exponential", "choice", choices=("linear", "exponential"),
                       doc=f"annealing of {explore}: linear, or geometric (exponential) from "
                           "initial to final", search=Search()),
        Hyperparameter("anneal_episodes", 2000, "int", low=1,
                       doc=f"episodes over which {explore} anneals (absolute episode count: "
                           "resumed training continues the schedule)",
                       search=Search(0.05, 1.0, relative_to="episodes")),
    )


# positions in the kernels' hyperparameter array
_ALPHA, _GAMMA, _RM, _OMEGA, _INITIAL, _FINAL, _ANNEAL, _EXPONENTIAL = range(8)


class QTables(NamedTuple):
    """A Q-learner's arrays as its kernel takes them (updated in place)."""

    q: FloatArray  # (n_states, 4)
    visits: IntArray  # (n_states, 4)


@numba.njit(inline="always")
def q_update(
    q: FloatArray, visits: IntArray, hp: FloatArray, s: int, a: int, r: float, s2: int,
    terminal: bool,
) -> None:
    """``Q(s,a) += alpha_n [R + gamma max Q(s') - Q(s,a)]``; max Q(s') = 0 where terminated."""
    n = visits[s, a]
    visits[s, a] = n + 1
    alpha = learning_rate(hp[_ALPHA], hp[_RM], hp[_OMEGA], n)
    best = 0.0
    if not terminal:  # max Q(s'), as a tree (no branch on which action is best)
        best = max(max(q[s2, 0], q[s2, 1]), max(q[s2, 2], q[s2, 3]))
    q[s, a] += alpha * (r + hp[_GAMMA] * best - q[s, a])


@numba.njit(inline="always")
def _begin(hp: FloatArray, episode: int) -> float:
    return schedule_value(hp[_INITIAL], hp[_FINAL], hp[_ANNEAL], hp[_EXPONENTIAL], episode)


@numba.njit(inline="always")
def _update(
    tables: QTables, hp: FloatArray, s: int, a: int, r: float, s2: int, terminal: bool,
    bumped: bool,
) -> None:
    q_update(tables.q, tables.visits, hp, s, a, r, s2, terminal)


@numba.njit(inline="always")
def egreedy_select(
    tables: QTables, hp: FloatArray, epsilon: float, s: int, rng: np.random.Generator
) -> int:
    """The epsilon-greedy ``select``: a uniform action with probability epsilon, else greedy.

    Draw order: one uniform u1 (explore if u1 < epsilon), then, only when exploring, one
    uniform u2 for the action floor(4 u2) (exact: 4 u2 is a scaling by a power of two).
    """
    if rng.random() < epsilon:
        a = int(rng.random() * N_ACTIONS)
        return a if a < N_ACTIONS else N_ACTIONS - 1
    return greedy_action(tables.q, s)


@numba.njit(inline="always")
def boltzmann_select(
    tables: QTables, hp: FloatArray, tau: float, s: int, rng: np.random.Generator
) -> int:
    """The Boltzmann ``select``: an action drawn from softmax(Q(s, .) / tau).

    Stable: weights e^z with z = (Q - max Q) (1 / tau) <= 0, computed by `exp_nonpositive`;
    one uniform draw scaled by the total weight, inverse CDF, lowest index on ties.
    """
    q = tables.q
    m = max(max(q[s, 0], q[s, 1]), max(q[s, 2], q[s, 3]))
    inv_tau = 1.0 / tau
    w0 = exp_nonpositive((q[s, 0] - m) * inv_tau)
    w1 = exp_nonpositive((q[s, 1] - m) * inv_tau)
    w2 = exp_nonpositive((q[s, 2] - m) * inv_tau)
    w3 = exp_nonpositive((q[s, 3] - m) * inv_tau)
    return inverse_cdf(w0, w1, w2, w3, rng.random() * (w0 + w1 + w2 + w3))


q_begin = _begin
"""The Q-learners' ``begin`` (epsilon or tau of an episode), for loops other than `train_loop`."""
q_learner_update = _update
"""The Q-learners' ``update`` (`q_update` of the step), likewise."""


@compiled_kernel
def qlearning_egreedy_kernel(
    m: KernelModel, tables: QTables, hp: FloatArray, rng: np.random.Generator,
    fading_rng: np.random.Generator, first: int,
    returns: FloatArray, lengths: IntArray, reached: BoolArray, every: int,
    checkpoints: FloatArray, greedy: FloatArray, cells: IntArray, trace: IntArray,
    trace_rewards: FloatArray,
) -> int:
    """Q-learning with annealed epsilon-greedy exploration: `train_loop` with its hooks."""
    return train_loop(m, tables, hp, rng, fading_rng, first, returns, lengths, reached,
                      every, checkpoints, greedy, cells, trace, trace_rewards, _begin,
                      egreedy_select, _update, copy_first_table)


@compiled_kernel
def qlearning_boltzmann_kernel(
    m: KernelModel, tables: QTables, hp: FloatArray, rng: np.random.Generator,
    fading_rng: np.random.Generator, first: int,
    returns: FloatArray, lengths: IntArray, reached: BoolArray, every: int,
    checkpoints: FloatArray, greedy: FloatArray, cells: IntArray, trace: IntArray,
    trace_rewards: FloatArray,
) -> int:
    """Q-learning with annealed Boltzmann exploration: `train_loop` with its hooks."""
    return train_loop(m, tables, hp, rng, fading_rng, first, returns, lengths, reached,
                      every, checkpoints, greedy, cells, trace, trace_rewards, _begin,
                      boltzmann_select, _update, copy_first_table)


class _QLearningBase(KernelAgent):
    """Shared parts of the two Q-learning agents (tables, hyperparameter array, schedule)."""

    _explore = ""
    count_tables: ClassVar[tuple[str, ...]] = ("visits",)

    def _kernel_tables(self) -> QTables:
        return QTables(self._tables["q"], self._tables["visits"])

    @classmethod
    def _check_combination(cls, params: dict[str, Any]) -> None:
        if params["schedule"] == "exponential":
            for end in ("initial", "final"):
                key = f"{cls._explore}_{end}"
                if params[key] <= 0.0:
                    raise HyperparameterError(
                        f"{cls.name}: hyperparameter {key} = {params[key]!r}: must be > 0 "
                        'with schedule = "exponential" (or use schedule = "linear")')

    def _hp(self) -> NDArray[np.float64]:
        p = self.params
        return np.array([p["alpha"], p["gamma"],
                         1.0 if p["alpha_schedule"] == "robbins-monro" else 0.0, p["omega"],
                         p[f"{self._explore}_initial"], p[f"{self._explore}_final"],
                         float(p["anneal_episodes"]),
                         1.0 if p["schedule"] == "exponential" else 0.0], dtype=np.float64)

    def _initial_tables(self) -> dict[str, NDArray[Any]]:
        s = self.model.n_states
        return {"q": np.zeros((s, N_ACTIONS)),
                "visits": np.zeros((s, N_ACTIONS), dtype=np.int64)}

    def exploration(self, episode: int | None = None) -> float:
        """Epsilon or tau at ``episode`` (default: the next one, ``episodes_done``)."""
        e = self.episodes_done if episode is None else int(episode)
        hp = self._hp()
        return float(schedule_value(hp[_INITIAL], hp[_FINAL], hp[_ANNEAL], hp[_EXPONENTIAL], e))

    def greedy_table(self) -> FloatArray:
        """The action values Q."""
        return self._tables["q"].copy()


@register_algorithm
class QLearningEpsilonGreedy(_QLearningBase):
    """Tabular Q-learning with annealed epsilon-greedy exploration.

    Q(s, a) starts at 0; each step explores with probability epsilon (a uniform action) and
    otherwise takes the greedy action (ties to the lowest index). Draw order per step: one
    uniform u1, explore if ``u1 < epsilon``; when exploring, a second uniform u2 gives the
    action ``floor(4 u2)``. Epsilon anneals per episode from ``epsilon_initial`` to
    ``epsilon_final`` over ``anneal_episodes`` (absolute) episodes, linearly or geometrically.
    Rewards are in units of the largest cell rate. Tables: ``q``, ``visits`` (n_states, 4).
    Parameters: see `Agent`.
    """

    name = "qlearning-egreedy"
    label = "Q-learning, ε-greedy"
    colour = "#D55E00"
    summary = "Q-learning, annealed epsilon-greedy exploration"
    # Defaults from the fair tuning on random layouts (docs/learners.md, benchmarks/tuning.py,
    # benchmarks/tuning_record.json): alpha = 0.76, epsilon 1 -> 0.119, gamma = 0.95, tied
    # (within 0.005) with the best of 27 by final quality and the fastest of those tied.
    hyperparameters = _common("epsilon", 1.0, 0.119, 0.0, 1.0, True, "exploration probability",
                              alpha=0.76, gamma=0.95, initial_search=None,
                              final_search=Search(0.001, 0.5))
    # The paper: gamma = 1, epsilon annealed "alongside the learning progress" (here from 1,
    # uniform, to 0.01, near greedy, geometrically over the run); a constant alpha (the tuned
    # value: the paper gives none).
    paper_hyperparameters: ClassVar[Mapping[str, Any]] = MappingProxyType(
        {"gamma": 1.0, "alpha_schedule": "constant", "epsilon_initial": 1.0,
         "epsilon_final": 0.01, "schedule": "exponential"})
    _explore = "epsilon"
    _kernel = staticmethod(qlearning_egreedy_kernel)

    def behaviour_probabilities(self) -> FloatArray:
        """Epsilon / 4 everywhere plus 1 - epsilon on the greedy action, at the current epsilon."""
        eps = self.exploration()
        q = self._tables["q"]
        out = np.full(q.shape, eps / N_ACTIONS)
        out[np.arange(q.shape[0]), np.argmax(q, axis=1)] += 1.0 - eps
        return out


@register_algorithm
class QLearningBoltzmann(_QLearningBase):
    """Tabular Q-learning with annealed Boltzmann (softmax) exploration.

    Each step samples ``softmax(Q(s, .) / tau)``, computed stably (weights ``e^z``,
    ``z = (Q - max Q) (1 / tau) <= 0``, by `uavqirl.agents.kernels.exp_nonpositive`) with one
    uniform draw (inverse CDF scaled by the total weight, ties to the lowest index).
    tau is in units of the scaled reward (largest cell rate = 1) and anneals like epsilon in
    `QLearningEpsilonGreedy`. Tables: ``q``, ``visits`` (n_states, 4). Parameters: see `Agent`.
    """

    name = "qlearning-boltzmann"
    label = "Q-learning, Boltzmann"
    colour = "#CC79A7"
    summary = "Q-learning, annealed Boltzmann (softmax) exploration"
    # Defaults from the fair tuning on random layouts (docs/learners.md, benchmarks/tuning.py,
    # benchmarks/tuning_record.json): alpha = 0.24, tau 3.16 -> 0.01, gamma = 0.95, tied
    # (within 0.005) with the best of 27 by final quality and the fastest of those tied.
    hyperparameters = _common("tau", 3.16, 0.01, 0.0, None, False,
                              "softmax temperature (units of the largest cell rate)",
                              alpha=0.24, gamma=0.95, initial_search=Search(0.1, 100.0),
                              final_search=None)
    # The paper: gamma = 1, tau annealed "alongside the learning progress" (from the tuned
    # tau_initial to 0.01, near greedy, geometrically over the run); a constant alpha (the
    # tuned value: the paper gives none).
    paper_hyperparameters: ClassVar[Mapping[str, Any]] = MappingProxyType(
        {"gamma": 1.0, "alpha_schedule": "constant", "tau_final": 0.01,
         "schedule": "exponential"})
    _explore = "tau"
    _kernel = staticmethod(qlearning_boltzmann_kernel)

    def behaviour_probabilities(self) -> FloatArray:
        """softmax(Q / tau) per state, at the current tau."""
        tau = self.exploration()
        q = self._tables["q"]
        w = np.exp((q - q.max(axis=1, keepdims=True)) / tau)
        return np.asarray(w / w.sum(axis=1, keepdims=True), dtype=np.float64)
