"""The built-in robustness study (`uavqirl sweep --study robustness`): its grids of equal spread,
its definition, where each run belongs, sensitivity and the rule on constructed data, the
behaviour verdicts at two annealing lengths, and a quick study run end to end into its report.
"""

from __future__ import annotations

import json
import math
import re
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from uavqirl.agents import get_algorithm
from uavqirl.agents.base import Hyperparameter
from uavqirl.cli.app import main
from uavqirl.experiments.sweeps.sweep import parse_sweep, results
from uavqirl.reporting.document import CONTRADICTED, INCONCLUSIVE, NOT_SUPPORTED, SUPPORTED
from uavqirl.studies import robustness
from uavqirl.studies.robustness import (
    BASELINES,
    EXPLORATION,
    GAMMAS,
    LAYOUTS,
    QIRL,
    axis,
    centre,
    domain,
    spread,
    study_definition,
)
from uavqirl.studies.robustness_analysis import (
    analyse,
    behaviour_verdicts,
    holm_adjust,
    place,
    sensitivity,
    sensitivity_verdict,
)

RULE = (QIRL, *BASELINES)


# ---------------------------------------------------------------------------------------------
# Grids of equal spread
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("default", [0.0005, 0.01, 1.0, 10.0, 3e4])
def test_a_positive_grid_is_log_spaced_a_decade_each_side(default: float) -> None:
    v = spread(default, "positive")
    assert len(v) == 5
    assert v[2] == default
    assert v[0] == pytest.approx(default / 10, rel=1e-12)
    assert v[-1] == pytest.approx(default * 10, rel=1e-12)
    logs = np.log(v)
    assert np.allclose(np.diff(logs), math.log(10) / 2, rtol=1e-12, atol=0)
    assert all(x > 0 for x in v)


@pytest.mark.parametrize("default", [0.0005, 0.3, 0.5, 0.99, 0.9999])
def test_a_unit_grid_is_logit_spaced_a_factor_ten_in_odds_inside_the_interval(
        default: float) -> None:
    v = spread(default, "unit")
    assert len(v) == 5
    assert v[2] == default
    odds = default / (1 - default)
    # the end points, typed in: p = o / (1 + o) for o = odds / 10 and odds * 10
    assert v[0] == pytest.approx((odds / 10) / (1 + odds / 10), rel=1e-12)
    assert v[-1] == pytest.approx((odds * 10) / (1 + odds * 10), rel=1e-12)
    logits = [math.log(p / (1 - p)) for p in v]
    assert np.allclose(np.diff(logits), math.log(10) / 2, rtol=1e-9, atol=0)
    assert all(0 < x < 1 for x in v)
    assert list(v) == sorted(v)


def test_the_unit_grid_of_epsilon_three_tenths_by_hand() -> None:
    # odds(0.3) = 3/7: from 3/70 to 30/7, i.e. p from 3/73 to 30/37
    v = spread(0.3, "unit")
    assert v[0] == pytest.approx(3 / 73, rel=1e-12)
    assert v[-1] == pytest.approx(30 / 37, rel=1e-12)
    assert v[1] == pytest.approx(1 / (1 + (7 / 3) * math.sqrt(10)), rel=1e-12)


def test_spread_refuses_what_has_no_equal_spread_grid() -> None:
    with pytest.raises(ValueError, match="points = 4"):
        spread(0.5, "unit", points=4)
    with pytest.raises(ValueError, match=r"default = 1\.0"):
        spread(1.0, "unit")
    with pytest.raises(ValueError, match=r"default = 0\.0"):
        spread(0.0, "positive")
    assert spread(2.0, "positive", points=1) == (2.0,)
    assert len(spread(2.0, "positive", points=3)) == 3


