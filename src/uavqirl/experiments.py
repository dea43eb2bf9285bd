"""Runs: what one training run is (`RunSpec`), its deterministic id, and its finished record.

A run is one learner trained on one scenario under one formulation with one seed. `execute`
trains it (`uavqirl.training.train`) and returns its record: the figures of DESIGN.md
(`final_return`, `optimum_return`, `quality`, `episodes_to_threshold`, `greedy_esutr`,
`reached_destination`, ...), the per-episode curves and the checkpoints. Sweeps and
reproductions run many of these through a backend (`uavqirl.backends`) into a results directory
(`uavqirl.store`).
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property, lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from uavqirl.scenario import Scenario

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

    @property
    def hyperparameters(self) -> dict[str, Any]:
        """The hyperparameters as a dict."""
        return dict(self.params)

    @cached_property
    def run_id(self) -> str:
        """Deterministic id: the same run always gets the same id (a hash of what defines it)."""
        scenario = self.scenario.to_dict()
        key = {
            "algorithm": self.algorithm, "scenario": scenario, "formulation": self.formulation,
            "seed": self.seed, "episodes": self.episodes, "hyperparameters": self.hyperparameters,
            "checkpoint_every": self.checkpoint_every, "threshold": self.threshold,
        }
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
    from uavqirl.planning import best_shortest_path_esutr, plan

    ret = plan(scenario, "return", formulation)
    esutr = plan(scenario, "esutr", formulation)
    shortest = best_shortest_path_esutr(scenario)
    return {"optimum_return": ret.value, "esutr_optimum": esutr.value,
            "shortest_path_esutr": shortest.value}


def episodes_to_threshold(checkpoints: Sequence[Mapping[str, Any]], threshold: float
                          ) -> int | None:
    """The first checkpoint episode whose quality reaches ``threshold`` (None if never)."""
    for cp in checkpoints:
        if cp["quality"] >= threshold:
            return int(cp["episode"])
    return None


def trajectory_data(scenario: Scenario, trajectory: Sequence[Sequence[int]]
                    ) -> tuple[float, list[float]]:
    """Data collected along a trajectory (bits: rate x slot summed over the steps) and each
    user's mean rate (bit/s) over the steps (start excluded)."""
    cells = np.array([c[0] * scenario.cells[1] + c[1] for c in trajectory], dtype=np.int64)
    return _cells_data(scenario, cells)


def _cells_data(scenario: Scenario, cells: NDArray[np.int64]) -> tuple[float, list[float]]:
    """`trajectory_data` of flat cells (``ix * N2 + iy``, the start included)."""
    if len(cells) < 2:
        return 0.0, [0.0] * len(scenario.users)
    ix, iy = np.divmod(cells[1:], scenario.cells[1])
    steps = scenario.user_rate_field()[ix, iy]  # (F, K), C-contiguous: fixed summation order
    bits = float(steps.sum() * scenario.slot_s)
    return bits, steps.mean(axis=0).tolist()


@lru_cache(maxsize=16)
def _cell_texts(n1: int, n2: int) -> tuple[str, ...]:
    """The JSON text of each cell ``[ix,iy]``, by flat index."""
    return tuple(f"[{ix},{iy}]" for ix in range(n1) for iy in range(n2))


def trajectory_json(scenario: Scenario, cells: NDArray[np.int64]) -> str:
    """The JSON text of a trajectory given as flat cells: ``[[ix,iy],...]``, as
    ``json.dumps(..., separators=(",", ":"))`` writes the list (several times faster, which
    matters for short runs: a trajectory has up to floor(E/T) + 1 cells)."""
    texts = _cell_texts(*scenario.cells)
    return "[" + ",".join([texts[c] for c in cells.tolist()]) + "]"


