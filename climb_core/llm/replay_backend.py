"""The ``replay`` language-model backend: CLIMB without network or keys.

A *cassette* is a JSON-lines file. The backend has three modes:

``replay``
    Each line is one recorded exchange::

        {"key": "<LLMRequest.key()>", "module": "domain_generation",
         "request": {"messages": [{"role": "user", "content": "..."}], "temperature": 0.0, "max_tokens": null},
         "response": {"text": "...", "usage": {"prompt_tokens": 12, "completion_tokens": 40}, "model": "gpt-4o"},
         "scripted": false}

    A request is answered by the exchange with the same key (its messages and sampling
    settings). When a cassette holds several exchanges for one key, a request asked
    again gets them in the recorded order; once they are used up it keeps getting the
    last one. ``key`` may be left out of a hand-written line: it is computed from
    ``request``. A request the cassette lacks raises :class:`ReplayMissError`.
    ``usage`` may also say ``cached_prompt_tokens``: how many prompt tokens the
    provider read from its prompt cache.

``scripted``
    Each line is the next reply, in order, whatever the request: a JSON string, or
    ``{"text": "...", "module": "plan_repair", "note": "why this reply"}``. When
    ``module`` is given the request must come from that module. Replies may also be
    passed directly as ``replies=[...]`` (tests, Python users) instead of a cassette.

``record``
    Every request goes to another backend (``record_backend``, built with
    ``record_settings``) and the exchange is appended to the cassette, one line per
    exchange, flushed to disk before the reply is returned, so a crash loses at most
    the exchange in flight.

Replies written by a person (scripted mode, or a cassette line saying
``"scripted": true``) come back with ``LLMResponse.scripted`` set, so reports can say
that no model produced them.
"""

from __future__ import annotations

import json
import os
import tempfile
import threading
from typing import Any, Iterable, Mapping

import attrs

from climb_core.errors import ClimbError, LLMConfigurationError, ReplayMissError
from climb_core.types import LLMRequest, LLMResponse, Message, TokenUsage

#: The modes of :class:`ReplayBackend`.
MODES = ("replay", "scripted", "record")

#: How much of the last user message a miss error shows.
_SNIPPET_CHARS = 160


# --------------------------------------------------------------------------- cassette lines


def request_to_json(request: LLMRequest) -> dict:
    """The ``request`` part of a cassette line: what determines the reply."""
    return {
        "messages": [{"role": m.role, "content": m.content} for m in request.messages],
        "temperature": request.temperature,
        "max_tokens": request.max_tokens,
    }


def exchange_to_json(request: LLMRequest, response: LLMResponse) -> dict:
    """One cassette line (as a dict) for a request and the reply it got."""
    return {
        "key": request.key(),
        "module": request.module,
        "request": request_to_json(request),
        "response": {
            "text": response.text,
            "usage": {
                "prompt_tokens": response.usage.prompt_tokens,
                "completion_tokens": response.usage.completion_tokens,
                # Written only when the provider read part of the prompt from its cache.
                **({"cached_prompt_tokens": response.usage.cached_prompt_tokens}
                   if response.usage.cached_prompt_tokens else {}),
            },
            "model": response.model,
            "backend": response.backend,
        },
        "scripted": bool(response.scripted),
    }


def _line_of(exchange: Any) -> str:
    if isinstance(exchange, tuple) and len(exchange) == 2:
        exchange = exchange_to_json(*exchange)
    if not isinstance(exchange, Mapping):
        raise TypeError(f"an exchange is a dict or a (LLMRequest, LLMResponse) pair, not {exchange!r}")
    # One line per exchange: json.dumps escapes the newlines inside strings.
    return json.dumps(dict(exchange), ensure_ascii=False)


def write_cassette(path: str | os.PathLike, exchanges: Iterable[Any]) -> None:
    """Write a whole cassette atomically: a crash leaves the old file or the new one.

    :param exchanges: cassette lines as dicts (see the module docstring, or scripted
        replies for ``mode: scripted``), or ``(LLMRequest, LLMResponse)`` pairs.
    """
    path = os.path.abspath(os.fspath(path))
    directory = os.path.dirname(path)
    os.makedirs(directory, exist_ok=True)
    lines = [_line_of(e) for e in exchanges]
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=".cassette-", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.writelines(line + "\n" for line in lines)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def append_exchange(path: str | os.PathLike, request: LLMRequest, response: LLMResponse) -> None:
    """Append one exchange to a cassette and make sure it is on disk before returning.

    The line is written in a single ``write`` in append mode, then flushed and synced,
    so readers never see half an exchange unless the machine dies mid-write.
    """
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, exist_ok=True)
    with open(path, "a", encoding="utf-8") as f:
        f.write(_line_of((request, response)) + "\n")
        f.flush()
        os.fsync(f.fileno())


