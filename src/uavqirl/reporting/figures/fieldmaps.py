"""What every map shares: the reward field, numbered ground users, the start, the destination.

Reward-field heat maps share one grey ramp (`uavqirl.reporting.style.HEATMAP_CMAP`), so that
trajectories (algorithm colours), ground users (red stars), the start (green disc) and the
destination (white square, black rim) stand out on them.

- `draw_field`: the sum rate per cell as an image (gid ``reward-field``).
- `draw_markers`: the ground users (gid ``users``), each numbered 1..K in the scenario's order,
  the order of the runs table's ``user_mean_rate_bps`` (gid ``user-numbers``), the start
  (``start``) and the destination (``destination``).
- `LabelSpace`: where a map's text labels may go: never over a marker (a user, the start, the
  destination) nor over a label already placed, inside the area.

Positions inside `LabelSpace` are in cell units: (0, 0) is the area's lower-left corner and a
cell is 1 x 1, so cell (ix, iy) spans [ix, ix + 1] x [iy, iy + 1].
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
from matplotlib import patheffects
from matplotlib.axes import Axes
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.image import AxesImage
from matplotlib.ticker import MaxNLocator

from uavqirl.model.scenarios.scenario import Scenario
from uavqirl.reporting.style import (
    ANNOTATION_PT,
    HEATMAP_CMAP,
    LABEL_PT,
    START_COLOUR,
    STROKE_PT,
    TICK_PT,
    USER_COLOUR,
    USER_NUMBER_COLOUR,
)

__all__ = [
    "USER_NUMBER_OFFSETS",
    "LabelSpace",
    "colourbar",
    "draw_field",
    "draw_markers",
    "extent",
    "field_norm",
    "label_size_cells",
    "setup_map_axes",
    "user_handle_kwargs",
]

USER_NUMBER_OFFSETS = ((0.5, 0.45), (-0.5, 0.45), (0.5, -0.45), (-0.5, -0.45), (0.0, 0.62),
                       (0.0, -0.62), (0.62, 0.0), (-0.62, 0.0), (0.95, 0.55), (-0.95, 0.55),
                       (0.95, -0.55), (-0.95, -0.55))
"""Where a user's number may go, relative to its star (cells), in order of preference."""


def extent(scenario: Scenario) -> tuple[float, float, float, float]:
    """The area as an image extent: (x_min, x_max, y_min, y_max) in metres."""
    return (scenario.x_m[0], scenario.x_m[1], scenario.y_m[0], scenario.y_m[1])


def field_norm(scenario: Scenario) -> Normalize:
    """The colour scale of the reward field: its smallest to its largest rate over free cells.

    Free cells are the cells the UAV may enter (`Scenario.free_cells`): every cell on an open
    field; on a city map the blocked cells, covered by the map, do not stretch the scale.
    """
    field = scenario.reward_field()[scenario.free_cells()]
    lo, hi = float(field.min()), float(field.max())
    return Normalize(lo, hi if hi > lo else lo + 1.0)


def setup_map_axes(ax: Axes, scenario: Scenario) -> None:
    """Limits, equal aspect and ticks of a map of the area."""
    ax.set_xlim(scenario.x_m)
    ax.set_ylim(scenario.y_m)
    ax.set_aspect("equal")
    ax.xaxis.set_major_locator(MaxNLocator(4))
    ax.yaxis.set_major_locator(MaxNLocator(4))


def draw_field(ax: Axes, scenario: Scenario, norm: Normalize) -> AxesImage:
    """The sum rate per cell over the area (gid ``reward-field``), rows y, origin lower."""
    # reward_field() is [ix][iy]; an image is [row = y][column = x], hence the transpose.
    image = ax.imshow(scenario.reward_field().T, origin="lower", extent=extent(scenario),
                      cmap=HEATMAP_CMAP, norm=norm, interpolation="nearest", zorder=0)
    image.set_gid("reward-field")
    setup_map_axes(ax, scenario)
    return image


