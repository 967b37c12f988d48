"""Reports of an evaluation: the paper's Table I (methods as columns, suites as rows,
success rate with its interval) as markdown and CSV, a table of costs, and PNG plots:
success against rollouts allowed, and cumulative rollouts over the task sequence
(continual learning against the no-saving baseline)."""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

import attrs

from climb_core.errors import ClimbError
from climb_core.evaluation.sweep import read_rows
from climb_core.evaluation.fingerprint import label_setups
from climb_core.evaluation.metrics import (
    ContinualComparison,
    cell_metrics,
    continual_comparison,
    cumulative_rollouts,
    group,
    success_within,
    task_cost,
)

SCRIPTED_NOTE = ("Every model reply behind these numbers was a scripted fixture written by hand, not a "
                 "language model's output: they show the harness, not a model's ability.")


#: The variants the continual-learning comparison and figures set side by side.
CONTINUAL, NO_SAVING = "climb-continual", "climb-few-shot"


def _variants():
    """The registered methods' evaluation variants, in registration order (Table I's columns)."""
    from climb_core.loop.methods import method_variants

    return method_variants()


def _order(values, preferred):
    return [v for v in preferred if v in values] + sorted(v for v in values if v not in preferred)


def write_report(directory: str, with_cost: bool = True) -> dict[str, str]:
    """Write ``report.md``, ``table.csv`` and the plots into ``directory``; return their paths."""
    d = Path(directory)
    rows = read_rows(d / "results.jsonl")
    if not rows:
        raise ClimbError(f"no results in {d / 'results.jsonl'}", hint="run `climb-cli eval SPEC --out DIR` first")
    # The grounding experiment scores functions, not tasks: it has a table of its own.
    grounding = [r for r in rows if "grounding" in (r.details or {})]
    rows = [r for r in rows if "grounding" not in (r.details or {})]
    if not rows:
        return _grounding_only(d, grounding)
    # Results of one suite under several setups (added with --alongside) are kept apart.
    rows, setup_notes = label_setups(rows, d)
    by_cell = group(rows)
    cells = {k: cell_metrics(k[0], k[1], v, with_cost) for k, v in by_cell.items()}
    methods = _order({m for m, _ in cells}, list(_variants()))
    suites = _order({s for _, s in cells}, [])
    scripted = any(c.scripted for c in cells.values())

    def rate(method, suite, kind="normal"):
        c = cells.get((method, suite))
        if c is None:
            return ""
        i = c.normal if kind == "normal" else c.wilson
        return f"{100 * i.rate:.0f}% [{100 * i.low:.0f}, {100 * i.high:.0f}] (n={c.n})"

    md = io.StringIO()
    md.write(f"# Evaluation report\n\n{len(rows)} task results in `{d / 'results.jsonl'}`.\n\n")
    if scripted:
        md.write(f"> **Scripted.** {SCRIPTED_NOTE}\n\n")
    if setup_notes:
        md.write("Suites swept under more than one setup, and how each later setup differs from the first:\n\n"
                 + "".join(f"- {note}\n" for note in setup_notes) + "\n")
    md.write("## Success rate (95% interval, normal approximation)\n\n")
    md.write("| suite | " + " | ".join(methods) + " |\n|---|" + "---|" * len(methods) + "\n")
    for s in suites:
        md.write(f"| {s} | " + " | ".join(rate(m, s) for m in methods) + " |\n")
    md.write("\n## Success rate (95% Wilson interval)\n\n")
    md.write("| suite | " + " | ".join(methods) + " |\n|---|" + "---|" * len(methods) + "\n")
    for s in suites:
        md.write(f"| {s} | " + " | ".join(rate(m, s, "wilson") for m in methods) + " |\n")
    md.write("\n## Cost per cell\n\n| method | suite | rollouts/task | model calls/task | calls to the model | "
             "tokens in | tokens out | cost (USD) | wall s | model s | planning s | execution s | perception s |\n"
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|\n")
    for (m, s), c in sorted(cells.items(), key=lambda kv: (methods.index(kv[0][0]), kv[0][1])):
        cost = "scripted (0)" if c.scripted and not c.prompt_tokens else ("unknown" if c.cost_usd is None else f"{c.cost_usd:.4f}")
        t = c.time_s
        md.write(f"| {m} | {s} | {c.mean_rollouts:.2f} | {c.mean_llm_calls:.2f} | {c.new_llm_calls} | {c.prompt_tokens} | "
                 f"{c.completion_tokens} | {cost} | {t['wall']:.1f} | {t['llm']:.2f} | {t['planning']:.1f} | "
                 f"{t['execution']:.2f} | {t['perception']:.2f} |\n")

    md.write("\n## What a task costs\n\nPer task, and per solved task (the cell's totals over its solved tasks, so "
             "the failures' cost is in the price of a success). Cost in USD from litellm's cost map; unknown where a "
             "model has no price there.\n\n| method | suite | tokens/task | cost/task | model s/task | tokens/solved | "
             "cost/solved | model s/solved |\n|---|---|---|---|---|---|---|---|\n")
    for (m, s), c in sorted(cells.items(), key=lambda kv: (methods.index(kv[0][0]), kv[0][1])):
        t = task_cost(c)
        scripted_zero = c.scripted and not c.cost_usd

        def usd(v, solved=False):
            if solved and t.solved_tokens is None:
                return "none solved"
            return "0 (scripted)" if scripted_zero else ("unknown" if v is None else f"{v:.4f}")

        def num(v, fmt):
            return "none solved" if v is None else format(v, fmt)

        md.write(f"| {m} | {s} | {t.tokens:,.0f} | {usd(t.cost_usd)} | {t.model_s:.2f} | {num(t.solved_tokens, ',.0f')} | "
                 f"{usd(t.solved_cost_usd, True)} | {num(t.solved_model_s, '.2f')} |\n")

    comparisons = [c for c in (continual_comparison(s, by_cell.get((CONTINUAL, s), ()), by_cell.get((NO_SAVING, s), ()))
                               for s in suites) if c]
    for comp in comparisons:
        md.write(_comparison_section(comp))

    table = io.StringIO()
    writer = csv.writer(table)
    writer.writerow(["method", "suite", "n", "successes", "rate", "normal_low", "normal_high", "wilson_low", "wilson_high",
                     "mean_rollouts", "mean_llm_calls", "model_calls", "prompt_tokens", "completion_tokens", "cost_usd",
                     "scripted", "wall_s", "llm_s", "planning_s", "execution_s", "perception_s"])
    for (m, s), c in sorted(cells.items()):
        writer.writerow([m, s, c.n, c.successes, f"{c.normal.rate:.4f}", f"{c.normal.low:.4f}", f"{c.normal.high:.4f}",
                         f"{c.wilson.low:.4f}", f"{c.wilson.high:.4f}", f"{c.mean_rollouts:.3f}", f"{c.mean_llm_calls:.3f}",
                         c.new_llm_calls, c.prompt_tokens, c.completion_tokens, "" if c.cost_usd is None else f"{c.cost_usd:.6f}",
                         c.scripted, *(f"{c.time_s[k]:.3f}" for k in ("wall", "llm", "planning", "execution", "perception"))])
    paths = {"report": str(d / "report.md"), "table": str(d / "table.csv")}
    (d / "table.csv").write_text(table.getvalue())
    paths.update(_plots(d, rows, methods, suites, scripted))
    md.write("\n## Plots\n\n")
    for key in ("success_vs_rollouts", "continual", "generalization"):
        if key in paths:
            md.write(f"![{key}]({Path(paths[key]).name})\n\n")
    if grounding:
        from climb_core.loop.grounding_experiment import write_grounding_report

        more, section = write_grounding_report(d, grounding, any(r.scripted for r in grounding))
        paths.update(more)
        md.write("\n" + section)
    (d / "report.md").write_text(md.getvalue())
    (d / "metrics.json").write_text(json.dumps({f"{m}|{s}": {"n": c.n, "successes": c.successes, "rate": c.normal.rate,
                                                              **attrs.asdict(task_cost(c))}
                                                for (m, s), c in cells.items()}, indent=2))
    return paths


def _grounding_only(d: Path, rows) -> dict[str, str]:
    """The report of a sweep that ran only the grounding experiment."""
    from climb_core.loop.grounding_experiment import write_grounding_report

    scripted = any(r.scripted for r in rows)
    paths, section = write_grounding_report(d, rows, scripted)
    md = f"# Evaluation report\n\n{len(rows)} grounding results in `{d / 'results.jsonl'}`.\n\n"
    if scripted:
        md += f"> **Scripted.** {SCRIPTED_NOTE}\n\n"
    (d / "report.md").write_text(md + section)
    paths["report"] = str(d / "report.md")
    return paths


def _comparison_section(c: ContinualComparison) -> str:
    """The paper's continual-learning comparison as Markdown: per task, the totals and their ratio."""
    def row(s):
        return f"{s.solved:.2f} | {s.rollouts:.2f} | {s.llm_calls:.2f} | {s.tokens:,.0f}"

    def ratio(v):
        return "n/a" if math.isnan(v) else f"{v:.2f}"

    out = io.StringIO()
    out.write(f"\n## Continual against no saving: {c.suite}\n\n"
              f"Per task: solved (share of repeats), rollouts, model calls and tokens, averaged over "
              f"{c.repeats} repeat(s); continual keeps the world model from task to task, no saving "
              "(climb-few-shot) starts each task from nothing.\n\n"
              "| task | continual solved | rollouts | calls | tokens | no saving solved | rollouts | calls | tokens |\n"
              "|---|---|---|---|---|---|---|---|---|\n")
    for task, cont, alone in c.tasks:
        out.write(f"| {task} | {row(cont)} | {row(alone)} |\n")
    out.write(f"| **total** | {row(c.continual)} | {row(c.alone)} |\n\n"
              f"Continual / no saving: rollouts **{ratio(c.ratio.rollouts)}**, model calls {ratio(c.ratio.llm_calls)}, "
              f"tokens {ratio(c.ratio.tokens)}; tasks solved {c.continual.solved:.1f} against {c.alone.solved:.1f}. "
              "The paper's saving is 1 - the rollouts ratio (its target: a ratio of at most 0.6). "
              f"A task takes at least one rollout, so against these no-saving figures the lowest ratio possible is "
              f"{len(c.tasks)}/{c.alone.rollouts:.1f} = {ratio(c.floor)}.\n")
    return out.getvalue()


def _plots(d: Path, rows, methods, suites, scripted) -> dict[str, str]:
    import matplotlib

    matplotlib.use("Agg")  # headless
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    out = {}
    tag = " (scripted fixtures)" if scripted else ""
    by = group(rows)
    variants = _variants()
    # Success against rollouts allowed is a plot of the CLIMB loop's variants.
    climb_methods = [m for m in methods if m in variants and variants[m].method == "climb"]
    if climb_methods:
        fig, axes = plt.subplots(1, len(suites), figsize=(4.5 * len(suites), 3.6), squeeze=False)
        markers = iter("osD^v")
        for ax, s in zip(axes[0], suites):
            for m in climb_methods:
                cell = by.get((m, s), [])
                if not cell:
                    continue
                allowed = range(1, variants[m].max_rollouts + 1)
                # One rollout allowed is a single point: a marker of its own keeps it visible.
                ax.plot(list(allowed), [100 * success_within(cell, r) for r in allowed], marker=next(markers, "o"),
                        markersize=9 if variants[m].max_rollouts == 1 else 6, label=m)
            ax.set_title(f"{s}{tag}", fontsize=9)
            ax.set_xlabel("rollouts allowed")
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
            ax.set_ylabel("success (%)")
            ax.set_ylim(-5, 105)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(d / "success_vs_rollouts.png", dpi=110)
        plt.close(fig)
        out["success_vs_rollouts"] = str(d / "success_vs_rollouts.png")
    pairs = [(s, by.get((CONTINUAL, s)), by.get((NO_SAVING, s))) for s in suites]
    pairs = [p for p in pairs if p[1] or p[2]]
    if pairs and any(p[1] for p in pairs):
        fig, axes = plt.subplots(1, len(pairs), figsize=(4.5 * len(pairs), 3.6), squeeze=False)
        for ax, (s, cont, base) in zip(axes[0], pairs):
            for label, cell in (("continual (model kept)", cont), ("no saving (few-shot)", base)):
                if cell:
                    xs, ys = zip(*cumulative_rollouts(cell)) if cumulative_rollouts(cell) else ((), ())
                    ax.plot(xs, ys, marker="o", label=label)
            ax.set_title(f"{s}: cumulative rollouts{tag}", fontsize=9)
            ax.set_xlabel("task in sequence")
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
            ax.set_ylabel("cumulative rollouts")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(d / "continual.png", dpi=110)
        plt.close(fig)
        out["continual"] = str(d / "continual.png")
    figure = _generalization(d, by, suites, tag)
    if figure:
        out["generalization"] = figure
    return out


def _store_entries(d: Path, rows) -> dict[int, list[tuple[str, str]]]:
    """For each repeat of a continual cell: (task, predicate) where each predicate first
    entered the world model, read from the sweep's stores."""
    from climb_core.evaluation.metrics import predicate_entries
    from climb_core.store.model_store import ModelStore

    out: dict[int, list[tuple[str, str]]] = {}
    for repeat in sorted({r.repeat for r in rows}):
        # A unit's store is stores/<method>/<suite>/<fingerprint, or "-">/r<repeat>.
        wanted = {r.fingerprint or "-" for r in rows if r.repeat == repeat}
        for path in sorted((d / "stores" / rows[0].method).glob(f"*/*/r{repeat}")):
            if path.parent.name not in wanted:
                continue
            store = ModelStore(path)
            if store.exists():
                versions = [(v.task, [p.name for p in store.load(v.version).predicates]) for v in store.versions()]
                out[repeat] = predicate_entries(versions)
    return out


def _generalization(d: Path, by, suites, tag: str) -> str | None:
    """The paper's generalization figure: tasks solved over the iterations of continual
    sweeps (repeat after repeat), with the iteration at which each predicate entered the
    world model marked (the "enabling predicates")."""
    import matplotlib.pyplot as plt

    from climb_core.evaluation.metrics import iterations

    cells = [(s, by.get((CONTINUAL, s))) for s in suites]
    cells = [(s, c) for s, c in cells if c]
    if not cells:
        return None
    fig, axes = plt.subplots(len(cells), 1, figsize=(9, 3.4 * len(cells)), squeeze=False)
    for ax, (s, cell) in zip(axes[:, 0], cells):
        seq = iterations(cell)
        xs = list(range(1, len(seq) + 1))
        solved, total = [], 0
        for r in seq:
            total += bool(r.success)
            solved.append(total)
        ax.step(xs, solved, where="mid", label="tasks solved (cumulative)")
        failed = [(x, y) for x, y, r in zip(xs, solved, seq) if not r.success]
        if failed:
            ax.scatter(*zip(*failed), marker="x", color="red", zorder=3, label="failed")
        at = {(r.repeat, r.task): x for x, r in zip(xs, seq)}
        entered: dict[int, list[str]] = {}
        for repeat, entries in _store_entries(d, cell).items():
            for task, predicate in entries:
                if (repeat, task) in at:
                    entered.setdefault(at[(repeat, task)], []).append(predicate)
        for i, (x, names) in enumerate(sorted(entered.items())):
            ax.axvline(x, color="grey", alpha=0.35, linestyle="--", label=None if i else "predicates entered the model")
            ax.annotate(", ".join(names), (x, 0.02), xycoords=("data", "axes fraction"), xytext=(3, 0),
                        textcoords="offset points", rotation=90, fontsize=6, color="dimgrey", va="bottom")
        ax.set_title(f"{s}: continual learning over {len(seq)} iterations{tag}", fontsize=9)
        ax.set_xlabel("iteration (repeat after repeat, tasks in curriculum order)")
        ax.set_ylabel("tasks solved")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    path = d / "generalization.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)
