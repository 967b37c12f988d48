"""The world-model store: one directory per world model, with every version kept.

What CLIMB learns on one task is the prior for the next, so the store must never lose
a version and must never be left in a state that does not load, even when a run is
killed mid-save or two runs write the same store at once.

Layout of a store directory::

    domain.pddl        the current version's domain, for people to read
    predicates.json    the current version's predicates (name, parameters, description, grounding)
    current.json       {"version": N}: which version is current
    log.jsonl          the run log: one line per save (version, task, note, time)
    versions/0001/     domain.pddl, predicates.json, meta.json (version, task, created, note, parent,
                       confirmations: how often each predicate's grounding function was confirmed,
                       mispredicted: in how many tasks the domain mispredicted a predicate whose
                       function was verified)
    versions/0002/ ...
    traces/<task>.json the execution trace of each solved task (:class:`~climb_core.types.Trace`),
                       replayed against every new version (``climb-cli model check``)
    .lock              the lock file writers take (``fcntl.flock``)

Only ``versions/NNNN/`` and ``current.json`` are the store's truth; the top-level
``domain.pddl``/``predicates.json`` and ``log.jsonl`` are conveniences for people and
are never read back by :meth:`ModelStore.load`.

How a save stays crash-safe:

1. under an exclusive lock, the version number is allocated (the highest numbered
   directory plus one, so a number is never reused);
2. the version's files are written and fsynced into ``versions/.tmp-*``, ``meta.json``
   last, and the directory is renamed to ``versions/NNNN`` in one ``os.rename``. A
   numbered directory therefore appears complete or not at all;
3. ``current.json`` and the top-level copies are replaced with write-to-temp +
   ``os.replace``, so a reader sees the old file or the new one, never half of one.

A crash between any two steps leaves either the old current version or the new one
loadable; a leftover temp directory or file is ignored by readers and removed by the
next save. Readers take no lock: every file they read is replaced atomically.
"""

from __future__ import annotations

import contextlib
import datetime
import difflib
import json
import os
import shutil
import uuid
from pathlib import Path
from typing import Any, Iterator

import attrs

from climb_core.errors import ClimbError
from climb_core.types import Predicate, SkillParameter, Trace, WorldModel

__all__ = ["ModelStore", "StoreError", "VersionInfo"]

_VERSIONS = "versions"
_CURRENT = "current.json"
_LOG = "log.jsonl"
_LOCK = ".lock"
_DOMAIN = "domain.pddl"
_PREDICATES = "predicates.json"
_META = "meta.json"
_TRACES = "traces"
# Temp names start with a dot so they never look like a version number or a store file.
_TMP_DIR_PREFIX = ".tmp-"
_TMP_FILE_MARK = ".tmp-"


class StoreError(ClimbError):
    """A world-model store is missing, empty, has no such version, or cannot be written."""


@attrs.frozen
class VersionInfo:
    """One saved version of a world model: its number, the task that produced it, when
    it was saved (ISO 8601, UTC), the note given to ``save``, and the version that was
    current when it was saved (``None`` for the first)."""

    version: int
    task: str
    created: str
    note: str = ""
    parent: int | None = None


# --------------------------------------------------------------------------- (de)serialising


def predicate_to_json(predicate: Predicate) -> dict[str, Any]:
    """A predicate as the JSON object ``predicates.json`` holds."""
    return {
        "name": predicate.name,
        "parameters": [{"name": p.name, "type": p.type} for p in predicate.parameters],
        "description": predicate.description,
        "grounding": predicate.grounding,
    }


