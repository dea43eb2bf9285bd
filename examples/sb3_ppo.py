"""Train Stable-Baselines3's PPO on ``uavqirl/UAVUplink-v0`` and score it against the optimum.

    pip install torch==2.13.0 stable-baselines3    # CPU torch first: see docs/deep.md
    python examples/sb3_ppo.py [--scenario paper-env1] [--formulation arrive]
        [--timesteps 200000] [--seed 0]

A client of the package's Gymnasium environment like any other: `gymnasium.make`, a wrapper,
SB3's ``PPO("MlpPolicy", env)``, ``learn``. Then the trained policy flies one episode greedily
(``deterministic=True``) and the script prints its return, the exact optimum's return
(`uavqirl.plan`, objective ``return``, the same MDP), whether each reaches the destination,
and the ratio of the two returns, the quality (under ``arrive`` too, not the ESUTR ratio of
the README's tables), which can never exceed 1 (with ``channel.fading_rewards = "sampled"`` one
episode's return is random and can). Stable-Baselines3 is not a dependency of uavqirl: it is
imported inside `main`, after the arguments are read, so ``--help`` works without it.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

import uavqirl

ENV_ID = "uavqirl:uavqirl/UAVUplink-v0"  # "uavqirl:" makes Gymnasium import the package first


class OneHotTimeLeft(gym.ObservationWrapper):
    """The tabular state as a one-hot vector, with the fraction of the flight time left appended.

    SB3's MlpPolicy would one-hot encode a `Discrete` observation by itself; what it cannot
    know is the time left. Under the ``paper`` formulation the observation is the cell alone,
    yet the best action depends on the steps left (loiter over the users, or head for the
    destination now), and an episode that does not arrive ends by truncation after floor(E/T)
    steps: without the time left the policy cannot tell when to turn home, and its value
    function cannot tell a cell early in the flight from the same cell at the end. Under
    ``arrive`` the observation's homebound bit says when to turn home, but the value of a
    cell still depends on the time left. The feature is ``info["steps_left"] / floor(E/T)``,
    1 at the start and 0 when the flight time is spent.

    An ObservationWrapper whose ``observation()`` sees only the observation, so `reset` and
    `step` keep ``info["steps_left"]`` first (the time left is in the environment's info).
    """

    def __init__(self, env: gym.Env[Any, Any]) -> None:
        super().__init__(env)
        assert isinstance(env.observation_space, spaces.Discrete)
        self.n_states = int(env.observation_space.n)
        self.max_steps = int(env.unwrapped.model.max_steps)  # type: ignore[attr-defined]
        self.observation_space = spaces.Box(0.0, 1.0, (self.n_states + 1,), np.float32)
        self._steps_left = self.max_steps

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset the environment; the observation is encoded with its time left."""
        obs, info = self.env.reset(seed=seed, options=options)
        self._steps_left = info["steps_left"]
        return self.observation(obs), info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Step the environment; the observation is encoded with its time left."""
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._steps_left = info["steps_left"]
        return self.observation(obs), float(reward), terminated, truncated, info

    def observation(self, observation: int) -> np.ndarray:
        """One-hot of the state, then the fraction of the steps left."""
        out = np.zeros(self.n_states + 1, dtype=np.float32)
        out[int(observation)] = 1.0
        out[-1] = self._steps_left / self.max_steps
        return out


# How SB3 treats the two ends of an episode (stable_baselines3/common/vec_env/dummy_vec_env.py
# and common/on_policy_algorithm.py, SB3 2.x): DummyVecEnv reports done = terminated or
# truncated, sets info["TimeLimit.truncated"] = truncated and not terminated, keeps the last
# observation in info["terminal_observation"] and resets. PPO's rollout then, for a done step
# with TimeLimit.truncated set, adds gamma * V(terminal_observation) to that step's reward:
# it bootstraps through the truncation, as if the episode could go on. Termination (arrival,
# and under `arrive` a mission failure) gets no bootstrap. This environment sets truncated
# itself when floor(E/T) steps have passed without arrival (only under `paper`; `arrive`
# always ends by termination), so under `paper` SB3 bootstraps there, although the flight is
# over and the exact optimum counts nothing after it (V_0 = 0). With the time left in the
# observation the terminal observation reads 0 time left, and V there is the network's
# extrapolation from the last steps of the flight, worth about one step's reward: a small
# bias. Without it, V there is the cell's value averaged over the whole flight, up to about
# reward / (1 - gamma): a hundred steps' worth at gamma = 0.99.
def make_env(scenario: str, formulation: str) -> OneHotTimeLeft:
    """The Gymnasium environment, wrapped for SB3's MlpPolicy."""
    return OneHotTimeLeft(gym.make(ENV_ID, scenario=scenario, formulation=formulation))


def greedy_flight(model: Any, env: OneHotTimeLeft, seed: int) -> tuple[float, bool]:
    """One episode flown with the policy's most likely action at every step.

    Gives its return and whether the UAV reached the destination.
    """
    obs, info = env.reset(seed=seed)
    total, ended = 0.0, False
    while not ended:
        action, _ = model.predict(obs, deterministic=True)
        obs, reward, terminated, truncated, info = env.step(int(action))
        total += reward
        ended = terminated or truncated
    return total, bool(info["arrived"])


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The command line (no Stable-Baselines3 needed)."""
    parser = argparse.ArgumentParser(
        description="Train Stable-Baselines3's PPO on uavqirl/UAVUplink-v0, fly it greedily "
                    "once and print its return, the exact optimum's and their ratio (quality).")
    parser.add_argument("--scenario", default="paper-env1",
                        help="a preset name or a scenario TOML file (default: paper-env1)")
    parser.add_argument("--formulation", default="arrive", choices=["paper", "arrive"],
                        help="the MDP (default: arrive)")
    parser.add_argument("--timesteps", type=int, default=200_000,
                        help="environment steps of training (default: 200000; PPO rounds up "
                             "to whole rollouts of 2048 steps)")
    parser.add_argument("--seed", type=int, default=0, help="PPO's and the flight's seed")
    parser.add_argument("--threads", type=int, default=1,
                        help="torch's threads (default: 1, the fastest for this small network)")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    """Train, fly greedily, print the scores; 1 with a message where SB3 is not installed."""
    args = parse_args(argv)
    try:
        import torch
        from stable_baselines3 import PPO
    except ImportError:
        print("SB3 not installed: pip install torch==2.13.0 stable-baselines3 (CPU torch first; "
              "see docs/deep.md)", file=sys.stderr)
        return 1

    # The policy and value networks are two 64 x 64 MLPs fed one observation a step: a second
    # thread gains little, and on a busy machine threads that wait on each other are far
    # slower (2 cores with other work running: 2,040 steps/s on 1 thread, 284 on 2).
    torch.set_num_threads(args.threads)
    env = make_env(args.scenario, args.formulation)
    model = PPO("MlpPolicy", env, seed=args.seed, device="cpu", verbose=0)
    start = time.perf_counter()
    model.learn(total_timesteps=args.timesteps)
    seconds = time.perf_counter() - start
    steps = model.num_timesteps

    flown, arrived = greedy_flight(model, make_env(args.scenario, args.formulation), args.seed)
    best = uavqirl.plan(args.scenario, "return", args.formulation)
    quality = flown / best.value if best.value > 0 else float("nan")
    print(f"scenario {args.scenario}, formulation {args.formulation}, seed {args.seed}")
    print(f"trained PPO for {steps} steps in {seconds:.1f} s: {steps / seconds:.0f} steps/s")
    print(f"greedy return: {flown:.6g} (reached the destination: {'yes' if arrived else 'no'})")
    print(f"optimum return: {best.value:.6g} (reached the destination: "
          f"{'yes' if best.reached_destination else 'no'})")
    print(f"quality: {quality:.6f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
