"""The tuning objective, its tie rule and the held-back rule: one definition for every tuner.

``uavqirl tune`` and ``benchmarks/tuning.py`` (the grid that chose the defaults) score a
setting of a learner the same way:

- A run's **final quality** is its greedy quality at its last checkpoint
  (`uavqirl.model.objectives.quality`); its **greedy episodes** the first checkpoint whose
  greedy quality reaches `THRESHOLD` (`uavqirl.model.objectives.greedy_episodes`; never: None).
- A setting's **objective** is the mean over its (scenario, formulation) groups of the median
  over the seeds of the final quality (`objective`); its **speed** the median over all its runs
  of the greedy episodes, never counting as +inf (`speed`).
- **The tie rule** (`best`): the best objective wins; settings within `TIE` of it are tied and
  the fastest of them wins, then the larger objective, then the earlier one.
- **The held-back rule** (`compare`): on seeds the search never used, the tuned setting is
  *better* than the defaults only when the objective's difference exceeds `TIE` and a paired
  bootstrap of the seeds (`BOOTSTRAP_RESAMPLES` resamples, its own seeded stream) puts the lower
  end of the 95 % interval of the difference above 0; *worse* in the mirror case; else
  *no difference beyond the noise*.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from uavqirl.model import objectives

__all__ = ["BOOTSTRAP_RESAMPLES", "BOOTSTRAP_SEED", "NO_DIFFERENCE", "OBJECTIVE_TEXT",
           "THRESHOLD", "TIE", "RunScore", "best", "compare", "objective", "run_score",
           "speed"]

THRESHOLD = 0.9
"""The greedy quality a run must reach to count as converged (the claims' theta)."""
TIE = 0.005
"""Objectives within this of the best are tied (the faster wins)."""
BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 2026
NO_DIFFERENCE = "no difference beyond the noise"
OBJECTIVE_TEXT = ("mean over scenarios and formulations of the median over seeds of the final "
                  f"greedy quality; within {TIE} of the best, the smallest median greedy "
                  f"episodes to quality {THRESHOLD}")
RULE_TEXT = (f"better (worse) only if the difference of the objectives exceeds {TIE} and the "
             f"95 % interval of a paired bootstrap over the seeds ({BOOTSTRAP_RESAMPLES} "
             "resamples) lies above (below) 0")


@dataclass(frozen=True)
class RunScore:
    """What the objective reads of one run: its group, seed, final quality and speed."""

    scenario: str
    formulation: str
    seed: int
    quality: float
    greedy_episodes: int | None
    arrived: bool

    def to_json_dict(self) -> dict[str, Any]:
        """Plain data (Optuna user attributes, records)."""
        return {"scenario": self.scenario, "formulation": self.formulation, "seed": self.seed,
                "quality": self.quality, "greedy_episodes": self.greedy_episodes,
                "arrived": self.arrived}


def run_score(scenario: str, formulation: str, seed: int,
              checkpoints: Sequence[Mapping[str, Any]]) -> RunScore:
    """A run's score from its checkpoints (`uavqirl.agents.training.TrainResult.checkpoints`)."""
    if not checkpoints:
        raise ValueError("run_score: a run without checkpoints has no final quality")
    episodes = [int(c["episode"]) for c in checkpoints]
    qualities = [float(c["quality"]) for c in checkpoints]
    return RunScore(scenario, formulation, seed, qualities[-1],
                    objectives.greedy_episodes(episodes, qualities, THRESHOLD),
                    bool(checkpoints[-1]["reached"]))


def _groups(runs: Sequence[RunScore]) -> dict[tuple[str, str], list[RunScore]]:
    out: dict[tuple[str, str], list[RunScore]] = {}
    for r in runs:
        out.setdefault((r.scenario, r.formulation), []).append(r)
    return out


def objective(runs: Sequence[RunScore]) -> float:
    """The mean over (scenario, formulation) of the median over seeds of the final quality."""
    if not runs:
        raise ValueError("objective: no runs")
    return statistics.fmean(float(statistics.median(r.quality for r in group))
                            for group in _groups(runs).values())


def speed(runs: Sequence[RunScore]) -> float:
    """The median over all runs of the greedy episodes to `THRESHOLD` (never: +inf)."""
    return float(statistics.median(math.inf if r.greedy_episodes is None else r.greedy_episodes
                                   for r in runs))


def best(scores: Sequence[tuple[float, float]]) -> int:
    """The index of the winner among (objective, speed) pairs, by the tie rule."""
    if not scores:
        raise ValueError("best: no scores")
    top = max(o for o, _ in scores)
    tied = [i for i, (o, _) in enumerate(scores) if o >= top - TIE]
    return min(tied, key=lambda i: (scores[i][1], -scores[i][0], i))


def compare(tuned: Sequence[RunScore], defaults: Sequence[RunScore]) -> dict[str, Any]:
    """The held-back comparison of two settings run on the same groups and seeds.

    Returns ``tuned``, ``defaults`` (objectives), ``difference`` (tuned - defaults),
    ``interval`` (the 95 % paired bootstrap interval of the difference: the seeds resampled
    with replacement, the same draw for both settings and every group), ``verdict`` ("better",
    "worse" or `NO_DIFFERENCE`) and ``rule`` (the rule in words). ValueError when the two do not
    cover the same (scenario, formulation, seed) runs.
    """
    def table(runs: Sequence[RunScore]) -> dict[tuple[str, str], dict[int, float]]:
        out: dict[tuple[str, str], dict[int, float]] = {}
        for r in runs:
            out.setdefault((r.scenario, r.formulation), {})[r.seed] = r.quality
        return out

    a, b = table(tuned), table(defaults)
    if a.keys() != b.keys() or any(a[k].keys() != b[k].keys() for k in a):
        raise ValueError("compare: the two settings must cover the same runs")
    seeds = sorted({s for k in a for s in a[k]})
    keys = sorted(a)
    qa = np.array([[a[k].get(s, np.nan) for s in seeds] for k in keys])
    qb = np.array([[b[k].get(s, np.nan) for s in seeds] for k in keys])
    diff = objective(tuned) - objective(defaults)
    rng = np.random.default_rng(np.random.SeedSequence(BOOTSTRAP_SEED))
    draws = rng.integers(0, len(seeds), size=(BOOTSTRAP_RESAMPLES, len(seeds)))
    boot = (np.nanmedian(qa[:, draws], axis=2).mean(axis=0)
            - np.nanmedian(qb[:, draws], axis=2).mean(axis=0))
    lo, hi = (float(v) for v in np.quantile(boot, [0.025, 0.975]))
    if diff > TIE and lo > 0:
        verdict = "better"
    elif diff < -TIE and hi < 0:
        verdict = "worse"
    else:
        verdict = NO_DIFFERENCE
    return {"tuned": objective(tuned), "defaults": objective(defaults), "difference": diff,
            "interval": [lo, hi], "verdict": verdict, "rule": RULE_TEXT}
