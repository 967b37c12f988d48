"""The grounding sandbox: where the language model's grounding functions run.

A grounding function decides whether a predicate holds in the robot's continuous
state, e.g.::

    import numpy as np

    def on(state, a, b):
        pa, pb = np.array(state[a]["position"]), np.array(state[b]["position"])
        return bool(abs(pa[2] - pb[2] - state[b]["size"][2]) < 0.01 and np.hypot(*(pa - pb)[:2]) < 0.02)

They are written by a language model, so CLIMB treats them as untrusted, in two layers:

1. :meth:`GroundingSandbox.check` reads each source *without running it* (``ast``) and
   refuses imports other than math and numpy, names and attributes beginning with ``_``
   (the ``().__class__.__bases__[0].__subclasses__()`` walks), ``eval``/``exec``/``open``
   and friends, ``global``/``nonlocal``, frame introspection and numpy's file IO.
2. What passes runs only in one persistent worker process
   (:mod:`climb_core._sandbox_worker`) that has locked itself down with OS limits
   (address space, no new file descriptors, no file writes, CPU time), sees only a
   whitelist of builtins and a numpy without file IO, and stops each predicate with a
   timer. If the worker hangs or dies it is killed and a fresh one started.

:meth:`GroundingSandbox.evaluate` evaluates every function over every object tuple of
a logical state in one round trip. Problems come back as :class:`GroundingError`
values per predicate (kind, message, line within the function's own source) that the
grounding module feeds back to the language model; they are never raised.

Not a hardened jail: there is no seccomp filter or namespace. The static check is the
main barrier against Python level escapes; the OS limits bound what an escape could do
(no new descriptors, no file writes, no new processes; started as root, the worker also
``chroot``s into its empty temp directory and becomes ``nobody``, see ``limits``).
tests/attacks/ holds the escapes CLIMB is tested against.
"""

from __future__ import annotations

import ast
import builtins
import collections
import json
import keyword
import math
import os
import select
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from typing import Any, Mapping, Sequence

import attrs

from climb_core import _sandbox_worker as _worker
from climb_core.errors import ClimbError

__all__ = ["GroundingError", "Evaluation", "GroundingSandbox", "SandboxError", "KINDS", "function_name"]

#: Every ``GroundingError.kind``:
#:
#: * ``syntax``: the source does not parse;
#: * ``forbidden``: the static check refused a construct (an import, ``open``, ``_name``);
#: * ``definition``: no ``def <name>(state, ...)``, or its parameters do not fit the calls;
#: * ``runtime``: the function raised (KeyError, TypeError, ...);
#: * ``timeout``: it did not finish in time;
#: * ``memory``: it ran out of the sandbox's memory;
#: * ``bad-return``: it returned something other than True/False;
#: * ``crash``: the worker process died or answered nonsense while running it.
KINDS = _worker.KINDS

#: A reply line from the worker longer than this is refused (one line per predicate,
#: one character per call), so a broken worker cannot fill CLIMB's memory.
MAX_REPLY_BYTES = 8 * 1024 * 1024

#: Longest grounding source accepted (characters).
MAX_SOURCE_CHARS = 100_000

#: Extra seconds the parent waits beyond a predicate's own time limit before it
#: declares the worker hung and kills it.
_MARGIN_S = 1.5
#: How long a fresh worker may take to import numpy and lock down.
_STARTUP_S = 30.0

# Builtins that run code, reach files or inspect the interpreter. Refused as names and
# as attributes; in the worker they are not even defined.
_FORBIDDEN_CALLS = {
    "eval": "write the computation directly",
    "exec": "write the computation directly",
    "compile": "write the computation directly",
    "open": "grounding functions cannot read or write files; everything they may use is in `state`",
    "input": "everything a grounding function may use is in `state`",
    "breakpoint": "remove it",
    "help": "remove it",
    "globals": "refer to variables by name",
    "locals": "refer to variables by name",
    "vars": "index the state dict directly, e.g. state[a]['position']",
    "getattr": "index the state dict directly, e.g. state[a]['position']",
    "setattr": "compute a new value instead of changing objects",
    "delattr": "compute a new value instead of changing objects",
    "memoryview": "use lists or numpy arrays",
    "exit": "return True or False",
    "quit": "return True or False",
}
# Attribute names that lead to frames, code objects and from there to real builtins.
_INTROSPECTION_ATTRS = frozenset(
    {
        "gi_frame", "gi_code", "gi_yieldfrom", "cr_frame", "cr_code", "cr_await", "ag_frame", "ag_code",
        "f_back", "f_globals", "f_locals", "f_builtins", "f_code", "tb_frame", "tb_next",
        "co_code", "co_consts", "mro", "system", "popen",
    }
)
_SAFE_BUILTINS = frozenset(_worker.SAFE_BUILTIN_NAMES) | {"True", "False", "None", "print"}
# Builtins that are not in the sandbox: a plain reference is reported statically, with a
# clear message, instead of failing as a NameError at run time.
_UNAVAILABLE_BUILTINS = frozenset(n for n in dir(builtins) if not n.startswith("_")) - _SAFE_BUILTINS


