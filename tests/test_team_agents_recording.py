"""The team learners' recorded greedy rollout against the environment replaying it."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

from tests.shared import TINY_TOML, two_uavs
from uavqirl.agents.team import TEAM_ALGORITHMS, TeamTraining, train_team
from uavqirl.model.scenarios.scenario import Scenario
from uavqirl.multi import parallel_env


def tiny_map() -> Scenario:
    """Four by four cells of 20 m, two UAVs crossing, a building in the middle, 12 steps."""
    data = tomllib.loads(TINY_TOML)
    data["area"] = {"x_m": [0, 80], "y_m": [0, 80], "cells": [4, 4]}
    data["uav"]["max_flight_s"] = 24
    data["uav"]["start_m"] = [[10, 70], [70, 70]]
    data["uav"]["destination_m"] = [[70, 10], [10, 10]]
    data["map"] = {"buildings": [[1, 1], [2, 2]]}
    return Scenario.from_dict(data)


def replay(sc: Scenario, result: TeamTraining, observation: str
           ) -> tuple[list[list[int]], list[list[int]], float, list[bool], list[bool]]:
    """The environment flown by the greedy actions of ``result``'s tables (argmax, ties low).

    Each UAV's flat cells, each step's serving UAV per user (-1: none), the team return, and
    each UAV's arrived and failed flags.
    """
    env = parallel_env(sc, result.formulation, observation=observation)
    obs, infos = env.reset(seed=0)
    names = list(env.possible_agents)
    n_states = env.model.models[0].n_states
    first = "probabilities" if result.algorithm == "qirl" else "q"
    paths = [[sc.flat(tuple(infos[a]["cell"]))] for a in names]
    serving: list[list[int]] = []
    total = 0.0
    arrived = [False] * len(names)
    failed = [False] * len(names)
    while env.agents:
        actions = {}
        for a in env.agents:
            o = obs[a]
            index = int(o) if observation == "own" else int(o[0]) + n_states * int(o[1])
            actions[a] = int(np.argmax(result.tables[names.index(a)][first][index]))
        obs, rewards, _, _, infos = env.step(actions)
        step = [-1] * len(sc.users)
        for a, info in infos.items():
            j = names.index(a)
            paths[j].append(sc.flat(tuple(info["cell"])))
            arrived[j] = bool(info["arrived"])
            failed[j] = bool(info["failed"])
            for k in info["served_users"]:
                step[int(k)] = j
        total += sum(rewards.values())
        serving.append(step)
    return paths, serving, total, arrived, failed


@pytest.mark.parametrize("scenario", ["two-uavs", "tiny-map"])
@pytest.mark.parametrize("observation", ["own", "others"])
@pytest.mark.parametrize("formulation", ["paper", "arrive"])
@pytest.mark.parametrize("algorithm", TEAM_ALGORITHMS)
def test_the_recorded_rollout_is_the_envs_replay(algorithm: str, formulation: str,
                                                 observation: str, scenario: str) -> None:
    sc = two_uavs(max_flight_s=80.0) if scenario == "two-uavs" else tiny_map()
    result = train_team(sc, algorithm, seed=3, episodes=150, formulation=formulation,
                        observation=observation, every=40, plan=False)
    paths, serving, total, arrived, failed = replay(sc, result, observation)
    assert [list(t) for t in result.trajectories] == paths
    assert result.serving.shape == (len(serving), len(sc.users))
    assert result.serving.tolist() == serving
    assert result.checkpoints[-1, 4] == len(serving)
    assert result.greedy_return == total
    assert result.all_arrived == all(arrived)
    assert result.any_failed == any(failed)
    for j, path in enumerate(paths):
        assert len(result.trajectories[j]) == len(path)


def test_the_recording_holds_steps_where_both_uavs_serve() -> None:
    # the learners look the two serving UAVs' rewards up in a table; the recording associates
    result = train_team(two_uavs(max_flight_s=80.0), "qlearning-egreedy", seed=0, episodes=50,
                        formulation="paper", every=0, plan=False)
    both = [set(row.tolist()) >= {0, 1} for row in result.serving]
    assert any(both)
    assert result.trajectories[0][0] == 9  # [0, 9]
    assert result.trajectories[1][0] == 99  # [9, 9]
