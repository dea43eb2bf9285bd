"""The scenario file format: every key once (type, unit, default, range), and its validation.

`TABLES` is the one statement of the format. The `uavqirl.model.scenarios.scenario.Scenario`
dataclass
takes its defaults from it (`SCENARIO_DEFAULTS`), the loader reads and checks each table with
`read_table`, ``Scenario.to_dict`` writes the tables back in its order, and `key_table` lists it
for docs/scenario.md (whose table the tests compare with it). Every problem raises
`ScenarioError`, one line naming the file, the dotted key and the value.
"""

from __future__ import annotations

import difflib
import json
import math
import re
import tomllib
import unicodedata
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from uavqirl.model.world import channel, energy, fading

FORMULATIONS: tuple[str, ...] = ("paper", "arrive")
"""The MDP formulations (see `uavqirl.model.uav.mdp`)."""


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
        text = text.replace("\r", "\\r").replace("\n", "\\n")
        super().__init__(_escape_controls(text))


class ScenarioWarning(UserWarning):
    """A scenario is valid but departs from the paper's model (e.g. cell side != V*T)."""


def format_value(value: Any, limit: int = 80) -> str:
    """A value as it would be written in TOML, on one line and at most ``limit`` characters."""
    if isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, str):
        text = _escape_controls(json.dumps(value, ensure_ascii=False))  # like TOML
    elif isinstance(value, list | tuple):
        text = "[" + ", ".join(format_value(v, limit) for v in value) + "]"
    elif isinstance(value, dict):
        text = "{" + ", ".join(f"{toml_key(k)} = {format_value(v, limit)}"
                               for k, v in value.items()) + "}"
    elif isinstance(value, int | float):
        text = repr(value)  # nan, inf and -inf read as in TOML
    else:
        text = str(value)  # dates and times
    return text if len(text) <= limit else text[: limit - 3] + "..."


def toml_key(name: Any) -> str:
    """A key as written in TOML: bare if it can be, else quoted."""
    text = str(name)
    if re.fullmatch(r"[A-Za-z0-9_-]+", text):
        return text
    return _escape_controls(json.dumps(text, ensure_ascii=False))


def _escape_controls(text: str) -> str:
    r"""JSON text with the control characters JSON leaves raw (DEL, C1) escaped as ``\uXXXX``.

    A message then never carries a terminal escape code to the terminal.
    """
    return "".join(f"\\u{ord(c):04x}" if unicodedata.category(c) == "Cc" else c for c in text)


# ---------------------------------------------------------------------------------------------
# The schema: every key, its type, unit, default and allowed range (docs/scenario.md mirrors it)
# ---------------------------------------------------------------------------------------------
Check = Callable[[Any], str | None]


@dataclass(frozen=True)
class Key:
    """One key of the scenario format.

    ``attr`` is the attribute of `uavqirl.model.scenarios.scenario.Scenario` (or, in ``[[users]]``,
    of
    `uavqirl.model.scenarios.scenario.User`) that holds the key's value; empty means the key's own
    name.
    """

    name: str
    kind: str  # "number", "integer", "integer-pair", "number-pair", "string", "cell-list"
    unit: str
    doc: str
    required: bool = True
    default: Any = None
    allowed: str = ""
    check: Check | None = None
    default_doc: str = ""  # how the docs state a default that is not a value
    attr: str = ""
    omit_default: bool = False  # Scenario.to_dict leaves the key out while it holds its default

    @property
    def field(self) -> str:
        """The attribute that holds the key's value."""
        return self.attr or self.name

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


def has_control_characters(text: str) -> bool:
    """Whether ``text`` holds a control character (C0, DEL or C1: terminal escape codes)."""
    return any(unicodedata.category(c) == "Cc" for c in text)


def _printable(v: str) -> str | None:
    return "must not contain control characters" if has_control_characters(v) else None


