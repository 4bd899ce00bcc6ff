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
