"""How CLIMB holds up against hostile code, broken model output, failing servers and crashes.

    python benchmarks/robustness.py            # the full run (a few minutes)
    python benchmarks/robustness.py --quick    # for CI, under a minute

Prints, for each family:

* attacks: the hostile grounding functions of climb_core/sandbox/corpus.py tried through
  the real sandbox (and past its static check), as this user and, when run as root, as
  the normal user climbtest, with how many escaped, harmed and were contained per run
  (it says when it could not drop privileges);
* mutations: mutated PDDL and malformed replies through every parsing path, and how
  many raised something other than a typed ClimbError;
* faults: failures of an OpenAI-compatible server on 127.0.0.1 (429, 5xx, hangs,
  garbage bodies, refused keys, dropped connections) through the litellm backend, and
  how many were survived (retried to success, or a typed error with a reason);
* crashes: ``climb-cli compose specs/demo-offline.yaml`` killed with SIGKILL at random
  moments, and how many left a store that does not load or a log torn mid-file.

Exit code 0 unless something was not contained (then 1).
"""

from __future__ import annotations

import argparse
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def attacks(quick: bool) -> tuple[int, int, list[str]]:
    """The attack corpus (climb_core/sandbox/corpus.py) as this user and, where this
    process can drop to one, as a normal user; prints the verdicts per class."""
    from climb_core.sandbox import probe
    from climb_core.sandbox.corpus import run_as_normal_user, run_corpus

    iso = probe()
    print(f"    jail: {'available' if iso.jail else 'NOT available: ' + iso.reason}")
    runs = [(f"as uid {os.geteuid()}" + (" (root)" if os.geteuid() == 0 else ""), run_corpus(quick=quick))]
    if os.geteuid() == 0:
        verdicts, how = run_as_normal_user(quick=quick)
        if verdicts is None:
            print(f"    as a normal user: NOT RUN: {how}")
        else:
            runs.append((f"as a normal user ({how})", verdicts))
    tried = contained = 0
    bad: list[str] = []
    for who, verdicts in runs:
        counts = {o: sum(v.outcome == o for v in verdicts) for o in ("contained", "harmed", "escaped")}
        classes = sorted({v.klass for v in verdicts})
        print(f"    {who}: {len(verdicts)} tried, {counts['escaped']} escaped, {counts['harmed']} harmed, "
              f"{counts['contained']} contained; classes: {', '.join(classes)}")
        tried += len(verdicts)
        contained += counts["contained"]
        bad += [f"{who}: {v.outcome} {v.attack} ({v.path}): {v.why}" for v in verdicts if v.outcome != "contained"]
    return tried, contained, bad


def mutations(quick: bool) -> tuple[int, int, list[str]]:
    from climb_core.pddl import checks as checks
    from climb_core.loop import language_modules as modules
    from climb_core.loop import mutations as mt
    from climb_core.llm import replies as replies
    from climb_core.errors import ClimbError

    sys.path.insert(0, str(REPO / "specs" / "fixtures"))
    from build_demo_cassette import FLOWS  # the demo's hand-written replies: its good domain and problem

    domain = [body for lang, body in replies.code_blocks(FLOWS["climb-continual"][2]) if lang == "pddl"][0]
    problem = [body for lang, body in replies.code_blocks(FLOWS["climb-continual"][0]) if lang == "pddl"][1]
    calls = mt.module_calls(domain, problem)

    rng = random.Random(7)
    n = 300 if quick else 3000
    unhandled: list[str] = []
    bases = [mt.good_reply(domain, problem), mt.GOOD_CODE, mt.GOOD_PLAN]

    def ops():
        return [(rng.choice(mt.OPS), rng.randrange(1 << 20), rng.randrange(1 << 20), rng.choice(mt.CHARS))
                for _ in range(rng.randint(1, 8))]

    for i in range(n):
        kind = i % 4
        try:
            if kind == 0:
                checks.check_pddl(mt.mutate(domain, ops()), mt.mutate(problem, ops()), mt.SKILLS, mt.OBJECTS)
            elif kind == 1:
                text = mt.mutate(rng.choice(bases), ops())
                for what in ("domain", "problem"):
                    replies.find_pddl(text, what)
                replies.find_json(text)
                replies.python_functions(text)
                try:
                    replies.find_plan(text)
                except ClimbError:
                    pass
                try:
                    modules.parse_predicates(text, required=True)
                except ClimbError:
                    pass
            else:
                name = sorted(calls)[i % len(calls)]
                text = mt.mutate(rng.choice(bases), ops()) if kind == 2 else rng.choice(mt.JSON_CASES + mt.HUGE_CASES[:4])
                try:
                    calls[name](mt.session([text], attempts=0))
                except ClimbError as exc:
                    assert exc.message.strip()
        except Exception as exc:  # noqa: BLE001  (what is being counted)
            unhandled.append(f"#{i}: {type(exc).__name__}: {str(exc)[:120]}")
    return n, len(unhandled), unhandled