def user_handle_kwargs() -> dict[str, Any]:
    """The style of a ground user's star (the markers and their legend key)."""
    return {"ls": "none", "marker": "*", "ms": 7, "color": USER_COLOUR, "mec": "darkred",
            "mew": 0.4}


def label_size_cells(text: str, cell_pt: float) -> tuple[float, float]:
    """A conservative (width, height) of a label of ``ANNOTATION_PT`` digits, in cells.

    DejaVu Sans digits advance 0.64 em and stand 0.73 em tall; the white rim adds its width;
    other characters (×, –) are counted as wide as a digit plus a quarter.
    """
    digits = sum(ch.isdigit() for ch in text)
    width_pt = (digits * 0.64 + (len(text) - digits) * 0.8) * ANNOTATION_PT + STROKE_PT
    height_pt = 0.73 * ANNOTATION_PT + STROKE_PT
    return width_pt / cell_pt, height_pt / cell_pt


class LabelSpace:
    """Where the text labels of one map may go (cell units, see the module's docstring).

    A box (centre x, y, width w, height h) is free when it lies inside the area, keeps
    ``margin`` cells from every marker (no marker inside it, nor within ``margin`` of its
    edge) and overlaps no box taken before (`take`).
    """

    def __init__(self, scenario: Scenario, margin: float = 0.12) -> None:
        n1, n2 = scenario.cells
        w, h = scenario.cell_size_m
        x0, y0 = scenario.x_m[0], scenario.y_m[0]
        self.size = (float(n1), float(n2))
        self.margin = margin
        self.markers: list[tuple[float, float]] = [
            ((u.position_m[0] - x0) / w, (u.position_m[1] - y0) / h) for u in scenario.users]
        self.markers += [(c[0] + 0.5, c[1] + 0.5) for c in (scenario.start_cell,
                                                            scenario.destination_cell)]
        self.taken: list[tuple[float, float, float, float]] = []

    def conflicts(self, x: float, y: float, w: float, h: float) -> int:
        """How many markers, taken boxes and area edges the box (x, y, w, h) runs into."""
        n = sum(abs(mx - x) < w / 2 + self.margin and abs(my - y) < h / 2 + self.margin
                for mx, my in self.markers)
        n += sum(abs(tx - x) < (w + tw) / 2 and abs(ty - y) < (h + th) / 2
                 for tx, ty, tw, th in self.taken)
        n1, n2 = self.size
        n += int(x - w / 2 < 0 or x + w / 2 > n1 or y - h / 2 < 0 or y + h / 2 > n2)
        return n

    def free(self, x: float, y: float, w: float, h: float) -> bool:
        """Whether the box (x, y, w, h) is free."""
        return self.conflicts(x, y, w, h) == 0

    def take(self, x: float, y: float, w: float, h: float) -> None:
        """Mark the box (x, y, w, h) as taken by a label."""
        self.taken.append((x, y, w, h))

    def place(self, candidates: Iterable[tuple[float, float]], w: float, h: float
              ) -> tuple[float, float]:
        """The first free candidate centre for a w x h box (else the least conflicting), taken."""
        options = list(candidates)
        if not options:
            raise ValueError("candidates: none given")
        best = min(range(len(options)),
                   key=lambda i: (self.conflicts(*options[i], w, h) > 0,
                                  self.conflicts(*options[i], w, h), i))
        x, y = options[best]
        self.take(x, y, w, h)
        return x, y


def _nearest_user(spot: tuple[float, float], stars: Sequence[tuple[float, float]],
                  cell_m: tuple[float, float]) -> int:
    """The index of the star nearest ``spot`` (cell units), measured in metres."""
    d = [math.hypot((spot[0] - x) * cell_m[0], (spot[1] - y) * cell_m[1]) for x, y in stars]
    return d.index(min(d))


