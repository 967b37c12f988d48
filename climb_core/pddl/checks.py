"""Checks on model-written PDDL, each problem said so that the model can fix it.

unified-planning is the final judge of syntax; before it, a light reading of the
s-expressions finds what its errors say less plainly: undeclared predicates, types and
objects, wrong arities, actions that are not skills of the robot, and objects the world
does not have. Every finding carries the file (domain or problem) and the line.
"""

from __future__ import annotations

from typing import Iterable, Sequence

import attrs

from climb_core.errors import PDDLError
from climb_core.types import Skill, skill_key


class Token(str):
    """A PDDL token that remembers its line."""

    line: int

    def __new__(cls, text: str, line: int) -> "Token":
        token = super().__new__(cls, text)
        token.line = line
        return token


class SExpr(list):
    """A parenthesised PDDL expression that remembers the line it opened on."""

    line: int = 0


@attrs.frozen
class Finding:
    """One problem with model-written PDDL."""

    file: str  # "domain" | "problem"
    line: int | None
    message: str

    def __str__(self) -> str:
        where = f"{self.file} line {self.line}" if self.line else self.file
        return f"{where}: {self.message}"


#: Deepest parenthesis nesting read. Real domains nest a dozen levels; the checks walk
#: expressions recursively, so a reply nested thousands deep is refused here, by line.
MAX_DEPTH = 100


#: Longest finding message: a finding quotes the model's text, which may be huge.
MAX_MESSAGE = 600


def _cut(text: str, limit: int = MAX_MESSAGE) -> str:
    return text if len(text) <= limit else text[: limit - 3] + "..."


def read_sexpr(text: str, file: str) -> SExpr:
    """Read PDDL text into nested lists; unbalanced parentheses, or nesting deeper than
    :data:`MAX_DEPTH`, are a :class:`PDDLError`."""
    stack: list[SExpr] = []
    top: SExpr | None = None
    line = 1
    i, n = 0, len(text)
    while i < n:
        ch = text[i]
        if ch == "\n":
            line += 1
            i += 1
        elif ch.isspace():
            i += 1
        elif ch == ";":
            while i < n and text[i] != "\n":
                i += 1
        elif ch == "(":
            expr = SExpr()
            expr.line = line
            if stack:
                stack[-1].append(expr)
            elif top is not None:
                raise PDDLError(f"{file} line {line}: text after the end of the definition (the closing parenthesis of line {top.line} ends it)", line=line)
            else:
                top = expr
            stack.append(expr)
            if len(stack) > MAX_DEPTH:
                raise PDDLError(f"{file} line {line}: parentheses nested more than {MAX_DEPTH} deep (opened on lines "
                                f"{stack[0].line}..{line}); PDDL expressions need only a few levels", line=line)
            i += 1
        elif ch == ")":
            if not stack:
                raise PDDLError(f"{file} line {line}: a closing parenthesis with no opening one", line=line)
            stack.pop()
            i += 1
        else:
            j = i
            while j < n and not text[j].isspace() and text[j] not in "();":
                j += 1
            if not stack:
                raise PDDLError(f"{file} line {line}: {_cut(text[i:j], 60)!r} outside of any parenthesis", line=line)
            stack[-1].append(Token(text[i:j].lower(), line))
            i = j
    if stack:
        raise PDDLError(f"{file}: the parenthesis opened on line {stack[-1].line} is never closed", line=stack[-1].line)
    if top is None:
        raise PDDLError(f"{file}: there is no PDDL here (expected '(define ...)')")
    return top


def _sections(define: SExpr) -> dict[str, list[SExpr]]:
    out: dict[str, list[SExpr]] = {}
    for item in define[1:]:
        if isinstance(item, SExpr) and item and isinstance(item[0], Token):
            out.setdefault(str(item[0]), []).append(item)
    return out


def _typed_list(items: Sequence) -> list[tuple[Token, str]]:
    """``?a ?b - block ?c`` -> [(?a, block), (?b, block), (?c, object)]."""
    out, pending = [], []
    i = 0
    while i < len(items):
        item = items[i]
        if isinstance(item, Token) and item == "-" and i + 1 < len(items):
            typ = items[i + 1]
            typ_name = str(typ[1]) if isinstance(typ, SExpr) and len(typ) > 1 else str(typ)  # (either a b)
            out += [(p, typ_name) for p in pending]
            pending = []
            i += 2
            continue
        if isinstance(item, Token):
            pending.append(item)
        i += 1
    return out + [(p, "object") for p in pending]


_CONNECTIVES = {"and", "or", "not", "imply", "when"}
_QUANTIFIERS = {"forall", "exists"}
_NUMERIC = {"=", "<", ">", "<=", ">=", "increase", "decrease", "assign", "scale-up", "scale-down", "+", "-", "*", "/"}


