"""Specs: YAML files that name one component per role, their settings, and the tasks.

Every error names the file, the line and the YAML path (``planner.timeout_s``) and says
what was expected. A role is given as a name (``planner: fast-downward``) or a mapping
with ``backend`` and settings (``planner: {backend: fast-downward, timeout_s: 60}``);
``backend`` may be ``module:Class`` for a component no plugin registers.
"""

from __future__ import annotations

import io
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping

import attrs

from climb_core.errors import SpecError
from climb_core.plugins import did_you_mean

if TYPE_CHECKING:  # pragma: no cover - types only
    from climb_core.plugins import PluginHost

#: Roles a spec may name, the component kind each takes, and the default name.
ROLES: Mapping[str, tuple[str, str | None]] = {
    "suite": ("task_suite", None),
    "environment": ("environment", None),
    "skills": ("skill_library", None),  # default: the suite's own skill library
    "planner": ("planner", "fast-downward"),
    "validator": ("validator", "up"),
    "perception": ("perception", "ground-truth"),
    "llm": ("llm_backend", None),
}

TOP_LEVEL = (*ROLES, "name", "method", "domain", "tasks", "run_dir", "climb", "description")


@attrs.frozen
class ComponentSpec:
    """One role of a spec: which component, with which settings, and where it was written."""

    role: str
    kind: str
    backend: str
    settings: Mapping[str, Any] = attrs.field(factory=dict)
    file: str = ""
    line: int | None = None
    setting_lines: Mapping[str, int] = attrs.field(factory=dict)
    #: Written as a bare name (``planner: fast-downward``), not as a mapping.
    short: bool = False

    def error(self, message: str, key: str | None = None, hint: str = "") -> SpecError:
        """A :class:`SpecError` located at this role, or at one of its settings."""
        path = f"{self.role}.{key}" if key else self.role
        line = self.setting_lines.get(key, self.line) if key else self.line
        return SpecError(message, path=path, line=line, file=self.file, hint=hint)


@attrs.frozen
class ClimbSettings:
    """Settings of the CLIMB loop (the ``climb:`` section)."""

    max_rollouts: int = 5
    continual: bool = True
    store: str | None = None  # the world-model store directory; None: no saving
    max_llm_calls: int | None = 60  # per task
    max_tokens: int | None = None  # per task
    max_fix_attempts: int = 3  # per PDDL check, parse error or grounding error
    max_cost: float | None = None  # USD per run, by litellm's cost map; None: no limit
    sandbox_timeout_s: float = 5.0
    sandbox_memory_mb: int = 256
    # How grounding functions are isolated: "jail" (OS namespaces + seccomp; nothing runs
    # where it cannot be set up) or "process-only" (an explicit, loudly reported opt-out).
    sandbox: str = "jail"
    #: A fact the world shows that the model did not predict stops a rollout only when the
    #: rest of the plan no longer applies; otherwise execution goes on and, once the task
    #: is solved, the model learns from it (predicate update and repair, no new rollout).
    learn_from_surprises: bool = True
    #: What domain generation is shown of the stored model: "slice" (what is relevant to
    #: the task, :func:`climb_core.store.prior.relevant_slice`; the store keeps the union) or
    #: "whole" (all of it).
    prior: str = "slice"
    #: A model that solved the task but contradicts an earlier task's trace goes back to
    #: the language model (plan repair, no rollout, at most twice) to explain both; False:
    #: it is not saved, as when the repairs do not explain them either.
    repair_contradictions: bool = True


@attrs.frozen
class Spec:
    """A validated spec."""

    name: str
    file: str
    method: str
    components: Mapping[str, ComponentSpec]
    domain: str | None = None  # known-domain mode: "ground-truth" or a path (resolved)
    tasks: tuple[str, ...] | None = None  # None: all tasks of the suite
    run_dir: str = "runs"
    climb: ClimbSettings = ClimbSettings()
    raw: Mapping[str, Any] = attrs.field(factory=dict)
    base_dir: str = "."
    tasks_line: int | None = None

    def component(self, role: str) -> ComponentSpec | None:
        """The role's component spec, or ``None`` when the spec leaves it out."""
        return self.components.get(role)


