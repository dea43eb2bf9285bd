"""The single-UAV MDP as a gymnax environment: `UAVEnv`, built by `make_env`.

The arrays of the scenario's `uavqirl.model.uav.mdp.Model` (`build_model`) go into an
`EnvParams`; `transition` is `uavqirl.model.uav.mdp.step_rule` written in ``jax.numpy`` (the same
next cell, reward, flags and tabular state, the `arrive` failure and homebound rules included),
so that the environment runs jitted and vmapped over thousands of copies. Rewards are the
model's, in physical units (bit/s), in JAX's default float type (float32, float64 under
``jax_enable_x64``); only expected rewards exist here (a scenario with sampled fading rewards is
refused, and so is a team of several UAVs).

Observations (`OBSERVATIONS`), flat float vectors with every entry in [0, 1]:

``onehot``
    The one-hot of the tabular state (`uavqirl.model.uav.mdp.Model.state_of`: ``n_states``
    entries, the cell under `paper`, cell + homebound * n_cells under `arrive`), then the time
    left ``steps_left / max_steps``: what the tabular learners see, and the time left.
``view``
    The whole map in its own frame (not centred on the UAV): `VIEW_CHANNELS` over the
    N1 x N2 grid, channel-major, each channel a flat cell vector (index ``ix * N2 + iy``;
    `view_shape` reshapes them to (channels, N1, N2)): the rate field divided by
    ``reward_scale`` (0 on blocked cells), the blocked cells (1/0), the destination
    (one-hot), the UAV's cell (one-hot); then the time left ``steps_left / max_steps`` and,
    under `arrive`, the homebound flag (0/1) (`view_scalars`).

Episodes: `UAVEnv.step` resets an ended episode at once (gymnax's auto-reset) and keeps the
ended episode's figures in the new state (``last_episode_return``, ``last_episode_length``,
``last_reached``, ``last_terminated``, and the count ``episodes``), so that a learner can log
each episode's return; ``info["final_obs"]`` is the observation the step reached before the
reset (to bootstrap from at truncation).
"""

from __future__ import annotations

import dataclasses
from functools import partial
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from gymnax.environments import environment, spaces

from uavqirl.agents.deep.requirements import configure_jax
from uavqirl.model.scenarios.scenario import ScenarioLike, as_scenario
from uavqirl.model.uav.mdp import ACTIONS, HOMEBOUND_SLACK, Model, build_model

__all__ = ["BOOKKEEPING", "OBSERVATIONS", "VIEW_CHANNELS", "EnvParams", "EnvState", "Rollout",
           "UAVEnv", "check_observation", "float_dtype", "greedy_rollout", "initial_state",
           "make_env", "observation_size", "observe", "params_of", "transition", "view_scalars",
           "view_shape"]

configure_jax()  # before the first compilation

OBSERVATIONS: tuple[str, ...] = ("onehot", "view")
"""The observations `make_env` builds (the module docstring)."""
VIEW_CHANNELS: tuple[str, ...] = ("rate", "blocked", "destination", "position")
"""The ``view`` observation's channels, in order."""
BOOKKEEPING: tuple[str, ...] = ("episodes", "last_episode_return", "last_episode_length",
                                "last_reached", "last_terminated")
"""The `EnvState` fields that the auto-reset keeps (the episode that just ended)."""


def float_dtype() -> Any:
    """JAX's default float type now: float32, or float64 under ``jax_enable_x64``."""
    return jax.dtypes.canonicalize_dtype(jnp.float64)


def _static() -> Any:
    """A field of `EnvParams` that is not traced (part of the pytree's structure)."""
    return struct.field(pytree_node=False)


