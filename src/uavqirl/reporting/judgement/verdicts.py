"""The verdicts as records: ``verdicts.json``, and the report's sections rendered from them.

`verdict_records` turns `uavqirl.reporting.judgement.claims.Verdict` rows into plain JSON objects
(docs/outputs.md lists their fields; +inf, NaN and undefined numbers are null);
`write_verdicts` writes them atomically as strict JSON; `verdicts_section` and
`threshold_sweep_section` render the report's Verdicts and threshold-sweep sections from those
same records, so that the report and the file show one set of numbers.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

from uavqirl.experiments.storage.atomic import write_json
from uavqirl.reporting.document import Document
from uavqirl.reporting.judgement.claims import (
    CLAIMS,
    FINAL_QUALITY,
    HEADLINE_THRESHOLD,
    QUALITY_CLAIMS,
    SPEED_CLAIMS,
    THRESHOLDS,
    Verdict,
)
from uavqirl.reporting.numbers.convergence import METRICS
from uavqirl.reporting.style import algorithm_label

__all__ = [
    "OUR_METRIC",
    "PAPER_METRIC",
    "VERDICTS_FILE",
    "find_record",
    "same_threshold",
    "setting_name",
    "threshold_sweep_section",
    "verdict_records",
    "verdicts_section",
    "write_verdicts",
]

VERDICTS_FILE = "verdicts.json"
"""The verdicts' file name in an output folder."""
PAPER_METRIC = "behaviour"
"""The paper's convergence metric (Fig. 3(a): the behaviour return per episode)."""
OUR_METRIC = "greedy"
"""The toolkit's convergence metric (the greedy rollout's quality at checkpoints)."""

_COUNTS = ("reaching_a", "reaching_b", "arrived_a", "arrived_b")