def _known(options: Callable[[], list[str]]) -> Check:
    def check(v: str) -> str | None:
        names = options()
        if v in names:
            return None
        close = difflib.get_close_matches(v, names, n=1, cutoff=0.5)
        hint = f" (did you mean {format_value(close[0])}?)" if close else ""
        return "must be one of " + ", ".join(format_value(n) for n in names) + hint

    return check


def _rotary_wing_key(name: str, unit: str, doc: str) -> Key:
    """A key of ``[uav.rotary_wing]``: optional, its default the `energy.RotaryWing` one."""
    return Key(name, "number", unit, f"{doc} of the rotary-wing propulsion power (only under "
               '"rotary-wing")', required=False, default=getattr(energy.DEFAULT_ROTARY_WING, name),
               allowed="> 0", check=_positive)


TABLES: dict[str, tuple[Key, ...]] = {
    "": (
        Key("name", "string", "", "scenario name", required=False,
            default_doc="the file's stem", allowed="any string without control characters",
            check=_printable),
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
        Key("energy_model", "string", "", "how the step budget is set: a flight time "
            "(max_flight_s) or a propulsion energy (energy_j, see docs/energy.md)",
            required=False, default=energy.ENERGY_MODELS[0],
            allowed='"flight-time" or "rotary-wing"',
            check=_known(lambda: list(energy.ENERGY_MODELS))),
        Key("max_flight_s", "number", "s", "maximum flight time E; an episode has floor(E/T) "
            "steps at most", required=False, default_doc='required under "flight-time"',
            allowed='> 0, and long enough to reach the destination; only under "flight-time"',
            check=_positive),
        Key("energy_j", "number", "J", "energy budget E; every slot costs P(V) T and an episode "
            "has floor(E / (P(V) T)) steps at most", required=False,
            default_doc='required under "rotary-wing"',
            allowed='> 0, and long enough to reach the destination; only under "rotary-wing"',
            check=_positive),
        Key("start_m", "number-pairs", "m", "start position [x, y] (its cell is the start "
            "state), or a list of them, one per UAV",
            allowed="inside the area; a list: distinct cells, as many as destinations"),
        Key("destination_m", "number-pairs", "m", "destination [x, y] (its cell is terminal), "
            "or a list of them, one per UAV",
            allowed="inside the area, in another cell than the start; a list: distinct cells, "
            "each reachable from its UAV's start"),
    ),
    "uav.rotary_wing": tuple(
        _rotary_wing_key(*spec) for spec in (
            ("weight_n", "N", "aircraft weight W"),
            ("air_density_kg_m3", "kg/m^3", "air density rho"),
            ("rotor_radius_m", "m", "rotor radius R"),
            ("rotor_disc_area_m2", "m^2", "rotor disc area A"),
            ("blade_angular_velocity_rad_s", "rad/s", "blade angular velocity Omega"),
            ("tip_speed_mps", "m/s", "tip speed of the rotor blade U_tip"),
            ("rotor_solidity", "", "rotor solidity s"),
            ("fuselage_drag_ratio", "", "fuselage drag ratio d0"),
            ("induced_power_correction", "", "incremental correction factor to induced power k"),
            ("profile_drag_coefficient", "", "profile drag coefficient delta"),
        )),
    "channel": (
        Key("model", "string", "", "path-loss model (registry: uavqirl.model.world.channel)",
            required=False, default="free-space", attr="channel_model",
            allowed="a registered model", check=_known(channel.model_names)),
        Key("carrier_hz", "number", "Hz", "carrier frequency f of eq. (1)", allowed="> 0",
            check=_positive),
        Key("bandwidth_hz", "number", "Hz", "system bandwidth B of constraint (3e)",
            allowed="> 0, >= the users' bandwidths summed", check=_positive),
        Key("los", "string", "", "how line of sight enters the rate (see docs/channel.md)",
            required=False, attr="channel_los",
            default_doc='"map" over a [map] with buildings and a model with an NLoS path loss; '
            'else "expected-path-loss" for a model with an NLoS path loss, else "los"',
            allowed='"los", "expected-path-loss", "expected-rate", or "map" (needs a [map]); '
            'a mode the model has', check=_known(lambda: list(channel.LOS_MODES))),
        Key("environment", "string", "", "Al-Hourani environment: picks a, b, eta_los_db and "
            "eta_nlos_db", required=False, attr="channel_environment",
            default_doc='required with model "al-hourani"',
            allowed='"suburban", "urban", "dense-urban" or "highrise"; al-hourani only',
            check=_known(lambda: list(channel.AL_HOURANI_ENVIRONMENTS))),
        Key("a", "number", "", "Al-Hourani S-curve parameter a (overrides the environment's)",
            required=False, attr="al_hourani_a", default_doc="the environment's",
            allowed="> 0; al-hourani only", check=_positive),
        Key("b", "number", "1/deg", "Al-Hourani S-curve parameter b (overrides the "
            "environment's)", required=False, attr="al_hourani_b",
            default_doc="the environment's", allowed="> 0; al-hourani only", check=_positive),
        Key("eta_los_db", "number", "dB", "Al-Hourani mean excess loss of LoS links eta_LoS "
            "(overrides the environment's)", required=False, attr="al_hourani_eta_los_db",
            default_doc="the environment's", allowed=">= 0; al-hourani only",
            check=_non_negative),
        Key("eta_nlos_db", "number", "dB", "Al-Hourani mean excess loss of NLoS links "
            "eta_NLoS (overrides the environment's)", required=False,
            attr="al_hourani_eta_nlos_db", default_doc="the environment's",
            allowed=">= 0; al-hourani only", check=_non_negative),
        Key("shadowing_db", "number", "dB", "standard deviation sigma of each user's log-normal "
            "shadowing field (see docs/shadowing.md)", required=False, default=0.0,
            omit_default=True, allowed=">= 0", check=_non_negative),
        Key("shadowing_correlation_m", "number", "m", "correlation distance d of the "
            "shadowing, exp(-dist/d) between cell centres; 0: independent cells",
            required=False, default=0.0, omit_default=True,
            allowed=">= 0, and not too long for the grid", check=_non_negative),
        Key("shadowing_seed", "integer", "", "seed of the shadowing fields (fixed per scenario)",
            required=False, default=0, omit_default=True, allowed="integer >= 0",
            check=lambda v: None if v >= 0 else "must be >= 0"),
        Key("fading", "string", "", "small-scale fading of every link (see docs/fading.md)",
            required=False, default="none", omit_default=True,
            allowed='"none", "rayleigh" or "rician"',
            check=_known(lambda: list(fading.FADING_MODELS))),
        Key("rician_k_db", "number", "dB", "Rician K factor", required=False,
            default_doc='required with fading "rician"',
            allowed='any finite number; with fading "rician" only'),
        Key("fading_rewards", "string", "", "the rewards the env and learners see: the expected "
            'rates, or rates drawn each step from the fading ("sampled")', required=False,
            default="expected", omit_default=True,
            allowed='"expected", "sampled" (needs fading, or los = "expected-rate")',
            check=_known(lambda: ["expected", "sampled"])),
    ),
    "rewards": (
        Key("boundary", "number", "bit/s", "reward of a rebound (a move out of the area or "
            "into a blocked cell of the map)",
            required=False, default=0.0,
            allowed="any finite number, at most 1e150 in size"),
        Key("destination_factor", "number", "", "arriving earns destination_factor x the "
            "largest cell rate", required=False, default=10.0, allowed=">= 0",
            check=_non_negative),
    ),
    "mdp": (
        Key("formulation", "string", "", "MDP formulation (see docs/formulations.md)",
            required=False, default=FORMULATIONS[0], allowed='"paper" or "arrive"',
            check=_known(lambda: list(FORMULATIONS))),
    ),
    "map": (
        Key("image", "string", "", "city map as a PNG (red: no-fly zone, green: building, "
            "blue: start/landing zone; north-up, see docs/maps.md), path relative to the "
            "scenario file", required=False, default_doc="none",
            allowed="a PNG N1 pixels wide and N2 high; not beside the cell lists"),
        Key("buildings", "cell-list", "cells", "building cells [[ix, iy], ...]",
            required=False, default_doc="[]", allowed="cells of the grid; not beside map.image"),
        Key("no_fly", "cell-list", "cells", "no-fly cells [[ix, iy], ...]", required=False,
            default_doc="[]", allowed="cells of the grid; not beside map.image"),
        Key("landing", "cell-list", "cells", "start/landing zone cells [[ix, iy], ...] (drawn; "
            "no effect on flight)", required=False, default_doc="[]",
            allowed="cells of the grid; not beside map.image"),
        Key("building_height_m", "number", "m", "height h of every building; a building at "
            "least as tall as the UAV blocks flight", required=False,
            default_doc="taller than any UAV", allowed="> 0", check=_positive),
    ),
    "users": (
        Key("position_m", "number-pair", "m", "ground position [x, y] (z = 0)",
            allowed="any finite pair; outside the area is allowed"),
        Key("power_w", "number", "W", "transmit power P_k", allowed="> 0", check=_positive),
        Key("noise_w", "number", "W", "noise power sigma_k^2", required=False,
            default_doc="required unless noise_psd_dbm_hz is given",
            allowed="> 0; not beside noise_psd_dbm_hz", check=_positive),
        Key("bandwidth_hz", "number", "Hz", "bandwidth w_k", allowed="> 0", check=_positive),
        Key("noise_psd_dbm_hz", "number", "dBm/Hz", "noise power spectral density N0 "
            "(thermal: -174); sigma_k^2 = 10^((N0 + NF - 30) / 10) w_k", required=False,
            default_doc="none: give it or noise_w", allowed="any finite number; not beside "
            "noise_w"),
        Key("noise_figure_db", "number", "dB", "receiver noise figure NF, added to "
            "noise_psd_dbm_hz", required=False, default_doc="0",
            allowed=">= 0; only with noise_psd_dbm_hz", check=_non_negative),
    ),
}
OPTIONAL_TABLES = ("rewards", "mdp", "map")
REQUIRED_TABLES = ("area", "uav", "channel")
SCENARIO_TABLES = ("area", "uav", "channel", "rewards", "mdp")
"""The tables of one value each (``[[users]]`` is an array), in the order of `TABLES`."""

