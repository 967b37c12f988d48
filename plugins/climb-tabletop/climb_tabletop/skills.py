"""The tabletop skill library: the ten BlocksWorld++ skills, written once over
:class:`climb_tabletop.arm.ArmInterface`.

Each skill is what the language model reads (a Python signature and a docstring saying
what the arm does physically) and an implementation ``fn(cell: Workcell, *blocks) ->
ExecutionOutcome`` that reads the blocks' poses from the perceived state
(``cell.state[block]["position"]``, ``["orientation"]``, see :mod:`climb_tabletop.state`)
and moves the arm in Cartesian space: up to a travel height, over the target, straight
down, grasp or release, straight up, back to the parking pose. The same functions drive
every arm with an adapter to the interface: the real UR and its fake (``climb_ur``),
the MuJoCo UR5e twin (``climb_mujoco``), the PyBullet Panda (``climb_pybullet``). The
library declares the interface it needs (:attr:`TabletopSkills.interface`); compose
refuses an environment that does not offer it.

A skill does what it says physically and nothing more: it checks no symbolic
precondition. It reports a failure for what the arm itself finds: a block it cannot
see, a target out of the arm's reach (asked before moving, of an arm with a reach model,
:class:`climb_tabletop.arm.ReachModel`), a command refused by the safety limits or not
carried out, a grasp that closed on nothing or on another block, a place skill called
without the block in the hand, and (when the cell can perceive again, ``cell.perceive``)
a placed block that did not stay where it was put: it slid, fell or tipped over. A
protective or emergency stop is not a skill failure: :class:`RobotStopped` propagates
to the environment, which ends the task with an ``EnvironmentFault``.

Directions are the robot's: it stands at the origin facing +x. *In front of* a block
is closer to the robot (-x), *behind* farther away (+x), *right of* is the robot's
right (-y), *left of* its left (+y). Side-by-side placements put the block's centre
``SPACING`` (7 cm: a 2 cm gap between 5 cm cubes) from the reference block's centre.
"""

from __future__ import annotations

import math
from typing import Any, Callable, Mapping, Sequence

import attrs

from climb_core.types import ExecutionOutcome, Skill, SkillParameter, find_skill
from climb_tabletop.arm import (ARM_INTERFACE, ArmError, ArmInterface, RobotStopped, down_pose, fmt, fold_yaw,
                                quat_yaw, retreat, tool_yaw)
from climb_tabletop.curriculum import SIZE, SPACING
from climb_tabletop.state import blocks_of

#: The skills' descriptions, what the language model reads: name -> (parameters, docstring).
#: One sentence each, what the arm does physically; what every placing skill shares (it
#: opens the fingers and moves the arm away; "side by side" is 7 cm centre to centre) is
#: said once, in the suite's domain text (:data:`climb_tabletop.reference.DESCRIPTION`).
DOCS: dict[str, tuple[tuple[str, ...], str]] = {
    "pickup": (("ob",), "Grasp ob from straight above and lift it clear of the other blocks."),
    "putdown": (("ob",), "Put the held ob upright on a free spot of the table near where it was picked up."),
    "stack": (("ob", "underob"), "Lower the held ob onto the top of underob, centred."),
    "unstack": (("ob", "underob"), "Grasp ob from above and lift it off underob, clear of the other blocks."),
    "place_between": (("ob", "a", "b"), "Put the held ob on the table midway between a and b; it fits only if "
                      "their gap is wider than a block."),
    "stack_on_two": (("ob", "a", "b"), "Lower the held ob onto the tops of a and b, centred between them like a "
                     "bridge; a and b should stand side by side."),
    "place_in_front_of": (("ob", "ref"), "Put the held ob on the table side by side with ref, in front of it."),
    "place_behind": (("ob", "ref"), "Put the held ob on the table side by side with ref, behind it."),
    "place_to_right_of": (("ob", "ref"), "Put the held ob on the table side by side with ref, right of it."),
    "place_to_left_of": (("ob", "ref"), "Put the held ob on the table side by side with ref, left of it."),
}

#: Offsets (dx, dy) of the side-by-side placements, in the world frame.
OFFSETS = {
    "place_in_front_of": (-SPACING, 0.0),
    "place_behind": (SPACING, 0.0),
    "place_to_right_of": (0.0, -SPACING),
    "place_to_left_of": (0.0, SPACING),
}


