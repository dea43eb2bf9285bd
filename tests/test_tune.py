"""`uavqirl tune`: the search space is the hyperparameter table, budgets are equal, trials are
the runs `train` gives, studies resume and share, and the held-back rule says no more than the
data."""

from __future__ import annotations

import collections
import math
import os
import re
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import optuna
import pytest

from tests.cli_errors import assert_one_error_line
from uavqirl.agents import ALGORITHMS, get_algorithm
from uavqirl.agents.training import train
from uavqirl.cli.app import main
from uavqirl.studies.tuning.engine import TuneConfig, TuneError, base_params, trial_searched
from uavqirl.studies.tuning.objective import (
    NO_DIFFERENCE,
    TIE,
    RunScore,
    best,
    compare,
    objective,
    run_score,
    speed,
)
from uavqirl.studies.tuning.space import search_space
from uavqirl.studies.tuning.studies import StudyError, quiet_optuna
from uavqirl.studies.tuning.trials import Runs, run_setting, rung_ends
from uavqirl.studies.tuning.tune import tune

REPO = Path(__file__).resolve().parents[1]
TINY = {"trials": 4, "episodes": 60, "seeds": 2, "formulations": ("paper",),
        "checkpoint_every": 10, "rungs": 3, "holdout_seeds": 0, "progress": False}


def _config(tmp_path: Path, **kw: object) -> TuneConfig:
    args = {"scenarios": ("paper-env1",), "algorithms": ("qlearning-egreedy",),
            "out": str(tmp_path / "set.toml"), **TINY, **kw}
    return TuneConfig(**args)  # type: ignore[arg-type]


def _trials(url: str, name: str) -> list[optuna.trial.FrozenTrial]:
    with quiet_optuna():
        return optuna.load_study(study_name=name, storage=url).get_trials(deepcopy=False)


def _finished(trials: list[optuna.trial.FrozenTrial]) -> list[optuna.trial.FrozenTrial]:
    return [t for t in trials if t.state in (optuna.trial.TrialState.COMPLETE,
                                             optuna.trial.TrialState.PRUNED)]


# --- the search space: one definition, the hyperparameter table ------------------------------
@pytest.mark.parametrize("algorithm", list(ALGORITHMS))
def test_the_search_space_is_the_hyperparameter_table(algorithm: str) -> None:
    specs = {h.name: h for h in get_algorithm(algorithm).hyperparameters}
    space = search_space(algorithm, 2000)
    assert set(space) == {n for n, h in specs.items() if h.search is not None}
    assert "gamma" in space
    assert "alpha" in space or "learning_rate" in space
    for name, d in space.items():
        s = specs[name].search
        assert s is not None
        if d.values:  # a ladder or the choices, in the declared order
            assert list(d.values) == list(s.values or specs[name].choices)
            continue
        lo, hi = (s.low, s.high) if s.relative_to is None else (s.low * 2000, s.high * 2000)
        dist = d.distribution
        assert d.decode(dist.low) == pytest.approx(lo, rel=1e-12)  # type: ignore[attr-defined]
        assert d.decode(dist.high) == pytest.approx(hi, rel=1e-12)  # type: ignore[attr-defined]
    assert 1.0 in space["gamma"].values  # the paper's gamma is reachable


def test_the_documented_table_names_what_each_learner_searches_and_keeps() -> None:
    """docs/tuning.md's table of the search spaces: each row's names are the learner's own."""
    text = (REPO / "docs" / "tuning.md").read_text(encoding="utf-8")
    rows = [line.split(" | ") for line in text.splitlines()
            if line.startswith("| `") and line.count(" | ") == 2]
    seen = set()
    for learner, searched, kept in rows:
        names = re.findall(r"`([a-z-]+)`", learner)
        searched_names = {item.split()[0] for item in searched.split("; ")}
        kept_names = set(kept.strip(" |").split(", "))
        for name in names:
            hps = get_algorithm(name).hyperparameters
            assert searched_names == {h.name for h in hps if h.search is not None}, name
            assert kept_names == {h.name for h in hps if h.search is None}, name
            seen.add(name)
    assert seen == set(ALGORITHMS)


@pytest.mark.parametrize("algorithm", list(ALGORITHMS))
def test_the_defaults_are_a_point_of_the_space_and_round_trip(algorithm: str) -> None:
    space = search_space(algorithm, 2000)
    defaults = base_params(algorithm, 2000)
    for name, d in space.items():
        assert d.contains(defaults[name]), name
        assert d.decode(d.encode(defaults[name])) == defaults[name]


