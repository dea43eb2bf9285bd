"""Exact Grover (unitary) form of the QiRL update: Proposition 1, Remarks 1-2 of the paper.

The paper (Section III-B, "Grover Iteration") keeps, per state, a superposition
``|A> = sum_n h_n |a_n>`` of the eigenactions and reinforces the chosen action ``|a_i>`` by one
Grover iteration ``G = U_A U_a`` with *flexible* phases ``phi1, phi2``:

* eq. (10): ``U_a = I - (1 - e^{j phi1}) |a_i><a_i|``  (conditional phase shift of ``|a_i>``),
* eq. (11): ``U_A = (1 - e^{j phi2}) |A><A| - I``     (phase shift about ``|A>``, times -1),
* ``G = U_A U_a``, applied once (``m = 1``).

Proposition 1 (eq. 12) gives ``G|A>`` in closed form, and Remark 1 (eq. 17) the ratio ``R`` of the
chosen action's new and old amplitudes, so the new probability is ``|R|^2 p`` with ``p = |h_i|^2``.
The paper then replaces ``G``'s effect by the product ``p e^{k[R + V(s')]}`` (renormalised) and
never says which phases realise it. This module closes that gap exactly:

Reachable set (derived in :func:`reachable_interval`). From ``p`` one ``G`` reaches exactly the
probabilities ``[p_min(p), p_max(p)]`` with ``g(p) = p (3 - 4p)^2`` (the fixed-angle Grover step
``phi1 = phi2 = pi``)::

    p_max(p) = g(p) if p < 1/4 else 1,        p_min(p) = g(p) if p > 3/4 else 0.

Phases (derived in :func:`grover_phases`). For any target ``t`` in that interval, with
``u = sqrt(t / p)`` and ``v = sqrt((1 - t) / (1 - p))``::

    sin(phi1 / 2) = |u - v| / 2,        phi2 = (phi1 - pi) / 2 - arg(1 - p + p e^{j phi1})
                                               + (pi if t >= p else 0)

reach ``t`` exactly (to rounding, about 1e-15). Outside the interval the target is clipped to the
nearest bound. Since ``G`` is unitary and acts on the other actions by the common factor
``Q - 1`` with ``|Q - 1|^2 = (1 - t) / (1 - p)``, a reachable target reproduces the exp-form
update of Algorithm 1 (multiply ``p`` by ``e^x``, renormalise) on *every* action exactly.

Two layers:

* NumPy / Python reference functions (:func:`grover_operator`, :func:`grover_closed_form`,
  :func:`amplitude_ratio`, :func:`reachable_interval`, :func:`grover_phases`,
  :func:`target_probability`) that validate their inputs;
* ``@numba.njit(cache=True)`` scalar kernels for compiled learners (names ending in ``_nb``),
  which trust their inputs and never allocate. Amplitudes are two float64 arrays (real and
  imaginary parts), updated in place in O(n).

Norm: ``G`` is unitary, but applied naively the norm drifts linearly with the number of
updates, by about 1e-12 per 10^6 updates (measured with phases from :func:`grover_phases_nb`;
the rounding errors are slightly biased, not a pure random walk). So :func:`grover_apply_nb`
renormalises, at no extra pass: it evaluates ``G`` for the direction ``h / ||h||`` of the
stored vector, folding the ``||h||^2`` it needs anyway for ``p`` into the two factors (O(1)).
The norm then stays 1 to a few ulp forever (the tests check ``| ||h|| - 1 | < 1e-14`` over
10^6 random updates), and the result equals ``G h`` for a unit ``h``. :func:`renormalise_nb`
is offered for callers that build or edit amplitudes themselves.
"""

from __future__ import annotations

import cmath
import math

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "NORM_TOLERANCE",
    "amplitude_ratio",
    "grover_apply_nb",
    "grover_closed_form",
    "grover_operator",
    "grover_phases",
    "grover_phases_nb",
    "grover_step_nb",
    "reachable_interval",
    "reachable_interval_nb",
    "renormalise_nb",
    "target_probability",
    "target_probability_nb",
]

ComplexArray = NDArray[np.complex128]

#: How far ``||amplitudes||`` may be from 1 for the Python-level functions to accept a state.
NORM_TOLERANCE = 1e-9

_TWO_PI = 2.0 * math.pi


# --------------------------------------------------------------------------------------------
# Compiled scalar kernels
# --------------------------------------------------------------------------------------------


