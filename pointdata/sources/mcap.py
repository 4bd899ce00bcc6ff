"""MCAP recordings, read with the ``mcap`` library: ROS 2 (CDR) and Foxglove (protobuf, JSON) schemas.

Poses: geometry_msgs/msg/PoseStamped, geometry_msgs/msg/TransformStamped, tf2_msgs/msg/TFMessage,
foxglove.PoseInFrame, foxglove.FrameTransform(s) (see :mod:`pointdata.sources.tf`). Images:
sensor_msgs/msg/CompressedImage, sensor_msgs/msg/Image (rgb8, bgr8, mono8, rgba8, bgra8),
foxglove.CompressedImage, foxglove.RawImage. Times are the messages' own stamps (header.stamp /
timestamp) unless ``time_source = "log_time"``: a bag's log_time is when the recorder received
the message, and in simulation header stamps are sim time.
"""

from __future__ import annotations

import json
import struct
from collections import defaultdict
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path
from typing import IO, Any, Callable, Iterable, Iterator

import numpy as np
from mcap.decoder import DecoderFactory as _McapDecoderFactory
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from ..errors import DamagedRecordingError, SourceError
from ..session import QUATERNION_TOLERANCE
from . import tf
from .base import Frame, PoseTrack, ProbeReport, TopicInfo
from .registry import SourceFormat, register
from .topics import TIME_SOURCES, TopicSourceConfig, load_topic_config

POSE_TYPES = tf.ALL_POSE_TYPES
IMAGE_TYPES = tf.IMAGE_TYPES
ENCODINGS = ("cdr", "protobuf", "json")


@dataclass(frozen=True)
class McapSourceConfig(TopicSourceConfig):
    """``kind = "mcap"``: one MCAP file (ROS 2 CDR, or Foxglove schemas in protobuf / JSON).

    A pose topic carries PoseStamped / TransformStamped / foxglove.PoseInFrame messages for one
    body, or TF (tf2_msgs/msg/TFMessage, foxglove.FrameTransform(s)): then ``<body>_parent_frame``
    and ``<body>_child_frame`` pick the transform ``child_in_parent`` that is ``body_in_world``.
    ``time_source``: "header" (the message's own stamp, default) or "log_time" (when the recorder
    received it).
    """

    kind: str = "mcap"


class JsonDecoderFactory(_McapDecoderFactory):
    """``json`` message encoding (Foxglove's JSON schemas): messages decode to dicts."""

    def decoder_for(self, message_encoding: str, schema) -> Callable[[bytes], Any] | None:
        if message_encoding != "json":
            return None
        return lambda data: json.loads(bytes(data).decode("utf-8"))


def _decoder_factories() -> list:
    out: list = [DecoderFactory(), JsonDecoderFactory()]
    try:
        from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory
    except ImportError:  # protobuf support is optional: such topics then fail with a clear error
        return out
    return out + [ProtobufDecoderFactory()]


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
            self.reader = make_reader(self._file, validate_crcs=True, decoder_factories=_decoder_factories())
            self.summary = self.reader.get_summary()
            self.profile = self.reader.get_header().profile
        except Exception as err:  # the mcap library raises many types for a damaged file
            self.close()
            raise self.corrupt(err) from err
        self.channels = self._channels()

    def corrupt(self, err: Exception) -> DamagedRecordingError:
        detail = str(err) or type(err).__name__
        if len(detail) > 160:
            detail = detail[:157] + "..."
        return DamagedRecordingError(f"truncated or corrupt MCAP file ({type(err).__name__}: {detail}); "
                                     "`pointdata ingest --on-error skip` keeps the frames before the damage",
                                     path=self.path, salvage=partial(salvage_mcap, self.path), format="MCAP")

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

    def iter_typed(self, topic: str) -> Iterator[tuple[str, Any, int]]:
        """(message type, decoded message, log_time ns) of one topic, in log-time order."""
        mtype = self.channels[topic][0]
        try:
            for _, _, message, decoded in self.reader.iter_decoded_messages(topics=[topic]):
                yield mtype, decoded, int(message.log_time)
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
        if enc not in ENCODINGS:
            raise SourceError(f"{role} topic {topic!r} has message encoding {enc!r}; supported: {', '.join(ENCODINGS)}",
                              path=self.path)
        if count == 0 and self.summary is not None:
            raise SourceError(f"{role} topic {topic!r} has no messages", path=self.path)
        return mtype

    def close(self) -> None:
        self._file.close()


