"""Sessions -> dataset: every image frame becomes one sample, labelled at its exposure time.

Streaming: poses (small) are read first; frames are then streamed once, decoded, resized and
re-encoded by a bounded thread pool (OpenCV releases the GIL), and labelled in batches.
Memory stays flat in the number of frames, apart from one small row per frame.
"""

from __future__ import annotations

from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Literal

import cv2
import numpy as np
import pandas as pd

from .dataset.reader import read_samples
from .dataset.schema import DEFAULT_SIZE_HW, IMAGES_DIR, DatasetInfo, image_path, sample_id
from .dataset.writer import StagedWrite, now_iso
from .errors import PointdataError, SourceError
from .geometry import scale_intrinsics
from .labels import label_frames
from .session import Session, load_session
from .sources import Frame, open_recording

ErrorPolicy = Literal["raise", "skip"]
BATCH = 256


@dataclass
class SessionReport:
    session: str
    frames: int = 0
    labelled: int = 0
    issues: dict[str, int] = field(default_factory=dict)
    skipped: list[dict] = field(default_factory=list)  # frames that could not be stored (policy "skip")


@dataclass
class IngestReport:
    dataset: Path
    sessions: list[SessionReport]
    total_samples: int

    def summary(self) -> str:
        lines = []
        for s in self.sessions:
            iss = ", ".join(f"{k}: {v}" for k, v in sorted(s.issues.items())) or "none"
            lines.append(f"{s.session}: {s.frames} frames, {s.labelled} labelled (label_ok), unlabelled by reason: {iss}")
            if s.skipped:
                lines.append(f"  {len(s.skipped)} frames skipped (not stored): first: {s.skipped[0]}")
        lines.append(f"dataset {self.dataset}: {self.total_samples} samples")
        return "\n".join(lines)


def _issue_kind(issue: str) -> str:
    """'finger gap 0.083s > 0.050s; camera untracked' -> 'camera untracked, finger gap' (for counting)."""
    parts = sorted(" ".join(p.split()[:2]) for p in issue.split("; "))
    return ", ".join(parts)


class _FrameStore:
    """Decode -> resize -> JPEG-encode -> write, for one frame. Runs in worker threads."""

    def __init__(self, session: Session, stage: Path, size_hw: tuple[int, int], quality: int):
        self.session, self.stage = session, stage
        self.h, self.w = size_hw
        self.params = [cv2.IMWRITE_JPEG_QUALITY, int(quality)]
        (stage / IMAGES_DIR / session.name).mkdir(parents=True, exist_ok=True)

    def __call__(self, frame: Frame) -> tuple[int, int]:
        img = frame.decode()
        h0, w0 = img.shape[:2]
        cam = self.session.camera
        if (w0, h0) != (cam.width, cam.height):
            raise SourceError(
                f"image is {w0}x{h0} but session.toml [camera] says {cam.width}x{cam.height}",
                path=frame.origin or None,
                item=f"frame {frame.index}",
            )
        if img.ndim == 2:
            img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
        if (w0, h0) != (self.w, self.h):
            interp = cv2.INTER_AREA if self.w < w0 else cv2.INTER_LINEAR
            img = cv2.resize(img, (self.w, self.h), interpolation=interp)
        ok, buf = cv2.imencode(".jpg", img, self.params)
        if not ok:
            raise PointdataError("JPEG encoding failed", item=f"frame {frame.index}")
        (self.stage / image_path(self.session.name, frame.index)).write_bytes(buf.tobytes())
        return w0, h0


