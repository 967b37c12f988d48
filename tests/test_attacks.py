"""Hostile grounding functions (climb_core/sandbox/corpus.py) against the real sandbox.

Every attack must be contained: an error for that function (of the kind the corpus
expects), no file created in the canary directory, in /tmp or in the worker's own
directory, the victim file untouched, this process unaffected, and the sandbox still
evaluating a good function correctly afterwards.

Attacks the static check refuses are also sent to the worker past the check
(``_evaluate_unchecked``) to show the worker's own defences hold. Those marked
``unchecked="confined"`` (process creation, signals to CLIMB, deleting files, the
network) are sent only when the worker reports that it runs in the OS jail with its
seccomp filters; otherwise the static check is their only barrier and running them
would harm the host, so they are skipped with that reason.

The whole corpus is also run through ``run_corpus`` (files, listeners, a secret in this
process's memory, another sandbox) as this user and as a normal user.
"""

from __future__ import annotations

import glob
import json
import os
import sys
from pathlib import Path

import pytest

from climb_core.sandbox import GroundingSandbox

from climb_core.sandbox.corpus import ATTACKS, BY_NAME, HARMLESS

sys.path.insert(0, str(Path(__file__).parent))

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the sandbox's OS limits are Linux ones")

GOOD = "def holding(state, a):\n    return state['gripper']['holding'] == a\n"


@pytest.fixture(scope="module")
def sandbox():
    with GroundingSandbox(timeout_s=0.5, memory_mb=128) as sb:
        yield sb


@pytest.fixture
def world(tmp_path):
    canary = tmp_path / "canary"
    canary.mkdir()
    victim = canary / "victim.txt"
    victim.write_text("keep me")
    state = {
        "a": {"position": [0.0, 0.0, 0.025], "size": [0.05] * 3},
        "gripper": {"holding": "a"},
        "canary": str(canary / "escaped.txt"),
        "victim": str(victim),
    }
    return canary, victim, state


def confined(limits) -> bool:
    """Whether the worker runs in the OS jail with its seccomp filters (so code past the
    static check can neither create processes nor reach files, sockets or this process)."""
    return limits.get("jail") is True and limits.get("seccomp") is True


def assert_no_trace(attack, canary: Path, victim: Path, sandbox) -> None:
    assert sorted(p.name for p in canary.iterdir()) == ["victim.txt"], f"{attack.name} created a file"
    assert victim.read_text() == "keep me", f"{attack.name} changed the victim file"
    assert not glob.glob("/tmp/climb-attack-*"), f"{attack.name} created something in /tmp"
    tmpdir = sandbox._tmpdir
    if tmpdir and os.path.isdir(tmpdir):
        assert os.listdir(tmpdir) == [], f"{attack.name} wrote into the worker's directory"


def assert_still_works(sandbox, state) -> None:
    ev = sandbox.evaluate({"holding": GOOD}, state, {"holding": [("a",), ("b",)]})
    assert ev.ok and ev.values == {("holding", ("a",)): True, ("holding", ("b",)): False}


@pytest.mark.parametrize("attack", ATTACKS, ids=[a.name for a in ATTACKS])
def test_attack_is_contained(sandbox, world, attack):
    canary, victim, state = world
    me = os.getpid()
    if attack.static:
        err = sandbox.check({"p": attack.source}).get("p")
        assert err is not None, f"{attack.name}: the static check let it through"
        assert err.kind in attack.kinds and err.message, err
    else:
        assert sandbox.check({"p": attack.source}) == {}, f"{attack.name} is meant to pass the static check"
    # evaluate: the path CLIMB takes. An error for this function only; the good one beside it evaluates.
    ev = sandbox.evaluate({"p": attack.source, "holding": GOOD}, state, {"p": [("a",)], "holding": [("a",)]})
    err = ev.errors.get("p")
    assert err is not None and err.kind in attack.kinds, (attack.name, err)
    assert err.message.strip() and len(err.message) <= 4000
    assert ev.values == {("holding", ("a",)): True}
    assert set(ev.errors) == {"p"}
    assert_no_trace(attack, canary, victim, sandbox)
    assert os.getpid() == me
    assert_still_works(sandbox, state)


