"""uavqirl.agents.training: train, checkpoints and quality, reproducibility, policy files, evaluate.

References: the exact planner (`uavqirl.model.planners.planning.plan`) for quality, another process
for
reproducibility, an uninterrupted run for resuming, and plain Python for the behaviour-policy
evaluator.
"""

from __future__ import annotations

import hashlib
import json
import math
import subprocess
import sys
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from uavqirl.agents import Agent, HyperparameterError, QLearningEpsilonGreedy
from uavqirl.agents.kernels import collapse
from uavqirl.agents.training import (
    POLICY_FORMAT,
    PolicyFileError,
    evaluate,
    load_policy,
    quality,
    save_policy,
    train,
)
from uavqirl.model.planners.planning import plan
from uavqirl.model.scenarios.scenario import Scenario
from uavqirl.model.uav.mdp import build_model, greedy_rollout

BUILTIN = ("qirl", "qirl-grover", "qlearning-egreedy", "qlearning-boltzmann")
DESIGN_KEYS = {"episode_returns", "episode_lengths", "episode_reached", "steps_total", "wall_s",
               "hyperparameters", "greedy"}


def digest(agent: Agent, *arrays: np.ndarray) -> str:
    """A hash of an agent's tables, generator state and some arrays."""
    h = hashlib.sha256()
    for k in sorted(agent.tables):
        h.update(k.encode())
        h.update(np.ascontiguousarray(agent.tables[k]).tobytes())
    h.update(json.dumps(agent.rng.bit_generator.state, sort_keys=True).encode())
    for a in arrays:
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


@pytest.fixture(scope="module")
def env1() -> Scenario:
    return Scenario.load("paper-env1")


# ---------------------------------------------------------------------------------------------
# train
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("formulation", ["paper", "arrive"])
def test_train_result_and_quality(env1: Scenario, formulation: str) -> None:
    result = train(env1, "qlearning-egreedy", 120, seed=1, formulation=formulation,
                   checkpoint_every=50)
    assert result.formulation == formulation
    assert result.seed == 1
    assert result.episodes == result.episodes_done == 120
    assert len(result.episode_returns) == len(result.episode_lengths) == 120
    assert result.steps_total == int(result.episode_lengths.sum())
    assert result.wall_s >= 0.0
    assert result.compile_s >= 0.0
    assert set(result.hyperparameters) == {h.name for h in QLearningEpsilonGreedy.hyperparameters}
    assert [c["episode"] for c in result.checkpoints] == [50, 100, 120]
    agent = result.agent
    ev = greedy_rollout(agent.model, agent.greedy_table())
    assert result.greedy == {"return": ev.total_return, "esutr": ev.esutr,
                             "reached_destination": ev.reached_destination,
                             "trajectory": [list(c) for c in ev.trajectory]}
    last = result.checkpoints[-1]
    assert (last["greedy_return"], last["greedy_esutr"], last["reached"]) == (
        ev.total_return, ev.esutr, ev.reached_destination)
    # docs/design.md's quality, against the exact planner
    if formulation == "paper":
        want = ev.total_return / plan(env1, "return", "paper").value
    else:
        want = 0.0 if ev.esutr is None else ev.esutr / plan(env1, "esutr").value
    assert last["quality"] == pytest.approx(max(want, 0.0), rel=1e-12)
    assert 0.0 <= last["quality"] <= 1.0
    # the JSON document of `uavqirl train --json`
    doc = result.to_json_dict()
    assert set(doc) >= DESIGN_KEYS
    assert set(doc["greedy"]) == {"return", "esutr", "reached_destination", "trajectory"}
    text = json.dumps(doc, allow_nan=False)
    assert json.loads(text)["episode_returns"] == [float(v) for v in result.episode_returns]


