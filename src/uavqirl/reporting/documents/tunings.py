"""The report's comparison of hyperparameter sets: the tuned defaults, the paper's, files.

Where a reproduction ran several (``reproduce --hyperparameters paper,tuned``, or a shipped set
or a set file beside them), `tuning_rows` lists, per setting (scenario, formulation) and
learner, each set's median final quality, the seeds whose greedy flight arrives, and the median
episodes to the threshold under the paper's metric (behaviour) and ours (greedy), from the same
tables and convergence figures the verdicts use
(`uavqirl.reporting.numbers.convergence.convergence_table`); `verdict_changes` lists the claims
whose verdict differs between the sets. `tuning_section` renders both, with where each set
other than ``tuned`` and ``paper`` came from (`set_origin`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from uavqirl.reporting.document import Document
from uavqirl.reporting.judgement.verdicts import same_threshold
from uavqirl.reporting.numbers.convergence import convergence_table
from uavqirl.reporting.numbers.data import ReportTables
from uavqirl.reporting.numbers.frames import tunings, with_tuning
from uavqirl.reporting.numbers.statistics import EpisodesMedian, episodes_median
from uavqirl.reporting.style import algorithm_label, ordered_algorithms

__all__ = ["set_origin", "tuning_rows", "tuning_section", "verdict_changes"]

_FORMULATION_ORDER = {"paper": 0, "arrive": 1}


def _median(values: Any) -> float:
    x = np.asarray(values, dtype=np.float64)
    return float(np.median(x)) if x.size else math.nan


def tuning_rows(t: ReportTables, threshold: float = 0.9) -> list[dict[str, Any]]:
    """Per (scenario, formulation, algorithm) and tuning: the figures the comparison shows.

    Each row: ``scenario``, ``formulation``, ``algorithm``, ``tuning``, ``seeds``,
    ``quality`` (median final quality), ``arrived`` (seeds whose final greedy flight arrives),
    ``behaviour`` and ``greedy`` (median episodes to ``threshold``, +inf for a seed that never
    reaches it, so +inf where most never do: `uavqirl.reporting.numbers.statistics.episodes_median`)
    and ``behaviour_reached``, ``greedy_reached`` (the seeds that reach it). In the report's
    order.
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
                medians = {key: episodes_median(g[f"{key}_episodes"].astype(float))
                           for key in ("behaviour", "greedy")}
                rows.append({
                    "scenario": scenario, "formulation": formulation, "algorithm": algorithm,
                    "tuning": tuning, "seeds": len(g),
                    "quality": _median(g["quality"].astype(float)),
                    "arrived": int(g["reached"].astype(bool).sum()),
                    **{key: m.median for key, m in medians.items()},
                    **{f"{key}_reached": m.reached for key, m in medians.items()},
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


def _episodes(row: Mapping[str, Any], key: str) -> str:
    return EpisodesMedian(row[key], row[f"{key}_reached"], row["seeds"]).text


_BUILT_IN_TEXT = {
    "tuned": "`tuned` (the learners' defaults, chosen by the equal-budget tuning on random "
             "layouts, docs/learners.md)",
    "paper": "`paper` (γ = 1 for every learner and the exploration annealed over the run, as "
             "the paper describes; the values it does not publish as chosen there)",
}


def set_origin(label: str, record: Mapping[str, Any] | None) -> str:
    """Where the set labelled ``label`` came from, in words, from its record in meta.json.

    ``record``: its entry of ``meta.json``'s ``hyperparameter_sets`` (None where the results
    have none: a reproduction written before sets were recorded).
    """
    if label in _BUILT_IN_TEXT:
        return _BUILT_IN_TEXT[label]
    path = None if record is None else record.get("path")
    if path:
        return f"`{label}` (from the file {path})"
    if record is not None:
        return f"`{label}` (the shipped set {label})"
    return f"`{label}`"


def _values_text(values: Any) -> str:
    if not isinstance(values, Mapping) or not values:
        return "—"
    return "; ".join(f"{learner}: " + (", ".join(f"{k} = {v}" for k, v in given.items())
                                        if isinstance(given, Mapping) and given else "defaults")
                     for learner, given in values.items())


def _provenance_text(provenance: Any, limit: int = 300) -> str:
    if not isinstance(provenance, Mapping) or not provenance:
        return "—"
    text = json.dumps(dict(provenance), sort_keys=True, ensure_ascii=False, default=str)
    return text if len(text) <= limit else text[:limit - 1] + "…"


def tuning_section(doc: Document, t: ReportTables, records: Sequence[Mapping[str, Any]],
                   threshold: float = 0.9, sets: Mapping[str, Any] | None = None) -> None:
    """The section on the runs' hyperparameter sets, where they are several or one is a file.

    Titled "Tuned and paper-faithful hyperparameters" where the sets are ``tuned`` and
    ``paper``, "Hyperparameter sets" where one is another (a shipped set, a file: what it gives
    and its provenance are listed, from ``sets``, ``meta.json``'s ``hyperparameter_sets``).
    Nothing for one built-in set.
    """
    order = tunings(with_tuning(t.runs))
    built_in = set(order) <= set(_BUILT_IN_TEXT)
    if len(order) < 2 and built_in:
        return
    sets = sets if isinstance(sets, Mapping) else {}
    doc.h(2, "Tuned and paper-faithful hyperparameters" if built_in else "Hyperparameter sets")
    texts = [set_origin(label, sets.get(label)) for label in order]
    lead = ("The same learners, scenarios, formulations and seeds under each hyperparameter "
            "set: " + " and ".join(texts) + "." if len(order) > 1 else
            f"The runs use one hyperparameter set, {texts[0]}.")
    if len(order) > 1:
        lead += (" Medians over seeds; episodes to θ = "
                 f"{threshold:g} under the paper's metric (behaviour) and ours (greedy), a seed "
                 "that never reaches θ counted as +∞ ('never' where the median is), with the "
                 "seeds that reach it.")
    doc.p(lead)
    others = [label for label in order if label not in _BUILT_IN_TEXT]
    if others:
        doc.p("What each set other than `tuned` and `paper` gives the learners (the rest of "
              "their hyperparameters keep the defaults; a learner that anneals and is given no "
              "`anneal_episodes` anneals over the run) and where it came from, as `meta.json` "
              "records it (`hyperparameter_sets`):")
        given = []
        for label in others:
            record = sets.get(label)
            record = record if isinstance(record, Mapping) else {}
            given.append([f"`{label}`", str(record.get("path") or
                                           ("shipped set" if record else "not recorded")),
                         _values_text(record.get("values")),
                         _provenance_text(record.get("provenance"))])
        doc.table(["set", "file", "values given", "provenance"], given)
    if len(order) < 2:
        return
    rows = tuning_rows(t, threshold)
    table = []
    for r in rows:
        table.append([f"{r['scenario']} · {r['formulation']}", algorithm_label(r["algorithm"]),
                      r["tuning"], f"{r['quality']:.3f}", f"{r['arrived']}/{r['seeds']}",
                      _episodes(r, "behaviour"), _episodes(r, "greedy")])
    doc.table(["setting", "algorithm", "hyperparameters", "final quality (median)",
               "greedy flight arrives", "behaviour episodes (median; seeds reached)",
               "greedy episodes (median; seeds reached)"], table)
    changes = verdict_changes(records, threshold)
    between = "the two sets" if len(order) == 2 else "the sets"
    if not changes:
        doc.p(f"No verdict at θ = {threshold:g} differs between {between}.")
        return
    doc.p(f"{len(changes)} verdicts at θ = {threshold:g} differ between the sets:")
    doc.table(["claim", "setting", "metric", *order],
              [[c["claim"], f"{c['scenario']} · {c['formulation']}", c["metric"],
                *(c["verdicts"].get(k, "—") for k in order)] for c in changes])
