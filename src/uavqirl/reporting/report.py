"""The experiment report: Fig. 3 reproduced, per-setting tables, and a verdict on each claim.

`build_report` turns a `ReportData` (the runner's tables, see docs/outputs.md) into
``report.md`` and a self-contained ``report.html`` (figures embedded as base64 PNG), plus the
figures as PNG and SVG under ``figures/``; every file is written atomically.

`uavqirl.experiments.store.atomic_write_bytes` writes every file (a temporary file, then os.replace).

The statistics are computed here with numpy (t quantiles from scipy):

- `t_interval`: mean +- t_{(1+c)/2, n-1} s / sqrt(n), s the sample standard deviation (ddof 1).
- `welch_interval`: the Welch t-interval of a difference of means (Welch-Satterthwaite df).
- `mann_whitney_u`: the Mann-Whitney U test, normal approximation with tie correction and a
  continuity correction of 1/2 (scipy.stats.mannwhitneyu's ``method="asymptotic"``).

The claims of the paper (Section V) and the rules that decide them are in `CLAIMS` and
`claim_verdicts`; the report states them.
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import json
import math
import platform
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray

from uavqirl.experiments.store import atomic_write_text
from uavqirl.model.mdp import ACTION_DELTAS, build_model, greedy_rollout
from uavqirl.model.scenario import Scenario
from uavqirl.reporting.plots import (
    algorithm_label,
    as_frame,
    as_trajectory,
    fig3_trajectories,
    fig3a_returns,
    ordered_algorithms,
    parse_json,
    qirl_policy_map,
    save_figure,
    t_quantile,
)

__all__ = [
    "CLAIMS",
    "AlgorithmSummary",
    "MannWhitney",
    "QirlPolicy",
    "ReportData",
    "ReportPaths",
    "Verdict",
    "build_report",
    "claim_verdicts",
    "episodes_to_threshold",
    "mann_whitney_u",
    "paper_mdp_facts",
    "summarise",
    "t_interval",
    "welch_interval",
]

EPISODE_COLUMNS = ("algorithm", "scenario", "formulation", "seed", "episode", "return", "length",
                   "reached")
CHECKPOINT_COLUMNS = ("algorithm", "scenario", "formulation", "seed", "episode", "quality")
RUN_COLUMNS = ("algorithm", "scenario", "formulation", "seed", "episodes", "final_return",
               "quality", "greedy_esutr", "reached", "trajectory", "wall_s", "data_bits",
               "user_mean_rate_bps")
OPTIMA_COLUMNS = ("scenario", "formulation", "optimum_return", "optimum_return_trajectory",
                  "esutr_optimum", "esutr_trajectory", "shortest_path_esutr")

SUPPORTED, NOT_SUPPORTED, INCONCLUSIVE = "supported", "not supported", "inconclusive"
MIN_SEEDS = 3
"""Fewer seeds than this in a group make a rank-test verdict inconclusive."""
MUCH_FASTER_RATIO = 0.5
"""C1: 'much faster' means QiRL's median episodes to threshold at most this times ε-greedy's."""
SUBOPTIMAL_QUALITY = 0.95
"""C3: a median final quality below this is a sub-optimal trajectory."""
EQUIVALENCE_MARGIN = 0.05
"""C4: QiRL is 'as good as' ε-greedy unless its mean final quality is lower by more than this."""


# ---------------------------------------------------------------------------------------------
# Input
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class QirlPolicy:
    """A learner's final action-probability table for one run (the runner keeps one seed).

    ``probabilities`` has shape (n_states, 4): under ``paper`` one row per cell
    (``ix * N2 + iy``), under ``arrive`` 2 N1 N2 rows, the outbound states first. ``seed`` is
    None where the policy file does not record it (its metadata's seed is null).
    """

    seed: int | None
    probabilities: NDArray[np.float64]
    algorithm: str = "qirl"


@dataclass(frozen=True)
class ReportData:
    """What a report is made from: the runner's tables (docs/outputs.md) and their context.

    ``episodes``, ``checkpoints``, ``runs`` and ``optima`` are DataFrames (or anything
    `uavqirl.reporting.plots.as_frame` takes: a pyarrow Table, a mapping of columns). ``scenarios`` maps a
    scenario name to its `Scenario` (a name missing there is loaded as a preset). ``policies``
    maps (scenario, formulation) to QiRL's final probability table of one seed. ``meta`` is the
    provenance (package_version, date, machine, seeds, episodes, hyperparameters, ...).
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
            sc = Scenario.from_toml(info["scenario_toml"], source=str(p))
            scenarios.setdefault(sc.name, sc)
            seed = info.get("seed")
            found.append((sc.name, info["formulation"],
                          QirlPolicy(None if seed is None else int(seed), probabilities,
                                     info["algorithm"])))
        policies: dict[tuple[str, str], QirlPolicy] = {}
        # the lowest seed of each setting; policies of unknown seed after those of known ones
        # (then in file order)
        for scenario, formulation, policy in sorted(
                found, key=lambda f: (f[2].seed is None, f[2].seed or 0)):
            if policy.algorithm == "qirl":
                policies.setdefault((scenario, formulation), policy)
        return cls(scenarios=scenarios, policies=policies, meta=meta, **tables)


@dataclass(frozen=True)
class ReportPaths:
    """The files `build_report` wrote."""

    markdown: Path
    html: Path
    figures: tuple[Path, ...]


@dataclass(frozen=True)
class _Tables:
    episodes: pd.DataFrame
    checkpoints: pd.DataFrame
    runs: pd.DataFrame
    optima: pd.DataFrame


def _tables(data: ReportData) -> _Tables:
    runs = as_frame(data.runs, RUN_COLUMNS, "runs").copy()
    for column in ("final_return", "quality", "greedy_esutr", "wall_s", "data_bits"):
        runs[column] = pd.to_numeric(runs[column], errors="coerce").astype(float)
    runs["reached"] = runs["reached"].astype(bool)
    optima = as_frame(data.optima, OPTIMA_COLUMNS, "optima").copy()
    for column in ("optimum_return", "esutr_optimum", "shortest_path_esutr"):
        optima[column] = pd.to_numeric(optima[column], errors="coerce").astype(float)
    checkpoints = as_frame(data.checkpoints, CHECKPOINT_COLUMNS, "checkpoints").copy()
    checkpoints["quality"] = pd.to_numeric(checkpoints["quality"], errors="coerce").astype(float)
    return _Tables(as_frame(data.episodes, EPISODE_COLUMNS, "episodes"), checkpoints, runs,
                   optima)


def _scenario(data: ReportData, name: str) -> Scenario:
    if name in data.scenarios:
        return data.scenarios[name]
    return Scenario.load(name)


# ---------------------------------------------------------------------------------------------
# Statistics
# ---------------------------------------------------------------------------------------------
def t_interval(values: ArrayLike, confidence: float = 0.95) -> tuple[float, float]:
    """(mean, half-width) of the t-interval mean +- t_{(1+c)/2, n-1} s / sqrt(n).

    The half-width is NaN for fewer than 2 values; NaN values are dropped.
    """
    x = np.asarray(values, dtype=np.float64)
    x = x[~np.isnan(x)]
    if x.size == 0:
        return math.nan, math.nan
    mean = float(x.mean())
    if x.size < 2:
        return mean, math.nan
    s = float(x.std(ddof=1))
    return mean, float(t_quantile(0.5 + confidence / 2, x.size - 1)) * s / math.sqrt(x.size)


def welch_interval(x: ArrayLike, y: ArrayLike, confidence: float = 0.95
                   ) -> tuple[float, float, float]:
    """(mean(x) - mean(y), low, high): the Welch t-interval of a difference of means.

    df by Welch-Satterthwaite; where both samples have zero variance the interval is the point
    difference. NaN bounds when a sample has fewer than 2 values.
    """
    a = np.asarray(x, dtype=np.float64)
    b = np.asarray(y, dtype=np.float64)
    a, b = a[~np.isnan(a)], b[~np.isnan(b)]
    if a.size == 0 or b.size == 0:
        return math.nan, math.nan, math.nan
    d = float(a.mean() - b.mean())
    if a.size < 2 or b.size < 2:
        return d, math.nan, math.nan
    va, vb = float(a.var(ddof=1)) / a.size, float(b.var(ddof=1)) / b.size
    se = math.sqrt(va + vb)
    if se == 0.0:
        return d, d, d
    df = (va + vb) ** 2 / (va**2 / (a.size - 1) + vb**2 / (b.size - 1))
    half = float(t_quantile(0.5 + confidence / 2, df)) * se
    return d, d - half, d + half


@dataclass(frozen=True)
class MannWhitney:
    """A Mann-Whitney U test: U of the first sample, z (continuity-corrected) and p."""

    u: float
    z: float
    p: float


def _normal_cdf(z: float) -> float:
    return 0.5 * math.erfc(-z / math.sqrt(2.0))


def _midranks(values: NDArray[np.float64]) -> NDArray[np.float64]:
    order = np.argsort(values, kind="mergesort")
    ranks = np.empty(values.size, dtype=np.float64)
    sorted_values = values[order]
    i = 0
    while i < values.size:
        j = i
        while j + 1 < values.size and sorted_values[j + 1] == sorted_values[i]:
            j += 1
        ranks[order[i: j + 1]] = 0.5 * (i + j) + 1.0  # the mean of ranks i+1 .. j+1
        i = j + 1
    return ranks


def mann_whitney_u(x: ArrayLike, y: ArrayLike, alternative: str = "less") -> MannWhitney:
    """The Mann-Whitney U test of samples ``x`` and ``y`` (values may be +inf: 'never').

    U = R_x - n_x (n_x + 1) / 2 with R_x the sum of x's midranks in the pooled sample. Under
    the null, U has mean n_x n_y / 2 and variance n_x n_y / 12 [(n + 1) - sum(t^3 - t) /
    (n (n - 1))] over the tie groups t. ``alternative``: ``"less"`` (x tends to be smaller),
    ``"greater"`` or ``"two-sided"``; a continuity correction of 1/2 is applied. p = 1 where
    every value is tied (no evidence either way).
    """
    a = np.asarray(x, dtype=np.float64)
    b = np.asarray(y, dtype=np.float64)
    if np.isnan(a).any() or np.isnan(b).any():
        raise ValueError("mann_whitney_u: NaN values (drop unknown values first)")
    if a.size == 0 or b.size == 0:
        raise ValueError("mann_whitney_u: both samples need at least one value")
    if alternative not in ("less", "greater", "two-sided"):
        raise ValueError(f"alternative = {alternative!r}: 'less', 'greater' or 'two-sided'")
    pooled = np.concatenate([a, b])
    ranks = _midranks(pooled)
    n1, n2, n = a.size, b.size, pooled.size
    u = float(ranks[:n1].sum() - n1 * (n1 + 1) / 2)
    _, counts = np.unique(pooled, return_counts=True)
    ties = float(((counts.astype(np.float64) ** 3) - counts).sum())
    var = n1 * n2 / 12.0 * ((n + 1) - ties / (n * (n - 1)))
    mu = n1 * n2 / 2.0
    if var <= 0.0:
        return MannWhitney(u, 0.0, 1.0)
    sd = math.sqrt(var)
    if alternative == "less":
        z = (u - mu + 0.5) / sd
        p = _normal_cdf(z)
    elif alternative == "greater":
        z = (u - mu - 0.5) / sd
        p = 1.0 - _normal_cdf(z)
    else:
        z = (abs(u - mu) - 0.5) / sd
        z = max(z, 0.0)
        p = min(1.0, 2.0 * (1.0 - _normal_cdf(z)))
    return MannWhitney(u, z, p)


# ---------------------------------------------------------------------------------------------
# Per-algorithm summaries
# ---------------------------------------------------------------------------------------------
def episodes_to_threshold(checkpoints: Any, threshold: float = 0.9) -> pd.DataFrame:
    """Per run (algorithm, scenario, formulation, seed): the first checkpoint episode at which
    quality >= ``threshold`` (``episodes_to_threshold``; +inf where none does)."""
    cp = as_frame(checkpoints, CHECKPOINT_COLUMNS, "checkpoints")
    keys = ["algorithm", "scenario", "formulation", "seed"]
    if cp.empty:
        return pd.DataFrame(columns=[*keys, "episodes_to_threshold"])
    quality = pd.to_numeric(cp["quality"], errors="coerce").to_numpy(dtype=np.float64)
    hit = cp.assign(_e=np.where(quality >= threshold, cp["episode"].astype(float), np.inf))
    out = hit.groupby(keys, sort=True)["_e"].min().rename("episodes_to_threshold")
    return out.reset_index()


@dataclass(frozen=True)
class AlgorithmSummary:
    """One row of a setting's table: one algorithm, over its seeds (runs)."""

    algorithm: str
    seeds: tuple[int, ...]
    episodes_budget: int
    episodes_to_threshold: tuple[float, ...]  # per seed: +inf never reached, NaN no checkpoints
    final_return: tuple[float, ...]
    quality: tuple[float, ...]
    greedy_esutr: tuple[float, ...]  # NaN where undefined
    reached: tuple[bool, ...]
    data_bits: tuple[float, ...]
    user_rates: tuple[tuple[float, ...], ...]
    wall_s: tuple[float, ...]
    esutr_optimum: float
    confidence: float = 0.95

    @property
    def n(self) -> int:
        """Number of seeds."""
        return len(self.seeds)

    @property
    def known_episodes_to_threshold(self) -> NDArray[np.float64]:
        """Per-seed episodes to threshold where checkpoints exist (+inf: never)."""
        e = np.asarray(self.episodes_to_threshold, dtype=np.float64)
        return e[~np.isnan(e)]

    @property
    def median_episodes_to_threshold(self) -> float:
        """Median over seeds, a seed that never reaches the threshold counted as +inf."""
        e = self.known_episodes_to_threshold
        return float(np.median(e)) if e.size else math.nan

    @property
    def seeds_reaching_threshold(self) -> int:
        """Seeds whose quality reaches the threshold at some checkpoint."""
        return int(np.isfinite(self.known_episodes_to_threshold).sum())

    @property
    def final_return_ci(self) -> tuple[float, float]:
        """(mean, half-width) of the final greedy return over seeds."""
        return t_interval(self.final_return, self.confidence)

    @property
    def quality_stats(self) -> tuple[float, float, float]:
        """(median, min, max) final quality over seeds."""
        q = np.asarray(self.quality, dtype=np.float64)
        return float(np.median(q)), float(q.min()), float(q.max())

    @property
    def esutr_median(self) -> float:
        """Median greedy ESUTR over the seeds where it is defined (NaN if none)."""
        e = np.asarray(self.greedy_esutr, dtype=np.float64)
        e = e[~np.isnan(e)]
        return float(np.median(e)) if e.size else math.nan

    @property
    def esutr_defined(self) -> int:
        """Seeds whose greedy rollout has an ESUTR (arrives, no rebound)."""
        return int((~np.isnan(np.asarray(self.greedy_esutr, dtype=np.float64))).sum())

    @property
    def arrived(self) -> int:
        """Seeds whose greedy rollout reaches the destination."""
        return int(sum(self.reached))

    @property
    def user_rates_mean(self) -> tuple[float, ...]:
        """Each user's mean rate along the greedy trajectory, averaged over seeds."""
        if not self.user_rates:
            return ()
        return tuple(float(v) for v in np.mean(np.asarray(self.user_rates), axis=0))


def summarise(data: ReportData, scenario: str, formulation: str, threshold: float = 0.9,
              confidence: float = 0.95) -> list[AlgorithmSummary]:
    """The table rows of one scenario and formulation, one per algorithm (runs table; episodes
    to threshold from the checkpoints table, with the same ``threshold`` for every learner)."""
    t = _tables(data)
    return _summarise(t, scenario, formulation, threshold, confidence)


def _summarise(t: _Tables, scenario: str, formulation: str, threshold: float,
               confidence: float) -> list[AlgorithmSummary]:
    runs = t.runs[(t.runs["scenario"] == scenario) & (t.runs["formulation"] == formulation)]
    ett = episodes_to_threshold(t.checkpoints, threshold)
    ett = ett[(ett["scenario"] == scenario) & (ett["formulation"] == formulation)]
    opt = t.optima[(t.optima["scenario"] == scenario) & (t.optima["formulation"] == formulation)]
    esutr_optimum = float(opt["esutr_optimum"].iloc[0]) if not opt.empty else math.nan
    out = []
    for algorithm in ordered_algorithms(runs["algorithm"].unique()):
        rows = runs[runs["algorithm"] == algorithm].sort_values("seed")
        hits = dict(zip(ett.loc[ett["algorithm"] == algorithm, "seed"].astype(int),
                        ett.loc[ett["algorithm"] == algorithm, "episodes_to_threshold"],
                        strict=True))
        seeds = tuple(int(s) for s in rows["seed"])
        rates = tuple(tuple(float(v) for v in parse_json(r)) for r in rows["user_mean_rate_bps"])
        out.append(AlgorithmSummary(
            algorithm=algorithm, seeds=seeds,
            episodes_budget=int(pd.to_numeric(rows["episodes"]).max()),
            episodes_to_threshold=tuple(float(hits.get(s, math.nan)) for s in seeds),
            final_return=tuple(rows["final_return"].astype(float)),
            quality=tuple(rows["quality"].astype(float)),
            greedy_esutr=tuple(rows["greedy_esutr"].astype(float)),
            reached=tuple(bool(v) for v in rows["reached"]),
            data_bits=tuple(rows["data_bits"].astype(float)),
            user_rates=rates, wall_s=tuple(rows["wall_s"].astype(float)),
            esutr_optimum=esutr_optimum, confidence=confidence,
        ))
    return out


# ---------------------------------------------------------------------------------------------
# The claims and their verdicts
# ---------------------------------------------------------------------------------------------
CLAIMS: dict[str, str] = {
    "C1": "QiRL converges much faster than Q-learning with ε-greedy exploration.",
    "C2": "QiRL converges (somewhat) faster than Q-learning with Boltzmann exploration.",
    "C3": "Boltzmann exploration ends on a sub-optimal trajectory (worse than ε-greedy's).",
    "C4": "QiRL's trajectory is as good as ε-greedy's (\"equivalently optimal\").",
}
"""The paper's claims (Section V, discussion of Fig. 3)."""


def claim_rules(threshold: float = 0.9, alpha: float = 0.05, confidence: float = 0.95
                ) -> dict[str, str]:
    """The rule that decides each claim, as the report states it."""
    thr = f"{threshold:g}"
    ett = (f"E = a seed's episodes to quality ≥ {thr} (a seed that never reaches it counts as "
           "+∞, i.e. beyond the budget)")
    guard = (f"inconclusive if either group has fewer than {MIN_SEEDS} seeds, or if no seed of "
             f"either reaches quality {thr} (no convergence to compare)")
    return {
        "C1": (f"{ett}; r = median E(QiRL) / median E(ε-greedy). Supported if r ≤ "
               f"{MUCH_FASTER_RATIO:g} and a one-sided Mann-Whitney U test (E(QiRL) smaller) "
               f"gives p < {alpha:g}; not supported if r > {MUCH_FASTER_RATIO:g}; "
               f"inconclusive otherwise (also when both medians are +∞); {guard}."),
        "C2": (f"{ett}; r = median E(QiRL) / median E(Boltzmann). Supported if r < 1 and a "
               f"one-sided Mann-Whitney U test (E(QiRL) smaller) gives p < {alpha:g}; not "
               "supported if r ≥ 1; inconclusive otherwise (also when both medians are +∞); "
               f"{guard}."),
        "C3": (f"q = final quality. Supported if median q(Boltzmann) < {SUBOPTIMAL_QUALITY:g} "
               "and a one-sided Mann-Whitney U test (q(Boltzmann) smaller than q(ε-greedy)) "
               f"gives p < {alpha:g}; not supported if median q(Boltzmann) ≥ "
               f"{SUBOPTIMAL_QUALITY:g} or ≥ median q(ε-greedy); inconclusive otherwise, and "
               f"with fewer than {MIN_SEEDS} seeds in a group."),
        "C4": (f"d = mean q(QiRL) − mean q(ε-greedy) with its {confidence:.0%} Welch "
               f"t-interval [lo, hi] (a non-inferiority test with margin "
               f"{EQUIVALENCE_MARGIN:g}: 'as good as' allows QiRL to be better). Supported if "
               f"lo ≥ −{EQUIVALENCE_MARGIN:g}; not supported if hi < −{EQUIVALENCE_MARGIN:g}; "
               "inconclusive otherwise, and with fewer than 2 seeds in a group."),
    }


@dataclass(frozen=True)
class Verdict:
    """The verdict on one claim in one setting (scenario, formulation), with its numbers."""

    claim: str
    scenario: str
    formulation: str
    outcome: str  # "supported", "not supported" or "inconclusive"
    detail: str
    statistics: Mapping[str, float]


def _fmt_e(v: float) -> str:
    if math.isnan(v):
        return "n/a"
    return "∞" if math.isinf(v) else f"{v:.4g}"


def _ratio(a: float, b: float) -> float:
    if math.isinf(a) and math.isinf(b):
        return math.nan
    if math.isinf(b):
        return 0.0
    if math.isinf(a):
        return math.inf
    return a / b if b > 0 else math.inf


def _speed_verdict(fast: AlgorithmSummary | None, slow: AlgorithmSummary | None,
                   limit: float, strict: bool, alpha: float, threshold: float
                   ) -> tuple[str, str, dict[str, float]]:
    if fast is None or slow is None:
        return INCONCLUSIVE, "an algorithm of the comparison has no runs here", {}
    x, y = fast.known_episodes_to_threshold, slow.known_episodes_to_threshold
    name_x, name_y = algorithm_label(fast.algorithm), algorithm_label(slow.algorithm)
    if x.size < MIN_SEEDS or y.size < MIN_SEEDS:
        return (INCONCLUSIVE, f"too few seeds with checkpoints ({x.size} and {y.size}; "
                f"need {MIN_SEEDS})", {"n_x": x.size, "n_y": y.size})
    mx, my = float(np.median(x)), float(np.median(y))
    reach_x, reach_y = int(np.isfinite(x).sum()), int(np.isfinite(y).sum())
    test = mann_whitney_u(x, y, "less")
    r = _ratio(mx, my)
    stats = {"median_x": mx, "median_y": my, "ratio": r, "u": test.u, "z": test.z,
             "p": test.p, "reach_x": reach_x, "reach_y": reach_y, "n_x": x.size, "n_y": y.size}
    numbers = (f"median episodes to q ≥ {threshold:g}: {name_x} {_fmt_e(mx)} ({reach_x}/{x.size}"
               f" seeds reach it), {name_y} {_fmt_e(my)} ({reach_y}/{y.size}); ratio "
               f"{_fmt_e(r) if not math.isnan(r) else 'undefined'}; one-sided Mann-Whitney U "
               f"= {test.u:g}, p = {test.p:.3g}")
    if reach_x == 0 and reach_y == 0:
        return INCONCLUSIVE, numbers + f"; neither reaches q ≥ {threshold:g}", stats
    if math.isnan(r):
        return INCONCLUSIVE, numbers + "; both medians are ∞", stats
    fast_enough = r < limit if strict else r <= limit
    if not fast_enough:
        return NOT_SUPPORTED, numbers, stats
    if test.p < alpha:
        return SUPPORTED, numbers, stats
    return INCONCLUSIVE, numbers + f"; p ≥ {alpha:g}", stats


def _c3(boltz: AlgorithmSummary | None, greedy: AlgorithmSummary | None, alpha: float
        ) -> tuple[str, str, dict[str, float]]:
    if boltz is None or greedy is None:
        return INCONCLUSIVE, "an algorithm of the comparison has no runs here", {}
    qb = np.asarray(boltz.quality, dtype=np.float64)
    qe = np.asarray(greedy.quality, dtype=np.float64)
    mb, me = float(np.median(qb)), float(np.median(qe))
    test = mann_whitney_u(qb, qe, "less")
    stats = {"median_boltzmann": mb, "median_egreedy": me, "u": test.u, "z": test.z,
             "p": test.p, "n_x": qb.size, "n_y": qe.size}
    numbers = (f"median final quality: Boltzmann {mb:.3f}, ε-greedy {me:.3f}; one-sided "
               f"Mann-Whitney U = {test.u:g}, p = {test.p:.3g}")
    if mb >= SUBOPTIMAL_QUALITY or mb >= me:
        return NOT_SUPPORTED, numbers, stats
    if qb.size < MIN_SEEDS or qe.size < MIN_SEEDS:
        return INCONCLUSIVE, numbers + f"; fewer than {MIN_SEEDS} seeds", stats
    if test.p < alpha:
        return SUPPORTED, numbers, stats
    return INCONCLUSIVE, numbers + f"; p ≥ {alpha:g}", stats


def _c4(qirl: AlgorithmSummary | None, greedy: AlgorithmSummary | None, confidence: float
        ) -> tuple[str, str, dict[str, float]]:
    if qirl is None or greedy is None:
        return INCONCLUSIVE, "an algorithm of the comparison has no runs here", {}
    d, lo, hi = welch_interval(qirl.quality, greedy.quality, confidence)
    stats = {"difference": d, "low": lo, "high": hi, "n_x": qirl.n, "n_y": greedy.n}
    numbers = (f"mean final quality: QiRL {np.mean(qirl.quality):.3f}, ε-greedy "
               f"{np.mean(greedy.quality):.3f}; difference {d:+.3f}, {confidence:.0%} "
               f"interval [{lo:+.3f}, {hi:+.3f}]")
    if math.isnan(lo):
        return INCONCLUSIVE, numbers + "; fewer than 2 seeds", stats
    if lo >= -EQUIVALENCE_MARGIN:
        return SUPPORTED, numbers, stats
    if hi < -EQUIVALENCE_MARGIN:
        return NOT_SUPPORTED, numbers, stats
    return INCONCLUSIVE, numbers + f"; the interval straddles −{EQUIVALENCE_MARGIN:g}", stats


def claim_verdicts(data: ReportData, threshold: float = 0.9, alpha: float = 0.05,
                   confidence: float = 0.95) -> list[Verdict]:
    """The verdict on every claim of `CLAIMS` in every (scenario, formulation) of the runs."""
    t = _tables(data)
    return _verdicts(t, _settings(t), threshold, alpha, confidence)


def _verdicts(t: _Tables, settings: Sequence[tuple[str, str]], threshold: float, alpha: float,
              confidence: float) -> list[Verdict]:
    out = []
    for scenario, formulation in settings:
        rows = {s.algorithm: s for s in _summarise(t, scenario, formulation, threshold,
                                                   confidence)}
        qirl, greedy = rows.get("qirl"), rows.get("qlearning-egreedy")
        boltz = rows.get("qlearning-boltzmann")
        decided = {
            "C1": _speed_verdict(qirl, greedy, MUCH_FASTER_RATIO, False, alpha, threshold),
            "C2": _speed_verdict(qirl, boltz, 1.0, True, alpha, threshold),
            "C3": _c3(boltz, greedy, alpha),
            "C4": _c4(qirl, greedy, confidence),
        }
        for claim, (outcome, detail, stats) in decided.items():
            out.append(Verdict(claim, scenario, formulation, outcome, detail,
                               {k: float(v) for k, v in stats.items()}))
    return out


def _settings(t: _Tables) -> list[tuple[str, str]]:
    pairs = set(zip(t.runs["scenario"], t.runs["formulation"], strict=True))
    order = {"paper": 0, "arrive": 1}
    return sorted(pairs, key=lambda p: (p[0], order.get(p[1], 2), p[1]))


# ---------------------------------------------------------------------------------------------
# What the paper's MDP rewards
# ---------------------------------------------------------------------------------------------
def _loiter_return(scenario: Scenario) -> tuple[float, bool, tuple[tuple[int, int], ...]]:
    """The return, under ``paper``, of the best of a few cell-only policies that fly to a pair of
    adjacent cells (never through the destination) and shuttle between them: (return, arrives,
    pair). The candidate pairs are the five of largest summed rate."""
    model = build_model(scenario, "paper")
    n1, n2 = scenario.cells
    field_ = scenario.reward_field()
    dest = scenario.destination_cell
    pairs = []
    for ix in range(n1):
        for iy in range(n2):
            for jx, jy in ((ix + 1, iy), (ix, iy + 1)):
                if jx < n1 and jy < n2 and dest not in ((ix, iy), (jx, jy)):
                    pairs.append((float(field_[ix, iy] + field_[jx, jy]), (ix, iy), (jx, jy)))
    pairs.sort(key=lambda p: -p[0])
    best: tuple[float, bool, tuple[tuple[int, int], ...]] = (-math.inf, False, ())
    for _, a, b in pairs[:5]:
        table = _shuttle_policy(scenario, a, b)
        if table is None:
            continue
        ev = greedy_rollout(model, table)
        if ev.total_return > best[0]:
            best = (ev.total_return, ev.reached_destination, (a, b))
    return best


def _shuttle_policy(scenario: Scenario, a: tuple[int, int], b: tuple[int, int]
                    ) -> NDArray[np.float64] | None:
    n1, n2 = scenario.cells
    dest = scenario.destination_cell
    dist = np.full((n1, n2), -1, dtype=np.int64)
    dist[a] = 0
    frontier = [a]
    while frontier:  # breadth-first distances to a, the destination blocked
        nxt = []
        for cx, cy in frontier:
            for dx, dy in ACTION_DELTAS:
                c = (cx + dx, cy + dy)
                if 0 <= c[0] < n1 and 0 <= c[1] < n2 and c != dest and dist[c] < 0:
                    dist[c] = dist[cx, cy] + 1
                    nxt.append(c)
        frontier = nxt
    if dist[scenario.start_cell] < 0:
        return None
    table = np.zeros((n1 * n2, 4))
    for ix in range(n1):
        for iy in range(n2):
            if (ix, iy) == dest:
                continue
            target = b if (ix, iy) == a else a if (ix, iy) == b else None
            scores = []
            for dx, dy in ACTION_DELTAS:
                c = (ix + dx, iy + dy)
                inside = 0 <= c[0] < n1 and 0 <= c[1] < n2 and c != dest
                if target is not None:
                    scores.append(0.0 if c == target else math.inf)
                else:
                    scores.append(float(dist[c]) if inside and dist[c] >= 0 else math.inf)
            table[ix * n2 + iy, int(np.argmin(scores))] = 1.0
    return table


def paper_mdp_facts(scenario: Scenario, optimum_return: float, shortest_path_esutr: float
                    ) -> dict[str, float]:
    """The numbers behind "what the paper's MDP rewards", for one scenario under ``paper``.

    - ``home_return``: the best return of a shortest flight home, d ESUTR_sp - R(dest) + bonus
      (d = fewest steps; ESUTR_sp the optima table's shortest_path_esutr, which counts R(dest)).
    - ``once_bound``: the most any flight that visits each cell at most once can earn (every
      cell's rate once, the start's and the destination's excluded, plus the bonus): every
      cell-only deterministic policy that arrives is such a flight.
    - ``loiter_return``: the return of a cell-only policy that shuttles between a pair of
      adjacent cells of high rate (it never arrives; `_loiter_return`).
    Each also as a fraction of ``optimum_return`` (``*_fraction``).
    """
    field_ = scenario.reward_field()
    start, dest = scenario.start_cell, scenario.destination_cell
    bonus = scenario.destination_factor * float(field_.max())
    d = abs(start[0] - dest[0]) + abs(start[1] - dest[1])
    home = d * shortest_path_esutr - float(field_[dest]) + bonus
    once = float(field_.sum()) - float(field_[start]) - float(field_[dest]) + bonus
    loiter, arrives, _ = _loiter_return(scenario)
    facts = {"home_return": home, "once_bound": once, "loiter_return": loiter,
             "loiter_arrives": float(arrives), "shortest_steps": float(d),
             "max_steps": float(scenario.max_steps)}
    for key in ("home_return", "once_bound", "loiter_return"):
        facts[key.replace("_return", "").replace("_bound", "") + "_fraction"] = (
            facts[key] / optimum_return if optimum_return else math.nan)
    return facts


# ---------------------------------------------------------------------------------------------
# A small document model rendered to Markdown and to HTML
# ---------------------------------------------------------------------------------------------
@dataclass
class _Doc:
    blocks: list[tuple[Any, ...]] = field(default_factory=list)

    def h(self, level: int, text: str) -> None:
        self.blocks.append(("h", level, text))

    def p(self, text: str) -> None:
        self.blocks.append(("p", text))

    def ul(self, items: Iterable[str]) -> None:
        self.blocks.append(("ul", list(items)))

    def table(self, header: Sequence[str], rows: Sequence[Sequence[str]]) -> None:
        self.blocks.append(("table", list(header), [list(r) for r in rows]))

    def figure(self, relpath: str, png: bytes, caption: str) -> None:
        self.blocks.append(("figure", relpath, png, caption))


def _md_cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _to_markdown(doc: _Doc) -> str:
    out: list[str] = []
    for block in doc.blocks:
        kind = block[0]
        if kind == "h":
            out.append("#" * block[1] + " " + block[2])
        elif kind == "p":
            out.append(block[1])
        elif kind == "ul":
            out.append("\n".join(f"- {item}" for item in block[1]))
        elif kind == "table":
            header, rows = block[1], block[2]
            lines = ["| " + " | ".join(_md_cell(c) for c in header) + " |",
                     "|" + "|".join("---" for _ in header) + "|"]
            lines += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in rows]
            out.append("\n".join(lines))
        elif kind == "figure":
            out.append(f"![{block[3]}]({block[1]})\n\n*{block[3]}*")
        out.append("")
    return "\n".join(out)


