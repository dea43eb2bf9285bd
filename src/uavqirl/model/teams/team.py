"""Several UAVs on one grid: the team's joint step, its one definition.

A team is built from one single-UAV `uavqirl.model.uav.mdp.Model` per UAV (`build_model` of the
scenario with that UAV's start and destination, `Scenario.uav_scenario`), so each UAV's moves,
rebounds at the edge (or at a blocked cell), arrivals and fewest steps home are the arrays of
the one single-UAV definition. What the team adds is `team_step`, a plain function over
`TeamArrays` that the environment (`uavqirl.model.teams.team_env`), the exact two-UAV planner
(`uavqirl.model.planners.team_planning`) and the team learners (`uavqirl.agents.team`) all run,
compiled
with Numba (`team_step_nb`).

One joint step, every flying UAV j with action a_j and target t_j = ``next_cell[j, c_j, a_j]``:

1. j rebounds (stays) if its own move rebounds (``bumped[j, c_j, a_j]``: out of the area or
   into a blocked cell).
2. Then, in rounds until nothing changes, each round decided for all UAVs at once: a moving UAV
   rebounds if its target is the target of another moving UAV (both rebound), or the cell of a
   flying UAV that stays, or if it and another moving UAV would swap cells. Arrived and failed
   UAVs occupy no cell. A collision rebound is a rebound like any other.
3. A moving UAV whose new cell is its destination arrives.
4. Under ``arrive``, a UAV that has not arrived and whose destination is now farther than the
   steps left fails (and stops flying).
5. The serving UAVs are those that moved and neither arrived nor failed. Each user associates
   with the serving UAV at whose new cell its expected rate (``Scenario.user_rate_field``) is
   highest, ties to the lower index; with no serving UAV it is not served.
6. Rewards per UAV: arrival the bonus ``destination_factor * max R``; a rebound
   ``rewards.boundary``; a failure ``-bonus`` (instead of the step's other reward); a serving
   UAV the rates of its users at its new cell, summed over all users in the order of R's sum
   (`served_rate`; the others counted as 0), so that a UAV serving every user earns R(s')
   bit for bit. The team reward is the sum over the flying UAVs, in index order.

Under ``arrive`` each UAV has its own homebound flag (``steps_left - d_j(cell) <= 1`` after the
step), its state ``cell + homebound * N1 N2`` as in the single-UAV MDP. The episode has one
clock: when the steps run out, the UAVs still flying are truncated. With one UAV this is the
single-UAV step (`uavqirl.model.uav.mdp.step_rule`) exactly.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, NamedTuple, cast

import numba
import numpy as np
from numpy.typing import NDArray

from uavqirl.model.arrays import BoolArray, FloatArray, IntArray
from uavqirl.model.scenarios.scenario import ScenarioLike, as_scenario
from uavqirl.model.uav.mdp import HOMEBOUND_SLACK, Model, build_model, resolve_formulation
from uavqirl.model.world.fading import NO_FADING_DRAWS, FadingDraws, draw_link, link_rate

__all__ = [
    "ARRIVED",
    "FAILED",
    "FLYING",
    "OBSERVATIONS",
    "PAIR_TABLE_LIMIT",
    "TeamArrays",
    "TeamBuffers",
    "TeamModel",
    "associate",
    "build_team_model",
    "drawn_rates",
    "has_pair_table",
    "served_rate",
    "team_step",
    "team_step_nb",
]

NDArrayInt8 = NDArray[np.int8]
"""The type of a status vector."""

FLYING, ARRIVED, FAILED = 0, 1, 2
"""A UAV's status codes (int8)."""

OBSERVATIONS: tuple[str, ...] = ("own", "others")
"""What a UAV of a team observes (the environment's agents, the team learners' tables): its
own state, or its own state and the other UAVs' cells."""


