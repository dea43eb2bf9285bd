"""A team's flight in one figure: every UAV's trajectory in its colour, and who serves whom.

`team_trajectories_figure` draws a recorded joint rollout (the team learners' greedy rollout,
`uavqirl.agents.team.TeamTraining`'s ``trajectories`` and ``serving``): the rate field, the
city map (`uavqirl.reporting.figures.citymaps.draw_city_map`), each UAV's path, start and
destination
in its colour, and each user in the colour of the UAV that served it in the most steps (grey:
never served), with how many steps it was served. Who serves whom is the joint step's own
association as the rollout recorded it (`uavqirl.model.teams.team.team_step`); nothing here
re-derives it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from numpy.typing import ArrayLike

from uavqirl.model.scenarios.scenario import Scenario
from uavqirl.reporting.figures.citymaps import draw_city_map
from uavqirl.reporting.figures.fieldmaps import colourbar, draw_field, field_norm
from uavqirl.reporting.style import COLUMN_WIDTH_IN, TICK_PT, TITLE_PT, new_figure, style_axes

__all__ = ["NEVER_SERVED_COLOUR", "UAV_COLOURS", "team_trajectories_figure"]

UAV_COLOURS = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9")
"""UAV j's colour (Okabe-Ito, colour-blind safe), cycling after six UAVs."""
NEVER_SERVED_COLOUR = "#9E9E9E"
"""A user no UAV served along the flight."""


def team_trajectories_figure(scenario: Scenario, trajectories: Sequence[Sequence[int]],
                             serving: ArrayLike, *, title: str | None = None,
                             width_in: float = COLUMN_WIDTH_IN) -> Figure:
    """The team's flight over the rate field and the map, association shown (module docstring).

    ``trajectories[j]``: UAV j's flat cells (``ix * N2 + iy``), its start first, one per step
    it flew; ``serving`` (steps, K): the UAV that served each user in each joint step, -1 for
    none (`uavqirl.agents.team.TeamTraining`). Each UAV j: its path (gid ``uav-path-j``), its
    start (a disc) and its destination (a square) in `UAV_COLOURS` [j], labelled "arrives" when
    its path ends at its destination; each user a star in the colour of the UAV that served it
    in the most steps, ties to the lower index (gid ``users-by-uav``), labelled with that UAV
    and the steps.
    """
    served = np.asarray(serving, dtype=np.int64)
    if served.ndim != 2 or served.shape[1] != len(scenario.users):
        raise ValueError(f"serving: shape {served.shape}; must be (steps, {len(scenario.users)})")
    aspect = (scenario.y_m[1] - scenario.y_m[0]) / (scenario.x_m[1] - scenario.x_m[0])
    panel_in = width_in - 0.6
    fig = new_figure(width_in, 1.9 + panel_in * aspect)
    ax = fig.subplots()
    image = draw_field(ax, scenario, field_norm(scenario))
    entries = draw_city_map(ax, scenario)
    handles: list[Any] = []
    labels: list[str] = []
    centre = scenario.cell_centre_m
    destinations = scenario.uav_destination_cells()
    for j, path in enumerate(trajectories):
        colour = UAV_COLOURS[j % len(UAV_COLOURS)]
        xy = np.array([centre(scenario.unflat(int(c))) for c in path])
        (line,) = ax.plot(xy[:, 0], xy[:, 1], color=colour, lw=1.6, zorder=5,
                          solid_capstyle="round")
        line.set_gid(f"uav-path-{j}")
        # starts above destinations, the squares larger: a start that is another UAV's
        # destination shows both
        ax.plot([xy[0, 0]], [xy[0, 1]], ls="none", marker="o", ms=6, color=colour, mec="black",
                mew=0.6, zorder=8)
        dest = destinations[j]
        dx, dy = centre((int(dest[0]), int(dest[1])))
        ax.plot([dx], [dy], ls="none", marker="s", ms=9, mfc="white", mec=colour, mew=1.6,
                zorder=7)
        handles.append(Line2D([], [], color=colour, lw=1.6, marker="o", ms=5, mec="black",
                              mew=0.6))
        home = scenario.unflat(int(path[-1])) == tuple(int(c) for c in dest)
        labels.append(f"UAV {j}: {len(path) - 1} steps, "
                      + ("arrives" if home else "does not arrive"))
    colours = []
    for k, user in enumerate(scenario.users):
        counts = np.bincount(served[:, k][served[:, k] >= 0], minlength=len(trajectories))
        best = int(np.argmax(counts)) if counts.sum() else -1
        colours.append(NEVER_SERVED_COLOUR if best < 0 else UAV_COLOURS[best % len(UAV_COLOURS)])
        ax.annotate(f"{k}" + (f": UAV {best}, {int(counts[best])}" if best >= 0 else ""),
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
