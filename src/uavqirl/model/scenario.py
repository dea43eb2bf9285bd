"""Scenario files: the TOML format of docs/scenario.md, validated into an immutable `Scenario`.

One scenario per file, units in key names. ``Scenario.load("paper-env1")`` loads a preset,
``Scenario.load("my.toml")`` a file. Every problem with the input raises `ScenarioError` (a
`ValueError`) whose message is one line naming the file, the dotted key and the value, and saying
what is allowed.
"""

from __future__ import annotations

import difflib
import json
import math
import re
import sys
import tomllib
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from uavqirl.model import channel

FORMULATIONS: tuple[str, ...] = ("paper", "arrive")
"""The MDP formulations (see `uavqirl.model.mdp`)."""

REL_TOL = 1e-9  # tolerance of the "cell side equals V*T" and bandwidth-sum checks


class ScenarioError(ValueError):
    """A scenario file or value is invalid. ``str(err)`` is one line: file, key, value, rule.

    Attributes: ``source`` (the file path, ``preset:NAME`` or ``<string>``), ``key`` (the dotted
    key, e.g. ``uav.altitude_m`` or ``users[2].power_w``; a table name such as ``area``; None
    where no key applies, e.g. a missing file or a TOML syntax error) and ``line`` (the line of
    a TOML syntax error, else None).
    """

    def __init__(self, source: str, message: str, key: str | None = None,
                 line: int | None = None) -> None:
        self.source = source
        self.key = key
        self.line = line
        # One line whatever the input holds (a key or a path may contain a newline).
        text = f"{source}: {message}"
        super().__init__(text.replace("\r", "\\r").replace("\n", "\\n"))


class ScenarioWarning(UserWarning):
    """A scenario is valid but departs from the paper's model (e.g. cell side != V*T)."""


def format_value(value: Any, limit: int = 80) -> str:
    """A value as it would be written in TOML, on one line and at most ``limit`` characters."""
    if isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, str):
        text = json.dumps(value, ensure_ascii=False)  # escapes newlines and quotes, like TOML
    elif isinstance(value, list | tuple):
        text = "[" + ", ".join(format_value(v, limit) for v in value) + "]"
    elif isinstance(value, dict):
        text = "{" + ", ".join(f"{_key(k)} = {format_value(v, limit)}" for k, v in value.items()) + "}"
    elif isinstance(value, int | float):
        text = repr(value)  # nan, inf and -inf read as in TOML
    else:
        text = str(value)  # dates and times
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _key(name: Any) -> str:
    """A key as written in TOML: bare if it can be, else quoted."""
    name = str(name)
    return name if re.fullmatch(r"[A-Za-z0-9_-]+", name) else json.dumps(name, ensure_ascii=False)


# ---------------------------------------------------------------------------------------------
# The schema: every key, its type, unit, default and allowed range (docs/scenario.md mirrors it)
# ---------------------------------------------------------------------------------------------
Check = Callable[[Any], str | None]


@dataclass(frozen=True)
class Key:
    """One key of the scenario format."""

    name: str
    kind: str  # "number", "integer-pair", "number-pair", "string"
    unit: str
    doc: str
    required: bool = True
    default: Any = None
    allowed: str = ""
    check: Check | None = None
    default_doc: str = ""  # how the docs state a default that is not a value

    @property
    def default_text(self) -> str:
        """The default as docs/scenario.md states it: "required", a TOML value, or prose."""
        if self.required:
            return "required"
        return self.default_doc or format_value(self.default)


def _positive(v: float) -> str | None:
    return None if v > 0 else "must be > 0"


def _non_negative(v: float) -> str | None:
    return None if v >= 0 else "must be >= 0"


def _positive_ints(v: tuple[int, int]) -> str | None:
    return None if v[0] >= 1 and v[1] >= 1 else "both cell counts must be integers >= 1"


def _interval(v: tuple[float, float]) -> str | None:
    return None if v[1] > v[0] else "must be [min, max] with max > min"


