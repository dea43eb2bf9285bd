"""A joint flight for a team of any size, by best response: a lower bound with its plan.

The exact team optimum (`uavqirl.model.planners.team_planning`) stops at two UAVs; for any
number of UAVs this module finds a good joint flight and its value, which is a lower bound on
the team optimum of the formulation's MDP (the same maximum team return).

A joint plan is one action per UAV per joint step. Its value is its forward replay
(`replay_team`): the joint actions flown from the starts through the one joint step
(`uavqirl.model.teams.team.team_step`, compiled), the team rewards summed in step order
(expected-rate rewards). The plan is therefore a real joint flight: stepped in
`uavqirl.multi.parallel_env` with the same actions it earns the same sum.

Best response
-------------
With the other UAVs' flights fixed (their cells and statuses at every step, and their actions),
UAV j is planned exactly by a backward dynamic programme over (steps left k, its cell c) while
it flies, and "gone" once it has arrived or failed::

    V_k(c) = max over allowed actions a of  r_k(c, a) + (V_{k-1}(c') while j flies,
                                                    0 once it is gone),     V_0 = 0

(under ``arrive`` the homebound flag and a failure are functions of the cell and the steps
left, so they need no state of their own). r_k is j's marginal contribution to the team reward
of the step: the team reward with j minus the team reward of the same step without j. Where
j serves from its new cell, each user moves to j only where j's expected rate beats the best
rate of the serving UAVs fixed at that step (the association rule; a tie changes no rate), so
the contribution is sum_k (r_k(c') - best_k)^+, or R(c') where no other UAV serves; otherwise
it is j's own reward (the boundary reward for a rebound, the bonus on arrival, -bonus for a
failure). Summed over the steps, the team reward without j is a constant, so the programme
maximises the team return exactly, up to rounding (the plan's value is its replay in any case).

An action of j is allowed only if it leaves every other UAV's flight as fixed under the
collision rule: the joint step (`team_step`, with the others' fixed actions and j's) must give
every other flying UAV its fixed new cell and status. So j may not target the cell another UAV
moves into (both would rebound), swap cells with one, or stay (its rebounds against the
boundary, a blocked cell or another UAV are stays) in a cell another UAV moves into; it may
follow a UAV into the cell it vacates, and arrived and failed UAVs are gone (no cell). A move
of j into the cell of a UAV that stays rebounds j alone: allowed, as the stay it is. An action
that touches no other UAV's cell or target is decided by j's step alone (`team_step` of UAV j
as a team of one) and the others step as without j; one that does is decided by the whole
joint step. Where no action is allowed the state is infeasible (value -inf), so the programme
avoids it, and so is "gone" at a step from which the others' fixed flights need j (a UAV that
rebounded off j would move on without it). j's current flight is always allowed (the fixed
flights are its replay), so the best response is never worse than it; if j's start has no
feasible plan at all (a start built without j), j keeps its old flight, or, in a sequential
start, flies its one-UAV optimum and the replay decides.

Before each round of best responses the stays are made independent of the UAV that caused
them where the flights allow: a UAV that stays at a step without having bumped (it collided)
gets the lowest action that bumps it from its cell (the edge, a blocked cell), where it has
one and the joint step of that step gives every UAV the same new cell and status with it.

Search
------
Starts: the UAVs in index order, in reversed order and in ``orders`` seeded random orders
(`numpy.random.default_rng` of ``seed``; repeated orders are tried once), each built
sequentially: the first UAV of the order planned alone (the others absent), the next against
it, and so on, then the whole plan replayed; and the ``starts`` given (joint flights, such as
the learners' greedy ones, one action sequence per UAV). From each start, passes over the UAVs
(in the start's order): each UAV's best response replaces its actions only if the replayed team
return strictly improves (by more than a relative `IMPROVEMENT_RTOL`, rounding), so the loop
ends; it stops after a pass with no improvement. The best replayed plan over the starts is
returned (ties to the first start).

Cost: each best response is O(floor(E/T) x N1 N2 x 4) steps of one UAV, plus the joint steps of
the few actions near another UAV; memory one int8 table of (floor(E/T) + 1) x N1 N2 entries.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from uavqirl.model.arrays import FloatArray, IntArray
from uavqirl.model.limits import check_memory, grid_where
from uavqirl.model.planners.response_kernels import (
    Int8Array,
    normalize_kernel,
    own_step_table,
    replay_kernel,
    respond_kernel,
)
from uavqirl.model.scenarios.scenario import ScenarioLike, as_scenario
from uavqirl.model.teams.team import (
    ARRIVED,
    FAILED,
    FLYING,
    TeamModel,
    build_team_model,
    new_buffers,
)

__all__ = ["IMPROVEMENT_RTOL", "StartRecord", "TeamResponsePlan", "plan_team_best_response",
           "replay_team", "response_bytes", "response_starts"]

IMPROVEMENT_RTOL = 1e-12
"""A best response is taken only if it raises the replayed team return by more than this,
relative to the larger of the two returns' magnitudes (smaller changes are rounding)."""



