"""Why the planner found no plan: relaxed reachability on problems the real Fast Downward
proves unsolvable (climb_core.pddl.diagnosis)."""

from __future__ import annotations

import pytest

from climb_core.pddl.diagnosis import MAX_GROUND_ACTIONS, diagnose_unsolvable
from climb_core.pddl.planning import solve_with_unified_planning
from climb_core.types import PlanStatus

BLOCKS = """(define (domain blocks)
  (:requirements :strips :typing :negative-preconditions)
  (:types block)
  (:predicates (on ?x - block ?y - block) (ontable ?x - block) (clear ?x - block)
               (holding ?x - block) (handempty) EXTRA)
  (:action pickup
    :parameters (?ob - block)
    :precondition (and (ontable ?ob) (clear ?ob) (handempty))
    :effect (and (holding ?ob) (not (ontable ?ob)) (not (clear ?ob)) (not (handempty))))
  (:action putdown
    :parameters (?ob - block)
    :precondition (holding ?ob)
    :effect (and (ontable ?ob) (clear ?ob) (handempty) (not (holding ?ob))))
  (:action stack
    :parameters (?ob - block ?underob - block)
    :precondition (and (holding ?ob) (clear ?underob) STACK_NEEDS)
    :effect (and (on ?ob ?underob) (clear ?ob) (handempty) (not (holding ?ob)) (not (clear ?underob))))
  (:action unstack
    :parameters (?ob - block ?underob - block)
    :precondition (and (on ?ob ?underob) (clear ?ob) (handempty))
    :effect (and (holding ?ob) (clear ?underob) (not (on ?ob ?underob)) (not (clear ?ob)) (not (handempty))))
  MORE_ACTIONS)"""


def domain(extra_predicates: str = "", stack_needs: str = "", more_actions: str = "") -> str:
    return (BLOCKS.replace("EXTRA", extra_predicates).replace("STACK_NEEDS", stack_needs)
            .replace("MORE_ACTIONS", more_actions))


def problem(blocks: int, goal: str, init: str = "") -> str:
    names = " ".join(f"b{i}" for i in range(1, blocks + 1))
    table = " ".join(f"(ontable b{i}) (clear b{i})" for i in range(1, blocks + 1))
    return (f"(define (problem p) (:domain blocks) (:objects {names} - block)\n"
            f"  (:init {table} (handempty) {init})\n  (:goal (and {goal})))")


def proven_unsolvable(d: str, p: str) -> None:
    result = solve_with_unified_planning("fast-downward", d, p, 30, planner_name="fast-downward")
    assert result.status is PlanStatus.UNSOLVABLE, result


def test_a_precondition_false_at_the_start_and_never_added_is_named():
    # The kind of repair seen after an out-of-reach failure: stacking now needs the block
    # below to be reachable, which the initial state lacks and no action adds.
    d = domain("(reachable ?x - block)", "(reachable ?underob)")
    p = problem(3, "(on b2 b3) (ontable b1)")
    proven_unsolvable(d, p)
    found = diagnose_unsolvable(d, p)
    assert found.goal_atoms == 2 and [g.atom for g in found.unreachable] == ["(on b2 b3)"]
    (goal,) = found.unreachable
    assert goal.adder_count == 1 and goal.adders[0].action == "(stack b2 b3)"
    assert goal.adders[0].missing == ("(reachable b3)",)
    assert found.never_added == ("(reachable b3)",)
    assert found.text() == (
        "Why, ignoring delete effects: 1 of 2 goal atoms can never hold, even if no action deleted anything:\n"
        "- (on b2 b3): added only by (stack b2 b3), which needs (reachable b3)\n"
        "These never hold, since the initial state lacks them and no action adds them: (reachable b3)")


def test_a_goal_no_action_adds_is_said_so():
    d = domain().replace(":effect (and (on ?ob ?underob) (clear ?ob)", ":effect (and (clear ?ob)")
    assert d != domain()  # stacking no longer puts the block on the other
    p = problem(3, "(on b2 b3)")
    proven_unsolvable(d, p)
    assert diagnose_unsolvable(d, p).text().splitlines()[1] == "- (on b2 b3): no action adds it"


def test_an_equality_in_a_precondition_is_decided_when_grounding():
    # Stacking a block on itself is excluded, so nothing can add (on b1 b1).
    d = domain(stack_needs="(not (= ?ob ?underob))").replace(":negative-preconditions", ":negative-preconditions :equality")
    p = problem(2, "(on b1 b1)")
    proven_unsolvable(d, p)
    assert diagnose_unsolvable(d, p).text().splitlines()[1] == "- (on b1 b1): no action adds it"
    assert diagnose_unsolvable(d, problem(2, "(on b1 b2) (on b2 b1)")).all_reachable


