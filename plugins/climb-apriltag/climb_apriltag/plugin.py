"""What the ``climb`` entry point loads: the ``apriltag`` perception.

Kept cheap to import: OpenCV and numpy are imported on the first ``perceive``.
"""

from __future__ import annotations

import climb_core
from climb_apriltag.perception import AprilTagPerception


@climb_core.hookimpl
def register_perception(register):
    register(AprilTagPerception, name="apriltag")
