"""The report of a reproduction whose scenarios are teams of UAVs (``reproduce --suite multi``).

`build_team_report` writes ``report.md``, ``report.html``, ``verdicts.json`` and
``figures/*`` as `uavqirl.reporting.documents.report.build_report` does, from the same tables
(docs/outputs.md; a team run's own columns described in `uavqirl.experiments.team_runs`):

- the claims' verdicts, by the same rules (`uavqirl.reporting.judgement.claims`), with the team's
  learners in the claims' places: the convergence figures and the final quality are the team's
  (greedy team return over the exact team optimum, 0 where a greedy UAV fails, in both
  formulations; behaviour figures from the learning episodes' team returns);
- the exact team optima beside what one UAV alone (UAV 0) can earn;
- per setting, each learner's final team quality, how often every UAV arrives and how often a
  UAV fails, and its episodes to the threshold; the greedy quality curves;
- the team's flights: the optimum's and, per learner, the run of median final quality, every
  UAV in its colour and each user in the colour of the UAV that served it most
  (`uavqirl.reporting.figures.team_figures`).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from uavqirl.experiments.team_runs import split_trajectory
from uavqirl.model.scenarios.scenario import Scenario
from uavqirl.reporting.document import Document
from uavqirl.reporting.documents.report import ReportPaths, provenance_section, write_report_files
from uavqirl.reporting.figures.curves import fig_greedy_quality
from uavqirl.reporting.figures.maps import representative_run
from uavqirl.reporting.figures.team_figures import team_trajectories_figure
from uavqirl.reporting.judgement.claims import THRESHOLDS, claim_rules, verdicts_of
from uavqirl.reporting.judgement.verdicts import (
    threshold_sweep_section,
    verdict_records,
    verdicts_section,
)
from uavqirl.reporting.numbers.data import ReportData, report_tables, scenario_of, settings_of
from uavqirl.reporting.numbers.frames import parse_json
from uavqirl.reporting.style import algorithm_label, ordered_algorithms, save_figure

__all__ = ["build_team_report"]


def _flat(scenario: Scenario, paths: list[list[list[int]]]) -> list[list[int]]:
    """Cells [ix, iy] as flat cells (`Scenario.flat`: what the team figure takes)."""
    return [[scenario.flat((int(c[0]), int(c[1]))) for c in p] for p in paths]


def _serving(text: Any, users: int) -> np.ndarray:
    """A JSON ``serving`` column as a (steps, K) array."""
    return np.asarray(parse_json(text), dtype=np.int64).reshape(-1, users)


def _g(v: float) -> str:
    return "—" if v is None or not np.isfinite(v) else f"{v:.4g}"


def _median_iqr(values: pd.Series) -> str:
    v = pd.to_numeric(values, errors="coerce").dropna().to_numpy(dtype=float)
    if v.size == 0:
        return "—"
    q1, med, q3 = np.percentile(v, [25, 50, 75])
    return f"{med:.3f} [{q1:.3f}, {q3:.3f}]"


def _episodes(values: pd.Series, total: int) -> str:
    v = pd.to_numeric(values, errors="coerce")
    reached = v.dropna()
    if reached.empty:
        return f"never (0/{total})"
    median = float(np.median(np.where(v.isna(), np.inf, v)))
    med = "never" if not np.isfinite(median) else f"{median:.0f}"
    return f"{med} ({len(reached)}/{total})"


def _one_uav_optimum(data: ReportData, name: str, formulation: str) -> float:
    """What UAV 0 alone earns at best (its one-UAV optimum return), for comparison."""
    from uavqirl.model.planners.planning import plan

    scenario = scenario_of(data, name)
    return float(plan(scenario.uav_scenario(0), "return", formulation).value)


def build_team_report(data: ReportData, out_dir: str | Path, *, threshold: float = 0.9,
                      alpha: float = 0.05, confidence: float = 0.95,
                      thresholds: Sequence[float] = THRESHOLDS) -> ReportPaths:
    """Write the team report under ``out_dir`` (module docstring); returns its paths.

    ``threshold``, ``thresholds``, ``alpha`` and ``confidence`` as for
    `uavqirl.reporting.documents.report.build_report`. Every file is written atomically.
    """
    out = Path(out_dir)
    t = report_tables(data)
    settings = settings_of(t)
    if not settings:
        raise ValueError("runs: no rows: nothing to report")
    figures: list[Path] = []

    def figure(fig: Any, name: str, caption: str) -> None:
        png, svg = save_figure(fig, out / "figures" / name)
        figures.extend([png, svg])
        doc.figure(f"figures/{png.name}", png.read_bytes(), caption)

    doc = Document()
    title = "uavqirl report: teams of UAVs and the paper's claims"
    doc.h(1, title)
    algorithms = ordered_algorithms(t.runs["algorithm"].unique())
    seeds = t.runs.groupby(["algorithm", "scenario", "formulation"])["seed"].nunique().max()
    doc.p(f"{len(t.runs)} runs of teams: {len(algorithms)} learners ("
          + ", ".join(f"`{a}`" for a in algorithms) + f"), {len(settings)} settings (scenario "
          f"× formulation), {seeds} seeds at most per learner and setting. Every UAV of a team "
          "learns its own table of the learner named, over its own state, from the team "
          "reward. A team's quality is its greedy team return over the exact team optimum "
          "(dynamic programming over the joint state of both UAVs), under both formulations, "
          "and 0 where a UAV of the greedy rollout fails; a run 'arrives' when every UAV does. "
          f"Convergence is measured as for one UAV, by the episodes until θ = {threshold:g}.")
    if data.meta.get("suite_note"):
        doc.p(str(data.meta["suite_note"]))

    thresholds = sorted({*map(float, thresholds), float(threshold)})
    records = verdict_records(verdicts_of(t, thresholds, alpha, confidence))
    doc.p("The claims are the paper's, about one UAV; here each learner's place is taken by a "
          "team of it, and the rules are unchanged. Under `arrive` the quality of a team is "
          "its return over the team optimum (not an ESUTR ratio as for one UAV).")
    verdicts_section(doc, records, alpha=alpha, rules=claim_rules(threshold, alpha, confidence),
                     threshold=threshold)
    threshold_sweep_section(doc, records, thresholds)

    doc.h(2, "Team optima")
    doc.p("The exact team optimum per setting, and the best UAV 0 earns alone (the one-UAV "
          "optimum of the same scenario with UAV 1 removed): what the second UAV adds.")
    rows = []
    for name, formulation in settings:
        o = t.optima[(t.optima["scenario"] == name) & (t.optima["formulation"] == formulation)]
        if o.empty or pd.isna(o.iloc[0]["optimum_return"]):
            rows.append([name, formulation, "—", "—", "—"])
            continue
        value = float(o.iloc[0]["optimum_return"])
        paths = parse_json(o.iloc[0]["optimum_return_trajectory"])
        alone = _one_uav_optimum(data, name, formulation)
        rows.append([name, formulation, _g(value),
                     ", ".join(f"UAV {j}: {len(p) - 1}" for j, p in enumerate(paths)),
                     f"{_g(alone)} ({alone / value:.1%})"])
    doc.table(["scenario", "formulation", "team optimum return", "steps flown",
               "UAV 0 alone"], rows)

    doc.h(2, "Results")
    fig = fig_greedy_quality(t.checkpoints, threshold=threshold, confidence=confidence)
    figure(fig, "team_greedy_quality", "Greedy team quality at each checkpoint: mean over "
           f"seeds and its {confidence:.0%} t-interval band; the dotted line is θ.")
    for name, formulation in settings:
        _setting(doc, data, t, name, formulation, threshold, figure)

    doc.h(2, "Definitions")
    doc.ul([
        "**joint step**: every flying UAV moves at once; a move out of the area, into a "
        "blocked cell, into a cell another UAV moves into or holds, or swapping cells with "
        "another UAV rebounds (decided in rounds until nothing changes); a UAV arriving at its "
        "destination leaves the area.",
        "**association**: each user is served by the serving UAV (one that moved, and neither "
        "arrived nor failed) at whose new cell its expected rate is highest, ties to the lower "
        "index; a serving UAV earns the rates of its users, so one UAV earns the paper's R.",
        "**team quality** q: greedy team return / exact team optimum return (both "
        "formulations); 0 where a greedy UAV fails under `arrive`.",
        "**arrives**: every UAV of the greedy rollout arrived; **a UAV fails**: under "
        "`arrive`, a UAV's destination moved out of reach of the steps left.",
        f"**episodes to θ**: the four convergence metrics as for one UAV, at θ = "
        f"{threshold:g}; the table's figure is the greedy one (median over seeds, never "
        "counted as infinite; in brackets the seeds that reach θ).",
    ])
    provenance_section(doc, data, t)
    return write_report_files(out, doc, title, records, figures)


def _setting(doc: Document, data: ReportData, t: Any, name: str, formulation: str,
             threshold: float, figure: Any) -> None:
    """One setting's table and flights."""
    scenario = scenario_of(data, name)
    runs = t.runs[(t.runs["scenario"] == name) & (t.runs["formulation"] == formulation)]
    doc.h(3, f"{name} · {formulation}")
    rows = []
    for algorithm in ordered_algorithms(runs["algorithm"].unique()):
        r = runs[runs["algorithm"] == algorithm]
        failed = sum(any(parse_json(v)) for v in r["uav_failed"])
        rows.append([algorithm_label(algorithm), str(len(r)), _median_iqr(r["quality"]),
                     f"{int(r['reached'].sum())}/{len(r)}", f"{failed}/{len(r)}",
                     _episodes(r["greedy_episodes"], len(r)),
                     _episodes(r["behaviour_episodes"], len(r))])
    doc.table(["learner (a team of it)", "seeds", "final team quality, median [IQR]",
               "every UAV arrives", "a UAV fails", f"greedy episodes to θ = {threshold:g}",
               "behaviour episodes to θ"], rows)
    o = t.optima[(t.optima["scenario"] == name) & (t.optima["formulation"] == formulation)]
    if not o.empty and isinstance(o.iloc[0]["optimum_return_trajectory"], str):
        paths = parse_json(o.iloc[0]["optimum_return_trajectory"])
        serving = _serving(o.iloc[0]["optimum_serving"], len(scenario.users))
        fig = team_trajectories_figure(scenario, _flat(scenario, paths), serving,
                                       title=f"{name} · {formulation}: the exact team optimum")
        figure(fig, f"team_optimum_{name}_{formulation}",
               f"The exact team optimum of {name} under `{formulation}`: each UAV's flight "
               "in its colour (start a disc, destination a square), each user in the colour "
               "of the UAV that served it in the most steps.")
    for algorithm in ordered_algorithms(runs["algorithm"].unique()):
        run = representative_run(runs[runs["algorithm"] == algorithm])
        paths = split_trajectory(parse_json(run["trajectory"]), parse_json(run["uav_steps"]))
        fig = team_trajectories_figure(
            scenario, _flat(scenario, paths), _serving(run["serving"], len(scenario.users)),
            title=f"{name} · {formulation}: {algorithm_label(algorithm)}, seed "
                  f"{int(run['seed'])}, q = {float(run['quality']):.3f}")
        figure(fig, f"team_trajectories_{name}_{formulation}_{algorithm}",
               f"The greedy team flight of {algorithm_label(algorithm)} (the seed of median "
               f"final quality) on {name} under `{formulation}`; each user in the colour of "
               "the UAV that served it in the most steps (grey: never served).")
