"""The robustness study's report: ``robustness.md``, ``robustness.html`` and the heat-maps.

`write_report` renders an `uavqirl.studies.robustness_analysis.analyse` result: the verdicts
and the rule, sensitivity per learner and formulation, the heat-maps
(`uavqirl.reporting.figures.sensitivity`), the discount and annealing-length table, the behaviour
verdicts at both annealing lengths, the Grover form beside QiRL, and every heat-map setting's
numbers.
"""

from __future__ import annotations

import io
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from uavqirl.model.objectives import BEHAVIOUR_WINDOW
from uavqirl.reporting.figures.sensitivity import HeatMap, sensitivity_heatmaps, tick_label
from uavqirl.studies.robustness import (
    ANNEAL,
    BOOTSTRAP_RESAMPLES,
    GAMMAS,
    GROVER,
    LAYOUT_BASE,
    LEARNING_RATE,
    MIN_LAYOUTS,
    PLATEAU_MIN_SHARE,
    PLATEAU_TOLERANCE,
    SPREAD_FACTOR,
    centre,
)

__all__ = ["heatmaps", "write_report"]


def heatmaps(analysis: Mapping[str, Any]) -> list[HeatMap]:
    """The heat-map of every learner of the rule and formulation in ``analysis``."""
    out = []
    for form, algs in analysis["table"].items():
        for alg, entry in algs.items():
            g = entry["grid"]
            if g is None or alg == GROVER:
                continue
            out.append(HeatMap(
                algorithm=alg, formulation=form, row_name=g["explore"],
                row_values=tuple(g["explore_values"]), column_name=LEARNING_RATE,
                column_values=tuple(g["alpha_values"]),
                values=tuple(tuple(row) for row in g["medians"]),
                default=None if g["default"] is None else tuple(g["default"])))
    return out


def _num(v: float | None, digits: int = 3) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    if math.isinf(v):
        return "∞" if v > 0 else "-∞"
    return f"{v:.{digits}f}"


def _episodes(v: float | None) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    return "never" if math.isinf(v) else f"{v:.0f}"


def _p(v: float | None) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    return f"{v:.2g}" if v >= 1e-4 else f"{v:.1e}"


def _rule_items() -> list[str]:
    return [
        f"**supported** where, against every baseline, d_s > 0 and d_w > 0 with both lower "
        f"95 % bounds above 0, and QiRL's plateau covers at least {PLATEAU_MIN_SHARE:.0%} of "
        "its grid",
        "else **contradicted** where, against some baseline, d_s < 0 and d_w < 0 with both "
        "upper 95 % bounds below 0 (QiRL significantly the more sensitive by both measures)",
        "else **not supported** where, against some baseline, d_s <= 0 or d_w <= 0, or "
        f"QiRL's plateau covers less than {PLATEAU_MIN_SHARE:.0%} of its grid",
        "else **inconclusive** (the measures favour QiRL, but not beyond the resampling "
        "noise), and wherever a learner of the rule is missing, a grid has fewer than two "
        f"settings, or there are fewer than {MIN_LAYOUTS} layouts"]


