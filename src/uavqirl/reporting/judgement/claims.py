"""The paper's claims (Section V, the discussion of Fig. 3) and the rules that decide them.

`CLAIMS` states them; `speed_verdict` is the speed rule of C1, C2 and C5 ("A converges faster
than B"), decided under each convergence metric of `uavqirl.reporting.numbers.convergence.METRICS`
(greedy, greedy-sustained, behaviour, behaviour-sustained) at each threshold; C3 and C4 compare
final qualities (metric ``final-quality``). `claim_verdicts` applies the rules in every setting
(scenario, formulation, tuning) and returns one `Verdict` per claim, setting, metric and
threshold, with the numbers the rule compared and Holm-adjusted p-values (`with_holm`): one
family per metric and threshold, the claims' own direction and the opposite one each a family.
The verdict words: supported, contradicted (significantly the opposite), not supported (the
estimate misses the claim, not significantly the opposite), inconclusive (the data cannot
decide under the rule) and not applicable (C3, C4 where fewer than half the seeds of a
compared learner arrive). Tests are unpaired (seeds are independent runs).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray

from uavqirl.reporting.document import (
    CONTRADICTED,
    INCONCLUSIVE,
    NOT_APPLICABLE,
    NOT_SUPPORTED,
    SUPPORTED,
)
from uavqirl.reporting.numbers.convergence import (
    METRICS,
    SETTING_KEYS,
    convergence_tables,
    with_tuning,
)
from uavqirl.reporting.numbers.data import ReportData, ReportTables, report_tables
from uavqirl.reporting.numbers.frames import TUNING_ORDER
from uavqirl.reporting.numbers.statistics import holm, mann_whitney_u, welch_interval

__all__ = [
    "CLAIMS",
    "CONTRADICTED",
    "EQUIVALENCE_MARGIN",
    "FINAL_QUALITY",
    "HEADLINE_THRESHOLD",
    "INCONCLUSIVE",
    "MIN_SEEDS",
    "MUCH_FASTER_RATIO",
    "NOT_APPLICABLE",
    "NOT_SUPPORTED",
    "QUALITY_CLAIMS",
    "SPEED_CLAIMS",
    "SUBOPTIMAL_QUALITY",
    "SUPPORTED",
    "THRESHOLDS",
    "SpeedClaim",
    "SpeedTest",
    "Verdict",
    "claim_rules",
    "claim_verdicts",
    "decide_c3",
    "decide_c4",
    "decide_speed",
    "settings_of_runs",
    "speed_verdict",
    "verdicts_of",
    "with_holm",
]

MIN_SEEDS = 3
"""Fewer seeds than this in a group make a rank-test verdict inconclusive."""
MUCH_FASTER_RATIO = 0.5
"""C1: 'much faster' means QiRL's median episodes to threshold at most this times ε-greedy's."""
SUBOPTIMAL_QUALITY = 0.95
"""C3: a median final quality below this is a sub-optimal trajectory."""
EQUIVALENCE_MARGIN = 0.05
"""C4: QiRL is 'as good as' ε-greedy unless its mean final quality is lower by more than this."""
THRESHOLDS = (0.8, 0.85, 0.9, 0.95)
"""The thresholds theta the speed claims are decided at (the threshold sweep)."""
HEADLINE_THRESHOLD = 0.9
"""The threshold of the headline verdicts."""
FINAL_QUALITY = "final-quality"
"""The metric of C3 and C4: each seed's final greedy quality."""

CLAIMS: dict[str, str] = {
    "C1": "QiRL converges much faster than Q-learning with ε-greedy exploration.",
    "C2": "QiRL converges (somewhat) faster than Q-learning with Boltzmann exploration.",
    "C3": "Boltzmann exploration ends on a sub-optimal trajectory (worse than ε-greedy's).",
    "C4": "QiRL's trajectory is as good as ε-greedy's (\"equivalently optimal\").",
    "C5": "Boltzmann exploration converges faster than ε-greedy exploration.",
}
"""The paper's claims (Section V, discussion of Fig. 3)."""


