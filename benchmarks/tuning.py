"""Fair tuning of the learners' defaults: one budget, one kind of search space, one objective.

Every tuned learner (``qirl``, ``qlearning-egreedy``, ``qlearning-boltzmann``; ``qirl-grover``
shares ``qirl``'s specs, so ``qirl``'s result is its result) gets the SAME budget:
`N_CONFIGURATIONS` = 27 configurations, each on the same random layouts (`LAYOUT_SETS`, never
the presets; "short" moves paper-env1's destination to (190, 190) m, 600 s of flight), seeds
and episodes, under both formulations. The grid: gamma in ``GAMMAS`` = (0.95, 0.99, 1) for all,
x alpha x the exploration parameter (`EXPLORATION`: QiRL's ``k``, epsilon-greedy's
``epsilon_final``, Boltzmann's ``tau_initial``), these two on three points centred on the
previous defaults (`PREVIOUS`) a factor ``SPREAD`` = 10^0.5 apart, in the value on (0, inf)
(log-spaced), in the odds p / (1 - p) on (0, 1) (logit-spaced), rounded to 3 significant
digits. Everything else keeps the previous defaults (anneal_episodes = ``--episodes``, as
``uavqirl reproduce`` sets it).

**Objective (one for all).** A run's final quality is its greedy quality at the last checkpoint
(`uavqirl.model.objectives.quality`). A configuration's objective is the mean over the layouts
and both formulations of the median over the seeds of the final quality. The best objective
wins; within ``TIE`` = 0.005 of it, the fastest (`best`): the smallest median over all its runs
of ``greedy_episodes`` at ``THRESHOLD`` = 0.9 (checkpoints every ``CHECKPOINT_EVERY`` = 10;
never = +inf), then the larger objective. Speed is reported both ways, ``greedy_episodes`` and
``behaviour_episodes`` (`uavqirl.model.objectives`).

**Held-back check.** The winner and the previous defaults run on the held-back layouts, ranked
by the same rule; the winner becomes the default only if it ranks first there too.

Usage (nice it: it keeps two cores busy; it resumes from its results file)::

    nice -n 10 .venv/bin/python benchmarks/tuning.py --grid                # all three learners
    nice -n 10 .venv/bin/python benchmarks/tuning.py --heldout             # chosen vs previous
    nice -n 10 .venv/bin/python benchmarks/tuning.py --paper     # paper-faithful sets, held back
    nice -n 10 .venv/bin/python benchmarks/tuning.py --defaults --learner qirl
    .venv/bin/python benchmarks/tuning.py --summarise
    .venv/bin/python benchmarks/tuning.py --record benchmarks/tuning_record.json

Each finished (learner, configuration, layout) is one JSON line of ``--results`` (default
``/tmp/uavqirl-tuning/fair.jsonl``); progress goes to ``--log``.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import statistics
import sys
import time
from collections.abc import Iterable, Sequence
from functools import cache
from pathlib import Path
from typing import Any

from references import references  # benchmarks/references.py
from uavqirl.agents import get_algorithm
from uavqirl.agents.training import train_with_greedy_cells, warm_up
from uavqirl.experiments.sweeps.sweep import random_layouts
from uavqirl.model import objectives
from uavqirl.model.scenarios.scenario import Scenario
from uavqirl.studies.robustness import spread as robustness_spread

FORMULATIONS = ("paper", "arrive")
LEARNERS = ("qirl", "qlearning-egreedy", "qlearning-boltzmann")
SHARES = {"qirl-grover": "qirl"}  # same hyperparameter specs: tuned once
SEEDS = (0, 1, 2, 3, 4, 5)
EPISODES = 2000
CHECKPOINT_EVERY = 10
THRESHOLD = 0.9
TIE = 0.005
SPREAD = 10 ** 0.5
GAMMAS = (0.95, 0.99, 1.0)
N_CONFIGURATIONS = 27

# The previous defaults (before this tuning): the grids' centres and the held-back baseline.
PREVIOUS: dict[str, dict[str, Any]] = {
    "qirl": {"alpha": 0.0005, "alpha_schedule": "constant", "omega": 0.8, "gamma": 1.0,
             "k": 0.01},
    "qlearning-egreedy": {"alpha": 0.5, "alpha_schedule": "constant", "omega": 0.8,
                          "gamma": 0.99, "epsilon_initial": 1.0, "epsilon_final": 0.3,
                          "schedule": "exponential", "anneal_episodes": 2000},
    "qlearning-boltzmann": {"alpha": 0.5, "alpha_schedule": "constant", "omega": 0.8,
                            "gamma": 0.99, "tau_initial": 10.0, "tau_final": 0.01,
                            "schedule": "exponential", "anneal_episodes": 2000},
}
EXPLORATION = {"qirl": "k", "qlearning-egreedy": "epsilon_final",
               "qlearning-boltzmann": "tau_initial"}
UNIT_INTERVAL = {"alpha", "epsilon_final"}  # on (0, 1): logit-spaced; the others log-spaced

# (base, count, users, seed) per layout set
LAYOUT_SETS: dict[str, tuple[tuple[str, int, int, int], ...]] = {
    "train": (("paper-env1", 10, 5, 11), ("paper-env1", 2, 3, 12), ("paper-env1", 2, 8, 13),
              ("short", 2, 5, 14)),
    "heldout": (("paper-env1", 10, 5, 99), ("paper-env1", 2, 3, 98), ("paper-env1", 2, 8, 97),
                ("short", 2, 5, 96)),
}


# ---------------------------------------------------------------------------------------------
# The search space
# ---------------------------------------------------------------------------------------------
def _round(x: float) -> float:
    return float(f"{x:.3g}")


def spread(centre: float, unit_interval: bool) -> tuple[float, float, float]:
    """Three points: centre / SPREAD, centre, centre * SPREAD (in the odds on (0, 1)).

    The robustness study's spacing rule (`uavqirl.studies.robustness.spread`) at three points
    a factor SPREAD apart, the outer two rounded to three significant digits.
    """
    lo, mid, hi = robustness_spread(centre, "unit" if unit_interval else "positive", points=3,
                                    factor=SPREAD)
    return _round(lo), mid, _round(hi)


def search_space(learner: str) -> dict[str, tuple[float, ...]]:
    """The searched values by parameter: gamma, alpha, the exploration parameter."""
    base = PREVIOUS[learner]
    explore = EXPLORATION[learner]
    return {"gamma": GAMMAS, "alpha": spread(base["alpha"], True),
            explore: spread(base[explore], explore in UNIT_INTERVAL)}


def configurations(learner: str, episodes: int) -> list[dict[str, Any]]:
    """The full hyperparameters of every configuration, in grid order."""
    cls = get_algorithm(learner)
    space = search_space(learner)
    names = list(space)
    out = []
    for g in space[names[0]]:
        for a in space[names[1]]:
            for x in space[names[2]]:
                params = {**PREVIOUS[learner], names[0]: g, names[1]: a, names[2]: x}
                if "anneal_episodes" in params:
                    params["anneal_episodes"] = episodes
                out.append(cls.resolve_hyperparameters(params))
    assert len(out) == N_CONFIGURATIONS
    return out


def previous_defaults(learner: str, episodes: int) -> dict[str, Any]:
    """The previous defaults, full, as the grid runs them (annealing over ``episodes``)."""
    params = dict(PREVIOUS[learner])
    if "anneal_episodes" in params:
        params["anneal_episodes"] = episodes
    return get_algorithm(learner).resolve_hyperparameters(params)


# ---------------------------------------------------------------------------------------------
# Layouts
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


def layout_records(name: str) -> list[dict[str, Any]]:
    """How each layout of a set is made (base, users, seed, index) and its users' positions."""
    out = []
    for base, count, users, seed in LAYOUT_SETS[name]:
        for i, sc in enumerate(random_layouts(base_scenario(base), count, users, seed)):
            out.append({"name": sc.name, "base": base, "users": users, "seed": seed,
                        "index": i, "positions_m": [list(u.position_m) for u in sc.users]})
    return out


