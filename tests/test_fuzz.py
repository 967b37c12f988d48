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

import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from climb_core.pddl import checks as checks
from climb_core.loop import language_modules as modules
from climb_core.pddl import parsing as pddl
from climb_core.llm import replies as replies
from climb_core.errors import ClimbError, PDDLError
from climb_core.llm.session import ModuleFailed
from climb_core.llm.replies import ReplyError
from climb_core.types import Plan, Predicate

sys.path.insert(0, str(Path(__file__).parent))
from test_loop import FIXED_DOMAIN as DOMAIN, P01 as PROBLEM  # noqa: E402  the demo's good domain and problem
from climb_core.loop.mutations import (  # noqa: E402  the mutation corpus, shared with benchmarks/robustness.py
    CHARS as _CHARS, GOOD_CODE, GOOD_PLAN, HUGE_CASES, JSON_CASES, OBJECTS, OPS, PREDICATES_JSON, SKILLS,
    good_reply, module_calls, session,
)
from climb_core.loop.mutations import mutate as _mutate  # noqa: E402

GOOD_REPLY = good_reply(DOMAIN, PROBLEM)

FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

# Counted by benchmarks/robustness.py through pytest's report; also handy when debugging.
SEEN = {"mutations": 0}

# --------------------------------------------------------------------------- mutations

def mutate(text: str, ops) -> str:
    SEEN["mutations"] += 1
    return _mutate(text, ops)


OP = st.tuples(st.sampled_from(OPS), st.integers(0, 1 << 20), st.integers(0, 1 << 20), st.sampled_from(_CHARS))
MUTATIONS = st.lists(OP, min_size=1, max_size=8)


# --------------------------------------------------------------------------- malformed replies

JSON_NOT_A_LIST = st.sampled_from(JSON_CASES)
TRUNCATED = st.builds(lambda text, cut: text[: cut % (len(text) + 1)], st.sampled_from([GOOD_REPLY, GOOD_CODE, GOOD_PLAN]),
                      st.integers(0, 10_000))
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


MODULES = module_calls(DOMAIN, PROBLEM)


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
