"""The contracts a component of each kind satisfies.

A plugin registers a *factory* (usually the class itself) under a name; compose calls it
with the settings from the spec and checks the component it gets against the contract
of its kind with :func:`check_contract`. The contracts are structural (``Protocol``):
a component need not inherit from anything in ``climb_core``.
"""

from __future__ import annotations

import inspect
from typing import Any, Callable, Mapping, Protocol, Sequence, runtime_checkable

from climb_core.errors import ContractError
from climb_core.types import (
    ExecutionOutcome,
    GroundAction,
    LLMRequest,
    LLMResponse,
    MethodVariant,
    Observation,
    Plan,
    PlannerResult,
    RunContext,
    Skill,
    Task,
    TaskObject,
    TaskResult,
    ValidationResult,
)


@runtime_checkable
class LLMBackend(Protocol):
    """A chat-completion model.

    ``complete`` raises a subclass of :class:`climb_core.errors.LLMError` on failure,
    never a library's own exception.
    """

    def complete(self, request: LLMRequest) -> LLMResponse:
        """Answer one chat request."""
        ...


@runtime_checkable
class Planner(Protocol):
    """A classical planner taking PDDL text.

    ``supported_requirements`` lists the ``:requirements`` flags it takes (lower case,
    with the colon); compose refuses a domain needing one outside it before solving.
    """

    supported_requirements: frozenset[str]

    def solve(self, domain: str, problem: str, timeout_s: float | None = None) -> PlannerResult:
        """Find a plan for ``problem`` in ``domain``, giving up after ``timeout_s``."""
        ...


@runtime_checkable
class Validator(Protocol):
    """Checks a plan against a domain and problem."""

    def validate(self, domain: str, problem: str, plan: Plan) -> ValidationResult:
        """Say whether ``plan`` is applicable step by step and reaches the goal."""
        ...


@runtime_checkable
class Environment(Protocol):
    """A world the robot acts in: logical, simulated or real.

    Optional members, read when present:

    - ``interfaces``: the names of the interfaces it offers a skill library's
      implementations (e.g. ``("tabletop-arm",)``); compose refuses a skill library whose
      ``interface`` is not among them.
    - ``start_run(run: RunContext) -> None``: called by ``System.run`` before the first
      task with the run's context, e.g. so that frames and command logs go into the run
      directory.

    A failure of the world (the action did not have its effect) is an outcome; a fault
    (a protective stop, a lost connection, a simulator error, a bug in a skill) raises
    :class:`~climb_core.errors.EnvironmentFault` from ``reset`` or ``execute``.

    A logical world's ``observe()`` gives the true atoms and no continuous state; a
    continuous one gives a state and/or camera images (see
    :class:`climb_core.types.Observation`).
    """

    def reset(self, task: Task) -> Observation:
        """Set the world up for ``task`` and return the first observation."""
        ...

    def objects(self) -> Sequence[TaskObject]:
        """The objects of the current task, as the robot knows them."""
        ...

    def execute(self, action: GroundAction) -> ExecutionOutcome:
        """Carry out one action; failure is an outcome with a message, not an exception."""
        ...

    def observe(self) -> Observation:
        """What the world looks like now."""
        ...

    def goal_reached(self) -> bool:
        """Whether the current task's goal holds in the world."""
        ...


@runtime_checkable
class Perception(Protocol):
    """Turns an observation into a continuous state dict (object poses, gripper, ...)."""

    def perceive(self, observation: Observation) -> Mapping[str, Any]:
        """Read the state from ``observation``."""
        ...


@runtime_checkable
class SkillLibrary(Protocol):
    """A robot's skills: what the language model reads, and how they are carried out.

    ``implementation(name)`` returns the callable that carries the skill out, or
    ``None`` where the environment simulates skills itself (logical worlds).

    Optional: ``interface``, the name of what the implementations take as their first
    argument (e.g. ``"tabletop-arm"``: a workcell around an arm). An environment runs
    such a library only if it lists that name in its ``interfaces``; compose checks.
    """

    def skills(self) -> Sequence[Skill]:
        """The skills, each with its signature and docstring."""
        ...

    def implementation(self, name: str) -> Callable[..., ExecutionOutcome] | None:
        """The callable behind skill ``name``."""
        ...


@runtime_checkable
class TaskSuite(Protocol):
    """A family of tasks sharing a domain.

    ``domain_description`` is the natural-language domain text the model reads;
    ``ground_truth_domain`` the PDDL domain where one exists (``None`` otherwise);
    ``skill_library`` the name of the skill library its tasks are acted out with.
    """

    name: str
    domain_description: str
    ground_truth_domain: str | None
    skill_library: str

    def tasks(self) -> Sequence[Task]:
        """Every task of the suite, in curriculum order."""
        ...


@runtime_checkable
class Method(Protocol):
    """A way of solving tasks with a composed system: the CLIMB loop, a baseline, ...

    A spec names one (``method: climb``); :meth:`climb_core.system.compose.System.run` calls
    ``run_task`` once per task. The method resets the environment itself, and reports a
    task it cannot go on with as a failed ``TaskResult`` with the reason (or raises
    :class:`climb_core.errors.ClimbError`, which ends that task the same way).

    ``needs_llm`` and ``needs_domain`` say what a spec must give for it (an ``llm``
    role; a ``domain``), checked when the spec is read. ``variants`` are the columns it
    adds to an evaluation sweep (``climb-cli eval``); a method without any is run
    only by ``climb-cli compose``.
    """

    needs_llm: bool
    needs_domain: bool
    variants: Sequence[MethodVariant]

    def run_task(self, system: Any, run: RunContext, task: Task) -> TaskResult:
        """Solve ``task`` with ``system`` (a :class:`climb_core.system.compose.System`) and say how it ended."""
        ...


#: Each component kind, the hook that registers it, and its contract.
KINDS: Mapping[str, type] = {
    "llm_backend": LLMBackend,
    "planner": Planner,
    "validator": Validator,
    "environment": Environment,
    "perception": Perception,
    "skill_library": SkillLibrary,
    "task_suite": TaskSuite,
    "method": Method,
}


def _members(contract: type) -> tuple[list[str], list[str]]:
    methods, attributes = [], []
    for name in contract.__dict__.get("__annotations__", {}):
        attributes.append(name)
    for name, value in contract.__dict__.items():
        if not name.startswith("_") and callable(value):
            methods.append(name)
    return methods, attributes


def missing_members(kind: str, obj: Any) -> list[str]:
    """The members of ``kind``'s contract that ``obj`` (a class or an instance) lacks."""
    methods, attributes = _members(KINDS[kind])
    missing = [f"{m}()" for m in methods if not callable(getattr(obj, m, None))]
    if not inspect.isclass(obj):
        missing += [a for a in attributes if not hasattr(obj, a)]
    return missing


def check_contract(kind: str, component: Any, *, name: str = "", plugin: str = "") -> None:
    """Raise :class:`ContractError` unless ``component`` satisfies ``kind``'s contract."""
    if kind not in KINDS:
        raise ContractError(f"unknown component kind {kind!r}; kinds are {', '.join(KINDS)}")
    missing = missing_members(kind, component)
    if missing:
        who = f" {name!r}" if name else ""
        src = f" from plugin {plugin!r}" if plugin else ""
        raise ContractError(
            f"{kind.replace('_', ' ')}{who}{src} does not satisfy the contract: "
            f"missing {', '.join(missing)}",
            hint=f"see climb_core.contracts.{KINDS[kind].__name__}",
        )
