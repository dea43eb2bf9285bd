"""Runs: what one training run is (`RunSpec`), its deterministic id, and its finished record.

A run is one learner trained on one scenario under one formulation with one seed. `execute`
trains it (`uavqirl.agents.training.train`) and returns its record: the figures of
docs/design.md (`final_return`, `optimum_return`, `quality`, `episodes_to_threshold`,
the four convergence figures of `CONVERGENCE_KEYS`, `greedy_esutr`, `reached_destination`,
...; quality, episodes-to-threshold and the convergence figures as `uavqirl.model.objectives`
defines them), the per-episode curves and the checkpoints. Sweeps
and reproductions run many of these through a backend (`uavqirl.experiments.sweeps.backends`) into a
results directory (`uavqirl.experiments.storage.store`).
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from functools import cached_property, lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

# Re-exported: a run's record is read through this module too (docs/sweep.md).
from uavqirl.experiments.records import CONVERGENCE_KEYS as CONVERGENCE_KEYS
from uavqirl.experiments.records import convergence_figures, spec_keys
from uavqirl.experiments.records import with_convergence as with_convergence
from uavqirl.model.limits import seed_problem
from uavqirl.model.objectives import episodes_to_threshold
from uavqirl.model.scenarios.scenario import Scenario

DEFAULT_THRESHOLD = 0.9
DEFAULT_CHECKPOINT_EVERY = 50



@dataclass(frozen=True)
class RunSpec:
    """One training run. ``params`` holds every hyperparameter (defaults resolved)."""

    algorithm: str
    scenario: Scenario
    formulation: str
    seed: int
    episodes: int
    params: tuple[tuple[str, Any], ...] = ()
    scenario_path: str | None = None
    checkpoint_every: int = DEFAULT_CHECKPOINT_EVERY
    threshold: float = DEFAULT_THRESHOLD
    save_policy: bool = field(default=False, compare=False)
    observation: str = "own"
    """What each UAV of a team run observes (`uavqirl.agents.team.TEAM_OBSERVATIONS`); a
    one-UAV run observes its own state."""

    def __post_init__(self) -> None:
        """Refuse a seed out of range or an unknown observation (ValueError), before any run."""
        problem = seed_problem(self.seed)
        if problem:
            raise ValueError(f"seed {self.seed}: {problem}")
        from uavqirl.model.teams.team import OBSERVATIONS

        if self.observation not in OBSERVATIONS:
            raise ValueError(f"observation = {self.observation!r}: must be 'own' or 'others'")

    @property
    def hyperparameters(self) -> dict[str, Any]:
        """The hyperparameters as a dict."""
        return dict(self.params)

    @property
    def setting(self) -> tuple[Any, ...]:
        """Everything that defines the run but its seed.

        A deep learner's seeds of one setting train together (`train_deep_groups`).
        """
        return (self.algorithm, self.scenario, self.formulation, self.episodes, self.params,
                self.checkpoint_every, self.threshold, self.observation)

    @cached_property
    def run_id(self) -> str:
        """Deterministic id: the same run always gets the same id (a hash of what defines it)."""
        scenario = self.scenario.to_dict()
        key = {
            "algorithm": self.algorithm, "scenario": scenario, "formulation": self.formulation,
            "seed": self.seed, "episodes": self.episodes, "hyperparameters": self.hyperparameters,
            "checkpoint_every": self.checkpoint_every, "threshold": self.threshold,
        }
        if self.observation != "own":  # the ids of runs that predate the key stay as they were
            key["observation"] = self.observation
        blob = json.dumps(key, sort_keys=True, separators=(",", ":"), allow_nan=False)
        return hashlib.sha256(blob.encode()).hexdigest()[:20]


def resolve_params(algorithm: str, params: Mapping[str, Any] | None) -> tuple[tuple[str, Any], ...]:
    """Every hyperparameter of ``algorithm`` (defaults filled in, values validated), sorted."""
    from uavqirl.agents import get_algorithm

    resolved = get_algorithm(algorithm).resolve_hyperparameters(dict(params or {}))
    return tuple(sorted(resolved.items()))


@lru_cache(maxsize=256)
def optima(scenario: Scenario, formulation: str) -> dict[str, float]:
    """The exact references of a scenario and formulation (cached per process)."""
    from uavqirl.model.planners.planning import best_shortest_path_esutr, plan

    ret = plan(scenario, "return", formulation)
    esutr = plan(scenario, "esutr", formulation)
    shortest = best_shortest_path_esutr(scenario)
    return {"optimum_return": ret.value, "esutr_optimum": esutr.value,
            "shortest_path_esutr": shortest.value}


def _trajectory_figures(scenario: Scenario, cells: NDArray[np.int64]
                        ) -> tuple[NDArray[np.int64], float, list[float]]:
    """A trajectory of flat cells (``ix * N2 + iy``, the start included), with its figures.

    Returns its (n, 2) array of [ix, iy], the data collected along it (bits: rate x slot
    summed over the steps) and each user's mean rate (bit/s) over the steps (start excluded),
    in one compiled pass (`uavqirl.agents.kernels.trajectory_figures`): each user's rates are
    summed in step order, so the figures are the same bits on every backend.
    """
    from uavqirl.agents.kernels import trajectory_figures

    cells = np.ascontiguousarray(cells, dtype=np.int64)
    k = len(scenario.users)
    pairs = np.empty((cells.shape[0], 2), dtype=np.int64)
    sums = np.empty(k, dtype=np.float64)
    trajectory_figures(_flat_user_rates(scenario), scenario.cells[1], cells, pairs, sums)
    if cells.shape[0] < 2:
        return pairs, 0.0, [0.0] * k
    return pairs, float(sums.sum() * scenario.slot_s), (sums / (cells.shape[0] - 1)).tolist()


@lru_cache(maxsize=64)
def _flat_user_rates(scenario: Scenario) -> NDArray[np.float64]:
    """Each user's rate over each cell, (N1 * N2, K), by flat cell ``ix * N2 + iy``."""
    field = scenario.user_rate_field()
    return np.ascontiguousarray(field.reshape(-1, field.shape[-1]))


