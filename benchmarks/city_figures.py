"""Draw the city-map pictures of docs/maps.md with the package's own figure functions.

    .venv/bin/python benchmarks/city_figures.py [--out docs/figures] [--seeds 5]
        [--episodes 30000]

Writes, atomically, as PNG (200 dpi):

- ``city-manhattan-32.png``, ``city-mixed-50.png``: each preset's rate field with its map,
  users, start and destination (`uavqirl.reporting.figures.citymaps.rate_field_figure`, the figure
  of
  ``uavqirl scenario show NAME --figure FILE``);
- ``fig3_trajectories_city-manhattan-32_arrive.png``: Q-learning (epsilon-greedy) trained
  ``--episodes`` episodes under ``arrive`` on city-manhattan-32 with seeds 0 .. ``--seeds`` - 1
  (`uavqirl.train`, as ``uavqirl train`` runs it), its greedy trajectory of median final
  quality and where all seeds fly, beside the ESUTR optimum (`uavqirl.model.planners.planning.plan`),
  drawn by the report's `uavqirl.reporting.figures.plots.fig3_trajectories`;
- ``qirl_policy_city-manhattan-32_arrive.png``: QiRL (seed 0, the same episodes) trained the
  same way, its policy map (`uavqirl.reporting.figures.plots.qirl_policy_map`).

Prints each run's final quality (greedy ESUTR / ESUTR optimum) and whether it arrives.
"""

from __future__ import annotations

import argparse
import io
import json
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from uavqirl import Scenario, train
from uavqirl.experiments.storage.store import atomic_write_bytes
from uavqirl.model import objectives
from uavqirl.model.planners.planning import plan
from uavqirl.reporting.figures import plots
from uavqirl.reporting.figures.citymaps import rate_field_figure
from uavqirl.reporting.style import DOUBLE_COLUMN_WIDTH_IN

PRESETS = ("city-manhattan-32", "city-mixed-50")
TRAINED = "city-manhattan-32"


def write_png(fig: Figure, path: Path, dpi: int = 200) -> None:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi, metadata={"Software": None})
    atomic_write_bytes(path, buffer.getvalue())
    print(f"wrote {path}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=Path("docs/figures"))
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--episodes", type=int, default=30000)
    args = parser.parse_args()
    for name in PRESETS:
        write_png(rate_field_figure(Scenario.load(name)), args.out / f"{name}.png")

    scenario = Scenario.load(TRAINED)
    optimum = plan(scenario, "esutr")
    rows = []
    for seed in range(args.seeds):
        result = train(scenario, "qlearning-egreedy", args.episodes, seed=seed,
                       formulation="arrive", checkpoint_every=None)
        greedy = result.greedy
        q = objectives.quality("arrive", greedy["return"], greedy["esutr"],
                               optimum_return=0.0, esutr_optimum=optimum.value)
        print(f"qlearning-egreedy seed {seed}: quality {q:.3f}, arrives "
              f"{greedy['reached_destination']}, {len(greedy['trajectory']) - 1} steps")
        rows.append({"algorithm": "qlearning-egreedy", "seed": seed, "quality": q,
                     "reached": bool(greedy["reached_destination"]),
                     "trajectory": json.dumps(greedy["trajectory"])})
    fig = plots.fig3_trajectories(scenario, pd.DataFrame(rows), optimum.trajectory,
                                  optimum_label="ESUTR optimum", ncols=2)
    write_png(fig, args.out / f"fig3_trajectories_{TRAINED}_arrive.png")

    qirl = train(scenario, "qirl", args.episodes, seed=0, formulation="arrive",
                 checkpoint_every=None)
    tables = qirl.agent.tables
    fig = plots.qirl_policy_map(scenario, np.asarray(tables["probabilities"]), "arrive",
                                visits=np.asarray(tables["visits"]),
                                width_in=DOUBLE_COLUMN_WIDTH_IN)
    write_png(fig, args.out / f"qirl_policy_{TRAINED}_arrive.png")


if __name__ == "__main__":
    main()
