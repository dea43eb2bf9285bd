"""The report's Results part: its figures, what each caption says, one tuning at a time.

No figure mixes two hyperparameter sets: where the runs hold several tunings ("tuned",
"paper": `uavqirl.reporting.numbers.frames.tunings`) each figure is drawn once per tuning, its file
name suffixed ``_TUNING`` for all but the first.

- `overview_figures`: the greedy quality per checkpoint (the verdicts' greedy metric) and
  Fig. 3(a), the behaviour returns over the optimum, each with a panel per setting.
- `setting_figures`: one setting's trajectories beside where all seeds fly, and QiRL's policy
  map.
- `tables_of_tuning`: a `ReportTables` reduced to one tuning's runs (for a setting's table).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

from matplotlib.figure import Figure

from uavqirl.reporting.figures.curves import LOOP_LABEL, fig3a_returns, fig_greedy_quality
from uavqirl.reporting.figures.maps import fig3_trajectories
from uavqirl.reporting.figures.policymap import qirl_policy_map
from uavqirl.reporting.numbers.data import ReportData, ReportTables, scenario_of
from uavqirl.reporting.numbers.frames import of_tuning, tunings

__all__ = ["LARGE_GRID_CELLS", "FigureBlock", "overview_figures", "setting_figures",
           "tables_of_tuning"]

LARGE_GRID_CELLS = 20
"""Grids with more cells than this along an axis get two trajectory panels a row, not four."""


@dataclass(frozen=True)
class FigureBlock:
    """A figure of the report: its heading (empty: none), file name (no suffix) and caption."""

    heading: str
    name: str
    caption: str
    figure: Figure


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text)


def _suffix(tuning: str, all_tunings: Sequence[str]) -> tuple[str, str]:
    # (file-name suffix, words for a caption): nothing where the runs have one tuning
    if len(all_tunings) == 1:
        return "", ""
    return ("" if tuning == all_tunings[0] else f"_{_slug(tuning)}",
            f" Hyperparameters: `{tuning}` runs only.")


def tables_of_tuning(tables: ReportTables, tuning: str) -> ReportTables:
    """The tables' rows of one tuning (`uavqirl.reporting.numbers.frames.of_tuning`); optima
    whole."""
    return ReportTables(of_tuning(tables.episodes, tuning), of_tuning(tables.checkpoints, tuning),
                        of_tuning(tables.runs, tuning), tables.optima)


def overview_figures(data: ReportData, tables: ReportTables, *, threshold: float,
                     confidence: float, smoothing: int) -> list[FigureBlock]:
    """The figures with a panel per setting, per tuning of the runs: quality, then Fig. 3(a)."""
    scenarios = {name: scenario_of(data, name) for name in sorted(tables.runs["scenario"].unique())}
    all_tunings = tunings(tables.runs)
    blocks = []
    for tuning in all_tunings:
        suffix, note = _suffix(tuning, all_tunings)
        heading = f" ({tuning})" if suffix or note else ""
        blocks.append(FigureBlock(
            f"Greedy quality per checkpoint: the greedy convergence metric{heading}",
            f"greedy_quality{suffix}",
            f"Quality q of the greedy rollout at each checkpoint (under `paper` greedy return / "
            f"exact optimum return; under `arrive` greedy ESUTR / ESUTR optimum, 0 where it "
            f"does not arrive): mean over seeds with its {confidence:.0%} t-interval band. "
            f"Dotted: the threshold θ = {threshold:g}; a run's greedy convergence episode is "
            "its first checkpoint at or above it (sustained: from which it stays there)." + note,
            fig_greedy_quality(tables.checkpoints, threshold=threshold, confidence=confidence,
                               tuning=tuning)))
        blocks.append(FigureBlock(
            f"Fig. 3(a): accumulated reward per episode, over the optimum{heading}",
            f"fig3a_returns{suffix}",
            "Episode return of the behaviour policy (exploration included) divided by the "
            f"exact optimum return of the setting: mean over seeds of {smoothing}-episode "
            f"moving averages with its {confidence:.0%} t-interval band. Dashed: the optimum "
            f"(1); dotted: θ = {threshold:g}, the level the behaviour convergence metric asks "
            "of a seed's 20-episode moving mean; dash-dotted (under `paper`): the return of the "
            f"{LOOP_LABEL}, over the same optimum." + note,
            fig3a_returns(tables.episodes, tables.optima, smoothing=smoothing,
                          confidence=confidence, threshold=threshold, scenarios=scenarios,
                          tuning=tuning)))
    return blocks


def setting_figures(data: ReportData, tables: ReportTables, scenario_name: str,
                    formulation: str, tuning: str) -> list[FigureBlock]:
    """One setting's figures under one tuning: trajectories and visit maps, QiRL's policy.

    ``tables`` are the whole report's (with every tuning); the policy map is drawn under the
    first tuning only (the report keeps one policy file per setting, whatever trained it).
    """
    scenario = scenario_of(data, scenario_name)
    all_tunings = tunings(tables.runs)
    suffix, note = _suffix(tuning, all_tunings)
    runs = of_tuning(tables.runs, tuning)
    runs = runs[(runs["scenario"] == scenario_name) & (runs["formulation"] == formulation)]
    optima = tables.optima[(tables.optima["scenario"] == scenario_name)
                           & (tables.optima["formulation"] == formulation)]
    blocks = []
    slug = f"{_slug(scenario_name)}_{_slug(formulation)}{suffix}"
    if not runs.empty and not optima.empty:
        o = optima.iloc[0]
        if formulation == "arrive":
            reference, label = o["esutr_trajectory"], "ESUTR optimum (problem (3))"
        else:
            reference, label = o["optimum_return_trajectory"], "exact optimum (return)"
        blocks.append(FigureBlock(
            "", f"fig3_trajectories_{slug}",
            f"{scenario_name}, {formulation}: for each algorithm, the greedy trajectory of its "
            "median-quality seed over the sum-rate field and, beside it, the share of all its "
            "seeds whose final greedy trajectory visits each cell (white: none); last, the "
            f"{label}. Numbers on a trajectory: visits of a cell visited more than once (a "
            "dashed box: a loop, its cells each visited N× or N–M×); arrows: directions flown; "
            "dark red numbers: the ground users 1..K in scenario order (the order of the "
            "user mean rates in the table)." + note,
            fig3_trajectories(scenario, runs, reference, optimum_label=label,
                              ncols=2 if max(scenario.cells) > LARGE_GRID_CELLS else None)))
    policy = data.policies.get((scenario_name, formulation))
    if policy is not None and tuning == all_tunings[0]:
        seed = "seed unknown" if policy.seed is None else f"seed {policy.seed}"
        masked = ("states from which it never took a step (its visit count is 0)"
                  if policy.visits is not None else
                  "states whose row still holds its initial probabilities (1/4 each)")
        blocks.append(FigureBlock(
            "", f"qirl_policy_{_slug(scenario_name)}_{_slug(formulation)}",
            f"{scenario_name}, {formulation}: QiRL's most probable action per state after "
            f"training ({seed}), coloured by its probability; hatched grey: {masked}, where "
            "an arrow would only show the tie rule."
            + (" Trained with one of the runs' hyperparameter sets: the report keeps one "
               "policy file per setting and does not tell which set trained it."
               if len(all_tunings) > 1 else ""),
            qirl_policy_map(scenario, policy.probabilities, formulation,
                            visits=policy.visits)))
    return blocks
