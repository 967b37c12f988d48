"""The world-model store: round trips, history, diffs, crash safety, concurrent writers,
and ``climb-cli model show|diff|export``."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import click
import pytest
from click.testing import CliRunner

from climb_core.errors import ClimbError
from climb_core.cli.model_commands import model
from climb_core.store.model_store import ModelStore, StoreError, VersionInfo
from climb_core.types import Predicate, SkillParameter, WorldModel

REPO = Path(__file__).resolve().parents[1]

DOMAIN_1 = """(define (domain blocks)
  (:requirements :strips :typing)
  (:types block)
  (:predicates (on ?a - block ?b - block) (clear ?x - block))
  (:action stack :parameters (?a - block ?b - block)
    :precondition (and (clear ?a) (clear ?b))
    :effect (and (on ?a ?b) (not (clear ?b)))))
"""

DOMAIN_2 = DOMAIN_1.replace("(clear ?x - block))", "(clear ?x - block) (holding ?x - block))").replace(
    ":precondition (and (clear ?a) (clear ?b))", ":precondition (and (holding ?a) (clear ?b))")

ON = Predicate("on", (SkillParameter("a", "block"), SkillParameter("b", "block")), "a is on top of b",
               "def on(state, a, b):\n    return abs(state[a][2] - state[b][2] - 0.05) < 0.01\n")
CLEAR = Predicate("clear", (SkillParameter("x", "block"),), "nothing is on x",
                  "def clear(state, x):\n    return True\n")
HOLDING = Predicate("holding", (SkillParameter("x", "block"),), "the gripper holds x",
                    "def holding(state, x):\n    return state['held'] == x\n")


def _model_1() -> WorldModel:
    return WorldModel(DOMAIN_1, (ON, CLEAR))


def _model_2() -> WorldModel:
    clear2 = Predicate(CLEAR.name, CLEAR.parameters, "no block is on top of x", CLEAR.grounding)
    return WorldModel(DOMAIN_2, (ON, clear2, HOLDING))


def _child_env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO), env.get("PYTHONPATH", "")]))
    return env


# --------------------------------------------------------------------------- basics


def test_save_load_round_trip(tmp_path):
    store = ModelStore(tmp_path / "m")
    assert not store.exists()
    saved = store.save(_model_1(), task="p01", note="first")
    assert saved.version == 1 and saved.task == "p01"
    assert store.exists()

    loaded = ModelStore(tmp_path / "m").load()
    assert loaded == saved
    assert loaded.predicates == (ON, CLEAR)
    assert loaded.predicate("on").grounding == ON.grounding

    # The current version is readable at the top level, for people.
    assert (tmp_path / "m" / "domain.pddl").read_text() == DOMAIN_1
    top = json.loads((tmp_path / "m" / "predicates.json").read_text())
    assert top[0] == {"name": "on", "parameters": [{"name": "a", "type": "block"}, {"name": "b", "type": "block"}],
                      "description": "a is on top of b", "grounding": ON.grounding}
    meta = json.loads((tmp_path / "m" / "versions" / "0001" / "meta.json").read_text())
    assert meta["version"] == 1 and meta["task"] == "p01" and meta["note"] == "first" and meta["parent"] is None
    assert json.loads((tmp_path / "m" / "current.json").read_text()) == {"version": 1}


def test_versions_are_tagged_with_tasks(tmp_path):
    store = ModelStore(tmp_path)
    store.save(_model_1(), "p01")
    store.save(_model_2(), "p02", note="repaired stack")
    third = store.save(_model_2(), "p03")
    assert third.version == 3

    history = store.versions()
    assert [(v.version, v.task, v.note) for v in history] == [(1, "p01", ""), (2, "p02", "repaired stack"), (3, "p03", "")]
    assert all(isinstance(v, VersionInfo) and v.created for v in history)
    assert [v.parent for v in history] == [None, 1, 2]
    assert store.load().version == 3
    assert store.load(1).domain == DOMAIN_1 and store.load(1).task == "p01"
    assert store.load(2).predicate("holding") == HOLDING

    log = [json.loads(line) for line in (tmp_path / "log.jsonl").read_text().splitlines()]
    assert [(e["version"], e["task"], e["note"]) for e in log] == [(1, "p01", ""), (2, "p02", "repaired stack"), (3, "p03", "")]
    assert all(e["time"] for e in log)


def test_diff_shows_domain_lines_and_predicate_changes(tmp_path):
    store = ModelStore(tmp_path)
    store.save(_model_1(), "p01")
    store.save(_model_2(), "p02")
    text = store.diff(1, 2)
    assert "--- version 1/domain.pddl" in text and "+++ version 2/domain.pddl" in text
    assert "-    :precondition (and (clear ?a) (clear ?b))" in text
    assert "+    :precondition (and (holding ?a) (clear ?b))" in text
    assert "+ added   (holding ?x - block): the gripper holds x" in text
    assert "~ changed clear: description 'nothing is on x' -> 'no block is on top of x'" in text
    assert "changed on" not in text

    back = store.diff(2, 1)
    assert "- removed (holding ?x - block)" in back
    assert "domain.pddl: no changes" in store.diff(2, 2)


def test_grounding_change_is_reported(tmp_path):
    store = ModelStore(tmp_path)
    store.save(WorldModel(DOMAIN_1, (ON,)), "p01")
    store.save(WorldModel(DOMAIN_1, (Predicate("on", ON.parameters, ON.description, "def on(state, a, b):\n    return False\n"),)), "p02")
    assert "~ changed on: grounding changed" in store.diff(1, 2)


@pytest.mark.parametrize("make", ["missing", "empty", "file"])
def test_loading_nothing_is_a_clear_store_error(tmp_path, make):
    path = tmp_path / "store"
    if make == "empty":
        path.mkdir()
    elif make == "file":
        path.write_text("not a store")
    store = ModelStore(path)
    assert not store.exists()
    assert store.versions() == []
    with pytest.raises(StoreError) as info:
        store.load()
    assert isinstance(info.value, ClimbError)
    assert str(path) in info.value.message
    assert {"missing": "does not exist", "empty": "is empty", "file": "is a file"}[make] in info.value.message
    assert "climb.store" in info.value.hint


def test_unknown_version_names_the_versions_there_are(tmp_path):
    store = ModelStore(tmp_path)
    for i in range(3):
        store.save(_model_1(), f"p{i}")
    with pytest.raises(StoreError) as info:
        store.load(7)
    assert "no version 7" in info.value.message and "1-3" in info.value.hint
    with pytest.raises(StoreError):
        store.diff(1, 9)


# --------------------------------------------------------------------------- crash states


def test_corrupt_or_missing_current_falls_back_to_newest_complete_version(tmp_path):
    store = ModelStore(tmp_path)
    store.save(_model_1(), "p01")
    store.save(_model_2(), "p02")
    (tmp_path / "current.json").write_text('{"vers')  # torn (cannot happen with os.replace, but be safe)
    assert store.load().version == 2
    (tmp_path / "current.json").unlink()
    assert store.load().version == 2
    (tmp_path / "current.json").write_text('{"version": 1}')
    assert store.load().version == 1  # current.json is the truth while it is good


def test_incomplete_version_dirs_and_temp_leftovers_are_ignored_then_cleaned(tmp_path):
    store = ModelStore(tmp_path)
    store.save(_model_1(), "p01")
    versions = tmp_path / "versions"
    # A save killed before its rename leaves a temp dir; a numbered dir without meta.json
    # (a damaged disk, a hand edit) is not a complete version either.
    (versions / ".tmp-999-abc").mkdir()
    (versions / ".tmp-999-abc" / "domain.pddl").write_text("half")
    (versions / "0002").mkdir()
    (versions / "0002" / "domain.pddl").write_text("half")
    (tmp_path / ".current.json.tmp-deadbeef").write_text("{")
    assert store.load().version == 1
    assert [v.version for v in store.versions()] == [1]

    saved = store.save(_model_2(), "p02")
    assert saved.version == 3  # never reuses a number a directory already has
    assert not [n for n in os.listdir(versions) if n.startswith(".tmp-")]
    assert not [n for n in os.listdir(tmp_path) if ".tmp-" in n]
    assert [v.version for v in store.versions()] == [1, 3]
    assert store.load() == saved


_SAVE_LOOP = textwrap.dedent("""
    import os, sys
    from climb_core.store.model_store import ModelStore
    from climb_core.types import Predicate, SkillParameter, WorldModel
    store = ModelStore(sys.argv[1])
    prefix = sys.argv[2]
    count = int(sys.argv[3])
    sys.stdout.write("ready\\n"); sys.stdout.flush()
    i = 0
    while count < 0 or i < count:
        m = f"{prefix}-{i}"
        domain = "(define (domain d)\\n  ; marker " + m + "\\n" + "  (:predicates (p ?x - block)))\\n" * 40
        preds = tuple(Predicate(f"p{k}", (SkillParameter("x", "block"),), "marker " + m,
                                f"def p{k}(state, x):\\n    return {m!r} != ''\\n") for k in range(20))
        store.save(WorldModel(domain, preds), task=m, note="loop")
        i += 1
