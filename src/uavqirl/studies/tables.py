"""The tables of a reproduction (docs/outputs.md): episodes, checkpoints, runs and optima.

- `run_tables`: the episodes, checkpoints and runs tables of finished run records (a team
  run's own columns added, `uavqirl.experiments.team_runs`);
- `optima_rows`: the optima table's rows, one UAV's (`uavqirl.model.planners.planning`) or a team's
  (`team_optima_rows`: the exact two-UAV team optimum, and every team's certified interval);
- `write_parquet`: a table written as Parquet, atomically.
"""

from __future__ import annotations

import io
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from uavqirl.experiments.runs import CONVERGENCE_KEYS, with_convergence
from uavqirl.model.scenarios.scenario import Scenario
from uavqirl.reporting.numbers.frames import DEFAULT_TUNING
from uavqirl.studies.suites import ScenarioSource

__all__ = ["KEY_COLUMNS", "optima_rows", "run_tables", "team_optima_rows", "write_parquet"]


def optima_rows(sources: Sequence[ScenarioSource], formulations: Sequence[str]
                ) -> list[dict[str, Any]]:
    """The optima table's rows (docs/outputs.md).

    Per scenario and formulation: the exact optimum return and a trajectory that attains it,
    the ESUTR optimum (problem (3), the same for every formulation) and its trajectory, and the
    best shortest path's ESUTR.
    """
    from uavqirl.model.planners.planning import Plan, best_shortest_path_esutr, plan

    rows = []
    for src in sources:
        scenario = src.scenario
        if scenario.n_uavs > 1:
            rows += team_optima_rows(scenario, formulations)
            continue
        esutr = plan(scenario, "esutr")
        assert isinstance(esutr, Plan)  # one UAV
        shortest = best_shortest_path_esutr(scenario).value
        for formulation in formulations:
            ret = plan(scenario, "return", formulation)
            assert isinstance(ret, Plan)
            rows.append({
                "scenario": scenario.name, "formulation": formulation,
                "optimum_return": ret.value,
                "optimum_return_trajectory": json.dumps([list(c) for c in ret.trajectory]),
                "esutr_optimum": esutr.value,
                "esutr_trajectory": json.dumps([list(c) for c in esutr.trajectory]),
                "shortest_path_esutr": shortest,
            })
    return rows


def team_optima_rows(scenario: Scenario, formulations: Sequence[str]) -> list[dict[str, Any]]:
    """A team scenario's rows of the optima table: the team's optimum and its interval.

    Two UAVs: the exact team optimum per formulation, ``optimum_return_trajectory`` its every
    UAV's cells (a list per UAV, the team planner's joint trajectory) and ``optimum_serving``
    the UAV serving each user in each of its steps (-1: none). Three or more have no exact
    optimum (`uavqirl.model.planners.team_planning`): ``optimum_return`` is None and the
    trajectory and serving are the best-response plan's (the lower bound's). Every team:
    ``lower_bound``, ``upper_bound`` and ``gap`` (`uavqirl.experiments.team_runs.team_bounds`;
    the gap None where not finite). The ESUTR columns are empty (the ESUTR is one UAV's figure).
    """
    from uavqirl.experiments.team_runs import finite_gap, plan_serving, team_bounds, team_plan

    rows = []
    for formulation in formulations:
        value = None
        interval = team_bounds(scenario, formulation)
        team = team_plan(scenario, formulation)
        if team is not None:
            value = team.value
            paths = json.dumps([[list(c) for c in t] for t in team.trajectories])
            serving = json.dumps([list(row) for row in team.serving])
        else:
            paths = json.dumps([[list(c) for c in t] for t in interval.trajectories])
            serving = json.dumps(plan_serving(scenario, formulation, interval))
        rows.append({"scenario": scenario.name, "formulation": formulation,
                     "optimum_return": value, "optimum_return_trajectory": paths,
                     "esutr_optimum": None, "esutr_trajectory": None,
                     "shortest_path_esutr": None, "optimum_serving": serving,
                     "lower_bound": float(interval.lower_bound),
                     "upper_bound": float(interval.upper_bound),
                     "gap": finite_gap(interval)})
    return rows


KEY_COLUMNS = ("algorithm", "scenario", "formulation", "tuning", "seed")
"""The columns that name a run in a reproduction's tables."""


