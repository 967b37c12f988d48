"""Conformance checks: does a component behave as CLIMB expects of its kind?

:func:`climb_core.contracts.check_contract` only looks at a component's members; the
checks here also call them and look at what comes back. Plugin authors run them in
their own tests (and CI), one check per component they ship::

    from climb_core.testing import check_environment, check_task_suite

    def test_my_world_conforms():
        suite = MySuite()
        check_task_suite(suite)
        check_environment(MyWorld(suite=suite), suite.tasks()[0])

Two checks look at components together: :func:`check_skills_match_domain` (a skill
library against the ground-truth domain's actions) and
:func:`check_world_follows_domain`, which steps a task's ground-truth plan in the world
the way Gymnasium's ``check_env`` steps an environment, comparing what the world shows
with a PDDL simulation of the same plan. :func:`check_plugin` runs every check that
applies on the components an installed plugin registers (``climb-cli plugins check NAME``).

Each check returns ``None`` when the component conforms and raises
:class:`ConformanceError` (an ``AssertionError``, so pytest shows it as a failed
assertion) saying what does not conform and how to fix it otherwise.

This module imports nothing heavy at the top: unified-planning is imported only by the
checks that parse PDDL or validate a plan.
"""

from __future__ import annotations

import keyword
from collections.abc import Mapping, Sequence
from typing import Any, Callable

import attrs

__all__ = [
    "CheckResult",
    "ConformanceError",
    "NONSENSE_ACTION",
    "check_environment",
    "check_llm_backend",
    "check_method",
    "check_perception",
    "check_planner",
    "check_plugin",
    "check_skill_library",
    "check_state_schema",
    "check_skills_match_domain",
    "check_task_suite",
    "check_validator",
    "check_world_follows_domain",
    "corpus",
]

#: The name of the action :func:`check_environment` executes: no world has a skill by
#: that name, so executing it must fail with a message.
NONSENSE_ACTION = "climb_conformance_no_such_skill"

#: Seconds a planner may take on the conformance corpus (a four-step plan).
PLANNER_TIMEOUT_S = 60.0


class ConformanceError(AssertionError):
    """A component does not behave as its kind's contract says.

    The message names the component, what it did, and what to change.
    """


# --------------------------------------------------------------------------- helpers


def _who(kind: str, component: Any) -> str:
    """``environment LightsWorld``: how messages name the component under check."""
    cls = component if isinstance(component, type) else type(component)
    return f"{kind} {cls.__module__}.{cls.__qualname__}"


def _fail(kind: str, component: Any, what: str, fix: str) -> ConformanceError:
    return ConformanceError(f"{_who(kind, component)}: {what}\n  fix: {fix}")


def _contract(kind: str, component: Any) -> None:
    """The structural check compose makes, reported as a conformance failure."""
    from climb_core.contracts import KINDS, check_contract
    from climb_core.errors import ContractError

    try:
        check_contract(kind, component)
    except ContractError as exc:
        raise _fail(kind, component, exc.message,
                    f"add the missing members; climb_core.contracts.{KINDS[kind].__name__} lists them") from None


def _call(kind: str, component: Any, call: str, fn: Callable[[], Any], fix: str) -> Any:
    """``fn()``, with an exception it raises reported as a conformance failure."""
    try:
        return fn()
    except ConformanceError:
        raise
    except Exception as exc:
        raise _fail(kind, component, f"{call} raised {_typename(exc)}: {exc}", fix) from exc


def _expect_type(kind: str, component: Any, call: str, value: Any, expected: type, fix: str = "") -> None:
    if not isinstance(value, expected):
        raise _fail(kind, component, f"{call} returned {_typename(value)} {_short(value)}, not {_article(expected.__name__)}",
                    fix or f"return a climb_core.types.{expected.__name__}")


def _typename(value: Any) -> str:
    """``dict``, or ``numpy.bool`` for a type outside the builtins (so numpy's bool is
    not mistaken for Python's)."""
    cls = type(value)
    return cls.__qualname__ if cls.__module__ == "builtins" else f"{cls.__module__}.{cls.__qualname__}"


def _article(name: str) -> str:
    """``an Observation``, ``an LLMResponse``, ``a Plan``."""
    spelled = len(name) > 1 and name[1].isupper()  # an acronym: LLM reads "el-el-em"
    return f"an {name}" if name[0] in ("AEFHILMNORSX" if spelled else "AEIOU") else f"a {name}"


def _short(value: Any, limit: int = 120) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def corpus(name: str) -> str:
    """The text of a file of the shipped conformance corpus (``climb_core/testing_data``).

    ``blocks-domain.pddl`` (STRIPS blocksworld), ``blocks-solvable.pddl``,
    ``blocks-unsolvable.pddl`` and ``blocks-plan.txt`` (a valid plan of the solvable one).
    """
    from importlib.resources import files

    return files("climb_core").joinpath("testing_data", name).read_text(encoding="utf-8")


def _corpus_plan():
    from climb_core.types import GroundAction, Plan

    return Plan(tuple(GroundAction.parse(line) for line in corpus("blocks-plan.txt").splitlines() if line.strip()))


# --------------------------------------------------------------------------- environments


