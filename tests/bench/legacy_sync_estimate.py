"""The estimator before issue 12 (commit 808f6e8), kept only so tests/bench/bench_sync_zoo.py can compare. Estimate the camera time shift (latency + clock offset) and clock drift from the data itself.

Convention (CONVENTIONS.md "Time alignment"): a frame stamped ``t_stamp`` (camera clock) was
exposed at ``t = t_stamp - latency_s - clock_offset_s`` in the MoCap clock. The two constants
enter only as their sum, the *shift* ``s = latency_s + clock_offset_s``; from one camera and one
MoCap stream only ``s`` can be measured (see :func:`resolve_sync` for how "auto" on one or both
keys is resolved). With drift, ``s(t_stamp) = s0 + drift_ppm * 1e-6 * (t_stamp - t_ref)``.

Method (docs/sync.md). The image changes where the arm moves. For a candidate shift ``s`` the
MoCap says where the pointing arm is in every frame: the segment from the fingertip back along
the finger axis (:data:`ARM_LENGTH_M`, an extended pointing arm lies along it), projected through
the intrinsics and the calibration at the exposure times ``t_stamp - s`` of this frame and the
previous one, drawn as anti-aliased capsules of radius :data:`ARM_RADIUS_M`. Their absolute
difference predicts which pixels changed; the frame difference (full resolution, colour,
thresholded) says which did. The Pearson correlation of prediction and observation, pooled over
the pixels near the arm in all frames, peaks at the true shift with a width of about one frame
period, because a wrong shift moves the predicted band of change off the observed one.

Search: a half-frame-period grid over the search range, then a 2 ms grid over +- one period
around the best, refined below the grid step by a parabola through the peak. Each stage is one
streaming pass over the frames holding only the previous frame (memory is flat in the length of
the recording). The fine stage keeps its sums per time window; the spread of the window
estimates is the confidence, and a straight line through them gives the clock drift.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Callable, Iterable

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from pointdata.errors import SyncError
from pointdata.session import Session, SyncConfig
from pointdata.sources.base import Frame, PoseTrack
from pointdata.sync import interpolate

ARM_LENGTH_M = 0.5  # the arm drawn: fingertip to this far back along -finger_axis
ARM_RADIUS_M = 0.045  # radius of the drawn arm
ARM_POINTS_M = (0.0, ARM_LENGTH_M)
DIFF_THRESHOLD = 30  # a pixel changed when its summed |B-G-R difference| exceeds this (0..765)
MIN_PEAK_R = 0.05  # required correlation at the peak
MIN_CONTRAST = 0.02  # required peak_r - median(r over the coarse grid)
MIN_MOTION_PX = 1.0  # required median projected fingertip speed, full-resolution px per frame
FINE_STEP_S = 0.002
FULL_RESOLUTION = True  # compare at full resolution (False: half, 4x fewer pixels, less precise on low-contrast arms)
WINDOW_S = 5.0  # length of the windows for spread and drift
DRIFT_MIN_CHANGE_S = 0.008  # a drift is reported when the window estimates change more than this
DEFAULT_LATENCY_RANGE_S = (-0.05, 0.5)  # search range of latency_s = "auto", added to the known offset
DEFAULT_OFFSET_RANGE_S = (-0.5, 0.5)  # search range of clock_offset_s = "auto", around the known latency


def compared_image(frame: Frame) -> np.ndarray:
    """A frame decoded as BGR uint8 at the size compared: full resolution (FULL_RESOLUTION), else half
    (a JPEG decodes directly at 1/2 scale)."""
    if FULL_RESOLUTION:
        img = frame.decode()
        return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if img.ndim == 2 else img
    if frame.encoding == "compressed":
        img = cv2.imdecode(np.frombuffer(frame.data, np.uint8), cv2.IMREAD_REDUCED_COLOR_2)
        if img is not None:
            return img
    img = frame.decode()
    if img.ndim == 2:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    return cv2.resize(img, (img.shape[1] // 2, img.shape[0] // 2), interpolation=cv2.INTER_AREA)


@dataclass(frozen=True)
class SyncEstimate:
    """What :func:`estimate_shift` found. Times in seconds; ``window_ns`` in camera-clock stamps."""

    shift_s: float  # latency_s + clock_offset_s (at t_ref_ns when a drift is applied)
    drift_ppm: float  # slope of the window estimates (reported; applied only when drift_applied)
    t_ref_ns: int  # the first frame's stamp
    peak_r: float  # correlation of predicted and observed change at the peak
    contrast: float  # peak_r minus the median correlation over the coarse grid
    sharpness: float  # 1 - r(one frame period from the peak) / peak_r
    spread_s: float  # robust spread (1.4826 MAD) of the per-window estimates
    window_ns: tuple[int, int]  # first and last stamp used
    frames_used: int
    search_s: tuple[float, float]
    windows: list[dict] = field(default_factory=list)  # per window: start_ns, end_ns, shift_s, peak_r
    drift_applied: bool = False
    drift_detected: bool = False

    def to_dict(self) -> dict:
        d = asdict(self)
        d["window_ns"] = list(self.window_ns)
        d["search_s"] = list(self.search_s)
        return d

    def summary(self) -> str:
        drift = ""
        if self.drift_applied or self.drift_detected:
            drift = f", drift {self.drift_ppm:+.0f} ppm ({'applied' if self.drift_applied else 'detected, not applied'})"
        return (f"shift {self.shift_s * 1000:.1f} ms (latency + offset), peak r {self.peak_r:.3f}, contrast "
                f"{self.contrast:.3f}, spread over {len(self.windows)} windows {self.spread_s * 1000:.1f} ms{drift}, "
                f"{self.frames_used} frames")


@dataclass
class Evidence:
    """Per-frame signals at the estimated shift (written to DATASET/sync/<session>.parquet).

    ``image_motion``: fraction of pixels near the projected arm that changed since the previous
    frame; ``mocap_speed``: the projected fingertip's speed, full-resolution px per frame.
    """

    t_ns: np.ndarray
    image_motion: np.ndarray
    mocap_speed: np.ndarray

    def to_frame(self):
        import pandas as pd

        return pd.DataFrame({"t_ns": self.t_ns, "image_motion": self.image_motion, "mocap_speed": self.mocap_speed})


class _Geometry:
    """Projects the arm segment of the MoCap finger into the compared image (full or half resolution, FULL_RESOLUTION) at MoCap times."""

    def __init__(self, session: Session, camera: PoseTrack, finger: PoseTrack, scale: float):
        self.camera, self.finger = camera, finger
        cal = session.calibration
        oic = cal.optical_in_camera_body
        self.r_oc = Rotation.from_quat(oic.rotation_xyzw)
        self.t_oc = np.asarray(oic.translation_m, float)
        axis = np.asarray(cal.finger_axis, float)
        tip = np.asarray(cal.fingertip_offset_m, float)
        self.pts = np.stack([tip - k * axis for k in ARM_POINTS_M])  # (P, 3) in the finger body frame
        c = session.camera
        self.k = np.array([[c.fx * scale, 0, (c.cx + 0.5) * scale - 0.5], [0, c.fy * scale, (c.cy + 0.5) * scale - 0.5],
                           [0, 0, 1.0]])
        self.dist = np.array(c.distortion, float)
        self.scale = scale
        self.max_gap_s = session.sync.max_gap_s

    def project(self, t_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N,) MoCap times -> (N, P, 2) pixels and (N, P) depth (m); NaN where no pose or behind."""
        n = len(t_ns)
        cam = interpolate(self.camera, t_ns, self.max_gap_s)
        fin = interpolate(self.finger, t_ns, self.max_gap_s)
        ok = cam.ok & fin.ok
        uv = np.full((n, len(self.pts), 2), np.nan)
        z = np.full((n, len(self.pts)), np.nan)
        if not ok.any():
            return uv, z
        r_cb = Rotation.from_quat(cam.poses.q[ok])
        r_wo = (r_cb * self.r_oc).inv()
        t_ow = cam.poses.t[ok] + r_cb.apply(self.t_oc)
        r_fw = Rotation.from_quat(fin.poses.q[ok])
        p_opt = np.stack([r_wo.apply(fin.poses.t[ok] + r_fw.apply(p) - t_ow) for p in self.pts], axis=1)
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


