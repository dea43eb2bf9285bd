"""Figures of an experiment's results: the paper's Fig. 3, reproduced honestly, and more.

Every function builds a `matplotlib.figure.Figure` directly (Agg canvas, no pyplot, nothing
global: figures are independent and garbage-collected like any object) and returns it; save it
with `save_figure`, which writes a PNG (300 dpi) and an SVG atomically.

Figures are sized for an IEEE column (3.5 in wide by default) with no text under 7 pt. Each
algorithm has one colour in every figure (`ALGORITHM_COLOURS`). Reward-field heat maps share one
grey ramp, so that trajectories (algorithm colours), ground users (red stars), the start (green
disc) and the destination (white square, black rim) stand out on them.

- `fig3a_returns`: Fig. 3(a), the accumulated reward (return) per episode: across seeds, the mean
  of each seed's trailing moving average and its 95 % t-interval, with the exact optimum return.
- `fig3_trajectories`: Fig. 3(b)/(c), each algorithm's greedy trajectory over the reward field,
  with visit counts and arrows so that loops and loitering show, beside the exact optimum.
- `qirl_policy_map`: QiRL's most probable action per state, shaded by its probability.

Artists carry a ``gid`` naming what they show (``mean:ALGORITHM``, ``band:ALGORITHM``,
``optimum``, ``reward-field``, ``users``, ``start``, ``destination``, ``trajectory:ALGORITHM``,
``visits``, ``loop``, ``loop-visits``, ``moves``, ``policy``), for the tests and for anyone
post-editing a figure.
"""

from __future__ import annotations

import io
import itertools
import json
import math
from collections import Counter
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import matplotlib as mpl
import numpy as np
import pandas as pd
from matplotlib import patheffects
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import LinearSegmentedColormap, Normalize
from matplotlib.figure import Figure
from matplotlib.image import AxesImage
from matplotlib.legend_handler import HandlerBase
from matplotlib.lines import Line2D
from matplotlib.patches import Rectangle
from matplotlib.text import Text
from matplotlib.ticker import MaxNLocator
from numpy.typing import ArrayLike, NDArray

from uavqirl.experiments.store import atomic_write_bytes
from uavqirl.model.mdp import ACTION_DELTAS
from uavqirl.model.scenario import Scenario
from uavqirl.reporting.statistics import t_quantile

