"""Observers that report a run: the console reporter and the JSON-lines run log.

Both are ordinary observer plugins (``climb_core.hookimpl`` methods); compose registers
them for the duration of one run.
"""

from __future__ import annotations

import difflib
import enum
import json
import os
import time
from pathlib import Path
from typing import Any, Mapping

import attrs
import click

from climb_core import hookimpl
from climb_core.llm.cost import add, money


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


class JsonLinesAppender:
    """Appends JSON lines to a file so that a crash loses at most the line in flight.

    Each line goes out in one ``write`` on an ``O_APPEND`` descriptor (no buffer to
    lose, and other processes appending to the same file never split it). A process
    killed in the middle of a large write can still leave a torn last line; when a file
    is opened again its torn tail is ended with a newline first, so the next line
    starts on its own and a reader (:func:`read_json_lines`) skips only the torn one.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            if os.fstat(self._fd).st_size:
                with open(self.path, "rb") as fh:
                    fh.seek(-1, os.SEEK_END)
                    if fh.read(1) != b"\n":
                        self._write(b"\n")
        except BaseException:
            os.close(self._fd)
            raise

    def _write(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            view = view[os.write(self._fd, view):]

    def append(self, record: Any) -> None:
        """Append ``record`` as one JSON line."""
        self._write((json.dumps(record) + "\n").encode("utf-8"))

    def close(self) -> None:
        """Close the file (twice is harmless)."""
        fd, self._fd = self._fd, -1
        if fd >= 0:
            os.close(fd)


def read_json_lines(path: str | Path) -> list[Any]:
    """The records of a JSON-lines file; a line that does not parse (the torn line of a
    killed writer) is skipped, and a missing file has none."""
    try:
        raw = Path(path).read_bytes()
    except FileNotFoundError:
        return []
    records = []
    for line in raw.split(b"\n"):
        if not line.strip():
            continue
        try:
            records.append(json.loads(line))
        except ValueError:  # (UnicodeDecodeError is one too)
            continue
    return records


class RunLog:
    """Writes every event of a run as one JSON line to ``run.jsonl``.

    Each line is written as it happens (:class:`JsonLinesAppender`), so a run that is
    killed keeps its log up to the moment it died.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._out = JsonLinesAppender(self.path)
        self._t0 = time.time()

    def write(self, event: str, **fields: Any) -> None:
        """Append one event."""
        record = {"event": event, "time": round(time.time(), 3), **{k: to_jsonable(v) for k, v in fields.items()}}
        self._out.append(record)

    def close(self) -> None:
        """Close the file."""
        self._out.close()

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
        spend = run_spending(results)
        self.write("run_finished", solved=spend.solved, tasks=len(results), tokens=spend.tokens, cost_usd=spend.cost,
                   model_s=round(spend.model_s, 3))


@attrs.frozen
class Spending:
    """What a run's model calls took: tokens, cost (USD, ``None``: unknown) and model
    seconds, in all and per solved task."""

    tokens: int
    prompt_tokens: int
    cost: float | None
    model_s: float
    solved: int
    scripted: bool
    cached_tokens: int = 0

    def line(self) -> str:
        """``12,345 tokens (11,000 in), cost 0.0123 USD, model 4.2 s``."""
        cost = "cost 0 (scripted replies)" if self.scripted and not self.cost else f"cost {money(self.cost)}"
        cached = f", {self.cached_tokens:,} of them from the prompt cache" if self.cached_tokens else ""
        return f"{self.tokens:,} tokens ({self.prompt_tokens:,} in{cached}), {cost}, model {self.model_s:.1f} s"

    def per_solved(self) -> str:
        """The same per solved task."""
        n = max(self.solved, 1)
        cost = "0 (scripted replies)" if self.scripted and not self.cost else (
            "unknown" if self.cost is None else f"{self.cost / n:.4f} USD")
        return f"{self.tokens / n:,.0f} tokens, cost {cost}, model {self.model_s / n:.1f} s"


def run_spending(results) -> Spending:
    """The :class:`Spending` of a run's task results."""
    cost: float | None = 0.0
    for r in results:
        cost = add(cost, getattr(r, "cost", 0.0))
    return Spending(sum(r.usage.total_tokens for r in results), sum(r.usage.prompt_tokens for r in results), cost,
                    sum(r.timings.get("llm", 0.0) for r in results), sum(r.success for r in results),
                    any(r.scripted for r in results), sum(r.usage.cached_prompt_tokens for r in results))


