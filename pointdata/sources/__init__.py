"""Recording formats, one module each, behind :class:`~pointdata.sources.base.Recording`.

Each module registers its format (:mod:`pointdata.sources.registry`); nothing here lists them.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import SourceError
from ..session import Session
from .base import Frame, PoseTrack, ProbeReport, Recording, TopicInfo, decode_frame
from .registry import (
    SourceFormat,
    format_for_suffix,
    formats,
    probe_suffixes,
    register,
    session_kinds,
    source_format,
    topic_suffixes,
)

if TYPE_CHECKING:
    from .mcap import TopicFile

__all__ = [
    "Frame",
    "PoseTrack",
    "ProbeReport",
    "Recording",
    "SourceFormat",
    "TopicInfo",
    "decode_frame",
    "formats",
    "open_recording",
    "open_topics",
    "probe",
    "register",
    "session_kinds",
    "source_format",
]


def open_recording(session: Session) -> Recording:
    """Open the recording a session points at, with the reader its ``[source] kind`` registered."""
    fmt = source_format(session.source.kind)
    if fmt is None or fmt.open is None:
        raise SourceError(f"unsupported source kind {session.source.kind!r} (supported: "
                          f"{', '.join(session_kinds())})", path=session.directory)
    return fmt.open(session.source_path, session.source, directory=session.directory)


def open_topics(path: str | Path) -> TopicFile:
    """Any pose or image topic of a recording by name (an ``.mcap`` file, a ROS 1 ``.bag``: the formats
    registered with ``topics``), read with the same rules as its session reader: TF with frame names,
    Foxglove schemas, ``time_source`` (:class:`~pointdata.sources.mcap.TopicFile`)."""
    p = Path(path)
    fmt = format_for_suffix(p.suffix)
    if fmt is None or fmt.topics is None:
        raise SourceError(f"topics are read by name from {', '.join(topic_suffixes())} recordings, not {p.suffix or 'this file'!r}",
                          path=p)
    if not p.is_file():
        raise SourceError("recording not found", path=p)
    return fmt.topics(p)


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
                          f"({', '.join(probe_suffixes())}) or a session folder", path=p)
    fmt = format_for_suffix(p.suffix)
    if fmt is None or fmt.probe is None:
        raise SourceError(f"unknown recording format {p.suffix!r} (supported: {', '.join(probe_suffixes())})", path=p)
    return fmt.probe(p)
