"""The built-in robustness study (`uavqirl sweep --study robustness`): its definition, its
verdict rule on constructed data, and a small study run end to end into its figure and report.
"""

from __future__ import annotations

import json
import re
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from uavqirl.cli.app import main
from uavqirl.experiments.sweep import parse_sweep, results
from uavqirl.studies import robustness
from uavqirl.studies.robustness import (
    INCONCLUSIVE,
    NOT_SUPPORTED,
    SUPPORTED,
    analyse,
    figure,
    study_definition,
    verdict,
)


# ---------------------------------------------------------------------------------------------
# The definition
# ---------------------------------------------------------------------------------------------
def test_the_full_study_covers_the_grids_layouts_and_both_formulations() -> None:
    sweep = parse_sweep(study_definition(), source="full")
    assert len(sweep.scenarios) >= 50
    assert sweep.formulations == ("paper", "arrive")
    grids = {a["name"]: a["grid"] for a in study_definition()["sweep"]["algorithm"]}
    assert set(grids) == {"qirl", "qirl-grover", "qlearning-egreedy", "qlearning-boltzmann"}
    assert {"alpha", "k"} <= set(grids["qirl"])
    assert {"alpha", "epsilon_final", "schedule"} <= set(grids["qlearning-egreedy"])
    assert {"alpha", "tau_initial", "schedule"} <= set(grids["qlearning-boltzmann"])
    settings = {a.name: len(a.settings) for a in sweep.algorithms}
    assert settings == {"qirl": 12, "qirl-grover": 12, "qlearning-egreedy": 12,
                        "qlearning-boltzmann": 12}
    assert len(sweep.runs()) == 48 * len(sweep.scenarios) * 2
    quick = parse_sweep(study_definition(quick=True), source="quick")
    assert len(quick.scenarios) == len(sweep.scenarios)  # the same layouts, fewer settings
    assert quick.episodes < sweep.episodes
    assert len(quick.runs()) < len(sweep.runs()) / 5
    # every baseline's exploration anneals within the run
    for alg in quick.algorithms + sweep.algorithms:
        if alg.name.startswith("qlearning"):
            eps = quick.episodes if alg in quick.algorithms else sweep.episodes
            assert {dict(s)["anneal_episodes"] for s in alg.settings} == {eps}


# ---------------------------------------------------------------------------------------------
# The rule, on constructed rows
# ---------------------------------------------------------------------------------------------
LAYOUTS = 5


def rows_for(medians: dict[str, tuple[float, float]], formulation: str = "paper"
             ) -> list[dict[str, Any]]:
    """Results rows whose two settings per algorithm have the given median qualities (each
    setting's layouts spread around its median)."""
    rows = []
    spread = (-0.02, -0.01, 0.0, 0.01, 0.02)
    for alg, pair in medians.items():
        for j, median in enumerate(pair):
            for i, d in enumerate(spread):
                rows.append({
                    "run_id": f"{alg}-{j}-{i}", "algorithm": alg, "scenario": f"layout-{i}",
                    "scenario_path": None, "formulation": formulation, "seed": 0,
                    "hyperparameters": {"alpha": 0.1, "knob": j},
                    "final_return": 1.0, "optimum_return": 2.0,
                    "quality": min(1.0, max(0.0, median + d if i != 2 else median)),
                    "episodes_to_threshold": 50 * (i + 1) if median + d >= 0.9 else None,
                    "greedy_esutr": None, "reached_destination": False})
    return rows


def rule(medians: dict[str, tuple[float, float]]) -> dict[str, Any]:
    return analyse(rows_for(medians))["verdicts"]["paper"]


SUPPORTIVE = {"qirl": (0.80, 0.82), "qlearning-egreedy": (0.90, 0.50),
              "qlearning-boltzmann": (0.85, 0.50)}


def test_the_rule_says_supported_where_qirl_is_insensitive_and_no_worse() -> None:
    v = rule(SUPPORTIVE)
    assert v["verdict"] == SUPPORTED
    assert "sensitivity QiRL 0.020, qlearning-egreedy 0.400, qlearning-boltzmann 0.350" in (
        v["reason"])
    assert "worst-setting median QiRL 0.800, qlearning-egreedy 0.500" in v["reason"]


@pytest.mark.parametrize(("change", "outcome", "why"), [
    # as sensitive as a baseline
    ({"qirl": (0.80, 0.42)}, NOT_SUPPORTED, "at least qlearning-boltzmann's"),
    # less sensitive than the baselines, but by much in absolute terms
    ({"qirl": (0.80, 0.65)}, NOT_SUPPORTED, "above 0.1"),
    # between the two thresholds
    ({"qirl": (0.80, 0.88)}, INCONCLUSIVE, "above 0.05"),
    # small, but not below half of a baseline's
    ({"qlearning-egreedy": (0.90, 0.87)}, INCONCLUSIVE, "not below half of qlearning-egreedy"),
    # insensitive, but worse than a baseline's worst setting
    ({"qirl": (0.30, 0.32)}, INCONCLUSIVE, "worst setting is below qlearning-egreedy's"),
])
def test_the_rule_flips_with_the_data(change: dict[str, tuple[float, float]], outcome: str,
                                      why: str) -> None:
    v = rule({**SUPPORTIVE, **change})
    assert v["verdict"] == outcome
    assert why in v["reason"]


