"""Scenario files: loading, presets, defaults, geometry, and one test per validation rule."""

from __future__ import annotations

import dataclasses
import itertools
import math
import pickle
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import tomli_w

from uavqirl.model.scenarios.scenario import (
    FORMULATIONS,
    Scenario,
    ScenarioError,
    ScenarioWarning,
    User,
    key_table,
    preset_names,
    preset_text,
)
from uavqirl.model.world import channel

DOCS = Path(__file__).resolve().parents[1] / "docs" / "scenario.md"


# ---------------------------------------------------------------------------------------------
# Helpers: a valid scenario mapping (paper-env1's), changed key by key, written to tmp_path
# ---------------------------------------------------------------------------------------------
def base() -> dict[str, Any]:
    """paper-env1 as a TOML mapping, integers where the preset file has them."""
    return {
        "name": "t",
        "area": {"x_m": [0, 200], "y_m": [0, 200], "cells": [10, 10]},
        "uav": {"altitude_m": 100, "speed_mps": 10, "slot_s": 2, "max_flight_s": 1800,
                "start_m": [10, 190], "destination_m": [190, 10]},
        "channel": {"model": "free-space", "carrier_hz": 2e9, "bandwidth_hz": 10e6},
        "rewards": {"boundary": 0.0, "destination_factor": 10.0},
        "mdp": {"formulation": "paper"},
        "users": [{"position_m": [30 + 30 * i, 50 + 20 * i], "power_w": 1.0, "noise_w": 1.0,
                   "bandwidth_hz": 2e6} for i in range(5)],
    }


_DELETE = object()


def changed(**changes: Any) -> dict[str, Any]:
    """base() with dotted keys set (``uav__altitude_m=0``, ``users__2__power_w=...``)."""
    data = base()
    for dotted, value in changes.items():
        *parents, last = dotted.split("__")
        node: Any = data
        for part in parents:
            node = node[int(part)] if part.isdigit() else node[part]
        key: Any = int(last) if last.isdigit() else last
        if value is _DELETE:
            del node[key]
        else:
            node[key] = value
    return data


def write(tmp_path: Path, data: dict[str, Any] | str, name: str = "scn.toml") -> Path:
    path = tmp_path / name
    path.write_text(data if isinstance(data, str) else tomli_w.dumps(data), encoding="utf-8")
    return path


def load_error(path: Path) -> ScenarioError:
    """Load a file that must fail; check the message is one line that names the file."""
    with pytest.raises(ScenarioError) as info:
        Scenario.load(path)
    err = info.value
    message = str(err)
    assert "\n" not in message
    assert "\r" not in message
    assert message.startswith(f"{path}: ")
    assert err.source == str(path)
    assert isinstance(err, ValueError)
    return err


def expect(tmp_path: Path, data: dict[str, Any] | str, key: str | None, *fragments: str
           ) -> ScenarioError:
    """The file fails with err.key == key and a message holding key and every fragment."""
    err = load_error(write(tmp_path, data))
    message = str(err)
    assert err.key == key, message
    if key is not None:
        assert key in message, message
    for fragment in fragments:
        assert fragment in message, f"{fragment!r} not in {message!r}"
    return err


# ---------------------------------------------------------------------------------------------
# Validation: one test per rule
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("text", "line"),
    [
        ("name = 'x'\n[area]\nx_m = [0, 200\ny_m = [0, 200]\n", 4),  # unclosed array
        ("[uav]\naltitude_m = \n", 2),  # no value
        ("[area]\n[area]\n", 2),  # table declared twice
        ("# ok\nname = \"x\n", 2),  # unterminated string at the end of the file
        ("[uav]\nspeed_mps = 10 m/s\n", 2),  # a unit in the value
        ("name = 'x'\nq = [1,\n\n", 2),  # open at the end of the file: its last line
    ],
)
def test_toml_syntax_error_names_its_line(tmp_path: Path, text: str, line: int) -> None:
    err = expect(tmp_path, text, None, f"line {line}: TOML syntax error")
    assert err.line == line


@pytest.mark.parametrize(
    ("changes", "key", "suggestion"),
    [
        ({"uav__altitud_m": 100}, "uav.altitud_m", "did you mean uav.altitude_m?"),
        ({"rewards__boundry": 1.0}, "rewards.boundry", "did you mean rewards.boundary?"),
        ({"channel__carrier": 2e9}, "channel.carrier", "did you mean channel.carrier_hz?"),
        ({"users__2__powr_w": 1.0}, "users[2].powr_w", "did you mean users[2].power_w?"),
        ({"nme": "x"}, "nme", "did you mean name?"),
        ({"uva": {"altitude_m": 1}}, "uva", "did you mean uav?"),
        ({"mdp__zzz": 1}, "mdp.zzz", "valid: mdp.formulation"),
    ],
)
def test_unknown_key_suggests_the_nearest(tmp_path: Path, changes: dict[str, Any], key: str,
                                          suggestion: str) -> None:
    err = expect(tmp_path, changed(**changes), key, f"unknown key {key} = ", suggestion)
    assert re.search(rf"unknown key {re.escape(key)} = .*\({re.escape(suggestion)}", str(err))