def _to_dict(value: Any) -> dict:
    return dict(value or {})


def _kind(instance, attribute, value) -> None:
    if value not in KINDS:
        raise ValueError(f"GroundingError.kind must be one of {', '.join(KINDS)}, not {value!r}")


@attrs.frozen
class GroundingError:
    """Why a predicate's grounding function gave no values.

    ``kind`` is one of :data:`KINDS`; ``message`` says what was wrong and what to write
    instead (it is fed back to the language model); ``line`` is the 1-based line within
    the function's own source, where known.
    """

    predicate: str
    kind: str = attrs.field(validator=_kind)
    message: str
    line: int | None = None

    def __str__(self) -> str:
        where = f" (line {self.line})" if self.line is not None else ""
        return f"grounding function `{self.predicate}`{where}, {self.kind}: {self.message}"


@attrs.frozen
class Evaluation:
    """The grounding functions' verdicts on one state.

    ``values`` maps ``(predicate, args)`` to True/False for every call of every predicate
    that evaluated cleanly; ``errors`` maps each predicate that failed to its error. A
    predicate that failed contributes no values at all: a function that breaks on one
    object tuple is not trusted on the others.
    """

    values: Mapping[tuple[str, tuple[str, ...]], bool] = attrs.field(factory=dict, converter=_to_dict)
    errors: Mapping[str, GroundingError] = attrs.field(factory=dict, converter=_to_dict)

    @property
    def ok(self) -> bool:
        """True when no predicate failed."""
        return not self.errors

    def holds(self, predicate: str, *args: str) -> bool | None:
        """Whether ``predicate(*args)`` holds, or ``None`` if it was not evaluated."""
        return self.values.get((predicate, tuple(args)))

    def true_atoms(self) -> set[tuple[str, tuple[str, ...]]]:
        """The ``(predicate, args)`` that hold."""
        return {atom for atom, value in self.values.items() if value}


class SandboxError(ClimbError):
    """The sandbox itself could not work (the worker would not start). Not raised for
    anything a grounding function does: those are :class:`GroundingError` values."""


def function_name(predicate: str) -> str:
    """The Python function name that grounds ``predicate``: PDDL's ``-`` becomes ``_``
    and a Python keyword gets a trailing ``_`` (``on-table`` -> ``on_table``, ``in`` -> ``in_``)."""
    name = predicate.replace("-", "_")
    return name + "_" if keyword.iskeyword(name) else name


# --------------------------------------------------------------------------- static check


@attrs.frozen
class _Checked:
    """What the static check learned: an error, or the function's object-parameter counts."""

    error: GroundingError | None = None
    required: int = 0
    maximum: float = 0  # math.inf with *args
    params: tuple[str, ...] = ()


def _segment(source: str, node: ast.AST) -> str:
    text = ast.get_source_segment(source, node) or ""
    text = " ".join(text.split())
    return text if len(text) <= 60 else text[:57] + "..."


