"""Tests of uavqirl.reporting.documents.report on constructed data with known values.

The report's tables are parsed back and compared with statistics computed here; the verdicts
are checked to flip when the data do; the statistics are checked against scipy and t tables;
the facts about the paper's MDP against a brute force over every cell-only policy of a 3 x 3
grid, simulated here with the paper's rules typed in again.
"""

from __future__ import annotations

import base64
import dataclasses
import itertools
import json
import math
import os
import re
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from tests.shared import ALGORITHMS, TINY_TOML
from uavqirl import Scenario
from uavqirl.reporting.documents import report as rp

T975 = {1: 12.706204736174707, 2: 4.302652729749464, 3: 3.182446305284263,
        4: 2.7764451051977987, 5: 2.5705818366147395}
LABELS = {"qirl": "QiRL", "qirl-grover": "QiRL (Grover)",
          "qlearning-egreedy": "Q-learning, ε-greedy",
          "qlearning-boltzmann": "Q-learning, Boltzmann"}
SEEDS = [0, 1, 2, 3, 4]
BUDGET = 100
HOME = [(0, 2), (1, 2), (2, 2), (2, 1), (2, 0)]
LOOP = [(0, 2), (1, 2)] * 5 + [(0, 2)]
MOVES = ((0, 1), (0, -1), (-1, 0), (1, 0))  # the paper's actions: +y, -y, -x, +x

FAST_ETT = [20, 20, 30, 20, 40]
SLOW_ETT = [80, 90, None, 70, 100]
MID_ETT = [40, 50, 60, 40, 50]
GOOD_Q = [0.95, 0.97, 0.96, 0.98, 0.99]
BAD_Q = [0.70, 0.72, 0.75, 0.71, 0.73]


# ---------------------------------------------------------------------------------------------
# An independent model of the paper's MDP on the tiny grid, and its brute-force facts
# ---------------------------------------------------------------------------------------------
def simulate(field: np.ndarray, start: tuple[int, int], dest: tuple[int, int], steps: int,
             policy: dict[tuple[int, int], int]) -> tuple[float, bool, list[tuple[int, int]]]:
    n1, n2 = field.shape
    bonus = 10.0 * field.max()
    cell, total, path = start, 0.0, [start]
    for _ in range(steps):
        dx, dy = MOVES[policy[cell]]
        nxt = (cell[0] + dx, cell[1] + dy)
        if not (0 <= nxt[0] < n1 and 0 <= nxt[1] < n2):
            nxt, reward = cell, 0.0  # rebound: boundary reward 0
        elif nxt == dest:
            return total + bonus, True, [*path, nxt]
        else:
            reward = float(field[nxt])
        total += reward
        cell = nxt
        path.append(cell)
    return total, False, path


def shortest_paths(start: tuple[int, int], dest: tuple[int, int]) -> list[list[tuple[int, int]]]:
    dx, dy = dest[0] - start[0], dest[1] - start[1]
    steps = [(int(np.sign(dx)), 0)] * abs(dx) + [(0, int(np.sign(dy)))] * abs(dy)
    out = set()
    for order in itertools.permutations(range(len(steps))):
        cell, path = start, [start]
        for i in order:
            cell = (cell[0] + steps[i][0], cell[1] + steps[i][1])
            path.append(cell)
        out.add(tuple(path))
    return [list(p) for p in sorted(out)]


def best_shortest_esutr(field: np.ndarray, start: tuple[int, int], dest: tuple[int, int]
                        ) -> float:
    return max(np.mean([field[c] for c in p[1:]]) for p in shortest_paths(start, dest))


def test_paper_mdp_facts_against_brute_force(tiny: Scenario) -> None:
    field = tiny.reward_field()
    start, dest = tiny.start_cell, tiny.destination_cell
    bonus = 10.0 * field.max()
    cells = [(ix, iy) for ix in range(3) for iy in range(3) if (ix, iy) != dest]
    best_arriving, best_any = -math.inf, -math.inf
    for actions in itertools.product(range(4), repeat=len(cells)):
        total, arrived, path = simulate(field, start, dest, tiny.max_steps,
                                        dict(zip(cells, actions, strict=True)))
        best_any = max(best_any, total)
        if arrived:
            assert len(set(path)) == len(path)  # a cell-only policy that arrives: no revisit
            best_arriving = max(best_arriving, total)
    home = max(sum(field[c] for c in p[1:-1]) + bonus for p in shortest_paths(start, dest))
    optimum = 2.0 * best_any  # any positive number: fractions are checked against it
    facts = rp.paper_mdp_facts(tiny, optimum, best_shortest_esutr(field, start, dest))
    assert facts["home_return"] == pytest.approx(home)
    assert facts["once_bound"] == pytest.approx(field.sum() - field[start] - field[dest] + bonus)
    assert best_arriving <= facts["once_bound"] + 1e-12
    assert facts["loiter_arrives"] == 0.0
    assert facts["loiter_return"] <= best_any + 1e-12
    # it is the return of a real cell-only policy: shuttling between two cells after a path
    assert facts["loiter_return"] > facts["home_return"] - bonus
    assert facts["home_fraction"] == pytest.approx(home / optimum)
    assert facts["loiter_fraction"] == pytest.approx(facts["loiter_return"] / optimum)
    assert facts["shortest_steps"] == 4
    assert facts["max_steps"] == 10


