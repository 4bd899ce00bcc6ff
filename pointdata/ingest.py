"""Sessions -> dataset: every image frame becomes one sample, labelled at its exposure time.

Streaming: poses (small) are read first; frames are then streamed once, decoded, resized and
re-encoded by a bounded thread pool (OpenCV releases the GIL); the labels of a session are then
computed in one vectorised pass over all its frame stamps.
Memory stays flat in the number of frames, apart from one small row per frame.

Sessions with ``[sync]`` values "auto" are first estimated (:mod:`pointdata.sync.estimate`: two
more streaming passes). ``jobs > 1`` ingests sessions in parallel worker processes, each writing
its images into the same staging folder; the rows come back to this process, which commits once.
"""

from __future__ import annotations

import os
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable, Iterable, Literal

import cv2
import numpy as np
import pandas as pd

from .dataset.annotations import ANNOTATION_COLUMNS, carry_annotations
from .dataset.reader import read_samples
from .dataset.schema import (COLUMNS, DEFAULT_SIZE_HW, IMAGES_DIR, TOOL_COLUMNS, DatasetInfo, SessionRecord, image_path,
                             sample_id, samples_frame)
from .dataset.lock import writer_lock
from .dataset.writer import StagedWrite, now_iso
from .errors import PointdataError, SourceError
from .geometry import scale_intrinsics
from .labels import label_frames
from .session import Session, load_session
from .sources import Frame, open_recording
from .sync import Evidence, SyncEstimate, estimate_shift, resolve_sync, write_evidence

SYNC_DIR = "sync"  # DATASET/sync/<session>.parquet: the evidence of an estimated shift


def salvage_mcap(src: Path, dst: Path) -> dict:
    """Copy the readable start of a damaged MCAP ``src`` into a well-formed ``dst``.

    Reads records with mcap's non-seeking stream reader (no footer or summary needed) until the
    first error, so a file cut short keeps every complete chunk before the cut. Returns where it
    stopped: ``{"messages", "last_log_time_ns", "stopped_at_byte", "size_bytes", "reason"}``.
    """
    from mcap.records import Channel, Header, Message, Schema
    from mcap.stream_reader import StreamReader
    from mcap.writer import Writer

    n, last, reason, good = 0, None, "end of file", 0
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    with open(src, "rb") as f, open(dst, "wb") as g:
        w = Writer(g)
        started = False
        try:
            for rec in StreamReader(f, skip_magic=False).records:
                if isinstance(rec, Header):
                    w.start(rec.profile, rec.library)
                    started = True
                elif not started:
                    continue
                elif isinstance(rec, Schema):
                    schema_ids[rec.id] = w.register_schema(rec.name, rec.encoding, rec.data)
                elif isinstance(rec, Channel):
                    channel_ids[rec.id] = w.register_channel(rec.topic, rec.message_encoding,
                                                             schema_ids.get(rec.schema_id, 0), dict(rec.metadata))
                elif isinstance(rec, Message) and rec.channel_id in channel_ids:
                    w.add_message(channel_ids[rec.channel_id], rec.log_time, rec.data, rec.publish_time, rec.sequence)
                    n += 1
                    last = int(rec.log_time)
                    good = f.tell()  # end of the last record read whole (a chunk is read at once)
        except Exception as err:  # the damage: anything the stream reader cannot parse
            reason = f"{type(err).__name__}: {err}"
        stopped = good
        if not started:
            w.start()
        w.finish()
    return {"messages": n, "last_log_time_ns": last, "stopped_at_byte": stopped,
            "size_bytes": Path(src).stat().st_size, "reason": reason}

ErrorPolicy = Literal["raise", "skip"]


@dataclass
class SessionReport:
    session: str
    frames: int = 0
    labelled: int = 0
    issues: dict[str, int] = field(default_factory=dict)
    skipped: list[dict] = field(default_factory=list)  # frames that could not be stored (policy "skip")
    sync_estimate: dict | None = None  # SyncEstimate.to_dict() when [sync] had "auto" values
    sync: dict | None = None  # the sync values used (after estimation)
    evidence: Evidence | None = field(default=None, repr=False)
    damaged: dict | None = None  # a damaged recording read up to the damage (on_error="skip")
    carried: dict | None = None  # re-ingest: what the previous rows' annotations gave the new ones (carried_over)


