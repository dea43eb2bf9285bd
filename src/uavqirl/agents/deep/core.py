"""The deep learners' compiled core: rejax's PPO and DQN on `UAVEnv`, vmapped over seeds.

Imported only by `uavqirl.agents.deep.learners` when a deep run starts (it needs the ``deep``
extra). What is changed from rejax 0.1.3, and why:

**Truncation bootstraps.** rejax reads gymnax's one ``done`` as terminal, and gymnax's ``step``
replaces the observation of a finished episode by the next episode's first one. Under
``paper`` every episode that does not arrive ends by truncation at the step budget, which the
tabular learners bootstrap (docs/learners.md); the deep learners do the same:

- PPO (`UAVPPO.collect_trajectories`): at a truncated step the reward the advantages see is
  ``r + gamma * V(final_obs)``, the critic's value of the observation the step really reached
  (``info["final_obs"]``, kept by the environment before the auto-reset), and the episode is
  cut there as usual, so no value of the next episode's start leaks in; at a terminal step
  (arrival, failure) nothing is added.
- DQN (`UAVDQN.collect_transitions`): the replay buffer stores ``final_obs`` as the next
  observation and ``terminated`` (not ``done``) as the mask, so the target of a truncated step
  is ``r + gamma * max_a Q_target(final_obs, a)``.

Both observations carry the time left, so the values a truncated step bootstraps from are
those of a state with no steps left as the network extrapolates them.

**Rewards are scale-free.** The learners see ``reward / reward_scale`` (the largest cell rate),
as the tabular learners do; returns are logged in physical units.

**Episodes are logged.** Every finished training episode's return (physical units), length and
arrival are written, in the order they end, into arrays of the train state (`EpisodeLog`),
which are the run's per-episode records.

**Checkpoints are greedy flights.** The evaluation rejax runs every ``eval_freq`` env steps is
replaced by one greedy flight (the argmax action; ties to the lowest, as the tabular learners'
rollouts) of the deterministic environment (the environment's `greedy_rollout`), kept as its
cells (`greedy_cells`); the host replays them by the model's step rule in float64 for the
checkpoint's figures.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import linen as nn
from flax import struct
from rejax import DQN, PPO
from rejax.algos.algorithm import register_init
from rejax.algos.ppo import Trajectory
from rejax.buffers import Minibatch
from rejax.networks import DiscreteQNetwork, DuelingQNetwork, EpsilonGreedyPolicy

from uavqirl.agents.deep.env import greedy_rollout

__all__ = [
    "UAVDQN",
    "UAVPPO",
    "EpisodeLog",
    "checkpoint_callback",
    "greedy_cells",
    "greedy_flight",
    "greedy_policy",
    "numpy_tree",
    "train_seeds",
]


class EpisodeLog(struct.PyTreeNode):
    """Per-episode records in the train state, and the reward scale (a rejax mixin)."""

    log_size: int = struct.field(pytree_node=False, default=1)
    reward_scale: Any = struct.field(pytree_node=True, default=1.0)

    @register_init
    def initialize_episode_log(self, rng: jax.Array) -> dict[str, Any]:
        """The log's arrays in the train state (rejax's ``register_init``)."""
        n = self.num_envs  # type: ignore[attr-defined]
        return {"ep_return": jnp.zeros(n), "ep_length": jnp.zeros(n, jnp.int32),
                "log_return": jnp.zeros(self.log_size),
                "log_length": jnp.zeros(self.log_size, jnp.int32),
                "log_reached": jnp.zeros(self.log_size, jnp.bool_),
                "log_count": jnp.zeros((), jnp.int32)}

    def log_step(self, ts: Any, reward: jax.Array, done: jax.Array,
                 arrived: jax.Array) -> Any:
        """Add a step of every env; write the episodes that ended (beyond the log: dropped)."""
        ret = ts.ep_return + reward
        length = ts.ep_length + 1
        slot = jnp.where(done, ts.log_count + jnp.cumsum(done) - 1, self.log_size)
        return ts.replace(
            log_return=ts.log_return.at[slot].set(ret, mode="drop"),
            log_length=ts.log_length.at[slot].set(length, mode="drop"),
            log_reached=ts.log_reached.at[slot].set(arrived, mode="drop"),
            log_count=ts.log_count + done.sum(dtype=jnp.int32),
            ep_return=jnp.where(done, 0.0, ret), ep_length=jnp.where(done, 0, length))


class UAVPPO(EpisodeLog, PPO):
    """rejax's PPO with truncation bootstrapped and episodes logged (module docstring)."""

    def collect_trajectories(self, ts: Any) -> tuple[Any, Trajectory]:
        """The rollout of rejax's PPO, with a truncated step's reward plus gamma V(final_obs)."""
        def env_step(ts: Any, unused: None) -> tuple[Any, Trajectory]:
            rng, new_rng = jax.random.split(ts.rng)
            ts = ts.replace(rng=rng)
            rng_steps, rng_action = jax.random.split(new_rng, 2)
            rng_steps = jax.random.split(rng_steps, self.num_envs)
            action, log_prob = self.actor.apply(ts.actor_ts.params, ts.last_obs, rng_action,
                                                method="action_log_prob")
            value = self.critic.apply(ts.critic_ts.params, ts.last_obs)
            next_obs, env_state, reward, done, info = self.vmap_step(
                rng_steps, ts.env_state, action, self.env_params)
            ts = self.log_step(ts, reward, done, info["arrived"])
            final_value = self.critic.apply(ts.critic_ts.params, info["final_obs"])
            learned = reward / self.reward_scale + jnp.where(
                info["truncated"], self.gamma * final_value, 0.0)
            transition = Trajectory(ts.last_obs, action, log_prob, learned, value, done)
            ts = ts.replace(env_state=env_state, last_obs=next_obs, last_done=done,
                            global_step=ts.global_step + self.num_envs)
            return ts, transition

        return jax.lax.scan(env_step, ts, None, self.num_steps)

    def networks(self, ts: Any) -> dict[str, Any]:
        """The networks a policy file keeps: actor and critic."""
        return {"actor": ts.actor_ts.params, "critic": ts.critic_ts.params}

    def policy_params(self, ts: Any) -> Any:
        """The parameters the greedy policy reads: the actor's."""
        return ts.actor_ts.params

    def greedy_scores(self, params: Any, obs: jax.Array) -> jax.Array:
        """The actor's logits (argmax: the greedy action)."""
        return self.actor.apply(params, obs,
                                method=lambda m, x: m.action_logits(m.features(x)))


