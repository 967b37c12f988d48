"""The conformance kit across components: a skill library against the ground-truth
domain's actions, a ground-truth plan stepped in a world against a PDDL simulation of
it, and ``climb-cli plugins check NAME`` running the whole kit on a plugin."""

from __future__ import annotations

import attrs
import pytest
from click.testing import CliRunner

import climb_core
from climb_core.cli.main import cli
from climb_core.plugins import PluginHost
from climb_core.system.spec import ComponentSpec
from climb_core.system.compose import build_component
from climb_core.testing import (
    ConformanceError,
    check_method,
    check_plugin,
    check_skills_match_domain,
    check_world_follows_domain,
    corpus,
)
from climb_core.types import ExecutionOutcome, GroundAction, MethodVariant, Observation, Plan, Skill, SkillParameter, Task

DOMAIN = corpus("blocks-domain.pddl")
PLAN = Plan(tuple(GroundAction.parse(line) for line in corpus("blocks-plan.txt").splitlines() if line.strip()))
TASK = Task("c01", "Put b on a.", suite="corpus", problem_pddl=corpus("blocks-solvable.pddl"))


@pytest.fixture(scope="module")
def host():
    return PluginHost.load()


def build(host, kind, name, settings=None, **context):
    return build_component(host, ComponentSpec(kind, kind, name, settings or {}), **context)


@attrs.define
class Library:
    listed: tuple

    def skills(self):
        return self.listed

    def implementation(self, name):
        return None


def skill(name, *params):
    return Skill(name, tuple(SkillParameter(p, "block") for p in params), f"{name}, a test skill.")


CORPUS_SKILLS = (skill("pickup", "x"), skill("putdown", "x"), skill("stack", "x", "y"), skill("unstack", "x", "y"))


# --------------------------------------------------------------------------- skills against the domain


def test_the_bundled_logical_skills_match_their_domains(host):
    for name in ("blocksworld", "grippers", "heavy"):
        suite = build(host, "task_suite", name)
        check_skills_match_domain(build(host, "skill_library", suite.skill_library, suite=suite), suite.ground_truth_domain)


def test_skills_matching_the_corpus_domain_pass():
    check_skills_match_domain(Library(CORPUS_SKILLS), DOMAIN)


def test_a_missing_skill_a_wrong_arity_and_an_extra_skill_each_fail():
    with pytest.raises(ConformanceError, match="the domain's action stack \\(2 parameters\\) has no skill"):
        check_skills_match_domain(Library(CORPUS_SKILLS[:2] + CORPUS_SKILLS[3:]), DOMAIN)
    with pytest.raises(ConformanceError, match=r"skill unstack\(x\) takes 1 parameter; the domain's unstack takes 2"):
        check_skills_match_domain(Library(CORPUS_SKILLS[:3] + (skill("unstack", "x"),)), DOMAIN)
    extra = Library(CORPUS_SKILLS + (skill("wave"),))
    with pytest.raises(ConformanceError, match="skill wave is no action of the domain") as err:
        check_skills_match_domain(extra, DOMAIN)
    assert "\n  fix: " in str(err.value)
    check_skills_match_domain(extra, DOMAIN, extra_skills=True)


def test_hyphenated_action_names_match_underscored_skills():
    domain = DOMAIN.replace("pickup", "pick-up")
    check_skills_match_domain(Library((skill("pick_up", "x"),) + CORPUS_SKILLS[1:]), domain)


# --------------------------------------------------------------------------- a ground-truth plan stepped in the world


def logical(host):
    return build(host, "environment", "logical", {"domain": DOMAIN})


def test_the_logical_world_follows_its_domain_with_a_plan_found_by_a_planner(host):
    check_world_follows_domain(logical(host), TASK, DOMAIN)
    suite = build(host, "task_suite", "blocksworld")
    env = build(host, "environment", "logical", suite=suite)
    for task in suite.tasks()[:2]:
        check_world_follows_domain(env, task, suite.ground_truth_domain, planner=build(host, "planner", "pyperplan"))


@attrs.define
class Drifts:
    """The logical world, but after stacking it forgets that the stacked block is clear."""

    inner: object
    last: GroundAction | None = None

    def reset(self, task):
        self.last = None
        return self.inner.reset(task)

    def objects(self):
        return self.inner.objects()

    def execute(self, action):
        self.last = action
        return self.inner.execute(action)

    def observe(self):
        obs = self.inner.observe()
        if self.last is not None and self.last.name == "stack":
            return Observation(atoms=obs.atoms - {f"(clear {self.last.args[0]})"})
        return obs

    def goal_reached(self):
        return self.inner.goal_reached()


def test_a_world_whose_atoms_drift_from_the_domain_fails_naming_the_step_and_atom(host):
    with pytest.raises(ConformanceError, match=r"observe\(\).atoms after step 4 \(stack b a\) lacks \(clear b\), "
                                               "which hold in the domain's simulation"):
        check_world_follows_domain(Drifts(logical(host)), TASK, DOMAIN, plan=PLAN)


@attrs.define
class Continuous:
    """A continuous world (state, no atoms) that carries out ``refuse`` only as a failure,
    and whose goal check says ``goal``."""

    refuse: str = ""
    goal: bool = True
    empty: bool = False

    def reset(self, task):
        return self.observe()

    def objects(self):
        return []

    def execute(self, action):
        if action.name == self.refuse:
            return ExecutionOutcome(False, f"{action}: the gripper slipped")
        return ExecutionOutcome(True)

    def observe(self):
        return Observation() if self.empty else Observation(state={"blocks": {"a": [0, 0, 0]}})

    def goal_reached(self):
        return self.goal