SCENARIO_DEFAULTS: dict[str, Any] = {
    k.field: k.default for t in SCENARIO_TABLES for k in TABLES[t] if not k.required}
"""The `Scenario` attribute of each optional key and its default (``name`` has none: its
default is the file's stem)."""


def key_table() -> list[tuple[str, Key]]:
    """(dotted key, spec) for every key, for documentation and tests."""
    rows = []
    for table, keys in TABLES.items():
        for k in keys:
            dotted = k.name if not table else (f"users[i].{k.name}" if table == "users"
                                               else f"{table}.{k.name}")
            rows.append((dotted, k))
    return rows


# ---------------------------------------------------------------------------------------------
# Validating
# ---------------------------------------------------------------------------------------------
def syntax_error_line(err: tomllib.TOMLDecodeError, text: str) -> tuple[int, str]:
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


def _sub_table(table: str, key: str) -> str:
    """The name in `TABLES` of the table ``key`` opens inside ``table`` (e.g. uav.rotary_wing)."""
    return f"{table}.{key}" if table else key


def _suggest(key: str, table: str, prefix: str) -> str:
    pool = [k.name for k in TABLES[table]]
    pool += [t.rpartition(".")[2] for t in TABLES if t and t.rpartition(".")[0] == table]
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
    if spec.kind == "integer":
        if not (isinstance(value, int) and not isinstance(value, bool)):
            raise bad("must be an integer")
        return int(value)
    if spec.kind == "number":
        if not is_number(value):
            raise bad(f"must be a number{unit}")
        if not _finite(value):
            raise bad(f"must be a finite number{unit}")
        return float(value)
    if spec.kind == "number-pairs":
        return _coerce_points(value, bad, unit)
    if spec.kind == "cell-list":
        if not isinstance(value, list):
            raise bad("must be a list of cells [[ix, iy], ...]")
        for i, cell in enumerate(value):
            if not (isinstance(cell, list) and len(cell) == 2 and all(
                    isinstance(v, int) and not isinstance(v, bool) for v in cell)):
                raise ScenarioError(source, f"{dotted}[{i}] = {format_value(cell)}: must be a "
                                    "cell [ix, iy] of two integers", key=f"{dotted}[{i}]")
        return [(int(c[0]), int(c[1])) for c in value]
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


