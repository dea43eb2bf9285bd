"""The table the README and docs/deep.md show for ``uavqirl reproduce --suite deep``.

    .venv/bin/python benchmarks/deep_table.py results/reproduce-deep

From the reproduction's own tables and the report's cost rule
(`uavqirl.reporting.numbers.costs.cost_table`, theta = 0.9): per learner (rows) and setting
(columns), the median final quality over the seeds, the median env steps until the greedy
quality first reached theta and the median seconds of learning until then (`never` where at
least half the seeds never did). Then each learner's mean learning seconds per run and the
seeds per setting.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from uavqirl.reporting.documents.report import ReportData
from uavqirl.reporting.numbers.costs import cost_table
from uavqirl.reporting.numbers.data import report_tables, scenario_of
from uavqirl.reporting.style import algorithm_label, ordered_algorithms


def _steps(v: float) -> str:
    if math.isinf(v):
        return "never"
    return f"{v / 1e3:.0f}k" if v >= 1e4 else f"{v / 1e3:.1f}k"


def _seconds(v: float) -> str:
    if math.isinf(v):
        return "never"
    return f"{v:.2g} s" if v < 10 else f"{v:.0f} s"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("results", type=Path)
    p.add_argument("--threshold", type=float, default=0.9)
    args = p.parse_args()
    data = ReportData.from_dir(args.results)
    t = report_tables(data)
    names = {str(s) for s in t.runs["scenario"].unique()}
    costs = cost_table(t.runs, t.episodes, t.checkpoints,
                       {n: scenario_of(data, n) for n in names}, args.threshold)
    settings = list(dict.fromkeys(zip(t.runs["scenario"], t.runs["formulation"], strict=True)))
    head = "| learner | " + " | ".join(f"{s} · {f}" for s, f in settings) + \
        " | learning s per run (mean) |"
    lines = [head, "|---|" + "---|" * (len(settings) + 1)]
    for a in ordered_algorithms(t.runs["algorithm"].unique()):
        cells = []
        for s, f in settings:
            mask = (t.runs["algorithm"] == a) & (t.runs["scenario"] == s) \
                & (t.runs["formulation"] == f)
            c = costs[(costs["algorithm"] == a) & (costs["scenario"] == s)
                      & (costs["formulation"] == f)]
            q = float(t.runs.loc[mask, "quality"].median())
            steps = float(np.median(c["steps_to_theta"]))
            seconds = float(np.median(c["seconds_to_theta"]))
            cells.append(f"{q:.2f} · {_steps(steps)} · {_seconds(seconds)}")
        wall = float(t.runs.loc[t.runs["algorithm"] == a, "wall_s"].mean())
        lines.append(f"| {algorithm_label(a)} | " + " | ".join(cells) + f" | {_seconds(wall)} |")
    seeds = int(t.runs.groupby(["algorithm", "scenario", "formulation"])["seed"].nunique().min())
    print("\n".join(lines))
    print(f"\nEach cell: median final quality · median env steps to q ≥ {args.threshold:g} · "
          f"median learning seconds to it; {seeds} seeds per learner and setting.")


if __name__ == "__main__":
    main()