def salvage_mcap(src: Path, dst: Path) -> dict:
    """Copy the readable start of a damaged MCAP ``src`` into a well-formed ``dst``.

    Reads records with mcap's non-seeking stream reader (no footer or summary needed) until the
    first error, so a file cut short keeps every complete chunk before the cut. Returns where it
    stopped: ``{"messages", "last_log_time_ns", "stopped_at_byte", "size_bytes", "reason"}``.
    The ``salvage`` of the :class:`~pointdata.errors.DamagedRecordingError` an MCAP file raises.
    """
    from mcap.records import Channel, Header, Message, Schema
    from mcap.stream_reader import StreamReader
    from mcap.writer import Writer

    n, last, reason, good = 0, None, "end of file", 0
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    with open(src, "rb") as f, open(dst, "wb") as g:
        w = Writer(g)
        started = False
        try:
            for rec in StreamReader(f, skip_magic=False).records:
                if isinstance(rec, Header):
                    w.start(rec.profile, rec.library)
                    started = True
                elif not started:
                    continue
                elif isinstance(rec, Schema):
                    schema_ids[rec.id] = w.register_schema(rec.name, rec.encoding, rec.data)
                elif isinstance(rec, Channel):
                    channel_ids[rec.id] = w.register_channel(rec.topic, rec.message_encoding,
                                                             schema_ids.get(rec.schema_id, 0), dict(rec.metadata))
                elif isinstance(rec, Message) and rec.channel_id in channel_ids:
                    w.add_message(channel_ids[rec.channel_id], rec.log_time, rec.data, rec.publish_time, rec.sequence)
                    n += 1
                    last = int(rec.log_time)
                    good = f.tell()  # end of the last record read whole (a chunk is read at once)
        except Exception as err:  # the damage: anything the stream reader cannot parse
            reason = f"{type(err).__name__}: {err}"
        stopped = good
        if not started:
            w.start()
        w.finish()
    return {"messages": n, "last_log_time_ns": last, "stopped_at_byte": stopped,
            "size_bytes": Path(src).stat().st_size, "reason": reason}


class McapRecording:
    """A pointing session recorded as one MCAP file (see module docstring)."""

    def __init__(self, path: str | Path, config: McapSourceConfig, *, directory: str | Path | None = None):
        self.path = Path(path)
        self.config = config
        self._mcap = _Mcap(self.path)
        self._topics = {"camera": config.camera_pose_topic, "finger": config.finger_pose_topic}
        self._types = {}
        try:
            for body, topic in self._topics.items():
                self._types[body] = self._mcap.require(topic, POSE_TYPES, f"{body} pose")
                check_frames(self.path, body, topic, self._types[body], config)
            self.image_type = self._mcap.require(config.image_topic, IMAGE_TYPES, "image")
        except BaseException:  # a partial open is rolled back
            self._mcap.close()
            raise

    def close(self) -> None:
        self._mcap.close()

    def __enter__(self) -> McapRecording:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def frame_count(self) -> int | None:
        return self._mcap.channels[self.config.image_topic][2] or None

    def _fast(self, body: str) -> bool:
        topic = self._topics[body]
        return (self._types[body] == "geometry_msgs/msg/PoseStamped" and self._mcap.channels[topic][1] == "cdr"
                and self.config.tf_frames(body)[0] is None)

    def pose_track(self, body: str) -> PoseTrack:
        topic = self._topics[body]
        if self._fast(body):
            cached = getattr(self, "_pose_cache", {}).pop(body, None)
            if cached is not None:
                return cached
            # both bodies' PoseStamped in one pass over the file (their messages share every chunk with
            # the images, so each pass decompresses the whole recording)
            bodies = [b for b in self._topics if self._fast(b)]
            per_topic = scan_messages(self._mcap, {self._topics[b] for b in bodies})
            if per_topic is not None:
                use_log = self.config.time_source == "log_time"
                self._pose_cache = {}
                for b in bodies:
                    fast = _pose_stamped_cdr(per_topic[self._topics[b]], use_log)
                    if fast is None:
                        self._pose_cache = {}
                        break
                    self._pose_cache[b] = make_track(self._topics[b], *fast, self.path)
                if body in self._pose_cache:
                    return self._pose_cache.pop(body)
            fast = _pose_stamped_cdr(self._mcap.iter_raw([topic]), self.config.time_source == "log_time")
            if fast is not None:
                return make_track(topic, *fast, self.path)
        return collect_track(self._mcap.iter_typed(topic), body, topic, self.config, self.path,
                             static=lambda: static_tf(self._mcap))

    def frames(self) -> Iterator[Frame]:
        fast = fast_frames(self._mcap, self.config.image_topic, self.config, self.path)
        if fast is not None:
            return fast
        return frames_from(self._mcap.iter_typed(self.config.image_topic), self.config, self.path)



