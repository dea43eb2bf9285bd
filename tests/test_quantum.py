"""Tests of the exact Grover form (paper, Proposition 1 and Remarks 1-2): uavqirl.agents.quantum.

References are independent of the code under test: explicit matrices built here, the paper's
formulas typed in again here, dense phase scans, and (optionally) Qiskit.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest

from uavqirl.agents import quantum as qm

TWO_PI = 2.0 * math.pi
# both sides of the breakpoints 1/4 and 3/4 of the reachable interval, and the extremes
SCAN_PROBABILITIES = [1e-4, 0.01, 0.05, 0.1, 0.2, 0.24, 0.25, 0.26, 0.3, 0.4, 0.5]
SCAN_PROBABILITIES += [0.6, 0.7, 0.74, 0.75, 0.76, 0.8, 0.9, 0.95, 0.99, 0.9999]


def random_state(rng: np.random.Generator, n: int = 4) -> np.ndarray:
    """A random unit complex vector of length n."""
    h = rng.normal(size=n) + 1j * rng.normal(size=n)
    return h / np.linalg.norm(h)


def reference_matrix(h: np.ndarray, i: int, phi1: float, phi2: float) -> np.ndarray:
    """G = U_A U_a built here from the paper's eqs. (10)-(11), independently of the module."""
    n = h.size
    u_a = np.eye(n, dtype=complex)
    u_a[i, i] = np.exp(1j * phi1)  # I - (1 - e^{j phi1}) |a_i><a_i|
    u_big_a = (1 - np.exp(1j * phi2)) * np.outer(h, np.conj(h)) - np.eye(n)
    return u_big_a @ u_a


def new_probability_scan(p: float, phi1: np.ndarray, phi2: np.ndarray) -> np.ndarray:
    """p |R|^2 with R of Remark 1 (eq. 17), typed in again, on arrays of phases."""
    a = np.exp(1j * phi1)
    b = np.exp(1j * phi2)
    r = (1 - a - b) - (1 - a) * (1 - b) * p
    return p * np.abs(r) ** 2


def state_with_probability(rng: np.random.Generator, p: float, i: int, n: int = 4) -> np.ndarray:
    """A random unit vector whose i-th probability is exactly p (random phases elsewhere)."""
    rest = rng.uniform(0.1, 1.0, size=n - 1)
    rest = rest / rest.sum() * (1.0 - p)
    probs = np.insert(rest, i, p)
    phases = np.exp(1j * rng.uniform(0, TWO_PI, size=n))
    return np.sqrt(probs) * phases


# ------------------------------------------------------------------------------------------
# Proposition 1, Remark 1, unitarity, the identity
# ------------------------------------------------------------------------------------------


def test_operator_matches_paper_definitions() -> None:
    rng = np.random.default_rng(1)
    for _ in range(200):
        n = int(rng.integers(2, 9))
        h = random_state(rng, n)
        i = int(rng.integers(n))
        phi1, phi2 = rng.uniform(-TWO_PI, TWO_PI, size=2)
        np.testing.assert_allclose(
            qm.grover_operator(h, i, phi1, phi2), reference_matrix(h, i, phi1, phi2), atol=1e-13
        )


def test_proposition1_closed_form_equals_matrix_product() -> None:
    rng = np.random.default_rng(2)
    worst = 0.0
    for _ in range(2000):
        h = random_state(rng, 4)
        i = int(rng.integers(4))
        phi1, phi2 = rng.uniform(0, TWO_PI, size=2)
        explicit = reference_matrix(h, i, phi1, phi2) @ h
        worst = max(
            worst, float(np.max(np.abs(qm.grover_closed_form(h, i, phi1, phi2) - explicit)))
        )
    assert worst < 1e-12


def test_proposition1_in_the_paper_basis() -> None:
    # G|A> = (Q - e^{j phi1}) h_i |a_i> + (Q - 1) h_perp |a_perp>, written with |a_perp> itself
    rng = np.random.default_rng(3)
    for _ in range(200):
        h = random_state(rng, 4)
        i = int(rng.integers(4))
        phi1, phi2 = rng.uniform(0, TWO_PI, size=2)
        p = abs(h[i]) ** 2
        q = (1 - np.exp(1j * phi2)) * (1 - (1 - np.exp(1j * phi1)) * p)
        h_perp = math.sqrt(1 - p)
        a_i = np.zeros(4, dtype=complex)
        a_i[i] = 1
        a_perp = h.copy()
        a_perp[i] = 0
        a_perp /= h_perp
        expected = (q - np.exp(1j * phi1)) * h[i] * a_i + (q - 1) * h_perp * a_perp
        np.testing.assert_allclose(qm.grover_closed_form(h, i, phi1, phi2), expected, atol=1e-12)


