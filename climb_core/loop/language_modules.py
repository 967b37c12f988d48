"""CLIMB's language-model modules, each beside its prompt in ``prompts/``.

| module                  | prompt                          | returns                 |
|-------------------------|---------------------------------|-------------------------|
| domain & problem        | ``domain_problem_generation``   | :class:`Generation`     |
| predicate grounding     | ``predicate_grounding``         | grounding sources       |
| predicate update        | ``predicate_update``            | :class:`PredicateUpdate`|
| plan repair             | ``plan_repair``                 | :class:`Generation`     |
| LLM-Plan baseline       | ``llm_plan``                    | a plan                  |

Each module builds its messages from typed inputs and parses the reply into typed
values; a reply that cannot be used (no PDDL, PDDL that fails the checks, code that
does not compile) goes back to the model with the reason, a bounded number of times.

Every prompt puts what stays the same from call to call first (the domain text, the
skills, what to reply, the stored model) and what changes last (the task, the state,
the feedback), so that a provider's prefix caching applies; the template marks where
the changing part begins with a line ``%% changing %%``, and the message carries the
length of the stable prefix (:attr:`Message.cache_prefix`). The perceived state is shown
in its compact form (:mod:`climb_core.loop.prompt_state`).
"""

from __future__ import annotations

import ast
import functools
import json
import string
from importlib import resources
from typing import Any, Iterable, Mapping, Sequence

import attrs

from climb_core.pddl.checks import check_pddl
from climb_core.llm.session import LLMSession
from climb_core.pddl.parsing import requirements
from climb_core.loop.prompt_state import state_json
from climb_core.llm.replies import ReplyError, find_json, find_pddl, find_plan, python_functions, require_pddl
from climb_core.store.prior import confirmed
from climb_core.types import Message, Plan, Predicate, Skill, SkillParameter, TaskObject, WorldModel, skill_key

#: What generated domains may require: what every bundled planner can take.
DEFAULT_REQUIREMENTS = (":strips", ":typing")


@functools.lru_cache(maxsize=None)
def prompt_template(name: str) -> string.Template:
    """The prompt ``prompts/<name>.txt`` shipped with the core."""
    text = (resources.files("climb_core.loop") / "prompts" / f"{name}.txt").read_text(encoding="utf-8")
    return string.Template(text)


#: The line of a prompt template where the part that changes from call to call begins.
CHANGING_MARK = "%% changing %%"


def render_message(name: str, **fields: Any) -> Message:
    """Fill prompt ``name`` (every ``$field`` of the template must be given) into a user
    message whose ``cache_prefix`` is the length of its stable part."""
    text = prompt_template(name).template
    stable, mark, changing = text.partition("\n" + CHANGING_MARK + "\n")
    first = string.Template(stable).substitute(**fields).strip()
    if not mark:
        return Message("user", first + "\n")
    rest = string.Template(changing).substitute(**fields).strip()
    return Message("user", first + "\n\n" + rest + "\n", cache_prefix=len(first))


def render(name: str, **fields: Any) -> str:
    """Fill prompt ``name``; every ``$field`` of the template must be given."""
    return render_message(name, **fields).content


@attrs.frozen
class Generation:
    """A domain and a problem the model wrote, with its predicates."""

    domain: str
    problem: str
    predicates: tuple[Predicate, ...] = ()


@attrs.frozen
class PredicateUpdate:
    """Predicates the model added or changed after a failure, and why."""

    predicates: tuple[Predicate, ...]
    explanation: str = ""


# --------------------------------------------------------------------------- formatting


def skill_line(skill: Skill, typed: bool = True) -> str:
    """One skill on one line, as the model reads it: ``stack(ob: block, underob: block):
    what it does``, the parameters' types as annotations (so that the PDDL action types
    them as the skill does; ``typed=False`` leaves them out) and the first paragraph of
    its docstring (what it does and needs; a library puts details it does not want shown
    after a blank line)."""
    params = ", ".join(p.name if not typed or p.type in ("", "object") else f"{p.name}: {p.type}" for p in skill.parameters)
    summary = " ".join(skill.docstring.strip().split("\n\n")[0].split())
    return f"{skill.name}({params})" + (f": {summary}" if summary else "")