def test_the_first_trial_is_the_defaults_and_the_winner_is_no_worse(tmp_path: Path) -> None:
    config = _config(tmp_path, trials=3, algorithms=("qirl",))
    summary = tune(config, lambda _line: None)
    trials = _trials(config.storage_url, "set/qirl")
    first = trials[0]
    assert first.user_attrs["defaults"] is True
    defaults = base_params("qirl", 60)
    assert trial_searched(first) == {k: defaults[k] for k in ("alpha", "gamma", "k")}
    entry = summary["learners"]["qirl"]
    assert entry["defaults_value"] == first.value
    assert entry["best"]["value"] >= first.value - TIE  # the tie rule may pick a faster one


def test_when_the_winner_is_the_defaults_held_back_runs_them_once(tmp_path: Path) -> None:
    config = _config(tmp_path, trials=1, holdout_seeds=3)  # the one trial: the defaults
    said: list[str] = []
    summary = tune(config, said.append)
    held = summary["learners"]["qlearning-egreedy"]["heldout"]
    assert any("held-back check, 3 runs of the winner, the defaults" in x for x in said)
    assert not any("each for the winner and the defaults" in x for x in said)
    assert held["tuned"] == held["defaults"]
    assert held["difference"] == 0.0
    assert held["verdict"] == NO_DIFFERENCE


def test_qirl_grover_searches_qirls_space() -> None:
    a, b = search_space("qirl", 500), search_space("qirl-grover", 500)
    assert {k: (v.distribution, v.scale) for k, v in a.items()} == \
        {k: (v.distribution, v.scale) for k, v in b.items()}


def test_scales_follow_the_spacing_rule() -> None:
    space = search_space("qlearning-boltzmann", 1000)
    assert space["alpha"].scale == "logit"       # (0, 1)
    assert space["tau_initial"].scale == "log"   # (0, inf)
    assert space["anneal_episodes"].scale == "log"
    assert space["anneal_episodes"].distribution.low == 50  # type: ignore[attr-defined]
    assert space["anneal_episodes"].distribution.high == 1000  # type: ignore[attr-defined]
    # logit: the coordinate is log10 of the odds; 0.5 sits at 0
    assert space["alpha"].decode(0.0) == pytest.approx(0.5)


def test_the_median_rule_is_optunas_median_pruner() -> None:
    import numpy as np

    from uavqirl.studies.tuning.studies import make_pruner, median_prunes

    rng = np.random.default_rng(3)
    episodes, steps = 100, [50, 60, 70, 80, 90]
    with quiet_optuna():
        study = optuna.create_study(direction="maximize",
                                    pruner=make_pruner("median", 50, episodes))
        for _ in range(25):  # complete trials, some without a value at some steps
            t = study.ask()
            for s in steps:
                if rng.random() < 0.9:
                    t.report(float(rng.random()), s)
            study.tell(t, float(rng.random()))
        decided = 0
        for _ in range(40):
            t = study.ask()
            reported: list[float] = []
            completed = study.get_trials(deepcopy=False,
                                         states=(optuna.trial.TrialState.COMPLETE,))
            for s in [10, *steps]:
                v = float(rng.random())
                if s >= 50:
                    t.report(v, s)
                    reported.append(v)
                    ours = median_prunes(completed, s, reported, episodes)
                    assert ours == t.should_prune(), (s, reported)
                    decided += ours
            study.tell(t, 0.0)
    assert decided > 0  # the comparison saw prunings, not only "no"


# --- a trial is the runs `train` gives -------------------------------------------------------
def test_a_trial_is_trains_runs_interleaved_by_checkpoint_group() -> None:
    runs = Runs((__import__("uavqirl").Scenario.load("paper-env1"),), ("paper", "arrive"),
                (0, 3), 70, 10, 3)
    params = base_params("qlearning-egreedy", 70) | {"alpha": 0.3}
    out = run_setting("qlearning-egreedy", params, runs)
    alone = [run_score("paper-env1", f, s,
                       train("paper-env1", "qlearning-egreedy", 70, s, params, f, 10).checkpoints)
             for f in ("paper", "arrive") for s in (0, 3)]
    assert out.runs == alone
    assert out.objective == objective(alone)
    assert [e for e, _ in out.intermediate] == rung_ends(70, 10, 3) == [20, 50, 70]
    assert out.episodes_played == 4 * 70


