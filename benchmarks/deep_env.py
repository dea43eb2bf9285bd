"""Environment steps per second of the JAX environment against the Gymnasium one, on one core.

Three ways to step paper-env1 (``paper`` formulation by default) with uniformly random actions,
an ended episode starting again at once:

- the JAX environment (`uavqirl.deep.make_env`, ``onehot`` and ``view`` observations), vmapped
  over ``--envs`` copies (1024) and jitted as one ``lax.scan`` over ``--steps`` steps (1000) of
  actions drawn beforehand; the observations are carried through the scan, so that XLA cannot
  drop them; best of ``--repeats`` calls after a first, compiling one;
- the Gymnasium environment `uavqirl.model.uav.env.UAVUplinkEnv` alone (no wrappers), reset
  where an episode ends, ``--gym-steps`` steps;
- ``gymnasium.vector.SyncVectorEnv`` of 16 of those (its own auto-reset), the same number of
  environment steps in all.

The process is held to one core in both ways at once, before JAX is imported: XLA's CPU
threads are switched off (``XLA_FLAGS="--xla_cpu_multi_thread_eigen=false
intra_op_parallelism_threads=1"``), and the process is pinned to one CPU
(``os.sched_setaffinity(0, {cpu})``, the lowest CPU it may use; where the call does not exist
it runs unpinned and says so). The target: the vmapped JAX environment at least 100 times the
single Gymnasium environment's steps per second.

    .venv/bin/python benchmarks/deep_env.py [--envs 1024] [--steps 1000] [--gym-steps 100000]
"""

from __future__ import annotations

import os

from machine import XLA_ONE_THREAD, pin_to_one_core  # benchmarks/machine.py

os.environ["XLA_FLAGS"] = XLA_ONE_THREAD
PINNED = pin_to_one_core()  # before JAX starts its threads

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from typing import Any  # noqa: E402

import gymnasium  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import figures  # noqa: E402  (benchmarks/figures.py)
from machine import cpu_name  # noqa: E402  (benchmarks/machine.py)
from uavqirl.deep import make_env  # noqa: E402
from uavqirl.model.uav.env import UAVUplinkEnv  # noqa: E402

BENCHMARK = "deep_env"


def jax_rate(scenario: str, formulation: str, observation: str, envs: int, steps: int,
             repeats: int) -> tuple[float, float]:
    """(best env steps/s, the first call's seconds, compilation included) of the JAX env."""
    env, params = make_env(scenario, formulation, observation)
    keys = jax.random.split(jax.random.key(0), envs)
    obs, state = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    actions = jax.random.randint(jax.random.key(1), (steps, envs), 0, env.num_actions,
                                 dtype=jnp.int32)
    step = jax.vmap(env.step, in_axes=(None, 0, 0, None))
    key = jax.random.key(2)  # the transitions use no randomness

    @jax.jit
    def run(state: Any, obs: jax.Array, actions: jax.Array) -> tuple[Any, jax.Array, jax.Array]:
        def one(carry: Any, a: jax.Array) -> tuple[Any, None]:
            st, ob, total = carry
            ob, st, reward, _, _ = step(key, st, a, params)
            return (st, ob, total + reward.sum()), None

        (state, obs, total), _ = jax.lax.scan(one, (state, obs, jnp.zeros(())), actions)
        return state, obs, total

    start = time.perf_counter()
    jax.block_until_ready(run(state, obs, actions))
    first = time.perf_counter() - start
    best = 0.0
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(run(state, obs, actions))
        best = max(best, envs * steps / (time.perf_counter() - start))
    return best, first


def gym_rate(scenario: str, formulation: str, steps: int, repeats: int) -> float:
    """Best env steps/s of one `UAVUplinkEnv`, random actions, reset where an episode ends."""
    env = UAVUplinkEnv(scenario, formulation)
    actions = np.random.default_rng(0).integers(0, 4, size=steps).tolist()
    best = 0.0
    for _ in range(repeats):
        env.reset(seed=0)
        start = time.perf_counter()
        for a in actions:
            _, _, term, trunc, _ = env.step(a)
            if term or trunc:
                env.reset()
        best = max(best, steps / (time.perf_counter() - start))
    return best


def sync_vector_rate(scenario: str, formulation: str, n: int, steps: int, repeats: int) -> float:
    """Best env steps/s of ``SyncVectorEnv`` of ``n`` `UAVUplinkEnv` (``steps`` in all)."""
    vec = gymnasium.vector.SyncVectorEnv([lambda: UAVUplinkEnv(scenario, formulation)] * n)
    calls = max(steps // n, 1)
    actions = np.random.default_rng(0).integers(0, 4, size=(calls, n))
    best = 0.0
    for _ in range(repeats):
        vec.reset(seed=0)
        start = time.perf_counter()
        for a in actions:
            vec.step(a)
        best = max(best, calls * n / (time.perf_counter() - start))
    vec.close()
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper-env1")
    ap.add_argument("--formulation", default="paper", choices=("paper", "arrive"))
    ap.add_argument("--envs", type=int, default=1024)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--gym-steps", type=int, default=100_000)
    ap.add_argument("--vector", type=int, default=16)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()

    print("configuration")
    print(f"  scenario      {args.scenario} ({args.formulation}), random actions")
    print(f"  jax           {args.envs} envs vmapped x {args.steps} steps in one jitted scan "
          f"(best of {args.repeats}); jax {jax.__version__} on {jax.devices()[0].platform}")
    print(f"  gymnasium     {args.gym_steps} steps (best of {args.repeats}); SyncVectorEnv of "
          f"{args.vector}; gymnasium {gymnasium.__version__}")
    print(f"  cpu           {cpu_name()}, {PINNED}; XLA threads off "
          f"(XLA_FLAGS={os.environ['XLA_FLAGS']!r}); python {platform.python_version()}")
    gym = gym_rate(args.scenario, args.formulation, args.gym_steps, args.repeats)
    vec = sync_vector_rate(args.scenario, args.formulation, args.vector, args.gym_steps,
                           args.repeats)
    print("env steps per second")
    print(f"  Gymnasium UAVUplinkEnv, one          {gym:>14,.0f}")
    print(f"  Gymnasium SyncVectorEnv of {args.vector:<3}       {vec:>14,.0f}")
    figures.note(BENCHMARK, "gymnasium_steps_per_s", gym, "env steps/s")
    figures.note(BENCHMARK, f"sync_vector{args.vector}_steps_per_s", vec, "env steps/s")
    for observation in ("onehot", "view"):
        rate, first = jax_rate(args.scenario, args.formulation, observation, args.envs,
                               args.steps, args.repeats)
        print(f"  JAX, {observation:<6} x {args.envs} vmapped       {rate:>14,.0f}   "
              f"({rate / gym:,.0f} x one Gymnasium env; first call {first:.2f} s)")
        figures.note(BENCHMARK, f"jax_{observation}_vmap{args.envs}_steps_per_s", rate,
                     "env steps/s")
        figures.note(BENCHMARK, f"jax_{observation}_over_gymnasium", rate / gym, "ratio")
    figures.save()


if __name__ == "__main__":
    main()
