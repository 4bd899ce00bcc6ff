"""One session -> its sample rows and its report, in named steps: read the poses (and estimate "auto"
sync values), store the frames, label every frame at its exposure time, build the rows."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd

from ..dataset.schema import image_path, sample_id, samples_frame
from ..errors import SourceError
from ..geometry import scale_intrinsics
from ..labels import label_frames
from ..session import Session
from ..sources import PoseTrack, open_recording
from ..sync import Evidence, SyncEstimate, estimate_shift, resolve_sync
from .frames import ErrorPolicy, FrameStore, StoredFrames, store_frames
from .report import SessionReport, count_issues


def ingest_session(
    session: Session,
    stage: Path,
    pool: ThreadPoolExecutor,
    size_hw: tuple[int, int],
    quality: int,
    on_error: ErrorPolicy,
    tick: Callable[[int], None],
    inflight: int,
    sync_window: tuple[float, float] | None = None,
) -> tuple[pd.DataFrame, SessionReport]:
    """Store one session's frames under ``stage`` and return its sample rows and its report."""
    rec = open_recording(session)
    try:
        camera, finger = rec.pose_track("camera"), rec.pose_track("finger")
        session, est, evidence = resolve_session_sync(session, camera, finger, rec.frames, sync_window)
        stored = store_frames(rec.frames(), FrameStore(session, stage, size_hw, quality), pool, on_error, tick,
                              inflight)
    finally:
        rec.close()
    check_stored(session, stored)
    frame_index = np.array(stored.index, dtype=np.int64)
    stamps_ns = np.array(stored.t_ns, dtype=np.int64)
    if session.sync.clock_drift_ppm and session.sync.drift_ref_ns is None and len(stamps_ns):
        session = replace(session, sync=replace(session.sync, drift_ref_ns=int(stamps_ns.min())))
    lab = label_frames(session, camera, finger, stamps_ns)
    df = sample_rows(session, size_hw, frame_index, stamps_ns, lab)
    report = SessionReport(
        session.name, frames=len(df) + len(stored.skipped), labelled=int(lab.label_ok.sum()),
        issues=count_issues(lab.label_issue[~lab.label_ok]), skipped=stored.skipped,
        sync_estimate=est.to_dict() if est is not None else None, sync=dict(session.sync.__dict__),
        evidence=evidence)
    return df, report


def resolve_session_sync(session: Session, camera: PoseTrack, finger: PoseTrack, frames: Callable,
                         sync_window: tuple[float, float] | None
                         ) -> tuple[Session, SyncEstimate | None, Evidence | None]:
    """``session`` with its "auto" sync values estimated (:func:`estimate_shift`, more passes over ``frames()``);
    unchanged, with no estimate, when session.toml gives every value."""
    if not session.sync.needs_estimate:
        return session, None, None
    est, evidence = estimate_shift(session, camera, finger, frames, time_range_s=sync_window)
    return replace(session, sync=resolve_sync(session.sync, est)), est, evidence


def check_stored(session: Session, stored: StoredFrames) -> None:
    """A session must give at least one stored frame: no frames at all, or none storable, is an error."""
    if not stored.index and not stored.skipped:
        raise SourceError(f"image topic {session.source.image_topic!r} has no frames", path=session.source_path)
    if not stored.index:
        first = stored.skipped[0]
        raise SourceError(
            f"none of the {len(stored.skipped)} frames could be stored (frame {first['frame_index']}: {first['reason']})",
            path=session.source_path)


def sample_rows(session: Session, size_hw: tuple[int, int], frame_index: np.ndarray, stamps_ns: np.ndarray,
                lab) -> pd.DataFrame:
    """The sample rows (every contract column) of one session's stored frames and their labels
    (:func:`pointdata.labels.label_frames`); intrinsics and pixel positions scaled to the stored size."""
    cam = session.camera
    h, w = size_hw
    fx, fy, cx, cy = scale_intrinsics(cam.fx, cam.fy, cam.cx, cam.cy, (cam.width, cam.height), (w, h))
    sx, sy = w / cam.width, h / cam.height
    n = len(frame_index)
    return samples_frame(n, {
        "sample_id": [sample_id(session.name, int(i)) for i in frame_index],
        "session": session.name,
        "participant": session.participant,
        "environment": session.environment,
        "tags": [list(session.tags)] * n,
        "frame_index": frame_index,
        "t_ns": stamps_ns,
        "exposure_t_ns": lab.exposure_t_ns,
        "image": [image_path(session.name, int(i)) for i in frame_index],
        "width": np.full(n, w, np.int32),
        "height": np.full(n, h, np.int32),
        "fx": fx, "fy": fy, "cx": cx, "cy": cy,
        "x_m": lab.x_m, "y_m": lab.y_m, "z_m": lab.z_m,
        "yaw_deg": lab.yaw_deg, "pitch_deg": lab.pitch_deg, "distance_m": np.where(lab.label_ok, lab.distance_m, np.nan),
        "label_ok": lab.label_ok,
        "label_issue": lab.label_issue,
        "label_issue_detail": lab.label_issue_detail,
        "gap_s": lab.gap_s,
        "u_px": (lab.u_px + 0.5) * sx - 0.5,
        "v_px": (lab.v_px + 0.5) * sy - 0.5,
        "in_view": lab.in_view,
        "in_range": lab.in_range,
        "source_width": np.full(n, cam.width, np.int32),
        "source_height": np.full(n, cam.height, np.int32),
        "mask": pd.Series([None] * n, dtype=object),
        "pointing": pd.Series([None] * n, dtype=object),
        "finger_ang_speed_deg_s": lab.finger_ang_speed_deg_s,
        "finger_speed_m_s": lab.finger_speed_m_s,
        "mocap_error_m": lab.mocap_error_m,
        "quasi_static": lab.quasi_static,
    })
