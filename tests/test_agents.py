"""The learners (uavqirl.agents): registry, contract, kernels against the model, the oracle.

References are independent of the kernels: `uavqirl.model.uav.mdp.Model.step` and the Gymnasium
environment for the dynamics, the plain-Python Algorithm 1 of tests/oracle_qirl.py, a plain
Python Q-learning written here, explicit Grover matrices (`uavqirl.agents.quantum.grover_operator`),
and closed forms.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import gymnasium as gym
import numba
import numpy as np
import pytest
from numpy.typing import NDArray

from tests.oracle_qirl import run_qirl
from tests.shared import FORMULATIONS
from uavqirl.agents import (
    ALGORITHMS,
    TRACE_COLUMNS,
    Agent,
    EpisodeStats,
    Hyperparameter,
    HyperparameterError,
    QiRL,
    QiRLGrover,
    QLearningBoltzmann,
    QLearningEpsilonGreedy,
    get_algorithm,
    is_deep,
    quantum,
    register_algorithm,
)
from uavqirl.agents.kernels import (
    collapse,
    exp_nonpositive,
    greedy_action,
    inverse_cdf,
    kernel_model,
    learning_rate,
    schedule_value,
)
from uavqirl.agents.qirl import grover_reinforce, qirl_reinforce, qirl_signal
from uavqirl.agents.qlearning import QTables, boltzmann_select
from uavqirl.model.scenarios.scenario import Scenario
from uavqirl.model.uav.env import ENV_ID
from uavqirl.model.uav.mdp import Model, build_model, greedy_rollout, step_rule

BUILTIN = ("qirl", "qirl-grover", "qlearning-egreedy", "qlearning-boltzmann")
TINY = 1e-300  # below this, probabilities are in or next to the subnormal range (see the oracle)


def rng(seed: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(seed))


def variant(name: str = "paper-env1", **changes: Any) -> Scenario:
    """A preset with some keys changed (dotted: ``rewards.boundary``)."""
    data = Scenario.load(name).to_dict()
    for dotted, value in changes.items():
        table, key = dotted.split("__")
        data[table][key] = value
    return Scenario.from_dict(data, source=f"<variant of {name}>")


def tiny_scenario(boundary: float = 0.0, max_flight_s: float = 60.0) -> Scenario:
    """3 x 3 cells of 20 m, two users, start and destination in opposite corners."""
    data = Scenario.load("paper-env1").to_dict()
    data["name"] = "tiny"
    data["area"] = {"x_m": [0.0, 60.0], "y_m": [0.0, 60.0], "cells": [3, 3]}
    data["uav"].update(max_flight_s=max_flight_s, start_m=[10.0, 50.0],
                       destination_m=[50.0, 10.0])
    data["rewards"]["boundary"] = boundary
    data["users"] = data["users"][:2]
    data["users"][0]["position_m"] = [30.0, 30.0]
    data["users"][1]["position_m"] = [10.0, 10.0]
    return Scenario.from_dict(data, source="<tiny>")


@pytest.fixture(scope="module")
def env1() -> Scenario:
    return Scenario.load("paper-env1")


@pytest.fixture(scope="module", params=FORMULATIONS)
def model(request: pytest.FixtureRequest, env1: Scenario) -> Model:
    return build_model(env1, request.param)


def tables_equal(a: Agent, b: Agent) -> bool:
    return set(a.tables) == set(b.tables) and all(
        np.array_equal(a.tables[k], b.tables[k]) for k in a.tables)


def stats_equal(a: EpisodeStats, b: EpisodeStats) -> bool:
    return (np.array_equal(a.returns, b.returns) and np.array_equal(a.lengths, b.lengths)
            and np.array_equal(a.reached, b.reached))


# ---------------------------------------------------------------------------------------------
# The contract every registered algorithm meets (rlberry's check_agent, our terms)
# ---------------------------------------------------------------------------------------------
def check_agent_contract(cls: type[Agent], model: Model, tmp_path: Any,
                         episodes: tuple[int, int] = (12, 18)) -> None:
    """Reproducible, repeated learn() calls continue, state/save round trips, validation."""
    from uavqirl.agents.training import load_policy, save_policy

    a, b = episodes
    one = cls(model, None, rng(7))
    two = cls(model, None, rng(7))
    s_one = one.learn(a + b)
    s_two = EpisodeStats.concatenate([two.learn(a), two.learn(0), two.learn(b)])
    assert stats_equal(s_one, s_two)
    assert tables_equal(one, two)
    assert one.rng.bit_generator.state == two.rng.bit_generator.state
    assert one.episodes_done == two.episodes_done == a + b
    assert len(s_one) == a + b
    assert s_one.steps == int(s_one.lengths.sum())
    assert np.all((s_one.lengths >= 1) & (s_one.lengths <= model.max_steps))

    # state_dict round trip and a policy file: same greedy actions, and learning continues
    again = Agent.from_state_dict(one.state_dict())
    assert type(again) is cls
    assert tables_equal(again, one)
    path = save_policy(one, tmp_path / f"{cls.name}.npz")
    loaded = load_policy(path)
    assert type(loaded) is cls
    assert tables_equal(loaded, one)
    assert np.array_equal(loaded.greedy_actions(), one.greedy_actions())
    assert loaded.params == one.params
    assert loaded.episodes_done == one.episodes_done
    cont = [x.learn(5) for x in (one, again, loaded)]
    assert stats_equal(cont[0], cont[1])
    assert stats_equal(cont[0], cont[2])
    assert tables_equal(one, again)
    assert tables_equal(one, loaded)

    # policies
    table = one.greedy_table()
    assert table.shape == (model.n_states, 4)
    assert np.array_equal(one.greedy_actions(), np.argmax(table, axis=1))
    probs = one.behaviour_probabilities()
    assert probs.shape == (model.n_states, 4)
    assert np.all(probs >= 0)
    np.testing.assert_allclose(probs.sum(axis=1), 1.0, rtol=0, atol=1e-12)

    # the greedy rollout follows the table's argmax, and arrives iff it ends at the destination
    ev = greedy_rollout(model, table)
    cell, left, state = model.start, model.max_steps, model.initial_state()
    cells = [cell]
    while True:
        step = model.step(cell, left, int(np.argmax(table[state])))
        cell, left, state = step.cell, left - 1, step.state
        cells.append(cell)
        if step.terminated or step.truncated:
            break
    unflat = model.scenario.unflat
    assert ev.trajectory == [unflat(c) for c in cells]
    assert ev.reached_destination == (cells[-1] == model.destination)

    # validation: unknown names, values out of range, of the wrong kind
    with pytest.raises(HyperparameterError, match="no_such_parameter") as unknown:
        cls(model, {"no_such_parameter": 1}, rng(0))
    assert "did you mean" not in str(unknown.value)  # nothing close: the valid names only
    typo = cls.hyperparameters[0].name + "x"
    with pytest.raises(HyperparameterError) as close:
        cls(model, {typo: 1}, rng(0))
    assert str(close.value) == (
        f"{cls.name}: unknown hyperparameter {typo!r} (did you mean "
        f"{cls.hyperparameters[0].name!r}? valid: "
        + ", ".join(h.name for h in cls.hyperparameters) + ")")
    for spec in cls.hyperparameters:
        for value in bad_values(spec):
            with pytest.raises(HyperparameterError) as err:
                cls(model, {spec.name: value}, rng(0))
            message = str(err.value)
            assert spec.name in message, message
            assert "\n" not in message, message
        assert cls.resolve_hyperparameters({spec.name: spec.default})[spec.name] == spec.default


def bad_values(spec: Hyperparameter) -> list[Any]:
    """Values the spec must refuse."""
    if spec.kind == "choice":
        return ["no-such-choice", 1, None]
    out: list[Any] = ["not a number", True, math.nan, [1]]
    if spec.low is not None:
        out.append(spec.low - 1)
        if not spec.low_inclusive:
            out.append(spec.low)
    if spec.high is not None:
        out.append(spec.high + 1)
        if not spec.high_inclusive:
            out.append(spec.high)
    if spec.kind == "int":
        out.append(spec.default + 0.5)  # type: ignore[operator]
    return out


@pytest.mark.slow
@pytest.mark.parametrize("name", [n for n in ALGORITHMS if not is_deep(n)])  # deep: their own
def test_agent_contract(name: str, model: Model, tmp_path: Any) -> None:
    check_agent_contract(get_algorithm(name), model, tmp_path)


@pytest.mark.parametrize("name", BUILTIN)
def test_seeds_matter(name: str, env1: Scenario) -> None:
    m = build_model(env1, "paper")
    a = get_algorithm(name)(m, None, rng(1))
    b = get_algorithm(name)(m, None, rng(2))
    assert not stats_equal(a.learn(10), b.learn(10))


class UniformWalker(Agent):
    """A user's algorithm written in plain Python: uniform actions, counts visits."""

    name = "test-uniform-walker"
    summary = "uniform random actions (a test of the registry)"
    hyperparameters = (Hyperparameter("bias", 0.0, "float", low=0.0, high=1.0,
                                      doc="unused"),)

    def _initial_tables(self) -> dict[str, NDArray[Any]]:
        return {"counts": np.zeros((self.model.n_states, 4), dtype=np.int64)}

    def _run(self, first_episode: int, returns: NDArray[np.float64],
             lengths: NDArray[np.int64], reached: NDArray[np.bool_], trace: NDArray[np.int64],
             trace_rewards: NDArray[np.float64]) -> None:
        counts = self._tables["counts"]
        for e in range(returns.shape[0]):
            cell, left, state = self.model.start, self.model.max_steps, self.model.initial_state()
            total, n = 0.0, 0
            while True:
                a = int(self.rng.random() * 4)
                step = self.model.step(cell, left, a)
                counts[state, a] += 1
                if trace.shape[0] and e == 0:
                    trace[n] = (cell, left, state, a, step.cell, step.state, step.terminated,
                                step.truncated, step.bumped)
                    trace_rewards[n] = step.reward / self.model.reward_scale
                total += step.reward
                n += 1
                if step.terminated or step.truncated:
                    reached[e] = step.arrived
                    break
                cell, left, state = step.cell, left - 1, step.state
            returns[e], lengths[e] = total, n

    def greedy_table(self) -> NDArray[np.float64]:
        return self._tables["counts"].astype(np.float64)

    def behaviour_probabilities(self) -> NDArray[np.float64]:
        return np.full((self.model.n_states, 4), 0.25)


