"""``climb-cli model show|diff|export|check``: let a person read what CLIMB learned.

Errors are raised as :class:`~climb_core.errors.ClimbError` with a hint; the ``climb-cli``
group prints them (message, hint, exit code 2).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import click

from climb_core.errors import ClimbError
from climb_core.store.model_store import ModelStore, model_to_json

__all__ = ["model"]


def _store(path: str) -> ModelStore:
    store = ModelStore(path)
    if not store.exists():
        # Say so here rather than on the first read, so every command words it the same.
        raise store._empty_error()
    return store


@click.group()
def model() -> None:
    """Read a world-model store: its domain, predicates and version history."""


@model.command("show")
@click.argument("path", type=click.Path())
@click.option("--version", "version", type=int, default=None, metavar="N", help="Show version N instead of the current one.")
def show(path: str, version: int | None) -> None:
    """Print the domain, the predicates with their grounding code, and the version history."""
    store = _store(path)
    wm = store.load(version)
    current = store.current_version()
    history = store.versions()
    info = next((v for v in history if v.version == wm.version), None)
    tag = "current" if wm.version == current else f"current is {current}"
    head = f"world model {path} — version {wm.version} ({tag})"
    if wm.task:
        head += f", from task {wm.task}"
    click.secho(head, bold=True)
    if info and info.note:
        click.echo(f"note: {info.note}")

    click.secho("\n== domain.pddl ==", bold=True)
    click.echo(wm.domain.rstrip("\n"))

    click.secho(f"\n== predicates ({len(wm.predicates)}) ==", bold=True)
    if not wm.predicates:
        click.echo("(none)")
    for p in wm.predicates:
        click.secho(p.signature(), bold=True)
        if p.parameters:
            click.echo("  parameters:  " + ", ".join(f"{q.name}: {q.type}" for q in p.parameters))
        else:
            click.echo("  parameters:  (none)")
        click.echo(f"  description: {p.description or '(none)'}")
        if p.grounding:
            wrong = wm.mispredicted.get(p.name, 0)
            click.echo(f"  grounding:   confirmed {wm.confirmations.get(p.name, 0)} times in execution"
                       + (f"; the domain mispredicted it in {wrong} task{'s' if wrong != 1 else ''}" if wrong else ""))
            for line in p.grounding.rstrip("\n").splitlines():
                click.echo(f"    {line}")
        else:
            click.echo("  grounding:   (none)")

    click.secho(f"\n== history ({len(history)} version{'s' if len(history) != 1 else ''}) ==", bold=True)
    for v in history:
        mark = "*" if v.version == current else " "
        note = f"  — {v.note}" if v.note else ""
        click.echo(f"{mark} {v.version:>4}  {v.created}  task {v.task or '(none)'}{note}")


def _previous(store: ModelStore, version: int) -> int:
    """The version ``version`` was made from: its recorded parent, else the one before it."""
    history = store.versions()
    info = next((v for v in history if v.version == version), None)
    numbers = [v.version for v in history]
    if info is not None and info.parent in numbers:
        return info.parent  # type: ignore[return-value]
    earlier = [n for n in numbers if n < version]
    if not earlier:
        raise ClimbError(f"version {version} of {store.path} is the first; there is nothing before it to compare with",
                         hint="give two versions: climb-cli model diff PATH A B")
    return earlier[-1]


@model.command("diff")
@click.argument("path", type=click.Path())
@click.argument("a", type=int, required=False)
@click.argument("b", type=int, required=False)
def diff(path: str, a: int | None, b: int | None) -> None:
    """Show what changed from version A to version B (by default: the previous version to
    the current one; with only A: A to the current one)."""
    store = _store(path)
    if b is None:
        b = store.current_version()
        assert b is not None  # the store is not empty
    if a is None:
        a = _previous(store, b)
    click.echo(store.diff(a, b), nl=False)


@model.command("export")
@click.argument("path", type=click.Path())
@click.option("--out", "out", required=True, metavar="FILE", help="The file to write ('-' for standard output).")
@click.option("--version", "version", type=int, default=None, metavar="N", help="Export version N instead of the current one.")
@click.option("--format", "fmt", type=click.Choice(["json", "pddl"]), default=None,
              help="json: the whole model in one file; pddl: the domain file. Default: from FILE's extension, else json.")
def export(path: str, out: str, version: int | None, fmt: str | None) -> None:
    """Write one version of the model to a file: as JSON (domain, predicates, version,
    task) or as the domain PDDL."""
    store = _store(path)
    wm = store.load(version)
    if fmt is None:
        fmt = "pddl" if out.lower().endswith(".pddl") else "json"
    if fmt == "json":
        info = next((v for v in store.versions() if v.version == wm.version), None)
        data = model_to_json(wm)
        if info is not None:
            data.update(created=info.created, note=info.note, parent=info.parent)
        text = json.dumps(data, indent=2) + "\n"
    else:
        text = wm.domain if wm.domain.endswith("\n") else wm.domain + "\n"
    if out == "-":
        click.echo(text, nl=False)
        return
    target = Path(out)
    if not target.parent.is_dir():
        raise ClimbError(f"cannot write {out!r}: the folder {str(target.parent)!r} does not exist",
                         hint="create the folder first or give another --out")
    if target.is_dir():
        raise ClimbError(f"cannot write {out!r}: it is a directory", hint="give a file name, e.g. --out model.json")
    try:
        target.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise ClimbError(f"cannot write {out!r}: {exc.strerror or exc}", hint="check the path is writable") from None
    click.echo(f"wrote version {wm.version} of {path} as {fmt} to {os.fspath(target)}", err=True)


@model.command("check")
@click.argument("path", type=click.Path())
@click.option("--version", "version", type=int, default=None, metavar="N", help="Check version N instead of the current one.")
def check(path: str, version: int | None) -> None:
    """Replay every kept task trace in the model: each executed action must be applicable,
    the predicted atoms must be what the world showed, and each goal must hold. Exits 1
    when the model contradicts a trace."""
    from climb_core.store.traces import check_trace

    store = _store(path)
    wm = store.load(version)
    traces = store.traces()
    if not traces:
        click.echo(f"{path} keeps no task traces: nothing to check version {wm.version} against")
        return
    sandbox = None
    try:
        if any(any(t.states) for t in traces):
            from climb_core.sandbox import GroundingSandbox

            sandbox = GroundingSandbox()
        verdicts = [check_trace(wm, t, sandbox) for t in traces]
    finally:
        if sandbox is not None:
            sandbox.close()
    for v in verdicts:
        click.secho(("ok      " if v.ok else "BROKEN  ") + str(v), fg=None if v.ok else "red")
    broken = sum(not v.ok for v in verdicts)
    click.echo(f"version {wm.version}: {len(verdicts) - broken} of {len(verdicts)} traces explained")
    if broken:
        raise SystemExit(1)

