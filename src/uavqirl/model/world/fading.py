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
from typing import Any, NamedTuple

import numpy as np
from numba.extending import register_jitable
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


# ---------------------------------------------------------------------------------------------
# Sampled-fading rewards: the per-step draws, one definition for the env and the learners
# ---------------------------------------------------------------------------------------------
FADING_CODES = {"none": 0, "rayleigh": 1, "rician": 2}
"""`FadingDraws.kind` of each fading model."""


class FadingDraws(NamedTuple):
    """What a step's fading draws read: the links' mean SNRs and the fading model, as arrays.

    Built by `uavqirl.model.scenarios.scenario.Scenario.fading_draws`; `sampled_sum_rate`,
    `draw_link`
    and `link_rate` read it (plain functions that the learners' kernels compile with Numba and
    the environment calls as Python: one definition of a draw). ``sampled`` is False for
    expected-fading rewards, and the arrays are then empty (nothing is drawn).

    ``snr_los[c, k]`` is the mean SNR Gamma_bar of user k with the UAV over flat cell c (the
    LoS state's under ``expected-rate``, the one state's otherwise); ``snr_nlos`` and ``p_los``
    the NLoS state's mean SNR and the LoS probability (``two_states`` only; shape (0, K)
    otherwise).
    """

    sampled: bool
    kind: int  # FADING_CODES: 0 none (g = 1), 1 Rayleigh, 2 Rician
    two_states: bool  # expected-rate: each user's LoS state is drawn before its gain
    rician_mu: float  # sqrt(K / (K + 1))
    rician_s: float  # sqrt(1 / (2 (K + 1)))
    snr_los: FloatArray  # (n_cells, K)
    snr_nlos: FloatArray  # (n_cells, K) or (0, K)
    p_los: FloatArray  # (n_cells, K) or (0, K)
    bandwidth_hz: FloatArray  # (K,)


NO_FADING_DRAWS = FadingDraws(False, 0, False, 0.0, 0.0, np.zeros((0, 0)), np.zeros((0, 0)),
                              np.zeros((0, 0)), np.zeros(0))
"""The `FadingDraws` of expected-fading rewards: nothing to draw."""


def fading_draws(snr_los: FloatArray, snr_nlos: FloatArray | None, p_los: FloatArray | None,
                 bandwidth_hz: FloatArray, fading: str, rician_k_db: float | None
                 ) -> FadingDraws:
    """The `FadingDraws` of sampled-fading rewards from the links' mean SNRs, shape (n, K).

    ``snr_nlos`` and ``p_los`` are given together (two LoS states, ``expected-rate``) or not
    at all.
    """
    k = validate_fading(fading, rician_k_db)
    mu = s = 0.0
    if k is not None:
        mu, s = math.sqrt(k / (k + 1.0)), math.sqrt(0.5 / (k + 1.0))
    two = snr_nlos is not None and p_los is not None
    users = snr_los.shape[1]

    def own(x: FloatArray | None) -> FloatArray:
        if x is None:
            return np.zeros((0, users))
        return np.ascontiguousarray(x, dtype=np.float64)

    return FadingDraws(True, FADING_CODES[fading], two, mu, s, own(snr_los), own(snr_nlos),
                       own(p_los), np.ascontiguousarray(bandwidth_hz, dtype=np.float64))


@register_jitable(inline="always")
def draw_link(f: FadingDraws, k: int, rng: np.random.Generator) -> tuple[float, float]:
    """User ``k``'s draws for one step: ``(u, g)``, in this order, from ``rng``.

    ``u = rng.random()`` decides the LoS state (LoS iff ``u < P_LoS``) under two LoS states,
    and is not drawn (0.0) otherwise; then the gain: ``rng.standard_exponential()``
    (Rayleigh), ``(mu + s z1)^2 + (s z2)^2`` with ``z1, z2 = rng.standard_normal()`` twice
    (Rician), nothing (``g = 1``, no fading). The draws do not depend on the cell.
    """
    u = 0.0
    if f.two_states:
        u = rng.random()
    g = 1.0
    if f.kind == 1:
        g = rng.standard_exponential()
    elif f.kind == 2:
        x = f.rician_mu + f.rician_s * rng.standard_normal()
        y = f.rician_s * rng.standard_normal()
        g = x * x + y * y
    return u, g


