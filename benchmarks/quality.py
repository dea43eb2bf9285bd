"""Quality of every learner, with its default hyperparameters, against the exact optimum.

Two measures of a run's greedy rollout (docs/design.md's "quality" is (a) under ``paper`` and
(b) under ``arrive``):

(a) greedy return / the exact optimum return of the formulation trained on
    (`uavqirl.plan(scenario, "return", formulation)`; a negative return counts as 0);
(b) problem (3): greedy ESUTR / the ESUTR optimum (`uavqirl.plan(scenario, "esutr")`), counting
    0 where the greedy rollout does not arrive or rebounds.

For each preset x formulation x learner x episodes in {500, 1000, 2000, 5000} (separate runs of
`uavqirl.train`, seeds 0-9) it prints (a) and (b) as median [min, max] over the seeds, how many
seeds' greedy rollouts arrive, and, for reference, the (b) of the best shortest path
(`uavqirl.model.planners.planning.best_shortest_path_esutr`: the ESUTR optimum over the
trajectories of the
fewest steps). Then the targets at 2000 episodes on the presets, and a held-back section:
10 random layouts that no tuning saw (``random_layouts(paper-env1, 10, 5, seed=99)``) x 10
seeds at 2000 episodes, with the share of layouts meeting each target.

Targets (at 2000 episodes, medians over the seeds): under ``paper``, (a) >= 0.85 for QiRL (both
forms) and >= 0.90 for epsilon-greedy (no target is stated for Boltzmann); under ``arrive``, the
greedy rollout arrives in at least 9 of 10 seeds and (b) >= the best shortest path's (b).

    nice -n 5 .venv/bin/python benchmarks/quality.py              # full (several minutes)
    nice -n 5 .venv/bin/python benchmarks/quality.py --quick      # a check that it runs
    nice -n 5 .venv/bin/python benchmarks/quality.py --markdown   # the README's table

Runs go to a pool of ``--processes`` (default 2) spawned processes. Figures only: nothing is
asserted, timings included.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import platform
import statistics
import sys
import time
from collections.abc import Sequence
from typing import Any

from references import references  # benchmarks/references.py
from uavqirl.agents import get_algorithm
from uavqirl.agents.training import train, warm_up
from uavqirl.experiments.sweeps.sweep import random_layouts
from uavqirl.model.scenarios.scenario import Scenario

LEARNERS = ("qirl", "qirl-grover", "qlearning-egreedy", "qlearning-boltzmann")
SHORT = {"qirl": "qirl", "qirl-grover": "qirl-grover", "qlearning-egreedy": "egreedy",
         "qlearning-boltzmann": "boltzmann"}
PRESETS = ("paper-env1", "paper-env2")
FORMULATIONS = ("paper", "arrive")
PAPER_TARGET: dict[str, float | None] = {"qirl": 0.85, "qirl-grover": 0.85,
                                         "qlearning-egreedy": 0.90, "qlearning-boltzmann": None}
ARRIVE_SHARE = 0.9
TARGET_EPISODES = 2000
HELD_BACK = ("paper-env1", 10, 5, 99)  # base, count, users, seed of random_layouts


def run(job: tuple[Scenario, str, str, int, tuple[int, ...]]) -> list[dict[str, Any]]:
    """One learner, formulation and seed on one scenario: a separate run per episode count."""
    scenario, learner, formulation, seed, budgets = job
    ref = references(scenario)
    out = []
    for episodes in budgets:
        result = train(scenario, learner, episodes, seed=seed, formulation=formulation,
                       checkpoint_every=0)
        g = result.greedy
        a = max(0.0, g["return"] / ref[f"return_{formulation}"])
        b = 0.0 if g["esutr"] is None else g["esutr"] / ref["esutr"]
        out.append({"scenario": scenario.name, "learner": learner, "formulation": formulation,
                    "seed": seed, "episodes": episodes, "a": a, "b": b,
                    "arrived": bool(g["reached_destination"]),
                    "quality": result.checkpoints[-1]["quality"], "kernel_s": result.wall_s})
    return out


def _init_worker() -> None:
    warm_up()


def median_range(values: Sequence[float]) -> str:
    return f"{statistics.median(values):.2f} [{min(values):.2f}, {max(values):.2f}]"


def _select(rows: list[dict[str, Any]], **keys: Any) -> list[dict[str, Any]]:
    return [r for r in rows if all(r[k] == v for k, v in keys.items())]


def layout_verdict(rows: list[dict[str, Any]], learner: str, shortest_b: float
                   ) -> dict[str, Any]:
    """Targets of one learner on one scenario (rows: its seeds at the target budget)."""
    paper = _select(rows, learner=learner, formulation="paper")
    arrive = _select(rows, learner=learner, formulation="arrive")
    a = statistics.median(r["a"] for r in paper)
    b = statistics.median(r["b"] for r in arrive)
    arrivals = sum(r["arrived"] for r in arrive)
    target = PAPER_TARGET[learner]
    return {"a": a, "b": b, "arrivals": arrivals, "seeds": len(arrive),
            "paper_ok": None if target is None else a >= target,
            "arrive_ok": arrivals >= ARRIVE_SHARE * len(arrive) - 1e-9,
            "b_ok": b >= shortest_b - 1e-12}


def _yes(flag: bool | None) -> str:
    return "-" if flag is None else ("yes" if flag else "NO")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true",
                        help="3 seeds, 500 and 2000 episodes, 3 held-back layouts")
    parser.add_argument("--markdown", action="store_true",
                        help="print the tables as Markdown (the README's)")
    parser.add_argument("--processes", type=int, default=2)
    args = parser.parse_args(argv)

    seeds = tuple(range(3 if args.quick else 10))
    budgets: tuple[int, ...] = (500, TARGET_EPISODES) if args.quick else (500, 1000, 2000, 5000)
    base, count, users, layout_seed = HELD_BACK
    if args.quick:
        count = 3
    presets = [Scenario.load(p) for p in PRESETS]
    held_back = random_layouts(Scenario.load(base), count, users, layout_seed)

    md = args.markdown
    say = print
    say(("## " if md else "") + "Learner quality against the exact optimum (benchmarks/quality.py)")
    say("")
    say(f"{'- ' if md else ''}presets {', '.join(PRESETS)}; formulations "
        f"{', '.join(FORMULATIONS)}; seeds {seeds[0]}-{seeds[-1]}; episodes "
        f"{', '.join(map(str, budgets))} (separate runs of uavqirl.train)")
    say(f"{'- ' if md else ''}held-back layouts: random_layouts({base}, {count}, {users}, "
        f"seed={layout_seed}) x {len(seeds)} seeds at {TARGET_EPISODES} episodes")
    for learner in LEARNERS:
        d = get_algorithm(learner).resolve_hyperparameters(None)
        say(f"{'- ' if md else ''}{learner} defaults: "
            + ", ".join(f"{k}={v}" for k, v in d.items()))
    say(f"{'- ' if md else ''}python {platform.python_version()}, {args.processes} processes")
    say("")

    Job = tuple[Scenario, str, str, int, tuple[int, ...]]
    jobs: list[Job] = [(s, learner, f, seed, budgets) for s in presets for f in FORMULATIONS
            for learner in LEARNERS for seed in seeds]
    jobs += [(s, learner, f, seed, (TARGET_EPISODES,)) for s in held_back
             for f in FORMULATIONS for learner in LEARNERS for seed in seeds]
    jobs.sort(key=lambda j: -len(j[4]) * (2 if j[1] == "qirl-grover" else 1))  # long ones first
    start = time.perf_counter()
    rows: list[dict[str, Any]] = []
    if args.processes > 1:
        with mp.get_context("spawn").Pool(args.processes, initializer=_init_worker) as pool:
            for part in pool.imap_unordered(run, jobs, chunksize=2):
                rows.extend(part)
    else:
        _init_worker()
        for job in jobs:
            rows.extend(run(job))
    wall = time.perf_counter() - start

    # -- per preset and formulation ---------------------------------------------------------
    for s in presets:
        ref = references(s)
        for f in FORMULATIONS:
            title = (f"{s.name}, formulation {f}: best shortest path (b) = "
                     f"{ref['shortest_b']:.2f}")
            if md:
                say(f"### {title}")
                say("")
                say("| learner | episodes | (a) median [min, max] | (b) median [min, max] "
                    "| arrived |")
                say("| --- | ---: | --- | --- | ---: |")
            else:
                say(title)
                say(f"  {'learner':<20} {'episodes':>8}  {'(a) median [min, max]':<22} "
                    f"{'(b) median [min, max]':<22} {'arrived':>7}")
            for learner in LEARNERS:
                for episodes in budgets:
                    rs = _select(rows, scenario=s.name, formulation=f, learner=learner,
                                 episodes=episodes)
                    a = median_range([r["a"] for r in rs])
                    b = median_range([r["b"] for r in rs])
                    arr = f"{sum(r['arrived'] for r in rs)}/{len(rs)}"
                    if md:
                        say(f"| {learner} | {episodes} | {a} | {b} | {arr} |")
                    else:
                        say(f"  {learner:<20} {episodes:>8}  {a:<22} {b:<22} {arr:>7}")
            say("")

    # -- targets on the presets ---------------------------------------------------------------
    title = (f"Targets at {TARGET_EPISODES} episodes on the presets (medians of {len(seeds)} "
             "seeds): paper (a) >= 0.85 QiRL / 0.90 egreedy; arrive: arrives in >= 9/10, "
             "(b) >= best shortest path")
    if md:
        say(f"### {title}")
        say("")
        say("| scenario | learner | paper (a) | target met | arrive arrivals | met "
            "| arrive (b) | shortest path (b) | met |")
        say("| --- | --- | ---: | --- | ---: | --- | ---: | ---: | --- |")
    else:
        say(title)
        say(f"  {'scenario':<11} {'learner':<20} {'(a)':>5} {'met':>4}  {'arrived':>7} "
            f"{'met':>4}  {'(b)':>5} {'s.p.':>5} {'met':>4}")
    for s in presets:
        at = _select(rows, scenario=s.name, episodes=TARGET_EPISODES)
        sp = references(s)["shortest_b"]
        for learner in LEARNERS:
            v = layout_verdict(at, learner, sp)
            cells = (f"{v['a']:.2f}", _yes(v["paper_ok"]), f"{v['arrivals']}/{v['seeds']}",
                     _yes(v["arrive_ok"]), f"{v['b']:.2f}", f"{sp:.2f}", _yes(v["b_ok"]))
            if md:
                say(f"| {s.name} | {learner} | " + " | ".join(cells) + " |")
            else:
                say(f"  {s.name:<11} {learner:<20} {cells[0]:>5} {cells[1]:>4}  "
                    f"{cells[2]:>7} {cells[3]:>4}  {cells[4]:>5} {cells[5]:>5} {cells[6]:>4}")
    say("")

    # -- held-back layouts --------------------------------------------------------------------
    title = (f"Held-back layouts ({count} x random_layouts({base}, users={users}, "
             f"seed={layout_seed}), {len(seeds)} seeds, {TARGET_EPISODES} episodes): share of "
             "layouts meeting each target; medians over layouts of the per-layout medians")
    if md:
        say(f"### {title}")
        say("")
        say("| learner | paper (a) median | (a) target met | arrive: arrives >= 9/10 "
            "| arrive (b) median | (b) >= shortest path | all targets |")
        say("| --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    else:
        say(title)
        say(f"  {'learner':<20} {'(a) med':>7} {'(a) met':>7}  {'arrives':>7}  {'(b) med':>7} "
            f"{'b>=s.p.':>7}  {'all':>5}")
    for learner in LEARNERS:
        verdicts = []
        for s in held_back:
            at = _select(rows, scenario=s.name, episodes=TARGET_EPISODES)
            verdicts.append(layout_verdict(at, learner, references(s)["shortest_b"]))
        n = len(verdicts)
        a_med = statistics.median(v["a"] for v in verdicts)
        b_med = statistics.median(v["b"] for v in verdicts)
        paper_ok = ("-" if PAPER_TARGET[learner] is None
                    else f"{sum(bool(v['paper_ok']) for v in verdicts)}/{n}")
        arrive_ok = f"{sum(v['arrive_ok'] for v in verdicts)}/{n}"
        b_ok = f"{sum(v['b_ok'] for v in verdicts)}/{n}"
        every_ok = sum(v["arrive_ok"] and v["b_ok"] and v["paper_ok"] is not False
                       for v in verdicts)
        every = f"{every_ok}/{n}"
        if md:
            say(f"| {learner} | {a_med:.2f} | {paper_ok} | {arrive_ok} | {b_med:.2f} | {b_ok} "
                f"| {every} |")
        else:
            say(f"  {learner:<20} {a_med:>7.2f} {paper_ok:>7}  {arrive_ok:>7}  {b_med:>7.2f} "
                f"{b_ok:>7}  {every:>5}")
    say("")
    kernel = sum(r["kernel_s"] for r in rows)
    say(f"{len(rows)} runs in {wall:.0f} s wall ({kernel:.0f} s in the learning kernels)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
