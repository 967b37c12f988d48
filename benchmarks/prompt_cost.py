"""What a prompt costs: the tokens of every language-model module's prompt, counted offline.

For BlocksWorld++ scenes of 3, 10 and 20 blocks, built in the real PyBullet world and
perceived with ground-truth perception and with AprilTag perception (OpenCV on the
rendered top-down image), this script renders the prompt of every CLIMB module

    domain & problem generation (no stored model, and with one), predicate update,
    predicate grounding, plan repair, and the LLM-Plan baseline

exactly as the loop builds it (the module functions of ``climb_core.loop.language_modules``, with a
session that keeps the messages instead of sending them), and counts its tokens with
litellm's token counter for a named model (``--model``, default gpt-4o; the tokenizer
ships with litellm, nothing is fetched).

``state_tokens`` is the prompt's tokens minus those of the same prompt rendered with an
empty state: what the perceived state adds. The inputs other than the state are fixed
and written for this benchmark (the stored model is the reference domain of
BlocksWorld++ with grounding functions written here in the style a chat model writes
them; the failure and the plan are a typical first discrepancy), so that a change of the
prompts is measured on the same inputs.

The figures are compared side by side with the prompts as they were before the compact
state (the state as indented JSON, cut at 6,000 characters; the modules and prompts of
commit eb77078), measured with this script (``--write-baseline``, commit 784f28e) and
kept in ``benchmarks/prompt_cost_baseline.json``, and with the figures of issue 14
(1,240 state tokens, 6,200 grounding tokens, 10 blocks).

Targets, for 10 blocks: the state block at most 350 tokens; every module's prompt at
most 60 % of the baseline's; the grounding prompt at most 3,500 tokens. From 10 to 20
blocks the state grows at most linearly (its growth per block from 10 to 20 is no more
than its growth per block from 3 to 10, with 10 % slack); the whole prompt's growth is
printed beside it. The LLM-Plan prompt carries no state (the baseline plans from the
task text), so its tokens are the domain text and the skills, as before.

Run (from the repository root, in the dev venv)::

    python benchmarks/prompt_cost.py            # 3, 10 and 20 blocks, both perceptions
    python benchmarks/prompt_cost.py --json     # one JSON object per (module, blocks, perception)
    python benchmarks/prompt_cost.py --quick    # 10 blocks, ground truth only (CI smoke run)

Exit status is 0 whenever the measurements ran; a missed target is printed, not failed.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

import attrs

HERE = Path(__file__).resolve().parent
BASELINE = HERE / "prompt_cost_baseline.json"
ISSUE_STATE_TOKENS = 1240  # issue 14: a 10-block perceived state in every prompt
ISSUE_GROUNDING_TOKENS = 6200  # issue 14: the grounding prompt for 10 blocks
TARGET_STATE = 350
TARGET_RATIO = 0.60
TARGET_GROUNDING = 3500

MODULES = ("domain_problem_generation", "domain_problem_generation+prior", "predicate_update", "predicate_grounding",
           "plan_repair", "llm_plan")

# Grounding functions of the stored model, written for this benchmark in the style a
# chat model writes them (docstrings, named tolerances): the "existing" functions the
# grounding prompt shows.
EXISTING_GROUNDING = {
    "on": '''def on(state, x, y):
    """True when block x rests directly on top of block y: x's centre is within 1.5 cm of
    y's centre in x and y, and one block height (5 cm) above it, within 1 cm."""
    if x == y or x not in state or y not in state:
        return False
    px, py = state[x]["position"], state[y]["position"]
    height = state[y]["size"][2]
    dxy = math.hypot(px[0] - py[0], px[1] - py[1])
    dz = px[2] - py[2]
    return dxy <= 0.015 and abs(dz - height) <= 0.01
''',
    "ontable": '''def ontable(state, x):
    """True when block x stands on the table: its centre is half a block above z = 0."""
    if x not in state:
        return False
    z = state[x]["position"][2]
    half = state[x]["size"][2] / 2
    held = state.get("gripper", {}).get("holding")
    return held != x and abs(z - half) <= 0.01