def skills_text(skills: Sequence[Skill]) -> str:
    """The skills, one line each (:func:`skill_line`). When every parameter of every
    skill has the same type, a first line says so once and the lines leave it out."""
    types = {p.type for s in skills for p in s.parameters}
    if len(types) == 1 and not types & {"", "object"}:
        return f"(every parameter has type {types.pop()})\n" + "\n".join(skill_line(s, typed=False) for s in skills)
    return "\n".join(skill_line(s) for s in skills)


def objects_text(objects: Iterable[TaskObject]) -> str:
    """``b1 to b3 (block); left, right (gripper)``: the names of each type together, types
    in the order they first appear; a run of three or more names that differ only in a
    number counting up by one is written as its first and last (``b1 to b10``)."""
    by_type: dict[str, list[str]] = {}
    for o in objects:
        by_type.setdefault(o.type, []).append(o.name)
    parts = [", ".join(_runs(names)) + (f" ({t})" if t != "object" else "") for t, names in by_type.items()]
    return "; ".join(parts) or "(none)"


def _runs(names: Sequence[str]) -> list[str]:
    """``["b1", "b2", "b3", "c"]`` -> ``["b1 to b3", "c"]``: runs of three or more names."""
    import re

    runs: list[list[str]] = []
    key = None  # (stem, number) of the last name of the current run
    for name in names:
        m = re.fullmatch(r"(.*?)([1-9][0-9]*|0)", name)
        here = (m.group(1), int(m.group(2))) if m else None
        if here and key and runs and here == (key[0], key[1] + 1):
            runs[-1].append(name)
        else:
            runs.append([name])
        key = here
    shown: list[str] = []
    for r in runs:
        shown += [f"{r[0]} to {r[-1]}"] if len(r) >= 3 else r
    return shown


def state_text(state: Mapping[str, Any] | None, atoms: Iterable[str] = ()) -> str:
    """The perceived state, for a prompt: the continuous state in its compact form
    (:func:`climb_core.loop.prompt_state.state_json`, summarised by rule when too large, never
    cut) and the atoms that hold (or a note that the world gives no continuous state)."""
    parts = []
    if state:
        parts.append(state_json(state, name_dropped=False))
    atoms = sorted(atoms)
    if atoms:
        parts.append("True atoms: " + " ".join(atoms))
    return "\n".join(parts) or "(the world reports no continuous state; reason from the task text and the actions executed)"


def pddl_text(text: str) -> str:
    """PDDL as the prompts show it: each line without its indentation (a tenth fewer
    tokens; PDDL does not read whitespace)."""
    return "\n".join(line.strip() for line in text.strip().splitlines() if line.strip())


#: What stands for a continuous world's :init in the prompts.
INIT_FROM_STATE = "(:init) ; left out here: in this world the initial state is what the robot perceives"


def problem_text(problem: str, init_from_state: bool = False) -> str:
    """A problem as the prompts show it (:func:`pddl_text`). In a world with continuous
    state its ``:init`` is left out: the loop sets it from the perceived state (every
    predicate there has a grounding function), and the state is in the prompt already."""
    if not init_from_state:
        return pddl_text(problem)
    from climb_core.pddl.checks import SExpr, read_sexpr
    from climb_core.errors import PDDLError

    def text(expr) -> str:
        return "(" + " ".join(text(e) for e in expr) + ")" if isinstance(expr, SExpr) else str(expr)

    try:
        tree = read_sexpr(problem, "problem")
    except PDDLError:
        return pddl_text(problem)
    if len(tree) < 2:
        return pddl_text(problem)
    parts = [INIT_FROM_STATE if isinstance(sec, SExpr) and sec and sec[0] == ":init" else text(sec) for sec in tree[2:]]
    return f"(define {text(tree[1])}\n" + "\n".join(parts) + ")"


