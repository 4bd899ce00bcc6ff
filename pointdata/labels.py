"""Labels for a batch of frames: sync (interpolation) + geometry (the pointing label).

The one place where a session's constants meet the poses; ingest and synth truth checks call it.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .geometry import Poses, label_from_poses, to_optical
from .session import Session
from .sources.base import PoseTrack
from .sync import interpolate

# The paper's training ranges (CONVENTIONS.md): outside them a sample is flagged, not dropped.
YAW_RANGE_DEG = (-125.0, 125.0)
DISTANCE_RANGE_M = (0.5, 5.0)


@dataclass(frozen=True)
class FrameLabels:
    """Per-frame label columns for N frames (NaN where ``label_ok`` is False)."""

    exposure_t_ns: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    z_m: np.ndarray
    yaw_deg: np.ndarray
    pitch_deg: np.ndarray
    distance_m: np.ndarray
    label_ok: np.ndarray
    label_issue: np.ndarray  # object: None where ok
    gap_s: np.ndarray  # the larger spacing of the MoCap samples used (camera body, finger body)
    u_px: np.ndarray  # fingertip projected into the recorded image (with distortion)
    v_px: np.ndarray
    in_view: np.ndarray
    in_range: np.ndarray

    def columns(self) -> dict[str, np.ndarray]:
        return dict(self.__dict__)


def label_frames(session: Session, camera: PoseTrack, finger: PoseTrack, stamps_ns: np.ndarray) -> FrameLabels:
    """Label frames stamped ``stamps_ns`` (camera clock) from the two bodies' tracks."""
    t = session.sync.exposure_ns(stamps_ns)
    cam = interpolate(camera, t, session.sync.max_gap_s)
    fin = interpolate(finger, t, session.sync.max_gap_s)
    ok = cam.ok & fin.ok
    n = len(t)
    issue = np.full(n, None, dtype=object)
    for i in np.flatnonzero(~ok):
        parts = [f"{body} {iv.issue[i]}" for body, iv in (("camera", cam), ("finger", fin)) if not iv.ok[i]]
        issue[i] = "; ".join(parts)

    cal = session.calibration
    oic = cal.optical_in_camera_body
    x = np.full((n, 5), np.nan)
    p_opt = np.full((n, 3), np.nan)
    if ok.any():
        lab = label_from_poses(
            Poses(cam.poses.t[ok], cam.poses.q[ok]),
            Poses(fin.poses.t[ok], fin.poses.q[ok]),
            Poses(np.array([oic.translation_m]), np.array([oic.rotation_xyzw])),
            np.array(cal.fingertip_offset_m),
            np.array(cal.finger_axis),
        )
        x[ok] = np.column_stack([lab.p, lab.yaw_deg, lab.pitch_deg])
        p_opt[ok] = to_optical(lab.p)

    c = session.camera
    uv = np.full((n, 2), np.nan)
    front = ok & (p_opt[:, 2] > 1e-6)
    if front.any():
        pts, _ = cv2.projectPoints(p_opt[front].reshape(-1, 1, 3), np.zeros(3), np.zeros(3), c.matrix, np.array(c.distortion))
        uv[front] = pts.reshape(-1, 2)
    in_view = front & (uv[:, 0] >= -0.5) & (uv[:, 0] <= c.width - 0.5) & (uv[:, 1] >= -0.5) & (uv[:, 1] <= c.height - 0.5)
    dist = np.linalg.norm(x[:, :3], axis=1)
    in_range = (
        ok
        & (x[:, 3] >= YAW_RANGE_DEG[0])
        & (x[:, 3] <= YAW_RANGE_DEG[1])
        & (dist >= DISTANCE_RANGE_M[0])
        & (dist <= DISTANCE_RANGE_M[1])
    )
    return FrameLabels(
        exposure_t_ns=t,
        x_m=x[:, 0],
        y_m=x[:, 1],
        z_m=x[:, 2],
        yaw_deg=x[:, 3],
        pitch_deg=x[:, 4],
        distance_m=dist,
        label_ok=ok,
        label_issue=issue,
        gap_s=np.fmax(cam.gap_s, fin.gap_s),
        u_px=uv[:, 0],
        v_px=uv[:, 1],
        in_view=in_view,
        in_range=in_range,
    )