def _line(node: Any, key: Any) -> int | None:
    lc = getattr(node, "lc", None)
    if lc is None:
        return None
    try:
        return lc.key(key)[0] + 1
    except (KeyError, TypeError, AttributeError):
        return None


def _plain(node: Any) -> Any:
    if isinstance(node, Mapping):
        return {str(k): _plain(v) for k, v in node.items()}
    if isinstance(node, (list, tuple)):
        return [_plain(v) for v in node]
    return node


def _yaml():
    from ruamel.yaml import YAML

    return YAML(typ="rt")


def parse_yaml(text: str, file: str = "") -> Any:
    """Parse YAML text keeping line numbers; syntax errors become a :class:`SpecError`."""
    from ruamel.yaml.error import MarkedYAMLError, YAMLError

    try:
        return _yaml().load(io.StringIO(text))
    except MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark is not None else None
        raise SpecError(
            f"this is not valid YAML: {exc.problem or exc.context}",
            line=line, file=file, hint="check the indentation and the colons near that line",
        ) from None
    except YAMLError as exc:
        raise SpecError(f"this is not valid YAML: {exc}", file=file) from None


def load_spec(source: str | os.PathLike | Mapping[str, Any], overrides: Mapping[str, str] | None = None,
              host: "PluginHost | None" = None) -> Spec:
    """Read and validate a spec from a YAML file path, or from a mapping (Python users).

    :param source: a path to a YAML file, or the spec as a mapping.
    :param overrides: ``{"planner.backend": "pyperplan"}``: dotted paths set after
        reading, as ``climb-cli compose --set`` does; values are read as YAML scalars.
    :param host: the plugin host whose methods ``method:`` may name; by default the
        installed plugins.
    """
    if isinstance(source, Mapping):
        data, file, base_dir = source, "", "."
    else:
        path = Path(source)
        if not path.is_file():
            raise SpecError(f"no spec file at {str(path)!r}", hint="give the path to a YAML spec, e.g. specs/blocksworld-known.yaml")
        file, base_dir = str(path), str(path.parent)
        data = parse_yaml(path.read_text(), file)
    if data is None:
        raise SpecError("the spec is empty", file=file, hint="a spec names at least a suite and an environment")
    if not isinstance(data, Mapping):
        raise SpecError(f"a spec is a mapping of roles to components, not {_what(data)}", file=file, line=1,
                        hint="write `role: component` lines, e.g. `suite: blocksworld`")
    for dotted, value in (overrides or {}).items():
        data = _override(data, dotted, value, file)
    return _validate(data, file, base_dir, host)


def _override(data: Any, dotted: str, value: str, file: str) -> Any:
    parts = dotted.split(".")
    if not all(parts):
        raise SpecError(f"--set {dotted}={value}: the path must be dotted keys, e.g. planner.backend", file=file)
    parsed = parse_yaml(value, file) if value.strip() else ""
    node = data
    for i, key in enumerate(parts[:-1]):
        child = node.get(key) if isinstance(node, Mapping) else None
        if isinstance(child, str) and key in ROLES:  # `planner: fast-downward` -> mapping
            child = {"backend": child}
            node[key] = child
        if child is None:
            child = {}
            node[key] = child
        if not isinstance(child, Mapping):
            raise SpecError(f"--set {dotted}: {'.'.join(parts[: i + 1])} is not a mapping", file=file)
        node = child
    node[parts[-1]] = parsed
    return data


def _expect(cond: bool, message: str, path: str, line: int | None, file: str, hint: str = "") -> None:
    if not cond:
        raise SpecError(message, path=path, line=line, file=file, hint=hint)


