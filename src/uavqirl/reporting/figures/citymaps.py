"""A scenario's city map on a figure: buildings, no-fly zones and landing zones over the field.

`draw_city_map` is the one definition of how a map is drawn; every map figure calls it (the
rate field, `rate_field_figure`; the trajectories and the seeds' visit maps,
`uavqirl.reporting.figures.maps.fig3_trajectories`; the policy maps,
`uavqirl.reporting.figures.policymap.qirl_policy_map`). Its layers (`map_layers`), each drawn only
where
it has a cell, each with a ``gid``:

- ``map-blocked``: a building at least as tall as the UAV flies (it blocks flight): solid dark
  grey, covering the rate field, which is defined there but never collected;
- ``map-below``: a building lower than the UAV (it flies over it): a light grey hatch, outlined;
- ``map-no-fly``: a no-fly zone: red hatch over a pale red ground that covers the field;
- ``map-landing``: a start/landing zone: a blue outline.

A hatched or outlined layer's region is outlined along its border (the edges between a cell of
the layer and one outside it), gid ``map-below-outline``, ``map-no-fly-outline`` and
``map-landing``. The layers lie over the rate field and the not-visited cells, under
trajectories, arrows, markers and labels. Without a map nothing is drawn and the figures are as
on an open field.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import PathPatch, Rectangle
from matplotlib.path import Path
from numpy.typing import NDArray

from uavqirl.model.scenarios.scenario import Scenario
from uavqirl.model.world.maps import CityMap
from uavqirl.reporting.figures.fieldmaps import (
    colourbar,
    draw_field,
    draw_markers,
    field_norm,
    user_handle_kwargs,
)
from uavqirl.reporting.style import (
    COLUMN_WIDTH_IN,
    START_COLOUR,
    TICK_PT,
    TITLE_PT,
    new_figure,
    style_axes,
)

__all__ = [
    "BLOCKED_COLOUR",
    "LANDING_COLOUR",
    "LOW_BUILDING_COLOUR",
    "MAP_GIDS",
    "NO_FLY_COLOUR",
    "NO_FLY_FACE",
    "draw_city_map",
    "map_layers",
    "rate_field_figure",
]

BLOCKED_COLOUR = "#3A3A3A"
"""A building the UAV cannot fly over: darker than the rate field's darkest grey."""
LOW_BUILDING_COLOUR = "#6E6E6E"
"""The hatch and outline of a building lower than the UAV."""
NO_FLY_COLOUR = "#D01C1C"
"""A no-fly zone's hatch and outline."""
NO_FLY_FACE = "#F6D0D0"
"""A no-fly zone's ground, under its hatch (covers the rate field)."""
LANDING_COLOUR = "#1F4FE0"
"""A start/landing zone's outline."""
MAP_GIDS = ("map-blocked", "map-below", "map-no-fly", "map-landing")
"""The layers' gids, in drawing order."""

_HATCH_BELOW = "////"
_HATCH_NO_FLY = "xxxx"


def _tall_buildings(city: CityMap, altitude_m: float) -> NDArray[np.bool_]:
    """The buildings at least as tall as the UAV: the map's own blocking rule, no-fly aside."""
    none = np.zeros(city.cells, dtype=np.bool_)
    return np.asarray(CityMap(city.buildings, none, none, city.building_height_m)
                      .blocked(altitude_m))


def map_layers(scenario: Scenario) -> dict[str, NDArray[np.bool_]]:
    """The layers drawn, ``[ix][iy]`` bool each, keyed by gid (`MAP_GIDS`); {} without a map.

    ``map-blocked``: buildings with h >= H; ``map-below``: the other buildings; ``map-no-fly``
    and ``map-landing``: the map's zones. A building inside a no-fly zone is in both its
    building layer and ``map-no-fly``.
    """
    city = scenario.city_map
    if city is None:
        return {}
    tall = _tall_buildings(city, scenario.altitude_m)
    return {"map-blocked": tall, "map-below": city.buildings & ~tall,
            "map-no-fly": np.asarray(city.no_fly), "map-landing": np.asarray(city.landing)}


def _squares(scenario: Scenario, layer: NDArray[np.bool_]) -> Path:
    """The layer's cells as one compound path of squares (metres), filled as their union."""
    w, h = scenario.cell_size_m
    x0, y0 = scenario.x_m[0], scenario.y_m[0]
    unit = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0, 0]], dtype=np.float64)
    cells = np.argwhere(layer).astype(np.float64)
    vertices = ((cells[:, None, :] + unit[None, :, :]) * (w, h) + (x0, y0)).reshape(-1, 2)
    codes = np.tile([Path.MOVETO, Path.LINETO, Path.LINETO, Path.LINETO, Path.CLOSEPOLY],
                    len(cells))
    return Path(vertices, codes)


def _border(scenario: Scenario, layer: NDArray[np.bool_]) -> list[list[tuple[float, float]]]:
    """The edges between a cell of the layer and one outside it (or outside the grid), metres."""
    w, h = scenario.cell_size_m
    x0, y0 = scenario.x_m[0], scenario.y_m[0]
    padded = np.pad(layer, 1)
    inside = padded[1:-1, 1:-1]
    segments = []
    # (neighbour offset, the shared edge's ends relative to the cell's lower-left corner)
    for (dx, dy), (a, b) in (((-1, 0), ((0, 0), (0, 1))), ((1, 0), ((1, 0), (1, 1))),
                             ((0, -1), ((0, 0), (1, 0))), ((0, 1), ((0, 1), (1, 1)))):
        n1, n2 = layer.shape
        neighbour = padded[1 + dx:1 + dx + n1, 1 + dy:1 + dy + n2]
        for ix, iy in np.argwhere(inside & ~neighbour):
            segments.append([(x0 + (ix + a[0]) * w, y0 + (iy + a[1]) * h),
                             (x0 + (ix + b[0]) * w, y0 + (iy + b[1]) * h)])
    return segments