def write_report(analysis: Mapping[str, Any], out: Path,
                 definition: Mapping[str, Any] | None = None) -> tuple[Path, Path]:
    """Write ``robustness.md``, a self-contained ``robustness.html`` and the figure in ``out``.

    The figure is ``robustness.png`` and ``.svg``; returns the two reports' paths.
    ``definition`` (the study's sweep mapping) adds its episodes and grids to the report.
    """
    from uavqirl.experiments.storage.store import atomic_write_text
    from uavqirl.reporting.document import Document, to_html, to_markdown
    from uavqirl.reporting.style import save_figure

    maps = heatmaps(analysis)
    png = b""
    if maps:
        fig = sensitivity_heatmaps(maps)
        save_figure(fig, out / "robustness")
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=150)
        png = buf.getvalue()
    table = analysis["table"]
    doc = Document()
    doc.h(1, "Robustness study: does QiRL need no tuned exploration parameter?")
    doc.p("The claim (paper, Remark 3 and Section V): QiRL balances exploration and "
          "exploitation by itself, \"in which no tuned exploration parameter is necessary\", "
          "while ε-greedy and Boltzmann Q-learning depend on theirs. The test: each learner's "
          "exploration parameter (QiRL k, ε-greedy epsilon_final, Boltzmann tau_initial) and "
          f"its learning rate alpha on grids of equal spread, a factor {SPREAD_FACTOR:g} either "
          "side of its default (log-spaced on (0, ∞), logit-spaced on (0, 1)), on "
          f"{analysis['layouts']} random layouts (one seed each), under both formulations "
          f"({analysis['runs']} runs).")
    doc.h(2, "Verdicts")
    doc.table(["formulation", "verdict", "why (the numbers the rule compared)"],
              [[f"`{form}`", v["verdict"], v["reason"]]
               for form, v in analysis["verdicts"].items()])
    doc.h(2, "The rule")
    doc.p("Quality is the final greedy rollout's: under `paper` its return / the exact "
          "optimum return; under `arrive` its ESUTR / the ESUTR optimum (0 where it does not "
          "arrive, or rebounds). Over a learner's heat-map grid (exploration x alpha), each "
          "setting gets its median quality over the layouts; the **spread** is the best "
          "setting's median minus the worst's, the **plateau** the share of settings within "
          f"{PLATEAU_TOLERANCE:g} of the best. With d_s = spread(baseline) - spread(QiRL) "
          "and d_w = plateau(QiRL) - plateau(baseline) (positive: QiRL the less sensitive), "
          f"and their one-sided 95 % bounds from {BOOTSTRAP_RESAMPLES} paired bootstrap "
          "resamples of the layouts (the same layouts drawn for every learner and setting):")
    doc.ul(_rule_items())
    doc.h(2, "Sensitivity per learner")
    rows = []
    for form, algs in table.items():
        for alg, entry in algs.items():
            g = entry["grid"]
            if g is None or alg == GROVER:
                continue
            d = g["default"]
            default = "-" if d is None else _num(g["medians"][d[0]][d[1]])
            rows.append([f"`{form}`", alg, str(g["settings"]), _num(g["best"]),
                         _num(g["worst"]), f"**{_num(g['spread'])}**",
                         f"**{_num(g['plateau'], 2)}**", default, _num(g["axis_spread"]),
                         _num(g["axis_plateau"], 2)])
    doc.table(["formulation", "learner", "settings", "best median", "worst median", "spread",
               "plateau", "default's median", "spread at default alpha",
               "plateau at default alpha"], rows)
    doc.p("The last two columns vary the exploration parameter alone, at the default alpha "
          "(the heat-map's middle column): not part of the rule.")
    if png:
        doc.figure("robustness.png", png,
                   "Median quality over the layouts per setting: exploration parameter (rows) "
                   "by learning rate alpha (columns), one panel per learner and formulation, "
                   "one colour scale; the outlined cell is the learner's default.")
    _gamma_anneal(doc, table, int(analysis["episodes"]))
    _speed(doc, analysis)
    _grover(doc, analysis)
    doc.h(2, "Per setting")
    for form, algs in table.items():
        doc.h(3, f"Formulation `{form}`")
        body = []
        for alg, entry in algs.items():
            if entry["grid"] is None:
                continue
            for label, s in entry["grid"]["cells"].items():
                body.append([alg, label, *_stat_cells(s)])
        doc.table(["learner", "setting", *_STAT_HEADER], body)
    _data(doc, analysis, definition)
    out.mkdir(parents=True, exist_ok=True)
    md_path, html_path = out / "robustness.md", out / "robustness.html"
    atomic_write_text(md_path, to_markdown(doc))
    atomic_write_text(html_path, to_html(doc, "Robustness study"))
    return md_path, html_path


_STAT_HEADER = ["runs", "quality median [IQR]", "greedy arrives",
                "behaviour episodes: median (reached)",
                "behaviour-sustained: median (reached)"]


def _stat_cells(s: Mapping[str, Any]) -> list[str]:
    return [str(s["runs"]), f"{_num(s['median'])} [{_num(s['q25'])}, {_num(s['q75'])}]",
            f"{s['arrive_share'] * 100:.0f} %",
            f"{_episodes(s['behaviour_episodes'])} ({s['behaviour_episodes_reached']})",
            f"{_episodes(s['behaviour_sustained_episodes'])} "
            f"({s['behaviour_sustained_episodes_reached']})"]


