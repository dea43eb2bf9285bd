"""Every number of ``verdicts.json`` recomputed here, independently, from the tables alone.

A small real reproduction (a 3 x 3 scenario, every learner, both formulations, 4 seeds) and a
synthetic set of tables (two tunings, seeds chosen to reach every verdict word) are decided by
the package; this file then recomputes, with plain Python loops over the tables' rows, its own
median, moving mean, ratio, Holm adjustment and Welch interval (scipy only for the
Mann-Whitney U p values, as the rules name it, and for Student's t quantile), the four
convergence figures of every run from ``episodes.parquet``, ``checkpoints.parquet`` and
``optima.parquet``, and every verdict, and compares them field by field.
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from tests.shared import TINY_TOML
from uavqirl import Scenario
from uavqirl.reporting.documents.report import ReportData, build_report
from uavqirl.reporting.numbers.convergence import convergence_table
from uavqirl.studies.reproduce import ReproduceConfig, reproduce

INF = math.inf
WINDOW = 20  # the behaviour figures' moving window, typed again
THRESHOLDS = (0.8, 0.85, 0.9, 0.95)
ALPHA = 0.05
SPEED = {"C1": ("qirl", "qlearning-egreedy", 0.5, False),
         "C2": ("qirl", "qlearning-boltzmann", 1.0, True),
         "C5": ("qlearning-boltzmann", "qlearning-egreedy", 1.0, True)}
QUALITY = {"C3": ("qlearning-boltzmann", "qlearning-egreedy"),
           "C4": ("qirl", "qlearning-egreedy")}
METRICS = ("greedy", "greedy-sustained", "behaviour", "behaviour-sustained")


# ---------------------------------------------------------------------------------------------
# The independent recomputation
# ---------------------------------------------------------------------------------------------
def median(values: list[float]) -> float:
    v = sorted(values)
    n = len(v)
    if n % 2:
        return v[n // 2]
    lo, hi = v[n // 2 - 1], v[n // 2]
    return INF if INF in (lo, hi) else (lo + hi) / 2


def first_reaching(episodes: list[int], hits: list[bool]) -> float:
    for e, h in zip(episodes, hits, strict=True):
        if h:
            return float(e)
    return INF


def first_sustained(episodes: list[int], hits: list[bool]) -> float:
    found = INF
    for e, h in zip(reversed(episodes), reversed(hits), strict=True):
        if not h:
            break
        found = float(e)
    return found


def tuning_of(row: Any) -> str:
    return str(row["tuning"]) if "tuning" in row.index else "tuned"


def figures(episodes: pd.DataFrame, checkpoints: pd.DataFrame, optima: pd.DataFrame,
            theta: float) -> dict[tuple[Any, ...], dict[str, float]]:
    """Per run (algorithm, scenario, formulation, tuning, seed): the four figures and floors."""
    best = {}
    for _, o in optima.iterrows():
        best[(o["scenario"], o["formulation"])] = float(o["optimum_return"])
    returns: dict[tuple[Any, ...], list[tuple[int, float]]] = defaultdict(list)
    for _, r in episodes.iterrows():
        key = (r["algorithm"], r["scenario"], r["formulation"], tuning_of(r), int(r["seed"]))
        returns[key].append((int(r["episode"]), float(r["return"])))
    quality: dict[tuple[Any, ...], list[tuple[int, float]]] = defaultdict(list)
    for _, r in checkpoints.iterrows():
        key = (r["algorithm"], r["scenario"], r["formulation"], tuning_of(r), int(r["seed"]))
        quality[key].append((int(r["episode"]), float(r["quality"])))
    out = {}
    for key in set(returns) | set(quality):
        ret = [v for _, v in sorted(returns[key])]
        target = theta * best[(key[1], key[2])]
        ends, hits = [], []
        for e in range(WINDOW, len(ret) + 1):
            total = 0.0
            for v in ret[e - WINDOW:e]:
                total += v
            ends.append(e)
            hits.append(total / WINDOW >= target)
        cps = sorted(quality[key])
        cp_e = [e for e, _ in cps]
        cp_hit = [q >= theta for _, q in cps]
        out[key] = {"greedy": first_reaching(cp_e, cp_hit),
                    "greedy-sustained": first_sustained(cp_e, cp_hit),
                    "behaviour": first_reaching(ends, hits),
                    "behaviour-sustained": first_sustained(ends, hits),
                    "greedy_floor": float(cp_e[0]) if cp_e else math.nan,
                    "behaviour_floor": float(WINDOW)}
    return out


def p_less(a: list[float], b: list[float]) -> float:
    if len(set(a) | set(b)) == 1:
        return 1.0
    return float(stats.mannwhitneyu(a, b, alternative="less", method="asymptotic",
                                    use_continuity=True).pvalue)


def p_greater(a: list[float], b: list[float]) -> float:
    if len(set(a) | set(b)) == 1:
        return 1.0
    return float(stats.mannwhitneyu(a, b, alternative="greater", method="asymptotic",
                                    use_continuity=True).pvalue)


def speed(claim: str, a: list[float], b: list[float], floor: float, p: float | None = None,
          p_opp: float | None = None) -> dict[str, Any]:
    _, _, limit, strict = SPEED[claim]
    ma = median(a) if a else None
    mb = median(b) if b else None
    if ma is None or mb is None or (ma == INF and mb == INF):
        r = None
    elif mb == INF:
        r = 0.0
    elif ma == INF:
        r = INF
    else:
        r = ma / mb
    out = {"ratio": r, "median_a": ma, "median_b": mb, "n_a": len(a), "n_b": len(b),
           "reaching_a": sum(v != INF for v in a), "reaching_b": sum(v != INF for v in b),
           "p_value": None, "p_value_opposite": None, "arrived_a": None, "arrived_b": None,
           "difference": None, "low": None, "high": None}
    if len(a) < 3 or len(b) < 3 or out["reaching_a"] + out["reaching_b"] == 0 or (
            ma <= floor and mb <= floor):
        return {**out, "verdict": "inconclusive"}
    if p is None:
        p, p_opp = p_less(a, b), p_greater(a, b)
    assert p_opp is not None
    out.update(p_value=p, p_value_opposite=p_opp)
    if r is None:
        verdict = "contradicted" if p_opp < ALPHA else "inconclusive"
    else:
        meets = r < limit if strict else r <= limit
        if meets and p < ALPHA:
            verdict = "supported"
        elif p_opp < ALPHA:
            verdict = "contradicted"
        elif not meets:
            verdict = "not supported"
        else:
            verdict = "inconclusive"
    return {**out, "verdict": verdict}


def welch(a: list[float], b: list[float]) -> tuple[float, float, float]:
    na, nb = len(a), len(b)
    ma, mb = sum(a) / na, sum(b) / nb
    d = ma - mb
    if na < 2 or nb < 2:
        return d, math.nan, math.nan
    va = sum((x - ma) ** 2 for x in a) / (na - 1)
    vb = sum((x - mb) ** 2 for x in b) / (nb - 1)
    se2 = va / na + vb / nb
    if se2 == 0:
        return d, d, d
    df = se2 ** 2 / ((va / na) ** 2 / (na - 1) + (vb / nb) ** 2 / (nb - 1))
    half = float(stats.t.ppf(0.975, df)) * math.sqrt(se2)
    return d, d - half, d + half


def quality_claim(claim: str, runs: pd.DataFrame, setting: tuple[str, str, str]
                  ) -> dict[str, Any]:
    a_name, b_name = QUALITY[claim]
    groups: dict[str, list[tuple[float, bool]]] = {a_name: [], b_name: []}
    for _, r in runs.iterrows():
        if (r["scenario"], r["formulation"], tuning_of(r)) == setting and \
                r["algorithm"] in groups:
            groups[r["algorithm"]].append((float(r["quality"]), bool(r["reached"])))
    qa, qb = [q for q, _ in groups[a_name]], [q for q, _ in groups[b_name]]
    arr_a, arr_b = sum(x for _, x in groups[a_name]), sum(x for _, x in groups[b_name])
    out: dict[str, Any] = {"median_a": median(qa), "median_b": median(qb), "n_a": len(qa),
                           "n_b": len(qb), "arrived_a": arr_a, "arrived_b": arr_b,
                           "p_value": None, "p_value_opposite": None, "difference": None,
                           "low": None, "high": None, "ratio": None, "reaching_a": None,
                           "reaching_b": None}
    if arr_a * 2 < len(qa) or arr_b * 2 < len(qb):
        return {**out, "verdict": "not applicable"}
    if claim == "C3":
        if len(qa) < 3 or len(qb) < 3:
            return {**out, "verdict": "inconclusive"}
        p, p_opp = p_less(qa, qb), p_greater(qa, qb)
        out.update(p_value=p, p_value_opposite=p_opp)
        return {**out, "verdict": c3_verdict(out["median_a"], out["median_b"], p, p_opp)}
    d, lo, hi = welch(qa, qb)
    out.update(difference=d, low=None if math.isnan(lo) else lo,
               high=None if math.isnan(hi) else hi)
    if lo >= -0.05:
        verdict = "supported"
    elif hi < -0.05:
        verdict = "contradicted"
    elif d < -0.05 and not math.isnan(lo):
        verdict = "not supported"
    else:
        verdict = "inconclusive"
    return {**out, "verdict": verdict}


def c3_verdict(ma: float, mb: float, p: float, p_opp: float) -> str:
    if ma < 0.95 and p < ALPHA:
        return "supported"
    if p_opp < ALPHA:
        return "contradicted"
    if ma >= 0.95 or ma >= mb:
        return "not supported"
    return "inconclusive"


def holm_by_hand(p: list[float]) -> list[float]:
    order = sorted(range(len(p)), key=lambda i: p[i])
    out = [0.0] * len(p)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, (len(p) - rank) * p[i])
        out[i] = min(1.0, running)
    return out


def expected_verdicts(episodes: pd.DataFrame, checkpoints: pd.DataFrame, runs: pd.DataFrame,
                      optima: pd.DataFrame) -> list[dict[str, Any]]:
    rows = []
    settings = {(r["scenario"], r["formulation"], tuning_of(r)) for _, r in runs.iterrows()}
    for theta in THRESHOLDS:
        fig = figures(episodes, checkpoints, optima, theta)
        for setting in settings:
            for metric in METRICS:
                floor_key = "greedy_floor" if metric.startswith("greedy") else "behaviour_floor"
                for claim, (a, b, _, _) in SPEED.items():
                    ga = [v for k, v in sorted(fig.items()) if k[0] == a and k[1:4] == setting]
                    gb = [v for k, v in sorted(fig.items()) if k[0] == b and k[1:4] == setting]
                    floors = [v[floor_key] for v in ga + gb if not math.isnan(v[floor_key])]
                    floor = max(floors) if floors else math.nan
                    row = speed(claim, [v[metric] for v in ga], [v[metric] for v in gb], floor)
                    rows.append({**row, "claim": claim, "scenario": setting[0],
                                 "formulation": setting[1], "tuning": setting[2],
                                 "metric": metric, "threshold": theta, "a": a, "b": b})
    for setting in settings:
        for claim, (a, b) in QUALITY.items():
            rows.append({**quality_claim(claim, runs, setting), "claim": claim,
                         "scenario": setting[0], "formulation": setting[1],
                         "tuning": setting[2], "metric": "final-quality", "threshold": None,
                         "a": a, "b": b})
    families: dict[tuple[str, Any], list[dict[str, Any]]] = defaultdict(list)
    for row in rows:
        families[(row["metric"], row["threshold"])].append(row)
    for family in families.values():
        for field in ("p_value", "p_value_opposite"):
            tested = [r for r in family if r[field] is not None]
            for r, adj in zip(tested, holm_by_hand([r[field] for r in tested]), strict=True):
                r[field + "_holm"] = adj
    for row in rows:
        row.setdefault("p_value_holm", None)
        row.setdefault("p_value_opposite_holm", None)
        if row["p_value_holm"] is None:
            row["verdict_holm"] = row["verdict"]
        elif row["claim"] in SPEED:
            row["verdict_holm"] = _redecide(row)
        else:
            row["verdict_holm"] = c3_verdict(row["median_a"], row["median_b"],
                                             row["p_value_holm"], row["p_value_opposite_holm"])
    return rows


def _redecide(row: dict[str, Any]) -> str:
    _, _, limit, strict = SPEED[row["claim"]]
    r, p, p_opp = row["ratio"], row["p_value_holm"], row["p_value_opposite_holm"]
    if r is None:
        return "contradicted" if p_opp < ALPHA else "inconclusive"
    meets = r < limit if strict else r <= limit
    if meets and p < ALPHA:
        return "supported"
    if p_opp < ALPHA:
        return "contradicted"
    return "inconclusive" if meets else "not supported"


def same(got: Any, want: Any) -> bool:
    if want is None or (isinstance(want, float) and not math.isfinite(want)):
        return got is None
    if isinstance(want, float):
        return got is not None and math.isclose(got, want, rel_tol=1e-12, abs_tol=1e-15)
    return bool(got == want)


def check_verdicts(out_dir: Path) -> list[dict[str, Any]]:
    tables = {n: pd.read_parquet(out_dir / f"{n}.parquet")
              for n in ("episodes", "checkpoints", "runs", "optima")}
    records = json.loads((out_dir / "verdicts.json").read_text(encoding="utf-8"))
    want = expected_verdicts(tables["episodes"], tables["checkpoints"], tables["runs"],
                             tables["optima"])
    assert len(records) == len(want)
    index = {(r["claim"], r["scenario"], r["formulation"], r["tuning"], r["metric"],
              r["threshold"]): r for r in records}
    assert len(index) == len(records)
    fields = ("verdict", "ratio", "p_value", "p_value_opposite", "p_value_holm",
              "p_value_opposite_holm", "verdict_holm", "median_a", "median_b", "n_a", "n_b",
              "a", "b", "reaching_a", "reaching_b", "arrived_a", "arrived_b", "difference", "low",
              "high")
    for w in want:
        got = index[(w["claim"], w["scenario"], w["formulation"], w["tuning"], w["metric"],
                     w["threshold"])]
        for field in fields:
            assert same(got[field], w[field]), (w["claim"], w["metric"], w["threshold"], field,
                                                got[field], w[field])
        assert got["changed_by_holm"] == (w["verdict_holm"] != w["verdict"])
    return records


def check_figures(out_dir: Path, against_runs: bool) -> None:
    tables = {n: pd.read_parquet(out_dir / f"{n}.parquet")
              for n in ("episodes", "checkpoints", "runs", "optima")}
    for theta in THRESHOLDS:
        want = figures(tables["episodes"], tables["checkpoints"], tables["optima"], theta)
        got = convergence_table(tables["episodes"], tables["checkpoints"], tables["optima"],
                                theta)
        assert len(got) == len(want)
        for _, row in got.iterrows():
            w = want[(row["algorithm"], row["scenario"], row["formulation"], row["tuning"],
                      int(row["seed"]))]
            for metric in METRICS:
                assert row[metric.replace("-", "_") + "_episodes"] == w[metric]
            assert row["greedy_floor"] == w["greedy_floor"]
            assert row["behaviour_floor"] == w["behaviour_floor"]
    if against_runs:  # the runs' own figures, at the runner's threshold 0.9
        want = figures(tables["episodes"], tables["checkpoints"], tables["optima"], 0.9)
        for _, r in tables["runs"].iterrows():
            w = want[(r["algorithm"], r["scenario"], r["formulation"], tuning_of(r),
                      int(r["seed"]))]
            for metric in METRICS:
                value = r[metric.replace("-", "_") + "_episodes"]
                assert (INF if pd.isna(value) else float(value)) == w[metric]
        # the final quality C3 and C4 read from runs is the last checkpoint's
        cps = tables["checkpoints"].sort_values("episode").groupby(
            ["algorithm", "scenario", "formulation", "seed"]).last()
        for _, r in tables["runs"].iterrows():
            last = cps.loc[(r["algorithm"], r["scenario"], r["formulation"], r["seed"])]
            assert float(last["quality"]) == float(r["quality"])
            assert bool(last["reached"]) == bool(r["reached"])


# ---------------------------------------------------------------------------------------------
# A real reproduction
# ---------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_a_reproduction_recomputes_from_its_tables(tmp_path: Path) -> None:
    config = ReproduceConfig(seeds=4, episodes=120, scenarios=(Scenario.from_toml(TINY_TOML),))
    out = tmp_path / "out"
    reproduce(out, config, workers=1, progress=False)
    check_figures(out, against_runs=True)
    records = check_verdicts(out)
    assert {r["formulation"] for r in records} == {"paper", "arrive"}


# ---------------------------------------------------------------------------------------------
# Synthetic tables: every verdict word, two tunings
# ---------------------------------------------------------------------------------------------
SEEDS = range(6)
EPISODES = 100
CHECKPOINT_EVERY = 10


def synthetic(tmp_path: Path) -> Path:
    """Tables whose runs converge at chosen episodes (None: never), in two tunings."""
    rng = np.random.default_rng(11)
    plans = {  # (tuning, formulation) -> algorithm -> per-seed greedy hit, behaviour hit
        ("tuned", "paper"): {"qirl": [10, 20, 20, 30, 20, 10],
                             "qlearning-egreedy": [80, 90, None, 70, 100, 90],
                             "qlearning-boltzmann": [40, 50, 60, 40, 50, 60]},
        ("tuned", "arrive"): {"qirl": [10] * 6, "qlearning-egreedy": [10] * 6,
                              "qlearning-boltzmann": [None] * 6},
        ("paper", "paper"): {"qirl": [None] * 6, "qlearning-egreedy": [None] * 6,
                             "qlearning-boltzmann": [None, None, None, None, 30, 40]},
        ("paper", "arrive"): {"qirl": [90, None, 80, 100, 90, None],
                              "qlearning-egreedy": [20, 30, 20, 40, 30, 20],
                              "qlearning-boltzmann": [50, 60, 40, None, 70, 50]},
    }
    quality = {"qirl": [0.97, 0.99, 0.96, 0.98, 0.97, 0.99],
               "qlearning-egreedy": [0.98, 0.99, 0.97, 0.99, 0.98, 0.97],
               "qlearning-boltzmann": [0.7, 0.72, 0.75, 0.71, 0.73, 0.74]}
    episodes, checkpoints, runs = [], [], []
    for (tuning, formulation), plan in plans.items():
        for algorithm, hits in plan.items():
            for seed in SEEDS:
                hit = hits[seed]
                key = {"algorithm": algorithm, "scenario": "syn", "formulation": formulation,
                       "tuning": tuning, "seed": seed}
                for e in range(1, EPISODES + 1):
                    good = hit is not None and e >= hit
                    ret = (1.0 if good else 0.5) + 0.05 * rng.standard_normal()
                    episodes.append({**key, "episode": e, "return": ret, "length": 5,
                                     "reached": good})
                for e in range(CHECKPOINT_EVERY, EPISODES + 1, CHECKPOINT_EVERY):
                    q = 0.95 if hit is not None and e >= hit else 0.4
                    if hit is not None and e == hit + 20 and seed % 2:  # a dip: not sustained
                        q = 0.5
                    checkpoints.append({**key, "episode": e, "quality": q, "reached": q > 0.9})
                reached = tuning == "tuned" or seed < 2  # under paper, 2 of 6 arrive
                runs.append({**key, "episodes": EPISODES, "quality": quality[algorithm][seed]
                             if tuning == "tuned" else quality[algorithm][::-1][seed],
                             "final_return": 1.0, "greedy_esutr": None, "reached": reached,
                             "trajectory": "[[0, 0], [0, 1]]", "wall_s": 1.0,
                             "data_bits": 1.0, "user_mean_rate_bps": "[0.1]"})
    optima = pd.DataFrame([{"scenario": "syn", "formulation": f, "optimum_return": 1.0,
                            "optimum_return_trajectory": "[[0, 0], [0, 1]]",
                            "esutr_optimum": 1.0, "esutr_trajectory": "[[0, 0], [0, 1]]",
                            "shortest_path_esutr": 1.0} for f in ("paper", "arrive")])
    out = tmp_path / "syn"
    out.mkdir()
    for name, frame in (("episodes", pd.DataFrame(episodes)),
                        ("checkpoints", pd.DataFrame(checkpoints)),
                        ("runs", pd.DataFrame(runs)), ("optima", optima)):
        frame.to_parquet(out / f"{name}.parquet")
    return out


@pytest.mark.slow
def test_synthetic_tables_recompute_and_reach_every_word(tmp_path: Path) -> None:
    out = synthetic(tmp_path)
    tiny = Scenario.from_toml(TINY_TOML.replace('name = "tiny"', 'name = "syn"'))
    data = ReportData.from_dir(out)
    data = ReportData(episodes=data.episodes, checkpoints=data.checkpoints, runs=data.runs,
                      optima=data.optima, scenarios={"syn": tiny})
    build_report(data, out)
    check_figures(out, against_runs=False)
    records = check_verdicts(out)
    words = {r["verdict"] for r in records}
    assert words == {"supported", "contradicted", "not supported", "inconclusive",
                     "not applicable"}
    assert {r["tuning"] for r in records} == {"tuned", "paper"}
    # the report's headline cells are the file's verdicts
    text = (out / "report.md").read_text(encoding="utf-8")
    lines = text.split("## Verdicts\n", 1)[1].lstrip("\n").split("\n\n", 1)[0].splitlines()
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    assert header[2:] == [f"syn · {f} · {t}" for f in ("paper", "arrive")
                          for t in ("tuned", "paper")]
    cells = 0
    for line in lines[2:]:
        row = [c.strip() for c in line.strip("|").split("|")]
        claim, metric = row[0].split(":")[0], row[1]
        for name, cell in zip(header[2:], row[2:], strict=True):
            _, formulation, tuning = name.split(" · ")
            (r,) = [r for r in records if (r["claim"], r["metric"], r["formulation"],
                                           r["tuning"]) == (claim, metric, formulation, tuning)
                    and r["threshold"] in (0.9, None)]
            assert cell == r["verdict"]
            cells += 1
    assert cells == (3 * 2 + 2) * 4