class UAVDQN(EpisodeLog, DQN):
    """rejax's (double) DQN with truncation bootstrapped, episodes logged, sized networks."""

    @classmethod
    def create_agent(cls, config: dict[str, Any], env: Any, env_params: Any) -> dict[str, Any]:
        """The epsilon-greedy Q-network, its hidden layers and activation from the config."""
        agent_cls = {"QNetwork": DiscreteQNetwork,
                     "DuelingQNetwork": DuelingQNetwork}[config.pop("agent", "QNetwork")]
        kwargs = dict(config.pop("agent_kwargs", {}))
        kwargs["activation"] = getattr(nn, kwargs.pop("activation", "relu"))
        kwargs["hidden_layer_sizes"] = tuple(kwargs.pop("hidden_layer_sizes", (64, 64)))
        agent = EpsilonGreedyPolicy(agent_cls)(action_dim=env.action_space(env_params).n,
                                               **kwargs)
        return {"agent": agent}

    def collect_transitions(self, ts: Any, epsilon: jax.Array,
                            uniform: bool | jax.Array = False) -> tuple[Any, Minibatch]:
        """The collection of rejax's DQN, storing the reached observation and the terminal mask."""
        rng, rng_action = jax.random.split(ts.rng)
        ts = ts.replace(rng=rng)

        def sample_uniform(rng: jax.Array) -> jax.Array:
            return jax.random.randint(rng, (self.num_envs,), 0, 4)

        def sample_policy(rng: jax.Array) -> jax.Array:
            return self.agent.apply(ts.q_ts.params, ts.last_obs, rng, epsilon=epsilon,
                                    method="act")

        actions = jax.lax.cond(uniform, sample_uniform, sample_policy, rng_action)
        rng, rng_steps = jax.random.split(ts.rng)
        ts = ts.replace(rng=rng)
        rng_steps = jax.random.split(rng_steps, self.num_envs)
        next_obs, env_state, reward, done, info = self.vmap_step(
            rng_steps, ts.env_state, actions, self.env_params)
        ts = self.log_step(ts, reward, done, info["arrived"])
        batch = Minibatch(obs=ts.last_obs, action=actions, reward=reward / self.reward_scale,
                          next_obs=info["final_obs"], done=info["terminated"])
        ts = ts.replace(last_obs=next_obs, env_state=env_state,
                        global_step=ts.global_step + self.num_envs)
        return ts, batch

    def networks(self, ts: Any) -> dict[str, Any]:
        """The network a policy file keeps: the online Q-network."""
        return {"q": ts.q_ts.params}

    def policy_params(self, ts: Any) -> Any:
        """The parameters the greedy policy reads: the online Q-network's."""
        return ts.q_ts.params

    def greedy_scores(self, params: Any, obs: jax.Array) -> jax.Array:
        """The Q-values (argmax: the greedy action)."""
        return self.agent.apply(params, obs)


