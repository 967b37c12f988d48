"""The values that pass between CLIMB's components.

Every value here is an immutable ``attrs`` class: components hand each other these,
never loose dicts, so a plugin author can read from the type what a hook or a
contract method receives and returns.
"""

from __future__ import annotations

import enum
from typing import Any, Iterable, Mapping

import attrs


def _tuple(value: Any) -> tuple:
    return tuple(value)


def _frozen_mapping(value: Any) -> Mapping[str, Any]:
    # Mappings are copied on construction so a caller's later edits cannot leak in.
    return dict(value or {})


# --------------------------------------------------------------------------- plans


@attrs.frozen
class GroundAction:
    """One action of a plan: a skill name applied to object names, e.g. ``stack(b1, b2)``."""

    name: str
    args: tuple[str, ...] = attrs.field(default=(), converter=_tuple)

    def __str__(self) -> str:
        return f"({' '.join((self.name, *self.args))})"

    @classmethod
    def parse(cls, text: str) -> "GroundAction":
        """Read ``(stack b1 b2)``, ``stack(b1, b2)`` or ``stack b1 b2`` into a ground action."""
        cleaned = text.strip().strip("()").replace("(", " ").replace(")", " ").replace(",", " ")
        parts = cleaned.split()
        if not parts:
            raise ValueError(f"cannot read an action from {text!r}: it is empty")
        return cls(parts[0].lower(), tuple(p.lower() for p in parts[1:]))


@attrs.frozen
class Plan:
    """A sequential plan: ground actions in execution order."""

    actions: tuple[GroundAction, ...] = attrs.field(default=(), converter=_tuple)

    def __len__(self) -> int:
        return len(self.actions)

    def __iter__(self):
        return iter(self.actions)

    def __str__(self) -> str:
        return "\n".join(str(a) for a in self.actions)


class PlanStatus(str, enum.Enum):
    """What a planner concluded."""

    SOLVED = "solved"
    UNSOLVABLE = "unsolvable"  # the planner proved no plan exists
    TIMEOUT = "timeout"
    UNSUPPORTED = "unsupported"  # the domain uses a requirement the planner lacks
    ERROR = "error"  # the planner failed: bad input or an internal fault


@attrs.frozen
class PlannerResult:
    """The answer of ``Planner.solve``."""

    status: PlanStatus
    plan: Plan | None = None
    time_s: float = 0.0
    planner: str = ""
    message: str = ""  # why, when status is not SOLVED

    @property
    def solved(self) -> bool:
        return self.status is PlanStatus.SOLVED


@attrs.frozen
class ValidationResult:
    """The answer of ``Validator.validate``.

    ``failing_step`` is the 0-based index of the first action that was not applicable,
    or ``None`` when every action applied (the plan may still miss the goal).
    """

    valid: bool
    failing_step: int | None = None
    reason: str = ""
    validator: str = ""


# --------------------------------------------------------------------------- tasks


@attrs.frozen
class TaskObject:
    """An object of a task, with its PDDL type when the world knows one."""

    name: str
    type: str = "object"


@attrs.frozen
class Task:
    """One task of a suite: the text the language model reads, and the ground truth.

    ``problem_pddl`` is the ground-truth problem where one exists (logical worlds);
    ``initial_state`` and ``goal`` carry a world's own description of the scene and
    the goal (a seed, poses, a goal checker's parameters) for worlds without PDDL.
    """

    id: str
    text: str
    suite: str = ""
    problem_pddl: str | None = None
    initial_state: Mapping[str, Any] = attrs.field(factory=dict, converter=_frozen_mapping)
    goal: Mapping[str, Any] = attrs.field(factory=dict, converter=_frozen_mapping)
    seed: int = 0


# --------------------------------------------------------------------------- skills


def skill_key(name: str) -> str:
    """The spelling-free identity of a skill or action name: ``pack-first`` and
    ``Pack_First`` are the same skill.

    Skills are shown to the language model as Python identifiers (``pack_first``) while
    PDDL names often use hyphens (``pack-first``); a domain may use either, and every
    place that matches an action to a skill (the domain check, LLM-Plan's reply check,
    grounding an action in a PDDL problem) compares these keys.
    """
    return name.lower().replace("-", "_")


def find_skill(skills: Iterable[Skill], name: str) -> Skill | None:
    """The skill among ``skills`` that action ``name`` means (by :func:`skill_key`), or None."""
    key = skill_key(name)
    return next((s for s in skills if skill_key(s.name) == key), None)


@attrs.frozen
class SkillParameter:
    """A skill's parameter: its name and, where known, the PDDL type it takes."""

    name: str
    type: str = "object"


