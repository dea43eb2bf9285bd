"""Figures of an experiment's results: the paper's Fig. 3, reproduced honestly, and more.

Every function builds a `matplotlib.figure.Figure` directly (Agg canvas, no pyplot, nothing
global: figures are independent and garbage-collected like any object) and returns it; save it
with `save_figure`, which writes a PNG (300 dpi) and an SVG atomically.

Figures are sized for an IEEE column (3.5 in wide by default) with no text under 7 pt. Each
algorithm has one colour in every figure (its learner's ``colour``, `algorithm_colour`).

- `fig3a_returns`: Fig. 3(a), the accumulated reward (return) per episode: across seeds, the mean
  of each seed's trailing moving average and its 95 % t-interval, with the exact optimum return
  (`uavqirl.reporting.curves`).
- `fig3_trajectories`: Fig. 3(b)/(c), each algorithm's greedy trajectory over the reward field,
  with visit counts and arrows so that loops and loitering show, beside the exact optimum
  (`uavqirl.reporting.maps`).
- `qirl_policy_map`: QiRL's most probable action per state, shaded by its probability
  (`uavqirl.reporting.maps`).

The style every figure shares (names, colours and order of the algorithms, sizes, fonts,
saving) is `uavqirl.reporting.style`; the table helpers are `uavqirl.reporting.frames`. This
module gathers their public names.

Artists carry a ``gid`` naming what they show (``mean:ALGORITHM``, ``band:ALGORITHM``,
``optimum``, ``reward-field``, ``users``, ``start``, ``destination``, ``trajectory:ALGORITHM``,
``visits``, ``loop``, ``loop-visits``, ``moves``, ``policy``), for the tests and for anyone
post-editing a figure.
"""

from __future__ import annotations

from uavqirl.reporting.curves import fig3a_returns, mean_ci_by_episode, moving_average
from uavqirl.reporting.frames import as_frame, as_trajectory, parse_json
from uavqirl.reporting.maps import fig3_trajectories, qirl_policy_map, representative_run
from uavqirl.reporting.statistics import t_quantile
from uavqirl.reporting.style import (
    ALGORITHM_LINESTYLES,
    COLUMN_WIDTH_IN,
    MIN_FONT_PT,
    algorithm_colour,
    algorithm_label,
    ordered_algorithms,
    save_figure,
)

__all__ = [
    "ALGORITHM_LINESTYLES",
    "COLUMN_WIDTH_IN",
    "MIN_FONT_PT",
    "algorithm_colour",
    "algorithm_label",
    "as_frame",
    "as_trajectory",
    "fig3_trajectories",
    "fig3a_returns",
    "mean_ci_by_episode",
    "moving_average",
    "ordered_algorithms",
    "parse_json",
    "qirl_policy_map",
    "representative_run",
    "save_figure",
    "t_quantile",
]
