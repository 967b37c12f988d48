"""Metrics of an evaluation: success rates with 95% intervals, and what tasks cost.

The paper reports the normal-approximation interval; the Wilson interval is given too,
since it stays inside [0, 1] and behaves for small samples and rates near 0 or 1.
"""

from __future__ import annotations

import math
import statistics
from typing import Iterable, Mapping, Sequence

import attrs

Z95 = 1.959963984540054  # the 97.5th percentile of the standard normal


@attrs.frozen
class Interval:
    """A rate and its interval."""

    rate: float
    low: float
    high: float


def normal_interval(successes: int, n: int, z: float = Z95) -> Interval:
    """``p ± z·sqrt(p(1-p)/n)``, clipped to [0, 1] (the paper's interval)."""
    if n == 0:
        return Interval(0.0, 0.0, 0.0)
    p = successes / n
    half = z * math.sqrt(p * (1 - p) / n)
    return Interval(p, max(0.0, p - half), min(1.0, p + half))


def wilson_interval(successes: int, n: int, z: float = Z95) -> Interval:
    """The Wilson score interval."""
    if n == 0:
        return Interval(0.0, 0.0, 0.0)
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return Interval(p, max(0.0, centre - half), min(1.0, centre + half))


@attrs.frozen
class CellMetrics:
    """Metrics of one (method, suite) cell of a sweep."""

    method: str
    suite: str
    n: int
    successes: int
    normal: Interval
    wilson: Interval
    mean_rollouts: float
    mean_llm_calls: float
    new_llm_calls: int  # calls that reached the model (not the cache)
    prompt_tokens: int
    completion_tokens: int
    cost_usd: float | None  # None when the price of some model is not known
    scripted: bool
    time_s: Mapping[str, float]  # total seconds: wall, llm, planning, execution, perception


@attrs.frozen
class TaskCost:
    """What one task and one solved task of a cell cost on average: tokens, USD
    (``None``: unknown) and model seconds; ``None`` per solved task when none was solved."""

    tokens: float
    cost_usd: float | None
    model_s: float
    solved_tokens: float | None
    solved_cost_usd: float | None
    solved_model_s: float | None


def task_cost(cell: CellMetrics) -> TaskCost:
    """The per-task and per-solved-task costs of a cell: its totals divided by its tasks,
    and by its solved tasks (the price of a success, failures included)."""
    n, wins = max(cell.n, 1), cell.successes
    tokens = cell.prompt_tokens + cell.completion_tokens
    cost, model_s = cell.cost_usd, cell.time_s.get("llm", 0.0)
    per = (lambda v: None if v is None or not wins else v / wins)
    return TaskCost(tokens / n, None if cost is None else cost / n, model_s / n, per(tokens), per(cost), per(model_s))


def price(model: str, prompt_tokens: int, completion_tokens: int) -> float | None:
    """The cost in US dollars from litellm's price table, or ``None`` where unknown
    (:func:`climb_core.llm.cost.price`)."""
    from climb_core.llm.cost import price as cost_of
    from climb_core.types import TokenUsage

    return cost_of(model, TokenUsage(prompt_tokens, completion_tokens))


def cell_metrics(method: str, suite: str, rows: Sequence, with_cost: bool = True) -> CellMetrics:
    """Metrics of the rows of one cell (``EvalRow`` values)."""
    n = len(rows)
    wins = sum(r.success for r in rows)
    keys = ("llm", "planning", "execution", "perception")
    times = {"wall": sum(r.time_s for r in rows), **{k: sum(r.timings.get(k, 0.0) for r in rows) for k in keys}}
    cost: float | None = 0.0
    if with_cost:
        for r in rows:
            if r.scripted:
                continue  # fixtures cost nothing
            c = r.cost_usd if getattr(r, "cost_usd", None) is not None else price(r.model, r.prompt_tokens, r.completion_tokens)
            cost = None if c is None or cost is None else cost + c
    return CellMetrics(
        method, suite, n, wins, normal_interval(wins, n), wilson_interval(wins, n),
        statistics.fmean(r.rollouts for r in rows) if rows else 0.0,
        statistics.fmean(r.llm_calls for r in rows) if rows else 0.0,
        sum(r.llm_calls - r.cached_calls for r in rows),
        sum(r.prompt_tokens for r in rows), sum(r.completion_tokens for r in rows),
        cost, any(r.scripted for r in rows), times,
    )


def group(rows: Iterable) -> dict[tuple[str, str], list]:
    """Rows by (method, suite)."""
    out: dict[tuple[str, str], list] = {}
    for r in rows:
        out.setdefault((r.method, r.suite), []).append(r)
    return out


