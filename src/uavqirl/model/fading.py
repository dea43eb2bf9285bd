"""Small-scale fading: the expected rate E_g[log2(1 + Gamma_bar g)] of a link, and draws of g.

The instantaneous SNR of a link is ``Gamma_bar * g``, with ``Gamma_bar`` the mean SNR from the
path loss and ``g`` a power gain with ``E[g] = 1``, the same distribution for every link:

- ``"none"``: ``g = 1``, the rate is ``log2(1 + Gamma_bar)`` (computed with ``log1p``);
- ``"rayleigh"``: ``g ~ Exp(1)``; closed form ``e^(1/a) E1(1/a) / ln 2`` at ``a = Gamma_bar``;
- ``"rician"`` with K factor ``K = 10^(k_db / 10)``: ``g = |h|^2`` with
  ``h = sqrt(K/(K+1)) + sqrt(1/(K+1)) CN(0, 1)`` (a scaled noncentral chi-square with two
  degrees of freedom); computed by quadrature of the moment generating function
  ``M(t) = E[e^(-t g)] = (K+1)/(K+1+t) exp(-K t/(K+1+t))`` through
  ``E[ln(1 + a g)] = int_0^inf (1 - M(t)) e^(-t/a) dt/t``.

The quadrature is the trapezoidal rule in ``v = ln t`` on a fixed lattice ``v_j = j h``
(``h = 0.4``): the integrand is analytic in a strip of half-width pi/2, so the error falls like
``exp(-pi^2 / h)`` (measured: below 4e-10 relative). For one mean SNR ``a`` only the
nodes with ``t_j / a`` in ``(0.01, 36]`` are evaluated; below, ``e^(-t/a)`` is replaced by its
cubic Taylor polynomial summed with precomputed prefix sums, above, the weights are below
``e^-36`` and dropped. Every mean SNR is computed on its own (the result does not depend on the
other entries of the array). docs/fading.md states the models, formulas and measured accuracy.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike
from scipy import special

from uavqirl.model.arrays import FloatArray

FADING_MODELS: tuple[str, ...] = ("none", "rayleigh", "rician")
"""The values of ``channel.fading``."""

_LN2 = math.log(2.0)
_H = 0.4                      # lattice step in v = ln t
_J_MIN, _J_MAX = -160, 120    # lattice v in [-64, 48]: t from 1.6e-28 to 7.0e20
_TAYLOR_BELOW = 0.01          # nodes with t/a <= this use the cubic Taylor form of e^(-t/a)
_DROP_ABOVE = 36.0            # nodes with t/a > this are dropped (weight below e^-36)
_WINDOW = math.ceil(math.log(_DROP_ABOVE / _TAYLOR_BELOW) / _H) + 1
_CHUNK = 8192                 # mean SNRs per vectorised block (keeps temporaries in cache)
_RAYLEIGH_SERIES_BELOW = 0.02  # a below this: e^(1/a) E1(1/a) from its asymptotic series
_RAYLEIGH_SERIES_TERMS = 14


def validate_fading(fading: str, rician_k_db: float | None = None) -> float | None:
    """Check a fading model and its K factor; return K (linear) for ``"rician"``, else None.

    Parameters
    ----------
    fading
        ``"none"``, ``"rayleigh"`` or ``"rician"`` (``channel.fading``).
    rician_k_db
        The Rician K factor in dB (``channel.rician_k_db``): required for ``"rician"``, a
        finite number; refused with the other models.

    Returns
    -------
    float or None
        ``10^(rician_k_db / 10)`` for ``"rician"``, None otherwise.

    Raises
    ------
    ValueError
        One line naming the key and the value.
    """
    if not isinstance(fading, str) or fading not in FADING_MODELS:
        raise ValueError(f"channel.fading = {fading!r}: unknown fading model "
                         f"(choose one of {', '.join(FADING_MODELS)})")
    if fading != "rician":
        if rician_k_db is not None:
            raise ValueError(f"channel.rician_k_db = {rician_k_db!r}: given with "
                             f"channel.fading = {fading!r} (only \"rician\" takes a K factor)")
        return None
    if rician_k_db is None:
        raise ValueError("channel.rician_k_db: required with channel.fading = \"rician\"")
    if (isinstance(rician_k_db, bool) or not isinstance(rician_k_db, int | float)
            or not math.isfinite(rician_k_db)):
        raise ValueError(f"channel.rician_k_db = {rician_k_db!r}: must be a finite number of dB")
    k: float
    try:
        k = math.pow(10.0, float(rician_k_db) / 10.0)
    except OverflowError:
        k = math.inf
    if not math.isfinite(k) or k == 0.0:
        raise ValueError(f"channel.rician_k_db = {rician_k_db!r}: the K factor 10^(dB/10) "
                         "must be a positive finite number")
    return k


def expected_log2_1p(mean_snr: ArrayLike, fading: str,
                     rician_k_db: float | None = None) -> FloatArray:
    """E_g[log2(1 + mean_snr * g)] under a small-scale fading model, elementwise.

    Parameters
    ----------
    mean_snr
        Mean SNRs ``Gamma_bar >= 0`` (linear), any shape; finite.
    fading
        ``"none"``, ``"rayleigh"`` or ``"rician"`` (see the module docstring).
    rician_k_db
        The K factor in dB, required for ``"rician"`` and refused otherwise.

    Returns
    -------
    ndarray
        Float64 array of the shape of ``mean_snr``: the expected spectral efficiency
        (bit/s/Hz). Relative error at most 1e-7 (measured below 1e-9) for mean SNRs from
        1e-12 to 1e12 and K from 0 to 30 dB.

    Raises
    ------
    ValueError
        An unknown model, a missing or misplaced K (naming ``channel.fading`` or
        ``channel.rician_k_db``), or a negative or non-finite mean SNR.
    """
    k = validate_fading(fading, rician_k_db)
    a = np.asarray(mean_snr, dtype=np.float64)
    if a.size and not (np.all(np.isfinite(a)) and float(a.min()) >= 0.0):
        bad = a[~(np.isfinite(a) & (a >= 0.0))].flat[0]
        raise ValueError(f"mean SNR = {float(bad)!r}: must be finite and >= 0")
    if fading == "none":
        return np.log1p(a) / _LN2
    if fading == "rayleigh":
        return _rayleigh_ln(a) / _LN2
    assert k is not None
    return _mgf_ln(a, k) / _LN2


def rayleigh_ln(mean_snr: ArrayLike) -> FloatArray:
    """E[ln(1 + a g)] for g ~ Exp(1): ``e^(1/a) E1(1/a)`` (natural log), elementwise.

    Parameters
    ----------
    mean_snr
        Mean SNRs ``a >= 0``.

    Returns
    -------
    ndarray
        The expectation in nats; 0 at ``a = 0``.
    """
    return _rayleigh_ln(np.asarray(mean_snr, dtype=np.float64))


def _rayleigh_ln(a: FloatArray) -> FloatArray:
    out = np.empty_like(a)
    small = a < _RAYLEIGH_SERIES_BELOW
    # e^x E1(x) ~ (1/x) sum_n (-1)^n n! / x^n: with x = 1/a, a * sum_n (-1)^n n! a^n (Horner).
    s = a[small]
    acc = np.zeros_like(s)
    for n in range(_RAYLEIGH_SERIES_TERMS - 1, -1, -1):
        acc = (-1.0) ** n * math.factorial(n) + s * acc
    out[small] = s * acc
    x = 1.0 / a[~small]
    out[~small] = np.exp(x) * special.exp1(x)
    return out


@lru_cache(maxsize=64)
def _lattice(k: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Nodes t_j, weights h (1 - M(t_j)) and the prefix sums of w_j t_j^n (n = 0..3) for K."""
    j = np.arange(_J_MIN, _J_MAX + 1, dtype=np.float64)
    t = np.exp(j * _H)
    r = t / (k + 1.0 + t)                  # M(t) = (1 - r) e^(-K r)
    em1 = np.expm1(-k * r)
    w = _H * (r - em1 * (1.0 - r))         # h (1 - M), both terms >= 0: no cancellation
    prefix = np.zeros((4, j.size + 1))
    for n in range(4):
        prefix[n, 1:] = np.cumsum(w * t ** n)
    return t, w, prefix


