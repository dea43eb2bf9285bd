"""Certified upper bounds on the team optimum, for teams of any size.

The team optimum (`uavqirl.model.planners.team_planning`) is the maximum team return of the
formulation's MDP; it is computed exactly for two UAVs only. For any number U of UAVs this module
bounds it from above, by three bounds that are each proved valid (docs/multi.md, "Bounds on the
team optimum (three UAVs and more)"):

``per_uav``
    The sum over the UAVs of each UAV's optimum in a relaxed one-UAV MDP over (cell, steps left),
    status flying, arrived or failed, whose serving step reward at the new cell s is the one-UAV
    sum rate R(s). Besides the 4 moves, the relaxed UAV may STAY (where a team has two UAVs or
    more: a collision makes a UAV stay), earning what a rebound earns (``rewards.boundary``).
    Arrival (the bonus), rebounds, and under ``arrive`` the slack rule and the failure reward
    (-bonus) are the team MDP's. Valid because association only splits the users among the
    serving UAVs and rates are >= 0: a UAV serving a subset of the users earns at most R(s).

``lagrangian``
    UB(lambda) = T sum_k lambda_k + sum_j V_j(lambda) for lambda >= 0, where T = floor(E/T) is
    the step budget and V_j(lambda) is UAV j's relaxed optimum with serving step reward
    sum_k max(r_k(s) - lambda_k, 0) (r_k the expected rate of user k), the other rewards as
    above. Valid for every lambda >= 0: each user is served by at most one UAV per step, so a
    step's served rates sum to at most sum_k lambda_k + sum over serving UAVs j of
    sum_k (r_k(s_j) - lambda_k)^+, and an episode has at most T steps. lambda = 0 gives
    ``per_uav``. UB is convex and piecewise linear in lambda; its subgradient in lambda_k is
    T - sum_j (serving steps of UAV j's optimal relaxed flight with r_k(s) > lambda_k). It is
    minimised by Kelley's cutting-plane method (`minimise_lagrangian`), then refined with one
    multiplier per user and step (T sum_k lambda_k becoming sum_t sum_k lambda_kt) by projected
    subgradient descent (`refine_by_step`); every lambda tried gives a valid bound, so the
    least value seen is certified.

``per_user``
    Every user served at every step t = 1..T at its best rate over the cells some UAV can be in
    after t steps (within t moves of its start through free cells and, under ``arrive``, within
    T - t moves of its destination), plus every UAV's arrival bonus, plus T U max(boundary, 0).

`team_upper_bound` returns all three and their least, each rounded outward (up by a relative
1e-12 and a few ulps per step, so that the floating-point sums of the DP and of the team's
return cannot put the team optimum above it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numba
import numpy as np

from uavqirl.model.arrays import BoolArray, FloatArray, IntArray
from uavqirl.model.limits import check_memory, grid_where
from uavqirl.model.scenarios.scenario import ScenarioLike
from uavqirl.model.teams.team import TeamModel, build_team_model

__all__ = [
    "DEFAULT_ITERATIONS",
    "RelaxedTeam",
    "TeamBounds",
    "bounds_bytes",
    "minimise_lagrangian",
    "per_user_bound",
    "refine_by_step",
    "relaxed_team",
    "serving_caps",
    "team_upper_bound",
]

DEFAULT_ITERATIONS = 300
"""The subgradient iterations `team_upper_bound` runs by default."""

STAY = 4
"""The relaxed MDP's fifth action: stay in the cell (a collision rebound)."""


@numba.njit(cache=True, inline="always")
def _outcome(next_cell: IntArray, bumped: BoolArray, arrives: BoolArray, j: int, c: int,
             a: int) -> tuple[int, bool, bool]:
    """UAV j's action ``a`` in cell ``c`` of the relaxed MDP: (new cell, rebound, arrival).

    `STAY` keeps the cell as a rebound does; a move is the team MDP's own.
    """
    if a == STAY:
        return c, True, False
    return next_cell[j, c, a], bumped[j, c, a], arrives[j, c, a]


