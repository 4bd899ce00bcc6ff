"""Log a dataset's session (samples.parquet + stored images and masks) to Rerun."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import rerun as rr
import rerun.blueprint as rrb

from ..dataset.reader import read_samples
from ..dataset.schema import DatasetInfo
from ..errors import DatasetError, PointdataError
from ..query import select
from .scene import (FRAME, IMAGE, OK, STATUS_2D, STATUS_TEXT_2D, Intrinsics, Scene, property_values,
                    log_mask_context, log_status_anchor, media_type, status_text)
from .select import FrameSelection
from .world import WORLD_UP, camera_in_world, check_world_up, log_bodies

SYNC_DIR = "sync"  # DATASET/sync/<session>.parquet: latency estimate evidence (t_ns, image_motion, mocap_speed)
SYNC_COLUMNS = ("t_ns", "image_motion", "mocap_speed")
BATCH = 128


def pick_sessions(samples: pd.DataFrame, info: DatasetInfo, dataset: Path, *, session: str | None,
                  where: str | None) -> tuple[pd.DataFrame, list[str]]:
    """Rows selected by ``--session``/``--where`` and the sessions they span, in name order."""
    rows = samples
    if session is not None:
        known = sorted(set(samples["session"]))
        if session not in known:
            raise DatasetError(f"no session {session!r} (sessions: {', '.join(known) or 'none'})", path=dataset,
                               item="--session")
        rows = rows[rows["session"] == session]
    rows = select(rows, where)
    if rows.empty:
        raise PointdataError(f"no samples match --where {where!r}" if where else "dataset has no samples",
                             path=dataset)
    return rows, sorted(set(rows["session"]))


def is_still(rows: pd.DataFrame) -> bool:
    """A still-image collection (add-images): no camera stamps or intrinsics, nothing to place in 3D."""
    return bool((rows["t_ns"].isna() | rows["fx"].isna()).all())


def session_properties(meta: dict, *, dataset: Path | None, selection: FrameSelection, where: str | None) -> dict:
    """Recording properties from a pointdata.json ``sessions[...]`` record (or Session.to_dict())."""
    cal = meta.get("calibration", {}) or {}
    oic = cal.get("optical_in_camera_body", {}) or {}
    cam = meta.get("camera", {}) or {}
    sync = meta.get("sync", {}) or {}
    src = meta.get("source", {}) or {}
    return {
        "session": {
            "name": meta.get("name"), "participant": meta.get("participant"), "environment": meta.get("environment"),
            "tags": list(meta.get("tags", []) or []), "source": meta.get("source_path") or src.get("path"),
            "dataset": str(dataset) if dataset else None, "where": where,
            "selection": selection.describe(),
        },
        "calibration": {
            "fingertip_offset_m": cal.get("fingertip_offset_m"), "finger_axis": cal.get("finger_axis"),
            "optical_in_camera_body_translation_m": oic.get("translation_m"),
            "optical_in_camera_body_rotation_xyzw": oic.get("rotation_xyzw"),
        },
        "camera": {k: cam.get(k) for k in ("width", "height", "fx", "fy", "cx", "cy", "distortion")},
        "sync": {k: sync.get(k) for k in ("clock_offset_s", "latency_s", "max_gap_s")},
    }


def _read_mask(root: Path, rel) -> np.ndarray | None:
    if rel is None or pd.isna(rel):
        return None
    m = cv2.imread(str(root / rel), cv2.IMREAD_UNCHANGED)
    if m is None:
        raise DatasetError("mask missing or unreadable", path=root / rel)
    return m if m.ndim == 2 else m[..., 0]


def _world_poses(meta: dict, name: str, dataset: Path):
    """The session folder's recording (from pointdata.json ``sessions[...].directory``): session and tracks."""
    from ..session import load_session
    from ..sources import open_recording

    directory = meta.get("directory")
    if not directory or not (Path(directory) / "session.toml").is_file():
        raise DatasetError(f"--world-up needs session {name!r}'s recording, but its folder {directory!r} is gone "
                           "(the dataset stores labels in the camera frame only)", path=dataset)
    session = load_session(directory)
    with open_recording(session) as src:
        return session, src.pose_track("camera"), src.pose_track("finger")