@dataclass
class IngestReport:
    dataset: Path
    sessions: list[SessionReport]
    total_samples: int

    def sync_report(self) -> str:
        """One block per session: the sync values used and, where estimated, the estimate."""
        lines = []
        for s in self.sessions:
            sy = s.sync or {}
            lines.append(f"{s.session}: latency_s {sy.get('latency_s', float('nan')):.4f}, clock_offset_s "
                         f"{sy.get('clock_offset_s', float('nan')):.4f}, clock_drift_ppm {sy.get('clock_drift_ppm', 0.0):g}"
                         + (" (estimated)" if s.sync_estimate else " (from session.toml)"))
            e = s.sync_estimate
            if e:
                lines.append(f"  shift {e['shift_s'] * 1000:.2f} ms = latency + offset, +-{e.get('ci_s', float('nan')) * 1000:.2f} ms "
                             f"(95 %), {e.get('stable', float('nan')):.0%} of bootstrap draws agree; "
                             f"{e.get('motion_s', float('nan')):.1f} s of hand motion; peak r {e['peak_r']:.3f}, "
                             f"spread {e['spread_s'] * 1000:.2f} ms over {len(e['windows'])} windows")
                lines.append(f"  window {e['window_ns'][0]} .. {e['window_ns'][1]} ns, {e['frames_used']} frames, "
                             f"searched [{e['search_s'][0]:.3f}, {e['search_s'][1]:.3f}] s")
                if e["drift_applied"] or e["drift_detected"]:
                    state = "applied" if e["drift_applied"] else "DETECTED, not applied (set clock_drift_ppm = \"auto\")"
                    lines.append(f"  clock drift {e['drift_ppm']:+.1f} +- {e.get('drift_se_ppm', float('nan')):.1f} ppm: {state}")
                else:
                    lines.append("  clock drift: none detected")
        return "\n".join(lines)

    def summary(self) -> str:
        lines = []
        for s in self.sessions:
            iss = ", ".join(f"{k}: {v}" for k, v in sorted(s.issues.items())) or "none"
            lines.append(f"{s.session}: {s.frames} frames, {s.labelled} labelled (label_ok), unlabelled by reason: {iss}")
            if s.skipped:
                lines.append(f"  {len(s.skipped)} frames skipped (not stored): first: {s.skipped[0]}")
            if s.carried:
                c = s.carried
                lines.append(f"  re-ingested: kept {c['masks']} masks, {c['pointing']} pointing labels, "
                             f"{c['tagged']} samples' added tags"
                             + (f"; {c['dropped']} annotated samples are no longer in the recording and lost their "
                                f"annotations ({', '.join(c['dropped_ids'])}{', ...' if c['dropped'] > len(c['dropped_ids']) else ''})"
                                if c["dropped"] else ""))
            if s.damaged:
                d = s.damaged
                lines.append(f"  WARNING damaged recording read up to byte {d['stopped_at_byte']} of {d['size_bytes']} "
                             f"({d['messages']} messages, last log time {d['last_log_time_ns']} ns): {d['reason']}")
        lines.append(f"dataset {self.dataset}: {self.total_samples} samples")
        return "\n".join(lines)


