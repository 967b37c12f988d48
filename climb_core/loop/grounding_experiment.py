"""The grounding experiment (the paper's Table II): how well the model writes grounding
functions, zero-shot and after the grounding module's bounded fix loop.

Per task of a continuous suite, the world builds a set of labelled states (its reset
scene, the states along the task's reference plan, disturbed states; see the world's
``grounding_examples``), the perception in the spec reads each one as the loop would,
and the model is asked once, through the predicate grounding module, for a function for
every reference predicate of the suite (name, parameters and description). Each
function then runs only in the sandbox, on every labelled state and every object tuple,
and is scored against the world's reference relations:

- *syntactic*: it passed the static check and ran on the first state without an error;
- *semantic*: the share of (state, tuple) cases it decided right, with precision and
  recall (most tuples are false, so accuracy alone flatters a function that says no).

*Zero-shot* is the model's first reply; *with fixing* is each function after the
module's fix loop (the last version of it that ran). The scores travel in
``TaskResult.details["grounding"]``; ``climb-cli report`` pools them per predicate into
``grounding.csv`` and a bar plot.
"""

from __future__ import annotations

import itertools
import time
from typing import Any, Mapping, Sequence

import attrs

from climb_core.errors import BudgetExceeded, ClimbError, LLMConfigurationError, LLMConnectionError, LLMError
from climb_core.llm.session import LLMSession, ModuleFailed
from climb_core.types import GroundingExample, MethodVariant, Predicate, RunContext, Task, TaskResult

__all__ = ["GroundingExperiment", "PredicateScore", "score_function", "tuples_for"]


@attrs.frozen
class PredicateScore:
    """How one grounding function did on a set of labelled states.

    ``runs``: it passed the check and ran on the first state. ``tp``/``fp``/``tn``/``fn``
    count the (state, tuple) cases it decided; ``undecided`` those it gave no truth
    value for (it raised, timed out, or was refused), which count as wrong.
    """

    predicate: str
    runs: bool
    tp: int = 0
    fp: int = 0
    tn: int = 0
    fn: int = 0
    undecided: int = 0
    error: str = ""

    @property
    def cases(self) -> int:
        return self.tp + self.fp + self.tn + self.fn + self.undecided

    @property
    def accuracy(self) -> float:
        return (self.tp + self.tn) / self.cases if self.cases else 0.0

    def as_json(self) -> dict[str, Any]:
        """The score as plain JSON data (what eval's result lines keep)."""
        return {"runs": self.runs, "tp": self.tp, "fp": self.fp, "tn": self.tn, "fn": self.fn,
                "undecided": self.undecided, "error": self.error}


def tuples_for(predicate: Predicate, objects: Sequence[str]) -> list[tuple[str, ...]]:
    """The object tuples a predicate is scored on: every ordered choice of distinct
    objects (a block is never on, beside or between itself, so those tuples teach nothing)."""
    return [tuple(t) for t in itertools.permutations(objects, predicate.arity)]


def score_function(sandbox, predicate: Predicate, source: str | None, states: Sequence[Mapping[str, Any]],
                   examples: Sequence[GroundingExample], first_error: str = "") -> PredicateScore:
    """Run ``source`` (the function of ``predicate``) in ``sandbox`` on every state and
    count its answers against each example's truth. ``states[i]`` is what perception made
    of ``examples[i]``; ``source`` ``None`` (no usable function) decides nothing."""
    total = sum(len(tuples_for(predicate, ex.objects)) for ex in examples)
    if source is None or first_error:
        return PredicateScore(predicate.name, False, undecided=total, error=first_error or "no function")
    counts = dict(tp=0, fp=0, tn=0, fn=0, undecided=0)
    error = ""
    for state, ex in zip(states, examples):
        calls = tuples_for(predicate, ex.objects)
        result = sandbox.evaluate({predicate.name: source}, dict(state), {predicate.name: calls})
        failure = result.errors.get(predicate.name)
        if failure is not None and not error:
            error = f"{failure.kind}: {failure.message}"
        for args in calls:
            value = result.values.get((predicate.name, tuple(args)))
            truth = f"({' '.join((predicate.name, *args))})" in ex.truth
            if value is None:
                counts["undecided"] += 1
            elif value:
                counts["tp" if truth else "fp"] += 1
            else:
                counts["fn" if truth else "tn"] += 1
    return PredicateScore(predicate.name, True, error=error, **counts)


