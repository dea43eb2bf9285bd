"""QiRL (paper, Algorithm 1) in its exp form and in its exact Grover (unitary) form.

Both forms share the value update and the reinforcement signal (`qirl_signal`) and differ only
in how they store and reinforce the action distribution of a state: a probability vector
multiplied by a factor (`qirl_reinforce`), or complex amplitudes moved by one Grover operator
(`grover_reinforce`).
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import Any, ClassVar, NamedTuple

import numba
import numpy as np
from numpy.typing import NDArray

from uavqirl.agents.base import (
    Hyperparameter,
    KernelAgent,
    register_algorithm,
)
from uavqirl.agents.hyperparameters import GAMMA_SEARCH, Search
from uavqirl.agents.kernels import (
    N_ACTIONS,
    KernelModel,
    collapse,
    compiled_kernel,
    copy_first_table,
    inverse_cdf,
    learning_rate,
    no_schedule,
    train_loop,
)
from uavqirl.agents.quantum import (
    grover_apply_nb,
    grover_phases_nb,
    reachable_interval_nb,
    target_probability_nb,
)
from uavqirl.model.arrays import BoolArray, FloatArray, IntArray
from uavqirl.model.uav.mdp import Model

__all__ = ["QIRL_HYPERPARAMETERS", "GroverTables", "QiRL", "QiRLGrover", "QiRLTables",
           "qirl_reinforce", "qirl_select", "qirl_signal", "qirl_update"]

QIRL_HYPERPARAMETERS: tuple[Hyperparameter, ...] = (
    # Defaults from the fair tuning on random layouts, never the presets (docs/learners.md,
    # "How the defaults were chosen"; benchmarks/tuning.py, benchmarks/tuning_record.json):
    # alpha = 0.000158, k = 0.01, gamma = 0.95, the best of 27 by the stated objective.
    Hyperparameter("alpha", 0.000158, "float", low=0.0, high=1.0, low_inclusive=False,
                   doc="learning rate of the TD(0) value update, eq. (7) (its initial value "
                       "under robbins-monro)", search=Search(1e-5, 0.1)),
    Hyperparameter("alpha_schedule", "constant", "choice",
                   choices=("constant", "robbins-monro"),
                   doc="constant alpha, or alpha / (1 + n(s))^omega with n(s) the earlier "
                       "visits of s (Proposition 2: sum alpha = inf, sum alpha^2 < inf)"),
    Hyperparameter("omega", 0.8, "float", low=0.5, high=1.0, low_inclusive=False,
                   doc="exponent of the robbins-monro learning rate"),
    Hyperparameter("gamma", 0.95, "float", low=0.0, high=1.0,
                   doc="discount factor (the paper: 1; the tuned default discounts, see "
                       "docs/learners.md)", search=GAMMA_SEARCH),
    Hyperparameter("k", 0.01, "float", low=0.0, low_inclusive=False,
                   doc="reinforcement strength: the chosen action's probability is "
                       "multiplied by exp(+-k |R + gamma V(s')|) (R in units of the largest "
                       "rate)", search=Search(1e-3, 1.0)),
)

SMALLEST_NORMAL = float(np.finfo(np.float64).tiny)
"""2^-1022: probabilities below it are stored as 0 (`qirl_reinforce`)."""

# positions in the kernels' hyperparameter array
_ALPHA, _GAMMA, _K, _OMEGA, _RM = 0, 1, 2, 3, 4


class QiRLTables(NamedTuple):
    """`QiRL`'s arrays as its kernel takes them (updated in place)."""

    probabilities: FloatArray  # (n_states, 4)
    value: FloatArray  # (n_states,)
    visits: IntArray  # (n_states,)


class GroverTables(NamedTuple):
    """`QiRLGrover`'s arrays as its kernel takes them (updated in place)."""

    amp_re: FloatArray  # (n_states, 4)
    amp_im: FloatArray  # (n_states, 4)
    value: FloatArray  # (n_states,)
    visits: IntArray  # (n_states,)
    counters: IntArray  # [updates, clipped updates]
    rec_sa: IntArray  # (record, 2): state, action of the first updates
    rec_phases: FloatArray  # (record, 2): their phi1, phi2


def _qirl_hp(params: dict[str, Any]) -> NDArray[np.float64]:
    return np.array([params["alpha"], params["gamma"], params["k"], params["omega"],
                     1.0 if params["alpha_schedule"] == "robbins-monro" else 0.0],
                    dtype=np.float64)