def _known(options: Callable[[], list[str]]) -> Check:
    def check(v: str) -> str | None:
        names = options()
        if v in names:
            return None
        close = difflib.get_close_matches(v, names, n=1, cutoff=0.5)
        hint = f" (did you mean {format_value(close[0])}?)" if close else ""
        return "must be one of " + ", ".join(format_value(n) for n in names) + hint

    return check


TABLES: dict[str, tuple[Key, ...]] = {
    "": (
        Key("name", "string", "", "scenario name", required=False,
            default_doc="the file's stem", allowed="any string"),
    ),
    "area": (
        Key("x_m", "number-pair", "m", "x extent [x_min, x_max] of the flight area",
            allowed="x_max > x_min", check=_interval),
        Key("y_m", "number-pair", "m", "y extent [y_min, y_max] of the flight area",
            allowed="y_max > y_min", check=_interval),
        Key("cells", "integer-pair", "cells", "grid [N1, N2]: cells along x and along y",
            allowed="integers >= 1", check=_positive_ints),
    ),
    "uav": (
        Key("altitude_m", "number", "m", "flight altitude H", allowed="> 0", check=_positive),
        Key("speed_mps", "number", "m/s", "speed V", allowed="> 0", check=_positive),
        Key("slot_s", "number", "s", "slot length T (one step)", allowed="> 0", check=_positive),
        Key("max_flight_s", "number", "s", "maximum flight time E; an episode has floor(E/T) "
            "steps at most", allowed="> 0, and long enough to reach the destination",
            check=_positive),
        Key("start_m", "number-pair", "m", "start position [x, y] (its cell is the start state)",
            allowed="inside the area"),
        Key("destination_m", "number-pair", "m", "destination [x, y] (its cell is terminal)",
            allowed="inside the area, in another cell than the start"),
    ),
    "channel": (
        Key("model", "string", "", "path-loss model (registry: uavqirl.model.channel)",
            required=False, default="free-space",
            allowed="a registered model", check=_known(lambda: sorted(channel.CHANNEL_MODELS))),
        Key("carrier_hz", "number", "Hz", "carrier frequency f of eq. (1)", allowed="> 0",
            check=_positive),
        Key("bandwidth_hz", "number", "Hz", "system bandwidth B of constraint (3d)",
            allowed="> 0, >= the users' bandwidths summed", check=_positive),
    ),
    "rewards": (
        Key("boundary", "number", "bit/s", "reward of a rebound (a move out of the area)",
            required=False, default=0.0, allowed="any finite number"),
        Key("destination_factor", "number", "", "arriving earns destination_factor x the "
            "largest cell rate", required=False, default=10.0, allowed=">= 0",
            check=_non_negative),
    ),
    "mdp": (
        Key("formulation", "string", "", "MDP formulation (see docs/formulations.md)",
            required=False, default="paper", allowed='"paper" or "arrive"',
            check=_known(lambda: list(FORMULATIONS))),
    ),
    "users": (
        Key("position_m", "number-pair", "m", "ground position [x, y] (z = 0)",
            allowed="any finite pair; outside the area is allowed"),
        Key("power_w", "number", "W", "transmit power P_k", allowed="> 0", check=_positive),
        Key("noise_w", "number", "W", "noise power sigma_k^2", allowed="> 0", check=_positive),
        Key("bandwidth_hz", "number", "Hz", "bandwidth w_k", allowed="> 0", check=_positive),
    ),
}
OPTIONAL_TABLES = ("rewards", "mdp")
REQUIRED_TABLES = ("area", "uav", "channel")
ALL_KEYS = [f"{t}.{k.name}" if t else k.name for t, keys in TABLES.items() for k in keys]


# ---------------------------------------------------------------------------------------------
# The scenario object
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class User:
    """A ground user (GU) k: position on the ground, power, noise and bandwidth."""

    position_m: tuple[float, float]
    power_w: float
    noise_w: float
    bandwidth_hz: float


