"""The one episode loop all compiled learners share, and the behaviour-policy evaluator.

`episode_loop` plays learning episodes on a model with the dynamics of
`uavqirl.model.uav.mdp.step_rule` (compiled here with Numba: the environment, the planner and the
kernels share one definition of a step). It is generic over a learner through three
njit-compiled functions passed in:

``explore = begin(hp, episode)``
    the exploration value of an episode (epsilon or tau at that point of the schedule; episodes
    are numbered from 0 over the learner's whole life, so resumed training continues a
    schedule exactly);
``action = select(tables, hp, explore, state, rng)``
    the behaviour policy: draws from ``rng`` (the run's own ``numpy.random.Generator``, whose
    state advances) and returns an action;
``update(tables, hp, state, action, reward, next_state, terminal, bumped)``
    the learning step; ``terminal`` is True when the episode terminated (its next state has
    value 0), False otherwise, truncation included (TD targets bootstrap there).

``tables`` is a tuple of the learner's arrays (updated in place) and ``hp`` a float64 array of
its hyperparameters. A learner has one kernel, a module-level `compiled_kernel` function that
calls `train_loop` (episodes by `episode_loop`, greedy checkpoints on the way, or none with
``every`` = `NO_CHECKPOINTS`) with its own functions and a ``fill_greedy(tables, out)`` that
writes its greedy table, e.g.::

    @compiled_kernel
    def my_kernel(m, tables, hp, rng, fading_rng, first, returns, lengths, reached, every,
                  checkpoints, greedy, cells, trace, trace_rewards):
        return train_loop(m, tables, hp, rng, fading_rng, first, returns, lengths, reached,
                          every, checkpoints, greedy, cells, trace, trace_rewards, my_begin,
                          my_select, my_update, copy_first_table)

(`compiled_kernel` is ``numba.njit(cache=True, nogil=True)`` without Numba's reference-counting
runtime. `train_loop`, `episode_loop` and the functions passed to them are ``inline="always"``:
they are compiled into the thin kernel, so nothing is called indirectly and nothing is
reference-counted per step; the thin wrapper is also what makes Numba's on-disk cache work,
since a cached function may not take functions as arguments but may inline a loop that does.)
``m`` is a `KernelModel`. Rewards the learners see are ``model.reward / model.reward_scale``
(largest rate = 1); the returns written out are in physical units.

Numba's on-disk cache checks only the file of the cached function; `compiled_kernel` adds a
stamp of the files compiled into the kernels (`uavqirl.model.uav.mdp`, `uavqirl.agents.quantum`,
this module), so that editing `step_rule` or a helper recompiles the learners, not stale code.
"""

from __future__ import annotations

import hashlib
import importlib.util
import inspect
import os
import weakref
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple, TypeVar, cast

import numba
import numba.core.options
import numpy as np
from numpy.typing import NDArray

from uavqirl.model.arrays import BoolArray, FloatArray, IntArray
from uavqirl.model.uav.mdp import ACTIONS, Model, StepArrays, step_rule
from uavqirl.model.world.fading import FadingDraws, sampled_step_reward

__all__ = [
    "CHECKPOINT_COLUMNS",
    "N_ACTIONS",
    "collapse",
    "compiled_kernel",
    "copy_first_table",
    "episode_loop",
    "exp_nonpositive",
    "greedy_rollout",
    "greedy_rollout_kernel",
    "inverse_cdf",
    "kernel_model",
    "learning_rate",
    "no_schedule",
    "rollout_table",
    "run_behaviour",
    "schedule_value",
    "train_loop",
    "trajectory_figures",
]

N_ACTIONS = len(ACTIONS)
assert N_ACTIONS == 4  # the samplers below are written out for the paper's four actions

# the model's own transition rule, compiled
_step = cast(Callable[..., tuple[int, float, bool, bool, int, bool, bool]],
             numba.njit(step_rule, inline="always"))

# The kernels allocate nothing, so they run without Numba's reference-counting runtime: with it,
# every array handed between the inlined helpers costs atomic increments and decrements on
# every step (measured: about 4x slower). Results are the same either way. They release the
# GIL (``nogil``): another thread (the tuner's Optuna heartbeat) runs beside a kernel instead of
# waiting for it (measured: the tuner's time outside training per trial, about 37 -> 27 ms).
_KERNEL_OPTIONS: dict[str, Any] = {"nogil": True} | (
    {"_nrt": False} if hasattr(numba.core.options.DefaultOptions, "_nrt") else {}
)

