"""ROS 1 ``.bag`` recordings, read with the pure-Python ``rosbags`` package (no ROS install).

The same message types as the MCAP source (PoseStamped, TransformStamped, tf2_msgs/TFMessage,
CompressedImage, Image; see :mod:`pointdata.sources.tf`) and the same ``[source]`` keys, with
``kind = "rosbag1"``. Message definitions come from the bag's own connection records, so custom
builds of standard messages decode too. Times: header stamps, or with ``time_source = "log_time"``
the bag's receive time of each message.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

from ..errors import SourceError
from . import tf
from .base import Frame, PoseTrack, ProbeReport, TopicInfo
from .mcap import TopicFile, check_frames, collect_track, frames_from, static_tf
from .registry import SourceFormat, register
from .topics import TopicSourceConfig, load_topic_config


@dataclass(frozen=True)
class Rosbag1SourceConfig(TopicSourceConfig):
    """``kind = "rosbag1"``: one ROS 1 .bag file; the same keys and message types as ``mcap``."""

    kind: str = "rosbag1"


def _reader_types():
    try:
        from rosbags.rosbag1 import Reader
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    except ImportError as err:  # pragma: no cover - rosbags is a dependency
        raise SourceError("reading ROS 1 bags needs the 'rosbags' package (pip install rosbags)") from err
    return Reader, Stores, get_types_from_msg, get_typestore


class _Bag:
    """An open ROS 1 bag with its typestore; library errors become one-line :class:`SourceError`."""

    def __init__(self, path: str | Path):
        Reader, Stores, get_types_from_msg, get_typestore = _reader_types()
        self.path = Path(path)
        if not self.path.is_file():
            raise SourceError("recording not found", path=self.path)
        self.reader = Reader(self.path)
        try:
            self.reader.open()
        except Exception as err:
            raise self.corrupt(err) from err
        self.typestore = get_typestore(Stores.ROS1_NOETIC)
        self.undefined: dict[str, str] = {}  # msgtype -> why it has no definition
        for c in self.reader.connections:  # types Noetic lacks (tf2_msgs/TFMessage ...) from the bag itself
            if c.msgtype in self.typestore.types:
                continue
            try:
                found = get_types_from_msg(c.msgdef.data, c.msgtype) if c.msgdef and c.msgdef.data else {}
                self.typestore.register({k: v for k, v in found.items() if k not in self.typestore.types})
            except Exception as err:  # a definition rosbags cannot parse: only that topic is unusable
                self.undefined[c.msgtype] = f"{type(err).__name__}: {err}"
        self.channels: dict[str, tuple[str, str, int]] = {}
        for c in self.reader.connections:
            mtype, _, n = self.channels.get(c.topic, (tf.ros_name(c.msgtype), "ros1", 0))
            self.channels[c.topic] = (mtype, "ros1", n + int(c.msgcount))

    def corrupt(self, err: Exception) -> SourceError:
        return SourceError(f"truncated or corrupt ROS 1 bag ({type(err).__name__}: {err})", path=self.path)

    def require(self, topic: str, allowed: tuple[str, ...], role: str) -> str:
        if topic not in self.channels:
            have = ", ".join(f"{t} ({v[0]})" for t, v in sorted(self.channels.items())) or "none"
            raise SourceError(f"{role} topic {topic!r} not in the recording; topics: {have}", path=self.path)
        mtype, _, count = self.channels[topic]
        if mtype not in allowed:
            raise SourceError(f"{role} topic {topic!r} has type {mtype!r}; supported: {', '.join(allowed)}",
                              path=self.path)
        if count == 0:
            raise SourceError(f"{role} topic {topic!r} has no messages", path=self.path)
        raw_type = next(c.msgtype for c in self.reader.connections if c.topic == topic)
        if raw_type not in self.typestore.types:
            why = self.undefined.get(raw_type, "no definition in the bag")
            raise SourceError(f"{role} topic {topic!r}: message type {raw_type!r} cannot be decoded ({why})",
                              path=self.path)
        return mtype

    def iter_typed(self, topic: str) -> Iterator[tuple[str, Any, int]]:
        conns = [c for c in self.reader.connections if c.topic == topic]
        try:
            for conn, timestamp, raw in self.reader.messages(connections=conns):
                msg = self.typestore.deserialize_ros1(raw, conn.msgtype)
                yield tf.ros_name(conn.msgtype), msg, int(timestamp)
        except SourceError:
            raise
        except Exception as err:
            raise self.corrupt(err) from err

    def close(self) -> None:
        if self.reader.bio is not None:  # rosbags refuses a second close
            self.reader.close()


class Rosbag1Recording:
    """``kind = "rosbag1"``: a pointing session in one ROS 1 bag (see module docstring)."""

    def __init__(self, path: str | Path, config: Rosbag1SourceConfig, *, directory: str | Path | None = None):
        self.path = Path(path)
        self.config = config
        self._bag = _Bag(self.path)
        try:
            self._topics = {"camera": config.camera_pose_topic, "finger": config.finger_pose_topic}
            for body, topic in self._topics.items():
                mtype = self._bag.require(topic, tf.ALL_POSE_TYPES, f"{body} pose")
                check_frames(self.path, body, topic, mtype, config)
            self._bag.require(config.image_topic, tf.IMAGE_TYPES, "image")
        except BaseException:
            self._bag.close()
            raise

    def close(self) -> None:
        self._bag.close()

    def __enter__(self) -> Rosbag1Recording:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def frame_count(self) -> int | None:
        return self._bag.channels[self.config.image_topic][2] or None

    def pose_track(self, body: str) -> PoseTrack:
        topic = self._topics[body]
        return collect_track(self._bag.iter_typed(topic), body, topic, self.config, self.path,
                             static=lambda: static_tf(self._bag))

    def frames(self) -> Iterator[Frame]:
        return frames_from(self._bag.iter_typed(self.config.image_topic), self.config, self.path)


def probe_rosbag1(path: str | Path) -> ProbeReport:
    """Topics, types, counts and receive-time spans of a ROS 1 bag (from its index; no message is read)."""
    bag = _Bag(path)
    try:
        spans: dict[str, list[int]] = {}
        for conn in bag.reader.connections:  # the bag's index has every message's time: no data is read
            times = [int(ix.time) for ix in bag.reader.indexes.get(conn.id, [])]
            if times:
                s = spans.setdefault(conn.topic, [min(times), max(times)])
                s[0], s[1] = min(s[0], min(times)), max(s[1], max(times))
        topics = tuple(TopicInfo(t, mtype, enc, n, *(spans.get(t) or (None, None)))
                       for t, (mtype, enc, n) in sorted(bag.channels.items()))
        starts = [t.start_ns for t in topics if t.start_ns is not None]
        ends = [t.end_ns for t in topics if t.end_ns is not None]
        return ProbeReport(path=str(path), format="rosbag1", size_bytes=Path(path).stat().st_size,
                           start_ns=min(starts) if starts else None, end_ns=max(ends) if ends else None,
                           message_count=sum(t.count for t in topics), topics=topics)
    finally:
        bag.close()


register(SourceFormat("rosbag1", config=Rosbag1SourceConfig, open=Rosbag1Recording, probe=probe_rosbag1,
                      suffixes=(".bag",), load_config=lambda src: load_topic_config(src, Rosbag1SourceConfig),
                      topics=lambda path: TopicFile(_Bag(path))))
