"""Evaluation sweeps: methods x suites x tasks x repeats, on one machine or on Ray.

A sweep is cut into *units*. A method that treats tasks independently gets one unit per
task; ``climb-continual`` gets one unit per (suite, repeat), since each task starts
from the model the previous one stored. Workers append one JSON line per finished task
to ``results.jsonl`` as they go, so an interrupted sweep loses at most the tasks in
flight, and a rerun skips every (method, suite, task, repeat) already there, when it
answered the same question: each result carries the fingerprint of what decided it
(``climb_core.evaluation.fingerprint``), and a results directory holding other answers for the
same method and suite is refused unless the new ones are added beside them.

Model exchanges go through a disk cache keyed by the full request, so a rerun makes no
model calls and gives the same results.
"""

from __future__ import annotations

import fcntl
import json
import os
import time
from pathlib import Path
from typing import Callable, Iterable, Mapping, Sequence

import attrs

from climb_core.evaluation import fingerprint as fingerprint
from climb_core.errors import ClimbError, SpecError

# The methods a sweep compares are the registered methods' variants
# (climb_core.loop.methods.method_variants): llm-plan, climb-zero-shot, climb-few-shot,
# climb-continual, and any a plugin adds.


@attrs.frozen
class EvalUnit:
    """Work for one worker: some tasks of one suite under one method and repeat."""

    method: str
    suite: str  # as the sweep was given it: a registered name or a folder
    repeat: int
    tasks: tuple[str, ...]
    suite_name: str = ""  # the suite's own name, as results and reports show it
    fingerprint: str = ""  # of what decides the unit's outcome (climb_core.evaluation.fingerprint)

    @property
    def label(self) -> str:
        """The suite as results name it."""
        return self.suite_name or suite_label(self.suite)


@attrs.frozen
class EvalRow:
    """One result line: a task under a method, a suite and a repeat."""

    method: str
    suite: str
    task: str
    repeat: int
    success: bool
    rollouts: int
    llm_calls: int
    cached_calls: int
    prompt_tokens: int
    completion_tokens: int
    scripted: bool
    model: str
    time_s: float
    timings: Mapping[str, float]
    reason: str
    index: int  # the task's position in the suite's curriculum
    fingerprint: str = ""  # of what decided the result; "" in results written before fingerprints
    #: What the task's model calls cost in USD (litellm's cost map); None: unknown, or a
    #: row written before costs were recorded.
    cost_usd: float | None = None
    #: The method's own measurements (``TaskResult.details``), e.g. the grounding scores.
    details: Mapping = attrs.field(factory=dict)

    def key(self) -> tuple[str, str, str, int, str]:
        """What identifies a result: its place in the sweep, and the question it answered."""
        return (self.method, self.suite, self.task, self.repeat, self.fingerprint)


def read_rows(path: str | os.PathLike) -> list[EvalRow]:
    """The rows of a results file; a torn last line (a killed worker) is skipped, and a
    field added since a line was written takes its default."""
    path = Path(path)
    if not path.is_file():
        return []
    rows = []
    fields = attrs.fields(EvalRow)
    required = {f.name for f in fields if f.default is attrs.NOTHING}
    for line in path.read_text().splitlines():
        try:
            data = json.loads(line)
        except ValueError:
            continue
        if isinstance(data, dict) and required <= set(data):
            rows.append(EvalRow(**{f.name: data[f.name] for f in fields if f.name in data}))
    return rows


def append_row(path: Path, row: EvalRow) -> None:
    """Append one result line (safe against workers appending at the same time)."""
    line = json.dumps(attrs.asdict(row)) + "\n"
    with open(path, "a", encoding="utf-8") as fh:
        # Workers in other processes append to the same file: one locked write per line.
        fcntl.flock(fh, fcntl.LOCK_EX)
        fh.write(line)
        fh.flush()
        os.fsync(fh.fileno())
        fcntl.flock(fh, fcntl.LOCK_UN)


# --------------------------------------------------------------------------- planning the sweep