@pytest.fixture
def user_algorithm() -> Iterator[type[Agent]]:
    register_algorithm(UniformWalker)
    try:
        yield UniformWalker
    finally:
        del ALGORITHMS[UniformWalker.name]


def test_a_user_algorithm_works_everywhere(user_algorithm: type[Agent], tmp_path: Any) -> None:
    from uavqirl.agents.training import evaluate, save_policy, train

    sc = tiny_scenario()
    assert get_algorithm(user_algorithm.name) is user_algorithm
    check_agent_contract(user_algorithm, build_model(sc, "paper"), tmp_path, (3, 4))
    result = train(sc, user_algorithm.name, 6, seed=3, params={"bias": "0.5"},
                   checkpoint_every=2)
    assert result.hyperparameters == {"bias": 0.5}
    assert [c["episode"] for c in result.checkpoints] == [2, 4, 6]
    path = save_policy(result.agent, tmp_path / "walker.npz")
    resumed = train(None, None, 4, resume=path)
    whole = train(sc, user_algorithm.name, 10, seed=3, params={"bias": 0.5})
    assert np.array_equal(resumed.episode_returns, whole.episode_returns[6:])
    assert evaluate(path, episodes=3).stochastic["episodes"] == 3


def test_register_refuses_duplicates_and_bad_specs() -> None:
    class Again(QiRL):
        pass

    with pytest.raises(ValueError, match="already registered"):
        register_algorithm(Again)
    with pytest.raises(TypeError):
        register_algorithm(object)  # type: ignore[arg-type]

    class BadDefault(UniformWalker):
        name = "test-bad-default"
        hyperparameters = (Hyperparameter("x", 2.0, "float", low=0.0, high=1.0),)

    with pytest.raises(HyperparameterError, match=r"x = 2\.0"):
        register_algorithm(BadDefault)
    assert "test-bad-default" not in ALGORITHMS


