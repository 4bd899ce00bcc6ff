"""Frames, the pointing label, and the paper's floor target and pointing error.

Conventions (docs/CONVENTIONS.md, pinned by tests/test_geometry.py ``test_convention_*``):

- Quaternions are ``x, y, z, w`` (scipy's order).
- ``A_in_B`` maps coordinates in A to coordinates in B: ``p_B = T_A_in_B @ p_A``.
- ``optical``: OpenCV (x right, y down, z forward). ``camera`` (the paper's O_c): x forward,
  y left, z up; ``to_camera(x, y, z) = (z, -x, -y)``.
- ``yaw = atan2(d_y, d_x)`` in (-180, 180], ``pitch = asin(-d_z)``, positive = pointing down.

All functions are vectorised over a leading axis N (shapes in the docstrings).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

# optical -> camera as a rotation matrix: rows are the camera axes in optical coordinates.
R_OPTICAL_TO_CAMERA = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


@dataclass(frozen=True)
class Poses:
    """Rigid poses ``body_in_world`` at N instants. ``t``: (N, 3) metres, ``q``: (N, 4) xyzw.

    ``r``: the same rotations as a scipy Rotation where the maker already has them (so that a chain of
    poses is not rounded through quaternions at every step); None: made from ``q``.
    """

    t: np.ndarray
    q: np.ndarray
    r: Rotation | None = field(default=None, compare=False, repr=False)

    @property
    def rotation(self) -> Rotation:
        return self.r if self.r is not None else Rotation.from_quat(self.q)

    @classmethod
    def of(cls, pose) -> Poses:
        """One pose with ``translation_m`` and ``rotation_xyzw`` (a session's RigidTransform) as Poses of 1."""
        return cls(np.array([pose.translation_m], dtype=float), np.array([pose.rotation_xyzw], dtype=float))


def optical_in_world(camera_body_in_world, optical_in_camera_body):
    """The camera's optical frame in the world: ``T_optical_in_world = T_camera_body_in_world @
    optical_in_camera_body`` (docs/CONVENTIONS.md "The pointing label"), the one frame chain of the rig.

    ``camera_body_in_world``: :class:`Poses` (N); ``optical_in_camera_body``: :class:`Poses` of 1 or N, or a
    pose with ``translation_m`` / ``rotation_xyzw`` (the session's RigidTransform) -> :class:`Poses` (N).
    Or both as (…, 4, 4) homogeneous matrices -> (…, 4, 4) (the calibration's form; "world" is then
    whatever frame the camera body's pose is given in, e.g. the board body).
    """
    if isinstance(camera_body_in_world, np.ndarray):
        return camera_body_in_world @ np.asarray(optical_in_camera_body, dtype=float)
    oc = optical_in_camera_body if isinstance(optical_in_camera_body, Poses) else Poses.of(optical_in_camera_body)
    r_cb = camera_body_in_world.rotation
    r_ow = r_cb * oc.rotation
    t_oc = np.asarray(oc.t, dtype=float).reshape(-1, 3)
    t_ow = np.asarray(camera_body_in_world.t, dtype=float) + r_cb.apply(t_oc[0] if len(t_oc) == 1 else t_oc)
    return Poses(t_ow, r_ow.as_quat(), r_ow)


def body_points_in_optical(optical_in_world_: Poses, body_in_world: Poses, points_body: np.ndarray) -> np.ndarray:
    """(K, 3) points fixed on a rigid body (its frame, e.g. the fingertip) -> (N, K, 3) in the optical frame,
    for N poses of the optical frame (:func:`optical_in_world`) and of the body in the world."""
    r_wo, t_ow = optical_in_world_.rotation.inv(), optical_in_world_.t
    r_bw = body_in_world.rotation
    return np.stack([r_wo.apply(body_in_world.t + r_bw.apply(q) - t_ow) for q in points_body], axis=1)


def to_camera(v_optical: np.ndarray) -> np.ndarray:
    """(…, 3) optical-frame vectors -> camera-frame vectors: (x, y, z) -> (z, -x, -y)."""
    v = np.asarray(v_optical, dtype=float)
    return np.stack([v[..., 2], -v[..., 0], -v[..., 1]], axis=-1)


def to_optical(v_camera: np.ndarray) -> np.ndarray:
    """Inverse of :func:`to_camera`: camera (x fwd, y left, z up) -> optical (x right, y down, z fwd)."""
    v = np.asarray(v_camera, dtype=float)
    return np.stack([-v[..., 1], -v[..., 2], v[..., 0]], axis=-1)


def yaw_pitch_from_direction(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(…, 3) camera-frame directions (any length) -> (yaw_deg, pitch_deg).

    Convention: yaw = atan2(d_y, d_x) in (-180, 180]; pitch = asin(-d_z), positive = down.
    Pitch is computed as atan2(-d_z, hypot(d_x, d_y)), the same angle without asin's loss of
    precision near +-90 deg (asin(1 - e) is off by ~sqrt(e), 1e-8 deg at the pole).
    """
    d = np.asarray(d, dtype=float)
    n = np.linalg.norm(d, axis=-1, keepdims=True)
    u = d / n
    yaw = np.degrees(np.arctan2(u[..., 1], u[..., 0]))
    yaw = np.where(yaw <= -180.0, yaw + 360.0, yaw)  # atan2 gives -180 for (-1, -0.0): map into (-180, 180]
    pitch = np.degrees(np.arctan2(-u[..., 2], np.hypot(u[..., 0], u[..., 1])))
    return yaw, pitch


def direction_from_yaw_pitch(yaw_deg: np.ndarray, pitch_deg: np.ndarray) -> np.ndarray:
    """The paper's inverse: d = (cos yaw cos pitch, sin yaw cos pitch, -sin pitch), unit, camera frame."""
    yaw = np.radians(np.asarray(yaw_deg, dtype=float))
    pitch = np.radians(np.asarray(pitch_deg, dtype=float))
    return np.stack([np.cos(yaw) * np.cos(pitch), np.sin(yaw) * np.cos(pitch), -np.sin(pitch)], axis=-1)


@dataclass(frozen=True)
class Labels:
    """Pointing labels in the camera frame for N frames."""

    p: np.ndarray  # (N, 3) fingertip, metres
    d: np.ndarray  # (N, 3) unit pointing direction
    yaw_deg: np.ndarray  # (N,)
    pitch_deg: np.ndarray  # (N,)

    @property
    def distance_m(self) -> np.ndarray:
        return np.linalg.norm(self.p, axis=-1)


def label_from_poses(
    camera_body_in_world: Poses,
    finger_body_in_world: Poses,
    optical_in_camera_body: Poses,
    fingertip_offset_m: np.ndarray,
    finger_axis: np.ndarray,
) -> Labels:
    """The pointing label v = (x, y, z, pitch, yaw) from interpolated rigid-body poses.

    Shapes: the two body poses (N, ·); ``optical_in_camera_body`` a single pose ((1, 3), (1, 4));
    ``fingertip_offset_m``, ``finger_axis``: (3,) in the finger body frame (axis need not be unit).
    Convention: exactly docs/CONVENTIONS.md "The pointing label".
    """
    ow = optical_in_world(camera_body_in_world, optical_in_camera_body)
    r_ow, t_ow = ow.rotation, ow.t
    r_fw = finger_body_in_world.rotation
    tip_world = finger_body_in_world.t + r_fw.apply(np.asarray(fingertip_offset_m, dtype=float))
    r_wo = r_ow.inv()
    p_optical = r_wo.apply(tip_world - t_ow)
    axis = np.asarray(finger_axis, dtype=float)
    d_optical = r_wo.apply(r_fw.apply(axis / np.linalg.norm(axis)))
    p = to_camera(p_optical)
    d = to_camera(d_optical)
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    yaw, pitch = yaw_pitch_from_direction(d)
    return Labels(p=p, d=d, yaw_deg=yaw, pitch_deg=pitch)


def floor_target(
    p_c: np.ndarray,
    yaw_deg: np.ndarray,
    pitch_deg: np.ndarray,
    robot_height_m: float,
    camera_in_robot: np.ndarray | None = None,
) -> np.ndarray:
    """The paper's pointed floor target g (eqs. distance, target_g), in the robot frame O_r.

    ``p_c``: (…, 3) fingertip in the camera frame; ``camera_in_robot``: 4x4 A_rc (camera -> robot),
    identity when None. Positions map through A_rc, the direction through its rotation only (a
    direction has no translation). d = -(p_z + H) / x_hat_z, g = p + x_hat d. Where the finger does
    not point down (x_hat_z >= 0) the ray never meets the floor: g is NaN.
    """
    a = np.eye(4) if camera_in_robot is None else np.asarray(camera_in_robot, dtype=float)
    p_c = np.asarray(p_c, dtype=float)
    x_c = direction_from_yaw_pitch(yaw_deg, pitch_deg)
    p_r = p_c @ a[:3, :3].T + a[:3, 3]
    x_r = x_c @ a[:3, :3].T
    xz = x_r[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.where(xz < 0, -(p_r[..., 2] + robot_height_m) / xz, np.nan)
    return p_r + x_r * d[..., None]


def pointing_error(g: np.ndarray, p: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Distance from target g to the line through p along v: e = |(g - p) x v| / |v|. Shapes (…, 3)."""
    g, p, v = (np.asarray(a, dtype=float) for a in (g, p, v))
    return np.linalg.norm(np.cross(g - p, v), axis=-1) / np.linalg.norm(v, axis=-1)


def angle_between_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle in degrees between (…, 3) vectors, robust near 0 and 180."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1)))


def project_optical(p_optical: np.ndarray, fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """Pinhole projection (no distortion) of (N, 3) optical-frame points -> (N, 2) pixels (u, v).

    Convention: pixel centres at integer coordinates (OpenCV). Points with z <= 0 give NaN.
    """
    p = np.asarray(p_optical, dtype=float)
    z = np.where(p[..., 2] > 1e-9, p[..., 2], np.nan)
    return np.stack([fx * p[..., 0] / z + cx, fy * p[..., 1] / z + cy], axis=-1)


def project_points(p_optical: np.ndarray, camera_matrix: np.ndarray, distortion=()) -> np.ndarray:
    """(N, 3) optical-frame points -> (N, 2) pixels through the OpenCV camera model (3x3 matrix,
    distortion k1 k2 p1 p2 k3 ... or empty). Convention: pixel centres at integers. Points that are
    not finite or not in front of the camera (z <= 1e-6) give NaN."""
    import cv2

    p = np.asarray(p_optical, dtype=float).reshape(-1, 3)
    uv = np.full((len(p), 2), np.nan)
    front = np.isfinite(p).all(axis=1) & (p[:, 2] > 1e-6)
    if front.any():
        pts, _ = cv2.projectPoints(p[front].reshape(-1, 1, 3), np.zeros(3), np.zeros(3),
                                   np.asarray(camera_matrix, dtype=float), np.asarray(distortion, dtype=float))
        uv[front] = pts.reshape(-1, 2)
    return uv


def scale_intrinsics(fx: float, fy: float, cx: float, cy: float, src_wh: tuple[int, int], dst_wh: tuple[int, int]):
    """Intrinsics after resizing an image from ``src_wh`` to ``dst_wh`` (width, height).

    Convention: pixel centres at integers, so a pixel edge maps to a pixel edge:
    u' = (u + 0.5) * s - 0.5 (what cv2.resize does). Returns (fx, fy, cx, cy).
    """
    sx = dst_wh[0] / src_wh[0]
    sy = dst_wh[1] / src_wh[1]
    return fx * sx, fy * sy, (cx + 0.5) * sx - 0.5, (cy + 0.5) * sy - 0.5
