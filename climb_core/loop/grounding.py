"""Grounding: from a perceived continuous state to the world model's atoms.

Grounding functions are model-written code, so they run only in the sandbox
(``climb_core.sandbox``), the whole state in one call. They get the full perceived
state with ``yaw`` and ``tilt`` added to every object
(:func:`climb_core.loop.prompt_state.grounding_state`), so that every key the prompts' compact
state shows is a key they can read.
"""

from __future__ import annotations

import itertools
from typing import Any, Iterable, Mapping

from climb_core.pddl.checks import SExpr, Token, read_sexpr
from climb_core.pddl.parsing import parse_problem
from climb_core.loop.prompt_state import grounding_state
from climb_core.types import Predicate


def grounding_calls(domain: str, problem: str, predicates: Iterable[Predicate]) -> dict[str, list[tuple[str, ...]]]:
    """Every object tuple each predicate is to be evaluated on, by its parameters' types.

    The predicate need not be in the domain yet (a predicate update invents it before
    the repair writes it in); a type the problem does not know ranges over every object.
    """
    up_problem = parse_problem(domain, problem)
    types = {t.name: t for t in up_problem.user_types}
    everything = [o.name for o in up_problem.all_objects]
    calls = {}
    for pred in predicates:
        pools = [[o.name for o in up_problem.objects(types[p.type])] if p.type in types else everything
                 for p in pred.parameters]
        calls[pred.name] = [tuple(c) for c in itertools.product(*pools)]
    return calls


def atom(pred: str, args: Iterable[str]) -> str:
    """``(on b1 b2)``."""
    return f"({' '.join([pred, *args])})"


def atom_predicate(text: str) -> str:
    """The predicate name of an atom's text."""
    return text.strip("() ").split()[0]


class Grounder:
    """Evaluates a world model's grounding functions on perceived states."""

    def __init__(self, sandbox) -> None:
        self.sandbox = sandbox

    def atoms(self, domain: str, problem: str, predicates: Iterable[Predicate], state: Mapping[str, Any]) -> tuple[frozenset[str], dict[str, str]]:
        """The atoms that hold in ``state`` by the grounded predicates, and each
        predicate's error (a message) where its function failed."""
        grounded = [p for p in predicates if p.grounding]
        calls = grounding_calls(domain, problem, grounded)
        result = self.sandbox.evaluate({p.name: p.grounding for p in grounded if p.name in calls}, grounding_state(state), calls)
        atoms = frozenset(atom(pred, args) for (pred, args), value in result.values.items() if value)
        errors = {name: _describe(err) for name, err in result.errors.items()}
        return atoms, errors

    def test(self, domain: str, problem: str, predicates: Iterable[Predicate], sources: Mapping[str, str],
             state: Mapping[str, Any], library: Mapping[str, str] | None = None) -> dict[str, str]:
        """Run new grounding functions once on ``state``; their errors, by predicate.

        ``library`` holds the model's existing grounding functions (predicate -> source),
        which the new ones may call by name (``handempty`` written with ``holding``); they
        are not evaluated themselves, and a new source replaces an existing one.
        """
        preds = [p for p in predicates if p.name in sources]
        calls = grounding_calls(domain, problem, preds)
        functions = {**{n: s for n, s in (library or {}).items() if s}, **sources}
        result = self.sandbox.evaluate(functions, grounding_state(state), {n: calls.get(n, []) for n in sources})
        return {name: _describe(err) for name, err in result.errors.items() if name in sources}


def _describe(err) -> str:
    line = f" (line {err.line})" if getattr(err, "line", None) else ""
    return f"{err.kind} error{line}: {err.message}"


def _text(expr) -> str:
    if isinstance(expr, SExpr):
        return "(" + " ".join(_text(e) for e in expr) + ")"
    return str(expr)


def rebase_init(problem: str, perceived: Iterable[str], grounded: Iterable[str]) -> str:
    """``problem`` with its ``:init`` set to the perceived atoms of the grounded
    predicates, keeping what it says of predicates that have no grounding function.

    This is how a repaired problem starts from the world as it is now, whatever the
    model wrote for those atoms.
    """
    grounded = set(grounded)
    tree = read_sexpr(problem, "problem")
    lines = []
    for section in tree[2:]:
        if isinstance(section, SExpr) and section and section[0] == ":init":
            kept = [_text(a) for a in section[1:] if not (isinstance(a, SExpr) and a and isinstance(a[0], Token) and str(a[0]) in grounded)]
            init = sorted(set(kept) | set(perceived))
            lines.append("  (:init\n    " + "\n    ".join(init) + ")" if init else "  (:init)")
        else:
            lines.append("  " + _text(section))
    return f"(define {_text(tree[1])}\n" + "\n".join(lines) + ")\n"
