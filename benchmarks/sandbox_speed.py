"""How long the grounding sandbox takes to evaluate a whole logical state.

Five grounding functions (on, ontable, clear, holding, handempty) over every object
tuple of a 10-block state (100 + 4 * 10 + 1 calls), in one sandbox round trip each.
Prints the median over 20 runs after a warm-up (which also starts the worker).

    python benchmarks/sandbox_speed.py
"""

from __future__ import annotations

import itertools
import statistics
import time

from climb_core.sandbox import GroundingSandbox

ON = """
import numpy as np

def on(state, a, b):
    pa = np.array(state[a]["position"])
    pb = np.array(state[b]["position"])
    above = abs(pa[2] - pb[2] - state[b]["size"][2]) < 0.01
    return bool(above and np.hypot(*(pa - pb)[:2]) < 0.02)
"""
ONTABLE = """
import math

def ontable(state, a):
    return math.isclose(state[a]["position"][2], state[a]["size"][2] / 2, abs_tol=0.005)
"""
CLEAR = """
from math import hypot

def clear(state, a):
    pa = state[a]["position"]
    for name, obj in state.items():
        if name == a or name == "gripper":
            continue
        pb = obj["position"]
        if hypot(pb[0] - pa[0], pb[1] - pa[1]) < 0.02 and 0 < pb[2] - pa[2] < 0.06:
            return False
    return state["gripper"]["holding"] != a
"""
HOLDING = """
def holding(state, a):
    return state["gripper"]["holding"] == a
"""
HANDEMPTY = """
def handempty(state):
    return state["gripper"]["holding"] is None
"""
FUNCTIONS = {"on": ON, "ontable": ONTABLE, "clear": CLEAR, "holding": HOLDING, "handempty": HANDEMPTY}


def main() -> None:
    blocks = [f"b{i}" for i in range(10)]
    state = {b: {"position": [0.1 * i, 0.0, 0.025], "size": [0.05] * 3} for i, b in enumerate(blocks)}
    state["gripper"] = {"position": [0, 0, 0.5], "holding": None}
    calls = {
        "on": list(itertools.product(blocks, blocks)),
        "ontable": [(b,) for b in blocks],
        "clear": [(b,) for b in blocks],
        "holding": [(b,) for b in blocks],
        "handempty": [()],
    }
    n_calls = sum(len(v) for v in calls.values())
    with GroundingSandbox() as sandbox:
        start = time.perf_counter()
        warm = sandbox.evaluate(FUNCTIONS, state, calls)  # starts the worker
        startup_ms = (time.perf_counter() - start) * 1000
        assert warm.ok, warm.errors
        times = []
        for _ in range(20):
            start = time.perf_counter()
            sandbox.evaluate(FUNCTIONS, state, calls)
            times.append((time.perf_counter() - start) * 1000)
    print(f"first call (worker start + evaluation): {startup_ms:.1f} ms")
    print(f"full-state evaluation, 5 predicates, {n_calls} calls: median {statistics.median(times):.2f} ms "
          f"(min {min(times):.2f}, max {max(times):.2f}) over 20 runs")


if __name__ == "__main__":
    main()
