"""The world-tuned sets: `uavqirl tune` for the city maps and for the realistic radios; PPO
tuned under `arrive` (the deep suite's open question).

Never on the presets (they are the test set, held back): the city set is tuned on maps the
generator draws with other seeds (`uavqirl map generate`), the realistic set on random layouts
under the realistic presets' radios. Both with the same budget for every learner (QiRL, the
epsilon-greedy and the Boltzmann Q-learners; QiRL-Grover shares QiRL's set), at the episode
budget the suite runs (city: 20000 episodes, checkpoints every 100; realistic: 2000, every
10), then held back on the suite's presets and on seeds the search never used. The deep study
tunes PPO alone under `arrive` on random layouts of the paper's radio, at the deep suite's 300
episodes, held back on paper-env1 and paper-env2 (its question: does PPO, which at its defaults
loiters and fails every `arrive` mission there, arrive when tuned?); deep-city the same on the
city tuning's first generated street grid, held back on city-manhattan-32.

Usage (each step resumes from its Optuna store; nice it, it keeps two cores busy)::

    .venv/bin/python benchmarks/tuning_studies.py worlds          # write the scenario files
    nice -n 10 .venv/bin/python benchmarks/tuning_studies.py city
    nice -n 10 .venv/bin/python benchmarks/tuning_studies.py realistic
    nice -n 10 .venv/bin/python benchmarks/tuning_studies.py deep          # not shipped
    nice -n 10 .venv/bin/python benchmarks/tuning_studies.py deep-city     # not shipped
    .venv/bin/python benchmarks/tuning_studies.py ship             # copy the sets into the package

The scenario files go to ``benchmarks/tuning_worlds/{city,realistic,deep}/`` (deep-city reads
the city ones), each study's store to ``benchmarks/tuning_studies/STUDY.db``, its set to
``STUDY.toml`` and its report to ``STUDY/`` beside it.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

from uavqirl.experiments.sweeps.sweepfile import random_layouts
from uavqirl.model.scenarios.map_keys import map_table
from uavqirl.model.scenarios.scenario import Scenario
from uavqirl.model.world.citygen import generate_map

HERE = Path(__file__).resolve().parent
WORLDS = HERE / "tuning_worlds"
OUT = HERE / "tuning_studies"
SETS = HERE.parent / "src" / "uavqirl" / "agents" / "sets"
LEARNERS = ("qirl", "qlearning-egreedy", "qlearning-boltzmann")

CITY_MAPS = (("city-manhattan-32", "manhattan", 32, (101, 102)),
             ("city-mixed-50", "mixed", 50, (201, 202)))
"""(preset, generator kind, cells, map seeds): the preset's radio, flight and building height
on maps the generator draws with these seeds (the presets use seeds 1 and 2)."""
CITY_USERS_SEED = 31
REALISTIC_BASES = ("paper-env1-thermal", "urban-env1", "urban-env1-rayleigh", "uma-av-env1")
REALISTIC_LAYOUTS = 2
REALISTIC_SEED = 41
DEEP_BASES = ("paper-env1", "paper-env2")
DEEP_SEED = 51

STUDIES: dict[str, dict[str, Any]] = {
    "city": {"episodes": 20000, "checkpoint_every": 100, "trials": 60, "seeds": 4, "groups": 10,
             "holdout": ("city-manhattan-32", "city-mixed-50")},
    "realistic": {"episodes": 2000, "checkpoint_every": 10, "trials": 60, "seeds": 4,
                  "groups": 10,
                  "holdout": ("paper-env1-thermal", "paper-env2-thermal", "urban-env1",
                              "urban-env1-rayleigh", "uma-av-env1")},
    "deep": {"episodes": 300, "checkpoint_every": 10, "trials": 24, "seeds": 4, "groups": 5,
             "holdout": DEEP_BASES, "learners": ("ppo",), "formulations": ("arrive",)},
    "deep-city": {"episodes": 300, "checkpoint_every": 10, "trials": 20, "seeds": 4,
                  "groups": 5, "holdout": ("city-manhattan-32",), "learners": ("ppo",),
                  "formulations": ("arrive",), "worlds": "city",
                  "match": "city-manhattan-32-map101"},
}
"""The budgets: the same for every learner (``--trials`` x scenarios x formulations x seeds x
episodes), the suite's episodes and checkpoint interval; held back on the suite's presets
(the realistic suite's sampled-fading presets have the expected ones' fields and optima)."""


SHIPPED = ("city", "realistic")
"""The studies whose sets ship in the package (``--hyperparameters city``); the deep study's
set is a finding (docs/deep.md), kept beside its store."""


def city_worlds() -> list[Scenario]:
    """Ten users on each generated map, the preset's everything else."""
    out = []
    for preset, kind, cells, seeds in CITY_MAPS:
        base = Scenario.load(preset).to_dict()
        height = base["map"].get("building_height_m")
        for seed in seeds:
            data = dict(base)
            data["name"] = f"{preset}-map{seed}"
            data["map"] = {**map_table(generate_map(kind, (cells, cells), seed)),
                           "building_height_m": height}
            sc = Scenario.from_dict(data, source=f"generated map {kind} seed {seed}")
            out.extend(random_layouts(sc, 1, len(sc.users), CITY_USERS_SEED))
    return out


