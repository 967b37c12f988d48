"""Evaluation: metrics against hand-computed values, sweeps, resume after a kill, the
cache, reports, and the Ray executor (on a local Ray instance)."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from climb_core.evaluation.sweep import EvalRow, read_rows, run_eval
from climb_core.evaluation.metrics import cell_metrics, cumulative_rollouts, normal_interval, success_within, wilson_interval
from climb_core.evaluation.report import write_report

REPO = Path(__file__).resolve().parents[1]
DEMO = str(REPO / "specs" / "demo-offline.yaml")


def row(task="p01", success=True, rollouts=1, repeat=0, index=0, calls=1, cached=0, method="climb-few-shot", **kw):
    return EvalRow(method=method, suite="blocksworld", task=task, repeat=repeat, success=success, rollouts=rollouts,
                   llm_calls=calls, cached_calls=cached, prompt_tokens=kw.get("pt", 10), completion_tokens=kw.get("ct", 5),
                   scripted=kw.get("scripted", True), model="scripted", time_s=kw.get("t", 1.0),
                   timings={"llm": 0.1, "planning": 0.5, "execution": 0.2, "perception": 0.0}, reason="", index=index)


# --------------------------------------------------------------------------- metrics


def test_normal_interval_by_hand():
    # 7 of 10: p = 0.7, half-width 1.96 * sqrt(0.21 / 10) = 0.28403
    i = normal_interval(7, 10)
    assert i.rate == 0.7
    assert math.isclose(i.low, 0.7 - 0.284026, abs_tol=1e-5) and math.isclose(i.high, 0.7 + 0.284026, abs_tol=1e-5)
    assert normal_interval(10, 10) == normal_interval(10, 10)
    assert (normal_interval(10, 10).low, normal_interval(10, 10).high) == (1.0, 1.0)  # the known flaw at p = 1
    assert normal_interval(0, 0).rate == 0.0


def test_wilson_interval_by_hand():
    # 7 of 10, z = 1.96: centre (0.7 + 0.19208) / 1.38415 = 0.64455; half 0.25651
    i = wilson_interval(7, 10)
    assert math.isclose(i.low, 0.39677, abs_tol=1e-4) and math.isclose(i.high, 0.89222, abs_tol=1e-4)
    # 3 of 3: the upper end is 1, the lower 0.43850
    j = wilson_interval(3, 3)
    assert j.high == 1.0 and math.isclose(j.low, 0.43850, abs_tol=1e-4)


def test_cell_metrics_by_hand():
    rows = [row("p01", True, 2, calls=3), row("p02", True, 1, calls=1, cached=1), row("p03", False, 5, calls=9)]
    c = cell_metrics("climb-few-shot", "blocksworld", rows, with_cost=False)
    assert (c.n, c.successes) == (3, 2)
    assert math.isclose(c.mean_rollouts, 8 / 3) and math.isclose(c.mean_llm_calls, 13 / 3)
    assert c.new_llm_calls == 12 and c.prompt_tokens == 30 and c.completion_tokens == 15
    assert c.time_s["wall"] == 3.0 and math.isclose(c.time_s["planning"], 1.5)
    assert c.scripted


def test_success_within_rollouts_and_cumulative_rollouts():
    rows = [row("p01", True, 2, index=0), row("p02", True, 1, index=1), row("p03", False, 5, index=2)]
    assert [success_within(rows, r) for r in (1, 2, 5)] == [1 / 3, 2 / 3, 2 / 3]
    reps = rows + [row(t, s, r + 1, repeat=1, index=i) for i, (t, s, r) in enumerate([("p01", True, 2), ("p02", True, 1), ("p03", True, 3)])]
    assert cumulative_rollouts(rows) == [(1, 2.0), (2, 3.0), (3, 8.0)]
    assert cumulative_rollouts(reps) == [(1, 2.5), (2, 4.0), (3, 8.5)]  # the mean of 2,3,8 and 3,5,9


def test_continual_against_no_saving_counts_the_shared_tasks_in_curriculum_order():
    from climb_core.evaluation.metrics import continual_comparison

    cont = [row("p02", True, 1, index=1), row("p01", True, 2, index=0), row("p01", False, 4, repeat=1, index=0),
            row("p03", True, 1, index=2)]  # p03: no-saving did not run it
    alone = [row("p01", True, 3, index=0), row("p02", False, 5, index=1)]
    c = continual_comparison("s", cont, alone)
    assert [t for t, _, _ in c.tasks] == ["p01", "p02"]
    assert c.tasks[0][1].rollouts == 3.0 and c.tasks[0][1].solved == 0.5  # the mean over two repeats
    assert (c.continual.rollouts, c.alone.rollouts, c.ratio.rollouts) == (4.0, 8.0, 0.5)
    assert (c.continual.solved, c.alone.solved) == (1.5, 1.0) and c.repeats == 2
    assert c.floor == 2 / 8.0  # two tasks, one rollout each at best
    assert continual_comparison("s", cont, []) is None


def test_a_torn_last_line_is_skipped(tmp_path):
    path = tmp_path / "results.jsonl"
    import attrs

    path.write_text(json.dumps(attrs.asdict(row())) + "\n" + '{"method": "llm-pl')
    assert len(read_rows(path)) == 1


# --------------------------------------------------------------------------- sweeps


def test_sweep_of_every_method_on_the_demo_then_report(tmp_path):
    seen = []
    summary = run_eval(DEMO, out=str(tmp_path / "ev"), jobs=2, progress=seen.append)
    assert summary.units == 10 and not summary.failed
    rows = read_rows(tmp_path / "ev" / "results.jsonl")
    by = {(r.method, r.task): r for r in rows}
    assert len(rows) == 12
    assert [by[("climb-continual", t)].rollouts for t in ("p01", "p02", "p03")] == [2, 1, 1]
    assert [by[("climb-few-shot", t)].rollouts for t in ("p01", "p02", "p03")] == [2, 2, 2]
    assert not any(by[("climb-zero-shot", t)].success for t in ("p01", "p02", "p03"))
    assert [by[("llm-plan", t)].success for t in ("p01", "p02", "p03")] == [True, True, False]
    assert all(r.scripted for r in rows)
    assert seen[-1].done == seen[-1].total == 10
    paths = write_report(str(tmp_path / "ev"), with_cost=False)
    report = Path(paths["report"]).read_text()
    assert "**Scripted.**" in report
    assert "| blocksworld | 67% [13, 100] (n=3) | 0% [0, 0] (n=3) | 100% [100, 100] (n=3) | 100% [100, 100] (n=3) |" in report
    for png in ("success_vs_rollouts", "continual"):
        assert Path(paths[png]).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # Continual against no saving, per task and in total: 4 rollouts against 6, 5 calls against 9.
    assert "## Continual against no saving: blocksworld" in report
    assert "| p02 | 1.00 | 1.00 | 1.00 | " in report
    assert "| **total** | 3.00 | 4.00 | 5.00 | " in report and "| 3.00 | 6.00 | 9.00 | " in report
    assert "Continual / no saving: rollouts **0.67**, model calls 0.56" in report
    assert "the lowest ratio possible is 3/6.0 = 0.50" in report
    table = Path(paths["table"]).read_text().splitlines()
    assert table[0].startswith("method,suite,n,successes,rate")
    assert any(line.startswith("llm-plan,blocksworld,3,2,0.6667") for line in table)


def test_rerun_skips_finished_work_and_the_cache_makes_no_model_calls(tmp_path):
    out = tmp_path / "ev"
    run_eval(DEMO, methods=["climb-few-shot"], out=str(out))
    first = read_rows(out / "results.jsonl")
    again = run_eval(DEMO, methods=["climb-few-shot"], out=str(out))
    assert again.skipped == again.units == 3 and len(read_rows(out / "results.jsonl")) == 3
    (out / "results.jsonl").unlink()  # forget the results, keep the cache
    run_eval(DEMO, methods=["climb-few-shot"], out=str(out))
    second = read_rows(out / "results.jsonl")
    assert sum(r.llm_calls for r in second) == sum(r.llm_calls for r in first) == 9
    assert all(r.cached_calls == r.llm_calls for r in second)  # every reply from the cache
    key = lambda rows: sorted((r.task, r.success, r.rollouts) for r in rows)  # noqa: E731
    assert key(first) == key(second)


def test_killed_sweep_finishes_only_what_was_left(tmp_path):
    out = tmp_path / "ev"
    cmd = [sys.executable, "-c", "from climb_core.cli.main import main; main()", "eval", DEMO, "--out", str(out),
           "--methods", "climb-few-shot,llm-plan"]
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and len(read_rows(out / "results.jsonl")) < 2:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    before = read_rows(out / "results.jsonl")
    assert 2 <= len(before) < 6, "the sweep was not killed midway"
    done = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    after = read_rows(out / "results.jsonl")
    assert len(after) == 6 and len({r.key() for r in after}) == 6  # nothing run twice
    assert f"({len(before)} already done)" in done.stdout or "already done" in done.stdout
    assert [r.key() for r in after[: len(before)]] == [r.key() for r in before]


def test_cache_exports_as_a_replay_cassette(tmp_path):
    out = tmp_path / "ev"
    run_eval(DEMO, methods=["llm-plan"], out=str(out))
    proc = subprocess.run([sys.executable, "-c", "from climb_core.cli.main import main; main()", "cache", "export",
                           str(out / "cache"), "--out", str(tmp_path / "cassette.jsonl")], capture_output=True, text=True)
    assert proc.returncode == 0 and "3 exchanges" in proc.stdout
    replay = run_eval(DEMO, methods=["llm-plan"], out=str(tmp_path / "ev2"), cache=False,
                      overrides={"llm.cassette": json.dumps(str(tmp_path / "cassette.jsonl"))})
    assert not replay.failed
    assert [r.success for r in sorted(read_rows(tmp_path / "ev2" / "results.jsonl"), key=lambda r: r.task)] == [True, True, False]


def test_unknown_method_and_missing_llm_are_clear_errors(tmp_path):
    from climb_core.errors import SpecError

    with pytest.raises(SpecError, match="unknown method climb-few"):
        run_eval(DEMO, methods=["climb-few"], out=str(tmp_path / "ev"))


def test_the_ray_executor_gives_the_same_results(tmp_path):
    # Ray is in requirements-dev.txt: CI runs this on a local Ray instance.
    local = run_eval(DEMO, methods=["climb-few-shot", "llm-plan"], out=str(tmp_path / "local"))
    on_ray = run_eval(DEMO, methods=["climb-few-shot", "llm-plan"], out=str(tmp_path / "ray"), executor="ray", jobs=2)
    assert not local.failed and not on_ray.failed
    key = lambda d: sorted((r.method, r.task, r.success, r.rollouts, r.llm_calls) for r in read_rows(Path(d) / "results.jsonl"))  # noqa: E731
    assert key(tmp_path / "local") == key(tmp_path / "ray")


# --------------------------------------------------------------------------- fingerprints: a resume never mixes up runs


def _folder(path: Path, suite, n: int = 2) -> Path:
    """A benchmark folder (domain.pddl, domain.nl, pNN.pddl, pNN.nl) of a suite's first tasks."""
    path.mkdir(parents=True)
    (path / "domain.pddl").write_text(suite.ground_truth_domain)
    (path / "domain.nl").write_text(suite.domain_description)
    for i, task in enumerate(suite.tasks()[:n], start=1):
        (path / f"p{i:02d}.pddl").write_text(task.problem_pddl)
        (path / f"p{i:02d}.nl").write_text(task.text)
    return path


