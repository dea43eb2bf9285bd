"""Tests of `uavqirl.reporting.numbers.statistics.holm`: a hand example, the procedure brute-forced.

The brute force runs Holm's step-down procedure itself (reject the smallest p while
p_(k) <= alpha / (m - k + 1), stop at the first that fails) at every candidate level and takes,
for each hypothesis, the smallest level that rejects it (1 if none below 1 does): the
definition of an adjusted p-value.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from uavqirl.reporting.numbers.statistics import holm


def holm_rejects(p: list[float], alpha: float) -> set[int]:
    order = sorted(range(len(p)), key=lambda i: p[i])
    m, out = len(p), set()
    for k, i in enumerate(order):
        if (m - k) * p[i] <= alpha:  # p_(k) <= alpha / (m - k + 1), k from 1
            out.add(i)
        else:
            break
    return out


def brute_force_holm(p: list[float]) -> list[float]:
    m = len(p)
    levels = sorted({min(1.0, (m - k) * v) for v in p for k in range(m)} | {1.0})
    adjusted = []
    for i in range(m):
        adjusted.append(next((a for a in levels if i in holm_rejects(p, a)), 1.0))
    return adjusted


def test_hand_example() -> None:
    # sorted: 0.005 x 4 = 0.02, 0.01 x 3 = 0.03, 0.03 x 2 = 0.06, 0.04 x 1 = 0.04 -> 0.06
    got = holm([0.01, 0.04, 0.03, 0.005])
    assert got.tolist() == pytest.approx([0.03, 0.06, 0.06, 0.02], abs=1e-15)


def test_capped_at_one_and_nan_outside_the_family() -> None:
    got = holm([0.6, math.nan, 0.3])
    assert math.isnan(got[1])
    # family of 2: 0.3 x 2 = 0.6, then max(0.6, 0.6 x 1) = 0.6
    assert got[[0, 2]].tolist() == pytest.approx([0.6, 0.6])
    assert holm([0.9, 0.8]).tolist() == [1.0, 1.0]
    assert np.isnan(holm([math.nan, math.nan])).all()
    assert holm([]).size == 0


def test_matches_the_brute_force_procedure() -> None:
    rng = np.random.default_rng(7)
    for _ in range(200):
        m = int(rng.integers(1, 9))
        p = rng.choice([0.001, 0.01, 0.02, 0.04, 0.2, 0.5], size=m) if rng.random() < 0.3 \
            else rng.random(m) ** 3
        got = holm(p)
        assert got.tolist() == pytest.approx(brute_force_holm(p.tolist()), rel=1e-12)


@pytest.mark.slow
def test_matches_statsmodels() -> None:
    multitest = pytest.importorskip("statsmodels.stats.multitest")
    rng = np.random.default_rng(3)
    for _ in range(50):
        p = rng.random(int(rng.integers(1, 12))) ** 2
        ref = multitest.multipletests(p, method="holm")[1]
        assert holm(p).tolist() == pytest.approx(ref.tolist(), rel=1e-12)


def test_out_of_range_is_an_error() -> None:
    with pytest.raises(ValueError, match=r"^holm: p-values outside"):
        holm([0.5, 1.5])
