"""The README's figures: some figures of a reproduction redrawn smaller (`readme_figures`)."""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path

from uavqirl.model.scenarios.scenario import Scenario

__all__ = ["README_FIGURES", "readme_figures"]

README_FIGURES: tuple[tuple[str, str, str], ...] = (
    ("greedy", "", ""),
    ("fig3a", "", ""),
    ("trajectories", "paper-env1", "paper"),
    ("trajectories", "paper-env1", "arrive"),
    ("trajectories", "paper-env2", "paper"),
    ("trajectories", "paper-env2", "arrive"),
    ("policy", "paper-env1", "arrive"),
)
"""The figures `readme_figures` copies: (kind, scenario, formulation)."""


def readme_figures(results: str | Path, out: str | Path = "docs/figures", *, dpi: int = 200,
                   figures: Sequence[tuple[str, str, str]] = README_FIGURES) -> list[Path]:
    """Redraw some figures of a reproduction as PNGs at ``dpi``; returns their paths.

    These are the README's copies, smaller than the report's 300 dpi files, each written
    atomically.

    ``figures`` lists (kind, scenario, formulation), kind ``greedy`` (the greedy quality per
    checkpoint) or ``fig3a`` (Fig. 3(a); for both, scenario and formulation are ignored),
    ``trajectories`` or ``policy``; the files are named as the report's
    (``greedy_quality.png``, ``fig3a_returns.png``, ``fig3_trajectories_S_F.png``,
    ``qirl_policy_S_F.png``). Where the runs have several hyperparameter sets, the figures
    show the first (``tuned`` where present).
    """
    from uavqirl.experiments.storage.store import atomic_write_bytes
    from uavqirl.reporting.documents.report import ReportData
    from uavqirl.reporting.figures.plots import (
        fig3_trajectories,
        fig3a_returns,
        fig_greedy_quality,
        qirl_policy_map,
    )

    data = ReportData.from_dir(results)
    runs, optima = data.runs, data.optima
    paths = []
    for kind, scenario_name, formulation in figures:
        if kind == "greedy":
            fig, name = fig_greedy_quality(data.checkpoints), "greedy_quality"
        elif kind == "fig3a":
            fig = fig3a_returns(data.episodes, optima, scenarios=data.scenarios)
            name = "fig3a_returns"
        else:
            scenario = data.scenarios.get(scenario_name) or Scenario.load(scenario_name)
            if kind == "trajectories":
                mine = runs[(runs["scenario"] == scenario_name)
                            & (runs["formulation"] == formulation)]
                o = optima[(optima["scenario"] == scenario_name)
                           & (optima["formulation"] == formulation)].iloc[0]
                reference, label = ((o["esutr_trajectory"], "ESUTR optimum (problem (3))")
                                    if formulation == "arrive" else
                                    (o["optimum_return_trajectory"], "exact optimum (return)"))
                fig = fig3_trajectories(scenario, mine, reference, optimum_label=label)
                name = f"fig3_trajectories_{scenario_name}_{formulation}"
            elif kind == "policy":
                policy = data.policies[(scenario_name, formulation)]
                fig = qirl_policy_map(scenario, policy.probabilities, formulation,
                                      visits=policy.visits)
                name = f"qirl_policy_{scenario_name}_{formulation}"
            else:
                raise ValueError(f"figure kind {kind!r}: 'greedy', 'fig3a', 'trajectories' or "
                                 "'policy'")
        buffer = io.BytesIO()
        fig.savefig(buffer, format="png", dpi=dpi, metadata={"Software": None})
        path = Path(out) / f"{name}.png"
        atomic_write_bytes(path, buffer.getvalue())
        paths.append(path)
    return paths