def test_each_parameter_gets_the_domain_of_its_spec() -> None:
    def spec(alg: str, name: str) -> Hyperparameter:
        return next(s for s in get_algorithm(alg).hyperparameters if s.name == name)

    assert domain(spec("qirl", "k")) == "positive"
    assert domain(spec("qlearning-boltzmann", "tau_initial")) == "positive"
    assert domain(spec("qirl", "alpha")) == "unit"
    assert domain(spec("qlearning-egreedy", "epsilon_final")) == "unit"
    assert domain(spec("qlearning-egreedy", "alpha")) == "unit"
    with pytest.raises(ValueError, match="hyperparameter omega"):
        domain(spec("qirl", "omega"))


def test_a_changed_default_moves_the_grid(monkeypatch: pytest.MonkeyPatch) -> None:
    real = get_algorithm("qirl")

    class Moved:
        hyperparameters = tuple(
            Hyperparameter("k", 0.04, "float", low=0.0, low_inclusive=False)
            if s.name == "k" else s for s in real.hyperparameters)

    monkeypatch.setattr(robustness, "get_algorithm", lambda name: Moved)
    assert axis("qirl", "k") == spread(0.04, "positive")
    assert axis("qirl", "k")[0] == pytest.approx(0.004)



def test_the_grids_docs_sweep_md_lists_are_todays_specs_grids() -> None:
    # docs/sweep.md writes each heat-map grid in its table of today's grids, the default in
    # bold: the bold value must be the spec's default exactly, the others the grid's points to
    # the two or three digits written (a stale table, after the defaults change, fails here)
    text = (Path(__file__).resolve().parents[1] / "docs" / "sweep.md").read_text(
        encoding="utf-8")
    labels = {QIRL: "| QiRL |", BASELINES[0]: "| ε-greedy", BASELINES[1]: "| Boltzmann"}
    for alg, label in labels.items():
        rows = [line for line in text.splitlines() if line.startswith(label)]
        assert len(rows) == 1, (alg, rows)
        cells = [c.strip() for c in rows[0].strip("|").split("|")]
        columns = {EXPLORATION[alg]: cells[1].split(" ", 1)[1], "alpha": cells[2]}
        assert cells[1].split(" ", 1)[0] == EXPLORATION[alg]
        for name, written in columns.items():
            values = [v.strip() for v in written.split(",")]
            grid = axis(alg, name)
            assert len(values) == len(grid) == 5, (alg, name, values)
            bold = [i for i, v in enumerate(values) if v.startswith("**")]
            assert bold == [2], (alg, name, values)
            default = next(float(s.default) for s in get_algorithm(alg).hyperparameters
                           if s.name == name)
            assert float(values[2].strip("*")) == default == grid[2], (alg, name)
            for v, want in zip(values, grid, strict=True):
                assert float(v.strip("*")) == pytest.approx(want, rel=0.03), (alg, name, v)

