"""The pddl-folder suite, the skill libraries, and the plugin's registration."""

from __future__ import annotations

import ast
import subprocess
import sys

import pytest

from climb_core.contracts import check_contract
from climb_core.errors import PDDLError, SpecError
from climb_core.plugins import PluginHost
from climb_core.types import GroundAction
from climb_logical.blocksworld import BlocksworldSuite
from climb_logical.environment import LogicalEnvironment
from climb_logical.folder import PddlFolderSuite
from climb_logical.skills import BlocksworldSkills, GrippersSkills, HeavySkills, PddlActionSkills, python_name

DOMAIN = """(define (domain lights)
  (:requirements :strips :typing)
  (:types lamp)
  (:predicates (on ?l - lamp) (off ?l - lamp))
  (:action switch-on :parameters (?from - lamp)
    :precondition (off ?from) :effect (and (on ?from) (not (off ?from)))))
"""
PROBLEM = """(define (problem p{n}) (:domain lights)
  (:objects l1 l2 - lamp) (:init (off l1) (off l2)) (:goal (and (on l{n}))))
"""


@pytest.fixture
def folder(tmp_path):
    (tmp_path / "domain.pddl").write_text(DOMAIN)
    (tmp_path / "domain.nl").write_text("Lamps are on or off. You can switch a lamp on.\n")
    for n in (2, 1):
        (tmp_path / f"p0{n}.pddl").write_text(PROBLEM.format(n=n))
        (tmp_path / f"p0{n}.nl").write_text(f"Turn lamp l{n} on.\n")
    return tmp_path


def test_folder_suite_reads_the_benchmark_layout(folder):
    suite = PddlFolderSuite(path=str(folder), name="lights")
    check_contract("task_suite", suite, name="pddl-folder")
    assert suite.domain_description.startswith("Lamps are on or off.")
    assert suite.ground_truth_domain == DOMAIN and suite.skill_library == "pddl-actions"
    assert [(t.id, t.text, t.suite) for t in suite.tasks()] == [("p01", "Turn lamp l1 on.", "lights"), ("p02", "Turn lamp l2 on.", "lights")]
    env = LogicalEnvironment(suite=suite)
    env.reset(suite.tasks()[1])
    assert env.execute(GroundAction("switch_on", ("l2",))).ok and env.goal_reached()


@pytest.mark.parametrize("missing", ["domain.pddl", "domain.nl", "p02.nl"])
def test_folder_suite_names_a_missing_file(folder, missing):
    (folder / missing).unlink()
    with pytest.raises(SpecError, match=missing) as info:
        PddlFolderSuite(path=str(folder))
    assert str(folder) in str(info.value) and info.value.hint


def test_folder_suite_errors_for_no_folder_or_no_problems(tmp_path, folder):
    with pytest.raises(SpecError, match="does not exist"):
        PddlFolderSuite(path=str(tmp_path / "nowhere"))
    for f in folder.glob("p0*"):
        f.unlink()
    with pytest.raises(SpecError, match="no problem files"):
        PddlFolderSuite(path=str(folder))


@pytest.mark.parametrize("cls", [BlocksworldSkills, GrippersSkills, HeavySkills])
def test_fixed_skill_libraries(cls):
    library = cls()
    check_contract("skill_library", library)
    for skill in library.skills():
        ast.parse(skill.signature)  # what the language model reads is valid Python
        assert skill.docstring and library.implementation(skill.name) is None
    suite_domain = {"blocksworld": BlocksworldSuite}.get(library.name)
    if suite_domain:
        # The skills match the ground-truth actions name for name and arity for arity.
        derived = PddlActionSkills(domain=suite_domain.ground_truth_domain).skills()
        assert [(s.name, s.arity) for s in derived] == [(s.name, s.arity) for s in library.skills()]


def test_blocksworld_pickup_docstring():
    pickup = next(s for s in BlocksworldSkills().skills() if s.name == "pickup")
    assert pickup.signature.startswith("def pickup(ob):")
    assert "Pick up block ob from the table" in pickup.docstring


def test_pddl_actions_derives_skills_from_the_suite(folder):
    library = PddlActionSkills(suite=PddlFolderSuite(path=str(folder)))
    check_contract("skill_library", library)
    (skill,) = library.skills()
    assert skill.name == "switch_on" and [(p.name, p.type) for p in skill.parameters] == [("from_", "lamp")]
    ast.parse(skill.signature)
    assert "(off" not in skill.docstring  # the ground truth is not given away by default
    revealed = PddlActionSkills(domain=DOMAIN, conditions=True).skills()[0]
    assert "Requires: (off from)" in revealed.docstring and "Makes true: (on from)" in revealed.docstring


def test_pddl_actions_errors():
    with pytest.raises(Exception, match="no PDDL domain"):
        PddlActionSkills()
    with pytest.raises(PDDLError, match="domain"):
        PddlActionSkills(domain="(define (domain broken) (:action").skills()


def test_python_name():
    assert [python_name(n) for n in ("?from", "pick-up", "?x", "2nd")] == ["from_", "pick_up", "x", "_2nd"]


def test_plugin_registers_everything_through_the_entry_point():
    host = PluginHost.load()
    assert set(host.names("task_suite")) >= {"blocksworld", "grippers", "heavy", "pddl-folder"}
    assert set(host.names("skill_library")) >= {"blocksworld", "grippers", "heavy", "pddl-actions"}
    assert host.get("environment", "logical").distribution == "climb-logical"


def test_plugin_module_does_not_import_unified_planning():
    code = "import sys, climb_logical.plugin; print('unified_planning' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
