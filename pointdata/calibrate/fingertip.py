"""``fingertip_offset_m`` and ``finger_axis`` in the finger rigid body frame.

Fingertip offset, pivot method: the fingertip rests in a small divot (a dimple in a block, a cup
screw head) while the hand rocks about it. Every finger body pose (R_i, t_i) (finger_body_in_world)
then maps the unknown offset p to the same unknown world point c:

    R_i p + t_i = c   ->   [R_i  -I] [p; c] = -t_i     (linear least squares over all samples)

The RMS of ``R_i p + t_i - c`` is the fit's residual (tip slipping, soft tissue, MoCap noise). If
the hand turns about one axis only, p is free along that axis: such a recording is rejected.
Alternative: a tip marker tracked on its own (a one-marker body or labelled marker at the tip):
p = mean of R_i^T (m_i - t_i).

Finger axis, pointing method: the person points at a target the MoCap tracks (or a surveyed world
point) from several places 1-3 m away. The direction from the fingertip to the target, expressed
in the finger body frame, is the axis:  a_i = R_i^T normalise(target_i - (t_i + R_i p)),
axis = normalise(mean a_i); its RMS angle is how steadily the person points. This defines the axis
as where the person *aims*, which is what the pointing label means.

Conventions: docs/CONVENTIONS.md (metres, quaternions xyzw, ``finger_body_in_world`` poses).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from ..sources.base import PoseTrack
from ..sync import interpolate
from .errors import CalibrationError
from .geometry import rotation_spread_deg

PIVOT_HINT = ("record a pivot: rest the fingertip in a small divot and rock the hand about it in two directions "
              "(left-right and forward-back, 20-40 degrees each) for 10-20 s, keeping the tip still")
POINTING_HINT = ("record pointing: point the finger at the target from 10+ places 1-3 m away, holding each aim "
                 "for a second")


@dataclass
class PivotResult:
    fingertip_offset_m: tuple[float, float, float]  # finger body frame
    pivot_point_m: tuple[float, float, float]  # world frame
    rms_mm: float
    max_mm: float
    samples: int  # samples used (tracked, not rejected as slips)
    rejected: int  # samples dropped as slips (residual > 3 x RMS and > 2 mm)
    spread_deg: tuple[float, float, float]
    t_ns: np.ndarray = field(repr=False)
    residuals_mm: np.ndarray = field(repr=False)  # (samples,)

    def summary(self) -> str:
        p = self.fingertip_offset_m
        return (f"pivot: {self.samples} samples ({self.rejected} dropped as slips), rotation spread "
                f"{self.spread_deg[0]:.1f} / {self.spread_deg[1]:.1f} / {self.spread_deg[2]:.1f} deg RMS\n"
                f"fingertip_offset_m [{p[0]:.5f}, {p[1]:.5f}, {p[2]:.5f}]  (|p| = {1000 * np.linalg.norm(p):.1f} mm)\n"
                f"pivot residual RMS {self.rms_mm:.3f} mm, max {self.max_mm:.3f} mm")

    def to_dict(self) -> dict:
        return {"fingertip_offset_m": list(self.fingertip_offset_m), "pivot_point_m": list(self.pivot_point_m),
                "rms_mm": self.rms_mm, "max_mm": self.max_mm, "samples": self.samples, "rejected": self.rejected,
                "spread_deg": list(self.spread_deg)}


@dataclass
class AxisResult:
    finger_axis: tuple[float, float, float]  # unit, finger body frame
    rms_deg: float
    max_deg: float
    samples: int
    rejected: int
    median_distance_m: float
    t_ns: np.ndarray = field(repr=False)
    residuals_deg: np.ndarray = field(repr=False)

    def summary(self) -> str:
        a = self.finger_axis
        return (f"pointing: {self.samples} samples ({self.rejected} dropped), median distance to target "
                f"{self.median_distance_m:.2f} m\n"
                f"finger_axis [{a[0]:.5f}, {a[1]:.5f}, {a[2]:.5f}]\n"
                f"aim residual RMS {self.rms_deg:.3f} deg, max {self.max_deg:.3f} deg")

    def to_dict(self) -> dict:
        return {"finger_axis": list(self.finger_axis), "rms_deg": self.rms_deg, "max_deg": self.max_deg,
                "samples": self.samples, "rejected": self.rejected, "median_distance_m": self.median_distance_m}


def _window(track: PoseTrack, window_s: tuple[float, float] | None) -> np.ndarray:
    ok = track.valid.copy()
    if window_s is not None:
        t = (track.t_ns - track.t_ns[0]) / 1e9
        ok &= (t >= window_s[0]) & (t <= window_s[1])
    return ok


def pivot_calibration(track: PoseTrack, *, window_s: tuple[float, float] | None = None, min_samples: int = 30,
                      min_spread_deg: float = 3.0, max_rms_mm: float = 5.0) -> PivotResult:
    """Fingertip offset from a pivot recording (see module docstring). ``window_s``: seconds from the start."""
    ok = _window(track, window_s)
    n = int(ok.sum())
    if n < min_samples:
        raise CalibrationError(f"only {n} tracked finger poses in the pivot recording (need {min_samples}+); "
                               + PIVOT_HINT, item=track.name)
    R = Rotation.from_quat(track.rotation_xyzw[ok])
    t = track.position_m[ok]
    t_ns = track.t_ns[ok]
    spread = rotation_spread_deg(R)
    if spread[1] < min_spread_deg:
        raise CalibrationError(
            f"degenerate pivot: the hand turned about one axis only (rotation spread {spread[0]:.1f} / "
            f"{spread[1]:.1f} / {spread[2]:.1f} deg RMS about the principal axes), so the offset along that axis "
            "is not determined; " + PIVOT_HINT, item=track.name)
    use = np.ones(n, bool)
    rejected = 0
    for _ in range(2):
        p, c, res = _solve_pivot(R[use], t[use])
        all_res = np.linalg.norm(R.apply(p) + t - c, axis=1)
        rms = float(np.sqrt(np.mean(all_res[use] ** 2)))
        new = all_res <= max(3 * rms, 0.002)
        if new.sum() < min_samples or np.array_equal(new, use):
            break
        use = new
        rejected = int((~use).sum())
    p, c, _ = _solve_pivot(R[use], t[use])
    res = np.linalg.norm(R[use].apply(p) + t[use] - c, axis=1) * 1000
    rms = float(np.sqrt(np.mean(res ** 2)))
    if rms > max_rms_mm:
        raise CalibrationError(f"pivot residual {rms:.1f} mm RMS: the fingertip did not stay in one place (is this a "
                               "pivot recording, or give --window for its pivot part?); " + PIVOT_HINT, item=track.name)
    return PivotResult(tuple(float(v) for v in p), tuple(float(v) for v in c), float(np.sqrt(np.mean(res ** 2))),
                       float(res.max()), int(use.sum()), rejected, tuple(float(s) for s in spread), t_ns[use], res)


def _solve_pivot(R: Rotation, t: np.ndarray):
    m = R.as_matrix()
    n = len(t)
    A = np.zeros((3 * n, 6))
    A[:, :3] = m.reshape(3 * n, 3)
    A[:, 3:] = -np.tile(np.eye(3), (n, 1))
    x, *_ = np.linalg.lstsq(A, -t.reshape(-1), rcond=None)
    return x[:3], x[3:], None


def offset_from_tip_marker(finger: PoseTrack, marker: PoseTrack, *, max_gap_s: float = 0.05) -> PivotResult:
    """Fingertip offset from a marker at the tip tracked on its own: mean of R_i^T (m_i - t_i)."""
    ok = finger.valid
    it = interpolate(marker, finger.t_ns[ok], max_gap_s)
    if it.ok.sum() < 10:
        raise CalibrationError(f"only {int(it.ok.sum())} finger poses have a tip-marker sample; record the marker "
                               "and the finger body together for a few seconds", item=marker.name)
    R = Rotation.from_quat(finger.rotation_xyzw[ok][it.ok])
    t = finger.position_m[ok][it.ok]
    m = it.poses.t[it.ok]
    local = R.inv().apply(m - t)
    p = local.mean(axis=0)
    res = np.linalg.norm(local - p, axis=1) * 1000
    spread = rotation_spread_deg(R)
    return PivotResult(tuple(float(v) for v in p), tuple(float(v) for v in m.mean(axis=0)),
                       float(np.sqrt(np.mean(res ** 2))), float(res.max()), len(res), 0,
                       tuple(float(s) for s in spread), finger.t_ns[ok][it.ok], res)


def axis_from_pointing(finger: PoseTrack, target: PoseTrack | np.ndarray, fingertip_offset_m, *,
                       window_s: tuple[float, float] | None = None, max_gap_s: float = 0.05,
                       min_distance_m: float = 0.5, min_samples: int = 30) -> AxisResult:
    """Finger axis from pointing at a target (a pose track, or a fixed world point (3,)). See module docstring."""
    ok = _window(finger, window_s)
    t_ns = finger.t_ns[ok]
    if isinstance(target, PoseTrack):
        it = interpolate(target, t_ns, max_gap_s)
        tgt = it.poses.t
        have = it.ok
    else:
        tgt = np.tile(np.asarray(target, float).reshape(3), (len(t_ns), 1))
        have = np.ones(len(t_ns), bool)
    R = Rotation.from_quat(finger.rotation_xyzw[ok][have])
    tip = finger.position_m[ok][have] + R.apply(np.asarray(fingertip_offset_m, float))
    tgt = tgt[have]
    t_ns = t_ns[have]
    if len(t_ns) < min_samples:
        raise CalibrationError(f"only {len(t_ns)} finger poses with the target tracked (need {min_samples}+); "
                               + POINTING_HINT, item=finger.name)
    v = tgt - tip
    dist = np.linalg.norm(v, axis=1)
    far = dist >= min_distance_m
    if far.sum() < min_samples:
        raise CalibrationError(f"the fingertip was closer than {min_distance_m} m to the target in "
                               f"{int((~far).sum())} of {len(far)} samples: the aim is not measurable that close; "
                               + POINTING_HINT, item=finger.name)
    a = R[far].inv().apply(v[far] / dist[far, None])
    use = np.ones(len(a), bool)
    axis = a.mean(axis=0)
    for _ in range(2):
        axis = a[use].mean(axis=0)
        axis /= np.linalg.norm(axis)
        ang = np.degrees(np.arccos(np.clip(a @ axis, -1, 1)))
        rms = float(np.sqrt(np.mean(ang[use] ** 2)))
        new = ang <= max(3 * rms, 1.0)
        if new.sum() < min_samples or np.array_equal(new, use):
            break
        use = new
    axis = a[use].mean(axis=0)
    axis /= np.linalg.norm(axis)
    ang = np.degrees(np.arccos(np.clip(a[use] @ axis, -1, 1)))
    return AxisResult(tuple(float(x) for x in axis), float(np.sqrt(np.mean(ang ** 2))), float(ang.max()),
                      int(use.sum()), int((~use).sum()) + int((~far).sum()), float(np.median(dist[far])),
                      t_ns[far][use], ang)