# ---------------------------------------------------------------------------------------------
# Constructed data
# ---------------------------------------------------------------------------------------------
def make_data(tiny: Scenario, ett: dict[str, list[int | None]] | None = None,
              quality: dict[str, list[float]] | None = None) -> rp.ReportData:
    """4 algorithms x 5 seeds x 2 formulations with known values. ``ett``: the checkpoint
    episode at which each seed's quality first reaches 0.9 (None: never); ``quality``: final."""
    ett = {**{"qirl": FAST_ETT, "qirl-grover": FAST_ETT, "qlearning-egreedy": SLOW_ETT,
              "qlearning-boltzmann": MID_ETT}, **(ett or {})}
    quality = {**{"qirl": GOOD_Q, "qirl-grover": GOOD_Q, "qlearning-egreedy": GOOD_Q,
                  "qlearning-boltzmann": BAD_Q}, **(quality or {})}
    rng = np.random.default_rng(7)
    field = tiny.reward_field()
    sp = best_shortest_esutr(field, tiny.start_cell, tiny.destination_cell)
    episodes, checkpoints, runs, optima = [], [], [], []
    for formulation in ("paper", "arrive"):
        optima.append({"scenario": "tiny", "formulation": formulation,
                       "optimum_return": 5.0, "optimum_return_trajectory": json.dumps(HOME),
                       "esutr_optimum": 2.0, "esutr_trajectory": json.dumps(HOME),
                       "shortest_path_esutr": sp})
        for k, algorithm in enumerate(ALGORITHMS):
            for s in SEEDS:
                for e in range(1, BUDGET + 1):
                    episodes.append({"algorithm": algorithm, "scenario": "tiny",
                                     "formulation": formulation, "seed": s, "episode": e,
                                     "return": float(k + e / 10 + rng.normal()), "length": 10,
                                     "reached": False})
                hit = ett[algorithm][s]
                for e in range(10, BUDGET + 1, 10):
                    q = 0.95 if hit is not None and e >= hit else 0.5
                    checkpoints.append({"algorithm": algorithm, "scenario": "tiny",
                                        "formulation": formulation, "seed": s, "episode": e,
                                        "quality": q, "greedy_return": 5.0 * q,
                                        "greedy_esutr": None, "reached": False})
                arrives = s < 3 + (k % 2)  # 3 or 4 seeds of 5 arrive
                runs.append({
                    "algorithm": algorithm, "scenario": "tiny", "formulation": formulation,
                    "seed": s, "episodes": BUDGET,
                    "hyperparameters": json.dumps({"alpha": 0.1, "k": k}),
                    "final_return": float(3.0 + k + 0.37 * s ** 1.5),
                    "optimum_return": 5.0, "quality": quality[algorithm][s],
                    "greedy_esutr": 1.5 + 0.1 * s + 0.01 * k if arrives else None,
                    "esutr_optimum": 2.0, "reached": arrives,
                    "trajectory": json.dumps(HOME if arrives else LOOP),
                    "wall_s": 0.5 + 0.25 * s + k, "episodes_to_threshold": None,
                    "data_bits": 10.0 * (s + 1) + k,
                    "user_mean_rate_bps": json.dumps([0.1 * (s + 1), 0.02 * (k + 1)]),
                })
    rates = np.random.default_rng(2).dirichlet(np.ones(4), size=9)
    return rp.ReportData(
        episodes=pd.DataFrame(episodes), checkpoints=pd.DataFrame(checkpoints),
        runs=pd.DataFrame(runs), optima=pd.DataFrame(optima), scenarios={"tiny": tiny},
        policies={("tiny", "paper"): rp.QirlPolicy(seed=3, probabilities=rates)},
        meta={"package_version": "9.9.9", "date": "2025-01-02", "machine": "test box",
              "seeds": SEEDS, "episodes": BUDGET, "hyperparameters": {"qirl": {"alpha": 0.1}}},
    )


def markdown_table(text: str, heading: str) -> dict[str, list[str]]:
    """The table under a '### heading', as {first cell: cells}."""
    section = text.split(f"### {heading}\n", 1)[1]
    lines = [ln for ln in section.lstrip("\n").split("\n\n", 1)[0].splitlines()
             if ln.startswith("|")]
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    rows = {}
    for line in lines[2:]:
        cells = [c.strip() for c in line.strip("|").split("|")]
        assert len(cells) == len(header)
        rows[cells[0]] = cells
    return {"__header__": header, **rows}


def numbers(cell: str) -> list[float]:
    return [float(v) for v in re.findall(r"-?\d+(?:\.\d+)?(?:e[+-]?\d+)?", cell)]


@pytest.fixture(scope="module")
def built(tiny: Scenario, tmp_path_factory: pytest.TempPathFactory
          ) -> tuple[rp.ReportData, rp.ReportPaths]:
    data = make_data(tiny)
    return data, rp.build_report(data, tmp_path_factory.mktemp("report"))


