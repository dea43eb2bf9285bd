"""The Gymnasium environment `uavqirl/UAVUplink-v0`, checked against an independent reference.

`Reference` re-derives the MDP from a scenario's TOML structure alone, as docs/design.md states
it (cell arithmetic, eq. (1)-(2) per user with `math`, bonus, boundary, the `arrive` rule of the
`uavqirl.model.uav.mdp` docstring); it shares no code with `uavqirl.model.uav.mdp`,
`uavqirl.model.world.channel` or `uavqirl.model.scenarios.scenario`.
"""

from __future__ import annotations

import copy
import itertools
import math
import pickle
import tomllib
import warnings
from collections import deque
from importlib import resources
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import tomli_w
from gymnasium.utils.env_checker import check_env
from gymnasium.wrappers import TimeLimit

from tests.shared import FORMULATIONS, PRESETS
from uavqirl import Scenario
from uavqirl.model.uav.env import CELL_PX, ENV_ID, UAVUplinkEnv, register_envs

# docs/design.md: 0 forward (+y), 1 backward (-y), 2 left (-x), 3 right (+x).
MOVES = {0: (0, 1), 1: (0, -1), 2: (-1, 0), 3: (1, 0)}
REL = 1e-9  # numpy's and math's logarithms and powers differ in the last bits


# ---------------------------------------------------------------------------------------------
# The independent reference
# ---------------------------------------------------------------------------------------------
class Reference:
    """The scenario's MDP, re-derived from its TOML structure."""

    def __init__(self, data: dict[str, Any], formulation: str = "paper") -> None:
        area, uav, chan = data["area"], data["uav"], data["channel"]
        rewards = data.get("rewards", {})
        self.formulation = formulation
        (self.x0, self.x1), (self.y0, self.y1) = area["x_m"], area["y_m"]
        self.n1, self.n2 = area["cells"]
        self.w = (self.x1 - self.x0) / self.n1
        self.h = (self.y1 - self.y0) / self.n2
        self.altitude = uav["altitude_m"]
        self.max_steps = math.floor(uav["max_flight_s"] / uav["slot_s"] + 1e-9)
        self.start = self.cell_of(uav["start_m"])
        self.dest = self.cell_of(uav["destination_m"])
        self.boundary = rewards.get("boundary", 0.0)
        self.carrier = chan["carrier_hz"]
        self.users = data["users"]
        self.rate = {(ix, iy): self._rate((ix, iy))
                     for ix in range(self.n1) for iy in range(self.n2)}
        self.bonus = rewards.get("destination_factor", 10.0) * max(self.rate.values())

    def cell_of(self, p: list[float]) -> tuple[int, int]:
        return (min(math.floor((p[0] - self.x0) / self.w), self.n1 - 1),
                min(math.floor((p[1] - self.y0) / self.h), self.n2 - 1))

    def centre(self, cell: tuple[int, int]) -> tuple[float, float]:
        return self.x0 + (cell[0] + 0.5) * self.w, self.y0 + (cell[1] + 0.5) * self.h

    def _rate(self, cell: tuple[int, int]) -> float:
        x, y = self.centre(cell)
        total = 0.0
        for u in self.users:
            ux, uy = u["position_m"]
            d = math.sqrt((x - ux) ** 2 + (y - uy) ** 2 + self.altitude**2)
            pl_db = 20 * math.log10(d) + 20 * math.log10(self.carrier) - 147.55  # eq. (1)
            gamma = u["power_w"] / (u["noise_w"] * 10 ** (pl_db / 10))  # eq. (2)
            total += u["bandwidth_hz"] * math.log1p(gamma) / math.log(2)
        return total

    def flat(self, cell: tuple[int, int]) -> int:
        return cell[0] * self.n2 + cell[1]

    def distance(self, cell: tuple[int, int]) -> int:
        return abs(cell[0] - self.dest[0]) + abs(cell[1] - self.dest[1])

    def obs(self, cell: tuple[int, int], steps_left: int) -> int:
        homebound = self.formulation == "arrive" and steps_left - self.distance(cell) <= 1
        return self.flat(cell) + homebound * self.n1 * self.n2

    def move(self, cell: tuple[int, int], a: int) -> tuple[tuple[int, int], float, bool, bool]:
        """(next cell, reward, bumped, arrived)."""
        jx, jy = cell[0] + MOVES[a][0], cell[1] + MOVES[a][1]
        if not (0 <= jx < self.n1 and 0 <= jy < self.n2):
            return cell, self.boundary, True, False
        if (jx, jy) == self.dest:
            return (jx, jy), self.bonus, False, True
        return (jx, jy), self.rate[(jx, jy)], False, False

    def step(self, cell: tuple[int, int], steps_left: int, a: int) -> dict[str, Any]:
        nxt, reward, bumped, arrived = self.move(cell, a)
        left = steps_left - 1
        failed = self.formulation == "arrive" and not arrived and left < self.distance(nxt)
        terminated = arrived or failed
        if failed:
            reward = -self.bonus  # `arrive`: a failed mission repays the bonus
        return {"cell": nxt, "reward": reward, "bumped": bumped, "arrived": arrived,
                "terminated": terminated, "truncated": not terminated and left <= 0,
                "obs": self.obs(nxt, left), "steps_left": left}

    def path_to(self, target: tuple[int, int]) -> list[int]:
        """Actions from the start to ``target`` that never enter the destination (BFS)."""
        came: dict[tuple[int, int], tuple[tuple[int, int], int]] = {}
        queue = deque([self.start])
        while queue:
            cell = queue.popleft()
            if cell == target:
                actions = []
                while cell != self.start:
                    cell, a = came[cell]
                    actions.append(a)
                return actions[::-1]
            for a in MOVES:
                nxt, _, bumped, arrived = self.move(cell, a)
                if not bumped and not arrived and nxt not in came and nxt != self.start:
                    came[nxt] = (cell, a)
                    queue.append(nxt)
        raise AssertionError(f"no path to {target}")