def _ingest_session(
    session: Session,
    stage: Path,
    pool: ThreadPoolExecutor,
    size_hw: tuple[int, int],
    quality: int,
    on_error: ErrorPolicy,
    tick: Callable[[int], None],
    inflight: int,
) -> tuple[pd.DataFrame, SessionReport]:
    rec = open_recording(session)
    try:
        camera = rec.pose_track("camera")
        finger = rec.pose_track("finger")
        store = _FrameStore(session, stage, size_hw, quality)
        report = SessionReport(session.name)
        idx: list[int] = []
        stamps: list[int] = []
        pending: list[tuple[Frame, Future]] = []

        def drain(limit: int) -> None:
            while len(pending) > limit:
                frame, fut = pending.pop(0)
                try:
                    fut.result()
                    idx.append(frame.index)
                    stamps.append(frame.t_ns)
                except PointdataError as err:
                    if on_error == "raise":
                        raise
                    report.skipped.append({"frame_index": frame.index, "t_ns": frame.t_ns, "reason": err.detail})
                tick(1)

        for frame in rec.frames():
            pending.append((frame, pool.submit(store, frame)))
            drain(inflight)
        drain(0)
    except BaseException:
        for _, fut in locals().get("pending", []):
            fut.cancel()
        raise
    finally:
        close = getattr(rec, "close", None)
        if close:
            close()

    if not idx and not report.skipped:
        raise SourceError(f"image topic {session.source.image_topic!r} has no frames", path=session.source_path)
    frame_index = np.array(idx, dtype=np.int64)
    stamps_ns = np.array(stamps, dtype=np.int64)
    lab = label_frames(session, camera, finger, stamps_ns)
    cam = session.camera
    h, w = size_hw
    fx, fy, cx, cy = scale_intrinsics(cam.fx, cam.fy, cam.cx, cam.cy, (cam.width, cam.height), (w, h))
    sx, sy = w / cam.width, h / cam.height
    n = len(frame_index)
    df = pd.DataFrame({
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
        "gap_s": lab.gap_s,
        "u_px": (lab.u_px + 0.5) * sx - 0.5,
        "v_px": (lab.v_px + 0.5) * sy - 0.5,
        "in_view": lab.in_view,
        "in_range": lab.in_range,
        "source_width": np.full(n, cam.width, np.int32),
        "source_height": np.full(n, cam.height, np.int32),
        "mask": pd.Series([None] * n, dtype=object),
        "pointing": pd.Series([None] * n, dtype=object),
    })
    report.frames = n + len(report.skipped)
    report.labelled = int(lab.label_ok.sum())
    for iss in lab.label_issue[~lab.label_ok]:
        k = _issue_kind(iss)
        report.issues[k] = report.issues.get(k, 0) + 1
    return df, report


def ingest(
    sessions: Iterable[str | Path | Session],
    out: str | Path,
    *,
    size_hw: tuple[int, int] = DEFAULT_SIZE_HW,
    jpeg_quality: int = 95,
    workers: int | None = None,
    on_error: ErrorPolicy = "raise",
    progress: bool = True,
) -> IngestReport:
    """Ingest session folders into the dataset at ``out`` (created if absent).

    Re-ingesting a session replaces its rows (same sample ids; masks and pointing labels already
    set on those ids are kept). ``on_error="skip"`` stores the frames it can and lists the others
    in pointdata.json; the default raises, leaving the dataset untouched.
    """
    from tqdm.auto import tqdm

    loaded = [s if isinstance(s, Session) else load_session(s) for s in sessions]
    if not loaded:
        raise PointdataError("no sessions given")
    names = [s.name for s in loaded]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise PointdataError(f"session name {dup[0]!r} given twice (set `session = \"...\"` in session.toml)")
    h, w = size_hw
    if h <= 0 or w <= 0:
        raise PointdataError(f"image size must be positive, got {h}x{w}")
    out = Path(out)

    counts = []
    for s in loaded:  # fail fast on bad recordings, before any work
        rec = open_recording(s)
        counts.append(rec.frame_count() or 0)
        getattr(rec, "close", lambda: None)()

    workers = workers or min(8, (len(__import__("os").sched_getaffinity(0)) or 1) + 1)
    with StagedWrite(out) as staged:
        info = DatasetInfo.load(out) if staged.existing else DatasetInfo(image_height=h, image_width=w)
        if (info.image_height, info.image_width) != (h, w):
            raise PointdataError(
                f"dataset stores {info.image_height}x{info.image_width} images; ingest was asked for {h}x{w}", path=out
            )
        frames, reports = [], []
        with tqdm(total=sum(counts) or None, unit="frame", desc="ingest", disable=not progress) as bar, \
                ThreadPoolExecutor(max_workers=workers) as pool:
            for s in loaded:
                bar.set_postfix_str(s.name)
                df, rep = _ingest_session(s, staged.stage, pool, size_hw, jpeg_quality, on_error, bar.update, 4 * workers)
                frames.append(df)
                reports.append(rep)
        new = pd.concat(frames, ignore_index=True)
        if staged.existing:
            old = read_samples(out)
            keep_cols = ("mask", "pointing")
            carried = old[old["session"].isin(names)].set_index("sample_id")
            for c in keep_cols:  # annotations on re-ingested samples survive
                if c in carried:
                    new[c] = new["sample_id"].map(carried[c].dropna()).astype(object).where(lambda v: v.notna(), None)
            extra = [c for c in old.columns if c not in new.columns]
            for c in extra:
                new[c] = new["sample_id"].map(carried[c]) if c in carried else None
            samples = pd.concat([old[~old["session"].isin(names)], new], ignore_index=True)
        else:
            samples = new
        for s, rep in zip(loaded, reports):
            info.sessions[s.name] = {
                **s.to_dict(),
                "source_path": str(s.source_path),
                "ingested_at": now_iso(),
                "frames": rep.frames,
                "labelled": rep.labelled,
                "unlabelled_by_reason": rep.issues,
                "skipped_frames": rep.skipped,
            }
        staged.commit(samples, info, names)
    return IngestReport(out, reports, len(samples))