def same_pddl(a: str, b: str) -> bool:
    """Whether two PDDL texts differ only in comments, whitespace and case: a model
    repeating a stored domain it was shown without indentation writes it back its own way."""
    def norm(text: str) -> str:
        return " ".join(" ".join(line.split(";", 1)[0] for line in text.lower().splitlines()).replace("(", " ( ").replace(")", " ) ").split())

    return norm(a) == norm(b)


def grounding_text(predicates: Iterable[Predicate]) -> str:
    """Existing grounding functions, in one ``python`` block, without their docstrings and
    comments (the predicates' descriptions say what they mean; the code is what the new
    functions must agree with). A source that does not parse is shown as it is."""
    sources = []
    for p in predicates:
        if not p.grounding:
            continue
        try:
            tree = ast.parse(p.grounding)
            for node in ast.walk(tree):
                body = getattr(node, "body", None)
                if (isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and body and isinstance(body[0], ast.Expr)
                        and isinstance(getattr(body[0], "value", None), ast.Constant) and isinstance(body[0].value.value, str)):
                    node.body = body[1:] or [ast.Pass()]
            sources.append(ast.unparse(tree))
        except (SyntaxError, ValueError):
            sources.append(p.grounding.strip())
    return "```python\n" + "\n\n".join(sources) + "\n```" if sources else "(none)"


def predicates_text(predicates: Iterable[Predicate], typed: bool = True, described_only: bool = False) -> str:
    """One predicate per line: ``(on ?a - block ?b - block): a is on b``; untyped
    (``(on ?a ?b)``) where the domain beside it gives the types. ``described_only``
    leaves out the predicates without a description: beside a domain that declares them,
    their line would repeat it and add nothing."""
    def head(p: Predicate) -> str:
        return p.signature() if typed else "(" + " ".join([p.name, *(f"?{a.name}" for a in p.parameters)]) + ")"

    lines = [f"- {head(p)}: {p.description or '(no description)'}" for p in predicates
             if p.description or not described_only]
    return "\n".join(lines) or "(none)"


# --------------------------------------------------------------------------- parsing


def _parameters(raw: Any) -> tuple[SkillParameter, ...]:
    if isinstance(raw, str):  # "?a - block ?b - block", written as one string
        raw = [" ".join(p) for p in _typed_pairs(raw.split())]
    elif isinstance(raw, Mapping):  # {"a": "block", "b": "block"}
        raw = [{"name": k, "type": v} for k, v in raw.items()]
    elif not isinstance(raw, (list, tuple)):
        if raw is None:
            return ()
        raise ReplyError(f"a predicate's parameters must be a list such as "
                         f'[{{"name": "x", "type": "block"}}], not {json.dumps(raw)[:100]}')
    params = []
    for item in raw:
        if isinstance(item, Mapping):
            params.append(SkillParameter(str(item.get("name", f"x{len(params)}")).lstrip("?"), str(item.get("type", "object"))))
        elif isinstance(item, str):
            name, _, typ = item.partition("-")
            params.append(SkillParameter(name.strip().lstrip("?"), typ.strip() or "object"))
    return tuple(params)


def _typed_pairs(words: list[str]) -> list[tuple[str, ...]]:
    """``["?a", "?b", "-", "block"]`` -> ``[("?a", "-", "block"), ("?b", "-", "block")]``."""
    out, pending, i = [], [], 0
    while i < len(words):
        if words[i] == "-" and i + 1 < len(words):
            out += [(p, "-", words[i + 1]) for p in pending]
            pending, i = [], i + 2
            continue
        pending.append(words[i])
        i += 1
    return out + [(p,) for p in pending]


