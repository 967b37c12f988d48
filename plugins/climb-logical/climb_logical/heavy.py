"""Heavy: pack items into a box so that every item rests on a heavier one.

The weight order is a static ``heavier`` relation, so the only plans that work pack
the chosen items heaviest first: a domain whose hidden constraint a world model has
to learn from failed packing attempts.
"""

from __future__ import annotations

import random

import attrs

from climb_core.types import Skill, SkillParameter
from climb_logical.generated import GeneratedSuite, join_words, plural

DOMAIN = """\
; Heavy: items are packed into a box in a stack; each item must rest on a heavier one.
(define (domain heavy)
  (:requirements :strips :typing)
  (:types item box)
  (:predicates
    (unpacked ?i - item)                 ; ?i lies on the table
    (in ?i - item ?b - box)
    (empty ?b - box)
    (top ?i - item ?b - box)             ; ?i is the uppermost item in ?b
    (heavier ?x - item ?y - item))       ; static: ?x weighs more than ?y

  (:action pack_first
    :parameters (?i - item ?b - box)
    :precondition (and (unpacked ?i) (empty ?b))
    :effect (and (in ?i ?b) (top ?i ?b)
                 (not (unpacked ?i)) (not (empty ?b))))

  (:action pack_on
    :parameters (?i - item ?under - item ?b - box)
    :precondition (and (unpacked ?i) (top ?under ?b) (heavier ?under ?i))
    :effect (and (in ?i ?b) (top ?i ?b)
                 (not (top ?under ?b)) (not (unpacked ?i)))))
"""

DESCRIPTION = """\
Items lie on a table next to a box. The robot packs items into the box one at a time, \
stacking them inside it: the first item goes onto the bottom of the empty box, and every \
later item goes on top of the item that is currently uppermost in the box. An item may \
only be packed on top of an item that is heavier than it, so heavier items end up below \
lighter ones. Items stay in the box once packed; items that are not needed may stay on \
the table."""

SKILLS = (
    Skill("pack_first", (SkillParameter("item", "item"), SkillParameter("box", "box")),
          "Take item from the table and put it on the bottom of box. box must be empty."),
    Skill("pack_on", (SkillParameter("item", "item"), SkillParameter("under", "item"),
                      SkillParameter("box", "box")),
          "Take item from the table and put it into box on top of under, "
          "the item that is uppermost in box."),
)

BOX = "box1"


def _problem(task_id: str, items: list[str], by_weight: list[str], goal: list[str]) -> str:
    init = [f"(unpacked {i})" for i in items]
    init.append(f"(empty {BOX})")
    # The full relation, not just neighbours: STRIPS has no way to chain it.
    init += [f"(heavier {a} {b})" for n, a in enumerate(by_weight) for b in by_weight[n + 1:]]
    goals = " ".join(f"(in {i} {BOX})" for i in goal)
    return (
        f"(define (problem heavy-{task_id})\n"
        f"  (:domain heavy)\n"
        f"  (:objects {' '.join(items)} - item {BOX} - box)\n"
        f"  (:init {' '.join(init)})\n"
        f"  (:goal (and {goals})))\n"
    )


def _text(items: list[str], by_weight: list[str], goal: list[str]) -> str:
    return " ".join([
        f"You have {plural(len(items), 'item')} and an empty box, {BOX}.",
        f"{'The item is' if len(items) == 1 else 'All items are'} on the table.",
        f"From heaviest to lightest, the items are: {', '.join(by_weight)}.",
        f"Your goal is to pack {join_words(goal)} into {BOX}.",
    ])


@attrs.define
class HeavySuite(GeneratedSuite):
    """Heavy tasks: pack some of ``min_items``..``max_items`` items of distinct weights into a box.

    Sizes grow evenly over the suite (a curriculum); weights and which items to pack
    (at least two, when there are two) are random and seeded.
    """

    min_items: int = 3
    max_items: int = 10

    name = "heavy"
    domain_description = DESCRIPTION
    ground_truth_domain = DOMAIN
    skill_library = "heavy"

    def __attrs_post_init__(self) -> None:
        super().__attrs_post_init__()
        self._check_range("items", self.min_items, self.max_items, 1)

    def _sample(self, rng: random.Random, index: int, task_id: str) -> tuple[str, str]:
        n = self._size(self.min_items, self.max_items, index)
        items = [f"item{i}" for i in range(1, n + 1)]
        by_weight = rng.sample(items, n)
        # Goal items keep their table order so the text does not give the packing order away.
        chosen = set(rng.sample(items, rng.randint(min(2, n), n)))
        goal = [i for i in items if i in chosen]
        return _problem(task_id, items, by_weight, goal), _text(items, by_weight, goal)
