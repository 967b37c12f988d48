"""Faults stop a task; they are not the model's fault.

The CLIMB loop runs a two-block task ("put b2 on b1") with a scripted world model in
two tabletop worlds, and a fault is injected mid-plan: the PyBullet simulation loses
its physics server (a real ``pybullet.error`` from the simulator), and the UR fake hits
a protective stop halfway through a move. Each time the task ends at once with the
fault as its reason, no model call is made after it (the script has exactly the
replies before it; the log shows no call after the fault), the world-model store is
byte for byte what it was, and the run goes on with the next task, or, for the robot,
stops there. Every reply is a fixture written for this test; the planner, the
sandbox, the simulation and the fake robot's driver are real.
"""

from __future__ import annotations

import json
from pathlib import Path

import attrs
import pytest

import climb_core
from climb_core import compose
from climb_core.plugins import PluginHost
from climb_core.store.model_store import ModelStore
from climb_core.types import Predicate, SkillParameter, Task, WorldModel
from climb_tabletop import curriculum as C
from climb_tabletop import reference

Z = C.SIZE / 2


def scene(task_id: str) -> Task:
    return Task(task_id, "Two blocks stand on the table: b1 (red) and b2 (green). The hand is empty. Put b2 on b1.",
                "faults", initial_state={"blocks": [{"name": "b1", "index": 0, "position": [0.5, 0.0, Z]},
                                                    {"name": "b2", "index": 1, "position": [0.45, 0.15, Z]}]},
                goal={"relations": [["on", "b2", "b1"]]})


@attrs.define
class TwoTasks:
    """Two tasks of the same scene, so that a run that goes on has a next task."""

    name = "faults"
    domain_description = reference.DESCRIPTION
    ground_truth_domain = reference.DOMAIN
    skill_library = "blocksworld-pp"

    def tasks(self):
        return [scene("first"), scene("second")]


DOMAIN = """
(define (domain stack-two)
  (:requirements :strips :typing)
  (:types block)
  (:predicates (ontable ?x - block) (holding ?x - block) (handempty) (on ?x - block ?y - block))
  (:action pickup
    :parameters (?ob - block)
    :precondition (and (ontable ?ob) (handempty))
    :effect (and (holding ?ob) (not (ontable ?ob)) (not (handempty))))
  (:action stack
    :parameters (?ob - block ?underob - block)
    :precondition (holding ?ob)
    :effect (and (on ?ob ?underob) (handempty) (not (holding ?ob)))))
"""

PROBLEM = """
(define (problem first) (:domain stack-two)
  (:objects b1 b2 - block)
  (:init (ontable b1) (ontable b2) (handempty))
  (:goal (on b2 b1)))
"""

PREDICATES = [
    {"name": "ontable", "parameters": ["?x - block"], "description": "x stands on the table, not in the hand"},
    {"name": "holding", "parameters": ["?x - block"], "description": "the gripper holds x"},
    {"name": "handempty", "parameters": [], "description": "the gripper holds nothing"},
    {"name": "on", "parameters": ["?x - block", "?y - block"], "description": "x rests centred on top of y"},
]

GROUNDING = '''import math


def ontable(state, x):
    return state["gripper"]["holding"] != x and abs(state[x]["position"][2] - 0.025) < 0.01


def holding(state, x):
    return state["gripper"]["holding"] == x


def handempty(state):
    return state["gripper"]["holding"] is None


def on(state, x, y):
    if x == y or state["gripper"]["holding"] in (x, y):
        return False
    px, py = state[x]["position"], state[y]["position"]
    return math.hypot(px[0] - py[0], px[1] - py[1]) < 0.015 and abs(px[2] - py[2] - 0.05) < 0.01
'''


def fence(lang: str, body: str) -> str:
    return f"```{lang}\n{body.strip()}\n```"


#: The domain and problem generation: all a task asks of the model before its plan runs
#: (the stored model's predicates come with their grounding functions).
REPLIES = [
    "A model of stacking two blocks.\n" + fence("pddl", DOMAIN) + "\n" + fence("pddl", PROBLEM) + "\n"
    + fence("json", json.dumps(PREDICATES)),
]


class Injector:
    """A test plugin: the suite, and the fault, injected once the first plan is found."""

    def __init__(self, inject):
        self.inject, self.system, self.done = inject, None, False

    @climb_core.hookimpl
    def register_task_suites(self, register):
        register(TwoTasks, name="faults")

    @climb_core.hookimpl
    def plan_found(self, run, task, rollout, result, validation):
        if not self.done and self.system is not None:
            self.done = True
            self.inject(self.system.environment)


