"""The ``apriltag`` perception: block poses from AprilTags on their top faces.

This module is imported by the entry point, so it imports only ``attrs`` and the core
at the top; OpenCV and numpy are imported on the first ``perceive``.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import attrs

from climb_core.errors import ClimbError
from climb_core.types import Observation

#: What ``unseen`` may be.
UNSEEN_POLICIES = ("last-known", "absent")


def _tag_map(value: Any) -> dict[int, str] | None:
    # YAML may give the ids as integers or as strings ("3": b3); either is read.
    if value is None:
        return None
    try:
        return {int(k): str(v) for k, v in dict(value).items()}
    except (TypeError, ValueError) as exc:
        raise ValueError(f"tag_map maps tag ids (integers) to object names, e.g. {{0: b1}}: {exc}") from None


@attrs.define
class AprilTagPerception:
    """Block poses from AprilTag 36h11 tags on their top faces, seen by the observation's cameras.

    For each ``CameraImage`` of the observation (or only the one named ``camera``) the
    tags are detected with OpenCV, each tag's pose is solved from its 4 corners
    (IPPE, checked against its reprojection error, with iterative fallbacks), and
    mapped to the world with the image's own intrinsics and extrinsics: nothing about
    the camera comes from anywhere else, so a real camera works the same way. A tag
    lying flat near a resting height (the table or a stack level, ``table_z + k *
    block_size_m``) is snapped to that height along its viewing ray, where a single
    camera measures depth worst, and its orientation is levelled to a pure yaw.

    The flat prior: a small tag's PnP tilt is poorly determined (IPPE's two
    solutions differ mainly in tilt, and a 25 px tag can come out tilted by tens of
    degrees while reprojecting within a fraction of a pixel), so each tag is also
    fitted as lying flat and facing up: its corner rays meet a horizontal plane in a
    square, and the plane's height is where that square has the tag's size. When that
    flat pose reprojects the corners within ``max_reprojection_px`` and at most
    ``flat_slack_px`` worse than the PnP pose, it is used (and snapped); otherwise the
    PnP pose is (a tilted block: on 640x480 renders a 40 px tag tilted by 15 degrees or
    more is told apart).

    The state returned has the shape of a simulated world's ground-truth state: one
    entry per block, ``{"position": block centre [x, y, z], "orientation": [qx, qy,
    qz, qw], "size": [s, s, s], "tag_id": i, "reprojection_px": e, "seen": bool,
    "snapped": bool}``, plus the observation's own ``passthrough`` entries (the
    gripper and joints, which the robot knows without a camera).

    Names: ``tag_map`` (id -> name), else the observation state's entry whose
    ``tag_id`` is the tag's, else ``tag<i>``.

    A block that is not seen now (occluded, held, out of view) is, with
    ``unseen="last-known"`` (the default), reported at the pose it was last seen at,
    with ``"seen": false`` — except the block the gripper reports holding, which is
    reported at the gripper's TCP with ``"held": true``; a block never seen is absent. With ``unseen="absent"`` it
    is left out. When the observation state lists tagged objects (``tag_id``
    entries), remembered blocks it does not list are forgotten (a new task); call
    :meth:`forget` to drop the memory explicitly.

    Tag orientation convention: the tag image's right points along the block's +x
    and its top along the block's +y; ``tag_yaw_deg`` is the tag's rotation about the
    face normal when a world prints it otherwise.

    :param tag_size_m: side of the tag's black square in metres; ``None`` reads
        ``state["camera"]["tag_size_m"]`` from the observation.
    :param tag_map: tag id -> object name.
    :param block_size_m: the side of the (cubic) blocks.
    :param table_z: the height of the table surface in the world frame.
    :param max_reprojection_px: a tag whose best pose reprojects its corners worse than
        this (RMS, pixels) is rejected.
    :param camera: use only the image with this name; ``None`` uses every image.
    :param snap_tolerance_m: snap a flat tag to a level when its height is this close.
    :param level_tilt_deg: without the flat prior, a PnP pose tilted less than this
        from world up counts as flat (and may be snapped).
    :param flat_prior: first try the tag as lying flat, facing up (see above); off,
        every pose is cv2.solvePnP's.
    :param flat_slack_px: the flat pose is used when it reprojects the corners at most
        this much worse than the PnP pose (RMS pixels).
    :param unseen: ``"last-known"`` or ``"absent"`` (see above).
    :param passthrough: observation state entries copied unchanged.
    :param tag_yaw_deg: the tag's rotation about the top-face normal in the block frame.
    :param refinement: corner refinement: ``edges`` (lines fitted to the tag's sides,
        the default), or OpenCV's ``apriltag`` (as accurate, but misses some small
        tags seen face-on), ``subpix``, ``contour`` or ``none`` (all three biased by
        tenths of a pixel, which is centimetres of depth on a small tag).
    """

    tag_size_m: float | None = None
    tag_map: dict | None = attrs.field(default=None, converter=_tag_map)
    block_size_m: float = 0.05
    table_z: float = 0.0
    max_reprojection_px: float = 2.0
    camera: str | None = None
    snap_tolerance_m: float = 0.015
    level_tilt_deg: float = 20.0
    flat_prior: bool = True
    flat_slack_px: float = 1.0
    unseen: str = attrs.field(default="last-known")
    passthrough: list = attrs.field(factory=lambda: ["gripper", "joints"], converter=list)
    tag_yaw_deg: float = 0.0
    refinement: str = "edges"

    #: The last known entry of every block seen so far (for ``unseen="last-known"``).
    _memory: dict = attrs.field(factory=dict, init=False, repr=False)
    #: What the last ``perceive`` saw: one dict per tag detection (kept or rejected).
    last_detections: list = attrs.field(factory=list, init=False, repr=False)

    @unseen.validator
    def _check_unseen(self, _attribute, value):
        if value not in UNSEEN_POLICIES:
            raise ValueError(f"unseen must be one of {', '.join(UNSEEN_POLICIES)}, not {value!r}")

    def __attrs_post_init__(self) -> None:
        if self.refinement not in ("edges", "apriltag", "subpix", "contour", "none"):
            raise ValueError(f"refinement must be edges, apriltag, subpix, contour or none, not {self.refinement!r}")
        if self.block_size_m <= 0:
            raise ValueError(f"block_size_m must be above 0, not {self.block_size_m!r}")

    # ------------------------------------------------------------------ contract

    def perceive(self, observation: Observation) -> Mapping[str, Any]:
        """The blocks' poses from the observation's images, and its passthrough entries."""
        state = observation.state or {}
        images = [im for im in observation.images if self.camera is None or im.name == self.camera]
        self.last_detections = []
        seen: dict[str, dict] = {}
        if images:
            tag_size = self._tag_size(state)
            names = self._names_from_state(state)
            for image in images:
                for entry in self._perceive_image(image, tag_size):
                    name = self._name(entry["tag_id"], names)
                    entry["name"] = name
                    self.last_detections.append(entry)
                    if not entry["kept"]:
                        continue
                    obj = entry["object"]
                    if name not in seen or obj["reprojection_px"] < seen[name]["reprojection_px"]:
                        seen[name] = obj
        out: dict[str, Any] = {}
        listed = self._tagged_names(state)
        if listed is not None:  # the world says which blocks exist: forget the others
            self._memory = {k: v for k, v in self._memory.items() if k in listed}
        for name, obj in seen.items():
            self._memory[name] = obj
        held = _held(state)
        for name in sorted(set(seen) | (set(self._memory) if self.unseen == "last-known" else set())):
            if name in seen:
                out[name] = dict(seen[name], seen=True)
            elif name == held:
                # The hand hides a held block's tag; the robot knows it holds it, so its
                # last pose on the table would be a false claim. It is where the gripper is.
                out[name] = dict(self._memory[name], position=list(_tcp(state, self._memory[name]["position"])),
                                 seen=False, held=True)
            else:
                out[name] = dict(self._memory[name], seen=False)
        for key in self.passthrough:
            if key in state:
                out[key] = state[key]
        return out

    def forget(self) -> None:
        """Drop the last known poses (e.g. when the world is reset for a new task)."""
        self._memory.clear()

    # ------------------------------------------------------------------ helpers

    def _tag_size(self, state: Mapping[str, Any]) -> float:
        if self.tag_size_m is not None:
            return float(self.tag_size_m)
        camera = state.get("camera")
        if isinstance(camera, Mapping) and camera.get("tag_size_m") is not None:
            return float(camera["tag_size_m"])
        raise ClimbError(
            "apriltag perception: the tag size is unknown",
            hint="set perception.tag_size_m (the side of the tag's black square, in metres), "
                 "or have the world put state['camera']['tag_size_m'] in its observations",
        )

    @staticmethod
    def _tagged_names(state: Mapping[str, Any]) -> set[str] | None:
        names = {k for k, v in state.items() if isinstance(v, Mapping) and v.get("tag_id") is not None}
        return names or None

    @staticmethod
    def _names_from_state(state: Mapping[str, Any]) -> dict[int, str]:
        out: dict[int, str] = {}
        for key, value in state.items():
            if isinstance(value, Mapping) and value.get("tag_id") is not None:
                try:
                    out.setdefault(int(value["tag_id"]), str(key))
                except (TypeError, ValueError):
                    continue
        return out

    def _name(self, tag_id: int, from_state: dict[int, str]) -> str:
        if self.tag_map and tag_id in self.tag_map:
            return self.tag_map[tag_id]
        if tag_id in from_state:
            return from_state[tag_id]
        return f"tag{tag_id}"

    def _perceive_image(self, image: Any, tag_size: float) -> list[dict]:
        import numpy as np

        from climb_apriltag import geometry as g

        K = np.asarray(image.intrinsics, dtype=np.float64).reshape(3, 3)
        T_wc = np.asarray(image.extrinsics, dtype=np.float64).reshape(4, 4)
        dist = np.asarray(image.distortion, dtype=np.float64) if image.distortion else None
        R_wc, c_w = T_wc[:3, :3], T_wc[:3, 3]
        R_tb = g.rot_z(-math.radians(self.tag_yaw_deg))  # block frame in the tag frame
        h = self.block_size_m / 2.0
        results = []
        for det in g.detect(image.pixels, self.refinement):
            entry: dict[str, Any] = {"tag_id": det.tag_id, "camera": image.name, "corners": det.corners.tolist()}
            pose = g.solve_tag_pose(det.corners, tag_size, K, dist)
            flat = g.fit_flat(det.corners, tag_size, K, dist, T_wc) if self.flat_prior else None
            if pose is not None:
                R_pnp = R_wc @ pose.rotation
                p_pnp = R_wc @ pose.translation + c_w
                tilt = math.degrees(math.acos(max(-1.0, min(1.0, float(R_pnp[2, 2])))))
                entry.update(method=pose.method, pnp_reprojection_px=pose.reprojection_px, pnp_tilt_deg=tilt)
            if flat is not None:
                entry.update(flat_reprojection_px=flat.reprojection_px, flat_z=flat.z)
            pnp_err = pose.reprojection_px if pose is not None else math.inf
            if (flat is not None and flat.reprojection_px <= self.max_reprojection_px
                    and flat.reprojection_px <= pnp_err + self.flat_slack_px):
                # Lying flat: the height from the tag's apparent size, the centre on its ray.
                model, lying_flat, ray = "flat", True, flat.centre_ray
                R_wt = g.rot_z(flat.yaw)
                p_wt = g.point_on_ray_at_height(c_w, ray, flat.z)
            elif pose is not None and pose.reprojection_px <= self.max_reprojection_px:
                # With the flat prior on, it has already found the tag is not lying flat.
                model, ray = "pnp", p_pnp - c_w
                lying_flat = not self.flat_prior and tilt <= self.level_tilt_deg
                R_wt, p_wt = R_pnp, p_pnp
            else:
                errs = [e.reprojection_px for e in (pose, flat) if e is not None]
                why = f"reprojection {min(errs):.2f} px > {self.max_reprojection_px} px" if errs else "no pose"
                results.append(dict(entry, kept=False, why=why))
                continue
            snapped, level = False, None
            if lying_flat and abs(ray[2]) > 1e-9:
                k = max(1, round((p_wt[2] - self.table_z) / self.block_size_m))
                z_level = self.table_z + k * self.block_size_m
                if abs(p_wt[2] - z_level) <= self.snap_tolerance_m:
                    # Resting on the table or a stack: slide along the viewing ray, where
                    # one camera measures worst, to the level, and keep only the yaw.
                    p_wt = g.point_on_ray_at_height(c_w, ray, z_level)
                    R_wt = g.rot_z(g.yaw_of(R_wt))
                    snapped, level = True, k
            err = g.tag_reprojection_px(R_wt, p_wt, tag_size, det.corners, K, dist, T_wc)
            R_wb = R_wt @ R_tb
            centre = p_wt - R_wt[:, 2] * h
            obj = {
                "position": [float(v) for v in centre],
                "orientation": g.quaternion_from_matrix(R_wb),
                "size": [self.block_size_m] * 3,
                "tag_id": det.tag_id,
                "reprojection_px": round(err, 4),
                "snapped": snapped,
            }
            if level is not None:
                obj["level"] = level  # 1: on the table, 2: on one block, ...
            results.append(dict(entry, kept=True, model=model, object=obj))
        return results


def _held(state: Mapping[str, Any]) -> str | None:
    gripper = state.get("gripper")
    return gripper.get("holding") if isinstance(gripper, Mapping) else None


def _tcp(state: Mapping[str, Any], fallback) -> list:
    gripper = state.get("gripper")
    tcp = gripper.get("tcp") if isinstance(gripper, Mapping) else None
    return list(tcp[:3]) if tcp is not None and len(tcp) >= 3 else list(fallback)