def _mgf_ln(a: FloatArray, k: float) -> FloatArray:
    """E[ln(1 + a g)] for the Rician g with K factor ``k`` (linear; 0 gives Rayleigh)."""
    t, w, prefix = _lattice(k)
    flat = a.reshape(-1)
    out = np.empty_like(flat)
    lo, hi = t[0] / _TAYLOR_BELOW, t[-_WINDOW] / _TAYLOR_BELOW
    below, above = flat < lo, flat > hi
    # Outside the lattice: ln(1 + a g) ~ a g (a tiny; E[g] = 1), ln a + E[ln g] (a huge, with
    # E[ln g] = ln(K/(K+1)) + E1(K), -Euler gamma at K = 0); both exact to far below 1e-12.
    out[below] = flat[below]
    e_ln_g = (math.log(k / (k + 1.0)) + float(special.exp1(k))) if k > 0 else -np.euler_gamma
    out[above] = np.log(flat[above]) + e_ln_g
    inside = np.flatnonzero(~(below | above))
    m = np.arange(_WINDOW)
    q = np.exp(m * _H)
    for start in range(0, inside.size, _CHUNK):
        idx = inside[start:start + _CHUNK]
        s = flat[idx]
        # First window node: the smallest j with t_j > 0.01 a (nodes below use Taylor sums).
        j0 = np.floor((np.log(s * _TAYLOR_BELOW) / _H) - _J_MIN).astype(np.int64) + 1
        j0 = np.clip(j0, 0, t.size - _WINDOW)
        inv = 1.0 / s
        rho = t[j0] * inv
        window = (w[j0[:, None] + m[None, :]] * np.exp(-rho[:, None] * q[None, :])).sum(axis=1)
        taylor = (prefix[0, j0] - inv * (prefix[1, j0]
                  - inv * (prefix[2, j0] / 2.0 - inv * prefix[3, j0] / 6.0)))
        out[idx] = taylor + window
    return out.reshape(a.shape)


