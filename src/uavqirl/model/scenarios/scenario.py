"""Scenario files: the TOML format of docs/scenario.md, validated into an immutable `Scenario`.

One scenario per file, units in key names. ``Scenario.load("paper-env1")`` loads a preset,
``Scenario.load("my.toml")`` a file. Every problem with the input raises `ScenarioError` (a
`ValueError`) whose message is one line naming the file, the dotted key and the value, and saying
what is allowed. The keys themselves (type, unit, default, range) are stated once, in
`uavqirl.model.scenarios.scenario_format`; this module builds the `Scenario` object from them and
checks
the rules that involve several keys.
"""

from __future__ import annotations

import inspect
import math
import tomllib
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from uavqirl.model.scenarios.checks import RATE_LIMIT, check_rates
from uavqirl.model.scenarios.energy_keys import (
    ROTARY_WING,
    read_rotary_wing,
    rotary_wing_table,
)
from uavqirl.model.scenarios.map_keys import default_los_mode, map_table, read_map
from uavqirl.model.scenarios.preset_files import preset_names, preset_text, read_source
from uavqirl.model.scenarios.scenario_format import (
    FORMULATIONS,
    OPTIONAL_TABLES,
    REQUIRED_TABLES,
    SCENARIO_DEFAULTS,
    SCENARIO_TABLES,
    TABLES,
    Key,
    ScenarioError,
    ScenarioWarning,
    check_channel_keys,
    format_value,
    has_control_characters,
    key_table,
    read_table,
    syntax_error_line,
    user_noise,
)
from uavqirl.model.scenarios.uav_keys import (
    MultiUAVError,
    Point,
    UAVTeam,
    as_toml,
    check_uavs,
    one_point,
)
from uavqirl.model.world import channel, energy, maps, shadowing
from uavqirl.model.world import fading as fading_models

REL_TOL = 1e-9  # tolerance of the "cell side equals V*T" and bandwidth-sum checks


# ---------------------------------------------------------------------------------------------
# The scenario object
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class User:
    """A ground user (GU) k: position on the ground, power, noise and bandwidth.

    ``noise_w`` is the noise power sigma_k^2 in W, as given or, where the file gives
    ``noise_psd_dbm_hz`` (and ``noise_figure_db``), computed from them and the bandwidth
    (`uavqirl.model.world.channel.thermal_noise_w`); those two stay None for a user given
    ``noise_w``.
    """

    position_m: tuple[float, float]
    power_w: float
    noise_w: float
    bandwidth_hz: float
    noise_psd_dbm_hz: float | None = None
    noise_figure_db: float | None = None