class _Checker(ast.NodeVisitor):
    """Collects (line, message) for every forbidden construct."""

    def __init__(self, source: str, bound: set[str]) -> None:
        self.source = source
        self.bound = bound
        self.problems: list[tuple[int, str]] = []

    def add(self, node: ast.AST, message: str) -> None:
        self.problems.append((getattr(node, "lineno", 0), message))

    def _name(self, node: ast.AST, name: str, what: str) -> None:
        if name.startswith("_") and name != "_":
            self.add(
                node,
                f"{what} `{name}` is not allowed: names and attributes beginning with '_' are reserved "
                "(they lead to the interpreter's internals); use a name without the leading underscore, "
                "and read what you need from `state` directly",
            )

    # imports ------------------------------------------------------------------
    def _module(self, node: ast.AST, module: str, text: str) -> bool:
        root, _, rest = module.partition(".")
        if root not in _worker.ALLOWED_MODULES:
            self.add(
                node,
                f"`{text}` is not allowed: grounding functions may import only math and numpy "
                "(`import math`, `import numpy as np`); compute the answer from `state` with those",
            )
            return False
        if rest:
            if root != "numpy" or rest not in _worker.NUMPY_SUBMODULES:
                self.add(
                    node,
                    f"`{text}` is not allowed: of numpy's submodules only "
                    f"{', '.join(sorted(_worker.NUMPY_SUBMODULES))} are available (e.g. `np.linalg.norm`)",
                )
                return False
        return True

    def visit_Import(self, node: ast.Import) -> None:
        text = _segment(self.source, node)
        for alias in node.names:
            self._module(node, alias.name, text)
            if alias.asname:
                self._name(node, alias.asname, "the name")
        self.generic_visit(node)

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        text = _segment(self.source, node)
        if node.level:
            self.add(node, f"`{text}` is not allowed: relative imports are not available; import math or numpy")
            return
        if not self._module(node, node.module or "", text):
            return
        for alias in node.names:
            if alias.name == "*":
                self.add(node, f"`{text}` is not allowed: import the names you need, e.g. `from math import sqrt`")
            elif alias.name in _worker.NUMPY_FORBIDDEN or alias.name in _INTROSPECTION_ATTRS:
                self.add(node, f"`{text}` is not allowed: `{alias.name}` reads or writes files or the interpreter")
            self._name(node, alias.name, "the name")
            if alias.asname:
                self._name(node, alias.asname, "the name")

    # names and attributes --------------------------------------------------------
    def visit_Name(self, node: ast.Name) -> None:
        self._name(node, node.id, "the name")
        if node.id in _FORBIDDEN_CALLS:
            self.add(node, f"`{node.id}` is not allowed in grounding functions; {_FORBIDDEN_CALLS[node.id]}")
        elif isinstance(node.ctx, ast.Load) and node.id in _UNAVAILABLE_BUILTINS and node.id not in self.bound:
            self.add(
                node,
                f"the builtin `{node.id}` is not available in grounding functions; use basic builtins "
                "(len, abs, min, max, sum, sorted, isinstance, ...), math and numpy",
            )

    def visit_Attribute(self, node: ast.Attribute) -> None:
        self._name(node, node.attr, "the attribute")
        text = _segment(self.source, node)
        if isinstance(node.ctx, (ast.Store, ast.Del)):
            # Grounding functions only read; `math.pi = 3` or `np.isclose = ...` would
            # change what other functions compute.
            self.add(node, f"assigning to `{text}` is not allowed: grounding functions only read; use a local variable")
        if node.attr in _worker.NUMPY_FORBIDDEN:
            self.add(
                node,
                f"`{text}` is not allowed: grounding functions cannot read or write files or reach numpy's "
                "internals; numpy's math (np.array, np.linalg.norm, np.allclose, ...) is available",
            )
        elif node.attr in _INTROSPECTION_ATTRS:
            self.add(node, f"`{text}` is not allowed: frame and code introspection is reserved")
        elif node.attr in _FORBIDDEN_CALLS:
            self.add(node, f"`{text}` is not allowed in grounding functions; {_FORBIDDEN_CALLS[node.attr]}")
        self.generic_visit(node)

    def visit_arg(self, node: ast.arg) -> None:
        self._name(node, node.arg, "the parameter")
        self.generic_visit(node)

    def visit_keyword(self, node: ast.keyword) -> None:
        if node.arg:
            self._name(node, node.arg, "the keyword")
        self.generic_visit(node)

    def _function(self, node: ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda) -> None:
        if not isinstance(node, ast.Lambda):
            self._name(node, node.name, "the function name")
        if isinstance(node, ast.AsyncFunctionDef):
            self.add(node, f"`async def {node.name}` is not supported; write a plain `def`")
        self.generic_visit(node)

    visit_FunctionDef = visit_AsyncFunctionDef = _function

    def visit_ClassDef(self, node: ast.ClassDef) -> None:
        self.add(node, f"`class {node.name}` is not supported in grounding functions; write plain functions")

    def visit_Global(self, node: ast.Global) -> None:
        self.add(node, f"`{_segment(self.source, node)}` is not allowed; pass values as arguments and return results")

    visit_Nonlocal = visit_Global

    def visit_ExceptHandler(self, node: ast.ExceptHandler) -> None:
        if node.name:
            self._name(node, node.name, "the name")
        self.generic_visit(node)

    def _pattern_name(self, node: ast.AST) -> None:
        for field in ("name", "rest"):
            value = getattr(node, field, None)
            if isinstance(value, str):
                self._name(node, value, "the name")
        self.generic_visit(node)

    visit_MatchAs = visit_MatchStar = visit_MatchMapping = _pattern_name

    def visit_MatchClass(self, node: ast.MatchClass) -> None:
        # ``case Exception(__traceback__=tb)`` reads an attribute without an ast.Attribute.
        for attr in node.kwd_attrs:
            self._name(node, attr, "the attribute")
            if attr in _INTROSPECTION_ATTRS or attr in _worker.NUMPY_FORBIDDEN:
                self.add(node, f"the pattern attribute `{attr}` is not allowed: frame, code and file access is reserved")
        self.generic_visit(node)

    def visit_Constant(self, node: ast.Constant) -> None:
        # str.format reads attributes named in its fields: "{0.__class__}".format(x).
        if isinstance(node.value, str) and "{" in node.value:
            for attr in _format_attributes(node.value):
                if (attr.startswith("_") and attr != "_") or attr in _INTROSPECTION_ATTRS:
                    self.add(
                        node,
                        f"the format field attribute `{attr}` is not allowed: names beginning with '_' and frame "
                        "attributes are reserved; format plain values",
                    )


