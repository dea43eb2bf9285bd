"""Training and evaluating learners (``uavqirl train`` / ``evaluate``).

``train(scenario, algorithm, episodes, seed=...)`` builds the model, seeds the run's own
generator (`uavqirl.agents.generators.run_generator`), compiles the learner's kernel apart
(``compile_s``), learns in one call with the greedy policy measured every ``checkpoint_every``
episodes and at the end (quality: `uavqirl.model.objectives`). ``evaluate`` runs a policy
greedily and with its behaviour policy. Policy files (``save_policy`` / ``load_policy``,
`PolicyFileError`) live in `uavqirl.agents.policy_files` and are importable from here too.
"""

from __future__ import annotations

import time
import weakref
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from uavqirl.agents.base import ALGORITHMS, Agent, EpisodeStats, get_algorithm
from uavqirl.agents.deep.learners import is_deep
from uavqirl.agents.generators import run_generator
from uavqirl.agents.kernels import (
    CHECKPOINT_COLUMNS,
    RolloutFigures,
    kernel_model,
    rollout_table,
    run_behaviour,
)
from uavqirl.agents.policy_files import (
    POLICY_FORMAT,
    POLICY_FORMAT_VERSION,
    PolicyFileError,
    load_policy,
    save_policy,
)
from uavqirl.model import objectives
from uavqirl.model.arrays import FloatArray, IntArray
from uavqirl.model.limits import (
    agent_bytes,
    check_memory,
    check_seed,
    evaluate_episode_bytes,
    grid_where,
    model_bytes,
    model_kept_bytes,
    planner_bytes,
    train_episode_bytes,
)
from uavqirl.model.numbers import format_input, format_number
from uavqirl.model.scenarios.scenario import Scenario, ScenarioLike, as_scenario
from uavqirl.model.uav.mdp import Evaluation, Model, build_model, resolve_formulation
from uavqirl.model.world.fading import fading_generator

__all__ = [
    "POLICY_FORMAT",
    "POLICY_FORMAT_VERSION",
    "PolicyEvaluation",
    "PolicyFileError",
    "TrainResult",
    "checkpoint_dicts",
    "evaluate",
    "greedy_summary",
    "load_policy",
    "new_agent",
    "quality",
    "run_generator",
    "save_policy",
    "train",
    "train_many",
    "train_memory",
    "train_with_greedy_cells",
    "warm_up",
]



# ---------------------------------------------------------------------------------------------
# Results
# ---------------------------------------------------------------------------------------------
@dataclass
class TrainResult:
    """What `train` gives. Returns are in physical units; times in seconds.

    ``episode_returns``, ``episode_lengths`` and ``episode_reached`` cover the episodes of this
    call (after a resume: the new ones only); ``wall_s`` is the time of the one learning call
    (`uavqirl.agents.Agent.learn_checkpointed`: for the built-in learners one compiled kernel,
    which also plays the checkpoints' greedy rollouts, at most ``max_steps`` steps each;
    compilation and set-up excluded); ``compile_s`` is the time
    the kernel took to compile or load from Numba's cache. ``checkpoints`` holds one dict per
    checkpoint: ``episode`` (episodes done, counted over the run's life), ``greedy_return``,
    ``greedy_esutr``, ``reached`` and ``quality`` (see `quality`).
    """

    algorithm: str
    scenario: str
    formulation: str
    seed: int | None
    episodes: int
    episodes_done: int
    episode_returns: NDArray[np.float64]
    episode_lengths: NDArray[np.int64]
    episode_reached: NDArray[np.bool_]
    steps_total: int
    wall_s: float
    compile_s: float
    hyperparameters: dict[str, Any]
    greedy: dict[str, Any]
    agent: Agent = field(repr=False)
    checkpoints: list[dict[str, Any]] = field(default_factory=list)

    def to_json_dict(self) -> dict[str, Any]:
        """The fields of ``uavqirl train --json`` (plain JSON types)."""
        return {
            "algorithm": self.algorithm,
            "scenario": self.scenario,
            "formulation": self.formulation,
            "seed": self.seed,
            "episodes": self.episodes,
            "episodes_done": self.episodes_done,
            "episode_returns": [float(v) for v in self.episode_returns],
            "episode_lengths": [int(v) for v in self.episode_lengths],
            "episode_reached": [bool(v) for v in self.episode_reached],
            "steps_total": int(self.steps_total),
            "wall_s": float(self.wall_s),
            "compile_s": float(self.compile_s),
            "hyperparameters": dict(self.hyperparameters),
            "greedy": dict(self.greedy),
            "checkpoints": [dict(c) for c in self.checkpoints],
        }