def _component(role: str, node: Any, line: int | None, file: str) -> ComponentSpec:
    kind = ROLES[role][0]
    if isinstance(node, str):
        _expect(bool(node.strip()), "expected a component name", role, line, file)
        return ComponentSpec(role, kind, node.strip(), {}, file, line, short=True)
    _expect(
        isinstance(node, Mapping),
        f"expected a component name or a mapping with 'backend', not {type(node).__name__}",
        role, line, file, hint=f"e.g. {role}: {{backend: NAME, ...settings}}",
    )
    backend = node.get("backend")
    _expect(
        isinstance(backend, str) and bool(backend.strip()),
        "expected 'backend: NAME' naming the component" if backend is None else "backend: expected a component name (a string)",
        f"{role}.backend" if backend is not None else role,
        _line(node, "backend") or line, file,
        hint="run `climb-cli plugins list` for the installed names",
    )
    settings = {str(k): _plain(v) for k, v in node.items() if k != "backend"}
    lines = {str(k): _line(node, k) for k in node if k != "backend"}
    return ComponentSpec(role, kind, backend.strip(), settings, file, _line(node, "backend") or line, lines)


def _validate(data: Mapping[str, Any], file: str, base_dir: str, host: "PluginHost | None") -> Spec:
    for key in data:
        _expect(
            key in TOP_LEVEL,
            f"unknown key{did_you_mean(str(key), TOP_LEVEL)}; keys are {', '.join(TOP_LEVEL)}",
            str(key), _line(data, key), file,
        )
    name = data.get("name", Path(file).stem if file else "run")
    _expect(isinstance(name, str) and bool(name), "expected a name (a string)", "name", _line(data, "name"), file)

    components = {}
    for role in ROLES:
        if role in data and data[role] is not None:
            components[role] = _component(role, data[role], _line(data, role), file)
        elif ROLES[role][1] is not None:
            components[role] = ComponentSpec(role, ROLES[role][0], ROLES[role][1], {}, file, None)
    for role in ("suite", "environment"):
        _expect(role in components, f"the spec names no {role}", role, None, file,
                hint=f"add e.g. `{role}: {'blocksworld' if role == 'suite' else 'logical'}`")

    domain = data.get("domain")
    if domain is not None:
        _expect(isinstance(domain, str) and bool(domain), "expected 'ground-truth' or a path to a domain file or a model store",
                "domain", _line(data, "domain"), file)
        if domain != "ground-truth":
            resolved = Path(base_dir, domain) if not Path(domain).is_absolute() else Path(domain)
            if not resolved.exists() and Path(domain).exists():
                resolved = Path(domain)  # written relative to the working directory
            _expect(resolved.exists(), f"no domain file or model store at {str(resolved)!r}", "domain",
                    _line(data, "domain"), file, hint="give 'ground-truth', a domain.pddl path, or a store directory")
            domain = str(resolved)

    method = data.get("method", "known-domain" if domain is not None else "climb")
    _expect(isinstance(method, str) and bool(method), "expected a method name (a string)", "method", _line(data, "method"), file,
            hint="run `climb-cli plugins list` for the installed methods")
    # The methods, and what each needs of a spec, come from the registry: a plugin's
    # method is checked exactly as the core's are.
    needs = _method_needs(method, host, _line(data, "method"), file)
    if needs.get("domain"):
        _expect(domain is not None, f"method {method} needs the domain", "domain", _line(data, "method"), file,
                hint="add `domain: ground-truth` or a path to a domain file or model store")
    if needs.get("llm"):
        _expect("llm" in components, f"method {method} needs a language model", "llm", None, file,
                hint="add e.g. `llm: {backend: replay, cassette: FILE}` or `llm: {backend: litellm, model: ...}`")

    tasks = data.get("tasks", "all")
    if tasks == "all" or tasks is None:
        task_ids = None
    else:
        _expect(isinstance(tasks, list) and all(isinstance(t, (str, int)) for t in tasks),
                "expected 'all' or a list of task ids", "tasks", _line(data, "tasks"), file, hint="e.g. tasks: [p01, p02]")
        task_ids = tuple(str(t) for t in tasks)

    run_dir = data.get("run_dir", "runs")
    _expect(isinstance(run_dir, str), "expected a directory path (a string)", "run_dir", _line(data, "run_dir"), file)

    climb = _climb_settings(data.get("climb"), _line(data, "climb"), file)
    return Spec(
        name=name, file=file, method=method, components=components, domain=domain, tasks=task_ids,
        run_dir=run_dir, climb=climb, raw=_plain(data), base_dir=base_dir, tasks_line=_line(data, "tasks"),
    )