class TeamArrays(NamedTuple):
    """What `team_step` reads of a team: the UAVs' single-UAV arrays, stacked, and constants."""

    next_cell: IntArray  # (U, n_cells, 4)
    bumped: BoolArray  # (U, n_cells, 4)
    arrives: BoolArray  # (U, n_cells, 4)
    distance: IntArray  # (U, n_cells): fewest steps to each UAV's own destination
    user_rates: FloatArray  # (n_cells, K): each user's expected rate over each cell, bit/s
    reward_field: FloatArray  # (n_cells,): R, the users' rates summed
    # (n_cells^2, 2): two serving UAVs' rewards by their cells, `associate` computed once for
    # every pair (the learners' and the planner's team); (0, 2): computed every step (the env,
    # whose infos name each UAV's users)
    pair_reward: FloatArray
    fading: FadingDraws  # sampled-fading rewards' draws (empty arrays: expected rewards)
    bonus: float
    boundary: float
    failure_reward: float
    formulation: int  # 0 paper, 1 arrive
    n_cells: int


class TeamBuffers(NamedTuple):
    """`team_step`'s outputs per UAV (and its scratch arrays), overwritten by every step."""

    cell: IntArray  # (U,) the new cells (a UAV that no longer flies keeps its last cell)
    status: NDArrayInt8  # (U,) FLYING, ARRIVED or FAILED after the step
    reward: FloatArray  # (U,) each UAV's reward of the step (0 for a UAV not flying)
    rebounded: BoolArray  # (U,)
    arrived: BoolArray  # (U,)
    state: IntArray  # (U,) each UAV's state index (cell, and homebound under arrive)
    target: IntArray  # (U,) scratch (the targets, then the serving UAVs)
    moving: BoolArray  # (U,) scratch
    conflict: BoolArray  # (U,) scratch
    serving: IntArray  # (K,) the UAV each user associates with, -1 for none


def new_buffers(n_uavs: int, n_users: int) -> TeamBuffers:
    """Fresh `TeamBuffers` for ``n_uavs`` UAVs and ``n_users`` users."""
    return TeamBuffers(
        cell=np.zeros(n_uavs, np.int64), status=np.zeros(n_uavs, np.int8),
        reward=np.zeros(n_uavs), rebounded=np.zeros(n_uavs, np.bool_),
        arrived=np.zeros(n_uavs, np.bool_), state=np.zeros(n_uavs, np.int64),
        target=np.zeros(n_uavs, np.int64), moving=np.zeros(n_uavs, np.bool_),
        conflict=np.zeros(n_uavs, np.bool_), serving=np.zeros(n_users, np.int64))


@numba.njit(inline="always")
def _term(rates: FloatArray, cell: int, serving: IntArray, j: int, k: int) -> float:
    """User k's rate over ``cell`` if UAV j serves it, else 0."""
    value: float = rates[cell, k] if serving[k] == j else 0.0
    return value


def _served_block_py(rates: FloatArray, cell: int, serving: IntArray, j: int, lo: int, n: int
                ) -> float:
    """`served_rate` of at most 128 users (NumPy's base case of its pairwise sum)."""
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += _term(rates, cell, serving, j, i)
        return res
    if n <= 128:
        r0 = _term(rates, cell, serving, j, lo)
        r1 = _term(rates, cell, serving, j, lo + 1)
        r2 = _term(rates, cell, serving, j, lo + 2)
        r3 = _term(rates, cell, serving, j, lo + 3)
        r4 = _term(rates, cell, serving, j, lo + 4)
        r5 = _term(rates, cell, serving, j, lo + 5)
        r6 = _term(rates, cell, serving, j, lo + 6)
        r7 = _term(rates, cell, serving, j, lo + 7)
        i = 8
        full = n - n % 8
        while i < full:
            k = lo + i
            r0 += _term(rates, cell, serving, j, k)
            r1 += _term(rates, cell, serving, j, k + 1)
            r2 += _term(rates, cell, serving, j, k + 2)
            r3 += _term(rates, cell, serving, j, k + 3)
            r4 += _term(rates, cell, serving, j, k + 4)
            r5 += _term(rates, cell, serving, j, k + 5)
            r6 += _term(rates, cell, serving, j, k + 6)
            r7 += _term(rates, cell, serving, j, k + 7)
            i += 8
        res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
        while i < n:
            res += _term(rates, cell, serving, j, lo + i)
            i += 1
        return res
    return 0.0  # not reached: n <= 128


