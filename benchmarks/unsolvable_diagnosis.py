"""What explaining an unsolvable problem costs, beside the planner that proved it unsolvable.

When Fast Downward proves a problem unsolvable, the CLIMB loop runs
``climb_core.pddl.diagnosis.diagnose_unsolvable`` (grounding and relaxed reachability in
Python) before plan repair. For blocksworld problems of growing size, made unsolvable
the way models do it (stacking needs ``(reachable ?underob)``, which the initial state
lacks and no action adds), this times side by side in one run:

* planner: ``solve_with_unified_planning("fast-downward", ...)``, as the planner plugin
  calls it (parse, translate, search);
* diagnosis: ``diagnose_unsolvable(domain, problem)`` on the same text, the problem-parse
  cache cleared first so that it parses afresh.

Each is run ``--repeats`` times and the median kept. Prints blocks, grounded actions,
planner s, diagnosis s and diagnosis / planner. The largest size is past the grounding
cap: its diagnosis is the "not analysed" line, and its time is what refusing costs.
Target: diagnosis / planner <= 1 on every analysed size (it should not double the cost
of a failed rollout, which also costs a model call).

Run (from the repository root, in the dev venv)::

    python benchmarks/unsolvable_diagnosis.py           # about half a minute on 2 cores
    python benchmarks/unsolvable_diagnosis.py --quick   # smoke run for CI: a few seconds

Exit status is 0 whenever the measurements ran; a missed target is printed, not failed.
"""

from __future__ import annotations

import argparse
import statistics
import time

SIZES = (5, 10, 20, 40, 60, 80)
QUICK_SIZES = (5, 10, 80)
TARGET = 1.0

DOMAIN = """(define (domain blocks)
  (:requirements :strips :typing)
  (:types block)
  (:predicates (on ?x - block ?y - block) (ontable ?x - block) (clear ?x - block)
               (holding ?x - block) (handempty) (reachable ?x - block))
  (:action pickup :parameters (?ob - block)
    :precondition (and (ontable ?ob) (clear ?ob) (handempty))
    :effect (and (holding ?ob) (not (ontable ?ob)) (not (clear ?ob)) (not (handempty))))
  (:action putdown :parameters (?ob - block)
    :precondition (holding ?ob)
    :effect (and (ontable ?ob) (clear ?ob) (handempty) (not (holding ?ob))))
  (:action stack :parameters (?ob - block ?underob - block)
    :precondition (and (holding ?ob) (clear ?underob) (reachable ?underob))
    :effect (and (on ?ob ?underob) (clear ?ob) (handempty) (not (holding ?ob)) (not (clear ?underob))))
  (:action unstack :parameters (?ob - block ?underob - block)
    :precondition (and (on ?ob ?underob) (clear ?ob) (handempty))
    :effect (and (holding ?ob) (clear ?underob) (not (on ?ob ?underob)) (not (clear ?ob)) (not (handempty)))))"""


def problem(blocks: int) -> str:
    """All blocks on the table; the goal is a tower of all of them."""
    names = " ".join(f"b{i}" for i in range(1, blocks + 1))
    init = " ".join(f"(ontable b{i}) (clear b{i})" for i in range(1, blocks + 1))
    goal = " ".join(f"(on b{i} b{i + 1})" for i in range(1, blocks))
    return f"(define (problem tower) (:domain blocks) (:objects {names} - block) (:init {init} (handempty)) (:goal (and {goal})))"


def median_time(fn, repeats: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times), out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="three sizes, one repeat (CI smoke run)")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    from climb_core.pddl.diagnosis import diagnose_unsolvable
    from climb_core.pddl.parsing import parse_problem
    from climb_core.pddl.planning import solve_with_unified_planning
    from climb_core.types import PlanStatus

    sizes, repeats = (QUICK_SIZES, 1) if args.quick else (SIZES, args.repeats)
    solve_with_unified_planning("fast-downward", DOMAIN, problem(3), 60, planner_name="fast-downward")  # warm up
    print(f"{'blocks':>6} {'ground':>7} {'planner s':>10} {'diagnosis s':>12} {'ratio':>6}  diagnosis")
    missed = []
    for n in sizes:
        text = problem(n)
        planned, result = median_time(
            lambda: solve_with_unified_planning("fast-downward", DOMAIN, text, 60, planner_name="fast-downward"), repeats)

        def diagnose():
            parse_problem.cache_clear()
            return diagnose_unsolvable(DOMAIN, text)

        diagnosed, found = median_time(diagnose, repeats)
        status = result.status.value if result.status is not PlanStatus.UNSOLVABLE else ""
        ratio = diagnosed / planned
        if found is not None and not found.skipped and ratio > TARGET:
            missed.append(n)
        summary = "none" if found is None else found.text().splitlines()[0][len("Why, ignoring delete effects: "):]
        print(f"{n:>6} {2 * n * n + 2 * n:>7} {planned:>10.3f} {diagnosed:>12.3f} {ratio:>6.2f}  {status}{summary[:70]}")
    print("target diagnosis / planner <= %.1f on analysed sizes: %s" % (TARGET, f"missed at {missed}" if missed else "met"))


if __name__ == "__main__":
    main()