@pytest.mark.parametrize("dotted", [d for d, k in key_table() if k.required])
def test_missing_required_key(tmp_path: Path, dotted: str) -> None:
    key = dotted.replace("users[i]", "users[3]")
    path = dotted.replace("users[i]", "users.3").replace(".", "__")
    expect(tmp_path, changed(**{path: _DELETE}), key, f"missing required key {key}")


@pytest.mark.parametrize("table", ["area", "uav", "channel"])
def test_missing_required_table(tmp_path: Path, table: str) -> None:
    expect(tmp_path, changed(**{table: _DELETE}), table, f"missing required table [{table}]")


@pytest.mark.parametrize(
    ("changes", "key", "value", "rule"),
    [
        ({"uav__altitude_m": "100"}, "uav.altitude_m", '"100"', "must be a number (m)"),
        ({"uav__slot_s": True}, "uav.slot_s", "true", "must be a number (s)"),
        ({"area__cells": [10.5, 10]}, "area.cells", "[10.5, 10]", "two integers"),
        ({"area__cells": [10, 10, 10]}, "area.cells", "[10, 10, 10]", "two integers"),
        ({"uav__start_m": [10]}, "uav.start_m", "[10]", "two numbers (m)"),
        ({"uav__start_m": ["10", 190]}, "uav.start_m", '["10", 190]', "two numbers (m)"),
        ({"channel__model": 3}, "channel.model", "3", "must be a string"),
        ({"name": 5}, "name", "5", "must be a string"),
        ({"users__2__power_w": [1]}, "users[2].power_w", "[1]", "must be a number (W)"),
        ({"area": 5}, "area", "5", "must be a table"),
        ({"users": {"position_m": [1, 2]}}, "users", "{position_m = [1, 2]}",
         "must be an array of tables"),
        ({"users": [1, 2]}, "users[0]", "1", "must be a table ([[users]])"),
    ],
)
def test_wrong_type(tmp_path: Path, changes: dict[str, Any], key: str, value: str,
                    rule: str) -> None:
    expect(tmp_path, changed(**changes), key, f"{key} = {value}: ", rule)


def test_wrong_type_of_one_user(tmp_path: Path) -> None:
    # [[users]] mixed with a plain value cannot be written in TOML, but a dict can hold it.
    data = changed()
    data["users"][1] = 7
    with pytest.raises(ScenarioError, match=r"users\[1\] = 7: must be a table") as info:
        Scenario.from_dict(data, source="d")
    assert info.value.key == "users[1]"


@pytest.mark.parametrize(
    ("changes", "key", "value"),
    [
        ({"uav__altitude_m": math.nan}, "uav.altitude_m", "nan"),
        ({"uav__speed_mps": math.inf}, "uav.speed_mps", "inf"),
        ({"channel__carrier_hz": -math.inf}, "channel.carrier_hz", "-inf"),
        ({"rewards__boundary": math.nan}, "rewards.boundary", "nan"),
        ({"users__2__noise_w": math.inf}, "users[2].noise_w", "inf"),
        ({"uav__start_m": [math.nan, 190]}, "uav.start_m", "[nan, 190]"),
        ({"area__x_m": [0, math.inf]}, "area.x_m", "[0, inf]"),
        ({"users__0__position_m": [1, -math.inf]}, "users[0].position_m", "[1, -inf]"),
    ],
)
def test_nan_or_infinite(tmp_path: Path, changes: dict[str, Any], key: str, value: str) -> None:
    expect(tmp_path, changed(**changes), key, f"{key} = {value}: ", "finite")


def test_integer_too_large_for_a_float(tmp_path: Path) -> None:
    text = tomli_w.dumps(base()).replace("altitude_m = 100", "altitude_m = " + "9" * 400)
    expect(tmp_path, text, "uav.altitude_m", "uav.altitude_m = 999", "finite")


