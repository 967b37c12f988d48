"""The ``logical`` environment: a task's ground-truth PDDL, simulated step by step.

There is no continuous state here. The world *is* the ground-truth problem, advanced
by unified-planning's simulator (through :class:`climb_core.pddl.parsing.Simulation`, which
imports unified-planning only when a task is reset), and its feedback is what a plan
validator would say: which step failed, which action, which conditions did not hold.
"""

from __future__ import annotations

from typing import Any

import attrs

from climb_core.errors import ClimbError
from climb_core.types import ExecutionOutcome, GroundAction, Observation, Task, TaskObject


@attrs.define
class LogicalEnvironment:
    """The ground-truth logical world of a task suite.

    :param suite: the composed task suite (compose passes it), or a suite's registered
        name; its ``ground_truth_domain`` is the world's domain.
    :param skills: the composed skill library (accepted for symmetry; logical worlds
        simulate every skill themselves and do not call it).
    :param domain: ground-truth domain PDDL to use instead of the suite's.
    """

    suite: Any = None
    skills: Any = None
    domain: str | None = None

    _sim: Any = attrs.field(default=None, init=False, repr=False)
    _task: Task | None = attrs.field(default=None, init=False, repr=False)
    _steps: int = attrs.field(default=0, init=False, repr=False)

    def __attrs_post_init__(self) -> None:
        if isinstance(self.suite, str):
            self.suite = _suite_by_name(self.suite)

    # ------------------------------------------------------------------ contract

    def reset(self, task: Task) -> Observation:
        """Set the world to ``task``'s ground-truth initial state and show it."""
        from climb_core.pddl.parsing import Simulation

        if task.problem_pddl is None:
            raise ClimbError(
                f"task {task.id!r} of suite {task.suite!r} has no ground-truth problem PDDL",
                hint="the logical environment only runs tasks with Task.problem_pddl; "
                "choose a simulated or real environment for this suite",
            )
        self._sim = Simulation(self._domain_for(task), task.problem_pddl)
        self._task = task
        self._steps = 0
        return self.observe()

    def objects(self) -> list[TaskObject]:
        """The objects of the current task, with their PDDL types."""
        from climb_core.pddl.parsing import objects_of

        return [TaskObject(name, type_) for name, type_ in objects_of(self._simulation().problem)]

    def execute(self, action: GroundAction) -> ExecutionOutcome:
        """Apply ``action`` to the true state.

        When it is not applicable (unknown name, wrong arity, unknown object, or a
        precondition that does not hold) the outcome says which step, which action and
        which conditions failed, and the state is left as it was. Every attempt counts
        as a step, failed ones included.
        """
        sim = self._simulation()
        self._steps += 1
        outcome = sim.apply(action)  # names match skills: climb_core.pddl.parsing.ground maps pick_up to pick-up
        if outcome.ok:
            return outcome
        return ExecutionOutcome(False, f"step {self._steps}: {outcome.message}", outcome.unsatisfied)

    def observe(self) -> Observation:
        """The true atoms of the current state (logical worlds have no continuous state)."""
        return Observation(state={}, atoms=self._simulation().atoms())

    def goal_reached(self) -> bool:
        """Whether the task's ground-truth goal holds now."""
        return self._simulation().goal_holds()

    # ------------------------------------------------------------------ extras

    @property
    def steps(self) -> int:
        """Actions attempted since the last reset, failed attempts included."""
        return self._steps

    def unsatisfied_goals(self) -> tuple[str, ...]:
        """The ground-truth goal conditions that do not hold now (for feedback at the end)."""
        return self._simulation().unsatisfied_goals()

    # ------------------------------------------------------------------ helpers

    def _domain_for(self, task: Task) -> str:
        if self.domain is not None:
            return self.domain
        domain = getattr(self.suite, "ground_truth_domain", None)
        if domain:
            return domain
        raise ClimbError(
            f"the logical environment has no ground-truth domain for task {task.id!r}: "
            + ("no suite was given" if self.suite is None else f"suite {getattr(self.suite, 'name', self.suite)!r} has none"),
            hint="compose the environment with a task suite that has a ground-truth domain, "
            "or pass domain=<PDDL text>",
        )

    def _simulation(self):
        if self._sim is None:
            raise ClimbError(
                "the logical environment has no task yet",
                hint="call reset(task) before objects(), execute(), observe() or goal_reached()",
            )
        return self._sim


def _suite_by_name(name: str):
    """The task suite registered as ``name``, built with its default settings."""
    from climb_core.plugins import get_host

    return get_host().get("task_suite", name).factory()
