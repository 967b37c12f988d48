"""``climb-cli``: compose and run specs, list plugins, read world models.

Errors CLIMB raises on purpose (``ClimbError``) are printed as a message and a hint,
with exit code 2; anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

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

    host = get_host()
    infos = host.plugins()
    if as_json:
        click.echo(json.dumps([i.to_json() for i in infos], indent=2))
        return
    for info in infos:
        head = f"{info.distribution} {info.version}".strip()
        click.secho(f"{head}  ({info.name})", bold=True)
        for kind, name in info.components:
            click.echo(f"    {kind.replace('_', ' '):<14} {name}{_eval_variants(host, kind, name)}")
        for error in info.errors:
            click.secho(f"    error: {error}", fg="red")


@plugins.command("check")
@click.argument("name")
@click.option("--suite", default=None, help="A task suite to run the plugin's worlds on (default: the plugin's own suites).")
@click.option("--skills", default=None, help="A skill library to act with in its worlds (default: each suite's own).")
@click.option("--tasks", default=1, show_default=True, type=click.IntRange(min=0),
              help="Tasks of each suite whose ground-truth plan is stepped in each world.")
def plugins_check(name: str, suite: str | None, skills: str | None, tasks: int) -> None:
    """Run the conformance kit (climb_core.testing) on what plugin NAME registers.

    Exit code 1 when a check fails, 0 otherwise (skipped checks say why).
    """
    from climb_core.testing import check_plugin

    results = check_plugin(name, suite=suite, skills=skills, tasks=tasks)
    colours = {"ok": "green", "fail": "red", "skip": "yellow"}
    for result in results:
        click.secho(result.line(), fg=colours.get(result.status))
    counts = {status: sum(r.status == status for r in results) for status in ("ok", "fail", "skip")}
    click.echo(f"{counts['ok']} passed, {counts['fail']} failed, {counts['skip']} skipped")
    if not results:
        click.echo(f"plugin {name!r} registers no component the kit checks")
    if counts["fail"]:
        sys.exit(1)


def _eval_variants(host, kind: str, name: str) -> str:
    """``  (eval: climb-zero-shot, ...)`` for a method with evaluation variants, else ``''``."""
    if kind != "method":
        return ""
    try:
        variants = [v.name for v in host.get("method", name).factory().variants]
    except Exception:  # a broken method is reported when it is used, not while listing
        return ""
    return f"  (eval: {', '.join(variants)})" if variants else ""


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
@click.option("-v", "--verbose", is_flag=True, help="Also print every executed action and the whole task text.")
@click.option("-q", "--quiet", is_flag=True, help="Print only the summary.")
def compose(spec: str, tasks: tuple[str, ...], sets: tuple[str, ...], run_dir: str | None, verbose: bool, quiet: bool) -> None:
    """Build the system SPEC describes and run it on the spec's tasks."""
    from climb_core.system.observers import ConsoleReporter
    from climb_core.system.compose import compose as build

    system = build(spec, overrides=_parse_sets(sets))
    reporter = None if quiet else ConsoleReporter(verbose=verbose)
    try:
        result = system.run(task_ids=list(tasks) or None, run_dir=run_dir, reporter=reporter)
    finally:
        system.close()
    if quiet:
        click.echo(f"{result.solved}/{len(result.results)} tasks solved; run in {result.run.run_dir}")
        if result.stopped:
            click.echo(result.stopped)
    store = system.spec.climb.store
    if system.spec.method == "climb" and store and system.spec.climb.continual:
        where = store.replace("{run_dir}", result.run.run_dir)
        if os.path.isdir(where):
            click.echo(f"world model: {where}  (read it with: climb-cli model show {where})")
    if result.solved < len(result.results) or result.stopped:
        sys.exit(1)


# --------------------------------------------------------------------------- eval, report, cache


def _split(values: tuple[str, ...]) -> list[str]:
    return [v.strip() for item in values for v in item.split(",") if v.strip()]


@cli.command("eval")
@click.argument("spec", type=click.Path(dir_okay=False))
@click.option("--methods", "methods", multiple=True, metavar="M[,M...]",
              help="Evaluation variants of the installed methods: llm-plan, climb-zero-shot, climb-few-shot, "
                   "climb-continual, grounding, and any a plugin adds (default: all but those run only when named, "
                   "such as grounding).")
@click.option("--suites", "suites", multiple=True, metavar="S[,S...]",
              help="Installed task suites or folders of domain.pddl/pNN.pddl (default: the spec's suite).")
@click.option("--repeats", default=1, show_default=True, type=click.IntRange(min=1), help="Runs of each task.")
@click.option("--out", "out", required=True, type=click.Path(file_okay=False), help="Results directory (resumed if it exists).")
@click.option("--jobs", default=1, show_default=True, type=click.IntRange(min=1), help="Worker processes.")
@click.option("--executor", type=click.Choice(["local", "ray"]), default="local", show_default=True)
@click.option("--address", default=None,
              help="Ray cluster address (with --executor ray): ray://HOST:10001 (Ray Client) or HOST:6379; "
                   "default: a local Ray instance.")
