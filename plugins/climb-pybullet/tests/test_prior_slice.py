"""A stored model's task-relevant slice on the BlocksWorld++ curriculum in PyBullet.

The store holds a model learned on a pyramid task: the basic manipulation (a block is
picked up only while it stands alone, so that no plan moves a block a relation was made
to), ``place_behind`` and the pyramid-only ``stack_on_two`` with its ``(on-two ?x ?a ?b)``, every predicate with
a grounding function. The curriculum's Line NS task is then run: domain generation is
shown only the slice the line needs (told that the rest is kept), the Panda builds the
line, and the store's new version is the union: the line's model with the pyramid's
action and predicate back, unchanged, so that a later pyramid task still finds them.

The store's model and the model's reply are fixtures written for this test (scripted,
not a model's output); the planner, the sandbox, the simulation and the store are real.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from climb_core import compose
from climb_core.loop.language_modules import domain_predicates
from climb_core.store.model_store import ModelStore
from climb_core.types import WorldModel

sys.path.insert(0, str(Path(__file__).resolve().parents[3] / "specs" / "fixtures"))
from build_prior_cassette import GROUNDING as DEMO_GROUNDING  # noqa: E402  the demo's hand-written functions
from cassettes import fence  # noqa: E402  a reply's code block, as the builders write it

PYRAMID_MODEL = """
(define (domain tabletop)
  (:requirements :strips :typing)
  (:types block)
  (:predicates (on ?x - block ?y - block) (ontable ?x - block) (clear ?x - block) (holding ?x - block) (handempty)
               (behind ?x - block ?r - block) (alone ?x - block)
               (on-two ?x - block ?a - block ?b - block))
  (:action pickup
    :parameters (?ob - block)
    :precondition (and (clear ?ob) (ontable ?ob) (handempty) (alone ?ob))
    :effect (and (holding ?ob) (not (ontable ?ob)) (not (clear ?ob)) (not (handempty)) (not (alone ?ob))))
  (:action putdown
    :parameters (?ob - block)
    :precondition (holding ?ob)
    :effect (and (ontable ?ob) (clear ?ob) (handempty) (not (holding ?ob))))
  (:action stack
    :parameters (?ob - block ?underob - block)
    :precondition (and (holding ?ob) (clear ?underob))
    :effect (and (on ?ob ?underob) (clear ?ob) (handempty) (not (holding ?ob)) (not (clear ?underob)) (not (alone ?underob))))
  (:action unstack
    :parameters (?ob - block ?underob - block)
    :precondition (and (on ?ob ?underob) (clear ?ob) (handempty))
    :effect (and (holding ?ob) (clear ?underob) (not (on ?ob ?underob)) (not (clear ?ob)) (not (handempty))))
  (:action place_behind
    :parameters (?ob - block ?ref - block)
    :precondition (and (holding ?ob) (ontable ?ref))
    :effect (and (behind ?ob ?ref) (ontable ?ob) (clear ?ob) (handempty) (not (holding ?ob)) (not (alone ?ref))))
  (:action stack_on_two
    :parameters (?ob - block ?a - block ?b - block)
    :precondition (and (holding ?ob) (clear ?a) (clear ?b))
    :effect (and (on-two ?ob ?a ?b) (on-two ?ob ?b ?a) (clear ?ob) (handempty) (not (holding ?ob)) (not (clear ?a)) (not (clear ?b))
                 (not (alone ?a)) (not (alone ?b)))))
"""

#: The line's model as the scripted reply writes it: the slice it was shown, repeated.
LINE_MODEL = (PYRAMID_MODEL.replace(" (on-two ?x - block ?a - block ?b - block)", "")
              .split("  (:action stack_on_two")[0].rstrip() + ")\n")

#: The grounding functions, as the offline prior demo's scripted replies write them.
GROUNDING = {name: DEMO_GROUNDING[name] for name in ("on", "ontable", "clear", "holding", "handempty", "behind", "alone", "on-two")}

PROBLEM = """
(define (problem line-ns) (:domain tabletop)
  (:objects b1 b2 b3 b4 - block)
  (:init (handempty))
  (:goal (and (ontable b1) (behind b2 b1) (behind b3 b2) (behind b4 b3))))
