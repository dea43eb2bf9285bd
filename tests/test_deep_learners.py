"""The deep learners (``dqn``, ``ppo`` and their ``-view`` forms): truncation, runs, policies.

The learners' compiled programs take 10-20 s each to build cold, so the tests share a few
configurations (the tiny 3 x 3 scenario, 10 steps per episode; JAX's persistent cache keeps
them between processes: docs/deep.md). Rewards here are float32 (JAX's default); the float64
equality of the environment with the model's step rule is tests/test_deep_env.py's.
"""

from __future__ import annotations

import subprocess
import sys
from typing import Any

import numpy as np
import pytest

from tests.shared import TINY_TOML
from uavqirl import Scenario
from uavqirl.agents import ALGORITHMS, DEEP_ALGORITHMS, get_algorithm, is_deep
from uavqirl.agents.deep.learners import DeepAgent
from uavqirl.model.uav.mdp import build_model

jax = pytest.importorskip("jax", reason="the deep extra is not installed")


@pytest.fixture(scope="module")
def tiny_model() -> Any:
    return build_model(Scenario.from_toml(TINY_TOML), "paper")


def test_the_deep_learners_are_registered_with_searched_hyperparameters() -> None:
    assert set(DEEP_ALGORITHMS) <= set(ALGORITHMS)
    for name in DEEP_ALGORITHMS:
        cls = get_algorithm(name)
        assert is_deep(name)
        assert is_deep(cls)
        assert issubclass(cls, DeepAgent)
        searched = {h.name for h in cls.hyperparameters if h.search is not None}
        assert {"learning_rate", "gamma", "hidden"} <= searched
    assert not any(is_deep(a) for a in ("qirl", "qirl-grover", "qlearning-egreedy"))


def _algo(name: str, model: Any, **params: Any) -> Any:
    from uavqirl.agents.deep.runs import budget, build_algo

    cls = get_algorithm(name)
    hyper = cls.resolve_hyperparameters(params)
    return build_algo(cls, model, hyper, budget(cls, model, hyper, 40, 20))  # type: ignore[arg-type]


def _replay(model: Any, obs: np.ndarray, actions: np.ndarray) -> dict[str, np.ndarray]:
    """Each env's steps replayed by the model's step rule: rewards, flags, next cells."""
    n_steps, n_envs = actions.shape
    n_cells = model.n_cells
    out = {k: np.zeros((n_steps, n_envs)) for k in ("reward", "terminated", "truncated", "cell")}
    for e in range(n_envs):
        cell = int(np.argmax(obs[0, e, :model.n_states])) % n_cells
        left = round(float(obs[0, e, -1]) * model.max_steps)
        for t in range(n_steps):
            res = model.step(cell, left, int(actions[t, e]))
            out["reward"][t, e] = res.reward
            out["terminated"][t, e] = res.terminated
            out["truncated"][t, e] = res.truncated
            out["cell"][t, e] = res.cell
            cell, left = res.cell, left - 1
            if res.terminated or res.truncated:
                cell, left = model.start, model.max_steps
    return out


@pytest.mark.slow
def test_ppo_bootstraps_a_truncated_step_from_the_critic_at_the_final_observation(
        tiny_model: Any) -> None:
    import jax.numpy as jnp

    from uavqirl.agents.deep.env import observe

    algo = _algo("ppo", tiny_model, num_envs=4, num_steps=32, num_minibatches=4)
    ts = algo.init_state(jax.random.PRNGKey(3))
    _, traj = jax.jit(algo.collect_trajectories)(ts)
    obs, actions = np.asarray(traj.obs), np.asarray(traj.action)
    seen = _replay(tiny_model, obs, actions)
    assert seen["truncated"].any()  # both cases are exercised
    assert seen["terminated"].any()
    assert np.array_equal(np.asarray(traj.done), (seen["truncated"] + seen["terminated"]) > 0)
    # the observation each step reached, before the auto-reset: rebuilt from the replay
    params = algo.env_params
    expected = seen["reward"] / tiny_model.reward_scale
    trunc = np.argwhere(seen["truncated"] > 0)
    for t, e in trunc:
        state = jax.tree.map(lambda x: x, jax.jit(lambda: algo.env.reset(
            jax.random.PRNGKey(0), params)[1])())
        cell = int(seen["cell"][t, e])
        state = state.replace(cell=jnp.int32(cell), steps_left=jnp.int32(0),
                              state=jnp.int32(cell))
        final = observe(params, state)
        value = float(algo.critic.apply(ts.critic_ts.params, final[None])[0])
        expected[t, e] += float(algo.gamma) * value
    np.testing.assert_allclose(np.asarray(traj.reward), expected, rtol=2e-6, atol=2e-6)


def test_dqn_stores_the_final_observation_and_masks_only_terminal_steps(tiny_model: Any) -> None:
    algo = _algo("dqn", tiny_model, num_envs=4)
    ts = algo.init_state(jax.random.PRNGKey(5))
    collect = jax.jit(lambda ts: algo.collect_transitions(ts, 1.0, uniform=True))
    truncated = terminated = 0
    for _ in range(80):
        before = ts
        ts, batch = collect(ts)
        seen = _replay(tiny_model, np.asarray(before.last_obs)[None],
                       np.asarray(batch.action)[None])
        assert np.array_equal(np.asarray(batch.done), seen["terminated"][0] > 0)
        np.testing.assert_allclose(np.asarray(batch.reward),
                                   seen["reward"][0] / tiny_model.reward_scale, rtol=2e-6)
        ended = (seen["terminated"][0] + seen["truncated"][0]) > 0
        # where an episode ended, the buffer keeps the reached observation, not the reset one
        reached = np.argmax(np.asarray(batch.next_obs)[:, :tiny_model.n_states], axis=1)
        assert np.array_equal(reached, seen["cell"][0])
        if ended.any():
            assert not np.array_equal(np.asarray(batch.next_obs)[ended],
                                      np.asarray(ts.last_obs)[ended])
        truncated += int(seen["truncated"][0].sum())
        terminated += int(seen["terminated"][0].sum())
    assert truncated
    assert terminated


