"""Compose: build a system of components from a spec, and run it on the spec's tasks.

``climb_core.compose(spec)`` is what ``climb-cli compose`` calls; people embedding CLIMB
in their own planners call it the same way and then use the components, or
:meth:`System.run`, from Python.
"""

from __future__ import annotations

import datetime
import importlib
import inspect
import json
import os
import time
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import attrs

from climb_core.contracts import (
    Environment,
    LLMBackend,
    Perception,
    Planner,
    SkillLibrary,
    TaskSuite,
    Validator,
    check_contract,
)
from climb_core.llm.cost import add, money
from climb_core.errors import (
    ClimbError,
    ContractError,
    EnvironmentFault,
    LLMConfigurationError,
    LLMConnectionError,
    PDDLError,
    SpecError,
    UnknownComponentError,
)
from climb_core.loop.methods import get_method
from climb_core.plugins import PluginHost, did_you_mean, get_host
from climb_core.system.spec import ComponentSpec, Spec, check_value, load_spec
from climb_core.types import RunContext, Task, TaskResult

#: Settings whose relative paths are read relative to the spec file's folder.
_PATH_SETTINGS = ("path", "cassette", "calibration", "file", "folder")


def _is_path_setting(key: str) -> bool:
    return key in _PATH_SETTINGS or key.endswith(("_path", "_file", "_dir"))


def _resolve_factory(host: PluginHost, cspec: ComponentSpec) -> tuple[Callable[..., Any], str]:
    if ":" in cspec.backend:
        module_name, _, attr = cspec.backend.partition(":")
        try:
            module = importlib.import_module(module_name)
        except Exception as exc:
            raise cspec.error(f"cannot import module {module_name!r} for {cspec.backend}: {type(exc).__name__}: {exc}",
                              "backend", hint="check the module is installed and importable") from None
        factory = getattr(module, attr, None)
        if factory is None:
            names = [n for n in dir(module) if not n.startswith("_")]
            raise cspec.error(f"module {module_name!r} has no {attr!r}{did_you_mean(attr, names)}", "backend")
        return factory, cspec.backend
    try:
        return host.get(cspec.kind, cspec.backend).factory, cspec.backend
    except UnknownComponentError as exc:
        raise SpecError(exc.message, path=cspec.role if cspec.short or cspec.line is None else f"{cspec.role}.backend",
                        line=cspec.line, file=cspec.file, hint=exc.hint) from None
    except ClimbError as exc:
        raise SpecError(exc.message, path=cspec.role, line=cspec.line, file=cspec.file, hint=exc.hint) from None


def _signature_target(factory: Callable[..., Any]) -> Callable[..., Any]:
    target = getattr(factory, "target", None)  # lazily imported built-ins name their class
    if isinstance(target, str):
        module, _, attr = target.partition(":")
        return getattr(importlib.import_module(module), attr)
    return factory


def build_component(host: PluginHost, cspec: ComponentSpec, base_dir: str = ".", **context: Any) -> Any:
    """Build the component a spec role names, checking its settings against the
    factory's signature and the result against its kind's contract.

    :param context: extra keyword arguments (``suite=``, ``skills=``) passed only when
        the factory accepts them.
    """
    factory, name = _resolve_factory(host, cspec)
    target = _signature_target(factory)
    try:
        signature = inspect.signature(target)
    except (TypeError, ValueError):
        signature = None
    settings = dict(cspec.settings)
    for key, value in settings.items():
        if _is_path_setting(key) and isinstance(value, str) and value and not os.path.isabs(value):
            settings[key] = str(Path(base_dir, value))
    kwargs: dict[str, Any] = {}
    if signature is not None:
        params = signature.parameters
        var_kw = any(p.kind is p.VAR_KEYWORD for p in params.values())
        accepted = [n for n, p in params.items() if p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD) and n not in context and n != "self"]
        for key, value in settings.items():
            if key not in params and not var_kw:
                raise cspec.error(
                    f"{name} has no setting {key!r}{did_you_mean(key, accepted)}; its settings are {', '.join(accepted) or 'none'}",
                    key,
                )
            if key in params:
                settings[key] = check_value(value, params[key].annotation, f"{cspec.role}.{key}", cspec.setting_lines.get(key, cspec.line), cspec.file)
        missing = [n for n in accepted if params[n].default is inspect.Parameter.empty and n not in settings]
        if missing:
            raise cspec.error(f"{name} needs the setting{'s' if len(missing) > 1 else ''} {', '.join(missing)}",
                              hint=f"add {missing[0]}: ... under {cspec.role}")
        for key, value in context.items():
            if key in params or var_kw:
                kwargs[key] = value
    try:
        component = factory(**settings, **kwargs)
    except ClimbError as exc:
        # The component's own message usually names it already ("litellm backend: ...").
        message = exc.message if name.split(":")[-1].lower() in exc.message.lower()[:60] else f"{name}: {exc.message}"
        raise SpecError(message, path=cspec.role, line=cspec.line, file=cspec.file, hint=exc.hint) from None
    except (TypeError, ValueError) as exc:
        raise cspec.error(f"{name} refused its settings: {exc}") from None
    try:
        check_contract(cspec.kind, component, name=name)
    except ContractError as exc:
        raise SpecError(exc.message, path=cspec.role, line=cspec.line, file=cspec.file, hint=exc.hint) from None
    return component


