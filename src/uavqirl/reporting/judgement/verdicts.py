"""The verdicts as records: ``verdicts.json``, and the report's sections rendered from them.

`verdict_records` turns `uavqirl.reporting.judgement.claims.Verdict` rows into plain JSON objects
(docs/outputs.md lists their fields; +inf, NaN and undefined numbers are null);
`write_verdicts` writes them atomically as strict JSON; `verdicts_section` and
`threshold_sweep_section` render the report's Verdicts and threshold-sweep sections from those
same records, so that the report and the file show one set of numbers; `findings_text` is the
paragraph the report opens with, generated from them: which claims hold and which fail, under
each headline metric, with the numbers that decided.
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
    CONTRADICTED,
    FINAL_QUALITY,
    HEADLINE_THRESHOLD,
    INCONCLUSIVE,
    NOT_APPLICABLE,
    NOT_SUPPORTED,
    QUALITY_CLAIMS,
    SPEED_CLAIMS,
    SUPPORTED,
    THRESHOLDS,
    Verdict,
)
from uavqirl.reporting.numbers.convergence import METRICS
from uavqirl.reporting.numbers.statistics import EpisodesMedian
from uavqirl.reporting.style import algorithm_label

__all__ = [
    "OUR_METRIC",
    "PAPER_METRIC",
    "VERDICTS_FILE",
    "find_record",
    "findings_text",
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


def _episodes(r: Mapping[str, Any], side: str) -> str:
    """A record's median episodes of learner ``side`` (``a``, ``b``) with its seeds reached."""
    n, median = int(r[f"n_{side}"]), r[f"median_{side}"]
    value = float(median) if median is not None else math.inf if n else math.nan
    return EpisodesMedian(value, int(r[f"reaching_{side}"] or 0), n).text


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
            header = ["setting", "metric", "verdict", "r", "median E(A) (seeds reached)",
                      "median E(B) (seeds reached)", "p", "p'", "p (Holm)", "p' (Holm)",
                      "verdict (Holm)"]
            table = []
            for s, name in zip(settings, names, strict=True):
                for metric in METRICS:
                    r = find_record(records, claim, s, metric, threshold)
                    if r is None:
                        continue
                    table.append([
                        name, metric, r["verdict"], _ratio(r), _episodes(r, "a"),
                        _episodes(r, "b"), _fmt(r["p_value"]),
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


# ---------------------------------------------------------------------------------------------
# Findings: the report's opening paragraph, from the records
# ---------------------------------------------------------------------------------------------
_FAILS = (CONTRADICTED, NOT_SUPPORTED)
_METRIC_WORDS = {PAPER_METRIC: ("the paper's metric", f"{PAPER_METRIC}: "),
                 OUR_METRIC: ("ours", f"{OUR_METRIC}: "), FINAL_QUALITY: ("final quality", "")}


def _status(verdicts: Sequence[str]) -> str:
    """What a claim's verdicts over the settings say, in a few words."""
    n, held = len(verdicts), sum(v == SUPPORTED for v in verdicts)
    failed = sum(v in _FAILS for v in verdicts)
    if held == n:
        return "holds"
    if failed == n:
        return "fails"
    if held and failed:
        return "holds in some settings and fails in others"
    if held:
        return "holds where the data decide"
    if failed:
        return "fails where the data decide"
    return "is undecided"


def _span(values: Sequence[float]) -> str:
    """``0.31`` or ``0.31 to 2.4`` (+inf as ∞)."""
    def one(v: float) -> str:
        return "∞" if math.isinf(v) else f"{v:.3g}"

    lo, hi = min(values), max(values)
    return one(lo) if lo == hi else f"{one(lo)} to {one(hi)}"


def _key_numbers(claim: str, rows: Sequence[Mapping[str, Any]]) -> str:
    """The numbers that decided a claim's verdicts over the settings, in words."""
    if claim in SPEED_CLAIMS:
        ratios = [float(r["ratio"]) if r["ratio"] is not None else math.inf for r in rows
                  if r["ratio"] is not None or (r["n_a"] and r["n_b"] and r["median_a"] is None
                                                and r["median_b"] is not None)]
        return f"r {_span(ratios)}" if ratios else ""
    if claim == "C4":
        d = [float(r["difference"]) for r in rows if r["difference"] is not None]
        return f"d {_span(d)}" if d else ""
    a = [float(r["median_a"]) for r in rows if r["median_a"] is not None]
    b = [float(r["median_b"]) for r in rows if r["median_b"] is not None]
    return (f"median q {_span(a)} ({algorithm_label(rows[0]['a'])}) against {_span(b)} "
            f"({algorithm_label(rows[0]['b'])})") if a and b else ""


def findings_text(records: Sequence[Mapping[str, Any]], *,
                  threshold: float = HEADLINE_THRESHOLD, alpha: float = 0.05) -> str:
    """The report's opening paragraph: what the verdicts found, claim by claim.

    Each claim of `CLAIMS`, under each headline metric (the speed claims under `PAPER_METRIC`
    and `OUR_METRIC` at ``threshold``, C3 and C4 under final quality): whether it holds
    (supported in every setting), fails (contradicted or not supported in every one), holds
    or fails where the data decide, both, or is undecided; the verdicts counted over the
    settings; and the numbers the rules compared (the speed claims' r, C3's median final
    qualities, C4's d), from lowest to highest over the settings. From ``records`` alone
    (`verdict_records`), so it changes with them.
    """
    settings = _settings(records)
    n = len(settings)
    if not n:
        return "**Findings.** No verdicts: the runs decide none of the paper's claims."
    sentences = []
    for claim, text in CLAIMS.items():
        metrics = [PAPER_METRIC, OUR_METRIC] if claim in SPEED_CLAIMS else [FINAL_QUALITY]
        clauses: list[tuple[str, str]] = []  # (status, "under ... (numbers)")
        for metric in metrics:
            rows = [r for s in settings
                    if (r := find_record(records, claim, s, metric,
                                         None if metric == FINAL_QUALITY else threshold))]
            if not rows:
                continue
            verdicts = [str(r["verdict"]) for r in rows]
            counts = ", ".join(f"{word} in {verdicts.count(word)}" for word in
                               (SUPPORTED, CONTRADICTED, NOT_SUPPORTED, INCONCLUSIVE,
                                NOT_APPLICABLE) if word in verdicts)
            numbers = _key_numbers(claim, rows)
            phrase, name = _METRIC_WORDS[metric]
            clauses.append((_status(verdicts), f"{phrase} ({name}{counts} of {len(rows)} "
                            "settings" + (f"; {numbers}" if numbers else "") + ")"))
        if not clauses:
            continue
        if len({status for status, _ in clauses}) == 1:  # fails under both: said once
            said = f"{clauses[0][0]} under " + " and ".join(c for _, c in clauses)
        else:
            said = " and ".join(f"{status} under {c}" for status, c in clauses)
        sentences.append(f"{claim}, {text.rstrip('.')}, {said}.")
    return (f"**Findings.** Over {n} settings, at θ = {threshold:g} and α = {alpha:g} (r: the "
            "claim's first learner's median episodes to θ over the second's; d: the "
            "difference of their mean final qualities): " + " ".join(sentences))