@dataclass(frozen=True)
class SpeedClaim:
    """A claim "``a`` converges faster than ``b``": met when r < ratio (strict) or r <= it."""

    a: str
    b: str
    ratio: float
    strict: bool


SPEED_CLAIMS: dict[str, SpeedClaim] = {
    "C1": SpeedClaim("qirl", "qlearning-egreedy", MUCH_FASTER_RATIO, False),
    "C2": SpeedClaim("qirl", "qlearning-boltzmann", 1.0, True),
    "C5": SpeedClaim("qlearning-boltzmann", "qlearning-egreedy", 1.0, True),
}
"""The speed claims; QiRL is ``qirl`` (Algorithm 1)."""
QUALITY_CLAIMS: dict[str, tuple[str, str]] = {
    "C3": ("qlearning-boltzmann", "qlearning-egreedy"),
    "C4": ("qirl", "qlearning-egreedy"),
}
"""The final-quality claims: (learner a, learner b) compared."""


@dataclass(frozen=True)
class SpeedTest:
    """The speed rule's verdict on "A converges faster than B", with the numbers it compared.

    ``ratio`` is r = median A / median B (NaN where undefined: both medians +inf, or a group
    empty); ``p_value`` the one-sided Mann-Whitney U p of "A smaller", ``p_value_opposite``
    that of "A larger" (both NaN where a guard decided before any test); medians may be +inf.
    """

    verdict: str
    ratio: float
    p_value: float
    p_value_opposite: float
    median_a: float
    median_b: float
    reaching_a: int
    reaching_b: int
    n_a: int
    n_b: int


def _ratio(a: float, b: float) -> float:
    if math.isinf(a) and math.isinf(b):
        return math.nan
    if math.isinf(b):
        return 0.0
    if math.isinf(a):
        return math.inf
    return a / b if b > 0 else math.inf


def _episodes(values: ArrayLike, name: str) -> NDArray[np.float64]:
    x = np.asarray(values, dtype=np.float64).ravel()
    if np.isnan(x).any():
        raise ValueError(f"{name}: NaN episodes to threshold (a seed that never reaches it is "
                         "+inf)")
    return x


def decide_speed(ratio: float, p: float, p_opposite: float, *, claim_ratio: float,
                 strict: bool, alpha: float = 0.05) -> str:
    """The speed rule once its guards have passed: the verdict from r and the two p values.

    r undefined (NaN: both medians +inf): contradicted if ``p_opposite`` < ``alpha``, else
    inconclusive. Otherwise supported if r meets the claim and ``p`` < ``alpha``; else
    contradicted if ``p_opposite`` < ``alpha``; else not supported if r misses the claim;
    else inconclusive.
    """
    if math.isnan(ratio):
        return CONTRADICTED if p_opposite < alpha else INCONCLUSIVE
    meets = ratio < claim_ratio if strict else ratio <= claim_ratio
    if meets and p < alpha:
        return SUPPORTED
    if p_opposite < alpha:
        return CONTRADICTED
    return INCONCLUSIVE if meets else NOT_SUPPORTED