__all__ = [
    "ALGORITHMS",
    "ALGORITHM_COLOURS",
    "ALGORITHM_LABELS",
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

ALGORITHMS: tuple[str, ...] = ("qirl", "qirl-grover", "qlearning-egreedy", "qlearning-boltzmann")
"""The learners, in the order figures and tables show them."""

# Okabe-Ito colours (colour-blind safe); the two QiRL forms share a hue family.
ALGORITHM_COLOURS: dict[str, str] = {
    "qirl": "#0072B2",
    "qirl-grover": "#56B4E9",
    "qlearning-egreedy": "#D55E00",
    "qlearning-boltzmann": "#CC79A7",
}
"""One colour per algorithm, in every figure."""
_EXTRA_COLOURS = ("#E69F00", "#009E73", "#F0E442", "#000000", "#999999")

ALGORITHM_LINESTYLES: dict[str, Any] = {"qirl-grover": (0, (1.5, 1.2))}
"""Line styles of Fig. 3(a) other than solid: the Grover form reproduces Algorithm 1 (often
exactly), so its line is dotted and drawn above QiRL's, and both stay visible where they
coincide."""

ALGORITHM_LABELS: dict[str, str] = {
    "qirl": "QiRL",
    "qirl-grover": "QiRL (Grover)",
    "qlearning-egreedy": "Q-learning, ε-greedy",
    "qlearning-boltzmann": "Q-learning, Boltzmann",
}
"""How figures and reports name the algorithms."""

COLUMN_WIDTH_IN = 3.5
"""IEEE single-column width (inches): the default figure width."""
MIN_FONT_PT = 7.0
"""No text in a figure is smaller than this (points)."""
_TICK_PT = 7.0
_LABEL_PT = 7.5
_TITLE_PT = 7.5
_ANNOTATION_PT = 7.0
_STROKE_PT = 1.6  # the white rim of visit labels

# Reward-field heat map: a light grey ramp (white-ish = lowest rate, mid grey = highest), light
# enough that coloured trajectories, red stars and black arrows stay visible on any cell.
HEATMAP_CMAP = LinearSegmentedColormap.from_list("uavqirl-field", ["#FAFAFA", "#8C8C8C"])
POLICY_CMAP = mpl.colormaps["viridis"]
VISIT_LABEL_SHIFT = 0.25
"""A visit-count label is this many cell heights above (even ix) or below (odd ix) the centre."""
_USER_COLOUR = "red"
_START_COLOUR = "#1AA31A"
_OPTIMUM_COLOUR = "black"


# ---------------------------------------------------------------------------------------------
# Small helpers shared with uavqirl.reporting.report
# ---------------------------------------------------------------------------------------------
def algorithm_colour(algorithm: str) -> str:
    """The fixed colour of an algorithm (unknown names get a stable colour of their own)."""
    if algorithm in ALGORITHM_COLOURS:
        return ALGORITHM_COLOURS[algorithm]
    index = sum(algorithm.encode()) % len(_EXTRA_COLOURS)
    return _EXTRA_COLOURS[index]


def algorithm_label(algorithm: str) -> str:
    """The display name of an algorithm (its id when unknown)."""
    return ALGORITHM_LABELS.get(algorithm, algorithm)


def ordered_algorithms(names: Iterable[str]) -> list[str]:
    """Algorithms in `ALGORITHMS` order, unknown ones after them, sorted."""
    present = set(names)
    known = [a for a in ALGORITHMS if a in present]
    return known + sorted(present - set(ALGORITHMS))


def as_frame(table: Any, columns: Sequence[str] = (), name: str = "table") -> pd.DataFrame:
    """A pandas DataFrame from a DataFrame, a pyarrow Table, a mapping of columns or records.

    Raises ValueError naming the missing columns if ``columns`` are not all present.
    """
    if isinstance(table, pd.DataFrame):
        frame = table
    elif hasattr(table, "to_pandas"):
        frame = table.to_pandas()
    else:
        frame = pd.DataFrame(table)
    missing = [c for c in columns if c not in frame.columns]
    if missing:
        raise ValueError(f"{name}: missing column(s) {', '.join(missing)} "
                         f"(has: {', '.join(map(str, frame.columns))})")
    return frame


def parse_json(value: Any) -> Any:
    """A JSON-string cell parsed (a cell already holding a list or array is returned as a list)."""
    if isinstance(value, str | bytes):
        return json.loads(value)
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value


def as_trajectory(value: Any) -> list[tuple[int, int]]:
    """A trajectory cell (JSON string or sequence of [ix, iy]) as a list of (ix, iy)."""
    cells = parse_json(value)
    return [(int(c[0]), int(c[1])) for c in cells]


def save_figure(fig: Figure, path_without_suffix: str | Path, dpi: int = 300
                ) -> tuple[Path, Path]:
    """Save ``fig`` as ``PATH.png`` (``dpi``, default 300) and ``PATH.svg``, each atomically
    (`uavqirl.experiments.store.atomic_write_bytes`: a temporary file beside it, then os.replace).

    The suffixes are appended (``fig3.env1`` gives ``fig3.env1.png``). Returns both paths.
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


def _new_figure(width_in: float, height_in: float) -> Figure:
    fig = Figure(figsize=(width_in, height_in), layout="constrained")
    FigureCanvasAgg(fig)  # an Agg canvas of its own: no pyplot, no global figure manager
    return fig


def _style(ax: Axes) -> None:
    ax.tick_params(labelsize=_TICK_PT, length=2.5, pad=1.5)
    ax.xaxis.label.set_fontsize(_LABEL_PT)
    ax.yaxis.label.set_fontsize(_LABEL_PT)
    ax.title.set_fontsize(_TITLE_PT)
    # the offset text ("1e6") of a scalar axis
    ax.xaxis.get_offset_text().set_fontsize(_TICK_PT)
    ax.yaxis.get_offset_text().set_fontsize(_TICK_PT)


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


# ---------------------------------------------------------------------------------------------
# Fig. 3(a): accumulated reward per episode
# ---------------------------------------------------------------------------------------------
def fig3a_returns(episodes: Any, optima: Any, *, smoothing: int = 20, confidence: float = 0.95,
                  width_in: float = COLUMN_WIDTH_IN, height_in: float | None = None) -> Figure:
    """Fig. 3(a): the return of each training episode, one panel per scenario x formulation.

    Rows are scenarios, columns formulations. Per algorithm: the mean over seeds of each seed's
    trailing moving average of ``smoothing`` episodes (default 20; 1 = no smoothing), and a band
    of its ``confidence`` (default 95 %) t-interval across seeds, mean +- t_{n-1} s / sqrt(n)
    (`mean_ci_by_episode`; no band where fewer than 2 seeds have the episode). The dashed black
    line is the exact optimum return of the panel's formulation (``optima.optimum_return``).
    Returns are behaviour-policy returns (exploration included), in physical units: the sum over
    the episode's steps of the rewards in bit/s, arrival bonus included.
    """
    ep = as_frame(episodes, ("algorithm", "scenario", "formulation", "seed", "episode", "return"),
                  "episodes")
    opt = as_frame(optima, ("scenario", "formulation", "optimum_return"), "optima")
    scenarios = sorted(ep["scenario"].unique())
    present = set(ep["formulation"].unique())  # unique() first: fast on Arrow-backed strings
    formulations = [f for f in ("paper", "arrive") if f in present]
    formulations += sorted(present - set(formulations))
    nrows, ncols = len(scenarios), len(formulations)
    if nrows == 0:
        raise ValueError("episodes: no rows to plot")
    height = height_in if height_in is not None else 0.55 + 1.45 * nrows
    fig = _new_figure(width_in, height)
    axes = fig.subplots(nrows, ncols, squeeze=False, sharex=True)
    algorithms = ordered_algorithms(ep["algorithm"].unique())
    # One pass over the rows (a boolean mask per panel and algorithm scans them all each time).
    groups = dict(iter(ep[["algorithm", "scenario", "formulation", "seed", "episode", "return"]]
                       .groupby(["scenario", "formulation", "algorithm"], sort=False)))
    for r, scenario in enumerate(scenarios):
        for c, formulation in enumerate(formulations):
            ax = axes[r][c]
            for algorithm in algorithms:
                rows = groups.get((scenario, formulation, algorithm))
                if rows is None or rows.empty:
                    continue
                stats = mean_ci_by_episode(rows, smoothing, confidence)
                x = stats.index.to_numpy(dtype=np.float64)
                colour = algorithm_colour(algorithm)
                style = ALGORITHM_LINESTYLES.get(algorithm, "-")
                (line,) = ax.plot(x, stats["mean"].to_numpy(), color=colour, ls=style,
                                  lw=0.9, label=algorithm_label(algorithm),
                                  zorder=3.5 if style != "-" else 3)
                line.set_gid(f"mean:{algorithm}")
                ok = np.isfinite(stats["half_width"].to_numpy())
                if ok.any():
                    m = stats["mean"].to_numpy()
                    h = stats["half_width"].to_numpy()
                    band = ax.fill_between(x, m - h, m + h, where=ok, color=colour, alpha=0.22,
                                           lw=0, zorder=2)
                    band.set_gid(f"band:{algorithm}")
            ref = opt[(opt["scenario"] == scenario) & (opt["formulation"] == formulation)]
            if not ref.empty:
                line = ax.axhline(float(ref["optimum_return"].iloc[0]), color=_OPTIMUM_COLOUR,
                                  ls=(0, (4, 2)), lw=0.9, label="exact optimum", zorder=4)
                line.set_gid("optimum")
            ax.set_title(f"{scenario}, {formulation}", pad=2)
            ax.yaxis.set_major_locator(MaxNLocator(5))
            ax.xaxis.set_major_locator(MaxNLocator(4, integer=True))
            ax.grid(True, lw=0.3, alpha=0.5)
            if r == nrows - 1:
                ax.set_xlabel("episode")
            if c == 0:
                ax.set_ylabel("return (bit/s × steps)")
            _style(ax)
    handles, labels = _unique_legend(axes)
    smooth_note = f"mean of {smoothing}-episode moving averages" if smoothing > 1 else "mean"
    fig.legend(handles, labels, loc="outside upper center", ncols=2, fontsize=_TICK_PT,
               frameon=False, handlelength=1.6, columnspacing=1.0,
               title=f"{smooth_note} over seeds, {confidence:.0%} t-interval band",
               title_fontsize=_TICK_PT)
    return fig


def _unique_legend(axes: Any) -> tuple[list[Any], list[str]]:
    seen: dict[str, Any] = {}
    for ax in np.ravel(axes):
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            seen.setdefault(label, handle)
    optimum = seen.pop("exact optimum", None)
    labels = list(seen)
    handles = [seen[k] for k in labels]
    if optimum is not None:
        handles.append(optimum)
        labels.append("exact optimum")
    return handles, labels


# ---------------------------------------------------------------------------------------------
# The reward field and the markers every map shares
# ---------------------------------------------------------------------------------------------
def _extent(scenario: Scenario) -> tuple[float, float, float, float]:
    return (scenario.x_m[0], scenario.x_m[1], scenario.y_m[0], scenario.y_m[1])


def _draw_field(ax: Axes, scenario: Scenario, norm: Normalize) -> AxesImage:
    # reward_field() is [ix][iy]; an image is [row = y][column = x], hence the transpose.
    image = ax.imshow(scenario.reward_field().T, origin="lower", extent=_extent(scenario),
                      cmap=HEATMAP_CMAP, norm=norm, interpolation="nearest", zorder=0)
    image.set_gid("reward-field")
    ax.set_xlim(scenario.x_m)
    ax.set_ylim(scenario.y_m)
    ax.set_aspect("equal")
    ax.xaxis.set_major_locator(MaxNLocator(4))
    ax.yaxis.set_major_locator(MaxNLocator(4))
    return image


def _draw_markers(ax: Axes, scenario: Scenario) -> None:
    ux = [u.position_m[0] for u in scenario.users]
    uy = [u.position_m[1] for u in scenario.users]
    (users,) = ax.plot(ux, uy, ls="none", marker="*", ms=7, color=_USER_COLOUR, mec="darkred",
                       mew=0.4, label="ground user", zorder=6, clip_on=True)
    users.set_gid("users")
    sx, sy = scenario.cell_centre_m(scenario.start_cell)
    (start,) = ax.plot([sx], [sy], ls="none", marker="o", ms=5.5, color=_START_COLOUR,
                       mec="black", mew=0.6, label="start", zorder=7)
    start.set_gid("start")
    dx, dy = scenario.cell_centre_m(scenario.destination_cell)
    (dest,) = ax.plot([dx], [dy], ls="none", marker="s", ms=5.5, mfc="white", mec="black",
                      mew=1.0, label="destination", zorder=7)
    dest.set_gid("destination")


def _field_norm(scenario: Scenario) -> Normalize:
    field = scenario.reward_field()
    lo, hi = float(field.min()), float(field.max())
    return Normalize(lo, hi if hi > lo else lo + 1.0)


def _colourbar(fig: Figure, image: AxesImage, axes: Any, label: str) -> None:
    bar = fig.colorbar(image, ax=list(np.ravel(axes)), location="bottom", shrink=0.8,
                       aspect=35, pad=0.02)
    bar.set_label(label, fontsize=_LABEL_PT)
    bar.ax.tick_params(labelsize=_TICK_PT, length=2)
    bar.ax.xaxis.get_offset_text().set_fontsize(_TICK_PT)
    bar.formatter.set_useMathText(True)  # type: ignore[attr-defined]
    bar.ax.xaxis.set_major_locator(MaxNLocator(4))


# ---------------------------------------------------------------------------------------------
# Fig. 3(b)/(c): trajectories
# ---------------------------------------------------------------------------------------------
def representative_run(runs: pd.DataFrame) -> pd.Series:
    """The run of median final quality among one algorithm's seeds (the lower median of an even
    count; equal qualities ordered by seed)."""
    ordered = runs.assign(_q=runs["quality"].astype(float)).sort_values(["_q", "seed"])
    return ordered.iloc[(len(ordered) - 1) // 2].drop(labels="_q")


def _draw_trajectory(ax: Axes, scenario: Scenario, trajectory: Sequence[tuple[int, int]],
                     colour: str, gid: str, cell_pt: float = 9.0) -> tuple[bool, bool]:
    """The trajectory, its moves and its visit counts (`_draw_visits`) on ``ax``; returns
    whether a cell's count and whether a loop box were drawn."""
    centres = np.array([scenario.cell_centre_m(c) for c in trajectory], dtype=np.float64)
    (line,) = ax.plot(centres[:, 0], centres[:, 1], color=colour, lw=1.3, zorder=3,
                      solid_joinstyle="round", solid_capstyle="round")
    line.set_gid(gid)
    w, h = scenario.cell_size_m
    # One arrow per distinct directed move, at the middle of its segment and shifted to the right
    # of its direction, so that a -> b and b -> a (a loop) show as two opposite arrows.
    moves = list(dict.fromkeys((a, b) for a, b in itertools.pairwise(trajectory) if a != b))
    if moves:
        xy = []
        uv = []
        for a, b in moves:
            (ax_, ay_), (bx_, by_) = scenario.cell_centre_m(a), scenario.cell_centre_m(b)
            ux, uy = (b[0] - a[0]), (b[1] - a[1])
            mx, my = (ax_ + bx_) / 2 + 0.18 * w * uy, (ay_ + by_) / 2 - 0.18 * h * ux
            xy.append((mx - 0.2 * w * ux, my - 0.2 * h * uy))
            uv.append((0.4 * w * ux, 0.4 * h * uy))
        p, q = np.array(xy), np.array(uv)
        arrows = ax.quiver(p[:, 0], p[:, 1], q[:, 0], q[:, 1], color=colour, angles="xy",
                           scale_units="xy", scale=1.0, width=0.012, headwidth=4.0,
                           headlength=4.0, headaxislength=3.5, zorder=4, edgecolor="black",
                           linewidth=0.2)
        arrows.set_gid("moves")
    return _draw_visits(ax, scenario, trajectory, cell_pt)


