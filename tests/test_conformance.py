"""The conformance checks of climb_core.testing: every bundled component passes them,
and a deliberately broken component of each kind fails with a message saying what to fix."""

from __future__ import annotations

import attrs
import numpy as np
import pytest

from climb_core.plugins import PluginHost
from climb_core.system.spec import ComponentSpec
from climb_core.system.compose import build_component
from climb_core.testing import (
    ConformanceError,
    check_environment,
    check_llm_backend,
    check_perception,
    check_planner,
    check_skill_library,
    check_task_suite,
    check_validator,
    corpus,
)
from climb_core.types import (
    ExecutionOutcome,
    GroundAction,
    LLMResponse,
    Observation,
    Plan,
    PlannerResult,
    PlanStatus,
    Skill,
    SkillParameter,
    Task,
    TaskObject,
    TokenUsage,
    ValidationResult,
)

LOGICAL_SUITES = ("blocksworld", "grippers", "heavy")


@pytest.fixture(scope="module")
def host():
    # The installed plugins, as climb-cli sees them; built once for the module.
    return PluginHost.load()


def build(host, kind, name, settings=None, **context):
    """A component built as compose builds it: through the host, settings checked."""
    return build_component(host, ComponentSpec(kind, kind, name, settings or {}), **context)


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    """A pddl-folder benchmark made of the conformance corpus."""
    path = tmp_path_factory.mktemp("bench")
    (path / "domain.pddl").write_text(corpus("blocks-domain.pddl"))
    (path / "domain.nl").write_text("Blocks on a table and a one-handed robot that stacks them.")
    (path / "p01.pddl").write_text(corpus("blocks-solvable.pddl"))
    (path / "p01.nl").write_text("a is on b. Put b on a.")
    return path


# --------------------------------------------------------------------------- the bundled components pass


@pytest.mark.parametrize("name", ["fast-downward", "pyperplan"])
def test_bundled_planners_conform(host, name):
    check_planner(build(host, "planner", name))


def test_the_up_validator_conforms(host):
    check_validator(build(host, "validator", "up"))


def test_the_replay_backend_conforms_in_scripted_mode(host):
    check_llm_backend(build(host, "llm_backend", "replay", {"mode": "scripted", "replies": ["ok"]}))


def test_the_litellm_backend_conforms_against_a_local_server(host):
    from climb_litellm.testing import OpenAICompatibleServer

    with OpenAICompatibleServer(["ok"]) as server:
        backend = build(host, "llm_backend", "litellm",
                        {"model": "openai/test-model", "api_base": server.url, "retries": 0, "timeout_s": 20})
        check_llm_backend(backend)
        assert len(server.requests) == 1


@pytest.mark.parametrize("name", LOGICAL_SUITES)
def test_logical_suites_skills_world_and_perception_conform(host, name):
    suite = build(host, "task_suite", name)
    check_task_suite(suite)
    skills = build(host, "skill_library", suite.skill_library, suite=suite)
    check_skill_library(skills)
    env = build(host, "environment", "logical", suite=suite, skills=skills)
    check_environment(env, suite.tasks()[0])
    check_perception(build(host, "perception", "ground-truth"), env.observe())


def test_the_pddl_folder_suite_and_its_skills_conform(host, folder):
    suite = build(host, "task_suite", "pddl-folder", {"path": str(folder)})
    check_task_suite(suite)
    skills = build(host, "skill_library", "pddl-actions", suite=suite)
    check_skill_library(skills)
    check_environment(build(host, "environment", "logical", suite=suite, skills=skills), suite.tasks()[0])


def test_every_bundled_skill_library_conforms(host, folder):
    # The logical plugin's libraries (other installed plugins test their own);
    # pddl-actions needs a suite with a domain, the others take none.
    suite = build(host, "task_suite", "pddl-folder", {"path": str(folder)})
    names = [r.name for r in host.registrations("skill_library") if r.plugin == "logical"]
    assert names == ["blocksworld", "grippers", "heavy", "pddl-actions"]
    for name in names:
        check_skill_library(build(host, "skill_library", name, suite=suite))


# --------------------------------------------------------------------------- broken components fail, saying why