def _issue_kind(issue: str) -> str:
    """'finger gap 0.083s > 0.050s; camera untracked' -> 'camera untracked, finger gap' (for counting).

    Pose reasons keep two words (body and reason); quality reasons (docs/quality.md) keep two
    words for "fast ..." and one otherwise ("out_of_range", "out_of_view", "mocap_error").
    """
    def kind(p: str) -> str:
        w = p.split()
        k = " ".join(w[:2]) if w and w[0] in ("camera", "finger", "fast") else (w[0] if w else "")
        return k + " (zero quaternion)" if p.endswith("(zero quaternion)") else k

    return ", ".join(sorted(kind(p) for p in issue.split("; ")))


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
    sync_window: tuple[float, float] | None = None,
) -> tuple[pd.DataFrame, SessionReport]:
    rec = open_recording(session)
    est: SyncEstimate | None = None
    evidence: Evidence | None = None
    try:
        camera = rec.pose_track("camera")
        finger = rec.pose_track("finger")
        if session.sync.needs_estimate:
            est, evidence = estimate_shift(session, camera, finger, rec.frames, time_range_s=sync_window)
            session = replace(session, sync=resolve_sync(session.sync, est))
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
        rec.close()

    if not idx and not report.skipped:
        raise SourceError(f"image topic {session.source.image_topic!r} has no frames", path=session.source_path)
    if not idx:
        first = report.skipped[0]
        raise SourceError(
            f"none of the {len(report.skipped)} frames could be stored (frame {first['frame_index']}: {first['reason']})",
            path=session.source_path)
    frame_index = np.array(idx, dtype=np.int64)
    stamps_ns = np.array(stamps, dtype=np.int64)
    if session.sync.clock_drift_ppm and session.sync.drift_ref_ns is None and len(stamps_ns):
        session = replace(session, sync=replace(session.sync, drift_ref_ns=int(stamps_ns.min())))
    lab = label_frames(session, camera, finger, stamps_ns)
    cam = session.camera
    h, w = size_hw
    fx, fy, cx, cy = scale_intrinsics(cam.fx, cam.fy, cam.cx, cam.cy, (cam.width, cam.height), (w, h))
    sx, sy = w / cam.width, h / cam.height
    n = len(frame_index)
    df = samples_frame(n, {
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
    report.sync_estimate = est.to_dict() if est is not None else None
    report.evidence = evidence
    report.sync = {k: v for k, v in session.sync.__dict__.items()}
    report.frames = n + len(report.skipped)
    report.labelled = int(lab.label_ok.sum())
    for iss in lab.label_issue[~lab.label_ok]:
        k = _issue_kind(iss)
        report.issues[k] = report.issues.get(k, 0) + 1
    return df, report


def _init_worker(queue) -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and stops the workers
    _exit_with_parent()
    global _QUEUE
    _QUEUE = queue


_QUEUE = None


def _exit_with_parent() -> None:
    """A worker whose ingest process died (kill -9) stops too, instead of writing on into a staging
    folder that the next writer removes."""
    import threading
    import time

    parent = os.getppid()

    def watch() -> None:
        while True:
            time.sleep(0.5)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, daemon=True, name="pointdata-parent-watch").start()


def _session_job(session: Session, stage: Path, size_hw: tuple[int, int], quality: int, on_error: ErrorPolicy,
                 workers: int, sync_window: tuple[float, float] | None = None) -> tuple[pd.DataFrame, SessionReport]:
    """One session in a worker process; progress goes to the parent through the queue."""
    q = _QUEUE
    pending = [0]

    def tick(n: int) -> None:
        pending[0] += n
        if pending[0] >= 32 and q is not None:
            q.put(pending[0])
            pending[0] = 0

    with ThreadPoolExecutor(max_workers=workers) as pool:
        out = _ingest_session(session, stage, pool, size_hw, quality, on_error, tick, 4 * workers, sync_window)
    if pending[0] and q is not None:
        q.put(pending[0])
    return out


def _run_parallel(loaded: list[Session], stage: Path, size_hw, quality, on_error, workers: int, jobs: int, bar,
                  sync_window=None):
    """Sessions across ``jobs`` processes (spawned: no forked threads), one progress bar here."""
    import multiprocessing as mp
    import queue as queue_mod
    from concurrent.futures import ProcessPoolExecutor, wait

    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    per = max(1, workers // jobs)
    ex = ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_init_worker, initargs=(q,))
    try:
        futs = [ex.submit(_session_job, s, stage, size_hw, quality, on_error, per, sync_window) for s in loaded]
        todo = set(futs)
        while todo:
            done, todo = wait(todo, timeout=0.2)
            while True:
                try:
                    bar.update(q.get_nowait())
                except queue_mod.Empty:
                    break
            for f in done:
                f.result()  # raise the first error now
        return [f.result() for f in futs]
    except BaseException:
        for proc in list(getattr(ex, "_processes", {}).values()):  # stop work on a crash or Ctrl-C
            proc.terminate()
        ex.shutdown(wait=True, cancel_futures=True)
        raise
    finally:
        ex.shutdown(wait=True)


def source_fingerprint(path: Path) -> str | None:
    """Size + sha256 of the first MiB of a recording: tells a moved session from a different one."""
    import hashlib

    try:
        with open(path, "rb") as f:
            head = f.read(1 << 20)
        return f"{Path(path).stat().st_size}:{hashlib.sha256(head).hexdigest()[:16]}"
    except OSError:
        return None


def _check_same_sessions(info: DatasetInfo, sessions: list[Session], out: Path) -> None:
    """Re-ingesting replaces a session's rows (annotations follow the frame index), so a *different*
    recording under a taken session name must not replace it: two folders both called ``take1``, or
    the same path now holding another take. Told apart by content (size + sha256 of the first MiB)."""
    for s in sessions:
        old = info.sessions.get(s.name)
        if not old:
            continue
        if old.kind == "images":
            raise PointdataError(f"the dataset already holds an image collection (add-images) named {s.name!r}, from "
                                 f"{old.source_path}; give this recording another name (`session = \"...\"` "
                                 f"in its session.toml)", path=out)
        fp, now = old.source_fingerprint, source_fingerprint(s.source_path)
        same_path = old.source_path in (None, str(s.source_path))
        if fp is not None and now is not None:
            if fp == now:
                continue  # the same recording (perhaps moved)
        elif same_path:
            continue  # nothing to compare by: trust the path
        where = "the same path now holds another recording" if same_path else f"{s.source_path} is a different recording"
        raise PointdataError(
            f"the dataset already holds a session {s.name!r} from {old.source_path} "
            f"(ingested {old.added_at or '?'}); {where} (content differs), so re-ingesting would hand its "
            f"samples' masks and labels to other frames: give this one another name (`session = \"...\"` in its "
            f"session.toml)", path=out)


def carried_over(new: pd.DataFrame, old: pd.DataFrame, info: DatasetInfo, session: str) -> dict:
    """What re-ingesting ``session`` kept from its previous rows: masks, pointing labels, samples with
    tags added after ingest; and the annotated samples whose ids the new recording no longer has."""
    n = new[new["session"] == session]
    o = old[old["session"] == session]
    toml_tags = set(info.sessions[session].tags if session in info.sessions else ())

    def extra_tags(tags) -> bool:
        return any(t not in toml_tags for t in (tags if isinstance(tags, (list, np.ndarray)) else ()))

    annotated = o["mask"].notna() | o["pointing"].notna() | o["tags"].map(extra_tags)
    lost = o.loc[annotated & ~o["sample_id"].isin(n["sample_id"]), "sample_id"].astype(str)
    kept = n["sample_id"].isin(o["sample_id"])
    return {"masks": int(n.loc[kept, "mask"].notna().sum()), "pointing": int(n.loc[kept, "pointing"].notna().sum()),
            "tagged": int(o.loc[o["sample_id"].isin(n["sample_id"]), "tags"].map(extra_tags).sum()),
            "dropped": len(lost), "dropped_ids": lost.head(5).tolist()}


def _check_duplicate_recordings(info: DatasetInfo | None, sessions: list[Session], out: Path) -> None:
    """The same recording under two session names (a copied folder given a new ``session``) would put
    identical frames into the dataset twice, and possibly on two sides of a split: refused."""
    seen: dict[str, str] = {}
    if info is not None:
        names = {s.name for s in sessions}
        seen = {v.source_fingerprint: k for k, v in info.sessions.items() if v.source_fingerprint and k not in names}
    for s in sessions:
        fp = source_fingerprint(s.source_path)
        if fp is None:
            continue
        if fp in seen:
            where = "the dataset already holds as session" if seen[fp] in (info.sessions if info else {}) else \
                "this ingest is also given as session"
            raise PointdataError(
                f"{s.source_path} (session {s.name!r}) is the same recording that {where} {seen[fp]!r} (same size and "
                f"sha256 of the first MiB); pass --allow-duplicate to ingest it twice", path=out)
        seen[fp] = s.name


def _carry_annotations(new: pd.DataFrame, old: pd.DataFrame, info: DatasetInfo, names: list[str]) -> pd.DataFrame:
    """Re-ingested samples keep what users added to them: masks, pointing labels, columns other tools
    added, and tags added after ingest (tags that came from the old session.toml follow the new one)."""
    carried = old[old["session"].isin(names)].set_index("sample_id")
    columns = [*ANNOTATION_COLUMNS, *TOOL_COLUMNS, *(c for c in old.columns if c not in COLUMNS)]
    return carry_annotations(new, carried, columns, {n: set(info.sessions[n].tags if n in info.sessions else ()) for n in names})


def ingest(
    sessions: Iterable[str | Path | Session],
    out: str | Path,
    *,
    size_hw: tuple[int, int] = DEFAULT_SIZE_HW,
    jpeg_quality: int = 95,
    workers: int | None = None,
    on_error: ErrorPolicy = "raise",
    progress: bool = True,
    jobs: int | None = 1,
    allow_duplicate: bool = False,
    sync_window: tuple[float, float] | None = None,
) -> IngestReport:
    """Ingest session folders into the dataset at ``out`` (created if absent).

    Re-ingesting a session replaces its rows (same sample ids; masks and pointing labels already
    set on those ids are kept). ``on_error="skip"`` stores the frames it can and lists the others
    in pointdata.json; the default raises, leaving the dataset untouched. ``jobs``: sessions
    ingested at once in worker processes (None: the core count; 1: in this process). Sessions
    with "auto" sync values are estimated first; the estimate goes to pointdata.json
    (``sessions[name]["sync_estimate"]``) and its evidence to ``DATASET/sync/<session>.parquet``.
    A truncated MCAP is an error by default; with ``on_error="skip"`` it is read up to the damage
    (:func:`salvage_mcap`), with a warning, and marked ``damaged_recording`` in pointdata.json.
    A recording the dataset already holds under another session name (same size and sha256 of its first MiB)
    is refused unless ``allow_duplicate``.
    ``sync_window``: ``(start, end)`` seconds from each session's first frame: the "auto" estimate uses only
    those frames (where the sync gesture of docs/sync.md is).
    """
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
    existing_info = DatasetInfo.load(out) if (out / "pointdata.json").is_file() else None
    if existing_info is not None:
        _check_same_sessions(existing_info, loaded, out)
    if not allow_duplicate:
        _check_duplicate_recordings(existing_info, loaded, out)

    import shutil
    import tempfile
    import warnings

    counts = []
    damaged: dict[str, dict] = {}
    salvage_dirs: list[Path] = []
    try:
        for i, s in enumerate(loaded):  # fail fast on bad recordings, before any work
            try:
                rec = open_recording(s)
            except SourceError as err:
                if on_error != "skip" or s.source.kind != "mcap" or "truncated or corrupt MCAP" not in str(err):
                    raise
                tmp = Path(tempfile.mkdtemp(prefix=f".salvage-{s.name}-"))
                salvage_dirs.append(tmp)
                where = salvage_mcap(s.source_path, tmp / "salvaged.mcap")
                if where["messages"] == 0:
                    raise  # corrupt from the start: nothing to keep
                loaded[i] = s = replace(s, directory=tmp, source=replace(s.source, path="salvaged.mcap"))
                try:
                    rec = open_recording(s)
                except SourceError:
                    raise err from None
                where["source_path"] = str(err.path)
                damaged[s.name] = where
                warnings.warn(f"{err.path}: damaged MCAP read up to byte {where['stopped_at_byte']} of "
                              f"{where['size_bytes']} ({where['messages']} messages, last log time "
                              f"{where['last_log_time_ns']} ns): {where['reason']}", stacklevel=2)
            counts.append(rec.frame_count() or 0)
            rec.close()
        return _ingest_loaded(loaded, out, size_hw, jpeg_quality, workers, on_error, progress, jobs, counts, names,
                              damaged, sync_window)
    finally:
        for tmp in salvage_dirs:
            shutil.rmtree(tmp, ignore_errors=True)


def _ingest_loaded(loaded, out, size_hw, jpeg_quality, workers, on_error, progress, jobs, counts, names,
                   damaged, sync_window=None) -> IngestReport:
    from tqdm.auto import tqdm

    h, w = size_hw

    cores = len(os.sched_getaffinity(0)) or 1
    workers = workers or min(8, cores + 1)
    jobs = max(1, min(jobs or cores, len(loaded)))
    with writer_lock(out, "ingest"), StagedWrite(out) as staged:
        info = DatasetInfo.load(out) if staged.existing else DatasetInfo(image_height=h, image_width=w)
        if staged.existing:  # again, under the lock: another writer may have added sessions meanwhile
            _check_same_sessions(info, loaded, out)
        if (info.image_height, info.image_width) != (h, w):
            raise PointdataError(
                f"dataset stores {info.image_height}x{info.image_width} images; ingest was asked for {h}x{w}", path=out
            )
        with tqdm(total=sum(counts) or None, unit="frame", desc="ingest", disable=None if progress else True) as bar:
            if jobs > 1:
                results = _run_parallel(loaded, staged.stage, size_hw, jpeg_quality, on_error, workers, jobs, bar,
                                        sync_window)
            else:
                results = []
                with ThreadPoolExecutor(max_workers=workers) as pool:
                    for s in loaded:
                        bar.set_postfix_str(s.name)
                        results.append(_ingest_session(s, staged.stage, pool, size_hw, jpeg_quality, on_error,
                                                       bar.update, 4 * workers, sync_window))
        frames = [df for df, _ in results]
        reports = [rep for _, rep in results]
        new = pd.concat(frames, ignore_index=True)
        if staged.existing:
            old = read_samples(out)
            new = _carry_annotations(new, old, info, names)
            for rep in reports:
                if rep.session in info.sessions:
                    rep.carried = carried_over(new, old, info, rep.session)
            samples = pd.concat([old[~old["session"].isin(names)], new], ignore_index=True)
        else:
            samples = new
        for s, rep in zip(loaded, reports):
            rec = SessionRecord.from_dict(s.to_dict())  # name, participant, environment, tags, directory, settings
            rec.kind, rec.sync, rec.sync_estimate = "recording", rep.sync, rep.sync_estimate
            rec.source_path, rec.source_fingerprint = str(s.source_path), source_fingerprint(s.source_path)
            rec.added_at, rec.frames, rec.labelled = now_iso(), rep.frames, rep.labelled
            rec.unlabelled_by_reason, rec.skipped_frames = rep.issues, rep.skipped
            if s.name in damaged:
                rec.damaged_recording = damaged[s.name]
                rec.source_path = damaged[s.name]["source_path"]
                rec.source_fingerprint = source_fingerprint(Path(damaged[s.name]["source_path"]))
                rec.directory = str(Path(damaged[s.name]["source_path"]).parent)
                rep.damaged = damaged[s.name]
            info.sessions[s.name] = rec
        if not staged.existing:  # renamed into place with the rest
            for rep in reports:
                if rep.evidence is not None:
                    write_evidence(staged.stage / SYNC_DIR / f"{rep.session}.parquet", rep.evidence)
        staged.commit(samples, info, names)
        if staged.existing:  # evidence is auxiliary: written once the dataset itself is committed
            for rep in reports:
                path = out / SYNC_DIR / f"{rep.session}.parquet"
                if rep.evidence is not None:
                    write_evidence(path, rep.evidence)
                elif path.exists():  # re-ingested with explicit values: the old evidence no longer applies
                    path.unlink()
    return IngestReport(out, reports, len(samples))
