"""A small tabletop world with continuous state, for the loop's tests.

Blocks have positions; the gripper holds at most one. Skills do what they say
physically and no more: picking up a block that has another on top succeeds, and the
top block falls to the table, which is exactly the kind of thing a world model with a
missing precondition does not predict. Registered through a test plugin, like any
third party's world.
"""

from __future__ import annotations

from typing import Any

import attrs

import climb_core
from climb_core.types import ExecutionOutcome, GroundAction, Observation, Skill, SkillParameter, Task, TaskObject

SIZE = 0.05
HELD_Z = 0.30


def _task(task_id: str, text: str, stacks: list[list[str]], goal: list[list[str]]) -> Task:
    return Task(task_id, text, "tabletop", initial_state={"stacks": stacks}, goal={"on": goal})


TASKS = (
    _task("t01", "You have 3 blocks. b1 is on top of b3. b3 is on top of b2. b2 is on the table. "
          "Your hand is empty. Your goal is to move the blocks. b2 should be on top of b3.",
          [["b2", "b3", "b1"]], [["b2", "b3"]]),
    _task("t02", "You have 3 blocks, b1, b2 and b3, all on the table. Your hand is empty. "
          "Your goal is to move the blocks. b1 should be on top of b2.",
          [["b1"], ["b2"], ["b3"]], [["b1", "b2"]]),
)


@attrs.define
class TabletopSuite:
    """Two tabletop tasks with continuous initial states and goal checkers."""

    name: str = "tabletop"
    skill_library: str = "tabletop"
    ground_truth_domain: str | None = None
    domain_description: str = (
        "Blocks of 5 cm stand on a table, on the table or stacked on one another. A gripper holds at most one block. "
        "The robot can pick up a block from the table, put the held block down on the table, stack the held block on "
        "another block, and unstack a block from the block it is on."
    )

    def tasks(self):
        """The two tasks."""
        return TASKS


@attrs.define
class TabletopSkills:
    """The four blocksworld skills of the tabletop gripper."""

    def skills(self):
        """The skills, as the model reads them."""
        one = (SkillParameter("ob", "block"),)
        two = (SkillParameter("ob", "block"), SkillParameter("underob", "block"))
        return (
            Skill("pickup", one, "Pick up block ob from the table."),
            Skill("putdown", one, "Put the held block ob down on the table."),
            Skill("stack", two, "Put the held block ob on top of block underob."),
            Skill("unstack", two, "Lift block ob off block underob."),
        )

    def implementation(self, name):
        """The environment carries the skills out itself."""
        return None


