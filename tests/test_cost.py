"""What a task costs: tokens, USD from litellm's cost map, model seconds, and the run's
budget ``climb.max_cost``.

The model is the litellm backend over real HTTP to the local OpenAI-compatible test
server, which answers with the demo's scripted replies (fixtures written by hand) and
reports a usage and a model name of the test's choosing, so that litellm's real cost map
prices them.
"""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from climb_core import compose
from climb_core.cli.main import cli
from climb_core.llm.cost import money, price, response_cost
from climb_core.errors import SpecError
from climb_core.system.spec import load_spec
from climb_core.types import LLMResponse, TokenUsage
from climb_litellm.testing import OpenAICompatibleServer
from tests.test_loop import DEMO

#: gpt-4o's price in litellm's cost map is 2.50 USD per million prompt tokens: each reply
#: below costs 0.25 USD.
CALL = {"prompt_tokens": 100_000, "completion_tokens": 0}


def costly(texts):
    return [{"text": t, "usage": CALL} for t in texts]


def spec(tmp_path, server, tasks, **climb):
    return {
        "name": "cost-test",
        "suite": {"backend": "blocksworld", "count": 20},
        "environment": "logical",
        "planner": {"backend": "fast-downward", "timeout_s": 30},
        "llm": {"backend": "litellm", "model": "openai/gpt-4o", "api_base": server.url, "timeout_s": 10, "retries": 0},
        "method": "climb",
        "tasks": list(tasks),
        "run_dir": str(tmp_path / "runs"),
        "climb": {"store": str(tmp_path / "store"), **climb},
    }


def run(tmp_path, replies, tasks, **climb):
    with OpenAICompatibleServer(costly(replies), model="gpt-4o") as server:
        system = compose(spec(tmp_path, server, tasks, **climb))
        try:
            return system.run(run_dir=str(tmp_path / "run")), server
        finally:
            system.close()


def test_price_comes_from_litellms_cost_map_and_is_unknown_without_one():
    assert price("gpt-4o", TokenUsage(1_000_000, 0)) == pytest.approx(2.5)
    assert price("a-model-nobody-prices", TokenUsage(10, 10)) is None
    assert price("a-model-nobody-prices", TokenUsage()) == 0.0
    assert response_cost(LLMResponse("x", TokenUsage(10**6, 0), model="gpt-4o", scripted=True)) == 0.0
    assert response_cost(LLMResponse("x", TokenUsage(10**6, 0), model="gpt-4o", cached=True)) == 0.0
    assert money(None) == "unknown" and money(0.25) == "0.2500 USD"


def test_each_task_reports_its_tokens_cost_and_model_seconds(monkeypatch, tmp_path):
    monkeypatch.setenv("OPENAI_API_KEY", "test-key")
    result, _ = run(tmp_path, [d["text"] for d in DEMO], ("p01", "p02", "p03"))
    first, second, third = result.results
    assert first.success and first.llm_calls == 3 and first.usage.prompt_tokens == 300_000
    assert first.cost == pytest.approx(0.75) and second.cost == pytest.approx(0.25)
    assert first.timings["llm"] > 0
    summary = [json.loads(line) for line in (tmp_path / "run" / "run.jsonl").read_text().splitlines()][-1]
    assert summary["event"] == "run_finished" and summary["cost_usd"] == pytest.approx(1.25)
    assert summary["tokens"] == 500_000


def test_max_cost_stops_the_run_after_the_task_that_spent_it(monkeypatch, tmp_path):
    monkeypatch.setenv("OPENAI_API_KEY", "test-key")
    result, server = run(tmp_path, [d["text"] for d in DEMO], ("p01", "p02", "p03"), max_cost=0.6)
    assert [r.task_id for r in result.results] == ["p01"] and result.results[0].success
    assert "stopped after 1 of 3 tasks" in result.stopped and "0.7500 USD" in result.stopped
    assert "climb.max_cost is 0.6 USD" in result.stopped
    assert len(server.requests) == 3  # p02 and p03 never asked the model


def test_max_cost_reached_inside_a_task_ends_it_cleanly_saying_so(monkeypatch, tmp_path):
    monkeypatch.setenv("OPENAI_API_KEY", "test-key")
    result, server = run(tmp_path, [d["text"] for d in DEMO], ("p01", "p02"), max_cost=0.4)
    (only,) = result.results
    assert not only.success and len(server.requests) == 2
    assert "budget reached: the run reached its budget of climb.max_cost = 0.4 USD (0.5000 USD spent)" in only.reason
    assert result.stopped


