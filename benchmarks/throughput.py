"""Throughput of the compiled learners against the plain-Python QiRL oracle, on one core.

    .venv/bin/python benchmarks/throughput.py [--scenario paper-env1] [--formulation paper]
        [--episodes 20000] [--oracle-episodes 50] [--repeats 3] [--no-cold]

Prints the configuration, agent steps per second of each learner (a fresh agent learning from
scratch, one `learn(episodes)` call = one kernel call, best of ``--repeats``) and of the
plain-Python Algorithm 1 of tests/oracle_qirl.py measured in the same run, the ratios
kernel / oracle, and the compile times apart: in this process (a load from Numba's on-disk cache
when it is warm), and, unless ``--no-cold``, cold (a fresh, empty cache, in a subprocess) and
warm (the same cache again, in another subprocess), each as the first ``learn(1)`` and then
the first ``learn_checkpointed(1, 1)`` (together what `uavqirl.agents.training.warm_up`, and so
``uavqirl train``, pays before learning). Targets: >= 20 million agent steps/s and
>= 150x the oracle for qirl and both Q-learning variants, >= 2 million for qirl-grover.
Then sampled-fading rewards beside expected ones, and the city maps (city-manhattan-32 and the
50 x 50 city-mixed-50) beside the base scenario: on the 50 x 50 map at least half its rate.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT))  # tests/test_agents.py imports tests.oracle_qirl

import figures  # noqa: E402  (benchmarks/figures.py)
from machine import cpu_name, pin_to_one_core  # noqa: E402  (benchmarks/machine.py)
from oracle_qirl import run_qirl  # noqa: E402
from test_agents import python_qlearning  # noqa: E402
from uavqirl.agents import ALGORITHMS, get_algorithm  # noqa: E402
from uavqirl.model.scenarios.scenario import Scenario  # noqa: E402
from uavqirl.model.uav.mdp import build_model  # noqa: E402

LEARNERS = ("qirl", "qirl-grover", "qlearning-egreedy", "qlearning-boltzmann")
TARGETS = {"qirl": (20e6, 150.0), "qirl-grover": (2e6, None),
           "qlearning-egreedy": (20e6, 150.0), "qlearning-boltzmann": (20e6, 150.0)}

_COMPILE_CHILD = """
import json, sys, time
import numpy as np
from uavqirl.agents import get_algorithm
from uavqirl.model.uav.mdp import build_model
from uavqirl.model.scenarios.scenario import Scenario
model = build_model(Scenario.load(sys.argv[1]), sys.argv[2])
out = {}
for name in sys.argv[3:]:
    agent = get_algorithm(name)(model, None, np.random.default_rng(0))
    start = time.perf_counter()
    agent.learn(1)
    middle = time.perf_counter()
    agent.learn_checkpointed(1, 1)
    out[name] = [middle - start, time.perf_counter() - middle]