@attrs.frozen
class RunResult:
    """What a run produced: its context (name, directory) and each task's result."""

    run: RunContext
    results: tuple[TaskResult, ...]
    #: Why the run stopped before its last task (``climb.max_cost`` spent), or "".
    stopped: str = ""

    @property
    def solved(self) -> int:
        return sum(r.success for r in self.results)


@attrs.define
class System:
    """The composed components of a spec, ready to run tasks.

    Each component was checked against its contract (``climb_core.contracts``) when it
    was built; the annotations say which, for a reader and a type checker.
    """

    spec: Spec
    host: PluginHost
    suite: TaskSuite
    environment: Environment
    skills: SkillLibrary
    planner: Planner
    validator: Validator
    perception: Perception
    llm: LLMBackend | None = None
    _domain_text: str | None = None
    _sandbox: Any = None  # a climb_core.sandbox.GroundingSandbox, started on first use
    #: What the current run's model calls have cost so far, in USD (``None``: unknown).
    run_cost: float | None = 0.0

    # ------------------------------------------------------------------ tasks

    def tasks(self, ids: Sequence[str] | None = None) -> list[Task]:
        """The tasks to run: ``ids`` if given, else the spec's, else all of the suite's."""
        every = list(self.suite.tasks())
        wanted = ids if ids else self.spec.tasks
        if not wanted:
            return every
        by_id = {t.id: t for t in every}
        out = []
        for task_id in wanted:
            if task_id not in by_id:
                from_spec = not ids
                raise SpecError(
                    f"suite {self.suite.name!r} has no task {task_id!r}{did_you_mean(task_id, by_id)}; "
                    f"it has {', '.join(list(by_id)[:12])}{' ...' if len(by_id) > 12 else ''}",
                    path="tasks" if from_spec else "--task", line=self.spec.tasks_line if from_spec else None,
                    file=self.spec.file if from_spec else "",
                )
            out.append(by_id[task_id])
        return out

    def known_domain(self) -> str:
        """The domain PDDL of known-domain mode: the suite's ground truth, a domain file,
        or the current version of a world-model store."""
        if self._domain_text is not None:
            return self._domain_text
        where = self.spec.domain
        if where == "ground-truth":
            text = self.suite.ground_truth_domain
            if not text:
                raise SpecError(f"suite {self.suite.name!r} has no ground-truth domain", path="domain", file=self.spec.file,
                                hint="give a domain file or a model store instead")
        elif where and os.path.isdir(where):
            from climb_core.store.model_store import ModelStore

            text = ModelStore(where).load().domain
        elif where:
            text = Path(where).read_text()
        else:
            raise SpecError("this spec gives no domain", path="domain", file=self.spec.file)
        self._domain_text = text
        return text

    # ------------------------------------------------------------------ running

    def run(self, task_ids: Sequence[str] | None = None, run_dir: str | None = None, *,
            reporter: Any = None, log: bool = True) -> RunResult:
        """Run the spec's method on the tasks and return every task's result.

        :param task_ids: the tasks to run; by default the spec's.
        :param run_dir: the run's directory; by default ``<spec.run_dir>/<timestamp>-<name>``.
        :param reporter: an observer for the console (``climb_core.system.observers.ConsoleReporter``).
        :param log: write the JSON-lines run log and results into the run directory.
        """
        from climb_core.system.observers import JsonLinesAppender, RunLog, TranscriptWriter, to_jsonable

        try:
            method = get_method(self.spec.method, self.host)
        except ClimbError as exc:
            raise SpecError(exc.message, path="method", file=self.spec.file, hint=exc.hint) from None
        tasks = self.tasks(task_ids)
        directory = Path(run_dir) if run_dir else _new_run_dir(self.spec.run_dir, self.spec.name)
        if log or "{run_dir}" in (self.spec.climb.store or ""):
            directory.mkdir(parents=True, exist_ok=True)
        run = RunContext(self.spec.name, str(directory), self.spec.method, len(tasks))
        observers = []
        if log:
            observers.append(RunLog(directory / "run.jsonl"))
            if method.needs_llm:  # a transcript of the model's exchanges
                observers.append(TranscriptWriter(directory / "transcript.md"))
            (directory / "spec.json").write_text(json.dumps(self.spec.raw, indent=2, default=str))
        if reporter is not None:
            observers.append(reporter)
        for obs in observers:
            self.host.register_observer(obs)
        start_run = getattr(self.environment, "start_run", None)
        if callable(start_run):
            start_run(run)  # the world's files (frames, command logs) go into this run's directory
        results: list[TaskResult] = []
        self.run_cost, stopped = 0.0, ""
        max_cost = self.spec.climb.max_cost
        # One line per finished task, written as it finishes: a killed run keeps them.
        results_log = JsonLinesAppender(directory / "results.jsonl") if log else None
        try:
            self.host.hook.run_started(run=run, spec=self.spec.raw)
            for index, task in enumerate(tasks):
                self.host.hook.task_started(run=run, task=task, index=index)
                start = time.perf_counter()
                stop = False
                try:
                    result = method.run_task(self, run, task)
                except (LLMConfigurationError, LLMConnectionError):
                    # No task can go on without the model: stop the run; the finished
                    # tasks' results are already on disk.
                    self.host.hook.run_finished(run=run, results=results)
                    raise
                except EnvironmentFault as fault:
                    # Not the model's fault: the task ends here, with what it had done.
                    result = _faulted(task, self.spec.method, fault, left=len(tasks) - index - 1)
                    stop = fault.stop_run
                except (PDDLError, ClimbError) as exc:
                    # A task that cannot go on ends as a failure with its reason; the
                    # run goes on with the next task.
                    result = TaskResult(task.id, False, self.spec.method, reason=str(exc))
                result = attrs.evolve(result, time_s=time.perf_counter() - start)
                results.append(result)
                if results_log is not None:
                    results_log.append(to_jsonable(result))
                self.host.hook.task_finished(run=run, task=task, result=result)
                self.run_cost = add(self.run_cost, result.cost)
                if max_cost is not None and index + 1 < len(tasks) and (self.run_cost is None or self.run_cost >= max_cost):
                    # The budget is spent: the tasks left are not started (a later run can do them).
                    stopped = (f"the run stopped after {index + 1} of {len(tasks)} tasks: its model calls cost "
                               f"{money(self.run_cost)}, and climb.max_cost is {max_cost} USD")
                    break
                if stop:
                    break  # the fault says the world needs a person before it goes on
            self.host.hook.run_finished(run=run, results=results)
        finally:
            if results_log is not None:
                results_log.close()
            for obs in observers:
                self.host.unregister_observer(obs)
                close = getattr(obs, "close", None)
                if close:
                    close()
        return RunResult(run, tuple(results), stopped)

    def sandbox(self):
        """The grounding sandbox of this system, started on first use and kept for the
        run, so that evaluating a state costs one round trip, not a process start."""
        if self._sandbox is None:
            from climb_core.sandbox import GroundingSandbox, warn_process_only

            cfg = self.spec.climb
            sandbox = GroundingSandbox(timeout_s=cfg.sandbox_timeout_s, memory_mb=cfg.sandbox_memory_mb, isolation=cfg.sandbox)
            # Fail closed, before any model-written code is at hand: no jail here and no
            # opt-out in the spec stops the run with what to do.
            sandbox.require()
            if cfg.sandbox == "process-only":
                warn_process_only(self.spec.file)
            self._sandbox = sandbox
        return self._sandbox

    def close(self) -> None:
        """Release the environment's resources (simulators, robot connections) and the sandbox."""
        close = getattr(self.environment, "close", None)
        if callable(close):
            close()
        if self._sandbox is not None:
            self._sandbox.close()
            self._sandbox = None


