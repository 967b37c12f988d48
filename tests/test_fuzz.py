"""Fuzzing what a language model writes: mutated PDDL and malformed replies, through
every parsing path of the core.

The property everywhere: never an unhandled exception. A reply either parses into a
value or fails with a typed :class:`ClimbError` (``ReplyError``, ``PDDLError``,
``ModuleFailed``) whose message is not empty, so that it can go back to the model.
``check_pddl`` returns findings instead of raising.

Mutations start from the demo's good domain and problem (specs/fixtures/demo-offline.jsonl):
characters and tokens deleted, duplicated, swapped, parentheses inserted at random.
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from climb_core import checks, modules, pddl, replies
from climb_core.errors import ClimbError, PDDLError
from climb_core.llm import LLMSession, ModuleFailed
from climb_core.replay import ReplayBackend
from climb_core.replies import ReplyError
from climb_core.types import Plan, Predicate, RunContext, Skill, SkillParameter, Task, TaskObject, WorldModel

sys.path.insert(0, str(Path(__file__).parent))
from test_loop import FIXED_DOMAIN as DOMAIN, P01 as PROBLEM  # noqa: E402  the demo's good domain and problem
PREDICATES_JSON = json.dumps([{"name": "clear", "parameters": [{"name": "x", "type": "block"}], "description": "nothing on x"}])
GOOD_REPLY = f"A model.\n```pddl\n{DOMAIN}```\n\n```pddl\n{PROBLEM}```\n\n```json\n{PREDICATES_JSON}\n```\n"
GOOD_CODE = "```python\ndef clear(state, x):\n    return state[x]['clear']\n```\n"
GOOD_PLAN = "```plan\n(unstack b1 b3)\n(putdown b1)\n(unstack b3 b2)\n(putdown b3)\n(pickup b2)\n(stack b2 b3)\n```"

ONE = (SkillParameter("ob", "block"),)
TWO = (SkillParameter("ob", "block"), SkillParameter("underob", "block"))
SKILLS = (Skill("pickup", ONE), Skill("putdown", ONE), Skill("stack", TWO), Skill("unstack", TWO))
OBJECTS = ("b1", "b2", "b3")

FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

# Counted by benchmarks/robustness.py through pytest's report; also handy when debugging.
SEEN = {"mutations": 0}

# --------------------------------------------------------------------------- mutations

_TOKEN = re.compile(r"\s+|[()]|[^\s()]+")
_CHARS = "()?:;-\n \t\"'`{}[]\\\x00éa1"
OPS = ("delete", "duplicate", "swap", "insert", "paren", "delete-token", "duplicate-token", "swap-tokens", "truncate")


def mutate(text: str, ops) -> str:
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
    SEEN["mutations"] += 1
    return text


OP = st.tuples(st.sampled_from(OPS), st.integers(0, 1 << 20), st.integers(0, 1 << 20), st.sampled_from(_CHARS))
MUTATIONS = st.lists(OP, min_size=1, max_size=8)


# --------------------------------------------------------------------------- malformed replies

JSON_CASES = [
    "{}", '{"predicates": 5}', '{"predicates": {"name": "x"}}', "3", '"text"', "null", "true", "[1, 2]",
    '[{"name": 5}]', '[{"name": ""}]', '[{"name": "x", "parameters": 5}]', '[{"name": "x", "parameters": "?a - b"}]',
    '[{"name": "x", "parameters": [5, null, {"name": {}}]}]', '[{"name": "x", "description": {"a": 1}}]',
    '[{"name": "x y z", "parameters": [{"type": 3}]}]', "[" * 5000, '{"a": ' * 3000, "[1, 2", '[{"name": "x"},]',
    '[{"name": "x", "parameters": {"a": "block"}}]', '[{"name": "x", "parameters": false}]', '{"predicates": [[]]}',
]
JSON_NOT_A_LIST = st.sampled_from(JSON_CASES)
TRUNCATED = st.builds(lambda text, cut: text[: cut % (len(text) + 1)], st.sampled_from([GOOD_REPLY, GOOD_CODE, GOOD_PLAN]),
                      st.integers(0, 10_000))
HUGE_CASES = [
    "(" * 100_000, ")" * 100_000, "[" * 100_000, "{" * 100_000, "```" * 30_000, "```pddl\n" * 10_000,
    "(define (domain d) " + "(and " * 20_000, "def f(:\n" * 20_000, "x" * 1_000_000, "[1," * 50_000,
    "(define (problem p) (:domain blocks) (:objects " + " ".join(f"o{i}" for i in range(20_000)) + ") (:init) (:goal (and)))",
    "\x00" * 10_000, "1. " + "(a) " * 50_000, "```x" * 30_000 + "\n", "```pddl\n(define (domain d)\n" * 5_000,
]
HUGE = st.sampled_from(HUGE_CASES)
REPLY = st.one_of(
    st.text(max_size=300),
    st.text(alphabet=_CHARS + "definedomainproblem", max_size=300),
    JSON_NOT_A_LIST.map(lambda j: f"```json\n{j}\n```"),
    JSON_NOT_A_LIST,
    TRUNCATED,
    st.builds(mutate, st.sampled_from([GOOD_REPLY, GOOD_CODE, GOOD_PLAN]), MUTATIONS),
)


def typed(exc: BaseException) -> None:
    """An expected failure: a typed CLIMB error with a message."""
    assert isinstance(exc, ClimbError), f"untyped {type(exc).__name__}: {exc}"
    assert exc.message and exc.message.strip(), f"{type(exc).__name__} without a message"


# --------------------------------------------------------------------------- PDDL checks


def run_checks(domain: str, problem: str | None) -> None:
    findings = checks.check_pddl(domain, problem, SKILLS, OBJECTS)
    assert isinstance(findings, list)
    for f in findings:
        assert isinstance(f, checks.Finding) and str(f).strip() and f.file in ("domain", "problem")
        assert len(f.message) < 20_000
    try:
        modules.domain_predicates(domain)
    except PDDLError as exc:
        typed(exc)
    pddl.requirements(domain)


def test_the_good_domain_and_problem_pass():
    assert checks.check_pddl(DOMAIN, PROBLEM, SKILLS, OBJECTS) == []


@FUZZ
@given(MUTATIONS)
def test_mutated_domain_gives_findings_not_exceptions(ops):
    run_checks(mutate(DOMAIN, ops), PROBLEM)


@FUZZ
@given(MUTATIONS, MUTATIONS)
def test_mutated_domain_and_problem_give_findings_not_exceptions(dops, pops):
    run_checks(mutate(DOMAIN, dops), mutate(PROBLEM, pops))


@FUZZ
@given(st.one_of(st.text(max_size=200), st.text(alphabet="() ;:?-definedomainproblemx\n", max_size=400), HUGE))
def test_random_text_as_pddl(text):
    run_checks(text, text)
    run_checks(DOMAIN, text)


# --------------------------------------------------------------------------- reply readers


def read_everything(text: str) -> None:
    for kind in ("domain", "problem"):
        found = replies.find_pddl(text, kind)
        assert found is None or isinstance(found, str)
        try:
            replies.require_pddl(text, kind)
        except ReplyError as exc:
            typed(exc)
    replies.find_json(text)
    funcs = replies.python_functions(text)
    assert all(isinstance(k, str) and isinstance(v, str) for k, v in funcs.items())
    try:
        plan = replies.find_plan(text)
        assert isinstance(plan, Plan) and len(plan) > 0
    except ReplyError as exc:
        typed(exc)
    for required in (False, True):
        try:
            preds = modules.parse_predicates(text, required=required)
            assert all(isinstance(p, Predicate) and p.name for p in preds)
        except ReplyError as exc:
            typed(exc)


@FUZZ
@given(REPLY)
def test_malformed_replies_through_every_reader(text):
    read_everything(text)


@pytest.mark.parametrize("text", HUGE_CASES, ids=[f"huge-{i}" for i in range(len(HUGE_CASES))])
def test_huge_replies_through_every_reader(text):
    read_everything(text)


@pytest.mark.parametrize("body", JSON_CASES, ids=[f"json-{i}" for i in range(len(JSON_CASES))])
def test_json_that_is_not_a_predicate_list(body):
    for text in (body, f"```json\n{body}\n```", f"Here:\n{body}\n"):
        read_everything(text)


# --------------------------------------------------------------------------- modules through LLMSession.ask


class _Hook:
    def llm_called(self, **kwargs):
        pass


def session(replies_: list[str], attempts: int = 1) -> LLMSession:
    backend = ReplayBackend(mode="scripted", replies=list(replies_))
    return LLMSession(backend, _Hook(), RunContext("fuzz", "/nonexistent", "climb"), Task("t", "stack b2 on b3"),
                      max_fix_attempts=attempts)


CTX = modules.ModuleContext("Blocks on a table.", SKILLS, "Put b2 on b3.", tuple(TaskObject(o, "block") for o in OBJECTS))
MODEL = WorldModel(DOMAIN, modules.domain_predicates(DOMAIN))
STATE = {"b1": {"clear": True}, "b2": {"clear": False}, "b3": {"clear": True}}


def no_errors(sources):
    return {}


def complain(sources):
    return {name: "runtime error (line 1): KeyError" for name in sources}


MODULES = {
    "generate": lambda s: modules.generate_domain_and_problem(s, CTX, "(no state)"),
    "generate-with-prior": lambda s: modules.generate_domain_and_problem(s, CTX, "(no state)", prior=MODEL),
    "update": lambda s: modules.update_predicates(s, CTX, MODEL, PROBLEM, Plan(()), "step 1 failed", "before", "after"),
    "repair": lambda s: modules.repair_plan(s, CTX, MODEL, PROBLEM, "step 1 failed", (), "(no state)"),
    "ground": lambda s: modules.ground_predicates(s, CTX, MODEL.predicates[:2], (), STATE, no_errors),
    "ground-failing": lambda s: modules.ground_predicates(s, CTX, MODEL.predicates[:1], (), STATE, complain),
    "plan": lambda s: modules.write_plan(s, CTX),
}


def ask_module(name: str, texts: list[str]):
    try:
        return MODULES[name](session(texts, attempts=len(texts) - 1))
    except ModuleFailed as exc:
        typed(exc)
        assert "no usable reply" in exc.message
        return None


@pytest.mark.parametrize("name", sorted(MODULES))
def test_each_module_takes_its_good_reply(name):
    good = {"generate": GOOD_REPLY, "generate-with-prior": GOOD_REPLY, "update": f"```json\n{PREDICATES_JSON}\n```",
            "repair": GOOD_REPLY, "ground": "```python\ndef on(state, a, b):\n    return False\n\ndef ontable(state, a):\n"
            "    return True\n```", "ground-failing": GOOD_CODE, "plan": GOOD_PLAN}[name]
    result = ask_module(name, [good])
    assert (result is None) == (name == "ground-failing")


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(sorted(MODULES)), st.lists(REPLY, min_size=1, max_size=2))
def test_modules_fed_malformed_replies_fail_typed(name, texts):
    ask_module(name, texts)


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(["generate", "repair"]), MUTATIONS, MUTATIONS)
def test_modules_fed_mutated_pddl_fail_typed_or_succeed(name, dops, pops):
    reply = f"Model.\n```pddl\n{mutate(DOMAIN, dops)}```\n```pddl\n{mutate(PROBLEM, pops)}```\n"
    result = ask_module(name, [reply])
    if result is not None:  # a mutation the checks accept must really be usable PDDL
        assert checks.check_pddl(result.domain, result.problem, SKILLS, OBJECTS) == []


def test_huge_replies_through_the_modules():
    for name in sorted(MODULES):
        for text in HUGE_CASES[::3]:
            ask_module(name, [text])
