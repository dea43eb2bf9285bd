"""Fixtures shared by the test files (the names they build on are in ``tests/shared.py``)."""

from __future__ import annotations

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