def _faulted(task: Task, method: str, fault: EnvironmentFault, left: int) -> TaskResult:
    """The result of a task an environment fault ended: what it had done, the fault as its reason."""
    base = fault.partial if isinstance(fault.partial, TaskResult) else TaskResult(task.id, False, method)
    reason = f"environment fault: {fault.message}"
    if fault.stop_run:
        reason += "; the run stops here" + (f" ({left} task{'s' if left != 1 else ''} not started)" if left else "")
    if fault.hint:
        reason += f"; {fault.hint}"
    return attrs.evolve(base, task_id=task.id, success=False, method=method, reason=reason, fault=fault.message)


def _new_run_dir(parent: str, name: str) -> Path:
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    base = Path(parent, f"{stamp}-{name}")
    candidate, n = base, 1
    while candidate.exists():
        n += 1
        candidate = Path(f"{base}-{n}")
    return candidate


def check_interfaces(skills_spec: ComponentSpec, skills: Any, env_spec: ComponentSpec, environment: Any) -> None:
    """Refuse a skill library whose implementations need an interface the environment
    does not offer (as a planner is refused a domain it cannot take): the first action
    would otherwise fail with an error that is not the model's to repair."""
    needed = getattr(skills, "interface", None)
    if not needed:
        return  # the library asks for nothing in particular
    offered = tuple(getattr(environment, "interfaces", ()) or ())
    if needed in offered:
        return
    lib, env = skills_spec.backend, env_spec.backend
    has = f"it offers {', '.join(repr(i) for i in offered)}" if offered else "it declares no interfaces"
    raise SpecError(
        f"skill library {lib!r} needs the {needed!r} interface, which environment {env!r} does not offer ({has})",
        path=skills_spec.role, line=skills_spec.line, file=skills_spec.file,
        hint=f"choose a skill library written for environment {env!r}, or an environment that offers {needed!r} "
             f"(climb-cli plugins list shows both)")