def test_the_chain_is_followed_to_the_atom_nothing_adds():
    # reachable is added, but only by fetching, which needs a ladder nobody brings.
    fetch = """(:action fetch :parameters (?x - block) :precondition (ladder) :effect (reachable ?x))"""
    d = domain("(reachable ?x - block) (ladder)", "(reachable ?underob)", fetch)
    p = problem(2, "(on b1 b2)")
    proven_unsolvable(d, p)
    found = diagnose_unsolvable(d, p)
    assert found.unreachable[0].adders[0].missing == ("(reachable b2)",)
    assert found.never_added == ("(ladder)",)
    assert "no action adds them: (ladder)" in found.text()


def test_a_negated_precondition_on_an_atom_never_deleted_is_named():
    # b2 is locked; unlocking deletes locked but needs a key nobody has, so locked stays:
    # found on the second pass, once unlock is known never to apply.
    unlock = """(:action unlock :parameters (?x - block) :precondition (key) :effect (not (locked ?x)))"""
    d = domain("(locked ?x - block) (key)", "(not (locked ?underob))", unlock)
    p = problem(2, "(on b1 b2)", "(locked b2)")
    proven_unsolvable(d, p)
    found = diagnose_unsolvable(d, p)
    assert found.unreachable[0].adders[0].missing == ("(not (locked b2))",)
    assert found.never_deleted == ("(not (locked b2))",)
    assert "true at the start and no applicable action deletes it: (not (locked b2))" in found.text()


def test_every_goal_atom_reachable_ignoring_deletes_says_the_goal_is_lost_through_deletes():
    d, p = domain(), problem(2, "(on b1 b2) (on b2 b1)")
    proven_unsolvable(d, p)
    found = diagnose_unsolvable(d, p)
    assert found.all_reachable and found.unreachable == ()
    assert found.text().startswith("Why, ignoring delete effects: every goal atom (2) can be reached if no action "
                                   "deleted anything, so the goal is lost through delete effects or negative preconditions")


def test_a_problem_past_the_cap_is_skipped_and_says_so():
    # 2 x 80 x 80 stack and unstack actions alone are past the default cap.
    d, p = domain("(reachable ?x - block)", "(reachable ?underob)"), problem(80, "(on b1 b2)")
    found = diagnose_unsolvable(d, p)
    assert found.skipped and not found.all_reachable
    assert found.text() == (f"Why, ignoring delete effects: not analysed, the problem grounds to more than "
                            f"{MAX_GROUND_ACTIONS} actions.")
    # The same problem with fewer blocks is analysed; a lower cap skips it.
    small = problem(3, "(on b1 b2)")
    assert not diagnose_unsolvable(d, small).skipped
    assert diagnose_unsolvable(d, small, max_ground_actions=10).skipped == "the problem grounds to more than 10 actions"


def test_long_lists_are_capped_and_counted():
    d = domain("(reachable ?x - block)", "(reachable ?underob)")
    p = problem(12, " ".join(f"(on b{i} b{i + 1})" for i in range(1, 12)))
    text = diagnose_unsolvable(d, p).text()
    lines = text.splitlines()
    assert lines[0].startswith("Why, ignoring delete effects: 11 of 11 goal atoms can never hold")
    assert len([l for l in lines if l.startswith("- (on ")]) == 8 and "- and 3 more goal atoms" in lines
    assert lines[-1].endswith("(reachable b9) and 3 more")
    assert text == diagnose_unsolvable(d, p).text()  # deterministic: it goes into a prompt


def test_many_actions_adding_one_goal_are_capped():
    # Any of five hands can stack: the goal is added by five actions, three are named.
    d = domain("(strong ?h - hand)", "(strong ?h)").replace("(:types block)", "(:types block hand)")
    d = d.replace("(:action stack\n    :parameters (?ob - block ?underob - block)",
                  "(:action stack\n    :parameters (?ob - block ?underob - block ?h - hand)")
    assert "?h - hand)" in d
    p = problem(2, "(on b1 b2)").replace("- block)", "- block h1 h2 h3 h4 h5 - hand)")
    proven_unsolvable(d, p)
    (goal,) = diagnose_unsolvable(d, p).unreachable
    assert goal.adder_count == 5 and [a.action for a in goal.adders] == ["(stack b1 b2 h1)", "(stack b1 b2 h2)",
                                                                         "(stack b1 b2 h3)"]
    assert diagnose_unsolvable(d, p).text().splitlines()[1].endswith("which needs (strong h3); and 2 more actions")


@pytest.mark.parametrize("d, p", [
    ("(define (domain blocks", problem(2, "(on b1 b2)")),  # does not parse
    (domain(), "(define (problem p) (:domain blocks) (:objects b1 - block) (:init) (:goal (on b1 b9)))"),
    ("", ""),
])
def test_odd_input_gives_no_diagnosis_and_never_raises(d, p):
    assert diagnose_unsolvable(d, p) is None
