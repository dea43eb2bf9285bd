"""The PettingZoo environment of a team: the API test, observations, infos, rendering."""

from __future__ import annotations

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from tests.shared import two_uavs
from uavqirl.model.scenarios.scenario import Scenario
from uavqirl.multi import TeamUplinkEnv, parallel_env


@pytest.mark.parametrize("observation", ["own", "others"])
@pytest.mark.parametrize("formulation", ["paper", "arrive"])
def test_pettingzoo_parallel_api_test_passes(formulation: str, observation: str) -> None:
    parallel_api_test(parallel_env(two_uavs(), formulation, observation=observation),
                      num_cycles=1000)


def test_agents_observations_and_infos() -> None:
    env = parallel_env(two_uavs(), "arrive", observation="others")
    assert isinstance(env, TeamUplinkEnv)
    obs, infos = env.reset(seed=0)
    assert env.agents == ["uav_0", "uav_1"]
    assert list(obs["uav_0"]) == [9, 99]  # own state (cell [0, 9]), then UAV 1's cell [9, 9]
    assert infos["uav_1"]["cell"] == [9, 9]
    obs, rewards, terms, truncs, infos = env.step({"uav_0": 3, "uav_1": 2})
    assert list(obs["uav_0"]) == [19, 89]
    assert infos["uav_0"]["team_reward"] == rewards["uav_0"] + rewards["uav_1"]
    for agent in env.possible_agents:
        info = infos[agent]
        assert info["rate_bps"] == rewards[agent]
        assert not info["rebounded"]
        assert not info["arrived"]
    served = infos["uav_0"]["served_users"] + infos["uav_1"]["served_users"]
    assert sorted(served) == list(range(len(env.scenario.users)))
    assert not any(terms.values())
    assert not any(truncs.values())


def test_a_uav_that_arrives_leaves_the_agents() -> None:
    sc = two_uavs()
    env = parallel_env(sc, "paper")
    env.reset()
    # UAV 1 flies down the right edge then left along the bottom; UAV 0 waits at the top edge
    for _ in range(9):
        env.step({"uav_0": 0, "uav_1": 1})
    for _ in range(9):
        _, _, terms, _, infos = env.step({"uav_0": 0, "uav_1": 2})
    assert terms["uav_1"]
    assert infos["uav_1"]["arrived"]
    assert env.agents == ["uav_0"]
    _, rewards, *_ = env.step({"uav_0": 0})
    assert list(rewards) == ["uav_0"]


def test_render_modes_and_seeding() -> None:
    env = parallel_env(two_uavs(), render_mode="ansi")
    env.reset(seed=1)
    text = env.render()
    assert isinstance(text, str)
    assert "[0]" in text
    assert "[1]" in text
    rgb = parallel_env(two_uavs(), render_mode="rgb_array")
    rgb.reset(seed=1)
    frame = rgb.render()
    assert isinstance(frame, np.ndarray)
    assert frame.shape == (240, 240, 3)
    assert frame.dtype == np.uint8
    a = parallel_env(two_uavs())
    a.reset(seed=5)
    b = parallel_env(two_uavs())
    b.reset(seed=5)
    assert a.np_random.random() == b.np_random.random()
    with pytest.raises(ValueError, match="render_mode"):
        parallel_env(two_uavs(), render_mode="human")
    with pytest.raises(ValueError, match="observation"):
        parallel_env(two_uavs(), observation="all")


def test_render_shows_a_city_maps_blocked_cells() -> None:
    data = two_uavs().to_dict()
    data["map"] = {"buildings": [[4, 4]], "no_fly": [[6, 6]]}
    sc = Scenario.from_dict(data)
    env = parallel_env(sc, render_mode="ansi")
    env.reset(seed=0)
    text = env.render()
    assert isinstance(text, str)
    assert text.splitlines()[9 - 4][3 * 4:3 * 4 + 3] == " # "
    rgb = parallel_env(sc, render_mode="rgb_array")
    rgb.reset(seed=0)
    frame = rgb.render()
    assert isinstance(frame, np.ndarray)
    r, c = (9 - 6) * 24 + 12, 6 * 24 + 12  # the no-fly cell's centre pixel
    assert tuple(frame[r, c]) == (210, 25, 25)