# ---------------------------------------------------------------------------------------------
# The definition and where each run belongs
# ---------------------------------------------------------------------------------------------
def test_the_full_study_is_the_grids_gammas_and_annealing_lengths_on_every_layout() -> None:
    definition = study_definition()
    sweep = parse_sweep(definition, source="full")
    episodes = sweep.episodes
    assert 20 <= len(sweep.scenarios) == LAYOUTS <= 30
    assert sweep.formulations == ("paper", "arrive")
    assert sweep.seeds == (0,)
    parts: dict[str, dict[str, set[Any]]] = defaultdict(lambda: defaultdict(set))
    per_setting: dict[tuple[str, str], int] = defaultdict(int)
    for run in sweep.runs():
        hp = dict(run.params)
        per_setting[(run.algorithm, json.dumps(hp, sort_keys=True))] += 1
        where = place(run.algorithm, hp, episodes)
        assert where, (run.algorithm, hp)
        for part, key in where:
            parts[run.algorithm][part].add(key)
    assert set(per_setting.values()) == {len(sweep.scenarios) * 2}  # every layout, both forms
    for alg in RULE:
        explore = EXPLORATION[alg]
        want = {(e, a) for e in axis(alg, explore) for a in axis(alg, "alpha")}
        assert parts[alg]["grid"] == want
        assert len(want) == 25
        assert parts[alg]["gamma"] == set(GAMMAS) | {centre(alg, episodes)["gamma"]}
    for alg in BASELINES:
        assert parts[alg]["anneal"] == {episodes, episodes // 2}
        assert centre(alg, episodes)["anneal_episodes"] == episodes
    assert "anneal" not in parts[QIRL]
    # the Grover form: QiRL's exploration axis at the default alpha only
    assert parts["qirl-grover"]["grid"] == {(k, centre("qirl", episodes)["alpha"])
                                            for k in axis("qirl", "k")}
    settings = {a: sum(1 for (alg, _) in per_setting if alg == a) for a in parts}
    assert settings == {"qirl": 27, "qlearning-egreedy": 28, "qlearning-boltzmann": 28,
                        "qirl-grover": 5}
    assert len(sweep.runs()) == 88 * len(sweep.scenarios) * 2
    quick = parse_sweep(study_definition(quick=True), source="quick")
    assert 3 <= len(quick.scenarios) < len(sweep.scenarios)
    assert quick.episodes < episodes
    assert len(quick.runs()) < len(sweep.runs()) / 10
    for run in quick.runs():
        assert place(run.algorithm, dict(run.params), quick.episodes)


def test_place_names_the_parts_a_setting_belongs_to() -> None:
    e = 2000
    d = centre("qlearning-egreedy", e)
    assert sorted(place("qlearning-egreedy", d, e), key=str) == sorted(
        [("grid", (d["epsilon_final"], d["alpha"])), ("gamma", d["gamma"]),
         ("anneal", e)], key=str)
    assert place("qlearning-egreedy", {**d, "alpha": 0.7, "epsilon_final": 0.1}, e) == [
        ("grid", (0.1, 0.7))]
    # a gamma of the row other than the default (the default itself is in every part)
    off = next(g for g in GAMMAS if g != d["gamma"])
    assert place("qlearning-egreedy", {**d, "gamma": off}, e) == [("gamma", off)]
    assert place("qlearning-egreedy", {**d, "anneal_episodes": 1000}, e) == [
        ("anneal", 1000)]
    assert place("qlearning-egreedy", {**d, "gamma": off, "alpha": 0.7}, e) == []
    assert place("qlearning-egreedy", {**d, "schedule": "linear"}, e) == []
    q = centre("qirl", e)
    assert "anneal_episodes" not in q
    assert [p for p, _ in place("qirl", q, e)] == ["grid", "gamma"]


# ---------------------------------------------------------------------------------------------
# Sensitivity and the rule, on constructed rows
# ---------------------------------------------------------------------------------------------
def test_sensitivity_is_best_minus_worst_and_the_share_within_five_hundredths() -> None:
    rng = np.random.default_rng(1)
    for _ in range(50):
        m = rng.uniform(0, 1, size=rng.integers(2, 30))
        s, w = sensitivity(m)
        best = max(m)
        assert float(s) == best - min(m)
        on = 0
        for x in m:  # plain loop
            if best - x <= 0.05:
                on += 1
        assert float(w) == on / len(m)
    # a missing setting (NaN) is left out of both
    s, w = sensitivity(np.array([0.9, np.nan, 0.8, 0.88]))
    assert float(s) == pytest.approx(0.1)
    assert float(w) == pytest.approx(2 / 3)
    # along axis 0: one value per column
    s, w = sensitivity(np.array([[0.9, 0.5], [0.7, 0.5]]))
    assert np.allclose(s, [0.2, 0.0])
    assert np.allclose(w, [0.5, 1.0])


E = 2000


def constructed_rows(quality: dict[str, Any], layouts: int = 8, noise: float = 0.01,
                     shuffle: bool = False) -> list[dict[str, Any]]:
    """Result rows of the heat-map grid of each learner in ``quality``: ``quality[alg](i, j)``
    is the quality of the setting at exploration index i, alpha index j, to which a
    layout-dependent term (``noise`` x a fixed pattern symmetric about 0) is added; with
    ``shuffle``, each setting gets its own order of the pattern over the layouts. With an odd
    number of layouts the median of every setting is ``quality[alg](i, j)`` exactly."""
    rows = []
    pattern = np.linspace(-1, 1, layouts)
    order = np.random.default_rng(7)
    for alg, f in quality.items():
        d = centre(alg, E)
        ex = axis(alg, EXPLORATION[alg])
        al = axis(alg, "alpha")
        for i, e in enumerate(ex):
            for j, a in enumerate(al):
                hp = {**d, EXPLORATION[alg]: e, "alpha": a}
                shift = order.permutation(pattern) if shuffle else pattern
                for n in range(layouts):
                    rows.append({
                        "run_id": f"{alg}-{i}-{j}-{n}", "algorithm": alg,
                        "scenario": f"layout-{n:03d}", "formulation": "paper", "seed": 0,
                        "hyperparameters": hp, "quality": float(f(i, j) + noise * shift[n]),
                        "reached_destination": True, "behaviour_episodes": 100,
                        "behaviour_sustained_episodes": None, "greedy_episodes": 50})
    return rows


def flat(level: float) -> Any:
    return lambda i, j: level


def steep(i: int, j: int) -> float:  # sensitive: half the grid far below the best
    return 0.9 if i + j >= 4 else 0.4


def test_the_rule_says_supported_where_qirl_is_flat_and_the_baselines_are_not() -> None:
    a = analyse(constructed_rows({QIRL: flat(0.9), BASELINES[0]: steep, BASELINES[1]: steep}),
                episodes=E)
    v = a["verdicts"]["paper"]
    assert v["verdict"] == SUPPORTED, v["reason"]
    g = a["table"]["paper"][QIRL]["grid"]
    assert g["spread"] == pytest.approx(0.0, abs=1e-12)
    assert g["plateau"] == 1.0
    gb = a["table"]["paper"][BASELINES[0]]["grid"]
    assert gb["spread"] == pytest.approx(0.5)
    assert gb["plateau"] == 15 / 25  # i + j >= 4 on a 5 x 5 grid: 15 cells
    c = v["comparisons"][BASELINES[0]]
    assert c["d_spread"] == pytest.approx(0.5)
    assert c["d_plateau"] == pytest.approx(10 / 25)
    assert c["d_spread_low"] > 0
    assert c["d_plateau_low"] > 0
    assert "QiRL spread 0.000, plateau 1.00" in v["reason"]
    # the default cell is the middle one
    assert g["default"] == (2, 2)
    assert g["medians"][2][2] == pytest.approx(0.9)


def test_the_rule_says_contradicted_where_qirl_is_the_sensitive_one() -> None:
    v = analyse(constructed_rows({QIRL: steep, BASELINES[0]: flat(0.9),
                                  BASELINES[1]: steep}), episodes=E)["verdicts"]["paper"]
    assert v["verdict"] == CONTRADICTED
    assert f"more sensitive than {BASELINES[0]}" in v["reason"]


@pytest.mark.parametrize(("qirl", "other", "why"), [
    # as flat as a baseline: no advantage
    (flat(0.9), flat(0.8), "not less sensitive than qlearning-egreedy"),
    # less sensitive than both, but on a narrow plateau of its own
    (lambda i, j: 0.9 if i == 2 else 0.8, None, "plateau covers less than 50%"),
])
def test_the_rule_says_not_supported_without_a_clear_advantage(qirl: Any, other: Any,
                                                              why: str) -> None:
    def steeper(i: int, j: int) -> float:
        return 0.9 if i == 2 and j == 2 else 0.2

    base0 = other if other is not None else steeper
    v = analyse(constructed_rows({QIRL: qirl, BASELINES[0]: base0, BASELINES[1]: steeper}),
                episodes=E)["verdicts"]["paper"]
    assert v["verdict"] == NOT_SUPPORTED
    assert why in v["reason"]


def test_the_rule_says_inconclusive_within_the_resampling_noise() -> None:
    # QiRL's one low setting 0.03 below the rest, the baselines' 0.06 (off their plateau);
    # every setting's median exact, but each setting's layouts spread +-0.3 in its own order
    def corner(depth: float) -> Any:
        return lambda i, j: 0.8 - depth * (i == 0 and j == 0)

    rows = constructed_rows({QIRL: corner(0.03), BASELINES[0]: corner(0.06),
                             BASELINES[1]: corner(0.06)}, layouts=5, noise=0.3, shuffle=True)
    a = analyse(rows, episodes=E)
    assert a["table"]["paper"][QIRL]["grid"]["spread"] == pytest.approx(0.03)
    assert a["table"]["paper"][QIRL]["grid"]["plateau"] == 1.0
    assert a["table"]["paper"][BASELINES[0]]["grid"]["plateau"] == 24 / 25
    v = a["verdicts"]["paper"]
    assert v["verdict"] == INCONCLUSIVE, v["reason"]
    assert "not beyond the resampling noise" in v["reason"]
    for c in v["comparisons"].values():
        assert c["d_spread"] == pytest.approx(0.03)
        assert c["d_plateau"] == pytest.approx(1 / 25)
        assert c["d_spread_low"] < 0 < c["d_spread_high"]


def test_the_bootstrap_bounds_recompute_with_plain_loops() -> None:
    rows = constructed_rows({QIRL: lambda i, j: 0.9 - 0.01 * i, BASELINES[0]: steep},
                            layouts=4, noise=0.2)
    a = analyse(rows, episodes=E)
    c = a["verdicts"]["paper"]["comparisons"][BASELINES[0]]
    draws = np.random.default_rng(np.random.SeedSequence(robustness.BOOTSTRAP_SEED)).integers(
        0, 4, size=(robustness.BOOTSTRAP_RESAMPLES, 4))
    q = {alg: np.array([[r["quality"] for r in sorted(
        (r for r in rows if r["algorithm"] == alg and r["hyperparameters"][EXPLORATION[alg]]
         == e and r["hyperparameters"]["alpha"] == al), key=lambda r: r["scenario"])]
        for e in axis(alg, EXPLORATION[alg]) for al in axis(alg, "alpha")])
        for alg in (QIRL, BASELINES[0])}
    ds, dw = [], []
    for d in draws:
        s, w = {}, {}
        for alg, m in q.items():
            med = [float(np.median(row[d])) for row in m]
            s[alg] = max(med) - min(med)
            w[alg] = sum(1 for x in med if max(med) - x <= 0.05) / len(med)
        ds.append(s[BASELINES[0]] - s[QIRL])
        dw.append(w[QIRL] - w[BASELINES[0]])
    assert c["d_spread_low"] == pytest.approx(np.quantile(ds, 0.05), abs=1e-12)
    assert c["d_spread_high"] == pytest.approx(np.quantile(ds, 0.95), abs=1e-12)
    assert c["d_plateau_low"] == pytest.approx(np.quantile(dw, 0.05), abs=1e-12)
    assert c["d_plateau_high"] == pytest.approx(np.quantile(dw, 0.95), abs=1e-12)


def test_the_rule_needs_qirl_a_baseline_two_settings_and_three_layouts() -> None:
    def verdict_of(rows: list[dict[str, Any]]) -> dict[str, Any]:
        return analyse(rows, episodes=E)["verdicts"]["paper"]

    assert verdict_of(constructed_rows({QIRL: flat(0.9)}))["verdict"] == INCONCLUSIVE
    assert verdict_of(constructed_rows({b: steep for b in BASELINES}))["verdict"] == (
        INCONCLUSIVE)
    v = verdict_of(constructed_rows({QIRL: flat(0.9), BASELINES[0]: steep}, layouts=2))
    assert (v["verdict"], v["reason"]) == (INCONCLUSIVE, "2 layouts, fewer than 3")
    one = [r for r in constructed_rows({QIRL: flat(0.9), BASELINES[0]: steep})
           if r["algorithm"] != QIRL or r["run_id"].startswith(f"{QIRL}-2-2-")]
    v = verdict_of(one)
    assert v["verdict"] == INCONCLUSIVE
    assert "fewer than two settings for qirl" in v["reason"]
    # one baseline is enough for the rule
    assert verdict_of(constructed_rows({QIRL: flat(0.9), BASELINES[1]: steep}))[
        "verdict"] == SUPPORTED
    assert sensitivity_verdict({}, 10)["verdict"] == INCONCLUSIVE


# ---------------------------------------------------------------------------------------------
# Behaviour verdicts at two annealing lengths
# ---------------------------------------------------------------------------------------------
def behaviour_rows(qirl: list[int | None], by_anneal: dict[tuple[str, int], list[int | None]]
                   ) -> list[dict[str, Any]]:
    rows = []

    def add(alg: str, hp: dict[str, Any], values: list[int | None]) -> None:
        for n, v in enumerate(values):
            rows.append({"algorithm": alg, "scenario": f"layout-{n:03d}",
                         "formulation": "arrive", "hyperparameters": hp, "quality": 0.9,
                         "reached_destination": True, "behaviour_episodes": v,
                         "behaviour_sustained_episodes": None if v is None else v + 100})

    add(QIRL, centre(QIRL, E), qirl)
    for (alg, anneal), values in by_anneal.items():
        add(alg, {**centre(alg, E), "anneal_episodes": anneal}, values)
    # a setting off the defaults: must not enter the comparison
    add(BASELINES[0], {**centre(BASELINES[0], E), "alpha": 0.9}, [1] * len(qirl))
    return rows


def test_behaviour_verdicts_compare_qirl_with_each_baseline_at_both_annealing_lengths() -> None:
    fast = [100, 110, 120, 130, 140, 150]
    rows = behaviour_rows(fast, {
        (BASELINES[0], E): [800, 900, 1000, 1100, None, None],     # QiRL 4x+ faster: C1 met
        (BASELINES[0], E // 2): [30, 40, 50, 60, 70, 80],          # the baseline faster
        (BASELINES[1], E): [300, 310, 320, 330, 340, 350],         # QiRL faster: C2 met
        (BASELINES[1], E // 2): [100, 110, 120, 130, 140, 150]})   # equal: no difference
    out = behaviour_verdicts(rows, E)
    got = {(r["baseline"], r["anneal_episodes"], r["metric"]): r for r in out}
    assert len(got) == len(out) == 8
    assert {r["claim"] for r in out if r["baseline"] == BASELINES[0]} == {"C1"}
    assert {r["claim"] for r in out if r["baseline"] == BASELINES[1]} == {"C2"}
    t = got[(BASELINES[0], E, "behaviour")]["test"]
    assert (t.verdict, t.median_a, t.median_b, t.n_a, t.reaching_b) == (
        SUPPORTED, 125.0, 1050.0, 6, 4)
    assert t.ratio == pytest.approx(125 / 1050)
    assert got[(BASELINES[0], E // 2, "behaviour")]["test"].verdict == CONTRADICTED
    assert got[(BASELINES[1], E, "behaviour")]["test"].verdict == SUPPORTED
    assert got[(BASELINES[1], E // 2, "behaviour")]["test"].verdict == NOT_SUPPORTED
    s = got[(BASELINES[1], E, "behaviour-sustained")]["test"]
    assert (s.median_a, s.median_b) == (225.0, 425.0)

    # Holm's step-down adjustment, one family per metric, by a plain loop
    holm_adjust(out)
    for metric in ("behaviour", "behaviour-sustained"):
        family = [r for r in out if r["metric"] == metric]
        for field, key in (("p_value", "p_holm"), ("p_value_opposite", "p_opposite_holm")):
            ps = sorted((getattr(r["test"], field), i) for i, r in enumerate(family))
            m, running = len(ps), 0.0
            for rank, (p, i) in enumerate(ps):
                running = max(running, (m - rank) * p)
                assert family[i][key] == pytest.approx(min(1.0, running), rel=1e-12)
        for r in family:
            t = r["test"]
            want = (r["p_holm"] < 0.05 if t.verdict == SUPPORTED else
                    r["p_opposite_holm"] < 0.05 if t.verdict == CONTRADICTED else None)
            assert r["holds_holm"] == want


# ---------------------------------------------------------------------------------------------
# The quick study, end to end
# ---------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_the_quick_study_runs_end_to_end_and_reports_its_data(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(robustness, "QUICK_EPISODES", 60)
    out = tmp_path / "study"
    assert main(["sweep", "--study", "robustness", "--quick", "--out", str(out),
                 "--workers", "2", "--no-progress"]) == 0
    text = capsys.readouterr().out
    rows = results(out)
    definition = study_definition(quick=True)
    assert len(rows) == len(parse_sweep(definition, source="q").runs())
    assert text.startswith(f"{len(rows)} runs ({len(rows)} run now")

    # the numbers, computed here from the rows alone
    md = (out / "report" / "robustness.md").read_text(encoding="utf-8")
    for form in ("paper", "arrive"):
        for alg in RULE:
            d = centre(alg, 60)
            cells: dict[tuple[float, float], list[float]] = defaultdict(list)
            for r in rows:
                hp = r["hyperparameters"]
                rest = {k: v for k, v in hp.items() if k not in (EXPLORATION[alg], "alpha")}
                if (r["formulation"], r["algorithm"]) == (form, alg) and rest == {
                        k: v for k, v in d.items() if k not in (EXPLORATION[alg], "alpha")}:
                    cells[(hp[EXPLORATION[alg]], hp["alpha"])].append(r["quality"])
            assert len(cells) == 9
            medians = [float(np.median(q)) for q in cells.values()]
            best = max(medians)
            on = sum(1 for m in medians if best - m <= 0.05)
            assert (f"| `{form}` | {alg} | 9 | {best:.3f} | {min(medians):.3f} | "
                    f"**{best - min(medians):.3f}** | **{on / 9:.2f}** |") in md
            for q in cells.values():
                q25, q50, q75 = np.percentile(q, [25, 50, 75])
                assert f"{q50:.3f} [{q25:.3f}, {q75:.3f}]" in md
        want = analyse(rows, episodes=60)["verdicts"][form]
        assert f"{form}: claim {want['verdict']} (" in text
        assert f"| `{form}` | {want['verdict']} |" in md
        # the gamma row of the compact table
        for alg in RULE:
            d = centre(alg, 60)
            cells_g = []
            for g in GAMMAS:
                q = [r["quality"] for r in rows if (r["formulation"], r["algorithm"]) == (
                    form, alg) and r["hyperparameters"] == {**d, "gamma": g}]
                assert len(q) == 3
                cells_g.append(f"{np.median(q):.3f}" + "*" * (g == d["gamma"]))
            last = "-"
            if alg in BASELINES:
                half = [r["quality"] for r in rows if (r["formulation"], r["algorithm"]) == (
                    form, alg) and r["hyperparameters"] == {**d, "anneal_episodes": 30}]
                assert len(half) == 3
                last = f"{np.median(half):.3f}"
            assert f"| `{form}` | {alg} | {' | '.join(cells_g)} | {last} |" in md
    assert "| `arrive` | C1 | qlearning-egreedy | 30 episodes | behaviour |" in md
    assert "3 random layouts" in md
    assert "60 episodes per run" in md

    # the figure and a self-contained HTML page
    assert (out / "report" / "robustness.png").read_bytes().startswith(b"\x89PNG\r\n\x1a\n")
    assert (out / "report" / "robustness.svg").read_text(encoding="utf-8").lstrip().startswith(
        "<?xml")
    page = (out / "report" / "robustness.html").read_text(encoding="utf-8")
    assert 'src="data:image/png;base64,' in page
    assert not re.search(r'src="(?!data:)', page)

    # resuming a finished study runs nothing and rebuilds the same report
    assert main(["sweep", "--study", "robustness", "--quick", "--out", str(out), "--workers",
                 "2", "--no-progress", "--resume"]) == 0
    assert capsys.readouterr().out.startswith(f"{len(rows)} runs (0 run now, {len(rows)} "
                                              "already done)")
    assert (out / "report" / "robustness.md").read_text(encoding="utf-8") == md
