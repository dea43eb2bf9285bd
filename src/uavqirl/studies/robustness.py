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

from pathlib import Path

# The design, re-exported: the study's constants and grids are read through this module too.
from uavqirl.studies.robustness_design import (
    ANNEAL,
    BASELINES,
    BOOTSTRAP_RESAMPLES,
    BOOTSTRAP_SEED,
    EPISODES,
    EXPLORATION,
    GAMMAS,
    GROVER,
    LAYOUT_BASE,
    LAYOUT_SEED,
    LAYOUT_USERS,
    LAYOUTS,
    LEARNING_RATE,
    MIN_LAYOUTS,
    PLATEAU_MIN_SHARE,
    PLATEAU_TOLERANCE,
    POINTS,
    QIRL,
    QUICK_EPISODES,
    QUICK_LAYOUTS,
    QUICK_POINTS,
    SPREAD_FACTOR,
    Domain,
    axis,
    centre,
    domain,
    spread,
    study_definition,
)

__all__ = [
    "ANNEAL",
    "BASELINES",
    "BOOTSTRAP_RESAMPLES",
    "BOOTSTRAP_SEED",
    "EPISODES",
    "EXPLORATION",
    "GAMMAS",
    "GROVER",
    "LAYOUTS",
    "LAYOUT_BASE",
    "LAYOUT_SEED",
    "LAYOUT_USERS",
    "LEARNING_RATE",
    "MIN_LAYOUTS",
    "PLATEAU_MIN_SHARE",
    "PLATEAU_TOLERANCE",
    "POINTS",
    "QIRL",
    "QUICK_EPISODES",
    "QUICK_LAYOUTS",
    "QUICK_POINTS",
    "SPREAD_FACTOR",
    "Domain",
    "axis",
    "centre",
    "domain",
    "run_study",
    "spread",
    "study_definition",
]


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
