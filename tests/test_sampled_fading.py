"""Sampled-fading rewards (``channel.fading_rewards = "sampled"``).

Checked against things computed apart: the draws of a plain loop over NumPy's generator written
here (the stream ``SeedSequence(seed).spawn(1)[0]``, the draw order, the formulas of the gains
and of the mean SNRs from the path-loss formulas), the compiled and the Python forms of the one
draw function against each other, the environment replaying a learner's actions, Monte Carlo
means against the quadrature of the expected field, and resumed training against one run.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numba
import numpy as np
import pytest

from tests.shared import ALGORITHMS
from uavqirl.agents import get_algorithm
from uavqirl.agents.base import Agent
from uavqirl.agents.generators import run_generator
from uavqirl.agents.training import save_policy, train
from uavqirl.cli.app import main
from uavqirl.model.scenarios.scenario import Scenario, ScenarioError
from uavqirl.model.uav.env import UAVUplinkEnv
from uavqirl.model.uav.mdp import Model, build_model, evaluate_trajectory
from uavqirl.model.world.fading import (
    fading_draws,
    fading_generator,
    fading_generator_of,
    sampled_sum_rate,
)

SIGMA2_W = 10 ** ((-174.0 + 9.0 - 30.0) / 10) * 2e6  # thermal noise + 9 dB NF over 2 MHz
USERS_M = [(30, 50), (70, 150), (110, 90), (170, 130), (150, 30)]
H_M = 100.0
K_LIN = 10.0  # uma-av-env1: Rician K = 10 dB

_compiled_sum_rate = numba.njit(sampled_sum_rate)


def uma_av_mean_snr(cell: int) -> list[float]:
    """The mean SNR of each user of uma-av-env1 over flat ``cell`` (LoS: P_LoS = 1 there)."""
    ix, iy = divmod(cell, 10)
    cx, cy = 20 * ix + 10, 20 * iy + 10
    out = []
    for ux, uy in USERS_M:
        d3 = math.sqrt((cx - ux) ** 2 + (cy - uy) ** 2 + H_M ** 2)
        loss = 28.0 + 22 * math.log10(d3) + 20 * math.log10(2.0)
        out.append(0.1 * 10 ** (-loss / 10) / SIGMA2_W)
    return out


def plain_uma_av_draws(seed: int, cells: list[int]) -> list[float]:
    """The instantaneous sum rates of uma-av-env1-sampled over ``cells``, one step each.

    Written from the documented rule alone: the stream ``SeedSequence(seed).spawn(1)[0]``;
    per step each user in index order draws u (LoS state; LoS-certain here), then z1, z2.
    """
    rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0])
    mu, s = math.sqrt(K_LIN / (K_LIN + 1)), math.sqrt(1 / (2 * (K_LIN + 1)))
    rates = []
    for cell in cells:
        total = 0.0
        for snr in uma_av_mean_snr(cell):
            u = rng.random()
            assert u < 1.0  # P_LoS = 1: always LoS
            z1, z2 = rng.standard_normal(), rng.standard_normal()
            g = (mu + s * z1) ** 2 + (s * z2) ** 2
            total += 2e6 * math.log2(1 + snr * g)
        rates.append(total)
    return rates


def first_episode(agent: Agent) -> tuple[np.ndarray, np.ndarray, int, float]:
    """A learner's first episode, traced: (trace rows, rewards seen, steps, return)."""
    stats, trace = agent.learn_traced()
    return trace.steps, trace.rewards, int(stats.lengths[0]), float(stats.returns[0])


def variant(base: str, **channel: Any) -> Scenario:
    data = Scenario.load(base).to_dict()
    data["channel"].update(channel)
    return Scenario.from_dict(data)


# ---------------------------------------------------------------------------------------------
# The draws
# ---------------------------------------------------------------------------------------------
def test_the_stream_is_the_seed_sequences_first_child() -> None:
    a = fading_generator(7).random(5)
    b = np.random.default_rng(np.random.SeedSequence(7).spawn(1)[0]).random(5)
    assert np.array_equal(a, b)
    c = fading_generator_of(np.random.default_rng(7)).random(5)
    assert np.array_equal(a, c)
    assert not np.array_equal(a, np.random.default_rng(7).random(5))  # not the actions' stream


