"""PDDL helpers: parsing with located errors, simulation, and reading a state's atoms."""

from __future__ import annotations

from pathlib import Path

import pytest

import climb_core.pddl.parsing as pddl
from climb_core.errors import PDDLError
from climb_core.types import GroundAction

DOMAIN = (Path(__file__).parent / "data" / "blocks-domain.pddl").read_text()
PROBLEM = """(define (problem p1) (:domain bw) (:objects a b c)
 (:init (ontable a) (ontable b) (on c a) (clear c) (clear b) (handempty))
 (:goal (and (on a b) (on b c))))"""


def slow_atoms(sim):
    em = sim.problem.environment.expression_manager
    out = set()
    for fluent in sim.problem.fluents:
        for objs in pddl._groundings(sim.problem, fluent):
            if sim.state.get_value(em.FluentExp(fluent, [em.ObjectExp(o) for o in objs])).bool_constant_value():
                out.add(f"({' '.join([fluent.name, *(o.name for o in objs)])})")
    return frozenset(out)


def test_atoms_read_from_stored_values_match_asking_every_grounding():
    sim = pddl.Simulation(DOMAIN, PROBLEM)
    plan = ["(unstack c a)", "(putdown c)", "(pickup b)", "(stack b c)", "(pickup a)", "(stack a b)"]
    assert sim.atoms() == slow_atoms(sim)
    for text in plan:
        assert sim.apply(GroundAction.parse(text)).ok
        assert sim.atoms() == slow_atoms(sim)
    assert sim.goal_holds() and sim.unsatisfied_goals() == ()


def test_inapplicable_action_names_the_conditions_and_changes_nothing():
    sim = pddl.Simulation(DOMAIN, PROBLEM)
    before = sim.atoms()
    outcome = sim.apply(GroundAction("pickup", ("a",)))
    assert not outcome.ok and outcome.unsatisfied == ("(clear a)",)
    assert sim.atoms() == before
    assert not sim.apply(GroundAction("fly", ("a",))).ok
    assert "takes 2" in sim.apply(GroundAction("stack", ("a",))).message
    assert sim.unsatisfied_goals() == ("(on a b)", "(on b c)")


def test_parse_errors_name_the_file_and_line():
    with pytest.raises(PDDLError) as err:
        pddl.parse_problem(DOMAIN, PROBLEM.replace("(on c a)", "(onn c a)"))
    assert "problem PDDL" in err.value.message and err.value.line == 2
    with pytest.raises(PDDLError, match="domain PDDL"):
        pddl.parse_domain(DOMAIN.replace("(holding ?x))", "(holdin ?x))", 1))


def test_requirements_default_to_strips():
    assert pddl.requirements("(define (domain d) (:predicates (p)))") == frozenset({":strips"})
    assert pddl.requirements(DOMAIN) == frozenset({":strips"})


def test_hyphenated_actions_match_python_skill_names():
    domain = DOMAIN.replace("pickup", "pick-up")
    sim = pddl.Simulation(domain, PROBLEM)
    assert sim.apply(GroundAction("pick_up", ("b",))).ok
