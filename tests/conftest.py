"""Fixtures shared by the test files (the names they build on are in ``tests/shared.py``)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from tests.shared import ALGORITHMS, FORMULATIONS, PRESETS, TINY_TOML
from uavqirl import Scenario


@pytest.fixture(scope="session")
def tiny() -> Scenario:
    """The 3 x 3 scenario of ``TINY_TOML``."""
    return Scenario.from_toml(TINY_TOML)


@pytest.fixture(params=ALGORITHMS)
def algorithm(request: pytest.FixtureRequest) -> str:
    """Each built-in learner in turn."""
    return str(request.param)


@pytest.fixture(params=PRESETS)
def preset(request: pytest.FixtureRequest) -> str:
    """Each preset in turn."""
    return str(request.param)


@pytest.fixture(params=FORMULATIONS)
def formulation(request: pytest.FixtureRequest) -> str:
    """Each formulation in turn."""
    return str(request.param)


WARM_UP = (
    "from uavqirl.agents.training import warm_up; warm_up()",
    "from uavqirl.agents.team import TEAM_ALGORITHMS, train_team\n"
    "for algorithm in TEAM_ALGORITHMS:\n"
    "    for observation in ('own', 'others'):\n"
    "        train_team('team-paper-env1', algorithm, episodes=1, observation=observation,\n"
    "                   plan=False)\n",
)
"""Compile (or load) the learners' and the team learners' Numba kernels, which most test
files use: two processes, one a core, each its own kernels."""


def pytest_configure(config: pytest.Config) -> None:
    """With pytest-xdist, warm Numba's on-disk cache in the controller before the workers
    start, so that they load compiled kernels instead of compiling (and saving) the same ones
    at the same moment. A worker, or a run without xdist, does nothing here."""
    if hasattr(config, "workerinput") or not getattr(config.option, "numprocesses", None):
        return
    warming = [subprocess.Popen([sys.executable, "-c", code], env=dict(os.environ),
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
               for code in WARM_UP]
    for process in warming:
        _, err = process.communicate()
        if process.returncode:
            raise pytest.UsageError(f"warming the Numba kernels failed: {err.decode()[-2000:]}")