def tilt_deg(orientation: Sequence[float]) -> float:
    """How far (degrees, 0 to 45) a cube with ``orientation`` ``[qx, qy, qz, qw]`` leans
    from standing on a face: the angle between world up and the most vertical of its
    three axes (a cube lying on another face is as level as one standing upright)."""
    x, y, z, w = (float(v) for v in orientation)
    # The world-z components of the cube's three axes: the third row of its rotation matrix.
    row = (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y))
    return math.degrees(math.acos(min(1.0, max(abs(v) for v in row))))

@attrs.define
class SkillConfig:
    """How the skills move: speeds, heights and tolerances (metres, m/s, m/s^2).

    :param speed: travel speed of linear moves.
    :param slow_speed: speed of the last few centimetres down to a grasp or a place.
    :param lift_speed: speed of lifting a just-grasped block clear (``None``: ``speed``);
        slower disturbs its neighbours less.
    :param accel: tool acceleration.
    :param clearance: the slow final descent starts this far above the grasp or place pose.
    :param travel_margin: travel height above the highest block top (plus a held block).
    :param min_travel_z: the lowest travel height.
    :param grasp_below_centre: the TCP closes this far below the block's centre.
    :param release_width: the finger opening when letting a placed block go (narrow,
        so the fingers do not sweep neighbours 2 cm away).
    :param place_above: the held block is let go with its bottom this far above its resting height.
    :param park: where the TCP waits between skills (pointing down, yaw 0).
    :param tol_xy: a placed block more than this from its target has not stayed (when
        the cell can perceive again).
    :param tol_z: the same, vertically.
    :param tilt_deg: a placed block leaning more than this (degrees) has tipped over.
    :param table_z: the table top's height.
    """

    speed: float = 0.15
    slow_speed: float = 0.04
    lift_speed: float | None = None
    accel: float = 0.5
    clearance: float = 0.05
    travel_margin: float = 0.08
    min_travel_z: float = 0.18
    grasp_below_centre: float = 0.008
    release_width: float = 0.066
    place_above: float = 0.002
    park: tuple[float, float, float] = (0.30, 0.0, 0.30)
    tol_xy: float = 0.02
    tol_z: float = 0.015
    tilt_deg: float = 15.0
    table_z: float = 0.0


@attrs.define
class Workcell:
    """What a skill works with: the arm, the perceived state, what the hand holds.

    :param arm: the arm and gripper.
    :param state: the perceived continuous state when the skill starts.
    :param held: the block in the hand, as the robot knows it (set by the grasp skills,
        cleared by the place skills).
    :param grasp_offset_z: how far above the held block's centre the TCP is.
    :param config: speeds, heights, tolerances.
    :param perceive: a fresh perceived state, for checking what a skill did: which
        block the fingers closed on (``state["gripper"]["holding"]``, where the world
        knows it) and where a placed block came to rest (``None``: no check, as in dry run).
    :param picked_from: where the held block was picked up (``putdown`` puts it near there).
    :param last_place: ``(block, target centre)`` of the last place skill.
    :param reach: whether the arm can reach a pose; by default the arm's own reach model
        (its ``reachable``, :class:`climb_tabletop.arm.ReachModel`), else every pose
        (the arm's safety limits still refuse what they refuse).
    """

    arm: ArmInterface
    state: Mapping[str, Any] = attrs.field(factory=dict)
    held: str | None = None
    grasp_offset_z: float = 0.0
    config: SkillConfig = attrs.field(factory=SkillConfig)
    perceive: Callable[[], Mapping[str, Any]] | None = None
    picked_from: tuple[float, float, float] | None = None
    last_place: tuple[str, tuple[float, float, float]] | None = None
    reach: Callable[[Sequence[float]], bool] | None = None

    def blocks(self) -> list[str]:
        """The blocks of the perceived state."""
        return blocks_of(self.state)

    def reachable(self, pose: Sequence[float]) -> bool:
        """Whether the arm can put its TCP at ``pose``."""
        check = self.reach or getattr(self.arm, "reachable", None)
        return True if check is None else bool(check(pose))

    def position(self, name: str) -> tuple[float, float, float]:
        return tuple(float(v) for v in self.state[name]["position"])  # type: ignore[return-value]

    def yaw(self, name: str) -> float:
        orn = self.state[name].get("orientation")
        return quat_yaw(orn) if orn else 0.0

    def travel_z(self, extra: float = 0.0) -> float:
        tops = [self.position(n)[2] + SIZE / 2 for n in self.blocks() if n != self.held]
        top = max(tops, default=self.config.table_z)
        return max(self.config.min_travel_z, top + self.config.travel_margin + extra)

    def park(self) -> None:
        c = self.config
        retreat(self.arm, self.travel_z(SIZE if self.held else 0.0), c.speed, c.accel)
        self.arm.move_to(down_pose(*c.park, 0.0), c.speed, c.accel)

    def go_over(self, x: float, y: float, yaw: float, z: float) -> None:
        """Up to travel height ``z`` where the TCP is, then across to over (x, y)."""
        c = self.config
        retreat(self.arm, z, c.speed, c.accel)
        self.arm.move_to(down_pose(x, y, z, yaw), c.speed, c.accel)