@attrs.frozen
class Skill:
    """A robot skill as the language model reads it: a name, typed parameters and a
    docstring whose first paragraph says what it does (the prompts show one line,
    :func:`climb_core.loop.language_modules.skill_line`)."""

    name: str
    parameters: tuple[SkillParameter, ...] = attrs.field(default=(), converter=_tuple)
    docstring: str = ""

    @property
    def arity(self) -> int:
        return len(self.parameters)

    @property
    def signature(self) -> str:
        """The skill as Python source: ``def stack(ob, underob):`` and its docstring."""
        params = ", ".join(p.name for p in self.parameters)
        return f'def {self.name}({params}):\n    """{self._doc()}"""'

    @property
    def typed_signature(self) -> str:
        """The skill as Python source with each parameter's type as its annotation,
        ``def stack(ob: block, underob: block):``, and its docstring (the prompts show the
        shorter :func:`climb_core.loop.language_modules.skill_line`; this form checks that the
        skill's names and types make a valid signature).

        A parameter of type ``object`` (the default: untyped) has no annotation; a type
        that is not a Python name (``small-block``) is written as a string.
        """
        params = ", ".join(p.name if p.type in ("", "object") else
                           f"{p.name}: {p.type if p.type.isidentifier() else repr(p.type)}" for p in self.parameters)
        return f'def {self.name}({params}):\n    """{self._doc()}"""'

    def _doc(self) -> str:
        return self.docstring.strip().replace('"""', "'''")


# --------------------------------------------------------------------------- acting


@attrs.frozen
class CameraImage:
    """One camera frame with what is needed to read geometry from it.

    ``intrinsics`` is the 3x3 camera matrix K (row-major nested tuples) in OpenCV's
    convention: pixel (u, v) = K·(x/z, y/z, 1) with the centre of the top-left pixel at
    (0, 0). ``extrinsics`` is the 4x4 camera-to-world transform of the OpenCV camera
    frame (x right, y down, z forward along the optical axis). ``pixels`` is an HxWx3
    uint8 RGB array.
    """

    name: str
    pixels: Any
    intrinsics: tuple[tuple[float, ...], ...]
    extrinsics: tuple[tuple[float, ...], ...]
    distortion: tuple[float, ...] = ()


@attrs.frozen
class GroundingExample:
    """One labelled state for scoring grounding functions (the paper's Table II): what the
    world showed, and the atoms that truly hold then, by the world's reference relations.

    ``origin`` says how the state came about (``reset``, ``after step 3 (stack b2 b1)``,
    ``disturbed: b3 knocked over``). Every tuple of ``objects`` not in ``truth`` is false.
    """

    origin: str
    observation: "Observation"
    truth: frozenset[str] = attrs.field(factory=frozenset, converter=frozenset)
    objects: tuple[str, ...] = attrs.field(default=(), converter=_tuple)


@attrs.frozen
class Observation:
    """What an environment shows after reset or an action.

    ``state`` is the continuous state (poses, sizes, gripper, readings) where the world
    has one; ``images`` are camera frames for perception; ``atoms`` is the ground-truth
    logical state as PDDL atoms, e.g. ``"(on b1 b2)"``.

    A **logical** world (the ``logical`` environment) shows ``atoms`` and an empty
    ``state``: the CLIMB loop then learns only from failed actions' messages. A
    **continuous** world (a simulator, a robot) shows ``state`` and/or ``images``: a
    non-empty perceived state makes the loop write grounding functions over it and
    compare the atoms they give with the model's predictions. ``atoms`` is never shown
    to the language model nor used to find discrepancies; it is the truth that tests
    and ``climb_core.testing.check_world_follows_domain`` compare with the domain, given
    where the world knows it (a logical world, a simulator) and empty otherwise.
    """

    state: Mapping[str, Any] = attrs.field(factory=dict, converter=_frozen_mapping)
    atoms: frozenset[str] = attrs.field(factory=frozenset, converter=frozenset)
    images: tuple[CameraImage, ...] = attrs.field(default=(), converter=_tuple)


@attrs.frozen
class ExecutionOutcome:
    """The result of ``Environment.execute``: success, or a failure message a person and
    the language model can read (which step, which action, which conditions failed)."""

    ok: bool
    message: str = ""
    unsatisfied: tuple[str, ...] = attrs.field(default=(), converter=_tuple)


# --------------------------------------------------------------------------- language models


@attrs.frozen
class Message:
    """A chat message."""

    role: str  # "system" | "user" | "assistant"
    content: str
    #: How many leading characters of ``content`` stay the same from call to call (the
    #: prompt's stable prefix), for providers that cache prompt prefixes; 0: none marked.
    #: It does not change the request's key.
    cache_prefix: int = 0