def preset_data(name: str) -> dict[str, Any]:
    text = (resources.files("uavqirl.model.scenarios") / "presets" / f"{name}.toml").read_text(
        encoding="utf-8")
    return tomllib.loads(text)


def write_scenario(tmp_path: Path, data: dict[str, Any], name: str = "custom") -> Path:
    path = tmp_path / f"{name}.toml"
    path.write_text(tomli_w.dumps(data), encoding="utf-8")
    return path


def make(scenario: Any, formulation: str | None = None, **kwargs: Any) -> UAVUplinkEnv:
    env = gym.make(ENV_ID, scenario=scenario, formulation=formulation, **kwargs).unwrapped
    assert isinstance(env, UAVUplinkEnv)
    return env


# Other shapes, origins, users and rewards (cell side = V*T, so no ScenarioWarning).
CUSTOM: dict[str, dict[str, Any]] = {
    "offset-8x4": {
        "area": {"x_m": [-300, 100], "y_m": [50, 250], "cells": [8, 4]},
        "uav": {"altitude_m": 60, "speed_mps": 25, "slot_s": 2, "max_flight_s": 90,
                "start_m": [-300, 250], "destination_m": [60, 60]},
        "channel": {"carrier_hz": 2.4e9, "bandwidth_hz": 6e6},
        "rewards": {"boundary": -0.05, "destination_factor": 2.5},
        "users": [
            {"position_m": [-250, 80], "power_w": 0.5, "noise_w": 1e-3, "bandwidth_hz": 1e6},
            {"position_m": [0, 200], "power_w": 4.0, "noise_w": 2.0, "bandwidth_hz": 3e6},
            {"position_m": [400, -100], "power_w": 1.0, "noise_w": 1e-12, "bandwidth_hz": 2e6},
        ],
    },
    "column-1x6": {
        "area": {"x_m": [0, 30], "y_m": [-180, 0], "cells": [1, 6]},
        "uav": {"altitude_m": 150, "speed_mps": 15, "slot_s": 2, "max_flight_s": 20,
                "start_m": [15, -5], "destination_m": [0, -180]},
        "channel": {"carrier_hz": 9e8, "bandwidth_hz": 1e6},
        "rewards": {"boundary": -1e3, "destination_factor": 0.0},
        "users": [
            {"position_m": [15, -90], "power_w": 2.0, "noise_w": 1e-9, "bandwidth_hz": 5e5},
        ],
    },
}

TINY_3X1 = """
[area]
x_m = [0, 60]
y_m = [0, 20]
cells = [3, 1]
[uav]
altitude_m = 100
speed_mps = 10
slot_s = 2
max_flight_s = 4      # floor(E/T) = 2 steps: exactly the distance to the destination
start_m = [10, 10]
destination_m = [50, 10]
[channel]
carrier_hz = 2e9
bandwidth_hz = 10e6
[rewards]
boundary = -7.0
[[users]]
position_m = [30, 10]
power_w = 1.0
noise_w = 1.0
bandwidth_hz = 2e6
"""


