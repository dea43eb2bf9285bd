"""The built-in robustness study of the paper's central claim (`uavqirl sweep --study robustness`).

Claim (paper, Remark 3 and Section V): QiRL balances exploration and exploitation by itself,
without a tuned exploration parameter, while epsilon-greedy and Boltzmann Q-learning depend on
theirs.

Test: every learner across a grid of its hyperparameters, the learning rate alpha included
(QiRL and its Grover form: alpha x k; epsilon-greedy: alpha x epsilon_final x its schedule;
Boltzmann: alpha x tau_initial x its schedule; 12 settings each), each setting on the same
`LAYOUTS` random layouts of `LAYOUT_USERS` users (one seed per layout: the layouts are the
replicates), under both formulations. Every run is an ordinary sweep run (docs/sweep.md), so the
study is durable, resumable and runs on either backend; quality and episodes to threshold are
docs/design.md's.

The rule, for each formulation (`verdict`): each setting of a learner gets the median quality
over the layouts; the learner's **sensitivity** is its best setting's median minus its worst
setting's. With s_Q QiRL's sensitivity, s_B each baseline's, w_Q and w_B the worst settings'
medians:

- **not supported** where s_Q >= the smallest s_B, or s_Q > `REFUTE_MIN_SENSITIVITY` (0.10):
  QiRL depends on its parameters as much as a baseline does, or by much in absolute terms;
- **supported** where s_Q <= `SUPPORT_MAX_SENSITIVITY` (0.05), s_Q < s_B / 2 for each baseline,
  and w_Q >= w_B for each baseline (untuned, QiRL is no worse than an untuned baseline);
- **inconclusive** otherwise, and where QiRL or both baselines are missing or a learner has
  fewer than two settings.

Outputs, in ``OUT/report/``: ``robustness.md``, a self-contained ``robustness.html`` and the
figure ``robustness.png`` / ``.svg`` (quality and episodes to threshold per setting).
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from uavqirl.experiments.runs import DEFAULT_CHECKPOINT_EVERY, DEFAULT_THRESHOLD

SUPPORT_MAX_SENSITIVITY = 0.05
REFUTE_MIN_SENSITIVITY = 0.10
SUPPORTED, NOT_SUPPORTED, INCONCLUSIVE = "supported", "not supported", "inconclusive"

QIRL = "qirl"
BASELINES = ("qlearning-egreedy", "qlearning-boltzmann")
LAYOUTS = 50
LAYOUT_USERS = 5
LAYOUT_SEED = 2026
LAYOUT_BASE = "paper-env1"
EPISODES, QUICK_EPISODES = 2000, 300

FULL_GRIDS: dict[str, dict[str, list[Any]]] = {
    "qirl": {"alpha": [0.0005, 0.005, 0.05], "k": [0.001, 0.01, 0.1, 1.0]},
    "qirl-grover": {"alpha": [0.0005, 0.005, 0.05], "k": [0.001, 0.01, 0.1, 1.0]},
    "qlearning-egreedy": {"alpha": [0.1, 0.5, 0.9], "epsilon_final": [0.01, 0.3],
                          "schedule": ["linear", "exponential"]},
    "qlearning-boltzmann": {"alpha": [0.1, 0.5, 0.9], "tau_initial": [0.1, 10.0],
                            "schedule": ["linear", "exponential"]},
}
"""The full study's grids (12 settings per learner), each around the learner's tuned defaults
(docs/learners.md: QiRL alpha 0.0005 and k 0.01; epsilon-greedy alpha 0.5 and epsilon 1 ->
0.3; Boltzmann alpha 0.5 and tau 10 -> 0.01), a decade or more to either side of its
exploration parameter; the rest at their defaults. The baselines' exploration anneals over
the whole run (``anneal_episodes`` = the episodes)."""
QUICK_GRIDS: dict[str, dict[str, list[Any]]] = {
    "qirl": {"k": [0.001, 0.1]},
    "qirl-grover": {"k": [0.01]},
    "qlearning-egreedy": {"epsilon_final": [0.001, 0.05]},
    "qlearning-boltzmann": {"tau_initial": [0.1, 10.0]},
}
"""``--quick``: two settings per learner of the rule (one for the Grover form), fewer episodes,
the same layouts."""


def study_definition(quick: bool = False) -> dict[str, Any]:
    """The study as a sweep mapping (docs/sweep.md): the same machinery runs it."""
    episodes = QUICK_EPISODES if quick else EPISODES
    algorithms = []
    for name, grid in (QUICK_GRIDS if quick else FULL_GRIDS).items():
        grid = dict(grid)
        if name in BASELINES:
            grid["anneal_episodes"] = [episodes]
        algorithms.append({"name": name, "grid": grid})
    return {"sweep": {
        "episodes": episodes,
        "seeds": 1,
        "formulations": ["paper", "arrive"],
        "scenarios": [{"random": LAYOUTS, "users": LAYOUT_USERS, "seed": LAYOUT_SEED,
                       "base": LAYOUT_BASE}],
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
    from uavqirl.experiments.sweep import parse_sweep, results, run_specs, sweep_spec_info

    if name != "robustness":
        raise ValueError(f"--study {name}: the only built-in study is 'robustness'")
    definition = study_definition(quick)
    sweep = parse_sweep(definition, source=f"study:robustness{'-quick' * quick}")
    summary = run_specs(sweep.runs(), out, sweep_spec_info(sweep), backend=backend,
                        address=address, workers=workers, resume=resume, progress=progress)
    rows = results(out)
    analysis = analyse(rows, threshold=sweep.threshold)
    md_path, html_path = write_report(analysis, rows, Path(out) / "report", definition)
    lines = [f"{summary.total} runs ({summary.ran} run now, {summary.skipped} already done) "
             f"in {summary.wall_s:.1f} s"]
    for form, v in analysis["verdicts"].items():
        lines.append(f"{form}: claim {v['verdict']} ({v['reason']})")
    lines += [f"report: {md_path}", f"        {html_path}"]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------------------------
# Analysis
# ---------------------------------------------------------------------------------------------
def _key(value: Any) -> str:
    return repr(value)


def _setting_label(hp: Mapping[str, Any], grid_keys: Sequence[str]) -> str:
    return ", ".join(f"{k}={hp[k]}" for k in grid_keys) or "defaults"


def _quartiles(values: Sequence[float]) -> tuple[float, float, float]:
    q25, q50, q75 = np.percentile(np.asarray(values, dtype=float), [25, 50, 75])
    return float(q25), float(q50), float(q75)


def analyse(rows: Sequence[Mapping[str, Any]], threshold: float = DEFAULT_THRESHOLD
            ) -> dict[str, Any]:
    """The study's numbers: quality and episodes to threshold per setting, and the verdicts.

    Per formulation, algorithm and setting: the distribution of quality and of episodes to
    threshold over the layouts; per learner its sensitivity; per formulation the verdict.

    ``rows`` are `uavqirl.experiments.sweep.results` rows. A setting is labelled by the
    hyperparameters that vary among the algorithm's runs. Returns ``{"table": {formulation:
    {algorithm: {"settings": {label: stats}, "best", "worst", "sensitivity"}}}, "verdicts":
    {formulation: verdict(...)}, "threshold", "runs", "layouts"}``.
    """
    varying: dict[str, list[str]] = {}
    for alg in sorted({r["algorithm"] for r in rows}):
        mine = [r["hyperparameters"] for r in rows if r["algorithm"] == alg]
        varying[alg] = [k for k in mine[0] if len({_key(h.get(k)) for h in mine}) > 1]
    by: dict[tuple[str, str], dict[str, list[Mapping[str, Any]]]] = {}
    for r in rows:
        label = _setting_label(r["hyperparameters"], varying[r["algorithm"]])
        by.setdefault((r["formulation"], r["algorithm"]), {}).setdefault(label, []).append(r)
    table: dict[str, dict[str, Any]] = {}
    for (form, alg), settings in sorted(by.items()):
        entry: dict[str, Any] = {"settings": {}}
        for label, runs in sorted(settings.items()):
            q = [float(x["quality"]) for x in runs]
            reached = [int(x["episodes_to_threshold"]) for x in runs
                       if x["episodes_to_threshold"] is not None]
            q25, q50, q75 = _quartiles(q)
            e25, e50, e75 = _quartiles(reached) if reached else (None, None, None)
            entry["settings"][label] = {
                "runs": len(runs), "quality": q, "median": q50, "q25": q25, "q75": q75,
                "min": min(q), "max": max(q), "episodes_to_threshold": reached,
                "reach_share": len(reached) / len(runs),
                "e2t_median": e50, "e2t_q25": e25, "e2t_q75": e75,
                "arrive_share": float(np.mean([x["reached_destination"] for x in runs])),
            }
        medians = [s["median"] for s in entry["settings"].values()]
        entry["best"], entry["worst"] = max(medians), min(medians)
        entry["sensitivity"] = entry["best"] - entry["worst"]
        table.setdefault(form, {})[alg] = entry
    return {"table": table, "verdicts": {form: verdict(algs) for form, algs in table.items()},
            "threshold": threshold, "runs": len(rows),
            "layouts": len({r["scenario"] for r in rows})}


def verdict(algs: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """The module docstring's rule, for one formulation.

    ``algs`` maps algorithm names to `analyse` entries (``sensitivity``, ``worst``,
    ``settings``). Returns ``{"verdict": SUPPORTED | NOT_SUPPORTED | INCONCLUSIVE, "reason":
    one line with the numbers the rule compared}``.
    """
    baselines = [a for a in BASELINES if a in algs]
    if QIRL not in algs or not baselines:
        return {"verdict": INCONCLUSIVE, "reason": "QiRL or both baselines missing"}
    few = [a for a in (QIRL, *baselines) if len(algs[a]["settings"]) < 2]
    if few:
        return {"verdict": INCONCLUSIVE,
                "reason": f"fewer than two settings for {', '.join(few)}: no sensitivity"}
    s_q, w_q = float(algs[QIRL]["sensitivity"]), float(algs[QIRL]["worst"])
    s_b = {a: float(algs[a]["sensitivity"]) for a in baselines}
    w_b = {a: float(algs[a]["worst"]) for a in baselines}
    numbers = (f"sensitivity QiRL {s_q:.3f}, "
               + ", ".join(f"{a} {v:.3f}" for a, v in s_b.items())
               + f"; worst-setting median QiRL {w_q:.3f}, "
               + ", ".join(f"{a} {v:.3f}" for a, v in w_b.items()))
    smallest = min(s_b, key=lambda a: s_b[a])
    if s_q >= s_b[smallest]:
        why = f"QiRL's sensitivity is at least {smallest}'s"
        return {"verdict": NOT_SUPPORTED, "reason": f"{why}: {numbers}"}
    if s_q > REFUTE_MIN_SENSITIVITY:
        why = f"QiRL's sensitivity is above {REFUTE_MIN_SENSITIVITY}"
        return {"verdict": NOT_SUPPORTED, "reason": f"{why}: {numbers}"}
    failed = []
    if s_q > SUPPORT_MAX_SENSITIVITY:
        failed.append(f"QiRL's sensitivity is above {SUPPORT_MAX_SENSITIVITY}")
    failed += [f"not below half of {a}'s" for a in baselines if not s_q < s_b[a] / 2]
    failed += [f"QiRL's worst setting is below {a}'s worst" for a in baselines
               if not w_q >= w_b[a]]
    if failed:
        return {"verdict": INCONCLUSIVE, "reason": f"{'; '.join(failed)}: {numbers}"}
    return {"verdict": SUPPORTED, "reason": f"every condition holds: {numbers}"}


# ---------------------------------------------------------------------------------------------
# Figure and report
# ---------------------------------------------------------------------------------------------
def figure(analysis: Mapping[str, Any]) -> Any:
    """Box plots per setting, one column per formulation.

    Quality over the layouts (top row) and episodes to threshold among the runs that reach it
    (bottom row; the share of runs that do is written beside each box).
    """
    from matplotlib.figure import Figure

    from uavqirl.reporting.style import algorithm_colour, algorithm_label

    forms = sorted(analysis["table"])
    settings: list[tuple[str, str]] = []  # (algorithm, label), the same rows in every column
    for form in forms:
        for alg, entry in analysis["table"][form].items():
            settings += [(alg, label) for label in entry["settings"]
                         if (alg, label) not in settings]
    names = [f"{algorithm_label(a)}: {label}" for a, label in settings]
    fig = Figure(figsize=(7.16, 1.5 + 0.36 * max(1, len(settings))), layout="constrained")
    axes = fig.subplots(2, max(1, len(forms)), squeeze=False, sharey=True)
    ticks = list(range(1, len(settings) + 1))
    for col, form in enumerate(forms):
        stats = [analysis["table"][form].get(a, {"settings": {}})["settings"].get(label)
                 for a, label in settings]
        for row, ax in enumerate(axes[:, col]):
            if row == 0:
                data = [s["quality"] if s else [np.nan] for s in stats]
                ax.set_xlim(-0.03, 1.03)
                ax.set_xlabel("quality", fontsize=7)
            else:
                data = [s["episodes_to_threshold"] if s and s["episodes_to_threshold"]
                        else [np.nan] for s in stats]
                ax.set_xlabel(f"episodes to quality >= {analysis['threshold']:g}",
                              fontsize=7)
                if col:
                    ax.sharex(axes[1, 0])
                for y, s in zip(ticks, stats, strict=True):
                    if s:
                        ax.annotate(f"{s['reach_share'] * 100:.0f} %", (1.0, y),
                                    xycoords=("axes fraction", "data"), xytext=(2, 0),
                                    textcoords="offset points", va="center", fontsize=6)
            bp = ax.boxplot(data, orientation="horizontal", patch_artist=True, widths=0.6,
                            flierprops={"markersize": 2},
                            medianprops={"color": "black", "linewidth": 1})
            for patch, (alg, _) in zip(bp["boxes"], settings, strict=True):
                patch.set_facecolor(algorithm_colour(alg))
                patch.set_alpha(0.7)
            ax.set_yticks(ticks, names, fontsize=7)
            ax.tick_params(labelsize=7)
            ax.grid(axis="x", alpha=0.3)
            ax.set_title(f"formulation {form}", fontsize=8)
    axes[0, 0].invert_yaxis()  # the first setting on top (the y axes are shared)
    return fig


def _num(v: float | None, digits: int = 3) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def _int(v: float | None) -> str:
    return "-" if v is None else f"{v:.0f}"


def write_report(analysis: Mapping[str, Any], rows: Sequence[Mapping[str, Any]], out: Path,
                 definition: Mapping[str, Any] | None = None) -> tuple[Path, Path]:
    """Write ``robustness.md``, a self-contained ``robustness.html`` and the figure in ``out``.

    The figure is ``robustness.png`` and ``.svg``; returns the two reports' paths.

    ``definition`` (the study's sweep mapping) adds its episodes and grids to the report.
    """
    from uavqirl.experiments.store import atomic_write_text
    from uavqirl.reporting.document import Document, to_html, to_markdown
    from uavqirl.reporting.style import save_figure

    fig = figure(analysis)
    save_figure(fig, out / "robustness")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=150)
    thr = analysis["threshold"]
    doc = Document()
    doc.h(1, "Robustness study: does QiRL need no tuned exploration parameter?")
    doc.p("The claim (paper, Remark 3 and Section V): QiRL balances exploration and "
          "exploitation by itself, without a tuned exploration parameter, while "
          "epsilon-greedy and Boltzmann Q-learning depend on theirs. The test: every learner "
          f"across a grid of its hyperparameters, on {analysis['layouts']} random layouts, "
          f"under both formulations ({analysis['runs']} runs).")
    doc.h(2, "Verdicts")
    doc.table(["formulation", "verdict", "why (the numbers the rule compared)"],
              [[f"`{form}`", v["verdict"], v["reason"]]
               for form, v in analysis["verdicts"].items()])
    doc.h(2, "The rule")
    doc.p("Quality is docs/design.md's, at the end of training: under `paper` the greedy "
          "return / the exact optimum return; under `arrive` the greedy ESUTR / the ESUTR "
          "optimum (0 where the greedy rollout does not arrive, or rebounds). For each "
          "formulation, each setting of a learner gets the median quality over the layouts; a "
          "learner's **sensitivity** is its best setting's median minus its worst setting's. "
          "With s_Q "
          "QiRL's sensitivity, s_B each baseline's, and w_Q, w_B the medians of their worst "
          "settings:")
    doc.ul([f"**{NOT_SUPPORTED}** where s_Q >= the smallest s_B, or s_Q > "
            f"{REFUTE_MIN_SENSITIVITY}",
            f"**{SUPPORTED}** where s_Q <= {SUPPORT_MAX_SENSITIVITY}, s_Q < s_B / 2 for each "
            "baseline, and w_Q >= w_B for each baseline",
            f"**{INCONCLUSIVE}** otherwise (and where a learner of the rule is missing or has "
            "fewer than two settings)"])
    doc.p("The Grover form of QiRL is shown for comparison; it is not part of the rule.")
    doc.h(2, "Sensitivity per learner")
    summary_rows = []
    for form, algs in analysis["table"].items():
        for alg, entry in algs.items():
            summary_rows.append([f"`{form}`", alg, str(len(entry["settings"])),
                                 _num(entry["best"]), _num(entry["worst"]),
                                 f"**{_num(entry['sensitivity'])}**"])
    doc.table(["formulation", "algorithm", "settings", "best setting's median quality",
               "worst setting's median quality", "sensitivity"], summary_rows)
    doc.figure("robustness.png", buf.getvalue(),
               "Per setting, over the layouts: quality (top) and episodes to quality >= "
               f"{thr:g} (bottom: the runs that reach it; at the right, their share of the "
               "runs). Boxes span the quartiles, the black line is the median, whiskers reach "
               "1.5 IQR.")
    doc.h(2, "Per setting")
    for form, algs in analysis["table"].items():
        doc.h(3, f"Formulation `{form}`")
        body = []
        for alg, entry in algs.items():
            for label, s in entry["settings"].items():
                body.append([
                    alg, label, str(s["runs"]),
                    f"{_num(s['median'])} [{_num(s['q25'])}, {_num(s['q75'])}]",
                    f"{_num(s['min'])} to {_num(s['max'])}",
                    f"{s['reach_share'] * 100:.0f} %",
                    f"{_int(s['e2t_median'])} [{_int(s['e2t_q25'])}, {_int(s['e2t_q75'])}]",
                    f"{s['arrive_share'] * 100:.0f} %"])
        doc.table(["algorithm", "setting", "runs", "quality median [IQR]", "quality range",
                   f"reach q >= {thr:g}", f"episodes to q >= {thr:g}: median [IQR]",
                   "greedy arrives"], body)
    doc.h(2, "Data")
    items = [f"{analysis['runs']} runs on {analysis['layouts']} random layouts",
             "`uavqirl results DIR --json` lists them; each run's record holds its curves and "
             "checkpoints"]
    if definition is not None:
        sw = definition["sweep"]
        lay = sw["scenarios"][0]
        items += [f"layouts: {lay['random']} of {lay['users']} users, seed {lay['seed']}, "
                  f"on {lay.get('base', LAYOUT_BASE)} (docs/sweep.md, random layouts)",
                  f"{sw['episodes']} episodes per run, one seed per layout; quality measured "
                  f"every {sw['checkpoint_every']} episodes; threshold {sw['threshold']:g}"]
        items += [f"`{a['name']}` grid: " + ", ".join(f"{k} = {v}" for k, v in a["grid"].items())
                  for a in sw["algorithm"]]
    doc.ul(items)
    out.mkdir(parents=True, exist_ok=True)
    md_path, html_path = out / "robustness.md", out / "robustness.html"
    atomic_write_text(md_path, to_markdown(doc))
    atomic_write_text(html_path, to_html(doc, "Robustness study"))
    return md_path, html_path