def predicate_from_json(data: Any) -> Predicate:
    """Read a predicate back from its JSON object; ``ValueError`` if it is not one."""
    if not isinstance(data, dict) or not isinstance(data.get("name"), str):
        raise ValueError(f"expected an object with a 'name', got {data!r}")
    params = data.get("parameters") or []
    if not isinstance(params, list):
        raise ValueError(f"predicate {data['name']!r}: 'parameters' must be a list")
    parameters = []
    for p in params:
        if isinstance(p, str):  # tolerate a hand-edited list of bare names
            parameters.append(SkillParameter(p))
        elif isinstance(p, dict) and isinstance(p.get("name"), str):
            parameters.append(SkillParameter(p["name"], p.get("type") or "object"))
        else:
            raise ValueError(f"predicate {data['name']!r}: bad parameter {p!r}")
    grounding = data.get("grounding")
    return Predicate(data["name"], tuple(parameters), data.get("description") or "",
                     grounding if isinstance(grounding, str) else None)


def model_to_json(model: WorldModel) -> dict[str, Any]:
    """The whole model as one JSON object (what ``climb-cli model export --format json`` writes)."""
    return {
        "version": model.version,
        "task": model.task,
        "domain": model.domain,
        "predicates": [predicate_to_json(p) for p in model.predicates],
        "confirmations": dict(sorted(model.confirmations.items())),
        "mispredicted": dict(sorted(model.mispredicted.items())),
    }


# --------------------------------------------------------------------------- file helpers


def _fsync_dir(path: Path) -> None:
    # A rename or a new file is durable only once its directory entry is; some
    # platforms cannot open a directory, and there is nothing more to do there.
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _write_durable(path: Path, text: str) -> None:
    """Write a new file and fsync it (used inside a temp directory nobody reads yet)."""
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())


def _replace_atomic(path: Path, text: str) -> None:
    """Replace ``path`` with ``text`` so readers see the old content or the new, never half."""
    tmp = path.with_name(f".{path.name}{_TMP_FILE_MARK}{uuid.uuid4().hex[:12]}")
    try:
        _write_durable(tmp, text)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    _fsync_dir(path.parent)


def _now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="milliseconds")


def _dir_name(version: int) -> str:
    return f"{version:04d}"


# --------------------------------------------------------------------------- the store