@dataclass(frozen=True)
class Scenario:
    """A validated, immutable scenario. Build it with `Scenario.load` or `Scenario.from_dict`.

    Arrays are indexed ``[ix][iy]``; a flat cell index is ``ix * N2 + iy``.
    """

    name: str
    x_m: tuple[float, float]
    y_m: tuple[float, float]
    cells: tuple[int, int]
    altitude_m: float
    speed_mps: float
    slot_s: float
    max_flight_s: float
    start_m: tuple[float, float]
    destination_m: tuple[float, float]
    carrier_hz: float
    bandwidth_hz: float
    users: tuple[User, ...]
    channel_model: str = "free-space"
    boundary: float = 0.0
    destination_factor: float = 10.0
    formulation: str = "paper"
    source: str = field(default="<memory>", compare=False)

    def __hash__(self) -> int:
        """The hash of the compared fields (what a frozen dataclass would compute), computed
        once: scenarios key the per-process caches of models and optima, several lookups per
        run of a sweep. Not pickled (`__getstate__`): string hashes differ between processes.
        """
        cached: int | None = self.__dict__.get("_hash")
        if cached is None:
            cached = hash(tuple(getattr(self, f.name) for f in fields(self) if f.compare))
            object.__setattr__(self, "_hash", cached)
        return cached

    # -- loading --------------------------------------------------------------------------
    @classmethod
    def load(cls, name_or_path: str | Path) -> Scenario:
        """Load a preset by name (``paper-env1``, ...) or a TOML file by path."""
        text, source, stem = _read_source(str(name_or_path))
        return cls.from_toml(text, source=source, default_name=stem)

    @classmethod
    def from_toml(cls, text: str, source: str = "<string>", default_name: str = "scenario"
                  ) -> Scenario:
        """Parse and validate TOML text; ``source`` names it in error messages."""
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as err:
            line, detail = _syntax_error_line(err, text)
            raise ScenarioError(source, f"line {line}: TOML syntax error: {detail}",
                                line=line) from None
        return cls.from_dict(data, source=source, default_name=default_name)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "<dict>",
                  default_name: str = "scenario") -> Scenario:
        """Validate a parsed scenario mapping (the TOML structure) into a `Scenario`."""
        return _build(data, source, default_name)

    # -- writing --------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The scenario as the TOML structure (every key explicit, defaults included)."""
        return {
            "name": self.name,
            "area": {"x_m": list(self.x_m), "y_m": list(self.y_m), "cells": list(self.cells)},
            "uav": {
                "altitude_m": self.altitude_m, "speed_mps": self.speed_mps,
                "slot_s": self.slot_s, "max_flight_s": self.max_flight_s,
                "start_m": list(self.start_m), "destination_m": list(self.destination_m),
            },
            "channel": {"model": self.channel_model, "carrier_hz": self.carrier_hz,
                        "bandwidth_hz": self.bandwidth_hz},
            "rewards": {"boundary": self.boundary,
                        "destination_factor": self.destination_factor},
            "mdp": {"formulation": self.formulation},
            "users": [
                {"position_m": list(u.position_m), "power_w": u.power_w, "noise_w": u.noise_w,
                 "bandwidth_hz": u.bandwidth_hz}
                for u in self.users
            ],
        }

    def to_toml(self) -> str:
        """The scenario as a TOML file that loads back to an equal `Scenario`."""
        import tomli_w

        return tomli_w.dumps(self.to_dict())

    # -- geometry -------------------------------------------------------------------------
    @property
    def n_cells(self) -> int:
        """Number of cells N1 * N2."""
        return self.cells[0] * self.cells[1]

    @property
    def cell_size_m(self) -> tuple[float, float]:
        """Cell width (x) and height (y) in metres."""
        return ((self.x_m[1] - self.x_m[0]) / self.cells[0],
                (self.y_m[1] - self.y_m[0]) / self.cells[1])

    @property
    def max_steps(self) -> int:
        """floor(E/T): the most steps an episode has."""
        return math.floor(self.max_flight_s / self.slot_s + 1e-9)

    def cell_of(self, point_m: tuple[float, float]) -> tuple[int, int]:
        """The cell [ix, iy] containing a point of the area; x = x_max lies in the last cell.

        Raises ValueError for a point outside the area (a user may be there: it has no cell).
        """
        x, y = point_m
        if not (self.x_m[0] <= x <= self.x_m[1] and self.y_m[0] <= y <= self.y_m[1]):
            raise ValueError(f"point {format_value(list(point_m))} is outside the area "
                             f"(x in {format_value(list(self.x_m))}, y in {format_value(list(self.y_m))})")
        w, h = self.cell_size_m
        ix = min(math.floor((point_m[0] - self.x_m[0]) / w), self.cells[0] - 1)
        iy = min(math.floor((point_m[1] - self.y_m[0]) / h), self.cells[1] - 1)
        return ix, iy

    def flat(self, cell: tuple[int, int]) -> int:
        """Flat index ix * N2 + iy of a cell (the Discrete observation under `paper`)."""
        return cell[0] * self.cells[1] + cell[1]

    def unflat(self, index: int) -> tuple[int, int]:
        """The cell [ix, iy] of a flat index."""
        return divmod(int(index), self.cells[1])

    @property
    def start_cell(self) -> tuple[int, int]:
        """The start state's cell."""
        return self.cell_of(self.start_m)

    @property
    def destination_cell(self) -> tuple[int, int]:
        """The destination (terminal) cell."""
        return self.cell_of(self.destination_m)

    def cell_centre_m(self, cell: tuple[int, int]) -> tuple[float, float]:
        """Centre [x, y] of a cell, where the UAV flies."""
        w, h = self.cell_size_m
        return self.x_m[0] + (cell[0] + 0.5) * w, self.y_m[0] + (cell[1] + 0.5) * h

    @cached_property
    def _centres_xyz(self) -> NDArray[np.float64]:
        w, h = self.cell_size_m
        xs = self.x_m[0] + (np.arange(self.cells[0]) + 0.5) * w
        ys = self.y_m[0] + (np.arange(self.cells[1]) + 0.5) * h
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        xyz = np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, self.altitude_m)], axis=1)
        return np.asarray(xyz, dtype=np.float64)

    # -- channel --------------------------------------------------------------------------
    @cached_property
    def _user_rates(self) -> NDArray[np.float64]:
        users_xyz = np.array([[*u.position_m, 0.0] for u in self.users], dtype=np.float64)
        rates = channel.user_rates_bps(
            self._centres_xyz,
            users_xyz,
            np.array([u.power_w for u in self.users]),
            np.array([u.noise_w for u in self.users]),
            np.array([u.bandwidth_hz for u in self.users]),
            self.carrier_hz,
            self.channel_model,
        )
        out = rates.reshape(self.cells[0], self.cells[1], len(self.users))
        out.flags.writeable = False
        return out

    def user_rate_field(self) -> NDArray[np.float64]:
        """Each user's rate (bit/s) with the UAV over each cell centre: shape (N1, N2, K)."""
        return self._user_rates

    @cached_property
    def _reward_field(self) -> NDArray[np.float64]:
        field_ = channel.sum_rate_bps(self._user_rates)
        field_.flags.writeable = False
        return field_

    def reward_field(self) -> NDArray[np.float64]:
        """The sum rate R (bit/s) of each cell, shape (N1, N2), indexed [ix][iy] (read-only)."""
        return self._reward_field

    def __getstate__(self) -> dict[str, Any]:
        # Pickle the fields only: the cached values are recomputed (arrays stay read-only; the
        # hash of strings differs from process to process).
        return {k: v for k, v in self.__dict__.items() if k not in _CACHED}