# ---------------------------------------------------------------------------------------------
# The tables
# ---------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_report_tables_equal_the_data(built: tuple[rp.ReportData, rp.ReportPaths]) -> None:
    data, paths = built
    text = paths.markdown.read_text(encoding="utf-8")
    runs = data.runs
    # medians over the 5 seeds, never as +inf: sorted SLOW_ETT is 70, 80, 90, 100, never
    expected_ett = {"qirl": "20 (5/5 reached)", "qirl-grover": "20 (5/5 reached)",
                    "qlearning-egreedy": "90 (4/5 reached)",
                    "qlearning-boltzmann": "50 (5/5 reached)"}
    for formulation in ("paper", "arrive"):
        table = markdown_table(text, f"tiny · {formulation}")
        assert table["__header__"][2] == "episodes to q ≥ 0.9 (median; seeds reached)"
        for algorithm in ALGORITHMS:
            row = table[LABELS[algorithm]]
            r = runs[(runs["algorithm"] == algorithm) & (runs["formulation"] == formulation)]
            assert row[1] == "5"
            assert row[2] == expected_ett[algorithm]
            row = row[:3] + row[2:]  # the columns below as they were numbered
            mean, half = numbers(row[4])
            final = r["final_return"].to_numpy()
            assert mean == pytest.approx(final.mean(), rel=1e-3)
            assert half == pytest.approx(T975[4] * final.std(ddof=1) / math.sqrt(5), rel=1e-3)
            q = r["quality"].to_numpy()
            assert numbers(row[5]) == pytest.approx([np.median(q), q.min(), q.max()], abs=6e-4)
            esutr = np.array([v for v in r["greedy_esutr"] if v is not None and v == v])
            value, defined, n = numbers(row[6])
            assert value == pytest.approx(np.median(esutr), rel=1e-3)
            assert (defined, n) == (esutr.size, 5)
            assert float(row[7]) == pytest.approx(np.median(esutr) / 2.0 * 100, abs=0.06)
            assert row[8] == f"{int(r['reached'].sum())}/5"
            assert float(row[9]) == pytest.approx(r["data_bits"].mean(), rel=1e-3)
            user = np.mean([json.loads(v) for v in r["user_mean_rate_bps"]], axis=0)
            assert numbers(row[10]) == pytest.approx(user, rel=1e-3)
            assert float(row[11]) == pytest.approx(r["wall_s"].mean(), rel=1e-3)


@pytest.mark.slow
def test_never_reaching_seeds_show_as_never(tiny: Scenario, tmp_path: Path) -> None:
    data = make_data(tiny, ett={"qlearning-boltzmann": [None, None, None, 30, None]})
    rows = {s.algorithm: s for s in rp.summarise(data, "tiny", "paper")}
    boltz = rows["qlearning-boltzmann"]
    assert math.isinf(boltz.median_episodes_to_threshold)
    assert boltz.seeds_reaching_threshold == 1
    assert list(boltz.episodes_to_threshold) == [math.inf] * 3 + [30.0, math.inf]
    text = rp.build_report(data, tmp_path).markdown.read_text(encoding="utf-8")
    row = markdown_table(text, "tiny · paper")[LABELS["qlearning-boltzmann"]]
    assert row[2] == "never (1/5 reached)"


@pytest.mark.slow
def test_an_even_count_of_seeds_takes_the_mean_of_the_middle_two(tiny: Scenario,
                                                                  tmp_path: Path) -> None:
    # seed 4 left out: ε-greedy's 20, 30, never, 40 -> sorted 20, 30, 40, +inf -> 35;
    # Boltzmann's 30, never, never, 50 -> 30, 50, +inf, +inf -> (50 + inf) / 2: never
    data = make_data(tiny, ett={"qlearning-egreedy": [20, 30, None, 40, 90],
                                "qlearning-boltzmann": [30, None, None, 50, 60]})
    keep = {name: frame[frame["seed"] != 4] for name, frame in
            (("episodes", data.episodes), ("checkpoints", data.checkpoints),
             ("runs", data.runs))}
    data = dataclasses.replace(data, **keep)
    text = rp.build_report(data, tmp_path).markdown.read_text(encoding="utf-8")
    table = markdown_table(text, "tiny · paper")
    assert table[LABELS["qlearning-egreedy"]][2] == "35 (3/4 reached)"
    assert table[LABELS["qlearning-boltzmann"]][2] == "never (2/4 reached)"


def test_threshold_is_the_same_for_every_learner(tiny: Scenario) -> None:
    data = make_data(tiny)
    # at threshold 0.96 no checkpoint (quality 0.95 or 0.5) reaches: every learner never
    for s in rp.summarise(data, "tiny", "arrive", threshold=0.96):
        assert s.seeds_reaching_threshold == 0
    exact = pd.DataFrame({"algorithm": "qirl", "scenario": "tiny", "formulation": "paper",
                          "seed": 0, "episode": [50, 100, 150], "quality": [0.3, 0.9, 1.0]})
    assert list(rp.episodes_to_threshold(exact, 0.9)["episodes_to_threshold"]) == [100.0]
    ett = rp.episodes_to_threshold(data.checkpoints, 0.9)
    got = ett[(ett["algorithm"] == "qirl") & (ett["formulation"] == "paper")]
    assert list(got["episodes_to_threshold"]) == [float(e) for e in FAST_ETT]