@attrs.define
class TabletopWorld:
    """The tabletop's physics, simplified: positions, support, and falling."""

    suite: Any = None
    skills: Any = None
    positions: dict = attrs.Factory(dict)
    held: str | None = None
    task: Task | None = None

    def reset(self, task: Task) -> Observation:
        """Lay the task's stacks out along x."""
        self.task, self.held, self.positions = task, None, {}
        for i, stack in enumerate(task.initial_state["stacks"]):
            for level, name in enumerate(stack):
                self.positions[name] = [0.1 * i, 0.0, SIZE / 2 + SIZE * level]
        return self.observe()

    def objects(self):
        """Every block."""
        return [TaskObject(n, "block") for n in sorted(self.positions)]

    def _on_top_of(self, name: str) -> str | None:
        x, y, z = self.positions[name]
        for other, (ox, oy, oz) in self.positions.items():
            if other != name and other != self.held and abs(ox - x) < 0.01 and abs(oy - y) < 0.01 and abs(oz - z - SIZE) < 0.005:
                return other
        return None

    def _free_spot(self) -> list[float]:
        x = 0.0
        while any(abs(p[0] - x) < 0.06 and p[2] < HELD_Z for p in self.positions.values()):
            x += 0.1
        return [x, 0.0, SIZE / 2]

    def _lift(self, name: str) -> None:
        # Whatever stood on the lifted block falls to the table.
        top = self._on_top_of(name)
        self.held = name
        self.positions[name] = [0.0, 0.5, HELD_Z]
        while top is not None:
            nxt = self._on_top_of(top)
            self.positions[top] = self._free_spot()
            top = nxt

    def execute(self, action: GroundAction) -> ExecutionOutcome:
        """Do the action physically; refuse only what the gripper cannot do."""
        name, args = action.name, action.args
        if any(a not in self.positions for a in args):
            return ExecutionOutcome(False, f"{action}: no such block")
        if name in ("pickup", "unstack"):
            if self.held is not None:
                return ExecutionOutcome(False, f"{action}: the gripper already holds {self.held}")
            if name == "unstack" and self._on_top_of(args[1]) != args[0]:
                return ExecutionOutcome(False, f"{action}: {args[0]} is not on {args[1]}")
            self._lift(args[0])
            return ExecutionOutcome(True)
        if name in ("putdown", "stack"):
            if self.held != args[0]:
                return ExecutionOutcome(False, f"{action}: the gripper does not hold {args[0]}")
            self.held = None
            if name == "putdown" or self._on_top_of(args[1]) is not None:
                self.positions[args[0]] = self._free_spot()  # onto the table, or it tumbles off
            else:
                ux, uy, uz = self.positions[args[1]]
                self.positions[args[0]] = [ux, uy, uz + SIZE]
            return ExecutionOutcome(True)
        return ExecutionOutcome(False, f"{action}: the gripper has no skill {name!r}")

    def observe(self) -> Observation:
        """Positions and sizes of every block, and what the gripper holds."""
        state: dict = {n: {"position": list(p), "size": [SIZE] * 3} for n, p in self.positions.items()}
        state["gripper"] = {"holding": self.held}
        return Observation(state=state)

    def goal_reached(self) -> bool:
        """Every goal pair stands one on the other."""
        return all(self._on_top_of(under) == top for top, under in self.task.goal["on"])


class TabletopPlugin:
    """Registers the tabletop world, suite and skills."""

    @climb_core.hookimpl
    def register_environments(self, register):
        register(TabletopWorld, name="tabletop")

    @climb_core.hookimpl
    def register_task_suites(self, register):
        register(TabletopSuite, name="tabletop")

    @climb_core.hookimpl
    def register_skill_libraries(self, register):
        register(TabletopSkills, name="tabletop")


#: Grounding functions that read the tabletop state correctly.
GROUNDING = {
    "on": '''def on(state, x, y):
    px, py, pz = state[x]["position"]
    qx, qy, qz = state[y]["position"]
    return abs(px - qx) < 0.01 and abs(py - qy) < 0.01 and abs(pz - qz - 0.05) < 0.005
''',
    "ontable": '''def ontable(state, x):
    return state["gripper"]["holding"] != x and abs(state[x]["position"][2] - 0.025) < 0.005
''',
    "clear": '''def clear(state, x):
    if state["gripper"]["holding"] == x:
        return False
    px, py, pz = state[x]["position"]
    for name, obj in state.items():
        if name == "gripper" or name == x:
            continue
        qx, qy, qz = obj["position"]
        if abs(px - qx) < 0.01 and abs(py - qy) < 0.01 and abs(qz - pz - 0.05) < 0.005:
            return False
    return True
''',
    "holding": '''def holding(state, x):
    return state["gripper"]["holding"] == x
''',
    "handempty": '''def handempty(state):
    return state["gripper"]["holding"] is None
''',
    "free": '''def free(state, x):
    px, py, pz = state[x]["position"]
    for name, obj in state.items():
        if name == "gripper" or name == x or state["gripper"]["holding"] == name:
            continue
        qx, qy, qz = obj["position"]
        if abs(px - qx) < 0.01 and abs(py - qy) < 0.01 and abs(qz - pz - 0.05) < 0.005:
            return False
    return True
''',
}
