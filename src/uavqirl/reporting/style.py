"""The figures' common ground: each algorithm's name, colour and order; sizes, fonts, saving.

The learners' registry (`uavqirl.agents.ALGORITHMS`) is the one source of what an algorithm is
called and how it looks: its order (registration order) is the order of every figure and
table (`ordered_algorithms`), a learner's ``label`` names it (`algorithm_label`) and its
``colour`` draws it in every figure (`algorithm_colour`; the built-in learners use Okabe-Ito
colours, colour-blind safe, the two QiRL forms one hue family). A learner that sets neither,
and a name the registry lacks (results of a learner not imported here), is named by its id
and gets a stable colour of `EXTRA_COLOURS`.

Figures are sized for an IEEE column (`COLUMN_WIDTH_IN`) with no text under `MIN_FONT_PT`;
`new_figure` makes one on an Agg canvas of its own (no pyplot, nothing global) and
`save_figure` writes it as PNG and SVG, atomically.
"""

from __future__ import annotations

import io
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import matplotlib as mpl
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import LinearSegmentedColormap
from matplotlib.figure import Figure

from uavqirl.experiments.storage.store import atomic_write_bytes

if TYPE_CHECKING:
    from uavqirl.agents.base import Agent

__all__ = [
    "ALGORITHM_LINESTYLES",
    "ANNOTATION_PT",
    "COLUMN_WIDTH_IN",
    "DOUBLE_COLUMN_WIDTH_IN",
    "EXTRA_COLOURS",
    "HEATMAP_CMAP",
    "LABEL_PT",
    "LOOP_COLOUR",
    "MIN_FONT_PT",
    "NOT_VISITED_COLOUR",
    "OPTIMUM_COLOUR",
    "POLICY_CMAP",
    "START_COLOUR",
    "STROKE_PT",
    "THRESHOLD_COLOUR",
    "TICK_PT",
    "TITLE_PT",
    "USER_COLOUR",
    "USER_NUMBER_COLOUR",
    "VISITS_CMAP",
    "VISIT_LABEL_SHIFT",
    "algorithm_colour",
    "algorithm_label",
    "new_figure",
    "ordered_algorithms",
    "save_figure",
    "style_axes",
]

EXTRA_COLOURS = ("#E69F00", "#009E73", "#F0E442", "#000000", "#999999")
"""Colours of the algorithms that set none (Okabe-Ito's others), picked by name."""

ALGORITHM_LINESTYLES: dict[str, Any] = {"qirl-grover": (0, (1.5, 1.2))}
"""Line styles of Fig. 3(a) other than solid: the Grover form reproduces Algorithm 1 (often
exactly), so its line is dotted and drawn above QiRL's, and both stay visible where they
coincide."""

COLUMN_WIDTH_IN = 3.5
"""IEEE single-column width (inches): the default figure width."""
DOUBLE_COLUMN_WIDTH_IN = 7.16
"""IEEE double-column (page) width (inches): the trajectories beside their visit maps."""
MIN_FONT_PT = 7.0
"""No text in a figure is smaller than this (points)."""
TICK_PT = 7.0
"""Tick labels, legends and colour-bar ticks (points)."""
LABEL_PT = 7.5
"""Axis labels (points)."""
TITLE_PT = 7.5
"""Panel titles (points)."""
ANNOTATION_PT = 7.0
"""Visit counts on the maps (points)."""
STROKE_PT = 1.6
"""The white rim of visit labels (points)."""

