"""The report of a reproduction whose scenarios are teams of UAVs (``reproduce --suite multi``).

`build_team_report` writes ``report.md``, ``report.html``, ``verdicts.json`` and
``figures/*`` as `uavqirl.reporting.documents.report.build_report` does, from the same tables
(docs/outputs.md; a team run's own columns described in `uavqirl.experiments.team_runs`):

- the claims' verdicts, by the same rules (`uavqirl.reporting.judgement.claims`), with the team's
  learners in the claims' places: the convergence figures and the final quality are the team's
  (greedy team return over the exact team optimum, 0 where a greedy UAV fails, in both
  formulations; behaviour figures from the learning episodes' team returns). Only the settings
  with an exact team optimum (teams of two) are judged: a team of three or more has no quality,
  and its return over the lower bound is not put in its place (a ratio to a bound is not the
  claims' quality: it may exceed 1, and its threshold would mean another thing);
- the team optima beside what one UAV alone (UAV 0) can earn, and every team's certified
  interval (lower bound: the best-response plan; upper bound; their relative gap);
- per setting, each learner's final team quality (teams of two) or final team return over the
  lower bound with the gap beside it (teams of three or more), how often every UAV arrives and
  how often a UAV fails, and (teams of two) its episodes to the threshold; the greedy quality
  curves (teams of two);
- the team's flights: the optimum's (teams of three or more: the best-response plan's) and,
  per learner, the run of median final quality (or return over the lower bound), every UAV in
  its colour and each user in the colour of the UAV that served it most
  (`uavqirl.reporting.figures.team_figures`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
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
    findings_text,
    threshold_sweep_section,
    verdict_records,
    verdicts_section,
)
from uavqirl.reporting.numbers.data import (
    ReportData,
    ReportTables,
    report_tables,
    scenario_of,
    settings_of,
)
from uavqirl.reporting.numbers.frames import parse_json
from uavqirl.reporting.numbers.statistics import episodes_median, never_as_inf
from uavqirl.reporting.numbers.summary import budget_text
from uavqirl.reporting.style import algorithm_label, ordered_algorithms, save_figure

__all__ = ["build_team_report"]


def _flat(scenario: Scenario, paths: list[list[list[int]]]) -> list[list[int]]:
    """Cells [ix, iy] as flat cells (`Scenario.flat`: what the team figure takes)."""
    return [[scenario.flat((int(c[0]), int(c[1]))) for c in p] for p in paths]


def _serving(text: Any, users: int) -> np.ndarray:
    """A JSON ``serving`` column as a (steps, K) array."""
    return np.asarray(parse_json(text), dtype=np.int64).reshape(-1, users)


def _g(v: float | None) -> str:
    return "—" if v is None or not np.isfinite(v) else f"{v:.4g}"


def _median_iqr(values: pd.Series) -> str:
    v = pd.to_numeric(values, errors="coerce").dropna().to_numpy(dtype=float)
    if v.size == 0:
        return "—"
    q1, med, q3 = np.percentile(v, [25, 50, 75])
    return f"{med:.3f} [{q1:.3f}, {q3:.3f}]"


def _episodes(values: pd.Series) -> str:
    # null in the runs table is "never": +inf in the median
    return episodes_median(never_as_inf(values)).text


def _one_uav_optimum(data: ReportData, name: str, formulation: str) -> float:
    """What UAV 0 alone earns at best (its one-UAV optimum return), for comparison."""
    from uavqirl.model.planners.planning import plan

    scenario = scenario_of(data, name)
    return float(plan(scenario.uav_scenario(0), "return", formulation).value)


def _exact_scenarios(t: ReportTables) -> set[str]:
    """The scenarios whose optima rows hold an exact team optimum (teams of two)."""
    o = t.optima
    return {str(n) for n, v in zip(o["scenario"], o["optimum_return"], strict=True)
            if not pd.isna(v)}


def _only(t: ReportTables, names: set[str]) -> ReportTables:
    """The tables restricted to the scenarios ``names``."""
    def keep(frame: pd.DataFrame) -> pd.DataFrame:
        return frame[frame["scenario"].isin(names)] if "scenario" in frame else frame
    return replace(t, episodes=keep(t.episodes), checkpoints=keep(t.checkpoints),
                   runs=keep(t.runs), optima=keep(t.optima))


def _bound_column(frame: pd.DataFrame, column: str) -> pd.Series:
    """A column of the runs or optima table as floats.

    NaN throughout where the table lacks it (the bounds' columns of tables written before them).
    """
    if column not in frame:
        return pd.Series(np.nan, index=frame.index, dtype=float)
    return pd.to_numeric(frame[column], errors="coerce").astype(float)


def _gap_text(v: Any) -> str:
    return "—" if v is None or pd.isna(v) or not np.isfinite(float(v)) else f"{float(v):.2%}"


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

    thresholds = sorted({*map(float, thresholds), float(threshold)})
    exact = _exact_scenarios(t)
    judged = _only(t, exact)
    records = (verdict_records(verdicts_of(judged, thresholds, alpha, confidence))
               if not judged.runs.empty else [])
    larger = sorted({n for n, _ in settings} - exact)
    doc = Document()
    title = "uavqirl report: teams of UAVs and the paper's claims"
    doc.h(1, title)
    doc.p(findings_text(records, threshold=threshold, alpha=alpha))
    algorithms = ordered_algorithms(t.runs["algorithm"].unique())
    seeds = t.runs.groupby(["algorithm", "scenario", "formulation"])["seed"].nunique().max()
    doc.p(f"{len(t.runs)} runs of teams: {len(algorithms)} learners ("
          + ", ".join(f"`{a}`" for a in algorithms) + f"), {len(settings)} settings (scenario "
          f"× formulation), {seeds} seeds at most per learner and setting. {budget_text(t)} "
          "Every UAV of a team "
          "learns its own table of the learner named, over its own state, from the team "
          "reward. A team's quality is its greedy team return over the exact team optimum "
          "(dynamic programming over the joint state of both UAVs), under both formulations, "
          "and 0 where a UAV of the greedy rollout fails; a run 'arrives' when every UAV does. "
          f"Convergence is measured as for one UAV, by the episodes until θ = {threshold:g}.")
    if larger:
        doc.p("Teams of three UAVs or more (" + ", ".join(f"`{n}`" for n in larger) + ") have "
              "no exact optimum (the exact planner solves two), so no quality: their greedy "
              "team return is measured over the **lower bound**, the team return of the "
              "best-response plan (a real joint flight, so the optimum is at least it; 0 where "
              "a UAV of the greedy rollout fails, as for the quality), shown as **return / "
              "lower bound** with the **gap** (upper − lower) / upper of the certified interval "
              "beside it: the optimum lies within that share below the upper bound, so a "
              "return / lower bound of r puts the team at r × (1 − gap) of the optimum at "
              "least. A ratio may exceed 1 (a team that beats the plan).")
    if data.meta.get("suite_note"):
        doc.p(str(data.meta["suite_note"]))

    doc.p("The claims are the paper's, about one UAV; here each learner's place is taken by a "
          "team of it, and the rules are unchanged. Under `arrive` the quality of a team is "
          "its return over the team optimum (not an ESUTR ratio as for one UAV). The verdicts "
          "judge only the settings with an exact team optimum (teams of two)"
          + (": the teams of three or more are not judged, as their return / lower bound is "
             "not the claims' quality (a ratio to a bound: it may exceed 1, and its "
             "convergence threshold would mean another thing); they are reported below."
             if larger else "."))
    if records:
        verdicts_section(doc, records, alpha=alpha,
                         rules=claim_rules(threshold, alpha, confidence), threshold=threshold)
        threshold_sweep_section(doc, records, thresholds)
    else:
        doc.h(2, "Verdicts")
        doc.p("No verdicts: no setting of these runs has an exact team optimum (teams of two), "
              "so none has the quality the claims are judged on.")

    doc.h(2, "Team optima")
    doc.p("The exact team optimum per setting (teams of two; — for more), the certified "
          "interval on it (lower bound: the team return of the best-response plan, a real "
          "joint flight; upper bound: the least of the per-UAV, per-user and Lagrangian "
          "bounds; gap = (upper − lower) / upper), the steps each UAV flies in the optimum "
          "(teams of three or more: in the best-response plan), and the best UAV 0 earns alone "
          "(the one-UAV optimum of the same scenario with the other UAVs removed), as a share "
          "of the optimum (teams of three or more: of the lower bound): what the others add.")
    rows = []
    for name, formulation in settings:
        o = t.optima[(t.optima["scenario"] == name) & (t.optima["formulation"] == formulation)]
        if o.empty:
            rows.append([name, formulation, "—", "—", "—", "—", "—", "—"])
            continue
        row = o.iloc[0]
        lower = _bound_column(o, "lower_bound").iloc[0]
        upper = _bound_column(o, "upper_bound").iloc[0]
        gap = _bound_column(o, "gap").iloc[0]
        exact_value = None if pd.isna(row["optimum_return"]) else float(row["optimum_return"])
        reference = exact_value if exact_value is not None else lower
        text = row["optimum_return_trajectory"]
        paths = parse_json(text) if isinstance(text, str) else []
        alone = _one_uav_optimum(data, name, formulation)
        share = (f" ({alone / reference:.1%})"
                 if reference is not None and np.isfinite(reference) and reference > 0 else "")
        rows.append([name, formulation, _g(exact_value), _g(lower), _g(upper), _gap_text(gap),
                     ", ".join(f"UAV {j}: {len(p) - 1}" for j, p in enumerate(paths)) or "—",
                     f"{_g(alone)}{share}"])
    doc.table(["scenario", "formulation", "team optimum return", "lower bound (plan)",
               "upper bound", "gap", "steps flown", "UAV 0 alone"], rows)

    doc.h(2, "Results")
    if not judged.checkpoints.empty:
        fig = fig_greedy_quality(judged.checkpoints, threshold=threshold, confidence=confidence)
        figure(fig, "team_greedy_quality", "Greedy team quality at each checkpoint (teams of "
               f"two): mean over seeds and its {confidence:.0%} t-interval band, drawn clipped "
               "to the range of q, 0 to 1 (the interval itself may reach past); the dotted "
               "line is θ.")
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
        "formulations); 0 where a greedy UAV fails under `arrive`. Teams of two only.",
        "**return / lower bound** (teams of three or more, in place of q; not judged by the "
        "verdicts): greedy team return / the team return of the best-response plan, 0 where a "
        "greedy UAV fails; **gap**: (upper bound − lower bound) / upper bound of the certified "
        "interval on the team optimum, so the optimum is at least (1 − gap) × the upper bound "
        "and at most the upper bound.",
        "**arrives**: every UAV of the greedy rollout arrived; **a UAV fails**: under "
        "`arrive`, a UAV's destination moved out of reach of the steps left.",
        f"**episodes to θ**: the four convergence metrics as for one UAV, at θ = "
        f"{threshold:g}; the table shows the greedy and the behaviour ones (median over "
        "seeds, a seed that never reaches θ counted as +∞, 'never' where the median is; in "
        "brackets the seeds that reach θ).",
    ])
    provenance_section(doc, data, t)
    return write_report_files(out, doc, title, records, figures)


def _setting(doc: Document, data: ReportData, t: Any, name: str, formulation: str,
             threshold: float, figure: Any) -> None:
    """One setting's table and flights."""
    scenario = scenario_of(data, name)
    runs = t.runs[(t.runs["scenario"] == name) & (t.runs["formulation"] == formulation)]
    o = t.optima[(t.optima["scenario"] == name) & (t.optima["formulation"] == formulation)]
    exact = name in _exact_scenarios(t)
    doc.h(3, f"{name} · {formulation}")
    rows = []
    for algorithm in ordered_algorithms(runs["algorithm"].unique()):
        r = runs[runs["algorithm"] == algorithm]
        failed = sum(any(parse_json(v)) for v in r["uav_failed"])
        arrive = [f"{int(r['reached'].sum())}/{len(r)}", f"{failed}/{len(r)}"]
        if exact:
            rows.append([algorithm_label(algorithm), str(len(r)), _median_iqr(r["quality"]),
                         *arrive, _episodes(r["greedy_episodes"]),
                         _episodes(r["behaviour_episodes"])])
        else:
            gaps = _bound_column(r, "gap").dropna()
            rows.append([algorithm_label(algorithm), str(len(r)),
                         _median_iqr(_bound_column(r, "return_over_lower_bound")),
                         _gap_text(gaps.iloc[0] if len(gaps) else None), *arrive])
    if exact:
        doc.table(["learner (a team of it)", "seeds", "final team quality, median [IQR]",
                   "every UAV arrives", "a UAV fails", f"greedy episodes to θ = {threshold:g}",
                   "behaviour episodes to θ"], rows)
    else:
        doc.p(f"{scenario.n_uavs} UAVs: no exact optimum, so no quality and no episodes to θ "
              "(both are defined over the optimum); the final greedy team return is measured "
              "over the lower bound (the best-response plan's team return), the gap of the "
              "certified interval beside it. Not judged by the verdicts.")
        doc.table(["learner (a team of it)", "seeds", "final return / lower bound, median [IQR]",
                   "gap", "every UAV arrives", "a UAV fails"], rows)
    if not o.empty and isinstance(o.iloc[0]["optimum_return_trajectory"], str) \
            and isinstance(o.iloc[0]["optimum_serving"], str):
        paths = parse_json(o.iloc[0]["optimum_return_trajectory"])
        serving = _serving(o.iloc[0]["optimum_serving"], len(scenario.users))
        what = "the exact team optimum" if exact else "the best-response plan (lower bound)"
        fig = team_trajectories_figure(scenario, _flat(scenario, paths), serving,
                                       title=f"{name} · {formulation}: {what}")
        figure(fig, f"team_optimum_{name}_{formulation}",
               f"{what[0].upper()}{what[1:]} of {name} under `{formulation}`: each UAV's "
               "flight in its colour (start a disc, destination a square), each user in the "
               "colour of the UAV that served it in the most steps.")
    measure = "quality" if exact else "return_over_lower_bound"
    label = "q" if exact else "return / lower bound"
    for algorithm in ordered_algorithms(runs["algorithm"].unique()):
        mine = runs[runs["algorithm"] == algorithm]
        run = representative_run(mine.assign(quality=_bound_column(mine, measure)))
        paths = split_trajectory(parse_json(run["trajectory"]), parse_json(run["uav_steps"]))
        fig = team_trajectories_figure(
            scenario, _flat(scenario, paths), _serving(run["serving"], len(scenario.users)),
            title=f"{name} · {formulation}: {algorithm_label(algorithm)}, seed "
                  f"{int(run['seed'])}, {label} = {float(run['quality']):.3f}")
        figure(fig, f"team_trajectories_{name}_{formulation}_{algorithm}",
               f"The greedy team flight of {algorithm_label(algorithm)} (the seed of median "
               f"final {'quality' if exact else 'return / lower bound'}) on {name} under "
               f"`{formulation}`; each user in the colour of the UAV that served it in the most "
               "steps (grey: never served).")
