"""What the generated task suites share: seeding, curriculum order, and the checks.

A suite subclasses :class:`GeneratedSuite`, sets its class attributes (``name``,
``domain_description``, ``ground_truth_domain``, ``skill_library``), adds its size
settings as attrs fields, and implements ``_sample(rng, index)`` returning one
problem's PDDL and its natural-language text.
"""

from __future__ import annotations

import functools
import random

import attrs

from climb_core.errors import ClimbError, SpecError
from climb_core.types import Task


def spread(low: int, high: int, index: int, count: int) -> int:
    """The size of task ``index`` of ``count`` when sizes grow evenly from ``low`` to ``high``.

    Tasks are a curriculum: the first is the smallest and the last the largest, so a
    continual learner meets easy problems first.
    """
    if count <= 1:
        return low
    return low + round(index * (high - low) / (count - 1))


def join_words(words: list[str]) -> str:
    """``a``, ``a and b``, ``a, b and c``: a list as English."""
    if len(words) <= 1:
        return "".join(words)
    return f"{', '.join(words[:-1])} and {words[-1]}"


def plural(count: int, noun: str) -> str:
    """``1 block``, ``3 blocks``."""
    return f"{count} {noun}{'' if count == 1 else 'es' if noun.endswith('x') else 's'}"


#: Tries per task before giving up on drawing a goal that does not already hold.
_MAX_TRIES = 200


@attrs.define
class GeneratedSuite:
    """A seeded, deterministic suite of ``count`` generated tasks.

    Task ``i`` is drawn with its own ``random.Random`` seeded from the suite's seed, so
    each task can be regenerated from ``Task.seed`` alone; tasks whose goal already
    holds in the initial state are redrawn.
    """

    count: int = 20
    seed: int = 0

    _tasks: tuple[Task, ...] | None = attrs.field(default=None, init=False, repr=False, eq=False)

    # Contract attributes, set by each subclass. They carry no annotation on purpose:
    # attrs would otherwise make them settings.
    name = ""
    domain_description = ""
    ground_truth_domain = None
    skill_library = ""

    def __attrs_post_init__(self) -> None:
        if not isinstance(self.count, int) or self.count < 1:
            raise SpecError(
                f"count must be a whole number of at least 1, got {self.count!r}",
                hint="set count to how many tasks to generate, e.g. 20",
            )

    def tasks(self) -> tuple[Task, ...]:
        """The suite's tasks ``p01``, ``p02``, ... in curriculum order (generated once)."""
        if self._tasks is None:
            self._tasks = _generated(self)
        return self._tasks

    def _generate(self) -> tuple[Task, ...]:
        master = random.Random(self.seed)
        return tuple(self._task(i, master.randrange(2**31)) for i in range(self.count))

    def _task(self, index: int, task_seed: int) -> Task:
        rng = random.Random(task_seed)
        width = max(2, len(str(self.count)))
        task_id = f"p{index + 1:0{width}d}"
        for _ in range(_MAX_TRIES):
            problem, text = self._sample(rng, index, task_id)
            if not _goal_holds_initially(self.ground_truth_domain, problem):
                return Task(task_id, text, suite=self.name, problem_pddl=problem, seed=task_seed)
        raise ClimbError(  # pragma: no cover - only reachable with degenerate size settings
            f"{self.name} suite: task {task_id} drew a goal that already holds {_MAX_TRIES} times",
            hint="widen the suite's size settings so that there is something to do",
        )

    def _sample(self, rng: random.Random, index: int, task_id: str) -> tuple[str, str]:
        """One problem's PDDL and text; the subclass decides what a problem looks like."""
        raise NotImplementedError

    def _check_range(self, what: str, low: int, high: int, minimum: int) -> None:
        """Refuse a size range that is empty or below what the domain needs.

        Errors name the settings, not the suite: compose prefixes the spec location.
        """
        if not (isinstance(low, int) and isinstance(high, int)) or low < minimum or low > high:
            raise SpecError(
                f"min_{what}={low!r} and max_{what}={high!r} are not a range of whole numbers "
                f"from at least {minimum}",
                hint=f"set {minimum} <= min_{what} <= max_{what}",
            )

    def _size(self, low: int, high: int, index: int) -> int:
        """The curriculum size of task ``index`` (see :func:`spread`)."""
        return spread(low, high, index, self.count)


@functools.lru_cache(maxsize=32)
def _generated_by_settings(cls: type, settings: tuple) -> tuple[Task, ...]:
    return cls(*settings)._generate()


def _generated(suite: "GeneratedSuite") -> tuple[Task, ...]:
    """The tasks of a suite, generated once per process for each set of settings: the
    same suite is built several times in a run (planning an evaluation, composing each
    worker's system), and generation parses every problem."""
    settings = tuple(getattr(suite, f.name) for f in attrs.fields(type(suite)) if f.init)
    return _generated_by_settings(type(suite), settings)


def _goal_holds_initially(domain: str, problem: str) -> bool:
    """Whether the problem's goal already holds in its initial state.

    The generated goals are conjunctions of atoms, checked here against the init as
    text, which costs nothing next to parsing the problem with unified-planning; any
    other goal is simulated.
    """
    from climb_core.pddl.checks import SExpr, read_sexpr

    tree = read_sexpr(problem, "problem")
    sections = {str(s[0]): s for s in tree[2:] if isinstance(s, SExpr) and s}
    goal = sections[":goal"][1] if len(sections.get(":goal", ())) > 1 else None
    conjuncts = list(goal[1:]) if isinstance(goal, SExpr) and goal and goal[0] == "and" else [goal]

    def text(atom):
        return " ".join(str(t) for t in atom)

    if all(isinstance(c, SExpr) and c and all(not isinstance(t, SExpr) for t in c) and c[0] not in ("not", "or")
           for c in conjuncts):
        init = {text(a) for a in sections[":init"][1:] if isinstance(a, SExpr)}
        return all(text(c) in init for c in conjuncts)
    from climb_core.pddl.parsing import Simulation

    return Simulation(domain, problem).goal_holds()
