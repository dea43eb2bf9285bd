"""``uavqirl plan`` for a team: the plan, the certified interval on the optimum, its gap.

Any team of two to `uavqirl.model.planners.team_interval.MAX_TEAM_UAVS` UAVs is planned by
`uavqirl.model.planners.team_interval.team_interval`: the best-response plan (the lower bound)
and the upper bound, and for two UAVs the exact optimum beside them, so that the bounds'
tightness is measured. ``--json`` for two UAVs keeps the fields of the exact plan
(`uavqirl.model.planners.team_planning.TeamPlan.to_json_dict`) and adds ``lower_bound``,
``upper_bound``, ``gap``, ``exact`` and ``bounds``; for three or more it is
`uavqirl.model.planners.team_interval.TeamInterval.to_json_dict`.
"""

from __future__ import annotations

from typing import Any

from uavqirl.cli.output import TEXT_WIDTH, cell_text, field_lines, json_text
from uavqirl.model.planners.team_interval import (
    TeamInterval,
    check_team_interval,
    interval_stages,
    team_interval,
)
from uavqirl.model.planners.team_planning import check_team_objective
from uavqirl.model.scenarios.scenario import Scenario

__all__ = ["plan_team_text", "team_interval_json", "team_interval_lines"]


def plan_team_text(scenario: Scenario, objective: str, formulation: str | None, *,
                   as_json: bool, progress: bool) -> str:
    """The output of ``uavqirl plan`` for a team (``progress``: a bar on stderr)."""
    check_team_objective(objective)
    result = (_with_progress(scenario, formulation) if progress
              else team_interval(scenario, formulation))
    if as_json:
        return json_text(team_interval_json(result))
    return "\n".join(team_interval_lines(scenario, result)) + "\n"


def _with_progress(scenario: Scenario, formulation: str | None) -> TeamInterval:
    """`team_interval` with a progress bar on stderr (its starts, bounds and steps).

    The bar appears with the first unit done, after every check: a refusal stays one line.
    """
    from uavqirl.experiments.sweeps.backends import ProgressBar

    check_team_interval(scenario, formulation)  # a refusal before the bar
    total = interval_stages(scenario)
    what = ("best-response starts, bounds, exact steps" if scenario.n_uavs == 2
            else "best-response starts, bounds")
    bars: list[ProgressBar] = []

    def advance(units: int) -> None:
        if not bars:
            bars.append(ProgressBar(total, desc=f"planning {scenario.name} ({what})"))
        bars[0](units)

    try:
        return team_interval(scenario, formulation, progress=advance)
    finally:
        for bar in bars:
            bar.close()


def team_interval_json(result: TeamInterval) -> dict[str, Any]:
    """``uavqirl plan --json`` of a team.

    Two UAVs: the exact plan's fields and the interval's; three or more:
    `TeamInterval.to_json_dict`.
    """
    if result.plan is None:
        return result.to_json_dict()
    interval = result.to_json_dict()
    return {**result.plan.to_json_dict(),
            **{k: interval[k] for k in ("lower_bound", "upper_bound", "gap", "exact", "bounds")}}


def _bound_text(v: float) -> str:
    """A bound to seven significant digits (the gap is often under 1 %)."""
    return f"{v:.7g}"


def team_interval_lines(scenario: Scenario, result: TeamInterval) -> list[str]:
    """The readable report of a team plan with its interval."""
    b = result.bounds
    upper = f"{_bound_text(result.upper_bound)} (the least of the three bounds below"
    bounds = (f"per-UAV {_bound_text(b.per_uav)}, per-user {_bound_text(b.per_user)}, "
              f"Lagrangian {_bound_text(b.lagrangian)}")
    if result.plan is not None:
        value = f"{_bound_text(result.value)} bit/s x steps (the exact optimum)"
        lower = (f"{_bound_text(result.lower_bound)} (the best-response plan's value, "
                 f"{_percent(result.value, result.lower_bound)} below the optimum)")
        upper += f"; {_percent(result.upper_bound, result.value)} above the optimum)"
    else:
        value = (f"{_bound_text(result.value)} bit/s x steps (the best-response plan, replayed; "
                 "not proved optimal)")
        lower = f"{_bound_text(result.lower_bound)} (the plan's value)"
        upper += ")"
    lines = field_lines([
        ("scenario", scenario.name),
        ("objective", f"return (the team return), formulation {result.formulation}"),
        ("value", value),
        ("lower bound", lower),
        ("upper bound", upper),
        ("bounds", bounds),
        ("gap", f"{100 * result.gap:.3g} % ((upper - lower) / upper)"),
        ("exact", "yes" if result.exact else f"no ({result.n_uavs} UAVs: the optimum lies "
                                              "in [lower bound, upper bound])"),
        ("steps", str(result.plan.steps if result.plan is not None
                      else result.response.steps)),
    ])
    arrived = result.plan.arrived if result.plan is not None else result.response.arrived
    failed = result.plan.failed if result.plan is not None else result.response.failed
    return lines + _uav_path_lines(result.trajectories, arrived, failed)


def _percent(high: float, low: float) -> str:
    """(high - low) / |high| in percent."""
    return f"{100 * (high - low) / abs(high):.3g} %" if high else "0 %"


def _uav_path_lines(trajectories: tuple[tuple[tuple[int, int], ...], ...],
                    arrived: tuple[bool, ...], failed: tuple[bool, ...]) -> list[str]:
    """Each UAV's summary line and its cells, start included, below it."""
    lines: list[str] = []
    for j, path in enumerate(trajectories):
        how = "arrives" if arrived[j] else "fails" if failed[j] else "still flying at the end"
        lines += ["", f"UAV {j}: {len(path) - 1} steps from {cell_text(path[0])} to "
                      f"{cell_text(path[-1])}, {how}; its cells, start included:",
                  *_cell_rows([cell_text(c) for c in path])]
    return lines


def _cell_rows(cells: list[str], indent: str = "  ") -> list[str]:
    """Cells one after the other in rows of at most `TEXT_WIDTH` columns, never split."""
    rows = [indent]
    for c in cells:
        if len(rows[-1]) > len(indent) and len(rows[-1]) + 1 + len(c) > TEXT_WIDTH:
            rows.append(indent)
        rows[-1] += ("" if rows[-1] == indent else " ") + c
    return rows
