"""``climb-cli``: compose and run specs, list plugins, read world models.

Errors CLIMB raises on purpose (``ClimbError``) are printed as a message and a hint,
with exit code 2; anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import json
import os
import sys

import click

from climb_core.errors import ClimbError


class _Group(click.Group):
    """A group that prints CLIMB's errors for people instead of tracebacks."""

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except ClimbError as exc:
            click.secho(f"error: {exc.message}", fg="red", err=True)
            if exc.hint:
                click.echo(f"  hint: {exc.hint}", err=True)
            ctx.exit(2)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="climb-core", prog_name="climb-cli")
def cli() -> None:
    """CLIMB: a language model builds a PDDL world model, plans, executes, repairs the
    model from what went wrong, and keeps what it learned for the next task."""


# --------------------------------------------------------------------------- plugins


@cli.group()
def plugins() -> None:
    """Installed plugins and the components they register."""


@plugins.command("list")
@click.option("--json", "as_json", is_flag=True, help="Print JSON: distribution, version, hooks, components, errors.")
def plugins_list(as_json: bool) -> None:
    """List every plugin, what it registers, and plugins that failed to load."""
    from climb_core.plugins import get_host

    infos = get_host().plugins()
    if as_json:
        click.echo(json.dumps([i.to_json() for i in infos], indent=2))
        return
    for info in infos:
        head = f"{info.distribution} {info.version}".strip()
        click.secho(f"{head}  ({info.name})", bold=True)
        for kind, name in info.components:
            click.echo(f"    {kind.replace('_', ' '):<14} {name}")
        for error in info.errors:
            click.secho(f"    error: {error}", fg="red")


# --------------------------------------------------------------------------- compose


def _parse_sets(values: tuple[str, ...]) -> dict[str, str]:
    out = {}
    for item in values:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise click.BadParameter(f"{item!r}: expected KEY=VALUE, e.g. planner.backend=pyperplan", param_hint="--set")
        out[key.strip()] = value
    return out


@cli.command()
@click.argument("spec", type=click.Path(dir_okay=False))
@click.option("--task", "tasks", multiple=True, help="Run only this task id (repeatable).")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE", help="Override a spec setting, e.g. planner.backend=pyperplan.")
@click.option("--run-dir", type=click.Path(file_okay=False), help="Write the run here instead of runs/<timestamp>-<name>.")
@click.option("-v", "--verbose", is_flag=True, help="Print every plan, action, model call and discrepancy.")
@click.option("-q", "--quiet", is_flag=True, help="Print only the summary.")
def compose(spec: str, tasks: tuple[str, ...], sets: tuple[str, ...], run_dir: str | None, verbose: bool, quiet: bool) -> None:
    """Build the system SPEC describes and run it on the spec's tasks."""
    from climb_core.reporting import ConsoleReporter
    from climb_core.system import compose as build

    system = build(spec, overrides=_parse_sets(sets))
    reporter = None if quiet else ConsoleReporter(verbose=verbose)
    try:
        result = system.run(task_ids=list(tasks) or None, run_dir=run_dir, reporter=reporter)
    finally:
        system.close()
    if quiet:
        click.echo(f"{result.solved}/{len(result.results)} tasks solved; run in {result.run.run_dir}")
    store = system.spec.climb.store
    if system.spec.method == "climb" and store and system.spec.climb.continual:
        where = store.replace("{run_dir}", result.run.run_dir)
        if os.path.isdir(where):
            click.echo(f"world model: {where}  (read it with: climb-cli model show {where})")
    if result.solved < len(result.results):
        sys.exit(1)


from climb_core.model_cli import model  # noqa: E402  (defined beside the store it reads)

cli.add_command(model)


def main() -> None:
    """Entry point of the ``climb-cli`` console script."""
    from climb_core.plugins import get_host

    try:
        host = get_host()
        host.hook.register_commands(cli=cli)
    except ClimbError as exc:  # strict plugin loading, or a broken plugin in strict mode
        click.secho(f"error: {exc.message}", fg="red", err=True)
        if exc.hint:
            click.echo(f"  hint: {exc.hint}", err=True)
        sys.exit(2)
    cli(prog_name="climb-cli")


if __name__ == "__main__":  # pragma: no cover
    main()
