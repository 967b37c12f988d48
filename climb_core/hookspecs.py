"""The hooks of CLIMB's plugin system (pluggy project ``climb``).

A plugin is a module (or object) with functions marked ``@climb_core.hookimpl`` whose
names are the hook names below; it is found through the entry point group ``climb``.

Registration hooks receive a ``register(factory, name=...)`` callback. ``factory`` is
called later with the spec's settings as keyword arguments and must return a component
satisfying the contract of its kind (``climb_core.contracts``). Registering the class
itself is the usual factory. Factories should import heavy libraries (physics, OpenCV,
litellm) inside, not at module top, so that ``climb-cli`` starts fast.

Observer hooks are called as a run goes on; their return values are ignored. An
observer must not change what it is given (every value is immutable anyway).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Callable, Mapping

import pluggy

if TYPE_CHECKING:  # pragma: no cover - types only
    import click

    from climb_core.types import (
        Discrepancy,
        ExecutionOutcome,
        GroundAction,
        LLMRequest,
        LLMResponse,
        PlannerResult,
        RunContext,
        Task,
        TaskResult,
        ValidationResult,
    )

hookspec = pluggy.HookspecMarker("climb")

#: ``register(factory, name=...)``: the callback registration hooks receive.
Register = Callable[..., None]


# --------------------------------------------------------------------------- components


@hookspec
def register_llm_backends(register: Register) -> None:
    """Register language-model backends (contract ``LLMBackend``).

    :param register: call ``register(factory, name="my-backend")`` once per backend.
    """


@hookspec
def register_planners(register: Register) -> None:
    """Register classical planners (contract ``Planner``).

    :param register: call ``register(factory, name="my-planner")`` once per planner.
    """


@hookspec
def register_validators(register: Register) -> None:
    """Register plan validators (contract ``Validator``).

    :param register: call ``register(factory, name="my-validator")`` once per validator.
    """


@hookspec
def register_environments(register: Register) -> None:
    """Register environments: logical, simulated or real worlds (contract ``Environment``).

    The factory receives the spec's ``environment`` settings plus the keyword arguments
    ``suite`` (the composed ``TaskSuite``) and ``skills`` (the composed ``SkillLibrary``)
    when its signature accepts them.

    :param register: call ``register(factory, name="my-world")`` once per environment.
    """


@hookspec
def register_perception(register: Register) -> None:
    """Register perception components (contract ``Perception``).

    :param register: call ``register(factory, name="my-perception")`` once per component.
    """


@hookspec
def register_skill_libraries(register: Register) -> None:
    """Register robot skill libraries (contract ``SkillLibrary``).

    :param register: call ``register(factory, name="my-robot")`` once per library.
    """


@hookspec
def register_task_suites(register: Register) -> None:
    """Register task suites (contract ``TaskSuite``).

    :param register: call ``register(factory, name="my-suite")`` once per suite.
    """


@hookspec
def register_methods(register: Register) -> None:
    """Register methods: ways of solving a task with a composed system (contract ``Method``).

    A spec's ``method:`` names one; its ``variants`` are what ``climb-cli eval --methods``
    takes. The core's ``known-domain``, ``climb`` and ``llm-plan`` are registered here too.

    :param register: call ``register(factory, name="my-method")`` once per method; the
        factory is called with no arguments.
    """


@hookspec
def register_commands(cli: "click.Group") -> None:
    """Add subcommands to ``climb-cli``.

    :param cli: the top-level ``click.Group``; decorate functions with ``@cli.command()``.
    """


# --------------------------------------------------------------------------- observers


@hookspec
def run_started(run: "RunContext", spec: Mapping[str, Any]) -> None:
    """A run of one or more tasks begins.

    :param run: the run's name, directory and method.
    :param spec: the validated spec, as plain data.
    """


@hookspec
def task_started(run: "RunContext", task: "Task", index: int) -> None:
    """A task begins.

    :param run: the run.
    :param task: the task.
    :param index: the task's 0-based position in the run.
    """


@hookspec
def llm_called(run: "RunContext", task: "Task", request: "LLMRequest", response: "LLMResponse") -> None:
    """A language model answered a request.

    :param run: the run.
    :param task: the task being worked on.
    :param request: what was sent (``request.module`` names the CLIMB module).
    :param response: the reply, its token usage and whether it was scripted.
    """


@hookspec
def plan_found(
    run: "RunContext",
    task: "Task",
    rollout: int,
    result: "PlannerResult",
    validation: "ValidationResult | None",
) -> None:
    """A planner answered (solved or not) and the plan was validated against the model.

    :param run: the run.
    :param task: the task.
    :param rollout: the 1-based rollout number.
    :param result: the planner's result; ``result.plan`` is ``None`` unless solved.
    :param validation: the validator's verdict, ``None`` when there was no plan.
    """


@hookspec
def action_executed(
    run: "RunContext", task: "Task", step: int, action: "GroundAction", outcome: "ExecutionOutcome"
) -> None:
    """The environment carried out (or failed) one action.

    :param run: the run.
    :param task: the task.
    :param step: the 0-based step in the current rollout's plan.
    :param action: the ground action.
    :param outcome: success, or the failure message.
    """


@hookspec
def discrepancy_found(run: "RunContext", task: "Task", rollout: int, discrepancy: "Discrepancy") -> None:
    """The world differed from the world model's prediction, or an action failed.

    :param run: the run.
    :param task: the task.
    :param rollout: the 1-based rollout number.
    :param discrepancy: the step, action, message and differing atoms.
    """


@hookspec
def model_updated(run: "RunContext", task: "Task", domain: str, predicates: Any, reason: str) -> None:
    """The world model changed (generated, repaired, or loaded from a store).

    :param run: the run.
    :param task: the task.
    :param domain: the new domain PDDL.
    :param predicates: the model's predicates (a sequence of ``climb_core`` predicate values).
    :param reason: why: ``"loaded"`` (from the store), ``"sliced: left out ..."`` (the part of
        the stored model relevant to the task, shown to domain generation), ``"generated"``, ``"reused"`` (the stored
        domain kept unchanged), ``"grounding functions fail on the state and are written again: ..."``
        (a function the model has fails on the current state), ``"grounded"`` (grounding
        functions added or written again), ``"repaired"``,
        ``"repaired to explain the earlier tasks' traces"`` (after a contradiction of one),
        ``"saved"`` (written to the store), ``"not saved: ..."`` (the model solved the task but
        contradicts the kept trace of an earlier one, repaired or not, so the stored version
        stays current).
    """


@hookspec
def task_finished(run: "RunContext", task: "Task", result: "TaskResult") -> None:
    """A task ended, solved or not.

    :param run: the run.
    :param task: the task.
    :param result: success, rollouts, steps, calls, tokens and why it ended.
    """


@hookspec
def run_finished(run: "RunContext", results: "list[TaskResult]") -> None:
    """A run ended.

    :param run: the run.
    :param results: every task's result, in order.
    """


#: The observer hooks, in the order a run calls them.
OBSERVER_HOOKS = (
    "run_started",
    "task_started",
    "llm_called",
    "plan_found",
    "action_executed",
    "discrepancy_found",
    "model_updated",
    "task_finished",
    "run_finished",
)

#: Registration hook name -> component kind it registers.
REGISTRATION_HOOKS = {
    "register_llm_backends": "llm_backend",
    "register_planners": "planner",
    "register_validators": "validator",
    "register_environments": "environment",
    "register_perception": "perception",
    "register_skill_libraries": "skill_library",
    "register_task_suites": "task_suite",
    "register_methods": "method",
}
