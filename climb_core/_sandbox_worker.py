"""The worker process of the grounding sandbox. Not a public API: run only by
:class:`climb_core.sandbox.GroundingSandbox`.

Grounding functions are written by a language model, so they are untrusted. This
process is where they run, never in CLIMB's own process. At start it imports math and
numpy, then locks itself down with OS limits *before* it reads any function:

* ``RLIMIT_AS``: address space capped at what it uses now plus ``memory_mb``;
* ``RLIMIT_NOFILE``: no descriptor beyond the ones already open, so no file or socket
  can be opened (stdin, stdout, stderr and the reply pipe stay usable);
* ``RLIMIT_FSIZE`` 0 (no file writes), ``RLIMIT_CORE`` 0, ``RLIMIT_NPROC`` 0 (no new
  processes), and ``RLIMIT_CPU`` (per request soft limit, lifetime hard cap);
* when started as root: ``chroot`` into its own empty working directory and ``setuid``
  to ``nobody`` (root ignores ``RLIMIT_NPROC`` and may rename or delete any file).

Each function then runs with a small whitelist of builtins, an ``__import__`` that only
hands out ``math`` and a numpy proxy without numpy's file IO, and a wall-clock timer
(``signal.setitimer``) per predicate.

Protocol (JSON lines). The worker's stdout is pointed at /dev/null so nothing that
prints can corrupt replies; replies go to a private duplicate of the original stdout.

* worker -> parent at start: ``{"ready": true, "pid": ..., "limits": {...}}``
* parent -> worker: ``{"id": n, "state": {...}, "timeout_s": t,
  "jobs": [{"pred": "on", "fname": "on", "source": "...", "calls": [["a", "b"], ...]}]}``
* worker -> parent, per job: ``{"start": "on"}`` then ``{"result": "on", "values": "0110...",
  "error": null | {"kind": ..., "message": ..., "line": ...}}`` (``values`` has one
  character per call, in order); finally ``{"done": n, "recycle": bool}``.

This file imports nothing from climb_core, so it is started by path (``runpy``) and
does not depend on how CLIMB is installed. The parent imports its constants.
"""

from __future__ import annotations

import gc
import json
import marshal
import math
import os
import reprlib
import signal
import sys
import types
import warnings

# ----------------------------------------------------------------- shared constants
# The parent's static check (climb_core.sandbox) imports these, so both layers agree.

#: numpy attributes that touch files, ctypes, or the interpreter's internals. Refused
#: statically as any attribute name, and absent from the numpy proxy at run time.
NUMPY_FORBIDDEN = frozenset(
    {
        "load", "save", "savez", "savez_compressed", "loadtxt", "savetxt", "genfromtxt",
        "fromfile", "tofile", "memmap", "DataSource", "ctypeslib", "ctypes", "lib",
        "dump", "dumps", "fromregex", "f2py", "testing", "distutils", "core",
        "show_config", "show_runtime", "info", "get_include", "add_docstring",
        "add_newdoc", "add_newdoc_ufunc",
    }
)

#: numpy submodules a grounding function may use (wrapped in proxies too).
NUMPY_SUBMODULES = frozenset({"linalg", "random", "fft", "polynomial", "emath", "exceptions"})

#: Modules a grounding function may import.
ALLOWED_MODULES = frozenset({"math", "numpy"})

#: The builtins a grounding function sees; everything else is not even defined.
SAFE_BUILTIN_NAMES = (
    "abs", "all", "any", "bool", "dict", "divmod", "enumerate", "filter", "float",
    "frozenset", "int", "isinstance", "iter", "len", "list", "map", "max", "min", "next",
    "pow", "range", "repr", "reversed", "round", "set", "slice", "sorted", "str", "sum",
    "tuple", "zip",
    "ArithmeticError", "AssertionError", "AttributeError", "Exception", "IndexError",
    "KeyError", "LookupError", "OverflowError", "RuntimeError", "StopIteration",
    "TypeError", "ValueError", "ZeroDivisionError", "FloatingPointError", "NotImplementedError",
    "callable", "chr", "format", "hash", "ord",
)

#: The error kinds the worker reports (the parent adds syntax/forbidden/definition ones).
KINDS = ("syntax", "forbidden", "definition", "runtime", "timeout", "memory", "bad-return", "crash")

#: Lifetime CPU cap of one worker (seconds). Before each request the soft limit is set
#: to "used so far + this request's budget", so a runaway C call is killed by SIGXCPU;
#: the worker asks to be recycled when it has used half the cap.
CPU_HARD_S = 3600