# ---------------------------------------------------------------------------------------------
# Gymnasium API
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("formulation", FORMULATIONS)
@pytest.mark.parametrize("preset", [*PRESETS, "offset-8x4"])
def test_check_env(preset: str, formulation: str, tmp_path: Path) -> None:
    scenario = write_scenario(tmp_path, CUSTOM[preset]) if preset in CUSTOM else preset
    env = make(scenario, formulation)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # `warn=True` is not passed: Gymnasium >= 1.0 ignores it and warns that it does.
        check_env(env, skip_render_check=False)


def test_make_name_path_object_and_formulation(tmp_path: Path) -> None:
    data = preset_data("paper-env2")
    path = write_scenario(tmp_path, data, "mine")
    n = 10 * 10
    for scenario in ("paper-env2", path, str(path), Scenario.load(path)):
        env = gym.make(ENV_ID, scenario=scenario)
        assert env.spec is not None
        assert env.spec.max_episode_steps is None
        layer: Any = env
        while isinstance(layer, gym.Wrapper):
            assert not isinstance(layer, TimeLimit)
            layer = layer.env
        assert isinstance(layer, UAVUplinkEnv)
        assert layer.scenario.users[0].position_m == tuple(data["users"][0]["position_m"])
        assert layer.formulation == "paper"
        assert layer.observation_space.n == n
        assert make(scenario, "arrive").observation_space.n == 2 * n
        env.close()
    # The scenario's [mdp] formulation is the default; the argument overrides it.
    data["mdp"] = {"formulation": "arrive"}
    path = write_scenario(tmp_path, data, "arrive")
    assert make(path).formulation == "arrive"
    assert make(path, "paper").formulation == "paper"
    assert make(path, "paper").observation_space.n == n


def test_register_is_idempotent() -> None:
    spec = gym.spec(ENV_ID)
    register_envs()  # would warn "Overriding environment" (an error here) if it re-registered
    assert gym.spec(ENV_ID) is spec
    assert spec.entry_point == "uavqirl.model.uav.env:UAVUplinkEnv"
    assert spec.max_episode_steps is None


def rollout(env: UAVUplinkEnv, seed: int, episodes: int) -> list[Any]:
    rng = np.random.default_rng(seed)
    record: list[Any] = []
    for e in range(episodes):
        obs, info = env.reset(seed=seed + e)
        record.append((obs, info, float(env.np_random.random())))
        while True:
            obs, reward, terminated, truncated, info = env.step(int(rng.integers(4)))
            record.append((obs, reward, terminated, truncated, info))
            if terminated or truncated:
                assert terminated != truncated  # exactly one flag
                break
    return record


@pytest.mark.parametrize("formulation", FORMULATIONS)
def test_same_seed_same_rollout(formulation: str) -> None:
    a = rollout(make("paper-env1", formulation), seed=11, episodes=3)
    b = rollout(make("paper-env1", formulation), seed=11, episodes=3)
    c = rollout(make("paper-env1", formulation), seed=12, episodes=3)
    assert a == b
    assert a != c
    # reset(seed=...) seeds np_random (super().reset was called).
    assert a[0][2] == np.random.default_rng(11).random()


def test_pickle_round_trip_mid_episode() -> None:
    env = make("paper-env1", "arrive", render_mode="ansi")
    rng = np.random.default_rng(3)
    env.reset(seed=5)
    for _ in range(40):
        env.step(int(rng.integers(4)))
    twin = pickle.loads(pickle.dumps(env))
    assert twin.render() == env.render()
    actions = rng.integers(4, size=2000)
    for a in actions:
        out_a, out_b = env.step(int(a)), twin.step(int(a))
        assert out_a == out_b
        assert twin.render() == env.render()
        if out_a[2] or out_a[3]:
            break
    else:
        raise AssertionError("the episode never ended")
    assert copy.deepcopy(twin).render() == env.render()