def seeded_store(path: Path) -> dict[str, bytes]:
    """A store holding a model from an earlier task; returns its files' bytes."""
    sources = {"ontable": GROUNDING, "holding": GROUNDING, "handempty": GROUNDING, "on": GROUNDING}
    preds = tuple(Predicate(p["name"], tuple(SkillParameter(a.split(" - ")[0].lstrip("?"), "block") for a in p["parameters"]),
                            p["description"], sources[p["name"]]) for p in PREDICATES)
    ModelStore(path).save(WorldModel(DOMAIN, preds), "earlier", note="an earlier task")
    return snapshot(path)


def snapshot(path: Path) -> dict[str, bytes]:
    return {str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()}


def run(tmp_path, environment, inject, replies):
    store = tmp_path / "store"
    before = seeded_store(store)
    injector = Injector(inject)
    host = PluginHost.load(extra=[("faults-test", injector)])
    spec = {"name": "faults", "suite": "faults", "environment": environment, "skills": "blocksworld-pp",
            "perception": "ground-truth", "planner": {"backend": "fast-downward", "timeout_s": 30},
            "llm": {"backend": "replay", "mode": "scripted", "replies": replies},
            "method": "climb", "climb": {"store": str(store), "max_rollouts": 3}}
    system = compose(spec, host=host)
    injector.system = system
    try:
        result = system.run(run_dir=str(tmp_path / "run"))
    finally:
        system.close()
    log = [json.loads(line) for line in (tmp_path / "run" / "run.jsonl").read_text().splitlines()]
    return result, log, before, snapshot(store)


def test_a_simulator_exception_in_pybullet_ends_the_task_and_the_run_goes_on(tmp_path):
    pytest.importorskip("climb_pybullet")

    def lose_the_physics_server(env):
        env.sim.p.disconnect()  # every later call into the simulator raises pybullet.error

    # Both tasks get the same reply: the first ends at its fault, the second runs.
    result, log, before, after = run(tmp_path, {"backend": "pybullet"}, lose_the_physics_server, REPLIES * 2)
    first, second = result.results
    assert not first.success and first.fault
    assert first.reason.startswith("environment fault: (pickup b2): the simulation failed: error: ")
    assert "Not connected to physics server" in first.reason and "the run stops" not in first.reason
    assert first.llm_calls == 1 and first.rollouts == 1 and first.steps == ()
    # No model call after the fault: nothing was asked between the fault and the next task.
    between = log[[e["event"] for e in log].index("plan_found"):[e["event"] for e in log].index("task_finished")]
    assert not [e for e in between if e["event"] == "llm_called"]
    assert [e["task"] for e in log if e["event"] == "model_updated" and e.get("reason") == "saved"] == ["second"]
    # The run went on: the next task started a fresh scene and solved it, and saved its model.
    assert second.success, second.reason
    assert second.fault == "" and second.llm_calls == 1
    # The faulted task left the store as it was; the solved one added its version beside it.
    assert set(after) > set(before)
    kept = [name for name in before if name.startswith("versions/")]
    assert kept and all(after[name] == before[name] for name in kept)
    assert "versions/0002/meta.json" in after and "second" in after["versions/0002/meta.json"].decode()


def test_a_protective_stop_on_the_ur_fake_ends_the_task_and_stops_the_run(tmp_path):
    pytest.importorskip("climb_ur")

    def protective_stop(env):
        env.fake_robot.stop_on_move = (env.fake_robot.moves + 2, "protective")  # halfway through the second move

    env = {"backend": "ur", "interface": "fake", "dry_run": False, "armed": True}
    result, log, before, after = run(tmp_path, env, protective_stop, REPLIES)
    assert len(result.results) == 1  # the second task was not started
    (first,) = result.results
    assert not first.success and first.fault and "protective stop" in first.fault
    assert first.reason.startswith("environment fault: (pickup b2): ")
    assert "the run stops here (1 task not started)" in first.reason and "teach pendant" in first.reason
    assert first.llm_calls == 1  # the generation, before the fault
    assert [e["event"] for e in log].count("llm_called") == 1
    assert not [e for e in log if e["event"] == "discrepancy_found"]  # nothing for the model to repair
    assert after == before  # the store, byte for byte
    assert [e["event"] for e in log][-1] == "run_finished"
