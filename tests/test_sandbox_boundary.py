"""The parent side of the sandbox boundary: a hostile worker cannot make ``evaluate()``
overrun its timeout by more than a second, nor raise, nor put control characters in
front of a person; isolation modes fail closed; grounding functions may call each other.

The hostile workers here replace the real one at its process boundary: they are small
scripts speaking the worker's framed protocol the way a worker taken over by model code
might (the real worker's own defences are tested in test_sandbox.py and test_attacks.py).
"""

from __future__ import annotations

import json
import sys
import textwrap
from pathlib import Path
import time
import warnings

import pytest

from climb_core.sandbox import GroundingSandbox, Isolation, SandboxError, SandboxWarning, clean_text, jail

sys.path.insert(0, str(Path(__file__).parent))

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the sandbox's OS limits are Linux ones")

HOLDING = "def holding(state, a):\n    return state['gripper']['holding'] == a\n"
STATE = {"gripper": {"holding": "a"}}

_PRELUDE = """
import json, os, struct, sys, time
def send(obj=None, raw=None):
    body = raw if raw is not None else json.dumps(obj).encode()
    os.write(1, struct.pack('>I', len(body)) + body)
def request():
    n = struct.unpack('>I', os.read(0, 4))[0]
    data = b''
    while len(data) < n:
        data += os.read(0, n - len(data))
    return json.loads(data)
send({"ready": True, "pid": os.getpid(), "limits": {"mode": "hostile"}})
req = request()
"""

HOSTILE = {
    "trickle": "os.write(1, struct.pack('>I', 1000))\nwhile True:\n    os.write(1, b' ')\n    time.sleep(0.05)",
    "silent": "time.sleep(60)",
    "endless-frames": "while True:\n    send({'job': 0, 'values': '1'})\n    send({'start': 'holding'})",
    "deep-json": "send(raw=b'[' * 2000000)\ntime.sleep(60)",
    "huge-header": "os.write(1, struct.pack('>I', 2 ** 31))\ntime.sleep(60)",
    "not-json": "send(raw=b'{not json')\ntime.sleep(60)",
    "forged-job": "send({'job': 1, 'values': '1'})\ntime.sleep(60)",
    "wrong-length": "send({'job': 0, 'values': '1111'})\nsend({'done': req['id']})",
    "escapes": "send({'job': 0, 'error': {'kind': 'runtime', 'message': 'x\\x1b]0;owned\\x07\\x1b[2J\\u202eevil\\x00', 'line': -3}})"
               "\nsend({'done': req['id']})",
    "bad-kind": "send({'job': 0, 'error': {'kind': 'root-shell', 'message': 'hi'}})\nsend({'done': req['id']})",
    "dies": "os._exit(3)",
}


class HostileSandbox(GroundingSandbox):
    def __init__(self, behaviour: str, **kwargs) -> None:
        super().__init__(isolation="process-only", **kwargs)
        self.behaviour = behaviour

    def _worker_command(self):
        script = textwrap.dedent(_PRELUDE) + HOSTILE[self.behaviour]
        return [sys.executable, "-I", "-c", script], {"PATH": "/usr/bin:/bin"}, "/"


@pytest.mark.parametrize("behaviour", sorted(HOSTILE))
def test_a_hostile_reply_cannot_overrun_the_timeout_nor_raise(behaviour):
    timeout = 1.0
    with HostileSandbox(behaviour, timeout_s=timeout) as sb:
        started = time.monotonic()
        ev = sb.evaluate({"holding": HOLDING}, STATE, {"holding": [("a",), ("b",)]})
        elapsed = time.monotonic() - started
        # The promise of evaluate(): within its budget plus the margin, whatever the worker does.
        assert elapsed <= timeout + 1.0, f"{behaviour}: {elapsed:.2f} s"
        assert ev.values == {} and set(ev.errors) == {"holding"}
        err = ev.errors["holding"]
        assert err.kind in ("crash", "timeout", "runtime") and err.message.strip()
        assert "\x1b" not in err.message and "\x00" not in err.message and "\u202e" not in err.message
        if behaviour == "escapes":
            assert err.message == "xevil"  # the title sequence, its text and the controls are gone
            assert err.line is None  # a negative line is not believed
        # The sandbox still answers (a fresh worker, hostile again, but no exception).
        assert sb.evaluate({"holding": HOLDING}, STATE, {"holding": [("a",)]}) is not None