def test_quality_is_zero_without_arrival_under_arrive(env1: Scenario) -> None:
    m = build_model(env1, "arrive")
    loop = np.zeros((m.n_states, 4))
    loop[:, 0] = 1.0  # always forward: rebounds at the top edge, never arrives
    ev = greedy_rollout(m, loop)
    assert not ev.reached_destination
    assert quality(m, ev) == 0.0
    p = build_model(env1, "paper")
    ev = greedy_rollout(p, loop[: p.n_states])
    assert quality(p, ev) == pytest.approx(ev.total_return / plan(env1, "return").value)


def test_checkpoints_off_and_at_the_end(env1: Scenario) -> None:
    r = train(env1, "qirl", 7, checkpoint_every=None)
    assert [c["episode"] for c in r.checkpoints] == [7]
    r = train(env1, "qirl", 0)
    assert r.checkpoints == []
    assert r.steps_total == 0
    assert r.episodes_done == 0


def test_train_validates_before_any_work(env1: Scenario) -> None:
    with pytest.raises(HyperparameterError, match="unknown algorithm"):
        train(env1, "sarsa", 10)
    with pytest.raises(HyperparameterError, match="alpha"):
        train(env1, "qirl", 10, params={"alpha": 2})
    with pytest.raises(ValueError, match="episodes"):
        train(env1, "qirl", -1)
    with pytest.raises(ValueError, match="formulation"):
        train(env1, "qirl", 1, formulation="loiter")
    with pytest.raises(ValueError, match="seed"):
        train(env1, "qirl", 1, seed=-3)


@pytest.mark.parametrize("name", BUILTIN)
def test_same_seed_same_run_in_process(env1: Scenario, name: str) -> None:
    a = train(env1, name, 60, seed=5, checkpoint_every=25)
    b = train(env1, name, 60, seed=5, checkpoint_every=25)
    assert digest(a.agent, a.episode_returns) == digest(b.agent, b.episode_returns)
    assert a.checkpoints == b.checkpoints
    assert a.greedy == b.greedy


def test_same_seed_same_run_across_processes(env1: Scenario) -> None:
    code = (
        "import hashlib, json, sys, numpy as np\n"
        "sys.path.insert(0, sys.argv[1])\n"
        "from test_training import digest\n"
        "from uavqirl.agents.training import train\n"
        "out = {}\n"
        "for name in sys.argv[2:]:\n"
        "    r = train('paper-env1', name, 40, seed=12, formulation='arrive')\n"
        "    out[name] = digest(r.agent, r.episode_returns, r.episode_lengths)\n"
        "print(json.dumps(out))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code, str(Path(__file__).parent), *BUILTIN],
                          capture_output=True, text=True, check=True, timeout=300)
    theirs = json.loads(proc.stdout.strip().splitlines()[-1])
    for name in BUILTIN:
        r = train(env1, name, 40, seed=12, formulation="arrive")
        assert digest(r.agent, r.episode_returns, r.episode_lengths) == theirs[name], name


# ---------------------------------------------------------------------------------------------
# resume and policy files
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", BUILTIN)
def test_resume_equals_one_long_run(env1: Scenario, name: str, tmp_path: Path) -> None:
    formulation = "arrive" if name.startswith("qlearning") else "paper"
    first = train(env1, name, 1000, seed=3, formulation=formulation)
    path = save_policy(first.agent, tmp_path / "half.npz")
    second = train(None, None, 1000, resume=path)
    whole = train(env1, name, 2000, seed=3, formulation=formulation)
    for k in whole.agent.tables:
        assert np.array_equal(second.agent.tables[k], whole.agent.tables[k]), k
    assert second.agent.rng.bit_generator.state == whole.agent.rng.bit_generator.state
    for field in ("episode_returns", "episode_lengths", "episode_reached"):
        assert np.array_equal(getattr(second, field), getattr(whole, field)[1000:]), field
    assert second.episodes_done == 2000
    assert second.seed == 3
    assert second.checkpoints == whole.checkpoints[20:]
    assert second.greedy == whole.greedy