@attrs.frozen
class LLMRequest:
    """A chat completion request. ``module`` names the CLIMB module asking (for logs)."""

    messages: tuple[Message, ...] = attrs.field(converter=_tuple)
    temperature: float | None = None
    max_tokens: int | None = None
    module: str = ""

    def key(self) -> str:
        """A stable digest of what determines the reply (messages and sampling settings)."""
        import hashlib
        import json

        payload = json.dumps(
            {
                "messages": [[m.role, m.content] for m in self.messages],
                # 0 and 0.0 are the same request, whatever the spec or cassette wrote.
                "temperature": None if self.temperature is None else float(self.temperature),
                "max_tokens": self.max_tokens,
            },
            sort_keys=True,
        )
        return hashlib.sha256(payload.encode()).hexdigest()[:24]


@attrs.frozen
class TokenUsage:
    """Tokens a completion used."""

    prompt_tokens: int = 0
    completion_tokens: int = 0
    #: How many of ``prompt_tokens`` the provider read from its prompt cache (billed
    #: at a lower price), where it says so.
    cached_prompt_tokens: int = 0

    @property
    def total_tokens(self) -> int:
        return self.prompt_tokens + self.completion_tokens

    def __add__(self, other: "TokenUsage") -> "TokenUsage":
        return TokenUsage(
            self.prompt_tokens + other.prompt_tokens,
            self.completion_tokens + other.completion_tokens,
            self.cached_prompt_tokens + other.cached_prompt_tokens,
        )


@attrs.frozen
class LLMResponse:
    """A chat completion: the reply text, token usage, and who answered.

    ``scripted`` is true when the reply was written by a person as a fixture rather
    than produced by a language model; reports label such replies.
    """

    text: str
    usage: TokenUsage = TokenUsage()
    model: str = ""
    backend: str = ""
    scripted: bool = False
    time_s: float = 0.0
    #: True when the reply came from the disk cache of an earlier identical request.
    cached: bool = False


# --------------------------------------------------------------------------- runs


@attrs.frozen
class RunContext:
    """The run observers see: its name and the directory its logs go to."""

    name: str
    run_dir: str
    method: str
    task_count: int = 0


@attrs.frozen
class MethodVariant:
    """A named way to run a method in an evaluation sweep: one column of the paper's
    Table I (``climb-few-shot`` is the ``climb`` method with 5 rollouts and nothing kept).

    ``continual`` variants keep the world model from task to task, so a sweep runs a
    suite's tasks in order in one unit; the others run each task on its own. ``settings``
    are further spec settings, as dotted paths (``{"climb.max_llm_calls": 30}``).
    """

    name: str
    method: str
    max_rollouts: int = 1
    continual: bool = False
    settings: Mapping[str, Any] = attrs.field(factory=dict, converter=_frozen_mapping)
    description: str = ""
    #: Whether a sweep without ``--methods`` runs it (the grounding experiment asks a
    #: different question from Table I's columns and runs only when named).
    default: bool = True


@attrs.frozen
class Discrepancy:
    """Where the world model was wrong: after ``step`` the world differed from what the
    model predicted (``expected`` holds in the model, ``observed`` in the world), or the
    environment reported a failure."""

    step: int
    action: GroundAction
    message: str
    missing: tuple[str, ...] = attrs.field(default=(), converter=_tuple)  # expected, not observed
    unexpected: tuple[str, ...] = attrs.field(default=(), converter=_tuple)  # observed, not expected


@attrs.frozen
class StepRecord:
    """One executed action of a rollout and what came of it."""

    step: int
    action: GroundAction
    outcome: ExecutionOutcome


@attrs.frozen
class TaskResult:
    """How one task ended."""

    task_id: str
    success: bool
    method: str
    rollouts: int = 0
    steps: tuple[StepRecord, ...] = attrs.field(default=(), converter=_tuple)
    plan: Plan | None = None
    reason: str = ""  # why it ended, success or not
    llm_calls: int = 0
    usage: TokenUsage = TokenUsage()
    time_s: float = 0.0
    timings: Mapping[str, float] = attrs.field(factory=dict, converter=_frozen_mapping)
    #: True when some model reply of the task was a scripted fixture, not a model's output.
    scripted: bool = False
    #: How many of ``llm_calls`` were answered from the cache, at no cost.
    cached_calls: int = 0
    #: A method's own measurements, as plain JSON data (the grounding experiment's scores
    #: per predicate); eval keeps them in its result lines and reports read them.
    details: Mapping[str, Any] = attrs.field(factory=dict, converter=_frozen_mapping)
    #: The environment fault that ended the task (``climb_core.errors.EnvironmentFault``), if one did.
    fault: str = ""
    #: What the model calls cost in USD (litellm's cost map); ``None`` when some reply's
    #: model has no price there. Scripted and cached replies cost nothing.
    cost: float | None = 0.0