@register_jitable(inline="always")
def link_rate(f: FadingDraws, cell: int, k: int, u: float, g: float) -> float:
    """User ``k``'s instantaneous rate (bit/s) over flat ``cell`` with draws ``(u, g)``.

    ``w_k log2(1 + Gamma_bar g)`` (computed as ``w_k log1p(Gamma_bar g) / ln 2``), with the
    LoS state's mean SNR where ``u < P_LoS`` and the NLoS state's otherwise (two LoS states).
    """
    gamma = f.snr_los[cell, k]
    if f.two_states and not u < f.p_los[cell, k]:
        gamma = f.snr_nlos[cell, k]
    rate: float = f.bandwidth_hz[k] * (math.log1p(gamma * g) / _LN2)
    return rate


@register_jitable(inline="always")
def sampled_sum_rate(f: FadingDraws, cell: int, rng: np.random.Generator) -> float:
    """One step's instantaneous sum rate over flat ``cell``: every user draws, in index order.

    The users' `draw_link` draws one after the other (user 0 first), each user's rate by
    `link_rate`, summed in index order. Its expectation is the expected field's rate of the
    cell (`uavqirl.model.world.channel.user_rates_bps`, summed over the users).
    """
    total = 0.0
    for k in range(f.bandwidth_hz.shape[0]):
        u, g = draw_link(f, k, rng)
        total += link_rate(f, cell, k, u, g)
    return total


@register_jitable(inline="always")
def sampled_step_reward(f: FadingDraws, cell: int, rng: np.random.Generator, reward: float,
                        bumped: bool, terminated: bool, scale: float) -> tuple[float, float]:
    """A step's reward under sampled fading, and the sum rate drawn: ``(reward, rate)``.

    Every step draws (`sampled_sum_rate` at the new ``cell``); a move into a cell that is
    neither a rebound nor the episode's end (arrival or failure) earns the drawn rate divided
    by ``scale`` (the learners' reward scale; 1 for physical units), any other step keeps
    ``reward`` (the bonus, the boundary or the failure reward). The one rule the environment
    and the learners' kernels apply.
    """
    rate = sampled_sum_rate(f, cell, rng)
    if not bumped and not terminated:
        return rate / scale, rate
    return reward, rate


def fading_generator(seed: int | None) -> np.random.Generator:
    """The fading stream of a run with ``seed``: its own generator, apart from the actions'.

    ``numpy.random.Generator(PCG64(SeedSequence(seed).spawn(1)[0]))``, i.e. the seed sequence
    ``SeedSequence(seed, spawn_key=(0,))``: the first child of the seed sequence the run's
    action generator is seeded from (``SeedSequence(seed)``), so the two streams are
    independent and the actions' draws are those of a run with expected rewards. None seeds it
    from fresh entropy.
    """
    return _first_child(np.random.SeedSequence(seed))


def fading_generator_of(rng: np.random.Generator) -> np.random.Generator:
    """The fading stream that belongs to an action generator seeded from a `SeedSequence`.

    For ``rng = numpy.random.default_rng(seed)`` (or seeded with ``SeedSequence(seed)``) that is
    `fading_generator` ``(seed)``: the first child of its seed sequence, derived from the
    sequence's entropy and spawn key (the generator's state and its sequence's spawn count are
    left as they are). Raises ValueError for a generator without such a seed sequence.
    """
    seq: Any = getattr(rng.bit_generator, "seed_seq", None)
    if getattr(seq, "entropy", None) is None:
        raise ValueError("sampled fading rewards need the run's fading stream: pass "
                         "fading_rng=uavqirl.model.world.fading.fading_generator(seed), or an rng "
                         "made by numpy.random.default_rng(seed)")
    return _first_child(seq)


def _first_child(seq: Any) -> np.random.Generator:
    """A generator on the first child of ``seq``: ``seq.spawn(1)[0]`` without spawning.

    The child is derived from the sequence's entropy, spawn key and pool size alone, so the
    parent's count of spawned children (and any generator seeded from it) is left as it is.
    """
    child = np.random.SeedSequence(seq.entropy, spawn_key=(*tuple(seq.spawn_key), 0),
                                   pool_size=seq.pool_size)
    return np.random.Generator(np.random.PCG64(child))


__all__ = ["FADING_CODES", "FADING_MODELS", "NO_FADING_DRAWS", "FadingDraws", "draw_link",
           "expected_log2_1p", "fading_draws", "fading_generator", "fading_generator_of",
           "link_rate", "rayleigh_ln", "sample_gain", "sampled_step_reward", "sampled_sum_rate",
           "validate_fading"]