"""



def stored_model() -> WorldModel:
    import attrs

    return WorldModel(PYRAMID_MODEL, tuple(attrs.evolve(p, grounding=GROUNDING[p.name])
                                           for p in domain_predicates(PYRAMID_MODEL)))


def run_line(tmp_path, **climb):
    store = ModelStore(tmp_path / "store")
    store.save(stored_model(), "pyramid-3", note="a pyramid's model, written for this test")
    system = compose({
        "name": "prior-slice",
        "suite": "blocksworld-pp",
        "environment": {"backend": "pybullet"},
        "skills": "panda",
        "perception": "ground-truth",
        "planner": {"backend": "fast-downward", "timeout_s": 30},
        "llm": {"backend": "replay", "mode": "scripted",
                "replies": ["The stored model does it.\n" + fence("pddl", LINE_MODEL) + "\n" + fence("pddl", PROBLEM)]},
        "method": "climb",
        "tasks": ["line-ns"],
        "climb": {"store": str(tmp_path / "store"), "max_rollouts": 1, **climb},
    })
    try:
        result = system.run(run_dir=str(tmp_path / "run"))
    finally:
        system.close()
    log = [json.loads(line) for line in (tmp_path / "run" / "run.jsonl").read_text().splitlines()]
    return result.results[0], log, store


def test_a_line_task_sees_no_pyramid_action_and_the_store_keeps_it(tmp_path):
    task, log, store = run_line(tmp_path)
    assert task.success and task.rollouts == 1 and task.llm_calls == 1, task.reason
    (prompt,) = [e["request"]["messages"][-1]["content"] for e in log
                 if e["event"] == "llm_called" and e["module"] == "domain_problem_generation"]
    prior = prompt.split("## A world model learned on earlier tasks")[1]
    shown = prior.split("```pddl")[1].split("```")[0]
    assert "place_behind" in shown and "stack_on_two" not in shown and "on-two" not in shown
    assert "(:action stack_on_two" not in prompt
    assert "left out (kept for other tasks): actions stack_on_two; predicates on-two" in prior
    # The store's new version is the union: the pyramid's action and predicate, unchanged.
    saved = store.load()
    assert saved.version == 2 and saved.task == "line-ns"
    assert "(:action stack_on_two" in saved.domain and "(on-two ?x - block ?a - block ?b - block)" in saved.domain
    assert saved.predicate("on-two").grounding == GROUNDING["on-two"]
    assert "kept from version 1: actions stack_on_two; predicates on-two" in store.versions()[-1].note
    # Each grounding function the line used was confirmed after each of the plan's actions.
    steps = len(task.steps)
    assert saved.confirmations["behind"] == saved.confirmations["alone"] == steps == 6
    assert "on-two" not in saved.confirmations  # left out, never run, never confirmed
    # ... and it explains the line the Panda built.
    proc = subprocess.run([sys.executable, "-c", "from climb_core.cli.main import main; main()", "model", "check",
                           str(tmp_path / "store")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and "1 of 1 traces explained" in proc.stdout, proc.stdout + proc.stderr


def test_with_the_whole_prior_the_line_task_sees_the_pyramid_action(tmp_path):
    task, log, store = run_line(tmp_path, prior="whole")
    (prompt,) = [e["request"]["messages"][-1]["content"] for e in log
                 if e["event"] == "llm_called" and e["module"] == "domain_problem_generation"]
    assert "(:action stack_on_two" in prompt and "left out" not in prompt


def test_the_offline_prior_demo_runs_as_documented(tmp_path):
    """``climb-cli compose specs/demo-prior-offline.yaml``: Pyramid 3, then Line NS shown a
    slice, its verified ``clear`` kept, the union saved, from the spec and its cassette."""
    repo = Path(__file__).resolve().parents[3]
    proc = subprocess.run([sys.executable, "-c", "from climb_core.cli.main import main; main()", "compose",
                           "specs/demo-prior-offline.yaml", "--run-dir", str(tmp_path / "run")],
                          capture_output=True, text=True, cwd=repo, timeout=600)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-3000:]
    assert "2/2 tasks solved" in out and "scripted fixtures" in out
    assert "model sliced: left out actions place_to_right_of, stack_on_two; predicates right-of, on-two" in out
    log = [json.loads(line) for line in (tmp_path / "run" / "run.jsonl").read_text().splitlines()]
    grounding = [e["request"]["messages"][-1]["content"] for e in log
                 if e["event"] == "llm_called" and e["module"] == "predicate_grounding"]
    asked = grounding[-1].split("## Write a function for each of these predicates")[-1]
    assert "(behind ?x - block ?r - block)" in asked and "(clear" not in asked  # clear's function is verified
    store = ModelStore(tmp_path / "run" / "model")
    saved = store.load()
    assert "(:action stack_on_two" in saved.domain and "(:action place_behind" in saved.domain
    assert saved.predicate("clear").description == "no block rests on x, and x is not in the hand"  # kept with its function
    assert saved.confirmations["clear"] == 10 and saved.confirmations["on-two"] == 4
    assert [t.task_id for t in store.traces()] == ["line-ns", "pyramid-3"]