def _last_user_text(request: LLMRequest) -> str:
    """The beginning of the last user message, on one line, for error messages."""
    for message in reversed(request.messages):
        if message.role == "user":
            text = " ".join(message.content.split())
            return text if len(text) <= _SNIPPET_CHARS else text[:_SNIPPET_CHARS] + "…"
    return "(the request has no user message)"


def _module_of(request: LLMRequest) -> str:
    return repr(request.module) if request.module else "(unnamed)"


# --------------------------------------------------------------------------- reading cassettes


@attrs.frozen
class _Recorded:
    """One reply read from a cassette, with where it came from (for errors)."""

    response: LLMResponse
    line: int
    module: str = ""
    note: str = ""


def _bad(path: str, line: int, what: str) -> LLMConfigurationError:
    return LLMConfigurationError(
        f"{path}:{line}: {what}",
        hint="fix or delete that line; each line of a cassette is one JSON object (see climb_core/llm/replay_backend.py)",
    )


def _read_json_lines(path: str) -> list[tuple[int, Any]]:
    """Every non-blank line of ``path`` parsed as JSON, with its 1-based line number."""
    try:
        with open(path, encoding="utf-8") as f:
            raw_lines = f.read().splitlines()
    except FileNotFoundError:
        raise LLMConfigurationError(
            f"replay cassette {path} does not exist",
            hint="check llm.cassette, or create it by running once with llm.mode: record",
        ) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise LLMConfigurationError(f"cannot read replay cassette {path}: {exc}") from exc
    parsed = []
    for number, text in enumerate(raw_lines, start=1):
        if not text.strip():
            continue  # blank lines separate groups in hand-written cassettes
        try:
            parsed.append((number, json.loads(text)))
        except json.JSONDecodeError as exc:
            raise _bad(path, number, f"invalid JSON at column {exc.colno}: {exc.msg}") from None
    return parsed


def _usage(path: str, line: int, value: Any) -> TokenUsage:
    if value is None:
        return TokenUsage()
    if not isinstance(value, Mapping):
        raise _bad(path, line, f'"usage" must be an object with prompt_tokens and completion_tokens, not {value!r}')
    counts = {}
    for field in ("prompt_tokens", "completion_tokens", "cached_prompt_tokens"):
        count = value.get(field, 0)
        if not isinstance(count, int) or isinstance(count, bool) or count < 0:
            raise _bad(path, line, f'usage "{field}" must be a non-negative integer, not {count!r}')
        counts[field] = count
    return TokenUsage(**counts)


def _request_from_json(path: str, line: int, value: Any) -> LLMRequest:
    if not isinstance(value, Mapping):
        raise _bad(path, line, f'"request" must be an object with "messages", not {value!r}')
    messages = value.get("messages")
    if not isinstance(messages, list) or not messages:
        raise _bad(path, line, '"request" needs "messages": a non-empty list of {"role": ..., "content": ...}')
    parsed = []
    for i, m in enumerate(messages):
        if not (isinstance(m, Mapping) and isinstance(m.get("role"), str) and isinstance(m.get("content"), str)):
            raise _bad(path, line, f"request message {i} must be {{\"role\": str, \"content\": str}}, not {m!r}")
        parsed.append(Message(m["role"], m["content"]))
    temperature = value.get("temperature")
    if temperature is not None and (isinstance(temperature, bool) or not isinstance(temperature, (int, float))):
        raise _bad(path, line, f'request "temperature" must be a number or null, not {temperature!r}')
    max_tokens = value.get("max_tokens")
    if max_tokens is not None and (isinstance(max_tokens, bool) or not isinstance(max_tokens, int)):
        raise _bad(path, line, f'request "max_tokens" must be an integer or null, not {max_tokens!r}')
    # Kept as written: JSON keeps 0 and 0.0 apart, and so does LLMRequest.key().
    return LLMRequest(tuple(parsed), temperature, max_tokens)