# --------------------------------------------------------------------------- motions


def _missing(cell: Workcell, action: str, names: Sequence[str]) -> ExecutionOutcome | None:
    for n in names:
        if n not in cell.state or not isinstance(cell.state[n], Mapping) or "position" not in cell.state[n]:
            seen = ", ".join(cell.blocks()) or "none"
            return ExecutionOutcome(False, f"{action}: block {n} is not in the perceived state (seen: {seen})")
    return None


def _guard(action: str, body: Callable[[], ExecutionOutcome]) -> ExecutionOutcome:
    """Run a skill body; an arm failure (other than a stop) is the skill's failed outcome."""
    try:
        return body()
    except RobotStopped:
        raise
    except ArmError as exc:
        return ExecutionOutcome(False, f"{action}: {exc}")


def _grasp(cell: Workcell, action: str, ob: str) -> ExecutionOutcome:
    if cell.held is not None:
        return ExecutionOutcome(False, f"{action}: the gripper already holds {cell.held}, so it cannot grasp {ob}")
    missing = _missing(cell, action, [ob])
    if missing:
        return missing

    def body() -> ExecutionOutcome:
        c, arm = cell.config, cell.arm
        x, y, z = cell.position(ob)
        grasp_z = max(c.table_z + 0.012, z - c.grasp_below_centre)
        travel = cell.travel_z()
        # A cube can be grasped every quarter turn: the hand yaws within half a turn of
        # straight, the fingers farthest from the other blocks first, then the least turn.
        base = fold_yaw(cell.yaw(ob))
        choices = [base + k * math.pi / 2 for k in (-2, -1, 0, 1, 2) if abs(base + k * math.pi / 2) <= math.pi / 2 + 1e-6]
        choices.sort(key=lambda w: (-round(min(_hand_clearance(cell, ob, (x, y, z), w), 0.05), 3), abs(w)))
        yaw = next((w for w in choices if cell.reachable(down_pose(x, y, grasp_z, w))
                    and cell.reachable(down_pose(x, y, travel, w))), None)
        if yaw is None:
            return ExecutionOutcome(False, f"{action}: {ob} at {fmt((x, y, z))} is out of the arm's reach")
        arm.release()
        cell.go_over(x, y, yaw, travel)
        arm.move_to(down_pose(x, y, grasp_z + c.clearance, yaw), c.speed, c.accel)
        arm.move_to(down_pose(x, y, grasp_z, yaw), c.slow_speed, c.accel)
        if not arm.grasp():
            arm.release()
            cell.park()
            return ExecutionOutcome(False, f"{action}: the grasp missed {ob} at {fmt((x, y, z))}: the fingers closed on nothing")
        seen = cell.perceive() if cell.perceive is not None else None
        other = ((seen or {}).get("gripper") or {}).get("holding")
        if other is not None and other != ob:
            # The world knows what the fingers closed on: another block than the one asked for.
            arm.release()
            cell.park()
            return ExecutionOutcome(False, f"{action}: the grasp missed {ob}: the fingers closed on {other} instead")
        cell.held, cell.grasp_offset_z, cell.picked_from = ob, grasp_z - z, (x, y, z)
        # Straight up over where it was grasped, clear of the others, then away.
        arm.move_to(down_pose(x, y, cell.travel_z(SIZE), yaw), c.lift_speed or c.speed, c.accel)
        cell.park()
        if not arm.gripper_state().object_detected:
            cell.held = None
            arm.release()
            return ExecutionOutcome(False, f"{action}: {ob} slipped out of the gripper and dropped")
        return ExecutionOutcome(True)

    return _guard(action, body)


