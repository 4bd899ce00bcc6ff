"""Time alignment: pose interpolation at exposure times (docs/CONVENTIONS.md "Time alignment").

Convention: the exposure time of a frame stamped ``t_stamp`` (camera clock) is, in the MoCap clock,
``t = t_stamp - latency_s - clock_offset_s`` (see :meth:`pointdata.session.SyncConfig.exposure_ns`).
Positions are interpolated linearly and rotations by SLERP (shortest arc) between the MoCap sample
at or before t and the one at or after t. A frame exactly on a sample uses that sample alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..geometry import Poses
from ..sources.base import PoseTrack

# Reasons a frame gets no label (label_issue holds one or more, joined by "; ").
ISSUE_OUTSIDE = "outside_recording"
ISSUE_UNTRACKED = "untracked"
ISSUE_ZERO_QUATERNION = "untracked (zero quaternion)"  # the source sent (0, 0, 0, 0): lost tracking
ISSUE_GAP = "gap"


@dataclass(frozen=True)
class Interpolated:
    """Poses of one body at N query times. Rows where ``ok`` is False hold NaN."""

    poses: Poses
    ok: np.ndarray  # (N,) bool
    issue: np.ndarray  # (N,) object: None or the reason ("outside_recording", "untracked", "gap 0.083s")
    gap_s: np.ndarray  # (N,) spacing of the two samples used; NaN outside the recording


def interpolate(track: PoseTrack, t_ns: np.ndarray, max_gap_s: float) -> Interpolated:
    """Interpolate ``track`` at times ``t_ns`` (MoCap clock, int64 ns), vectorised.

    A time gets no pose when it lies outside the track, when either bracketing sample is
    untracked (NaN), or when the bracketing samples are more than ``max_gap_s`` apart.
    """
    t_ns = np.asarray(t_ns, dtype=np.int64)
    ts = track.t_ns
    n, m = len(ts), len(t_ns)
    right = np.searchsorted(ts, t_ns, side="left")
    exact = (right < n) & (ts[np.minimum(right, n - 1)] == t_ns)
    left = np.where(exact, right, right - 1)
    inside = (left >= 0) & (right < n)
    li, ri = np.clip(left, 0, n - 1), np.clip(right, 0, n - 1)
    gap_ns = np.where(inside, ts[ri] - ts[li], -1)
    gap_s = np.where(inside, gap_ns / 1e9, np.nan)
    valid = track.valid
    tracked = valid[li] & valid[ri]
    close = gap_s <= max_gap_s + 1e-12
    ok = inside & tracked & close

    issue = np.full(m, None, dtype=object)
    issue[~inside] = ISSUE_OUTSIDE
    sel = inside & ~tracked
    issue[sel] = ISSUE_UNTRACKED
    zq = getattr(track, "zero_quaternion", None)
    if zq is not None:
        issue[sel & (zq[li] | zq[ri])] = ISSUE_ZERO_QUATERNION
    for i in np.flatnonzero(inside & tracked & ~close):
        issue[i] = f"{ISSUE_GAP} {gap_s[i]:.3f}s > {max_gap_s:.3f}s"

    pos = np.full((m, 3), np.nan)
    quat = np.full((m, 4), np.nan)
    if ok.any():
        a_i, b_i = li[ok], ri[ok]
        span = (ts[b_i] - ts[a_i]).astype(float)
        alpha = np.divide((t_ns[ok] - ts[a_i]).astype(float), span, out=np.zeros_like(span), where=span > 0)
        pa, pb = track.position_m[a_i], track.position_m[b_i]
        pos[ok] = pa + (pb - pa) * alpha[:, None]
        ra = Rotation.from_quat(track.rotation_xyzw[a_i])
        rb = Rotation.from_quat(track.rotation_xyzw[b_i])
        delta = (ra.inv() * rb).as_rotvec()  # shortest arc: angle in [0, pi]
        quat[ok] = (ra * Rotation.from_rotvec(delta * alpha[:, None])).as_quat()
    return Interpolated(Poses(pos, quat), ok, issue, gap_s)