def test_a_pruned_trial_stops_at_a_group_in_every_run() -> None:
    runs = Runs((__import__("uavqirl").Scenario.load("paper-env1"),), ("paper",), (0, 1),
                60, 10, 3)
    out = run_setting("qirl", base_params("qirl", 60), runs, lambda step, value: step >= 20)
    assert out.pruned
    assert out.episodes_played == 2 * 20
    assert [e for e, _ in out.intermediate] == [20]


@pytest.mark.slow
def test_a_deep_learner_is_tuned_and_its_trials_are_train_manys_runs(tmp_path: Path) -> None:
    """A deep study: trials run whole (no pruner), each its setting's runs as train gives them."""
    pytest.importorskip("jax", reason="the deep extra is not installed")
    from uavqirl.agents.hyperparameter_sets import load_set
    from uavqirl.agents.training import train_many

    config = _config(tmp_path, algorithms=("ppo",), trials=2, episodes=20, rungs=2)
    lines: list[str] = []
    summary = tune(config, lines.append)
    assert any("ppo: each setting's seeds train in one compiled call" in line for line in lines)
    trials = _trials(config.storage_url, "set/ppo")
    assert [t.state for t in trials] == [optuna.trial.TrialState.COMPLETE] * 2
    assert summary["learners"]["ppo"]["pruner"] == "none"
    space = search_space("ppo", 20)
    for t in trials:
        searched = trial_searched(t)
        assert set(searched) == set(space)
        assert all(space[k].contains(v) for k, v in searched.items())
        params = {**base_params("ppo", 20), **searched}
        alone = [run_score("paper-env1", "paper", s, r.checkpoints) for s, (r, _cells) in
                 zip((0, 1), train_many("paper-env1", "ppo", 20, [0, 1], params, "paper", 10,
                                        greedy_trajectory=False), strict=True)]
        assert t.value == objective(alone)
        assert t.user_attrs["result"]["episodes_played"] == 2 * 20
    s = load_set(str(tmp_path / "set.toml"))
    assert s.overrides("ppo", 20) == summary["learners"]["ppo"]["best"]["hyperparameters"]


# --- the objective, the tie rule and the held-back rule on synthetic data --------------------
def _scores(qualities: dict[tuple[str, str], list[float]], first_seed: int = 0
            ) -> list[RunScore]:
    return [RunScore(sc, f, first_seed + i, q, None if q < 0.9 else 10 * (i + 1), True)
            for (sc, f), qs in qualities.items() for i, q in enumerate(qs)]


def test_objective_is_the_mean_of_medians_and_speed_counts_never_as_inf() -> None:
    runs = _scores({("a", "paper"): [0.2, 0.8, 0.9], ("b", "paper"): [1.0, 0.4, 0.95]})
    assert objective(runs) == pytest.approx((0.8 + 0.95) / 2)
    # greedy episodes: a: never, never, 30; b: 10, never, 30 -> median of 6 = inf
    assert math.isinf(speed(runs))
    assert speed(_scores({("a", "paper"): [0.9, 0.95, 0.99]})) == 20


def test_the_tie_rule_prefers_the_faster_within_the_tie() -> None:
    assert best([(0.90, 100.0), (0.90 + TIE / 2, 300.0), (0.80, 1.0)]) == 0
    assert best([(0.90, 100.0), (0.90 + 2 * TIE, 300.0)]) == 1
    assert best([(0.5, math.inf), (0.5, math.inf)]) == 0


def test_held_back_rule_calls_a_clear_gain_better_and_nothing_else() -> None:
    base = [0.70, 0.72, 0.69, 0.71, 0.70, 0.73, 0.68, 0.71]
    defaults = _scores({("a", "paper"): base})
    gain = compare(_scores({("a", "paper"): [q + 0.1 for q in base]}), defaults)
    assert gain["verdict"] == "better"
    assert gain["difference"] == pytest.approx(0.1)
    assert gain["interval"][0] > 0
    loss = compare(_scores({("a", "paper"): [q - 0.1 for q in base]}), defaults)
    assert loss["verdict"] == "worse"
    same = compare(defaults, defaults)
    assert same["verdict"] == NO_DIFFERENCE
    assert same["difference"] == 0
    # below the tie, however steady: no claim
    tiny = compare(_scores({("a", "paper"): [q + TIE / 2 for q in base]}), defaults)
    assert tiny["verdict"] == NO_DIFFERENCE
    # a large median gain from two lucky seeds of wildly spread ones: within the noise
    noisy = compare(_scores({("a", "paper"): [0.0, 1.0, 0.0, 1.0, 1.0, 0.0, 0.0, 1.0]}),
                    _scores({("a", "paper"): [1.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0]}))
    assert noisy["difference"] > TIE
    assert noisy["verdict"] == NO_DIFFERENCE