def _execute(spec: RunSpec, policy_dir: Path | None, scenario: Scenario | None = None,
             trained: tuple[Any, NDArray[np.int64]] | None = None) -> dict[str, Any]:
    """`execute`, with the curves as NumPy arrays and the trajectory as an (n, 2) array.

    That is what `uavqirl.experiments.storage.shards.write_run_shard` stores in binary form.
    ``scenario``: an equal scenario to use instead of ``spec.scenario`` (the canonical one of
    `execute_batch`); ``trained``: the run's (result, cells) where trained already (a deep
    learner's seeds, trained together by `train_deep_groups`).
    """
    from uavqirl.agents.training import save_policy, train_with_greedy_cells

    start = time.perf_counter()
    scenario = spec.scenario if scenario is None else scenario
    if scenario.n_uavs > 1:
        from uavqirl.experiments.team_runs import execute_team

        return execute_team(spec, scenario)
    result, cells = trained if trained is not None else train_with_greedy_cells(
        scenario, spec.algorithm, spec.episodes, seed=spec.seed, params=spec.hyperparameters,
        formulation=spec.formulation, checkpoint_every=spec.checkpoint_every,
        greedy_trajectory=False)
    refs = optima(scenario, spec.formulation)
    greedy = result.greedy
    quality = result.checkpoints[-1]["quality"] if result.checkpoints else float("nan")
    pairs, bits, user_rates = _trajectory_figures(scenario, cells)
    convergence = convergence_figures(result.checkpoints, result.episode_returns,
                                      refs["optimum_return"], spec.threshold)
    record: dict[str, Any] = {
        **spec_keys(spec, dict(result.hyperparameters)),
        "final_return": float(greedy["return"]),
        "optimum_return": refs["optimum_return"],
        "quality": float(quality),
        "episodes_to_threshold": episodes_to_threshold(
            ((cp["episode"], cp["quality"]) for cp in result.checkpoints), spec.threshold),
        **convergence,
        "threshold": spec.threshold,
        "greedy_esutr": greedy["esutr"],
        "esutr_optimum": refs["esutr_optimum"],
        "shortest_path_esutr": refs["shortest_path_esutr"],
        "reached_destination": bool(greedy["reached_destination"]),
        "trajectory": pairs,
        "data_bits": bits,
        "user_mean_rate_bps": user_rates,
        "curves": {"return": result.episode_returns, "length": result.episode_lengths,
                   "reached": result.episode_reached},
        "checkpoints": result.checkpoints,
        "steps_total": int(result.steps_total),
        "kernel_s": float(result.wall_s),
        "wall_s": 0.0,
    }
    if spec.save_policy and policy_dir is not None and result.agent is not None:
        policy_dir.mkdir(parents=True, exist_ok=True)
        save_policy(result.agent, policy_dir / f"{spec.run_id}.npz")
        record["policy_file"] = f"policies/{spec.run_id}.npz"
    record["wall_s"] = time.perf_counter() - start
    return record