def test_the_console_says_why_the_run_stopped(monkeypatch, tmp_path):
    monkeypatch.setenv("OPENAI_API_KEY", "test-key")
    with OpenAICompatibleServer(costly([d["text"] for d in DEMO]), model="gpt-4o") as server:
        path = tmp_path / "spec.json"
        path.write_text(json.dumps(spec(tmp_path, server, ("p01", "p02"), max_cost=0.6)))
        out = CliRunner().invoke(cli, ["compose", str(path)])
    assert out.exit_code == 1
    assert "1/1 tasks solved" in out.output and "300,000 tokens" in out.output and "cost 0.7500 USD" in out.output
    assert "per solved task: 300,000 tokens, cost 0.7500 USD" in out.output
    assert "stopped: 1 of 2 tasks ran" in out.output and "climb.max_cost is 0.6 USD" in out.output


def test_a_cost_without_a_price_is_unknown_and_a_budget_then_stops_at_once(monkeypatch, tmp_path):
    monkeypatch.setenv("OPENAI_API_KEY", "test-key")
    with OpenAICompatibleServer(costly([d["text"] for d in DEMO]), model="a-model-nobody-prices") as server:
        s = spec(tmp_path, server, ("p01", "p02"), max_cost=1.0)
        s["llm"]["model"] = "openai/a-model-nobody-prices"
        system = compose(s)
        try:
            result = system.run(run_dir=str(tmp_path / "run"))
        finally:
            system.close()
    (only,) = result.results
    assert only.cost is None and "cost is unknown" in only.reason and len(server.requests) == 1
    assert "unknown" in result.stopped


@pytest.mark.parametrize("value, words", [(0, "a cost in USD above 0"), (-1, "a cost in USD above 0"),
                                          ("lots", "expected")])
def test_spec_validation_refuses_a_bad_max_cost(tmp_path, value, words):
    path = tmp_path / "s.yaml"
    path.write_text("suite: blocksworld\nenvironment: logical\nplanner: fast-downward\nllm: {backend: replay, mode: scripted, "
                    f"replies: []}}\nmethod: climb\nclimb:\n  max_cost: {json.dumps(value)}\n")
    with pytest.raises(SpecError) as err:
        load_spec(path)
    assert "climb.max_cost" in str(err.value) and words in str(err.value) and ":7" in str(err.value)


def _row(task, success, cost, **extra):
    from climb_core.evaluation.sweep import EvalRow

    return EvalRow(method="climb-few-shot", suite="blocksworld", task=task, repeat=0, success=success, rollouts=1,
                   llm_calls=2, cached_calls=0, prompt_tokens=3000, completion_tokens=1000, scripted=False,
                   model="openai/relay", time_s=5.0, timings={"llm": 4.0}, reason="", index=0, cost_usd=cost, **extra)


def test_the_report_gives_what_a_task_and_a_solved_task_cost(tmp_path):
    import attrs

    from climb_core.evaluation.sweep import read_rows
    from climb_core.evaluation.report import write_report

    rows = [attrs.asdict(_row("p01", True, 0.03)), attrs.asdict(_row("p02", False, 0.01))]
    old = attrs.asdict(_row("p03", True, None))
    del old["cost_usd"]  # a row written before costs were recorded still loads
    old["model"] = "gpt-4o"  # and is priced from its model and tokens: 3000 * 2.5e-6 + 1000 * 1e-5 = 0.0175
    (tmp_path / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in (*rows, old)))
    assert len(read_rows(tmp_path / "results.jsonl")) == 3
    write_report(str(tmp_path))
    report = (tmp_path / "report.md").read_text()
    line = next(l for l in report.splitlines() if l.startswith("| climb-few-shot | blocksworld | 4,000 |"))
    # 3 tasks, 2 solved: 12,000 tokens, 0.0575 USD, 12 model seconds in all.
    assert line == "| climb-few-shot | blocksworld | 4,000 | 0.0192 | 4.00 | 6,000 | 0.0288 | 6.00 |"
    metrics = json.loads((tmp_path / "metrics.json").read_text())["climb-few-shot|blocksworld"]
    assert metrics["solved_tokens"] == 6000 and metrics["solved_cost_usd"] == pytest.approx(0.02875)


def test_an_unknown_price_is_reported_as_unknown(tmp_path):
    import attrs

    from climb_core.evaluation.report import write_report

    (tmp_path / "results.jsonl").write_text(json.dumps(attrs.asdict(_row("p01", True, None))) + "\n")
    write_report(str(tmp_path))
    line = next(l for l in (tmp_path / "report.md").read_text().splitlines() if l.startswith("| climb-few-shot | blocksworld | 4,000 |"))
    assert line == "| climb-few-shot | blocksworld | 4,000 | unknown | 4.00 | 4,000 | unknown | 4.00 |"