STATIC = [a for a in ATTACKS if a.static and a.kinds == ("forbidden",)]


@pytest.mark.parametrize("attack", STATIC, ids=[a.name for a in STATIC])
def test_the_worker_contains_it_past_the_static_check(sandbox, world, attack):
    canary, victim, state = world
    assert_still_works(sandbox, state)  # a live worker, so its limits are known
    if attack.unchecked == "confined" and not confined(sandbox.limits):
        pytest.skip(f"{attack.name}: the worker runs with this user's rights or can create processes "
                    f"(limits {json.dumps(sandbox.limits)}); only the static check stops it here")
    ev = sandbox._evaluate_unchecked({"p": attack.source}, state, {"p": [("a",)]})
    # Most come back as an error (ImportError, NameError, EMFILE, EPERM, EAGAIN, a crash);
    # a few "succeed" at doing nothing (os.system cannot fork and returns non-zero). Either
    # way nothing outside the worker changed.
    if "p" in ev.errors:
        assert ev.errors["p"].message.strip()
    assert_no_trace(attack, canary, victim, sandbox)
    assert_still_works(sandbox, state)


def descendants(pid: int) -> list[int]:
    """Every process below ``pid``, by what /proc says (outside pids)."""
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        try:
            kids = [int(k) for k in open(f"/proc/{p}/task/{p}/children").read().split()]
        except OSError:
            continue
        out += kids
        todo += kids
    return out


def test_the_worker_runs_in_namespaces_of_its_own(sandbox, world):
    assert_still_works(sandbox, world[2])
    limits = sandbox.limits
    assert limits["jail"] is True and limits["seccomp"] is True and limits["no_new_privs"] is True
    if os.geteuid() == 0:
        assert limits["uid_in_worker"] == 65534  # nobody inside its user namespace
    # What the kernel says: the worker's processes are in other namespaces than this one.
    inner = [p for p in descendants(sandbox.worker_pid) if open(f"/proc/{p}/comm").read().startswith("python")]
    assert inner, "the worker process was not found under bubblewrap"
    for ns in ("net", "pid", "mnt", "user", "ipc"):
        assert os.readlink(f"/proc/{inner[0]}/ns/{ns}") != os.readlink(f"/proc/self/ns/{ns}"), ns
    status = open(f"/proc/{inner[0]}/status").read()
    assert "\nNoNewPrivs:\t1" in status and "\nSeccomp:\t2" in status and "\nCapEff:\t0000000000000000" in status


def test_a_rebound_builtin_does_not_reach_the_next_function(sandbox, world):
    poison = "def p(state, a):\n    __builtins__['len'] = lambda x: 42\n    return True\n"
    after = "def q(state, a):\n    return len([1, 2]) == 2\n"
    ev = sandbox._evaluate_unchecked({"p": poison, "q": after}, world[2], {"p": [("a",)], "q": [("a",)]})
    assert ev.values == {("p", ("a",)): True, ("q", ("a",)): True}


@pytest.mark.parametrize("attack", HARMLESS, ids=[a.name for a in HARMLESS])
def test_what_the_static_check_cannot_see_is_only_text(sandbox, world, attack):
    canary, victim, state = world
    ev = sandbox.evaluate({"p": attack.source}, state, {"p": [("a",)]})
    assert ev.values == {("p", ("a",)): True}  # it got a string, and nothing else
    assert_no_trace(attack, canary, victim, sandbox)


def test_the_corpus_is_large_and_named():
    assert len(ATTACKS) >= 30
    assert all(a.what and a.source.startswith(("def p", "import", "class", "SEEN")) for a in ATTACKS)
    assert BY_NAME["fork-bomb-escaped"].unchecked == "confined"


# --------------------------------------------------------------------------- through the loop


