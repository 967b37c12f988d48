"""The LLM-Plan baseline: the language model writes the plan itself, with no PDDL and no
planner; the plan is executed in the environment and scored like any other."""

from __future__ import annotations

from climb_core.errors import BudgetExceeded, LLMConfigurationError, LLMConnectionError, LLMError
from climb_core.loop.execution import ending, execute_plan
from climb_core.llm.session import LLMSession, ModuleFailed
from climb_core.loop.language_modules import ModuleContext, write_plan
from climb_core.types import RunContext, Task, TaskResult


def run_llm_plan(system, run: RunContext, task: Task) -> TaskResult:
    """Ask the model for a plan, execute it, and report whether the goal holds."""
    session = LLMSession.for_task(system, run, task)
    system.environment.reset(task)
    ctx = ModuleContext(system.suite.domain_description, tuple(system.skills.skills()), task.text,
                        tuple(system.environment.objects()))
    try:
        plan = write_plan(session, ctx)
    except (LLMConfigurationError, LLMConnectionError):
        raise  # the run stops: no task can go on without the model
    except (BudgetExceeded, ModuleFailed, LLMError) as exc:
        return TaskResult(task.id, False, "llm-plan", rollouts=0, reason=exc.message, llm_calls=session.calls,
                          usage=session.usage, scripted=session.scripted, cached_calls=session.cached_calls, cost=session.cost,
                          timings={"llm": session.time_s})
    done = execute_plan(system, run, task, plan, rollout=1)
    success = system.environment.goal_reached()
    reason = ending(done, success)
    return TaskResult(task.id, success, "llm-plan", rollouts=1, steps=done.steps, plan=plan, reason=reason,
                      llm_calls=session.calls, usage=session.usage, scripted=session.scripted, cached_calls=session.cached_calls,
                      cost=session.cost, timings={"llm": session.time_s, "execution": done.execution_s, "perception": done.perception_s})
