"""What a tune gives after its search: the winners, the defaults, the held-back check, the file.

`finish` (called by `uavqirl.studies.tuning.engine.tune`) takes each learner's study and:

- picks the winner among its complete trials by the tie rule (`engine.best_trial`);
- reads the defaults' objective on the search's runs from the study's first trial (the
  defaults, queued when the study is made), or runs them once where that trial is missing or
  was pruned (kept in the study's user attribute ``defaults``);
- runs the winner and the defaults on the held-back seeds (`engine.HOLDOUT_FIRST_SEED` on) of
  the held-back scenarios, or of the search's scenarios where none are given, and compares them
  by `uavqirl.studies.tuning.objective.compare` (kept in ``heldout``, keyed by the winner and
  the held-back runs);
- writes the hyperparameter-set file (`uavqirl.agents.hyperparameter_sets`), atomically, with
  the summary as its provenance, and the report where asked.
"""

from __future__ import annotations

import datetime as _dt
import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import optuna

from uavqirl.agents.hyperparameter_sets import set_to_toml
from uavqirl.experiments.storage.atomic import atomic_write_text
from uavqirl.model.scenarios.scenario import Scenario
from uavqirl.studies.tuning.engine import (
    HOLDOUT_FIRST_SEED,
    TuneConfig,
    TuneError,
    base_params,
    best_trial,
    pruner_of,
    study_name,
    trial_result,
    trial_searched,
)
from uavqirl.studies.tuning.objective import OBJECTIVE_TEXT, compare
from uavqirl.studies.tuning.space import describe, search_space
from uavqirl.studies.tuning.studies import counts, pruner_text, quiet_optuna
from uavqirl.studies.tuning.trials import Runs, run_setting
from uavqirl.version import __version__

__all__ = ["finish", "plain"]


def plain(value: Any) -> Any:
    """``value`` as TOML can hold it: None dropped, tuples as lists, infinities as text."""
    if isinstance(value, Mapping):
        return {str(k): plain(v) for k, v in value.items() if v is not None}
    if isinstance(value, list | tuple):
        return [plain(v) for v in value if v is not None]
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return value


def _defaults_value(study: optuna.Study, algorithm: str, runs: Runs,
                    episodes: int) -> dict[str, Any]:
    cached = study.user_attrs.get("defaults")
    if cached is not None:
        return dict(cached)
    for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)):
        if t.user_attrs.get("defaults") and t.value is not None:  # the first trial: the same
            return {"objective": t.value, "speed": trial_result(t).get("speed")}
    out = run_setting(algorithm, base_params(algorithm, episodes), runs)
    value = {"objective": out.objective,
             "speed": None if math.isinf(out.speed) else out.speed}
    study.set_user_attr("defaults", value)
    return value


def _heldout(study: optuna.Study, algorithm: str, trial: optuna.trial.FrozenTrial,
             runs: Runs, holdout: Sequence[Scenario], config: TuneConfig,
             say: Callable[[str], None]) -> dict[str, Any] | None:
    if config.holdout_seeds == 0:
        return None
    seeds = tuple(range(HOLDOUT_FIRST_SEED, HOLDOUT_FIRST_SEED + config.holdout_seeds))
    held = (runs.with_scenarios(holdout) if holdout else runs).with_seeds(seeds)
    key = {"trial": trial.number, "seeds": [seeds[0], len(seeds)],
           "scenarios": sorted(s.name for s in held.scenarios)}
    cached = study.user_attrs.get("heldout")
    if cached is not None and cached.get("key") == key:
        return dict(cached["result"])
    default_params = base_params(algorithm, config.episodes)
    cls_params = {**default_params, **trial_searched(trial)}
    same = cls_params == default_params  # the winner is the defaults: its runs are theirs
    say(f"  {algorithm}: held-back check, {held.count} runs "
        + ("of the winner, the defaults" if same else "each for the winner and the defaults"))
    tuned = run_setting(algorithm, cls_params, held)
    defaults = tuned if same else run_setting(algorithm, default_params, held)
    result = {**compare(tuned.runs, defaults.runs), "seeds": list(seeds),
              "scenarios": [s.name for s in held.scenarios]}
    study.set_user_attr("heldout", {"key": key, "result": result})
    return result


