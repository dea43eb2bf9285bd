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
from importlib.metadata import PackageNotFoundError, version
from types import ModuleType
from typing import TYPE_CHECKING, Any

from uavqirl.model.scenario import Scenario, ScenarioError, ScenarioWarning

try:
    __version__ = version("uavqirl")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0+unknown"

if TYPE_CHECKING:  # imported at first use (`__getattr__`), named here for type checkers
    from uavqirl.agents.training import train
    from uavqirl.model.planning import plan

__all__ = ["Scenario", "ScenarioError", "ScenarioWarning", "__version__", "plan", "train"]


def __getattr__(name: str) -> Any:
    # The planner and the learners are imported lazily: `import uavqirl` stays light.
    if name == "plan":
        from uavqirl.model.planning import plan

        return plan
    if name == "train":
        from uavqirl.agents.training import train

        return train
    raise AttributeError(f"module 'uavqirl' has no attribute {name!r}")


MOVED: dict[str, str] = {
    "uavqirl.scenario": "uavqirl.model.scenario",
    "uavqirl.channel": "uavqirl.model.channel",
    "uavqirl.mdp": "uavqirl.model.mdp",
    "uavqirl.env": "uavqirl.model.env",
    "uavqirl.planning": "uavqirl.model.planning",
    "uavqirl.quantum": "uavqirl.agents.quantum",
    "uavqirl.training": "uavqirl.agents.training",
    "uavqirl.sweep": "uavqirl.experiments.sweep",
    "uavqirl.backends": "uavqirl.experiments.backends",
    "uavqirl.store": "uavqirl.experiments.store",
    "uavqirl.report": "uavqirl.reporting.report",
    "uavqirl.plots": "uavqirl.reporting.plots",
    "uavqirl.textmap": "uavqirl.reporting.textmap",
    "uavqirl.reproduce": "uavqirl.studies.reproduce",
    "uavqirl.robustness": "uavqirl.studies.robustness",
}
"""Modules of the flat layout before the layers (docs/design.md) and where they live now.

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
    from uavqirl.model.env import register_envs

    register_envs()


_register()
