"""Why a problem has no plan, said so that plan repair can act on it.

When the planner proves a problem unsolvable, the model is told which goal atoms can
never hold and what stands in their way. The analysis is *relaxed reachability* (the
delete relaxation): from the initial state, every grounded action whose preconditions
can hold is applied with its add effects only, until nothing new is added. A goal atom
this never adds can never hold in the real problem either, and the actions that could
add it name the preconditions that never become true.

The relaxation over-approximates what can happen, so what it calls unreachable is
unreachable: negative preconditions count as satisfiable (except a negated atom that is
true at the start and that no applicable action deletes: it stays true), a condition
other than an atom, a negated atom or an equality (``or``, ``exists``, a comparison)
counts as satisfiable, and a conditional effect counts as if its condition held. When
every goal atom is reachable so, the goal is lost through delete effects or negative
preconditions, and the diagnosis says that instead.

It is bounded (:data:`MAX_GROUND_ACTIONS`) and never raises: a problem it cannot read
gives ``None``, one too big to ground a diagnosis that says it was skipped.
"""

from __future__ import annotations

import itertools
import math
import re
from collections import defaultdict
import attrs

#: Most grounded actions the diagnosis builds; a bigger problem is not diagnosed.
MAX_GROUND_ACTIONS = 10000
#: Most items of a list the diagnosis prints (it goes into a prompt); the rest are counted.
MAX_LISTED = 8
#: Most actions named as able to add one unreachable goal atom.
MAX_ADDERS = 3
#: Passes that sharpen which atoms are never deleted (each pass keeps the analysis sound).
_PASSES = 4

_HEADING = "Why, ignoring delete effects"


@attrs.frozen
class Adder:
    """A grounded action that could add an unreachable goal atom, and its preconditions
    that never hold (``(reach b3)``, or ``(not (locked b3))`` for an atom never deleted)."""

    action: str
    missing: tuple[str, ...]


@attrs.frozen
class UnreachableGoal:
    """A goal atom that never holds, even ignoring delete effects.

    :param atom: the goal atom, ``(on b2 b3)``, or ``(not (locked b3))`` for a negated one.
    :param adders: the first :data:`MAX_ADDERS` actions that could add it (none: nothing can).
    :param adder_count: how many actions could add it in all.
    """

    atom: str
    adders: tuple[Adder, ...] = ()
    adder_count: int = 0


@attrs.frozen
class Diagnosis:
    """What relaxed reachability found about a problem the planner could not solve.

    :param goal_atoms: how many goal atoms (and negated atoms) were checked.
    :param unreachable: the goal atoms that never hold, sorted.
    :param never_added: atoms the unreachable goals wait on (through the actions that
        could add them, transitively) that are false at the start and that no action
        adds: what the domain or the initial state must change.
    :param never_deleted: negated preconditions in that chain whose atom holds at the
        start and that no applicable action deletes.
    :param skipped: why no analysis was made (too big), or ``""``.
    :param approximate: the domain has conditions the analysis takes as satisfiable.
    """

    goal_atoms: int = 0
    unreachable: tuple[UnreachableGoal, ...] = ()
    never_added: tuple[str, ...] = ()
    never_deleted: tuple[str, ...] = ()
    skipped: str = ""
    approximate: bool = False

    @property
    def all_reachable(self) -> bool:
        """Every goal atom holds in the relaxation: the goal is lost through deletes."""
        return not self.skipped and not self.unreachable

    def text(self) -> str:
        """The diagnosis in a few lines, for the plan repair prompt."""
        if self.skipped:
            return f"{_HEADING}: not analysed, {self.skipped}."
        if self.all_reachable:
            return (f"{_HEADING}: every goal atom ({self.goal_atoms}) can be reached if no action deleted anything, "
                    "so the goal is lost through delete effects or negative preconditions: the goal needs atoms that "
                    "exclude each other (the actions that add one delete another), or an action the plan needs has a "
                    "precondition that is deleted and never added back.")
        lines = [f"{_HEADING}: {len(self.unreachable)} of {self.goal_atoms} goal atom{'s' if self.goal_atoms != 1 else ''} "
                 "can never hold, even if no action deleted anything:"]
        for goal in self.unreachable[:MAX_LISTED]:
            lines.append(f"- {goal.atom}: {_adders_text(goal)}")
        lines.extend(_more(len(self.unreachable), "goal atoms"))
        if self.never_added:
            lines.append("These never hold, since the initial state lacks them and no action adds them: "
                         + _listed(self.never_added))
        if self.never_deleted:
            lines.append("These negated preconditions never hold, since the atom is true at the start and no "
                         "applicable action deletes it: " + _listed(self.never_deleted))
        if self.approximate:
            lines.append("(Conditions other than atoms, negated atoms and equalities were taken as satisfiable.)")
        return "\n".join(lines)