def check_environment(env: Any, task: Any) -> None:
    """Check an environment on one of its tasks.

    ``reset(task)`` returns an ``Observation``; ``objects()`` a sequence of
    ``TaskObject`` with distinct names; executing an action no world has
    (:data:`NONSENSE_ACTION`) returns ``ExecutionOutcome(ok=False)`` with a message
    instead of raising; ``observe()`` returns an ``Observation``; ``goal_reached()`` a
    ``bool``; and a second ``reset(task)`` works, since one environment runs every task
    of a run.

    :param env: the environment, built as compose would build it (with its suite).
    :param task: a task of the suite it acts out.
    """
    from climb_core.types import ExecutionOutcome, GroundAction, Observation, Task, TaskObject

    kind = "environment"
    if not isinstance(task, Task):
        raise TypeError(f"check_environment needs a climb_core.types.Task as its task, not {_typename(task)}")
    _contract(kind, env)

    obs = _call(kind, env, f"reset(task {task.id!r})", lambda: env.reset(task),
                "reset must set the world up for any task of its suite; raise ClimbError only for a task it cannot run")
    _expect_type(kind, env, "reset(task)", obs, Observation)

    objects = _call(kind, env, "objects()", env.objects, "objects() lists the current task's objects after reset")
    if isinstance(objects, (str, bytes)) or not isinstance(objects, Sequence):
        raise _fail(kind, env, f"objects() returned {_typename(objects)} {_short(objects)}, not a list of TaskObject",
                    "return a list (or tuple) of climb_core.types.TaskObject(name, type)")
    names = []
    for i, obj in enumerate(objects):
        if not isinstance(obj, TaskObject):
            raise _fail(kind, env, f"objects()[{i}] is {_typename(obj)} {_short(obj)}, not a TaskObject",
                        "wrap each object as climb_core.types.TaskObject(name, type)")
        if not isinstance(obj.name, str) or not obj.name:
            raise _fail(kind, env, f"objects()[{i}] has the name {obj.name!r}", "give every object a non-empty string name")
        names.append(obj.name)
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise _fail(kind, env, f"objects() names {', '.join(twice)} more than once",
                    "list each object of the task once; plans name objects by name")

    nonsense = GroundAction(NONSENSE_ACTION, tuple(names[:1]))
    outcome = _call(kind, env, f"execute({nonsense})", lambda: env.execute(nonsense),
                    "an action the world cannot carry out is an ExecutionOutcome(False, message), not an exception: "
                    "the message is what the language model reads when a plan fails")
    _expect_type(kind, env, f"execute({nonsense})", outcome, ExecutionOutcome)
    if outcome.ok:
        raise _fail(kind, env, f"execute({nonsense}) returned ok=True for an action no world has",
                    "check the action's name against the skills and fail an unknown one")
    if not isinstance(outcome.message, str) or not outcome.message.strip():
        raise _fail(kind, env, f"execute({nonsense}) failed without a message",
                    "say which action failed and why, e.g. ExecutionOutcome(False, f'{action}: no such skill; "
                    "the skills are ...')")

    observed = _call(kind, env, "observe()", env.observe, "observe() shows the current state after reset")
    _expect_type(kind, env, "observe()", observed, Observation)

    reached = _call(kind, env, "goal_reached()", env.goal_reached, "goal_reached() says whether the task's goal holds")
    if not isinstance(reached, bool):
        raise _fail(kind, env, f"goal_reached() returned {_typename(reached)} {_short(reached)}, not a bool",
                    "return a Python bool, e.g. bool(...) around a numpy comparison")

    again = _call(kind, env, f"a second reset(task {task.id!r})", lambda: env.reset(task),
                  "one environment runs every task of a run: reset must start afresh each time")
    _expect_type(kind, env, "a second reset(task)", again, Observation)


def check_state_schema(env: Any, task: Any, problems: Callable[[Mapping[str, Any]], Sequence[str]],
                       actions: Sequence[Any] = (), schema: str = "the state schema") -> None:
    """Check that every state an environment reports follows a documented schema: the
    state of ``reset(task)``'s observation, of ``observe()``, and of ``observe()`` after
    each of ``actions`` (whatever their outcomes).

    A family of worlds that share grounding functions shares a schema: e.g. every
    tabletop world's state follows ``climb_tabletop.state``, checked by
    ``check_state_schema(world, task, climb_tabletop.state.problems, schema="the tabletop state")``.

    :param env: the environment, built as compose would build it.
    :param task: a task of its suite.
    :param problems: the schema's checker: a state -> what in it does not follow the
        schema, one message per problem naming its key (empty: it follows).
    :param actions: ``GroundAction`` values to execute after the reset, each state checked.
    :param schema: how messages name the schema.
    """
    from climb_core.types import Observation

    kind = "environment"
    _contract(kind, env)

    def check(when: str, observation: Any) -> None:
        _expect_type(kind, env, when, observation, Observation)
        found = list(problems(observation.state))
        if found:
            raise _fail(kind, env, f"the state after {when} does not follow {schema}: " + "; ".join(found[:6])
                        + (f" (and {len(found) - 6} more)" if len(found) > 6 else ""),
                        f"report the state as {schema} describes it; grounding functions written for one world of "
                        "the family read every other's")

    check(f"reset(task {task.id!r})", _call(kind, env, f"reset(task {task.id!r})", lambda: env.reset(task),
                                             "reset must set the world up for any task of its suite"))
    check("observe()", _call(kind, env, "observe()", env.observe, "observe() shows the current state after reset"))
    for action in actions:
        _call(kind, env, f"execute({action})", lambda: env.execute(action), "a failed action is an outcome, not an exception")
        check(f"execute({action}) and observe()", _call(kind, env, "observe()", env.observe, "observe() shows the state"))


# --------------------------------------------------------------------------- planners and validators