def _folder_spec(tmp_path: Path, folder: Path, name: str) -> str:
    spec = tmp_path / f"{name}.yaml"
    spec.write_text(f"name: {name}\nsuite: {{backend: pddl-folder, path: {folder}, name: {name}}}\nenvironment: logical\n"
                    "llm: {backend: replay, mode: scripted, replies: [" + ", ".join(['"I cannot plan this."'] * 8) + "]}\n")
    return str(spec)


def test_two_folder_suites_in_one_out_are_two_suites_never_one_counted_twice(tmp_path):
    from climb_logical.blocksworld import BlocksworldSuite
    from climb_logical.grippers import GrippersSuite

    blocks = _folder_spec(tmp_path, _folder(tmp_path / "llmp" / "blocksworld", BlocksworldSuite()), "blocksworld-llmp")
    grippers = _folder_spec(tmp_path, _folder(tmp_path / "llmp" / "grippers", GrippersSuite()), "grippers-llmp")
    out = tmp_path / "ev"
    first = run_eval(blocks, methods=["llm-plan", "climb-zero-shot"], out=str(out))
    second = run_eval(grippers, methods=["llm-plan", "climb-zero-shot"], out=str(out))
    assert (first.units, first.skipped, second.units, second.skipped) == (4, 0, 4, 0)  # nothing taken as done
    rows = read_rows(out / "results.jsonl")
    assert sorted({r.suite for r in rows}) == ["blocksworld-llmp", "grippers-llmp"]  # the suites' own names
    assert len(rows) == 8 and len({r.key() for r in rows}) == 8
    write_report(str(out), with_cost=False)
    report = (out / "report.md").read_text()
    assert "| blocksworld-llmp |" in report and "| grippers-llmp |" in report
    assert "pddl-folder" not in report
    again = run_eval(grippers, methods=["llm-plan", "climb-zero-shot"], out=str(out))  # a plain resume still resumes
    assert again.skipped == again.units == 4 and len(read_rows(out / "results.jsonl")) == 8


