"""Tag detection and pose maths: OpenCV and numpy live here, not in the entry point module.

Conventions (the same for a simulated and a real camera):

* ``CameraImage.intrinsics`` is the OpenCV camera matrix ``K`` (pixel centres at
  integer coordinates, the top-left pixel's centre at ``(0, 0)``).
* ``CameraImage.extrinsics`` is the camera-to-world transform of the *OpenCV* camera
  frame: x right, y down, z forward (along the optical axis). An OpenGL camera (x right,
  y up, looking along -z) is turned into it by flipping its y and z axes;
  :func:`climb_apriltag.testing.camera_from_view` does that for PyBullet.
* A tag's own frame has its origin at the tag centre, x to the right of the tag image,
  y to the top of the tag image, z out of the tag (towards a camera that sees it). Its
  corners, as OpenCV's detector returns them (top-left, top-right, bottom-right,
  bottom-left of the tag image), are ``(-s/2, s/2)``, ``(s/2, s/2)``, ``(s/2, -s/2)``,
  ``(-s/2, -s/2)`` for a black square of side ``s``.
"""

from __future__ import annotations

import functools
import math
from typing import Any, NamedTuple, Sequence

import cv2
import numpy as np


class Detection(NamedTuple):
    """One tag seen in one image: its id and its 4 corners in pixels (4x2 float)."""

    tag_id: int
    corners: np.ndarray


class TagPose(NamedTuple):
    """A tag's pose in the camera frame and how well it explains the detected corners.

    ``method`` says which solver gave the pose kept: ``ippe-square``,
    ``ippe-square-alt`` (IPPE's second solution), ``iterative`` or ``iterative-seeded``.
    """

    rotation: np.ndarray  # 3x3, tag frame -> camera frame
    translation: np.ndarray  # (3,), tag centre in the camera frame, metres
    reprojection_px: float  # RMS distance between detected and reprojected corners
    method: str


@functools.lru_cache(maxsize=None)
def detector(refinement: str = "none") -> Any:
    """OpenCV's AprilTag 36h11 detector with corner refinement (cached)."""
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = {
        "none": cv2.aruco.CORNER_REFINE_NONE,
        "subpix": cv2.aruco.CORNER_REFINE_SUBPIX,
        "contour": cv2.aruco.CORNER_REFINE_CONTOUR,
        "apriltag": cv2.aruco.CORNER_REFINE_APRILTAG,
    }[refinement]
    params.cornerRefinementWinSize = 3
    params.cornerRefinementMaxIterations = 50
    params.cornerRefinementMinAccuracy = 0.01
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    return cv2.aruco.ArucoDetector(dictionary, params)


def to_gray(pixels: Any) -> np.ndarray:
    """An 8-bit grey image from HxWx3 (RGB), HxWx4 (RGBA) or HxW pixels."""
    img = np.asarray(pixels)
    if img.dtype != np.uint8:
        img = np.clip(img * (255.0 if img.dtype.kind == "f" and img.max() <= 1.0 else 1.0), 0, 255).astype(np.uint8)
    if img.ndim == 2:
        return np.ascontiguousarray(img)
    if img.ndim == 3 and img.shape[2] in (3, 4):
        return cv2.cvtColor(np.ascontiguousarray(img[:, :, :3]), cv2.COLOR_RGB2GRAY)
    raise ValueError(f"camera pixels should be HxWx3, HxWx4 or HxW, not shape {img.shape}")


#: AprilTag's own corner refinement puts pixel centres at (0.5, 0.5), OpenCV at (0, 0)
#: (AprilRobotics/apriltag#121); OpenCV's CORNER_REFINE_APRILTAG returns the former,
#: which is shifted back here. Measured on TinyRenderer images: +0.43 px in u and v.
APRILTAG_PIXEL_OFFSET = 0.5


#: The corner refinements :func:`detect` offers.
REFINEMENTS = ("edges", "apriltag", "subpix", "contour", "none")