#: Error messages are cut to this many characters so a reply stays small.
MAX_MESSAGE = 2000


# ----------------------------------------------------------------- timer


class _Timeout(BaseException):
    """Raised by the SIGALRM handler. A BaseException so ``except Exception`` in a
    grounding function does not swallow it."""


_armed = False


def _on_alarm(signum, frame):
    # The timer may fire just after a predicate finished and was disarmed; ignore then.
    if _armed:
        raise _Timeout()


def _arm(seconds: float) -> None:
    global _armed
    _armed = True
    # Re-fire every 50 ms after the first expiry: a function that catches the first
    # timeout with a bare ``except:`` gets another one (the parent's hard deadline is
    # the last resort).
    signal.setitimer(signal.ITIMER_REAL, max(seconds, 0.001), 0.05)


def _disarm() -> None:
    global _armed
    _armed = False
    signal.setitimer(signal.ITIMER_REAL, 0)


# ----------------------------------------------------------------- restricted environment


def _module_proxy(module: types.ModuleType, name: str, submodules: dict) -> _ReadOnlyModule:
    """A fresh module object holding ``module``'s public attributes, minus the forbidden
    ones and minus any module-valued attribute not in ``submodules`` (so ``np.ma.core``
    and the like, which import ``builtins`` or ``os``, are out of reach)."""
    attrs = {}
    for attr in dir(module):
        if attr.startswith("_") or attr in NUMPY_FORBIDDEN:
            continue
        if attr in ("ma", "char", "rec", "strings", "typing", "dtypes", "matlib", "version", "conftest"):
            continue  # not needed by grounding functions; importing them costs memory
        try:
            value = getattr(module, attr)
        except Exception:  # numpy 2 raises for its expired aliases (np.float_, ...)
            continue
        if isinstance(value, types.ModuleType):
            if attr in submodules:
                attrs[attr] = submodules[attr]
            continue
        attrs[attr] = value
    return _read_only(name, getattr(module, "__doc__", None), attrs)


def _build_numpy_proxy():
    import numpy
    import numpy.exceptions
    import numpy.fft
    import numpy.linalg
    import numpy.polynomial
    import numpy.random

    # Submodules are imported now, before the descriptor limit makes imports impossible.
    subs = {}
    for sub in sorted(NUMPY_SUBMODULES):
        mod = getattr(numpy, sub)
        subs[sub] = _module_proxy(mod, f"numpy.{sub}", {})
    return numpy, _module_proxy(numpy, "numpy", subs), subs


def _make_env(np_proxy, np_subs) -> dict:
    """The globals template every predicate's scope is copied from."""
    math_proxy = _read_only("math", math.__doc__, {k: v for k, v in vars(math).items() if not k.startswith("_")})
    return {
        "__builtins__": _make_builtins(np_proxy, np_subs, math_proxy),
        "__name__": "grounding",
        "math": math_proxy,
        "np": np_proxy,
        "numpy": np_proxy,
    }


class _ReadOnlyModule(types.ModuleType):
    """A module object whose attributes cannot be rebound, so a function that assigns
    ``math.pi = 3`` or ``np.isclose = ...`` changes nothing for the functions after it
    (the static check refuses such assignments too)."""

    def __setattr__(self, name, value):
        raise AttributeError(f"module {self.__name__!r} is read-only in grounding functions")

    def __delattr__(self, name):
        raise AttributeError(f"module {self.__name__!r} is read-only in grounding functions")


def _read_only(name: str, doc, attrs: dict) -> _ReadOnlyModule:
    module = _ReadOnlyModule(name, doc)
    module.__dict__.update(attrs)  # the instance dict, bypassing __setattr__
    return module


def _make_builtins(np_proxy, np_subs, math_proxy):
    import builtins

    safe = {name: getattr(builtins, name) for name in SAFE_BUILTIN_NAMES}
    safe.update({"True": True, "False": False, "None": None})

    def _print(*args, **kwargs):  # printing is a no-op: stdout is the parent's business
        return None

    def _import(name, globals=None, locals=None, fromlist=(), level=0):
        # Mirrors what ``import x`` / ``from x import y`` ask of __import__.
        if level != 0:
            raise ImportError("relative imports are not available in grounding functions")
        root, _, rest = name.partition(".")
        if root == "math" and not rest:
            return math_proxy
        if root == "numpy":
            if not rest:
                return np_proxy
            if rest in np_subs:
                return np_subs[rest] if fromlist else np_proxy
        raise ImportError(f"import of {name!r} is not allowed: grounding functions may import only math and numpy")

    safe["print"] = _print
    safe["__import__"] = _import
    return safe


