"""Fading: expected rates against adaptive quadrature of the densities, the Rayleigh closed form,
Monte Carlo, their limits, and the checks of ``channel.fading`` / ``channel.rician_k_db``."""

from __future__ import annotations

import itertools
import math
import warnings

import numpy as np
import pytest
from scipy import integrate, special, stats

from uavqirl.model.world.fading import (
    FADING_MODELS,
    expected_log2_1p,
    rayleigh_ln,
    sample_gain,
    validate_fading,
)

SNRS = np.logspace(-12.0, 12.0, 25)
K_DBS = [0.0, 3.0, 10.0, 20.0, 30.0]
TOLERANCE = 1e-7


def rice_pdf(g: float, k: float) -> float:
    """Density of g = |h|^2, h = sqrt(K/(K+1)) + sqrt(1/(K+1)) CN(0, 1), written out (Rice)."""
    c = k + 1.0
    z = 2.0 * math.sqrt(k * c * g)
    return float(c * special.i0e(z) * math.exp(z - k - c * g))  # i0e(z) e^z = I0(z)


def quad_expectation(snr: float, pdf: object, centre: float = 1.0, spread: float = 1.0) -> float:
    """E[log2(1 + snr g)] by adaptive quadrature of log2(1 + snr g) pdf(g), split where it bends."""
    assert callable(pdf)
    edges = sorted({0.0, 1e-9, 1e-6, 1e-3, 0.1, max(centre - 8 * spread, 0.2),
                    centre - spread, centre, centre + spread, centre + 8 * spread,
                    4.0, 16.0, 64.0, math.inf})
    edges = [e for e in edges if e >= 0.0]
    total = 0.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", integrate.IntegrationWarning)
        for lo, hi in itertools.pairwise(edges):
            part, _ = integrate.quad(lambda g: math.log1p(snr * g) * pdf(g), lo, hi,
                                     epsabs=0.0, epsrel=1e-12, limit=400)
            total += part
    return total / math.log(2.0)


def test_the_written_out_rice_density_is_scipys_noncentral_chi_square() -> None:
    # 2 (K+1) g ~ noncentral chi-square, 2 degrees of freedom, noncentrality 2K.
    for k in (1.0, 10.0, 1000.0):
        spread = math.sqrt(2 * k + 1) / (k + 1)
        for g in (max(1 - 3 * spread, 0.01), 1 - spread, 1.0, 1 + spread, 1 + 4 * spread):
            expected = 2 * (k + 1) * stats.ncx2.pdf(2 * (k + 1) * g, 2, 2 * k)
            assert rice_pdf(g, k) == pytest.approx(expected, rel=1e-9)


@pytest.mark.parametrize("k_db", K_DBS)
def test_rician_matches_quadrature_of_the_density(k_db: float) -> None:
    k = 10.0 ** (k_db / 10.0)
    got = expected_log2_1p(SNRS, "rician", k_db)
    spread = math.sqrt(2 * k + 1) / (k + 1)   # standard deviation of g
    for snr, value in zip(SNRS, got, strict=True):
        want = quad_expectation(float(snr), lambda g: rice_pdf(g, k), spread=spread)
        assert abs(value - want) <= TOLERANCE * want, (k_db, snr, value, want)


def test_rayleigh_closed_form_matches_quadrature_of_the_density() -> None:
    got = expected_log2_1p(SNRS, "rayleigh")
    for snr, value in zip(SNRS, got, strict=True):
        want = quad_expectation(float(snr), lambda g: math.exp(-g))
        assert abs(value - want) <= TOLERANCE * want, (snr, value, want)


def test_rayleigh_closed_form_is_e_to_the_inverse_times_e1() -> None:
    # Where neither factor overflows, the plain product; the series branch must agree with it.
    a = np.logspace(-1.5, 12.0, 60)
    want = np.exp(1.0 / a) * special.exp1(1.0 / a) / math.log(2.0)
    np.testing.assert_allclose(expected_log2_1p(a, "rayleigh"), want, rtol=1e-13)
    a = np.array([0.01, 0.015, 0.0199, 0.0201])   # beside the switch to the asymptotic series
    np.testing.assert_allclose(rayleigh_ln(a), np.exp(1.0 / a) * special.exp1(1.0 / a),
                               rtol=1e-12)


