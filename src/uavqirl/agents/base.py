"""The learners' common ground: the `Agent` base class and the registry.

An algorithm is a subclass of `Agent` with three class attributes, ``name`` (what
``--algorithm`` and sweep files use), ``summary`` (one line) and ``hyperparameters`` (a tuple of
`Hyperparameter` specs of `uavqirl.agents.hyperparameters`: the only place where defaults and
ranges live). Registering it with `register_algorithm` makes it available everywhere
(``uavqirl.agents.training.train``, save/load, ``uavqirl algorithms``, the contract tests that
run over `ALGORITHMS`)::

    from uavqirl.agents import Agent, Hyperparameter, register_algorithm

    @register_algorithm
    class MyLearner(Agent):
        name = "my-learner"
        summary = "what it does, in one line"
        hyperparameters = (Hyperparameter("alpha", 0.1, "float", low=0.0, high=1.0,
                                          low_inclusive=False, doc="learning rate"),)

        def _initial_tables(self): ...      # name -> array, the learned state
        def _run(self, first_episode, returns, lengths, reached, trace): ...
        def greedy_table(self): ...
        def behaviour_probabilities(self): ...

``_run`` plays ``len(returns)`` learning episodes and fills the three output arrays (and
``trace``, for the first of them, where ``trace`` has rows). The built-in learners do it in one
Numba kernel built on `uavqirl.agents.kernels.train_loop` (`KernelAgent`); a user's learner may
do the same (see that module) or anything else, as long as it draws all its randomness from
``self.rng``.
"""

from __future__ import annotations

import difflib
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from uavqirl.agents.generators import generator_from_state
from uavqirl.agents.hyperparameters import Hyperparameter, HyperparameterError
from uavqirl.agents.kernels import (
    CHECKPOINT_COLUMNS,
    N_ACTIONS,
    NO_CHECKPOINTS,
    KernelModel,
    RolloutFigures,
    Tables,
    kernel_model,
    rollout_table,
)
from uavqirl.model.arrays import BoolArray, FloatArray, IntArray
from uavqirl.model.scenarios.scenario import Scenario
from uavqirl.model.uav.mdp import Model, build_model
from uavqirl.model.world.fading import fading_generator_of

__all__ = [
    "ALGORITHMS",
    "NO_TRACE",
    "TRACE_COLUMNS",
    "Agent",
    "Checkpointed",
    "EpisodeStats",
    "Hyperparameter",
    "HyperparameterError",
    "Trace",
    "generator_from_state",
    "get_algorithm",
    "register_algorithm",
]


TRACE_COLUMNS: tuple[str, ...] = (
    "cell", "steps_left", "state", "action", "next_cell", "next_state",
    "terminated", "truncated", "bumped",
)
"""Integer columns of a recorded episode (`Agent.learn_traced`); the reward is kept apart."""


# ---------------------------------------------------------------------------------------------
# Episode statistics and traces
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class EpisodeStats:
    """Per-episode figures of a `learn` call: return (physical units), length, arrival flag."""

    returns: FloatArray
    lengths: IntArray
    reached: BoolArray

    @classmethod
    def empty(cls, episodes: int) -> EpisodeStats:
        """Output arrays for ``episodes`` episodes (filled by a kernel)."""
        return cls(np.zeros(episodes, dtype=np.float64), np.zeros(episodes, dtype=np.int64),
                   np.zeros(episodes, dtype=np.bool_))

    @classmethod
    def concatenate(cls, parts: list[EpisodeStats]) -> EpisodeStats:
        """The stats of consecutive `learn` calls, one after the other."""
        if not parts:
            return cls.empty(0)
        return cls(np.concatenate([p.returns for p in parts]),
                   np.concatenate([p.lengths for p in parts]),
                   np.concatenate([p.reached for p in parts]))

    @property
    def steps(self) -> int:
        """Agent steps in all these episodes."""
        return int(self.lengths.sum())

    def __len__(self) -> int:
        """The number of episodes."""
        return int(self.returns.shape[0])


