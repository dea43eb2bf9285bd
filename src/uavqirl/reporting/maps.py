"""Maps over the reward field: Fig. 3(b)/(c)'s trajectories and QiRL's policy.

Reward-field heat maps share one grey ramp (`uavqirl.reporting.style.HEATMAP_CMAP`), so that
trajectories (algorithm colours), ground users (red stars), the start (green disc) and the
destination (white square, black rim) stand out on them.

- `fig3_trajectories`: each algorithm's greedy trajectory (`representative_run`) over the
  reward field, with visit counts and arrows so that loops and loitering show, beside the
  exact optimum.
- `qirl_policy_map`: QiRL's most probable action per state, shaded by its probability.

Artists carry a ``gid``: ``reward-field``, ``users``, ``start``, ``destination``,
``trajectory:ALGORITHM``, ``visits``, ``loop``, ``loop-visits``, ``moves``, ``policy``.
"""

from __future__ import annotations

import itertools
import math
from collections import Counter
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
import pandas as pd
from matplotlib import patheffects
from matplotlib.axes import Axes
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.image import AxesImage
from matplotlib.legend_handler import HandlerBase
from matplotlib.lines import Line2D
from matplotlib.patches import Rectangle
from matplotlib.text import Text
from matplotlib.ticker import MaxNLocator
from numpy.typing import ArrayLike

from uavqirl.model.mdp import ACTION_DELTAS
from uavqirl.model.scenario import Scenario
from uavqirl.reporting.frames import as_frame, as_trajectory
from uavqirl.reporting.style import (
    ANNOTATION_PT,
    COLUMN_WIDTH_IN,
    HEATMAP_CMAP,
    LABEL_PT,
    OPTIMUM_COLOUR,
    POLICY_CMAP,
    START_COLOUR,
    STROKE_PT,
    TICK_PT,
    TITLE_PT,
    USER_COLOUR,
    VISIT_LABEL_SHIFT,
    algorithm_colour,
    algorithm_label,
    new_figure,
    ordered_algorithms,
    style_axes,
)