def suite_override(suite: str) -> str:
    """The spec's ``suite`` for a ``--suites`` entry: a registered name, or a folder
    laid out as ``domain.pddl``, ``domain.nl``, ``pNN.pddl``, ``pNN.nl``."""
    if os.path.isdir(suite):
        return json.dumps({"backend": "pddl-folder", "path": os.path.abspath(suite), "name": Path(suite).name})
    return suite


def suite_sets(spec_path: str, suite: str, overrides: Mapping[str, str] | None) -> dict[str, str]:
    """The override that selects ``suite``: none when it is the spec's own suite, whose
    settings (count, seed, ...) are then kept."""
    from climb_core.system.spec import load_spec

    if suite == load_spec(spec_path, overrides).components["suite"].backend:
        return {}
    return {"suite": suite_override(suite)}


def suite_label(suite: str) -> str:
    """How a suite is named in results: a folder by its name."""
    return Path(suite).name if os.path.isdir(suite) else suite


def plan_units(spec_path: str, methods: Sequence[str], suites: Sequence[str], repeats: int,
               overrides: Mapping[str, str] | None = None) -> list[EvalUnit]:
    """Every unit of a sweep, in a deterministic order, each with its suite's name and
    its fingerprint."""
    return plan_sweep(spec_path, methods, suites, repeats, overrides)[0]


def plan_sweep(spec_path: str, methods: Sequence[str], suites: Sequence[str], repeats: int,
               overrides: Mapping[str, str] | None = None) -> tuple[list[EvalUnit], dict[str, dict]]:
    """The units of a sweep (:func:`plan_units`), and fingerprint -> ``{"method",
    "suite", "description"}`` for the fingerprints they carry."""
    from climb_core.loop.methods import method_variants

    variants = method_variants()
    unknown = [m for m in methods if m not in variants]
    if unknown:
        raise SpecError(f"unknown method{'s' if len(unknown) > 1 else ''} {', '.join(unknown)}; methods are {', '.join(variants)}",
                        hint="run `climb-cli plugins list` to see the installed methods")
    units = []
    described: dict[str, dict] = {}
    for suite in suites:
        name, task_ids = _suite_tasks(spec_path, suite, overrides)
        for method in methods:
            continual = variants[method].continual
            description = describe_unit(spec_path, method, suite, overrides, task_ids if continual else None)
            fp = fingerprint.digest(description)
            described[fp] = {"method": method, "suite": name, "description": description}
            for repeat in range(repeats):
                if continual:
                    units.append(EvalUnit(method, suite, repeat, tuple(task_ids), name, fp))
                else:
                    units += [EvalUnit(method, suite, repeat, (t,), name, fp) for t in task_ids]
    return units, described


def _suite_tasks(spec_path: str, suite: str, overrides: Mapping[str, str] | None) -> tuple[str, list[str]]:
    """The suite's name, and the spec's tasks when ``suite`` is the spec's own suite, else
    all of the suite's."""
    from climb_core.plugins import get_host
    from climb_core.system.spec import load_spec
    from climb_core.system.compose import build_component

    own = load_spec(spec_path, overrides)
    spec = load_spec(spec_path, {**(overrides or {}), **suite_sets(spec_path, suite, overrides)})
    built = build_component(get_host(), spec.components["suite"], spec.base_dir)
    name = str(getattr(built, "name", "") or suite_label(suite))
    every = [t.id for t in built.tasks()]
    if own.tasks and suite == own.components["suite"].backend:
        missing = [t for t in own.tasks if t not in every]
        if missing:
            raise SpecError(f"suite {suite!r} has no task {', '.join(missing)}", path="tasks", file=own.file)
        return name, list(own.tasks)
    return name, every


def unit_sets(spec_path: str, method: str, suite: str, overrides: Mapping[str, str] | None) -> dict[str, str]:
    """The overrides that make the spec run the evaluation variant ``method`` on ``suite``
    (the store aside): the variant's method, rollouts, continual flag and own settings."""
    from climb_core.loop.methods import variant

    chosen = variant(method)
    return {
        **(overrides or {}),
        **suite_sets(spec_path, suite, overrides),
        "method": chosen.method,
        "climb.max_rollouts": str(chosen.max_rollouts),
        "climb.continual": "true" if chosen.continual else "false",
        **{k: json.dumps(v) for k, v in chosen.settings.items()},
    }