def greedy_policy(algo: Any, params: Any) -> Callable[[jax.Array], jax.Array]:
    """Obs (one) -> the greedy action (ties to the lowest, as `jnp.argmax`)."""
    def act(obs: jax.Array) -> jax.Array:
        return jnp.argmax(algo.greedy_scores(params, obs[None])[0])
    return act


def greedy_cells(algo: Any, params: Any) -> jax.Array:
    """The greedy flight's flat cells (`uavqirl.agents.deep.env.greedy_rollout`), -1 padded.

    The host replays them in float64 by the model's own step rule
    (`uavqirl.model.uav.mdp.evaluate_trajectory`), so a float32 network run reports exact
    returns.
    """
    return greedy_rollout(algo.env_params, greedy_policy(algo, params)).cells


def checkpoint_callback(algo: Any, ts: Any, rng: jax.Array) -> dict[str, jax.Array]:
    """Rejax's ``eval_callback``: the greedy flight and the position of training."""
    return {"global_step": ts.global_step, "episodes": ts.log_count,
            "cells": greedy_cells(algo, algo.policy_params(ts))}


@jax.jit
def train_seeds(algo: Any, keys: jax.Array) -> tuple[dict[str, Any], dict[str, jax.Array]]:
    """Train one run per key, vmapped, in one compiled call: (what is kept, checkpoints).

    Kept of each train state: the networks (`networks`), the env steps and the episode log
    (not the optimiser's state nor the replay buffer).

    ``algo`` is a pytree: its numeric hyperparameters and the environment's arrays are traced,
    so configurations that differ only in them share one compiled program.
    """
    def one(key: jax.Array) -> tuple[dict[str, Any], dict[str, jax.Array]]:
        ts, evaluation = algo.train(key)
        kept = {"networks": algo.networks(ts), "global_step": ts.global_step,
                **{k: getattr(ts, k) for k in ("log_return", "log_length", "log_reached",
                                                "log_count")}}
        return kept, evaluation

    return jax.vmap(one)(keys)


greedy_flight = jax.jit(greedy_cells)
"""`greedy_cells`, compiled on its own (a saved policy's flight)."""


def numpy_tree(tree: Any) -> Any:
    """A pytree of device arrays as NumPy arrays."""
    return jax.tree.map(np.asarray, tree)
