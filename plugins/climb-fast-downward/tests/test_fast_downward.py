"""The fast-downward planner, run for real through unified-planning."""

from __future__ import annotations

from pathlib import Path

import pytest

from climb_core.contracts import check_contract
from climb_core.errors import UnsupportedRequirementError
from climb_core.pddl.planning import check_requirements
from climb_core.types import PlanStatus
from climb_core.pddl.plan_validator import UPValidator
from climb_fast_downward.plugin import FastDownwardPlanner

DOMAIN = (Path(__file__).resolve().parents[3] / "tests" / "data" / "blocks-domain.pddl").read_text()


def problem(n: int, goal: str) -> str:
    objs = " ".join(f"b{i}" for i in range(n))
    init = " ".join(f"(ontable b{i}) (clear b{i})" for i in range(n))
    return f"(define (problem p) (:domain bw) (:objects {objs}) (:init (handempty) {init}) (:goal (and {goal})))"


def tower(n: int) -> str:
    return problem(n, " ".join(f"(on b{i} b{i + 1})" for i in range(n - 1)))


def test_satisfies_the_planner_contract():
    check_contract("planner", FastDownwardPlanner())


def test_solves_a_tower_and_the_plan_validates():
    result = FastDownwardPlanner().solve(DOMAIN, tower(5))
    assert result.status is PlanStatus.SOLVED and result.planner == "fast-downward"
    assert len(result.plan) >= 8  # at least four pickups and four stacks (lama is satisficing)
    assert UPValidator().validate(DOMAIN, tower(5), result.plan).valid


def test_proves_a_small_problem_unsolvable():
    result = FastDownwardPlanner().solve(DOMAIN, problem(2, "(on b0 b1) (on b1 b0)"))
    assert result.status is PlanStatus.UNSOLVABLE
    assert result.plan is None and "no plan" in result.message


def test_honours_the_timeout():
    result = FastDownwardPlanner(timeout_s=0.05).solve(DOMAIN, tower(12))
    assert result.status is PlanStatus.TIMEOUT
    assert "0.05 s" in result.message


def test_broken_pddl_is_an_error_result_naming_the_line():
    result = FastDownwardPlanner().solve(DOMAIN, tower(3).replace("(:init", "(:init (ontable", 1))
    assert result.status is PlanStatus.ERROR
    assert "problem PDDL does not parse" in result.message


def test_requirements_outside_its_support_are_refused_by_name():
    numeric = DOMAIN.replace("(:requirements :strips)", "(:requirements :strips :numeric-fluents :durative-actions)")
    with pytest.raises(UnsupportedRequirementError) as err:
        check_requirements("fast-downward", FastDownwardPlanner.supported_requirements, numeric)
    assert ":durative-actions" in err.value.message and ":numeric-fluents" in err.value.message
    check_requirements("fast-downward", FastDownwardPlanner.supported_requirements,
                       DOMAIN.replace(":strips)", ":adl)"))  # ADL is fine for Fast Downward


def test_parallel_solves_in_one_directory_do_not_clobber_each_other(tmp_path, monkeypatch):
    # Fast Downward writes output.sas into the working directory; every solve must get
    # its own, or concurrent solves report solvable tasks as unsolvable.
    import multiprocessing

    monkeypatch.chdir(tmp_path)
    ctx = multiprocessing.get_context("fork")
    with ctx.Pool(2) as pool:
        statuses = pool.map(_solve_tower, [6] * 12)
    assert statuses == ["solved"] * 12
    assert list(tmp_path.iterdir()) == []  # nothing left in the shared directory


def _solve_tower(n):
    return FastDownwardPlanner().solve(DOMAIN, tower(n)).status.value