def _method_needs(method: str, host: "PluginHost | None", line: int | None, file: str) -> dict[str, bool]:
    """What the registered method ``method`` needs of a spec: ``{"llm": ..., "domain": ...}``."""
    from climb_core.errors import ClimbError, UnknownComponentError
    from climb_core.loop.methods import get_method
    from climb_core.plugins import get_host

    host = host if host is not None else get_host()
    try:
        built = get_method(method, host)
    except UnknownComponentError:
        choices = host.names("method")
        raise SpecError(f"unknown method {method!r}{did_you_mean(method, choices)}; methods are {', '.join(choices) or 'none'}",
                        path="method", line=line, file=file,
                        hint="run `climb-cli plugins list` to see the installed methods") from None
    except ClimbError as exc:  # two plugins register the name, or it breaks its contract
        raise SpecError(exc.message, path="method", line=line, file=file, hint=exc.hint) from None
    return {"llm": bool(built.needs_llm), "domain": bool(built.needs_domain)}


def _climb_settings(node: Any, line: int | None, file: str) -> ClimbSettings:
    if node is None:
        return ClimbSettings()
    _expect(isinstance(node, Mapping), "expected a mapping of loop settings", "climb", line, file)
    fields = {f.name: f for f in attrs.fields(ClimbSettings)}
    values = {}
    for key, value in node.items():
        path, kline = f"climb.{key}", _line(node, key)
        _expect(key in fields, f"unknown setting{did_you_mean(str(key), fields)}; settings are {', '.join(fields)}", path, kline, file)
        values[key] = check_value(value, fields[key].type, path, kline, file)
        if key == "sandbox" and values[key] not in _SANDBOX_MODES:
            raise SpecError(f"expected one of {', '.join(_SANDBOX_MODES)}, got {value!r}{did_you_mean(str(value), _SANDBOX_MODES)}",
                            path=path, line=kline, file=file,
                            hint="`jail` runs grounding functions in the OS jail; `process-only` gives up the jail's "
                                 "namespaces where it cannot be set up (see climb-cli doctor)")
        if key == "prior" and values[key] not in _PRIOR_MODES:
            raise SpecError(f"expected one of {', '.join(_PRIOR_MODES)}, got {value!r}{did_you_mean(str(value), _PRIOR_MODES)}",
                            path=path, line=kline, file=file,
                            hint="`slice` shows domain generation only the stored model's parts the task needs; "
                                 "`whole` shows it all of the stored model")
        low = _CLIMB_MINIMUM.get(key)
        if low is not None and values[key] is not None and values[key] < low[0]:
            raise SpecError(f"expected {low[1]}, got {value!r}", path=path, line=kline, file=file)
    return ClimbSettings(**values)


#: The isolation modes of ``climb.sandbox`` (climb_core.sandbox.jail.MODES; not imported
#: here so that reading a spec stays cheap).
_SANDBOX_MODES = ("jail", "process-only")

#: What ``climb.prior`` takes (see :class:`ClimbSettings`).
_PRIOR_MODES = ("slice", "whole")

