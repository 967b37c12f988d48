"""The ``pyperplan`` planner: a pure-Python planner, handy where no binary runs.

pyperplan ignores timeouts, so each solve runs in a child process that is killed when
the time is up.
"""

from __future__ import annotations

import attrs

import climb_core
from climb_core.pddl.planning import solve_with_unified_planning
from climb_core.types import PlannerResult


@attrs.define
class PyperplanPlanner:
    """pyperplan (greedy best-first with h_add by default: it solves every default blocksworld task in the time limit, where h_FF does not) in a child process with a timeout."""

    timeout_s: float = 60.0
    search: str = "gbf"
    heuristic: str = "hadd"

    #: pyperplan reads STRIPS with types, nothing more.
    supported_requirements = frozenset({":strips", ":typing"})

    def solve(self, domain: str, problem: str, timeout_s: float | None = None) -> PlannerResult:
        """Plan with pyperplan; ``timeout_s`` overrides the configured limit."""
        return solve_with_unified_planning(
            "pyperplan", domain, problem, timeout_s if timeout_s is not None else self.timeout_s,
            planner_name="pyperplan", isolate=True,
            params={"search": self.search, "heuristic": self.heuristic},
        )


@climb_core.hookimpl
def register_planners(register):
    register(PyperplanPlanner, name="pyperplan")
