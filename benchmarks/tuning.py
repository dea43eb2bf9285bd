"""Tuning harness for the learners' default hyperparameters, on random layouts only.

Candidates (a small grid per algorithm, or settings given with ``--candidate``) are trained on
many random ground-user layouts (`uavqirl.experiments.sweep.random_layouts`), under both
formulations, for ``--episodes`` episodes (default 2000, the default budget) and ``--seeds``
seeds each, and scored by the quality targets (docs/learners.md, "How the defaults were chosen"):

* ``paper``: quality (a) = greedy return / the exact optimum return; per layout the median over
  the seeds; target (a) >= 0.85 for QiRL (both forms), >= 0.90 for Q-learning (set
  for epsilon-greedy; Boltzmann is held to the same bar here);
* ``arrive``: quality (b) = greedy ESUTR / the ESUTR optimum (0 where the greedy rollout does not
  arrive or rebounds); per layout: the greedy rollout arrives in at least 90 % of the seeds, and
  the median (b) is at least the best shortest path's (b) on the same layout.

Aggregates per candidate: the share of layouts meeting each target, the share meeting all of
them (the ranking key, then the median qualities), and the medians over layouts of the
per-layout medians. The presets are never used here: they, and the held-back layouts
(``--layouts heldout``: other seeds of `random_layouts`), are for validation only.

Layout sets (base: paper-env1, whose users are replaced; "short" also moves the destination to
(190, 190) m and shortens the flight to 600 s, 300 steps):

    train    30 x 5 users (seed 11), 10 x 3 users (seed 12), 10 x 8 users (seed 13),
             10 x 5 users on the "short" base (seed 14)
    heldout  20 x 5 users (seed 99), 5 x 3 users (seed 98), 5 x 8 users (seed 97),
             5 x 5 users on the "short" base (seed 96)

Usage (nice it: it keeps two cores busy)::

    nice -n 5 .venv/bin/python benchmarks/tuning.py --algorithm qirl --grid
    nice -n 5 .venv/bin/python benchmarks/tuning.py --algorithm qlearning-egreedy \\
        --candidate epsilon_final=0.001 --candidate epsilon_final=0.005,schedule=linear
    nice -n 5 .venv/bin/python benchmarks/tuning.py --algorithm qirl --defaults --layouts heldout
    .venv/bin/python benchmarks/tuning.py --summarise /tmp/uavqirl-tuning/results.jsonl

A candidate is a change to ``BASELINE`` (the defaults before this tuning), so that results do
not depend on what the specs' defaults are when they run; ``--defaults`` evaluates the current
defaults. ``--every N [--offset I]`` takes every N-th layout (a spread subsample) and
``--part I/N`` the I-th slice of the candidates, to keep each job short.

Every finished (candidate, layout) is appended as one JSON line to ``--results`` (default
``/tmp/uavqirl-tuning/results.jsonl``) and progress goes to ``--log``
(``/tmp/uavqirl-tuning/tuning.log``); ``--summarise`` re-prints the tables from a results file.
"""

from __future__ import annotations

import argparse
import itertools
import json
import multiprocessing as mp
import statistics
import sys
import time
from collections import defaultdict
from collections.abc import Iterable, Sequence
from functools import cache, lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from references import references  # benchmarks/references.py
from uavqirl.agents import get_algorithm
from uavqirl.agents.training import warm_up
from uavqirl.experiments.sweep import random_layouts
from uavqirl.model.mdp import build_model, greedy_rollout
from uavqirl.model.scenario import Scenario

FORMULATIONS = ("paper", "arrive")
PAPER_TARGET = {"qirl": 0.85, "qirl-grover": 0.85, "qlearning-egreedy": 0.90,
                "qlearning-boltzmann": 0.90}
ARRIVE_SHARE = 0.9  # the greedy rollout arrives in at least 9 of 10 seeds

# (base, count, users, seed) per layout set
LAYOUT_SETS: dict[str, tuple[tuple[str, int, int, int], ...]] = {
    "train": (("paper-env1", 30, 5, 11), ("paper-env1", 10, 3, 12), ("paper-env1", 10, 8, 13),
              ("short", 10, 5, 14)),
    "heldout": (("paper-env1", 20, 5, 99), ("paper-env1", 5, 3, 98), ("paper-env1", 5, 8, 97),
                ("short", 5, 5, 96)),
}

# Every candidate is a change to these settings (the defaults before this tuning), so that a
# result does not depend on what the specs' defaults are when it runs. ``--defaults`` evaluates
# the specs' current defaults, labelled by how they differ from this baseline.
_Q_BASE = {"alpha": 0.1, "alpha_schedule": "constant", "omega": 0.8, "gamma": 1.0,
           "schedule": "exponential", "anneal_episodes": 2000}
