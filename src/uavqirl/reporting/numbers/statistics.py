"""The statistics of the report, from `scipy.stats`.

- `t_quantile`: the quantile of Student's t distribution (``scipy.stats.t.ppf``).
- `t_interval`: mean +- t_{(1+c)/2, n-1} s / sqrt(n), s the sample standard deviation (ddof 1).
- `welch_interval`: the Welch t-interval of a difference of means (Welch-Satterthwaite df;
  ``scipy.stats.ttest_ind`` with ``equal_var=False``).
- `mann_whitney_u`: the Mann-Whitney U test, normal approximation with tie correction and a
  continuity correction of 1/2 (``scipy.stats.mannwhitneyu``, ``method="asymptotic"``).
- `holm`: Holm's step-down adjusted p-values of a family of tests.

``scipy.stats`` is imported by the functions that use it: its import takes about a second,
which a figure or a command that computes no statistic does not pay.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["MannWhitney", "holm", "mann_whitney_u", "t_interval", "t_quantile",
           "welch_interval"]

ALTERNATIVES = ("less", "greater", "two-sided")
"""The alternatives `mann_whitney_u` tests."""


def t_quantile(probability: float, df: int | float | NDArray[Any]) -> Any:
    """The quantile of Student's t distribution with ``df`` degrees of freedom.

    ``df`` may be an array; ``scipy.stats.t.ppf``.
    """
    from scipy import stats

    return stats.t.ppf(probability, df)


def _known(values: ArrayLike) -> NDArray[np.float64]:
    x = np.asarray(values, dtype=np.float64)
    return x[~np.isnan(x)]


def t_interval(values: ArrayLike, confidence: float = 0.95) -> tuple[float, float]:
    """(mean, half-width) of the t-interval mean +- t_{(1+c)/2, n-1} s / sqrt(n).

    The half-width is NaN for fewer than 2 values; NaN values are dropped.
    """
    x = _known(values)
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
    difference. NaN bounds when a sample has fewer than 2 values; NaN values are dropped.
    """
    from scipy import stats

    a, b = _known(x), _known(y)
    if a.size == 0 or b.size == 0:
        return math.nan, math.nan, math.nan
    d = float(a.mean() - b.mean())
    if a.size < 2 or b.size < 2:
        return d, math.nan, math.nan
    if float(a.var(ddof=1)) / a.size + float(b.var(ddof=1)) / b.size == 0.0:
        return d, d, d
    with warnings.catch_warnings():
        # A sample of equal values (every seed at quality 1) is data, not a numerical accident:
        # its variance is 0 and the interval is still defined by the other sample's.
        warnings.filterwarnings("ignore", "Precision loss occurred", RuntimeWarning)
        ci = stats.ttest_ind(a, b, equal_var=False).confidence_interval(confidence)
    return d, float(ci.low), float(ci.high)


@dataclass(frozen=True)
class MannWhitney:
    """A Mann-Whitney U test: U of the first sample, z (continuity-corrected) and p."""

    u: float
    z: float
    p: float


def mann_whitney_u(x: ArrayLike, y: ArrayLike, alternative: str = "less") -> MannWhitney:
    """The Mann-Whitney U test of samples ``x`` and ``y`` (values may be +inf: 'never').

    U = R_x - n_x (n_x + 1) / 2 with R_x the sum of x's midranks in the pooled sample. Under
    the null, U has mean n_x n_y / 2 and variance n_x n_y (n + 1) / 12 times the tie correction
    1 - sum(t^3 - t) / (n^3 - n) over the tie groups t. ``alternative``: ``"less"`` (x tends to
    be smaller), ``"greater"`` or ``"two-sided"``; a continuity correction of 1/2 is applied
    (z is signed as the alternative's: ``"less"`` is decided by small z, the others by large).
    p = 1 where every value is tied (no evidence either way).
    """
    from scipy import stats

    a = np.asarray(x, dtype=np.float64)
    b = np.asarray(y, dtype=np.float64)
    if np.isnan(a).any() or np.isnan(b).any():
        raise ValueError("mann_whitney_u: NaN values (drop unknown values first)")
    if a.size == 0 or b.size == 0:
        raise ValueError("mann_whitney_u: both samples need at least one value")
    if alternative not in ALTERNATIVES:
        raise ValueError(f"alternative = {alternative!r}: 'less', 'greater' or 'two-sided'")
    n1, n2 = a.size, b.size
    n = n1 + n2
    # z is not part of scipy's result; its variance is the one scipy's p-value uses.
    var = n1 * n2 * (n + 1) / 12.0 * float(stats.tiecorrect(stats.rankdata(np.concatenate([a, b]))))
    test = stats.mannwhitneyu(a, b, alternative=alternative, method="asymptotic",
                              use_continuity=True)
    u = float(test.statistic)  # U of the first sample, whatever the alternative
    if var <= 0.0:
        return MannWhitney(u, 0.0, 1.0)
    sd, mu = math.sqrt(var), n1 * n2 / 2.0
    if alternative == "less":
        z = (u - mu + 0.5) / sd
    elif alternative == "greater":
        z = (u - mu - 0.5) / sd
    else:
        z = max((abs(u - mu) - 0.5) / sd, 0.0)
    return MannWhitney(u, z, float(test.pvalue))


def holm(p_values: ArrayLike) -> NDArray[np.float64]:
    """Holm's step-down adjusted p-values of one family of tests, in the input's order.

    With the m known p-values sorted p_(1) <= ... <= p_(m), the adjusted p_(i) is
    min(1, max_{j <= i} (m - j + 1) p_(j)); rejecting where the adjusted p < alpha is Holm's
    procedure at family-wise level alpha. NaN entries (no test) are not in the family and stay
    NaN; ties keep their input order (their adjusted values are equal anyway).
    """
    p = np.asarray(p_values, dtype=np.float64).ravel()
    out = np.full(p.shape, np.nan)
    known = np.flatnonzero(~np.isnan(p))
    if known.size == 0:
        return out
    if ((p[known] < 0) | (p[known] > 1)).any():
        raise ValueError(f"holm: p-values outside [0, 1]: {p[known].tolist()}")
    order = known[np.argsort(p[known], kind="stable")]
    m = order.size
    scaled = (m - np.arange(m)) * p[order]
    out[order] = np.minimum(np.maximum.accumulate(scaled), 1.0)
    return out