def check_planner(planner: Any, timeout_s: float = PLANNER_TIMEOUT_S) -> None:
    """Check a planner on the shipped STRIPS blocksworld corpus.

    ``supported_requirements`` is a frozenset of lower-case ``:``-prefixed flags
    including ``:strips``; the solvable problem comes back ``SOLVED`` with a plan that
    :class:`climb_core.pddl.plan_validator.UPValidator` accepts; the unsolvable one comes back
    with any other status and a message saying why.

    :param timeout_s: passed to ``solve``; the corpus takes well under a second.
    """
    from climb_core.types import Plan, PlannerResult, PlanStatus
    from climb_core.pddl.plan_validator import UPValidator

    kind = "planner"
    _contract(kind, planner)
    flags = planner.supported_requirements
    if not isinstance(flags, frozenset):
        raise _fail(kind, planner, f"supported_requirements is {_typename(flags)} {_short(flags)}, not a frozenset",
                    'declare it as frozenset({":strips", ":typing", ...})')
    bad = sorted(str(f) for f in flags if not isinstance(f, str) or not f.startswith(":") or f != f.lower())
    if bad:
        raise _fail(kind, planner, f"supported_requirements holds {', '.join(bad)}",
                    'write each flag as PDDL does, lower case with its colon: ":strips", ":negative-preconditions"')
    if ":strips" not in flags:
        raise _fail(kind, planner, "supported_requirements lacks :strips",
                    "every CLIMB planner takes STRIPS domains; add \":strips\"")

    domain = corpus("blocks-domain.pddl")
    for which in ("solvable", "unsolvable"):
        problem = corpus(f"blocks-{which}.pddl")
        call = f"solve(<conformance blocksworld>, <{which} problem>)"
        result = _call(kind, planner, call, lambda: planner.solve(domain, problem, timeout_s=timeout_s),
                       "solve reports failures as a PlannerResult with a status and a message, not an exception")
        _expect_type(kind, planner, call, result, PlannerResult)
        if not isinstance(result.status, PlanStatus):
            raise _fail(kind, planner, f"{call} returned the status {result.status!r}, not a PlanStatus",
                        "use climb_core.types.PlanStatus.SOLVED / UNSOLVABLE / TIMEOUT / UNSUPPORTED / ERROR")
        if which == "solvable":
            if result.status is not PlanStatus.SOLVED:
                raise _fail(kind, planner, f"{call} returned {result.status.value}: {result.message or '(no message)'}",
                            "a planner must solve a two-block STRIPS problem; "
                            "see climb_core/testing_data/blocks-solvable.pddl")
            if not isinstance(result.plan, Plan):
                raise _fail(kind, planner, f"{call} is SOLVED but its plan is {type(result.plan).__name__}, not a Plan",
                            "return PlannerResult(PlanStatus.SOLVED, Plan((GroundAction(name, args), ...)))")
            verdict = UPValidator().validate(domain, problem, result.plan)
            if not verdict.valid:
                steps = "; ".join(str(a) for a in result.plan.actions) or "(empty)"
                raise _fail(kind, planner, f"{call} returned a plan that does not solve it: {steps} - {verdict.reason}",
                            "return the planner's actions in order, named as in the domain, with lower-case object names")
        else:
            if result.status is PlanStatus.SOLVED:
                raise _fail(kind, planner, f"{call} returned SOLVED for a problem without a plan",
                            "return UNSOLVABLE when the search space is exhausted (or TIMEOUT / ERROR), never SOLVED")
            if not isinstance(result.message, str) or not result.message.strip():
                raise _fail(kind, planner, f"{call} returned {result.status.value} without a message",
                            "say why in PlannerResult.message, e.g. 'the planner proved no plan exists'")


def check_validator(validator: Any) -> None:
    """Check a plan validator on the shipped STRIPS blocksworld corpus.

    The corpus's valid plan is valid with no ``failing_step``; a plan whose second
    action is not applicable is invalid with ``failing_step == 1`` and a reason; a plan
    that applies but stops short of the goal is invalid with a reason.
    """
    from climb_core.types import GroundAction, Plan, ValidationResult

    kind = "validator"
    _contract(kind, validator)
    domain, problem = corpus("blocks-domain.pddl"), corpus("blocks-solvable.pddl")
    good = _corpus_plan()
    # The hand holds a after the first step, so picking b up is not applicable.
    broken = Plan((GroundAction("unstack", ("a", "b")), GroundAction("pickup", ("b",))))
    short = Plan(good.actions[:2])
    cases = (
        ("the valid plan", good, True, None),
        ("a plan whose step 2 (pickup b) is not applicable", broken, False, 1),
        ("a plan that stops before the goal", short, False, None),
    )
    for label, plan, valid, failing in cases:
        call = f"validate(<conformance blocksworld>, {label})"
        result = _call(kind, validator, call, lambda: validator.validate(domain, problem, plan),
                       "validate reports an invalid plan as ValidationResult(False, ...), not an exception")
        _expect_type(kind, validator, call, result, ValidationResult)
        if result.valid is not valid:
            raise _fail(kind, validator, f"{call} returned valid={result.valid!r} ({result.reason or 'no reason'})",
                        "a plan is valid exactly when every step is applicable in turn and the goal holds at the end")
        if valid:
            if result.failing_step is not None:
                raise _fail(kind, validator, f"{call} is valid but names failing_step={result.failing_step!r}",
                            "leave failing_step None for a valid plan")
            continue
        if not isinstance(result.reason, str) or not result.reason.strip():
            raise _fail(kind, validator, f"{call} is invalid without a reason",
                        "say why in ValidationResult.reason: which step, which condition did not hold")
        if failing is not None and result.failing_step != failing:
            raise _fail(kind, validator, f"{call} names failing_step={result.failing_step!r}, not {failing}",
                        "failing_step is the 0-based index of the first action that is not applicable")


# --------------------------------------------------------------------------- language models and perception