def _place(cell: Workcell, action: str, ob: str, target: Sequence[float], block_yaw: float, where: str,
           across: float | None = None) -> ExecutionOutcome:
    """Put the held ``ob`` with its centre at ``target``, turned ``block_yaw`` (mod a
    quarter turn). ``across``: the direction (world angle) of neighbours at that height;
    the fingers then open across it, not into a neighbour."""
    if cell.held is None:
        return ExecutionOutcome(False, f"{action}: the gripper holds nothing, so it cannot put {ob} down")
    if cell.held != ob:
        return ExecutionOutcome(False, f"{action}: the gripper holds {cell.held}, not {ob}")
    c, arm = cell.config, cell.arm
    tx, ty, tz = (float(v) for v in target)
    # Grasped at the block's folded yaw, the block is square to the hand: hand yaws
    # that put it at block_yaw are block_yaw + k quarter turns. Best first: fingers
    # farthest from the neighbours at the target's height, then the least turn.
    here = tool_yaw(arm.tcp_pose())
    choices = [block_yaw + k * math.pi / 2 for k in range(-4, 5)]
    choices = [y for y in choices if -math.pi / 2 - 1e-6 <= y <= math.pi / 2 + 1e-6]
    neighbours = [cell.position(n) for n in cell.blocks() if n != ob and abs(cell.position(n)[2] - tz) < 0.03]
    if across is not None:
        neighbours.append((tx + math.cos(across) * SPACING, ty + math.sin(across) * SPACING, tz))

    def clearance(yaw: float) -> float:
        # At hand yaw ``yaw`` the fingers open along the tool's y axis.
        fx, fy = -math.sin(yaw) * 0.045, math.cos(yaw) * 0.045
        points = ((tx + fx, ty + fy), (tx - fx, ty - fy))
        return min((math.dist(p, n[:2]) for p in points for n in neighbours), default=1.0)

    choices.sort(key=lambda y: (-round(min(clearance(y), 0.06), 3), abs(y - here)))
    goal_z = tz + cell.grasp_offset_z + c.place_above
    travel = cell.travel_z(SIZE + cell.grasp_offset_z)
    # The best hand yaw the arm can reach the target with, from above.
    yaw = next((y for y in choices if cell.reachable(down_pose(tx, ty, goal_z, y))
                and cell.reachable(down_pose(tx, ty, travel, y))), None)
    if yaw is None:
        return ExecutionOutcome(False, f"{action}: {where} at {fmt((tx, ty, tz))} is out of the arm's reach; "
                                f"{ob} is still in the gripper")

    def body() -> ExecutionOutcome:
        cell.go_over(tx, ty, yaw, travel)
        arm.move_to(down_pose(tx, ty, goal_z + c.clearance, yaw), c.speed, c.accel)
        arm.move_to(down_pose(tx, ty, goal_z, yaw), c.slow_speed, c.accel)
        arm.release(c.release_width)
        cell.held, cell.last_place = None, (ob, (tx, ty, tz))
        # The block is where it was put, not in the hand where the state last saw it:
        # travel heights from here on are over it.
        cell.state = {**cell.state, ob: {**cell.state[ob], "position": [tx, ty, tz]}}
        retreat(arm, goal_z + c.clearance + 0.02, c.slow_speed, c.accel)
        arm.release()
        cell.park()
        if cell.perceive is not None:
            now = cell.perceive()
            if ob in now and "position" in now[ob]:
                p = [float(v) for v in now[ob]["position"]]
                dxy, dz = math.hypot(p[0] - tx, p[1] - ty), p[2] - tz
                tilt = tilt_deg(now[ob]["orientation"]) if now[ob].get("orientation") else 0.0
                if tilt > c.tilt_deg:
                    return ExecutionOutcome(False, f"{action}: {ob} did not stay {where}: it tipped over "
                                            f"(tilted {tilt:.0f} degrees) and came to rest at {fmt(p)}")
                if dxy > c.tol_xy or abs(dz) > c.tol_z:
                    return ExecutionOutcome(False, f"{action}: {ob} did not stay {where}: it came to rest at {fmt(p)}, "
                                            f"{dxy * 100:.1f} cm to the side and {dz * 100:+.1f} cm above or below {fmt((tx, ty, tz))}")
        return ExecutionOutcome(True)

    return _guard(action, body)