def log_dataset_session(rec: rr.RecordingStream, root: Path, info: DatasetInfo, rows: pd.DataFrame, name: str, *,
                        selection: FrameSelection, floor_height_m: float | None, where: str | None,
                        world_up: str | None = None, mask_opacity: float | None = None) -> Scene:
    """Log the selected rows of one session (sorted by frame_index) into ``rec``.

    ``world_up`` None: the 3D scene is the camera frame O_c (all a dataset stores). "y"/"z": the
    scene is the MoCap world of the session's recording, read again from its folder; the camera is
    placed at its pose at each stored ``exposure_t_ns`` and the rigid bodies are logged, as for a
    raw recording (the stored labels are shown, not recomputed).
    """
    all_rows = rows = rows.sort_values("frame_index")
    still = rows["t_ns"].isna() | rows["fx"].isna()
    if still.any():  # a recorded session never mixes with still images; be safe if one ever does
        rows = all_rows = rows[~still]
    rows = rows.iloc[selection.indices(rows["t_ns"].to_numpy(np.int64))]
    first = rows.iloc[0]
    meta = info.sessions[name].to_dict() if name in info.sessions else {}
    dist = tuple((meta.get("camera") or {}).get("distortion") or ())
    k = Intrinsics(int(first["width"]), int(first["height"]), float(first["fx"]), float(first["fy"]),
                   float(first["cx"]), float(first["cy"]), dist)
    scene = Scene(rec, k, floor_height_m=floor_height_m)
    if mask_opacity is not None:
        scene.mask_opacity = mask_opacity
    poses = None
    if world_up is not None:
        check_world_up(world_up)
        poses = _world_poses(meta, name, root)
    scene.setup(world="camera" if poses is None else WORLD_UP[world_up], camera_fixed=poses is None, session=name,
                properties=session_properties({"name": name, **meta}, dataset=root, selection=selection, where=where))

    for start in range(0, len(rows), BATCH):
        part = rows.iloc[start:start + BATCH]
        images, types = _read_images(root, part)
        masks = [_read_mask(root, m) for m in part["mask"]] if part["mask"].notna().any() else None
        batch = _batch(part, images, types, masks)
        if poses is not None:
            batch.camera_in_world = camera_in_world(poses[0], poses[1], part["exposure_t_ns"].to_numpy(np.int64))
        scene.log_batch(batch)

    fi, t = rows["frame_index"].to_numpy(np.int64), rows["t_ns"].to_numpy(np.int64)
    for col, path in (("yaw_deg", "plot/angles/yaw_deg"), ("pitch_deg", "plot/angles/pitch_deg"),
                      ("distance_m", "plot/distance/distance_m"), ("gap_s", "plot/quality/gap_s")):
        scene.log_series(path, fi, t, rows[col].to_numpy(float))
    scene.log_series("plot/quality/label_ok", fi, t, rows["label_ok"].to_numpy(bool).astype(float))
    for col in rows.columns:  # speeds (finger_speed_m_s, finger_ang_speed_deg_s, ...), where present
        if "speed" in col and pd.api.types.is_numeric_dtype(rows[col]) and not pd.api.types.is_bool_dtype(rows[col]):
            scene.log_series(f"{speed_group(col)}/{col}", fi, t, rows[col].to_numpy(float))
    if "quasi_static" in rows.columns:
        scene.log_series("plot/quality/quasi_static", fi, t, rows["quasi_static"].astype(float).to_numpy(float))
    _log_sync_evidence(scene, root / SYNC_DIR / f"{name}.parquet", all_rows)
    if poses is not None:
        log_bodies(scene, {"camera_body": poses[1], "finger_body": poses[2]}, t,
                    rows["exposure_t_ns"].to_numpy(np.int64), fi)
    scene.finish_trajectory()
    return scene