def parse_predicates(reply: str, required: bool = False) -> tuple[Predicate, ...]:
    """Predicates from the reply's JSON list of ``{name, parameters, description}``."""
    data = find_json(reply)
    if data is None:
        if required:
            raise ReplyError('the reply has no JSON list of predicates: expected ```json [{"name": ..., "parameters": [...], "description": ...}]```')
        return ()
    if isinstance(data, Mapping):
        data = data.get("predicates", [data])
    if not isinstance(data, list):
        raise ReplyError(f"the predicates must be a JSON list, not {type(data).__name__}")
    out = []
    for i, item in enumerate(data):
        if not isinstance(item, Mapping) or not isinstance(item.get("name"), str) or not item["name"].strip():
            raise ReplyError(f"predicate {i + 1} of the JSON list has no name: {json.dumps(item)[:200]}")
        out.append(Predicate(item["name"].strip().lower(), _parameters(item.get("parameters")), str(item.get("description", ""))))
    return tuple(out)


def domain_predicates(domain: str) -> tuple[Predicate, ...]:
    """The predicates a domain declares, with their typed parameters."""
    from climb_core.pddl.checks import SExpr, _typed_list, read_sexpr

    tree = read_sexpr(domain, "domain")
    out = []
    for section in tree[1:]:
        if isinstance(section, SExpr) and section and section[0] == ":predicates":
            for p in section[1:]:
                if isinstance(p, SExpr) and p:
                    out.append(Predicate(str(p[0]), tuple(SkillParameter(str(n).lstrip("?"), t) for n, t in _typed_list(p[1:]))))
    return tuple(out)


def merge_predicates(domain: str, described: Iterable[Predicate], previous: Iterable[Predicate] = (),
                     verified: Iterable[str] = ()) -> tuple[Predicate, ...]:
    """The domain's own predicates, each with the best description and grounding known:
    from the reply first, then from the previous model (a grounding is kept only while
    the predicate's arity is unchanged and the reply does not describe it anew).

    :param verified: predicates whose previous grounding function was confirmed in
        execution (:func:`climb_core.store.prior.confirmed`): kept, with its description, while
        the predicate's parameter types are unchanged, whatever the reply says of it.
    """
    by_reply = {p.name: p for p in described}
    by_prev = {p.name: p for p in previous}
    verified = frozenset(verified)
    out = []
    for p in domain_predicates(domain):
        prev = by_prev.get(p.name)
        if (prev is not None and prev.grounding and p.name in verified
                and [a.type for a in prev.parameters] == [a.type for a in p.parameters]):
            out.append(attrs.evolve(p, description=prev.description, grounding=prev.grounding))
            continue
        desc = by_reply.get(p.name) or prev
        grounding = prev.grounding if prev is not None and prev.arity == p.arity and not _modified(by_reply.get(p.name), prev) else None
        out.append(attrs.evolve(p, description=desc.description if desc else "", grounding=grounding))
    return tuple(out)


def _modified(new: Predicate | None, old: Predicate) -> bool:
    return new is not None and bool(new.description) and new.description != old.description


# --------------------------------------------------------------------------- modules


@attrs.frozen
class ModuleContext:
    """What every module may put in its prompt."""

    domain_description: str
    skills: tuple[Skill, ...]
    task_text: str
    objects: tuple[TaskObject, ...]
    requirements: tuple[str, ...] = DEFAULT_REQUIREMENTS
    #: The world reports a continuous state: problems' :init comes from it.
    continuous: bool = False

    @property
    def object_names(self) -> list[str]:
        return [o.name for o in self.objects]


def _check_generation(ctx: ModuleContext, domain: str, problem: str) -> None:
    allowed = set(ctx.requirements)
    extra = sorted(requirements(domain) - allowed)
    findings = [f"domain: requirement {r} is not allowed; use only {' '.join(ctx.requirements)}" for r in extra]
    findings += [str(f) for f in check_pddl(domain, problem, ctx.skills, ctx.object_names)]
    if findings:
        # The message goes back to the model: the first findings, not thousands of them.
        shown = findings[:MAX_FINDINGS_SHOWN]
        more = f"\n- ... and {len(findings) - len(shown)} more" if len(findings) > len(shown) else ""
        raise ReplyError("the PDDL has problems:\n" + "\n".join(f"- {f}" for f in shown) + more)


