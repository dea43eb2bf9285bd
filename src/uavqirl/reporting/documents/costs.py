"""The report's section "Cost to the threshold": env steps and seconds to theta per learner.

Written where a reproduction has deep learners beside tabular ones (``reproduce --suite
deep``), whose budgets are in different units: per setting, each learner's env steps per run,
its median final quality, and the median over seeds of its episodes, env steps and seconds
to theta (`uavqirl.reporting.numbers.costs`), a seed that never reached theta counting as
+inf (as in every median of the report).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import pandas as pd

from uavqirl.agents import is_deep
from uavqirl.reporting.document import Document
from uavqirl.reporting.numbers.costs import cost_table
from uavqirl.reporting.numbers.data import ReportData, ReportTables, scenario_of
from uavqirl.reporting.numbers.frames import tunings
from uavqirl.reporting.numbers.statistics import episodes_median
from uavqirl.reporting.style import algorithm_label, ordered_algorithms

__all__ = ["COST_HEADER", "cost_rows", "cost_section", "has_deep"]

COST_HEADER = ("algorithm", "seeds", "env steps per run (mean)", "quality (median)",
               "episodes to θ (median)", "env steps to θ (median)", "seconds to θ (median)",
               "learning s per run (mean)")
"""The columns of a setting's cost table."""


def has_deep(runs: pd.DataFrame) -> bool:
    """Whether the runs table has a deep learner's runs."""
    return any(is_deep(str(a)) for a in runs["algorithm"].unique())


def _count(v: float) -> str:
    if math.isnan(v):
        return "—"
    if math.isinf(v):
        return "never"
    return f"{v:,.0f}" if v >= 100 else f"{v:.3g}"


def _median(values: Any) -> tuple[float, int, int]:
    m = episodes_median(np.asarray(values, dtype=float))
    return m.median, m.reached, m.seeds


def cost_rows(costs: pd.DataFrame, runs: pd.DataFrame) -> list[list[str]]:
    """One setting's rows of the cost table (``costs`` and ``runs`` of that setting)."""
    rows = []
    for algorithm in ordered_algorithms(runs["algorithm"].unique()):
        c = costs[costs["algorithm"] == algorithm]
        r = runs[runs["algorithm"] == algorithm]
        episodes, reached, seeds = _median(c["greedy_episodes"])
        steps = _median(c["steps_to_theta"])[0]
        seconds = _median(c["seconds_to_theta"])[0]
        rows.append([
            algorithm_label(algorithm), str(len(r)), _count(float(c["env_steps"].mean())),
            f"{float(r['quality'].median()):.3f}",
            f"{_count(episodes)} ({reached}/{seeds} reached)", _count(steps),
            "never" if math.isinf(seconds) else f"{seconds:.3g}",
            f"{float(r['wall_s'].mean()):.3g}"])
    return rows


def cost_section(doc: Document, data: ReportData, t: ReportTables, threshold: float
                 ) -> pd.DataFrame | None:
    """Write the section where the runs have deep learners; return the cost table (or None).

    The deep learners' steps per budget episode are read from ``meta.json`` (``step_budgets``,
    `uavqirl.studies.budgets`) where it records them.
    """
    if not has_deep(t.runs):
        return None
    recorded = data.meta.get("step_budgets") or []
    budgets = {f"{b['scenario']} · {b['formulation']}"
               + (f" · {b['tuning']}" if len({x['tuning'] for x in recorded}) > 1 else ""):
               b["steps_per_episode"] for b in recorded if isinstance(b, Mapping)}
    names = {str(s) for s in t.runs["scenario"].unique()}
    costs = cost_table(t.runs, t.episodes, t.checkpoints,
                       {n: scenario_of(data, n) for n in names}, threshold)
    doc.h(2, "Cost to the threshold")
    doc.p("Every learner of a setting gets the same env steps per run: a tabular learner its "
          "episodes, a deep one (PPO, DQN) the episodes times the mean training-episode length "
          "of the tabular runs of its setting (its steps per budget episode). Per learner: "
          "the env steps per run, the median final quality, and the median over seeds of the "
          f"episodes, env steps and seconds until the greedy quality first reached θ = "
          f"{threshold:g} (a seed that never did counts as never). Env steps to θ: a tabular "
          "run's training-episode lengths summed through that checkpoint; a deep run's budget "
          "episodes there times its steps per episode. Seconds to θ: the run's learning time "
          "(compilation excluded; a deep run's is its vmapped call's time shared among its "
          "seeds) times its env steps to θ over its env steps.")
    if budgets:
        doc.p("Steps per budget episode of the deep learners (the tabular runs' mean episode "
              "length): " + "; ".join(f"{k}: {v}" for k, v in budgets.items()) + ".")
    several = len(tunings(t.runs)) > 1
    keys = ["scenario", "formulation"] + (["tuning"] if several else [])
    for key, runs in t.runs.groupby(keys, sort=False):
        key = key if isinstance(key, tuple) else (key,)
        mask = np.ones(len(costs), dtype=bool)
        for k, v in zip(keys, key, strict=True):
            mask &= (costs[k] == v).to_numpy()
        doc.h(3, " · ".join(str(k) for k in key))
        doc.table(list(COST_HEADER), cost_rows(costs[mask], runs))
    return costs