def test_the_deadline_covers_every_predicate_of_a_request():
    with HostileSandbox("trickle", timeout_s=0.5) as sb:
        started = time.monotonic()
        ev = sb.evaluate({"holding": HOLDING, "p": HOLDING.replace("holding(", "p(")}, STATE,
                         {"holding": [("a",)], "p": [("a",)]})
        assert time.monotonic() - started <= 2 * 0.5 + 1.0
        assert set(ev.errors) == {"holding", "p"}


def test_evaluate_never_raises_on_a_state_that_is_not_json():
    with GroundingSandbox(timeout_s=1.0) as sb:
        ev = sb.evaluate({"holding": HOLDING}, {"gripper": {"holding": object()}}, {"holding": [("a",)]})
        assert ev.errors["holding"].kind == "crash" and "JSON-like" in ev.errors["holding"].message


def test_clean_text_removes_escape_sequences_and_controls():
    assert clean_text("a\x1b[31mred\x1b[0m b\x07\x00\x9b c\u202ed\ttab\nline") == "ared b cd\ttab\nline"
    assert clean_text("x" * 10, limit=8).startswith("x") and len(clean_text("x" * 100, limit=40)) <= 40


# --------------------------------------------------------------------------- fail closed


NO_JAIL = Isolation(False, "user namespaces are disabled on this machine", None, False, ("platform: test",))


def test_without_the_jail_nothing_runs_and_require_says_what_to_do(monkeypatch):
    monkeypatch.setattr(jail, "probe", lambda: NO_JAIL)
    sb = GroundingSandbox(timeout_s=1.0)
    with pytest.raises(SandboxError) as info:
        sb.require()
    assert "user namespaces are disabled" in info.value.message and "process-only" in info.value.hint
    ev = sb.evaluate({"holding": HOLDING}, STATE, {"holding": [("a",)]})
    assert ev.errors["holding"].kind == "crash" and "not run" in ev.errors["holding"].message
    assert sb.worker_pid is None  # no worker was started


def test_process_only_is_an_explicit_loud_opt_out(monkeypatch, tmp_path, fresh_host):
    from climb_core.system.compose import compose
    from tabletop import TabletopPlugin
    from test_loop import table_spec as spec_for

    monkeypatch.setattr(jail, "probe", lambda: NO_JAIL)
    system = compose(spec_for(tmp_path, [], sandbox="process-only"), host=fresh_host(TabletopPlugin()))
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            sb = system.sandbox()
        assert any(issubclass(w.category, SandboxWarning) and "WITHOUT the OS jail" in str(w.message) for w in caught)
        assert sb.evaluate({"holding": HOLDING}, STATE, {"holding": [("a",)]}).values == {("holding", ("a",)): True}
        assert sb.limits["jail"] is False
    finally:
        system.close()
    strict = compose(spec_for(tmp_path, []), host=fresh_host(TabletopPlugin()))
    with pytest.raises(SandboxError):
        strict.sandbox()


def test_the_spec_names_the_isolation_modes(tmp_path):
    from climb_core.errors import SpecError
    from climb_core.system.spec import load_spec

    path = tmp_path / "s.yaml"
    path.write_text("name: x\nsuite: {backend: blocksworld, count: 2, seed: 0}\nenvironment: logical\n"
                    "planner: {backend: fast-downward}\nllm: {backend: replay, replies: []}\nmethod: climb\n"
                    "climb:\n  sandbox: proces-only\n")
    with pytest.raises(SpecError) as info:
        load_spec(str(path))
    assert info.value.path == "climb.sandbox" and info.value.line == 8 and "process-only" in str(info.value)


def test_doctor_reports_the_isolation(monkeypatch):
    from click.testing import CliRunner

    from climb_core.cli.main import cli

    out = CliRunner().invoke(cli, ["doctor", "--json"])
    assert out.exit_code == 0, out.output
    facts = json.loads(out.output)
    assert facts["jail"] is jail.probe().jail and facts["modes"] == ["jail", "process-only"]
    monkeypatch.setattr(jail, "probe", lambda: NO_JAIL)
    out = CliRunner().invoke(cli, ["doctor"])
    assert "NO OS JAIL" in out.output and "process-only" in out.output and out.exit_code == 1


