"""What a planner returns, and the objectives the planners know.

`Plan` is an exact optimum and a trajectory that attains it. The one-UAV planner
(`uavqirl.model.planners.planning`) and the team planner (`uavqirl.model.planners.team_planning`)
both build on it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = ["OBJECTIVES", "Plan"]

OBJECTIVES: tuple[str, ...] = ("return", "esutr")
"""The objectives `plan` knows."""


@dataclass(frozen=True)
class Plan:
    """An exact optimum and one trajectory that attains it.

    ``value`` is in physical units: the total return (objective ``return``) or the ESUTR in
    bit/s (objective ``esutr``). ``trajectory`` lists the cells [ix, iy] visited, the start
    included, one entry per step (a rebound repeats the cell); it ends at the first arrival at
    the destination (or where the episode ends otherwise), so ``steps == len(trajectory) - 1``.
    ``formulation`` is the formulation the plan was made under; the ``esutr`` objective does not
    depend on it.
    """

    objective: str
    formulation: str
    value: float
    steps: int
    reached_destination: bool
    trajectory: list[tuple[int, int]]

    def to_json_dict(self) -> dict[str, Any]:
        """The fields of ``uavqirl plan --json``: trajectory as a list of [ix, iy]."""
        return {
            "objective": self.objective,
            "formulation": self.formulation,
            "value": float(self.value),
            "steps": int(self.steps),
            "reached_destination": bool(self.reached_destination),
            "trajectory": [[int(ix), int(iy)] for ix, iy in self.trajectory],
        }
