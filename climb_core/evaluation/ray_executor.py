"""The Ray executor of ``climb-cli eval``: units on a local Ray instance or on a cluster.

A cluster is reached at ``ray://HOST:10001`` (the Ray Client: this process stays a
client, needs ``ray[client]``) or at the cluster's own address ``HOST:6379`` (this
process joins as a driver). Its nodes need Ray, at the version installed here and on
the same Python minor version, and nothing of this project: what a unit needs is
shipped in Ray's runtime environment (:func:`runtime_env`):

- ``py_modules``: the packages of climb-core and of every plugin distribution that
  supplies one of the spec's components, each beside its metadata (the core finds
  plugins by their entry points, which live there);
- ``pip``: their third-party dependencies, at the versions installed here;
- ``working_dir``: the spec and the files and folders its settings name (a cassette,
  a suite's folder, a domain file).

``installed`` ships only the spec's files and relies on the cluster's own
installation. Before any unit runs, one task checks that a node can import the core
and build every component the spec names, and says what is missing if not.

Workers run each unit in a scratch folder of their own, seeded with what the results
directory already holds for it (the model-exchange cache, a continual unit's store
and finished tasks), and send back their result rows and the files they wrote; this
process writes both into ``--out``. So results, the cache and resume behave as in a
local sweep, without a filesystem shared with the nodes.
"""

from __future__ import annotations

import importlib.metadata
import importlib.util
import io
import json
import logging
import os
import re
import shutil
import tempfile
import zipfile
from pathlib import Path
from typing import Any, Mapping, Sequence

import attrs

from climb_core.errors import ClimbError
from climb_core.evaluation.sweep import (EvalRow, EvalUnit, append_row, describe_failure, read_rows, run_unit, suite_sets,
                                   unit_dir, unit_sets)

RUNTIME_ENV_MODES = ("auto", "ship", "installed")

_EXTRA_HINT = "pip install 'climb-core[ray]' (Ray and the Ray Client), or use --executor local"


def _import_ray(address: str | None):
    try:
        import ray
    except ImportError:
        raise ClimbError("the ray executor needs Ray, which is not installed", hint=_EXTRA_HINT) from None
    if address and address.startswith("ray://"):
        try:
            import grpc  # noqa: F401  what the Ray Client speaks
        except ImportError:
            raise ClimbError(f"--address {address} goes through the Ray Client, which needs ray[client] (grpcio)",
                             hint=_EXTRA_HINT + "; or give the cluster's own address, HOST:6379") from None
    return ray


# --------------------------------------------------------------------------- what a unit needs


@attrs.frozen
class Shipment:
    """What the workers get: a Ray runtime environment, the folder staged for its
    ``working_dir``, and per unit configuration the overrides that point the spec's
    path settings at their staged copies (relative to the working dir)."""

    runtime_env: Mapping[str, Any]
    staged: Mapping[tuple[str, str], Mapping[str, str]]
    spec: str  # the spec as the workers open it: relative to the working dir, or absolute here
    folder: str | None = None  # a temporary folder to remove after the sweep


def _resolved_specs(spec_path: str, units: Sequence[EvalUnit], overrides: Mapping[str, str] | None):
    """One loaded spec per (method, suite) of the units."""
    from climb_core.system.spec import load_spec

    specs = {}
    for u in units:
        if (u.method, u.suite) not in specs:
            specs[(u.method, u.suite)] = load_spec(spec_path, unit_sets(spec_path, u.method, u.suite, overrides))
    return specs


def _path_settings(spec) -> dict[str, Path]:
    """``role.key`` (or ``domain``) -> the existing file or folder it names."""
    from climb_core.system.compose import _is_path_setting

    out = {}
    for role, c in spec.components.items():
        for key, value in c.settings.items():
            if _is_path_setting(key) and isinstance(value, str) and value:
                target = Path(spec.base_dir, value) if not os.path.isabs(value) else Path(value)
                if target.exists():
                    out[f"{role}.{key}"] = target.resolve()
    if spec.domain and spec.domain != "ground-truth" and Path(spec.domain).exists():
        out["domain"] = Path(spec.domain).resolve()
    return out