def compose(spec: Spec | str | os.PathLike | Mapping[str, Any], *, overrides: Mapping[str, str] | None = None,
            host: PluginHost | None = None) -> System:
    """Build the system a spec describes.

    :param spec: a :class:`Spec`, a path to a YAML spec, or the spec as a mapping.
    :param overrides: dotted-path settings applied after reading (``{"planner.backend": "pyperplan"}``).
    :param host: the plugin host; by default the installed plugins.
    :returns: a :class:`System`; call :meth:`System.run` to run its tasks.
    """
    host = host or get_host()
    if not isinstance(spec, Spec):
        spec = load_spec(spec, overrides, host=host)
    elif overrides:
        raise SpecError("overrides apply to a spec being read; this Spec is already validated",
                        hint="pass the spec's path or mapping with overrides, or call load_spec(source, overrides) first")
    base = spec.base_dir
    c = spec.components
    suite = build_component(host, c["suite"], base)
    skills_spec = c.get("skills") or ComponentSpec("skills", "skill_library", suite.skill_library, {}, spec.file, c["suite"].line)
    skills = build_component(host, skills_spec, base, suite=suite)
    environment = build_component(host, c["environment"], base, suite=suite, skills=skills)
    check_interfaces(skills_spec, skills, c["environment"], environment)
    planner = build_component(host, c["planner"], base)
    validator = build_component(host, c["validator"], base)
    perception = build_component(host, c["perception"], base)
    llm = build_component(host, c["llm"], base) if "llm" in c else None
    system = System(spec, host, suite, environment, skills, planner, validator, perception, llm)
    if get_method(spec.method, host).needs_domain:  # refuse now a planner that cannot take the given domain
        from climb_core.pddl.planning import check_requirements

        domain = system.known_domain()
        try:
            check_requirements(c["planner"].backend, frozenset(planner.supported_requirements), domain)
        except ClimbError as exc:
            raise c["planner"].error(exc.message, hint=exc.hint) from None
    return system
