"""Equal env-step budgets in a reproduction: each deep learner gets the tabular runs' steps.

The tabular learners count their budget in episodes, the deep ones (`uavqirl.agents.deep`) in
env steps: ``episodes`` x ``steps_per_episode``. Where a reproduction runs both, a deep run's
``steps_per_episode`` is the **mean training-episode length of the tabular runs of its
setting** (scenario, formulation, hyperparameter set): their env steps summed over every
tabular learner and seed, over their episodes summed, rounded half up to an integer (at least
1). So a deep run plays, up to that rounding, the env steps of the mean tabular run of its
setting, and its checkpoints fall at the same budget episodes as theirs. A set that gives a
deep learner's ``steps_per_episode`` explicitly (not 0) keeps it; a reproduction with no
tabular learner keeps the default (the step budget floor(E/T) per episode).

The budgets depend on the tabular runs, so a reproduction runs those first
(`uavqirl.studies.reproduce.reproduce`), reads their lengths from the results directory and
then runs the deep ones; `step_budgets` is the one place the rule is computed, and the
results' ``meta.json`` records what it gave (``step_budgets``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

from uavqirl.agents import is_deep
from uavqirl.experiments.runs import RunSpec

__all__ = ["SettingKey", "apply_step_budgets", "needs_step_budgets", "setting_key",
           "step_budgets"]

SettingKey = tuple[str, str, str]
"""A setting of a reproduction: (scenario, formulation, hyperparameter set's label)."""

TunedRuns = Sequence[tuple[str, RunSpec]]
"""A reproduction's runs, each with its set's label (`ReproduceConfig.tuned_runs`)."""


def setting_key(label: str, spec: RunSpec) -> SettingKey:
    """The setting of a run under the set labelled ``label``."""
    return (spec.scenario.name, spec.formulation, label)


def _takes_budget(spec: RunSpec) -> bool:
    """Whether a deep run's ``steps_per_episode`` is left to the rule (its default 0)."""
    return is_deep(spec.algorithm) and int(spec.hyperparameters.get("steps_per_episode", 0)) == 0


def needs_step_budgets(runs: TunedRuns) -> bool:
    """Whether the runs mix deep learners left to the rule with tabular learners."""
    return (any(_takes_budget(s) for _, s in runs)
            and any(not is_deep(s.algorithm) for _, s in runs))


def step_budgets(runs: TunedRuns, records: Mapping[str, Mapping[str, Any]]
                 ) -> dict[SettingKey, int]:
    """Each setting's ``steps_per_episode``: its tabular runs' mean episode length (module doc).

    ``records``: the finished run records by run id (`finished_runs`); every tabular run of
    ``runs`` must be among them (RuntimeError naming the first missing one). A run that two
    sets share counts once under each.
    """
    totals: dict[SettingKey, tuple[int, int]] = {}
    for label, spec in runs:
        if is_deep(spec.algorithm):
            continue
        record = records.get(spec.run_id)
        if record is None:
            raise RuntimeError(f"run {spec.run_id} ({spec.algorithm}, {spec.scenario.name}, "
                               f"{spec.formulation}, seed {spec.seed}) is not finished: the "
                               "deep runs' budgets need every tabular run first")
        lengths = record["curves"]["length"]
        key = setting_key(label, spec)
        steps, episodes = totals.get(key, (0, 0))
        totals[key] = (steps + int(sum(lengths)), episodes + len(lengths))
    return {key: max(1, (2 * steps + episodes) // (2 * episodes))  # round half up
            for key, (steps, episodes) in totals.items() if episodes}


def apply_step_budgets(runs: TunedRuns, budgets: Mapping[SettingKey, int]
                       ) -> list[tuple[str, RunSpec]]:
    """``runs`` with every deep run left to the rule given its setting's budget.

    A deep run whose setting has no budget (no tabular run in it) is kept as it is.
    """
    out = []
    for label, spec in runs:
        key = setting_key(label, spec)
        if _takes_budget(spec) and key in budgets:
            params = tuple((k, budgets[key] if k == "steps_per_episode" else v)
                           for k, v in spec.params)
            spec = dataclasses.replace(spec, params=params)
        out.append((label, spec))
    return out
