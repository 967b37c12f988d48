"""What decides the outcome of an evaluation unit, written down and digested.

A result is reused on resume only when it answered the same question: the same
components with the same settings, the same method settings and the same model. The
*description* of a unit is that question as plain data (files a setting points at are
replaced by a digest of their content, so moving the project, or shipping the files to
a cluster node, keeps the description); its *fingerprint* is a short digest of it.
Where a unit runs (its run and store directories) and secrets (API keys) are left out:
they do not change what the unit's answer is.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import attrs

#: Settings of a method rather than of the setup: they differ between the methods of one sweep.
METHOD_KEYS = ("method", "climb.max_rollouts", "climb.continual", "tasks")

#: Where a sweep directory keeps the description of every fingerprint its results carry.
FINGERPRINTS_FILE = "fingerprints.json"


def _is_secret(key: str) -> bool:
    key = key.lower()
    return key in ("key", "token", "secret", "password") or key.endswith(("_key", "_token", "_secret", "_password"))


def path_digest(path: str | os.PathLike) -> str:
    """A digest of a file's bytes, or of a folder's files (names and contents)."""
    path = Path(path)
    h = hashlib.sha256()
    if path.is_file():
        h.update(path.read_bytes())
    else:
        for f in sorted(p for p in path.rglob("*") if p.is_file() and "__pycache__" not in p.parts):
            h.update(f.relative_to(path).as_posix().encode() + b"\0" + hashlib.sha256(f.read_bytes()).digest())
    return h.hexdigest()[:16]


def resolved_settings(settings: Mapping[str, Any], base_dir: str) -> dict[str, Any]:
    """A component's settings as they decide its behaviour: a path to an existing file or
    folder becomes ``"file sha256:<digest>"`` (its content, not its name or location),
    secrets go."""
    from climb_core.system.compose import _is_path_setting

    out: dict[str, Any] = {}
    for key, value in settings.items():
        if _is_secret(key):
            continue
        if _is_path_setting(key) and isinstance(value, str) and value:
            target = Path(base_dir, value) if not os.path.isabs(value) else Path(value)
            if target.exists():
                value = f"{'file' if target.is_file() else 'folder'} sha256:{path_digest(target)}"
        out[key] = value
    return out


def describe(spec, continual_tasks: Sequence[str] | None = None, model: str = "") -> dict[str, Any]:
    """The description of a unit of ``spec`` (a loaded :class:`climb_core.system.spec.Spec`
    with the unit's overrides applied).

    :param model: the model the language-model backend asks, where the spec's settings
        do not say (``climb_core.evaluation.sweep.model_name``).
    :param continual_tasks: the task sequence of a unit whose model is kept from task
        to task: each task's result depends on the tasks before it.
    """
    components = {role: {"backend": c.backend, **resolved_settings(c.settings, spec.base_dir)}
                  for role, c in sorted(spec.components.items())}
    llm = spec.components.get("llm")
    climb = {k: v for k, v in attrs.asdict(spec.climb).items() if k != "store"}
    out: dict[str, Any] = {
        "method": spec.method,
        "model": model or str((llm.settings.get("model") or llm.backend) if llm else ""),
        "components": components,
        "climb": climb,
    }
    if spec.domain is not None:
        out["domain"] = spec.domain if spec.domain == "ground-truth" else f"sha256:{path_digest(spec.domain)}"
    if continual_tasks is not None:
        out["tasks"] = list(continual_tasks)
    return out


def digest(description: Mapping[str, Any]) -> str:
    """The fingerprint of a description."""
    return hashlib.sha256(json.dumps(description, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _flat(data: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(data, Mapping):
        out: dict[str, Any] = {}
        for k, v in data.items():
            out.update(_flat(v, f"{prefix}{k}."))
        return out
    return {prefix[:-1]: data}


def setup_of(description: Mapping[str, Any]) -> dict[str, Any]:
    """The description without what the method sets: what the methods of one sweep share."""
    flat = _flat(description)
    return {k: v for k, v in flat.items() if k not in METHOD_KEYS}


def differences(before: Mapping[str, Any], now: Mapping[str, Any], limit: int = 4) -> str:
    """What differs between two descriptions, for people: ``llm.model: 'a' before, 'b' now``."""
    a, b = _flat(before), _flat(now)
    changed = [k for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
    if "model" in changed and any(k.endswith(".model") for k in changed):
        changed.remove("model")  # the llm's own setting says it already
    lines = []
    for key in changed:
        where = key.removeprefix("components.")
        lines.append(f"{where}: {a.get(key, '(not set)')!r} before, {b.get(key, '(not set)')!r} now")
    more = f" (and {len(lines) - limit} more)" if len(lines) > limit else ""
    return "; ".join(lines[:limit]) + more if lines else "nothing recorded differs"


# --------------------------------------------------------------------------- the sweep directory's record


def read_fingerprints(directory: str | os.PathLike) -> dict[str, dict[str, Any]]:
    """Fingerprint -> ``{"method", "suite", "setup", "description"}`` for a sweep directory."""
    path = Path(directory, FINGERPRINTS_FILE)
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def record_fingerprints(directory: str | os.PathLike, entries: Mapping[str, Mapping[str, Any]]) -> None:
    """Add ``entries`` to the directory's record (atomically: a killed run leaves the old one)."""
    data = read_fingerprints(directory)
    for fp, entry in entries.items():
        if fp not in data:  # kept in the order first seen: reports number setups by it
            data[fp] = {**entry, "setup": digest(setup_of(entry["description"]))}
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=".tmp-")
    with os.fdopen(fd, "w") as fh:
        json.dump(data, fh, indent=2, default=str)
    os.replace(tmp, Path(directory, FINGERPRINTS_FILE))


def label_setups(rows: Iterable, directory: str | os.PathLike) -> tuple[list, list[str]]:
    """Rows whose suite was swept under more than one setup (results added with
    ``--alongside``) get the setup in their suite label, ``blocksworld (setup 2)``, so
    a report keeps them apart; also a note per such setup saying how it differs.
    """
    rows = list(rows)
    record = read_fingerprints(directory)
    setups: dict[str, list[str]] = {}  # suite -> setups, in the order they were recorded
    for fp, entry in record.items():
        setups.setdefault(entry.get("suite", ""), [])
        if entry.get("setup") not in setups[entry.get("suite", "")]:
            setups[entry.get("suite", "")].append(entry.get("setup"))
    seen: dict[tuple[str, str], set[str]] = {}
    for r in rows:
        seen.setdefault((r.method, r.suite), set()).add(r.fingerprint)
    mixed = {s for (_, s), fps in seen.items() if len(fps) > 1}
    if not mixed:
        return rows, []
    first_of = {}  # setup -> a description of it
    for entry in record.values():
        first_of.setdefault(entry.get("setup"), setup_of(entry["description"]))
    notes = []
    out = []
    for r in rows:
        if r.suite in mixed and r.fingerprint in record:
            order = setups.get(r.suite, [])
            n = order.index(record[r.fingerprint]["setup"]) + 1
            r = attrs.evolve(r, suite=f"{r.suite} (setup {n})")
        out.append(r)
    for suite in sorted(mixed):
        order = setups.get(suite, [])
        for n, setup in enumerate(order[1:], start=2):
            notes.append(f"{suite} (setup {n}): {differences(first_of[order[0]], first_of[setup])}")
    return out, notes


__all__ = ["describe", "differences", "digest", "label_setups", "path_digest", "read_fingerprints",
           "record_fingerprints", "resolved_settings", "setup_of"]