@struct.dataclass
class EnvParams:
    """The model's arrays (`uavqirl.model.uav.mdp.Model`) as JAX arrays, and its sizes.

    Rewards are in physical units, as ``Model.reward``. The static fields (not traced) fix the
    shapes and the code: ``formulation`` 0 (`paper`) or 1 (`arrive`), the grid N1 x N2, the
    number of tabular states, the observation's name and ``max_steps_in_episode`` (the name
    gymnax and rejax read; ``max_steps`` holds the same number as an array).
    """

    next_cell: jax.Array  # (n_cells, 4) int32
    reward: jax.Array  # (n_cells, 4) float, physical units
    arrives: jax.Array  # (n_cells, 4) bool
    bumped: jax.Array  # (n_cells, 4) bool
    distance: jax.Array  # (n_cells,) int32, fewest steps to the destination (UNREACHABLE)
    reward_field: jax.Array  # (n_cells,) float, bit/s
    blocked: jax.Array  # (n_cells,) bool
    view_map: jax.Array  # (3 * n_cells,) float: the view's first three channels
    time_left: jax.Array  # (max_steps + 1,) float: steps_left / max_steps, by steps_left
    start: jax.Array  # () int32
    destination: jax.Array  # () int32
    max_steps: jax.Array  # () int32
    failure_reward: jax.Array  # () float: -bonus (`arrive`)
    reward_scale: jax.Array  # () float
    bonus: jax.Array  # () float
    formulation: int = _static()
    n_cells: int = _static()
    n1: int = _static()
    n2: int = _static()
    n_states: int = _static()
    observation: str = _static()
    max_steps_in_episode: int = _static()


@struct.dataclass
class EnvState:
    """One episode's state, and the figures of the last episode that ended (`BOOKKEEPING`).

    ``state`` is the tabular state index (`uavqirl.model.uav.mdp.Model.state_of`), ``time``
    the steps taken, ``episode_return`` the sum of the rewards so far (physical units).
    """

    time: jax.Array  # int32
    cell: jax.Array  # int32, ix * N2 + iy
    steps_left: jax.Array  # int32
    state: jax.Array  # int32
    episode_return: jax.Array  # float
    episodes: jax.Array  # int32, episodes ended so far
    last_episode_return: jax.Array  # float
    last_episode_length: jax.Array  # int32
    last_reached: jax.Array  # bool: the last episode arrived at the destination
    last_terminated: jax.Array  # bool: it ended terminated (else truncated)


def check_observation(observation: str) -> None:
    """Refuse an unknown observation name in one line."""
    if observation not in OBSERVATIONS:
        raise ValueError(f"observation = {observation!r}: must be one of "
                         + ", ".join(repr(o) for o in OBSERVATIONS))


def params_of(model: Model, observation: str = "onehot") -> EnvParams:
    """The `EnvParams` of a built model (what `make_env` puts in the environment)."""
    check_observation(observation)
    sc = model.scenario
    n1, n2 = sc.cells
    n = model.n_cells
    f = float_dtype()
    blocked = ~np.asarray(sc.free_cells()).reshape(n)
    rate = np.where(blocked, 0.0, model.reward_field / model.reward_scale)
    dest = np.zeros(n)
    dest[model.destination] = 1.0
    view_map = np.concatenate([rate, blocked.astype(np.float64), dest])
    return EnvParams(
        next_cell=jnp.asarray(model.next_cell, dtype=jnp.int32),
        reward=jnp.asarray(model.reward, dtype=f),
        arrives=jnp.asarray(model.arrives, dtype=jnp.bool_),
        bumped=jnp.asarray(model.bumped, dtype=jnp.bool_),
        distance=jnp.asarray(model.distance, dtype=jnp.int32),
        reward_field=jnp.asarray(model.reward_field, dtype=f),
        blocked=jnp.asarray(blocked, dtype=jnp.bool_),
        view_map=jnp.asarray(view_map, dtype=f),
        time_left=jnp.asarray(np.arange(model.max_steps + 1) / model.max_steps, dtype=f),
        start=jnp.asarray(model.start, dtype=jnp.int32),
        destination=jnp.asarray(model.destination, dtype=jnp.int32),
        max_steps=jnp.asarray(model.max_steps, dtype=jnp.int32),
        failure_reward=jnp.asarray(model.failure_reward, dtype=f),
        reward_scale=jnp.asarray(model.reward_scale, dtype=f),
        bonus=jnp.asarray(model.bonus, dtype=f),
        formulation=model.formulation_code, n_cells=n, n1=n1, n2=n2,
        n_states=model.n_states, observation=observation,
        max_steps_in_episode=model.max_steps,
    )


