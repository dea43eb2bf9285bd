"""The experiment report: Fig. 3 reproduced, per-setting tables, and a verdict on each claim.

`build_report` turns a `ReportData` (the runner's tables, see docs/outputs.md) into
``report.md`` and a self-contained ``report.html`` (figures embedded as base64 PNG), plus the
figures as PNG and SVG under ``figures/``; every file is written atomically
(`uavqirl.experiments.storage.store.atomic_write_text`, `uavqirl.reporting.style.save_figure`).

The report is assembled here from its parts, each in a module of its own:

- `uavqirl.reporting.numbers.data`: `ReportData` (what a report is made from) and its tables;
- `uavqirl.reporting.numbers.statistics`: the t- and Welch intervals and the Mann-Whitney U test;
- `uavqirl.reporting.numbers.summary`: a setting's table rows (`summarise`,
`episodes_to_threshold`);
- `uavqirl.reporting.numbers.convergence`: the four convergence figures of every run, from the
tables;
- `uavqirl.reporting.judgement.claims`: the paper's claims (`CLAIMS`), their rules and
`claim_verdicts`;
- `uavqirl.reporting.judgement.verdicts`: the verdicts as records (``verdicts.json``) and their
sections;
- `uavqirl.reporting.numbers.facts`: what the paper's MDP rewards (`paper_mdp_facts`);
- `uavqirl.reporting.document`: the document model and its Markdown and HTML renderings.

Their public names are importable from here too.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import platform
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from uavqirl.experiments.storage.store import atomic_write_text
from uavqirl.reporting.document import Document, to_html, to_markdown
from uavqirl.reporting.documents.costs import cost_section
from uavqirl.reporting.documents.results import overview_figures, setting_figures, tables_of_tuning
from uavqirl.reporting.documents.tunings import tuning_section
from uavqirl.reporting.documents.worlds import worlds_section
from uavqirl.reporting.judgement.claims import (
    CLAIMS,
    THRESHOLDS,
    Verdict,
    claim_rules,
    claim_verdicts,
    verdicts_of,
)
from uavqirl.reporting.judgement.verdicts import (
    findings_text,
    threshold_sweep_section,
    verdict_records,
    verdicts_section,
    write_verdicts,
)
from uavqirl.reporting.numbers.data import (
    QirlPolicy,
    ReportData,
    ReportTables,
    report_tables,
    scenario_of,
    settings_of,
)
from uavqirl.reporting.numbers.facts import paper_mdp_facts
from uavqirl.reporting.numbers.frames import as_trajectory, parse_json, tunings
from uavqirl.reporting.numbers.statistics import (
    MannWhitney,
    mann_whitney_u,
    t_interval,
    welch_interval,
)
from uavqirl.reporting.numbers.summary import (
    AlgorithmSummary,
    budget_text,
    episodes_to_threshold,
    summarise,
    summarise_tables,
)
from uavqirl.reporting.style import algorithm_label, ordered_algorithms, save_figure

__all__ = [
    "CLAIMS",
    "AlgorithmSummary",
    "MannWhitney",
    "QirlPolicy",
    "ReportData",
    "ReportPaths",
    "Verdict",
    "build_report",
    "claim_rules",
    "claim_verdicts",
    "episodes_to_threshold",
    "mann_whitney_u",
    "paper_mdp_facts",
    "summarise",
    "t_interval",
    "table_header",
    "welch_interval",
]


@dataclass(frozen=True)
class ReportPaths:
    """The files `build_report` wrote."""

    markdown: Path
    html: Path
    figures: tuple[Path, ...]
    verdicts: Path | None = None


def _g(v: float, digits: int = 4) -> str:
    if v is None or math.isnan(v):
        return "—"
    return f"{v:.{digits}g}"


def _row(s: AlgorithmSummary) -> list[str]:
    mean, half = s.final_return_ci
    final = f"{_g(mean)} ± {_g(half)}" if not math.isnan(half) else f"{_g(mean)} (n = 1)"
    qm, qlo, qhi = s.quality_stats
    esutr = s.esutr_median
    pct = esutr / s.esutr_optimum * 100 if s.esutr_optimum else math.nan
    rates = "; ".join(_g(v) for v in s.user_rates_mean) or "—"
    return [
        algorithm_label(s.algorithm),
        str(s.n),
        s.episodes_median.text,
        final,
        f"{qm:.3f} [{qlo:.3f}, {qhi:.3f}]",
        f"{_g(esutr)} ({s.esutr_defined}/{s.n})",
        "—" if math.isnan(pct) else f"{pct:.1f}",
        f"{s.arrived}/{s.n}",
        _g(float(np.mean(s.data_bits))),
        rates,
        _g(float(np.mean(s.wall_s))),
    ]


def table_header(threshold: float = 0.9, confidence: float = 0.95) -> list[str]:
    """The columns of a setting's table (docs/outputs.md defines each)."""
    return [
        "algorithm", "seeds", f"episodes to q ≥ {threshold:g} (median; seeds reached)",
        f"final return (mean ± {confidence:.0%} CI)",
        "quality (median [min, max])", "greedy ESUTR (bit/s, median; seeds defined)",
        "ESUTR / optimum (%)", "arrives (seeds)", "data (bit, mean)",
        "user mean rates (bit/s, mean)", "wall time (s, mean)",
    ]


