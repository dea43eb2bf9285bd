"""The tune's search: what to tune on what (`TuneConfig`) and each learner's study (`search`).

`uavqirl.studies.tuning.tune.tune` runs a `TuneConfig`:

1. **Equal budgets.** Every learner gets the same ``trials`` x scenarios x formulations x seeds
   x episodes (`TuneConfig.budget`, printed at the start and recorded); a trial is all its runs,
   interleaved by checkpoint group (`uavqirl.studies.tuning.trials`) so that the pruner reads
   one objective per group.
2. **The search.** One Optuna study per learner (`uavqirl.studies.tuning.studies`), a seeded TPE
   sampler over the learner's declared space (`uavqirl.studies.tuning.space`), the pruner of
   ``--pruner``; the objective and the tie rule of `uavqirl.studies.tuning.objective`. A study
   finishes exactly ``trials`` trials (complete or pruned), whatever the workers or the kills:
   a trial first counts the trials numbered before it that are finished, running or waiting,
   and steps aside (failed, marked ``surplus``) when they already make up the budget.
3. **The defaults** run once on the same runs (the history's reference line).
4. **Held back.** The winner and the defaults run on seeds the search never used (and on the
   ``holdout`` scenarios where given); `uavqirl.studies.tuning.objective.compare` says whether
   the tuned set is better beyond the resampling noise.
5. **The set file** (``--out``, `uavqirl.agents.hyperparameter_sets` format) with its
   provenance; ``--report DIR`` adds the figures and report.md.

Several workers (``workers`` > 1) are processes sharing the study through its storage; on
several machines, start ``uavqirl tune ... --resume --storage postgresql://...`` on each
(docs/tuning.md).
"""

from __future__ import annotations

import hashlib
import math
import multiprocessing as mp
import os
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import optuna
from optuna.trial import TrialState

from uavqirl.agents import get_algorithm, is_deep
from uavqirl.model.limits import MAX_SEED
from uavqirl.model.numbers import format_number
from uavqirl.studies.suites import ScenarioRef, resolve_scenario
from uavqirl.studies.tuning.objective import (
    OBJECTIVE_TEXT,
    RunScore,
    best,
)
from uavqirl.studies.tuning.space import Dimension, describe, search_space, suggest
from uavqirl.studies.tuning.studies import (
    FINISHED,
    GRACE_S,
    HEARTBEAT_S,
    PRUNERS,
    StudyError,
    counts,
    counts_of,
    make_pruner,
    make_sampler,
    median_prunes,
    open_storage,
    open_study,
    pruner_text,
    quiet_optuna,
    warmup_steps,
)
from uavqirl.studies.tuning.trials import Runs, run_setting, rung_ends

__all__ = ["DEFAULT_EPISODES", "DEFAULT_SEEDS", "DEFAULT_TRIALS", "TuneConfig", "TuneError",
           "base_params", "best_trial", "pruner_of", "study_name"]

DEFAULT_TRIALS = 50
DEFAULT_SEEDS = 5
DEFAULT_EPISODES = 2000
DEFAULT_RUNGS = 5
HOLDOUT_SEEDS = 10
STAGGER_S = 2.0
"""Seconds between the starts of a tune's local workers."""
HOLDOUT_FIRST_SEED = 1_000_000
"""Held-back seeds start here: far from any seed a search uses (0 .. seeds - 1)."""


class TuneError(ValueError):
    """Bad tune input: one line naming the option and the value."""