print(json.dumps(out))
"""


def compile_times_in_subprocess(cache_dir: str, scenario: str, formulation: str
                                ) -> dict[str, tuple[float, float]]:
    """Per learner, the seconds of the first ``learn(1)`` and ``learn_checkpointed(1, 1)``."""
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    proc = subprocess.run([sys.executable, "-c", _COMPILE_CHILD, scenario, formulation,
                           *LEARNERS], env=env, capture_output=True, text=True, check=True)
    times = json.loads(proc.stdout.strip().splitlines()[-1])
    return {k: (float(v[0]), float(v[1])) for k, v in times.items()}


def rate_of(name: str, model: object, episodes: int, repeats: int) -> tuple[float, int]:
    """Best agent steps/s of a fresh agent (seed 0) learning ``episodes`` episodes."""
    best, steps = 0.0, 0
    for _ in range(repeats):
        agent = get_algorithm(name)(model, None, np.random.default_rng(0))  # type: ignore[arg-type]
        start = time.perf_counter()
        stats = agent.learn(episodes)
        elapsed = time.perf_counter() - start
        steps = stats.steps
        best = max(best, steps / elapsed)
    return best, steps


def python_rate(name: str, model: object, episodes: int, repeats: int) -> tuple[float, int]:
    """Best agent steps/s of the same algorithm in plain Python (same draws as the kernel)."""
    best, steps = 0.0, 0
    for _ in range(repeats):
        start = time.perf_counter()
        if name.startswith("qirl"):
            run = run_qirl(model, episodes, np.random.default_rng(0),  # type: ignore[arg-type]
                           record_actions=False)
            steps = run.steps
        else:
            hyper = get_algorithm(name).resolve_hyperparameters(None)
            _, actions = python_qlearning(model, episodes,  # type: ignore[arg-type]
                                          np.random.default_rng(0),
                                          name == "qlearning-boltzmann", hyper)
            steps = len(actions)
        best = max(best, steps / (time.perf_counter() - start))
    return best, steps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper-env1")
    ap.add_argument("--formulation", default="paper", choices=("paper", "arrive"))
    ap.add_argument("--episodes", type=int, default=20000)
    ap.add_argument("--oracle-episodes", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-cold", action="store_true", help="skip the cold/warm subprocesses")
    args = ap.parse_args()

    pinned = pin_to_one_core()
    scenario = Scenario.load(args.scenario)
    model = build_model(scenario, args.formulation)
    print("configuration")
    print(f"  scenario      {scenario.name} ({args.formulation}), {scenario.cells[0]}x"
          f"{scenario.cells[1]} cells, {model.n_states} states, at most {model.max_steps} "
          "steps per episode")
    print(f"  episodes      long run {args.episodes} per learner (best of {args.repeats}); "
          f"plain Python and the kernels' same workload: the first {args.oracle_episodes} "
          f"(best of {args.repeats}, kernels best of {max(args.repeats, 5)}); "
          "default hyperparameters, seed 0")
    print(f"  cpu           {cpu_name()}, {pinned}; python {platform.python_version()}, "
          f"numpy {np.__version__}, numba {__import__('numba').__version__}")

    # compile in this process (from the on-disk cache if it is warm)
    compile_here: dict[str, tuple[float, bool]] = {}
    for name in LEARNERS:
        start = time.perf_counter()
        get_algorithm(name)(model, None, np.random.default_rng(0)).learn(1)
        elapsed = time.perf_counter() - start
        kernel = _kernel_of(name)
        hit = bool(kernel is not None and sum(kernel.stats.cache_hits.values()) > 0)
        compile_here[name] = (elapsed, hit)

    oracle_rate, oracle_steps = python_rate("qirl", model, args.oracle_episodes, args.repeats)
    figures.note("throughput", "oracle_steps_per_s", oracle_rate, "agent steps/s")
    print()
    print(f"  plain-Python QiRL oracle (tests/oracle_qirl.py): {oracle_steps:,} agent steps, "
          f"{oracle_rate:,.0f} steps/s (best of {args.repeats})")
    print()
    print(f"  {'learner':<21}{'long run steps/s':>18}{'x oracle':>10}   target"
          f"{'':<23}{'first ' + str(args.oracle_episodes) + ' episodes: kernel':>30}"
          f"{'plain Python':>14}{'ratio':>8}")
    for name in LEARNERS:
        rate, _ = rate_of(name, model, args.episodes, args.repeats)
        figures.note("throughput", f"{name}_steps_per_s", rate, "agent steps/s")
        short, _ = rate_of(name, model, args.oracle_episodes, max(args.repeats, 5))
        py_rate, _ = python_rate(name, model, args.oracle_episodes, args.repeats)
        low, ratio = TARGETS[name]
        ok = rate >= low and (ratio is None or rate / oracle_rate >= ratio)
        want = f">= {low / 1e6:g}M/s" + (f", >= {ratio:g}x" if ratio else "")
        verdict = f"{want}: {'met' if ok else 'NOT MET'}"
        print(f"  {name:<21}{rate:>18,.0f}{rate / oracle_rate:>10.1f}   {verdict:<29}"
              f"{short:>24,.0f}{py_rate:>14,.0f}{short / py_rate:>8.0f}")
    print("  (x oracle: long-run kernel rate / the QiRL oracle's rate, as the targets state;"
          " ratio: the same\n   algorithm, draws and episodes in plain Python (QiRL's oracle "
          "for both QiRL forms, tests/test_agents.py's Q-learning for the others))")

    sampled_rows(args.scenario, args.formulation, args.episodes, args.repeats)
    map_rows(model, args.formulation, args.episodes, args.repeats)
    figures.save()

    print()
    print("compile time (s), reported apart from the throughput above")
    header = f"  {'learner':<22}{'this process':>22}"
    cold = warm = None
    if not args.no_cold:
        with tempfile.TemporaryDirectory(prefix="uavqirl-numba-") as cache:
            cold = compile_times_in_subprocess(cache, args.scenario, args.formulation)
            warm = compile_times_in_subprocess(cache, args.scenario, args.formulation)
        header += (f"{'cold: learn':>14}{'+ checkpointed':>16}{'= total':>9}"
                   f"{'warm: total':>13}")
    print(header)
    for name in LEARNERS:
        elapsed, hit = compile_here[name]
        line = f"  {name:<22}{elapsed:>12.2f} ({'cache hit' if hit else 'compiled '})"
        if cold is not None and warm is not None:
            line += (f"{cold[name][0]:>14.2f}{cold[name][1]:>16.2f}{sum(cold[name]):>9.2f}"
                     f"{sum(warm[name]):>13.2f}")
        print(line)
    if cold is not None:
        print("  (cold and warm: in a fresh subprocess, numba import excluded, the first learn(1)"
              " then the first\n   learn_checkpointed(1, 1) (the greedy rollout's first"
              " compilation counts in the first learner's);\n   learners compiled in turn, so"
              " shared helpers count once)")


def fading_variant(base: str, fading: str, rewards: str) -> Scenario:
    """``base`` with thermal noise, ``fading`` and ``fading_rewards`` = ``rewards``.

    The paper's layout keeps its users; free space has one LoS state, so only the gain is drawn.
    """
    data = Scenario.load(base).to_dict()
    data["name"] = f"{data['name']}-{fading}-{rewards}"
    for user in data["users"]:
        user.pop("noise_w", None)
        user["noise_psd_dbm_hz"] = -174.0
    data["channel"]["fading"] = fading
    if fading == "rician":
        data["channel"]["rician_k_db"] = 10.0
    data["channel"]["fading_rewards"] = rewards
    return Scenario.from_dict(data)


def sampled_rows(base: str, formulation: str, episodes: int, repeats: int) -> None:
    """Steps/s with sampled-fading rewards beside expected ones, and the cost per user per step.

    The same layout and radio (thermal noise, Rayleigh or Rician K = 10 dB fading), the rewards
    either the expected rates or drawn each step (`uavqirl.model.world.fading.sampled_sum_rate`);
    the
    cost per user per step is (1 / sampled rate - 1 / expected rate) / users.
    """
    print()
    print(f"sampled-fading rewards on {base} ({formulation}): long run steps/s, best of "
          f"{repeats}; target about <= 100 ns per user per step")
    print(f"  {'learner':<21}{'fading':<10}{'expected':>14}{'sampled':>14}{'ns/user/step':>14}")
    for fading in ("rayleigh", "rician"):
        expected = build_model(fading_variant(base, fading, "expected"), formulation)
        sampled = build_model(fading_variant(base, fading, "sampled"), formulation)
        users = len(sampled.scenario.users)
        for name in LEARNERS:
            get_algorithm(name)(sampled, None, np.random.default_rng(0)).learn(1)  # compile
            fast, _ = rate_of(name, expected, episodes, repeats)
            slow, _ = rate_of(name, sampled, episodes, repeats)
            cost_ns = (1.0 / slow - 1.0 / fast) / users * 1e9
            print(f"  {name:<21}{fading:<10}{fast:>14,.0f}{slow:>14,.0f}{cost_ns:>14.1f}")


MAP_PRESETS = ("city-manhattan-32", "city-mixed-50")


def map_rows(base: Any, formulation: str, episodes: int, repeats: int) -> None:
    """Steps/s on the city maps beside the base scenario's (the 10 x 10 figure by default).

    Target: on the 50 x 50 map at least half the base's rate for every learner.
    """
    print()
    print(f"city maps ({formulation}): long run steps/s, best of {repeats}; target on the "
          "50 x 50 map: >= 0.5 x the base scenario's")
    print(f"  {'learner':<21}{base.scenario.name:>18}" + "".join(f"{n:>20}" for n in MAP_PRESETS)
          + f"{'50x50 / base':>14}")
    models = [build_model(Scenario.load(n), formulation) for n in MAP_PRESETS]
    for name in LEARNERS:
        for m in models:
            get_algorithm(name)(m, None, np.random.default_rng(0)).learn(1)  # compile, warm
        ref, _ = rate_of(name, base, episodes, repeats)
        rates = [rate_of(name, m, episodes, repeats)[0] for m in models]
        ratio = rates[-1] / ref
        print(f"  {name:<21}{ref:>18,.0f}" + "".join(f"{r:>20,.0f}" for r in rates)
              + f"{ratio:>10.2f} {'met' if ratio >= 0.5 else 'NOT MET'}")


def _kernel_of(name: str) -> Any:
    from uavqirl.agents import qirl, qlearning

    kernels = {"qirl": qirl.qirl_kernel, "qirl-grover": qirl.qirl_grover_kernel,
               "qlearning-egreedy": qlearning.qlearning_egreedy_kernel,
               "qlearning-boltzmann": qlearning.qlearning_boltzmann_kernel}
    return kernels.get(name) if name in ALGORITHMS else None


if __name__ == "__main__":
    main()