def test_rician_quadrature_at_vanishing_k_is_the_rayleigh_closed_form() -> None:
    # K = 1e-10: the Rician law is Rayleigh's to O(K); the quadrature meets the closed form.
    a = np.logspace(-12.0, 15.0, 271)
    np.testing.assert_allclose(expected_log2_1p(a, "rician", -100.0),
                               expected_log2_1p(a, "rayleigh"), rtol=TOLERANCE)


@pytest.mark.parametrize(("fading", "k_db"), [("rayleigh", None), ("rician", 0.0),
                                              ("rician", 10.0), ("rician", 30.0)])
def test_monte_carlo(fading: str, k_db: float | None) -> None:
    rng = np.random.default_rng(np.random.SeedSequence(20261218))
    n = 400_000
    if fading == "rayleigh":
        g = rng.exponential(1.0, n)
    else:   # an independent construction: complex Gaussian around the LoS component
        k = 10.0 ** (k_db / 10.0)  # type: ignore[operator]
        h = math.sqrt(k / (k + 1)) + math.sqrt(1 / (k + 1)) * (
            rng.normal(0.0, math.sqrt(0.5), n) + 1j * rng.normal(0.0, math.sqrt(0.5), n))
        g = np.abs(h) ** 2
    for snr in (1e-6, 0.1, 1.0, 10.0, 1e3, 1e8):
        samples = np.log2(1.0 + snr * g) if snr > 1e-3 else np.log1p(snr * g) / math.log(2.0)
        mean, error = samples.mean(), samples.std() / math.sqrt(n)
        value = float(expected_log2_1p(snr, fading, k_db))
        assert abs(value - mean) <= 5 * error, (snr, value, mean, error)


@pytest.mark.parametrize(("fading", "k_db"), [("rayleigh", None), ("rician", 0.0),
                                              ("rician", 30.0)])
def test_limits_and_jensen(fading: str, k_db: float | None) -> None:
    tiny = np.array([1e-12, 1e-10, 1e-9])
    # ln(1 + a g) = a g - (a g)^2 / 2 + ...: E = a - a^2 E[g^2] / 2, E[g^2] <= 2.
    np.testing.assert_allclose(expected_log2_1p(tiny, fading, k_db), tiny / math.log(2.0),
                               rtol=1e-8)
    a = np.logspace(-12.0, 12.0, 97)
    got = expected_log2_1p(a, fading, k_db)
    assert np.all(np.diff(got) > 0)                  # more SNR, more rate
    # Jensen (log is strictly concave), where the gap, about a Var(g) / 2 relative, exceeds
    # the quadrature's error.
    assert np.all((got < np.log1p(a) / math.log(2.0))[a >= 1e-4])
    # Huge SNR: E[log2(a g)] = log2 a + E[ln g] / ln 2, E[ln g] = -gamma (Rayleigh) or
    # ln(K/(K+1)) + E1(K) (Rician).
    k = 0.0 if k_db is None else 10.0 ** (k_db / 10.0)
    e_ln_g = -np.euler_gamma if k_db is None else math.log(k / (k + 1)) + special.exp1(k)
    huge = np.array([1e13, 1e16])
    np.testing.assert_allclose(expected_log2_1p(huge, fading, k_db),
                               (np.log(huge) + e_ln_g) / math.log(2.0), rtol=1e-11)


def test_more_line_of_sight_means_more_rate() -> None:
    a = np.logspace(-2.0, 8.0, 21)
    rates = [expected_log2_1p(a, "rician", k_db) for k_db in (-20.0, 0.0, 10.0, 20.0, 30.0)]
    for lower, higher in itertools.pairwise(rates):
        assert np.all(higher > lower)
    assert np.all(expected_log2_1p(a, "rayleigh") < rates[0])


def test_none_is_log1p_and_shapes_are_kept() -> None:
    a = np.array([[0.0, 1e-300, 1e-12], [1.0, 7.5, 1e12]])
    np.testing.assert_array_equal(expected_log2_1p(a, "none"), np.log1p(a) / math.log(2.0))
    for fading, k_db in (("rayleigh", None), ("rician", 6.0)):
        got = expected_log2_1p(a, fading, k_db)
        assert got.shape == a.shape
        assert got.dtype == np.float64
        assert got[0, 0] == 0.0
        assert expected_log2_1p(2.0, fading, k_db).shape == ()
        assert expected_log2_1p(np.empty((0, 3)), fading, k_db).shape == (0, 3)