def test_registry_lists_the_builtins_and_names_them_on_error() -> None:
    assert set(BUILTIN) <= set(ALGORITHMS)
    assert get_algorithm("qirl") is QiRL
    assert get_algorithm("qirl-grover") is QiRLGrover
    with pytest.raises(HyperparameterError) as err:
        get_algorithm("qlearning")
    message = str(err.value)
    assert "'qlearning'" in message
    assert "\n" not in message
    assert all(name in message for name in BUILTIN)
    assert isinstance(err.value, ValueError)


def test_hyperparameters_validation_messages(env1: Scenario) -> None:
    m = build_model(env1, "paper")
    with pytest.raises(HyperparameterError) as err:
        QiRL(m, {"alpah": 0.1}, rng(0))
    assert "alpah" in str(err.value)
    assert "alpha" in str(err.value)
    assert "k" in str(err.value)
    with pytest.raises(HyperparameterError, match=r"alpha = 1.5: must be a number in \(0, 1\]"):
        QiRL(m, {"alpha": 1.5}, rng(0))
    with pytest.raises(HyperparameterError, match="omega"):
        QiRL(m, {"omega": 0.5}, rng(0))
    with pytest.raises(HyperparameterError, match='"constant", "robbins-monro"'):
        QiRL(m, {"alpha_schedule": "harmonic"}, rng(0))
    # strings (the command line) are parsed; integral floats are ints
    agent = QLearningEpsilonGreedy(m, {"alpha": "0.25", "anneal_episodes": 500.0}, rng(0))
    assert agent.params["alpha"] == 0.25
    assert agent.params["anneal_episodes"] == 500
    assert isinstance(agent.params["anneal_episodes"], int)
    # the exponential schedule needs positive ends; the linear one does not
    with pytest.raises(HyperparameterError, match=r"epsilon_final = 0\.0"):
        QLearningEpsilonGreedy(m, {"epsilon_final": 0.0}, rng(0))
    QLearningEpsilonGreedy(m, {"epsilon_final": 0.0, "schedule": "linear"}, rng(0))
    # defaults are complete and valid
    for name in BUILTIN:
        cls = get_algorithm(name)
        assert set(cls.resolve_hyperparameters(None)) == {h.name for h in cls.hyperparameters}
        assert cls.resolve_hyperparameters(None) == {h.name: h.default
                                                     for h in cls.hyperparameters}
    # the tuned defaults (docs/learners.md): one set per learner for both formulations
    qi = QiRL.resolve_hyperparameters(None)
    assert (qi["k"], qi["alpha"], qi["gamma"]) == (0.01, 0.000158, 0.95)
    eg = QLearningEpsilonGreedy.resolve_hyperparameters(None)
    assert (eg["alpha"], eg["gamma"], eg["epsilon_initial"], eg["epsilon_final"],
            eg["schedule"], eg["anneal_episodes"]) == (0.76, 0.95, 1.0, 0.119, "exponential",
                                                       2000)
    bz = QLearningBoltzmann.resolve_hyperparameters(None)
    assert (bz["alpha"], bz["gamma"], bz["tau_initial"], bz["tau_final"]) == (0.24, 0.95, 3.16,
                                                                              0.01)


