"""Pose and image messages of ROS 1, ROS 2 and Foxglove, as plain samples (shared by mcap and rosbag1).

Decoded messages arrive as attribute objects (ROS 2 CDR via mcap-ros2, ROS 1 via rosbags,
protobuf) or dicts (JSON). Everything here reads fields through :func:`field_of`, so one adapter
serves every encoding of a schema.

Pose message types (one body per topic unless it is a TF type):

- ``geometry_msgs/msg/PoseStamped``, ``foxglove.PoseInFrame``: ``pose`` in ``frame_id``.
- ``geometry_msgs/msg/TransformStamped``: ``child_frame_id`` in ``header.frame_id``.
- TF types (many transforms per message, picked by parent/child frame names):
  ``tf2_msgs/msg/TFMessage``, ``foxglove.FrameTransform``, ``foxglove.FrameTransforms``.

Convention: a transform with parent P and child C is the pose ``C_in_P`` (ROS/Foxglove meaning:
it maps points in C to points in P), so the body's ``body_in_world`` is the transform with
parent = the MoCap world frame and child = the body frame. Frame names are compared without a
leading "/" (ROS 1 often writes "/world"). Quaternions x, y, z, w.
"""

from __future__ import annotations

import base64
from dataclasses import dataclass
from typing import Any, Iterator

# ROS 1 names as rosbags reports them are the ROS 2 spelling ("pkg/msg/Name").
POSE_TYPES = ("geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/TransformStamped", "foxglove.PoseInFrame")
TF_TYPES = ("tf2_msgs/msg/TFMessage", "foxglove.FrameTransform", "foxglove.FrameTransforms")
ALL_POSE_TYPES = POSE_TYPES + TF_TYPES
IMAGE_TYPES = ("sensor_msgs/msg/CompressedImage", "sensor_msgs/msg/Image", "foxglove.CompressedImage",
               "foxglove.RawImage")
RAW_IMAGE_TYPES = ("sensor_msgs/msg/Image", "foxglove.RawImage")


def ros_name(msgtype: str) -> str:
    """'geometry_msgs/PoseStamped' (ROS 1 spelling) -> 'geometry_msgs/msg/PoseStamped'."""
    parts = msgtype.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else msgtype


def field_of(obj: Any, name: str, default: Any = None) -> Any:
    """``obj.name`` or ``obj[name]`` (JSON dicts); ``default`` where absent."""
    if isinstance(obj, dict):
        return obj.get(name, default)
    return getattr(obj, name, default)


def time_ns(t: Any) -> int:
    """A ROS Time (sec, nanosec), protobuf Timestamp (seconds, nanos) or Foxglove JSON time (sec, nsec)."""
    if t is None:
        return 0
    sec = field_of(t, "sec", None)
    if sec is None:
        sec = field_of(t, "seconds", 0)
    ns = field_of(t, "nanosec", None)
    if ns is None:
        ns = field_of(t, "nanos", None)
    if ns is None:
        ns = field_of(t, "nsec", 0)
    return int(sec) * 1_000_000_000 + int(ns)


def strip_frame(name: str | None) -> str:
    return (name or "").lstrip("/")


@dataclass(frozen=True)
class PoseSample:
    """One pose ``child_in_parent`` at ``t_ns`` (the message's own stamp). ``child`` is "" for a plain pose."""

    t_ns: int
    parent: str
    child: str
    position: tuple[float, float, float]
    rotation_xyzw: tuple[float, float, float, float]


def _vec(v: Any) -> tuple[float, float, float]:
    return (float(field_of(v, "x", 0.0)), float(field_of(v, "y", 0.0)), float(field_of(v, "z", 0.0)))


def _quat(q: Any) -> tuple[float, float, float, float]:
    return (float(field_of(q, "x", 0.0)), float(field_of(q, "y", 0.0)), float(field_of(q, "z", 0.0)),
            float(field_of(q, "w", 0.0)))


def _ros_transform(m: Any) -> PoseSample:
    h, tr = field_of(m, "header"), field_of(m, "transform")
    return PoseSample(time_ns(field_of(h, "stamp")), strip_frame(field_of(h, "frame_id")),
                      strip_frame(field_of(m, "child_frame_id")), _vec(field_of(tr, "translation")),
                      _quat(field_of(tr, "rotation")))


def _fox_transform(m: Any) -> PoseSample:
    return PoseSample(time_ns(field_of(m, "timestamp")), strip_frame(field_of(m, "parent_frame_id")),
                      strip_frame(field_of(m, "child_frame_id")), _vec(field_of(m, "translation")),
                      _quat(field_of(m, "rotation")))


def pose_samples(msgtype: str, m: Any) -> Iterator[PoseSample]:
    """The poses one message carries (one, or many for TF types)."""
    if msgtype == "geometry_msgs/msg/PoseStamped":
        h, p = field_of(m, "header"), field_of(m, "pose")
        yield PoseSample(time_ns(field_of(h, "stamp")), strip_frame(field_of(h, "frame_id")), "",
                         _vec(field_of(p, "position")), _quat(field_of(p, "orientation")))
    elif msgtype == "foxglove.PoseInFrame":
        p = field_of(m, "pose")
        yield PoseSample(time_ns(field_of(m, "timestamp")), strip_frame(field_of(m, "frame_id")), "",
                         _vec(field_of(p, "position")), _quat(field_of(p, "orientation")))
    elif msgtype == "geometry_msgs/msg/TransformStamped":
        yield _ros_transform(m)
    elif msgtype == "tf2_msgs/msg/TFMessage":
        for t in field_of(m, "transforms", []) or []:
            yield _ros_transform(t)
    elif msgtype == "foxglove.FrameTransform":
        yield _fox_transform(m)
    elif msgtype == "foxglove.FrameTransforms":
        for t in field_of(m, "transforms", []) or []:
            yield _fox_transform(t)
    else:
        raise ValueError(f"not a pose message type: {msgtype}")


def image_bytes(data: Any) -> bytes | memoryview:
    """Image payload as bytes: JSON carries base64 text, the others bytes or uint8 arrays."""
    if isinstance(data, str):
        return base64.b64decode(data)
    if isinstance(data, (list, tuple)):
        return bytes(data)
    return data


@dataclass(frozen=True)
class ImageFields:
    t_ns: int
    raw: bool
    data: Any
    fmt: str = ""
    encoding: str = ""
    width: int = 0
    height: int = 0
    step: int = 0


def image_fields(msgtype: str, m: Any) -> ImageFields:
    """Stamp, payload and layout of any supported image message."""
    if msgtype.startswith("foxglove."):
        t = time_ns(field_of(m, "timestamp"))
    else:
        t = time_ns(field_of(field_of(m, "header"), "stamp"))
    data = image_bytes(field_of(m, "data", b""))
    if msgtype in RAW_IMAGE_TYPES:
        return ImageFields(t, True, data, encoding=str(field_of(m, "encoding", "")), width=int(field_of(m, "width", 0)),
                           height=int(field_of(m, "height", 0)), step=int(field_of(m, "step", 0)))
    return ImageFields(t, False, data, fmt=str(field_of(m, "format", "")))
