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

**Objective (one for all, and the tuner's).** `uavqirl tune`'s objective and tie rule, defined
once in `uavqirl.studies.tuning.objective`: a run's final quality is its greedy quality at the
last checkpoint (`uavqirl.model.objectives.quality`); a configuration's objective is the mean
over the layouts and both formulations of the median over the seeds of the final quality. The
best objective wins; within ``TIE`` = 0.005 of it, the fastest (`best`): the smallest median
over all its runs of ``greedy_episodes`` at ``THRESHOLD`` = 0.9 (checkpoints every
``CHECKPOINT_EVERY`` = 10; never = +inf), then the larger objective.

**The engine.** The grid is one Optuna study per learner (``grid/LEARNER``) with a grid sampler
over the 27 points, in the storage ``--storage`` (SQLite by default); each trial evaluates its
configuration on every training layout with the tuner's `uavqirl.studies.tuning.trials.
run_setting` (each run exactly ``uavqirl train``'s) and keeps the per-layout rows as a user
attribute. The other evaluations (held back, paper-faithful, the defaults) are kept as the
study's user attributes. Workers (``--processes``) share a study; an interrupted grid resumes
with the points not finished. Speed is reported both ways, ``greedy_episodes`` and
``behaviour_episodes`` (`uavqirl.model.objectives`).

**Held-back check.** The winner and the previous defaults run on the held-back layouts, ranked
by the same rule; the winner becomes the default only if it ranks first there too.

Usage (nice it: it keeps two cores busy; it resumes from its storage)::

    nice -n 10 .venv/bin/python benchmarks/tuning.py --grid                # all three learners
    nice -n 10 .venv/bin/python benchmarks/tuning.py --heldout             # chosen vs previous
    nice -n 10 .venv/bin/python benchmarks/tuning.py --paper     # paper-faithful sets, held back
    nice -n 10 .venv/bin/python benchmarks/tuning.py --defaults --learner qirl
    .venv/bin/python benchmarks/tuning.py --summarise
    .venv/bin/python benchmarks/tuning.py --record benchmarks/tuning_record.json

The store defaults to ``sqlite:////tmp/uavqirl-tuning/grid.db``; progress goes to ``--log``.
"""

from __future__ import annotations

import argparse
import contextlib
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

import optuna

from references import references  # benchmarks/references.py
from uavqirl.agents import get_algorithm
from uavqirl.agents.training import warm_up
from uavqirl.experiments.sweeps.sweep import random_layouts
from uavqirl.model import objectives
from uavqirl.model.scenarios.scenario import Scenario
from uavqirl.studies.robustness import spread as robustness_spread
from uavqirl.studies.tuning.objective import THRESHOLD, TIE, RunScore
from uavqirl.studies.tuning.objective import best as tuning_best
from uavqirl.studies.tuning.objective import objective as tuning_objective
from uavqirl.studies.tuning.objective import speed as tuning_speed
from uavqirl.studies.tuning.studies import open_storage, quiet_optuna
from uavqirl.studies.tuning.trials import Runs, run_setting

FORMULATIONS = ("paper", "arrive")
LEARNERS = ("qirl", "qlearning-egreedy", "qlearning-boltzmann")
SHARES = {"qirl-grover": "qirl"}  # same hyperparameter specs: tuned once
SEEDS = (0, 1, 2, 3, 4, 5)
EPISODES = 2000
CHECKPOINT_EVERY = 10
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
# One evaluation: a configuration on a layout set, every seed under both formulations, run by
# the tuner's engine (`uavqirl.studies.tuning.trials.run_setting`)
# ---------------------------------------------------------------------------------------------
def run_figures(scenario: Scenario, formulation: str, seed: int,
                checkpoints: list[dict[str, Any]], returns: Any) -> dict[str, Any]:
    """One run's figures: its final quality and both metrics' speed (the record's columns)."""
    ep = [c["episode"] for c in checkpoints]
    q = [c["quality"] for c in checkpoints]
    optimum = references(scenario)[f"return_{formulation}"]
    return {
        "seed": seed, "quality": q[-1], "arrived": bool(checkpoints[-1]["reached"]),
        "greedy_episodes": objectives.greedy_episodes(ep, q, THRESHOLD),
        "greedy_sustained_episodes": objectives.greedy_sustained_episodes(ep, q, THRESHOLD),
        "behaviour_episodes": objectives.behaviour_episodes(returns, optimum, THRESHOLD),
        "behaviour_sustained_episodes": objectives.behaviour_sustained_episodes(
            returns, optimum, THRESHOLD),
    }


def evaluate(learner: str, set_name: str, params: dict[str, Any], seeds: Sequence[int],
             episodes: int) -> list[dict[str, Any]]:
    """The rows (one per layout, in order) of a configuration on a layout set."""
    layouts = layout_set(set_name)
    runs = Runs(layouts, FORMULATIONS, tuple(seeds), episodes, CHECKPOINT_EVERY, 1)
    start = time.perf_counter()
    outcome = run_setting(learner, params, runs, describe=run_figures)
    wall = time.perf_counter() - start
    per = len(FORMULATIONS) * len(seeds)  # the runs are scenario-major, then formulation
    rows = []
    for i, sc in enumerate(layouts):
        mine = outcome.details[i * per:(i + 1) * per]
        row: dict[str, Any] = {"learner": learner, "set": set_name, "layout": i,
                               "scenario": sc.name, "params": params, "episodes": episodes,
                               "seeds": list(seeds), "checkpoint_every": CHECKPOINT_EVERY,
                               "threshold": THRESHOLD, "wall_s": wall / len(layouts)}
        for j, f in enumerate(FORMULATIONS):
            row[f] = mine[j * len(seeds):(j + 1) * len(seeds)]
        rows.append(row)
    return rows


def job_key(learner: str, set_name: str, params: dict[str, Any], seeds: Sequence[int],
            episodes: int) -> str:
    """What identifies an evaluation's rows in the store."""
    return json.dumps([learner, set_name, sorted(params.items()), list(seeds), episodes])


# ---------------------------------------------------------------------------------------------
# Scoring: one rule, used for the choice, the held-back check and the record
# ---------------------------------------------------------------------------------------------
def _median_or_inf(values: Iterable[int | None]) -> float:
    return float(statistics.median(math.inf if v is None else v for v in values))


def run_scores(rows: list[dict[str, Any]]) -> list[RunScore]:
    """The rows' runs as the tuner's objective reads them."""
    return [RunScore(row["scenario"], f, r["seed"], r["quality"], r["greedy_episodes"],
                     r["arrived"]) for row in rows for f in FORMULATIONS for r in row[f]]


def score(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """A configuration's figures over its rows (one per layout, in layout order).

    ``objective`` and ``speed``: the tuner's (`uavqirl.studies.tuning.objective`); per
    formulation the mean of the per-layout medians, the medians over all runs of the four
    convergence figures (+inf where more than half never reach), the share of runs reaching
    each, the share of arriving greedy flights, and the per-layout medians.
    """
    rows = sorted(rows, key=lambda r: r["layout"])
    out: dict[str, Any] = {"layouts": len(rows), "runs": 0}
    for f in FORMULATIONS:
        runs = [r for row in rows for r in row[f]]
        per_layout = [float(statistics.median(r["quality"] for r in row[f])) for row in rows]
        out["runs"] += len(runs)
        figures: dict[str, Any] = {"quality": statistics.fmean(per_layout),
                                   "per_layout_quality": per_layout,
                                   "arrived": sum(r["arrived"] for r in runs) / len(runs)}
        for key in ("greedy_episodes", "greedy_sustained_episodes", "behaviour_episodes",
                    "behaviour_sustained_episodes"):
            figures[key] = _median_or_inf(r[key] for r in runs)
            figures[f"{key}_reached"] = sum(r[key] is not None for r in runs) / len(runs)
        out[f] = figures
    scores = run_scores(rows)
    out["objective"] = tuning_objective(scores)
    out["speed"] = tuning_speed(scores)
    return out


def best(scores: Sequence[dict[str, Any]]) -> int:
    """The index of the winner by the tuner's tie rule (`uavqirl.studies.tuning.objective`)."""
    return tuning_best([(s["objective"], s["speed"]) for s in scores])


# ---------------------------------------------------------------------------------------------
# Running: the grid is an Optuna study per learner with a grid sampler; the other evaluations
# (held back, paper-faithful, the current defaults) are kept in the same storage
# ---------------------------------------------------------------------------------------------
def grid_name(learner: str) -> str:
    return f"grid/{learner}"


def _open(storage: str, learner: str, create: bool) -> optuna.Study:
    space = {k: list(v) for k, v in search_space(learner).items()}
    sampler = optuna.samplers.GridSampler(space, seed=0)
    with quiet_optuna():
        if create:
            return optuna.create_study(study_name=grid_name(learner),
                                       storage=open_storage(storage), sampler=sampler,
                                       direction="maximize", load_if_exists=True)
        return optuna.load_study(study_name=grid_name(learner), storage=open_storage(storage),
                                 sampler=sampler)


def grid_worker(job: tuple[str, str, tuple[int, ...], int]) -> str:
    """A worker process: one learner's grid study, its grid sampler's points one by one.

    One process per study (the grid sampler takes the points not yet visited; a point a killed
    run left running is failed by its heartbeat and run again).
    """
    storage, learner, seeds, episodes = job
    warm_up()
    study = _open(storage, learner, create=True)
    keys = list(search_space(learner))
    configs = {tuple(c[k] for k in keys): c for c in configurations(learner, episodes)}

    def objective(trial: optuna.Trial) -> float:
        point = tuple(trial.suggest_categorical(k, list(v))
                      for k, v in search_space(learner).items())
        rows = evaluate(learner, "train", configs[point], seeds, episodes)
        trial.set_user_attr("rows", rows)
        return float(score(rows)["objective"])

    with quiet_optuna():
        done = sum(t.state == optuna.trial.TrialState.COMPLETE for t in study.trials)
        if done < N_CONFIGURATIONS:
            study.optimize(objective, n_trials=N_CONFIGURATIONS - done)
    return learner


def run_grid(storage: str, learners: Sequence[str], seeds: tuple[int, ...], episodes: int,
             processes: int, say: Any) -> None:
    """Every learner's 27 configurations on the training layouts, a process per learner."""
    say(f"# {time.strftime('%Y-%m-%d %H:%M:%S')} grids of {', '.join(learners)}, "
        f"{min(processes, len(learners))} processes")
    start = time.perf_counter()
    jobs = [(storage, learner, seeds, episodes) for learner in learners]
    for learner in learners:
        _open(storage, learner, create=True)  # made here: the workers do not race to make it
    if processes > 1:
        with mp.get_context("spawn").Pool(min(processes, len(learners))) as pool:
            for name in pool.imap_unordered(grid_worker, jobs):
                say(f"  {name} done, {time.perf_counter() - start:.0f} s")
    else:
        for job in jobs:
            say(f"  {grid_worker(job)} done, {time.perf_counter() - start:.0f} s")


def _evaluation(job: tuple[str, str, dict[str, Any], tuple[int, ...], int]
                ) -> tuple[str, list[dict[str, Any]]]:
    learner, set_name, params, seeds, episodes = job
    warm_up()
    return job_key(learner, set_name, params, seeds, episodes), evaluate(
        learner, set_name, params, seeds, episodes)


def run_evaluations(storage: str, jobs: list[tuple[str, str, dict[str, Any], tuple[int, ...],
                                                  int]], processes: int, say: Any) -> None:
    """Evaluations outside the grid, kept as user attributes of the learner's study."""
    todo = []
    for job in jobs:
        study = _open(storage, job[0], create=True)
        if f"rows:{job_key(*job)}" not in study.user_attrs:
            todo.append(job)
    say(f"# {time.strftime('%Y-%m-%d %H:%M:%S')} {len(todo)} evaluations to run "
        f"({len(jobs) - len(todo)} already done), {processes} processes")
    ctx = mp.get_context("spawn")
    with ctx.Pool(processes) if processes > 1 else contextlib.nullcontext() as pool:
        results = pool.imap_unordered(_evaluation, todo) if pool else map(_evaluation, todo)
        for key, rows in results:
            learner = rows[0]["learner"]
            with quiet_optuna():
                _open(storage, learner, create=True).set_user_attr(f"rows:{key}", rows)


def read_rows(storage: str) -> list[dict[str, Any]]:
    """Every finished evaluation's rows in the store (none for a learner not started).

    A grid point two workers happened to run both is read once (the first trial's rows).
    """
    out: list[dict[str, Any]] = []
    for learner in LEARNERS:
        try:
            study = _open(storage, learner, create=False)
        except KeyError:
            continue
        with quiet_optuna():
            for t in study.get_trials(deepcopy=False,
                                      states=(optuna.trial.TrialState.COMPLETE,)):
                out.extend(t.user_attrs["rows"])
            for key, rows in study.user_attrs.items():
                if key.startswith("rows:"):
                    out.extend(rows)
    seen: dict[tuple[str, int], dict[str, Any]] = {}
    for row in out:
        key = (job_key(row["learner"], row["set"], row["params"], row["seeds"],
                       row["episodes"]), row["layout"])
        seen.setdefault(key, row)
    return list(seen.values())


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
    parser.add_argument("--storage", default="sqlite:////tmp/uavqirl-tuning/grid.db",
                        help="the Optuna storage of the grid's studies (any RDB URL)")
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
    log = Path(args.log)
    log.parent.mkdir(parents=True, exist_ok=True)
    if args.storage.startswith("sqlite:///"):
        Path(args.storage.removeprefix("sqlite:///")).parent.mkdir(parents=True, exist_ok=True)
    storage = args.storage

    def say(msg: str) -> None:
        with log.open("a", encoding="utf-8") as fh:
            fh.write(msg + "\n")
        print(msg, flush=True)

    if args.grid:
        run_grid(storage, learners, seeds, args.episodes, args.processes, say)
    if args.heldout:
        rows = read_rows(storage)
        jobs = []
        for name in learners:
            configs, _, chosen = chosen_of(rows, name, args.episodes, seeds)
            for c in {json.dumps(sorted(p.items())): p for p in
                      (configs[chosen], previous_defaults(name, args.episodes))}.values():
                jobs.append((name, "heldout", c, seeds, args.episodes))
        run_evaluations(storage, jobs, args.processes, say)
    if args.paper:
        run_evaluations(storage, [(name, "heldout", paper_faithful(name, args.episodes), seeds,
                                   args.episodes) for name in learners], args.processes, say)
    if args.defaults:
        jobs = []
        for name in learners:
            cls = get_algorithm(name)
            anneals = any(h.name == "anneal_episodes" for h in cls.hyperparameters)
            current = cls.resolve_hyperparameters(
                {"anneal_episodes": args.episodes} if anneals else None)
            jobs.append((name, args.layouts, current, seeds, args.episodes))
        run_evaluations(storage, jobs, args.processes, say)
    if args.summarise:
        rows = read_rows(storage)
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
        record = build_record(read_rows(storage), args.episodes, seeds)
        Path(args.record).write_text(json.dumps(record, indent=1) + "\n", encoding="utf-8")
        say(f"# record written to {args.record}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