@numba.njit(cache=True)
def _relaxed_dp(next_cell: IntArray, bumped: BoolArray, arrives: BoolArray, distance: IntArray,
                starts: IntArray, free: BoolArray, gain: FloatArray, rates: FloatArray,
                lam: FloatArray, stay: bool, formulation: int, bonus: float, boundary: float,
                failure: float, max_steps: int, choice: np.ndarray, value: FloatArray,
                served: FloatArray) -> None:
    """Every UAV's relaxed one-UAV optimum, and the users its optimal flight serves.

    Backward DP over steps left k = 1..``max_steps`` and cells (V_0 = 0), actions the 4 moves
    and, with ``stay``, `STAY` (a rebound in place); a serving step into cell s earns
    ``gain[row, s]`` with ``row = k`` where ``gain`` has a row per steps left, else row 0.
    Blocked cells (``free`` false) are skipped. ``value[j]`` becomes UAV j's optimum from its
    start. Then UAV j's greedy optimal flight is flown forward (ties to the lowest action) and
    ``served[k, i]`` counts, over the UAVs, the serving steps taken with k steps left at whose
    new cell s ``rates[s, i] > lam[row, i]``.
    """
    n_uavs = next_cell.shape[0]
    n = next_cell.shape[1]
    n_users = rates.shape[1]
    by_step = gain.shape[0] > 1
    n_actions = 5 if stay else 4
    prev = np.zeros(n)
    cur = np.zeros(n)
    for j in range(n_uavs):
        prev[:] = 0.0
        for k in range(1, max_steps + 1):
            left = k - 1
            row = k if by_step else 0
            for c in range(n):
                if not free[c]:  # never entered (a move into it rebounds): never read
                    cur[c] = 0.0
                    continue
                best = -np.inf
                best_a = 0
                for a in range(n_actions):
                    nc, bump, arrive = _outcome(next_cell, bumped, arrives, j, c, a)
                    if arrive:
                        q = bonus
                    elif formulation == 1 and left < distance[j, nc]:
                        q = failure
                    elif bump:
                        q = boundary + prev[nc]
                    else:
                        q = gain[row, nc] + prev[nc]
                    if q > best:
                        best = q
                        best_a = a
                cur[c] = best
                choice[k, c] = best_a
            prev, cur = cur, prev
        value[j] = prev[starts[j]]
        c = starts[j]
        for k in range(max_steps, 0, -1):
            left = k - 1
            nc, bump, arrive = _outcome(next_cell, bumped, arrives, j, c, choice[k, c])
            if arrive or (formulation == 1 and left < distance[j, nc]):
                break
            if not bump:
                row = k if by_step else 0
                for i in range(n_users):
                    if rates[nc, i] > lam[row, i]:
                        served[k, i] += 1.0
            c = nc


@numba.njit(cache=True)
def _excess(rates: FloatArray, lam: FloatArray, gain: FloatArray) -> None:
    """``gain[row, s] = sum_i max(rates[s, i] - lam[row, i], 0)``."""
    for row in range(lam.shape[0]):
        for s in range(rates.shape[0]):
            total = 0.0
            for i in range(rates.shape[1]):
                d = rates[s, i] - lam[row, i]
                if d > 0.0:
                    total += d
            gain[row, s] = total


@dataclass(frozen=True, eq=False)
class RelaxedTeam:
    """A team's relaxed one-UAV MDPs, ready for `RelaxedTeam.evaluate` at any lambda."""

    team: TeamModel

    @cached_property
    def free(self) -> BoolArray:
        """Whether a UAV may be in each cell (not blocked by the map)."""
        return np.ascontiguousarray(self.team.models[0].scenario.free_cells().reshape(-1))

    @property
    def max_steps(self) -> int:
        """T, the step budget floor(E/T)."""
        return self.team.max_steps

    @property
    def rates(self) -> FloatArray:
        """Each user's expected rate over each cell, (n_cells, K)."""
        return self.team.arrays.user_rates

    def evaluate(self, lam: FloatArray) -> tuple[float, FloatArray, FloatArray]:
        """UB(lambda), its subgradient, and each UAV's relaxed optimum V_j(lambda).

        ``lam`` is (K,) (one multiplier per user) or (T + 1, K) (one per user and steps left,
        row k for the step taken with k steps left; row 0 unused). The subgradient has
        ``lam``'s shape. lambda = 0 uses the model's R as the serving reward.
        """
        t = self.team.arrays
        rates = t.user_rates
        lam2 = np.ascontiguousarray(np.atleast_2d(np.asarray(lam, dtype=np.float64)))
        if not np.any(lam2):
            gain = np.ascontiguousarray(t.reward_field[None, :])
        else:
            gain = np.empty((lam2.shape[0], t.n_cells))
            _excess(rates, lam2, gain)
        m = self.max_steps
        choice = np.zeros((m + 1, t.n_cells), dtype=np.int8)
        values = np.zeros(self.team.n_uavs)
        served = np.zeros((m + 1, rates.shape[1]))
        _relaxed_dp(t.next_cell, t.bumped, t.arrives, t.distance, self.team.starts,
                    self.free, np.ascontiguousarray(gain), rates, lam2, self.team.n_uavs > 1,
                    t.formulation, t.bonus, t.boundary, t.failure_reward, m, choice, values,
                    served)
        if lam2.shape[0] == 1:
            ub = m * float(lam2[0].sum()) + float(values.sum())
            grad = m - served[1:].sum(axis=0)
        else:
            ub = float(lam2[1:].sum()) + float(values.sum())
            grad = 1.0 - served
            grad[0] = 0.0
        return ub, grad, values