class _Raw:
    __slots__ = ("data", "log_time")

    def __init__(self, data, log_time: int):
        self.data, self.log_time = data, log_time


def _chunk_data(m: _Mcap, ci) -> bytes | None:
    """The decompressed records of the chunk ``ci`` (a ChunkIndex), CRC checked; None if not readable here."""
    import zlib

    try:
        f = m._file
        f.seek(ci.chunk_start_offset)
        head = f.read(9)
        if len(head) < 9 or head[0] != 0x06:
            return None
        (length,) = struct.unpack_from("<Q", head, 1)
        body = f.read(length)
        _, _, usize, crc, clen = struct.unpack_from("<QQQII", body, 0)
        comp = body[32:32 + clen].decode()
        (rlen,) = struct.unpack_from("<Q", body, 32 + clen)
        raw = body[40 + clen:40 + clen + rlen]
        if comp == "":
            data = raw
        elif comp == "zstd":
            import zstandard

            data = zstandard.ZstdDecompressor().decompress(raw, max_output_size=usize)
        elif comp == "lz4":
            import lz4.frame

            data = lz4.frame.decompress(raw)
        else:
            return None
        if len(data) != usize or (crc and zlib.crc32(data) != crc):
            raise m.corrupt(ValueError(f"chunk at byte {ci.chunk_start_offset}: CRC or size mismatch"))
        return data
    except SourceError:
        raise
    except Exception as err:  # damaged chunk
        raise m.corrupt(err) from err


def _records(data: bytes, ids: dict):
    """(topic, log_time, offset, payload view) of the Message records of ``ids`` in a chunk's records."""
    mv = memoryview(data)
    pos, n = 0, len(data)
    unpack = struct.unpack_from
    while pos + 9 <= n:
        op = data[pos]
        (ln,) = unpack("<Q", data, pos + 1)
        b = pos + 9
        if op == 0x05:
            (cid,) = unpack("<H", data, b)
            topic = ids.get(cid)
            if topic is not None:
                (log_time,) = unpack("<Q", data, b + 6)
                yield topic, log_time, pos, mv[b + 22:b + ln]
        pos = b + ln


def scan_messages(m: _Mcap, topics: set[str]) -> dict[str, list] | None:
    """The messages of ``topics`` (as (None, None, message) triples with ``.data`` and ``.log_time``),
    in one pass over the chunks that hold them, records split with struct (no objects for the other
    messages). CRCs are checked. None when the file has no chunk index (the caller reads it the slow way).
    """
    s = m.summary
    if s is None or not s.chunk_indexes:
        return None
    ids = {cid: ch.topic for cid, ch in s.channels.items() if ch.topic in topics}
    out: dict[str, list] = {t: [] for t in topics}
    for ci in sorted(s.chunk_indexes, key=lambda c: c.chunk_start_offset):
        if ci.message_index_offsets and not (set(ci.message_index_offsets) & set(ids)):
            continue
        data = _chunk_data(m, ci)
        if data is None:
            return None
        for topic, log_time, _, payload in _records(data, ids):
            # a copy (small): a view would keep the whole decompressed chunk, images and all, alive
            out[topic].append((None, None, _Raw(bytes(payload), log_time)))
    return out


