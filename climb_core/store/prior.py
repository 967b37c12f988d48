"""The stored world model as a library: the slice of it a task needs, and the union
kept in the store.

A world model learned over many tasks holds actions and predicates that a given task
never uses (a line task does not need the pyramid's bridge). Shown all of it, the
language model extends it rather than fitting it to the task. So domain generation is
shown :func:`relevant_slice` of the stored model, and what the task's model becomes is
merged back into the whole with :func:`merge_into`: the parts left out of the slice are
kept unchanged, so that the store still holds everything learned before.

Both functions are pure and deterministic: the same model and task give the same slice.
"""

from __future__ import annotations

import re
from typing import Iterable, Mapping

import attrs

from climb_core.pddl.checks import SExpr, _typed_list, read_sexpr
from climb_core.errors import PDDLError
from climb_core.types import Task, WorldModel, skill_key

__all__ = ["CONFIRMED", "RETIRED", "LeftOut", "acted_on", "confirmed", "left_out", "merge_into", "relevant_slice", "retired",
           "shelf"]

#: How many confirmations make a grounding function verified: it is kept as it is, and
#: the model is not asked to write it again, while its predicate's parameters stay the same.
CONFIRMED = 3

#: In how many tasks the domain must have mispredicted a predicate whose grounding
#: function was verified before the predicate is retired from the slices of tasks that do
#: not name it. A misprediction that recurs in another task is bookkeeping the domain
#: cannot keep (a "free spot" beside a block, which a bystander's move changes and which
#: STRIPS effects of these skills cannot say): a stored model that carries it fails again
#: where a lean one would not. A single one is often a missing precondition elsewhere
#: (a tower that fell because the model let the robot lift a loaded block), fixed in
#: that task, so one is not enough.
RETIRED = 2

#: The heads of PDDL expressions that are logic, not predicates.
_CONNECTIVES = frozenset({"and", "or", "not", "imply", "forall", "exists", "when", "="})


@attrs.frozen
class _Action:
    """One ``(:action ...)`` of a domain, with the predicates it reads and adds."""

    name: str
    expr: SExpr
    #: Predicates in its precondition, added by its effect, and used anywhere in it.
    pre: frozenset[str]
    adds: frozenset[str]
    uses: frozenset[str]


@attrs.frozen
class _Domain:
    """A domain read into its sections: the sections that are neither predicates nor
    actions (kept as they are), the predicate declarations by name, and the actions."""

    name: SExpr
    head: tuple[SExpr, ...]
    predicates: dict[str, SExpr]
    actions: tuple[_Action, ...]

    def text(self, predicates: Iterable[str], actions: Iterable[_Action], head: Iterable[SExpr] | None = None,
             declarations: Mapping[str, SExpr] | None = None) -> str:
        """The domain with only these predicates and actions (in this order); a
        predicate not declared here is declared as in ``declarations``."""
        known = {**(declarations or {}), **self.predicates}
        lines = [f"(define {_text(self.name)}"]
        lines += [f"  {_text(s)}" for s in (self.head if head is None else head)]
        lines.append("  (:predicates " + " ".join(_text(known[p]) for p in predicates) + ")")
        lines += [_action_text(a.expr) for a in actions]
        return "\n".join(lines) + ")\n"


def _action_text(expr: SExpr) -> str:
    """An action, its name on the first line and each ``:key value`` on its own."""
    head = f"  (:action {expr[1]}"
    rest = [f"    {expr[i]} {_text(expr[i + 1])}" for i in range(2, len(expr) - 1, 2)]
    return "\n".join([head, *rest]) + ")"


def _text(expr) -> str:
    return "(" + " ".join(_text(e) for e in expr) + ")" if isinstance(expr, SExpr) else str(expr)


def _mentioned(expr, out: set[str], positive: set[str] | None = None, negated: bool = False) -> None:
    """Collect the predicate names in ``expr`` into ``out``; with ``positive``, also the
    ones not under a ``not`` (an effect's adds)."""
    if not isinstance(expr, SExpr) or not expr:
        return
    head = str(expr[0]).lower() if not isinstance(expr[0], SExpr) else ""
    if head in _CONNECTIVES:
        if head == "when" and len(expr) == 3:  # a condition read, then an effect
            _mentioned(expr[1], out)
            _mentioned(expr[2], out, positive, negated)
            return
        for e in expr[1:]:
            _mentioned(e, out, positive, negated or head == "not")
        return
    if head and not head.startswith(("?", ":")):
        out.add(head)
        if positive is not None and not negated:
            positive.add(head)
        return
    for e in expr:  # a variable list, a typed list: nothing to add, but look inside
        _mentioned(e, out, positive, negated)