# ---------------------------------------------------------------------------------------------
# Kernels against the model and the environment, step by step
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", BUILTIN)
def test_kernel_steps_match_the_model_and_the_environment(name: str, model: Model) -> None:
    agent = get_algorithm(name)(model, None, rng(11))
    agent.learn(20)
    twin = get_algorithm(name)(model, None, rng(11))
    twin.learn(20)
    stats, trace = agent.learn_traced()
    assert stats_equal(stats, twin.learn(1))
    assert tables_equal(agent, twin)
    steps = trace.steps
    assert steps.shape == (int(stats.lengths[0]), len(TRACE_COLUMNS))
    col = {c: trace.column(c) for c in TRACE_COLUMNS}
    assert col["cell"][0] == model.start
    assert col["steps_left"][0] == model.max_steps
    assert col["state"][0] == model.initial_state()
    env = gym.make(ENV_ID, scenario=model.scenario, formulation=model.formulation)
    obs, _ = env.reset(seed=0)
    assert obs == model.initial_state()
    total = 0.0
    for t in range(steps.shape[0]):
        if t:
            assert col["cell"][t] == col["next_cell"][t - 1]
            assert col["state"][t] == col["next_state"][t - 1]
            assert col["steps_left"][t] == col["steps_left"][t - 1] - 1
        res = model.step(int(col["cell"][t]), int(col["steps_left"][t]), int(col["action"][t]))
        assert (res.cell, res.state) == (col["next_cell"][t], col["next_state"][t])
        assert (res.terminated, res.truncated, res.bumped) == (
            bool(col["terminated"][t]), bool(col["truncated"][t]), bool(col["bumped"][t]))
        assert trace.rewards[t] == res.reward / model.reward_scale  # what the learner saw
        obs, reward, term, trunc, info = env.step(int(col["action"][t]))
        assert (obs, reward, term, trunc, info["bumped"]) == (
            res.state, res.reward, res.terminated, res.truncated, res.bumped)
        total += res.reward
    assert term or trunc
    assert bool(stats.reached[0]) == bool(info["arrived"])
    assert math.isclose(float(stats.returns[0]), total, rel_tol=1e-12, abs_tol=1e-12)
    env.close()


@pytest.mark.parametrize("formulation", FORMULATIONS)
def test_the_compiled_step_rule_is_the_models_step(formulation: str) -> None:
    # The kernels compile `step_rule` itself; compiled, on the kernels' own copies of the
    # arrays, it gives `Model.step` (the environment's) on every cell and action, at the
    # step counts where `arrive`'s failure and homebound rules and truncation switch.
    model = build_model(Scenario.load("paper-env2"), formulation)
    km = kernel_model(model)
    compiled = numba.njit(step_rule)
    for cell in range(model.n_cells):
        d = int(model.distance[cell])
        for left in sorted({1, 2, max(d - 1, 1), d, d + 1, d + 2, d + 3, model.max_steps}):
            for a in range(4):
                want = model.step(cell, left, a)
                assert tuple(compiled(km.physical, cell, left, a)) == tuple(want)
                seen = compiled(km.learner, cell, left, a)
                assert seen[1] == want.reward / model.reward_scale
                assert tuple(seen[:1]) + tuple(seen[2:]) == tuple(want[:1]) + tuple(want[2:])


def test_collapse_is_an_inverse_cdf_with_ties_to_the_lowest_index() -> None:
    w = np.array([[0.0, 0.5, 0.0, 0.5], [0.25, 0.25, 0.25, 0.25], [0.0, 0.0, 0.0, 1.0],
                  [0.5, 0.5, 0.0, 0.0]])
    assert [collapse(w, 0, u) for u in (0.0, 0.49, 0.5, 0.99)] == [1, 1, 3, 3]
    assert [collapse(w, 1, u) for u in (0.0, 0.25, 0.5, 0.75, 0.9999)] == [0, 1, 2, 3, 3]
    assert collapse(w, 2, 0.0) == 3
    assert collapse(w, 3, 1.0) == 1  # u at the total (rounding): the last action of weight > 0
    assert greedy_action(np.zeros((1, 4)), 0) == 0
    assert greedy_action(np.array([[1.0, 3.0, 3.0, 2.0]]), 0) == 1


def test_inverse_cdf_is_the_count_of_cumulative_weights_at_or_below_u() -> None:
    """Against the definition: a = #{cumulative weights <= u} over the first three, with the
    rounding fallback; weights with zeros, ties, and u on and beyond the boundaries."""
    gen = rng(1)
    for _ in range(20_000):
        w = gen.random(4) * (gen.random(4) < 0.7)
        c = np.cumsum(w[:3]).tolist()  # the same sums in the same order: w0 + w1, then + w2
        total = c[2] + float(w[3])
        u = float(gen.choice([0.0, c[0], c[1], c[2], total, gen.random() * total]))
        want = sum(u >= x for x in c)
        if want == 3 and not w[3] > 0.0:
            want = 2 if w[2] > 0.0 else (1 if w[1] > 0.0 else 0)
        assert inverse_cdf(*w.tolist(), u) == want, (w, u)