def _read_images(root: Path, part: pd.DataFrame) -> tuple[list[bytes], list[str]]:
    images, types = [], []
    for rel in part["image"]:
        path = root / rel
        try:
            data = path.read_bytes()
        except OSError as err:
            raise DatasetError(f"image cannot be read ({err.strerror})", path=path) from err
        mt = media_type(data)
        if mt is None:
            raise DatasetError("image is not a JPEG or PNG file", path=path)
        images.append(data)
        types.append(mt)
    return images, types


def _pointing(part: pd.DataFrame) -> list[bool | None]:
    if "pointing" not in part.columns:
        return [None] * len(part)
    return [None if pd.isna(v) else bool(v) for v in part["pointing"]]


def _tags(part: pd.DataFrame) -> list[list[str]]:
    if "tags" not in part.columns:
        return [[] for _ in range(len(part))]
    return [[] if v is None or (np.isscalar(v) and pd.isna(v)) else [str(t) for t in v] for v in part["tags"]]


@dataclass
class StillScene:
    """What was logged of a still-image collection (add-images): images, masks, H and tags, no 3D."""

    rec: rr.RecordingStream
    frames: int = 0
    image_bytes: int = 0
    notes: list[str] = field(default_factory=list)
    has: set[str] = field(default_factory=set)
    mask_opacity: float = 0.55

    def blueprint(self) -> rrb.Blueprint:
        return rrb.Blueprint(
            rrb.Horizontal(rrb.Spatial2DView(origin=IMAGE, name="image")),
            rrb.TimePanel(timeline=FRAME),
            collapse_panels=False,
        )


def log_still_session(rec: rr.RecordingStream, root: Path, info: DatasetInfo, rows: pd.DataFrame, name: str, *,
                      selection: FrameSelection, where: str | None, mask_opacity: float | None = None) -> StillScene:
    """A still-image collection on the ``frame`` timeline: each image, its arm mask, H and tags in the corner.

    There are no camera stamps, intrinsics or labels (P) to show: no 3D, no time series. ``--rate``
    needs stamps and is refused.
    """
    if selection.rate_hz is not None:
        raise PointdataError(f"--rate needs camera stamps; session {name!r} holds still images (add-images): "
                             "use --every or --max-frames")
    rows = rows.sort_values("frame_index")
    rows = rows.iloc[selection.indices(np.zeros(len(rows), np.int64))]
    meta = info.sessions[name].to_dict() if name in info.sessions else {}
    scene = StillScene(rec)
    if mask_opacity is not None:
        scene.mask_opacity = mask_opacity
    # a Scene only for its mask logic (clearing the previous frame's mask); no intrinsics are used
    masker = Scene(rec, Intrinsics(1, 1, 1.0, 1.0, 0.0, 0.0), mask_opacity=scene.mask_opacity)
    rec.send_recording_name(name)
    props = session_properties({"name": name, **meta}, dataset=root, selection=selection, where=where)
    for key, values in props.items():
        values = property_values(values)
        if values:
            rec.send_property(key, rr.AnyValues(**values))
    log_mask_context(rec)
    log_status_anchor(rec, float(rows["width"].max()))
    for start in range(0, len(rows), BATCH):
        part = rows.iloc[start:start + BATCH]
        images, types = _read_images(root, part)
        fi = part["frame_index"].to_numpy(np.int64)
        idx = [rr.TimeColumn(FRAME, sequence=fi)]
        rec.send_columns(IMAGE, indexes=idx, columns=rr.EncodedImage.columns(blob=images, media_type=types))
        scene.image_bytes += sum(len(x) for x in images)
        pointing = _pointing(part)
        names = part["original_name"] if "original_name" in part.columns else pd.Series([None] * len(part))
        texts = [" | ".join(x for x in (o if isinstance(o, str) else "", status_text(None, False, None, h, t))
                            if x and x != "-") or "-"
                 for o, h, t in zip(names, pointing, _tags(part))]
        colors = np.tile(np.array(OK, np.uint8), (len(part), 1))
        colors[[h is False for h in pointing]] = (120, 160, 255, 255)  # not pointing: blue
        colors[[h is None for h in pointing]] = (200, 200, 200, 255)  # H not set: grey
        rec.send_columns(STATUS_TEXT_2D, indexes=idx, columns=rr.Points2D.columns(colors=colors, labels=texts))
        # a border the size of each image, coloured like the text
        strips = [[(-0.5, -0.5), (w - 0.5, -0.5), (w - 0.5, h - 0.5), (-0.5, h - 0.5), (-0.5, -0.5)]
                  for w, h in zip(part["width"].to_numpy(int), part["height"].to_numpy(int))]
        rec.send_columns(STATUS_2D, indexes=idx, columns=rr.LineStrips2D.columns(
            strips=strips, colors=colors, radii=np.full(len(part), 2.0, np.float32)))
        masks = [_read_mask(root, m) for m in part["mask"]] if part["mask"].notna().any() else None
        masker.log_masks(masks, fi, None)
        scene.frames += len(part)
    scene.has |= masker.has
    return scene


