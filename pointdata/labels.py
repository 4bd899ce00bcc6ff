"""Labels for a batch of frames: sync (interpolation) + geometry (the pointing label) + quality.

The one place where a session's constants meet the poses; ingest and synth truth checks call it.
Quality (docs/quality.md): the pointing direction's angular speed and the fingertip's linear
speed in the camera frame, by central differences of the label at t +- SPEED_STEP_S; the
source's MoCap error where it has one; and ``label_ok`` with the [quality] thresholds applied.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import Poses, angle_between_deg, label_from_poses, project_points, to_optical
from .session import QualityConfig, Session
from .sources.base import PoseTrack
from .sync import interpolate

# The paper's training ranges (docs/CONVENTIONS.md): outside them a sample is flagged, not dropped.
YAW_RANGE_DEG = (-125.0, 125.0)
DISTANCE_RANGE_M = (0.5, 5.0)
SPEED_STEP_S = 0.005  # half-step of the central difference for the speeds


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
    label_issue: np.ndarray  # object: None where ok, else fixed reason codes ("finger gap; fast speed")
    gap_s: np.ndarray  # the larger spacing of the MoCap samples used (camera body, finger body)
    u_px: np.ndarray  # fingertip projected into the recorded image (with distortion)
    v_px: np.ndarray
    in_view: np.ndarray
    in_range: np.ndarray
    finger_ang_speed_deg_s: np.ndarray | None = None  # NaN where no pose
    finger_speed_m_s: np.ndarray | None = None
    mocap_error_m: np.ndarray | None = None  # NaN where the source gives none
    quasi_static: np.ndarray | None = None  # bool; False where no label
    label_issue_detail: np.ndarray | None = None  # object: the reasons with their numbers ("finger gap 0.083s > 0.050s")

    def columns(self) -> dict[str, np.ndarray]:
        return dict(self.__dict__)


def _poses_ok(session: Session, camera: PoseTrack, finger: PoseTrack, t: np.ndarray):
    cam = interpolate(camera, t, session.sync.max_gap_s)
    fin = interpolate(finger, t, session.sync.max_gap_s)
    return cam, fin, cam.ok & fin.ok


def _label(session: Session, cam, fin, ok: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) fingertip and (N, 3) unit direction in the camera frame; NaN where not ``ok``."""
    n = len(ok)
    p, d = np.full((n, 3), np.nan), np.full((n, 3), np.nan)
    if ok.any():
        cal = session.calibration
        oic = cal.optical_in_camera_body
        lab = label_from_poses(
            Poses(cam.poses.t[ok], cam.poses.q[ok]),
            Poses(fin.poses.t[ok], fin.poses.q[ok]),
            Poses.of(oic),
            np.array(cal.fingertip_offset_m),
            np.array(cal.finger_axis),
        )
        p[ok], d[ok] = lab.p, lab.d
    return p, d


def _speeds(session: Session, camera: PoseTrack, finger: PoseTrack, t: np.ndarray, p: np.ndarray, d: np.ndarray):
    """Angular speed (deg/s) of d and linear speed (m/s) of p at t: central difference over
    t +- SPEED_STEP_S, one-sided where only one neighbour has a pose, NaN where neither."""
    h = int(SPEED_STEP_S * 1e9)
    sides = []
    for dt in (-h, h):
        c, f, ok = _poses_ok(session, camera, finger, t + dt)
        sides.append(_label(session, c, f, ok))
    (pa, da), (pb, db) = sides
    both = np.isfinite(pa[:, 0]) & np.isfinite(pb[:, 0])
    lo = np.where(both[:, None], pa, np.where(np.isfinite(pa[:, :1]), pa, p))
    hi = np.where(both[:, None], pb, np.where(np.isfinite(pb[:, :1]), pb, p))
    dlo = np.where(both[:, None], da, np.where(np.isfinite(da[:, :1]), da, d))
    dhi = np.where(both[:, None], db, np.where(np.isfinite(db[:, :1]), db, d))
    span = np.where(both, 2 * SPEED_STEP_S, SPEED_STEP_S)
    with np.errstate(invalid="ignore"):
        lin = np.linalg.norm(hi - lo, axis=1) / span
        ang = angle_between_deg(dlo, dhi) / span
    bad = ~np.isfinite(p[:, 0])
    lin[bad], ang[bad] = np.nan, np.nan
    return ang, lin


def _error_at(track: PoseTrack, t: np.ndarray) -> np.ndarray | None:
    """The larger of the source's error at the two samples around each t (NaN outside), or None."""
    err = getattr(track, "error_m", None)
    if err is None:
        return None
    err = np.asarray(err, float)
    ts = track.t_ns
    r = np.clip(np.searchsorted(ts, t, side="left"), 0, len(ts) - 1)
    left = np.clip(np.where(ts[r] == t, r, r - 1), 0, len(ts) - 1)
    out = np.fmax(err[left], err[r])
    out[(t < ts[0]) | (t > ts[-1])] = np.nan
    return out