@pytest.fixture(scope="module")
def ppo_runs() -> list[Any]:
    from uavqirl.agents.training import train_many

    return train_many(Scenario.from_toml(TINY_TOML), "ppo", 60, [0, 1, 0], formulation="paper",
                      checkpoint_every=20, params={"num_envs": 4, "num_steps": 25})


@pytest.mark.slow
def test_seeds_trained_together_give_their_runs(ppo_runs: list[Any], tiny_model: Any) -> None:
    from uavqirl.agents.training import quality

    (a, cells_a), (b, _), (a2, cells_a2) = ppo_runs
    # 4 envs x 25 steps = 100 env steps an iteration: 20 episodes of 10 steps are 2 of them
    assert [c["episode"] for c in a.checkpoints] == [20, 40, 60]
    assert a.steps_total >= 60 * tiny_model.max_steps
    assert a.episode_lengths.sum() <= a.steps_total
    assert len(a.episode_returns) == len(a.episode_lengths) == len(a.episode_reached) > 0
    # the same seed twice gives the same run; another seed another one
    np.testing.assert_array_equal(a.episode_returns, a2.episode_returns)
    np.testing.assert_array_equal(cells_a, cells_a2)
    assert not np.array_equal(a.episode_returns[:50], b.episode_returns[:50])
    for c in a.checkpoints:
        assert 0.0 <= c["quality"] <= 1.0
    # the final checkpoint is the greedy flight the result reports, replayed in float64
    from uavqirl.model.uav.mdp import evaluate_trajectory

    pairs = [tuple(map(int, np.divmod(c, tiny_model.scenario.cells[1]))) for c in cells_a]
    ev = evaluate_trajectory(tiny_model, pairs)
    assert ev.total_return == a.greedy["return"] == a.checkpoints[-1]["greedy_return"]
    assert quality(tiny_model, ev) == a.checkpoints[-1]["quality"]


@pytest.mark.slow
def test_a_saved_deep_policy_flies_the_same_flight(ppo_runs: list[Any], tmp_path: Any) -> None:
    from uavqirl.agents.training import evaluate, load_policy, save_policy

    result, cells = ppo_runs[0]
    path = save_policy(result.agent, tmp_path / "ppo.npz")
    agent = load_policy(path)
    assert type(agent).name == "ppo"
    assert agent.params == result.agent.params
    for k, v in result.agent.tables.items():
        np.testing.assert_array_equal(agent.tables[k], v)
    ev = evaluate(agent)
    assert ev.greedy["return"] == result.greedy["return"]
    n2 = agent.model.scenario.cells[1]
    assert ev.greedy["trajectory"] == [list(divmod(int(c), n2)) for c in cells]


def test_deep_runs_of_one_setting_make_one_task() -> None:
    from uavqirl.experiments.runs import RunSpec, resolve_params
    from uavqirl.experiments.sweeps.backends import make_batches

    sc = Scenario.from_toml(TINY_TOML)
    specs = [RunSpec(a, sc, f, s, 30, resolve_params(a, None))
             for a in ("ppo", "qirl") for f in ("paper", "arrive") for s in range(5)]
    batches = make_batches(specs, workers=2)
    deep = [b for b in batches if is_deep(b[0].algorithm)]
    assert len(deep) == 2
    assert all(len(b) == 5 for b in deep)
    assert all(len({(s.algorithm, s.formulation) for s in b}) == 1 for b in deep)
    assert sorted(s.run_id for b in batches for s in b) == sorted(s.run_id for s in specs)


def _cli(*args: str, env_code: str = "") -> subprocess.CompletedProcess[str]:
    code = (f"{env_code}\nimport sys\nfrom uavqirl.cli.app import main\n"
            f"sys.exit(main({list(args)!r}))")
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300)


def test_train_says_in_one_line_what_to_install_without_the_extra() -> None:
    done = _cli("train", "paper-env1", "--algorithm", "dqn", "--episodes", "1",
                env_code="import sys; sys.modules['jax'] = None")
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert "pip install 'uavqirl[deep]'" in lines[0]


def test_a_team_scenario_is_refused_in_one_line() -> None:
    done = _cli("train", "team-paper-env1", "--algorithm", "ppo", "--episodes", "1")
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert "ppo" in lines[0]


@pytest.mark.slow
def test_no_episodes_train_nothing_and_fly_the_untrained_networks() -> None:
    from uavqirl.agents.training import evaluate, train_many

    runs = train_many(Scenario.from_toml(TINY_TOML), "dqn", 0, [0, 1], formulation="paper")
    for result, cells in runs:
        assert result.steps_total == 0
        assert result.checkpoints == []
        assert len(result.episode_returns) == 0
        assert evaluate(result.agent).greedy["return"] == result.greedy["return"]
        assert len(cells) == len(result.greedy["trajectory"])
    # the untrained networks are each seed's own (the key training would start from)
    a, b = runs[0][0].agent.tables, runs[1][0].agent.tables
    assert any(not np.array_equal(a[k], b[k]) for k in a)
