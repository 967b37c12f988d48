"""What the CLIMB loop costs beyond planning and acting, and how fast grounding functions run.

(a) Loop overhead, offline. Runs specs/demo-offline.yaml (the CLIMB loop on p01-p03 of
    the blocksworld suite; model replies come from the demo's replay cassette,
    specs/fixtures/demo-offline.jsonl, so there is no model latency), composed with
    ``run_dir`` in a temporary folder and the run log on, as ``climb-cli compose`` runs. For each task it reads
    ``TaskResult.time_s`` (the task's wall time) and ``TaskResult.timings`` (planning,
    execution, perception, llm). The loop does not time validation nor the world's
    reset and goal check, so the script measures those by wrapping the composed
    system's validator and environment in timing proxies (``system.validator``,
    ``system.environment``, and for a cross-check ``system.planner``; benchmark code,
    not product code). Then

        contained = planning + execution + reset/goal check + perception
        other     = wall - contained - validation - llm      (the loop's own work)
        ratio     = wall / contained

    Each repeat composes afresh (a replay backend may be consumed by a run); a first
    run is a discarded warm-up (imports, first Fast Downward process). Per repeat the
    ratio of sums over the tasks is taken; the median over ``--repeats`` is reported,
    with the run log's event counts as a cross-check of the rollouts.

    Target: wall / contained <= 1.5 per rollout (over the whole run).

(b) Grounding evaluation in the sandbox. Five grounding functions (on, ontable, clear,
    holding, handempty) written as Python source over a continuous state of 10 blocks
    (position and size each, plus the gripper) are evaluated over every object tuple
    (100 + 4 x 10 + 1 calls) in one ``GroundingSandbox.evaluate`` call. Prints the first
    call (starts the worker process and checks the sources) and the median of 20 later
    evaluations, each on a different random arrangement, in ms, and checks the values
    against the arrangement.

    Target: median < 50 ms after the first state.

Run (from the repository root, in the dev venv)::

    python benchmarks/loop_overhead.py            # full: 3 repeats, about 15-25 s
    python benchmarks/loop_overhead.py --quick    # 1 repeat, 10 evaluations (CI smoke run)
    python benchmarks/loop_overhead.py --part a   # only (a); --part b only (b)

Exit status is 0 whenever the measurements ran; a missed target is printed, not failed.
"""

from __future__ import annotations

import argparse
import collections
import itertools
import json
import os
import random
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import climb_core

ROOT = Path(__file__).resolve().parent.parent
SPEC = ROOT / "specs" / "demo-offline.yaml"
LOOP_TARGET = 1.5
GROUNDING_TARGET_MS = 50.0


def log(message: str = "") -> None:
    print(message, flush=True)


# --------------------------------------------------------------------------- (a)


class Timed:
    """A proxy that forwards everything to ``inner`` and adds up the wall time of the
    named methods in ``totals[name]``."""

    def __init__(self, inner, methods, totals: collections.Counter) -> None:
        self._inner = inner
        for name in methods:
            self.__dict__[name] = self._wrap(getattr(inner, name), name, totals)

    @staticmethod
    def _wrap(fn, name, totals):
        def timed(*args, **kwargs):
            start = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                totals[name] += time.perf_counter() - start

        return timed

    def __getattr__(self, name):
        return getattr(self._inner, name)


class PerTask:
    """An observer that snapshots the proxies' totals at each task's start and end."""

    def __init__(self, totals: collections.Counter) -> None:
        self.totals = totals
        self.per_task: dict[str, collections.Counter] = {}
        self._at_start = collections.Counter()

    @climb_core.hookimpl
    def task_started(self, run, task, index):
        self._at_start = collections.Counter(self.totals)

    @climb_core.hookimpl
    def task_finished(self, run, task, result):
        diff = collections.Counter(self.totals)
        diff.subtract(self._at_start)
        self.per_task[task.id] = diff