def _cell_groups(cells: Iterable[tuple[int, int]]) -> list[list[tuple[int, int]]]:
    """The cells grouped into 8-connected components (cells that touch, diagonals included),
    each sorted, the groups in order of their first cell."""
    left = set(cells)
    groups = []
    for first in sorted(left):
        if first not in left:
            continue
        left.discard(first)
        group, frontier = [first], [first]
        while frontier:
            cx, cy = frontier.pop()
            for dx, dy in itertools.product((-1, 0, 1), repeat=2):
                c = (cx + dx, cy + dy)
                if c in left:
                    left.discard(c)
                    group.append(c)
                    frontier.append(c)
        groups.append(sorted(group))
    return groups


def _label_size_cells(text: str, cell_pt: float) -> tuple[float, float]:
    """A conservative (width, height) of a visit label, in cells: DejaVu Sans digits advance
    0.64 em and stand 0.73 em tall; the white rim adds its width."""
    width_pt = len(text) * 0.64 * _ANNOTATION_PT + _STROKE_PT
    height_pt = 0.73 * _ANNOTATION_PT + _STROKE_PT
    return width_pt / cell_pt, height_pt / cell_pt


def _draw_visits(ax: Axes, scenario: Scenario, trajectory: Sequence[tuple[int, int]],
                 cell_pt: float) -> tuple[bool, bool]:
    """Visit counts of the cells a trajectory is in more than once (start included; a rebound
    repeats the cell). Returns whether a cell's count and whether a loop box were drawn.

    Repeated cells that touch (diagonals included) form a group. A group whose labels fit
    shows each cell's count in the cell (gid ``visits``): in the upper half of cells with an
    even ix, the lower half of the others, so that side-by-side labels do not overlap; in the
    top and bottom rows both move away from the edge. A group of several cells whose labels
    would overlap, or would be wider than a cell (a loop flown hundreds of times, on cells
    ``cell_pt`` points wide), is outlined instead by a dashed box (gid ``loop``) with one label
    beside it (gid ``loop-visits``): ``N×`` (each of its cells visited N times) or ``N–M×``
    (between N and M times).
    """
    counts = {c: n for c, n in Counter(trajectory).items() if n > 1}
    if not counts:
        return False, False
    stroke = [patheffects.withStroke(linewidth=_STROKE_PT, foreground="white")]
    n1, n2 = scenario.cells
    w, h = scenario.cell_size_m
    x0_m, y0_m = scenario.x_m[0], scenario.y_m[0]
    top = n2 - 1
    markers = [((u.position_m[0] - x0_m) / w, (u.position_m[1] - y0_m) / h)
               for u in scenario.users]  # in cell units, like the labels
    markers += [(c[0] + 0.5, c[1] + 0.5) for c in (scenario.start_cell,
                                                   scenario.destination_cell)]
    labelled = boxed = False
    for group in _cell_groups(counts):
        spots = {}  # cell -> label centre in cell units
        for cell in group:
            edge = -0.15 if cell[1] == top and top > 0 else 0.15 if cell[1] == 0 and top > 0 \
                else 0.0
            up = 1 if cell[0] % 2 == 0 else -1
            spots[cell] = (cell[0] + 0.5, cell[1] + 0.5 + VISIT_LABEL_SHIFT * up + edge)
        sizes = {c: _label_size_cells(str(counts[c]), cell_pt) for c in group}
        clash = any(abs(spots[a][0] - spots[b][0]) < (sizes[a][0] + sizes[b][0]) / 2
                    and abs(spots[a][1] - spots[b][1]) < (sizes[a][1] + sizes[b][1]) / 2
                    for a, b in itertools.combinations(group, 2))
        # labels wider than a cell would hide the loop they count: box it too
        wide = len(group) > 1 and max(w for w, _ in sizes.values()) > 1.0
        if not (clash or wide):
            labelled = True
            for cell in group:
                x, y = spots[cell]
                text = ax.text(x0_m + x * w, y0_m + y * h, str(counts[cell]),
                               fontsize=_ANNOTATION_PT, color="black", ha="center",
                               va="center", zorder=8, path_effects=stroke)
                text.set_gid("visits")
            continue
        boxed = True
        gx0, gx1 = min(c[0] for c in group), max(c[0] for c in group) + 1
        gy0, gy1 = min(c[1] for c in group), max(c[1] for c in group) + 1
        inset = 0.06
        box = Rectangle((x0_m + (gx0 + inset) * w, y0_m + (gy0 + inset) * h),
                        (gx1 - gx0 - 2 * inset) * w, (gy1 - gy0 - 2 * inset) * h, fill=False,
                        edgecolor="black", lw=0.8, ls=(0, (2.5, 1.5)), zorder=7)
        box.set_gid("loop")
        ax.add_patch(box)
        lo, hi = min(counts[c] for c in group), max(counts[c] for c in group)
        label = f"{lo}×" if lo == hi else f"{lo}–{hi}×"
        lw_, lh_ = _label_size_cells(label, cell_pt)
        x = min(max((gx0 + gx1) / 2, lw_ / 2), n1 - lw_ / 2)
        # above the box or below it, where there is room, preferring a side whose label
        # covers no marker (ground user, start, destination); else inside the box's top edge
        sides = [y for y, room in ((gy1 + lh_ / 2, gy1 + lh_ <= n2),
                                   (gy0 - lh_ / 2, gy0 - lh_ >= 0)) if room]
        free = [y for y in sides if not any(abs(mx - x) < lw_ / 2 + 0.3
                                            and abs(my - y) < lh_ / 2 + 0.3
                                            for mx, my in markers)]
        y = (free or sides or [gy1 - lh_ / 2])[0]
        text = ax.text(x0_m + x * w, y0_m + y * h, label, fontsize=_ANNOTATION_PT,
                       color="black", ha="center", va="center", zorder=8, path_effects=stroke)
        text.set_gid("loop-visits")
    return labelled, boxed