F = TypeVar("F", bound=Callable[..., Any])

# What the kernels compile in besides their own file: Numba's on-disk cache only checks the
# file of the cached function itself, so a change here would otherwise go unseen.
_DEPENDENCIES = tuple(
    str(importlib.util.find_spec(name).origin)  # type: ignore[union-attr]
    for name in ("uavqirl.model.uav.mdp", "uavqirl.model.world.fading", "uavqirl.model.teams.team",
                 "uavqirl.agents.quantum", "uavqirl.agents.kernels")
)


def _fingerprint(paths: tuple[str, ...]) -> str:
    digest = hashlib.sha256()
    for path in paths:
        try:
            digest.update(Path(path).read_bytes())
        except OSError:
            digest.update(path.encode())
    return digest.hexdigest()


def _refresh_if_stale(dispatcher: Any, func: Callable[..., Any]) -> None:
    """Flush a kernel's on-disk cache when a file it depends on changed since it was cached.

    A stamp next to Numba's index holds the fingerprint of `_DEPENDENCIES` and the kernel's
    own file; without one, or with another, the cached machine code is dropped (compiled
    again on first use).
    """
    cache = getattr(dispatcher, "_cache", None)
    folder = getattr(cache, "cache_path", None)
    if cache is None or not folder or not hasattr(cache, "flush"):
        return
    fingerprint = _fingerprint((*_DEPENDENCIES, inspect.getfile(func)))
    stamp = Path(folder) / f"{func.__module__}.{func.__qualname__}.uavqirl-deps"
    try:
        if stamp.read_text(encoding="ascii") == fingerprint:
            return
    except OSError:
        pass
    try:
        cache.flush()
        # Written whole or not at all: another process (a parallel test worker, a sweep's
        # worker) reading it half-written would flush the cache again.
        partial = stamp.with_name(f".{stamp.name}.{os.getpid()}.tmp")
        partial.write_text(fingerprint, encoding="ascii")
        os.replace(partial, stamp)
    except OSError:  # an unwritable cache: Numba will not save to it either
        pass


def compiled_kernel(func: F) -> F:
    """Compile a learner's kernel: ``numba.njit(cache=True, nogil=True)``, strict IEEE, no NRT.

    No fastmath; the GIL is released while it runs. A kernel must not allocate arrays (pass
    every buffer in). Helpers it calls should be ``numba.njit(inline="always")``, like
    `episode_loop`, so that they are compiled into it. Its on-disk cache is dropped whenever
    `uavqirl.model.uav.mdp`, `uavqirl.agents.quantum`, this module or the kernel's own file
    changes.
    """
    dispatcher = numba.njit(cache=True, **_KERNEL_OPTIONS)(func)
    _refresh_if_stale(dispatcher, func)
    return cast(F, dispatcher)


class KernelModel(NamedTuple):
    """The model as the kernels take it (`kernel_model`): C-contiguous arrays of fixed dtypes.

    ``learner`` is what `step_rule` reads with the rewards divided by ``reward_scale`` (the
    rewards the learners see: largest rate = 1); ``physical`` the same in physical units (the
    greedy rollouts' returns). The loops pass these tuples to the compiled `step_rule` whole
    and read their fields by name: a star call ``step_rule(*arrays, ...)`` keeps Numba from
    optimising the arrays' handling (measured: about 10x slower).
    """

    learner: StepArrays
    physical: StepArrays
    reward_field: FloatArray  # (n_cells,) bit/s: the rates summed into ESUTR
    start_cell: int
    start_state: int
    max_steps: int
    reward_scale: float
    fading: FadingDraws  # sampled-fading rewards' draws (empty arrays: expected rewards)


Tables = tuple[Any, ...]
"""A learner's arrays, as its kernel takes them."""


_KERNEL_MODELS: weakref.WeakKeyDictionary[Model, KernelModel] = weakref.WeakKeyDictionary()


