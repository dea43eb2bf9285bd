"""The loader's size check, first, and its last check, that the rates are usable.

`check_load_memory` estimates, from the sizes alone and before anything large is allocated
(a map image decoded, the distances through free cells, the rate field), what loading the
scenario takes (`uavqirl.model.limits.scenario_bytes`) and refuses it over the memory limit
with a one-line `ScenarioMemoryError`. `check_rates` computes the rate field and refuses, with a
one-line `ScenarioError`, a field, a bonus or a largest return that is not finite or exceeds
`RATE_LIMIT` (in bit/s x steps and in the learners' units).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from uavqirl.model.limits import MemoryLimitError, check_memory, scenario_bytes
from uavqirl.model.scenarios.map_keys import map_image
from uavqirl.model.scenarios.scenario_format import TABLES, ScenarioError, format_value
from uavqirl.model.scenarios.uav_keys import uav_points
from uavqirl.model.world import channel, maps, shadowing

if TYPE_CHECKING:
    from uavqirl.model.scenarios.scenario import Scenario

__all__ = ["RADIO_KEYS", "RATE_LIMIT", "ScenarioMemoryError", "check_load_memory", "check_rates",
           "radio_culprits"]

RATE_LIMIT = 1e150
"""The largest rate, bonus or return (bit/s) a scenario may give; far above any physical rate.