@dataclass(frozen=True)
class TuneConfig:
    """What a tune runs. See `tune`; the command line's options have the same names."""

    scenarios: tuple[ScenarioRef, ...]
    algorithms: tuple[str, ...]
    trials: int = DEFAULT_TRIALS
    episodes: int = DEFAULT_EPISODES
    seeds: int = DEFAULT_SEEDS
    formulations: tuple[str, ...] = ("paper", "arrive")
    checkpoint_every: int | None = None
    """Episodes between greedy measurements (None: 10, or episodes / 200 for long runs)."""
    rungs: int = DEFAULT_RUNGS
    pruner: str = "median"
    sampler_seed: int = 0
    out: str = "tune/hyperparameters.toml"
    storage: str | None = None
    """An Optuna storage URL (None: ``sqlite:///`` the out file's stem + ``.db`` beside it)."""
    study: str | None = None
    """The studies' name prefix (None: the out file's stem)."""
    resume: bool = False
    workers: int = 1
    timeout: float | None = None
    holdout: tuple[ScenarioRef, ...] = ()
    holdout_seeds: int = HOLDOUT_SEEDS
    report: str | None = None
    heartbeat_s: float = HEARTBEAT_S
    grace_s: float = GRACE_S
    progress: bool = True
    command: str = ""
    set_name: str | None = None
    """The set's name in its file (None: the out file's stem)."""

    def __post_init__(self) -> None:
        """Refuse bad values in one line (`TuneError`) before any work."""
        def count(option: str, value: Any, low: int, high: int = MAX_SEED) -> None:
            if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
                shown = format_number(value) if isinstance(value, int | float) else repr(value)
                raise TuneError(f"--{option} {shown}: must be an integer >= {low}")
        count("trials", self.trials, 1)
        count("episodes", self.episodes, 1, 2**31 - 1)
        count("seeds", self.seeds, 1, 10**6)
        count("workers", self.workers, 1, 64)
        count("rungs", self.rungs, 1, 1000)
        count("holdout-seeds", self.holdout_seeds, 0, 10**6)
        if self.checkpoint_every is not None:
            count("checkpoint-every", self.checkpoint_every, 1, 2**31 - 1)
        if not self.algorithms:
            raise TuneError("--algorithm: name at least one learner")
        for a in self.algorithms:
            try:
                get_algorithm(a)
            except ValueError as err:
                raise TuneError(f"--algorithm {a}: {err}") from None
        if len(set(self.algorithms)) != len(self.algorithms):
            raise TuneError("--algorithm: each learner once")
        if not self.scenarios:
            raise TuneError("SCENARIO: name at least one scenario")
        bad = [f for f in self.formulations if f not in ("paper", "arrive")]
        if bad or not self.formulations or len(set(self.formulations)) != len(self.formulations):
            raise TuneError(f"--formulation {','.join(self.formulations)}: paper and/or arrive, "
                            "each once")
        if self.pruner not in PRUNERS:
            raise TuneError(f"--pruner {self.pruner}: one of {', '.join(PRUNERS)}")
        if not (1 <= self.heartbeat_s <= 3600 and self.grace_s >= 2 * self.heartbeat_s):
            raise TuneError(f"--heartbeat {self.heartbeat_s}: must be a number of seconds in "
                            "[1, 3600]")
        if self.timeout is not None and not (self.timeout > 0 and math.isfinite(self.timeout)):
            raise TuneError(f"--timeout {self.timeout}: must be a number of seconds > 0")
        if not str(self.out).endswith(".toml"):
            raise TuneError(f"--out {self.out}: the hyperparameter-set file must end in .toml")

    @property
    def every(self) -> int:
        """The checkpoint interval in episodes."""
        if self.checkpoint_every is not None:
            return self.checkpoint_every
        return 10 if self.episodes <= 5000 else max(10, self.episodes // 200)

    @property
    def storage_url(self) -> str:
        """The storage URL (the default: a SQLite file beside ``out``)."""
        if self.storage is not None:
            return self.storage
        return "sqlite:///" + str(Path(self.out).resolve().with_suffix(".db"))

    @property
    def study_prefix(self) -> str:
        """The studies' name prefix."""
        return self.study or Path(self.out).stem

    def runs(self) -> Runs:
        """The runs of every trial (scenarios resolved)."""
        scenarios = tuple(resolve_scenario(s).scenario for s in self.scenarios)
        names = [s.name for s in scenarios]
        dup = next((n for i, n in enumerate(names) if n in names[:i]), None)
        if dup is not None:
            raise TuneError(f"SCENARIO: two scenarios are named {dup!r}; names must differ")
        teams = [s.name for s in scenarios if s.n_uavs > 1]
        if teams:
            raise TuneError(f"SCENARIO {teams[0]}: a team; uavqirl tune tunes one-UAV learners")
        return Runs(scenarios, tuple(self.formulations), tuple(range(self.seeds)),
                    self.episodes, self.every, self.rungs)

    def budget(self, runs: Runs) -> dict[str, int]:
        """Every learner's budget: trials x scenarios x formulations x seeds x episodes."""
        return {"trials": self.trials, "scenarios": len(runs.scenarios),
                "formulations": len(runs.formulations), "seeds": len(runs.seeds),
                "episodes": self.episodes, "checkpoint_every": self.every,
                "runs_per_trial": runs.count,
                "episodes_per_learner": self.trials * runs.count * self.episodes}


def study_name(prefix: str, algorithm: str) -> str:
    """The study of one learner: ``{prefix}/{algorithm}``."""
    return f"{prefix}/{algorithm}"


def base_params(algorithm: str, episodes: int) -> dict[str, Any]:
    """The defaults a trial starts from: the learner's own, annealing over the run."""
    cls = get_algorithm(algorithm)
    out: dict[str, Any] = {}
    if any(h.name == "anneal_episodes" for h in cls.hyperparameters):
        out["anneal_episodes"] = episodes
    return cls.resolve_hyperparameters(out)


def pruner_of(config: TuneConfig, algorithm: str) -> str:
    """The pruner of a learner's study: ``--pruner``, or ``none`` for a deep learner.

    A deep learner's trial trains each setting in one compiled call, so it can only be scored
    once it has trained (`uavqirl.studies.tuning.trials`).
    """
    return "none" if is_deep(algorithm) else config.pruner


def _digest(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


def definition(config: TuneConfig, algorithm: str, runs: Runs,
               space: Mapping[str, Dimension]) -> dict[str, Any]:
    """What a study is: resuming it with anything else is refused."""
    return {
        "algorithm": algorithm,
        "space": {k: {kk: vv for kk, vv in v.items() if vv is not None}
                  for k, v in describe(space).items()},
        "base": base_params(algorithm, config.episodes),
        "budget": config.budget(runs),
        "rungs": config.rungs,
        "scenarios": {s.name: _digest(s.to_toml()) for s in runs.scenarios},
        "formulations": list(runs.formulations),
        "seeds": list(runs.seeds),
        "objective": OBJECTIVE_TEXT,
        "pruner": pruner_text(pruner_of(config, algorithm), config.episodes),
        "sampler": f"TPE seed {config.sampler_seed}",
    }


# ---------------------------------------------------------------------------------------------
# One study's search
# ---------------------------------------------------------------------------------------------
class SurplusTrial(Exception):
    """A trial beyond the budget (others already finish it): failed, marked ``surplus``."""


@dataclass
class _Search:
    """Everything a worker needs to run trials of one study (picklable)."""

    config: TuneConfig
    algorithm: str
    runs: Runs
    worker: int = 0
    surplus: bool = False
    claimed_before: int = 0
    seen: dict[str, Any] | None = None

    def params(self, searched: Mapping[str, Any]) -> dict[str, Any]:
        full = {**base_params(self.algorithm, self.config.episodes), **searched}
        return get_algorithm(self.algorithm).resolve_hyperparameters(full)

    def objective(self, trial: optuna.Trial) -> float:
        # One read of the storage per trial: the budget check here, and what the callback
        # after the trial shows and stops on (`_stop_when_done`).
        others = [t for t in trial.study.get_trials(deepcopy=False) if t.number != trial.number]
        before = [t for t in others if t.number < trial.number
                  and (t.state in FINISHED or t.state in (TrialState.RUNNING, TrialState.WAITING))]
        self.claimed_before = len(before)
        self.seen = counts_of(others)
        if len(before) >= self.config.trials:
            trial.set_user_attr("surplus", True)
            self.surplus = True
            raise SurplusTrial
        clock = time.perf_counter()
        space = search_space(self.algorithm, self.config.episodes)
        searched = suggest(trial, space)  # kept with the result (`trial_searched`)
        # Optuna's own time inside the trial: the suggestions, then the reports and the
        # pruner's answers, which fall inside the runs' wall time (``in_runs``)
        optuna_s = [time.perf_counter() - clock, 0.0]

        pruner = pruner_of(self.config, self.algorithm)
        asks_from = _first_pruning_step(pruner, self.config.episodes)
        reported: list[float] = []
        completed = [t for t in others if t.state == TrialState.COMPLETE]

        def report(step: int, value: float) -> bool:
            if step < asks_from:  # the pruner cannot act here: no storage round trip
                return False
            clock = time.perf_counter()
            trial.report(value, step)
            reported.append(value)
            if pruner == "median":  # Optuna's rule on the trials read above
                prune = median_prunes(completed, step, reported, self.config.episodes)
            else:
                prune = trial.should_prune()
            optuna_s[1] += time.perf_counter() - clock
            return prune

        start = time.perf_counter()
        outcome = run_setting(self.algorithm, self.params(searched), self.runs, report)
        wall = time.perf_counter() - start
        trial.set_user_attr("result", {
            "searched": searched,
            "speed": None if math.isinf(outcome.speed) else outcome.speed, "wall_s": wall,
            "train_s": outcome.train_s, "episodes_played": outcome.episodes_played,
            "worker": self.worker, "optuna_s": optuna_s[0] + optuna_s[1],
            "optuna_in_runs_s": optuna_s[1]})
        if outcome.pruned:
            raise optuna.TrialPruned()
        return outcome.objective


def _first_pruning_step(pruner: str, episodes: int) -> float:
    """The first episode count at which the pruner can prune.

    Before it the trial neither reports to Optuna nor asks the pruner (a median pruner compares
    values at the same step only, so the earlier ones change nothing).
    """
    if pruner == "none":
        return math.inf
    if pruner == "median":
        return warmup_steps(episodes)
    return 0


def trial_searched(trial: optuna.trial.FrozenTrial) -> dict[str, Any]:
    """A finished trial's searched hyperparameters, decoded (``{}``: none recorded).

    Kept in its ``result`` (one storage write per trial fewer); a study made before kept them
    in the user attribute ``searched``.
    """
    found = trial_result(trial).get("searched", trial.user_attrs.get("searched"))
    return dict(found) if isinstance(found, Mapping) else {}


def trial_result(trial: optuna.trial.FrozenTrial) -> dict[str, Any]:
    """What a finished trial recorded (its user attribute ``result``), {} for one without.

    ``searched`` (`trial_searched`), ``speed`` (median greedy episodes to the threshold, None:
    never), ``wall_s`` (the runs' wall time), ``train_s``, ``episodes_played``, ``worker``,
    ``optuna_s`` (Optuna's time inside the trial: the suggestions, the reports and the pruner)
    and ``optuna_in_runs_s`` (the part of it inside ``wall_s``: the reports and the pruner).
    """
    return dict(trial.user_attrs.get("result") or {})


def _stop_when_done(search: _Search, progress: Callable[[optuna.Study, dict[str, Any]], None]
                    | None) -> Callable[[optuna.Study, optuna.trial.FrozenTrial], None]:
    """After each trial: show progress and stop once the budget is claimed, without a read.

    The counts are the trial's own read at its start (`_Search.objective`) plus its outcome;
    once the trials numbered before it that were finished, running or waiting and it make up
    the budget, this worker stops starting trials (`_optimize` then waits for the others).
    """
    def callback(study: optuna.Study, trial: optuna.trial.FrozenTrial) -> None:
        c = dict(search.seen or counts(study))
        if trial.state == TrialState.COMPLETE:
            c["complete"] += 1
            if trial.value is not None and (c["best"] is None or trial.value > c["best"]):
                c["best"] = trial.value
        elif trial.state == TrialState.PRUNED:
            c["pruned"] += 1
        elif trial.state == TrialState.FAIL:
            c["surplus" if trial.user_attrs.get("surplus") else "failed"] += 1
        if progress is not None:
            progress(study, c)
        if search.surplus or search.claimed_before + 1 >= search.config.trials \
                or c["failed"] > search.config.trials:
            study.stop()
    return callback


def _open(search: _Search, resume: bool) -> optuna.Study:
    """The study, its sampler seeded exactly where this one process makes it (repeatable)."""
    c = search.config
    storage = open_storage(c.storage_url, c.heartbeat_s, c.grace_s)
    space = search_space(search.algorithm, c.episodes)
    first = rung_ends(c.episodes, c.every, c.rungs)[0]
    study = open_study(storage, c.storage_url, study_name(c.study_prefix, search.algorithm),
                       definition(c, search.algorithm, search.runs, space), resume,
                       make_sampler(c.sampler_seed, exact=False, worker=search.worker,
                                    workers=c.workers),
                       make_pruner(pruner_of(c, search.algorithm), first, c.episodes))
    if c.workers == 1 and not study.get_trials(deepcopy=False) \
            and study.user_attrs.get("created_here") == os.getpid():
        study.sampler = make_sampler(c.sampler_seed, exact=True)
    return study


def _optimize(search: _Search, deadline: float | None,
              progress: Callable[[optuna.Study, dict[str, Any]], None] | None = None,
              study: optuna.Study | None = None) -> None:
    """Run trials of the study until its budget is finished (or the deadline passes).

    Past the deadline a trial starts only while the study has none finished or running, so
    every learner finishes at least one trial.

    Trials running elsewhere count towards the budget while their heartbeats beat; this
    worker waits for them rather than start trials beyond the budget.
    """
    trials = search.config.trials
    with quiet_optuna():
        if study is None:
            study = _open(search, resume=True)
        callbacks = [_stop_when_done(search, progress)]
        while True:
            c = counts(study)
            finished = c["complete"] + c["pruned"]
            if finished >= trials or c["failed"] > trials:
                return
            timeout = None if deadline is None else deadline - time.monotonic()
            optuna.storages.fail_stale_trials(study)
            c = counts(study)
            n_trials = None
            if timeout is not None and timeout <= 0:
                if c["complete"] + c["pruned"] or c["running"]:
                    return
                # past the deadline with nothing finished: one trial still runs, as Optuna's
                # own timeout allows, so that every learner has a winner and a set file
                timeout, n_trials = None, 1
            if c["running"] and c["running"] + finished >= trials and not c["waiting"]:
                time.sleep(min(1.0, search.config.heartbeat_s))
                if progress is not None:
                    progress(study, counts(study))
                continue
            search.surplus = False
            try:
                study.optimize(search.objective, n_trials=n_trials, timeout=timeout,
                               callbacks=callbacks, catch=(SurplusTrial,), gc_after_trial=False)
            except ValueError as err:
                if not str(err).startswith("Cannot tell a"):
                    raise
                # Two workers took the same queued trial (SQLite does not lock the queue
                # against a simultaneous take): the other told it; this copy's work is
                # dropped and the budget counts the trial once.


def _worker(search: _Search, deadline: float | None) -> None:
    """A worker process: its own sampler stream, the shared study.

    Worker i starts i x `STAGGER_S` seconds after the first, so that the defaults' queued
    trial is taken by one worker.
    """
    time.sleep(search.worker * STAGGER_S)
    _optimize(search, deadline)


def _enqueue_defaults(study: optuna.Study, algorithm: str, episodes: int) -> None:
    """A study this process just made starts with the learner's defaults as its first trial.

    Every learner spends one of its trials on its defaults (where they lie in the space), so
    that the winner on the search's runs is never worse than the defaults there; the held-back
    check then says whether the difference is more than the noise.
    """
    if study.get_trials(deepcopy=False) or study.user_attrs.get("created_here") != os.getpid():
        return
    space = search_space(algorithm, episodes)
    defaults = base_params(algorithm, episodes)
    if not all(d.contains(defaults[name]) for name, d in space.items()):
        return  # the defaults are not a point of the space: no such trial
    params = {d.key: d.encode(defaults[name]) for name, d in space.items()}
    study.enqueue_trial(params, user_attrs={"defaults": True})


def _wait_for_stale(study: optuna.Study, grace_s: float, say: Callable[[str], None]) -> None:
    """Before resuming: tell trials left running by a killed tune from live ones."""
    running = counts(study)["running"]
    if not running:
        return
    say(f"  {running} trial(s) marked running: waiting up to {grace_s:.0f} s for their "
        "heartbeats (a dead worker's trial is then run again)")
    end = time.monotonic() + grace_s + 1
    while time.monotonic() < end:
        optuna.storages.fail_stale_trials(study)
        if not counts(study)["running"]:
            return
        time.sleep(0.5)


def search(config: TuneConfig, algorithm: str, runs: Runs, say: Callable[[str], None],
           deadline: float | None) -> optuna.Study:
    """One learner's study, run to its budget; returns the study."""
    job = _Search(config, algorithm, runs)
    with quiet_optuna():
        study = _open(job, config.resume)
        _enqueue_defaults(study, algorithm, config.episodes)
        _wait_for_stale(study, config.grace_s, say)
    bar = Progress(algorithm, config.trials, enabled=config.progress)
    bar.update(study)
    try:
        if config.workers == 1:
            _optimize(job, deadline, bar.update, study)
        else:
            ctx = mp.get_context("spawn")
            procs = [ctx.Process(target=_worker, args=(replace(job, worker=i), deadline),
                                 daemon=True) for i in range(config.workers)]
            for p in procs:
                p.start()
            while any(p.is_alive() for p in procs):
                time.sleep(0.5)
                bar.update(study)
            for p in procs:
                p.join()
            bad = [p.exitcode for p in procs if p.exitcode]
            if bad:
                raise TuneError(f"--workers {config.workers}: a worker exited with status "
                                f"{bad[0]}")
            _optimize(job, deadline, bar.update)  # what dead workers left (nothing, usually)
    finally:
        bar.update(study)
        bar.close()
    return study


class Progress:
    """A one-line bar on stderr: trials finished of the budget, pruned, best so far.

    On a terminal it redraws as time passes; into a file (a log) only when a count changes.
    """

    def __init__(self, algorithm: str, total: int, enabled: bool) -> None:
        from tqdm import tqdm

        self.live = sys.stderr.isatty()
        self.shown: tuple[Any, ...] | None = None

        bar_class = type("_Bar", (tqdm,), {"monitor_interval": 0})
        self.bar = bar_class(total=total, desc=algorithm, unit="trial", file=sys.stderr,
                             disable=not enabled, dynamic_ncols=True,
                             bar_format="{desc}: {n_fmt}/{total_fmt} trials{postfix} |{bar}| "
                                        "elapsed {elapsed}, ETA {remaining}")

    def update(self, study: optuna.Study, c: dict[str, Any] | None = None) -> None:
        if self.bar.disable:
            return
        c = counts(study) if c is None else c
        done = min(self.bar.total, c["complete"] + c["pruned"])
        best = c["best"]
        if not self.live and self.shown == (done, c["pruned"], best):
            return
        first, self.shown = self.shown is None, (done, c["pruned"], best)
        self.bar.set_postfix_str(f"{c['pruned']} pruned, best "
                                 + ("-" if best is None else f"{best:.3f}"), refresh=False)
        if first and done:  # resumed: the rate and ETA count this run's trials
            self.bar.initial = done
        if done > self.bar.n:
            self.bar.n = done
        self.bar.refresh()

    def close(self) -> None:
        self.bar.close()


def best_trial(study: optuna.Study) -> optuna.trial.FrozenTrial | None:
    """The winner among the complete trials by the tie rule (None: none complete)."""
    done = [t for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
            if t.value is not None]
    if not done:
        return None
    speeds = [trial_result(t).get("speed") for t in done]
    scores = [(float(t.value or 0.0), math.inf if v is None else float(v))
              for t, v in zip(done, speeds, strict=True)]
    return done[best(scores)]


def scores_of(records: Sequence[Mapping[str, Any]]) -> list[RunScore]:
    """`RunScore` objects from their plain form (user attributes)."""
    return [RunScore(r["scenario"], r["formulation"], int(r["seed"]), float(r["quality"]),
                     r["greedy_episodes"], bool(r["arrived"])) for r in records]


__all__ += ["StudyError", "scores_of", "search", "trial_result", "trial_searched"]