BASELINE: dict[str, dict[str, Any]] = {
    "qirl": {"alpha": 0.1, "alpha_schedule": "constant", "omega": 0.8, "gamma": 1.0, "k": 0.01},
    "qlearning-egreedy": {**_Q_BASE, "epsilon_initial": 1.0, "epsilon_final": 0.01},
    "qlearning-boltzmann": {**_Q_BASE, "tau_initial": 1.0, "tau_final": 0.01},
}
BASELINE["qirl-grover"] = BASELINE["qirl"]

# The grids searched (each combination is one candidate; the rest as in BASELINE).
GRIDS: dict[str, dict[str, Sequence[Any]]] = {
    "qirl": {"k": (0.001, 0.003, 0.01, 0.03), "alpha": (0.05, 0.1, 0.3),
             "alpha_schedule": ("constant", "robbins-monro")},
    "qlearning-egreedy": {"epsilon_final": (0.001, 0.005, 0.01),
                          "schedule": ("exponential", "linear"), "alpha": (0.1, 0.3)},
    "qlearning-boltzmann": {"tau_initial": (0.1, 0.3, 1.0, 3.0), "tau_final": (0.001, 0.01),
                            "schedule": ("exponential", "linear")},
}
GRIDS["qirl-grover"] = GRIDS["qirl"]


# ---------------------------------------------------------------------------------------------
# Layouts and references
# ---------------------------------------------------------------------------------------------
@cache
def base_scenario(name: str) -> Scenario:
    """A base for `random_layouts`: a preset, or "short" (see the module docstring)."""
    if name != "short":
        return Scenario.load(name)
    data = Scenario.load("paper-env1").to_dict()
    data["name"] = "short"
    data["uav"]["destination_m"] = [190.0, 190.0]
    data["uav"]["max_flight_s"] = 600.0
    return Scenario.from_dict(data, source="short base")


@cache
def layout_set(name: str) -> tuple[Scenario, ...]:
    """The layouts of a set, in order."""
    out: list[Scenario] = []
    for base, count, users, seed in LAYOUT_SETS[name]:
        out.extend(random_layouts(base_scenario(base), count, users, seed))
    return tuple(out)


# ---------------------------------------------------------------------------------------------
# One (candidate, layout): every seed under both formulations
# ---------------------------------------------------------------------------------------------
def run_one(scenario: Scenario, algorithm: str, params: dict[str, Any], formulation: str,
            seed: int, episodes: int) -> dict[str, Any]:
    """One training run, exactly as `uavqirl.train` does it, measured at its end.

    Returns (a), (b) (see the module docstring), whether the greedy rollout arrived and its
    rebounds.
    """
    cls = get_algorithm(algorithm)
    model = _model(scenario, formulation)
    agent = cls(model, cls.resolve_hyperparameters(params),
                np.random.default_rng(np.random.SeedSequence(seed)))
    agent.learn(episodes)
    ev = greedy_rollout(model, agent.greedy_table())
    ref = references(scenario)
    a = max(0.0, ev.total_return / ref[f"return_{formulation}"])
    b = 0.0 if ev.esutr is None else ev.esutr / ref["esutr"]
    return {"a": a, "b": b, "arrived": bool(ev.reached_destination), "rebounds": ev.rebounds}


@lru_cache(maxsize=8)
def _model(scenario: Scenario, formulation: str) -> Any:
    return build_model(scenario, formulation)


def task(job: tuple[str, int, str, str, tuple[tuple[str, Any], ...], tuple[int, ...], int]
         ) -> dict[str, Any]:
    """A worker's unit: one candidate on one layout, all seeds, both formulations."""
    set_name, index, label, algorithm, params_t, seeds, episodes = job
    scenario = layout_set(set_name)[index]
    params = dict(params_t)
    start = time.perf_counter()
    out: dict[str, Any] = {"set": set_name, "layout": index, "scenario": scenario.name,
                           "label": label, "algorithm": algorithm, "params": params,
                           "episodes": episodes, "seeds": list(seeds),
                           "shortest_b": references(scenario)["shortest_b"]}
    for f in FORMULATIONS:
        out[f] = [run_one(scenario, algorithm, params, f, s, episodes) for s in seeds]
    out["wall_s"] = time.perf_counter() - start
    return out


def _init_worker() -> None:
    warm_up()