# ---------------------------------------------------------------------------------------------
# Verdicts
# ---------------------------------------------------------------------------------------------
def outcomes(data: rp.ReportData, formulation: str = "paper", metric: str = "greedy"
             ) -> dict[str, str]:
    """Each claim's verdict at threshold 0.9: speed claims under ``metric``, C3 and C4 under
    final quality."""
    out = {}
    for v in rp.claim_verdicts(data):
        if v.formulation != formulation:
            continue
        if v.metric == "final-quality" or (v.metric == metric and v.threshold == 0.9):
            assert v.claim not in out
            out[v.claim] = v.verdict
    return out


def test_verdicts_supported_on_data_that_support_them(tiny: Scenario) -> None:
    got = outcomes(make_data(tiny))
    assert got == {"C1": "supported", "C2": "supported", "C3": "supported", "C4": "supported",
                   "C5": "supported"}


def test_verdicts_flip_when_the_data_do(tiny: Scenario) -> None:
    slower = make_data(tiny, ett={"qirl": SLOW_ETT, "qlearning-egreedy": FAST_ETT,
                                  "qlearning-boltzmann": FAST_ETT},
                       quality={"qirl": BAD_Q, "qlearning-boltzmann": GOOD_Q})
    got = outcomes(slower)
    # significantly slower / worse by more than the margin: the opposite, not just "not"
    assert got == {"C1": "contradicted", "C2": "contradicted", "C3": "not supported",
                   "C4": "contradicted", "C5": "not supported"}
    c3 = outcomes(make_data(tiny, quality={"qlearning-boltzmann": GOOD_Q,
                                           "qlearning-egreedy": BAD_Q}))["C3"]
    assert c3 == "contradicted"  # Boltzmann significantly better


def test_verdicts_inconclusive_cases(tiny: Scenario) -> None:
    never = [None] * 5
    got = outcomes(make_data(tiny, ett={"qirl": never, "qlearning-egreedy": never,
                                        "qlearning-boltzmann": never}))
    assert got["C1"] == got["C2"] == got["C5"] == "inconclusive"  # nothing to compare
    (c1,) = [v for v in rp.claim_verdicts(make_data(tiny, ett={
        "qirl": never, "qlearning-egreedy": never}))
        if v.claim == "C1" and v.formulation == "paper" and v.metric == "greedy"
        and v.threshold == 0.9]
    assert c1.verdict == "inconclusive"
    assert (c1.reaching_a, c1.reaching_b) == (0, 0)
    assert math.isnan(c1.p_value)  # decided by the guard: no test, in no Holm family
    assert math.isnan(c1.p_value_holm)
    # every seed at the first checkpoint (the greedy floor): a floor, not a finding
    got = outcomes(make_data(tiny, ett={"qirl": [10] * 5, "qlearning-egreedy": [10] * 5}))
    assert got["C1"] == "inconclusive"
    # right direction (ratio 0.5) but no significance
    got = outcomes(make_data(tiny, ett={"qirl": [10, 10, 10, 100, 100],
                                        "qlearning-egreedy": [20, 30, 10, 10, 100]}))
    assert got["C1"] == "inconclusive"
    # QiRL's quality interval straddles the margin, its mean within it (d = -0.03)
    got = outcomes(make_data(tiny, quality={"qirl": [0.99, 0.85, 0.99, 0.88, 0.99]}))
    assert got["C4"] == "inconclusive"
    # Boltzmann slightly lower but within noise
    got = outcomes(make_data(tiny, quality={"qlearning-boltzmann": [0.94, 0.97, 0.93, 0.99,
                                                                    0.90]}))
    assert got["C3"] == "inconclusive"


def test_trajectory_claims_not_applicable_where_flights_do_not_arrive(tiny: Scenario) -> None:
    data = make_data(tiny)
    runs = data.runs.copy()
    # 2 of 5 ε-greedy seeds arrive under paper: fewer than half
    egreedy = (runs["algorithm"] == "qlearning-egreedy") & (runs["formulation"] == "paper")
    runs.loc[egreedy, "reached"] = runs.loc[egreedy, "seed"] < 2
    data = rp.ReportData(episodes=data.episodes, checkpoints=data.checkpoints, runs=runs,
                         optima=data.optima, scenarios=data.scenarios)
    got = outcomes(data)
    assert got["C3"] == got["C4"] == "not applicable"
    assert got["C1"] == "supported"  # speed claims do not ask for arrival
    assert outcomes(data, "arrive")["C3"] == "supported"


def test_verdict_thresholds_of_the_rules(tiny: Scenario) -> None:
    # significantly faster, but not "much" faster: ratio 0.6 > 0.5
    got = outcomes(make_data(tiny, ett={"qirl": [60] * 5, "qlearning-egreedy": [100] * 5,
                                        "qlearning-boltzmann": [60, 60, 60, 60, 70]}))
    assert got["C1"] == "not supported"
    assert got["C2"] == "not supported"  # same median: ratio 1 is not faster
    got = outcomes(make_data(tiny, ett={"qirl": [50] * 5, "qlearning-egreedy": [100] * 5}))
    assert got["C1"] == "supported"  # ratio exactly 0.5
    # Boltzmann significantly below ε-greedy, yet near-optimal (median 0.96 >= 0.95)
    got = outcomes(make_data(tiny, quality={
        "qlearning-egreedy": [0.99, 0.99, 0.995, 0.999, 0.99],
        "qlearning-boltzmann": [0.96, 0.955, 0.96, 0.965, 0.96]}))
    assert got["C3"] == "not supported"
    # QiRL 0.03 below ε-greedy (within the margin) / 0.08 below (beyond it), tight intervals
    base = [0.95, 0.951, 0.949, 0.95, 0.95]
    got = outcomes(make_data(tiny, quality={"qlearning-egreedy": base,
                                            "qirl": [q - 0.03 for q in base]}))
    assert got["C4"] == "supported"
    got = outcomes(make_data(tiny, quality={"qlearning-egreedy": base,
                                            "qirl": [q - 0.08 for q in base]}))
    assert got["C4"] == "contradicted"
    # 0.08 below in the mean, but too noisy for the interval to clear the margin
    noisy = [0.95, 0.99, 0.91, 0.97, 0.93]
    got = outcomes(make_data(tiny, quality={"qlearning-egreedy": noisy,
                                            "qirl": [0.99, 0.7, 0.99, 0.75, 0.92]}))
    assert got["C4"] == "not supported"