@dataclass(frozen=True)
class Scenario(UAVTeam):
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
    max_flight_s: float | None  # under "flight-time"; None under "rotary-wing"
    # One pair for one UAV; a tuple of pairs (two or more), one per UAV, for a team.
    start_m: Point | tuple[Point, ...]
    destination_m: Point | tuple[Point, ...]
    carrier_hz: float
    bandwidth_hz: float
    users: tuple[User, ...]
    # The defaults of the optional keys, as the format states them (scenario_format.TABLES).
    channel_model: str = SCENARIO_DEFAULTS["channel_model"]
    # None: the model's default LoS mode (`channel.default_los_mode`); a file naming the
    # default mode loads to None too, so that equal scenarios compare equal.
    channel_los: str | None = SCENARIO_DEFAULTS["channel_los"]
    channel_environment: str | None = SCENARIO_DEFAULTS["channel_environment"]
    al_hourani_a: float | None = SCENARIO_DEFAULTS["al_hourani_a"]
    al_hourani_b: float | None = SCENARIO_DEFAULTS["al_hourani_b"]
    al_hourani_eta_los_db: float | None = SCENARIO_DEFAULTS["al_hourani_eta_los_db"]
    al_hourani_eta_nlos_db: float | None = SCENARIO_DEFAULTS["al_hourani_eta_nlos_db"]
    shadowing_db: float = SCENARIO_DEFAULTS["shadowing_db"]
    shadowing_correlation_m: float = SCENARIO_DEFAULTS["shadowing_correlation_m"]
    shadowing_seed: int = SCENARIO_DEFAULTS["shadowing_seed"]
    fading: str = SCENARIO_DEFAULTS["fading"]
    rician_k_db: float | None = SCENARIO_DEFAULTS["rician_k_db"]
    fading_rewards: str = SCENARIO_DEFAULTS["fading_rewards"]
    boundary: float = SCENARIO_DEFAULTS["boundary"]
    destination_factor: float = SCENARIO_DEFAULTS["destination_factor"]
    formulation: str = SCENARIO_DEFAULTS["formulation"]
    energy_model: str = SCENARIO_DEFAULTS["energy_model"]
    energy_j: float | None = SCENARIO_DEFAULTS["energy_j"]  # under "rotary-wing" only
    rotary_wing: energy.RotaryWing = energy.DEFAULT_ROTARY_WING  # [uav.rotary_wing]
    city_map: maps.CityMap | None = None  # [map]; None: an open field
    source: str = field(default="<memory>", compare=False)

    def __hash__(self) -> int:
        """The hash of the compared fields (what a frozen dataclass would compute), computed once.

        Scenarios key the per-process caches of models and optima, several lookups per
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
        text, source, stem = read_source(str(name_or_path))
        return cls.from_toml(text, source=source, default_name=stem)

    @classmethod
    def from_toml(cls, text: str, source: str = "<string>", default_name: str = "scenario"
                  ) -> Scenario:
        """Parse and validate TOML text; ``source`` names it in error messages."""
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as err:
            line, detail = syntax_error_line(err, text)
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
        """The scenario as the TOML structure (every key explicit, defaults included).

        A key whose value is None (an optional key the scenario leaves out, with a default
        that is not a value) is left out, and so is a key marked ``omit_default`` while it
        holds its default (so that a file without the key writes as before); a user given
        ``noise_psd_dbm_hz`` is written with it, without the ``noise_w`` computed from it.
        A city map is written as its inline cell lists (``[map]`` ``buildings``, ``no_fly``,
        ``landing``, ``building_height_m``), also when it was read from an image, so that the
        file stands alone; a scenario without a map has no ``[map]``.
        """
        out: dict[str, Any] = {"name": self.name}
        for table in SCENARIO_TABLES:
            out[table] = {k.name: _toml_value(getattr(self, k.field)) for k in TABLES[table]
                          if getattr(self, k.field) is not None
                          and not (k.omit_default and getattr(self, k.field) == k.default)}
        # A flight-time scenario writes the [uav] table it wrote before energy models existed.
        if self.energy_model == SCENARIO_DEFAULTS["energy_model"]:
            out["uav"].pop("energy_model", None)
        else:
            out["uav"][ROTARY_WING] = rotary_wing_table(self.rotary_wing)
        out["users"] = [
            {k.name: _toml_value(getattr(u, k.field)) for k in TABLES["users"]
             if getattr(u, k.field) is not None
             and not (k.name == "noise_w" and u.noise_psd_dbm_hz is not None)}
            for u in self.users]
        if self.city_map is not None:
            out["map"] = map_table(self.city_map)
        return out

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
    def step_budget(self) -> tuple[str, float, float]:
        """(key, budget, cost of one step) of the energy model (docs/energy.md).

        ``("uav.max_flight_s", E, T)`` in seconds under ``flight-time``; ``("uav.energy_j", E,
        P(V) T)`` in joules under ``rotary-wing``, P(V) the propulsion power at the speed V.
        """
        if self.energy_model == "rotary-wing":
            assert self.energy_j is not None  # the loader requires it
            return ("uav.energy_j", self.energy_j,
                    self.rotary_wing.power_w(self.speed_mps) * self.slot_s)
        assert self.max_flight_s is not None  # the loader requires it
        return "uav.max_flight_s", self.max_flight_s, self.slot_s

    @property
    def max_steps(self) -> int:
        """The most steps an episode has: floor(E/T), or floor(E / (P(V) T)) under rotary-wing.

        The one step budget the MDP, the environment, the learners and the planner use.
        """
        _, budget, cost = self.step_budget
        return energy.budget_steps(budget, cost)

    def cell_of(self, point_m: tuple[float, float]) -> tuple[int, int]:
        """The cell [ix, iy] containing a point of the area; x = x_max lies in the last cell.

        Raises ValueError for a point outside the area (a user may be there: it has no cell).
        """
        x, y = point_m
        if not (self.x_m[0] <= x <= self.x_m[1] and self.y_m[0] <= y <= self.y_m[1]):
            raise ValueError(f"point {format_value(list(point_m))} is outside the area "
                             f"(x in {format_value(list(self.x_m))}, "
                             f"y in {format_value(list(self.y_m))})")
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
        """The start state's cell (one UAV; a team raises `MultiUAVError`)."""
        return self.cell_of(one_point(self, "uav.start_m", self.start_m))

    @property
    def destination_cell(self) -> tuple[int, int]:
        """The destination (terminal) cell (one UAV; a team raises `MultiUAVError`)."""
        return self.cell_of(one_point(self, "uav.destination_m", self.destination_m))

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

    # -- city map -------------------------------------------------------------------------
    @cached_property
    def _free(self) -> NDArray[np.bool_]:
        if self.city_map is None:
            free = np.ones(self.cells, dtype=np.bool_)
        else:
            free = ~self.city_map.blocked(self.altitude_m)
        free.flags.writeable = False
        return free

    def free_cells(self) -> NDArray[np.bool_]:
        """The cells the UAV may enter at its altitude, (N1, N2) bool: all without a map.

        On a map every cell but the blocked ones (`uavqirl.model.world.maps.CityMap.blocked`).
        """
        return self._free

    @cached_property
    def _free_distance(self) -> NDArray[np.int64]:
        dist = maps.bfs_distance(self._free, self.destination_cell)
        dist.flags.writeable = False
        return dist

    def free_distance(self) -> NDArray[np.int64]:
        """The fewest steps from each cell to the destination through free cells, (N1, N2).

        `uavqirl.model.world.maps.bfs_distance` (the Manhattan distance without a map);
        `uavqirl.model.world.maps.UNREACHABLE` where the destination cannot be reached.
        """
        return self._free_distance

    # -- channel --------------------------------------------------------------------------
    @property
    def los_mode(self) -> str:
        """How line of sight enters the rate: ``channel.los``, or the default.

        The default is ``map`` for a map with buildings and a model with an NLoS path loss,
        else the model's (`uavqirl.model.world.channel.default_los_mode`).
        """
        if self.channel_los is not None:
            return self.channel_los
        return default_los_mode(self.channel_model, self.city_map)

    @cached_property
    def _los(self) -> NDArray[np.bool_]:
        assert self.city_map is not None  # `los` asks for a map first
        users_m = np.array([u.position_m for u in self.users], dtype=np.float64)
        out = maps.line_of_sight(self.city_map, self.altitude_m, (self.x_m[0], self.y_m[0]),
                                 self.cell_size_m, users_m)
        out.flags.writeable = False
        return out

    def _los_map(self) -> NDArray[np.bool_] | None:
        """`los` per flat cell, (N1 N2, K), under ``map``; None under the other modes."""
        if self.los_mode != "map":
            return None
        return self.los().reshape(self.n_cells, len(self.users))

    def los(self) -> NDArray[np.bool_]:
        """Whether each link is in line of sight, (N1, N2, K) bool, True where LoS (read-only).

        Under ``los = "map"`` the geometric rule over the city map
        (`uavqirl.model.world.maps.line_of_sight`); all True under ``los``. The probabilistic modes
        decide no single link: ValueError naming the mode.
        """
        mode = self.los_mode
        if mode == "map" and self.city_map is not None:
            return self._los
        if mode == "los":
            out = np.ones((*self.cells, len(self.users)), dtype=np.bool_)
            out.flags.writeable = False
            return out
        raise ValueError(f"Scenario.los(): channel.los = {mode!r} averages over the LoS "
                         "states with a probability and decides no single link (only 'map' "
                         "and 'los' do)")

    @property
    def channel_parameters(self) -> dict[str, float]:
        """The channel model's parameters (al-hourani: a, b, eta_los_db, eta_nlos_db)."""
        if self.channel_model != "al-hourani" or self.channel_environment is None:
            return {}
        return channel.al_hourani_parameters(self.channel_environment, {
            "a": self.al_hourani_a, "b": self.al_hourani_b,
            "eta_los_db": self.al_hourani_eta_los_db,
            "eta_nlos_db": self.al_hourani_eta_nlos_db})

    @cached_property
    def _shadowing(self) -> NDArray[np.float64] | None:
        """Each user's shadowing in dB per flat cell, shape (N1 N2, K); None without any."""
        if self.shadowing_db == 0:
            return None
        fields_ = shadowing.shadowing_fields(self.cells, self.cell_size_m, self.shadowing_db,
                                             self.shadowing_correlation_m, self.shadowing_seed,
                                             len(self.users))
        return np.ascontiguousarray(fields_.reshape(len(self.users), -1).T)

    def shadowing_field(self) -> NDArray[np.float64]:
        """Each user's shadowing S_k (dB) over each cell centre, shape (N1, N2, K); 0 if none."""
        if self._shadowing is None:
            return np.zeros((*self.cells, len(self.users)))
        return self._shadowing.reshape(self.cells[0], self.cells[1], len(self.users)).copy()

    def _users_xyz(self) -> NDArray[np.float64]:
        return np.array([[*u.position_m, 0.0] for u in self.users], dtype=np.float64)

    @cached_property
    def _user_rates(self) -> NDArray[np.float64]:
        rates = channel.user_rates_bps(
            self._centres_xyz,
            self._users_xyz(),
            np.array([u.power_w for u in self.users]),
            np.array([u.noise_w for u in self.users]),
            np.array([u.bandwidth_hz for u in self.users]),
            self.carrier_hz,
            self.channel_model,
            self.los_mode,
            self.channel_parameters,
            shadowing_db=self._shadowing,
            fading=self.fading,
            rician_k_db=self.rician_k_db,
            los_map=self._los_map(),
        )
        out = rates.reshape(self.cells[0], self.cells[1], len(self.users))
        out.flags.writeable = False
        return out

    def fading_draws(self) -> fading_models.FadingDraws:
        """What sampled-fading rewards draw from (`uavqirl.model.world.fading.FadingDraws`).

        Under ``channel.fading_rewards = "sampled"``: each link's mean SNR over each flat cell
        (per LoS state under ``expected-rate``, with P_LoS), from the same losses as the
        expected rate field (`uavqirl.model.world.channel.link_losses`). Under ``"expected"``:
        `uavqirl.model.world.fading.NO_FADING_DRAWS` (nothing is drawn). Computed once per scenario
        (the models of both formulations share it; do not modify its arrays).
        """
        return self._fading_draws

    @cached_property
    def _fading_draws(self) -> fading_models.FadingDraws:
        if self.fading_rewards != "sampled":
            return fading_models.NO_FADING_DRAWS
        losses = channel.link_losses(self._centres_xyz, self._users_xyz(), self.carrier_hz,
                                     self.channel_model, self.los_mode, self.channel_parameters,
                                     self._shadowing, self._los_map())
        power = np.array([u.power_w for u in self.users])
        noise = np.array([u.noise_w for u in self.users])

        def mean_snr(loss_db: NDArray[np.float64] | None) -> NDArray[np.float64] | None:
            if loss_db is None:
                return None
            with np.errstate(over="ignore", divide="ignore", under="ignore"):
                return channel.snr(loss_db, power, noise)

        snr_los = mean_snr(losses.los_db)
        assert snr_los is not None
        return fading_models.fading_draws(
            snr_los, mean_snr(losses.nlos_db), losses.p_los,
            np.array([u.bandwidth_hz for u in self.users]), self.fading, self.rician_k_db)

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
        """The fields only, for pickling: the cached values are recomputed on the other side.

        (The arrays stay read-only; the hash of strings differs from process to process.)
        """
        return {k: v for k, v in self.__dict__.items() if k not in _CACHED}