''',
    "clear": '''def clear(state, x):
    """True when no block is on top of x and the gripper does not hold x."""
    if state.get("gripper", {}).get("holding") == x:
        return False
    for other in state:
        if other in ("gripper", "joints", "camera") or other == x:
            continue
        if isinstance(state[other], dict) and "position" in state[other] and on(state, other, x):
            return False
    return True
''',
    "holding": '''def holding(state, x):
    """True when the gripper holds block x."""
    return state.get("gripper", {}).get("holding") == x
''',
    "handempty": '''def handempty(state):
    """True when the gripper holds nothing."""
    return state.get("gripper", {}).get("holding") is None
''',
}

#: The predicates the grounding prompt asks for (new after a discrepancy).
NEW_PREDICATES = (
    ("on-two", (("x", "block"), ("a", "block"), ("b", "block")), "x rests on both a and b, centred over their midpoint"),
    ("gap", (("a", "block"), ("b", "block")), "a and b stand on the table two spacings (14 cm) apart, room for one block between"),
    ("in-front-of", (("x", "block"), ("r", "block")), "x stands on the table 7 cm in front of r (towards the robot, -x)"),
)

FAILURE = ("step 3 of the plan, (stack_on_two b3 b1 b2), went wrong: b3 did not stay on top of b1 and b2; it fell to "
           "the table.\nThe steps before it executed as planned:\n1. (pickup b1)\n2. (place_behind b1 b2)")


def _use_bundled_data() -> None:
    # litellm would fetch its cost map at import; its bundled copy is what we count with.
    os.environ.setdefault("LITELLM_LOCAL_MODEL_COST_MAP", "True")


class _Rendered(Exception):
    """Raised by the capturing session: the prompt is built, nothing is sent."""


class CapturingSession:
    """Stands in for ``LLMSession`` at the model boundary: keeps the prompt of ``ask``
    and stops the module there (benchmark code, not product code)."""

    def __init__(self) -> None:
        self.messages = None

    def ask(self, module, messages, parse, what):
        self.messages = messages
        raise _Rendered(module)


def _prompt(call) -> str:
    session = CapturingSession()
    try:
        call(session)
    except _Rendered:
        pass
    return "\n\n".join(m.content for m in session.messages)


def scene_task(n: int):
    """A task of ``n`` blocks: single blocks and towers of two on a grid, so that on, clear and
    ontable all occur (the curriculum's scatter cannot place 20 blocks 10 cm apart)."""
    from climb_core.types import Task

    blocks, i = [], 0
    spots = [(0.36 + 0.1 * (k % 4), -0.24 + 0.12 * (k // 4)) for k in range(20)]
    for x, y in spots:
        for level in range(2 if len(blocks) % 3 == 2 else 1):
            if len(blocks) == n:
                break
            blocks.append({"name": f"b{len(blocks) + 1}", "index": len(blocks), "position": [x, y, 0.025 + 0.05 * level],
                           "yaw": round(0.07 * (i % 5) - 0.14, 3)})
            i += 1
    names = ", ".join(b["name"] for b in blocks)
    text = (f"Tower. {n} blocks stand on the table, some on others: {names}. The hand is empty. "
            f"Build one tower of b1 on b2 on b3.")
    return Task(f"cost-{n}", text, "blocksworld-pp", initial_state={"blocks": blocks},
                goal={"relations": [["on", "b1", "b2"], ["on", "b2", "b3"]]})


class Scenes:
    """Perceived states of the benchmark's scenes, from the real PyBullet world."""

    def __init__(self) -> None:
        self._systems: dict[str, Any] = {}

    def system(self, perception: str):
        from climb_core import compose

        if perception not in self._systems:
            self._systems[perception] = compose({
                "name": f"prompt-cost-{perception}", "suite": "blocksworld-pp",
                "environment": {"backend": "pybullet", "render": perception == "apriltag", "frames": False},
                "skills": "panda", "planner": "fast-downward", "domain": "ground-truth", "perception": perception,
            })
        return self._systems[perception]

    def state(self, n: int, perception: str):
        system = self.system(perception)
        task = scene_task(n)
        observation = system.environment.reset(task)
        return system, task, system.perception.perceive(observation)

    def close(self) -> None:
        for system in self._systems.values():
            system.close()


def render_prompts(system, task, state, scene_state) -> dict[str, str]:
    """Every module's prompt for this scene, rendered by the modules themselves."""
    from climb_core.loop import language_modules as M
    from climb_core.types import Plan, GroundAction, Predicate, SkillParameter, WorldModel
    from climb_tabletop import reference

    ctx = M.ModuleContext(system.suite.domain_description, tuple(system.skills.skills()), task.text,
                          tuple(system.environment.objects()), continuous=True)
    domain = reference.DOMAIN
    predicates = tuple(attrs.evolve(p, grounding=EXISTING_GROUNDING.get(p.name), description=_DESCRIPTIONS.get(p.name, ""))
                       for p in M.domain_predicates(domain))
    prior = WorldModel(domain, predicates, 1, "basic-stack-3")
    problem = reference.problem(task.id, scene_state, task.goal["relations"])
    new = tuple(Predicate(name, tuple(SkillParameter(a, t) for a, t in params), desc) for name, params, desc in NEW_PREDICATES)
    plan = Plan([GroundAction("pickup", ("b1",)), GroundAction("place_behind", ("b1", "b2")),
                 GroundAction("stack_on_two", ("b3", "b1", "b2"))])
    state_block = M.state_text(state)
    prompts = {
        "domain_problem_generation": _prompt(lambda s: M.generate_domain_and_problem(s, ctx, state_block)),
        "domain_problem_generation+prior": _prompt(lambda s: M.generate_domain_and_problem(s, ctx, state_block, prior=prior)),
        "predicate_update": _prompt(lambda s: M.update_predicates(
            s, ctx, prior, problem, plan, FAILURE, "The model predicted: (on b3 b1) (on-two b3 b1 b2) (handempty)", state_block)),
        "predicate_grounding": _prompt(lambda s: M.ground_predicates(
            s, ctx, new, [p for p in predicates if p.grounding], state, lambda sources: {})),
        "plan_repair": _prompt(lambda s: M.repair_plan(s, ctx, prior, problem, FAILURE, new, state_block)),
        "llm_plan": _prompt(lambda s: M.write_plan(s, ctx)),
    }
    return prompts


_DESCRIPTIONS = {
    "on": "x rests directly on top of y", "ontable": "x stands on the table", "clear": "nothing is on x and the hand does not hold it",
    "holding": "the hand holds x", "handempty": "the hand holds nothing",
}


def count_tokens(model: str, text: str) -> int:
    """Tokens of ``text`` for ``model``, by litellm's counter (offline)."""
    import litellm

    return int(litellm.token_counter(model=model, messages=[{"role": "user", "content": text}]))


def measure(blocks: list[int], perceptions: list[str], model: str) -> list[dict]:
    """One record per (module, blocks, perception): the prompt's tokens and the state's."""
    scenes = Scenes()
    records = []
    try:
        for perception in perceptions:
            for n in blocks:
                system, task, state = scenes.state(n, perception)
                full = render_prompts(system, task, state, state)
                empty = render_prompts(system, task, {}, state)
                for module in MODULES:
                    p, e = count_tokens(model, full[module]), count_tokens(model, empty[module])
                    records.append({"module": module, "blocks": n, "perception": perception, "model": model,
                                    "prompt_tokens": p, "state_tokens": max(0, p - e), "prompt_chars": len(full[module])})
    finally:
        scenes.close()
    return records


def _baseline() -> dict[tuple, dict]:
    if not BASELINE.is_file():
        return {}
    data = json.loads(BASELINE.read_text())
    return {(r["module"], r["blocks"], r["perception"]): r for r in data["records"]}


def report(records: list[dict]) -> list[str]:
    """The side-by-side table and the targets; returns the missed targets."""
    base = _baseline()
    print(f"{'module':<34} {'blocks':>6} {'perception':<12} {'before':>7} {'now':>6} {'now/before':>10}"
          f" {'state before':>12} {'state now':>9}")
    for r in records:
        b = base.get((r["module"], r["blocks"], r["perception"]))
        before = b["prompt_tokens"] if b else None
        ratio = f"{r['prompt_tokens'] / before:.2f}" if before else "-"
        print(f"{r['module']:<34} {r['blocks']:>6} {r['perception']:<12} {before if before else '-':>7} {r['prompt_tokens']:>6} "
              f"{ratio:>10} {b['state_tokens'] if b else '-':>12} {r['state_tokens']:>9}")
    missed = []
    by = {(r["module"], r["blocks"], r["perception"]): r for r in records}
    print()
    for perception in sorted({r["perception"] for r in records}):
        ten = {m: by.get((m, 10, perception)) for m in MODULES}
        if not all(ten.values()):
            continue
        state = ten["domain_problem_generation"]["state_tokens"]
        grounding = ten["predicate_grounding"]["prompt_tokens"]
        print(f"[{perception}, 10 blocks] state block: {state} tokens; issue 14 measured {ISSUE_STATE_TOKENS}: "
              f"ratio {state / ISSUE_STATE_TOKENS:.2f} (target <= {TARGET_STATE} tokens)")
        print(f"[{perception}, 10 blocks] grounding prompt: {grounding} tokens; issue 14 measured {ISSUE_GROUNDING_TOKENS}: "
              f"ratio {grounding / ISSUE_GROUNDING_TOKENS:.2f} (target <= {TARGET_GROUNDING} tokens)")
        if state > TARGET_STATE:
            missed.append(f"{perception}: state block {state} > {TARGET_STATE} tokens")
        if grounding > TARGET_GROUNDING:
            missed.append(f"{perception}: grounding prompt {grounding} > {TARGET_GROUNDING} tokens")
        for m, r in ten.items():
            b = base.get((m, 10, perception))
            if b and r["prompt_tokens"] > TARGET_RATIO * b["prompt_tokens"]:
                missed.append(f"{perception}: {m} at 10 blocks is {r['prompt_tokens'] / b['prompt_tokens']:.3f} of the "
                              f"baseline (target <= {TARGET_RATIO})" + (" (it carries no state)" if not r["state_tokens"] else ""))
        for m in MODULES:
            three, ten_r, twenty = by.get((m, 3, perception)), ten[m], by.get((m, 20, perception))
            if three and twenty:
                # The state is what we control; the problem PDDL (a fixed input) grows with
                # the scene's relations, so the prompt's growth is printed, the state's checked.
                early = (ten_r["state_tokens"] - three["state_tokens"]) / 7
                late = (twenty["state_tokens"] - ten_r["state_tokens"]) / 10
                grow = (twenty["prompt_tokens"] - ten_r["prompt_tokens"]) / 10
                print(f"[{perception}] {m}: {late:.0f} state tokens per block from 10 to 20 blocks, {early:.0f} from 3 "
                      f"to 10; the whole prompt {grow:.0f} per block from 10 to 20")
                if late > 1.1 * early + 1:
                    missed.append(f"{perception}: {m}'s state grows {late:.0f} tokens per block from 10 to 20 blocks, "
                                  f"{early:.0f} from 3 to 10: more than linear")
    print()
    if missed:
        print("MISSED targets:\n  " + "\n  ".join(missed))
    else:
        print("every target met" + ("" if base else " (no baseline file: the ratio targets were not checked)"))
    return missed


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default="gpt-4o", help="the model whose tokenizer counts (litellm's name)")
    parser.add_argument("--json", action="store_true", help="print one JSON object per (module, blocks, perception)")
    parser.add_argument("--quick", action="store_true", help="10 blocks with ground-truth perception only")
    parser.add_argument("--write-baseline", action="store_true",
                        help=f"write the figures to {BASELINE.name} (run on the commit to compare against)")
    args = parser.parse_args(argv)
    _use_bundled_data()
    blocks = [10] if args.quick else [3, 10, 20]
    perceptions = ["ground-truth"] if args.quick else ["ground-truth", "apriltag"]
    records = measure(blocks, perceptions, args.model)
    if args.write_baseline:
        import subprocess

        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=HERE).stdout.strip()
        BASELINE.write_text(json.dumps({"commit": commit, "model": args.model, "note": "prompts before the compact state, "
                                        "measured with benchmarks/prompt_cost.py", "records": records}, indent=1) + "\n")
    if args.json:
        for r in records:
            print(json.dumps(r))
        return 0
    report(records)
    return 0


if __name__ == "__main__":
    sys.exit(main())