def execute(spec: RunSpec, policy_dir: Path | None = None) -> dict[str, Any]:
    """Train one run and return its record (JSON-able; times in seconds)."""
    record = _execute(spec, policy_dir)
    record["trajectory"] = record["trajectory"].tolist()  # lists of Python ints
    record["curves"] = {k: v.tolist() for k, v in record["curves"].items()}
    return record


DETERMINISTIC_EXCLUDE = ("kernel_s", "wall_s", "generation")


def comparable(record: Mapping[str, Any]) -> dict[str, Any]:
    """A record without its timings and generation (what must be equal across backends)."""
    return {k: v for k, v in record.items() if k not in DETERMINISTIC_EXCLUDE}


def check_runs_memory(specs: Iterable[RunSpec]) -> None:
    """Refuse, before any work, runs of which one would need more than the memory limit.

    Each distinct (scenario, formulation, episodes, checkpoints, observation) is estimated
    once, as its run would estimate it (`uavqirl.agents.training.train_memory` for one UAV,
    `uavqirl.model.planners.team_planning.check_team_memory` for a team, its exact optimum
    included);
    raises `uavqirl.model.limits.MemoryLimitError`. A sweep calls it before it makes its
    results directory: nothing half-made.
    """
    from uavqirl.agents.training import train_memory
    from uavqirl.model.planners.team_planning import check_team_memory

    seen: set[tuple[int, str, int, int, str]] = set()
    for s in specs:
        key = (id(s.scenario), s.formulation, s.episodes, s.checkpoint_every, s.observation)
        if key in seen:
            continue
        seen.add(key)
        if s.scenario.n_uavs > 1:
            check_team_memory(s.scenario, s.formulation, observation=s.observation,
                              episodes=s.episodes, every=s.checkpoint_every)
        else:
            train_memory(s.scenario, s.formulation, s.episodes, s.checkpoint_every)


def prepare_workers(specs: Iterable[RunSpec]) -> None:
    """Load, in this process, the compiled kernels that ``specs`` will run.

    From Numba's on-disk cache (compiled there first where it is cold): workers forked from
    this process inherit them instead of loading them one by one. The exact team optima the
    team runs measure against are computed here too, once (`team_runs.team_plan`'s cache, which
    forked workers inherit and the reproduction's optima table reads), rather than once in
    every worker.
    """
    from uavqirl.agents.kernels import trajectory_figures
    from uavqirl.agents.training import warm_up
    from uavqirl.experiments.team_runs import team_plan

    specs = list(specs)
    for algorithm in sorted({s.algorithm for s in specs if s.scenario.n_uavs == 1}):
        warm_up(algorithm)
    for scenario, formulation in dict.fromkeys((s.scenario, s.formulation) for s in specs
                                               if s.scenario.n_uavs > 1):
        team_plan(scenario, formulation)
    trajectory_figures(np.zeros((1, 1)), 1, np.zeros(2, dtype=np.int64),
                       np.zeros((2, 2), dtype=np.int64), np.zeros(1))


SHARD_EVERY_S = 1.0
"""How often, at most, a batch writes the runs it finished since its last write (a shard):
a killed sweep loses at most about this much work per worker, and short runs share a file."""


_CANONICAL: dict[Scenario, Scenario] = {}


