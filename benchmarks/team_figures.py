"""Draw the two-UAV picture of docs/multi.md with the package's own functions.

    .venv/bin/python benchmarks/team_figures.py [--out docs/figures] [--formulation arrive]
        [--algorithm qlearning-egreedy] [--seed 0] [--episodes 2000]

Trains a team of two independent learners (`uavqirl.multi.train`) on the paper's Env. 1
geometry (paper-env1 with UAV 0 from (10, 190) to (190, 10), as in the paper, and UAV 1 from
(190, 190) to (10, 10)) and draws the greedy rollout its last checkpoint recorded (each UAV's
cells and, per joint step, the UAV serving each user) with
`uavqirl.reporting.figures.team_figures.team_trajectories_figure` (each UAV in its colour, each
user in
the colour of the UAV that served it most) into ``team_paper-env1_{formulation}.png`` (PNG,
200 dpi, written atomically). Prints the greedy team return, the exact team optimum it is
measured against and the team quality.
"""

from __future__ import annotations

import argparse
import io
import time
from pathlib import Path

from matplotlib.figure import Figure

from uavqirl.agents.team import TEAM_ALGORITHMS
from uavqirl.experiments.storage.store import atomic_write_bytes
from uavqirl.model.scenarios.scenario import Scenario
from uavqirl.multi import train
from uavqirl.reporting.figures.team_figures import team_trajectories_figure


def two_uav_env1() -> Scenario:
    """paper-env1 with a second UAV from the north-east corner to the south-west one."""
    data = Scenario.load("paper-env1").to_dict()
    data["name"] = "paper-env1-two-uavs"
    data["uav"]["start_m"] = [[10, 190], [190, 190]]
    data["uav"]["destination_m"] = [[190, 10], [10, 10]]
    return Scenario.from_dict(data)


def save(fig: Figure, path: Path, dpi: int = 200) -> None:
    """Write ``fig`` as PNG atomically (no software tag: the same bytes every run)."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi, metadata={"Software": None})
    atomic_write_bytes(path, buffer.getvalue())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs/figures")
    ap.add_argument("--formulation", default="arrive", choices=("paper", "arrive"))
    ap.add_argument("--algorithm", default="qlearning-egreedy", choices=TEAM_ALGORITHMS)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--episodes", type=int, default=2000)
    args = ap.parse_args()
    sc = two_uav_env1()
    start = time.perf_counter()
    team = train(sc, args.algorithm, args.seed, args.episodes, args.formulation, every=0)
    print(f"{args.algorithm}, seed {args.seed}, {args.episodes} episodes ({args.formulation}): "
          f"greedy team return {team.greedy_return:.6g} in {team.serving.shape[0]} joint "
          f"steps, all arrived {team.all_arrived}; team optimum {team.optimum:.6g}; quality "
          f"{team.final_quality:.3f} ({time.perf_counter() - start:.1f} s with the planner)")
    out = Path(args.out)
    save(team_trajectories_figure(
        sc, team.trajectories, team.serving,
        title=f"two learned UAVs ({args.algorithm}, seed {args.seed}),\n"
              f"paper-env1 geometry ({args.formulation}), team quality "
              f"{team.final_quality:.3f}"),
        out / f"team_paper-env1_{args.formulation}.png")


if __name__ == "__main__":
    main()