# --------------------------------------------------------------------------- world models


@attrs.frozen
class Predicate:
    """A predicate of the world model: its name, typed parameters, what it means in
    words, and the source of its grounding function (``def name(state, *objs) -> bool``)
    where the world gives continuous state."""

    name: str
    parameters: tuple[SkillParameter, ...] = attrs.field(default=(), converter=_tuple)
    description: str = ""
    grounding: str | None = None

    @property
    def arity(self) -> int:
        return len(self.parameters)

    def signature(self) -> str:
        """``(on ?a - block ?b - block)``."""
        params = " ".join(f"?{p.name} - {p.type}" if p.type != "object" else f"?{p.name}" for p in self.parameters)
        return f"({self.name}{' ' + params if params else ''})"


@attrs.frozen
class WorldModel:
    """What CLIMB learns and keeps: the domain PDDL and its predicates with their
    grounding functions. ``version`` and ``task`` say which store version and task
    produced it (0 and "" before it is saved). ``confirmations`` counts, per predicate,
    the executed actions after which its grounding function agreed with the model's
    prediction (since that function was written; kept in the store's version metadata).
    ``mispredicted`` counts, per predicate, the tasks in which the domain's prediction of
    it was wrong while its grounding function was verified: the function was right, and
    the domain could not keep the predicate (a retired predicate, see
    :func:`climb_core.store.prior.relevant_slice`)."""

    domain: str
    predicates: tuple[Predicate, ...] = attrs.field(default=(), converter=_tuple)
    version: int = 0
    task: str = ""
    confirmations: Mapping[str, int] = attrs.field(factory=dict, converter=_frozen_mapping, hash=False)
    mispredicted: Mapping[str, int] = attrs.field(factory=dict, converter=_frozen_mapping, hash=False)

    def predicate(self, name: str) -> Predicate | None:
        """The predicate called ``name``, or ``None``."""
        return next((p for p in self.predicates if p.name == name), None)


@attrs.frozen
class Trace:
    """The execution of a solved task, kept in the world-model store so that every later
    version of the model can be checked against what the world did (so nothing learned
    is forgotten).

    ``problem`` is the problem as planned in the solving rollout; ``actions`` the plan it
    executed. ``states[i]`` is the perceived continuous state before action ``i`` (and
    ``states[-1]`` after the last); ``atoms[i]`` the atoms the world itself reported at the
    same moments (``Observation.atoms``: what a logical world grounds for itself). A world
    gives one or the other; the other stays empty.
    """

    task_id: str
    problem: str
    actions: tuple[GroundAction, ...] = attrs.field(default=(), converter=_tuple)
    states: tuple[Mapping[str, Any], ...] = attrs.field(default=(), converter=_tuple)
    atoms: tuple[frozenset[str], ...] = attrs.field(default=(), converter=lambda v: tuple(frozenset(a) for a in v))

    def to_json(self) -> dict[str, Any]:
        """The trace as the JSON object the store writes."""
        return {"task": self.task_id, "problem": self.problem, "actions": [str(a) for a in self.actions],
                "states": [_plain(s) for s in self.states], "atoms": [sorted(a) for a in self.atoms]}

    @classmethod
    def from_json(cls, data: Any) -> "Trace":
        """Read a trace back; ``ValueError`` for anything that is not one."""
        if not isinstance(data, dict) or not isinstance(data.get("task"), str) or not isinstance(data.get("problem"), str):
            raise ValueError("a trace is an object with 'task' and 'problem' strings")
        actions, states, atoms = data.get("actions") or [], data.get("states") or [], data.get("atoms") or []
        if not all(isinstance(x, list) for x in (actions, states, atoms)):
            raise ValueError("a trace's 'actions', 'states' and 'atoms' are lists")
        return cls(data["task"], data["problem"], tuple(GroundAction.parse(a) for a in actions),
                   tuple(s if isinstance(s, dict) else {} for s in states), tuple(frozenset(a) for a in atoms))


def _plain(value: Any) -> Any:
    """``value`` as plain JSON data: mappings to dicts, sequences and arrays to lists."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if hasattr(value, "tolist"):  # numpy arrays and scalars
        return value.tolist()
    if value is None or isinstance(value, (str, int, float, bool)):
        return value
    return str(value)

