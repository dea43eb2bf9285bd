"""The built-in robustness study of the paper's central claim (`uavqirl sweep --study robustness`).

Claim (paper, Remark 3 and Section V): QiRL balances exploration and exploitation by itself,
"in which no tuned exploration parameter is necessary", while epsilon-greedy and Boltzmann
Q-learning depend on theirs.

**Grids of equal spread.** Each learner's exploration parameter (`EXPLORATION`: QiRL ``k``,
epsilon-greedy ``epsilon_final``, Boltzmann ``tau_initial``) and its learning rate ``alpha``
each take `POINTS` (5) values around the learner's default, read from its specs
(``get_algorithm(name).hyperparameters``: a changed default moves the grid), by one rule
(`spread`): a parameter on (0, inf) is log-spaced from default / 10 to default x 10; one on
(0, 1) is logit-spaced, its odds p / (1 - p) log-spaced from odds(default) / 10 to
odds(default) x 10 and mapped back into the open interval. The middle point is the default. The
heat-map grid is exploration x alpha (25 settings per learner); besides it, gamma in `GAMMAS`
(0.95, 0.99, 1) for every learner at the defaults of the rest, and for the baselines a second
annealing length, ``anneal_episodes`` = half the run, at the defaults (the heat-map and gamma
settings anneal over the whole run). Every setting runs on the same `LAYOUTS` random layouts of
`LAYOUT_USERS` users (one seed per layout: the layouts are the replicates), under both
formulations. The Grover form of QiRL (`qirl-grover`) shares QiRL's specs and, given the same
seed, runs identically until an update is clipped: it runs in a reduced form only, QiRL's
exploration axis at the default alpha, to show where the two forms part; it is not in the rule.
Every run is an ordinary sweep run (docs/sweep.md): the study is durable, resumable, on either
backend; quality and the convergence figures are docs/design.md's.

**Sensitivity** (`uavqirl.studies.robustness_analysis`), per formulation and learner, over the
heat-map grid: each setting's median quality over the layouts; the **spread** is the best
setting's median minus the worst's; the **plateau** is the share of settings whose median is
within `PLATEAU_TOLERANCE` (0.05) of the best.

**The rule** (`uavqirl.studies.robustness_analysis.sensitivity_verdict`), per formulation, with
QiRL's spread s_Q and plateau w_Q, each baseline's s_B and w_B, the differences
d_s = s_B - s_Q and d_w = w_Q - w_B (positive: QiRL is the less sensitive), and their one-sided
95 % bounds from `BOOTSTRAP_RESAMPLES` paired bootstrap resamples of the layouts (the same
layouts drawn for every learner and setting):

- **supported** where, against every baseline, d_s > 0 and d_w > 0 with both lower 95 % bounds
  above 0, and QiRL's plateau covers at least `PLATEAU_MIN_SHARE` (half) of its grid;
- else **contradicted** where, against some baseline, d_s < 0 and d_w < 0 with both upper
  95 % bounds below 0 (QiRL significantly the more sensitive by both measures);
- else **not supported** where, against some baseline, d_s <= 0 or d_w <= 0, or QiRL's plateau
  covers less than half its grid;
- else **inconclusive** (the measures favour QiRL, but not beyond the resampling noise), and
  wherever QiRL or both baselines are missing, a grid has fewer than two settings, or there are
  fewer than `MIN_LAYOUTS` (3) layouts.

**Behaviour verdicts at two annealing lengths**: QiRL at its defaults against each baseline at
its defaults, annealed over the whole run and over half of it, on ``behaviour_episodes`` and
``behaviour_sustained_episodes`` (the layouts as replicates), by the speed rule
(`uavqirl.reporting.judgement.claims.speed_verdict`): C1 against epsilon-greedy (ratio <= 0.5), C2
against
Boltzmann (ratio < 1).

Outputs, in ``OUT/report/``: ``robustness.md``, a self-contained ``robustness.html`` and the
figure ``robustness.png`` / ``.svg`` (one heat-map per learner and formulation).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Literal

import numpy as np

from uavqirl.agents import get_algorithm
from uavqirl.agents.base import Hyperparameter
from uavqirl.experiments.runs import DEFAULT_CHECKPOINT_EVERY, DEFAULT_THRESHOLD

__all__ = [
    "ANNEAL", "BASELINES", "BOOTSTRAP_RESAMPLES", "BOOTSTRAP_SEED", "EPISODES", "EXPLORATION",
    "GAMMAS", "GROVER", "LAYOUTS", "LAYOUT_BASE", "LAYOUT_SEED", "LAYOUT_USERS", "LEARNING_RATE",
    "MIN_LAYOUTS", "PLATEAU_MIN_SHARE", "PLATEAU_TOLERANCE", "POINTS", "QIRL",
    "QUICK_EPISODES", "QUICK_LAYOUTS", "QUICK_POINTS", "SPREAD_FACTOR", "Domain", "axis",
    "centre", "domain", "run_study", "spread", "study_definition",
]

QIRL = "qirl"
GROVER = "qirl-grover"
BASELINES = ("qlearning-egreedy", "qlearning-boltzmann")
EXPLORATION = {QIRL: "k", GROVER: "k", "qlearning-egreedy": "epsilon_final",
               "qlearning-boltzmann": "tau_initial"}
"""Each learner's exploration parameter: the first axis of its heat-map."""
LEARNING_RATE = "alpha"
"""The second axis of every heat-map."""
ANNEAL = "anneal_episodes"
"""The baselines' annealing length (episodes)."""
GAMMAS = (0.95, 0.99, 1.0)
"""The discount factors every learner runs with, at the defaults of the rest."""

