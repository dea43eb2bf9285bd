"""The results of a results directory, summarised: one row per finished run.

`results` is what ``uavqirl results DIR --json`` prints; `RESULT_KEYS` are its rows' keys and
`SERIES_KEYS` what ``--series`` adds.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from uavqirl.experiments.records import TEAM_RECORD_KEYS, TEAM_SERIES_KEYS
from uavqirl.experiments.storage.store import SPEC_FILE, StoreError, finished_runs

RESULT_KEYS = ("run_id", "algorithm", "scenario", "scenario_path", "formulation", "seed",
               "hyperparameters", "final_return", "optimum_return", "quality",
               "episodes_to_threshold", "greedy_episodes", "greedy_sustained_episodes",
               "behaviour_episodes", "behaviour_sustained_episodes", "greedy_esutr",
               "reached_destination")
"""The keys of each row of `results` (``uavqirl results DIR --json``), in this order."""


SERIES_KEYS = ("checkpoints", "curves", "trajectory")
"""What ``results(DIR, series=True)`` (``uavqirl results DIR --json --series``) adds to each
row: the checkpoints (a list of objects: episode, quality, greedy return, ...), the per-episode
curves (``return``, ``length``, ``reached``: lists, one entry per episode) and the final greedy
rollout's cells."""


TEAM_RESULT_KEYS = tuple(k for k in TEAM_RECORD_KEYS if k not in TEAM_SERIES_KEYS)
"""What a team run's row adds (`uavqirl.experiments.records.TEAM_RECORD_KEYS` but the
per-step ones; the bounds null in a record written before them); with ``series`` also the
`uavqirl.experiments.records.TEAM_SERIES_KEYS`."""


def results(directory: str | Path, *, series: bool = False) -> list[dict[str, Any]]:
    """Every finished run of a results directory, summarised (``uavqirl results --json``).

    One row per run, with the `RESULT_KEYS` (and, with ``series``, the `SERIES_KEYS`; a team
    run's row adds `TEAM_RESULT_KEYS`), sorted
    by scenario, formulation, algorithm, hyperparameters and seed. Raises
    `uavqirl.experiments.storage.store.StoreError` for a folder that is not a results directory.
    """
    d = Path(directory)
    if not (d / SPEC_FILE).is_file():
        raise StoreError(f"{d}: not a uavqirl results directory (no {SPEC_FILE})")
    keys = RESULT_KEYS + SERIES_KEYS if series else RESULT_KEYS
    rows = []
    for run_id, record in finished_runs(d, series=series).items():
        absent = [k for k in keys if k not in record]
        if absent:
            raise StoreError(f"{d}: run {run_id} lacks {', '.join(absent)}")
        team = (*TEAM_RESULT_KEYS, *TEAM_SERIES_KEYS) if series else TEAM_RESULT_KEYS
        rows.append({k: record[k] for k in keys}
                    | {k: record.get(k) for k in team if "n_uavs" in record})
    rows.sort(key=lambda r: (r["scenario"], r["formulation"], r["algorithm"],
                             json.dumps(r["hyperparameters"], sort_keys=True), r["seed"]))
    return rows
