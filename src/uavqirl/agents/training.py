"""Training, evaluating, saving and loading learners (``uavqirl train`` / ``evaluate``).

``train(scenario, algorithm, episodes, seed=...)`` builds the model, seeds the run's own
generator (``np.random.default_rng(np.random.SeedSequence(seed))``), compiles the learner's
kernel apart (``compile_s``), learns in chunks of ``checkpoint_every`` episodes (one kernel call
each) and measures the greedy policy's quality after each chunk. ``save_policy`` /
``load_policy`` write and read a policy file, ``evaluate`` runs a policy greedily and with its
behaviour policy.

Policy files are ``.npz`` archives without pickles: one array per learned table (entries
``table/NAME``) and an entry ``metadata`` holding a JSON document: ``format``
(``"uavqirl-policy"``), ``format_version``, ``package_version``, ``algorithm``,
``hyperparameters``, ``formulation``, ``scenario_toml`` (the scenario as a TOML file),
``episodes_done`` (the schedules' position), ``seed``, ``rng_state`` (the generator's
``bit_generator.state``) and ``tables`` (name -> dtype and shape). Resuming from one continues
bitwise as if training had never stopped.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
import weakref
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from uavqirl.agents import ALGORITHMS, Agent, get_algorithm
from uavqirl.agents.kernels import kernel_model, rollout_table, run_behaviour
from uavqirl.model.mdp import Evaluation, Model, build_model
from uavqirl.model.scenario import Scenario, ScenarioLike, as_scenario

__all__ = [
    "POLICY_FORMAT",
    "POLICY_FORMAT_VERSION",
    "PolicyEvaluation",
    "PolicyFileError",
    "TrainResult",
    "evaluate",
    "greedy_cells",
    "greedy_summary",
    "load_policy",
    "quality",
    "run_generator",
    "save_policy",
    "train",
    "warm_up",
]

POLICY_FORMAT = "uavqirl-policy"
POLICY_FORMAT_VERSION = 1

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]


class PolicyFileError(ValueError):
    """A policy file cannot be read or does not describe a policy; the message names the file."""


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
    from uavqirl.model.planning import plan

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
    """DESIGN.md's quality of a greedy rollout, in [0, 1].

    ``paper``: greedy return / exact optimum return (`uavqirl.model.planning.plan`, objective
    ``return``); ``arrive``: greedy ESUTR / ESUTR optimum (objective ``esutr``), 0 where the
    rollout does not arrive or rebounds. Negative ratios (a negative boundary reward) count as 0;
    so does a reference <= 0.
    """
    ref = _model_reference(model)
    if not ref > 0:
        return 0.0
    if model.formulation == "paper":
        value = evaluation.total_return
    else:
        value = 0.0 if evaluation.esutr is None else evaluation.esutr
    return max(0.0, float(value) / ref)


def _greedy_rollout(model: Model, table: FloatArray) -> tuple[Evaluation, IntArray]:
    """`uavqirl.model.mdp.greedy_rollout` (bitwise the same figures), in a compiled loop.

    Returns the Evaluation with an empty trajectory, and the flat cells visited (start
    included): building the trajectory's list in Python costs more than the rollout, and the
    checkpoints need the figures only.
    """
    cells = np.empty(model.max_steps + 1, dtype=np.int64)
    n, total, reached, rebounds, rates = rollout_table(model, table, cells)
    return _evaluation(n, total, reached, rebounds, rates), cells[:n + 1]


def _evaluation(n: float, total: float, reached: float, rebounds: float, rates: float
                ) -> Evaluation:
    """The Evaluation of a compiled rollout's figures (a checkpoint row's), trajectory empty."""
    n = int(n)
    # ESUTR as `uavqirl.model.mdp.esutr_of` computes it: the same sequential sum, over the cells
    # entered, divided by the steps.
    esutr = None if not reached or rebounds or n < 1 else float(rates) / n
    return Evaluation(trajectory=[], steps=n, total_return=float(total), esutr=esutr,
                      reached_destination=bool(reached), rebounds=int(rebounds))


def greedy_cells(agent: Agent, model: Model | None = None) -> IntArray:
    """The cells of ``agent``'s greedy rollout on ``model`` (default: its own), as flat indices
    ``ix * N2 + iy``, the start included (the trajectory of `greedy_summary`, as an array)."""
    m = agent.model if model is None else model
    return _greedy_rollout(m, agent.greedy_table())[1]


def _cell_pairs(model: Model, cells: IntArray) -> IntArray:
    """Flat cells as an (n, 2) array of [ix, iy]."""
    return np.column_stack(np.divmod(cells, model.scenario.cells[1]))


def _greedy_dict(ev: Evaluation, pairs: IntArray | None) -> dict[str, Any]:
    return {"return": ev.total_return, "esutr": ev.esutr,
            "reached_destination": ev.reached_destination,
            "trajectory": None if pairs is None else pairs.tolist()}  # lists of Python ints


def greedy_summary(agent: Agent, model: Model | None = None) -> tuple[dict[str, Any], Evaluation]:
    """The greedy rollout of ``agent`` on ``model`` (default: its own) as a JSON-able dict.

    The same as `uavqirl.model.mdp.greedy_rollout` of ``agent.greedy_table()``, bitwise (run in a
    compiled loop), and that Evaluation.
    """
    m = agent.model if model is None else model
    ev, cells = _greedy_rollout(m, agent.greedy_table())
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
    start = time.perf_counter()
    cold = [cls for cls in classes if cls not in _WARM]
    if cold:
        if model is None:
            model = _model(Scenario.load("paper-env1"), "paper")
        for cls in cold:
            agent = cls(model, None, np.random.default_rng(0))
            agent.learn(1)
            agent.learn_checkpointed(1, 1)
            _greedy_rollout(model, agent.greedy_table())
            _WARM.add(cls)
    return time.perf_counter() - start


class _SeedWords(np.random.bit_generator.ISeedSequence):
    """The words ``SeedSequence(seed).generate_state(4, uint64)`` gives, remembered: what
    `numpy.random.PCG64` asks its seed sequence for (and nothing else)."""

    def __init__(self, words: NDArray[Any]) -> None:
        self.words = words

    def generate_state(self, n_words: int, dtype: Any = np.uint32) -> NDArray[Any]:
        if n_words != 4 or np.dtype(dtype) != np.uint64:  # not PCG64's request
            raise ValueError("only PCG64's seeding (4 words of uint64) is remembered")
        return self.words.copy()


_SEED_WORDS: dict[int, NDArray[Any]] = {}


def run_generator(seed: int) -> np.random.Generator:
    """The run's generator: ``np.random.default_rng(np.random.SeedSequence(seed))``, bitwise
    (the same state, the same stream), with the seed sequence's hashing done once per seed in
    this process. A sweep starts thousands of runs with the same few seeds, and the hashing
    costs a short run more than the rest of its set-up."""
    words: NDArray[Any] | None = _SEED_WORDS.get(seed)
    if words is None:
        words = np.random.SeedSequence(seed).generate_state(4, np.uint64)
        if len(_SEED_WORDS) < 1 << 16:
            _SEED_WORDS[seed] = words
    # PCG64 takes any ISeedSequence (NumPy's stubs name SeedSequence alone)
    return np.random.Generator(np.random.PCG64(cast(Any, _SeedWords(words))))


def _model(scenario: Scenario, formulation: str | None) -> Model:
    """`uavqirl.model.mdp.build_model`, cached per process: a model is immutable (frozen, read-only
    arrays) and many runs of a sweep share one."""
    # The source is not part of a Scenario's equality; key on it too, so that a model's
    # scenario is always the one given (messages name its source).
    return _cached_model(scenario, scenario.source, formulation)


@lru_cache(maxsize=32)
def _cached_model(scenario: Scenario, source: str, formulation: str | None) -> Model:
    return build_model(scenario, formulation)


def _check_count(name: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise ValueError(f"{name} = {value!r}: must be an integer >= {minimum}")
    return int(value)


def train(scenario: ScenarioLike | None, algorithm: str | None, episodes: int, seed: int = 0,
          params: Mapping[str, Any] | None = None, formulation: str | None = None,
          checkpoint_every: int | None = 50, resume: str | Path | None = None) -> TrainResult:
    """Train a learner and measure it (DESIGN.md's ``uavqirl train``).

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
        Seeds the run's generator, ``np.random.default_rng(np.random.SeedSequence(seed))``.
        Ignored with ``resume`` (the file's generator state continues).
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
    return _train(scenario, algorithm, episodes, seed, params, formulation, checkpoint_every,
                  resume)[0]


def _train(scenario: ScenarioLike | None, algorithm: str | None, episodes: int, seed: int = 0,
           params: Mapping[str, Any] | None = None, formulation: str | None = None,
           checkpoint_every: int | None = 50, resume: str | Path | None = None, *,
           greedy_trajectory: bool = True) -> tuple[TrainResult, IntArray]:
    """`train`, and the final greedy rollout's flat cells (`greedy_cells`).

    Without ``greedy_trajectory`` the result's ``greedy["trajectory"]`` is None: a sweep
    (`uavqirl.experiments.runs`) writes the trajectory from the cells, and building the list of
    up to floor(E/T) + 1 cells costs a short run a tenth of its time.
    """
    n = _check_count("episodes", episodes, 0)
    every = 0 if checkpoint_every is None else _check_count("checkpoint_every",
                                                            checkpoint_every, 0)
    if resume is not None:
        agent = load_policy(resume)
        _check_resume(agent, resume, scenario, algorithm, params, formulation)
    else:
        if algorithm is None or scenario is None:
            raise ValueError("train needs a scenario and an algorithm (or resume=FILE)")
        cls = get_algorithm(algorithm)
        hyper = cls.resolve_hyperparameters(params)
        seed = _check_count("seed", seed, 0)
        model = _model(as_scenario(scenario), formulation)
        agent = cls(model, hyper, run_generator(seed))
        agent.seed = seed
    compile_s = warm_up(type(agent), agent.model)

    # One call: the episodes and the greedy rollouts at the checkpoints (compiled together
    # for the built-in learners; `Agent.learn_checkpointed`).
    start = time.perf_counter()
    done = agent.learn_checkpointed(n, every)
    wall = time.perf_counter() - start
    stats = done.stats
    model = agent.model
    checkpoints = _checkpoint_dicts(model, done.checkpoints)
    if not checkpoints:  # no episodes: the rollout of the tables as they are
        ev, cells = _greedy_rollout(model, agent.greedy_table())
    else:  # the last checkpoint is the trained policy's rollout
        ev, cells = _evaluation(*done.checkpoints[-1, [5, 1, 2, 3, 4]].tolist()), done.cells
    greedy = _greedy_dict(ev, _cell_pairs(model, cells) if greedy_trajectory else None)
    return TrainResult(
        algorithm=agent.name, scenario=agent.model.scenario.name,
        formulation=agent.model.formulation, seed=agent.seed, episodes=n,
        episodes_done=agent.episodes_done, episode_returns=stats.returns,
        episode_lengths=stats.lengths, episode_reached=stats.reached,
        steps_total=stats.steps, wall_s=wall, compile_s=compile_s,
        hyperparameters=dict(agent.params), greedy=greedy, checkpoints=checkpoints,
        agent=agent,
    ), cells


def _checkpoint_dicts(model: Model, rows: FloatArray) -> list[dict[str, Any]]:
    """`TrainResult.checkpoints` from `Agent.learn_checkpointed`'s rows: the figures of
    `_evaluation` and `quality` of each row's rollout, computed column-wise."""
    if not rows.shape[0]:
        return []
    episode, total, reached, rebounds, rates, steps = rows.T.tolist()
    esutr = [None if not a or b or n < 1 else r / n
             for a, b, r, n in zip(reached, rebounds, rates, steps, strict=True)]
    ref = _model_reference(model)
    if not ref > 0:
        qualities = [0.0] * len(total)
    elif model.formulation == "paper":
        qualities = [max(0.0, v / ref) for v in total]
    else:
        qualities = [0.0 if v is None else max(0.0, v / ref) for v in esutr]
    return [{"episode": int(e), "greedy_return": t, "greedy_esutr": u, "reached": bool(a),
             "quality": q}
            for e, t, u, a, q in zip(episode, total, esutr, reached, qualities, strict=True)]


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
        Seed of those draws (the policy's own generator is not touched).
    """
    agent = load_policy(policy) if isinstance(policy, str | Path) else policy
    n = _check_count("episodes", episodes, 0)
    seed = _check_count("seed", seed, 0)
    model = agent.model
    if scenario is not None:
        model = build_model(as_scenario(scenario), agent.model.formulation)
        if model.n_states != agent.model.n_states:
            raise ValueError(f"scenario {model.scenario.name!r} has {model.n_states} states; "
                             f"the policy has {agent.model.n_states}")
    greedy, _ = greedy_summary(agent, model)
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


# ---------------------------------------------------------------------------------------------
# Policy files
# ---------------------------------------------------------------------------------------------
def _jsonable(value: Any) -> Any:
    """A generator state as JSON data (arrays become tagged lists)."""
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return {"__ndarray__": value.tolist(), "dtype": str(value.dtype)}
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    return value


def _from_jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        if set(value) == {"__ndarray__", "dtype"}:
            return np.asarray(value["__ndarray__"], dtype=value["dtype"])
        return {k: _from_jsonable(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_from_jsonable(v) for v in value]
    return value


def save_policy(agent: Agent, path: str | Path) -> Path:
    """Write ``agent`` to ``path`` (an ``.npz`` policy file, see the module docstring).

    Atomic: written to a temporary file in the same folder, then moved over ``path``; an
    existing file is replaced. Returns the path.
    """
    from uavqirl import __version__

    target = Path(path)
    state = agent.state_dict()
    tables = state.pop("tables")
    meta = {
        "format": POLICY_FORMAT,
        "format_version": POLICY_FORMAT_VERSION,
        "package_version": __version__,
        "algorithm": state["algorithm"],
        "hyperparameters": state["hyperparameters"],
        "formulation": state["formulation"],
        "scenario_toml": state["scenario_toml"],
        "episodes_done": state["episodes_done"],
        "seed": state["seed"],
        "rng_state": _jsonable(state["rng_state"]),
        "tables": {k: {"dtype": str(v.dtype), "shape": list(v.shape)} for k, v in tables.items()},
    }
    text = json.dumps(meta, allow_nan=False)
    entries: dict[str, Any] = {f"table/{k}": np.ascontiguousarray(v) for k, v in tables.items()}
    entries["metadata"] = np.array(text)
    folder = target.parent if str(target.parent) else Path(".")
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, **entries)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return target


def load_policy(path: str | Path) -> Agent:
    """Read a policy file written by `save_policy`; returns the agent (``agent.scenario`` is
    its scenario, ``agent.model`` its MDP).

    Raises `PolicyFileError` (a ValueError naming the file) if the file is missing, not an
    ``.npz`` policy, of another format version, or inconsistent.
    """
    name = str(path)

    def bad(why: str) -> PolicyFileError:
        return PolicyFileError(f"{name}: {why}")

    try:
        with np.load(name, allow_pickle=False) as npz:
            if "metadata" not in npz.files:
                raise bad("not a uavqirl policy file (no metadata entry)")
            meta_text = str(npz["metadata"][()])
            arrays = {k[len("table/"):]: npz[k] for k in npz.files if k.startswith("table/")}
    except PolicyFileError:
        raise
    except FileNotFoundError:
        raise bad("no such file") from None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError, KeyError) as err:
        raise bad(f"cannot read as an .npz policy file ({type(err).__name__}: {err})") from None
    try:
        meta = json.loads(meta_text)
    except json.JSONDecodeError as err:
        raise bad(f"metadata is not valid JSON ({err})") from None
    if not isinstance(meta, dict) or meta.get("format") != POLICY_FORMAT:
        raise bad(f"not a uavqirl policy file (format must be {POLICY_FORMAT!r})")
    if meta.get("format_version") != POLICY_FORMAT_VERSION:
        raise bad(f"format_version {meta.get('format_version')!r} is not supported "
                  f"(this version reads {POLICY_FORMAT_VERSION})")
    required = ("algorithm", "hyperparameters", "formulation", "scenario_toml",
                "episodes_done", "rng_state")
    missing = [k for k in required if k not in meta]
    if missing:
        raise bad(f"metadata lacks {', '.join(missing)}")
    try:
        scenario = Scenario.from_toml(str(meta["scenario_toml"]), source=f"{name}:scenario")
        model = build_model(scenario, str(meta["formulation"]))
        state = {
            "algorithm": meta["algorithm"], "hyperparameters": meta["hyperparameters"],
            "episodes_done": meta["episodes_done"], "seed": meta.get("seed"),
            "rng_state": _from_jsonable(meta["rng_state"]),
            "formulation": meta["formulation"], "scenario_toml": meta["scenario_toml"],
            "tables": arrays,
        }
        agent = get_algorithm(str(meta["algorithm"])).from_state_dict(state, model)
    except (ValueError, TypeError, KeyError) as err:
        msg = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise bad(msg) from None
    for k, v in agent.tables.items():
        if v.dtype.kind == "f" and not np.all(np.isfinite(v)):
            raise bad(f"table {k!r} holds non-finite values")
    return agent