def speed_verdict(a: ArrayLike, b: ArrayLike, *, claim_ratio: float, strict: bool,
                  floor: float, alpha: float = 0.05) -> SpeedTest:
    """The speed rule for the claim "A converges faster than B".

    ``a``, ``b``: each seed's episodes to threshold (+inf: never reached). r = median A /
    median B, 0 when only B's median is +inf, +inf when only A's is, undefined (NaN) when both
    are. The claim is met when r < ``claim_ratio`` (``strict``) or r <= it. In order:

    - inconclusive if either group has fewer than `MIN_SEEDS` seeds, if no seed of either
      reaches the threshold, or if both medians sit at the metric's ``floor`` (the earliest
      episode the metric can give: median <= floor); no test is made (p values NaN);
    - otherwise one-sided Mann-Whitney U tests give p (A smaller) and p' (A larger), and
      `decide_speed` decides.
    """
    x, y = _episodes(a, "a"), _episodes(b, "b")
    nan = math.nan
    ma = float(np.median(x)) if x.size else nan
    mb = float(np.median(y)) if y.size else nan
    r = _ratio(ma, mb) if x.size and y.size else nan
    reach_a, reach_b = int(np.isfinite(x).sum()), int(np.isfinite(y).sum())

    def result(verdict: str, p: float = nan, p_opp: float = nan) -> SpeedTest:
        return SpeedTest(verdict, r, p, p_opp, ma, mb, reach_a, reach_b, int(x.size),
                         int(y.size))

    if x.size < MIN_SEEDS or y.size < MIN_SEEDS:
        return result(INCONCLUSIVE)
    if reach_a == 0 and reach_b == 0:
        return result(INCONCLUSIVE)
    if ma <= floor and mb <= floor:
        return result(INCONCLUSIVE)
    p = mann_whitney_u(x, y, "less").p
    p_opp = mann_whitney_u(x, y, "greater").p
    return result(decide_speed(r, p, p_opp, claim_ratio=claim_ratio, strict=strict,
                               alpha=alpha), p, p_opp)


def decide_c3(median_a: float, median_b: float, p: float, p_opposite: float,
              alpha: float = 0.05) -> str:
    """C3 once its guards have passed (a Boltzmann's, b ε-greedy's final qualities).

    Supported if median q(a) < `SUBOPTIMAL_QUALITY` and p (a smaller) < ``alpha``;
    contradicted if p' (a larger) < ``alpha``; not supported if median q(a) >=
    `SUBOPTIMAL_QUALITY` or >= median q(b); inconclusive otherwise.
    """
    if median_a < SUBOPTIMAL_QUALITY and p < alpha:
        return SUPPORTED
    if p_opposite < alpha:
        return CONTRADICTED
    if median_a >= SUBOPTIMAL_QUALITY or median_a >= median_b:
        return NOT_SUPPORTED
    return INCONCLUSIVE


def decide_c4(difference: float, low: float, high: float) -> str:
    """C4 from d = mean q(QiRL) - mean q(ε-greedy) and its Welch interval [low, high].

    Supported if low >= -m (m = `EQUIVALENCE_MARGIN`); contradicted if high < -m (worse by
    more than the margin, significantly); not supported if d < -m; inconclusive otherwise
    (also where the interval is undefined: NaN bounds).
    """
    m = EQUIVALENCE_MARGIN
    if low >= -m:
        return SUPPORTED
    if high < -m:
        return CONTRADICTED
    if difference < -m and not math.isnan(low):
        return NOT_SUPPORTED
    return INCONCLUSIVE


@dataclass(frozen=True)
class Verdict:
    """The verdict on one claim in one setting under one metric and threshold (one row).

    ``a`` and ``b`` are the learners compared ("a faster than b", "a worse than b", "a as good
    as b"); medians are of episodes to threshold (speed claims) or final quality (C3, C4);
    ``threshold`` is NaN for ``final-quality``. NaN stands for undefined (a p value of a rule
    that made no test, C4's p values, a ratio of two +inf medians); ``reaching_*`` are -1
    where not defined (C3, C4). ``p_value_holm`` / ``p_value_opposite_holm``: Holm-adjusted
    in their family; ``verdict_holm``: the rule decided on those.
    """

    claim: str
    scenario: str
    formulation: str
    tuning: str
    metric: str
    threshold: float
    verdict: str
    a: str
    b: str
    ratio: float
    p_value: float
    p_value_opposite: float
    median_a: float
    median_b: float
    reaching_a: int
    reaching_b: int
    n_a: int
    n_b: int
    arrived_a: int
    arrived_b: int
    difference: float
    low: float
    high: float
    rule: str
    floor: float = math.nan
    p_value_holm: float = math.nan
    p_value_opposite_holm: float = math.nan
    verdict_holm: str = ""

    @property
    def setting(self) -> tuple[str, str, str]:
        """(scenario, formulation, tuning)."""
        return self.scenario, self.formulation, self.tuning