def describe_unit(spec_path: str, method: str, suite: str, overrides: Mapping[str, str] | None,
                  continual_tasks: Sequence[str] | None = None) -> dict:
    """What decides the outcome of ``method`` on ``suite`` (:func:`climb_core.evaluation.fingerprint.describe`)."""
    from climb_core.system.spec import load_spec

    spec = load_spec(spec_path, unit_sets(spec_path, method, suite, overrides))
    return fingerprint.describe(spec, continual_tasks, model=model_name(spec))


def model_name(spec, backend=None) -> str:
    """The model a spec's language-model backend asks: the ``model`` setting, else the
    backend's own answer where it has one (litellm's ``model_name`` reads
    ``$CLIMB_MODEL``), else the backend's name.

    :param backend: the built backend; built here when not given.
    """
    llm = spec.components.get("llm")
    if llm is None:
        return ""
    if llm.settings.get("model"):
        return str(llm.settings["model"])
    if backend is None:
        from climb_core.plugins import get_host
        from climb_core.system.compose import build_component

        try:
            backend = build_component(get_host(), llm, spec.base_dir)
        except ClimbError:  # it cannot be built here (no key, say): its name stands for it
            return llm.backend
    backend = getattr(backend, "inner", backend)  # through the cache
    return str(getattr(backend, "model_name", "") or llm.backend)


# --------------------------------------------------------------------------- running one unit

_SYSTEMS: dict = {}


def _system_for(spec_path: str, overrides: Mapping[str, str]):
    """A composed system, built once per worker for each distinct set of overrides."""
    from climb_core.system.compose import compose

    key = (spec_path, tuple(sorted(overrides.items())))
    if key not in _SYSTEMS:
        _SYSTEMS[key] = compose(spec_path, overrides=dict(overrides))
    return _SYSTEMS[key]


def unit_dir(out: str | os.PathLike, kind: str, unit: EvalUnit) -> Path:
    """Where a unit keeps its ``runs`` or its ``stores``: one folder per method, suite,
    fingerprint and repeat, so results added beside others never share a store."""
    return Path(out) / kind / unit.method / unit.label / (unit.fingerprint or "-") / f"r{unit.repeat}"


def run_unit(spec_path: str, unit: EvalUnit, out: str, overrides: Mapping[str, str] | None = None,
             cache: str | None = None) -> list[dict]:
    """Run one unit and append a row per finished task to ``out/results.jsonl``.

    Runs in a worker process (local pool or Ray); returns the rows as dicts. Tasks with
    a row of the same fingerprint in ``out/results.jsonl`` are skipped.
    """
    from climb_core.llm.cache import CachedBackend, backend_identity

    out_dir = Path(out)
    sets = {**unit_sets(spec_path, unit.method, unit.suite, overrides),
            "climb.store": json.dumps(str(unit_dir(out_dir, "stores", unit)))}
    system = _system_for(spec_path, sets)
    llm_spec = system.spec.components.get("llm")
    if cache and llm_spec is not None and not isinstance(system.llm, CachedBackend):
        # The settings as they decide replies (a cassette by its content, not its path),
        # so the cache answers the same on a cluster node as here.
        settings = fingerprint.resolved_settings(llm_spec.settings, system.spec.base_dir)
        system.llm = CachedBackend(system.llm, cache, backend_identity(llm_spec.backend, settings))
    index = {t.id: i for i, t in enumerate(system.suite.tasks())}
    run_dir = unit_dir(out_dir, "runs", unit)
    done = {r.task for r in read_rows(out_dir / "results.jsonl")
            if (r.method, r.suite, r.repeat, r.fingerprint) == (unit.method, unit.label, unit.repeat, unit.fingerprint)}
    rows = []
    model = model_name(system.spec, system.llm)
    for task_id in unit.tasks:
        if task_id in done:
            continue
        result = system.run(task_ids=[task_id], run_dir=str(run_dir / task_id)).results[0]
        row = EvalRow(
            method=unit.method, suite=unit.label, task=task_id, repeat=unit.repeat,
            success=result.success, rollouts=result.rollouts, llm_calls=result.llm_calls,
            cached_calls=result.cached_calls, prompt_tokens=result.usage.prompt_tokens,
            completion_tokens=result.usage.completion_tokens, scripted=result.scripted, model=model,
            time_s=result.time_s, timings=dict(result.timings), reason=result.reason, index=index.get(task_id, 0),
            fingerprint=unit.fingerprint,
            cost_usd=result.cost,
            details=dict(result.details),
        )
        append_row(out_dir / "results.jsonl", row)
        rows.append(attrs.asdict(row))
    return rows