def finish(config: TuneConfig, runs: Runs, holdout: Sequence[Scenario],
           studies: Mapping[str, optuna.Study], say: Callable[[str], None]) -> dict[str, Any]:
    """The summary of a searched tune; writes the set file and the report (see the module)."""
    summary: dict[str, Any] = {
        "command": config.command, "package_version": __version__,
        "created": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "scenarios": [s.name for s in runs.scenarios],
        "holdout_scenarios": [s.name for s in holdout],
        "formulations": list(runs.formulations),
        "sampler": f"Optuna TPE, seed {config.sampler_seed}",
        "pruner": pruner_text(config.pruner, config.episodes), "objective": OBJECTIVE_TEXT,
        "budget": config.budget(runs), "storage": config.storage_url,
        "space": {a: describe(search_space(a, config.episodes)) for a in studies},
        "learners": {},
    }
    values: dict[str, dict[str, Any]] = {}
    with quiet_optuna():
        for algorithm, study in studies.items():
            c = counts(study)
            finished = c["complete"] + c["pruned"]
            if finished < config.trials:
                say(f"  {algorithm}: {finished} of {config.trials} trials finished (stopped by "
                    "--timeout); uavqirl tune ... --resume continues the study")
            trial = best_trial(study)
            space = search_space(algorithm, config.episodes)
            defaults = base_params(algorithm, config.episodes)
            entry: dict[str, Any] = {
                "study": study_name(config.study_prefix, algorithm),
                "trials": {"complete": c["complete"], "pruned": c["pruned"],
                           "failed": c["failed"]},
                "wall_s": float(study.user_attrs.get("search_s", 0.0)),
                "trials_s": sum(float(trial_result(t).get("wall_s", 0.0))
                                for t in study.get_trials(deepcopy=False)),
                "defaults": {k: defaults[k] for k in space},
                "pruner": pruner_text(pruner_of(config, algorithm), config.episodes),
                "best": None, "heldout": None,
            }
            entry["defaults_value"] = _defaults_value(study, algorithm, runs,
                                                      config.episodes)["objective"]
            if trial is not None:
                searched = trial_searched(trial)
                entry["best"] = {"trial": trial.number, "value": trial.value,
                                 "speed": trial_result(trial).get("speed"),
                                 "hyperparameters": searched}
                entry["heldout"] = _heldout(study, algorithm, trial, runs, holdout, config,
                                            say)
                values[algorithm] = searched
            summary["learners"][algorithm] = entry
            _say_learner(algorithm, entry, say)
    if not values:  # every trial failed: there is no winner to write
        raise TuneError(f"no learner completed a trial (see the studies in "
                        f"{config.storage_url}): {config.out} not written")
    out = Path(config.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    name = config.set_name or out.stem
    atomic_write_text(out, set_to_toml(name, values, plain(summary)))
    say(f"  wrote {out}")
    if config.report is not None:
        from uavqirl.studies.tuning.report import write_report

        with quiet_optuna():
            written = write_report(config.report, studies, summary)
        say(f"  wrote {len(written)} files into {config.report}")
    return summary


def _say_learner(algorithm: str, entry: Mapping[str, Any], say: Callable[[str], None]) -> None:
    b, h = entry["best"], entry["heldout"]
    if b is None:
        say(f"  {algorithm}: no trial completed")
        return
    text = ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                     for k, v in b["hyperparameters"].items())
    say(f"  {algorithm}: best trial {b['trial']}, objective {b['value']:.3f} (defaults "
        f"{entry['defaults_value']:.3f}): {text}")
    if h is not None:
        lo, hi = h["interval"]
        say(f"    held back ({len(h['seeds'])} seeds on {', '.join(h['scenarios'])}): tuned "
            f"{h['tuned']:.3f}, defaults {h['defaults']:.3f}, difference {h['difference']:+.3f} "
            f"[{lo:+.3f}, {hi:+.3f}]: {h['verdict']}")
