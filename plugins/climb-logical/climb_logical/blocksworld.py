"""Blocksworld: blocks on a table and a one-handed arm (four operators).

The classic curriculum domain: the arm picks blocks up from the table, puts them
down, stacks them and unstacks them. Goals are towers given by ``on`` relations.
"""

from __future__ import annotations

import random

import attrs

from climb_core.types import Skill, SkillParameter
from climb_logical.generated import GeneratedSuite, join_words, plural

DOMAIN = """\
; Blocksworld with one hand: four operators.
(define (domain blocksworld)
  (:requirements :strips :typing)
  (:types block)
  (:predicates
    (on ?x - block ?y - block)   ; ?x rests directly on ?y
    (ontable ?x - block)
    (clear ?x - block)           ; nothing on ?x and ?x is not held
    (handempty)
    (holding ?x - block))

  (:action pickup
    :parameters (?ob - block)
    :precondition (and (clear ?ob) (ontable ?ob) (handempty))
    :effect (and (holding ?ob)
                 (not (clear ?ob)) (not (ontable ?ob)) (not (handempty))))

  (:action putdown
    :parameters (?ob - block)
    :precondition (holding ?ob)
    :effect (and (ontable ?ob) (clear ?ob) (handempty)
                 (not (holding ?ob))))

  (:action stack
    :parameters (?ob - block ?underob - block)
    :precondition (and (holding ?ob) (clear ?underob))
    :effect (and (on ?ob ?underob) (clear ?ob) (handempty)
                 (not (holding ?ob)) (not (clear ?underob))))

  (:action unstack
    :parameters (?ob - block ?underob - block)
    :precondition (and (on ?ob ?underob) (clear ?ob) (handempty))
    :effect (and (holding ?ob) (clear ?underob)
                 (not (on ?ob ?underob)) (not (clear ?ob)) (not (handempty)))))
"""

DESCRIPTION = """\
The world is a table with blocks on it and a robot arm with a single hand. Every block \
is either on the table, directly on top of exactly one other block, or held in the hand. \
A block is clear when no block is on top of it and the hand is not holding it. The hand \
holds at most one block at a time and is empty otherwise. The robot can pick up a clear \
block that is on the table, put the block it holds down on the table, stack the block it \
holds on top of another clear block, and unstack a clear block from the block it is on. \
Picking up and unstacking need an empty hand."""

SKILLS = (
    Skill("pickup", (SkillParameter("ob", "block"),),
          "Pick up block ob from the table with the empty hand. ob must be clear."),
    Skill("putdown", (SkillParameter("ob", "block"),),
          "Put block ob, which the hand holds, down on the table."),
    Skill("stack", (SkillParameter("ob", "block"), SkillParameter("underob", "block")),
          "Stack block ob, which the hand holds, on top of block underob. underob must be clear."),
    Skill("unstack", (SkillParameter("ob", "block"), SkillParameter("underob", "block")),
          "Take block ob off block underob with the empty hand. ob must be on underob and clear."),
)


def _random_towers(rng: random.Random, blocks: list[str]) -> list[list[str]]:
    """A random arrangement of ``blocks`` into towers, each listed bottom to top."""
    order = blocks[:]
    rng.shuffle(order)
    towers: list[list[str]] = []
    for block in order:
        # About one block in three starts a new tower, which gives a mix of tall and short.
        if not towers or rng.random() < 0.35:
            towers.append([block])
        else:
            rng.choice(towers).append(block)
    return towers


def _on_pairs(towers: list[list[str]]) -> list[tuple[str, str]]:
    """``(upper, lower)`` for every block resting on another, top of each tower first."""
    return [(t[i], t[i - 1]) for t in towers for i in range(len(t) - 1, 0, -1)]


def _problem(task_id: str, blocks: list[str], towers: list[list[str]], goal: list[tuple[str, str]]) -> str:
    init = [f"(on {a} {b})" for a, b in _on_pairs(towers)]
    init += [f"(ontable {t[0]})" for t in towers]
    init += [f"(clear {t[-1]})" for t in towers]
    init.append("(handempty)")
    goals = " ".join(f"(on {a} {b})" for a, b in goal)
    return (
        f"(define (problem blocksworld-{task_id})\n"
        f"  (:domain blocksworld)\n"
        f"  (:objects {' '.join(blocks)} - block)\n"
        f"  (:init {' '.join(init)})\n"
        f"  (:goal (and {goals})))\n"
    )


def _text(blocks: list[str], towers: list[list[str]], goal: list[tuple[str, str]]) -> str:
    facts = [f"You have {plural(len(blocks), 'block')}."]
    for tower in towers:
        facts += [f"{a} is on top of {b}." for a, b in _on_pairs([tower])]
        facts.append(f"{tower[0]} is on the table.")
    tops = [t[-1] for t in towers]
    facts.append(f"{join_words(tops)} {'is' if len(tops) == 1 else 'are'} clear.")
    facts.append("Your hand is empty.")
    facts.append("Your goal is to move the blocks.")
    facts += [f"{a} should be on top of {b}." for a, b in goal]
    return " ".join(facts)


@attrs.define
class BlocksworldSuite(GeneratedSuite):
    """Blocksworld tasks: rearrange ``min_blocks``..``max_blocks`` blocks into towers.

    Sizes grow evenly over the suite (a curriculum); arrangements and goals are random
    and seeded.
    """

    min_blocks: int = 3
    max_blocks: int = 12

    name = "blocksworld"
    domain_description = DESCRIPTION
    ground_truth_domain = DOMAIN
    skill_library = "blocksworld"

    def __attrs_post_init__(self) -> None:
        super().__attrs_post_init__()
        # Two blocks are the fewest that can be stacked at all.
        self._check_range("blocks", self.min_blocks, self.max_blocks, 2)

    def _sample(self, rng: random.Random, index: int, task_id: str) -> tuple[str, str]:
        n = self._size(self.min_blocks, self.max_blocks, index)
        blocks = [f"b{i}" for i in range(1, n + 1)]
        towers = _random_towers(rng, blocks)
        goal: list[tuple[str, str]] = []
        while not goal:  # a goal of all blocks on the table names no relation: redraw
            # Goals read bottom-up, the order a person would build the towers in.
            goal = [(t[i], t[i - 1]) for t in _random_towers(rng, blocks) for i in range(1, len(t))]
        return _problem(task_id, blocks, towers, goal), _text(blocks, towers, goal)