# --------------------------------------------------------------------------- executors


@attrs.frozen
class Progress:
    """Where a sweep stands, for the progress line."""

    done: int
    running: int
    failed: int
    total: int
    elapsed_s: float

    @property
    def eta_s(self) -> float | None:
        if not self.done:
            return None
        return self.elapsed_s / self.done * (self.total - self.done)

    def line(self) -> str:
        eta = "?" if self.eta_s is None else f"{self.eta_s:.0f}s"
        return (f"[{self.done}/{self.total} units] running {self.running}, failed {self.failed}, "
                f"elapsed {self.elapsed_s:.0f}s, left ~{eta}")


@attrs.frozen
class EvalSummary:
    """What a sweep did."""

    out: str
    units: int
    skipped: int
    failed: tuple[str, ...]
    rows: int
    others: int = 0  # results of other setups in the directory, kept beside this sweep's


def _remaining(units: Iterable[EvalUnit], rows: Iterable[EvalRow]) -> list[EvalUnit]:
    done = {r.key() for r in rows}
    return [u for u in units if any((u.method, u.label, t, u.repeat, u.fingerprint) not in done for t in u.tasks)]


def check_results_dir(out: str | os.PathLike, units: Sequence[EvalUnit], described: Mapping[str, Mapping],
                      rows: Sequence[EvalRow], alongside: bool = False) -> int:
    """Refuse a results directory holding other answers for the cells of this sweep.

    A cell (method, suite) already swept under another fingerprint (another model,
    other settings, another suite under the same name) would be mixed with this sweep's
    results; with ``alongside`` the new results are added beside the old and reported
    apart instead. Returns how many results of other fingerprints are kept.
    """
    planned: dict[tuple[str, str], str] = {}
    for u in units:
        other = planned.setdefault((u.method, u.label), u.fingerprint)
        if other != u.fingerprint:
            raise ClimbError(f"two suites of this sweep are both named {u.label!r}, so their results could not be told apart",
                             hint="give one of them another name (the suite's `name` setting, or rename its folder)")
    others = [r for r in rows if (r.method, r.suite) in planned and r.fingerprint != planned[(r.method, r.suite)]]
    if others and not alongside:
        r = others[0]
        now = described[planned[(r.method, r.suite)]]["description"]
        before = fingerprint.read_fingerprints(out).get(r.fingerprint, {}).get("description")
        what = (fingerprint.differences(fingerprint.setup_of(before), fingerprint.setup_of(now)) if before
                else "they carry no record of their setup (written by an older climb-cli)")
        raise ClimbError(
            f"{out} already holds {len(others)} result{'s' if len(others) > 1 else ''} of {r.method} on suite {r.suite!r} "
            f"from another setup ({what}); resuming would mix them with this sweep's",
            hint=f"give another --out, add --alongside to keep both (reports show them apart), "
                 f"or delete {Path(out) / 'results.jsonl'} to start over",
        )
    return sum(1 for r in rows if r.fingerprint not in planned.values())


