"""Log a dataset's session (samples.parquet + stored images and masks) to Rerun."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import rerun as rr

from ..dataset.reader import read_samples
from ..dataset.schema import DatasetInfo
from ..errors import DatasetError, PointdataError
from ..query import select
from .scene import Intrinsics, Scene, media_type
from .select import FrameSelection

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
    # still-image collections (add-images) have no camera stamps or intrinsics: nothing to place in 3D
    still = rows["t_ns"].isna() | rows["fx"].isna()
    if still.all():
        names = ", ".join(sorted(set(rows.loc[still, "session"])))
        raise PointdataError(
            f"session(s) {names} hold still images (add-images: no camera stamps or intrinsics), which inspect "
            "cannot place; it shows recorded sessions. Pick one with --session or --where", path=dataset)
    rows = rows[~still]
    return rows, sorted(set(rows["session"]))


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
                        world_up: str | None = None) -> Scene:
    """Log the selected rows of one session (sorted by frame_index) into ``rec``.

    ``world_up`` None: the 3D scene is the camera frame O_c (all a dataset stores). "y"/"z": the
    scene is the MoCap world of the session's recording, read again from its folder; the camera is
    placed at its pose at each stored ``exposure_t_ns`` and the rigid bodies are logged, as for a
    raw recording (the stored labels are shown, not recomputed).
    """
    all_rows = rows = rows.sort_values("frame_index")
    rows = rows.iloc[selection.indices(rows["t_ns"].to_numpy(np.int64))]
    first = rows.iloc[0]
    meta = info.sessions.get(name, {})
    dist = tuple((meta.get("camera") or {}).get("distortion") or ())
    k = Intrinsics(int(first["width"]), int(first["height"]), float(first["fx"]), float(first["fy"]),
                   float(first["cx"]), float(first["cy"]), dist)
    scene = Scene(rec, k, floor_height_m=floor_height_m)
    poses = None
    if world_up is not None:
        from .recording import WORLD_UP

        if world_up not in WORLD_UP:
            raise PointdataError(f"--world-up must be one of {', '.join(WORLD_UP)}, got {world_up!r}")
        poses = _world_poses(meta, name, root)
    scene.setup(world="camera" if poses is None else WORLD_UP[world_up], camera_fixed=poses is None, session=name,
                properties=session_properties({"name": name, **meta}, dataset=root, selection=selection, where=where))

    for start in range(0, len(rows), BATCH):
        part = rows.iloc[start:start + BATCH]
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
        masks = [_read_mask(root, m) for m in part["mask"]] if part["mask"].notna().any() else None
        batch = _batch(part, images, types, masks)
        if poses is not None:
            from .recording import _camera_in_world

            batch.camera_in_world = _camera_in_world(poses[0], poses[1], part["exposure_t_ns"].to_numpy(np.int64))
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
        from .recording import _log_bodies

        _log_bodies(scene, {"camera_body": poses[1], "finger_body": poses[2]}, t,
                    rows["exposure_t_ns"].to_numpy(np.int64), fi)
    scene.finish_trajectory()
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
    (pointdata.sync_estimate.Evidence): logged on ``camera_time``, and on ``frame`` too when every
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