#: How many PDDL findings one re-asking message lists.
MAX_FINDINGS_SHOWN = 20


def generate_domain_and_problem(session: LLMSession, ctx: ModuleContext, state_description: str,
                                prior: WorldModel | None = None, left_out: str = "",
                                library: WorldModel | None = None) -> Generation:
    """Domain & problem generation: a domain (or the stored one) and this task's problem.

    :param prior: the stored model, or the slice of it relevant to the task
        (:func:`climb_core.store.prior.relevant_slice`).
    :param left_out: what the slice left out of the stored model, in words (the model
        is told so that it knows those parts exist; they stay in the store).
    :param library: the whole stored model when ``prior`` is a slice of it: a predicate
        the slice left out that the reply writes back keeps its grounding function from
        here, as a predicate of the slice would.
    """
    prior_text = ""
    if prior is not None:
        prior_text = (
            "## A world model learned on earlier tasks\nIt worked before: reuse it. Change it only where this task needs more "
            "(then reply with all three blocks). If it needs nothing more, do not repeat it: reply with the problem block "
            "alone, and this domain and its predicates are used as they are.\n\n```pddl\n" + pddl_text(prior.domain) + "\n```\n\nWhat its predicates mean:\n"
            + predicates_text(prior.predicates, typed=False, described_only=True)
        )
        if left_out:
            prior_text += ("\n\nShown here is the part this task needs; left out (kept for other tasks): "
                           + left_out + ". Write one back only if this task needs it.")
    prompt = render_message("domain_problem_generation", domain_description=ctx.domain_description,
                            skills=skills_text(ctx.skills), prior=prior_text, task=ctx.task_text,
                            objects=objects_text(ctx.objects), state=state_description, requirements=" ".join(ctx.requirements))

    def parse(reply: str) -> Generation:
        domain = find_pddl(reply, "domain")
        if domain is None:
            if prior is None:
                raise ReplyError("the reply has no PDDL domain: expected a ```pddl block starting with '(define (domain NAME)'")
            domain = prior.domain
        elif prior is not None and same_pddl(domain, prior.domain):
            domain = prior.domain  # repeated unchanged: the stored model, its version kept
        problem = require_pddl(reply, "problem")
        _check_generation(ctx, domain, problem)
        described = parse_predicates(reply)
        # The slice's predicates come last, so that they are the ones a name finds.
        known = [m for m in (library, prior) if m is not None]
        return Generation(domain, problem, merge_predicates(domain, described, [p for m in known for p in m.predicates],
                                                            frozenset().union(*(confirmed(m) for m in known))))

    return session.ask("domain_problem_generation", [prompt], parse,
                       "the domain and the problem in two ```pddl blocks and the predicates in a ```json block")


#: The headings of predicate update's two states when a step of the plan failed.
FAILING_STEP_HEADINGS = ("The state before the failing step", "The state after the failing step")


def update_predicates(session: LLMSession, ctx: ModuleContext, model: WorldModel, problem: str, plan: Plan,
                      failure: str, state_before: str, state_after: str,
                      headings: tuple[str, str] = FAILING_STEP_HEADINGS) -> PredicateUpdate:
    """Predicate update: what the model was missing, after a failure or discrepancy.

    :param headings: what ``state_before`` and ``state_after`` are, as the prompt heads
        them: by default the states around the failing step; the loop names others when no
        step failed (a goal that does not hold, a surprise after a solved task).
    """
    before_heading, after_heading = headings
    prompt = render_message("predicate_update", domain_description=ctx.domain_description, domain=pddl_text(model.domain),
                    problem=problem_text(problem, ctx.continuous), plan="\n".join(f"{i + 1}. {a}" for i, a in enumerate(plan.actions)) or "(none)",
                    failure=failure, before_heading=before_heading, state_before=state_before,
                    after_heading=after_heading, state_after=state_after)

    def parse(reply: str) -> PredicateUpdate:
        preds = parse_predicates(reply, required=True)
        explanation = reply.split("```")[0].strip()[:1000]
        return PredicateUpdate(preds, explanation)

    return session.ask("predicate_update", [prompt], parse,
                       "the predicates to add or change as a ```json list (or [])")


