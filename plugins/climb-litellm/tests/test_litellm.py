"""The litellm backend, over real HTTP to a local OpenAI-compatible server."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import textwrap
import time

import attrs
import pytest

from climb_core.errors import LLMConfigurationError, LLMConnectionError, LLMResponseError, LLMTimeoutError
from climb_core.types import LLMRequest, Message
from climb_litellm.plugin import LiteLLMBackend, _import_litellm
from climb_litellm.testing import OpenAICompatibleServer

# Every variable litellm might find a key in for the providers used here.
KEY_VARS = ("OPENAI_API_KEY", "ANTHROPIC_API_KEY", "MY_TEST_KEY")


@pytest.fixture(autouse=True)
def no_keys(monkeypatch):
    """Tests never see the developer's real keys (nor send them to the test server)."""
    for var in KEY_VARS + ("CLIMB_MODEL",):
        monkeypatch.delenv(var, raising=False)


def request(text: str = "Write the domain.", **kwargs) -> LLMRequest:
    return LLMRequest((Message("system", "You write PDDL."), Message("user", text)), module="test", **kwargs)


def backend(server: OpenAICompatibleServer | None = None, **settings) -> LiteLLMBackend:
    settings.setdefault("model", "openai/test-model")
    if server is not None:
        settings.setdefault("api_base", server.url)
    settings.setdefault("timeout_s", 5)
    settings.setdefault("backoff_s", 0.01)
    return LiteLLMBackend(**settings)


def test_round_trip_carries_messages_temperature_and_usage():
    with OpenAICompatibleServer([{"text": "(define (domain d))", "usage": {"prompt_tokens": 21, "completion_tokens": 5}}]) as server:
        response = backend(server, temperature=0.0).complete(request())
    assert response.text == "(define (domain d))"
    assert (response.usage.prompt_tokens, response.usage.completion_tokens) == (21, 5)
    assert response.backend == "litellm" and response.model and not response.scripted
    (sent,) = server.requests
    assert sent.path.endswith("/chat/completions")
    assert sent.body["messages"] == [
        {"role": "system", "content": "You write PDDL."},
        {"role": "user", "content": "Write the domain."},
    ]
    assert sent.body["temperature"] == 0.0
    assert sent.body["model"] == "test-model"  # "openai/" only picks litellm's route


def test_request_settings_override_the_backend_defaults():
    with OpenAICompatibleServer(["ok"]) as server:
        backend(server, temperature=0.0, max_tokens=50).complete(request(temperature=0.7, max_tokens=9))
    body = server.requests[0].body
    assert body["temperature"] == 0.7 and body["max_tokens"] == 9


def test_key_from_named_variable_is_sent(monkeypatch):
    monkeypatch.setenv("MY_TEST_KEY", "sk-test-123")
    with OpenAICompatibleServer(["ok"]) as server:
        backend(server, api_key_env="MY_TEST_KEY").complete(request())
    assert server.requests[0].headers["authorization"] == "Bearer sk-test-123"


def test_server_error_is_retried_then_succeeds():
    with OpenAICompatibleServer([{"status": 500}, {"status": 503}, "second time lucky"]) as server:
        response = backend(server, retries=2).complete(request())
    assert response.text == "second time lucky"
    assert len(server.requests) == 3


def test_retries_are_bounded_and_the_error_says_why():
    with OpenAICompatibleServer([{"status": 500, "message": "boom"}] * 5) as server:
        with pytest.raises(LLMResponseError, match=r"500.*boom.*after 2 attempts"):
            backend(server, retries=1).complete(request())
    assert len(server.requests) == 2


def test_unauthorized_is_a_configuration_error_and_not_retried():
    with OpenAICompatibleServer([{"status": 401, "message": "invalid key"}] * 3) as server:
        with pytest.raises(LLMConfigurationError) as info:
            backend(server, retries=2).complete(request())
    assert "401" in str(info.value) and "api_key_env" in str(info.value)
    assert len(server.requests) == 1