def view_shape(params: EnvParams) -> tuple[int, int, int]:
    """(channels, N1, N2): the ``view`` observation's first ``prod`` entries reshape to it."""
    return len(VIEW_CHANNELS), params.n1, params.n2


def view_scalars(params: EnvParams) -> tuple[str, ...]:
    """The names of the ``view`` observation's entries after its channels."""
    return ("time_left", "homebound") if params.formulation == 1 else ("time_left",)


def observation_size(params: EnvParams) -> int:
    """The length of the observation vector."""
    if params.observation == "onehot":
        return params.n_states + 1
    return len(VIEW_CHANNELS) * params.n_cells + len(view_scalars(params))


def observe(params: EnvParams, state: EnvState) -> jax.Array:
    """The observation (``params.observation``) of a state (the module docstring)."""
    f = float_dtype()
    left = params.time_left[state.steps_left][None]  # divided in NumPy: the same bits
    if params.observation == "onehot":
        hot = (jnp.arange(params.n_states) == state.state).astype(f)
        return jnp.concatenate([hot, left])
    here = (jnp.arange(params.n_cells) == state.cell).astype(f)
    parts = [params.view_map, here, left]
    if params.formulation == 1:
        parts.append((state.state >= params.n_cells).astype(f)[None])
    return jnp.concatenate(parts)


def initial_state(params: EnvParams) -> EnvState:
    """The state at the start of an episode, with no episode ended before it."""
    f = float_dtype()
    start, left = params.start, params.max_steps
    state = start
    if params.formulation == 1:
        home = left - params.distance[start] <= HOMEBOUND_SLACK
        state = jnp.where(home, start + params.n_cells, start)
    zero = jnp.zeros((), jnp.int32)
    return EnvState(time=zero, cell=start, steps_left=left, state=state,
                    episode_return=jnp.zeros((), f), episodes=zero,
                    last_episode_return=jnp.zeros((), f), last_episode_length=zero,
                    last_reached=jnp.zeros((), jnp.bool_),
                    last_terminated=jnp.zeros((), jnp.bool_))


class Step(NamedTuple):
    """What `transition` gives: the next state, the reward and the step's flags."""

    state: EnvState
    reward: jax.Array
    terminated: jax.Array
    truncated: jax.Array
    arrived: jax.Array
    bumped: jax.Array


def transition(params: EnvParams, state: EnvState, action: Any) -> Step:
    """One step, `uavqirl.model.uav.mdp.step_rule` in ``jax.numpy`` (no reset).

    ``action`` is 0 forward (+y), 1 backward (-y), 2 left (-x), 3 right (+x). The episode's
    figures (``time``, ``episode_return``) advance; where the step ends the episode, so do
    `BOOKKEEPING`'s.
    """
    a = jnp.asarray(action, jnp.int32)
    cell = state.cell
    nc = params.next_cell[cell, a]
    reward = params.reward[cell, a]
    left = state.steps_left - 1
    arrived = params.arrives[cell, a]
    terminated = arrived
    tabular = nc
    if params.formulation == 1:
        failed = ~arrived & (left < params.distance[nc])  # the destination is out of reach
        terminated = arrived | failed
        reward = jnp.where(failed, params.failure_reward, reward)
        tabular = jnp.where(left - params.distance[nc] <= HOMEBOUND_SLACK, nc + params.n_cells,
                            nc)
    truncated = ~terminated & (left <= 0)
    done = terminated | truncated
    ret = state.episode_return + reward
    time = state.time + 1
    nxt = EnvState(
        time=time, cell=nc, steps_left=left, state=tabular, episode_return=ret,
        episodes=state.episodes + done.astype(jnp.int32),
        last_episode_return=jnp.where(done, ret, state.last_episode_return),
        last_episode_length=jnp.where(done, time, state.last_episode_length),
        last_reached=jnp.where(done, arrived, state.last_reached),
        last_terminated=jnp.where(done, terminated, state.last_terminated),
    )
    return Step(nxt, reward, terminated, truncated, arrived, params.bumped[cell, a])