# ---------------------------------------------------------------------------------------------
# Compiled pieces
# ---------------------------------------------------------------------------------------------
@numba.njit(inline="always")
def qirl_signal(
    value: FloatArray, visits: IntArray, hp: FloatArray, s: int, r: float, s2: int,
    terminal: bool, bumped: bool,
) -> float:
    """TD(0) update of V(s) (eq. 7) and the signed exponent x of the reinforcement factor.

    ``V(s) += alpha_n [R + gamma V(s') - V(s)]`` with V(s') = 0 where the episode terminated;
    then ``x = sign k |R + gamma V(s')|``, the TD target of that update, with V(s') read after
    the update (Algorithm 1's order, so a rebound, s' = s, sees the new V(s)) and ``sign = -1``
    if the move was a rebound or V(s) decreased, ``+1`` otherwise (V unchanged counts as not
    decreased). With gamma = 1 (the paper's) the target is Algorithm 1's ``R + V(s')``.
    """
    n = visits[s]
    visits[s] = n + 1
    alpha = learning_rate(hp[_ALPHA], hp[_RM], hp[_OMEGA], n)
    v_old = value[s]
    v_next = 0.0 if terminal else value[s2]
    value[s] = v_old + alpha * (r + hp[_GAMMA] * v_next - v_old)
    # the TD target; gamma = 1 gives the same bits as R + V(s') did (1.0 * v == v exactly)
    signal = r + (0.0 if terminal else hp[_GAMMA] * value[s2])
    x: float = hp[_K] * abs(signal)
    if bumped or value[s] < v_old:
        x = -x
    return x


@numba.njit(inline="always")
def qirl_reinforce(prob: FloatArray, s: int, a: int, x: float) -> None:
    """Multiply ``prob[s, a]`` by ``e^x`` and renormalise the row, without overflow or 0/0.

    With p = prob[s, a] and q the others' sum (summed, not 1 - p, so that probabilities far
    below the rounding of 1 keep shrinking as they should): for x > 0, ``p' = p / D`` and the
    others times ``e^{-x} / D``, ``D = p + q e^{-x}``; for x <= 0, ``p' = p e^x / D`` and the
    others times ``1 / D``, ``D = p e^x + q`` (the plain product ``p e^x`` renormalised,
    written so that no exponential exceeds 1 and no denominator vanishes); then the row is
    divided by its sum, which keeps it on the simplex to rounding however many updates it
    takes. A row with p = 0 or q = 0 is a fixed point of every factor and is left as it is.

    A probability that falls below `SMALLEST_NORMAL` (2^-1022, about 2.2e-308) becomes 0: a
    collapse draws one uniform of 53 bits, so such an action could be drawn only by the one
    draw u = 0 when it is action 0 (odds 2^-53 a step), and arithmetic on subnormal numbers is
    10 to 100 times slower on common CPUs: without this floor, rows whose unrewarded actions
    drift down through the subnormal range slowed the default QiRL 3x. The factors of later
    updates cannot bring such a probability back in practice: from 2^-1022 that takes a
    product of factors of e^708.
    """
    p = prob[s, a]
    q = 0.0
    for j in range(N_ACTIONS):
        if j != a:
            q += prob[s, j]
    if p == 0.0 or q == 0.0:
        return
    if x > 0.0:
        e = np.exp(-x)
        d = p + q * e
        chosen = p / d
        others = e / d
    else:
        e = np.exp(x)
        d = p * e + q
        chosen = p * e / d
        others = 1.0 / d
    total = 0.0
    for j in range(N_ACTIONS):
        v = chosen if j == a else prob[s, j] * others
        prob[s, j] = v
        total += v
    for j in range(N_ACTIONS):
        v = prob[s, j] / total
        prob[s, j] = v if v >= SMALLEST_NORMAL else 0.0


@numba.njit(inline="always")
def _qirl_select(
    tables: QiRLTables, hp: FloatArray, explore: float, s: int, rng: np.random.Generator
) -> int:
    return collapse(tables.probabilities, s, rng.random())


@numba.njit(inline="always")
def _qirl_update(
    tables: QiRLTables, hp: FloatArray, s: int, a: int, r: float, s2: int, terminal: bool,
    bumped: bool,
) -> None:
    x = qirl_signal(tables.value, tables.visits, hp, s, r, s2, terminal, bumped)
    qirl_reinforce(tables.probabilities, s, a, x)


