"""The JAX environment (`uavqirl.deep`): equal to the model, its observations, its auto-reset.

The float64 equality on every preset runs in a process of its own (``tests/deep_equality.py``:
``jax_enable_x64`` is process-wide); the rest runs here in JAX's default float32, on the tiny
3 x 3 scenario (10 steps an episode).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("jax")
pytest.importorskip("gymnax")
pytest.importorskip("flax")
pytest.importorskip("rejax")

import jax
import jax.numpy as jnp

from tests.shared import TINY_TOML
from uavqirl import Scenario
from uavqirl.agents.deep import requirements
from uavqirl.deep import (
    OBSERVATIONS,
    VIEW_CHANNELS,
    UAVEnv,
    greedy_rollout,
    make_env,
    observation_size,
    view_scalars,
    view_shape,
)
from uavqirl.model.scenarios.preset_files import preset_names
from uavqirl.model.uav.env import UAVUplinkEnv
from uavqirl.model.uav.mdp import greedy_rollout as model_rollout

ROOT = Path(__file__).resolve().parents[1]
INFO_KEYS = {"cell", "state", "steps_left", "terminated", "truncated", "arrived", "bumped",
             "final_obs", "discount"}


def _child_env(**extra: str) -> dict[str, str]:
    path = os.pathsep.join(filter(None, [str(ROOT / "src"), str(ROOT),
                                         os.environ.get("PYTHONPATH")]))
    return dict(os.environ, PYTHONPATH=path, **extra)


@pytest.fixture(scope="module")
def tiny_scenario() -> Scenario:
    return Scenario.from_toml(TINY_TOML)


# float64: every preset, both formulations ------------------------------------------------------
@pytest.mark.slow
def test_the_jax_environment_equals_the_model_on_every_preset_in_float64() -> None:
    presets = [name for name in preset_names()
               if Scenario.load(name).n_uavs == 1
               and Scenario.load(name).fading_rewards == "expected"]
    proc = subprocess.run([sys.executable, str(ROOT / "tests" / "deep_equality.py")],
                          env=_child_env(JAX_ENABLE_X64="1"), capture_output=True, text=True,
                          cwd=ROOT, timeout=600, check=False)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    last = proc.stdout.strip().splitlines()[-1]
    assert last.startswith(f"deep equality: OK, {len(presets)} presets, "
                           f"{2 * len(presets)} preset-formulations,"), last
    assert "largest relative reward difference 0," in last
    for name in presets:
        assert f"\n{name} arrive: " in "\n" + proc.stdout


# float32: shapes, spaces, auto-reset ---------------------------------------------------------
@pytest.mark.parametrize("formulation", ["paper", "arrive"])
@pytest.mark.parametrize("observation", OBSERVATIONS)
def test_reset_and_step_shapes_dtypes_and_spaces(tiny_scenario: Scenario, formulation: str,
                                                 observation: str) -> None:
    env, params = make_env(tiny_scenario, formulation, observation)
    n = tiny_scenario.n_cells
    size = (2 * n if formulation == "arrive" else n) + 1 if observation == "onehot" else \
        len(VIEW_CHANNELS) * n + len(view_scalars(params))
    assert observation_size(params) == size
    obs, state = env.reset(jax.random.key(0), params)
    assert obs.shape == (size,)
    assert obs.dtype == jnp.float32
    assert env.observation_space(params).shape == (size,)
    assert bool(env.observation_space(params).contains(obs))
    assert env.action_space(params).n == env.num_actions == 4
    assert params.max_steps_in_episode == tiny_scenario.max_steps == 10
    obs2, state2, reward, done, info = env.step(jax.random.key(1), state, 3, params)
    assert obs2.shape == (size,)
    assert obs2.dtype == jnp.float32
    assert reward.shape == ()
    assert reward.dtype == jnp.float32
    assert done.dtype == jnp.bool_
    assert set(info) == INFO_KEYS
    assert info["cell"].tolist() == [1, 2]
    assert int(state2.cell) == 5
    assert bool(env.observation_space(params).contains(obs2))
    if observation == "view":
        channels = np.asarray(obs2[:np.prod(view_shape(params))]).reshape(view_shape(params))
        assert channels[3, 1, 2] == channels[3].sum() == 1.0  # the UAV
        assert channels[2, 2, 0] == channels[2].sum() == 1.0  # the destination
        assert channels[0].max() == 1.0  # rates / reward_scale
        assert channels[1].sum() == 0.0  # no map: nothing blocked
        assert float(obs2[-len(view_scalars(params))]) == pytest.approx(0.9)
    else:
        assert int(np.argmax(obs2[:-1])) == int(state2.state)
        assert float(obs2[-1]) == \
            pytest.approx(0.9)


def test_auto_reset_keeps_the_final_observation_and_the_episode_figures(
        tiny_scenario: Scenario) -> None:
    env, params = make_env(tiny_scenario, "paper", "onehot")
    assert isinstance(env, UAVEnv)
    reset_obs, state = env.reset(jax.random.key(0), params)
    actions = np.random.default_rng(3).integers(0, 4, size=60)
    actions[:4] = [3, 3, 1, 1]  # the first episode arrives in four steps
    episode, ended = np.float32(0.0), []
    for t, a in enumerate(actions):
        before = state
        obs, state, reward, done, info = env.step(jax.random.key(t), state, int(a), params)
        direct = env.step_env(jax.random.key(t), before, int(a), params)
        np.testing.assert_array_equal(info["final_obs"], direct[0])
        episode = np.float32(episode + np.float32(reward))
        if bool(done):
            ended.append((float(episode), int(before.time) + 1, bool(info["arrived"])))
            episode = np.float32(0.0)
            np.testing.assert_array_equal(obs, reset_obs)
            assert not np.array_equal(info["final_obs"], reset_obs)
            assert int(state.time) == 0
            assert int(state.cell) == int(params.start)
            assert float(state.episode_return) == 0.0
            assert float(state.last_episode_return) == pytest.approx(ended[-1][0], rel=1e-6)
            assert int(state.last_episode_length) == ended[-1][1]
            assert bool(state.last_reached) == ended[-1][2]
            assert bool(state.last_terminated) == bool(info["terminated"])
            assert bool(env.is_terminal(direct[1], params))
        else:
            np.testing.assert_array_equal(obs, info["final_obs"])
            assert float(state.episode_return) == pytest.approx(float(episode), rel=1e-6)
            assert not bool(env.is_terminal(state, params))
        assert int(state.episodes) == len(ended)
    assert ended[0][1:] == (4, True)
    assert len(ended) >= 4
    assert any(not reached for _, _, reached in ended)  # a truncation too


@pytest.mark.parametrize("formulation", ["paper", "arrive"])
def test_the_jax_environment_follows_the_gymnasium_environment_in_float32(
        tiny_scenario: Scenario, formulation: str) -> None:
    env, params = make_env(tiny_scenario, formulation, "onehot")
    gym_env = UAVUplinkEnv(tiny_scenario, formulation)
    actions = np.random.default_rng(5).integers(0, 4, size=(1, 80))
    step = jax.jit(jax.vmap(env.step, in_axes=(None, 0, 0, None)))

    def run(state: Any, a: jax.Array) -> Any:
        _, state, reward, done, info = step(jax.random.key(0), state, a, params)
        return state, (reward, done, info["state"], info["cell"], info["truncated"])

    _, state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(jax.random.key(0), 1),
                                                      params)
    _, (rewards, dones, states, cells, truncs) = jax.lax.scan(run, state,
                                                              jnp.asarray(actions.T))
    gym_env.reset(seed=0)
    for t, a in enumerate(actions[0].tolist()):
        s, r, term, trunc, info = gym_env.step(a)
        assert int(states[t, 0]) == s
        assert cells[t, 0].tolist() == info["cell"]
        assert float(rewards[t, 0]) == pytest.approx(r, rel=1e-6, abs=0)
        assert bool(dones[t, 0]) == (term or trunc)
        assert bool(truncs[t, 0]) == trunc
        if term or trunc:
            gym_env.reset()


@pytest.mark.parametrize("formulation", ["paper", "arrive"])
def test_the_greedy_rollout_is_the_models(tiny_scenario: Scenario, formulation: str) -> None:
    env, params = make_env(tiny_scenario, formulation, "onehot")
    for seed in range(3):
        table = np.random.default_rng(seed).random((params.n_states, 4))
        q = jnp.asarray(table, dtype=jnp.float32)
        got = jax.jit(greedy_rollout, static_argnums=1)(
            params, lambda obs, q=q: jnp.argmax(q[jnp.argmax(obs[:-1])]))
        want = model_rollout(env.model, table.astype(np.float32))
        assert float(got.total_return) == pytest.approx(want.total_return, rel=1e-6)
        assert int(got.steps) == want.steps
        assert bool(got.arrived) == want.reached_destination
        assert int(got.rebounds) == want.rebounds
        cells = [tiny_scenario.unflat(int(c)) for c in got.cells if c >= 0]
        assert cells == want.trajectory


# bad input and the extra ------------------------------------------------------------------------
def _one_line_error(fn: Any, *words: str) -> None:
    with pytest.raises(ValueError, match=re.escape(words[0])) as exc:
        fn()
    message = str(exc.value)
    assert "\n" not in message
    for word in words:
        assert word in message, message


def test_an_unknown_observation_is_refused_in_one_line() -> None:
    _one_line_error(lambda: make_env("paper-env1", observation="pixels"), "'pixels'",
                    "'onehot'", "'view'")


def test_a_team_scenario_is_refused_in_one_line() -> None:
    _one_line_error(lambda: make_env("team-paper-env1"), "team-paper-env1", "2 UAVs",
                    "uavqirl.multi.parallel_env")


def test_sampled_fading_rewards_are_refused_in_one_line() -> None:
    _one_line_error(lambda: make_env("uma-av-env1-sampled"), "uma-av-env1-sampled",
                    "expected rewards only")


def test_an_unknown_formulation_is_refused(tiny_scenario: Scenario) -> None:
    _one_line_error(lambda: make_env(tiny_scenario, "loiter"), "'loiter'")


def test_a_missing_package_of_the_extra_is_named(monkeypatch: pytest.MonkeyPatch) -> None:
    for name in requirements.DEEP_MODULES:
        with monkeypatch.context() as m:
            m.setitem(sys.modules, name, None)
            with pytest.raises(requirements.DeepUnavailableError) as exc:
                requirements.require_deep()
        assert str(exc.value) == ("the deep learners need the optional extra: pip install "
                                  f"'uavqirl[deep]' (missing: {name})")
        assert isinstance(exc.value, ImportError)


def test_importing_uavqirl_deep_without_the_extra_fails_in_one_line() -> None:
    code = ("import sys; sys.modules['jax'] = None\n"
            "import uavqirl.agents.deep, uavqirl.agents.deep.requirements  # light: no JAX\n"
            "import uavqirl.deep\n")
    proc = subprocess.run([sys.executable, "-c", code], env=_child_env(), capture_output=True,
                          text=True, cwd=ROOT, timeout=120, check=False)
    assert proc.returncode == 1
    assert proc.stderr.strip().splitlines()[-1] == (
        "uavqirl.agents.deep.requirements.DeepUnavailableError: the deep learners need the "
        "optional extra: pip install 'uavqirl[deep]' (missing: jax)")


def test_the_cache_folder_follows_its_environment_variable(
        monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv(requirements.CACHE_ENV, str(tmp_path))
    assert requirements.cache_dir() == tmp_path
    monkeypatch.setenv(requirements.CACHE_ENV, "")
    assert requirements.cache_dir() is None
    monkeypatch.delenv(requirements.CACHE_ENV)
    assert requirements.cache_dir() == Path("~/.cache/uavqirl/jax").expanduser()


@pytest.mark.slow
def test_importing_uavqirl_deep_sets_the_persistent_cache(tmp_path: Path) -> None:
    code = ("import uavqirl.deep, jax\n"
            "print(jax.config.jax_compilation_cache_dir)\n"
            "print(jax.config.jax_persistent_cache_min_compile_time_secs)\n")
    env = _child_env(UAVQIRL_JAX_CACHE=str(tmp_path / "jax"))
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    env.pop("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", None)
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                          cwd=ROOT, timeout=120, check=True)
    assert proc.stdout.split() == [str(tmp_path / "jax"), str(requirements.MIN_COMPILE_S)]
