"""The core's methods, registered through ``register_methods`` like any plugin's, and
the lookups that spec validation, compose and evaluation make in the registry.

- ``known-domain``: the domain is given; plan once, execute, check the goal.
- ``climb``: the CLIMB loop (``climb_core.loop.climb``); its evaluation variants are the
  paper's zero-shot, few-shot and continual columns.
- ``llm-plan``: the language model writes the plan itself (``climb_core.loop.llm_plan``).

A method is a class with the members of ``climb_core.contracts.Method``; a third
party's is registered and chosen exactly as these are. This module stays cheap to
import: the loop and the planners are imported when a task runs.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

from climb_core.errors import ClimbError, PluginError, UnknownComponentError
from climb_core.types import MethodVariant, RunContext, Task, TaskResult

if TYPE_CHECKING:  # pragma: no cover - types only
    from climb_core.plugins import PluginHost
    from climb_core.system.compose import System


def run_known_domain(system: "System", run: RunContext, task: Task) -> TaskResult:
    """Plan with the known domain and the task's ground-truth problem, then execute."""
    from climb_core.loop.execution import ending, execute_plan
    from climb_core.pddl.planning import check_requirements

    domain = system.known_domain()
    problem = task.problem_pddl
    if not problem:
        raise ClimbError(
            f"task {task.id} has no PDDL problem, so known-domain mode cannot plan it",
            hint="known-domain mode needs a suite with ground-truth problems, or a world that builds one",
        )
    check_requirements(system.spec.components["planner"].backend, frozenset(system.planner.supported_requirements), domain)
    t0 = time.perf_counter()
    system.environment.reset(task)
    t1 = time.perf_counter()
    result = system.planner.solve(domain, problem)
    validation = system.validator.validate(domain, problem, result.plan) if result.solved else None
    t2 = time.perf_counter()
    system.host.hook.plan_found(run=run, task=task, rollout=1, result=result, validation=validation)
    timings = {"planning": result.time_s, "validation": t2 - t1 - result.time_s, "execution": t1 - t0}
    if not result.solved:
        return TaskResult(task.id, False, run.method, rollouts=1, reason=f"{result.status.value}: {result.message}", timings=timings)
    done = execute_plan(system, run, task, result.plan, rollout=1)
    timings["execution"] += done.execution_s
    timings["perception"] = done.perception_s
    success = system.environment.goal_reached()
    reason = ending(done, success)
    return TaskResult(task.id, success, run.method, rollouts=1, steps=done.steps, plan=result.plan, reason=reason, timings=timings)


class KnownDomain:
    """Plan with a given domain (the suite's ground truth, a file or a store), then act."""

    needs_llm = False
    needs_domain = True
    #: Nothing to compare in a sweep: the domain is given, so no model is learned.
    variants: tuple[MethodVariant, ...] = ()

    def run_task(self, system: "System", run: RunContext, task: Task) -> TaskResult:
        """Plan once with the known domain, execute, check the goal."""
        return run_known_domain(system, run, task)


class Climb:
    """The CLIMB loop: the model builds the domain, plans, acts, and repairs its model."""

    needs_llm = True
    needs_domain = False
    #: The paper's columns: 1 rollout (zero-shot), 5 rollouts with nothing kept between
    #: tasks (few-shot), and 5 rollouts with the model kept from task to task (continual).
    variants = (
        MethodVariant("climb-zero-shot", "climb", max_rollouts=1, continual=False,
                      description="the CLIMB loop with 1 rollout, nothing kept between tasks"),
        MethodVariant("climb-few-shot", "climb", max_rollouts=5, continual=False,
                      description="the CLIMB loop with 5 rollouts, nothing kept between tasks"),
        MethodVariant("climb-continual", "climb", max_rollouts=5, continual=True,
                      description="the CLIMB loop with 5 rollouts, the world model kept from task to task"),
    )

    def run_task(self, system: "System", run: RunContext, task: Task) -> TaskResult:
        """Run the CLIMB loop on one task (``climb_core.loop.climb.run_climb``)."""
        from climb_core.loop.climb import run_climb

        return run_climb(system, run, task)


class LLMPlan:
    """The LLM-Plan baseline: the language model writes the plan, with no PDDL."""

    needs_llm = True
    needs_domain = False
    variants = (MethodVariant("llm-plan", "llm-plan", max_rollouts=1, continual=False,
                              description="the language model writes the plan; no PDDL, no planner"),)

    def run_task(self, system: "System", run: RunContext, task: Task) -> TaskResult:
        """Ask the model for a plan and execute it (``climb_core.loop.llm_plan.run_llm_plan``)."""
        from climb_core.loop.llm_plan import run_llm_plan

        return run_llm_plan(system, run, task)


# --------------------------------------------------------------------------- lookups


def _host(host: "PluginHost | None") -> "PluginHost":
    from climb_core.plugins import get_host

    return host if host is not None else get_host()


def get_method(name: str, host: "PluginHost | None" = None) -> Any:
    """The method registered as ``name``, built and checked against its contract.

    :raises UnknownComponentError: no plugin registers it (the message lists the installed ones).
    """
    from climb_core.contracts import check_contract

    reg = _host(host).get("method", name)
    method = reg.factory()
    check_contract("method", method, name=name, plugin=reg.plugin)
    return method


def method_variants(host: "PluginHost | None" = None) -> dict[str, MethodVariant]:
    """Every evaluation variant of every registered method, by variant name, in the
    order the methods were registered (the core's first).

    :raises PluginError: two methods declare a variant of the same name, or a variant
        names a method other than the one declaring it.
    """
    host = _host(host)
    out: dict[str, MethodVariant] = {}
    owner: dict[str, str] = {}
    for reg in host.registrations("method", order="registered"):
        try:
            method = get_method(reg.name, host)
        except ClimbError as exc:
            raise PluginError(f"method {reg.name!r} from plugin {reg.plugin!r} cannot be built: {exc.message}",
                              hint=exc.hint) from None
        for variant in method.variants:
            if not isinstance(variant, MethodVariant):
                raise PluginError(f"method {reg.name!r} from plugin {reg.plugin!r} declares a variant {variant!r} "
                                  "that is not a climb_core.types.MethodVariant",
                                  hint="declare variants as MethodVariant(name, method, max_rollouts=..., continual=...)")
            if variant.method != reg.name:
                raise PluginError(f"method {reg.name!r} from plugin {reg.plugin!r} declares the variant {variant.name!r} "
                                  f"of another method, {variant.method!r}",
                                  hint=f"a method declares only its own variants: MethodVariant({variant.name!r}, {reg.name!r}, ...)")
            if variant.name in out:
                raise PluginError(f"evaluation variant {variant.name!r} is declared by two methods: "
                                  f"{owner[variant.name]!r} and {reg.name!r} (plugin {reg.plugin!r})",
                                  hint="rename one of them, or uninstall one of the plugins")
            out[variant.name] = variant
            owner[variant.name] = reg.name
    return out


def variant(name: str, host: "PluginHost | None" = None) -> MethodVariant:
    """The evaluation variant ``name``, or an error listing the installed ones."""
    from climb_core.plugins import did_you_mean

    every = method_variants(host)
    if name not in every:
        raise UnknownComponentError(f"unknown method {name!r}{did_you_mean(name, every)}; methods are {', '.join(every) or 'none'}",
                                    hint="run `climb-cli plugins list` to see the installed methods and their variants")
    return every[name]
