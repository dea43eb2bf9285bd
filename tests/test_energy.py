"""The energy models: the rotary-wing propulsion power, the step count from the budget, the keys.

The power is checked against the formula written out here with numpy, and against the values the
paper's default parameters give; the step count against a plain loop that pays slot after slot.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import tomli_w

from tests.cli_errors import assert_one_error_line
from uavqirl.cli import app as cli
from uavqirl.model.planners.planning import plan
from uavqirl.model.scenarios.scenario import Scenario
from uavqirl.model.scenarios.scenario_format import key_table
from uavqirl.model.uav.env import UAVUplinkEnv
from uavqirl.model.uav.mdp import build_model
from uavqirl.model.world.energy import RotaryWing, budget_steps

DEFAULTS = {"weight_n": 20.0, "air_density_kg_m3": 1.225, "rotor_radius_m": 0.4,
            "rotor_disc_area_m2": 0.503, "blade_angular_velocity_rad_s": 300.0,
            "tip_speed_mps": 120.0, "rotor_solidity": 0.05, "fuselage_drag_ratio": 0.6,
            "induced_power_correction": 0.1, "profile_drag_coefficient": 0.012}
"""The published parameters (Zeng, Xu, Zhang 2019, Table I), written out independently."""


def formula_power(v: np.ndarray, p: dict[str, float]) -> np.ndarray:
    """P(V) as the paper writes it, term by term, vectorised."""
    w, rho, r, a = p["weight_n"], p["air_density_kg_m3"], p["rotor_radius_m"], \
        p["rotor_disc_area_m2"]
    omega, u_tip, s = p["blade_angular_velocity_rad_s"], p["tip_speed_mps"], p["rotor_solidity"]
    d0, k, delta = (p["fuselage_drag_ratio"], p["induced_power_correction"],
                    p["profile_drag_coefficient"])
    p0 = delta / 8 * rho * s * a * omega**3 * r**3
    pi = (1 + k) * w**1.5 / np.sqrt(2 * rho * a)
    v0 = np.sqrt(w / (2 * rho * a))
    return (p0 * (1 + 3 * v**2 / u_tip**2)
            + pi * (np.sqrt(1 + v**4 / (4 * v0**4)) - v**2 / (2 * v0**2)) ** 0.5
            + 0.5 * d0 * rho * s * a * v**3)


def rotary_dict(energy_j: float = 200000.0, **rotary: float) -> dict[str, Any]:
    """paper-env1 under the rotary-wing model with the budget ``energy_j``."""
    data = Scenario.load("paper-env1").to_dict()
    del data["uav"]["max_flight_s"]
    data["uav"]["energy_model"] = "rotary-wing"
    data["uav"]["energy_j"] = energy_j
    if rotary:
        data["uav"]["rotary_wing"] = rotary
    return data


def write(tmp_path: Path, data: dict[str, Any], name: str = "rw.toml") -> Path:
    path = tmp_path / name
    path.write_text(tomli_w.dumps(data), encoding="utf-8")
    return path


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


# ---------------------------------------------------------------------------------------------
# The propulsion power
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("scale", [1.0, 0.5, 2.0, 3.7])
def test_power_against_the_formula(scale: float) -> None:
    # Every parameter changed (by a different factor each) so that no term can hide another.
    params = {k: v * scale ** (0.3 + 0.1 * i) for i, (k, v) in enumerate(DEFAULTS.items())}
    rw = RotaryWing(**params)
    speeds = np.array([0.0, 0.3, 1.0, 4.0, 10.0, 18.3, 25.0, 60.0])
    expected = formula_power(speeds, params)
    got = np.array([rw.power_w(v) for v in speeds])
    np.testing.assert_allclose(got, expected, rtol=1e-12)


def test_the_published_defaults_give_the_published_values() -> None:
    rw = RotaryWing()
    assert {k: getattr(rw, k) for k in DEFAULTS} == DEFAULTS
    assert rw.blade_profile_power_w == pytest.approx(79.86, abs=0.01)
    assert rw.induced_power_w == pytest.approx(88.63, abs=0.01)
    assert rw.hover_induced_velocity_mps == pytest.approx(4.03, abs=0.01)
    assert rw.hover_power_w == pytest.approx(168.48, abs=0.01)
    assert rw.power_w(10.0) == pytest.approx(126.02, abs=0.01)
    # The power-minimising speed of the defaults is about 10.2 m/s (a grid search).
    speeds = np.linspace(0, 40, 4001)
    assert speeds[np.argmin(formula_power(speeds, DEFAULTS))] == pytest.approx(10.2, abs=0.05)


def test_hover_is_the_limit_v_to_zero() -> None:
    rw = RotaryWing()
    assert rw.power_w(0.0) == rw.blade_profile_power_w + rw.induced_power_w
    assert rw.power_w(1e-7) == pytest.approx(rw.hover_power_w, rel=1e-12)
    with pytest.raises(ValueError, match="speed_mps"):
        rw.power_w(-1.0)


# ---------------------------------------------------------------------------------------------
# The step count
# ---------------------------------------------------------------------------------------------
def paid_slots(budget: float, cost: float) -> int:
    """A plain loop: pay one slot after another while the budget lasts (to a 1e-9 step)."""
    steps = 0
    while budget - (steps + 1) * cost >= -1e-9 * cost:
        steps += 1
    return steps


@pytest.mark.parametrize("energy_j", [4536.61, 10000.0, 200000.0, 226830.0, 252.034 * 793])
def test_steps_at_a_budget(energy_j: float) -> None:
    s = Scenario.from_dict(rotary_dict(energy_j))
    cost = formula_power(np.array([10.0]), DEFAULTS)[0] * 2.0
    assert s.step_budget[0] == "uav.energy_j"
    assert s.step_budget[2] == pytest.approx(cost, rel=1e-12)
    assert s.max_steps == paid_slots(energy_j, cost)


def test_steps_at_an_exact_multiple_and_just_below() -> None:
    cost = RotaryWing().power_w(10.0) * 2.0
    assert Scenario.from_dict(rotary_dict(cost * 793)).max_steps == 793
    assert Scenario.from_dict(rotary_dict(cost * 793 * (1 - 1e-6))).max_steps == 792
    assert budget_steps(0.7, 0.1) == 7  # the 1e-9 that keeps 0.7 / 0.1 = 6.999... at 7


def test_the_parameters_change_the_steps() -> None:
    light = Scenario.from_dict(rotary_dict(100000.0))
    heavy = Scenario.from_dict(rotary_dict(100000.0, weight_n=40.0))
    params = DEFAULTS | {"weight_n": 40.0}
    cost = formula_power(np.array([10.0]), params)[0] * 2.0
    assert heavy.rotary_wing.weight_n == 40.0
    assert heavy.max_steps == paid_slots(100000.0, cost) < light.max_steps


def test_every_user_of_the_step_budget_sees_the_energy_steps() -> None:
    s = Scenario.from_dict(rotary_dict(30 * RotaryWing().power_w(10.0) * 2.0))
    assert s.max_steps == 30
    for formulation in ("paper", "arrive"):
        assert build_model(s, formulation).max_steps == 30
    # The environment truncates after 30 steps (back and forth next to the start, no arrival).
    env = UAVUplinkEnv(s)
    env.reset(seed=0)
    ended = []
    for i in range(30):
        *_, terminated, truncated, _ = env.step(1 if i % 2 == 0 else 0)
        ended.append((terminated, truncated))
    assert ended[-1] == (False, True)
    assert not any(t or u for t, u in ended[:-1])
    # The planner's trajectories fit the budget: the best return loiters for all 30 steps.
    assert plan(s, "return", "paper").steps == 30
    assert plan(s, "return", "arrive").steps <= 30


# ---------------------------------------------------------------------------------------------
# Without the new keys nothing changes; with them the file round-trips
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["paper-env1", "paper-env2"])
def test_a_file_without_the_keys_is_unchanged(name: str) -> None:
    s = Scenario.load(name)
    assert s.energy_model == "flight-time"
    assert s.energy_j is None
    assert s.max_steps == math.floor(1800 / 2 + 1e-9) == 900
    # to_dict (and the run ids hashed from it) writes the [uav] table it always wrote.
    assert list(s.to_dict()["uav"]) == ["altitude_m", "speed_mps", "slot_s", "max_flight_s",
                                        "start_m", "destination_m"]
    explicit = s.to_dict()
    explicit["uav"]["energy_model"] = "flight-time"
    again = Scenario.from_dict(explicit)
    assert again == s
    np.testing.assert_array_equal(again.reward_field(), s.reward_field())


def test_the_energy_keys_and_their_defaults() -> None:
    defaults = {d: k.default for d, k in key_table() if d.startswith("uav.") and not k.required}
    assert defaults == {"uav.energy_model": "flight-time", "uav.max_flight_s": None,
                        "uav.energy_j": None} | {f"uav.rotary_wing.{k}": v
                                                 for k, v in DEFAULTS.items()}


def test_a_rotary_wing_scenario_round_trips() -> None:
    s = Scenario.from_dict(rotary_dict(150000.0, rotor_solidity=0.06))
    again = Scenario.from_toml(s.to_toml())
    assert again == s
    assert again.to_dict() == s.to_dict()
    assert "max_flight_s" not in s.to_dict()["uav"]
    assert s.to_dict()["uav"]["rotary_wing"] == DEFAULTS | {"rotor_solidity": 0.06}
    # The rate field does not depend on the energy model.
    np.testing.assert_array_equal(s.reward_field(), Scenario.load("paper-env1").reward_field())


# ---------------------------------------------------------------------------------------------
# Bad values: one line, exit 2, naming the key and the value
# ---------------------------------------------------------------------------------------------
def _with(**uav: Any) -> dict[str, Any]:
    data = rotary_dict()
    for key, value in uav.items():
        if value is None:
            del data["uav"][key]
        else:
            data["uav"][key] = value
    return data


def _flight_time(**uav: Any) -> dict[str, Any]:
    data = Scenario.load("paper-env1").to_dict()
    data["uav"].update(uav)
    return data


BAD = [
    (_with(energy_model="rotary"), "uav.energy_model", '"rotary"'),
    (_with(max_flight_s=1800), "uav.max_flight_s", "1800"),
    (_with(energy_j=None), "missing required key uav.energy_j", "rotary-wing"),
    (_with(energy_j=0), "uav.energy_j", "= 0"),
    (_with(energy_j=-5.0), "uav.energy_j", "-5.0"),
    (_with(energy_j=100.0), "uav.energy_j", "= 100.0"),  # not one step
    (_with(energy_j=2000.0), "uav.energy_j", "18 steps"),  # the destination out of reach
    (_with(rotary_wing={"weight_n": 0}), "uav.rotary_wing.weight_n", "= 0"),
    (_with(rotary_wing={"tip_speed_mps": -1}), "uav.rotary_wing.tip_speed_mps", "-1"),
    (_with(rotary_wing={"rotor_solidty": 0.1}), "uav.rotary_wing.rotor_solidty", "rotor_solidity"),
    (_with(rotary_wing=3), "uav.rotary_wing", "3"),
    (_with(rotary_wing={"blade_angular_velocity_rad_s": 1e200}), "uav.rotary_wing",
     "not computable"),
    (_flight_time(energy_j=5000), "uav.energy_j", "5000"),
    (_flight_time(rotary_wing={"weight_n": 3}), "uav.rotary_wing", "weight_n = 3"),
    (_flight_time(max_flight_s=1e308, slot_s=1e-10), "uav.max_flight_s", "1e+308"),
]


@pytest.mark.parametrize(("data", "key", "value"), BAD, ids=[f"{b[1]}-{i}" for i, b in
                                                             enumerate(BAD)])
def test_bad_values_get_one_line_and_exit_2(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                            data: dict[str, Any], key: str, value: str) -> None:
    path = write(tmp_path, data)
    code, out, err = run(capsys, "scenario", "validate", str(path))
    assert_one_error_line(code, out, err, key, value)


def test_flight_time_without_max_flight_s_names_it(capsys: pytest.CaptureFixture[str],
                                                   tmp_path: Path) -> None:
    data = Scenario.load("paper-env1").to_dict()
    del data["uav"]["max_flight_s"]
    code, out, err = run(capsys, "scenario", "validate", str(write(tmp_path, data)))
    assert_one_error_line(code, out, err, "missing required key uav.max_flight_s")


# ---------------------------------------------------------------------------------------------
# The command line on a rotary-wing scenario
# ---------------------------------------------------------------------------------------------
def test_scenario_show_prints_the_power_and_the_steps(capsys: pytest.CaptureFixture[str],
                                                      tmp_path: Path) -> None:
    path = write(tmp_path, rotary_dict(200000.0))
    power = formula_power(np.array([10.0]), DEFAULTS)[0]
    code, out, _ = run(capsys, "scenario", "show", str(path))
    assert code == 0
    assert f"P(V) = {power:g} W at V = 10 m/s" in out
    assert "hover P(0) = 168.484 W" in out
    assert f"max_steps    {paid_slots(200000.0, power * 2)} (floor(E / (P(V) T)))" in out
    code, out, _ = run(capsys, "scenario", "show", str(path), "--json")
    data = json.loads(out)
    assert data["max_steps"] == 793
    assert data["energy"]["power_w"] == pytest.approx(power, rel=1e-12)
    assert data["energy"]["step_energy_j"] == pytest.approx(2 * power, rel=1e-12)
    code, out, _ = run(capsys, "scenario", "show", "paper-env1", "--json")
    assert "energy" not in json.loads(out)


def test_plan_and_train_run_on_a_rotary_wing_scenario(capsys: pytest.CaptureFixture[str],
                                                      tmp_path: Path) -> None:
    steps = 25
    path = write(tmp_path, rotary_dict(steps * RotaryWing().power_w(10.0) * 2.0 * (1 + 1e-12)))
    code, out, _ = run(capsys, "plan", str(path), "--objective", "return", "--json")
    assert code == 0
    planned = json.loads(out)
    assert planned["steps"] <= steps
    assert planned["reached_destination"]
    policy = tmp_path / "policy.npz"
    code, out, _ = run(capsys, "train", str(path), "--algorithm", "qlearning-egreedy",
                       "--episodes", "5", "--seed", "1", "--save", str(policy), "--json")
    assert code == 0
    trained = json.loads(out)
    # The policy file carries the rotary-wing scenario: evaluating it replays the same rollout.
    code, out, _ = run(capsys, "evaluate", str(policy), "--json")
    assert code == 0
    assert json.loads(out)["greedy"] == trained["greedy"]
    assert max(trained["episode_lengths"]) <= steps
    assert len(trained["greedy"]["trajectory"]) <= steps + 1
    # No rollout beats the exact optimum of the same step budget.
    assert trained["greedy"]["return"] <= planned["value"] + 1e-9
