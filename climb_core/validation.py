"""The core's plan validator: unified-planning's sequential plan validator."""

from __future__ import annotations

import attrs

from climb_core.errors import PDDLError
from climb_core.pddl import Simulation, parse_problem, to_up_plan
from climb_core.types import Plan, ValidationResult


@attrs.define
class UPValidator:
    """Checks a plan with unified-planning's ``sequential_plan_validator``.

    When the plan is invalid it names the first inapplicable step and the conditions
    that did not hold there, or the goals left unsatisfied.
    """

    name = "up"

    def validate(self, domain: str, problem: str, plan: Plan) -> ValidationResult:
        """Validate ``plan`` against ``domain`` and ``problem`` (PDDL text)."""
        from unified_planning.engines.plan_validator import SequentialPlanValidator

        try:
            up_problem = parse_problem(domain, problem)
            up_plan = to_up_plan(up_problem, plan)
        except PDDLError as exc:
            return ValidationResult(False, None, exc.message, self.name)
        result = SequentialPlanValidator(environment=up_problem.environment).validate(up_problem, up_plan)
        if result.status.name == "VALID":
            return ValidationResult(True, None, "", self.name)
        if result.inapplicable_action is not None:
            step = next(i for i, ai in enumerate(up_plan.actions) if ai is result.inapplicable_action)
            # Replay to the failing step to say which conditions failed, in PDDL words.
            sim = Simulation(domain, problem)
            for action in plan.actions[:step]:
                sim.apply(action)
            outcome = sim.apply(plan.actions[step])
            return ValidationResult(False, step, f"step {step + 1}: {outcome.message}", self.name)
        sim = Simulation(domain, problem)
        for action in plan.actions:
            sim.apply(action)
        missing = " ".join(sim.unsatisfied_goals())
        return ValidationResult(False, None, f"the plan ends without reaching the goal: {missing} do not hold", self.name)