def test_draws_match_a_plain_loop_from_the_formulas() -> None:
    sc = Scenario.load("uma-av-env1-sampled")
    model = build_model(sc)
    cells = [0, 9, 44, 54, 99, 17, 54]
    rng = fading_generator(3)
    drawn = [sampled_sum_rate(model.fading, c, rng) for c in cells]
    assert drawn == pytest.approx(plain_uma_av_draws(3, cells), rel=1e-12)


@pytest.mark.parametrize(("fading", "two_states"), [("rayleigh", False), ("rayleigh", True),
                                                    ("rician", False), ("rician", True),
                                                    ("none", True)])
def test_compiled_and_python_draws_are_the_same_bits(fading: str, two_states: bool) -> None:
    gen = np.random.default_rng(1)
    snr = gen.random((6, 3)) * 100
    p = gen.random((6, 3))
    f = fading_draws(snr, snr / 30 if two_states else None, p if two_states else None,
                     np.array([1e6, 2e6, 3e6]), fading, 6.0 if fading == "rician" else None)
    a, b = np.random.default_rng(5), np.random.default_rng(5)
    python = [sampled_sum_rate(f, c % 6, a) for c in range(3000)]
    compiled = [_compiled_sum_rate(f, c % 6, b) for c in range(3000)]
    assert python == compiled
    assert a.bit_generator.state == b.bit_generator.state  # the same number of draws


@pytest.mark.slow
@pytest.mark.parametrize("name", ["urban-env1-rayleigh-sampled", "uma-av-env1-sampled"])
@pytest.mark.parametrize("cell", [0, 44, 91])
def test_a_steps_expected_reward_is_the_expected_fields_rate(name: str, cell: int) -> None:
    model = build_model(Scenario.load(name))
    rng = fading_generator(11)
    n = 200_000
    draws = np.array([sampled_sum_rate(model.fading, cell, rng) for _ in range(n)])
    mean, se = draws.mean(), draws.std(ddof=1) / math.sqrt(n)
    expected = float(model.reward_field[cell])
    assert abs(mean - expected) < 4 * se, (mean, expected, se)
    assert draws.std() > 0.001 * expected  # the draws do vary


def test_two_los_states_draw_nlos_with_its_probability() -> None:
    sc = Scenario.load("urban-env1-rayleigh-sampled")
    f = build_model(sc).fading
    assert f.two_states
    assert f.kind == 1
    p = f.p_los[0]
    assert np.all((p > 0) & (p < 1))  # corner cell: both states possible
    # the LoS and NLoS mean SNRs differ by eta_NLoS - eta_LoS = 19 dB
    assert np.allclose(10 * np.log10(f.snr_los[0] / f.snr_nlos[0]), 19.0, atol=1e-9)


# ---------------------------------------------------------------------------------------------
# The environment and the learners draw the same fading
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("algorithm", ALGORITHMS)
@pytest.mark.parametrize("formulation", ["paper", "arrive"])
@pytest.mark.parametrize("name", ["urban-env1-rayleigh-sampled", "uma-av-env1-sampled"])
def test_the_env_replays_a_learners_rewards_exactly(algorithm: str, formulation: str,
                                                    name: str) -> None:
    sc = Scenario.load(name)
    model = build_model(sc, formulation)
    agent = get_algorithm(algorithm)(model, None, run_generator(4),
                                     fading_rng=fading_generator(4))
    trace, seen, steps, total = first_episode(agent)
    env = UAVUplinkEnv(sc, formulation)
    env.reset(seed=4)
    rewards = []
    for t in range(steps):
        state, reward, term, trunc, info = env.step(int(trace[t, 3]))
        assert (state, term, trunc) == (trace[t, 5], bool(trace[t, 6]), bool(trace[t, 7]))
        rewards.append(reward)
        if not info["bumped"] and not term:
            assert reward == info["rate_bps"]
    assert np.array_equal(np.array(rewards) / model.reward_scale, seen)  # bit for bit
    assert math.isclose(sum(rewards), total, rel_tol=1e-12)
    expected = [float(model.reward[trace[t, 0], trace[t, 3]]) for t in range(steps)]
    assert rewards != expected  # the rewards were drawn