def _cdr_string(data, pos: int, e: str) -> tuple[str, int]:
    pos = 4 + ((pos - 4 + 3) & ~3)
    (n,) = struct.unpack_from(e + "I", data, pos)
    return bytes(data[pos + 4:pos + 4 + max(n - 1, 0)]).decode("utf-8", "replace"), pos + 4 + n


def _compressed_image_cdr(data) -> tuple[int, str, memoryview] | None:
    """(stamp ns, format, JPEG/PNG bytes) of a sensor_msgs/msg/CompressedImage in plain CDR, or None."""
    if len(data) < 16 or data[0] != 0 or data[1] not in (0, 1):
        return None
    e = "<" if data[1] == 1 else ">"
    try:
        sec, nsec = struct.unpack_from(e + "iI", data, 4)
        _, pos = _cdr_string(data, 12, e)  # header.frame_id
        fmt, pos = _cdr_string(data, pos, e)
        pos = 4 + ((pos - 4 + 3) & ~3)
        (n,) = struct.unpack_from(e + "I", data, pos)
        if pos + 4 + n > len(data):
            return None
        return sec * 1_000_000_000 + nsec, fmt, data[pos + 4:pos + 4 + n]
    except (struct.error, IndexError):
        return None


def fast_frames(m: _Mcap, topic: str, config, path: Path) -> Iterator[Frame] | None:
    """CompressedImage frames (CDR) straight from the chunks, in the library's log-time order: chunk by
    chunk when the chunks' time ranges do not overlap, each chunk's messages sorted by (log time, offset).
    None when that order cannot be had this way (the caller uses the library)."""
    s = m.summary
    if s is None or not s.chunk_indexes or m.channels.get(topic, ("",))[0] != "sensor_msgs/msg/CompressedImage":
        return None
    ids = {cid: ch.topic for cid, ch in s.channels.items() if ch.topic == topic}
    if not ids or any(ch.message_encoding != "cdr" for cid, ch in s.channels.items() if cid in ids):
        return None
    chunks = [c for c in sorted(s.chunk_indexes, key=lambda c: c.chunk_start_offset)
              if not c.message_index_offsets or set(c.message_index_offsets) & set(ids)]
    if any(a.message_end_time > b.message_start_time for a, b in zip(chunks, chunks[1:])):  # ties: offset order, as the library
        return None
    schema = s.schemas.get(next(iter(s.channels[c].schema_id for c in ids)))
    origin = f"{path} {topic}"
    use_log = config.time_source == "log_time"

    def gen() -> Iterator[Frame]:
        slow = None
        i = 0
        for ci in chunks:
            data = _chunk_data(m, ci)
            if data is None:
                raise m.corrupt(ValueError(f"chunk at byte {ci.chunk_start_offset} cannot be read"))
            for _, log_time, _, payload in sorted(_records(data, ids), key=lambda r: (r[1], r[2])):
                got = _compressed_image_cdr(payload)
                if got is None:  # not plain CDR: this message through the library's decoder
                    if slow is None:
                        slow = DecoderFactory().decoder_for("cdr", schema)
                    f = tf.image_fields("sensor_msgs/msg/CompressedImage", slow(bytes(payload)))
                    got = (f.t_ns, f.fmt, f.data)
                t, fmt, blob = got
                yield Frame(i, log_time if use_log else t, "compressed", blob, fmt=fmt, origin=origin)
                i += 1

    return gen()


