"""The perceived state as prompts show it: compact, documented, whole, and read by
grounding functions with the same keys."""

from __future__ import annotations

import json
import math
import re

import pytest

from climb_core.loop.grounding import Grounder
from climb_core.loop.language_modules import render_message, same_pddl, state_text
from climb_core.loop.prompt_state import compact, grounding_state, state_json, tilt_of, yaw_of
from climb_core.sandbox import GroundingSandbox
from climb_core.types import Predicate, SkillParameter


def quaternion(yaw: float, roll: float = 0.0) -> list[float]:
    """``[qx, qy, qz, qw]`` of a rotation by ``roll`` about x, then ``yaw`` about z."""
    cr, sr, cy, sy = math.cos(roll / 2), math.sin(roll / 2), math.cos(yaw / 2), math.sin(yaw / 2)
    return [sr * cy, sr * sy, cr * sy, cr * cy]


def perceived(n: int, holding: str | None = None) -> dict:
    """A state the way the PyBullet world reports it: 16-digit floats, quaternions, sizes,
    colours, tag ids, the gripper's pose, joints, camera settings and simulator time."""
    state = {}
    for i in range(n):
        x, y = 0.35 + 0.0713571428571 * (i % 5), -0.25 + 0.1000000000000001 * (i // 5)
        z = 0.025 + 0.05 * (i % 2) + 1.2345678e-5
        state[f"b{i + 1}"] = {"position": [x, y, z], "orientation": quaternion(0.1234567891234 * (i % 4) - 0.2),
                              "size": [0.05, 0.05, 0.05], "colour": "red", "tag_id": i, "reprojection_px": 0.123456789}
    state["gripper"] = {"open": holding is None, "holding": holding, "tcp": [0.25149, 0.0, 0.42034]}
    state["joints"] = [0.1234567] * 9
    state["camera"] = {"tag_size_m": 0.04, "tag_family": "tag36h11"}
    state["sim_time_s"] = 12.3456
    return state


def shown(text: str) -> dict:
    """The JSON of a state block, which must parse whole."""
    (body,) = re.findall(r"```json\n(.*?)\n```", text, re.S)
    return json.loads(body)


def test_the_compact_ten_block_state_keeps_every_position_within_a_millimetre_and_the_holder():
    state = perceived(10, holding="b4")
    text = state_text(state)
    data = shown(text)
    for name in (f"b{i + 1}" for i in range(10)):
        full, small = state[name]["position"], data[name]["position"]
        assert all(abs(a - b) <= 0.0005 + 1e-12 for a, b in zip(full, small)), name
        assert abs(data[name]["yaw"] - yaw_of(state[name]["orientation"])) <= 0.005 + 1e-12
    assert data["gripper"] == {"open": False, "holding": "b4"}


def test_the_compact_form_leaves_out_what_no_predicate_uses_and_says_so():
    text = state_json(perceived(10))  # as the grounding prompt shows it
    assert shown(state_text(perceived(10))) == shown(text)  # the PDDL prompts show the same values
    assert "Not shown" not in state_text(perceived(10))  # without naming what their readers cannot use
    data = shown(text)
    assert set(data) == {f"b{i + 1}" for i in range(10)} | {"gripper"}
    assert set(data["b1"]) == {"position", "yaw"}  # upright: no tilt; the shared size is said once
    assert "every size = [0.05,0.05,0.05]" in text
    for word in ("camera", "joints", "sim_time_s", "tag_id", "reprojection_px", "gripper tcp", "quaternions"):
        assert word in text.split("```")[0], word
    assert "0.1234567" not in text and "tag36h11" not in text


def test_tilt_is_shown_only_for_a_block_that_is_not_upright():
    state = perceived(2)
    state["b2"]["orientation"] = quaternion(0.3, roll=0.4)
    data = shown(state_text(state))
    assert "tilt" not in data["b1"] and data["b2"]["tilt"] == pytest.approx(0.4, abs=0.005)
    # A cube lying on another face is as upright as one standing.
    assert tilt_of(quaternion(0.2, roll=math.pi / 2)) == pytest.approx(0.0, abs=1e-9)


def test_sizes_that_differ_are_given_per_object():
    state = perceived(2)
    state["b2"]["size"] = [0.05, 0.05, 0.1]
    data = shown(state_text(state))
    assert data["b1"]["size"] == [0.05, 0.05, 0.05] and data["b2"]["size"] == [0.05, 0.05, 0.1]


def test_thirty_blocks_arrive_as_whole_json_with_every_block():
    data = shown(state_text(perceived(30)))
    assert {f"b{i + 1}" for i in range(30)} <= set(data)


def test_a_state_over_the_budget_is_summarised_by_rule_and_says_so():
    state = perceived(30)
    positions_only = state_json(state, budget_chars=1500)
    data = shown(positions_only)
    assert set(data["b7"]) == {"position"} and "every object shows only its position" in positions_only
    assert "the state has 30 objects" in positions_only
    cut = state_json(state, budget_chars=600)
    data = shown(cut)  # still whole JSON
    assert len(re.findall(r"```json\n(.*?)\n```", cut, re.S)[0]) <= 600
    objects = [k for k in data if k.startswith("b")]
    left = re.search(r"(\d+) of the 30 objects are left out: ([b\d ]+)\.", cut)
    assert left and int(left.group(1)) == 30 - len(objects) > 0
    assert set(left.group(2).split()) | set(objects) == {f"b{i + 1}" for i in range(30)}
    assert data["gripper"] == {"open": True, "holding": None}  # the gripper is never left out


def test_grounding_functions_read_the_keys_the_prompt_shows_in_the_sandbox():
    state = perceived(3)
    state["b2"]["orientation"] = quaternion(0.5, roll=0.6)
    full = grounding_state(state)
    assert full["joints"] == state["joints"] and full["b1"]["orientation"] == state["b1"]["orientation"]
    assert full["b2"]["yaw"] == pytest.approx(yaw_of(state["b2"]["orientation"]))
    source = ("def tipped(state, x):\n    return state[x]['tilt'] > 0.3 and abs(state[x]['yaw']) < 3.2 "
              "and state[x]['size'][2] == 0.05\n")
    pred = Predicate("tipped", (SkillParameter("x", "block"),), "x is not upright", source)
    domain = ("(define (domain d) (:requirements :strips :typing) (:types block) (:predicates (tipped ?x - block))"
              " (:action a :parameters (?x - block) :precondition (tipped ?x) :effect (not (tipped ?x))))")
    problem = "(define (problem p) (:domain d) (:objects b1 b2 b3 - block) (:init) (:goal (tipped b1)))"
    sandbox = GroundingSandbox()
    try:
        atoms, errors = Grounder(sandbox).atoms(domain, problem, [pred], state)
    finally:
        sandbox.close()
    assert not errors and atoms == {"(tipped b2)"}


def test_prompts_put_the_stable_part_first_and_mark_where_it_ends():
    fields = dict(domain_description="Blocks.", skills="pickup(ob): Grasp ob.", prior="", objects="b1 (block)",
                  requirements=":strips")
    one = render_message("domain_problem_generation", task="Stack b1.", state=state_text(perceived(2)), **fields)
    two = render_message("domain_problem_generation", task="Unstack b1.", state=state_text(perceived(3)), **fields)
    assert one.cache_prefix == two.cache_prefix > 0
    assert one.content[:one.cache_prefix] == two.content[:two.cache_prefix]
    stable, changing = one.content[:one.cache_prefix], one.content[one.cache_prefix:]
    assert "## Reply with" in stable and "Blocks." in stable
    assert "Stack b1." in changing and "```json" in changing and "%%" not in one.content


def test_a_stored_domain_repeated_in_another_layout_is_the_same_domain():
    stored = "(define (domain d)\n  (:predicates (on ?x ?y)) ; x on y\n  (:action a :parameters (?x) :effect (on ?x ?x)))"
    assert same_pddl(stored, "(define (domain d)\n(:predicates (on ?x ?y))\n(:action a\n :parameters (?x)\n :effect (on ?x ?x)))")
    assert not same_pddl(stored, stored.replace("(on ?x ?x)))", "(not (on ?x ?x))))"))


def test_skills_show_as_one_line_each_with_their_types():
    from climb_core.loop.language_modules import skills_text
    from climb_core.types import Skill, SkillParameter

    same = [Skill("pickup", (SkillParameter("ob", "block"),), "Grasp ob.\n\nDetails the model need not read."),
            Skill("stack", (SkillParameter("ob", "block"), SkillParameter("under", "block")), "Put the held ob\n  on under.")]
    assert skills_text(same) == "(every parameter has type block)\npickup(ob): Grasp ob.\nstack(ob, under): Put the held ob on under."
    mixed = [same[0], Skill("grasp", (SkillParameter("g", "gripper"), SkillParameter("o")), "Close g on o.")]
    assert skills_text(mixed) == "pickup(ob: block): Grasp ob.\ngrasp(g: gripper, o): Close g on o."


def test_objects_show_runs_of_numbered_names_by_their_ends():
    from climb_core.loop.language_modules import objects_text
    from climb_core.types import TaskObject

    objs = [TaskObject(f"b{i}", "block") for i in range(1, 11)] + [TaskObject("left", "gripper"), TaskObject("right", "gripper")]
    assert objects_text(objs) == "b1 to b10 (block); left, right (gripper)"
    gaps = [TaskObject(n, "block") for n in ("b1", "b2", "b4", "b5", "b6", "b10")]
    assert objects_text(gaps) == "b1, b2, b4 to b6, b10 (block)"