def test_rate_limit_is_retried():
    with OpenAICompatibleServer([{"status": 429}, "after the wait"]) as server:
        assert backend(server, retries=1).complete(request()).text == "after the wait"


def test_server_not_listening_is_a_connection_error_quickly():
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    started = time.monotonic()
    with pytest.raises(LLMConnectionError, match="cannot reach") as info:
        backend(api_base=f"http://127.0.0.1:{port}/v1", retries=1).complete(request())
    assert time.monotonic() - started < 3
    assert "after 2 attempts" in str(info.value)


def test_slow_server_is_a_timeout():
    with OpenAICompatibleServer([{"text": "late", "delay_s": 2}]) as server:
        with pytest.raises(LLMTimeoutError):
            backend(server, timeout_s=0.3, retries=0).complete(request())


def test_hosted_model_without_key_fails_at_once_saying_what_to_set():
    _import_litellm()  # importing takes seconds; the check itself must not
    started = time.monotonic()
    with pytest.raises(LLMConfigurationError) as info:
        LiteLLMBackend(model="gpt-4o-2024-08-06").complete(request())
    assert time.monotonic() - started < 1  # no network attempt, no retries
    message = str(info.value)
    assert "OPENAI_API_KEY" in message and "api_base" in message


def test_named_key_variable_missing_fails_at_once():
    with pytest.raises(LLMConfigurationError, match="MY_TEST_KEY is not set"):
        LiteLLMBackend(model="anthropic/claude-3-5-sonnet-20240620", api_key_env="MY_TEST_KEY").complete(request())


def test_unknown_provider_is_a_configuration_error():
    with pytest.raises(LLMConfigurationError, match="no provider"):
        LiteLLMBackend(model="no-such-model-family-xyz").complete(request())


def test_model_defaults_to_climb_model_then_gpt4o(monkeypatch):
    monkeypatch.setenv("OPENAI_API_KEY", "sk-test")  # the configuration is checked when built
    assert LiteLLMBackend().model_name == "gpt-4o-2024-08-06"
    monkeypatch.setenv("CLIMB_MODEL", "ollama/llama3.1")
    assert LiteLLMBackend().model_name == "ollama/llama3.1"
    assert LiteLLMBackend(model="openai/x").model_name == "openai/x"


def test_building_without_a_key_fails_at_once_saying_what_to_set(monkeypatch):
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    with pytest.raises(LLMConfigurationError, match="OPENAI_API_KEY"):
        LiteLLMBackend(model="openai/gpt-4o")


def test_local_provider_needs_no_key():
    kwargs = LiteLLMBackend(model="ollama/llama3.1").check_configuration()
    assert kwargs["model"] == "ollama/llama3.1" and "api_key" not in kwargs


def test_registered_through_the_entry_point():
    from climb_core.plugins import PluginHost

    registration = PluginHost.load().get("llm_backend", "litellm")
    assert registration.factory is LiteLLMBackend
    assert registration.distribution == "climb-litellm"


def _run(code: str, **env: str) -> subprocess.CompletedProcess:
    environment = {k: v for k, v in os.environ.items() if k != "LITELLM_LOCAL_MODEL_COST_MAP"}
    environment.update(env)
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, env=environment, timeout=120
    )