#: The least value each numeric loop setting takes, and how to say it.
_CLIMB_MINIMUM = {
    "max_rollouts": (1, "an integer of at least 1"),
    "max_llm_calls": (1, "an integer of at least 1 (or null for no limit)"),
    "max_tokens": (1, "an integer of at least 1 (or null for no limit)"),
    "max_fix_attempts": (0, "an integer of at least 0"),
    "max_cost": (1e-12, "a cost in USD above 0 (or null for no limit)"),
    "sandbox_timeout_s": (1e-9, "a number above 0 (seconds)"),
    "sandbox_memory_mb": (16, "an integer of at least 16 (MB)"),
}


def _what(value: Any) -> str:
    """``a list``, ``a string``: what a YAML value is, in words (not ruamel's class names)."""
    for kind, words in ((bool, "true/false"), (Mapping, "a mapping"), (str, "a string"), (list, "a list"),
                        (int, "an integer"), (float, "a number")):
        if isinstance(value, kind):
            return words
    return f"a {type(value).__name__}"


_TYPE_WORDS = {int: "an integer", float: "a number", str: "a string", bool: "true or false", list: "a list", dict: "a mapping"}


def check_value(value: Any, annotation: Any, path: str, line: int | None, file: str) -> Any:
    """Check ``value`` against a type annotation (as written in a signature or attrs
    field) and return it, converted where that is lossless (an int for a float)."""
    options = _options(annotation)
    if options is None:  # an annotation we do not read: accept
        return value
    value = _check_type(value, options, path, line, file)
    key = path.rsplit(".", 1)[-1]
    # A convention every component shares: durations are in seconds (``*_s``) and
    # cannot be negative; a timeout of 0 or less would fail every call.
    if key.endswith("_s") and isinstance(value, (int, float)) and not isinstance(value, bool):
        if key.endswith("timeout_s") and value <= 0:
            raise SpecError(f"expected a number of seconds above 0, got {value!r}", path=path, line=line, file=file)
        if value < 0:
            raise SpecError(f"expected a number of seconds of 0 or more, got {value!r}", path=path, line=line, file=file)
    return value


def _check_type(value: Any, options: list, path: str, line: int | None, file: str) -> Any:
    if value is None and type(None) in options:
        return None
    for opt in options:
        if opt is bool and isinstance(value, bool):
            return value
        if opt is int and isinstance(value, int) and not isinstance(value, bool):
            return value
        if opt is float and isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
        if opt is str and isinstance(value, str):
            return value
        if opt is list and isinstance(value, list):
            return value
        if opt is dict and isinstance(value, Mapping):
            return dict(value)
    words = " or ".join(_TYPE_WORDS.get(o, getattr(o, "__name__", str(o))) for o in options if o is not type(None))
    if type(None) in options:
        words += " (or null)"
    raise SpecError(f"expected {words}, got {value!r}", path=path, line=line, file=file)


def _options(annotation: Any) -> list | None:
    import types
    import typing

    if isinstance(annotation, str):
        annotation = annotation.replace(" ", "")
        names = {"int": int, "float": float, "str": str, "bool": bool, "None": type(None), "list": list, "dict": dict}
        parts = annotation.split("|")
        out = []
        for part in parts:
            base = part.split("[")[0]
            if base.startswith("Optional"):
                inner = _options(part[len("Optional["):-1])
                if inner is None:
                    return None
                out += inner + [type(None)]
            elif base in names:
                out.append(names[base])
            elif base in ("Mapping", "typing.Mapping"):
                out.append(dict)
            elif base in ("Sequence", "tuple", "typing.Sequence"):
                out.append(list)
            else:
                return None
        return out
    if annotation in (int, float, str, bool, list, dict):
        return [annotation]
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, getattr(types, "UnionType", None)):
        out = []
        for arg in typing.get_args(annotation):
            inner = [type(None)] if arg is type(None) else _options(arg)
            if inner is None:
                return None
            out += inner
        return out
    if origin in (list, tuple):
        return [list]
    if origin in (dict,) or origin is getattr(typing, "Mapping", None):
        return [dict]
    return None
