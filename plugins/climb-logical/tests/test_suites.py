"""The generated suites: deterministic, in range, not already solved, and solvable."""

from __future__ import annotations

import pytest

from climb_core.contracts import check_contract
from climb_core.errors import SpecError
from climb_core.pddl.parsing import Simulation, objects_of, requirements
from climb_fast_downward.plugin import FastDownwardPlanner
from climb_logical.environment import LogicalEnvironment
from climb_logical.blocksworld import BlocksworldSuite
from climb_logical.grippers import GrippersSuite
from climb_logical.heavy import HeavySuite

SUITES = {"blocksworld": BlocksworldSuite, "grippers": GrippersSuite, "heavy": HeavySuite}

# (type, setting) pairs whose object counts a suite's settings bound.
SIZES = {
    "blocksworld": [("block", "blocks")],
    "grippers": [("robot", "robots"), ("room", "rooms"), ("ball", "balls")],
    "heavy": [("item", "items")],
}


@pytest.mark.parametrize("name", SUITES)
def test_suite_satisfies_contract(name, default_suites):
    suite = default_suites[name]
    check_contract("task_suite", suite, name=name)
    assert suite.name == name and suite.skill_library == name
    assert requirements(suite.ground_truth_domain) <= {":strips", ":typing"}
    assert "(:action" not in suite.domain_description  # words, not PDDL


@pytest.mark.parametrize("name", SUITES)
def test_tasks_are_deterministic_and_numbered(name, default_suites):
    tasks = default_suites[name].tasks()
    assert [t.id for t in tasks] == [f"p{i:02d}" for i in range(1, 21)]
    assert tasks == SUITES[name](seed=0).tasks()
    # Another seed gives other problems (three are enough to see it, and cheap).
    assert [t.problem_pddl for t in SUITES[name](count=3, seed=0).tasks()] != [
        t.problem_pddl for t in SUITES[name](count=3, seed=1).tasks()
    ]
    assert all(t.suite == name and t.text.strip() for t in tasks)


@pytest.mark.parametrize("name", SUITES)
def test_sizes_stay_in_the_default_ranges(name, default_suites):
    suite = default_suites[name]
    main_sizes = []
    for task in suite.tasks():
        types = [t for _, t in objects_of(Simulation(suite.ground_truth_domain, task.problem_pddl).problem)]
        for type_, setting in SIZES[name]:
            count = types.count(type_)
            assert getattr(suite, f"min_{setting}") <= count <= getattr(suite, f"max_{setting}"), (task.id, type_)
        main_sizes.append(types.count(SIZES[name][-1][0]))
    # The main size is a curriculum: it grows from one end of its range to the other.
    setting = SIZES[name][-1][1]
    assert main_sizes == sorted(main_sizes)
    assert (main_sizes[0], main_sizes[-1]) == (getattr(suite, f"min_{setting}"), getattr(suite, f"max_{setting}"))


@pytest.mark.parametrize("name", SUITES)
def test_every_task_is_solved_by_fast_downward_and_reaches_the_goal(name, default_suites):
    suite = default_suites[name]
    planner = FastDownwardPlanner(timeout_s=30)
    env = LogicalEnvironment(suite=suite)
    for task in suite.tasks():
        env.reset(task)
        assert not env.goal_reached(), f"{task.id}: goal holds initially"
        result = planner.solve(suite.ground_truth_domain, task.problem_pddl)
        assert result.solved, f"{task.id}: {result.status} {result.message}"
        for action in result.plan:
            outcome = env.execute(action)
            assert outcome.ok, f"{task.id}: {outcome.message}"
        assert env.goal_reached(), f"{task.id}: plan ends short of {env.unsatisfied_goals()}"


def test_pyperplan_solves_small_tasks(default_suites):
    from climb_pyperplan.plugin import PyperplanPlanner

    planner = PyperplanPlanner(timeout_s=30)
    for name in SUITES:
        suite = default_suites[name]
        task = suite.tasks()[0]
        result = planner.solve(suite.ground_truth_domain, task.problem_pddl)
        assert result.solved, f"{name} {task.id}: {result.status} {result.message}"
        env = LogicalEnvironment(suite=suite)
        env.reset(task)
        assert all(env.execute(a).ok for a in result.plan) and env.goal_reached()


def test_size_settings_are_honoured():
    suite = SUITES["grippers"](count=3, seed=7, min_robots=2, max_robots=2, min_rooms=3, max_rooms=3, max_balls=2)
    assert [t.id for t in suite.tasks()] == ["p01", "p02", "p03"]
    for task in suite.tasks():
        assert "You have 2 robots, 3 rooms and" in task.text
    blocks = SUITES["blocksworld"](count=2, min_blocks=4, max_blocks=5).tasks()
    assert [t.text.split(".")[0] for t in blocks] == ["You have 4 blocks", "You have 5 blocks"]


def test_task_text_states_initial_state_and_goal(default_suites):
    text = default_suites["blocksworld"].tasks()[0].text
    assert text.startswith("You have 3 blocks.") and "is on the table." in text
    assert "Your goal is to move the blocks." in text and "should be on top of" in text
    text = default_suites["grippers"].tasks()[0].text
    assert "left gripper and a right gripper" in text and "should be in room" in text
    text = default_suites["heavy"].tasks()[0].text
    assert "From heaviest to lightest" in text and "Your goal is to pack" in text


@pytest.mark.parametrize(
    "cls, settings, mentions",
    [
        ("blocksworld", {"min_blocks": 6, "max_blocks": 4}, "min_blocks"),
        ("grippers", {"min_rooms": 1}, "min_rooms"),
        ("heavy", {"count": 0}, "count"),
    ],
)
def test_bad_settings_are_clear_errors(cls, settings, mentions):
    with pytest.raises(SpecError, match=mentions) as info:
        SUITES[cls](**settings)
    assert info.value.hint