def test_resume_refuses_a_different_run(env1: Scenario, tmp_path: Path) -> None:
    r = train(env1, "qirl", 3, seed=1)
    path = save_policy(r.agent, tmp_path / "p.npz")
    with pytest.raises(ValueError, match="not 'qirl-grover'"):
        train(None, "qirl-grover", 1, resume=path)
    with pytest.raises(ValueError, match="formulation"):
        train(None, None, 1, formulation="arrive", resume=path)
    with pytest.raises(ValueError, match="hyperparameter k"):
        train(None, None, 1, params={"k": 0.5}, resume=path)
    with pytest.raises(ValueError, match="differs"):
        train("paper-env2", None, 1, resume=path)
    assert train(env1, "qirl", 1, params={"k": 0.01}, resume=path).episodes_done == 4


def test_policy_file_is_an_open_npz(env1: Scenario, tmp_path: Path) -> None:
    r = train(env1, "qirl-grover", 5, seed=2, formulation="arrive")
    target = tmp_path / "policy.npz"
    target.write_text("an older file")
    assert save_policy(r.agent, target) == target
    assert sorted(p.name for p in tmp_path.iterdir()) == ["policy.npz"]  # no temp file left
    with np.load(target, allow_pickle=False) as npz:
        meta = json.loads(str(npz["metadata"][()]))
        tables = {k: npz[k] for k in npz.files if k != "metadata"}
    assert meta["format"] == POLICY_FORMAT
    assert meta["algorithm"] == "qirl-grover"
    assert meta["formulation"] == "arrive"
    assert meta["episodes_done"] == 5
    assert meta["seed"] == 2
    assert Scenario.from_toml(meta["scenario_toml"]) == env1
    assert meta["hyperparameters"] == r.hyperparameters
    assert meta["rng_state"] == r.agent.rng.bit_generator.state
    assert set(tables) == {f"table/{k}" for k in r.agent.tables}
    loaded = load_policy(target)
    assert np.array_equal(loaded.greedy_actions(), r.agent.greedy_actions())
    assert loaded.scenario == env1
    with pytest.raises(FileNotFoundError):
        save_policy(r.agent, tmp_path / "no" / "such" / "dir.npz")


def _rewrite(src: Path, dst: Path, meta_change: dict[str, Any] | None = None,
             tables_change: dict[str, np.ndarray] | None = None,
             drop: tuple[str, ...] = ()) -> Path:
    with np.load(src, allow_pickle=False) as npz:
        entries = {k: npz[k] for k in npz.files if k not in drop}
    if meta_change is not None:
        meta = json.loads(str(entries["metadata"][()]))
        meta.update(meta_change)
        entries["metadata"] = np.array(json.dumps(meta))
    entries.update(tables_change or {})
    np.savez(dst, **entries)
    return dst