@numba.njit(cache=True)
def reachable_interval_nb(p: float) -> tuple[float, float]:
    """Compiled :func:`reachable_interval`: ``(p_min, p_max)`` for ``p`` in [0, 1] (clamped)."""
    if not p > 0.0:  # also catches NaN
        return 0.0, 0.0
    if p >= 1.0:
        return 1.0, 1.0
    # g(p) = p (3 - 4p)^2 = p |R(pi, pi)|^2: the fixed-angle Grover step, eq. (17) with
    # phi1 = phi2 = pi (R = 3 - 4p).
    g = p * (3.0 - 4.0 * p) * (3.0 - 4.0 * p)
    lo = g if p > 0.75 else 0.0
    hi = g if p < 0.25 else 1.0
    return min(lo, 1.0), min(hi, 1.0)


@numba.njit(cache=True)
def grover_phases_nb(p: float, target: float) -> tuple[float, float]:
    """Compiled :func:`grover_phases` without the achieved probability: returns ``(phi1, phi2)``.

    ``p`` is clamped to [0, 1] (NaN counts as 0) and ``target`` to the reachable interval
    (NaN counts as its lower end). ``phi1`` is in [0, pi] and ``phi2`` in [-pi, pi).
    """
    if not p > 0.0 or p >= 1.0:
        # |h_i|^2 = 0 or 1 is a fixed point of every G (eq. 17): any phases do. G = -I here.
        return 0.0, 0.0
    lo, hi = reachable_interval_nb(p)
    t = target
    if not t >= lo:
        t = lo
    if t > hi:
        t = hi
    # Let |R| = u be the wanted amplitude ratio (eq. 17) and v the wanted factor on the others.
    u = math.sqrt(t / p)
    v = math.sqrt((1.0 - t) / (1.0 - p))
    # u - v computed without cancellation near t = p: u^2 - v^2 = (t - p) / (p (1 - p)).
    d = (t - p) / (p * (1.0 - p) * (u + v))
    s = 0.5 * abs(d)  # sin(phi1 / 2); <= 1 inside the reachable interval, up to rounding
    if s > 1.0:
        s = 1.0
    phi1 = 2.0 * math.asin(s)
    # R = c0 - e^{j phi2} c1 with c0 = (1 - e^{j phi1})(1 - p), c1 = 1 - (1 - e^{j phi1}) p.
    # arg c0 = (phi1 - pi) / 2 for phi1 in [0, pi]; |c0| + |c1| = u when t >= p (align
    # e^{j phi2} c1 against c0) and |c1| - |c0| = u when t < p (align it with c0).
    arg_c1 = math.atan2(p * math.sin(phi1), (1.0 - p) + p * math.cos(phi1))
    phi2 = 0.5 * (phi1 - math.pi) - arg_c1
    if t >= p:
        phi2 += math.pi
    # wrap into [-pi, pi)
    phi2 -= _TWO_PI * math.floor((phi2 + math.pi) / _TWO_PI)
    return phi1, phi2