_CACHED = ("_centres_xyz", "_user_rates", "_reward_field", "_hash")


# ---------------------------------------------------------------------------------------------
# Reading and validating
# ---------------------------------------------------------------------------------------------
ScenarioLike = Scenario | str | Path
"""What the functions that take a scenario accept: a `Scenario`, a preset name or a path."""


def as_scenario(scenario: ScenarioLike) -> Scenario:
    """A `Scenario` as it is; a preset name or a TOML path loaded (`Scenario.load`)."""
    if isinstance(scenario, Scenario):
        return scenario
    if isinstance(scenario, str | Path):
        return Scenario.load(scenario)
    raise TypeError(f"scenario must be a Scenario, a preset name or a path, not {scenario!r}")


def preset_names() -> list[str]:
    """Names of the built-in presets."""
    folder = resources.files("uavqirl.model") / "presets"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def preset_text(name: str) -> str:
    """A preset's TOML file, as shipped."""
    if name not in preset_names():
        raise ScenarioError(name, "no such preset (presets: " + ", ".join(preset_names()) + ")")
    return (resources.files("uavqirl.model") / "presets" / f"{name}.toml").read_text(encoding="utf-8")


def _read_source(name_or_path: str) -> tuple[str, str, str]:
    """(text, source label, default name) of a preset name or a file path."""
    path = Path(name_or_path)
    if path.suffix != ".toml" and name_or_path in preset_names():
        return preset_text(name_or_path), f"preset:{name_or_path}", name_or_path
    if not path.is_file():
        hint = "no such file" if not path.exists() else "not a file"
        raise ScenarioError(
            name_or_path,
            f"{hint}, and not a preset (presets: {', '.join(preset_names())})",
        )
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise ScenarioError(name_or_path, f"cannot read: {err}") from None
    return text, str(path), path.stem


