"""``uavqirl train`` of a scenario of several UAVs: a team of independent learners.

`team_train` trains the team (`uavqirl.agents.team.train_team`) and reports it as ``train``
reports one learner: the run, the learning speed (joint steps per second), the exact team
optimum and the team quality of the greedy team rollout, and each UAV's greedy flight; with
``--json`` the same as one JSON object.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from uavqirl.cli.output import (
    json_text,
    rate_text,
    throughput_text,
    value_text,
    wrapped_field_lines,
)
from uavqirl.model.scenarios.scenario import Scenario

__all__ = ["team_train"]


def _refuse_single_options(args: argparse.Namespace, scenario: Scenario) -> None:
    """The options a team run has not: ``--save`` and ``--resume`` (one line, exit 2)."""
    for option, value in (("--save", args.save), ("--resume", args.resume)):
        if value is not None:
            raise ValueError(f"{option} {value}: {scenario.name} has {scenario.n_uavs} UAVs; "
                             "a team's tables are not saved or resumed (train it again with "
                             "the same --seed: the same bits)")


def team_train(args: argparse.Namespace, scenario: Scenario, params: Mapping[str, Any],
               seed: int, *, set_name: str | None = None) -> str:
    """Train a team on ``scenario`` for ``train``'s arguments; returns the text to print.

    ``params``: the hyperparameters given (a set's, then ``--param``'s); ``set_name``: the
    label of the ``--hyperparameters`` set they started from, if any.
    """
    from uavqirl.agents.team import TEAM_ALGORITHMS, train_team
    from uavqirl.experiments.runs import resolve_params

    _refuse_single_options(args, scenario)
    if args.algorithm not in TEAM_ALGORITHMS:
        raise ValueError(f"--algorithm {args.algorithm}: {scenario.name} has {scenario.n_uavs} "
                         "UAVs and a team is made of one of " + ", ".join(TEAM_ALGORITHMS))
    if args.episodes < 1:
        raise ValueError(f"--episodes {args.episodes}: a team learns at least one episode")
    hyperparameters = dict(resolve_params(args.algorithm, params))
    t0 = time.perf_counter()
    result = train_team(scenario, args.algorithm, seed, episodes=args.episodes,
                        formulation=args.formulation, observation=args.observation,
                        every=50, hyperparameters=hyperparameters)
    wall_s = time.perf_counter() - t0
    paths = [[list(scenario.unflat(c)) for c in t] for t in result.trajectories]
    if args.json:
        return json_text({
            "algorithm": result.algorithm, "scenario": scenario.name,
            "formulation": result.formulation, "observation": result.observation,
            "seed": seed, "episodes": args.episodes, "n_uavs": scenario.n_uavs,
            "hyperparameters": hyperparameters,
            **({} if set_name is None else {"hyperparameter_set": set_name}),
            "episode_returns": result.returns.tolist(),
            "episode_lengths": result.lengths.tolist(),
            "episode_reached": result.reached.tolist(),
            "steps_total": int(result.lengths.sum()), "wall_s": wall_s,
            "optimum_return": result.optimum,
            "quality": None if result.optimum is None else result.final_quality,
            "checkpoints": [{"episode": int(r[0]), "greedy_return": float(r[1]),
                             "all_arrived": bool(r[2]), "any_failed": bool(r[3]),
                             "quality": None if result.optimum is None else float(q)}
                            for r, q in zip(result.checkpoints, result.qualities, strict=True)],
            "greedy": {"return": result.greedy_return, "all_arrived": result.all_arrived,
                       "any_failed": result.any_failed, "trajectories": paths,
                       "arrived": [bool(a) for a in result.uav_arrived],
                       "failed": [bool(f) for f in result.uav_failed],
                       "serving": np.asarray(result.serving).tolist()},
        })
    steps = int(result.lengths.sum())
    quality = ("-" if result.optimum is None else
               f"{result.final_quality:.4f} (greedy team return / exact team optimum; 0 where "
               "a UAV fails)")
    fields: list[tuple[str, str]] = [
        ("scenario", f"{scenario.name} ({scenario.source}), {scenario.n_uavs} UAVs"),
        ("algorithm", f"{result.algorithm}, one table per UAV, observation {result.observation}"),
        ("formulation", result.formulation),
        ("seed", str(seed)),
        ("episodes", str(args.episodes)),
        *([] if set_name is None else [("hyperparameter set", set_name)]),
        ("hyperparameters", ", ".join(f"{k}={value_text(v)}"
                                      for k, v in hyperparameters.items())),
        ("joint steps", f"{steps} in {wall_s:.3f} s with compiling and planning "
                        f"({throughput_text(steps, wall_s, 'joint steps')})"),
        ("all arrive", f"{int(result.reached.sum())} of {args.episodes} episodes"),
        ("team optimum", "not computed (the exact team optimum is for two UAVs)"
         if result.optimum is None else f"{rate_text(result.optimum)} (team return)"),
        ("quality", quality),
        ("greedy return", f"{rate_text(result.greedy_return)} (team)"),
    ]
    for j, path in enumerate(paths):
        how = ("arrives" if result.uav_arrived[j] else "fails" if result.uav_failed[j]
               else "does not arrive")
        fields.append((f"UAV {j}", f"{len(path) - 1} steps, {how}: {_cells_text(path)}"))
    served = np.asarray(result.serving)
    for k in range(served.shape[1] if served.ndim == 2 else 0):
        counts = [int((served[:, k] == j).sum()) for j in range(scenario.n_uavs)]
        fields.append((f"user {k}", "served " + ", ".join(
            f"{c} steps by UAV {j}" for j, c in enumerate(counts))))
    return "\n".join(wrapped_field_lines(fields)) + "\n"


def _cells_text(path: list[list[int]]) -> str:
    """A flight's cells as text: all of a short one, else the first and last four."""
    def cells(part: list[list[int]]) -> str:
        return " ".join(f"({ix},{iy})" for ix, iy in part)

    return cells(path) if len(path) <= 10 else f"{cells(path[:4])} ... {cells(path[-4:])}"
