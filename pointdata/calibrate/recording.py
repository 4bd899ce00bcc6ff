"""Pose tracks and frames of calibration recordings, through the public source API.

A calibration recording holds other bodies than a pointing session (a board, a target), so the
tools read them by topic from a topic container (``.mcap``, ROS 1 ``.bag``) with
:func:`pointdata.sources.open_topics`: every pose type the sources read (PoseStamped,
TransformStamped, TF with frame names and /tf_static chains, Foxglove) and every image type. A
session folder adds its own rules: its ``camera`` / ``finger`` topics with their TF frame names, and
its ``time_source`` for every topic. Other formats (Motive, C3D) reach the tools through a session
folder and :func:`pointdata.sources.open_recording` (its "camera" and "finger" bodies and its frames).
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterator

from ..sources.base import Frame, PoseTrack
from ..sources.registry import topic_suffixes
from .errors import CalibrationError

DEFAULT_TOPICS = {"camera": "/mocap/camera/pose", "finger": "/mocap/finger/pose", "board": "/mocap/board/pose"}


def resolve_topic_file(recording: str | Path) -> tuple[Path | None, object | None]:
    """(topic container path or None, Session or None) of a recording file or a session folder.

    A session of a kind without named topics (Motive, C3D) gives (None, session)."""
    p = Path(recording)
    if p.is_dir() or p.suffix == ".toml":
        from ..session import load_session
        from ..sources.registry import source_format

        s = load_session(p)
        fmt = source_format(s.source.kind)
        return (s.source_path if fmt is not None and fmt.topics is not None else None), s
    if not p.is_file():
        raise CalibrationError("recording not found", path=p)
    if p.suffix.lower() not in topic_suffixes():
        raise CalibrationError(f"expected a recording with topics ({', '.join(topic_suffixes())}) or a session "
                               f"folder, got {p.suffix!r}", path=p)
    return p, None


def pose_topics(path: str | Path) -> list[str]:
    """The pose topics of a recording (every pose type the sources read)."""
    from ..sources import open_topics

    with open_topics(path) as f:
        return f.pose_topics()


def read_pose_topic(path: str | Path, topic: str, *, parent_frame: str | None = None,
                    child_frame: str | None = None, time_source: str = "header", role: str = "body") -> PoseTrack:
    """The poses of ``topic`` as a :class:`PoseTrack` (MoCap clock), read by
    :meth:`pointdata.sources.mcap.TopicFile.pose_track`: TF topics need ``parent_frame`` and ``child_frame``."""
    from ..sources import open_topics

    with open_topics(path) as f:
        if topic not in f.channels:
            raise CalibrationError(f"pose topic {topic!r} not in the recording (pose topics: "
                                   f"{', '.join(f.pose_topics()) or 'none'})", path=path)
        return f.pose_track(topic, parent_frame=parent_frame, child_frame=child_frame, time_source=time_source,
                            role=role)


def find_image_topic(path: str | Path, image_topic: str | None) -> str:
    """The image topic to use: the one given, or the recording's only image topic."""
    from ..sources import open_topics

    with open_topics(path) as f:
        topics = f.image_topics()
    if image_topic is not None:
        if image_topic not in topics:
            raise CalibrationError(f"image topic {image_topic!r} not in the recording (image topics: "
                                   f"{', '.join(topics) or 'none'})", path=path)
        return image_topic
    if len(topics) != 1:
        raise CalibrationError(f"recording has {len(topics)} image topics ({', '.join(topics) or 'none'}); "
                               "name one with --image-topic", path=path)
    return topics[0]


def topic_frames(path: str | Path, image_topic: str | None, *, time_source: str = "header") -> Iterator[Frame]:
    """:class:`pointdata.sources.Frame` records (not decoded) of a recording's image topic (``image_topic``,
    or its only one), streamed; the file is closed when the iteration ends."""
    from ..sources import open_topics

    topic = find_image_topic(path, image_topic)
    with open_topics(path) as f:
        yield from f.frames(topic, time_source=time_source)


class CalibrationRecording:
    """A calibration recording: a topic container (``.mcap``, ``.bag``), or a session folder of any source kind.

    Topic containers (directly or through a session): any pose topic by name; ``pose(None, "camera")``
    is the session's camera topic with its TF frames (or ``/mocap/camera/pose``); a session's
    ``time_source`` holds for every topic. Other formats (through a session folder and
    :func:`pointdata.sources.open_recording`): the session's "camera" and "finger" bodies and its frames.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._rec = None
        self.topics_path, self.session = resolve_topic_file(self.path)

    @property
    def mcap(self) -> Path | None:
        """The topic container's path (the attribute's old name; ``.bag`` files too), None for Motive / C3D."""
        return self.topics_path

    def _recording(self):
        if self._rec is None:
            from ..sources import open_recording

            self._rec = open_recording(self.session)
        return self._rec

    @property
    def time_source(self) -> str:
        return getattr(self.session.source, "time_source", "header") if self.session is not None else "header"

    def pose(self, topic: str | None, body: str) -> PoseTrack:
        """The track of ``topic``, or of the session's ``body`` ("camera" / "finger") when topic is None."""
        if self.topics_path is not None:
            parent = child = None
            if topic is None and self.session is not None and body in ("camera", "finger"):
                cfg = self.session.source
                topic = getattr(cfg, f"{body}_pose_topic")
                parent, child = cfg.tf_frames(body)
            return read_pose_topic(self.topics_path, topic or DEFAULT_TOPICS[body], parent_frame=parent,
                                   child_frame=child, time_source=self.time_source, role=body)
        if topic is not None or body not in ("camera", "finger"):
            raise CalibrationError(
                f"source kind {self.session.source.kind!r} gives only the session's camera and finger bodies, "
                f"not {topic or body!r}: convert the recording to MCAP, use --static-board, or --target x,y,z",
                path=self.path)
        return self._recording().pose_track(body)

    def frames(self, image_topic: str | None = None) -> Iterator[Frame]:
        """:class:`pointdata.sources.Frame` records (not decoded), in recording order."""
        if self.topics_path is not None:
            if image_topic is None and self.session is not None:
                image_topic = self.session.source.image_topic
            return topic_frames(self.topics_path, image_topic, time_source=self.time_source)
        return self._recording().frames()

    def close(self) -> None:
        if self._rec is not None:
            self._rec.close()
            self._rec = None

    def __enter__(self) -> CalibrationRecording:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
