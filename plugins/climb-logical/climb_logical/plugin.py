"""The ``logical`` plugin: what the entry point loads.

It registers the logical environment, the generated suites, the folder suite and
their skill libraries. None of the modules imported here imports unified-planning at
the top (only inside methods), so ``climb-cli`` starts fast with this plugin installed.
"""

from __future__ import annotations

import climb_core
from climb_logical.blocksworld import BlocksworldSuite
from climb_logical.environment import LogicalEnvironment
from climb_logical.folder import PddlFolderSuite
from climb_logical.grippers import GrippersSuite
from climb_logical.heavy import HeavySuite
from climb_logical.skills import BlocksworldSkills, GrippersSkills, HeavySkills, PddlActionSkills


@climb_core.hookimpl
def register_environments(register):
    """The ground-truth logical world."""
    register(LogicalEnvironment, name="logical")


@climb_core.hookimpl
def register_task_suites(register):
    """The generated suites and the benchmark-folder suite."""
    register(BlocksworldSuite, name="blocksworld")
    register(GrippersSuite, name="grippers")
    register(HeavySuite, name="heavy")
    register(PddlFolderSuite, name="pddl-folder")


@climb_core.hookimpl
def register_skill_libraries(register):
    """One library per generated suite, and one derived from any domain's actions."""
    register(BlocksworldSkills, name="blocksworld")
    register(GrippersSkills, name="grippers")
    register(HeavySkills, name="heavy")
    register(PddlActionSkills, name="pddl-actions")