@pytest.mark.parametrize(
    ("changes", "key", "value", "rule"),
    [
        ({"area__x_m": [100, 100]}, "area.x_m", "[100, 100]", "with max > min (m)"),
        ({"area__y_m": [200, 0]}, "area.y_m", "[200, 0]", "with max > min (m)"),
        ({"area__cells": [0, 10]}, "area.cells", "[0, 10]", "integers >= 1"),
        ({"area__cells": [10, -1]}, "area.cells", "[10, -1]", "integers >= 1"),
        ({"uav__altitude_m": 0}, "uav.altitude_m", "0", "must be > 0 (m)"),
        ({"uav__altitude_m": -100}, "uav.altitude_m", "-100", "must be > 0 (m)"),
        ({"uav__speed_mps": 0}, "uav.speed_mps", "0", "must be > 0 (m/s)"),
        ({"uav__slot_s": -2}, "uav.slot_s", "-2", "must be > 0 (s)"),
        ({"uav__max_flight_s": 0}, "uav.max_flight_s", "0", "must be > 0 (s)"),
        ({"channel__carrier_hz": 0}, "channel.carrier_hz", "0", "must be > 0 (Hz)"),
        ({"channel__bandwidth_hz": -1e7}, "channel.bandwidth_hz", "-10000000.0",
         "must be > 0 (Hz)"),
        ({"users__4__power_w": 0.0}, "users[4].power_w", "0.0", "must be > 0 (W)"),
        ({"users__1__noise_w": -1.0}, "users[1].noise_w", "-1.0", "must be > 0 (W)"),
        ({"users__0__bandwidth_hz": 0}, "users[0].bandwidth_hz", "0", "must be > 0 (Hz)"),
        ({"rewards__destination_factor": -1}, "rewards.destination_factor", "-1",
         "must be >= 0"),
    ],
)
def test_zero_or_negative(tmp_path: Path, changes: dict[str, Any], key: str, value: str,
                          rule: str) -> None:
    expect(tmp_path, changed(**changes), key, f"{key} = {value}: ", rule)


@pytest.mark.parametrize(
    ("changes", "key", "value"),
    [
        ({"uav__start_m": [-1, 190]}, "uav.start_m", "[-1.0, 190.0]"),
        ({"uav__start_m": [10, 200.5]}, "uav.start_m", "[10.0, 200.5]"),
        ({"uav__destination_m": [201, 10]}, "uav.destination_m", "[201.0, 10.0]"),
        ({"uav__destination_m": [190, -0.1]}, "uav.destination_m", "[190.0, -0.1]"),
    ],
)
def test_start_or_destination_outside_the_area(tmp_path: Path, changes: dict[str, Any],
                                                key: str, value: str) -> None:
    expect(tmp_path, changed(**changes), key, f"{key} = {value}: must lie inside the area",
           "x in [0, 200], y in [0, 200]")


def test_start_and_destination_on_the_area_edge_load(tmp_path: Path) -> None:
    s = Scenario.load(write(tmp_path, changed(uav__start_m=[0, 200], uav__destination_m=[200, 0])))
    assert s.start_cell == (0, 9)
    assert s.destination_cell == (9, 0)


def test_start_and_destination_in_the_same_cell(tmp_path: Path) -> None:
    expect(tmp_path, changed(uav__destination_m=[15, 185]), "uav.destination_m",
           "uav.destination_m = [15.0, 185.0]: lies in the start's cell [0, 9]",
           "must be in different cells")


def test_destination_not_reachable_in_time(tmp_path: Path) -> None:
    # 18 moves from (0, 9) to (9, 0); E = 34 s allows floor(34 / 2) = 17 steps.
    expect(tmp_path, changed(uav__max_flight_s=34), "uav.max_flight_s",
           "uav.max_flight_s = 34.0: the destination is 18 steps from the start",
           "floor(E/T) = 17", "need max_flight_s >= 36 s")


def test_destination_reachable_at_the_last_step(tmp_path: Path) -> None:
    assert Scenario.load(write(tmp_path, changed(uav__max_flight_s=36))).max_steps == 18


def test_user_outside_the_area_is_allowed(tmp_path: Path) -> None:
    s = Scenario.load(write(tmp_path, changed(users__0__position_m=[-500, 1000])))
    assert s.users[0].position_m == (-500.0, 1000.0)
    field = s.reward_field()
    assert field.shape == (10, 10)
    assert np.all(np.isfinite(field))
    assert np.all(field > 0)
    with pytest.raises(ValueError, match="outside the area"):
        s.cell_of(s.users[0].position_m)


def test_bandwidths_above_b(tmp_path: Path) -> None:
    # constraint (3e): 5 x 2 MHz + 1 Hz > 10 MHz
    expect(tmp_path, changed(users__3__bandwidth_hz=2e6 + 1), "channel.bandwidth_hz",
           "channel.bandwidth_hz = 10000000.0: the users' bandwidths sum to 10000001 Hz",
           "above B (constraint 3e")
    expect(tmp_path, changed(channel__bandwidth_hz=9e6), "channel.bandwidth_hz",
           "channel.bandwidth_hz = 9000000.0")


def test_bandwidths_summing_to_b_exactly_load(tmp_path: Path) -> None:
    data = changed(channel__bandwidth_hz=0.3)
    for u in data["users"]:
        u["bandwidth_hz"] = 0.06  # 5 x 0.06 = 0.30000000000000004 in floating point
    assert Scenario.load(write(tmp_path, data)).bandwidth_hz == 0.3


