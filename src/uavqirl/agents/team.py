"""Learning teams: independent learners, one QiRL or Q-learning table per UAV, on the team reward.

Each UAV j learns its own table with the single-UAV learner's own compiled ``select`` and
``update`` (`uavqirl.agents.qirl.qirl_select` / `qirl_update`, `uavqirl.agents.qlearning`'s
`egreedy_select`, `boltzmann_select`, `q_begin`, `q_learner_update`), its own hyperparameters
(the algorithm's defaults unless given) and the same initial table. Every joint step of an
episode (`uavqirl.model.teams.team.team_step`, compiled in) each flying UAV selects an action from
its table at its observation, in index order from the run's one generator; then each one that
was flying updates its table with the **team reward** of the step (divided by the largest cell
rate, as the single learners see rewards), its next observation, whether it terminated (arrived
or failed: its next value counts 0) and whether it rebounded. A UAV that has left stops
learning; the episode ends when no UAV flies or the steps run out (truncation bootstraps).

Observations (``observation``):

- ``"own"``: the UAV's own state, as in the single-UAV MDP (its cell, plus ``N1 N2`` when
  homebound under ``arrive``);
- ``"others"`` (two UAVs): the own state and the other UAV's cell, ``own + n_states *
  other`` with ``other = N1 N2`` once the other UAV has left (a table (N1 N2 + 1) times
  larger).

Team quality (`uavqirl.model.objectives.team_quality`): the greedy team return (every UAV
following the argmax of its table, ties to the lowest action) over the exact team optimum
(`uavqirl.model.planners.team_planning`), 0 where a greedy UAV fails. `train_team` trains a team
for a
seed and gives per-episode team returns and checkpoint qualities.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple, cast

import numba
import numpy as np

from uavqirl.agents.base import KernelAgent, get_algorithm
from uavqirl.agents.kernels import compiled_kernel, greedy_action, no_schedule
from uavqirl.agents.qirl import QiRLTables, qirl_select, qirl_update
from uavqirl.agents.qlearning import (
    QTables,
    boltzmann_select,
    egreedy_select,
    q_begin,
    q_learner_update,
)
from uavqirl.model.arrays import BoolArray, FloatArray, IntArray
from uavqirl.model.limits import check_seed
from uavqirl.model.objectives import team_quality
from uavqirl.model.planners.team_planning import check_team_memory, plan_team_model
from uavqirl.model.scenarios.scenario import Scenario, ScenarioLike, as_scenario
from uavqirl.model.teams.team import (
    ARRIVED,
    FAILED,
    FLYING,
    OBSERVATIONS,
    TeamArrays,
    TeamBuffers,
    TeamModel,
    build_team_model,
)
from uavqirl.model.teams.team import new_buffers as new_team_buffers
from uavqirl.model.teams.team import team_step_nb as _joint_step
from uavqirl.model.world.fading import fading_generator

__all__ = ["TEAM_ALGORITHMS", "TEAM_CHECKPOINT_COLUMNS", "TEAM_OBSERVATIONS", "TeamRecording",
           "TeamTraining",
           "train_team"]

TEAM_ALGORITHMS: tuple[str, ...] = ("qirl", "qlearning-egreedy", "qlearning-boltzmann")
"""The learners a team can be made of."""
TEAM_OBSERVATIONS: tuple[str, ...] = OBSERVATIONS
"""What each UAV's table is indexed by (module docstring;
`uavqirl.model.teams.team.OBSERVATIONS`)."""
TEAM_CHECKPOINT_COLUMNS = ("episode", "return", "all_arrived", "any_failed", "steps")
"""The columns of the checkpoint rows `train_team` writes (float64)."""


class TeamRecording(NamedTuple):
    """The last checkpoint's greedy rollout, recorded by the kernel (`TeamTraining`).

    ``arrays``: the team's expected-rate arrays without the pair table, so that every step
    associates and writes ``TeamBuffers.serving`` (the same rewards bit for bit);
    ``path`` (max_steps + 1, U), ``flown`` (U,) and ``served`` (max_steps, K) as `_greedy`
    fills them; ``reached`` (episodes,): whether every UAV arrived in each learning episode.
    """

    arrays: TeamArrays
    path: IntArray
    flown: IntArray
    served: IntArray
    reached: BoolArray


@numba.njit(inline="always")
def _observe(state: int, j: int, cells: IntArray, status: Any, others: int, n_own: int,
             n_cells: int) -> int:
    """UAV j's observation index: its state, or its state and the other UAV's cell."""
    if others == 0:
        return state
    i = 1 - j
    other = cells[i] if status[i] == FLYING else n_cells
    return state + n_own * other


@numba.njit(inline="always")
def _qirl_view(stack: QiRLTables, j: int) -> QiRLTables:
    """UAV j's QiRL tables: views of the team's stacked arrays."""
    return QiRLTables(stack.probabilities[j], stack.value[j], stack.visits[j])


@numba.njit(inline="always")
def _q_view(stack: QTables, j: int) -> QTables:
    """UAV j's Q-learning tables: views of the team's stacked arrays."""
    return QTables(stack.q[j], stack.visits[j])


@numba.njit(inline="always")
def _start_episode(starts: IntArray, start_states: IntArray, cells: IntArray, status: Any,
                   obs: IntArray, others: int, n_own: int, n_cells: int) -> None:
    """Every UAV at its start, flying, with its first observation (learning and greedy alike)."""
    for j in range(starts.shape[0]):
        cells[j] = starts[j]
        status[j] = FLYING
    for j in range(starts.shape[0]):
        obs[j] = _observe(start_states[j], j, cells, status, others, n_own, n_cells)


@numba.njit(inline="always")
def _greedy(t: TeamArrays, tables: Any, starts: IntArray, start_states: IntArray,
            max_steps: int, others: int, n_own: int, cells: IntArray, status: Any,
            obs: IntArray, acts: IntArray, out: TeamBuffers, unused_rng: np.random.Generator,
            record: bool, path: IntArray, flown: IntArray, served: IntArray
            ) -> tuple[float, int, bool, bool]:
    """The greedy team rollout: (team return, steps, every UAV arrived, a UAV failed).

    ``t`` has expected-rate rewards (nothing is drawn from ``unused_rng``). With ``record``,
    ``path[s, j]`` becomes UAV j's cell after step s (its start at s = 0) while it flies,
    ``flown[j]`` the steps it flew and ``served[s]`` the step's association
    (``TeamBuffers.serving``: ``t`` must then associate every step, no pair table).
    """
    u = starts.shape[0]
    _start_episode(starts, start_states, cells, status, obs, others, n_own, t.n_cells)
    if record:
        for j in range(u):
            path[0, j] = cells[j]
            flown[j] = 0
    left = max_steps
    total = 0.0
    steps = 0
    while True:
        for j in range(u):
            acts[j] = greedy_action(tables[0][j], obs[j]) if status[j] == FLYING else 0
        r, done, truncated = _joint_step(t, cells, status, left, acts, out, unused_rng)
        total += r
        if record:
            for j in range(u):
                if status[j] == FLYING:
                    path[steps + 1, j] = out.cell[j]
                    flown[j] = steps + 1
            for k in range(served.shape[1]):
                served[steps, k] = out.serving[k]
        steps += 1
        for j in range(u):
            cells[j] = out.cell[j]
            status[j] = out.status[j]
        for j in range(u):
            if status[j] == FLYING:
                obs[j] = _observe(out.state[j], j, cells, status, others, n_own, t.n_cells)
        left -= 1
        if done or truncated:
            break
    arrived = True
    failed = False
    for j in range(u):
        arrived = arrived and status[j] == 1
        failed = failed or status[j] == 2
    return total, steps, arrived, failed


@numba.njit(inline="always")
def team_train_loop(
    t: TeamArrays, t_eval: TeamArrays, tables: Any, hp: FloatArray, rng: np.random.Generator,
    fading_rng: np.random.Generator, starts: IntArray,
    start_states: IntArray, max_steps: int, scale: float, others: int, n_own: int,
    first_episode: int, returns: FloatArray, lengths: IntArray, every: int,
    checkpoints: FloatArray,
    cells: IntArray, status: Any, obs: IntArray, acts: IntArray, out: TeamBuffers,
    recording: TeamRecording, begin: Callable[..., float], select: Callable[..., int],
    update: Callable[..., None],
    view: Callable[..., Any],
) -> int:
    """Learn ``len(returns)`` team episodes (module docstring); returns checkpoint rows written.

    A checkpoint (a greedy team rollout, a row of `TEAM_CHECKPOINT_COLUMNS`) is taken whenever
    the episodes over the team's life reach a multiple of ``every`` (> 0) and after the last
    episode; ``every`` < 0 takes none. The rollout after the last episode is recorded into
    ``recording`` (on its arrays: the same returns as ``t_eval``'s).
    """
    u = starts.shape[0]
    n_rows = 0
    n_episodes = returns.shape[0]
    for e in range(n_episodes):
        explore = begin(hp, first_episode + e)
        _start_episode(starts, start_states, cells, status, obs, others, n_own, t.n_cells)
        left = max_steps
        total = 0.0
        n_steps = 0
        while True:
            n_steps += 1
            for j in range(u):
                acts[j] = select(view(tables, j), hp, explore, obs[j], rng) \
                    if status[j] == FLYING else 0
            r, done, truncated = _joint_step(t, cells, status, left, acts, out, fading_rng)
            total += r
            seen = r / scale
            for j in range(u):
                if status[j] == FLYING:
                    s2 = _observe(out.state[j], j, out.cell, out.status, others, n_own,
                                  t.n_cells)
                    update(view(tables, j), hp, obs[j], acts[j], seen, s2,
                           out.status[j] != FLYING, out.rebounded[j])
                    obs[j] = s2
            for j in range(u):
                cells[j] = out.cell[j]
                status[j] = out.status[j]
            left -= 1
            if done or truncated:
                break
        returns[e] = total
        lengths[e] = n_steps
        every_one = True
        for j in range(u):
            every_one = every_one and status[j] == ARRIVED
        recording.reached[e] = every_one
        life = first_episode + e + 1
        if every >= 0 and ((every > 0 and life % every == 0) or e == n_episodes - 1):
            last = e == n_episodes - 1
            g, steps, arrived, failed = _greedy(
                recording.arrays if last else t_eval, tables, starts, start_states, max_steps,
                others, n_own, cells, status, obs, acts, out, fading_rng, last,
                recording.path, recording.flown, recording.served)
            checkpoints[n_rows, 0] = life
            checkpoints[n_rows, 1] = g
            checkpoints[n_rows, 2] = 1.0 if arrived else 0.0
            checkpoints[n_rows, 3] = 1.0 if failed else 0.0
            checkpoints[n_rows, 4] = steps
            n_rows += 1
    return n_rows


@compiled_kernel
def team_qirl_kernel(t: TeamArrays, t_eval: TeamArrays, tables: Any, hp: FloatArray,
                     rng: np.random.Generator, fading_rng: np.random.Generator,
                     starts: IntArray, start_states: IntArray, max_steps: int, scale: float,
                     others: int, n_own: int, first_episode: int, returns: FloatArray,
                     lengths: IntArray, every: int, checkpoints: FloatArray, cells: IntArray,
                     status: Any, obs: IntArray, acts: IntArray, out: TeamBuffers,
                     recording: TeamRecording) -> int:
    """A team of QiRL learners: `team_train_loop` with QiRL's own functions."""
    return team_train_loop(t, t_eval, tables, hp, rng, fading_rng, starts, start_states,
                           max_steps, scale, others, n_own, first_episode, returns, lengths,
                           every, checkpoints, cells, status, obs, acts, out, recording,
                           no_schedule,
                           qirl_select, qirl_update, _qirl_view)


@compiled_kernel
def team_egreedy_kernel(t: TeamArrays, t_eval: TeamArrays, tables: Any, hp: FloatArray,
                        rng: np.random.Generator, fading_rng: np.random.Generator,
                        starts: IntArray, start_states: IntArray, max_steps: int,
                        scale: float, others: int, n_own: int, first_episode: int,
                        returns: FloatArray, lengths: IntArray, every: int,
                        checkpoints: FloatArray, cells: IntArray, status: Any,
                        obs: IntArray, acts: IntArray, out: TeamBuffers,
                        recording: TeamRecording) -> int:
    """A team of epsilon-greedy Q-learners."""
    return team_train_loop(t, t_eval, tables, hp, rng, fading_rng, starts, start_states,
                           max_steps, scale, others, n_own, first_episode, returns, lengths,
                           every, checkpoints, cells, status, obs, acts, out, recording,
                           q_begin,
                           egreedy_select, q_learner_update, _q_view)


@compiled_kernel
def team_boltzmann_kernel(t: TeamArrays, t_eval: TeamArrays, tables: Any, hp: FloatArray,
                          rng: np.random.Generator, fading_rng: np.random.Generator,
                          starts: IntArray, start_states: IntArray,
                          max_steps: int, scale: float, others: int, n_own: int,
                          first_episode: int, returns: FloatArray, lengths: IntArray,
                          every: int, checkpoints: FloatArray, cells: IntArray, status: Any,
                          obs: IntArray, acts: IntArray, out: TeamBuffers,
                          recording: TeamRecording) -> int:
    """A team of Boltzmann Q-learners."""
    return team_train_loop(t, t_eval, tables, hp, rng, fading_rng, starts, start_states,
                           max_steps, scale, others, n_own, first_episode, returns, lengths,
                           every, checkpoints, cells, status, obs, acts, out, recording,
                           q_begin,
                           boltzmann_select, q_learner_update, _q_view)


_KERNELS: dict[str, tuple[Callable[..., int], Any]] = {
    "qirl": (team_qirl_kernel, QiRLTables),
    "qlearning-egreedy": (team_egreedy_kernel, QTables),
    "qlearning-boltzmann": (team_boltzmann_kernel, QTables),
}


@dataclass(frozen=True)
class TeamTraining:
    """What `train_team` gives: the team's episode returns, checkpoints and tables.

    ``returns`` (episodes,) team returns of the learning episodes (physical units) and
    ``lengths`` their joint steps;
    ``checkpoints`` (rows, 5) of `TEAM_CHECKPOINT_COLUMNS`; ``qualities`` the team quality at
    each checkpoint; ``optimum`` the exact team optimum they are measured against (None when
    not computed); ``tables[j]`` UAV j's arrays (the single learner's table names).

    The greedy team rollout of the last checkpoint, as the compiled loop recorded it:
    ``trajectories[j]`` UAV j's flat cells (``ix * N2 + iy``), its start first, then its cell
    after each joint step it flew (the step it arrived or failed included), length 1 + its
    steps; ``serving`` (steps, K) the UAV each user associated with in each joint step (the
    joint step's own association), -1 where none served it.
    """

    algorithm: str
    formulation: str
    observation: str
    seed: int
    returns: FloatArray
    lengths: IntArray
    checkpoints: FloatArray
    qualities: FloatArray
    optimum: float | None
    tables: tuple[dict[str, Any], ...]
    trajectories: tuple[IntArray, ...]
    serving: IntArray
    reached: BoolArray
    """(episodes,): whether every UAV arrived in each learning episode."""
    uav_arrived: tuple[bool, ...]
    """Whether each UAV arrived in the last checkpoint's greedy rollout."""
    uav_failed: tuple[bool, ...]
    """Whether each UAV failed there (``arrive``: its destination out of reach)."""

    @property
    def greedy_return(self) -> float:
        """The team return of the last checkpoint's greedy rollout (physical units)."""
        return float(self.checkpoints[-1, 1])

    @property
    def all_arrived(self) -> bool:
        """Whether every UAV of the last checkpoint's greedy rollout arrived."""
        return bool(self.checkpoints[-1, 2])

    @property
    def any_failed(self) -> bool:
        """Whether a UAV of the last checkpoint's greedy rollout failed (``arrive``)."""
        return bool(self.checkpoints[-1, 3])

    @property
    def final_quality(self) -> float:
        """The quality at the last checkpoint (NaN without an optimum)."""
        return float(self.qualities[-1]) if self.qualities.size else float("nan")


def _uav_agent(algorithm: str, team: TeamModel, j: int,
               hyperparameters: Mapping[str, Any] | None) -> KernelAgent:
    """The single learner of UAV j (its hyperparameters and initial tables)."""
    cls = get_algorithm(algorithm)
    agent = cls(team.models[j], hyperparameters, np.random.default_rng(0))
    assert isinstance(agent, KernelAgent)
    return agent


def train_team(scenario: ScenarioLike | TeamModel, algorithm: str = "qirl", seed: int = 0,
               episodes: int = 2000, formulation: str | None = None,
               observation: str = "own", every: int = 50,
               hyperparameters: Mapping[str, Any] | None = None,
               optimum: float | None = None, plan: bool = True) -> TeamTraining:
    """Train a team of independent learners for one seed (module docstring).

    ``scenario``: a scenario (one UAV or several) or a built `TeamModel`; ``algorithm`` one of
    `TEAM_ALGORITHMS`; the run's generator is ``default_rng(SeedSequence(seed))``, ``seed``
    an integer in [0, 2**63 - 1] (`uavqirl.model.limits.check_seed`, the command line's rule);
    checkpoints every ``every`` episodes and after the last. Qualities are measured against
    ``optimum``, or, when it is None and ``plan`` is true, the exact team optimum of two UAVs
    (`uavqirl.model.planners.team_planning.plan_team_model`; NaN qualities for other team sizes).
    """
    seed = check_seed(seed)
    if algorithm not in _KERNELS:
        raise ValueError(f"algorithm = {algorithm!r}: a team is made of one of "
                         + ", ".join(repr(a) for a in TEAM_ALGORITHMS))
    if observation not in TEAM_OBSERVATIONS:
        raise ValueError(f"observation = {observation!r}: must be 'own' or 'others'")
    if not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes = {episodes!r}: must be an integer >= 1")
    if not isinstance(every, int) or every < 0:
        raise ValueError(f"every = {every!r}: must be an integer >= 0 (0: the last episode only)")
    built = scenario if isinstance(scenario, TeamModel) else None
    sc = cast(Scenario, built.scenario) if built is not None else \
        as_scenario(cast(ScenarioLike, scenario))
    if observation == "others" and sc.n_uavs != 2:
        raise ValueError(f"observation = 'others': defined for two UAVs, not {sc.n_uavs}")
    # every allocation of the run (the model, the tables, the planner) estimated first
    check_team_memory(sc, built.formulation if built is not None else formulation,
                      model=built is None,
                      plan=optimum is None and plan, observation=observation,
                      episodes=episodes, every=every)
    team = built if built is not None else build_team_model(sc, formulation)
    kernel, table_type = _KERNELS[algorithm]
    agents = [_uav_agent(algorithm, team, j, hyperparameters) for j in range(team.n_uavs)]
    n_own = team.models[0].n_states
    copies = team.arrays.n_cells + 1 if observation == "others" else 1
    # UAV j's tables are entry j of stacked arrays (the kernels take views of them)
    tables = table_type(**{
        f: np.ascontiguousarray(np.stack([np.concatenate([a.tables[f]] * copies)
                                          for a in agents]))
        for f in table_type._fields})
    u = team.n_uavs
    rows = episodes // every + 1 if every > 0 else 1
    checkpoints = np.zeros((rows, len(TEAM_CHECKPOINT_COLUMNS)))
    returns = np.zeros(episodes)
    lengths = np.zeros(episodes, np.int64)
    n_users = team.arrays.user_rates.shape[1]
    expected = team.expected()
    recording = TeamRecording(
        expected.associating().arrays,
        np.zeros((team.max_steps + 1, u), np.int64), np.zeros(u, np.int64),
        np.zeros((team.max_steps, n_users), np.int64), np.zeros(episodes, np.bool_))
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    fading_rng = fading_generator(seed)  # the run's fading stream (drawn from if sampled)
    status = np.zeros(u, np.int8)  # after the kernel: how each UAV left the last rollout
    n = kernel(team.arrays, expected.arrays, tables, agents[0].kernel_hyperparameters(),
               rng, fading_rng, team.starts,
               team.initial_states(), team.max_steps, team.reward_scale,
               1 if observation == "others" else 0, n_own, 0, returns, lengths, every,
               checkpoints,
               np.zeros(u, np.int64), status, np.zeros(u, np.int64),
               np.zeros(u, np.int64), new_team_buffers(u, n_users), recording)
    checkpoints = checkpoints[:n]
    steps = int(checkpoints[-1, 4])
    if optimum is None and plan and team.n_uavs == 2:
        optimum = plan_team_model(team).value
    qualities = np.array([
        team_quality(row[1], bool(row[3]), optimum) if optimum is not None else np.nan
        for row in checkpoints])
    return TeamTraining(
        algorithm=algorithm, formulation=team.formulation, observation=observation, seed=seed,
        returns=returns, lengths=lengths, checkpoints=checkpoints, qualities=qualities,
        optimum=optimum,
        tables=tuple({f: getattr(tables, f)[j] for f in table_type._fields} for j in range(u)),
        trajectories=tuple(recording.path[:recording.flown[j] + 1, j].copy() for j in range(u)),
        serving=recording.served[:steps].copy(), reached=recording.reached,
        uav_arrived=tuple(bool(v == ARRIVED) for v in status),
        uav_failed=tuple(bool(v == FAILED) for v in status))