def check_llm_backend(backend: Any) -> None:
    """Check a language-model backend with one tiny request.

    ``complete`` returns an ``LLMResponse`` whose ``text`` is a str and ``usage`` a
    ``TokenUsage`` of non-negative ints. The request is really sent: give a backend
    configured to answer it (a scripted replay backend, or one pointed at a server).
    """
    from climb_core.errors import LLMError
    from climb_core.types import LLMRequest, LLMResponse, Message, TokenUsage

    kind = "llm backend"
    _contract("llm_backend", backend)
    request = LLMRequest(
        (Message("system", "You are a conformance check."), Message("user", "Reply with the single word: ok")),
        temperature=0.0,
        max_tokens=16,
        module="conformance",
    )
    try:
        response = backend.complete(request)
    except LLMError as exc:
        # The backend did what the contract asks (a typed error); it was not set up to answer.
        raise _fail(kind, backend, f"complete(<a one-line request>) raised {_typename(exc)}: {exc.message}",
                    "pass a backend configured to answer (a scripted replay backend with a reply, "
                    "or a server backend with its server running and api_base set)") from exc
    except Exception as exc:
        raise _fail(kind, backend, f"complete(<a one-line request>) raised {_typename(exc)}: {exc}",
                    "catch the library's own exceptions and raise a subclass of climb_core.errors.LLMError "
                    "(LLMConnectionError, LLMTimeoutError, LLMResponseError, ...)") from exc
    call = "complete(<a one-line request>)"
    _expect_type(kind, backend, call, response, LLMResponse)
    if not isinstance(response.text, str):
        raise _fail(kind, backend, f"{call} returned text of type {type(response.text).__name__}, not str",
                    "put the reply's text in LLMResponse.text ('' for an empty reply)")
    if not isinstance(response.usage, TokenUsage):
        raise _fail(kind, backend, f"{call} returned usage {_short(response.usage)}, not a TokenUsage",
                    "report tokens as climb_core.types.TokenUsage(prompt_tokens, completion_tokens) (zeros if unknown)")
    for field in ("prompt_tokens", "completion_tokens"):
        value = getattr(response.usage, field)
        if not isinstance(value, int) or isinstance(value, bool) or value < 0:
            raise _fail(kind, backend, f"{call} returned usage.{field}={value!r}",
                        "token counts are non-negative ints (0 when the provider does not say)")


def check_perception(perception: Any, observation: Any) -> None:
    """Check a perception component on one observation: ``perceive`` returns a
    mapping with string keys.

    :param observation: an ``Observation`` from the environment it is meant for.
    """
    from climb_core.types import Observation

    kind = "perception"
    if not isinstance(observation, Observation):
        raise TypeError(f"check_perception needs a climb_core.types.Observation, not {_typename(observation)}")
    _contract(kind, perception)
    state = _call(kind, perception, "perceive(observation)", lambda: perception.perceive(observation),
                  "perceive reads what it can from the observation; it should not fail on an observation of its world")
    if not isinstance(state, Mapping):
        raise _fail(kind, perception, f"perceive(observation) returned {_typename(state)} {_short(state)}, not a mapping",
                    "return a dict of the state: {'objects': {...}, 'gripper': {...}}")
    bad = [k for k in state if not isinstance(k, str)]
    if bad:
        raise _fail(kind, perception, f"perceive(observation) returned non-string keys {_short(bad)}",
                    "grounding functions read the state by string keys; use str keys")


# --------------------------------------------------------------------------- skills and suites


def check_skill_library(skills: Any) -> None:
    """Check a skill library: ``skills()`` is a non-empty sequence of ``Skill`` with
    distinct Python-identifier names, identifier parameter names and non-empty
    docstrings, each signature is valid Python, and ``implementation(name)`` is a
    callable or ``None`` for each skill.
    """
    import ast

    from climb_core.types import Skill, SkillParameter

    kind = "skill library"
    _contract("skill_library", skills)
    listed = _call(kind, skills, "skills()", skills.skills, "skills() lists the robot's skills; it should not fail")
    _nonempty_sequence_of(kind, skills, "skills()", listed, Skill, "return a tuple of climb_core.types.Skill",
                          "a library needs at least one skill for plans to use",
                          "describe each skill as climb_core.types.Skill(name, parameters, docstring)")
    seen: set[str] = set()
    for i, skill in enumerate(listed):
        where = f"skill {skill.name!r}"
        if not isinstance(skill.name, str) or not skill.name.isidentifier() or keyword.iskeyword(skill.name):
            raise _fail(kind, skills, f"{where} is not a Python identifier",
                        "the language model reads skills as Python functions: use names like pick_up, not pick-up")
        if skill.name in seen:
            raise _fail(kind, skills, f"{where} is listed twice", "give every skill a distinct name")
        seen.add(skill.name)
        if not isinstance(skill.docstring, str) or not skill.docstring.strip():
            raise _fail(kind, skills, f"{where} has no docstring",
                        "say in a sentence what the skill does; the language model reads it to write the domain")
        params = []
        for p in skill.parameters:
            if not isinstance(p, SkillParameter):
                raise _fail(kind, skills, f"{where} has a parameter {_short(p)} that is not a SkillParameter",
                            "write parameters as climb_core.types.SkillParameter(name, type)")
            if not isinstance(p.name, str) or not p.name.isidentifier() or keyword.iskeyword(p.name):
                raise _fail(kind, skills, f"{where} has the parameter name {p.name!r}, not a Python identifier",
                            "use names like from_ or target")
            params.append(p.name)
        if len(set(params)) != len(params):
            raise _fail(kind, skills, f"{where} repeats a parameter name: {', '.join(params)}",
                        "give each parameter a distinct name")
        for shown in (skill.signature, skill.typed_signature):  # valid Python: the names and types read as a signature
            try:
                ast.parse(shown)
            except SyntaxError as exc:
                raise _fail(kind, skills, f"{where}: its signature is not valid Python ({exc.msg}):\n{shown}",
                            "remove backslashes or quotes from the docstring, or from a parameter's type, that "
                            "break the generated source") from None
        impl = _call(kind, skills, f"implementation({skill.name!r})", lambda: skills.implementation(skill.name),
                     "implementation(name) returns the callable behind the skill, or None when the world simulates it")
        if impl is not None and not callable(impl):
            raise _fail(kind, skills, f"implementation({skill.name!r}) returned {_typename(impl)} {_short(impl)}",
                        "return a callable, or None when the environment carries the skill out itself")