class StartRecord(NamedTuple):
    """One start of the search: its label, its replayed return before and after the passes."""

    label: str
    initial_value: float
    value: float
    passes: int
    improvements: int


@dataclass(frozen=True)
class TeamResponsePlan:
    """The best joint flight found by best response, and how it was found.

    ``value`` is its replayed team return (physical units), a lower bound on the team optimum;
    ``steps`` the joint steps until the last UAV left or the budget ran out.
    ``trajectories[j]`` lists UAV j's cells (ix, iy), its start first, one entry per step while
    it flew (until it arrived or failed, or the episode ended); ``actions[j]`` its actions at
    those steps (one fewer entry); ``returns[j]`` the sum of its own rewards; ``arrived[j]``
    and ``failed[j]`` how it left. ``start`` labels the start the plan came from, ``passes``
    and ``improvements`` that start's passes and accepted best responses; ``starts`` records
    every start tried; ``best_responses`` counts the dynamic programmes solved in all;
    ``wall_s`` the planner's wall-clock seconds.
    """

    formulation: str
    value: float
    steps: int
    trajectories: tuple[tuple[tuple[int, int], ...], ...]
    actions: tuple[tuple[int, ...], ...]
    returns: tuple[float, ...]
    arrived: tuple[bool, ...]
    failed: tuple[bool, ...]
    start: str
    passes: int
    improvements: int
    starts: tuple[StartRecord, ...]
    best_responses: int
    wall_s: float

    @property
    def reached_destination(self) -> bool:
        """Whether every UAV arrived."""
        return all(self.arrived)

    def to_json_dict(self) -> dict[str, Any]:
        """The plan as JSON-ready fields (cells as [ix, iy] lists)."""
        return {
            "formulation": self.formulation,
            "value": float(self.value),
            "steps": int(self.steps),
            "n_uavs": len(self.trajectories),
            "trajectories": [[[int(ix), int(iy)] for ix, iy in t] for t in self.trajectories],
            "actions": [list(a) for a in self.actions],
            "returns": [float(r) for r in self.returns],
            "arrived": list(self.arrived),
            "failed": list(self.failed),
            "start": self.start,
            "passes": self.passes,
            "improvements": self.improvements,
            "starts": [s._asdict() for s in self.starts],
            "best_responses": self.best_responses,
            "wall_s": float(self.wall_s),
        }


# ---------------------------------------------------------------------------------------------
# The search
# ---------------------------------------------------------------------------------------------
class _Flight(NamedTuple):
    """A replayed joint plan."""

    value: float
    steps: int
    actions: IntArray
    cells: IntArray
    status: Int8Array
    rewards: FloatArray