def detect(pixels: Any, refinement: str = "edges") -> list[Detection]:
    """Every AprilTag 36h11 tag in the image, corners in OpenCV pixel coordinates.

    ``edges`` (the default) detects with OpenCV's contour pipeline and refines the
    corners with :func:`refine_edges`; the others are OpenCV's own refinements.
    OpenCV's ``apriltag`` refinement is as accurate but runs AprilTag's quad finder,
    which misses small tags whose edges lie along the pixel grid (seen face-on).
    """
    gray = to_gray(pixels)
    corners, ids, _rejected = detector("none" if refinement == "edges" else refinement).detectMarkers(gray)
    if ids is None:
        return []
    shift = APRILTAG_PIXEL_OFFSET if refinement == "apriltag" else 0.0
    out = []
    for i, c in zip(ids.ravel(), corners):
        c = np.asarray(c, dtype=np.float64).reshape(4, 2) - shift
        if refinement == "edges":
            c = refine_edges(gray, c)
        out.append(Detection(int(i), c))
    return out


def tag_object_points(size: float) -> np.ndarray:
    """The tag's corners in its own frame, in the detector's order (see the module doc)."""
    h = size / 2.0
    return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])


def reprojection_px(obj: np.ndarray, img: np.ndarray, rvec, tvec, K, dist) -> float:
    """RMS pixel distance between ``img`` and ``obj`` projected with the pose."""
    proj, _ = cv2.projectPoints(obj, np.asarray(rvec, float), np.asarray(tvec, float), K, dist)
    return float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img) ** 2, axis=1))))


def solve_tag_pose(corners: np.ndarray, size: float, K: np.ndarray, dist: np.ndarray | None = None) -> TagPose | None:
    """The tag's pose in the camera frame from its 4 corners.

    IPPE (``SOLVEPNP_IPPE_SQUARE``) is tried first and both of its solutions are
    kept as candidates: for a tag seen nearly face-on the two are close in
    reprojection error and IPPE can rank the wrong one first (or return a pose that
    reprojects poorly while reporting success). Every candidate is then refined with
    ``SOLVEPNP_ITERATIVE`` seeded from it, and an unseeded ``SOLVEPNP_ITERATIVE`` is
    added; the candidate with the lowest reprojection error wins. Candidates behind
    the camera are dropped. ``None`` when no solver gives a pose.
    """
    obj = tag_object_points(size)
    img = np.asarray(corners, dtype=np.float64).reshape(4, 2)
    dist = np.zeros(5) if dist is None or len(dist) == 0 else np.asarray(dist, dtype=np.float64)
    candidates: list[tuple[str, np.ndarray, np.ndarray]] = []
    try:
        n, rvecs, tvecs, _errs = cv2.solvePnPGeneric(obj, img, K, dist, flags=cv2.SOLVEPNP_IPPE_SQUARE)
        for k in range(int(n)):
            candidates.append(("ippe-square" if k == 0 else "ippe-square-alt", rvecs[k].reshape(3), tvecs[k].reshape(3)))
    except cv2.error:
        pass
    for name, rvec, tvec in list(candidates):
        try:
            ok, r, t = cv2.solvePnP(obj, img, K, dist, rvec.copy().reshape(3, 1), tvec.copy().reshape(3, 1),
                                    useExtrinsicGuess=True, flags=cv2.SOLVEPNP_ITERATIVE)
        except cv2.error:
            ok = False
        if ok:
            candidates.append((f"iterative-seeded({name})", r.reshape(3), t.reshape(3)))
    try:
        ok, r, t = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_ITERATIVE)
    except cv2.error:
        ok = False
    if ok:
        candidates.append(("iterative", r.reshape(3), t.reshape(3)))
    best: TagPose | None = None
    for name, rvec, tvec in candidates:
        if not (np.all(np.isfinite(rvec)) and np.all(np.isfinite(tvec))) or tvec[2] <= 0:
            continue
        R, _ = cv2.Rodrigues(rvec)
        if R[:, 2] @ tvec > 0:  # the tag faces away from the camera: its printed side is hidden
            continue
        err = reprojection_px(obj, img, rvec, tvec, K, dist)
        if best is None or err < best.reprojection_px - 1e-9:
            best = TagPose(R, np.asarray(tvec, dtype=np.float64), err, name)
    return best


# --------------------------------------------------------------------------- rotations


def rot_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def yaw_of(R: np.ndarray) -> float:
    """The yaw of the rotation about world z closest to ``R`` (radians)."""
    return math.atan2(R[1, 0] - R[0, 1], R[0, 0] + R[1, 1])


