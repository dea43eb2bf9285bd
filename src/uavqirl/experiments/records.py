"""What a run's record holds beside its training.

The keys it opens with (`spec_keys`), its four convergence figures (`CONVERGENCE_KEYS`,
`convergence_figures`, `with_convergence` for a record written before them) and a team run's
own keys (`TEAM_RECORD_KEYS`, `BOUND_KEYS`; `uavqirl.experiments.team_runs`). The lowest file
of the runs: `uavqirl.experiments.runs` (one-UAV runs, which re-exports these names),
`uavqirl.experiments.team_runs` and the store (`uavqirl.experiments.storage.store`) read it.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from uavqirl.model import objectives

if TYPE_CHECKING:
    from uavqirl.experiments.runs import RunSpec

__all__ = ["BOUND_KEYS", "CONVERGENCE_KEYS", "TEAM_RECORD_KEYS", "TEAM_SERIES_KEYS",
           "convergence_figures", "spec_keys", "with_convergence"]


CONVERGENCE_KEYS = ("greedy_episodes", "greedy_sustained_episodes", "behaviour_episodes",
                    "behaviour_sustained_episodes")
"""A run's convergence figures at its threshold (`convergence_figures`), each None if never."""

BOUND_KEYS = ("lower_bound", "return_over_lower_bound", "gap")
"""A team run's figures against the certified interval (`uavqirl.experiments.team_runs`); a
record written before them lacks them (read as null)."""
TEAM_SERIES_KEYS = ("uav_steps", "serving")
"""A team run's per-step keys: how many of ``trajectory``'s cells are each UAV's, and who
served whom (the results listing gives them with its series only)."""
TEAM_RECORD_KEYS = ("n_uavs", "observation", "uav_steps", "uav_arrived", "uav_failed",
                    "serving", *BOUND_KEYS)
"""The keys a team run's record has beside a one-UAV record's (`uavqirl.experiments.team_runs`)."""


def convergence_figures(checkpoints: Iterable[Mapping[str, Any]] | None,
                        returns: Iterable[float] | None, optimum_return: float | None,
                        threshold: float) -> dict[str, int | None]:
    """The four `CONVERGENCE_KEYS` of a run (`uavqirl.model.objectives` defines each).

    From its checkpoints (``episode`` and ``quality``, in episode order), its behaviour
    returns (one per episode, from episode 1) and its exact optimum return. Where the
    checkpoints are None the greedy figures are None; where the returns or the optimum are,
    the behaviour figures are.
    """
    out: dict[str, int | None] = dict.fromkeys(CONVERGENCE_KEYS)
    if checkpoints is not None:
        cps = list(checkpoints)
        episodes = [int(cp["episode"]) for cp in cps]
        qualities = [float(cp["quality"]) for cp in cps]
        out["greedy_episodes"] = objectives.greedy_episodes(episodes, qualities, threshold)
        out["greedy_sustained_episodes"] = objectives.greedy_sustained_episodes(
            episodes, qualities, threshold)
    if returns is not None and optimum_return is not None:
        r = np.asarray(list(returns), dtype=np.float64)
        out["behaviour_episodes"] = objectives.behaviour_episodes(r, optimum_return, threshold)
        out["behaviour_sustained_episodes"] = objectives.behaviour_sustained_episodes(
            r, optimum_return, threshold)
    return out


def with_convergence(record: dict[str, Any]) -> dict[str, Any]:
    """``record`` with any `CONVERGENCE_KEYS` it lacks computed (a record written before them).

    Computed from what the record holds: the greedy figures from its ``checkpoints`` and
    ``threshold``, the behaviour figures from its ``curves``' returns, ``optimum_return`` and
    ``threshold``; None where it lacks what a figure needs. Changes ``record`` in place and
    returns it; a record with all four keys is left as it is.
    """
    if all(k in record for k in CONVERGENCE_KEYS):
        return record
    threshold = record.get("threshold")
    curves = record.get("curves")
    returns = curves.get("return") if isinstance(curves, Mapping) else None
    figures: dict[str, int | None] = dict.fromkeys(CONVERGENCE_KEYS)
    if isinstance(threshold, int | float) and not isinstance(threshold, bool):
        optimum = record.get("optimum_return")
        figures = convergence_figures(
            record.get("checkpoints"), returns,
            float(optimum) if isinstance(optimum, int | float) else None, float(threshold))
    for k in CONVERGENCE_KEYS:
        record.setdefault(k, figures[k])
    return record


def spec_keys(spec: RunSpec, hyperparameters: Mapping[str, Any]) -> dict[str, Any]:
    """The keys a run's record opens with: what names the run (one-UAV and team runs alike)."""
    return {"run_id": spec.run_id, "algorithm": spec.algorithm, "scenario": spec.scenario.name,
            "scenario_path": spec.scenario_path, "formulation": spec.formulation,
            "seed": spec.seed, "episodes": spec.episodes,
            "hyperparameters": dict(hyperparameters)}
