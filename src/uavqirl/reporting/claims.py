"""The paper's claims (Section V, the discussion of Fig. 3) and the rules that decide them.

`CLAIMS` states them, `claim_rules` the rule of each as the report prints it, and
`claim_verdicts` applies the rules to the runs of every setting: supported, not supported or
inconclusive (the data cannot decide under the rule), with the numbers the rule compared.
The tests are unpaired (seeds are independent runs): a one-sided Mann-Whitney U test of the
episodes to threshold (C1, C2) and of the final quality (C3), a Welch t-interval of the
difference of mean qualities for a non-inferiority margin (C4).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uavqirl.reporting.data import ReportData, ReportTables, report_tables, settings_of
from uavqirl.reporting.document import (
    CONTRADICTED,
    INCONCLUSIVE,
    NOT_APPLICABLE,
    NOT_SUPPORTED,
    SUPPORTED,
)
from uavqirl.reporting.statistics import mann_whitney_u, welch_interval
from uavqirl.reporting.style import algorithm_label
from uavqirl.reporting.summary import AlgorithmSummary, summarise_tables

__all__ = [
    "CLAIMS",
    "CONTRADICTED",
    "EQUIVALENCE_MARGIN",
    "INCONCLUSIVE",
    "MIN_SEEDS",
    "MUCH_FASTER_RATIO",
    "NOT_APPLICABLE",
    "NOT_SUPPORTED",
    "SUBOPTIMAL_QUALITY",
    "SUPPORTED",
    "SpeedTest",
    "Verdict",
    "claim_rules",
    "claim_verdicts",
    "speed_verdict",
    "verdicts_of",
]

MIN_SEEDS = 3
"""Fewer seeds than this in a group make a rank-test verdict inconclusive."""
MUCH_FASTER_RATIO = 0.5
"""C1: 'much faster' means QiRL's median episodes to threshold at most this times ε-greedy's."""
SUBOPTIMAL_QUALITY = 0.95
"""C3: a median final quality below this is a sub-optimal trajectory."""
EQUIVALENCE_MARGIN = 0.05
"""C4: QiRL is 'as good as' ε-greedy unless its mean final quality is lower by more than this."""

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


def _episodes(values: ArrayLike, name: str) -> NDArray[np.float64]:
    x = np.asarray(values, dtype=np.float64).ravel()
    if np.isnan(x).any():
        raise ValueError(f"{name}: NaN episodes to threshold (a seed that never reaches it is "
                         "+inf)")
    return x


def speed_verdict(a: ArrayLike, b: ArrayLike, *, claim_ratio: float, strict: bool,
                  floor: float, alpha: float = 0.05) -> SpeedTest:
    """The speed rule for the claim "A converges faster than B".

    ``a``, ``b``: each seed's episodes to threshold (+inf: never reached). r = median A /
    median B, 0 when only B's median is +inf, +inf when only A's is, undefined (NaN) when both
    are. The claim is met when r < ``claim_ratio`` (``strict``) or r <= it. In order:

    - inconclusive if either group has fewer than `MIN_SEEDS` seeds, if no seed of either
      reaches the threshold, or if both medians sit at the metric's ``floor`` (the earliest
      episode the metric can give); no test is made (p values NaN);
    - otherwise one-sided Mann-Whitney U tests give p (A smaller) and p' (A larger);
    - both medians +inf (some seed reaches): contradicted if p' < ``alpha``, else inconclusive;
    - supported if r meets the claim and p < ``alpha``; else contradicted if p' < ``alpha``;
      else not supported if r does not meet the claim; else inconclusive.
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
    if math.isnan(r):
        return result(CONTRADICTED if p_opp < alpha else INCONCLUSIVE, p, p_opp)
    meets = r < claim_ratio if strict else r <= claim_ratio
    if meets and p < alpha:
        return result(SUPPORTED, p, p_opp)
    if p_opp < alpha:
        return result(CONTRADICTED, p, p_opp)
    if not meets:
        return result(NOT_SUPPORTED, p, p_opp)
    return result(INCONCLUSIVE, p, p_opp)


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
    t = report_tables(data)
    return verdicts_of(t, settings_of(t), threshold, alpha, confidence)


def verdicts_of(t: ReportTables, settings: Sequence[tuple[str, str]], threshold: float = 0.9,
                alpha: float = 0.05, confidence: float = 0.95) -> list[Verdict]:
    """`claim_verdicts` of tables already read, in the given settings, claim by claim."""
    out = []
    for scenario, formulation in settings:
        rows = {s.algorithm: s for s in summarise_tables(t, scenario, formulation, threshold,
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