# ---------------------------------------------------------------------------------------------
# Scoring
# ---------------------------------------------------------------------------------------------
def layout_score(row: dict[str, Any]) -> dict[str, Any]:
    """Per-layout figures and target flags of one (candidate, layout) row."""
    target = PAPER_TARGET[row["algorithm"]]
    a_med = statistics.median(r["a"] for r in row["paper"])
    b_med = statistics.median(r["b"] for r in row["arrive"])
    arrivals = sum(r["arrived"] for r in row["arrive"])
    n = len(row["arrive"])
    paper_ok = a_med >= target
    arrive_ok = arrivals >= ARRIVE_SHARE * n - 1e-9
    b_ok = b_med >= row["shortest_b"] - 1e-12
    return {"a": a_med, "b": b_med, "b_minus_shortest": b_med - row["shortest_b"],
            "arrivals": arrivals, "seeds": n, "paper_ok": paper_ok, "arrive_ok": arrive_ok,
            "b_ok": b_ok, "all_ok": paper_ok and arrive_ok and b_ok}


def summarise(rows: Iterable[dict[str, Any]]) -> list[dict[str, Any]]:
    """One summary per (algorithm, candidate, layout set, episodes), best first."""
    groups: dict[tuple[str, str, str, int], list[dict[str, Any]]] = defaultdict(list)
    seen: set[tuple[Any, ...]] = set()
    for row in rows:  # labelled afresh: a row's params may be partial (on top of BASELINE)
        label = label_of(row["algorithm"], {**BASELINE[row["algorithm"]], **row["params"]})
        key = (row["algorithm"], label, row["set"], row["episodes"])
        if (*key, row["layout"], tuple(row["seeds"])) in seen:
            continue  # the same setting run twice (e.g. a grid point equal to the defaults)
        seen.add((*key, row["layout"], tuple(row["seeds"])))
        groups[key].append(row)
    out = []
    for (algo, label, set_name, episodes), group in groups.items():
        scores = [layout_score(r) for r in group]
        n = len(scores)

        def share(key: str, scores: list[dict[str, Any]] = scores, n: int = n) -> float:
            return sum(s[key] for s in scores) / n

        out.append({
            "algorithm": algo, "label": label, "set": set_name, "episodes": episodes,
            "layouts": n, "seeds": scores[0]["seeds"],
            "paper_ok": share("paper_ok"), "arrive_ok": share("arrive_ok"),
            "b_ok": share("b_ok"), "all_ok": share("all_ok"),
            "a_median": statistics.median(s["a"] for s in scores),
            "a_min": min(s["a"] for s in scores),
            "b_median": statistics.median(s["b"] for s in scores),
            "b_minus_shortest_median": statistics.median(s["b_minus_shortest"] for s in scores),
            "arrival_share": sum(s["arrivals"] for s in scores) / sum(s["seeds"] for s in scores),
        })
    out.sort(key=lambda s: (s["algorithm"], s["set"], s["episodes"], -s["all_ok"],
                            -min(s["paper_ok"], s["arrive_ok"], s["b_ok"]),
                            -(s["a_median"] + s["b_median"])))
    return out