class GroundingExperiment:
    """``method: grounding``: score the model's grounding functions on labelled states.

    Needs a world that labels its own states (``environment.grounding_examples(task,
    plan)``, as the PyBullet and MuJoCo tabletop worlds do) and a suite that names its
    reference predicates (``suite.reference_predicates``) and has a ground-truth domain.
    """

    needs_llm = True
    needs_domain = False
    variants = (MethodVariant("grounding", "grounding", max_rollouts=1, continual=False, default=False,
                              description="the model writes grounding functions; scored on labelled states (Table II)"),)

    def run_task(self, system, run: RunContext, task: Task) -> TaskResult:
        """Build the task's labelled states, ask for the functions once, score them."""
        from climb_core.loop.language_modules import ModuleContext, ground_predicates
        from climb_core.loop.prompt_state import grounding_state

        env, suite = system.environment, system.suite
        label = getattr(env, "grounding_examples", None)
        predicates = tuple(getattr(suite, "reference_predicates", ()) or ())
        if not callable(label):
            raise ClimbError(f"the grounding experiment needs a world that labels its states; "
                             f"environment {system.spec.components['environment'].backend!r} does not "
                             "(it has no grounding_examples(task, plan))",
                             hint="use a tabletop world: environment: pybullet or environment: mujoco")
        if not predicates:
            raise ClimbError(f"the grounding experiment needs the suite's reference predicates; suite "
                             f"{getattr(suite, 'name', suite)!r} names none (suite.reference_predicates)",
                             hint="use the blocksworld-pp suite, or give your suite reference_predicates")
        t0 = time.perf_counter()
        plan = system.planner.solve(suite.ground_truth_domain, task.problem_pddl)
        if not plan.solved:
            raise ClimbError(f"task {task.id}: the planner found no reference plan ({plan.status.value}): {plan.message}")
        examples = list(label(task, plan.plan))
        if not examples:
            raise ClimbError(f"task {task.id}: the world gave no labelled states")
        states = [system.perception.perceive(ex.observation) for ex in examples]
        # The functions read each state as the loop's grounding does (yaw and tilt added).
        views = [grounding_state(s) for s in states]
        t1 = time.perf_counter()

        session = LLMSession.for_task(system, run, task)
        ctx = ModuleContext(suite.domain_description, tuple(system.skills.skills()), task.text,
                            tuple(env.objects()), continuous=True)
        sandbox = system.sandbox()
        #: (model call it answered, the functions, their errors on the first state), per reply that
        #: had every function; a reply missing one is re-asked before it reaches the test.
        attempts: list[tuple[int, dict[str, str], dict[str, str]]] = []
        calls = {p.name: tuples_for(p, examples[0].objects) for p in predicates}

        def test(sources: Mapping[str, str]) -> dict[str, str]:
            result = sandbox.evaluate(dict(sources), views[0], {n: calls[n] for n in sources if n in calls})
            errors = {n: f"{e.kind} error{f' (line {e.line})' if e.line else ''}: {e.message}" for n, e in result.errors.items()}
            attempts.append((session.calls, dict(sources), errors))
            return errors

        failure = ""
        try:
            ground_predicates(session, ctx, predicates, [], states[0], test)
        except (LLMConfigurationError, LLMConnectionError):
            raise  # the run stops: no task can go on without the model
        except (BudgetExceeded, ModuleFailed, LLMError) as exc:
            failure = exc.message  # what was written so far is still scored
        t2 = time.perf_counter()

        scores: dict[str, dict[str, Any]] = {}
        for p in predicates:
            first = _attempt([a for a in attempts if a[0] == 1], p.name)
            fixed = _attempt(attempts, p.name, last_working=True)
            scores[p.name] = {
                "zero_shot": score_function(sandbox, p, first[0], views, examples, first[1]).as_json(),
                "with_fixing": score_function(sandbox, p, fixed[0], views, examples, fixed[1]).as_json(),
            }
        t3 = time.perf_counter()
        zero_ok = sum(s["zero_shot"]["runs"] for s in scores.values())
        fixed_ok = sum(s["with_fixing"]["runs"] for s in scores.values())
        n = len(predicates)
        reason = (f"{zero_ok}/{n} grounding functions ran zero-shot, {fixed_ok}/{n} with fixing, "
                  f"scored on {len(examples)} labelled states" + (f"; the model's last problem: {failure}" if failure else ""))
        details = {"grounding": {
            "perception": system.spec.components["perception"].backend if "perception" in system.spec.components else "ground-truth",
            "states": len(examples),
            "origins": _origin_counts(examples),
            "predicates": scores,
        }}
        return TaskResult(task.id, fixed_ok == n, run.method, rollouts=0, reason=reason, llm_calls=session.calls,
                          usage=session.usage, scripted=session.scripted, cached_calls=session.cached_calls, cost=session.cost,
                          timings={"examples": t1 - t0, "llm": session.time_s, "scoring": t3 - t2}, details=details)