def relaxed_team(scenario_or_model: ScenarioLike | TeamModel, formulation: str | None = None
                 ) -> RelaxedTeam:
    """The relaxed MDPs of a team (a `TeamModel`, or a scenario built under ``formulation``)."""
    team = (scenario_or_model if isinstance(scenario_or_model, TeamModel)
            else build_team_model(scenario_or_model, formulation, pair_table=False))
    return RelaxedTeam(team.expected())


def _outward(value: float, magnitude: float, max_steps: int, n_users: int) -> float:
    """``value`` rounded up: by a relative 1e-12, and by the rounding of sums of its size.

    ``magnitude`` bounds the sum of the absolute values of the terms summed into ``value`` (and
    into the team return it bounds); each is summed over at most ``max_steps`` steps of at most
    ``n_users`` terms, so their rounding errors are below 2 (T + K + 2) eps ``magnitude``.
    """
    eps = float(np.finfo(np.float64).eps)
    return (value + abs(value) * 1e-12 + 8.0 * (max_steps + n_users + 2) * eps * magnitude
            + float(np.finfo(np.float64).tiny))


def _reach_steps(team: TeamModel, j: int) -> IntArray:
    """Fewest moves from UAV j's start to each cell through free cells (huge where none)."""
    t = team.arrays
    n = t.n_cells
    far = np.iinfo(np.int64).max // 4
    dist = np.full(n, far, dtype=np.int64)
    frontier = np.array([team.models[j].start], dtype=np.int64)
    dist[frontier] = 0
    level = 0
    while frontier.size:
        level += 1
        moves = ~t.bumped[j, frontier]  # (f, 4)
        nxt = np.unique(t.next_cell[j, frontier][moves])
        nxt = nxt[dist[nxt] == far]
        dist[nxt] = level
        frontier = nxt
    return dist


def serving_caps(team: TeamModel) -> FloatArray:
    """Each user's best rate over the cells where a UAV may serve it, by steps left.

    ``caps[k, i]``: user i's, for the step taken with k steps left (row 0: 0). That step is
    step t = T - k + 1; a UAV serving there has made t moves (at least its fewest moves from
    its start to the cell) and, under ``arrive``, has k - 1 steps left, at least the cell's
    fewest steps to its destination. Only free cells are entered.
    """
    t = team.arrays
    m = team.max_steps
    rates = t.user_rates
    caps = np.zeros((m + 1, rates.shape[1]))
    free = team.models[0].scenario.free_cells().reshape(-1)
    for j in range(team.n_uavs):
        first = _reach_steps(team, j)  # the first step t at which UAV j may be in the cell
        last = np.full(t.n_cells, m, dtype=np.int64)  # the last one
        if t.formulation == 1:
            last = m - t.distance[j]
        for c in np.flatnonzero(free & (first <= np.minimum(last, m))):
            lo, hi = max(int(first[c]), 1), int(min(last[c], m))
            if lo > hi:
                continue
            # step t is row k = m - t + 1: steps lo..hi are rows m-hi+1..m-lo+1
            rows = caps[m - hi + 1:m - lo + 2]
            np.maximum(rows, rates[c], out=rows)
    return caps