class _Planner:
    """One team's arrays, buffers and kernels' calls."""

    def __init__(self, team: TeamModel) -> None:
        self.team = team
        self.arrays = team.arrays
        self.u = team.n_uavs
        self.m = team.max_steps
        self.n = team.arrays.n_cells
        self.starts = team.starts
        self.free = np.ascontiguousarray(
            team.models[0].scenario.free_cells().reshape(-1), dtype=np.bool_)
        self.out = new_buffers(self.u, team.arrays.user_rates.shape[1])
        self.solo_out = new_buffers(1, team.arrays.user_rates.shape[1])
        self.rng = np.random.default_rng(0)  # expected rewards: nothing is drawn
        self.choice = np.zeros((self.m + 1, self.n), np.int8)
        self.no_choice = np.zeros((1, 1), np.int8)
        self.best_responses = 0
        self._own: dict[int, tuple[Any, ...]] = {}

    def own(self, j: int) -> tuple[Any, ...]:
        """UAV j's own step tabulated (`own_step_table` of its arrays as a team of one)."""
        if j not in self._own:
            a = self.arrays
            solo = a._replace(
                next_cell=np.ascontiguousarray(a.next_cell[j:j + 1]),
                bumped=np.ascontiguousarray(a.bumped[j:j + 1]),
                arrives=np.ascontiguousarray(a.arrives[j:j + 1]),
                distance=np.ascontiguousarray(a.distance[j:j + 1]),
                pair_reward=np.zeros((0, 2)))
            shape = (2, self.n, 4)
            table = (np.zeros(shape, np.int64), np.zeros(shape, np.int8), np.zeros(shape),
                     np.zeros(shape, np.bool_), np.zeros((self.n, 4), np.int64))
            own_step_table(solo, self.m, self.free, *table, self.solo_out, self.rng)
            self._own[j] = table
        return self._own[j]

    def replay(self, actions: IntArray, present: Sequence[int] | None = None, j: int = -1
               ) -> _Flight:
        """Replay ``actions`` (a copy; UAV j's read from ``self.choice`` with j >= 0)."""
        acts = np.ascontiguousarray(actions, dtype=np.int64).copy()
        status0 = np.zeros(self.u, np.int8)
        if present is not None:
            status0[:] = ARRIVED
            status0[list(present)] = FLYING
        cells = np.zeros((self.m + 1, self.u), np.int64)
        status = np.zeros((self.m + 1, self.u), np.int8)
        rewards = np.zeros((self.m, self.u))
        value, steps = replay_kernel(self.arrays, self.starts, status0, acts, j,
                               self.choice if j >= 0 else self.no_choice, cells, status,
                               rewards, self.out, self.rng)
        return _Flight(float(value), int(steps), acts, cells, status, rewards)

    def respond(self, j: int, flight: _Flight) -> float:
        """UAV j's best response to ``flight`` (into ``self.choice``); V at its start."""
        self.best_responses += 1
        cell, status, reward, serves, threshold = self.own(j)
        return float(respond_kernel(self.arrays, j, int(self.starts[j]), flight.cells,
                                    flight.status, flight.actions, self.free, cell, status,
                                    reward, serves, threshold, self.choice, self.out, self.rng))

    def normalize(self, flight: _Flight) -> None:
        """`normalize_kernel` on ``flight``'s actions, in place (its flights unchanged)."""
        normalize_kernel(self.arrays, flight.actions, flight.cells, flight.status, self.out,
                         self.rng)

    def sequential(self, order: Sequence[int]) -> _Flight:
        """The sequential start: each UAV of ``order`` planned against those before it."""
        actions = np.zeros((self.m, self.u), np.int64)
        for q, j in enumerate(order):
            fixed = self.replay(actions, present=order[:q])
            self.normalize(fixed)
            if not np.isfinite(self.respond(j, fixed)):
                self.respond(j, self.replay(actions, present=()))  # j alone
            actions = self.replay(fixed.actions, present=order[:q + 1], j=j).actions
        return self.replay(actions)

    def improve(self, flight: _Flight, order: Sequence[int]) -> tuple[_Flight, int, int]:
        """Best-response passes over ``order`` until one improves nothing.

        Returns (the plan, the passes, the best responses taken).
        """
        self.normalize(flight)
        passes = improvements = 0
        improved = True
        while improved:
            improved = False
            passes += 1
            for j in order:
                if not np.isfinite(self.respond(j, flight)):
                    continue  # j keeps its flight
                candidate = self.replay(flight.actions, j=j)
                scale = max(abs(candidate.value), abs(flight.value))
                if candidate.value - flight.value > IMPROVEMENT_RTOL * scale:
                    flight = candidate
                    self.normalize(flight)
                    improvements += 1
                    improved = True
        return flight, passes, improvements