@dataclass(frozen=True)
class PolicyEvaluation:
    """What `evaluate` gives: the greedy rollout and the behaviour policy's statistics.

    ``greedy``: ``return``, ``esutr`` (None unless it arrives without rebound),
    ``reached_destination``, ``trajectory``. ``stochastic``: ``episodes``, ``return_mean``,
    ``return_std`` (population), ``arrived_share``, ``esutr_mean`` (over the episodes where
    ESUTR is defined; None if none is).
    """

    greedy: dict[str, Any]
    stochastic: dict[str, Any]

    def to_json_dict(self) -> dict[str, Any]:
        """The fields of ``uavqirl evaluate --json``."""
        return {"greedy": dict(self.greedy), "stochastic": dict(self.stochastic)}


# ---------------------------------------------------------------------------------------------
# Quality
# ---------------------------------------------------------------------------------------------
@lru_cache(maxsize=64)
def _reference(scenario: Scenario, formulation: str) -> float:
    from uavqirl.model.planners.planning import plan

    if formulation == "paper":
        return float(plan(scenario, "return", formulation).value)
    return float(plan(scenario, "esutr", formulation).value)


_MODEL_REFERENCES: weakref.WeakKeyDictionary[Model, float] = weakref.WeakKeyDictionary()


def _model_reference(model: Model) -> float:
    """`_reference` of a model's scenario and formulation, remembered per model object."""
    ref = _MODEL_REFERENCES.get(model)
    if ref is None:
        ref = _MODEL_REFERENCES[model] = _reference(model.scenario, model.formulation)
    return ref


def quality(model: Model, evaluation: Evaluation) -> float:
    """The quality of a greedy rollout, in [0, 1]: `uavqirl.model.objectives.quality`.

    ``paper``: greedy return / exact optimum return (`uavqirl.model.planners.planning.plan`,
    objective
    ``return``); ``arrive``: greedy ESUTR / ESUTR optimum (objective ``esutr``), 0 where the
    rollout does not arrive or rebounds. Negative ratios (a negative boundary reward) count as 0;
    so does a reference <= 0.
    """
    return _quality(model, evaluation.total_return, evaluation.esutr)


def _quality(model: Model, greedy_return: float, greedy_esutr: float | None) -> float:
    # `_reference` is the one optimum the formulation's quality divides by (the return optimum
    # under `paper`, the ESUTR optimum under `arrive`); the other is never read.
    ref = _model_reference(model)
    return objectives.quality(model.formulation, greedy_return, greedy_esutr,
                              optimum_return=ref, esutr_optimum=ref)


def compiled_greedy_rollout(model: Model, table: FloatArray) -> tuple[Evaluation, IntArray]:
    """`uavqirl.model.uav.mdp.greedy_rollout` (bitwise the same figures), in a compiled loop.

    Returns the Evaluation with an empty trajectory, and the flat cells visited (start
    included): building the trajectory's list in Python costs more than the rollout, and the
    checkpoints need the figures only.
    """
    cells = np.empty(model.max_steps + 1, dtype=np.int64)
    figures = rollout_table(model, table, cells)
    return _figures_evaluation(figures), cells[:figures.steps + 1]


def _figures_evaluation(figures: RolloutFigures) -> Evaluation:
    """The Evaluation of a compiled rollout's figures (a checkpoint row's), trajectory empty."""
    steps, rebounds = int(figures.steps), int(figures.rebounds)
    reached = bool(figures.reached)
    return Evaluation(trajectory=[], steps=steps, total_return=float(figures.total_return),
                      esutr=objectives.esutr(figures.rate_sum, steps, reached, rebounds),
                      reached_destination=reached, rebounds=rebounds)


def _row_figures(row: FloatArray) -> RolloutFigures:
    """The `RolloutFigures` of a checkpoint row (`CHECKPOINT_COLUMNS`)."""
    col = dict(zip(CHECKPOINT_COLUMNS, row.tolist(), strict=True))
    return RolloutFigures(steps=int(col["steps"]), total_return=col["return"],
                          reached=bool(col["reached"]), rebounds=int(col["rebounds"]),
                          rate_sum=col["rate_sum"])


def _cell_pairs(model: Model, cells: IntArray) -> IntArray:
    """Flat cells as an (n, 2) array of [ix, iy]."""
    return np.column_stack(np.divmod(cells, model.scenario.cells[1]))