@pytest.mark.parametrize("users", [_DELETE, []])
def test_no_users(tmp_path: Path, users: Any) -> None:
    expect(tmp_path, changed(users=users), "users", "users = []: no users",
           "at least one [[users]] table")


@pytest.mark.parametrize(
    ("changes", "key", "value", "allowed"),
    [
        ({"channel__model": "free-spcae"}, "channel.model", '"free-spcae"',
         'must be one of "3gpp-uma-av", "al-hourani", "free-space" (did you mean "free-space"?)'),
        ({"channel__model": "two-ray"}, "channel.model", '"two-ray"',
         'must be one of "3gpp-uma-av", "al-hourani", "free-space"'),
        ({"mdp__formulation": "arive"}, "mdp.formulation", '"arive"',
         'must be one of "paper", "arrive" (did you mean "arrive"?)'),
        ({"mdp__formulation": ""}, "mdp.formulation", '""', 'must be one of "paper", "arrive"'),
    ],
)
def test_unknown_channel_model_or_formulation(tmp_path: Path, changes: dict[str, Any],
                                              key: str, value: str, allowed: str) -> None:
    expect(tmp_path, changed(**changes), key, f"{key} = {value}: {allowed}")


def test_cell_side_other_than_vt_warns(tmp_path: Path) -> None:
    path = write(tmp_path, changed(uav__speed_mps=12))
    with pytest.warns(ScenarioWarning, match=re.escape(
            f"{path}: area.cells = [10, 10]: cell side along x is 20 m but V*T = 24 m")):
        s = Scenario.load(path)
    assert s.speed_mps == 12.0  # a warning, not an error: the scenario loads


def test_cell_side_warning_per_axis(tmp_path: Path) -> None:
    # 20 m x 10 m cells, V*T = 20 m
    path = write(tmp_path, changed(area__y_m=[0, 100], uav__start_m=[10, 90]))
    with pytest.warns(ScenarioWarning, match="cell side along y is 10 m but V\\*T = 20 m"):
        Scenario.load(path)


def test_cell_side_equal_to_vt_within_tolerance_does_not_warn(tmp_path: Path) -> None:
    # V*T = 0.1 * 0.3 = 0.030000000000000002 in floating point; cell side 0.03
    data = changed(area__x_m=[0, 0.3], area__y_m=[0, 0.3], uav__speed_mps=0.1, uav__slot_s=0.3,
                   uav__start_m=[0.01, 0.29], uav__destination_m=[0.29, 0.01])
    Scenario.load(write(tmp_path, data))  # filterwarnings = error: a warning would fail


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "nowhere.toml"
    with pytest.raises(ScenarioError, match=re.escape(f"{path}: no such file")) as info:
        Scenario.load(path)
    assert "\n" not in str(info.value)
    assert "paper-env1" in str(info.value)


def test_a_folder_is_not_a_file(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="not a file"):
        Scenario.load(tmp_path)


def test_unknown_preset_name() -> None:
    with pytest.raises(ScenarioError, match=r"paper-env3: no such file, and not a preset "
                       r"\(presets: city-manhattan-32, city-mixed-50, paper-env1, "
                       r"paper-env1-thermal, paper-env2"):
        Scenario.load("paper-env3")


def test_messages_stay_on_one_line_whatever_the_input(tmp_path: Path) -> None:
    data = changed(channel__model="a\nb")
    data["area"]["x\ny"] = 1
    err = expect(tmp_path, data, 'area."x\\ny"', 'unknown key area."x\\ny" = 1')
    del data["area"]["x\ny"]
    err = expect(tmp_path, data, "channel.model", 'channel.model = "a\\nb": must be one of')
    assert "\n" not in str(err)


def test_from_toml_and_from_dict_name_their_source() -> None:
    with pytest.raises(ScenarioError, match=r"^<string>: line 1: TOML syntax error"):
        Scenario.from_toml("= 1")
    with pytest.raises(ScenarioError, match=r"^mine: missing required table \[area\]"):
        Scenario.from_dict({}, source="mine")


# ---------------------------------------------------------------------------------------------
# Presets
# ---------------------------------------------------------------------------------------------
def test_presets_are_listed() -> None:
    assert {"paper-env1", "paper-env2"} <= set(preset_names())


