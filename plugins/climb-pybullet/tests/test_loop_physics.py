"""The CLIMB loop on the real PyBullet world, with scripted model replies.

The story: a task asks for b3 laid like a bridge across b1 and b2, which stand 20 cm
apart. The scripted first world model lets ``stack_on_two`` put a block on any two
blocks on the table. The Panda lowers b3 over the midpoint and lets go; with a 15 cm gap
under it b3 falls through onto the table (physics decides: nothing in the script says
where b3 ends up), and the skill reports that b3 did not stay on top of b1 and b2. The
predicate update invents ``(side-by-side ?a ?b)``, the grounding writes its function
(centre distance 5.5-8.5 cm, both on the table), and the plan repair makes it a
precondition of ``stack_on_two`` and an effect of ``place_behind``. The second rollout,
planned from the problem rebased on the perceived state (b3 now on the table), moves a
support next to the other and lays the bridge.

Why a bridge over a gap that is too wide, and not ``place_between`` into a gap that is
too narrow: in STRIPS with these skills no action can make a narrow gap wide with
exactly predicted effects (every placement but ``place_between`` puts a block 7 cm from
its reference, and ``place_between``'s midpoint placement widens a gap only when the
outer pair is twice as far apart, which its one schema cannot condition on), so the
repaired model could not plan the repair without a second discrepancy. Moving a block
*next to* another is a single two-parameter effect, which the model predicts exactly.

Every reply is a fixture written for this test; the planner, the validator, the
sandbox, the simulation and (in the second test) the AprilTag perception are real.
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import attrs
import pytest

import climb_core
from climb_core import compose
from climb_core.plugins import PluginHost
from climb_core.store.model_store import ModelStore
from climb_core.types import Task
from climb_tabletop import curriculum as C
from climb_pybullet import plugin as pybullet_plugin
from climb_tabletop import reference

Z = C.SIZE / 2

#: The lift story's replies are the offline physics demo's (specs/demo-physics-offline.yaml),
#: kept with the script that builds its cassette; the bridge story shares its base
#: predicates and grounding functions.
sys.path.insert(0, str(Path(__file__).resolve().parents[3] / "specs" / "fixtures"))
from build_physics_cassette import BASE_GROUNDING, BASE_PREDICATES  # noqa: E402
from build_physics_cassette import REPLIES as LIFT_REPLIES  # noqa: E402
from cassettes import fence  # noqa: E402  a reply's code block, as the builders write it

#: b1 and b2 stand 20 cm apart: a 15 cm gap, three blocks wide.
BRIDGE = Task(
    "bridge-gap",
    "Bridge. Three blocks stand on the table: b1 (red), b2 (green), b3 (blue). The hand is empty. "
    "Lay b3 like a bridge across b1 and b2, resting on both.",
    "bridge",
    initial_state={"blocks": [{"name": "b1", "index": 0, "position": [0.5, 0.0, Z]},
                              {"name": "b2", "index": 1, "position": [0.5, -0.2, Z]},
                              {"name": "b3", "index": 2, "position": [0.4, 0.2, Z]}]},
    goal={"relations": [["on-two", "b3", "b1", "b2"]]},
)


@attrs.define
class SceneSuite:
    """One hand-built BlocksWorld++ scene for a loop test."""

    name: str
    task: Task
    domain_description = reference.DESCRIPTION
    ground_truth_domain = reference.DOMAIN
    skill_library = "panda"

    def tasks(self):
        return [self.task]


class BridgePlugin:
    @climb_core.hookimpl
    def register_task_suites(self, register):
        # The bridge scene (a placement the skill reports failed) and the lift scene (the
        # grounding test below: a side effect only the grounding functions see).
        register(lambda: SceneSuite("bridge", BRIDGE), name="bridge")
        register(lambda: SceneSuite("lift", LIFT), name="lift")



# --------------------------------------------------------------------------- the scripted model

FIRST_DOMAIN = """
(define (domain bridge)
  (:requirements :strips :typing)
  (:types block)
  (:predicates (ontable ?x - block) (holding ?x - block) (handempty)
               (on-two ?x - block ?a - block ?b - block))
  (:action pickup
    :parameters (?ob - block)
    :precondition (and (ontable ?ob) (handempty))
    :effect (and (holding ?ob) (not (ontable ?ob)) (not (handempty))))
  (:action putdown
    :parameters (?ob - block)
    :precondition (holding ?ob)
    :effect (and (ontable ?ob) (handempty) (not (holding ?ob))))
  (:action stack_on_two
    :parameters (?ob - block ?a - block ?b - block)
    :precondition (and (holding ?ob) (ontable ?a) (ontable ?b))
    :effect (and (on-two ?ob ?a ?b) (on-two ?ob ?b ?a) (handempty) (not (holding ?ob)))))
