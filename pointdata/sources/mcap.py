"""ROS 2 MCAP recordings (CDR-encoded ``ros2msg`` schemas), read with the ``mcap`` library.

Poses: geometry_msgs/msg/PoseStamped. Images: sensor_msgs/msg/CompressedImage and
sensor_msgs/msg/Image (rgb8, bgr8, mono8, rgba8, bgra8). Times are the messages' header stamps
(never the MCAP log_time: a bag's log_time is when the recorder received the message).
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import IO, Iterator

import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from ..errors import SourceError
from ..session import QUATERNION_TOLERANCE, McapSourceConfig
from .base import Frame, PoseTrack, ProbeReport, TopicInfo

POSE_TYPES = ("geometry_msgs/msg/PoseStamped",)
IMAGE_TYPES = ("sensor_msgs/msg/CompressedImage", "sensor_msgs/msg/Image")


def _stamp_ns(header) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


class _Mcap:
    """An open MCAP file with every library error turned into a one-line :class:`SourceError`."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if not self.path.is_file():
            raise SourceError("recording not found", path=self.path)
        self._file: IO[bytes] = open(self.path, "rb")
        try:
            self.reader = make_reader(self._file, decoder_factories=[DecoderFactory()])
            self.summary = self.reader.get_summary()
            self.profile = self.reader.get_header().profile
        except Exception as err:  # the mcap library raises many types for a damaged file
            self.close()
            raise self.corrupt(err) from err
        self.channels = self._channels()

    def corrupt(self, err: Exception) -> SourceError:
        detail = str(err) or type(err).__name__
        return SourceError(f"truncated or corrupt MCAP file ({type(err).__name__}: {detail})", path=self.path)

    def _channels(self) -> dict[str, tuple[str, str, int]]:
        """topic -> (message type, message encoding, count)."""
        out: dict[str, tuple[str, str, int]] = {}
        if self.summary is not None:
            counts = self.summary.statistics.channel_message_counts if self.summary.statistics else {}
            for cid, ch in self.summary.channels.items():
                schema = self.summary.schemas.get(ch.schema_id)
                out[ch.topic] = (schema.name if schema else "", ch.message_encoding, int(counts.get(cid, 0)))
            return out
        counts: dict[str, int] = defaultdict(int)  # no summary section: scan once
        for schema, channel, _ in self.iter_raw():
            out.setdefault(channel.topic, (schema.name if schema else "", channel.message_encoding, 0))
            counts[channel.topic] += 1
        return {t: (v[0], v[1], counts[t]) for t, v in out.items()}

    def iter_raw(self, topics: list[str] | None = None):
        try:
            yield from self.reader.iter_messages(topics=topics)
        except SourceError:
            raise
        except Exception as err:
            raise self.corrupt(err) from err

    def iter_decoded(self, topic: str):
        try:
            for schema, channel, message, decoded in self.reader.iter_decoded_messages(topics=[topic]):
                yield message, decoded
        except SourceError:
            raise
        except Exception as err:
            raise self.corrupt(err) from err

    def require(self, topic: str, allowed: tuple[str, ...], role: str) -> str:
        if topic not in self.channels:
            have = ", ".join(f"{t} ({v[0]})" for t, v in sorted(self.channels.items())) or "none"
            raise SourceError(f"{role} topic {topic!r} not in the recording; topics: {have}", path=self.path)
        mtype, enc, count = self.channels[topic]
        if mtype not in allowed:
            raise SourceError(
                f"{role} topic {topic!r} has type {mtype!r}; supported: {', '.join(allowed)}", path=self.path
            )
        if enc != "cdr":
            raise SourceError(f"{role} topic {topic!r} has message encoding {enc!r}; supported: cdr", path=self.path)
        if count == 0 and self.summary is not None:
            raise SourceError(f"{role} topic {topic!r} has no messages", path=self.path)
        return mtype

    def close(self) -> None:
        self._file.close()


