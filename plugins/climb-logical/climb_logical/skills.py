"""Skill libraries of the logical worlds.

Logical worlds simulate every action themselves, so these libraries only say what the
language model reads: each skill's signature and docstring. ``implementation`` is
always ``None``.
"""

from __future__ import annotations

import keyword
from typing import Any

import attrs

from climb_core.errors import ClimbError
from climb_core.types import Skill, SkillParameter
from climb_logical import blocksworld, grippers, heavy
from climb_logical.generated import join_words


class _SimulatedSkills:
    """Shared by every library here: the environment carries the skills out."""

    def implementation(self, name: str) -> None:
        """``None``: the logical environment simulates skill ``name`` itself."""
        return None


@attrs.define
class BlocksworldSkills(_SimulatedSkills):
    """The one-handed arm of blocksworld: pickup, putdown, stack, unstack."""

    name = "blocksworld"

    def skills(self) -> tuple[Skill, ...]:
        """The four blocksworld skills."""
        return blocksworld.SKILLS


@attrs.define
class GrippersSkills(_SimulatedSkills):
    """Two-gripper robots that move between rooms: move, pick, drop."""

    name = "grippers"

    def skills(self) -> tuple[Skill, ...]:
        """The three grippers skills."""
        return grippers.SKILLS


@attrs.define
class HeavySkills(_SimulatedSkills):
    """Packing items into a box: pack_first, pack_on."""

    name = "heavy"

    def skills(self) -> tuple[Skill, ...]:
        """The two heavy skills."""
        return heavy.SKILLS


def python_name(pddl_name: str) -> str:
    """A PDDL name as a Python identifier: ``?from`` -> ``from_``, ``pick-up`` -> ``pick_up``.

    Skills are shown to the language model as Python signatures, which must parse.
    """
    name = pddl_name.lstrip("?").replace("-", "_")
    if not name.isidentifier():
        name = "_" + "".join(c if c.isalnum() or c == "_" else "_" for c in name)
    return name + "_" if keyword.iskeyword(name) else name


@attrs.define
class PddlActionSkills(_SimulatedSkills):
    """Skills derived from any PDDL domain's actions, one skill per action.

    :param suite: the composed task suite (compose passes it); its ground-truth domain
        is read.
    :param domain: domain PDDL to read instead of the suite's.
    :param conditions: also write each action's preconditions and effects into its
        docstring. Off by default: that would hand the language model the ground truth
        it is meant to learn.
    """

    suite: Any = None
    domain: str | None = None
    conditions: bool = False

    _skills: tuple[Skill, ...] | None = attrs.field(default=None, init=False, repr=False)

    name = "pddl-actions"

    def __attrs_post_init__(self) -> None:
        if self.domain is None:
            self.domain = getattr(self.suite, "ground_truth_domain", None)
        if not self.domain:
            raise ClimbError(
                "skill library 'pddl-actions' has no PDDL domain to derive skills from"
                + ("" if self.suite is None else f": suite {getattr(self.suite, 'name', self.suite)!r} has none"),
                hint="compose it with a task suite that has a ground-truth domain (e.g. pddl-folder), "
                "or pass domain=<PDDL text>",
            )

    def skills(self) -> tuple[Skill, ...]:
        """One skill per domain action, read with unified-planning on first use."""
        if self._skills is None:
            actions = _domain_actions(self.domain)
            static = _static_unary(actions)
            self._skills = tuple(_skill(action, self.conditions, static) for action in actions)
        return self._skills


def _domain_actions(domain: str):
    """The actions of ``domain`` as unified-planning objects; PDDL errors name the line."""
    from climb_core.pddl.parsing import parse_domain

    return parse_domain(domain).actions  # a located PDDLError for a domain that does not parse


def _static_unary(actions) -> frozenset[str]:
    """Names of the one-argument predicates no action changes: in an untyped domain these
    are its types (``(ball ?b)``, ``(room ?r)``)."""
    changed = {e.fluent.fluent().name for a in actions for e in a.effects}
    used = {c.fluent().name for a in actions for c in _conjuncts(a.preconditions)
            if c.is_fluent_exp() and len(c.args) == 1}
    return frozenset(used - changed)


def _article(word: str) -> str:
    return ("an " if word[:1].lower() in "aeiou" else "a ") + word


def _skill(action, conditions: bool, static: frozenset[str] = frozenset()) -> Skill:
    """The skill the language model reads for one unified-planning action.

    Each parameter's type is the domain's (``a block``, not ``a object``); in an untyped
    domain it is the static one-argument precondition that names it (``(ball ?b)``). The
    docstring says which predicates the action changes, in the domain's own words, but
    never its preconditions (unless ``conditions``): those are what a world model learns.
    """
    from climb_core.pddl.parsing import fnode_to_pddl

    def type_of(param) -> str:
        if str(param.type) != "object":
            return str(param.type)
        for c in _conjuncts(action.preconditions):
            if c.is_fluent_exp() and c.fluent().name in static and len(c.args) == 1 \
                    and c.args[0].is_parameter_exp() and c.args[0].parameter().name == param.name:
                return c.fluent().name
        return "object"

    params = tuple(SkillParameter(python_name(p.name), type_of(p)) for p in action.parameters)
    described = join_words([f"{p.name} ({_article(p.type)})" for p in params])
    doc = f"Carry out the action {action.name}" + (f" on {described}." if params else ".")
    touched = list(dict.fromkeys(e.fluent.fluent().name for e in action.effects))
    if touched and not conditions:
        doc += f" It changes {join_words(touched)}."
    if conditions:
        pre = [fnode_to_pddl(c) for c in _conjuncts(action.preconditions)]
        adds = [fnode_to_pddl(e.fluent) for e in action.effects if e.value.is_true()]
        dels = [fnode_to_pddl(e.fluent) for e in action.effects if not e.value.is_true()]
        doc += "".join(
            f" {label}: {' '.join(atoms)}."
            for label, atoms in (("Requires", pre), ("Makes true", adds), ("Makes false", dels))
            if atoms
        )
    return Skill(python_name(action.name), params, doc)


def _conjuncts(conditions) -> list:
    """``conditions`` with every conjunction split into its parts, for a flat list."""
    out, pending = [], list(conditions)
    while pending:
        node = pending.pop(0)
        if node.is_and():
            pending[:0] = list(node.args)
        else:
            out.append(node)
    return out
