"""Every path and module the docs name exists.

The docs are how a newcomer finds their way in the code, so a file moved or renamed
must not leave them pointing at nothing. Checked in README.md, CONTRIBUTING.md, docs/,
the bundled plugins' READMEs and the plugin template's README:

- repository paths (``climb_core/loop/climb.py``, ``specs/demo-offline.yaml``,
  ``prompts/*.txt``), relative to the repository root or, in a plugin's README, to the
  plugin's folder;
- dotted names under the core (``climb_core.store.model_store.ModelStore``): the longest
  importable module, then attributes;
- relative Markdown links (``[hooks](hooks.md#the-register-callback)``): the file.
"""

from __future__ import annotations

import glob
import importlib
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
ROOTS = ("climb_core", "plugins", "specs", "tests", "benchmarks", "docs", "examples", "prompts")
# A path: a known top folder, then path characters; a glob star is allowed, a placeholder
# such as climb-<x> or {name} is not a path and is skipped.
PATH = re.compile(r"(?<![\w/.-])((?:" + "|".join(ROOTS) + r")/[\w./*-]*)(?P<after>.?)")
DOTTED = re.compile(r"(?<![\w.])(climb_core(?:\.\w+)+)")
PLACEHOLDER = re.compile(r"(?<![A-Za-z])[A-Z]{3,}(?![a-z])")  # climb_NAME/world.py, tests/test_NAME.py
# Paths the docs show inside a new plugin's folder (the scaffold's output), not in this repository.
IN_A_NEW_PLUGIN = {"tests/test_desk_lamps.py"}
LINK = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")


def doc_files() -> list[Path]:
    """The Markdown files a user reads, in the repository."""
    files = [REPO / "README.md", REPO / "CONTRIBUTING.md"]
    files += sorted((REPO / "docs").rglob("*.md"))
    files += sorted(REPO.glob("plugins/*/README.md"))
    files += sorted((REPO / "climb_core" / "cli" / "templates").rglob("README*"))
    return [f for f in files if f.is_file()]


def _path_exists(text: str, base: Path) -> bool:
    text = text.rstrip(".")
    if "*" in text:
        return bool(glob.glob(str(base / text), recursive=True))
    return (base / text).exists()


def _resolves(dotted: str) -> bool:
    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ImportError:
            continue
        try:
            for attr in parts[cut:]:
                obj = getattr(obj, attr)
        except AttributeError:
            return False
        return True
    return False


def broken_references(doc: Path, label: str | None = None) -> list[str]:
    """What ``doc`` names that does not exist, each as ``label:line: name`` (the label is
    the doc's path in the repository unless given)."""
    plugin_dir = doc.parent if doc.parent.parent.name == "plugins" else None
    label = label or doc.relative_to(REPO).as_posix()
    out = []
    for number, line in enumerate(doc.read_text(encoding="utf-8").splitlines(), 1):
        where = f"{label}:{number}"
        for m in PATH.finditer(line):
            path = m.group(1)
            if m["after"] in ("<", "{") or PLACEHOLDER.search(path) or path in IN_A_NEW_PLUGIN:
                continue  # a placeholder (plugins/climb-<x>/), not a path
            bases = [REPO] + ([plugin_dir] if plugin_dir else [])
            if not any(_path_exists(path, b) for b in bases):
                out.append(f"{where}: {path}")
        for m in DOTTED.finditer(line):
            if not _resolves(m.group(1).rstrip(".")):
                out.append(f"{where}: {m.group(1)}")
        for m in LINK.finditer(line):
            target = m.group(1)
            if "://" in target or target.startswith("mailto:"):
                continue
            if not (doc.parent / target).exists():
                out.append(f"{where}: link {target}")
    return out


def test_the_docs_are_found():
    names = {f.relative_to(REPO).as_posix() for f in doc_files()}
    assert {"README.md", "docs/architecture.md", "docs/loop.md", "plugins/climb-tabletop/README.md"} <= names


@pytest.mark.parametrize("doc", doc_files(), ids=lambda p: p.relative_to(REPO).as_posix())
def test_every_path_and_module_a_doc_names_exists(doc):
    assert broken_references(doc) == []


def test_a_moved_module_is_caught(tmp_path):
    # The check itself can fail: a doc naming the old flat layout is reported, line and all,
    # while the new layout and a placeholder pass.
    doc = tmp_path / "old.md"
    doc.write_text("See climb_core/loop.py and `climb_core.modules.state_text`.\n"
                   "[spec](no-such-page.md), plugins/climb-<x>/ and climb_core/loop/climb.py\n"
                   "`climb_core.loop.language_modules.state_text`, prompts/*.txt\n", encoding="utf-8")
    assert broken_references(doc, "old.md") == [
        "old.md:1: climb_core/loop.py", "old.md:1: climb_core.modules.state_text", "old.md:2: link no-such-page.md"]


def test_the_core_keeps_a_dozen_modules_at_its_top_and_the_rest_in_subpackages():
    core = REPO / "climb_core"
    top = sorted(p.name for p in core.glob("*.py"))
    assert len(top) <= 12, top
    # Each subpackage says what is inside it, and the architecture page draws every one.
    architecture = (REPO / "docs" / "architecture.md").read_text(encoding="utf-8")
    for package in sorted(p.parent for p in core.glob("*/__init__.py")):
        assert importlib.import_module(f"climb_core.{package.name}").__doc__, package.name
        assert f"  {package.name}/" in architecture, package.name
        for module in package.glob("*.py"):
            if module.name != "__init__.py":
                assert module.name in architecture, f"{package.name}/{module.name}"
