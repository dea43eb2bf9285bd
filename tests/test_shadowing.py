"""The shadowing fields: statistics against the dense exp(-dist/d) matrix, the documented draw,
the embedding's exactness and size, and the one-line errors."""

from __future__ import annotations

import math
import tracemalloc

import numpy as np
import pytest

from uavqirl.model.world.shadowing import (
    EIGENVALUE_ROUNDOFF,
    ShadowingError,
    embedding_eigenvalues,
    shadowing_fields,
)

CELLS = (6, 5)
CELL_M = (20.0, 30.0)  # non-square cells


def _centres(cells: tuple[int, int], cell_m: tuple[float, float]) -> list[tuple[float, float]]:
    """Cell centres in [ix, iy] order (flat index ix * N2 + iy), plain loops."""
    return [((ix + 0.5) * cell_m[0], (iy + 0.5) * cell_m[1])
            for ix in range(cells[0]) for iy in range(cells[1])]


def _dense(cells: tuple[int, int], cell_m: tuple[float, float], d: float) -> np.ndarray:
    """The target correlation matrix exp(-Euclidean distance / d), written out cell by cell."""
    pts = _centres(cells, cell_m)
    return np.array([[math.exp(-math.hypot(a[0] - b[0], a[1] - b[1]) / d) for b in pts]
                     for a in pts])


def _separable(cells: tuple[int, int], cell_m: tuple[float, float], d: float) -> np.ndarray:
    """A per-axis (separable) model: exp(-|dx|/d) exp(-|dy|/d), a different model."""
    pts = _centres(cells, cell_m)
    return np.array([[math.exp(-abs(a[0] - b[0]) / d) * math.exp(-abs(a[1] - b[1]) / d)
                      for b in pts] for a in pts])