# ---------------------------------------------------------------------------------------------
# One job: a configuration on one layout, every seed under both formulations
# ---------------------------------------------------------------------------------------------
def run_one(scenario: Scenario, learner: str, params: dict[str, Any], formulation: str,
            seed: int, episodes: int) -> dict[str, Any]:
    """One training run as `uavqirl.train` does it, with its final quality and speed."""
    result = train_with_greedy_cells(scenario, learner, episodes, seed, params, formulation,
                                     CHECKPOINT_EVERY, greedy_trajectory=False)[0]
    cps = result.checkpoints
    ep = [c["episode"] for c in cps]
    q = [c["quality"] for c in cps]
    optimum = references(scenario)[f"return_{formulation}"]
    returns = result.episode_returns
    return {
        "seed": seed, "quality": q[-1], "arrived": bool(cps[-1]["reached"]),
        "greedy_episodes": objectives.greedy_episodes(ep, q, THRESHOLD),
        "greedy_sustained_episodes": objectives.greedy_sustained_episodes(ep, q, THRESHOLD),
        "behaviour_episodes": objectives.behaviour_episodes(returns, optimum, THRESHOLD),
        "behaviour_sustained_episodes": objectives.behaviour_sustained_episodes(
            returns, optimum, THRESHOLD),
    }


