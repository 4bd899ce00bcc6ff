"""Estimate the camera time shift (latency + clock offset) and clock drift from the data itself.

Convention (docs/CONVENTIONS.md "Time alignment"): a frame stamped ``t_stamp`` (camera clock) was
exposed at ``t = t_stamp - latency_s - clock_offset_s`` in the MoCap clock. The two constants
enter only as their sum, the *shift* ``s = latency_s + clock_offset_s``; from one camera and one
MoCap stream only ``s`` can be measured (see :func:`resolve_sync` for how "auto" on one or both
keys is resolved). With drift, ``s(t_stamp) = s0 + drift_ppm * 1e-6 * (t_stamp - t_ref)``.

Methods (docs/sync.md), tried in turn (:data:`METHOD`); the first whose estimate passes its gates wins:

- **hand** (shape-free, primary): the MoCap says where the hand is in the image (the fingertip and a
  point :data:`HAND_BACK_M` back along the finger axis, projected through the intrinsics and the
  calibration). Between two frames the image changes between the arm's two positions whatever its
  width, colour, sleeve or elbow; across the hand's line the centroid of that change is where the hand
  was half-way between the exposures. Frames are brightness-normalised (auto-exposure steps cancel) and
  the previous one is warped by the camera's MoCap rotation. For a candidate shift ``s`` the signed
  distances of the centroids from the hand's line predicted at ``t_mid - s`` are a constant plus noise
  at the true shift and follow the hand's motion elsewhere. Two streaming passes (a wide band over the
  whole range with a truncated cost, then a tight band and least squares), any number of candidates.
- **arm** (:mod:`pointdata.sync_arm`, the estimator before issue 12): a drawn 0.5 m capsule's
  predicted change correlated with the frame difference; it assumes an extended arm, so it is trusted
  only behind the same bootstrap gates.
- "diff", "flow", "flow+diff": correlation of the image motion in an ROI following the hand with the
  MoCap-predicted motion; kept for the comparison in docs/sync.md, not used by default.

Confidence: every sum is kept per :data:`BLOCK_S` block; a block bootstrap over the blocks with motion
says whether the pieces of the take agree (:data:`MIN_STABLE` of the draws within :data:`JUMP_S`),
and a 95 % half-width (``ci_s``) must be under :data:`MAX_CI_S` (hand) / :data:`ARM_MAX_CI_S` (arm);
these thresholds are set on the zoo of tests/zoo.py so that an estimate is within 5 ms or refused.
The motion gate counts seconds of informative motion (the hand faster than :data:`MIN_SPEED_RAD_S`
in the image) over the whole window. A drift is claimed only when significant (:data:`DRIFT_MIN_SIGMAS`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Callable, Iterable

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from .errors import SyncError
from .session import Session, SyncConfig
from .sources.base import Frame, PoseTrack
from .sync import interpolate
from .sync_arm import ArmGeometry, arm_pass

HAND_BACK_M = 0.10  # second hand point: this far back from the fingertip along -finger_axis
HAND_RADIUS_M = 0.14  # the ROI extends this far (in the image, at the hand's depth) around the hand points
WORK_WIDTH = 320  # frames are analysed at about this width (JPEG decodes directly at 1/2, 1/4, 1/8)
GRID_STEP_S = 0.001  # candidate spacing
FINE_HALF_RANGE_S = 0.12  # the tight ROI covers the first estimate +- this
CENTROID_HALF_RANGE_S = 0.04  # the tight centroid band covers the first estimate +- this
CLIP_FRACTION = 0.03  # wide search: a centroid farther than this (x image width) from the line counts as this far
MIN_SPEED_RAD_S = 0.1  # informative motion: the hand moves faster than this in the image (px/s / fx)
MIN_MOTION_S = 1.0  # required seconds of informative motion
MIN_PEAK_R = 0.2  # hand method: required share of the centroids explained by the line (wide search)
ARM_MIN_PEAK_R = 0.05  # arm method: required correlation at the peak
ARM_STEP_S = 0.002  # arm method: candidate spacing of its fine pass
MAX_CI_S = 0.005  # hand method: required 95 % half-width of the shift (set on the zoo, docs/sync.md)
ARM_MAX_CI_S = 0.004  # arm method: required bootstrap 95 % half-width (set on the zoo)
SECOND_PEAK_RATIO = 0.85  # refuse when another peak (>= 2 frame periods away) reaches this fraction of the best
BLOCK_S = 0.5  # bootstrap block length
JUMP_S = 0.010  # a bootstrap draw farther than this from the estimate has jumped to another peak
MIN_STABLE = 0.9  # required share of bootstrap draws within JUMP_S of the estimate
BOOTSTRAP = 200
WINDOW_S = 5.0  # windows for the per-window estimates and the drift
DRIFT_MIN_CHANGE_S = 0.008  # a drift is reported when the fitted shift changes more than this over the take ...
DRIFT_MIN_SIGMAS = 5.0  # ... and more than this many standard errors of the fitted change
WINDOW_MIN_SE_S = 0.001  # a window's shift is never taken as more precise than this
MIN_WINDOW_BLOCKS = 1  # a window votes on the drift only with this many blocks of motion
DEFAULT_LATENCY_RANGE_S = (-0.05, 0.5)  # search range of latency_s = "auto", added to the known offset
DEFAULT_OFFSET_RANGE_S = (-0.5, 0.5)  # search range of clock_offset_s = "auto", around the known latency
METHOD = "hand,arm"  # methods tried in turn: "hand" (centroid across the hand's line), "arm" (drawn arm); for the
# comparison in docs/sync.md also "diff", "flow", "flow+diff" (correlation of ROI motion with MoCap motion)
METHOD_NAMES = {"hand": "centroid"}
ADVICE = ("record a few seconds of quick pointing sweeps in view (or the sync gesture of docs/sync.md and point "
          "`--sync-window` at it), or give {keys} in seconds in [sync] instead of \"auto\"")


@dataclass(frozen=True)
class SyncEstimate:
    """What :func:`estimate_shift` found. Times in seconds; ``window_ns`` in camera-clock stamps."""

    shift_s: float  # latency_s + clock_offset_s (at t_ref_ns when a drift is applied)
    drift_ppm: float  # slope of the window estimates (reported; applied only when drift_applied)
    t_ref_ns: int  # the first frame's stamp
    peak_r: float  # correlation of image and MoCap motion at the peak
    contrast: float  # peak_r minus the median correlation over the searched range
    sharpness: float  # 1 - r(one frame period from the peak) / peak_r
    spread_s: float  # robust spread (1.4826 MAD) of the per-window estimates
    window_ns: tuple[int, int]  # first and last stamp used
    frames_used: int
    search_s: tuple[float, float]
    windows: list[dict] = field(default_factory=list)  # per window: start_ns, end_ns, shift_s, peak_r
    drift_applied: bool = False
    drift_detected: bool = False
    ci_s: float = float("nan")  # 95 % half-width of the shift
    stable: float = float("nan")  # share of bootstrap draws within JUMP_S of the shift
    motion_s: float = float("nan")  # seconds of informative motion in the window used
    second_peak_ratio: float = float("nan")  # best other peak / best peak (wide ROI)
    method: str = METHOD
    drift_se_ppm: float = float("nan")  # standard error of the drift fit

    def to_dict(self) -> dict:
        d = asdict(self)
        d["window_ns"] = list(self.window_ns)
        d["search_s"] = list(self.search_s)
        return d

    def summary(self) -> str:
        drift = ""
        if self.drift_applied or self.drift_detected:
            drift = f", drift {self.drift_ppm:+.0f} ppm ({'applied' if self.drift_applied else 'detected, not applied'})"
        return (f"shift {self.shift_s * 1000:.1f} ms (latency + offset) +- {self.ci_s * 1000:.1f} ms (95 %), peak r "
                f"{self.peak_r:.3f}, {self.motion_s:.1f} s of motion, spread over {len(self.windows)} windows "
                f"{self.spread_s * 1000:.1f} ms{drift}, {self.frames_used} frames")


@dataclass
class Evidence:
    """Per-frame signals at the estimated shift (written to DATASET/sync/<session>.parquet).

    ``image_motion``: how much the image changed in the ROI around the hand since the previous
    frame (brightness-normalised mean absolute difference, minus the whole image's median);
    ``mocap_speed``: how far the MoCap says the hand moved in the image, full-resolution px per frame.
    """

    t_ns: np.ndarray
    image_motion: np.ndarray
    mocap_speed: np.ndarray

    def to_frame(self):
        import pandas as pd

        return pd.DataFrame({"t_ns": self.t_ns, "image_motion": self.image_motion, "mocap_speed": self.mocap_speed})


class _HandTrack:
    """The hand points projected into the image at every MoCap sample; interpolated at any time."""

    def __init__(self, session: Session, camera: PoseTrack, finger: PoseTrack):
        cal = session.calibration
        oic = cal.optical_in_camera_body
        r_oc = Rotation.from_quat(oic.rotation_xyzw)
        t_oc = np.asarray(oic.translation_m, float)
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
        if ok.any():
            r_cb = Rotation.from_quat(cam.poses.q[ok])
            r_wo = (r_cb * r_oc).inv()
            t_ow = cam.poses.t[ok] + r_cb.apply(t_oc)
            r_fw = Rotation.from_quat(fin.poses.q[ok])
            p = np.stack([r_wo.apply(fin.poses.t[ok] + r_fw.apply(q) - t_ow) for q in pts], axis=1)  # (n, 2, 3)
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
            self.r_ow = np.full((len(t), 3, 3), np.nan)  # optical -> world rotation per sample (ego-motion)
            self.r_ow[ok] = r_wo.inv().as_matrix()
        else:
            self.r_ow = np.full((len(t), 3, 3), np.nan)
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


def _decode_gray(frame: Frame, width: int) -> tuple[np.ndarray, float]:
    """A frame as float32 gray at about WORK_WIDTH wide, and its scale (working px per full px)."""
    red = 1
    while width // (red * 2) >= WORK_WIDTH and red < 8:
        red *= 2
    img = None
    if frame.encoding == "compressed" and red > 1:
        flag = {2: cv2.IMREAD_REDUCED_GRAYSCALE_2, 4: cv2.IMREAD_REDUCED_GRAYSCALE_4, 8: cv2.IMREAD_REDUCED_GRAYSCALE_8}[red]
        img = cv2.imdecode(np.frombuffer(frame.data, np.uint8), flag)
    if img is None:
        img = frame.decode()
        if img.ndim == 3:
            img = cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY)
        if red > 1:
            img = cv2.resize(img, (img.shape[1] // red, img.shape[0] // red), interpolation=cv2.INTER_AREA)
    return img.astype(np.float32), img.shape[1] / float(width)


@dataclass
class _Signals:
    """Per frame pair k (frame k-1 -> k): stamps and the image signals in the ROI."""

    t_prev: np.ndarray  # (n,) int64 stamps of frame k-1
    t_cur: np.ndarray  # (n,) stamps of frame k
    diff: np.ndarray  # (n,) image change in the ROI (NaN: no ROI)
    flow: np.ndarray  # (n, 2) mean optical flow in the ROI, full-resolution px per frame (NaN: none)


def _frame_pairs(frames: Iterable[Frame], width: int, keep: Callable[[int], bool], *, blur: bool):
    """Consecutive kept frames as (t_prev, t, prev, cur, scale): grey, working width, divided by their mean
    (auto-exposure steps: a gain change cancels), optionally 3x3-blurred. A frame outside ``keep`` breaks the
    chain; a size change restarts it."""
    prev: np.ndarray | None = None
    prev_t = 0
    for frame in frames:
        t = int(frame.t_ns)
        if not keep(t):
            prev = None
            continue
        img, scale = _decode_gray(frame, width)
        norm = img / max(float(img.mean()), 1.0)
        if blur:
            norm = cv2.GaussianBlur(norm, (3, 3), 0)
        if prev is not None and prev.shape == norm.shape:
            yield prev_t, t, prev, norm, scale
        prev, prev_t = norm, t


def _roi_pass(frames: Iterable[Frame], hand: _HandTrack, centre_of: Callable[[int, int], np.ndarray | None],
              keep: Callable[[int], bool], with_flow: bool) -> _Signals:
    """One streaming pass: the image signals of each consecutive frame pair in the ROI given by ``centre_of``.

    ``centre_of(t_prev, t_cur)``: full-resolution hand points (m, 2) and radii (m,) that the ROI must cover."""
    tp, tc, dif, flo = [], [], [], []
    for prev_t, t, prev, norm, scale in _frame_pairs(frames, hand.width, keep, blur=False):
        d_val, f_val = np.nan, (np.nan, np.nan)
        roi = centre_of(prev_t, t)
        if roi is not None:
            pts, rad = roi
            h, w = norm.shape
            x0 = int(max(0, np.floor(((pts[:, 0] - rad).min() + 0.5) * scale - 0.5)))
            x1 = int(min(w, np.ceil(((pts[:, 0] + rad).max() + 0.5) * scale - 0.5) + 1))
            y0 = int(max(0, np.floor(((pts[:, 1] - rad).min() + 0.5) * scale - 0.5)))
            y1 = int(min(h, np.ceil(((pts[:, 1] + rad).max() + 0.5) * scale - 0.5) + 1))
            if x1 - x0 >= 4 and y1 - y0 >= 4:
                ad = np.abs(norm - prev)
                d_val = float(ad[y0:y1, x0:x1].mean() - np.median(ad[::2, ::2]))
                if with_flow:
                    a8 = np.clip(prev[y0:y1, x0:x1] * 128, 0, 255).astype(np.uint8)
                    b8 = np.clip(norm[y0:y1, x0:x1] * 128, 0, 255).astype(np.uint8)
                    fl = cv2.calcOpticalFlowFarneback(a8, b8, None, 0.5, 3, 9, 3, 5, 1.1, 0)
                    f_val = tuple(fl.reshape(-1, 2).mean(axis=0) / scale)
        tp.append(prev_t)
        tc.append(t)
        dif.append(d_val)
        flo.append(f_val)
    return _Signals(np.asarray(tp, np.int64), np.asarray(tc, np.int64), np.asarray(dif, float),
                    np.asarray(flo, float).reshape(-1, 2))


def _centroid_pass(frames: Iterable[Frame], hand: _HandTrack, keep: Callable[[int], bool], shifts: np.ndarray,
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One streaming pass: per frame pair, the centroid (full-resolution px) of the image change inside a band
    along the hand segments predicted at ``shifts``, and the change's total weight.

    The change between two frames lies between the arm's two positions, whatever its width or colour; its
    centroid, across the hand's line, is where the hand was half-way between the two exposures."""
    tp, tc, cen, wts = [], [], [], []
    for prev_t, t, prev, norm, scale in _frame_pairs(frames, hand.width, keep, blur=True):
        c_val, w_val = (np.nan, np.nan), 0.0
        s_mid = float(np.mean(shifts)) * 1e9
        hom = hand.homography(prev_t - s_mid, t - s_mid, scale)
        if hom is not None:  # the camera turned: bring the previous frame's background into place
            prev = cv2.warpPerspective(prev, hom, (prev.shape[1], prev.shape[0]), flags=cv2.INTER_LINEAR,
                                       borderMode=cv2.BORDER_REPLICATE)
        ts = np.concatenate([prev_t - shifts * 1e9, t - shifts * 1e9])
        uv, z = hand.at(ts)
        good = np.isfinite(z)
        if good.sum() >= 2:
            h, w = norm.shape
            seg = (uv[good] + 0.5) * scale - 0.5  # (m, 2 points, 2) working px
            rad = HAND_RADIUS_M * hand.fx * scale / z[good]
            x0 = int(max(0, np.floor((seg[..., 0].min() - rad.max()))))
            x1 = int(min(w, np.ceil(seg[..., 0].max() + rad.max()) + 1))
            y0 = int(max(0, np.floor(seg[..., 1].min() - rad.max())))
            y1 = int(min(h, np.ceil(seg[..., 1].max() + rad.max()) + 1))
            if x1 - x0 >= 4 and y1 - y0 >= 4:
                mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
                for (p, q), r in zip(np.round((seg - (x0, y0)) * 4).astype(np.int64), rad):
                    cv2.line(mask, (int(p[0]), int(p[1])), (int(q[0]), int(q[1])), 255, max(1, int(round(2 * r))),
                             cv2.LINE_8, 2)
                ad = np.abs(norm - prev)
                thr = 3.0 * float(np.median(ad[::2, ::2])) + 0.02
                wgt = np.maximum(ad[y0:y1, x0:x1] - thr, 0.0) * (mask > 0)
                tot = float(wgt.sum())
                if tot > 0:
                    yy, xx = np.mgrid[y0:y1, x0:x1]
                    cx, cy = float((wgt * xx).sum() / tot), float((wgt * yy).sum() / tot)
                    c_val, w_val = ((cx + 0.5) / scale - 0.5, (cy + 0.5) / scale - 0.5), tot / (scale * scale)
        tp.append(prev_t)
        tc.append(t)
        cen.append(c_val)
        wts.append(w_val)
    return (np.asarray(tp, np.int64), np.asarray(tc, np.int64), np.asarray(cen, float).reshape(-1, 2),
            np.asarray(wts, float))


class _CentroidFit:
    """Least squares across the hand's line: d_k(s) = n_k(s) . (c_k - tip_k(s)) = b + noise at the true s.

    Sums per (block, candidate) of 1, d, d^2 (frames chosen once, at the reference shift), so the cost
    sum(d^2) - sum(d)^2 / n of any set of blocks is a sum of sums (bootstrap, windows)."""

    def __init__(self, hand: _HandTrack, tp: np.ndarray, tc: np.ndarray, cen: np.ndarray, wts: np.ndarray,
                 t0: int, s_ref: float | None, n_blocks: int):
        self.hand, self.tp, self.tc, self.cen, self.t0, self.nb = hand, tp, tc, cen, t0, n_blocks
        self.block = ((tc - t0) / 1e9 // BLOCK_S).astype(int)
        self.active = np.isfinite(cen).all(axis=1) & (wts > 0)
        self.use = self.active.copy()
        if s_ref is not None:
            self.trim(s_ref, wts)

    def trim(self, s_ref: float, wts: np.ndarray) -> None:
        """Choose the frames for the least-squares fit: moving across the line at ``s_ref``, no outliers."""
        d, perp = self.residuals(np.array([s_ref]))
        d, perp = d[:, 0], perp[:, 0]
        ok = np.isfinite(d) & (wts > 0) & (np.abs(perp) >= 1.0)
        if ok.sum() >= 5:
            med = np.median(d[ok])
            mad = 1.4826 * np.median(np.abs(d[ok] - med))
            ok &= np.abs(d - med) <= max(3.0, 4 * mad) + 2 * np.abs(perp)
        self.use = ok

    def residuals(self, shifts: np.ndarray, slope: float = 0.0, rows: slice = slice(None)):
        """(n, s) signed distance of the centroid from the predicted hand line at mid-exposure, and (n, s) the
        predicted motion across the line (px per frame)."""
        tm = 0.5 * (self.tp[rows] + self.tc[rows]).astype(float)
        sh = np.asarray(shifts, float)[None, :] * 1e9 + slope * (tm - self.t0)[:, None]
        mid, _ = self.hand.at(tm[:, None] - sh)
        a, _ = self.hand.at(self.tp[rows][:, None] - sh)
        b, _ = self.hand.at(self.tc[rows][:, None] - sh)
        axis = mid[..., 0, :] - mid[..., 1, :]
        length = np.linalg.norm(axis, axis=-1)
        nrm = np.stack([-axis[..., 1], axis[..., 0]], axis=-1) / np.where(length > 3.0, length, np.nan)[..., None]
        d = ((self.cen[rows][:, None, :] - mid[..., 0, :]) * nrm).sum(-1)
        perp = ((b[..., 0, :] - a[..., 0, :]) * nrm).sum(-1)
        return d, perp

    def standard_error(self, shift: float, blocks: np.ndarray, slope: float = 0.0) -> float:
        """Standard error of the shift (s) from the residual scatter and the motion across the line, inflated
        by how much the residuals of one 0.5 s block go together (robust to a few outliers)."""
        d, perp = self.residuals(np.array([shift]), slope)
        d, perp = d[:, 0], perp[:, 0]
        ok = self.use & np.isfinite(d) & np.isin(self.block, blocks)
        if ok.sum() < 5:
            return float("inf")
        res = d[ok] - np.median(d[ok])
        sigma = max(1.4826 * float(np.median(np.abs(res))), 0.1)
        v = perp[ok] / ((self.tc - self.tp)[ok] / 1e9)  # px/s across the line
        info = float(np.sum(v * v))
        blk = self.block[ok]
        means = np.array([res[blk == b].mean() for b in np.unique(blk)])
        counts = np.array([(blk == b).sum() for b in np.unique(blk)])
        inflation = max(1.0, float(np.mean(counts * means**2) / sigma**2))
        return float(sigma / np.sqrt(info) * np.sqrt(inflation)) if info > 0 else float("inf")

    def sums(self, grid: np.ndarray, slope: float = 0.0) -> np.ndarray:
        a = np.zeros((self.nb, len(grid), 3))
        n = len(self.tc)
        for i in range(0, n, CHUNK):
            sl = slice(i, min(n, i + CHUNK))
            d, _ = self.residuals(grid, slope, sl)
            ok = np.isfinite(d) & self.use[sl][:, None]
            d = np.where(ok, d, 0.0)
            np.add.at(a, self.block[sl], np.stack([ok.astype(float), d, d * d], axis=-1))
        return a


    def coarse_sums(self, grid: np.ndarray, clip_px: float) -> np.ndarray:
        """Per (block, candidate): frames, and sum of min(d^2, clip^2) (the hand's line through the centroid, b = 0)."""
        a = np.zeros((self.nb, len(grid), 2))
        n = len(self.tc)
        for i in range(0, n, CHUNK):
            sl = slice(i, min(n, i + CHUNK))
            d, perp = self.residuals(grid, 0.0, sl)
            ok = np.isfinite(d) & self.active[sl][:, None]
            c = np.where(ok, np.minimum(d * d, clip_px**2), 0.0)
            np.add.at(a, self.block[sl], np.stack([ok.astype(float), c], axis=-1))
        return a


def _coarse_score(a: np.ndarray, clip_px: float, blocks: np.ndarray | None = None) -> np.ndarray:
    """Higher is better: 1 - mean truncated squared distance / clip^2 (0: nothing explained, 1: every centroid on
    the line)."""
    t = (a if blocks is None else a[blocks]).sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return 1.0 - t[..., 1] / (t[..., 0] * clip_px**2)


def _centroid_score(a: np.ndarray, blocks: np.ndarray | None = None) -> np.ndarray:
    """-(RMS residual across the line), px: higher is better (peaks at the true shift).

    The offset b of the centroid from the line (the arm is not exactly centred on the finger axis) is one
    constant of the rig, fitted on all the frames; a subset of blocks (bootstrap draw, window) is scored with it,
    so a piece of the take with motion in one direction only still pins the shift."""
    tot = a.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        off = tot[..., 1] / tot[..., 0]
        t = tot if blocks is None else a[blocks].sum(axis=0)
        n, s1, s2 = t[..., 0], t[..., 1], t[..., 2]
        return -np.sqrt(np.maximum(s2 - 2 * off * s1 + n * off * off, 0) / n)


def _ranks(x: np.ndarray, axis: int = 0) -> np.ndarray:
    """Ranks along ``axis`` (ties broken by order); NaN stays NaN."""
    out = np.argsort(np.argsort(np.where(np.isfinite(x), x, np.inf), axis=axis), axis=axis).astype(float)
    out[~np.isfinite(x)] = np.nan
    return out


class _Curve:
    """Pearson sums per (block, candidate): r(s) of the whole take, of windows, of bootstrap draws."""

    def __init__(self, n_blocks: int, n_candidates: int):
        self.a = np.zeros((n_blocks, n_candidates, 6))

    def add(self, obs: np.ndarray, pred: np.ndarray, block: np.ndarray) -> None:
        """obs (n, c) or (n,), pred (n, c, s) or (n, s): c components pooled; block (n,) index."""
        if obs.ndim == 1:
            obs, pred = obs[:, None], pred[:, None, :]
        ok = np.isfinite(obs)[:, :, None] & np.isfinite(pred)
        o = np.where(ok, obs[:, :, None], 0.0)
        p = np.where(ok, pred, 0.0)
        terms = np.stack([ok.astype(float), p, o, p * p, o * o, p * o], axis=-1).sum(axis=1)  # (n, s, 6)
        np.add.at(self.a, block, terms)

    @staticmethod
    def r_of(a: np.ndarray) -> np.ndarray:
        n, sp, so, spp, soo, spo = np.moveaxis(a, -1, 0)
        with np.errstate(invalid="ignore", divide="ignore"):
            cov = spo / n - sp * so / n**2
            return cov / np.sqrt((spp / n - (sp / n) ** 2) * (soo / n - (so / n) ** 2))

    def r(self, blocks: np.ndarray | None = None) -> np.ndarray:
        a = self.a if blocks is None else self.a[blocks]
        return self.r_of(a.sum(axis=0))


def _peak(grid: np.ndarray, r: np.ndarray) -> tuple[float, int]:
    if not np.isfinite(r).any():
        return float("nan"), -1
    i = int(np.nanargmax(r))
    x = float(grid[i])
    if 0 < i < len(r) - 1 and np.isfinite(r[i - 1:i + 2]).all():
        y0, y1, y2 = r[i - 1], r[i], r[i + 1]
        den = y0 - 2 * y1 + y2
        if den < 0:
            x += 0.5 * (y0 - y2) / den * (grid[1] - grid[0])
    return x, i


def _error(session: Session, keys: str, why: str) -> SyncError:
    return SyncError(
        f"cannot estimate the camera time shift: {why}; " + ADVICE.format(keys=keys),
        path=session.directory / "session.toml",
        item=f"sync.{keys.split()[0]}",
    )


def default_search(sync: SyncConfig) -> tuple[float, float]:
    """The range of s = latency + offset searched when [sync] search_s is not set."""
    if sync.search_s is not None:
        return float(sync.search_s[0]), float(sync.search_s[1])
    if sync.clock_offset_auto:
        lat = 0.0 if sync.latency_auto else sync.latency_s
        return lat + DEFAULT_OFFSET_RANGE_S[0], lat + DEFAULT_OFFSET_RANGE_S[1] + (
            DEFAULT_LATENCY_RANGE_S[1] if sync.latency_auto else 0.0)
    return sync.clock_offset_s + DEFAULT_LATENCY_RANGE_S[0], sync.clock_offset_s + DEFAULT_LATENCY_RANGE_S[1]


class _Model:
    """MoCap predictions for the frame pairs of a pass, at candidate shifts (+ a drift slope)."""

    def __init__(self, hand: _HandTrack, sig: _Signals, t0: int):
        self.hand, self.sig, self.t0 = hand, sig, t0

    def motion(self, shifts: np.ndarray, slope: float = 0.0, rows: slice = slice(None)) -> tuple[np.ndarray, np.ndarray]:
        """(n, s) hand displacement (px per frame, mean of the hand points) and (n, 2, s) its vector."""
        tc, tp = self.sig.t_cur[rows], self.sig.t_prev[rows]
        sh = np.asarray(shifts, float)[None, :] * 1e9
        d_c = slope * (tc - self.t0)[:, None]
        d_p = slope * (tp - self.t0)[:, None]
        a, _ = self.hand.at(tp[:, None] - sh - d_p)
        b, _ = self.hand.at(tc[:, None] - sh - d_c)
        v = (b - a)  # (n, s, 2 points, 2)
        disp = np.linalg.norm(v, axis=3).mean(axis=2)
        vec = v.mean(axis=2)  # (n, s, 2)
        return disp, np.moveaxis(vec, 2, 1)


CHUNK = 256  # frame pairs per chunk when building the correlation sums (bounded memory)


def _curves(model: _Model, sig: _Signals, grid: np.ndarray, block: np.ndarray, n_blocks: int, method: str,
            slope: float = 0.0) -> dict[str, _Curve]:
    n = len(sig.t_cur)
    out = {m: _Curve(n_blocks, len(grid)) for m in ("diff", "flow") if m in method}
    disp = np.empty((n, len(grid))) if "diff" in out else None
    for a in range(0, n, CHUNK):
        sl = slice(a, min(n, a + CHUNK))
        d, vec = model.motion(grid, slope, sl)
        if disp is not None:
            disp[sl] = d
        if "flow" in out:
            out["flow"].add(sig.flow[sl], vec, block[sl])
    if disp is not None:  # ranks: the image change grows with the motion, not in proportion
        obs, pred = _ranks(sig.diff), _ranks(disp, axis=0)
        for a in range(0, n, CHUNK):
            sl = slice(a, min(n, a + CHUNK))
            out["diff"].add(obs[sl], pred[sl], block[sl])
    return out


def _combined_r(curves: dict[str, _Curve], blocks: np.ndarray | None = None) -> np.ndarray:
    return np.mean([c.r(blocks) for c in curves.values()], axis=0)


def estimate_shift(
    session: Session,
    camera: PoseTrack,
    finger: PoseTrack,
    frames: Callable[[], Iterable[Frame]],
    *,
    search_s: tuple[float, float] | None = None,
    window_s: float = WINDOW_S,
    time_range_s: tuple[float, float] | None = None,
    method: str | None = None,
) -> tuple[SyncEstimate, Evidence]:
    """Estimate ``s = latency_s + clock_offset_s`` of a session from its images and MoCap (docs/sync.md).

    ``frames``: a callable returning a fresh iterator over the recording's frames. ``search_s``:
    the range of s searched (default :func:`default_search`). ``time_range_s``: only the frames
    stamped in ``[first stamp + a, first stamp + b]`` seconds (``--sync-window``; e.g. where the
    sync gesture is). With ``[sync] clock_drift_ppm = "auto"`` the drift found over the windows is
    applied. The methods of ``method`` (default :data:`METHOD`: the shape-free hand method, then the
    arm method) are tried in turn; the first whose evidence passes its confidence gates gives the
    estimate. Raises :class:`SyncError`, saying why and what the user can do, when none does.
    """
    methods = (method or METHOD).split(",")
    errors: list[SyncError] = []
    for m in methods:
        try:
            return _estimate_one(session, camera, finger, frames, search_s=search_s, window_s=window_s,
                                 time_range_s=time_range_s, method=METHOD_NAMES.get(m, m))
        except SyncError as err:
            if "clock_drift_ppm" in (err.item or "") or "search range" in str(err) and "empty" in str(err):
                raise
            errors.append(err)
            if "too little finger motion" in str(err) or "only " in str(err) and "frames" in str(err) and len(errors) == 1:
                break  # the same for every method
    first = errors[0]
    if len(errors) > 1:
        why = "; ".join(str(e).split("shift: ", 1)[-1].split("; record")[0] for e in errors)
        keys = first.item.split(".", 1)[-1] if first.item else "latency_s"
        raise SyncError(f"cannot estimate the camera time shift: {why}; " + ADVICE.format(keys=keys),
                        path=first.path, item=first.item)
    raise first


def _estimate_one(
    session: Session,
    camera: PoseTrack,
    finger: PoseTrack,
    frames: Callable[[], Iterable[Frame]],
    *,
    search_s: tuple[float, float] | None = None,
    window_s: float = WINDOW_S,
    time_range_s: tuple[float, float] | None = None,
    method: str = "centroid",
) -> tuple[SyncEstimate, Evidence]:
    """One method of :func:`estimate_shift` (see there); raises SyncError when its gates refuse.

    ``frames``: a callable returning a fresh iterator over the recording's frames. ``search_s``:
    the range of s searched (default :func:`default_search`). ``time_range_s``: only the frames
    stamped in ``[first stamp + a, first stamp + b]`` seconds (``--sync-window``; e.g. where the
    sync gesture is). With ``[sync] clock_drift_ppm = "auto"`` the drift found over the windows is
    applied. Raises :class:`SyncError`, saying what the user can do, when the hand moves too
    little, the image does not follow the MoCap, the peak is ambiguous, unstable or on the edge.
    """
    sync = session.sync
    keys = " and ".join(k for k, a in (("latency_s", sync.latency_auto), ("clock_offset_s", sync.clock_offset_auto)) if a)
    keys = keys or "latency_s"
    lo, hi = search_s if search_s is not None else default_search(sync)
    if not hi > lo:
        raise SyncError(f"search range [{lo}, {hi}] is empty", path=session.directory / "session.toml", item="sync.search_s")
    hand = _HandTrack(session, camera, finger)

    stamps = np.array([f.t_ns for f in frames()], np.int64)
    if len(stamps) < 2:
        raise _error(session, keys, f"only {len(stamps)} frames")
    t_first = int(stamps[0])
    if time_range_s is not None:
        a_ns, b_ns = (t_first + int(round(v * 1e9)) for v in time_range_s)
        stamps = stamps[(stamps >= a_ns) & (stamps <= b_ns)]
    else:
        a_ns, b_ns = t_first, int(stamps[-1])
    if len(stamps) < 30:
        where = f" in the sync window {list(time_range_s)} s" if time_range_s is not None else ""
        raise _error(session, keys, f"only {len(stamps)} frames{where} (at least 30 needed)")

    def keep(t: int) -> bool:
        return a_ns <= t <= b_ns

    period = float(np.median(np.diff(stamps))) / 1e9
    t0 = int(stamps[0])
    # motion gate: seconds of informative motion (at the middle of the range; the speed barely depends on s)
    mid_uv, mid_z = hand.at(stamps.astype(float) - 0.5 * (lo + hi) * 1e9)
    tip = mid_uv[:, 0]
    speed = np.linalg.norm(np.diff(tip, axis=0), axis=1) / np.diff(stamps / 1e9) / hand.fx  # rad/s in the image
    inside = ((tip[1:, 0] > 0) & (tip[1:, 0] < hand.width) & (tip[1:, 1] > 0) & (tip[1:, 1] < hand.height))
    moving = np.isfinite(speed) & inside & (speed > MIN_SPEED_RAD_S)
    motion_s = float(np.sum(np.diff(stamps / 1e9)[moving]))
    if motion_s < MIN_MOTION_S:
        raise _error(session, keys, f"too little finger motion in view ({motion_s:.1f} s faster than "
                                    f"{MIN_SPEED_RAD_S} rad/s in the image, need {MIN_MOTION_S} s)")

    # pass 1: the whole search range (hand: a wide band; arm: a coarse grid; diff/flow: a wide ROI)
    def roi_for(shifts: np.ndarray):
        def centre_of(tp: int, tc: int):
            ts = np.concatenate([tp - shifts * 1e9, tc - shifts * 1e9])
            uv, z = hand.at(ts)
            good = np.isfinite(z)
            if good.sum() < 2:
                return None
            pts = uv[good].reshape(-1, 2)
            rad = np.repeat(HAND_RADIUS_M * hand.fx / z[good], 2)
            inside_img = (pts[:, 0] + rad > 0) & (pts[:, 0] - rad < hand.width) & (pts[:, 1] + rad > 0) & (
                pts[:, 1] - rad < hand.height)
            if not inside_img.any():
                return None
            return pts, rad
        return centre_of

    grid = np.arange(lo, hi + GRID_STEP_S / 2, GRID_STEP_S)
    clip_px = CLIP_FRACTION * hand.width
    n_blk = int((stamps[-1] - t0) / 1e9 // BLOCK_S) + 1

    def block_of(t: int) -> int:
        return int(min(n_blk - 1, max(0, (t - t0) / 1e9 // BLOCK_S)))

    if method == "arm":
        geo = ArmGeometry(session, camera, finger)
        grid = np.arange(lo, hi + period / 4, period / 2)
        coarse = arm_pass(frames(), geo, grid, block_of, n_blk, keep)
        r1 = _Curve.r_of(coarse.sum(axis=0))
        blk1, nb = np.arange(n_blk), n_blk
    elif method == "centroid":
        probe = np.linspace(lo, hi, int(np.ceil((hi - lo) / 0.02)) + 1)
        tp, tc, cen, wts = _centroid_pass(frames(), hand, keep, probe)
        blk1 = ((tc - t0) / 1e9 // BLOCK_S).astype(int)
        nb = int(blk1.max()) + 1 if len(blk1) else 1
        wide = _CentroidFit(hand, tp, tc, cen, wts, t0, None, nb)
        coarse = wide.coarse_sums(grid, clip_px)
        r1 = _coarse_score(coarse, clip_px)
    else:
        sig1 = _roi_pass(frames(), hand, roi_for(np.linspace(lo, hi, 12)), keep, with_flow=False)
        blk1 = ((sig1.t_cur - t0) / 1e9 // BLOCK_S).astype(int)
        nb = int(blk1.max()) + 1 if len(blk1) else 1
        r1 = _curves(_Model(hand, sig1, t0), sig1, grid, blk1, nb, "diff")["diff"].r()
    if not np.isfinite(r1).any():
        raise _error(session, keys, "the hand is never in view with a valid pose")
    s1, i1 = _peak(grid, r1)
    r_wide = float(r1[i1])
    # second peak on the wide curve, >= 2 frame periods from the best
    far = np.abs(grid - grid[i1]) >= 2 * period
    loc = np.r_[False, (r1[1:-1] >= r1[:-2]) & (r1[1:-1] >= r1[2:]), False] & far & np.isfinite(r1)
    base = float(np.nanmedian(r1))  # second peak height above the curve's median, relative to the best's
    second = float((np.nanmax(r1[loc]) - base) / (r1[i1] - base)) if loc.any() and r1[i1] > base else 0.0
    if method in ("centroid", "arm"):  # ambiguity: how often a bootstrap draw of the wide curve peaks elsewhere
        rng0 = np.random.default_rng(1)
        mb = ((stamps[1:][moving] - t0) / 1e9 // BLOCK_S).astype(int)
        pres = np.intersect1d(np.unique(blk1), np.unique(mb))

        def wide(bl):
            return _coarse_score(coarse, clip_px, bl) if method == "centroid" else _Curve.r_of(coarse[bl].sum(axis=0))
        if len(pres):
            pk = np.array([_peak(grid, wide(rng0.choice(pres, len(pres))))[0] for _ in range(BOOTSTRAP)])
            second = max(second, float(np.mean(~(np.abs(pk - s1) <= 2 * period))) * 10)  # 10 % elsewhere -> 1.0

    # pass 2: around the first estimate
    if method == "arm":
        blk = np.arange(n_blk)
        nb = n_blk
        frames_used = len(stamps)

        def prepare(g: np.ndarray, slope: float = 0.0) -> Callable[[np.ndarray | None], np.ndarray]:
            sums = arm_pass(frames(), geo, g, block_of, n_blk, keep, slope, t0)
            return lambda bl=None: _Curve.r_of((sums if bl is None else sums[bl]).sum(axis=0))
        grid = np.arange(s1 - 1.5 * period, s1 + 1.5 * period + ARM_STEP_S / 2, ARM_STEP_S)
    elif method == "centroid":
        near = s1 + np.linspace(-CENTROID_HALF_RANGE_S, CENTROID_HALF_RANGE_S, 7)
        tp, tc, cen, wts = _centroid_pass(frames(), hand, keep, near)
        blk = ((tc - t0) / 1e9 // BLOCK_S).astype(int)
        nb = int(blk.max()) + 1 if len(blk) else 1
        cfit = _CentroidFit(hand, tp, tc, cen, wts, t0, s1, nb)
        frames_used = int(cfit.use.sum())

        def prepare(g: np.ndarray, slope: float = 0.0) -> Callable[[np.ndarray | None], np.ndarray]:
            sums = cfit.sums(g, slope)
            return lambda bl=None: _centroid_score(sums, bl)
        grid = np.arange(s1 - CENTROID_HALF_RANGE_S, s1 + CENTROID_HALF_RANGE_S + GRID_STEP_S / 2, GRID_STEP_S)
    else:
        near = np.linspace(s1 - FINE_HALF_RANGE_S, s1 + FINE_HALF_RANGE_S, 7)
        sig = _roi_pass(frames(), hand, roi_for(near), keep, with_flow="flow" in method)
        blk = ((sig.t_cur - t0) / 1e9 // BLOCK_S).astype(int)
        nb = int(blk.max()) + 1 if len(blk) else 1
        model = _Model(hand, sig, t0)
        frames_used = int(np.isfinite(sig.diff).sum())

        def prepare(g: np.ndarray, slope: float = 0.0) -> Callable[[np.ndarray | None], np.ndarray]:
            cv = _curves(model, sig, g, blk, nb, method, slope)
            return lambda bl=None: _combined_r(cv, bl)
    score = prepare(grid)
    r = score()
    shift, j = _peak(grid, r)
    if j < 0:
        raise _error(session, keys, "the hand is never in view with a valid pose")
    peak = float(r[j])
    contrast = float(peak - np.nanmedian(r))

    # bootstrap over 1 s blocks with informative motion
    rng = np.random.default_rng(0)
    mov_blk = ((stamps[1:][moving] - t0) / 1e9 // BLOCK_S).astype(int)
    present = np.intersect1d(np.unique(blk), np.unique(mov_blk))
    if len(present) == 0:
        present = np.unique(blk)

    def confidence(sc: Callable, g: np.ndarray, at: float, slope: float = 0.0) -> tuple[float, float]:
        """(share of bootstrap draws within JUMP_S of ``at``, 95 % half-width) of the shift."""
        boots = np.asarray([_peak(g, sc(rng.choice(present, len(present), replace=True)))[0]
                            for _ in range(BOOTSTRAP)])
        dev = np.abs(boots - at)
        share = float(np.mean(np.isfinite(boots) & (dev <= JUMP_S)))  # draws that stay at this peak
        if method == "centroid":
            half = 1.96 * cfit.standard_error(at, present, slope)
        else:  # correlation methods: the draws' robust spread
            half = float(1.96 * 1.4826 * np.nanmedian(dev)) if np.isfinite(boots).any() else float("inf")
        return share, half

    stable, ci = confidence(score, grid, shift)

    side = np.interp([shift - period, shift + period], grid, r)
    sharp = float((peak - np.nanmax(side)) / abs(peak)) if peak != 0 else float("nan")

    if shift <= lo + period / 2 or shift >= hi - period / 2 or j in (0, len(grid) - 1):
        raise _error(session, keys, f"the best shift {shift:.3f} s is on the edge of the search range "
                                    f"[{lo:.3f}, {hi:.3f}] s (set [sync] search_s to widen it)")
    if not r_wide >= (ARM_MIN_PEAK_R if method == "arm" else MIN_PEAK_R):
        raise _error(session, keys, f"the image does not change where and when the MoCap says the hand moves "
                                    f"(peak r {r_wide:.3f}, need {MIN_PEAK_R})")
    if second >= SECOND_PEAK_RATIO:
        raise _error(session, keys, f"two shifts explain the images about equally well (second peak "
                                    f"{second:.2f} of the best)")

    # per-window estimates, spread and drift
    n_win = int(max(3, min(200, round((stamps[-1] - stamps[0]) / 1e9 / window_s))))
    edges = np.linspace(stamps[0], stamps[-1] + 1, n_win + 1)
    win_of_blk = np.clip(np.searchsorted(edges, t0 + (np.arange(nb) + 0.5) * BLOCK_S * 1e9, side="right") - 1, 0,
                         n_win - 1)

    def window_estimates(sc: Callable, g: np.ndarray) -> list[dict]:
        out = []
        for k in range(n_win):
            bl = np.flatnonzero(win_of_blk == k)
            bl = bl[np.isin(bl, present)]
            if len(bl) < MIN_WINDOW_BLOCKS:  # a window with one burst of motion always "agrees" with itself
                continue
            rw = sc(bl)
            sw, jw = _peak(g, rw)
            if jw <= 0 or jw >= len(g) - 1:
                continue
            bw = np.array([_peak(g, sc(rng.choice(bl, len(bl))))[0] for _ in range(50)])
            if np.isnan(bw).mean() > 0.1:
                continue
            out.append({"start_ns": int(edges[k]), "end_ns": int(edges[k + 1]), "shift_s": sw, "peak_r": float(rw[jw]),
                        "se_s": max(float(np.nanstd(bw)), WINDOW_MIN_SE_S)})
        return out

    fine = np.arange(shift - 3 * period, shift + 3 * period + GRID_STEP_S / 2, GRID_STEP_S)
    windows = window_estimates(prepare(fine), fine)
    ws = np.array([w["shift_s"] for w in windows])
    spread = float(1.4826 * np.median(np.abs(ws - np.median(ws)))) if len(ws) >= 2 else float("nan")

    def fit(wins: list[dict]) -> tuple[float, float, float, float]:
        """Weighted line through the window estimates; windows over 4 sigma off the first line are left out."""
        tc_ = np.array([(w["start_ns"] + w["end_ns"]) / 2 - t0 for w in wins]) / 1e9
        y = np.array([w["shift_s"] for w in wins])
        sd = np.array([w["se_s"] for w in wins])
        keep_w = np.ones(len(y), bool)
        for _ in range(2):
            x = np.column_stack([tc_, np.ones_like(tc_)])[keep_w]
            wt = 1.0 / sd[keep_w] ** 2
            cov = np.linalg.inv(x.T @ (x * wt[:, None]))
            slope, icpt = cov @ (x.T @ (wt * y[keep_w]))
            resid = y - (slope * tc_ + icpt)
            chi = float(np.sum(wt * resid[keep_w] ** 2) / max(1, keep_w.sum() - 2))
            se = float(np.sqrt(cov[0, 0] * max(1.0, chi)))
            new_keep = np.abs(resid) <= 4 * sd * np.sqrt(max(1.0, chi))
            if new_keep.sum() < 3 or (new_keep == keep_w).all():
                break
            keep_w = new_keep
        return float(slope), float(icpt), se, float(tc_[keep_w][-1] - tc_[keep_w][0])

    drift_ppm, drift_se, detected, applied = 0.0, float("nan"), False, False
    if len(windows) >= 3:
        slope, icpt, se, span = fit(windows)
        change = abs(slope) * span
        # a drift that matters shows as pieces of the take that disagree on one shift: when the constant shift
        # passes its gates, the windows' line is not evidence enough (zoo: z053 would claim -1373 ppm)
        constant_ok = stable >= MIN_STABLE and ci <= (ARM_MAX_CI_S if method == "arm" else MAX_CI_S)
        detected = bool(change > DRIFT_MIN_CHANGE_S and abs(slope) > DRIFT_MIN_SIGMAS * se and not constant_ok)
        drift_ppm, drift_se = slope * 1e6, se * 1e6
        if sync.drift_auto and detected:
            for _ in range(2):  # refine with the drift applied: the shift at t_ref and the residual slope
                step = ARM_STEP_S if method == "arm" else GRID_STEP_S
                g = np.arange(icpt - 2 * period, icpt + 2 * period + step / 2, step)
                sc = prepare(g, slope)
                rd = sc()
                icpt, jd = _peak(g, rd)
                peak = float(rd[jd])
                wd = window_estimates(sc, g)
                if len(wd) < 3:
                    break
                ds, _, se, _ = fit(wd)
                slope += ds
                windows = wd
            drift_ppm, drift_se = slope * 1e6, se * 1e6
            res = np.array([w["shift_s"] for w in windows]) - icpt
            spread = float(1.4826 * np.median(np.abs(res - np.median(res))))
            applied, shift = True, float(icpt)
            stable, ci = confidence(sc, g, shift, slope)  # the gates judge the drifting model
    hint = ""
    if detected and not applied:
        hint = (f"; the shift drifts ({drift_ppm:+.0f} +- {drift_se:.0f} ppm over the take): set "
                f"clock_drift_ppm = \"auto\"")
    if not stable >= MIN_STABLE:
        raise _error(session, keys, f"the estimate {shift * 1000:.1f} ms is not stable over the take (only "
                                    f"{stable:.0%} of bootstrap draws over its {BLOCK_S:g} s pieces stay within "
                                    f"{JUMP_S * 1000:.0f} ms of it, need {MIN_STABLE:.0%}){hint}")
    max_ci = ARM_MAX_CI_S if method == "arm" else MAX_CI_S
    if not ci <= max_ci:
        raise _error(session, keys, f"the estimate {shift * 1000:.1f} ms is not precise enough (95 % "
                                    f"+-{ci * 1000:.1f} ms, need +-{max_ci * 1000:.0f} ms){hint}")
    if sync.drift_auto and not applied:
        raise _error(session, "clock_drift_ppm", f"{len(windows)} of {n_win} time windows show a clear peak and "
                     f"they show no significant drift (drift {drift_ppm:+.0f} +- {drift_se:.0f} ppm; 3 windows and "
                     f"a change over {DRIFT_MIN_CHANGE_S * 1000:.0f} ms needed); set clock_drift_ppm = 0")
    r_peak = r_wide
    # the evidence: image change in the ROI at the hand, and the MoCap hand motion, at the estimate
    slope_applied = drift_ppm * 1e-6 if applied else 0.0
    sig = _roi_pass(frames(), hand, roi_for(np.array([shift, shift])), keep, with_flow=False)
    disp, _ = _Model(hand, sig, t0).motion(np.array([shift]), slope_applied)
    ev = Evidence(sig.t_cur.copy(), sig.diff.copy(), disp[:, 0].copy())
    est = SyncEstimate(
        shift_s=float(shift),
        drift_ppm=drift_ppm if (applied or detected) else 0.0,
        t_ref_ns=t0,
        peak_r=r_peak,
        contrast=contrast,
        sharpness=sharp,
        spread_s=spread,
        window_ns=(int(stamps[0]), int(stamps[-1])),
        frames_used=frames_used,
        search_s=(float(lo), float(hi)),
        windows=windows,
        drift_applied=applied,
        drift_detected=detected,
        ci_s=ci,
        stable=stable,
        motion_s=motion_s,
        second_peak_ratio=second,
        method={"centroid": "hand"}.get(method, method),
        drift_se_ppm=drift_se,
    )
    return est, ev


def resolve_sync(sync: SyncConfig, est: SyncEstimate) -> SyncConfig:
    """A :class:`SyncConfig` with the "auto" keys replaced by the estimate.

    - only ``latency_s`` auto: ``latency_s = s - clock_offset_s``;
    - only ``clock_offset_s`` auto: ``clock_offset_s = s - latency_s``;
    - both auto: they cannot be told apart, so ``clock_offset_s = s`` and ``latency_s = 0``.
    A drift applied by the estimate sets ``clock_drift_ppm`` and its reference stamp.
    """
    s = est.shift_s
    lat, off = sync.latency_s, sync.clock_offset_s
    if sync.latency_auto and sync.clock_offset_auto:
        lat, off = 0.0, s
    elif sync.latency_auto:
        lat = s - off
    elif sync.clock_offset_auto:
        off = s - lat
    out = replace(sync, latency_s=float(lat), clock_offset_s=float(off), latency_auto=False, clock_offset_auto=False,
                  estimated=True)
    if est.drift_applied:
        out = replace(out, clock_drift_ppm=est.drift_ppm, drift_auto=False, drift_ref_ns=est.t_ref_ns)
    return out


def write_evidence(path: Path, evidence: Evidence) -> None:
    """DATASET/sync/<session>.parquet: t_ns, image_motion, mocap_speed (one row per frame)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    evidence.to_frame().to_parquet(tmp, index=False)
    tmp.replace(path)
