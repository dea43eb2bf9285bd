"""Deep runs: S seeds of one deep learner trained in one compiled call, as the runs' figures.

`train_deep` builds the rejax algorithm of a `uavqirl.agents.deep.learners.DeepAgent` on the JAX
environment (`uavqirl.agents.deep.env.make_env`), trains every seed vmapped
(`uavqirl.agents.deep.core.train_seeds`) and gives one `DeepRun` per seed: the agent holding the
trained networks, the per-episode records, the checkpoint rows (their flights replayed in
float64 by the model's step rule) and the final flight's cells. `uavqirl.agents.training`
makes `TrainResult` s of them. Needs the ``deep`` extra.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import jax
import numpy as np
from flax import traverse_util

from uavqirl.agents.deep import core
from uavqirl.agents.deep.env import make_env
from uavqirl.agents.deep.requirements import configure_jax, quiet_jax
from uavqirl.agents.kernels import CHECKPOINT_COLUMNS, RolloutFigures
from uavqirl.model.arrays import BoolArray, FloatArray, IntArray
from uavqirl.model.uav.mdp import Model, evaluate_trajectory, rate_sum_of

__all__ = ["DeepRun", "budget", "fly_greedy", "initial_parameters", "jax_key", "train_deep"]


@dataclass
class DeepRun:
    """One seed's outcome of `train_deep` (returns in physical units)."""

    agent: Any
    returns: FloatArray
    lengths: IntArray
    reached: BoolArray
    checkpoints: FloatArray  # rows of CHECKPOINT_COLUMNS
    cells: IntArray  # the final greedy flight's flat cells, start first
    env_steps: int
    wall_s: float
    compile_s: float


@dataclass(frozen=True)
class Budget:
    """A deep run's budget in env steps, and its checkpoint grid."""

    steps_per_episode: int
    eval_freq: int  # env steps between checkpoints (a whole number of rejax iterations)
    checkpoints: int
    episodes: int
    every: int

    @property
    def total_timesteps(self) -> int:
        """Env steps of the run: checkpoints x eval_freq."""
        return self.checkpoints * self.eval_freq

    def episode_column(self) -> list[int]:
        """The budget episodes at each checkpoint: its env steps / steps_per_episode, rounded.

        The last one is ``episodes``; where eval_freq is every x steps_per_episode, this is the
        tabular grid (k x every).
        """
        out = [min(self.episodes, round((k + 1) * self.eval_freq / self.steps_per_episode))
               for k in range(self.checkpoints)]
        out[-1] = self.episodes
        return out


def budget(cls: type[Any], model: Model, params: dict[str, Any], episodes: int,
           every: int) -> Budget:
    """The env steps of ``episodes`` budget episodes and the checkpoint every ``every``.

    A checkpoint falls every ``every`` x ``steps_per_episode`` env steps, rounded up to whole
    rejax iterations (PPO: num_envs x num_steps env steps; DQN: num_envs), and the run ends at
    the checkpoint that covers ``episodes`` x ``steps_per_episode`` (the tabular grid: every
    ``every`` episodes and at the end).
    """
    spe = int(params["steps_per_episode"]) or model.max_steps
    iteration = params["num_envs"] * (params["num_steps"] if cls.kind == "ppo" else 1)
    first = min(every, episodes) if every else episodes
    eval_freq = max(iteration, math.ceil(first * spe / iteration) * iteration)
    n = max(1, math.ceil(episodes * spe / eval_freq))
    return Budget(spe, eval_freq, n, episodes, every)


def jax_key(seed: int) -> jax.Array:
    """The JAX key of a run's seed: the first 32-bit word of its `numpy.random.SeedSequence`."""
    return jax.random.PRNGKey(int(np.random.SeedSequence(seed).generate_state(1)[0]))