def _team(scenario_or_model: ScenarioLike | TeamModel, formulation: str | None) -> TeamModel:
    if isinstance(scenario_or_model, TeamModel):
        if formulation is not None and formulation != scenario_or_model.formulation:
            raise ValueError(f"formulation = {formulation!r}: the team model given is "
                             f"{scenario_or_model.formulation!r}")
        return scenario_or_model.expected()
    sc = as_scenario(scenario_or_model)
    team = build_team_model(sc, formulation)
    return team.expected()


def response_bytes(n_uavs: int, n_cells: int, max_steps: int) -> int:
    """The planner's tables: the int8 choice table and a few replays' arrays."""
    return (max_steps + 1) * n_cells + 8 * (max_steps + 1) * n_uavs * 25 + 8 * 10 * n_cells


def _check_memory(team: TeamModel) -> None:
    """`response_bytes` against the memory limit."""
    u, m, n = team.n_uavs, team.max_steps, team.arrays.n_cells
    sc = team.models[0].scenario
    check_memory(response_bytes(u, n, m), grid_where(sc.source, sc.cells, m),
                 "the best-response planner's tables over steps x cells")


def _joint_actions(team: TeamModel, actions: Sequence[Sequence[int]] | NDArray[Any],
                   what: str) -> IntArray:
    """One action sequence per UAV as a (steps, UAVs) array, padded with 0 (cut at the budget).

    Raises ValueError for the wrong number of UAVs or an action outside 0..3.
    """
    rows = list(actions)
    if len(rows) != team.n_uavs:
        raise ValueError(f"{what}: {len(rows)} action sequences for {team.n_uavs} UAVs")
    out = np.zeros((team.max_steps, team.n_uavs), np.int64)
    for j, seq in enumerate(rows):
        seq_list = [int(a) for a in seq][:team.max_steps]
        if any(not 0 <= a < 4 for a in seq_list):
            raise ValueError(f"{what}: UAV {j}: actions must be integers in 0..3")
        out[:len(seq_list), j] = seq_list
    return out


def _result(planner: _Planner, flight: _Flight) -> dict[str, Any]:
    """A replayed flight's per-UAV fields (`TeamResponsePlan`)."""
    unflat = planner.team.models[0].scenario.unflat
    trajectories, actions, returns = [], [], []
    for j in range(planner.u):
        flown = [s for s in range(planner.m) if flight.status[s, j] == FLYING]
        path = [int(flight.cells[0, j])] + [int(flight.cells[s + 1, j]) for s in flown]
        trajectories.append(tuple(unflat(c) for c in path))
        actions.append(tuple(int(flight.actions[s, j]) for s in flown))
        total = 0.0
        for s in flown:
            total += float(flight.rewards[s, j])
        returns.append(total)
    last = flight.status[-1]
    return {"value": flight.value, "steps": flight.steps, "trajectories": tuple(trajectories),
            "actions": tuple(actions), "returns": tuple(returns),
            "arrived": tuple(bool(s == ARRIVED) for s in last),
            "failed": tuple(bool(s == FAILED) for s in last)}


def replay_team(model: TeamModel, actions: Sequence[Sequence[int]] | NDArray[Any]
                ) -> tuple[float, tuple[tuple[tuple[int, int], ...], ...]]:
    """Fly joint actions from the starts through the joint step: (team return, trajectories).

    ``actions``: one action sequence per UAV (UAV j's action at steps 0, 1, ...; a shorter
    one is padded with 0, actions after a UAV left are ignored). The team return is the sum of
    the team rewards in step order (expected-rate rewards); ``trajectories[j]`` lists UAV j's
    cells (ix, iy), start first, while it flew (as `TeamResponsePlan.trajectories`).
    """
    team = model.expected()
    planner = _Planner(team)
    flight = planner.replay(_joint_actions(team, actions, "actions"))
    fields = _result(planner, flight)
    return float(fields["value"]), fields["trajectories"]


