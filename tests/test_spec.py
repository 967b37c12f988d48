"""Specs: every error names the file, the line and the YAML path, and says what to do."""

from __future__ import annotations

import textwrap

import pytest

from climb_core.errors import SpecError
from climb_core.system.spec import load_spec
from climb_core.system.compose import compose

GOOD = """\
name: bw
suite: {backend: blocksworld, count: 3}
environment: logical
planner:
  backend: fast-downward
  timeout_s: 30
domain: ground-truth
tasks: [p01, p02]
"""


def write(tmp_path, text, name="spec.yaml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def error_of(tmp_path, text, build=False) -> SpecError:
    path = write(tmp_path, text)
    with pytest.raises(SpecError) as err:
        compose(path) if build else load_spec(path)
    return err.value


def test_good_spec_reads_roles_settings_and_tasks(tmp_path):
    spec = load_spec(write(tmp_path, GOOD))
    assert spec.method == "known-domain" and spec.domain == "ground-truth"
    assert spec.component("planner").backend == "fast-downward"
    assert spec.component("planner").settings == {"timeout_s": 30}
    assert spec.component("validator").backend == "up"  # default
    assert spec.tasks == ("p01", "p02")


def test_wrong_type_names_path_and_line(tmp_path):
    err = error_of(tmp_path, GOOD.replace("timeout_s: 30", "timeout_s: soon"), build=True)
    assert "planner.timeout_s" in err.message and "expected a number" in err.message
    assert err.line == 6 and err.message.startswith(f"{tmp_path / 'spec.yaml'}:6:")


def test_misspelled_component_gets_did_you_mean_and_choices(tmp_path):
    err = error_of(tmp_path, GOOD.replace("backend: fast-downward", "backend: fast-downwerd"), build=True)
    assert 'did you mean "fast-downward"' in err.message
    assert "pyperplan" in err.message and err.line == 5
    assert "planner.backend" in err.message


def test_misspelled_setting_gets_did_you_mean(tmp_path):
    err = error_of(tmp_path, GOOD.replace("timeout_s: 30", "timout_s: 30"), build=True)
    assert "planner.timout_s" in err.message and 'did you mean "timeout_s"' in err.message
    assert err.line == 6


def test_unknown_top_level_key(tmp_path):
    err = error_of(tmp_path, GOOD + "planer: pyperplan\n")
    assert err.path == "planer" and 'did you mean "planner"' in err.message and err.line == 9


def test_yaml_syntax_error_has_a_line(tmp_path):
    err = error_of(tmp_path, "name: x\nsuite: [blocksworld\nenvironment: logical\n")
    assert "not valid YAML" in err.message and err.line is not None


def test_missing_roles_and_bad_method(tmp_path):
    assert "names no environment" in error_of(tmp_path, "suite: blocksworld\ndomain: ground-truth\n").message
    err = error_of(tmp_path, GOOD + "method: clim\n")
    assert 'did you mean "climb"' in err.message and err.line == 9
    err = error_of(tmp_path, "suite: blocksworld\nenvironment: logical\n")
    assert "needs a language model" in err.message


def test_unknown_task_id(tmp_path):
    system = compose(write(tmp_path, GOOD.replace("[p01, p02]", "[p01, p4]")))
    with pytest.raises(SpecError, match=r"no task 'p4'"):
        system.tasks()


def test_module_class_backend(tmp_path):
    spec = GOOD.replace("backend: fast-downward", "backend: climb_pyperplan.plugin:PyperplanPlanner")
    system = compose(write(tmp_path, spec))
    assert type(system.planner).__name__ == "PyperplanPlanner" and system.planner.timeout_s == 30
    err = error_of(tmp_path, GOOD.replace("backend: fast-downward", "backend: climb_pyperplan.plugin:Nope"), build=True)
    assert "has no 'Nope'" in err.message and err.line == 5
    err = error_of(tmp_path, GOOD.replace("backend: fast-downward", "backend: no_such_module_x:Planner"), build=True)
    assert "cannot import module 'no_such_module_x'" in err.message


def test_module_class_that_breaks_the_contract(tmp_path):
    err = error_of(tmp_path, GOOD.replace("backend: fast-downward", "backend: collections:OrderedDict"), build=True)
    assert "does not satisfy the contract" in err.message and "solve()" in err.message


def test_overrides_like_the_cli_set_option(tmp_path):
    spec = load_spec(write(tmp_path, GOOD), {"planner.backend": "pyperplan", "suite.count": "5"})
    assert spec.component("planner").backend == "pyperplan"
    assert spec.component("suite").settings["count"] == 5
    spec = load_spec(write(tmp_path, GOOD), {"validator.backend": "up"})  # `validator` absent in the file
    assert spec.component("validator").backend == "up"


def test_planner_lacking_a_domain_requirement_is_refused_at_compose(tmp_path):
    domain = tmp_path / "domain.pddl"
    domain.write_text("(define (domain bw) (:requirements :strips :negative-preconditions) (:predicates (p)))")
    err = error_of(tmp_path, GOOD.replace("fast-downward", "pyperplan").replace("domain: ground-truth", "domain: domain.pddl"), build=True)
    assert ":negative-preconditions" in err.message and "pyperplan" in err.message


def test_spec_from_a_mapping():
    spec = load_spec({"suite": "blocksworld", "environment": "logical", "domain": "ground-truth"})
    assert spec.method == "known-domain" and spec.file == ""


def test_non_mapping_spec_and_empty_spec(tmp_path):
    assert "is a mapping" in error_of(tmp_path, "- a\n- b\n").message
    assert "empty" in error_of(tmp_path, "").message