def _canonical(scenario: Scenario) -> Scenario:
    """The first scenario this process met that equals ``scenario``.

    Each task arrives with scenarios of its own (unpickled); keyed by the same object, the
    per-process caches (models, optima, rate fields) find their entries by identity instead of
    comparing every field and user on every lookup. The source (which is not compared) is kept
    as given.
    """
    known = _CANONICAL.setdefault(scenario, scenario)
    if known.source != scenario.source:
        return scenario
    if len(_CANONICAL) > 4096:  # a sweep over very many layouts: start again
        _CANONICAL.clear()
    return known


FAILED_PREFIX = "failed-"
"""A failed run's record is ``DIR/runs/failed-ID.json`` (`write_failed_run`)."""

FAILED_KEYS = ("run_id", "algorithm", "scenario", "scenario_path", "formulation", "seed",
               "episodes", "hyperparameters", "error")
"""The keys of a failed run's record (``generation`` added), in this order."""


def error_line(err: BaseException) -> str:
    """One line saying what went wrong: the exception's type and its message's first line."""
    text = str(err).strip().splitlines()
    return f"{type(err).__name__}: {text[0]}" if text else type(err).__name__


def failed_record(spec: RunSpec, err: BaseException) -> dict[str, Any]:
    """The record of a run that raised ``err`` instead of finishing (`FAILED_KEYS`)."""
    return {**spec_keys(spec, spec.hyperparameters), "error": error_line(err)}


def write_failed_run(directory: Path | str, generation: int, record: Mapping[str, Any]
                     ) -> Path:
    """Write a failed run's record, ``DIR/runs/failed-ID.json``, atomically.

    Beside the shards, never in one: a failed run is not finished, so the store does not list
    it and ``--resume`` runs it again. Only while ``generation`` is current (else
    `uavqirl.experiments.storage.locks.StaleGenerationError`, nothing written). Returns the file.
    """
    from uavqirl.experiments.storage.atomic import atomic_write_bytes
    from uavqirl.experiments.storage.layout import RUNS_DIR
    from uavqirl.experiments.storage.locks import (
        StaleGenerationError,
        read_generation,
        writers_lock,
    )

    directory = Path(directory)
    final = directory / RUNS_DIR / f"{FAILED_PREFIX}{record['run_id']}.json"
    blob = json.dumps({**record, "generation": generation}, indent=1, allow_nan=False,
                      default=str) + "\n"
    with writers_lock(directory, exclusive=False):
        current = read_generation(directory)
        if current != generation:
            raise StaleGenerationError(
                f"{directory}: generation {generation} was superseded by {current}")
        atomic_write_bytes(final, blob.encode("utf-8"), durable=False)
    return final


def failed_runs(directory: Path | str) -> dict[str, dict[str, Any]]:
    """The failed runs of a results directory that no shard holds since, by run id, sorted.

    A run that failed and then finished (``--resume``) is finished, not failed.
    """
    from uavqirl.experiments.storage.layout import RUNS_DIR
    from uavqirl.experiments.storage.store import finished_ids

    runs = Path(directory) / RUNS_DIR
    if not runs.is_dir():
        return {}
    out: dict[str, dict[str, Any]] = {}
    for p in sorted(runs.glob(f"{FAILED_PREFIX}*.json")):
        try:
            with open(p, encoding="utf-8") as fh:
                record = json.load(fh)
        except (OSError, ValueError):  # removed meanwhile, or not ours: not a failed run
            continue
        if isinstance(record, dict) and isinstance(record.get("run_id"), str):
            out[record["run_id"]] = record
    if out:
        done = finished_ids(directory)
        out = {k: v for k, v in out.items() if k not in done}
    return out


def _write_shard_or_fail(folder: Path, generation: int, pending: list[dict[str, Any]],
                         specs: Mapping[str, RunSpec]) -> list[tuple[str, float, float]]:
    """Write ``pending`` as one shard; a record the shard cannot hold is a failed run.

    Where the shard as a whole cannot be written (a record the format refuses: a NaN or an
    infinite return, say), each record is written alone, and those that still cannot be are
    recorded as failed (`write_failed_run`). Returns (run_id, kernel s, wall s) per run written.
    """
    from uavqirl.experiments.storage.locks import StaleGenerationError
    from uavqirl.experiments.storage.shards import write_run_shard

    try:
        write_run_shard(folder, generation, pending)
        return [(r["run_id"], r["kernel_s"], r["wall_s"]) for r in pending]
    except StaleGenerationError:
        raise
    except Exception:  # some record the format refuses: find it, keep the others
        pass
    out: list[tuple[str, float, float]] = []
    for r in pending:
        try:
            write_run_shard(folder, generation, [r])
        except StaleGenerationError:
            raise
        except Exception as err:
            write_failed_run(folder, generation, failed_record(specs[r["run_id"]], err))
            continue
        out.append((r["run_id"], r["kernel_s"], r["wall_s"]))
    return out


