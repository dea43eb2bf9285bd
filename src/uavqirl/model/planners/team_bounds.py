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
    minimised by projected subgradient descent (`minimise_lagrangian`); every lambda tried
    gives a valid bound, so the least value seen is certified.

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

import numba
import numpy as np

from uavqirl.model.arrays import BoolArray, FloatArray, IntArray
from uavqirl.model.scenarios.scenario import ScenarioLike
from uavqirl.model.teams.team import TeamModel, build_team_model

__all__ = [
    "DEFAULT_ITERATIONS",
    "RelaxedTeam",
    "TeamBounds",
    "minimise_lagrangian",
    "per_user_bound",
    "relaxed_team",
    "team_upper_bound",
]

DEFAULT_ITERATIONS = 300
"""The subgradient iterations `team_upper_bound` runs by default."""

STAY = 4
"""The relaxed MDP's fifth action: stay in the cell (a collision rebound)."""


@numba.njit(cache=True)
def _relaxed_dp(next_cell: IntArray, bumped: BoolArray, arrives: BoolArray, distance: IntArray,
                starts: IntArray, gain: FloatArray, rates: FloatArray, lam: FloatArray,
                stay: bool, formulation: int, bonus: float, boundary: float, failure: float,
                max_steps: int, choice: np.ndarray, value: FloatArray, served: FloatArray
                ) -> None:
    """Every UAV's relaxed one-UAV optimum, and the users its optimal flight serves.

    Backward DP over steps left k = 1..``max_steps`` and cells (V_0 = 0), actions the 4 moves
    and, with ``stay``, `STAY` (a rebound in place); a serving step into cell s earns
    ``gain[row, s]`` with ``row = k`` where ``gain`` has a row per steps left, else row 0.
    ``value[j]`` becomes UAV j's optimum from its start. Then UAV j's greedy optimal flight is
    flown forward (ties to the lowest action) and ``served[k, i]`` counts, over the UAVs, the
    serving steps taken with k steps left at whose new cell s ``rates[s, i] > lam[row, i]``.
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
                best = -np.inf
                best_a = 0
                for a in range(n_actions):
                    if a == STAY:
                        nc = c
                        bump = True
                        arrive = False
                    else:
                        nc = next_cell[j, c, a]
                        bump = bumped[j, c, a]
                        arrive = arrives[j, c, a]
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
            a = choice[k, c]
            if a == STAY:
                nc = c
                bump = True
                arrive = False
            else:
                nc = next_cell[j, c, a]
                bump = bumped[j, c, a]
                arrive = arrives[j, c, a]
            if arrive or (formulation == 1 and left < distance[j, nc]):
                break
            if not bump:
                row = k if by_step else 0
                for i in range(n_users):
                    if rates[nc, i] > lam[row, i]:
                        served[k, i] += 1.0
            c = nc


@dataclass(frozen=True, eq=False)
class RelaxedTeam:
    """A team's relaxed one-UAV MDPs, ready for `RelaxedTeam.evaluate` at any lambda."""

    team: TeamModel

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
        elif lam2.shape[0] == 1:
            gain = np.maximum(rates - lam2[0], 0.0).sum(axis=1)[None, :]
        else:
            gain = np.maximum(rates[None, :, :] - lam2[:, None, :], 0.0).sum(axis=2)
        m = self.max_steps
        choice = np.zeros((m + 1, t.n_cells), dtype=np.int8)
        values = np.zeros(self.team.n_uavs)
        served = np.zeros((m + 1, rates.shape[1]))
        _relaxed_dp(t.next_cell, t.bumped, t.arrives, t.distance, self.team.starts,
                    np.ascontiguousarray(gain), rates, lam2, self.team.n_uavs > 1,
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
