"""The Optuna side of a tune: storages, studies, their definitions, samplers and pruners.

Each learner's search is one Optuna study, ``{study}/{learner}``, in one storage (default a
SQLite file; any URL Optuna's `optuna.storages.RDBStorage` accepts: ``sqlite:///FILE``,
``postgresql://USER:PASSWORD@HOST/DB``, ``mysql://...``). Storages run with heartbeats
(`HEARTBEAT_S`, `GRACE_S`): a trial whose worker stopped beating for longer than the grace period
is failed and run again (`optuna.storages.RetryFailedTrialCallback`), so a killed tune or a dead
worker's trial is told from a live one's.

A study records its **definition** (user attribute ``definition``: the learner, search space,
budget, scenarios, objective, pruner and sampler seed); `open_study` refuses to resume a study
with another definition, naming the first key that differs.
"""

from __future__ import annotations

import math
import os
import time
import warnings
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from typing import Any

import numpy as np
import optuna
from optuna.trial import TrialState

__all__ = [
    "FINISHED",
    "GRACE_S",
    "HEARTBEAT_S",
    "PRUNERS",
    "StudyError",
    "counts",
    "counts_of",
    "definition_difference",
    "make_pruner",
    "make_sampler",
    "median_prunes",
    "open_storage",
    "open_study",
    "pruner_text",
    "quiet_optuna",
    "warmup_steps",
]

HEARTBEAT_S = 5
"""Seconds between a running trial's heartbeats."""
GRACE_S = 15
"""A running trial whose last heartbeat is older than this is taken for dead."""
PRUNERS = ("median", "halving", "none")
SCHEMA_RACE_TRIES = 3
"""Times a storage is opened when another process is creating its tables at once."""
FINISHED = (TrialState.COMPLETE, TrialState.PRUNED)
"""The states a trial counts towards ``--trials`` in."""
STARTUP_TRIALS = 10
"""The median pruner compares only after this many finished trials (TPE's own start-up)."""


class StudyError(ValueError):
    """A storage that cannot be opened, a study that exists or differs: one line."""


@contextmanager
def quiet_optuna() -> Iterator[None]:
    """Optuna's experimental and deprecation warnings and its info logging silenced.

    By name (`optuna.exceptions.ExperimentalWarning`, FutureWarning, DeprecationWarning from
    optuna), inside this block only: the package's own warnings stay errors in the tests.
    """
    level = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(optuna.logging.ERROR)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        warnings.filterwarnings("ignore", category=FutureWarning, module="optuna")
        warnings.filterwarnings("ignore", category=DeprecationWarning, module="optuna")
        try:
            yield
        finally:
            optuna.logging.set_verbosity(level)


def open_storage(url: str, heartbeat_s: float = HEARTBEAT_S, grace_s: float = GRACE_S
                 ) -> optuna.storages.RDBStorage:
    """The storage at ``url``, with heartbeats; `StudyError` (one line) if it cannot open.

    Two processes that open a new database together both create its tables, and one of them
    loses that race (a unique version row, or a table that already exists): it opens the
    storage again, which then finds the tables made.
    """
    import sqlalchemy.exc

    for attempt in range(SCHEMA_RACE_TRIES):
        try:
            with quiet_optuna():
                storage = optuna.storages.RDBStorage(
                    url, heartbeat_interval=int(max(1, heartbeat_s)),
                    grace_period=int(max(2, grace_s)),
                    failed_trial_callback=_retry_callback()(max_retry=3),
                    engine_kwargs={"pool_pre_ping": True})
                if url.startswith("sqlite"):
                    _write_ahead(storage)
                return storage
        except (sqlalchemy.exc.IntegrityError, sqlalchemy.exc.OperationalError) as err:
            lost_race = isinstance(err, sqlalchemy.exc.IntegrityError) \
                or "already exists" in str(err)
            if not lost_race or attempt + 1 == SCHEMA_RACE_TRIES:
                raise _cannot_open(url, err) from None
            time.sleep(0.5)
        except Exception as err:  # SQLAlchemy's and the drivers' errors: say so in one line
            raise _cannot_open(url, err) from None
    raise AssertionError("unreachable")  # pragma: no cover