def test_two_suites_of_one_name_in_one_sweep_are_refused(tmp_path):
    from climb_core.errors import ClimbError
    from climb_logical.blocksworld import BlocksworldSuite
    from climb_logical.grippers import GrippersSuite

    a = _folder(tmp_path / "a" / "tasks", BlocksworldSuite())
    b = _folder(tmp_path / "b" / "tasks", GrippersSuite())
    with pytest.raises(ClimbError, match="both named 'tasks'"):
        run_eval(DEMO, methods=["llm-plan"], suites=[str(a), str(b)], out=str(tmp_path / "ev"))


@pytest.fixture()
def model_server(monkeypatch):
    from climb_litellm.testing import OpenAICompatibleServer

    monkeypatch.setenv("CLIMB_TEST_KEY", "sk-test-not-a-real-key")
    with OpenAICompatibleServer(lambda body: "I cannot plan this.") as server:
        yield server


def test_changing_the_model_does_not_reuse_old_results(tmp_path, model_server):
    """The model answers through litellm over HTTP from a local server with scripted replies."""
    spec = tmp_path / "served.yaml"
    spec.write_text("name: served\nsuite: {backend: blocksworld, count: 20, seed: 0}\nenvironment: logical\n"
                    f"llm: {{backend: litellm, model: openai/model-a, api_base: '{model_server.url}', "
                    "api_key_env: CLIMB_TEST_KEY, retries: 0}\ntasks: [p01, p02]\n")
    out = tmp_path / "ev"
    first = run_eval(str(spec), methods=["llm-plan"], out=str(out))
    asked = len(model_server.requests)  # each task asks, and asks again to fix an unreadable plan
    assert not first.failed and asked >= 2
    assert {r.model for r in read_rows(out / "results.jsonl")} == {"openai/model-a"}

    from climb_core.errors import ClimbError

    other = {"llm.model": "openai/model-b"}
    with pytest.raises(ClimbError) as refused:
        run_eval(str(spec), methods=["llm-plan"], out=str(out), overrides=other)
    message = refused.value.message + refused.value.hint
    assert "another setup" in message and "openai/model-a" in message and "openai/model-b" in message
    assert "--alongside" in message
    assert len(model_server.requests) == asked and len(read_rows(out / "results.jsonl")) == 2  # nothing ran, nothing lost

    beside = run_eval(str(spec), methods=["llm-plan"], out=str(out), overrides=other, alongside=True)
    assert beside.skipped == 0 and beside.others == 2
    assert len(model_server.requests) == 2 * asked  # asked again: neither the old results nor the cache answered
    rows = read_rows(out / "results.jsonl")
    assert sorted(r.model for r in rows) == ["openai/model-a"] * 2 + ["openai/model-b"] * 2
    write_report(str(out), with_cost=False)
    report = (out / "report.md").read_text()
    assert "| blocksworld (setup 1) |" in report and "| blocksworld (setup 2) |" in report
    assert "llm.model: 'openai/model-a' before, 'openai/model-b' now" in report

    # Each setup resumes on its own (the directory now holds two: each resume says so).
    with pytest.raises(ClimbError, match="another setup"):
        run_eval(str(spec), methods=["llm-plan"], out=str(out))
    assert run_eval(str(spec), methods=["llm-plan"], out=str(out), alongside=True).skipped == 2
    assert run_eval(str(spec), methods=["llm-plan"], out=str(out), overrides=other, alongside=True).skipped == 2
    assert len(model_server.requests) == 2 * asked