def train_deep_groups(specs: list[RunSpec], scenarios: Mapping[int, Scenario]
                      ) -> tuple[dict[str, tuple[Any, NDArray[np.int64]]], dict[str, str]]:
    """Train the deep learners' runs of a batch, the seeds of one setting in one vmapped call.

    Returns (run_id -> (result, cells), run_id -> error line of a group that failed). A
    setting is everything of a run but its seed (`uavqirl.agents.training.train_many`).
    """
    from uavqirl.agents.deep.learners import is_deep
    from uavqirl.agents.training import train_many

    groups: dict[tuple[Any, ...], list[RunSpec]] = {}
    for spec in specs:
        if is_deep(spec.algorithm) and spec.scenario.n_uavs == 1:
            groups.setdefault(spec.setting, []).append(spec)
    done: dict[str, tuple[Any, NDArray[np.int64]]] = {}
    failed: dict[str, str] = {}
    for group in groups.values():
        first = group[0]
        try:
            results = train_many(scenarios.get(id(first.scenario), first.scenario),
                                 first.algorithm, first.episodes, [s.seed for s in group],
                                 first.hyperparameters, first.formulation,
                                 first.checkpoint_every, greedy_trajectory=False)
        except Exception as err:  # each of the group's runs is recorded as failed
            failed.update({s.run_id: error_line(err) for s in group})
            continue
        done.update({s.run_id: r for s, r in zip(group, results, strict=True)})
    return done, failed


def execute_batch(specs: Iterable[RunSpec], directory: str, generation: int
                  ) -> list[tuple[str, float, float]]:
    """Run a batch (one backend task) and write its finished runs into ``directory``.

    Runs are written in shards (`uavqirl.experiments.storage.shards.write_run_shard`): whenever
    `SHARD_EVERY_S` has passed since the last one, and at the end. A run that raises an error
    (an Exception) or whose record the shard refuses is recorded as failed
    (`write_failed_run`, with its error in one line) and the batch goes on. Returns (run_id,
    kernel seconds, wall seconds) per run written. Stops quietly, writing nothing more, if the
    directory was taken over by a newer generation.
    """
    from uavqirl.experiments.storage.locks import StaleGenerationError

    out: list[tuple[str, float, float]] = []
    folder = Path(directory)
    policy_dir = folder / "policies"
    pending: list[dict[str, Any]] = []
    by_id: dict[str, RunSpec] = {}
    last = time.perf_counter()
    this_batch: dict[int, Scenario] = {}  # id of a spec's scenario -> the canonical one
    specs = list(specs)
    for spec in specs:
        if id(spec.scenario) not in this_batch:
            this_batch[id(spec.scenario)] = _canonical(spec.scenario)
    trained, group_errors = train_deep_groups(specs, this_batch)
    try:
        for spec in specs:
            scenario = this_batch[id(spec.scenario)]
            try:
                if spec.run_id in group_errors:
                    raise RuntimeError(group_errors[spec.run_id])
                record = _execute(spec, policy_dir, scenario, trained.pop(spec.run_id, None))
            except Exception as err:  # one bad run does not sink the batch
                write_failed_run(folder, generation, failed_record(spec, err))
                continue
            by_id[spec.run_id] = spec
            pending.append(record)
            if time.perf_counter() - last >= SHARD_EVERY_S:
                out.extend(_write_shard_or_fail(folder, generation, pending, by_id))
                pending = []
                by_id = {}
                last = time.perf_counter()
        if pending:
            out.extend(_write_shard_or_fail(folder, generation, pending, by_id))
    except StaleGenerationError:
        pass
    return out