# ---------------------------------------------------------------------------------------------
# QiRL: the update, the sign rule, the simplex, the oracle
# ---------------------------------------------------------------------------------------------
def test_reinforce_is_the_renormalised_product_and_never_overflows() -> None:
    base = np.array([[0.1, 0.2, 0.3, 0.4]])
    for x in (-5.0, -0.3, 0.0, 0.7, 12.0):
        got = base.copy()
        qirl_reinforce(got, 0, 2, x)
        want = base[0].copy()
        want[2] *= math.exp(x)
        np.testing.assert_allclose(got[0], want / want.sum(), rtol=1e-14, atol=0)
    for x in (-1e308, -800.0, -745.2, 709.9, 800.0, 1e308, math.inf, -math.inf):
        got = base.copy()
        qirl_reinforce(got, 0, 1, x)
        assert np.all(np.isfinite(got))
        assert np.all(got >= 0)
        assert abs(got.sum() - 1.0) <= 1e-15
        assert (got[0, 1] > 0.99) == (x > 0)
    pure = np.array([[0.0, 1.0, 0.0, 0.0]])
    qirl_reinforce(pure, 0, 1, -1e308)  # a pure state is a fixed point (no 0/0)
    assert np.array_equal(pure, [[0.0, 1.0, 0.0, 0.0]])
    tiny = np.array([[1e-200, 1e-250, 1.0, 0.0]])
    qirl_reinforce(tiny, 0, 2, 50.0)  # far below the rounding of 1, the others keep shrinking
    assert tiny[0, 0] == pytest.approx(1e-200 * math.exp(-50.0), rel=1e-13)


def test_reinforce_flushes_subnormal_probabilities_to_zero() -> None:
    """A probability below the smallest normal double is stored as 0 (and never drawn)."""
    tiny = float(np.finfo(np.float64).tiny)
    row = np.array([[tiny * 1.5, 0.5, 0.25, 0.25 - tiny * 1.5]])
    qirl_reinforce(row, 0, 1, 2.0)  # action 0 shrinks by e^-2 relative: below 2^-1022
    assert row[0, 0] == 0.0
    assert abs(row.sum() - 1.0) <= 1e-15
    assert row[0, 1] == pytest.approx(0.5 / (0.5 + 0.5 * math.exp(-2.0)), rel=1e-15)
    kept = np.array([[tiny * 16, 0.5, 0.25, 0.25 - tiny * 16]])
    qirl_reinforce(kept, 0, 1, 2.0)  # still normal after the factor: kept
    assert kept[0, 0] == pytest.approx(tiny * 16 * math.exp(-2.0) / (0.5 + 0.5 * math.exp(-2.0)),
                                       rel=1e-14)
    # a long default run: rows drift down geometrically, and none is left subnormal
    agent = QiRL(build_model(Scenario.load("paper-env1"), "paper"), {"k": 0.05}, rng(0))
    agent.learn(3000)
    p = agent.tables["probabilities"]
    assert (p == 0.0).any()
    assert p[p > 0.0].min() >= tiny


def test_signal_sign_rule() -> None:
    hp = np.array([0.5, 1.0, 0.1, 0.8, 0.0])  # alpha, gamma, k, omega, constant rate

    def signal(v: list[float], s: int, r: float, s2: int, terminal: bool, bumped: bool
               ) -> tuple[float, NDArray[np.float64]]:
        value = np.array(v)
        x = qirl_signal(value, np.zeros(len(v), dtype=np.int64), hp, s, r, s2, terminal, bumped)
        return float(x), value

    x, v = signal([0.0, 2.0], 0, 1.0, 1, False, False)  # V rises: good
    assert v[0] == 0.5 * (1.0 + 2.0)
    assert x == pytest.approx(0.1 * (1.0 + 2.0))
    x, v = signal([0.0, 2.0], 0, 1.0, 1, True, False)  # terminal: V(s') = 0
    assert v[0] == 0.5
    assert x == pytest.approx(0.1)
    x, _ = signal([0.0, 2.0], 0, 1.0, 1, False, True)  # a rebound is bad even if V rises
    assert x == pytest.approx(-0.3)
    x, _ = signal([5.0, 2.0], 0, 1.0, 1, False, False)  # V decreases: bad
    assert x == pytest.approx(-0.3)
    x, _ = signal([3.0, 2.0], 0, 1.0, 1, False, False)  # V unchanged: not bad
    assert x == pytest.approx(0.3)
    # negative R + V(s'): our rule, bad lowers and good raises (the paper's would invert)
    x, _ = signal([-10.0, -4.0], 0, -1.0, 1, False, False)  # V rises from -10 to -7.5
    assert x == pytest.approx(0.1 * 5.0)
    x, _ = signal([0.0, -4.0], 0, -1.0, 1, False, False)  # V falls
    assert x == pytest.approx(-0.1 * 5.0)
    # a rebound reads V(s') = V(s) after the update (Algorithm 1's order)
    x, v = signal([4.0], 0, 1.0, 0, False, True)
    assert v[0] == 4.0 + 0.5 * (1.0 + 4.0 - 4.0)
    assert x == pytest.approx(-0.1 * (1.0 + 4.5))
    # gamma < 1: the signal is the TD target R + gamma V(s'), V(s') read after the update
    hp[1] = 0.5
    x, v = signal([0.0, 2.0], 0, 1.0, 1, False, False)
    assert v[0] == 0.5 * (1.0 + 0.5 * 2.0)
    assert x == pytest.approx(0.1 * (1.0 + 0.5 * 2.0))
    x, v = signal([4.0], 0, 1.0, 0, False, True)  # a rebound: the new V(s), discounted
    assert v[0] == 4.0 + 0.5 * (1.0 + 0.5 * 4.0 - 4.0)
    assert x == pytest.approx(-0.1 * (1.0 + 0.5 * 3.5))
    x, _ = signal([0.0, 2.0], 0, 1.0, 1, True, False)  # terminal: V(s') = 0 whatever gamma
    assert x == pytest.approx(0.1)


