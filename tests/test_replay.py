"""The ``replay`` backend: recorded exchanges, scripted replies, recording."""

from __future__ import annotations

import json

import attrs
import pytest

from climb_core.contracts import check_contract
from climb_core.errors import LLMConfigurationError, ReplayMissError
from climb_core.llm.replay_backend import ReplayBackend, exchange_to_json, write_cassette
from climb_core.types import LLMRequest, LLMResponse, Message, TokenUsage


def request(text: str, module: str = "domain_generation", **kwargs) -> LLMRequest:
    return LLMRequest((Message("system", "You write PDDL."), Message("user", text)), module=module, **kwargs)


def reply(text: str, **kwargs) -> LLMResponse:
    return LLMResponse(text, TokenUsage(10, 3), model="gpt-4o", backend="litellm", **kwargs)


def write_lines(path, lines) -> str:
    path.write_text("".join((line if isinstance(line, str) else json.dumps(line)) + "\n" for line in lines))
    return str(path)


# --------------------------------------------------------------------------- replay mode


def test_replays_by_key_with_usage_and_model(tmp_path):
    cassette = tmp_path / "c.jsonl"
    write_cassette(cassette, [(request("blocks"), reply("(define (domain blocks))")), (request("grippers"), reply("(define (domain grippers))"))])
    backend = ReplayBackend(cassette=str(cassette))
    check_contract("llm_backend", backend)
    response = backend.complete(request("grippers"))
    assert response.text == "(define (domain grippers))"
    assert response.usage == TokenUsage(10, 3)
    assert (response.model, response.backend, response.scripted) == ("gpt-4o", "replay", False)
    assert backend.complete(request("blocks")).text == "(define (domain blocks))"


def test_module_is_not_part_of_the_key(tmp_path):
    cassette = tmp_path / "c.jsonl"
    write_cassette(cassette, [(request("blocks", module="a"), reply("x"))])
    assert ReplayBackend(cassette=str(cassette)).complete(request("blocks", module="b")).text == "x"


def test_same_request_gets_recorded_replies_in_order_then_the_last(tmp_path):
    cassette = tmp_path / "c.jsonl"
    write_cassette(cassette, [(request("same"), reply("first")), (request("other"), reply("o")), (request("same"), reply("second"))])
    backend = ReplayBackend(cassette=str(cassette))
    assert [backend.complete(request("same")).text for _ in range(3)] == ["first", "second", "second"]


def test_sampling_settings_are_part_of_the_key(tmp_path):
    cassette = tmp_path / "c.jsonl"
    write_cassette(cassette, [(request("blocks", temperature=0.0), reply("cold"))])
    backend = ReplayBackend(cassette=str(cassette))
    assert backend.complete(request("blocks", temperature=0.0)).text == "cold"
    with pytest.raises(ReplayMissError, match=r"recorded with temperature=0.0.*asks temperature=0.7"):
        backend.complete(request("blocks", temperature=0.7))


def test_miss_names_cassette_module_message_and_what_to_do(tmp_path):
    cassette = tmp_path / "c.jsonl"
    write_cassette(cassette, [(request("blocks"), reply("x"))])
    missing = request("Stack the red block on the blue one.\nThen  rest." + " pad" * 100, module="plan_repair")
    with pytest.raises(ReplayMissError) as info:
        ReplayBackend(cassette=str(cassette)).complete(missing)
    message = str(info.value)
    assert str(cassette) in message
    assert "'plan_repair'" in message
    assert "Stack the red block on the blue one. Then rest." in message  # on one line
    assert 0 < message.count("pad") < 100  # only the beginning
    assert missing.key() in message
    assert "mode: record" in message and "add a line" in message


def test_scripted_exchange_in_a_cassette_replays_as_scripted(tmp_path):
    cassette = write_lines(tmp_path / "c.jsonl", [
        {"request": {"messages": [{"role": "user", "content": "hi"}]}, "response": {"text": "hand-written"}, "scripted": True},
    ])
    response = ReplayBackend(cassette=cassette).complete(LLMRequest((Message("user", "hi"),)))
    assert response.text == "hand-written" and response.scripted


