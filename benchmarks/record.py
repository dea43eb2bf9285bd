"""Run the benchmarks whose figures the README and docs quote, into one record.

    .venv/bin/python benchmarks/record.py [--out benchmarks/record.json] [--readme]

(``make bench``.) Runs, one after another on an otherwise idle machine: `throughput.py` (the
learners' agent steps per second on one core, and the plain-Python oracle's), `team.py` (the
team learners' joint steps per second), `planner.py` (the exact planners), `reproduce.py`
(``uavqirl reproduce`` as a user runs it, quick and default, warm cache) and `tuner.py`
(``uavqirl tune``'s Optuna overhead per trial), `deep_env.py` (the JAX environment against the
Gymnasium one) and `deep_learners.py` (PPO and DQN, 20 seeds vmapped). Each notes its figures
(`figures.note`); the record (``benchmarks/record.json``) holds them with the machine, the date
and the commit they were measured on. ``--readme`` then rewrites the README's speed table from
the record (`README_TABLE`; `tests/test_bench_record.py` fails when a figure in it is not the
record's). ``--add SCRIPT`` runs one benchmark alone and merges its figures into the record,
noting its own date and commit (the table says so). The hours-long tuning run is not part of
it: its record is ``tuning_record.json``.
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import subprocess
import sys
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

from figures import RECORD_ENV, write_json  # noqa: E402  (benchmarks/figures.py)
from machine import cpu_name  # noqa: E402  (benchmarks/machine.py)

RUNS: tuple[tuple[str, ...], ...] = (
    ("throughput.py", "--no-cold"),
    ("team.py",),
    ("planner.py",),
    ("reproduce.py", "--skip-cold"),
    ("tuner.py",),
    ("deep_env.py",),
    ("deep_learners.py",),
)
"""The benchmarks the record runs, with their arguments (the last two need the ``deep``
extra)."""

README_TABLE: tuple[tuple[str, str, str, str], ...] = (
    ("QiRL (`qirl`), agent steps/s, one core", "throughput", "qirl_steps_per_s", "M"),
    ("QiRL, Grover form (`qirl-grover`)", "throughput", "qirl-grover_steps_per_s", "M"),
    ("Q-learning, ε-greedy", "throughput", "qlearning-egreedy_steps_per_s", "M"),
    ("Q-learning, Boltzmann", "throughput", "qlearning-boltzmann_steps_per_s", "M"),
    ("plain-Python Algorithm 1 (the tests' oracle)", "throughput", "oracle_steps_per_s", "M"),
    ("two-UAV team, ε-greedy, joint steps/s (`arrive`)", "team",
     "qlearning-egreedy_arrive_two_uavs_steps_per_s", "M"),
    ("exact planner, 100 x 100 cells, 900 steps (`return`, `paper`)", "planner",
     "grid100_return_paper_plan_s", "s"),
    ("exact two-UAV team planner, paper-env1 geometry", "planner", "team_paper_env1_plan_s", "s"),
    ("`uavqirl reproduce --quick` (48 runs), warm cache", "reproduce", "quick_wall_s", "s"),
    ("`make demo`: `uavqirl reproduce` (320 runs), warm cache", "reproduce", "default_wall_s",
     "s"),
    ("`uavqirl tune`: Optuna's own time per trial over the trial's training (paper-env1, "
     "2 formulations x 20 seeds x 2000 episodes)", "tuner", "optuna_share_of_training", "%"),
    ("the same, 5 seeds (the tune's default trial)", "tuner",
     "optuna_share_of_training_5_seeds", "%"),
    ("JAX env (`uavqirl.deep`, `onehot`), 1024 vmapped, env steps/s, one core", "deep_env",
     "jax_onehot_vmap1024_steps_per_s", "M"),
    ("the same over one Gymnasium env (`UAVUplinkEnv`)", "deep_env",
     "jax_onehot_over_gymnasium", "x"),
    ("PPO (`ppo`), 20 seeds vmapped, env steps/s, one core", "deep_learners",
     "ppo_20_seeds_steps_per_s", "k"),
    ("the same over Stable-Baselines3's PPO (`benchmarks/sb3_record.json`)", "deep_learners",
     "ppo_over_sb3", "x"),
    ("DQN (`dqn`), 20 seeds vmapped, env steps/s, one core", "deep_learners",
     "dqn_20_seeds_steps_per_s", "k"),
)
"""The README's speed table: (what, benchmark, key, how it is written)."""

TABLE_START = "<!-- speed table: benchmarks/record.py --readme writes it -->"
TABLE_END = "<!-- end of speed table -->"