def _pose_stamped_cdr(messages, use_log_time: bool):
    """Fast path for the commonest pose topic: geometry_msgs/msg/PoseStamped in plain CDR (XCDR1, either
    byte order), decoded with struct instead of the generic dynamic decoder (~10x fewer Python calls).

    Layout after the 4-byte encapsulation header: int32 sec, uint32 nanosec, uint32 len + frame_id
    bytes, padding to 8 (relative to the body), 7 float64 (position xyz, orientation xyzw).
    Returns (t_ns, positions, rotations), or None if a message is not in that layout (the caller
    then uses the generic decoder, which reports the problem precisely).
    """
    t, vals = [], []
    for _, _, message in messages:
        data = message.data
        if len(data) < 16 or data[0] != 0 or data[1] not in (0, 1):
            return None
        e = "<" if data[1] == 1 else ">"
        sec, nsec, n = struct.unpack_from(e + "iII", data, 4)
        body = (12 + n + 7) & ~7
        if 4 + body + 56 > len(data):
            return None
        vals.append(struct.unpack_from(e + "7d", data, 4 + body))
        t.append(int(message.log_time) if use_log_time else sec * 1_000_000_000 + nsec)
    if not t:
        return None
    v = np.array(vals, dtype=float)
    return np.array(t, np.int64), v[:, :3], v[:, 3:]


TopicConfig = TopicSourceConfig  # mcap and rosbag1 configs


def static_tf(reader) -> Iterator[tuple[str, Any, int]]:
    """The messages of every /tf_static topic (latched transforms) of an _Mcap or _Bag."""
    for topic, (mtype, _, _) in sorted(reader.channels.items()):
        if tf.is_static_topic(topic, mtype):
            yield from reader.iter_typed(topic)


def check_frames(path: Path, body: str, topic: str, msgtype: str, config: TopicConfig) -> None:
    """TF topics need parent/child frame names; plain pose topics accept them as a filter."""
    parent, child = config.tf_frames(body)
    if msgtype in tf.TF_TYPES and parent is None:
        raise SourceError(
            f"{body} pose topic {topic!r} carries TF ({msgtype}): set {body}_parent_frame and {body}_child_frame "
            "in [source] (the MoCap world frame and the body's frame)", path=path)


def collect_track(messages: Iterable[tuple[str, Any, int]], body: str, topic: str, config: TopicConfig,
                  path: Path, static: Callable[[], Iterable[tuple[str, Any, int]]] | None = None) -> PoseTrack:
    """Pose samples of one body from (type, message, log_time) triples: TF filtered by frames, stamped
    by header/timestamp or log_time (``config.time_source``).

    TF: the transform ``child`` in ``parent`` when the topic carries it; otherwise the chain of
    transforms that joins them (world -> mocap -> camera_marker), with the links from ``static()``
    (the recording's /tf_static messages) held constant (:func:`pointdata.sources.tf.compose_chain`).
    """
    parent, child = config.tf_frames(body)
    want_parent, want_child = tf.strip_frame(parent), tf.strip_frame(child)
    use_log = config.time_source == "log_time"
    t, pos, rot = [], [], []
    pairs: dict[tuple[str, str], int] = {}
    other: dict[tuple[str, str], tuple[list, list, list]] = {}  # every other link on the topic, for chains
    for msgtype, m, log_ns in messages:
        for s in tf.pose_samples(msgtype, m):
            pairs[(s.parent, s.child)] = pairs.get((s.parent, s.child), 0) + 1
            if parent is not None and (s.parent != want_parent or (s.child and s.child != want_child)):
                if s.child:
                    lt, lp, lr = other.setdefault((s.parent, s.child), ([], [], []))
                    lt.append(log_ns if use_log else s.t_ns)
                    lp.append(s.position)
                    lr.append(s.rotation_xyzw)
                continue
            t.append(log_ns if use_log else s.t_ns)
            pos.append(s.position)
            rot.append(s.rotation_xyzw)
    if not t and parent is not None and want_child:
        track = _chain_track(body, topic, want_parent, want_child, other, static, path)
        if track is not None:
            return track
    if not t:
        if not pairs:
            raise SourceError(f"{body} pose topic {topic!r} has no messages", path=path)
        have = ", ".join(f"{p or '?'} -> {c or '(pose)'} ({n})" for (p, c), n in sorted(pairs.items()))
        raise SourceError(
            f"{body} pose topic {topic!r} has no transform {parent} -> {child}, and no chain of transforms "
            f"joins them (with /tf_static); parent -> child pairs on it: {have}",
            path=path)
    return make_track(f"{topic}" + (f" {want_parent}->{want_child}" if parent is not None else ""),
                      np.array(t, np.int64), np.array(pos, float), np.array(rot, float), path)


