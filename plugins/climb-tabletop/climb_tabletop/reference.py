"""The BlocksWorld++ reference domain and the problems built from a perceived state.

The domain is STRIPS with typing only (what Fast Downward and pyperplan both take). Its
atoms are computed from the continuous state by the relation functions of
:mod:`climb_tabletop.curriculum` (the same ones the goal checkers use).

What it does not model: STRIPS cannot delete "every side-by-side relation of a block that
is picked up", so ``in-front-of``/``behind``/``right-of``/``left-of``/``between`` atoms of
a moved block go stale; and ``stack_on_two`` does not require its two supports to stand
side by side (the curriculum's goals say where the supports go), nor to be clear (a
block carrying one bridge of a pyramid has half its top free for the next). Instead, ``movable`` is
bookkeeping, not a physical relation: every block starts movable, and a block placed
beside or between others, and the blocks it was placed relative to, stop being movable,
so that no plan moves a block after a side-by-side relation to it was made (which
would leave a stale atom). Initial scenes have blocks scattered at least 10 cm apart, so
no side-by-side atom holds at the start.
"""

from __future__ import annotations

from itertools import permutations
from typing import Any, Mapping, Sequence

from climb_tabletop import curriculum as C

DOMAIN = """\
(define (domain blocksworld-pp)
  (:requirements :strips :typing)
  (:types block)
  (:predicates
    (on ?x - block ?y - block)
    (ontable ?x - block)
    (clear ?x - block)
    (holding ?x - block)
    (handempty)
    (on-two ?x - block ?a - block ?b - block)
    (between ?x - block ?a - block ?b - block)
    (gap ?a - block ?b - block)
    (in-front-of ?x - block ?r - block)
    (behind ?x - block ?r - block)
    (right-of ?x - block ?r - block)
    (left-of ?x - block ?r - block)
    (movable ?x - block))
  (:action pickup
    :parameters (?ob - block)
    :precondition (and (clear ?ob) (ontable ?ob) (handempty) (movable ?ob))
    :effect (and (holding ?ob) (not (ontable ?ob)) (not (clear ?ob)) (not (handempty))))
  (:action putdown
    :parameters (?ob - block)
    :precondition (holding ?ob)
    :effect (and (ontable ?ob) (clear ?ob) (handempty) (not (holding ?ob))))
  (:action stack
    :parameters (?ob - block ?underob - block)
    :precondition (and (holding ?ob) (clear ?underob))
    :effect (and (on ?ob ?underob) (clear ?ob) (handempty) (not (holding ?ob)) (not (clear ?underob))))
  (:action unstack
    :parameters (?ob - block ?underob - block)
    :precondition (and (on ?ob ?underob) (clear ?ob) (handempty))
    :effect (and (holding ?ob) (clear ?underob) (not (on ?ob ?underob)) (not (clear ?ob)) (not (handempty))))
  (:action place_between
    :parameters (?ob - block ?a - block ?b - block)
    :precondition (and (holding ?ob) (gap ?a ?b))
    :effect (and (between ?ob ?a ?b) (ontable ?ob) (clear ?ob) (handempty) (not (holding ?ob))
                 (not (gap ?a ?b)) (not (gap ?b ?a)) (not (movable ?ob)) (not (movable ?a)) (not (movable ?b))))
  (:action stack_on_two
    :parameters (?ob - block ?a - block ?b - block)
    :precondition (holding ?ob)
    :effect (and (on-two ?ob ?a ?b) (clear ?ob) (handempty) (not (holding ?ob)) (not (clear ?a)) (not (clear ?b))))
  (:action place_in_front_of
    :parameters (?ob - block ?ref - block)
    :precondition (and (holding ?ob) (ontable ?ref))
    :effect (and (in-front-of ?ob ?ref) (ontable ?ob) (clear ?ob) (handempty) (not (holding ?ob))
                 (not (movable ?ob)) (not (movable ?ref))))
  (:action place_behind
    :parameters (?ob - block ?ref - block)
    :precondition (and (holding ?ob) (ontable ?ref))
    :effect (and (behind ?ob ?ref) (ontable ?ob) (clear ?ob) (handempty) (not (holding ?ob))
                 (not (movable ?ob)) (not (movable ?ref))))
  (:action place_to_right_of
    :parameters (?ob - block ?ref - block)
    :precondition (and (holding ?ob) (ontable ?ref))
    :effect (and (right-of ?ob ?ref) (ontable ?ob) (clear ?ob) (handempty) (not (holding ?ob))
                 (not (movable ?ob)) (not (movable ?ref))))
  (:action place_to_left_of
    :parameters (?ob - block ?ref - block)
    :precondition (and (holding ?ob) (ontable ?ref))
    :effect (and (left-of ?ob ?ref) (ontable ?ob) (clear ?ob) (handempty) (not (holding ?ob))
                 (not (movable ?ob)) (not (movable ?ref)))))
"""

