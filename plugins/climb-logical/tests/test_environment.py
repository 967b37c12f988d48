"""The logical environment: validator-style failures that leave the state unchanged."""

from __future__ import annotations

import pytest

from climb_core.contracts import check_contract
from climb_core.errors import ClimbError
from climb_core.types import GroundAction, Task, TaskObject
from climb_logical.environment import LogicalEnvironment
from climb_logical.heavy import HeavySuite

TASK = Task(
    "t1",
    "b1 is on b2.",
    suite="blocksworld",
    problem_pddl="""(define (problem two) (:domain blocksworld)
      (:objects b1 b2 - block)
      (:init (on b1 b2) (ontable b2) (clear b1) (handempty))
      (:goal (and (on b2 b1))))""",
)


@pytest.fixture
def env(default_suites):
    env = LogicalEnvironment(suite=default_suites["blocksworld"])
    env.reset(TASK)
    return env


def test_contract_and_first_observation(env):
    check_contract("environment", env, name="logical")
    obs = env.observe()
    assert obs.state == {}
    assert obs.atoms == {"(on b1 b2)", "(ontable b2)", "(clear b1)", "(handempty)"}
    assert env.objects() == [TaskObject("b1", "block"), TaskObject("b2", "block")]
    assert not env.goal_reached()


def test_inapplicable_action_names_step_action_and_conditions(env):
    before = env.observe().atoms
    assert env.execute(GroundAction("unstack", ("b1", "b2"))).ok
    outcome = env.execute(GroundAction("pickup", ("b2",)))
    assert not outcome.ok
    assert outcome.message.startswith("step 2: ")
    assert "(pickup b2)" in outcome.message
    assert "(handempty)" in outcome.message
    assert outcome.unsatisfied == ("(handempty)",)
    assert env.observe().atoms == (before - {"(on b1 b2)", "(clear b1)", "(handempty)"}) | {"(holding b1)", "(clear b2)"}


def test_failed_attempt_leaves_state_unchanged_and_counts_as_a_step(env):
    before = env.observe().atoms
    outcome = env.execute(GroundAction("stack", ("b2", "b1")))
    assert not outcome.ok and outcome.message.startswith("step 1: ")
    assert set(outcome.unsatisfied) == {"(holding b2)"}
    assert env.observe().atoms == before
    assert env.steps == 1


def test_unknown_action_wrong_arity_and_unknown_object_are_failures(env):
    before = env.observe().atoms
    for step, (action, says) in enumerate(
        [
            (GroundAction("fly", ("b1",)), "names no action"),
            (GroundAction("pickup", ("b1", "b2")), "arguments"),
            (GroundAction("pickup", ("b9",)), "b9"),
        ],
        start=1,
    ):
        outcome = env.execute(action)
        assert not outcome.ok and outcome.message.startswith(f"step {step}: ") and says in outcome.message
    assert env.observe().atoms == before


def test_plan_reaches_goal_and_reset_restarts(env):
    for text in ("unstack b1 b2", "putdown b1", "pickup b2", "stack b2 b1"):
        assert env.execute(GroundAction.parse(text)).ok
    assert env.goal_reached() and env.steps == 4
    env.reset(TASK)
    assert env.steps == 0 and not env.goal_reached()


def test_python_style_names_reach_hyphenated_actions():
    suite = type("S", (), {"name": "x", "ground_truth_domain": HeavySuite.ground_truth_domain.replace("pack_first", "pack-first")})()
    task = HeavySuite(count=1).tasks()[0]
    env = LogicalEnvironment(suite=suite)
    env.reset(task)
    assert env.execute(GroundAction.parse("pack_first(item1, box1)")).ok


def test_suite_given_by_name_and_domain_override(default_suites):
    env = LogicalEnvironment(suite="blocksworld")
    assert env.suite.name == "blocksworld"
    env = LogicalEnvironment(domain=default_suites["blocksworld"].ground_truth_domain)
    env.reset(TASK)
    assert "(clear b1)" in env.observe().atoms


def test_misuse_is_a_clear_error():
    with pytest.raises(ClimbError, match="reset"):
        LogicalEnvironment().observe()
    with pytest.raises(ClimbError, match="no ground-truth domain"):
        LogicalEnvironment().reset(TASK)
    with pytest.raises(ClimbError, match="no ground-truth problem"):
        LogicalEnvironment(domain="(define (domain d))").reset(Task("t", "text"))