def _attempt(attempts, name: str, last_working: bool = False) -> tuple[str | None, str]:
    """The function of ``name`` in the first attempt (or, with ``last_working``, the last
    attempt in which it ran), and its error there ("" when it ran)."""
    if not attempts:
        return None, "the model gave no reply with every function"
    if last_working:
        for _, sources, errors in reversed(attempts):
            if name in sources and name not in errors:
                return sources[name], ""
        _, sources, errors = attempts[-1]
    else:
        _, sources, errors = attempts[0]
    if name not in sources:
        return None, "the reply has no function for it"
    return sources[name], errors.get(name, "")


def _origin_counts(examples: Sequence[GroundingExample]) -> dict[str, int]:
    """How many states of each kind (reset, plan, disturbed) the set holds."""
    out: dict[str, int] = {}
    for ex in examples:
        kind = ex.origin.split(":")[0].split(" ")[0]
        out[kind] = out.get(kind, 0) + 1
    return out


# --------------------------------------------------------------------------- the report


@attrs.frozen
class PredicateSummary:
    """One row of Table II: a predicate under one perception, pooled over tasks and repeats."""

    predicate: str
    perception: str
    replies: int  # (task, repeat) pairs that asked for this predicate
    zero_shot: PredicateScore
    with_fixing: PredicateScore
    zero_shot_runs: int
    with_fixing_runs: int


def _pool(name: str, scores: Sequence[Mapping[str, Any]]) -> PredicateScore:
    keys = ("tp", "fp", "tn", "fn", "undecided")
    total = {k: sum(int(s.get(k, 0)) for s in scores) for k in keys}
    return PredicateScore(name, any(s.get("runs") for s in scores), **total)


def summarise(rows) -> list[PredicateSummary]:
    """Table II from eval result rows whose ``details`` hold grounding scores."""
    by: dict[tuple[str, str], list[Mapping[str, Any]]] = {}
    for row in rows:
        g = (row.details or {}).get("grounding")
        if not g:
            continue
        for name, score in g.get("predicates", {}).items():
            by.setdefault((name, str(g.get("perception", ""))), []).append(score)
    out = []
    for (name, perception), scores in by.items():
        zs, wf = [s["zero_shot"] for s in scores], [s["with_fixing"] for s in scores]
        out.append(PredicateSummary(name, perception, len(scores), _pool(name, zs), _pool(name, wf),
                                    sum(bool(s.get("runs")) for s in zs), sum(bool(s.get("runs")) for s in wf)))
    return out


def _ratio(a: int, b: int) -> float:
    return a / b if b else 0.0