@numba.njit(cache=True)
def grover_apply_nb(
    amp_re: NDArray[np.float64],
    amp_im: NDArray[np.float64],
    action: int,
    phi1: float,
    phi2: float,
) -> None:
    """Apply one Grover iteration ``G = U_A U_a`` (eqs. 10-11) in place, via Proposition 1.

    ``amp_re`` and ``amp_im`` are the real and imaginary parts of the amplitudes ``h`` (length
    n). The chosen amplitude is multiplied by ``Q - e^{j phi1}`` and every other one by
    ``Q - 1``, with ``Q = (1 - e^{j phi2})[1 - (1 - e^{j phi1}) p]`` (eq. 12). O(n), no
    allocation.

    Norm: the kernel computes ``G h_hat`` for the unit vector ``h_hat = h / ||h||`` (``p`` is
    ``|h_i|^2 / ||h||^2`` and ``1 / ||h||`` is folded into the two factors, O(1)), so the result
    always has unit norm to a few ulp. For a unit ``h`` this is ``G h`` itself (G is unitary);
    the folding only stops rounding errors from accumulating. A zero vector is left as it is.
    """
    n = amp_re.shape[0]
    norm2 = 0.0
    for k in range(n):
        norm2 += amp_re[k] * amp_re[k] + amp_im[k] * amp_im[k]
    if norm2 == 0.0:
        return
    p = (amp_re[action] * amp_re[action] + amp_im[action] * amp_im[action]) / norm2
    c1 = math.cos(phi1)
    s1 = math.sin(phi1)
    s2 = math.sin(phi2)
    one_minus_c1 = 2.0 * math.sin(0.5 * phi1) ** 2  # 1 - cos(phi1), no cancellation
    one_minus_c2 = 2.0 * math.sin(0.5 * phi2) ** 2
    # w = 1 - (1 - e^{j phi1}) p
    w_re = 1.0 - one_minus_c1 * p
    w_im = s1 * p
    # Q = (1 - e^{j phi2}) w, with 1 - e^{j phi2} = (1 - cos phi2) - j sin phi2
    q_re = one_minus_c2 * w_re + s2 * w_im
    q_im = one_minus_c2 * w_im - s2 * w_re
    # others: times (Q - 1); chosen: times (Q - e^{j phi1})   (Proposition 1, eq. 12)
    o_re = q_re - 1.0
    o_im = q_im
    r_re = q_re - c1
    r_im = q_im - s1
    # Fold 1 / ||h|| into both factors (O(1)): the result is G applied to h / ||h||, a unit
    # vector, so rounding errors cannot accumulate from one update to the next. Without this
    # the norm drifts linearly, by about 1e-12 per 10^6 updates (measured; see the tests).
    inv_norm = 1.0 / math.sqrt(norm2)
    o_re *= inv_norm
    o_im *= inv_norm
    r_re *= inv_norm
    r_im *= inv_norm
    for k in range(n):
        if k != action:
            x = amp_re[k]
            y = amp_im[k]
            amp_re[k] = o_re * x - o_im * y
            amp_im[k] = o_re * y + o_im * x
    x = amp_re[action]
    y = amp_im[action]
    amp_re[action] = r_re * x - r_im * y
    amp_im[action] = r_re * y + r_im * x


@numba.njit(cache=True)
def grover_step_nb(
    amp_re: NDArray[np.float64],
    amp_im: NDArray[np.float64],
    action: int,
    target: float,
) -> float:
    """One QiRL Grover update in place: move ``action``'s probability towards ``target``.

    Computes ``p = |h_i|^2 / ||h||^2``, the phases of :func:`grover_phases_nb` for
    ``(p, target)`` and applies them with :func:`grover_apply_nb` (which leaves a unit vector).
    Returns the chosen action's new probability (``target`` clipped to the reachable interval,
    up to rounding). A zero vector is left as it is and 0 is returned.
    """
    n = amp_re.shape[0]
    norm2 = 0.0
    for k in range(n):
        norm2 += amp_re[k] * amp_re[k] + amp_im[k] * amp_im[k]
    if norm2 == 0.0:
        return 0.0
    p = (amp_re[action] * amp_re[action] + amp_im[action] * amp_im[action]) / norm2
    phi1, phi2 = grover_phases_nb(p, target)
    grover_apply_nb(amp_re, amp_im, action, phi1, phi2)
    after: float = amp_re[action] * amp_re[action] + amp_im[action] * amp_im[action]
    return after


@numba.njit(cache=True)
def renormalise_nb(amp_re: NDArray[np.float64], amp_im: NDArray[np.float64]) -> float:
    """Scale the amplitudes in place to unit norm; returns the norm they had (0: left as is).

    Not needed after :func:`grover_apply_nb` (see the module docstring); offered for callers
    that build or edit amplitudes themselves.
    """
    n = amp_re.shape[0]
    norm2 = 0.0
    for k in range(n):
        norm2 += amp_re[k] * amp_re[k] + amp_im[k] * amp_im[k]
    norm = math.sqrt(norm2)
    if norm > 0.0:
        for k in range(n):
            amp_re[k] /= norm
            amp_im[k] /= norm
    return norm


@numba.njit(cache=True)
def target_probability_nb(p: float, x: float) -> float:
    """Compiled :func:`target_probability` (no validation; ``p`` in [0, 1])."""
    if p <= 0.0:
        return 0.0
    if p >= 1.0:
        return 1.0
    if x > 0.0:
        # p e^x / (p e^x + 1 - p) = p / (p + (1 - p) e^{-x}): e^{-x} <= 1, no overflow
        return p / (p + (1.0 - p) * math.exp(-x))
    ex = math.exp(x)  # <= 1
    return p * ex / (p * ex + (1.0 - p))


# --------------------------------------------------------------------------------------------
# NumPy / Python reference functions
# --------------------------------------------------------------------------------------------