""")


def _spawn_saver(path: Path, prefix: str, count: int) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", _SAVE_LOOP, str(path), prefix, str(count)],
                            stdout=subprocess.PIPE, env=_child_env())


def _assert_consistent(wm: WorldModel) -> None:
    """Domain and predicates come from the same save: they carry the same marker as the task."""
    marker = wm.task
    assert marker
    assert f"; marker {marker}\n" in wm.domain
    assert len(wm.predicates) == 20
    assert all(p.description == f"marker {marker}" and repr(marker) in p.grounding for p in wm.predicates)


def test_sigkill_mid_save_always_leaves_a_loadable_store(tmp_path):
    path = tmp_path / "store"
    store = ModelStore(path)
    store.save(WorldModel("(define (domain d)\n  ; marker seed\n)", tuple(
        Predicate(f"p{k}", (SkillParameter("x", "block"),), "marker seed", "def p(state, x):\n    return 'seed' != ''\n")
        for k in range(20))), task="seed")
    rng = random.Random(1234)
    for kill in range(15):
        child = _spawn_saver(path, f"k{kill}", -1)
        assert child.stdout.readline() == b"ready\n"
        time.sleep(rng.uniform(0, 0.05))
        child.send_signal(signal.SIGKILL)
        child.wait()
        child.stdout.close()
        assert child.returncode == -signal.SIGKILL

        wm = ModelStore(path).load()
        _assert_consistent(wm)
        assert wm.version == ModelStore(path).current_version()

    history = store.versions()
    # How many saves fit in the kill delays depends on the disk's fsync speed; some must.
    assert len(history) > 1, "the children saved nothing before being killed; the kills tested nothing"
    # Every complete version, not only the current one, is whole.
    for info in history:
        wm = store.load(info.version)
        assert wm.task == info.task
        _assert_consistent(wm)
    # The next save cleans whatever the kills left behind and carries on numbering.
    last = store.save(store.load(), task="after")
    assert last.version == max(v.version for v in history) + 1
    assert not [n for n in os.listdir(path / "versions") if not n.isdigit()]
    assert not [n for n in os.listdir(path) if ".tmp-" in n]
    for line in (path / "log.jsonl").read_text().splitlines()[-1:]:
        assert json.loads(line)["task"] == "after"


def test_two_concurrent_writers_lose_no_version(tmp_path):
    path = tmp_path / "store"
    children = [_spawn_saver(path, who, 20) for who in ("a", "b")]
    for child in children:
        assert child.stdout.readline() == b"ready\n"
    for child in children:
        assert child.wait(timeout=60) == 0
        child.stdout.close()

    store = ModelStore(path)
    history = store.versions()
    assert [v.version for v in history] == list(range(1, 41))
    assert sorted(v.task for v in history) == sorted(f"{w}-{i}" for w in "ab" for i in range(20))
    for who in "ab":  # each writer's saves are numbered in the order it made them
        mine = [v.version for v in history if v.task.startswith(who + "-")]
        assert [int(v.task.split("-")[1]) for v in history if v.task.startswith(who + "-")] == list(range(20))
        assert mine == sorted(mine)
    for info in history:
        _assert_consistent(store.load(info.version))
    log = [json.loads(line) for line in (path / "log.jsonl").read_text().splitlines()]
    assert sorted(e["version"] for e in log) == list(range(1, 41))
    assert store.load().version == 40


# --------------------------------------------------------------------------- climb-cli model


@pytest.fixture
def two_versions(tmp_path):
    path = tmp_path / "store"
    store = ModelStore(path)
    store.save(_model_1(), "p01", note="generated")
    store.save(_model_2(), "p02", note="repaired")
    return path


def test_model_show(two_versions):
    result = CliRunner().invoke(model, ["show", str(two_versions)])
    assert result.exit_code == 0, result.output
    out = result.output
    assert "version 2 (current), from task p02" in out
    assert "(holding ?a) (clear ?b)" in out
    assert "(holding ?x - block)" in out and "the gripper holds x" in out
    assert "    def holding(state, x):" in out and "        return state['held'] == x" in out
    assert "parameters:  a: block, b: block" in out
    assert "   1  " in out and "task p01" in out and "— generated" in out
    assert "*    2" in out and "task p02" in out

    old = CliRunner().invoke(model, ["show", str(two_versions), "--version", "1"])
    assert old.exit_code == 0, old.output
    assert "version 1 (current is 2), from task p01" in old.output
    assert "holding" not in old.output.split("== history")[0]


def test_model_diff(two_versions):
    default = CliRunner().invoke(model, ["diff", str(two_versions)])
    assert default.exit_code == 0, default.output
    assert "--- version 1/domain.pddl" in default.output and "+ added   (holding ?x - block)" in default.output

    explicit = CliRunner().invoke(model, ["diff", str(two_versions), "2", "1"])
    assert explicit.exit_code == 0, explicit.output
    assert "- removed (holding ?x - block)" in explicit.output


def test_model_export(two_versions, tmp_path):
    out = tmp_path / "model.json"
    result = CliRunner().invoke(model, ["export", str(two_versions), "--out", str(out)])
    assert result.exit_code == 0, result.output
    data = json.loads(out.read_text())
    assert data["version"] == 2 and data["task"] == "p02" and data["domain"] == DOMAIN_2
    assert [p["name"] for p in data["predicates"]] == ["on", "clear", "holding"]
    assert data["predicates"][2]["grounding"] == HOLDING.grounding

    pddl = tmp_path / "domain-v1.txt"
    result = CliRunner().invoke(model, ["export", str(two_versions), "--out", str(pddl), "--version", "1", "--format", "pddl"])
    assert result.exit_code == 0, result.output
    assert pddl.read_text() == DOMAIN_1


def test_model_commands_raise_climb_errors_with_hints(tmp_path):
    empty = tmp_path / "nothing"
    result = CliRunner().invoke(model, ["show", str(empty)])
    assert isinstance(result.exception, StoreError) and result.exception.hint

    store = ModelStore(tmp_path / "one")
    store.save(_model_1(), "p01")
    result = CliRunner().invoke(model, ["diff", str(tmp_path / "one")])
    assert isinstance(result.exception, ClimbError) and "nothing before it" in result.exception.message

    result = CliRunner().invoke(model, ["export", str(tmp_path / "one"), "--out", str(tmp_path / "no" / "dir.json")])
    assert isinstance(result.exception, ClimbError) and "does not exist" in result.exception.message

    # Under climb-cli's group the error is printed with its hint and exit code 2.
    from climb_core.cli.main import _Group

    @click.group(cls=_Group)
    def top() -> None:
        pass

    top.add_command(model)
    result = CliRunner().invoke(top, ["model", "show", str(empty)])
    assert result.exit_code == 2
    assert "error: no world-model store" in result.output and "hint:" in result.output
