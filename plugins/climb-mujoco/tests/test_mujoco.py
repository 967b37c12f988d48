"""climb-mujoco: the UR5e kinematics, IK, the grasp, the shared skills on the twin, and
known-domain compose end to end."""

from __future__ import annotations

import math

import numpy as np
import pytest

from climb_core import compose
from climb_core.plugins import PluginHost
from climb_core.testing import check_environment
from climb_core.types import GroundAction
from climb_pybullet import plugin as pybullet_plugin
from climb_pybullet.world import BlocksworldPPSuite
from climb_ur import plugin as ur_plugin
from climb_ur.arm import ArmInterface, SafetyRefusal, down_pose, rotvec_to_matrix
from climb_mujoco import plugin
from climb_mujoco.sim import TCP_OFFSET, URSim
from climb_mujoco.world import MujocoWorld


@pytest.fixture(scope="module")
def tasks():
    return {t.id: t for t in BlocksworldPPSuite().tasks()}


def test_kinematics_follow_the_ur5e_dh_parameters():
    sim = URSim()
    sim.build([])
    sim.kin.qpos[:6] = 0.0
    sim.mj.mj_kinematics(sim.model, sim.kin)
    # UR5e at zero joints: flange at (-(a2 + a3), -(d4 + d6), d1 - d5), tool z along -y.
    flange = np.array([-0.425 - 0.3922, -0.1333 - 0.0996, 0.1625 - 0.0997])
    assert sim.kin.site_xpos[sim._site] == pytest.approx(flange + [0, -TCP_OFFSET, 0], abs=1e-6)


def test_ik_reaches_poses_pointing_down_and_the_twin_is_an_arm_interface():
    sim = URSim()
    sim.build([])
    assert isinstance(sim, ArmInterface)
    for x, y, z, yaw in ((0.45, 0.2, 0.05, 0.3), (0.65, -0.25, 0.12, -0.7), (0.35, 0.0, 0.3, 1.5)):
        sim.move_to(down_pose(x, y, z, yaw), 0.5)
        pos, rot = sim.tcp()
        assert pos == pytest.approx([x, y, z], abs=0.002)
        assert rot == pytest.approx(np.array(rotvec_to_matrix(down_pose(x, y, z, yaw)[3:])), abs=0.01)
    with pytest.raises(SafetyRefusal, match="above the workspace maximum"):
        sim.move_to(down_pose(0.95, 0.0, 0.2))


def test_environment_conforms(tasks):
    check_environment(MujocoWorld(), tasks["pyramid-3"])


def test_the_shared_skills_build_a_tower_and_report_a_missed_grasp(tasks):
    world = MujocoWorld()
    task = tasks["basic-stack-3"]
    world.reset(task)
    for a in ("(pickup b2)", "(stack b2 b1)", "(pickup b3)", "(stack b3 b2)"):
        out = world.execute(GroundAction.parse(a))
        assert out.ok, out.message
    assert world.goal_reached()
    assert world.sim.sim_time > 5.0
    out = world.execute(GroundAction.parse("(stack b1 b3)"))
    assert not out.ok and "holds nothing" in out.message


def test_composes_and_solves_in_known_domain_mode(tmp_path):
    host = PluginHost.load(extra=[("mujoco", plugin), ("ur", ur_plugin), ("pybullet", pybullet_plugin)])
    spec = {"name": "t", "suite": "blocksworld-pp", "skills": "ur", "environment": "mujoco", "domain": "ground-truth",
            "perception": "ground-truth"}
    system = compose(spec, host=host)
    try:
        result = system.run(task_ids=["line-ew", "pyramid-3"], run_dir=str(tmp_path / "run"))
    finally:
        system.close()
    assert result.solved == 2, [r.reason for r in result.results]