def _check_state(amplitudes: ArrayLike, action: int) -> ComplexArray:
    """Return ``amplitudes`` as a complex vector after checking shape, norm and ``action``."""
    h = np.asarray(amplitudes, dtype=np.complex128)
    if h.ndim != 1 or h.size == 0:
        raise ValueError(f"amplitudes must be a non-empty 1-D vector, got shape {h.shape}")
    if not np.all(np.isfinite(h)):
        raise ValueError("amplitudes must be finite")
    norm = float(np.linalg.norm(h))
    if abs(norm - 1.0) > NORM_TOLERANCE:
        raise ValueError(f"amplitudes must have unit norm (within {NORM_TOLERANCE}), got {norm!r}")
    if not 0 <= int(action) < h.size:
        raise ValueError(f"action must be in [0, {h.size}), got {action!r}")
    return h


def _check_probability(name: str, value: float) -> float:
    """Return ``value`` as a float after checking that it lies in [0, 1]."""
    v = float(value)
    if not 0.0 <= v <= 1.0:  # also rejects NaN
        raise ValueError(f"{name} must be in [0, 1], got {value!r}")
    return v


def grover_operator(amplitudes: ArrayLike, action: int, phi1: float, phi2: float) -> ComplexArray:
    """The explicit n x n Grover matrix ``G = U_A U_a`` of the paper.

    ``U_a = I - (1 - e^{j phi1}) |a_i><a_i|`` (eq. 10), with ``|a_i>`` the basis vector of
    ``action``; ``U_A = (1 - e^{j phi2}) |A><A| - I`` (eq. 11), with ``|A>`` = ``amplitudes``
    (complex, shape (n,), unit norm, else ``ValueError``). O(n^2) memory: a reference for tests
    and small n, not for learners.
    """
    h = _check_state(amplitudes, action)
    n = h.size
    eye = np.eye(n, dtype=np.complex128)
    e_i = eye[int(action)]
    u_a = eye - (1.0 - np.exp(1j * phi1)) * np.outer(e_i, e_i)  # eq. (10)
    u_big_a = (1.0 - np.exp(1j * phi2)) * np.outer(h, h.conj()) - eye  # eq. (11)
    return np.asarray(u_big_a @ u_a, dtype=np.complex128)


def grover_closed_form(
    amplitudes: ArrayLike, action: int, phi1: float, phi2: float
) -> ComplexArray:
    """``G|A>`` by Proposition 1 (eq. 12), in O(n); returns a new vector.

    ``G|A> = (Q - e^{j phi1}) h_i |a_i> + (Q - 1) h_perp |a_i^perp>`` with
    ``Q = (1 - e^{j phi2})[1 - (1 - e^{j phi1}) |h_i|^2]``: the chosen amplitude is multiplied by
    ``Q - e^{j phi1}`` and every other one by ``Q - 1``. ``amplitudes`` must have unit norm.
    """
    h = _check_state(amplitudes, action)
    i = int(action)
    p = float(abs(h[i]) ** 2)
    e1 = np.exp(1j * phi1)
    e2 = np.exp(1j * phi2)
    q = (1.0 - e2) * (1.0 - (1.0 - e1) * p)
    out = h * (q - 1.0)
    out[i] = h[i] * (q - e1)
    return np.asarray(out, dtype=np.complex128)


def amplitude_ratio(p: float, phi1: float, phi2: float) -> complex:
    """Remark 1 (eq. 17): the chosen action's new amplitude over its old one.

    ``R = (1 - e^{j phi1} - e^{j phi2}) - (1 - e^{j phi1})(1 - e^{j phi2}) p`` with
    ``p = |h_i|^2`` in [0, 1]; the new probability is ``|R|^2 p``. (``R = Q - e^{j phi1}``.)
    """
    pp = _check_probability("p", p)
    e1 = cmath.exp(1j * phi1)
    e2 = cmath.exp(1j * phi2)
    return complex((1.0 - e1 - e2) - (1.0 - e1) * (1.0 - e2) * pp)