_CACHED = ("_centres_xyz", "_shadowing", "_user_rates", "_reward_field", "_fading_draws",
           "_hash", "_free", "_free_distance", "_los")



def _toml_value(value: Any) -> Any:
    """A field's value as TOML holds it: a pair (a tuple) as a list, a tuple of pairs likewise."""
    if isinstance(value, tuple) and value and isinstance(value[0], tuple):
        return as_toml(value)
    return list(value) if isinstance(value, tuple) else value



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


def _build(data: Mapping[str, Any], source: str, default_name: str) -> Scenario:
    if not isinstance(data, Mapping):
        raise ScenarioError(source, f"{format_value(data)}: a scenario must be a table (a mapping)")
    top = read_table(source, data, "", "")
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
        tables[table] = read_table(source, data[table], table, f"{table}.")
    raw_users = data.get("users")
    if raw_users is None or raw_users == []:
        raise ScenarioError(source, f"users = {format_value(raw_users or [])}: no users; at "
                            "least one [[users]] table is required", key="users")
    if not isinstance(raw_users, list):
        raise ScenarioError(source, f"users = {format_value(raw_users)}: must be an array of "
                            "tables ([[users]])", key="users")
    for i, raw in enumerate(raw_users):
        if not isinstance(raw, Mapping):
            raise ScenarioError(source, f"users[{i}] = {format_value(raw)}: must be a table "
                                "([[users]])", key=f"users[{i}]")
    users = [_user(source, i, read_table(source, raw, "users", f"users[{i}]."), raw)
             for i, raw in enumerate(raw_users)]
    # Every attribute from its key; an optional key left out takes its default from TABLES.
    values = {k.field: tables[t].get(k.name, k.default) for t in SCENARIO_TABLES
              for k in TABLES[t]}
    city_map = read_map(source, tables["map"], values["cells"])
    check_channel_keys(data["channel"], data["uav"].get("altitude_m"), source,
                       has_map=city_map is not None)
    if values["channel_los"] == default_los_mode(values["channel_model"], city_map):
        values["channel_los"] = None  # the default, named: the same scenario as without it
    values["rotary_wing"] = read_rotary_wing(source, data["uav"], tables["uav"])
    name = top.get("name", default_name)
    if "name" not in top and has_control_characters(name):
        raise ScenarioError(source, f"name = {format_value(name)} (the file's stem): must not "
                            "contain control characters; set name in the file", key="name")
    scenario = Scenario(name=name, users=tuple(users), source=source, city_map=city_map,
                        **values)
    _check_consistency(scenario, source)
    check_rates(scenario, source)
    return scenario