def run_tables(records: Sequence[dict[str, Any]], tunings: Sequence[str] | None = None
               ) -> dict[str, Any]:
    """The episodes, checkpoints and runs tables (docs/outputs.md) of finished run records.

    Rows in the order of ``records`` (episodes and checkpoints in their order within a run);
    ``tunings``: each record's hyperparameter set (`TUNINGS`; default ``tuned`` for all), the
    tables' ``tuning`` column.
    """
    import pandas as pd

    labels = list(tunings) if tunings is not None else [DEFAULT_TUNING] * len(records)
    if len(labels) != len(records):
        raise ValueError(f"run_tables: {len(records)} records but {len(labels)} tunings")
    records = [{**rec, "tuning": label} for rec, label in zip(records, labels, strict=True)]

    lengths = np.array([len(rec["curves"]["return"]) for rec in records], dtype=np.int64)
    if records:
        episode = np.concatenate([np.arange(1, n + 1, dtype=np.int64) for n in lengths])
        curves = {k: np.concatenate([np.asarray(rec["curves"][k], dtype=dtype)
                                     for rec in records])
                  for k, dtype in (("return", np.float64), ("length", np.int64),
                                   ("reached", np.bool_))}
    else:
        episode = np.zeros(0, dtype=np.int64)
        curves = {"return": np.zeros(0), "length": np.zeros(0, dtype=np.int64),
                  "reached": np.zeros(0, dtype=np.bool_)}
    episodes = pd.DataFrame({
        **{k: np.repeat(np.array([rec[k] for rec in records],
                                 dtype=np.int64 if k == "seed" else object), lengths)
           for k in KEY_COLUMNS},
        "episode": episode, **curves,
    })
    for k in KEY_COLUMNS[:4]:
        episodes[k] = episodes[k].astype("str")
    def convergence(rec: dict[str, Any]) -> dict[str, Any]:
        full = with_convergence(dict(rec))  # computed where a record predates them
        return {k: full[k] for k in CONVERGENCE_KEYS}

    cp_rows = [{**{k: rec[k] for k in KEY_COLUMNS}, "episode": cp["episode"],
                "quality": cp["quality"], "greedy_return": cp["greedy_return"],
                "greedy_esutr": cp["greedy_esutr"], "reached": cp["reached"]}
               for rec in records for cp in rec["checkpoints"]]
    run_rows = [{
        **{k: rec[k] for k in KEY_COLUMNS}, "episodes": rec["episodes"],
        "hyperparameters": json.dumps(rec["hyperparameters"], sort_keys=True),
        "final_return": rec["final_return"], "optimum_return": rec["optimum_return"],
        "quality": rec["quality"], "greedy_esutr": rec["greedy_esutr"],
        "esutr_optimum": rec["esutr_optimum"], "reached": rec["reached_destination"],
        "trajectory": json.dumps(rec["trajectory"]), "wall_s": rec["kernel_s"],
        "episodes_to_threshold": rec["episodes_to_threshold"],
        **convergence(rec),
        "data_bits": rec["data_bits"],
        "user_mean_rate_bps": json.dumps(rec["user_mean_rate_bps"]),
        **_team_columns(rec),
    } for rec in records]
    runs = pd.DataFrame(run_rows)
    if not runs.empty:
        for k in ("episodes_to_threshold", *CONVERGENCE_KEYS):
            runs[k] = runs[k].astype("Int64")
        runs["greedy_esutr"] = runs["greedy_esutr"].astype("Float64")
    checkpoints = pd.DataFrame(cp_rows)
    if not checkpoints.empty:
        checkpoints["greedy_esutr"] = checkpoints["greedy_esutr"].astype("Float64")
    return {"episodes": episodes, "checkpoints": checkpoints, "runs": runs}


def _team_columns(record: dict[str, Any]) -> dict[str, Any]:
    """A team run's own columns of the runs table (none for one UAV): JSON lists but two."""
    from uavqirl.experiments.team_runs import BOUND_KEYS, TEAM_RECORD_KEYS

    if "n_uavs" not in record:
        return {}
    plain = ("n_uavs", "observation", *BOUND_KEYS)  # the bounds: null in an older record
    return {k: (record.get(k) if k in plain else json.dumps(record[k])) for k in TEAM_RECORD_KEYS}


def write_parquet(path: Path, frame: Any) -> None:
    """Write a DataFrame as Parquet, atomically."""
    from uavqirl.experiments.storage.store import atomic_write_bytes

    buf = io.BytesIO()
    frame.to_parquet(buf, index=False)
    atomic_write_bytes(path, buf.getvalue())
