"""The exact team optimum for two UAVs, by dynamic programming over the joint state.

The objective is the maximum team return of the formulation's MDP: the sum over the episode of
the team reward of every joint step (`uavqirl.model.teams.team.team_step`: the same rates, bonus,
boundary reward and, under ``arrive``, failures with their ``-bonus``), from both UAVs' starts
with floor(E/T) steps. Each UAV's part of the joint state is its cell, or "gone" once it has
arrived or failed (it occupies no cell and earns nothing from then on: arrival and failure are
the same for the future). Backward over the steps left k = 1..floor(E/T)::

    Q_k(s, a) = r(s, a, k) + (0 if both UAVs are gone after the step else V_{k-1}(s'))
    V_k(s)    = max over joint actions a = (a_0, a_1) of Q_k(s, a),     V_0 = 0

with s' and r from `team_step` (compiled into the loop, the one definition of a joint step);
truncation needs no term since V_0 = 0. A gone UAV's action is irrelevant (only a_j = 0 is
tried). The argmax joint action ``4 a_0 + a_1`` of every (k, s) is kept (int8; ties to the
lowest index) and the joint trajectory is read forward from the starts, its rewards summed
forward in step order (the reported value).

Cost: (N1 N2 + 1)^2 joint states x 16 joint actions x floor(E/T) joint steps; memory one int8
table of (floor(E/T) + 1) x (N1 N2 + 1)^2 entries (10 x 10 cells, 900 steps: 9.2 MB), checked
against the memory limit before anything is allocated. Three or more UAVs are refused (the
joint state grows as (N1 N2)^U).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np

from uavqirl.model.arrays import BoolArray, FloatArray, IntArray
from uavqirl.model.limits import (
    TRAIN_BYTES_PER_EPISODE,
    check_memory,
    grid_where,
    team_learner_bytes,
    team_model_bytes,
)
from uavqirl.model.planners.plans import Plan
from uavqirl.model.scenarios.scenario import Scenario, ScenarioLike, as_scenario
from uavqirl.model.teams.team import (
    ARRIVED,
    FAILED,
    FLYING,
    TeamArrays,
    TeamBuffers,
    TeamModel,
    build_team_model,
    has_pair_table,
    new_buffers,
    team_step_nb,
)
from uavqirl.model.uav.mdp import resolve_formulation

__all__ = ["TeamPlan", "check_team_memory", "check_team_objective", "plan_team",
           "plan_team_model", "team_model_estimate", "team_planner_bytes"]


@dataclass(frozen=True)
class TeamPlan(Plan):
    """The exact team optimum and one joint trajectory that attains it.

    ``value`` is the team return (physical units); ``steps`` the joint steps until the last UAV
    left or the budget ran out; ``reached_destination`` whether every UAV arrived. The single
    ``trajectory`` of a `Plan` is empty: ``trajectories[j]`` lists UAV j's cells [ix, iy], its
    start included, one entry per step until it arrived or failed (or the episode ended);
    ``arrived[j]`` and ``failed[j]`` say how it left.
    """

    trajectories: tuple[tuple[tuple[int, int], ...], ...] = ()
    arrived: tuple[bool, ...] = ()
    failed: tuple[bool, ...] = ()
    serving: tuple[tuple[int, ...], ...] = ()
    """Per joint step, per user, the UAV that served it (-1: none), as the joint step
    associates."""

    def to_json_dict(self) -> dict[str, Any]:
        """The fields of ``uavqirl plan --json`` for a team (``value`` as for one UAV).

        A `Plan`'s fields without its single ``trajectory``, then the team's.
        """
        common = super().to_json_dict()
        del common["trajectory"]
        return {
            **common,
            "n_uavs": len(self.trajectories),
            "trajectories": [[[int(ix), int(iy)] for ix, iy in t] for t in self.trajectories],
            "arrived": [bool(a) for a in self.arrived],
            "failed": [bool(f) for f in self.failed],
            "serving": [list(row) for row in self.serving],
        }


def team_planner_bytes(n_cells: int, max_steps: int) -> int:
    """The two-UAV planner's tables: the int8 argmax table and three float vectors' worth.

    Two value vectors, and room for the forward pass (a third vector's worth).
    """
    joint = (n_cells + 1) ** 2
    return (max_steps + 1) * joint + 3 * 8 * joint


def team_model_estimate(scenario: Scenario) -> int:
    """The bytes of the team model of ``scenario`` (`uavqirl.model.limits.team_model_bytes`)."""
    u, n = scenario.n_uavs, scenario.n_cells
    sampled = scenario.fading_rewards == "sampled"
    return team_model_bytes(u, n, len(scenario.users), has_pair_table(u, n, sampled), sampled)


def check_team_memory(scenario: Scenario, formulation: str | None = None, *,
                      model: bool = True, plan: bool = True, observation: str | None = None,
                      episodes: int = 0, every: int = 0) -> None:
    """Refuse, before anything is allocated, a team's work whose estimate is over the limit.

    The one check of every team command (``plan``, ``train``, a run of a sweep or a
    reproduction). It counts the team model (`uavqirl.model.teams.team.build_team_model`; not with
    ``model`` false: built already), the exact two-UAV planner's tables (with ``plan``, for two
    UAVs) and, with an ``observation``, the team learners of
    `uavqirl.agents.team.train_team` (every UAV's table, ``episodes`` per-episode arrays, a
    checkpoint every ``every``); raises `uavqirl.model.limits.MemoryLimitError` (a ValueError:
    one line with the estimate and the limit).
    """
    n, m, u = scenario.n_cells, scenario.max_steps, scenario.n_uavs
    users = len(scenario.users)
    sizes = team_model_estimate(scenario) if model else 0
    planning = plan and u == 2
    if planning:
        sizes += team_planner_bytes(n, m)
    where = grid_where(scenario.source, scenario.cells, m)
    what = ("the two-UAV planner's tables over steps x joint states" if planning
            else f"the team model of {u} UAVs")
    if observation is not None:
        own = n if resolve_formulation(scenario, formulation) == "paper" else 2 * n
        copies = n + 1 if observation == "others" else 1
        learners = team_learner_bytes(u, own, copies, n, users, episodes, every, m)
        per_episode = episodes * TRAIN_BYTES_PER_EPISODE
        if per_episode > sizes + learners - per_episode:  # the episodes' arrays dominate
            where = f"episodes = {episodes}"
        sizes += learners
        what = (f"a team of {u} learners (observation {observation})"
                + (" and the exact two-UAV planner that measures their quality"
                   if planning else ""))
    check_memory(sizes, where, what)


@numba.njit(cache=True)
def _team_dp(t: TeamArrays, k_first: int, k_last: int, choice: Any, cells: IntArray,
             status: Any, acts: IntArray, out: TeamBuffers, unused_rng: np.random.Generator,
             free: BoolArray, prev: FloatArray, cur: FloatArray) -> None:
    """Backward DP (module docstring) over steps left k_first..k_last; fills ``choice``.

    ``prev`` holds V at k_first - 1 (zeros at k = 0) and ``cur`` is scratch; the two swap every
    step, so V at k_last ends in ``prev`` after an even number of steps, else in ``cur``.
    ``free[c]``: whether a UAV may be in cell c (``n_cells + 1`` entries, the last, "gone",
    true). A joint state with a UAV in a blocked cell is never reached (a move into one
    rebounds, and starts are free), so it is skipped: its value is never read.
    """
    n = t.n_cells
    side = n + 1
    joint = side * side
    for k in range(k_first, k_last + 1):
        for s in range(joint):
            p0 = s // side
            p1 = s % side
            if p0 == n and p1 == n:
                cur[s] = 0.0
                continue
            if p0 == p1 or not (free[p0] and free[p1]):  # never reached
                cur[s] = -np.inf
                continue
            cells[0] = p0 if p0 < n else 0
            cells[1] = p1 if p1 < n else 0
            status[0] = FLYING if p0 < n else ARRIVED
            status[1] = FLYING if p1 < n else ARRIVED
            best = -np.inf
            best_a = 0
            for a in range(16):
                a0 = a // 4
                a1 = a % 4
                if (p0 == n and a0 != 0) or (p1 == n and a1 != 0):
                    continue
                acts[0] = a0
                acts[1] = a1
                total, done, _truncated = team_step_nb(t, cells, status, k, acts, out,
                                                    unused_rng)
                q = total
                if not done:
                    q0 = out.cell[0] if out.status[0] == FLYING else n
                    q1 = out.cell[1] if out.status[1] == FLYING else n
                    q += prev[q0 * side + q1]
                if q > best:
                    best = q
                    best_a = a
            cur[s] = best
            choice[k, s] = best_a
        prev, cur = cur, prev


def check_team_objective(objective: str) -> None:
    """Refuse (a one-line ValueError) any team objective but ``return``, the team return."""
    if objective != "return":
        raise ValueError(f"objective = {objective!r}: a team is planned for 'return' only (the "
                         "team return; ESUTR is a one-UAV objective)")


def plan_team(scenario: ScenarioLike, objective: str = "return",
              formulation: str | None = None,
              progress: Callable[[int], None] | None = None) -> TeamPlan:
    """The exact team optimum of a scenario of two UAVs (objective ``return`` only).

    ``progress``, if given, is called with the steps of the backward pass done since its last
    call (a few hundred calls in all, floor(E/T) steps together), after the memory check.
    Raises ValueError for another objective, for one UAV (use
    `uavqirl.model.planners.planning.plan`) and for three or more UAVs (the joint state space
    grows as (N1 N2)^U: refused).
    """
    sc = as_scenario(scenario)
    check_team_objective(objective)
    if sc.n_uavs != 2:
        raise ValueError(f"{sc.source}: uav.start_m: {sc.n_uavs} UAV(s); the exact team "
                         "planner solves two UAVs (one: uavqirl.plan; three or more: the "
                         "joint state space grows as (N1 N2)^U and is not planned)")
    name = resolve_formulation(sc, formulation)
    check_team_memory(sc, name)
    return plan_team_model(build_team_model(sc, name), progress)


PROGRESS_CHUNKS = 100
"""How many parts `plan_team_model`'s backward pass is cut into for its progress calls."""


