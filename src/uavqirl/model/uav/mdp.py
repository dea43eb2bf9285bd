"""The MDP of a scenario under a formulation, and its one step rule.

Built once, read by the environment, the exact planner and the compiled learners (one
definition of the model for all of them).

Formulations
------------
``paper``
    The paper's MDP as written (docs/design.md, "The model"): the state is the cell; a move
    inside the area earns the rate R(s') of the new cell, a rebound earns ``rewards.boundary``,
    arriving earns the bonus ``destination_factor * max R`` and terminates; otherwise the
    episode is truncated after floor(E/T) steps.

``arrive``
    Same moves and rewards, and a mission rule: the UAV must reach the destination within
    floor(E/T) steps. With ``slack = steps_left - d(cell)``, where d is the fewest steps from the
    cell to the destination, the state is ``(cell, homebound)`` with
    ``homebound = slack <= 1``; the observation is ``cell + homebound * N1 * N2``. A move after
    which the destination can no longer be reached in the steps left (``slack < 0``) fails the
    mission: the episode terminates there and that step earns ``-bonus`` (the bonus repaid)
    instead of its usual reward; ``arrive`` therefore needs ``destination_factor > 0``. Slack never
    grows (a move towards the destination keeps it, any other step lowers it), so once homebound
    the UAV stays homebound. A policy of the learners' form can therefore loiter where the rates
    are best while outbound, then fly home when the homebound flag rises, and every episode ends
    terminated (arrival or failure), never truncated.

City maps
---------
On a scenario with a ``[map]``, a move into a blocked cell (a no-fly zone, a building at least
as tall as the UAV: `uavqirl.model.world.maps.CityMap.blocked`) is a rebound, exactly like a move
out
of the area: the UAV stays, the step is spent, it earns ``rewards.boundary``. d is the
breadth-first distance through free cells
(`uavqirl.model.scenarios.scenario.Scenario.free_distance`; the
Manhattan distance without a map; `uavqirl.model.world.maps.UNREACHABLE` where the destination
cannot
be reached, so a step into such a cell would fail the mission), and the bonus takes the
largest rate over the free cells.

The transition rule is `step_rule`, a plain function over the model's `StepArrays` that the
learners' kernels compile with Numba; `Model.step` (the environment, the Python rollouts, the
planner's trajectory) calls it as Python.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from uavqirl.model.arrays import BoolArray, FloatArray, IntArray
from uavqirl.model.limits import check_memory, fading_draws_bytes, grid_where, model_bytes
from uavqirl.model.objectives import esutr
from uavqirl.model.scenarios.scenario import FORMULATIONS, Scenario
from uavqirl.model.world.fading import FadingDraws

ACTIONS: tuple[str, ...] = ("forward", "backward", "left", "right")
"""Action names: 0 forward (+y), 1 backward (-y), 2 left (-x), 3 right (+x)."""
ACTION_DELTAS: tuple[tuple[int, int], ...] = ((0, 1), (0, -1), (-1, 0), (1, 0))
HOMEBOUND_SLACK = 1
FORMULATION_CODES = {name: i for i, name in enumerate(FORMULATIONS)}



def resolve_formulation(scenario: Scenario, formulation: str | None) -> str:
    """Precedence: an explicit formulation, then the scenario's ``[mdp]``, then ``paper``."""
    name = formulation if formulation is not None else scenario.formulation
    if name not in FORMULATIONS:
        raise ValueError(
            f"formulation = {name!r}: must be one of " + ", ".join(repr(f) for f in FORMULATIONS)
        )
    return name


class StepArrays(NamedTuple):
    """What `step_rule` reads of a model: its arrays over (cell, action) and three constants.

    `Model.step_arrays` holds the model's own (rewards in physical units); the compiled
    learners take a copy with the rewards divided by ``reward_scale``.
    """

    next_cell: IntArray  # (n_cells, 4)
    reward: FloatArray  # (n_cells, 4)
    arrives: BoolArray  # (n_cells, 4)
    bumped: BoolArray  # (n_cells, 4)
    distance: IntArray  # (n_cells,)
    formulation: int  # `Model.formulation_code`
    n_cells: int
    failure_reward: float


def step_rule(m: StepArrays, cell: int, steps_left: int, action: int
              ) -> tuple[int, float, bool, bool, int, bool, bool]:
    """One step from ``cell`` with ``steps_left`` steps remaining (before the step).

    Returns (next cell, reward, terminated, truncated, next state index, bumped, arrived): the
    fields of `StepResult`. Exactly one of the two flags is set when the episode ends; the next
    step starts from the next cell with ``steps_left - 1`` steps left. The one definition of a
    transition: `Model.step` (the environment, the Python rollouts, the planner's trajectory)
    calls it as Python, the learners' kernels compile it with Numba.
    """
    nc = m.next_cell[cell, action]
    r = m.reward[cell, action]
    left = steps_left - 1
    arrived = bool(m.arrives[cell, action])
    terminated = arrived
    if m.formulation == 1 and not terminated and left < m.distance[nc]:
        terminated = True  # `arrive`: the destination is out of reach: the mission failed
        r = m.failure_reward
    truncated = (not terminated) and left <= 0
    state = nc
    if m.formulation == 1 and left - m.distance[nc] <= HOMEBOUND_SLACK:
        state = nc + m.n_cells
    return nc, r, terminated, truncated, state, bool(m.bumped[cell, action]), arrived