def _coerce_points(value: Any, bad: Callable[[str], ScenarioError], unit: str) -> Any:
    """A pair [x, y] as a tuple, or a list of pairs (one per UAV) as a tuple of tuples.

    A list of one pair is that pair: one UAV, the same scenario as the pair written alone.
    """
    def number(v: Any) -> bool:
        return isinstance(v, int | float) and not isinstance(v, bool)

    def pair(v: Any) -> tuple[float, float] | None:
        if isinstance(v, list) and len(v) == 2 and all(number(x) for x in v):
            return (float(v[0]), float(v[1]))
        return None

    if isinstance(value, list) and value and all(isinstance(v, list) for v in value):
        points = [pair(v) for v in value]
        if any(p is None for p in points):
            raise bad(f"must be a pair [x, y] or a list of pairs [[x, y], ...]{unit}")
        if not all(_finite(x) for p in points if p is not None for x in p):
            raise bad(f"must hold finite numbers{unit}")
        return points[0] if len(points) == 1 else tuple(points)
    one = pair(value)
    if one is None:
        raise bad(f"must be a list of two numbers{unit} (or a list of such pairs, one per UAV)")
    if not all(_finite(v) for v in one):
        raise bad(f"must be a list of two finite numbers{unit}")
    return one


def read_table(source: str, data: Mapping[str, Any], table: str, prefix: str
               ) -> dict[str, Any]:
    """Validate one table's keys (unknown, missing, type, range); return name -> value.

    The keys the table leaves out are absent from the result (only optional keys may be).
    """
    specs = {k.name: k for k in TABLES[table]}
    for key in data:
        if key not in specs and not (key and _sub_table(table, key) in TABLES):
            dotted = f"{prefix}{toml_key(key)}"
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
                raise ScenarioError(source, f"{dotted} = {format_value(data[name])}: "
                                    f"{problem}{unit}", key=dotted)
        out[name] = value
    return out


