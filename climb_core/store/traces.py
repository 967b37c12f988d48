"""Checking a world model against the traces of tasks it, or an earlier version, solved.

A new version of the world model must still explain what the world did on earlier
tasks: replayed from a stored trace's start, each executed action must be applicable in
the model, what the model then predicts for its grounded predicates must be what the
grounding functions read off the stored state (or what the world itself reported, in a
logical world), and the task's goal must hold at the end. Facts the world showed that
the model did not predict are no contradiction (a surprise that did not matter).

The loop does not save a version that contradicts a kept trace, and ``climb-cli model
check STORE`` reports each trace's verdict.
"""

from __future__ import annotations

from typing import Iterable

import attrs

from climb_core.errors import ClimbError, PDDLError
from climb_core.loop.grounding import Grounder, atom_predicate, rebase_init
from climb_core.pddl.parsing import Simulation
from climb_core.store.prior import shelf
from climb_core.types import Trace, WorldModel

__all__ = ["TraceVerdict", "check_trace", "check_traces"]


@attrs.frozen
class TraceVerdict:
    """Whether a world model explains one trace; where and why not (``step`` is 1-based,
    0 for the start, ``None`` when it explains it)."""

    task_id: str
    ok: bool
    step: int | None = None
    message: str = ""

    def __str__(self) -> str:
        if self.ok:
            return f"{self.task_id}: explained ({self.message})"
        where = "at the start" if self.step == 0 else f"at step {self.step}"
        return f"{self.task_id}: contradicted {where}: {self.message}"


def check_trace(model: WorldModel, trace: Trace, sandbox=None) -> TraceVerdict:
    """Replay ``trace`` in ``model``; ``sandbox`` runs the grounding functions on the
    stored states (needed only for traces of worlds with continuous state)."""
    grounded = [p for p in model.predicates if p.grounding]
    continuous = any(trace.states) and bool(grounded)
    if continuous:
        names = {p.name for p in grounded}
    else:
        # A logical world grounds its atoms itself: the model's predicates it reports.
        reported = {atom_predicate(a) for atoms in trace.atoms for a in atoms}
        names = {p.name for p in model.predicates} & reported
    # A predicate on the shelf (retired, or carried for another function to call) has no
    # prediction in the domain, so it is not compared.
    names = set(names) - shelf(model)
    if any(trace.states) and not grounded:
        return TraceVerdict(trace.task_id, False, 0, "the trace holds continuous states but the model has no grounding functions")
    if continuous and sandbox is None:
        raise ClimbError("checking a trace of a continuous world needs the grounding sandbox")

    def perceived(i: int, problem: str):
        if continuous:
            atoms, errors = Grounder(sandbox).atoms(model.domain, problem, grounded, trace.states[i])
            if errors:
                raise _Contradiction(i, "grounding functions failed on the stored state: "
                                     + "; ".join(f"{n}: {m}" for n, m in sorted(errors.items())))
            return atoms
        if i < len(trace.atoms):
            return frozenset(a for a in trace.atoms[i] if atom_predicate(a) in names)
        return None

    try:
        start = perceived(0, trace.problem)
        problem = rebase_init(trace.problem, start, names) if start is not None else trace.problem
        try:
            sim = Simulation(model.domain, problem)
        except PDDLError as exc:
            raise _Contradiction(0, f"the task's problem does not fit this domain: {exc.message}") from None
        for i, action in enumerate(trace.actions, start=1):
            outcome = sim.apply(action)
            if not outcome.ok:
                raise _Contradiction(i, f"the model rejects {action}, which the world carried out: {outcome.message}")
            seen = perceived(i, problem)
            if seen is None:
                continue
            missing = sorted(a for a in sim.atoms() if atom_predicate(a) in names and a not in seen)
            if missing:
                raise _Contradiction(i, f"after {action} the model predicts {' '.join(missing)}, which the world did not show")
        if not sim.goal_holds():
            raise _Contradiction(len(trace.actions), "the task's goal does not hold in the model after the plan: "
                                 + " ".join(sim.unsatisfied_goals()))
    except _Contradiction as c:
        return TraceVerdict(trace.task_id, False, c.step, c.message)
    except PDDLError as exc:
        # The stored problem names what the domain no longer declares (grounding reads
        # it before the simulation does): the version does not explain the trace.
        return TraceVerdict(trace.task_id, False, 0, f"the task's problem does not fit this domain: {exc.message}")
    return TraceVerdict(trace.task_id, True, None, f"{len(trace.actions)} actions replayed, goal holds")


def check_traces(model: WorldModel, traces: Iterable[Trace], sandbox=None) -> list[TraceVerdict]:
    """:func:`check_trace` for each of ``traces``."""
    return [check_trace(model, t, sandbox) for t in traces]


class _Contradiction(Exception):
    def __init__(self, step: int, message: str) -> None:
        super().__init__(message)
        self.step, self.message = step, message