def _strip(expr, names: frozenset[str]):
    """``expr`` without its literals of the predicates ``names`` (an atom, or its ``not``):
    what an action's precondition or effect says once those predicates are retired."""
    if not isinstance(expr, SExpr) or not expr or isinstance(expr[0], SExpr):
        return expr
    head = str(expr[0]).lower()
    if head == "not" and len(expr) == 2 and isinstance(expr[1], SExpr) and expr[1] and str(expr[1][0]).lower() in names:
        return None
    if head in names:
        return None
    if head not in _CONNECTIVES or head in ("=",):
        return expr
    out = SExpr([expr[0]])
    out.line = expr.line
    for i, e in enumerate(expr[1:], start=1):
        # forall/exists keep their variable list; when keeps both parts, an empty one as (and)
        if head in ("forall", "exists") and i == 1:
            out.append(e)
            continue
        kept = _strip(e, names)
        if kept is None and head == "not":
            return None  # nothing left to negate: the literal goes, not its truth
        if kept is None and head in ("when", "imply", "forall", "exists"):
            kept = SExpr(["and"])
        if kept is not None:
            out.append(kept)
    if head in ("and", "or") and len(expr) > 1 and len(out) == 1:
        return None  # every part was struck: nothing is left to say
    return out


def _without(action: _Action, names: frozenset[str]) -> _Action:
    """``action`` with the predicates ``names`` struck from its precondition and effect."""
    if not (action.uses & names):
        return action
    expr = SExpr(action.expr[:2])
    expr.line = action.expr.line
    for i in range(2, len(action.expr) - 1, 2):
        key, value = action.expr[i], action.expr[i + 1]
        if str(key).lower() in (":precondition", ":effect"):
            value = _strip(value, names)
            if value is None:
                value = SExpr(["and"])
        expr += [key, value]
    return _Action(action.name, expr, action.pre - names, action.adds - names, action.uses - names)


def acted_on(domain: str) -> frozenset[str] | None:
    """The predicates some action of ``domain`` reads or changes (lower case), or
    ``None`` when the domain does not read."""
    try:
        return frozenset().union(*(a.uses for a in _read(domain).actions))
    except PDDLError:
        return None


def shelf(model: WorldModel) -> frozenset[str]:
    """The predicates of ``model`` on the shelf: no action reads or changes them, and
    they are carried for the library, not as part of the model's dynamics: retired
    (:func:`retired`), or declared so that another predicate's grounding function can
    call theirs. The domain predicts nothing of how they change, so neither execution
    nor trace replay compares them with the world. (A predicate the model declared
    itself and no action mentions is not on the shelf: the model believes it stays as
    it is, and a world that changes it has something to teach.)"""
    acted = acted_on(model.domain)
    if acted is None:
        return frozenset()
    called = set().union(*_called(model).values())
    off = {n.lower() for n in retired(model)}
    return frozenset(p.name for p in model.predicates
                     if p.name.lower() not in acted and (p.name.lower() in called or p.name.lower() in off))


def retired(model: WorldModel) -> frozenset[str]:
    """The predicates of ``model`` the domain mispredicted in at least :data:`RETIRED`
    tasks while their grounding function was verified (``model.mispredicted``)."""
    return frozenset(p.name for p in model.predicates if model.mispredicted.get(p.name, 0) >= RETIRED)


def _called(model: WorldModel) -> dict[str, frozenset[str]]:
    """Per predicate with a grounding function, the predicates whose functions its source
    calls by name (``movable`` written with ``behind``): they must come along with it."""
    from climb_core.sandbox.values import function_name

    names = {function_name(p.name): p.name.lower() for p in model.predicates if p.grounding}
    out = {}
    for p in model.predicates:
        if p.grounding:
            words = set(re.findall(r"\b([A-Za-z_][A-Za-z0-9_]*)\s*\(", p.grounding))
            out[p.name.lower()] = frozenset(names[w] for w in words if w in names and names[w] != p.name.lower())
    return out


def _read(domain: str) -> _Domain:
    tree = read_sexpr(domain, "domain")
    if len(tree) < 2 or str(tree[0]).lower() != "define":
        raise PDDLError("domain: expected (define (domain NAME) ...)")
    head, predicates, actions = [], {}, []
    for section in tree[2:]:
        if not isinstance(section, SExpr) or not section:
            continue
        kind = str(section[0]).lower()
        if kind == ":predicates":
            for p in section[1:]:
                if isinstance(p, SExpr) and p:
                    predicates[str(p[0]).lower()] = p
        elif kind == ":action" and len(section) > 1:
            fields = {str(section[i]).lower(): section[i + 1] for i in range(2, len(section) - 1, 2)}
            pre, adds, uses = set(), set(), set()
            _mentioned(fields.get(":precondition"), pre)
            _mentioned(fields.get(":effect"), uses, adds)
            actions.append(_Action(str(section[1]).lower(), section, frozenset(pre), frozenset(adds), frozenset(pre | uses)))
        else:
            head.append(section)
    return _Domain(tree[1], tuple(head), predicates, tuple(actions))


