"""Where calibration images come from: image folders and files, videos, recordings, session folders.

Every reader yields ``(name, image)`` pairs: ``name`` says where the frame came from (file name,
``video.mp4#120``, ``recording.mcap#17``) and is what reports and errors show; images are BGR or
grayscale uint8 as OpenCV decodes them.
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterator

import cv2
import numpy as np

from ..sources.registry import topic_suffixes
from .errors import CalibrationError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".pgm", ".ppm")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg")


def iter_images(paths: list[str | Path] | str | Path, *, every: int = 1, image_topic: str | None = None
                ) -> Iterator[tuple[str, np.ndarray]]:
    """Yield every ``every``-th image of the given folders / image files / videos / recordings, in order."""
    if isinstance(paths, (str, Path)):
        paths = [paths]
    if every < 1:
        raise CalibrationError(f"--every must be >= 1, got {every}")
    k = 0
    for path in (Path(p) for p in paths):
        for name, img in _one(path, image_topic):
            if k % every == 0:
                yield name, img
            k += 1


def _one(path: Path, image_topic: str | None) -> Iterator[tuple[str, np.ndarray]]:
    if not path.exists():
        raise CalibrationError("no such file or folder", path=path)
    if path.is_dir() and (path / "session.toml").is_file():
        yield from _session_frames(path)
    elif path.is_dir():
        files = sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not files:
            raise CalibrationError(f"folder has no images ({', '.join(IMAGE_SUFFIXES)})", path=path)
        for f in files:
            yield from _one(f, image_topic)
    elif path.suffix.lower() in IMAGE_SUFFIXES:
        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise CalibrationError("image could not be decoded", path=path)
        if img.dtype != np.uint8:
            img = cv2.convertScaleAbs(img, alpha=255.0 / max(1, int(img.max())))
        yield path.name, img
    elif path.suffix.lower() in VIDEO_SUFFIXES:
        yield from _video_frames(path)
    elif path.suffix.lower() in topic_suffixes():
        yield from topic_images(path, image_topic)
    else:
        raise CalibrationError(
            f"unknown input {path.suffix!r}: give image files or a folder of them, a video "
            f"({', '.join(VIDEO_SUFFIXES)}), a recording ({', '.join(topic_suffixes())}) or a session folder",
            path=path)


def _video_frames(path: Path) -> Iterator[tuple[str, np.ndarray]]:
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise CalibrationError("video could not be opened (is OpenCV built with a decoder for it?)", path=path)
    try:
        i = 0
        while True:
            ok, img = cap.read()
            if not ok:
                break
            yield f"{path.name}#{i}", img
            i += 1
        if i == 0:
            raise CalibrationError("video has no decodable frames", path=path)
    finally:
        cap.release()


def topic_images(path: Path, image_topic: str | None) -> Iterator[tuple[str, np.ndarray]]:
    """Decoded frames of a recording's image topic (:func:`pointdata.calibrate.recording.topic_frames`)."""
    from .recording import topic_frames

    for frame in topic_frames(path, image_topic):
        yield f"{path.name}#{frame.index}", frame.decode()


def _session_frames(folder: Path) -> Iterator[tuple[str, np.ndarray]]:
    from ..session import load_session
    from ..sources import open_recording

    with open_recording(load_session(folder)) as rec:
        for frame in rec.frames():
            yield f"{Path(rec.path).name}#{frame.index}", frame.decode()
