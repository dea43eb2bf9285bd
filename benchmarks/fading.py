"""Speed (and, with ``--accuracy``, accuracy) of the fading expectations
(uavqirl.model.world.fading).

The workload is the rate field of a 100 x 100 grid with 100 users: 10^6 mean SNRs, drawn once
(fixed seed) log-uniform over 1e-3 .. 1e6 (a realistic field's spread), evaluated by
`expected_log2_1p` under each fading model. Each figure is the best of ``--repeats`` (seconds,
one core: the work is NumPy elementwise, no threads). ``--accuracy`` also prints the largest
relative error against adaptive quadrature (``scipy.integrate.quad`` of the written-out
densities, relative tolerance 1e-12) over a log grid of mean SNRs 1e-12 .. 1e12 and K 0 .. 30 dB.

    .venv/bin/python benchmarks/fading.py [--repeats 5] [--accuracy] [--points 97]
"""

from __future__ import annotations

import argparse
import itertools
import math
import platform
import time
import warnings

import numpy as np
import scipy
from scipy import integrate, special

from uavqirl.model.world.fading import expected_log2_1p

CASES: list[tuple[str, float | None]] = [("none", None), ("rayleigh", None), ("rician", 0.0),
                                         ("rician", 10.0), ("rician", 30.0)]


def density(k: float | None) -> tuple[object, float]:
    """The density of g (exponential, or Rice with K linear) and its standard deviation."""
    if k is None:
        return (lambda g: math.exp(-g)), 1.0

    def rice(g: float) -> float:
        z = 2.0 * math.sqrt(k * (k + 1.0) * g)
        return float((k + 1.0) * special.i0e(z) * math.exp(z - k - (k + 1.0) * g))
    return rice, math.sqrt(2 * k + 1) / (k + 1)


def quad_log2(snr: float, k: float | None) -> float:
    """E[log2(1 + snr g)] by adaptive quadrature, split where the integrand bends."""
    pdf, spread = density(k)
    assert callable(pdf)
    edges = sorted({0.0, 1e-9, 1e-6, 1e-3, 0.1, max(1 - 8 * spread, 0.2), 1 - spread, 1.0,
                    1 + spread, 1 + 8 * spread, 4.0, 16.0, 64.0, math.inf})
    total = 0.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", integrate.IntegrationWarning)
        for lo, hi in itertools.pairwise(e for e in edges if e >= 0.0):
            total += integrate.quad(lambda g: math.log1p(snr * g) * pdf(g), lo, hi,
                                    epsabs=0.0, epsrel=1e-12, limit=400)[0]
    return total / math.log(2.0)


def accuracy(points: int) -> None:
    snrs = np.logspace(-12.0, 12.0, points)
    print(f"  accuracy against quad, {points} mean SNRs 1e-12 .. 1e12 (log grid)")
    print(f"  {'fading':<10} {'K dB':>6} {'max rel. error':>15} {'at SNR':>10}")
    for fading, k_db in [("rayleigh", None)] + [("rician", float(d)) for d in range(0, 31, 5)]:
        k = None if k_db is None else 10.0 ** (k_db / 10.0)
        got = expected_log2_1p(snrs, fading, k_db)
        want = np.array([quad_log2(float(a), k) for a in snrs])
        err = np.abs(got - want) / want
        worst = int(np.argmax(err))
        label = "-" if k_db is None else f"{k_db:g}"
        print(f"  {fading:<10} {label:>6} {err[worst]:>15.2e} {snrs[worst]:>10.2e}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="repeats per figure (best of)")
    parser.add_argument("--accuracy", action="store_true", help="also measure the accuracy")
    parser.add_argument("--points", type=int, default=97, help="SNRs of the accuracy grid")
    args = parser.parse_args()

    rng = np.random.default_rng(np.random.SeedSequence(11))
    snr = 10.0 ** rng.uniform(-3.0, 6.0, size=(100, 100, 100))
    print("uavqirl fading benchmark: expected_log2_1p on 100 x 100 cells x 100 users "
          f"({snr.size:.0e} mean SNRs)")
    print(f"  numpy {np.__version__}, scipy {scipy.__version__}, python "
          f"{platform.python_version()}, best of {args.repeats} repeats, seconds")
    print(f"  {'fading':<10} {'K dB':>6} {'seconds':>9} {'ns per SNR':>11}")
    for fading, k_db in CASES:
        expected_log2_1p(snr[:1], fading, k_db)   # warm (the lattice of K is cached)
        best = math.inf
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            expected_log2_1p(snr, fading, k_db)
            best = min(best, time.perf_counter() - t0)
        label = "-" if k_db is None else f"{k_db:g}"
        print(f"  {fading:<10} {label:>6} {best:>9.3f} {best / snr.size * 1e9:>11.1f}")
    if args.accuracy:
        print()
        accuracy(args.points)


if __name__ == "__main__":
    main()
