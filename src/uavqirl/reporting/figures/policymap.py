"""QiRL's policy over the reward field: its most probable action in each state it visited.

A state the learner never acted from keeps its initial row (1/4 per action, Algorithm 1), and
an arrow there would show a tie broken by action order, not something learned: such states
are drawn as grey cells, "not visited" (`unvisited_states`), with no arrow.

Artists carry a ``gid``: ``reward-field``, ``users``, ``user-numbers``, ``start``,
``destination``, ``policy``, ``not-visited``, and the city map's layers (``map-blocked``,
``map-below``, ``map-no-fly``, ``map-landing``: `uavqirl.reporting.figures.citymaps`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from matplotlib.collections import PatchCollection
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Rectangle
from numpy.typing import ArrayLike, NDArray

from uavqirl.model.scenarios.scenario import Scenario
from uavqirl.model.uav.mdp import ACTION_DELTAS
from uavqirl.reporting.figures.citymaps import draw_city_map
from uavqirl.reporting.figures.fieldmaps import (
    colourbar,
    draw_field,
    draw_markers,
    field_norm,
    user_handle_kwargs,
)
from uavqirl.reporting.style import (
    COLUMN_WIDTH_IN,
    NOT_VISITED_COLOUR,
    POLICY_CMAP,
    TICK_PT,
    TITLE_PT,
    new_figure,
    style_axes,
)

__all__ = ["INITIAL_PROBABILITY", "qirl_policy_map", "unvisited_states"]

INITIAL_PROBABILITY = 0.25
"""Every action's probability in a row QiRL has not updated (Algorithm 1's AmpMem)."""


def unvisited_states(probabilities: ArrayLike, visits: ArrayLike | None = None
                     ) -> NDArray[np.bool_]:
    """Which states the learner never acted from (True = not visited).

    With ``visits`` (QiRL's count n(s) of the steps taken from each state, the ``visits`` table
    of its policy file): n(s) = 0. Without it: the row still holds exactly its initial
    probabilities, 1/4 each (every step taken from s updates the row of s, so a visited row
    leaves it unless each update's exponent was exactly 0, which no preset run shows).
    """
    p = np.asarray(probabilities, dtype=np.float64)
    if visits is not None:
        n = np.asarray(visits)
        if n.shape != (p.shape[0],):
            raise ValueError(f"visits: shape {n.shape}, expected ({p.shape[0]},), one count "
                             "per state")
        return np.asarray(n == 0)
    return np.asarray(np.all(p == INITIAL_PROBABILITY, axis=1))


def qirl_policy_map(scenario: Scenario, probabilities: ArrayLike, formulation: str, *,
                    visits: ArrayLike | None = None, title: str | None = None,
                    width_in: float = COLUMN_WIDTH_IN) -> Figure:
    """QiRL's most probable action in each visited state, as an arrow coloured by its probability.

    ``probabilities`` is the (n_states, 4) table of action probabilities, row ``ix * N2 + iy``
    for a cell under ``paper`` (N1 N2 rows); under ``arrive`` 2 N1 N2 rows, the outbound states
    first, then the homebound ones (`uavqirl.model.uav.mdp`), drawn as two panels. Actions: 0 +y,
    1 -y, 2 -x, 3 +x; ties go to the lowest action (as the greedy rollout does). States never
    visited (`unvisited_states`, from ``visits`` where given) are grey cells without an arrow;
    no arrow is drawn on the destination, where the episode ends. On a city map the arrows and
    grey cells are on free cells only (`Scenario.free_cells`): a blocked cell is drawn as the
    map draws it (`uavqirl.reporting.figures.citymaps.draw_city_map`), never as "not visited". Users
    are numbered 1..K.
    """
    p = np.asarray(probabilities, dtype=np.float64)
    n = scenario.n_cells
    expected = {"paper": n, "arrive": 2 * n}
    if formulation not in expected:
        raise ValueError(f"formulation = {formulation!r}: must be 'paper' or 'arrive'")
    if p.ndim != 2 or p.shape != (expected[formulation], 4):
        raise ValueError(f"probabilities: shape {p.shape}, expected "
                         f"({expected[formulation]}, 4) under {formulation!r}")
    masked = unvisited_states(p, visits)
    parts = ([("", p, masked)] if formulation == "paper" else
             [("outbound (slack > 1)", p[:n], masked[:n]),
              ("homebound (slack ≤ 1)", p[n:], masked[n:])])
    ncols = len(parts)
    panel_in = (width_in - 0.4) / ncols
    fig = new_figure(width_in, 1.65 + panel_in)
    axes = fig.subplots(1, ncols, squeeze=False, sharey=True)
    norm = field_norm(scenario)
    pnorm = Normalize(0.25, 1.0)
    n2 = scenario.cells[1]
    w, h = scenario.cell_size_m
    x0, y0 = scenario.x_m[0], scenario.y_m[0]
    deltas = np.array(ACTION_DELTAS, dtype=np.float64)
    destination = scenario.flat(scenario.destination_cell)
    span_m = max(scenario.x_m[1] - scenario.x_m[0], scenario.y_m[1] - scenario.y_m[0])
    cell_pt = 0.8 * panel_in * 72.0 * min(scenario.cell_size_m) / span_m
    quiver = field_image = None
    any_masked = False
    map_entries: list[tuple[Any, str]] = []
    free = np.ravel(scenario.free_cells())  # state ix * N2 + iy, the C order of [ix][iy]
    for ax, (label, table, hidden) in zip(axes[0], parts, strict=True):
        field_image = draw_field(ax, scenario, norm)
        best = np.argmax(table, axis=1)
        states = np.arange(n)
        keep = (states != destination) & ~hidden & free
        grey = (states != destination) & hidden & free
        if grey.any():
            any_masked = True
            gx, gy = np.divmod(states[grey], n2)
            cells = PatchCollection([Rectangle((x0 + i * w, y0 + j * h), w, h)
                                     for i, j in zip(gx, gy, strict=True)],
                                    facecolor=NOT_VISITED_COLOUR, edgecolor="white", lw=0.3,
                                    hatch="/////", zorder=1)
            cells.set_gid("not-visited")
            ax.add_collection(cells)
        ix, iy = np.divmod(states[keep], n2)
        quiver = ax.quiver(x0 + (ix + 0.5) * w, y0 + (iy + 0.5) * h,
                           deltas[best[keep], 0] * 0.7 * w, deltas[best[keep], 1] * 0.7 * h,
                           table[keep, best[keep]], cmap=POLICY_CMAP, norm=pnorm,
                           pivot="middle", angles="xy", scale_units="xy", scale=1.0,
                           width=0.014, headwidth=3.5, headlength=3.5, headaxislength=3.0,
                           zorder=5, edgecolor="black", linewidth=0.25)
        quiver.set_gid("policy")
        map_entries = draw_city_map(ax, scenario)
        draw_markers(ax, scenario, cell_pt=cell_pt)
        if label:
            ax.set_title(label, pad=2)
        ax.set_xlabel("x (m)")
        style_axes(ax)
    axes[0][0].set_ylabel("y (m)")
    assert quiver is not None
    assert field_image is not None
    colourbar(fig, quiver, list(axes[0]), "probability of the most probable action")
    colourbar(fig, field_image, list(axes[0]), "sum rate R (bit/s)", pad=0.01)
    handles: list[Any] = [Line2D([], [], **user_handle_kwargs())]
    labels = ["ground user k (scenario order)"]
    handles += [handle for handle, _ in map_entries]
    labels += [label for _, label in map_entries]
    if any_masked:
        handles.append(Rectangle((0, 0), 1, 1, facecolor=NOT_VISITED_COLOUR,
                                 edgecolor="white", hatch="/////"))
        labels.append("not visited (no step from it)" if visits is not None else
                      "not visited (row still 1/4 each)")
    fig.legend(handles, labels, loc="outside lower center", ncols=min(len(handles), 2),
               fontsize=TICK_PT, frameon=False, handletextpad=0.4, columnspacing=1.0)
    fig.suptitle(title if title is not None else
                 f"{scenario.name}, {formulation}: QiRL's most probable action",
                 fontsize=TITLE_PT)
    return fig