def test_the_rule_needs_qirl_a_baseline_and_two_settings() -> None:
    assert rule({"qirl": (0.8, 0.8)})["verdict"] == INCONCLUSIVE
    assert rule({k: v for k, v in SUPPORTIVE.items() if k != "qirl"})["verdict"] == INCONCLUSIVE
    one = [r for r in rows_for(SUPPORTIVE)
           if not (r["algorithm"] == "qirl" and r["hyperparameters"]["knob"] == 1)]
    v = analyse(one)["verdicts"]["paper"]
    assert v["verdict"] == INCONCLUSIVE
    assert "fewer than two settings for qirl" in v["reason"]
    # one baseline is enough for the rule
    assert rule({k: v for k, v in SUPPORTIVE.items()
                 if k != "qlearning-boltzmann"})["verdict"] == SUPPORTED


def test_analyse_summarises_each_setting() -> None:
    a = analyse(rows_for(SUPPORTIVE), threshold=0.9)
    entry = a["table"]["paper"]["qlearning-egreedy"]
    assert list(entry["settings"]) == ["knob=0", "knob=1"]  # alpha does not vary: not named
    s = entry["settings"]["knob=0"]
    assert s["runs"] == LAYOUTS
    assert s["median"] == pytest.approx(0.90)
    assert s["episodes_to_threshold"] == [150, 200, 250]
    assert s["reach_share"] == 0.6
    assert (s["e2t_median"], s["e2t_q25"], s["e2t_q75"]) == (200.0, 175.0, 225.0)
    assert entry["sensitivity"] == pytest.approx(0.40)
    assert a["runs"] == 30
    assert a["layouts"] == LAYOUTS
    assert verdict(a["table"]["paper"]) == a["verdicts"]["paper"]
    fig = figure(a)
    axes = fig.get_axes()
    assert len(axes) == 2  # one formulation: quality and episodes to threshold
    assert [t.get_text() for t in axes[0].get_yticklabels()][:2] == [
        "QiRL: knob=0", "QiRL: knob=1"]


# ---------------------------------------------------------------------------------------------
# A small study, end to end
# ---------------------------------------------------------------------------------------------
def tiny_definition(quick: bool = False) -> dict[str, Any]:
    return {"sweep": {
        "episodes": 100, "seeds": 1, "formulations": ["paper", "arrive"],
        "scenarios": [{"random": 3, "users": 3, "seed": 5}], "checkpoint_every": 50,
        "threshold": 0.9,
        "algorithm": [{"name": "qirl", "grid": {"k": [0.001, 0.1]}},
                      {"name": "qlearning-egreedy", "grid": {"epsilon_final": [0.01, 0.2],
                                                             "anneal_episodes": [100]}},
                      {"name": "qlearning-boltzmann", "grid": {"tau_initial": [0.1, 10.0],
                                                               "anneal_episodes": [100]}}],
    }}


@pytest.mark.slow
def test_a_small_study_runs_end_to_end_and_reports_its_data(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(robustness, "study_definition", tiny_definition)
    out = tmp_path / "study"
    assert main(["sweep", "--study", "robustness", "--quick", "--out", str(out),
                 "--workers", "2", "--no-progress"]) == 0
    text = capsys.readouterr().out
    rows = results(out)
    assert len(rows) == 3 * 2 * 6
    assert text.startswith(f"{len(rows)} runs ({len(rows)} run now")

    # the numbers, computed here from the rows alone
    groups: dict[tuple[str, str, str], list[float]] = defaultdict(list)
    for r in rows:
        hp = json.dumps(r["hyperparameters"], sort_keys=True)
        groups[(r["formulation"], r["algorithm"], hp)].append(r["quality"])
    sensitivity: dict[tuple[str, str], float] = {}
    for form in ("paper", "arrive"):
        for alg in ("qirl", "qlearning-egreedy", "qlearning-boltzmann"):
            medians = [float(np.median(q)) for (f, a, _), q in groups.items()
                       if (f, a) == (form, alg)]
            assert len(medians) == 2
            sensitivity[(form, alg)] = max(medians) - min(medians)
    md = (out / "report" / "robustness.md").read_text(encoding="utf-8")
    for form in ("paper", "arrive"):
        want = verdict(analyse(rows)["table"][form])
        line = f"{form}: claim {want['verdict']} ("
        assert line in text
        assert f"| `{form}` | {want['verdict']} |" in md
        s_q = sensitivity[(form, "qirl")]
        assert f"sensitivity QiRL {s_q:.3f}, qlearning-egreedy " \
               f"{sensitivity[(form, 'qlearning-egreedy')]:.3f}" in md
        assert f"| `{form}` | qirl | 2 |" in md
    for (_, alg, _), q in groups.items():
        q25, q50, q75 = np.percentile(q, [25, 50, 75])
        assert f"| {alg} | " in md
        assert f"{q50:.3f} [{q25:.3f}, {q75:.3f}]" in md
    assert "3 random layouts" in md
    assert "100 episodes per run" in md

    # the figure and a self-contained HTML page
    assert (out / "report" / "robustness.png").read_bytes().startswith(b"\x89PNG\r\n\x1a\n")
    assert (out / "report" / "robustness.svg").read_text(encoding="utf-8").lstrip().startswith(
        "<?xml")
    page = (out / "report" / "robustness.html").read_text(encoding="utf-8")
    assert 'src="data:image/png;base64,' in page
    assert not re.search(r'src="(?!data:)', page)
    assert '<span class="supported">' in page or '<span class="not-supported">' in page or (
        '<span class="inconclusive">' in page)

    # resuming a finished study runs nothing and rebuilds the same report
    assert main(["sweep", "--study", "robustness", "--quick", "--out", str(out), "--workers",
                 "2", "--no-progress", "--resume"]) == 0
    assert capsys.readouterr().out.startswith(f"{len(rows)} runs (0 run now, {len(rows)} "
                                              "already done)")
    assert (out / "report" / "robustness.md").read_text(encoding="utf-8") == md