def check_task_suite(suite: Any) -> None:
    """Check a task suite: a non-empty ``name``, ``domain_description`` and
    ``skill_library``; ``ground_truth_domain`` ``None`` or PDDL that parses; ``tasks()``
    a non-empty sequence of ``Task`` with distinct non-empty ids and texts; each task's
    ``problem_pddl``, where given, parses with the ground-truth domain.
    """
    from climb_core.errors import PDDLError
    from climb_core.types import Task

    kind = "task suite"
    _contract("task_suite", suite)
    for attr in ("name", "domain_description", "skill_library"):
        value = getattr(suite, attr)
        if not isinstance(value, str) or not value.strip():
            raise _fail(kind, suite, f"{attr} is {_short(value)}, not a non-empty string",
                        {"name": "name the suite as runs and reports should call it",
                         "domain_description": "describe the domain in words; the language model reads it",
                         "skill_library": "name the registered skill library its tasks are acted out with"}[attr])
    domain = suite.ground_truth_domain
    if domain is not None:
        if not isinstance(domain, str) or not domain.strip():
            raise _fail(kind, suite, f"ground_truth_domain is {_short(domain)}",
                        "give PDDL domain text, or None when the suite has no ground truth")
        from climb_core.pddl.parsing import parse_domain

        try:
            parse_domain(domain)
        except PDDLError as exc:
            raise _fail(kind, suite, f"ground_truth_domain does not parse: {exc.message}",
                        exc.hint or "fix the domain PDDL") from None
    tasks = _call(kind, suite, "tasks()", suite.tasks, "tasks() should list the suite's tasks without failing")
    _nonempty_sequence_of(kind, suite, "tasks()", tasks, Task, "return a list (or tuple) of climb_core.types.Task",
                          "a suite needs at least one task", "describe each task as climb_core.types.Task(id, text, ...)")
    ids: set[str] = set()
    for i, task in enumerate(tasks):
        if not isinstance(task.id, str) or not task.id.strip():
            raise _fail(kind, suite, f"tasks()[{i}] has the id {task.id!r}", "give every task a non-empty string id")
        if task.id in ids:
            raise _fail(kind, suite, f"task id {task.id!r} is used twice", "give every task a distinct id (p01, p02, ...)")
        ids.add(task.id)
        if not isinstance(task.text, str) or not task.text.strip():
            raise _fail(kind, suite, f"task {task.id!r} has no text", "say the task in words; the language model reads it")
        if task.problem_pddl is None:
            continue
        if not isinstance(task.problem_pddl, str):
            raise _fail(kind, suite, f"task {task.id!r} has problem_pddl of type {type(task.problem_pddl).__name__}",
                        "give the problem as PDDL text, or None")
        if domain is None:
            continue  # nothing to parse it against
        from climb_core.pddl.parsing import parse_problem

        try:
            parse_problem(domain, task.problem_pddl)
        except PDDLError as exc:
            raise _fail(kind, suite, f"task {task.id!r}: its problem_pddl does not parse with the ground-truth domain: "
                        f"{exc.message}", exc.hint or "fix the problem PDDL") from None


def _nonempty_sequence_of(kind, component, call: str, value, item_type: type, fix_type: str, fix_empty: str,
                          fix_item: str) -> None:
    """Fail unless ``value`` (what ``call`` returned) is a non-empty sequence of ``item_type``."""
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence):
        raise _fail(kind, component, f"{call} returned {_typename(value)} {_short(value)}, not a sequence of "
                    f"{item_type.__name__}", fix_type)
    if not value:
        raise _fail(kind, component, f"{call} returned no {call.rstrip('()')}", fix_empty)
    for i, item in enumerate(value):
        if not isinstance(item, item_type):
            raise _fail(kind, component, f"{call}[{i}] is {_typename(item)} {_short(item)}, not a {item_type.__name__}",
                        fix_item)


# --------------------------------------------------------------------------- components together


def _domain_actions(domain: str) -> dict[str, tuple[str, int]]:
    """``{normalised name: (PDDL name, arity)}`` of a domain's actions."""
    from climb_core.pddl.parsing import parse_domain

    return {a.name.lower().replace("-", "_"): (a.name, len(a.parameters)) for a in parse_domain(domain).actions}


