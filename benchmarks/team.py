"""Benchmark of the team learners (uavqirl.agents.team): joint steps per second.

paper-env1 with a second UAV (starts [0, 9] and [9, 9], destinations [9, 0] and [0, 0]), 900
steps; each learner (default hyperparameters, observation "own") learns 2000 episodes without
checkpoints after a short warm-up (compilation). A joint step moves every flying UAV once. The
columns: two UAVs, a team of one UAV (paper-env1), the single learner on the same scenario, and
the ratio of two UAVs' joint steps to the single learner's steps (two learners select and update
per joint step: 0.5 is the ceiling where the joint step itself costs nothing).

    .venv/bin/python benchmarks/team.py [--episodes N]
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from uavqirl.agents.base import get_algorithm
from uavqirl.agents.team import TEAM_ALGORITHMS, train_team
from uavqirl.model.scenarios.scenario import Scenario
from uavqirl.model.teams.team import build_team_model
from uavqirl.model.uav.mdp import build_model


def two_uavs() -> Scenario:
    """paper-env1 with a second UAV."""
    data = Scenario.load("paper-env1").to_dict()
    data["uav"]["start_m"] = [[10.0, 190.0], [190.0, 190.0]]
    data["uav"]["destination_m"] = [[190.0, 10.0], [10.0, 10.0]]
    return Scenario.from_dict(data)


def team_rate(scenario: Scenario, formulation: str, algorithm: str, episodes: int) -> float:
    """Joint steps per second of a team learning ``episodes`` episodes."""
    team = build_team_model(scenario, formulation)
    train_team(team, algorithm, 0, episodes=2, every=0, plan=False)  # compile
    t0 = time.perf_counter()
    result = train_team(team, algorithm, 0, episodes=episodes, every=0, plan=False)
    return float(result.lengths.sum()) / (time.perf_counter() - t0)


def single_rate(formulation: str, algorithm: str, episodes: int) -> float:
    """Steps per second of the single learner on paper-env1."""
    agent = get_algorithm(algorithm)(build_model(Scenario.load("paper-env1"), formulation),
                                     None, np.random.default_rng(0))
    agent.learn(2)
    t0 = time.perf_counter()
    stats = agent.learn(episodes)
    return stats.steps / (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=2000, help="episodes per figure")
    args = parser.parse_args()
    print("uavqirl team learners benchmark: million joint steps per second")
    print(f"  numpy {np.__version__}, python {platform.python_version()}, "
          f"{args.episodes} episodes per figure")
    print(f"  {'algorithm':<22} {'formulation':<11} {'2 UAVs':>8} {'1 UAV':>8} {'single':>8} "
          f"{'2/single':>8}")
    for formulation in ("paper", "arrive"):
        for algorithm in TEAM_ALGORITHMS:
            two = team_rate(two_uavs(), formulation, algorithm, args.episodes)
            one = team_rate(Scenario.load("paper-env1"), formulation, algorithm, args.episodes)
            single = single_rate(formulation, algorithm, args.episodes)
            print(f"  {algorithm:<22} {formulation:<11} {two / 1e6:>8.2f} {one / 1e6:>8.2f} "
                  f"{single / 1e6:>8.2f} {two / single:>8.2f}")


if __name__ == "__main__":
    main()