def run_eval(spec_path: str, *, methods: Sequence[str] | None = None, suites: Sequence[str] | None = None,
             repeats: int = 1, out: str, jobs: int = 1, executor: str = "local", address: str | None = None,
             overrides: Mapping[str, str] | None = None, cache: bool = True,
             progress: Callable[[Progress], None] | None = None, alongside: bool = False,
             ray_runtime_env: str = "auto") -> EvalSummary:
    """Run a sweep and write ``out/results.jsonl``; skip what an earlier run finished
    with the same fingerprint.

    :param methods: evaluation variants (``climb-few-shot``, ...); by default every
        registered method's.
    :param executor: ``"local"`` (a process pool of ``jobs`` workers; 1 runs in this
        process) or ``"ray"`` (``address`` of a cluster, or a local Ray instance).
    :param alongside: when ``out`` holds results of another setup for the same methods
        and suites, add this sweep's beside them instead of refusing.
    :param ray_runtime_env: what the Ray executor ships to the workers
        (:func:`climb_core.evaluation.ray_executor.runtime_env`): ``auto``, ``ship``,
        ``installed`` or a JSON file of a Ray runtime environment.
    """
    from climb_core.loop.methods import get_method, method_variants
    from climb_core.system.spec import load_spec

    spec = load_spec(spec_path, overrides)
    variants = method_variants()
    methods = list(methods) if methods else [name for name, v in variants.items() if v.default]
    if "llm" not in spec.components and any(get_method(variants[m].method).needs_llm for m in methods if m in variants):
        raise SpecError("an evaluation of language-model methods needs an llm in the spec", path="llm", file=spec.file)
    suites = list(suites or [spec.components["suite"].backend])
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    units, described = plan_sweep(spec_path, methods, suites, repeats, overrides)
    existing = read_rows(out_dir / "results.jsonl")
    others = check_results_dir(out_dir, units, described, existing, alongside)
    fingerprint.record_fingerprints(out_dir, described)
    (out_dir / "eval.json").write_text(json.dumps({"spec": os.path.abspath(spec_path), "methods": list(methods),
                                                   "suites": suites, "repeats": repeats, "overrides": dict(overrides or {}),
                                                   "spec_data": spec.raw}, indent=2, default=str))
    todo = _remaining(units, existing)
    cache_dir = str(out_dir / "cache") if cache else None
    spec_abs = os.path.abspath(spec_path)
    started = time.perf_counter()
    failed: list[str] = []
    report = progress or (lambda p: None)

    def tick(done: int, running: int) -> None:
        report(Progress(done, running, len(failed), len(todo), time.perf_counter() - started))

    if executor == "ray":
        from climb_core.evaluation.ray_executor import run_on_ray

        run_on_ray(spec_abs, todo, str(out_dir), overrides, cache_dir, jobs, address, ray_runtime_env, failed, tick)
    elif executor == "local":
        _run_local(spec_abs, todo, str(out_dir), overrides, cache_dir, jobs, failed, tick)
    else:
        raise ClimbError(f"unknown executor {executor!r}; executors are local, ray")
    rows = read_rows(out_dir / "results.jsonl")
    return EvalSummary(str(out_dir), len(units), len(units) - len(todo), tuple(failed), len(rows), others)


def describe_failure(unit: EvalUnit, exc: BaseException) -> str:
    """One line naming a failed unit and why it failed."""
    return f"{unit.method} / {unit.label} / r{unit.repeat} / {','.join(unit.tasks)}: {type(exc).__name__}: {exc}"


def _run_local(spec, todo, out, overrides, cache, jobs, failed, tick) -> None:
    if jobs <= 1:
        for i, unit in enumerate(todo):
            tick(i, 1)
            try:
                run_unit(spec, unit, out, overrides, cache)
            except Exception as exc:  # one broken unit must not stop the sweep
                failed.append(describe_failure(unit, exc))
        tick(len(todo), 0)
        return
    import concurrent.futures
    import multiprocessing

    import climb_core.system.compose  # noqa: F401  import before forking, so workers start warm
    import climb_core.pddl.parsing

    climb_core.pddl.parsing._environment()
    ctx = multiprocessing.get_context("fork")
    with concurrent.futures.ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
        futures = {pool.submit(run_unit, spec, u, out, overrides, cache): u for u in todo}
        done = 0
        tick(0, min(jobs, len(todo)))
        for future in concurrent.futures.as_completed(futures):
            done += 1
            try:
                future.result()
            except Exception as exc:
                failed.append(describe_failure(futures[future], exc))
            tick(done, min(jobs, len(todo) - done))
