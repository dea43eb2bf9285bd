"""The learners' command line: ``uavqirl algorithms``, ``train`` and ``evaluate`` (docs/design.md
"Interfaces"), checked against the Python API (`uavqirl.train`, `uavqirl.agents.training.evaluate`),
against re-evaluation under the model, and for the bad-input rule (exit status 2, one stderr
line naming the thing and what is valid, nothing on stdout, nothing written).

Runs are short (tens of episodes on paper-env1) to keep the file fast.
"""

from __future__ import annotations

import json
import os
import tempfile
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import uavqirl
from tests.cli_errors import assert_one_error_line
from tests.shared import ALGORITHMS as BUILT_IN
from uavqirl.agents import ALGORITHMS, QIRL_HYPERPARAMETERS, Hyperparameter, QiRL
from uavqirl.agents import register_algorithm as register
from uavqirl.agents.training import evaluate, load_policy
from uavqirl.cli import app as cli
from uavqirl.model.scenarios.scenario import FORMULATIONS, Scenario
from uavqirl.model.uav.mdp import build_model, evaluate_trajectory

PRESET = "paper-env1"
EPISODES = 40
USER_ALGORITHM = "test-user-qirl"

TRAIN_KEYS = {"episode_returns", "episode_lengths", "episode_reached", "steps_total", "wall_s",
              "hyperparameters", "greedy"}
GREEDY_KEYS = {"return", "esutr", "reached_destination", "trajectory"}
STOCHASTIC_KEYS = {"episodes", "return_mean", "return_std", "arrived_share", "esutr_mean"}


# ---------------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------------
def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def run_json(capsys: pytest.CaptureFixture[str], *argv: str) -> dict[str, Any]:
    code, out, err = run(capsys, *argv, "--json")
    assert (code, err) == (0, ""), err
    data = json.loads(out)
    assert isinstance(data, dict)
    return data


def train_json(capsys: pytest.CaptureFixture[str], algorithm: str, *extra: str,
               episodes: int = EPISODES, seed: int = 1) -> dict[str, Any]:
    return run_json(capsys, "train", PRESET, "--algorithm", algorithm, "--episodes",
                    str(episodes), "--seed", str(seed), *extra)


def widest(text: str) -> int:
    return max(len(line) for line in text.splitlines())


