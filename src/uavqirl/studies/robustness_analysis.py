"""The robustness study's numbers: sensitivity per learner, the rule, the behaviour verdicts.

`analyse` turns a results directory's rows (`uavqirl.experiments.sweeps.sweep.results`) into the
study's table: each run is placed by how its hyperparameters differ from its learner's study
default (`uavqirl.studies.robustness.centre`): in the exploration x alpha heat-map, in the gamma
row or in the annealing row (the default belongs to all three). `sensitivity` gives a grid's
spread and plateau, `sensitivity_verdict` applies the rule of `uavqirl.studies.robustness`'s
docstring, `behaviour_verdicts` the speed rule at both annealing lengths.
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from uavqirl.model.objectives import BEHAVIOUR_WINDOW
from uavqirl.reporting.document import CONTRADICTED, INCONCLUSIVE, NOT_SUPPORTED, SUPPORTED
from uavqirl.reporting.judgement.claims import SPEED_CLAIMS, speed_verdict
from uavqirl.reporting.numbers.statistics import holm
from uavqirl.studies.robustness import (
    ANNEAL,
    BASELINES,
    BOOTSTRAP_RESAMPLES,
    BOOTSTRAP_SEED,
    EXPLORATION,
    GROVER,
    LEARNING_RATE,
    MIN_LAYOUTS,
    PLATEAU_MIN_SHARE,
    PLATEAU_TOLERANCE,
    QIRL,
    centre,
)

__all__ = ["CONTRADICTED", "INCONCLUSIVE", "NOT_SUPPORTED", "SUPPORTED", "analyse",
           "behaviour_verdicts", "bootstrap_sensitivity", "holm_adjust", "place", "sensitivity",
           "sensitivity_verdict"]

BEHAVIOUR_METRICS = {"behaviour": "behaviour_episodes",
                     "behaviour-sustained": "behaviour_sustained_episodes"}
"""The speed metrics of the annealing comparison and the result key of each."""
SIGNIFICANCE = 0.05
"""The level of the speed rule's tests (speed_verdict's default alpha)."""


def place(algorithm: str, hyperparameters: Mapping[str, Any], episodes: int
          ) -> list[tuple[str, Any]]:
    """Where a run belongs in the study: ``[(part, key), ...]``, empty if nowhere.

    Parts: ``("grid", (exploration value, alpha value))`` where the run differs from the
    learner's study default (`centre`) at most in its exploration parameter and alpha;
    ``("gamma", gamma)`` where at most in gamma; ``("anneal", anneal_episodes)`` where at most
    in its annealing length (learners that anneal). The default itself is in all of them.
    """
    default = centre(algorithm, episodes)
    explore = EXPLORATION.get(algorithm)
    diff = {k for k in default.keys() | hyperparameters.keys()
            if hyperparameters.get(k) != default.get(k)}
    out: list[tuple[str, Any]] = []
    if explore is not None and diff <= {explore, LEARNING_RATE}:
        out.append(("grid", (hyperparameters[explore], hyperparameters[LEARNING_RATE])))
    if diff <= {"gamma"}:
        out.append(("gamma", hyperparameters["gamma"]))
    if ANNEAL in default and diff <= {ANNEAL}:
        out.append(("anneal", hyperparameters[ANNEAL]))
    return out


def sensitivity(medians: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The spread and the plateau of a grid of per-setting median qualities (along axis 0).

    Spread: the best median minus the worst. Plateau: the share of settings whose median is
    within `PLATEAU_TOLERANCE` of the best (best - median <= 0.05). NaN medians (a setting
    without runs) are left out. For a 1-D array both are 0-d arrays.
    """
    m = np.asarray(medians, dtype=float)
    best, worst = np.nanmax(m, axis=0), np.nanmin(m, axis=0)
    present = np.sum(~np.isnan(m), axis=0)
    on = np.sum(best - m <= PLATEAU_TOLERANCE, axis=0)  # NaN compares False
    return best - worst, on / present