SPREAD_FACTOR = 10.0
"""The grids reach this factor either side of the default (in odds on (0, 1))."""
POINTS, QUICK_POINTS = 5, 3
"""Points per heat-map axis (odd: the middle one is the default)."""
LAYOUTS, QUICK_LAYOUTS = 30, 3
LAYOUT_USERS = 5
LAYOUT_SEED = 2026
LAYOUT_BASE = "paper-env1"
EPISODES, QUICK_EPISODES = 2000, 200

PLATEAU_TOLERANCE = 0.05
"""A setting is on the plateau where its median quality is within this of the best's."""
PLATEAU_MIN_SHARE = 0.5
"""Supported needs QiRL's plateau to cover at least this share of its grid."""
MIN_LAYOUTS = 3
"""Fewer layouts than this: inconclusive."""
BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 2026
"""The paired bootstrap of the layouts (its own seeded stream: the same bounds every time)."""

Domain = Literal["positive", "unit"]


def domain(spec: Hyperparameter) -> Domain:
    """Where a float hyperparameter lives: ``"positive"`` for (0, inf), ``"unit"`` for (0, 1).

    Read from its spec's bounds: low 0 and no upper bound is (0, inf); low 0 and high 1 is
    (0, 1) (the bounds themselves are never grid points, whether the spec allows them or not).
    Any other spec raises ValueError.
    """
    if spec.kind == "float" and spec.low == 0.0:
        if spec.high is None:
            return "positive"
        if spec.high == 1.0:
            return "unit"
    raise ValueError(f"hyperparameter {spec.name}: {spec.allowed()}: no equal-spread grid "
                     "(only (0, inf) and (0, 1) have one)")