def test_reset_info_and_errors() -> None:
    env = make("paper-env1", render_mode="rgb_array")
    ref = Reference(preset_data("paper-env1"))
    with pytest.raises(RuntimeError, match=r"reset\(\)"):
        env.step(0)
    obs, info = env.reset(seed=0)
    x, y = ref.centre(ref.start)
    assert type(obs) is int
    assert obs == ref.flat(ref.start) == 9
    assert info == {"cell": [0, 9], "position_m": [x, y, 100.0],
                    "rate_bps": pytest.approx(ref.rate[ref.start], rel=REL), "bumped": False,
                    "steps_left": 900, "arrived": False}
    assert all(type(v) is int for v in info["cell"])
    assert all(type(v) is float for v in info["position_m"])
    for bad in (4, -1, 1.5, "left"):
        with pytest.raises(ValueError, match="action"):
            env.step(bad)  # type: ignore[arg-type]
    env.step(np.int64(3))  # numpy integers are actions too
    with pytest.raises(ValueError, match="options"):
        env.reset(options={"start": 3})
    assert env.reset()[1]["cell"] == [0, 9]
    for a in [3] * 9 + [1] * 9:  # fly to the destination
        *_, terminated, truncated, info = env.step(a)
    assert terminated
    assert not truncated
    assert info["arrived"]
    with pytest.raises(RuntimeError, match=r"ended.*reset\(\)"):
        env.step(0)
    with pytest.raises(ValueError, match="render_mode"):
        UAVUplinkEnv(render_mode="human")
    with pytest.raises(ValueError, match="formulation"):
        UAVUplinkEnv(formulation="fly")
    with pytest.raises(TypeError, match="scenario"):
        UAVUplinkEnv(scenario=3)  # type: ignore[arg-type]
    with pytest.warns(UserWarning, match="render mode"):
        assert UAVUplinkEnv().render() is None


# ---------------------------------------------------------------------------------------------
# Dynamics against the reference
# ---------------------------------------------------------------------------------------------
def check_step(out: tuple[Any, ...], want: dict[str, Any], ref: Reference) -> None:
    obs, reward, terminated, truncated, info = out
    assert type(obs) is int
    assert obs == want["obs"]
    assert type(reward) is float
    assert reward == pytest.approx(want["reward"], rel=REL, abs=0.0)
    assert (terminated, truncated) == (want["terminated"], want["truncated"])
    x, y = ref.centre(want["cell"])
    assert info["cell"] == list(want["cell"])
    assert info["position_m"] == pytest.approx([x, y, ref.altitude], rel=1e-12)
    assert info["rate_bps"] == pytest.approx(ref.rate[want["cell"]], rel=REL, abs=0.0)
    assert info["bumped"] is want["bumped"]
    assert info["arrived"] is want["arrived"]
    assert info["steps_left"] == want["steps_left"]


def check_every_transition(env: UAVUplinkEnv, ref: Reference) -> None:
    """Reach every cell but the destination (terminal) by real steps, then try each action."""
    count = 0
    for ix in range(ref.n1):
        for iy in range(ref.n2):
            if (ix, iy) == ref.dest:
                continue
            path = ref.path_to((ix, iy))
            for a in range(4):
                obs, _ = env.reset()
                assert obs == ref.obs(ref.start, ref.max_steps)
                cell, left = ref.start, ref.max_steps
                for b in [*path, a]:
                    want = ref.step(cell, left, b)
                    check_step(env.step(b), want, ref)
                    cell, left = want["cell"], want["steps_left"]
                    if want["terminated"] or want["truncated"]:
                        break
                count += 1
    assert count == 4 * (ref.n1 * ref.n2 - 1)


def check_table(env: UAVUplinkEnv, ref: Reference) -> None:
    assert env.reward_field.shape == (ref.n1, ref.n2)
    for cell, rate in ref.rate.items():
        assert env.reward_field[cell] == pytest.approx(rate, rel=REL, abs=0.0)
    if ref.formulation == "arrive":
        assert not hasattr(env, "P")
        with pytest.raises(AttributeError, match="paper"):
            _ = env.P
        return
    assert sorted(env.P) == list(range(ref.n1 * ref.n2))
    for cell in ref.rate:
        for a in range(4):
            nxt, reward, _, arrived = ref.move(cell, a)
            ((p, s, r, term),) = env.P[ref.flat(cell)][a]
            assert (p, s, term) == (1.0, ref.flat(nxt), arrived)
            assert r == pytest.approx(reward, rel=REL, abs=0.0)