class StepResult(NamedTuple):
    """What one step of the model gives (`step_rule`)."""

    cell: int
    reward: float
    terminated: bool
    truncated: bool
    state: int
    bumped: bool
    arrived: bool


@dataclass(frozen=True, eq=False)
class Model:
    """A scenario's MDP under one formulation, as arrays over flat cells and actions.

    ``reward`` is in physical units (bit/s, the bonus and the boundary reward included);
    learners divide it by ``reward_scale`` (the largest cell rate) and so are scale-free.
    """

    scenario: Scenario
    formulation: str
    n_cells: int
    n_states: int
    max_steps: int
    start: int
    destination: int
    reward_field: FloatArray  # (n_cells,) bit/s
    next_cell: IntArray  # (n_cells, 4)
    bumped: BoolArray  # (n_cells, 4)
    arrives: BoolArray  # (n_cells, 4)
    reward: FloatArray  # (n_cells, 4), physical units
    distance: IntArray  # (n_cells,) fewest steps to the destination through free cells
    bonus: float
    failure_reward: float  # `arrive`'s mission failure: -bonus (unused under `paper`)
    reward_scale: float
    fading: FadingDraws  # sampled-fading rewards' draws (`Scenario.fading_draws`); else empty

    @property
    def formulation_code(self) -> int:
        """0 for `paper`, 1 for `arrive` (the compiled kernels' switch)."""
        return FORMULATION_CODES[self.formulation]

    def initial_state(self) -> int:
        """State index at the start of an episode."""
        return self.state_of(self.start, self.max_steps)

    def state_of(self, cell: int, steps_left: int) -> int:
        """State (observation) index of a cell with ``steps_left`` steps remaining."""
        if self.formulation == "arrive" and steps_left - self.distance[cell] <= HOMEBOUND_SLACK:
            return cell + self.n_cells
        return cell

    def step(self, cell: int, steps_left: int, action: int) -> StepResult:
        """One transition (see `step_rule`)."""
        nc, r, term, trunc, state, bumped, arrived = step_rule(
            self.step_arrays, cell, steps_left, action)
        return StepResult(int(nc), float(r), bool(term), bool(trunc), int(state), bumped,
                          arrived)

    @cached_property
    def step_arrays(self) -> StepArrays:
        """What `step_rule` reads of this model (its own arrays: physical rewards)."""
        return StepArrays(self.next_cell, self.reward, self.arrives, self.bumped, self.distance,
                          self.formulation_code, self.n_cells, self.failure_reward)


def build_model(scenario: Scenario, formulation: str | None = None) -> Model:
    """Build the MDP of ``scenario`` (formulation precedence: argument, scenario, ``paper``).

    Raises `uavqirl.model.limits.MemoryLimitError` (a ValueError), before any allocation, when
    the estimate of its arrays (`uavqirl.model.limits.model_bytes`) is over the memory limit.
    """
    name = resolve_formulation(scenario, formulation)
    n1, n2 = scenario.cells
    n = n1 * n2
    sampled = scenario.fading_rewards == "sampled"
    check_memory(model_bytes(n) + (fading_draws_bytes(n, len(scenario.users)) if sampled else 0),
                 grid_where(scenario.source, scenario.cells),
                 f"the MDP of {n} cells and {len(scenario.users)} users")
    field = np.ascontiguousarray(scenario.reward_field().reshape(n), dtype=np.float64)
    ix, iy = np.divmod(np.arange(n), n2)
    next_cell = np.empty((n, 4), dtype=np.int64)
    bumped = np.empty((n, 4), dtype=np.bool_)
    free = scenario.free_cells().reshape(n)
    for a, (dx, dy) in enumerate(ACTION_DELTAS):
        jx, jy = ix + dx, iy + dy
        out = (jx < 0) | (jx >= n1) | (jy < 0) | (jy >= n2)
        target = np.where(out, np.arange(n), jx * n2 + jy)
        out |= ~free[target]  # a move into a blocked cell rebounds like one out of the area
        bumped[:, a] = out
        next_cell[:, a] = np.where(out, np.arange(n), target)
    dest = scenario.flat(scenario.destination_cell)
    arrives = (next_cell == dest) & ~bumped
    max_rate = float(field[free].max())  # the UAV only ever enters free cells
    bonus = scenario.destination_factor * max_rate
    if name == "arrive" and not bonus > 0:
        raise ValueError(
            f"{scenario.source}: rewards.destination_factor = {scenario.destination_factor!r}: "
            'the "arrive" formulation needs destination_factor > 0 (a failed mission repays '
            "the bonus)"
        )
    reward = np.where(bumped, scenario.boundary, np.where(arrives, bonus, field[next_cell]))
    distance = np.array(scenario.free_distance().reshape(n), dtype=np.int64)
    for arr in (field, next_cell, bumped, arrives, reward, distance):
        arr.flags.writeable = False
    return Model(
        scenario=scenario, formulation=name, n_cells=n,
        n_states=n if name == "paper" else 2 * n, max_steps=scenario.max_steps,
        start=scenario.flat(scenario.start_cell), destination=dest, reward_field=field,
        next_cell=next_cell, bumped=bumped, arrives=arrives,
        reward=np.asarray(reward, dtype=np.float64), distance=distance, bonus=bonus,
        failure_reward=-bonus,
        reward_scale=max_rate if max_rate > 0 else 1.0,
        fading=scenario.fading_draws(),
    )


