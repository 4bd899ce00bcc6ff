"""pointdata.sources.tf: one adapter per schema, for attribute messages and JSON dicts alike."""

from __future__ import annotations

from types import SimpleNamespace as NS

import pytest

from pointdata.sources import tf


def test_time_fields_of_every_encoding():
    assert tf.time_ns(NS(sec=3, nanosec=5)) == 3_000_000_005  # ROS 1 (rosbags) and ROS 2
    assert tf.time_ns(NS(seconds=3, nanos=5)) == 3_000_000_005  # protobuf Timestamp
    assert tf.time_ns({"sec": 3, "nsec": 5}) == 3_000_000_005  # Foxglove JSON


def test_frame_transforms_json_and_convention():
    msg = {"transforms": [
        {"timestamp": {"sec": 1, "nsec": 0}, "parent_frame_id": "/world", "child_frame_id": "finger",
         "translation": {"x": 1, "y": 2, "z": 3}, "rotation": {"x": 0, "y": 0, "z": 0, "w": 1}},
        {"timestamp": {"sec": 1, "nsec": 0}, "parent_frame_id": "finger", "child_frame_id": "tip",
         "translation": {"x": 0.03, "y": 0, "z": 0}, "rotation": {"x": 0, "y": 0, "z": 0, "w": 1}},
    ]}
    s = list(tf.pose_samples("foxglove.FrameTransforms", msg))
    assert [(x.parent, x.child) for x in s] == [("world", "finger"), ("finger", "tip")]  # leading "/" dropped
    assert s[0].position == (1.0, 2.0, 3.0) and s[0].rotation_xyzw == (0.0, 0.0, 0.0, 1.0)


def test_ros_names_and_images():
    assert tf.ros_name("geometry_msgs/PoseStamped") == "geometry_msgs/msg/PoseStamped"
    assert tf.ros_name("tf2_msgs/msg/TFMessage") == "tf2_msgs/msg/TFMessage"
    img = tf.image_fields("foxglove.RawImage", {"timestamp": {"sec": 2, "nsec": 1}, "width": 2, "height": 1,
                                               "encoding": "mono8", "step": 2, "data": "AAE="})
    assert img.raw and img.t_ns == 2_000_000_001 and bytes(img.data) == b"\x00\x01"
    with pytest.raises(ValueError, match="not a pose message type"):
        list(tf.pose_samples("nav_msgs/msg/Odometry", {}))