def response_starts(u: int, orders: int = 4, given: int = 0) -> int:
    """The most starts `plan_team_best_response` tries (its ``progress`` units).

    Index order, reversed, ``orders`` random orders (fewer where orders repeat) and the
    ``given`` ones.
    """
    return min(2 + orders, math.factorial(u)) + given


def _orders(u: int, k: int, seed: int) -> list[tuple[str, tuple[int, ...]]]:
    """Index order, reversed, then ``k`` seeded random orders, each order once."""
    rng = np.random.default_rng(seed)
    candidates = [("index order", tuple(range(u))), ("reversed order", tuple(range(u))[::-1])]
    for _ in range(k):
        order = tuple(int(x) for x in rng.permutation(u))
        candidates.append((f"random order {list(order)}", order))
    seen: set[tuple[int, ...]] = set()
    out = []
    for label, order in candidates:
        if order not in seen:
            seen.add(order)
            out.append((label, order))
    return out


def plan_team_best_response(scenario_or_model: ScenarioLike | TeamModel,
                            formulation: str | None = None, *, orders: int = 4, seed: int = 0,
                            starts: Sequence[Sequence[Sequence[int]]] = (),
                            progress: Callable[[int], None] | None = None
                            ) -> TeamResponsePlan:
    """The best joint flight found by best response (module docstring), any number of UAVs.

    ``scenario_or_model``: a scenario (a `Scenario`, preset name or path; ``formulation`` by
    the usual precedence) or a built `uavqirl.model.teams.team.TeamModel` (its formulation;
    a different ``formulation`` is refused). ``orders``: how many seeded random orders to
    start from besides index order and reversed order; ``seed`` seeds them. ``starts``: extra
    initial joint flights, each one action sequence per UAV (`replay_team`'s form). Its
    ``value`` is a lower bound on the team optimum, attained by its joint flight.
    ``progress``, if given, is called with 1 after each start (`response_starts` in all; a
    repeated order is skipped, and counted at the end).
    """
    began = time.perf_counter()
    if isinstance(orders, bool) or not isinstance(orders, int) or orders < 0:
        raise ValueError(f"orders = {orders!r}: must be an integer >= 0")
    team = _team(scenario_or_model, formulation)
    _check_memory(team)
    given = [_joint_actions(team, s, f"starts[{i}]") for i, s in enumerate(starts)]
    planner = _Planner(team)
    records: list[StartRecord] = []
    best: _Flight | None = None
    best_label, best_passes, best_improvements = "", 0, 0
    tries: list[tuple[str, tuple[int, ...], IntArray | None]] = [
        (label, order, None) for label, order in _orders(planner.u, orders, seed)]
    tries += [(f"given start {i}", tuple(range(planner.u)), g) for i, g in enumerate(given)]
    for label, order, actions in tries:
        initial = (planner.sequential(order) if actions is None else planner.replay(actions))
        flight, passes, improvements = planner.improve(initial, order)
        records.append(StartRecord(label, initial.value, flight.value, passes, improvements))
        if best is None or flight.value > best.value:
            best, best_label, best_passes, best_improvements = (
                flight, label, passes, improvements)
        if progress is not None:
            progress(1)
    skipped = response_starts(planner.u, orders, len(given)) - len(tries)
    if progress is not None and skipped > 0:
        progress(skipped)
    assert best is not None  # index order is always tried
    return TeamResponsePlan(
        formulation=team.formulation, **_result(planner, best), start=best_label,
        passes=best_passes, improvements=best_improvements, starts=tuple(records),
        best_responses=planner.best_responses, wall_s=time.perf_counter() - began)
