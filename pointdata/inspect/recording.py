"""Log a raw recording session (before ingest) to Rerun: labelled on the fly, MoCap bodies in the world.

The frames are streamed from the recording in batches and labelled with
:func:`pointdata.labels.label_frames` and the session's constants, exactly as ingest would label
them (at the recorded size, with the session's distortion).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import rerun as rr

from ..errors import PointdataError
from ..labels import label_frames
from ..session import Session, load_session
from ..sources import Frame, PoseTrack, open_recording
from .dataset import log_sync_evidence, session_properties, speed_group
from .scene import IMAGE, FrameBatch, Intrinsics, Scene, media_type
from .select import FrameSelection
from .world import WORLD_UP, camera_in_world, check_world_up, log_bodies

BATCH = 128
# containers whose video track Rerun decodes itself (H.264, H.265, AV1, VP9 in MP4); others are logged as JPEG
ASSET_VIDEO_SUFFIXES = (".mp4",)
JPEG_QUALITY = 90  # raw (uncompressed) frames are JPEG-encoded for logging


def _encoded(frame: Frame) -> tuple[bytes, str]:
    """The frame's own encoded bytes when they are JPEG/PNG, else a JPEG encoding of its pixels."""
    if frame.encoding == "compressed":
        mt = media_type(frame.data)
        if mt is not None:
            return bytes(frame.data), mt
    ok, buf = cv2.imencode(".jpg", frame.decode(), [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    if not ok:
        raise PointdataError("JPEG encoding failed", path=frame.origin or None, item=f"frame {frame.index}")
    return buf.tobytes(), "image/jpeg"


def video_asset(origin: str | None) -> tuple[rr.AssetVideo, np.ndarray] | tuple[None, str]:
    """The video file frames came from as a Rerun AssetVideo and its frame times (presentation, ns).

    Returns (None, reason) when the frames are not from a video Rerun can play (then they are logged
    as JPEG images).
    """
    if not origin:
        return None, ""
    path = Path(origin)
    if path.suffix.lower() not in ASSET_VIDEO_SUFFIXES or not path.is_file():
        return None, ""
    try:
        asset = rr.AssetVideo(path=path)
        pts = np.asarray(asset.read_frame_timestamps_nanos(), dtype=np.int64)
    except Exception as err:  # rerun raises RuntimeError for codecs it cannot play
        return None, f"{path.name}: Rerun cannot play this video ({err}); frames logged as JPEG"
    return asset, pts


def _log_batch(scene: Scene, session: Session, camera: PoseTrack, finger: PoseTrack, frames: list[Frame],
               series: dict[str, list[np.ndarray]], video_pts: np.ndarray | None) -> np.ndarray:
    stamps = np.array([f.t_ns for f in frames], dtype=np.int64)
    fi = np.array([f.index for f in frames], dtype=np.int64)
    lab = label_frames(session, camera, finger, stamps)
    if video_pts is not None:
        if fi.max() >= len(video_pts):
            raise PointdataError(f"the video has {len(video_pts)} frames in its index but frame {int(fi.max())} was"
                                 " decoded; give --no-video", path=frames[0].origin or None)
        enc = [(b"", "")] * len(frames)
    else:
        enc = [_encoded(f) for f in frames]
    scene.log_batch(FrameBatch(
        frame_index=fi, t_ns=stamps, images=[e[0] for e in enc], media_types=[e[1] for e in enc],
        label_ok=lab.label_ok, label_issue=list(lab.label_issue), in_range=lab.in_range,
        p_camera=np.column_stack([lab.x_m, lab.y_m, lab.z_m]), yaw_deg=lab.yaw_deg, pitch_deg=lab.pitch_deg,
        uv=np.column_stack([lab.u_px, lab.v_px]), camera_in_world=camera_in_world(session, camera, lab.exposure_t_ns),
        video_pts_ns=None if video_pts is None else video_pts[fi],
    ))
    dist = np.where(lab.label_ok, lab.distance_m, np.nan)
    for col, path in ((lab.yaw_deg, "plot/angles/yaw_deg"), (lab.pitch_deg, "plot/angles/pitch_deg"),
                      (dist, "plot/distance/distance_m"), (lab.gap_s, "plot/quality/gap_s"),
                      (lab.label_ok.astype(float), "plot/quality/label_ok")):
        scene.log_series(path, fi, stamps, col)
    for name in ("finger_speed_m_s", "finger_ang_speed_deg_s"):  # label quality columns, where labels has them
        values = getattr(lab, name, None)
        if values is not None:
            scene.log_series(f"{speed_group(name)}/{name}", fi, stamps, values)
    series.setdefault("exposure", []).append(lab.exposure_t_ns)
    series.setdefault("stamps", []).append(stamps)
    series.setdefault("frame_index", []).append(fi)
    return lab.exposure_t_ns


def log_recording_session(rec: rr.RecordingStream, session_dir: str | Path, *, selection: FrameSelection,
                          floor_height_m: float | None, world_up: str = "y",
                          video: bool = True) -> tuple[Scene, Session]:
    """Log a raw session folder (session.toml + recording) into ``rec``.

    ``video``: when the frames come from an MP4 that Rerun plays, log the file once as an
    AssetVideo and each frame as a VideoFrameReference (else, and when False: JPEG per frame).
    """
    check_world_up(world_up)
    session = load_session(session_dir)
    src = open_recording(session)
    try:
        camera = src.pose_track("camera")
        finger = src.pose_track("finger")
        evidence, notes = None, []
        if getattr(session.sync, "needs_estimate", False):  # [sync] "auto": estimate as ingest does
            from ..sync import estimate_shift, resolve_sync

            est, evidence = estimate_shift(session, camera, finger, src.frames)
            session = replace(session, sync=resolve_sync(session.sync, est))
            notes.append(f"sync estimated ([sync] auto): {est.summary()}")
        c = session.camera
        scene = Scene(rec, Intrinsics(c.width, c.height, c.fx, c.fy, c.cx, c.cy, tuple(c.distortion)),
                      floor_height_m=floor_height_m)
        meta = {**session.to_dict(), "source_path": str(session.source_path)}
        scene.setup(world=WORLD_UP[world_up], camera_fixed=False, session=session.name,
                    properties=session_properties(meta, dataset=None, selection=selection, where=None))
        scene.notes += notes
        every_stamp: list[tuple[int, int]] = []  # (t_ns, frame index) of all frames, for the evidence
        keep = selection.streaming()
        batch: list[Frame] = []
        series: dict[str, list[np.ndarray]] = {}
        pts: np.ndarray | None = None
        for pos, frame in enumerate(src.frames()):
            every_stamp.append((frame.t_ns, frame.index))
            if pos == 0 and video and frame.encoding != "compressed":
                asset, got = video_asset(frame.origin)
                if asset is not None:
                    rec.log(IMAGE, asset, static=True)
                    pts = got
                    scene.image_bytes += Path(frame.origin).stat().st_size
                elif got:
                    scene.notes.append(got)
            k = keep(pos, frame.t_ns)
            if k is None:
                break
            if k:
                batch.append(frame)
            if len(batch) >= BATCH:
                _log_batch(scene, session, camera, finger, batch, series, pts)
                batch = []
        if batch:
            _log_batch(scene, session, camera, finger, batch, series, pts)
        if not series:
            raise PointdataError("the recording has no image frames", path=session.source_path)
        log_bodies(scene, {"camera_body": camera, "finger_body": finger}, np.concatenate(series["stamps"]),
                    np.concatenate(series["exposure"]), np.concatenate(series["frame_index"]))
        if evidence is not None:
            stamps = pd.DataFrame(every_stamp, columns=["t_ns", "frame_index"])
            log_sync_evidence(scene, evidence.to_frame(), stamps)
        scene.finish_trajectory()
    finally:
        src.close()
    return scene, session
