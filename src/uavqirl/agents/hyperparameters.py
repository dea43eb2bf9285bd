"""Hyperparameter specs: the one place where a learner's defaults and allowed values live.

`Hyperparameter` describes one (name, default, kind, bounds or choices, a line of doc, and
where a tuner searches it: `Search`) and validates values given to it (`HyperparameterError`
for a bad one); an algorithm lists its specs in its ``hyperparameters`` class attribute
(`uavqirl.agents.base.Agent`).

**Validity is not the search.** ``low``/``high`` say what a value may be; ``search`` (a
`Search`, or None: not searched, the default kept) says where ``uavqirl tune`` looks, on the
scale `scale_of` gives by the spacing rule the robustness grids use: log-spaced on (0, inf) (and
for integers from 1 up), logit-spaced on (0, 1), linear elsewhere. A value on a closed bound the
scale cannot reach (gamma = 1 on the logit scale) is searched on a ladder: `Search.values`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from uavqirl.model.numbers import format_input

__all__ = ["GAMMA_SEARCH", "Hyperparameter", "HyperparameterError", "Scale", "Search",
           "scale_of"]

Scale = Literal["log", "logit", "linear", "categorical"]


class HyperparameterError(ValueError):
    """An unknown algorithm or hyperparameter, or a value out of range. One-line message."""


@dataclass(frozen=True)
class Search:
    """Where a tuner searches a hyperparameter (`Hyperparameter.search`).

    Parameters
    ----------
    low, high:
        The searched range, inside the validity range, on the hyperparameter's scale
        (`scale_of`); for an integer with ``relative_to = "episodes"`` these are fractions of
        the run's episodes (a schedule length is searched relative to the run).
    values:
        A finite ladder (or a choice's searched subset) instead of a range: searched as
        categories, in order. A ``choice`` with neither searches all its choices.
    relative_to:
        None, or ``"episodes"``: ``low`` and ``high`` scale with the episodes of each run.
    """

    low: float | None = None
    high: float | None = None
    values: tuple[float | int | str, ...] = ()
    relative_to: Literal["episodes"] | None = None


def scale_of(spec: Hyperparameter) -> Scale:
    """The scale a hyperparameter is spaced and searched on (one rule for grids and tuner).

    ``"categorical"`` for a choice; ``"log"`` for a number on
    (0, inf) or an integer bounded below by 1 and not above; ``"logit"`` for a float on (0, 1)
    (bounds 0 and 1, whether they are allowed or not); ``"linear"`` otherwise. A ladder
    (`Search.values`) is searched as categories in its own order, whatever the scale.
    """
    if spec.kind == "choice":
        return "categorical"
    if spec.high is None and spec.low is not None and (
            (spec.kind == "float" and spec.low == 0.0)
            or (spec.kind == "int" and spec.low >= 1)):
        return "log"
    if spec.kind == "float" and spec.low == 0.0 and spec.high == 1.0:
        return "logit"
    return "linear"


@dataclass(frozen=True)
class Hyperparameter:
    """One hyperparameter of an algorithm: its name, default, kind and allowed values.

    Parameters
    ----------
    name:
        The name ``--param NAME=VALUE`` and sweep grids use.
    default:
        The default value (must itself be valid).
    kind:
        ``"float"``, ``"int"`` or ``"choice"`` (a string out of ``choices``).
    low, high:
        Bounds for ``float`` and ``int`` (None: unbounded on that side).
    low_inclusive, high_inclusive:
        Whether the bounds themselves are allowed.
    choices:
        The allowed strings of a ``choice``.
    doc:
        One line: what it is, with its unit where it has one.
    search:
        Where ``uavqirl tune`` searches it (`Search`), or None: not searched (kept at its
        default, or the base set's value).
    """

    name: str
    default: float | int | str
    kind: Literal["float", "int", "choice"]
    low: float | None = None
    high: float | None = None
    low_inclusive: bool = True
    high_inclusive: bool = True
    choices: tuple[str, ...] = ()
    doc: str = ""
    search: Search | None = None

    def __post_init__(self) -> None:
        """Check that the searched range lies inside the valid one (a declaration error)."""
        s = self.search
        if s is None:
            return
        if s.values:
            for v in s.values:
                self.validate(v)
        elif self.kind == "choice":
            return
        elif s.low is None or s.high is None or not s.low < s.high:
            raise ValueError(f"hyperparameter {self.name}: search needs low < high, or values")
        elif s.relative_to is None:
            self.validate(s.low)
            self.validate(s.high)
        elif not 0.0 < s.low < s.high <= 1.0:
            raise ValueError(f"hyperparameter {self.name}: a search relative to the episodes "
                             "needs 0 < low < high <= 1")

    def allowed(self) -> str:
        """The allowed values, in words (for messages and ``uavqirl algorithms``)."""
        if self.kind == "choice":
            return "one of " + ", ".join(f'"{c}"' for c in self.choices)
        what = "a number" if self.kind == "float" else "an integer"
        lo = "-inf" if self.low is None else f"{self.low:g}"
        hi = "inf" if self.high is None else f"{self.high:g}"
        left = "[" if self.low is not None and self.low_inclusive else "("
        right = "]" if self.high is not None and self.high_inclusive else ")"
        return f"{what} in {left}{lo}, {hi}{right}"

    def search_text(self) -> str:
        """Where ``uavqirl tune`` searches it, in words ("-": not searched)."""
        s = self.search
        if s is None:
            return "-"
        if s.values or self.kind == "choice":
            return "{" + ", ".join(f"{v:g}" if isinstance(v, float) else str(v)
                                   for v in (s.values or self.choices)) + "}"
        per = " x episodes" if s.relative_to == "episodes" else ""
        return f"[{s.low:g}, {s.high:g}]{per}, {scale_of(self)}"

    def validate_typed(self, value: Any, algorithm: str = "") -> float | int | str:
        """`validate` for a value read from a file, whose types are strict.

        A number (not a boolean) for ``float`` and ``int``, a string for ``choice``; no text
        is parsed. Raises `HyperparameterError`.
        """
        typed = isinstance(value, str) if self.kind == "choice" else (
            isinstance(value, int | float | np.integer | np.floating)
            and not isinstance(value, bool | np.bool_))
        if not typed:
            where = f"{algorithm}: " if algorithm else ""
            raise HyperparameterError(f"{where}hyperparameter {self.name} = "
                                      f"{format_input(value)}: must be {self.allowed()}")
        return self.validate(value, algorithm)

    def validate(self, value: Any, algorithm: str = "") -> float | int | str:
        """``value`` converted to this kind and checked; raises `HyperparameterError`.

        Strings are parsed (the command line passes ``NAME=VALUE`` as text); booleans are
        refused; an ``int`` accepts an integral float (``2000.0``).
        """
        where = f"{algorithm}: " if algorithm else ""
        bad = (f"{where}hyperparameter {self.name} = {format_input(value)}: must be "
               f"{self.allowed()}")
        if self.kind == "choice":
            if not isinstance(value, str) or value not in self.choices:
                raise HyperparameterError(bad)
            return value
        if isinstance(value, bool):
            raise HyperparameterError(bad)
        number: float | int
        if isinstance(value, str):
            try:
                number = int(value) if self.kind == "int" else float(value)
            except ValueError:
                try:
                    number = float(value)
                except ValueError:
                    raise HyperparameterError(bad) from None
        elif isinstance(value, int | float | np.integer | np.floating):
            number = value.item() if isinstance(value, np.generic) else value
        else:
            raise HyperparameterError(bad)
        if self.kind == "int":
            if isinstance(number, float):
                if not number.is_integer():
                    raise HyperparameterError(bad)
                number = int(number)
        else:
            number = float(number)
        if isinstance(number, float) and math.isnan(number):
            raise HyperparameterError(bad)
        if self.low is not None and (number < self.low or
                                     (number == self.low and not self.low_inclusive)):
            raise HyperparameterError(bad)
        if self.high is not None and (number > self.high or
                                      (number == self.high and not self.high_inclusive)):
            raise HyperparameterError(bad)
        if isinstance(number, float) and math.isinf(number):
            raise HyperparameterError(bad)
        return number

    def to_json_dict(self) -> dict[str, Any]:
        """The spec as plain data (``uavqirl algorithms --json``)."""
        out: dict[str, Any] = {"name": self.name, "kind": self.kind, "default": self.default,
                               "allowed": self.allowed(), "doc": self.doc}
        if self.kind == "choice":
            out["choices"] = list(self.choices)
        else:
            out.update(low=self.low, high=self.high, low_inclusive=self.low_inclusive,
                       high_inclusive=self.high_inclusive)
        out["scale"] = scale_of(self)
        s = self.search
        out["search"] = None if s is None else {
            "low": s.low, "high": s.high, "values": list(s.values or (
                self.choices if self.kind == "choice" else ())), "relative_to": s.relative_to}
        return out


GAMMA_SEARCH = Search(values=(0.9, 0.95, 0.99, 0.995, 0.999, 1.0))
"""Every learner's gamma search: the horizons 1 / (1 - gamma) of 10, 20, 100, 200 and 1000
steps (a 1-2-10 ladder, log-spaced in the horizon, so nearly in the odds gamma / (1 - gamma):
the logit scale), and 1 (the paper's, which no logit range reaches); the defaults' 0.95 is on
it."""
