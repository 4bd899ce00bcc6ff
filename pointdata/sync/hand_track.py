"""The hand in the image over time: the MoCap hand points projected through the calibration.

The fingertip and a point :data:`HAND_BACK_M` back along the finger axis are projected at every MoCap
sample (camera body -> optical frame from ``optical_in_camera_body``, intrinsics with distortion), and
interpolated at any time; the camera's rotation gives the background's image motion between two times.
"""

from __future__ import annotations

import cv2
import numpy as np

from ..geometry import Poses, body_points_in_optical, optical_in_world
from ..session import Session
from ..sources.base import PoseTrack
from .interpolation import interpolate

HAND_BACK_M = 0.10  # second hand point: this far back from the fingertip along -finger_axis


class HandTrack:
    """The hand points projected into the image at every MoCap sample; interpolated at any time."""

    def __init__(self, session: Session, camera: PoseTrack, finger: PoseTrack):
        cal = session.calibration
        axis = np.asarray(cal.finger_axis, float)
        axis = axis / np.linalg.norm(axis)
        tip = np.asarray(cal.fingertip_offset_m, float)
        pts = np.stack([tip, tip - HAND_BACK_M * axis])
        c = session.camera
        self.fx = float(c.fx)
        t = finger.t_ns
        cam = interpolate(camera, t, session.sync.max_gap_s)
        fin = interpolate(finger, t, session.sync.max_gap_s)
        ok = cam.ok & fin.ok
        uv = np.full((len(t), 2, 2), np.nan)
        z = np.full(len(t), np.nan)
        self.r_ow = np.full((len(t), 3, 3), np.nan)  # optical -> world rotation per sample (ego-motion)
        if ok.any():
            ow = optical_in_world(Poses(cam.poses.t[ok], cam.poses.q[ok]), cal.optical_in_camera_body)  # the one frame chain
            p = body_points_in_optical(ow, Poses(fin.poses.t[ok], fin.poses.q[ok]), pts)  # (n, 2, 3)
            front = (p[..., 2] > 0.1).all(axis=1)
            safe = p.copy()
            safe[..., 2] = np.maximum(p[..., 2], 0.1)
            k = c.matrix
            px, _ = cv2.projectPoints(safe.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), k, np.array(c.distortion, float))
            px = px.reshape(-1, 2, 2)
            px[~front] = np.nan
            far = np.abs(px) > 4 * max(c.width, c.height)  # far outside the image: no use, and distortion blows up
            px[far.any(axis=2)] = np.nan
            uv[ok] = px
            z[ok] = np.where(front, p[:, 0, 2], np.nan)
            self.r_ow[ok] = ow.rotation.as_matrix()
        self.k = c.matrix
        self.t = t.astype(np.float64)
        self.uv = uv
        self.z = z
        self.valid = np.isfinite(uv).all(axis=(1, 2)) & np.isfinite(z)
        self.max_gap_ns = session.sync.max_gap_s * 1e9
        self.width, self.height = c.width, c.height

    def homography(self, t_from: float, t_to: float, scale: float) -> np.ndarray | None:
        """The image motion of the far background between two MoCap times (camera rotation only), as a
        homography in working pixels; None when the camera did not turn noticeably or a pose is missing."""
        i, j = (int(np.clip(np.searchsorted(self.t, v), 0, len(self.t) - 1)) for v in (t_from, t_to))
        ra, rb = self.r_ow[i], self.r_ow[j]
        if not (np.isfinite(ra).all() and np.isfinite(rb).all()):
            return None
        rel = rb.T @ ra  # a point's direction in frame a -> in frame b
        if np.degrees(np.arccos(np.clip((np.trace(rel) - 1) / 2, -1, 1))) < 0.02:
            return None
        s = np.diag([scale, scale, 1.0])
        s[0, 2] = s[1, 2] = 0.5 * scale - 0.5
        k = s @ self.k
        return k @ rel @ np.linalg.inv(k)

    def at(self, t_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Times (any shape, ns, float ok) -> pixels (..., 2, 2) and depth (...); NaN where no pose."""
        t = np.asarray(t_ns, np.float64)
        flat = t.reshape(-1)
        i = np.clip(np.searchsorted(self.t, flat, side="right") - 1, 0, len(self.t) - 2)
        a = np.clip((flat - self.t[i]) / np.maximum(self.t[i + 1] - self.t[i], 1), 0, 1)
        ok = (flat >= self.t[0]) & (flat <= self.t[-1]) & self.valid[i] & self.valid[i + 1] & (
            self.t[i + 1] - self.t[i] <= self.max_gap_ns + 1)
        uv = self.uv[i] + (self.uv[i + 1] - self.uv[i]) * a[:, None, None]
        z = self.z[i] + (self.z[i + 1] - self.z[i]) * a
        uv[~ok] = np.nan
        z[~ok] = np.nan
        return uv.reshape(*t.shape, 2, 2), z.reshape(t.shape)