def _greedy_dict(ev: Evaluation, pairs: IntArray | None) -> dict[str, Any]:
    return {"return": ev.total_return, "esutr": ev.esutr,
            "reached_destination": ev.reached_destination,
            "trajectory": None if pairs is None else pairs.tolist()}  # lists of Python ints


def greedy_summary(agent: Agent, model: Model | None = None) -> tuple[dict[str, Any], Evaluation]:
    """The greedy rollout of ``agent`` on ``model`` (default: its own) as a JSON-able dict.

    `uavqirl.agents.Agent.rollout_greedy` (for a tabular learner bitwise
    `uavqirl.model.uav.mdp.greedy_rollout` of ``agent.greedy_table()``, run in a compiled
    loop), and that Evaluation.
    """
    m = agent.model if model is None else model
    figures, cells = agent.rollout_greedy(m)
    ev = _figures_evaluation(figures)
    pairs = _cell_pairs(m, cells)
    ev = ev._replace(trajectory=list(map(tuple, pairs.tolist())))
    return _greedy_dict(ev, pairs), ev


# ---------------------------------------------------------------------------------------------
# Training
# ---------------------------------------------------------------------------------------------
_WARM: set[type[Agent]] = set()
"""The learner classes whose kernels `warm_up` has run in this process."""


def warm_up(algorithm: type[Agent] | str | None = None, model: Model | None = None) -> float:
    """Compile (or load from Numba's cache) learners' kernels on throw-away 1-episode runs.

    ``algorithm``: one (a class or a registered name), or None for every registered one;
    ``model``: the model to run on (default: paper-env1 under ``paper``; the kernels' types do
    not depend on the scenario or the formulation). Returns the seconds it took: `train`
    reports it as ``compile_s``, apart from ``wall_s``. A class already warmed up in this
    process is skipped (its kernel is compiled; a sweep trains thousands of runs per process),
    so a second call returns about 0. The greedy rollout's compiled loop is warmed up too.
    """
    if algorithm is None:
        classes = list(ALGORITHMS.values())
    else:
        classes = [get_algorithm(algorithm) if isinstance(algorithm, str) else algorithm]
    classes = [c for c in classes if not is_deep(c)]  # a deep learner compiles per setting
    start = time.perf_counter()
    cold = [cls for cls in classes if cls not in _WARM]
    if cold:
        if model is None:
            model = _model(Scenario.load("paper-env1"), "paper")
        for cls in cold:
            agent = cls(model, None, np.random.default_rng(0))
            agent.learn(1)
            agent.learn_checkpointed(1, 1)
            compiled_greedy_rollout(model, agent.greedy_table())
            _WARM.add(cls)
    return time.perf_counter() - start


def _model(scenario: Scenario, formulation: str | None) -> Model:
    """`uavqirl.model.uav.mdp.build_model`, cached per process.

    A model is immutable (frozen, read-only arrays) and many runs of a sweep share one.
    """
    # The source is not part of a Scenario's equality; key on it too, so that a model's
    # scenario is always the one given (messages name its source).
    return _cached_model(scenario, scenario.source, formulation)


@lru_cache(maxsize=32)
def _cached_model(scenario: Scenario, source: str, formulation: str | None) -> Model:
    return build_model(scenario, formulation)