"""

REPAIRED_DOMAIN = """
(define (domain bridge)
  (:requirements :strips :typing)
  (:types block)
  (:predicates (ontable ?x - block) (holding ?x - block) (handempty)
               (on-two ?x - block ?a - block ?b - block)
               (side-by-side ?a - block ?b - block))
  (:action pickup
    :parameters (?ob - block)
    :precondition (and (ontable ?ob) (handempty))
    :effect (and (holding ?ob) (not (ontable ?ob)) (not (handempty))))
  (:action putdown
    :parameters (?ob - block)
    :precondition (holding ?ob)
    :effect (and (ontable ?ob) (handempty) (not (holding ?ob))))
  (:action place_behind
    :parameters (?ob - block ?ref - block)
    :precondition (and (holding ?ob) (ontable ?ref))
    :effect (and (ontable ?ob) (handempty) (not (holding ?ob)) (side-by-side ?ob ?ref) (side-by-side ?ref ?ob)))
  (:action stack_on_two
    :parameters (?ob - block ?a - block ?b - block)
    :precondition (and (holding ?ob) (ontable ?a) (ontable ?b) (side-by-side ?a ?b))
    :effect (and (on-two ?ob ?a ?b) (on-two ?ob ?b ?a) (handempty) (not (holding ?ob)))))
"""

PROBLEM = """
(define (problem bridge-gap) (:domain bridge)
  (:objects b1 b2 b3 - block)
  (:init (ontable b1) (ontable b2) (ontable b3) (handempty))
  (:goal (on-two b3 b1 b2)))