def test_learning_rate_and_schedules() -> None:
    assert learning_rate(0.3, 0.0, 0.8, 99) == 0.3
    assert learning_rate(0.3, 1.0, 0.8, 0) == 0.3
    assert learning_rate(0.3, 1.0, 0.8, 15) == pytest.approx(0.3 / 16 ** 0.8)
    # linear and exponential annealing over absolute episodes
    assert schedule_value(1.0, 0.01, 100.0, 0.0, 0) == 1.0
    assert schedule_value(1.0, 0.01, 100.0, 0.0, 50) == pytest.approx(0.505)
    assert schedule_value(1.0, 0.01, 100.0, 0.0, 100) == 0.01
    assert schedule_value(1.0, 0.01, 100.0, 1.0, 50) == pytest.approx(0.1)
    assert schedule_value(1.0, 0.01, 100.0, 1.0, 10 ** 6) == 0.01
    m = build_model(tiny_scenario(), "paper")
    agent = QLearningBoltzmann(m, {"anneal_episodes": 10, "tau_initial": 1.0}, rng(0))
    assert agent.exploration() == 1.0
    agent.learn(5)
    assert agent.exploration() == pytest.approx(0.1)
    agent.learn(5)
    assert agent.exploration() == 0.01


def test_robbins_monro_counts_visits(env1: Scenario) -> None:
    m = build_model(env1, "paper")
    agent = QiRL(m, {"alpha_schedule": "robbins-monro"}, rng(0))
    stats = agent.learn(5)
    assert agent.tables["visits"].sum() == stats.steps
    constant = QiRL(m, None, rng(0))
    constant.learn(5)
    assert not np.array_equal(constant.tables["value"], agent.tables["value"])


@pytest.mark.slow
def test_probabilities_stay_on_the_simplex_for_1e8_updates() -> None:
    """10^8 agent steps with a strong factor and negative rebound rewards (both signs)."""
    m = build_model(tiny_scenario(boundary=-0.05, max_flight_s=2000.0), "paper")
    agent = QiRL(m, {"k": 2.0, "alpha": 0.5}, rng(5))
    steps = 0
    while steps < 10 ** 8:
        steps += agent.learn(20_000).steps
    p = agent.tables["probabilities"]
    assert not np.any(np.isnan(p))
    assert p.min() >= 0.0
    assert np.abs(p.sum(axis=1) - 1.0).max() <= 1e-12
    assert agent.tables["visits"].sum() == steps
    assert p.max() == 1.0
    assert p.min() == 0.0


@pytest.mark.parametrize(("formulation", "boundary", "hyper"), [
    ("paper", 0.0, {}),
    ("arrive", -0.05, {"k": 0.5, "alpha": 0.3, "alpha_schedule": "robbins-monro"}),
    # gamma < 1: the value update and the reinforcement signal both use R + gamma V(s')
    ("paper", 0.0, {"gamma": 0.95, "alpha": 0.01}),
    ("arrive", -0.05, {"gamma": 0.9, "k": 0.05, "alpha": 0.05}),
])
def test_kernel_matches_the_plain_python_oracle(formulation: str, boundary: float,
                                                hyper: dict[str, Any]) -> None:
    """Same draws, 100 episodes: same actions, V equal, probabilities to a relative 1e-12.

    The oracle multiplies and renormalises by the sum; the kernel uses the stable closed form.
    Both drive unrewarded actions' probabilities down geometrically, into the subnormal range
    and then to exact zeros, where a float64 keeps a few bits or none: there, below 1e-300,
    both must agree that the probability is (numerically) zero.
    """
    sc = variant(rewards__boundary=boundary)
    m = build_model(sc, formulation)
    agent = QiRL(m, hyper, rng(3))
    actions = []
    for _ in range(100):
        _, trace = agent.learn_traced()
        actions.append(trace.column("action").tolist())
    p = agent.params
    oracle = run_qirl(m, 100, rng(3), alpha=p["alpha"], k=p["k"], gamma=p["gamma"],
                      alpha_schedule=p["alpha_schedule"], omega=p["omega"])
    assert actions == oracle.actions
    probs, value = oracle.tables(m.n_states)
    assert np.array_equal(value, agent.tables["value"])  # the same operations in order
    kernel = agent.tables["probabilities"]
    normal = (probs >= TINY) & (kernel >= TINY)
    np.testing.assert_allclose(kernel[normal], probs[normal], rtol=1e-12, atol=0)
    small = ~normal
    assert np.all(probs[small] < 1e-290)
    assert np.all(kernel[small] < 1e-290)
    assert normal.sum() > 0.5 * normal.size


