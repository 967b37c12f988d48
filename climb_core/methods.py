"""The methods a spec can run, by name: each takes a system, a run and a task and
returns the task's result.

- ``known-domain``: the domain is given; plan once, execute, check the goal.
- ``climb``: the CLIMB loop (``climb_core.loop``).
- ``llm-plan``: the language model writes the plan itself (``climb_core.llm_plan``).
"""

from __future__ import annotations

import time
from typing import Callable

from climb_core.errors import ClimbError
from climb_core.execution import ending, execute_plan
from climb_core.planning import check_requirements
from climb_core.types import RunContext, Task, TaskResult


def run_known_domain(system, run: RunContext, task: Task) -> TaskResult:
    """Plan with the known domain and the task's ground-truth problem, then execute."""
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


def method_function(name: str) -> Callable[..., TaskResult]:
    """The function that runs method ``name``."""
    if name == "known-domain":
        return run_known_domain
    if name == "climb":
        from climb_core.loop import run_climb

        return run_climb
    if name == "llm-plan":
        from climb_core.llm_plan import run_llm_plan

        return run_llm_plan
    raise ClimbError(f"unknown method {name!r}; methods are known-domain, climb, llm-plan")
