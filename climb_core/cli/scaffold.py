"""``climb-cli plugin new``: start a plugin distribution from a template.

The templates are package data under ``climb_core/cli/templates/plugin/<kind>/``. Every
file there ends in ``.tmpl``; its path and text use the placeholders below, replaced
when a plugin is made (plain text replacement: the templates are Python, TOML and
Markdown, whose own braces a template engine would trip over).

``{{name}}``
    the plugin name as given, e.g. ``desk-lamps`` (entry point and component names)
``{{package}}``
    the Python package, ``climb_desk_lamps``
``{{module}}``
    the name with ``_`` for ``-``, ``desk_lamps`` (PDDL domain, test file)
``{{Title}}``
    the class-name prefix, ``DeskLamps``
"""

from __future__ import annotations

import importlib.metadata
import re
from pathlib import Path
from typing import Iterator

import click

from climb_core.errors import ClimbError

#: The kinds of plugin there is a template for.
KINDS = ("environment",)

#: A plugin name: lower-case letters and digits, words joined by ``-`` or ``_``.
_NAME = re.compile(r"^[a-z][a-z0-9]*(?:[-_][a-z0-9]+)*$")

_SUFFIX = ".tmpl"


def placeholders(name: str) -> dict[str, str]:
    """The placeholder values for plugin ``name`` (see the module docstring)."""
    module = name.replace("-", "_")
    return {
        "{{name}}": name,
        "{{package}}": f"climb_{module}",
        "{{module}}": module,
        "{{Title}}": "".join(part.capitalize() for part in re.split(r"[-_]", name)),
    }


def check_name(name: str) -> None:
    """Raise :class:`ClimbError` unless ``name`` can name a plugin ``climb-<name>``."""
    if name.startswith(("climb-", "climb_")):
        bare = name[len("climb-"):]
        raise ClimbError(f"plugin name {name!r} starts with {name[:6]}; the distribution would be climb-{name}",
                         hint=f"give the name without the prefix: climb-cli plugin new {bare}")
    if not _NAME.match(name):
        raise ClimbError(
            f"{name!r} is not a plugin name: use lower-case letters and digits, starting with a letter, "
            "with words joined by - or _",
            hint="e.g. climb-cli plugin new desk-lamps (distribution climb-desk-lamps, package climb_desk_lamps)",
        )


def _template_files(kind: str) -> Iterator[tuple[str, str]]:
    """``(relative path, text)`` of every file of ``kind``'s template."""
    from importlib.resources import files

    root = files("climb_core.cli").joinpath("templates", "plugin", kind)
    if not root.is_dir():
        raise ClimbError(f"the {kind} plugin template is missing from climb_core/cli/templates/plugin/",
                         hint="reinstall climb-core; its package data holds the templates")
    pending = [(root, "")]
    while pending:
        folder, prefix = pending.pop()
        for entry in folder.iterdir():
            if entry.name == "__pycache__":
                continue
            rel = f"{prefix}{entry.name}"
            if entry.is_dir():
                pending.append((entry, rel + "/"))
            elif entry.name.endswith(_SUFFIX):
                yield rel[: -len(_SUFFIX)], entry.read_text(encoding="utf-8")


def _fill(text: str, values: dict[str, str]) -> str:
    for key, value in values.items():
        text = text.replace(key, value)
    return text


def new_plugin(name: str, directory: str | Path = ".", kind: str = "environment") -> Path:
    """Write a new plugin distribution ``climb-<name>`` into ``directory``.

    :param name: the plugin name (``lamps``, ``desk-lamps``): the entry point name and
        the name of each component it registers.
    :param directory: an existing folder; the plugin goes into ``<directory>/climb-<name>``.
    :param kind: the template: ``environment`` (an environment, its task suite and
        skill library, with tests and a spec).
    :returns: the plugin's folder.
    """
    check_name(name)
    if kind not in KINDS:
        raise ClimbError(f"there is no {kind!r} plugin template", hint=f"the templates are: {', '.join(KINDS)}")
    parent = Path(directory)
    if not parent.is_dir():
        raise ClimbError(f"{parent} is not a folder" + (" (it is a file)" if parent.exists() else " (it does not exist)"),
                         hint="create it first, or give --dir an existing folder")
    target = parent / f"climb-{name}"
    if target.exists():
        raise ClimbError(f"{target} already exists; plugin new does not overwrite anything",
                         hint="remove it, or choose another name or --dir")
    values = placeholders(name)
    written = []
    for rel, text in _template_files(kind):
        path = target / _fill(rel, values)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(_fill(text, values), encoding="utf-8")
        written.append(path)
    if not written:
        raise ClimbError(f"the {kind} plugin template has no files", hint="reinstall climb-core")
    return target


def _installed(distribution: str) -> str | None:
    try:
        return importlib.metadata.version(distribution)
    except importlib.metadata.PackageNotFoundError:
        return None


@click.group("plugin")
def plugin() -> None:
    """Make new plugins."""


@plugin.command("new")
@click.argument("name")
@click.option("--dir", "directory", default=".", show_default=True, type=click.Path(file_okay=False),
              help="The folder to create climb-NAME in.")
@click.option("--kind", type=click.Choice(KINDS), default="environment", show_default=True,
              help="environment: an environment with its task suite and skill library.")
def new(name: str, directory: str, kind: str) -> None:
    """Create climb-NAME: a pip-installable plugin with a working world, tests and a spec."""
    target = new_plugin(name, directory, kind)
    values = placeholders(name)
    click.echo(f"created {target}  (distribution climb-{name}, package {values['{{package}}']}, entry point {name})")
    for path in sorted(p for p in target.rglob("*") if p.is_file()):
        click.echo(f"    {path.relative_to(target)}")
    version = _installed(f"climb-{name}")
    if version is not None:
        # Not an error: the person may be re-making their own plugin. But the names clash.
        click.secho(f"note: climb-{name} {version} is already installed; uninstall it before installing this one",
                    fg="yellow", err=True)
    click.echo("next (in a virtual environment where CLIMB is installed):")
    click.echo(f"    cd {target}")
    click.echo("    pip install -e '.[test]'       # the plugin, and pytest to run its tests")
    click.echo("    python -m pytest -q")
    click.echo("    climb-cli compose spec.yaml")
    click.echo(f"    climb-cli plugins check {name}")