@pytest.mark.slow
def test_verdict_numbers_and_rules_in_the_report(built: tuple[rp.ReportData, rp.ReportPaths]
                                                 ) -> None:
    data, paths = built
    text = paths.markdown.read_text(encoding="utf-8")
    table = markdown_table(text.replace("## Verdicts\n", "### Verdicts\n"), "Verdicts")
    assert table["__header__"][:4] == ["claim", "metric", "tiny · paper", "tiny · arrive"]
    records = json.loads(paths.verdicts.read_text(encoding="utf-8"))
    for claim in ("C1", "C2", "C3", "C4", "C5"):
        (row,) = [r for k, r in table.items() if k.startswith(f"{claim}:")]
        metric = "final-quality" if claim in ("C3", "C4") else "behaviour"
        assert row[1] == metric
        for formulation, cell in zip(("paper", "arrive"), row[2:4], strict=True):
            (rec,) = [r for r in records if r["claim"] == claim and r["metric"] == metric
                      and r["formulation"] == formulation
                      and r["threshold"] in (None, 0.9)]
            assert cell == rec["verdict"]
    assert "Mann-Whitney" in text
    assert "Welch" in text
    assert "p < 0.05" in text
    assert "## Threshold sweep" in text
    c1 = next(v for v in rp.claim_verdicts(data)
              if v.claim == "C1" and v.metric == "greedy" and v.threshold == 0.9)
    test = stats.mannwhitneyu(FAST_ETT, [80, 90, math.inf, 70, 100], alternative="less",
                              method="asymptotic", use_continuity=True)
    assert c1.p_value == pytest.approx(test.pvalue)
    assert c1.ratio == pytest.approx(20 / 90)
    assert f"| {test.pvalue:.3g} |" in text


def test_verdict_details_show_medians_whole_with_the_seeds_reached(
        built: tuple[rp.ReportData, rp.ReportPaths]) -> None:
    """A median of episodes in the details is shown as the report's tables show it: not cut
    to four digits (1450.5, 12345), 'never' for +inf (null), with the seeds that reached."""
    from uavqirl.reporting.document import Document, to_markdown
    from uavqirl.reporting.judgement.claims import claim_rules
    from uavqirl.reporting.judgement.verdicts import verdicts_section

    _, paths = built
    records = json.loads(paths.verdicts.read_text(encoding="utf-8"))
    for r in records:
        if (r["claim"], r["formulation"], r["metric"], r["threshold"]) == (
                "C1", "paper", "greedy", 0.9):
            r.update(median_a=1450.5, reaching_a=3, n_a=4, median_b=None, reaching_b=1, n_b=4)
        if (r["claim"], r["formulation"], r["metric"], r["threshold"]) == (
                "C2", "paper", "greedy", 0.9):
            r.update(median_a=12345.0, reaching_a=4, n_a=4)
    doc = Document()
    verdicts_section(doc, records, alpha=0.05, rules=claim_rules())
    text = to_markdown(doc)
    c1 = text.split("### C1:", 1)[1].split("### C2:", 1)[0]
    (row,) = [ln for ln in c1.splitlines() if ln.startswith("| tiny · paper | greedy |")]
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[4:6] == ["1450.5 (3/4 reached)", "never (1/4 reached)"]
    c2 = text.split("### C2:", 1)[1].split("### C3:", 1)[0]
    (row,) = [ln for ln in c2.splitlines() if ln.startswith("| tiny · paper | greedy |")]
    assert [c.strip() for c in row.strip("|").split("|")][4] == "12345 (4/4 reached)"


def test_verdicts_json_is_strict_and_has_every_field(
        built: tuple[rp.ReportData, rp.ReportPaths]) -> None:
    _, paths = built
    text = paths.verdicts.read_text(encoding="utf-8")
    records = json.loads(text, parse_constant=lambda c: pytest.fail(f"non-strict {c}"))
    fields = {"claim", "scenario", "formulation", "tuning", "metric", "threshold", "verdict",
              "a", "b", "ratio", "p_value", "p_value_opposite", "p_value_holm", "median_a",
              "median_b", "reaching_a", "reaching_b", "n_a", "n_b", "rule"}
    assert all(fields <= set(r) for r in records)
    # 3 speed claims x 4 metrics x 4 thresholds + C3, C4, in each of the 2 settings
    assert len(records) == (3 * 4 * 4 + 2) * 2
    assert {r["tuning"] for r in records} == {"tuned"}
    assert {r["threshold"] for r in records} == {0.8, 0.85, 0.9, 0.95, None}
    assert all(r["p_value"] is None for r in records if r["claim"] == "C4")