@pytest.mark.parametrize("name", ["paper-env1", "paper-env2"])
def test_presets_have_the_papers_parameters(name: str) -> None:
    s = Scenario.load(name)
    assert s.name == name
    assert s.source == f"preset:{name}"
    assert (s.x_m, s.y_m, s.cells) == ((0, 200), (0, 200), (10, 10))
    assert (s.altitude_m, s.speed_mps, s.slot_s, s.max_flight_s) == (100, 10, 2, 1800)
    assert s.cell_size_m == (20, 20) == (s.speed_mps * s.slot_s,) * 2
    assert (s.start_m, s.destination_m) == ((10, 190), (190, 10))
    assert (s.start_cell, s.destination_cell) == ((0, 9), (9, 0))
    assert s.max_steps == 900
    assert (s.channel_model, s.carrier_hz, s.bandwidth_hz) == ("free-space", 2e9, 10e6)
    assert (s.boundary, s.destination_factor, s.formulation) == (0.0, 10.0, "paper")
    assert len(s.users) == 5
    for u in s.users:
        assert (u.power_w, u.noise_w, u.bandwidth_hz) == (1.0, 1.0, 2e6)
        assert s.x_m[0] <= u.position_m[0] <= s.x_m[1]
        assert s.y_m[0] <= u.position_m[1] <= s.y_m[1]
    assert sum(u.bandwidth_hz for u in s.users) <= s.bandwidth_hz


def _mean_pair_distance(s: Scenario) -> float:
    pairs = itertools.combinations([u.position_m for u in s.users], 2)
    return float(np.mean([math.dist(a, b) for a, b in pairs]))


def test_the_two_presets_differ_spread_versus_clustered() -> None:
    env1, env2 = Scenario.load("paper-env1"), Scenario.load("paper-env2")
    assert {u.position_m for u in env1.users}.isdisjoint({u.position_m for u in env2.users})
    assert _mean_pair_distance(env1) > 2 * _mean_pair_distance(env2)
    assert not np.allclose(env1.reward_field(), env2.reward_field())
    # The users occupy distinct cells in each layout.
    for s in (env1, env2):
        assert len({s.cell_of(u.position_m) for u in s.users}) == 5


@pytest.mark.parametrize("name", ["paper-env1", "paper-env2"])
def test_preset_text_is_the_file_load_reads(name: str, tmp_path: Path) -> None:
    path = write(tmp_path, preset_text(name), name=f"{name}.toml")
    assert Scenario.load(path) == Scenario.load(name)


# ---------------------------------------------------------------------------------------------
# Round trip, immutability, defaults
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["paper-env1", "paper-env2"])
def test_to_toml_round_trip(name: str) -> None:
    s = Scenario.load(name)
    again = Scenario.from_toml(s.to_toml())
    assert again == s
    assert again.to_dict() == s.to_dict()
    assert Scenario.from_dict(s.to_dict()) == s
    np.testing.assert_array_equal(again.reward_field(), s.reward_field())


def test_round_trip_of_a_non_default_scenario(tmp_path: Path) -> None:
    data = changed(name="odd \"name\" \u00e9", area__x_m=[-300, 100], uav__start_m=[-290, 190],
                   uav__destination_m=[90, 10], rewards__boundary=-1.5,
                   rewards__destination_factor=0.5, mdp__formulation="arrive")
    with pytest.warns(ScenarioWarning):
        s = Scenario.load(write(tmp_path, data))
    with pytest.warns(ScenarioWarning):
        again = Scenario.from_toml(s.to_toml())
    assert again == s
    assert again.name == "odd \"name\" \u00e9"
    assert again.formulation == "arrive"


def test_scenario_is_immutable() -> None:
    s = Scenario.load("paper-env1")
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.altitude_m = 50  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.users[0].power_w = 2.0  # type: ignore[misc]
    assert isinstance(s.users, tuple)
    assert isinstance(s.users[0], User)
    assert isinstance(s.cells, tuple)
    assert isinstance(s.x_m, tuple)
    hash(s)  # frozen and hashable: usable as a cache key


def test_reward_and_user_rate_fields_are_read_only() -> None:
    s = Scenario.load("paper-env1")
    for array in (s.reward_field(), s.user_rate_field()):
        assert not array.flags.writeable
        with pytest.raises(ValueError, match="read-only"):
            array[0, 0] = 1.0
    assert s.reward_field() is s.reward_field()  # computed once


def test_pickle_keeps_the_scenario_and_read_only_fields() -> None:
    s = Scenario.load("paper-env2")
    field = s.reward_field()
    again = pickle.loads(pickle.dumps(s))
    assert again == s
    np.testing.assert_array_equal(again.reward_field(), field)
    assert not again.reward_field().flags.writeable


REQUIRED_ONLY = """\
[area]
x_m = [0, 200]
y_m = [0, 200]
cells = [10, 10]

[uav]
altitude_m = 100
speed_mps = 10
slot_s = 2
max_flight_s = 1800
start_m = [10, 190]
destination_m = [190, 10]

[channel]
carrier_hz = 2e9
bandwidth_hz = 10e6

[[users]]
position_m = [30, 50]
power_w = 1.0
noise_w = 1.0
bandwidth_hz = 2e6
"""