def per_user_bound(team: TeamModel) -> float:
    """The per-user bound (the module docstring), unrounded.

    The caps of `serving_caps` summed over the steps and users, every UAV's arrival bonus,
    T U max(boundary, 0).
    """
    t = team.arrays
    u, m = team.n_uavs, team.max_steps
    return (float(serving_caps(team)[1:].sum()) + u * max(t.bonus, 0.0)
            + m * u * max(t.boundary, 0.0))


@dataclass(frozen=True)
class TeamBounds:
    """Certified upper bounds on a team's optimum (the module docstring), rounded outward.

    ``per_uav``, ``per_user`` and ``lagrangian`` are the three bounds, ``upper_bound`` their
    least. ``lagrangian_constant`` is the least UB(lambda) found with one multiplier per user,
    at ``lambdas`` (bit/s, one per user); ``lagrangian_floor`` is the cutting-plane model's
    minimum, below which no such lambda goes (not itself a bound on the team optimum).
    ``lagrangian`` is the least of ``lagrangian_constant`` and the bounds found with a
    multiplier per user and step. ``iterations`` counts the evaluations of UB (relaxed DPs of
    all UAVs); ``method`` says how lambda was chosen.
    """

    formulation: str
    n_uavs: int
    per_uav: float
    per_user: float
    lagrangian: float
    upper_bound: float
    lagrangian_constant: float
    lagrangian_floor: float
    lambdas: tuple[float, ...]
    iterations: int
    method: str


METHOD = ("lambda: one per user, by Kelley's cutting-plane method (the LP of the cuts over "
          "the box 0 <= lambda_k <= max_s r_k(s), HiGHS) until the model's minimum is within "
          "a relative 1e-9 of the best value or {cuts} cuts; then one per user and step, by "
          "projected subgradient descent from there ({steps} steps of size "
          "{step} max_s r_k(s) / sqrt(i + 1) along the subgradient, the box "
          "0 <= lambda_kt <= the per-user bound's rate of user k at step t); the least value "
          "seen")


def minimise_lagrangian(relaxed: RelaxedTeam, cuts: int = 200, tolerance: float = 1e-9
                        ) -> tuple[float, FloatArray, float, int]:
    """Kelley's cutting-plane method on UB(lambda), one multiplier per user.

    Minimised over the box 0 <= lambda_k <= max_s r_k(s) (a larger lambda_k only adds to
    T lambda_k: the minimum is in it), in coordinates lambda_k / max_s r_k(s). Each evaluation
    adds the cut UB(l) + g . (lambda - l); the next lambda minimises the cuts' maximum (a linear
    programme, `scipy.optimize.linprog` with HiGHS), whose minimum is a floor under UB on the
    box. From lambda = 0 (the per-UAV bound); stops when the least value seen is within
    ``tolerance`` (relative) of the floor, after ``cuts`` evaluations (at least one), or if the
    LP fails. Returns (the least UB seen, its lambda, the floor (-inf where no LP was solved),
    the evaluations).
    """
    from scipy.optimize import linprog  # its import takes a while: only where it is used

    rmax = relaxed.rates.max(axis=0)
    live = rmax > 0  # a user of no rate anywhere keeps lambda = 0
    k = int(live.sum())
    lam = np.zeros(rmax.size)
    best, best_lam, floor = np.inf, lam, -np.inf
    rows: list[FloatArray] = []
    rhs: list[float] = []
    objective = np.append(np.zeros(k), 1.0)
    bounds = [(0.0, 1.0)] * k + [(None, None)]
    scale = 1.0
    evaluations = 0
    while True:
        ub, grad, _ = relaxed.evaluate(lam)
        evaluations += 1
        if ub < best:
            best, best_lam = ub, lam
        if k == 0 or evaluations >= cuts:
            break
        if evaluations == 1:
            scale = max(abs(ub), 1e-300)  # the LP in units of the per-UAV bound
        mu = lam[live] / rmax[live]
        g = grad[live] * rmax[live] / scale
        rows.append(np.append(g, -1.0))  # z >= ub + g (mu' - mu)
        rhs.append(float(g @ mu) - ub / scale)
        res = linprog(objective, A_ub=np.array(rows), b_ub=np.array(rhs), bounds=bounds,
                      method="highs")
        if res.status != 0:  # pragma: no cover - a bounded, feasible LP
            break
        floor = float(res.x[k]) * scale
        if best - floor <= tolerance * abs(best):
            break
        lam = np.zeros(rmax.size)
        lam[live] = np.clip(res.x[:k], 0.0, 1.0) * rmax[live]
    if k == 0:
        floor = best
    return best, best_lam, floor, evaluations


