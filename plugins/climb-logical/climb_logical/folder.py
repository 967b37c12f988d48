"""The ``pddl-folder`` suite: tasks read from a benchmark folder.

The layout is the one public LLM-planning benchmarks use::

    domain.pddl   the ground-truth domain
    domain.nl     the domain in natural language
    p01.pddl      a ground-truth problem ...
    p01.nl        ... and its task in natural language
    p02.pddl ...
"""

from __future__ import annotations

import re
from pathlib import Path

import attrs

from climb_core.errors import SpecError
from climb_core.types import Task

_PROBLEM = re.compile(r"^p(\d+)\.pddl$", re.IGNORECASE)


def _read(path: Path, what: str) -> str:
    """The text of ``path``, or an error naming the missing file and what it should hold."""
    if not path.is_file():
        raise SpecError(
            f"{path} is missing; a pddl-folder suite reads {what} from it",
            hint=f"add {path.name} to {path.parent}, or point path at a folder with "
            "domain.pddl, domain.nl and pNN.pddl / pNN.nl pairs",
        )
    return path.read_text(encoding="utf-8")


@attrs.define
class PddlFolderSuite:
    """Tasks from a folder of ``domain.pddl``, ``domain.nl`` and ``pNN.pddl`` / ``pNN.nl`` pairs.

    :param path: the folder.
    :param name: the suite's name in runs and reports.
    :param skill_library: the skill library to act the tasks out with; by default
        ``pddl-actions``, which derives the skills from the domain's actions.
    """

    path: str
    name: str = "pddl-folder"
    skill_library: str = "pddl-actions"

    domain_description: str = attrs.field(default="", init=False)
    ground_truth_domain: str = attrs.field(default="", init=False)
    _tasks: tuple[Task, ...] = attrs.field(default=(), init=False, repr=False)

    def __attrs_post_init__(self) -> None:
        # Everything is read up front so that a broken folder fails at compose time,
        # not in the middle of a run.
        folder = Path(self.path).expanduser()
        # Errors name the path but not the suite: compose prefixes the spec location.
        if not folder.is_dir():
            raise SpecError(
                f"{folder.resolve()} is not a folder"
                + (" (it is a file)" if folder.exists() else " (it does not exist)"),
                hint="set path to a folder holding domain.pddl, domain.nl and pNN.pddl / pNN.nl pairs",
            )
        self.ground_truth_domain = _read(folder / "domain.pddl", "the ground-truth domain PDDL")
        self.domain_description = _read(folder / "domain.nl", "the domain described in natural language").strip()
        problems = sorted(
            (int(m.group(1)), f) for f in folder.iterdir() if (m := _PROBLEM.match(f.name))
        )
        if not problems:
            raise SpecError(
                f"{folder} has no problem files (p01.pddl, p02.pddl, ...)",
                hint="add pNN.pddl files, each with a pNN.nl task text beside it",
            )
        self._tasks = tuple(
            Task(
                id=pddl.stem.lower(),
                text=_read(pddl.with_suffix(".nl"), f"the task text of {pddl.name}").strip(),
                suite=self.name,
                problem_pddl=pddl.read_text(encoding="utf-8"),
            )
            for _, pddl in problems
        )

    def tasks(self) -> tuple[Task, ...]:
        """The folder's tasks, ordered by problem number."""
        return self._tasks
