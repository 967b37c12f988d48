"""PDDL through unified-planning: parsing with located errors, plans, and simulation.

unified-planning is imported inside the functions that need it, so that importing the
core (and starting ``climb-cli``) stays fast.
"""

from __future__ import annotations

import functools
import re
from typing import TYPE_CHECKING, Iterable

from climb_core.errors import PDDLError
from climb_core.types import ExecutionOutcome, GroundAction, Plan, skill_key

if TYPE_CHECKING:  # pragma: no cover
    import unified_planning.model as upm

_REQUIREMENTS = re.compile(r"\(\s*:requirements\b([^)]*)\)", re.IGNORECASE)
_COMMENT = re.compile(r";[^\n]*")


def strip_comments(text: str) -> str:
    """PDDL text without ``;`` comments (line numbers are kept)."""
    return _COMMENT.sub("", text)


def requirements(domain: str) -> frozenset[str]:
    """The ``:requirements`` flags a domain declares, lower case with the colon.

    A domain that declares none is STRIPS (the PDDL default).
    """
    match = _REQUIREMENTS.search(strip_comments(domain))
    if not match:
        return frozenset({":strips"})
    return frozenset(flag.lower() for flag in match.group(1).split())


def _environment():
    from unified_planning.shortcuts import get_environment

    env = get_environment()
    # UP prints an engine's credits on every use and refuses a name used twice (an
    # action and an object both called "a"): neither helps a model-written domain.
    env.credits_stream = None
    env.error_used_name = False
    return env


_LINE_COL = re.compile(r"line:?\s*(\d+)(?:,\s*col:?\s*(\d+))?", re.IGNORECASE)


def _located(exc: Exception, which: str, text: str) -> PDDLError:
    message = str(exc) or type(exc).__name__
    line = getattr(exc, "lineno", None)
    match = _LINE_COL.search(message)
    if match:
        line = int(match.group(1))
    offending = ""
    if line and 0 < line <= len(text.splitlines()):
        offending = text.splitlines()[line - 1].strip()
        if len(offending) > 160:  # the message goes back to the model: not a whole huge line
            offending = offending[:157] + "..."
    where = f" at line {line}" if line else ""
    shown = f": {offending!r}" if offending else ""
    return PDDLError(
        f"the {which} PDDL does not parse{where}{shown}: {message}",
        line=line,
        text=offending,
        hint=f"fix the {which} PDDL; unified-planning's PDDL reader is the judge",
    )


@functools.lru_cache(maxsize=64)
def parse_domain(domain: str) -> "upm.Problem":
    """The unified-planning problem of a domain alone (no objects, no init), parsed once
    per text; raises :class:`PDDLError` with the line at fault. Must not be changed."""
    from unified_planning.io import PDDLReader

    try:
        return PDDLReader(environment=_environment()).parse_problem_string(domain, None)
    except Exception as exc:
        raise _located(exc, "domain", domain) from exc


def check_domain(domain: str) -> None:
    """Raise :class:`PDDLError` (with the line) if ``domain`` does not parse on its own."""
    parse_domain(domain)


@functools.lru_cache(maxsize=64)
def parse_problem(domain: str, problem: str) -> "upm.Problem":
    """The unified-planning problem of a domain and a problem, parsed once per text pair.

    Raises :class:`PDDLError` saying which file and line is at fault. The result is
    shared between callers and must not be changed.
    """
    from unified_planning.io import PDDLReader

    # The domain alone first, so an error is blamed on the right file; that parse is
    # cached, so the many problems of one domain pay for it once.
    parse_domain(domain)
    try:
        return PDDLReader(environment=_environment()).parse_problem_string(domain, problem)
    except Exception as exc:
        raise _located(exc, "problem", problem) from exc


def objects_of(problem: "upm.Problem") -> list[tuple[str, str]]:
    """``(name, type)`` of every object of a parsed problem."""
    return [(o.name, str(o.type)) for o in problem.all_objects]


def fnode_to_pddl(node) -> str:
    """A unified-planning expression as PDDL text: ``(on b1 b2)``, ``(not (clear b3))``."""
    if node.is_fluent_exp():
        args = " ".join(str(a) for a in node.args)
        return f"({node.fluent().name}{' ' + args if args else ''})"
    if node.is_not():
        return f"(not {fnode_to_pddl(node.arg(0))})"
    if node.is_and() or node.is_or():
        op = "and" if node.is_and() else "or"
        return f"({op} {' '.join(fnode_to_pddl(a) for a in node.args)})"
    if node.is_equals():
        return f"(= {' '.join(str(a) for a in node.args)})"
    if node.is_object_exp() or node.is_parameter_exp():
        return str(node)
    return str(node)


def from_up_plan(up_plan) -> Plan:
    """Our plan value from a unified-planning ``SequentialPlan``."""
    return Plan(
        tuple(
            GroundAction(ai.action.name, tuple(str(p) for p in ai.actual_parameters))
            for ai in up_plan.actions
        )
    )


def ground(problem: "upm.Problem", action: GroundAction):
    """The unified-planning ``ActionInstance`` of ``action``, or a :class:`PDDLError`
    saying which name or arity does not match."""
    from unified_planning.plans import ActionInstance

    # Skills are Python identifiers (pick_up) where PDDL names often use hyphens (pick-up).
    names = {skill_key(a.name): a for a in problem.actions}
    up_action = names.get(skill_key(action.name))
    if up_action is None:
        raise PDDLError(
            f"action {action} names no action of the domain; actions are {', '.join(sorted(names))}"
        )
    if len(up_action.parameters) != len(action.args):
        raise PDDLError(
            f"action {action} has {len(action.args)} arguments but {up_action.name} takes "
            f"{len(up_action.parameters)} ({' '.join('?' + p.name for p in up_action.parameters)})"
        )
    objects = {o.name.lower(): o for o in problem.all_objects}
    params = []
    for arg, param in zip(action.args, up_action.parameters):
        obj = objects.get(arg.lower())
        if obj is None:
            raise PDDLError(f"action {action} names object {arg!r}, which the problem does not declare")
        if not param.type.is_compatible(obj.type):
            raise PDDLError(f"action {action}: object {arg!r} is a {obj.type}, but ?{param.name} is a {param.type}")
        params.append(problem.environment.expression_manager.ObjectExp(obj))
    return ActionInstance(up_action, tuple(params))