def layout_worlds(bases: tuple[str, ...], layouts: int, seed: int) -> list[Scenario]:
    """``layouts`` random layouts (the preset's number of users) under each base's radio."""
    out = []
    for base in bases:
        sc = Scenario.load(base)
        out.extend(random_layouts(sc, layouts, len(sc.users), seed))
    return out


def write_worlds() -> None:
    for name, worlds in (
            ("city", city_worlds()),
            ("realistic", layout_worlds(REALISTIC_BASES, REALISTIC_LAYOUTS, REALISTIC_SEED)),
            ("deep", layout_worlds(DEEP_BASES, 1, DEEP_SEED))):
        folder = WORLDS / name
        folder.mkdir(parents=True, exist_ok=True)
        for sc in worlds:
            path = folder / f"{sc.name}.toml"
            path.write_text(sc.to_toml(), encoding="utf-8")
            print(path.relative_to(HERE.parent))


def run_study(name: str, workers: int, extra: list[str]) -> int:
    spec = STUDIES[name]
    files = sorted(str(p) for p in (WORLDS / spec.get("worlds", name)).glob(
        f"{spec.get('match', '')}*.toml"))
    if not files:
        raise SystemExit(f"no scenario files in {WORLDS / name}: run 'worlds' first")
    OUT.mkdir(parents=True, exist_ok=True)
    command = [sys.executable, "-m", "uavqirl", "tune", *files,
               *(a for learner in spec.get("learners", LEARNERS) for a in ("--algorithm", learner)),
               *(a for f in spec.get("formulations", ()) for a in ("--formulation", f)),
               "--trials", str(spec["trials"]), "--episodes", str(spec["episodes"]),
               "--seeds", str(spec["seeds"]), "--checkpoint-every", str(spec["checkpoint_every"]),
               "--groups", str(spec["groups"]),
               "--out", str(OUT / f"{name}.toml"), "--name", name, "--study", name,
               "--report", str(OUT / name), "--workers", str(workers), "--resume",
               *(a for h in spec["holdout"] for a in ("--holdout", h)), *extra]
    print(" ".join(command), flush=True)
    return subprocess.call(command)


def repo_relative(text: str) -> str:
    """Paths in a study's files relative to the repository (a study runs from any checkout)."""
    text = re.sub(r"sqlite:///+\S*?/benchmarks/", "sqlite:///benchmarks/", text)
    return re.sub(r"(?<![\w/:])/\S*?/benchmarks/", "benchmarks/", text)


def ship() -> None:
    """The finished studies' files with paths made relative; the shipped sets into the package."""
    SETS.mkdir(parents=True, exist_ok=True)
    for name in STUDIES:
        src = OUT / f"{name}.toml"
        if not src.exists():
            continue
        text = repo_relative(src.read_text(encoding="utf-8"))
        src.write_text(text, encoding="utf-8")
        if name in SHIPPED:
            (SETS / f"{name}.toml").write_text(text, encoding="utf-8")
            print(f"{src} -> {SETS / f'{name}.toml'}")
        report = OUT / name / "report.md"
        if report.exists():
            report.write_text(repo_relative(report.read_text(encoding="utf-8")),
                              encoding="utf-8")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("step", choices=("worlds", *STUDIES, "ship"))
    parser.add_argument("--workers", type=int, default=2)
    args, extra = parser.parse_known_args(argv)
    if args.step == "worlds":
        write_worlds()
    elif args.step == "ship":
        ship()
    else:
        return run_study(args.step, args.workers, extra)
    return 0


if __name__ == "__main__":
    sys.exit(main())