def success_within(rows: Sequence, rollouts: int) -> float:
    """The share of tasks solved within ``rollouts`` rollouts."""
    if not rows:
        return 0.0
    return sum(r.success and r.rollouts <= rollouts for r in rows) / len(rows)


def cumulative_rollouts(rows: Sequence) -> list[tuple[int, float]]:
    """Cumulative rollouts over the task sequence (by curriculum index), averaged over
    repeats: the continual-learning curve."""
    by_repeat: dict[int, list] = {}
    for r in rows:
        by_repeat.setdefault(r.repeat, []).append(r)
    curves = []
    for reps in by_repeat.values():
        total, curve = 0, []
        for r in sorted(reps, key=lambda r: r.index):
            total += r.rollouts
            curve.append(total)
        curves.append(curve)
    length = min(len(c) for c in curves) if curves else 0
    return [(i + 1, statistics.fmean(c[i] for c in curves)) for i in range(length)]


def iterations(rows: Sequence) -> list:
    """The rows of a continual sweep as one sequence of iterations: repeat after repeat,
    each repeat's tasks in curriculum order (4 repeats of 10 tasks: 40 iterations)."""
    return sorted(rows, key=lambda r: (r.repeat, r.index))


def predicate_entries(store_versions: Sequence[tuple[str, Sequence[str]]]) -> list[tuple[str, str]]:
    """(task, predicate) for each predicate the first time a store version holds it.

    :param store_versions: each saved version's task and predicate names, oldest first.
    """
    seen: set[str] = set()
    out = []
    for task, names in store_versions:
        for name in names:
            if name not in seen:
                seen.add(name)
                out.append((task, name))
    return out


@attrs.frozen
class TaskSpend:
    """One task under one method, averaged over its repeats."""

    solved: float  #: the share of repeats that solved it
    rollouts: float
    llm_calls: float
    tokens: float  #: prompt and completion


@attrs.frozen
class ContinualComparison:
    """Continual learning against no saving on one suite: per task, and in total.

    ``ratio`` divides the continual totals by the no-saving ones (rollouts, calls,
    tokens): the paper's saving is ``1 - ratio.rollouts``. Only the tasks both methods
    ran are counted."""

    suite: str
    tasks: tuple[tuple[str, TaskSpend, TaskSpend], ...]  #: (task, continual, no saving), in curriculum order
    continual: TaskSpend  #: totals over the tasks (solved: tasks solved, averaged over repeats)
    alone: TaskSpend
    ratio: TaskSpend  #: continual / no saving; nan where no saving spent nothing
    repeats: int = 1  #: the continual cell's repeats (each a pass over the curriculum from an empty store)

    @property
    def floor(self) -> float:
        """The lowest rollouts ratio these no-saving figures allow: a task takes at least
        one rollout, so continual cannot spend fewer than one per task."""
        return len(self.tasks) / self.alone.rollouts if self.alone.rollouts else math.nan


def _spend(rows: Sequence) -> TaskSpend:
    return TaskSpend(statistics.fmean(1.0 if r.success else 0.0 for r in rows), statistics.fmean(r.rollouts for r in rows),
                     statistics.fmean(r.llm_calls for r in rows),
                     statistics.fmean(r.prompt_tokens + r.completion_tokens for r in rows))


def continual_comparison(suite: str, continual: Sequence, alone: Sequence) -> ContinualComparison | None:
    """The comparison of a continual cell's rows with a no-saving cell's on ``suite``;
    ``None`` when they share no task."""
    def by_task(rows):
        out: dict[str, list] = {}
        for r in rows:
            out.setdefault(r.task, []).append(r)
        return out

    cont, base = by_task(continual), by_task(alone)
    shared = sorted(set(cont) & set(base), key=lambda t: (min(r.index for r in cont[t]), t))
    if not shared:
        return None
    tasks = tuple((t, _spend(cont[t]), _spend(base[t])) for t in shared)

    def total(i: int) -> TaskSpend:
        spends = [row[i] for row in tasks]
        return TaskSpend(sum(s.solved for s in spends), sum(s.rollouts for s in spends),
                         sum(s.llm_calls for s in spends), sum(s.tokens for s in spends))

    c, a = total(1), total(2)
    div = (lambda x, y: x / y if y else math.nan)
    ratio = TaskSpend(div(c.solved, a.solved), div(c.rollouts, a.rollouts), div(c.llm_calls, a.llm_calls), div(c.tokens, a.tokens))
    repeats = max(len({r.repeat for r in continual}), 1)
    return ContinualComparison(suite, tasks, c, a, ratio, repeats)
