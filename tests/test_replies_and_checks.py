"""Reading model replies, and the checks on model-written PDDL."""

from __future__ import annotations

from pathlib import Path

import pytest

from climb_core.pddl.checks import check_pddl, read_sexpr
from climb_core.errors import PDDLError
from climb_core.llm.replies import ReplyError, find_json, find_pddl, find_plan, python_functions, require_pddl
from climb_core.types import GroundAction, Skill, SkillParameter

DOMAIN = (Path(__file__).parent / "data" / "blocks-domain.pddl").read_text()
PROBLEM = """(define (problem p1) (:domain bw) (:objects a b c)
 (:init (ontable a) (ontable b) (on c a) (clear c) (clear b) (handempty))
 (:goal (and (on a b) (on b c))))"""
SKILLS = [Skill("pickup", [SkillParameter("x")]), Skill("putdown", [SkillParameter("x")]),
          Skill("stack", [SkillParameter("x"), SkillParameter("y")]), Skill("unstack", [SkillParameter("x"), SkillParameter("y")])]


def test_pddl_found_in_fences_or_prose():
    fenced = f"Sure!\n```pddl\n{DOMAIN}\n```\nand\n```lisp\n{PROBLEM}\n```\nHope it helps."
    assert find_pddl(fenced, "domain").startswith("(define (domain bw)")
    assert find_pddl(fenced, "problem").startswith("(define (problem p1)")
    prose = f"The domain is {DOMAIN} and that is all; the problem: {PROBLEM}. Done."
    assert find_pddl(prose, "domain").rstrip().endswith(")))))")
    assert find_pddl(prose, "problem").rstrip().endswith("(on b c))))")
    with pytest.raises(ReplyError, match="no PDDL problem"):
        require_pddl("no pddl here", "problem")


def test_comments_with_parentheses_do_not_cut_pddl_short():
    text = "(define (domain d) ; a comment with a ) in it\n (:predicates (p)))"
    assert find_pddl(text, "domain").strip() == text


def test_json_found_in_a_fence_or_inline():
    assert find_json('```json\n[{"name": "on"}]\n```') == [{"name": "on"}]
    assert find_json('They are [{"name": "on"}] as said.') == [{"name": "on"}]
    assert find_json("none") is None


def test_python_functions_are_read_without_running_them():
    reply = "```python\nimport math\n\ndef on(state, a, b):\n    return True\n\ndef clear(state, a):\n    raise SystemExit\n```"
    funcs = python_functions(reply)
    assert set(funcs) == {"on", "clear"} and funcs["on"].startswith("import math\n")
    broken = python_functions("def on(state, a, b)\n    return True\n")
    assert "on" in broken  # kept as text, so the sandbox's check can name the line


def test_plans_in_several_spellings():
    expected = (GroundAction("pickup", ("a",)), GroundAction("stack", ("a", "b")))
    assert find_plan("```plan\n(pickup a)\n(stack a b)\n```").actions == expected
    assert find_plan("1. pickup(a)\n2. stack(a, b)").actions == expected
    assert find_plan("- PICKUP A\n- stack a b").actions == expected
    with pytest.raises(ReplyError):
        find_plan("")


def test_good_pddl_has_no_findings():
    assert check_pddl(DOMAIN, PROBLEM, SKILLS, ["a", "b", "c"]) == []


@pytest.mark.parametrize("domain,problem,objects,expected", [
    (DOMAIN.replace("(clear ?y))", "(clr ?y))"), PROBLEM, None, "'clr', which :predicates does not declare"),
    (DOMAIN.replace("(holding ?x) (clear ?y)", "(holding ?x ?y) (clear ?y)"), PROBLEM, None, "gives holding 2 arguments; it takes 1"),
    (DOMAIN.replace("(holding ?x) (clear ?y)", "(holding ?z) (clear ?y)"), PROBLEM, None, "?z in (holding ?z) is not one of its :parameters"),
    (DOMAIN.replace(":action putdown", ":action drop"), PROBLEM, None, "'drop' is not a skill of the robot"),
    (DOMAIN, PROBLEM.replace("(ontable a)", "(ontable z)"), None, "names object 'z', which :objects does not declare"),
    (DOMAIN, PROBLEM.replace("(on b c)", "(above b c)"), None, "uses predicate 'above', which the domain does not declare"),
    (DOMAIN, PROBLEM, ["a", "b"], "object 'c' does not exist in the world"),
    (DOMAIN, PROBLEM.replace("(:domain bw)", "(:domain other)"), None, "does not name the domain"),
    (DOMAIN.replace("(:requirements :strips)", "(:requirements :strips) (:types block)").replace("(on ?x ?y)", "(on ?x - blok ?y)"),
     PROBLEM, None, "uses type 'blok', which :types does not declare"),
])
def test_findings_name_the_file_the_line_and_the_problem(domain, problem, objects, expected):
    findings = check_pddl(domain, problem, SKILLS, objects)
    assert any(expected in f.message for f in findings), [str(f) for f in findings]
    assert all(f.file in ("domain", "problem") for f in findings)
    assert any(f.line for f in findings)


def test_unbalanced_parentheses_give_the_opening_line():
    with pytest.raises(PDDLError) as err:
        read_sexpr("(define (domain d)\n  (:predicates (p)\n", "domain")
    assert err.value.line == 2 and "never closed" in err.value.message  # the innermost open one
    findings = check_pddl("(define (domain d)\n (:predicates (p))))", None)
    assert "closing parenthesis with no opening one" in findings[0].message and findings[0].line == 2


def test_unified_planning_is_the_final_judge():
    # Structurally fine for our reading, but unified-planning refuses it: the finding
    # carries its message and file.
    bad = DOMAIN.replace(":parameters (?x ?y)", ":parameters (?x ?x)", 1)
    findings = check_pddl(bad, PROBLEM)
    assert findings and findings[0].file in ("domain", "problem")
