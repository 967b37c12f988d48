"""Executing a plan in an environment: one rollout's acting half.

Shared by every method (known domain, the CLIMB loop, the LLM-Plan baseline): each
action is executed, the world observed and perceived, observers told, and an optional
check compares the world with what the world model predicted.
"""

from __future__ import annotations

import time
from typing import Any, Callable, Mapping

import attrs

from climb_core.errors import EnvironmentFault
from climb_core.types import Discrepancy, GroundAction, Observation, Plan, StepRecord, TaskResult

#: ``check(step, action, observation, perceived_state) -> Discrepancy | None``
StepCheck = Callable[[int, GroundAction, Observation, Mapping[str, Any]], "Discrepancy | None"]


@attrs.frozen
class RolloutExecution:
    """What came of executing a plan: the steps taken, and the discrepancy that stopped
    it (``None`` when every action ran and matched the model)."""

    steps: tuple[StepRecord, ...]
    discrepancy: Discrepancy | None
    observation: Observation
    state: Mapping[str, Any]
    execution_s: float = 0.0
    perception_s: float = 0.0
    #: The perceived state and the atoms the world reported after each executed action.
    states: tuple[Mapping[str, Any], ...] = ()
    atoms: tuple[frozenset[str], ...] = ()


def execute_plan(system, run, task, plan: Plan, rollout: int, check: StepCheck | None = None) -> RolloutExecution:
    """Execute ``plan`` in ``system.environment`` action by action.

    Stops at the first action the environment reports as failed, or the first step
    where ``check`` finds a discrepancy. Observers get ``action_executed`` for every
    action and ``discrepancy_found`` for the one that stopped the rollout. An
    :class:`~climb_core.errors.EnvironmentFault` propagates, carrying the steps taken
    before it (``fault.partial``).
    """
    env, perception, hook = system.environment, system.perception, system.host.hook
    steps: list[StepRecord] = []
    states: list[Mapping[str, Any]] = []
    atoms: list[frozenset[str]] = []
    discrepancy = None
    execution_s = perception_s = 0.0
    observation = None
    state: Mapping[str, Any] = {}
    for step, action in enumerate(plan.actions):
        t0 = time.perf_counter()
        try:
            outcome = env.execute(action)
        except EnvironmentFault as fault:
            if fault.partial is None:
                fault.partial = TaskResult(task.id, False, run.method, rollouts=rollout, steps=tuple(steps), plan=plan)
            raise
        observation = env.observe()
        t1 = time.perf_counter()
        state = perception.perceive(observation)
        t2 = time.perf_counter()
        execution_s += t1 - t0
        perception_s += t2 - t1
        steps.append(StepRecord(step, action, outcome))
        states.append(state)
        atoms.append(observation.atoms)
        hook.action_executed(run=run, task=task, step=step, action=action, outcome=outcome)
        if not outcome.ok:
            discrepancy = Discrepancy(step, action, outcome.message or f"action {action} failed", outcome.unsatisfied)
        elif check is not None:
            discrepancy = check(step, action, observation, state)
        if discrepancy is not None:
            hook.discrepancy_found(run=run, task=task, rollout=rollout, discrepancy=discrepancy)
            break
    if observation is None:
        observation = env.observe()
        state = perception.perceive(observation)
    return RolloutExecution(tuple(steps), discrepancy, observation, state, execution_s, perception_s,
                            tuple(states), tuple(atoms))


def ending(done: RolloutExecution, goal_reached: bool) -> str:
    """Why a rollout's execution ended, in words, for a task's result."""
    if goal_reached:
        return "goal reached"
    if done.discrepancy is not None:
        return f"step {done.discrepancy.step + 1} failed: {done.discrepancy.message}"
    return "the plan ran to the end but the goal does not hold"