def _cannot_open(url: str, err: Exception) -> StudyError:
    text = " ".join(str(err).split())[:200]
    return StudyError(f"--storage {url}: cannot open it ({type(err).__name__}: {text})")


def _write_ahead(storage: optuna.storages.RDBStorage) -> None:
    """SQLite in write-ahead-log mode, synchronised at checkpoints (``synchronous = NORMAL``).

    A trial makes a few dozen small commits (its intermediate values, its result); each of
    SQLite's default full syncs costs milliseconds, more than a short trial's training. In WAL
    mode a killed process loses nothing committed (only a power cut can lose the last
    commits), and readers do not block the writer (several workers on one file).
    """
    import sqlalchemy

    def pragmas(connection: Any, _record: Any) -> None:
        cursor = connection.cursor()
        cursor.execute("PRAGMA journal_mode=WAL")
        cursor.execute("PRAGMA synchronous=NORMAL")
        cursor.close()

    sqlalchemy.event.listen(storage.engine, "connect", pragmas)
    storage.engine.dispose()  # the connections made so far: without the pragmas


def _retry_callback() -> Any:
    """Optuna's callback that runs a stale trial again (renamed in Optuna 4.9)."""
    new = getattr(optuna.storages, "RetryHeartbeatStaleTrialCallback", None)
    return new if new is not None else optuna.storages.RetryFailedTrialCallback


def definition_difference(stored: Mapping[str, Any], wanted: Mapping[str, Any],
                          where: str = "") -> str | None:
    """The first key (dotted) whose value differs between two definitions, with both values."""
    for key in sorted(set(stored) | set(wanted)):
        a, b = stored.get(key), wanted.get(key)
        if isinstance(a, Mapping) and isinstance(b, Mapping):
            inner = definition_difference(a, b, f"{where}{key}.")
            if inner is not None:
                return inner
        elif a != b:
            return f"{where}{key} = {_short(a)} there, {_short(b)} now"
    return None


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def make_sampler(seed: int, *, exact: bool, worker: int = 0, workers: int = 1
                 ) -> optuna.samplers.BaseSampler:
    """Optuna's TPE sampler (several workers: with the constant liar).

    ``exact``: seeded ``seed`` itself, for one process that makes the study (so that such a
    tune is repeatable); otherwise (a resumed study, several workers or processes) seeded from
    ``seed``, the worker's index and the process id, so that no two workers draw the same
    settings.
    """
    if not exact:
        seed = int(np.random.SeedSequence([seed, worker, os.getpid()]).generate_state(1)[0])
    with quiet_optuna():
        return optuna.samplers.TPESampler(seed=seed, constant_liar=workers > 1)


def warmup_steps(episodes: int) -> int:
    """The median pruner's warm-up: no trial is pruned before half of its episodes.

    A learner's greedy flight often arrives late.
    """
    return episodes // 2


def median_prunes(completed: list[optuna.trial.FrozenTrial], step: int,
                  reported: list[float], episodes: int) -> bool:
    """Whether the median pruner (`make_pruner`'s) prunes a trial at ``step``.

    Optuna's `optuna.pruners.MedianPruner` rule (maximising), decided on trials already read:
    no pruning before `STARTUP_TRIALS` complete trials or the warm-up (`warmup_steps`); else
    prune when the best of the trial's ``reported`` values is below the median of the complete
    trials' values at the same step (none there: no pruning). The tuner decides it on the read
    each trial makes at its start, which saves the pruner's own storage reads (a trial that
    completes meanwhile counts from the next trial on).
    """
    if len(completed) < STARTUP_TRIALS or step < warmup_steps(episodes) or not reported:
        return False
    best = max(reported)
    if math.isnan(best):
        return True
    values = np.array([t.intermediate_values[step] for t in completed
                       if step in t.intermediate_values], dtype=float)
    if not len(values) or np.isnan(values).all():
        return False
    return bool(best < float(np.nanpercentile(values, 50)))


