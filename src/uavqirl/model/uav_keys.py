"""Several UAVs in a scenario file: ``uav.start_m`` and ``uav.destination_m`` as lists of pairs.

One pair is one UAV (the scenario as it always was); a list of pairs gives one start and one
destination per UAV, UAV j the j-th entry of each (a list of one pair is that pair). All UAVs
share the other ``[uav]`` keys. `check_uavs` checks what the lists must satisfy: as many
destinations as starts, each point inside the area, each UAV's start and destination in
different cells, the starts in distinct cells, the destinations in distinct cells, and each
destination reachable from its UAV's start within the steps. One UAV's start may be another's
destination. Every problem raises a one-line `ScenarioError` naming the key (``uav.start_m[j]``
for UAV j's entry) and the value.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from uavqirl.model.scenario_format import ScenarioError, format_value

if TYPE_CHECKING:
    from uavqirl.model.scenario import Point, Scenario

__all__ = ["MultiUAVError", "check_uavs", "uav_points"]


class MultiUAVError(ScenarioError):
    """A scenario of several UAVs handed to a part that flies one (one line, like any)."""


def uav_points(value: Point | tuple[Point, ...]) -> tuple[Point, ...]:
    """``uav.start_m`` or ``uav.destination_m`` as one pair per UAV."""
    if value and isinstance(value[0], tuple):
        return tuple(value)
    return (value,)  # type: ignore[return-value]


def as_toml(value: Point | tuple[Point, ...]) -> list[float] | list[list[float]]:
    """A pair, or a tuple of pairs, as TOML writes it (lists)."""
    points = [list(p) for p in uav_points(value)]
    return points[0] if len(points) == 1 and not isinstance(value[0], tuple) else points


def check_uavs(s: Scenario, source: str, key: str, budget: float, cost: float) -> None:
    """The rules of the UAVs' starts and destinations (the module docstring).

    ``key``, ``budget`` and ``cost``: the step budget's key, value and cost of one step
    (`uavqirl.model.energy_keys.check_budget`), for the reachability message.
    """
    starts, dests = uav_points(s.start_m), uav_points(s.destination_m)
    if len(starts) != len(dests):
        raise ScenarioError(
            source, f"uav.destination_m = {format_value(as_toml(s.destination_m))}: "
            f"{len(dests)} destination(s) for {len(starts)} start(s) (uav.start_m); give one "
            "per UAV", key="uav.destination_m")
    for j, (start, dest) in enumerate(zip(starts, dests, strict=True)):
        _check_uav(s, source, "" if len(starts) == 1 else f"[{j}]", start, dest, key, budget,
                   cost)
    for name, points in (("uav.start_m", starts), ("uav.destination_m", dests)):
        cells = [s.cell_of(p) for p in points]
        for j, cell in enumerate(cells):
            if cell in cells[:j]:
                i = cells.index(cell)
                what = "starts" if name == "uav.start_m" else "destinations"
                raise ScenarioError(
                    source, f"{name}[{j}] = {format_value(points[j])}: lies in cell "
                    f"{list(cell)}, as {name}[{i}] does; the UAVs' {what} must be distinct "
                    "cells", key=f"{name}[{j}]")


def _inside(s: Scenario, p: Point) -> bool:
    return s.x_m[0] <= p[0] <= s.x_m[1] and s.y_m[0] <= p[1] <= s.y_m[1]


def _check_uav(s: Scenario, source: str, index: str, start: Point, dest: Point, key: str,
               budget: float, cost: float) -> None:
    """One UAV's start and destination: inside the area, distinct cells, reachable in time.

    ``index`` is ``""`` for one UAV (the messages of a one-UAV file), ``"[j]"`` for UAV j.
    """
    area = f"x in [{s.x_m[0]:.12g}, {s.x_m[1]:.12g}], y in [{s.y_m[0]:.12g}, {s.y_m[1]:.12g}]"
    for name, point in ((f"uav.start_m{index}", start), (f"uav.destination_m{index}", dest)):
        if not _inside(s, point):
            raise ScenarioError(source, f"{name} = {format_value(point)}: must lie inside the "
                                f"area ({area})", key=name)
    start_cell, dest_cell = s.cell_of(start), s.cell_of(dest)
    if start_cell == dest_cell:
        raise ScenarioError(
            source, f"uav.destination_m{index} = {format_value(dest)}: lies in the start's "
            f"cell {list(start_cell)}; start and destination must be in different cells",
            key=f"uav.destination_m{index}")
    distance = abs(start_cell[0] - dest_cell[0]) + abs(start_cell[1] - dest_cell[1])
    if s.max_steps < distance:
        what = "the destination" if not index else f"UAV {index[1:-1]}'s destination"
        if key == "uav.max_flight_s":
            raise ScenarioError(
                source, f"uav.max_flight_s = {format_value(s.max_flight_s)}: {what} is "
                f"{distance} steps from the start but floor(E/T) = {s.max_steps}; need "
                f"max_flight_s >= {distance * s.slot_s:.12g} s", key="uav.max_flight_s")
        raise ScenarioError(
            source, f"uav.energy_j = {format_value(budget)}: {what} is {distance} steps "
            f"from the start but floor(E / (P(V) T)) = {s.max_steps} (one slot costs P(V) T = "
            f"{cost:.12g} J); need energy_j >= {distance * cost:.12g} J", key="uav.energy_j")