def test_required_keys_only_get_the_documented_defaults(tmp_path: Path) -> None:
    s = Scenario.load(write(tmp_path, REQUIRED_ONLY, name="my-field.toml"))
    # (the energy keys of [uav], all optional, are checked in tests/test_energy.py)
    defaults = {d: k.default for d, k in key_table()
                if not k.required and d != "name" and not d.startswith("uav.")}
    # The keys whose default is not a value (None: the model's LoS mode, the environment's
    # parameters, the noise given the other way) are left out of to_dict.
    unset = {d for d, v in defaults.items() if v is None}
    assert unset == {"channel.los", "channel.environment", "channel.a", "channel.b",
                     "channel.eta_los_db", "channel.eta_nlos_db", "users[i].noise_w",
                     "users[i].noise_psd_dbm_hz", "users[i].noise_figure_db",
                     "channel.rician_k_db", "map.image", "map.buildings", "map.no_fly",
                     "map.landing", "map.building_height_m"}
    # The keys to_dict leaves out while they hold their default (a file without them writes
    # as before).
    omitted = {d: k.default for d, k in key_table() if k.omit_default}
    assert omitted == {"channel.shadowing_db": 0.0, "channel.shadowing_correlation_m": 0.0,
                       "channel.shadowing_seed": 0, "channel.fading": "none",
                       "channel.fading_rewards": "expected"}
    assert (s.shadowing_db, s.shadowing_correlation_m, s.shadowing_seed, s.fading,
            s.fading_rewards) == (0.0, 0.0, 0, "none", "expected")
    defaults = {d: v for d, v in defaults.items() if v is not None and d not in omitted}
    assert defaults == {"channel.model": "free-space", "rewards.boundary": 0.0,
                        "rewards.destination_factor": 10.0, "mdp.formulation": "paper"}
    assert s.los_mode == "los"
    assert s.channel_los is None
    assert s.channel_parameters == {}
    assert set(s.to_dict()["channel"]) == {"model", "carrier_hz", "bandwidth_hz"}
    assert set(s.to_dict()["users"][0]) == {"position_m", "power_w", "noise_w", "bandwidth_hz"}
    assert s.name == "my-field"  # the file's stem
    assert s.channel_model == defaults["channel.model"]
    assert s.boundary == defaults["rewards.boundary"]
    assert s.destination_factor == defaults["rewards.destination_factor"]
    assert s.formulation == defaults["mdp.formulation"] == FORMULATIONS[0]
    assert s.to_dict()["rewards"] == {"boundary": 0.0, "destination_factor": 10.0}


def test_name_defaults_to_the_file_stem_and_a_name_key_wins(tmp_path: Path) -> None:
    data = changed(name=_DELETE)
    assert Scenario.load(write(tmp_path, data, name="layout.v2.toml")).name == "layout.v2"
    assert Scenario.load(str(write(tmp_path, changed(name="given")))).name == "given"
    assert Scenario.from_toml(REQUIRED_ONLY).name == "scenario"


def test_integers_and_floats_load_equal(tmp_path: Path) -> None:
    a = Scenario.load(write(tmp_path, changed(uav__altitude_m=100), name="a.toml"))
    b = Scenario.load(write(tmp_path, changed(uav__altitude_m=100.0), name="b.toml"))
    assert a == b
    assert isinstance(a.altitude_m, float)


# ---------------------------------------------------------------------------------------------
# Geometry: cells, flat indices, max_steps
# ---------------------------------------------------------------------------------------------
def test_cell_of_edges_and_interior() -> None:
    s = Scenario.load("paper-env1")
    assert s.cell_of((0, 0)) == (0, 0)
    assert s.cell_of((200, 200)) == (9, 9)  # x = x_max lies in the last cell
    assert s.cell_of((200, 0)) == (9, 0)
    assert s.cell_of((19.999, 20)) == (0, 1)  # a boundary belongs to the cell above it
    assert s.cell_of((110, 90)) == (5, 4)
    for bad in ((-0.001, 5), (5, 200.001), (math.nan, 5)):
        with pytest.raises(ValueError, match="outside the area"):
            s.cell_of(bad)


def test_cell_of_with_other_origins(tmp_path: Path) -> None:
    # 400 m x 100 m split 10 x 5: 40 m x 20 m cells (V*T = 20 m: the x side warns).
    data = changed(area__x_m=[-300, 100], area__y_m=[50, 150], area__cells=[10, 5],
                   uav__start_m=[-300, 150], uav__destination_m=[100, 50],
                   users__0__position_m=[0, 0])
    with pytest.warns(ScenarioWarning):
        s = Scenario.load(write(tmp_path, data))
    assert s.cell_size_m == (40, 20)
    assert s.n_cells == 50
    assert s.start_cell == (0, 4)
    assert s.destination_cell == (9, 0)
    assert s.cell_of((-300, 50)) == (0, 0)
    assert s.cell_of((-260, 70)) == (1, 1)
    assert s.cell_of((-260.5, 69.5)) == (0, 0)
    assert s.cell_of((0, 100)) == (7, 2)
    assert s.cell_centre_m((0, 0)) == (-280, 60)
    assert s.cell_centre_m((9, 4)) == (80, 140)
    assert s.reward_field().shape == (10, 5)