def draw_markers(ax: Axes, scenario: Scenario, space: LabelSpace | None = None,
                 cell_pt: float = 9.0) -> LabelSpace:
    """The ground users (numbered 1..K in scenario order), the start and the destination.

    Each user's number (gid ``user-numbers``, one text per user, in scenario order) goes to
    the first of `USER_NUMBER_OFFSETS` where its box is free in ``space`` (a new `LabelSpace`
    when None), on cells ``cell_pt`` points wide. Where the number is wider than a cell (a
    large grid), the offsets along x (y) are multiplied by its width (height) plus the star's
    size, in cells, so that it stays beside its star rather than over it, and only the offsets
    nearer its own star than any other are tried (where one is). Returns the space, numbers taken.
    """
    space = space if space is not None else LabelSpace(scenario)
    ux = [u.position_m[0] for u in scenario.users]
    uy = [u.position_m[1] for u in scenario.users]
    (users,) = ax.plot(ux, uy, label="ground user", zorder=6, clip_on=True,
                       **user_handle_kwargs())
    users.set_gid("users")
    w_m, h_m = scenario.cell_size_m
    x0, y0 = scenario.x_m[0], scenario.y_m[0]
    stroke = [patheffects.withStroke(linewidth=STROKE_PT, foreground="white")]
    star_cells = (user_handle_kwargs()["ms"] + 2 * user_handle_kwargs()["mew"]) / cell_pt
    stars = space.markers[: len(scenario.users)]
    for k, (mx, my) in enumerate(space.markers[: len(scenario.users)]):  # users from 0
        lw, lh = label_size_cells(str(k), cell_pt)
        # on cells narrower than the label the offsets grow with it, clear of the star
        sx, sy = (1.0, 1.0) if lw <= 1.0 else (lw + star_cells, lh + star_cells)
        spots = [(mx + dx * sx, my + dy * sy) for dx, dy in USER_NUMBER_OFFSETS]
        if lw > 1.0:  # offsets that far: keep the number nearer its star than any other
            spots = [p for p in spots if _nearest_user(p, stars, (w_m, h_m)) == k] or spots
        x, y = space.place(spots, lw, lh)
        text = ax.text(x0 + x * w_m, y0 + y * h_m, str(k), fontsize=ANNOTATION_PT,
                       color=USER_NUMBER_COLOUR, ha="center", va="center", zorder=9,
                       path_effects=stroke, fontweight="bold")
        text.set_gid("user-numbers")
        text.set_in_layout(False)  # inside the area: no margin to make room for
    sx, sy = scenario.cell_centre_m(scenario.start_cell)
    (start,) = ax.plot([sx], [sy], ls="none", marker="o", ms=5.5, color=START_COLOUR,
                       mec="black", mew=0.6, label="start", zorder=7)
    start.set_gid("start")
    dx_, dy_ = scenario.cell_centre_m(scenario.destination_cell)
    (dest,) = ax.plot([dx_], [dy_], ls="none", marker="s", ms=5.5, mfc="white", mec="black",
                      mew=1.0, label="destination", zorder=7)
    dest.set_gid("destination")
    return space


def colourbar(fig: Figure, mappable: Any, axes: Sequence[Axes], label: str, *,
              pad: float = 0.02) -> Any:
    """A horizontal colour bar under ``axes``, labelled ``label``, fonts as the figures'."""
    bar = fig.colorbar(mappable, ax=list(np.ravel(np.asarray(axes, dtype=object))),
                       location="bottom", shrink=0.8, aspect=35, pad=pad)
    bar.set_label(label, fontsize=LABEL_PT)
    bar.ax.tick_params(labelsize=TICK_PT, length=2)
    bar.ax.xaxis.get_offset_text().set_fontsize(TICK_PT)
    bar.formatter.set_useMathText(True)  # type: ignore[attr-defined]
    bar.ax.xaxis.set_major_locator(MaxNLocator(4))
    return bar