def reachable_interval(p: float) -> tuple[float, float]:
    """The probabilities that one ``G`` (any phi1, phi2) can give an action of probability ``p``.

    Returns ``(p_min, p_max)``; every value in between is reached exactly by
    :func:`grover_phases`. With ``g(p) = p (3 - 4p)^2``::

        p_max = g(p) if p < 1/4 else 1;     p_min = g(p) if p > 3/4 else 0.

    Derivation (Remark 2's Bloch picture): in the plane spanned by ``|a_i>`` and ``|A>`` write
    ``p = cos^2(theta / 2)``. ``U_a`` rotates about the ``|a_i>`` axis by phi1, moving ``|A>``
    along its latitude to a point at angular distance ``d``, ``sin(d/2) = sin(theta)
    sin(phi1/2)``, so ``d <= min(2 theta, 2 pi - 2 theta)``; ``U_A`` then rotates about the
    ``|A>`` axis, sweeping the circle of radius ``d`` around ``|A>``, whose polar angles are
    ``[|theta - d|, min(theta + d, 2 pi - theta - d)]``. The union over ``d`` is
    ``theta' in [max(0, 3 theta - 2 pi), min(3 theta, pi)]``, i.e. the formula above.
    Examples: from 0.01 at most 0.0876, from 0.9 at least 0.324, from 0.99 at least 0.912,
    from 0.25 or 0.5 all of [0, 1]. ``p = 0`` and ``p = 1`` are fixed points.
    """
    lo, hi = reachable_interval_nb(_check_probability("p", p))
    return float(lo), float(hi)


def grover_phases(p: float, target: float) -> tuple[float, float, float]:
    """Flexible phases ``(phi1, phi2)`` of one ``G`` taking probability ``p`` to ``target``.

    Returns ``(phi1, phi2, achieved)``, where ``achieved = p |R(phi1, phi2)|^2`` (eq. 17) is
    the probability the phases actually give. If ``target`` lies in
    :func:`reachable_interval` ``(p)`` it is reached to rounding (about 1e-15). If not, it is
    **clipped** to the nearest end of that interval and the phases reaching that end are
    returned: they give the reachable probability closest to ``target``; compare ``achieved``
    with ``target`` to detect it. ``p`` must be in [0, 1]; ``target`` is any real number
    (values outside [0, 1] are clipped too). Deterministic and closed form. At ``p = 0`` or 1
    every ``G`` leaves ``p`` unchanged and ``(0, 0)`` is returned.

    Derivation. Write ``R = c0 - e^{j phi2} c1`` (eq. 17) with
    ``c0 = (1 - e^{j phi1})(1 - p)`` and ``c1 = 1 - (1 - e^{j phi1}) p``; with
    ``s = sin^2(phi1 / 2)``, ``|c0| = 2 sqrt(s) (1 - p)`` and ``|c1|^2 = 1 - 4 p (1 - p) s``.
    For a given phi1, phi2 sweeps ``|R|`` over ``[| |c1| - |c0| |, |c0| + |c1|]``. Take the
    ends: setting ``|c1| +- |c0| = u = sqrt(t / p)`` and squaring gives a quadratic in
    ``sqrt(s)`` whose root is ``sqrt(s) = |u - v| / 2``, ``v = sqrt((1 - t) / (1 - p))``; then
    ``|c1| = p u + (1 - p) v``, so ``|c0| + |c1| = u`` when ``t >= p`` (phi2 turns
    ``e^{j phi2} c1`` against ``c0``) and ``|c1| - |c0| = u`` when ``t < p`` (phi2 aligns them).
    A solution exists iff ``|u - v| <= 2``, which is the interval of
    :func:`reachable_interval`. Geometrically this is the rotation that moves ``|A>`` along its
    own meridian (Remark 2). phi1 is in [0, pi], phi2 in [-pi, pi).
    """
    pp = _check_probability("p", p)
    t = float(target)
    if math.isnan(t):
        raise ValueError("target must not be NaN")
    phi1, phi2 = grover_phases_nb(pp, min(max(t, 0.0), 1.0))
    phi1 = float(phi1)
    phi2 = float(phi2)
    achieved = pp * abs(amplitude_ratio(pp, phi1, phi2)) ** 2
    return phi1, phi2, min(max(achieved, 0.0), 1.0)


def target_probability(p: float, x: float) -> float:
    """The exp-form QiRL target: the chosen probability after ``p -> p e^x`` and renormalising.

    ``p e^x / (p e^x + 1 - p)`` (Algorithm 1 with ``x = k [R + V(s')]``), evaluated as
    ``p / (p + (1 - p) e^{-x})`` for ``x > 0`` so that it never overflows: any finite or
    infinite ``x`` is fine (``x = +inf`` gives 1 for ``p > 0``, ``-inf`` gives 0 for ``p < 1``).
    ``p = 0`` and ``p = 1`` are fixed points. The Grover-form learner passes the result to
    :func:`grover_phases`.
    """
    pp = _check_probability("p", p)
    xx = float(x)
    if math.isnan(xx):
        raise ValueError("x must not be NaN")
    return float(target_probability_nb(pp, xx))