# ---------------------------------------------------------------------------------------------
# The rules between channel keys
# ---------------------------------------------------------------------------------------------
def user_noise(source: str, i: int, u: Mapping[str, Any], raw: Mapping[str, Any]
               ) -> tuple[float, float | None, float | None]:
    """User i's (noise_w, noise_psd_dbm_hz, noise_figure_db): exactly one form of noise.

    ``u`` holds the user's validated keys (`read_table`), ``raw`` the same as written (for the
    messages). ``noise_w`` is sigma^2 in W either way; the other two are None for a user
    given ``noise_w``.
    """
    key = f"users[{i}]."
    if "noise_w" in u and "noise_psd_dbm_hz" in u:
        raise ScenarioError(
            source, f"{key}noise_psd_dbm_hz = {format_value(raw['noise_psd_dbm_hz'])}: give "
            f"either {key}noise_w or {key}noise_psd_dbm_hz, not both (noise_w = "
            f"{format_value(raw['noise_w'])})", key=f"{key}noise_psd_dbm_hz")
    if "noise_w" in u and "noise_figure_db" in u:
        raise ScenarioError(
            source, f"{key}noise_figure_db = {format_value(raw['noise_figure_db'])}: only with "
            f"{key}noise_psd_dbm_hz, not beside {key}noise_w", key=f"{key}noise_figure_db")
    if "noise_psd_dbm_hz" in u:
        noise = channel.thermal_noise_w(u["noise_psd_dbm_hz"], u.get("noise_figure_db", 0.0),
                                        u["bandwidth_hz"])
        if not (noise > 0 and math.isfinite(noise)):
            raise ScenarioError(
                source, f"{key}noise_psd_dbm_hz = {format_value(raw['noise_psd_dbm_hz'])}: gives "
                f"a noise power sigma^2 = {format_value(noise)} W; it must be > 0 and finite",
                key=f"{key}noise_psd_dbm_hz")
        return noise, u["noise_psd_dbm_hz"], u.get("noise_figure_db")
    if "noise_w" not in u:
        raise ScenarioError(source, f"missing required key {key}noise_w (noise power "
                            f"sigma_k^2, W; or {key}noise_psd_dbm_hz, dBm/Hz)",
                            key=f"{key}noise_w")
    return u["noise_w"], None, None