def _chain_track(body: str, topic: str, world: str, frame: str, other: dict, static, path: Path) -> PoseTrack | None:
    """``frame`` in ``world`` through a chain of TF links (the topic's, then /tf_static's), or None."""
    fixed: dict[tuple[str, str], tuple[tuple, tuple]] = {}
    if static is not None:
        for msgtype, m, _ in static():
            for s in tf.pose_samples(msgtype, m):
                if s.child:
                    fixed[(s.parent, s.child)] = (s.position, s.rotation_xyzw)  # latched: the last one holds
    chain = tf.find_chain(set(other) | set(fixed), world, frame)
    if chain is None:
        return None
    links = {}
    for p, c, _ in chain:
        if (p, c) in other:
            lt, lp, lr = other[(p, c)]
            links[(p, c)] = make_track(f"{topic} {p}->{c}", np.array(lt, np.int64), np.array(lp, float),
                                       np.array(lr, float), path)
    for p, c, _ in chain:
        if (p, c) in fixed:
            fp, fr = np.array(fixed[(p, c)][0], float), np.array(fixed[(p, c)][1], float)
            if not (np.isfinite(fp).all() and abs(np.linalg.norm(fr) - 1.0) <= QUATERNION_TOLERANCE):
                raise SourceError(f"static transform {p} -> {c} is not a valid pose ({fp.tolist()}, {fr.tolist()})",
                                  path=path, item=f"{body} chain {world}->{frame}")
    t, pos, rot, zero = tf.compose_chain(chain, links, fixed)
    via = " -> ".join([world] + [c if fwd else p for p, c, fwd in chain])
    track = make_track(f"{topic} {via}", t, pos, rot, path)
    if zero is not None and len(zero) == len(track):
        track = replace(track, zero_quaternion=zero)
    return track


def frames_from(messages: Iterable[tuple[str, Any, int]], config: TopicConfig, path: Path) -> Iterator[Frame]:
    """Image messages -> :class:`Frame` (stamp from the message, or log_time with ``time_source``)."""
    origin = f"{path} {config.image_topic}"
    use_log = config.time_source == "log_time"
    for i, (msgtype, m, log_ns) in enumerate(messages):
        f = tf.image_fields(msgtype, m)
        t = log_ns if use_log else f.t_ns
        if f.raw:
            yield Frame(i, t, f.encoding, f.data, f.width, f.height, f.step, origin=origin)
        else:
            yield Frame(i, t, "compressed", f.data, fmt=f.fmt, origin=origin)


def make_track(name: str, t: np.ndarray, pos: np.ndarray, rot: np.ndarray, path: Path) -> PoseTrack:
    """Validate and sort raw pose samples. NaN rows mean untracked, and so does a (0, 0, 0, 0) quaternion
    (lost tracking, as several MoCap bridges send it; marked in ``zero_quaternion``); other non-unit
    quaternions are errors."""
    with np.errstate(invalid="ignore"):
        zero = ~np.isnan(rot).any(axis=1) & (np.abs(rot).max(axis=1, initial=0.0) < 1e-9)
    bad = np.isnan(pos).any(axis=1) | np.isnan(rot).any(axis=1) | zero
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
            f"non-unit quaternion {[round(float(v), 6) for v in rot[i]]} (norm {norm[i]:.6f}); "
            f"{int(off.sum())} of {len(rot)} poses affected",
            path=path,
            item=f"{name} message {i}",
        )
    rot = rot / np.where(bad, 1.0, norm)[:, None]
    order = np.argsort(t, kind="stable")
    t, pos, rot, zero = t[order], pos[order], rot[order], zero[order]
    dup = np.flatnonzero(np.diff(t) == 0) + 1  # a pose republished with the same stamp: keep the first
    if dup.size:
        keep = np.ones(len(t), bool)
        keep[dup] = False
        t, pos, rot, zero = t[keep], pos[keep], rot[keep], zero[keep]
    return PoseTrack(name, t, pos, rot, zero_quaternion=zero if zero.any() else None)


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


