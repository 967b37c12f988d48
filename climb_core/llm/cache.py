"""A disk cache of model exchanges, keyed by the full request.

A rerun of an evaluation through the cache makes no model calls and gives the same
results; the cache can be exported as a replay cassette. Each entry is one JSON file,
written atomically, so parallel workers and killed runs never leave a torn entry.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any, Mapping

import attrs

from climb_core.llm.replay_backend import exchange_to_json
from climb_core.types import LLMRequest, LLMResponse, TokenUsage


def backend_identity(backend: str, settings: Mapping[str, Any]) -> str:
    """What, besides the request, decides a reply: the backend and its settings."""
    return json.dumps({"backend": backend, "settings": dict(settings)}, sort_keys=True, default=str)


@attrs.define
class CachedBackend:
    """Answers a request from the cache when an identical one was answered before, else
    asks ``inner`` and stores the exchange.

    :param inner: the backend to ask on a miss.
    :param directory: where entries go (one file per exchange).
    :param identity: the backend and its settings (:func:`backend_identity`); requests
        to different models never share entries.
    """

    inner: Any
    directory: str
    identity: str = ""
    hits: int = 0
    misses: int = 0

    def _path(self, request: LLMRequest) -> Path:
        digest = hashlib.sha256((self.identity + "\n" + request.key()).encode()).hexdigest()[:32]
        return Path(self.directory, digest[:2], digest + ".json")

    def complete(self, request: LLMRequest) -> LLMResponse:
        """The cached reply, or the inner backend's (stored for next time)."""
        path = self._path(request)
        if path.is_file():
            try:
                data = json.loads(path.read_text())
                r = data["response"]
                self.hits += 1
                return LLMResponse(r["text"], TokenUsage(**r.get("usage", {})), r.get("model", ""), r.get("backend", ""),
                                   bool(data.get("scripted")), 0.0, cached=True)
            except (ValueError, KeyError, TypeError):
                pass  # a damaged entry is asked again and rewritten
        response = self.inner.complete(request)
        self.misses += 1
        entry = exchange_to_json(request, response)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-")
        with os.fdopen(fd, "w") as fh:
            json.dump(entry, fh)
        os.replace(tmp, path)
        return response


def export_cassette(directory: str | os.PathLike, out: str | os.PathLike) -> int:
    """Write every cached exchange as one replay cassette (JSON lines); the count."""
    entries = []
    for path in sorted(Path(directory).rglob("*.json")):
        try:
            entries.append(json.loads(path.read_text()))
        except ValueError:
            continue
    from climb_core.llm.replay_backend import write_cassette

    write_cassette(out, entries)
    return len(entries)


__all__ = ["CachedBackend", "backend_identity", "export_cassette"]