def _syntax_error_line(err: tomllib.TOMLDecodeError, text: str) -> tuple[int, str]:
    """(line, message without its position) of a TOML syntax error.

    Python 3.11's tomllib puts the position in the message only: "... (at line 3, column 5)" or
    "... (at end of document)", which is the last line that holds anything.
    """
    message = str(err)
    line = getattr(err, "lineno", None)  # Python >= 3.14
    match = re.search(r" \(at line (\d+), column (\d+)\)$", message)
    if match:
        line = line or int(match.group(1))
        return line, f"{message[: match.start()]} (column {match.group(2)})"
    match = re.search(r" \(at end of document\)$", message)
    if match:
        message = f"{message[: match.start()]} (at end of file)"
    if line is None:
        line = max(1, len(text.rstrip().splitlines()))
    return line, message


def _suggest(key: str, table: str, prefix: str) -> str:
    pool = [k.name for k in TABLES[table]]
    if not table:
        pool += [t for t in TABLES if t]
    close = difflib.get_close_matches(key, pool, n=1, cutoff=0.5)
    if close:
        return f" (did you mean {prefix}{close[0]}?)"
    return " (valid: " + ", ".join(prefix + k for k in pool) + ")"


def _finite(v: float) -> bool:
    try:
        return math.isfinite(v)
    except OverflowError:  # an integer too large for a float
        return False


def _coerce(source: str, dotted: str, spec: Key, value: Any) -> Any:
    """Check a value's type and finiteness; return it as the dataclass wants it."""

    def bad(rule: str) -> ScenarioError:
        return ScenarioError(source, f"{dotted} = {format_value(value)}: {rule}", key=dotted)

    def is_number(v: Any) -> bool:
        return isinstance(v, int | float) and not isinstance(v, bool)

    unit = f" ({spec.unit})" if spec.unit else ""
    if spec.kind == "string":
        if not isinstance(value, str):
            raise bad("must be a string")
        return value
    if spec.kind == "number":
        if not is_number(value):
            raise bad(f"must be a number{unit}")
        if not _finite(value):
            raise bad(f"must be a finite number{unit}")
        return float(value)
    # pairs
    if not isinstance(value, list) or len(value) != 2:
        what = "two integers" if spec.kind == "integer-pair" else "two numbers"
        raise bad(f"must be a list of {what}{unit}")
    if spec.kind == "integer-pair":
        if not all(isinstance(v, int) and not isinstance(v, bool) for v in value):
            raise bad("must be a list of two integers")
        return (int(value[0]), int(value[1]))
    if not all(is_number(v) for v in value):
        raise bad(f"must be a list of two numbers{unit}")
    if not all(_finite(v) for v in value):
        raise bad(f"must be a list of two finite numbers{unit}")
    return (float(value[0]), float(value[1]))