def kernel_model(model: Model) -> KernelModel:
    """The model as the kernels take it (`KernelModel`), cached per model.

    A model is immutable, so its tuple is built once (the arrays are private copies) and shared
    by every agent on it.
    """
    cached = _KERNEL_MODELS.get(model)
    if cached is not None:
        return cached

    def own(x: Any) -> Any:
        # Private copies, left writeable although nothing writes to them: Numba's dispatcher
        # types read-only arrays on a slow path (measured: 80 us per call for this tuple).
        return np.array(x, order="C") if isinstance(x, np.ndarray) else x

    physical = StepArrays(*(own(x) for x in model.step_arrays))
    learner = physical._replace(reward=physical.reward / model.reward_scale,
                                failure_reward=physical.failure_reward / model.reward_scale)
    built = KernelModel(learner=learner, physical=physical,
                        reward_field=own(model.reward_field), start_cell=int(model.start),
                        start_state=int(model.initial_state()),
                        max_steps=int(model.max_steps), reward_scale=float(model.reward_scale),
                        fading=FadingDraws(*(own(x) for x in model.fading)))
    _KERNEL_MODELS[model] = built
    return built


# ---------------------------------------------------------------------------------------------
# Helpers shared by the learners
# ---------------------------------------------------------------------------------------------
@numba.njit(inline="always")
def inverse_cdf(w0: float, w1: float, w2: float, w3: float, u: float) -> int:
    """The action a uniform ``u`` in [0, total) falls on, for weights ``w0..w3`` (>= 0).

    The lowest action whose cumulative weight exceeds ``u`` (so ties, and actions of weight 0,
    never win against a lower index). If rounding leaves ``u`` at or above the total, the
    highest action of positive weight is taken. Written with branches: once a policy is
    nearly greedy they are predicted right and the CPU runs ahead into the next step, where a
    branch-free count ``(u >= w0) + (u >= w0 + w1) + ...`` (the same action) made every step
    wait for the draw (measured: Boltzmann exploration 18 % faster with branches, QiRL the
    same).
    """
    if u < w0:
        return 0
    c1 = w0 + w1
    if u < c1:
        return 1
    if u < c1 + w2:
        return 2
    if w3 > 0.0:
        return 3
    return 2 if w2 > 0.0 else (1 if w1 > 0.0 else 0)


# exp on (-inf, 0], inlined: 2^(j/32) for j = 0..31 (rounded) and 2^k for k = -1080..0 (exact)
_EXP2_32THS = np.array([2.0 ** (j / 32) for j in range(32)], dtype=np.float64)
_POW2_NEGATIVE = np.array([2.0 ** k for k in range(-1080, 1)], dtype=np.float64)
_LN2_HI_32 = 6.93147180369123816490e-01 / 32  # fdlibm's split of ln 2: n * hi is exact
_LN2_LO_32 = 1.90821492927058770002e-10 / 32
_ROUNDER = 6755399441055744.0  # 1.5 * 2^52: (x + it) - it rounds x to the nearest integer


@numba.njit(inline="always")
def exp_nonpositive(z: float) -> float:
    """``e^z`` for ``z <= 0`` (the softmax's weights), within 1 ulp, in plain IEEE arithmetic.

    Inlined into the kernel, the four weights of a softmax are computed side by side instead
    of in four libm calls (measured: 1.6x faster Boltzmann exploration), and give the same bits
    on every machine whatever its libm. Method: z = (32 k + j) ln2 / 32 + r with |r| <=
    ln2 / 64 (Cody-Waite), e^r - 1 by a degree-6 polynomial, times 2^(j/32) from a table and
    2^k (exact, subnormal results included). ``e^0`` is exactly 1; below -745.2 (where e^z
    rounds to 0), and for -inf and NaN, 0; positive z falls back to ``np.exp``.
    """
    if not z >= -745.2:
        return 0.0
    if z > 0.0:
        return float(np.exp(z))
    nf = (z * (1.0 / _LN2_HI_32) + _ROUNDER) - _ROUNDER  # nearest integer to 32 z / ln 2
    n = int(nf)
    r = (z - nf * _LN2_HI_32) - nf * _LN2_LO_32
    r2 = r * r
    em1 = r + r2 * ((0.5 + r * (1.0 / 6.0))
                    + r2 * ((1.0 / 24.0 + r * (1.0 / 120.0)) + r2 * (1.0 / 720.0)))
    t = _EXP2_32THS[n & 31]
    value: float = (t + t * em1) * _POW2_NEGATIVE[(n >> 5) + 1080]
    return value


