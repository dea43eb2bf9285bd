"""Deep reinforcement learning with JAX: the single-UAV MDP as a gymnax environment.

Needs the optional extra (``pip install 'uavqirl[deep]'``: JAX, gymnax, rejax, flax); without
it, importing this module raises `uavqirl.agents.deep.requirements.DeepUnavailableError` (an
ImportError) in one line naming the missing package. On import it points JAX's persistent
compilation cache at ``UAVQIRL_JAX_CACHE`` (default ``~/.cache/uavqirl/jax``;
`uavqirl.agents.deep.requirements.configure_jax`).

`make_env` builds the environment (`UAVEnv`) and its parameters (`EnvParams`) of a one-UAV
scenario with expected rewards; its transitions are those of `uavqirl.model.uav.mdp.step_rule`,
its rewards the model's in physical units, and its observations (`OBSERVATIONS`) flat float
vectors: ``onehot`` (the tabular state and the time left) or ``view`` (the map's channels and
the time left). docs/deep.md states the layouts. The code lives in
`uavqirl.agents.deep.env`; this module re-exports it::

    import jax
    from uavqirl.deep import make_env

    env, params = make_env("paper-env1", formulation="arrive", observation="view")
    keys = jax.random.split(jax.random.key(0), 1024)
    obs, state = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    step = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))
    actions = jax.random.randint(jax.random.key(1), (1024,), 0, env.num_actions)
    obs, state, reward, done, info = step(keys, state, actions, params)
    # an ended episode restarts at once; info["final_obs"] is the observation before that
"""

from __future__ import annotations

from uavqirl.agents.deep.requirements import DeepUnavailableError, require_deep

require_deep()

from uavqirl.agents.deep.env import (  # noqa: E402  (after the extra's check)
    OBSERVATIONS,
    VIEW_CHANNELS,
    EnvParams,
    EnvState,
    Rollout,
    UAVEnv,
    greedy_rollout,
    make_env,
    observation_size,
    view_scalars,
    view_shape,
)

__all__ = ["OBSERVATIONS", "VIEW_CHANNELS", "DeepUnavailableError", "EnvParams", "EnvState",
           "Rollout", "UAVEnv", "greedy_rollout", "make_env", "observation_size",
           "require_deep", "view_scalars", "view_shape"]
