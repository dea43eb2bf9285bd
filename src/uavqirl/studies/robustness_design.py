"""The robustness study's design: its grids, their spacing rule, its constants and its sweep.

What the study runs and judges by (`uavqirl.studies.robustness` says what the study is and
runs it): the hyperparameters it varies, each axis spread around the default on the scale its
range calls for (`domain`, `spread`, `axis`), the default each learner is centred on
(`centre`), the random layouts, the plateau and sensitivity constants, and the sweep file it
amounts to (`study_definition`). The analysis (`uavqirl.studies.robustness_analysis`) and the
report (`uavqirl.studies.robustness_report`) read these.
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np

from uavqirl.agents import get_algorithm
from uavqirl.agents.base import Hyperparameter
from uavqirl.agents.hyperparameters import scale_of
from uavqirl.experiments.runs import DEFAULT_CHECKPOINT_EVERY, DEFAULT_THRESHOLD

__all__ = [
    "ANNEAL", "BASELINES", "BOOTSTRAP_RESAMPLES", "BOOTSTRAP_SEED", "EPISODES", "EXPLORATION",
    "GAMMAS", "GROVER", "LAYOUTS", "LAYOUT_BASE", "LAYOUT_SEED", "LAYOUT_USERS", "LEARNING_RATE",
    "MIN_LAYOUTS", "PLATEAU_MIN_SHARE", "PLATEAU_TOLERANCE", "POINTS", "QIRL",
    "QUICK_EPISODES", "QUICK_LAYOUTS", "QUICK_POINTS", "SPREAD_FACTOR", "Domain", "axis",
    "centre", "domain", "spread", "study_definition",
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
    scale = scale_of(spec) if spec.kind == "float" else None
    if scale == "log":
        return "positive"
    if scale == "logit":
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
