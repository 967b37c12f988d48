"""Crash safety of a whole run: ``climb-cli compose`` killed with SIGKILL midway.

After each kill, at a different moment of the offline demo (three tasks, a repair, two
saves), the run's ``results.jsonl`` and ``run.jsonl`` must be valid JSON lines up to the
last complete line (only the very last line may be torn, and readers skip it), and the
world-model store in the run directory must load whatever version it has.

Decision: the writers append each line in a single ``write`` on an ``O_APPEND``
descriptor (``climb_core.system.observers.JsonLinesAppender``); a kill in the middle of a
large write can still tear the last line, so readers tolerate a torn last line
(``climb_core.system.observers.read_json_lines``, ``climb_core.evaluation.sweep.read_rows``), and a
writer reopening a file ends a torn tail first, so later lines are never glued to it.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from climb_core.system.observers import JsonLinesAppender, RunLog, read_json_lines
from climb_core.store.model_store import ModelStore

REPO = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="SIGKILL and /proc are POSIX/Linux")

# Moments to kill at, seconds after start (the demo takes ~6 s here, ~1.5 s of it imports);
# jittered with a fixed seed so a failure can be reproduced.
DELAYS = [1.2, 2.0, 2.8, 3.6, 4.6]


def check_json_lines(path: Path) -> list:
    """Every line but the last must parse; the last may be torn. Returns the records."""
    if not path.exists():
        return []
    raw = path.read_bytes()
    lines = raw.split(b"\n")
    complete, tail = lines[:-1], lines[-1]  # tail: b"" when the file ends with a newline
    records = []
    for number, line in enumerate(complete, start=1):
        records.append(json.loads(line))  # a torn line in the middle would fail here
        assert isinstance(records[-1], dict), (path, number)
    if tail:
        with pytest.raises(ValueError):
            json.loads(tail)  # a torn line is acceptable only as the last one
    assert read_json_lines(path) == records
    return records


def kill_demo_at(run_dir: Path, delay: float) -> int:
    proc = subprocess.Popen([sys.executable, "-c", "from climb_core.cli.main import main; main()", "compose",
                             "specs/demo-offline.yaml", "--run-dir", str(run_dir), "-q"], cwd=REPO,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(delay)
    if proc.poll() is None:
        os.kill(proc.pid, signal.SIGKILL)  # only the process this test started
    return proc.wait(timeout=60)


@pytest.mark.parametrize("delay", DELAYS, ids=[f"{d}s" for d in DELAYS])
def test_sigkill_midway_leaves_valid_logs_and_a_store_that_loads(tmp_path, delay):
    delay += random.Random(int(delay * 10)).uniform(-0.4, 0.4)
    run_dir = tmp_path / "run"
    code = kill_demo_at(run_dir, delay)
    assert code in (-signal.SIGKILL, 0), code  # killed, or (on a fast machine) finished first
    events = check_json_lines(run_dir / "run.jsonl")
    rows = check_json_lines(run_dir / "results.jsonl")
    if events:
        assert events[0]["event"] == "run_started"
    finished = [e for e in events if e["event"] == "task_finished"]
    assert len(rows) >= len(finished) - 1  # results.jsonl is written just before task_finished
    store = ModelStore(run_dir / "model")
    if store.exists():
        model = store.load()
        assert model.domain.strip().startswith("(define") and model.version >= 1
        assert [v.version for v in store.versions()] == list(range(1, len(store.versions()) + 1))
        solved = [r for r in rows if r["success"]]
        assert len(store.versions()) >= len(solved)  # each solved task saved before its result was written
    if code == 0:
        assert len(rows) == 3


def test_a_torn_last_line_is_ended_before_the_next_run_appends(tmp_path):
    path = tmp_path / "run.jsonl"
    path.write_bytes(b'{"event": "run_started"}\n{"event": "llm_cal')  # killed mid-line
    log = RunLog(path)
    log.write("run_started", again=True)
    log.close()
    lines = path.read_bytes().split(b"\n")
    assert lines[1] == b'{"event": "llm_cal'  # the torn line stays alone on its line ...
    assert json.loads(lines[2])["again"] is True  # ... and the next record is whole
    assert [r["event"] for r in read_json_lines(path)] == ["run_started", "run_started"]


def test_one_write_per_line_even_for_large_records(tmp_path, monkeypatch):
    writes = []
    real = os.write
    monkeypatch.setattr(os, "write", lambda fd, data: writes.append(len(data)) or real(fd, data))
    out = JsonLinesAppender(tmp_path / "big.jsonl")
    out.append({"text": "x" * 1_000_000})
    out.close()
    out.close()
    assert len(writes) == 1 and writes[0] > 1_000_000
    assert read_json_lines(tmp_path / "big.jsonl")[0]["text"] == "x" * 1_000_000
    assert read_json_lines(tmp_path / "missing.jsonl") == []