def domain_changes(old: str, new: str) -> list[str]:
    """The lines a domain gained (``+``) and lost (``-``), without context."""
    return [
        line.rstrip()
        for line in difflib.unified_diff(old.splitlines(), new.splitlines(), lineterm="", n=0)
        if line[:1] in "+-" and not line.startswith(("+++", "---"))
    ]


class ConsoleReporter:
    """Prints a run's progress for a person.

    By default: each task's start and end, every model call (saying when the reply was
    scripted), every plan, failed action, discrepancy and model change. ``verbose``
    adds every executed action and the whole task text.
    """

    def __init__(self, verbose: bool = False, echo=click.echo) -> None:
        self.verbose = verbose
        self.echo = echo
        self._index = 0
        self._total = 0
        self._start = 0.0
        self._scripted = 0
        self._calls = 0
        self._domain = ""
        self._max_cost = None
        self._predicates: set[str] = set()

    def _say(self, text: str, **style: Any) -> None:
        self.echo(click.style(text, **style) if style else text)

    @hookimpl
    def run_started(self, run, spec):
        self._total, self._start = run.task_count, time.perf_counter()
        self._max_cost = ((spec or {}).get("climb") or {}).get("max_cost") if isinstance(spec, Mapping) else None
        self._say(f"run {run.name} ({run.method}, {run.task_count} task{'s' if run.task_count != 1 else ''}) -> {run.run_dir}", bold=True)

    @hookimpl
    def task_started(self, run, task, index):
        self._index = index
        if run.method != "known-domain" or self.verbose:
            text = task.text if self.verbose or len(task.text) <= 160 else task.text[:157] + "..."
            self._say(f"[{index + 1}/{self._total}] {task.id}: {text}")

    @hookimpl
    def llm_called(self, run, task, request, response):
        self._calls += 1
        self._scripted += bool(response.scripted)
        label = "scripted reply (a fixture, not a model)" if response.scripted else f"{response.model}, {response.usage.total_tokens} tokens"
        self._say(f"    llm   {request.module or 'call'}: {label}", fg="cyan")

    @hookimpl
    def plan_found(self, run, task, rollout, result, validation):
        if run.method == "known-domain" and not self.verbose and result.solved:
            return
        if result.solved:
            verdict = "" if validation is None else (" (valid in the model)" if validation.valid else f" (invalid: {validation.reason})")
            n = len(result.plan)
            self._say(f"    plan  rollout {rollout}: {n} action{'s' if n != 1 else ''} by {result.planner} in {result.time_s:.2f}s{verdict}")
        else:
            self._say(f"    plan  rollout {rollout}: {result.status.value} - {result.message}", fg="yellow")

    @hookimpl
    def action_executed(self, run, task, step, action, outcome):
        if not outcome.ok:
            self._say(f"      {step + 1:>3}. {action}  FAILED: {outcome.message}", fg="red")
        elif self.verbose:
            self._say(f"      {step + 1:>3}. {action}  ok")

    @hookimpl
    def discrepancy_found(self, run, task, rollout, discrepancy):
        self._say(f"    discrepancy at plan step {discrepancy.step + 1} {discrepancy.action}: {discrepancy.message}", fg="magenta")

    @hookimpl
    def model_updated(self, run, task, domain, predicates, reason):
        self._say(f"    model {reason} ({len(predicates or ())} predicates)", fg="blue")
        repaired = reason.startswith("repaired")  # after a discrepancy, or after a contradicted trace
        if repaired:
            # What the loop invented: the predicates the repair added to the model.
            for p in predicates or ():
                if getattr(p, "name", None) and p.name not in self._predicates:
                    self._say(f"          new predicate {p.signature()}: {p.description or '(no description)'}", fg="green")
        if repaired and self._domain:
            for line in domain_changes(self._domain, domain)[:12]:
                self._say(f"          {line}", fg="green" if line.startswith("+") else "red")
        self._domain = domain
        self._predicates = {p.name for p in predicates or () if getattr(p, "name", None)}

    @hookimpl
    def task_finished(self, run, task, result):
        mark = click.style("solved", fg="green") if result.success else click.style("failed", fg="red")
        extra = (f", {result.llm_calls} model call{'s' if result.llm_calls != 1 else ''}, {result.usage.total_tokens:,} tokens"
                 if result.llm_calls else "")
        why = "" if result.success else f" - {result.reason}"
        n = len(result.steps)
        self.echo(f"[{self._index + 1}/{self._total}] {task.id}: {mark} ({n} action{'s' if n != 1 else ''}, "
                  f"{result.rollouts} rollout{'s' if result.rollouts != 1 else ''}{extra}, {result.time_s:.2f}s){why}")

    @hookimpl
    def run_finished(self, run, results):
        solved = sum(r.success for r in results)
        elapsed = time.perf_counter() - self._start
        spend = run_spending(results)
        # A run without model calls (known-domain) has nothing to add up.
        spent = f", {spend.line()}" if any(r.llm_calls for r in results) else ""
        self._say(f"{solved}/{len(results)} tasks solved in {elapsed:.1f}s{spent}; log and results in {run.run_dir}", bold=True)
        if solved and spend.tokens:
            self._say(f"per solved task: {spend.per_solved()}")
        if len(results) < self._total and self._max_cost is not None:
            self._say(f"stopped: {len(results)} of {self._total} tasks ran; the model calls cost {money(spend.cost)}, and "
                      f"climb.max_cost is {self._max_cost} USD; the other tasks were not started", fg="yellow")
        if self._scripted:
            self._say(f"note: {self._scripted} of {self._calls} model replies were scripted fixtures written by hand, "
                      "not a language model's output", fg="yellow")


