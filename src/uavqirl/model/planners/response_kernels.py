"""The compiled kernels of the best-response team planner (`best_response`).

`replay_kernel` flies joint actions through the one joint step
(`uavqirl.model.teams.team.team_step`, compiled); `respond_kernel` is one UAV's best response
to the others' fixed flights, a backward dynamic programme (`best_response` states it);
`own_step_table` tabulates a UAV's own step for it; `normalize_kernel` makes the stays of the
fixed flights independent of the UAV that caused them where it can.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

from uavqirl.model.arrays import BoolArray, FloatArray, IntArray
from uavqirl.model.teams.team import ARRIVED, FLYING, TeamArrays, TeamBuffers, team_step_nb

__all__ = ["Int8Array", "normalize_kernel", "own_step_table", "replay_kernel", "respond_kernel",
           "same_others"]

Int8Array = NDArray[np.int8]


@numba.njit(cache=True)
def replay_kernel(t: TeamArrays, starts: IntArray, status0: Int8Array, actions: IntArray, j: int,
                  choice: Int8Array, cells: IntArray, status: Int8Array, rewards: FloatArray,
                  out: TeamBuffers, rng: np.random.Generator) -> tuple[float, int]:
    """Fly ``actions`` (steps x UAVs) from ``starts`` through the joint step; (return, steps).

    ``status0[i]``: FLYING, or ARRIVED for a UAV left out (absent from the start). Fills
    ``cells`` and ``status`` (steps + 1 rows) and ``rewards``. With ``j >= 0`` UAV j's action
    of each step is read from ``choice[steps left, its cell]`` (a best response's table) and
    written into ``actions``. The team rewards are summed in step order.
    """
    m = actions.shape[0]
    u_count = starts.shape[0]
    for i in range(u_count):
        cells[0, i] = starts[i]
        status[0, i] = status0[i]
    total = 0.0
    steps = 0
    for s in range(m):
        flying = False
        for i in range(u_count):
            flying = flying or status[s, i] == FLYING
        if j >= 0:
            a = 0
            if status[s, j] == FLYING:
                a = choice[m - s, cells[s, j]]
                a = max(a, 0)
            actions[s, j] = a
        if not flying:
            for i in range(u_count):
                cells[s + 1, i] = cells[s, i]
                status[s + 1, i] = status[s, i]
                rewards[s, i] = 0.0
            continue
        r, _done, _truncated = team_step_nb(t, cells[s], status[s], m - s, actions[s], out, rng)
        total += r
        steps = s + 1
        for i in range(u_count):
            cells[s + 1, i] = out.cell[i]
            status[s + 1, i] = out.status[i]
            rewards[s, i] = out.reward[i]
    return total, steps


@numba.njit(cache=True)
def same_others(out: TeamBuffers, cells: IntArray, status: Int8Array, s: int, j: int) -> bool:
    """Whether the step gave every UAV flying at step s but j its fixed new cell and status."""
    for i in range(cells.shape[1]):
        if i != j and status[s, i] == FLYING and (
                out.cell[i] != cells[s + 1, i] or out.status[i] != status[s + 1, i]):
            return False
    return True


@numba.njit(cache=True)
def normalize_kernel(t: TeamArrays, actions: IntArray, cells: IntArray, status: Int8Array,
                     out: TeamBuffers, rng: np.random.Generator) -> int:
    """Give a UAV that stayed by collision its lowest bumping action where nothing changes.

    For every step and UAV that stayed without bumping: the lowest action that bumps it from
    its cell, kept if the joint step of that step gives every UAV the same new cell and status
    (the flights, hence the rewards, are then unchanged). Returns how many were changed.
    """
    m = actions.shape[0]
    u_count = cells.shape[1]
    changed = 0
    for s in range(m):
        for i in range(u_count):
            c = cells[s, i]
            if status[s, i] != FLYING or cells[s + 1, i] != c:
                continue
            old = actions[s, i]
            if t.bumped[i, c, old]:
                continue
            bump = -1
            for a in range(4):
                if t.bumped[i, c, a]:
                    bump = a
                    break
            if bump < 0:
                continue
            actions[s, i] = bump
            team_step_nb(t, cells[s], status[s], m - s, actions[s], out, rng)
            if same_others(out, cells, status, s, -1):
                changed += 1
            else:
                actions[s, i] = old
    return changed


@numba.njit(cache=True)
def own_step_table(solo: TeamArrays, m: int, free: BoolArray, cell: IntArray, status: Int8Array,
                   reward: FloatArray, serves: BoolArray, threshold: IntArray,
                   out: TeamBuffers, rng: np.random.Generator) -> None:
    """UAV j's own step (`team_step` of j alone) from every free cell, action and steps left.

    Tabulated in two pieces over the steps left k: index 0 of ``cell``, ``status``,
    ``reward`` and ``serves`` (whether j serves from its new cell) for k <= ``threshold[c, a]``,
    index 1 above (under ``arrive`` a failure is the first piece; under ``paper`` there is only
    the second). Every k from 1 to ``m`` is stepped and checked to fall in its piece.
    """
    one_cell = np.zeros(1, np.int64)
    one_status = np.zeros(1, np.int8)
    one_action = np.zeros(1, np.int64)
    for c in range(free.shape[0]):
        if not free[c]:
            continue
        for a in range(4):
            thr = 0
            for k in range(m, 0, -1):  # from the most steps left down
                one_cell[0] = c
                one_status[0] = FLYING
                one_action[0] = a
                team_step_nb(solo, one_cell, one_status, k, one_action, out, rng)
                nc = out.cell[0]
                st = out.status[0]
                r = out.reward[0]
                sv = st == FLYING and not out.rebounded[0]
                p = 1 if thr == 0 else 0
                same = (nc == cell[p, c, a] and st == status[p, c, a] and r == reward[p, c, a]
                        and sv == serves[p, c, a])
                if k == m or (thr == 0 and not same):
                    if k < m:
                        thr = k
                        p = 0
                    cell[p, c, a] = nc
                    status[p, c, a] = st
                    reward[p, c, a] = r
                    serves[p, c, a] = sv
                elif not same:
                    raise AssertionError("a UAV's own step is not two pieces over the steps "
                                         "left")
            threshold[c, a] = thr


@numba.njit(cache=True)
def respond_kernel(t: TeamArrays, j: int, start: int, cells: IntArray, status: Int8Array,
                   actions: IntArray, free: BoolArray, own_cell: IntArray, own_status: Int8Array,
                   own_reward: FloatArray, own_serves: BoolArray, own_threshold: IntArray,
                   choice: Int8Array, out: TeamBuffers, rng: np.random.Generator) -> float:
    """UAV j's best response to the fixed flights (module docstring); fills ``choice``.

    ``cells``, ``status`` (steps + 1 rows) and ``actions`` (steps rows) are the fixed joint
    flight (j's own column is ignored); ``own_*`` UAV j's own step (`own_step_table`).
    ``choice[k, c]``: the best allowed action with k steps left in cell c (-1: none; ties to
    the lowest index). Returns V at j's start with every step left (-inf: infeasible).
    """
    n = t.n_cells
    u_count = cells.shape[1]
    m = actions.shape[0]
    n_users = t.user_rates.shape[1]
    prev = np.zeros(n)
    cur = np.zeros(n)
    gain = np.zeros(n)
    best_other = np.zeros(n_users)
    mark_target = np.full(n, -1, np.int64)  # the step at which another UAV targets the cell
    mark_cell = np.full(n, -1, np.int64)  # the step at which another flying UAV is in it
    c_buf = np.zeros(u_count, np.int64)
    s_buf = np.zeros(u_count, np.int8)
    a_buf = np.zeros(u_count, np.int64)
    next_cell = t.next_cell
    user_rates = t.user_rates
    reward_field = t.reward_field
    gone_ok = True  # j gone from the next step on leaves the fixed flights as they are
    for k in range(1, m + 1):
        s = m - k
        others = False
        for i in range(u_count):
            c_buf[i] = cells[s, i]
            s_buf[i] = status[s, i]
            a_buf[i] = actions[s, i]
        s_buf[j] = ARRIVED  # the step without j
        for i in range(u_count):
            if i != j and s_buf[i] == FLYING:
                others = True
                mark_cell[c_buf[i]] = s
                mark_target[next_cell[i, c_buf[i], a_buf[i]]] = s
        base = 0.0
        ok = True
        n_serving = 0
        best_other[:] = 0.0
        if others:
            base, _done, _truncated = team_step_nb(t, c_buf, s_buf, k, a_buf, out, rng)
            ok = same_others(out, cells, status, s, j)
            for i in range(u_count):  # the others serving in the fixed flight, their rates
                if (i != j and s_buf[i] == FLYING and status[s + 1, i] == FLYING
                        and cells[s + 1, i] != cells[s, i]):
                    n_serving += 1
                    nc = cells[s + 1, i]
                    for q in range(n_users):
                        best_other[q] = max(best_other[q], user_rates[nc, q])
        for c in range(n):
            if n_serving == 0:
                gain[c] = reward_field[c]
            else:
                g = 0.0
                for q in range(n_users):
                    d = user_rates[c, q] - best_other[q]
                    if d > 0.0:
                        g += d
                gain[c] = g
        for c in range(n):
            if not free[c] or mark_cell[c] == s:  # never j's cell at this step
                cur[c] = -np.inf
                choice[k, c] = -1
                continue
            into_c = mark_target[c] == s
            best = -np.inf
            best_a = -1
            for a in range(4):
                target = next_cell[j, c, a]
                if not (into_c or mark_target[target] == s or mark_cell[target] == s):
                    if not ok:  # the others need j elsewhere at this step
                        continue
                    p = 0 if k <= own_threshold[c, a] else 1
                    new_status = own_status[p, c, a]
                    nc = own_cell[p, c, a]
                    r = gain[nc] if own_serves[p, c, a] else own_reward[p, c, a]
                else:
                    c_buf[j] = c
                    s_buf[j] = FLYING
                    a_buf[j] = a
                    total, _done, _truncated = team_step_nb(t, c_buf, s_buf, k, a_buf, out,
                                                            rng)
                    s_buf[j] = ARRIVED
                    if not same_others(out, cells, status, s, j):
                        continue
                    r = total - base
                    new_status = out.status[j]
                    nc = out.cell[j]
                if new_status == FLYING:
                    q_value = r + prev[nc]
                elif gone_ok:
                    q_value = r
                else:
                    continue
                if q_value > best:
                    best = q_value
                    best_a = a
            cur[c] = best
            choice[k, c] = best_a
        gone_ok = gone_ok and ok
        prev, cur = cur, prev
    value: float = prev[start]
    return value
