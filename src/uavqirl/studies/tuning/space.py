"""A learner's search space as Optuna distributions, read from its hyperparameter table.

The one definition is each `uavqirl.agents.Hyperparameter`'s ``search`` (`uavqirl.agents.
Search`): a learner's searched hyperparameters are those with one, on the scale
`uavqirl.agents.hyperparameters.scale_of` gives (the robustness grids' spacing rule). Optuna
sees, per searched hyperparameter:

- ``log``: ``FloatDistribution(low, high, log=True)`` (an integer: ``IntDistribution(..., log=
  True)``); ``linear``: the same without ``log``;
- ``logit`` (a float on (0, 1)): the base-10 log of the odds p / (1 - p), uniform between
  those of ``low`` and ``high``, under the name ``"NAME (log10 odds)"``; the value is
  p = o / (1 + o) with o = 10 ** coordinate, to 12 significant digits (so that
  a decimal value round-trips exactly);
- a ladder or a choice: ``CategoricalDistribution`` of its values in order;
- ``relative_to = "episodes"``: the bounds are those fractions of the run's episodes.

`decode` turns Optuna's coordinates back into hyperparameter values (every value checked
against its validity range); `describe` gives the space as plain data (records, report).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import optuna
from optuna.distributions import (
    BaseDistribution,
    CategoricalDistribution,
    FloatDistribution,
    IntDistribution,
)

from uavqirl.agents import Hyperparameter, get_algorithm
from uavqirl.agents.hyperparameters import scale_of

__all__ = ["Dimension", "decode", "describe", "search_space", "suggest"]


@dataclass(frozen=True)
class Dimension:
    """One searched hyperparameter: its spec, Optuna name, distribution and scale."""

    spec: Hyperparameter
    key: str
    distribution: BaseDistribution
    scale: str
    low: float | None
    high: float | None
    values: tuple[Any, ...]

    def decode(self, coordinate: Any) -> float | int | str:
        """The hyperparameter value of Optuna's ``coordinate``, validated."""
        value = coordinate
        if self.scale == "logit" and not self.values:
            odds = 10.0 ** float(coordinate)
            # 12 significant digits: a value written as a decimal comes back as itself
            value = float(f"{odds / (1.0 + odds):.12g}")
        return self.spec.validate(value)

    def contains(self, value: Any) -> bool:
        """Whether ``value`` is a point of this dimension (a ladder's value, or in range)."""
        if self.values:
            return value in self.values
        dist = self.distribution
        assert isinstance(dist, FloatDistribution | IntDistribution)
        return bool(dist.low <= self.encode(value) <= dist.high)

    def encode(self, value: Any) -> Any:
        """Optuna's coordinate of a value (for enqueued or grid trials)."""
        if self.scale == "logit" and not self.values:
            p = float(value)
            return math.log10(p / (1.0 - p))
        return value


def _odds10(p: float) -> float:
    return math.log10(p / (1.0 - p))


def _dimension(spec: Hyperparameter, episodes: int) -> Dimension:
    s = spec.search
    assert s is not None
    scale = scale_of(spec)
    if s.values or spec.kind == "choice":
        values = tuple(s.values or spec.choices)
        return Dimension(spec, spec.name, CategoricalDistribution(values),
                         "categorical", None, None, values)
    assert s.low is not None
    assert s.high is not None
    low, high = float(s.low), float(s.high)
    if s.relative_to == "episodes":
        low, high = low * episodes, high * episodes
    if spec.kind == "int":
        lo, hi = max(1, math.ceil(low)), max(1, math.floor(high))
        lo = int(spec.validate(lo))
        hi = max(lo, int(spec.validate(hi)))
        return Dimension(spec, spec.name, IntDistribution(lo, hi, log=scale == "log"), scale,
                         lo, hi, ())
    if scale == "logit":
        return Dimension(spec, f"{spec.name} (log10 odds)",
                         FloatDistribution(_odds10(low), _odds10(high)), scale, low, high, ())
    return Dimension(spec, spec.name, FloatDistribution(low, high, log=scale == "log"), scale,
                     low, high, ())


def search_space(algorithm: str, episodes: int) -> dict[str, Dimension]:
    """The searched hyperparameters of ``algorithm`` by name, for runs of ``episodes``."""
    cls = get_algorithm(algorithm)
    out = {h.name: _dimension(h, episodes) for h in cls.hyperparameters if h.search is not None}
    if not out:
        raise ValueError(f"--algorithm {algorithm}: it declares no searched hyperparameter "
                         "(Hyperparameter.search)")
    return out


def suggest(trial: optuna.Trial, space: Mapping[str, Dimension]) -> dict[str, Any]:
    """Ask the trial for every dimension; the decoded values by hyperparameter name."""
    out: dict[str, Any] = {}
    for name, d in space.items():
        dist = d.distribution
        if isinstance(dist, CategoricalDistribution):
            coordinate: Any = trial.suggest_categorical(d.key, list(dist.choices))
        elif isinstance(dist, IntDistribution):
            coordinate = trial.suggest_int(d.key, dist.low, dist.high, log=dist.log)
        else:
            assert isinstance(dist, FloatDistribution)
            coordinate = trial.suggest_float(d.key, dist.low, dist.high, log=dist.log)
        out[name] = d.decode(coordinate)
    return out


def decode(params: Mapping[str, Any], space: Mapping[str, Dimension]) -> dict[str, Any]:
    """The hyperparameter values of a finished trial's ``params`` (Optuna's coordinates)."""
    return {name: d.decode(params[d.key]) for name, d in space.items()}


def describe(space: Mapping[str, Dimension]) -> dict[str, dict[str, Any]]:
    """The space as plain data: scale, bounds (in values, not coordinates) and ladder."""
    return {name: {"scale": d.scale, "low": d.low, "high": d.high, "values": list(d.values),
                   "optuna": d.key} for name, d in space.items()}
