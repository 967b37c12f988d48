"""The grounding experiment in PyBullet: labelled states from the simulator, and the
whole experiment offline (``specs/demo-grounding-offline.yaml``, scripted replies).

The physics, the planner, the sandbox and (in one test) the AprilTag perception are real.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from climb_core import compose
from climb_tabletop import curriculum as C
from climb_tabletop.examples import DISTURBANCES

REPO = Path(__file__).resolve().parents[3]
SPEC = REPO / "specs" / "demo-grounding-offline.yaml"


@pytest.fixture(scope="module")
def examples():
    system = compose({"name": "g", "suite": {"backend": "blocksworld-pp"}, "environment": "pybullet", "skills": "panda",
                      "planner": {"backend": "fast-downward", "timeout_s": 60}, "domain": "ground-truth",
                      "perception": "ground-truth", "method": "known-domain"})
    try:
        tasks = {t.id: t for t in system.suite.tasks()}
        out = {}
        for tid in ("basic-stack-3", "pyramid-3"):
            plan = system.planner.solve(system.suite.ground_truth_domain, tasks[tid].problem_pddl).plan
            out[tid] = (tasks[tid], plan, system.environment.grounding_examples(tasks[tid], plan))
        yield out
    finally:
        system.close()


def test_states_cover_the_reset_the_plan_and_every_disturbance(examples):
    for task, plan, ex in examples.values():
        origins = [e.origin for e in ex]
        blocks = [b["name"] for b in task.initial_state["blocks"]]
        assert origins[0] == "reset"
        assert sum(o.startswith("plan:") for o in origins) == len(plan)
        assert sum(o.startswith("disturbed:") for o in origins) == len(DISTURBANCES) * len(blocks)
        assert any("(holding" in a for e in ex for a in e.truth)  # a block held along the plan


def test_labels_agree_with_the_goal_checker(examples):
    for task, plan, ex in examples.values():
        for e in ex:
            state = dict(e.observation.state)
            for relation in task.goal["relations"]:
                atom = f"({' '.join(relation)})"
                assert (atom in e.truth) == C.relation_holds(state, relation), (task.id, e.origin, atom)
        # The reference plan builds the structure; the last plan state meets the goal.
        last = [e for e in ex if e.origin.startswith("plan:")][-1]
        assert C.goal_holds(dict(last.observation.state), task.goal)
        # And disturbing it breaks the goal at least once (a block off-centre or knocked over).
        assert any(not C.goal_holds(dict(e.observation.state), task.goal) for e in ex if e.origin.startswith("disturbed:"))


def cli(*args):
    return subprocess.run([sys.executable, "-c", "from climb_core.cli.main import main; main()", *args],
                          capture_output=True, text=True, cwd=REPO, timeout=600)


def test_the_offline_experiment_writes_table_ii_and_a_plot(tmp_path):
    out = tmp_path / "eval"
    proc = cli("eval", str(SPEC), "--methods", "grounding", "--out", str(out))
    assert proc.returncode == 0, proc.stderr[-2000:]
    proc = cli("report", str(out))
    assert proc.returncode == 0, proc.stderr[-2000:]
    rows = list(csv.DictReader((out / "grounding.csv").open()))
    assert list(rows[0])[:5] == ["predicate", "perception", "zero_shot", "with_fixing", "n_cases"]
    by = {r["predicate"]: r for r in rows}
    assert len(by) >= 5 and all(0.0 <= float(r[k]) <= 1.0 for r in rows for k in ("zero_shot", "with_fixing"))
    # The scripted replies: between fails to compile and is fixed; in-front-of is behind.
    assert float(by["between"]["zero_shot"]) == 0.0 and float(by["between"]["with_fixing"]) == 1.0
    assert float(by["between"]["zero_shot_syntactic"]) == 0.0 and float(by["between"]["with_fixing_syntactic"]) == 1.0
    assert float(by["in-front-of"]["with_fixing_recall"]) == 0.0 and float(by["on"]["with_fixing"]) == 1.0
    assert (out / "grounding.png").stat().st_size > 10_000
    report = (out / "report.md").read_text()
    assert "Scripted" in report and "Table II" in report
    results = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    assert len(results) == 3 and all(r["scripted"] and r["details"]["grounding"]["states"] >= 14 for r in results)


def test_camera_perception_is_scored_on_the_states_read_from_the_images(tmp_path):
    system = compose(str(SPEC), overrides={"perception": "apriltag", "environment.render": "true"})
    try:
        result = system.run(task_ids=["pyramid-3"], run_dir=str(tmp_path / "run"))
    finally:
        system.close()
    (r,) = result.results
    g = r.details["grounding"]
    assert g["perception"] == "apriltag" and r.scripted
    # Labels come from the simulator; perception noise may cost cases but the bulk is decided.
    on = g["predicates"]["on"]["with_fixing"]
    decided = on["tp"] + on["tn"] + on["fp"] + on["fn"]
    assert decided > 0 and (on["tp"] + on["tn"]) / (decided + on["undecided"]) > 0.8
