"""The built-in robustness study of the paper's central claim (`uavqirl sweep --study robustness`).

Claim (paper, Remark 3 and Section V): QiRL balances exploration and exploitation without a tuned
exploration parameter, while epsilon-greedy and Boltzmann Q-learning depend on theirs.

Test: every learner across its hyperparameter grid (epsilon and its schedule, tau and its
schedule, alpha, k), on many random layouts, under both formulations. For each learner and
formulation, each grid setting gets the median quality over the layouts; the learner's
**sensitivity** is the best setting's median minus the worst's. The rule (stated in the report):

- *supported* where QiRL's sensitivity is at most 0.05 and below half of each baseline's, and
  QiRL's worst setting is no worse than each baseline's worst setting;
- *not supported* where QiRL's sensitivity is at least the smaller of the baselines' or above
  0.10;
- *inconclusive* otherwise.
"""

from __future__ import annotations

import base64
import html
import io
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

SUPPORT_MAX_SENSITIVITY = 0.05
REFUTE_MIN_SENSITIVITY = 0.10

FULL_GRIDS: dict[str, dict[str, list[Any]]] = {
    "qirl": {"alpha": [0.05, 0.1, 0.3], "k": [0.001, 0.01, 0.1]},
    "qirl-grover": {"k": [0.001, 0.01, 0.1]},
    "qlearning-egreedy": {"epsilon_initial": [0.3, 1.0], "epsilon_final": [0.001, 0.05],
                          "schedule": ["linear", "exponential"]},
    "qlearning-boltzmann": {"tau_initial": [0.1, 1.0, 10.0], "tau_final": [0.001, 0.05],
                            "schedule": ["linear", "exponential"]},
}
QUICK_GRIDS: dict[str, dict[str, list[Any]]] = {
    "qirl": {"k": [0.001, 0.1]},
    "qirl-grover": {"k": [0.01]},
    "qlearning-egreedy": {"epsilon_final": [0.001, 0.05]},
    "qlearning-boltzmann": {"tau_initial": [0.1, 10.0]},
}


def study_definition(quick: bool = False) -> dict[str, Any]:
    """The study as a sweep mapping (docs/sweep.md): the same machinery runs it."""
    grids = QUICK_GRIDS if quick else FULL_GRIDS
    return {"sweep": {
        "episodes": 300 if quick else 2000,
        "seeds": 1,
        "formulations": ["paper", "arrive"],
        "scenarios": [{"random": 6 if quick else 50, "users": 5, "seed": 2026,
                       "base": "paper-env1"}],
        "algorithm": [{"name": name, "grid": grid} for name, grid in grids.items()],
    }}


def run_study(name: str, out: str | Path, *, quick: bool = False, backend: str = "local",
              address: str | None = None, workers: int | None = None, resume: bool = False,
              progress: bool = True) -> str:
    """Run the study into ``out``, then write its figures and report; return a summary text."""
    from uavqirl.sweep import parse_sweep, results, run_specs, sweep_spec_info

    if name != "robustness":
        raise ValueError(f"--study {name}: the only built-in study is 'robustness'")
    sweep = parse_sweep(study_definition(quick), source=f"study:robustness{'-quick' * quick}")
    summary = run_specs(sweep.runs(), out, sweep_spec_info(sweep), backend=backend,
                        address=address, workers=workers, resume=resume, progress=progress)
    rows = results(out)
    analysis = analyse(rows)
    paths = write_report(analysis, rows, Path(out) / "report")
    lines = [f"{summary.total} runs ({summary.ran} run now) in {summary.wall_s:.1f} s"]
    for form, v in analysis["verdicts"].items():
        lines.append(f"{form}: claim {v['verdict']} ({v['reason']})")
    lines.append(f"report: {paths[0]}")
    lines.append(f"        {paths[1]}")
    return "\n".join(lines) + "\n"


def _setting_label(hp: Mapping[str, Any], grid_keys: Sequence[str]) -> str:
    return ", ".join(f"{k}={hp[k]}" for k in grid_keys) or "defaults"