@pytest.mark.parametrize("formulation", FORMULATIONS)
@pytest.mark.parametrize("preset", PRESETS)
def test_every_transition_of_presets(preset: str, formulation: str) -> None:
    ref = Reference(preset_data(preset), formulation)
    env = make(preset, formulation)
    assert ref.max_steps == env.model.max_steps == 900
    assert (ref.start, ref.dest) == ((0, 9), (9, 0))
    check_table(env, ref)
    check_every_transition(env, ref)


def custom(name: str, formulation: str) -> dict[str, Any]:
    """A custom scenario; `arrive` needs a bonus, so column-1x6 gets destination_factor 0.5."""
    data = copy.deepcopy(CUSTOM[name])
    if formulation == "arrive" and data["rewards"]["destination_factor"] == 0:
        data["rewards"]["destination_factor"] = 0.5
    return data


def test_arrive_needs_a_bonus() -> None:
    assert CUSTOM["column-1x6"]["rewards"]["destination_factor"] == 0
    with pytest.raises(ValueError, match="destination_factor"):
        UAVUplinkEnv(Scenario.from_dict(CUSTOM["column-1x6"]), "arrive")


@pytest.mark.parametrize("formulation", FORMULATIONS)
@pytest.mark.parametrize("name", sorted(CUSTOM))
def test_other_shapes_match_reference(name: str, formulation: str, tmp_path: Path) -> None:
    data = custom(name, formulation)
    ref = Reference(data, formulation)
    assert ref.boundary < 0
    for scenario in (write_scenario(tmp_path, data), Scenario.from_dict(data)):
        env = make(scenario, formulation)
        check_table(env, ref)
        check_every_transition(env, ref)


@pytest.mark.parametrize("formulation", FORMULATIONS)
@pytest.mark.parametrize("name", sorted(CUSTOM))
def test_random_rollouts_match_reference(name: str, formulation: str) -> None:
    """Whole episodes, to the end: truncation under `paper`, failure or arrival under `arrive`."""
    data = custom(name, formulation)
    ref = Reference(data, formulation)
    env = make(Scenario.from_dict(data), formulation)
    rng = np.random.default_rng(2024)
    ends = {"arrived": 0, "failed": 0, "truncated": 0}
    for _ in range(200):
        env.reset()
        cell, left = ref.start, ref.max_steps
        while True:
            a = int(rng.integers(4))
            want = ref.step(cell, left, a)
            check_step(env.step(a), want, ref)
            cell, left = want["cell"], want["steps_left"]
            if want["terminated"] or want["truncated"]:
                ends["arrived" if want["arrived"] else
                     "failed" if want["terminated"] else "truncated"] += 1
                break
    if formulation == "arrive":
        assert ends["truncated"] == 0
        assert ends["failed"] > 0
    else:
        assert ends["failed"] == 0
        assert ends["truncated"] > 0