def pruner_text(name: str, episodes: int) -> str:
    """The pruner and its settings in words (a study's definition and the summary)."""
    if name == "median":
        return (f"median (after {STARTUP_TRIALS} finished trials, from episode "
                f"{warmup_steps(episodes)} of {episodes})")
    if name == "halving":
        return "successive halving (from the first checkpoint group, keeping a third)"
    return "none"


def make_pruner(name: str, first_rung: int, episodes: int) -> optuna.pruners.BasePruner:
    """The pruner of ``--pruner``.

    ``median``: below the median of earlier trials at the same checkpoint group (after
    `STARTUP_TRIALS` trials and half of the episodes); ``halving``: successive halving from
    the first group, keeping a third; ``none``: never.
    """
    if name == "median":
        return optuna.pruners.MedianPruner(n_startup_trials=STARTUP_TRIALS,
                                           n_warmup_steps=warmup_steps(episodes))
    if name == "halving":
        return optuna.pruners.SuccessiveHalvingPruner(min_resource=first_rung,
                                                      reduction_factor=3)
    if name == "none":
        return optuna.pruners.NopPruner()
    raise StudyError(f"--pruner {name}: one of {', '.join(PRUNERS)}")


def open_study(storage: optuna.storages.BaseStorage, url: str, name: str,
               definition: Mapping[str, Any], resume: bool,
               sampler: optuna.samplers.BaseSampler, pruner: optuna.pruners.BasePruner
               ) -> optuna.Study:
    """The study ``name``: made (recording ``definition``), or resumed after the check.

    Without ``resume`` an existing study is refused; with it a missing one is made, and one
    with another definition is refused, naming what differs.
    """
    with quiet_optuna():
        names = {s.study_name for s in optuna.get_all_study_summaries(storage)}
        if name in names:
            if not resume:
                raise StudyError(f"--study: {name} already exists in {url}; add --resume to "
                                 "continue it, or name another study")
            study = optuna.load_study(study_name=name, storage=storage, sampler=sampler,
                                      pruner=pruner)
            stored = study.user_attrs.get("definition", {})
            differs = definition_difference(stored, definition)
            if differs is not None:
                raise StudyError(f"--resume: study {name} in {url} was made with another "
                                 f"definition: {differs}")
            return study
        try:
            study = optuna.create_study(study_name=name, storage=storage, sampler=sampler,
                                        pruner=pruner, direction="maximize")
        except optuna.exceptions.DuplicatedStudyError:  # another process made it just now
            if not resume:
                raise StudyError(f"--study: {name} already exists in {url}; add --resume to "
                                 "continue it, or name another study") from None
            return open_study(storage, url, name, definition, resume, sampler, pruner)
        study.set_user_attr("definition", dict(definition))
        study.set_user_attr("created_here", os.getpid())
        return study


def counts(study: optuna.Study) -> dict[str, Any]:
    """`counts_of` the study's trials, from one read of the storage."""
    return counts_of(study.get_trials(deepcopy=False))


def counts_of(trials: list[optuna.trial.FrozenTrial]) -> dict[str, Any]:
    """Trials by state, and the best value.

    Complete, pruned, failed (surplus trials apart), running, waiting; ``best``: the largest
    complete value (None: none).
    """
    out: dict[str, Any] = {"complete": 0, "pruned": 0, "failed": 0, "running": 0,
                           "waiting": 0, "surplus": 0, "best": None}
    names = {TrialState.COMPLETE: "complete", TrialState.PRUNED: "pruned",
             TrialState.FAIL: "failed", TrialState.RUNNING: "running",
             TrialState.WAITING: "waiting"}
    for t in trials:
        if t.state == TrialState.FAIL and t.user_attrs.get("surplus"):
            out["surplus"] += 1
        elif t.state in names:
            out[names[t.state]] += 1
        if t.state == TrialState.COMPLETE and t.value is not None \
                and (out["best"] is None or t.value > out["best"]):
            out["best"] = t.value
    return out