@pytest.mark.slow
def test_two_tunings_are_two_settings(tiny: Scenario, tmp_path: Path) -> None:
    data = make_data(tiny)
    slow = make_data(tiny, ett={"qirl": SLOW_ETT, "qlearning-egreedy": FAST_ETT})

    def both(name: str) -> pd.DataFrame:
        return pd.concat([getattr(data, name).assign(tuning="tuned"),
                          getattr(slow, name).assign(tuning="paper")], ignore_index=True)

    two = rp.ReportData(episodes=both("episodes"), checkpoints=both("checkpoints"),
                        runs=both("runs"), optima=data.optima, scenarios=data.scenarios)
    verdicts = [v for v in rp.claim_verdicts(two)
                if v.claim == "C1" and v.metric == "greedy" and v.threshold == 0.9
                and v.formulation == "paper"]
    assert {v.tuning: v.verdict for v in verdicts} == {"tuned": "supported",
                                                       "paper": "contradicted"}
    text = rp.build_report(two, tmp_path).markdown.read_text(encoding="utf-8")
    table = markdown_table(text.replace("## Verdicts\n", "### Verdicts\n"), "Verdicts")
    assert table["__header__"][2:] == ["tiny · paper · tuned", "tiny · paper · paper",
                                       "tiny · arrive · tuned", "tiny · arrive · paper"]


