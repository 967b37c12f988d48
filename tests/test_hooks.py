"""Every hook: registration hooks through a test plugin, observer hooks through a
recording observer on a real run, and the meta-checks that each hook is documented
with its exact signature and exercised here."""

from __future__ import annotations

import inspect
import re
from pathlib import Path

import attrs
import click
from click.testing import CliRunner

import climb_core
from climb_core import hookspecs
from climb_core.cli.main import cli as climb_cli
from climb_core.contracts import KINDS, check_contract
from climb_core.system.compose import compose
from climb_core.types import (
    Discrepancy, ExecutionOutcome, GroundAction, LLMRequest, LLMResponse, Observation, PlannerResult,
    PlanStatus, RunContext, Skill, Task, TaskObject, TaskResult, ValidationResult,
)

REPO = Path(__file__).resolve().parents[1]
HOOKS = [name for name, fn in inspect.getmembers(hookspecs, inspect.isfunction) if hasattr(fn, "climb_spec")]


@attrs.define
class OneOfEach:
    """One component of every kind, so that each registration hook is exercised."""

    supported_requirements = frozenset({":strips"})
    name: str = "one"
    domain_description: str = "nothing"
    ground_truth_domain: str | None = None
    skill_library: str = "one"
    needs_llm: bool = False
    needs_domain: bool = False
    variants: tuple = ()

    def complete(self, request):
        return LLMResponse("hello", scripted=True)

    def solve(self, domain, problem, timeout_s=None):
        return PlannerResult(PlanStatus.UNSOLVABLE)

    def validate(self, domain, problem, plan):
        return ValidationResult(True)

    def reset(self, task):
        return Observation()

    def objects(self):
        return [TaskObject("a")]

    def execute(self, action):
        return ExecutionOutcome(True)

    def observe(self):
        return Observation()

    def goal_reached(self):
        return True

    def perceive(self, observation):
        return {}

    def skills(self):
        return [Skill("noop")]

    def implementation(self, name):
        return None

    def tasks(self):
        return [Task("t1", "do nothing")]

    def run_task(self, system, run, task):
        return TaskResult(task.id, True, run.method)


class RegistersEverything:
    @climb_core.hookimpl
    def register_llm_backends(self, register):
        register(OneOfEach, name="one")

    @climb_core.hookimpl
    def register_planners(self, register):
        register(OneOfEach, name="one")

    @climb_core.hookimpl
    def register_validators(self, register):
        register(OneOfEach, name="one")

    @climb_core.hookimpl
    def register_environments(self, register):
        register(OneOfEach, name="one")

    @climb_core.hookimpl
    def register_perception(self, register):
        register(OneOfEach, name="one")

    @climb_core.hookimpl
    def register_skill_libraries(self, register):
        register(OneOfEach, name="one")

    @climb_core.hookimpl
    def register_task_suites(self, register):
        register(OneOfEach, name="one")

    @climb_core.hookimpl
    def register_methods(self, register):
        register(OneOfEach, name="one")

    @climb_core.hookimpl
    def register_commands(self, cli):
        @cli.command("say-one")
        def say_one():
            """Say one."""
            click.echo("one")


def test_every_registration_hook_registers_its_kind(fresh_host):
    host = fresh_host(RegistersEverything())
    for hook, kind in hookspecs.REGISTRATION_HOOKS.items():
        reg = host.get(kind, "one")
        assert reg.plugin.startswith("test-plugin"), hook
        check_contract(kind, reg.factory(), name="one")
    assert set(hookspecs.REGISTRATION_HOOKS.values()) == set(KINDS)


def test_register_commands_hook(fresh_host):
    host = fresh_host(RegistersEverything())
    group = click.Group(commands=dict(climb_cli.commands))
    host.hook.register_commands(cli=group)
    result = CliRunner().invoke(group, ["say-one"])
    assert result.exit_code == 0 and result.output == "one\n"