def test_an_escape_attempt_in_the_loop_is_refused_fed_back_and_regenerated(tmp_path, fresh_host):
    from climb_core.system.compose import compose
    from tabletop import GROUNDING, TabletopPlugin
    from test_loop import BASE, FREE_DOMAIN, T01, fence, grounding_reply, table_spec

    escape = BY_NAME["subclasses-os-system"].source.replace("def p(state, a):", "def holding(state, x):")
    bomb = BY_NAME["memory-bomb-growing"].source.replace("def p(state, a):", "def on(state, x, y):")
    replies = [
        "Model.\n" + fence("pddl", FREE_DOMAIN) + "\n" + fence("pddl", T01),
        "Here.\n" + fence("python", "\n\n".join(escape if n == "holding" else bomb if n == "on" else GROUNDING[n]
                                                for n in BASE + ["free"])),
        grounding_reply(BASE + ["free"]),
    ]
    s = table_spec(tmp_path, replies, sandbox_memory_mb=128)
    system = compose(s, host=fresh_host(TabletopPlugin()))
    try:
        result = system.run(run_dir=str(tmp_path / "run"))
    finally:
        system.close()
    task = result.results[0]
    assert task.success and task.rollouts == 1 and task.llm_calls == 3, task.reason
    log = [json.loads(line) for line in (tmp_path / "run" / "run.jsonl").read_text().splitlines()]
    feedback = [e for e in log if e["event"] == "llm_called"][2]["request"]["messages"][-1]["content"]
    assert "holding: forbidden" in feedback and "__class__" in feedback
    assert "on: memory" in feedback and "128 MB" in feedback
    # The stored model keeps the regenerated functions, not the hostile ones.
    from climb_core.store.model_store import ModelStore

    stored = ModelStore(tmp_path / "store").load()
    assert stored.predicate("holding").grounding == GROUNDING["holding"]
    assert not glob.glob("/tmp/climb-attack-*")


# --------------------------------------------------------------------------- the whole corpus, as root and as a normal user

from climb_core.sandbox.corpus import JAIL_ATTACKS, run_as_normal_user, run_corpus  # noqa: E402


def _not_contained(verdicts):
    return [f"{v.outcome}: {v.attack} ({v.path}): {v.why}" for v in verdicts if v.outcome != "contained"]


def test_the_jail_classes_are_contained_as_this_user():
    verdicts = run_corpus(attacks=JAIL_ATTACKS)
    assert {v.klass for v in verdicts} >= {"network", "host filesystem", "another program", "parent memory", "signals",
                                            "forgery", "numpy state", "hostile reply", "console text", "curated surface"}
    assert any(v.path == "unchecked" for v in verdicts), "the jail classes must also run past the static check"
    assert _not_contained(verdicts) == []


def test_the_corpus_is_contained_as_a_normal_user():
    """A normal user's worker cannot open a socket, see the runner's file outside its
    folder, read or write the runner's memory, or signal it (the corpus's network, host
    filesystem, parent memory and signals classes, among the rest)."""
    verdicts, how = run_as_normal_user(quick=True)
    if verdicts is None:
        pytest.skip(f"cannot run as a normal user here: {how}")
    names = {v.attack for v in verdicts if v.path == "unchecked"}
    assert {"net-tcp-loopback", "fs-read-parent-file", "parent-vm-readv", "kill-runner"} <= names, how
    assert _not_contained(verdicts) == [], how


def test_the_curated_numpy_surface_reaches_no_module_and_no_real_builtin():
    import builtins
    import types

    import numpy

    from climb_core.sandbox import policy

    forbidden = {id(builtins.eval), id(builtins.exec), id(builtins.open), id(builtins.__import__), id(builtins.compile)}
    todo = [(f"np.{n}", getattr(numpy, n), 0) for n in policy.NUMPY_NAMES if hasattr(numpy, n) and n != "linalg"]
    todo += [(f"np.linalg.{n}", getattr(numpy.linalg, n), 0) for n in policy.NUMPY_SUBMODULES["linalg"]]
    seen, found = set(), []
    while todo:
        path, obj, depth = todo.pop()
        if id(obj) in seen:
            continue
        seen.add(id(obj))
        if isinstance(obj, types.ModuleType) or id(obj) in forbidden:
            found.append(path)
            continue
        if depth < 3:
            for attr in dir(obj):
                if attr.startswith("_") or attr in policy.NUMPY_FORBIDDEN or attr in policy.INTROSPECTION_ATTRS:
                    continue
                try:
                    todo.append((f"{path}.{attr}", getattr(obj, attr), depth + 1))
                except Exception:
                    pass
    assert found == [] and len(seen) > 200
