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
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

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

SCHEMA = pa.schema([pa.field(k, t, nullable=n) for k, (t, n, _) in COLUMNS.items()])
LABEL_COLUMNS = ("x_m", "y_m", "z_m", "yaw_deg", "pitch_deg", "distance_m")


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
    sessions: dict[str, dict[str, Any]] = field(default_factory=dict)
    depth: dict[str, Any] = field(default_factory=dict)  # `pointdata depth`: provider, kind, encoding, settings
    predicted_masks: dict[str, Any] = field(default_factory=dict)  # `pointdata predict-masks`: run, checkpoint, threshold

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=2, sort_keys=False) + "\n"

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
        return cls(**raw)
