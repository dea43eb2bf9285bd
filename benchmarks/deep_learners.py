"""Benchmark of the deep learners' training speed: env steps per second, 20 seeds vmapped.

PPO (``ppo``: the one-hot observation, the learner's defaults: 16 envs x 128 steps per update,
4 epochs of 4 minibatches, 2 x 64 ReLU) on paper-env1 under ``arrive``, 20 seeds trained in one
compiled call (`uavqirl.agents.training.train_many`), and DQN (``dqn``, defaults) beside it;
env steps per second = seeds x env steps per seed / the call's wall time, compilation excluded
(it is timed apart). Held to one core both ways: the process is pinned to CPU 0
(``os.sched_setaffinity``) and XLA is told to use one thread (``XLA_FLAGS``, set before JAX is
imported). The Stable-Baselines3 figure it is compared with is ``benchmarks/sb3_record.json``
(`sb3_speed.py`, which runs where SB3 is installed, on one core too, PPO with SB3's defaults on
the Gymnasium env); the ratio is printed and noted where that record exists.

    .venv/bin/python benchmarks/deep_learners.py [--episodes N] [--seeds S]
"""

from __future__ import annotations

import os

from machine import XLA_ONE_THREAD, pin_to_one_core  # benchmarks/machine.py

os.environ["XLA_FLAGS"] = XLA_ONE_THREAD
PINNED = pin_to_one_core()  # before JAX starts its threads

import argparse  # noqa: E402
import json  # noqa: E402
from pathlib import Path  # noqa: E402

import figures  # noqa: E402  (benchmarks/figures.py)
from uavqirl.agents.training import train_many  # noqa: E402

HERE = Path(__file__).resolve().parent


def measure(algorithm: str, episodes: int, seeds: int) -> tuple[float, float, int]:
    """(env steps/s over all seeds, compile seconds, env steps per seed) of one vmapped call."""
    runs = train_many("paper-env1", algorithm, episodes, list(range(seeds)),
                      formulation="arrive", checkpoint_every=max(1, episodes // 10),
                      greedy_trajectory=False)
    result = runs[0][0]
    wall = result.wall_s * seeds  # the call's time (shared equally among the seeds)
    return seeds * result.steps_total / wall, result.compile_s, result.steps_total


def main() -> None:
    """Measure PPO and DQN; print and note the figures, and the ratio to SB3's PPO."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=100,
                   help="budget episodes per seed (x 900 env steps; default 100)")
    p.add_argument("--seeds", type=int, default=20)
    args = p.parse_args()
    print(f"one core: {PINNED}, XLA_FLAGS={XLA_ONE_THREAD!r}")
    sb3_path = HERE / "sb3_record.json"
    sb3 = json.loads(sb3_path.read_text(encoding="utf-8")) if sb3_path.exists() else {}
    for algorithm in ("ppo", "dqn"):
        rate, compile_s, steps = measure(algorithm, args.episodes, args.seeds)
        print(f"{algorithm}: {args.seeds} seeds x {steps} env steps: {rate:,.0f} env steps/s "
              f"on one core (compile {compile_s:.1f} s)")
        figures.note("deep_learners", f"{algorithm}_{args.seeds}_seeds_steps_per_s", rate,
                     "steps/s")
        other = sb3.get(f"{algorithm}_steps_per_s")
        if other:
            print(f"  SB3's {algorithm.upper()} on the Gymnasium env ({sb3_path.name}): "
                  f"{other:,.0f} env steps/s: {rate / other:.1f}x")
            figures.note("deep_learners", f"{algorithm}_over_sb3", rate / other, "ratio")
    figures.save()


if __name__ == "__main__":
    main()