def claim_rules(threshold: float = HEADLINE_THRESHOLD, alpha: float = 0.05,
                confidence: float = 0.95) -> dict[str, str]:
    """The rule that decides each claim, as the report and verdicts.json state it."""
    thr = f"{threshold:g}"
    guard = (f"inconclusive if either group has fewer than {MIN_SEEDS} seeds, if no seed of "
             f"either reaches θ = {thr}, or if both medians sit at the metric's floor (its "
             "earliest possible episode)")
    test = (f"one-sided Mann-Whitney U tests give p (A smaller) and p' (A larger); "
            f"both medians +∞: contradicted if p' < {alpha:g}, else inconclusive")

    def speed(claim: SpeedClaim) -> str:
        op = "<" if claim.strict else "≤"
        return (f"E = a seed's episodes to θ = {thr} under the metric (+∞ when never); "
                f"A = {claim.a}, B = {claim.b}, r = median E(A) / median E(B) (0 when only "
                f"B's median is +∞, +∞ when only A's is); {guard}; {test}; otherwise "
                f"supported if r {op} {claim.ratio:g} and p < {alpha:g}; contradicted if "
                f"p' < {alpha:g}; not supported if r misses {op} {claim.ratio:g}; "
                "inconclusive otherwise.")

    applicable = ("not applicable if fewer than half the seeds of either learner arrive "
                  "(greedy rollout reaches the destination)")
    rules = {claim: speed(c) for claim, c in SPEED_CLAIMS.items()}
    rules["C3"] = (
        f"q = final quality, a = qlearning-boltzmann, b = qlearning-egreedy; {applicable}; "
        f"inconclusive with fewer than {MIN_SEEDS} seeds in a group; supported if median q(a) "
        f"< {SUBOPTIMAL_QUALITY:g} and a one-sided Mann-Whitney U test (q(a) smaller) gives "
        f"p < {alpha:g}; contradicted if p' (q(a) larger) < {alpha:g}; not supported if "
        f"median q(a) ≥ {SUBOPTIMAL_QUALITY:g} or ≥ median q(b); inconclusive otherwise.")
    m = f"{EQUIVALENCE_MARGIN:g}"
    rules["C4"] = (
        f"d = mean q(qirl) − mean q(qlearning-egreedy) with its {confidence:.0%} Welch "
        f"t-interval [lo, hi] (non-inferiority, margin m = {m}); {applicable}; supported if "
        f"lo ≥ −{m}; contradicted if hi < −{m}; not supported if d < −{m}; inconclusive "
        "otherwise (also with fewer than 2 seeds in a group).")
    return {claim: rules[claim] for claim in CLAIMS}


def _sort_settings(pairs: Sequence[tuple[str, str, str]]) -> list[tuple[str, str, str]]:
    formulation = {"paper": 0, "arrive": 1}
    tuning = {name: i for i, name in enumerate(TUNING_ORDER)}
    return sorted(set(pairs), key=lambda p: (p[0], formulation.get(p[1], 2), p[1],
                                             tuning.get(p[2], len(tuning)), p[2]))


def settings_of_runs(runs: pd.DataFrame) -> list[tuple[str, str, str]]:
    """The (scenario, formulation, tuning) settings of a runs table, in the report's order.

    Scenarios sorted, ``paper`` before ``arrive``, ``tuned`` before ``paper``.
    """
    r = with_tuning(runs)
    return _sort_settings(list(zip(*(r[k].astype(str) for k in SETTING_KEYS), strict=True)))


