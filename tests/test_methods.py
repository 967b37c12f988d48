"""Methods are plugins: the core's own register through ``register_methods``; spec
validation, compose and evaluation take them (and their evaluation variants) from the
registry; a third party's method, installed as a distribution, runs under
``climb-cli compose`` and ``climb-cli eval``."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import climb_core
from climb_core.errors import PluginError, SpecError
from climb_core.loop.methods import get_method, method_variants
from climb_core.system.spec import load_spec
from climb_core.types import MethodVariant, TaskResult

CLI = [str(Path(sys.executable).with_name("climb-cli"))]

#: A third party's method: plan with the suite's ground-truth domain, whatever the
#: spec says, and act the plan out. An oracle baseline; it needs no language model.
ORACLE = '''
import climb_core
from climb_core.types import MethodVariant, TaskResult


class Oracle:
    """Plan with the suite's ground-truth domain and act the plan out."""

    needs_llm = False
    needs_domain = False
    variants = (MethodVariant("oracle", "oracle", description="the ground-truth domain, planned once"),)

    def run_task(self, system, run, task):
        system.environment.reset(task)
        result = system.planner.solve(system.suite.ground_truth_domain, task.problem_pddl)
        if not result.solved:
            return TaskResult(task.id, False, run.method, rollouts=1, reason="oracle: no plan")
        for action in result.plan.actions:
            outcome = system.environment.execute(action)
            if not outcome.ok:
                return TaskResult(task.id, False, run.method, rollouts=1, reason="oracle: " + outcome.message)
        solved = system.environment.goal_reached()
        return TaskResult(task.id, solved, run.method, rollouts=1, plan=result.plan,
                          reason="oracle: goal reached" if solved else "oracle: goal not reached")


@climb_core.hookimpl
def register_methods(register):
    register(Oracle, name="oracle")
'''

SPEC = "name: oracle-bw\nsuite: blocksworld\nenvironment: logical\nmethod: oracle\ntasks: [p01, p02]\n"


def _env(site: Path) -> dict:
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")])}


def test_the_core_methods_register_through_the_hook():
    host = climb_core.plugins.get_host()
    for name in ("known-domain", "climb", "llm-plan"):
        reg = host.get("method", name)
        assert reg.plugin == "climb-core" and reg.distribution == "climb-core"
    assert get_method("known-domain").needs_domain and not get_method("known-domain").needs_llm
    assert get_method("climb").needs_llm and get_method("llm-plan").needs_llm


def test_plugins_list_shows_each_method_with_its_eval_variants():
    from click.testing import CliRunner

    from climb_core.cli.main import cli

    out = CliRunner().invoke(cli, ["plugins", "list"]).output
    assert "method         climb  (eval: climb-zero-shot, climb-few-shot, climb-continual)" in out
    assert "method         known-domain\n" in out and "method         llm-plan  (eval: llm-plan)" in out


def test_eval_variants_come_from_the_methods_own_settings():
    variants = method_variants()
    assert list(variants)[:4] == ["llm-plan", "climb-zero-shot", "climb-few-shot", "climb-continual"]
    assert [(v.method, v.max_rollouts, v.continual) for v in list(variants.values())[:4]] == [
        ("llm-plan", 1, False), ("climb", 1, False), ("climb", 5, False), ("climb", 5, True)]


class Wanders:
    """A test method that needs a language model and declares one variant."""

    needs_llm = True
    needs_domain = False
    variants = (MethodVariant("wander-3", "wander", max_rollouts=3),)

    def run_task(self, system, run, task):
        return TaskResult(task.id, False, run.method, reason="wandered")


class RegistersWander:
    @climb_core.hookimpl
    def register_methods(self, register):
        register(Wanders, name="wander")


def test_a_plugin_method_is_validated_like_the_core_ones(fresh_host):
    fresh_host(RegistersWander())
    with pytest.raises(SpecError, match="method wander needs a language model"):
        load_spec({"suite": "blocksworld", "environment": "logical", "method": "wander"})
    with pytest.raises(SpecError, match=r'unknown method .wandr. \(did you mean "wander"\?\); methods are .*wander') as err:
        load_spec({"suite": "blocksworld", "environment": "logical", "method": "wandr"})
    assert err.value.path == "method"
    assert "wander-3" in method_variants()


def test_a_variant_of_another_method_is_refused(fresh_host):
    class Borrows(Wanders):
        variants = (MethodVariant("climb-again", "climb"),)

    class RegistersBorrows:
        @climb_core.hookimpl
        def register_methods(self, register):
            register(Borrows, name="borrows")

    fresh_host(RegistersBorrows())
    with pytest.raises(PluginError, match="declares the variant 'climb-again' of another method, 'climb'"):
        method_variants()


def test_a_method_class_without_run_task_is_refused_at_registration(fresh_host):
    class NoRun:
        needs_llm = needs_domain = False
        variants = ()

    class RegistersNoRun:
        @climb_core.hookimpl
        def register_methods(self, register):
            register(NoRun, name="no-run")

    with pytest.warns(UserWarning, match=r"method 'no-run' .* does not satisfy the contract: missing run_task\(\)"):
        host = fresh_host(RegistersNoRun())
    assert "no-run" not in host.names("method")


@pytest.fixture
def oracle_site(fake_distribution):
    return fake_distribution("climb-oracle", "climb_oracle_method", ORACLE, entry_name="oracle")


def test_a_third_party_method_runs_under_compose(oracle_site, tmp_path):
    spec = tmp_path / "oracle.yaml"
    spec.write_text(SPEC)
    listed = subprocess.run([*CLI, "plugins", "list", "--json"], capture_output=True, text=True, timeout=120,
                            env=_env(oracle_site))
    oracle = next(i for i in json.loads(listed.stdout) if i["distribution"] == "climb-oracle")
    assert oracle["components"] == [{"kind": "method", "name": "oracle"}] and oracle["errors"] == []
    proc = subprocess.run([*CLI, "compose", str(spec), "--run-dir", str(tmp_path / "run")], capture_output=True, text=True,
                          timeout=300, env=_env(oracle_site))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "run oracle-bw (oracle, 2 tasks)" in proc.stdout and "2/2 tasks solved" in proc.stdout
    results = [json.loads(line) for line in (tmp_path / "run" / "results.jsonl").read_text().splitlines()]
    assert [(r["task_id"], r["success"], r["method"], r["reason"]) for r in results] == [
        ("p01", True, "oracle", "oracle: goal reached"), ("p02", True, "oracle", "oracle: goal reached")]


def test_a_third_party_method_runs_under_eval(oracle_site, tmp_path):
    spec = tmp_path / "oracle.yaml"
    spec.write_text(SPEC)
    out = tmp_path / "eval"
    proc = subprocess.run([*CLI, "eval", str(spec), "--methods", "oracle", "--out", str(out)], capture_output=True,
                          text=True, timeout=300, env=_env(oracle_site))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    rows = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    assert sorted((r["method"], r["task"], r["success"]) for r in rows) == [("oracle", "p01", True), ("oracle", "p02", True)]
    # Without the plugin the variant is unknown, and the message lists what is installed.
    bare = subprocess.run([*CLI, "eval", str(spec), "--methods", "oracle", "--out", str(tmp_path / "eval2")],
                          capture_output=True, text=True, timeout=300)
    assert bare.returncode == 2 and "unknown method" in bare.stderr