class _VisitsKey:
    """The legend key of the visit counts (drawn by `_VisitsKeyHandler`)."""


class _VisitsKeyHandler(HandlerBase):
    """Draws a visit count's legend key as the counts are drawn: a number with a white rim
    (plain text: a ``$7$`` marker would need a mathtext parse at every render)."""

    def create_artists(self, legend: Any, orig_handle: Any, xdescent: float, ydescent: float,
                       width: float, height: float, fontsize: float, trans: Any) -> list[Any]:
        text = Text(width / 2 - xdescent, height / 2 - ydescent, "7", ha="center",
                    va="center", fontsize=_ANNOTATION_PT, color="black", transform=trans,
                    path_effects=[patheffects.withStroke(linewidth=_STROKE_PT,
                                                         foreground="white")])
        return [text]


_VISITS_KEY_HANDLER: dict[Any, Any] = {_VisitsKey: _VisitsKeyHandler()}


def fig3_trajectories(scenario: Scenario, runs: Any,
                      optimum_trajectory: Sequence[Sequence[int]] | str, *,
                      optimum_label: str = "exact optimum", seed: int | None = None,
                      width_in: float = COLUMN_WIDTH_IN, ncols: int = 2) -> Figure:
    """Fig. 3(b)/(c): each algorithm's greedy trajectory over the reward field, and the optimum.

    ``runs`` holds the runs table's rows of one scenario and formulation. Per algorithm one
    panel shows one run: the seed ``seed`` if given, else the run of median final quality
    (`representative_run`); its title gives the seed, the quality, the steps and whether it
    arrives, and how many of the algorithm's seeds arrive. The last panel shows
    ``optimum_trajectory`` (a list of [ix, iy] or its JSON), titled ``optimum_label``.

    On each panel: the sum rate per cell (bit/s, shared colour bar), the ground users (red stars),
    the start (green disc) and the destination (white square), the trajectory through the cell
    centres, one arrow per distinct directed move, and the number of visits of every cell visited
    more than once (loitering and loops show as counts): in the cell, or, for touching cells
    whose labels would overlap or outgrow their cells (a loop flown hundreds of times), once
    beside a dashed box around them (`_draw_visits`).
    """
    table = as_frame(runs, ("algorithm", "seed", "quality", "reached", "trajectory"), "runs")
    algorithms = ordered_algorithms(table["algorithm"].unique())
    panels: list[tuple[str, str, str, list[tuple[int, int]]]] = []
    for algorithm in algorithms:
        rows = table[table["algorithm"] == algorithm]
        if seed is not None:
            chosen = rows[rows["seed"] == seed]
            if chosen.empty:
                raise ValueError(f"runs: no run of {algorithm} with seed {seed}")
            run = chosen.iloc[0]
        else:
            run = representative_run(rows)
        trajectory = as_trajectory(run["trajectory"])
        arrived = int(rows["reached"].astype(bool).sum())
        title = (f"{algorithm_label(algorithm)}\n"
                 f"seed {int(run['seed'])}: q = {float(run['quality']):.2f}, "
                 f"{len(trajectory) - 1} steps\n"
                 f"arrives: {'yes' if bool(run['reached']) else 'no'} "
                 f"({arrived}/{len(rows)} seeds)")
        panels.append((f"trajectory:{algorithm}", algorithm_colour(algorithm), title, trajectory))
    optimum = as_trajectory(optimum_trajectory)
    arrives = optimum[-1] == scenario.destination_cell
    panels.append(("trajectory:optimum", _OPTIMUM_COLOUR,
                   f"{optimum_label}\n{len(optimum) - 1} steps\n"
                   f"arrives: {'yes' if arrives else 'no'}", optimum))

    ncols = max(1, min(ncols, len(panels)))
    nrows = math.ceil(len(panels) / ncols)
    panel_in = (width_in - 0.45) / ncols
    fig = _new_figure(width_in, 0.75 + nrows * (panel_in + 0.3))
    axes = fig.subplots(nrows, ncols, squeeze=False, sharex=True, sharey=True)
    norm = _field_norm(scenario)
    # A cell's size on the page, in points (conservative: the laid-out panel is about 0.8 of
    # the planned width), to tell whether the visit labels of touching cells fit.
    span_m = max(scenario.x_m[1] - scenario.x_m[0], scenario.y_m[1] - scenario.y_m[0])
    cell_pt = 0.8 * panel_in * 72.0 * min(scenario.cell_size_m) / span_m
    image = None
    labelled = boxed = False
    for i, ax in enumerate(np.ravel(axes)):
        if i >= len(panels):
            ax.set_axis_off()
            continue
        gid, colour, title, trajectory = panels[i]
        image = _draw_field(ax, scenario, norm)
        shown = _draw_trajectory(ax, scenario, trajectory, colour, gid, cell_pt)
        labelled, boxed = labelled or shown[0], boxed or shown[1]
        _draw_markers(ax, scenario)
        ax.set_title(title, pad=2, linespacing=1.1)
        if i % ncols == 0:
            ax.set_ylabel("y (m)")
        if i // ncols == nrows - 1 or i + ncols >= len(panels):
            ax.set_xlabel("x (m)")
            ax.tick_params(labelbottom=True)
        _style(ax)
    assert image is not None  # at least the optimum's panel exists
    _colourbar(fig, image, [ax for ax in np.ravel(axes) if ax.axison], "sum rate R (bit/s)")
    handles: list[Any] = [
               Line2D([], [], ls="none", marker="*", ms=7, color=_USER_COLOUR, mec="darkred",
                      mew=0.4),
               Line2D([], [], ls="none", marker="o", ms=5.5, color=_START_COLOUR, mec="black",
                      mew=0.6),
               Line2D([], [], ls="none", marker="s", ms=5.5, mfc="white", mec="black", mew=1.0)]
    labels = ["ground user", "start", "destination"]
    if labelled:
        handles.append(_VisitsKey())
        labels.append("visits of a cell\n(if more than one)")
    if boxed:
        handles.append(Rectangle((0, 0), 1, 1, fill=False, edgecolor="black", lw=0.8,
                                 ls=(0, (2.5, 1.5))))
        labels.append("loop: each of its cells\nvisited N× (or N–M×)")
    title = f"{scenario.name}\ngreedy trajectories"
    spare = [ax for ax in np.ravel(axes) if not ax.axison]
    if spare:  # the legend fills the empty panel
        spare[0].legend(handles, labels, loc="center", fontsize=_TICK_PT, frameon=False,
                        title=title, title_fontsize=_LABEL_PT, handletextpad=0.4,
                        labelspacing=0.7, handler_map=_VISITS_KEY_HANDLER)
    else:
        fig.legend(handles, labels, loc="outside upper center", ncols=2, fontsize=_TICK_PT,
                   frameon=False, handletextpad=0.3, title=title.replace("\n", ": "),
                   title_fontsize=_TICK_PT, handler_map=_VISITS_KEY_HANDLER)
    return fig