def _definitions(threshold: float, confidence: float, smoothing: int) -> list[str]:
    return [
        "**return**: the sum of a trajectory's rewards in physical units: the rates R(s') in "
        "bit/s of the cells moved into, the arrival bonus (destination_factor × max R) instead "
        "of the destination's rate, the boundary reward for a rebound. Its unit is bit/s "
        "summed over steps (× T s gives bits).",
        "**greedy rollout**: the learner's most probable (QiRL) or highest-valued (Q-learning) "
        "action in every state, ties to the lowest action, from the start until arrival, "
        "failure (`arrive`) or floor(E/T) steps. **final return**: the greedy rollout's "
        "return after training.",
        "**ESUTR** (problem (3)): (1/F) Σ_{f=1..F} R(L_f) over a trajectory that reaches the "
        "destination with no rebound in F ≤ floor(E/T) steps (the destination's rate counted, "
        "not the bonus); undefined otherwise. **ESUTR / optimum**: the median greedy ESUTR "
        "over the seeds where it is defined, divided by the exact ESUTR optimum.",
        "**quality** q ∈ [0, 1]: under `paper`, greedy return / exact optimum return; under "
        "`arrive`, greedy ESUTR / ESUTR optimum (0 where the rollout does not arrive or "
        "rebounds). Measured at checkpoints during training and after it (final quality).",
        f"**episodes to threshold** (θ = {threshold:g} in the tables and the headline, the "
        "same for every learner), four metrics: `greedy`, the first checkpoint episode at "
        "which q ≥ θ; `greedy-sustained`, the first checkpoint from which q stays ≥ θ at every "
        "later checkpoint, the last included; `behaviour`, the first episode e ≥ 20 at which "
        "the mean behaviour return of episodes e−19..e is ≥ θ × R* (R* the exact optimum "
        "return of the setting); `behaviour-sustained`, the first such e from which that "
        "moving mean stays ≥ θ × R* to the last episode. A seed that never reaches θ counts "
        "as +∞ in every median and rank test; a median over seeds (of an even count, the "
        "mean of the middle two) is shown with the seeds that reached θ, `never` where it "
        "is +∞. A metric's "
        "**floor** is the earliest episode it can give: the first checkpoint (greedy pair), "
        "episode 20 (behaviour pair).",
        f"**{confidence:.0%} CI**: the t-interval mean ± t_{{(1+c)/2, n−1}} s/√n over seeds "
        "(s the sample standard deviation, n the seeds); a difference of means uses Welch's "
        "interval (Welch-Satterthwaite degrees of freedom).",
        "**Mann-Whitney U** (one-sided): U of the first sample from midranks of the pooled "
        "seeds; normal approximation with tie correction and a continuity correction of 1/2. "
        "p tests the claim's direction, p' the opposite one.",
        "**Holm**: step-down adjusted p values, one family per metric and threshold (every "
        "claim and setting tested under it; the claim's direction and the opposite each a "
        "family); a row decided by a guard before any test, and C4 (an interval, not a test), "
        "are in no family. 'verdict (Holm)' is the rule decided on the adjusted values.",
        "**verdicts**: supported; contradicted (significantly the opposite); not supported "
        "(the estimate misses the claim, not significantly the opposite); inconclusive (the "
        "data cannot decide under the rule); not applicable (C3, C4 where fewer than half the "
        "seeds of a compared learner arrive).",
        "**arrives**: seeds whose greedy rollout reaches the destination.",
        "**data**: Σ over the greedy trajectory's steps of the sum rate × T, in bits. **user "
        "mean rates**: each ground user's rate (bit/s) averaged over the greedy trajectory's "
        "steps, then over seeds, users in scenario order.",
        "**wall time**: seconds spent learning (compilation excluded), mean over seeds.",
        f"**Fig. 3(a) curves**: per seed, the trailing moving average of the last {smoothing} "
        "episode returns (fewer at the start); per episode, the mean over seeds and its "
        f"{confidence:.0%} t-interval as a band, all divided by the setting's exact optimum "
        "return (1 is the optimum). Returns there are the behaviour policy's (exploration "
        "included). Under `paper`, the dash-dotted line is the return of the best two-cell "
        "loop over the same optimum: the loop a cell-only policy finds, not a proven best.",
        f"**greedy quality curves**: per checkpoint, the mean of q over the seeds and its "
        f"{confidence:.0%} t-interval band, drawn clipped to [0, 1] (q's range; the interval "
        "may reach past it); the dotted line is θ.",
    ]