class UAVEnv(environment.Environment):
    """The single-UAV environment in gymnax's form (the module docstring); see `make_env`.

    ``step`` returns ``(obs, state, reward, done, info)`` with ``done = terminated |
    truncated`` and, where done, the next episode's first observation and state (auto-reset);
    ``info`` holds, of the step before any reset: ``cell`` ([ix, iy]), ``state`` (the tabular
    state), ``steps_left``, ``terminated``, ``truncated``, ``arrived``, ``bumped``,
    ``final_obs`` (its observation) and ``discount`` (0 where terminated, else 1).
    ``model`` is the `uavqirl.model.uav.mdp.Model` the parameters were built from. The methods
    read only the parameters they are given (``default_params`` where None), so one
    environment serves every `EnvParams` of the same static fields.
    """

    def __init__(self, model: Model, params: EnvParams) -> None:
        self.model = model
        self.params = params

    @property
    def default_params(self) -> EnvParams:
        """The parameters `make_env` built."""
        return self.params

    def reset_env(self, key: jax.Array, params: EnvParams) -> tuple[jax.Array, EnvState]:
        """The start cell with floor(E/T) steps left (deterministic: ``key`` is unused)."""
        state = initial_state(params)
        return observe(params, state), state

    def step_env(self, key: jax.Array, state: EnvState, action: Any, params: EnvParams
                 ) -> tuple[jax.Array, EnvState, jax.Array, jax.Array, dict[str, jax.Array]]:
        """One step, no reset (``key`` is unused: the transitions are deterministic)."""
        s = transition(params, state, action)
        obs = observe(params, s.state)
        ix, iy = jnp.divmod(s.state.cell, params.n2)
        info = {"cell": jnp.stack([ix, iy]), "state": s.state.state,
                "steps_left": s.state.steps_left, "terminated": s.terminated,
                "truncated": s.truncated, "arrived": s.arrived, "bumped": s.bumped,
                "final_obs": obs,
                "discount": 1.0 - s.terminated.astype(float_dtype())}
        return obs, s.state, s.reward, s.terminated | s.truncated, info

    @partial(jax.jit, static_argnames=("self",))
    def step(self, key: jax.Array, state: EnvState, action: Any, params: EnvParams | None = None
             ) -> tuple[jax.Array, EnvState, jax.Array, jax.Array, dict[str, jax.Array]]:
        """`step_env`, then gymnax's auto-reset, keeping the ended episode's `BOOKKEEPING`.

        The observation is that of the state after the reset (the same as gymnax's choice
        between the two observations, built once).
        """
        if params is None:
            params = self.default_params
        _, state_st, reward, done, info = self.step_env(key, state, action, params)
        state_re = initial_state(params)
        state_re = dataclasses.replace(state_re, **{k: getattr(state_st, k) for k in BOOKKEEPING})
        state = jax.tree.map(lambda x, y: jax.lax.select(done, x, y), state_re, state_st)
        return observe(params, state), state, reward, done, info

    def get_obs(self, state: EnvState, params: EnvParams | None = None,
                key: jax.Array | None = None) -> jax.Array:
        """The observation of ``state`` (`observe`)."""
        return observe(self.default_params if params is None else params, state)

    def is_terminal(self, state: EnvState, params: EnvParams) -> jax.Array:
        """Whether ``state`` ends its episode (arrival, `arrive`'s failure, or no steps left)."""
        end = (state.cell == params.destination) | (state.steps_left <= 0)
        if params.formulation == 1:
            end |= state.steps_left < params.distance[state.cell]
        return end

    @property
    def name(self) -> str:
        """The environment's name."""
        return "uavqirl/UAVUplink-jax-v0"

    @property
    def num_actions(self) -> int:
        """Four moves (`uavqirl.model.uav.mdp.ACTIONS`)."""
        return len(ACTIONS)

    def action_space(self, params: EnvParams | None = None) -> spaces.Discrete:
        """``Discrete(4)``: 0 forward (+y), 1 backward (-y), 2 left (-x), 3 right (+x)."""
        return spaces.Discrete(len(ACTIONS))

    def observation_space(self, params: EnvParams | None = None) -> spaces.Box:
        """A ``Box`` over [0, 1] of `observation_size` floats."""
        p = self.default_params if params is None else params
        return spaces.Box(0.0, 1.0, (observation_size(p),), float_dtype())


