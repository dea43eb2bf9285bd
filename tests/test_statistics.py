"""Tests of uavqirl.reporting.numbers.statistics: against t tables, scipy, and the hand-written
tests.

The report computed its statistics by hand before they came from `scipy.stats`; those
functions are kept here (`reference_*`) as the reference, and the scipy-based ones must give
their numbers, to about 1e-12, on many random samples, ties, +inf values and tiny groups
included. Where the two differ at all (the last bits), scipy is the more accurate: the upper
tail's p-value is ``sf(z)`` there, ``1 - cdf(z)`` in the reference (which loses the digits of
a small p).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.typing import ArrayLike, NDArray
from scipy import stats
from scipy.special import stdtrit

from uavqirl.reporting.numbers import statistics as st

T975 = {1: 12.706204736174707, 2: 4.302652729749464, 3: 3.182446305284263,
        4: 2.7764451051977987, 5: 2.5705818366147395}
TOL = 1e-12


# ---------------------------------------------------------------------------------------------
# The hand-written statistics the report used before (the reference)
# ---------------------------------------------------------------------------------------------
def reference_t_interval(values: ArrayLike, confidence: float = 0.95) -> tuple[float, float]:
    x = np.asarray(values, dtype=np.float64)
    x = x[~np.isnan(x)]
    if x.size == 0:
        return math.nan, math.nan
    mean = float(x.mean())
    if x.size < 2:
        return mean, math.nan
    s = float(x.std(ddof=1))
    return mean, float(stdtrit(x.size - 1, 0.5 + confidence / 2)) * s / math.sqrt(x.size)


def reference_welch_interval(x: ArrayLike, y: ArrayLike, confidence: float = 0.95
                             ) -> tuple[float, float, float]:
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
    half = float(stdtrit(df, 0.5 + confidence / 2)) * se
    return d, d - half, d + half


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


def reference_mann_whitney_u(x: ArrayLike, y: ArrayLike, alternative: str = "less"
                             ) -> tuple[float, float, float]:
    a = np.asarray(x, dtype=np.float64)
    b = np.asarray(y, dtype=np.float64)
    pooled = np.concatenate([a, b])
    ranks = _midranks(pooled)
    n1, n2, n = a.size, b.size, pooled.size
    u = float(ranks[:n1].sum() - n1 * (n1 + 1) / 2)
    _, counts = np.unique(pooled, return_counts=True)
    ties = float(((counts.astype(np.float64) ** 3) - counts).sum())
    var = n1 * n2 / 12.0 * ((n + 1) - ties / (n * (n - 1)))
    mu = n1 * n2 / 2.0
    if var <= 0.0:
        return u, 0.0, 1.0
    sd = math.sqrt(var)
    if alternative == "less":
        z = (u - mu + 0.5) / sd
        p = _normal_cdf(z)
    elif alternative == "greater":
        z = (u - mu - 0.5) / sd
        p = 1.0 - _normal_cdf(z)
    else:
        z = max((abs(u - mu) - 0.5) / sd, 0.0)
        p = min(1.0, 2.0 * (1.0 - _normal_cdf(z)))
    return u, z, p


def samples(seed: int, count: int) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
    """Pairs of samples: tiny groups (1 or 2 values), heavy ties, +inf ('never'), continuous."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(count):
        n1, n2 = (int(n) for n in rng.integers(1, 3 if i % 5 == 0 else 14, size=2))
        kind = i % 4
        if kind == 0:  # few distinct values: many ties
            x = rng.integers(0, 3, size=n1).astype(float)
            y = rng.integers(0, 4, size=n2).astype(float)
        elif kind == 1:  # episodes to threshold, +inf for a seed that never reaches it
            x = rng.choice([20.0, 30.0, 40.0, 50.0, math.inf], size=n1)
            y = rng.choice([40.0, 60.0, 80.0, math.inf], size=n2)
        elif kind == 2:  # continuous, shifted
            x = rng.normal(0.0, 1.0, size=n1)
            y = rng.normal(0.8, 1.0, size=n2)
        else:  # far apart: p in the tails
            x = rng.normal(0.0, 0.1, size=n1)
            y = rng.normal(3.0, 0.1, size=n2) * (1 if i % 8 == 3 else -1)
        out.append((x, y))
    return out