@attrs.frozen
class DomainInfo:
    """What the checks need to know of a domain."""

    name: str
    types: frozenset[str]
    predicates: dict  # name -> arity
    constants: frozenset[str]
    actions: dict  # name -> (arity, line)
    typing: bool


def _atoms(expr, params: set[str], on_atom, on_unknown_var) -> None:
    if not isinstance(expr, SExpr) or not expr:
        return
    head = expr[0]
    if isinstance(head, SExpr):
        for sub in expr:
            _atoms(sub, params, on_atom, on_unknown_var)
        return
    if head in _CONNECTIVES:
        for sub in expr[1:]:
            _atoms(sub, params, on_atom, on_unknown_var)
        return
    if head in _QUANTIFIERS and len(expr) >= 3:
        bound = {str(v) for v, _ in _typed_list(expr[1])} if isinstance(expr[1], SExpr) else set()
        for sub in expr[2:]:
            _atoms(sub, params | bound, on_atom, on_unknown_var)
        return
    if head in _NUMERIC:
        return
    on_atom(expr)
    for arg in expr[1:]:
        if isinstance(arg, Token) and arg.startswith("?") and arg not in params:
            on_unknown_var(expr, arg)


def read_domain(domain: str) -> tuple[DomainInfo, list[Finding], SExpr]:
    """Read a domain and report its own inconsistencies."""
    findings: list[Finding] = []
    tree = read_sexpr(domain, "domain")
    if not tree or tree[0] != "define" or len(tree) < 2 or not isinstance(tree[1], SExpr) or tree[1][:1] != ["domain"]:
        raise PDDLError(f"domain line {tree.line}: expected '(define (domain NAME) ...)'", line=tree.line)
    name = str(tree[1][1]) if len(tree[1]) > 1 else ""
    sec = _sections(tree)
    reqs = {str(t) for s in sec.get(":requirements", []) for t in s[1:]}
    types = {"object"}
    for s in sec.get(":types", []):
        for t, parent in _typed_list(s[1:]):
            types |= {str(t), parent}
    constants = {str(c) for s in sec.get(":constants", []) for c, _ in _typed_list(s[1:])}
    predicates: dict[str, int] = {}
    for s in sec.get(":predicates", []):
        for p in s[1:]:
            if isinstance(p, SExpr) and p and isinstance(p[0], Token):
                params = _typed_list(p[1:])
                predicates[str(p[0])] = len(params)
                for _, typ in params:
                    if typ not in types:
                        findings.append(Finding("domain", p.line, f"predicate {p[0]} uses type {typ!r}, which :types does not declare"))
    for s in sec.get(":functions", []):
        for p in s[1:]:
            if isinstance(p, SExpr) and p and isinstance(p[0], Token):
                predicates.setdefault(str(p[0]), len(_typed_list(p[1:])))
    actions: dict[str, tuple[int, int]] = {}
    for act in sec.get(":action", []):
        if len(act) < 2 or not isinstance(act[1], Token):
            findings.append(Finding("domain", act.line, "an :action without a name"))
            continue
        aname = str(act[1])
        fields = {str(act[i]): act[i + 1] for i in range(2, len(act) - 1) if isinstance(act[i], Token) and act[i].startswith(":")}
        params = _typed_list(fields.get(":parameters", SExpr())) if isinstance(fields.get(":parameters"), SExpr) else []
        actions[aname] = (len(params), act.line)
        for _, typ in params:
            if typ not in types:
                findings.append(Finding("domain", act.line, f"action {aname}: parameter type {typ!r} is not declared in :types"))
        names = {str(p) for p, _ in params}

        def on_atom(atom, aname=aname):
            pred = str(atom[0])
            if pred not in predicates:
                findings.append(Finding("domain", atom.line, f"action {aname} uses predicate {pred!r}, which :predicates does not declare"))
            elif predicates[pred] != len(atom) - 1:
                findings.append(Finding("domain", atom.line, f"action {aname}: ({' '.join(map(str, atom))}) gives {pred} {len(atom) - 1} arguments; it takes {predicates[pred]}"))
            for arg in atom[1:]:
                if isinstance(arg, Token) and not arg.startswith("?") and arg not in constants:
                    findings.append(Finding("domain", atom.line, f"action {aname}: {arg!r} in ({' '.join(map(str, atom))}) is neither a parameter (?{arg}) nor a declared constant"))

        def on_var(atom, var, aname=aname):
            findings.append(Finding("domain", atom.line, f"action {aname}: {var} in ({' '.join(map(str, atom))}) is not one of its :parameters"))

        for key in (":precondition", ":effect"):
            if key in fields:
                _atoms(fields[key], names, on_atom, on_var)
    info = DomainInfo(name, frozenset(types), predicates, frozenset(constants), actions, ":typing" in reqs or len(types) > 1)
    return info, findings, tree


