"""Damage a finished results directory at random, check the damage is found and repaired.

    .venv/bin/python benchmarks/corruption.py [--trials 60] [--seed 0] [--episodes 200]
        [--workers 2]

It first runs a small sweep (8 runs of ``--episodes`` episodes of paper-env1: QiRL and
Boltzmann Q-learning, 2 seeds, both formulations) into a reference directory. Then, per trial,
it copies the directory, picks a file at random (a shard with probability 0.8, else
``spec.json`` or ``state.json``) and damages it: one flipped bit at a uniform random position,
or a cut to a uniform random length shorter than the file. It checks:

- **reported**: a damaged shard makes ``uavqirl results DIR --json`` print one warning line
  naming the file (exit status 0, no traceback); a damaged ``spec.json`` or ``state.json``
  makes ``uavqirl sweep --resume`` exit with status 2 and one line naming the file;
- **restored**: after what the message says to do (``sweep --resume`` for a shard; deleting
  ``state.json``, or restoring ``spec.json`` from a copy, then ``sweep --resume``), every run's
  record (timings and generation aside, curves and trajectories included) equals the
  reference's, and a damaged shard sits in ``DIR/damaged/``.

A bit flipped inside ``spec.json`` or ``state.json`` may leave valid JSON of the same meaning
(a letter of the source's name, of the owner's host): those files carry no checksum, the sweep
rewrites both when it opens the directory, and such a trial counts as "accepted, harmless" when
the restored results still equal the reference's. Prints one line per trial and a table by
file and damage kind. Exit status 1 if any damage went unreported (harmful) or unrestored.
Runs in one process (the commands through ``uavqirl.cli.app.main``): the kernels compile once.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import random
import shutil
import tempfile
from collections import Counter
from pathlib import Path
from typing import Any

from uavqirl.cli.app import main as cli
from uavqirl.experiments.storage.shards import shard_files
from uavqirl.experiments.storage.store import finished_runs

SWEEP = """\
[sweep]
episodes = {episodes}
seeds = 2
formulations = ["paper", "arrive"]
scenarios = ["paper-env1"]

[[sweep.algorithm]]
name = "qirl"

[[sweep.algorithm]]
name = "qlearning-boltzmann"
"""
UNTIMED = frozenset({"wall_s", "kernel_s", "compile_s", "elapsed_s", "generation"})


def run(*argv: str) -> tuple[int, str, str]:
    """One ``uavqirl`` command in this process: exit status, stdout, stderr."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli(list(argv))
    return code, out.getvalue(), err.getvalue()


def untimed(value: Any) -> Any:
    """A record without its timings and generation."""
    if isinstance(value, dict):
        return {k: untimed(v) for k, v in value.items() if k not in UNTIMED}
    if isinstance(value, list):
        return [untimed(v) for v in value]
    return value


def damage(path: Path, kind: str, rng: random.Random) -> str:
    """Flip one bit of ``path`` or cut it short; returns where, in words."""
    data = bytearray(path.read_bytes())
    if kind == "flip":
        bit = rng.randrange(len(data) * 8)
        data[bit // 8] ^= 1 << (bit % 8)
        path.write_bytes(bytes(data))
        return f"bit {bit} of {len(data) * 8}"
    size = rng.randrange(len(data))
    path.write_bytes(bytes(data[:size]))
    return f"cut to {size} of {len(data)} bytes"


def main() -> int:
    """Run the trials; print them and the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=60)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    rng = random.Random(args.seed)
    root = Path(tempfile.mkdtemp(prefix="uavqirl-corruption-"))
    try:
        sweep = root / "sweep.toml"
        sweep.write_text(SWEEP.format(episodes=args.episodes), encoding="utf-8")
        reference = root / "reference"

        def resume(out: Path) -> tuple[int, str, str]:
            return run("sweep", str(sweep), "--out", str(out), "--resume", "--workers",
                       str(args.workers), "--no-progress")

        code, _, err = run("sweep", str(sweep), "--out", str(reference), "--workers",
                           str(args.workers), "--no-progress")
        assert code == 0, err
        want = untimed(finished_runs(reference))
        print(f"reference: {len(want)} runs in {len(shard_files(reference))} shards")
        table: Counter[tuple[str, str, str]] = Counter()
        failures = 0
        for t in range(args.trials):
            out = root / f"trial-{t}"
            shutil.copytree(reference, out)
            shards = shard_files(out)
            target = (rng.choice(shards) if rng.random() < 0.8 else
                      out / rng.choice(["spec.json", "state.json"]))
            what = "shard" if target.parent.name == "runs" else target.name
            kind = rng.choice(["flip", "cut"])
            original = target.read_bytes()
            where = damage(target, kind, rng)
            if what == "shard":
                code, _, err = run("results", str(out), "--json")
                lines = err.strip().splitlines()
                reported = (code == 0 and len(lines) == 1 and str(target) in lines[0]
                            and "Traceback" not in err)
                code, _, err = resume(out)
                restored = code == 0 and (out / "damaged" / target.name).is_file()
            else:
                code, _, err = resume(out)
                lines = err.strip().splitlines()
                reported = (code == 2 and len(lines) == 1 and str(target) in lines[0]
                            and "Traceback" not in err)
                if reported:  # do what the message says
                    if what == "state.json":
                        target.unlink()
                    else:
                        target.write_bytes(original)
                    code, _, err = resume(out)
                restored = code == 0
            restored = restored and untimed(finished_runs(out)) == want
            outcome = ("reported" if reported else
                       "accepted, harmless" if restored and what != "shard" else "UNREPORTED")
            ok = (reported or outcome == "accepted, harmless") and restored
            failures += not ok
            table[(what, kind, outcome + (", restored" if restored else ", NOT RESTORED"))] += 1
            print(f"trial {t:3d}: {what:10s} {kind:4s} {where:28s} {outcome}, "
                  f"{'restored' if restored else 'NOT RESTORED'}")
            shutil.rmtree(out)
        print(f"\n{'file':10s} {'damage':6s} {'outcome':34s} trials")
        for (what, kind, outcome), n in sorted(table.items()):
            print(f"{what:10s} {kind:6s} {outcome:34s} {n}")
        print(f"{args.trials} trials, {failures} failures")
        return 1 if failures else 0
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    raise SystemExit(main())
