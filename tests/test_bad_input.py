"""Bad input to ``climb-cli compose``: broken specs (tests/bad_specs/*.yaml) and bad
command-line arguments. Each must end with exit code 2 and a message saying what is
wrong and where (``file:line`` where there is a line), never a traceback.

Each spec's first line says what the message must contain (``# expect: ...``); an
optional second line gives the line the message must point at (``# at: N``).
"""

from __future__ import annotations

import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
BAD = sorted((Path(__file__).parent / "bad_specs").glob("*.yaml"))
GOOD = "specs/blocksworld-known.yaml"


def expectation(path: Path) -> tuple[str, int | None]:
    lines = path.read_text().splitlines()
    assert lines[0].startswith("# expect: "), f"{path.name}: the first line must be '# expect: <fragment>'"
    at = int(lines[1].removeprefix("# at: ")) if len(lines) > 1 and lines[1].startswith("# at: ") else None
    return lines[0].removeprefix("# expect: "), at


def cli(*args: str, cwd: Path = REPO) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", "from climb_core.cli.main import main; main()", *args],
                          capture_output=True, text=True, cwd=cwd, timeout=120)


def relative(path: Path) -> str:
    return str(path.relative_to(REPO))


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory):
    """Every bad spec through the CLI, four at a time (each is a fresh interpreter)."""
    run_dir = tmp_path_factory.mktemp("runs")
    with ThreadPoolExecutor(max_workers=4) as pool:
        procs = pool.map(lambda p: cli("compose", relative(p), "--run-dir", str(run_dir / p.stem), "-q"), BAD)
        return dict(zip([p.name for p in BAD], procs))


def assert_refused(proc: subprocess.CompletedProcess, *fragments: str) -> None:
    out = proc.stdout + proc.stderr
    assert proc.returncode == 2, out
    assert "Traceback" not in out, out
    for fragment in fragments:
        assert fragment in proc.stderr, (fragment, proc.stderr)


def test_the_corpus_is_large():
    assert len(BAD) >= 15


@pytest.mark.parametrize("path", BAD, ids=[p.stem for p in BAD])
def test_a_bad_spec_is_refused_with_where_and_what(outcomes, path):
    fragment, at = expectation(path)
    proc = outcomes[path.name]
    assert_refused(proc, fragment)
    # Warnings about other installed plugins may come first; the error is the first other line.
    lines = [line for line in proc.stderr.splitlines() if not line.startswith("warning: ")]
    assert lines and lines[0].startswith("error: "), proc.stderr
    if at is not None:
        assert f"{relative(path)}:{at}:" in proc.stderr, proc.stderr
    assert not (Path(proc.args[-2]) / "results.jsonl").exists()  # nothing ran


# --------------------------------------------------------------------------- --set


@pytest.mark.parametrize("setting, fragment", [
    ("planner.timeot_s=5", "planner.timeot_s: fast-downward has no setting 'timeot_s' (did you mean \"timeout_s\"?)"),
    ("plannr.backend=pyperplan", "plannr: unknown key (did you mean \"planner\"?)"),
    ("planner.timeout_s=soon", "planner.timeout_s: expected a number, got 'soon'"),
    ("planner.timeout_s=0", "planner.timeout_s: expected a number of seconds above 0"),
    (".x=1", "the path must be dotted keys"),
    ("tasks.first=p01", "tasks is not a mapping"),
    ("planner.backend=[unclosed", "this is not valid YAML"),
    ("climb.max_rollouts=0", "climb.max_rollouts: expected an integer of at least 1"),
], ids=lambda v: v if "=" in v else None)
def test_a_bad_set_is_refused(setting, fragment):
    assert_refused(cli("compose", GOOD, "--set", setting, "--task", "p01", "-q"), fragment)


# --------------------------------------------------------------------------- arguments


@pytest.mark.parametrize("args, fragment", [
    (("compose", "specs/no-such-spec.yaml"), "no spec file at 'specs/no-such-spec.yaml'"),
    (("compose", "specs"), "is a directory"),
    (("compose", GOOD, "--frobnicate"), "No such option '--frobnicate'"),
    (("compose", GOOD, "--set", "planner"), "expected KEY=VALUE"),
    (("compose", GOOD, "--task", "p99"), "has no task 'p99'"),
    (("compose",), "Missing argument 'SPEC'"),
    (("compose", GOOD, "--run-dir", "specs/blocksworld.yaml"), "is a file"),
    (("frobnicate",), "No such command 'frobnicate'"),
    (("model", "show", "/nonexistent/store"), "/nonexistent/store"),
], ids=["missing-spec", "spec-is-a-directory", "unknown-option", "set-without-value", "unknown-task", "no-spec",
        "run-dir-is-a-file", "unknown-command", "model-show-missing-store"])
def test_bad_arguments_are_refused(args, fragment):
    assert_refused(cli(*args), fragment)