def _hand_clearance(cell: Workcell, ob: str, target: Sequence[float], yaw: float) -> float:
    """How far (m) the hand, grasping a block centred at ``target`` turned ``yaw``, keeps from the other blocks:
    the fingers from blocks at their height, the hand's housing (about 22 cm long along
    the fingers' axis) from blocks that reach up to it."""
    sx, sy = math.cos(yaw + math.pi / 2), math.sin(yaw + math.pi / 2)  # the fingers' axis
    best = 1.0
    for n in cell.blocks():
        if n == ob or n == cell.held:
            continue
        p = cell.position(n)
        dx, dy = p[0] - target[0], p[1] - target[1]
        along, across = abs(dx * sx + dy * sy), abs(-dx * sy + dy * sx)
        zones = []
        if abs(p[2] - target[2]) < 0.06:
            zones.append((0.025, 0.05, 0.012))  # a finger: along from..to, half width across
        if p[2] + SIZE / 2 > target[2] + 0.03:
            zones.append((0.0, 0.11, 0.035))  # the hand's housing
        for lo, hi, half in zones:
            best = min(best, math.hypot(max(lo - along, 0.0, along - hi), max(0.0, across - half)))
    return best


def _free_spot(cell: Workcell, near: Sequence[float]) -> tuple[float, float]:
    """The free spot on the table nearest ``near``: at least 9 cm from every other block,
    and, for an arm that can tell (``clear_of_blocks``), where the whole arm grasping a
    block there keeps clear of the other blocks (a forearm comes down low beside a tall
    tower standing 15 cm away)."""
    others = [cell.position(n) for n in cell.blocks() if n != cell.held]
    spots = []
    for i in range(7):
        for j in range(11):
            x, y = 0.35 + 0.05 * i, -0.25 + 0.05 * j
            if all(math.hypot(x - o[0], y - o[1]) > 0.09 for o in others):
                spots.append((math.hypot(x - near[0], y - near[1]), x, y))
    if not spots:
        return float(near[0]), float(near[1])
    spots.sort()
    clear = getattr(cell.arm, "clear_of_blocks", None)
    if clear is not None:
        grasp_z = cell.config.table_z + SIZE / 2 - cell.config.grasp_below_centre
        for _d, x, y in spots:
            if clear(down_pose(x, y, grasp_z)) and clear(down_pose(x, y, grasp_z + 0.05)):
                return x, y
    return spots[0][1], spots[0][2]


def pickup(cell: Workcell, ob: str) -> ExecutionOutcome:
    return _grasp(cell, f"(pickup {ob})", ob)


def unstack(cell: Workcell, ob: str, underob: str) -> ExecutionOutcome:
    return _grasp(cell, f"(unstack {ob} {underob})", ob)


def putdown(cell: Workcell, ob: str) -> ExecutionOutcome:
    near = cell.picked_from or (0.5, 0.0, 0.0)
    x, y = _free_spot(cell, near)
    return _place(cell, f"(putdown {ob})", ob, (x, y, cell.config.table_z + SIZE / 2), 0.0, "on the table")


def stack(cell: Workcell, ob: str, underob: str) -> ExecutionOutcome:
    action = f"(stack {ob} {underob})"
    missing = _missing(cell, action, [underob])
    if missing:
        return missing
    x, y, z = cell.position(underob)
    return _place(cell, action, ob, (x, y, z + SIZE), fold_yaw(cell.yaw(underob)), f"on top of {underob}")


def stack_on_two(cell: Workcell, ob: str, a: str, b: str) -> ExecutionOutcome:
    action = f"(stack_on_two {ob} {a} {b})"
    missing = _missing(cell, action, [a, b])
    if missing:
        return missing
    pa, pb = cell.position(a), cell.position(b)
    row = math.atan2(pb[1] - pa[1], pb[0] - pa[0])
    target = ((pa[0] + pb[0]) / 2, (pa[1] + pb[1]) / 2, max(pa[2], pb[2]) + SIZE)
    return _place(cell, action, ob, target, fold_yaw(row), f"on top of {a} and {b}", across=row)