def test_rebounds_arrivals_and_bonus_keep_their_rewards() -> None:
    sc = Scenario.load("uma-av-env1-sampled")
    env = UAVUplinkEnv(sc, "paper")
    env.reset(seed=0)
    _, reward, *_, info = env.step(0)  # forward from the top row: a rebound
    assert info["bumped"]
    assert reward == sc.boundary
    model = env.model
    env.reset(seed=0)
    # fly the fewest steps to the destination: right along the top, then down
    actions = [3] * 9 + [1] * 9
    for a in actions:
        _, reward, term, _, _ = env.step(a)
    assert term
    assert reward == model.bonus


def test_env_reset_with_a_seed_restarts_the_stream() -> None:
    env = UAVUplinkEnv(Scenario.load("uma-av-env1-sampled"))
    runs = []
    for _ in range(2):
        env.reset(seed=9)
        runs.append([env.step(a)[1] for a in (3, 1, 3, 1, 2)])
    env.reset()  # no seed: the stream goes on
    third = [env.step(a)[1] for a in (3, 1, 3, 1, 2)]
    assert runs[0] == runs[1]
    assert third != runs[0]


def test_expected_rewards_draw_nothing() -> None:
    model = build_model(Scenario.load("uma-av-env1"))
    assert not model.fading.sampled
    agent = get_algorithm("qirl")(model, None, run_generator(0), fading_rng=fading_generator(0))
    assert agent.fading_rng is None
    env = UAVUplinkEnv(Scenario.load("uma-av-env1"))
    env.reset(seed=0)
    assert env.fading_np_random is None
    assert env.step(3)[1] == float(model.reward[model.start, 3])


def test_the_model_keeps_the_expected_arrays() -> None:
    sampled = build_model(Scenario.load("uma-av-env1-sampled"), "arrive")
    expected = build_model(Scenario.load("uma-av-env1"), "arrive")
    for name in ("reward_field", "reward", "next_cell", "distance"):
        assert np.array_equal(getattr(sampled, name), getattr(expected, name))
    assert (sampled.bonus, sampled.reward_scale) == (expected.bonus, expected.reward_scale)


# ---------------------------------------------------------------------------------------------
# Training: checkpoints on the expected field, resumption continues the stream
# ---------------------------------------------------------------------------------------------
def _learn(model: Model, chunks: list[int], seed: int = 2) -> tuple[Agent, list[float]]:
    agent = get_algorithm("qlearning-egreedy")(model, None, run_generator(seed),
                                               fading_rng=fading_generator(seed))
    returns: list[float] = []
    for n in chunks:
        returns += list(agent.learn(n).returns)
    return agent, returns


def test_learning_in_chunks_and_from_a_state_dict_continue_the_stream() -> None:
    model = build_model(Scenario.load("urban-env1-rayleigh-sampled"), "arrive")
    whole, r_whole = _learn(model, [30])
    _, r_parts = _learn(model, [10, 20])
    assert r_whole == r_parts
    half, r_half = _learn(model, [10])
    state = half.state_dict()
    assert "fading_rng_state" in state
    resumed = Agent.from_state_dict(state, model)
    r_half += list(resumed.learn(20).returns)
    assert r_half == r_whole
    assert np.array_equal(resumed.greedy_table(), whole.greedy_table())
    del state["fading_rng_state"]
    with pytest.raises(ValueError, match="fading_rng_state"):
        Agent.from_state_dict(state, model)