class _Groups:
    """A table's rows per (setting, algorithm), each sorted by seed (grouped once)."""

    def __init__(self, frame: pd.DataFrame) -> None:
        self._empty = frame.iloc[0:0]
        self._groups: dict[tuple[str, ...], pd.DataFrame] = {} if frame.empty else {
            tuple(map(str, key)): rows.sort_values("seed", kind="stable")
            for key, rows in frame.groupby([*SETTING_KEYS, "algorithm"], sort=False)}

    def of(self, setting: tuple[str, str, str], algorithm: str) -> pd.DataFrame:
        return self._groups.get((*setting, algorithm), self._empty)


def _row(claim: str, setting: tuple[str, str, str], metric: str, threshold: float, a: str,
         b: str, rule: str, **numbers: Any) -> Verdict:
    nan = math.nan
    fields: dict[str, Any] = {
        "ratio": nan, "p_value": nan, "p_value_opposite": nan, "median_a": nan,
        "median_b": nan, "reaching_a": -1, "reaching_b": -1, "n_a": 0, "n_b": 0,
        "arrived_a": -1, "arrived_b": -1, "difference": nan, "low": nan, "high": nan,
        **numbers}
    return Verdict(claim=claim, scenario=setting[0], formulation=setting[1],
                   tuning=setting[2], metric=metric, threshold=threshold, a=a, b=b,
                   rule=rule, **fields)


def _quality_rows(runs: _Groups, setting: tuple[str, str, str], rules: dict[str, str],
                  alpha: float, confidence: float) -> list[Verdict]:
    out = []
    for claim, (a, b) in QUALITY_CLAIMS.items():
        ra, rb = runs.of(setting, a), runs.of(setting, b)
        qa = ra["quality"].to_numpy(dtype=np.float64)
        qb = rb["quality"].to_numpy(dtype=np.float64)
        arrived = (int(ra["reached"].sum()), int(rb["reached"].sum()))
        numbers: dict[str, Any] = {"n_a": int(qa.size), "n_b": int(qb.size),
                                   "arrived_a": arrived[0], "arrived_b": arrived[1]}
        if qa.size:
            numbers["median_a"] = float(np.median(qa))
        if qb.size:
            numbers["median_b"] = float(np.median(qb))
        if qa.size == 0 or qb.size == 0:
            verdict = INCONCLUSIVE
        elif 2 * arrived[0] < qa.size or 2 * arrived[1] < qb.size:
            verdict = NOT_APPLICABLE
        elif claim == "C3":
            if qa.size < MIN_SEEDS or qb.size < MIN_SEEDS:
                verdict = INCONCLUSIVE
            else:
                p, p_opp = mann_whitney_u(qa, qb, "less").p, mann_whitney_u(qa, qb, "greater").p
                numbers.update(p_value=p, p_value_opposite=p_opp)
                verdict = decide_c3(numbers["median_a"], numbers["median_b"], p, p_opp, alpha)
        else:
            d, lo, hi = welch_interval(qa, qb, confidence)
            numbers.update(difference=d, low=lo, high=hi)
            verdict = decide_c4(d, lo, hi)
        out.append(_row(claim, setting, FINAL_QUALITY, math.nan, a, b, rules[claim],
                        verdict=verdict, **numbers))
    return out


