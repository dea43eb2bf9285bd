"""The loader's last check: a scenario's rates, arrival bonus and largest return are usable.

`check_rates` computes the rate field (its size checked against the memory limit first) and
refuses, with a one-line `ScenarioError`, a field, a bonus or a largest return that is not
finite or exceeds `RATE_LIMIT` (in bit/s x steps and in the learners' units).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from uavqirl.model.limits import (
    MemoryLimitError,
    check_memory,
    rate_field_bytes,
    shadowing_bytes,
)
from uavqirl.model.scenarios.scenario_format import ScenarioError, format_value
from uavqirl.model.world import channel, shadowing

if TYPE_CHECKING:
    from uavqirl.model.scenarios.scenario import Scenario

__all__ = ["RATE_LIMIT", "check_rates"]

RATE_LIMIT = 1e150
"""The largest rate, bonus or return (bit/s) a scenario may give; far above any physical rate.

Well inside float range, so that sums of returns, the learners' updates and the squares of
returns in statistics cannot overflow."""


def _steps_rule(s: Scenario) -> str:
    """How the scenario's step count is computed, as the messages state it."""
    return "floor(E/T)" if s.step_budget[0] == "uav.max_flight_s" else "floor(E / (P(V) T))"


def _usable(v: float) -> bool:
    return math.isfinite(v) and abs(v) <= RATE_LIMIT


def check_rates(s: Scenario, source: str) -> None:
    """The rate field, the arrival bonus and the largest return are finite (<= RATE_LIMIT).

    The largest return is bounded in bit/s x steps and in the learners' units (rewards divided
    by the largest cell rate); the one rule every layer relies on (a sweep's runs, the
    learners' tables, the records) so that no figure overflows.

    Finite but extreme geometry or radio values (a near-zero altitude or carrier, huge powers
    against tiny noise) would otherwise give infinite rates that every later step trips over.
    """
    n_cells = s.cells[0] * s.cells[1]
    try:  # the rate field is computed here, at load: its size is checked before it is
        shadow = 0 if s.shadowing_db == 0 else shadowing_bytes(
            s.cells, len(s.users), s.shadowing_correlation_m > 0)
        check_memory(rate_field_bytes(n_cells, len(s.users)) + shadow,
                     f"area.cells = {format_value(list(s.cells))}",
                     f"the rate field of {n_cells} cells and {len(s.users)} users")
    except MemoryLimitError as err:
        raise ScenarioError(source, str(err), key="area.cells") from None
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
        raise ScenarioError(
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
