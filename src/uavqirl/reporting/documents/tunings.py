"""The report's comparison of two hyperparameter sets: the tuned defaults and the paper's.

Where a reproduction ran both (``reproduce --hyperparameters paper,tuned``), `tuning_rows`
lists, per setting (scenario, formulation) and learner, each set's median final quality, the
seeds whose greedy flight arrives, and the median episodes to the threshold under the paper's
metric (behaviour) and ours (greedy), from the same tables and convergence figures the
verdicts use (`uavqirl.reporting.numbers.convergence.convergence_table`); `verdict_changes` lists
the claims whose verdict differs between the two sets. `tuning_section` renders both.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from uavqirl.reporting.document import Document
from uavqirl.reporting.judgement.verdicts import same_threshold
from uavqirl.reporting.numbers.convergence import convergence_table
from uavqirl.reporting.numbers.data import ReportTables
from uavqirl.reporting.numbers.frames import tunings, with_tuning
from uavqirl.reporting.style import algorithm_label, ordered_algorithms

__all__ = ["tuning_rows", "tuning_section", "verdict_changes"]

_FORMULATION_ORDER = {"paper": 0, "arrive": 1}


def _median(values: Any) -> float:
    x = np.asarray(values, dtype=np.float64)
    return float(np.median(x)) if x.size else math.nan


def tuning_rows(t: ReportTables, threshold: float = 0.9) -> list[dict[str, Any]]:
    """Per (scenario, formulation, algorithm) and tuning: the figures the comparison shows.

    Each row: ``scenario``, ``formulation``, ``algorithm``, ``tuning``, ``seeds``,
    ``quality`` (median final quality), ``arrived`` (seeds whose final greedy flight arrives),
    ``behaviour`` and ``greedy`` (median episodes to ``threshold``, +inf for a seed that never
    reaches it, so +inf where most never do). In the report's order.
    """
    runs = with_tuning(t.runs)
    figures = convergence_table(t.episodes, t.checkpoints, t.optima, threshold)
    keys = ["algorithm", "scenario", "formulation", "tuning", "seed"]
    # the figures recomputed from the tables (as the verdicts use them), not runs.parquet's
    merged = runs[[*keys, "quality", "reached"]].merge(figures, on=keys, how="left")
    order = tunings(runs)
    rows = []
    settings = sorted({(s, f) for s, f in zip(runs["scenario"], runs["formulation"],
                                              strict=True)},
                      key=lambda p: (p[0], _FORMULATION_ORDER.get(p[1], 2), p[1]))
    for scenario, formulation in settings:
        mine = merged[(merged["scenario"] == scenario) & (merged["formulation"] == formulation)]
        for algorithm in ordered_algorithms(mine["algorithm"].unique()):
            for tuning in order:
                g = mine[(mine["algorithm"] == algorithm) & (mine["tuning"] == tuning)]
                if g.empty:
                    continue
                rows.append({
                    "scenario": scenario, "formulation": formulation, "algorithm": algorithm,
                    "tuning": tuning, "seeds": len(g),
                    "quality": _median(g["quality"].astype(float)),
                    "arrived": int(g["reached"].astype(bool).sum()),
                    "behaviour": _median(g["behaviour_episodes"].astype(float)),
                    "greedy": _median(g["greedy_episodes"].astype(float)),
                })
    return rows


def verdict_changes(records: Sequence[Mapping[str, Any]], threshold: float = 0.9
                    ) -> list[dict[str, Any]]:
    """The verdicts at ``threshold`` that differ between the tunings of the same setting.

    One entry per (claim, scenario, formulation, metric) with more than one verdict among its
    tunings: those keys and ``verdicts``, a mapping tuning -> verdict.
    """
    groups: dict[tuple[str, str, str, str], dict[str, str]] = {}
    for r in records:
        if not same_threshold(r.get("threshold"), threshold):
            continue
        key = (str(r["claim"]), str(r["scenario"]), str(r["formulation"]), str(r["metric"]))
        groups.setdefault(key, {})[str(r["tuning"])] = str(r["verdict"])
    return [{"claim": c, "scenario": s, "formulation": f, "metric": m, "verdicts": v}
            for (c, s, f, m), v in groups.items() if len(set(v.values())) > 1]


def _episodes(value: float) -> str:
    if math.isnan(value):
        return "—"
    return "never" if math.isinf(value) else f"{value:g}"


def tuning_section(doc: Document, t: ReportTables, records: Sequence[Mapping[str, Any]],
                   threshold: float = 0.9) -> None:
    """The section "Tuned and paper-faithful hyperparameters" (where the runs have both)."""
    order = tunings(with_tuning(t.runs))
    if len(order) < 2:
        return
    doc.h(2, "Tuned and paper-faithful hyperparameters")
    doc.p("The same learners, scenarios, formulations and seeds under each hyperparameter set: "
          "`tuned` (the learners' defaults, chosen by the equal-budget tuning on random layouts, "
          "docs/learners.md) and `paper` (γ = 1 for every learner and the exploration annealed "
          "over the run, as the paper describes; the values it does not publish as chosen "
          "there). Medians over seeds; episodes to θ = "
          f"{threshold:g} under the paper's metric (behaviour) and ours (greedy), 'never' "
          "where most seeds never reach it.")
    rows = tuning_rows(t, threshold)
    table = []
    for r in rows:
        table.append([f"{r['scenario']} · {r['formulation']}", algorithm_label(r["algorithm"]),
                      r["tuning"], f"{r['quality']:.3f}", f"{r['arrived']}/{r['seeds']}",
                      _episodes(r["behaviour"]), _episodes(r["greedy"])])
    doc.table(["setting", "algorithm", "hyperparameters", "final quality (median)",
               "greedy flight arrives", "behaviour episodes (median)",
               "greedy episodes (median)"], table)
    changes = verdict_changes(records, threshold)
    if not changes:
        doc.p(f"No verdict at θ = {threshold:g} differs between the two sets.")
        return
    doc.p(f"{len(changes)} verdicts at θ = {threshold:g} differ between the sets:")
    doc.table(["claim", "setting", "metric", *order],
              [[c["claim"], f"{c['scenario']} · {c['formulation']}", c["metric"],
                *(c["verdicts"].get(k, "—") for k in order)] for c in changes])

