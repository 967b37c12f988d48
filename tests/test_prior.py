"""The task-relevant slice of a stored world model and the union the store keeps
(climb_core.store.prior), on the BlocksWorld++ reference domain and the curriculum's tasks.

No model is involved: both functions are pure; the domains are parsed by unified-planning.
"""

from __future__ import annotations

import attrs
import pytest

from climb_core.errors import PDDLError
from climb_core.loop.language_modules import domain_predicates
from climb_core.pddl.parsing import check_domain
from climb_core.store.prior import acted_on, left_out, merge_into, relevant_slice, retired
from climb_core.system.spec import ClimbSettings
from climb_core.types import Task, WorldModel
from climb_tabletop import reference
from climb_tabletop.suite import BlocksworldPPSuite

#: The pyramid-only parts of the reference domain.
PYRAMID_ONLY = ("stack_on_two", "on-two")


@pytest.fixture(scope="module")
def stored():
    preds = tuple(attrs.evolve(p, grounding=f"def {p.name.replace('-', '_')}(state, *args):\n    return False\n")
                  for p in domain_predicates(reference.DOMAIN))
    return WorldModel(reference.DOMAIN, preds, version=7, task="pyramid-10")


@pytest.fixture(scope="module")
def tasks():
    return {t.id: t for t in BlocksworldPPSuite().tasks()}


def actions(domain):
    return {line.split()[1] for line in domain.replace("(:action", "\n(:action").splitlines() if line.startswith("(:action")}


def test_a_line_task_gets_the_basic_actions_and_its_own_placement(stored, tasks):
    part = relevant_slice(stored, tasks["line-ns"])
    check_domain(part.domain)
    assert actions(part.domain) == {"pickup", "putdown", "stack", "unstack", "place_behind"}
    assert "stack_on_two" in left_out(stored, part).actions and "on-two" in left_out(stored, part).predicates
    assert all(name not in part.domain for name in PYRAMID_ONLY)
    assert {p.name for p in part.predicates} == {"on", "ontable", "clear", "holding", "handempty", "behind", "movable"}
    # Kept predicates keep their grounding functions; the model keeps its version.
    assert all(p.grounding for p in part.predicates) and part.version == 7 and part.task == "pyramid-10"


def test_a_pyramid_task_keeps_the_bridge_and_the_row(stored, tasks):
    part = relevant_slice(stored, tasks["pyramid-6"])
    assert {"stack_on_two", "place_to_right_of"} <= actions(part.domain)
    assert "place_behind" not in actions(part.domain)


def test_a_task_that_names_an_action_keeps_it(stored):
    task = Task("x", "Use place between to put b3 between b1 and b2.")
    assert "place_between" in actions(relevant_slice(stored, task).domain)


def test_the_slice_is_deterministic_and_the_whole_model_when_nothing_is_left_out(stored, tasks):
    assert relevant_slice(stored, tasks["square"]) == relevant_slice(stored, tasks["square"])
    lean = WorldModel(relevant_slice(stored, tasks["line-ns"]).domain)
    assert relevant_slice(lean, tasks["line-ns"]) is lean
    assert relevant_slice(WorldModel("(define (domain broken"), tasks["line-ns"]).domain == "(define (domain broken"


def test_the_union_keeps_the_left_out_parts_and_the_tasks_changes(stored, tasks):
    part = relevant_slice(stored, tasks["line-ns"])
    # The task's model changes place_behind and adds a predicate.
    written_domain = part.domain.replace("(:predicates", "(:predicates (near ?a - block ?b - block)").replace(
        "(behind ?ob ?ref) (ontable ?ob)", "(behind ?ob ?ref) (near ?ob ?ref) (ontable ?ob)")
    near = attrs.evolve(stored.predicates[0], name="near", description="a and b stand side by side")
    written = WorldModel(written_domain, (*part.predicates, near))
    union = merge_into(stored, part, written)
    check_domain(union.domain)
    assert actions(union.domain) == actions(stored.domain)
    assert "(near ?ob ?ref)" in union.domain  # the task's change is kept
    assert {p.name for p in union.predicates} == {p.name for p in stored.predicates} | {"near"}
    on_two = next(p for p in union.predicates if p.name == "on-two")
    assert on_two == next(p for p in stored.predicates if p.name == "on-two")  # unchanged, grounding and all
    assert not left_out(stored, union)


def test_the_union_of_an_unsliced_model_is_the_written_one(stored, tasks):
    written = WorldModel(reference.DOMAIN.replace("(handempty) (movable ?ob)", "(handempty)"))
    assert merge_into(stored, stored, written) is written


def test_a_union_that_does_not_parse_is_an_error(stored, tasks):
    part = relevant_slice(stored, tasks["line-ns"])
    # The task's model gives clear a second argument: the left-out stack_on_two uses it with one.
    written = WorldModel(part.domain.replace("(clear ?x - block)", "(clear ?x - block ?y - block)")
                         .replace("(clear ?ob)", "(clear ?ob ?ob)").replace("(clear ?underob)", "(clear ?underob ?underob)"))
    check_domain(written.domain)
    with pytest.raises(PDDLError):
        merge_into(stored, part, written)