qirl_select = _qirl_select
"""QiRL's ``select`` (collapse of the state's row), for loops other than `train_loop`."""
qirl_update = _qirl_update
"""QiRL's ``update`` (TD(0) of V, then the reinforcement of the action), likewise."""


@compiled_kernel
def qirl_kernel(
    m: KernelModel, tables: QiRLTables, hp: FloatArray, rng: np.random.Generator,
    fading_rng: np.random.Generator, first: int,
    returns: FloatArray, lengths: IntArray, reached: BoolArray, every: int,
    checkpoints: FloatArray, greedy: FloatArray, cells: IntArray, trace: IntArray,
    trace_rewards: FloatArray,
) -> int:
    """QiRL (exp form): `train_loop` with collapse, `qirl_reinforce`; greedy: the probabilities."""
    return train_loop(m, tables, hp, rng, fading_rng, first, returns, lengths, reached,
                      every, checkpoints, greedy, cells, trace, trace_rewards, no_schedule,
                      _qirl_select, _qirl_update, copy_first_table)


@numba.njit(inline="always")
def _grover_select(
    tables: GroverTables, hp: FloatArray, explore: float, s: int, rng: np.random.Generator
) -> int:
    re, im = tables.amp_re, tables.amp_im
    return inverse_cdf(re[s, 0] * re[s, 0] + im[s, 0] * im[s, 0],
                       re[s, 1] * re[s, 1] + im[s, 1] * im[s, 1],
                       re[s, 2] * re[s, 2] + im[s, 2] * im[s, 2],
                       re[s, 3] * re[s, 3] + im[s, 3] * im[s, 3], rng.random())


@numba.njit(inline="always")
def grover_reinforce(
    re: FloatArray, im: FloatArray, counters: IntArray, rec_sa: IntArray,
    rec_phases: FloatArray, s: int, a: int, x: float,
) -> None:
    """One Grover operator on state s's amplitudes, aimed at the exp form's target.

    The target is ``target_probability(p, x)`` (what `qirl_reinforce` would give); the phases
    are `grover_phases_nb`'s, applied by `grover_apply_nb` (Proposition 1). A target outside
    what one G can reach is clipped to the nearest reachable probability (counted in
    ``counters[1]``; ``counters[0]`` counts the updates). The first ``len(rec_sa)`` updates
    are recorded as (state, action) and (phi1, phi2).
    """
    norm2 = 0.0
    for j in range(N_ACTIONS):
        norm2 += re[s, j] * re[s, j] + im[s, j] * im[s, j]
    p = (re[s, a] * re[s, a] + im[s, a] * im[s, a]) / norm2
    t = target_probability_nb(p, x)
    lo, hi = reachable_interval_nb(p)
    if t < lo or t > hi:
        counters[1] += 1
    phi1, phi2 = grover_phases_nb(p, t)
    grover_apply_nb(re[s], im[s], a, phi1, phi2)
    k = counters[0]
    if k < rec_sa.shape[0]:
        rec_sa[k, 0] = s
        rec_sa[k, 1] = a
        rec_phases[k, 0] = phi1
        rec_phases[k, 1] = phi2
    counters[0] = k + 1


@numba.njit(inline="always")
def _grover_update(
    tables: GroverTables, hp: FloatArray, s: int, a: int, r: float, s2: int, terminal: bool,
    bumped: bool,
) -> None:
    x = qirl_signal(tables.value, tables.visits, hp, s, r, s2, terminal, bumped)
    grover_reinforce(tables.amp_re, tables.amp_im, tables.counters, tables.rec_sa,
                     tables.rec_phases, s, a, x)


@numba.njit(inline="always")
def _grover_greedy(tables: GroverTables, out: FloatArray) -> None:
    re, im = tables.amp_re, tables.amp_im
    for s in range(out.shape[0]):
        for j in range(out.shape[1]):
            out[s, j] = re[s, j] * re[s, j] + im[s, j] * im[s, j]


@compiled_kernel
def qirl_grover_kernel(
    m: KernelModel, tables: GroverTables, hp: FloatArray, rng: np.random.Generator,
    fading_rng: np.random.Generator, first: int,
    returns: FloatArray, lengths: IntArray, reached: BoolArray, every: int,
    checkpoints: FloatArray, greedy: FloatArray, cells: IntArray, trace: IntArray,
    trace_rewards: FloatArray,
) -> int:
    """QiRL (Grover form): `train_loop` with `grover_reinforce` (greedy table: |h|^2)."""
    return train_loop(m, tables, hp, rng, fading_rng, first, returns, lengths, reached,
                      every, checkpoints, greedy, cells, trace, trace_rewards, no_schedule,
                      _grover_select, _grover_update, _grover_greedy)