def repair_plan(session: LLMSession, ctx: ModuleContext, model: WorldModel, problem: str, failure: str,
                new_predicates: Iterable[Predicate], state_description: str) -> Generation:
    """Plan repair: a repaired domain, and a problem starting from the world as it is now."""
    new_predicates = tuple(new_predicates)
    prompt = render_message("plan_repair", task=ctx.task_text, skills=skills_text(ctx.skills), domain=pddl_text(model.domain),
                    problem=problem_text(problem, ctx.continuous), failure=failure, predicates=predicates_text(new_predicates),
                    objects=objects_text(ctx.objects), state=state_description, requirements=" ".join(ctx.requirements))

    def parse(reply: str) -> Generation:
        domain = find_pddl(reply, "domain") or model.domain
        new_problem = require_pddl(reply, "problem")
        _check_generation(ctx, domain, new_problem)
        # New predicates come grounded when the world has continuous state: keep that.
        return Generation(domain, new_problem, merge_predicates(domain, new_predicates, (*model.predicates, *new_predicates)))

    return session.ask("plan_repair", [prompt], parse,
                       "the repaired domain and the current problem in two ```pddl blocks")


def ground_predicates(session: LLMSession, ctx: ModuleContext, predicates: Sequence[Predicate], existing: Sequence[Predicate],
                      state: Mapping[str, Any], test) -> dict[str, str]:
    """Predicate grounding & debugging: a function per predicate, checked by ``test``.

    :param test: ``test(sources) -> {name: error message}``; it runs the functions in
        the sandbox on the current state. Failing functions go back to the model with
        their errors until they pass or the attempts are spent.
    """
    wanted = [p.name for p in predicates]
    # The functions get the full state (climb_core.loop.prompt_state.grounding_state); the
    # prompt shows its keys and its values once, in the compact form.
    prompt = render_message("predicate_grounding", domain_description=ctx.domain_description, state=state_json(state),
                            existing=grounding_text(existing), predicates=predicates_text(predicates))

    from climb_core.sandbox import function_name

    def parse(reply: str) -> dict[str, str]:
        found = python_functions(reply)
        # A predicate "on-table" is written as the Python function on_table.
        missing = [n for n in wanted if function_name(n) not in found]
        if missing:
            raise ReplyError("the reply has no function for " + ", ".join(f"{n} (def {function_name(n)}(state, ...))" for n in missing))
        sources = {n: found[function_name(n)] for n in wanted}
        errors = test(sources)
        if errors:
            raise ReplyError("these functions failed when run on the current state:\n"
                             + "\n".join(f"- {name}: {msg}" for name, msg in errors.items()))
        return sources

    return session.ask("predicate_grounding", [prompt], parse,
                       "every function in one ```python block")


def write_plan(session: LLMSession, ctx: ModuleContext) -> Plan:
    """LLM-Plan baseline: the model writes the plan itself."""
    prompt = render_message("llm_plan", domain_description=ctx.domain_description, skills=skills_text(ctx.skills),
                            task=ctx.task_text, objects=objects_text(ctx.objects))
    skills = {skill_key(s.name): s for s in ctx.skills}

    def parse(reply: str) -> Plan:
        plan = find_plan(reply)
        for i, action in enumerate(plan.actions):
            skill = skills.get(skill_key(action.name))
            if skill is None:
                raise ReplyError(f"step {i + 1} {action}: {action.name!r} is not a skill; skills are {', '.join(s.name for s in ctx.skills)}")
            if skill.arity != len(action.args):
                raise ReplyError(f"step {i + 1} {action}: {skill.name} takes {skill.arity} arguments")
        return plan

    return session.ask("llm_plan", [prompt], parse, "the plan in one ```plan block")
