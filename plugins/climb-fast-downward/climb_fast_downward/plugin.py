"""The ``fast-downward`` planner.

This module is what the entry point loads: it must stay cheap to import, so
unified-planning is only imported when a plan is asked for.
"""

from __future__ import annotations

import attrs

import climb_core
from climb_core.pddl.planning import solve_with_unified_planning
from climb_core.types import PlannerResult


@attrs.define
class FastDownwardPlanner:
    """Fast Downward (lama-first by default), run by unified-planning; honours the timeout."""

    timeout_s: float = 60.0
    #: Fast Downward's search configuration; ``None`` is unified-planning's default (lama-first).
    search: str | None = None

    #: Fast Downward's translator takes ADL: it compiles conditions and effects away.
    supported_requirements = frozenset({
        ":strips", ":typing", ":negative-preconditions", ":disjunctive-preconditions",
        ":equality", ":existential-preconditions", ":universal-preconditions",
        ":quantified-preconditions", ":conditional-effects", ":adl", ":derived-predicates",
        ":action-costs",
    })

    def solve(self, domain: str, problem: str, timeout_s: float | None = None) -> PlannerResult:
        """Plan with Fast Downward; ``timeout_s`` overrides the configured limit."""
        params = {"fast_downward_search_config": self.search} if self.search else None
        return solve_with_unified_planning(
            "fast-downward", domain, problem, timeout_s if timeout_s is not None else self.timeout_s,
            planner_name="fast-downward", params=params,
        )


@climb_core.hookimpl
def register_planners(register):
    register(FastDownwardPlanner, name="fast-downward")