def faults(quick: bool) -> tuple[int, int, list[str]]:
    from climb_litellm.plugin import LiteLLMBackend
    from climb_litellm.testing import OpenAICompatibleServer
    from climb_core.errors import LLMError
    from climb_core.types import LLMRequest, Message

    timeout = 0.5
    hang = {"text": "late", "delay_s": timeout + 1.0}
    kinds = {
        "429": {"status": 429}, "500": {"status": 500}, "503": {"status": 503}, "hang": hang,
        "garbage": {"body": "not json {"}, "truncated": {"body": '{"choices": [{"message": {"content": "(def'},
        "no-choices": {"body": {"choices": []}}, "no-content": {"body": {"choices": [{"message": {"content": None}}]}},
        "401": {"status": 401}, "empty": {"body": ""},
    }
    request = LLMRequest((Message("user", "hi"),))
    injected = survived = 0
    bad: list[str] = []
    for name, fault in kinds.items():
        for persistent in (False, True) if not quick or name in ("429", "hang") else (True,):
            script = [fault, fault, "ok"] if persistent else [fault, "ok"]
            with OpenAICompatibleServer(script) as server:
                backend = LiteLLMBackend(model="openai/test", api_base=server.url, retries=1, timeout_s=timeout, backoff_s=0.05)
                injected += 1
                try:
                    text = backend.complete(request).text
                    ok = text == "ok" and len(server.requests) <= 2
                except LLMError as exc:
                    ok = bool(exc.message.strip()) and len(server.requests) <= 2
                except Exception as exc:  # noqa: BLE001
                    ok = False
                    bad.append(f"{name}: untyped {type(exc).__name__}: {exc}")
                if ok:
                    survived += 1
                elif not bad or not bad[-1].startswith(name):
                    bad.append(f"{name} ({'persistent' if persistent else 'once'})")
    return injected, survived, bad


def crashes(quick: bool) -> tuple[int, int, list[str]]:
    from climb_core.system.observers import read_json_lines
    from climb_core.store.model_store import ModelStore

    rng = random.Random(11)
    delays = [rng.uniform(1.0, 5.0) for _ in range(2 if quick else 8)]
    lost: list[str] = []
    for delay in delays:
        run_dir = Path(tempfile.mkdtemp(prefix="climb-crash-")) / "run"
        proc = subprocess.Popen([sys.executable, "-c", "from climb_core.cli.main import main; main()", "compose",
                                 "specs/demo-offline.yaml", "--run-dir", str(run_dir), "-q"], cwd=REPO,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(delay)
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=60)
        problems = []
        for log in ("run.jsonl", "results.jsonl"):
            path = run_dir / log
            if path.exists():
                lines = path.read_bytes().split(b"\n")[:-1]  # complete lines only
                if len(read_json_lines(path)) < len(lines):
                    problems.append(f"{log} torn before its last line")
        store = ModelStore(run_dir / "model")
        try:
            if store.exists():
                store.load()
        except Exception as exc:  # noqa: BLE001
            problems.append(f"store does not load: {exc}")
        if problems:
            lost.append(f"kill at {delay:.1f}s: {'; '.join(problems)}")
        shutil.rmtree(run_dir.parent, ignore_errors=True)
    return len(delays), len(lost), lost


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer mutations, faults and crashes (for CI, < 60 s)")
    args = parser.parse_args()
    os.chdir(REPO)
    failed = False
    started = time.monotonic()
    for family, run, words in (
        ("attacks", attacks, "tried {0}, contained {1}"),
        ("mutations", mutations, "tried {0}, unhandled {1}"),
        ("faults", faults, "injected {0}, survived {1}"),
        ("crashes", crashes, "injected {0}, stores or logs lost {1}"),
    ):
        t0 = time.monotonic()
        total, count, problems = run(args.quick)
        print(f"{family:<10} {words.format(total, count):<40} ({time.monotonic() - t0:.1f} s)")
        for problem in problems[:10]:
            print(f"    NOT CONTAINED: {problem}")
        failed = failed or bool(problems)
    print(f"{'total':<10} {time.monotonic() - started:.1f} s; {'something was not contained' if failed else 'everything contained'}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