def fails(check, *args, match):
    """Run ``check`` and return its message, which must match and say how to fix it."""
    with pytest.raises(ConformanceError, match=match) as info:
        check(*args)
    assert isinstance(info.value, AssertionError)
    assert "\n  fix: " in str(info.value)
    return str(info.value)


TASK = Task("t1", "Light the lamp.", suite="toy")


@attrs.define
class ToyWorld:
    """A world that conforms; the broken ones below each break one thing."""

    def reset(self, task):
        return Observation(state={"lamp": False})

    def objects(self):
        return [TaskObject("lamp", "lamp")]

    def execute(self, action):
        return ExecutionOutcome(False, f"{action}: no such skill")

    def observe(self):
        return Observation()

    def goal_reached(self):
        return False


class RaisesOnUnknownAction(ToyWorld):
    def execute(self, action):
        raise KeyError(action.name)


class AcceptsAnything(ToyWorld):
    def execute(self, action):
        return ExecutionOutcome(True)


class NumpyGoal(ToyWorld):
    def goal_reached(self):
        return np.bool_(True)


class DictObservation(ToyWorld):
    def reset(self, task):
        return {"lamp": False}


class StringObjects(ToyWorld):
    def objects(self):
        return ["lamp"]


class NoGoal:
    def reset(self, task):
        return Observation()


def test_the_toy_world_conforms():
    check_environment(ToyWorld(), TASK)


@pytest.mark.parametrize("world, match", [
    (RaisesOnUnknownAction(), r"execute\(\(climb_conformance_no_such_skill lamp\)\) raised KeyError"),
    (AcceptsAnything(), r"returned ok=True for an action no world has"),
    (NumpyGoal(), r"goal_reached\(\) returned numpy.bool .* not a bool"),
    (DictObservation(), r"reset\(task\) returned dict .* not an Observation"),
    (StringObjects(), r"objects\(\)\[0\] is str 'lamp', not a TaskObject"),
    (NoGoal(), r"missing objects\(\), execute\(\), observe\(\), goal_reached\(\)"),
])
def test_broken_environments_fail_with_a_message(world, match):
    message = fails(check_environment, world, TASK, match=match)
    assert type(world).__name__ in message


def test_a_failure_without_a_message_is_named():
    class Mute(ToyWorld):
        def execute(self, action):
            return ExecutionOutcome(False)

    assert "failed without a message" in fails(check_environment, Mute(), TASK, match="without a message")


@attrs.define
class FakePlanner:
    """Answers SOLVED with ``plan`` to everything."""

    plan: Plan = Plan()
    supported_requirements = frozenset({":strips"})

    def solve(self, domain, problem, timeout_s=None):
        return PlannerResult(PlanStatus.SOLVED, self.plan, 0.0, "fake")


class SetRequirements(FakePlanner):
    supported_requirements = {":strips"}


class UpperCaseRequirements(FakePlanner):
    supported_requirements = frozenset({":STRIPS", "typing"})


class DictPlanner(FakePlanner):
    def solve(self, domain, problem, timeout_s=None):
        return {"status": "solved"}


def _good_plan():
    return Plan(tuple(GroundAction.parse(line) for line in corpus("blocks-plan.txt").splitlines()))


@pytest.mark.parametrize("planner, match", [
    (FakePlanner(), r"returned a plan that does not solve it: \(empty\)"),
    (FakePlanner(_good_plan()), r"returned SOLVED for a problem without a plan"),
    (SetRequirements(), r"supported_requirements is set .* not a frozenset"),
    (UpperCaseRequirements(), r"supported_requirements holds :STRIPS, typing"),
    (DictPlanner(), r"returned dict .* not a PlannerResult"),
])
def test_broken_planners_fail_with_a_message(planner, match):
    fails(check_planner, planner, match=match)


class AlwaysValid:
    def validate(self, domain, problem, plan):
        return ValidationResult(True)


class NoFailingStep:
    def validate(self, domain, problem, plan):
        from climb_core.pddl.plan_validator import UPValidator

        result = UPValidator().validate(domain, problem, plan)
        return attrs.evolve(result, failing_step=None)


def test_broken_validators_fail_with_a_message():
    fails(check_validator, AlwaysValid(), match=r"whose step 2 \(pickup b\) is not applicable\) returned valid=True")
    fails(check_validator, NoFailingStep(), match=r"names failing_step=None, not 1")