DESCRIPTION = (
    "5 cm cubes on a table, before a robot arm whose two-finger gripper holds at most one block. A block stands on "
    "the table, on a block, or across two blocks side by side like a bridge. The robot stands at the origin facing +x: "
    "'behind' a block is farther (+x), 'in front of' closer (-x), 'left of' +y, 'right of' -y; side by side means "
    "7 cm from centre to centre (a 2 cm gap). After placing a block the arm opens the gripper and moves away. "
    "Physics decides: a block put down off-centre or over a gap can fall; lifting a block carries or knocks over "
    "what stands on it."
)


def atoms(state: Mapping[str, Any], blocks: Sequence[str] | None = None) -> set[str]:
    """Every reference-domain atom that holds in ``state`` (computed by the relation functions)."""
    names = list(blocks) if blocks is not None else C.blocks_of(state)
    out: set[str] = {f"(movable {x})" for x in names}
    if C.handempty(state):
        out.add("(handempty)")
    for x in names:
        for rel in ("ontable", "clear", "holding"):
            if C.RELATIONS[rel](state, x):
                out.add(f"({rel} {x})")
    for x, y in permutations(names, 2):
        for rel in ("on", "gap", "in-front-of", "behind", "right-of", "left-of"):
            if C.RELATIONS[rel](state, x, y):
                out.add(f"({rel} {x} {y})")
    if len(names) >= 3:
        for x, a, b in permutations(names, 3):
            for rel in ("on-two", "between"):
                if C.RELATIONS[rel](state, x, a, b):
                    out.add(f"({rel} {x} {a} {b})")
    return out


def problem(name: str, state: Mapping[str, Any], goal_relations: Sequence[Sequence[str]],
            blocks: Sequence[str] | None = None) -> str:
    """The PDDL problem: the objects and ``:init`` of ``state``, the goal's relations."""
    names = list(blocks) if blocks is not None else C.blocks_of(state)
    init = sorted(atoms(state, names))
    goal = " ".join(f"({' '.join(r)})" for r in goal_relations)
    return (f"(define (problem {name}) (:domain blocksworld-pp)\n"
            f"  (:objects {' '.join(names)} - block)\n"
            f"  (:init {' '.join(init)})\n"
            f"  (:goal (and {goal})))\n")


#: The predicates the grounding experiment scores (the paper's Table II), with the
#: parameters and the description the model is given: the relation functions' meaning,
#: with their tolerances, in words. ``gap`` and ``movable`` are left out: the first is a
#: planning aid, the second bookkeeping, neither a relation a person would ask for.
_SCORED = (
    ("on", ("x", "y"), "block x rests centred on top of block y: x's centre is within 1.5 cm horizontally and "
                       "1 cm vertically of the point one block height (5 cm) above y's centre; false when x is held"),
    ("ontable", ("x",), "block x stands on the table: its centre is within 1 cm of half a block (2.5 cm) above the "
                        "table top (z = 0), and it is not held"),
    ("clear", ("x",), "no other block rests on x (no block that is not held has its centre 4-6 cm above x's centre "
                      "and within 4.5 cm of it horizontally), and x is not held"),
    ("holding", ("x",), "the gripper holds block x"),
    ("handempty", (), "the gripper holds no block"),
    ("on-two", ("x", "a", "b"), "block x rests on both a and b: a and b are at the same height (within 1 cm) and less "
                                "than 10 cm apart horizontally, and x's centre is within 1.5 cm horizontally and 1 cm "
                                "vertically of the point midway between a and b, one block height above the higher; "
                                "x, a and b are three different blocks and x is not held"),
    ("between", ("x", "a", "b"), "block x stands midway between a and b: a and b are at least 10 cm apart "
                                 "horizontally and x's centre is within 1.5 cm horizontally and 1 cm vertically of "
                                 "the midpoint of their centres; x is not held"),
    ("in-front-of", ("x", "r"), "block x stands directly in front of r: x's centre is within 1.5 cm horizontally and "
                                "1 cm vertically of the point 7 cm from r's centre towards the robot (-x); neither is held"),
    ("behind", ("x", "r"), "block x stands directly behind r: x's centre is within 1.5 cm horizontally and 1 cm "
                           "vertically of the point 7 cm from r's centre away from the robot (+x); neither is held"),
    ("right-of", ("x", "r"), "block x stands directly to the robot's right of r: x's centre is within 1.5 cm "
                             "horizontally and 1 cm vertically of the point 7 cm from r's centre in -y; neither is held"),
    ("left-of", ("x", "r"), "block x stands directly to the robot's left of r: x's centre is within 1.5 cm "
                            "horizontally and 1 cm vertically of the point 7 cm from r's centre in +y; neither is held"),
)


def reference_predicates():
    """The reference predicates scored by the grounding experiment, as world-model
    predicates (``climb_core.types.Predicate``) with their descriptions."""
    from climb_core.types import Predicate, SkillParameter

    return tuple(Predicate(name, tuple(SkillParameter(p, "block") for p in params), text)
                 for name, params, text in _SCORED)


def truth(state: Mapping[str, Any], blocks: Sequence[str] | None = None) -> frozenset[str]:
    """The atoms of the scored predicates that hold in ``state``: the labels of a grounding example."""
    scored = {name for name, _, _ in _SCORED}
    return frozenset(a for a in atoms(state, blocks) if a.strip("()").split()[0] in scored)