MAX_TEAM_USERS = 7184
"""The most users a team scenario may have (the depth of `served_rate`'s fixed tree)."""


def _split_level(inner: Callable[..., float]) -> Callable[..., float]:
    """A level of the pairwise sum: at most 128 terms summed directly, else two halves."""

    def level(rates: FloatArray, cell: int, serving: IntArray, j: int, lo: int, n: int
              ) -> float:
        if n <= 128:
            return _leaf(rates, cell, serving, j, lo, n)
        half = n // 2
        half -= half % 8
        return (inner(rates, cell, serving, j, lo, half)
                + inner(rates, cell, serving, j, lo + half, n - half))

    return cast(Callable[..., float], numba.njit(level))


# NumPy's pairwise sum splits in halves recursively; Numba can neither cache nor reliably link a
# recursive function, so the recursion is unrolled into six levels (up to MAX_TEAM_USERS terms).
_leaf = cast(Callable[..., float], numba.njit(_served_block_py))
_served_block_inline = cast(Callable[..., float], numba.njit(_served_block_py, inline="always"))
_LEVELS = [_leaf]
for _ in range(6):
    _LEVELS.append(_split_level(_LEVELS[-1]))
_served_top = _LEVELS[-1]


@numba.njit(inline="always")
def served_rate(rates: FloatArray, cell: int, serving: IntArray, j: int) -> float:
    """UAV j's users' rates over ``cell`` (``serving[k] == j``), the other users as 0.

    Summed in the order of NumPy's sum of a row (the pairwise sum: below 8 terms one by one,
    up to 128 in eight interleaved partial sums, above that split in halves at a multiple of
    8), the order in which R = ``np.sum(user_rates, axis=-1)`` is summed: a UAV that serves
    every user earns R of its cell bit for bit.
    """
    n = rates.shape[1]
    if n <= 128:  # the usual case: one block, inlined
        small: float = _served_block_inline(rates, cell, serving, j, 0, n)
        return small
    value: float = _served_top(rates, cell, serving, j, 0, n)
    return value


@numba.njit(inline="always")
def associate(rates: FloatArray, cells: IntArray, serving_uavs: IntArray, m: int,
              serving: IntArray, reward: FloatArray) -> None:
    """Users to the serving UAVs ``serving_uavs[:m]`` (in index order), and those UAVs' rates.

    ``serving[k]`` becomes the UAV of highest expected rate ``rates[cells[j], k]`` for user k,
    ties to the lower index; ``reward[j]`` the rates of UAV j's users (`served_rate`).
    """
    for k in range(rates.shape[1]):
        best = serving_uavs[0]
        best_rate = rates[cells[best], k]
        for q in range(1, m):
            j = serving_uavs[q]
            rate = rates[cells[j], k]
            if rate > best_rate:  # ties stay with the lower index
                best = j
                best_rate = rate
        serving[k] = best
    for q in range(m):
        j = serving_uavs[q]
        reward[j] = served_rate(rates, cells[j], serving, j)


@numba.njit(cache=True)
def _pair_rewards(rates: FloatArray, out: FloatArray) -> None:
    """``out[c0 * n + c1]``: the rewards of two serving UAVs over cells c0 and c1 (`associate`)."""
    n = rates.shape[0]
    cells = np.zeros(2, np.int64)
    order = np.array([0, 1], dtype=np.int64)
    serving = np.zeros(rates.shape[1], np.int64)
    reward = np.zeros(2)
    for c0 in range(n):
        for c1 in range(n):
            cells[0] = c0
            cells[1] = c1
            associate(rates, cells, order, 2, serving, reward)
            out[c0 * n + c1, 0] = reward[0]
            out[c0 * n + c1, 1] = reward[1]


