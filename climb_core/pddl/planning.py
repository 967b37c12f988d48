"""Running planners: requirement checks, and solving through unified-planning.

Planner plugins stay small by calling :func:`solve_with_unified_planning`; a planner
that is not reached through unified-planning implements ``Planner.solve`` itself.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import tempfile
import threading
import time
import warnings

from climb_core.errors import PDDLError, UnsupportedRequirementError
from climb_core.pddl.parsing import from_up_plan, parse_problem, requirements
from climb_core.types import GroundAction, Plan, PlannerResult, PlanStatus

#: Requirements that other flags stand for (PDDL 3.1 BNF).
_IMPLIED = {
    ":adl": {":strips", ":typing", ":negative-preconditions", ":disjunctive-preconditions",
             ":equality", ":quantified-preconditions", ":conditional-effects"},
    ":quantified-preconditions": {":existential-preconditions", ":universal-preconditions"},
    ":fluents": {":numeric-fluents", ":object-fluents"},
}


def expand_requirements(flags: frozenset[str]) -> frozenset[str]:
    """``flags`` with the flags each implies added (``:adl`` implies ``:typing``, ...)."""
    out = set(flags)
    changed = True
    while changed:
        changed = False
        for flag in list(out):
            extra = _IMPLIED.get(flag, set()) - out
            if extra:
                out |= extra
                changed = True
    return frozenset(out)


def unsupported_requirements(supported: frozenset[str], domain: str) -> list[str]:
    """The requirements ``domain`` declares that a planner supporting ``supported`` lacks."""
    declared = requirements(domain)
    ok = expand_requirements(supported)
    # A composite flag is fine when the planner supports everything it stands for.
    return sorted(r for r in declared if r not in ok and not (_IMPLIED.get(r) and _IMPLIED[r] <= ok))


def check_requirements(planner_name: str, supported: frozenset[str], domain: str) -> None:
    """Raise :class:`UnsupportedRequirementError` naming each requirement the planner lacks."""
    missing = unsupported_requirements(supported, domain)
    if missing:
        raise UnsupportedRequirementError(
            f"planner {planner_name!r} does not support {', '.join(missing)} "
            f"(the domain declares {' '.join(sorted(requirements(domain)))}; "
            f"{planner_name} supports {' '.join(sorted(supported))})",
            hint="choose another planner in the spec's planner.backend, or a domain without those requirements",
        )


_STATUS = {
    "SOLVED_SATISFICING": PlanStatus.SOLVED,
    "SOLVED_OPTIMALLY": PlanStatus.SOLVED,
    "UNSOLVABLE_PROVEN": PlanStatus.UNSOLVABLE,
    "UNSOLVABLE_INCOMPLETELY": PlanStatus.UNSOLVABLE,
    "TIMEOUT": PlanStatus.TIMEOUT,
    "MEMOUT": PlanStatus.ERROR,
    "INTERNAL_ERROR": PlanStatus.ERROR,
    "UNSUPPORTED_PROBLEM": PlanStatus.UNSUPPORTED,
}


#: Held while a solve has the process in its private working directory.
_CWD_LOCK = threading.Lock()


@contextlib.contextmanager
def _private_cwd():
    # Fast Downward writes output.sas into the working directory: two solves sharing a
    # directory (parallel evaluation workers, or two runs) clobber each other's file and
    # a solvable task comes back "unsolvable". Each solve gets a directory of its own.
    with _CWD_LOCK, tempfile.TemporaryDirectory(prefix="climb-plan-") as tmp:
        previous = os.getcwd()
        os.chdir(tmp)
        try:
            yield
        finally:
            os.chdir(previous)


def _solve_in_process(engine: str, domain: str, problem: str, timeout_s: float | None, params: dict):
    from unified_planning.shortcuts import OneshotPlanner

    up_problem = parse_problem(domain, problem)
    with warnings.catch_warnings(), _private_cwd():
        warnings.simplefilter("ignore")  # "does not support timeout": we enforce it ourselves
        with OneshotPlanner(name=engine, params=params or None) as planner:
            result = planner.solve(up_problem, timeout=timeout_s)
    status = _STATUS.get(result.status.name, PlanStatus.ERROR)
    plan = from_up_plan(result.plan) if result.plan is not None and status is PlanStatus.SOLVED else None
    logs = " ".join(str(l.message) for l in (result.log_messages or []))[-400:]
    return status, plan, logs


def _child(conn, engine, domain, problem, params):
    try:
        status, plan, logs = _solve_in_process(engine, domain, problem, None, params)
        conn.send(("ok", status.value, [(a.name, a.args) for a in plan] if plan else None, logs))
    except BaseException as exc:  # report everything to the parent
        conn.send(("error", f"{type(exc).__name__}: {exc}", None, ""))
    finally:
        conn.close()


def solve_with_unified_planning(
    engine: str,
    domain: str,
    problem: str,
    timeout_s: float | None,
    *,
    planner_name: str,
    isolate: bool = False,
    params: dict | None = None,
) -> PlannerResult:
    """Solve with a unified-planning one-shot engine and report a :class:`PlannerResult`.

    :param engine: the unified-planning engine name (``"fast-downward"``, ``"pyperplan"``).
    :param timeout_s: seconds allowed; ``None`` for no limit.
    :param planner_name: the CLIMB component name, for messages.
    :param isolate: run in a child process killed at the timeout, for engines that do
        not honour a timeout themselves.
    :param params: engine parameters passed to unified-planning.
    """
    start = time.perf_counter()
    try:
        parse_problem(domain, problem)  # parse errors are the caller's, not the planner's
    except PDDLError as exc:
        return PlannerResult(PlanStatus.ERROR, None, time.perf_counter() - start, planner_name, exc.message)
    if not isolate:
        try:
            status, plan, logs = _solve_in_process(engine, domain, problem, timeout_s, params or {})
        except Exception as exc:
            return PlannerResult(PlanStatus.ERROR, None, time.perf_counter() - start, planner_name, f"{type(exc).__name__}: {exc}")
        message = "" if status is PlanStatus.SOLVED else _status_message(status, timeout_s, logs)
        return PlannerResult(status, plan, time.perf_counter() - start, planner_name, message)

    # fork: the child starts at once with unified-planning already imported and the
    # problem already parsed.
    ctx = multiprocessing.get_context("fork")
    parent, child = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child, args=(child, engine, domain, problem, params or {}), daemon=True)
    proc.start()
    child.close()
    ready = parent.poll(timeout_s)
    elapsed = time.perf_counter() - start
    if not ready:
        proc.kill()
        proc.join()
        return PlannerResult(PlanStatus.TIMEOUT, None, elapsed, planner_name, _status_message(PlanStatus.TIMEOUT, timeout_s, ""))
    try:
        kind, status_value, actions, logs = parent.recv()
    except EOFError:
        proc.join()
        return PlannerResult(PlanStatus.ERROR, None, elapsed, planner_name, f"the planner process died (exit code {proc.exitcode})")
    proc.join()
    if kind == "error":
        return PlannerResult(PlanStatus.ERROR, None, elapsed, planner_name, status_value)
    status = PlanStatus(status_value)
    plan = Plan(tuple(GroundAction(n, tuple(a)) for n, a in actions)) if actions is not None else None
    message = "" if status is PlanStatus.SOLVED else _status_message(status, timeout_s, logs)
    return PlannerResult(status, plan, elapsed, planner_name, message)


def _status_message(status: PlanStatus, timeout_s: float | None, logs: str) -> str:
    if status is PlanStatus.TIMEOUT:
        return f"no plan within the time limit of {timeout_s:g} s"
    if status is PlanStatus.UNSOLVABLE:
        return "the planner proved that no plan reaches the goal from the initial state"
    if status is PlanStatus.UNSUPPORTED:
        return "the planner does not support this problem's features"
    return f"the planner failed{': ' + logs if logs else ''}"
