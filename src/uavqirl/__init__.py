"""uavqirl: trajectory planning for a UAV aerial base station collecting uplink data.

Quantum-inspired reinforcement learning (QiRL), Q-learning baselines, the exact optimum as
ground truth, and a Gymnasium environment ``uavqirl/UAVUplink-v0``.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version
from typing import Any

from uavqirl.scenario import Scenario, ScenarioError, ScenarioWarning

try:
    __version__ = version("uavqirl")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0+unknown"

__all__ = ["Scenario", "ScenarioError", "ScenarioWarning", "__version__", "plan", "train"]


def __getattr__(name: str) -> Any:
    # The planner and the learners are imported lazily: `import uavqirl` stays light.
    if name == "plan":
        from uavqirl.planning import plan

        return plan
    if name == "train":
        from uavqirl.training import train

        return train
    raise AttributeError(f"module 'uavqirl' has no attribute {name!r}")


def _register() -> None:
    from uavqirl.env import register_envs

    register_envs()


_register()