@numba.njit(cache=True)
def drawn_rates(f: FadingDraws, cells: IntArray, serving_uavs: IntArray, m: int,
                serving: IntArray, reward: FloatArray, fading_rng: np.random.Generator) -> None:
    """Sampled fading: the serving UAVs' ``reward`` from one draw of every user's fading.

    Every user draws (`uavqirl.model.world.fading.draw_link`) in index order, served or not; a
    served user adds its drawn rate (`link_rate`) at its UAV's cell to that UAV's reward, in
    index order (the others add nothing: with one UAV serving all, the single-UAV sum).
    """
    for q in range(m):
        reward[serving_uavs[q]] = 0.0
    for k in range(serving.shape[0]):
        u, g = draw_link(f, k, fading_rng)
        j = serving[k]
        if j >= 0:
            reward[j] += link_rate(f, cells[j], k, u, g)


PAIR_TABLE_LIMIT = 1 << 20
"""The most cell pairs (N1 N2)^2 for which a team keeps the two serving UAVs' rewards."""


def has_pair_table(n_uavs: int, n_cells: int, sampled: bool) -> bool:
    """Whether a team keeps its pair table (`build_team_model`).

    It does with two UAVs or more, expected-rate rewards and at most `PAIR_TABLE_LIMIT` pairs.
    """
    return not sampled and n_uavs > 1 and n_cells ** 2 <= PAIR_TABLE_LIMIT


def team_step(t: TeamArrays, cells: IntArray, status: NDArrayInt8, steps_left: int,
              actions: IntArray, out: TeamBuffers, fading_rng: np.random.Generator
              ) -> tuple[float, bool, bool]:
    """One joint step (the module docstring) from ``cells`` with ``steps_left`` steps left.

    ``status[j]`` is FLYING, ARRIVED or FAILED before the step; the actions of UAVs that no
    longer fly are ignored. Writes ``out`` (new cells, statuses, rewards, flags, states,
    associations). With sampled-fading rewards every user draws its fading from
    ``fading_rng`` (`uavqirl.model.world.fading.draw_link`, in index order, served or not) and a
    served user's rate is the instantaneous one (`link_rate`) at its UAV's new cell; otherwise
    ``fading_rng`` is not drawn from. Returns (team reward, whether no UAV flies any more,
    whether the step budget ran out with UAVs still flying: those are truncated).
    """
    u_count = cells.shape[0]
    left = steps_left - 1
    n_moving = 0
    for j in range(u_count):
        c = cells[j]
        flying = status[j] == FLYING
        out.status[j] = status[j]
        out.cell[j] = c
        out.reward[j] = 0.0
        out.arrived[j] = False
        target = c
        bumped = False
        if flying:
            a = actions[j]
            target = t.next_cell[j, c, a]
            bumped = t.bumped[j, c, a]
            n_moving += not bumped
        out.target[j] = target
        out.rebounded[j] = bumped
        out.moving[j] = flying and not bumped
    # collisions: rounds until no moving UAV rebounds (none with fewer than two UAVs or none
    # moving); each round decides every moving UAV on the moves at its start
    changed = u_count > 1 and n_moving > 0
    while changed:
        changed = False
        for j in range(u_count):
            conflict = False
            if out.moving[j]:
                tj = out.target[j]
                cj = cells[j]
                for i in range(u_count):
                    if i == j or status[i] != FLYING:
                        continue
                    if out.moving[i]:
                        ti = out.target[i]
                        if ti == tj or (ti == cj and tj == cells[i]):
                            conflict = True  # the same target, or a swap
                    elif cells[i] == tj:
                        conflict = True  # into the cell of a UAV that stays
            out.conflict[j] = conflict
            changed = changed or conflict
        if changed:
            for j in range(u_count):
                if out.conflict[j]:
                    out.moving[j] = False
                    out.rebounded[j] = True
    # arrivals, failures, rewards other than rates, states; the serving UAVs in index order
    # (into ``target``, spent), the first two also kept aside with their new cells
    n_serving = 0
    first = second = -1
    first_cell = second_cell = 0
    for j in range(u_count):
        if status[j] != FLYING:
            continue
        c = cells[j]
        moving = out.moving[j]
        nc = out.target[j] if moving else c
        out.cell[j] = nc
        d = t.distance[j, nc] if t.formulation == 1 else 0
        if moving and t.arrives[j, c, actions[j]]:
            out.arrived[j] = True
            out.status[j] = ARRIVED
            out.reward[j] = t.bonus
        elif t.formulation == 1 and left < d:
            out.status[j] = FAILED  # `arrive`: the destination is out of reach
            out.reward[j] = t.failure_reward
        elif out.rebounded[j]:
            out.reward[j] = t.boundary
        else:
            out.target[n_serving] = j
            if n_serving == 0:
                first = j
                first_cell = nc
            elif n_serving == 1:
                second = j
                second_cell = nc
            n_serving += 1
        state = nc
        if t.formulation == 1 and left - d <= HOMEBOUND_SLACK:
            state = nc + t.n_cells
        out.state[j] = state
    # association and the serving UAVs' rates
    n_users = t.user_rates.shape[1]
    if n_serving == 1:
        out.reward[first] = t.reward_field[first_cell]  # every user is its own
        for k in range(n_users):
            out.serving[k] = first
    elif n_serving == 0:
        for k in range(n_users):
            out.serving[k] = -1
    elif n_serving == 2 and t.pair_reward.shape[0] > 0:  # two serving: looked up
        p = first_cell * t.n_cells + second_cell
        out.reward[first] = t.pair_reward[p, 0]
        out.reward[second] = t.pair_reward[p, 1]
    else:
        associate(t.user_rates, out.cell, out.target, n_serving, out.serving, out.reward)
    if t.fading.sampled:  # every user draws; a served user sends at the drawn rate
        drawn_rates(t.fading, out.cell, out.target, n_serving, out.serving, out.reward,
                    fading_rng)
    total = 0.0
    still = False
    for j in range(u_count):
        if status[j] == FLYING:
            total += out.reward[j]
        if out.status[j] == FLYING:
            still = True
    truncated = still and left <= 0
    return total, not still, truncated