def _execute(spec: RunSpec, policy_dir: Path | None, trajectory: bool = True
             ) -> tuple[dict[str, Any], NDArray[np.int64]]:
    """`execute`, and the greedy rollout's flat cells. Without ``trajectory`` the record's
    trajectory is None (`execute_batch` writes it from the cells)."""
    from uavqirl.training import _train, save_policy

    start = time.perf_counter()
    result, cells = _train(spec.scenario, spec.algorithm, spec.episodes, seed=spec.seed,
                           params=spec.hyperparameters, formulation=spec.formulation,
                           checkpoint_every=spec.checkpoint_every,
                           greedy_trajectory=trajectory)
    refs = optima(spec.scenario, spec.formulation)
    greedy = result.greedy
    quality = result.checkpoints[-1]["quality"] if result.checkpoints else float("nan")
    bits, user_rates = _cells_data(spec.scenario, cells)
    record: dict[str, Any] = {
        "run_id": spec.run_id,
        "algorithm": spec.algorithm,
        "scenario": spec.scenario.name,
        "scenario_path": spec.scenario_path,
        "formulation": spec.formulation,
        "seed": spec.seed,
        "episodes": spec.episodes,
        "hyperparameters": dict(result.hyperparameters),
        "final_return": float(greedy["return"]),
        "optimum_return": refs["optimum_return"],
        "quality": float(quality),
        "episodes_to_threshold": episodes_to_threshold(result.checkpoints, spec.threshold),
        "threshold": spec.threshold,
        "greedy_esutr": greedy["esutr"],
        "esutr_optimum": refs["esutr_optimum"],
        "shortest_path_esutr": refs["shortest_path_esutr"],
        "reached_destination": bool(greedy["reached_destination"]),
        "trajectory": greedy["trajectory"],  # a fresh list of [ix, iy] (ints), or None
        "data_bits": bits,
        "user_mean_rate_bps": user_rates,
        "curves": {  # tolist: plain Python floats, ints and bools, the same values
            "return": np.asarray(result.episode_returns, dtype=np.float64).tolist(),
            "length": np.asarray(result.episode_lengths, dtype=np.int64).tolist(),
            "reached": np.asarray(result.episode_reached, dtype=np.bool_).tolist(),
        },
        "checkpoints": [dict(cp) for cp in result.checkpoints],
        "steps_total": int(result.steps_total),
        "kernel_s": float(result.wall_s),
        "wall_s": time.perf_counter() - start,
    }
    if spec.save_policy and policy_dir is not None and result.agent is not None:
        policy_dir.mkdir(parents=True, exist_ok=True)
        save_policy(result.agent, policy_dir / f"{spec.run_id}.npz")
        record["policy_file"] = f"policies/{spec.run_id}.npz"
    return record, cells


def execute(spec: RunSpec, policy_dir: Path | None = None) -> dict[str, Any]:
    """Train one run and return its record (JSON-able; times in seconds)."""
    return _execute(spec, policy_dir)[0]


DETERMINISTIC_EXCLUDE = ("kernel_s", "wall_s", "generation")


def comparable(record: Mapping[str, Any]) -> dict[str, Any]:
    """A record without its timings and generation (what must be equal across backends)."""
    return {k: v for k, v in record.items() if k not in DETERMINISTIC_EXCLUDE}


def execute_batch(specs: Iterable[RunSpec], directory: str, generation: int
                  ) -> list[tuple[str, float, float]]:
    """Run a batch (one backend task) and write each finished run into ``directory``.

    Returns (run_id, kernel seconds, wall seconds) per run. Stops quietly, writing nothing more,
    if the directory was taken over by a newer generation.
    """
    from uavqirl.store import RUNS_DIR, RawJSON, StaleGenerationError, write_run_file

    out: list[tuple[str, float, float]] = []
    folder = Path(directory)
    policy_dir = folder / "policies"
    for spec in specs:
        if (folder / RUNS_DIR / f"{spec.run_id}.json").is_file():
            continue  # done already (the same run, deterministic): by an earlier attempt
        record, cells = _execute(spec, policy_dir, trajectory=False)
        # The trajectory goes in as JSON text made from the cells (what json.dumps would write
        # of the list, in a fraction of the time).
        record["trajectory"] = RawJSON(trajectory_json(spec.scenario, cells))
        try:
            write_run_file(folder, generation, record)
        except StaleGenerationError:
            break
        out.append((record["run_id"], record["kernel_s"], record["wall_s"]))
    return out