# ---------------------------------------------------------------------------------------------
# The agents
# ---------------------------------------------------------------------------------------------
_SIGN_RULE_DOC = """
    Reinforcement sign (our rule). Algorithm 1 multiplies the chosen action's probability by
    ``exp(k [R + V(s')])`` with k < 0 after a "bad" move (a rebound, or V(s) decreased) and
    k > 0 otherwise. That assumes R + V(s') >= 0: with negative signals (a negative
    ``rewards.boundary``, or values that turn negative) the product would raise a bad action
    and lower a good one. We use ``exp(sign * k * |R + gamma V(s')|)``, sign = -1 for bad and
    +1 otherwise, k > 0 the hyperparameter: a bad event never raises the chosen action's
    probability and a good one never lowers it. ``R + gamma V(s')`` is the TD target of the
    value update; with the paper's gamma = 1 it is Algorithm 1's ``R + V(s')``, and where it is
    >= 0 this is the paper's rule. V(s') is 0 where the episode terminated (arrival, or
    ``arrive``'s mission failure) and is read after the update of V(s); at truncation it
    bootstraps.
"""


class _QiRLBase(KernelAgent):
    hyperparameters = QIRL_HYPERPARAMETERS
    count_tables: ClassVar[tuple[str, ...]] = ("visits",)
    # The paper: gamma = 1 (Section III, Algorithm 1's input) and a constant alpha (Algorithm 1
    # takes one alpha); it gives no alpha or k, so they keep the tuned defaults.
    paper_hyperparameters: ClassVar[Mapping[str, Any]] = MappingProxyType(
        {"gamma": 1.0, "alpha_schedule": "constant"})

    def _hp(self) -> FloatArray:
        return _qirl_hp(self.params)


@register_algorithm
class QiRL(_QiRLBase):  # noqa: D101 (its __doc__ is composed: the sign rule is shared)
    __doc__ = """QiRL, Algorithm 1 of the paper (exp form): collapse and a reinforcement factor.

    Per state a probability vector over the 4 actions (initially 1/4 each) and a value V(s)
    (initially 0). Each step draws one uniform number and takes the action at which it falls
    in the cumulative distribution ("collapse"; ties to the lowest index); then TD(0)
    ``V(s) += alpha [R + gamma V(s') - V(s)]`` and the chosen action's probability is
    multiplied by the reinforcement factor and the row renormalised (`qirl_reinforce`, in a
    form that never overflows). Rewards are in units of the largest cell rate. An action
    reinforced against again and again has its probability driven down geometrically; below
    2^-1022 (the smallest normal double) it is stored as an exact 0, and from then on it is
    never sampled, as the paper's product would have it in floating point too.
    """ + _SIGN_RULE_DOC + """
    Tables: ``probabilities`` (n_states, 4), ``value`` (n_states,), ``visits`` (n_states,).
    Parameters: see `Agent`; hyperparameters `QIRL_HYPERPARAMETERS`.
    """

    name = "qirl"
    label = "QiRL"
    colour = "#0072B2"
    summary = "QiRL, Algorithm 1 (collapse sampling, exp reinforcement factor)"
    _kernel = staticmethod(qirl_kernel)

    def _initial_tables(self) -> dict[str, NDArray[Any]]:
        s = self.model.n_states
        return {"probabilities": np.full((s, N_ACTIONS), 1.0 / N_ACTIONS),
                "value": np.zeros(s), "visits": np.zeros(s, dtype=np.int64)}

    def _kernel_tables(self) -> QiRLTables:
        t = self._tables
        return QiRLTables(t["probabilities"], t["value"], t["visits"])


    def greedy_table(self) -> FloatArray:
        """The collapse probabilities."""
        return self._tables["probabilities"].copy()

    def behaviour_probabilities(self) -> FloatArray:
        """The collapse probabilities (the policy QiRL samples from)."""
        return self._tables["probabilities"].copy()