def build_report(data: ReportData, out_dir: str | Path, *, threshold: float = 0.9,
                 alpha: float = 0.05, confidence: float = 0.95, smoothing: int = 20,
                 thresholds: Sequence[float] = THRESHOLDS) -> ReportPaths:
    """Write ``report.md``, ``report.html``, ``verdicts.json`` and ``figures/*`` under ``out_dir``.

    ``threshold``: the quality every learner's episodes to threshold use in the tables and the
    headline verdicts (default 0.9); ``thresholds``: those of the threshold sweep (the
    headline's added); ``alpha``: the significance level of the verdicts' tests;
    ``confidence``: of the intervals; ``smoothing``: Fig. 3(a)'s moving-average window
    (episodes). The report's verdicts are rendered from the records ``verdicts.json`` holds.
    Every file is written atomically. Returns the paths.
    """
    out = Path(out_dir)
    t = report_tables(data)
    settings = settings_of(t)
    if not settings:
        raise ValueError("runs: no rows: nothing to report")
    figures: list[Path] = []

    def figure(fig: Any, name: str) -> tuple[str, bytes]:
        png, svg = save_figure(fig, out / "figures" / name)
        figures.extend([png, svg])
        return f"figures/{png.name}", png.read_bytes()

    thresholds = sorted({*map(float, thresholds), float(threshold)})
    records = verdict_records(verdicts_of(t, thresholds, alpha, confidence))
    doc = Document()
    title = "uavqirl report: the paper's Fig. 3 and its claims"
    doc.h(1, title)
    doc.p(findings_text(records, threshold=threshold, alpha=alpha))
    n_runs = len(t.runs)
    algorithms = ordered_algorithms(t.runs["algorithm"].unique())
    doc.p(f"{n_runs} runs: {len(algorithms)} algorithms ("
          + ", ".join(f"`{a}`" for a in algorithms) + f"), {len(settings)} settings "
          "(scenario × formulation), "
          f"{t.runs.groupby(['algorithm', 'scenario', 'formulation'])['seed'].nunique().max()} "
          f"seeds at most per algorithm and setting. {budget_text(t)} Convergence is measured "
          "four ways (greedy, "
          "greedy-sustained, behaviour, behaviour-sustained), each by the episodes until it "
          f"reaches θ = {threshold:g} (the same threshold for every learner; other thresholds "
          "in the threshold sweep); Definitions are at the end. The verdicts are also in "
          "`verdicts.json`.")
    if data.meta.get("suite_note"):
        doc.p(str(data.meta["suite_note"]))

    verdicts_section(doc, records, alpha=alpha, rules=claim_rules(threshold, alpha, confidence),
                     threshold=threshold)
    threshold_sweep_section(doc, records, thresholds)
    tuning_section(doc, t, records, threshold, data.meta.get("hyperparameter_sets"))
    worlds_section(doc, data, t, records, threshold)
    cost_section(doc, data, t, threshold)

    doc.h(2, "Results")
    for block in overview_figures(data, t, threshold=threshold, confidence=confidence,
                                  smoothing=smoothing):
        doc.h(3, block.heading)
        rel, png = figure(block.figure, block.name)
        doc.figure(rel, png, block.caption)
    for scenario_name, formulation in settings:
        mine = t.runs[(t.runs["scenario"] == scenario_name)
                      & (t.runs["formulation"] == formulation)]
        several = len(tunings(t.runs)) > 1
        for tuning in tunings(mine):
            doc.h(3, f"{scenario_name} · {formulation}" + (f" · {tuning}" if several else ""))
            summaries = summarise_tables(tables_of_tuning(t, tuning), scenario_name,
                                         formulation, threshold, confidence)
            doc.table(table_header(threshold, confidence), [_row(s) for s in summaries])
            opt = t.optima[(t.optima["scenario"] == scenario_name)
                           & (t.optima["formulation"] == formulation)]
            if opt.empty:
                doc.p("No optimum for this setting in the optima table.")
                continue
            o = opt.iloc[0]
            doc.p(f"Exact optimum return {_g(float(o['optimum_return']))} "
                  f"({len(as_trajectory(o['optimum_return_trajectory'])) - 1} steps); ESUTR "
                  f"optimum {_g(float(o['esutr_optimum']))} bit/s "
                  f"({len(as_trajectory(o['esutr_trajectory'])) - 1} steps); best shortest "
                  f"path ESUTR {_g(float(o['shortest_path_esutr']))} bit/s.")
            for block in setting_figures(data, t, scenario_name, formulation, tuning):
                rel, png = figure(block.figure, block.name)
                doc.figure(rel, png, block.caption)

    _mdp_section(doc, data, t, settings)
    doc.h(2, "Definitions")
    doc.ul(_definitions(threshold, confidence, smoothing))
    provenance_section(doc, data, t)
    return write_report_files(out, doc, title, records, figures)


