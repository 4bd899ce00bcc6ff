"""The dataset contract: folder layout, samples.parquet columns, pointdata.json.

A dataset is a folder::

    DATASET/
      pointdata.json        DatasetInfo: schema version, conventions version, sessions ingested
      samples.parquet       one row per sample (columns below)
      images/<session>/<frame_index:06d>.jpg
      masks/...             (S: single-channel PNG, 0/255, path in the ``mask`` column)

Readable without pointdata: ``pandas.read_parquet("DATASET/samples.parquet")`` or DuckDB
``SELECT * FROM 'DATASET/samples.parquet'``; image paths are relative to the dataset folder.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa

from ..errors import DatasetError

SCHEMA_VERSION = 1
CONVENTIONS_VERSION = "1.0"
FORMAT_NAME = "pointdata"
INFO_FILE = "pointdata.json"
SAMPLES_FILE = "samples.parquet"
IMAGES_DIR = "images"
DEFAULT_SIZE_HW = (288, 384)  # the paper's stored image size (height, width)


def image_path(session: str, frame_index: int, ext: str = ".jpg") -> str:
    """Relative path of a stored frame: ``images/<session>/<frame_index:06d>.jpg``."""
    return f"{IMAGES_DIR}/{session}/{frame_index:06d}{ext}"


def sample_id(session: str, frame_index: int) -> str:
    """Stable id: the same session and frame always give the same id."""
    return f"{session}:{frame_index:06d}"


# column -> (arrow type, nullable, description). The order is the column order on disk.
COLUMNS: dict[str, tuple[pa.DataType, bool, str]] = {
    "sample_id": (pa.string(), False, "stable unique id, '<session>:<frame_index:06d>'"),
    "session": (pa.string(), False, "session name (session.toml `session`, default the folder name)"),
    "participant": (pa.string(), False, "participant id"),
    "environment": (pa.string(), False, "recording environment"),
    "tags": (pa.list_(pa.string()), False, "edge-case tags"),
    "frame_index": (pa.int64(), False, "0-based order of the frame in its recording"),
    "t_ns": (pa.int64(), True, "camera stamp (camera clock), ns since the Unix epoch; null for still images (add-images)"),
    "exposure_t_ns": (pa.int64(), True, "exposure time in the MoCap clock: t_ns - latency - clock offset"),
    "image": (pa.string(), False, "stored image, relative to the dataset folder"),
    "width": (pa.int32(), False, "stored image width, px"),
    "height": (pa.int32(), False, "stored image height, px"),
    "fx": (pa.float64(), True, "intrinsics of the stored image, px; null when unknown (still images from add-images)"),
    "fy": (pa.float64(), True, ""),
    "cx": (pa.float64(), True, ""),
    "cy": (pa.float64(), True, ""),
    "x_m": (pa.float64(), True, "fingertip in the camera frame O_c (x forward, y left, z up), m"),
    "y_m": (pa.float64(), True, ""),
    "z_m": (pa.float64(), True, ""),
    "yaw_deg": (pa.float64(), True, "atan2(d_y, d_x), (-180, 180]"),
    "pitch_deg": (pa.float64(), True, "asin(-d_z), positive = down"),
    "distance_m": (pa.float64(), True, "|p|"),
    "label_ok": (pa.bool_(), False, "the pointing label is valid (P)"),
    "label_issue": (pa.string(), True, "why there is no label (null when label_ok): fixed reason codes joined by '; ', "
                                       "e.g. 'finger gap', 'camera untracked; fast speed'"),
    "label_issue_detail": (pa.string(), True, "label_issue with its numbers, e.g. 'finger gap 0.083s > 0.050s'"),
    "gap_s": (pa.float64(), True, "largest spacing of the MoCap samples interpolated"),
    "u_px": (pa.float64(), True, "fingertip projected into the stored image, px"),
    "v_px": (pa.float64(), True, ""),
    "in_view": (pa.bool_(), False, "the fingertip projects inside the image"),
    "in_range": (pa.bool_(), False, "yaw in [-125, 125] deg and distance in [0.5, 5] m (the paper's ranges)"),
    "source_width": (pa.int32(), True, "width of the recorded image, px"),
    "source_height": (pa.int32(), True, "height of the recorded image, px"),
    "mask": (pa.string(), True, "arm mask PNG (S), relative path; null until set"),
    "pointing": (pa.bool_(), True, "pointing / not pointing (H); null until set"),
    "original_name": (pa.string(), True, "file name of the original image (add-images); masks are matched by it"),
    "original_path": (pa.string(), True, "the original image as given to add-images (absolute path)"),
    "original_width": (pa.int32(), True, "width of the original image, px (add-images)"),
    "original_height": (pa.int32(), True, "height of the original image, px (add-images)"),
    "original_sha256": (pa.string(), True, "sha256 of the original image file (add-images): re-adds match images by it"),
    "mask_instances": (pa.int32(), True, "arm instances merged into `mask` (0 = known to hold no arm); null until set"),
    "finger_ang_speed_deg_s": (pa.float64(), True, "angular speed of the pointing direction in the camera frame, deg/s"),
    "finger_speed_m_s": (pa.float64(), True, "fingertip speed in the camera frame, m/s"),
    "mocap_error_m": (pa.float64(), True, "MoCap residual / mean marker error at the frame (sources that give one), m"),
    "quasi_static": (pa.bool_(), True, "label_ok and both speeds under [quality] quasi_static_* (docs/quality.md)"),
    "depth": (pa.string(), True, "depth map PNG (uint16, 0 = none; encoding in pointdata.json `depth`), relative path; null until `pointdata depth`"),
    "mask_predicted": (pa.string(), True, "arm mask predicted by a PointingNet-S run (0/255 PNG), relative path; null until `pointdata predict-masks`"),
}

# columns set by later tools (`pointdata depth`, `predict-masks`): a tool that rewrites samples keeps them
TOOL_COLUMNS = ("depth", "mask_predicted")


def samples_frame(n: int, columns: dict[str, Any]) -> pd.DataFrame:
    """A samples frame of ``n`` rows holding every contract column, in the contract's order.

    ``columns``: values of the columns the caller sets (arrays of length ``n``, or one value for every
    row; a list value, as for ``tags``, must be given per row). Every required (not nullable) column
    must be among them; the other columns are null: NaN for floats, <NA> for integers, None otherwise.
    A name that is not a contract column is refused (a typo would otherwise write a column of nulls).
    """
    unknown = [c for c in columns if c not in COLUMNS]
    if unknown:
        raise DatasetError(f"not contract columns: {unknown}")
    missing = [c for c, (_, nullable, _) in COLUMNS.items() if not nullable and c not in columns]
    if missing:
        raise DatasetError(f"samples lack required columns {missing}")
    data: dict[str, Any] = {}
    for c, (t, _, _) in COLUMNS.items():
        if c in columns:
            data[c] = columns[c]
        elif pa.types.is_floating(t):
            data[c] = np.full(n, np.nan)
        elif pa.types.is_integer(t):
            data[c] = pd.array([None] * n, dtype="Int32" if t == pa.int32() else "Int64")
        else:
            data[c] = pd.Series([None] * n, dtype=object)
    return pd.DataFrame(data, index=pd.RangeIndex(n))


SCHEMA = pa.schema([pa.field(k, t, nullable=n) for k, (t, n, _) in COLUMNS.items()])
LABEL_COLUMNS = ("x_m", "y_m", "z_m", "yaw_deg", "pitch_deg", "distance_m")


@dataclass
class SessionRecord:
    """One entry of pointdata.json ``sessions``: what the dataset knows about a session it holds.

    Written by ``ingest`` (``kind = "recording"``) and ``add-images`` (``kind = "images"``); copied by
    export / merge. On disk it is one flat JSON object; keys other than the fields below (the
    session's own settings from session.toml: ``camera``, ``calibration``, ``source``, ``quality``,
    ...) are kept as they are in ``settings``. Records written by older versions are read too: their
    ``given_tags`` (add-images), ``ingested_at`` (ingest) and ``session`` (add-images) keys are this
    record's ``tags``, ``added_at`` and ``name``.

    Read access by the on-disk key (``rec["directory"]``, ``rec.get("camera")``) works as on the dict
    this record replaced; writers set the fields.
    """

    name: str = ""
    kind: str = "recording"  # "recording" (ingest) or "images" (add-images)
    participant: str = ""
    environment: str = ""
    tags: list[str] = field(default_factory=list)  # tags given with the session (session.toml, add-images --tags)
    directory: str | None = None  # the session folder (recordings)
    source_path: str | None = None  # the recording file, or the folder a collection was added from
    source_fingerprint: str | None = None  # size + sha256 of the first MiB of the recording
    added_at: str = ""
    frames: int | None = None
    labelled: int | None = None
    unlabelled_by_reason: dict[str, int] | None = None
    skipped_frames: list[dict[str, Any]] | None = None  # ingest: frames not decoded
    skipped_images: list[dict[str, Any]] | None = None  # add-images: images not readable
    next_frame_index: int | None = None  # add-images: the next new image's frame index (ids are never reused)
    sync: dict[str, Any] | None = None  # the sync values the labels were made with
    sync_estimate: dict[str, Any] | None = None
    damaged_recording: dict[str, Any] | None = None
    exported_from: dict[str, Any] | None = None
    merged_from: str | None = None
    settings: dict[str, Any] = field(default_factory=dict)  # every other key, as written

    OLD_KEYS = {"given_tags": "tags", "ingested_at": "added_at", "session": "name"}

    @classmethod
    def from_dict(cls, raw: dict[str, Any]) -> SessionRecord:
        names = {f.name for f in fields(cls)} - {"settings"}
        known: dict[str, Any] = {}
        settings: dict[str, Any] = {}
        for key, value in raw.items():
            key2 = cls.OLD_KEYS.get(key, key)
            if key2 in names and not (key2 in known and key != key2):  # the current key wins over an old one
                known[key2] = value
            elif key2 not in names:
                settings[key] = value
        if "tags" in known:
            known["tags"] = [str(t) for t in (known["tags"] or ())]
        return cls(**known, settings=settings)

    def to_dict(self) -> dict[str, Any]:
        """The flat JSON object written to pointdata.json (fields that are None are left out)."""
        out = {k: v for k, v in self.settings.items() if k not in self.OLD_KEYS}
        for f in fields(self):
            if f.name != "settings":
                v = getattr(self, f.name)
                if v is not None:
                    out[f.name] = list(v) if f.name == "tags" else v
        return out

    # read access by key, as on the dict this record replaced
    def __getitem__(self, key: str) -> Any:
        d = self.to_dict()
        key = self.OLD_KEYS.get(key, key)
        if key not in d:
            raise KeyError(key)
        return d[key]

    def get(self, key: str, default: Any = None) -> Any:
        try:
            return self[key]
        except KeyError:
            return default

    def __contains__(self, key: object) -> bool:
        return isinstance(key, str) and self.get(key) is not None


class SessionRecords(dict):
    """``DatasetInfo.sessions``: session name -> :class:`SessionRecord` (a plain dict given is converted)."""

    def __init__(self, items: Any = ()):
        super().__init__()
        self.update(items)

    def __setitem__(self, name: str, record: SessionRecord | dict[str, Any]) -> None:
        if isinstance(record, dict):
            record = SessionRecord.from_dict(record)
        if not isinstance(record, SessionRecord):
            raise TypeError(f"sessions[{name!r}] must be a SessionRecord, got {type(record).__name__}")
        if not record.name:
            record.name = name
        super().__setitem__(name, record)

    def update(self, items: Any = (), **kw: Any) -> None:
        for k, v in (items.items() if hasattr(items, "items") else items):
            self[k] = v
        for k, v in kw.items():
            self[k] = v

    def setdefault(self, name: str, record: Any = None) -> SessionRecord:
        if name not in self:
            self[name] = record if record is not None else SessionRecord(name=name)
        return self[name]


@dataclass
class DatasetInfo:
    """pointdata.json, validated on load."""

    schema_version: int = SCHEMA_VERSION
    conventions_version: str = CONVENTIONS_VERSION
    pointdata_version: str = ""
    format: str = FORMAT_NAME
    image_height: int = DEFAULT_SIZE_HW[0]
    image_width: int = DEFAULT_SIZE_HW[1]
    created_at: str = ""
    updated_at: str = ""
    sessions: dict[str, SessionRecord] = field(default_factory=SessionRecords)
    depth: dict[str, Any] = field(default_factory=dict)  # `pointdata depth`: provider, kind, encoding, settings
    predicted_masks: dict[str, Any] = field(default_factory=dict)  # `pointdata predict-masks`: run, checkpoint, threshold

    def __post_init__(self) -> None:
        if not isinstance(self.sessions, SessionRecords):
            self.sessions = SessionRecords(self.sessions)

    def to_json(self) -> str:
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        d["sessions"] = {name: rec.to_dict() for name, rec in self.sessions.items()}
        return json.dumps(d, indent=2, sort_keys=False) + "\n"

    @classmethod
    def load(cls, dataset: str | Path) -> DatasetInfo:
        path = Path(dataset) / INFO_FILE
        try:
            raw = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError as err:
            raise DatasetError("not a pointdata dataset (no pointdata.json)", path=Path(dataset)) from err
        except (json.JSONDecodeError, UnicodeDecodeError) as err:
            raise DatasetError(f"not valid JSON: {err}", path=path) from err
        if not isinstance(raw, dict) or raw.get("format") != FORMAT_NAME:
            raise DatasetError(f"not a pointdata dataset (format is {raw.get('format') if isinstance(raw, dict) else raw!r})", path=path)
        version = raw.get("schema_version")
        if version != SCHEMA_VERSION:
            raise DatasetError(
                f"schema version {version!r}; this pointdata reads version {SCHEMA_VERSION}", path=path, item="schema_version"
            )
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(raw) - known)
        if unknown:
            raise DatasetError("unknown key", path=path, item=unknown[0])
        sessions = raw.get("sessions", {})
        if not isinstance(sessions, dict) or not all(isinstance(v, dict) for v in sessions.values()):
            raise DatasetError("sessions must map each session name to an object", path=path, item="sessions")
        try:
            return cls(**raw)
        except TypeError as err:
            raise DatasetError(f"malformed: {err}", path=path) from err