def _natural(text: str) -> tuple:
    """A sort key that puts ``(on b2 b3)`` before ``(on b10 b11)``: names read as a person counts."""
    return tuple(int(part) if part.isdigit() else part for part in re.split(r"(\d+)", text))


def _listed(items: tuple[str, ...]) -> str:
    shown = " ".join(items[:MAX_LISTED])
    return shown + (f" and {len(items) - MAX_LISTED} more" if len(items) > MAX_LISTED else "")


def _more(count: int, what: str) -> list[str]:
    return [f"- and {count - MAX_LISTED} more {what}"] if count > MAX_LISTED else []


def _adders_text(goal: UnreachableGoal) -> str:
    if goal.atom.startswith("(not "):
        return "the atom holds at the start and no applicable action deletes it"
    if not goal.adders:
        return "no action adds it"
    parts = [f"{a.action}, which needs {_listed(a.missing)}" for a in goal.adders]
    more = goal.adder_count - len(goal.adders)
    lead = "added only by" if goal.adder_count == 1 else "added by"
    return f"{lead} " + "; ".join(parts) + (f"; and {more} more actions" if more > 0 else "")


# --------------------------------------------------------------------------- reading the problem


class _Unsupported(Exception):
    """A feature the analysis cannot over-approximate soundly (it is then not made)."""


@attrs.frozen
class _Literal:
    """A precondition, goal or effect atom of a lifted action: the predicate and, per
    argument, a parameter index or an object name."""

    predicate: str
    args: tuple  # of int (parameter index) | str (object name)

    def ground(self, binding: tuple[str, ...]) -> str:
        names = [binding[a] if isinstance(a, int) else a for a in self.args]
        return f"({' '.join([self.predicate, *names])})"


def _term(node, params: dict) -> int | str:
    if node.is_parameter_exp():
        return params[node.parameter().name]
    if node.is_object_exp():
        return node.object().name
    raise _Unsupported(f"argument {node}")


def _literal(node, params: dict) -> _Literal:
    return _Literal(node.fluent().name, tuple(_term(a, params) for a in node.args))


@attrs.define
class _Conditions:
    """A condition split into what the analysis reads, in a lifted action or the goal."""

    positive: list = attrs.Factory(list)
    negative: list = attrs.Factory(list)
    equal: list = attrs.Factory(list)  # (left, right, must be equal)
    approximate: bool = False
    false: bool = False


def _split(node, params: dict, into: _Conditions) -> None:
    if node.is_and():
        for arg in node.args:
            _split(arg, params, into)
    elif node.is_fluent_exp() and node.fluent().type.is_bool_type():
        into.positive.append(_literal(node, params))
    elif node.is_not() and node.arg(0).is_fluent_exp() and node.arg(0).fluent().type.is_bool_type():
        into.negative.append(_literal(node.arg(0), params))
    elif node.is_equals() or (node.is_not() and node.arg(0).is_equals()):
        eq = node if node.is_equals() else node.arg(0)
        try:
            into.equal.append((_term(eq.arg(0), params), _term(eq.arg(1), params), node.is_equals()))
        except _Unsupported:
            into.approximate = True
    elif node.is_bool_constant():
        into.false = into.false or not node.bool_constant_value()
    else:  # or, exists, forall, implies, a comparison: satisfiable in the relaxation
        into.approximate = True