def write_report_files(out: Path, doc: Document, title: str,
                       records: Sequence[Mapping[str, Any]], figures: Sequence[Path]
                       ) -> ReportPaths:
    """Write a report's ``report.md``, ``report.html`` and ``verdicts.json``, atomically."""
    verdicts = write_verdicts(out, records)
    atomic_write_text(out / "report.md", to_markdown(doc))
    atomic_write_text(out / "report.html", to_html(doc, title))
    return ReportPaths(out / "report.md", out / "report.html", tuple(figures), verdicts)


def _mdp_section(doc: Document, data: ReportData, t: ReportTables,
                 settings: Sequence[tuple[str, str]]) -> None:
    doc.h(2, "What the paper's MDP rewards")
    doc.p("With γ = 1 and a positive rate in every cell, the return grows with every step "
          "flown, and the arrival bonus (10 × max R in the paper) is worth only ten steps over "
          "the best cell. So under `paper` the return-maximising behaviour is to loiter near "
          "the best cells for nearly all floor(E/T) steps and to arrive at the very end, and "
          "only a policy that knows the time can do that. A policy of the learners' form "
          "(a function of the cell) is deterministic in a deterministic MDP: it either arrives "
          "visiting each cell at most once, or enters a loop and never arrives. The numbers:")
    for scenario_name in sorted({s for s, _ in settings}):
        scenario = scenario_of(data, scenario_name)
        opt = t.optima[(t.optima["scenario"] == scenario_name)
                       & (t.optima["formulation"] == "paper")]
        items = []
        if not opt.empty:
            o = opt.iloc[0]
            v = float(o["optimum_return"])
            steps = len(as_trajectory(o["optimum_return_trajectory"])) - 1
            facts = paper_mdp_facts(scenario, v, float(o["shortest_path_esutr"]))
            items += [
                f"exact optimum return {_g(v)}: {steps} steps of floor(E/T) = "
                f"{scenario.max_steps}"
                + (", arriving at the last allowed step" if steps == scenario.max_steps
                   else ""),
                f"flying straight home (best shortest path, {int(facts['shortest_steps'])} "
                f"steps): {_g(facts['home_return'])}, {facts['home_fraction']:.1%} of the "
                "optimum",
                f"any flight that visits each cell at most once (every cell-only policy that "
                f"arrives): at most {_g(facts['once_bound'])}, "
                f"{facts['once_fraction']:.1%} of the optimum",
                f"a cell-only policy that shuttles between two adjacent good cells: "
                f"{_g(facts['loiter_return'])}, {facts['loiter_fraction']:.1%} of the "
                f"optimum, {'arriving' if facts['loiter_arrives'] else 'never arriving'}",
            ]
            esutr_steps = len(as_trajectory(o["esutr_trajectory"])) - 1
            if esutr_steps > facts["shortest_steps"]:
                items.append(
                    f"problem (3) itself, with F free up to floor(E/T), rewards loitering too: "
                    f"its optimum ({_g(float(o['esutr_optimum']))} bit/s) flies {esutr_steps} "
                    f"steps, against {int(facts['shortest_steps'])} for the shortest flight "
                    f"({float(o['shortest_path_esutr']) / float(o['esutr_optimum']):.1%} of "
                    "the optimum ESUTR)")
        for formulation in ("paper", "arrive"):
            runs = t.runs[(t.runs["scenario"] == scenario_name)
                          & (t.runs["formulation"] == formulation)]
            if runs.empty:
                continue
            parts = []
            for algorithm in ordered_algorithms(runs["algorithm"].unique()):
                r = runs[runs["algorithm"] == algorithm]
                parts.append(f"{algorithm_label(algorithm)} {int(r['reached'].sum())}/{len(r)}"
                             f" (median q {float(r['quality'].median()):.2f})")
            items.append(f"greedy rollouts that arrive under `{formulation}`: "
                         + ", ".join(parts))
        arrive = t.optima[(t.optima["scenario"] == scenario_name)
                          & (t.optima["formulation"] == "arrive")]
        if not arrive.empty:
            a = arrive.iloc[0]
            items.append(
                f"under `arrive`: optimum return {_g(float(a['optimum_return']))}; ESUTR "
                f"optimum {_g(float(a['esutr_optimum']))} bit/s; the best shortest path's "
                f"ESUTR is {float(a['shortest_path_esutr']) / float(a['esutr_optimum']):.1%} "
                "of it")
        doc.h(3, scenario_name)
        doc.ul(items)
    doc.p("So under `paper` a cell-only learner is rewarded for never arriving, and a quality "
          "measured against the return optimum can be high for a greedy rollout that never "
          "reaches the destination: the paper's objective, the ESUTR of a flight that does "
          "arrive, is then undefined. Under `arrive` the state is (cell, homebound) with "
          "homebound = (steps left − fewest steps to the destination ≤ 1), and a move after "
          "which the destination is out of reach ends the episode without the bonus: a policy "
          "of the learners' form can loiter while outbound and fly home when the flag rises, "
          "so the best policy the learners can represent arrives, and quality there is the "
          "greedy ESUTR over the ESUTR optimum (0 for a rollout that does not arrive).")