def _format_attributes(text: str) -> list[str]:
    """The attribute and key names the replacement fields of a format string reach
    (``"{0.__class__[x]}"`` -> ``["__class__", "x"]``)."""
    import re
    import string

    out: list[str] = []
    try:
        fields = [f for _, f, spec, _ in string.Formatter().parse(text) if f]
        fields += [f for _, _, spec, _ in string.Formatter().parse(text) if spec and "{" in spec
                   for _, f, _, _ in string.Formatter().parse(spec) if f]
    except (ValueError, TypeError):
        # Not a valid format string (str.format would refuse it too); read it loosely.
        fields = re.findall(r"\{([^{}]*)\}", text)
    for field in fields:
        out += [part for part in re.split(r"[.\[\]!:]", field)[1:] if part]
    return out


def _bound_names(tree: ast.AST) -> set[str]:
    """Every name the source binds, so that a variable called ``type`` or ``id`` is not
    mistaken for the unavailable builtin."""
    bound: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Name) and isinstance(node.ctx, (ast.Store, ast.Del)):
            bound.add(node.id)
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            bound.add(node.name)
        elif isinstance(node, ast.arg):
            bound.add(node.arg)
        elif isinstance(node, ast.alias):
            bound.add((node.asname or node.name).split(".")[0])
        elif isinstance(node, ast.ExceptHandler) and node.name:
            bound.add(node.name)
    return bound


def _check_one(predicate: str, source: str) -> _Checked:
    def fail(kind: str, message: str, line: int | None = None) -> _Checked:
        return _Checked(error=GroundingError(predicate, kind, message, line))

    fname = function_name(predicate)
    if not isinstance(source, str):
        return fail("definition", f"the grounding source must be a string, not {type(source).__name__}")
    if not fname.isidentifier():
        return fail("definition", f"the predicate name {predicate!r} cannot be a Python function name; rename it")
    if len(source) > MAX_SOURCE_CHARS:
        return fail("forbidden", f"the source is {len(source)} characters long (limit {MAX_SOURCE_CHARS}); write a short function")
    try:
        tree = ast.parse(source, filename=f"<grounding {predicate}>")
        # compile() finds what the parser lets through (``return`` outside a function,
        # ``break`` outside a loop). It only compiles; nothing runs.
        compile(tree, f"<grounding {predicate}>", "exec", dont_inherit=True)
    except SyntaxError as exc:
        line = exc.lineno
        text = (exc.text or "").strip()
        if len(text) > 120:  # a 20 000-character line is not shown whole to the model
            text = text[:117] + "..."
        shown = f": `{text}`" if text else ""
        return fail("syntax", f"{type(exc).__name__}: {exc.msg} at line {line}{shown}", line)
    except (ValueError, RecursionError, MemoryError) as exc:  # null bytes, absurd nesting
        return fail("syntax", f"the source cannot be parsed: {type(exc).__name__}: {exc}")

    checker = _Checker(source, _bound_names(tree))
    checker.visit(tree)
    if checker.problems:
        problems = sorted(set(checker.problems))
        first = problems[0][0] or None
        shown = [f"line {line}: {msg}" for line, msg in problems[:5]]
        more = f" (and {len(problems) - 5} more)" if len(problems) > 5 else ""
        head = "" if len(problems) == 1 else f"{len(problems)} forbidden constructs: "
        return fail("forbidden", head + "; ".join(shown) + more, first)

    defs = [n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == fname]
    example = f"def {fname}(state, ...):"
    if not defs:
        others = [n.name for n in tree.body if isinstance(n, ast.FunctionDef)]
        found = f" (it defines {', '.join(others)})" if others else ""
        return fail(
            "definition",
            f"the source does not define the function `{fname}`{found}; write `{example}` at the top level",
        )
    if len(defs) > 1:
        lines = " and ".join(str(d.lineno) for d in defs)
        return fail("definition", f"`{fname}` is defined more than once (lines {lines}); keep one definition", defs[1].lineno)
    fn = defs[0]
    positional = [a.arg for a in (*fn.args.posonlyargs, *fn.args.args)]
    if not positional or positional[0] != "state":
        first = f"`{positional[0]}`" if positional else "missing"
        return fail(
            "definition",
            f"the first parameter of `{fname}` must be `state` (it is {first}); write `{example}`",
            fn.lineno,
        )
    if any(d is None for d in fn.args.kw_defaults):
        return fail("definition", f"`{fname}` has keyword-only parameters without defaults; take objects positionally", fn.lineno)
    objects = positional[1:]
    defaults = len(fn.args.defaults)
    required = len(objects) - min(defaults, len(objects))
    maximum = math.inf if fn.args.vararg else len(objects)
    return _Checked(required=required, maximum=maximum, params=tuple(objects))