def _table(source: str, data: Mapping[str, Any], table: str, prefix: str
           ) -> dict[str, Any]:
    """Validate one table's keys (unknown, missing, type, range); return name -> value."""
    specs = {k.name: k for k in TABLES[table]}
    for key in data:
        if key not in specs and not (table == "" and key in TABLES and key):
            dotted = f"{prefix}{_key(key)}"
            raise ScenarioError(source, f"unknown key {dotted} = {format_value(data[key], 40)}"
                                f"{_suggest(key, table, prefix)}", key=dotted)
    out: dict[str, Any] = {}
    for name, spec in specs.items():
        dotted = f"{prefix}{name}"
        if name not in data:
            if spec.required:
                raise ScenarioError(source, f"missing required key {dotted} ({spec.doc}"
                                    + (f", {spec.unit}" if spec.unit else "") + ")", key=dotted)
            continue
        value = _coerce(source, dotted, spec, data[name])
        if spec.check is not None:
            problem = spec.check(value)
            if problem:
                unit = f" ({spec.unit})" if spec.unit else ""
                raise ScenarioError(source, f"{dotted} = {format_value(data[name])}: {problem}{unit}",
                                    key=dotted)
        out[name] = value
    return out


def _build(data: Mapping[str, Any], source: str, default_name: str) -> Scenario:
    if not isinstance(data, Mapping):
        raise ScenarioError(source, f"{format_value(data)}: a scenario must be a table (a mapping)")
    top = _table(source, data, "", "")
    tables: dict[str, dict[str, Any]] = {}
    for table in (*REQUIRED_TABLES, *OPTIONAL_TABLES):
        if table not in data:
            if table in OPTIONAL_TABLES:
                tables[table] = {}
                continue
            keys = ", ".join(f"{table}.{k.name}" for k in TABLES[table] if k.required)
            raise ScenarioError(source, f"missing required table [{table}] (with {keys})",
                                key=table)
        if not isinstance(data[table], Mapping):
            raise ScenarioError(source, f"{table} = {format_value(data[table])}: must be a table "
                                f"([{table}])", key=table)
        tables[table] = _table(source, data[table], table, f"{table}.")
    raw_users = data.get("users")
    if raw_users is None or raw_users == []:
        raise ScenarioError(source, f"users = {format_value(raw_users or [])}: no users; at least one "
                            "[[users]] table is required", key="users")
    if not isinstance(raw_users, list):
        raise ScenarioError(source, f"users = {format_value(raw_users)}: must be an array of tables "
                            "([[users]])", key="users")
    for i, raw in enumerate(raw_users):
        if not isinstance(raw, Mapping):
            raise ScenarioError(source, f"users[{i}] = {format_value(raw)}: must be a table "
                                "([[users]])", key=f"users[{i}]")
    users = []
    for i, raw in enumerate(raw_users):
        u = _table(source, raw, "users", f"users[{i}].")
        users.append(User(u["position_m"], u["power_w"], u["noise_w"], u["bandwidth_hz"]))

    area, uav, chan = tables["area"], tables["uav"], tables["channel"]
    rewards, mdp = tables["rewards"], tables["mdp"]
    scenario = Scenario(
        name=top.get("name", default_name),
        x_m=area["x_m"], y_m=area["y_m"], cells=area["cells"],
        altitude_m=uav["altitude_m"], speed_mps=uav["speed_mps"], slot_s=uav["slot_s"],
        max_flight_s=uav["max_flight_s"], start_m=uav["start_m"],
        destination_m=uav["destination_m"],
        carrier_hz=chan["carrier_hz"], bandwidth_hz=chan["bandwidth_hz"],
        channel_model=chan.get("model", "free-space"),
        boundary=rewards.get("boundary", 0.0),
        destination_factor=rewards.get("destination_factor", 10.0),
        formulation=mdp.get("formulation", "paper"),
        users=tuple(users), source=source,
    )
    _check_consistency(scenario, source)
    return scenario