def _batch(part: pd.DataFrame, images: list[bytes], types: list[str], masks):
    from .scene import FrameBatch

    return FrameBatch(
        frame_index=part["frame_index"].to_numpy(np.int64),
        t_ns=part["t_ns"].to_numpy(np.int64),
        images=images,
        media_types=types,
        label_ok=part["label_ok"].to_numpy(bool),
        label_issue=list(part["label_issue"]),
        in_range=part["in_range"].to_numpy(bool),
        p_camera=part[["x_m", "y_m", "z_m"]].to_numpy(float),
        yaw_deg=part["yaw_deg"].to_numpy(float),
        pitch_deg=part["pitch_deg"].to_numpy(float),
        uv=part[["u_px", "v_px"]].to_numpy(float),
        masks=masks,
        pointing=_pointing(part),
        tags=_tags(part),
    )


def speed_group(column: str) -> str:
    """Plot group of a speed column by its unit: deg/s and m/s do not share an axis."""
    return "plot/angular_speed" if "deg" in column else "plot/speed"


def _log_sync_evidence(scene: Scene, path: Path, rows: pd.DataFrame) -> None:
    """The evidence file ingest wrote for an estimated shift, when there is one (else nothing)."""
    if not path.is_file():
        return
    try:
        ev = pd.read_parquet(path)
    except Exception as err:  # pyarrow raises several types for damaged files
        raise DatasetError(f"cannot read latency evidence ({type(err).__name__}: {err})", path=path) from err
    missing = [c for c in SYNC_COLUMNS if c not in ev.columns]
    if missing:
        raise DatasetError(f"latency evidence lacks columns {missing} (needs {', '.join(SYNC_COLUMNS)})", path=path)
    log_sync_evidence(scene, ev, rows)


def log_sync_evidence(scene: Scene, ev: pd.DataFrame, rows: pd.DataFrame) -> None:
    """The two motion signals a latency estimate correlated, under ``plot/sync/...``.

    ``ev``: columns t_ns, image_motion, mocap_speed, t_ns being each frame's camera stamp
    (pointdata.sync.Evidence): logged on ``camera_time``, and on ``frame`` too when every
    stamp is one of ``rows``' (columns t_ns, frame_index).
    """
    t = ev["t_ns"].to_numpy(np.int64)
    frame_of = pd.Series(rows["frame_index"].to_numpy(np.int64), index=rows["t_ns"].to_numpy(np.int64))
    frame_of = frame_of[~frame_of.index.duplicated()]
    fi = frame_of.reindex(t).to_numpy()
    fi = fi.astype(np.int64) if np.isfinite(fi).all() else None
    for col in SYNC_COLUMNS[1:]:
        scene.log_series(f"plot/sync/{col}", fi, t, ev[col].to_numpy(float))


def load(dataset: str | Path) -> tuple[Path, DatasetInfo, pd.DataFrame]:
    root = Path(dataset)
    return root, DatasetInfo.load(root), read_samples(root)