# --------------------------------------------------------------------------- calls between grounding functions


def test_a_grounding_function_may_call_another():
    handempty = "def handempty(state):\n    return not any(holding(state, x) for x in ('a', 'b'))\n"
    with GroundingSandbox(timeout_s=2.0) as sb:
        assert sb.check({"holding": HOLDING, "handempty": handempty}) == {}
        ev = sb.evaluate({"holding": HOLDING, "handempty": handempty}, STATE, {"handempty": [()]})
        assert ev.values == {("handempty", ()): False}, ev.errors
        ev = sb.evaluate({"holding": HOLDING, "handempty": handempty}, {"gripper": {"holding": None}}, {"handempty": [()]})
        assert ev.values == {("handempty", ()): True}


def test_calls_in_a_cycle_stop_at_the_depth_limit_with_a_clear_error():
    ping = "def ping(state, a):\n    return pong(state, a)\n"
    pong = "def pong(state, a):\n    return ping(state, a)\n"
    with GroundingSandbox(timeout_s=2.0) as sb:
        ev = sb.evaluate({"ping": ping, "pong": pong}, STATE, {"ping": [("a",)]})
        err = ev.errors["ping"]
        assert err.kind == "runtime" and "more than 8 deep" in err.message and "ping -> pong -> ping" in err.message
        assert err.line == 2


def test_a_failure_inside_a_called_function_names_it():
    broken = "def holding(state, a):\n    return state['hand'][a]\n"
    user = "def free(state, a):\n    return not holding(state, a)\n"
    with GroundingSandbox(timeout_s=2.0) as sb:
        ev = sb.evaluate({"holding": broken, "free": user}, STATE, {"free": [("a",)]})
        err = ev.errors["free"]
        assert err.kind == "runtime" and "KeyError" in err.message and "inside `holding`" in err.message


def test_the_grounder_lets_new_functions_call_the_models_existing_ones():
    from climb_core.loop.grounding import Grounder
    from climb_core.types import Predicate

    domain = "(define (domain d) (:predicates (holding ?x) (handempty)) (:action noop :parameters () :precondition () :effect ()))"
    problem = "(define (problem p) (:domain d) (:objects a b) (:init) (:goal (and)))"
    with GroundingSandbox(timeout_s=2.0) as sb:
        preds = (Predicate("handempty", (), "the hand is empty"),)
        new = {"handempty": "def handempty(state):\n    return not holding(state, 'a')\n"}
        assert Grounder(sb).test(domain, problem, preds, new, STATE, library={"holding": HOLDING}) == {}
        errors = Grounder(sb).test(domain, problem, preds, new, STATE)
        assert "NameError" in errors["handempty"] or "holding" in errors["handempty"]


def test_the_loop_accepts_and_keeps_a_grounding_function_written_with_another(tmp_path, fresh_host):
    from climb_core.store.model_store import ModelStore
    from climb_core.system.compose import compose
    from tabletop import GROUNDING, TabletopPlugin
    from test_loop import BASE, FREE_DOMAIN, T01, fence, table_spec

    handempty = "def handempty(state):\n    return not any(holding(state, n) for n in state if n != 'gripper')\n"
    sources = [handempty if n == "handempty" else GROUNDING[n] for n in BASE + ["free"]]
    replies = [
        "Model.\n" + fence("pddl", FREE_DOMAIN) + "\n" + fence("pddl", T01),
        "Here.\n" + fence("python", "\n\n".join(sources)),
    ]
    system = compose(table_spec(tmp_path, replies), host=fresh_host(TabletopPlugin()))
    try:
        result = system.run(run_dir=str(tmp_path / "run"))
    finally:
        system.close()
    task = result.results[0]
    assert task.success and task.llm_calls == 2, task.reason  # no regeneration was needed
    assert ModelStore(tmp_path / "store").load().predicate("handempty").grounding.strip() == handempty.strip()