class _Sums:
    """Pearson sums (n, sp, so, spp, soo, spo) per window and candidate."""

    def __init__(self, windows: int, candidates: int):
        self.a = np.zeros((windows, candidates, 6))

    def r(self, a: np.ndarray | None = None) -> np.ndarray:
        a = self.a.sum(axis=0) if a is None else a
        n, sp, so, spp, soo, spo = np.moveaxis(a, -1, 0)
        with np.errstate(invalid="ignore", divide="ignore"):
            cov = spo / n - sp * so / n**2
            return cov / np.sqrt((spp / n - (sp / n) ** 2) * (soo / n - (so / n) ** 2))


def _stream_pass(
    frames: Iterable[Frame],
    geo: _Geometry,
    shifts: np.ndarray,
    window_of: Callable[[int], int],
    n_windows: int,
    evidence_shift: float | None = None,
    slope: float = 0.0,
    t_ref_ns: int = 0,
) -> tuple[_Sums, Evidence | None, int]:
    """One pass over the frames: accumulate the correlation sums for every candidate shift.

    A candidate ``s`` means the shift ``s + slope * (t_stamp - t_ref_ns)`` (a drifting clock)."""
    sums = _Sums(n_windows, len(shifts))
    prev: np.ndarray | None = None
    prev_t: int | None = None
    ev_t, ev_im, ev_sp = [], [], []
    used = 0
    sh = np.round(shifts * 1e9).astype(np.int64)
    for frame in frames:
        img = compared_image(frame).astype(np.int16)
        t = int(frame.t_ns)
        if prev is None or prev.shape != img.shape or prev_t is None:
            prev, prev_t = img, t
            continue
        changed = (np.abs(img - prev).sum(axis=2) > DIFF_THRESHOLD).astype(np.float32)
        h, w = changed.shape
        d_now, d_prev = int(round(slope * (t - t_ref_ns))), int(round(slope * (prev_t - t_ref_ns)))
        times = np.concatenate([t - sh - d_now, prev_t - sh - d_prev])
        if evidence_shift is not None:
            es = int(round(evidence_shift * 1e9)) + d_now
            times = np.concatenate([times, [t - es, prev_t - es]])
        uv, z = geo.project(times)
        m = len(sh)
        a_uv, b_uv, a_z = uv[:m], uv[m:2 * m], z[:m]
        wi = window_of(t)
        ok = np.isfinite(a_uv).all(axis=(1, 2)) & np.isfinite(b_uv).all(axis=(1, 2))
        if ok.any():
            used += 1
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
                sums.a[wi, j] += (pred.size, pred.sum(), so, float((pred * pred).sum()), so, float((pred * obs).sum()))
        if evidence_shift is not None:
            ea, eb, ez = uv[-2], uv[-1], z[-2]
            ev_t.append(t)
            if np.isfinite(ea).all() and np.isfinite(eb).all():
                ev_sp.append(float(np.linalg.norm(ea[0] - eb[0])) / geo.scale)
                rad = max(1.0, ARM_RADIUS_M * geo.k[0, 0] / float(np.nanmedian(ez)))
                mk = np.zeros(changed.shape, np.uint8)
                for seg in (ea, eb):
                    p, q = np.round(seg * 16).astype(np.int64)
                    cv2.line(mk, (int(p[0]), int(p[1])), (int(q[0]), int(q[1])), 255, max(1, int(round(2 * rad))),
                             cv2.LINE_8, 4)
                sel = mk > 0
                ev_im.append(float(changed[sel].mean()) if sel.any() else np.nan)
            else:
                ev_sp.append(np.nan)
                ev_im.append(np.nan)
        prev, prev_t = img, t
    ev = Evidence(np.asarray(ev_t, np.int64), np.asarray(ev_im), np.asarray(ev_sp)) if evidence_shift is not None else None
    return sums, ev, used