# ---------------------------------------------------------------------------------------------
# Trajectories: evaluation shared by the planner, the learners' greedy rollouts and reports
# ---------------------------------------------------------------------------------------------
class Evaluation(NamedTuple):
    """A trajectory's figures: return (physical units), ESUTR (None where undefined), flags."""

    trajectory: list[tuple[int, int]]
    steps: int
    total_return: float
    esutr: float | None
    reached_destination: bool
    rebounds: int


def evaluate_actions(model: Model, actions: list[int] | NDArray[np.int64]) -> Evaluation:
    """Fly a list of actions from the start (stops early at termination)."""
    remaining = iter(actions)
    return _fly(model, lambda state: next((int(a) for a in remaining), None))


def evaluate_trajectory(model: Model, trajectory: list[tuple[int, int]]) -> Evaluation:
    """Re-evaluate a trajectory (list of [ix, iy], start included) under the model's rules.

    Raises ValueError if it does not start at the start or makes a move that is not one action.
    """
    n2 = model.scenario.cells[1]
    flat = [int(c[0]) * n2 + int(c[1]) for c in trajectory]
    if not flat or flat[0] != model.start:
        raise ValueError("a trajectory starts at the start cell")
    actions = []
    for a_cell, b_cell in itertools.pairwise(flat):
        choices = [a for a in range(4) if model.next_cell[a_cell, a] == b_cell]
        if not choices:
            raise ValueError(f"cells {model.scenario.unflat(a_cell)} -> "
                             f"{model.scenario.unflat(b_cell)} are not one move apart")
        actions.append(choices[0])
    ev = evaluate_actions(model, actions)
    if ev.steps != len(flat) - 1:
        raise ValueError("the trajectory goes on after its episode ended")
    return ev


def rate_sum_of(model: Model, cells: list[int] | NDArray[np.int64]) -> float:
    """The rates of the cells entered, ``cells[1:]`` (start first), summed in flight order."""
    total = 0.0
    for c in cells[1:]:
        total += float(model.reward_field[c])
    return total


def esutr_of(model: Model, cells: list[int], rebounds: int, reached: bool) -> float | None:
    """Problem (3)'s objective (1/F) sum_f R(L_f), None unless the path arrives with no rebound.

    `uavqirl.model.objectives.esutr` of `rate_sum_of` the cells.
    """
    return esutr(rate_sum_of(model, cells), len(cells) - 1, reached, rebounds)


def _trajectory_evaluation(model: Model, cells: list[int], total: float, reached: bool,
                           rebounds: int) -> Evaluation:
    unflat = model.scenario.unflat
    return Evaluation(
        trajectory=[unflat(c) for c in cells], steps=len(cells) - 1, total_return=total,
        esutr=esutr_of(model, cells, rebounds, reached), reached_destination=reached,
        rebounds=rebounds,
    )


def _fly(model: Model, next_action: Callable[[int], int | None]) -> Evaluation:
    """Fly from the start by `Model.step`: the one Python rollout loop.

    ``next_action(state)`` gives each step's action; the flight stops where the episode ends
    (or where ``next_action`` gives None).
    """
    cell, left, total = model.start, model.max_steps, 0.0
    state = model.initial_state()
    cells = [cell]
    reached, rebounds = False, 0
    while (a := next_action(state)) is not None:
        res = model.step(cell, left, a)
        total += res.reward
        rebounds += res.bumped
        cell, left, state = res.cell, left - 1, res.state
        cells.append(cell)
        if res.terminated or res.truncated:
            reached = res.arrived
            break
    return _trajectory_evaluation(model, cells, total, reached, rebounds)


def greedy_rollout(model: Model, table: NDArray[np.float64]) -> Evaluation:
    """Follow the highest entry of ``table[state]`` (ties to the lowest action) from the start."""
    return _fly(model, lambda state: int(np.argmax(table[state])))
