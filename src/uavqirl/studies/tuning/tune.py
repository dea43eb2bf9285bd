"""`uavqirl tune`: search each learner's hyperparameters with an equal budget, then finish.

`tune` runs a `uavqirl.studies.tuning.engine.TuneConfig`: each learner's study
(`uavqirl.studies.tuning.engine.search`), then the winners, the held-back check and the files
(`uavqirl.studies.tuning.results.finish`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import optuna

from uavqirl.agents import is_deep
from uavqirl.model.numbers import counted, format_number
from uavqirl.studies.suites import resolve_scenario
from uavqirl.studies.tuning.engine import TuneConfig, search, study_name
from uavqirl.studies.tuning.results import finish
from uavqirl.studies.tuning.space import search_space
from uavqirl.studies.tuning.studies import open_storage, quiet_optuna
from uavqirl.studies.tuning.trials import Runs

__all__ = ["tune"]


def tune(config: TuneConfig, say: Callable[[str], None] = print) -> dict[str, Any]:
    """Run the tune; returns its summary (also in the set file's provenance).

    See the module docstring. ``say`` prints the budget and what is done.
    """
    runs = config.runs()
    holdout = tuple(resolve_scenario(s).scenario for s in config.holdout)
    for a in config.algorithms:
        search_space(a, config.episodes)  # refuse a learner with nothing to search, up front
    if config.storage is None:  # the default SQLite file lives beside the set file
        Path(config.out).resolve().parent.mkdir(parents=True, exist_ok=True)
    with quiet_optuna():
        open_storage(config.storage_url, config.heartbeat_s, config.grace_s)  # opens, or says
    budget = config.budget(runs)
    say(f"tune: {', '.join(config.algorithms)} on {', '.join(s.name for s in runs.scenarios)} "
        f"({', '.join(runs.formulations)})")
    say(f"  budget per learner (equal): {counted(config.trials, 'trial')} x "
        f"{counted(budget['scenarios'], 'scenario')} x "
        f"{counted(budget['formulations'], 'formulation')} x {counted(budget['seeds'], 'seed')} x "
        f"{format_number(config.episodes)} episodes = "
        f"{format_number(budget['episodes_per_learner'])} episodes; checkpoints every "
        f"{config.every}, {config.rungs} groups for the {config.pruner} pruner")
    deep = [a for a in config.algorithms if is_deep(a)]
    if deep:
        say(f"  {', '.join(deep)}: each setting's seeds train in one compiled call, so these "
            "trials run whole (not pruned); a budget episode is the learner's "
            "steps_per_episode env steps (0: the flight's step limit)")
    say(f"  storage {config.storage_url}, studies {study_name(config.study_prefix, '*')}")
    deadline = None if config.timeout is None else time.monotonic() + config.timeout
    studies: dict[str, optuna.Study] = {}
    for algorithm in config.algorithms:
        start = time.perf_counter()
        try:
            studies[algorithm] = search(config, algorithm, runs, say, deadline)
        finally:  # the search's wall time, over every session that ran it, failed ones too
            elapsed = time.perf_counter() - start
            _add_search_time(config, algorithm, runs, elapsed)
        say(f"  {algorithm}: searched in {elapsed:.0f} s")
    return finish(config, runs, holdout, studies, say)


def _add_search_time(config: TuneConfig, algorithm: str, runs: Runs, seconds: float) -> None:
    """Add ``seconds`` to the study's ``search_s`` (where the study exists)."""
    with quiet_optuna():
        try:
            study = optuna.load_study(study_name=study_name(config.study_prefix, algorithm),
                                      storage=open_storage(config.storage_url,
                                                           config.heartbeat_s, config.grace_s))
        except (KeyError, ValueError):
            return
        study.set_user_attr("search_s", float(study.user_attrs.get("search_s", 0.0)) + seconds)
