"""The apriltag perception, run with real OpenCV on real rendered (TinyRenderer) and
synthetic (warped) images. Errors are printed; run with ``-s`` to see them."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("cv2")
pytest.importorskip("pybullet")

import cv2  # noqa: E402

from climb_apriltag import geometry as g  # noqa: E402
from climb_apriltag import plugin  # noqa: E402
from climb_apriltag.perception import AprilTagPerception  # noqa: E402
from climb_apriltag.testing import (  # noqa: E402
    Camera,
    camera_from_view,
    look_at,
    on_table,
    pose_errors,
    random_blocks,
    render_scene,
    synthetic_tag_image,
    visible_tags,
)
from climb_core.contracts import check_contract  # noqa: E402
from climb_core.errors import ClimbError  # noqa: E402
from climb_core.plugins import PluginHost  # noqa: E402
from climb_core.testing import check_perception  # noqa: E402
from climb_core.types import CameraImage, Observation  # noqa: E402

#: A camera straight above the table, looking down (the tags are seen face-on).
TOP = Camera(eye=(0.5, 0.0, 0.7), target=(0.5, 0.0, 0.0), up=(1.0, 0.0, 0.0), name="top")


def blocks_of(state):
    return {k: v for k, v in state.items() if isinstance(v, dict) and "tag_id" in v}


def check_scene(obs, state, *, pos_mm=3.0, yaw_deg=2.0, label=""):
    """Every unoccluded tag is seen, within ``pos_mm`` and ``yaw_deg``; print the errors."""
    visible = visible_tags(obs)
    seen = {k for k, v in blocks_of(state).items() if v.get("seen")}
    assert visible <= seen, f"{label}: tags not detected: {sorted(visible - seen)}"
    errs = {n: pose_errors(state[n], obs.state[n]) for n in sorted(visible)}
    for n, e in errs.items():
        print(f"{label} {n}: position {e['position_mm']:.2f} mm (z {e['z_mm']:.2f}), yaw {e['yaw_deg']:.2f} deg, "
              f"reprojection {state[n]['reprojection_px']:.3f} px")
    assert all(e["position_mm"] <= pos_mm for e in errs.values()), errs
    assert all(e["yaw_deg"] <= yaw_deg for e in errs.values()), errs
    return errs


# --------------------------------------------------------------------------- plugin


def test_the_plugin_registers_the_perception():
    host = PluginHost.load(extra=[("apriltag", plugin)])
    assert host.get("perception", "apriltag").factory is AprilTagPerception
    check_contract("perception", AprilTagPerception())


def test_conforms_on_a_rendered_observation():
    check_perception(AprilTagPerception(), render_scene(random_blocks(0, 3)))


def test_the_entry_point_module_does_not_import_opencv():
    code = "import sys, climb_apriltag.plugin; sys.exit(1 if 'cv2' in sys.modules else 0)"
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


def test_built_from_spec_settings():
    from climb_core.errors import SpecError
    from climb_core.system.spec import ComponentSpec
    from climb_core.system.compose import build_component

    host = PluginHost.load(extra=[("apriltag", plugin)])
    spec = ComponentSpec("perception", "perception", "apriltag",
                         {"tag_size_m": 0.04, "tag_map": {"0": "b1"}, "camera": "scene", "unseen": "absent"})
    built = build_component(host, spec)
    assert isinstance(built, AprilTagPerception) and built.tag_map == {0: "b1"} and built.unseen == "absent"
    with pytest.raises(SpecError, match="block_size_m"):
        build_component(host, ComponentSpec("perception", "perception", "apriltag", {"block_size_m": "big"}))


def test_settings_are_checked():
    with pytest.raises(ValueError, match="unseen"):
        AprilTagPerception(unseen="sometimes")
    with pytest.raises(ValueError, match="refinement"):
        AprilTagPerception(refinement="magic")
    assert AprilTagPerception(tag_map={"3": "b3"}).tag_map == {3: "b3"}  # YAML may give string keys


# --------------------------------------------------------------------------- camera maths


def test_camera_from_view_matches_look_at_and_projects_where_tinyrenderer_draws():
    cam = Camera(eye=(0.9, 0.3, 0.5), target=(0.45, -0.05, 0.02))
    K, T, _, _ = camera_from_view(cam)
    assert np.allclose(T, look_at(cam.eye, cam.target, cam.up), atol=1e-6)
    # A tag at the target projects to the image centre the renderer uses (W/2, H/2 - 1).
    obs = render_scene([on_table("a", 0.45, -0.05, 7, 0.3)], Camera(eye=(0.45, -0.05, 0.5),
                       target=(0.45, -0.05, 0.0), up=(0, 1, 0)))
    (det,) = g.detect(obs.images[0].pixels)
    centre = g.image_centre(det.corners)
    assert np.allclose(centre, [320.0, 239.0], atol=0.25), centre


# --------------------------------------------------------------------------- rendered scenes


def test_oblique_camera_sees_every_tag_accurately():
    for seed in (1, 2):
        obs = render_scene(random_blocks(seed, 6))
        state = AprilTagPerception().perceive(obs)
        errs = check_scene(obs, state, label=f"oblique seed {seed}")
        assert len(errs) == 6
        assert all(state[n]["snapped"] and state[n]["level"] == 1 for n in errs)


def test_face_on_camera_and_the_ippe_ambiguity():
    blocks = [on_table("a", 0.5, 0.0, 0, 0.0), on_table("b", 0.6, 0.1, 1, 0.7),
              on_table("c", 0.42, -0.08, 2, -2.0), on_table("d", 0.56, -0.12, 3, math.pi / 2)]
    obs = render_scene(blocks, TOP)
    image = obs.images[0]
    K, size = np.asarray(image.intrinsics), obs.state["camera"]["tag_size_m"]
    # Face-on, IPPE's two solutions reproject almost equally well and differ in tilt:
    # the solver keeps whichever candidate (IPPE's two, iterative seeded from each,
    # iterative alone) reprojects best, never worse than IPPE's first answer.
    for det in g.detect(image.pixels):
        n, rvecs, tvecs, _ = cv2.solvePnPGeneric(g.tag_object_points(size), det.corners, K, np.zeros(5),
                                                 flags=cv2.SOLVEPNP_IPPE_SQUARE)
        assert n == 2
        ippe_first = g.reprojection_px(g.tag_object_points(size), det.corners, rvecs[0], tvecs[0], K, np.zeros(5))
        pose = g.solve_tag_pose(det.corners, size, K)
        print(f"face-on tag {det.tag_id}: IPPE first {ippe_first:.3f} px, kept {pose.method} "
              f"{pose.reprojection_px:.3f} px")
        assert pose.reprojection_px <= ippe_first + 1e-9
    for flat_prior in (True, False):  # with and without the flat prior
        state = AprilTagPerception(flat_prior=flat_prior).perceive(obs)
        check_scene(obs, state, label=f"face-on flat_prior={flat_prior}")


def test_a_wrong_ippe_pose_reported_as_success_falls_back(monkeypatch):
    # A face-on tag for which "IPPE" returns a wrong pose and says it succeeded.
    K = np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]])
    R_true = np.diag([1.0, -1.0, -1.0]) @ g.rot_z(0.3)
    t_true = np.array([0.03, -0.02, 0.6])
    obj = g.tag_object_points(0.04)
    corners, _ = cv2.projectPoints(obj, cv2.Rodrigues(R_true)[0], t_true, K, np.zeros(5))
    real = cv2.solvePnPGeneric
    bad_r = cv2.Rodrigues(R_true @ cv2.Rodrigues(np.array([0.5, 0.0, 0.0]))[0])[0]

    def wrong_ippe(*args, **kwargs):
        if kwargs.get("flags") == cv2.SOLVEPNP_IPPE_SQUARE:
            return 1, (bad_r,), (t_true.reshape(3, 1) * 1.2,), np.array([[0.0]])
        return real(*args, **kwargs)

    monkeypatch.setattr(cv2, "solvePnPGeneric", wrong_ippe)
    pose = g.solve_tag_pose(corners.reshape(4, 2), 0.04, K)
    assert pose.method != "ippe-square" and pose.reprojection_px < 0.01
    assert g.rotation_angle_deg(pose.rotation, R_true) < 0.5
    assert np.linalg.norm(pose.translation - t_true) < 1e-3


def test_a_block_on_a_stack_is_snapped_to_its_level():
    blocks = [on_table("b0", 0.5, 0.0, 0, 0.2), on_table("b1", 0.5, 0.0, 1, 0.5, level=2),
              on_table("b2", 0.5, 0.0, 2, -0.4, level=3), on_table("b3", 0.45, 0.15, 3, 1.0)]
    for cam in (Camera(), TOP):
        obs = render_scene(blocks, cam)
        state = AprilTagPerception().perceive(obs)
        check_scene(obs, state, label=f"stack {cam.name}")
        assert state["b2"]["level"] == 3 and state["b3"]["level"] == 1
        assert state["b2"]["position"][2] == pytest.approx(0.125, abs=1e-9)
        assert "b0" not in state and "b1" not in state  # covered, never seen


def test_a_tilted_block_keeps_its_pnp_pose():
    tilt = cv2.Rodrigues(np.array([math.radians(30), 0.0, 0.0]))[0] @ g.rot_z(0.4)
    q = g.quaternion_from_matrix(tilt)
    from climb_apriltag.testing import Block

    blocks = [Block("t", (0.5, 0.0, 0.06), 4, orientation=q)]
    obs = render_scene(blocks, Camera(eye=(0.85, 0.0, 0.45), target=(0.5, 0.0, 0.05)))
    state = AprilTagPerception().perceive(obs)
    e = pose_errors(state["t"], obs.state["t"])
    print(f"tilted 30 deg: position {e['position_mm']:.2f} mm, rotation {e['rotation_deg']:.2f} deg")
    assert not state["t"]["snapped"]
    assert e["rotation_deg"] < 3.0 and e["position_mm"] < 8.0


# --------------------------------------------------------------------------- names and state


def test_names_from_the_tag_map_the_state_or_the_id():
    obs = render_scene([on_table("red", 0.45, 0.05, 0, 0.1), on_table("green", 0.55, -0.05, 1, -0.3)])
    assert set(blocks_of(AprilTagPerception().perceive(obs))) == {"red", "green"}
    state = AprilTagPerception(tag_map={0: "alpha"}).perceive(obs)
    assert set(blocks_of(state)) == {"alpha", "green"}
    assert state["alpha"]["tag_id"] == 0
    blind = Observation(state={"camera": obs.state["camera"]}, images=obs.images)  # a real robot's state
    assert set(blocks_of(AprilTagPerception().perceive(blind))) == {"tag0", "tag1"}


def test_no_tags_gives_no_objects_but_keeps_gripper_and_joints():
    obs = render_scene([on_table("b0", 0.5, 0.0, 0, 0.3)], tags=False,
                       gripper={"position": [0.4, 0.1, 0.3], "width": 0.02, "holding": "b9"}, joints=[0.1] * 7)
    state = AprilTagPerception().perceive(obs)
    assert blocks_of(state) == {}
    assert state["gripper"] == obs.state["gripper"] and state["joints"] == [0.1] * 7
    assert "camera" not in state


def test_the_tag_size_comes_from_the_setting_or_the_state():
    obs = render_scene([on_table("b0", 0.5, 0.0, 0, 0.3)])
    size = obs.state["camera"]["tag_size_m"]
    a = AprilTagPerception().perceive(obs)["b0"]
    b = AprilTagPerception(tag_size_m=size).perceive(obs)["b0"]
    assert a["position"] == pytest.approx(b["position"])
    no_size = Observation(state={"gripper": {}}, images=obs.images)
    with pytest.raises(ClimbError, match="tag size"):
        AprilTagPerception().perceive(no_size)


def test_unseen_blocks_keep_their_last_pose_or_are_absent():
    before = render_scene([on_table("b0", 0.45, 0.0, 0, 0.3), on_table("b1", 0.55, 0.1, 1, -0.2)])
    # b1 is put on b0: b0's tag is covered.
    after = render_scene([on_table("b0", 0.45, 0.0, 0, 0.3), on_table("b1", 0.45, 0.0, 1, 0.1, level=2)])
    remember = AprilTagPerception()
    first = remember.perceive(before)
    second = remember.perceive(after)
    assert second["b0"]["seen"] is False and second["b0"]["position"] == first["b0"]["position"]
    assert second["b1"]["seen"] is True and second["b1"]["level"] == 2
    forgetful = AprilTagPerception(unseen="absent")
    forgetful.perceive(before)
    assert "b0" not in forgetful.perceive(after)
    # A new task whose state lists other blocks: the old ones are forgotten.
    other = render_scene([on_table("c0", 0.5, 0.0, 5, 0.0)])
    assert set(blocks_of(remember.perceive(other))) == {"c0"}
    remember.forget()
    assert blocks_of(remember.perceive(Observation(state=after.state, images=()))) == {}


def test_the_camera_setting_and_several_cameras():
    blocks = random_blocks(3, 4)
    oblique, top = render_scene(blocks), render_scene(blocks, TOP)
    both = Observation(state=oblique.state, images=oblique.images + top.images)
    state = AprilTagPerception().perceive(both)
    check_scene(oblique, state, label="two cameras")
    only_top = AprilTagPerception(camera="top")
    only_top.perceive(both)
    assert {d["camera"] for d in only_top.last_detections} == {"top"}


# --------------------------------------------------------------------------- synthetic images


@pytest.mark.parametrize("eye, up, tilt_deg", [
    ((0.5, 0.0, 0.6), (1.0, 0.0, 0.0), 0.0),    # face-on
    ((0.9, 0.2, 0.5), (0.0, 0.0, 1.0), 0.0),    # oblique, lying flat
    ((0.9, 0.2, 0.5), (0.0, 0.0, 1.0), 30.0),   # oblique, tilted
    ((0.5, 0.0, 0.6), (1.0, 0.0, 0.0), 30.0),   # from above, tilted
])
def test_pose_from_a_tag_warped_by_a_known_homography(eye, up, tilt_deg):
    """No renderer: the tag texture is warped by K [r1 r2 t] of a known pose."""
    K = np.array([[600.0, 0.0, 319.5], [0.0, 600.0, 239.5], [0.0, 0.0, 1.0]])
    T_wc = look_at(eye, (0.5, 0.0, 0.05), up)
    R_wt = g.rot_z(0.4) @ cv2.Rodrigues(np.array([math.radians(tilt_deg), 0.0, 0.0]))[0]
    p_wt = np.array([0.5, 0.02, 0.05])
    pixels = synthetic_tag_image(5, R_wt, p_wt, K, T_wc)
    # The bare pose maths, in the camera frame.
    (det,) = g.detect(pixels)
    pose = g.solve_tag_pose(det.corners, 0.04, K)
    R_w, p_w = T_wc[:3, :3] @ pose.rotation, T_wc[:3, :3] @ pose.translation + T_wc[:3, 3]
    print(f"homography eye={eye} tilt={tilt_deg}: PnP {np.linalg.norm(p_w - p_wt) * 1000:.2f} mm, "
          f"{g.rotation_angle_deg(R_w, R_wt):.2f} deg, {pose.reprojection_px:.3f} px")
    assert np.linalg.norm(p_w - p_wt) < 0.006 and pose.reprojection_px < 0.5  # PnP depth is weak
    # Through the perception: the block centre is half a block below the tag, along its normal.
    image = CameraImage("syn", pixels, tuple(map(tuple, K)), tuple(map(tuple, T_wc)))
    state = AprilTagPerception(tag_size_m=0.04).perceive(Observation(images=(image,)))
    block = state["tag5"]
    centre = p_wt - R_wt[:, 2] * 0.025
    err_mm = np.linalg.norm(np.asarray(block["position"]) - centre) * 1000
    rot = g.rotation_angle_deg(g.matrix_from_quaternion(block["orientation"]), R_wt)
    print(f"    perceived centre {err_mm:.2f} mm, rotation {rot:.2f} deg, snapped {block['snapped']}")
    assert block["snapped"] == (tilt_deg == 0.0)
    assert err_mm < 3.0 and rot < 1.5


def test_a_held_block_is_where_the_gripper_is_not_where_it_was_last_seen():
    from climb_apriltag.perception import AprilTagPerception
    from climb_core.types import Observation

    perception = AprilTagPerception(tag_size_m=0.04)
    perception._memory["b1"] = {"position": [0.5, 0.0, 0.025], "tag_id": 0}
    state = {"b1": {"tag_id": 0}, "gripper": {"holding": "b1", "tcp": [0.4, 0.1, 0.3]}}
    out = perception.perceive(Observation(state=state))
    assert out["b1"]["position"] == [0.4, 0.1, 0.3] and out["b1"]["held"] and not out["b1"]["seen"]
    state["gripper"] = {"holding": None, "tcp": [0.4, 0.1, 0.3]}
    assert perception.perceive(Observation(state=state))["b1"]["position"] == [0.5, 0.0, 0.025]