def spread(default: float, where: Domain, points: int = POINTS,
           factor: float = SPREAD_FACTOR) -> tuple[float, ...]:
    """``points`` values of equal spread around ``default``, the middle one ``default`` itself.

    On ``"positive"`` (0, inf): log-spaced from default / factor to default x factor. On
    ``"unit"`` (0, 1): logit-spaced, the odds o = p / (1 - p) log-spaced from o / factor to
    o x factor and mapped back by p = o / (1 + o), so every point lies inside (0, 1).
    """
    if points < 1 or points % 2 == 0:
        raise ValueError(f"points = {points}: must be an odd number >= 1 (the middle one is the "
                         "default)")
    if not factor > 1.0 or not math.isfinite(factor):
        raise ValueError(f"factor = {factor}: must be a finite number > 1")
    upper = math.inf if where == "positive" else 1.0
    if not 0.0 < default < upper:
        raise ValueError(f"default = {default}: must lie in (0, {upper:g}) for a "
                         f"{where} grid")
    exponents = np.linspace(-1.0, 1.0, points)
    if where == "positive":
        values = [default * factor ** t for t in exponents]
    else:
        odds = default / (1.0 - default)
        values = [o / (1.0 + o) for o in (odds * factor ** t for t in exponents)]
    values[points // 2] = default
    return tuple(float(v) for v in values)


def _spec(algorithm: str, name: str) -> Hyperparameter:
    for spec in get_algorithm(algorithm).hyperparameters:
        if spec.name == name:
            return spec
    raise ValueError(f"{algorithm}: no hyperparameter {name}")


def axis(algorithm: str, name: str, points: int = POINTS) -> tuple[float, ...]:
    """The grid of hyperparameter ``name`` of ``algorithm``: `spread` around its spec default."""
    spec = _spec(algorithm, name)
    return spread(float(spec.default), domain(spec), points)


def centre(algorithm: str, episodes: int) -> dict[str, Any]:
    """The study's default setting of ``algorithm``: every spec default, complete.

    A learner with an annealing length anneals over the whole run (``anneal_episodes`` =
    ``episodes``), as `uavqirl reproduce` does.
    """
    out: dict[str, Any] = {s.name: s.default for s in get_algorithm(algorithm).hyperparameters}
    if ANNEAL in out:
        out[ANNEAL] = episodes
    return out


def study_definition(quick: bool = False) -> dict[str, Any]:
    """The study as a sweep mapping (docs/sweep.md): the same machinery runs it.

    Per learner of the rule: the heat-map grid (exploration x alpha), gamma in `GAMMAS`, and
    for the baselines the half-run annealing length; QiRL's Grover form along QiRL's
    exploration axis (``--quick``: at its default only). Settings that coincide run once.
    """
    episodes = QUICK_EPISODES if quick else EPISODES
    points = QUICK_POINTS if quick else POINTS
    algorithms: list[dict[str, Any]] = []
    for name in (QIRL, *BASELINES):
        base = {ANNEAL: [episodes]} if ANNEAL in centre(name, episodes) else {}
        explore = EXPLORATION[name]
        algorithms.append({"name": name, "grid": {
            explore: list(axis(name, explore, points)),
            LEARNING_RATE: list(axis(name, LEARNING_RATE, points)), **base}})
        algorithms.append({"name": name, "grid": {"gamma": list(GAMMAS), **base}})
        if base:
            algorithms.append({"name": name, "grid": {ANNEAL: [episodes // 2]}})
    grover = axis(GROVER, EXPLORATION[GROVER], points)
    algorithms.append({"name": GROVER, "grid": {
        EXPLORATION[GROVER]: [grover[points // 2]] if quick else list(grover)}})
    return {"sweep": {
        "episodes": episodes,
        "seeds": 1,
        "formulations": ["paper", "arrive"],
        "scenarios": [{"random": QUICK_LAYOUTS if quick else LAYOUTS, "users": LAYOUT_USERS,
                       "seed": LAYOUT_SEED, "base": LAYOUT_BASE}],
        "checkpoint_every": DEFAULT_CHECKPOINT_EVERY,
        "threshold": DEFAULT_THRESHOLD,
        "algorithm": algorithms,
    }}


def run_study(name: str, out: str | Path, *, quick: bool = False, backend: str = "local",
              address: str | None = None, workers: int | None = None, resume: bool = False,
              progress: bool = True) -> str:
    """Run the study into ``out``, then write its figure and report; return a summary text.

    The summary has one line per formulation with its verdict, and the report's paths.
    """
    from uavqirl.experiments.sweeps.sweep import parse_sweep, results, run_specs, sweep_spec_info
    from uavqirl.studies.robustness_analysis import analyse
    from uavqirl.studies.robustness_report import write_report

    if name != "robustness":
        raise ValueError(f"--study {name}: the only built-in study is 'robustness'")
    definition = study_definition(quick)
    sweep = parse_sweep(definition, source=f"study:robustness{'-quick' * quick}")
    summary = run_specs(sweep.runs(), out, sweep_spec_info(sweep), backend=backend,
                        address=address, workers=workers, resume=resume, progress=progress)
    rows = results(out)
    analysis = analyse(rows, episodes=sweep.episodes, threshold=sweep.threshold)
    md_path, html_path = write_report(analysis, Path(out) / "report", definition)
    lines = [f"{summary.total} runs ({summary.ran} run now, {summary.skipped} already done) "
             f"in {summary.wall_s:.1f} s"]
    for form, v in analysis["verdicts"].items():
        lines.append(f"{form}: claim {v['verdict']} ({v['reason']})")
    lines += [f"report: {md_path}", f"        {html_path}"]
    return "\n".join(lines) + "\n"
