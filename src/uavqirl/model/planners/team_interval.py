"""A certified interval on the team optimum, with a plan, for a team of any size.

`team_interval` brings the team planners together:

- the **lower bound** is the value of a real joint flight, the best-response plan
  (`uavqirl.model.planners.best_response.plan_team_best_response`), replayed through the joint
  step, so the optimum is at least it;
- the **upper bound** is `uavqirl.model.planners.team_bounds.team_upper_bound` (the least of
  the per-UAV, per-user and Lagrangian bounds, rounded outward);
- for two UAVs the **exact** optimum (`uavqirl.model.planners.team_planning.plan_team`) is
  computed too, unless ``exact=False``, so that the bounds' tightness can be measured; the
  plan reported (``value``, ``trajectories``) is then the exact one.

``gap`` = (upper - lower) / upper, the relative width of the interval (0 where they meet;
``exact`` optima have their own value as both bounds only in ``value``: the bounds are always
the bounds, so the gap measures them).

Size limit: at most `MAX_TEAM_UAVS` UAVs (the sizes the planners are tested and timed at, up to
team8-city), and the tables of all three planners together within the memory limit
(`team_interval_bytes`, `uavqirl.model.limits.check_memory`); both are checked before any work
and refused with a one-line ValueError.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from uavqirl.model.limits import check_memory, grid_where
from uavqirl.model.planners.best_response import (
    TeamResponsePlan,
    plan_team_best_response,
    response_bytes,
    response_starts,
)
from uavqirl.model.planners.team_bounds import TeamBounds, bounds_bytes, team_upper_bound
from uavqirl.model.planners.team_planning import (
    TeamPlan,
    plan_team,
    team_model_estimate,
    team_planner_bytes,
)
from uavqirl.model.scenarios.scenario import Scenario, ScenarioLike, as_scenario
from uavqirl.model.uav.mdp import resolve_formulation

__all__ = ["MAX_TEAM_UAVS", "TeamInterval", "check_team_interval", "interval_stages",
           "relative_gap", "team_interval", "team_interval_bytes"]

MAX_TEAM_UAVS = 8
"""The most UAVs `team_interval` (and ``uavqirl plan``) plans: the team sizes its planners are
tested and timed at (team8-city: 8 UAVs on a 16 x 16 street grid, docs/multi.md)."""


def relative_gap(lower: float, upper: float) -> float:
    """(upper - lower) / upper; 0 where they are equal, inf where upper is 0 and lower is not."""
    if upper == lower:
        return 0.0
    if upper == 0.0:
        return float("inf")
    return (upper - lower) / abs(upper)


@dataclass(frozen=True)
class TeamInterval:
    """A team's plan, and the interval [lower_bound, upper_bound] that holds its optimum.

    ``value``: the team return of the plan reported (``plan``: the exact `TeamPlan` for two
    UAVs where computed, else the best-response plan), replayed through the joint step;
    ``lower_bound``: the best-response plan's value; ``upper_bound``: ``bounds.upper_bound``;
    ``exact``: whether ``value`` is the exact optimum; ``response``: the best-response plan.
    """

    formulation: str
    n_uavs: int
    value: float
    lower_bound: float
    upper_bound: float
    exact: bool
    trajectories: tuple[tuple[tuple[int, int], ...], ...]
    bounds: TeamBounds
    response: TeamResponsePlan
    plan: TeamPlan | None = None

    @property
    def gap(self) -> float:
        """(upper_bound - lower_bound) / upper_bound."""
        return relative_gap(self.lower_bound, self.upper_bound)

    def to_json_dict(self) -> dict[str, Any]:
        """The fields of ``uavqirl plan --json`` for a team."""
        out: dict[str, Any] = {
            "objective": "return",
            "formulation": self.formulation,
            "n_uavs": self.n_uavs,
            "value": float(self.value),
            "lower_bound": float(self.lower_bound),
            "upper_bound": float(self.upper_bound),
            "gap": float(self.gap),
            "exact": bool(self.exact),
            "trajectories": [[[int(ix), int(iy)] for ix, iy in t] for t in self.trajectories],
            "bounds": {"per_uav": float(self.bounds.per_uav),
                       "per_user": float(self.bounds.per_user),
                       "lagrangian": float(self.bounds.lagrangian)},
        }
        if self.plan is not None:
            exact = self.plan.to_json_dict()
            out.update({k: exact[k] for k in ("steps", "reached_destination", "arrived",
                                                "failed", "serving")})
        else:
            out.update({"steps": int(self.response.steps),
                        "reached_destination": bool(all(self.response.arrived)),
                        "arrived": [bool(a) for a in self.response.arrived],
                        "failed": [bool(f) for f in self.response.failed]})
        return out


def team_interval_bytes(n_uavs: int, n_cells: int, max_steps: int, n_users: int, *,
                        exact: bool = True) -> int:
    """The estimated bytes of the planners' tables of `team_interval`.

    The best response's, the bounds' and, for two UAVs with ``exact``, the exact planner's
    (the team model is counted apart).
    """
    out = response_bytes(n_uavs, n_cells, max_steps) + bounds_bytes(n_cells, max_steps, n_users)
    if exact and n_uavs == 2:
        out += team_planner_bytes(n_cells, max_steps)
    return out


def check_team_interval(scenario: Scenario, formulation: str | None = None, *,
                        exact: bool = True) -> str:
    """Refuse, before any work, a team `team_interval` does not plan; its formulation.

    One UAV, more than `MAX_TEAM_UAVS`, a bad formulation, or the team model and the planners'
    tables over the memory limit (`uavqirl.model.limits.MemoryLimitError`): a one-line
    ValueError each.
    """
    sc = scenario
    if sc.n_uavs < 2:
        raise ValueError(f"{sc.source}: a team interval needs two UAVs or more; this scenario "
                         "has one (use uavqirl.plan)")
    if sc.n_uavs > MAX_TEAM_UAVS:
        raise ValueError(f"{sc.source}: uav.start_m: {sc.n_uavs} UAVs; the team planners plan "
                         f"at most {MAX_TEAM_UAVS} UAVs (docs/multi.md)")
    name = resolve_formulation(sc, formulation)
    check_memory(team_model_estimate(sc)
                 + team_interval_bytes(sc.n_uavs, sc.n_cells, sc.max_steps, len(sc.users),
                                       exact=exact),
                 grid_where(sc.source, sc.cells, sc.max_steps),
                 f"the team model and the team planners' tables for {sc.n_uavs} UAVs")
    return name


def interval_stages(scenario: Scenario, *, exact: bool = True, orders: int = 4) -> int:
    """How many units `team_interval` counts through its ``progress``.

    One per best-response start, one for the bounds, and (two UAVs, ``exact``) the exact
    planner's steps.
    """
    stages = response_starts(scenario.n_uavs, orders) + 1
    return stages + (scenario.max_steps if exact and scenario.n_uavs == 2 else 0)


def team_interval(scenario: ScenarioLike, formulation: str | None = None, *,
                  exact: bool = True, orders: int = 4, seed: int = 0,
                  progress: Callable[[int], None] | None = None) -> TeamInterval:
    """The plan and the certified interval of a team scenario (module docstring).

    ``exact``: for two UAVs, also the exact optimum (its dynamic programme over the joint
    state); ``orders``, ``seed``: the best response's seeded random orders. ``progress``, if
    given, is called with the units done since its last call (`interval_stages` in all),
    after every check. Raises ValueError (one line) for what `check_team_interval` refuses.
    """
    sc = as_scenario(scenario)
    formulation = check_team_interval(sc, formulation, exact=exact)
    response = plan_team_best_response(sc, formulation, orders=orders, seed=seed,
                                       progress=progress)
    bounds = team_upper_bound(sc, formulation)
    if progress is not None:
        progress(1)
    plan = (plan_team(sc, "return", formulation, progress=progress)
            if exact and sc.n_uavs == 2 else None)
    chosen_value = plan.value if plan is not None else response.value
    trajectories = plan.trajectories if plan is not None else response.trajectories
    return TeamInterval(formulation=response.formulation, n_uavs=sc.n_uavs, value=chosen_value,
                        lower_bound=response.value, upper_bound=bounds.upper_bound,
                        exact=plan is not None, trajectories=trajectories, bounds=bounds,
                        response=response, plan=plan)