def task(job: tuple[str, str, int, tuple[tuple[str, Any], ...], tuple[int, ...], int]
         ) -> dict[str, Any]:
    """A worker's unit: one configuration on one layout, all seeds, both formulations."""
    learner, set_name, index, params_t, seeds, episodes = job
    scenario = layout_set(set_name)[index]
    params = dict(params_t)
    start = time.perf_counter()
    out: dict[str, Any] = {"learner": learner, "set": set_name, "layout": index,
                           "scenario": scenario.name, "params": params, "episodes": episodes,
                           "seeds": list(seeds), "checkpoint_every": CHECKPOINT_EVERY,
                           "threshold": THRESHOLD}
    for f in FORMULATIONS:
        out[f] = [run_one(scenario, learner, params, f, s, episodes) for s in seeds]
    out["wall_s"] = time.perf_counter() - start
    return out


def _init_worker() -> None:
    warm_up()


def job_key(learner: str, set_name: str, index: int, params: dict[str, Any],
            seeds: Sequence[int], episodes: int) -> str:
    """What identifies a job's row in the results file."""
    return json.dumps([learner, set_name, index, sorted(params.items()), list(seeds), episodes])


def row_key(row: dict[str, Any]) -> str:
    """`job_key` of a results row."""
    return job_key(row["learner"], row["set"], row["layout"], row["params"], row["seeds"],
                   row["episodes"])


# ---------------------------------------------------------------------------------------------
# Scoring: one rule, used for the choice, the held-back check and the record
# ---------------------------------------------------------------------------------------------
def _median_or_inf(values: Iterable[int | None]) -> float:
    return float(statistics.median(math.inf if v is None else v for v in values))


