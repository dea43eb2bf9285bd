"""The team figure: who serves whom, derived from a joint trajectory, against the env's infos."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest

from tests.shared import two_uavs
from uavqirl.model.scenario import Scenario
from uavqirl.multi import parallel_env
from uavqirl.reporting.team_figures import UAV_COLOURS, serving_steps, team_trajectories_figure


def rollout(scenario: Scenario, formulation: str, seed: int
            ) -> tuple[list[list[list[int]]], list[bool], list[dict[int, int]]]:
    """A random joint rollout: each UAV's cells, whether it arrived, the users served per step."""
    env = parallel_env(scenario, formulation)
    _, infos = env.reset(seed=seed)
    names = list(env.possible_agents)
    paths = {a: [list(infos[a]["cell"])] for a in names}
    arrived = dict.fromkeys(names, False)
    served: list[dict[int, int]] = []
    rng = np.random.default_rng(seed)
    while env.agents:
        actions = {a: int(rng.integers(4)) for a in env.agents}
        _, _, _, _, infos = env.step(actions)
        step: dict[int, int] = {}
        for a, info in infos.items():
            paths[a].append(list(info["cell"]))
            arrived[a] = arrived[a] or bool(info["arrived"])
            for k in info["served_users"]:
                step[int(k)] = names.index(a)
        served.append(step)
    return [paths[a] for a in names], [arrived[a] for a in names], served


@pytest.mark.parametrize(("formulation", "steps_s", "seed"), [
    ("paper", 120.0, 0), ("paper", 120.0, 1), ("arrive", 60.0, 2), ("arrive", 60.0, 3),
    ("arrive", 44.0, 4)])
def test_serving_steps_match_the_envs_served_users(formulation: str, steps_s: float,
                                                   seed: int) -> None:
    sc = two_uavs(max_flight_s=steps_s)
    paths, arrived, served = rollout(sc, formulation, seed)
    derived = serving_steps(sc, paths, arrived)
    assert derived.shape == (len(served), len(sc.users))
    for t, step in enumerate(served):
        expected = [step.get(k, -1) for k in range(len(sc.users))]
        assert list(derived[t]) == expected, (t, paths)
    assert any(-1 not in row for row in derived)  # some step serves every user


def test_the_figure_draws_each_uav_in_its_colour() -> None:
    sc = two_uavs(max_flight_s=120.0)
    paths, arrived, _ = rollout(sc, "paper", 0)
    fig = team_trajectories_figure(sc, paths, arrived)
    ax = fig.axes[0]
    for j in range(2):
        (line,) = [ln for ln in ax.get_lines() if ln.get_gid() == f"uav-path-{j}"]
        assert matplotlib.colors.to_hex(line.get_color()) == UAV_COLOURS[j].lower()
        assert len(line.get_xdata()) == len(paths[j])
    (users,) = [c for c in ax.collections if c.get_gid() == "users-by-uav"]
    assert len(users.get_offsets()) == len(sc.users)