def plan_team_model(team: TeamModel, progress: Callable[[int], None] | None = None
                    ) -> TeamPlan:
    """`plan_team` on an already built `uavqirl.model.teams.team.TeamModel` of two UAVs."""
    if team.n_uavs != 2:
        raise ValueError(f"a team of {team.n_uavs} UAVs: the exact planner solves two")
    team = team.expected()  # exact for the expected return: a step's reward is its mean
    n, m = team.arrays.n_cells, team.max_steps
    side = n + 1
    choice = np.zeros((m + 1, side * side), dtype=np.int8)
    out = new_buffers(2, team.arrays.user_rates.shape[1])
    free = np.append(team.models[0].scenario.free_cells().reshape(-1), True)
    buffers = (np.zeros(2, np.int64), np.zeros(2, np.int8), np.zeros(2, np.int64))
    prev, cur = np.zeros(side * side), np.zeros(side * side)
    chunk = max(1, -(-m // PROGRESS_CHUNKS)) if progress is not None else max(m, 1)
    for k_first in range(1, m + 1, chunk):  # the same steps in the same order, in parts
        k_last = min(k_first + chunk - 1, m)
        _team_dp(team.arrays, k_first, k_last, choice, *buffers, out,
                 np.random.default_rng(0), free, prev, cur)
        if (k_last - k_first + 1) % 2:
            prev, cur = cur, prev
        if progress is not None:
            progress(k_last - k_first + 1)
    cells = team.starts.copy()
    status = np.zeros(2, np.int8)
    paths = [[int(c)] for c in cells]
    serving = []
    forward = team.associating()  # every step says whom each user was served by
    total, left, steps = 0.0, m, 0
    while left > 0 and (status == FLYING).any():
        p = [int(cells[j]) if status[j] == FLYING else n for j in range(2)]
        a = int(choice[left, p[0] * side + p[1]])
        reward, done, truncated = forward.step(cells, status, left, np.array([a // 4, a % 4]),
                                               out)
        serving.append(tuple(int(v) for v in out.serving))
        total += reward
        steps += 1
        left -= 1
        for j in range(2):
            if status[j] == FLYING:
                paths[j].append(int(out.cell[j]))
        cells, status = out.cell.copy(), out.status.copy()
        if done or truncated:
            break
    unflat = team.models[0].scenario.unflat
    arrived = tuple(bool(s == ARRIVED) for s in status)
    return TeamPlan(
        objective="return", formulation=team.formulation, value=total, steps=steps,
        reached_destination=all(arrived), trajectory=[],
        trajectories=tuple(tuple(unflat(c) for c in path) for path in paths),
        arrived=arrived, failed=tuple(bool(s == FAILED) for s in status),
        serving=tuple(serving))