def test_held_back_rule_needs_the_same_runs() -> None:
    with pytest.raises(ValueError, match="same runs"):
        compare(_scores({("a", "paper"): [0.5, 0.6]}), _scores({("a", "paper"): [0.5]}))


# --- studies: equal budgets, the file, determinism, resume, workers -------------------------
@pytest.mark.slow
def test_equal_budgets_and_the_set_file(tmp_path: Path) -> None:
    config = _config(tmp_path, algorithms=("qirl", "qlearning-boltzmann"), holdout_seeds=2,
                     report=str(tmp_path / "report"))
    lines: list[str] = []
    summary = tune(config, lines.append)
    assert any("budget per learner (equal): 4 trials x 1 scenario x 1 formulation x 2 seeds "
               "x 60 episodes" in line for line in lines)
    url = config.storage_url
    assert url == "sqlite:///" + str((tmp_path / "set.db").resolve())
    for algorithm in ("qirl", "qlearning-boltzmann"):
        finished = _finished(_trials(url, f"set/{algorithm}"))
        assert len(finished) == 4
        complete = [t for t in finished if t.state == optuna.trial.TrialState.COMPLETE]
        # every complete trial played the whole budget: runs x episodes
        assert all(t.user_attrs["result"]["episodes_played"] == 2 * 60 for t in complete)
        assert summary["learners"][algorithm]["heldout"]["seeds"] == [1_000_000, 1_000_001]
    assert summary["budget"]["runs_per_trial"] == 2
    data = tomllib.loads((tmp_path / "set.toml").read_text(encoding="utf-8"))
    assert data["format"] == "uavqirl-hyperparameter-set"
    assert set(data["hyperparameters"]) == {"qirl", "qlearning-boltzmann"}
    best_q = summary["learners"]["qirl"]["best"]
    assert data["hyperparameters"]["qirl"] == best_q["hyperparameters"]
    assert data["provenance"]["budget"]["trials"] == 4
    assert data["provenance"]["learners"]["qirl"]["heldout"]["verdict"] in (
        "better", "worse", NO_DIFFERENCE)
    assert (tmp_path / "report" / "report.md").exists()
    # the set file is what train --hyperparameters reads
    from uavqirl.agents.hyperparameter_sets import load_set

    s = load_set(str(tmp_path / "set.toml"))
    assert s.overrides("qirl", 60) == best_q["hyperparameters"]


@pytest.mark.slow
def test_one_worker_with_a_seeded_sampler_gives_the_same_study_twice(tmp_path: Path) -> None:
    studies = []
    for name in ("one", "two"):
        config = _config(tmp_path / name, trials=6)
        tune(config, lambda _line: None)
        studies.append([(t.number, t.state, t.params, t.value, t.intermediate_values)
                        for t in _trials(config.storage_url, "set/qlearning-egreedy")])
    assert studies[0] == studies[1]
    assert len({repr(p) for _, _, p, _, _ in studies[0]}) == 6  # six distinct settings


def test_resuming_another_definition_is_refused(tmp_path: Path) -> None:
    tune(_config(tmp_path, trials=1), lambda _line: None)
    with pytest.raises(StudyError, match="already exists"):
        tune(_config(tmp_path, trials=1), lambda _line: None)
    with pytest.raises(StudyError, match=r"episodes = 60 there, 80 now"):
        tune(_config(tmp_path, trials=1, episodes=80, resume=True), lambda _line: None)
    with pytest.raises(StudyError, match=r"pruner = 'median .* there, 'none' now"):
        tune(_config(tmp_path, trials=1, pruner="none", resume=True), lambda _line: None)
    # more trials is another budget
    with pytest.raises(StudyError, match=r"budget\.(episodes_per_learner|trials)"):
        tune(_config(tmp_path, trials=2, resume=True), lambda _line: None)


