"""Several UAVs in a scenario file: ``uav.start_m`` and ``uav.destination_m`` as lists of pairs.

One pair is one UAV (the scenario as it always was); a list of pairs gives one start and one
destination per UAV, UAV j the j-th entry of each (a list of one pair is that pair). All UAVs
share the other ``[uav]`` keys. `check_uavs` checks what the lists must satisfy: as many
destinations as starts, each point inside the area, each UAV's start and destination in
different cells, the starts in distinct cells, the destinations in distinct cells, and each
UAV's flight as one UAV's (start and destination free cells on a map, the destination reachable
from its start within the steps, through free cells). One UAV's start may be another's
destination. Every problem raises a one-line `ScenarioError` naming the key (``uav.start_m[j]``
for UAV j's entry) and the value.
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

from uavqirl.model.scenarios.map_keys import check_flight
from uavqirl.model.scenarios.scenario_format import ScenarioError, format_value

if TYPE_CHECKING:
    from uavqirl.model.scenarios.scenario import Scenario

__all__ = ["MultiUAVError", "Point", "UAVTeam", "check_uavs", "one_point", "uav_points",
           "uav_scenario"]

Point = tuple[float, float]
"""A position [x, y] in metres."""

SHARED = ("_centres_xyz", "_shadowing", "_user_rates", "_reward_field", "_free", "_los")
"""A scenario's cached arrays that do not depend on the start and destination."""


class MultiUAVError(ScenarioError):
    """A scenario of several UAVs handed to a part that flies one (one line, like any)."""


def uav_points(value: Point | tuple[Point, ...]) -> tuple[Point, ...]:
    """``uav.start_m`` or ``uav.destination_m`` as one pair per UAV."""
    if value and isinstance(value[0], tuple):
        return tuple(value)
    return (value,)  # type: ignore[return-value]


class UAVTeam:
    """The `uavqirl.model.scenarios.scenario.Scenario` methods of several UAVs (a base class)."""

    start_m: Point | tuple[Point, ...]
    destination_m: Point | tuple[Point, ...]

    if TYPE_CHECKING:
        def cell_of(self, point_m: Point) -> tuple[int, int]:
            """The scenario's `uavqirl.model.scenarios.scenario.Scenario.cell_of`."""

    @property
    def n_uavs(self) -> int:
        """The number of UAVs: 1 for a pair ``uav.start_m``, else the length of its list."""
        return len(uav_points(self.start_m))

    def uav_starts_m(self) -> tuple[Point, ...]:
        """Each UAV's start [x, y] (one entry for one UAV)."""
        return uav_points(self.start_m)

    def uav_destinations_m(self) -> tuple[Point, ...]:
        """Each UAV's destination [x, y] (one entry for one UAV)."""
        return uav_points(self.destination_m)

    def uav_start_cells(self) -> tuple[tuple[int, int], ...]:
        """Each UAV's start cell [ix, iy]."""
        return tuple(self.cell_of(p) for p in self.uav_starts_m())

    def uav_destination_cells(self) -> tuple[tuple[int, int], ...]:
        """Each UAV's destination cell [ix, iy]."""
        return tuple(self.cell_of(p) for p in self.uav_destinations_m())

    def uav_scenario(self, j: int) -> Scenario:
        """UAV ``j``'s own one-UAV scenario (`uav_scenario`)."""
        return uav_scenario(self, j)  # type: ignore[arg-type]


def uav_scenario(s: Scenario, j: int) -> Scenario:
    """UAV ``j``'s own one-UAV scenario: ``s`` with UAV j's start and destination.

    Its rates (and map) are ``s``'s, shared rather than recomputed; for one UAV, ``j = 0``
    gives ``s`` itself.
    """
    if not 0 <= j < s.n_uavs:
        raise ValueError(f"UAV {j!r}: the scenario has UAVs 0..{s.n_uavs - 1}")
    if s.n_uavs == 1:
        return s
    one = replace(s, start_m=s.uav_starts_m()[j], destination_m=s.uav_destinations_m()[j])
    for name in SHARED:  # hand the computed arrays over
        if name in s.__dict__:
            object.__setattr__(one, name, s.__dict__[name])
    return one


def one_point(s: Scenario, key: str, value: Point | tuple[Point, ...]) -> Point:
    """``value`` as one pair; a team's list raises `MultiUAVError` (the parts that fly one)."""
    if s.n_uavs != 1:
        raise MultiUAVError(
            s.source, f"{key} = {format_value(as_toml(value))}: the scenario has {s.n_uavs} "
            "UAVs, and this part flies one; for a team use uavqirl.multi.parallel_env, "
            "uavqirl.plan (up to 8 UAVs) or uavqirl.agents.team.train_team", key=key)
    return uav_points(value)[0]


def as_toml(value: Point | tuple[Point, ...]) -> list[float] | list[list[float]]:
    """A pair, or a tuple of pairs, as TOML writes it (lists)."""
    points = [list(p) for p in uav_points(value)]
    return points[0] if len(points) == 1 and not isinstance(value[0], tuple) else points


def check_uavs(s: Scenario, source: str) -> None:
    """The rules of the UAVs' starts and destinations (the module docstring).

    Each UAV's flight (free start and destination cells, the destination reachable within the
    steps, through free cells on a map) is `uavqirl.model.scenarios.map_keys.check_flight` of its
    own
    scenario; for a team the messages name ``uav.start_m[j]`` and "UAV j's destination".
    """
    starts, dests = uav_points(s.start_m), uav_points(s.destination_m)
    if len(starts) != len(dests):
        raise ScenarioError(
            source, f"uav.destination_m = {format_value(as_toml(s.destination_m))}: "
            f"{len(dests)} destination(s) for {len(starts)} start(s) (uav.start_m); give one "
            "per UAV", key="uav.destination_m")
    many = len(starts) > 1
    for j, (start, dest) in enumerate(zip(starts, dests, strict=True)):
        _check_uav(s, source, f"[{j}]" if many else "", start, dest)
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
    for j in range(len(starts)):
        try:
            check_flight(s.uav_scenario(j), source)
        except ScenarioError as err:
            if not many:
                raise
            raise _of_uav(err, j, source) from None


def _of_uav(err: ScenarioError, j: int, source: str) -> ScenarioError:
    """UAV j's flight error, its message and key naming UAV j."""
    text = str(err)[len(source) + 2:] if str(err).startswith(f"{source}: ") else str(err)
    key = err.key
    for name in ("uav.start_m", "uav.destination_m"):
        if key == name:
            key = f"{name}[{j}]"
            text = text.replace(f"{name} = ", f"{name}[{j}] = ", 1)
    text = text.replace("the destination is", f"UAV {j}'s destination is", 1)
    return ScenarioError(source, text, key=key)


def _inside(s: Scenario, p: Point) -> bool:
    return s.x_m[0] <= p[0] <= s.x_m[1] and s.y_m[0] <= p[1] <= s.y_m[1]


def _check_uav(s: Scenario, source: str, index: str, start: Point, dest: Point) -> None:
    """One UAV's start and destination: inside the area, in different cells.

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
