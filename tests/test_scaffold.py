"""``climb-cli plugin new``: the plugin it writes installs with pip, is listed without
errors, passes its own tests and composes its spec; bad names are refused clearly."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from click.testing import CliRunner

from climb_core.cli.main import cli
from climb_core.cli.scaffold import new_plugin, placeholders

REPO = Path(__file__).resolve().parents[1]
# The venv's console script, as a person would type it.
CLI = [str(Path(sys.executable).with_name("climb-cli"))]
NAME = "scaffold-lamps"  # unlikely to clash with an installed plugin


def run(args, cwd, check=True):
    """Run a command; on failure show what it printed."""
    out = subprocess.run(args, cwd=cwd, capture_output=True, text=True, timeout=300)
    if check and out.returncode != 0:
        pytest.fail(f"{' '.join(map(str, args))} exited {out.returncode}\n--- stdout\n{out.stdout}\n--- stderr\n{out.stderr}")
    return out


def test_a_new_plugin_installs_lists_tests_and_composes(tmp_path):
    result = CliRunner().invoke(cli, ["plugin", "new", NAME, "--dir", str(tmp_path)])
    assert result.exit_code == 0, result.output
    target = tmp_path / f"climb-{NAME}"
    assert f"created {target}" in result.output
    assert "pip install -e '.[test]'" in result.output and f"climb-cli plugins check {NAME}" in result.output
    package = target / "climb_scaffold_lamps"
    for rel in ("pyproject.toml", "README.md", "spec.yaml", "tests/test_scaffold_lamps.py"):
        assert (target / rel).is_file(), rel
    for rel in ("__init__.py", "plugin.py", "world.py"):
        assert (package / rel).is_file(), rel
    leftover = [str(p) for p in target.rglob("*") if p.is_file() and ("{{" in p.read_text() or "{{" in p.name)]
    assert not leftover, f"placeholders left in {leftover}"

    run([sys.executable, "-m", "pip", "install", "--no-deps", "--no-build-isolation", "-q", "-e", str(target)], cwd=target)
    try:
        infos = json.loads(run([*CLI, "plugins", "list", "--json"], cwd=tmp_path).stdout)
        mine = next((i for i in infos if i["distribution"] == f"climb-{NAME}"), None)
        assert mine is not None, [i["distribution"] for i in infos]
        assert mine["name"] == NAME and mine["errors"] == []
        assert {(c["kind"], c["name"]) for c in mine["components"]} == {
            ("environment", NAME), ("skill_library", NAME), ("task_suite", NAME)}
        # Its own tests: the conformance checks, and composing spec.yaml.
        tests = run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider"], cwd=target)
        assert "8 passed" in tests.stdout, tests.stdout
        composed = run([*CLI, "compose", "spec.yaml", "-q", "--run-dir", str(tmp_path / "run")], cwd=target)
        assert "3/3 tasks solved" in composed.stdout
        checked = run([*CLI, "plugins", "check", NAME], cwd=target)
        assert "0 failed" in checked.stdout and f"check_world_follows_domain (suite {NAME}, task p01)" in checked.stdout
        # A stuck lamp no task has is refused, naming the YAML path.
        stuck = run([*CLI, "compose", "spec.yaml", "--set", "environment.stuck=l1"], cwd=target, check=False)
        assert stuck.returncode == 2 and "has no lamp 'l1' to make stuck" in stuck.stderr, stuck.stderr
    finally:
        run([sys.executable, "-m", "pip", "uninstall", "-y", "-q", f"climb-{NAME}"], cwd=tmp_path, check=False)


@pytest.mark.parametrize("name, message", [
    ("Lamps", "is not a plugin name"),
    ("my lamps", "is not a plugin name"),
    ("2lamps", "is not a plugin name"),
    ("lamps-", "is not a plugin name"),
    ("lamps.py", "is not a plugin name"),
    ("climb-lamps", "give the name without the prefix: climb-cli plugin new lamps"),
])
def test_bad_names_are_refused(tmp_path, name, message):
    result = CliRunner().invoke(cli, ["plugin", "new", name, "--dir", str(tmp_path)])
    assert result.exit_code == 2 and message in result.output
    assert not any(tmp_path.iterdir()), "nothing is written for a refused name"


def test_an_existing_folder_is_not_overwritten(tmp_path):
    (tmp_path / "climb-lamps").mkdir()
    (tmp_path / "climb-lamps" / "mine.txt").write_text("keep")
    result = CliRunner().invoke(cli, ["plugin", "new", "lamps", "--dir", str(tmp_path)])
    assert result.exit_code == 2 and "already exists; plugin new does not overwrite anything" in result.output
    assert [p.name for p in (tmp_path / "climb-lamps").iterdir()] == ["mine.txt"]


def test_a_missing_dir_is_an_error(tmp_path):
    result = CliRunner().invoke(cli, ["plugin", "new", "lamps", "--dir", str(tmp_path / "nope")])
    assert result.exit_code == 2 and "is not a folder (it does not exist)" in result.output


def test_names_map_to_distribution_package_and_classes(tmp_path):
    assert placeholders("desk-lamps") == {"{{name}}": "desk-lamps", "{{package}}": "climb_desk_lamps",
                                          "{{module}}": "desk_lamps", "{{Title}}": "DeskLamps"}
    target = new_plugin("desk_lamps", tmp_path)
    assert target.name == "climb-desk_lamps"
    assert "class DeskLampsWorld" in (target / "climb_desk_lamps" / "world.py").read_text()


def test_a_built_wheel_carries_the_templates_the_prompts_and_the_conformance_corpus(tmp_path):
    # Package data is easy to lose in a non-editable install: build the wheel from a copy
    # (a build writes build/ into its source folder) and look inside.
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(REPO / name, src / name)
    shutil.copytree(REPO / "climb_core", src / "climb_core", ignore=shutil.ignore_patterns("__pycache__"))
    run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(tmp_path / "out"), str(src)],
        cwd=src)
    (wheel,) = (tmp_path / "out").glob("climb_core-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    templates = {p.relative_to(REPO).as_posix() for p in (REPO / "climb_core" / "cli" / "templates").rglob("*.tmpl")}
    prompts = {p.relative_to(REPO).as_posix() for p in (REPO / "climb_core" / "loop" / "prompts").glob("*.txt")}
    corpus = {p.relative_to(REPO).as_posix() for p in (REPO / "climb_core" / "testing_data").iterdir() if p.is_file()}
    assert templates and templates <= names, sorted(templates - names)
    assert corpus and corpus <= names, sorted(corpus - names)
    assert len(prompts) == 5 and prompts <= names, sorted(prompts - names)
    # Every subpackage of the core is in the wheel, not only the top-level modules.
    packages = {p.parent.relative_to(REPO).as_posix() for p in (REPO / "climb_core").rglob("__init__.py")}
    assert {f"{p}/__init__.py" for p in packages} <= names, sorted({f"{p}/__init__.py" for p in packages} - names)
