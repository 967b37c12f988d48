"""The pyperplan planner, run for real through unified-planning, with our timeout."""

from __future__ import annotations

from pathlib import Path

import pytest

from climb_core.contracts import check_contract
from climb_core.errors import UnsupportedRequirementError
from climb_core.pddl.planning import check_requirements
from climb_core.types import PlanStatus
from climb_core.pddl.plan_validator import UPValidator
from climb_pyperplan.plugin import PyperplanPlanner

DOMAIN = (Path(__file__).resolve().parents[3] / "tests" / "data" / "blocks-domain.pddl").read_text()


def problem(n: int, goal: str) -> str:
    objs = " ".join(f"b{i}" for i in range(n))
    init = " ".join(f"(ontable b{i}) (clear b{i})" for i in range(n))
    return f"(define (problem p) (:domain bw) (:objects {objs}) (:init (handempty) {init}) (:goal (and {goal})))"


def test_satisfies_the_planner_contract():
    check_contract("planner", PyperplanPlanner())


def test_solves_and_the_plan_validates():
    prob = problem(4, "(on b0 b1) (on b1 b2) (on b2 b3)")
    result = PyperplanPlanner().solve(DOMAIN, prob)
    assert result.status is PlanStatus.SOLVED and result.planner == "pyperplan"
    assert UPValidator().validate(DOMAIN, prob, result.plan).valid


def test_timeout_is_enforced_by_killing_the_search():
    # An unsolvable goal over 9 blocks makes pyperplan search the whole state space.
    result = PyperplanPlanner().solve(DOMAIN, problem(9, "(on b0 b1) (on b1 b0)"), timeout_s=0.5)
    assert result.status is PlanStatus.TIMEOUT
    assert "0.5 s" in result.message


def test_small_unsolvable_problem_is_reported_as_such():
    result = PyperplanPlanner().solve(DOMAIN, problem(2, "(on b0 b1) (on b1 b0)"), timeout_s=30)
    assert result.status is PlanStatus.UNSOLVABLE


def test_only_strips_and_typing_are_accepted():
    neg = DOMAIN.replace("(:requirements :strips)", "(:requirements :strips :negative-preconditions)")
    with pytest.raises(UnsupportedRequirementError, match=":negative-preconditions"):
        check_requirements("pyperplan", PyperplanPlanner.supported_requirements, neg)
