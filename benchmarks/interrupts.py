"""Interrupt a sweep at random moments of its whole life, resume it, compare: prints outcomes.

    .venv/bin/python benchmarks/interrupts.py [--trials 30] [--seed 0] [--backend local]
        [--episodes 3000] [--workers 2]

The tests kill sweeps after some runs finished and before all did; this script draws its
moments uniformly over the whole life of the command, start-up (Python importing the package)
and exit (the summary written) included. It first runs a small sweep (24 runs of
``--episodes`` episodes of paper-env1: QiRL and Boltzmann Q-learning, 2 settings each, 3 seeds,
both formulations) uninterrupted and times it. Then, per trial, it starts the sweep in a process
group of its own, sends the group SIGKILL or SIGINT (Ctrl-C) at a uniform random moment in
[0, 1.1 x that time], and starts it again with ``--resume`` (another random interruption) until
a start finishes by itself. It checks:

- a Ctrl-C gives exit status 130 and the one line ``uavqirl: interrupted`` (or 0: the sweep
  was done), never a traceback; before Python has started, death by SIGINT is allowed, and a
  traceback from Python's own start-up (before the package's first line runs) is counted
  apart;
- no process of the group outlives it (no orphaned worker);
- ``uavqirl results DIR --json`` of the finished directory equals the uninterrupted sweep's.

Prints each trial's interruptions (moment, signal, exit status) and a summary: trials,
interruptions by signal, failures (0 expected). Exit status 1 if any check failed.
"""

from __future__ import annotations

import argparse
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SWEEP = """\
[sweep]
episodes = {episodes}
seeds = 3
formulations = ["paper", "arrive"]
scenarios = ["paper-env1"]

[[sweep.algorithm]]
name = "qirl"
grid = {{k = [0.01, 0.1]}}

[[sweep.algorithm]]
name = "qlearning-boltzmann"
grid = {{alpha = [0.1, 0.5]}}
"""
_SCRIPT = Path(sys.executable).with_name("uavqirl")
UAVQIRL = [str(_SCRIPT)] if _SCRIPT.is_file() else [sys.executable, "-m", "uavqirl"]


def group_gone(pgid: int, timeout_s: float = 10.0) -> bool:
    """Whether every process of group ``pgid`` is gone within ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.02)
    return False


def _in_python_start_up(err: str) -> bool:
    """Whether a traceback is Python's own, from before any of the package's code ran: in the
    interpreter's start-up (``site``), or in the console script's import of its small entry
    module (milliseconds that nothing can guard)."""
    return "init_import_site" in err or "from uavqirl_console import main" in err


def results_json(out: Path) -> str:
    done = subprocess.run([*UAVQIRL, "results", str(out), "--json"], capture_output=True,
                          text=True, check=False)
    return done.stdout if done.returncode == 0 else f"exit {done.returncode}: {done.stderr}"


def trial(command: list[str], out: Path, horizon_s: float, rng: random.Random,
          counts: dict[str, int]) -> tuple[list[str], list[str]]:
    """Interrupt and resume until a start finishes; (interruptions, failures)."""
    events: list[str] = []
    failures: list[str] = []
    resume = False
    while True:
        proc = subprocess.Popen([*command, *(["--resume"] if resume else [])],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                start_new_session=True)
        resume = True
        moment = rng.uniform(0.0, horizon_s)
        sig = rng.choice([signal.SIGKILL, signal.SIGINT])
        try:
            _, err = proc.communicate(timeout=moment)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, sig)
            _, err = proc.communicate()
        else:  # it finished by itself
            if proc.returncode != 0:
                failures.append(f"exit {proc.returncode}: {err.strip()[-300:]}")
            return events, failures
        rc = proc.returncode
        counts[sig.name] += 1
        events.append(f"{moment:.2f}s {sig.name} -> {rc}")
        if not group_gone(proc.pid):
            failures.append(f"{sig.name} at {moment:.2f}s: processes outlived the sweep")
        if sig == signal.SIGINT:
            last = err.rstrip("\n").splitlines()[-1] if err.strip() else ""
            if "Traceback" in err and _in_python_start_up(err):
                counts["python start-up"] += 1
            elif "Traceback" in err:
                failures.append(f"SIGINT at {moment:.2f}s: a traceback: {err.strip()[-300:]}")
            elif rc == 130 and last != "uavqirl: interrupted":
                failures.append(f"SIGINT at {moment:.2f}s: last line {last!r}")
            elif rc not in (0, 130, -signal.SIGINT):
                failures.append(f"SIGINT at {moment:.2f}s: exit {rc}: {err.strip()[-300:]}")
            if rc == 0:
                return events, failures


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=30)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--backend", choices=["local", "ray"], default="local")
    parser.add_argument("--episodes", type=int, default=3000)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()

    root = Path(tempfile.mkdtemp(prefix="uavqirl-interrupts-"))
    try:
        file = root / "sweep.toml"
        file.write_text(SWEEP.format(episodes=args.episodes), encoding="utf-8")

        def command(out: Path) -> list[str]:
            return [*UAVQIRL, "sweep", str(file), "--out", str(out), "--backend",
                    args.backend, "--workers", str(args.workers)]

        start = time.monotonic()
        subprocess.run(command(root / "reference"), capture_output=True, check=True)
        life_s = time.monotonic() - start
        reference = results_json(root / "reference")
        print(f"reference sweep: 24 runs x {args.episodes} episodes, {args.backend} backend, "
              f"{args.workers} workers: {life_s:.2f} s from start to exit", flush=True)

        rng = random.Random(args.seed)
        counts = {"SIGKILL": 0, "SIGINT": 0, "python start-up": 0}
        failed = 0
        for t in range(args.trials):
            out = root / f"trial-{t}"
            events, failures = trial(command(out), out, 1.1 * life_s, rng, counts)
            if results_json(out) != reference:
                failures.append("results differ from the uninterrupted sweep's")
            failed += bool(failures)
            print(f"trial {t}: {'ok' if not failures else 'FAILED'}; "
                  f"{', '.join(events) or 'not interrupted'}", flush=True)
            for line in failures:
                print(f"    {line}", flush=True)
            shutil.rmtree(out, ignore_errors=True)
        print(f"{args.trials} trials, {counts['SIGKILL']} SIGKILLs and {counts['SIGINT']} "
              f"Ctrl-Cs at random moments: {failed} failed; "
              f"{counts['python start-up']} Ctrl-Cs fell in Python's own start-up (a traceback "
              "from before the package's first line: not counted as failures)")
        return 1 if failed else 0
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