def read_pose_track(path: str | Path, topic: str, *, parent_frame: str | None = None, child_frame: str | None = None,
                    time_source: str = "header") -> PoseTrack:
    """The poses of one body from one topic of an MCAP file, without a session (for notebooks, checks).

    For TF topics give ``parent_frame`` and ``child_frame``: the track is ``child_in_parent``.
    ``time_source``: "header" (message stamps) or "log_time" (receive times).
    """
    with TopicFile(_Mcap(path)) as f:
        return f.pose_track(topic, parent_frame=parent_frame, child_frame=child_frame, time_source=time_source,
                            role="camera")


class TopicFile:
    """Any pose or image topic of a topic container (an MCAP file; a ROS 1 bag through
    :mod:`pointdata.sources.rosbag1`) read by name, with the session readers' rules: every pose type
    (PoseStamped, TransformStamped, TF with frame names and /tf_static chains, Foxglove), every image
    type, and ``time_source``. What :func:`pointdata.sources.open_topics` returns; the calibration
    tools read their board, target and tip topics with it."""

    def __init__(self, container):
        self._c = container
        self.path = container.path

    @property
    def channels(self) -> dict[str, tuple[str, str, int]]:
        """topic -> (message type, message encoding, count)."""
        return self._c.channels

    def pose_topics(self) -> list[str]:
        return sorted(t for t, (mtype, _, _) in self._c.channels.items() if mtype in POSE_TYPES)

    def image_topics(self) -> list[str]:
        return sorted(t for t, (mtype, _, _) in self._c.channels.items() if mtype in IMAGE_TYPES)

    def pose_track(self, topic: str, *, parent_frame: str | None = None, child_frame: str | None = None,
                   time_source: str = "header", role: str = "body") -> PoseTrack:
        """The poses on ``topic`` (``role`` names it in errors: "board" -> "board pose topic ...").
        TF topics need ``parent_frame`` and ``child_frame``: the track is ``child_in_parent``."""
        if time_source not in TIME_SOURCES:
            raise SourceError(f"time_source must be one of {', '.join(TIME_SOURCES)}, got {time_source!r}",
                              path=self.path)
        sel = _OneTopic(topic, parent_frame, child_frame, time_source)
        mtype = self._c.require(topic, POSE_TYPES, f"{role} pose")
        check_frames(self.path, role, topic, mtype, sel)
        use_log = time_source == "log_time"
        if (isinstance(self._c, _Mcap) and mtype == "geometry_msgs/msg/PoseStamped" and parent_frame is None
                and self._c.channels[topic][1] == "cdr"):
            fast = _pose_stamped_cdr(self._c.iter_raw([topic]), use_log)
            if fast is not None:
                return make_track(topic, *fast, self.path)
        return collect_track(self._c.iter_typed(topic), role, topic, sel, self.path, static=lambda: static_tf(self._c))

    def frames(self, topic: str, *, time_source: str = "header") -> Iterator[Frame]:
        """The image frames on ``topic``, in recording order (not decoded)."""
        self._c.require(topic, IMAGE_TYPES, "image")
        sel = _OneTopic(topic, None, None, time_source)
        if isinstance(self._c, _Mcap):
            fast = fast_frames(self._c, topic, sel, self.path)
            if fast is not None:
                return fast
        return frames_from(self._c.iter_typed(topic), sel, self.path)

    def close(self) -> None:
        self._c.close()

    def __enter__(self) -> TopicFile:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass(frozen=True)
class _OneTopic:
    """The config :func:`collect_track` / :func:`frames_from` read, for one topic named on its own."""

    image_topic: str
    parent_frame: str | None
    child_frame: str | None
    time_source: str

    def tf_frames(self, body: str) -> tuple[str | None, str | None]:
        return self.parent_frame, self.child_frame


register(SourceFormat("mcap", config=McapSourceConfig, open=McapRecording, probe=probe_mcap, suffixes=(".mcap",),
                      load_config=lambda src: load_topic_config(src, McapSourceConfig),
                      topics=lambda path: TopicFile(_Mcap(path))))