def _check_count(name: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise ValueError(f"{name} = {format_input(value)}: must be an integer >= {minimum}")
    return int(value)


def train_memory(scenario: Scenario, formulation: str | None, episodes: int,
                 checkpoint_every: int | None = 50) -> None:
    """Refuse a training run whose estimate is over the memory limit, before any allocation.

    The estimate (`uavqirl.model.limits`) counts the run's model, the learner's tables, the
    per-episode arrays and the exact planner that measures quality (with the model it builds);
    raises `uavqirl.model.limits.MemoryLimitError` (a ValueError).
    """
    n, m = scenario.n_cells, scenario.max_steps
    states = n if resolve_formulation(scenario, formulation) == "paper" else 2 * n
    per_episode = train_episode_bytes(episodes, checkpoint_every or 0, m)
    sizes = (agent_bytes(n, states) + planner_bytes(n, m) + model_bytes(n)
             + model_kept_bytes(n))
    if per_episode > sizes:
        shown = format_number(episodes)
        where, what = f"episodes = {shown}", f"training's per-episode arrays ({shown} episodes)"
    else:
        where, what = grid_where(scenario.source, scenario.cells, m), "training (the model, " \
            "the learner's tables and the exact planner that measures quality)"
    check_memory(per_episode + sizes, where, what)


def train(scenario: ScenarioLike | None, algorithm: str | None, episodes: int, seed: int = 0,
          params: Mapping[str, Any] | None = None, formulation: str | None = None,
          checkpoint_every: int | None = 50, resume: str | Path | None = None) -> TrainResult:
    """Train a learner and measure it (``uavqirl train``; docs/design.md, "Interfaces").

    Parameters
    ----------
    scenario:
        A `Scenario`, a preset name or a TOML path. With ``resume`` it may be None (the
        policy file's scenario is used); if given, it must equal that one.
    algorithm:
        A registered algorithm name (`uavqirl.agents.ALGORITHMS`); with ``resume``, None or the
        file's algorithm.
    episodes:
        Learning episodes to play in this call (>= 0).
    seed:
        Seeds the run's generator, ``np.random.default_rng(np.random.SeedSequence(seed))``:
        an integer in [0, 2**63 - 1], the command line's rule (`uavqirl.model.limits.
        check_seed`). Ignored with ``resume`` (the file's generator state continues).
    params:
        Hyperparameters by name (the rest take their defaults); validated before any work
        (`uavqirl.agents.HyperparameterError`). With ``resume``: None, or values equal to the
        file's.
    formulation:
        ``paper`` or ``arrive`` (precedence: this, the scenario's ``[mdp]``, ``paper``); with
        ``resume``, None or the file's.
    checkpoint_every:
        Measure the greedy policy every this many episodes (counted over the run's life, so a
        resumed run keeps the grid) and at the end; None or 0: only at the end.
    resume:
        A policy file (`save_policy`) to continue from.

    Raises ValueError (its subclasses `uavqirl.agents.HyperparameterError`,
    `PolicyFileError`, `uavqirl.ScenarioError`) for bad input.
    """
    return train_with_greedy_cells(scenario, algorithm, episodes, seed, params, formulation,
                                   checkpoint_every, resume)[0]


def new_agent(scenario: ScenarioLike, algorithm: str, seed: int = 0,
              params: Mapping[str, Any] | None = None, formulation: str | None = None, *,
              episodes: int = 0, checkpoint_every: int = 0) -> Agent:
    """The untrained learner a `train` run starts from: validated, seeded, memory checked.

    Exactly `train`'s set-up (the run's generator `run_generator` (seed), the fading stream
    where rewards are sampled), so that ``agent.learn_checkpointed`` in any chunks gives `train`'s
    run bitwise (the tuner, `uavqirl.studies.tuning`, trains its runs side by side this way).
    ``episodes`` and ``checkpoint_every`` size the memory check (`train_memory`).
    """
    cls = get_algorithm(algorithm)
    hyper = cls.resolve_hyperparameters(params)
    seed = check_seed(seed)
    sc = as_scenario(scenario)
    train_memory(sc, formulation, episodes, checkpoint_every)
    model = _model(sc, formulation)
    agent = cls(model, hyper, run_generator(seed), fading_rng=(
        fading_generator(seed) if model.fading.sampled else None))
    agent.seed = seed
    return agent


def train_with_greedy_cells(
    scenario: ScenarioLike | None, algorithm: str | None, episodes: int, seed: int = 0,
    params: Mapping[str, Any] | None = None, formulation: str | None = None,
    checkpoint_every: int | None = 50, resume: str | Path | None = None, *,
    greedy_trajectory: bool = True,
) -> tuple[TrainResult, IntArray]:
    """`train`, and the final greedy rollout's cells.

    The cells are flat indices ``ix * N2 + iy``, the start included (the result's
    ``greedy["trajectory"]`` as an array).

    Without ``greedy_trajectory`` the result's ``greedy["trajectory"]`` is None: a sweep
    (`uavqirl.experiments.runs`) writes the trajectory from the cells, and building the list of
    up to floor(E/T) + 1 cells costs a short run a tenth of its time.
    """
    n = _check_count("episodes", episodes, 0)
    every = 0 if checkpoint_every is None else _check_count("checkpoint_every",
                                                            checkpoint_every, 0)
    if resume is None and algorithm is not None and is_deep(algorithm):
        if scenario is None:
            raise ValueError("train needs a scenario and an algorithm (or resume=FILE)")
        return train_many(scenario, algorithm, n, [seed], params, formulation, every,
                          greedy_trajectory=greedy_trajectory)[0]
    if resume is not None:
        agent = load_policy(resume)
        _check_resume(agent, resume, scenario, algorithm, params, formulation)
        train_memory(agent.model.scenario, agent.model.formulation, n, every)
    else:
        if algorithm is None or scenario is None:
            raise ValueError("train needs a scenario and an algorithm (or resume=FILE)")
        agent = new_agent(scenario, algorithm, seed, params, formulation, episodes=n,
                          checkpoint_every=every)
    compile_s = warm_up(type(agent), agent.model)

    # One call: the episodes and the greedy rollouts at the checkpoints (compiled together
    # for the built-in learners; `Agent.learn_checkpointed`).
    start = time.perf_counter()
    done = agent.learn_checkpointed(n, every)
    wall = time.perf_counter() - start
    return _train_result(agent, n, done.stats, done.stats.steps, done.checkpoints, done.cells,
                         wall, compile_s, greedy_trajectory)


def _train_result(agent: Agent, episodes: int, stats: EpisodeStats, steps: int,
                  rows: FloatArray, cells: IntArray, wall: float, compile_s: float,
                  greedy_trajectory: bool) -> tuple[TrainResult, IntArray]:
    """The `TrainResult` of a trained agent and its final greedy cells.

    ``rows``: its checkpoints (`CHECKPOINT_COLUMNS`), the last one the trained policy's flight,
    whose cells are ``cells``; without any (no episodes) the policy as it is flies now.
    """
    model = agent.model
    checkpoints = checkpoint_dicts(model, rows)
    if checkpoints:
        figures = _row_figures(rows[-1])
    else:
        figures, cells = agent.rollout_greedy()
    ev = _figures_evaluation(figures)
    greedy = _greedy_dict(ev, _cell_pairs(model, cells) if greedy_trajectory else None)
    return TrainResult(
        algorithm=agent.name, scenario=model.scenario.name, formulation=model.formulation,
        seed=agent.seed, episodes=episodes, episodes_done=agent.episodes_done,
        episode_returns=stats.returns, episode_lengths=stats.lengths,
        episode_reached=stats.reached, steps_total=steps, wall_s=wall, compile_s=compile_s,
        hyperparameters=dict(agent.params), greedy=greedy, checkpoints=checkpoints,
        agent=agent,
    ), cells


def train_many(scenario: ScenarioLike, algorithm: str, episodes: int, seeds: list[int],
               params: Mapping[str, Any] | None = None, formulation: str | None = None,
               checkpoint_every: int | None = 50, *, greedy_trajectory: bool = True,
               ) -> list[tuple[TrainResult, IntArray]]:
    """`train_with_greedy_cells` of one setting on several seeds, in seed order.

    A deep learner (`uavqirl.agents.deep.learners`) trains all the seeds vmapped in one
    compiled call; its ``wall_s`` is the call's time shared equally among the seeds and its
    ``compile_s`` the compile's (or cache load's) time. Any other learner runs the seeds one
    after the other, each bitwise its own `train`.
    """
    n = _check_count("episodes", episodes, 0)
    every = 0 if checkpoint_every is None else _check_count("checkpoint_every",
                                                            checkpoint_every, 0)
    if not is_deep(algorithm):
        return [train_with_greedy_cells(scenario, algorithm, n, s, params, formulation, every,
                                        greedy_trajectory=greedy_trajectory) for s in seeds]
    from uavqirl.agents.deep.requirements import require_deep

    require_deep()  # before the deep modules' imports: one line if the extra is missing
    from uavqirl.agents.deep.runs import train_deep

    first = new_agent(scenario, algorithm, seeds[0] if seeds else 0, params, formulation,
                      episodes=n, checkpoint_every=every)
    seeds = [check_seed(s) for s in seeds]
    return [_train_result(run.agent, n, EpisodeStats(run.returns, run.lengths, run.reached),
                          run.env_steps, run.checkpoints, run.cells, run.wall_s, run.compile_s,
                          greedy_trajectory)
            for run in train_deep(type(first), first.model, dict(first.params), seeds, n, every)]


def checkpoint_dicts(model: Model, rows: FloatArray) -> list[dict[str, Any]]:
    """`TrainResult.checkpoints` from `Agent.learn_checkpointed`'s rows.

    Each row's rollout's ESUTR and quality (`uavqirl.model.objectives`), column by column.
    """
    if not rows.shape[0]:
        return []
    columns = dict(zip(CHECKPOINT_COLUMNS, rows.T.tolist(), strict=True))
    ref = _model_reference(model)  # see `_quality`
    out = []
    for episode, total, reached, rebounds, rates, steps in zip(
            *(columns[k] for k in CHECKPOINT_COLUMNS), strict=True):
        esutr = objectives.esutr(rates, int(steps), bool(reached), int(rebounds))
        out.append({"episode": int(episode), "greedy_return": total, "greedy_esutr": esutr,
                    "reached": bool(reached),
                    "quality": objectives.quality(model.formulation, total, esutr,
                                                  optimum_return=ref, esutr_optimum=ref)})
    return out


def _check_resume(agent: Agent, path: str | Path, scenario: ScenarioLike | None,
                  algorithm: str | None, params: Mapping[str, Any] | None,
                  formulation: str | None) -> None:
    where = f"{path}: resume"
    if algorithm is not None and algorithm != agent.name:
        raise ValueError(f"{where}: the policy is {agent.name!r}, not {algorithm!r}")
    if formulation is not None and formulation != agent.model.formulation:
        raise ValueError(f"{where}: the policy was trained under formulation "
                         f"{agent.model.formulation!r}, not {formulation!r}")
    if scenario is not None and as_scenario(scenario) != agent.model.scenario:
        raise ValueError(f"{where}: the policy was trained on scenario "
                         f"{agent.model.scenario.name!r}, which differs from the one given")
    if params:
        given = type(agent).resolve_hyperparameters({**agent.params, **dict(params)})
        changed = [k for k, v in given.items() if v != agent.params[k]]
        if changed:
            raise ValueError(f"{where}: hyperparameter {changed[0]} = {given[changed[0]]!r} "
                             f"differs from the policy's {agent.params[changed[0]]!r}")


# ---------------------------------------------------------------------------------------------
# Evaluation
# ---------------------------------------------------------------------------------------------
def evaluate(policy: Agent | str | Path, scenario: ScenarioLike | None = None,
             episodes: int = 100, seed: int = 0) -> PolicyEvaluation:
    """Run a policy greedily (once) and with its final behaviour policy (``episodes`` times).

    Parameters
    ----------
    policy:
        An `Agent` or a policy file (`save_policy`).
    scenario:
        Evaluate on this scenario instead of the policy's own (same formulation; it must have
        the same number of states).
    episodes:
        Episodes of the behaviour policy (QiRL's collapse probabilities; Q-learning's epsilon-
        or tau-policy where its schedule stands), run by a compiled kernel without learning,
        one uniform draw per step from ``np.random.default_rng(np.random.SeedSequence(seed))``.
    seed:
        Seed of those draws (the policy's own generator is not touched), in [0, 2**63 - 1].
    """
    agent = load_policy(policy) if isinstance(policy, str | Path) else policy
    n = _check_count("episodes", episodes, 0)
    seed = check_seed(seed)
    check_memory(evaluate_episode_bytes(n), f"episodes = {format_number(n)}",
                 f"evaluation's per-episode arrays ({format_number(n)} episodes)")
    model = agent.model
    if scenario is not None:
        model = build_model(as_scenario(scenario), agent.model.formulation)
        if model.n_states != agent.model.n_states:
            raise ValueError(f"scenario {model.scenario.name!r} has {model.n_states} states; "
                             f"the policy has {agent.model.n_states}")
    greedy, _ = greedy_summary(agent, model)
    if is_deep(agent):  # no behaviour table (its policy reads the time left): greedy only
        return PolicyEvaluation(greedy=greedy, stochastic={
            "episodes": 0, "return_mean": None, "return_std": None, "arrived_share": None,
            "esutr_mean": None})
    probs = np.ascontiguousarray(agent.behaviour_probabilities(), dtype=np.float64)
    returns = np.zeros(n, dtype=np.float64)
    lengths = np.zeros(n, dtype=np.int64)
    reached = np.zeros(n, dtype=np.bool_)
    rebounds = np.zeros(n, dtype=np.int64)
    rate_sums = np.zeros(n, dtype=np.float64)
    if n:
        run_behaviour(kernel_model(model), probs, np.random.default_rng(np.random.SeedSequence(
            seed)), returns, lengths, reached, rebounds, rate_sums)
    ok = reached & (rebounds == 0)
    esutr = rate_sums[ok] / lengths[ok]
    stochastic = {
        "episodes": n,
        "return_mean": float(returns.mean()) if n else None,
        "return_std": float(returns.std()) if n else None,
        "arrived_share": float(reached.mean()) if n else None,
        "esutr_mean": float(esutr.mean()) if esutr.size else None,
    }
    return PolicyEvaluation(greedy=greedy, stochastic=stochastic)