@attrs.frozen
class ModelStore:
    """A world-model store at ``path`` (a directory; created by the first :meth:`save`).

    Safe against crashes at any point of a save and against several processes saving
    to the same store at once (on one machine: the lock is ``fcntl.flock``, which
    network file systems may not honour).
    """

    path: Path = attrs.field(converter=lambda p: Path(os.fspath(p)))

    # ------------------------------------------------------------------ paths

    @property
    def _versions_dir(self) -> Path:
        return self.path / _VERSIONS

    def _version_dir(self, version: int) -> Path:
        return self._versions_dir / _dir_name(version)

    # ------------------------------------------------------------------ reading

    def _numbered_dirs(self) -> list[int]:
        """Every numbered directory under ``versions/``, complete or not, ascending."""
        try:
            names = os.listdir(self._versions_dir)
        except (FileNotFoundError, NotADirectoryError):
            return []
        return sorted(int(n) for n in names if n.isdigit() and (self._versions_dir / n).is_dir())

    def _meta(self, version: int) -> dict[str, Any] | None:
        """The version's meta.json, or ``None`` if the version is not complete.

        A version is complete only if its meta.json exists and parses: meta.json is
        written last, so its presence vouches for the other files."""
        try:
            meta = json.loads((self._version_dir(version) / _META).read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        if not isinstance(meta, dict) or meta.get("version") != version:
            return None
        return meta

    def _complete_versions(self) -> list[int]:
        return [v for v in self._numbered_dirs() if self._meta(v) is not None]

    def _current_pointer(self) -> int | None:
        """The version current.json names, or ``None`` if it is missing, corrupt, or
        names a version that is not complete."""
        try:
            data = json.loads((self.path / _CURRENT).read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        version = data.get("version") if isinstance(data, dict) else None
        if isinstance(version, int) and not isinstance(version, bool) and self._meta(version) is not None:
            return version
        return None

    def current_version(self) -> int | None:
        """The current version's number: the one current.json names, or, if that is
        missing or corrupt, the highest complete version; ``None`` for an empty store."""
        pointer = self._current_pointer()
        if pointer is not None:
            return pointer
        complete = self._complete_versions()
        return complete[-1] if complete else None

    def exists(self) -> bool:
        """Whether the store holds at least one complete version."""
        return bool(self._complete_versions())

    def versions(self) -> list[VersionInfo]:
        """Every complete version, oldest first."""
        out = []
        for v in self._complete_versions():
            meta = self._meta(v)
            if meta is None:  # removed between listing and reading
                continue
            parent = meta.get("parent")
            out.append(VersionInfo(
                version=v,
                task=str(meta.get("task") or ""),
                created=str(meta.get("created") or ""),
                note=str(meta.get("note") or ""),
                parent=parent if isinstance(parent, int) else None,
            ))
        return out

    def _empty_error(self) -> StoreError:
        if not self.path.exists():
            what = f"no world-model store at {str(self.path)!r}: the directory does not exist"
        elif not self.path.is_dir():
            what = f"{str(self.path)!r} is a file, not a world-model store directory"
        else:
            what = f"the world-model store at {str(self.path)!r} is empty: it holds no saved version"
        return StoreError(what, hint="run CLIMB with this directory as `climb.store` to save a model into it, "
                                     "or point at an existing store (a directory with versions/)")

    def _read_version(self, version: int) -> WorldModel:
        meta = self._meta(version)
        if meta is None:
            raise StoreError(f"version {version} of {str(self.path)!r} is missing or incomplete")
        where = self._version_dir(version)
        try:
            domain = (where / _DOMAIN).read_text(encoding="utf-8")
            raw = json.loads((where / _PREDICATES).read_text(encoding="utf-8"))
            if not isinstance(raw, list):
                raise ValueError("predicates.json must hold a list")
            predicates = tuple(predicate_from_json(p) for p in raw)
        except (OSError, ValueError) as exc:
            raise StoreError(f"version {version} of {str(self.path)!r} cannot be read: {exc}",
                             hint="the version's files were changed by hand; load another version with version=N") from None
        return WorldModel(domain, predicates, version=version, task=str(meta.get("task") or ""),
                          confirmations=_counts(meta.get("confirmations")),
                          mispredicted=_counts(meta.get("mispredicted")))

    def load(self, version: int | None = None) -> WorldModel:
        """The world model of ``version``, or of the current version if ``None``.

        :raises StoreError: the store does not exist or is empty, or has no such version.
        """
        if version is not None:
            if self._meta(version) is None:
                if not self.exists():
                    raise self._empty_error()
                have = [v.version for v in self.versions()]
                raise StoreError(f"the store at {str(self.path)!r} has no version {version}",
                                 hint=f"its versions are {_ranges(have)}")
            return self._read_version(version)
        pointer = self._current_pointer()
        if pointer is not None:
            try:
                return self._read_version(pointer)
            except StoreError:
                pass  # fall back to the newest version that reads
        complete = self._complete_versions()
        if not complete:
            raise self._empty_error()
        last_error: StoreError | None = None
        for v in reversed(complete):
            try:
                return self._read_version(v)
            except StoreError as exc:
                last_error = exc
        assert last_error is not None
        raise last_error

    # ------------------------------------------------------------------ writing

    @contextlib.contextmanager
    def _locked(self) -> Iterator[None]:
        """Hold the store's exclusive writer lock (blocks until other writers are done)."""
        try:
            import fcntl
        except ImportError:  # pragma: no cover - Windows
            raise StoreError("saving a world-model store needs fcntl.flock, which this platform lacks",
                             hint="run CLIMB on Linux or macOS") from None
        fd = os.open(self.path / _LOCK, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            yield
        finally:
            # Closing the descriptor releases the lock; the kernel does the same if we are killed.
            os.close(fd)

    def _clean_leftovers(self) -> None:
        """Remove temp directories and files an interrupted save left (we hold the lock,
        so no other writer is using them)."""
        with contextlib.suppress(OSError):
            for name in os.listdir(self._versions_dir):
                if name.startswith(_TMP_DIR_PREFIX):
                    shutil.rmtree(self._versions_dir / name, ignore_errors=True)
        with contextlib.suppress(OSError):
            for name in os.listdir(self.path):
                if name.startswith(".") and _TMP_FILE_MARK in name:
                    with contextlib.suppress(OSError):
                        os.unlink(self.path / name)

    def _append_log(self, entry: dict[str, Any]) -> None:
        path = self.path / _LOG
        line = json.dumps(entry, sort_keys=True) + "\n"
        with open(path, "a+b") as fh:
            # A save killed mid-append leaves a partial last line; start on a new line
            # so that only the broken line is lost, not the next one too.
            fh.seek(0, os.SEEK_END)
            if fh.tell() > 0:
                fh.seek(-1, os.SEEK_END)
                if fh.read(1) != b"\n":
                    line = "\n" + line
            fh.write(line.encode("utf-8"))
            fh.flush()
            os.fsync(fh.fileno())

    def save(self, model: WorldModel, task: str, note: str = "") -> WorldModel:
        """Save ``model`` as a new version produced by ``task`` and make it current.

        :returns: the model with its new ``version`` and ``task`` set.
        :raises StoreError: the store's path is not a directory or cannot be written.
        """
        if not isinstance(model, WorldModel):
            raise TypeError(f"save() takes a WorldModel, got {type(model).__name__}")
        if self.path.exists() and not self.path.is_dir():
            raise StoreError(f"cannot save a world model to {str(self.path)!r}: it is a file",
                             hint="give a directory path for the store")
        try:
            self._versions_dir.mkdir(parents=True, exist_ok=True)
            with self._locked():
                return self._save_locked(model, task, note)
        except OSError as exc:
            raise StoreError(f"cannot save a world model to {str(self.path)!r}: {exc}",
                             hint="check the directory is writable and the disk is not full") from None

    def _save_locked(self, model: WorldModel, task: str, note: str) -> WorldModel:
        self._clean_leftovers()
        # Allocate inside the lock, from every numbered directory (even an incomplete
        # one), so two writers never take the same number and no number is reused.
        numbered = self._numbered_dirs()
        version = (numbered[-1] if numbered else 0) + 1
        parent = self.current_version()
        created = _now()
        saved = attrs.evolve(model, version=version, task=task)
        domain = saved.domain
        predicates_text = json.dumps([predicate_to_json(p) for p in saved.predicates], indent=2) + "\n"
        meta = {"version": version, "task": task, "created": created, "note": note, "parent": parent,
                "confirmations": {name: int(n) for name, n in sorted(saved.confirmations.items())},
                "mispredicted": {name: int(n) for name, n in sorted(saved.mispredicted.items())}}

        tmp = self._versions_dir / f"{_TMP_DIR_PREFIX}{os.getpid()}-{uuid.uuid4().hex[:12]}"
        tmp.mkdir()
        try:
            _write_durable(tmp / _DOMAIN, domain)
            _write_durable(tmp / _PREDICATES, predicates_text)
            _write_durable(tmp / _META, json.dumps(meta, indent=2) + "\n")  # last: it marks the version complete
            _fsync_dir(tmp)
            os.rename(tmp, self._version_dir(version))
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        _fsync_dir(self._versions_dir)

        # The version is durable; now make it current. The top-level copies are for
        # people and written before the pointer, so once current.json names the new
        # version its readable copies are already in place.
        _replace_atomic(self.path / _DOMAIN, domain)
        _replace_atomic(self.path / _PREDICATES, predicates_text)
        _replace_atomic(self.path / _CURRENT, json.dumps({"version": version}) + "\n")
        self._append_log({"version": version, "task": task, "note": note, "time": created})
        _fsync_dir(self.path)
        return saved

    # ------------------------------------------------------------------ traces

    def save_trace(self, trace: Trace) -> None:
        """Keep ``trace`` (replacing an earlier trace of the same task), atomically.

        :raises StoreError: the store cannot be written.
        """
        if not isinstance(trace, Trace):
            raise TypeError(f"save_trace() takes a Trace, got {type(trace).__name__}")
        folder = self.path / _TRACES
        try:
            folder.mkdir(parents=True, exist_ok=True)
            _replace_atomic(folder / f"{_safe_name(trace.task_id)}.json", json.dumps(trace.to_json()) + "\n")
        except OSError as exc:
            raise StoreError(f"cannot save the trace of task {trace.task_id!r} to {str(self.path)!r}: {exc}",
                             hint="check the directory is writable and the disk is not full") from None

    def traces(self) -> list[Trace]:
        """Every kept trace, by task id. A trace file that does not read (edited by hand,
        or from a newer CLIMB) is skipped: it must not make the store unloadable."""
        folder = self.path / _TRACES
        try:
            names = sorted(n for n in os.listdir(folder) if n.endswith(".json") and not n.startswith("."))
        except (FileNotFoundError, NotADirectoryError):
            return []
        out = []
        for name in names:
            try:
                out.append(Trace.from_json(json.loads((folder / name).read_text(encoding="utf-8"))))
            except (OSError, ValueError):
                continue
        return out

    # ------------------------------------------------------------------ comparing

    def diff(self, a: int, b: int) -> str:
        """What changed from version ``a`` to version ``b``: a unified diff of the domain
        and the predicates added, removed, or changed (parameters, description, grounding).

        :raises StoreError: either version does not exist.
        """
        old, new = self.load(a), self.load(b)
        lines = list(difflib.unified_diff(
            old.domain.splitlines(keepends=True), new.domain.splitlines(keepends=True),
            fromfile=f"version {a}/domain.pddl", tofile=f"version {b}/domain.pddl",
        ))
        parts: list[str] = []
        if lines:
            parts.append("".join(line if line.endswith("\n") else line + "\n" for line in lines).rstrip("\n"))
        else:
            parts.append(f"domain.pddl: no changes from version {a} to version {b}")

        old_p = {p.name: p for p in old.predicates}
        new_p = {p.name: p for p in new.predicates}
        changes: list[str] = []
        for name, p in new_p.items():
            if name not in old_p:
                changes.append(f"  + added   {p.signature()}{': ' + p.description if p.description else ''}")
        for name, p in old_p.items():
            if name not in new_p:
                changes.append(f"  - removed {p.signature()}")
        for name, p in new_p.items():
            q = old_p.get(name)
            if q is None:
                continue
            what = []
            if q.parameters != p.parameters:
                what.append(f"parameters {q.signature()} -> {p.signature()}")
            if q.description != p.description:
                what.append(f"description {q.description!r} -> {p.description!r}")
            if q.grounding != p.grounding:
                what.append("grounding changed")
            if what:
                changes.append(f"  ~ changed {name}: " + "; ".join(what))
        if changes:
            parts.append(f"predicates (version {a} -> {b}):\n" + "\n".join(changes))
        else:
            parts.append(f"predicates: no changes from version {a} to version {b}")
        return "\n\n".join(parts) + "\n"


def _counts(raw: Any) -> dict[str, int]:
    """A version's per-predicate counts (confirmations, mispredictions) from its
    meta.json: ``{}`` for a store written before they were kept, and anything that is
    not a count is left out."""
    if not isinstance(raw, dict):
        return {}
    return {str(k): v for k, v in raw.items() if isinstance(v, int) and not isinstance(v, bool) and v >= 0}


def _safe_name(task_id: str) -> str:
    """A task id as a file name: anything but letters, digits, ``-`` and ``_`` becomes ``_``."""
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in task_id) or "_"


def _ranges(numbers: list[int]) -> str:
    """``[1, 2, 3, 5]`` -> ``"1-3, 5"``."""
    if not numbers:
        return "none"
    out, start, prev = [], numbers[0], numbers[0]
    for n in numbers[1:] + [None]:  # type: ignore[list-item]
        if n is not None and n == prev + 1:
            prev = n
            continue
        out.append(f"{start}-{prev}" if prev != start else str(start))
        if n is not None:
            start = prev = n
    return ", ".join(out)