# ---------------------------------------------------------------------------------------------
# The scipy-based statistics against the reference
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("alternative", ["less", "greater", "two-sided"])
def test_mann_whitney_gives_the_hand_written_numbers(alternative: str) -> None:
    for x, y in samples(7, 600):
        ours = st.mann_whitney_u(x, y, alternative)
        u, z, p = reference_mann_whitney_u(x, y, alternative)
        assert ours.u == u
        assert ours.z == pytest.approx(z, rel=TOL, abs=TOL)
        assert ours.p == pytest.approx(p, rel=TOL, abs=TOL)  # see the module's docstring
    assert st.mann_whitney_u([1, 1, 1], [1, 1], alternative) == st.MannWhitney(3.0, 0.0, 1.0)
    assert st.mann_whitney_u([2.0], [1.0], alternative).u == 1.0


def test_mann_whitney_small_p_is_scipys_upper_tail() -> None:
    # n = 12 + 12 far apart: p ~ 1e-5 where 1 - cdf(z) keeps about 11 significant digits
    x, y = np.arange(12.0) + 100, np.arange(12.0)
    ours = st.mann_whitney_u(x, y, "greater")
    z = (144.0 - 72.0 - 0.5) / math.sqrt(144 * 25 / 12)
    assert ours.z == pytest.approx(z, rel=TOL)
    assert ours.p == pytest.approx(float(stats.norm.sf(z)), rel=1e-14)


def test_intervals_give_the_hand_written_numbers() -> None:
    for x, y in samples(8, 600):
        for confidence in (0.9, 0.95, 0.99):
            mean, half = st.t_interval(x[np.isfinite(x)], confidence)
            ref_mean, ref_half = reference_t_interval(x[np.isfinite(x)], confidence)
            assert mean == pytest.approx(ref_mean, rel=TOL, abs=TOL, nan_ok=True)
            assert half == pytest.approx(ref_half, rel=TOL, abs=TOL, nan_ok=True)
            a, b = x[np.isfinite(x)], y[np.isfinite(y)]
            if a.size and a.size % 3 == 0:
                a = np.full(a.size, 0.97)  # every seed the same quality: zero variance
            ours = st.welch_interval(a, b, confidence)
            ref = reference_welch_interval(a, b, confidence)
            assert ours == pytest.approx(ref, rel=TOL, abs=TOL, nan_ok=True)


def test_t_quantile_is_scipys_and_the_tables() -> None:
    for df, q in T975.items():
        # the table's df = 5 entry is off in its tenth digit (t = 2.5705818356363...)
        assert st.t_quantile(0.975, df) == pytest.approx(q, rel=1e-9)
    dfs = np.array([1.0, 2.5, 7.0, 40.0])
    assert np.array_equal(st.t_quantile(0.975, dfs), stdtrit(dfs, 0.975))


# ---------------------------------------------------------------------------------------------
# Statistics against independent references (scipy, t tables)
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("alternative", ["less", "greater", "two-sided"])
def test_mann_whitney_matches_scipy(alternative: str) -> None:
    rng = np.random.default_rng(11)
    for _ in range(20):
        x = rng.integers(0, 6, size=rng.integers(3, 9)).astype(float)
        y = rng.integers(1, 8, size=rng.integers(3, 9)).astype(float)
        x[rng.random(x.size) < 0.2] = np.inf  # never reached
        ours = st.mann_whitney_u(x, y, alternative)
        ref = stats.mannwhitneyu(x, y, alternative=alternative, method="asymptotic",
                                 use_continuity=True)
        assert ours.u == pytest.approx(ref.statistic)
        assert ours.p == pytest.approx(ref.pvalue, rel=1e-9, abs=1e-12)
    assert st.mann_whitney_u([1, 1, 1], [1, 1]).p == 1.0
    with pytest.raises(ValueError, match="NaN"):
        st.mann_whitney_u([1.0, math.nan], [2.0])


def test_intervals_match_tables_and_scipy() -> None:
    x = np.array([0.91, 0.95, 0.88, 0.97, 0.93])
    mean, half = st.t_interval(x)
    assert mean == pytest.approx(x.mean())
    assert half == pytest.approx(T975[4] * x.std(ddof=1) / math.sqrt(5))
    assert math.isnan(st.t_interval([1.0])[1])
    y = np.array([0.80, 0.99, 0.85, 0.95])
    d, lo, hi = st.welch_interval(x, y)
    ci = stats.ttest_ind(x, y, equal_var=False).confidence_interval(0.95)
    assert (d, lo, hi) == pytest.approx((x.mean() - y.mean(), ci.low, ci.high))
    assert st.welch_interval([1, 1, 1], [0.5, 0.5]) == (0.5, 0.5, 0.5)