def write_grounding_report(directory, rows, scripted: bool) -> tuple[dict[str, str], str]:
    """``grounding.csv``, ``grounding.png`` and the report's Table II section (markdown)."""
    import csv
    import io
    from pathlib import Path

    from climb_core.evaluation.metrics import wilson_interval

    d = Path(directory)
    table = summarise(rows)
    order = [p.name for p in _reference_order(rows)]
    table.sort(key=lambda s: (s.perception, order.index(s.predicate) if s.predicate in order else len(order), s.predicate))

    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["predicate", "perception", "zero_shot", "with_fixing", "n_cases",
                "zero_shot_low", "zero_shot_high", "with_fixing_low", "with_fixing_high",
                "zero_shot_syntactic", "with_fixing_syntactic", "replies",
                "zero_shot_precision", "zero_shot_recall", "with_fixing_precision", "with_fixing_recall"])
    md = io.StringIO()
    md.write("## Grounding functions (Table II)\n\n")
    if scripted:
        md.write("> **Scripted.** The grounding functions scored here were written by hand as fixtures "
                 "(some wrong on purpose), not by a language model.\n\n")
    md.write("Semantic accuracy is the share of (state, object tuple) cases a function decided right, "
             "pooled over tasks and repeats, with its 95% Wilson interval; syntactic is the share of replies "
             "whose function passed the check and ran. Precision and recall count the true cases.\n\n")
    md.write("| predicate | perception | syntactic zero-shot | syntactic with fixing | accuracy zero-shot | "
             "accuracy with fixing | precision / recall (fixed) | cases |\n|---|---|---|---|---|---|---|---|\n")
    for s in table:
        z, f = s.zero_shot, s.with_fixing
        zi, fi = wilson_interval(z.tp + z.tn, z.cases), wilson_interval(f.tp + f.tn, f.cases)
        w.writerow([s.predicate, s.perception, f"{zi.rate:.4f}", f"{fi.rate:.4f}", f.cases,
                    f"{zi.low:.4f}", f"{zi.high:.4f}", f"{fi.low:.4f}", f"{fi.high:.4f}",
                    f"{_ratio(s.zero_shot_runs, s.replies):.4f}", f"{_ratio(s.with_fixing_runs, s.replies):.4f}", s.replies,
                    f"{_ratio(z.tp, z.tp + z.fp):.4f}", f"{_ratio(z.tp, z.tp + z.fn):.4f}",
                    f"{_ratio(f.tp, f.tp + f.fp):.4f}", f"{_ratio(f.tp, f.tp + f.fn):.4f}"])
        md.write(f"| {s.predicate} | {s.perception} | {s.zero_shot_runs}/{s.replies} | {s.with_fixing_runs}/{s.replies} | "
                 f"{100 * zi.rate:.1f}% [{100 * zi.low:.1f}, {100 * zi.high:.1f}] | "
                 f"{100 * fi.rate:.1f}% [{100 * fi.low:.1f}, {100 * fi.high:.1f}] | "
                 f"{_ratio(f.tp, f.tp + f.fp):.2f} / {_ratio(f.tp, f.tp + f.fn):.2f} | {f.cases} |\n")
    (d / "grounding.csv").write_text(buf.getvalue())
    paths = {"grounding": str(d / "grounding.csv")}
    if table:
        paths["grounding_plot"] = _plot(d, table, scripted)
        md.write(f"\n![grounding]({Path(paths['grounding_plot']).name})\n\n")
    return paths, md.getvalue()


def _reference_order(rows) -> list[Predicate]:
    """The predicates in the order the first row lists them (the suite's order)."""
    for row in rows:
        g = (row.details or {}).get("grounding")
        if g:
            return [Predicate(n) for n in g.get("predicates", {})]
    return []


def _plot(d, table: Sequence[PredicateSummary], scripted: bool) -> str:
    import matplotlib

    matplotlib.use("Agg")  # headless
    import matplotlib.pyplot as plt

    from climb_core.evaluation.metrics import wilson_interval

    perceptions = sorted({s.perception for s in table})
    fig, axes = plt.subplots(len(perceptions), 1, figsize=(max(6.0, 0.75 * len(table) / len(perceptions) + 2), 3.4 * len(perceptions)),
                             squeeze=False)
    for ax, perception in zip(axes[:, 0], perceptions):
        rows = [s for s in table if s.perception == perception]
        xs = range(len(rows))
        for offset, label, pick in ((-0.2, "zero-shot", lambda s: s.zero_shot), (0.2, "with fixing", lambda s: s.with_fixing)):
            iv = [wilson_interval(pick(s).tp + pick(s).tn, pick(s).cases) for s in rows]
            ax.bar([x + offset for x in xs], [100 * i.rate for i in iv], width=0.4, label=label,
                   yerr=[[100 * (i.rate - i.low) for i in iv], [100 * (i.high - i.rate) for i in iv]], capsize=2)
        ax.set_xticks(list(xs))
        ax.set_xticklabels([s.predicate for s in rows], rotation=30, ha="right", fontsize=8)
        ax.set_ylabel("semantic accuracy (%)")
        ax.set_ylim(0, 105)
        ax.set_title(f"grounding functions, {perception} perception" + (" (scripted fixtures)" if scripted else ""), fontsize=9)
        ax.grid(axis="y", alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    path = d / "grounding.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)