def _lag_errors(samples: np.ndarray, sigma: float, target: np.ndarray,
                cells: tuple[int, int]) -> dict[tuple[int, int], float]:
    """Largest |sample covariance - sigma^2 target| per lag (dx, dy) in cells, over all pairs."""
    flat = samples.reshape(samples.shape[0], -1)
    cov = flat.T @ flat / flat.shape[0]  # zero mean is known
    n2 = cells[1]
    out: dict[tuple[int, int], float] = {}
    for a in range(flat.shape[1]):
        for b in range(flat.shape[1]):
            lag = (abs(a // n2 - b // n2), abs(a % n2 - b % n2))
            err = abs(cov[a, b] - sigma**2 * target[a, b])
            out[lag] = max(out.get(lag, 0.0), err)
    return out


N_SAMPLES = 20000
SIGMA = 6.0
# 5 standard errors of a covariance estimate, sigma^2 sqrt((1 + rho^2) / n) <= sigma^2 sqrt(2 / n)
TOLERANCE = 5 * SIGMA**2 * math.sqrt(2 / N_SAMPLES)


@pytest.mark.parametrize("d", [40.0, 150.0])
def test_mean_std_and_covariance_match_the_dense_matrix(d: float) -> None:
    fields = shadowing_fields(CELLS, CELL_M, SIGMA, d, seed=7, users=N_SAMPLES)
    assert fields.shape == (N_SAMPLES, *CELLS)
    assert np.all(np.abs(fields.mean(axis=0)) < 5 * SIGMA / math.sqrt(N_SAMPLES))
    assert np.all(np.abs(fields.std(axis=0) / SIGMA - 1) < 5 / math.sqrt(2 * N_SAMPLES))
    errors = _lag_errors(fields, SIGMA, _dense(CELLS, CELL_M, d), CELLS)
    assert (1, 1) in errors
    assert (2, 3) in errors
    assert max(errors.values()) < TOLERANCE, errors


def test_the_covariance_check_fails_for_a_separable_field() -> None:
    """A per-axis field passes along the axes and fails on the diagonal lag: the check sees it."""
    d = 40.0
    sep = _separable(CELLS, CELL_M, d)
    rng = np.random.default_rng(1)
    chol = np.linalg.cholesky(sep)
    samples = SIGMA * (rng.standard_normal((N_SAMPLES, sep.shape[0])) @ chol.T)
    errors = _lag_errors(samples, SIGMA, _dense(CELLS, CELL_M, d), CELLS)
    assert errors[(1, 0)] < TOLERANCE
    assert errors[(0, 1)] < TOLERANCE
    assert errors[(1, 1)] > 2 * TOLERANCE


def test_the_embedding_is_exact_on_the_grid() -> None:
    """The embedded covariance (inverse DFT of the eigenvalues) is exp(-dist/d) at every lag."""
    for cells, cell_m, d in [(CELLS, CELL_M, 40.0), (CELLS, CELL_M, 150.0),
                             ((10, 10), (20.0, 20.0), 300.0), ((1, 7), (20.0, 5.0), 80.0)]:
        lam = embedding_eigenvalues(cells, cell_m, d)
        assert lam.min() >= -EIGENVALUE_ROUNDOFF * lam.max()
        row = np.fft.ifft2(lam).real
        for hx in range(cells[0]):
            for hy in range(cells[1]):
                want = math.exp(-math.hypot(hx * cell_m[0], hy * cell_m[1]) / d)
                assert row[hx, hy] == pytest.approx(want, abs=1e-12)


def test_an_embedding_that_is_not_positive_semi_definite_is_enlarged() -> None:
    d = 150.0
    # The smallest embedding (2 (N - 1) per axis), built here: negative eigenvalues.
    m1, m2 = 2 * (CELLS[0] - 1), 2 * (CELLS[1] - 1)
    hx = np.array([min(i, m1 - i) for i in range(m1)]) * CELL_M[0]
    hy = np.array([min(j, m2 - j) for j in range(m2)]) * CELL_M[1]
    lam_min = np.fft.fft2(np.exp(-np.hypot(hx[:, None], hy[None, :]) / d)).real
    assert lam_min.min() < -1e-3 * lam_min.max()
    lam = embedding_eigenvalues(CELLS, CELL_M, d)
    assert lam.shape[0] > m1
    assert lam.shape[1] > m2
    assert lam.min() >= -EIGENVALUE_ROUNDOFF * lam.max()


def test_a_correlation_too_long_for_any_embedding_is_refused() -> None:
    with pytest.raises(ShadowingError, match=r"^channel\.shadowing_correlation_m = 1000000\.0: "
                                             r"too long") as err:
        shadowing_fields((100, 100), (20.0, 20.0), 8.0, 1e6, 0, 1)
    assert "\n" not in str(err.value)


def test_correlation_zero_is_independent_and_the_documented_draw() -> None:
    fields = shadowing_fields(CELLS, CELL_M, SIGMA, 0.0, seed=3, users=N_SAMPLES)
    errors = _lag_errors(fields, SIGMA, np.eye(CELLS[0] * CELLS[1]), CELLS)
    assert max(errors.values()) < TOLERANCE
    rng = np.random.default_rng(np.random.SeedSequence(3))
    assert np.array_equal(fields, SIGMA * rng.standard_normal((N_SAMPLES, *CELLS)))


def test_the_documented_draw_users_in_pairs() -> None:
    """Re-derive the fields from the documented rule, pair by pair, with numpy's own FFT."""
    cells, cell_m, sigma, d, seed, users = (7, 4), (10.0, 25.0), 4.0, 60.0, 11, 5
    fields = shadowing_fields(cells, cell_m, sigma, d, seed, users)
    lam = embedding_eigenvalues(cells, cell_m, d)
    m1, m2 = lam.shape
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    want = []
    for _ in range(3):
        a = rng.standard_normal((2, m1, m2))
        y = np.fft.fft2(np.sqrt(np.maximum(lam, 0) / (m1 * m2)) * (a[0] + 1j * a[1]))
        want += [sigma * y.real[:cells[0], :cells[1]], sigma * y.imag[:cells[0], :cells[1]]]
    np.testing.assert_allclose(fields, np.array(want[:users]), rtol=0, atol=1e-12)


def test_same_seed_same_field_different_seed_different_and_users_are_a_prefix() -> None:
    a = shadowing_fields(CELLS, CELL_M, SIGMA, 40.0, seed=5, users=3)
    assert np.array_equal(a, shadowing_fields(CELLS, CELL_M, SIGMA, 40.0, seed=5, users=3))
    assert not np.allclose(a, shadowing_fields(CELLS, CELL_M, SIGMA, 40.0, seed=6, users=3))
    assert np.array_equal(a, shadowing_fields(CELLS, CELL_M, SIGMA, 40.0, seed=5, users=4)[:3])
    assert not np.allclose(a[0], a[1])  # users are independent draws


def test_sigma_zero_gives_zeros_and_a_field_scales_with_sigma() -> None:
    for seed in (0, 9):
        zero = shadowing_fields(CELLS, CELL_M, 0.0, 40.0, seed, users=2)
        assert zero.shape == (2, *CELLS)
        assert not zero.any()
    one = shadowing_fields(CELLS, CELL_M, 1.0, 40.0, 2, users=2)
    np.testing.assert_allclose(shadowing_fields(CELLS, CELL_M, 8.0, 40.0, 2, users=2), 8 * one,
                               rtol=1e-15)
    assert shadowing_fields(CELLS, CELL_M, 3.0, 40.0, 0, users=0).shape == (0, *CELLS)


def test_a_large_grid_never_builds_a_cells_squared_matrix() -> None:
    cells, cell_m = (100, 100), (20.0, 20.0)
    lam = embedding_eigenvalues(cells, cell_m, 100.0)
    assert lam.size <= 4 * cells[0] * cells[1]  # the dense matrix would hold 1e8 entries
    tracemalloc.start()
    try:
        fields = shadowing_fields(cells, cell_m, 8.0, 100.0, 0, users=4)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert fields.shape == (4, *cells)
    assert np.isfinite(fields).all()
    dense_bytes = 8 * (cells[0] * cells[1]) ** 2  # 800 MB
    assert peak < dense_bytes / 20, peak


@pytest.mark.parametrize(("kwargs", "pattern"), [
    ({"sigma_db": -1.0}, r"^channel\.shadowing_db = -1\.0: must be >= 0$"),
    ({"sigma_db": float("nan")}, r"^channel\.shadowing_db = nan: must be a finite number$"),
    ({"sigma_db": "3"}, r"^channel\.shadowing_db = '3': must be a number$"),
    ({"correlation_m": -5.0}, r"^channel\.shadowing_correlation_m = -5\.0: must be >= 0$"),
    ({"correlation_m": float("inf")},
     r"^channel\.shadowing_correlation_m = inf: must be a finite number$"),
    ({"seed": -1}, r"^channel\.shadowing_seed = -1: must be >= 0$"),
    ({"seed": 1.5}, r"^channel\.shadowing_seed = 1\.5: must be an integer$"),
    ({"seed": True}, r"^channel\.shadowing_seed = True: must be an integer$"),
    ({"cells": (0, 5)}, r"^cells = 0: must be >= 1$"),
    ({"cell_m": (20.0, 0.0)}, r"^cell_m = \(20\.0, 0\.0\): must be > 0 \(m\)$"),
    ({"users": -2}, r"^users = -2: must be >= 0$"),
])
def test_bad_arguments_get_one_line_naming_the_key(kwargs: dict[str, object],
                                                    pattern: str) -> None:
    args: dict[str, object] = {"cells": CELLS, "cell_m": CELL_M, "sigma_db": 6.0,
                               "correlation_m": 40.0, "seed": 0, "users": 2, **kwargs}
    with pytest.raises(ShadowingError, match=pattern) as err:
        shadowing_fields(**args)  # type: ignore[arg-type]
    assert isinstance(err.value, ValueError)