AL_HOURANI_KEYS = ("environment", "a", "b", "eta_los_db", "eta_nlos_db")
"""The [channel] keys of the al-hourani model only."""


def check_channel_keys(table: Mapping[str, Any], altitude_m: float | None, source: str,
                       has_map: bool = False) -> None:
    """The rules between channel.model, its parameters, channel.los, the map and the altitude.

    ``table`` and ``altitude_m`` as written (already validated key by key), for the messages;
    ``has_map``: whether the scenario has a ``[map]`` (which ``los = "map"`` needs).
    """
    model = table.get("model", SCENARIO_DEFAULTS["channel_model"])
    if model == "al-hourani" and "environment" not in table:
        envs = ", ".join(format_value(e) for e in channel.AL_HOURANI_ENVIRONMENTS)
        raise ScenarioError(source, f"missing required key channel.environment (one of {envs}; "
                            'required with channel.model = "al-hourani")',
                            key="channel.environment")
    for name in AL_HOURANI_KEYS:
        if model != "al-hourani" and name in table:
            raise ScenarioError(
                source, f"channel.{name} = {format_value(table[name])}: only with "
                f'channel.model = "al-hourani" (the model is {format_value(model)})',
                key=f"channel.{name}")
    mode = table.get("los")
    if mode == "map" and not has_map:
        raise ScenarioError(source, 'channel.los = "map": needs a [map] (a city map with '
                            "buildings), which the scenario lacks", key="channel.los")
    if mode is not None and mode not in channel.los_modes(model):
        modes = ", ".join(format_value(m) for m in channel.los_modes(model))
        raise ScenarioError(
            source, f"channel.los = {format_value(mode)}: channel model {format_value(model)} "
            f"has no NLoS path loss; it supports {modes} only", key="channel.los")
    try:
        fading.validate_fading(table.get("fading", SCENARIO_DEFAULTS["fading"]),
                               table.get("rician_k_db"))
    except ValueError as err:
        key = "channel.rician_k_db" if "rician_k_db" in str(err) else "channel.fading"
        raise ScenarioError(source, str(err).replace("'", '"'), key=key) from None
    fading_name = table.get("fading", SCENARIO_DEFAULTS["fading"])
    los_mode = mode if mode is not None else channel.default_los_mode(model)
    if (table.get("fading_rewards") == "sampled" and fading_name == "none"
            and los_mode != "expected-rate"):
        raise ScenarioError(
            source, 'channel.fading_rewards = "sampled": nothing to sample (channel.fading = '
            f'"none" and LoS mode {format_value(los_mode)}): give channel.fading "rayleigh" or '
            '"rician", or channel.los = "expected-rate"', key="channel.fading_rewards")
    problem = None if altitude_m is None else channel.altitude_problem(model, altitude_m)
    if problem:
        raise ScenarioError(source, f"uav.altitude_m = {format_value(altitude_m)}: {problem}",
                            key="uav.altitude_m")