def test_importing_the_plugin_does_not_import_litellm():
    # Listing and looking up plugins stays light; building the backend checks its
    # configuration, which needs litellm, and that happens only when a spec uses it.
    result = _run(
        """
        import sys
        import climb_litellm.plugin
        from climb_core.plugins import PluginHost
        PluginHost.load().get("llm_backend", "litellm")
        print("litellm" in sys.modules)
        """
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "False"


def test_first_call_offline_prints_no_warning():
    # No network: every proxy points at a closed port, so a cost-map fetch would fail
    # (and warn) at once; the test server stays reachable through NO_PROXY.
    closed = "http://127.0.0.1:9"
    result = _run(
        """
        import os
        from climb_core.types import LLMRequest, Message
        from climb_litellm.plugin import LiteLLMBackend
        from climb_litellm.testing import OpenAICompatibleServer
        with OpenAICompatibleServer(["hello"]) as server:
            reply = LiteLLMBackend(model="openai/test-model", api_base=server.url).complete(
                LLMRequest((Message("user", "hi"),)))
        print(reply.text, os.environ["LITELLM_LOCAL_MODEL_COST_MAP"])
        """,
        HTTP_PROXY=closed, HTTPS_PROXY=closed, ALL_PROXY=closed,
        http_proxy=closed, https_proxy=closed, all_proxy=closed,
        NO_PROXY="127.0.0.1,localhost", no_proxy="127.0.0.1,localhost",
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == ["hello", "True"]
    assert result.stderr == ""


def _prompt_message() -> Message:
    from climb_core.loop.language_modules import render_message

    return render_message("llm_plan", domain_description="Blocks on a table.", skills="def pickup(ob): ...",
                          task="Put b1 on b2.", objects="b1, b2 (block)")


def test_stable_prefix_is_marked_cacheable_when_asked_and_the_text_is_unchanged():
    message = _prompt_message()
    assert 0 < message.cache_prefix < len(message.content)
    assert "Put b1 on b2." not in message.content[:message.cache_prefix]  # the task is in the changing part
    with OpenAICompatibleServer(["ok"]) as server:
        backend(server, prompt_caching="always").complete(LLMRequest((message,), module="llm_plan"))
    (part1, part2) = server.requests[0].body["messages"][0]["content"]
    assert part1["cache_control"] == {"type": "ephemeral"} and "cache_control" not in part2
    assert part1["text"] + part2["text"] == message.content


def test_prompts_go_as_plain_text_where_the_provider_caches_by_itself():
    message = _prompt_message()
    with OpenAICompatibleServer(["ok", "ok"]) as server:
        backend(server).complete(LLMRequest((message,), module="llm_plan"))  # auto, an OpenAI-compatible server
        backend(server, prompt_caching="off").complete(LLMRequest((message,), module="llm_plan"))
    assert [r.body["messages"][0]["content"] for r in server.requests] == [message.content, message.content]


def test_auto_marks_the_prefix_for_claude_only():
    litellm = _import_litellm()
    b = backend(prompt_caching="auto", api_base="http://127.0.0.1:9/v1")
    assert b._marks_prefix(litellm, "anthropic/claude-3-5-sonnet-20240620")
    assert not b._marks_prefix(litellm, "openai/gpt-4o")


def test_unknown_prompt_caching_setting_is_refused():
    with pytest.raises(LLMConfigurationError, match="prompt_caching must be one of auto, always, off"):
        backend(prompt_caching="sometimes", api_base="http://127.0.0.1:9/v1")


def test_prompt_tokens_read_from_the_providers_cache_are_counted_and_priced_lower():
    from climb_core.llm.cost import response_cost
    from climb_litellm.testing import completion_body

    body = completion_body("ok", "gpt-4o", prompt_tokens=2000, completion_tokens=10)
    body["usage"]["prompt_tokens_details"] = {"cached_tokens": 1536}
    with OpenAICompatibleServer([{"body": body}, "ok"], model="gpt-4o") as server:
        cached = backend(server, model="openai/gpt-4o").complete(request())
    assert (cached.usage.prompt_tokens, cached.usage.cached_prompt_tokens) == (2000, 1536)
    full = attrs.evolve(cached, usage=attrs.evolve(cached.usage, cached_prompt_tokens=0))
    # gpt-4o in litellm's cost map: 2.50 USD per million prompt tokens, 1.25 when cached.
    assert response_cost(full) - response_cost(cached) == pytest.approx(1536 * 1.25e-6)