@register_algorithm
class QiRLGrover(_QiRLBase):  # noqa: D101 (its __doc__ is composed: the sign rule is shared)
    __doc__ = """QiRL, exact Grover form: complex amplitudes, one unitary G = U_A U_a per update.

    Per state 4 complex amplitudes (initially 1/2 each, real) and a value V(s). Actions are
    sampled from |h|^2 (collapse, as in `QiRL`) and V(s) is updated as in `QiRL`. Instead of
    multiplying a probability, each update computes the exp form's target for the chosen
    action, ``t = p e^x / (p e^x + 1 - p)`` (`uavqirl.agents.quantum.target_probability`), and
    applies ONE Grover operator with flexible phases ``(phi1, phi2) = grover_phases(p, t)`` to the
    amplitudes (Proposition 1, in closed form). Where t is reachable by one G this reproduces
    the exp form on every action exactly (to rounding). Where it is not (from p = 0.01 one G
    reaches at most about 0.088; see `uavqirl.agents.quantum.reachable_interval`), the update goes
    to the nearest reachable probability, a smaller step than the exp form's;
    ``clipped_updates`` counts those updates. Nothing is renormalised: G is unitary.
    Another difference lies at the edge of float64: once the chosen probability rounds to 1
    (the others together below about 1e-16), G is -I (phases 0, 0) and the others stop
    shrinking, whereas the exp form keeps multiplying them down.
    """ + _SIGN_RULE_DOC + """
    Tables: ``amp_re``, ``amp_im`` (n_states, 4), ``value``, ``visits`` (n_states,),
    ``counters`` ([updates, clipped updates]).

    Parameters
    ----------
    model, hyperparameters, rng:
        See `Agent`; hyperparameters `QIRL_HYPERPARAMETERS`.
    record:
        Record (state, action, phi1, phi2) of the first ``record`` updates of the agent's
        life (see `recorded`), so that they can be replayed through explicit matrices.
    """

    name = "qirl-grover"
    label = "QiRL (Grover)"
    colour = "#56B4E9"
    summary = "QiRL, exact Grover form (one flexible-phase Grover operator per update)"
    _kernel = staticmethod(qirl_grover_kernel)
    count_tables: ClassVar[tuple[str, ...]] = ("visits", "counters")  # [updates, clipped]

    def __init__(self, model: Model, hyperparameters: Mapping[str, Any] | None,
                 rng: np.random.Generator, record: int = 0, *,
                 fading_rng: np.random.Generator | None = None) -> None:
        if isinstance(record, bool) or not isinstance(record, int) or record < 0:
            raise ValueError(f"record = {record!r}: must be an integer >= 0")
        self._rec_sa = np.zeros((record, 2), dtype=np.int64)
        self._rec_phases = np.zeros((record, 2), dtype=np.float64)
        super().__init__(model, hyperparameters, rng, fading_rng=fading_rng)

    def _initial_tables(self) -> dict[str, NDArray[Any]]:
        s = self.model.n_states
        return {"amp_re": np.full((s, N_ACTIONS), 0.5), "amp_im": np.zeros((s, N_ACTIONS)),
                "value": np.zeros(s), "visits": np.zeros(s, dtype=np.int64),
                "counters": np.zeros(2, dtype=np.int64)}

    def _kernel_tables(self) -> GroverTables:
        t = self._tables
        return GroverTables(t["amp_re"], t["amp_im"], t["value"], t["visits"], t["counters"],
                            self._rec_sa, self._rec_phases)


    @property
    def amplitudes(self) -> NDArray[np.complex128]:
        """The amplitudes h (n_states, 4), complex."""
        amplitudes: NDArray[np.complex128] = self._tables["amp_re"] + 1j * self._tables["amp_im"]
        return amplitudes

    @property
    def clipped_updates(self) -> int:
        """Updates whose exp-form target one Grover operator could not reach."""
        return int(self._tables["counters"][1])

    @property
    def updates(self) -> int:
        """Updates so far."""
        return int(self._tables["counters"][0])

    def recorded(self) -> tuple[IntArray, IntArray, FloatArray, FloatArray]:
        """(states, actions, phi1, phi2) of the first updates (as many as were recorded)."""
        n = min(self.updates, self._rec_sa.shape[0])
        return (self._rec_sa[:n, 0].copy(), self._rec_sa[:n, 1].copy(),
                self._rec_phases[:n, 0].copy(), self._rec_phases[:n, 1].copy())

    def greedy_table(self) -> FloatArray:
        """The probabilities |h|^2."""
        re, im = self._tables["amp_re"], self._tables["amp_im"]
        return np.asarray(re * re + im * im, dtype=np.float64)

    def behaviour_probabilities(self) -> FloatArray:
        """|h|^2 per state, normalised (the norm drifts by rounding only)."""
        w = self.greedy_table()
        return np.asarray(w / w.sum(axis=1, keepdims=True), dtype=np.float64)