@numba.njit(inline="always")
def collapse(weights: NDArray[np.float64], state: int, u: float) -> int:
    """Sample an action from the row ``weights[state]`` (4 weights) with a uniform ``u``.

    QiRL's "collapse" of its action superposition: `inverse_cdf` over the row.
    """
    return inverse_cdf(weights[state, 0], weights[state, 1], weights[state, 2],
                       weights[state, 3], u)


@numba.njit(inline="always")
def greedy_action(table: NDArray[np.float64], state: int) -> int:
    """Argmax of ``table[state]``, ties to the lowest action."""
    best = 0
    v = table[state, 0]
    for j in range(1, N_ACTIONS):
        if table[state, j] > v:
            v = table[state, j]
            best = j
    return best


@numba.njit(inline="always")
def learning_rate(alpha: float, robbins_monro: float, omega: float, visits: int) -> float:
    """``alpha`` (constant) or ``alpha / (1 + n)^omega`` (Robbins-Monro, n earlier visits)."""
    if robbins_monro == 0.0:
        return alpha
    rate: float = alpha / (1.0 + visits) ** omega
    return rate


@numba.njit(inline="always")
def schedule_value(initial: float, final: float, anneal_episodes: float, exponential: float,
                   episode: int) -> float:
    """An annealed exploration value at ``episode`` (0-based, absolute).

    Linear: ``initial + (final - initial) f``; exponential: ``initial (final / initial)^f``;
    ``f = min(episode / anneal_episodes, 1)``, so it reaches ``final`` at ``anneal_episodes``.
    """
    f = episode / anneal_episodes
    if f >= 1.0:
        return final
    if exponential != 0.0:
        value: float = initial * (final / initial) ** f
        return value
    return initial + (final - initial) * f


@numba.njit(inline="always")
def no_schedule(hp: NDArray[np.float64], episode: int) -> float:
    """The ``begin`` of a learner without an exploration schedule."""
    return 0.0


# ---------------------------------------------------------------------------------------------
# The episode loop
# ---------------------------------------------------------------------------------------------
@numba.njit(inline="always")
def episode_loop(
    m: KernelModel, tables: Tables, hp: FloatArray, rng: np.random.Generator,
    fading_rng: np.random.Generator, first_episode: int, returns: FloatArray, lengths: IntArray,
    reached: BoolArray,
    trace: IntArray, trace_rewards: FloatArray, begin: Callable[..., float],
    select: Callable[..., int], update: Callable[..., None],
) -> None:
    """Play ``len(returns)`` learning episodes (see the module docstring).

    Writes each episode's return (physical units), length and arrival flag; where ``trace``
    has rows, records the first episode's steps (``TRACE_COLUMNS`` of `uavqirl.agents.base`)
    and the rewards the learner saw.

    With sampled-fading rewards (``m.fading.sampled``) every step draws the users' fading from
    ``fading_rng`` (`uavqirl.model.world.fading.sampled_step_reward` at the new cell, rebounds,
    arrivals and failures included), and a step into a cell that is neither a rebound nor the
    episode's end earns that instantaneous sum rate instead of the cell's expected one;
    ``rng`` (the actions) is untouched by it. Otherwise ``fading_rng`` is not drawn from.
    """
    tracing = trace.shape[0] > 0
    for e in range(returns.shape[0]):
        explore = begin(hp, first_episode + e)
        cell = m.start_cell
        state = m.start_state
        left = m.max_steps
        total = 0.0
        n = 0
        while True:
            a = select(tables, hp, explore, state, rng)
            nc, r, term, trunc, s2, bump, arrived = _step(m.learner, cell, left, a)
            if m.fading.sampled:  # every step draws; a move into a cell earns what it drew
                r, _ = sampled_step_reward(m.fading, nc, fading_rng, r, bump, term,
                                           m.reward_scale)
            update(tables, hp, state, a, r, s2, term, bump)
            total += r
            if tracing and e == 0:
                trace[n, 0] = cell
                trace[n, 1] = left
                trace[n, 2] = state
                trace[n, 3] = a
                trace[n, 4] = nc
                trace[n, 5] = s2
                trace[n, 6] = term
                trace[n, 7] = trunc
                trace[n, 8] = bump
                trace_rewards[n] = r
            n += 1
            if term or trunc:
                reached[e] = arrived
                break
            cell = nc
            state = s2
            left -= 1
        returns[e] = total * m.reward_scale  # physical units
        lengths[e] = n