# Reward-field heat map: a light grey ramp (white-ish = lowest rate, mid grey = highest), light
# enough that coloured trajectories, red stars and black arrows stay visible on any cell.
HEATMAP_CMAP = LinearSegmentedColormap.from_list("uavqirl-field", ["#FAFAFA", "#8C8C8C"])
POLICY_CMAP = mpl.colormaps["viridis"]
VISIT_LABEL_SHIFT = 0.25
"""A visit-count label is this many cell heights above (even ix) or below (odd ix) the centre."""
USER_COLOUR = "red"
"""Ground users' stars."""
USER_NUMBER_COLOUR = "darkred"
"""Ground users' numbers (1..K, the scenario's order), beside their stars."""
VISITS_CMAP = LinearSegmentedColormap.from_list("uavqirl-visits", ["#FFFFFF", "#3B1C6B"])
"""Visit maps: the share of seeds whose greedy trajectory visits a cell (white = none)."""
NOT_VISITED_COLOUR = "#B0B0B0"
"""Policy maps: a state the learner never acted from (its row is the untrained one)."""
START_COLOUR = "#1AA31A"
"""The start's disc."""
OPTIMUM_COLOUR = "black"
"""The exact optimum: its line in Fig. 3(a), its trajectory on the maps."""
LOOP_COLOUR = "#555555"
"""Fig. 3(a) under ``paper``: the return of the best two-cell loop."""
THRESHOLD_COLOUR = "#777777"
"""The convergence threshold's line (quality or return over the optimum)."""


def _registry() -> Mapping[str, type[Agent]]:
    # Imported when first needed: the learners' compiled kernels are no figure's business.
    from uavqirl.agents import ALGORITHMS

    return ALGORITHMS


def algorithm_colour(algorithm: str) -> str:
    """The fixed colour of an algorithm: its learner's ``colour``, else a stable extra one."""
    spec = _registry().get(algorithm)
    if spec is not None and spec.colour:
        return spec.colour
    return EXTRA_COLOURS[sum(algorithm.encode()) % len(EXTRA_COLOURS)]


def algorithm_label(algorithm: str) -> str:
    """The display name of an algorithm: its learner's ``label``, else its id."""
    spec = _registry().get(algorithm)
    return spec.label if spec is not None and spec.label else algorithm


def ordered_algorithms(names: Iterable[str]) -> list[str]:
    """Algorithms in the registry's order, names it lacks after them, sorted."""
    present = set(names)
    registered = list(_registry())
    return [a for a in registered if a in present] + sorted(present - set(registered))


def save_figure(fig: Figure, path_without_suffix: str | Path, dpi: int = 300
                ) -> tuple[Path, Path]:
    """Save ``fig`` as ``PATH.png`` (``dpi``, default 300) and ``PATH.svg``, each atomically.

    Each file is written by `uavqirl.experiments.storage.store.atomic_write_bytes` (a temporary file
    beside it, then os.replace). The suffixes are appended (``fig3.env1`` gives
    ``fig3.env1.png``). Returns both paths.
    """
    base = str(path_without_suffix)
    paths = []
    engine = fig.get_layout_engine()
    try:
        for fmt, meta in (("png", {"Software": None}), ("svg", {"Date": None})):
            buffer = io.BytesIO()  # rendered whole first: a failed render touches no file
            fig.savefig(buffer, format=fmt, dpi=dpi, metadata=meta)
            path = Path(f"{base}.{fmt}")
            atomic_write_bytes(path, buffer.getvalue())
            paths.append(path)
            if engine is not None:
                # The layout is laid out once, by the PNG's render (positions are fractions of
                # the figure, the same at any dpi): the SVG reuses it (saves a third of the time).
                fig.set_layout_engine("none")
    finally:
        if engine is not None:
            fig.set_layout_engine(engine)
    return paths[0], paths[1]


def new_figure(width_in: float, height_in: float) -> Figure:
    """A figure of that size (inches), constrained layout, on an Agg canvas of its own."""
    fig = Figure(figsize=(width_in, height_in), layout="constrained")
    FigureCanvasAgg(fig)  # an Agg canvas of its own: no pyplot, no global figure manager
    return fig


def style_axes(ax: Axes) -> None:
    """The fonts of an axes' ticks, labels, title and offset texts (`TICK_PT`, `LABEL_PT`)."""
    ax.tick_params(labelsize=TICK_PT, length=2.5, pad=1.5)
    ax.xaxis.label.set_fontsize(LABEL_PT)
    ax.yaxis.label.set_fontsize(LABEL_PT)
    ax.title.set_fontsize(TITLE_PT)
    # the offset text ("1e6") of a scalar axis
    ax.xaxis.get_offset_text().set_fontsize(TICK_PT)
    ax.yaxis.get_offset_text().set_fontsize(TICK_PT)