def _load_exchanges(path: str) -> tuple[dict[str, list[_Recorded]], dict[str, list[LLMRequest]]]:
    """Read a replay cassette: replies by key, and requests by conversation (for hints)."""
    by_key: dict[str, list[_Recorded]] = {}
    by_conversation: dict[tuple, list[LLMRequest]] = {}
    for line, entry in _read_json_lines(path):
        if not isinstance(entry, Mapping):
            raise _bad(path, line, f"an exchange must be a JSON object, not {type(entry).__name__}")
        response = entry.get("response")
        if not isinstance(response, Mapping) or "text" not in response:
            raise _bad(path, line, 'missing "response": {"text": "...", ...} (the recorded reply)')
        if not isinstance(response["text"], str):
            raise _bad(path, line, f'the response "text" must be a string, not {response["text"]!r}')
        scripted = entry.get("scripted", False)
        if not isinstance(scripted, bool):
            raise _bad(path, line, f'"scripted" must be true or false, not {scripted!r}')
        key = entry.get("key")
        if key is not None and not isinstance(key, str):
            raise _bad(path, line, f'"key" must be a string, not {key!r}')
        request = None
        if "request" in entry:
            request = _request_from_json(path, line, entry["request"])
            if key is None:
                key = request.key()
            elif key != request.key():
                # A hand-edited request with a stale key would never match; say so.
                raise _bad(
                    path, line,
                    f'"key" {key} does not match its "request" (which digests to {request.key()}); '
                    'was the request edited? delete the "key" field to have it computed',
                )
        if key is None:
            raise _bad(path, line, 'an exchange needs "request" (or at least its "key")')
        model = response.get("model", "")
        recorded = LLMResponse(
            text=response["text"],
            usage=_usage(path, line, response.get("usage")),
            model=model if isinstance(model, str) else str(model),
            backend="replay",
            scripted=scripted,
        )
        module = entry.get("module") or ""
        by_key.setdefault(key, []).append(_Recorded(recorded, line, str(module)))
        if request is not None:
            by_conversation.setdefault(_conversation(request), []).append(request)
    return by_key, by_conversation


def _conversation(request: LLMRequest) -> tuple:
    return tuple((m.role, m.content) for m in request.messages)


def _script_entry(source: str, line: int, entry: Any) -> _Recorded:
    """One scripted reply from a cassette line or a ``replies`` item."""
    if isinstance(entry, str):
        entry = {"text": entry}
    if not isinstance(entry, Mapping) or not isinstance(entry.get("text"), str):
        raise _bad(source, line, 'a scripted reply is a string or {"text": "...", "module": "...", "note": "..."}')
    module = entry.get("module") or ""
    if not isinstance(module, str):
        raise _bad(source, line, f'"module" must be a string, not {module!r}')
    response = LLMResponse(
        text=entry["text"],
        usage=_usage(source, line, entry.get("usage")),
        model="scripted",
        backend="replay",
        scripted=True,
    )
    return _Recorded(response, line, module, str(entry.get("note") or ""))


# --------------------------------------------------------------------------- the backend