class Recorder:
    """Records every observer hook call with its arguments."""

    def __init__(self):
        self.calls = []

    def _add(self, name, **kw):
        self.calls.append((name, kw))

    @climb_core.hookimpl
    def run_started(self, run, spec):
        self._add("run_started", run=run, spec=spec)

    @climb_core.hookimpl
    def task_started(self, run, task, index):
        self._add("task_started", run=run, task=task, index=index)

    @climb_core.hookimpl
    def llm_called(self, run, task, request, response):
        self._add("llm_called", request=request, response=response)

    @climb_core.hookimpl
    def plan_found(self, run, task, rollout, result, validation):
        self._add("plan_found", rollout=rollout, result=result, validation=validation)

    @climb_core.hookimpl
    def action_executed(self, run, task, step, action, outcome):
        self._add("action_executed", step=step, action=action, outcome=outcome)

    @climb_core.hookimpl
    def discrepancy_found(self, run, task, rollout, discrepancy):
        self._add("discrepancy_found", rollout=rollout, discrepancy=discrepancy)

    @climb_core.hookimpl
    def model_updated(self, run, task, domain, predicates, reason):
        self._add("model_updated", domain=domain, predicates=predicates, reason=reason)

    @climb_core.hookimpl
    def task_finished(self, run, task, result):
        self._add("task_finished", result=result)

    @climb_core.hookimpl
    def run_finished(self, run, results):
        self._add("run_finished", results=results)


def test_every_observer_hook_is_called_with_typed_values_on_the_demo(tmp_path):
    system = compose(REPO / "specs" / "demo-offline.yaml", overrides={"tasks": "[p01]"})
    recorder = Recorder()
    system.host.register_observer(recorder)
    try:
        system.run(run_dir=str(tmp_path / "run"))
    finally:
        system.host.unregister_observer(recorder)
    names = [n for n, _ in recorder.calls]
    assert set(names) == set(hookspecs.OBSERVER_HOOKS)
    assert names[0] == "run_started" and names[-1] == "run_finished"
    by = {}
    for name, kw in recorder.calls:
        by.setdefault(name, []).append(kw)
    assert isinstance(by["run_started"][0]["run"], RunContext)
    assert isinstance(by["task_started"][0]["task"], Task) and by["task_started"][0]["index"] == 0
    assert all(isinstance(c["request"], LLMRequest) and c["response"].scripted for c in by["llm_called"])
    assert [c["request"].module for c in by["llm_called"]] == ["domain_problem_generation", "predicate_update", "plan_repair"]
    assert [c["rollout"] for c in by["plan_found"]] == [1, 2]
    assert all(isinstance(c["result"], PlannerResult) and c["validation"].valid for c in by["plan_found"])
    failed = [c for c in by["action_executed"] if not c["outcome"].ok]
    assert len(failed) == 1 and failed[0]["action"] == GroundAction("pickup", ("b2",)) and failed[0]["step"] == 2
    assert isinstance(by["discrepancy_found"][0]["discrepancy"], Discrepancy)
    assert [c["reason"] for c in by["model_updated"]] == ["generated", "repaired", "saved"]
    assert isinstance(by["task_finished"][0]["result"], TaskResult) and by["task_finished"][0]["result"].success
    assert len(by["run_finished"][0]["results"]) == 1


def test_every_hook_is_exercised_by_these_tests():
    source = Path(__file__).read_text()
    for name in HOOKS:
        assert f"def {name}(" in source, f"hook {name} has no test implementation here"


def test_every_hook_is_documented_with_its_exact_signature():
    docs = (REPO / "docs" / "hooks.md").read_text()
    text = (REPO / "climb_core" / "hookspecs.py").read_text()
    for name in HOOKS:
        match = re.search(rf"^def {name}\((.*?)\) -> None:", text, re.MULTILINE | re.DOTALL)
        assert match, name
        signature = "def " + name + "(" + " ".join(match.group(1).split()).rstrip(",").replace("( ", "(") + ") -> None"
        assert signature in " ".join(docs.split()), f"docs/hooks.md lacks the signature of {name}: {signature}"


def test_every_hook_has_a_docstring_with_its_parameters():
    for name in HOOKS:
        fn = getattr(hookspecs, name)
        doc = inspect.getdoc(fn) or ""
        assert doc, name
        for param in inspect.signature(fn).parameters:
            assert f":param {param}:" in doc, f"{name} does not document {param}"