def provenance_section(doc: Document, data: ReportData, t: ReportTables) -> None:
    """The section "Provenance": the results' metadata, hyperparameters, the writer."""
    from uavqirl import __version__

    doc.h(2, "Provenance")
    meta = dict(data.meta)
    first = ["package_version", "date", "machine", "seeds", "episodes", "hyperparameters"]
    keys = [k for k in first if k in meta] + sorted(k for k in meta if k not in first)
    rows = []
    for key in keys:
        value = meta[key]
        if key == "scenario_files" and isinstance(value, Mapping):
            # a file's text is in meta.json and in the folder, not in the report
            rows.append([key, "; ".join(
                f"{name}: {v.get('file', '?')} (from {v.get('source', '?')}, sha256 "
                f"{str(v.get('sha256', '?'))[:12]}…)" if isinstance(v, Mapping) else
                f"{name}: {v}" for name, v in value.items())])
            continue
        rows.append([key, value if isinstance(value, str) else
                     json.dumps(value, sort_keys=True, default=str)])
    if rows:
        doc.p("From the results' metadata:")
        doc.table(["key", "value"], rows)
    else:
        doc.p("The results carry no metadata.")
    hp_rows = []
    for algorithm in ordered_algorithms(t.runs["algorithm"].unique()):
        values = t.runs.loc[t.runs["algorithm"] == algorithm, "hyperparameters"] \
            if "hyperparameters" in t.runs.columns else pd.Series(dtype=object)
        distinct = sorted({json.dumps(parse_json(v), sort_keys=True) for v in values
                           if v is not None})
        budget = sorted({int(e) for e in t.runs.loc[t.runs["algorithm"] == algorithm,
                                                    "episodes"]})
        hp_rows.append([algorithm, ", ".join(map(str, budget)), " / ".join(distinct) or "—"])
    doc.p("Episodes and hyperparameters per algorithm, from the runs table:")
    doc.table(["algorithm", "episodes", "hyperparameters"], hp_rows)
    now = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    doc.p(f"Report written by uavqirl {__version__} on {now}, Python "
          f"{platform.python_version()}, {platform.platform(terse=True)}.")
