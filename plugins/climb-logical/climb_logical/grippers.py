"""Grippers: robots with a left and a right gripper carry balls between rooms."""

from __future__ import annotations

import random

import attrs

from climb_core.types import Skill, SkillParameter
from climb_logical.generated import GeneratedSuite, plural

DOMAIN = """\
; Grippers: several two-handed robots carry balls between rooms.
(define (domain grippers)
  (:requirements :strips :typing)
  (:types robot room ball gripper)
  (:predicates
    (at-robot ?r - robot ?x - room)
    (at ?b - ball ?x - room)
    (free ?r - robot ?g - gripper)                 ; gripper ?g of robot ?r holds nothing
    (carry ?r - robot ?b - ball ?g - gripper))     ; gripper ?g of robot ?r holds ball ?b

  (:action move
    :parameters (?r - robot ?from - room ?to - room)
    :precondition (at-robot ?r ?from)
    :effect (and (at-robot ?r ?to) (not (at-robot ?r ?from))))

  (:action pick
    :parameters (?r - robot ?b - ball ?x - room ?g - gripper)
    :precondition (and (at ?b ?x) (at-robot ?r ?x) (free ?r ?g))
    :effect (and (carry ?r ?b ?g) (not (at ?b ?x)) (not (free ?r ?g))))

  (:action drop
    :parameters (?r - robot ?b - ball ?x - room ?g - gripper)
    :precondition (and (carry ?r ?b ?g) (at-robot ?r ?x))
    :effect (and (at ?b ?x) (free ?r ?g) (not (carry ?r ?b ?g)))))
"""

DESCRIPTION = """\
There are rooms, robots and balls. Every robot is in exactly one room and has two \
grippers, a left one and a right one; each gripper holds at most one ball. A ball is \
either lying in a room or held by one gripper of one robot. A robot can move from the \
room it is in to any other room. It can pick up a ball lying in its room with one of its \
free grippers, and it can drop a ball it holds, which leaves the ball in the robot's \
room and frees that gripper."""

SKILLS = (
    Skill("move", (SkillParameter("robot", "robot"), SkillParameter("from_room", "room"),
                   SkillParameter("to_room", "room")),
          "Drive robot from from_room, the room it is in, to to_room."),
    Skill("pick", (SkillParameter("robot", "robot"), SkillParameter("ball", "ball"),
                   SkillParameter("room", "room"), SkillParameter("gripper", "gripper")),
          "Pick up ball, lying in room, with robot's gripper (left or right). "
          "The robot must be in room and the gripper must be free."),
    Skill("drop", (SkillParameter("robot", "robot"), SkillParameter("ball", "ball"),
                   SkillParameter("room", "room"), SkillParameter("gripper", "gripper")),
          "Drop ball, held in robot's gripper, into room, the room the robot is in."),
)

GRIPPERS = ("left", "right")


def _problem(task_id, robots, rooms, balls, robot_at, ball_at, goal) -> str:
    init = [f"(at-robot {r} {robot_at[r]})" for r in robots]
    init += [f"(free {r} {g})" for r in robots for g in GRIPPERS]
    init += [f"(at {b} {ball_at[b]})" for b in balls]
    goals = " ".join(f"(at {b} {goal[b]})" for b in balls)
    return (
        f"(define (problem grippers-{task_id})\n"
        f"  (:domain grippers)\n"
        f"  (:objects {' '.join(robots)} - robot {' '.join(rooms)} - room\n"
        f"            {' '.join(balls)} - ball {' '.join(GRIPPERS)} - gripper)\n"
        f"  (:init {' '.join(init)})\n"
        f"  (:goal (and {goals})))\n"
    )


def _text(robots, rooms, balls, robot_at, ball_at, goal) -> str:
    facts = [
        f"You have {plural(len(robots), 'robot')}, {plural(len(rooms), 'room')} "
        f"and {plural(len(balls), 'ball')}.",
        "Each robot has a left gripper and a right gripper.",
    ]
    facts += [f"{r} is in {robot_at[r]}." for r in robots]
    facts += [f"{b} is in {ball_at[b]}." for b in balls]
    facts.append("All grippers are free.")
    facts.append("Your goal is to move the balls.")
    facts += [f"{b} should be in {goal[b]}." for b in balls]
    return " ".join(facts)


@attrs.define
class GrippersSuite(GeneratedSuite):
    """Grippers tasks: ``min_robots``..``max_robots`` robots carry ``min_balls``..``max_balls``
    balls between ``min_rooms``..``max_rooms`` rooms.

    Balls and rooms grow evenly over the suite (a curriculum); the number of robots,
    the starting rooms and the goal rooms are random and seeded.
    """

    min_robots: int = 1
    max_robots: int = 4
    min_rooms: int = 2
    max_rooms: int = 5
    min_balls: int = 1
    max_balls: int = 8

    name = "grippers"
    domain_description = DESCRIPTION
    ground_truth_domain = DOMAIN
    skill_library = "grippers"

    def __attrs_post_init__(self) -> None:
        super().__attrs_post_init__()
        self._check_range("robots", self.min_robots, self.max_robots, 1)
        # With one room every ball is already where it should be.
        self._check_range("rooms", self.min_rooms, self.max_rooms, 2)
        self._check_range("balls", self.min_balls, self.max_balls, 1)

    def _sample(self, rng: random.Random, index: int, task_id: str) -> tuple[str, str]:
        robots = [f"robot{i}" for i in range(1, rng.randint(self.min_robots, self.max_robots) + 1)]
        rooms = [f"room{i}" for i in range(1, self._size(self.min_rooms, self.max_rooms, index) + 1)]
        balls = [f"ball{i}" for i in range(1, self._size(self.min_balls, self.max_balls, index) + 1)]
        robot_at = {r: rng.choice(rooms) for r in robots}
        ball_at = {b: rng.choice(rooms) for b in balls}
        goal = {b: rng.choice(rooms) for b in balls}
        return (
            _problem(task_id, robots, rooms, balls, robot_at, ball_at, goal),
            _text(robots, rooms, balls, robot_at, ball_at, goal),
        )
