"""Per-algorithm summaries of one setting (scenario, formulation): a report table's rows.

- `episodes_to_threshold`: per run, the first checkpoint episode at which quality reaches the
  threshold (`uavqirl.model.objectives.episodes_to_threshold` on each run's checkpoints).
- `AlgorithmSummary`: one algorithm's seeds in one setting, with the statistics a row shows.
- `summarise`: the rows of one setting, in the algorithms' order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from uavqirl.model import objectives
from uavqirl.reporting.numbers.data import (
    CHECKPOINTS_TABLE_COLUMNS,
    ReportData,
    ReportTables,
    report_tables,
)
from uavqirl.reporting.numbers.frames import as_frame, parse_json
from uavqirl.reporting.numbers.statistics import t_interval
from uavqirl.reporting.style import ordered_algorithms

__all__ = ["AlgorithmSummary", "episodes_to_threshold", "summarise", "summarise_tables"]

RUN_KEYS = ["algorithm", "scenario", "formulation", "seed"]
"""The columns that name a run."""


def episodes_to_threshold(checkpoints: Any, threshold: float = 0.9) -> pd.DataFrame:
    """Per run (algorithm, scenario, formulation, seed): its episodes to ``threshold``.

    `uavqirl.model.objectives.episodes_to_threshold` of the run's checkpoints in episode order
    (the first episode at which quality >= ``threshold``), +inf where none reaches it. Rows
    sorted by run; columns the run's keys and ``episodes_to_threshold`` (float).
    """
    cp = as_frame(checkpoints, CHECKPOINTS_TABLE_COLUMNS, "checkpoints")
    if cp.empty:
        return pd.DataFrame(columns=[*RUN_KEYS, "episodes_to_threshold"])
    cp = cp.assign(_q=pd.to_numeric(cp["quality"], errors="coerce").astype(float))
    rows = []
    for key, run in cp.groupby(RUN_KEYS, sort=True):
        run = run.sort_values("episode", kind="stable")
        first = objectives.episodes_to_threshold(
            zip(run["episode"].to_numpy(), run["_q"].to_numpy(), strict=True), threshold)
        rows.append((*key, math.inf if first is None else float(first)))
    return pd.DataFrame(rows, columns=[*RUN_KEYS, "episodes_to_threshold"])


@dataclass(frozen=True)
class AlgorithmSummary:
    """One row of a setting's table: one algorithm, over its seeds (runs)."""

    algorithm: str
    seeds: tuple[int, ...]
    episodes_budget: int
    episodes_to_threshold: tuple[float, ...]  # per seed: +inf never reached, NaN no checkpoints
    final_return: tuple[float, ...]
    quality: tuple[float, ...]
    greedy_esutr: tuple[float, ...]  # NaN where undefined
    reached: tuple[bool, ...]
    data_bits: tuple[float, ...]
    user_rates: tuple[tuple[float, ...], ...]
    wall_s: tuple[float, ...]
    esutr_optimum: float
    confidence: float = 0.95

    @property
    def n(self) -> int:
        """Number of seeds."""
        return len(self.seeds)

    @property
    def known_episodes_to_threshold(self) -> NDArray[np.float64]:
        """Per-seed episodes to threshold where checkpoints exist (+inf: never)."""
        e = np.asarray(self.episodes_to_threshold, dtype=np.float64)
        return e[~np.isnan(e)]

    @property
    def median_episodes_to_threshold(self) -> float:
        """Median over seeds, a seed that never reaches the threshold counted as +inf."""
        e = self.known_episodes_to_threshold
        return float(np.median(e)) if e.size else math.nan

    @property
    def seeds_reaching_threshold(self) -> int:
        """Seeds whose quality reaches the threshold at some checkpoint."""
        return int(np.isfinite(self.known_episodes_to_threshold).sum())

    @property
    def final_return_ci(self) -> tuple[float, float]:
        """(mean, half-width) of the final greedy return over seeds."""
        return t_interval(self.final_return, self.confidence)

    @property
    def quality_stats(self) -> tuple[float, float, float]:
        """(median, min, max) final quality over seeds."""
        q = np.asarray(self.quality, dtype=np.float64)
        return float(np.median(q)), float(q.min()), float(q.max())

    @property
    def esutr_median(self) -> float:
        """Median greedy ESUTR over the seeds where it is defined (NaN if none)."""
        e = np.asarray(self.greedy_esutr, dtype=np.float64)
        e = e[~np.isnan(e)]
        return float(np.median(e)) if e.size else math.nan

    @property
    def esutr_defined(self) -> int:
        """Seeds whose greedy rollout has an ESUTR (arrives, no rebound)."""
        return int((~np.isnan(np.asarray(self.greedy_esutr, dtype=np.float64))).sum())

    @property
    def arrived(self) -> int:
        """Seeds whose greedy rollout reaches the destination."""
        return int(sum(self.reached))

    @property
    def user_rates_mean(self) -> tuple[float, ...]:
        """Each user's mean rate along the greedy trajectory, averaged over seeds."""
        if not self.user_rates:
            return ()
        return tuple(float(v) for v in np.mean(np.asarray(self.user_rates), axis=0))


def summarise(data: ReportData, scenario: str, formulation: str, threshold: float = 0.9,
              confidence: float = 0.95) -> list[AlgorithmSummary]:
    """The table rows of one scenario and formulation, one per algorithm.

    From the runs table; episodes to threshold from the checkpoints table, with the same
    ``threshold`` for every learner.
    """
    return summarise_tables(report_tables(data), scenario, formulation, threshold, confidence)


def summarise_tables(t: ReportTables, scenario: str, formulation: str, threshold: float = 0.9,
                     confidence: float = 0.95) -> list[AlgorithmSummary]:
    """`summarise` of tables already read (`uavqirl.reporting.numbers.data.report_tables`)."""
    runs = t.runs[(t.runs["scenario"] == scenario) & (t.runs["formulation"] == formulation)]
    ett = episodes_to_threshold(t.checkpoints, threshold)
    ett = ett[(ett["scenario"] == scenario) & (ett["formulation"] == formulation)]
    opt = t.optima[(t.optima["scenario"] == scenario) & (t.optima["formulation"] == formulation)]
    esutr_optimum = float(opt["esutr_optimum"].iloc[0]) if not opt.empty else math.nan
    out = []
    for algorithm in ordered_algorithms(runs["algorithm"].unique()):
        rows = runs[runs["algorithm"] == algorithm].sort_values("seed")
        hits = dict(zip(ett.loc[ett["algorithm"] == algorithm, "seed"].astype(int),
                        ett.loc[ett["algorithm"] == algorithm, "episodes_to_threshold"],
                        strict=True))
        seeds = tuple(int(s) for s in rows["seed"])
        rates = tuple(tuple(float(v) for v in parse_json(r)) for r in rows["user_mean_rate_bps"])
        out.append(AlgorithmSummary(
            algorithm=algorithm, seeds=seeds,
            episodes_budget=int(pd.to_numeric(rows["episodes"]).max()),
            episodes_to_threshold=tuple(float(hits.get(s, math.nan)) for s in seeds),
            final_return=tuple(rows["final_return"].astype(float)),
            quality=tuple(rows["quality"].astype(float)),
            greedy_esutr=tuple(rows["greedy_esutr"].astype(float)),
            reached=tuple(bool(v) for v in rows["reached"]),
            data_bits=tuple(rows["data_bits"].astype(float)),
            user_rates=rates, wall_s=tuple(rows["wall_s"].astype(float)),
            esutr_optimum=esutr_optimum, confidence=confidence,
        ))
    return out