def _layer_style(gid: str) -> dict[str, Any]:
    """The fill of a layer's patch (and of its legend key)."""
    if gid == "map-blocked":
        return {"facecolor": BLOCKED_COLOUR, "edgecolor": BLOCKED_COLOUR, "lw": 0.0}
    if gid == "map-below":
        return {"facecolor": "none", "edgecolor": LOW_BUILDING_COLOUR, "hatch": _HATCH_BELOW,
                "lw": 0.0}
    return {"facecolor": NO_FLY_FACE, "edgecolor": NO_FLY_COLOUR, "hatch": _HATCH_NO_FLY,
            "lw": 0.0}


def _labels(scenario: Scenario) -> dict[str, str]:
    """Each layer's legend entry."""
    city = scenario.city_map
    assert city is not None
    h = city.building_height_m
    height = "" if h is None else f"{h:g} m "
    return {"map-blocked": f"building {height}(blocks flight)",
            "map-below": f"building {height}\n(flown over at H = {scenario.altitude_m:g} m)",
            "map-no-fly": "no-fly zone", "map-landing": "landing zone"}


def draw_city_map(ax: Axes, scenario: Scenario) -> list[tuple[Any, str]]:
    """Draw the scenario's city map on ``ax`` (see the module's docstring); none without a map.

    Returns the legend entries (handle, label) of the layers drawn, in `MAP_GIDS` order.
    """
    layers = map_layers(scenario)
    labels = _labels(scenario) if layers else {}
    entries: list[tuple[Any, str]] = []
    for z, gid in enumerate(MAP_GIDS):
        layer = layers.get(gid)
        if layer is None or not layer.any():
            continue
        zorder = 1.5 + 0.1 * z
        if gid == "map-landing":
            lines = LineCollection(_border(scenario, layer), colors=LANDING_COLOUR, lw=1.1,
                                   zorder=zorder, capstyle="projecting")
            lines.set_gid(gid)
            ax.add_collection(lines)
            entries.append((Rectangle((0, 0), 1, 1, fill=False, edgecolor=LANDING_COLOUR,
                                      lw=1.1), labels[gid]))
            continue
        style = _layer_style(gid)
        patch = PathPatch(_squares(scenario, layer), zorder=zorder, **style)
        patch.set_gid(gid)
        ax.add_patch(patch)
        key = Rectangle((0, 0), 1, 1, **style)
        if gid != "map-blocked":
            colour = style["edgecolor"]
            outline = LineCollection(_border(scenario, layer), colors=colour, lw=0.6,
                                     zorder=zorder, capstyle="projecting")
            outline.set_gid(f"{gid}-outline")
            ax.add_collection(outline)
            key = Rectangle((0, 0), 1, 1, **{**style, "lw": 0.6})
        entries.append((key, labels[gid]))
    return entries


def rate_field_figure(scenario: Scenario, *, title: str | None = None,
                      width_in: float = COLUMN_WIDTH_IN) -> Figure:
    """The rate field over the area with the city map (if any), the users, start, destination.

    One panel: the sum rate per cell (`uavqirl.reporting.figures.fieldmaps.draw_field`, colour bar
    under it), the map (`draw_city_map`), the ground users numbered 1..K in scenario order, the
    start and the destination; a legend names each. Titled ``title`` (default: the scenario's
    name and grid).
    """
    n1, n2 = scenario.cells
    span = max(scenario.x_m[1] - scenario.x_m[0], scenario.y_m[1] - scenario.y_m[0])
    panel_in = width_in - 0.6
    aspect = (scenario.y_m[1] - scenario.y_m[0]) / (scenario.x_m[1] - scenario.x_m[0])
    fig = new_figure(width_in, 1.55 + panel_in * aspect)
    ax = fig.subplots()
    image = draw_field(ax, scenario, field_norm(scenario))
    entries = draw_city_map(ax, scenario)
    cell_pt = 0.85 * panel_in * 72.0 * min(scenario.cell_size_m) / span
    draw_markers(ax, scenario, cell_pt=cell_pt)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    style_axes(ax)
    colourbar(fig, image, [ax], "sum rate R (bit/s)")
    handles: list[Any] = [
        Line2D([], [], **user_handle_kwargs()),
        Line2D([], [], ls="none", marker="o", ms=5.5, color=START_COLOUR, mec="black",
               mew=0.6),
        Line2D([], [], ls="none", marker="s", ms=5.5, mfc="white", mec="black", mew=1.0)]
    labels = ["ground user k (scenario order)", "start", "destination"]
    handles += [h for h, _ in entries]
    labels += [label for _, label in entries]
    fig.legend(handles, labels, loc="outside lower center", ncols=2, fontsize=TICK_PT,
               frameon=False, handletextpad=0.4, columnspacing=1.0)
    fig.suptitle(title if title is not None else f"{scenario.name}: {n1} x {n2} cells",
                 fontsize=TITLE_PT)
    return fig
