"""The store keeps each solved task's trace; a model that contradicts one is not saved,
and ``climb-cli model check`` says which trace a version breaks.

Model replies are scripted fixtures (the offline demo's, and one written here); the
planner, the ground-truth world and the store are real.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import click

from climb_core import compose
from climb_core.system.observers import ConsoleReporter
from climb_core.store.model_store import ModelStore
from climb_core.store.traces import check_trace
from climb_core.types import GroundAction, Trace

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "specs" / "fixtures"))
from build_demo_cassette import FIXED, PREDICATES, PROBLEMS  # noqa: E402  the demo's hand-written replies
from cassettes import fence  # noqa: E402  a reply's code block, as the builders write it



def run(tmp_path, replies, tasks, **climb):
    system = compose({
        "name": "traces",
        "suite": {"backend": "blocksworld", "count": 20},
        "environment": "logical",
        "planner": {"backend": "fast-downward", "timeout_s": 30},
        "llm": {"backend": "replay", "mode": "scripted", "replies": list(replies)},
        "method": "climb",
        "tasks": list(tasks),
        "climb": {"store": str(tmp_path / "store"), "continual": True, "max_rollouts": 1, **climb},
    })
    console = []
    try:
        return system.run(run_dir=str(tmp_path / "run"), reporter=ConsoleReporter(echo=lambda text="", **_: console.append(text)))
    finally:
        system.close()
        (tmp_path / "console.txt").write_text("\n".join(click.unstyle(line) for line in console))


def generation(domain, task):
    return fence("pddl", domain) + "\n" + fence("pddl", PROBLEMS[task]) + "\n" + fence("json", PREDICATES)


#: Unstacking from a block that stands on the table only: true of every unstack in p02's
#: plan, false of p01's first (b1 from b3, which stands on b2).
FORGETFUL = FIXED.replace(
    ":precondition (and (on ?ob ?underob) (clear ?ob) (handempty))",
    ":precondition (and (on ?ob ?underob) (ontable ?underob) (clear ?ob) (handempty))")


def cli(*args):
    return subprocess.run([sys.executable, "-c", "from climb_core.cli.main import main; main()", *args],
                          capture_output=True, text=True, cwd=REPO, timeout=120)


def test_solved_tasks_leave_traces_that_the_model_explains(tmp_path):
    result = run(tmp_path, [generation(FIXED, "p01")], ["p01"])
    assert result.results[0].success
    store = ModelStore(tmp_path / "store")
    (trace,) = store.traces()
    assert trace.task_id == "p01" and len(trace.actions) == len(result.results[0].steps)
    assert "(on b1 b3)" in trace.atoms[0] and len(trace.atoms) == len(trace.actions) + 1
    assert check_trace(store.load(), trace).ok
    proc = cli("model", "check", str(tmp_path / "store"))
    assert proc.returncode == 0 and "1 of 1 traces explained" in proc.stdout


def log_of(tmp_path):
    return [json.loads(line) for line in (tmp_path / "run" / "run.jsonl").read_text().splitlines()]


def test_a_version_that_forgets_an_earlier_task_is_not_saved(tmp_path):
    assert FORGETFUL != FIXED
    result = run(tmp_path, [generation(FIXED, "p01"), generation(FORGETFUL, "p02")], ["p01", "p02"],
                 repair_contradictions=False)
    # p02 is solved with the forgetful domain, but the store keeps the version that explains p01.
    assert [r.success for r in result.results] == [True, True]
    store = ModelStore(tmp_path / "store")
    assert [v.task for v in store.versions()] == ["p01"] and store.load().domain.strip() == FIXED.strip()
    assert [t.task_id for t in store.traces()] == ["p01"]
    log = [json.loads(line) for line in (tmp_path / "run" / "run.jsonl").read_text().splitlines()]
    refused = [e for e in log if e["event"] == "model_updated" and e["reason"].startswith("not saved")]
    assert len(refused) == 1 and "p01: contradicted at step 1" in refused[0]["reason"]
    assert "(unstack b1 b3)" in refused[0]["reason"]


def test_model_check_exits_non_zero_for_a_version_that_contradicts_a_trace(tmp_path):
    run(tmp_path, [generation(FIXED, "p01")], ["p01"])
    store = ModelStore(tmp_path / "store")
    good = store.load()
    import attrs

    store.save(attrs.evolve(good, domain=FORGETFUL), "by-hand", note="a version made to contradict p01")
    proc = cli("model", "check", str(tmp_path / "store"))
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "BROKEN" in proc.stdout and "p01: contradicted at step 1" in proc.stdout and "0 of 1" in proc.stdout
    # The version before still explains it.
    proc = cli("model", "check", str(tmp_path / "store"), "--version", str(good.version))
    assert proc.returncode == 0


def test_a_trace_file_that_does_not_read_is_skipped_and_round_trip(tmp_path):
    store = ModelStore(tmp_path / "s")
    trace = Trace("t/1", "(define (problem x))", (GroundAction("pickup", ("b1",)),), ({"b1": {"position": (0.1, 0.2)}}, {}), ())
    store.save_trace(trace)
    (tmp_path / "s" / "traces" / "junk.json").write_text("{not json")
    (back,) = store.traces()
    assert back.task_id == "t/1" and back.actions == trace.actions and back.states[0]["b1"]["position"] == [0.1, 0.2]


def repair(domain, task):
    return "Unstacking does not need the lower block on the table.\n" + fence("pddl", domain) + "\n" + fence("pddl", PROBLEMS[task])


def test_a_version_that_forgets_an_earlier_task_is_repaired_to_explain_it(tmp_path):
    result = run(tmp_path, [generation(FIXED, "p01"), generation(FORGETFUL, "p02"), repair(FIXED, "p02")], ["p01", "p02"])
    first, second = result.results
    assert first.success and second.success and second.rollouts == 1 and second.llm_calls == 2  # no new rollout
    log = log_of(tmp_path)
    (asked,) = [e["request"]["messages"][-1]["content"] for e in log
                if e["event"] == "llm_called" and e["module"] == "plan_repair"]
    assert "contradicts what earlier tasks showed" in asked and "p01: contradicted at step 1" in asked
    assert "(ontable ?underob)" in asked  # the forgetful domain is what is repaired
    store = ModelStore(tmp_path / "store")
    assert [v.task for v in store.versions()] == ["p01", "p02"] and store.load().domain.strip() == FIXED.strip()
    assert "repaired to explain the earlier tasks' traces" in store.versions()[-1].note
    assert sorted(t.task_id for t in store.traces()) == ["p01", "p02"]
    assert not [e for e in log if e["event"] == "model_updated" and e["reason"].startswith("not saved")]
    # The console shows what the repair changed, as after a discrepancy.
    console = (tmp_path / "console.txt").read_text()
    assert "model repaired to explain the earlier tasks' traces" in console and "(ontable ?underob)" in console


def test_a_contradiction_the_first_repair_leaves_goes_back_to_the_model_with_what_remains(tmp_path):
    result = run(tmp_path, [generation(FIXED, "p01"), generation(FORGETFUL, "p02"), repair(FORGETFUL, "p02"),
                            repair(FIXED, "p02")], ["p01", "p02"])
    assert result.results[1].success and result.results[1].llm_calls == 3
    asked = [e["request"]["messages"][-1]["content"] for e in log_of(tmp_path)
             if e["event"] == "llm_called" and e["module"] == "plan_repair"]
    assert len(asked) == 2 and all("p01: contradicted at step 1" in a for a in asked)
    assert [v.task for v in ModelStore(tmp_path / "store").versions()] == ["p01", "p02"]


def test_a_repair_that_still_contradicts_an_earlier_task_is_not_saved(tmp_path):
    result = run(tmp_path, [generation(FIXED, "p01"), generation(FORGETFUL, "p02"), repair(FORGETFUL, "p02"),
                            repair(FORGETFUL, "p02")], ["p01", "p02"])
    assert [r.success for r in result.results] == [True, True]  # the solved task stays solved
    assert result.results[1].llm_calls == 3  # two repairs, then it gives up
    store = ModelStore(tmp_path / "store")
    assert [v.task for v in store.versions()] == ["p01"] and [t.task_id for t in store.traces()] == ["p01"]
    (refused,) = [e for e in log_of(tmp_path) if e["event"] == "model_updated" and e["reason"].startswith("not saved")]
    assert "p01: contradicted at step 1" in refused["reason"]


def test_a_predicate_no_action_uses_is_on_the_shelf_and_not_compared(tmp_path):
    import attrs

    from climb_core.store.prior import acted_on, merge_into, relevant_slice
    from climb_core.types import Task

    assert run(tmp_path, [generation(FIXED, "p01")], ["p01"]).results[0].success
    store = ModelStore(tmp_path / "store")
    (trace,) = store.traces()
    # clear retired (mispredicted twice), and the task's model did not write it back:
    # the union declares it and no action uses it. The world changed clear in p01, and
    # the domain says nothing of how it changes, so replay does not hold it to that.
    whole = attrs.evolve(store.load(), mispredicted={"clear": 2})
    part = relevant_slice(whole, Task("x", "Stack the blocks."))
    union = merge_into(whole, part, part)
    assert "(clear ?" in union.domain and "clear" not in acted_on(union.domain)
    assert any(a.startswith("(clear") for a in trace.atoms[0])
    assert check_trace(union, trace).ok