def with_holm(rows: Sequence[Verdict], alpha: float = 0.05) -> list[Verdict]:
    """``rows`` with Holm-adjusted p values and the verdicts decided on them.

    One family per (metric, threshold): the rows of every claim and setting whose rule made a
    test (p not NaN); the claims' direction (``p_value``) and the opposite one
    (``p_value_opposite``) are adjusted each in its own family. ``verdict_holm`` re-decides a
    tested row with the adjusted values (`decide_speed`, `decide_c3`); a row without a test
    keeps its verdict.
    """
    out = list(rows)
    families: dict[tuple[str, str], list[int]] = {}
    for i, v in enumerate(out):
        families.setdefault((v.metric, repr(v.threshold)), []).append(i)
    for members in families.values():
        p = holm([out[i].p_value for i in members])
        p_opp = holm([out[i].p_value_opposite for i in members])
        for i, ph, poh in zip(members, p, p_opp, strict=True):
            out[i] = replace(out[i], p_value_holm=float(ph), p_value_opposite_holm=float(poh))
    for i, v in enumerate(out):
        if math.isnan(v.p_value_holm) and math.isnan(v.p_value_opposite_holm):
            decided = v.verdict
        elif v.claim in SPEED_CLAIMS:
            c = SPEED_CLAIMS[v.claim]
            decided = decide_speed(v.ratio, v.p_value_holm, v.p_value_opposite_holm,
                                   claim_ratio=c.ratio, strict=c.strict, alpha=alpha)
        else:
            decided = decide_c3(v.median_a, v.median_b, v.p_value_holm,
                                v.p_value_opposite_holm, alpha)
        out[i] = replace(v, verdict_holm=decided)
    return out


def verdicts_of(t: ReportTables, thresholds: Sequence[float] = THRESHOLDS, alpha: float = 0.05,
                confidence: float = 0.95) -> list[Verdict]:
    """`claim_verdicts` of tables already read (`uavqirl.reporting.numbers.data.report_tables`)."""
    runs = with_tuning(t.runs)
    figures = convergence_tables(t.episodes, t.checkpoints, t.optima, thresholds)
    settings = _sort_settings(
        settings_of_runs(runs)
        + [s for table in figures.values() for s in settings_of_runs(table)])
    groups = {threshold: _Groups(table) for threshold, table in figures.items()}
    run_groups = _Groups(runs)
    quality_rules = claim_rules(HEADLINE_THRESHOLD, alpha, confidence)
    out: list[Verdict] = []
    for setting in settings:
        for threshold, table in groups.items():
            rules = claim_rules(threshold, alpha, confidence)
            for metric, (column, floor_column) in METRICS.items():
                for claim, c in SPEED_CLAIMS.items():
                    ga, gb = table.of(setting, c.a), table.of(setting, c.b)
                    floors = pd.concat([ga[floor_column], gb[floor_column]])
                    floor = float(floors.max()) if floors.notna().any() else math.nan
                    s = speed_verdict(ga[column], gb[column], claim_ratio=c.ratio,
                                      strict=c.strict, floor=floor, alpha=alpha)
                    out.append(_row(claim, setting, metric, threshold, c.a, c.b, rules[claim],
                                    verdict=s.verdict, ratio=s.ratio, p_value=s.p_value,
                                    p_value_opposite=s.p_value_opposite, median_a=s.median_a,
                                    median_b=s.median_b, reaching_a=s.reaching_a,
                                    reaching_b=s.reaching_b, n_a=s.n_a, n_b=s.n_b,
                                    floor=floor))
        out += _quality_rows(run_groups, setting, quality_rules, alpha, confidence)
    order = list(CLAIMS)
    out.sort(key=lambda v: (order.index(v.claim), settings.index(v.setting),
                            list(METRICS).index(v.metric) if v.metric in METRICS else 99,
                            0.0 if math.isnan(v.threshold) else v.threshold))
    return with_holm(out, alpha)


def claim_verdicts(data: ReportData, thresholds: Sequence[float] = THRESHOLDS,
                   alpha: float = 0.05, confidence: float = 0.95) -> list[Verdict]:
    """The verdict on every claim of `CLAIMS` in every setting, metric and threshold.

    Speed claims (C1, C2, C5) under each metric of `METRICS` at each of ``thresholds``, from
    the convergence figures of the episodes, checkpoints and optima tables
    (`uavqirl.reporting.numbers.convergence.convergence_tables`); C3 and C4 once per setting, from
    the
    runs table's final quality and arrivals. Holm-adjusted (`with_holm`).
    """
    return verdicts_of(report_tables(data), thresholds, alpha, confidence)