Well inside float range, so that sums of returns, the learners' updates and the squares of
returns in statistics cannot overflow."""


class ScenarioMemoryError(ScenarioError, MemoryLimitError):
    """Loading a scenario would exceed the memory limit.

    Both a `ScenarioError` (``source``, ``key`` = ``area.cells``) and a
    `uavqirl.model.limits.MemoryLimitError`.
    """


def check_load_memory(source: str, values: Mapping[str, Any], n_users: int,
                      map_table: Mapping[str, Any]) -> None:
    """Refuse, before anything large is allocated, a scenario too large to load.

    ``values`` are the scenario's validated fields (``cells``, ``start_m``, the shadowing's),
    ``map_table`` its ``[map]`` keys. A map image's path and header are checked first
    (`uavqirl.model.scenarios.map_keys.map_image`: a regular file, a PNG, the grid's size), then the
    estimate (`uavqirl.model.limits.scenario_bytes`) against the memory limit: a
    `ScenarioMemoryError` naming ``area.cells``.
    """
    cells = values["cells"]
    image = map_image(source, map_table, cells)
    shadow = None if values["shadowing_db"] == 0 else values["shadowing_correlation_m"] > 0
    estimate = scenario_bytes(cells, n_users, len(uav_points(values["start_m"])),
                              has_map=bool(map_table), shadowing=shadow,
                              image_bytes=0 if image is None else maps.png_map_bytes(image[1]))
    n_cells = cells[0] * cells[1]
    what = f"the rate field of {n_cells} cells and {n_users} users"
    what += ", the distances through free cells" + (" and the map" if map_table else "")
    try:
        check_memory(estimate, f"area.cells = {format_value(list(cells))}",
                     f"loading the scenario ({what})")
    except MemoryLimitError as err:  # over the limit, or the limit's setting malformed
        raise ScenarioMemoryError(source, str(err), key="area.cells") from None


def _steps_rule(s: Scenario) -> str:
    """How the scenario's step count is computed, as the messages state it."""
    return "floor(E/T)" if s.step_budget[0] == "uav.max_flight_s" else "floor(E / (P(V) T))"


def _usable(v: float) -> bool:
    return math.isfinite(v) and abs(v) <= RATE_LIMIT


RADIO_KEYS = ("a", "b", "eta_los_db", "eta_nlos_db", "shadowing_db")
"""The optional ``[channel]`` keys that can drive every rate to 0 or to infinity on their own
(an excess loss, an S-curve parameter, the shadowing's sigma): messages about unusable rates
name those of them that cause the problem (`radio_culprits`)."""


def _largest_rate(s: Scenario) -> float | None:
    """A scenario's largest cell rate; None unless its rates are usable.

    Usable: finite, at most `RATE_LIMIT` and positive somewhere.
    """
    try:
        rates = s.user_rate_field()
    except (ValueError, ArithmeticError):
        return None
    if not np.all(np.isfinite(rates) & (np.abs(rates) <= RATE_LIMIT)):
        return None
    largest = float(np.max(s.reward_field()))
    return largest if largest > 0 else None


def radio_culprits(s: Scenario) -> list[str]:
    """The `RADIO_KEYS` (``key = value``) that make a scenario's rates unusable.

    Found by putting the keys set away from their defaults back: if with all of them at their
    defaults the rates are usable (finite, at most `RATE_LIMIT`, positive somewhere), the
    culprits are those that, kept alone, make the rates unusable or lower the largest rate
    (an excess loss of 1e4 dB on LoS and on NLoS links: both); else there are none (the cause is
    elsewhere: the geometry, the powers, the noise).
    """
    keys = [k for k in TABLES["channel"] if k.name in RADIO_KEYS
            and getattr(s, k.field) != k.default]

    def largest_without(chosen: list[Any]) -> float | None:
        return _largest_rate(dataclasses.replace(s, **{k.field: k.default for k in chosen}))

    reference = largest_without(keys) if keys else None
    if reference is None:
        return []
    culprits = [k for k in keys
                if (alone := largest_without([o for o in keys if o is not k])) is None
                or alone < reference]
    return [f"channel.{k.name} = {format_value(getattr(s, k.field))}"
            for k in culprits or keys]


def _culprit_error(s: Scenario, source: str, message: str) -> ScenarioError | None:
    """The error naming `radio_culprits` first, when there are any."""
    culprits = radio_culprits(s)
    if not culprits:
        return None
    return ScenarioError(source, f"{', '.join(culprits)}: {message}",
                         key=culprits[0].split(" = ")[0])


def check_rates(s: Scenario, source: str) -> None:
    """The rate field, the arrival bonus and the largest return are finite (<= RATE_LIMIT).

    The largest return is bounded in bit/s x steps and in the learners' units (rewards divided
    by the largest cell rate); the one rule every layer relies on (a sweep's runs, the
    learners' tables, the records) so that no figure overflows.

    Finite but extreme geometry or radio values (a near-zero altitude or carrier, huge powers
    against tiny noise) would otherwise give infinite rates that every later step trips over.
    The rate field's size was checked before (`check_load_memory`).
    """
    limit = f"must be finite and at most {RATE_LIMIT:g} bit/s"
    hint = ("(an extreme uav.altitude_m, channel.carrier_hz, or the user's position_m, power_w, "
            "noise_w or bandwidth_hz)")
    try:
        rates = s.user_rate_field()
    except shadowing.ShadowingError as err:
        raise ScenarioError(source, str(err), key=err.key) from None
    except channel.NonFinitePathLoss as err:
        cell = list(s.unflat(err.position))
        key = f"users[{err.user}]"
        raise ScenarioError(
            source, f"{key}: non-finite path loss {format_value(err.value)} dB over cell {cell} "
            f"(channel model {format_value(s.channel_model)}); it must be finite {hint}",
            key=key) from None
    except ValueError as err:  # a registered model that returned the wrong shape
        raise ScenarioError(source, f"channel.model = {format_value(s.channel_model)}: {err}",
                            key="channel.model") from None
    bad = np.argwhere(~(np.isfinite(rates) & (np.abs(rates) <= RATE_LIMIT)))
    if bad.size:
        ix, iy, k = (int(i) for i in bad[0])
        key = f"users[{k}]"
        what = (f"{key}'s rate over cell {[ix, iy]} is "
                f"{format_value(float(rates[ix, iy, k]))} bit/s; it {limit}")
        raise _culprit_error(s, source, what) or ScenarioError(
            source, f"{key}: the rate over cell {[ix, iy]} is "
            f"{format_value(float(rates[ix, iy, k]))} bit/s; it {limit} {hint}", key=key)
    field_ = s.reward_field()
    bad = np.argwhere(~(np.isfinite(field_) & (np.abs(field_) <= RATE_LIMIT)))
    if bad.size:
        ix, iy = (int(i) for i in bad[0])
        raise ScenarioError(
            source, f"users: the users' rates summed over cell {[ix, iy]} give R = "
            f"{format_value(float(field_[ix, iy]))} bit/s; R {limit}", key="users")
    if not _usable(s.boundary):
        raise ScenarioError(
            source, f"rewards.boundary = {format_value(s.boundary)}: {limit}",
            key="rewards.boundary")
    max_rate = float(np.max(field_))
    if not max_rate > 0:
        what = ("the rate of every cell is 0 bit/s (every user's SNR P / (sigma^2 10^(PL/10)) "
                "or rate underflows); the rate must be > 0 somewhere (the arrival bonus and the "
                "learners' reward scale are multiples of the largest rate)")
        raise _culprit_error(s, source, what) or ScenarioError(
            source, f"users: {what} {hint}", key="users")
    bonus = s.destination_factor * max_rate
    if not _usable(bonus):
        raise ScenarioError(
            source, f"rewards.destination_factor = {format_value(s.destination_factor)}: the "
            f"arrival bonus destination_factor x max R = {format_value(bonus)} bit/s {limit}",
            key="rewards.destination_factor")
    bound = float(s.max_steps) * max(max_rate, abs(s.boundary)) + bonus
    if not _usable(bound):
        budget_key, budget, _ = s.step_budget
        key = "rewards.boundary" if abs(s.boundary) > max_rate else budget_key
        value = s.boundary if key == "rewards.boundary" else budget
        step = format_value(max(max_rate, abs(s.boundary)))
        raise ScenarioError(
            source, f"{key} = {format_value(value)}: a return can reach {_steps_rule(s)} x "
            f"max(max R, abs(boundary)) + bonus = {s.max_steps} x {step} + "
            f"{format_value(bonus)} = {format_value(bound)} bit/s; it {limit}", key=key)
    # The learners see rewards divided by max R: there too the largest return must be usable.
    if max_rate > 0 and not _usable(bound / max_rate):
        key = "rewards.boundary" if abs(s.boundary) > max_rate else "rewards.destination_factor"
        value = s.boundary if key == "rewards.boundary" else s.destination_factor
        raise ScenarioError(
            source, f"{key} = {format_value(value)}: a return in the learners' units (rewards "
            f"divided by max R = {format_value(max_rate)} bit/s) can reach "
            f"{format_value(bound / max_rate)}; it must be finite and at most {RATE_LIMIT:g}",
            key=key)
