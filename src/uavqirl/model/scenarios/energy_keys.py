"""The energy model's keys in a scenario file (docs/energy.md).

`read_rotary_wing` reads the ``[uav.rotary_wing]`` sub-table and checks the budget key each
energy model requires and the keys it refuses; `check_budget` checks that a scenario's step
budget pays for a finite number of steps. The keys themselves (type, unit, default, range) are
in `uavqirl.model.scenarios.scenario_format.TABLES`; the physics in `uavqirl.model.world.energy`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from uavqirl.model.scenarios.scenario_format import (
    SCENARIO_DEFAULTS,
    TABLES,
    ScenarioError,
    format_value,
    read_table,
)
from uavqirl.model.world import energy

if TYPE_CHECKING:
    from uavqirl.model.scenarios.scenario import Scenario

ROTARY_WING = "rotary_wing"
"""The sub-table of ``[uav]`` that holds the rotary-wing propulsion parameters."""


def read_rotary_wing(source: str, raw_uav: Mapping[str, Any], uav: Mapping[str, Any]
                     ) -> energy.RotaryWing:
    """The ``[uav.rotary_wing]`` parameters; the keys each energy model requires or refuses.

    ``raw_uav`` is the ``[uav]`` table as parsed, ``uav`` its keys as `read_table` checked them.
    """
    model = uav.get("energy_model", SCENARIO_DEFAULTS["energy_model"])
    needed, refused = (("energy_j", "max_flight_s") if model == "rotary-wing"
                       else ("max_flight_s", "energy_j"))
    spec = {k.name: k for k in TABLES["uav"]}[needed]
    if needed not in uav:
        raise ScenarioError(source, f"missing required key uav.{needed} ({spec.doc}, "
                            f"{spec.unit}; required with uav.energy_model = "
                            f"{format_value(model)})", key=f"uav.{needed}")
    for key in (refused, ROTARY_WING) if model != "rotary-wing" else (refused,):
        if key in raw_uav:
            rule = ("the budget is uav.energy_j" if model == "rotary-wing"
                    else 'only with uav.energy_model = "rotary-wing"')
            raise ScenarioError(source, f"uav.{key} = {format_value(raw_uav[key])}: refused with "
                                f"uav.energy_model = {format_value(model)} ({rule})",
                                key=f"uav.{key}")
    raw = raw_uav.get(ROTARY_WING, {})
    table = f"uav.{ROTARY_WING}"
    if not isinstance(raw, Mapping):
        raise ScenarioError(source, f"{table} = {format_value(raw)}: must be a table "
                            f"([{table}])", key=table)
    values = read_table(source, raw, table, f"{table}.")
    return energy.RotaryWing(**{k.field: values[k.name] for k in TABLES[table]
                                if k.name in values})


def check_budget(s: Scenario, source: str) -> tuple[str, float, float]:
    """The step budget (`Scenario.step_budget`), checked to give a finite step count."""
    try:
        key, budget, cost = s.step_budget
    except (ArithmeticError, ValueError):  # extreme propulsion parameters
        key, budget, cost = "uav.energy_j", s.energy_j or math.nan, math.nan
    if not (math.isfinite(cost) and cost > 0):
        raise ScenarioError(
            source, f"uav.{ROTARY_WING} = {format_value(rotary_wing_table(s.rotary_wing))}: one "
            f"slot's propulsion energy P(V) T at V = {format_value(s.speed_mps)} m/s is "
            + ("not computable (overflow)" if math.isnan(cost) else f"{format_value(cost)} J")
            + "; it must be finite and > 0", key=f"uav.{ROTARY_WING}")
    if not math.isfinite(budget / cost):
        raise ScenarioError(
            source, f"{key} = {format_value(budget)}: pays for {format_value(budget / cost)} "
            f"slots of {cost:.12g} {'s' if key == 'uav.max_flight_s' else 'J'}; the step count "
            "must be finite", key=key)
    return key, budget, cost


def rotary_wing_table(rotary_wing: energy.RotaryWing) -> dict[str, float]:
    """The ``[uav.rotary_wing]`` table of a `energy.RotaryWing`: key -> value."""
    return {k.name: getattr(rotary_wing, k.field) for k in TABLES[f"uav.{ROTARY_WING}"]}


__all__ = ["ROTARY_WING", "check_budget", "read_rotary_wing", "rotary_wing_table"]