def check_skills(info: DomainInfo, skills: Sequence[Skill]) -> list[Finding]:
    """Every action must be one of the robot's skills, with the skill's arity.

    A hyphenated action name is the skill of the same identifier (``pack-first`` is
    ``pack_first``): execution maps one to the other (:func:`climb_core.types.skill_key`).
    """
    by_name = {skill_key(s.name): s for s in skills}
    listed = ", ".join(f"{s.name}/{s.arity}" for s in skills)
    findings = []
    for name, (arity, line) in info.actions.items():
        skill = by_name.get(skill_key(name))
        if skill is None:
            findings.append(Finding("domain", line, f"action {name!r} is not a skill of the robot, so it cannot be executed; the skills are {listed}"))
        elif skill.arity != arity:
            findings.append(Finding("domain", line, f"action {name} takes {arity} parameters but the skill {skill.name}({', '.join(p.name for p in skill.parameters)}) takes {skill.arity}"))
    return findings


def check_problem(info: DomainInfo, problem: str, world_objects: Iterable[str] | None = None) -> list[Finding]:
    """A problem's objects, init and goal against its domain (and the world's objects)."""
    findings: list[Finding] = []
    tree = read_sexpr(problem, "problem")
    if not tree or tree[0] != "define" or len(tree) < 2 or not isinstance(tree[1], SExpr) or tree[1][:1] != ["problem"]:
        raise PDDLError(f"problem line {tree.line}: expected '(define (problem NAME) ...)'", line=tree.line)
    sec = _sections(tree)
    for s in sec.get(":domain", []):
        if len(s) > 1 and str(s[1]) != info.name:
            findings.append(Finding("problem", s.line, f"(:domain {s[1]}) does not name the domain, which is {info.name!r}"))
    objects: dict[str, tuple[str, int]] = {}
    for s in sec.get(":objects", []):
        for obj, typ in _typed_list(s[1:]):
            objects[str(obj)] = (typ, obj.line)
            if typ not in info.types and info.typing:
                findings.append(Finding("problem", obj.line, f"object {obj} has type {typ!r}, which the domain's :types does not declare"))
    known = set(objects) | set(info.constants)
    if world_objects is not None:
        world = {o.lower() for o in world_objects}
        for obj, (_, line) in objects.items():
            if obj not in world:
                findings.append(Finding("problem", line, f"object {obj!r} does not exist in the world; its objects are {', '.join(sorted(world))}"))

    def check_atom(atom, where):
        pred = str(atom[0])
        if pred not in info.predicates:
            findings.append(Finding("problem", atom.line, f"{where} uses predicate {pred!r}, which the domain does not declare"))
        elif info.predicates[pred] != len(atom) - 1 and pred != "=":
            findings.append(Finding("problem", atom.line, f"{where}: ({' '.join(map(str, atom))}) gives {pred} {len(atom) - 1} arguments; it takes {info.predicates[pred]}"))
        for arg in atom[1:]:
            if isinstance(arg, Token) and not arg.startswith("?") and arg not in known:
                findings.append(Finding("problem", atom.line, f"{where}: ({' '.join(map(str, atom))}) names object {arg!r}, which :objects does not declare"))

    for s in sec.get(":init", []):
        for atom in s[1:]:
            if isinstance(atom, SExpr) and atom:
                if atom[0] == "not":
                    continue
                if atom[0] == "=":
                    continue
                check_atom(atom, ":init")
    goals = sec.get(":goal", [])
    if not goals:
        findings.append(Finding("problem", tree.line, "the problem has no :goal"))
    for s in goals:
        for sub in s[1:]:
            _atoms(sub, set(), lambda atom: check_atom(atom, ":goal"), lambda atom, var: None)
    return findings


def check_pddl(domain: str, problem: str | None, skills: Sequence[Skill] = (), world_objects: Iterable[str] | None = None) -> list[Finding]:
    """Every finding on a model-written domain (and problem): structure, declarations,
    skills, objects, and finally unified-planning's own parse. Empty means usable."""
    return [f if len(f.message) <= MAX_MESSAGE else attrs.evolve(f, message=_cut(f.message))
            for f in _check_pddl(domain, problem, skills, world_objects)]


def _check_pddl(domain: str, problem: str | None, skills: Sequence[Skill], world_objects: Iterable[str] | None) -> list[Finding]:
    from climb_core.pddl.parsing import check_domain, parse_problem

    try:
        info, findings, _ = read_domain(domain)
    except PDDLError as exc:
        return [Finding("domain", exc.line, exc.message.removeprefix("domain: "))]
    if skills:
        findings += check_skills(info, skills)
    if problem is not None:
        try:
            findings += check_problem(info, problem, world_objects)
        except PDDLError as exc:
            findings.append(Finding("problem", exc.line, exc.message.removeprefix("problem: ")))
    if findings:
        return findings
    try:
        if problem is None:
            check_domain(domain)
        else:
            parse_problem(domain, problem)
    except PDDLError as exc:
        which = "problem" if "problem PDDL" in exc.message else "domain"
        return [Finding(which, exc.line, exc.message)]
    return []