def formatted(value: float, style: str) -> str:
    """A figure as the README writes it: ``M`` millions of steps per second (2 significant
    digits, at least one decimal below 10), ``s`` seconds (3 significant digits)."""
    if style == "M":
        millions = value / 1e6
        return f"{millions:.2g} M" if millions < 10 else f"{millions:.0f} M"
    if style == "s":
        return f"{value:.3g} s"
    if style == "%":
        return f"{100 * value:.2g} %"
    if style == "k":
        return f"{value / 1e3:.2g} k" if value < 1e4 else f"{value / 1e3:.0f} k"
    if style == "x":
        return f"{value:.2g} x" if value < 10 else f"{value:.0f} x"
    raise ValueError(f"no style {style!r}")


def table_lines(record: dict[str, Any]) -> list[str]:
    """The README's speed table, from ``record``."""
    machine = record["machine"]
    lines = [TABLE_START, "", "| figure | value | record key |", "| --- | --- | --- |"]
    for what, bench, key, style in README_TABLE:
        value = record["figures"][bench][key]["value"]
        lines.append(f"| {what} | {formatted(value, style)} | `{bench}.{key}` |")
    lines += ["", f"Measured by `make bench` on {machine['cpu']} ({machine['cores']} cores), "
              f"{record['date']}, commit {record['commit'][:10]}."]
    for script, when in sorted(record.get("added", {}).items()):
        lines[-1] += (f" `{script}` measured alone (`record.py --add {script}`): "
                      f"{when['date']}, commit {when['commit'][:10]}.")
    lines += ["", TABLE_END]
    return lines


def rewrite_readme(record: dict[str, Any], readme: Path) -> None:
    """Replace the README's speed table (between `TABLE_START` and `TABLE_END`)."""
    text = readme.read_text(encoding="utf-8")
    start, end = text.index(TABLE_START), text.index(TABLE_END) + len(TABLE_END)
    readme.write_text(text[:start] + "\n".join(table_lines(record)) + text[end:],
                      encoding="utf-8")


def _commit() -> str:
    done = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True,
                          text=True, check=False)
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                           capture_output=True, text=True, check=False).stdout.strip()
    return done.stdout.strip() + ("+changes" if dirty else "")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=HERE / "record.json")
    parser.add_argument("--readme", action="store_true",
                        help="rewrite README.md's speed table from the record")
    parser.add_argument("--add", metavar="SCRIPT",
                        help="run only this benchmark, merge its figures into the existing "
                             "record (noting when) and rewrite the README's table")
    args = parser.parse_args()
    if args.add:
        env = dict(os.environ, **{RECORD_ENV: str(args.out)})
        subprocess.run([sys.executable, str(HERE / args.add)], env=env, check=True)
        import json

        record = json.loads(args.out.read_text(encoding="utf-8"))
        record.setdefault("added", {})[args.add] = {"date": datetime.date.today().isoformat(),
                                                    "commit": _commit()}
        write_json(args.out, record)
        missing = [f"{bench}.{key}" for _, bench, key, _ in README_TABLE
                   if key not in record["figures"].get(bench, {})]
        if missing:  # another benchmark's rows: the table waits for them
            print(f"merged {args.add} into {args.out}; README.md's speed table not rewritten: "
                  f"the record lacks {', '.join(missing)} (record.py --add their benchmark)")
            return
        rewrite_readme(record, ROOT / "README.md")
        print(f"merged {args.add} into {args.out}; rewrote README.md's speed table")
        return
    load_before = os.getloadavg()[0]
    partial = args.out.with_name(f".{args.out.name}.partial")
    partial.unlink(missing_ok=True)
    env = dict(os.environ, **{RECORD_ENV: str(partial)})
    for script, *options in RUNS:
        print(f"== {script} {' '.join(options)}", flush=True)
        subprocess.run([sys.executable, str(HERE / script), *options], env=env, check=True)
    import json

    record = json.loads(partial.read_text(encoding="utf-8"))
    record.update({
        "machine": {"cpu": cpu_name(), "cores": os.cpu_count(), "system": platform.platform(),
                    "python": platform.python_version(),
                    "load_before": load_before},
        "date": datetime.date.today().isoformat(),
        "commit": _commit(),
    })
    write_json(args.out, record)
    partial.unlink()
    print(f"wrote {args.out}")
    if args.readme:
        rewrite_readme(record, ROOT / "README.md")
        print("rewrote README.md's speed table")


if __name__ == "__main__":
    main()
