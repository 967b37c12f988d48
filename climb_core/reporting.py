"""Observers that report a run: the console reporter and the JSON-lines run log.

Both are ordinary observer plugins (``climb_core.hookimpl`` methods); compose registers
them for the duration of one run.
"""

from __future__ import annotations

import enum
import json
import time
from pathlib import Path
from typing import Any, Mapping

import attrs
import click

from climb_core import hookimpl


def to_jsonable(value: Any) -> Any:
    """Plain JSON data of an attrs value, enum, set or mapping (recursively)."""
    if attrs.has(type(value)):
        return {f.name: to_jsonable(getattr(value, f.name)) for f in attrs.fields(type(value)) if not f.name.startswith("_")
                and f.name != "pixels"}
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, Mapping):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (frozenset, set)):
        return sorted(to_jsonable(v) for v in value)
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, (str, int, float, bool)) or value is None:
        return value
    if hasattr(value, "tolist"):  # numpy arrays and scalars
        return value.tolist()
    return str(value)


class RunLog:
    """Writes every event of a run as one JSON line to ``run.jsonl``.

    Each line is flushed as it is written, so a run that is killed keeps its log up to
    the moment it died.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._fh = open(self.path, "a", encoding="utf-8")
        self._t0 = time.time()

    def write(self, event: str, **fields: Any) -> None:
        """Append one event."""
        record = {"event": event, "time": round(time.time(), 3), **{k: to_jsonable(v) for k, v in fields.items()}}
        self._fh.write(json.dumps(record) + "\n")
        self._fh.flush()

    def close(self) -> None:
        """Close the file."""
        self._fh.close()

    @hookimpl
    def run_started(self, run, spec):
        self.write("run_started", run=run, spec=spec)

    @hookimpl
    def task_started(self, run, task, index):
        self.write("task_started", task=task.id, index=index, text=task.text)

    @hookimpl
    def llm_called(self, run, task, request, response):
        self.write("llm_called", task=task.id, module=request.module, request=request, response=response)

    @hookimpl
    def plan_found(self, run, task, rollout, result, validation):
        self.write("plan_found", task=task.id, rollout=rollout, result=result, validation=validation)

    @hookimpl
    def action_executed(self, run, task, step, action, outcome):
        self.write("action_executed", task=task.id, step=step, action=str(action), outcome=outcome)

    @hookimpl
    def discrepancy_found(self, run, task, rollout, discrepancy):
        self.write("discrepancy_found", task=task.id, rollout=rollout, discrepancy=discrepancy)

    @hookimpl
    def model_updated(self, run, task, domain, predicates, reason):
        self.write("model_updated", task=task.id, reason=reason, domain=domain, predicates=predicates)

    @hookimpl
    def task_finished(self, run, task, result):
        self.write("task_finished", task=task.id, result=result)

    @hookimpl
    def run_finished(self, run, results):
        solved = sum(r.success for r in results)
        self.write("run_finished", solved=solved, tasks=len(results))


class ConsoleReporter:
    """Prints a run's progress for a person: one line per task, and with ``verbose``
    every plan, action, discrepancy and model change."""

    def __init__(self, verbose: bool = False, echo=click.echo) -> None:
        self.verbose = verbose
        self.echo = echo
        self._index = 0
        self._total = 0
        self._start = 0.0

    def _say(self, text: str, **style: Any) -> None:
        self.echo(click.style(text, **style) if style else text)

    @hookimpl
    def run_started(self, run, spec):
        self._total, self._start = run.task_count, time.perf_counter()
        self._say(f"run {run.name} ({run.method}, {run.task_count} task{'s' if run.task_count != 1 else ''}) -> {run.run_dir}", bold=True)

    @hookimpl
    def task_started(self, run, task, index):
        self._index = index
        if self.verbose:
            self._say(f"[{index + 1}/{self._total}] {task.id}: {task.text[:160]}{'...' if len(task.text) > 160 else ''}")

    @hookimpl
    def llm_called(self, run, task, request, response):
        if self.verbose:
            label = "scripted reply" if response.scripted else f"model {response.model}"
            self._say(f"    llm  {request.module or 'call'}: {label}, {response.usage.total_tokens} tokens", fg="cyan")

    @hookimpl
    def plan_found(self, run, task, rollout, result, validation):
        if not self.verbose:
            return
        if result.solved:
            verdict = "" if validation is None else (" (valid)" if validation.valid else f" (invalid: {validation.reason})")
            self._say(f"    plan rollout {rollout}: {len(result.plan)} actions by {result.planner} in {result.time_s:.2f}s{verdict}")
        else:
            self._say(f"    plan rollout {rollout}: {result.status.value} - {result.message}", fg="yellow")

    @hookimpl
    def action_executed(self, run, task, step, action, outcome):
        if self.verbose:
            mark = "ok" if outcome.ok else f"FAILED: {outcome.message}"
            self._say(f"      {step + 1:>3}. {action}  {mark}", fg=None if outcome.ok else "red")

    @hookimpl
    def discrepancy_found(self, run, task, rollout, discrepancy):
        if self.verbose:
            self._say(f"    discrepancy after step {discrepancy.step + 1} {discrepancy.action}: {discrepancy.message}", fg="magenta")

    @hookimpl
    def model_updated(self, run, task, domain, predicates, reason):
        if self.verbose:
            self._say(f"    world model {reason} ({len(predicates or ())} predicates)", fg="blue")

    @hookimpl
    def task_finished(self, run, task, result):
        mark = click.style("solved", fg="green") if result.success else click.style("failed", fg="red")
        extra = f", {result.llm_calls} model calls" if result.llm_calls else ""
        why = "" if result.success else f" - {result.reason}"
        self.echo(f"[{self._index + 1}/{self._total}] {task.id}: {mark} ({len(result.steps)} actions, "
                  f"{result.rollouts} rollout{'s' if result.rollouts != 1 else ''}{extra}, {result.time_s:.2f}s){why}")

    @hookimpl
    def run_finished(self, run, results):
        solved = sum(r.success for r in results)
        elapsed = time.perf_counter() - self._start
        self._say(f"{solved}/{len(results)} tasks solved in {elapsed:.1f}s; log and results in {run.run_dir}", bold=True)