# ---------------------------------------------------------------------------------------------
# Episode ends on a tiny grid
# ---------------------------------------------------------------------------------------------
@pytest.fixture
def tiny(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(TINY_3X1, encoding="utf-8")
    return path


def tiny_rates() -> list[float]:
    ref = Reference(tomllib.loads(TINY_3X1))
    return [ref.rate[(ix, 0)] for ix in range(3)]


@pytest.mark.parametrize("formulation", FORMULATIONS)
def test_arrival_on_last_step_is_terminated(tiny: Path, formulation: str) -> None:
    env = make(tiny, formulation)
    rates = tiny_rates()
    homebound = 3 * (formulation == "arrive")  # slack = 0 all along
    obs, info = env.reset()
    assert info["steps_left"] == 2
    assert obs == 0 + homebound
    obs, r, terminated, truncated, info = env.step(3)
    assert (r, terminated, truncated, info["steps_left"]) == (pytest.approx(rates[1]), False,
                                                              False, 1)
    assert obs == 1 + homebound
    obs, r, terminated, truncated, info = env.step(3)
    assert terminated is True
    assert truncated is False
    assert obs == 2 + homebound
    assert r == pytest.approx(10.0 * max(rates))
    assert info["arrived"] is True
    assert info["cell"] == [2, 0]
    assert info["steps_left"] == 0


def test_non_arrival_on_last_step_is_truncated(tiny: Path) -> None:
    env = make(tiny, "paper")
    rates = tiny_rates()
    for first, second, cell, rewards in ((3, 2, 0, (rates[1], rates[0])),
                                         (0, 3, 1, (-7.0, rates[1]))):
        env.reset()
        _, r1, term1, trunc1, info1 = env.step(first)
        _, r2, term2, trunc2, info2 = env.step(second)
        assert (term1, trunc1, term2, trunc2) == (False, False, False, True)
        assert (r1, r2) == (pytest.approx(rewards[0]), pytest.approx(rewards[1]))
        assert info1["bumped"] is (first == 0)
        assert info2["arrived"] is False
        assert info2["cell"] == [cell, 0]
        with pytest.raises(RuntimeError, match=r"reset\(\)"):
            env.step(3)


def test_arrive_failure_terminates(tiny: Path) -> None:
    env = make(tiny, "arrive")
    obs, _ = env.reset()
    assert obs == 0 + 3  # slack = 2 - 2 = 0: homebound from the start
    repaid = -10.0 * max(tiny_rates())  # a failing step earns -bonus, not its usual reward
    for action, cell, reward in ((0, 0, repaid), (2, 0, repaid), (1, 0, repaid)):
        env.reset()
        obs, r, terminated, truncated, info = env.step(action)  # a rebound wastes the slack
        assert (terminated, truncated, info["arrived"], info["bumped"]) == (True, False,
                                                                            False, True)
        assert r == pytest.approx(reward)
        assert obs == cell + 3
        assert info["cell"] == [cell, 0]
    env.reset()
    env.step(3)
    obs, r, terminated, truncated, info = env.step(2)  # backwards on the last step: failure
    assert (terminated, truncated, info["arrived"], obs) == (True, False, False, 0 + 3)
    assert r == pytest.approx(repaid)


def test_arrive_homebound_bit(tmp_path: Path) -> None:
    data = tomllib.loads(TINY_3X1)
    data["area"] = {"x_m": [0, 100], "y_m": [0, 20], "cells": [5, 1]}
    data["uav"].update(max_flight_s=14.0, destination_m=[90, 10])  # 7 steps, distance 4
    env = make(write_scenario(tmp_path, data), "arrive")
    n = 5
    obs, _ = env.reset()
    assert obs == 0  # slack 3
    # (action, cell after, slack after): right keeps the slack, a rebound or left lowers it.
    script = [(3, 1, 3), (2, 0, 1), (3, 1, 1), (3, 2, 1), (0, 2, 0), (3, 3, 0), (3, 4, 0)]
    for a, cell, slack in script:
        obs, _, terminated, truncated, info = env.step(a)
        assert info["cell"] == [cell, 0]
        assert info["steps_left"] - abs(cell - 4) == slack
        assert obs == cell + n * (slack <= 1)
        assert not truncated
        assert terminated is (cell == 4)
    assert info["arrived"]


# ---------------------------------------------------------------------------------------------
# Rendering
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["paper-env1", "offset-8x4"])
def test_render_ansi(name: str) -> None:
    data = CUSTOM[name] if name in CUSTOM else preset_data(name)
    ref = Reference(data)
    env = make(Scenario.from_dict(data), render_mode="ansi")
    env.reset()

    def grid() -> list[str]:
        text = env.render()
        assert isinstance(text, str)
        lines = text.rstrip("\n").split("\n")
        assert len(lines) == ref.n2 + 1
        assert "step" in lines[-1]
        assert all(len(line) == 3 * ref.n1 for line in lines[:-1])
        return lines

    def at(lines: list[str], cell: tuple[int, int]) -> str:
        row = lines[ref.n2 - 1 - cell[1]]  # y increases upwards
        return row[3 * cell[0]:3 * cell[0] + 3]

    lines = grid()
    assert at(lines, ref.start) == "[S]"
    assert at(lines, ref.dest) == " D "
    assert "".join(lines[:-1]).count("S") == 1
    assert "".join(lines[:-1]).count("D") == 1
    users = {ref.cell_of(u["position_m"]) for u in ref.users
             if ref.x0 <= u["position_m"][0] <= ref.x1 and ref.y0 <= u["position_m"][1] <= ref.y1}
    assert users
    assert all(at(lines, c) == " * " for c in users - {ref.start, ref.dest})
    assert "".join(lines[:-1]).count("*") == len(users - {ref.start, ref.dest})
    env.step(3)
    env.step(1)
    lines = grid()
    here = (ref.start[0] + 1, ref.start[1] - 1)
    assert at(lines, ref.start) == " S "
    assert at(lines, here)[0] + at(lines, here)[2] == "[]"
    assert "".join(lines[:-1]).count("[") == 1
    assert f"cell [{here[0]}, {here[1]}]" in lines[-1]
    assert "step 2/" in lines[-1]