def _parabolic(x: np.ndarray, y: np.ndarray, i: int) -> float:
    if 0 < i < len(y) - 1 and np.isfinite(y[i - 1:i + 2]).all():
        y0, y1, y2 = y[i - 1], y[i], y[i + 1]
        den = y0 - 2 * y1 + y2
        if den < 0:
            return float(x[i] + 0.5 * (y0 - y2) / den * (x[1] - x[0]))
    return float(x[i])


def _error(session: Session, keys: str, why: str) -> SyncError:
    return SyncError(
        f"cannot estimate the camera time shift: {why}; give {keys} in seconds in [sync] instead of \"auto\"",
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


def estimate_shift(
    session: Session,
    camera: PoseTrack,
    finger: PoseTrack,
    frames: Callable[[], Iterable[Frame]],
    *,
    search_s: tuple[float, float] | None = None,
    window_s: float = WINDOW_S,
) -> tuple[SyncEstimate, Evidence]:
    """Estimate ``s = latency_s + clock_offset_s`` of a session (two streaming passes over ``frames()``).

    ``frames``: a callable returning a fresh iterator over the recording's frames. ``search_s``:
    the range of s searched (default :func:`default_search`). With ``[sync] clock_drift_ppm =
    "auto"`` the drift found over the windows is applied. Raises :class:`SyncError` when the
    finger moves too little, the correlation is weak, or the peak is on the edge of the range.
    """
    sync = session.sync
    keys = " and ".join(k for k, a in (("latency_s", sync.latency_auto), ("clock_offset_s", sync.clock_offset_auto)) if a)
    keys = keys or "latency_s"
    lo, hi = search_s if search_s is not None else default_search(sync)
    if not hi > lo:
        raise SyncError(f"search range [{lo}, {hi}] is empty", path=session.directory / "session.toml", item="sync.search_s")
    scale = 1.0 if FULL_RESOLUTION else 0.5
    geo = _Geometry(session, camera, finger, scale)

    # stamps (cheap: no decoding) for the period, the windows and the motion check
    stamps = np.array([f.t_ns for f in frames()], np.int64)
    if len(stamps) < 30:
        raise _error(session, keys, f"only {len(stamps)} frames (at least 30 needed)")
    period = float(np.median(np.diff(stamps))) / 1e9
    mid = 0.5 * (lo + hi)
    uv, _ = geo.project(stamps - int(round(mid * 1e9)))
    tip = uv[:, 0] / scale
    speed = np.linalg.norm(np.diff(tip, axis=0), axis=1)
    speed = speed[np.isfinite(speed)]
    if len(speed) < 30:
        raise _error(session, keys, "the fingertip is almost never in view with a valid pose")
    med = float(np.median(speed))
    if med < MIN_MOTION_PX:
        raise _error(session, keys, f"too little finger motion in the image (median {med:.2f} px per frame, "
                                    f"need {MIN_MOTION_PX})")

    t0 = int(stamps[0])
    dur = (stamps[-1] - stamps[0]) / 1e9
    n_win = int(max(3, min(50, round(dur / window_s))))
    edges = np.linspace(stamps[0], stamps[-1] + 1, n_win + 1)

    def window_of(t: int) -> int:
        return int(min(n_win - 1, max(0, np.searchsorted(edges, t, side="right") - 1)))

    coarse_grid = np.arange(lo, hi + period / 4, period / 2)
    cs, _, _ = _stream_pass(frames(), geo, coarse_grid, lambda t: 0, 1)
    rc = cs.r()
    if not np.isfinite(rc).any():
        raise _error(session, keys, "no frame shows the arm at any candidate shift")
    i = int(np.nanargmax(rc))
    s_coarse = _parabolic(coarse_grid, rc, i)
    contrast = float(rc[i] - np.nanmedian(rc))

    fine_grid = np.arange(s_coarse - 1.5 * period, s_coarse + 1.5 * period + FINE_STEP_S / 2, FINE_STEP_S)
    fs, ev, used = _stream_pass(frames(), geo, fine_grid, window_of, n_win, evidence_shift=s_coarse)
    rf = fs.r()
    j = int(np.nanargmax(rf))
    s_fine = _parabolic(fine_grid, rf, j)
    r_peak = float(rf[j])
    if r_peak < MIN_PEAK_R or contrast < MIN_CONTRAST:
        raise _error(session, keys, f"the image does not change where the MoCap says the arm moves (peak r "
                                    f"{r_peak:.3f}, need {MIN_PEAK_R}; contrast {contrast:.3f}, need {MIN_CONTRAST})")
    if s_fine <= lo + period / 4 or s_fine >= hi - period / 4:
        raise _error(session, keys, f"the best shift {s_fine:.3f} s is on the edge of the search range "
                                    f"[{lo:.3f}, {hi:.3f}] s (set [sync] search_s to widen it)")
    side = np.interp([s_fine - period, s_fine + period], fine_grid, rf)
    sharp = float(1.0 - np.nanmax(side) / r_peak)

    def window_estimates(sums: _Sums, grid: np.ndarray) -> list[dict]:
        out = []
        for k in range(n_win):
            rw = sums.r(sums.a[k])
            if not np.isfinite(rw).any() or sums.a[k, 0, 0] == 0:
                continue
            jw = int(np.nanargmax(rw))
            if rw[jw] < MIN_PEAK_R or jw in (0, len(grid) - 1):
                continue
            out.append({"start_ns": int(edges[k]), "end_ns": int(edges[k + 1]),
                        "shift_s": _parabolic(grid, rw, jw), "peak_r": float(rw[jw])})
        return out

    def fit(windows: list[dict]) -> tuple[float, float, np.ndarray, np.ndarray]:
        tc = np.array([(w["start_ns"] + w["end_ns"]) / 2 - t0 for w in windows]) / 1e9
        ws = np.array([w["shift_s"] for w in windows])
        slope, icpt = np.polyfit(tc, ws, 1)
        return float(slope), float(icpt), tc, ws - (slope * tc + icpt)

    windows = window_estimates(fs, fine_grid)
    ws = np.array([w["shift_s"] for w in windows])
    spread = float(1.4826 * np.median(np.abs(ws - np.median(ws)))) if len(ws) >= 2 else float("nan")

    drift_ppm, detected, applied, shift = 0.0, False, False, s_fine
    if len(ws) >= 3:
        slope, icpt, tc, resid = fit(windows)
        change = abs(slope) * (tc[-1] - tc[0])
        detected = bool(change > max(DRIFT_MIN_CHANGE_S, 4 * float(np.std(resid))))
        drift_ppm = slope * 1e6
        if sync.drift_auto:
            # refine with the drift applied: the shift at t_ref and the residual slope, twice
            for _ in range(2):
                grid = np.arange(icpt - period, icpt + period + FINE_STEP_S / 2, FINE_STEP_S)
                ds, ev, used = _stream_pass(frames(), geo, grid, window_of, n_win, evidence_shift=icpt,
                                            slope=slope, t_ref_ns=t0)
                rd = ds.r()
                jd = int(np.nanargmax(rd))
                icpt, r_peak = _parabolic(grid, rd, jd), float(rd[jd])
                wd = window_estimates(ds, grid)
                if len(wd) < 3:
                    break
                ds_slope, _, _, resid = fit(wd)
                slope += ds_slope
                windows = wd
            drift_ppm = slope * 1e6
            spread = float(1.4826 * np.median(np.abs(resid - np.median(resid))))
            applied, shift = True, float(icpt)
    if sync.drift_auto and not applied:
        raise _error(session, "clock_drift_ppm", f"only {len(ws)} of {n_win} time windows show a clear peak "
                                                 "(3 needed to fit a drift)")
    est = SyncEstimate(
        shift_s=float(shift),
        drift_ppm=drift_ppm if (applied or detected) else 0.0,
        t_ref_ns=t0,
        peak_r=r_peak,
        contrast=contrast,
        sharpness=sharp,
        spread_s=spread,
        window_ns=(int(stamps[0]), int(stamps[-1])),
        frames_used=used,
        search_s=(float(lo), float(hi)),
        windows=windows,
        drift_applied=applied,
        drift_detected=detected,
    )
    return est, ev  # type: ignore[return-value]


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