# ----------------------------------------------------------------- evaluation


def _line_in(tb, filename: str):
    """The deepest line of the traceback that lies in the grounding function's source."""
    line = None
    while tb is not None:
        if tb.tb_frame.f_code.co_filename == filename:
            line = tb.tb_lineno
        tb = tb.tb_next
    return line


def _source_line(source: str, line):
    lines = source.splitlines()
    if line and 1 <= line <= len(lines):
        return lines[line - 1].strip()
    return ""


def _where(source: str, line) -> str:
    text = _source_line(source, line)
    if line is None:
        return ""
    return f" at line {line}: `{text}`" if text else f" at line {line}"


def _call_text(fname: str, args) -> str:
    return f"{fname}({', '.join(['state', *map(repr, args)])})"


def _state_summary(state) -> str:
    """Which objects and keys the state has: said in KeyError messages so the model can
    fix the key it used."""
    if not isinstance(state, dict):
        return ""
    names = list(state)
    keys = sorted({k for v in state.values() if isinstance(v, dict) for k in v})
    shown = ", ".join(map(repr, names[:12])) + (", ..." if len(names) > 12 else "")
    return f"; the state has objects {shown} with keys {', '.join(map(repr, keys[:20]))}"


def _error(kind: str, message: str, line=None) -> dict:
    if len(message) > MAX_MESSAGE:
        message = message[: MAX_MESSAGE - 20] + " ... (message cut)"
    return {"kind": kind, "message": message, "line": line}


def _short_repr(value) -> str:
    short = reprlib.Repr()
    short.maxstring = short.maxother = 60
    short.maxlist = short.maxtuple = short.maxdict = short.maxset = 6
    try:
        shown = short.repr(value)
    except BaseException:  # a value whose repr fails or runs out of memory
        shown = f"<a {type(value).__name__}>"
    return shown if len(shown) <= 60 else shown[:57] + "..."


# Compiled sources: the same functions are evaluated on state after state.
_compiled: dict = {}


def _run_job(job: dict, state, state_blob: bytes, budget: float, env: dict, memory_mb: int):
    """Evaluate one predicate over all its calls. Returns ``(values, error)``: a string of
    '0'/'1' per call, or an error dict (and then no values)."""
    pred, fname, source = job["pred"], job["fname"], job["source"]
    calls = [tuple(args) for args in job["calls"]]
    filename = f"<grounding {pred}>"
    current = None  # the call being evaluated, for messages
    try:
        try:
            code = _compiled.get((filename, source))
            if code is None:
                code = compile(source, filename, "exec", dont_inherit=True)
                if len(_compiled) > 512:
                    _compiled.clear()
                _compiled[(filename, source)] = code
        except (SyntaxError, ValueError) as exc:
            line = getattr(exc, "lineno", None)
            return None, _error("syntax", f"{type(exc).__name__}: {getattr(exc, 'msg', exc)}{_where(source, line)}", line)
        # A fresh namespace per predicate, with its own copy of the builtins, so that a
        # function rebinding a builtin (``__builtins__["len"] = ...``) cannot change what
        # the next one sees; the modules in it are read-only.
        scope = dict(env)
        scope["__builtins__"] = dict(env["__builtins__"])
        np_bool = scope["np"].bool_
        out = []
        _arm(budget)
        try:
            exec(code, scope)
            fn = scope.get(fname)
            if not callable(fn):
                return None, _error("definition", f"the source does not define a function `{fname}(state, ...)`")
            for args in calls:
                current = args
                # Each call gets its own copy of the state, so a function that mutates
                # it cannot change what the next call (or predicate) sees.
                result = fn(marshal.loads(state_blob), *args)
                if result is True or result is False:
                    out.append("1" if result else "0")
                elif isinstance(result, np_bool):
                    out.append("1" if bool(result) else "0")
                else:
                    # reprlib: a 10-million-item list is shown as [0, 0, ...], not built
                    # into a gigabyte string first.
                    shown = _short_repr(result)
                    return None, _error(
                        "bad-return",
                        f"{_call_text(fname, args)} returned {shown} ({type(result).__name__}), expected True or "
                        "False; return a comparison such as `abs(z1 - z2) < 0.01`, or wrap the value in bool(...)",
                    )
        finally:
            _disarm()
        return "".join(out), None
    except _Timeout as exc:
        line = _line_in(exc.__traceback__, filename)
        during = f" during {_call_text(fname, current)}" if current is not None else " while its module code ran"
        return None, _error(
            "timeout",
            f"did not finish within {budget:g} s{during} (stopped{_where(source, line)}); a grounding function "
            "should only look up and compare values in `state`: remove unbounded loops and large computations",
            line,
        )
    except MemoryError as exc:
        # (The frames holding the big object are freed when this handler exits; the main
        # loop then runs the garbage collector.)
        line = _line_in(exc.__traceback__, filename)
        during = f" during {_call_text(fname, current)}" if current is not None else ""
        return None, _error(
            "memory",
            f"ran out of memory{during}{_where(source, line)} (the sandbox allows {memory_mb} MB); a grounding "
            "function needs only small lists and arrays built from the objects in `state`",
            line,
        )
    except BaseException as exc:  # anything the function raised, even odd BaseExceptions
        line = _line_in(exc.__traceback__, filename)
        try:
            text = str(exc)
        except BaseException:
            text = "<message could not be shown>"
        during = f" in {_call_text(fname, current)}" if current is not None else " while its module code ran"
        hint = ""
        if isinstance(exc, KeyError):
            hint = _state_summary(state)
        elif isinstance(exc, NameError):
            hint = "; only math, numpy (as np or numpy) and basic builtins are available"
        elif isinstance(exc, ImportError):
            hint = "; import only math and numpy"
        elif isinstance(exc, RecursionError):
            hint = "; avoid deep recursion"
        return None, _error("runtime", f"{type(exc).__name__}: {text}{during}{_where(source, line)}{hint}", line)