@pytest.mark.parametrize("name", ["paper-env1", "offset-8x4"])
def test_render_rgb_array(name: str) -> None:
    data = CUSTOM[name] if name in CUSTOM else preset_data(name)
    ref = Reference(data)
    env = make(Scenario.from_dict(data), render_mode="rgb_array")
    env.reset()
    img = env.render()
    assert isinstance(img, np.ndarray)
    assert img.dtype == np.uint8
    assert img.shape == (ref.n2 * CELL_PX, ref.n1 * CELL_PX, 3)

    def tile(frame: np.ndarray, cell: tuple[int, int]) -> np.ndarray:
        r0, c0 = (ref.n2 - 1 - cell[1]) * CELL_PX, cell[0] * CELL_PX  # y increases upwards
        return frame[r0:r0 + CELL_PX, c0:c0 + CELL_PX]

    mid = CELL_PX // 2
    for cell in (ref.start, ref.dest):  # a frame on all four edges, heat-map colour inside
        t = tile(img, cell)
        for edge in (t[0, mid], t[-1, mid], t[mid, 0], t[mid, -1], t[0, 0], t[-1, -1]):
            assert not np.array_equal(edge, t[5, 5])
            assert np.array_equal(edge, t[0, mid])
    assert not np.array_equal(tile(img, ref.start)[0, 0], tile(img, ref.dest)[0, 0])
    # The UAV's disc at the start's centre.
    assert not np.array_equal(tile(img, ref.start)[CELL_PX // 2, CELL_PX // 2],
                              tile(img, ref.start)[5, 5])
    # Plain cells (no marker; a user's square may spill over its neighbours) are uniform; the
    # best and the worst cell differ.
    near_users = {(ix + dx, iy + dy) for ix, iy in map(ref.cell_of, (u["position_m"] for u in
                                                                     ref.users))
                  for dx in (-1, 0, 1) for dy in (-1, 0, 1)}
    plain = [c for c in ref.rate if c not in {ref.start, ref.dest} | near_users]
    assert len(plain) >= ref.n1 * ref.n2 // 3
    for cell in plain:
        t = tile(img, cell)
        assert (t == t[0, 0]).all()
    # The heat map's colours brighten (R + G + B) with the reference rate, y upwards.
    by_rate = sorted(plain, key=ref.rate.__getitem__)
    brightness = [int(tile(img, c)[0, 0].astype(int).sum()) for c in by_rate]
    assert all(b - a >= -3 for a, b in itertools.pairwise(brightness))  # rounding
    assert brightness[-1] - brightness[0] > 200
    # The UAV flies two cells right: the middle cell shows a horizontal line, the UAV moves on.
    first = img.copy()
    env.step(3)
    env.step(3)
    img = env.render()
    assert isinstance(img, np.ndarray)
    middle, moved = (ref.start[0] + 1, ref.start[1]), (ref.start[0] + 2, ref.start[1])
    t = tile(img, middle)
    line = t[mid, 0]
    assert tuple(line) == (255, 255, 255)  # white, as documented
    assert not np.array_equal(line, tile(first, middle)[mid, 0])
    assert all(np.array_equal(t[mid, c], line) for c in range(CELL_PX))
    assert np.array_equal(t[2, mid], tile(first, middle)[2, mid])  # not a vertical line
    assert np.array_equal(tile(img, moved)[mid, mid], tile(first, ref.start)[mid, mid])
    assert not np.array_equal(tile(img, ref.start)[mid, mid], tile(first, ref.start)[mid, mid])
    # A new episode starts a new trajectory.
    env.reset()
    again = env.render()
    assert isinstance(again, np.ndarray)
    assert np.array_equal(again, first)


def test_gym_make_with_the_module_prefix_imports_the_package() -> None:
    """Gymnasium 1.x has no plugin entry points: "uavqirl:uavqirl/UAVUplink-v0" imports it."""
    import subprocess
    import sys

    code = ("import sys, gymnasium as gym\n"
            "assert 'uavqirl' not in sys.modules\n"
            "env = gym.make('uavqirl:uavqirl/UAVUplink-v0', scenario='paper-env1')\n"
            "obs, info = env.reset(seed=0)\n"
            "print(type(env.unwrapped).__name__, info['cell'])\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, check=False)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split()[0] == "UAVUplinkEnv"
