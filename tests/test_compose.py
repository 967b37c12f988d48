"""compose end to end: known-domain runs of the logical suites through the real CLI,
planners and validator, and the run directory they leave."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import climb_core
from climb_core.errors import SpecError

REPO = Path(__file__).resolve().parents[1]


def cli(*args, cwd=REPO):
    return subprocess.run([sys.executable, "-c", "from climb_core.cli.main import main; main()", *args],
                          capture_output=True, text=True, cwd=cwd, timeout=600)


def results(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "results.jsonl").read_text().splitlines()]


def test_blocksworld_known_solves_all_twenty_tasks_and_reports_each(tmp_path):
    proc = cli("compose", "specs/blocksworld-known.yaml", "--run-dir", str(tmp_path / "run"))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "20/20 tasks solved" in proc.stdout
    for i in range(1, 21):
        assert f"p{i:02d}: solved" in proc.stdout
    rows = results(tmp_path / "run")
    assert len(rows) == 20 and all(r["success"] for r in rows)
    assert all(r["plan"]["actions"] and r["reason"] == "goal reached" for r in rows)
    events = [json.loads(line)["event"] for line in (tmp_path / "run" / "run.jsonl").read_text().splitlines()]
    assert events[0] == "run_started" and events[-1] == "run_finished"
    assert events.count("task_finished") == 20


@pytest.mark.parametrize("suite,planner", [("grippers", "fast-downward"), ("heavy", "fast-downward"),
                                           ("grippers", "pyperplan"), ("heavy", "pyperplan"), ("blocksworld", "pyperplan")])
def test_each_suite_with_either_planner(tmp_path, suite, planner):
    tasks = ["--task", "p01", "--task", "p10", "--task", "p20"]
    proc = cli("compose", f"specs/{suite}-known.yaml", "--set", f"planner.backend={planner}", *tasks,
               "--run-dir", str(tmp_path / "run"), "-q")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "3/3 tasks solved" in proc.stdout
    rows = results(tmp_path / "run")
    assert [r["task_id"] for r in rows] == ["p01", "p10", "p20"]


def test_compose_from_python_and_the_components_are_reachable(tmp_path):
    system = climb_core.compose(REPO / "specs" / "heavy-known.yaml", overrides={"tasks": "[p02]"})
    task = system.tasks()[0]
    result = system.planner.solve(system.known_domain(), task.problem_pddl)
    assert result.solved
    run = system.run(run_dir=str(tmp_path / "run"), log=False)
    assert run.solved == 1 and not (tmp_path / "run" / "run.jsonl").exists()


def test_a_failed_task_makes_compose_exit_1_and_says_why(tmp_path):
    spec = tmp_path / "spec.yaml"
    spec.write_text(
        "suite: {backend: blocksworld, count: 20}\nenvironment: logical\ndomain: ground-truth\n"
        "planner: {backend: fast-downward, timeout_s: 0.001}\ntasks: [p20]\n"
    )
    proc = cli("compose", str(spec), "--run-dir", str(tmp_path / "run"))
    assert proc.returncode == 1
    assert "p20: failed" in proc.stdout and "timeout" in proc.stdout


def test_spec_errors_reach_the_cli_as_a_message_with_path_and_line(tmp_path):
    spec = tmp_path / "spec.yaml"
    spec.write_text("suite: blocksworld\nenvironment: logical\ndomain: ground-truth\nplanner: {backend: fast-downwrd}\n")
    proc = cli("compose", str(spec))
    assert proc.returncode == 2
    assert f"{spec}:4: planner.backend" in proc.stderr and 'did you mean "fast-downward"' in proc.stderr
    assert "Traceback" not in proc.stderr
    spec.write_text("suite: blocksworld\nenvironment: logical\ndomain: ground-truth\nplanner: {backend: pyperplan, timeout_s: [1]}\n")
    proc = cli("compose", str(spec))
    assert proc.returncode == 2 and "planner.timeout_s: expected a number" in proc.stderr


def test_bad_cli_arguments_get_clear_errors(tmp_path):
    proc = cli("compose", "no/such/spec.yaml")
    assert proc.returncode == 2 and "no spec file" in proc.stderr
    proc = cli("compose", "specs/blocksworld-known.yaml", "--set", "planner.backend")
    assert proc.returncode == 2 and "KEY=VALUE" in proc.stderr
    proc = cli("compose", "specs/blocksworld-known.yaml", "--task", "p99")
    assert proc.returncode == 2 and "no task 'p99'" in proc.stderr


@pytest.mark.parametrize("spec", ["blocksworld", "blocksworld-pp", "blocksworld-pp-apriltag", "mujoco-ur"])
def test_missing_model_key_stops_at_once_saying_what_to_set(tmp_path, spec):
    # The real-model specs, logical and physical: no world is built before the key is missing.
    env = {k: v for k, v in os.environ.items() if not k.endswith("_API_KEY")}
    proc = subprocess.run([sys.executable, "-c", "from climb_core.cli.main import main; main()", "compose", f"specs/{spec}.yaml"],
                          capture_output=True, text=True, cwd=REPO, timeout=120, env=env)
    assert proc.returncode == 2
    assert "OPENAI_API_KEY" in proc.stderr and f"specs/{spec}.yaml" in proc.stderr and "Traceback" not in proc.stderr


def test_known_domain_needs_a_problem(tmp_path):
    with pytest.raises(SpecError, match="needs the domain"):
        climb_core.load_spec({"suite": "blocksworld", "environment": "logical", "method": "known-domain"})