def check_skills_match_domain(skills: Any, domain: str, *, extra_skills: bool = False) -> None:
    """Check that a skill library matches a ground-truth domain's actions: every action
    has a skill of the same name (``pick-up`` matches ``pick_up``) and arity, and, unless
    ``extra_skills``, every skill is an action of the domain.

    The language model writes its domain from the skills, and plans are acted out and
    scored by name and arity; a skill missing, or with another arity, makes every plan
    that uses it fail in the world.

    :param skills: the skill library.
    :param domain: the ground-truth domain PDDL (``suite.ground_truth_domain``).
    :param extra_skills: accept skills the domain has no action for.
    """
    from climb_core.errors import PDDLError

    kind = "skill library"
    _contract("skill_library", skills)
    try:
        actions = _domain_actions(domain)
    except PDDLError as exc:
        raise TypeError(f"check_skills_match_domain needs a domain that parses: {exc.message}") from None
    listed = _call(kind, skills, "skills()", skills.skills, "skills() lists the robot's skills; it should not fail")
    by_name = {str(getattr(k, "name", "")).lower().replace("-", "_"): k for k in listed}
    problems = []
    for norm, (pddl_name, arity) in sorted(actions.items()):
        skill = by_name.get(norm)
        if skill is None:
            problems.append(f"the domain's action {pddl_name} ({arity} parameter{'s' if arity != 1 else ''}) has no skill")
        elif len(skill.parameters) != arity:
            params = ", ".join(p.name for p in skill.parameters)
            problems.append(f"skill {skill.name}({params}) takes {len(skill.parameters)} parameter"
                            f"{'s' if len(skill.parameters) != 1 else ''}; the domain's {pddl_name} takes {arity}")
    if not extra_skills:
        problems += [f"skill {k.name} is no action of the domain; its actions are {', '.join(n for n, _ in sorted(actions.values()))}"
                     for norm, k in by_name.items() if norm not in actions]
    if problems:
        raise _fail(kind, skills, "does not match the ground-truth domain: " + "; ".join(problems),
                    "name each skill as the domain's action (hyphens become underscores) with one parameter per "
                    "action parameter, in the same order")


def _norm_atom(atom: str) -> str:
    return " ".join(str(atom).lower().replace("(", " ( ").replace(")", " ) ").split()).replace("( ", "(").replace(" )", ")")


def _default_planner(host: Any = None) -> Any:
    """A planner to find ground-truth plans with: an installed ``fast-downward`` or ``pyperplan``."""
    from climb_core.plugins import get_host

    host = host if host is not None else get_host()
    for name in ("fast-downward", "pyperplan"):
        if name in host.names("planner"):
            return host.get("planner", name).factory()
    raise TypeError("check_world_follows_domain needs a plan or a planner, and neither fast-downward nor pyperplan "
                    "is installed; pass plan= or planner=")


def check_world_follows_domain(env: Any, task: Any, domain: str, *, plan: Any = None, planner: Any = None) -> None:
    """Step a task's ground-truth plan in the world and compare it with the domain.

    The plan (``plan``, or one ``planner`` finds for the task's ``problem_pddl``) is
    simulated with the ground-truth domain alongside the world: after ``reset(task)``
    and after every action, each of which the world must carry out (``ok=True``),
    ``observe()`` is compared with the simulation, and at the end ``goal_reached()``
    must be ``True``.

    - A **logical world** reports the true atoms (``Observation.atoms``); they must be
      exactly the simulation's after every step.
    - A **continuous world** reports a state (and/or camera images) and no atoms; there
      is nothing to compare step by step, so the plan must run and reach the goal.

    An observation with neither state, atoms nor images fails: the loop would have
    nothing to compare its model with.

    :param env: the environment, built as compose builds it (with its suite and skills).
    :param task: a task with ``problem_pddl``.
    :param domain: the ground-truth domain PDDL (``suite.ground_truth_domain``).
    :param plan: the plan to step; by default one ``planner`` finds.
    :param planner: a planner component; by default an installed fast-downward or pyperplan.
    """
    from climb_core.pddl.parsing import Simulation
    from climb_core.types import ExecutionOutcome, Observation, Plan, Task

    kind = "environment"
    if not isinstance(task, Task) or not task.problem_pddl:
        raise TypeError("check_world_follows_domain needs a climb_core.types.Task with problem_pddl")
    _contract(kind, env)
    if plan is None:
        solver = planner if planner is not None else _default_planner()
        found = solver.solve(domain, task.problem_pddl)
        if not found.solved:
            raise TypeError(f"the planner found no ground-truth plan for task {task.id!r} ({found.status.value}: "
                            f"{found.message}); pass plan=")
        plan = found.plan
    if not isinstance(plan, Plan):
        raise TypeError(f"plan must be a climb_core.types.Plan, not {_typename(plan)}")
    sim = Simulation(domain, task.problem_pddl)

    def compare(obs: Any, where: str) -> bool:
        """Compare one observation with the simulation; ``True`` when it has atoms."""
        _expect_type(kind, env, f"observe() {where}", obs, Observation)
        if not obs.atoms and not obs.state and not obs.images:
            raise _fail(kind, env, f"observe() {where} shows no state, no atoms and no images",
                        "a logical world returns Observation(atoms=...) with the true atoms; a continuous one "
                        "Observation(state=...) and/or images")
        if not obs.atoms:
            return False
        world = {_norm_atom(a) for a in obs.atoms}
        truth = {_norm_atom(a) for a in sim.atoms()}
        if world != truth:
            missing, extra = sorted(truth - world), sorted(world - truth)
            parts = []
            if missing:
                parts.append(f"lacks {' '.join(missing)}, which hold in the domain's simulation")
            if extra:
                parts.append(f"shows {' '.join(extra)}, which the domain's simulation does not")
            raise _fail(kind, env, f"observe().atoms {where} " + "; ".join(parts),
                        "report every atom that holds, as the ground-truth domain names it, or make the world "
                        "or the domain agree")
        return True

    first = _call(kind, env, f"reset(task {task.id!r})", lambda: env.reset(task), "reset sets the world up for the task")
    _expect_type(kind, env, "reset(task)", first, Observation)
    logical = compare(_call(kind, env, "observe()", env.observe, "observe() shows the state after reset"), "after reset")
    for step, action in enumerate(plan.actions):
        where = f"after step {step + 1} {action}"
        predicted = sim.apply(action)
        if not predicted.ok:
            raise TypeError(f"step {step + 1} of the plan, {action}, is not applicable in the domain: {predicted.message}")
        outcome = _call(kind, env, f"execute({action}) at step {step + 1} of the ground-truth plan", lambda: env.execute(action),
                        "an action the world cannot carry out is an ExecutionOutcome(False, message), not an exception")
        _expect_type(kind, env, f"execute({action})", outcome, ExecutionOutcome)
        if not outcome.ok:
            raise _fail(kind, env, f"refused step {step + 1} of the ground-truth plan, {action}: {outcome.message}",
                        "every plan valid in the ground-truth domain must run in the world; make the skill (or the "
                        "domain) agree with what the world does")
        obs = _call(kind, env, f"observe() {where}", env.observe, "observe() shows the state after an action")
        if compare(obs, where) != logical:
            raise _fail(kind, env, f"observe() {where} {'lacks' if logical else 'has'} atoms, unlike after reset",
                        "a world is logical (atoms) or continuous (no atoms) for the whole task")
    reached = _call(kind, env, "goal_reached()", env.goal_reached, "goal_reached() says whether the task's goal holds")
    if reached is not True:
        raise _fail(kind, env, f"goal_reached() is {_short(reached)} after the whole ground-truth plan of task {task.id!r} "
                    f"({len(plan.actions)} actions)", "goal_reached must say True once the task's goal holds in the world")
    if not sim.goal_holds():  # pragma: no cover - a planner's plan reaches the goal
        raise TypeError(f"the plan does not reach task {task.id!r}'s goal in the domain")