def test_each_entry_is_computed_on_its_own() -> None:
    # The same bits for a mean SNR alone and inside any array (no shared, data-dependent grid).
    a = np.concatenate([np.logspace(-30, 25, 40), [0.0, 3.3]])
    whole = expected_log2_1p(a, "rician", 7.0)
    alone = np.array([float(expected_log2_1p(x, "rician", 7.0)) for x in a])
    np.testing.assert_array_equal(whole, alone)
    big = np.tile(a, 500)   # several blocks
    np.testing.assert_array_equal(expected_log2_1p(big, "rician", 7.0), np.tile(whole, 500))


@pytest.mark.parametrize(("fading", "k_db", "match"), [
    ("rice", None, r"^channel\.fading = 'rice': unknown"),
    ("", None, r"^channel\.fading = '': unknown"),
    ("rician", None, r"^channel\.rician_k_db: required with channel\.fading = \"rician\"$"),
    ("rayleigh", 3.0, r"^channel\.rician_k_db = 3\.0: given with channel\.fading = 'rayleigh'"),
    ("none", 0.0, r"^channel\.rician_k_db = 0\.0: given with channel\.fading = 'none'"),
    ("rician", math.inf, r"^channel\.rician_k_db = inf: must be a finite number"),
    ("rician", math.nan, r"^channel\.rician_k_db = nan: must be a finite number"),
    ("rician", True, r"^channel\.rician_k_db = True: must be a finite number"),
    ("rician", "10", r"^channel\.rician_k_db = '10': must be a finite number"),
    ("rician", 4000.0, r"^channel\.rician_k_db = 4000\.0: the K factor"),
])
def test_bad_models_and_k_factors_name_the_key_and_value(fading: str, k_db: object,
                                                        match: str) -> None:
    with pytest.raises(ValueError, match=match) as info:
        expected_log2_1p([1.0], fading, k_db)  # type: ignore[arg-type]
    assert "\n" not in str(info.value)
    with pytest.raises(ValueError, match=match):
        validate_fading(fading, k_db)  # type: ignore[arg-type]


@pytest.mark.parametrize("bad", [-1.0, math.nan, math.inf])
def test_bad_mean_snr(bad: float) -> None:
    with pytest.raises(ValueError, match=r"^mean SNR = .*must be finite and >= 0$"):
        expected_log2_1p([1.0, bad], "rayleigh")


def test_validate_returns_k_linear() -> None:
    assert FADING_MODELS == ("none", "rayleigh", "rician")
    assert validate_fading("none") is None
    assert validate_fading("rayleigh") is None
    assert validate_fading("rician", 10.0) == pytest.approx(10.0, rel=1e-15)
    assert validate_fading("rician", 0) == 1.0
    assert validate_fading("rician", -3.0) == pytest.approx(10 ** -0.3, rel=1e-15)


def test_sample_gain_draw_order_and_moments() -> None:
    seed = np.random.SeedSequence(7)
    g = sample_gain(np.random.default_rng(seed), "rician", 10.0, (1000, 3))
    z = np.random.default_rng(seed).standard_normal((1000, 3, 2))
    k = 10.0
    want = (math.sqrt(k / (k + 1)) + math.sqrt(0.5 / (k + 1)) * z[..., 0]) ** 2 \
        + (math.sqrt(0.5 / (k + 1)) * z[..., 1]) ** 2
    np.testing.assert_allclose(g, want, rtol=1e-15)
    g = sample_gain(np.random.default_rng(seed), "rayleigh", size=5)
    np.testing.assert_array_equal(g, np.random.default_rng(seed).standard_exponential(5))
    rng = np.random.default_rng(seed)
    assert sample_gain(rng, "none", size=(2, 2)).tolist() == [[1.0, 1.0], [1.0, 1.0]]
    assert rng.bit_generator.state == np.random.default_rng(seed).bit_generator.state
    assert sample_gain(rng, "rayleigh").shape == ()
    n = 400_000
    for fading, k_db, variance in (("rayleigh", None, 1.0), ("rician", 0.0, 3 / 4),
                                   ("rician", 20.0, 201 / 101 ** 2)):
        draws = sample_gain(np.random.default_rng(1), fading, k_db, n)
        assert abs(draws.mean() - 1.0) <= 5 * math.sqrt(variance / n)
        assert draws.var() == pytest.approx(variance, rel=0.02)
