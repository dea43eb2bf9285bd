"""Runs of several UAVs: a team of independent learners, trained and measured as one run.

A `uavqirl.experiments.runs.RunSpec` whose scenario has two or more UAVs is a team run:
`execute_team` trains it with `uavqirl.agents.team.train_team` (every UAV its own table of
``spec.algorithm``, the same hyperparameters, observation ``spec.observation``) and returns a
record with the keys of a one-UAV record, read for the team:

- ``final_return``, ``quality``, ``reached_destination``: the greedy team rollout after the last
  episode (its team return, its team quality against ``optimum_return``, every UAV arrived);
- ``optimum_return``: the exact team optimum (`uavqirl.model.planners.team_planning`, two UAVs;
  None for more, and then every quality is None);
- ``checkpoints``, ``curves``, the four convergence figures and ``episodes_to_threshold``:
  as for one UAV, with the team return and team quality (the episode curve ``reached``: every
  UAV arrived in that learning episode);
- ``greedy_esutr``, ``esutr_optimum``, ``shortest_path_esutr``: None (the ESUTR is one UAV's
  figure);
- ``trajectory``: every UAV's greedy cells [ix, iy] one after the other, UAV 0's first;
  ``uav_steps`` says how many belong to each (its start included);

and the team's own: ``n_uavs``, ``observation``, ``uav_arrived``, ``uav_failed`` and
``serving`` (per joint step of the greedy rollout, per user, the UAV that served it, -1 for
none: the joint step's own association); and, for any team size, the certified interval of
`team_bounds` (`uavqirl.model.planners.team_interval`): ``lower_bound`` (the best-response
plan's replayed team return), ``return_over_lower_bound`` (the greedy team return over it, by
the rule of the team quality: 0 where a greedy UAV fails,
`uavqirl.model.objectives.team_quality`) and ``gap`` ((upper - lower) / upper, null where not
finite). For three UAVs or more, ``return_over_lower_bound`` stands where ``quality`` (defined
over the exact optimum) is null. ``data_bits`` and ``user_mean_rate_bps`` count what the
association delivered: a user's rate at the cell of the UAV serving it, in the steps it is
served (a rebounding UAV serves nobody).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from functools import lru_cache
from typing import TYPE_CHECKING, Any

import numpy as np

from uavqirl.experiments.records import BOUND_KEYS, TEAM_RECORD_KEYS
from uavqirl.model import objectives
from uavqirl.model.objectives import team_quality
from uavqirl.model.planners.team_planning import TeamPlan, check_team_memory, plan_team
from uavqirl.model.scenarios.scenario import Scenario

if TYPE_CHECKING:
    from uavqirl.experiments.runs import RunSpec
    from uavqirl.model.planners.team_interval import TeamInterval

__all__ = ["BOUND_KEYS", "TEAM_RECORD_KEYS", "execute_team", "finite_gap", "plan_serving",
           "split_trajectory", "team_bounds", "team_mismatch", "team_optimum", "team_plan"]



@lru_cache(maxsize=32)
def team_plan(scenario: Scenario, formulation: str) -> TeamPlan | None:
    """The exact team optimum of two UAVs and its joint trajectory (cached per process).

    None for more UAVs (the planner solves two).
    """
    if scenario.n_uavs != 2:
        return None
    return plan_team(scenario, "return", formulation)


def team_optimum(scenario: Scenario, formulation: str) -> float | None:
    """The exact team optimum return of two UAVs (`team_plan`'s value); None for more UAVs."""
    plan = team_plan(scenario, formulation)
    return None if plan is None else float(plan.value)


@lru_cache(maxsize=32)
def team_bounds(scenario: Scenario, formulation: str) -> TeamInterval:
    """The certified interval on the team optimum and its best-response plan (cached per process).

    `uavqirl.model.planners.team_interval.team_interval` without the exact optimum (two UAVs
    have theirs in `team_plan`): ``lower_bound`` the best-response plan's replayed return,
    ``upper_bound`` the certified bound, ``gap`` their relative gap; any team size.
    """
    from uavqirl.model.planners.team_interval import team_interval

    return team_interval(scenario, formulation, exact=False)


def finite_gap(interval: TeamInterval) -> float | None:
    """The interval's relative gap, None where it is not finite (an upper bound of 0)."""
    gap = float(interval.gap)
    return gap if np.isfinite(gap) else None


def plan_serving(scenario: Scenario, formulation: str, interval: TeamInterval
                 ) -> list[list[int]]:
    """Per joint step of the best-response plan, per user, the UAV serving it (-1: none).

    The plan's actions flown in `uavqirl.multi.parallel_env` (the joint step's association).
    """
    from uavqirl.multi import parallel_env

    actions = interval.response.actions
    env = parallel_env(scenario=scenario, formulation=formulation)
    env.reset(seed=0)
    rows: list[list[int]] = []
    t = 0
    while env.agents:
        step = {name: (actions[int(name.split("_")[1])][t]
                       if t < len(actions[int(name.split("_")[1])]) else 0)
                for name in env.agents}
        _, _, _, _, infos = env.step(step)
        row = [-1] * len(scenario.users)
        for name, info in infos.items():
            for k in info.get("served_users", ()):
                row[int(k)] = int(name.split("_")[1])
        rows.append(row)
        t += 1
    return rows


def team_mismatch(scenarios: Sequence[Scenario], algorithms: Sequence[str]
                  ) -> tuple[int, str] | None:
    """The first algorithm that cannot fly a team of ``scenarios``: (its index, why); or None."""
    from uavqirl.agents.team import TEAM_ALGORITHMS

    team = next((s for s in scenarios if s.n_uavs > 1), None)
    if team is None:
        return None
    for i, name in enumerate(algorithms):
        if name not in TEAM_ALGORITHMS:
            return i, (f"cannot make a team ({team.name} has {team.n_uavs} UAVs); teams are "
                       "made of " + ", ".join(TEAM_ALGORITHMS))
    return None


def _delivered(scenario: Scenario, trajectories: tuple[np.ndarray, ...],
               serving: np.ndarray) -> tuple[float, list[float]]:
    """The data the greedy rollout's association delivered: (bits, each user's mean bit/s)."""
    field = scenario.user_rate_field()
    rates = field.reshape(-1, field.shape[-1])
    steps, k = serving.shape
    sums = np.zeros(k)
    for t in range(steps):
        for user in range(k):
            j = int(serving[t, user])
            if j >= 0:
                sums[user] += rates[int(trajectories[j][t + 1]), user]
    if steps == 0:
        return 0.0, [0.0] * k
    return float(sums.sum() * scenario.slot_s), (sums / steps).tolist()


def execute_team(spec: RunSpec, scenario: Scenario) -> dict[str, Any]:
    """Train the team run ``spec`` on ``scenario`` (an equal scenario) and return its record.

    Its arrays (curves, the (n, 2) trajectory) as NumPy arrays, as `uavqirl.experiments.runs`
    hands one-UAV records to the shard writer.
    """
    from uavqirl.agents.team import train_team
    from uavqirl.experiments.records import spec_keys

    start = time.perf_counter()
    check_team_memory(scenario, spec.formulation, observation=spec.observation,
                      episodes=spec.episodes, every=spec.checkpoint_every)
    optimum = team_optimum(scenario, spec.formulation)
    interval = team_bounds(scenario, spec.formulation)
    t0 = time.perf_counter()
    training = train_team(scenario, spec.algorithm, spec.seed, episodes=spec.episodes,
                          formulation=spec.formulation, observation=spec.observation,
                          every=spec.checkpoint_every, hyperparameters=spec.hyperparameters,
                          optimum=optimum, plan=False)
    kernel_s = time.perf_counter() - t0
    checkpoints: list[dict[str, Any]] = [{
        "episode": int(row[0]),
        "quality": None if optimum is None else float(q),
        "greedy_return": float(row[1]),
        "greedy_esutr": None,
        "reached": bool(row[2]),
        "failed": bool(row[3]),
    } for row, q in zip(training.checkpoints, training.qualities, strict=True)]
    qualities = [(int(cp["episode"]), float(cp["quality"])) for cp in checkpoints
                 if cp["quality"] is not None]
    convergence = _convergence(checkpoints, training.returns, optimum, spec.threshold)
    trajectories = training.trajectories
    pairs = np.array([scenario.unflat(c) for t in trajectories for c in t], dtype=np.int64)
    bits, user_rates = _delivered(scenario, trajectories, training.serving)
    last = checkpoints[-1]
    record: dict[str, Any] = {
        **spec_keys(spec, spec.hyperparameters),
        "final_return": last["greedy_return"],
        "optimum_return": optimum,
        "quality": last["quality"],
        "episodes_to_threshold": (objectives.episodes_to_threshold(qualities, spec.threshold)
                                  if optimum is not None else None),
        **convergence,
        "threshold": spec.threshold,
        "greedy_esutr": None,
        "esutr_optimum": None,
        "shortest_path_esutr": None,
        "reached_destination": last["reached"],
        "trajectory": pairs,
        "data_bits": bits,
        "user_mean_rate_bps": user_rates,
        "curves": {"return": training.returns, "length": training.lengths,
                   "reached": training.reached},
        "checkpoints": checkpoints,
        "steps_total": int(training.lengths.sum()),
        "kernel_s": kernel_s,
        "wall_s": 0.0,
        "n_uavs": scenario.n_uavs,
        "observation": spec.observation,
        "uav_steps": [int(t.shape[0]) for t in trajectories],
        "uav_arrived": [bool(a) for a in training.uav_arrived],
        "uav_failed": [bool(f) for f in training.uav_failed],
        "serving": np.asarray(training.serving, dtype=np.int64).tolist(),
        "lower_bound": float(interval.lower_bound),
        "return_over_lower_bound": team_quality(last["greedy_return"], bool(last["failed"]),
                                                float(interval.lower_bound)),
        "gap": finite_gap(interval),
    }
    record["wall_s"] = time.perf_counter() - start
    return record


def _convergence(checkpoints: list[dict[str, Any]], returns: np.ndarray,
                 optimum: float | None, threshold: float) -> dict[str, int | None]:
    """The four convergence figures of a team run (None throughout without an optimum)."""
    from uavqirl.experiments.records import CONVERGENCE_KEYS, convergence_figures

    if optimum is None:
        return dict.fromkeys(CONVERGENCE_KEYS)
    return convergence_figures(checkpoints, returns, optimum, threshold)


def split_trajectory(trajectory: Sequence[Sequence[int]], uav_steps: Sequence[int]
                     ) -> list[list[list[int]]]:
    """A team record's ``trajectory`` cut into each UAV's cells [ix, iy], by ``uav_steps``.

    The record holds every UAV's cells one after the other, UAV 0's first.
    """
    out = []
    i = 0
    for n in uav_steps:
        out.append([[int(c[0]), int(c[1])] for c in trajectory[i:i + int(n)]])
        i += int(n)
    return out