def _number(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def verdict_records(rows: Sequence[Verdict]) -> list[dict[str, Any]]:
    """Each verdict as a JSON object (strict JSON: +inf, NaN and undefined as null).

    The `Verdict` fields, with ``changed_by_holm`` (``verdict_holm`` differs from ``verdict``)
    added; counts that do not apply (``reaching_*`` of C3, C4; ``arrived_*`` of the speed
    claims) are null.
    """
    out = []
    for v in rows:
        record = {k: _number(x) for k, x in asdict(v).items()}
        for k in _COUNTS:
            if record[k] == -1:
                record[k] = None
        record["changed_by_holm"] = v.verdict_holm != v.verdict
        out.append(record)
    return out


def write_verdicts(out_dir: str | Path,
                   rows: Sequence[Verdict] | Sequence[Mapping[str, Any]]) -> Path:
    """Write ``verdicts.json`` atomically under ``out_dir``; returns its path.

    ``rows``: `Verdict` rows (written as their `verdict_records`) or those records themselves.
    """
    path = Path(out_dir) / VERDICTS_FILE
    records = [verdict_records([r])[0] if isinstance(r, Verdict) else dict(r) for r in rows]
    write_json(path, records)
    return path


# ---------------------------------------------------------------------------------------------
# The report's sections, from the records
# ---------------------------------------------------------------------------------------------
def _settings(records: Sequence[Mapping[str, Any]]) -> list[tuple[str, str, str]]:
    seen: dict[tuple[str, str, str], None] = {}
    for r in records:
        seen.setdefault((r["scenario"], r["formulation"], r["tuning"]), None)
    return list(seen)


def setting_name(setting: tuple[str, str, str], with_tuning: bool) -> str:
    """A setting as the report names it: ``scenario · formulation`` (`` · tuning``)."""
    return " · ".join(setting if with_tuning else setting[:2])


def _fmt(value: Any, digits: int = 3) -> str:
    if value is None:
        return "—"
    if isinstance(value, float):
        return f"{value:.{digits}g}"
    return str(value)


def _ratio(r: Mapping[str, Any]) -> str:
    if r["ratio"] is not None:
        return f"{r['ratio']:.3g}"
    if not (r["n_a"] and r["n_b"]):
        return "—"
    if r["median_a"] is None and r["median_b"] is None:
        return "undefined"
    return "∞"


def _median(value: Any, n: int) -> str:
    if value is None:
        return "never" if n else "—"
    return f"{value:.4g}"


def same_threshold(a: Any, b: float) -> bool:
    """Whether a record's ``threshold`` (None: none) is the threshold ``b``."""
    return a is not None and abs(float(a) - b) < 1e-12


def find_record(records: Sequence[Mapping[str, Any]], claim: str,
                setting: tuple[str, str, str], metric: str, threshold: float | None
                ) -> Mapping[str, Any] | None:
    """The record of a claim in a setting under a metric (at ``threshold``, or any); or None."""
    for r in records:
        if (r["claim"], r["scenario"], r["formulation"], r["tuning"], r["metric"]) != (
                claim, *setting, metric):
            continue
        if threshold is None or same_threshold(r["threshold"], threshold):
            return r
    return None


def verdicts_section(doc: Document, records: Sequence[Mapping[str, Any]], *, alpha: float,
                     rules: Mapping[str, str], threshold: float = HEADLINE_THRESHOLD) -> None:
    """The report's Verdicts section: the headline table, Holm's changes, details per claim.

    ``records`` are `verdict_records`; the headline shows each speed claim under the paper's
    metric (`PAPER_METRIC`) and ours (`OUR_METRIC`) at ``threshold``, C3 and C4 under final
    quality; ``rules`` the rule text of each claim.
    """
    settings = _settings(records)
    tunings = {s[2] for s in settings}
    names = [setting_name(s, len(tunings) > 1) for s in settings]
    doc.h(2, "Verdicts")
    rows = []
    for claim, text in CLAIMS.items():
        metrics = [PAPER_METRIC, OUR_METRIC] if claim in SPEED_CLAIMS else [FINAL_QUALITY]
        for metric in metrics:
            cells = []
            for s in settings:
                r = find_record(records, claim, s, metric,
                          threshold if metric != FINAL_QUALITY else None)
                cells.append("—" if r is None else r["verdict"])
            label = f"{claim}: {text}" if metric == metrics[0] else claim
            rows.append([label, metric, *cells])
    doc.table(["claim", "metric", *names], rows)
    doc.p(f"Speed claims (C1, C2, C5) at θ = {threshold:g} under the paper's metric "
          f"(`{PAPER_METRIC}`: the 20-episode moving mean of the behaviour return against θ × "
          f"the optimum return) and ours (`{OUR_METRIC}`: the first checkpoint with greedy "
          f"quality ≥ θ); the other two metrics and thresholds are in the details and the "
          f"threshold sweep. Significance level α = {alpha:g}; QiRL is `qirl` (Algorithm 1; "
          "`qirl-grover` appears in the tables, not in the verdicts). Seeds are independent "
          "runs, so the tests are unpaired. 'contradicted': significantly the opposite; 'not "
          "supported': the estimate misses the claim without a significant opposite; "
          "'inconclusive': the data cannot decide under the rule; 'not applicable': a "
          "trajectory claim where fewer than half the seeds' greedy flights arrive.")
    changed = [r for r in records if r["changed_by_holm"]]
    if changed:
        doc.p(f"Decided on Holm-adjusted p values (one family per metric and threshold), "
              f"{len(changed)} of {len(records)} verdicts change:")
        doc.ul(f"{r['claim']}, {setting_name((r['scenario'], r['formulation'], r['tuning']), True)}"
               f", {r['metric']}" + (f", θ = {r['threshold']:g}" if r["threshold"] is not None
                                     else "")
               + f": {r['verdict']} → {r['verdict_holm']}" for r in changed)
    else:
        doc.p(f"Decided on Holm-adjusted p values (one family per metric and threshold), no "
              f"verdict of the {len(records)} changes.")
    for claim, text in CLAIMS.items():
        doc.h(3, f"{claim}: {text}")
        doc.p(f"Rule: {rules[claim]}")
        if claim in SPEED_CLAIMS:
            c = SPEED_CLAIMS[claim]
            doc.p(f"A = {algorithm_label(c.a)}, B = {algorithm_label(c.b)}; E in episodes, "
                  f"θ = {threshold:g}.")
            header = ["setting", "metric", "verdict", "r", "median E(A)", "median E(B)",
                      "A reaching", "B reaching", "p", "p'", "p (Holm)", "p' (Holm)",
                      "verdict (Holm)"]
            table = []
            for s, name in zip(settings, names, strict=True):
                for metric in METRICS:
                    r = find_record(records, claim, s, metric, threshold)
                    if r is None:
                        continue
                    table.append([
                        name, metric, r["verdict"], _ratio(r), _median(r["median_a"], r["n_a"]),
                        _median(r["median_b"], r["n_b"]), f"{r['reaching_a']}/{r['n_a']}",
                        f"{r['reaching_b']}/{r['n_b']}", _fmt(r["p_value"]),
                        _fmt(r["p_value_opposite"]), _fmt(r["p_value_holm"]),
                        _fmt(r["p_value_opposite_holm"]), r["verdict_holm"]])
        else:
            a, b = QUALITY_CLAIMS[claim]
            doc.p(f"a = {algorithm_label(a)}, b = {algorithm_label(b)}; q = final quality.")
            header = ["setting", "verdict", "median q(a)", "median q(b)", "a arrives",
                      "b arrives", "p", "p'", "p (Holm)", "d [lo, hi]", "verdict (Holm)"]
            table = []
            for s, name in zip(settings, names, strict=True):
                r = find_record(records, claim, s, FINAL_QUALITY, None)
                if r is None:
                    continue
                interval = "—" if r["difference"] is None else (
                    f"{r['difference']:+.3f} [{_fmt(r['low'])}, {_fmt(r['high'])}]")
                table.append([
                    name, r["verdict"], _fmt(r["median_a"]), _fmt(r["median_b"]),
                    f"{r['arrived_a']}/{r['n_a']}", f"{r['arrived_b']}/{r['n_b']}",
                    _fmt(r["p_value"]), _fmt(r["p_value_opposite"]), _fmt(r["p_value_holm"]),
                    interval, r["verdict_holm"]])
        doc.table(header, table)


def threshold_sweep_section(doc: Document, records: Sequence[Mapping[str, Any]],
                            thresholds: Sequence[float] = THRESHOLDS) -> None:
    """The threshold sweep: per speed claim, its verdict at each threshold, metric, setting."""
    settings = _settings(records)
    tunings = {s[2] for s in settings}
    doc.h(2, "Threshold sweep")
    doc.p("The speed claims' verdicts at each threshold θ (the headline uses "
          f"θ = {HEADLINE_THRESHOLD:g}), under each metric and in each setting.")
    header = ["metric", "setting", *(f"θ = {t:g}" for t in thresholds)]
    for claim in SPEED_CLAIMS:
        doc.h(3, f"{claim} across thresholds: {CLAIMS[claim]}")
        table = []
        for metric in METRICS:
            for s in settings:
                cells = []
                for t in thresholds:
                    r = find_record(records, claim, s, metric, t)
                    cells.append("—" if r is None else r["verdict"])
                table.append([metric, setting_name(s, len(tunings) > 1), *cells])
        doc.table(header, table)