def make_env(scenario: ScenarioLike, formulation: str | None = None,
             observation: str = "onehot") -> tuple[UAVEnv, EnvParams]:
    """The JAX environment of a one-UAV scenario with expected rewards, and its parameters.

    ``scenario``: a `uavqirl.Scenario`, a preset name or a TOML path; ``formulation``:
    ``"paper"`` or ``"arrive"`` (None: the scenario's ``[mdp]``, as
    `uavqirl.model.uav.mdp.resolve_formulation`); ``observation``: one of `OBSERVATIONS`.
    A team scenario, sampled fading rewards or an unknown observation raise a one-line
    ValueError.
    """
    check_observation(observation)
    sc = as_scenario(scenario)
    where = f"{sc.source} (scenario {sc.name!r})"
    if sc.n_uavs != 1:
        raise ValueError(f"{where}: the scenario has {sc.n_uavs} UAVs, and the JAX environment "
                         "flies one; for a team use uavqirl.multi.parallel_env")
    if sc.fading_rewards == "sampled":
        raise ValueError(f'{where}: channel.fading_rewards = "sampled": the JAX environment has '
                         'expected rewards only (fading_rewards = "expected")')
    model = build_model(sc, formulation)
    params = params_of(model, observation)
    return UAVEnv(model, params), params


class Rollout(NamedTuple):
    """A greedy episode from the start (`greedy_rollout`); the return in physical units."""

    total_return: jax.Array
    steps: jax.Array
    arrived: jax.Array
    rebounds: jax.Array
    cells: jax.Array  # (max_steps + 1,) int32: the start, then each step's cell; -1 after


def greedy_rollout(params: EnvParams, policy: Any) -> Rollout:
    """One episode from the start, each action ``policy(obs)``, pure JAX.

    ``policy`` is a JAX function of one observation; at most ``max_steps_in_episode`` steps;
    jit or vmap the call at will.

    ``cells`` holds the trajectory as flat cells (``Scenario.unflat`` gives [ix, iy]), padded
    with -1 after the episode's end, for `uavqirl.model.uav.mdp.esutr_of` and reports.
    """
    f = float_dtype()
    state = initial_state(params)

    def one(carry: tuple[EnvState, jax.Array, jax.Array, jax.Array, jax.Array], _: None
            ) -> tuple[tuple[EnvState, jax.Array, jax.Array, jax.Array, jax.Array], jax.Array]:
        st, done, total, arrived, rebounds = carry
        s = transition(params, st, policy(observe(params, st)))
        live = ~done
        total = total + jnp.where(live, s.reward, 0.0)
        arrived = arrived | (live & s.arrived)
        rebounds = rebounds + (live & s.bumped).astype(jnp.int32)
        cell = jnp.where(live, s.state.cell, -1)
        st = jax.tree.map(lambda x, y: jnp.where(live, x, y), s.state, st)
        return (st, done | s.terminated | s.truncated, total, arrived, rebounds), cell

    zero = jnp.zeros((), jnp.int32)
    init = (state, jnp.zeros((), jnp.bool_), jnp.zeros((), f), jnp.zeros((), jnp.bool_), zero)
    (last, _, total, arrived, rebounds), cells = jax.lax.scan(
        one, init, None, length=params.max_steps_in_episode)
    return Rollout(total, last.time, arrived, rebounds,
                   jnp.concatenate([params.start[None], cells.astype(jnp.int32)]))