def place_between(cell: Workcell, ob: str, a: str, b: str) -> ExecutionOutcome:
    action = f"(place_between {ob} {a} {b})"
    missing = _missing(cell, action, [a, b])
    if missing:
        return missing
    pa, pb = cell.position(a), cell.position(b)
    row = math.atan2(pb[1] - pa[1], pb[0] - pa[0])
    target = ((pa[0] + pb[0]) / 2, (pa[1] + pb[1]) / 2, (pa[2] + pb[2]) / 2)
    return _place(cell, action, ob, target, fold_yaw(row), f"between {a} and {b}", across=row)


def _beside(kind: str, words: str) -> Callable[..., ExecutionOutcome]:
    dx, dy = OFFSETS[kind]

    def place(cell: Workcell, ob: str, ref: str) -> ExecutionOutcome:
        action = f"({kind} {ob} {ref})"
        missing = _missing(cell, action, [ref])
        if missing:
            return missing
        x, y, _z = cell.position(ref)
        target = (x + dx, y + dy, cell.config.table_z + SIZE / 2)
        return _place(cell, action, ob, target, 0.0, f"{words} {ref}", across=math.atan2(-dy, -dx))

    place.__name__ = kind
    place.__doc__ = DOCS[kind][1]
    return place


IMPLEMENTATIONS: dict[str, Callable[..., ExecutionOutcome]] = {
    "pickup": pickup,
    "putdown": putdown,
    "stack": stack,
    "unstack": unstack,
    "place_between": place_between,
    "stack_on_two": stack_on_two,
    "place_in_front_of": _beside("place_in_front_of", "in front of"),
    "place_behind": _beside("place_behind", "behind"),
    "place_to_right_of": _beside("place_to_right_of", "to the right of"),
    "place_to_left_of": _beside("place_to_left_of", "to the left of"),
}
for _name, _fn in IMPLEMENTATIONS.items():
    if not _fn.__doc__:
        _fn.__doc__ = DOCS[_name][1]


@attrs.define
class TabletopSkills:
    """The ten BlocksWorld++ skills, over any arm with an adapter to
    :class:`climb_tabletop.arm.ArmInterface`.

    ``implementation(name)`` returns ``fn(cell: Workcell, *blocks) -> ExecutionOutcome``:
    its first argument is a :class:`Workcell` around the world's arm adapter, which is
    what :attr:`interface` names. The ``pybullet``, ``mujoco`` and ``ur`` environments
    offer it; :func:`run_skill` is how they call a skill.
    """

    name = "blocksworld-pp"
    #: What the implementations' first argument is: a Workcell over an ArmInterface.
    interface = ARM_INTERFACE

    def skills(self) -> tuple[Skill, ...]:
        """The ten skills, as the language model reads them."""
        return tuple(Skill(n, tuple(SkillParameter(p, "block") for p in params), doc) for n, (params, doc) in DOCS.items())

    def implementation(self, name: str) -> Callable[..., ExecutionOutcome] | None:
        """The motion behind skill ``name`` (``None`` for a name that is not a skill)."""
        return IMPLEMENTATIONS.get(name)


def run_skill(skills: Any, cell: Workcell, name: str, args: Sequence[str]) -> ExecutionOutcome:
    """Look skill ``name`` up in ``skills`` and run it on ``cell``, checking the name,
    the arity and the block names first (every failure is an outcome; a stop raises)."""
    action = f"({' '.join((name, *args))})"
    spec = find_skill(skills.skills(), name)
    fn = skills.implementation(spec.name) if spec is not None else None
    if fn is None:
        names = ", ".join(s.name for s in skills.skills())
        return ExecutionOutcome(False, f"{action}: the robot has no skill {name!r}; its skills are {names}")
    if len(args) != spec.arity:
        return ExecutionOutcome(False, f"{action}: {name} takes {spec.arity} blocks, not {len(args)}")
    if len(set(args)) != len(args):
        return ExecutionOutcome(False, f"{action}: a block cannot be placed relative to itself")
    missing = _missing(cell, action, args)
    if missing:
        return missing
    return fn(cell, *args)
