"""The report's comparison of the tuned and the paper-faithful hyperparameter sets.

On a small reproduction of both sets, `tuning_rows` must give, per setting, learner and set,
the medians of what the runs recorded when they ran (runs.parquet's quality, arrival and
convergence figures: an independent route, computed by the runner, not recomputed from the
tables), and `verdict_changes` exactly the verdicts of verdicts.json that differ between the
sets; the report shows the section only where there are two sets.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pandas as pd
import pytest

from tests.shared import ALGORITHMS, TINY_TOML
from uavqirl.model.scenarios.scenario import Scenario
from uavqirl.reporting.documents.tunings import tuning_rows, verdict_changes
from uavqirl.reporting.numbers.data import ReportData, report_tables
from uavqirl.studies.reproduce import ReproduceConfig, reproduce


@pytest.fixture(scope="module")
def both(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A reproduction of every learner on the tiny scenario under both sets and formulations."""
    out = tmp_path_factory.mktemp("both") / "r"
    config = ReproduceConfig(seeds=3, episodes=60, algorithms=ALGORITHMS,
                             scenarios=(Scenario.from_toml(TINY_TOML),),
                             tunings=("tuned", "paper"))
    reproduce(out, config, workers=1, progress=False)
    return out


def _median(values: list[float]) -> float:
    x = sorted(values)
    n = len(x)
    if n == 0:
        return math.nan
    mid = n // 2
    if n % 2:
        return x[mid]
    a, b = x[mid - 1], x[mid]
    return math.inf if math.isinf(a) or math.isinf(b) else (a + b) / 2


@pytest.mark.slow
def test_the_rows_are_the_medians_of_what_the_runs_recorded(both: Path) -> None:
    runs = pd.read_parquet(both / "runs.parquet")
    rows = tuning_rows(report_tables(ReportData.from_dir(both)), 0.9)
    assert len(rows) == runs.groupby(["scenario", "formulation", "algorithm", "tuning"]).ngroups
    for r in rows:
        g = runs[(runs["scenario"] == r["scenario"]) & (runs["formulation"] == r["formulation"])
                 & (runs["algorithm"] == r["algorithm"]) & (runs["tuning"] == r["tuning"])]
        assert r["seeds"] == len(g) == 3
        assert r["quality"] == pytest.approx(_median([float(q) for q in g["quality"]]))
        assert r["arrived"] == sum(bool(v) for v in g["reached"])
        for key, column in (("behaviour", "behaviour_episodes"), ("greedy", "greedy_episodes")):
            recorded = [math.inf if pd.isna(v) else float(v) for v in g[column]]
            assert r[key] == _median(recorded), (r, key)
            assert r[f"{key}_reached"] == sum(map(math.isfinite, recorded))
    # the section shows each median with the seeds that reached θ, 'never' for +inf
    report = (both / "report.md").read_text(encoding="utf-8")
    section = report.split("## Tuned and paper-faithful hyperparameters", 1)[1]
    for r in rows:
        cells = [("never" if math.isinf(r[k]) else f"{r[k]:g}")
                 + f" ({r[f'{k}_reached']}/{r['seeds']} reached)" for k in ("behaviour", "greedy")]
        assert f"| {cells[0]} | {cells[1]} |" in section, (r, cells)
    # in the report's order: paper before arrive, tuned before paper within a learner
    order = [(r["formulation"], r["tuning"]) for r in rows if r["algorithm"] == "qirl"]
    assert order == [("paper", "tuned"), ("paper", "paper"), ("arrive", "tuned"),
                     ("arrive", "paper")]


def test_the_changes_are_the_verdicts_that_differ_between_the_sets(both: Path) -> None:
    records = json.loads((both / "verdicts.json").read_text(encoding="utf-8"))
    assert {r["tuning"] for r in records} == {"tuned", "paper"}
    by: dict[tuple[str, str, str, str], dict[str, str]] = {}
    for r in records:
        if r["threshold"] == 0.9:
            key = (r["claim"], r["scenario"], r["formulation"], r["metric"])
            by.setdefault(key, {})[r["tuning"]] = r["verdict"]
    expected = {k: v for k, v in by.items() if v["tuned"] != v["paper"]}
    changes = verdict_changes(records, 0.9)
    assert {(c["claim"], c["scenario"], c["formulation"], c["metric"]): c["verdicts"]
            for c in changes} == expected
    report = (both / "report.md").read_text(encoding="utf-8")
    assert "## Tuned and paper-faithful hyperparameters" in report
    assert (f"{len(changes)} verdicts at θ = 0.9 differ" in report) == bool(changes)


def test_one_set_has_no_comparison(tmp_path: Path, tiny: Scenario) -> None:
    config = ReproduceConfig(seeds=1, episodes=20, algorithms=("qirl",), scenarios=(tiny,),
                             formulations=("arrive",))
    reproduce(tmp_path / "r", config, workers=1, progress=False)
    assert "Tuned and paper-faithful" not in (tmp_path / "r" / "report.md").read_text("utf-8")
