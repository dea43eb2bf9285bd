"""The report's comparison of worlds (`uavqirl.reporting.documents.worlds`) on hand-made inputs."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from uavqirl.model.scenarios.scenario import Scenario
from uavqirl.reporting.document import Document, to_markdown
from uavqirl.reporting.documents.worlds import (
    TWINS_KEY,
    field_shape,
    quality_floors,
    radio_text,
    worlds_section,
)
from uavqirl.reporting.numbers.data import OPTIMA_TABLE_COLUMNS, ReportData, report_tables


@pytest.mark.parametrize("name", ["paper-env1", "urban-env1", "uma-av-env1-sampled"])
def test_field_shape_is_the_fields_own_extremes(name: str) -> None:
    field = Scenario.load(name).reward_field()
    shape = field_shape(Scenario.load(name))
    assert shape["low"] == field.min()
    assert shape["high"] == field.max()
    assert field[tuple(shape["peak"])] == field.max()
    assert field[tuple(shape["lowest"])] == field.min()
    assert shape["ratio"] == pytest.approx(field.min() / field.max(), rel=1e-15)


def test_radio_text_names_model_mode_fading_and_rewards() -> None:
    text = radio_text(Scenario.load("uma-av-env1-sampled"))
    assert text.startswith("3gpp-uma-av, expected-rate, rician K 10 dB, sampled rewards, noise ")
    assert radio_text(Scenario.load("paper-env1")) == "free-space, los, noise 1 W"


def _tables(qualities: dict[tuple[str, str], list[float]]) -> ReportData:
    rows = []
    for (algorithm, scenario), qs in qualities.items():
        for seed, q in enumerate(qs):
            rows.append({"algorithm": algorithm, "scenario": scenario, "formulation": "arrive",
                         "seed": seed, "episodes": 10, "final_return": 1.0, "quality": q,
                         "greedy_esutr": 1.0, "reached": True, "trajectory": "[[0, 9]]",
                         "wall_s": 0.1, "data_bits": 1.0, "user_mean_rate_bps": "[1.0]"})
    runs = pd.DataFrame(rows)
    empty = pd.DataFrame({c: [] for c in ("algorithm", "scenario", "formulation", "seed",
                                          "episode", "return", "length", "reached", "quality")})
    optima = pd.DataFrame({c: [] for c in OPTIMA_TABLE_COLUMNS})
    return ReportData(runs=runs, episodes=empty, checkpoints=empty, optima=optima,
                      meta={TWINS_KEY: {"urban-env1": "paper-env1"}})


def _record(claim: str, scenario: str, metric: str, verdict: str) -> dict[str, object]:
    return {"claim": claim, "scenario": scenario, "formulation": "arrive", "tuning": "tuned",
            "metric": metric, "threshold": None if metric == "final-quality" else 0.9,
            "verdict": verdict}


def test_the_section_pairs_twins_and_counts_changed_verdicts() -> None:
    data = _tables({("qirl", "paper-env1"): [0.2, 0.4, 0.9], ("qirl", "urban-env1"): [1.0, 0.5]})
    records = [_record("C1", "paper-env1", "behaviour", "supported"),
               _record("C1", "urban-env1", "behaviour", "contradicted"),
               _record("C3", "paper-env1", "final-quality", "not supported"),
               _record("C3", "urban-env1", "final-quality", "not supported")]
    doc = Document()
    worlds_section(doc, data, report_tables(data), records, 0.9)
    text = to_markdown(doc)
    assert "## Beside the paper's world" in text
    assert "0.750 (0.400)" in text  # medians: urban-env1 (1.0, 0.5), paper-env1 (0.2, 0.4, 0.9)
    assert "contradicted (paper: supported)" in text
    assert "1 of 2 differ from the twin's" in text
    ratio = field_shape(Scenario.load("urban-env1"))["ratio"]
    assert f"{ratio:.3f}" in text


def test_no_twins_no_section() -> None:
    data = _tables({("qirl", "paper-env1"): [0.5]})
    data = ReportData(runs=data.runs, episodes=data.episodes, checkpoints=data.checkpoints,
                      optima=data.optima, meta={})
    doc = Document()
    worlds_section(doc, data, report_tables(data), [], 0.9)
    assert to_markdown(doc).strip() == ""
    assert np.isfinite(field_shape(Scenario.load("paper-env1"))["ratio"])


def test_quality_floors_from_the_optima() -> None:
    data = _tables({("qirl", "paper-env1"): [0.5]})
    optima = pd.DataFrame([
        {"scenario": "paper-env1", "formulation": "paper", "optimum_return": 200.0,
         "optimum_return_trajectory": "[]", "esutr_optimum": 0.0, "esutr_trajectory": "[]",
         "shortest_path_esutr": 0.0},
        {"scenario": "paper-env1", "formulation": "arrive", "optimum_return": 1.0,
         "optimum_return_trajectory": "[]", "esutr_optimum": 0.125, "esutr_trajectory": "[]",
         "shortest_path_esutr": 0.0}])
    data = ReportData(runs=data.runs, episodes=data.episodes, checkpoints=data.checkpoints,
                      optima=optima, meta={})
    sc = Scenario.load("paper-env1")  # 900 steps
    floors = quality_floors(report_tables(data), sc, 0.1)
    assert floors == {"paper": pytest.approx(900 * 0.1 / 200.0), "arrive": pytest.approx(0.8)}