@dataclass(frozen=True)
class Trace:
    """The transitions of one learning episode, as the kernel saw them (for tests).

    ``steps[t]`` holds the `TRACE_COLUMNS` of step t; ``rewards[t]`` the reward the learner saw
    (scaled: ``model.reward / model.reward_scale``).
    """

    steps: IntArray
    rewards: FloatArray

    def column(self, name: str) -> IntArray:
        """One column of ``steps`` by name."""
        return self.steps[:, TRACE_COLUMNS.index(name)]


@dataclass(frozen=True)
class Checkpointed:
    """What `Agent.learn_checkpointed` gives.

    The episodes' statistics, one row per checkpoint (columns
    `uavqirl.agents.kernels.CHECKPOINT_COLUMNS`: episodes done over the learner's life, greedy
    return (physical units), reached (0/1), rebounds, sum of the rates of the cells entered,
    steps) and the flat cells of the last checkpoint's rollout, start included
    (empty without checkpoints).
    """

    stats: EpisodeStats
    checkpoints: FloatArray
    cells: IntArray


_RESOLVED: dict[tuple[Any, ...], dict[str, Any]] = {}
"""`Agent.resolve_hyperparameters`' valid results, by (class, given values and their types)."""


# ---------------------------------------------------------------------------------------------
# The Agent base class
# ---------------------------------------------------------------------------------------------
class Agent(ABC):
    """A tabular learner on a scenario's `Model`.

    Parameters
    ----------
    model:
        The MDP (`uavqirl.model.uav.mdp.build_model`); its formulation fixes the state space.
    hyperparameters:
        Values by name; missing ones take the spec's default. Unknown names, values of the
        wrong kind or out of range raise `HyperparameterError`.
    rng:
        The run's own generator (the actions' randomness comes from it; its state advances).
    fading_rng:
        The run's fading stream, drawn from only where the scenario samples fading rewards
        (``channel.fading_rewards = "sampled"``; None otherwise, whatever is given): by default
        `uavqirl.model.world.fading.fading_generator_of` ``(rng)``, the first child of the seed
        sequence ``rng`` was seeded from (`uavqirl.model.world.fading.fading_generator` of the
        seed).

    Attributes ``episodes_done`` (learning episodes so far: the schedules' position) and
    ``seed`` (the seed the run was started from, when known, for the record) are saved with
    the tables by `state_dict`.
    """

    name: ClassVar[str] = ""
    summary: ClassVar[str] = ""
    label: ClassVar[str] = ""  # how figures and reports name it; "" names it by ``name``
    colour: ClassVar[str] = ""  # its colour in every figure; "" picks a stable one by name
    hyperparameters: ClassVar[tuple[Hyperparameter, ...]] = ()
    count_tables: ClassVar[tuple[str, ...]] = ()
    """The tables that count updates (``visits``): integers from 0 to the steps learned so far.

    Each learning step makes one update, so no entry exceeds ``episodes_done`` x floor(E/T);
    `uavqirl.agents.policy_files.load_policy` refuses a file where one does."""
    paper_hyperparameters: ClassVar[Mapping[str, Any]] = MappingProxyType({})
    """The paper-faithful overrides of the defaults (empty: the defaults are the paper's).

    What ``uavqirl reproduce --hyperparameters paper`` runs: the values the paper states
    (gamma = 1, exploration annealed towards greedy), the tuned defaults for what it leaves
    open (docs/learners.md, "Paper-faithful settings"). Checked valid at registration.
    """

    def __init__(self, model: Model, hyperparameters: Mapping[str, Any] | None,
                 rng: np.random.Generator, *,
                 fading_rng: np.random.Generator | None = None) -> None:
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy.random.Generator, not {type(rng).__name__}")
        if fading_rng is not None and not isinstance(fading_rng, np.random.Generator):
            raise TypeError("fading_rng must be a numpy.random.Generator or None, not "
                            f"{type(fading_rng).__name__}")
        self.model = model
        self.params: dict[str, Any] = self.resolve_hyperparameters(hyperparameters)
        self.rng = rng
        self.fading_rng: np.random.Generator | None = None
        if model.fading.sampled:
            self.fading_rng = fading_generator_of(rng) if fading_rng is None else fading_rng
        self.episodes_done = 0
        self.seed: int | None = None
        self._tables: dict[str, NDArray[Any]] = {
            k: np.ascontiguousarray(v) for k, v in self._initial_tables().items()
        }

    # -- hyperparameters ----------------------------------------------------------------
    @classmethod
    def resolve_hyperparameters(cls, values: Mapping[str, Any] | None) -> dict[str, Any]:
        """All hyperparameters, defaults included, validated (raises `HyperparameterError`).

        Valid results are remembered per class and given values (with their types: 1, 1.0
        and True are told apart), so that the thousands of runs of a sweep validate each
        setting once; the caller gets a fresh dict each time.
        """
        given = dict(values or {})
        try:
            key = (cls, tuple(given.items()), tuple(map(type, given.values())))
            hit = _RESOLVED.get(key)
        except TypeError:  # an unhashable value: validate it (and refuse it) the long way
            key, hit = None, None
        if hit is not None:
            return dict(hit)
        specs = {h.name: h for h in cls.hyperparameters}
        unknown = [k for k in given if k not in specs]
        if unknown:
            close = difflib.get_close_matches(str(unknown[0]), list(specs), n=1, cutoff=0.5)
            hint = f"did you mean {close[0]!r}? " if close else ""
            raise HyperparameterError(
                f"{cls.name}: unknown hyperparameter {unknown[0]!r} ({hint}valid: "
                + (", ".join(specs) or "none") + ")")
        out = {n: h.validate(given.get(n, h.default), cls.name) for n, h in specs.items()}
        cls._check_combination(out)
        if key is not None and len(_RESOLVED) < 4096:
            _RESOLVED[key] = dict(out)
        return out

    @classmethod
    def _check_combination(cls, params: dict[str, Any]) -> None:
        """Checks that involve several hyperparameters (override; raise `HyperparameterError`)."""
        return None

    # -- learning ----------------------------------------------------------------------
    @abstractmethod
    def _initial_tables(self) -> dict[str, NDArray[Any]]:
        """The learned state before any episode, by name (saved and restored as it is)."""

    @abstractmethod
    def _run(self, first_episode: int, returns: FloatArray, lengths: IntArray,
             reached: BoolArray, trace: IntArray, trace_rewards: FloatArray) -> None:
        """Play ``len(returns)`` learning episodes numbered from ``first_episode``.

        Fills ``returns`` (physical units), ``lengths`` and ``reached``; where ``trace`` has
        rows, records the first episode's steps into ``trace`` (`TRACE_COLUMNS`) and
        ``trace_rewards``.
        """

    def learn(self, episodes: int) -> EpisodeStats:
        """Play and learn from ``episodes`` more episodes; returns their statistics.

        ``learn(a)`` then ``learn(b)`` gives bitwise the same tables, generator state and
        (concatenated) statistics as ``learn(a + b)``.
        """
        n = _episode_count(episodes)
        stats = EpisodeStats.empty(n)
        if n:
            self._run(self.episodes_done, stats.returns, stats.lengths, stats.reached,
                      *NO_TRACE)
            self.episodes_done += n
        return stats

    def learn_checkpointed(self, episodes: int, every: int) -> Checkpointed:
        """`learn` ``episodes`` episodes, measuring the greedy policy on the way.

        A greedy rollout (`uavqirl.model.uav.mdp.greedy_rollout` of `greedy_table`, bitwise) is
        taken
        whenever `episodes_done` reaches a multiple of ``every`` and after the last episode
        (``every`` = 0: after the last one only; none for 0 episodes). The tables, the
        generator and the statistics end bitwise as after `learn` in chunks with rollouts in
        between; the built-in learners do it all in one compiled call.
        """
        n = _episode_count(episodes)
        every = _episode_count(every)
        stats = EpisodeStats.empty(n)
        rows = np.zeros((n // every + 2 if every else 1, len(CHECKPOINT_COLUMNS)))
        cells = np.zeros(self.model.max_steps + 1, dtype=np.int64)
        c = 0
        if n:
            c = self._run_checkpointed(self.episodes_done, stats.returns, stats.lengths,
                                       stats.reached, every, rows, cells)
            self.episodes_done += n
        last = int(rows[c - 1, CHECKPOINT_COLUMNS.index("steps")]) if c else -1
        return Checkpointed(stats, rows[:c], cells[:last + 1])

    def _greedy_buffer(self) -> FloatArray:
        """A scratch (n_states, 4) array for the compiled checkpoints' greedy tables."""
        buf = self.__dict__.get("_greedy_buf")
        if buf is None:
            buf = np.zeros((self.model.n_states, N_ACTIONS))
            self.__dict__["_greedy_buf"] = buf
        return buf

    def _run_checkpointed(self, first_episode: int, returns: FloatArray, lengths: IntArray,
                          reached: BoolArray, every: int, checkpoints: FloatArray,
                          cells: IntArray) -> int:
        """`learn_checkpointed`'s work; returns the number of checkpoint rows written.

        Plays the episodes, writes the checkpoint rows (`CHECKPOINT_COLUMNS`) and the last
        rollout's cells.

        This default plays chunks with `_run` and measures in between; the built-in learners
        override it with one compiled call (`uavqirl.agents.kernels.train_loop`).
        """
        n, done, c = returns.shape[0], 0, 0
        while done < n:
            chunk = n - done if every == 0 else min(n - done,
                                                    every - (first_episode + done) % every)
            stop = done + chunk
            self._run(first_episode + done, returns[done:stop], lengths[done:stop],
                      reached[done:stop], *NO_TRACE)
            done = stop
            if every == 0 or (first_episode + done) % every == 0 or done == n:
                steps, total, arrived, rebounds, rates = rollout_table(
                    self.model, self.greedy_table(), cells)
                checkpoints[c] = (first_episode + done, total, arrived, rebounds, rates, steps)
                c += 1
        return c

    def learn_traced(self) -> tuple[EpisodeStats, Trace]:
        """Learn from one episode, recording its transitions (as `learn(1)` would, bitwise)."""
        stats = EpisodeStats.empty(1)
        steps = np.full((self.model.max_steps, len(TRACE_COLUMNS)), -1, dtype=np.int64)
        rewards = np.full(self.model.max_steps, np.nan, dtype=np.float64)
        self._run(self.episodes_done, stats.returns, stats.lengths, stats.reached, steps,
                  rewards)
        self.episodes_done += 1
        n = int(stats.lengths[0])
        return stats, Trace(steps[:n].copy(), rewards[:n].copy())

    # -- policies ------------------------------------------------------------------------
    @abstractmethod
    def greedy_table(self) -> FloatArray:
        """An (n_states, 4) array whose row argmax (ties: lowest action) is the greedy action."""

    @abstractmethod
    def behaviour_probabilities(self) -> FloatArray:
        """The behaviour policy now: (n_states, 4), each row a distribution over the actions."""

    def rollout_greedy(self, model: Model | None = None) -> tuple[RolloutFigures, IntArray]:
        """The greedy flight on ``model`` (default: its own): its figures and flat cells.

        The compiled rollout of `greedy_table` (`uavqirl.agents.kernels.rollout_table`: bitwise
        `uavqirl.model.uav.mdp.greedy_rollout`'s figures), cells start first. A learner whose
        greedy policy is no table (the deep learners) flies its own.
        """
        m = self.model if model is None else model
        cells = np.empty(m.max_steps + 1, dtype=np.int64)
        figures = rollout_table(m, self.greedy_table(), cells)
        return figures, cells[:figures.steps + 1]

    def greedy_actions(self) -> IntArray:
        """The greedy action of every state (ties to the lowest index)."""
        actions: IntArray = np.argmax(self.greedy_table(), axis=1).astype(np.int64)
        return actions

    @property
    def tables(self) -> dict[str, NDArray[Any]]:
        """The learned arrays by name (the agent's own: do not modify)."""
        return self._tables

    @property
    def scenario(self) -> Scenario:
        """The scenario the agent learns on."""
        return self.model.scenario

    # -- state -------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue bitwise: tables (copies), hyperparameters, position.

        Keys: ``algorithm``, ``hyperparameters``, ``episodes_done``, ``seed``,
        ``rng_state`` (``rng.bit_generator.state``), ``fading_rng_state`` (the fading
        stream's, only where the scenario samples fading rewards), ``formulation``,
        ``scenario_toml``,
        ``tables`` (name -> array).
        """
        return {
            "algorithm": self.name,
            "hyperparameters": dict(self.params),
            "episodes_done": int(self.episodes_done),
            "seed": self.seed,
            "rng_state": self.rng.bit_generator.state,
            **({} if self.fading_rng is None
               else {"fading_rng_state": self.fading_rng.bit_generator.state}),
            "formulation": self.model.formulation,
            "scenario_toml": self.model.scenario.to_toml(),
            "tables": {k: v.copy() for k, v in self._tables.items()},
        }

    @classmethod
    def from_state_dict(cls, state: Mapping[str, Any], model: Model | None = None) -> Agent:
        """Rebuild an agent from `state_dict` output (raises ValueError if it does not fit).

        ``model`` defaults to the one the state's scenario TOML and formulation describe.
        Called on `Agent` itself it dispatches on ``state["algorithm"]``.
        """
        algo = get_algorithm(str(state["algorithm"])) if cls is Agent else cls
        if algo.name != state["algorithm"]:
            raise ValueError(f"state is for algorithm {state['algorithm']!r}, not {algo.name!r}")
        if model is None:
            scenario = Scenario.from_toml(str(state["scenario_toml"]), source="<state>")
            model = build_model(scenario, str(state["formulation"]))
        elif model.formulation != state["formulation"]:
            raise ValueError(f"state is for formulation {state['formulation']!r}, the model is "
                             f"{model.formulation!r}")
        rng = generator_from_state(state["rng_state"])
        fading_state = state.get("fading_rng_state")
        if model.fading.sampled and fading_state is None:
            raise ValueError("state has no fading_rng_state: the scenario samples fading "
                             "rewards, so the run's fading stream must be saved with it")
        fading_rng = None if fading_state is None else generator_from_state(fading_state)
        agent = algo(model, state["hyperparameters"], rng, fading_rng=fading_rng)
        agent.episodes_done = _episode_count(state["episodes_done"])
        seed = state.get("seed")
        agent.seed = None if seed is None else int(seed)
        agent.load_tables(state["tables"])
        return agent

    def load_tables(self, tables: Mapping[str, Any]) -> None:
        """Replace the learned tables by copies of ``tables`` (name -> array).

        Raises ValueError unless the names, shapes and dtypes are exactly the agent's own.
        """
        expected = self._tables
        if set(tables) != set(expected):
            raise ValueError(f"{self.name}: tables {sorted(tables)} do not match the expected "
                             f"{sorted(expected)}")
        for k, ref in expected.items():
            arr = np.asarray(tables[k])
            if arr.shape != ref.shape or arr.dtype != ref.dtype:
                raise ValueError(f"{self.name}: table {k!r} has shape {arr.shape} and dtype "
                                 f"{arr.dtype}; expected {ref.shape} and {ref.dtype}")
            self._tables[k] = np.ascontiguousarray(arr.copy())

    def __repr__(self) -> str:
        """The class, the name, the scenario, the formulation and the episodes done."""
        return (f"<{type(self).__name__} {self.name!r} on {self.model.scenario.name!r} "
                f"({self.model.formulation}), {self.episodes_done} episodes>")


def _episode_count(episodes: Any) -> int:
    if isinstance(episodes, bool) or not isinstance(episodes, int | np.integer) or episodes < 0:
        raise ValueError(f"episodes = {episodes!r}: must be an integer >= 0")
    return int(episodes)


class KernelAgent(Agent):
    """An `Agent` whose learning runs in one compiled kernel: the built-in learners.

    See `uavqirl.agents.kernels`. A subclass names its kernel, ``_kernel`` (`train_loop` with
    its hooks and its ``fill_greedy``), as a ``staticmethod``, and gives its tables
    (`_kernel_tables`) and its hyperparameter array (`_hp`) in the kernel's order; `_run` (no
    checkpoints) and `_run_checkpointed` call it.
    """

    _kernel: ClassVar[Any]

    def __init__(self, model: Model, hyperparameters: Mapping[str, Any] | None,
                 rng: np.random.Generator, *,
                 fading_rng: np.random.Generator | None = None) -> None:
        super().__init__(model, hyperparameters, rng, fading_rng=fading_rng)
        self._m: KernelModel = kernel_model(model)

    def _fading_stream(self) -> np.random.Generator:
        # The kernels take a generator either way; with expected rewards it is never drawn from.
        return _UNUSED_FADING_RNG if self.fading_rng is None else self.fading_rng

    @abstractmethod
    def _kernel_tables(self) -> Tables:
        """The learned arrays as the kernel takes them (updated in place)."""

    @abstractmethod
    def _hp(self) -> FloatArray:
        """The hyperparameters as the kernel takes them."""

    def kernel_hyperparameters(self) -> FloatArray:
        """The hyperparameters as the kernels take them (the team learners share them)."""
        return self._hp()

    def _run(self, first_episode: int, returns: FloatArray, lengths: IntArray,
             reached: BoolArray, trace: IntArray, trace_rewards: FloatArray) -> None:
        self._kernel(self._m, self._kernel_tables(), self._hp(), self.rng,
                     self._fading_stream(), first_episode, returns, lengths, reached,
                     NO_CHECKPOINTS, *_NO_CHECKPOINT_BUFFERS, trace, trace_rewards)

    def _run_checkpointed(self, first_episode: int, returns: FloatArray, lengths: IntArray,
                          reached: BoolArray, every: int, checkpoints: FloatArray,
                          cells: IntArray) -> int:
        return int(self._kernel(
            self._m, self._kernel_tables(), self._hp(), self.rng, self._fading_stream(),
            first_episode, returns, lengths, reached, every, checkpoints, self._greedy_buffer(),
            cells, *NO_TRACE))


_UNUSED_FADING_RNG = np.random.default_rng(0)
"""The fading stream the kernels get under expected rewards: never drawn from."""

_NO_CHECKPOINT_BUFFERS: tuple[FloatArray, FloatArray, IntArray] = (
    np.zeros((0, len(CHECKPOINT_COLUMNS)), dtype=np.float64),
    np.zeros((0, N_ACTIONS), dtype=np.float64), np.zeros(0, dtype=np.int64))
"""Empty checkpoint rows, greedy table and cells, for kernel calls without checkpoints."""

NO_TRACE: tuple[IntArray, FloatArray] = (np.zeros((0, len(TRACE_COLUMNS)), dtype=np.int64),
                                          np.zeros(0, dtype=np.float64))
"""Empty trace buffers (0 rows: nothing is ever written to them), for untraced kernel calls."""


# ---------------------------------------------------------------------------------------------
# The registry
# ---------------------------------------------------------------------------------------------
ALGORITHMS: dict[str, type[Agent]] = {}
"""Registered algorithms by name (`register_algorithm` adds to it)."""


def register_algorithm(spec: type[Agent], *, replace: bool = False) -> type[Agent]:
    """Register an `Agent` subclass under its ``name`` (usable as a class decorator).

    Checks that the name is new (unless ``replace``), that the hyperparameter names are
    distinct and that every default and the paper-faithful set (`Agent.paper_hyperparameters`)
    are valid. Returns the class.
    """
    if not (isinstance(spec, type) and issubclass(spec, Agent)):
        raise TypeError(f"register_algorithm takes an Agent subclass, not {spec!r}")
    name = spec.name
    if not isinstance(name, str) or not name or any(c.isspace() for c in name):
        raise ValueError(f"{spec.__name__}.name = {name!r}: must be a non-empty word")
    if name in ALGORITHMS and ALGORITHMS[name] is not spec and not replace:
        raise ValueError(f"algorithm {name!r} is already registered "
                         f"({ALGORITHMS[name].__qualname__}); pass replace=True to replace it")
    names = [h.name for h in spec.hyperparameters]
    if len(set(names)) != len(names):
        raise ValueError(f"{name}: hyperparameter names repeat: {names}")
    for h in spec.hyperparameters:
        h.validate(h.default, name)
    spec.resolve_hyperparameters(None)
    spec.resolve_hyperparameters(spec.paper_hyperparameters)
    ALGORITHMS[name] = spec
    return spec


def get_algorithm(name: str) -> type[Agent]:
    """The registered algorithm called ``name``; raises `HyperparameterError` if none is."""
    try:
        return ALGORITHMS[name]
    except (KeyError, TypeError):
        raise HyperparameterError(
            f"unknown algorithm {name!r} (algorithms: " + ", ".join(ALGORITHMS) + ")"
        ) from None