@attrs.define
class _GroundAction:
    name: str
    positive: tuple[str, ...]
    negative: tuple[str, ...]
    adds: tuple[str, ...]
    deletes: tuple[str, ...]


def _ground_actions(problem, cap: int) -> tuple[list[_GroundAction], bool] | str:
    """Every grounded action of ``problem``, and whether some condition was taken as
    satisfiable; or why the problem was not grounded (too big)."""
    lifted, approximate, total = [], False, 0
    for action in problem.actions:
        params = {p.name: i for i, p in enumerate(action.parameters)}
        pre = _Conditions()
        for condition in action.preconditions:
            _split(condition, params, pre)
        adds, deletes = [], []
        for effect in action.effects:
            if not effect.fluent.fluent().type.is_bool_type():
                continue  # a numeric effect adds or deletes no atom
            if effect.forall or not effect.value.is_bool_constant():
                raise _Unsupported(f"effect {effect}")
            approximate = approximate or effect.is_conditional()
            (adds if effect.value.bool_constant_value() else deletes).append(_literal(effect.fluent, params))
        approximate = approximate or pre.approximate
        if pre.false:
            continue
        pools = [sorted((o.name for o in problem.objects(p.type)), key=_natural) for p in action.parameters]
        total += math.prod(len(p) for p in pools)
        if total > cap:
            return f"the problem grounds to more than {cap} actions"
        lifted.append((action.name, pools, pre, adds, deletes))

    grounded = []
    for name, pools, pre, adds, deletes in lifted:
        for binding in itertools.product(*pools):
            if any((_bound(a, binding) == _bound(b, binding)) != equal for a, b, equal in pre.equal):
                continue
            grounded.append(_GroundAction(
                f"({' '.join([name, *binding])})",
                tuple(l.ground(binding) for l in pre.positive), tuple(l.ground(binding) for l in pre.negative),
                tuple(l.ground(binding) for l in adds), tuple(l.ground(binding) for l in deletes)))
    return grounded, approximate


def _bound(term: int | str, binding: tuple[str, ...]) -> str:
    return binding[term] if isinstance(term, int) else term


def _initial_atoms(problem) -> frozenset[str]:
    for fluent, default in problem.fluents_defaults.items():
        if fluent.type.is_bool_type() and default.is_true():
            raise _Unsupported(f"{fluent.name} defaults to true")
    atoms = set()
    for node, value in problem.explicit_initial_values.items():
        if node.is_fluent_exp() and value.is_bool_constant() and value.bool_constant_value():
            atoms.add(_literal(node, {}).ground(()))
    return frozenset(atoms)


# --------------------------------------------------------------------------- the analysis


def _relaxed(actions: list[_GroundAction], init: frozenset[str], stuck: frozenset[str]) -> tuple[set[str], list[int]]:
    """The atoms reachable ignoring deletes, and the indices of the actions that apply on
    the way; an action with a negated precondition on a ``stuck`` atom never applies."""
    waiting = [len(set(a.positive)) for a in actions]
    needed_by = defaultdict(list)
    for i, a in enumerate(actions):
        for atom in set(a.positive):
            needed_by[atom].append(i)
    reached, applied = set(init), []
    ready = [i for i, n in enumerate(waiting) if n == 0]
    for atom in init:
        for i in needed_by[atom]:
            waiting[i] -= 1
            if waiting[i] == 0:
                ready.append(i)
    while ready:
        i = ready.pop()
        if any(atom in stuck for atom in actions[i].negative):
            continue
        applied.append(i)
        for atom in actions[i].adds:
            if atom not in reached:
                reached.add(atom)
                for j in needed_by[atom]:
                    waiting[j] -= 1
                    if waiting[j] == 0:
                        ready.append(j)
    return reached, applied


