"""The plugin manager: loading, failures, conflicts, contracts, and `plugins list`."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import attrs
import pytest

import climb_core
from climb_core.errors import PluginError, UnknownComponentError
from climb_core.plugins import PluginHost, PluginLoadWarning
from climb_core.types import PlannerResult, PlanStatus

BUNDLED = {"climb-fast-downward", "climb-pyperplan", "climb-logical", "climb-litellm", "climb-pybullet", "climb-apriltag",
           "climb-ur", "climb-mujoco"}


@attrs.define
class TinyPlanner:
    """A planner that never finds a plan (a test double registered by a test plugin)."""

    supported_requirements = frozenset({":strips"})

    def solve(self, domain, problem, timeout_s=None):
        return PlannerResult(PlanStatus.UNSOLVABLE, planner="tiny")


class TinyPlugin:
    @climb_core.hookimpl
    def register_planners(self, register):
        register(TinyPlanner, name="tiny")


def test_builtins_and_bundled_plugins_register_through_hooks():
    host = PluginHost.load()
    assert "replay" in host.names("llm_backend")
    assert "up" in host.names("validator")
    assert "ground-truth" in host.names("perception")
    assert {"fast-downward", "pyperplan"} <= set(host.names("planner"))
    dists = {i.distribution for i in host.plugins()}
    assert "climb-core" in dists and BUNDLED <= dists
    fd = host.get("planner", "fast-downward")
    assert (fd.plugin, fd.distribution) == ("fast-downward", "climb-fast-downward")


def test_unknown_component_says_did_you_mean_and_lists_choices():
    host = PluginHost.load()
    with pytest.raises(UnknownComponentError) as err:
        host.get("planner", "fast-downwrd")
    assert 'did you mean "fast-downward"' in err.value.message
    assert "pyperplan" in err.value.message


def test_extra_plugin_registers_and_is_attributed(fresh_host):
    host = fresh_host(TinyPlugin())
    reg = host.get("planner", "tiny")
    assert reg.factory is TinyPlanner
    info = next(i for i in host.plugins() if i.name == reg.plugin)
    assert ("planner", "tiny") in info.components
    assert "register_planners" in info.hooks


def test_plugin_failing_to_import_is_reported_and_others_keep_working(fake_distribution, monkeypatch):
    monkeypatch.delenv("CLIMB_STRICT_PLUGINS", raising=False)
    fake_distribution("climb-broken", "climb_broken_mod", "raise RuntimeError('boom at import')")
    with pytest.warns(PluginLoadWarning, match=r"climb-broken.*boom at import"):
        host = PluginHost.load()
    info = next(i for i in host.plugins() if i.distribution == "climb-broken")
    assert "boom at import" in info.errors[0]
    assert "fast-downward" in host.names("planner")  # the others still load


def test_strict_mode_makes_a_broken_plugin_an_error(fake_distribution, monkeypatch):
    fake_distribution("climb-broken", "climb_broken_mod2", "import does_not_exist_anywhere")
    monkeypatch.setenv("CLIMB_STRICT_PLUGINS", "1")
    with pytest.raises(PluginError, match="climb-broken"):
        PluginHost.load()


def test_misspelled_hook_fails_loudly():
    class Misspelled:
        @climb_core.hookimpl
        def register_planner(self, register):  # no such hook: register_planners
            pass

    with pytest.raises(PluginError, match="register_planner"):
        PluginHost.load(extra=[("misspelled", Misspelled())])


def test_two_plugins_one_name_is_an_error_naming_both():
    class Other:
        @climb_core.hookimpl
        def register_planners(self, register):
            register(TinyPlanner, name="tiny")

    with pytest.warns(PluginLoadWarning, match="two plugins"):
        host = PluginHost.load(extra=[("first", TinyPlugin()), ("second", Other())])
    with pytest.raises(PluginError) as err:
        host.get("planner", "tiny")
    assert "'first'" in err.value.message and "'second'" in err.value.message


def test_component_class_breaking_its_contract_is_refused():
    class NoSolve:
        supported_requirements = frozenset()

    class Bad:
        @climb_core.hookimpl
        def register_planners(self, register):
            register(NoSolve, name="nosolve")

    with pytest.warns(PluginLoadWarning, match=r"missing solve\(\)"):
        host = PluginHost.load(extra=[("bad", Bad())])
    assert "nosolve" not in host.names("planner")


def test_strict_mode_re_raises_a_registration_failure(monkeypatch):
    class Raises:
        @climb_core.hookimpl
        def register_planners(self, register):
            raise ValueError("cannot register")

    monkeypatch.setenv("CLIMB_STRICT_PLUGINS", "1")
    with pytest.raises(PluginError, match="cannot register"):
        # No entry points: in strict mode any other broken install would raise first.
        PluginHost.load(entry_points=[], extra=[("raises", Raises())])


def _cli(*args, env=None):
    return subprocess.run([sys.executable, "-c", "from climb_core.cli.main import main; main()", *args],
                          capture_output=True, text=True, env={**os.environ, **(env or {})}, timeout=120)


def test_plugins_list_json_shows_every_bundled_plugin_with_version():
    proc = _cli("plugins", "list", "--json")
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    by_dist = {d["distribution"]: d for d in data}
    assert BUNDLED | {"climb-core"} <= set(by_dist)
    for dist in BUNDLED:
        assert by_dist[dist]["version"], dist
        assert by_dist[dist]["errors"] == [], by_dist[dist]
        assert by_dist[dist]["components"], dist
    assert {"kind": "planner", "name": "fast-downward"} in by_dist["climb-fast-downward"]["components"]


def test_cli_survives_a_plugin_that_raises_on_import(fake_distribution):
    site = fake_distribution("climb-explodes", "climb_explodes_mod", "raise ImportError('no such thing')")
    env = {"PYTHONPATH": os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")]), "CLIMB_STRICT_PLUGINS": ""}
    proc = _cli("plugins", "list", "--json", env=env)
    assert proc.returncode == 0, proc.stderr
    assert "climb-explodes" in proc.stderr  # the warning names the distribution
    data = {d["distribution"]: d for d in json.loads(proc.stdout)}
    assert "no such thing" in data["climb-explodes"]["errors"][0]
    assert data["climb-fast-downward"]["errors"] == []
    help_proc = _cli("--help", env=env)
    assert help_proc.returncode == 0 and "compose" in help_proc.stdout


def test_cli_in_strict_mode_refuses_a_broken_plugin_with_a_message(fake_distribution):
    site = fake_distribution("climb-explodes", "climb_explodes_mod3", "raise ImportError('no such thing')")
    env = {"PYTHONPATH": os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")]), "CLIMB_STRICT_PLUGINS": "1"}
    proc = _cli("plugins", "list", env=env)
    assert proc.returncode == 2
    assert "climb-explodes" in proc.stderr and "Traceback" not in proc.stderr


def test_register_commands_hook_adds_a_subcommand(fake_distribution):
    site = fake_distribution("climb-hello", "climb_hello_mod", """
        import click, climb_core

        @climb_core.hookimpl
        def register_commands(cli):
            @cli.command()
            def hello():
                "Say hello."
                click.echo("hello from a plugin")
    """)
    env = {"PYTHONPATH": os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")])}
    proc = _cli("hello", env=env)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "hello from a plugin"


def test_importing_the_cli_and_plugins_does_not_import_heavy_libraries():
    code = (
        "import sys; from climb_core.plugins import get_host; h = get_host(); "
        "import climb_core.cli.main; "
        "heavy = [m for m in ('unified_planning', 'litellm', 'pybullet', 'mujoco', 'cv2') if m in sys.modules]; "
        "print(','.join(heavy))"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == ""


def test_trace_env_var_prints_hook_calls():
    code = "from climb_core.plugins import PluginHost; PluginHost.load().hook.run_finished(run=None, results=[])"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                          env={**os.environ, "CLIMB_TRACE_PLUGINS": "1"})
    assert "run_finished" in proc.stderr


def test_trace_env_var_prints_each_plugins_registration_calls():
    # Registration hooks go through pluggy, one call per plugin, so the trace shows them
    # and says whose each call was.
    code = "from climb_core.plugins import PluginHost; PluginHost.load()"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                          env={**os.environ, "CLIMB_TRACE_PLUGINS": "1"})
    assert proc.returncode == 0, proc.stderr
    assert "register_planners [hook]" in proc.stderr
    assert "register: <register planners of plugin 'fast-downward' (climb-fast-downward" in proc.stderr
    assert "register: <register methods of plugin 'climb-core' (climb-core" in proc.stderr
    assert "register: <register skill libraries of plugin 'logical' (climb-logical" in proc.stderr


class WrapsRegistration:
    """A wrapper hookimpl around every plugin's planner registration: it records whose
    call it wrapped (the ``register`` callback names its plugin)."""

    def __init__(self):
        self.seen = []

    @climb_core.hookimpl(wrapper=True)
    def register_planners(self, register):
        result = yield
        self.seen.append(register.plugin)
        return result


def test_a_wrapper_hookimpl_runs_around_each_plugins_registration():
    wrapper = WrapsRegistration()
    host = PluginHost.load(extra=[("tiny", TinyPlugin()), ("wrapper", wrapper)])
    wrapped = wrapper.seen
    # Once per plugin that registers planners (the wrapper itself registers none), and
    # each component still attributed to the plugin that registered it.
    assert "fast-downward" in wrapped and "tiny" in wrapped and "wrapper" not in wrapped
    assert len(wrapped) == len(set(wrapped))
    assert host.get("planner", "tiny").plugin == "tiny"
    assert host.get("planner", "fast-downward").plugin == "fast-downward"
    assert "register_planners" in {h for i in host.plugins() if i.name == "wrapper" for h in i.hooks}