def test_flat_and_unflat_are_inverse() -> None:
    s = Scenario.from_dict(changed(area__cells=[10, 5], area__y_m=[0, 100],
                                   uav__start_m=[10, 90]))
    cells = [(ix, iy) for ix in range(10) for iy in range(5)]
    assert [s.flat(c) for c in cells] == list(range(50))  # ix * N2 + iy
    assert [s.unflat(i) for i in range(50)] == cells
    assert s.flat((2, 3)) == 2 * 5 + 3


@pytest.mark.parametrize(
    ("max_flight_s", "slot_s", "steps"),
    [(1800, 2, 900), (1.8, 0.2, 9), (0.3, 0.1, 3), (0.7, 0.1, 7), (1801.9, 2, 900)],
)
def test_max_steps_is_floor_e_over_t_plus_1e_9(tmp_path: Path, max_flight_s: float, slot_s: float,
                                     steps: int) -> None:
    data = changed(uav__max_flight_s=max_flight_s, uav__slot_s=slot_s,
                   uav__speed_mps=20 / slot_s, uav__destination_m=[50, 190])
    s = Scenario.load(write(tmp_path, data))
    assert s.max_steps == steps


def test_max_steps_avoids_the_floating_point_trap() -> None:
    assert math.floor(0.7 / 0.1) == 6  # what a plain floor(E/T) would give
    s = Scenario.from_dict(changed(uav__max_flight_s=0.7, uav__slot_s=0.1, uav__speed_mps=200,
                                   uav__destination_m=[50, 190]))
    assert s.max_steps == 7


# ---------------------------------------------------------------------------------------------
# Docs cannot drift: every key of key_table() with its unit, default and range
# ---------------------------------------------------------------------------------------------
def _doc_rows() -> dict[str, list[str]]:
    rows = {}
    for line in DOCS.read_text(encoding="utf-8").splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.startswith("| `") and cells:
            rows[cells[0].strip("`")] = cells
    return rows


@pytest.mark.parametrize(("dotted", "spec"), key_table(), ids=[d for d, _ in key_table()])
def test_every_key_is_documented(dotted: str, spec: Any) -> None:
    rows = _doc_rows()
    assert dotted in rows, f"{dotted} is missing from the key table of {DOCS.name}"
    _, unit, default, allowed, *_ = rows[dotted]
    assert unit.strip("`") == (spec.unit or "-")
    assert default.strip("`") == spec.default_text
    assert allowed.replace("`", "") == spec.allowed


def test_docs_list_no_key_that_does_not_exist() -> None:
    assert set(_doc_rows()) == {d for d, _ in key_table()}


def test_registry_names_appear_in_messages_as_registered() -> None:
    # The channel.model rule reads the registry at validation time.
    name = "test-scenario-constant"
    channel.register_channel_model(name)(lambda u, g, f: np.full((len(u), len(g)), 80.0))
    try:
        s = Scenario.from_dict(changed(channel__model=name))
        assert s.channel_model == name
        with pytest.raises(ScenarioError, match=f'"free-space", "{name}"'):
            Scenario.from_dict(changed(channel__model="nope"))
    finally:
        channel.unregister_channel_model(name)
    with pytest.raises(ScenarioError, match=f'channel.model = "{name}"'):
        Scenario.from_dict(changed(channel__model=name))


def test_arrive_needs_a_positive_destination_factor(tmp_path):
    """[mdp] formulation = "arrive" with destination_factor = 0: one line naming the key."""
    text = preset_text("paper-env1")
    text = text.replace("destination_factor = 10.0", "destination_factor = 0.0")
    text = text.replace('formulation = "paper"', 'formulation = "arrive"')
    path = tmp_path / "a.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError, match=r"rewards\.destination_factor = 0\.0: .*arrive") as err:
        Scenario.load(path)
    assert err.value.key == "rewards.destination_factor"
    assert str(path) in str(err.value)
    # the same file under "paper" is fine
    ok = tmp_path / "b.toml"
    ok.write_text(text.replace('formulation = "arrive"', 'formulation = "paper"'))
    assert Scenario.load(ok).destination_factor == 0.0