__all__ = ["fig3_trajectories", "qirl_policy_map", "representative_run"]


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
    (users,) = ax.plot(ux, uy, ls="none", marker="*", ms=7, color=USER_COLOUR, mec="darkred",
                       mew=0.4, label="ground user", zorder=6, clip_on=True)
    users.set_gid("users")
    sx, sy = scenario.cell_centre_m(scenario.start_cell)
    (start,) = ax.plot([sx], [sy], ls="none", marker="o", ms=5.5, color=START_COLOUR,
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
    bar.set_label(label, fontsize=LABEL_PT)
    bar.ax.tick_params(labelsize=TICK_PT, length=2)
    bar.ax.xaxis.get_offset_text().set_fontsize(TICK_PT)
    bar.formatter.set_useMathText(True)  # type: ignore[attr-defined]
    bar.ax.xaxis.set_major_locator(MaxNLocator(4))


# ---------------------------------------------------------------------------------------------
# Fig. 3(b)/(c): trajectories
# ---------------------------------------------------------------------------------------------
def representative_run(runs: pd.DataFrame) -> pd.Series:
    """The run of median final quality among one algorithm's seeds.

    The lower median of an even count; equal qualities are ordered by seed.
    """
    ordered = runs.assign(_q=runs["quality"].astype(float)).sort_values(["_q", "seed"])
    return ordered.iloc[(len(ordered) - 1) // 2].drop(labels="_q")


def _draw_trajectory(ax: Axes, scenario: Scenario, trajectory: Sequence[tuple[int, int]],
                     colour: str, gid: str, cell_pt: float = 9.0) -> tuple[bool, bool]:
    """The trajectory, its moves and its visit counts (`_draw_visits`) on ``ax``.

    Returns whether a cell's count and whether a loop box were drawn.
    """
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
    """The cells grouped into 8-connected components (cells that touch, diagonals included).

    Each group is sorted, the groups in order of their first cell.
    """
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
    """A conservative (width, height) of a visit label, in cells.

    DejaVu Sans digits advance 0.64 em and stand 0.73 em tall; the white rim adds its width.
    """
    width_pt = len(text) * 0.64 * ANNOTATION_PT + STROKE_PT
    height_pt = 0.73 * ANNOTATION_PT + STROKE_PT
    return width_pt / cell_pt, height_pt / cell_pt


def _draw_visits(ax: Axes, scenario: Scenario, trajectory: Sequence[tuple[int, int]],
                 cell_pt: float) -> tuple[bool, bool]:
    """Visit counts of the cells a trajectory is in more than once.

    The start is included; a rebound repeats the cell. Returns whether a cell's count and
    whether a loop box were drawn.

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
    stroke = [patheffects.withStroke(linewidth=STROKE_PT, foreground="white")]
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
                               fontsize=ANNOTATION_PT, color="black", ha="center",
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
        text = ax.text(x0_m + x * w, y0_m + y * h, label, fontsize=ANNOTATION_PT,
                       color="black", ha="center", va="center", zorder=8, path_effects=stroke)
        text.set_gid("loop-visits")
    return labelled, boxed


class _VisitsKey:
    """The legend key of the visit counts (drawn by `_VisitsKeyHandler`)."""


class _VisitsKeyHandler(HandlerBase):
    """Draws a visit count's legend key as the counts are drawn: a number with a white rim.

    Plain text: a ``$7$`` marker would need a mathtext parse at every render.
    """

    def create_artists(self, legend: Any, orig_handle: Any, xdescent: float, ydescent: float,
                       width: float, height: float, fontsize: float, trans: Any) -> list[Any]:
        text = Text(width / 2 - xdescent, height / 2 - ydescent, "7", ha="center",
                    va="center", fontsize=ANNOTATION_PT, color="black", transform=trans,
                    path_effects=[patheffects.withStroke(linewidth=STROKE_PT,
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
    panels.append(("trajectory:optimum", OPTIMUM_COLOUR,
                   f"{optimum_label}\n{len(optimum) - 1} steps\n"
                   f"arrives: {'yes' if arrives else 'no'}", optimum))

    ncols = max(1, min(ncols, len(panels)))
    nrows = math.ceil(len(panels) / ncols)
    panel_in = (width_in - 0.45) / ncols
    fig = new_figure(width_in, 0.75 + nrows * (panel_in + 0.3))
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
        style_axes(ax)
    assert image is not None  # at least the optimum's panel exists
    _colourbar(fig, image, [ax for ax in np.ravel(axes) if ax.axison], "sum rate R (bit/s)")
    handles: list[Any] = [
               Line2D([], [], ls="none", marker="*", ms=7, color=USER_COLOUR, mec="darkred",
                      mew=0.4),
               Line2D([], [], ls="none", marker="o", ms=5.5, color=START_COLOUR, mec="black",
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
        spare[0].legend(handles, labels, loc="center", fontsize=TICK_PT, frameon=False,
                        title=title, title_fontsize=LABEL_PT, handletextpad=0.4,
                        labelspacing=0.7, handler_map=_VISITS_KEY_HANDLER)
    else:
        fig.legend(handles, labels, loc="outside upper center", ncols=2, fontsize=TICK_PT,
                   frameon=False, handletextpad=0.3, title=title.replace("\n", ": "),
                   title_fontsize=TICK_PT, handler_map=_VISITS_KEY_HANDLER)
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
    fig = new_figure(width_in, 1.45 + panel_in)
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
        style_axes(ax)
    axes[0][0].set_ylabel("y (m)")
    assert quiver is not None
    bar = fig.colorbar(quiver, ax=list(axes[0]), location="bottom", shrink=0.8, aspect=35,
                       pad=0.02)
    bar.set_label("probability of the most probable action", fontsize=LABEL_PT)
    bar.ax.tick_params(labelsize=TICK_PT, length=2)
    field_bar = fig.colorbar(field_image, ax=list(axes[0]), location="bottom", shrink=0.8,
                             aspect=35, pad=0.01)
    field_bar.set_label("sum rate R (bit/s)", fontsize=LABEL_PT)
    field_bar.ax.tick_params(labelsize=TICK_PT, length=2)
    field_bar.ax.xaxis.set_major_locator(MaxNLocator(4))
    fig.suptitle(title if title is not None else
                 f"{scenario.name}, {formulation}: QiRL's most probable action",
                 fontsize=TITLE_PT)
    return fig