team_step_nb = cast(Callable[..., tuple[float, bool, bool]],
                    numba.njit(team_step, inline="always"))
"""`team_step`, compiled (inlined into the compiled loops that call it)."""


@numba.njit(cache=True)
def team_step_kernel(t: TeamArrays, cells: IntArray, status: NDArrayInt8, steps_left: int,
                     actions: IntArray, out: TeamBuffers, fading_rng: np.random.Generator
                     ) -> tuple[float, bool, bool]:
    """`team_step` as a compiled function of its own (the environment's step)."""
    return team_step_nb(t, cells, status, steps_left, actions, out, fading_rng)


_UNUSED_FADING_RNG = np.random.default_rng(0)  # expected rewards draw nothing from it


def _own(x: Any) -> Any:
    """A private writeable C-contiguous copy of an array (Numba types read-only ones apart)."""
    return np.array(x, order="C") if isinstance(x, np.ndarray) else x


def _own_draws(f: FadingDraws) -> FadingDraws:
    """`FadingDraws` with private copies of its arrays."""
    return FadingDraws(*(_own(x) for x in f))


_NO_DRAWS = _own_draws(NO_FADING_DRAWS)


@dataclass(frozen=True, eq=False)
class TeamModel:
    """A team's MDP under one formulation: one single-UAV `Model` per UAV and `TeamArrays`."""

    scenario: object  # the team's `uavqirl.Scenario`
    formulation: str
    models: tuple[Model, ...]
    arrays: TeamArrays
    max_steps: int
    bonus: float
    reward_scale: float

    @property
    def n_uavs(self) -> int:
        """The number of UAVs."""
        return len(self.models)

    def expected(self) -> TeamModel:
        """The team with expected-rate rewards (the planner's and the greedy rollouts')."""
        if not self.arrays.fading.sampled:
            return self
        return replace(self, arrays=self.arrays._replace(fading=_NO_DRAWS))

    def associating(self) -> TeamModel:
        """The team without its pair table: every step associates.

        Each step then fills ``TeamBuffers.serving`` (the same rewards bit for bit): for the
        rollouts that record whom each user was served by.
        """
        if self.arrays.pair_reward.shape[0] == 0:
            return self
        return replace(self, arrays=self.arrays._replace(pair_reward=np.zeros((0, 2))))

    @property
    def starts(self) -> IntArray:
        """Each UAV's start cell (flat index)."""
        return np.array([m.start for m in self.models], dtype=np.int64)

    def initial_states(self) -> IntArray:
        """Each UAV's state at the start of an episode."""
        return np.array([m.initial_state() for m in self.models], dtype=np.int64)

    def step(self, cells: IntArray, status: NDArrayInt8, steps_left: int, actions: IntArray,
             out: TeamBuffers, fading_rng: np.random.Generator | None = None
             ) -> tuple[float, bool, bool]:
        """One joint step (`team_step`, compiled); ``fading_rng`` for sampled fading only."""
        if self.arrays.fading.sampled and fading_rng is None:
            raise ValueError("sampled fading rewards: pass the run's fading stream "
                             "(fading_rng)")
        total, done, truncated = team_step_kernel(
            self.arrays, cells, status, steps_left, actions, out,
            _UNUSED_FADING_RNG if fading_rng is None else fading_rng)
        return float(total), bool(done), bool(truncated)