class _State:
    """What a backend learns and changes as it runs (the settings stay frozen)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.path = ""  # the cassette, absolute
        self.by_key: dict[str, list[_Recorded]] = {}
        self.used: dict[str, int] = {}  # replies handed out per key
        self.by_conversation: dict[tuple, list[LLMRequest]] = {}
        self.script: list[_Recorded] = []
        self.position = 0  # the next scripted reply
        self.wrapped: Any = None  # the backend record mode forwards to


def _to_tuple(value: list[str | dict] | None) -> tuple | None:
    if isinstance(value, (str, Mapping)):
        value = [value]  # one reply given bare, not a list of one
    return None if value is None else tuple(value)


def _to_dict(value: dict | None) -> dict:
    # Copied so a caller's later edits cannot leak in.
    return dict(value or {})


@attrs.frozen
class ReplayBackend:
    """Replays recorded or scripted exchanges from a JSON-lines cassette, offline.

    :param cassette: the cassette file; a relative path is taken from the current
        directory when the backend is built.
    :param mode: ``replay`` (answer by request key), ``scripted`` (answer in order) or
        ``record`` (ask ``record_backend`` and append each exchange to the cassette).
    :param replies: scripted replies given directly (strings or
        ``{"text", "module", "note"}`` dicts), instead of a cassette; scripted mode only.
    :param record_backend: the registered LLM backend record mode forwards to (``litellm``).
    :param record_settings: the settings that backend is built with.

    See the module docstring for the cassette format.
    """

    cassette: str | None = None
    mode: str = "replay"
    replies: tuple | None = attrs.field(default=None, converter=_to_tuple)
    record_backend: str | None = None
    record_settings: dict = attrs.field(default=None, converter=_to_dict)
    _state: _State = attrs.field(init=False, factory=_State, repr=False, eq=False)

    def __attrs_post_init__(self) -> None:
        if self.mode not in MODES:
            raise LLMConfigurationError(
                f"replay backend: unknown mode {self.mode!r}",
                hint=f"llm.mode is one of {', '.join(MODES)}",
            )
        if self.replies is not None and self.mode != "scripted":
            raise LLMConfigurationError(
                f"replay backend: replies are given inline, but mode is {self.mode!r}",
                hint="inline replies are a script: set mode: scripted",
            )
        if self.mode == "scripted" and self.replies is not None:
            if self.cassette is not None:
                raise LLMConfigurationError(
                    "replay backend: both a cassette and inline replies are given",
                    hint="give the script one way: cassette: file.jsonl, or replies: [...]",
                )
            self._state.path = "(inline replies)"
            self._state.script = [_script_entry("inline reply", i + 1, r) for i, r in enumerate(self.replies)]
            return
        if not self.cassette:
            raise LLMConfigurationError(
                f"replay backend (mode {self.mode}) needs a cassette file",
                hint="set llm.cassette to a .jsonl file" + (", or give replies: [...]" if self.mode == "scripted" else ""),
            )
        self._state.path = os.path.abspath(os.path.expanduser(self.cassette))
        if self.mode == "replay":
            self._state.by_key, self._state.by_conversation = _load_exchanges(self._state.path)
        elif self.mode == "scripted":
            self._state.script = [_script_entry(self._state.path, n, e) for n, e in _read_json_lines(self._state.path)]
        else:
            self._state.wrapped = self._build_wrapped()

    def _build_wrapped(self) -> Any:
        if not self.record_backend:
            raise LLMConfigurationError(
                "replay backend in record mode needs the backend to record from",
                hint="set llm.record_backend (e.g. litellm) and llm.record_settings (e.g. {model: gpt-4o-2024-08-06})",
            )
        from climb_core.plugins import get_host

        registration = get_host().get("llm_backend", self.record_backend)
        try:
            return registration.factory(**self.record_settings)
        except ClimbError:
            raise
        except TypeError as exc:
            # Usually a setting the wrapped backend does not take.
            raise LLMConfigurationError(
                f"replay backend: cannot build record_backend {self.record_backend!r} with "
                f"record_settings {self.record_settings!r}: {exc}",
                hint="check llm.record_settings against that backend's settings",
            ) from exc

    @property
    def path(self) -> str:
        """The cassette's absolute path (``(inline replies)`` for an inline script)."""
        return self._state.path

    def complete(self, request: LLMRequest) -> LLMResponse:
        """Answer ``request`` from the cassette (or, recording, from the wrapped backend)."""
        if self.mode == "replay":
            return self._replay(request)
        if self.mode == "scripted":
            return self._scripted(request)
        return self._record(request)

    # ------------------------------------------------------------------ modes

    def _replay(self, request: LLMRequest) -> LLMResponse:
        state = self._state
        key = request.key()
        with state.lock:
            recorded = state.by_key.get(key)
            if not recorded:
                raise self._miss(request, key)
            index = state.used.get(key, 0)
            state.used[key] = index + 1
        # Past the last recorded reply, the same request keeps getting the last one.
        return recorded[min(index, len(recorded) - 1)].response

    def _miss(self, request: LLMRequest, key: str) -> ReplayMissError:
        message = (
            f"replay cassette {self._state.path} has no reply for a request from module "
            f"{_module_of(request)} (key {key}); its last user message begins: {_last_user_text(request)!r}"
        )
        # The commonest near miss: the same conversation with other sampling settings.
        near = self._state.by_conversation.get(_conversation(request), [])
        if near:
            settings = ", ".join(sorted({f"temperature={r.temperature}, max_tokens={r.max_tokens}" for r in near}))
            message += (
                f". The cassette has this conversation recorded with {settings}, but the request asks "
                f"temperature={request.temperature}, max_tokens={request.max_tokens}"
            )
        return ReplayMissError(
            message,
            hint=(
                "record it: run with llm.mode: record and llm.record_backend (e.g. litellm), which appends "
                f'to the cassette; or add a line {{"key": "{key}", "request": ..., "response": {{"text": "..."}}}} by hand'
            ),
        )

    def _scripted(self, request: LLMRequest) -> LLMResponse:
        state = self._state
        with state.lock:
            position = state.position
            if position >= len(state.script):
                raise ReplayMissError(
                    f"scripted replies {state.path} ran out: all {len(state.script)} were used, and request "
                    f"{position + 1} (from module {_module_of(request)}) asks for another; its last user "
                    f"message begins: {_last_user_text(request)!r}",
                    hint="add a reply to the end of the script, or check why the run asks more often than expected",
                )
            entry = state.script[position]
            if entry.module and entry.module != request.module:
                where = f" (line {entry.line})" if self.replies is None else ""
                raise ReplayMissError(
                    f"scripted replies {state.path}: reply {position + 1}{where} is for module "
                    f"{entry.module!r}, but request {position + 1} comes from module {_module_of(request)}; "
                    f"its last user message begins: {_last_user_text(request)!r}",
                    hint="the run asked the modules in another order than the script expects; "
                    "reorder the script or fix its module fields",
                )
            state.position = position + 1
        return entry.response

    def _record(self, request: LLMRequest) -> LLMResponse:
        response = self._state.wrapped.complete(request)
        with self._state.lock:  # one writer at a time keeps lines whole
            append_exchange(self._state.path, request, response)
        return response