def policy_contents(path: Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """A policy file's metadata and tables, read with plain numpy (not `load_policy`)."""
    with np.load(path, allow_pickle=False) as npz:
        meta = json.loads(str(npz["metadata"][()]))
        tables = {k: npz[k] for k in npz.files if k != "metadata"}
    return meta, tables


def assert_same_policy_file(a: Path, b: Path) -> None:
    meta_a, tables_a = policy_contents(a)
    meta_b, tables_b = policy_contents(b)
    assert meta_a == meta_b
    assert sorted(tables_a) == sorted(tables_b)
    assert tables_a
    for k, v in tables_a.items():
        assert v.dtype == tables_b[k].dtype
        assert v.shape == tables_b[k].shape
        assert v.tobytes() == tables_b[k].tobytes(), k


def folder_listing(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


class UserQiRL(QiRL):
    """A user's algorithm: QiRL under another name, with one extra (unused) hyperparameter."""

    name = USER_ALGORITHM
    summary = "QiRL under a user's name (registered by a test)"
    hyperparameters = (*QIRL_HYPERPARAMETERS,
                       Hyperparameter("patience", 3, "int", low=1, high=5,
                                      doc="a user's own hyperparameter (not used)"))


@pytest.fixture
def user_algorithm() -> Iterator[str]:
    """`UserQiRL` registered for one test, removed afterwards."""
    assert USER_ALGORITHM not in ALGORITHMS
    register(UserQiRL)
    try:
        yield USER_ALGORITHM
    finally:
        ALGORITHMS.pop(USER_ALGORITHM, None)


# ---------------------------------------------------------------------------------------------
# train --json: fields, the Python API, seeds
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("algorithm", BUILT_IN)
def test_train_json_fields(capsys: pytest.CaptureFixture[str], algorithm: str) -> None:
    data = train_json(capsys, algorithm)
    assert set(data) >= TRAIN_KEYS
    scenario = Scenario.load(PRESET)
    returns, lengths, reached = (data["episode_returns"], data["episode_lengths"],
                                 data["episode_reached"])
    assert len(returns) == len(lengths) == len(reached) == EPISODES
    assert all(isinstance(v, float) and np.isfinite(v) for v in returns)
    assert all(type(v) is int and 1 <= v <= scenario.max_steps for v in lengths)
    assert all(isinstance(v, bool) for v in reached)
    # an episode that does not arrive is truncated after exactly max_steps steps
    assert all(n == scenario.max_steps for n, r in zip(lengths, reached, strict=True) if not r)
    assert type(data["steps_total"]) is int
    assert data["steps_total"] == sum(lengths)
    assert isinstance(data["wall_s"], float)
    assert data["wall_s"] >= 0
    # every hyperparameter, the defaults included, under the names `algorithms` lists
    cls = ALGORITHMS[algorithm]
    assert data["hyperparameters"] == {h.name: h.default for h in cls.hyperparameters}

    greedy = data["greedy"]
    assert set(greedy) == GREEDY_KEYS
    traj = [tuple(c) for c in greedy["trajectory"]]
    assert all(len(c) == 2 and all(type(i) is int for i in c) for c in traj)
    assert traj[0] == scenario.start_cell
    assert isinstance(greedy["reached_destination"], bool)
    # the reported figures are the trajectory's own, re-evaluated under the model
    ev = evaluate_trajectory(build_model(scenario, "paper"), traj)
    assert greedy["return"] == pytest.approx(ev.total_return, rel=1e-12)
    assert greedy["reached_destination"] == ev.reached_destination
    if ev.esutr is None:
        assert greedy["esutr"] is None
    else:
        assert greedy["esutr"] == pytest.approx(ev.esutr, rel=1e-12)
    assert len(traj) - 1 == (ev.steps if ev.reached_destination else scenario.max_steps)


@pytest.mark.parametrize("algorithm", BUILT_IN)
def test_train_equals_python_api(capsys: pytest.CaptureFixture[str], algorithm: str) -> None:
    """The CLI is `uavqirl.train` with the same arguments: bitwise the same episodes and rollout
    (JSON floats round-trip exactly). Text --param values give the same run as numbers."""
    data = train_json(capsys, algorithm, "--param", "alpha=0.2", "--param", "gamma=0.99",
                      "--formulation", "arrive", seed=5)
    api = uavqirl.train(PRESET, algorithm, EPISODES, seed=5,
                        params={"alpha": 0.2, "gamma": 0.99}, formulation="arrive")
    assert data["formulation"] == "arrive"
    assert data["episode_returns"] == api.episode_returns.tolist()
    assert data["episode_lengths"] == api.episode_lengths.tolist()
    assert data["episode_reached"] == api.episode_reached.tolist()
    assert data["steps_total"] == api.steps_total
    assert data["hyperparameters"] == api.hyperparameters
    assert data["hyperparameters"]["alpha"] == 0.2
    assert data["hyperparameters"]["gamma"] == 0.99
    assert data["greedy"] == api.greedy


@pytest.mark.parametrize("algorithm", BUILT_IN)
def test_train_seeds(capsys: pytest.CaptureFixture[str], algorithm: str) -> None:
    first = train_json(capsys, algorithm, seed=3)
    again = train_json(capsys, algorithm, seed=3)
    other = train_json(capsys, algorithm, seed=4)
    for key in ("episode_returns", "episode_lengths", "episode_reached", "greedy"):
        assert first[key] == again[key], key
    assert first["episode_returns"] != other["episode_returns"]
    # no --seed is seed 0
    assert train_json(capsys, algorithm, seed=0)["episode_returns"] == run_json(
        capsys, "train", PRESET, "--algorithm", algorithm, "--episodes",
        str(EPISODES))["episode_returns"]


# ---------------------------------------------------------------------------------------------
# --save, evaluate, --resume
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("algorithm", BUILT_IN)
def test_save_then_evaluate(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                            algorithm: str) -> None:
    policy = tmp_path / "policy.npz"
    trained = train_json(capsys, algorithm, "--save", str(policy))
    assert policy.is_file()
    assert folder_listing(tmp_path) == ["policy.npz"]  # no temporary file left behind
    data = run_json(capsys, "evaluate", str(policy), "--episodes", "30", "--seed", "7")
    assert set(data) >= {"greedy", "stochastic"}
    assert data["greedy"] == trained["greedy"]  # the saved policy is the trained one
    st = data["stochastic"]
    assert set(st) == STOCHASTIC_KEYS
    assert st["episodes"] == 30
    assert 0.0 <= st["arrived_share"] <= 1.0
    assert st["return_std"] >= 0.0
    assert st["esutr_mean"] is None or st["esutr_mean"] > 0
    # bitwise the Python API's evaluation; another seed gives other episodes
    api = evaluate(load_policy(policy), episodes=30, seed=7)
    assert data == api.to_json_dict()
    other = run_json(capsys, "evaluate", str(policy), "--episodes", "30", "--seed", "8")
    assert other["greedy"] == data["greedy"]
    if st["return_std"] > 0:  # a behaviour policy that varies: other draws, other episodes
        assert other["stochastic"] != st
    else:  # one that has settled (a cold Boltzmann policy, say) gives the same for any seed
        assert other["stochastic"]["return_std"] == 0.0
    # --scenario: the same scenario given explicitly changes nothing
    same = run_json(capsys, "evaluate", str(policy), "--scenario", PRESET, "--episodes", "30",
                    "--seed", "7")
    assert same == data


@pytest.mark.parametrize("algorithm", BUILT_IN)
def test_resume_equals_one_run(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                               algorithm: str) -> None:
    """``--save A`` (N episodes), then ``--resume A --episodes N --save B`` equals 2N at once:
    bitwise the same tables, generator state and metadata, and the same later episodes."""
    n = 50
    a, b, whole = tmp_path / "a.npz", tmp_path / "b.npz", tmp_path / "whole.npz"
    part1 = train_json(capsys, algorithm, "--save", str(a), episodes=n, seed=2)
    part2 = run_json(capsys, "train", "--resume", str(a), "--episodes", str(n),
                     "--save", str(b))  # SCENARIO and --algorithm omitted
    once = train_json(capsys, algorithm, "--save", str(whole), episodes=2 * n, seed=2)
    assert_same_policy_file(b, whole)
    assert part1["episode_returns"] + part2["episode_returns"] == once["episode_returns"]
    assert part1["episode_lengths"] + part2["episode_lengths"] == once["episode_lengths"]
    assert part2["greedy"] == once["greedy"]
    assert part2["episodes_done"] == 2 * n
    assert part2["seed"] == 2
    # the halfway file is not the final one (the test can tell files apart)
    _, tables_a = policy_contents(a)
    _, tables_whole = policy_contents(whole)
    assert any(v.tobytes() != tables_whole[k].tobytes() for k, v in tables_a.items())
    # restating the file's own algorithm, scenario, formulation and seed is allowed
    again = run_json(capsys, "train", PRESET, "--resume", str(a), "--algorithm", algorithm,
                     "--formulation", "paper", "--seed", "2", "--episodes", str(n))
    assert again["episode_returns"] == part2["episode_returns"]


def test_resume_over_itself(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    """``--resume A --save A`` replaces A atomically with the continued policy."""
    a, whole = tmp_path / "a.npz", tmp_path / "whole.npz"
    train_json(capsys, "qirl", "--save", str(a), episodes=20)
    run_json(capsys, "train", "--resume", str(a), "--episodes", "20", "--save", str(a))
    train_json(capsys, "qirl", "--save", str(whole), episodes=40)
    assert_same_policy_file(a, whole)


# ---------------------------------------------------------------------------------------------
# algorithms, and a user's algorithm through the registry
# ---------------------------------------------------------------------------------------------
def test_algorithms_json_lists_the_registry(capsys: pytest.CaptureFixture[str]) -> None:
    data = run_json(capsys, "algorithms")
    listed = {a["name"]: a for a in data["algorithms"]}
    assert sorted(listed) == sorted([*BUILT_IN, "dqn", "dqn-view", "ppo", "ppo-view"])
    assert {"qirl", "qirl-grover", "qlearning-egreedy", "qlearning-boltzmann"} <= set(listed)
    for name, entry in listed.items():
        cls = ALGORITHMS[name]
        assert entry["summary"] == cls.summary
        assert entry["summary"]
        specs = entry["hyperparameters"]
        assert [h["name"] for h in specs] == [h.name for h in cls.hyperparameters]
        for h, spec in zip(specs, cls.hyperparameters, strict=True):
            assert h["default"] == spec.default
            assert h["allowed"] == spec.allowed()
            assert h["kind"] in ("float", "int", "choice")
            # the listed default trains (validated through the same spec)
            assert spec.validate(h["default"]) == spec.default


def test_algorithms_readable(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(capsys, "algorithms")
    assert (code, err) == (0, "")
    assert widest(out) <= 100
    for name, cls in ALGORITHMS.items():
        assert f"{name}: " in out
        for h in cls.hyperparameters:
            assert any(line.split()[:1] == [h.name] and h.allowed() in line
                       for line in out.splitlines()), h.name
    assert "--param NAME=VALUE" in out


def test_user_algorithm_works_everywhere(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                         user_algorithm: str) -> None:
    # listed, with its own hyperparameter
    listed = {a["name"]: a for a in run_json(capsys, "algorithms")["algorithms"]}
    assert user_algorithm in listed
    assert [h["name"] for h in listed[user_algorithm]["hyperparameters"]][-1] == "patience"
    code, out, _ = run(capsys, "algorithms")
    assert code == 0
    assert f"{user_algorithm}: " in out
    assert "patience" in out
    # trains through the CLI: QiRL under another name learns exactly as QiRL does
    policy = tmp_path / "user.npz"
    mine = train_json(capsys, user_algorithm, "--param", "patience=4", "--save", str(policy))
    assert mine["algorithm"] == user_algorithm
    assert mine["hyperparameters"]["patience"] == 4
    qirl = train_json(capsys, "qirl")
    assert mine["episode_returns"] == qirl["episode_returns"]
    assert mine["greedy"] == qirl["greedy"]
    # its hyperparameters are validated through its own spec
    assert_one_error_line(*run(capsys, "train", PRESET, "--algorithm", user_algorithm,
                               "--episodes", "1", "--param", "patience=9"),
                          user_algorithm, "patience", "9", "[1, 5]")
    # saved, evaluated and resumed like a built-in one
    evaluated = run_json(capsys, "evaluate", str(policy), "--episodes", "5")
    assert evaluated["greedy"] == mine["greedy"]
    resumed = run_json(capsys, "train", "--resume", str(policy), "--episodes", "5")
    assert resumed["algorithm"] == user_algorithm
    assert resumed["episodes_done"] == EPISODES + 5
    # and an unknown name now lists it among the valid ones
    assert_one_error_line(*run(capsys, "train", PRESET, "--algorithm", "nope", "--episodes",
                               "1"), "nope", user_algorithm, *BUILT_IN)


# ---------------------------------------------------------------------------------------------
# readable output
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("algorithm", ["qirl", "qlearning-boltzmann"])
def test_train_and_evaluate_readable(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                     algorithm: str, monkeypatch: pytest.MonkeyPatch) -> None:
    # A short relative path: the output echoes it, and a parallel worker's tmp_path is long.
    monkeypatch.chdir(tmp_path)
    policy = Path("p.npz")
    code, out, err = run(capsys, "train", PRESET, "--algorithm", algorithm, "--episodes", "20",
                         "--save", str(policy))
    assert (code, err) == (0, "")
    assert widest(out) <= 100
    cls = ALGORITHMS[algorithm]
    for h in cls.hyperparameters:  # every hyperparameter shown, even where wrapped
        assert f"{h.name}=" in out
    for needle in (algorithm, "greedy return", "greedy ESUTR", "quality",
                   f"policy saved to {policy}", " 9 |", "S", "D"):
        assert needle in out
    code, out, err = run(capsys, "evaluate", str(policy), "--episodes", "10")
    assert (code, err) == (0, "")
    assert widest(out) <= 100
    for needle in (str(policy), algorithm, "10 episodes", "stochastic return", "greedy return",
                   " 9 |"):
        assert needle in out


# ---------------------------------------------------------------------------------------------
# bad input: exit 2, one line naming the thing and what is valid, nothing on stdout
# ---------------------------------------------------------------------------------------------
def _train(*extra: str) -> list[str]:
    return ["train", PRESET, "--episodes", "3", *extra]


@pytest.mark.parametrize(("argv", "needles"), [
    (_train("--algorithm", "qirll"), ["'qirll'", *BUILT_IN]),
    (_train(), ["SCENARIO", "--algorithm"]),
    (["train", "--algorithm", "qirl", "--episodes", "3"], ["SCENARIO", "--resume"]),
    (_train("--algorithm", "qirl", "--param", "alph=0.2"),
     ["'alph'", *(h.name for h in ALGORITHMS["qirl"].hyperparameters)]),
    (_train("--algorithm", "qlearning-egreedy", "--param", "tau_initial=2"),
     ["tau_initial", *(h.name for h in ALGORITHMS["qlearning-egreedy"].hyperparameters)]),
    (_train("--algorithm", "qirl", "--param", "alpha=3"), ["alpha", "3", "(0, 1]"]),
    (_train("--algorithm", "qirl", "--param", "alpha=fast"), ["alpha", "fast", "(0, 1]"]),
    (_train("--algorithm", "qlearning-egreedy", "--param", "schedule=cosine"),
     ["schedule", "cosine", '"linear"', '"exponential"']),
    (_train("--algorithm", "qlearning-egreedy", "--param", "anneal_episodes=0.5"),
     ["anneal_episodes", "0.5", "integer"]),
    (_train("--algorithm", "qirl", "--param", "alpha"), ["--param", "'alpha'", "NAME=VALUE"]),
    (_train("--algorithm", "qirl", "--param", "=0.2"), ["--param", "'=0.2'", "NAME=VALUE"]),
    (_train("--algorithm", "qirl", "--param", "alpha="), ["--param", "'alpha='", "NAME=VALUE"]),
    (_train("--algorithm", "qirl", "--param", "alpha=0.1", "--param", "alpha=0.2"),
     ["--param alpha", "twice"]),
    (_train("--algorithm", "qirl", "--formulation", "lazy"),
     ["--formulation", "lazy", *FORMULATIONS]),
    (["train", PRESET, "--algorithm", "qirl", "--episodes", "-1"], ["--episodes", "-1", ">= 0"]),
    (["train", PRESET, "--algorithm", "qirl", "--episodes", "many"], ["--episodes", "many"]),
    (["train", PRESET, "--algorithm", "qirl"], ["--episodes"]),
    (_train("--algorithm", "qirl", "--seed", "-4"), ["--seed", "-4", ">= 0"]),
    (["train", "no-such-scenario", "--algorithm", "qirl", "--episodes", "3"],
     ["no-such-scenario"]),
    (["evaluate", "x.npz", "--episodes", "-2"], ["--episodes", "-2", ">= 0"]),
    (["evaluate", "x.npz", "--seed", "x"], ["--seed", "'x'"]),
])
def test_bad_train_input(capsys: pytest.CaptureFixture[str], argv: list[str],
                         needles: list[str]) -> None:
    assert_one_error_line(*run(capsys, *argv), *needles)


def test_missing_policy_file(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    missing = tmp_path / "missing.npz"
    assert_one_error_line(*run(capsys, "evaluate", str(missing)), str(missing), "no such file")
    assert_one_error_line(*run(capsys, "train", "--resume", str(missing), "--episodes", "3"),
                          str(missing), "no such file")


def test_corrupt_policy_files(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    good = tmp_path / "good.npz"
    train_json(capsys, "qirl", "--save", str(good), episodes=2)
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(good.read_bytes()[:200])
    text = tmp_path / "text.npz"
    text.write_text("not a policy\n", encoding="utf-8")
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, q=np.zeros((3, 4)))
    nan_table = tmp_path / "nan.npz"
    meta, tables = policy_contents(good)
    entries: dict[str, Any] = {k: np.full_like(v, np.nan) if v.dtype.kind == "f" else v
                               for k, v in tables.items()}
    np.savez(nan_table, metadata=np.array(json.dumps(meta)), **entries)
    for bad, needle in ((truncated, "cannot read"), (text, "cannot read"),
                        (foreign, "not a uavqirl policy file"), (nan_table, "non-finite")):
        assert_one_error_line(*run(capsys, "evaluate", str(bad)), str(bad), needle)
        assert_one_error_line(*run(capsys, "train", "--resume", str(bad), "--episodes", "1"),
                              str(bad))
    assert zipfile.is_zipfile(good)  # the files were really different from a good one


def test_resume_mismatches(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    policy = tmp_path / "q.npz"
    train_json(capsys, "qirl", "--save", str(policy), episodes=3, seed=6)
    resume = ["train", "--resume", str(policy), "--episodes", "2"]
    assert_one_error_line(*run(capsys, *resume, "--algorithm", "qlearning-egreedy"),
                          str(policy), "'qirl'", "'qlearning-egreedy'")
    assert_one_error_line(*run(capsys, *resume, "--formulation", "arrive"),
                          str(policy), "'paper'", "'arrive'")
    assert_one_error_line(*run(capsys, *resume, "--param", "alpha=0.5"),
                          str(policy), "alpha", "0.5", "0.000158")
    assert_one_error_line(*run(capsys, *resume, "--seed", "7"), "--seed 7", str(policy), "6")
    assert_one_error_line(*run(capsys, "train", "paper-env2", *resume[1:]),
                          str(policy), "paper-env1")
    assert policy_contents(policy)[0]["episodes_done"] == 3  # untouched


def test_bad_save_path_writes_nothing(capsys: pytest.CaptureFixture[str],
                                      tmp_path: Path) -> None:
    a_file = tmp_path / "file.txt"
    a_file.write_text("x", encoding="utf-8")
    (tmp_path / "folder").mkdir()
    before = folder_listing(tmp_path)
    cases = [(tmp_path / "folder", "is a directory"),
             (tmp_path / "nowhere" / "p.npz", "does not exist"),
             (a_file / "p.npz", "is not a folder")]
    for path, needle in cases:
        argv = _train("--algorithm", "qirl", "--save", str(path))
        assert_one_error_line(*run(capsys, *argv), "--save", str(path), needle)
    assert folder_listing(tmp_path) == before
    assert folder_listing(tmp_path / "folder") == []
    assert a_file.read_text(encoding="utf-8") == "x"


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0,
                    reason="needs a POSIX user whom folder permissions bind (not root)")
def test_save_to_unwritable_folder(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        path = locked / "p.npz"
        assert_one_error_line(*run(capsys, *_train("--algorithm", "qirl", "--save", str(path))),
                              "--save", str(path), "cannot write")
        assert folder_listing(locked) == []
    finally:
        locked.chmod(0o700)


def test_folder_refusing_files_is_found_before_training(
        capsys: pytest.CaptureFixture[str], tmp_path: Path,
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The --save folder is probed by creating a file there (root ignores permission bits, a
    read-only mount does not): a refusal is one line, before any training."""
    def refuse(*args: object, **kwargs: object) -> None:
        raise PermissionError(13, "Permission denied")

    def no_training(*args: object, **kwargs: object) -> None:
        raise AssertionError("trained before checking --save")

    monkeypatch.setattr(tempfile, "mkstemp", refuse)
    monkeypatch.setattr("uavqirl.agents.training.train", no_training)
    path = tmp_path / "p.npz"
    assert_one_error_line(*run(capsys, *_train("--algorithm", "qirl", "--save", str(path))),
                          "--save", str(path), "cannot write", "Permission denied")
    assert folder_listing(tmp_path) == []


def test_failed_write_after_training_is_one_line(capsys: pytest.CaptureFixture[str],
                                                 tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    """A write the system refuses after the checks passed (disk full, say): one line, exit 2
    (the --save option), nothing on stdout, no file."""
    def refuse(*args: object, **kwargs: object) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr("uavqirl.agents.training.save_policy", refuse)
    path = tmp_path / "p.npz"
    assert_one_error_line(*run(capsys, *_train("--algorithm", "qirl", "--save", str(path))),
                          "--save", str(path), "No space left on device")
    assert folder_listing(tmp_path) == []


# ---------------------------------------------------------------------------------------------
# how errors of the other commands come out (run_command)
# ---------------------------------------------------------------------------------------------
def _raising(exc: BaseException) -> cli.Handler:
    def handler(args: object) -> str:
        raise exc

    return handler


@pytest.mark.parametrize(("exc", "code", "needle"), [
    (ValueError("sweep.toml: grid.alpha = 3:\n must be in (0, 1]"), 2,
     "sweep.toml: grid.alpha = 3: must be in (0, 1]"),
    (RuntimeError("out: 3 runs did not finish;\nrun again with --resume"), 1,
     "out: 3 runs did not finish; run again with --resume"),
    (PermissionError(13, "Permission denied", "/results/runs"), 1,
     "/results/runs: Permission denied"),
])
def test_run_command_error_lines(capsys: pytest.CaptureFixture[str], exc: Exception, code: int,
                                 needle: str) -> None:
    status = cli.run_command(_raising(exc), cli.build_parser().parse_args(["algorithms"]))
    out, err = capsys.readouterr()
    assert (status, out) == (code, "")
    assert err.splitlines() == [f"uavqirl: error: {needle}"]


def test_store_and_sweep_errors_exit_2(capsys: pytest.CaptureFixture[str],
                                       tmp_path: Path) -> None:
    from uavqirl.experiments.storage.store import StoreError
    from uavqirl.experiments.sweeps.sweep import SweepError

    for exc in (StoreError(f"{tmp_path}: in use by process 1"),
                SweepError("s.toml: algorithms[0].name = 'x': unknown")):
        status = cli.run_command(_raising(exc), cli.build_parser().parse_args(["algorithms"]))
        out, err = capsys.readouterr()
        assert (status, out) == (2, "")
        assert err.splitlines() == [f"uavqirl: error: {exc}"]
    # a real one: `results` on a folder that is not a results directory
    assert_one_error_line(*run(capsys, "results", str(tmp_path)), str(tmp_path))


def test_sweep_runs_not_finished_is_exit_1(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                           monkeypatch: pytest.MonkeyPatch) -> None:
    """`run_specs`' RuntimeError ("runs did not finish") through the real ``sweep`` command."""
    import uavqirl.experiments.sweeps.sweep as sweep_module

    def unfinished(specs: object, out: object, *args: object, **kwargs: object) -> None:
        raise RuntimeError(f"{out}: 2 runs did not finish; run again with --resume")

    sweep_file = tmp_path / "s.toml"
    sweep_file.write_text('[sweep]\nepisodes = 2\nseeds = 1\nscenarios = ["paper-env1"]\n\n'
                          '[[sweep.algorithm]]\nname = "qirl"\n', encoding="utf-8")
    try:
        sweep_module.load_sweep(sweep_file).runs()
    except ValueError as changed:  # the sweep file's format is others' to change
        pytest.skip(f"sweep file format changed: {changed}")
    monkeypatch.setattr(sweep_module, "run_specs", unfinished)
    code, out, err = run(capsys, "sweep", str(sweep_file), "--out", str(tmp_path / "o"),
                         "--no-progress")
    assert (code, out) == (1, "")
    assert err.splitlines() == [f"uavqirl: error: {tmp_path / 'o'}: 2 runs did not finish; "
                                "run again with --resume"]


def test_bug_keeps_its_traceback() -> None:
    """Only errors that mean bad input or a failed system call become one line."""
    args = cli.build_parser().parse_args(["algorithms"])
    with pytest.raises(NotImplementedError):
        cli.run_command(_raising(NotImplementedError("todo")), args)
    with pytest.raises(KeyError):
        cli.run_command(_raising(KeyError("x")), args)


# ---------------------------------------------------------------------------------------------
# textmap: the legend stays within 100 columns
# ---------------------------------------------------------------------------------------------
def test_map_legend_splits_long_axes() -> None:
    from uavqirl.reporting.figures.textmap import render_map

    data = Scenario.load(PRESET).to_dict()
    shift = -1234567.25
    data["area"]["x_m"] = [v + shift for v in data["area"]["x_m"]]
    data["area"]["y_m"] = [v + shift for v in data["area"]["y_m"]]
    for key in ("start_m", "destination_m"):
        data["uav"][key] = [v + shift for v in data["uav"][key]]
    for user in data["users"]:
        user["position_m"] = [v + shift for v in user["position_m"]]
    lines = render_map(Scenario.from_dict(data, source="shifted"))
    assert max(len(line) for line in lines) <= 100
    assert any(line.startswith("x -1.23457e+06 .. ") for line in lines)
    assert any(line.startswith("y -1.23457e+06 .. ") for line in lines)
    short = render_map(Scenario.load(PRESET))
    assert any(line.startswith("x 0 .. 200 m") and "; y 0 .. 200 m" in line for line in short)