@compiled_kernel
def run_behaviour(
    m: KernelModel, probabilities: FloatArray, rng: np.random.Generator, returns: FloatArray,
    lengths: IntArray, reached: BoolArray, rebounds: IntArray, rate_sums: FloatArray,
) -> None:
    """Play episodes with a fixed behaviour policy (no learning): one uniform draw per step.

    ``probabilities`` is (n_states, 4). Writes per episode the return (physical units), the
    length, the arrival flag, the number of rebounds and the sum of the rates of the cells
    entered (problem (3)'s numerator where the episode arrives with no rebound).
    """
    field = m.reward_field
    for e in range(returns.shape[0]):
        cell = m.start_cell
        state = m.start_state
        left = m.max_steps
        total = 0.0
        rates = 0.0
        n = 0
        bumps = 0
        while True:
            a = collapse(probabilities, state, rng.random())
            nc, r, term, trunc, s2, bump, arrived = _step(m.learner, cell, left, a)
            total += r
            rates += field[nc]
            bumps += bump
            n += 1
            if term or trunc:
                reached[e] = arrived
                break
            cell = nc
            state = s2
            left -= 1
        returns[e] = total * m.reward_scale  # physical units
        lengths[e] = n
        rebounds[e] = bumps
        rate_sums[e] = rates


# ---------------------------------------------------------------------------------------------
# Greedy rollouts and training with checkpoints
# ---------------------------------------------------------------------------------------------
CHECKPOINT_COLUMNS = ("episode", "return", "reached", "rebounds", "rate_sum", "steps")
"""The columns of the checkpoint rows `train_loop` writes (all float64)."""


class RolloutFigures(NamedTuple):
    """What a compiled greedy rollout gives (`greedy_rollout`, `rollout_table`)."""

    steps: int
    total_return: float  # physical units
    reached: bool
    rebounds: int
    rate_sum: float  # the rates of the cells entered, summed in flight order


@numba.njit(inline="always")
def greedy_rollout(m: KernelModel, table: FloatArray, cells: IntArray
                   ) -> tuple[int, float, bool, int, float]:
    """`uavqirl.model.uav.mdp.greedy_rollout`, compiled: the same steps and the same sums, bitwise.

    Steps ``m.physical`` (physical rewards). Writes the cells visited, the start included, into
    ``cells`` (length >= max_steps + 1). Returns the fields of `RolloutFigures`. The action is
    ``np.argmax`` of the state's row of ``table``: the first maximum, or the first NaN where
    there is one.
    """
    field = m.reward_field
    cell = m.start_cell
    state = m.start_state
    left = m.max_steps
    total = 0.0
    rates = 0.0
    rebounds = 0
    n = 0
    cells[0] = cell
    while True:
        a = 0
        best = table[state, 0]
        if best == best:  # np.argmax: a NaN wins, the first one
            for j in range(1, 4):
                x = table[state, j]
                if x != x:
                    a = j
                    break
                if x > best:
                    best = x
                    a = j
        nc, r, term, trunc, s2, bump, arrived = _step(m.physical, cell, left, a)
        total += r
        rates += field[nc]
        rebounds += bump
        n += 1
        cells[n] = nc
        if term or trunc:
            return n, total, arrived, rebounds, rates
        cell = nc
        state = s2
        left -= 1


@compiled_kernel
def greedy_rollout_kernel(m: KernelModel, table: FloatArray, cells: IntArray
                          ) -> tuple[int, float, bool, int, float]:
    """`greedy_rollout` as a kernel of its own (for tables computed in Python)."""
    return greedy_rollout(m, table, cells)


def rollout_table(model: Model, table: FloatArray, cells: IntArray) -> RolloutFigures:
    """`greedy_rollout_kernel` of a greedy table computed in Python, on ``model``.

    The table is made C-contiguous float64 and its shape checked first (the compiled loop
    checks no index). ``cells`` needs ``max_steps + 1`` entries.
    """
    table = np.ascontiguousarray(table, dtype=np.float64)
    if table.shape != (model.n_states, N_ACTIONS):
        raise ValueError(f"a greedy table of shape {table.shape}: the model has "
                         f"{model.n_states} states of {N_ACTIONS} actions")
    return RolloutFigures(*greedy_rollout_kernel(kernel_model(model), table, cells))