def _words(text: str) -> list[str]:
    return re.findall(r"[a-z0-9]+", text.lower())


def _named(name: str, words: list[str]) -> bool:
    """Whether ``name`` (``on-two``, ``place_behind``) is spelled out in ``words`` as its
    words in a row (``on two``, ``place behind``)."""
    phrase = _words(name)
    n = len(phrase)
    return bool(phrase) and any(words[i:i + n] == phrase for i in range(len(words) - n + 1))


def _goal_predicates(task: Task) -> set[str]:
    """The relations a world states the task's goal in (``task.goal["relations"]``, the
    goal the text says in words), as :func:`skill_key` spellings."""
    relations = task.goal.get("relations") if isinstance(task.goal, Mapping) else None
    out = set()
    for rel in relations or ():
        if isinstance(rel, (list, tuple)) and rel and isinstance(rel[0], str):
            out.add(skill_key(rel[0]))
    return out


def relevant_slice(model: WorldModel, task: Task) -> WorldModel:
    """The part of the stored ``model`` that ``task`` needs: what domain generation is shown.

    The rule, deterministic and erring on the side of keeping:

    1. *Named* predicates: those the task's text spells out (``right-of`` in "b2 directly
       right of b1": the name's words in a row, whatever its ``-``/``_`` spelling) or the
       task's goal relations name (``task.goal["relations"]``, where a world gives them).
       Named actions: those the text spells out. Descriptions are not matched: their
       words ("block", "table") name nearly every task.
    2. Every *basic* action is kept: one whose effects add only predicates that some
       action's precondition reads (pickup, putdown, stack, unstack: what the others
       need to reach their preconditions). An action that adds a predicate no
       precondition reads (``on-two``, ``behind``: a relation that is only ever a goal)
       is *specialised*: it is kept when it is named or such a predicate of it is named
       (a named ``ontable`` keeps no placement: the basic actions reach it).
    3. Backward closure: a left-out action that adds a predicate a kept action's
       precondition reads (or a named one) and no kept action adds is kept too, until
       nothing changes.
    4. The predicates kept are the named ones and every one a kept action uses, and
       those whose grounding functions the kept ones' functions call (declared, so that
       the function is there to be called; no kept action need use them).
    5. *Retired* predicates (:func:`retired`: the domain mispredicted them although their
       grounding function was right) that the task does not name are struck from the
       kept actions' preconditions and effects and left out, so that the task starts from
       the leaner model; the prompt says so, and the model may write one back.

    A domain that does not read, or a slice that would leave nothing out, gives
    ``model`` itself. The slice keeps the model's version and task, and each kept
    predicate's grounding function.
    """
    try:
        domain = _read(model.domain)
    except PDDLError:
        return model
    if not domain.actions:
        return model
    words = _words(task.text)
    goal = _goal_predicates(task)
    named = {p for p in domain.predicates if _named(p, words) or skill_key(p) in goal}
    read_somewhere = set().union(*(a.pre for a in domain.actions))
    kept = {a.name for a in domain.actions
            if a.adds <= read_somewhere or _named(a.name, words) or (a.adds - read_somewhere) & named}
    while True:
        chosen = [a for a in domain.actions if a.name in kept]
        needed = named | set().union(*(a.pre for a in chosen))
        unmet = needed - set().union(*(a.adds for a in chosen))
        more = {a.name for a in domain.actions if a.name not in kept and a.adds & unmet}
        if not more:
            break
        kept |= more
    chosen = [a for a in domain.actions if a.name in kept]
    struck = frozenset(p for p in retired(model) if p.lower() in domain.predicates and p.lower() not in named)
    chosen = [_without(a, struck) for a in chosen]
    used = named | set().union(*(a.uses for a in chosen))
    calls, todo = _called(model), list(used)
    while todo:  # the functions the kept functions call, and theirs
        for p in calls.get(todo.pop(), ()):
            if p not in used and p in domain.predicates:
                used.add(p)
                todo.append(p)
    predicates = [p for p in domain.predicates if p in used]
    if len(chosen) == len(domain.actions) and len(predicates) == len(domain.predicates):
        return model
    return attrs.evolve(model, domain=domain.text(predicates, chosen),
                        predicates=tuple(p for p in model.predicates if p.name.lower() in used))


