"""Fault injection: the language model's server fails, and the run fails safe.

An OpenAI-compatible server on 127.0.0.1 (climb_litellm.testing) answers 429 and 500,
hangs past the timeout, sends truncated or garbage bodies, refuses the key, or goes
away. The CLIMB loop runs over it through litellm, composed from a spec as a user
would (blocksworld suite, method climb, ``retries: 1``, a small ``timeout_s``,
``backoff_s: 0.05``):

* transient failures are retried with backoff, a bounded number of times;
* a task whose model keeps failing ends as a failure with the reason, and the run goes
  on with the next task;
* a failure no task can get past (the server unreachable, the key refused) stops the
  whole run with the reason (``System.run`` re-raises ``LLMConnectionError`` and
  ``LLMConfigurationError`` by design), and ``results.jsonl`` keeps the tasks finished
  before it.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import pytest

import climb_core
from climb_core.errors import LLMConfigurationError, LLMConnectionError
from climb_core.system.compose import compose

sys.path.insert(0, str(Path(__file__).parent))
from test_loop import DEMO, FIXED_DOMAIN, FLAWED_DOMAIN, P01, REUSE_P02, pddl_blocks, spec  # noqa: E402

climb_litellm = pytest.importorskip("climb_litellm.testing")
OpenAICompatibleServer = climb_litellm.OpenAICompatibleServer

P01_REPLIES = [d["text"] for d in DEMO[:3]]  # flawed model, predicate update, repair: solves p01 in 2 rollouts
# p02 from scratch with the fixed domain: one call, one rollout.
P02_FRESH = DEMO[0]["text"].replace(P01.strip(), pddl_blocks(REUSE_P02)[-1].strip()).replace(FLAWED_DOMAIN.strip(), FIXED_DOMAIN.strip())
TIMEOUT_S = 1.0


def http_spec(tmp_path, server_url, tasks=("p01",), retries=1, timeout_s=TIMEOUT_S):
    s = spec(tmp_path, [], tasks=tasks)
    s["llm"] = {"backend": "litellm", "model": "openai/test", "api_base": server_url, "retries": retries,
                "timeout_s": timeout_s, "backoff_s": 0.05}
    return s


def results(tmp_path):
    path = tmp_path / "run" / "results.jsonl"
    return [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []


def run(tmp_path, server, tasks=("p01",), reporter=None, **kw):
    system = compose(http_spec(tmp_path, server.url, tasks, **kw))
    try:
        return system.run(run_dir=str(tmp_path / "run"), reporter=reporter)
    finally:
        system.close()


# --------------------------------------------------------------------------- retried and survived


@pytest.mark.parametrize("fault", [
    {"status": 429, "message": "slow down"},
    {"status": 500, "message": "internal error"},
    {"status": 503, "message": "overloaded"},
    {"text": "late", "delay_s": TIMEOUT_S + 1.5},
], ids=["429", "500", "503", "hang"])
def test_one_transient_failure_is_retried_and_the_task_is_solved(tmp_path, fault):
    with OpenAICompatibleServer([fault, *P01_REPLIES]) as server:
        started = time.monotonic()
        result = run(tmp_path, server)
        elapsed = time.monotonic() - started
        assert len(server.requests) == 4  # the failed attempt, then the three replies
    task = result.results[0]
    assert task.success and task.llm_calls == 3, task.reason
    assert elapsed < 30
    assert [r["success"] for r in results(tmp_path)] == [True]


# --------------------------------------------------------------------------- the task fails with the reason


@pytest.mark.parametrize("fault, words", [
    ({"status": 429, "message": "slow down"}, ["rate limited", "slow down", "after 2 attempts"]),
    ({"status": 500, "message": "internal error"}, ["server failed (500)", "after 2 attempts"]),
    ({"text": "late", "delay_s": TIMEOUT_S + 1.5}, [f"no answer within {TIMEOUT_S}", "after 2 attempts"]),
], ids=["429", "500", "hang"])
def test_a_failure_that_persists_fails_the_task_with_the_reason_and_the_run_goes_on(tmp_path, fault, words):
    with OpenAICompatibleServer([fault, fault, P02_FRESH]) as server:
        result = run(tmp_path, server, tasks=("p01", "p02"))
        assert len(server.requests) == 3  # bounded: retries=1 is two attempts, then p02's one
    first, second = result.results
    assert not first.success and "language model failed" in first.reason
    for word in words:
        assert word in first.reason, (word, first.reason)
    assert second.success, second.reason
    rows = results(tmp_path)
    assert [(r["task_id"], r["success"]) for r in rows] == [("p01", False), ("p02", True)]
    assert rows[0]["reason"] == first.reason


@pytest.mark.parametrize("body, words", [
    ("this is not json {", []),
    ('{"id": "x", "choices": [{"index": 0, "message": {"role": "assistant", "content": "(define', []),
    ({"id": "x", "object": "chat.completion", "choices": []}, []),
    ({"id": "x", "object": "chat.completion", "model": "m",
      "choices": [{"index": 0, "message": {"role": "assistant", "content": None}, "finish_reason": "stop"}]}, []),
    ([1, 2, 3], []),
    ("", []),
], ids=["garbage", "truncated", "no-choices", "no-content", "a-list", "empty"])
def test_a_garbage_body_fails_the_task_cleanly(tmp_path, body, words):
    with OpenAICompatibleServer([{"body": body}] * 2 + [P02_FRESH]) as server:
        result = run(tmp_path, server, tasks=("p01", "p02"))
        calls = len(server.requests)
    first, second = result.results
    assert not first.success and first.reason.strip()
    assert "language model failed" in first.reason or "no usable reply" in first.reason, first.reason
    assert "Traceback" not in first.reason
    assert calls <= 3
    rows = results(tmp_path)
    assert [r["task_id"] for r in rows] == ["p01", "p02"]


def test_backoff_is_exponential_and_bounded(tmp_path):
    from climb_litellm.plugin import LiteLLMBackend
    from climb_core.errors import LLMRateLimitError
    from climb_core.types import LLMRequest, Message

    with OpenAICompatibleServer([{"status": 429}] * 4) as server:
        backend = LiteLLMBackend(model="openai/test", api_base=server.url, retries=3, timeout_s=TIMEOUT_S, backoff_s=0.1)
        started = time.monotonic()
        with pytest.raises(LLMRateLimitError) as info:
            backend.complete(LLMRequest((Message("user", "hi"),)))
        elapsed = time.monotonic() - started
        assert len(server.requests) == 4
    # 0.1 + 0.2 + 0.4 s, each +-20 %: between 0.56 and 0.84 s of sleeping, plus the requests.
    assert 0.56 <= elapsed < 5, elapsed
    assert "after 4 attempts" in info.value.message and info.value.hint


# --------------------------------------------------------------------------- the run stops


class _DroppingServer(OpenAICompatibleServer):
    """Once ``dropping`` is set, closes every connection without an answer (a server
    that went away mid-run; stopping the real one would leave keep-alive connections
    served)."""

    dropping = False
    dropped = 0

    def start(self):
        super().start()
        self._httpd.handle_error = lambda request, address: None  # no traceback on stderr

    def _answer(self, path, headers, body):
        if self.dropping:
            self.dropped += 1
            raise ConnectionAbortedError("the test server drops the connection")
        return super()._answer(path, headers, body)


class _DropAfterFirstTask:
    def __init__(self, server):
        self.server = server

    @climb_core.hookimpl
    def task_finished(self, run, task, result):
        self.server.dropping = True


def test_a_server_gone_away_stops_the_run_and_keeps_the_finished_tasks(tmp_path):
    with _DroppingServer(P01_REPLIES) as server:
        with pytest.raises(LLMConnectionError) as info:
            run(tmp_path, server, tasks=("p01", "p02", "p03"), reporter=_DropAfterFirstTask(server))
        assert len(server.requests) == 3 and server.dropped == 2  # p01's three, then p02's two attempts
    assert "cannot reach the server" in info.value.message and "after 2 attempts" in info.value.message
    assert "is the server started" in info.value.hint
    assert [(r["task_id"], r["success"]) for r in results(tmp_path)] == [("p01", True)]
    events = [json.loads(line)["event"] for line in (tmp_path / "run" / "run.jsonl").read_text().splitlines()]
    assert events[-1] == "run_finished" and events.count("task_finished") == 1


def test_a_refused_key_stops_the_run_at_once_without_retrying(tmp_path):
    with OpenAICompatibleServer([*P01_REPLIES, {"status": 401, "message": "bad key"}]) as server:
        with pytest.raises(LLMConfigurationError) as info:
            run(tmp_path, server, tasks=("p01", "p02"))
        assert len(server.requests) == 4  # no retry of a refused key
    assert "refused the key (401)" in info.value.message
    assert [r["task_id"] for r in results(tmp_path)] == ["p01"]


def test_the_cli_reports_a_stopped_run_without_a_traceback(tmp_path):
    import subprocess

    with OpenAICompatibleServer([]) as server:
        url = server.url
    spec_file = tmp_path / "spec.yaml"
    spec_file.write_text(
        "name: gone\nsuite: {backend: blocksworld, count: 20}\nenvironment: logical\nmethod: climb\ntasks: [p01]\n"
        f"llm: {{backend: litellm, model: openai/test, api_base: '{url}', retries: 0, timeout_s: 1, backoff_s: 0.05}}\n"
    )
    proc = subprocess.run([sys.executable, "-c", "from climb_core.cli.main import main; main()", "compose", str(spec_file),
                           "--run-dir", str(tmp_path / "run")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "cannot reach the server" in proc.stderr and "Traceback" not in proc.stderr
