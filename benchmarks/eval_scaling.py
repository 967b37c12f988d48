"""Evaluation harness: its per-task overhead, the speedup of --jobs 2, and the cache.

Sweeps the 20 default blocksworld tasks with the CLIMB few-shot method, answered by an
oracle backend defined here (a scripted stand-in for a model: it replies with the
ground-truth domain and the task's problem, so every task plans once and succeeds).
Measured side by side in one run:

- serial (--jobs 1) against --jobs 2 wall time; target: jobs 2 at least 1.7x faster on
  this 2-core machine;
- the harness's own time per task (sweep wall time minus the tasks' own time);
- a rerun from the cache (results removed, cache kept); target: zero model calls.

    python benchmarks/eval_scaling.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


class OracleBackend:
    """Answers the domain-generation module with the ground truth (scripted: not a model)."""

    def __init__(self) -> None:
        from climb_logical.blocksworld import BlocksworldSuite

        suite = BlocksworldSuite()
        self.domain = suite.ground_truth_domain
        self.problems = {t.text: t.problem_pddl for t in suite.tasks()}

    def complete(self, request):
        from climb_core.types import LLMResponse, TokenUsage

        prompt = request.messages[-1].content
        task = re.search(r"## The task\n(.*?)\n\n##", prompt, re.DOTALL)
        problem = self.problems.get(task.group(1).strip()) if task else None
        if problem is None:
            return LLMResponse("I do not know this task.", TokenUsage(1, 1), "oracle", "oracle", scripted=True)
        text = f"```pddl\n{self.domain}\n```\n\n```pddl\n{problem}\n```"
        return LLMResponse(text, TokenUsage(len(prompt) // 4, len(text) // 4), "oracle", "oracle", scripted=True)


SPEC = {
    "name": "eval-scaling",
    "suite": {"backend": "blocksworld", "count": 20, "seed": 0},
    "environment": "logical",
    "planner": {"backend": "fast-downward", "timeout_s": 60},
    "llm": {"backend": "benchmarks.eval_scaling:OracleBackend"},
    "method": "climb",
    "tasks": "all",
}


def sweep(spec: str, out: Path, jobs: int, tasks: int) -> tuple[float, list]:
    import climb_core.evaluation.sweep as evaluation
    import climb_core.pddl.parsing as pddl
    from climb_core.evaluation.sweep import read_rows, run_eval

    # Each sweep starts cold: no composed system or parsed PDDL left by the one before
    # (forked workers would inherit them and the comparison would flatter --jobs 2).
    evaluation._SYSTEMS.clear()
    for cached in (pddl.parse_problem, pddl.parse_domain, pddl._simulator):
        cached.cache_clear()

    overrides = {"tasks": json.dumps([f"p{i:02d}" for i in range(1, tasks + 1)])}
    start = time.perf_counter()
    summary = run_eval(spec, methods=["climb-few-shot"], out=str(out), jobs=jobs, overrides=overrides)
    wall = time.perf_counter() - start
    assert not summary.failed, summary.failed
    return wall, read_rows(out / "results.jsonl")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="8 tasks instead of 20 (a smoke run)")
    args = parser.parse_args()
    n = 8 if args.quick else 20
    tmp = Path(tempfile.mkdtemp(prefix="eval-scaling-"))
    spec = tmp / "spec.json"
    spec.write_text(json.dumps(SPEC))  # JSON is YAML
    print(f"eval_scaling: {n} blocksworld tasks, climb-few-shot, oracle replies (scripted), 2 CPUs")
    import climb_core.system.compose  # noqa: F401  warm imports once, as a long-lived harness would
    from climb_core.evaluation.sweep import run_eval  # noqa: F401

    serial_wall, rows = sweep(str(spec), tmp / "serial", 1, n)
    task_time = sum(r.time_s for r in rows)
    print(f"serial : {serial_wall:6.2f} s wall, tasks' own time {task_time:6.2f} s, "
          f"harness overhead {1000 * (serial_wall - task_time) / n:6.1f} ms per task")
    par_wall, prow = sweep(str(spec), tmp / "jobs2", 2, n)
    print(f"jobs 2 : {par_wall:6.2f} s wall, {sum(r.success for r in prow)}/{len(prow)} solved")
    speedup = serial_wall / par_wall
    print(f"speedup of --jobs 2 over serial: {speedup:.2f}x   (target >= 1.7: {'met' if speedup >= 1.7 else 'NOT met'})")

    (tmp / "serial" / "results.jsonl").unlink()
    rerun_wall, rrows = sweep(str(spec), tmp / "serial", 1, n)
    model_calls = sum(r.llm_calls - r.cached_calls for r in rrows)
    print(f"rerun from the cache: {rerun_wall:.2f} s, {sum(r.llm_calls for r in rrows)} calls answered, "
          f"{model_calls} reached the model   (target 0: {'met' if model_calls == 0 else 'NOT met'})")
    same = sorted((r.task, r.success, r.rollouts) for r in rows) == sorted((r.task, r.success, r.rollouts) for r in rrows)
    print(f"rerun results identical to the first run: {same}")
    shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
