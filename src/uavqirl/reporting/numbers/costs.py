"""What reaching the threshold cost each run, in env steps and seconds (`cost_table`).

Tabular and deep learners count their budgets in different units (episodes; env steps), so a
comparison of the two states the cost in both units beside the episodes:

- **env steps to theta**: the env steps the run had taken when its greedy quality first reached
  theta (the ``greedy`` metric's checkpoint, `uavqirl.model.objectives.greedy_episodes`): for a
  tabular run its training episodes' lengths summed through that checkpoint's episode; for a
  deep run the checkpoint's budget episodes times its ``steps_per_episode`` (its checkpoints
  fall on whole training iterations, so this is within half a budget episode of its env
  steps). +inf where the run never reached theta.
- **env steps** of the run: the same sums over the whole run.
- **seconds to theta**: the run's learning wall time (``wall_s``, compilation excluded) times
  env steps to theta over env steps: the time at the checkpoint, taking every env step of a
  run to cost the same (the compiled learners' work per step is constant: a tabular update per
  step; a deep learner's gradient steps fall every fixed number of env steps). A deep run's
  ``wall_s`` is its vmapped call's time shared equally among the seeds trained in it.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import pandas as pd

from uavqirl.agents import is_deep
from uavqirl.model import objectives
from uavqirl.model.scenarios.scenario import Scenario

__all__ = ["COST_COLUMNS", "cost_table"]

COST_COLUMNS = ("env_steps", "steps_per_episode", "greedy_episodes", "steps_to_theta",
                "seconds_to_theta")
"""The columns `cost_table` adds to a run's keys."""

_KEYS = ("algorithm", "scenario", "formulation", "tuning", "seed")


def _params(value: Any) -> dict[str, Any]:
    if isinstance(value, str):
        return dict(json.loads(value))
    return dict(value) if isinstance(value, Mapping) else {}


def cost_table(runs: pd.DataFrame, episodes: pd.DataFrame, checkpoints: pd.DataFrame,
               scenarios: Mapping[str, Scenario], threshold: float) -> pd.DataFrame:
    """One row per run: its keys and `COST_COLUMNS` (module docstring), at ``threshold``.

    ``runs``, ``episodes``, ``checkpoints``: a reproduction's tables (a missing ``tuning``
    column reads as one set); ``scenarios``: by name, for a deep run whose
    ``steps_per_episode`` is 0 (the scenario's step budget). ``steps_per_episode`` is the
    tabular runs' mean episode length for a tabular run.
    """
    keys = [k for k in _KEYS if k in runs.columns]
    lengths = {tuple(k): np.cumsum(g.sort_values("episode")["length"].to_numpy(np.int64))
               for k, g in episodes.groupby(keys, sort=False)} if len(episodes) else {}
    cps = {tuple(k): g.sort_values("episode", kind="stable")
           for k, g in checkpoints.groupby(keys, sort=False)} if len(checkpoints) else {}
    rows = []
    for _, run in runs.iterrows():
        key = tuple(run[k] for k in keys)
        mine = cps.get(key)
        hit = None if mine is None else objectives.greedy_episodes(
            mine["episode"].to_numpy(np.int64), mine["quality"].astype(float).to_numpy(),
            threshold)
        first = math.inf if hit is None else float(hit)
        deep = is_deep(str(run["algorithm"]))
        budget = int(run["episodes"])
        if deep:
            spe: float = int(_params(run.get("hyperparameters")).get("steps_per_episode", 0)) \
                or scenarios[str(run["scenario"])].max_steps
            total = budget * spe
            to_theta = first * spe
        else:
            cum = lengths.get(key, np.zeros(0, dtype=np.int64))
            total = float(cum[-1]) if cum.size else math.nan
            spe = total / cum.size if cum.size else math.nan
            to_theta = (math.inf if math.isinf(first) or not cum.size
                        else float(cum[min(int(first), cum.size) - 1]))
        wall = float(run["wall_s"])
        seconds = (math.inf if math.isinf(to_theta)
                   else wall * to_theta / total if total > 0 else math.nan)
        rows.append({**{k: run[k] for k in keys}, "env_steps": total,
                     "steps_per_episode": float(spe), "greedy_episodes": first,
                     "steps_to_theta": to_theta, "seconds_to_theta": seconds})
    return pd.DataFrame(rows, columns=[*keys, *COST_COLUMNS])
