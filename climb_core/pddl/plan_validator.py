"""The core's plan validator, on unified-planning's sequential simulator."""

from __future__ import annotations

import attrs

from climb_core.errors import PDDLError
from climb_core.pddl.parsing import Simulation, parse_problem, to_up_plan
from climb_core.types import Plan, ValidationResult


@attrs.define
class UPValidator:
    """Validates a sequential plan as unified-planning's ``sequential_plan_validator``
    does, step by step with unified-planning's simulator, and says why a plan fails:
    the first inapplicable step and the conditions that did not hold there, or the
    goals left unsatisfied.

    The simulator is shared with the world and the loop for the same domain and
    problem, so validating costs no second grounding of every action.
    """

    name = "up"

    def validate(self, domain: str, problem: str, plan: Plan) -> ValidationResult:
        """Validate ``plan`` against ``domain`` and ``problem`` (PDDL text)."""
        try:
            to_up_plan(parse_problem(domain, problem), plan)  # every action names a real action and objects
        except PDDLError as exc:
            return ValidationResult(False, None, exc.message, self.name)
        sim = Simulation(domain, problem)
        for step, action in enumerate(plan.actions):
            outcome = sim.apply(action)
            if not outcome.ok:
                return ValidationResult(False, step, f"step {step + 1}: {outcome.message}", self.name)
        if not sim.goal_holds():
            missing = " ".join(sim.unsatisfied_goals())
            return ValidationResult(False, None, f"the plan ends without reaching the goal: {missing} do not hold", self.name)
        return ValidationResult(True, None, "", self.name)
