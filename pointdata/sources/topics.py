"""What the containers of named topics (``mcap``, ``rosbag1``) share: their ``[source]`` keys.

Pose topics carry PoseStamped / TransformStamped / foxglove.PoseInFrame messages for one body, or
TF (tf2_msgs/msg/TFMessage, foxglove.FrameTransform(s)): then ``<body>_parent_frame`` and
``<body>_child_frame`` pick the transform ``child_in_parent`` that is ``body_in_world``.
``time_source``: "header" (the message's own stamp, default) or "log_time" (when the recorder
received it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ..errors import SessionError
from ..session import Table, source_items

TIME_SOURCES = ("header", "log_time")

TF_DEFAULTS: dict[str, Any] = {
    "camera_parent_frame": None, "camera_child_frame": None,
    "finger_parent_frame": None, "finger_child_frame": None, "time_source": "header",
}
TOPIC_KEYS = ("path", "image_topic", "camera_pose_topic", "finger_pose_topic", *TF_DEFAULTS)


@dataclass(frozen=True)
class TopicSourceConfig:
    """Keys shared by the topic-based containers (``mcap``, ``rosbag1``)."""

    path: str
    image_topic: str
    camera_pose_topic: str
    finger_pose_topic: str
    kind: str
    camera_parent_frame: str | None = None
    camera_child_frame: str | None = None
    finger_parent_frame: str | None = None
    finger_child_frame: str | None = None
    time_source: str = "header"

    def tf_frames(self, body: str) -> tuple[str | None, str | None]:
        """(parent, child) frame names configured for ``body`` ("camera" or "finger")."""
        return getattr(self, f"{body}_parent_frame"), getattr(self, f"{body}_child_frame")

    def toml_items(self) -> dict[str, Any]:
        """The ``[source]`` keys as written to session.toml (optional keys at their default left out)."""
        return source_items(self, TOPIC_KEYS, TF_DEFAULTS)


def load_topic_config(src: Table, cls: type) -> Any:
    """A ``[source]`` table of a topic container -> ``cls`` (a :class:`TopicSourceConfig`)."""
    kw: dict[str, Any] = {k: src.get(k, str) for k in ("path", "image_topic", "camera_pose_topic", "finger_pose_topic")}
    for body in ("camera", "finger"):
        parent = src.get(f"{body}_parent_frame", str, required=False)
        child = src.get(f"{body}_child_frame", str, required=False)
        if (parent is None) != (child is None):
            missing = f"{body}_child_frame" if child is None else f"{body}_parent_frame"
            raise SessionError(f"give both {body}_parent_frame and {body}_child_frame for a TF pose topic",
                               path=src.path, item=src.key(missing))
        kw[f"{body}_parent_frame"], kw[f"{body}_child_frame"] = parent, child
    kw["time_source"] = src.get("time_source", str, required=False, default="header")
    if kw["time_source"] not in TIME_SOURCES:
        raise SessionError(f"must be one of {', '.join(TIME_SOURCES)}, got {kw['time_source']!r}", path=src.path,
                           item=src.key("time_source"))
    return cls(**kw)