def test_a_continuous_world_must_run_the_plan_and_reach_the_goal():
    check_world_follows_domain(Continuous(), TASK, DOMAIN, plan=PLAN)
    with pytest.raises(ConformanceError, match=r"refused step 1 of the ground-truth plan, \(unstack a b\): "
                                               r"\(unstack a b\): the gripper slipped"):
        check_world_follows_domain(Continuous(refuse="unstack"), TASK, DOMAIN, plan=PLAN)
    with pytest.raises(ConformanceError, match=r"goal_reached\(\) is False after the whole ground-truth plan"):
        check_world_follows_domain(Continuous(goal=False), TASK, DOMAIN, plan=PLAN)
    with pytest.raises(ConformanceError, match=r"observe\(\) after reset shows no state, no atoms and no images"):
        check_world_follows_domain(Continuous(empty=True), TASK, DOMAIN, plan=PLAN)


# --------------------------------------------------------------------------- methods, and a whole plugin


def test_the_core_methods_conform(host):
    for name in ("known-domain", "climb", "llm-plan"):
        check_method(host.get("method", name).factory(), name)


def test_a_method_whose_variant_is_not_a_method_variant_fails():
    class Odd:
        needs_llm = needs_domain = False
        variants = ("fast",)

        def run_task(self, system, run, task):
            return None

    with pytest.raises(ConformanceError, match="variants holds 'fast', not a MethodVariant"):
        check_method(Odd(), "odd")
    Odd.variants = (MethodVariant("fast", "other"),)
    with pytest.raises(ConformanceError, match="variant 'fast' names the method 'other', not 'odd'"):
        check_method(Odd(), "odd")


@attrs.define
class CorpusSuite:
    """The conformance corpus as a suite, acted out with ``corpus-skills``."""

    name = "corpus"
    domain_description = "Blocks on a table."
    ground_truth_domain = DOMAIN
    skill_library = "corpus-skills"

    def tasks(self):
        return [TASK]


@attrs.define
class CorpusSkills:
    """Skills of the corpus domain; ``wrong`` gives stack one parameter too few."""

    suite: object = None
    wrong: bool = False

    def skills(self):
        return CORPUS_SKILLS[:2] + (skill("stack", "x"),) + CORPUS_SKILLS[3:] if self.wrong else CORPUS_SKILLS

    def implementation(self, name):
        return None


class CorpusPlugin:
    def __init__(self, skills=CorpusSkills):
        self.skills = skills

    @climb_core.hookimpl
    def register_task_suites(self, register):
        register(CorpusSuite, name="corpus")

    @climb_core.hookimpl
    def register_skill_libraries(self, register):
        register(self.skills, name="corpus-skills")

    @climb_core.hookimpl
    def register_environments(self, register):
        from climb_logical.environment import LogicalEnvironment

        register(LogicalEnvironment, name="corpus-world")


def test_check_plugin_runs_every_check_that_applies(fresh_host):
    host = fresh_host(CorpusPlugin())
    results = {(r.kind, r.name, r.check): r.status for r in check_plugin("test-plugin-0", host)}
    assert results == {
        ("task_suite", "corpus", "check_task_suite"): "ok",
        ("skill_library", "corpus-skills", "check_skill_library"): "ok",
        ("skill_library", "corpus-skills", "check_skills_match_domain (suite corpus)"): "ok",
        ("environment", "corpus-world", "check_environment (suite corpus, task c01)"): "ok",
        ("environment", "corpus-world", "check_world_follows_domain (suite corpus, task c01)"): "ok",
    }


def test_plugins_check_on_the_command_line_passes_fails_and_refuses_an_unknown_name(fresh_host):
    fresh_host(CorpusPlugin())
    ok = CliRunner().invoke(cli, ["plugins", "check", "test-plugin-0"])
    assert ok.exit_code == 0, ok.output
    assert "ok    environment corpus-world: check_world_follows_domain (suite corpus, task c01)" in ok.output
    assert "5 passed, 0 failed, 0 skipped" in ok.output

    wrong_skills = type("WrongSkills", (CorpusSkills,), {"skills": lambda self: CorpusSkills(wrong=True).skills()})
    fresh_host(CorpusPlugin(wrong_skills))
    bad = CliRunner().invoke(cli, ["plugins", "check", "test-plugin-0"])
    assert bad.exit_code == 1, bad.output
    assert "fail  skill library corpus-skills: check_skills_match_domain (suite corpus)" in bad.output
    assert "skill stack(x) takes 1 parameter; the domain's stack takes 2" in bad.output

    unknown = CliRunner().invoke(cli, ["plugins", "check", "logicl"])
    assert unknown.exit_code == 2 and 'no plugin named \'logicl\' (did you mean "logical"?)' in unknown.output


def test_check_plugin_says_why_it_skips(host):
    results = check_plugin("logical", host)
    skipped = {r.name: r.message for r in results if r.status == "skip"}
    assert "needs the setting path" in skipped["pddl-folder"]
    assert all(r.status == "ok" for r in results if r.status != "skip"), [r.line() for r in results if r.status == "fail"]
    assert {r.check for r in results if r.kind == "environment"} >= {
        "check_world_follows_domain (suite blocksworld, task p01)", "check_world_follows_domain (suite heavy, task p01)"}