def one_run(run_dir: str):
    """Compose the demo afresh, instrument it, run it; the per-task rows and the log's counts."""
    system = climb_core.compose(str(SPEC), overrides={"run_dir": run_dir})
    totals: collections.Counter = collections.Counter()
    env_methods = [m for m in ("reset", "goal_reached", "objects", "execute", "observe") if hasattr(system.environment, m)]
    system.environment = Timed(system.environment, env_methods, totals)
    system.validator = Timed(system.validator, ["validate"], totals)
    system.planner = Timed(system.planner, ["solve"], totals)
    observer = PerTask(totals)
    system.host.register_observer(observer)
    try:
        run = system.run(run_dir=run_dir, log=True)
    finally:
        system.host.unregister_observer(observer)
        system.close()
    rows = []
    for r in run.results:
        t = r.timings
        m = observer.per_task.get(r.task_id, collections.Counter())
        planning = t.get("planning", 0.0)
        execution = t.get("execution", 0.0)  # execute + observe, timed by execute_plan
        world_extra = m["reset"] + m["goal_reached"] + m["objects"]  # not in TaskResult.timings
        perception = t.get("perception", 0.0)
        contained = planning + execution + world_extra + perception
        validation = m["validate"]
        llm = t.get("llm", 0.0)
        rows.append({
            "task": r.task_id, "success": r.success, "rollouts": r.rollouts, "steps": len(r.steps), "calls": r.llm_calls,
            "wall": r.time_s, "planning": planning, "solve_proxy": m["solve"], "execution": execution,
            "world_extra": world_extra, "perception": perception, "contained": contained, "validation": validation,
            "llm": llm, "other": r.time_s - contained - validation - llm, "reason": r.reason,
        })
    events = collections.Counter()
    plan_times = 0.0
    log_path = Path(run_dir, "run.jsonl")
    if log_path.exists():
        for line in log_path.read_text().splitlines():
            event = json.loads(line)
            events[event["event"]] += 1
            if event["event"] == "plan_found":
                plan_times += float(event.get("result", {}).get("time_s", 0.0))
    return rows, events, plan_times