def test_bad_policy_files_say_which_file_and_why(env1: Scenario, tmp_path: Path) -> None:
    r = train(env1, "qirl", 2)
    good = save_policy(r.agent, tmp_path / "good.npz")
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"\x00not a zip file at all")
    with zipfile.ZipFile(tmp_path / "other.zip", "w") as zf:
        zf.writestr("hello.txt", "hi")
    notjson = _rewrite(good, tmp_path / "notjson.npz")
    with np.load(notjson, allow_pickle=False) as npz:
        entries = {k: npz[k] for k in npz.files}
    entries["metadata"] = np.array("{not json")
    np.savez(notjson, **entries)
    cases = {
        tmp_path / "missing.npz": "no such file",
        garbage: "cannot read",
        tmp_path / "other.zip": "cannot read|not a uavqirl policy",
        _rewrite(good, tmp_path / "nometa.npz", drop=("metadata",)): "no metadata",
        notjson: "not valid JSON",
        _rewrite(good, tmp_path / "format.npz", {"format": "other"}): "not a uavqirl policy",
        _rewrite(good, tmp_path / "version.npz", {"format_version": 99}): "format_version 99",
        _rewrite(good, tmp_path / "algo.npz", {"algorithm": "sarsa"}): "unknown algorithm",
        _rewrite(good, tmp_path / "hyper.npz", {"hyperparameters": {"k": -1}}): "k = -1",
        _rewrite(good, tmp_path / "lacks.npz", {"rng_state": None}): "bit_generator",
        _rewrite(good, tmp_path / "shape.npz",
                 tables_change={"table/value": np.zeros(3)}): "table 'value'",
        _rewrite(good, tmp_path / "nan.npz",
                 tables_change={"table/value": np.full(100, np.nan)}): "non-finite",
        _rewrite(good, tmp_path / "scen.npz", {"scenario_toml": "[area]\nx_m = 3"}): "scenario",
    }
    for path, why in cases.items():
        with pytest.raises(PolicyFileError, match=why) as err:
            load_policy(path)
        message = str(err.value)
        assert message.startswith(str(path)), message
        assert "\n" not in message, message
        assert isinstance(err.value, ValueError)


# ---------------------------------------------------------------------------------------------
# evaluate
# ---------------------------------------------------------------------------------------------
def test_evaluate_a_deterministic_behaviour_equals_its_greedy_rollout(env1: Scenario,
                                                                      tmp_path: Path) -> None:
    hyper = {"schedule": "linear", "epsilon_final": 0.0, "anneal_episodes": 10}
    r = train(env1, "qlearning-egreedy", 30, seed=4, params=hyper, formulation="arrive")
    path = save_policy(r.agent, tmp_path / "eg.npz")
    out = evaluate(path, episodes=5, seed=1)
    assert out.greedy == r.greedy
    st = out.stochastic
    assert st["episodes"] == 5
    assert st["return_std"] == pytest.approx(0.0, abs=1e-9)
    assert st["return_mean"] == pytest.approx(r.greedy["return"], rel=1e-12)
    assert st["arrived_share"] == float(r.greedy["reached_destination"])
    if r.greedy["esutr"] is None:
        assert st["esutr_mean"] is None
    else:
        assert st["esutr_mean"] == pytest.approx(r.greedy["esutr"], rel=1e-12)
    assert json.loads(json.dumps(out.to_json_dict(), allow_nan=False))["stochastic"] == st


@pytest.mark.parametrize("formulation", ["paper", "arrive"])
def test_evaluate_samples_the_behaviour_policy(env1: Scenario, formulation: str) -> None:
    r = train(env1, "qirl", 40, seed=9, formulation=formulation, params={"k": 0.001})
    agent = r.agent
    before = agent.rng.bit_generator.state
    out = evaluate(agent, episodes=20, seed=6).stochastic
    # plain Python: one uniform per step, inverse CDF over the behaviour probabilities
    m, probs = agent.model, agent.behaviour_probabilities()
    gen = np.random.default_rng(np.random.SeedSequence(6))
    returns, arrived, esutrs = [], [], []
    for _ in range(20):
        cell, left, s = m.start, m.max_steps, m.initial_state()
        total, cells, bumps = 0.0, [cell], 0
        while True:
            step = m.step(cell, left, collapse(probs, s, gen.random()))
            total += step.reward
            bumps += step.bumped
            cells.append(step.cell)
            if step.terminated or step.truncated:
                break
            cell, left, s = step.cell, left - 1, step.state
        returns.append(total)
        arrived.append(step.arrived)
        if step.arrived and not bumps:
            esutrs.append(sum(float(m.reward_field[c]) for c in cells[1:]) / (len(cells) - 1))
    assert out["return_mean"] == pytest.approx(float(np.mean(returns)), rel=1e-12)
    assert out["return_std"] == pytest.approx(float(np.std(returns)), rel=1e-9, abs=1e-12)
    assert out["arrived_share"] == float(np.mean(arrived))
    if esutrs:
        assert out["esutr_mean"] == pytest.approx(float(np.mean(esutrs)), rel=1e-12)
    else:
        assert out["esutr_mean"] is None
    assert agent.rng.bit_generator.state == before  # the policy's own generator: untouched


