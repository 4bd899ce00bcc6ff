"""The "arm" evidence for :mod:`pointdata.sync.estimate`: image change against a drawn arm.

For a candidate shift ``s`` the MoCap finger is taken at the exposure times ``t_stamp - s`` of a
frame and of the frame before; the segment from the fingertip :data:`ARM_LENGTH_M` back along the
finger axis (where an extended pointing arm lies) is projected and drawn as anti-aliased capsules of one
radius (each of ``radii_m``: the estimator tries ``gates.ARM_RADII_M``). Their difference predicts which pixels changed; the thresholded frame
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
from .gates import ARM_RADII_M
from .interpolation import interpolate

ARM_LENGTH_M = 0.5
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


def pair_sums(changed: np.ndarray, seg: np.ndarray, rad: float) -> np.ndarray:
    """The Pearson sums (n, sp, so, spp, soo, spo) of one frame pair, shape (k, 6), for ``k`` candidates.

    ``changed``: the pair's thresholded frame difference, uint8 0/255; ``seg``: (k, 4, 2) the arm's end points in
    pixels at each candidate, the frame's two then the frame before's. Per candidate the two capsules (width
    ``2 rad``) are drawn anti-aliased in a box around them; the prediction is their absolute difference / 255, the
    observation the changed pixels, both over the pixels of the two capsules widened by 2 px each side (the ROI)."""
    h, w = changed.shape
    thick = max(1, int(round(2 * rad)))
    out = np.zeros((len(seg), 6))
    x0 = np.maximum(0, np.floor(seg[..., 0].min(axis=1) - rad - 4)).astype(np.int64)
    x1 = np.minimum(w, np.ceil(seg[..., 0].max(axis=1) + rad + 4)).astype(np.int64)
    y0 = np.maximum(0, np.floor(seg[..., 1].min(axis=1) - rad - 4)).astype(np.int64)
    y1 = np.minimum(h, np.ceil(seg[..., 1].max(axis=1) + rad + 4)).astype(np.int64)
    fixed = np.round((seg - np.stack([x0, y0], axis=1)[:, None, :]) * 16).astype(np.int64).tolist()  # 4 bits
    for k, (X0, X1, Y0, Y1) in enumerate(zip(x0.tolist(), x1.tolist(), y0.tolist(), y1.tolist())):
        if X1 <= X0 or Y1 <= Y0:
            continue
        p, shape = fixed[k], (Y1 - Y0, X1 - X0)
        m1, m2, roi = np.zeros(shape, np.uint8), np.zeros(shape, np.uint8), np.zeros(shape, np.uint8)
        cv2.line(m1, p[0], p[1], 255, thick, cv2.LINE_AA, 4)
        cv2.line(m2, p[2], p[3], 255, thick, cv2.LINE_AA, 4)
        cv2.line(roi, p[0], p[1], 255, thick + 4, cv2.LINE_AA, 4)
        cv2.line(roi, p[2], p[3], 255, thick + 4, cv2.LINE_AA, 4)
        d = cv2.absdiff(m1, m2)  # the prediction x 255; zero outside the ROI (the capsules lie inside it)
        obs = cv2.bitwise_and(changed[Y0:Y1, X0:X1], cv2.threshold(roi, 0, 255, cv2.THRESH_BINARY)[1])
        so = cv2.countNonZero(obs)
        out[k] = (cv2.countNonZero(roi), cv2.sumElems(d)[0] / 255.0, so, cv2.norm(d, cv2.NORM_L2SQR) / 65025.0, so,
                  cv2.sumElems(cv2.bitwise_and(d, obs))[0] / 255.0)
    return out


def changed_pixels(img: np.ndarray, prev: np.ndarray) -> np.ndarray:
    """uint8 0/255: where the summed |B-G-R difference| of two uint8 images exceeds :data:`DIFF_THRESHOLD`."""
    d = cv2.absdiff(img, prev)
    total = d.reshape(d.shape[0], d.shape[1], -1).sum(axis=2, dtype=np.uint16)  # any number of channels
    return (total > DIFF_THRESHOLD).view(np.uint8) * np.uint8(255)


def arm_pass(frames: Iterable[Frame], geo: ArmGeometry, shifts: np.ndarray, block_of: Callable[[int], int],
             n_blocks: int, keep: Callable[[int], bool], slope: float = 0.0, t_ref_ns: int = 0,
             blocks: np.ndarray | None = None, radii_m: tuple[float, ...] = ARM_RADII_M[:1]) -> np.ndarray:
    """One streaming pass: Pearson sums (n, sp, so, spp, soo, spo) per (capsule radius, block, candidate), shape
    (R, B, S, 6), for the capsule radii ``radii_m`` (one projection of the arm serves them all; by default the 4.5 cm
    capsule, the arm method's before issue 12's twelfth round).

    A candidate ``s`` means the shift ``s + slope * (t_stamp - t_ref_ns)``. With ``blocks`` only the frame pairs of
    those blocks are scored (the others' sums stay 0: a score of those blocks only)."""
    a = np.zeros((len(radii_m), n_blocks, len(shifts), 6))
    wanted = None if blocks is None else set(np.asarray(blocks).tolist())
    prev: np.ndarray | None = None
    prev_t: int | None = None
    sh = np.round(np.asarray(shifts) * 1e9).astype(np.int64)
    m = len(sh)
    for frame in frames:
        t = int(frame.t_ns)
        if not keep(t):
            prev = None
            continue
        img = frame.decode()
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if img.ndim == 2 else np.ascontiguousarray(img[..., :3])
        if prev is None or prev.shape != img.shape or prev_t is None:
            prev, prev_t = img, t
            continue
        bi = block_of(t)
        if wanted is None or bi in wanted:
            d_now, d_prev = int(round(slope * (t - t_ref_ns))), int(round(slope * (prev_t - t_ref_ns)))
            uv, z = geo.project(np.concatenate([t - sh - d_now, prev_t - sh - d_prev]))
            seg = np.concatenate([uv[:m], uv[m:]], axis=1)  # (m, 4, 2): this frame's two points, the frame before's
            ok = np.isfinite(seg).all(axis=(1, 2))
            if ok.any():
                changed = changed_pixels(img, prev)
                px_per_m = geo.k[0, 0] / float(np.nanmedian(z[:m][ok]))
                for i, radius in enumerate(radii_m):
                    a[i, bi, ok] += pair_sums(changed, seg[ok], max(1.0, radius * px_per_m))
        prev, prev_t = img, t
    return a
