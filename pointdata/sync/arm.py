"""The "arm" evidence for :mod:`pointdata.sync.estimate`: image change against a drawn arm.

For a candidate shift ``s`` the MoCap finger is taken at the exposure times ``t_stamp - s`` of a
frame and of the frame before; the segment from the fingertip :data:`ARM_LENGTH_M` back along the
finger axis (where an extended pointing arm lies) is projected and drawn as anti-aliased capsules of
radius :data:`ARM_RADIUS_M`. Their difference predicts which pixels changed; the thresholded frame
difference says which did; the Pearson sums of the two, pooled over the pixels near the arm, are kept
per (time block, candidate), so that a block bootstrap can test the peak. This assumes an arm shape
(a straight, extended arm of about that width): on its own it can be confidently wrong on other arms
(issue 12), so the estimator uses it only behind its bootstrap gate, after the shape-free hand method.
"""

from __future__ import annotations

from typing import Callable, Iterable

import cv2
import numpy as np

from ..geometry import Poses, body_points_in_optical, optical_in_world
from ..session import Session
from ..sources.base import Frame, PoseTrack
from .interpolation import interpolate

ARM_LENGTH_M = 0.5
ARM_RADIUS_M = 0.045
DIFF_THRESHOLD = 30  # a pixel changed when its summed |B-G-R difference| exceeds this (0..765)


class ArmGeometry:
    """Projects the arm segment of the MoCap finger into the image at MoCap times."""

    def __init__(self, session: Session, camera: PoseTrack, finger: PoseTrack):
        self.camera, self.finger = camera, finger
        cal = session.calibration
        self.oic = cal.optical_in_camera_body
        axis = np.asarray(cal.finger_axis, float)
        tip = np.asarray(cal.fingertip_offset_m, float)
        self.pts = np.stack([tip, tip - ARM_LENGTH_M * axis])
        c = session.camera
        self.k = np.array([[c.fx, 0, c.cx], [0, c.fy, c.cy], [0, 0, 1.0]])
        self.dist = np.array(c.distortion, float)
        self.max_gap_s = session.sync.max_gap_s

    def project(self, t_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = len(t_ns)
        cam = interpolate(self.camera, t_ns, self.max_gap_s)
        fin = interpolate(self.finger, t_ns, self.max_gap_s)
        ok = cam.ok & fin.ok
        uv = np.full((n, len(self.pts), 2), np.nan)
        z = np.full((n, len(self.pts)), np.nan)
        if not ok.any():
            return uv, z
        ow = optical_in_world(Poses(cam.poses.t[ok], cam.poses.q[ok]), self.oic)  # the one frame chain
        p_opt = body_points_in_optical(ow, Poses(fin.poses.t[ok], fin.poses.q[ok]), self.pts)
        depth = p_opt[..., 2]
        front = depth > 0.1
        safe = p_opt.copy()
        safe[..., 2] = np.maximum(depth, 0.1)
        px, _ = cv2.projectPoints(safe.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), self.k, self.dist)
        px = px.reshape(-1, len(self.pts), 2)
        bad = ~front.all(axis=1)
        px[bad] = np.nan
        uv[ok] = px
        z[ok] = np.where(bad[:, None], np.nan, depth)
        return uv, z


def arm_pass(frames: Iterable[Frame], geo: ArmGeometry, shifts: np.ndarray, block_of: Callable[[int], int],
             n_blocks: int, keep: Callable[[int], bool], slope: float = 0.0, t_ref_ns: int = 0) -> np.ndarray:
    """One streaming pass: Pearson sums (n, sp, so, spp, soo, spo) per (block, candidate), shape (B, S, 6).

    A candidate ``s`` means the shift ``s + slope * (t_stamp - t_ref_ns)``."""
    a = np.zeros((n_blocks, len(shifts), 6))
    prev: np.ndarray | None = None
    prev_t: int | None = None
    sh = np.round(np.asarray(shifts) * 1e9).astype(np.int64)
    for frame in frames:
        t = int(frame.t_ns)
        if not keep(t):
            prev = None
            continue
        img = frame.decode()
        img = (cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if img.ndim == 2 else img[..., :3]).astype(np.int16)
        if prev is None or prev.shape != img.shape or prev_t is None:
            prev, prev_t = img, t
            continue
        changed = (np.abs(img - prev).sum(axis=2) > DIFF_THRESHOLD).astype(np.float32)
        h, w = changed.shape
        d_now, d_prev = int(round(slope * (t - t_ref_ns))), int(round(slope * (prev_t - t_ref_ns)))
        uv, z = geo.project(np.concatenate([t - sh - d_now, prev_t - sh - d_prev]))
        m = len(sh)
        a_uv, b_uv, a_z = uv[:m], uv[m:], z[:m]
        bi = block_of(t)
        ok = np.isfinite(a_uv).all(axis=(1, 2)) & np.isfinite(b_uv).all(axis=(1, 2))
        if ok.any():
            rad = max(1.0, ARM_RADIUS_M * geo.k[0, 0] / float(np.nanmedian(a_z[ok])))
            thick = max(1, int(round(2 * rad)))
            for j in np.flatnonzero(ok):
                seg = np.concatenate([a_uv[j], b_uv[j]])
                x0 = int(max(0, np.floor(seg[:, 0].min() - rad - 4)))
                x1 = int(min(w, np.ceil(seg[:, 0].max() + rad + 4)))
                y0 = int(max(0, np.floor(seg[:, 1].min() - rad - 4)))
                y1 = int(min(h, np.ceil(seg[:, 1].max() + rad + 4)))
                if x1 <= x0 or y1 <= y0:
                    continue
                shape = (y1 - y0, x1 - x0)
                fixed = np.round((seg - (x0, y0)) * 16).astype(np.int64)
                m1, m2, roi = np.zeros(shape, np.uint8), np.zeros(shape, np.uint8), np.zeros(shape, np.uint8)
                for mask, (p, q), t_ in ((m1, fixed[:2], thick), (m2, fixed[2:], thick), (roi, fixed[:2], thick + 4),
                                         (roi, fixed[2:], thick + 4)):
                    cv2.line(mask, (int(p[0]), int(p[1])), (int(q[0]), int(q[1])), 255, t_, cv2.LINE_AA, 4)
                sel = roi > 0
                pred = np.abs(m1.astype(np.float32) - m2)[sel] / 255.0
                obs = changed[y0:y1, x0:x1][sel]
                so = float(obs.sum())
                a[bi, j] += (pred.size, pred.sum(), so, float((pred * pred).sum()), so, float((pred * obs).sum()))
        prev, prev_t = img, t
    return a
