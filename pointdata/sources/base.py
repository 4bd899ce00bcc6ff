"""The one small interface every recording format implements.

A source gives (1) the poses of the two rigid bodies over time, as arrays, and (2) a stream of
image frames with their camera stamps. Sync and labelling only ever see these records, so a
new format is one module in this package that registers itself (:mod:`pointdata.sources.registry`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator, Protocol

import cv2
import numpy as np

from ..errors import SourceError


@dataclass(frozen=True)
class PoseTrack:
    """Samples of ``body_in_world``. Untracked samples are NaN rows (kept: they matter to sync).

    ``t_ns``: (N,) int64, MoCap clock, sorted ascending. ``position_m``: (N, 3). ``rotation_xyzw``: (N, 4).
    """

    name: str
    t_ns: np.ndarray
    position_m: np.ndarray
    rotation_xyzw: np.ndarray
    error_m: np.ndarray | None = None  # (N,) per-sample MoCap error (mean marker error / fit residual), metres
    # (N,) bool: samples the source sent as a (0, 0, 0, 0) quaternion, the "lost tracking" pose of
    # several MoCap bridges; they are NaN rows like any untracked sample, with their own label_issue
    zero_quaternion: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = len(self.t_ns)
        if self.position_m.shape != (n, 3) or self.rotation_xyzw.shape != (n, 4):
            raise ValueError(f"PoseTrack {self.name}: shapes {self.position_m.shape}, {self.rotation_xyzw.shape} for {n} times")
        if self.error_m is not None and np.shape(self.error_m) != (n,):
            raise ValueError(f"PoseTrack {self.name}: error_m shape {np.shape(self.error_m)} for {n} times")
        if self.zero_quaternion is not None and np.shape(self.zero_quaternion) != (n,):
            raise ValueError(f"PoseTrack {self.name}: zero_quaternion shape {np.shape(self.zero_quaternion)} for {n} times")

    @property
    def valid(self) -> np.ndarray:
        return np.isfinite(self.position_m).all(axis=1) & np.isfinite(self.rotation_xyzw).all(axis=1)

    def __len__(self) -> int:
        return len(self.t_ns)


@dataclass(frozen=True)
class Frame:
    """One image frame as stored in the recording, not yet decoded.

    ``index``: 0-based position among the recording's image frames. ``t_ns``: the camera stamp
    (camera clock). ``encoding``: "compressed" (JPEG/PNG bytes, ``fmt`` says which) or a raw
    sensor_msgs/Image encoding (rgb8, bgr8, mono8, ...).
    """

    index: int
    t_ns: int
    encoding: str
    data: bytes | memoryview
    width: int = 0
    height: int = 0
    step: int = 0
    fmt: str = ""
    origin: str = field(default="", compare=False)  # where it came from, for error messages

    def decode(self) -> np.ndarray:
        """Decode to an OpenCV image (BGR uint8, or single-channel for mono)."""
        return decode_frame(self)


RAW_ENCODINGS = {"rgb8": 3, "bgr8": 3, "mono8": 1, "rgba8": 4, "bgra8": 4}


def decode_frame(frame: Frame) -> np.ndarray:
    if frame.encoding == "compressed":
        buf = np.frombuffer(frame.data, dtype=np.uint8)
        img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED) if buf.size else None
        if img is None:
            raise SourceError(
                f"image data could not be decoded (format {frame.fmt!r}, {buf.size} bytes); "
                "supported: JPEG, PNG and other formats OpenCV decodes",
                path=frame.origin or None,
                item=f"frame {frame.index}",
            )
        if img.dtype != np.uint8:
            img = cv2.convertScaleAbs(img, alpha=255.0 / max(1, int(img.max())))
        if img.ndim == 3 and img.shape[2] == 4:
            img = cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
        return img
    channels = RAW_ENCODINGS.get(frame.encoding)
    if channels is None:
        raise SourceError(
            f"unknown image encoding {frame.encoding!r} (supported: {', '.join(RAW_ENCODINGS)} and CompressedImage)",
            path=frame.origin or None,
            item=f"frame {frame.index}",
        )
    row = frame.width * channels
    step = frame.step or row
    need = step * (frame.height - 1) + row
    buf = np.frombuffer(frame.data, dtype=np.uint8)
    if frame.width <= 0 or frame.height <= 0 or step < row or buf.size < need:
        raise SourceError(
            f"raw image of {frame.width}x{frame.height} {frame.encoding} step {step} needs {need} bytes, has {buf.size}",
            path=frame.origin or None,
            item=f"frame {frame.index}",
        )
    img = np.lib.stride_tricks.as_strided(buf, shape=(frame.height, row), strides=(step, 1))
    img = img.reshape(frame.height, frame.width, channels) if channels > 1 else img.reshape(frame.height, frame.width)
    if frame.encoding == "rgb8":
        return cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    if frame.encoding == "rgba8":
        return cv2.cvtColor(img, cv2.COLOR_RGBA2BGR)
    if frame.encoding == "bgra8":
        return cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
    return np.ascontiguousarray(img)


class Recording(Protocol):
    """What sync and ingest need from a recording. Implementations live one per module here."""

    path: Path

    def pose_track(self, body: str) -> PoseTrack:
        """Poses of ``body`` ("camera" or "finger") over the whole recording."""
        ...

    def frame_count(self) -> int | None:
        """Number of image frames, where the container knows it cheaply (for progress bars)."""
        ...

    def frames(self) -> Iterator[Frame]:
        """Image frames in recording order, streamed (never all in memory)."""
        ...

    def close(self) -> None:
        """Release the file handles (idempotent)."""
        ...

    def __enter__(self) -> Recording:
        """``with open_recording(session) as rec:`` closes the recording on leaving the block."""
        ...

    def __exit__(self, *exc: object) -> None:
        ...


@dataclass(frozen=True)
class TopicInfo:
    """One stream of a recording, as ``pointdata probe`` reports it."""

    topic: str
    message_type: str
    encoding: str
    count: int
    start_ns: int | None
    end_ns: int | None
    # MoCap bodies sampled on a fixed clock (Motive): the capture rate, and the share of its frames
    # in which the body was tracked; ``count`` is then the tracked frames
    nominal_rate_hz: float | None = None
    tracked_share: float | None = None

    @property
    def duration_s(self) -> float:
        if self.start_ns is None or self.end_ns is None:
            return 0.0
        return (self.end_ns - self.start_ns) / 1e9

    @property
    def rate_hz(self) -> float | None:
        if self.nominal_rate_hz is not None:
            return self.nominal_rate_hz
        if self.count < 2 or self.duration_s <= 0:
            return None
        return (self.count - 1) / self.duration_s


@dataclass(frozen=True)
class ProbeReport:
    path: str
    format: str
    size_bytes: int
    start_ns: int | None
    end_ns: int | None
    message_count: int
    topics: tuple[TopicInfo, ...]
    details: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {
            "path": self.path,
            "format": self.format,
            "size_bytes": self.size_bytes,
            "start_ns": self.start_ns,
            "end_ns": self.end_ns,
            "duration_s": None if self.start_ns is None else (self.end_ns - self.start_ns) / 1e9,
            "message_count": self.message_count,
            "topics": [
                {
                    "topic": t.topic,
                    "message_type": t.message_type,
                    "encoding": t.encoding,
                    "count": t.count,
                    "start_ns": t.start_ns,
                    "end_ns": t.end_ns,
                    "duration_s": t.duration_s,
                    "rate_hz": t.rate_hz,
                    **({"tracked_share": t.tracked_share} if t.tracked_share is not None else {}),
                }
                for t in self.topics
            ],
            **({"details": self.details} if self.details else {}),
        }