def score(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """A configuration's figures over its rows (one per layout, in layout order).

    ``objective``: the mean over layouts and formulations of the median final quality over the
    seeds; ``speed``: the median over all runs of ``greedy_episodes`` (+inf = never); per
    formulation the mean of the per-layout medians, the medians over all runs of the four
    convergence figures (+inf where more than half never reach), the share of runs reaching
    each, the share of arriving greedy flights, and the per-layout medians.
    """
    rows = sorted(rows, key=lambda r: r["layout"])
    out: dict[str, Any] = {"layouts": len(rows), "runs": 0}
    medians: list[float] = []
    all_greedy: list[int | None] = []
    for f in FORMULATIONS:
        runs = [r for row in rows for r in row[f]]
        per_layout = [float(statistics.median(r["quality"] for r in row[f])) for row in rows]
        medians.extend(per_layout)
        all_greedy.extend(r["greedy_episodes"] for r in runs)
        out["runs"] += len(runs)
        figures: dict[str, Any] = {"quality": statistics.fmean(per_layout),
                                   "per_layout_quality": per_layout,
                                   "arrived": sum(r["arrived"] for r in runs) / len(runs)}
        for key in ("greedy_episodes", "greedy_sustained_episodes", "behaviour_episodes",
                    "behaviour_sustained_episodes"):
            figures[key] = _median_or_inf(r[key] for r in runs)
            figures[f"{key}_reached"] = sum(r[key] is not None for r in runs) / len(runs)
        out[f] = figures
    out["objective"] = statistics.fmean(medians)
    out["speed"] = _median_or_inf(all_greedy)
    return out


def best(scores: Sequence[dict[str, Any]]) -> int:
    """The index of the winner: best objective; within `TIE` of it, the fastest, then the best."""
    top = max(s["objective"] for s in scores)
    tied = [i for i, s in enumerate(scores) if s["objective"] >= top - TIE]
    return min(tied, key=lambda i: (scores[i]["speed"], -scores[i]["objective"], i))


# ---------------------------------------------------------------------------------------------
# Running
# ---------------------------------------------------------------------------------------------
def read_rows(path: Path) -> list[dict[str, Any]]:
    """The results file's rows (none if it does not exist), the last copy of each job."""
    if not path.exists():
        return []
    rows = {}
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.strip():
            row = json.loads(line)
            rows[row_key(row)] = row
    return list(rows.values())


def rows_of(rows: list[dict[str, Any]], learner: str, set_name: str, params: dict[str, Any],
            seeds: Sequence[int], episodes: int) -> list[dict[str, Any]]:
    """The rows of one configuration on one layout set (complete or not)."""
    return [r for r in rows if r["learner"] == learner and r["set"] == set_name
            and r["params"] == params and r["seeds"] == list(seeds)
            and r["episodes"] == episodes]


def chosen_of(rows: list[dict[str, Any]], learner: str, episodes: int,
              seeds: Sequence[int]) -> tuple[list[dict[str, Any]], list[dict[str, Any]], int]:
    """The grid's configurations, their scores on the training layouts and the winner's index."""
    configs = configurations(learner, episodes)
    n = len(layout_set("train"))
    scores = []
    for c in configs:
        mine = rows_of(rows, learner, "train", c, seeds, episodes)
        if len(mine) != n:
            raise SystemExit(f"{learner}: configuration {c} has {len(mine)} of {n} training "
                             "layouts: run --grid first")
        scores.append(score(mine))
    return configs, scores, best(scores)


def run_jobs(jobs: list[tuple[Any, ...]], results: Path, processes: int, say: Any) -> None:
    """Run the jobs not yet in ``results``, appending one line each."""
    done = {row_key(r) for r in read_rows(results)}
    todo = [j for j in jobs if job_key(j[0], j[1], j[2], dict(j[3]), j[4], j[5]) not in done]
    say(f"# {time.strftime('%Y-%m-%d %H:%M:%S')} {len(todo)} jobs to run "
        f"({len(jobs) - len(todo)} already done), {processes} processes")
    start = time.perf_counter()
    with results.open("a", encoding="utf-8") as fh:
        if processes > 1:
            with mp.get_context("spawn").Pool(processes, initializer=_init_worker) as pool:
                _collect(pool.imap_unordered(task, todo), len(todo), fh, say, start)
        else:
            _init_worker()
            _collect(map(task, todo), len(todo), fh, say, start)
    say(f"# jobs done in {time.perf_counter() - start:.0f} s")


def _collect(it: Iterable[dict[str, Any]], total: int, fh: Any, say: Any, start: float) -> None:
    for i, row in enumerate(it, 1):
        fh.write(json.dumps(row) + "\n")
        fh.flush()
        if i % 25 == 0 or i == total:
            say(f"  {i}/{total} done, {time.perf_counter() - start:.0f} s")


def _jobs(learner: str, set_name: str, params: dict[str, Any], seeds: tuple[int, ...],
          episodes: int) -> list[tuple[Any, ...]]:
    return [(learner, set_name, i, tuple(sorted(params.items())), seeds, episodes)
            for i in range(len(layout_set(set_name)))]


# ---------------------------------------------------------------------------------------------
# Reporting and the record
# ---------------------------------------------------------------------------------------------
def _num(x: float) -> float | None:
    return None if math.isinf(x) else x


def _jsonable(s: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in s.items():
        out[k] = _jsonable(v) if isinstance(v, dict) else (_num(v) if isinstance(v, float)
                                                           else v)
    return out


def describe(learner: str, params: dict[str, Any]) -> str:
    """The searched values of a configuration, e.g. ``gamma=0.99 alpha=0.5 k=0.01``."""
    return " ".join(f"{k}={params[k]:g}" for k in search_space(learner))


HEAD = ("| configuration | objective | (a) `paper` | (b) `arrive` | arrive | greedy `paper` "
        "| greedy `arrive` | behaviour `paper` | behaviour `arrive` |\n"
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")


def _ep(x: float | None) -> str:
    return "never" if x is None or math.isinf(x) else f"{x:.0f}"


def cells(c: dict[str, Any]) -> str:
    """A score's table cells: objective, qualities, arrivals, greedy and behaviour speed."""
    speeds = " | ".join(_ep(c[f][k]) for k in ("greedy_episodes", "behaviour_episodes")
                        for f in FORMULATIONS)
    return (f"{c['objective']:.3f} | {c['paper']['quality']:.3f} | "
            f"{c['arrive']['quality']:.3f} | {100 * c['arrive']['arrived']:.0f} % | {speeds}")


def format_table(learner: str, configs: list[dict[str, Any]], scores: list[dict[str, Any]],
                 chosen: int) -> str:
    """The scores of a learner's whole grid as a table, best first (* the chosen)."""
    order = sorted(range(len(scores)), key=lambda i: -scores[i]["objective"])
    return "\n".join([f"## {learner}", HEAD] + [
        f"| {describe(learner, configs[i])}{' *' if i == chosen else ''} | {cells(scores[i])} |"
        for i in order])


def paper_faithful(learner: str, episodes: int) -> dict[str, Any]:
    """The learner's paper-faithful set (`Agent.paper_hyperparameters` over its defaults)."""
    cls = get_algorithm(learner)
    params = {**cls.resolve_hyperparameters(None), **cls.paper_hyperparameters}
    if "anneal_episodes" in params:
        params["anneal_episodes"] = episodes
    return cls.resolve_hyperparameters(params)


def heldout_check(rows: list[dict[str, Any]], learner: str, chosen: dict[str, Any],
                  episodes: int, seeds: Sequence[int]) -> dict[str, Any] | None:
    """Chosen against previous on the held-back layouts (None until both have run)."""
    n = len(layout_set("heldout"))
    prev = previous_defaults(learner, episodes)
    cand = [chosen] if chosen == prev else [chosen, prev]
    found = [rows_of(rows, learner, "heldout", c, seeds, episodes) for c in cand]
    if any(len(f) != n for f in found):
        return None
    scores = [score(f) for f in found]
    winner = best(scores)
    return {"chosen": _jsonable(scores[0]), "previous": _jsonable(scores[-1]),
            "adopted": "chosen" if winner == 0 else "previous"}


def build_record(rows: list[dict[str, Any]], episodes: int, seeds: Sequence[int]
                 ) -> dict[str, Any]:
    """The tuning record (see the module docstring): everything tried, scored and chosen."""
    learners: dict[str, Any] = {}
    for learner in LEARNERS:
        configs, scores, chosen = chosen_of(rows, learner, episodes, seeds)
        check = heldout_check(rows, learner, configs[chosen], episodes, seeds)
        if check is None:
            raise SystemExit(f"{learner}: the held-back check has not run: run --heldout first")
        adopted = (configs[chosen] if check["adopted"] == "chosen"
                   else previous_defaults(learner, episodes))
        paper = paper_faithful(learner, episodes)
        paper_rows = rows_of(rows, learner, "heldout", paper, seeds, episodes)
        paper_entry = {"hyperparameters": paper,
                       "heldout": (_jsonable(score(paper_rows))
                                   if len(paper_rows) == len(layout_set("heldout")) else None)}
        wall = sum(r["wall_s"] for r in rows if r["learner"] == learner and r["set"] == "train"
                   and r["params"] in configs)
        learners[learner] = {
            "search_space": {k: list(v) for k, v in search_space(learner).items()},
            "budget": {"configurations": len(configs), "layouts": len(layout_set("train")),
                       "seeds": len(seeds), "episodes": episodes,
                       "formulations": len(FORMULATIONS)},
            "layouts": [sc.name for sc in layout_set("train")],
            "seeds": list(seeds),
            "configurations": [{"hyperparameters": c, **_jsonable(s)}
                               for c, s in zip(configs, scores, strict=True)],
            "chosen": chosen,
            "previous_defaults": previous_defaults(learner, episodes),
            "heldout": check,
            "defaults": adopted,
            "paper_faithful": paper_entry,
            "cpu_s": round(wall, 1),
        }
    return {
        "what": "Fair tuning of the learners' defaults (benchmarks/tuning.py)",
        "objective": ("mean over layouts and both formulations of the median over seeds of the "
                      "final greedy quality; within tie of the best, the smallest speed"),
        "speed": (f"median over all runs of greedy_episodes at threshold {THRESHOLD} "
                  "(checkpoints every checkpoint_every episodes; never = null, +inf)"),
        "tie": TIE, "threshold": THRESHOLD, "checkpoint_every": CHECKPOINT_EVERY,
        "episodes": episodes, "seeds": list(seeds), "formulations": list(FORMULATIONS),
        "spread": SPREAD, "gammas": list(GAMMAS), "shares": dict(SHARES),
        "layout_sets": {name: layout_records(name) for name in LAYOUT_SETS},
        "learners": learners,
    }


def markdown(record: dict[str, Any], top: int = 5) -> str:
    """docs/learners.md's results tables, from a record: per learner the best ``top``
    configurations by objective, the previous defaults and the chosen one, then the held-back
    check."""
    out = []
    for name, entry in record["learners"].items():
        configs = entry["configurations"]
        order = sorted(range(len(configs)), key=lambda i: -configs[i]["objective"])
        prev = next(i for i, c in enumerate(configs)
                    if c["hyperparameters"] == entry["previous_defaults"])
        shown = [*order[:top], *(i for i in (prev, entry["chosen"]) if i not in order[:top])]
        lines = [f"**{name}** (27 configurations; rank by objective)", "", HEAD]
        for i in shown:
            c = configs[i]
            tags = [t for t, j in (("chosen", entry["chosen"]), ("previous", prev)) if i == j]
            label = describe(name, c["hyperparameters"]) + (f" ({', '.join(tags)})"
                                                            if tags else "")
            lines.append(f"| {order.index(i) + 1}. {label} | {cells(c)} |")
        worst = min(c["objective"] for c in configs)
        lines.append("")
        lines.append(f"Objective range over the grid: {worst:.3f} to "
                     f"{configs[order[0]]['objective']:.3f}.")
        out.append("\n".join(lines))
    rows = ["| learner | held back: chosen | previous defaults | adopted |",
            "| --- | ---: | ---: | --- |"]
    for name, entry in record["learners"].items():
        h = entry["heldout"]
        rows.append(f"| {name} | {h['chosen']['objective']:.3f} "
                    f"(greedy {_ep(h['chosen']['speed'])}) | "
                    f"{h['previous']['objective']:.3f} (greedy {_ep(h['previous']['speed'])}) "
                    f"| {h['adopted']} |")
    out.append("\n".join(rows))
    rows = [HEAD.replace("| configuration |", "| learner, set (held back) |")]
    for name, entry in record["learners"].items():
        for label, c in (("tuned defaults", entry["heldout"]["chosen"]
                          if entry["heldout"]["adopted"] == "chosen"
                          else entry["heldout"]["previous"]),
                         ("paper-faithful", (entry.get("paper_faithful") or {}).get("heldout"))):
            if c is None:
                continue
            rows.append(f"| {name}, {label} | {cells(c)} |")
    out.append("\n".join(rows))
    return "\n\n".join(out)


# ---------------------------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------------------------
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--learner", action="append", choices=LEARNERS,
                        help="only this learner (repeatable; default all three)")
    parser.add_argument("--grid", action="store_true", help="the 27 configurations, training")
    parser.add_argument("--heldout", action="store_true",
                        help="the chosen configuration and the previous defaults, held back")
    parser.add_argument("--paper", action="store_true",
                        help="the paper-faithful sets on the held-back layouts")
    parser.add_argument("--defaults", action="store_true",
                        help="the current defaults on --layouts")
    parser.add_argument("--layouts", default="train", choices=sorted(LAYOUT_SETS))
    parser.add_argument("--seeds", type=int, default=len(SEEDS))
    parser.add_argument("--episodes", type=int, default=EPISODES)
    parser.add_argument("--processes", type=int, default=2)
    parser.add_argument("--results", default="/tmp/uavqirl-tuning/fair.jsonl")
    parser.add_argument("--log", default="/tmp/uavqirl-tuning/fair.log")
    parser.add_argument("--summarise", action="store_true", help="print the grids' tables")
    parser.add_argument("--record", metavar="FILE", help="write the tuning record (JSON)")
    parser.add_argument("--markdown", metavar="RECORD",
                        help="print docs/learners.md's tables from a record and exit")
    args = parser.parse_args(argv)
    if args.markdown:
        print(markdown(json.loads(Path(args.markdown).read_text(encoding="utf-8"))))
        return 0
    learners = tuple(args.learner or LEARNERS)
    seeds = tuple(range(args.seeds))
    results, log = Path(args.results), Path(args.log)
    results.parent.mkdir(parents=True, exist_ok=True)
    log.parent.mkdir(parents=True, exist_ok=True)

    def say(msg: str) -> None:
        with log.open("a", encoding="utf-8") as fh:
            fh.write(msg + "\n")
        print(msg, flush=True)

    if args.grid:  # interleaved by learner, so that a partial run covers all of them
        per = [[j for c in configurations(name, args.episodes)
                for j in _jobs(name, "train", c, seeds, args.episodes)] for name in learners]
        jobs = [j for group in zip(*per, strict=True) for j in group]
        run_jobs(jobs, results, args.processes, say)
    if args.heldout:
        rows = read_rows(results)
        jobs = []
        for name in learners:
            configs, _, chosen = chosen_of(rows, name, args.episodes, seeds)
            for c in {json.dumps(sorted(p.items())): p for p in
                      (configs[chosen], previous_defaults(name, args.episodes))}.values():
                jobs.extend(_jobs(name, "heldout", c, seeds, args.episodes))
        run_jobs(jobs, results, args.processes, say)
    if args.paper:
        jobs = [j for name in learners
                for j in _jobs(name, "heldout", paper_faithful(name, args.episodes), seeds,
                               args.episodes)]
        run_jobs(jobs, results, args.processes, say)
    if args.defaults:
        jobs = []
        for name in learners:
            cls = get_algorithm(name)
            anneals = any(h.name == "anneal_episodes" for h in cls.hyperparameters)
            current = cls.resolve_hyperparameters(
                {"anneal_episodes": args.episodes} if anneals else None)
            jobs.extend(_jobs(name, args.layouts, current, seeds, args.episodes))
        run_jobs(jobs, results, args.processes, say)
    if args.summarise:
        rows = read_rows(results)
        for name in learners:
            configs, scores, chosen = chosen_of(rows, name, args.episodes, seeds)
            print(format_table(name, configs, scores, chosen))
            check = heldout_check(rows, name, configs[chosen], args.episodes, seeds)
            if check is not None:
                print(f"held back: chosen {check['chosen']['objective']:.4f} "
                      f"(speed {check['chosen']['speed']}), previous "
                      f"{check['previous']['objective']:.4f} (speed "
                      f"{check['previous']['speed']}): adopted {check['adopted']}")
    if args.record:
        record = build_record(read_rows(results), args.episodes, seeds)
        Path(args.record).write_text(json.dumps(record, indent=1) + "\n", encoding="utf-8")
        say(f"# record written to {args.record}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