def test_remark1_amplitude_ratio() -> None:
    rng = np.random.default_rng(4)
    for _ in range(1000):
        h = random_state(rng, 4)
        i = int(rng.integers(4))
        phi1, phi2 = rng.uniform(0, TWO_PI, size=2)
        p = float(abs(h[i]) ** 2)
        new = reference_matrix(h, i, phi1, phi2) @ h
        r = qm.amplitude_ratio(p, phi1, phi2)
        assert abs(new[i] / h[i] - r) < 1e-12
        assert abs(abs(r) ** 2 * p - abs(new[i]) ** 2) < 1e-12


def test_grover_operator_is_unitary() -> None:
    rng = np.random.default_rng(5)
    for _ in range(300):
        n = int(rng.integers(2, 9))
        h = random_state(rng, n)
        i = int(rng.integers(n))
        phi1, phi2 = rng.uniform(0, TWO_PI, size=2)
        g = qm.grover_operator(h, i, phi1, phi2)
        np.testing.assert_allclose(g.conj().T @ g, np.eye(n), atol=1e-12)


def test_probability_identity() -> None:
    # p |Q - e^{j phi1}|^2 + (1 - p) |Q - 1|^2 = 1 (docs/design.md),
    # Q = (1 - e^{j phi2})[1 - (1 - e^{j phi1}) p]
    rng = np.random.default_rng(6)
    p = rng.uniform(0, 1, size=10_000)
    phi1 = rng.uniform(0, TWO_PI, size=p.size)
    phi2 = rng.uniform(0, TWO_PI, size=p.size)
    e1 = np.exp(1j * phi1)
    q = (1 - np.exp(1j * phi2)) * (1 - (1 - e1) * p)
    np.testing.assert_allclose(
        p * np.abs(q - e1) ** 2 + (1 - p) * np.abs(q - 1) ** 2, 1, atol=1e-12
    )
    # and the module's closed form conserves the probability mass
    for k in range(200):
        h = random_state(rng, 4)
        out = qm.grover_closed_form(h, k % 4, phi1[k], phi2[k])
        assert abs(np.sum(np.abs(out) ** 2) - 1) < 1e-12


def test_fixed_pi_phases_on_uniform_amplitudes_give_certainty() -> None:
    h = np.full(4, 0.5, dtype=complex)
    for i in range(4):
        out = qm.grover_operator(h, i, math.pi, math.pi) @ h
        assert abs(abs(out[i]) ** 2 - 1) < 1e-14
        assert abs(abs(qm.amplitude_ratio(0.25, math.pi, math.pi)) ** 2 * 0.25 - 1) < 1e-14
        assert abs(abs(qm.grover_closed_form(h, i, math.pi, math.pi)[i]) ** 2 - 1) < 1e-14


# ------------------------------------------------------------------------------------------
# Reachable interval and flexible phases
# ------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_reachable_interval_agrees_with_dense_phase_scan() -> None:
    grid = np.linspace(0.0, TWO_PI, 1201)
    phi1, phi2 = np.meshgrid(grid, grid, indexing="ij")
    for p in SCAN_PROBABILITIES:
        f = new_probability_scan(p, phi1, phi2)
        lo, hi = qm.reachable_interval(p)
        assert abs(f.min() - lo) < 1e-3, p
        assert abs(f.max() - hi) < 1e-3, p
        # the scan never leaves the interval
        assert f.min() >= lo - 1e-12, p
        assert f.max() <= hi + 1e-12, p


def test_reachable_interval_design_numbers() -> None:
    lo, hi = qm.reachable_interval(0.01)
    assert lo == 0.0
    assert abs(hi - 0.088) < 1e-3
    lo, hi = qm.reachable_interval(0.9)
    assert abs(lo - 0.32) < 0.005
    assert hi == 1.0
    lo, hi = qm.reachable_interval(0.99)
    assert abs(lo - 0.91) < 0.005
    assert hi == 1.0
    assert qm.reachable_interval(0.25) == (0.0, 1.0)
    assert qm.reachable_interval(0.5) == (0.0, 1.0)
    assert qm.reachable_interval(0.0) == (0.0, 0.0)
    assert qm.reachable_interval(1.0) == (1.0, 1.0)