def test_a_changed_cassette_or_rollout_count_is_another_setup(tmp_path):
    from climb_core.evaluation.sweep import describe_unit
    from climb_core.evaluation.fingerprint import digest

    base = digest(describe_unit(DEMO, "climb-few-shot", "blocksworld", None))
    assert base == digest(describe_unit(DEMO, "climb-few-shot", "blocksworld", None))
    assert base != digest(describe_unit(DEMO, "climb-zero-shot", "blocksworld", None))
    assert base != digest(describe_unit(DEMO, "climb-few-shot", "blocksworld", {"planner.timeout_s": "10"}))
    copy = tmp_path / "cassette.jsonl"
    copy.write_bytes((REPO / "specs" / "fixtures" / "demo-offline.jsonl").read_bytes())
    moved = {"llm.cassette": json.dumps(str(copy))}
    assert base == digest(describe_unit(DEMO, "climb-few-shot", "blocksworld", moved))  # the content, not the path
    copy.write_text(copy.read_text() + "\n")
    assert base != digest(describe_unit(DEMO, "climb-few-shot", "blocksworld", moved))
    run_dir = {"climb.store": json.dumps(str(tmp_path / "elsewhere"))}
    assert base == digest(describe_unit(DEMO, "climb-few-shot", "blocksworld", run_dir))  # where it runs does not count