def label_frames(session: Session, camera: PoseTrack, finger: PoseTrack, stamps_ns: np.ndarray) -> FrameLabels:
    """Label frames stamped ``stamps_ns`` (camera clock) from the two bodies' tracks.

    ``label_ok`` is true where both poses interpolate (docs/CONVENTIONS.md "Time alignment") and every
    check enabled in the session's [quality] table passes; ``label_issue`` names each failure.
    """
    t = session.sync.exposure_ns(stamps_ns)
    cam, fin, ok = _poses_ok(session, camera, finger, t)
    n = len(t)
    issue = np.full(n, None, dtype=object)
    for i in np.flatnonzero(~ok):
        parts = [f"{body} {iv.issue[i]}" for body, iv in (("camera", cam), ("finger", fin)) if not iv.ok[i]]
        issue[i] = "; ".join(parts)

    p_cam, d_cam = _label(session, cam, fin, ok)
    x = np.full((n, 5), np.nan)
    p_opt = np.full((n, 3), np.nan)
    if ok.any():
        from .geometry import yaw_pitch_from_direction

        yaw, pitch = yaw_pitch_from_direction(d_cam[ok])
        x[ok] = np.column_stack([p_cam[ok], yaw, pitch])
        p_opt[ok] = to_optical(p_cam[ok])

    c = session.camera
    front = ok & (p_opt[:, 2] > 1e-6)
    uv = project_points(p_opt, c.matrix, c.distortion)
    in_view = front & (uv[:, 0] >= -0.5) & (uv[:, 0] <= c.width - 0.5) & (uv[:, 1] >= -0.5) & (uv[:, 1] <= c.height - 0.5)
    dist = np.linalg.norm(x[:, :3], axis=1)
    in_range = (
        ok
        & (x[:, 3] >= YAW_RANGE_DEG[0])
        & (x[:, 3] <= YAW_RANGE_DEG[1])
        & (dist >= DISTANCE_RANGE_M[0])
        & (dist <= DISTANCE_RANGE_M[1])
    )
    ang, lin = _speeds(session, camera, finger, t, p_cam, d_cam)
    errs = [e for e in (_error_at(camera, t), _error_at(finger, t)) if e is not None]
    err = np.fmax.reduce(errs) if errs else np.full(n, np.nan)
    q = session.quality
    label_ok = ok & _apply_quality(q, issue, ok, ang, lin, err, in_view, in_range, x[:, 3], dist)
    quasi = label_ok & (ang <= q.quasi_static_deg_s) & (lin <= q.quasi_static_m_s)
    # the contract: no label values where there is no valid label (a [quality] rejection included)
    x[~label_ok] = np.nan
    dist = np.where(label_ok, dist, np.nan)
    return FrameLabels(
        exposure_t_ns=t,
        x_m=x[:, 0],
        y_m=x[:, 1],
        z_m=x[:, 2],
        yaw_deg=x[:, 3],
        pitch_deg=x[:, 4],
        distance_m=dist,
        label_ok=label_ok,
        label_issue=np.array([issue_codes(v) for v in issue], dtype=object),
        gap_s=np.fmax(cam.gap_s, fin.gap_s),
        u_px=uv[:, 0],
        v_px=uv[:, 1],
        in_view=in_view,
        in_range=in_range,
        finger_ang_speed_deg_s=ang,
        finger_speed_m_s=lin,
        mocap_error_m=err,
        quasi_static=quasi,
        label_issue_detail=issue,
    )


def issue_code(reason: str) -> str:
    """The fixed code of one reason: 'finger gap 0.083s > 0.050s' -> 'finger gap',
    'fast speed 1.62 m/s > 1.5' -> 'fast speed', 'out_of_range yaw=-131.2 distance=2.10' -> 'out_of_range'."""
    w = reason.split()
    code = " ".join(w[:2]) if w and w[0] in ("camera", "finger", "fast") else (w[0] if w else "")
    # lost tracking sent as a (0, 0, 0, 0) quaternion is a reason of its own (a fixed code, no numbers)
    return code + " (zero quaternion)" if reason.endswith("(zero quaternion)") else code


def issue_codes(detail: str | None) -> str | None:
    """``label_issue`` from ``label_issue_detail``: each reason's code, in order, joined by '; '."""
    if detail is None:
        return None
    return "; ".join(issue_code(p) for p in detail.split("; "))


def _apply_quality(q: QualityConfig, issue: np.ndarray, ok: np.ndarray, ang: np.ndarray, lin: np.ndarray,
                   err: np.ndarray, in_view: np.ndarray, in_range: np.ndarray, yaw: np.ndarray,
                   dist: np.ndarray) -> np.ndarray:
    """The [quality] checks on frames that have poses: returns pass/fail, appends reasons to ``issue``.

    Reasons (first word counts in reports): ``fast angular_speed 132.0 deg/s > 100``,
    ``fast speed 1.31 m/s > 1``, ``mocap_error 0.0021 m > 0.001``, ``out_of_view``,
    ``out_of_range yaw=-131.2 distance=2.10``. A check whose value is unknown (NaN) passes.
    """
    checks: list[tuple[np.ndarray, object]] = []
    with np.errstate(invalid="ignore"):
        if q.max_angular_speed_deg_s is not None:
            lim = q.max_angular_speed_deg_s
            checks.append((ang > lim, lambda i: f"fast angular_speed {ang[i]:.1f} deg/s > {lim:g}"))
        if q.max_speed_m_s is not None:
            lim_m = q.max_speed_m_s
            checks.append((lin > lim_m, lambda i: f"fast speed {lin[i]:.2f} m/s > {lim_m:g}"))
        if q.max_mocap_error_m is not None:
            lim_e = q.max_mocap_error_m
            checks.append((err > lim_e, lambda i: f"mocap_error {err[i]:.4f} m > {lim_e:g}"))
    if q.require_in_view:
        checks.append((~in_view, lambda i: "out_of_view"))
    if q.require_in_range:
        checks.append((~in_range, lambda i: f"out_of_range yaw={yaw[i]:.1f} distance={dist[i]:.2f}"))
    passed = np.ones(len(ok), bool)
    for fails, why in checks:
        fails = fails & ok
        passed &= ~fails
        for i in np.flatnonzero(fails):
            issue[i] = why(i) if issue[i] is None else f"{issue[i]}; {why(i)}"
    return passed
