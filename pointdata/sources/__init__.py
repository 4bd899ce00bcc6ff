"""Recording formats, one module each, behind :class:`~pointdata.sources.base.Recording`."""

from __future__ import annotations

from pathlib import Path

from ..errors import SourceError
from ..session import Session
from .base import Frame, PoseTrack, ProbeReport, Recording, TopicInfo, decode_frame
from .c3d import C3dRecording, probe_c3d
from .mcap import McapRecording, probe_mcap
from .motive import MotiveRecording, probe_motive
from .rosbag1 import Rosbag1Recording, probe_rosbag1
from .video import VIDEO_SUFFIXES, probe_video

__all__ = [
    "Frame",
    "PoseTrack",
    "ProbeReport",
    "Recording",
    "TopicInfo",
    "decode_frame",
    "open_recording",
    "probe",
    "SOURCES",
    "PROBES",
]

# source kind (session.toml [source] kind) -> reader class
SOURCES = {"mcap": McapRecording, "motive": MotiveRecording, "rosbag1": Rosbag1Recording, "c3d": C3dRecording}
# file suffix -> probe function
PROBES = {".mcap": probe_mcap, ".csv": probe_motive, ".bag": probe_rosbag1, ".c3d": probe_c3d,
          **{suffix: probe_video for suffix in VIDEO_SUFFIXES}}


def open_recording(session: Session) -> Recording:
    """Open the recording a session points at, with the reader its ``[source] kind`` names."""
    cls = SOURCES[session.source.kind]
    return cls(session.source_path, session.source, directory=session.directory)


def probe(path: str | Path) -> ProbeReport:
    """Describe any recording file pointdata reads (like ``mcap info`` / ``ros2 bag info``)."""
    p = Path(path)
    if p.is_dir() and (p / "session.toml").is_file():
        from ..session import load_session

        p = load_session(p).source_path
    if not p.exists():
        raise SourceError("no such file", path=p)
    if p.is_dir():
        if (p / "pointdata.json").is_file():
            raise SourceError("is a pointdata dataset, not a recording (`pointdata sessions DATASET` lists its "
                              "sessions; `pointdata probe` takes a recording file or a session folder)", path=p)
        raise SourceError("a folder without session.toml: give a recording file "
                          f"({', '.join(PROBES)}) or a session folder", path=p)
    fn = PROBES.get(p.suffix.lower())
    if fn is None:
        raise SourceError(f"unknown recording format {p.suffix!r} (supported: {', '.join(PROBES)})", path=p)
    return fn(p)