def _inline_html(text: str) -> str:
    escaped = html.escape(text, quote=False)
    escaped = re.sub(r"`([^`]+)`", r"<code>\1</code>", escaped)
    return re.sub(r"\*\*([^*]+)\*\*", r"<strong>\1</strong>", escaped)


_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; max-width: 72rem;
       margin: 2rem auto; padding: 0 1rem; color: #1b1b1b; line-height: 1.45; }
h1, h2, h3 { line-height: 1.2; }
h2 { border-bottom: 1px solid #ccc; padding-bottom: .2rem; margin-top: 2.2rem; }
table { border-collapse: collapse; margin: .8rem 0; font-size: .86rem; }
th, td { border: 1px solid #bbb; padding: .25rem .45rem; vertical-align: top; }
th { background: #f0f0f0; text-align: left; }
tr:nth-child(even) td { background: #fafafa; }
code { background: #f3f3f3; padding: 0 .2rem; border-radius: 3px; }
figure { margin: 1rem 0; }
figure img { width: min(100%, 40rem); height: auto; border: 1px solid #ddd; }
figcaption { font-size: .86rem; color: #444; max-width: 48rem; }
.supported { color: #006400; font-weight: 600; }
.not-supported { color: #a00000; font-weight: 600; }
.inconclusive { color: #7a5a00; font-weight: 600; }
"""


def _html_cell(text: str) -> str:
    inner = _inline_html(text)
    for outcome in (NOT_SUPPORTED, SUPPORTED, INCONCLUSIVE):  # "not supported" first
        if text.startswith(outcome):
            css = outcome.replace(" ", "-")
            return f'<span class="{css}">{html.escape(outcome)}</span>{inner[len(outcome):]}'
    return inner


def _to_html(doc: _Doc, title: str) -> str:
    out = ["<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8">',
           f"<title>{html.escape(title)}</title>", f"<style>{_CSS}</style>", "</head>",
           "<body>"]
    for block in doc.blocks:
        kind = block[0]
        if kind == "h":
            out.append(f"<h{block[1]}>{_inline_html(block[2])}</h{block[1]}>")
        elif kind == "p":
            out.append(f"<p>{_inline_html(block[1])}</p>")
        elif kind == "ul":
            out.append("<ul>" + "".join(f"<li>{_inline_html(i)}</li>" for i in block[1])
                       + "</ul>")
        elif kind == "table":
            head = "".join(f"<th>{_inline_html(c)}</th>" for c in block[1])
            body = "".join("<tr>" + "".join(f"<td>{_html_cell(c)}</td>" for c in row) + "</tr>"
                           for row in block[2])
            out.append(f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>")
        elif kind == "figure":
            data = base64.b64encode(block[2]).decode("ascii")
            out.append(f'<figure><img alt="{html.escape(block[3])}" '
                       f'src="data:image/png;base64,{data}">'
                       f"<figcaption>{_inline_html(block[3])}</figcaption></figure>")
    out += ["</body>", "</html>", ""]
    return "\n".join(out)


# ---------------------------------------------------------------------------------------------
# The report
# ---------------------------------------------------------------------------------------------
def _g(v: float, digits: int = 4) -> str:
    if v is None or math.isnan(v):
        return "—"
    return f"{v:.{digits}g}"


def _row(s: AlgorithmSummary) -> list[str]:
    median_e = s.median_episodes_to_threshold
    known = s.known_episodes_to_threshold.size
    if math.isnan(median_e):
        ett = "n/a"
    elif math.isinf(median_e):
        ett = f"never (> {s.episodes_budget})"
    else:
        ett = f"{median_e:g}"
    mean, half = s.final_return_ci
    final = f"{_g(mean)} ± {_g(half)}" if not math.isnan(half) else f"{_g(mean)} (n = 1)"
    qm, qlo, qhi = s.quality_stats
    esutr = s.esutr_median
    pct = esutr / s.esutr_optimum * 100 if s.esutr_optimum else math.nan
    rates = "; ".join(_g(v) for v in s.user_rates_mean) or "—"
    return [
        algorithm_label(s.algorithm),
        str(s.n),
        ett,
        f"{s.seeds_reaching_threshold}/{known}",
        final,
        f"{qm:.3f} [{qlo:.3f}, {qhi:.3f}]",
        f"{_g(esutr)} ({s.esutr_defined}/{s.n})",
        "—" if math.isnan(pct) else f"{pct:.1f}",
        f"{s.arrived}/{s.n}",
        _g(float(np.mean(s.data_bits))),
        rates,
        _g(float(np.mean(s.wall_s))),
    ]


def table_header(threshold: float = 0.9, confidence: float = 0.95) -> list[str]:
    """The columns of a setting's table (docs/outputs.md defines each)."""
    return [
        "algorithm", "seeds", f"episodes to q ≥ {threshold:g} (median)",
        f"seeds reaching q ≥ {threshold:g}", f"final return (mean ± {confidence:.0%} CI)",
        "quality (median [min, max])", "greedy ESUTR (bit/s, median; seeds defined)",
        "ESUTR / optimum (%)", "arrives (seeds)", "data (bit, mean)",
        "user mean rates (bit/s, mean)", "wall time (s, mean)",
    ]


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text)


def _definitions(threshold: float, confidence: float, smoothing: int) -> list[str]:
    return [
        "**return**: the sum of a trajectory's rewards in physical units: the rates R(s') in "
        "bit/s of the cells moved into, the arrival bonus (destination_factor × max R) instead "
        "of the destination's rate, the boundary reward for a rebound. Its unit is bit/s "
        "summed over steps (× T s gives bits).",
        "**greedy rollout**: the learner's most probable (QiRL) or highest-valued (Q-learning) "
        "action in every state, ties to the lowest action, from the start until arrival, "
        "failure (`arrive`) or floor(E/T) steps. **final return**: the greedy rollout's "
        "return after training.",
        "**ESUTR** (problem (3)): (1/F) Σ_{f=1..F} R(L_f) over a trajectory that reaches the "
        "destination with no rebound in F ≤ floor(E/T) steps (the destination's rate counted, "
        "not the bonus); undefined otherwise. **ESUTR / optimum**: the median greedy ESUTR "
        "over the seeds where it is defined, divided by the exact ESUTR optimum.",
        "**quality** q ∈ [0, 1]: under `paper`, greedy return / exact optimum return; under "
        "`arrive`, greedy ESUTR / ESUTR optimum (0 where the rollout does not arrive or "
        "rebounds). Measured at checkpoints during training and after it (final quality).",
        f"**episodes to threshold**: the first checkpoint episode at which q ≥ {threshold:g}, "
        "the same threshold for every learner; a seed that never reaches it counts as +∞ in "
        "medians and rank tests; the table's median is over seeds.",
        f"**{confidence:.0%} CI**: the t-interval mean ± t_{{(1+c)/2, n−1}} s/√n over seeds "
        "(s the sample standard deviation, n the seeds); a difference of means uses Welch's "
        "interval (Welch-Satterthwaite degrees of freedom).",
        "**Mann-Whitney U** (one-sided): U of the first sample from midranks of the pooled "
        "seeds; normal approximation with tie correction and a continuity correction of 1/2.",
        "**arrives**: seeds whose greedy rollout reaches the destination.",
        "**data**: Σ over the greedy trajectory's steps of the sum rate × T, in bits. **user "
        "mean rates**: each ground user's rate (bit/s) averaged over the greedy trajectory's "
        "steps, then over seeds, users in scenario order.",
        "**wall time**: seconds spent learning (compilation excluded), mean over seeds.",
        f"**Fig. 3(a) curves**: per seed, the trailing moving average of the last {smoothing} "
        "episode returns (fewer at the start); per episode, the mean over seeds and its "
        f"{confidence:.0%} t-interval as a band. Returns there are the behaviour policy's "
        "(exploration included).",
    ]


def build_report(data: ReportData, out_dir: str | Path, *, threshold: float = 0.9,
                 alpha: float = 0.05, confidence: float = 0.95, smoothing: int = 20
                 ) -> ReportPaths:
    """Write ``report.md``, ``report.html`` and ``figures/*.{png,svg}`` under ``out_dir``.

    ``threshold``: the quality every learner's episodes to threshold use (default 0.9);
    ``alpha``: the significance level of the verdicts' tests; ``confidence``: of the intervals;
    ``smoothing``: Fig. 3(a)'s moving-average window (episodes). Every file is written
    atomically. Returns the paths.
    """
    out = Path(out_dir)
    t = _tables(data)
    settings = _settings(t)
    if not settings:
        raise ValueError("runs: no rows: nothing to report")
    figures: list[Path] = []

    def figure(fig: Any, name: str) -> tuple[str, bytes]:
        png, svg = save_figure(fig, out / "figures" / name)
        figures.extend([png, svg])
        return f"figures/{png.name}", png.read_bytes()

    doc = _Doc()
    title = "uavqirl report: the paper's Fig. 3 and its claims"
    doc.h(1, title)
    n_runs = len(t.runs)
    algorithms = ordered_algorithms(t.runs["algorithm"].unique())
    doc.p(f"{n_runs} runs: {len(algorithms)} algorithms ("
          + ", ".join(f"`{a}`" for a in algorithms) + f"), {len(settings)} settings "
          "(scenario × formulation), "
          f"{t.runs.groupby(['algorithm', 'scenario', 'formulation'])['seed'].nunique().max()} "
          f"seeds at most per algorithm and setting. Convergence is measured by the episodes "
          f"until quality reaches {threshold:g} (the same threshold for every learner); "
          "Definitions are at the end.")

    verdicts = _verdicts(t, settings, threshold, alpha, confidence)
    rules = claim_rules(threshold, alpha, confidence)
    doc.h(2, "Verdicts")
    setting_names = [f"{s} · {f}" for s, f in settings]
    summary_rows = []
    for claim, text in CLAIMS.items():
        mine = [v for v in verdicts if v.claim == claim]
        counts = {o: sum(v.outcome == o for v in mine)
                  for o in (SUPPORTED, NOT_SUPPORTED, INCONCLUSIVE)}
        overall = (f"{counts[SUPPORTED]} supported, {counts[NOT_SUPPORTED]} not supported, "
                   f"{counts[INCONCLUSIVE]} inconclusive")
        summary_rows.append([f"{claim}: {text}", *[v.outcome for v in mine], overall])
    doc.table(["claim", *setting_names, "over the settings"], summary_rows)
    doc.p(f"Each verdict is computed from the runs by the rule below (significance level "
          f"α = {alpha:g}); 'inconclusive' means the data cannot decide under that rule. "
          "QiRL there is `qirl` (Algorithm 1); `qirl-grover` appears in the tables, not in the "
          "verdicts. Seeds are independent runs, so the tests are unpaired.")
    for claim, text in CLAIMS.items():
        doc.h(3, f"{claim}: {text}")
        doc.p(f"Rule: {rules[claim]}")
        doc.ul(f"{v.scenario} · {v.formulation}: **{v.outcome}**: {v.detail}."
               for v in verdicts if v.claim == claim)

    doc.h(2, "Results")
    doc.h(3, "Fig. 3(a): accumulated reward per episode")
    rel, png = figure(fig3a_returns(t.episodes, t.optima, smoothing=smoothing,
                                    confidence=confidence), "fig3a_returns")
    doc.figure(rel, png, f"Episode return (behaviour policy, physical units) per episode: mean "
               f"over seeds of {smoothing}-episode moving averages with its {confidence:.0%} "
               "t-interval band; dashed: the exact optimum return of the formulation.")
    for scenario_name, formulation in settings:
        scenario = _scenario(data, scenario_name)
        doc.h(3, f"{scenario_name} · {formulation}")
        summaries = _summarise(t, scenario_name, formulation, threshold, confidence)
        doc.table(table_header(threshold, confidence), [_row(s) for s in summaries])
        opt = t.optima[(t.optima["scenario"] == scenario_name)
                       & (t.optima["formulation"] == formulation)]
        if opt.empty:
            doc.p("No optimum for this setting in the optima table.")
            continue
        o = opt.iloc[0]
        doc.p(f"Exact optimum return {_g(float(o['optimum_return']))} "
              f"({len(as_trajectory(o['optimum_return_trajectory'])) - 1} steps); ESUTR "
              f"optimum {_g(float(o['esutr_optimum']))} bit/s "
              f"({len(as_trajectory(o['esutr_trajectory'])) - 1} steps); best shortest path "
              f"ESUTR {_g(float(o['shortest_path_esutr']))} bit/s.")
        runs = t.runs[(t.runs["scenario"] == scenario_name)
                      & (t.runs["formulation"] == formulation)]
        if formulation == "arrive":
            reference, label = o["esutr_trajectory"], "ESUTR optimum (problem (3))"
        else:
            reference, label = o["optimum_return_trajectory"], "exact optimum (return)"
        rel, png = figure(fig3_trajectories(scenario, runs, reference, optimum_label=label),
                          f"fig3_trajectories_{_slug(scenario_name)}_{_slug(formulation)}")
        doc.figure(rel, png, f"{scenario_name}, {formulation}: greedy trajectory of each "
                   "algorithm's median-quality seed over the sum-rate field, and the "
                   f"{label}. Numbers: visits of a cell visited more than once (a dashed "
                   "box: a loop, its cells each visited N× or N–M×); arrows: directions "
                   "flown.")
        policy = data.policies.get((scenario_name, formulation))
        if policy is not None:
            rel, png = figure(qirl_policy_map(scenario, policy.probabilities, formulation),
                              f"qirl_policy_{_slug(scenario_name)}_{_slug(formulation)}")
            doc.figure(rel, png, f"{scenario_name}, {formulation}: QiRL's most probable "
                       f"action per state after training ("
                       + ("seed unknown" if policy.seed is None else f"seed {policy.seed}")
                       + "), coloured by "
                       "its probability.")

    _mdp_section(doc, data, t, settings)
    doc.h(2, "Definitions")
    doc.ul(_definitions(threshold, confidence, smoothing))
    _provenance(doc, data, t)

    markdown = _to_markdown(doc)
    page = _to_html(doc, title)
    atomic_write_text(out / "report.md", markdown)
    atomic_write_text(out / "report.html", page)
    return ReportPaths(out / "report.md", out / "report.html", tuple(figures))


def _mdp_section(doc: _Doc, data: ReportData, t: _Tables,
                 settings: Sequence[tuple[str, str]]) -> None:
    doc.h(2, "What the paper's MDP rewards")
    doc.p("With γ = 1 and a positive rate in every cell, the return grows with every step "
          "flown, and the arrival bonus (10 × max R in the paper) is worth only ten steps over "
          "the best cell. So under `paper` the return-maximising behaviour is to loiter near "
          "the best cells for nearly all floor(E/T) steps and to arrive at the very end, and "
          "only a policy that knows the time can do that. A policy of the learners' form "
          "(a function of the cell) is deterministic in a deterministic MDP: it either arrives "
          "visiting each cell at most once, or enters a loop and never arrives. The numbers:")
    for scenario_name in sorted({s for s, _ in settings}):
        scenario = _scenario(data, scenario_name)
        opt = t.optima[(t.optima["scenario"] == scenario_name)
                       & (t.optima["formulation"] == "paper")]
        items = []
        if not opt.empty:
            o = opt.iloc[0]
            v = float(o["optimum_return"])
            steps = len(as_trajectory(o["optimum_return_trajectory"])) - 1
            facts = paper_mdp_facts(scenario, v, float(o["shortest_path_esutr"]))
            items += [
                f"exact optimum return {_g(v)}: {steps} steps of floor(E/T) = "
                f"{scenario.max_steps}"
                + (", arriving at the last allowed step" if steps == scenario.max_steps
                   else ""),
                f"flying straight home (best shortest path, {int(facts['shortest_steps'])} "
                f"steps): {_g(facts['home_return'])}, {facts['home_fraction']:.1%} of the "
                "optimum",
                f"any flight that visits each cell at most once (every cell-only policy that "
                f"arrives): at most {_g(facts['once_bound'])}, "
                f"{facts['once_fraction']:.1%} of the optimum",
                f"a cell-only policy that shuttles between two adjacent good cells: "
                f"{_g(facts['loiter_return'])}, {facts['loiter_fraction']:.1%} of the "
                f"optimum, {'arriving' if facts['loiter_arrives'] else 'never arriving'}",
            ]
            esutr_steps = len(as_trajectory(o["esutr_trajectory"])) - 1
            if esutr_steps > facts["shortest_steps"]:
                items.append(
                    f"problem (3) itself, with F free up to floor(E/T), rewards loitering too: "
                    f"its optimum ({_g(float(o['esutr_optimum']))} bit/s) flies {esutr_steps} "
                    f"steps, against {int(facts['shortest_steps'])} for the shortest flight "
                    f"({float(o['shortest_path_esutr']) / float(o['esutr_optimum']):.1%} of "
                    "the optimum ESUTR)")
        for formulation in ("paper", "arrive"):
            runs = t.runs[(t.runs["scenario"] == scenario_name)
                          & (t.runs["formulation"] == formulation)]
            if runs.empty:
                continue
            parts = []
            for algorithm in ordered_algorithms(runs["algorithm"].unique()):
                r = runs[runs["algorithm"] == algorithm]
                parts.append(f"{algorithm_label(algorithm)} {int(r['reached'].sum())}/{len(r)}"
                             f" (median q {float(r['quality'].median()):.2f})")
            items.append(f"greedy rollouts that arrive under `{formulation}`: "
                         + ", ".join(parts))
        arrive = t.optima[(t.optima["scenario"] == scenario_name)
                          & (t.optima["formulation"] == "arrive")]
        if not arrive.empty:
            a = arrive.iloc[0]
            items.append(
                f"under `arrive`: optimum return {_g(float(a['optimum_return']))}; ESUTR "
                f"optimum {_g(float(a['esutr_optimum']))} bit/s; the best shortest path's "
                f"ESUTR is {float(a['shortest_path_esutr']) / float(a['esutr_optimum']):.1%} "
                "of it")
        doc.h(3, scenario_name)
        doc.ul(items)
    doc.p("So under `paper` a cell-only learner is rewarded for never arriving, and a quality "
          "measured against the return optimum can be high for a greedy rollout that never "
          "reaches the destination: the paper's objective, the ESUTR of a flight that does "
          "arrive, is then undefined. Under `arrive` the state is (cell, homebound) with "
          "homebound = (steps left − fewest steps to the destination ≤ 1), and a move after "
          "which the destination is out of reach ends the episode without the bonus: a policy "
          "of the learners' form can loiter while outbound and fly home when the flag rises, "
          "so the best policy the learners can represent arrives, and quality there is the "
          "greedy ESUTR over the ESUTR optimum (0 for a rollout that does not arrive).")


def _provenance(doc: _Doc, data: ReportData, t: _Tables) -> None:
    from uavqirl import __version__

    doc.h(2, "Provenance")
    meta = dict(data.meta)
    first = ["package_version", "date", "machine", "seeds", "episodes", "hyperparameters"]
    keys = [k for k in first if k in meta] + sorted(k for k in meta if k not in first)
    rows = []
    for key in keys:
        value = meta[key]
        if key == "scenario_files" and isinstance(value, Mapping):
            # a file's text is in meta.json and in the folder, not in the report
            rows.append([key, "; ".join(
                f"{name}: {v.get('file', '?')} (from {v.get('source', '?')}, sha256 "
                f"{str(v.get('sha256', '?'))[:12]}…)" if isinstance(v, Mapping) else
                f"{name}: {v}" for name, v in value.items())])
            continue
        rows.append([key, value if isinstance(value, str) else
                     json.dumps(value, sort_keys=True, default=str)])
    if rows:
        doc.p("From the results' metadata:")
        doc.table(["key", "value"], rows)
    else:
        doc.p("The results carry no metadata.")
    hp_rows = []
    for algorithm in ordered_algorithms(t.runs["algorithm"].unique()):
        values = t.runs.loc[t.runs["algorithm"] == algorithm, "hyperparameters"] \
            if "hyperparameters" in t.runs.columns else pd.Series(dtype=object)
        distinct = sorted({json.dumps(parse_json(v), sort_keys=True) for v in values
                           if v is not None})
        budget = sorted({int(e) for e in t.runs.loc[t.runs["algorithm"] == algorithm,
                                                    "episodes"]})
        hp_rows.append([algorithm, ", ".join(map(str, budget)), " / ".join(distinct) or "—"])
    doc.p("Episodes and hyperparameters per algorithm, from the runs table:")
    doc.table(["algorithm", "episodes", "hyperparameters"], hp_rows)
    now = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    doc.p(f"Report written by uavqirl {__version__} on {now}, Python "
          f"{platform.python_version()}, {platform.platform(terse=True)}.")