@click.option("--ray-runtime-env", "ray_runtime_env", default="auto", show_default=True, metavar="auto|ship|installed|FILE.json",
              help="What the Ray workers get: ship (the core, the spec's plugins, their dependencies and the spec's "
                   "files), installed (only the spec's files: the cluster has the project installed), a runtime "
                   "environment in a JSON file, or auto (ship to a cluster at --address, installed for a local instance).")
@click.option("--alongside", is_flag=True,
              help="OUT holds results of another setup (model, settings, suite) for these methods and suites: "
                   "add this sweep's beside them, reported apart, instead of refusing.")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE", help="Override a spec setting.")
@click.option("--no-cache", is_flag=True, help="Do not answer repeated model requests from OUT/cache.")
def eval_command(spec, methods, suites, repeats, out, jobs, executor, address, ray_runtime_env, alongside, sets, no_cache):
    """Run a sweep of methods x suites x tasks x repeats; results in OUT/results.jsonl.

    A rerun into the same OUT resumes: it skips every result of the same setup (each
    result carries a fingerprint of the spec, the method and the model) and refuses
    results of another setup unless --alongside is given."""
    from climb_core.evaluation.sweep import run_eval

    def progress(p):
        click.echo(p.line(), err=True)

    summary = run_eval(spec, methods=_split(methods) or None, suites=_split(suites) or None,
                       repeats=repeats, out=out, jobs=jobs, executor=executor, address=address,
                       overrides=_parse_sets(sets), cache=not no_cache, progress=progress, alongside=alongside,
                       ray_runtime_env=ray_runtime_env)
    click.echo(f"{summary.units} units ({summary.skipped} already done), {summary.rows} results in {summary.out}/results.jsonl")
    if summary.others:
        click.echo(f"{summary.others} of them from sweeps of other setups or suites, reported apart")
    for failure in summary.failed:
        click.secho(f"unit failed: {failure}", fg="red", err=True)
    click.echo(f"report: climb-cli report {summary.out}")
    if summary.failed:
        sys.exit(1)


@cli.command("report")
@click.argument("directory", type=click.Path(file_okay=False, exists=True))
@click.option("--no-cost", is_flag=True, help="Do not price tokens with litellm's price table.")
def report_command(directory, no_cost):
    """Write report.md, table.csv and PNG plots for an evaluation directory."""
    from climb_core.evaluation.report import write_report

    paths = write_report(directory, with_cost=not no_cost)
    for name, path in paths.items():
        click.echo(f"{name:<20} {path}")
    click.echo((Path(paths["report"]).read_text().split("## Cost per cell")[0]).strip())


@cli.group("cache")
def cache_group():
    """The disk cache of model exchanges an evaluation keeps."""


@cache_group.command("export")
@click.argument("directory", type=click.Path(file_okay=False, exists=True))
@click.option("--out", "out", required=True, type=click.Path(dir_okay=False), help="The cassette to write (JSON lines).")
def cache_export(directory, out):
    """Write every cached exchange as a replay cassette (llm: {backend: replay, cassette: OUT})."""
    from climb_core.llm.cache import export_cassette

    click.echo(f"{export_cassette(directory, out)} exchanges written to {out}")


from climb_core.cli.scaffold import plugin  # noqa: E402
cli.add_command(plugin)
from climb_core.cli.model_commands import model  # noqa: E402  (defined beside the store it reads)

cli.add_command(model)


@cli.command("doctor")
@click.option("--json", "as_json", is_flag=True, help="Print the facts as JSON.")
def doctor(as_json: bool) -> None:
    """Report what isolation this machine gives the grounding sandbox (and what is missing)."""
    from climb_core.sandbox import jail

    if as_json:
        iso = jail.probe()
        click.echo(json.dumps({"jail": iso.jail, "reason": iso.reason, "bwrap": iso.bwrap, "seccomp": iso.seccomp,
                               "details": list(iso.details), "modes": list(jail.MODES)}, indent=2))
        return
    lines = jail.report()
    available = jail.probe().jail
    click.secho(lines[0], fg="green" if available else "red", bold=True)
    for line in lines[1:]:
        click.echo(line)
    if not available:
        sys.exit(1)  # scripts can test for the jail


def _show_warning(message, category, filename, lineno, file=None, line=None):
    # A plugin that failed to load is news for the person at the terminal, not a
    # Python warning with a source line.
    from climb_core.plugins import PluginLoadWarning
    from climb_core.sandbox.values import SandboxWarning

    if issubclass(category, (PluginLoadWarning, SandboxWarning)):
        click.secho(f"warning: {message}", fg="yellow", err=True)
    else:
        _default_showwarning(message, category, filename, lineno, file, line)


def main() -> None:
    """Entry point of the ``climb-cli`` console script."""
    import warnings

    from climb_core.plugins import get_host

    global _default_showwarning
    _default_showwarning = warnings.showwarning
    warnings.showwarning = _show_warning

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
