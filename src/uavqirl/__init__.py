"""uavqirl: trajectory planning for a UAV aerial base station collecting uplink data.

Quantum-inspired reinforcement learning (QiRL), Q-learning baselines, the exact optimum as
ground truth, and a Gymnasium environment ``uavqirl/UAVUplink-v0``.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
from importlib.machinery import ModuleSpec
from types import ModuleType
from typing import TYPE_CHECKING, Any

from uavqirl.model.scenarios.scenario import Scenario, ScenarioError, ScenarioWarning
from uavqirl.version import __version__

if TYPE_CHECKING:  # imported at first use (`__getattr__`), named here for type checkers
    from uavqirl.agents.training import train
    from uavqirl.model.planners.planning import plan
    from uavqirl.model.planners.team_interval import team_interval

__all__ = ["Scenario", "ScenarioError", "ScenarioWarning", "__version__", "plan",
           "team_interval", "train"]


def __getattr__(name: str) -> Any:
    # The planner and the learners are imported lazily: `import uavqirl` stays light.
    if name == "plan":
        from uavqirl.model.planners.planning import plan

        return plan
    if name == "team_interval":
        from uavqirl.model.planners.team_interval import team_interval

        return team_interval
    if name == "train":
        from uavqirl.agents.training import train

        return train
    raise AttributeError(f"module 'uavqirl' has no attribute {name!r}")


MOVED: dict[str, str] = {
    "uavqirl.scenario": "uavqirl.model.scenarios.scenario",
    "uavqirl.channel": "uavqirl.model.world.channel",
    "uavqirl.mdp": "uavqirl.model.uav.mdp",
    "uavqirl.env": "uavqirl.model.uav.env",
    "uavqirl.planning": "uavqirl.model.planners.planning",
    "uavqirl.quantum": "uavqirl.agents.quantum",
    "uavqirl.training": "uavqirl.agents.training",
    "uavqirl.sweep": "uavqirl.experiments.sweeps.sweep",
    "uavqirl.backends": "uavqirl.experiments.sweeps.backends",
    "uavqirl.store": "uavqirl.experiments.storage.store",
    "uavqirl.report": "uavqirl.reporting.documents.report",
    "uavqirl.plots": "uavqirl.reporting.figures.plots",
    "uavqirl.textmap": "uavqirl.reporting.figures.textmap",
    "uavqirl.reproduce": "uavqirl.studies.reproduce",
    "uavqirl.robustness": "uavqirl.studies.robustness",
    # Modules of model/, experiments/ and reporting/ before their rooms (docs/design.md).
    "uavqirl.experiments.atomic": "uavqirl.experiments.storage.atomic",
    "uavqirl.experiments.layout": "uavqirl.experiments.storage.layout",
    "uavqirl.experiments.locks": "uavqirl.experiments.storage.locks",
    "uavqirl.experiments.shards": "uavqirl.experiments.storage.shards",
    "uavqirl.experiments.store": "uavqirl.experiments.storage.store",
    "uavqirl.experiments.results": "uavqirl.experiments.storage.results",
    "uavqirl.experiments.sweep": "uavqirl.experiments.sweeps.sweep",
    "uavqirl.experiments.sweepfile": "uavqirl.experiments.sweeps.sweepfile",
    "uavqirl.experiments.runner": "uavqirl.experiments.sweeps.runner",
    "uavqirl.experiments.backends": "uavqirl.experiments.sweeps.backends",
    "uavqirl.experiments.signals": "uavqirl.experiments.sweeps.signals",
    "uavqirl.reporting.frames": "uavqirl.reporting.numbers.frames",
    "uavqirl.reporting.data": "uavqirl.reporting.numbers.data",
    "uavqirl.reporting.statistics": "uavqirl.reporting.numbers.statistics",
    "uavqirl.reporting.convergence": "uavqirl.reporting.numbers.convergence",
    "uavqirl.reporting.facts": "uavqirl.reporting.numbers.facts",
    "uavqirl.reporting.summary": "uavqirl.reporting.numbers.summary",
    "uavqirl.reporting.claims": "uavqirl.reporting.judgement.claims",
    "uavqirl.reporting.verdicts": "uavqirl.reporting.judgement.verdicts",
    "uavqirl.reporting.fieldmaps": "uavqirl.reporting.figures.fieldmaps",
    "uavqirl.reporting.citymaps": "uavqirl.reporting.figures.citymaps",
    "uavqirl.reporting.policymap": "uavqirl.reporting.figures.policymap",
    "uavqirl.reporting.maps": "uavqirl.reporting.figures.maps",
    "uavqirl.reporting.curves": "uavqirl.reporting.figures.curves",
    "uavqirl.reporting.plots": "uavqirl.reporting.figures.plots",
    "uavqirl.reporting.sensitivity": "uavqirl.reporting.figures.sensitivity",
    "uavqirl.reporting.team_figures": "uavqirl.reporting.figures.team_figures",
    "uavqirl.reporting.textmap": "uavqirl.reporting.figures.textmap",
    "uavqirl.reporting.report": "uavqirl.reporting.documents.report",
    "uavqirl.reporting.results": "uavqirl.reporting.documents.results",
    "uavqirl.reporting.tunings": "uavqirl.reporting.documents.tunings",
    "uavqirl.reporting.worlds": "uavqirl.reporting.documents.worlds",
    "uavqirl.reporting.team_report": "uavqirl.reporting.documents.team_report",
    "uavqirl.model.scenario": "uavqirl.model.scenarios.scenario",
    "uavqirl.model.scenario_format": "uavqirl.model.scenarios.scenario_format",
    "uavqirl.model.scenario_checks": "uavqirl.model.scenarios.checks",
    "uavqirl.model.uav_keys": "uavqirl.model.scenarios.uav_keys",
    "uavqirl.model.map_keys": "uavqirl.model.scenarios.map_keys",
    "uavqirl.model.energy_keys": "uavqirl.model.scenarios.energy_keys",
    "uavqirl.model.preset_files": "uavqirl.model.scenarios.preset_files",
    "uavqirl.model.channel": "uavqirl.model.world.channel",
    "uavqirl.model.fading": "uavqirl.model.world.fading",
    "uavqirl.model.shadowing": "uavqirl.model.world.shadowing",
    "uavqirl.model.energy": "uavqirl.model.world.energy",
    "uavqirl.model.maps": "uavqirl.model.world.maps",
    "uavqirl.model.citygen": "uavqirl.model.world.citygen",
    "uavqirl.model.png": "uavqirl.model.world.png",
    "uavqirl.model.mdp": "uavqirl.model.uav.mdp",
    "uavqirl.model.env": "uavqirl.model.uav.env",
    "uavqirl.model.team": "uavqirl.model.teams.team",
    "uavqirl.model.team_env": "uavqirl.model.teams.team_env",
    "uavqirl.model.planning": "uavqirl.model.planners.planning",
    "uavqirl.model.team_planning": "uavqirl.model.planners.team_planning",
}
"""Modules of the flat layout before the layers, and of the layers before their rooms
(docs/design.md), and where they live now.

``import uavqirl.sweep`` (or ``from uavqirl.report import build_report``) still works for
scripts written against the old paths: the old name is the new module itself (one object, so
that its attributes and any patch of them are shared), imported only when asked for.
"""


class _MovedModules(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Finds an old module path of `MOVED` and loads it as the module it moved to."""

    def find_spec(self, fullname: str, path: Any = None, target: Any = None
                  ) -> ModuleSpec | None:
        if fullname not in MOVED:
            return None
        return importlib.util.spec_from_loader(fullname, self)

    def create_module(self, spec: ModuleSpec) -> ModuleType:
        return importlib.import_module(MOVED[spec.name])

    def exec_module(self, module: ModuleType) -> None:
        """Nothing to run: the module was imported under its new name."""


if not any(isinstance(finder, _MovedModules) for finder in sys.meta_path):
    sys.meta_path.append(_MovedModules())


def _register() -> None:
    from uavqirl.model.uav.env import register_envs

    register_envs()


_register()