class TranscriptWriter:
    """Writes ``transcript.md``: the run as a person reads it, every prompt and reply,
    plan, failure and model change in order. Scripted replies are labelled so."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._fh = open(self.path, "w", encoding="utf-8")
        self._domain = ""

    def _w(self, text: str = "") -> None:
        self._fh.write(text + "\n")
        self._fh.flush()

    def close(self) -> None:
        """Close the file."""
        self._fh.close()

    @hookimpl
    def run_started(self, run, spec):
        self._w(f"# Run {run.name}\n\nMethod `{run.method}`, {run.task_count} task(s). Directory `{run.run_dir}`.\n")

    @hookimpl
    def task_started(self, run, task, index):
        self._w(f"## Task {task.id}\n\n> {task.text}\n")

    @hookimpl
    def llm_called(self, run, task, request, response):
        who = "**scripted reply** (a fixture written by hand, not a language model)" if response.scripted else \
            f"reply from `{response.model}` ({response.usage.total_tokens} tokens)"
        prompt = request.messages[-1].content if request.messages else ""
        self._w(f"### Model call: `{request.module}`: {who}\n")
        self._w(f"<details><summary>prompt ({len(request.messages)} message(s))</summary>\n\n````\n{prompt}\n````\n</details>\n")
        self._w(f"````\n{response.text}\n````\n")

    @hookimpl
    def plan_found(self, run, task, rollout, result, validation):
        if result.solved:
            self._w(f"### Rollout {rollout}: plan of {len(result.plan)} actions ({result.planner}, {result.time_s:.2f} s)\n")
            self._w("```\n" + "\n".join(f"{i + 1}. {a}" for i, a in enumerate(result.plan.actions)) + "\n```\n")
        else:
            self._w(f"### Rollout {rollout}: no plan ({result.status.value}): {result.message}\n")

    @hookimpl
    def action_executed(self, run, task, step, action, outcome):
        self._w(f"- step {step + 1} `{action}`: {'ok' if outcome.ok else 'FAILED: ' + outcome.message}")

    @hookimpl
    def discrepancy_found(self, run, task, rollout, discrepancy):
        self._w(f"\n**Discrepancy** at step {discrepancy.step + 1} `{discrepancy.action}`: {discrepancy.message}\n")

    @hookimpl
    def model_updated(self, run, task, domain, predicates, reason):
        self._w(f"\n**World model {reason}** ({len(predicates or ())} predicates).")
        if self._domain and domain != self._domain:
            self._w("\n```diff\n" + "\n".join(domain_changes(self._domain, domain)) + "\n```")
        self._domain = domain
        self._w()

    @hookimpl
    def task_finished(self, run, task, result):
        self._w(f"\n**Task {task.id} {'solved' if result.success else 'failed'}** after {result.rollouts} rollout(s), "
                f"{result.llm_calls} model call(s): {result.reason}\n")