def check_phases(p: float, target: float, rng: np.random.Generator) -> float:
    """Apply the explicit matrix with grover_phases' phases; return the new probability."""
    phi1, phi2, achieved = qm.grover_phases(p, target)
    i = int(rng.integers(4))
    h = state_with_probability(rng, p, i)
    new = reference_matrix(h, i, phi1, phi2) @ h
    got = float(abs(new[i]) ** 2)
    assert abs(got - achieved) < 1e-12
    return got


def test_grover_phases_reach_reachable_targets() -> None:
    rng = np.random.default_rng(7)
    worst = 0.0
    for _ in range(3000):
        p = float(rng.uniform(0, 1))
        lo, hi = qm.reachable_interval(p)
        target = float(rng.uniform(lo, hi))
        worst = max(worst, abs(check_phases(p, target, rng) - target))
    assert worst < 1e-12


def test_grover_phases_edge_cases() -> None:
    rng = np.random.default_rng(8)
    cases = []
    for p in [1e-12, 1e-6, 0.01, 0.2, 0.25, 0.5, 0.75, 0.8, 0.99, 1 - 1e-9]:
        lo, hi = qm.reachable_interval(p)
        cases += [(p, lo), (p, hi), (p, p), (p, 0.5 * (lo + hi)), (p, min(hi, p * 1.000001))]
    cases += [(0.25, 1.0), (0.5, 1.0), (0.5, 0.0), (0.75, 0.0), (0.3, 1.0), (0.7, 0.0)]
    for p, target in cases:
        assert abs(check_phases(p, target, rng) - target) < 1e-12, (p, target)
    # p = 0 and p = 1 are fixed points: the phases are finite and the probability stays
    for p in (0.0, 1.0):
        for target in (0.0, 0.3, 1.0):
            phi1, phi2, achieved = qm.grover_phases(p, target)
            assert math.isfinite(phi1)
            assert math.isfinite(phi2)
            assert achieved == p


def test_grover_phases_clip_unreachable_targets_to_nearest_bound() -> None:
    rng = np.random.default_rng(9)
    cases = [(0.01, 0.5), (0.01, 1.0), (0.1, 0.99), (0.9, 0.0), (0.99, 0.5), (0.8, -3.0)]
    for p, target in [*cases, (0.05, 7.0)]:
        lo, hi = qm.reachable_interval(p)
        bound = hi if target > hi else lo
        assert abs(check_phases(p, target, rng) - bound) < 1e-12
        # nothing in a dense scan gets closer to the target than the returned phases
        grid = np.linspace(0.0, TWO_PI, 601)
        f = new_probability_scan(p, *np.meshgrid(grid, grid, indexing="ij"))
        _, _, achieved = qm.grover_phases(p, target)
        assert abs(achieved - target) <= np.min(np.abs(f - target)) + 1e-12


def test_grover_phases_is_deterministic_and_in_range() -> None:
    rng = np.random.default_rng(10)
    for _ in range(500):
        p, target = (float(x) for x in rng.uniform(0, 1, size=2))
        first = qm.grover_phases(p, target)
        assert qm.grover_phases(p, target) == first
        assert 0.0 <= first[0] <= math.pi
        assert -math.pi <= first[1] < math.pi


def test_grover_reproduces_exp_form_update_on_every_action() -> None:
    # For a reachable target the whole new probability vector equals Algorithm 1's
    # "multiply by e^x and renormalise".
    rng = np.random.default_rng(11)
    for _ in range(500):
        h = random_state(rng, 4)
        i = int(rng.integers(4))
        probs = np.abs(h) ** 2
        x = float(rng.normal(0, 1))
        target = qm.target_probability(float(probs[i]), x)
        lo, hi = qm.reachable_interval(float(probs[i]))
        if not lo <= target <= hi:
            continue
        phi1, phi2, _ = qm.grover_phases(float(probs[i]), target)
        new = reference_matrix(h, i, phi1, phi2) @ h
        expected = probs.copy()
        expected[i] *= math.exp(x)
        expected /= expected.sum()
        np.testing.assert_allclose(np.abs(new) ** 2, expected, atol=1e-12)


# ------------------------------------------------------------------------------------------
# target_probability
# ------------------------------------------------------------------------------------------