class TextBackend:
    def complete(self, request):
        return "ok"


class LeakyBackend:
    def complete(self, request):
        raise ConnectionError("connection refused")


class FloatUsage:
    def complete(self, request):
        return LLMResponse("ok", TokenUsage(1.5, 2))


def test_broken_llm_backends_fail_with_a_message(host):
    fails(check_llm_backend, TextBackend(), match=r"returned str 'ok', not an LLMResponse")
    message = fails(check_llm_backend, LeakyBackend(), match=r"raised ConnectionError: connection refused")
    assert "LLMError" in message
    fails(check_llm_backend, FloatUsage(), match=r"usage\.prompt_tokens=1\.5")
    # A backend with no replies left raises the contract's typed error: the fix is to configure it.
    empty = build(host, "llm_backend", "replay", {"mode": "scripted", "replies": []})
    assert "configured to answer" in fails(check_llm_backend, empty, match=r"raised climb_core.errors.ReplayMissError")


class ListPerception:
    def perceive(self, observation):
        return list(observation.state.items())


def test_broken_perception_fails_with_a_message():
    fails(check_perception, ListPerception(), Observation(state={"lamp": True}), match=r"returned list .* not a mapping")
    with pytest.raises(TypeError, match="needs a climb_core.types.Observation"):
        check_perception(ListPerception(), {"lamp": True})


@attrs.define
class ToySkills:
    listed: tuple = (Skill("switch_on", (SkillParameter("lamp", "lamp"),), "Switch the lamp on."),)

    def skills(self):
        return self.listed

    def implementation(self, name):
        return None


def test_broken_skill_libraries_fail_with_a_message():
    check_skill_library(ToySkills())
    on = ToySkills().listed[0]
    fails(check_skill_library, ToySkills((on, on)), match=r"skill 'switch_on' is listed twice")
    fails(check_skill_library, ToySkills((Skill("switch-on", (), "Switch."),)), match=r"'switch-on' is not a Python identifier")
    fails(check_skill_library, ToySkills((Skill("switch_on", (), "  "),)), match=r"'switch_on' has no docstring")
    fails(check_skill_library, ToySkills((Skill("go", (SkillParameter("from"),), "Go."),)),
          match=r"parameter name 'from', not a Python identifier")
    fails(check_skill_library, ToySkills(()), match=r"skills\(\) returned no skills")

    class NotCallable(ToySkills):
        def implementation(self, name):
            return "switch_on.py"

    fails(check_skill_library, NotCallable(), match=r"implementation\('switch_on'\) returned str")


@attrs.define
class ToySuite:
    listed: tuple = (Task("p01", "Light the lamp."),)
    ground_truth_domain: str | None = None
    name: str = "toy"
    domain_description: str = "A lamp."
    skill_library: str = "toy"

    def tasks(self):
        return self.listed


def test_broken_task_suites_fail_with_a_message():
    check_task_suite(ToySuite())
    check_task_suite(ToySuite((Task("p01", "Stack.", problem_pddl=corpus("blocks-solvable.pddl")),),
                              ground_truth_domain=corpus("blocks-domain.pddl")))
    task = ToySuite().listed[0]
    fails(check_task_suite, ToySuite((task, task)), match=r"task id 'p01' is used twice")
    fails(check_task_suite, ToySuite(()), match=r"tasks\(\) returned no tasks")
    fails(check_task_suite, ToySuite(name=""), match=r"name is '', not a non-empty string")
    fails(check_task_suite, ToySuite(ground_truth_domain="(define (domain d) (:action"),
          match=r"ground_truth_domain does not parse")
    bad_problem = Task("p01", "Stack.", problem_pddl="(define (problem p) (:domain conformance-blocks) (:objects a) (:init (nope a)) (:goal (on a a)))")
    fails(check_task_suite, ToySuite((bad_problem,), ground_truth_domain=corpus("blocks-domain.pddl")),
          match=r"task 'p01': its problem_pddl does not parse")
    fails(check_task_suite, ToySuite(({"id": "p01"},)), match=r"tasks\(\)\[0\] is dict .* not a Task")


def test_the_module_imports_without_unified_planning():
    # Third parties import climb_core.testing in their own test files; it must stay light.
    import subprocess
    import sys

    code = "import sys, climb_core.testing; print('unified_planning' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