NO_CHECKPOINTS = -1
"""``every`` of a `train_loop` call that only learns: no checkpoint, no greedy rollout."""


@numba.njit(inline="always")
def train_loop(
    m: KernelModel, tables: Tables, hp: FloatArray, rng: np.random.Generator,
    fading_rng: np.random.Generator, first_episode: int, returns: FloatArray, lengths: IntArray,
    reached: BoolArray,
    every: int, checkpoints: FloatArray, greedy: FloatArray, cells: IntArray,
    trace: IntArray, trace_rewards: FloatArray, begin: Callable[..., float],
    select: Callable[..., int], update: Callable[..., None],
    fill_greedy: Callable[..., None],
) -> int:
    """Learn ``len(returns)`` episodes; returns the number of checkpoint rows written.

    The episodes are played by `episode_loop`, and the greedy policy is measured on the way. A
    checkpoint is taken whenever the episodes done over the learner's life reach a multiple
    of ``every`` and after the last episode (``every`` = 0: after the last episode only; none
    when there are no episodes): ``fill_greedy(tables, greedy)`` writes the learner's greedy
    table into ``greedy`` (n_states, 4), `greedy_rollout_kernel` plays it (called, not inlined:
    one compiled rollout serves every learner, which keeps each learner's kernel smaller and
    quicker to compile), and a row of
    `CHECKPOINT_COLUMNS` goes into ``checkpoints``; ``cells`` holds the last rollout's cells.
    ``every`` = `NO_CHECKPOINTS` (< 0) learns only, in one `episode_loop` call (``checkpoints``,
    ``greedy`` and ``cells`` may then be empty): a learner's plain learning and its training
    share this one loop, so it has one compiled kernel. The episodes are played in the same
    order with the same draws as one `episode_loop` call, so the results are bitwise those of
    learning in chunks and measuring in between. ``trace`` and ``trace_rewards`` must be empty
    (0 rows) unless ``every`` < 0: each chunk would trace its first episode.
    """
    n = returns.shape[0]
    done = 0
    c = 0
    while done < n:
        chunk = n - done
        if every > 0:
            chunk = min(chunk, every - (first_episode + done) % every)
        stop = done + chunk
        episode_loop(m, tables, hp, rng, fading_rng, first_episode + done, returns[done:stop],
                     lengths[done:stop], reached[done:stop], trace, trace_rewards, begin,
                     select, update)
        done = stop
        if every >= 0 and (every == 0 or (first_episode + done) % every == 0 or done == n):
            fill_greedy(tables, greedy)
            steps, total, arrived, rebounds, rates = greedy_rollout_kernel(m, greedy, cells)
            checkpoints[c, 0] = first_episode + done
            checkpoints[c, 1] = total
            checkpoints[c, 2] = 1.0 if arrived else 0.0
            checkpoints[c, 3] = rebounds
            checkpoints[c, 4] = rates
            checkpoints[c, 5] = steps
            c += 1
    return c


@numba.njit(inline="always")
def copy_first_table(tables: Tables, out: FloatArray) -> None:
    """The ``fill_greedy`` of a learner whose greedy table is its first table (``tables[0]``)."""
    src = tables[0]
    for s in range(out.shape[0]):
        for j in range(out.shape[1]):
            out[s, j] = src[s, j]


@compiled_kernel
def trajectory_figures(user_rates: FloatArray, n2: int, cells: IntArray, pairs: IntArray,
                       sums: FloatArray) -> None:
    """What a run's record keeps of its greedy trajectory, in one compiled pass.

    ``cells``: flat cells ``ix * n2 + iy``, the start first; ``user_rates``: (n_cells, K),
    each user's rate over each cell. Writes ``pairs[t] = (ix, iy)`` for every cell and
    ``sums[k]``, user k's rates summed over the cells entered (the start excluded), in step
    order.
    """
    for k in range(sums.shape[0]):
        sums[k] = 0.0
    for t in range(cells.shape[0]):
        c = cells[t]
        pairs[t, 0] = c // n2
        pairs[t, 1] = c % n2
        if t > 0:
            for k in range(sums.shape[0]):
                sums[k] += user_rates[c, k]
