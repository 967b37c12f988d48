"""Known-domain runs of the BlocksWorld++ curriculum over several seeds.

Fast Downward plans each task with the reference domain and the simulated Panda
carries the plan out; the goal checker reads the simulated state. Prints success per
task and seed, and the share of the 10 curriculum tasks solved per seed.
Target: at least 9 of the 10 tasks for every seed (5 seeds).

    python benchmarks/curriculum_known.py [--seeds 5] [--world pybullet] [--quick]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

SPECS = {"pybullet": REPO / "specs" / "blocksworld-pp-known.yaml", "mujoco": REPO / "specs" / "mujoco-ur-known.yaml"}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--world", choices=sorted(SPECS), default="pybullet")
    parser.add_argument("--quick", action="store_true", help="one seed, three tasks")
    args = parser.parse_args()
    from climb_core.system.compose import compose

    seeds = [0] if args.quick else list(range(args.seeds))
    table: dict[str, dict[int, bool]] = {}
    start = time.perf_counter()
    for seed in seeds:
        sets = {"suite.seed": str(seed)}
        if args.world == "pybullet":
            sets["environment.frames"] = "false"  # no pictures: this measures success
        system = compose(SPECS[args.world], overrides=sets)
        tasks = [t.id for t in system.tasks()][: 3 if args.quick else None]
        with tempfile.TemporaryDirectory() as tmp:
            result = system.run(task_ids=tasks, run_dir=tmp, log=False)
        system.close()
        for r in result.results:
            table.setdefault(r.task_id, {})[seed] = r.success
        print(f"seed {seed}: {result.solved}/{len(result.results)} solved "
              f"({time.perf_counter() - start:.0f}s so far)", flush=True)
    print(f"\n{'task':<16}" + "".join(f"  s{s}" for s in seeds))
    for task, by_seed in table.items():
        print(f"{task:<16}" + "".join("   ✓" if by_seed.get(s) else "   ✗" for s in seeds))
    worst = min(sum(table[t].get(s, False) for t in table) for s in seeds)
    n = len(table)
    print(f"\nworst seed: {worst}/{n} tasks solved   (target >= 9 of 10 per seed: "
          f"{'met' if n == 10 and worst >= 9 else 'not met' if n == 10 else 'n/a in quick mode'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
