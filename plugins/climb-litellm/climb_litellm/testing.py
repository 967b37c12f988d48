"""A minimal OpenAI-compatible chat-completions server for tests.

It answers ``POST .../chat/completions`` on ``127.0.0.1`` with scripted replies and
records every request, so a test can drive a real HTTP round trip through litellm (or
any OpenAI client) without network or keys::

    with OpenAICompatibleServer(["(define (domain d))"]) as server:
        backend = LiteLLMBackend(model="openai/test", api_base=server.url)
        ...
        assert server.requests[0].body["temperature"] == 0.0

Only the standard library is used, so the core's loop tests can reuse it.
"""

from __future__ import annotations

import http.server
import json
import threading
import time
from typing import Any, Callable, Iterable, Mapping

import attrs

#: A scripted reply is the completion text, or a dict with any of: ``status`` (default
#: 200; another status answers an OpenAI-style error carrying ``message``), ``text`` and
#: ``usage`` (``{"prompt_tokens": .., "completion_tokens": ..}``) for a completion,
#: ``body`` (a dict sent as JSON, or a string sent as is) to send exactly that, and
#: ``delay_s`` to wait before answering (to provoke timeouts).
Reply = "str | Mapping[str, Any]"


@attrs.frozen
class RecordedRequest:
    """One request the server received: its path, headers (names in lower case) and JSON body."""

    path: str
    headers: Mapping[str, str]
    body: Any


def completion_body(text: str, model: str = "test-model", prompt_tokens: int = 11, completion_tokens: int = 7) -> dict:
    """An OpenAI chat-completion response body carrying ``text``."""
    return {
        "id": "chatcmpl-test",
        "object": "chat.completion",
        "created": int(time.time()),
        "model": model,
        "choices": [
            {
                "index": 0,
                "message": {"role": "assistant", "content": text},
                "finish_reason": "stop",
            }
        ],
        "usage": {
            "prompt_tokens": prompt_tokens,
            "completion_tokens": completion_tokens,
            "total_tokens": prompt_tokens + completion_tokens,
        },
    }


def _error_body(status: int, message: str) -> dict:
    return {"error": {"message": message, "type": "test_error", "code": status}}


class OpenAICompatibleServer:
    """A chat-completions server in a background thread, used as a context manager.

    :param replies: the replies in order (see :data:`Reply`), or a callable taking the
        request body (a dict) and returning a reply. When a list runs out, the server
        answers 500 with a message saying so, so a test that asks too often fails loudly.
    :param model: the model name the completions report.

    ``url`` is the base URL to give a client (``http://127.0.0.1:<port>/v1``);
    ``requests`` lists what was received, in order.
    """

    def __init__(
        self,
        replies: Iterable[Any] | Callable[[dict], Any] = (),
        model: str = "test-model",
    ) -> None:
        self._script = replies if callable(replies) else list(replies)
        self.model = model
        self.requests: list[RecordedRequest] = []
        self._lock = threading.Lock()
        self._served = 0
        self._httpd: http.server.ThreadingHTTPServer | None = None
        self._thread: threading.Thread | None = None

    # ------------------------------------------------------------------ lifecycle

    def __enter__(self) -> "OpenAICompatibleServer":
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start(self) -> None:
        """Listen on a free port of 127.0.0.1 and serve in a daemon thread."""
        server = self

        class Handler(http.server.BaseHTTPRequestHandler):
            # HTTP/1.1 keeps connections alive, as real servers do; clients pool them.
            protocol_version = "HTTP/1.1"

            def do_POST(self) -> None:  # noqa: N802 (http.server's naming)
                length = int(self.headers.get("Content-Length") or 0)
                raw = self.rfile.read(length) if length else b""
                try:
                    body = json.loads(raw or b"{}")
                except json.JSONDecodeError:
                    body = raw.decode("utf-8", "replace")
                headers = {k.lower(): v for k, v in self.headers.items()}
                status, payload, delay = server._answer(self.path, headers, body)
                if delay:
                    time.sleep(delay)
                data = payload.encode() if isinstance(payload, str) else json.dumps(payload).encode()
                try:
                    self.send_response(status)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(data)))
                    self.end_headers()
                    self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):
                    pass  # the client gave up (a timeout test); nothing to tell it

            def log_message(self, format: str, *args: Any) -> None:
                pass  # keep test output clean

        self._httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self._httpd.daemon_threads = True
        # A short poll interval makes stop() quick (shutdown waits for one poll).
        self._thread = threading.Thread(
            target=self._httpd.serve_forever, kwargs={"poll_interval": 0.05}, name="openai-test-server", daemon=True
        )
        self._thread.start()

    def stop(self) -> None:
        """Stop serving and close the socket."""
        if self._httpd is not None:
            self._httpd.shutdown()
            self._httpd.server_close()
            self._httpd = None
        if self._thread is not None:
            self._thread.join(timeout=5)
            self._thread = None

    # ------------------------------------------------------------------ answers

    @property
    def port(self) -> int:
        """The port the server listens on."""
        if self._httpd is None:
            raise RuntimeError("the server is not running; use it as a context manager")
        return self._httpd.server_address[1]

    @property
    def url(self) -> str:
        """The base URL an OpenAI client takes (``api_base``), ending in ``/v1``."""
        return f"http://127.0.0.1:{self.port}/v1"

    def _answer(self, path: str, headers: dict, body: Any) -> tuple[int, Any, float]:
        with self._lock:
            self.requests.append(RecordedRequest(path, headers, body))
            index = self._served
            self._served += 1
        if not path.rstrip("/").endswith("/chat/completions"):
            return 404, _error_body(404, f"this test server only serves /chat/completions, not {path}"), 0.0
        if callable(self._script):
            reply = self._script(body)
        elif index < len(self._script):
            reply = self._script[index]
        else:
            return 500, _error_body(500, f"the test server has {len(self._script)} scripted replies; request {index + 1} asked for another"), 0.0
        return self._reply(reply)

    def _reply(self, reply: Any) -> tuple[int, Any, float]:
        if isinstance(reply, str):
            return 200, completion_body(reply, self.model), 0.0
        if not isinstance(reply, Mapping):
            raise TypeError(f"a scripted reply is a string or a dict, not {reply!r}")
        status = int(reply.get("status", 200))
        delay = float(reply.get("delay_s", 0.0))
        if "body" in reply:
            return status, reply["body"], delay
        if status == 200:
            usage = reply.get("usage", {})
            return 200, completion_body(reply.get("text", ""), self.model, **usage), delay
        return status, _error_body(status, reply.get("message", f"scripted error {status}")), delay
