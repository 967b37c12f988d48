"""The mutation corpus: how model replies and PDDL are broken to test every parsing path.

``tests/test_fuzz.py`` drives these with hypothesis; ``benchmarks/robustness.py`` draws
them with a seeded random generator and counts what is not handled. Both start from
the demo's good domain and problem (passed in by the caller), the skills of the
blocksworld demo, and the readers and language-model modules listed in
:func:`module_calls`. Importing this module needs neither pytest nor hypothesis.
"""

from __future__ import annotations

import json
import re
from typing import Callable

from climb_core.loop import language_modules as modules
from climb_core.llm.session import LLMSession
from climb_core.llm.replay_backend import ReplayBackend
from climb_core.types import Plan, RunContext, Skill, SkillParameter, Task, TaskObject, WorldModel

ONE = (SkillParameter("ob", "block"),)
TWO = (SkillParameter("ob", "block"), SkillParameter("underob", "block"))
#: The blocksworld demo's skills and objects.
SKILLS = (Skill("pickup", ONE), Skill("putdown", ONE), Skill("stack", TWO), Skill("unstack", TWO))
OBJECTS = ("b1", "b2", "b3")

PREDICATES_JSON = json.dumps([{"name": "clear", "parameters": [{"name": "x", "type": "block"}], "description": "nothing on x"}])
GOOD_CODE = "```python\ndef clear(state, x):\n    return state[x]['clear']\n```\n"
GOOD_PLAN = "```plan\n(unstack b1 b3)\n(putdown b1)\n(unstack b3 b2)\n(putdown b3)\n(pickup b2)\n(stack b2 b3)\n```"


def good_reply(domain: str, problem: str) -> str:
    """A well-formed domain-and-problem reply around ``domain`` and ``problem``."""
    return f"A model.\n```pddl\n{domain}```\n\n```pddl\n{problem}```\n\n```json\n{PREDICATES_JSON}\n```\n"


# --------------------------------------------------------------------------- mutations

_TOKEN = re.compile(r"\s+|[()]|[^\s()]+")
#: Characters a mutation inserts.
CHARS = "()?:;-\n \t\"'`{}[]\\\x00éa1"
#: The mutation operators; one mutation is ``(op, i, j, char)``.
OPS = ("delete", "duplicate", "swap", "insert", "paren", "delete-token", "duplicate-token", "swap-tokens", "truncate")


def mutate(text: str, ops) -> str:
    """``text`` after the mutations ``ops`` (each ``(op, i, j, char)``; ``i`` and ``j``
    are positions taken modulo the length)."""
    for op, i, j, ch in ops:
        if not text:
            text = ch
            continue
        n = len(text)
        a, b = i % n, j % n
        if op == "delete":
            text = text[:a] + text[a + 1 :]
        elif op == "duplicate":
            text = text[:a] + text[a] + text[a:]
        elif op == "swap" and n > 1:
            a = min(a, n - 2)
            text = text[:a] + text[a + 1] + text[a] + text[a + 2 :]
        elif op == "insert":
            text = text[:a] + ch + text[a:]
        elif op == "paren":
            text = text[:a] + ("(" if j % 2 else ")") + text[a:]
        elif op == "truncate":
            text = text[:a]
        else:
            tokens = _TOKEN.findall(text)
            k, m = i % len(tokens), j % len(tokens)
            if op == "delete-token":
                del tokens[k]
            elif op == "duplicate-token":
                tokens.insert(k, tokens[k])
            else:
                tokens[k], tokens[m] = tokens[m], tokens[k]
            text = "".join(tokens)
    return text


# --------------------------------------------------------------------------- malformed replies

#: JSON that is not a predicate list (or not JSON at all).
JSON_CASES = [
    "{}", '{"predicates": 5}', '{"predicates": {"name": "x"}}', "3", '"text"', "null", "true", "[1, 2]",
    '[{"name": 5}]', '[{"name": ""}]', '[{"name": "x", "parameters": 5}]', '[{"name": "x", "parameters": "?a - b"}]',
    '[{"name": "x", "parameters": [5, null, {"name": {}}]}]', '[{"name": "x", "description": {"a": 1}}]',
    '[{"name": "x y z", "parameters": [{"type": 3}]}]', "[" * 5000, '{"a": ' * 3000, "[1, 2", '[{"name": "x"},]',
    '[{"name": "x", "parameters": {"a": "block"}}]', '[{"name": "x", "parameters": false}]', '{"predicates": [[]]}',
]
#: Replies far larger or deeper than any model would send.
HUGE_CASES = [
    "(" * 100_000, ")" * 100_000, "[" * 100_000, "{" * 100_000, "```" * 30_000, "```pddl\n" * 10_000,
    "(define (domain d) " + "(and " * 20_000, "def f(:\n" * 20_000, "x" * 1_000_000, "[1," * 50_000,
    "(define (problem p) (:domain blocks) (:objects " + " ".join(f"o{i}" for i in range(20_000)) + ") (:init) (:goal (and)))",
    "\x00" * 10_000, "1. " + "(a) " * 50_000, "```x" * 30_000 + "\n", "```pddl\n(define (domain d)\n" * 5_000,
]


# --------------------------------------------------------------------------- the modules

class _Hook:
    def llm_called(self, **kwargs):
        pass


def session(replies: list[str], attempts: int = 1) -> LLMSession:
    """A language-model session answering with ``replies`` (scripted), in order."""
    backend = ReplayBackend(mode="scripted", replies=list(replies))
    return LLMSession(backend, _Hook(), RunContext("fuzz", "/nonexistent", "climb"), Task("t", "stack b2 on b3"),
                      max_fix_attempts=attempts)


STATE = {"b1": {"clear": True}, "b2": {"clear": False}, "b3": {"clear": True}}


def module_calls(domain: str, problem: str) -> dict[str, Callable[[LLMSession], object]]:
    """Each language-model module, called on a session, around the good ``domain`` and ``problem``."""
    ctx = modules.ModuleContext("Blocks on a table.", SKILLS, "Put b2 on b3.", tuple(TaskObject(o, "block") for o in OBJECTS))
    model = WorldModel(domain, modules.domain_predicates(domain))

    def no_errors(sources):
        return {}

    def complain(sources):
        return {name: "runtime error (line 1): KeyError" for name in sources}

    return {
        "generate": lambda s: modules.generate_domain_and_problem(s, ctx, "(no state)"),
        "generate-with-prior": lambda s: modules.generate_domain_and_problem(s, ctx, "(no state)", prior=model),
        "update": lambda s: modules.update_predicates(s, ctx, model, problem, Plan(()), "step 1 failed", "before", "after"),
        "repair": lambda s: modules.repair_plan(s, ctx, model, problem, "step 1 failed", (), "(no state)"),
        "ground": lambda s: modules.ground_predicates(s, ctx, model.predicates[:2], (), STATE, no_errors),
        "ground-failing": lambda s: modules.ground_predicates(s, ctx, model.predicates[:1], (), STATE, complain),
        "plan": lambda s: modules.write_plan(s, ctx),
    }
