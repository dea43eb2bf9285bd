"""The four convergence figures of every run, recomputed from the reproduction's tables alone.

`convergence_table` reads ``episodes.parquet``'s behaviour returns, ``checkpoints.parquet``'s
greedy qualities and ``optima.parquet``'s exact optimum returns, and gives per run (algorithm,
scenario, formulation, tuning, seed) the four figures of `uavqirl.model.objectives` at a
threshold theta, as floats (+inf: never reached), with each metric's floor: the earliest
episode the metric can give (the run's first checkpoint for the greedy pair,
`uavqirl.model.objectives.BEHAVIOUR_WINDOW` for the behaviour pair).

A table without a ``tuning`` column is one whose runs all used the tuned hyperparameters
(`with_tuning`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from uavqirl.model import objectives
from uavqirl.reporting.numbers.frames import DEFAULT_TUNING, as_frame, with_tuning

__all__ = [
    "DEFAULT_TUNING",
    "METRICS",
    "RUN_KEYS",
    "SETTING_KEYS",
    "convergence_table",
    "convergence_tables",
    "with_tuning",
]

RUN_KEYS = ("algorithm", "scenario", "formulation", "tuning", "seed")
"""The columns that name a run."""
SETTING_KEYS = ("scenario", "formulation", "tuning")
"""The columns that name a setting."""

METRICS: dict[str, tuple[str, str]] = {
    "greedy": ("greedy_episodes", "greedy_floor"),
    "greedy-sustained": ("greedy_sustained_episodes", "greedy_floor"),
    "behaviour": ("behaviour_episodes", "behaviour_floor"),
    "behaviour-sustained": ("behaviour_sustained_episodes", "behaviour_floor"),
}
"""Each convergence metric's name: (its column in `convergence_table`, its floor's column)."""

_GREEDY: dict[str, Callable[..., int | None]] = {
    "greedy_episodes": objectives.greedy_episodes,
    "greedy_sustained_episodes": objectives.greedy_sustained_episodes,
}
_BEHAVIOUR: dict[str, Callable[..., int | None]] = {
    "behaviour_episodes": objectives.behaviour_episodes,
    "behaviour_sustained_episodes": objectives.behaviour_sustained_episodes,
}


def _figure(value: int | None) -> float:
    return math.inf if value is None else float(value)


def _groups(frame: pd.DataFrame) -> dict[tuple[Any, ...], NDArray[np.intp]]:
    """Row positions of each run, in episode order (``frame`` is sorted by run and episode)."""
    if frame.empty:
        return {}
    return {tuple(k): v for k, v in frame.groupby(list(RUN_KEYS), sort=False).indices.items()}


def _sorted(frame: pd.DataFrame) -> pd.DataFrame:
    frame = frame.assign(seed=frame["seed"].astype(np.int64),
                         episode=frame["episode"].astype(np.int64))
    return frame.sort_values([*RUN_KEYS, "episode"], kind="stable").reset_index(drop=True)


def _optima(optima: Any) -> dict[tuple[str, str], float]:
    frame = as_frame(optima, ("scenario", "formulation", "optimum_return"), "optima")
    values = pd.to_numeric(frame["optimum_return"], errors="coerce").astype(float)
    return {(str(s), str(f)): float(v)
            for s, f, v in zip(frame["scenario"], frame["formulation"], values, strict=True)}


def convergence_tables(episodes: Any, checkpoints: Any, optima: Any,
                       thresholds: Sequence[float]) -> dict[float, pd.DataFrame]:
    """`convergence_table` at each of ``thresholds`` (the tables grouped once)."""
    ep = _sorted(with_tuning(as_frame(episodes, ("algorithm", "scenario", "formulation",
                                                 "seed", "episode", "return"), "episodes")))
    cp = _sorted(with_tuning(as_frame(checkpoints, ("algorithm", "scenario", "formulation",
                                                    "seed", "episode", "quality"),
                                      "checkpoints")))
    best = _optima(optima)
    ep_groups, cp_groups = _groups(ep), _groups(cp)
    returns = ep["return"].to_numpy(dtype=np.float64)
    ep_numbers = ep["episode"].to_numpy()
    quality = pd.to_numeric(cp["quality"], errors="coerce").to_numpy(dtype=np.float64)
    cp_numbers = cp["episode"].to_numpy()
    runs = sorted(set(ep_groups) | set(cp_groups))
    inputs = []
    for run in runs:
        rows = ep_groups.get(run, np.zeros(0, dtype=np.intp))
        numbers = ep_numbers[rows]
        if numbers.size and not np.array_equal(numbers, np.arange(1, numbers.size + 1)):
            raise ValueError(f"episodes: run {run}: episodes are not numbered 1..{numbers.size}")
        if rows.size and (run[1], run[2]) not in best:
            raise ValueError(f"optima: no optimum_return for scenario {run[1]!r}, formulation "
                             f"{run[2]!r}")
        cps = cp_groups.get(run, np.zeros(0, dtype=np.intp))
        inputs.append((returns[rows], best.get((run[1], run[2]), math.nan),
                       cp_numbers[cps].tolist(), quality[cps]))
    out = {}
    keys = pd.DataFrame(runs, columns=list(RUN_KEYS))
    keys["seed"] = keys["seed"].astype(np.int64)
    greedy_floor = [float(e[0]) if e else math.nan for _, _, e, _ in inputs]
    for theta in thresholds:
        columns: dict[str, list[float]] = {c: [] for c in (*_GREEDY, *_BEHAVIOUR)}
        for r, optimum, cp_episodes, q in inputs:
            for name, rule in _GREEDY.items():
                columns[name].append(_figure(rule(cp_episodes, q, theta)))
            for name, rule in _BEHAVIOUR.items():
                columns[name].append(_figure(rule(r, optimum, theta)))
        out[float(theta)] = keys.assign(
            **columns, greedy_floor=greedy_floor,
            behaviour_floor=float(objectives.BEHAVIOUR_WINDOW))
    return out


def convergence_table(episodes: Any, checkpoints: Any, optima: Any, threshold: float = 0.9
                      ) -> pd.DataFrame:
    """Per run, the four convergence figures at ``threshold`` and the metrics' floors.

    Columns: `RUN_KEYS` (``tuning`` `DEFAULT_TUNING` where the tables lack it),
    ``greedy_episodes``, ``greedy_sustained_episodes`` (from the run's checkpoints: episode and
    quality, in episode order), ``behaviour_episodes``, ``behaviour_sustained_episodes`` (from
    its episode returns, episode 1 first, against R* = the ``optimum_return`` of its scenario
    and formulation in ``optima``), each a float, +inf where never reached; ``greedy_floor``
    (the run's first checkpoint episode, NaN without checkpoints) and ``behaviour_floor``
    (`uavqirl.model.objectives.BEHAVIOUR_WINDOW`). One row per run of either table, sorted
    by run. ValueError where a run's episodes are not numbered 1..n or its optimum is missing.
    """
    return convergence_tables(episodes, checkpoints, optima, [threshold])[float(threshold)]