def bootstrap_sensitivity(quality: NDArray[np.float64], draws: NDArray[np.int64]
                          ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """`sensitivity` of each bootstrap resample: spread and plateau, one value per resample.

    ``quality`` is settings x layouts (NaN: no run); ``draws`` resamples x layouts, the layout
    indices of each resample (shared by every learner: a paired bootstrap).
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN slices: a missing run
        medians = np.nanmedian(quality[:, draws], axis=2)  # settings x resamples
    return sensitivity(medians)


def _stats(runs: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    q = [float(r["quality"]) for r in runs]
    q25, q50, q75 = (float(v) for v in np.percentile(q, [25, 50, 75]))
    out: dict[str, Any] = {
        "runs": len(runs), "quality": q, "median": q50, "q25": q25, "q75": q75,
        "arrive_share": float(np.mean([bool(r["reached_destination"]) for r in runs])),
    }
    for key in BEHAVIOUR_METRICS.values():
        e = [math.inf if r.get(key) is None else float(r[key]) for r in runs]
        out[key] = float(np.median(e))  # +inf where over half never reach it
        out[f"{key}_reached"] = sum(math.isfinite(v) for v in e)
    return out


def _learner(form_rows: Sequence[Mapping[str, Any]], algorithm: str, episodes: int,
             layouts: Sequence[str]) -> dict[str, Any]:
    grid: dict[tuple[Any, Any], list[Mapping[str, Any]]] = {}
    rows_of: dict[str, dict[Any, list[Mapping[str, Any]]]] = {"gamma": {}, "anneal": {}}
    for r in form_rows:
        for part, key in place(algorithm, r["hyperparameters"], episodes):
            target = grid if part == "grid" else rows_of[part]
            target.setdefault(key, []).append(r)
    entry: dict[str, Any] = {
        part: [{part if part == "gamma" else ANNEAL: key, **_stats(runs)}
               for key, runs in sorted(found.items())]
        for part, found in rows_of.items()}
    if not grid:
        entry["grid"] = None
        return entry
    default = centre(algorithm, episodes)
    explore = EXPLORATION[algorithm]
    ev = sorted({k[0] for k in grid})
    av = sorted({k[1] for k in grid})
    column = {name: i for i, name in enumerate(layouts)}
    cells = [(e, a) for e in ev for a in av if (e, a) in grid]
    quality = np.full((len(cells), len(layouts)), np.nan)
    for c, key in enumerate(cells):
        for r in grid[key]:
            quality[c, column[r["scenario"]]] = float(r["quality"])
    stats = {key: _stats(grid[key]) for key in cells}
    medians = np.array([stats[key]["median"] for key in cells])
    s, w = sensitivity(medians)
    axis_cells = [c for c, key in enumerate(cells) if key[1] == default[LEARNING_RATE]]
    s_axis, w_axis = (sensitivity(medians[axis_cells]) if len(axis_cells) > 1
                      else (np.nan, np.nan))
    entry["grid"] = {
        "explore": explore, "explore_values": ev, "alpha_values": av,
        "medians": [[stats[(e, a)]["median"] if (e, a) in stats else None for a in av]
                    for e in ev],
        "default": ((ev.index(default[explore]), av.index(default[LEARNING_RATE]))
                    if (default[explore], default[LEARNING_RATE]) in stats else None),
        "cells": {f"{explore}={e:.3g}, alpha={a:.3g}": stats[(e, a)] for e, a in cells},
        "settings": len(cells), "best": float(np.max(medians)), "worst": float(np.min(medians)),
        "spread": float(s), "plateau": float(w),
        "axis_spread": float(s_axis), "axis_plateau": float(w_axis),
        "quality": quality,
    }
    return entry


def analyse(rows: Sequence[Mapping[str, Any]], *, episodes: int, threshold: float = 0.9
            ) -> dict[str, Any]:
    """The study's numbers from its results rows, and the verdicts.

    ``episodes``: the runs' episode count (it sets the study default's annealing length).
    Returns ``{"table": {formulation: {algorithm: entry}}, "verdicts": {formulation:
    sensitivity_verdict(...)}, "speed": {formulation: behaviour_verdicts(...)}, "grover":
    {formulation: [...]}, "threshold", "episodes", "runs", "layouts"}``; an entry holds
    ``grid`` (axes, ``medians`` [exploration][alpha], ``default`` (row, column), ``cells``:
    per-setting statistics, ``spread``, ``plateau``, and ``axis_spread``, ``axis_plateau``:
    along the exploration axis at the default alpha), ``gamma`` and ``anneal`` (per value,
    the same statistics).
    """
    table: dict[str, dict[str, Any]] = {}
    verdicts: dict[str, dict[str, Any]] = {}
    speed: dict[str, list[dict[str, Any]]] = {}
    grover: dict[str, list[dict[str, Any]]] = {}
    for form in sorted({r["formulation"] for r in rows}, key=lambda f: (f != "paper", f)):
        form_rows = [r for r in rows if r["formulation"] == form]
        layouts = sorted({r["scenario"] for r in form_rows})
        algs = [a for a in (QIRL, *BASELINES, GROVER)
                if any(r["algorithm"] == a for r in form_rows)]
        table[form] = {a: _learner([r for r in form_rows if r["algorithm"] == a], a,
                                   episodes, layouts) for a in algs}
        verdicts[form] = sensitivity_verdict(
            {a: e["grid"] for a, e in table[form].items() if a != GROVER}, len(layouts))
        speed[form] = behaviour_verdicts(form_rows, episodes)
        grover[form] = _grover_check(form_rows)
    holm_adjust([row for rows_ in speed.values() for row in rows_])
    return {"table": table, "verdicts": verdicts, "speed": speed, "grover": grover,
            "threshold": threshold, "episodes": episodes, "runs": len(rows),
            "layouts": len({r["scenario"] for r in rows})}


def _bounds(d: NDArray[np.float64]) -> tuple[float, float]:
    return float(np.quantile(d, 0.05)), float(np.quantile(d, 0.95))


def sensitivity_verdict(grids: Mapping[str, Mapping[str, Any] | None], layouts: int
                        ) -> dict[str, Any]:
    """The module docstring's rule of `uavqirl.studies.robustness`, for one formulation.

    ``grids`` maps learners to their `analyse` grid entries (``spread``, ``plateau``,
    ``settings``, ``quality``: settings x layouts) or None; ``layouts`` is the number of
    layouts. Returns ``{"verdict", "reason": the numbers the rule compared, "comparisons":
    {baseline: {"d_spread", "d_plateau", their bounds "d_spread_low", "d_spread_high",
    "d_plateau_low", "d_plateau_high"}}}``.
    """
    present: dict[str, Mapping[str, Any]] = {a: g for a, g in grids.items() if g is not None}
    baselines = [a for a in BASELINES if a in present]
    q = present.get(QIRL)
    if q is None or not baselines:
        return {"verdict": INCONCLUSIVE, "reason": "QiRL or both baselines missing",
                "comparisons": {}}
    few = [a for a in (QIRL, *baselines) if int(present[a]["settings"]) < 2]
    if few:
        return {"verdict": INCONCLUSIVE, "comparisons": {},
                "reason": f"fewer than two settings for {', '.join(few)}: no sensitivity"}
    if layouts < MIN_LAYOUTS:
        return {"verdict": INCONCLUSIVE, "comparisons": {},
                "reason": f"{layouts} layouts, fewer than {MIN_LAYOUTS}"}
    draws = np.random.default_rng(np.random.SeedSequence(BOOTSTRAP_SEED)).integers(
        0, layouts, size=(BOOTSTRAP_RESAMPLES, layouts))
    boot = {a: bootstrap_sensitivity(np.asarray(present[a]["quality"]), draws)
            for a in (QIRL, *baselines)}
    s_q, w_q = float(q["spread"]), float(q["plateau"])
    comparisons: dict[str, dict[str, float]] = {}
    for b in baselines:
        g = present[b]
        c = {"d_spread": float(g["spread"]) - s_q, "d_plateau": w_q - float(g["plateau"])}
        c["d_spread_low"], c["d_spread_high"] = _bounds(boot[b][0] - boot[QIRL][0])
        c["d_plateau_low"], c["d_plateau_high"] = _bounds(boot[QIRL][1] - boot[b][1])
        comparisons[b] = c
    numbers = f"QiRL spread {s_q:.3f}, plateau {w_q:.2f}; " + "; ".join(
        f"{b} spread {float(present[b]['spread']):.3f}, "
        f"plateau {float(present[b]['plateau']):.2f} "
        f"(d_s {c['d_spread']:+.3f} [{c['d_spread_low']:+.3f}, {c['d_spread_high']:+.3f}], "
        f"d_w {c['d_plateau']:+.2f} [{c['d_plateau_low']:+.2f}, {c['d_plateau_high']:+.2f}])"
        for b, c in comparisons.items())
    out = {"comparisons": comparisons}

    def favours(c: Mapping[str, float]) -> bool:
        return c["d_spread"] > 0 and c["d_plateau"] > 0

    if (all(favours(c) and c["d_spread_low"] > 0 and c["d_plateau_low"] > 0
            for c in comparisons.values()) and w_q >= PLATEAU_MIN_SHARE):
        return {**out, "verdict": SUPPORTED,
                "reason": f"QiRL less sensitive than every baseline by both measures, "
                          f"beyond the resampling noise: {numbers}"}
    opposite = [b for b, c in comparisons.items()
                if c["d_spread"] < 0 and c["d_plateau"] < 0 and c["d_spread_high"] < 0
                and c["d_plateau_high"] < 0]
    if opposite:
        return {**out, "verdict": CONTRADICTED,
                "reason": f"QiRL more sensitive than {', '.join(opposite)} by both measures, "
                          f"beyond the resampling noise: {numbers}"}
    failed = [b for b, c in comparisons.items() if not favours(c)]
    if failed or w_q < PLATEAU_MIN_SHARE:
        why = ([f"QiRL not less sensitive than {', '.join(failed)} by both measures"]
               if failed else [])
        if w_q < PLATEAU_MIN_SHARE:
            why.append(f"QiRL's plateau covers less than {PLATEAU_MIN_SHARE:.0%} of its grid")
        return {**out, "verdict": NOT_SUPPORTED, "reason": f"{'; '.join(why)}: {numbers}"}
    return {**out, "verdict": INCONCLUSIVE,
            "reason": f"QiRL less sensitive by both measures, but not beyond the resampling "
                      f"noise: {numbers}"}


def _episodes(runs: Sequence[Mapping[str, Any]], key: str) -> list[float]:
    by_layout = sorted(runs, key=lambda r: r["scenario"])
    return [math.inf if r.get(key) is None else float(r[key]) for r in by_layout]


def behaviour_verdicts(form_rows: Sequence[Mapping[str, Any]], episodes: int
                       ) -> list[dict[str, Any]]:
    """C1 and C2 on the behaviour metrics, the baselines annealed over the run and half of it.

    QiRL at its study default against each baseline at its default with ``anneal_episodes``
    = ``episodes`` and = ``episodes // 2``, on ``behaviour_episodes`` and
    ``behaviour_sustained_episodes`` (null = +inf), the layouts as replicates, by
    `uavqirl.reporting.judgement.claims.speed_verdict` (floor: the first episode of a moving mean,
    `BEHAVIOUR_WINDOW`). One row per baseline, annealing length and metric, with the
    `SpeedTest`'s fields.
    """
    def default_runs(algorithm: str, anneal: int | None) -> list[Mapping[str, Any]]:
        want = centre(algorithm, episodes)
        if anneal is not None:
            want[ANNEAL] = anneal
        return [r for r in form_rows if r["algorithm"] == algorithm
                and dict(r["hyperparameters"]) == want]

    qirl = default_runs(QIRL, None)
    out: list[dict[str, Any]] = []
    # the report's speed claims whose faster learner is QiRL, by their slower one
    claims = {c.b: (name, c.ratio, c.strict) for name, c in SPEED_CLAIMS.items() if c.a == QIRL}
    for baseline in BASELINES:
        claim, ratio, strict = claims[baseline]
        for anneal in (episodes, episodes // 2):
            other = default_runs(baseline, anneal)
            if not qirl or not other:
                continue
            for metric, key in BEHAVIOUR_METRICS.items():
                test = speed_verdict(_episodes(qirl, key), _episodes(other, key),
                                     claim_ratio=ratio, strict=strict,
                                     floor=float(BEHAVIOUR_WINDOW), alpha=SIGNIFICANCE)
                out.append({"claim": claim, "baseline": baseline, ANNEAL: anneal,
                            "metric": metric, "test": test})
    return out


def holm_adjust(rows: Sequence[dict[str, Any]]) -> None:
    """Add Holm-adjusted p-values to `behaviour_verdicts` rows, one family per metric.

    A family is every test under one metric (all formulations, baselines and annealing
    lengths); ``p_holm`` adjusts ``p_value`` (QiRL faster), ``p_opposite_holm``
    ``p_value_opposite`` (QiRL slower), each within its family (NaN: no test). ``holds_holm``
    says whether a supported verdict keeps p_holm < 0.05, a contradicted one p_opposite_holm
    < 0.05 (None for the other verdicts).
    """
    for metric in BEHAVIOUR_METRICS:
        family = [r for r in rows if r["metric"] == metric]
        p = holm([r["test"].p_value for r in family])
        p_opp = holm([r["test"].p_value_opposite for r in family])
        for r, a, b in zip(family, p, p_opp, strict=True):
            r["p_holm"], r["p_opposite_holm"] = float(a), float(b)
            verdict = r["test"].verdict
            r["holds_holm"] = (bool(a < SIGNIFICANCE) if verdict == SUPPORTED else
                               bool(b < SIGNIFICANCE) if verdict == CONTRADICTED else None)


def _grover_check(form_rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per Grover-form setting: its median quality beside QiRL's at the same setting.

    Also on how many layouts the two forms' final qualities differ, and by how much at most.
    """
    settings: dict[str, dict[str, dict[str, float]]] = {}
    for r in form_rows:
        if r["algorithm"] in (QIRL, GROVER):
            key = json.dumps(r["hyperparameters"], sort_keys=True)
            settings.setdefault(key, {}).setdefault(r["algorithm"], {})[r["scenario"]] = (
                float(r["quality"]))
    out = []
    explore = EXPLORATION[GROVER]
    for key, found in settings.items():
        if GROVER not in found:
            continue
        g, q = found[GROVER], found.get(QIRL, {})
        common = sorted(g.keys() & q.keys())
        diffs = [abs(g[s] - q[s]) for s in common]
        out.append({explore: json.loads(key)[explore],
                    "grover_median": float(np.median(list(g.values()))),
                    "qirl_median": float(np.median([q[s] for s in common])) if common
                    else None,
                    "layouts": len(common), "differ": sum(d > 1e-12 for d in diffs),
                    "max_difference": max(diffs) if diffs else None})
    return sorted(out, key=lambda x: float(x[explore]))