@pytest.mark.parametrize("name", BUILTIN)
def test_learning_is_scale_free(name: str) -> None:
    """Bandwidths, B and the boundary reward times 1024: the same tables, bitwise."""
    base = variant(rewards__boundary=-0.03)
    data = base.to_dict()
    data["channel"]["bandwidth_hz"] *= 1024
    data["rewards"]["boundary"] *= 1024
    for u in data["users"]:
        u["bandwidth_hz"] *= 1024
    scaled = Scenario.from_dict(data, source="<scaled>")
    for formulation in FORMULATIONS:
        a = get_algorithm(name)(build_model(base, formulation), None, rng(4))
        b = get_algorithm(name)(build_model(scaled, formulation), None, rng(4))
        sa, sb = a.learn(30), b.learn(30)
        assert tables_equal(a, b)
        assert np.array_equal(sa.returns * 1024, sb.returns)
        assert np.array_equal(sa.lengths, sb.lengths)


# ---------------------------------------------------------------------------------------------
# QiRL, Grover form
# ---------------------------------------------------------------------------------------------
def test_grover_updates_replay_through_explicit_matrices(env1: Scenario) -> None:
    m = build_model(env1, "arrive")
    agent = QiRLGrover(m, {"k": 0.05}, rng(8), record=3 * m.max_steps)
    stats = agent.learn(3)
    states, actions, phi1, phi2 = agent.recorded()
    assert len(states) == agent.updates == stats.steps
    h = np.full((m.n_states, 4), 0.5, dtype=np.complex128)
    for s, a, p1, p2 in zip(states, actions, phi1, phi2, strict=True):
        # G is built on the direction of the stored vector, as the kernel's closed form is
        # (a norm off 1 by rounding would otherwise make U_A non-unitary and grow)
        unit = h[s] / np.linalg.norm(h[s])
        h[s] = quantum.grover_operator(unit, int(a), float(p1), float(p2)) @ h[s]
    np.testing.assert_allclose(agent.amplitudes, h, rtol=0, atol=1e-12)
    assert np.any(np.abs(agent.amplitudes.imag) > 1e-3)  # genuinely complex amplitudes
    norms = np.abs(agent.amplitudes) ** 2
    np.testing.assert_allclose(norms.sum(axis=1), 1.0, rtol=0, atol=1e-12)


@pytest.mark.parametrize("gamma", [1.0, 0.9])
@pytest.mark.parametrize("formulation", FORMULATIONS)
def test_grover_form_equals_exp_form_where_targets_are_reachable(env1: Scenario,
                                                                 formulation: str,
                                                                 gamma: float) -> None:
    """The same signal (gamma < 1 included) and, where reachable, the same update."""
    m = build_model(env1, formulation)
    hyper = {"k": 0.001, "gamma": gamma}
    exp_form, grover = QiRL(m, hyper, rng(9)), QiRLGrover(m, hyper, rng(9))
    s_exp, s_grover = exp_form.learn(10), grover.learn(10)
    assert grover.clipped_updates == 0
    assert stats_equal(s_exp, s_grover)  # same draws, same actions
    assert np.array_equal(exp_form.tables["value"], grover.tables["value"])
    np.testing.assert_allclose(grover.greedy_table(), exp_form.greedy_table(), rtol=1e-12,
                               atol=1e-15)


def test_grover_form_goes_to_the_nearest_reachable_probability() -> None:
    counters = np.zeros(2, dtype=np.int64)
    no_record = np.zeros((0, 2), dtype=np.int64), np.zeros((0, 2))
    for p, x, end in ((0.01, 10.0, 1), (0.9, -10.0, 0), (0.3, 0.2, None)):
        rest = (1.0 - p) / 3
        re = np.sqrt(np.array([[rest, p, rest, rest]]))
        im = np.zeros((1, 4))
        before = int(counters[1])
        grover_reinforce(re, im, counters, *no_record, 0, 1, x)
        new = float(re[0, 1] ** 2 + im[0, 1] ** 2)
        if end is None:
            assert new == pytest.approx(quantum.target_probability(p, x), abs=1e-14)
            assert counters[1] == before
        else:
            assert new == pytest.approx(quantum.reachable_interval(p)[end], abs=1e-14)
            assert counters[1] == before + 1
        assert float((re ** 2 + im ** 2).sum()) == pytest.approx(1.0, abs=1e-15)
    # in a run: a strong factor under `arrive` (whose failures make V fall) asks for targets
    # one G cannot reach; the Grover form then departs from the exp form
    m = build_model(Scenario.load("paper-env1"), "arrive")
    strong_hp = {"k": 5.0, "alpha": 0.1}  # a fast-growing V: large signals, unreachable targets
    strong, exp_form = QiRLGrover(m, strong_hp, rng(0)), QiRL(m, strong_hp, rng(0))
    strong.learn(20)
    exp_form.learn(20)
    assert strong.clipped_updates > 0
    assert strong.updates == strong.tables["visits"].sum()
    assert np.abs(strong.greedy_table() - exp_form.greedy_table()).max() > 1e-3


