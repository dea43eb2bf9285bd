"""The city map's keys in a scenario file (``[map]``, docs/maps.md) and the rules they obey.

`map_image` checks a map image's path and PNG header (before anything is decoded), `read_map`
turns the validated ``[map]`` table into a `uavqirl.model.world.maps.CityMap` (an image or cell
lists, never both); `check_flight` checks that start and destination are free cells
and that the destination can be reached through free cells within the step budget;
`map_table` writes a map back as the inline cell lists. The keys themselves (type, unit,
default, range) are in `uavqirl.model.scenarios.scenario_format.TABLES`, the map's rules in
`uavqirl.model.world.maps`.
"""

from __future__ import annotations

from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

from uavqirl.model.scenarios.energy_keys import check_budget
from uavqirl.model.scenarios.scenario_format import ScenarioError, format_value
from uavqirl.model.world import channel, maps, png

if TYPE_CHECKING:
    from uavqirl.model.scenarios.scenario import Scenario

__all__ = ["CELL_LISTS", "check_flight", "default_los_mode", "map_image", "map_table",
           "read_map"]

CELL_LISTS = ("buildings", "no_fly", "landing")
"""The keys of ``[map]`` that list cells (the inline form of a map)."""


def _image_path(source: str, image: str) -> Path:
    """``map.image`` resolved: relative to the scenario file (a preset's: the presets folder)."""
    path = Path(image)
    if path.is_absolute():
        return path
    if source.startswith("preset:"):
        return Path(str(resources.files("uavqirl.model.scenarios") / "presets")) / path
    if source.startswith("<") or source.startswith("random layout"):
        return path  # a scenario from memory: relative to the working directory
    return Path(source).parent / path


def map_image(source: str, table: Mapping[str, Any], cells: tuple[int, int]
              ) -> tuple[Path, png.PngHeader] | None:
    """The ``map.image`` path and its PNG header, checked before anything is decoded.

    None without ``map.image``. Raises `ScenarioError` (key ``map.image``) for an image beside
    cell lists, a path that is not a regular file, a file that is not a PNG and an image of
    the wrong size (`uavqirl.model.world.maps.png_header`); the loader checks what decoding it takes
    against the memory limit next, before `read_map` decodes it.
    """
    if "image" not in table:
        return None
    given = [k for k in CELL_LISTS if k in table]
    if given:
        raise ScenarioError(
            source, f"map.image = {format_value(table['image'])}: give either map.image or "
            f"the cell lists (map.{', map.'.join(CELL_LISTS)}), not both (map.{given[0]} is "
            "given too)", key="map.image")
    path = _image_path(source, table["image"])
    try:
        return path, maps.png_header(path, cells)
    except ValueError as err:
        raise _image_error(source, table, path, err) from None


def _image_error(source: str, table: Mapping[str, Any], path: Path, err: ValueError
                 ) -> ScenarioError:
    return ScenarioError(source, f"map.image = {format_value(table['image'])}: {err} ({path})",
                         key="map.image")


def read_map(source: str, table: Mapping[str, Any], cells: tuple[int, int]
             ) -> maps.CityMap | None:
    """The scenario's map from its ``[map]`` keys (validated one by one); None without any.

    Raises `ScenarioError` for an image beside cell lists, a path that is not a regular file,
    a file that is not a PNG, a corrupt image or one of the wrong size (`map_image`), and a
    cell outside the grid.
    """
    if not table:
        return None
    height = table.get("building_height_m")
    image = map_image(source, table, cells)
    if image is not None:
        path = image[0]
        try:
            city = maps.read_png(path, cells)
        except ValueError as err:
            raise _image_error(source, table, path, err) from None
        return maps.CityMap(city.buildings, city.no_fly, city.landing, height, image=str(path))
    try:
        return maps.CityMap.from_cells(cells, table.get("buildings", ()),
                                       table.get("no_fly", ()), table.get("landing", ()),
                                       building_height_m=height)
    except ValueError as err:
        key = f"map.{str(err).split(' = ')[0]}"
        raise ScenarioError(source, f"map.{err}", key=key) from None


def map_table(city: maps.CityMap) -> dict[str, Any]:
    """The ``[map]`` table of a map: its non-empty cell lists and the height where given.

    A map read from an image is written this way too, so that the file stands alone.
    """
    out: dict[str, Any] = {k: v for k, v in city.cell_lists().items() if v}
    if city.building_height_m is not None:
        out["building_height_m"] = city.building_height_m
    return out


def check_flight(s: Scenario, source: str) -> None:
    """Start and destination free; the destination within the step budget through free cells.

    Without a map every cell is free and the distance is the Manhattan one (the message is the
    same as ever); a map adds the blocked-cell and the unreachable-destination errors.
    """
    city = s.city_map
    if city is not None:
        blocked = city.blocked(s.altitude_m)
        for key, point, cell in (("uav.start_m", s.start_m, s.start_cell),
                                 ("uav.destination_m", s.destination_m, s.destination_cell)):
            if blocked[cell]:
                what = ("a no-fly zone" if city.no_fly[cell] else
                        "a building at least as tall as the UAV (uav.altitude_m = "
                        f"{format_value(s.altitude_m)})")
                raise ScenarioError(source, f"{key} = {format_value(point)}: lies in cell "
                                    f"{list(cell)}, which is blocked by {what}; start and "
                                    "destination must be free cells", key=key)
    distance = int(s.free_distance()[s.start_cell])
    through = ""
    if city is not None:
        through = " through free cells"
        if distance == maps.UNREACHABLE:
            raise ScenarioError(
                source, f"uav.destination_m = {format_value(s.destination_m)}: cannot be reached "
                f"from the start (cell {list(s.start_cell)}) through free cells (the map's "
                "no-fly zones and buildings at least as tall as the UAV block it)",
                key="uav.destination_m")
    key, budget, cost = check_budget(s, source)
    if s.max_steps >= distance:
        return
    if key == "uav.max_flight_s":
        raise ScenarioError(
            source, f"uav.max_flight_s = {format_value(s.max_flight_s)}: the destination is "
            f"{distance} steps from the start{through} but floor(E/T) = {s.max_steps}; need "
            f"max_flight_s >= {distance * s.slot_s:.12g} s", key="uav.max_flight_s")
    raise ScenarioError(
        source, f"uav.energy_j = {format_value(budget)}: the destination is {distance} steps "
        f"from the start{through} but floor(E / (P(V) T)) = {s.max_steps} (one slot costs "
        f"P(V) T = {cost:.12g} J); need energy_j >= {distance * cost:.12g} J",
        key="uav.energy_j")


def default_los_mode(model: str, city_map: maps.CityMap | None) -> str:
    """The LoS mode of a scenario without ``channel.los``.

    ``map`` for a map with at least one building and a model with an NLoS path loss, else the
    model's default (`uavqirl.model.world.channel.default_los_mode`).
    """
    if (city_map is not None and city_map.buildings.any()
            and "map" in channel.los_modes(model)):
        return "map"
    return channel.default_los_mode(model)