def _log_size(model: Model, total: int, num_envs: int) -> int:
    """An upper bound on the episodes a run can finish in ``total`` env steps.

    The shortest episode arrives (the fewest steps from the start to the destination) or,
    under ``arrive``, fails as soon as it can (each step lowers the slack by at most 2).
    """
    d = int(model.distance[model.start])
    shortest = max(1, min(d, model.max_steps))
    if model.formulation == "arrive":
        shortest = max(1, min(shortest, (model.max_steps - d + 2) // 2))
    return total // shortest + num_envs + 1


def build_algo(cls: type[Any], model: Model, params: dict[str, Any],
               plan: Budget) -> Any:
    """The rejax algorithm of a deep learner on the model's JAX environment."""
    configure_jax()
    env, env_params = make_env(model.scenario, model.formulation, cls.observation)
    agent_kwargs = {"hidden_layer_sizes": (int(params["hidden"]),) * int(params["layers"]),
                    "activation": "relu"}
    common: dict[str, Any] = {
        "env": env, "env_params": env_params, "agent_kwargs": agent_kwargs,
        "learning_rate": float(params["learning_rate"]), "gamma": float(params["gamma"]),
        "max_grad_norm": float(params["max_grad_norm"]),
        "total_timesteps": plan.total_timesteps, "eval_freq": plan.eval_freq,
        "skip_initial_evaluation": True, "num_envs": int(params["num_envs"]),
        "reward_scale": float(model.reward_scale),
        "log_size": _log_size(model, plan.total_timesteps, int(params["num_envs"])),
    }
    if cls.kind == "ppo":
        algo = core.UAVPPO.create(
            **common, num_steps=int(params["num_steps"]), num_epochs=int(params["num_epochs"]),
            num_minibatches=int(params["num_minibatches"]),
            gae_lambda=float(params["gae_lambda"]), clip_eps=float(params["clip_eps"]),
            ent_coef=float(params["ent_coef"]), vf_coef=float(params["vf_coef"]))
    else:
        algo = core.UAVDQN.create(
            **common, eps_start=float(params["eps_start"]), eps_end=float(params["eps_end"]),
            exploration_fraction=float(params["exploration_fraction"]),
            buffer_size=int(params["buffer_size"]), fill_buffer=int(params["fill_buffer"]),
            batch_size=int(params["batch_size"]),
            target_update_freq=int(params["target_update_freq"]), polyak=0.0,
            num_epochs=int(params["num_epochs"]), ddqn=params["ddqn"] == "yes")
    return algo.replace(eval_callback=core.checkpoint_callback)


def _flatten(networks: Any) -> dict[str, np.ndarray]:
    """Networks' parameters (`core.UAVPPO.networks`) as flat named arrays (a policy's tables)."""
    flat = traverse_util.flatten_dict(jax.tree.map(np.asarray, networks), sep="/")
    return {k: np.ascontiguousarray(v) for k, v in sorted(flat.items())}


def _policy_params(tables: dict[str, np.ndarray], kind: str) -> Any:
    prefix = "actor/" if kind == "ppo" else "q/"
    part = {k[len(prefix):]: v for k, v in tables.items() if k.startswith(prefix)}
    return traverse_util.unflatten_dict(part, sep="/")


def initial_parameters(agent: Any) -> dict[str, np.ndarray]:
    """The untrained networks of ``agent`` (key 0): the tables' names, shapes and dtypes."""
    cls = type(agent)
    plan = budget(cls, agent.model, agent.params, 0, 0)
    algo = build_algo(cls, agent.model, agent.params, plan)
    with quiet_jax():
        return _flatten(algo.networks(algo.init_state(jax.random.PRNGKey(0))))


def _replay(model: Model, cells: np.ndarray) -> tuple[RolloutFigures, IntArray]:
    """A flight's figures in float64 by the model's step rule, and its flat cells.

    ``cells``: the JAX flight's (`core.greedy_cells`), start first, padded with -1.
    """
    flat = cells[cells >= 0].astype(np.int64)
    n2 = model.scenario.cells[1]
    ev = evaluate_trajectory(model, [(int(c) // n2, int(c) % n2) for c in flat])
    return RolloutFigures(steps=ev.steps, total_return=ev.total_return,
                          reached=ev.reached_destination, rebounds=ev.rebounds,
                          rate_sum=rate_sum_of(model, flat)), flat


def fly_greedy(agent: Any, model: Model) -> tuple[RolloutFigures, IntArray]:
    """The greedy flight of a (trained or loaded) deep agent on ``model``."""
    cls = type(agent)
    algo = build_algo(cls, model, agent.params, budget(cls, model, agent.params, 0, 0))
    return _replay(model, np.asarray(core.greedy_flight(algo, _policy_params(agent.tables,
                                                                              cls.kind))))


_COMPILED: set[tuple[Any, ...]] = set()
"""The (learner, shapes) configurations compiled in this process (compile_s after the first)."""


def _untrained(cls: type[Any], model: Model, params: dict[str, Any], algo: Any,
               seed: int) -> DeepRun:
    """A run of 0 episodes: the networks ``algo.train`` would start from, no checkpoint."""
    agent = cls(model, params, np.random.default_rng(seed))
    agent.seed = seed
    with quiet_jax():
        agent.load_tables(_flatten(algo.networks(algo.init_state(jax_key(seed)))))
    return DeepRun(agent=agent, returns=np.zeros(0), lengths=np.zeros(0, dtype=np.int64),
                   reached=np.zeros(0, dtype=np.bool_),
                   checkpoints=np.zeros((0, len(CHECKPOINT_COLUMNS))),
                   cells=np.array([model.start], dtype=np.int64), env_steps=0, wall_s=0.0,
                   compile_s=0.0)


def train_deep(cls: type[Any], model: Model, params: dict[str, Any], seeds: list[int],
               episodes: int, every: int) -> list[DeepRun]:
    """Train one run per seed of ``cls`` on ``model``, vmapped in one compiled call."""
    plan = budget(cls, model, params, episodes, every)
    algo = build_algo(cls, model, params, plan)
    if not episodes:  # nothing to learn: each seed's untrained networks, as training starts
        return [_untrained(cls, model, params, algo, seed) for seed in seeds]
    keys = jax.numpy.stack([jax_key(s) for s in seeds])
    start = time.perf_counter()
    with quiet_jax():
        compiled = core.train_seeds.lower(algo, keys).compile()
    compile_s = time.perf_counter() - start
    start = time.perf_counter()
    kept, evaluation = compiled(algo, keys)
    kept, evaluation = core.numpy_tree(kept), core.numpy_tree(evaluation)
    wall = time.perf_counter() - start
    columns = plan.episode_column()
    runs = []
    for i, seed in enumerate(seeds):
        agent = cls(model, params, np.random.default_rng(seed))
        agent.seed = seed
        one = jax.tree.map(lambda x, i=i: x[i], kept)
        agent.load_tables(_flatten(one["networks"]))
        agent.episodes_done = episodes
        rows = np.zeros((len(columns), len(CHECKPOINT_COLUMNS)))
        cells = np.array([model.start], dtype=np.int64)
        for k, episode in enumerate(columns):
            fig, cells = _replay(model, evaluation["cells"][i, k])
            rows[k] = (episode, fig.total_return, fig.reached, fig.rebounds, fig.rate_sum,
                       fig.steps)
        n = min(int(one["log_count"]), one["log_return"].shape[0])
        runs.append(DeepRun(
            agent=agent, returns=one["log_return"][:n].astype(np.float64),
            lengths=one["log_length"][:n].astype(np.int64),
            reached=one["log_reached"][:n].copy(), checkpoints=rows, cells=cells,
            env_steps=int(one["global_step"]),
            wall_s=wall / len(seeds), compile_s=compile_s))
    return runs