class McapRecording:
    """A pointing session recorded as one ROS 2 MCAP file (see module docstring)."""

    def __init__(self, path: str | Path, config: McapSourceConfig):
        self.path = Path(path)
        self.config = config
        self._mcap = _Mcap(self.path)
        self._topics = {"camera": config.camera_pose_topic, "finger": config.finger_pose_topic}
        for body, topic in self._topics.items():
            self._mcap.require(topic, POSE_TYPES, f"{body} pose")
        self.image_type = self._mcap.require(config.image_topic, IMAGE_TYPES, "image")

    def close(self) -> None:
        self._mcap.close()

    def __enter__(self) -> McapRecording:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def frame_count(self) -> int | None:
        return self._mcap.channels[self.config.image_topic][2] or None

    def pose_track(self, body: str) -> PoseTrack:
        topic = self._topics[body]
        t, pos, rot = [], [], []
        for _, m in self._mcap.iter_decoded(topic):
            p, q = m.pose.position, m.pose.orientation
            t.append(_stamp_ns(m.header))
            pos.append((p.x, p.y, p.z))
            rot.append((q.x, q.y, q.z, q.w))
        if not t:
            raise SourceError(f"{body} pose topic {topic!r} has no messages", path=self.path)
        return make_track(f"{topic}", np.array(t, np.int64), np.array(pos, float), np.array(rot, float), self.path)

    def frames(self) -> Iterator[Frame]:
        origin = f"{self.path} {self.config.image_topic}"
        raw = self.image_type == "sensor_msgs/msg/Image"
        for i, (_, m) in enumerate(self._mcap.iter_decoded(self.config.image_topic)):
            if raw:
                yield Frame(i, _stamp_ns(m.header), m.encoding, m.data, m.width, m.height, m.step, origin=origin)
            else:
                yield Frame(i, _stamp_ns(m.header), "compressed", m.data, fmt=m.format, origin=origin)


def make_track(name: str, t: np.ndarray, pos: np.ndarray, rot: np.ndarray, path: Path) -> PoseTrack:
    """Validate and sort raw pose samples. NaN rows mean untracked; non-unit quaternions are errors."""
    bad = np.isnan(pos).any(axis=1) | np.isnan(rot).any(axis=1)
    pos = np.where(bad[:, None], np.nan, pos)
    rot = np.where(bad[:, None], np.nan, rot)
    if np.isinf(pos).any() or np.isinf(rot).any():
        i = int(np.flatnonzero(np.isinf(pos).any(axis=1) | np.isinf(rot).any(axis=1))[0])
        raise SourceError("infinite pose value", path=path, item=f"{name} message {i}")
    norm = np.linalg.norm(rot, axis=1)
    off = ~bad & (np.abs(norm - 1.0) > QUATERNION_TOLERANCE)
    if off.any():
        i = int(np.flatnonzero(off)[0])
        raise SourceError(
            f"non-unit quaternion {tuple(np.round(rot[i], 6))} (norm {norm[i]:.6f}); "
            f"{int(off.sum())} of {len(rot)} poses affected",
            path=path,
            item=f"{name} message {i}",
        )
    rot = rot / np.where(bad, 1.0, norm)[:, None]
    order = np.argsort(t, kind="stable")
    return PoseTrack(name, t[order], pos[order], rot[order])


def probe_mcap(path: str | Path) -> ProbeReport:
    """Topics, types, counts, rates and time spans (log time) of an MCAP file, streamed once."""
    m = _Mcap(path)
    try:
        spans: dict[str, list[int]] = {}
        for _, channel, message in m.iter_raw():
            s = spans.setdefault(channel.topic, [message.log_time, message.log_time])
            s[0] = min(s[0], message.log_time)
            s[1] = max(s[1], message.log_time)
        topics = tuple(
            TopicInfo(topic, mtype, enc, count, *(spans.get(topic) or (None, None)))
            for topic, (mtype, enc, count) in sorted(m.channels.items())
        )
        starts = [t.start_ns for t in topics if t.start_ns is not None]
        ends = [t.end_ns for t in topics if t.end_ns is not None]
        return ProbeReport(
            path=str(path),
            format=f"mcap (profile {m.profile or 'none'})",
            size_bytes=Path(path).stat().st_size,
            start_ns=min(starts) if starts else None,
            end_ns=max(ends) if ends else None,
            message_count=sum(t.count for t in topics),
            topics=topics,
        )
    finally:
        m.close()