# ---------------------------------------------------------------------------------------------
# Q-learning against a plain-Python reference (draw order, terminal and truncation semantics)
# ---------------------------------------------------------------------------------------------
def python_qlearning(model: Model, episodes: int, gen: np.random.Generator, boltzmann: bool,
                     p: dict[str, Any]) -> tuple[NDArray[np.float64], list[int]]:
    q = np.zeros((model.n_states, 4))
    explore_name = "tau" if boltzmann else "epsilon"
    lo, hi = p[f"{explore_name}_initial"], p[f"{explore_name}_final"]
    actions: list[int] = []
    for e in range(episodes):
        f = min(e / p["anneal_episodes"], 1.0)
        explore = hi if f >= 1 else (lo * (hi / lo) ** f if p["schedule"] == "exponential"
                                     else lo + (hi - lo) * f)
        cell, left, s = model.start, model.max_steps, model.initial_state()
        while True:
            row = [float(v) for v in q[s]]
            if boltzmann:
                top = max(row)
                w = [math.exp((v - top) * (1.0 / explore)) for v in row]
                u = gen.random() * (w[0] + w[1] + w[2] + w[3])
                c, a = 0.0, 3
                for j in range(4):
                    c += w[j]
                    if u < c:
                        a = j
                        break
            elif gen.random() < explore:
                a = int(gen.random() * 4)
            else:
                a = row.index(max(row))
            step = model.step(cell, left, a)
            best = 0.0 if step.terminated else float(np.max(q[step.state]))
            r = step.reward / model.reward_scale
            q[s, a] += p["alpha"] * (r + p["gamma"] * best - q[s, a])
            actions.append(a)
            if step.terminated or step.truncated:
                break
            cell, left, s = step.cell, left - 1, step.state
    return q, actions


@pytest.mark.parametrize("cls", [QLearningEpsilonGreedy, QLearningBoltzmann])
@pytest.mark.parametrize("formulation", FORMULATIONS)
def test_qlearning_matches_plain_python(cls: type[Agent], formulation: str) -> None:
    m = build_model(tiny_scenario(boundary=-0.02, max_flight_s=40.0), formulation)
    hyper = {"anneal_episodes": 30, "schedule": "linear" if formulation == "paper"
             else "exponential", "gamma": 0.95}
    agent = cls(m, hyper, rng(6))
    actions: list[int] = []
    for _ in range(40):
        actions += agent.learn_traced()[1].column("action").tolist()
    q, ref_actions = python_qlearning(m, 40, rng(6), cls is QLearningBoltzmann, agent.params)
    assert actions == ref_actions
    np.testing.assert_allclose(agent.tables["q"], q, rtol=1e-13, atol=1e-15)


def test_the_softmax_exponential_is_within_one_ulp() -> None:
    gen = rng(0)
    zs = np.concatenate([-gen.exponential(3.0, 20_000), -gen.uniform(0.0, 708.0, 20_000),
                         -np.arange(0.0, 708.0, 0.0625), [-1e-300, -5e-324, -1e-20, -0.5]])
    got = np.array([exp_nonpositive(float(z)) for z in zs])
    want = np.exp(zs)
    assert np.all(np.abs(got - want) <= np.spacing(want))
    assert exp_nonpositive(0.0) == 1.0
    assert exp_nonpositive(-0.0) == 1.0
    for z in (-709.5, -720.0, -744.0):  # subnormal results: within one subnormal step
        assert abs(exp_nonpositive(z) - math.exp(z)) <= 5e-324
    for z in (-745.5, -1e300, -math.inf, math.nan):
        assert exp_nonpositive(z) == 0.0
    assert exp_nonpositive(1.5) == math.exp(1.5)


def test_boltzmann_softmax_is_stable() -> None:
    q = np.array([[1e300, -1e300, 1e300, 0.0]])
    visits = np.zeros((1, 4), dtype=np.int64)
    gen = rng(0)
    picks = {boltzmann_select(QTables(q, visits), np.zeros(8), 1e-3, 0, gen) for _ in range(200)}
    assert picks == {0, 2}
    gen = rng(0)
    picks = {boltzmann_select(QTables(np.zeros((1, 4)), visits), np.zeros(8), 1.0, 0, gen)
             for _ in range(200)}
    assert picks == {0, 1, 2, 3}


@pytest.mark.parametrize("name", [n for n in ALGORITHMS if not is_deep(n)])
def test_a_thread_runs_beside_a_training_kernel(name: str, env1: Scenario) -> None:
    """The kernels release the GIL: another thread keeps running while one trains.

    The thread notes the longest gap between two of its loop's turns while the kernel runs; a
    kernel holding the GIL would stop it for the whole call.
    """
    import threading
    import time

    agent = get_algorithm(name)(build_model(env1), None, np.random.default_rng(0))
    agent.learn(1)  # compiled before the timing
    state = {"gap": 0.0, "turns": 0}
    running, stop = threading.Event(), threading.Event()

    def watch() -> None:
        last = time.perf_counter()
        while not stop.is_set():
            now = time.perf_counter()
            if running.is_set():
                state["gap"] = max(state["gap"], now - last)
                state["turns"] += 1
            last = now

    thread = threading.Thread(target=watch, daemon=True)
    thread.start()
    episodes = 200
    while True:  # long enough that a held GIL would show as a gap of most of the call
        running.set()
        start = time.perf_counter()
        agent.learn(episodes)
        took = time.perf_counter() - start
        running.clear()
        if took > 0.3:
            break
        episodes *= 4
        state.update(gap=0.0, turns=0)
    stop.set()
    thread.join()
    assert state["turns"] > 0
    assert state["gap"] < took / 2, (state, took)
