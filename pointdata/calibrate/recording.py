"""Pose tracks and frames of calibration recordings, by topic.

A calibration recording holds other bodies than a pointing session (a board, a target), so the
tools read them by topic: an ``.mcap`` file directly, or the MCAP file a session folder's
``[source]`` names. Other formats reach the tools through a session folder and
:func:`pointdata.sources.open_recording` (its "camera" and "finger" bodies and its frames).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..sources.base import PoseTrack
from .errors import CalibrationError

POSE_TYPES = ("geometry_msgs/msg/PoseStamped",)


def resolve_mcap(recording: str | Path) -> tuple[Path, object | None]:
    """(MCAP path, Session or None) for an .mcap file or a session folder whose source is MCAP."""
    p = Path(recording)
    if p.is_dir() or p.suffix == ".toml":
        from ..session import load_session

        s = load_session(p)
        if s.source.kind != "mcap":
            raise CalibrationError(f"source kind {s.source.kind!r}: topics can only be read from MCAP here; "
                                   "convert the recording to MCAP or use the session's own bodies", path=p)
        return s.source_path, s
    if not p.is_file():
        raise CalibrationError("recording not found", path=p)
    if p.suffix.lower() != ".mcap":
        raise CalibrationError(f"expected an .mcap file or a session folder, got {p.suffix!r}", path=p)
    return p, None


def pose_topics(path: str | Path) -> list[str]:
    from ..sources.mcap import _Mcap

    m = _Mcap(path)
    try:
        return sorted(t for t, (mtype, _, _) in m.channels.items() if mtype in POSE_TYPES)
    finally:
        m.close()


def read_pose_topic(path: str | Path, topic: str) -> PoseTrack:
    """The PoseStamped messages of ``topic`` as a :class:`PoseTrack` (header stamps, MoCap clock)."""
    from ..sources.mcap import _Mcap, _stamp_ns, make_track

    m = _Mcap(path)
    try:
        if topic not in m.channels:
            raise CalibrationError(f"pose topic {topic!r} not in the recording (pose topics: "
                                   f"{', '.join(pose_topics(path)) or 'none'})", path=path)
        m.require(topic, POSE_TYPES, "pose")
        t, pos, rot = [], [], []
        for _, msg in m.iter_decoded(topic):
            pp, q = msg.pose.position, msg.pose.orientation
            t.append(_stamp_ns(msg.header))
            pos.append((pp.x, pp.y, pp.z))
            rot.append((q.x, q.y, q.z, q.w))
    finally:
        m.close()
    if not t:
        raise CalibrationError(f"pose topic {topic!r} has no messages", path=path)
    return make_track(topic, np.array(t, np.int64), np.array(pos, float), np.array(rot, float), Path(path))


DEFAULT_TOPICS = {"camera": "/mocap/camera/pose", "finger": "/mocap/finger/pose", "board": "/mocap/board/pose"}


class CalibrationRecording:
    """A calibration recording: an ``.mcap`` file, or a session folder of any source kind.

    MCAP (directly or through a session): any pose topic by name; ``pose(None, "camera")`` is the
    session's camera topic (or ``/mocap/camera/pose``). Other formats (through a session folder and
    :func:`pointdata.sources.open_recording`): the session's "camera" and "finger" bodies and its frames.
    """

    def __init__(self, path: str | Path):
        p = Path(path)
        self.path = p
        self.session = None
        self._rec = None
        if p.is_dir() or p.suffix == ".toml":
            from ..session import load_session

            self.session = load_session(p)
            self.mcap: Path | None = self.session.source_path if self.session.source.kind == "mcap" else None
        else:
            self.mcap, _ = resolve_mcap(p)

    def _recording(self):
        if self._rec is None:
            from ..sources import open_recording

            self._rec = open_recording(self.session)
        return self._rec

    def pose(self, topic: str | None, body: str) -> PoseTrack:
        """The track of ``topic``, or of the session's ``body`` ("camera" / "finger") when topic is None."""
        if self.mcap is not None:
            if topic is None and self.session is not None and body in ("camera", "finger"):
                cfg = self.session.source
                topic = getattr(cfg, f"{body}_pose_topic", None)
            return read_pose_topic(self.mcap, topic or DEFAULT_TOPICS[body])
        if topic is not None or body not in ("camera", "finger"):
            raise CalibrationError(
                f"source kind {self.session.source.kind!r} gives only the session's camera and finger bodies, "
                f"not {topic or body!r}: convert the recording to MCAP, use --static-board, or --target x,y,z",
                path=self.path)
        return self._recording().pose_track(body)

    def frames(self, image_topic: str | None = None):
        """:class:`pointdata.sources.Frame` records (not decoded), in recording order."""
        from .images import mcap_frame_records

        if self.mcap is not None:
            if image_topic is None and self.session is not None:
                image_topic = getattr(self.session.source, "image_topic", None)
            return mcap_frame_records(self.mcap, image_topic)
        return self._recording().frames()

    def close(self) -> None:
        if self._rec is not None:
            self._rec.close()
            self._rec = None

    def __enter__(self) -> CalibrationRecording:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
