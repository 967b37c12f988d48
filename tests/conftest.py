"""Shared fixtures of the core's tests."""

from __future__ import annotations

import importlib.metadata
import textwrap
from pathlib import Path

import pytest

from climb_core.plugins import PluginHost, set_host

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture
def fresh_host():
    """Build a plugin host with extra plugins for one test, installed as the process
    host for that test and dropped after it."""
    made = []

    def make(*extra, entry_points=None, builtins=True):
        host = PluginHost.load(entry_points=entry_points, extra=[(f"test-plugin-{i}", p) for i, p in enumerate(extra)],
                               builtins=builtins)
        set_host(host)
        made.append(host)
        return host

    yield make
    set_host(None)


@pytest.fixture
def fake_distribution(tmp_path, monkeypatch):
    """Write a distribution (dist-info with entry points, and its module) into a folder
    on sys.path, as pip would install it, without installing anything."""

    def make(dist_name: str, module_name: str, source: str, entry_name: str | None = None, version: str = "1.0"):
        site = tmp_path / "site"
        site.mkdir(exist_ok=True)
        (site / f"{module_name}.py").write_text(textwrap.dedent(source))
        info = site / f"{dist_name.replace('-', '_')}-{version}.dist-info"
        info.mkdir()
        (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist_name}\nVersion: {version}\n")
        (info / "entry_points.txt").write_text(f"[climb]\n{entry_name or dist_name} = {module_name}\n")
        monkeypatch.syspath_prepend(str(site))
        importlib.invalidate_caches()
        return site

    return make
