"""Exact optimal planning: the ground truth the learners are measured against.

Two objectives, both solved exactly by dynamic programming over the arrays of
`uavqirl.model.uav.mdp.build_model` (one definition of the model for the planner, the environment
and the learners):

``return``
    The maximum return of the scenario's MDP under a formulation (``paper`` or ``arrive``): the
    same rewards (rates, the arrival bonus, the boundary reward, ``arrive``'s failure reward),
    termination on arrival, ``arrive``'s failure termination, truncation after floor(E/T)
    steps. Backward DP over (steps left, cell), vectorised over cells and actions::

        Q_k(c, a) = r_k(c, a) + (0 if the step terminates else V_{k-1}(next_cell[c, a]))
        V_k(c)    = max_a Q_k(c, a),     V_0 = 0

    where "terminates" is ``arrives[c, a]`` or, under ``arrive``, a failure
    (``k - 1 < distance[next]`` without arriving), and r_k is ``reward[c, a]``, or
    ``failure_reward`` for a failure (`uavqirl.model.uav.mdp.step_rule`); truncation needs no term
    of
    its own since V_0 = 0. The argmax action of every (steps left, cell) is kept (int8; ties to the
    lowest action index) and an optimal trajectory is read forward from the start.

``esutr``
    Problem (3) of the paper, whatever the formulation: maximise (1/F) sum_{f=1..F} R(L_f) over
    trajectories that reach the destination with no rebound, in F <= floor(E/T) steps, ending
    at their first arrival (the sum counts the destination's own rate, not the bonus). Forward
    DP over rebound-free walks that avoid the destination before their last step::

        best_0 = 0 at the start, -inf elsewhere
        best_f(c) = R(c) + max_{p -> c} best_{f-1}(p)      (p != destination)

    and the optimum is max_f best_f(destination) / f, read back through the stored predecessor
    moves (int8; ties to the lowest action index of the move into the cell, then the fewest
    steps). Walks may revisit cells (loitering is allowed).

Every returned trajectory re-evaluates (`uavqirl.model.uav.mdp.evaluate_trajectory`) to the reported
value bit for bit: values are summed forward along the trajectory in the evaluator's order.

Memory: each DP keeps one int8 table of (floor(E/T) + 1) x N1 N2 entries (100 x 100 cells and 900
steps: about 9 MB) plus a few float vectors over the cells. Both are estimated from the sizes
before anything is allocated (`uavqirl.model.limits.planner_bytes`); over the memory limit the
planner raises `uavqirl.model.limits.MemoryLimitError` (a ValueError).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from uavqirl.model.limits import check_memory, grid_where, model_bytes, planner_bytes
from uavqirl.model.planners.plans import OBJECTIVES, Plan
from uavqirl.model.scenarios.scenario import ScenarioLike, as_scenario
from uavqirl.model.uav.mdp import Model, build_model, resolve_formulation

if TYPE_CHECKING:
    from uavqirl.model.planners.team_interval import TeamInterval

__all__ = [
    "OBJECTIVES",
    "Plan",
    "best_shortest_path_esutr",
    "check_plan_memory",
    "esutr_by_steps",
    "plan",
    "plan_model",
    "return_dp",
]


# ---------------------------------------------------------------------------------------------
# Public entry points
# ---------------------------------------------------------------------------------------------
def _check_objective(objective: str) -> None:
    if objective not in OBJECTIVES:
        raise ValueError(
            f"objective = {objective!r}: must be one of " + ", ".join(repr(o) for o in OBJECTIVES)
        )


def _model(scenario: ScenarioLike | Model, formulation: str | None = None) -> Model:
    if isinstance(scenario, Model):
        return scenario
    sc = as_scenario(scenario)
    check_plan_memory(sc.source, sc.cells, sc.max_steps, len(sc.users))
    return build_model(sc, formulation)


def check_plan_memory(source: str, cells: tuple[int, int], max_steps: int, users: int = 0
                      ) -> None:
    """Refuse a plan whose estimate (its model's arrays, its tables) is over the memory limit.

    ``users`` > 0 counts the model's arrays too (a plan that builds its model); raises
    `uavqirl.model.limits.MemoryLimitError`, before any allocation.
    """
    n = cells[0] * cells[1]
    estimate = planner_bytes(n, max_steps) + (model_bytes(n) if users else 0)
    check_memory(estimate, grid_where(source, cells, max_steps),
                 "the exact planner's tables over steps x cells")


def plan(scenario: ScenarioLike, objective: str = "return", formulation: str | None = None
         ) -> Plan | TeamInterval:
    """The exact optimum of ``objective`` on ``scenario`` (a `Scenario`, preset name or path).

    ``formulation`` (precedence: this argument, the scenario's ``[mdp]``, ``paper``) defines the
    MDP of the ``return`` objective; ``esutr`` is problem (3) whatever the formulation.
    Raises ValueError for an unknown objective or formulation. A scenario of two UAVs gets the
    exact team optimum (`uavqirl.model.planners.team_planning.plan_team`, a `TeamPlan`: objective
    ``return`` only). Three to `uavqirl.model.planners.team_interval.MAX_TEAM_UAVS` UAVs get the
    best-response plan with the certified interval on the optimum
    (`uavqirl.model.planners.team_interval.team_interval`, a `TeamInterval`: ``value`` the
    plan's replayed return, ``lower_bound``, ``upper_bound``, ``gap``; ``return`` only); more
    are refused (a one-line ValueError).
    """
    _check_objective(objective)
    sc = as_scenario(scenario)
    if sc.n_uavs > 2:
        from uavqirl.model.planners.team_interval import team_interval
        from uavqirl.model.planners.team_planning import check_team_objective

        check_team_objective(objective)
        return team_interval(sc, formulation)
    if sc.n_uavs > 1:
        from uavqirl.model.planners.team_planning import plan_team

        return plan_team(sc, objective, formulation)
    resolve_formulation(sc, formulation)  # a bad formulation fails before any work
    return plan_model(_model(sc, formulation), objective)


def plan_model(model: Model, objective: str = "return") -> Plan:
    """`plan` on an already built `uavqirl.model.uav.mdp.Model` (its formulation applies)."""
    _check_objective(objective)
    if objective == "return":
        return _plan_return(model)
    return _plan_esutr(model, shortest_only=False)


def best_shortest_path_esutr(scenario: ScenarioLike | Model) -> Plan:
    """The best ESUTR among the trajectories with the fewest steps (no rebound, arriving).

    That is best_{d}(destination) / d with d the fewest steps from the start to the destination:
    the model's ``distance`` of the start, the breadth-first distance through free cells (the
    Manhattan distance in cells on an open field). The quality benchmarks' reference for "fly
    straight home".
    """
    return _plan_esutr(_model(scenario), shortest_only=True)


def esutr_by_steps(scenario: ScenarioLike | Model) -> NDArray[np.float64]:
    """The best ESUTR for each flight length: ``out[F]`` for F = 0..floor(E/T).

    ``out[F]`` is the ESUTR optimum over rebound-free trajectories that first reach the
    destination at step F, NaN where there is none (F = 0, F below the distance, and F of the
    wrong parity on the grid). ``np.nanmax(out)`` is the ``esutr`` objective's value.
    """
    model = _model(scenario)
    sums, _, _ = _esutr_dp(model, model.max_steps, stop_at_first=False)
    out = np.full(sums.shape, np.nan)
    f = np.arange(sums.size)
    ok = np.isfinite(sums)
    out[ok] = sums[ok] / f[ok]
    return out


# ---------------------------------------------------------------------------------------------
# Objective "return": backward DP over (steps left, cell)
# ---------------------------------------------------------------------------------------------
def return_dp(model: Model) -> tuple[NDArray[np.float64], NDArray[np.int8]]:
    """V_M over the cells and the argmax table ``choice[k, c]`` (k steps left, int8).

    Row 0 of ``choice`` is unused (no step is taken with 0 steps left).
    """
    m, n = model.max_steps, model.n_cells
    _check_model_plan(model)
    nxt, reward, arrives = model.next_cell, model.reward, model.arrives
    arrive_rule = model.formulation_code == 1
    dist_next = model.distance[nxt]  # (n, 4): distance of the cell each action leads to
    choice = np.zeros((m + 1, n), dtype=np.int8)
    value = np.zeros(n, dtype=np.float64)  # V_0
    for k in range(1, m + 1):
        left = k - 1  # steps left after this step
        if arrive_rule:
            fails = ~arrives & (dist_next > left)  # the destination is out of reach
            terminates = arrives | fails
            step_reward = np.where(fails, model.failure_reward, reward)
        else:
            terminates, step_reward = arrives, reward
        q = step_reward + np.where(terminates, 0.0, value[nxt])
        best = np.argmax(q, axis=1)  # first maximum: ties to the lowest action index
        choice[k] = best
        value = np.take_along_axis(q, best[:, None], axis=1)[:, 0]
    return value, choice


def _plan_return(model: Model) -> Plan:
    _, choice = return_dp(model)
    cell, left = model.start, model.max_steps
    cells = [cell]
    total = 0.0
    reached = False
    while left > 0:
        res = model.step(cell, left, int(choice[left, cell]))  # `step_rule`, as the DP's terms
        left -= 1
        reached = res.arrived
        total += res.reward  # summed forward, as `evaluate_actions` sums
        cells.append(res.cell)
        cell = res.cell
        if res.terminated:
            break
    unflat = model.scenario.unflat
    return Plan(
        objective="return", formulation=model.formulation, value=total, steps=len(cells) - 1,
        reached_destination=reached, trajectory=[unflat(c) for c in cells],
    )


# ---------------------------------------------------------------------------------------------
# Objective "esutr": forward DP over rebound-free walks
# ---------------------------------------------------------------------------------------------
def _check_model_plan(model: Model) -> None:
    sc = model.scenario
    check_plan_memory(sc.source, sc.cells, model.max_steps)


def _predecessors(model: Model) -> NDArray[np.int64]:
    """``pred[c, a]``: the cell whose in-area move ``a`` leads to ``c``; ``n_cells`` if none.

    Built from ``next_cell`` and ``bumped``: a fixed in-area move is one-to-one on the grid.
    """
    n = model.n_cells
    pred = np.full((n, 4), n, dtype=np.int64)
    for a in range(4):
        src = np.flatnonzero(~model.bumped[:, a])
        dst = model.next_cell[src, a]
        if np.unique(dst).size != dst.size:  # pragma: no cover - impossible on a grid
            raise ValueError(f"action {a} maps two cells onto one")
        pred[dst, a] = src
    return pred


def _esutr_dp(model: Model, f_max: int, stop_at_first: bool
              ) -> tuple[NDArray[np.float64], NDArray[np.int8], NDArray[np.int64]]:
    """Forward DP: (best_f(destination) for f = 0..F, the predecessor-move table, pred).

    ``sums[f]`` is -inf where no rebound-free walk first reaches the destination at step f.
    With ``stop_at_first`` the DP stops at the first f that reaches it (``sums`` is cut there).
    """
    n, dest = model.n_cells, model.destination
    _check_model_plan(model)
    pred = _predecessors(model)
    rate = model.reward_field
    cur = np.full(n + 1, -np.inf)  # index n: the "no predecessor" pad, always -inf
    cur[model.start] = 0.0
    choice = np.zeros((f_max + 1, n), dtype=np.int8)
    sums = np.full(f_max + 1, -np.inf)
    for f in range(1, f_max + 1):
        cand = cur[pred]  # (n, 4)
        best = np.argmax(cand, axis=1)  # ties to the lowest action index of the move in
        choice[f] = best
        # best_{f-1}(p) + R(c): the running sum grows forward, in `esutr_of`'s order
        cur[:n] = np.take_along_axis(cand, best[:, None], axis=1)[:, 0] + rate
        sums[f] = cur[dest]
        cur[dest] = -np.inf  # a walk may not pass through the destination before its end
        if stop_at_first and np.isfinite(sums[f]):
            return sums[: f + 1], choice[: f + 1], pred
    return sums, choice, pred


def _plan_esutr(model: Model, shortest_only: bool) -> Plan:
    f_max = int(model.distance[model.start]) if shortest_only else model.max_steps
    sums, choice, pred = _esutr_dp(model, min(f_max, model.max_steps), stop_at_first=shortest_only)
    feasible = np.isfinite(sums)
    if not feasible.any():  # pragma: no cover - Scenario validation rules this out
        raise ValueError("the destination cannot be reached within floor(E/T) steps")
    if shortest_only:
        steps = sums.size - 1
        if steps != f_max:  # pragma: no cover - the model's distance and the DP disagree
            raise AssertionError(f"the fewest steps are {steps}, the model's distance {f_max}")
    else:
        lengths = np.arange(sums.size)
        ratio = np.full(sums.size, -np.inf)
        ratio[feasible] = sums[feasible] / lengths[feasible]
        steps = int(np.argmax(ratio))  # ties to the fewest steps
    cell = model.destination
    cells = [cell]
    for f in range(steps, 0, -1):
        cell = int(pred[cell, int(choice[f, cell])])
        cells.append(cell)
    cells.reverse()
    if cells[0] != model.start:  # pragma: no cover - a broken DP
        raise AssertionError("ESUTR reconstruction does not start at the start")
    value = float(sums[steps]) / steps
    if not math.isfinite(value):  # pragma: no cover
        raise AssertionError("ESUTR optimum is not finite")
    unflat = model.scenario.unflat
    return Plan(
        objective="esutr", formulation=model.formulation, value=value, steps=steps,
        reached_destination=True, trajectory=[unflat(c) for c in cells],
    )