def test_prior_defaults_to_slice():
    assert ClimbSettings().prior == "slice"


# --------------------------------------------------------------------------- retired predicates


def test_a_mispredicted_predicate_is_struck_from_the_slice_and_said_so(stored, tasks):
    # The domain mispredicted movable in an earlier task, its grounding verified.
    worn = attrs.evolve(stored, mispredicted={"movable": 2})
    assert retired(worn) == {"movable"} and not retired(stored)
    assert not retired(attrs.evolve(stored, mispredicted={"movable": 1}))  # once is not enough
    part = relevant_slice(worn, tasks["line-ns"])
    check_domain(part.domain)
    assert "movable" not in part.domain and "movable" not in {p.name for p in part.predicates}
    # pickup keeps its other preconditions; place_behind its other effects.
    assert "(clear ?ob) (ontable ?ob) (handempty)" in part.domain and "(behind ?ob ?ref) (ontable ?ob)" in part.domain
    gone = left_out(worn, part)
    assert gone.retired == ("movable",) and "movable" not in gone.predicates
    assert "retired" in str(gone) and "movable" in str(gone)


def test_a_task_that_names_a_retired_predicate_keeps_it(stored):
    worn = attrs.evolve(stored, mispredicted={"movable": 2})
    task = Task("x", "Put b2 behind b1; b1 must stay movable.")
    part = relevant_slice(worn, task)
    assert "(movable ?ob)" in part.domain and not left_out(worn, part).retired


def test_the_union_keeps_a_retired_predicate_on_the_shelf(stored, tasks):
    worn = attrs.evolve(stored, mispredicted={"movable": 2})
    part = relevant_slice(worn, tasks["line-ns"])
    union = merge_into(worn, part, WorldModel(part.domain, part.predicates))
    check_domain(union.domain)
    # Declared with its grounding function, and no action of the union uses it any more:
    # the left-out place_to_right_of and place_between are struck too.
    assert next(p for p in union.predicates if p.name == "movable").grounding
    assert "(movable ?x - block)" in union.domain and "(movable ?ob)" not in union.domain
    assert "movable" not in acted_on(union.domain) and "on-two" in acted_on(union.domain)
    assert actions(union.domain) == actions(stored.domain)


def test_a_retired_predicate_written_back_is_kept_in_the_union(stored, tasks):
    worn = attrs.evolve(stored, mispredicted={"movable": 2})
    part = relevant_slice(worn, tasks["line-ns"])
    back = part.domain.replace("(:predicates", "(:predicates (movable ?x - block)").replace(
        "(clear ?ob) (ontable ?ob) (handempty)", "(clear ?ob) (ontable ?ob) (handempty) (movable ?ob)")
    union = merge_into(worn, part, WorldModel(back))
    check_domain(union.domain)
    assert "(movable ?ob)" in union.domain  # the task's pickup, and the left-out actions unchanged
    assert "(not (movable ?a))" in union.domain


def test_a_predicate_whose_function_a_kept_function_calls_comes_along(stored, tasks):
    # movable (pickup reads it) is grounded with behind, which no action the line-ew
    # slice keeps uses: behind must still be declared, its function there to be called.
    calls = "def movable(state, x):\n    return not any(behind(state, o, x) for o in state if o != x)\n"
    model = attrs.evolve(stored, predicates=tuple(attrs.evolve(p, grounding=calls) if p.name == "movable" else p
                                                  for p in stored.predicates))
    assert "place_behind" not in actions(relevant_slice(model, tasks["line-ew"]).domain)
    part = relevant_slice(model, tasks["line-ew"])
    assert "(behind ?x - block ?r - block)" in part.domain
    assert next(p for p in part.predicates if p.name == "behind").grounding
    assert "behind" not in left_out(model, part).predicates
    # Without the call, behind is left out as before.
    assert "behind" in left_out(stored, relevant_slice(stored, tasks["line-ew"])).predicates


def test_striking_a_retired_predicate_keeps_the_rest_of_each_condition():
    from climb_core.store.prior import _read, _text, _without

    domain = """(define (domain d) (:requirements :strips :typing :conditional-effects :negative-preconditions)
      (:types block)
      (:predicates (free ?x - block) (clear ?x - block) (holding ?x - block))
      (:action grab :parameters (?x - block)
        :precondition (and (clear ?x) (not (and (free ?x))) (free ?x))
        :effect (and (holding ?x) (not (free ?x)) (when (free ?x) (clear ?x)) (when (clear ?x) (free ?x)))))"""
    (action,) = _read(domain).actions
    struck = _without(action, frozenset({"free"}))
    assert _text(struck.expr[5]) == "(and (clear ?x))"
    assert _text(struck.expr[7]) == "(and (holding ?x) (when (and) (clear ?x)) (when (clear ?x) (and)))"
    assert struck.uses == {"clear", "holding"}