def _tune_command(tmp_path: Path, trials: int, *extra: str, episodes: int = 600
                  ) -> list[str]:
    return [sys.executable, "-m", "uavqirl", "tune", "paper-env1", "--algorithm", "qirl",
            "--trials", str(trials), "--episodes", str(episodes), "--seeds", "2",
            "--formulation", "paper", "--checkpoint-every", "100", "--holdout-seeds", "0",
            "--pruner", "none",
            "--heartbeat", "1", "--no-progress", "--out", str(tmp_path / "set.toml"), *extra]


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(REPO / "src")}


@pytest.mark.slow
def test_sigkill_and_resume_finish_exactly_the_trials_asked(tmp_path: Path) -> None:
    url = "sqlite:///" + str(tmp_path / "set.db")
    proc = subprocess.Popen(_tune_command(tmp_path, 8, episodes=30000), env=_env(),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:  # kill it in the middle of a trial
            time.sleep(0.05)
            try:
                trials = _trials(url, "set/qirl")
            except (KeyError, Exception):
                continue
            states = [t.state for t in trials]
            if states.count(optuna.trial.TrialState.COMPLETE) >= 2 and \
                    states[-1] == optuna.trial.TrialState.RUNNING and trials[-1].params:
                break  # (a trial killed before its parameters were drawn has none to rerun)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait()
    killed = _trials(url, "set/qirl")
    assert len(_finished(killed)) < 8
    assert killed[-1].state == optuna.trial.TrialState.RUNNING
    done = subprocess.run(_tune_command(tmp_path, 8, "--resume", episodes=30000), env=_env(),
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    trials = _trials(url, "set/qirl")
    finished = _finished(trials)
    assert len(finished) == 8  # exactly the trials asked
    # the killed trial ran again (same setting), once; nothing was counted twice
    stale = trials[killed[-1].number]
    assert stale.state == optuna.trial.TrialState.FAIL
    retries = [t for t in finished if t.system_attrs.get("failed_trial") == stale.number]
    assert len(retries) == 1
    assert retries[0].params == stale.params
    assert len({t.number for t in finished}) == 8


@pytest.mark.slow
def test_two_processes_share_one_sqlite_study(tmp_path: Path) -> None:
    command = _tune_command(tmp_path, 10, "--resume")
    first = subprocess.Popen(command, env=_env(), stdout=subprocess.DEVNULL,
                             stderr=subprocess.PIPE, text=True)
    time.sleep(1.0)
    second = subprocess.Popen(command, env=_env(), stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE, text=True)
    try:
        outcomes = [p.communicate(timeout=300) for p in (first, second)]
    finally:  # a failed one must not leave the other running into the next test
        for p in (first, second):
            if p.poll() is None:
                p.kill()
                p.communicate()
    for p, (_, err) in zip((first, second), outcomes, strict=True):
        assert p.returncode == 0, err
    trials = _trials("sqlite:///" + str(tmp_path / "set.db"), "set/qirl")
    finished = _finished(trials)
    assert len(finished) == 10  # two workers, still exactly the budget
    assert len({repr(t.params) for t in finished}) == 10
    pids = collections.Counter(t.system_attrs.get("heartbeat") is None for t in finished)
    assert pids  # every finished trial is a full trial
    assert all(t.state == optuna.trial.TrialState.FAIL and t.user_attrs.get("surplus")
               for t in trials if t not in finished)


@pytest.mark.slow
def test_workers_option_shares_the_study_and_keeps_the_budget(tmp_path: Path) -> None:
    config = _config(tmp_path, trials=6, workers=2)
    tune(config, lambda _line: None)
    trials = _trials(config.storage_url, "set/qlearning-egreedy")
    finished = _finished(trials)
    assert len(finished) == 6
    assert {t.user_attrs["result"]["worker"] for t in finished} <= {0, 1}


# --- bad input: one line, exit 2 -----------------------------------------------------------
@pytest.mark.parametrize(("argv", "needles"), [
    (["paper-env1", "--algorithm", "nope"], ["--algorithm nope"]),
    (["paper-env1"], ["--algorithm"]),
    (["paper-env1", "--algorithm", "qirl", "--trials", "0"], ["--trials 0", ">= 1"]),
    (["paper-env1", "--algorithm", "qirl", "--seeds", "-1"], ["--seeds -1"]),
    (["paper-env1", "--algorithm", "qirl", "--storage", "sqlite:////proc/no/such/x.db"],
     ["--storage sqlite:////proc/no/such/x.db", "cannot open"]),
    (["paper-env1", "--algorithm", "qirl", "--storage", "nosuchdb://x"],
     ["--storage nosuchdb://x"]),
    (["paper-env1", "--algorithm", "qirl", "--out", "x.json"], ["--out x.json", ".toml"]),
    (["no-such-preset", "--algorithm", "qirl"], ["no-such-preset"]),
    (["paper-env1", "--algorithm", "qirl", "--timeout", "-3"], ["--timeout"]),
])
def test_bad_input_is_one_line(argv: list[str], needles: list[str], tmp_path: Path,
                               capsys: pytest.CaptureFixture[str],
                               monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    code = main(["tune", *argv, "--no-progress"])
    captured = capsys.readouterr()
    assert_one_error_line(code, captured.out, captured.err, *needles)
    assert not (tmp_path / "tune").exists() or not any((tmp_path / "tune").iterdir())


def test_config_refuses_a_team(tmp_path: Path) -> None:
    with pytest.raises(TuneError, match="team"):
        _config(tmp_path, scenarios=("team-paper-env1",)).runs()


@pytest.mark.slow
def test_timeout_stops_starting_trials_and_resume_completes(tmp_path: Path) -> None:
    lines: list[str] = []
    config = _config(tmp_path, trials=40, episodes=200, timeout=1.0)
    tune(config, lines.append)
    first = len(_finished(_trials(config.storage_url, "set/qlearning-egreedy")))
    assert 1 <= first < 40
    assert any(f"{first} of 40 trials finished (stopped by --timeout)" in line for line in lines)
    tune(_config(tmp_path, trials=40, episodes=200, resume=True), lambda _line: None)
    assert len(_finished(_trials(config.storage_url, "set/qlearning-egreedy"))) == 40


@pytest.mark.slow
def test_a_timeout_before_any_trial_still_finishes_one_per_learner(tmp_path: Path) -> None:
    from uavqirl.agents.hyperparameter_sets import load_set

    config = _config(tmp_path, trials=5, timeout=1e-9,
                     algorithms=("qlearning-egreedy", "qirl"))
    lines: list[str] = []
    summary = tune(config, lines.append)
    for a in config.algorithms:
        assert len(_finished(_trials(config.storage_url, f"set/{a}"))) == 1
        assert summary["learners"][a]["best"]["trial"] == 0  # the defaults' queued trial
        assert any(f"{a}: 1 of 5 trials finished (stopped by --timeout)" in x for x in lines)
    assert set(load_set(config.out).values) == set(config.algorithms)


def test_the_progress_bar_into_a_log_redraws_only_when_a_count_changes(
        capsys: pytest.CaptureFixture[str]) -> None:
    from uavqirl.studies.tuning.engine import Progress

    counts = {"complete": 0, "pruned": 0, "failed": 0, "running": 1, "waiting": 0,
              "surplus": 0, "best": None}
    bar = Progress("qirl", 4, enabled=True)  # stderr is captured: not a terminal
    for _ in range(50):
        bar.update(None, counts)  # type: ignore[arg-type]  (the counts are given)
    quiet = capsys.readouterr().err.count("/4 trials")
    bar.update(None, counts | {"complete": 1, "best": 0.5})  # type: ignore[arg-type]
    bar.update(None, counts | {"complete": 1, "best": 0.5})  # type: ignore[arg-type]
    changed = capsys.readouterr().err
    bar.close()
    assert quiet <= 2  # tqdm's own first draw, and the first update's
    assert changed.count("/4 trials") == 1
    assert "qirl: 1/4 trials, 0 pruned, best 0.500 |" in changed


def test_a_resumed_studys_eta_counts_only_this_runs_trials(
        capsys: pytest.CaptureFixture[str]) -> None:
    from uavqirl.studies.tuning.engine import Progress

    counts = {"complete": 2, "pruned": 0, "failed": 0, "running": 1, "waiting": 0,
              "surplus": 0, "best": 0.5}
    bar = Progress("qirl", 4, enabled=True)
    bar.update(None, counts)  # type: ignore[arg-type]  (two trials finished before a resume)
    shown = capsys.readouterr().err
    bar.close()
    assert "qirl: 2/4 trials" in shown
    assert "ETA ?" in shown  # no trial of this run has finished: no rate, so no ETA
    assert "ETA 00:00" not in shown
