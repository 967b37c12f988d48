"""What the ``climb`` entry point loads: the lights suite, skills and world."""

from __future__ import annotations

import climb_core
from climb_lights.world import LightsSkills, LightsSuite, LightsWorld


@climb_core.hookimpl
def register_task_suites(register):
    register(LightsSuite, name="lights")


@climb_core.hookimpl
def register_skill_libraries(register):
    register(LightsSkills, name="lights")


@climb_core.hookimpl
def register_environments(register):
    register(LightsWorld, name="lights-world")
