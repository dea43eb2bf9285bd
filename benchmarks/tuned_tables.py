"""The tables docs/city.md and docs/realistic.md show for a reproduction run with two sets.

    .venv/bin/python benchmarks/tuned_tables.py results/reproduce-city [--sets tuned,city]

From the reproduction's own files (``runs.parquet``, ``verdicts.json``): per scenario and
formulation, each learner's median final quality over the seeds (and how many greedy flights
arrive, under ``arrive``) and the median episodes until its greedy quality first reaches 0.9
(how many seeds reach it), under each set side by side; then the headline verdicts (C1, C2, C5
at theta = 0.9 under the greedy and the behaviour metric, C3 and C4 on the final quality) under
each set, and the count of those that differ.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import pandas as pd

LEARNERS = ("qirl", "qlearning-egreedy", "qlearning-boltzmann")
LABELS = {"qirl": "QiRL", "qlearning-egreedy": "ε-greedy", "qlearning-boltzmann": "Boltzmann"}


def _episodes(values: pd.Series) -> str:
    reached = values.dropna()
    n = len(values)
    median = float(pd.Series([math.inf if pd.isna(v) else float(v) for v in values]).median())
    text = "never" if math.isinf(median) else f"{median:.0f}"
    return f"{text} ({len(reached)}/{n})"


def quality_table(runs: pd.DataFrame, sets: list[str]) -> list[str]:
    head = "| setting | " + " | ".join(f"{LABELS[a]} · {s}" for a in LEARNERS for s in sets)
    lines = [head + " |", "|---|" + "---|" * (len(LEARNERS) * len(sets))]
    for (scenario, formulation), group in runs.groupby(["scenario", "formulation"], sort=False):
        cells = []
        for a in LEARNERS:
            for s in sets:
                g = group[(group["algorithm"] == a) & (group["tuning"] == s)]
                if g.empty:
                    cells.append("-")
                    continue
                q = float(g["quality"].median())
                arrive = (f", {int(g['reached'].sum())}/{len(g)} arrive"
                          if formulation == "arrive" else "")
                cells.append(f"{q:.3f}{arrive}; {_episodes(g['greedy_episodes'])}")
        lines.append(f"| {scenario} · {formulation} | " + " | ".join(cells) + " |")
    return lines


def headline(verdicts: list[dict[str, object]]) -> dict[tuple[object, ...], str]:
    out = {}
    for v in verdicts:
        speed = v["claim"] in ("C1", "C2", "C5")
        if speed and (v["threshold"] != 0.9 or v["metric"] not in ("greedy", "behaviour")):
            continue
        if not speed and v["metric"] != "final-quality":
            continue
        out[(v["claim"], v["scenario"], v["formulation"], v["metric"], v["tuning"])] = str(
            v["verdict"])
    return out


def verdict_table(verdicts: list[dict[str, object]], sets: list[str]) -> list[str]:
    table = headline(verdicts)
    keys = sorted({k[:4] for k in table})
    lines = ["| claim | setting | metric | " + " | ".join(sets) + " |",
             "|---|---|---|" + "---|" * len(sets)]
    changed = 0
    for key in keys:
        row = [table.get((*key, s), "-") for s in sets]
        if len(set(row)) > 1:
            changed += 1
        lines.append(f"| {key[0]} | {key[1]} · {key[2]} | {key[3]} | " + " | ".join(
            f"**{v}**" if len(set(row)) > 1 else v for v in row) + " |")
    lines.append("")
    lines.append(f"{changed} of {len(keys)} headline verdicts differ between the sets (bold).")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("folder", type=Path)
    parser.add_argument("--sets", default=None, help="the sets, in order (default: all)")
    args = parser.parse_args()
    runs = pd.read_parquet(args.folder / "runs.parquet")
    sets = args.sets.split(",") if args.sets else list(dict.fromkeys(runs["tuning"]))
    verdicts = json.loads((args.folder / "verdicts.json").read_text(encoding="utf-8"))
    print("\n".join(quality_table(runs, sets)))
    print()
    print("\n".join(verdict_table(verdicts, sets)))


if __name__ == "__main__":
    main()