# ---------------------------------------------------------------------------------------------
# The documents
# ---------------------------------------------------------------------------------------------
def test_html_is_self_contained_and_embeds_the_figures(
        built: tuple[rp.ReportData, rp.ReportPaths]) -> None:
    _, paths = built
    page = paths.html.read_text(encoding="utf-8")
    refs = re.findall(r"""(?:src|href)\s*=\s*["']([^"']*)["']""", page, flags=re.I)
    assert refs
    assert all(r.startswith("data:") for r in refs)
    assert "<link" not in page.lower()
    assert "<script" not in page.lower()
    assert "url(" not in page
    assert "@import" not in page
    pngs = sorted(p for p in paths.figures if p.suffix == ".png")
    # the greedy quality, fig. 3(a), one trajectory figure per setting, the policy map of
    # tiny · paper
    assert [p.name for p in pngs] == sorted(["greedy_quality.png", "fig3a_returns.png",
                                             "fig3_trajectories_tiny_paper.png",
                                             "fig3_trajectories_tiny_arrive.png",
                                             "qirl_policy_tiny_paper.png"])
    embedded = [base64.b64decode(m) for m in
                re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', page)]
    assert sorted(embedded) == sorted(p.read_bytes() for p in pngs)
    assert "<table>" in page
    assert "<th>" in page
    text = paths.markdown.read_text(encoding="utf-8")
    for p in pngs:
        assert f"](figures/{p.name})" in text
        assert p.with_suffix(".svg").is_file()


def test_report_sections_and_provenance(built: tuple[rp.ReportData, rp.ReportPaths],
                                        tiny: Scenario) -> None:
    data, paths = built
    text = paths.markdown.read_text(encoding="utf-8")
    for heading in ("## Verdicts", "## Results", "## What the paper's MDP rewards",
                    "## Definitions", "## Provenance"):
        assert heading in text
    for metric in ("**quality**", "**episodes to threshold**", "**ESUTR**", "**data**",
                   "**wall time**", "**95% CI**", "**Mann-Whitney U**", "**return**"):
        assert metric in text
    assert "| package_version | 9.9.9 |" in text
    assert "| machine | test box |" in text
    assert "| seeds | [0, 1, 2, 3, 4] |" in text
    assert '{"alpha": 0.1, "k": 0}' in text  # the runs' hyperparameters
    field = tiny.reward_field()
    facts = rp.paper_mdp_facts(tiny, 5.0, best_shortest_esutr(field, tiny.start_cell,
                                                              tiny.destination_cell))
    assert f"{facts['home_fraction']:.1%} of the optimum" in text
    assert f"{facts['loiter_fraction']:.1%} of the optimum, never arriving" in text
    arrivals = int(data.runs[(data.runs["algorithm"] == "qirl")
                             & (data.runs["formulation"] == "paper")]["reached"].sum())
    assert f"QiRL {arrivals}/5" in text


def test_files_are_written_atomically(built: tuple[rp.ReportData, rp.ReportPaths]) -> None:
    _, paths = built
    root = paths.markdown.parent
    leftovers = [p for p in root.rglob("*") if p.name.endswith(".tmp") or p.name.startswith(".")]
    assert leftovers == []
    assert sorted(p.name for p in root.iterdir()) == ["figures", "report.html", "report.md",
                                                      "verdicts.json"]


@pytest.mark.slow
def test_failure_mid_write_leaves_no_partial_report(tiny: Scenario, tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    def broken(doc: object, title: str) -> str:
        raise RuntimeError("render failed")

    monkeypatch.setattr(rp, "to_html", broken)
    with pytest.raises(RuntimeError, match="render failed"):
        rp.build_report(make_data(tiny), tmp_path)
    assert not (tmp_path / "report.html").exists()
    assert [p for p in tmp_path.rglob("*") if p.name.endswith(".tmp")] == []

    # a failure once report.md's new text is on disk, before it replaces the old file
    (tmp_path / "report.md").write_text("old report", encoding="utf-8")
    real_replace = os.replace

    def broken_replace(src: Any, dst: Any) -> None:
        if Path(dst).name == "report.md":
            assert Path(src).stat().st_size > 1000  # the whole new report was written
            raise OSError("disk full")
        real_replace(src, dst)

    monkeypatch.setattr(rp, "to_html", lambda doc, title: "<html></html>")
    monkeypatch.setattr(os, "replace", broken_replace)
    with pytest.raises(OSError, match="disk full"):
        rp.build_report(make_data(tiny), tmp_path)
    monkeypatch.setattr(os, "replace", real_replace)
    assert (tmp_path / "report.md").read_text(encoding="utf-8") == "old report"
    assert not (tmp_path / "report.html").exists()
    assert [p for p in tmp_path.rglob("*") if p.name.endswith(".tmp")] == []


@pytest.mark.slow
def test_from_dir_round_trip(tiny: Scenario, tmp_path: Path) -> None:
    data = make_data(tiny)
    results = tmp_path / "results"
    results.mkdir()
    for name in ("episodes", "checkpoints", "runs", "optima"):
        getattr(data, name).to_parquet(results / f"{name}.parquet")
    (results / "meta.json").write_text(json.dumps(dict(data.meta)), encoding="utf-8")
    (results / "scenarios").mkdir()
    (results / "scenarios" / "tiny.toml").write_text(TINY_TOML, encoding="utf-8")
    (results / "policies").mkdir()
    policy = data.policies[("tiny", "paper")]
    np.save(results / "policies" / "qirl__tiny__paper__seed3.npy", policy.probabilities)
    # a policy file as uavqirl.agents.training.save_policy writes it: metadata JSON and tables
    arrive = np.random.default_rng(4).dirichlet(np.ones(4), size=18)
    meta = {"format": "uavqirl-policy", "algorithm": "qirl", "formulation": "arrive",
            "seed": 5, "scenario_toml": TINY_TOML}
    np.savez(results / "policies" / "run-1.npz", metadata=np.array(json.dumps(meta)),
             **{"table/probabilities": arrive, "table/value": np.zeros(18)})
    meta_b = {**meta, "algorithm": "qlearning-egreedy"}
    np.savez(results / "policies" / "run-2.npz", metadata=np.array(json.dumps(meta_b)),
             **{"table/q": np.zeros((18, 4))})
    loaded = rp.ReportData.from_dir(results)
    assert sorted(loaded.policies) == [("tiny", "arrive"), ("tiny", "paper")]
    assert loaded.policies[("tiny", "arrive")].seed == 5
    assert np.array_equal(loaded.policies[("tiny", "arrive")].probabilities, arrive)
    assert loaded.scenarios["tiny"] == tiny
    assert loaded.policies[("tiny", "paper")].seed == 3
    assert np.array_equal(loaded.policies[("tiny", "paper")].probabilities,
                          policy.probabilities)
    assert loaded.meta["machine"] == "test box"
    assert outcomes(loaded) == outcomes(data)
    paths = rp.build_report(loaded, tmp_path / "out")
    text = paths.markdown.read_text(encoding="utf-8")
    assert "(seed 3)" in text
    assert "(seed 5)" in text
    assert (tmp_path / "out" / "figures" / "qirl_policy_tiny_arrive.png").is_file()


def test_missing_columns_are_named(tiny: Scenario, tmp_path: Path) -> None:
    data = make_data(tiny)
    bad = rp.ReportData(episodes=data.episodes, checkpoints=data.checkpoints,
                        runs=data.runs.drop(columns=["wall_s"]), optima=data.optima,
                        scenarios=data.scenarios)
    with pytest.raises(ValueError, match=r"runs: missing column.*wall_s"):
        rp.build_report(bad, tmp_path)
    assert list(tmp_path.iterdir()) == []


def test_checkpoint_spacings_are_read_from_the_checkpoints() -> None:
    from uavqirl.reporting.numbers.summary import checkpoint_spacings

    def run(seed: int, episodes: list[int]) -> list[dict[str, Any]]:
        return [{"algorithm": "qirl", "scenario": "s", "formulation": "paper", "seed": seed,
                 "episode": e} for e in episodes]

    # every 10 and a last one after episode 15; one checkpoint only (after episode 100);
    # every 30 to 90, then 100
    table = pd.DataFrame(run(0, [10, 15]) + run(1, [100]) + run(2, [30, 60, 90, 100]))
    assert checkpoint_spacings(table) == [10, 30, 100]
    assert checkpoint_spacings(table.iloc[0:0]) == []


# ---------------------------------------------------------------------------------------------
# Findings: the report's opening paragraph, generated from the verdicts
# ---------------------------------------------------------------------------------------------
def record(claim: str, formulation: str, metric: str, verdict: str, **numbers: Any
           ) -> dict[str, Any]:
    """A verdict record typed in by hand, with the fields the findings read."""
    a, b = {"C1": ("qirl", "qlearning-egreedy"), "C4": ("qirl", "qlearning-egreedy")}[claim]
    return {"claim": claim, "scenario": "e", "formulation": formulation, "tuning": "tuned",
            "metric": metric, "threshold": None if metric == "final-quality" else 0.9,
            "verdict": verdict, "a": a, "b": b, "n_a": 5, "n_b": 5, "ratio": None,
            "median_a": None, "median_b": None, "difference": None, **numbers}


def test_findings_say_which_claims_hold_and_fail_and_change_with_a_verdict() -> None:
    from uavqirl.reporting.judgement.verdicts import findings_text

    records = [
        record("C1", "paper", "behaviour", "supported", ratio=0.3),
        record("C1", "arrive", "behaviour", "supported", ratio=0.4),
        record("C1", "paper", "greedy", "contradicted", ratio=2.5),
        record("C1", "arrive", "greedy", "contradicted", ratio=2.5),
        record("C4", "paper", "final-quality", "supported", difference=0.01),
        record("C4", "arrive", "final-quality", "supported", difference=-0.02),
    ]
    text = findings_text(records)
    assert text.startswith("**Findings.** Over 2 settings, at θ = 0.9 and α = 0.05")
    assert ("C1, QiRL converges much faster than Q-learning with ε-greedy exploration, holds "
            "under the paper's metric (behaviour: supported in 2 of 2 settings; r 0.3 to 0.4) "
            "and fails under ours (greedy: contradicted in 2 of 2 settings; r 2.5).") in text
    assert ("holds under final quality (supported in 2 of 2 settings; d -0.02 to 0.01).") \
        in text
    # one verdict changes: the paragraph says so, with the new number
    records[1] = record("C1", "arrive", "behaviour", "contradicted", ratio=3.0)
    records[5] = record("C4", "arrive", "final-quality", "not supported", difference=-0.2)
    changed = findings_text(records)
    assert ("holds in some settings and fails in others under the paper's metric (behaviour: "
            "supported in 1, contradicted in 1 of 2 settings; r 0.3 to 3)") in changed
    assert ("holds in some settings and fails in others under final quality (supported in 1, "
            "not supported in 1 of 2 settings; d -0.2 to 0.01)") in changed
    # only B never reaches θ: r = 0; only A: r = ∞ (a null ratio with A's median null)
    records[2] = record("C1", "paper", "greedy", "contradicted", median_b=40.0)
    assert "r 2.5 to ∞" in findings_text(records)


@pytest.mark.slow
def test_the_report_opens_with_the_findings(built: tuple[rp.ReportData, rp.ReportPaths],
                                            tiny: Scenario, tmp_path: Path) -> None:
    _, paths = built
    text = paths.markdown.read_text(encoding="utf-8")
    first = text.split("\n\n")[1]  # the paragraph after the title
    assert first.startswith("**Findings.** Over 2 settings")
    assert text.index("**Findings.**") < text.index(" runs: ") < text.index("## Verdicts")
    # the constructed data support every claim under our metric in both settings, with the
    # medians typed in above: r = 20/90 (C1), 20/50 (C2), 50/90 (C5); median final qualities
    # 0.72 (BAD_Q) and 0.97 (GOOD_Q); d = 0 (both GOOD_Q)
    for claim, r in (("C1", "0.222"), ("C2", "0.4"), ("C5", "0.556")):
        sentence = first.split(f"{claim}, ", 1)[1].split(". C", 1)[0]
        assert f"holds under ours (greedy: supported in 2 of 2 settings; r {r})" in sentence \
            or f"and ours (greedy: supported in 2 of 2 settings; r {r})" in sentence
    assert ("holds under final quality (supported in 2 of 2 settings; median q 0.72 "
            "(Q-learning, Boltzmann) against 0.97 (Q-learning, ε-greedy))") in first
    assert "holds under final quality (supported in 2 of 2 settings; d 0)" in first
    page = paths.html.read_text(encoding="utf-8")
    assert page.index("<p><strong>Findings.</strong> Over 2 settings") < page.index(" runs: ")
    # the same report of data where QiRL is the slower learner: the findings turn
    slower = make_data(tiny, ett={"qirl": SLOW_ETT, "qlearning-egreedy": FAST_ETT,
                                  "qlearning-boltzmann": FAST_ETT},
                       quality={"qirl": BAD_Q, "qlearning-boltzmann": GOOD_Q})
    turned = rp.build_report(slower, tmp_path).markdown.read_text(encoding="utf-8")
    first = turned.split("\n\n")[1]
    assert "ours (greedy: contradicted in 2 of 2 settings" in first
    assert "C4, QiRL's trajectory is as good as ε-greedy's (\"equivalently optimal\"), fails" \
        in first


def test_the_greedy_quality_caption_says_its_bands_are_clipped(
        built: tuple[rp.ReportData, rp.ReportPaths]) -> None:
    _, paths = built
    text = paths.markdown.read_text(encoding="utf-8")
    (caption,) = re.findall(r"\n\*(Quality q of the greedy rollout[^\n]*)\*\n", text)
    assert "band, drawn clipped to the range of q, 0 to 1" in caption
    (fig3a,) = re.findall(r"\n\*(Episode return of the behaviour policy[^\n]*)\*\n", text)
    assert "clipped" not in fig3a  # a return over the optimum has no fixed range
