"""What planning through CLIMB costs beyond the planner, and Fast Downward against pyperplan.

(a) Pipeline overhead, known-domain mode. For each task of the default blocksworld
    suite (specs/blocksworld-known.yaml: 20 tasks, 3 to 12 blocks) it times

    * pipeline: ``system.run(task_ids=[id], log=False)`` on a system composed once from
      the spec: reset the logical world, plan with Fast Downward, validate the plan,
      execute it step by step, check the goal;
    * bare: unified-planning alone on the same PDDL text:
      ``PDDLReader().parse_problem_string(domain, problem)`` then
      ``OneshotPlanner(name="fast-downward").solve(problem, timeout=60)`` (the parse is
      in the bare time because the pipeline parses too).

    Both are warmed up first (imports, the first Fast Downward process). Each task is
    measured ``--repeats`` times per side, alternating which goes first, and the median is kept
    (a bare solve that returns no plan is retried and reported). Before
    every pipeline measurement the problem-parse cache (``climb_core.pddl.parsing.parse_problem``)
    is cleared, so the pipeline parses the task afresh as the bare side does (the
    domain-only parse stays cached, as it does across the tasks of a real run).
    Prints task, blocks, pipeline s, bare s, ratio, then the median ratio.

    Target: median pipeline / bare <= 1.3.

(b) Fast Downward against pyperplan through CLIMB's planner components
    (``climb_fast_downward.plugin.FastDownwardPlanner``,
    ``climb_pyperplan.plugin.PyperplanPlanner``, defaults: lama-first, and gbf with
    h_add in a child process) on random blocksworld problems of 5, 10, 15, 20, 30 and 40
    blocks (``BlocksworldSuite(count=1, seed=n, min_blocks=n, max_blocks=n)``), each with a
    time limit (``--timeout``, default 60 s). A solve that hits the limit prints
    ``timeout``; once a planner times out, the larger sizes are not tried for it (they
    print ``skipped``). Solves quicker than 2 s are repeated (``--repeats``) and the
    median kept. Prints the time per size and pyperplan / FD. No target: this is for
    choosing a planner.

Run (from the repository root, in the dev venv)::

    python benchmarks/planning_overhead.py            # full: about 2 minutes on 2 cores
    python benchmarks/planning_overhead.py --quick    # smoke run for CI: well under a minute
    python benchmarks/planning_overhead.py --part a   # only (a); --part b only (b)

Exit status is 0 whenever the measurements ran; a missed target is printed, not failed.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import sys
import tempfile
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SPEC = ROOT / "specs" / "blocksworld-known.yaml"
TARGET_RATIO = 1.3
SIZES = (5, 10, 15, 20, 30, 40)
QUICK_SIZES = (5, 10, 15)


def log(message: str = "") -> None:
    print(message, flush=True)


def blocks_of(problem: str) -> int:
    """How many blocks a blocksworld problem declares."""
    import re

    match = re.search(r"\(:objects([^)]*)- block\)", problem)
    return len(match.group(1).split()) if match else 0


# --------------------------------------------------------------------------- (a)


def bare_solve(domain: str, problem_text: str, timeout_s: float):
    """unified-planning alone: parse, then one Fast Downward solve."""
    from unified_planning.io import PDDLReader
    from unified_planning.shortcuts import OneshotPlanner

    problem = PDDLReader().parse_problem_string(domain, problem_text)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with OneshotPlanner(name="fast-downward") as planner:
            result = planner.solve(problem, timeout=timeout_s)
    return result


def part_a(quick: bool, repeats: int) -> float | None:
    import climb_core
    import climb_core.pddl.parsing
    from unified_planning.shortcuts import get_environment

    get_environment().credits_stream = None  # UP's credits on every engine use; the framework does the same

    log("== (a) known-domain pipeline vs bare unified-planning + Fast Downward ==")
    t0 = time.perf_counter()
    scratch = tempfile.mkdtemp(prefix="climb-bench-")  # System.run makes its run directory even with log=False
    system = climb_core.compose(str(SPEC))
    tasks = list(system.tasks())
    domain = system.known_domain()
    timeout_s = float(getattr(system.planner, "timeout_s", 60.0))
    log(f"composed {SPEC.relative_to(ROOT)} in {time.perf_counter() - t0:.2f} s: {len(tasks)} tasks, "
        f"planner {system.spec.components['planner'].backend}, timeout {timeout_s:g} s")
    if quick:
        # A spread over the curriculum: first, two middle, last.
        picks = sorted({0, len(tasks) // 3, 2 * len(tasks) // 3, len(tasks) - 1})
        tasks = [tasks[i] for i in picks]

    log("warming up (imports, first planner process) ...")
    t0 = time.perf_counter()
    for _ in range(2):
        warm = system.run(task_ids=[tasks[0].id], run_dir=scratch, log=False)
        bare_solve(domain, tasks[0].problem_pddl, timeout_s)
    if not warm.results[0].success:
        log(f"warning: the warm-up task failed in the pipeline: {warm.results[0].reason}")
    log(f"warm-up took {time.perf_counter() - t0:.2f} s; measuring {len(tasks)} tasks x {repeats} repeats per side")
    log()

    header = (f"{'task':<6}{'blocks':>7}{'steps':>7}{'pipeline s':>12}{'bare s':>10}{'ratio':>8}"
              f"{'plan':>8}{'valid':>8}{'exec':>8}  notes")
    log(header)
    log("-" * len(header))
    ratios: list[float] = []
    bare_failures: list = []
    tot_pipe = tot_bare = 0.0
    for task in tasks:
        pipe_times, bare_times = [], []
        phases: dict[str, list[float]] = {"planning": [], "validation": [], "execution": []}
        notes = []
        steps = 0
        def measure_pipeline():
            nonlocal steps
            climb_core.pddl.parsing.parse_problem.cache_clear()  # parse the task afresh, like the bare side
            start = time.perf_counter()
            run = system.run(task_ids=[task.id], run_dir=scratch, log=False)
            pipe_times.append(time.perf_counter() - start)
            result = run.results[0]
            steps = len(result.steps)
            for key, values in phases.items():
                values.append(result.timings.get(key, 0.0))
            if not result.success and not any(n.startswith("pipeline") for n in notes):
                notes.append("pipeline failed: " + result.reason[:80])

        def measure_bare():
            for _ in range(3):  # a solve without a plan is not a time to compare: retry it
                start = time.perf_counter()
                bare = bare_solve(domain, task.problem_pddl, timeout_s)
                elapsed = time.perf_counter() - start
                if bare.plan is not None:
                    bare_times.append(elapsed)
                    return
                notes.append(f"bare: no plan ({bare.status.name}) in {elapsed:.2f} s, retried")
                bare_failures.append((task.id, bare))

        for i in range(repeats):  # alternate which side goes first
            for measure in ((measure_pipeline, measure_bare) if i % 2 == 0 else (measure_bare, measure_pipeline)):
                measure()
        if not bare_times:
            log(f"{task.id:<6} bare unified-planning found no plan in {repeats} x 3 tries; skipped")
            continue
        pipe, bare_s = statistics.median(pipe_times), statistics.median(bare_times)
        ratio = pipe / bare_s
        ratios.append(ratio)
        tot_pipe += pipe
        tot_bare += bare_s
        ph = {k: statistics.median(v) for k, v in phases.items()}
        log(f"{task.id:<6}{blocks_of(task.problem_pddl):>7}{steps:>7}{pipe:>12.3f}{bare_s:>10.3f}{ratio:>8.2f}"
            f"{ph['planning']:>8.3f}{ph['validation']:>8.3f}{ph['execution']:>8.3f}  {'; '.join(notes)}")
    log("-" * len(header))
    for task_id, bare in bare_failures:
        out = " | ".join(m.message.strip()[-300:].replace("\n", " / ") for m in bare.log_messages or [] if m.message.strip())
        log(f"bare solve of {task_id} returned {bare.status.name} without a plan; Fast Downward said: {out or '(nothing)'}")
    median_ratio = statistics.median(ratios)
    log(f"sum: pipeline {tot_pipe:.2f} s, bare {tot_bare:.2f} s, ratio of sums {tot_pipe / tot_bare:.2f}")
    log(f"ratio min {min(ratios):.2f}, max {max(ratios):.2f}")
    log("plan / valid / exec: the pipeline's own TaskResult.timings (planning = parse + Fast Downward through "
        "the planner component; exec includes reset)")
    verdict = "met" if median_ratio <= TARGET_RATIO else "NOT met"
    log(f"median ratio pipeline/bare: {median_ratio:.2f}   (target <= {TARGET_RATIO}: {verdict})")
    log()
    system.close()
    shutil.rmtree(scratch, ignore_errors=True)
    return median_ratio


# --------------------------------------------------------------------------- (b)


def part_b(quick: bool, repeats: int, timeout_s: float, sizes: tuple[int, ...]) -> None:
    from climb_fast_downward.plugin import FastDownwardPlanner
    from climb_logical.blocksworld import DOMAIN, BlocksworldSuite
    from climb_pyperplan.plugin import PyperplanPlanner
    from unified_planning.shortcuts import get_environment

    get_environment().credits_stream = None

    log(f"== (b) Fast Downward vs pyperplan through CLIMB's planner components (time limit {timeout_s:g} s) ==")
    planners = {"fast-downward": FastDownwardPlanner(timeout_s=timeout_s), "pyperplan": PyperplanPlanner(timeout_s=timeout_s)}
    problems = {}
    for n in sizes:
        problems[n] = BlocksworldSuite(count=1, seed=n, min_blocks=n, max_blocks=n).tasks()[0].problem_pddl

    log("warming up both planners ...")
    small = problems[sizes[0]]
    for planner in planners.values():
        planner.solve(DOMAIN, small)

    header = f"{'blocks':>6}{'FD s':>10}{'FD len':>8}{'pyperplan s':>13}{'pp len':>8}{'pp/FD':>8}"
    log(header)
    log("-" * len(header))
    gave_up: set[str] = set()
    for n in sizes:
        cells: dict[str, tuple[str, float | None, int | None]] = {}
        for name, planner in planners.items():
            if name in gave_up:
                cells[name] = ("skipped", None, None)
                continue
            times = []
            result = None
            for i in range(repeats):
                result = planner.solve(DOMAIN, problems[n])
                if not result.solved:
                    break
                times.append(result.time_s)
                if result.time_s >= 2.0:  # slow enough that one run says it
                    break
            if result is not None and result.solved:
                t = statistics.median(times)
                cells[name] = (f"{t:.3f}", t, len(result.plan))
            elif result is not None and result.status.value == "timeout":
                cells[name] = ("timeout", None, None)
                gave_up.add(name)
            else:
                cells[name] = (result.status.value if result else "?", None, None)
                log(f"   {name} on {n} blocks: {result.message if result else ''}")
        fd, pp = cells["fast-downward"], cells["pyperplan"]
        ratio = f"{pp[1] / fd[1]:.1f}" if fd[1] and pp[1] else (f">{timeout_s / fd[1]:.0f}" if fd[1] and pp[0] == "timeout" else "-")
        log(f"{n:>6}{fd[0]:>10}{fd[2] if fd[2] is not None else '-':>8}{pp[0]:>13}{pp[2] if pp[2] is not None else '-':>8}{ratio:>8}")
    log("-" * len(header))
    log("FD len / pp len: plan lengths. pp/FD '>k' means pyperplan hit the limit, so the ratio is at least k.")
    log()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="4 tasks, 1 repeat, sizes 5-15 with a 10 s limit (CI smoke run)")
    parser.add_argument("--part", choices=("a", "b", "both"), default="both")
    parser.add_argument("--repeats", type=int, default=None, help="measurements per cell (default 3, quick 1)")
    parser.add_argument("--timeout", type=float, default=None, help="time limit per solve in (b) (default 60 s, quick 10 s)")
    args = parser.parse_args(argv)
    repeats = args.repeats or (1 if args.quick else 3)
    timeout_s = args.timeout or (10.0 if args.quick else 60.0)
    # Fast Downward's driver writes its output.sas into the current folder and deletes it
    # after the search: two planner runs in one folder (a test suite running beside this
    # script) clobber each other's file and come back "unsolvable". Work in a folder of our own.
    workdir = tempfile.mkdtemp(prefix="climb-bench-cwd-")
    os.chdir(workdir)
    start = time.perf_counter()
    log(f"planning_overhead: {'quick' if args.quick else 'full'} mode, {os.cpu_count()} CPUs, Python {sys.version.split()[0]}")
    log()
    if args.part in ("a", "both"):
        part_a(args.quick, repeats)
    if args.part in ("b", "both"):
        part_b(args.quick, repeats, timeout_s, QUICK_SIZES if args.quick else SIZES)
    log(f"total {time.perf_counter() - start:.1f} s")
    os.chdir(ROOT)
    shutil.rmtree(workdir, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