def check_method(method: Any, name: str = "") -> None:
    """Check a method: the contract's members, ``needs_llm`` and ``needs_domain`` bools,
    and ``variants`` a sequence of ``MethodVariant`` naming this method.

    :param name: the name it is registered under (checked against each variant's ``method``).
    """
    from climb_core.types import MethodVariant

    kind = "method"
    _contract(kind, method)
    for attr in ("needs_llm", "needs_domain"):
        if not isinstance(getattr(method, attr), bool):
            raise _fail(kind, method, f"{attr} is {_short(getattr(method, attr))}, not a bool",
                        f"declare {attr} = True or False")
    variants = method.variants
    if isinstance(variants, (str, bytes)) or not isinstance(variants, Sequence):
        raise _fail(kind, method, f"variants is {_typename(variants)}, not a sequence",
                    "declare variants = (MethodVariant(...), ...), or () for none")
    for v in variants:
        if not isinstance(v, MethodVariant):
            raise _fail(kind, method, f"variants holds {_short(v)}, not a MethodVariant",
                        "declare each as climb_core.types.MethodVariant(name, method, max_rollouts=..., continual=...)")
        if name and v.method != name:
            raise _fail(kind, method, f"variant {v.name!r} names the method {v.method!r}, not {name!r}",
                        f"a method declares its own variants: MethodVariant({v.name!r}, {name!r}, ...)")
        if not isinstance(v.max_rollouts, int) or v.max_rollouts < 1:
            raise _fail(kind, method, f"variant {v.name!r} allows {v.max_rollouts!r} rollouts", "allow at least 1")


# --------------------------------------------------------------------------- a whole plugin


@attrs.frozen
class CheckResult:
    """One check of :func:`check_plugin` on one component: ``status`` is ``"ok"``,
    ``"fail"`` (``message`` says what and how to fix it) or ``"skip"`` (why it could
    not run)."""

    kind: str
    name: str
    check: str
    status: str
    message: str = ""

    def line(self) -> str:
        """``ok    task suite lights: check_task_suite``, for the console."""
        text = f"{self.status:<5} {self.kind.replace('_', ' ')} {self.name}: {self.check}"
        return text + (f"\n      {self.message.replace(chr(10), chr(10) + '      ')}" if self.message else "")


