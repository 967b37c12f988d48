"""Shared fixtures: each default suite is generated once per test session."""

from __future__ import annotations

import pytest

from climb_logical.blocksworld import BlocksworldSuite
from climb_logical.grippers import GrippersSuite
from climb_logical.heavy import HeavySuite

SUITES = {"blocksworld": BlocksworldSuite, "grippers": GrippersSuite, "heavy": HeavySuite}


@pytest.fixture(scope="session")
def default_suites():
    """The three default suites (seed 0, 20 tasks), with their tasks generated."""
    suites = {name: cls() for name, cls in SUITES.items()}
    for suite in suites.values():
        suite.tasks()
    return suites
