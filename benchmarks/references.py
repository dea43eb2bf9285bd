"""The exact references the quality benchmarks measure learners against."""

from __future__ import annotations

from functools import cache

from uavqirl.model.planners.planning import best_shortest_path_esutr, plan
from uavqirl.model.scenarios.scenario import Scenario


@cache
def references(scenario: Scenario) -> dict[str, float]:
    """Optimum returns per formulation (``return_paper``, ``return_arrive``), the ESUTR
    optimum (``esutr``) and the best shortest path's share of it (``shortest_b``)."""
    esutr = float(plan(scenario, "esutr").value)
    return {"return_paper": float(plan(scenario, "return", "paper").value),
            "return_arrive": float(plan(scenario, "return", "arrive").value),
            "esutr": esutr,
            "shortest_b": float(best_shortest_path_esutr(scenario).value) / esutr}
