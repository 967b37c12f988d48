"""The camera of the real cell: frames from OpenCV ``VideoCapture`` with the calibration
that turns them into :class:`climb_core.types.CameraImage` (intrinsics, distortion,
camera-to-base extrinsics), which the ``apriltag`` perception reads.

The calibration file (YAML or JSON)::

    camera_matrix: [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]   # OpenCV K, pixels
    distortion: [k1, k2, p1, p2, k3]                        # OpenCV order
    width: 1280                                             # optional: the capture size
    height: 720
    # one of the two:
    base_T_camera: [[...4x4...]]   # a fixed camera: camera-to-base (OpenCV axes x right, y down, z forward)
    tool_T_camera: [[...4x4...]]   # on the wrist: camera-to-TCP, the hand-eye calibration

For a camera on the wrist the extrinsics of each frame are ``base_T_tool(tcp pose) @
tool_T_camera`` at the moment it was grabbed. OpenCV and numpy are imported when a
camera is opened.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Sequence

import attrs

from climb_ur.arm import rotvec_to_matrix


def _matrix(value: Any, rows: int, cols: int, what: str) -> tuple[tuple[float, ...], ...]:
    try:
        m = tuple(tuple(float(v) for v in row) for row in value)
    except (TypeError, ValueError):
        raise ValueError(f"calibration {what} must be a {rows}x{cols} matrix of numbers") from None
    if len(m) != rows or any(len(r) != cols for r in m):
        raise ValueError(f"calibration {what} must be a {rows}x{cols} matrix, got {len(m)} rows")
    return m


@attrs.frozen
class Calibration:
    """A camera's intrinsics, distortion, and where it is (fixed or on the wrist)."""

    camera_matrix: tuple[tuple[float, ...], ...]
    distortion: tuple[float, ...] = ()
    base_T_camera: tuple[tuple[float, ...], ...] | None = None
    tool_T_camera: tuple[tuple[float, ...], ...] | None = None
    width: int | None = None
    height: int | None = None

    @property
    def eye_in_hand(self) -> bool:
        return self.tool_T_camera is not None

    def extrinsics(self, tcp_pose: Sequence[float] | None = None) -> tuple[tuple[float, ...], ...]:
        """Camera-to-base of a frame grabbed with the TCP at ``tcp_pose``."""
        if self.base_T_camera is not None:
            return self.base_T_camera
        if tcp_pose is None:
            raise ValueError("a wrist camera's extrinsics need the TCP pose")
        r = rotvec_to_matrix(tcp_pose[3:6])
        tool = [list(r[i]) + [float(tcp_pose[i])] for i in range(3)] + [[0.0, 0.0, 0.0, 1.0]]
        t = self.tool_T_camera
        return tuple(tuple(sum(tool[i][k] * t[k][j] for k in range(4)) for j in range(4)) for i in range(4))


def load_calibration(path: str | Path) -> Calibration:
    """Read a calibration file (``.yaml``, ``.yml`` or ``.json``); errors name the file and field."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ValueError(f"cannot read the camera calibration {path}: {exc.strerror}") from None
    if path.suffix.lower() == ".json":
        data = json.loads(text)
    else:
        import yaml

        data = yaml.safe_load(text)
    if not isinstance(data, dict):
        raise ValueError(f"{path}: a calibration is a mapping with camera_matrix, distortion and base_T_camera or tool_T_camera")
    try:
        k = _matrix(data.get("camera_matrix"), 3, 3, "camera_matrix")
        dist = tuple(float(v) for v in data.get("distortion") or ())
        fixed = data.get("base_T_camera")
        hand = data.get("tool_T_camera")
        if (fixed is None) == (hand is None):
            raise ValueError("give exactly one of base_T_camera (a fixed camera) and tool_T_camera (a wrist camera)")
        return Calibration(k, dist, _matrix(fixed, 4, 4, "base_T_camera") if fixed is not None else None,
                           _matrix(hand, 4, 4, "tool_T_camera") if hand is not None else None,
                           data.get("width"), data.get("height"))
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


class OpenCVCamera:
    """Frames from ``cv2.VideoCapture(device)`` (an index like ``0``, a device path or
    a stream URL), as RGB arrays. ``capture`` replaces the VideoCapture (tests)."""

    def __init__(self, device: str | int, calibration: Calibration, name: str = "camera", capture: Any = None):
        self.calibration, self.name = calibration, name
        if capture is None:
            import cv2

            source: Any = int(device) if isinstance(device, str) and device.isdigit() else device
            capture = cv2.VideoCapture(source)
            if calibration.width and calibration.height:
                capture.set(cv2.CAP_PROP_FRAME_WIDTH, calibration.width)
                capture.set(cv2.CAP_PROP_FRAME_HEIGHT, calibration.height)
        if hasattr(capture, "isOpened") and not capture.isOpened():
            raise ValueError(f"cannot open the camera {device!r}")
        self.capture = capture

    def frame(self, tcp_pose: Sequence[float] | None = None):
        """One :class:`climb_core.types.CameraImage` (grabs twice: the first may be stale)."""
        from climb_core.types import CameraImage

        self.capture.grab()
        ok, bgr = self.capture.read()
        if not ok or bgr is None:
            raise ValueError("the camera returned no frame")
        rgb = bgr[:, :, ::-1].copy()
        c = self.calibration
        return CameraImage(self.name, rgb, c.camera_matrix, c.extrinsics(tcp_pose), c.distortion)

    def close(self) -> None:
        try:
            self.capture.release()
        except Exception:
            pass
