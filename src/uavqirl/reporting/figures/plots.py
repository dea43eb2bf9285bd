"""Figures of an experiment's results: the paper's Fig. 3, reproduced honestly, and more.

Every function builds a `matplotlib.figure.Figure` directly (Agg canvas, no pyplot, nothing
global: figures are independent and garbage-collected like any object) and returns it; save it
with `save_figure`, which writes a PNG (300 dpi) and an SVG atomically.

Figures are sized for an IEEE column (3.5 in wide by default) with no text under 7 pt. Each
algorithm has one colour in every figure (its learner's ``colour``, `algorithm_colour`).

- `fig3a_returns`: Fig. 3(a), the accumulated reward (return) per episode over the exact
  optimum return: across seeds, the mean of each seed's trailing moving average and its 95 %
  t-interval, with the optimum, the threshold and, under ``paper``, the best two-cell loop
  (`uavqirl.reporting.figures.curves`).
- `fig_greedy_quality`: the greedy quality at each checkpoint (the verdicts' greedy metric):
  mean over seeds and its 95 % t-interval, with the threshold (`uavqirl.reporting.figures.curves`).
- `fig3_trajectories`: Fig. 3(b)/(c), each algorithm's greedy trajectory over the reward field,
  with visit counts and arrows so that loops and loitering show, beside the share of its seeds
  visiting each cell (`seed_visits`), and the exact optimum (`uavqirl.reporting.figures.maps`).
- `qirl_policy_map`: QiRL's most probable action per visited state, shaded by its probability;
  states never visited grey (`uavqirl.reporting.figures.policymap`).

The style every figure shares (names, colours and order of the algorithms, sizes, fonts,
saving) is `uavqirl.reporting.style`; the table helpers are `uavqirl.reporting.numbers.frames`. This
module gathers their public names.

Artists carry a ``gid`` naming what they show (``mean:ALGORITHM``, ``band:ALGORITHM``,
``optimum``, ``threshold``, ``loop`` (Fig. 3(a)'s two-cell loop line), ``reward-field``,
``users``, ``user-numbers``, ``start``, ``destination``, ``trajectory:ALGORITHM``, ``visits``,
``loop`` (a map's loop box), ``loop-visits``, ``moves``, ``seed-visits:ALGORITHM``, ``policy``,
``not-visited``), for the tests and for anyone post-editing a figure.
"""

from __future__ import annotations

from uavqirl.reporting.figures.curves import (
    fig3a_returns,
    fig_greedy_quality,
    mean_ci_by_episode,
    moving_average,
    quality_by_checkpoint,
)
from uavqirl.reporting.figures.maps import fig3_trajectories, representative_run, seed_visits
from uavqirl.reporting.figures.policymap import qirl_policy_map, unvisited_states
from uavqirl.reporting.numbers.frames import as_frame, as_trajectory, parse_json
from uavqirl.reporting.numbers.statistics import t_quantile
from uavqirl.reporting.style import (
    ALGORITHM_LINESTYLES,
    COLUMN_WIDTH_IN,
    DOUBLE_COLUMN_WIDTH_IN,
    MIN_FONT_PT,
    algorithm_colour,
    algorithm_label,
    ordered_algorithms,
    save_figure,
)

__all__ = [
    "ALGORITHM_LINESTYLES",
    "COLUMN_WIDTH_IN",
    "DOUBLE_COLUMN_WIDTH_IN",
    "MIN_FONT_PT",
    "algorithm_colour",
    "algorithm_label",
    "as_frame",
    "as_trajectory",
    "fig3_trajectories",
    "fig3a_returns",
    "fig_greedy_quality",
    "mean_ci_by_episode",
    "moving_average",
    "ordered_algorithms",
    "parse_json",
    "qirl_policy_map",
    "quality_by_checkpoint",
    "representative_run",
    "save_figure",
    "seed_visits",
    "t_quantile",
    "unvisited_states",
]
