"""The grounding experiment's scoring: a known-wrong function scores what it should.

The states here are written by hand; the functions run in the real sandbox.
"""

from __future__ import annotations

import pytest

from climb_core.loop.grounding_experiment import score_function, tuples_for
from climb_core.sandbox import GroundingSandbox
from climb_core.types import GroundingExample, Observation, Predicate, SkillParameter

BEHIND = Predicate("behind", (SkillParameter("x", "block"), SkillParameter("r", "block")), "x stands 7 cm behind r")


def scene(*positions):
    """A state with blocks b1, b2, ... at ``positions`` and an empty hand."""
    state = {f"b{i + 1}": {"position": list(p)} for i, p in enumerate(positions)}
    state["gripper"] = {"holding": None, "open": True}
    return state


def example(state, truth):
    blocks = [k for k in state if k != "gripper"]
    return GroundingExample("hand-made", Observation(state=state), frozenset(truth), tuple(blocks))


#: b2 behind b1 in the first scene, b3 behind b2 in the second, nothing in the third.
EXAMPLES = [
    example(scene((0.5, 0, 0.025), (0.57, 0, 0.025), (0.3, 0.2, 0.025)), {"(behind b2 b1)"}),
    example(scene((0.3, 0.2, 0.025), (0.5, 0, 0.025), (0.57, 0, 0.025)), {"(behind b3 b2)"}),
    example(scene((0.3, 0.2, 0.025), (0.5, 0, 0.025), (0.5, -0.2, 0.025)), set()),
]
STATES = [dict(e.observation.state) for e in EXAMPLES]

RIGHT = '''def behind(state, x, r):
    px, pr = state[x]["position"], state[r]["position"]
    return abs(px[0] - pr[0] - 0.07) <= 0.015 and abs(px[1] - pr[1]) <= 0.015
'''
#: The sign the wrong way round: this is "in front of".
SWAPPED = RIGHT.replace("px[0] - pr[0] - 0.07", "px[0] - pr[0] + 0.07")
NEVER = "def behind(state, x, r):\n    return False\n"
BROKEN = "def behind(state, x, r)\n    return False\n"
RAISES = "def behind(state, x, r):\n    return state[x]['pose'][0] > 0\n"


@pytest.fixture(scope="module")
def sandbox():
    box = GroundingSandbox()
    yield box
    box.close()


def test_tuples_are_ordered_choices_of_distinct_objects():
    assert tuples_for(BEHIND, ["b1", "b2", "b3"]) == [("b1", "b2"), ("b1", "b3"), ("b2", "b1"), ("b2", "b3"), ("b3", "b1"), ("b3", "b2")]
    assert tuples_for(Predicate("handempty"), ["b1", "b2"]) == [()]


def test_a_right_function_decides_every_case(sandbox):
    s = score_function(sandbox, BEHIND, RIGHT, STATES, EXAMPLES)
    assert (s.runs, s.tp, s.fp, s.tn, s.fn, s.undecided) == (True, 2, 0, 16, 0, 0) and s.accuracy == 1.0


def test_a_swapped_function_finds_the_mirror_cases_only(sandbox):
    s = score_function(sandbox, BEHIND, SWAPPED, STATES, EXAMPLES)
    # It says (behind b1 b2) and (behind b2 b3): two false positives, and misses both true cases.
    assert (s.tp, s.fp, s.fn, s.tn) == (0, 2, 2, 14) and s.accuracy == pytest.approx(14 / 18)


def test_a_function_that_always_says_no_is_mostly_right_and_finds_nothing(sandbox):
    s = score_function(sandbox, BEHIND, NEVER, STATES, EXAMPLES)
    assert (s.tp, s.fn, s.tn, s.fp) == (0, 2, 16, 0) and s.accuracy == pytest.approx(16 / 18)


def test_functions_that_do_not_run_decide_nothing(sandbox):
    broken = score_function(sandbox, BEHIND, BROKEN, STATES, EXAMPLES)
    assert broken.runs and broken.undecided == 18 and broken.accuracy == 0.0 and "syntax" in broken.error
    raises = score_function(sandbox, BEHIND, RAISES, STATES, EXAMPLES)
    assert raises.undecided == 18 and "KeyError" in raises.error
    refused = score_function(sandbox, BEHIND, None, STATES, EXAMPLES)
    assert not refused.runs and refused.undecided == 18