# ----------------------------------------------------------------- lockdown


def _vm_size() -> int | None:
    """This process's address-space size in bytes (Linux), read before the descriptor
    limit is set."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmSize:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def _open_fds() -> list[int]:
    fds = []
    for fd in range(0, 1024):
        try:
            os.fstat(fd)
        except OSError:
            continue
        fds.append(fd)
    return fds


def _set_limit(limits: dict, name: str, soft: int, hard: int | None = None) -> None:
    import resource

    res = getattr(resource, name, None)
    if res is None:
        limits[name] = "not available on this OS"
        return
    hard = soft if hard is None else hard
    _, cur_hard = resource.getrlimit(res)
    if cur_hard != resource.RLIM_INFINITY:
        # Only a privileged process may raise a hard limit; never ask for more.
        hard = min(hard, cur_hard)
        soft = min(soft, hard)
    try:
        resource.setrlimit(res, (soft, hard))
        limits[name] = soft
    except (ValueError, OSError) as exc:
        limits[name] = f"not set: {exc}"


def _lockdown(memory_mb: int, keep_fds: set[int]) -> dict:
    """Apply the OS limits. Returns what was set, for the parent to report and test."""
    limits: dict = {}
    vm = _vm_size()
    # Close anything the interpreter or numpy left open, so the descriptor limit below
    # leaves no spare descriptor to reuse.
    for fd in _open_fds():
        if fd not in keep_fds:
            try:
                os.close(fd)
            except OSError:
                pass
    if vm is not None:
        _set_limit(limits, "RLIMIT_AS", vm + memory_mb * 1024 * 1024)
    else:
        limits["RLIMIT_AS"] = "not set: address-space size unknown on this OS"
    _set_limit(limits, "RLIMIT_FSIZE", 0)
    _set_limit(limits, "RLIMIT_CORE", 0)
    _set_limit(limits, "RLIMIT_CPU", CPU_HARD_S, CPU_HARD_S)
    # Root is exempt from RLIMIT_NPROC; the limit is still set, harmlessly.
    _set_limit(limits, "RLIMIT_NPROC", 0)
    # New descriptors take the lowest free number; with every number below the limit in
    # use, open(), socket() and pipe() all fail with EMFILE.
    _set_limit(limits, "RLIMIT_NOFILE", max(keep_fds) + 1)
    _drop_root(limits)
    return limits


#: Who the worker becomes when it was started as root (``nobody`` on most systems).
UNPRIVILEGED_ID = 65534


def _drop_root(limits: dict) -> None:
    """When started as root: confine the worker to its own empty directory and become an
    unprivileged user.

    The descriptor limit stops open() and socket(), but calls that need no descriptor
    (mkdir, rename, unlink, chmod, kill, fork, system) would still act with root's
    rights; and root is exempt from ``RLIMIT_NPROC``. After ``chroot`` into the worker's
    working directory (an empty temp directory the parent made) and ``setuid(nobody)``,
    the host's files are out of sight, signals to other users' processes fail, and the
    process limit of 0 holds, so fork bombs fail at the first fork.
    """
    if not hasattr(os, "geteuid") or os.geteuid() != 0:
        limits["chroot"] = limits["uid"] = "not needed: not root"
        return
    try:
        os.chroot(".")
        os.chdir("/")
        limits["chroot"] = True
    except OSError as exc:
        limits["chroot"] = f"not set: {exc}"
    try:
        if hasattr(os, "setgroups"):
            os.setgroups([])
        os.setgid(UNPRIVILEGED_ID)
        os.setuid(UNPRIVILEGED_ID)
        limits["uid"] = os.getuid()
    except OSError as exc:
        limits["uid"] = f"not set: {exc}"


def _set_cpu_budget(seconds: float) -> bool:
    """Set the soft CPU limit to what was used so far plus ``seconds``. Returns whether
    the worker should be recycled (it has used half its lifetime cap)."""
    import resource

    usage = resource.getrusage(resource.RUSAGE_SELF)
    used = usage.ru_utime + usage.ru_stime
    try:
        _, hard = resource.getrlimit(resource.RLIMIT_CPU)
        soft = int(used + seconds) + 1
        if hard != resource.RLIM_INFINITY:
            soft = min(soft, hard)
        resource.setrlimit(resource.RLIMIT_CPU, (soft, hard))
    except (ValueError, OSError):
        pass
    return used > CPU_HARD_S / 2


# ----------------------------------------------------------------- main loop


def main(argv: list[str]) -> int:
    memory_mb = int(argv[0]) if argv else 256
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides when we stop
    if hasattr(signal, "SIGXFSZ"):
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a file write fails instead of killing us
    signal.signal(signal.SIGALRM, _on_alarm)

    # Replies go to a private copy of stdout; fd 1 becomes /dev/null so numpy or anything
    # else that prints cannot corrupt the protocol.
    reply_fd = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.close(devnull)
    # (sys.stdout still writes to fd 1, which is /dev/null now.)
    reply = os.fdopen(reply_fd, "w", encoding="utf-8", buffering=1)
    stdin = sys.stdin.buffer

    numpy, np_proxy, np_subs = _build_numpy_proxy()
    env = _make_env(np_proxy, np_subs)
    # numpy warnings (division by zero, nan comparisons) would only flood stderr.
    warnings.simplefilter("ignore")
    numpy.seterr(all="ignore")

    keep = {0, 1, 2, reply_fd}
    limits = _lockdown(memory_mb, keep)

    def send(obj) -> None:
        reply.write(json.dumps(obj, separators=(",", ":")) + "\n")

    send({"ready": True, "pid": os.getpid(), "limits": limits})
    while True:
        line = stdin.readline()
        if not line:
            return 0  # the parent closed our stdin: done
        try:
            request = json.loads(line)
            request_id = request.get("id")
            state = request["state"]
            budget = float(request["timeout_s"])
            jobs = request["jobs"]
            state_blob = marshal.dumps(state)
        except MemoryError:
            send({"fatal": "the request (state) does not fit in the sandbox's memory limit"})
            return 1
        except Exception as exc:
            send({"fatal": f"malformed request: {type(exc).__name__}: {exc}"})
            return 1
        recycle = _set_cpu_budget(budget * max(len(jobs), 1) + 5)
        for job in jobs:
            send({"start": job["pred"]})
            values, error = _run_job(job, state, state_blob, budget, env, memory_mb)
            numpy.seterr(all="ignore")  # undo np.seterr(...) a function may have called
            if error is not None and error["kind"] == "memory":
                gc.collect()  # give the memory back before the next predicate
            send({"result": job["pred"], "values": values, "error": error})
        # (No gc.collect() here: with numpy loaded a full collection costs milliseconds,
        # more than the whole evaluation; reference counting frees the request.)
        del state, state_blob, request
        send({"done": request_id, "recycle": recycle})


if __name__ == "__main__":
    # Started as ``python -I -c "runpy.run_path(<this file>)" <memory_mb>``; run_path sets
    # sys.argv[0] to this file, so the arguments follow it.
    sys.exit(main(sys.argv[1:]))
