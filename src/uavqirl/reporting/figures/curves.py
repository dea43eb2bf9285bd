"""Curves over training: Fig. 3(a)'s returns per episode and the greedy quality per checkpoint.

- `fig3a_returns`: per panel (scenario x formulation) and algorithm, the mean over seeds of each
  seed's trailing moving average of the behaviour returns (`moving_average`) and its t-interval
  band across seeds (`mean_ci_by_episode`), divided by the panel's exact optimum return; lines at
  the optimum (1), at the threshold and, under ``paper``, at the best two-cell loop's return.
- `fig_greedy_quality`: per panel and algorithm, the mean over seeds of the greedy quality at
  each checkpoint (the verdicts' greedy metric) and its t-interval band
  (`quality_by_checkpoint`), with the threshold.

Each figure draws one tuning of the runs (`uavqirl.reporting.numbers.frames.of_tuning`). Artists
carry
a ``gid``: ``mean:ALGORITHM``, ``band:ALGORITHM``, ``optimum``, ``threshold``, ``loop``,
``no-optimum`` (the note of a panel with no optimum to divide by).
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Mapping
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator
from numpy.typing import ArrayLike, NDArray

from uavqirl.model.scenarios.scenario import Scenario
from uavqirl.reporting.numbers.facts import loiter_return
from uavqirl.reporting.numbers.frames import as_frame, of_tuning, tunings
from uavqirl.reporting.numbers.statistics import t_quantile
from uavqirl.reporting.style import (
    ALGORITHM_LINESTYLES,
    COLUMN_WIDTH_IN,
    LOOP_COLOUR,
    OPTIMUM_COLOUR,
    THRESHOLD_COLOUR,
    TICK_PT,
    algorithm_colour,
    algorithm_label,
    new_figure,
    ordered_algorithms,
    style_axes,
)

__all__ = ["LOOP_LABEL", "fig3a_returns", "fig_greedy_quality", "mean_ci_by_episode",
           "moving_average", "quality_by_checkpoint"]

LOOP_LABEL = "best two-cell loop (the loop the learners find; not a proven best)"
"""The label of Fig. 3(a)'s line at the return of
`uavqirl.reporting.numbers.facts.loiter_return`."""


# ---------------------------------------------------------------------------------------------
# Statistics over seeds
# ---------------------------------------------------------------------------------------------
def moving_average(values: ArrayLike, window: int) -> NDArray[np.float64]:
    """Trailing moving average: ``out[i]`` is the mean of ``values[max(0, i-window+1) : i+1]``.

    The first ``window - 1`` entries average what is there (an expanding window). ``window = 1``
    returns the values. NaN entries (a seed with fewer episodes) stay NaN and are not averaged in.
    """
    if window < 1:
        raise ValueError(f"window = {window}: must be an integer >= 1")
    x = np.asarray(values, dtype=np.float64)
    ok = np.isfinite(x)
    csum = np.concatenate([[0.0], np.cumsum(np.where(ok, x, 0.0))])
    ccount = np.concatenate([[0], np.cumsum(ok)])
    hi = np.arange(1, x.size + 1)
    lo = np.maximum(hi - window, 0)
    count = ccount[hi] - ccount[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        out = (csum[hi] - csum[lo]) / count
    out[~ok] = np.nan
    return np.asarray(out, dtype=np.float64)


def mean_ci_by_episode(episodes: pd.DataFrame, smoothing: int = 20, confidence: float = 0.95
                       ) -> pd.DataFrame:
    """Per episode, across seeds: mean of the smoothed returns and its t-interval half-width.

    ``episodes`` holds one algorithm's rows of one scenario and formulation (columns seed,
    episode, return). Each seed's returns are smoothed with `moving_average` (``smoothing``
    episodes), then at each episode: mean m, sample standard deviation s (ddof 1) and number of
    seeds n; the interval is m +- t_{(1+confidence)/2, n-1} s / sqrt(n) (NaN where n < 2).
    Returns a frame indexed by episode with columns mean, half_width, n.
    """
    wide = episodes.pivot_table(index="episode", columns="seed", values="return",
                                aggfunc="first").sort_index()
    smooth = np.column_stack([moving_average(wide[c].to_numpy(), smoothing)
                              for c in wide.columns])
    n = np.isfinite(smooth).sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.nansum(smooth, axis=1) / n
        dev = np.where(np.isfinite(smooth), smooth - mean[:, None], 0.0)
        sd = np.sqrt((dev**2).sum(axis=1) / (n - 1))
        tq = t_quantile(0.5 + confidence / 2.0, np.maximum(n - 1, 1))
        half = np.where(n >= 2, tq * sd / np.sqrt(n), np.nan)
    return pd.DataFrame({"mean": mean, "half_width": half, "n": n},
                        index=pd.Index(wide.index.to_numpy(), name="episode"))


def quality_by_checkpoint(checkpoints: pd.DataFrame, confidence: float = 0.95) -> pd.DataFrame:
    """Per checkpoint episode, across seeds: the mean greedy quality and its t half-width.

    ``checkpoints`` holds one algorithm's rows of one setting (columns seed, episode, quality).
    At each checkpoint episode, over the seeds that have it: mean m, sample standard deviation
    s (ddof 1), seeds n, and the half-width t_{(1+confidence)/2, n-1} s / sqrt(n) (NaN where
    n < 2): `mean_ci_by_episode` of the qualities, unsmoothed. Returns a frame indexed by
    episode (ascending) with columns mean, half_width, n.
    """
    values = checkpoints[["seed", "episode"]].assign(
        **{"return": pd.to_numeric(checkpoints["quality"], errors="coerce").astype(float)})
    return mean_ci_by_episode(values, smoothing=1, confidence=confidence)


# ---------------------------------------------------------------------------------------------
# Panels: one per scenario x formulation
# ---------------------------------------------------------------------------------------------
def _panels(frame: pd.DataFrame, width_in: float, height_in: float | None
            ) -> tuple[Figure, Any, list[str], list[str]]:
    scenarios = sorted(frame["scenario"].unique())
    present = set(frame["formulation"].unique())  # unique() first: fast on Arrow-backed strings
    formulations = [f for f in ("paper", "arrive") if f in present]
    formulations += sorted(present - set(formulations))
    nrows, ncols = len(scenarios), len(formulations)
    height = height_in if height_in is not None else 0.55 + 1.45 * nrows
    fig = new_figure(width_in, height)
    axes = fig.subplots(nrows, ncols, squeeze=False, sharex=True)
    return fig, axes, scenarios, formulations


def _grouped_panels(all_rows: pd.DataFrame, value: str, name: str, tuning: str | None,
                    width_in: float, height_in: float | None
                    ) -> tuple[Figure, Any, list[str], list[str], list[str],
                               dict[Any, pd.DataFrame]]:
    """One tuning's rows, the panels for them, their algorithms and their rows per panel.

    The rows are grouped by (scenario, formulation, algorithm) in one pass (a boolean mask per
    panel and algorithm would scan them all each time). ValueError where no row is left.
    """
    rows = of_tuning(all_rows, tuning)
    if rows.empty:
        raise ValueError(f"{name}: no rows to plot"
                         + (f" with tuning = {tuning!r}" if tuning is not None else ""))
    fig, axes, scenario_names, formulations = _panels(rows, width_in, height_in)
    algorithms = ordered_algorithms(rows["algorithm"].unique())
    groups = dict(iter(rows[["algorithm", "scenario", "formulation", "seed", "episode", value]]
                       .groupby(["scenario", "formulation", "algorithm"], sort=False)))
    return fig, axes, scenario_names, formulations, algorithms, groups


def _draw_mean_band(ax: Axes, algorithm: str, x: NDArray[np.float64], mean: NDArray[np.float64],
                    half: NDArray[np.float64]) -> None:
    colour = algorithm_colour(algorithm)
    style = ALGORITHM_LINESTYLES.get(algorithm, "-")
    (line,) = ax.plot(x, mean, color=colour, ls=style, lw=0.9, label=algorithm_label(algorithm),
                      zorder=3.5 if style != "-" else 3)
    line.set_gid(f"mean:{algorithm}")
    ok = np.isfinite(half)
    if ok.any():
        band = ax.fill_between(x, mean - half, mean + half, where=ok, color=colour, alpha=0.22,
                               lw=0, zorder=2)
        band.set_gid(f"band:{algorithm}")


def _finish_panel(ax: Axes, title: str, last_row: bool, first_col: bool, ylabel: str) -> None:
    size: str | None = None
    if len(title) > 24 and ", " in title:  # a long scenario name: the formulation below it
        title = title.replace(", ", ",\n", 1)
        if max(len(line) for line in title.splitlines()) > 22:
            size = "small"
    ax.set_title(title, pad=2, linespacing=1.1, fontsize=size)
    ax.yaxis.set_major_locator(MaxNLocator(5))
    ax.xaxis.set_major_locator(MaxNLocator(4, integer=True))
    ax.grid(True, lw=0.3, alpha=0.5)
    if last_row:
        ax.set_xlabel("episode")
    if first_col:
        ax.set_ylabel(ylabel)
    style_axes(ax)


def _tuning_note(table: pd.DataFrame, tuning: str | None) -> str:
    # named in the legend's title where the table holds a tuning column
    if "tuning" not in table.columns:
        return ""
    return f"\nhyperparameters: {tunings(table)[0] if tuning is None else tuning}"


# ---------------------------------------------------------------------------------------------
# Fig. 3(a): accumulated reward per episode, over the optimum
# ---------------------------------------------------------------------------------------------
def fig3a_returns(episodes: Any, optima: Any, *, smoothing: int = 20, confidence: float = 0.95,
                  threshold: float | None = 0.9, scenarios: Mapping[str, Scenario] | None = None,
                  tuning: str | None = None, width_in: float = COLUMN_WIDTH_IN,
                  height_in: float | None = None) -> Figure:
    """Fig. 3(a): each training episode's return over the exact optimum return, per setting.

    Rows are scenarios, columns formulations. Per algorithm: the mean over seeds of each seed's
    trailing moving average of ``smoothing`` episodes (default 20; 1 = no smoothing), and a band
    of its ``confidence`` (default 95 %) t-interval across seeds, mean +- t_{n-1} s / sqrt(n)
    (`mean_ci_by_episode`; no band where fewer than 2 seeds have the episode), both divided by
    the panel's exact optimum return (``optima.optimum_return`` of its scenario and
    formulation; a panel whose optimum is missing or not positive says so and draws no curve).
    Returns are behaviour-policy returns (exploration included): the sum over the
    episode's steps of the rewards in bit/s, arrival bonus included. Lines: the optimum (1,
    dashed black), ``threshold`` (dotted grey; None: none) and, under ``paper`` for a scenario
    in ``scenarios``, the return of the best two-cell loop (`uavqirl.reporting.numbers.facts.
    loiter_return`) over the same optimum, labelled `LOOP_LABEL`. ``tuning``: which runs
    (`uavqirl.reporting.numbers.frames.of_tuning`; None: "tuned" where present).
    """
    all_rows = as_frame(episodes, ("algorithm", "scenario", "formulation", "seed", "episode",
                                   "return"), "episodes")
    opt = as_frame(optima, ("scenario", "formulation", "optimum_return"), "optima")
    fig, axes, scenario_names, formulations, algorithms, groups = _grouped_panels(
        all_rows, "return", "episodes", tuning, width_in, height_in)
    for r, scenario_name in enumerate(scenario_names):
        for c, formulation in enumerate(formulations):
            ax = axes[r][c]
            ref = opt[(opt["scenario"] == scenario_name) & (opt["formulation"] == formulation)]
            optimum = float(ref["optimum_return"].iloc[0]) if not ref.empty else math.nan
            if not optimum > 0:  # nothing to divide by: the panel says so
                note = ax.text(0.5, 0.5, "no positive exact optimum\nin the optima table",
                               transform=ax.transAxes, ha="center", va="center",
                               fontsize=TICK_PT)
                note.set_gid("no-optimum")
                _finish_panel(ax, f"{scenario_name}, {formulation}",
                              r == len(scenario_names) - 1, c == 0, "return / optimum")
                continue
            for algorithm in algorithms:
                rows = groups.get((scenario_name, formulation, algorithm))
                if rows is None or rows.empty:
                    continue
                stats = mean_ci_by_episode(rows, smoothing, confidence)
                _draw_mean_band(ax, algorithm, stats.index.to_numpy(dtype=np.float64),
                                stats["mean"].to_numpy() / optimum,
                                stats["half_width"].to_numpy() / optimum)
            line = ax.axhline(1.0, color=OPTIMUM_COLOUR, ls=(0, (4, 2)), lw=0.9,
                              label="exact optimum", zorder=4)
            line.set_gid("optimum")
            if threshold is not None:
                line = ax.axhline(threshold, color=THRESHOLD_COLOUR, ls=(0, (1, 1.5)), lw=0.9,
                                  label=f"threshold θ = {threshold:g}", zorder=4)
                line.set_gid("threshold")
            if formulation == "paper" and scenarios is not None and scenario_name in scenarios:
                loop = loiter_return(scenarios[scenario_name])[0]
                line = ax.axhline(loop / optimum, color=LOOP_COLOUR, ls=(0, (6, 1.5, 1, 1.5)),
                                  lw=0.8, label=LOOP_LABEL, zorder=4)
                line.set_gid("loop")
            _finish_panel(ax, f"{scenario_name}, {formulation}", r == len(scenario_names) - 1,
                          c == 0, "return / optimum")
    handles, labels = _unique_legend(axes)
    smooth_note = (f"each seed's {smoothing}-episode moving average" if smoothing > 1
                   else "each seed's return")
    fig.legend(handles, labels, loc="outside upper center", ncols=2, fontsize=TICK_PT,
               frameon=False, handlelength=1.6, columnspacing=1.0,
               title=f"behaviour return / exact optimum return:\n{smooth_note},\nmean over "
                     f"seeds, {confidence:.0%} t-interval band{_tuning_note(all_rows, tuning)}",
               title_fontsize=TICK_PT)
    return fig


# ---------------------------------------------------------------------------------------------
# Greedy quality per checkpoint: the verdicts' greedy metric
# ---------------------------------------------------------------------------------------------
def fig_greedy_quality(checkpoints: Any, *, threshold: float = 0.9, confidence: float = 0.95,
                       tuning: str | None = None, width_in: float = COLUMN_WIDTH_IN,
                       height_in: float | None = None) -> Figure:
    """The greedy quality at each checkpoint, one panel per scenario x formulation.

    Rows are scenarios, columns formulations. Per algorithm: the mean over seeds of the quality
    of the greedy rollout at each checkpoint episode and a band of its ``confidence`` t-interval
    across seeds (`quality_by_checkpoint`); the dotted line is ``threshold``, the quality whose
    first checkpoint is the greedy convergence figure. ``tuning``: which runs
    (`uavqirl.reporting.numbers.frames.of_tuning`; None: "tuned" where present).
    """
    all_rows = as_frame(checkpoints, ("algorithm", "scenario", "formulation", "seed", "episode",
                                      "quality"), "checkpoints")
    fig, axes, scenario_names, formulations, algorithms, groups = _grouped_panels(
        all_rows, "quality", "checkpoints", tuning, width_in, height_in)
    for r, scenario_name in enumerate(scenario_names):
        for c, formulation in enumerate(formulations):
            ax = axes[r][c]
            for algorithm in algorithms:
                rows = groups.get((scenario_name, formulation, algorithm))
                if rows is None or rows.empty:
                    continue
                stats = quality_by_checkpoint(rows, confidence)
                _draw_mean_band(ax, algorithm, stats.index.to_numpy(dtype=np.float64),
                                stats["mean"].to_numpy(), stats["half_width"].to_numpy())
            line = ax.axhline(threshold, color=THRESHOLD_COLOUR, ls=(0, (1, 1.5)), lw=0.9,
                              label=f"threshold θ = {threshold:g}", zorder=4)
            line.set_gid("threshold")
            ax.set_ylim(-0.03, 1.05)
            _finish_panel(ax, f"{scenario_name}, {formulation}", r == len(scenario_names) - 1,
                          c == 0, "greedy quality q")
    handles, labels = _unique_legend(axes)
    fig.legend(handles, labels, loc="outside upper center", ncols=2, fontsize=TICK_PT,
               frameon=False, handlelength=1.6, columnspacing=1.0,
               title=f"greedy quality at each checkpoint:\nmean over seeds, {confidence:.0%} "
                     f"t-interval band{_tuning_note(all_rows, tuning)}",
               title_fontsize=TICK_PT)
    return fig


def _unique_legend(axes: Any) -> tuple[list[Any], list[str]]:
    # one entry per label over every panel, the reference lines last (the optimum first)
    seen: dict[str, Any] = {}
    for ax in np.ravel(axes):
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            seen.setdefault(label, handle)
    references = [k for k in seen if k == "exact optimum"]
    references += [k for k in seen if k.startswith("threshold")]
    references += [k for k in seen if k == LOOP_LABEL]
    labels = [k for k in seen if k not in references] + references
    # a long label on lines of at most 36 characters (the loop's)
    return [seen[k] for k in labels], [textwrap.fill(k, 36) for k in labels]
