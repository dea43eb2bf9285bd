"""The four convergence figures (`uavqirl.model.objectives`) against plain brute force.

The brute-force rules below are written from the rules' statements alone: a loop over every
candidate checkpoint or episode, checking each one's condition directly.
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from uavqirl.model import objectives
from uavqirl.model.objectives import (
    BEHAVIOUR_WINDOW,
    behaviour_episodes,
    behaviour_sustained_episodes,
    greedy_episodes,
    greedy_sustained_episodes,
)

W = 20


def brute_greedy(episodes, qualities, theta):
    for i in range(len(qualities)):
        if qualities[i] >= theta:
            return int(episodes[i])
    return None


def brute_greedy_sustained(episodes, qualities, theta):
    for i in range(len(qualities)):
        if all(qualities[j] >= theta for j in range(i, len(qualities))):
            return int(episodes[i])
    return None


def brute_mean(returns, e):
    """Mean of the returns of episodes e-19..e (episodes numbered from 1), summed in order."""
    total = 0.0
    for k in range(e - W + 1, e + 1):
        total += float(returns[k - 1])
    return total / W


def brute_behaviour(returns, optimum, theta):
    if not optimum > 0:
        return None
    for e in range(W, len(returns) + 1):
        if brute_mean(returns, e) >= theta * optimum:
            return e
    return None


def brute_behaviour_sustained(returns, optimum, theta):
    if not optimum > 0:
        return None
    for e in range(W, len(returns) + 1):
        if all(brute_mean(returns, f) >= theta * optimum for f in range(e, len(returns) + 1)):
            return e
    return None


def test_window_is_twenty():
    assert BEHAVIOUR_WINDOW == W


def test_greedy_rules_match_brute_force_on_random_series():
    rng = np.random.default_rng(20240601)
    for _ in range(600):
        n = int(rng.integers(0, 25))
        every = int(rng.integers(1, 60))
        episodes = [every * (i + 1) for i in range(n)]
        kind = rng.integers(3)
        if kind == 0:
            q = rng.random(n)
        elif kind == 1:  # a learning curve with noise: rises, dips
            q = np.clip(np.linspace(0, 1.1, n) + rng.normal(0, 0.15, n), 0, 1)
        else:  # few distinct values, so that equality with theta happens
            q = rng.choice([0.0, 0.5, 0.9, 1.0], n)
        theta = float(rng.choice([0.9, 0.5, 1.0, float(rng.random())]))
        assert greedy_episodes(episodes, q, theta) == brute_greedy(episodes, q, theta)
        assert greedy_sustained_episodes(episodes, q, theta) == \
            brute_greedy_sustained(episodes, q, theta)
        assert greedy_episodes(episodes, q, theta) == objectives.episodes_to_threshold(
            zip(episodes, q, strict=True), theta)


def test_behaviour_rules_match_brute_force_on_random_series():
    rng = np.random.default_rng(7)
    for _ in range(300):
        n = int(rng.integers(0, 90))
        optimum = float(rng.choice([1.0, 3.7, 250.0, 0.0, -2.0]))
        kind = rng.integers(3)
        if kind == 0:
            r = rng.normal(optimum * 0.8, abs(optimum) * 0.3 + 0.1, n)
        elif kind == 1:
            r = np.linspace(0, 1.2, n) * optimum + rng.normal(0, 0.1, n)
        else:  # a few values: exact means at theta x R* occur
            r = rng.choice([0.0, 0.9, 1.0], n) * optimum
        theta = float(rng.choice([0.9, 0.5, 1.0]))
        assert behaviour_episodes(r, optimum, theta) == brute_behaviour(r, optimum, theta)
        assert behaviour_sustained_episodes(r, optimum, theta) == \
            brute_behaviour_sustained(r, optimum, theta)


def test_behaviour_means_are_the_in_order_sums():
    rng = np.random.default_rng(3)
    r = rng.normal(0, 1e3, 57)
    means = objectives.behaviour_means(r)
    assert means.shape == (57 - W + 1,)
    for j, m in enumerate(means):
        assert m == brute_mean(r, j + W)  # bit for bit
    assert objectives.behaviour_means(r[:W - 1]).size == 0


def test_fewer_than_window_episodes_never_reach():
    r = np.full(W - 1, 10.0)
    assert behaviour_episodes(r, 1.0, 0.9) is None
    assert behaviour_sustained_episodes(r, 1.0, 0.9) is None
    assert behaviour_episodes([], 1.0, 0.9) is None
    assert behaviour_sustained_episodes([], 1.0, 0.9) is None
    assert behaviour_episodes(np.full(W, 10.0), 1.0, 0.9) == W


def test_no_checkpoints_and_never_reached():
    assert greedy_episodes([], [], 0.9) is None
    assert greedy_sustained_episodes([], [], 0.9) is None
    assert greedy_episodes([50, 100], [0.2, 0.89], 0.9) is None
    assert greedy_sustained_episodes([50, 100], [0.2, 0.89], 0.9) is None
    assert behaviour_episodes(np.full(100, 0.5), 1.0, 0.9) is None
    assert behaviour_sustained_episodes(np.full(100, 0.5), 1.0, 0.9) is None


def test_reached_only_at_the_last_checkpoint_or_episode():
    assert greedy_episodes([50, 100, 150], [0.1, 0.5, 0.95], 0.9) == 150
    assert greedy_sustained_episodes([50, 100, 150], [0.1, 0.5, 0.95], 0.9) == 150
    r = np.zeros(60)
    r[-1] = 0.9 * W  # the last window's mean is 0.9 exactly, no earlier one reaches it
    assert behaviour_episodes(r, 1.0, 0.9) == 60
    assert behaviour_sustained_episodes(r, 1.0, 0.9) == 60


def test_dips_after_reaching():
    eps, q = [50, 100, 150, 200, 250], [0.95, 0.5, 0.92, 1.0, 0.93]
    assert greedy_episodes(eps, q, 0.9) == 50
    assert greedy_sustained_episodes(eps, q, 0.9) == 150
    assert greedy_sustained_episodes(eps, [0.95, 1.0, 0.3], 0.9) is None  # dips at the end
    r = np.concatenate([np.ones(30), np.zeros(5), np.ones(40)])
    assert behaviour_episodes(r, 1.0, 0.9) == W
    # a window holding 3 or more of the zero episodes 31..35 has a mean <= 0.85: the last
    # one ends at episode 33 + 19 = 52, so the mean stays >= 0.9 from episode 53 on
    assert behaviour_sustained_episodes(r, 1.0, 0.9) == 53
    # at 0.99 every window holding a zero misses: the last ends at 35 + 19 = 54
    assert behaviour_sustained_episodes(r, 1.0, 0.99) == 35 + W
    assert behaviour_sustained_episodes(np.concatenate([np.ones(40), np.zeros(10)]),
                                        1.0, 0.9) is None


def test_exact_equality_at_theta_counts():
    assert greedy_episodes([10, 20], [0.5, 0.9], 0.9) == 20
    assert greedy_sustained_episodes([10, 20, 30], [0.9, 0.9, 0.9], 0.9) == 10
    r = np.full(25, 0.5)
    assert behaviour_episodes(r, 1.0, 0.5) == W
    assert behaviour_sustained_episodes(r, 1.0, 0.5) == W
    assert behaviour_episodes(r, 1.0, math.nextafter(0.5, 1.0)) is None


def test_optimum_not_positive_gives_none():
    r = np.full(50, 5.0)
    for optimum in (0.0, -1.0, float("nan")):
        assert behaviour_episodes(r, optimum, 0.9) is None
        assert behaviour_sustained_episodes(r, optimum, 0.9) is None


def test_nan_quality_or_return_never_reaches():
    assert greedy_episodes([1, 2], [float("nan"), 0.95], 0.9) == 2
    assert greedy_sustained_episodes([1, 2], [0.95, float("nan")], 0.9) is None
    r = np.ones(40)
    r[-1] = float("nan")
    assert behaviour_episodes(r, 1.0, 0.9) == W
    assert behaviour_sustained_episodes(r, 1.0, 0.9) is None


@pytest.mark.parametrize("theta", [0.9, 0.0])
def test_figures_are_python_ints(theta):
    value = greedy_episodes(np.array([5, 10]), np.array([1.0, 1.0]), theta)
    assert type(value) is int
    assert type(behaviour_episodes(np.ones(30), 1.0, theta)) is int


# ---------------------------------------------------------------------------------------------
# The figures in run records and results directories
# ---------------------------------------------------------------------------------------------
GOLDEN_SWEEP = Path(__file__).parent / "golden" / "sweep-dir"


def _expected(record):
    cps = record["checkpoints"]
    eps, q = [c["episode"] for c in cps], [c["quality"] for c in cps]
    r, opt, theta = record["curves"]["return"], record["optimum_return"], record["threshold"]
    return {"greedy_episodes": brute_greedy(eps, q, theta),
            "greedy_sustained_episodes": brute_greedy_sustained(eps, q, theta),
            "behaviour_episodes": brute_behaviour(r, opt, theta),
            "behaviour_sustained_episodes": brute_behaviour_sustained(r, opt, theta)}


def test_a_run_record_holds_the_four_figures():
    from uavqirl.experiments.runs import CONVERGENCE_KEYS, RunSpec, execute, resolve_params
    from uavqirl.model.scenarios.scenario import Scenario

    sc = Scenario.load("paper-env1")
    spec = RunSpec("qlearning-egreedy", sc, "paper", 1, 120, resolve_params(
        "qlearning-egreedy", {}), checkpoint_every=20, threshold=0.5)
    record = execute(spec)
    assert set(CONVERGENCE_KEYS) <= set(record)
    assert {k: record[k] for k in CONVERGENCE_KEYS} == _expected(record)
    assert record["greedy_episodes"] == record["episodes_to_threshold"]


def test_a_results_directory_written_before_gets_them_on_read(tmp_path):
    from uavqirl.experiments.runs import CONVERGENCE_KEYS, with_convergence
    from uavqirl.experiments.storage.results import results
    from uavqirl.experiments.storage.shards import read_run_shard
    from uavqirl.experiments.storage.store import finished_runs, shard_files

    d = tmp_path / "old"
    shutil.copytree(GOLDEN_SWEEP, d)
    stored = [r for p in shard_files(d) for r in read_run_shard(p, True)]
    assert stored
    assert not any(k in r for r in stored for k in CONVERGENCE_KEYS), \
        "the committed sweep-dir is meant to predate the convergence figures"
    full = finished_runs(d, series=True)
    brief = finished_runs(d, series=False)
    for run_id, record in full.items():
        want = _expected(record)
        assert {k: record[k] for k in CONVERGENCE_KEYS} == want
        assert {k: brief[run_id][k] for k in CONVERGENCE_KEYS} == want
        assert "curves" not in brief[run_id]
        assert "trajectory" not in brief[run_id]
    rows = results(d)
    assert rows
    assert all(set(CONVERGENCE_KEYS) <= set(row) for row in rows)
    # a record without what a figure needs gets null
    bare = with_convergence({"threshold": 0.9, "optimum_return": 1.0})
    assert all(bare[k] is None for k in CONVERGENCE_KEYS)
    greedy_only = with_convergence({"threshold": 0.9, "checkpoints": [
        {"episode": 10, "quality": 0.95}]})
    assert greedy_only["greedy_episodes"] == 10
    assert greedy_only["behaviour_episodes"] is None
