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

import numpy as np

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


# ---------------------------------------------------------------------------------------------- chains

#: Intermediate links of a chain that move (published on /tf) are interpolated at the times of the
#: body's own link; two of their samples further apart than this give no pose (NaN: untracked).
CHAIN_MAX_GAP_S = 0.1


def is_static_topic(topic: str, msgtype: str) -> bool:
    """A latched TF topic (``/tf_static``, ``/ns/tf_static``) of a TF type."""
    return msgtype in TF_TYPES and topic.rstrip("/").split("/")[-1] == "tf_static"


def find_chain(pairs, world: str, body: str) -> list[tuple[str, str, bool]] | None:
    """The shortest path of transforms from ``world`` to ``body`` through the (parent, child) ``pairs``.

    Returns ``[(parent, child, forward), ...]`` in order from the world: ``forward`` when the link is
    walked parent -> child (its transform is used as is), False when walked child -> parent (inverted),
    so bodies can be named by frame even when the world is not their direct parent, or not the root.
    None when no path exists.
    """
    from collections import deque

    nbrs: dict[str, list[tuple[str, tuple[str, str, bool]]]] = {}
    for p, c in pairs:
        if not p or not c or p == c:
            continue
        nbrs.setdefault(p, []).append((c, (p, c, True)))
        nbrs.setdefault(c, []).append((p, (p, c, False)))
    prev: dict[str, tuple[str, tuple[str, str, bool]] | None] = {world: None}
    queue = deque([world])
    while queue:
        f = queue.popleft()
        if f == body:
            break
        for g, link in nbrs.get(f, []):
            if g not in prev:
                prev[g] = (f, link)
                queue.append(g)
    if body not in prev or body == world:
        return None
    path = []
    f = body
    while prev[f] is not None:
        f0, link = prev[f]  # type: ignore[misc]
        path.append(link)
        f = f0
    return path[::-1]


def _compose(p1, r1, p2, r2):
    """(p1, R1) * (p2, R2), vectorised; rows with NaN stay NaN."""
    from scipy.spatial.transform import Rotation

    n = max(len(p1), len(p2))
    p1, r1, p2, r2 = (np.broadcast_to(a, (n, a.shape[1])) for a in (p1, r1, p2, r2))
    out_p, out_r = np.full((n, 3), np.nan), np.full((n, 4), np.nan)
    ok = np.isfinite(p1).all(1) & np.isfinite(r1).all(1) & np.isfinite(p2).all(1) & np.isfinite(r2).all(1)
    if ok.any():
        R1 = Rotation.from_quat(r1[ok])
        out_p[ok] = p1[ok] + R1.apply(p2[ok])
        out_r[ok] = (R1 * Rotation.from_quat(r2[ok])).as_quat()
    return out_p, out_r


def _invert(p, r):
    from scipy.spatial.transform import Rotation

    out_p, out_r = np.full(p.shape, np.nan), np.full(r.shape, np.nan)
    ok = np.isfinite(p).all(1) & np.isfinite(r).all(1)
    if ok.any():
        inv = Rotation.from_quat(r[ok]).inv()
        out_p[ok] = -inv.apply(p[ok])
        out_r[ok] = inv.as_quat()
    return out_p, out_r


def compose_chain(chain: list[tuple[str, str, bool]], links: dict, static: dict):
    """``body_in_world`` along ``chain`` (from :func:`find_chain`).

    ``links``: (parent, child) -> :class:`~pointdata.sources.base.PoseTrack` of that transform over
    time (from /tf); ``static``: (parent, child) -> (position (3,), rotation_xyzw (4,)) (from
    /tf_static, or a /tf link published once). The result is stamped at the samples of the moving
    link nearest the body; other moving links are interpolated there (linear / SLERP, at most
    :data:`CHAIN_MAX_GAP_S` between their samples). Returns (t_ns, position (N, 3), rotation (N, 4),
    zero_quaternion (N,) bool or None).
    """
    from ..sync import interpolate

    moving = [(p, c) for p, c, _ in chain if (p, c) in links and len(links[(p, c)]) > 1]
    if moving:
        ref = links[moving[-1]]
        t = ref.t_ns
    else:  # every link constant: one pose at the last stamp of any of them
        t = np.array([max(int(links[(p, c)].t_ns[-1]) for p, c, _ in chain if (p, c) in links)] if links else [0],
                     np.int64)
        ref = None
    n = len(t)
    pos, rot = np.zeros((1, 3)), np.array([[0.0, 0.0, 0.0, 1.0]])
    for p, c, forward in chain:
        if (p, c) in links and len(links[(p, c)]) > 1:
            tr = links[(p, c)]
            if tr is ref:
                lp, lr = tr.position_m, tr.rotation_xyzw
            else:
                iv = interpolate(tr, t, CHAIN_MAX_GAP_S)
                lp, lr = iv.poses.t, iv.poses.q
        else:
            if (p, c) in links:
                one = links[(p, c)]
                sp, sr = one.position_m[0], one.rotation_xyzw[0]
            else:
                sp, sr = static[(p, c)]
            lp, lr = np.asarray(sp, float)[None, :], np.asarray(sr, float)[None, :]
        if not forward:
            lp, lr = _invert(lp, lr)
        pos, rot = _compose(pos, rot, lp, lr)
    pos, rot = np.broadcast_to(pos, (n, 3)).copy(), np.broadcast_to(rot, (n, 4)).copy()
    zero = getattr(ref, "zero_quaternion", None) if ref is not None else None
    return t, pos, rot, zero
