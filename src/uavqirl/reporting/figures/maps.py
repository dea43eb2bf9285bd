"""Maps over the reward field: Fig. 3(b)/(c)'s trajectories, and where all seeds fly.

- `fig3_trajectories`: each algorithm's greedy trajectory (`representative_run`) over the
  reward field, with visit counts and arrows so that loops and loitering show, beside a map of
  the share of its seeds whose final greedy trajectory visits each cell (`seed_visits`), and
  the exact optimum.
- `qirl_policy_map` (from `uavqirl.reporting.figures.policymap`): QiRL's most probable action in
each
  state it visited.

Ground users are numbered 1..K in scenario order on every map, and no text label (a user's
number, a visit count, a loop's count) covers a user, the start or the destination
(`uavqirl.reporting.figures.fieldmaps.LabelSpace`). Artists carry a ``gid``: ``reward-field``,
``users``, ``user-numbers``, ``start``, ``destination``, ``trajectory:ALGORITHM``, ``visits``,
``loop``, ``loop-visits``, ``moves``, ``seed-visits:ALGORITHM`` (the visit map's image), the
city map's layers on every panel (`uavqirl.reporting.figures.citymaps`: ``map-blocked``, ``map-below``,
``map-no-fly``, ``map-landing``), and the policy map's ``policy``, ``not-visited``.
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
from numpy.typing import NDArray

from uavqirl.model.scenarios.scenario import Scenario
from uavqirl.reporting.figures.citymaps import draw_city_map
from uavqirl.reporting.figures.fieldmaps import (
    LabelSpace,
    colourbar,
    draw_field,
    draw_markers,
    extent,
    field_norm,
    label_size_cells,
    setup_map_axes,
    user_handle_kwargs,
)
from uavqirl.reporting.figures.policymap import qirl_policy_map
from uavqirl.reporting.numbers.frames import as_frame, as_trajectory, of_tuning
from uavqirl.reporting.style import (
    ANNOTATION_PT,
    COLUMN_WIDTH_IN,
    DOUBLE_COLUMN_WIDTH_IN,
    LABEL_PT,
    OPTIMUM_COLOUR,
    START_COLOUR,
    STROKE_PT,
    TICK_PT,
    VISIT_LABEL_SHIFT,
    VISITS_CMAP,
    algorithm_colour,
    algorithm_label,
    new_figure,
    ordered_algorithms,
    style_axes,
)

__all__ = ["fig3_trajectories", "qirl_policy_map", "representative_run", "seed_visits"]


# ---------------------------------------------------------------------------------------------
# Fig. 3(b)/(c): trajectories
# ---------------------------------------------------------------------------------------------
def representative_run(runs: pd.DataFrame) -> pd.Series:
    """The run of median final quality among one algorithm's seeds.

    The lower median of an even count; equal qualities are ordered by seed.
    """
    ordered = runs.assign(_q=runs["quality"].astype(float)).sort_values(["_q", "seed"])
    return ordered.iloc[(len(ordered) - 1) // 2].drop(labels="_q")


def seed_visits(runs: Any, cells: tuple[int, int]) -> NDArray[np.int64]:
    """Per cell ``[ix][iy]``, how many runs' final greedy trajectories visit it.

    ``runs`` holds one algorithm's rows of one setting (column ``trajectory``, a JSON list of
    [ix, iy], start included); ``cells`` is (N1, N2). A run counts once per cell, however often
    it flies over it.
    """
    table = as_frame(runs, ("trajectory",), "runs")
    counts = np.zeros(cells, dtype=np.int64)
    for value in table["trajectory"]:
        visited = set(as_trajectory(value))
        for ix, iy in visited:
            if not (0 <= ix < cells[0] and 0 <= iy < cells[1]):
                raise ValueError(f"runs: trajectory cell [{ix}, {iy}] outside the "
                                 f"{cells[0]} x {cells[1]} grid")
            counts[ix, iy] += 1
    return counts


def _draw_trajectory(ax: Axes, scenario: Scenario, trajectory: Sequence[tuple[int, int]],
                     colour: str, gid: str, space: LabelSpace, cell_pt: float = 9.0
                     ) -> tuple[bool, bool]:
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
    return _draw_visits(ax, scenario, trajectory, space, cell_pt)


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


def _draw_visits(ax: Axes, scenario: Scenario, trajectory: Sequence[tuple[int, int]],
                 space: LabelSpace, cell_pt: float) -> tuple[bool, bool]:
    """Visit counts of the cells a trajectory is in more than once.

    The start is included; a rebound repeats the cell. Returns whether a cell's count and
    whether a loop box were drawn.

    Repeated cells that touch (diagonals included) form a group. A group whose labels fit
    shows each cell's count in the cell (gid ``visits``): in the upper half of cells with an
    even ix, the lower half of the others, so that side-by-side labels do not overlap; in the
    top and bottom rows both move away from the edge. A group of several cells whose labels
    would overlap, or would be wider than a cell (a loop flown hundreds of times, on cells
    ``cell_pt`` points wide), or a group where a label would cover a marker or another label
    (``space``), is outlined instead by a dashed box (gid ``loop``) with one label beside it
    (gid ``loop-visits``), where ``space`` has room: ``N×`` (each of its cells visited N
    times) or ``N–M×`` (between N and M times).
    """
    counts = {c: n for c, n in Counter(trajectory).items() if n > 1}
    if not counts:
        return False, False
    stroke = [patheffects.withStroke(linewidth=STROKE_PT, foreground="white")]
    n1, n2 = scenario.cells
    w, h = scenario.cell_size_m
    x0_m, y0_m = scenario.x_m[0], scenario.y_m[0]
    top = n2 - 1
    labelled = boxed = False
    for group in _cell_groups(counts):
        spots = {}  # cell -> label centre in cell units
        for cell in group:
            edge = -0.15 if cell[1] == top and top > 0 else 0.15 if cell[1] == 0 and top > 0 \
                else 0.0
            up = 1 if cell[0] % 2 == 0 else -1
            spots[cell] = (cell[0] + 0.5, cell[1] + 0.5 + VISIT_LABEL_SHIFT * up + edge)
        sizes = {c: label_size_cells(str(counts[c]), cell_pt) for c in group}
        clash = any(abs(spots[a][0] - spots[b][0]) < (sizes[a][0] + sizes[b][0]) / 2
                    and abs(spots[a][1] - spots[b][1]) < (sizes[a][1] + sizes[b][1]) / 2
                    for a, b in itertools.combinations(group, 2))
        # labels wider than a cell would hide the loop they count: box it too
        wide = len(group) > 1 and max(w for w, _ in sizes.values()) > 1.0
        covers = any(not space.free(*spots[c], *sizes[c]) for c in group)
        if not (clash or wide or covers):
            labelled = True
            for cell in group:
                x, y = spots[cell]
                space.take(x, y, *sizes[cell])
                text = ax.text(x0_m + x * w, y0_m + y * h, str(counts[cell]),
                               fontsize=ANNOTATION_PT, color="black", ha="center",
                               va="center", zorder=8, path_effects=stroke)
                text.set_gid("visits")
                text.set_in_layout(False)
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
        lw_, lh_ = label_size_cells(label, cell_pt)
        x, y = space.place(_loop_label_spots((gx0, gx1, gy0, gy1), lw_, lh_, (n1, n2)),
                           lw_, lh_)
        text = ax.text(x0_m + x * w, y0_m + y * h, label, fontsize=ANNOTATION_PT,
                       color="black", ha="center", va="center", zorder=8, path_effects=stroke)
        text.set_gid("loop-visits")
        text.set_in_layout(False)
    return labelled, boxed


def _loop_label_spots(box: tuple[int, int, int, int], lw: float, lh: float,
                      size: tuple[int, int]) -> list[tuple[float, float]]:
    """Candidate centres of a loop box's label (cell units), nearest first.

    Above the box, below it, right of it, left of it, then the same a cell further out and
    shifted sideways; x is kept inside the area, and so is y where the label is taller than a
    cell (a large grid, where a label above a box in the top rows would cover the title).
    """
    gx0, gx1, gy0, gy1 = box
    n1, n2 = size
    cx, cy = (gx0 + gx1) / 2, (gy0 + gy1) / 2
    spots = []
    for out in (0.0, 0.6, 1.2):
        for shift in (0.0, 0.8, -0.8, 1.6, -1.6):
            spots += [(cx + shift, gy1 + lh / 2 + out), (cx + shift, gy0 - lh / 2 - out)]
        spots += [(gx1 + lw / 2 + 0.1 + out, cy), (gx0 - lw / 2 - 0.1 - out, cy)]
    if lh > 1.0:
        spots = [(x, min(max(y, lh / 2), n2 - lh / 2)) for x, y in spots]
    return [(min(max(x, lw / 2), n1 - lw / 2), y) for x, y in spots]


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


def _draw_seed_visits(ax: Axes, scenario: Scenario, share: NDArray[np.float64],
                      gid: str) -> AxesImage:
    # share is [ix][iy]; the image is [row = y][column = x]
    image = ax.imshow(share.T, origin="lower", extent=extent(scenario), cmap=VISITS_CMAP,
                      norm=Normalize(0.0, 1.0), interpolation="nearest", zorder=0)
    image.set_gid(gid)
    setup_map_axes(ax, scenario)
    return image


def fig3_trajectories(scenario: Scenario, runs: Any,
                      optimum_trajectory: Sequence[Sequence[int]] | str, *,
                      optimum_label: str = "exact optimum", seed: int | None = None,
                      visits: bool = True, tuning: str | None = None,
                      width_in: float | None = None, ncols: int | None = None) -> Figure:
    """Fig. 3(b)/(c): each algorithm's greedy trajectory, where its seeds fly, and the optimum.

    ``runs`` holds the runs table's rows of one scenario and formulation (one ``tuning``:
    `uavqirl.reporting.numbers.frames.of_tuning`, None: "tuned" where present). Per algorithm one
    panel shows one run: the seed ``seed`` if given, else the run of median final quality
    (`representative_run`); its title gives the seed, the quality, the steps and whether it
    arrives, and how many of the algorithm's seeds arrive. With ``visits`` (default) a panel
    beside it shows, per cell, the share of the algorithm's seeds whose final greedy trajectory
    visits the cell (`seed_visits`). The last panel shows ``optimum_trajectory`` (a list of
    [ix, iy] or its JSON), titled ``optimum_label``.

    On each trajectory panel: the sum rate per cell (bit/s, shared colour bar), the city map
    (`uavqirl.reporting.figures.citymaps.draw_city_map`, also on the visit maps), the ground users
    (red stars, numbered 1..K in scenario order), the start (green disc) and the destination
    (white square), the trajectory through the cell centres, one arrow per distinct directed
    move, and the number of visits of every cell visited more than once (loitering and loops
    show as counts): in the cell, or, for touching cells whose labels would overlap, outgrow
    their cells (a loop flown hundreds of times) or cover a marker, once beside a dashed box
    around them (`_draw_visits`). Width: ``width_in`` (default 7.16 in with ``visits``, 3.5 in
    without), ``ncols`` panels a row (default 4 with ``visits``, 2 without).
    """
    table = of_tuning(as_frame(runs, ("algorithm", "seed", "quality", "reached", "trajectory"),
                               "runs"), tuning)
    if table.empty:
        raise ValueError(f"runs: no rows with tuning = {tuning!r}")
    width = width_in if width_in is not None else (DOUBLE_COLUMN_WIDTH_IN if visits
                                                   else COLUMN_WIDTH_IN)
    ncols = ncols if ncols is not None else (4 if visits else 2)
    algorithms = ordered_algorithms(table["algorithm"].unique())
    # panels: (kind, gid, colour, title, trajectory or visit share)
    panels: list[tuple[str, str, str, str, Any]] = []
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
        label = algorithm_label(algorithm)
        arrives_word = "yes" if bool(run["reached"]) else "no"
        if visits:  # the seeds' count goes to the visit map's title
            title = (f"{label}\nseed {int(run['seed'])}: q = {float(run['quality']):.2f}\n"
                     f"{len(trajectory) - 1} steps, arrives: {arrives_word}")
        else:
            title = (f"{label}\n"
                     f"seed {int(run['seed'])}: q = {float(run['quality']):.2f}, "
                     f"{len(trajectory) - 1} steps\n"
                     f"arrives: {arrives_word} ({arrived}/{len(rows)} seeds)")
        panels.append(("trajectory", f"trajectory:{algorithm}", algorithm_colour(algorithm),
                       title, trajectory))
        if visits:
            share = seed_visits(rows, scenario.cells) / len(rows)
            panels.append(("visits", f"seed-visits:{algorithm}", "",
                           f"{label}\nall {len(rows)} seeds\n{arrived}/{len(rows)} arrive",
                           share))
    optimum = as_trajectory(optimum_trajectory)
    arrives = optimum[-1] == scenario.destination_cell
    panels.append(("trajectory", "trajectory:optimum", OPTIMUM_COLOUR,
                   f"{optimum_label}\n{len(optimum) - 1} steps\n"
                   f"arrives: {'yes' if arrives else 'no'}", optimum))

    ncols = max(1, min(ncols, len(panels)))
    nrows = math.ceil(len(panels) / ncols)
    panel_in = (width - 0.45) / ncols
    # a row: the panel, its three-line title and its ticks; under them the colour bars
    height = (1.15 + nrows * (0.88 * panel_in + 0.62) if visits
              else 0.75 + nrows * (panel_in + 0.3))
    fig = new_figure(width, height)
    # Not shared axes: every panel has the same limits anyway (the area), and a layout of
    # shared ones measures every sibling's ticks for each (twice the figure's drawing time).
    axes = fig.subplots(nrows, ncols, squeeze=False)
    norm = field_norm(scenario)
    # A cell's size on the page, in points (conservative: the laid-out panel is about 0.8 of
    # the planned width), to tell whether the visit labels of touching cells fit.
    span_m = max(scenario.x_m[1] - scenario.x_m[0], scenario.y_m[1] - scenario.y_m[0])
    cell_pt = 0.8 * panel_in * 72.0 * min(scenario.cell_size_m) / span_m
    field_image = visits_image = None
    labelled = boxed = False
    map_entries: list[tuple[Any, str]] = []
    for i, ax in enumerate(np.ravel(axes)):
        if i >= len(panels):
            ax.set_axis_off()
            continue
        kind, gid, colour, title, content = panels[i]
        space = LabelSpace(scenario)
        if kind == "trajectory":
            field_image = draw_field(ax, scenario, norm)
            map_entries = draw_city_map(ax, scenario)
            draw_markers(ax, scenario, space, cell_pt)
            shown = _draw_trajectory(ax, scenario, content, colour, gid, space, cell_pt)
            labelled, boxed = labelled or shown[0], boxed or shown[1]
        else:
            visits_image = _draw_seed_visits(ax, scenario, content, gid)
            draw_city_map(ax, scenario)
            draw_markers(ax, scenario, space, cell_pt)
        ax.set_title(title, pad=2, linespacing=1.1)
        if i % ncols == 0:
            ax.set_ylabel("y (m)")
        else:
            ax.tick_params(labelleft=False)
        if i // ncols == nrows - 1 or i + ncols >= len(panels):
            ax.set_xlabel("x (m)")
        else:
            ax.tick_params(labelbottom=False)
        style_axes(ax)
    assert field_image is not None  # at least the optimum's panel exists
    shown_axes = [ax for ax in np.ravel(axes) if ax.axison]
    colourbar(fig, field_image, shown_axes, "sum rate R (bit/s)")
    if visits_image is not None:
        colourbar(fig, visits_image, shown_axes,
                  "share of the seeds whose final greedy trajectory visits the cell", pad=0.01)
    handles: list[Any] = [
        Line2D([], [], **user_handle_kwargs()),
        Line2D([], [], ls="none", marker="o", ms=5.5, color=START_COLOUR, mec="black",
               mew=0.6),
        Line2D([], [], ls="none", marker="s", ms=5.5, mfc="white", mec="black", mew=1.0)]
    labels = ["ground user k\n(numbered in scenario order)", "start", "destination"]
    handles += [handle for handle, _ in map_entries]
    labels += [label for _, label in map_entries]
    if labelled:
        handles.append(_VisitsKey())
        labels.append("visits of a cell\n(if more than one)")
    if boxed:
        handles.append(Rectangle((0, 0), 1, 1, fill=False, edgecolor="black", lw=0.8,
                                 ls=(0, (2.5, 1.5))))
        labels.append("loop: each of its cells\nvisited N× (or N–M×)")
    title = f"{scenario.name}\ngreedy trajectories"
    spare = [ax for ax in np.ravel(axes) if not ax.axison]
    if spare:  # the legend fills the empty panels
        # from the first empty panel's left edge over the empty ones to its right, outside
        # the layout (a legend wider than its panel would widen that column)
        wide_legend = len(spare) > 1
        legend = spare[0].legend(handles, labels, loc="center left" if wide_legend else "center",
                                 bbox_to_anchor=(0.0, 0.5) if wide_legend else None,
                                 fontsize=TICK_PT, frameon=False, title=title,
                                 title_fontsize=LABEL_PT, handletextpad=0.4, labelspacing=0.7,
                                 handler_map=_VISITS_KEY_HANDLER, ncols=2 if wide_legend else 1)
        legend.set_in_layout(False)
    else:
        fig.legend(handles, labels, loc="outside upper center", ncols=2, fontsize=TICK_PT,
                   frameon=False, handletextpad=0.3, title=title.replace("\n", ": "),
                   title_fontsize=TICK_PT, handler_map=_VISITS_KEY_HANDLER)
    return fig