def check_plugin(name: str, host: Any = None, *, suite: str | None = None, skills: str | None = None,
                 tasks: int = 1) -> list[CheckResult]:
    """Run every conformance check that applies on the components plugin ``name``
    registered (``climb-cli plugins check NAME``).

    Components are built as compose builds them, with their default settings (one that
    needs settings is skipped, saying which). Task suites get :func:`check_task_suite`;
    skill libraries :func:`check_skill_library`, and :func:`check_skills_match_domain`
    against each of the plugin's suites that acts its tasks out with them;
    environments :func:`check_environment` and :func:`check_world_follows_domain` on the
    first ``tasks`` tasks of each of the plugin's suites (or of ``suite``); perception
    :func:`check_perception` on an observation of the plugin's own world; planners,
    validators and methods their own checks. LLM backends are skipped: they need a
    backend set up to answer (run :func:`check_llm_backend` in your tests).

    :param name: the plugin's name (its entry point's name) or its distribution.
    :param host: the plugin host; by default the installed plugins.
    :param suite: a registered task suite to check the plugin's environments on, for a
        plugin that registers worlds but no suite.
    :param skills: the registered skill library to act with in the plugin's worlds; by
        default each suite's own (``skill_library``).
    :param tasks: how many tasks of each suite to step ground-truth plans of.
    :raises UnknownComponentError: no plugin of that name is installed.
    """
    from climb_core.errors import ClimbError, UnknownComponentError
    from climb_core.plugins import did_you_mean, get_host
    from climb_core.system.spec import ComponentSpec
    from climb_core.system.compose import build_component

    host = host if host is not None else get_host()
    infos = host.plugins()
    info = next((i for i in infos if i.name == name), None) or next((i for i in infos if i.distribution == name), None)
    if info is None:
        choices = sorted({i.name for i in infos} | {i.distribution for i in infos})
        raise UnknownComponentError(f"no plugin named {name!r}{did_you_mean(name, choices)}; installed: {', '.join(choices)}",
                                    hint="the name is the plugin's entry point name or its distribution; see `climb-cli plugins list`")
    results: list[CheckResult] = []
    mine: dict[str, list[str]] = {}
    for kind, comp in info.components:
        mine.setdefault(kind, []).append(comp)
    for error in info.errors:
        results.append(CheckResult("plugin", info.name, "loading and registering", "fail", error))

    def run(kind: str, comp: str, check: str, fn: Callable[[], Any]) -> Any:
        try:
            value = fn()
        except ConformanceError as exc:
            results.append(CheckResult(kind, comp, check, "fail", str(exc)))
        except ClimbError as exc:
            results.append(CheckResult(kind, comp, check, "skip", exc.message + (f" (hint: {exc.hint})" if exc.hint else "")))
        except TypeError as exc:  # a check that could not be set up (no plan, no planner)
            results.append(CheckResult(kind, comp, check, "skip", str(exc)))
        except Exception as exc:
            results.append(CheckResult(kind, comp, check, "fail", f"{_typename(exc)}: {exc}"))
        else:
            results.append(CheckResult(kind, comp, check, "ok"))
            return value
        return None

    def build(kind: str, comp: str, **context: Any) -> Any:
        return build_component(host, ComponentSpec(kind, kind, comp), **context)

    def built(kind: str, comp: str, **context: Any) -> Any:
        """The component, or ``None`` with a skip saying why it could not be built."""
        try:
            return build(kind, comp, **context)
        except ClimbError as exc:
            results.append(CheckResult(kind, comp, "building it with its default settings", "skip", exc.message))
        except Exception as exc:
            results.append(CheckResult(kind, comp, "building it with its default settings", "fail", f"{_typename(exc)}: {exc}"))
        return None

    suites = {}
    for comp in mine.get("task_suite", []):
        obj = built("task_suite", comp)
        if obj is None:
            continue
        run("task_suite", comp, "check_task_suite", lambda: check_task_suite(obj))
        if results[-1].status == "ok":  # a suite that does not conform is no ground to check worlds on
            suites[comp] = obj
    if suite is not None and suite not in suites:
        obj = built("task_suite", suite)
        if obj is not None:
            suites[suite] = obj

    def skills_for(s: Any) -> Any:
        return build("skill_library", skills or s.skill_library, suite=s)

    for comp in mine.get("skill_library", []):
        served = [s for s in suites.values() if s.skill_library == comp]
        obj = built("skill_library", comp, **({"suite": served[0]} if served else {}))
        if obj is not None:
            run("skill_library", comp, "check_skill_library", lambda: check_skill_library(obj))
        for s in served:
            if s.ground_truth_domain:
                lib = built("skill_library", comp, suite=s)
                if lib is not None:
                    run("skill_library", comp, f"check_skills_match_domain (suite {s.name})",
                        lambda: check_skills_match_domain(lib, s.ground_truth_domain))
    observation = None
    planner = None  # found once, for every ground-truth plan
    for comp in mine.get("environment", []):
        if not suites:
            results.append(CheckResult("environment", comp, "check_environment", "skip",
                                       "the plugin registers no task suite to run the world on; pass --suite NAME"))
            continue
        for sname, s in suites.items():
            try:
                lib = skills_for(s)
            except ClimbError as exc:
                results.append(CheckResult("environment", comp, f"on suite {sname}", "skip",
                                           f"skill library {skills or s.skill_library!r}: {exc.message}"))
                continue
            env = built("environment", comp, suite=s, skills=lib)
            if env is None:
                continue
            try:
                every = list(s.tasks())
                run("environment", comp, f"check_environment (suite {sname}, task {every[0].id})",
                    lambda: check_environment(env, every[0]))
                for task in every[:max(tasks, 0)]:
                    if not (s.ground_truth_domain and task.problem_pddl):
                        results.append(CheckResult("environment", comp, f"check_world_follows_domain (suite {sname}, "
                                                   f"task {task.id})", "skip", "the task has no ground-truth domain and problem"))
                        continue
                    if planner is None:
                        try:
                            planner = _default_planner(host)
                        except TypeError as exc:
                            results.append(CheckResult("environment", comp, "check_world_follows_domain", "skip", str(exc)))
                            break
                    run("environment", comp, f"check_world_follows_domain (suite {sname}, task {task.id})",
                        lambda: check_world_follows_domain(env, task, s.ground_truth_domain, planner=planner))
                if observation is None:
                    observation = env.reset(every[0])
            finally:
                close = getattr(env, "close", None)
                if callable(close):
                    close()
    for comp in mine.get("perception", []):
        obj = built("perception", comp)
        if obj is None:
            continue
        if observation is None:
            results.append(CheckResult("perception", comp, "check_perception", "skip",
                                       "the plugin registers no world to take an observation from; "
                                       "run check_perception(perception, observation) in your tests"))
            continue
        run("perception", comp, "check_perception", lambda: check_perception(obj, observation))
    for comp in mine.get("planner", []):
        obj = built("planner", comp)
        if obj is not None:
            run("planner", comp, "check_planner", lambda: check_planner(obj))
    for comp in mine.get("validator", []):
        obj = built("validator", comp)
        if obj is not None:
            run("validator", comp, "check_validator", lambda: check_validator(obj))
    for comp in mine.get("method", []):
        run("method", comp, "check_method", lambda: check_method(host.get("method", comp).factory(), comp))
    for comp in mine.get("llm_backend", []):
        results.append(CheckResult("llm_backend", comp, "check_llm_backend", "skip",
                                   "a backend must be set up to answer a request; run check_llm_backend(backend) in your "
                                   "tests with a scripted or local server"))
    return results