def test_hash_is_the_dataclass_hash_cached_and_not_pickled() -> None:
    import dataclasses
    import pickle

    a, b = Scenario.load("paper-env1"), Scenario.load("paper-env1")
    moved = dataclasses.replace(a, source="elsewhere.toml")  # the source is not compared
    assert hash(a) == hash(b) == hash(moved)
    assert a == b == moved
    compared = tuple(getattr(a, f.name) for f in dataclasses.fields(a) if f.compare)
    assert hash(a) == hash(compared)
    other = dataclasses.replace(a, boundary=-0.5)
    assert other != a
    assert hash(other) == hash(tuple(
        getattr(other, f.name) for f in dataclasses.fields(other) if f.compare))
    copy = pickle.loads(pickle.dumps(a))  # string hashes differ between processes
    assert "_hash" not in copy.__dict__
    assert copy == a
    assert hash(copy) == hash(a)


# ---------------------------------------------------------------------------------------------
# Extreme but finite values: the loader computes the rates and refuses unusable ones
# ---------------------------------------------------------------------------------------------
RATES = "must be finite and at most 1e+150 bit/s"


@pytest.mark.parametrize(
    ("changes", "key", "needles"),
    [
        # A user right under a cell centre at a near-zero altitude: d = 0, PL = -inf.
        ({"uav__altitude_m": 1e-300}, "users[0]",
         ("non-finite path loss -inf dB over cell [1, 2]",)),
        # A near-zero carrier: 10^(PL/10) underflows to 0, Gamma = inf.
        ({"channel__carrier_hz": 1e-300}, "users[0]",
         ("the rate over cell [0, 0] is inf bit/s", RATES)),
        # A huge power against a tiny noise: Gamma overflows.
        ({"users__3__power_w": 1e300, "users__3__noise_w": 1e-300}, "users[3]",
         ("the rate over cell [0, 0] is inf bit/s",)),
        # Each rate finite, their sum not.
        ({**{f"users__{k}__bandwidth_hz": 1e306 for k in range(5)},
          "channel__bandwidth_hz": 1e308, "users__0__noise_w": 1e-300,
          "users__1__noise_w": 1e-300}, "users[0]", ("bit/s", RATES)),
        ({"rewards__boundary": 1e300}, "rewards.boundary", (RATES,)),
        ({"rewards__boundary": -1e149}, "rewards.boundary", ("900 x 1e+149", RATES)),
        ({"rewards__destination_factor": 1e300}, "rewards.destination_factor",
         ("destination_factor x max R", RATES)),
        ({"uav__max_flight_s": 1e300}, "uav.max_flight_s", ("a return can reach", RATES)),
    ],
)
def test_unusable_rates_are_refused_at_load(tmp_path: Path, changes: dict[str, Any], key: str,
                                            needles: tuple[str, ...]) -> None:
    import warnings

    path = write(tmp_path, changed(**changes))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no RuntimeWarning from NumPy on the way
        err = load_error(path)
    assert err.key == key
    assert str(err).startswith(f"{path}: {key}")
    for needle in needles:
        assert needle in str(err), (needle, str(err))


def test_sum_of_finite_rates_that_overflows_is_refused(tmp_path: Path) -> None:
    # Each user's rate is about 4e149 bit/s (under the limit), their sum over 1e150.
    users = [{"position_m": [30, 50], "power_w": 1e18, "noise_w": 1.0,
              "bandwidth_hz": 1e148} for _ in range(5)]
    data = changed(channel__bandwidth_hz=1e149)
    data["users"] = users
    err = load_error(write(tmp_path, data))
    assert err.key == "users"
    assert "the users' rates summed over cell [0, 0] give R = " in str(err)
    assert RATES in str(err)


def test_large_but_usable_rates_load_unchanged(tmp_path: Path) -> None:
    s = Scenario.load(write(tmp_path, changed(users__0__noise_w=1e-300)))
    assert np.all(np.isfinite(s.reward_field()))
    assert float(np.max(s.reward_field())) > 1e9


# ---------------------------------------------------------------------------------------------
# Control characters (terminal escape codes) in names
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["x\x1b[31mred", "a\nb", "bell\x07", "csi\x9b2J", "del\x7f"])
def test_a_name_with_control_characters_is_refused(tmp_path: Path, name: str) -> None:
    err = load_error(write(tmp_path, changed(name=name)))
    assert err.key == "name"
    assert "must not contain control characters" in str(err)
    assert not any(ord(c) < 32 or 127 <= ord(c) < 160 for c in str(err)), repr(str(err))


def test_a_file_stem_with_control_characters_is_refused(tmp_path: Path) -> None:
    data = changed()
    del data["name"]
    with pytest.raises(ScenarioError) as info:
        Scenario.load(write(tmp_path, data, name="e\x1b[1mx.toml"))
    err = info.value
    assert err.key == "name"
    assert str(err).startswith(f"{tmp_path}/e\\u001b[1mx.toml: name = ")
    assert "the file's stem" in str(err)
    assert "\x1b" not in str(err)  # the path in the message is escaped too
