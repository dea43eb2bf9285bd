"""Sensitivity heat-maps: one panel per learner and formulation, the default setting marked.

`sensitivity_heatmaps` draws, for each `HeatMap`, a grid of one number per setting of two
hyperparameters (the robustness study: median quality over the layouts, exploration parameter
by learning rate), every value written in its cell, the learner's default setting outlined, and
one colour scale for every panel (so that colours compare across learners). Rows of panels are
formulations, columns learners (the registry's order). A cell without a value is grey and
marked with a dash.

Artists carry a ``gid``: ``heatmap:ALGORITHM:FORMULATION`` (the image), ``default:ALGORITHM:
FORMULATION`` (the outline), ``value`` (each number written in a cell).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from uavqirl.reporting.style import (
    ANNOTATION_PT,
    POLICY_CMAP,
    algorithm_label,
    new_figure,
    ordered_algorithms,
    style_axes,
)

__all__ = ["DEFAULT_EDGE", "MISSING_COLOUR", "HeatMap", "sensitivity_heatmaps", "tick_label"]

DEFAULT_EDGE = "#D55E00"
"""The outline of the default setting (Okabe-Ito vermilion: visible on every viridis shade)."""
MISSING_COLOUR = "#BBBBBB"
"""A cell without runs."""


@dataclass(frozen=True)
class HeatMap:
    """One panel: ``values[i][j]`` at ``row_values[i]`` x ``column_values[j]`` (None: no value).

    ``default`` is the (row, column) of the learner's default setting, or None if the grid
    lacks it.
    """

    algorithm: str
    formulation: str
    row_name: str
    row_values: tuple[float, ...]
    column_name: str
    column_values: tuple[float, ...]
    values: tuple[tuple[float | None, ...], ...]
    default: tuple[int, int] | None


def tick_label(value: float) -> str:
    """A grid value in three significant digits: ``0.000158``, ``3.16``, ``100``, ``5e-5``.

    Three, because the learners' defaults have three (two would write 0.119 as 0.12, and
    the outlined default would not read as the default).
    """
    text = f"{value:.3g}"
    if "e+" in text:  # 100 rather than 1e+02
        return f"{float(text):.0f}"
    return text.replace("e-0", "e-")


def sensitivity_heatmaps(maps: Sequence[HeatMap], *, label: str = "median quality",
                         vmin: float = 0.0, vmax: float = 1.0, digits: int = 2) -> Figure:
    """The heat-maps of ``maps``: formulations as rows, learners as columns, one colour bar.

    Every panel shares the colour scale [``vmin``, ``vmax``] (``label`` names it); each cell
    shows its value to ``digits`` decimals; the default setting has a thick outline.
    """
    if not maps:
        raise ValueError("no heat-map to draw")
    forms = list(dict.fromkeys(m.formulation for m in maps))
    algs = ordered_algorithms({m.algorithm for m in maps})
    by = {(m.formulation, m.algorithm): m for m in maps}
    fig = new_figure(2.3 * len(algs) + 0.4, 2.15 * len(forms) + 0.5)
    axes = fig.subplots(len(forms), len(algs), squeeze=False)
    cmap = POLICY_CMAP.with_extremes(bad=MISSING_COLOUR)
    image = None
    for r, form in enumerate(forms):
        for c, alg in enumerate(algs):
            ax = axes[r, c]
            m = by.get((form, alg))
            if m is None:
                ax.set_axis_off()
                continue
            grid = np.array([[np.nan if v is None else float(v) for v in row]
                             for row in m.values], dtype=float)
            image = ax.imshow(grid, origin="lower", cmap=cmap, vmin=vmin, vmax=vmax,
                              aspect="auto", interpolation="nearest")
            image.set_gid(f"heatmap:{alg}:{form}")
            for i in range(grid.shape[0]):
                for j in range(grid.shape[1]):
                    v = grid[i, j]
                    if np.isnan(v):
                        text, colour = "–", "black"
                    else:
                        text = f"{v:.{digits}f}"
                        # dark text on the light (yellow-green) end of viridis
                        colour = "black" if (v - vmin) / (vmax - vmin) > 0.6 else "white"
                    ax.text(j, i, text, ha="center", va="center", fontsize=ANNOTATION_PT,
                            color=colour, gid="value")
            if m.default is not None:
                i, j = m.default
                ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, linewidth=2.0,
                                       edgecolor=DEFAULT_EDGE, gid=f"default:{alg}:{form}"))
            ax.set_xticks(range(len(m.column_values)),
                          [tick_label(v) for v in m.column_values], rotation=45)
            ax.set_yticks(range(len(m.row_values)), [tick_label(v) for v in m.row_values])
            ax.set_xlabel(m.column_name)
            ax.set_ylabel(m.row_name)
            ax.set_title(f"{algorithm_label(alg)}, {form}")
            style_axes(ax)
    if image is not None:
        bar = fig.colorbar(image, ax=list(np.ravel(axes)), location="right", shrink=0.8,
                           aspect=30)
        bar.set_label(f"{label} (outlined: the default setting)", fontsize=7.5)
        bar.ax.tick_params(labelsize=7.0)
    return fig