def format_summary(summary: list[dict[str, Any]]) -> str:
    """The summaries as a plain-text table."""
    head = (f"{'algorithm':<20} {'candidate':<52} {'set':<8} {'ep':>5} {'L':>3} "
            f"{'all':>5} {'(a)ok':>5} {'arr':>5} {'b>=sp':>5} {'med a':>6} {'min a':>6} "
            f"{'med b':>6} {'b-sp':>6} {'arr%':>5}")
    lines = [head, "-" * len(head)]
    for s in summary:
        lines.append(
            f"{s['algorithm']:<20} {s['label']:<52} {s['set']:<8} {s['episodes']:>5} "
            f"{s['layouts']:>3} {s['all_ok']:>5.2f} {s['paper_ok']:>5.2f} {s['arrive_ok']:>5.2f} "
            f"{s['b_ok']:>5.2f} {s['a_median']:>6.3f} {s['a_min']:>6.3f} {s['b_median']:>6.3f} "
            f"{s['b_minus_shortest_median']:>+6.3f} {100 * s['arrival_share']:>5.1f}")
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------------------------
def parse_candidate(text: str) -> dict[str, Any]:
    """``name=value,name=value`` (values parsed by the algorithm's specs later)."""
    out: dict[str, Any] = {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        name, sep, value = part.partition("=")
        if not sep:
            raise SystemExit(f"--candidate {text!r}: expected NAME=VALUE[,NAME=VALUE...]")
        out[name.strip()] = value.strip()
    return out


def label_of(algorithm: str, params: dict[str, Any]) -> str:
    """A candidate's name: how it differs from the baseline ("baseline" if it does not)."""
    base = BASELINE[algorithm]
    diff = {k: v for k, v in params.items() if base.get(k) != v}
    return ",".join(f"{k}={v}" for k, v in sorted(diff.items())) or "baseline"


def candidates(args: argparse.Namespace) -> list[dict[str, Any]]:
    """Complete settings (baseline + changes), validated, without repeats."""
    cls = get_algorithm(args.algorithm)
    changes: list[dict[str, Any]] = []
    if args.grid:
        grid = GRIDS[args.algorithm]
        names = list(grid)
        changes.extend(dict(zip(names, values, strict=True))
                       for values in itertools.product(*(grid[n] for n in names)))
    changes.extend(parse_candidate(c) for c in args.candidate)
    out = [cls.resolve_hyperparameters({**BASELINE[args.algorithm], **c}) for c in changes]
    if args.defaults or not out:
        out.append(cls.resolve_hyperparameters(None))
    unique: list[dict[str, Any]] = []
    for c in out:
        if c not in unique:
            unique.append(c)
    return unique


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--algorithm", default="qirl")
    parser.add_argument("--grid", action="store_true", help="the algorithm's grid (GRIDS)")
    parser.add_argument("--candidate", action="append", default=[],
                        help="NAME=VALUE[,NAME=VALUE...] (repeatable)")
    parser.add_argument("--defaults", action="store_true", help="also the current defaults")
    parser.add_argument("--layouts", default="train", choices=sorted(LAYOUT_SETS))
    parser.add_argument("--limit", type=int, default=0, help="only the first N layouts")
    parser.add_argument("--every", type=int, default=1,
                        help="only every N-th layout (a subsample spread over the set)")
    parser.add_argument("--offset", type=int, default=0,
                        help="with --every: start at this layout index")
    parser.add_argument("--part", default="1/1", metavar="I/N",
                        help="only the I-th of N equal slices of the candidates (to keep "
                             "each job short)")
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--episodes", type=int, default=2000)
    parser.add_argument("--processes", type=int, default=2)
    parser.add_argument("--results", default="/tmp/uavqirl-tuning/results.jsonl")
    parser.add_argument("--log", default="/tmp/uavqirl-tuning/tuning.log")
    parser.add_argument("--summarise", metavar="RESULTS",
                        help="print the tables of a results file and exit")
    parser.add_argument("--filter", default="", help="with --summarise: algorithm name")
    args = parser.parse_args(argv)

    if args.summarise:
        stored = [json.loads(line) for line in Path(args.summarise).read_text().splitlines()
                  if line.strip()]
        if args.filter:
            stored = [r for r in stored if r["algorithm"] == args.filter]
        print(format_summary(summarise(stored)))
        return 0

    cands = candidates(args)
    part, parts = (int(x) for x in args.part.split("/"))
    cands = cands[part - 1::parts]
    layouts = layout_set(args.layouts)
    count = len(layouts) if args.limit <= 0 else min(args.limit, len(layouts))
    seeds = tuple(range(args.seeds))
    indices = range(args.offset, count, max(1, args.every))
    jobs = [(args.layouts, i, label_of(args.algorithm, c), args.algorithm,
             tuple(sorted(c.items())), seeds, args.episodes) for c in cands for i in indices]
    results, log = Path(args.results), Path(args.log)
    results.parent.mkdir(parents=True, exist_ok=True)
    log.parent.mkdir(parents=True, exist_ok=True)

    def say(msg: str) -> None:
        with log.open("a", encoding="utf-8") as fh:
            fh.write(msg + "\n")
        print(msg, flush=True)

    say(f"# {time.strftime('%Y-%m-%d %H:%M:%S')} tuning {args.algorithm}: {len(cands)} "
        f"candidates x {len(indices)} layouts ({args.layouts}) x {args.seeds} seeds x "
        f"{len(FORMULATIONS)} formulations, {args.episodes} episodes, "
        f"{args.processes} processes")
    rows: list[dict[str, Any]] = []
    start = time.perf_counter()
    if args.processes > 1:
        ctx = mp.get_context("spawn")
        with ctx.Pool(args.processes, initializer=_init_worker) as pool:
            it = pool.imap_unordered(task, jobs)
            rows = _collect(it, len(jobs), results, say, start)
    else:
        _init_worker()
        rows = _collect(map(task, jobs), len(jobs), results, say, start)
    say(format_summary(summarise(rows)))
    say(f"# done in {time.perf_counter() - start:.0f} s")
    return 0


def _collect(it: Iterable[dict[str, Any]], total: int, results: Path, say: Any,
             start: float) -> list[dict[str, Any]]:
    rows = []
    with results.open("a", encoding="utf-8") as fh:
        for i, row in enumerate(it, 1):
            rows.append(row)
            fh.write(json.dumps(row) + "\n")
            fh.flush()
            if i % 20 == 0 or i == total:
                say(f"  {i}/{total} done, {time.perf_counter() - start:.0f} s")
    return rows


if __name__ == "__main__":
    sys.exit(main())