# ---------------------------------------------------------------------------------------------
# QiRL's policy
# ---------------------------------------------------------------------------------------------
def qirl_policy_map(scenario: Scenario, probabilities: ArrayLike, formulation: str, *,
                    title: str | None = None, width_in: float = COLUMN_WIDTH_IN) -> Figure:
    """QiRL's most probable action in each state, as an arrow coloured by its probability.

    ``probabilities`` is the (n_states, 4) table of action probabilities, row ``ix * N2 + iy``
    for a cell under ``paper`` (N1 N2 rows); under ``arrive`` 2 N1 N2 rows, the outbound states
    first, then the homebound ones (`uavqirl.model.mdp`), drawn as two panels. Actions: 0 +y, 1 -y,
    2 -x, 3 +x; ties go to the lowest action (as the greedy rollout does). No arrow is drawn on
    the destination, where the episode ends.
    """
    p = np.asarray(probabilities, dtype=np.float64)
    n = scenario.n_cells
    expected = {"paper": n, "arrive": 2 * n}
    if formulation not in expected:
        raise ValueError(f"formulation = {formulation!r}: must be 'paper' or 'arrive'")
    if p.ndim != 2 or p.shape != (expected[formulation], 4):
        raise ValueError(f"probabilities: shape {p.shape}, expected "
                         f"({expected[formulation]}, 4) under {formulation!r}")
    parts = ([("", p)] if formulation == "paper" else
             [("outbound (slack > 1)", p[:n]), ("homebound (slack ≤ 1)", p[n:])])
    ncols = len(parts)
    panel_in = (width_in - 0.4) / ncols
    fig = _new_figure(width_in, 1.45 + panel_in)
    axes = fig.subplots(1, ncols, squeeze=False, sharey=True)
    norm = _field_norm(scenario)
    pnorm = Normalize(0.25, 1.0)
    n2 = scenario.cells[1]
    w, h = scenario.cell_size_m
    deltas = np.array(ACTION_DELTAS, dtype=np.float64)
    destination = scenario.flat(scenario.destination_cell)
    quiver = None
    for ax, (label, table) in zip(axes[0], parts, strict=True):
        field_image = _draw_field(ax, scenario, norm)
        best = np.argmax(table, axis=1)
        keep = np.arange(n) != destination
        flat = np.arange(n)[keep]
        ix, iy = np.divmod(flat, n2)
        x = scenario.x_m[0] + (ix + 0.5) * w
        y = scenario.y_m[0] + (iy + 0.5) * h
        u = deltas[best[keep], 0] * 0.7 * w
        v = deltas[best[keep], 1] * 0.7 * h
        colours = table[keep, best[keep]]
        quiver = ax.quiver(x, y, u, v, colours, cmap=POLICY_CMAP, norm=pnorm, pivot="middle",
                           angles="xy", scale_units="xy", scale=1.0, width=0.014,
                           headwidth=3.5, headlength=3.5, headaxislength=3.0, zorder=5,
                           edgecolor="black", linewidth=0.25)
        quiver.set_gid("policy")
        _draw_markers(ax, scenario)
        if label:
            ax.set_title(label, pad=2)
        ax.set_xlabel("x (m)")
        _style(ax)
    axes[0][0].set_ylabel("y (m)")
    assert quiver is not None
    bar = fig.colorbar(quiver, ax=list(axes[0]), location="bottom", shrink=0.8, aspect=35,
                       pad=0.02)
    bar.set_label("probability of the most probable action", fontsize=_LABEL_PT)
    bar.ax.tick_params(labelsize=_TICK_PT, length=2)
    field_bar = fig.colorbar(field_image, ax=list(axes[0]), location="bottom", shrink=0.8,
                             aspect=35, pad=0.01)
    field_bar.set_label("sum rate R (bit/s)", fontsize=_LABEL_PT)
    field_bar.ax.tick_params(labelsize=_TICK_PT, length=2)
    field_bar.ax.xaxis.set_major_locator(MaxNLocator(4))
    fig.suptitle(title if title is not None else
                 f"{scenario.name}, {formulation}: QiRL's most probable action",
                 fontsize=_TITLE_PT)
    return fig