def _inside(s: Scenario, p: tuple[float, float]) -> bool:
    return s.x_m[0] <= p[0] <= s.x_m[1] and s.y_m[0] <= p[1] <= s.y_m[1]


def _caller_level() -> int:
    """The stacklevel of the first frame outside this module (the code that loaded the file)."""
    frame, level = sys._getframe(1), 1
    while frame is not None and frame.f_globals.get("__name__") == __name__:
        frame, level = frame.f_back, level + 1  # type: ignore[assignment]
    return level


def _check_consistency(s: Scenario, source: str) -> None:
    """The rules that involve several keys."""
    area = f"x in [{s.x_m[0]:.12g}, {s.x_m[1]:.12g}], y in [{s.y_m[0]:.12g}, {s.y_m[1]:.12g}]"
    for key, point in (("uav.start_m", s.start_m), ("uav.destination_m", s.destination_m)):
        if not _inside(s, point):
            raise ScenarioError(source, f"{key} = {format_value(point)}: must lie inside the area "
                                f"({area})", key=key)
    if s.formulation == "arrive" and not s.destination_factor > 0:
        raise ScenarioError(
            source, f"rewards.destination_factor = {format_value(s.destination_factor)}: the "
            '"arrive" formulation ([mdp] formulation) needs destination_factor > 0 (a failed '
            "mission repays the bonus)", key="rewards.destination_factor")
    if s.start_cell == s.destination_cell:
        raise ScenarioError(
            source, f"uav.destination_m = {format_value(s.destination_m)}: lies in the start's cell "
            f"{list(s.start_cell)}; start and destination must be in different cells",
            key="uav.destination_m")
    distance = (abs(s.start_cell[0] - s.destination_cell[0])
                + abs(s.start_cell[1] - s.destination_cell[1]))
    if s.max_steps < distance:
        raise ScenarioError(
            source, f"uav.max_flight_s = {format_value(s.max_flight_s)}: the destination is {distance} "
            f"steps from the start but floor(E/T) = {s.max_steps}; need max_flight_s >= "
            f"{distance * s.slot_s:.12g} s", key="uav.max_flight_s")
    total = sum(u.bandwidth_hz for u in s.users)
    if total > s.bandwidth_hz * (1 + REL_TOL):
        raise ScenarioError(
            source, f"channel.bandwidth_hz = {format_value(s.bandwidth_hz)}: the users' bandwidths sum "
            f"to {total:.12g} Hz, above B (constraint 3d: sum of w_k <= B)",
            key="channel.bandwidth_hz")
    side = s.speed_mps * s.slot_s
    for axis, size in zip("xy", s.cell_size_m, strict=True):
        if abs(size - side) > REL_TOL * side:
            warnings.warn(
                f"{source}: area.cells = {format_value(list(s.cells))}: cell side along {axis} is "
                f"{size:.12g} m but V*T = {side:.12g} m; the paper's grid side equals V*T "
                "(one step moves one cell regardless)", ScenarioWarning,
                stacklevel=_caller_level())
            break


def key_table() -> list[tuple[str, Key]]:
    """(dotted key, spec) for every key, for documentation and tests."""
    rows = []
    for table, keys in TABLES.items():
        for k in keys:
            dotted = k.name if not table else (f"users[i].{k.name}" if table == "users"
                                               else f"{table}.{k.name}")
            rows.append((dotted, k))
    return rows