def test_relative_cassette_path_is_taken_from_the_current_directory(tmp_path, monkeypatch):
    write_cassette(tmp_path / "c.jsonl", [(request("blocks"), reply("x"))])
    monkeypatch.chdir(tmp_path)
    backend = ReplayBackend(cassette="c.jsonl")
    monkeypatch.chdir("/")  # resolved when built, not on each call
    assert backend.path == str(tmp_path / "c.jsonl")
    assert backend.complete(request("blocks")).text == "x"


def test_settings_are_immutable(tmp_path):
    backend = ReplayBackend(mode="scripted", replies=["a"])
    with pytest.raises(attrs.exceptions.FrozenInstanceError):
        backend.mode = "replay"


# --------------------------------------------------------------------------- scripted mode


def test_scripted_replies_come_in_order_whatever_the_request():
    backend = ReplayBackend(mode="scripted", replies=["one", {"text": "two", "note": "why"}])
    first, second = backend.complete(request("a")), backend.complete(request("b", module="other"))
    assert (first.text, second.text) == ("one", "two")
    assert all(r.scripted and r.backend == "replay" and r.model == "scripted" for r in (first, second))


def test_scripted_from_a_cassette_checks_modules(tmp_path):
    cassette = write_lines(tmp_path / "s.jsonl", [
        {"module": "domain_generation", "text": "(define (domain d))"},
        "",
        {"module": "plan_repair", "text": "repaired", "note": "second rollout"},
    ])
    backend = ReplayBackend(cassette=cassette, mode="scripted")
    assert backend.complete(request("x", module="domain_generation")).text == "(define (domain d))"
    with pytest.raises(ReplayMissError) as info:
        backend.complete(request("Fix the plan", module="predicate_update"))
    message = str(info.value)
    assert "reply 2 (line 3)" in message and "'plan_repair'" in message and "'predicate_update'" in message
    assert "Fix the plan" in message and cassette in message
    # The mismatch did not use the reply up.
    assert backend.complete(request("x", module="plan_repair")).text == "repaired"


def test_scripted_running_out_is_a_miss():
    backend = ReplayBackend(mode="scripted", replies=["only"])
    backend.complete(request("a"))
    with pytest.raises(ReplayMissError, match=r"ran out: all 1 were used, and request 2 \(from module 'domain_generation'\)"):
        backend.complete(request("again"))


def test_scripted_needs_one_source(tmp_path):
    with pytest.raises(LLMConfigurationError, match="needs a cassette"):
        ReplayBackend(mode="scripted")
    with pytest.raises(LLMConfigurationError, match="both a cassette and inline replies"):
        ReplayBackend(mode="scripted", cassette=str(tmp_path / "s.jsonl"), replies=["a"])
    with pytest.raises(LLMConfigurationError, match="mode: scripted"):
        ReplayBackend(cassette=str(tmp_path / "s.jsonl"), replies=["a"])


# --------------------------------------------------------------------------- record mode


def test_record_wraps_a_backend_and_the_cassette_replays_identically(tmp_path):
    cassette = tmp_path / "runs" / "rec.jsonl"  # the directory is created
    recorder = ReplayBackend(
        cassette=str(cassette), mode="record", record_backend="replay",
        record_settings={"mode": "scripted", "replies": ["alpha", "beta", "gamma"]},
    )
    asked = [request("one"), request("two", module="plan_repair", temperature=0.0), request("one")]
    recorded = [recorder.complete(r) for r in asked]
    assert [r.text for r in recorded] == ["alpha", "beta", "gamma"]
    lines = [json.loads(line) for line in cassette.read_text().splitlines()]
    assert len(lines) == 3
    assert lines[1]["key"] == asked[1].key() and lines[1]["module"] == "plan_repair"
    assert all(line["scripted"] for line in lines)  # the wrapped replies were scripted

    player = ReplayBackend(cassette=str(cassette))
    replayed = [player.complete(r) for r in asked]
    assert [r.text for r in replayed] == ["alpha", "beta", "gamma"]
    assert all(r.scripted for r in replayed)