def quaternion_from_matrix(R: np.ndarray) -> list[float]:
    """``[qx, qy, qz, qw]`` (PyBullet's order) of a rotation matrix, with ``qw >= 0``."""
    R = np.asarray(R, dtype=np.float64)
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2]) * 2
        q = [0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s, (R[2, 1] - R[1, 2]) / s]
    elif R[1, 1] > R[2, 2]:
        s = math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2]) * 2
        q = [(R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s, (R[0, 2] - R[2, 0]) / s]
    else:
        s = math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1]) * 2
        q = [(R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s, (R[1, 0] - R[0, 1]) / s]
    q = np.asarray(q)
    q /= np.linalg.norm(q)
    if q[3] < 0:
        q = -q
    return [float(v) for v in q]


def matrix_from_quaternion(q: Sequence[float]) -> np.ndarray:
    """The rotation matrix of ``[qx, qy, qz, qw]``."""
    x, y, z, w = (float(v) for v in q)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def rotation_angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    """The angle of the rotation taking ``Rb`` to ``Ra``, in degrees."""
    c = (np.trace(Ra @ Rb.T) - 1.0) / 2.0
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


# --------------------------------------------------------------------------- flat tags


class FlatFit(NamedTuple):
    """A tag fitted as lying flat (normal along world +z) at the height where its
    back-projected square has the tag's size."""

    z: float  # height of the tag plane in the world
    yaw: float  # rotation of the tag's x axis about world z, radians
    reprojection_px: float  # RMS corner error of that flat pose
    centre_ray: np.ndarray  # world direction from the camera centre through the tag centre


def _normalised(points: np.ndarray, K: np.ndarray, dist: np.ndarray | None) -> np.ndarray:
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 1, 2)
    d = np.zeros(5) if dist is None or len(dist) == 0 else np.asarray(dist, dtype=np.float64)
    return cv2.undistortPoints(pts, K, d).reshape(-1, 2)


def image_centre(corners: np.ndarray) -> np.ndarray:
    """The image of the tag's centre: where the diagonals of its 4 corners cross
    (exact under perspective, unlike the mean of the corners)."""
    c = np.asarray(corners, dtype=np.float64).reshape(4, 2)
    h = lambda p: np.array([p[0], p[1], 1.0])  # noqa: E731
    x = np.cross(np.cross(h(c[0]), h(c[2])), np.cross(h(c[1]), h(c[3])))
    if abs(x[2]) < 1e-12:
        return c.mean(axis=0)
    return x[:2] / x[2]


def world_rays(points: np.ndarray, K: np.ndarray, dist, R_wc: np.ndarray) -> np.ndarray:
    """World directions of the rays through pixels (Nx3, not normalised)."""
    n = _normalised(points, K, dist)
    return np.column_stack([n, np.ones(len(n))]) @ R_wc.T


def project_world(points: np.ndarray, K: np.ndarray, dist, T_wc: np.ndarray) -> np.ndarray:
    """World points (Nx3) to pixels (Nx2) for a camera-to-world transform ``T_wc``."""
    T_cw = np.linalg.inv(T_wc)
    rvec, _ = cv2.Rodrigues(T_cw[:3, :3])
    d = np.zeros(5) if dist is None or len(dist) == 0 else np.asarray(dist, dtype=np.float64)
    uv, _ = cv2.projectPoints(np.asarray(points, dtype=np.float64).reshape(-1, 3), rvec, T_cw[:3, 3], K, d)
    return uv.reshape(-1, 2)


def fit_flat(corners: np.ndarray, size: float, K: np.ndarray, dist, T_wc: np.ndarray) -> FlatFit | None:
    """Fit the tag as lying flat, facing up: intersect the corner rays with a horizontal
    plane, fit a square to the 4 points (rotation and scale, least squares), and move
    the plane along the rays (which scales the points about the camera centre) until
    the square has the tag's size. ``None`` when the camera does not look down on the
    tag or the corners cannot be an upward-facing square (mirrored)."""
    R_wc, c = T_wc[:3, :3], T_wc[:3, 3]
    rays = world_rays(corners, K, dist, R_wc)
    if np.any(rays[:, 2] >= -1e-9):
        return None
    z0 = c[2] - 1.0  # any plane below the camera
    P = c[:2] + rays[:, :2] * ((z0 - c[2]) / rays[:, 2])[:, None]
    m = tag_object_points(1.0)[:, :2]  # unit square
    Pc = P - P.mean(axis=0)
    # Similarity fit P ~ s R(yaw) m: with complex numbers, s e^{i yaw} = <m, P> / <m, m>.
    mz = m[:, 0] + 1j * m[:, 1]
    pz = Pc[:, 0] + 1j * Pc[:, 1]
    a = np.vdot(mz, pz) / np.vdot(mz, mz)
    # A mirrored square (the tag seen from below) fits its conjugate better.
    b = np.vdot(np.conj(mz), pz) / np.vdot(mz, mz)
    if abs(a) <= abs(b) or abs(a) < 1e-12:
        return None
    scale0, yaw = float(abs(a)), float(np.angle(a))
    # The side of the square at plane z0 is scale0 (the unit square's side scales to it).
    z = c[2] - (c[2] - z0) * size / scale0
    centre_ray = world_rays(image_centre(corners)[None, :], K, dist, R_wc)[0]
    centre = c + centre_ray * ((z - c[2]) / centre_ray[2])
    err = tag_reprojection_px(rot_z(yaw), centre, size, corners, K, dist, T_wc)
    return FlatFit(float(z), yaw, err, centre_ray)