def test_target_probability_matches_naive_formula() -> None:
    rng = np.random.default_rng(12)
    for _ in range(1000):
        p = float(rng.uniform(0, 1))
        x = float(rng.uniform(-30, 30))
        naive = p * math.exp(x) / (p * math.exp(x) + 1 - p)
        assert abs(qm.target_probability(p, x) - naive) <= 1e-14 * max(1.0, naive)


def test_target_probability_is_stable_for_huge_arguments() -> None:
    assert qm.target_probability(0.3, 1e6) == 1.0
    assert qm.target_probability(0.3, math.inf) == 1.0
    assert qm.target_probability(0.3, -math.inf) == 0.0
    assert qm.target_probability(0.3, -1e6) == 0.0
    assert qm.target_probability(0.0, math.inf) == 0.0
    assert qm.target_probability(1.0, -math.inf) == 1.0
    assert qm.target_probability(0.4, 0.0) == 0.4
    # deep in the tails the value is still correct, not flushed to 0 or 1 early
    v = qm.target_probability(0.3, -700.0)
    assert abs(math.log(v) - (math.log(0.3 / 0.7) - 700.0)) < 1e-9
    w = qm.target_probability(0.3, 30.0)
    assert abs((1 - w) - 0.7 / 0.3 * math.exp(-30.0)) < 1e-16


# ------------------------------------------------------------------------------------------
# Compiled kernels
# ------------------------------------------------------------------------------------------


def test_numba_apply_equals_numpy_closed_form() -> None:
    rng = np.random.default_rng(13)
    for _ in range(500):
        n = int(rng.integers(2, 9))
        h = random_state(rng, n)
        i = int(rng.integers(n))
        phi1, phi2 = rng.uniform(-TWO_PI, TWO_PI, size=2)
        re, im = h.real.copy(), h.imag.copy()
        qm.grover_apply_nb(re, im, i, phi1, phi2)
        np.testing.assert_allclose(
            re + 1j * im, qm.grover_closed_form(h, i, phi1, phi2), atol=1e-13
        )


def test_numba_scalars_equal_python_versions() -> None:
    rng = np.random.default_rng(14)
    for _ in range(500):
        p, target = (float(x) for x in rng.uniform(0, 1, size=2))
        phi1, phi2, _ = qm.grover_phases(p, target)
        assert qm.grover_phases_nb(p, target) == (phi1, phi2)
        assert qm.reachable_interval_nb(p) == qm.reachable_interval(p)
        x = float(rng.normal(0, 5))
        assert qm.target_probability_nb(p, x) == qm.target_probability(p, x)


def test_numba_step_reaches_target() -> None:
    rng = np.random.default_rng(15)
    for _ in range(500):
        h = random_state(rng, 4)
        i = int(rng.integers(4))
        p = float(abs(h[i]) ** 2)
        lo, hi = qm.reachable_interval(p)
        target = float(rng.uniform(lo, hi))
        re, im = h.real.copy(), h.imag.copy()
        got = qm.grover_step_nb(re, im, i, target)
        assert abs(got - target) < 1e-12
        assert abs(re[i] ** 2 + im[i] ** 2 - target) < 1e-12
        phi1, phi2, _ = qm.grover_phases(p, target)
        np.testing.assert_allclose(
            re + 1j * im, qm.grover_closed_form(h, i, phi1, phi2), atol=1e-13
        )


@numba.njit(cache=False)
def _random_updates(
    actions: np.ndarray, phi1: np.ndarray, phi2: np.ndarray, targets: np.ndarray
) -> float:
    """Apply random Grover iterations to 4 amplitudes; return the worst norm error seen.

    Even updates use the random phases, odd ones the phases for a random target.
    """
    re = np.full(4, 0.5)
    im = np.zeros(4)
    worst = 0.0
    for k in range(actions.shape[0]):
        a = actions[k]
        if k % 2 == 0:
            qm.grover_apply_nb(re, im, a, phi1[k], phi2[k])
        else:
            qm.grover_step_nb(re, im, a, targets[k])
        norm2 = 0.0
        for m in range(4):
            norm2 += re[m] * re[m] + im[m] * im[m]
        err = abs(math.sqrt(norm2) - 1.0)
        worst = max(worst, err)
    return worst


