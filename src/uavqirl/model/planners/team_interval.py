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
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from uavqirl.model.planners.best_response import TeamResponsePlan, plan_team_best_response
from uavqirl.model.planners.team_bounds import TeamBounds, team_upper_bound
from uavqirl.model.planners.team_planning import TeamPlan, plan_team
from uavqirl.model.scenarios.scenario import ScenarioLike, as_scenario

__all__ = ["TeamInterval", "relative_gap", "team_interval"]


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


def team_interval(scenario: ScenarioLike, formulation: str | None = None, *,
                  exact: bool = True, orders: int = 4, seed: int = 0) -> TeamInterval:
    """The plan and the certified interval of a team scenario (module docstring).

    ``exact``: for two UAVs, also the exact optimum (its dynamic programme over the joint
    state); ``orders``, ``seed``: the best response's seeded random orders.
    """
    sc = as_scenario(scenario)
    if sc.n_uavs < 2:
        raise ValueError(f"{sc.source}: a team interval needs two UAVs or more; this scenario "
                         "has one (use uavqirl.plan)")
    response = plan_team_best_response(sc, formulation, orders=orders, seed=seed)
    bounds = team_upper_bound(sc, formulation)
    plan = plan_team(sc, "return", formulation) if exact and sc.n_uavs == 2 else None
    chosen_value = plan.value if plan is not None else response.value
    trajectories = plan.trajectories if plan is not None else response.trajectories
    return TeamInterval(formulation=response.formulation, n_uavs=sc.n_uavs, value=chosen_value,
                        lower_bound=response.value, upper_bound=bounds.upper_bound,
                        exact=plan is not None, trajectories=trajectories, bounds=bounds,
                        response=response, plan=plan)