def _diagnose(domain: str, problem_text: str, cap: int) -> Diagnosis:
    from climb_core.pddl.parsing import parse_problem

    problem = parse_problem(domain, problem_text)
    goal = _Conditions()
    for node in problem.goals:
        _split(node, {}, goal)
    grounding = _ground_actions(problem, cap)
    if isinstance(grounding, str):
        return Diagnosis(len(goal.positive) + len(goal.negative), skipped=grounding)
    actions, approximate = grounding
    init = _initial_atoms(problem)

    # An atom true at the start that no action deletes stays true; sharpened pass by
    # pass with the actions that can apply (each set is sound, so any pass may stop).
    stuck = init - {atom for g in actions for atom in g.deletes}
    for _ in range(_PASSES):
        reached, applied = _relaxed(actions, init, stuck)
        sharper = init - {atom for i in applied for atom in actions[i].deletes}
        if sharper == stuck:
            break
        stuck = sharper
    else:  # out of passes: reach from the sharpest set found
        reached, applied = _relaxed(actions, init, stuck)

    adders = defaultdict(list)
    for i, a in enumerate(actions):
        for atom in a.adds:
            adders[atom].append(i)

    def missing(i: int) -> tuple[str, ...]:
        a = actions[i]
        return (tuple(sorted({p for p in a.positive if p not in reached}, key=_natural))
                + tuple(sorted({f"(not {n})" for n in a.negative if n in stuck}, key=_natural)))

    positive = sorted({l.ground(()) for l in goal.positive}, key=_natural)
    negative = sorted({l.ground(()) for l in goal.negative}, key=_natural)
    unreachable = [UnreachableGoal(f"(not {atom})") for atom in negative if atom in stuck]
    for atom in positive:
        if atom not in reached:
            shown = tuple(Adder(actions[i].name, missing(i)) for i in adders[atom][:MAX_ADDERS])
            unreachable.append(UnreachableGoal(atom, shown, len(adders[atom])))

    # What the unreachable goals wait on, followed back through every action that could
    # add them to the atoms nothing adds and the negated atoms nothing deletes.
    never_added, never_deleted = set(), set()
    seen, pending = set(), [atom for atom in positive if atom not in reached]
    while pending:
        atom = pending.pop()
        if atom in seen:
            continue
        seen.add(atom)
        if not adders[atom]:
            never_added.add(atom)
        for i in adders[atom]:
            for m in missing(i):
                if m.startswith("(not "):
                    never_deleted.add(m)
                else:
                    pending.append(m)
    never_added -= set(positive)  # a goal nothing adds is said on its own line already
    return Diagnosis(len(positive) + len(negative), tuple(sorted(unreachable, key=lambda g: _natural(g.atom))),
                     tuple(sorted(never_added, key=_natural)), tuple(sorted(never_deleted, key=_natural)),
                     approximate=approximate or goal.approximate)


def diagnose_unsolvable(domain: str, problem: str, *, max_ground_actions: int = MAX_GROUND_ACTIONS) -> Diagnosis | None:
    """Why ``problem`` over ``domain`` may have no plan, by relaxed reachability.

    :param max_ground_actions: most grounded actions built; past it the diagnosis says
        it was skipped.
    :returns: the :class:`Diagnosis` (its ``text()`` goes into the plan repair prompt),
        or ``None`` when the PDDL does not parse or uses what the analysis cannot read
        soundly (a universally quantified effect, a predicate true by default).
    """
    try:
        return _diagnose(domain, problem, max_ground_actions)
    # The diagnosis only adds to a failure message: whatever goes wrong in it must not
    # end the task, so every error gives "no diagnosis".
    except Exception:
        return None


