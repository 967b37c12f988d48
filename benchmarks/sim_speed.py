"""How much faster than real time the PyBullet world simulates each Panda skill.

For every one of the ten BlocksWorld++ skills it runs the skill in a scripted scene
and measures the simulated seconds (physics steps x the fixed time step) against the
wall-clock seconds the call took, on one core (the physics client is single-threaded).
Rendering is off, as in known-domain runs.

    python benchmarks/sim_speed.py            # 3 rounds
    python benchmarks/sim_speed.py --quick    # 1 round
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections import defaultdict

from climb_core.types import GroundAction, Task

Z = 0.025
#: Block placements and the action script that uses every skill once or more.
SCENE = [("b1", 0.50, 0.12), ("b2", 0.50, -0.02), ("b3", 0.38, -0.20), ("b4", 0.64, -0.20),
         ("b5", 0.40, 0.25), ("b6", 0.62, 0.24)]
SCRIPT = [
    "pickup b3", "place_between b3 b1 b2",
    "pickup b4", "stack_on_two b4 b1 b3",
    "pickup b5", "place_in_front_of b5 b2",
    "unstack b4 b1", "stack b4 b5",
    "unstack b4 b5", "putdown b4",
    "pickup b6", "place_behind b6 b2",
    "pickup b4", "place_to_right_of b4 b2",
    "pickup b5", "place_to_left_of b5 b6",
]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one round instead of three")
    args = parser.parse_args(argv)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})  # one core
    from climb_pybullet.world import PyBulletWorld

    rounds = 1 if args.quick else 3
    sim_s, wall_s, fails = defaultdict(float), defaultdict(float), defaultdict(int)
    counts = defaultdict(int)
    world = PyBulletWorld()
    t0 = time.perf_counter()
    try:
        for r in range(rounds):
            blocks = [{"name": n, "index": i, "position": [x + 0.01 * r, y, Z]} for i, (n, x, y) in enumerate(SCENE)]
            t_reset = time.perf_counter()
            world.reset(Task(f"speed-{r}", "speed", initial_state={"blocks": blocks}))
            reset_s = time.perf_counter() - t_reset
            for text in SCRIPT:
                action = GroundAction.parse(text)
                before = world.sim.sim_time
                start = time.perf_counter()
                outcome = world.execute(action)
                wall_s[action.name] += time.perf_counter() - start
                sim_s[action.name] += world.sim.sim_time - before
                counts[action.name] += 1
                if not outcome.ok:
                    fails[action.name] += 1
                    print(f"  note: {outcome.message}", file=sys.stderr)
    finally:
        world.close()
    total = time.perf_counter() - t0
    print(f"PyBullet sim speed, {rounds} round{'s' if rounds > 1 else ''}, one core, no rendering "
          f"(scene reset {reset_s:.2f} s wall)")
    print(f"{'skill':<20}{'runs':>5}{'sim s':>9}{'wall s':>9}{'x real time':>13}{'failed':>8}")
    for name in sorted(sim_s, key=lambda n: SCRIPT.index(next(t for t in SCRIPT if t.split()[0] == n))):
        ratio = sim_s[name] / wall_s[name] if wall_s[name] else float("inf")
        print(f"{name:<20}{counts[name]:>5}{sim_s[name]:>9.2f}{wall_s[name]:>9.2f}{ratio:>12.1f}x{fails[name]:>8}")
    all_sim, all_wall = sum(sim_s.values()), sum(wall_s.values())
    print(f"{'all skills':<20}{sum(counts.values()):>5}{all_sim:>9.2f}{all_wall:>9.2f}{all_sim / all_wall:>12.1f}x"
          f"{sum(fails.values()):>8}")
    print(f"total wall time {total:.1f} s; target >= 10x real time: {'met' if all_sim / all_wall >= 10 else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