def analyse(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Per formulation, algorithm and setting: quality and episodes-to-threshold; verdicts."""
    by: dict[tuple[str, str], dict[str, list[Mapping[str, Any]]]] = {}
    keys: dict[str, list[str]] = {}
    for r in rows:
        alg = r["algorithm"]
        if alg not in keys:
            varying = [k for k in r["hyperparameters"]
                       if len({json_key(x["hyperparameters"].get(k)) for x in rows
                               if x["algorithm"] == alg}) > 1]
            keys[alg] = varying
        label = _setting_label(r["hyperparameters"], keys[alg])
        by.setdefault((r["formulation"], alg), {}).setdefault(label, []).append(r)
    table: dict[str, dict[str, Any]] = {}
    for (form, alg), settings in sorted(by.items()):
        entry = table.setdefault(form, {}).setdefault(alg, {"settings": {}})
        for label, runs in sorted(settings.items()):
            q = np.array([x["quality"] for x in runs], dtype=float)
            e = [x["episodes_to_threshold"] for x in runs]
            reached = [v for v in e if v is not None]
            entry["settings"][label] = {
                "runs": len(runs), "quality": q.tolist(),
                "median": float(np.median(q)), "q25": float(np.percentile(q, 25)),
                "q75": float(np.percentile(q, 75)),
                "reach_share": len(reached) / len(runs),
                "episodes_to_threshold_median": float(np.median(reached)) if reached else None,
                "arrive_share": float(np.mean([x["reached_destination"] for x in runs])),
            }
        medians = [s["median"] for s in entry["settings"].values()]
        entry["best"] = max(medians)
        entry["worst"] = min(medians)
        entry["sensitivity"] = max(medians) - min(medians)
    verdicts = {form: verdict(algs) for form, algs in table.items()}
    return {"table": table, "verdicts": verdicts}


def json_key(value: Any) -> str:
    """A hashable, comparable form of a hyperparameter value."""
    return repr(value)


def verdict(algs: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """The module docstring's rule, for one formulation."""
    baselines = [a for a in ("qlearning-egreedy", "qlearning-boltzmann") if a in algs]
    if "qirl" not in algs or not baselines:
        return {"verdict": "inconclusive", "reason": "QiRL or both baselines missing"}
    s_q = algs["qirl"]["sensitivity"]
    s_b = {a: algs[a]["sensitivity"] for a in baselines}
    worst_q = algs["qirl"]["worst"]
    worst_b = {a: algs[a]["worst"] for a in baselines}
    numbers = (f"sensitivity QiRL {s_q:.3f}, " + ", ".join(f"{a} {v:.3f}" for a, v in s_b.items())
               + f"; worst-setting median QiRL {worst_q:.3f}, "
               + ", ".join(f"{a} {v:.3f}" for a, v in worst_b.items()))
    if s_q >= min(s_b.values()) or s_q > REFUTE_MIN_SENSITIVITY:
        return {"verdict": "not supported", "reason": numbers}
    if s_q <= SUPPORT_MAX_SENSITIVITY and all(s_q < v / 2 for v in s_b.values()) and \
            all(worst_q >= v for v in worst_b.values()):
        return {"verdict": "supported", "reason": numbers}
    return {"verdict": "inconclusive", "reason": numbers}


def figure(analysis: Mapping[str, Any]) -> Any:
    """Box plots of quality per setting, one panel per formulation."""
    from matplotlib.figure import Figure

    from uavqirl.plots import algorithm_colour

    forms = sorted(analysis["table"])
    labels_all = [(alg, label) for form in forms[:1] for alg, e in analysis["table"][form].items()
                  for label in e["settings"]]
    height = 1.2 + 0.16 * max(1, len(labels_all))
    fig = Figure(figsize=(3.5 * len(forms), height), layout="constrained")
    axes = fig.subplots(1, len(forms), squeeze=False)[0]
    for ax, form in zip(axes, forms, strict=True):
        data, names, colours = [], [], []
        for alg, entry in analysis["table"][form].items():
            for label, s in entry["settings"].items():
                data.append(s["quality"])
                names.append(f"{alg}: {label}")
                colours.append(algorithm_colour(alg))
        bp = ax.boxplot(data, vert=False, patch_artist=True, widths=0.6)
        for patch, c in zip(bp["boxes"], colours, strict=True):
            patch.set_facecolor(c)
            patch.set_alpha(0.6)
        ax.set_yticks(range(1, len(names) + 1), names, fontsize=6)
        ax.set_xlabel("quality (DESIGN.md)", fontsize=7)
        ax.set_title(f"formulation {form}", fontsize=8)
        ax.tick_params(labelsize=6)
        ax.set_xlim(-0.02, 1.02)
        ax.grid(axis="x", alpha=0.3)
    return fig


def write_report(analysis: Mapping[str, Any], rows: Sequence[Mapping[str, Any]], out: Path
                 ) -> tuple[Path, Path]:
    """robustness.md and a self-contained robustness.html, with the figure."""
    from uavqirl.plots import save_figure
    from uavqirl.store import atomic_write_text

    fig = figure(analysis)
    save_figure(fig, out / "robustness_quality")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=200)
    png = base64.b64encode(buf.getvalue()).decode()
    layouts = len({r["scenario"] for r in rows})
    md = ["# Robustness study: does QiRL need no tuned exploration parameter?", "",
          f"{len(rows)} runs on {layouts} random layouts, both formulations.", "",
          "## Rule", "",
          "For each learner and formulation, each hyperparameter setting gets the median "
          "quality over the layouts (quality as DESIGN.md defines it: `paper`, greedy return / "
          "optimum return; `arrive`, greedy ESUTR / ESUTR optimum, 0 where the greedy rollout "
          "does not arrive). A learner's *sensitivity* is its best setting's median minus its "
          "worst's. The claim is *supported* where QiRL's sensitivity is at most "
          f"{SUPPORT_MAX_SENSITIVITY} and below half of each baseline's and QiRL's worst "
          "setting is no worse than each baseline's worst; *not supported* where QiRL's "
          "sensitivity is at least the smaller baseline sensitivity or above "
          f"{REFUTE_MIN_SENSITIVITY}; *inconclusive* otherwise.", "", "## Verdicts", ""]
    for form, v in analysis["verdicts"].items():
        md.append(f"- **{form}**: {v['verdict']} ({v['reason']})")
    md += ["", "![quality per setting](robustness_quality.png)", "", "## Per setting", ""]
    for form, algs in analysis["table"].items():
        md += [f"### Formulation `{form}`", "",
               "| algorithm | setting | runs | quality median [IQR] | reach q>=0.9 | "
               "episodes to q>=0.9 (median of those reaching) | arrive |",
               "|---|---|---|---|---|---|---|"]
        for alg, entry in algs.items():
            for label, s in entry["settings"].items():
                e2t = s["episodes_to_threshold_median"]
                md.append(f"| {alg} | {label} | {s['runs']} | {s['median']:.3f} "
                          f"[{s['q25']:.3f}, {s['q75']:.3f}] | {s['reach_share'] * 100:.0f} % | "
                          f"{'-' if e2t is None else int(e2t)} | "
                          f"{s['arrive_share'] * 100:.0f} % |")
            md.append(f"| {alg} | **sensitivity** | | {entry['sensitivity']:.3f} | | | |")
        md.append("")
    text = "\n".join(md) + "\n"
    md_path, html_path = out / "robustness.md", out / "robustness.html"
    atomic_write_text(md_path, text)
    body = html.escape(text).replace("\n", "<br>\n")
    page = ("<!doctype html><html><head><meta charset='utf-8'><title>Robustness study</title>"
            "<style>body{font-family:sans-serif;max-width:60em;margin:auto}</style></head><body>"
            f"<img alt='quality per setting' style='max-width:100%' "
            f"src='data:image/png;base64,{png}'><div style='font-family:monospace'>{body}</div>"
            "</body></html>\n")
    atomic_write_text(html_path, page)
    return md_path, html_path
