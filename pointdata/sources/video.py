"""Video files read with OpenCV, one frame at a time, with their frame times.

Frame times (camera clock, int64 ns) come from, in this order of preference:

1. a frame-times CSV with the header ``frame_index,t_ns`` (one row per decoded frame; what a
   capture script that stamps each frame writes), or
2. the container's timestamps (``CAP_PROP_POS_MSEC`` after each decoded frame, 0 at the first
   frame): then the camera clock starts at the video's first frame, and ``[sync] clock_offset_s``
   says where that is in the MoCap clock.

Used by the ``motive`` and ``c3d`` sources, whose MoCap files hold no images. Frames are streamed:
one decoded frame is in memory at a time (plus what the ingest pool holds).
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any, Iterator

import cv2
import numpy as np

from ..errors import SessionError, SourceError
from ..session import Table
from .base import Frame, PoseTrack, ProbeReport, TopicInfo
from .registry import SourceFormat, register

VIDEO_SUFFIXES = (".mp4", ".avi", ".mkv", ".mov", ".m4v", ".webm", ".mpg", ".mpeg", ".wmv")
FRAME_TIMES_HEADER = ("frame_index", "t_ns")


def read_frame_times(path: str | Path) -> np.ndarray:
    """A ``frame_index,t_ns`` CSV -> (N,) int64 stamps indexed by frame index 0..N-1.

    Every frame index from 0 to the largest one must appear once; stamps must strictly increase.
    """
    p = Path(path)
    if not p.is_file():
        raise SourceError("frame times file not found", path=p)
    with open(p, newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    if not rows or tuple(c.strip() for c in rows[0][:2]) != FRAME_TIMES_HEADER:
        head = ",".join(rows[0]) if rows else "(empty file)"
        raise SourceError(f"expected the header 'frame_index,t_ns', found {head!r}", path=p, item="line 1")
    idx, t = [], []
    for n, row in enumerate(rows[1:], start=2):
        if not row or not any(c.strip() for c in row):
            continue
        try:
            idx.append(int(row[0]))
            t.append(int(row[1]))
        except (ValueError, IndexError):
            raise SourceError(f"expected two integers 'frame_index,t_ns', got {','.join(row)!r}", path=p,
                              item=f"line {n}") from None
    if not idx:
        raise SourceError("no frame times in the file", path=p)
    order = np.argsort(idx)
    idx_a, t_a = np.array(idx, np.int64)[order], np.array(t, np.int64)[order]
    if idx_a[0] != 0 or np.any(np.diff(idx_a) != 1):
        missing = sorted(set(range(int(idx_a[-1]) + 1)) - set(idx_a.tolist()))
        dup = idx_a[np.flatnonzero(np.diff(idx_a) == 0)]
        what = f"frame index {int(dup[0])} appears twice" if dup.size else f"no row for frame index {missing[0]}"
        raise SourceError(f"{what} (rows must cover 0..{int(idx_a[-1])} once each)", path=p)
    bad = np.flatnonzero(np.diff(t_a) <= 0)
    if bad.size:
        raise SourceError(f"t_ns must strictly increase; frame {int(bad[0]) + 1} is not after frame {int(bad[0])}",
                          path=p)
    return t_a


class VideoFrames:
    """The frames of one video file, streamed, with camera-clock stamps (see module docstring)."""

    def __init__(self, path: str | Path, frame_times: str | Path | None = None):
        self.path = Path(path)
        if not self.path.is_file():
            raise SourceError("video file not found", path=self.path)
        self.frame_times_path = Path(frame_times) if frame_times is not None else None
        self.stamps_ns = read_frame_times(frame_times) if frame_times is not None else None
        cap = self._open()
        try:
            self.width = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH))
            self.height = int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
            self.fps = float(cap.get(cv2.CAP_PROP_FPS)) or None
            n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
            self._count = n if n > 0 else None
            self.backend = cap.getBackendName()
        finally:
            cap.release()

    def _open(self) -> cv2.VideoCapture:
        cap = cv2.VideoCapture(str(self.path))
        if not cap.isOpened():
            raise SourceError("OpenCV cannot open this video (unknown container or codec)", path=self.path)
        return cap

    def count(self) -> int | None:
        """Frame count as the container states it (may be approximate for some codecs)."""
        if self.stamps_ns is not None and self._count is not None:
            return min(self._count, len(self.stamps_ns))
        return self._count

    def __iter__(self) -> Iterator[Frame]:
        cap = self._open()
        origin = str(self.path)
        try:
            i = 0
            while True:
                ok, img = cap.read()
                if not ok:
                    break
                if self.stamps_ns is not None:
                    if i >= len(self.stamps_ns):
                        raise SourceError(
                            f"the video has more frames than {self.frame_times_path.name} has rows "
                            f"({len(self.stamps_ns)})", path=self.frame_times_path, item=f"frame {i}")
                    t_ns = int(self.stamps_ns[i])
                else:
                    t_ns = int(round(cap.get(cv2.CAP_PROP_POS_MSEC) * 1e6))
                img = np.ascontiguousarray(img)
                if img.ndim == 2:
                    enc, step = "mono8", img.shape[1]
                else:
                    enc, step = "bgr8", img.shape[1] * 3
                yield Frame(i, t_ns, enc, img.data, img.shape[1], img.shape[0], step, origin=origin)
                i += 1
            if i == 0:
                raise SourceError("the video has no decodable frames", path=self.path)
        finally:
            cap.release()



# [source] keys of the take + video kinds (motive, c3d), after the take file and "video"
BODY_KEYS = ("frame_times", "camera_body", "camera_markers", "camera_marker_positions_m",
             "finger_body", "finger_markers", "finger_marker_positions_m")
BODY_DEFAULTS: dict[str, Any] = {
    "frame_times": None, "camera_body": None, "finger_body": None, "camera_markers": (), "finger_markers": (),
    "camera_marker_positions_m": None, "finger_marker_positions_m": None,
}


def load_take_config(src: Table, cls: type, file_key: str, what: str) -> Any:
    """A ``[source]`` table of a take + video kind -> ``cls``: ``file_key`` (the take file), ``video``,
    ``frame_times``, and per body ``<body>_body`` (``what``: a named body) or ``<body>_markers``
    (+ optional ``<body>_marker_positions_m``), not both."""
    kw: dict[str, Any] = {file_key: src.get(file_key, str), "video": src.get("video", str),
                          "frame_times": src.get("frame_times", str, required=False)}
    for body in ("camera", "finger"):
        name = src.get(f"{body}_body", str, required=False)
        markers = src.str_list(f"{body}_markers")
        if (name is None) == (not markers):
            raise SessionError(
                f"give either {body}_body ({what}) or {body}_markers (marker labels), not "
                + ("both" if name else "neither"), path=src.path, item=src.key(f"{body}_body"))
        if markers and len(markers) < 3:
            raise SessionError(f"a rigid fit needs at least 3 markers, got {len(markers)}", path=src.path,
                               item=src.key(f"{body}_markers"))
        if len(set(markers)) != len(markers):
            raise SessionError("marker named twice", path=src.path, item=src.key(f"{body}_markers"))
        positions = src.points(f"{body}_marker_positions_m", len(markers))
        if positions is not None and not markers:
            raise SessionError(f"only used with {body}_markers", path=src.path,
                               item=src.key(f"{body}_marker_positions_m"))
        kw.update({f"{body}_body": name, f"{body}_markers": markers, f"{body}_marker_positions_m": positions})
    return cls(**kw)


class TakeWithVideo:
    """A recording made of a MoCap take file (rigid bodies, or marker clusters fitted to bodies) and a
    video: the shape of the ``motive`` and ``c3d`` sources. ``take`` has ``rigid_body(name)`` and
    ``cluster(markers, positions, body)``, each giving a :class:`PoseTrack`."""

    def __init__(self, path: str | Path, config, take, *, directory: str | Path | None = None):
        self.path = Path(path)
        self.config = config
        self.take = take
        base = Path(directory) if directory is not None else self.path.parent
        self._tracks = {body: self._track(body) for body in ("camera", "finger")}  # fail early on unknown names
        times = (base / config.frame_times) if config.frame_times else None
        self.video = VideoFrames(base / config.video, times)

    def _track(self, body: str) -> PoseTrack:
        name = getattr(self.config, f"{body}_body")
        if name is not None:
            return self.take.rigid_body(name)
        return self.take.cluster(getattr(self.config, f"{body}_markers"),
                                 getattr(self.config, f"{body}_marker_positions_m"), body)

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def pose_track(self, body: str) -> PoseTrack:
        return self._tracks[body]

    def frame_count(self) -> int | None:
        return self.video.count()

    def frames(self) -> Iterator[Frame]:
        return iter(self.video)


def probe_video(path: str | Path) -> ProbeReport:
    """Size, frame rate and frame count of a video (container metadata; nothing is decoded)."""
    v = VideoFrames(path)
    n = v.count() or 0
    end = int(round((n - 1) / v.fps * 1e9)) if v.fps and n > 1 else None
    topic = TopicInfo("video", f"{v.width}x{v.height} video", v.backend, n, 0 if n else None, end if n else None)
    return ProbeReport(path=str(path), format=f"video ({Path(path).suffix.lstrip('.')})",
                       size_bytes=Path(path).stat().st_size, start_ns=topic.start_ns, end_ns=topic.end_ns,
                       message_count=n, topics=(topic,), details={"fps": v.fps, "width": v.width, "height": v.height})


register(SourceFormat("video", probe=probe_video, suffixes=VIDEO_SUFFIXES))