def confirmed(model: WorldModel) -> frozenset[str]:
    """The predicates of ``model`` whose grounding function is verified: confirmed in
    execution at least :data:`CONFIRMED` times (``model.confirmations``)."""
    return frozenset(p.name for p in model.predicates if p.grounding and model.confirmations.get(p.name, 0) >= CONFIRMED)


@attrs.frozen
class LeftOut:
    """What a slice left out of the whole model: action and predicate names, and the
    predicates it retired (struck from the actions it kept, see :func:`relevant_slice`)."""

    actions: tuple[str, ...] = ()
    predicates: tuple[str, ...] = ()
    retired: tuple[str, ...] = ()

    def __bool__(self) -> bool:
        return bool(self.actions or self.predicates or self.retired)

    def __str__(self) -> str:
        parts = []
        if self.actions:
            parts.append("actions " + ", ".join(self.actions))
        if self.predicates:
            parts.append("predicates " + ", ".join(self.predicates))
        if self.retired:
            parts.append("predicates " + ", ".join(self.retired) + " (retired: the domain mispredicted them in an earlier "
                         "task although their grounding was right, so the actions shown no longer use them)")
        return "; ".join(parts) or "nothing"


def left_out(whole: WorldModel, part: WorldModel) -> LeftOut:
    """The actions and predicates of ``whole`` that ``part`` (a slice of it) does not
    have, the retired predicates (:func:`retired`) apart."""
    if part.domain == whole.domain:
        return LeftOut()
    try:
        w, p = _read(whole.domain), _read(part.domain)
    except PDDLError:
        return LeftOut()
    have = {a.name for a in p.actions}
    gone = [n for n in w.predicates if n not in p.predicates]
    off = {n.lower() for n in retired(whole)}
    return LeftOut(tuple(a.name for a in w.actions if a.name not in have),
                   tuple(n for n in gone if n not in off), tuple(n for n in gone if n in off))


def merge_into(whole: WorldModel, part: WorldModel, written: WorldModel) -> WorldModel:
    """The union kept in the store: ``written`` (the model the task ended with, grown
    from the slice ``part`` of ``whole``) with what the slice left out of ``whole``.

    The actions and predicates ``written`` has are its own (changed or added ones
    replace or extend the stored ones; the slice's parts it removed stay removed). The
    actions the slice left out come back unchanged, with the predicate declarations,
    grounding functions and types they need, and the left-out predicates too. The
    result has ``written``'s version and task (the store numbers it when saved). The
    retired predicates that ``written`` did not write back are kept as declarations,
    with their grounding functions, and struck from the left-out actions too, so that
    the union's actions agree on what the domain keeps track of.

    :raises PDDLError: the union is not a domain that parses (say ``written`` changed
        the arity of a predicate a left-out action uses); the caller keeps ``written``.
    """
    missing = left_out(whole, part)
    if not missing:
        return written
    from climb_core.pddl.parsing import check_domain

    w, n = _read(whole.domain), _read(written.domain)
    have_actions = {a.name for a in n.actions}
    off = frozenset(r for r in missing.retired if r not in n.predicates)
    back = [_without(a, off) for a in w.actions if a.name in missing.actions and a.name not in have_actions]
    wanted = set(missing.predicates).union(off, *(a.uses for a in back))
    back_predicates = [p for p in w.predicates if p in wanted and p not in n.predicates]
    head = list(n.head)
    old_types = next((s for s in w.head if str(s[0]).lower() == ":types"), None)
    if old_types is not None:
        at = next((i for i, s in enumerate(head) if str(s[0]).lower() == ":types"), None)
        new_types = head[at] if at is not None else SExpr([":types"])
        known = {str(t).lower() for t in new_types[1:] if str(t) != "-" and not isinstance(t, SExpr)}
        extra = [(name, parent) for name, parent in _typed_list(old_types[1:]) if name.lower() not in known]
        if extra:
            merged = SExpr(list(new_types) + [tok for name, parent in extra for tok in (name, "-", parent)])
            if at is None:
                head.append(merged)
            else:
                head[at] = merged
    domain = n.text([*n.predicates, *back_predicates], [*n.actions, *back], head, w.predicates)
    check_domain(domain)
    by_name = {p.name.lower(): p for p in whole.predicates}
    added = tuple(by_name[p] for p in back_predicates if p in by_name)
    return attrs.evolve(written, domain=domain, predicates=(*written.predicates, *added))