def _user(source: str, i: int, u: dict[str, Any], raw: Mapping[str, Any]) -> User:
    """A user from its validated keys (``raw``: as written)."""
    noise, psd, figure = user_noise(source, i, u, raw)
    return User(u["position_m"], u["power_w"], noise, u["bandwidth_hz"], psd, figure)


def _caller_level() -> int:
    """The stacklevel of the first frame outside this module (the code that loaded the file)."""
    here = inspect.currentframe()  # this function's frame; level 1 is its caller's
    frame, level = (here.f_back if here is not None else None), 1
    while frame is not None and frame.f_globals.get("__name__") == __name__:
        frame, level = frame.f_back, level + 1
    return level


def _check_consistency(s: Scenario, source: str) -> None:
    """The rules that involve several keys."""
    if s.formulation == "arrive" and not s.destination_factor > 0:
        raise ScenarioError(
            source, f"rewards.destination_factor = {format_value(s.destination_factor)}: the "
            '"arrive" formulation ([mdp] formulation) needs destination_factor > 0 (a failed '
            "mission repays the bonus)", key="rewards.destination_factor")
    check_uavs(s, source)
    total = sum(u.bandwidth_hz for u in s.users)
    if total > s.bandwidth_hz * (1 + REL_TOL):
        raise ScenarioError(
            source, f"channel.bandwidth_hz = {format_value(s.bandwidth_hz)}: the users' "
            f"bandwidths sum to {total:.12g} Hz, above B (constraint 3e: sum of w_k <= B)",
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



__all__ = [
    "FORMULATIONS", "OPTIONAL_TABLES", "RATE_LIMIT", "REL_TOL", "REQUIRED_TABLES", "TABLES", "Key",
    "MultiUAVError", "Point", "Scenario", "ScenarioError", "ScenarioLike", "ScenarioWarning",
    "User", "as_scenario", "format_value", "key_table", "preset_names", "preset_text",
    "syntax_error_line",
]
