"""A team's flight in one figure: every UAV's trajectory in its colour, and who serves whom.

`serving_steps` derives, from a joint trajectory alone, the UAVs that serve in each step (those
that moved and neither arrived nor failed in it: the joint step's rule) and associates the
users with them by `uavqirl.model.team.associate` (the one association rule: highest expected
rate at the serving UAVs' new cells, ties to the lower index). `team_trajectories_figure` draws
the rate field, the city map (`uavqirl.reporting.citymaps.draw_city_map`), each UAV's path,
start and destination in its colour, and each user in the colour of the UAV that served it in
the most steps (grey: never served), with how many steps it was served.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from numpy.typing import NDArray

from uavqirl.model.scenario import Scenario
from uavqirl.model.team import associate
from uavqirl.reporting.citymaps import draw_city_map
from uavqirl.reporting.fieldmaps import colourbar, draw_field, field_norm
from uavqirl.reporting.style import COLUMN_WIDTH_IN, TICK_PT, TITLE_PT, new_figure, style_axes

__all__ = ["NEVER_SERVED_COLOUR", "UAV_COLOURS", "serving_steps", "team_trajectories_figure"]

UAV_COLOURS = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9")
"""UAV j's colour (Okabe-Ito, colour-blind safe), cycling after six UAVs."""
NEVER_SERVED_COLOUR = "#9E9E9E"
"""A user no UAV served along the flight."""


def serving_steps(scenario: Scenario, trajectories: Sequence[Sequence[Sequence[int]]],
                  arrived: Sequence[bool]) -> NDArray[np.int64]:
    """Which UAV serves each user in each joint step: shape (steps, K), -1 where none does.

    ``trajectories[j]`` are UAV j's cells [ix, iy], its start first, one entry per step until
    it arrived or failed (or the episode ended); ``arrived[j]`` whether it arrived. A path that
    ends before the step budget without arriving ended by failure. In step t a UAV serves if it
    moved (its cell changed: no rebound) and the step did not end its flight by arrival or
    failure.
    """
    n2 = scenario.cells[1]
    rates = np.ascontiguousarray(
        scenario.user_rate_field().reshape(-1, len(scenario.users)), dtype=np.float64)
    steps = max((len(t) - 1 for t in trajectories), default=0)
    out = np.full((steps, len(scenario.users)), -1, dtype=np.int64)
    cells = np.zeros(len(trajectories), dtype=np.int64)
    serving_uavs = np.zeros(len(trajectories), dtype=np.int64)
    serving = np.zeros(len(scenario.users), dtype=np.int64)
    reward = np.zeros(len(trajectories))
    for t in range(steps):
        m = 0
        for j, path in enumerate(trajectories):
            if t + 1 >= len(path):
                continue  # no longer flying
            cells[j] = int(path[t + 1][0]) * n2 + int(path[t + 1][1])
            moved = tuple(path[t + 1]) != tuple(path[t])
            last = len(path) - 1
            # its last step ends the flight by arrival, or by failure if before the budget's end
            leaves = t + 1 == last and (bool(arrived[j]) or last < scenario.max_steps)
            if moved and not leaves:
                serving_uavs[m] = j
                m += 1
        if m:
            associate(rates, cells, serving_uavs, m, serving, reward)
            out[t] = serving
    return out


def team_trajectories_figure(scenario: Scenario, trajectories: Sequence[Sequence[Sequence[int]]],
                             arrived: Sequence[bool], *, title: str | None = None,
                             width_in: float = COLUMN_WIDTH_IN) -> Figure:
    """The team's flight over the rate field and the map, association shown (module docstring).

    Each UAV j: its path (gid ``uav-path-j``), its start (a disc) and its destination (a
    square) in `UAV_COLOURS` [j]; each user a star in the colour of the UAV that served it in
    the most steps (gid ``users-by-uav``), labelled with that UAV and the steps.
    """
    aspect = (scenario.y_m[1] - scenario.y_m[0]) / (scenario.x_m[1] - scenario.x_m[0])
    panel_in = width_in - 0.6
    fig = new_figure(width_in, 1.9 + panel_in * aspect)
    ax = fig.subplots()
    image = draw_field(ax, scenario, field_norm(scenario))
    entries = draw_city_map(ax, scenario)
    handles: list[Any] = []
    labels: list[str] = []
    centre = scenario.cell_centre_m
    for j, path in enumerate(trajectories):
        colour = UAV_COLOURS[j % len(UAV_COLOURS)]
        xy = np.array([centre((int(c[0]), int(c[1]))) for c in path])
        (line,) = ax.plot(xy[:, 0], xy[:, 1], color=colour, lw=1.6, zorder=5,
                          solid_capstyle="round")
        line.set_gid(f"uav-path-{j}")
        ax.plot([xy[0, 0]], [xy[0, 1]], ls="none", marker="o", ms=6, color=colour, mec="black",
                mew=0.6, zorder=7)
        dest = scenario.uav_destination_cells()[j]
        dx, dy = centre((int(dest[0]), int(dest[1])))
        ax.plot([dx], [dy], ls="none", marker="s", ms=6, mfc="white", mec=colour, mew=1.6,
                zorder=7)
        handles.append(Line2D([], [], color=colour, lw=1.6, marker="o", ms=5, mec="black",
                              mew=0.6))
        labels.append(f"UAV {j}: {len(path) - 1} steps, "
                      + ("arrives" if arrived[j] else "does not arrive"))
    served = serving_steps(scenario, trajectories, arrived)
    colours = []
    for k, user in enumerate(scenario.users):
        counts = np.bincount(served[:, k][served[:, k] >= 0], minlength=len(trajectories))
        best = int(np.argmax(counts)) if counts.sum() else -1
        colours.append(NEVER_SERVED_COLOUR if best < 0 else UAV_COLOURS[best % len(UAV_COLOURS)])
        ax.annotate(f"{k + 1}" + (f": UAV {best}, {int(counts[best])}" if best >= 0 else ""),
                    user.position_m, xytext=(4, 4), textcoords="offset points",
                    fontsize=TICK_PT - 1, zorder=9)
    users = ax.scatter([u.position_m[0] for u in scenario.users],
                       [u.position_m[1] for u in scenario.users], marker="*", s=70,
                       c=colours, edgecolors="black", linewidths=0.5, zorder=8)
    users.set_gid("users-by-uav")
    handles.append(Line2D([], [], ls="none", marker="*", ms=8, color=NEVER_SERVED_COLOUR,
                          mec="black", mew=0.5))
    labels.append("user k: the UAV serving it most, steps served (grey: never)")
    handles += [Line2D([], [], ls="none", marker="s", ms=6, mfc="white", mec="black", mew=1.2)]
    labels.append("destination (in its UAV's colour)")
    handles += [h for h, _ in entries]
    labels += [label for _, label in entries]
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    style_axes(ax)
    colourbar(fig, image, [ax], "sum rate R of one UAV (bit/s)")
    fig.legend(handles, labels, loc="outside lower center", ncols=1, fontsize=TICK_PT,
               frameon=False, handletextpad=0.4)
    fig.suptitle(title if title is not None else f"{scenario.name}: {len(trajectories)} UAVs",
                 fontsize=TITLE_PT)
    return fig
