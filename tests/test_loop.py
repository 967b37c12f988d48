"""The CLIMB loop, branch by branch, with scripted model replies and real planners,
validators, logical worlds, the sandbox and the store.

Every reply here is a fixture written for the test; the tests assert on what the
modules sent (the prompts carry the failure and the state) and on what was stored.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import attrs
import pytest

from climb_core.store.model_store import ModelStore
from climb_core.store.prior import acted_on, retired
from climb_core.system.compose import compose

sys.path.insert(0, str(Path(__file__).parent))
from tabletop import GROUNDING, TabletopPlugin  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "specs" / "fixtures"))
from build_demo_cassette import FLOWS  # noqa: E402  the demo's hand-written replies
from cassettes import fence  # noqa: E402  a reply's code block, as the builders write it

DEMO = [{"text": text} for text in FLOWS["climb-continual"]]
FLAWED_REPLY, UPDATE_REPLY, REPAIR_REPLY, REUSE_P02, REUSE_P03 = (d["text"] for d in DEMO)



def pddl_blocks(text: str) -> list[str]:
    from climb_core.llm.replies import code_blocks

    return [body for lang, body in code_blocks(text) if lang == "pddl"]


FLAWED_DOMAIN, P01 = pddl_blocks(FLAWED_REPLY)
FIXED_DOMAIN, P01_NOW = pddl_blocks(REPAIR_REPLY)


def spec(tmp_path, replies, tasks=("p01",), **climb):
    return {
        "name": "loop-test",
        "suite": {"backend": "blocksworld", "count": 20},  # the demo fixture is written for the default suite
        "environment": "logical",
        "planner": {"backend": "fast-downward", "timeout_s": 30},
        "llm": {"backend": "replay", "mode": "scripted", "replies": list(replies)},
        "method": "climb",
        "tasks": list(tasks),
        "run_dir": str(tmp_path / "runs"),
        "climb": {"store": str(tmp_path / "store"), **climb},
    }


def run(tmp_path, replies, tasks=("p01",), **climb):
    system = compose(spec(tmp_path, replies, tasks, **climb))
    try:
        result = system.run(run_dir=str(tmp_path / "run"))
    finally:
        system.close()
    return result, [json.loads(line) for line in (tmp_path / "run" / "run.jsonl").read_text().splitlines()]


def prompts(log, module):
    return [e["request"]["messages"][-1]["content"] for e in log if e["event"] == "llm_called" and e["module"] == module]


# --------------------------------------------------------------------------- the main story


def test_failure_at_a_step_is_repaired_and_the_model_carries_to_the_next_task(tmp_path):
    result, log = run(tmp_path, [d["text"] for d in DEMO[:4]], tasks=("p01", "p02"))
    first, second = result.results
    assert first.success and first.rollouts == 2 and first.llm_calls == 3
    assert second.success and second.rollouts == 1 and second.llm_calls == 1
    assert first.scripted and second.scripted
    # The failure went to the predicate update and the repair, with the state.
    update = prompts(log, "predicate_update")[0]
    assert "(pickup b2)" in update and "(clear b2) did not hold" in update
    assert "(on b3 b2)" in update  # the model's predicted state before the failing step
    assert "## The state before the failing step\n" in update and "## The state after the failing step\n" in update
    repair = prompts(log, "plan_repair")[0]
    assert "step 3 of the plan" in repair and "(unstack b1 b3)" in repair and "(putdown b1)" in repair
    # The second task's generation got the stored model as its prior.
    generation = prompts(log, "domain_problem_generation")
    assert "learned on earlier tasks" not in generation[0]
    assert "learned on earlier tasks" in generation[1] and "(clear ?ob) (handempty)" in generation[1]
    # The store holds the repaired model, tagged with each task.
    store = ModelStore(tmp_path / "store")
    assert [v.task for v in store.versions()] == ["p01", "p02"]
    assert "(ontable ?ob) (clear ?ob) (handempty)" in store.load().domain
    assert [p.name for p in store.load().predicates] == ["on", "ontable", "clear", "holding", "handempty"]
    events = [e["event"] for e in log]
    assert events.count("discrepancy_found") == 1
    assert {"run_started", "task_started", "llm_called", "plan_found", "action_executed", "discrepancy_found",
            "model_updated", "task_finished", "run_finished"} <= set(events)


def test_no_saving_baseline_starts_each_task_afresh(tmp_path):
    p02_fresh = FLAWED_REPLY.replace(P01.strip(), pddl_blocks(REUSE_P02)[0].strip()).replace(FLAWED_DOMAIN.strip(), FIXED_DOMAIN.strip())
    result, log = run(tmp_path, [d["text"] for d in DEMO[:3]] + [p02_fresh], tasks=("p01", "p02"), continual=False)
    assert [r.success for r in result.results] == [True, True]
    assert all("learned on earlier tasks" not in p for p in prompts(log, "domain_problem_generation"))
    assert not (tmp_path / "store").exists()


# --------------------------------------------------------------------------- planner outcomes


def test_unsolvable_problem_goes_to_plan_repair(tmp_path):
    no_on = FIXED_DOMAIN.replace("(:effect (and (on ?ob ?underob) ", "(:effect (and ")
    no_on = no_on.replace(":effect (and (on ?ob ?underob) (clear ?ob)", ":effect (and (clear ?ob)")
    assert no_on != FIXED_DOMAIN
    first = "A model.\n" + fence("pddl", no_on) + "\n" + fence("pddl", P01)
    fixed = "Stack now puts the block on the other.\n" + fence("pddl", FIXED_DOMAIN) + "\n" + fence("pddl", P01)
    result, log = run(tmp_path, [first, fixed])
    assert result.results[0].success and result.results[0].rollouts == 2
    repair = prompts(log, "plan_repair")[0]
    assert "found no plan (unsolvable)" in repair
    assert "- (on b2 b3): no action adds it" in repair  # why, ignoring delete effects
    assert prompts(log, "predicate_update") == []  # nothing ran, so nothing to learn from a state


def test_plan_repair_is_told_why_the_problem_is_unsolvable(tmp_path):
    # The loss seen with capable models: after an out-of-reach failure the model makes
    # stacking need a precondition the initial state lacks and no action adds.
    reach = FIXED_DOMAIN.replace("(handempty))", "(handempty)\n    (reachable ?x - block))", 1).replace(
        ":precondition (and (holding ?ob) (clear ?underob))",
        ":precondition (and (holding ?ob) (clear ?underob) (reachable ?underob))")
    assert reach.count("reachable") == 2
    first = "A model.\n" + fence("pddl", reach) + "\n" + fence("pddl", P01)
    fixed = "Stacking no longer needs reachable.\n" + fence("pddl", FIXED_DOMAIN) + "\n" + fence("pddl", P01)
    result, log = run(tmp_path, [first, fixed])
    assert result.results[0].success and result.results[0].rollouts == 2, result.results[0].reason
    (repair,) = prompts(log, "plan_repair")
    said = ("the planner found no plan (unsolvable): the planner proved that no plan reaches the goal from the "
            "initial state\n"
            "Why, ignoring delete effects: 1 of 1 goal atom can never hold, even if no action deleted anything:\n"
            "- (on b2 b3): added only by (stack b2 b3), which needs (reachable b3)\n"
            "These never hold, since the initial state lacks them and no action adds them: (reachable b3)")
    assert said in repair


def test_a_plan_that_runs_but_misses_the_goal_is_updated_with_the_states_after_the_plan(tmp_path):
    # The model's problem asks for the wrong goal: every action executes, the task's goal does not hold.
    wrong = P01.replace("(:goal (on b2 b3))", "(:goal (ontable b1))")
    assert wrong != P01
    first = "A model.\n" + fence("pddl", FIXED_DOMAIN) + "\n" + fence("pddl", wrong)
    update = "The domain is right; the goal was wrong.\n```json\n[]\n```"
    fixed = "The task's goal.\n" + fence("pddl", FIXED_DOMAIN) + "\n" + fence("pddl", P01_NOW)
    result, log = run(tmp_path, [first, update, fixed])
    assert result.results[0].success and result.results[0].rollouts == 2, result.results[0].reason
    (prompt,) = prompts(log, "predicate_update")
    assert "the task's goal does not hold" in prompt
    assert "## The state the model predicts after the plan\n" in prompt and "## The state after the plan\n" in prompt
    assert "failing step" not in prompt and "failing action" not in prompt


def test_planner_timeout_ends_the_task_with_the_reason(tmp_path):
    good = "Model.\n" + fence("pddl", FIXED_DOMAIN) + "\n" + fence("pddl", P01)
    s = spec(tmp_path, [good], max_rollouts=1)
    s["planner"]["timeout_s"] = 0.001
    system = compose(s)
    result = system.run(run_dir=str(tmp_path / "run"))
    assert not result.results[0].success
    assert "timeout" in result.results[0].reason and "1 rollout" in result.results[0].reason
    assert not ModelStore(tmp_path / "store").exists()


# --------------------------------------------------------------------------- bad model output


def test_pddl_errors_are_fed_back_and_fixed(tmp_path):
    broken = "Model.\n" + fence("pddl", FIXED_DOMAIN.replace("(handempty))", "(handempty)", 1)) + "\n" + fence("pddl", P01)
    undeclared = "Model.\n" + fence("pddl", FIXED_DOMAIN.replace("(holding ?ob) (clear ?underob)", "(grasped ?ob) (clear ?underob)")) + "\n" + fence("pddl", P01)
    not_a_skill = "Model.\n" + fence("pddl", FIXED_DOMAIN.replace(":action putdown", ":action place")) + "\n" + fence("pddl", P01)
    good = "Model.\n" + fence("pddl", FIXED_DOMAIN) + "\n" + fence("pddl", P01)
    result, log = run(tmp_path, [broken, undeclared, not_a_skill, good], max_fix_attempts=3)
    assert result.results[0].success and result.results[0].llm_calls == 4
    asks = [e["request"]["messages"] for e in log if e["event"] == "llm_called"]
    feedback = [m[-1]["content"] for m in asks[1:]]
    assert "never closed" in feedback[0] and "domain line" in feedback[0]
    assert "'grasped', which :predicates does not declare" in feedback[1]
    assert "'place' is not a skill of the robot" in feedback[2]
    # the conversation keeps the model's earlier reply, so it can fix it
    assert asks[1][1]["role"] == "assistant"


def test_goal_over_an_unknown_object_is_fed_back(tmp_path):
    wrong = "Model.\n" + fence("pddl", FIXED_DOMAIN) + "\n" + fence("pddl", P01.replace("(:goal (on b2 b3))", "(:goal (on b2 b9))"))
    good = "Model.\n" + fence("pddl", FIXED_DOMAIN) + "\n" + fence("pddl", P01)
    result, log = run(tmp_path, [wrong, good])
    assert result.results[0].success
    assert "names object 'b9', which :objects does not declare" in prompts(log, "domain_problem_generation")[1]


def test_unparseable_replies_end_the_task_cleanly_and_keep_the_store(tmp_path):
    # A first task stores a model; the second gets nothing but prose.
    result, _ = run(tmp_path, [d["text"] for d in DEMO[:3]] + ["I would rather not."] * 4, tasks=("p01", "p02"),
                    max_fix_attempts=3)
    ok, bad = result.results
    assert ok.success and not bad.success
    assert "no usable reply after 4 attempts" in bad.reason and "no PDDL problem" in bad.reason
    assert ModelStore(tmp_path / "store").load().task == "p01"  # the store still loads its last good version


def test_budget_reached_ends_the_task_saying_which(tmp_path):
    result, _ = run(tmp_path, [d["text"] for d in DEMO[:3]], max_llm_calls=2)
    assert not result.results[0].success
    assert "budget reached" in result.results[0].reason and "2 model calls" in result.results[0].reason
    assert not ModelStore(tmp_path / "store").exists()


def test_the_replay_miss_of_a_missing_reply_ends_the_task_cleanly(tmp_path):
    result, _ = run(tmp_path, [DEMO[0]["text"]])  # the script ends before the predicate update
    assert not result.results[0].success
    assert "language model failed" in result.results[0].reason


# --------------------------------------------------------------------------- continuous state and grounding


TABLE_DOMAIN = FLAWED_DOMAIN.replace("(define (domain blocks)", "(define (domain tabletop)")
FREE_DOMAIN = (
    FIXED_DOMAIN.replace("(define (domain blocks)", "(define (domain tabletop)")
    .replace("(handempty))                 ; the hand holds nothing", "(handempty)\n    (free ?x - block))")
    .replace("(and (ontable ?ob) (clear ?ob) (handempty))", "(and (ontable ?ob) (free ?ob) (handempty))")
    .replace("(not (holding ?ob)) (not (clear ?underob))))", "(not (holding ?ob)) (not (clear ?underob)) (not (free ?underob))))")
    .replace("(clear ?underob) (not (on ?ob ?underob))", "(clear ?underob) (free ?underob) (not (on ?ob ?underob))")
)
T01 = """(define (problem t01) (:domain tabletop) (:objects b1 b2 b3 - block)
  (:init (on b1 b3) (on b3 b2) (ontable b2) (clear b1) (handempty))
  (:goal (on b2 b3)))"""


def grounding_reply(names, broken=None, bad_source=None):
    sources = [bad_source if n == broken else GROUNDING[n] for n in names]
    return "Here are the functions.\n" + fence("python", "\n\n".join(sources))


def table_spec(tmp_path, replies, tasks=("t01",), **climb):
    return {
        "name": "tabletop",
        "suite": "tabletop",
        "environment": "tabletop",
        "planner": {"backend": "fast-downward", "timeout_s": 30},
        "llm": {"backend": "replay", "mode": "scripted", "replies": list(replies)},
        "method": "climb",
        "tasks": list(tasks),
        "climb": {"store": str(tmp_path / "store"), "sandbox_timeout_s": 0.5, **climb},
    }


def run_table(tmp_path, host, replies, tasks=("t01",), **climb):
    """Run the tabletop ``tasks`` with scripted ``replies``; the result and the run log."""
    system = compose(table_spec(tmp_path, replies, tasks, **climb), host=host)
    try:
        result = system.run(run_dir=str(tmp_path / "run"))
    finally:
        system.close()
    return result, [json.loads(line) for line in (tmp_path / "run" / "run.jsonl").read_text().splitlines()]


@pytest.fixture
def tabletop(fresh_host):
    return fresh_host(TabletopPlugin())


BASE = ["on", "ontable", "clear", "holding", "handempty"]


def test_continuous_world_discrepancy_invents_and_grounds_a_predicate(tmp_path, tabletop):
    replies = [
        "Model.\n" + fence("pddl", TABLE_DOMAIN) + "\n" + fence("pddl", T01),
        grounding_reply(BASE, broken="on", bad_source="def on(state, x, y):\n    return state[x]['pose'][2] > state[y]['pose'][2]\n"),
        grounding_reply(BASE),
        "Lifting b2 dropped b3, which stood on it: b2 had something on it. A new predicate says so.\n"
        + fence("json", json.dumps([{"name": "free", "parameters": [{"name": "x", "type": "block"}],
                                     "description": "no block stands on x", "change": "add"}])),
        grounding_reply(["free"]),
        "Pick up only free blocks.\n" + fence("pddl", FREE_DOMAIN) + "\n" + fence("pddl", T01),
    ]
    result, log = run_table(tmp_path, tabletop, replies)
    task = result.results[0]
    assert task.success, task.reason
    assert task.rollouts == 2 and task.llm_calls == 6
    # The broken grounding function's error went back to the model, with its line.
    grounding = [e for e in log if e["event"] == "llm_called" and e["module"] == "predicate_grounding"]
    assert "KeyError" in grounding[1]["request"]["messages"][-1]["content"]
    assert "'pose'" in grounding[1]["request"]["messages"][-1]["content"]
    # The discrepancy is the world's, found by grounding functions on the perceived state.
    disc = next(e for e in log if e["event"] == "discrepancy_found")["discrepancy"]
    assert disc["action"] == {"name": "pickup", "args": ["b2"]}
    assert "(on b3 b2)" in disc["missing"] and "(ontable b3)" in disc["unexpected"]
    update = prompts(log, "predicate_update")[0]
    assert '"position"' in update  # the perceived state went to the model
    # The repaired problem started from the world as it was then: b2 held, b1 and b3 on the table.
    second_plan = [e for e in log if e["event"] == "plan_found"][1]["result"]["plan"]["actions"]
    assert second_plan == [{"name": "stack", "args": ["b2", "b3"]}]
    stored = ModelStore(tmp_path / "store").load()
    assert stored.predicate("free").grounding.startswith("def free(state, x)")
    assert stored.predicate("free").description == "no block stands on x"
    assert all(p.grounding for p in stored.predicates)
    # The solving rollout's trace is kept with its perceived states, and it is what the
    # grounding functions check later versions against: one whose stack also predicts the
    # block back on the table is contradicted by the stored state.
    from climb_core.sandbox import GroundingSandbox
    from climb_core.store.traces import check_trace

    (trace,) = ModelStore(tmp_path / "store").traces()
    assert [str(a) for a in trace.actions] == ["(stack b2 b3)"] and trace.states[0]["gripper"]["holding"] == "b2"
    wrong = attrs.evolve(stored, domain=stored.domain.replace("(on ?ob ?underob) (clear ?ob) (handempty)",
                                                              "(on ?ob ?underob) (ontable ?ob) (clear ?ob) (handempty)", 1))
    assert wrong.domain != stored.domain
    sandbox = GroundingSandbox()
    try:
        assert check_trace(stored, trace, sandbox).ok
        verdict = check_trace(wrong, trace, sandbox)
    finally:
        sandbox.close()
    assert not verdict.ok and verdict.step == 1 and "(ontable b2)" in verdict.message
    # A version that no longer declares a predicate the stored problem names does not
    # explain the trace: a contradiction, not an error that would end the solved task.
    assert "(ontable b3)" in trace.problem
    renamed = attrs.evolve(stored, domain=stored.domain.replace("ontable", "on-table"),
                           predicates=tuple(attrs.evolve(q, name="on-table") if q.name == "ontable" else q
                                            for q in stored.predicates))
    sandbox = GroundingSandbox()
    try:
        verdict = check_trace(renamed, trace, sandbox)
    finally:
        sandbox.close()
    assert not verdict.ok and verdict.step == 0 and "does not fit this domain" in verdict.message


def test_grounding_function_that_loops_is_contained_and_regenerated(tmp_path, tabletop):
    looping = "def holding(state, x):\n    while True:\n        pass\n"
    replies = [
        "Model.\n" + fence("pddl", FREE_DOMAIN) + "\n" + fence("pddl", T01),
        grounding_reply(BASE + ["free"], broken="holding", bad_source=looping),
        grounding_reply(BASE + ["free"]),
    ]
    result, log = run_table(tmp_path, tabletop, replies)
    assert result.results[0].success and result.results[0].rollouts == 1
    # The re-ask is the third call: it carries the timeout of the looping function.
    feedback = [e for e in log if e["event"] == "llm_called"][2]["request"]["messages"][-1]["content"]
    assert "holding: timeout" in feedback


def test_grounding_that_never_works_fails_the_task_cleanly(tmp_path, tabletop):
    bad = grounding_reply(BASE + ["free"], broken="on", bad_source="def on(state, x, y):\n    import os\n    return True\n")
    replies = ["Model.\n" + fence("pddl", FREE_DOMAIN) + "\n" + fence("pddl", T01)] + [bad] * 2
    result, log = run_table(tmp_path, tabletop, replies, max_fix_attempts=1)
    assert not result.results[0].success
    assert "predicate_grounding: no usable reply after 2 attempts" in result.results[0].reason
    assert "import os" in result.results[0].reason or "forbidden" in result.results[0].reason


# --------------------------------------------------------------------------- the LLM-Plan baseline


def test_llm_plan_baseline_executes_the_models_plan(tmp_path):
    s = spec(tmp_path, ["```plan\n(unstack b1 b3)\n(putdown b1)\n(unstack b3 b2)\n(putdown b3)\n(pickup b2)\n(stack b2 b3)\n```"])
    s["method"] = "llm-plan"
    result = compose(s).run(run_dir=str(tmp_path / "run"))
    assert result.results[0].success and len(result.results[0].steps) == 6


def test_the_skills_parameter_types_reach_the_models_prompts(tmp_path):
    # The model types the PDDL action's parameters from the skill's signature.
    _, log = run(tmp_path, DEMO[:3])
    for module in ("domain_problem_generation", "plan_repair"):
        (prompt,) = prompts(log, module)
        # Every skill of the logical BlocksWorld takes blocks: the type is said once.
        assert "(every parameter has type block)\npickup(ob): " in prompt and "\nstack(ob, underob): " in prompt, module


def test_llm_plan_baseline_scores_a_wrong_plan_as_failed(tmp_path):
    s = spec(tmp_path, ["1. pickup(b2)\n2. stack(b2, b3)"])
    s["method"] = "llm-plan"
    result = compose(s).run(run_dir=str(tmp_path / "run"))
    assert not result.results[0].success
    assert "step 1 failed" in result.results[0].reason and "(clear b2) did not hold" in result.results[0].reason


# --------------------------------------------------------------------------- over HTTP


def test_the_same_loop_runs_over_http_through_litellm(tmp_path):
    from climb_litellm.testing import OpenAICompatibleServer

    with OpenAICompatibleServer([d["text"] for d in DEMO[:3]]) as server:
        s = spec(tmp_path, [])
        s["llm"] = {"backend": "litellm", "model": "openai/test-model", "api_base": server.url, "retries": 0, "timeout_s": 20}
        system = compose(s)
        result = system.run(run_dir=str(tmp_path / "run"))
        assert len(server.requests) == 3
    task = result.results[0]
    assert task.success and task.rollouts == 2 and task.llm_calls == 3 and not task.scripted
    assert task.usage.total_tokens > 0
    assert "(clear b2) did not hold" in server.requests[1].body["messages"][-1]["content"]


# --------------------------------------------------------------------------- surprises that do not matter


#: A model whose stack forgets that the stacked block is clear afterwards: the world
#: shows (clear b2) after the last step, which the model did not predict.
SURPRISED_DOMAIN = FIXED_DOMAIN.replace("(define (domain blocks)", "(define (domain tabletop)").replace(
    ":effect (and (on ?ob ?underob) (clear ?ob) (handempty)", ":effect (and (on ?ob ?underob) (handempty)")
LEARNED_DOMAIN = FIXED_DOMAIN.replace("(define (domain blocks)", "(define (domain tabletop)")


#: The model, its grounding, then (after the task) the predicate update and the repair.
SURPRISE_REPLIES = [
    "Model.\n" + fence("pddl", SURPRISED_DOMAIN) + "\n" + fence("pddl", T01),
    grounding_reply(BASE),
    "clear already says it; no predicate is new.\n```json\n[]\n```",
    "stack leaves the stacked block clear.\n" + fence("pddl", LEARNED_DOMAIN) + "\n" + fence("pddl", T01),
]


def test_a_surprise_that_does_not_matter_is_learned_after_the_task_without_a_rollout(tmp_path, tabletop):
    assert SURPRISED_DOMAIN != LEARNED_DOMAIN
    result, log = run_table(tmp_path, tabletop, SURPRISE_REPLIES)
    task = result.results[0]
    assert task.success and task.rollouts == 1 and task.llm_calls == 4, task.reason
    assert not [e for e in log if e["event"] == "discrepancy_found"]  # execution went on
    update = prompts(log, "predicate_update")[0]
    assert "the task was solved" in update and "(clear b2)" in update
    # No step failed: the states are headed by what they are.
    assert "## The state the model predicted after the task\n" in update and "## The state after the task\n" in update
    assert "failing step" not in update
    # What the model predicted is its own prediction of the plan, which lacked the
    # surprise, not the one restarted from the world at the surprise.
    (predicted,) = [line for line in update.splitlines() if line.startswith("The model predicted: ")]
    assert "(on b2 b3)" in predicted and "(clear b2)" not in predicted
    stored = ModelStore(tmp_path / "store").load()
    assert stored.domain.strip() == LEARNED_DOMAIN.strip()  # the repaired model, checked against the trace, is kept


def test_with_learning_from_surprises_off_a_surprise_stops_the_rollout(tmp_path, tabletop):
    result, _ = run_table(tmp_path, tabletop, SURPRISE_REPLIES, learn_from_surprises=False)
    task = result.results[0]
    assert task.success and task.rollouts == 2, task.reason  # the old way: a rollout spent on an empty plan


# --------------------------------------------------------------------------- verified grounding


def seed_store(tmp_path, confirmations, domain=TABLE_DOMAIN, mispredicted=None):
    """A store whose model is the tabletop ``domain`` with grounding functions, each
    confirmed ``confirmations`` times (a fixture, as if earlier tasks had run)."""
    from climb_core.loop.language_modules import domain_predicates
    from climb_core.types import WorldModel

    preds = tuple(attrs.evolve(p, grounding=GROUNDING[p.name], description=f"{p.name}, as grounded before")
                  for p in domain_predicates(domain))
    ModelStore(tmp_path / "store").save(WorldModel(domain, preds, confirmations={p.name: confirmations for p in preds},
                                                   mispredicted=mispredicted or {}), "earlier", note="a fixture")


#: The update invents (free ?x) and also asks to change on, whose function agreed before.
CHANGE_ON = ("Lifting b2 dropped b3: b2 had something on it. A new predicate says so.\n"
             + fence("json", json.dumps([
                 {"name": "free", "parameters": [{"name": "x", "type": "block"}], "description": "no block stands on x", "change": "add"},
                 {"name": "on", "parameters": [{"name": "x", "type": "block"}, {"name": "y", "type": "block"}],
                  "description": "x stands on y, touching it", "change": "modify"}])))


def test_a_verified_grounding_function_is_kept_and_only_new_predicates_are_grounded(tmp_path, tabletop):
    seed_store(tmp_path, 5)
    replies = ["The stored model.\n" + fence("pddl", TABLE_DOMAIN) + "\n" + fence("pddl", T01), CHANGE_ON,
               grounding_reply(["free"]), "Pick up only free blocks.\n" + fence("pddl", FREE_DOMAIN) + "\n" + fence("pddl", T01)]
    result, log = run_table(tmp_path, tabletop, replies)
    task = result.results[0]
    assert task.success and task.rollouts == 2 and task.llm_calls == 4, task.reason
    (grounding,) = prompts(log, "predicate_grounding")
    wanted = grounding.split("def ")[-1]  # after the existing functions: the predicates asked for
    assert "- (free ?x - block)" in grounding and "- (on ?x" not in wanted
    store = ModelStore(tmp_path / "store")
    saved = store.load()
    assert saved.predicate("on").grounding == GROUNDING["on"]  # kept as it was, with its description
    assert saved.predicate("on").description == "on, as grounded before"
    # The counts went on from the store's; the new function starts its own.
    assert saved.confirmations["on"] > 5 and saved.confirmations["handempty"] > 5
    assert 0 < saved.confirmations["free"] <= 2
    assert store.load(1).confirmations["on"] == 5
    # The fallen tower: the domain mispredicted on and ontable although their functions
    # were verified. Once is counted, and is not enough to retire them.
    assert saved.mispredicted.get("on") == 1 and not store.load(1).mispredicted
    assert not retired(saved)


def test_a_retired_predicate_is_left_out_and_written_back_keeps_its_function(tmp_path, tabletop):
    # free was mispredicted in two earlier tasks: the slice strikes it from pickup, unstack and stack.
    seed_store(tmp_path, 5, FREE_DOMAIN, mispredicted={"free": 2})
    replies = ["Lifting a loaded block drops what is on it: pickup needs free back.\n"
               + fence("pddl", FREE_DOMAIN) + "\n" + fence("pddl", T01)]
    result, log = run_table(tmp_path, tabletop, replies)
    task = result.results[0]
    assert task.success and task.rollouts == 1 and task.llm_calls == 1, task.reason  # no grounding asked for
    (generation,) = prompts(log, "domain_problem_generation")
    shown = generation.split("## A world model learned on earlier tasks")[1].split("```pddl")[1].split("```")[0]
    assert "free" not in shown and "(ontable ?ob) (handempty)" in shown
    assert "predicates free (retired: the domain mispredicted them" in generation
    saved = ModelStore(tmp_path / "store").load()
    assert saved.predicate("free").grounding == GROUNDING["free"]
    assert "free" not in saved.mispredicted  # written back, and it held


def test_a_retired_predicate_the_task_does_not_write_back_stays_on_the_shelf(tmp_path, tabletop):
    seed_store(tmp_path, 5, FREE_DOMAIN, mispredicted={"free": 2})
    # The problem alone: the slice (pickup without free) is used as it is; in t02 every
    # block stands alone, so pickup never meets a loaded block.
    result, log = run_table(tmp_path, tabletop, ["The shown model will do.\n" + fence("pddl", T02)], tasks=("t02",))
    assert result.results[0].success, result.results[0].reason
    saved = ModelStore(tmp_path / "store").load()
    assert saved.predicate("free").grounding == GROUNDING["free"] and saved.mispredicted["free"] == 2
    assert "(free ?x - block)" in saved.domain and "free" not in acted_on(saved.domain)


def test_a_grounding_function_confirmed_too_rarely_is_written_again(tmp_path, tabletop):
    # Never confirmed before; the two steps before the discrepancy confirm it twice, too few.
    seed_store(tmp_path, 0)
    replies = ["The stored model.\n" + fence("pddl", TABLE_DOMAIN) + "\n" + fence("pddl", T01), CHANGE_ON,
               grounding_reply(["free", "on"]), "Pick up only free blocks.\n" + fence("pddl", FREE_DOMAIN) + "\n" + fence("pddl", T01)]
    result, log = run_table(tmp_path, tabletop, replies)
    assert result.results[0].success, result.results[0].reason
    (grounding,) = prompts(log, "predicate_grounding")
    assert "- (free ?x - block)" in grounding and "- (on ?x - block ?y - block): x stands on y, touching it" in grounding
    assert ModelStore(tmp_path / "store").load().predicate("on").description == "x stands on y, touching it"


T02 = T01.replace("t01", "t02").replace("(on b1 b3) (on b3 b2) (ontable b2) (clear b1)", "(ontable b1)").replace(
    "(on b2 b3)", "(on b1 b2)")
TABLE_FIXED = FIXED_DOMAIN.replace("(define (domain blocks)", "(define (domain tabletop)")


def test_a_stored_grounding_function_that_fails_on_the_state_is_written_again(tmp_path, tabletop):
    from climb_core.loop.language_modules import domain_predicates
    from climb_core.types import WorldModel

    broken = "def on(state, x, y):\n    return above(state, x, y)\n"  # calls a function the model does not have
    preds = tuple(attrs.evolve(p, grounding=broken if p.name == "on" else GROUNDING[p.name]) for p in domain_predicates(TABLE_FIXED))
    ModelStore(tmp_path / "store").save(WorldModel(TABLE_FIXED, preds, confirmations={p.name: 5 for p in preds}), "earlier")
    replies = ["The stored model will do.\n" + fence("pddl", T02), grounding_reply(["on"])]
    result, log = run_table(tmp_path, tabletop, replies, tasks=("t02",))
    task = result.results[0]
    assert task.success and task.llm_calls == 2, task.reason
    (note,) = [e["reason"] for e in log if e["event"] == "model_updated" and e["reason"].startswith("grounding functions fail")]
    assert "on: runtime error" in note and "above" in note
    (grounding,) = prompts(log, "predicate_grounding")
    assert "- (on ?x - block ?y - block)" in grounding
    assert ModelStore(tmp_path / "store").load().predicate("on").grounding == GROUNDING["on"]


def test_a_predicate_carried_for_a_function_to_call_is_not_compared_in_execution(tmp_path, tabletop):
    # above is declared so that on's function can call it; no action reads or changes it.
    # Stacking b1 on b2 puts b1 above b2, which the domain does not predict, and that is
    # no surprise to stop or learn from: above is on the shelf.
    domain = TABLE_FIXED.replace("(handempty)", "(handempty) (above ?x - block ?y - block)", 1)
    assert domain != TABLE_FIXED
    above = "def above(state, x, y):\n    return state[x]['position'][2] > state[y]['position'][2] + 0.04\n"
    on = GROUNDING["on"].replace("    return abs(", "    return above(state, x, y) and abs(")
    functions = [on if n == "on" else GROUNDING[n] for n in BASE]
    replies = ["Model.\n" + fence("pddl", domain) + "\n" + fence("pddl", T02),
               "Here are the functions.\n" + fence("python", "\n\n".join([*functions, above]))]
    result, log = run_table(tmp_path, tabletop, replies, tasks=("t02",))
    task = result.results[0]
    assert task.success and task.rollouts == 1 and task.llm_calls == 2, task.reason

    def surprised(log):  # learning from a surprise after the task asks for a reply the script lacks
        return any(e["event"] == "model_updated" and e["reason"].startswith("kept: learning from the surprise failed")
                   for e in log)

    assert not [e for e in log if e["event"] == "discrepancy_found"] and not surprised(log)
    # Declared by the model for its own sake, the same predicate is compared: a surprise.
    result, log = run_table(tmp_path / "own", tabletop, [replies[0], "Here they are.\n" + fence("python", "\n\n".join(
        [*(GROUNDING[n] for n in BASE), above]))], tasks=("t02",))
    assert result.results[0].success and surprised(log)


def test_a_store_without_confirmation_counts_loads(tmp_path):
    seed_store(tmp_path, 4)
    meta = tmp_path / "store" / "versions" / "0001" / "meta.json"
    data = json.loads(meta.read_text())
    del data["confirmations"]
    meta.write_text(json.dumps(data))
    model = ModelStore(tmp_path / "store").load()
    assert model.confirmations == {} and model.predicate("on").grounding == GROUNDING["on"]