def _gamma_anneal(doc: Any, table: Mapping[str, Any], episodes: int) -> None:
    doc.h(2, "Discount factor and annealing length")
    doc.p("Each learner at its defaults but one: gamma in 0.95, 0.99, 1; for the baselines "
          "also annealed over half of the run (the rest anneal over the whole run). "
          "Behaviour episodes: the first episode at which the mean return of the last "
          f"{BEHAVIOUR_WINDOW} episodes reaches the threshold x the exact optimum return "
          "(median over the layouts; never: more than half never reach it). First the median "
          "quality alone (the learner's default marked *), then every number.")
    compact = []
    for form, algs in table.items():
        for alg, entry in algs.items():
            if alg == GROVER:
                continue
            default = centre(alg, episodes)
            cells = []
            for g in GAMMAS:
                row = next((r for r in entry["gamma"] if r["gamma"] == g), None)
                mark = "*" if default["gamma"] == g else ""
                cells.append("-" if row is None else f"{_num(row['median'])}{mark}")
            half = next((r for r in entry["anneal"] if r[ANNEAL] == episodes // 2), None)
            cells.append("-" if half is None else _num(half["median"]))
            compact.append([f"`{form}`", alg, *cells])
    doc.table(["formulation", "learner", *(f"gamma = {g:g}" for g in GAMMAS),
               "annealed over half the run"], compact)
    body = []
    for form, algs in table.items():
        for alg, entry in algs.items():
            if alg == GROVER:
                continue
            for row in entry["gamma"]:
                body.append([f"`{form}`", alg, f"gamma = {row['gamma']:g}", *_stat_cells(row)])
            for row in entry["anneal"]:
                body.append([f"`{form}`", alg, f"{ANNEAL} = {row[ANNEAL]}",
                             *_stat_cells(row)])
    doc.table(["formulation", "learner", "setting", *_STAT_HEADER], body)


def _speed(doc: Any, analysis: Mapping[str, Any]) -> None:
    doc.h(2, "Behaviour verdicts at two annealing lengths")
    doc.p("QiRL at its defaults against each baseline at its defaults, the baseline's "
          "exploration annealed over the whole run or over half of it, on the behaviour "
          "metrics (the layouts as replicates), by the speed rule: C1 (QiRL much faster "
          "than ε-greedy: median ratio r <= 0.5), C2 (QiRL faster than Boltzmann: r < 1); "
          "E = episodes to the threshold, +∞ where never reached; one-sided Mann-Whitney U "
          f"tests; the floor of the behaviour metrics is episode {BEHAVIOUR_WINDOW}. Holm: "
          "step-down adjusted p-values, one family per metric (every formulation, baseline "
          "and annealing length); 'holds under Holm': whether a supported (contradicted) "
          "verdict keeps its adjusted p (p slower) below 0.05.")
    body = []
    for form, rows in analysis["speed"].items():
        for row in rows:
            t = row["test"]
            body.append([f"`{form}`", row["claim"], row["baseline"],
                         f"{row[ANNEAL]} episodes", row["metric"], t.verdict, _num(t.ratio),
                         _p(t.p_value), _p(t.p_value_opposite),
                         f"{_p(row.get('p_holm'))} / {_p(row.get('p_opposite_holm'))}",
                         {True: "yes", False: "no", None: "-"}[row.get("holds_holm")],
                         f"{_episodes(t.median_a)} / {_episodes(t.median_b)}",
                         f"{t.reaching_a}/{t.n_a} / {t.reaching_b}/{t.n_b}"])
    doc.table(["formulation", "claim", "baseline", "annealed over", "metric", "verdict", "r",
               "p (QiRL faster)", "p (QiRL slower)", "Holm: p / p (slower)",
               "holds under Holm", "median E: QiRL / baseline",
               "reaching: QiRL / baseline"], body)


def _grover(doc: Any, analysis: Mapping[str, Any]) -> None:
    if not any(analysis["grover"].values()):
        return
    doc.h(2, "The Grover form")
    doc.p("`qirl-grover` shares QiRL's specs and, given the same seed, runs identically until "
          "an update is clipped (a target one Grover operator cannot reach), so it runs only "
          "along QiRL's exploration axis at the default alpha, to show where the two forms "
          "part. Not part of the rule.")
    body = []
    for form, rows in analysis["grover"].items():
        for row in rows:
            body.append([f"`{form}`", f"k = {tick_label(row['k'])}", _num(row["grover_median"]),
                         _num(row["qirl_median"]), f"{row['differ']} of {row['layouts']}",
                         _num(row["max_difference"])])
    doc.table(["formulation", "setting", "median quality: Grover form", "QiRL",
               "layouts where the two differ", "largest difference"], body)


def _data(doc: Any, analysis: Mapping[str, Any], definition: Mapping[str, Any] | None
          ) -> None:
    doc.h(2, "Data")
    items = [f"{analysis['runs']} runs on {analysis['layouts']} random layouts",
             "`uavqirl results DIR --json` lists them; each run's record holds its curves and "
             "checkpoints"]
    if definition is not None:
        sw = definition["sweep"]
        lay = sw["scenarios"][0]
        items += [f"layouts: {lay['random']} of {lay['users']} users, seed {lay['seed']}, "
                  f"on {lay.get('base', LAYOUT_BASE)} (docs/sweep.md, random layouts)",
                  f"{sw['episodes']} episodes per run, one seed per layout; quality measured "
                  f"every {sw['checkpoint_every']} episodes; threshold {sw['threshold']:g}"]
        items += [f"`{a['name']}` grid: " + ", ".join(
            f"{k} = " + ", ".join(tick_label(x) if isinstance(x, float) else str(x)
                                  for x in (v if isinstance(v, list) else [v]))
            for k, v in a["grid"].items()) for a in sw["algorithm"]]
    doc.ul(items)