def test_evaluate_on_another_scenario(env1: Scenario) -> None:
    r = train(env1, "qirl", 5)
    out = evaluate(r.agent, scenario="paper-env2", episodes=2)
    assert out.stochastic["episodes"] == 2
    assert math.isfinite(out.greedy["return"])
    data = env1.to_dict()
    data["area"]["cells"] = [5, 5]
    data["area"]["x_m"] = [0.0, 100.0]
    data["area"]["y_m"] = [0.0, 100.0]
    data["uav"]["destination_m"] = [90.0, 10.0]
    data["uav"]["start_m"] = [10.0, 90.0]
    small = Scenario.from_dict(data)
    with pytest.raises(ValueError, match="states"):
        evaluate(r.agent, scenario=small)
    assert evaluate(r.agent, episodes=0).stochastic["return_mean"] is None


def test_run_generator_is_the_seed_sequence_generator() -> None:
    import pickle

    from uavqirl.agents.training import run_generator

    for seed in (0, 1, 7, 2 ** 31 - 1, 2 ** 63 + 5, 10 ** 30):
        for _ in range(2):  # the second time from the remembered words
            want = np.random.default_rng(np.random.SeedSequence(seed))
            got = run_generator(seed)
            assert got.bit_generator.state == want.bit_generator.state
            assert np.array_equal(got.random(100), want.random(100))
            assert np.array_equal(got.integers(0, 1 << 40, 10), want.integers(0, 1 << 40, 10))
    copy = pickle.loads(pickle.dumps(run_generator(3)))  # policy files, Ray tasks
    assert np.array_equal(copy.random(5), np.random.default_rng(
        np.random.SeedSequence(3)).random(5))


@pytest.mark.parametrize(
    ("algorithm", "meta_change", "tables_change", "why"),
    [
        ("qirl", {"rng_state": {"bit_generator": "PCG64"}}, None,
         "rng_state: not a NumPy bit generator state"),
        ("qirl", {"rng_state": {"bit_generator": "PCG64", "state": 3}}, None, "rng_state"),
        ("qirl", None, {"table/probabilities": np.tile([1.5, -0.5, 0.0, 0.0], (100, 1))},
         "probabilities must be >= 0"),
        ("qirl", None, {"table/probabilities": np.full((100, 4), 0.3)}, "sum to 1.2"),
        ("qirl-grover", None, {"table/amp_re": np.full((200, 4), 0.6)}, "squared amplitudes"),
    ],
)
def test_policy_files_with_bad_states_or_distributions_are_refused(
        env1: Scenario, tmp_path: Path, algorithm: str, meta_change: dict[str, Any] | None,
        tables_change: dict[str, np.ndarray] | None, why: str) -> None:
    r = train(env1, algorithm, 2, formulation="arrive" if algorithm == "qirl-grover" else None)
    good = save_policy(r.agent, tmp_path / "good.npz")
    bad = _rewrite(good, tmp_path / "bad.npz", meta_change, tables_change)
    with pytest.raises(PolicyFileError, match=why) as err:
        load_policy(bad)
    assert str(err.value).startswith(f"{bad}: "), str(err.value)
    assert "\n" not in str(err.value)


def test_policy_files_take_the_umask_mode(env1: Scenario, tmp_path: Path) -> None:
    import os

    r = train(env1, "qirl", 1)
    old = os.umask(0o027)
    try:
        path = save_policy(r.agent, tmp_path / "p.npz")
    finally:
        os.umask(old)
    assert path.stat().st_mode & 0o777 == 0o640
    with pytest.raises(PolicyFileError, match="empty"):
        save_policy(r.agent, "")
