"""What a report is made from: the runner's tables, their scenarios, QiRL's policies, metadata.

`ReportData` holds them (`ReportData.from_dir` reads a results folder laid out as
docs/outputs.md describes); `report_tables` checks the tables' columns and types them;
`settings_of` lists the (scenario, formulation) settings in the report's order.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from uavqirl.model.scenarios.scenario import Scenario
from uavqirl.reporting.numbers.frames import as_frame

__all__ = [
    "CHECKPOINTS_TABLE_COLUMNS",
    "EPISODES_TABLE_COLUMNS",
    "OPTIMA_TABLE_COLUMNS",
    "RUNS_TABLE_COLUMNS",
    "QirlPolicy",
    "ReportData",
    "ReportTables",
    "report_tables",
    "scenario_of",
    "settings_of",
]

# The columns a report needs of each table (docs/outputs.md has them all).
EPISODES_TABLE_COLUMNS = ("algorithm", "scenario", "formulation", "seed", "episode", "return",
                          "length", "reached")
CHECKPOINTS_TABLE_COLUMNS = ("algorithm", "scenario", "formulation", "seed", "episode",
                             "quality")
RUNS_TABLE_COLUMNS = ("algorithm", "scenario", "formulation", "seed", "episodes",
                      "final_return", "quality", "greedy_esutr", "reached", "trajectory",
                      "wall_s", "data_bits", "user_mean_rate_bps")
OPTIMA_TABLE_COLUMNS = ("scenario", "formulation", "optimum_return",
                        "optimum_return_trajectory", "esutr_optimum", "esutr_trajectory",
                        "shortest_path_esutr")


@dataclass(frozen=True)
class QirlPolicy:
    """A learner's final action-probability table for one run (the runner keeps one seed).

    ``probabilities`` has shape (n_states, 4): under ``paper`` one row per cell
    (``ix * N2 + iy``), under ``arrive`` 2 N1 N2 rows, the outbound states first. ``seed`` is
    None where the policy file does not record it (its metadata's seed is null). ``visits``:
    the learner's count of the steps taken from each state (the policy file's ``visits``
    table), None where the file has none (a bare array).
    """

    seed: int | None
    probabilities: NDArray[np.float64]
    algorithm: str = "qirl"
    visits: NDArray[np.int64] | None = None


@dataclass(frozen=True)
class ReportData:
    """What a report is made from: the runner's tables (docs/outputs.md) and their context.

    ``episodes``, ``checkpoints``, ``runs`` and ``optima`` are DataFrames (or anything
    `uavqirl.reporting.numbers.frames.as_frame` takes: a pyarrow Table, a mapping of columns).
    ``scenarios`` maps a scenario name to its `Scenario` (a name missing there is loaded as a
    preset). ``policies`` maps (scenario, formulation) to QiRL's final probability table of one
    seed. ``meta`` is the provenance (package_version, date, machine, seeds, episodes,
    hyperparameters, ...).
    """

    episodes: Any
    checkpoints: Any
    runs: Any
    optima: Any
    scenarios: Mapping[str, Scenario] = field(default_factory=dict)
    policies: Mapping[tuple[str, str], QirlPolicy] = field(default_factory=dict)
    meta: Mapping[str, Any] = field(default_factory=dict)

    @classmethod
    def from_dir(cls, path: str | Path) -> ReportData:
        """Read a results folder laid out as docs/outputs.md describes.

        ``episodes.parquet``, ``checkpoints.parquet``, ``runs.parquet``, ``optima.parquet``;
        optional ``meta.json``, ``scenarios/*.toml`` and QiRL's probability tables: either
        ``policies/ALGORITHM__SCENARIO__FORMULATION__seedSEED.npy`` (a bare (n_states, 4)
        array) or ``policies/*.npz`` policy files of `uavqirl.agents.training.save_policy` (their
        scenario is taken from the file where ``scenarios/`` lacks it). The lowest seed of each
        scenario and formulation is kept.
        """
        root = Path(path)
        tables = {name: pd.read_parquet(root / f"{name}.parquet")
                  for name in ("episodes", "checkpoints", "runs", "optima")}
        meta = json.loads((root / "meta.json").read_text(encoding="utf-8")) \
            if (root / "meta.json").is_file() else {}
        scenarios = {}
        for p in sorted((root / "scenarios").glob("*.toml")):
            sc = Scenario.load(p)
            scenarios[sc.name] = sc
        found: list[tuple[str, str, QirlPolicy]] = []
        for p in sorted((root / "policies").glob("*.npy")):
            match = re.fullmatch(r"(.+)__(.+)__(.+)__seed(-?\d+)", p.stem)
            if match is None:
                raise ValueError(f"{p}: a policy file is named "
                                 "ALGORITHM__SCENARIO__FORMULATION__seedSEED.npy")
            algorithm, scenario, formulation, seed = match.groups()
            found.append((scenario, formulation,
                          QirlPolicy(int(seed), np.load(p, allow_pickle=False), algorithm)))
        for p in sorted((root / "policies").glob("*.npz")):
            with np.load(p, allow_pickle=False) as npz:  # uavqirl.agents.training.save_policy files
                if "metadata" not in npz.files or "table/probabilities" not in npz.files:
                    continue
                info = json.loads(str(npz["metadata"][()]))
                probabilities = np.asarray(npz["table/probabilities"], dtype=np.float64)
                visits = (np.asarray(npz["table/visits"], dtype=np.int64)
                          if "table/visits" in npz.files else None)
            sc = Scenario.from_toml(info["scenario_toml"], source=str(p))
            scenarios.setdefault(sc.name, sc)
            seed = info.get("seed")
            found.append((sc.name, info["formulation"],
                          QirlPolicy(None if seed is None else int(seed), probabilities,
                                     info["algorithm"], visits)))
        policies: dict[tuple[str, str], QirlPolicy] = {}
        # the lowest seed of each setting; policies of unknown seed after those of known ones
        # (then in file order)
        for scenario, formulation, policy in sorted(
                found, key=lambda f: (f[2].seed is None, f[2].seed or 0)):
            if policy.algorithm == "qirl":
                policies.setdefault((scenario, formulation), policy)
        return cls(scenarios=scenarios, policies=policies, meta=meta, **tables)


@dataclass(frozen=True)
class ReportTables:
    """A `ReportData`'s four tables as DataFrames, their numeric columns as floats."""

    episodes: pd.DataFrame
    checkpoints: pd.DataFrame
    runs: pd.DataFrame
    optima: pd.DataFrame


def report_tables(data: ReportData) -> ReportTables:
    """The tables of ``data``, checked for their columns (ValueError naming a missing one)."""
    runs = as_frame(data.runs, RUNS_TABLE_COLUMNS, "runs").copy()
    for column in ("final_return", "quality", "greedy_esutr", "wall_s", "data_bits"):
        runs[column] = pd.to_numeric(runs[column], errors="coerce").astype(float)
    runs["reached"] = runs["reached"].astype(bool)
    optima = as_frame(data.optima, OPTIMA_TABLE_COLUMNS, "optima").copy()
    for column in ("optimum_return", "esutr_optimum", "shortest_path_esutr"):
        optima[column] = pd.to_numeric(optima[column], errors="coerce").astype(float)
    checkpoints = as_frame(data.checkpoints, CHECKPOINTS_TABLE_COLUMNS, "checkpoints").copy()
    checkpoints["quality"] = pd.to_numeric(checkpoints["quality"], errors="coerce").astype(float)
    return ReportTables(as_frame(data.episodes, EPISODES_TABLE_COLUMNS, "episodes"), checkpoints,
                        runs, optima)


def scenario_of(data: ReportData, name: str) -> Scenario:
    """The scenario called ``name``: the data's own, else the preset of that name."""
    if name in data.scenarios:
        return data.scenarios[name]
    return Scenario.load(name)


def settings_of(tables: ReportTables) -> list[tuple[str, str]]:
    """The (scenario, formulation) pairs of the runs: scenarios sorted, ``paper`` first."""
    pairs = set(zip(tables.runs["scenario"], tables.runs["formulation"], strict=True))
    order = {"paper": 0, "arrive": 1}
    return sorted(pairs, key=lambda p: (p[0], order.get(p[1], 2), p[1]))