def part_a(quick: bool, repeats: int) -> None:
    log("== (a) CLIMB loop overhead, offline (replay backend, the demo cassette) ==")
    scratch = Path(tempfile.mkdtemp(prefix="climb-bench-loop-"))
    try:
        log("warm-up run (imports, first planner process) ...")
        start = time.perf_counter()
        rows, _, _ = one_run(str(scratch / "warmup"))
        log(f"warm-up took {time.perf_counter() - start:.2f} s; tasks solved: "
            f"{sum(r['success'] for r in rows)}/{len(rows)}")
        runs = []
        for i in range(repeats):
            start = time.perf_counter()
            rows, events, plan_times = one_run(str(scratch / f"run{i + 1}"))
            runs.append((rows, events, plan_times))
            wall = sum(r["wall"] for r in rows)
            contained = sum(r["contained"] for r in rows)
            log(f"repeat {i + 1}/{repeats}: {time.perf_counter() - start:.2f} s including compose; "
                f"tasks {wall:.3f} s, contained {contained:.3f} s, ratio {wall / contained:.2f}")
        log()

        # The repeat with the median ratio is shown in full.
        ratios = [sum(r["wall"] for r in rows) / sum(r["contained"] for r in rows) for rows, _, _ in runs]
        order = sorted(range(len(runs)), key=lambda i: ratios[i])
        shown = order[len(order) // 2]
        rows, events, plan_times = runs[shown]
        log(f"per task (repeat {shown + 1}, the median one), seconds:")
        header = (f"{'task':<5}{'ok':>3}{'roll':>5}{'steps':>6}{'calls':>6}{'wall':>8}{'plan':>8}{'exec':>8}"
                  f"{'reset+':>8}{'contain':>9}{'valid':>8}{'llm':>8}{'other':>8}{'ratio':>7}")
        log(header)
        log("-" * len(header))
        for r in rows:
            log(f"{r['task']:<5}{'y' if r['success'] else 'n':>3}{r['rollouts']:>5}{r['steps']:>6}{r['calls']:>6}"
                f"{r['wall']:>8.3f}{r['planning']:>8.3f}{r['execution']:>8.3f}{r['world_extra']:>8.3f}"
                f"{r['contained']:>9.3f}{r['validation']:>8.3f}{r['llm']:>8.4f}{r['other']:>8.3f}"
                f"{r['wall'] / r['contained']:>7.2f}")
        sums = {k: sum(r[k] for r in rows) for k in ("wall", "planning", "execution", "world_extra", "contained",
                                                       "validation", "llm", "other", "solve_proxy")}
        rollouts = sum(r["rollouts"] for r in rows)
        log("-" * len(header))
        log(f"{'all':<5}{'':>3}{rollouts:>5}{sum(r['steps'] for r in rows):>6}{sum(r['calls'] for r in rows):>6}"
            f"{sums['wall']:>8.3f}{sums['planning']:>8.3f}{sums['execution']:>8.3f}{sums['world_extra']:>8.3f}"
            f"{sums['contained']:>9.3f}{sums['validation']:>8.3f}{sums['llm']:>8.4f}{sums['other']:>8.3f}"
            f"{sums['wall'] / sums['contained']:>7.2f}")
        log("plan/exec/llm: TaskResult.timings; reset+: the world's reset, objects and goal check; valid: the "
            "validator (reset+ and valid measured by wrapping the composed system's components)")
        log(f"cross-checks: planner.solve wall {sums['solve_proxy']:.3f} s vs timings planning {sums['planning']:.3f} s; "
            f"run.jsonl: {sum(events.values())} events, {events['plan_found']} plan_found (rollouts {rollouts}), "
            f"{events['llm_called']} llm_called, planning time in the log {plan_times:.3f} s")
        failed = [r for r in rows if not r["success"]]
        for r in failed:
            log(f"warning: {r['task']} failed: {r['reason']}")
        per_rollout_wall = sums["wall"] / rollouts
        per_rollout_contained = sums["contained"] / rollouts
        log()
        log(f"per rollout: loop wall {per_rollout_wall:.3f} s, of which planner + environment {per_rollout_contained:.3f} s, "
            f"validation {sums['validation'] / rollouts:.3f} s, llm (replay) {sums['llm'] / rollouts:.4f} s, "
            f"loop's own work {sums['other'] / rollouts:.3f} s")
        median_ratio = statistics.median(ratios)
        verdict = "met" if median_ratio <= LOOP_TARGET else "NOT met"
        log(f"ratio loop wall / (planner + environment), median of {len(ratios)} repeats "
            f"({', '.join(f'{x:.2f}' for x in ratios)}): {median_ratio:.2f}   (target <= {LOOP_TARGET}: {verdict})")
        log()
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


# --------------------------------------------------------------------------- (b)

ON = """
import numpy as np

def on(state, a, b):
    pa = np.array(state[a]["position"])
    pb = np.array(state[b]["position"])
    above = abs(pa[2] - pb[2] - (state[a]["size"][2] + state[b]["size"][2]) / 2) < 0.01
    return bool(above and np.hypot(*(pa - pb)[:2]) < 0.02)
"""
ONTABLE = """
import math

def ontable(state, a):
    return math.isclose(state[a]["position"][2], state[a]["size"][2] / 2, abs_tol=0.005)
"""
CLEAR = """
from math import hypot

def clear(state, a):
    pa = state[a]["position"]
    for name, obj in state.items():
        if name == a or name == "gripper":
            continue
        pb = obj["position"]
        if hypot(pb[0] - pa[0], pb[1] - pa[1]) < 0.02 and 0 < pb[2] - pa[2] < 0.06:
            return False
    return state["gripper"]["holding"] != a
"""
HOLDING = """
def holding(state, a):
    return state["gripper"]["holding"] == a
"""
HANDEMPTY = """
def handempty(state):
    return state["gripper"]["holding"] is None
"""
FUNCTIONS = {"on": ON, "ontable": ONTABLE, "clear": CLEAR, "holding": HOLDING, "handempty": HANDEMPTY}
SIZE = 0.05


def random_state(rng: random.Random, blocks: list[str]):
    """A random arrangement of ``blocks`` (5 cm cubes) in towers, maybe one held; the
    continuous state and the atoms that hold in it."""
    order = blocks[:]
    rng.shuffle(order)
    held = order.pop() if rng.random() < 0.5 else None
    towers: list[list[str]] = []
    for b in order:
        if not towers or rng.random() < 0.4:
            towers.append([b])
        else:
            rng.choice(towers).append(b)
    state: dict = {}
    atoms: set = set()
    for x, tower in enumerate(towers):
        for level, b in enumerate(tower):
            jitter = rng.uniform(-0.003, 0.003)
            state[b] = {"position": [0.12 * x + jitter, 0.0, SIZE / 2 + level * SIZE], "size": [SIZE] * 3}
            atoms.add(("ontable", (b,)) if level == 0 else ("on", (b, tower[level - 1])))
        atoms.add(("clear", (tower[-1],)))
    if held is not None:
        state[held] = {"position": [0.5, 0.3, 0.4], "size": [SIZE] * 3}
        atoms.add(("holding", (held,)))
    else:
        atoms.add(("handempty", ()))
    state["gripper"] = {"position": [0.5, 0.3, 0.45], "holding": held}
    return state, atoms


def part_b(quick: bool, evaluations: int) -> None:
    from climb_core.sandbox import GroundingSandbox

    log("== (b) grounding evaluation in the sandbox: 5 functions over a 10-block state ==")
    blocks = [f"b{i}" for i in range(1, 11)]
    calls = {
        "on": list(itertools.permutations(blocks, 2)) + [(b, b) for b in blocks],
        "ontable": [(b,) for b in blocks],
        "clear": [(b,) for b in blocks],
        "holding": [(b,) for b in blocks],
        "handempty": [()],
    }
    n_calls = sum(len(v) for v in calls.values())
    rng = random.Random(0)
    states = [random_state(rng, blocks) for _ in range(evaluations + 1)]
    wrong = 0
    sandbox = GroundingSandbox(timeout_s=5.0, memory_mb=256)
    try:
        start = time.perf_counter()
        first = sandbox.evaluate(FUNCTIONS, states[0][0], calls)
        first_ms = (time.perf_counter() - start) * 1000
        if not first.ok:
            log(f"warning: the first evaluation reported errors: {first.errors}")
        log(f"first call (worker start, static check, evaluation of {n_calls} calls): {first_ms:.1f} ms")
        times = []
        for i, (state, atoms) in enumerate(states[1:]):
            start = time.perf_counter()
            ev = sandbox.evaluate(FUNCTIONS, state, calls)
            times.append((time.perf_counter() - start) * 1000)
            if not ev.ok or ev.true_atoms() != atoms:
                wrong += 1
        pid = sandbox.worker_pid
    finally:
        sandbox.close()
    median_ms = statistics.median(times)
    log(f"later full-state evaluations ({len(times)}, each a different arrangement; worker pid {pid}): "
        f"median {median_ms:.2f} ms, min {min(times):.2f}, max {max(times):.2f}")
    log(f"values checked against the arrangements: {len(times) - wrong}/{len(times)} right")
    log(f"first call / median: {first_ms / median_ms:.0f}x")
    verdict = "met" if median_ms < GROUNDING_TARGET_MS else "NOT met"
    log(f"median after the first state: {median_ms:.2f} ms   (target < {GROUNDING_TARGET_MS:g} ms: {verdict})")
    log()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="1 repeat of the demo, 10 evaluations (CI smoke run)")
    parser.add_argument("--part", choices=("a", "b", "both"), default="both")
    parser.add_argument("--repeats", type=int, default=None, help="runs of the demo in (a) (default 3, quick 1)")
    parser.add_argument("--evaluations", type=int, default=None, help="later evaluations in (b) (default 20, quick 10)")
    args = parser.parse_args(argv)
    # Fast Downward's driver writes its output.sas into the current folder and deletes it
    # after the search: two planner runs in one folder (a test suite running beside this
    # script) clobber each other's file and come back "unsolvable". Work in a folder of our own.
    workdir = tempfile.mkdtemp(prefix="climb-bench-cwd-")
    os.chdir(workdir)
    start = time.perf_counter()
    log(f"loop_overhead: {'quick' if args.quick else 'full'} mode, {os.cpu_count()} CPUs, Python {sys.version.split()[0]}")
    log()
    if args.part in ("a", "both"):
        part_a(args.quick, args.repeats or (1 if args.quick else 3))
    if args.part in ("b", "both"):
        part_b(args.quick, args.evaluations or (10 if args.quick else 20))
    log(f"total {time.perf_counter() - start:.1f} s")
    os.chdir(ROOT)
    shutil.rmtree(workdir, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
