"""uavqirl: trajectory planning for a UAV aerial base station collecting uplink data.

Quantum-inspired reinforcement learning (QiRL), Q-learning baselines, the exact optimum as
ground truth, and a Gymnasium environment ``uavqirl/UAVUplink-v0``.

``import uavqirl`` imports nothing heavy (no NumPy, no Gymnasium): `Scenario`, `plan`, `train`
and the others of ``__all__`` are imported when first asked for, and the environment is
registered with Gymnasium as soon as Gymnasium is imported (at once if it already is). The
console script (`uavqirl.cli.console`) relies on this: it is imported with the package, before
it can catch a Ctrl-C.
"""

from __future__ import annotations

import sys
from importlib.machinery import ModuleSpec

# `typing` costs more than the rest of this module (it imports re, enum, collections, ...):
# names for annotations only.
TYPE_CHECKING = False
if TYPE_CHECKING:
    from types import ModuleType
    from typing import Any

    from uavqirl.agents.training import train
    from uavqirl.model.planning import plan
    from uavqirl.model.scenario import Scenario, ScenarioError, ScenarioWarning

    __version__: str

    from importlib.abc import Loader as _Loader
else:
    _Loader = object  # the protocol alone: `importlib.abc` is not imported at run time

__all__ = ["Scenario", "ScenarioError", "ScenarioWarning", "__version__", "plan", "train"]

_LAZY = {
    "Scenario": "uavqirl.model.scenario",
    "ScenarioError": "uavqirl.model.scenario",
    "ScenarioWarning": "uavqirl.model.scenario",
    "plan": "uavqirl.model.planning",
    "train": "uavqirl.agents.training",
}


def __getattr__(name: str) -> Any:
    """The public names, imported at first use (so that ``import uavqirl`` stays light)."""
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value  # the next access is a plain attribute
        return value
    if name == "__version__":
        from importlib.metadata import PackageNotFoundError, version

        try:
            found = version("uavqirl")
        except PackageNotFoundError:  # pragma: no cover - running from a source tree
            found = "0.0.0+unknown"
        globals()["__version__"] = found
        return found
    raise AttributeError(f"module 'uavqirl' has no attribute {name!r}")


def __dir__() -> list[str]:
    """The module's names, the lazy ones included."""
    return sorted({*globals(), *__all__})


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


class _MovedModules(_Loader):
    """Finds an old module path of `MOVED` and loads it as the module it moved to.

    A meta path finder and its loader (the protocols of `importlib.abc`, which is not imported
    for them: it costs more than this whole module).
    """

    def find_spec(self, fullname: str, path: Any = None, target: Any = None
                  ) -> ModuleSpec | None:
        if fullname not in MOVED:
            return None
        return ModuleSpec(fullname, self)

    def create_module(self, spec: ModuleSpec) -> ModuleType:
        import importlib

        return importlib.import_module(MOVED[spec.name])

    def exec_module(self, module: ModuleType) -> None:
        """Nothing to run: the module was imported under its new name."""


# ---------------------------------------------------------------------------------------------
# The Gymnasium environment, registered when Gymnasium is imported
# ---------------------------------------------------------------------------------------------
ENV_ID = "uavqirl/UAVUplink-v0"
"""The environment's id (`uavqirl.model.env.ENV_ID`, which a test compares with this one)."""


def _register_env(gymnasium: Any) -> None:
    """Register ``uavqirl/UAVUplink-v0`` with an imported Gymnasium (idempotent).

    The entry point is a string: `uavqirl.model.env` is imported by the first `gymnasium.make`.
    No ``max_episode_steps``: the environment truncates itself (as `uavqirl.model.env.register_envs`
    registers it; either may come first).
    """
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="uavqirl.model.env:UAVUplinkEnv")


class _WhenGymnasiumIsImported:
    """A meta path finder that registers the environment once Gymnasium's package has run.

    It finds Gymnasium's spec as the finders after it would and gives the spec a loader that
    puts the real loader back, runs it, then registers. A spec found but never loaded (a mere
    ``importlib.util.find_spec``) leaves the finder in place for the real import.
    """

    def __init__(self) -> None:
        self.searching = False

    def find_spec(self, fullname: str, path: Any = None, target: Any = None
                  ) -> ModuleSpec | None:
        if fullname != "gymnasium" or self.searching:
            return None
        self.searching = True
        try:
            for finder in sys.meta_path:
                if finder is self:
                    continue
                spec = finder.find_spec(fullname, path, target)
                if spec is not None:
                    break
            else:
                return None
        finally:
            self.searching = False
        if spec.loader is None:
            return spec
        spec.loader = _RegisteringLoader(spec.loader, spec, self)
        return spec


class _RegisteringLoader(_Loader):
    """Gymnasium's loader for one import, followed by the registration."""

    def __init__(self, loader: Any, spec: ModuleSpec, finder: _WhenGymnasiumIsImported) -> None:
        self.loader, self.spec, self.finder = loader, spec, finder

    def create_module(self, spec: ModuleSpec) -> ModuleType | None:
        module: ModuleType | None = self.loader.create_module(spec)
        return module

    def exec_module(self, module: ModuleType) -> None:
        # The real loader from here on: Gymnasium's module and spec never keep this one.
        self.spec.loader = module.__loader__ = self.loader
        if self.finder in sys.meta_path:
            sys.meta_path.remove(self.finder)
        self.loader.exec_module(module)
        _register_env(module)


if not any(isinstance(finder, _MovedModules) for finder in sys.meta_path):
    sys.meta_path.append(_MovedModules())
if "gymnasium" in sys.modules:
    _register_env(sys.modules["gymnasium"])
elif not any(isinstance(finder, _WhenGymnasiumIsImported) for finder in sys.meta_path):
    sys.meta_path.insert(0, _WhenGymnasiumIsImported())