def to_up_plan(problem: "upm.Problem", plan: Plan):
    """A unified-planning ``SequentialPlan`` of ``plan`` over ``problem``."""
    from unified_planning.plans import SequentialPlan

    return SequentialPlan([ground(problem, a) for a in plan.actions])


@functools.lru_cache(maxsize=32)
def _simulator(domain: str, problem: str):
    """unified-planning's simulator of a parsed problem, shared: it keeps no state of its
    own (states are values), and building one grounds every action anew, so the world,
    the validator and the loop's predictions of one task use the same."""
    from unified_planning.engines.sequential_simulator import UPSequentialSimulator

    try:
        return UPSequentialSimulator(parse_problem(domain, problem), error_on_failed_checks=False)
    except Exception as exc:  # pragma: no cover - UP refuses exotic problems
        raise PDDLError(f"unified-planning cannot simulate this problem: {exc}") from exc


class Simulation:
    """A logical state advanced action by action under a domain's semantics.

    Used by the logical worlds (the ground truth), by the validator, and by the CLIMB
    loop to predict what its world model expects after each step.
    """

    def __init__(self, domain: str, problem: str) -> None:
        self.problem = parse_problem(domain, problem)
        self._sim = _simulator(domain, problem)
        self.state = self._sim.get_initial_state()

    def apply(self, action: GroundAction) -> ExecutionOutcome:
        """Apply ``action``; when it is not applicable, say which conditions fail and
        leave the state as it was."""
        try:
            instance = ground(self.problem, action)
        except PDDLError as exc:
            return ExecutionOutcome(False, exc.message)
        unsatisfied, reason = self._sim.get_unsatisfied_conditions(self.state, instance)
        if unsatisfied or reason is not None:
            conds = tuple(fnode_to_pddl(c) for c in unsatisfied)
            why = ", ".join(conds) if conds else str(reason)
            return ExecutionOutcome(False, f"action {action} is not applicable: {why} did not hold", conds)
        new_state = self._sim.apply(self.state, instance)
        if new_state is None:  # pragma: no cover - conflicting effects
            return ExecutionOutcome(False, f"action {action} has conflicting effects in this state")
        self.state = new_state
        return ExecutionOutcome(True)

    def atoms(self) -> frozenset[str]:
        """Every ground atom true in the current state, as PDDL text."""
        return true_atoms(self.problem, self.state)

    def goal_holds(self) -> bool:
        """Whether the problem's goal holds now."""
        return not self._sim.get_unsatisfied_goals(self.state, early_termination=True)

    def unsatisfied_goals(self) -> tuple[str, ...]:
        """The goal conditions that do not hold now, conjunctions split into their parts."""
        from unified_planning.model.walkers import StateEvaluator

        evaluator = StateEvaluator(self.problem)
        out = []
        pending = list(self.problem.goals)
        while pending:
            goal = pending.pop(0)
            if goal.is_and():
                pending[:0] = list(goal.args)
            elif not evaluator.evaluate(goal, self.state).bool_constant_value():
                out.append(fnode_to_pddl(goal))
        return tuple(out)


def _groundings(problem: "upm.Problem", fluent) -> Iterable[tuple]:
    import itertools

    pools = [list(problem.objects(p.type)) for p in fluent.signature]
    return itertools.product(*pools)


def true_atoms(problem: "upm.Problem", state) -> frozenset[str]:
    """The boolean atoms true in ``state``, as PDDL text."""
    fast = _true_atoms_from_values(problem, state)
    if fast is not None:
        return fast
    em = problem.environment.expression_manager
    atoms = set()
    for fluent in problem.fluents:
        if not fluent.type.is_bool_type():
            continue
        for objs in _groundings(problem, fluent):
            node = em.FluentExp(fluent, [em.ObjectExp(o) for o in objs])
            if state.get_value(node).bool_constant_value():
                atoms.add(f"({' '.join([fluent.name, *(o.name for o in objs)])})")
    return frozenset(atoms)


def _true_atoms_from_values(problem: "upm.Problem", state) -> frozenset[str] | None:
    """The true atoms read from the values a unified-planning state stores.

    Asking every grounding of every fluent costs the square of the objects for binary
    predicates, after every action; a ``UPState`` keeps its values as a chain of
    changes over the initial state, which is read here directly. ``None`` when the
    state is of another kind or some boolean fluent defaults to true (then the stored
    values do not list every true atom).
    """
    if not hasattr(state, "_values") or not hasattr(state, "_father"):
        return None
    for fluent, default in problem.fluents_defaults.items():
        if fluent.type.is_bool_type() and default.is_true():
            return None
    seen: dict = {}
    node = state
    while node is not None:
        for key, value in node._values.items():
            seen.setdefault(key, value)
        node = node._father
    atoms = set()
    for key, value in seen.items():
        if value.is_bool_constant() and value.bool_constant_value():
            args = " ".join(str(a) for a in key.args)
            atoms.add(f"({key.fluent().name}{' ' + args if args else ''})")
    return frozenset(atoms)