def test_record_appends_to_an_existing_cassette(tmp_path):
    cassette = tmp_path / "rec.jsonl"
    for text in ("first", "second"):
        ReplayBackend(
            cassette=str(cassette), mode="record", record_backend="replay",
            record_settings={"mode": "scripted", "replies": [text]},
        ).complete(request(text))
    player = ReplayBackend(cassette=str(cassette))
    assert player.complete(request("first")).text == "first"
    assert player.complete(request("second")).text == "second"


def test_recorded_live_reply_is_not_scripted(tmp_path):
    cassette = tmp_path / "c.jsonl"
    write_cassette(cassette, [exchange_to_json(request("a"), reply("live"))])
    assert json.loads(cassette.read_text())["scripted"] is False
    assert ReplayBackend(cassette=str(cassette)).complete(request("a")).scripted is False


def test_record_needs_a_backend_to_record_from(tmp_path):
    with pytest.raises(LLMConfigurationError, match="record_backend"):
        ReplayBackend(cassette=str(tmp_path / "c.jsonl"), mode="record")
    with pytest.raises(LLMConfigurationError, match="record_settings"):
        ReplayBackend(cassette=str(tmp_path / "c.jsonl"), mode="record", record_backend="replay",
                      record_settings={"no_such_setting": 1})


# --------------------------------------------------------------------------- bad cassettes


def test_unknown_mode():
    with pytest.raises(LLMConfigurationError, match="unknown mode 'replya'"):
        ReplayBackend(cassette="x.jsonl", mode="replya")


def test_missing_cassette_says_how_to_make_one(tmp_path):
    with pytest.raises(LLMConfigurationError, match="does not exist") as info:
        ReplayBackend(cassette=str(tmp_path / "nope.jsonl"))
    assert "mode: record" in str(info.value)


GOOD = {"request": {"messages": [{"role": "user", "content": "hi"}]}, "response": {"text": "ok"}}


@pytest.mark.parametrize(
    "bad, expected",
    [
        ("{not json", "invalid JSON"),
        ('["a list"]', "must be a JSON object"),
        ({"request": GOOD["request"]}, 'missing "response"'),
        ({"response": {"text": "ok"}}, 'needs "request"'),
        ({"request": {"messages": []}, "response": {"text": "ok"}}, '"messages"'),
        ({"request": {"messages": [{"role": "user"}]}, "response": {"text": "ok"}}, "request message 0"),
        ({**GOOD, "key": "stale"}, "does not match"),
        ({**GOOD, "scripted": "yes"}, '"scripted" must be true or false'),
        ({**GOOD, "response": {"text": "ok", "usage": {"prompt_tokens": -1}}}, "non-negative"),
    ],
)
def test_malformed_cassette_names_file_and_line(tmp_path, bad, expected):
    cassette = write_lines(tmp_path / "bad.jsonl", [GOOD, "", bad])
    with pytest.raises(LLMConfigurationError, match=expected) as info:
        ReplayBackend(cassette=cassette)
    assert f"{cassette}:3:" in str(info.value)


def test_malformed_script_names_file_and_line(tmp_path):
    cassette = write_lines(tmp_path / "bad.jsonl", ['"fine"', '{"note": "no text"}'])
    with pytest.raises(LLMConfigurationError, match=r"bad.jsonl:2: a scripted reply is"):
        ReplayBackend(cassette=cassette, mode="scripted")
    with pytest.raises(LLMConfigurationError, match=r"inline reply:2:"):
        ReplayBackend(mode="scripted", replies=["fine", 3])


def test_key_alone_is_enough(tmp_path):
    asked = request("blocks")
    cassette = write_lines(tmp_path / "c.jsonl", [{"key": asked.key(), "response": {"text": "by key"}}])
    assert ReplayBackend(cassette=cassette).complete(asked).text == "by key"
