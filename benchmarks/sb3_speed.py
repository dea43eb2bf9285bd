"""Stable-Baselines3's PPO and DQN on uavqirl/UAVUplink-v0: environment steps per second, one core.

    /work/sb3venv/bin/python benchmarks/sb3_speed.py [--timesteps 50000] [--warmup 4096]
        [--scenario paper-env1] [--formulation arrive] [--no-record]

Needs Stable-Baselines3 and torch beside the package (not dependencies of uavqirl; docs/deep.md
says how to install them in a virtualenv of their own); without them it prints one line,
"SB3 not installed: ...", and exits 0.

The environment is the one of examples/sb3_ppo.py: `gymnasium.make` wrapped in its
`OneHotTimeLeft` (imported from there: one definition). Both learners are pinned to one core
(``machine.pin_to_one_core``, ``torch.set_num_threads(1)``), on the CPU, with
``MlpPolicy`` and SB3's defaults: PPO n_steps 2048, batch 64, 10 epochs; DQN learning_starts
100 (SB3's default, already small), train_freq 4, batch 32, except its replay buffer, sized to
hold the whole run (so it behaves as the default 10^6 one, which SB3 would check against the
free memory). Each learns ``--warmup`` steps first (torch's first calls), then ``--timesteps``
steps in ``--chunks`` calls of `learn`, each timed with `time.perf_counter` (PPO rounds each
up to whole rollouts of 2048). The figure is the best chunk's steps/s, as throughput.py keeps
the best of its repeats: on a shared machine other work only slows a chunk down; the rate
over all the chunks is recorded beside it. The figures go to benchmarks/sb3_record.json (atomic
write) unless ``--no-record``, with the machine's processor, the date, the versions and the
load average when the run began (a busy machine reads slower).
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "examples"))

from figures import write_json  # noqa: E402  (benchmarks/figures.py)
from machine import cpu_name, pin_to_one_core  # noqa: E402  (benchmarks/machine.py)
from sb3_ppo import make_env  # noqa: E402  (examples/sb3_ppo.py: the env and its wrapper)

RECORD = Path(__file__).resolve().parent / "sb3_record.json"


def steps_per_second(model: Any, warmup: int, timesteps: int, chunks: int
                     ) -> tuple[float, float]:
    """``model`` learns ``warmup`` steps, then ``timesteps`` more in ``chunks`` timed calls.

    Gives (the best chunk's steps/s, all the chunks' steps over their seconds).
    """
    model.learn(total_timesteps=warmup)
    rates, steps, seconds = [], 0, 0.0
    for _ in range(chunks):
        before = model.num_timesteps
        start = time.perf_counter()
        model.learn(total_timesteps=timesteps // chunks, reset_num_timesteps=False)
        took = time.perf_counter() - start
        rates.append((model.num_timesteps - before) / took)
        steps += model.num_timesteps - before
        seconds += took
    return max(rates), steps / seconds


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--timesteps", type=int, default=50_000,
                        help="timed environment steps per learner (default: 50000)")
    parser.add_argument("--warmup", type=int, default=4096,
                        help="untimed steps first (default: 4096)")
    parser.add_argument("--chunks", type=int, default=5,
                        help="timed learn() calls the steps are split into; the figure is the "
                             "best one's rate (default: 5)")
    parser.add_argument("--scenario", default="paper-env1")
    parser.add_argument("--formulation", default="arrive", choices=["paper", "arrive"])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-record", action="store_true",
                        help="print only; do not write benchmarks/sb3_record.json")
    args = parser.parse_args(argv)
    try:
        import stable_baselines3
        import torch
        from stable_baselines3 import DQN, PPO
    except ImportError as exc:
        print(f"SB3 not installed: {exc}; pip install torch==2.13.0 stable-baselines3 in a "
              "virtualenv of its own (docs/deep.md)")
        return 0

    pinned = pin_to_one_core()
    torch.set_num_threads(1)
    load = os.getloadavg()[0]
    print(f"{cpu_name()}; one core ({pinned}, torch threads 1); load average {load:.2f}")
    print(f"Stable-Baselines3 {stable_baselines3.__version__}, torch {torch.__version__}, "
          f"Python {platform.python_version()}; {args.scenario}, {args.formulation}; "
          f"{args.timesteps} timed steps after {args.warmup}")

    env = make_env(args.scenario, args.formulation)
    ppo = PPO("MlpPolicy", env, seed=args.seed, device="cpu")
    ppo_rate, ppo_overall = steps_per_second(ppo, args.warmup, args.timesteps, args.chunks)
    print(f"PPO: {ppo_rate:.0f} env steps/s (best chunk; {ppo_overall:.0f} over all)")
    dqn = DQN("MlpPolicy", make_env(args.scenario, args.formulation), seed=args.seed,
              device="cpu", buffer_size=args.warmup + args.timesteps)
    dqn_rate, dqn_overall = steps_per_second(dqn, args.warmup, args.timesteps, args.chunks)
    print(f"DQN: {dqn_rate:.0f} env steps/s (best chunk; {dqn_overall:.0f} over all)")

    if not args.no_record:
        write_json(RECORD, {
            "ppo_steps_per_s": round(ppo_rate, 1),
            "dqn_steps_per_s": round(dqn_rate, 1),
            "ppo_steps_per_s_overall": round(ppo_overall, 1),
            "dqn_steps_per_s_overall": round(dqn_overall, 1),
            "chunks": args.chunks,
            "cpu": cpu_name(),
            "cores_used": 1,
            "load_average_1min": round(load, 2),
            "date": datetime.date.today().isoformat(),
            "torch": torch.__version__,
            "stable_baselines3": stable_baselines3.__version__,
            "python": platform.python_version(),
            "scenario": args.scenario,
            "formulation": args.formulation,
            "timesteps": args.timesteps,
            "warmup": args.warmup,
            "command": f"python benchmarks/sb3_speed.py --timesteps {args.timesteps} "
                       f"--warmup {args.warmup} --chunks {args.chunks} --scenario {args.scenario} "
                       f"--formulation {args.formulation} --seed {args.seed}",
        })
        print(f"wrote {RECORD.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