def test_norm_stays_one_over_a_million_updates() -> None:
    # no separate renormalisation pass: the kernel's O(1) folding of 1/||h|| keeps it at 1
    rng = np.random.default_rng(16)
    n = 1_000_000
    actions = rng.integers(0, 4, size=n)
    phi1, phi2 = rng.uniform(0, TWO_PI, size=(2, n))
    targets = rng.uniform(0, 1, size=n)
    assert _random_updates(actions, phi1, phi2, targets) < 1e-14


def test_numba_apply_on_unnormalised_vector_gives_unit_result() -> None:
    rng = np.random.default_rng(18)
    for _ in range(200):
        h = random_state(rng, 4)
        i = int(rng.integers(4))
        phi1, phi2 = rng.uniform(0, TWO_PI, size=2)
        scale = float(rng.uniform(0.5, 2.0))
        re, im = scale * h.real, scale * h.imag
        qm.grover_apply_nb(re, im, i, phi1, phi2)
        np.testing.assert_allclose(
            re + 1j * im, qm.grover_closed_form(h, i, phi1, phi2), atol=1e-13
        )
    re, im = np.zeros(4), np.zeros(4)
    qm.grover_apply_nb(re, im, 0, 1.0, 1.0)
    assert not np.any(re)
    assert not np.any(im)
    assert qm.grover_step_nb(re, im, 0, 0.5) == 0.0


def test_renormalise_nb() -> None:
    re = np.array([3.0, 0.0, 0.0, 0.0])
    im = np.array([0.0, 4.0, 0.0, 0.0])
    assert qm.renormalise_nb(re, im) == 5.0
    np.testing.assert_allclose(re**2 + im**2, [0.36, 0.64, 0, 0], atol=1e-15)
    zero_re, zero_im = np.zeros(4), np.zeros(4)
    assert qm.renormalise_nb(zero_re, zero_im) == 0.0
    assert not np.any(zero_re)
    assert not np.any(zero_im)


# ------------------------------------------------------------------------------------------
# Input validation
# ------------------------------------------------------------------------------------------


def test_invalid_inputs_are_rejected() -> None:
    with pytest.raises(ValueError, match="unit norm"):
        qm.grover_operator(np.array([1.0, 1.0, 0.0, 0.0]), 0, 1.0, 1.0)
    with pytest.raises(ValueError, match="action"):
        qm.grover_closed_form(np.full(4, 0.5), 4, 1.0, 1.0)
    with pytest.raises(ValueError, match="1-D"):
        qm.grover_operator(np.eye(2), 0, 1.0, 1.0)
    with pytest.raises(ValueError, match="p must be"):
        qm.grover_phases(1.5, 0.5)
    with pytest.raises(ValueError, match="p must be"):
        qm.reachable_interval(math.nan)
    with pytest.raises(ValueError, match="target"):
        qm.grover_phases(0.5, math.nan)
    with pytest.raises(ValueError, match="x must"):
        qm.target_probability(0.5, math.nan)


# ------------------------------------------------------------------------------------------
# Optional Qiskit cross-check
# ------------------------------------------------------------------------------------------


def test_qiskit_cross_check() -> None:
    pytest.importorskip("qiskit", reason="Qiskit not installed: pip install 'uavqirl[quantum]'")
    from qiskit import QuantumCircuit
    from qiskit.circuit.library import DiagonalGate, StatePreparation
    from qiskit.quantum_info import Operator

    rng = np.random.default_rng(17)
    for _ in range(25):
        h = random_state(rng, 4)
        i = int(rng.integers(4))
        phi1, phi2 = (float(x) for x in rng.uniform(0, TWO_PI, size=2))
        # U_a: a phase e^{j phi1} on basis state |i> (Qiskit's little-endian index = action)
        diag_a = np.ones(4, dtype=complex)
        diag_a[i] = np.exp(1j * phi1)
        # U_A = (1 - e^{j phi2})|A><A| - I = -S diag(e^{j phi2}, 1, 1, 1) S^dagger, S|0> = |A>
        diag_0 = np.ones(4, dtype=complex)
        diag_0[0] = np.exp(1j * phi2)
        prep = StatePreparation(h)
        qc = QuantumCircuit(2, global_phase=math.pi)
        qc.append(DiagonalGate(list(diag_a)), [0, 1])
        qc.append(prep.inverse(), [0, 1])
        qc.append(DiagonalGate(list(diag_0)), [0, 1])
        qc.append(prep, [0, 1])
        np.testing.assert_allclose(
            Operator(qc).data, qm.grover_operator(h, i, phi1, phi2), atol=1e-10
        )
