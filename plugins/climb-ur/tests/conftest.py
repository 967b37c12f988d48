"""Shared fixtures of the climb-ur tests."""

from __future__ import annotations

import pytest

from climb_ur import fake


@pytest.fixture
def fake_modules(monkeypatch):
    """Fake ``rtde_control`` / ``rtde_receive`` modules where the driver imports them."""
    import sys

    monkeypatch.delitem(sys.modules, "rtde_control", raising=False)
    monkeypatch.delitem(sys.modules, "rtde_receive", raising=False)
    fake.install()
    yield fake
    fake.ROBOTS.clear()