def point_on_ray_at_height(origin: np.ndarray, ray: np.ndarray, z: float) -> np.ndarray:
    """Where the ray from ``origin`` along ``ray`` reaches height ``z``."""
    return origin + ray * ((z - origin[2]) / ray[2])


def tag_reprojection_px(R_wt: np.ndarray, p_wt: np.ndarray, size: float, corners: np.ndarray, K: np.ndarray,
                        dist, T_wc: np.ndarray) -> float:
    """RMS corner error, in pixels, of a tag pose given in the world frame."""
    world = p_wt + tag_object_points(size) @ np.asarray(R_wt).T
    diff = project_world(world, K, dist, T_wc) - np.asarray(corners, dtype=np.float64).reshape(4, 2)
    return float(np.sqrt(np.mean(np.sum(diff ** 2, axis=1))))


# --------------------------------------------------------------------------- edge refinement


def refine_edges(gray: np.ndarray, corners: np.ndarray, iterations: int = 3) -> np.ndarray:
    """Corners refined by fitting a line to each side of the tag's black square.

    Along each side, away from the corners, the grey level is sampled across the
    edge (bilinear, within half a bit of the edge, so neither the data bits inside
    nor the far side of the white border are reached); each profile's edge is the
    centroid of its gradient; a line is fitted to those points and adjacent lines are
    intersected. A corner that would move more than 2 px, or a side with too few
    edge points, keeps the detector's corner. Pixel centres are at integers (OpenCV).
    """
    img = gray.astype(np.float32)
    c = np.asarray(corners, dtype=np.float64).reshape(4, 2).copy()
    start = c.copy()
    for _ in range(iterations):
        lines = []
        for i in range(4):
            a, b = c[i], c[(i + 1) % 4]
            side = np.linalg.norm(b - a)
            if side < 8:
                return start
            d = (b - a) / side
            n = np.array([-d[1], d[0]])
            half = max(0.75, min(4.0, 0.45 * side / 8.0))  # half a bit of an 8-bit square
            offs = np.arange(-half - 1.0, half + 1.0 + 1e-9, 0.25)
            ts = np.linspace(0.15, 0.85, max(6, int(side * 0.7)))
            pts = a + np.outer(ts, b - a)
            xs = (pts[:, None, 0] + offs[None, :] * n[0]).astype(np.float32)
            ys = (pts[:, None, 1] + offs[None, :] * n[1]).astype(np.float32)
            prof = cv2.remap(img, xs, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).astype(np.float64)
            grad = np.abs(np.diff(prof, axis=1))
            mid = (offs[:-1] + offs[1:]) / 2.0
            keep = np.abs(mid) <= half
            grad, mid = grad[:, keep], mid[keep]
            weight = grad.sum(axis=1)
            good = weight > 1e-6
            if good.sum() < 3:
                lines.append(None)
                continue
            shift = (grad[good] @ mid) / weight[good]
            edge = pts[good] + shift[:, None] * n
            centre = edge.mean(axis=0)
            _, _, vt = np.linalg.svd(edge - centre)
            lines.append((centre, vt[0]))
        new = c.copy()
        for i in range(4):
            l1, l2 = lines[(i - 1) % 4], lines[i]  # the sides meeting at corner i
            if l1 is None or l2 is None:
                continue
            (p1, d1), (p2, d2) = l1, l2
            A = np.column_stack([d1, -d2])
            if abs(np.linalg.det(A)) < 1e-9:
                continue
            s, _ = np.linalg.solve(A, p2 - p1)
            new[i] = p1 + s * d1
        c = new
    moved = np.linalg.norm(c - start, axis=1) > 2.0
    c[moved] = start[moved]
    return c