"""

#: What the repair writes for the world as it is now: b3 fell onto the table, so the
#: scene's atoms are those of the start again (the loop rebases :init on the perceived
#: state whatever the reply says).
PROBLEM_NOW = PROBLEM

PREDICATES = BASE_PREDICATES  # ontable, holding, handempty, on-two: shared with the lift story's builder
SIDE_BY_SIDE = {"name": "side-by-side", "parameters": [{"name": "a", "type": "block"}, {"name": "b", "type": "block"}],
                "description": "a and b stand on the table next to each other, 5.5 to 8.5 cm from centre to centre, "
                               "so that a block laid across them rests on both",
                "change": "add"}

#: Grounding functions over this world's state: state[block]["position"] = [x, y, z]
#: (block centre, metres; the table top is z = 0), state["gripper"]["holding"].
GROUNDING = {
    **BASE_GROUNDING,
    "side-by-side": '''def side_by_side(state, a, b):
    if a == b or state["gripper"]["holding"] in (a, b):
        return False
    pa, pb = state[a]["position"], state[b]["position"]
    if abs(pa[2] - 0.025) > 0.01 or abs(pb[2] - 0.025) > 0.01:
        return False
    return 0.055 <= math.hypot(pa[0] - pb[0], pa[1] - pb[1]) <= 0.085
''',
}


def grounding_reply(names):
    body = "import math\n\n\n" + "\n\n".join(GROUNDING[n] for n in names)
    return "Here are the functions.\n" + fence("python", body)


REPLIES = [
    "A first model: stack_on_two lays the held block on any two blocks on the table.\n"
    + fence("pddl", FIRST_DOMAIN) + "\n" + fence("pddl", PROBLEM) + "\n" + fence("json", json.dumps(PREDICATES)),
    grounding_reply(["ontable", "holding", "handempty", "on-two"]),
    "b3 fell through the gap between b1 and b2 onto the table: they stand 20 cm apart, far wider than a block. "
    "A bridge needs its two supports next to each other.\n" + fence("json", json.dumps([SIDE_BY_SIDE])),
    grounding_reply(["side-by-side"]),
    "stack_on_two now needs its supports side by side; placing a block behind another puts them side by side. "
    "b3 lies on the table now.\n" + fence("pddl", REPAIRED_DOMAIN) + "\n" + fence("pddl", PROBLEM_NOW),
]


# --------------------------------------------------------------------------- running it


def spec(tmp_path, environment=None, perception="ground-truth", replies=None, suite="bridge"):
    return {
        "name": "bridge-loop",
        "suite": suite,
        "environment": environment or {"backend": "pybullet"},
        "skills": "panda",
        "perception": perception,
        "planner": {"backend": "fast-downward", "timeout_s": 30},
        "llm": {"backend": "replay", "mode": "scripted", "replies": list(REPLIES if replies is None else replies)},
        "method": "climb",
        "climb": {"store": str(tmp_path / "store"), "max_rollouts": 3},
    }


def run_loop(tmp_path, **kwargs):
    host = PluginHost.load(extra=[("pybullet-test", pybullet_plugin), ("bridge-test", BridgePlugin())])
    system = compose(spec(tmp_path, **kwargs), host=host)
    try:
        result = system.run(run_dir=str(tmp_path / "run"))
    finally:
        system.close()
    log = [json.loads(line) for line in (tmp_path / "run" / "run.jsonl").read_text().splitlines()]
    return result.results[0], log


def prompts(log, module):
    return [e["request"]["messages"][-1]["content"] for e in log if e["event"] == "llm_called" and e["module"] == module]


def prompt_state(prompt: str) -> dict:
    """The continuous state a prompt carries (its first ```json block)."""
    return json.loads(re.search(r"```json\n(.*?)\n```", prompt, re.S).group(1))


def check_story(task, log, tmp_path):
    assert task.success, task.reason
    assert task.rollouts == 2 and task.llm_calls == 5 and task.scripted
    # The discrepancy: the skill's own report of what physics did to b3.
    discrepancies = [e["discrepancy"] for e in log if e["event"] == "discrepancy_found"]
    assert len(discrepancies) == 1
    disc = discrepancies[0]
    assert disc["action"] == {"name": "stack_on_two", "args": ["b3", "b1", "b2"]} and disc["step"] == 1
    assert "b3 did not stay on top of b1 and b2" in disc["message"] and "-5.0 cm" in disc["message"]
    # The predicate update saw the plan, the failure, and the perceived state after it:
    # b3 on the table (z = half a block), midway between b1 and b2. Physics put it there.
    update = prompts(log, "predicate_update")[0]
    assert "(stack_on_two b3 b1 b2)" in update and "did not stay on top of b1 and b2" in update
    assert "(on-two b3 b1 b2)" not in update.split("The model predicted:")[1].split("\n")[0]  # not before the step
    after = prompt_state(update)
    b1, b2, b3 = (after[n]["position"] for n in ("b1", "b2", "b3"))
    assert b3[2] == pytest.approx(Z, abs=0.004)  # fell to the table, not resting on the supports (z = 7.5 cm)
    assert b3[1] == pytest.approx((b1[1] + b2[1]) / 2, abs=0.01) and after["gripper"]["holding"] is None
    # The new predicate was grounded on that state (its prompt carries it too).
    grounding = prompts(log, "predicate_grounding")
    assert len(grounding) == 2 and "side-by-side" in grounding[1] and '"position"' in grounding[1]
    # The repair got the failure, the new predicate and the state now.
    repair = prompts(log, "plan_repair")[0]
    assert "side-by-side" in repair and "5.5 to 8.5 cm" in repair and '"position"' in repair
    # The second rollout's plan: a support moved behind the other, then the bridge.
    plans = [e["result"]["plan"]["actions"] for e in log if e["event"] == "plan_found"]
    assert plans[0] == [{"name": "pickup", "args": ["b3"]}, {"name": "stack_on_two", "args": ["b3", "b1", "b2"]}]
    second = [(a["name"], *a["args"]) for a in plans[1]]
    assert len(second) == 4 and second[2] == ("pickup", "b3") and second[3] in (("stack_on_two", "b3", "b1", "b2"), ("stack_on_two", "b3", "b2", "b1"))
    assert second[:2] in ([("pickup", "b2"), ("place_behind", "b2", "b1")], [("pickup", "b1"), ("place_behind", "b1", "b2")])
    # The stored model carries the new predicate with its grounding source and description.
    stored = ModelStore(tmp_path / "store").load()
    pred = stored.predicate("side-by-side")
    assert "def side_by_side(state, a, b):" in pred.grounding and "0.055" in pred.grounding
    assert "5.5 to 8.5 cm" in pred.description
    assert "(side-by-side ?a ?b)" in stored.domain
    assert all(p.grounding for p in stored.predicates)
    return second


def test_a_bridge_over_a_wide_gap_falls_and_the_loop_learns_side_by_side(tmp_path):
    task, log = run_loop(tmp_path)
    check_story(task, log, tmp_path)


def test_the_same_story_from_apriltag_camera_images(tmp_path):
    pytest.importorskip("cv2")
    task, log = run_loop(tmp_path, environment={"backend": "pybullet", "render": True},
                         perception={"backend": "apriltag"})
    check_story(task, log, tmp_path)
    # The states the modules saw came from the camera: the compact form names the tag
    # detections' bookkeeping it leaves out (reprojection errors, whether a tag was seen),
    # which the simulator's own state does not have.
    grounding = prompts(log, "predicate_grounding")[0]
    left_out = re.search(r"Not shown: ([^.]*)\.", grounding).group(1).split(", ")
    assert {"reprojection_px", "seen", "tag_id"} <= set(left_out) and "colour" not in left_out


# --------------------------------------------------------------------------- a side effect only grounding sees

#: b3 lies across b1 and b2 (7.5 cm apart, one behind the other); b4 stands apart. (Where b3 ends
#: up when b1 is lifted is physics: with the supports 7 cm apart the hand nudges b3 to the edge
#: of b2, where it may balance; 7.5 cm apart it tips off.)
LIFT = Task(
    "lift-a-support",
    "Four blocks: b1 (red) and b2 (green) stand on the table side by side, b2 behind b1, with b3 (blue) laid "
    "across them like a bridge; b4 (yellow) stands on its own. The hand is empty. Put b1 on top of b4.",
    "lift",
    initial_state={"blocks": [{"name": "b1", "index": 0, "position": [0.5, 0.0, Z]},
                              {"name": "b2", "index": 1, "position": [0.575, 0.0, Z]},
                              {"name": "b3", "index": 2, "position": [0.5375, 0.0, 3 * Z]},
                              {"name": "b4", "index": 3, "position": [0.45, -0.15, Z]}]},
    goal={"relations": [["on", "b1", "b4"]]},
)

def test_grounding_finds_what_the_skill_did_not_report(tmp_path):
    """The skill says pickup went fine; the grounding functions see that the bridge fell.

    The first model lets pickup take any block on the table. The Panda grasps b1, one
    support of the bridge b3, and lifts it: the grasp holds, so the skill reports
    success, but b3 loses a support and tips onto the table (physics decides where). Only
    the grounding functions, run on the perceived state, see it: the predicted
    ``(on-two b3 b1 b2)`` is gone and ``(ontable b3)`` holds. The predicate update invents
    ``(clear ?x)``, the grounding writes it, the repair makes it a precondition of pickup,
    and rollout 2, planned from the world as it is (b1 in the hand), stacks b1 on b4.
    """
    task, log = run_loop(tmp_path, replies=LIFT_REPLIES, suite="lift")
    assert task.success, task.reason
    assert task.rollouts == 2 and task.llm_calls == 5 and task.scripted
    # The action succeeded as far as the skill could tell...
    executed = [e for e in log if e["event"] == "action_executed"]
    assert [(e["action"], e["outcome"]["ok"]) for e in executed] == [("(pickup b1)", True), ("(stack b1 b4)", True)]
    assert executed[0]["outcome"]["message"] == ""
    # ...and the discrepancy came from grounding the perceived state.
    discrepancies = [e["discrepancy"] for e in log if e["event"] == "discrepancy_found"]
    assert len(discrepancies) == 1
    disc = discrepancies[0]
    assert disc["action"] == {"name": "pickup", "args": ["b1"]} and disc["step"] == 0
    assert sorted(disc["missing"]) == ["(on-two b3 b1 b2)", "(on-two b3 b2 b1)"]
    assert disc["unexpected"] == ["(ontable b3)"]
    # The update saw the state after the fall: b1 in the hand, b3 on the table near b2.
    update = prompts(log, "predicate_update")[0]
    assert "(pickup b1)" in update and "(on-two b3 b1 b2)" in update
    after = prompt_state(update)
    assert after["gripper"]["holding"] == "b1"
    assert after["b3"]["position"][2] == pytest.approx(Z, abs=0.004)
    assert 0.5 < after["b3"]["position"][0] < 0.57  # it fell between where b1 stood and b2
    grounding = prompts(log, "predicate_grounding")
    assert len(grounding) == 2 and "clear" in grounding[1] and '"position"' in grounding[1]
    repair = prompts(log, "plan_repair")[0]
    assert "clear" in repair and "(on-two b3 b1 b2)" in repair and '"position"' in repair
    plans = [e["result"]["plan"]["actions"] for e in log if e["event"] == "plan_found"]
    assert plans[0] == [{"name": "pickup", "args": ["b1"]}, {"name": "stack", "args": ["b1", "b4"]}]
    assert plans[1] == [{"name": "stack", "args": ["b1", "b4"]}]
    stored = ModelStore(tmp_path / "store").load()
    assert "def clear(state, x):" in stored.predicate("clear").grounding
    assert "(clear ?ob)" in stored.domain.split(":action pickup")[1].split(":effect")[0]
    assert all(p.grounding for p in stored.predicates)


def test_the_offline_physics_demo_runs_as_documented(tmp_path):
    """``climb-cli compose specs/demo-physics-offline.yaml``: the same story from a spec,
    its tasks file and its cassette, as a user runs it."""
    import subprocess

    repo = Path(__file__).resolve().parents[3]
    proc = subprocess.run([sys.executable, "-c", "from climb_core.cli.main import main; main()", "compose",
                           "specs/demo-physics-offline.yaml", "--run-dir", str(tmp_path / "run")],
                          capture_output=True, text=True, cwd=repo, timeout=600)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-3000:]
    assert "1/1 tasks solved" in out and "discrepancy at plan step 1 (pickup b1)" in out
    assert "new predicate (clear ?x - block)" in out and "scripted fixtures" in out
    log = [json.loads(line) for line in (tmp_path / "run" / "run.jsonl").read_text().splitlines()]
    executed = [e for e in log if e["event"] == "action_executed"]
    assert executed[0]["action"] == "(pickup b1)" and executed[0]["outcome"]["ok"]  # the skill saw nothing wrong
    stored = ModelStore(tmp_path / "run" / "model").load()
    assert stored.predicate("clear").grounding and (tmp_path / "run" / "frames" / "lift-a-support" / "episode.gif").is_file()