def _distribution_of_module(module: str) -> str | None:
    top = module.split(".")[0]
    names = importlib.metadata.packages_distributions().get(top) or []
    return names[0] if names else None


def needed_components(specs) -> list[tuple[str, str, str]]:
    """``(kind, name, distribution)`` of every component the specs name, the default
    skill library of their suites included."""
    from climb_core.plugins import get_host
    from climb_core.system.compose import build_component

    host = get_host()
    needs = set()
    for spec in specs:
        for role, c in spec.components.items():
            if ":" in c.backend:
                needs.add((c.kind, c.backend, _distribution_of_module(c.backend.partition(":")[0]) or "?"))
            else:
                needs.add((c.kind, c.backend, host.get(c.kind, c.backend).distribution))
        if "skills" not in spec.components:
            suite = build_component(host, spec.components["suite"], spec.base_dir)
            needs.add(("skill_library", suite.skill_library, host.get("skill_library", suite.skill_library).distribution))
    return sorted(needs)


def _canonical(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _ships_as_code(dist: importlib.metadata.Distribution) -> bool:
    """climb-core and plugin distributions go as code; everything else through pip."""
    return _canonical(dist.metadata["Name"]) == "climb-core" or any(ep.group == "climb" for ep in dist.entry_points)


def distributions_to_ship(names: Sequence[str]) -> tuple[list[importlib.metadata.Distribution], list[str]]:
    """The distributions to ship as code (``names``, climb-core, and the plugin
    distributions they need), and the pip requirements of everything else they need,
    pinned to the versions installed here."""
    from packaging.requirements import Requirement

    code: dict[str, importlib.metadata.Distribution] = {}
    pip: set[str] = set()
    todo = ["climb-core", *names]
    while todo:
        name = _canonical(todo.pop())
        if name in code or name == "?":
            continue
        try:
            dist = importlib.metadata.distribution(name)
        except importlib.metadata.PackageNotFoundError:
            raise ClimbError(f"distribution {name} is not installed here, so it cannot be shipped to the cluster",
                             hint=f"pip install {name}") from None
        code[name] = dist
        for text in dist.requires or []:
            req = Requirement(text)
            if req.marker is not None and not req.marker.evaluate({"extra": ""}):
                continue  # an optional extra, or another platform's
            try:
                dep = importlib.metadata.distribution(req.name)
            except importlib.metadata.PackageNotFoundError:
                pip.add(str(req))
                continue
            if _ships_as_code(dep):
                todo.append(req.name)
            else:
                pip.add(f"{dep.metadata['Name']}=={dep.version}")
    return list(code.values()), sorted(pip)


def _code_paths(dist: importlib.metadata.Distribution, stage: Path) -> list[str]:
    """The package folders (or single modules) of ``dist``, and a copy of its metadata."""
    tops = (dist.read_text("top_level.txt") or "").split()
    if not tops:
        tops = sorted({t for t, ds in importlib.metadata.packages_distributions().items() if dist.metadata["Name"] in ds})
    paths = []
    for top in tops:
        spec = importlib.util.find_spec(top)
        if spec is None:
            continue
        if spec.submodule_search_locations:
            locations = list(spec.submodule_search_locations)
            if len(locations) != 1:
                raise ClimbError(f"package {top} of {dist.metadata['Name']} spans {len(locations)} folders and cannot be shipped",
                                 hint="install it on every node and pass --ray-runtime-env installed")
            paths.append(locations[0])
        elif spec.origin and spec.origin.endswith(".py"):
            paths.append(spec.origin)
    meta = stage / "metadata" / f"{_canonical(dist.metadata['Name']).replace('-', '_')}-{dist.version}.dist-info"
    meta.mkdir(parents=True)
    for name in ("METADATA", "entry_points.txt", "top_level.txt"):
        text = dist.read_text(name)
        if text is not None:
            (meta / name).write_text(text)
    paths.append(str(meta))
    return paths


def runtime_env(mode: str, spec_path: str, units: Sequence[EvalUnit], overrides: Mapping[str, str] | None,
                address: str | None) -> Shipment:
    """What to ship for ``units`` (see the module docstring).

    :param mode: ``ship`` (code, dependencies and the spec's files), ``installed``
        (the spec's files only), ``auto`` (``ship`` with an ``address``, else nothing:
        a local Ray instance runs in this environment), or the path of a JSON file
        holding a Ray runtime environment to use, to which the spec's files are added.
    """
    if mode == "auto":
        mode = "ship" if address else "local"
    if mode == "local":
        return Shipment({}, {}, spec_path)
    custom: dict[str, Any] = {}
    if mode not in RUNTIME_ENV_MODES:
        path = Path(mode)
        if not path.is_file():
            raise ClimbError(f"--ray-runtime-env {mode}: expected auto, ship, installed or a JSON file of a Ray runtime "
                             "environment, and there is no such file")
        try:
            custom = json.loads(path.read_text())
        except ValueError as exc:
            raise ClimbError(f"--ray-runtime-env {mode}: not valid JSON: {exc}") from None
        if not isinstance(custom, dict) or "working_dir" in custom:
            raise ClimbError(f"--ray-runtime-env {mode}: expected a JSON object without working_dir",
                             hint="climb-cli ships the spec and its files as the working_dir")
    stage = Path(tempfile.mkdtemp(prefix="climb-ray-"))
    work = stage / "work"
    (work / "spec").mkdir(parents=True)
    spec_copy = work / "spec" / Path(spec_path).name
    shutil.copy2(spec_path, spec_copy)
    specs = _resolved_specs(spec_path, units, overrides)
    staged: dict[tuple[str, str], dict[str, str]] = {}
    copies: dict[Path, str] = {}
    for key, spec in specs.items():
        staged[key] = {}
        for setting, target in _path_settings(spec).items():
            if target not in copies:
                rel = f"files/{len(copies)}/{target.name}"
                (work / rel).parent.mkdir(parents=True)
                (shutil.copytree if target.is_dir() else shutil.copy2)(target, work / rel)
                copies[target] = rel
            staged[key][setting] = copies[target]
    env: dict[str, Any] = {**custom, "working_dir": str(work), "excludes": ["__pycache__", "*.pyc"]}
    if mode == "ship":
        dists = sorted({d for _, _, d in needed_components(specs.values())})
        code, pip = distributions_to_ship(dists)
        env["py_modules"] = [p for dist in code for p in _code_paths(dist, stage)]
        env["pip"] = {"packages": pip, "pip_check": False}
    return Shipment(env, staged, f"spec/{spec_copy.name}", str(stage))


# --------------------------------------------------------------------------- on the workers


def check_node(needs: Sequence[tuple[str, str, str]]) -> list[str]:
    """On a worker: what of ``needs`` (``(kind, name, distribution)``) it cannot build."""
    import importlib

    from climb_core.plugins import get_host

    host = get_host()
    problems = []
    for kind, name, dist in needs:
        try:
            if ":" in name:
                importlib.import_module(name.partition(":")[0])
            else:
                host.get(kind, name)
        except Exception as exc:  # noqa: BLE001  every failure is reported, none raised
            failed = [e for info in host.plugins() if info.distribution == dist for e in info.errors]
            why = f"; its plugin failed to load there: {failed[0]}" if failed else ""
            problems.append(f"{kind.replace('_', ' ')} {name!r} (from {dist} here) is not installed on the cluster{why}")
    return problems


def _pack(folder: Path, skip: set[str]) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as z:
        for f in sorted(folder.rglob("*")):
            rel = f.relative_to(folder).as_posix()
            if f.is_file() and rel not in skip:
                z.write(f, rel)
    return buffer.getvalue()


def _unpack(blob: bytes | None, folder: Path) -> set[str]:
    if not blob:
        return set()
    with zipfile.ZipFile(io.BytesIO(blob)) as z:
        z.extractall(folder)
        return set(z.namelist())


def run_unit_on_worker(spec: str, unit: EvalUnit, overrides: Mapping[str, str], staged: Mapping[str, str],
                       cache: bytes | None, seed: bytes | None, use_cache: bool) -> dict:
    """On a worker: run one unit in a scratch folder seeded with ``cache`` (the sweep's
    cache entries) and ``seed`` (the unit's store and finished rows); return its rows and
    the files it wrote (run logs, store, new cache entries)."""
    base = Path.cwd()
    sets = {**overrides, **{k: json.dumps(str(base / v)) for k, v in staged.items()}}
    scratch = Path(tempfile.mkdtemp(prefix="climb-unit-"))
    try:
        shipped = {f"cache/{n}" for n in _unpack(cache, scratch / "cache")} | _unpack(seed, scratch)
        rows = run_unit(spec if os.path.isabs(spec) else str(base / spec), unit, str(scratch), sets,
                        str(scratch / "cache") if use_cache else None)
        return {"rows": rows, "files": _pack(scratch, shipped | {"results.jsonl"})}
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


# --------------------------------------------------------------------------- on this machine


def _seed(out: Path, unit: EvalUnit) -> bytes | None:
    """What ``out`` holds for a unit: its finished rows and its store."""
    rows = [r for r in read_rows(out / "results.jsonl")
            if (r.method, r.suite, r.repeat, r.fingerprint) == (unit.method, unit.label, unit.repeat, unit.fingerprint)]
    store = unit_dir(out, "stores", unit)
    if not rows and not store.is_dir():
        return None
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as z:
        z.writestr("results.jsonl", "".join(json.dumps(attrs.asdict(r)) + "\n" for r in rows))
        for f in sorted(store.rglob("*")) if store.is_dir() else []:
            if f.is_file():
                z.write(f, f.relative_to(out).as_posix())
    return buffer.getvalue()


def _cache_blob(cache: str | None) -> bytes | None:
    if not cache or not Path(cache).is_dir():
        return None
    return _pack(Path(cache), set())


def _failure(ray, unit: EvalUnit, exc: BaseException) -> str:
    cause = getattr(exc, "cause", None) if isinstance(exc, ray.exceptions.RayTaskError) else None
    text = describe_failure(unit, cause or exc)
    missing = re.search(r"No module named '([\w.]+)'", str(cause or exc))
    if missing:
        text = (f"{unit.method} / {unit.label} / r{unit.repeat}: the cluster's workers cannot import {missing.group(1)!r} "
                f"({_what(missing.group(1))}); install it on every node, or let climb-cli ship it (--ray-runtime-env ship)")
    return text


def _what(module: str) -> str:
    dist = _distribution_of_module(module)
    if dist is None:
        return "not installed here either"
    return f"from the distribution {dist}"


def _probe(ray, needs, options: Mapping[str, Any]) -> None:
    """Check a node can run the spec before any unit is sent; a clear error if not."""
    remote = ray.remote(check_node)
    try:
        problems = ray.get(remote.options(**options).remote(needs))
    except ray.exceptions.RuntimeEnvSetupError as exc:
        last = " ".join(line.strip() for line in str(exc).strip().splitlines()[-3:])[:800]
        hint = ("the runtime environment's log is on each node, under Ray's temp dir "
                "(session_latest/logs/runtime_env*.log); or install the project on every node and pass "
                "--ray-runtime-env installed")
        if "install virtualenv" in last:
            hint = "every node needs virtualenv beside Ray to install the shipped dependencies: pip install virtualenv"
        raise ClimbError(f"the Ray cluster could not set up the runtime environment that ships this project: {last}",
                         hint=hint) from None
    except Exception as exc:  # noqa: BLE001  the probe itself could not be loaded there
        missing = re.search(r"No module named '([\w.]+)'", str(exc))
        if missing is None:
            raise ClimbError(f"the Ray cluster could not run a check task: {type(exc).__name__}: {str(exc)[:800]}") from None
        raise ClimbError(f"the Ray cluster's workers cannot import {missing.group(1)!r} ({_what(missing.group(1))}), "
                         f"so they cannot run this spec",
                         hint="install the project and the spec's plugins on every node, or let climb-cli ship them "
                              "(--ray-runtime-env ship)") from None
    if problems:
        raise ClimbError("the Ray cluster cannot run this spec: " + "; ".join(problems),
                         hint="install the missing plugin on every node, or let climb-cli ship it (--ray-runtime-env ship)")


def run_on_ray(spec: str, todo: Sequence[EvalUnit], out: str, overrides: Mapping[str, str] | None, cache: str | None,
               jobs: int, address: str | None, mode: str, failed: list[str], tick) -> None:
    """Run ``todo`` on Ray (see the module docstring); rows go to ``out/results.jsonl``."""
    # Under `ray job submit` this process is the job's driver on the cluster, which
    # Ray names in RAY_ADDRESS.
    address = address or os.environ.get("RAY_ADDRESS") or None
    ray = _import_ray(address)
    if not todo:
        tick(0, 0)
        return
    shipment = runtime_env(mode, spec, todo, overrides, address)
    started_here = not ray.is_initialized()
    options: dict[str, Any] = {}
    try:
        if started_here:
            # Ray's own INFO lines (one per uploaded package) would drown the progress lines.
            kwargs: dict[str, Any] = {"log_to_driver": False, "logging_level": logging.WARNING,
                                      "runtime_env": dict(shipment.runtime_env) or None}
            try:
                if address:
                    ray.init(address=address, **kwargs)
                else:
                    ray.init(num_cpus=max(jobs, 1), include_dashboard=False, **kwargs)
            except ClimbError:
                raise
            except Exception as exc:  # noqa: BLE001  Ray's own errors, said for people
                raise ClimbError(f"could not start or reach Ray{f' at {address}' if address else ''}: "
                                 f"{type(exc).__name__}: {str(exc).strip()[:600]}",
                                 hint="start a cluster with `ray start --head` (docs/evaluation.md) and give its "
                                      "address, ray://HOST:10001 or HOST:6379") from None
        elif shipment.runtime_env:
            options["runtime_env"] = dict(shipment.runtime_env)
        specs = _resolved_specs(spec, todo, overrides)
        _probe(ray, needed_components(specs.values()), options)
        _dispatch(ray, shipment, spec, todo, Path(out), overrides, cache, options, failed, tick)
    finally:
        if started_here:
            ray.shutdown()
        if shipment.folder:
            shutil.rmtree(shipment.folder, ignore_errors=True)


def _dispatch(ray, shipment: Shipment, spec: str, todo, out: Path, overrides, cache, options, failed, tick) -> None:
    from climb_core.system.spec import load_spec

    remote = ray.remote(run_unit_on_worker)
    cache_ref = ray.put(_cache_blob(cache))  # once for every unit
    pending = {}
    for unit in todo:
        # A suite given as a folder reaches the worker as an override naming the staged
        # copy; the unit then names the suite by its backend, as the spec would.
        sets = {**(overrides or {}), **suite_sets(spec, unit.suite, overrides)}
        remote_unit = attrs.evolve(unit, suite=load_spec(spec, sets).components["suite"].backend)
        staged = shipment.staged.get((unit.method, unit.suite), {})
        ref = remote.options(**options).remote(shipment.spec, remote_unit, sets, staged, cache_ref,
                                               _seed(out, unit), cache is not None)
        pending[ref] = unit
    done = 0
    tick(0, len(pending))
    while pending:
        ready, _ = ray.wait(list(pending), num_returns=1)
        unit = pending.pop(ready[0])
        done += 1
        try:
            result = ray.get(ready[0])
        except Exception as exc:  # noqa: BLE001  one broken unit must not stop the sweep
            failed.append(_failure(ray, unit, exc))
        else:
            _receive(out, result)
        tick(done, len(pending))


def _receive(out: Path, result: Mapping[str, Any]) -> None:
    """Write what a worker sent back into the results directory."""
    for data in result["rows"]:
        append_row(out / "results.jsonl", EvalRow(**data))
    with zipfile.ZipFile(io.BytesIO(result["files"])) as z:
        for name in z.namelist():
            target = out / name
            if name.startswith("cache/") and target.exists():
                continue  # an entry another unit stored meanwhile: the same exchange
            target.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=".tmp-")
            with os.fdopen(fd, "wb") as fh:
                fh.write(z.read(name))
            os.replace(tmp, target)
