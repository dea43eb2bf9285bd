"""Hyperparameter specs: the one place where a learner's defaults and allowed values live.

`Hyperparameter` describes one (name, default, kind, bounds or choices, a line of doc) and
validates values given to it (`HyperparameterError` for a bad one); an algorithm lists its
specs in its ``hyperparameters`` class attribute (`uavqirl.agents.base.Agent`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from uavqirl.model.numbers import format_input

__all__ = ["Hyperparameter", "HyperparameterError"]


class HyperparameterError(ValueError):
    """An unknown algorithm or hyperparameter, or a value out of range. One-line message."""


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
        return out