# --------------------------------------------------------------------------- the sandbox


def _json_default(value: Any) -> Any:
    # Perception may hand over numpy arrays and scalars; the worker gets plain JSON.
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, (set, frozenset)):
        return sorted(value, key=repr)
    raise TypeError(f"the state holds a {type(value).__name__}, which is not JSON-like (dicts, lists, numbers, strings)")


class _WorkerDied(Exception):
    """The worker stopped answering: hung (``timed_out``) or dead."""

    def __init__(self, message: str, timed_out: bool) -> None:
        super().__init__(message)
        self.message = message
        self.timed_out = timed_out


class GroundingSandbox:
    """Runs untrusted grounding functions in a locked-down worker process.

    ``timeout_s`` is each predicate's time budget per :meth:`evaluate` call (its module
    code plus all its calls); ``memory_mb`` is how much memory the worker may allocate
    beyond what it uses after importing numpy. The worker starts on first use and is
    reused; :meth:`close` (or ``with``) stops it.

    Thread-safe (one request at a time). After ``os.fork`` the child starts its own worker.
    """

    def __init__(self, timeout_s: float = 5.0, memory_mb: int = 256) -> None:
        if not timeout_s > 0:
            raise ValueError(f"timeout_s must be a positive number of seconds, not {timeout_s!r}")
        if int(memory_mb) < 16:
            raise ValueError(f"memory_mb must be at least 16, not {memory_mb!r}")
        self.timeout_s = float(timeout_s)
        self.memory_mb = int(memory_mb)
        self._lock = threading.RLock()
        self._proc: subprocess.Popen | None = None
        self._owner = 0  # the pid that started the worker (fork safety)
        self._tmpdir: str | None = None
        self._buffer = bytearray()
        self._stderr_tail: collections.deque[bytes] = collections.deque(maxlen=64)
        self._limits: dict[str, Any] = {}
        self._worker_pid: int | None = None
        self._checked: dict[tuple[str, str], _Checked] = {}
        self._request_id = 0
        self._drainer: threading.Thread | None = None

    # ------------------------------------------------------------------ public API

    @property
    def worker_pid(self) -> int | None:
        """The pid of the running worker, or ``None`` when none runs."""
        return self._worker_pid if self._alive() else None

    @property
    def limits(self) -> dict[str, Any]:
        """The OS limits the current worker applied (name -> value, or why it was not set)."""
        return dict(self._limits)

    def check(self, functions: Mapping[str, str]) -> dict[str, GroundingError]:
        """Check grounding sources statically, without running them.

        ``functions`` maps predicate names to sources. Returns the predicates that fail
        (syntax, forbidden construct, no proper ``def``) with their errors; an empty
        dict means all passed.
        """
        return {pred: c.error for pred, source in functions.items() if (c := self._check(pred, source)).error}

    def evaluate(
        self,
        functions: Mapping[str, str],
        state: Mapping[str, Any],
        calls: Mapping[str, Sequence[Sequence[str]]],
    ) -> Evaluation:
        """Evaluate grounding functions on one state, in one round trip to the worker.

        ``functions`` maps predicate -> source; ``state`` is the JSON-like continuous
        state (numpy arrays are turned into lists); ``calls`` maps predicate -> the object
        tuples to evaluate it on. Functions failing :meth:`check` are not sent; a
        predicate in ``calls`` without a function, or whose parameters do not fit its
        tuples, gets a ``definition`` error. Each predicate's failure is reported on its
        own; the others still get values. Each predicate has ``timeout_s`` for its module
        code and all its calls together.

        Raises :class:`SandboxError` only if the worker cannot be started at all, and
        ``TypeError`` if ``state`` holds something that is not JSON-like.
        """
        # Every function given is checked, also those without calls this time.
        errors: dict[str, GroundingError] = self.check(functions)
        ready: dict[str, str] = {}
        for pred, tuples in calls.items():
            if not tuples:
                continue
            if pred not in functions:
                errors[pred] = GroundingError(
                    pred, "definition", f"no grounding function was given for `{pred}`; write `def {function_name(pred)}(state, ...)`"
                )
                continue
            checked = self._check(pred, functions[pred])
            if checked.error:
                errors[pred] = checked.error
                continue
            bad = next((t for t in tuples if not checked.required <= len(t) <= checked.maximum), None)
            if bad is not None:
                params = ", ".join(checked.params) or "no objects"
                errors[pred] = GroundingError(
                    pred,
                    "definition",
                    f"`{function_name(pred)}` takes {params} after `state`, but is called with "
                    f"{len(bad)} object(s) {tuple(bad)!r}; write `def {function_name(pred)}(state"
                    + "".join(f", o{i + 1}" for i in range(len(bad)))
                    + "):`",
                )
                continue
            ready[pred] = functions[pred]
        result = self._evaluate_unchecked(ready, state, {p: calls[p] for p in ready})
        return Evaluation(result.values, {**errors, **result.errors})

    def close(self) -> None:
        """Stop the worker (it is started again on the next call)."""
        with self._lock:
            self._stop(graceful=True)

    def __enter__(self) -> "GroundingSandbox":
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    def __del__(self) -> None:
        # Never raise from a finalizer; interpreter shutdown may have torn modules down.
        try:
            self._stop(graceful=False)
        except Exception:
            pass

    def __repr__(self) -> str:
        return f"GroundingSandbox(timeout_s={self.timeout_s:g}, memory_mb={self.memory_mb}, worker_pid={self.worker_pid})"

    # ------------------------------------------------------------------ evaluation

    def _check(self, predicate: str, source: str) -> _Checked:
        key = (predicate, source if isinstance(source, str) else repr(source))
        checked = self._checked.get(key)
        if checked is None:
            checked = _check_one(predicate, source)
            if len(self._checked) > 2048:  # bound the cache over a long run
                self._checked.clear()
            self._checked[key] = checked
        return checked

    def _evaluate_unchecked(
        self,
        functions: Mapping[str, str],
        state: Mapping[str, Any],
        calls: Mapping[str, Sequence[Sequence[str]]],
    ) -> Evaluation:
        """Send ``functions`` to the worker as they are, without the static check.

        Used by :meth:`evaluate` after checking, and by tests to show what the worker's
        own defences do with code the check would refuse. Do not call it with untrusted
        code in production.
        """
        state_json = json.dumps(state, default=_json_default, separators=(",", ":"))
        jobs = []
        for pred, source in functions.items():
            tuples = [tuple(str(a) for a in t) for t in calls.get(pred, ())]
            if tuples:
                jobs.append({"pred": pred, "fname": function_name(pred), "source": source, "calls": tuples})
        values: dict[tuple[str, tuple[str, ...]], bool] = {}
        errors: dict[str, GroundingError] = {}
        with self._lock:
            # Normally one round trip. If a function hangs or kills the worker, the
            # worker is replaced and the functions it had not reached yet are sent again,
            # so one bad function does not take the others' values with it.
            while jobs:
                done, culprit = self._round_trip(jobs, state_json)
                for job in jobs:
                    outcome = done.get(job["pred"])
                    if outcome is None:
                        continue
                    if isinstance(outcome, GroundingError):
                        errors[job["pred"]] = outcome
                    else:
                        for args, bit in zip(job["calls"], outcome):
                            values[(job["pred"], args)] = bit == "1"
                if culprit is None:
                    remaining = [j for j in jobs if j["pred"] not in done]
                    for job in remaining:  # the worker broke between jobs: nothing to retry safely
                        errors[job["pred"]] = GroundingError(job["pred"], "crash", "the sandbox stopped before evaluating it; evaluate again")
                    break
                errors[culprit.predicate] = culprit
                jobs = [j for j in jobs if j["pred"] not in done and j["pred"] != culprit.predicate]
        return Evaluation(values, errors)

    def _round_trip(self, jobs: list[dict], state_json: str) -> tuple[dict[str, Any], GroundingError | None]:
        """Run ``jobs`` in the worker. Returns the outcome per finished predicate (a
        '0'/'1' string or an error) and, if the worker had to be killed or died, the error
        of the predicate it was running."""
        self._ensure_worker()
        self._request_id += 1
        # The state is spliced in as text: serialized once, even when jobs are re-sent.
        line = (
            f'{{"id":{self._request_id},"timeout_s":{json.dumps(self.timeout_s)},"state":{state_json},'
            f'"jobs":{json.dumps(jobs, separators=(",", ":"))}}}\n'
        )
        done: dict[str, Any] = {}
        by_pred = {j["pred"]: j for j in jobs}
        current: str | None = None
        try:
            self._write(line.encode("utf-8"), deadline=time.monotonic() + _MARGIN_S + len(line) / 1e6)
            deadline = time.monotonic() + _MARGIN_S + self.timeout_s
            while True:
                msg = self._read_message(deadline)
                if "start" in msg and msg["start"] in by_pred and current is None:
                    current = msg["start"]
                    deadline = time.monotonic() + self.timeout_s + _MARGIN_S
                elif "result" in msg and msg["result"] == current:
                    done[current] = self._outcome(by_pred[current], msg)
                    current = None
                    deadline = time.monotonic() + _MARGIN_S
                elif "done" in msg and current is None:
                    if msg.get("done") != self._request_id:
                        raise _WorkerDied("the sandbox answered a different request", timed_out=False)
                    if msg.get("recycle"):
                        self._stop(graceful=True)  # it used much CPU time; start afresh next call
                    return done, None
                elif "fatal" in msg:
                    raise _WorkerDied(f"the sandbox refused the request: {msg['fatal']}", timed_out=False)
                else:
                    raise _WorkerDied("the sandbox sent a reply out of protocol", timed_out=False)
        except _WorkerDied as died:
            self._stop(graceful=False)
            if current is None:
                if not done:
                    # It failed before starting any function: the request itself (the
                    # state) is the problem, so every function of it gets the error.
                    for job in jobs:
                        done[job["pred"]] = GroundingError(job["pred"], "crash", died.message)
                return done, None
            kind = "timeout" if died.timed_out else "crash"
            if died.timed_out:
                message = (
                    f"did not finish within {self.timeout_s:g} s and could not be interrupted (probably stuck "
                    "in one long numpy or integer operation, or it swallowed the timeout with a bare `except:`); "
                    "the sandbox was restarted. A grounding function should only compare values in `state`"
                )
            else:
                message = died.message + "; the sandbox was restarted"
            return done, GroundingError(current, kind, message)

    def _outcome(self, job: dict, msg: dict) -> str | GroundingError:
        """Validate one result line; the worker runs untrusted code, so its replies are
        checked rather than trusted."""
        pred = job["pred"]
        error, values = msg.get("error"), msg.get("values")
        if error is not None:
            if not isinstance(error, dict) or error.get("kind") not in KINDS:
                return GroundingError(pred, "crash", "the sandbox sent a malformed error")
            line = error.get("line")
            return GroundingError(
                pred, error["kind"], str(error.get("message", ""))[:4000], line if isinstance(line, int) else None
            )
        if not isinstance(values, str) or len(values) != len(job["calls"]) or set(values) - {"0", "1"}:
            return GroundingError(pred, "crash", "the sandbox sent malformed values")
        return values

    # ------------------------------------------------------------------ the worker process

    def _alive(self) -> bool:
        return self._proc is not None and self._owner == os.getpid() and self._proc.poll() is None

    def _ensure_worker(self) -> None:
        if self._proc is not None and self._owner != os.getpid():
            # Forked: the worker and its pipes belong to the parent process. Forget them.
            self._proc = None
            self._tmpdir = None
        if self._alive():
            return
        self._stop(graceful=False)
        self._tmpdir = tempfile.mkdtemp(prefix="climb-sandbox-")
        env = {
            "PATH": os.defpath,
            "HOME": self._tmpdir,
            "TMPDIR": self._tmpdir,
            "LC_ALL": "C.UTF-8",
            # One BLAS thread: threads would multiply the address space the memory limit
            # has to cover, and a grounding function has no use for them.
            "OPENBLAS_NUM_THREADS": "1",
            "OMP_NUM_THREADS": "1",
            "MKL_NUM_THREADS": "1",
        }
        if "LD_LIBRARY_PATH" in os.environ:  # some installs find libpython or BLAS through it
            env["LD_LIBRARY_PATH"] = os.environ["LD_LIBRARY_PATH"]
        # Started by path with -I (no user site, no PYTHON* variables, no cwd on sys.path),
        # so the worker does not depend on how climb_core is installed.
        cmd = [
            sys.executable,
            "-I",
            "-B",
            "-c",
            "import runpy, sys; runpy.run_path(sys.argv.pop(1), run_name='__main__')",
            os.path.abspath(_worker.__file__),
            str(self.memory_mb),
        ]
        try:
            proc = subprocess.Popen(
                cmd,
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                cwd=self._tmpdir,
                env=env,
                close_fds=True,
                start_new_session=True,  # Ctrl-C in the terminal goes to CLIMB, not the worker
                bufsize=0,
            )
        except OSError as exc:
            raise SandboxError(f"cannot start the grounding sandbox worker: {exc}", hint="check that Python can run subprocesses") from exc
        self._proc, self._owner = proc, os.getpid()
        self._buffer = bytearray()
        self._stderr_tail = collections.deque(maxlen=64)
        # Drain stderr in the background so a chatty worker never blocks on a full pipe;
        # the tail explains a crash.
        self._drainer = threading.Thread(target=self._drain, args=(proc.stderr, self._stderr_tail), daemon=True)
        self._drainer.start()
        try:
            msg = self._read_message(time.monotonic() + _STARTUP_S)
        except _WorkerDied as died:
            self._stop(graceful=False)
            raise SandboxError(
                f"the grounding sandbox worker did not start: {died.message}",
                hint="check that numpy imports in this Python (python -c 'import numpy')",
            ) from None
        if not msg.get("ready") or not isinstance(msg.get("pid"), int):
            self._stop(graceful=False)
            raise SandboxError("the grounding sandbox worker did not start: it sent an unexpected greeting")
        self._worker_pid = msg["pid"]
        self._limits = dict(msg.get("limits") or {})

    @staticmethod
    def _drain(stream, tail: collections.deque) -> None:
        try:
            for chunk in iter(lambda: stream.read(4096), b""):
                tail.append(chunk)
        except (OSError, ValueError):
            pass

    def _stderr_text(self) -> str:
        text = b"".join(self._stderr_tail).decode("utf-8", "replace").strip()
        return text[-600:]

    def _write(self, data: bytes, deadline: float) -> None:
        assert self._proc is not None and self._proc.stdin is not None
        fd = self._proc.stdin.fileno()
        view = memoryview(data)
        while view:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise _WorkerDied("the sandbox did not accept the request", timed_out=True)
            _, writable, _ = select.select([], [fd], [], remaining)
            if not writable:
                continue
            try:
                # select said writable: at least PIPE_BUF bytes fit without blocking.
                written = os.write(fd, view[:4096])
            except (BrokenPipeError, OSError):
                raise _WorkerDied(self._death_message(), timed_out=False) from None
            view = view[written:]

    def _read_message(self, deadline: float) -> dict:
        """The next JSON line from the worker, or :class:`_WorkerDied`."""
        assert self._proc is not None and self._proc.stdout is not None
        fd = self._proc.stdout.fileno()
        while True:
            newline = self._buffer.find(b"\n")
            if newline > MAX_REPLY_BYTES or (newline < 0 and len(self._buffer) > MAX_REPLY_BYTES):
                raise _WorkerDied(f"the sandbox's reply is larger than {MAX_REPLY_BYTES:,} bytes", timed_out=False)
            if newline >= 0:
                raw = bytes(self._buffer[:newline])
                del self._buffer[: newline + 1]
                try:
                    msg = json.loads(raw)
                except ValueError:
                    raise _WorkerDied("the sandbox sent a reply that is not JSON", timed_out=False) from None
                if not isinstance(msg, dict):
                    raise _WorkerDied("the sandbox sent a reply that is not a JSON object", timed_out=False)
                return msg
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise _WorkerDied("the sandbox did not answer in time", timed_out=True)
            readable, _, _ = select.select([fd], [], [], remaining)
            if not readable:
                continue
            chunk = os.read(fd, 1 << 16)
            if not chunk:
                raise _WorkerDied(self._death_message(), timed_out=False)
            self._buffer += chunk

    def _death_message(self) -> str:
        assert self._proc is not None
        try:
            code = self._proc.wait(timeout=1.0)
        except subprocess.TimeoutExpired:
            code = None
        if code is not None and code < 0:
            sig = -code
            name = signal.Signals(sig).name if sig in signal.Signals._value2member_map_ else str(sig)
            why = {
                "SIGXCPU": "it used more CPU time than allowed",
                "SIGSEGV": "it crashed (a native fault, possibly out of memory inside numpy)",
                "SIGKILL": "it was killed (possibly by the system for using too much memory)",
                "SIGABRT": "it aborted (possibly out of memory inside numpy)",
            }.get(name, "it was stopped by a signal")
            message = f"the sandbox worker died with {name}: {why}"
        else:
            message = f"the sandbox worker exited unexpectedly (exit code {code})"
        tail = self._stderr_text()
        return f"{message}; its last output: {tail}" if tail else message

    def _stop(self, graceful: bool) -> None:
        proc, self._proc = self._proc, None
        tmpdir, self._tmpdir = self._tmpdir, None
        self._worker_pid = None
        if proc is not None and self._owner == os.getpid():
            try:
                if graceful and proc.poll() is None:
                    proc.stdin.close()  # EOF: the worker leaves its loop and exits
                    try:
                        proc.wait(timeout=1.0)
                    except subprocess.TimeoutExpired:
                        pass
                if proc.poll() is None:
                    proc.kill()
                    proc.wait(timeout=5.0)
            except (OSError, subprocess.TimeoutExpired):
                pass
            drainer = getattr(self, "_drainer", None)
            if drainer is not None:
                drainer.join(timeout=1.0)  # the worker is gone, so its stderr is at EOF
            for stream in (proc.stdin, proc.stdout, proc.stderr):
                try:
                    if stream is not None:
                        stream.close()
                except OSError:
                    pass
        if tmpdir is not None and self._owner == os.getpid():
            shutil.rmtree(tmpdir, ignore_errors=True)