def build_team_model(scenario: ScenarioLike, formulation: str | None = None,
                     pair_table: bool = True) -> TeamModel:
    """The team MDP of ``scenario`` (one UAV or several), formulation precedence as usual.

    ``pair_table``: keep the two serving UAVs' rewards for every pair of cells (where there
    are at most `PAIR_TABLE_LIMIT` pairs and two UAVs or more): the same values, looked up
    instead of associated every step (``TeamBuffers.serving`` is then not written for them).

    Under sampled-fading rewards the team's arrays hold the fading draws (`team_step`).
    """
    sc = as_scenario(scenario)
    name = resolve_formulation(sc, formulation)
    if len(sc.users) > MAX_TEAM_USERS:
        raise ValueError(f"{sc.source}: users: {len(sc.users)} users; a team scenario may have "
                         f"at most {MAX_TEAM_USERS}")
    models = tuple(build_model(sc.uav_scenario(j), name) for j in range(sc.n_uavs))
    first = models[0]
    n1, n2 = sc.cells
    # private writeable copies: Numba types read-only arrays apart (and a recursive function
    # such as `served_rate` cannot be resolved for both kinds)
    rates = np.array(sc.user_rate_field().reshape(n1 * n2, len(sc.users)), dtype=np.float64,
                     order="C")
    pairs = np.zeros((0, 2))
    sampled = first.fading.sampled  # the association is needed every step: no pair table
    if pair_table and has_pair_table(sc.n_uavs, sc.n_cells, sampled):
        pairs = np.zeros((sc.n_cells ** 2, 2))
        _pair_rewards(rates, pairs)
    arrays = TeamArrays(
        next_cell=np.ascontiguousarray(np.stack([m.next_cell for m in models])),
        bumped=np.ascontiguousarray(np.stack([m.bumped for m in models])),
        arrives=np.ascontiguousarray(np.stack([m.arrives for m in models])),
        distance=np.ascontiguousarray(np.stack([m.distance for m in models])),
        user_rates=rates, reward_field=np.array(first.reward_field), pair_reward=pairs,
        fading=_own_draws(first.fading),
        bonus=float(first.bonus), boundary=float(sc.boundary),
        failure_reward=float(first.failure_reward), formulation=first.formulation_code,
        n_cells=first.n_cells)
    return TeamModel(scenario=sc, formulation=name, models=models, arrays=arrays,
                     max_steps=first.max_steps, bonus=float(first.bonus),
                     reward_scale=float(first.reward_scale))
