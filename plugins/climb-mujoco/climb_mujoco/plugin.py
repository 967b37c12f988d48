"""The ``mujoco`` plugin: registers the ``mujoco`` environment (the UR cell's twin).

Its skills are the ``ur`` library of climb-ur; its suite the ``blocksworld-pp``
curriculum of climb-pybullet. Nothing imported here imports MuJoCo or numpy.
"""

from __future__ import annotations

import climb_core
from climb_mujoco.world import MujocoWorld


@climb_core.hookimpl
def register_environments(register):
    """The headless MuJoCo twin of the UR cell."""
    register(MujocoWorld, name="mujoco")
