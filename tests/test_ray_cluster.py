"""The Ray executor against a real Ray cluster that has nothing of this project.

A Ray head runs on 127.0.0.1 from a virtual environment of its own, holding Ray (the
version installed here, with the Ray Client server and virtualenv, which Ray needs to
install shipped dependencies) and nothing else, as a cluster's nodes would. The
environment is built once and kept under ``~/.cache/climb`` (``CLIMB_RAY_HEAD_VENV``
names another place), so later runs start at once. ``climb-cli eval`` ships the core,
the spec's plugins, their dependencies and the spec's files to it, through the
cluster's own address and through ``ray://``, and must give the results of a local run.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from climb_core.evaluation.sweep import plan_units, read_rows, run_eval

ray = pytest.importorskip("ray", reason="Ray is in requirements-dev.txt; this machine has no Ray")

REPO = Path(__file__).resolve().parents[1]
DEMO = str(REPO / "specs" / "demo-offline.yaml")
METHODS = "climb-few-shot,climb-continual,llm-plan"
#: Every Ray process here uses the loopback address (Ray would pick the machine's own).
LOOPBACK = {"RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0"}


def _head_venv() -> Path:
    """A virtual environment with Ray and not this project: built once, then reused."""
    version = ray.__version__
    default = Path.home() / ".cache" / "climb" / f"ray-head-py{sys.version_info[0]}.{sys.version_info[1]}-ray{version}"
    venv = Path(os.environ.get("CLIMB_RAY_HEAD_VENV", default))
    if (venv / ".complete").is_file():
        return venv
    venv.parent.mkdir(parents=True, exist_ok=True)
    env = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "PYTHONPATH")}
    try:
        subprocess.run([sys.executable, "-m", "venv", "--clear", str(venv)], check=True, capture_output=True, timeout=120)
        subprocess.run([str(venv / "bin" / "python"), "-m", "pip", "install", "--quiet", f"ray[client]=={version}",
                        "virtualenv"], check=True, capture_output=True, text=True, timeout=540, env=env)
    except (subprocess.CalledProcessError, subprocess.TimeoutExpired, OSError) as exc:
        detail = getattr(exc, "stderr", "") or exc
        pytest.skip(f"cannot build a separate virtual environment with Ray {version} for the cluster's head: {str(detail)[-400:]}")
    (venv / ".complete").write_text(version)
    return venv


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _listening(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.5)
        return s.connect_ex(("127.0.0.1", port)) == 0


@pytest.fixture(scope="module")
def head():
    """A Ray head on 127.0.0.1 (2 CPUs, a small object store, no dashboard), stopped after."""
    venv = _head_venv()
    probe = subprocess.run([str(venv / "bin" / "python"), "-c", "import climb_core"], capture_output=True)
    assert probe.returncode != 0, "the head's environment must not have this project"
    gcs, client = _free_port(), _free_port()
    # A short temp dir of our own: Ray's socket paths must stay under the OS's length limit.
    temp = tempfile.mkdtemp(prefix="climb-ray-head-", dir="/tmp")
    env = {**{k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "PYTHONPATH")}, **LOOPBACK,
           "PATH": f"{venv / 'bin'}:{os.environ.get('PATH', '')}"}
    log = open(Path(temp) / "head.log", "w")
    proc = subprocess.Popen(
        [str(venv / "bin" / "ray"), "start", "--head", "--block", "--node-ip-address", "127.0.0.1", "--port", str(gcs),
         "--ray-client-server-port", str(client), "--num-cpus", "2", "--object-store-memory", str(100 * 1024 * 1024),
         "--include-dashboard", "false", "--disable-usage-stats", "--temp-dir", temp],
        env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
    )
    try:
        deadline = time.time() + 90
        while time.time() < deadline and not (_listening(gcs) and _listening(client)):
            if proc.poll() is not None:
                pytest.fail(f"the Ray head stopped: {(Path(temp) / 'head.log').read_text()[-2000:]}")
            time.sleep(0.5)
        assert _listening(gcs) and _listening(client), (Path(temp) / "head.log").read_text()[-2000:]
        yield {"gcs": f"127.0.0.1:{gcs}", "client": f"ray://127.0.0.1:{client}", "python": str(venv / "bin" / "python")}
    finally:
        # Only what this fixture started: the head's process group.
        for sig, wait in ((signal.SIGTERM, 20), (signal.SIGKILL, 5)):
            try:
                os.killpg(proc.pid, sig)
            except ProcessLookupError:
                break
            try:
                proc.wait(timeout=wait)
            except subprocess.TimeoutExpired:
                continue
        log.close()
        shutil.rmtree(temp, ignore_errors=True)


def _cli(*args: str, timeout: float = 540) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", "from climb_core.cli.main import main; main()", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=timeout, env={**os.environ, **LOOPBACK})


def _outcomes(directory: Path) -> list[tuple]:
    return sorted((r.method, r.suite, r.task, r.repeat, r.success, r.rollouts, r.llm_calls, r.scripted, r.fingerprint)
                  for r in read_rows(directory / "results.jsonl"))


def test_a_sweep_on_a_cluster_without_the_project_gives_the_local_results(tmp_path, head):
    local = run_eval(DEMO, methods=METHODS.split(","), out=str(tmp_path / "local"))
    assert not local.failed

    on_gcs = _cli("eval", DEMO, "--methods", METHODS, "--out", str(tmp_path / "gcs"), "--executor", "ray",
                  "--address", head["gcs"])
    assert on_gcs.returncode == 0, on_gcs.stderr[-3000:]
    assert _outcomes(tmp_path / "gcs") == _outcomes(tmp_path / "local")
    # What the workers wrote came back: run logs, the continual store, the cache.
    runs = list((tmp_path / "gcs" / "runs").rglob("transcript.md"))
    assert len(runs) == len(_outcomes(tmp_path / "local"))
    assert list((tmp_path / "gcs" / "stores" / "climb-continual").rglob("domain.pddl"))
    assert list((tmp_path / "gcs" / "cache").rglob("*.json"))

    client = tmp_path / "client"
    on_client = _cli("eval", DEMO, "--methods", METHODS, "--out", str(client), "--executor", "ray",
                     "--address", head["client"])
    assert on_client.returncode == 0, on_client.stderr[-3000:]
    assert _outcomes(client) == _outcomes(tmp_path / "local")

    # Resume and the cache behave as locally: nothing is run twice, and a rerun whose
    # results and stores were removed is answered from the cache the cluster filled.
    again = _cli("eval", DEMO, "--methods", METHODS, "--out", str(client), "--executor", "ray", "--address", head["client"])
    assert again.returncode == 0 and "(7 already done)" in again.stdout, again.stdout + again.stderr[-2000:]
    (client / "results.jsonl").unlink()
    shutil.rmtree(client / "stores")  # else the continual sequence resumes from its learned model
    cached = _cli("eval", DEMO, "--methods", METHODS, "--out", str(client), "--executor", "ray", "--address", head["client"])
    assert cached.returncode == 0, cached.stderr[-3000:]
    rows = read_rows(client / "results.jsonl")
    assert _outcomes(client) == _outcomes(tmp_path / "local")
    assert all(r.cached_calls == r.llm_calls for r in rows)


def test_a_spec_whose_plugin_is_missing_on_the_cluster_fails_saying_so(tmp_path, head):
    # Relying on the cluster's installation: the cluster has none.
    bare = _cli("eval", DEMO, "--methods", "llm-plan", "--out", str(tmp_path / "bare"), "--executor", "ray",
                "--address", head["gcs"], "--ray-runtime-env", "installed")
    assert bare.returncode == 2
    assert "cannot import 'climb_core'" in bare.stderr and "--ray-runtime-env ship" in bare.stderr
    assert "Traceback" not in bare.stderr

    # A runtime environment of one's own that forgets the planner's plugin.
    from climb_core.evaluation.ray_executor import runtime_env

    shipment = runtime_env("ship", DEMO, plan_units(DEMO, ["llm-plan"], ["blocksworld"], 1), None, head["gcs"])
    env = {k: v for k, v in shipment.runtime_env.items() if k != "working_dir"}
    env["py_modules"] = [p for p in env["py_modules"] if "fast_downward" not in Path(p).name]
    (tmp_path / "env.json").write_text(json.dumps(env))
    try:
        partial = _cli("eval", DEMO, "--methods", "llm-plan", "--out", str(tmp_path / "partial"), "--executor", "ray",
                       "--address", head["gcs"], "--ray-runtime-env", str(tmp_path / "env.json"))
    finally:
        shutil.rmtree(shipment.folder, ignore_errors=True)
    assert partial.returncode == 2, partial.stderr[-2000:]
    assert "planner 'fast-downward' (from climb-fast-downward here) is not installed on the cluster" in partial.stderr
    assert "Traceback" not in partial.stderr
    assert not (tmp_path / "partial" / "results.jsonl").exists()


def test_ray_client_without_grpc_names_the_extra(monkeypatch):
    import builtins

    from climb_core.errors import ClimbError
    from climb_core.evaluation.ray_executor import _import_ray

    real = builtins.__import__

    def no_grpc(name, *args, **kwargs):
        if name == "grpc":
            raise ImportError("No module named 'grpc'")
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_grpc)
    with pytest.raises(ClimbError) as err:
        _import_ray("ray://127.0.0.1:10001")
    assert "ray[client]" in err.value.message and "climb-core[ray]" in err.value.hint