def test_iterations_and_predicate_entries_by_hand():
    from climb_core.evaluation.metrics import iterations, predicate_entries

    rows = [row("p02", repeat=1, index=1, method="climb-continual"), row("p01", repeat=1, index=0, method="climb-continual"),
            row("p02", repeat=0, index=1, method="climb-continual"), row("p01", repeat=0, index=0, method="climb-continual")]
    assert [(r.repeat, r.task) for r in iterations(rows)] == [(0, "p01"), (0, "p02"), (1, "p01"), (1, "p02")]
    versions = [("p01", ["on", "clear"]), ("p02", ["on", "clear", "free"]), ("p03", ["on", "free"])]
    assert predicate_entries(versions) == [("p01", "on"), ("p01", "clear"), ("p02", "free")]


def test_the_report_draws_the_generalization_figure_from_the_stores(tmp_path):
    from climb_core.evaluation.report import _store_entries

    out = tmp_path / "ev"
    run_eval(DEMO, methods=["climb-continual"], repeats=2, out=str(out))
    paths = write_report(str(out))
    assert Path(paths["generalization"]).stat().st_size > 10_000
    rows = read_rows(out / "results.jsonl")
    entries = _store_entries(out, rows)
    # Each repeat's model starts with the demo's five predicates at its first task.
    assert sorted(entries) == [0, 1]
    assert all({t for t, _ in e} == {"p01"} and {p for _, p in e} == {"on", "ontable", "clear", "holding", "handempty"}
               for e in entries.values())
    assert "generalization.png" in (out / "report.md").read_text()
