"""ASCII maps of a scenario's grid, for terminals (``uavqirl scenario show``, ``uavqirl plan``).

The reward field is shaded, and the users, start, destination and a trajectory drawn over it.

North is up: the top row is the largest ``iy``. Each cell is drawn ``cell_width`` characters wide
(3, 2 or 1, the widest that keeps the map within ``max_width`` columns). A cell's background is a
shade of ``RAMP`` scaled linearly between the field's minimum and maximum; markers overwrite it:

``S`` start, ``D`` destination, ``U`` a cell holding one or more ground users, ``o`` a cell a
trajectory visits once, ``2``-``9`` one it visits that often, ``+`` more than 9 times.

On a city map a blocked cell (a no-fly cell or a building at least as tall as the UAV flies,
`Scenario.free_cells`) is drawn ``/`` instead of its shade, and the shades are scaled over the
free cells: the UAV never collects over a blocked cell.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from uavqirl.model.scenarios.scenario import Scenario

RAMP = " .:-=~#%@"
"""Shades from the field's minimum (left) to its maximum (right); no marker character in it."""
START, DESTINATION, USER, VISITED, MANY, BLOCKED = "S", "D", "U", "o", "+", "/"
MAX_WIDTH = 100


def shade_levels(field: NDArray[np.float64], levels: int = len(RAMP)) -> NDArray[np.int64]:
    """Each cell's shade index in ``0 .. levels - 1``.

    Linear between min and max; a flat field is all 0.
    """
    lo, hi = float(np.min(field)), float(np.max(field))
    if not hi > lo:
        return np.zeros(field.shape, dtype=np.int64)
    scaled = (np.asarray(field, dtype=np.float64) - lo) / (hi - lo) * (levels - 1)
    return np.asarray(np.clip(np.rint(scaled), 0, levels - 1), dtype=np.int64)


def visit_mark(count: int) -> str:
    """The marker of a cell visited ``count`` (>= 1) times."""
    if count <= 1:
        return VISITED
    return str(count) if count <= 9 else MANY


def user_cells(scenario: Scenario) -> tuple[set[tuple[int, int]], int]:
    """The cells holding ground users, and how many users lie outside the area (not drawn)."""
    cells: set[tuple[int, int]] = set()
    outside = 0
    for u in scenario.users:
        x, y = u.position_m
        if scenario.x_m[0] <= x <= scenario.x_m[1] and scenario.y_m[0] <= y <= scenario.y_m[1]:
            cells.add(scenario.cell_of(u.position_m))
        else:
            outside += 1
    return cells, outside


def _fmt_rate(v: float) -> str:
    return f"{v:.4g}"


def _column_labels(n1: int, width: int, indent: int) -> str:
    """Cell indices ix under the map, as many as fit without overlapping."""
    line = [" "] * (indent + n1 * width + 8)
    every = 1
    while len(str(n1 - 1)) + 1 > every * width:
        every += 1
    for ix in range(0, n1, every):
        label = str(ix)
        start = indent + ix * width + (width - 1) // 2
        line[start:start + len(label)] = label
    return "".join(line).rstrip()


def render_map(
    scenario: Scenario,
    trajectory: Sequence[Sequence[int]] | None = None,
    field: NDArray[np.float64] | None = None,
    max_width: int = MAX_WIDTH,
) -> list[str]:
    """The map as lines.

    N2 rows ``" iy |cells|"`` (top row = largest iy), the ix labels, a legend. ``field``
    defaults to the scenario's reward field (bit/s, ``[ix][iy]``).
    """
    n1, n2 = scenario.cells
    values = scenario.reward_field() if field is None else np.asarray(field, dtype=np.float64)
    if values.shape != (n1, n2):
        raise ValueError(f"field has shape {values.shape}, the grid is {n1} x {n2}")
    label_w = len(str(n2 - 1))
    indent = label_w + 3  # "iy |"
    width = next((w for w in (3, 2, 1) if indent + n1 * w + 1 <= max_width), 0)
    if width == 0:
        return [f"(map omitted: {n1} cells across do not fit in {max_width} columns)"]
    free = scenario.free_cells()  # every cell without a map
    shades = shade_levels(np.where(free, values, values[free].min()))
    users, outside = user_cells(scenario)
    visits = Counter((int(c[0]), int(c[1])) for c in trajectory) if trajectory else Counter()
    start, dest = scenario.start_cell, scenario.destination_cell

    lines = []
    for iy in range(n2 - 1, -1, -1):
        row = []
        for ix in range(n1):
            cell = (ix, iy)
            marks = []
            if cell == start:
                marks.append(START)
            elif cell == dest:
                marks.append(DESTINATION)
            elif visits[cell]:
                marks.append(visit_mark(visits[cell]))
            if cell in users:
                marks.append(USER)
            text = [RAMP[shades[ix, iy]] if free[ix, iy] else BLOCKED] * width
            slots = [1, 2] if width == 3 else list(range(width))
            for slot, mark in zip(slots, marks, strict=False):
                text[slot] = mark
            row.append("".join(text))
        lines.append(f" {iy:>{label_w}} |{''.join(row)}|")
    lines.append(" " * (indent - 1) + "+" + "-" * (n1 * width) + "+")
    lines.append(_column_labels(n1, width, indent))

    lo, hi = float(np.min(values[free])), float(np.max(values[free]))
    (x0, x1), (y0, y1) = scenario.x_m, scenario.y_m
    axes = [f"x {x0:g} .. {x1:g} m (ix 0..{n1 - 1}, left to right)",
            f"y {y0:g} .. {y1:g} m (iy 0..{n2 - 1}, bottom to top)"]
    together = "; ".join(axes)
    lines += [together] if len(together) <= max_width else axes
    lines.append(f"shade '{RAMP}' linear from min {_fmt_rate(lo)} to max {_fmt_rate(hi)} bit/s")
    key = f"{START} start, {DESTINATION} destination, {USER} ground user"
    if trajectory:
        key += f", {VISITED} visited once, 2-9 visits, {MANY} more than 9"
    lines.append(key)
    if not free.all():
        lines.append(f"{BLOCKED} blocked cell (no-fly, or a building the UAV cannot fly over)")
    if outside:
        lines.append(f"{outside} user(s) outside the area, not drawn")
    return lines
