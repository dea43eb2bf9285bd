"""Tests of the speed rule, `uavqirl.reporting.judgement.claims.speed_verdict`: every branch
reached.

Each case states seeds' episodes to threshold chosen to land in one branch; the p values are
checked against ``scipy.stats.mannwhitneyu`` called here, the medians and ratio against
Python's ``statistics.median`` and the ratio's cases written out.
"""

from __future__ import annotations

import math
import statistics as pystats

import pytest
from scipy import stats

from uavqirl.reporting.judgement.claims import speed_verdict

INF = math.inf


def scipy_p(a: list[float], b: list[float], alternative: str) -> float:
    return float(stats.mannwhitneyu(a, b, alternative=alternative, method="asymptotic",
                                    use_continuity=True).pvalue)


def expected_ratio(a: list[float], b: list[float]) -> float:
    ma, mb = pystats.median(a), pystats.median(b)
    if ma == INF and mb == INF:
        return math.nan
    if mb == INF:
        return 0.0
    if ma == INF:
        return INF
    return ma / mb


CASES = [
    # (name, a, b, claim_ratio, strict, floor, verdict, tested)
    ("too few seeds in a", [10, 20], [50, 60, 70], 0.5, False, 10, "inconclusive", False),
    ("too few seeds in b", [10, 20, 30], [50, 60], 1.0, True, 10, "inconclusive", False),
    ("no seed reaches", [INF] * 4, [INF] * 5, 1.0, True, 10, "inconclusive", False),
    ("both medians at the floor", [10, 10, 10, 50], [10, 10, 10, 90], 1.0, True, 10,
     "inconclusive", False),
    ("both medians +inf, B's seeds reach more", [INF] * 10, [10, 20, 30, 40] + [INF] * 6, 1.0,
     True, 10, "contradicted", True),
    ("both medians +inf, too little evidence", [INF] * 5, [30] + [INF] * 4, 1.0, True, 10,
     "inconclusive", True),
    ("supported", [10, 20, 20, 30, 20], [80, 90, INF, 70, 100], 0.5, False, 10, "supported",
     True),
    ("supported with r = 0 (only B's median +inf)", [20, 30, 40, 30, 20],
     [INF, INF, INF, 500, INF], 0.5, False, 10, "supported", True),
    ("contradicted", [80, 90, INF, 70, 100], [10, 20, 20, 30, 20], 1.0, True, 10,
     "contradicted", True),
    ("contradicted with r = +inf (only A's median +inf)", [INF, INF, INF, 500, INF],
     [20, 30, 40, 30, 20], 1.0, True, 10, "contradicted", True),
    ("not supported with r = +inf, not significant", [INF, INF, 40], [20, INF, 30], 1.0,
     True, 10, "not supported", True),
    ("not supported: r above the claim, no significant difference", [50, 60, 70],
     [60, 70, 80], 0.5, False, 10, "not supported", True),
    ("inconclusive: r meets the claim, p too large", [10, 100, 20], [30, 25, 200], 1.0, True,
     10, "inconclusive", True),
    ("r = claim ratio meets a non-strict claim", [10] * 6, [20] * 6, 0.5, False, 5,
     "supported", True),
    ("r = claim ratio misses a strict claim", [10] * 6, [10] * 6, 1.0, True, 5,
     "not supported", True),
    ("one median at the floor is no guard", [10, 10, 10, 10, 10], [60, 70, 80, 90, 100], 0.5,
     False, 10, "supported", True),
]


@pytest.mark.parametrize(("name", "a", "b", "claim_ratio", "strict", "floor", "verdict",
                          "tested"), CASES, ids=[c[0] for c in CASES])
def test_speed_rule_branch(name: str, a: list[float], b: list[float], claim_ratio: float,
                           strict: bool, floor: float, verdict: str, tested: bool) -> None:
    got = speed_verdict(a, b, claim_ratio=claim_ratio, strict=strict, floor=floor)
    assert got.verdict == verdict, name
    assert (got.n_a, got.n_b) == (len(a), len(b))
    assert got.reaching_a == sum(1 for v in a if v != INF)
    assert got.reaching_b == sum(1 for v in b if v != INF)
    assert got.median_a == pystats.median(a)
    assert got.median_b == pystats.median(b)
    r = expected_ratio(a, b)
    assert (math.isnan(got.ratio) and math.isnan(r)) or got.ratio == r
    if tested:
        assert got.p_value == pytest.approx(scipy_p(a, b, "less"), rel=1e-12)
        assert got.p_value_opposite == pytest.approx(scipy_p(a, b, "greater"), rel=1e-12)
    else:
        assert math.isnan(got.p_value)
        assert math.isnan(got.p_value_opposite)


def test_alpha_moves_the_verdict() -> None:
    a, b = [10, 20, 20, 30, 20], [80, 90, INF, 70, 100]
    p = scipy_p(a, b, "less")
    assert speed_verdict(a, b, claim_ratio=0.5, strict=False, floor=10,
                         alpha=p * 1.01).verdict == "supported"
    assert speed_verdict(a, b, claim_ratio=0.5, strict=False, floor=10,
                         alpha=p).verdict == "inconclusive"


def test_nan_episodes_are_an_error() -> None:
    with pytest.raises(ValueError, match=r"^a: NaN"):
        speed_verdict([1.0, math.nan, 3.0], [1, 2, 3], claim_ratio=1, strict=True, floor=1)
