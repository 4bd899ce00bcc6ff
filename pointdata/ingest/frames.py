"""Image frames -> stored JPEGs: decode, resize, re-encode and write, streamed through a bounded thread pool
(OpenCV releases the GIL), at most ``inflight`` frames in memory at once."""

from __future__ import annotations

from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Literal

import cv2

from ..dataset.schema import IMAGES_DIR, image_path
from ..errors import PointdataError, SourceError
from ..session import Session
from ..sources import Frame

ErrorPolicy = Literal["raise", "skip"]


class FrameStore:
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


@dataclass
class StoredFrames:
    """What :func:`store_frames` stored (in recording order) and what it skipped (policy "skip")."""

    index: list[int] = field(default_factory=list)
    t_ns: list[int] = field(default_factory=list)
    skipped: list[dict] = field(default_factory=list)


def store_frames(frames: Iterable[Frame], store: FrameStore, pool: ThreadPoolExecutor, on_error: ErrorPolicy,
                 tick: Callable[[int], None], inflight: int) -> StoredFrames:
    """Every frame through ``store`` in ``pool``, results taken in order; ``tick(1)`` per frame done.

    A frame that cannot be stored raises (``on_error="raise"``) or is listed in ``skipped``. On any
    error the frames not yet started are cancelled."""
    out = StoredFrames()
    pending: list[tuple[Frame, Future]] = []

    def drain(limit: int) -> None:
        while len(pending) > limit:
            frame, fut = pending.pop(0)
            try:
                fut.result()
                out.index.append(frame.index)
                out.t_ns.append(frame.t_ns)
            except PointdataError as err:
                if on_error == "raise":
                    raise
                out.skipped.append({"frame_index": frame.index, "t_ns": frame.t_ns, "reason": err.detail})
            tick(1)

    try:
        for frame in frames:
            pending.append((frame, pool.submit(store, frame)))
            drain(inflight)
        drain(0)
    except BaseException:
        for _, fut in pending:
            fut.cancel()
        raise
    return out