def test_train_seeds_the_fading_stream_and_measures_on_the_expected_field() -> None:
    result = train("uma-av-env1-sampled", "qirl", episodes=60, seed=5, checkpoint_every=30)
    model = build_model(Scenario.load("uma-av-env1-sampled"))
    agent = get_algorithm("qirl")(model, None, run_generator(5), fading_rng=fading_generator(5))
    returns = agent.learn(60).returns
    assert list(result.episode_returns) == list(returns)
    expected = train("uma-av-env1", "qirl", episodes=60, seed=5, checkpoint_every=30)
    assert list(result.episode_returns) != list(expected.episode_returns)
    # the greedy checkpoint's return is the expected field's: re-fly its trajectory on it
    last = result.checkpoints[-1]
    flown = evaluate_trajectory(build_model(Scenario.load("uma-av-env1")),
                                [tuple(c) for c in result.greedy["trajectory"]])
    assert math.isclose(flown.total_return, last["greedy_return"], rel_tol=1e-12)


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_a_policy_file_resumes_the_stream_as_one_run(algorithm: str, tmp_path: Any) -> None:
    """150 episodes saved to a file, then 50 resumed from it, equal one run of 200 bitwise."""
    first = train("uma-av-env1-sampled", algorithm, episodes=150, seed=4)
    path = save_policy(first.agent, tmp_path / "p.npz")
    second = train(None, None, 50, resume=path)
    whole = train("uma-av-env1-sampled", algorithm, episodes=200, seed=4)
    for k in whole.agent.tables:
        assert np.array_equal(second.agent.tables[k], whole.agent.tables[k]), k
    for agent in (second.agent, whole.agent):
        assert agent.fading_rng is not None
    assert second.agent.rng.bit_generator.state == whole.agent.rng.bit_generator.state
    assert (second.agent.fading_rng.bit_generator.state  # type: ignore[union-attr]
            == whole.agent.fading_rng.bit_generator.state)  # type: ignore[union-attr]
    for field in ("episode_returns", "episode_lengths", "episode_reached"):
        assert np.array_equal(getattr(second, field), getattr(whole, field)[150:]), field
    assert second.checkpoints == whole.checkpoints[3:]
    assert second.episodes_done == 200


def test_the_cli_saves_evaluates_and_resumes_a_sampled_policy(
        tmp_path: Any, capsys: pytest.CaptureFixture[str]) -> None:
    half, whole = tmp_path / "half.npz", tmp_path / "whole.npz"
    common = ["--algorithm", "qirl", "--seed", "1", "--json"]
    assert main(["train", "uma-av-env1-sampled", *common, "--episodes", "30",
                 "--save", str(half)]) == 0
    assert main(["train", "uma-av-env1-sampled", *common, "--episodes", "50",
                 "--save", str(whole)]) == 0
    capsys.readouterr()
    assert main(["evaluate", str(whole), "--episodes", "5", "--json"]) == 0
    evaluated = json.loads(capsys.readouterr().out)
    assert evaluated["greedy"] == train("uma-av-env1-sampled", "qirl", 50, seed=1).greedy
    assert main(["train", "--resume", str(half), "--episodes", "20", "--json"]) == 0
    resumed = json.loads(capsys.readouterr().out)
    once = train("uma-av-env1-sampled", "qirl", 50, seed=1)
    assert resumed["episode_returns"] == [float(v) for v in once.episode_returns[30:]]


# ---------------------------------------------------------------------------------------------
# Validation
# ---------------------------------------------------------------------------------------------
def test_sampling_nothing_is_refused_naming_the_key() -> None:
    with pytest.raises(ScenarioError, match=r'channel\.fading_rewards = "sampled": nothing to '
                       r'sample') as err:
        variant("urban-env1", fading_rewards="sampled")
    assert "\n" not in str(err.value)
    with pytest.raises(ScenarioError, match="nothing to sample"):
        variant("paper-env1", fading_rewards="sampled")
    # the LoS state alone is something to sample
    s = variant("urban-env1", fading_rewards="sampled", los="expected-rate")
    assert build_model(s).fading.sampled


def test_the_cli_refuses_it_in_one_line(tmp_path: Any, capsys: pytest.CaptureFixture[str]
                                        ) -> None:
    text = Scenario.load("urban-env1").to_toml().replace(
        '[channel]\n', '[channel]\nfading_rewards = "sampled"\n')
    path = tmp_path / "bad.toml"
    path.write_text(text, encoding="utf-8")
    assert main(["scenario", "validate", str(path)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1
    assert "bad.toml" in err
    assert "channel.fading_rewards" in err
    assert "Traceback" not in err