def refine_by_step(relaxed: RelaxedTeam, start: FloatArray, caps: FloatArray, steps: int,
                   step: float) -> tuple[float, int]:
    """Projected subgradient descent on UB with one multiplier per user and step.

    From ``start`` (one per user) cut to ``caps`` (`serving_caps`), in the box
    0 <= lambda[k, i] <= caps[k, i]; step i moves by ``step`` max_s r_k(s) / sqrt(i + 1)
    against the subgradient. Returns (the least UB seen, the evaluations).
    """
    rmax = relaxed.rates.max(axis=0)
    lam = np.minimum(np.broadcast_to(start, caps.shape), caps)
    lam[0] = 0.0
    best = np.inf
    for i in range(steps):
        ub, grad, _ = relaxed.evaluate(lam)
        best = min(best, ub)
        lam = np.clip(lam - (step / math.sqrt(i + 1)) * rmax * grad, 0.0, caps)
    return best, steps


def bounds_bytes(n_cells: int, max_steps: int, n_users: int) -> int:
    """The estimated bytes of `team_upper_bound`'s tables (checked before they are allocated).

    The relaxed DP's int8 argmax table and the serving rewards per step and cell (float), the
    multipliers, caps and subgradients per step and user, and room for a few more of them.
    """
    rows = max_steps + 1
    return rows * n_cells * (1 + 8) + 6 * 8 * rows * n_users + 8 * 8 * n_cells


def team_upper_bound(scenario_or_model: ScenarioLike | TeamModel,
                     formulation: str | None = None, *, cuts: int = 200,
                     steps: int = DEFAULT_ITERATIONS, step: float = 0.03) -> TeamBounds:
    """Certified upper bounds on the team optimum of a scenario (or a built `TeamModel`).

    Any number of UAVs (one included: then the per-UAV bound is the one-UAV optimum, as no
    collision can make a lone UAV stay). ``cuts`` bounds the cutting-plane evaluations of the
    Lagrangian with one multiplier per user, ``steps`` the subgradient steps with one per user
    and step (0: none). The expected-rate MDP is bounded (the planner's objective under sampled
    fading too).
    """
    relaxed = relaxed_team(scenario_or_model, formulation)
    team = relaxed.team
    t = team.arrays
    m, n_users = team.max_steps, t.user_rates.shape[1]
    sc = team.models[0].scenario
    check_memory(bounds_bytes(t.n_cells, m, n_users), grid_where(sc.source, sc.cells, m),
                 "the team bounds' tables over steps x cells")
    per_uav, _, _ = relaxed.evaluate(np.zeros(n_users))
    constant, lam, floor, evaluations = minimise_lagrangian(relaxed, cuts)
    caps = serving_caps(team)
    lagrangian = constant
    if steps > 0 and n_users:
        refined, more = refine_by_step(relaxed, lam, caps, steps, step)
        lagrangian = min(lagrangian, refined)
        evaluations += more
    per_user = per_user_bound(team)
    magnitude = team.n_uavs * (m * (float(np.max(t.reward_field)) + abs(t.boundary))
                               + 2 * abs(t.bonus)) + m * float(caps.max(initial=0.0)) * n_users
    magnitude += m * float(np.sum(t.user_rates.max(axis=0))) if n_users else 0.0

    def out(v: float) -> float:
        return _outward(v, magnitude, m, n_users)

    bounds = (out(per_uav), out(per_user), out(lagrangian))
    return TeamBounds(
        formulation=team.formulation, n_uavs=team.n_uavs, per_uav=bounds[0],
        per_user=bounds[1], lagrangian=bounds[2], upper_bound=min(bounds),
        lagrangian_constant=out(constant), lagrangian_floor=floor,
        lambdas=tuple(float(x) for x in lam), iterations=1 + evaluations,
        method=METHOD.format(cuts=cuts, steps=steps, step=step))
