"""How accurately the ``apriltag`` perception reads block poses from rendered images.

Over seeded scenes (by default 10 scenes of 6 blocks, 5 cm cubes with an AprilTag
36h11 on the top face, at random positions at least 8.5 cm apart and random yaws on
a table) rendered by PyBullet's TinyRenderer at 640x480 from a fixed oblique scene
camera (eye (0.95, 0, 0.6), looking at (0.5, 0, 0): 53 degrees down, about 0.75 m
from the blocks, 45 degree vertical FOV), ``AprilTagPerception`` perceives each
observation, and each block it reports is compared with the scene's ground truth:

* detection rate: unoccluded tags (inside the image, top face not covered) reported
  as seen, over all unoccluded tags; false detections (a name not in the scene) too;
* position error of the block centre in mm, yaw error about world z in degrees,
  full rotation error in degrees: median and max.

Targets: every unoccluded tag detected; median position error <= 5 mm; median yaw
error <= 2 degrees. The scenes come from ``climb_apriltag.testing`` (shared with the
plugin's tests).

Run (from the repository root, in the dev venv with pybullet installed)::

    python benchmarks/perception_accuracy.py            # 10 scenes of 6 blocks
    python benchmarks/perception_accuracy.py --quick    # 3 scenes (CI smoke run, a few seconds)
    python benchmarks/perception_accuracy.py --json     # the summary as JSON too

Exit status is 0 whenever the measurements ran; a missed target is printed, not failed.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="3 scenes instead of 10")
    parser.add_argument("--scenes", type=int, default=None, help="number of seeded scenes")
    parser.add_argument("--blocks", type=int, default=6, help="blocks per scene")
    parser.add_argument("--seed", type=int, default=0, help="first scene seed")
    parser.add_argument("--refinement", default="edges", help="corner refinement (see AprilTagPerception)")
    parser.add_argument("--json", action="store_true", help="also print the summary as JSON")
    args = parser.parse_args(argv)
    scenes = args.scenes if args.scenes is not None else (3 if args.quick else 10)

    from climb_apriltag.perception import AprilTagPerception
    from climb_apriltag.testing import SCENE_EYE, SCENE_TARGET, Camera, pose_errors, random_blocks, render_scene, visible_tags

    camera = Camera(eye=SCENE_EYE, target=SCENE_TARGET)
    pos, yaw, rot = [], [], []
    unoccluded = detected = false = 0
    render_s = perceive_s = 0.0
    print(f"{scenes} scenes x {args.blocks} blocks, camera eye {camera.eye} -> {camera.target}, "
          f"{camera.width}x{camera.height}, fov {camera.fov_deg} deg, refinement {args.refinement}")
    for k in range(scenes):
        seed = args.seed + k
        t0 = time.perf_counter()
        obs = render_scene(random_blocks(seed, args.blocks), camera)
        t1 = time.perf_counter()
        state = AprilTagPerception(refinement=args.refinement).perceive(obs)
        t2 = time.perf_counter()
        render_s += t1 - t0
        perceive_s += t2 - t1
        visible = visible_tags(obs)
        seen = {n for n, v in state.items() if isinstance(v, dict) and v.get("seen")}
        unoccluded += len(visible)
        detected += len(visible & seen)
        false += len(seen - set(obs.state))
        errs = [pose_errors(state[n], obs.state[n]) for n in sorted(visible & seen)]
        pos += [e["position_mm"] for e in errs]
        yaw += [e["yaw_deg"] for e in errs]
        rot += [e["rotation_deg"] for e in errs]
        worst = max(errs, key=lambda e: e["position_mm"]) if errs else None
        print(f"  scene {seed}: {len(visible & seen)}/{len(visible)} detected, "
              f"max position {worst['position_mm']:.2f} mm, max yaw {max(e['yaw_deg'] for e in errs):.2f} deg"
              if errs else f"  scene {seed}: nothing detected")

    def med(v):
        return statistics.median(v) if v else float("nan")

    summary = {
        "scenes": scenes, "blocks": args.blocks, "unoccluded": unoccluded, "detected": detected,
        "false_detections": false, "detection_rate": detected / unoccluded if unoccluded else float("nan"),
        "position_mm": {"median": med(pos), "max": max(pos, default=float("nan"))},
        "yaw_deg": {"median": med(yaw), "max": max(yaw, default=float("nan"))},
        "rotation_deg": {"median": med(rot), "max": max(rot, default=float("nan"))},
        "render_ms_per_scene": 1000 * render_s / scenes, "perceive_ms_per_scene": 1000 * perceive_s / scenes,
    }
    print(f"detection: {detected}/{unoccluded} unoccluded tags ({100 * summary['detection_rate']:.1f}%), "
          f"{false} false")
    print(f"position error (block centre): median {summary['position_mm']['median']:.2f} mm, "
          f"max {summary['position_mm']['max']:.2f} mm")
    print(f"yaw error: median {summary['yaw_deg']['median']:.2f} deg, max {summary['yaw_deg']['max']:.2f} deg "
          f"(full rotation: median {summary['rotation_deg']['median']:.2f}, max {summary['rotation_deg']['max']:.2f})")
    print(f"time: render {summary['render_ms_per_scene']:.0f} ms/scene, "
          f"perceive {summary['perceive_ms_per_scene']:.1f} ms/scene")
    checks = [
        ("every unoccluded tag detected", detected == unoccluded and false == 0),
        ("median position error <= 5 mm", summary["position_mm"]["median"] <= 5.0),
        ("median yaw error <= 2 deg", summary["yaw_deg"]["median"] <= 2.0),
    ]
    for what, ok in checks:
        print(f"target {what}: {'met' if ok else 'MISSED'}")
    if args.json:
        print(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