def sample_gain(rng: np.random.Generator, fading: str, rician_k_db: float | None = None,
                size: int | tuple[int, ...] | None = None) -> FloatArray:
    """Draw power gains g (E[g] = 1) of a fading model from ``rng``.

    Draw order, fixed: ``"none"`` draws nothing (g = 1); ``"rayleigh"`` draws
    ``rng.standard_exponential(size)``; ``"rician"`` draws ``z = rng.standard_normal((*size, 2))``
    (the in-phase and quadrature parts of each gain side by side) and returns
    ``(mu + s z[..., 0])^2 + (s z[..., 1])^2`` with ``mu = sqrt(K/(K+1))``,
    ``s = sqrt(1/(2(K+1)))``.

    Parameters
    ----------
    rng
        The generator to draw from.
    fading
        ``"none"``, ``"rayleigh"`` or ``"rician"``.
    rician_k_db
        The K factor in dB (``"rician"`` only).
    size
        Shape of the draw; None for a single gain (a 0-d array).

    Returns
    -------
    ndarray
        The gains, float64, of shape ``size``.
    """
    k = validate_fading(fading, rician_k_db)
    shape: tuple[int, ...] = () if size is None else (
        (size,) if isinstance(size, int) else tuple(size))
    if fading == "none":
        return np.ones(shape)
    if fading == "rayleigh":
        return np.asarray(rng.standard_exponential(shape), dtype=np.float64)
    assert k is not None
    z = rng.standard_normal((*shape, 2))
    mu, s = math.sqrt(k / (k + 1.0)), math.sqrt(0.5 / (k + 1.0))
    return np.asarray((mu + s * z[..., 0]) ** 2 + (s * z[..., 1]) ** 2, dtype=np.float64)


__all__ = ["FADING_MODELS", "expected_log2_1p", "rayleigh_ln", "sample_gain",
           "validate_fading"]
