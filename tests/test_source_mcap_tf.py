"""kind = "mcap" beyond PoseStamped: ROS 2 TF, TransformStamped, Foxglove schemas (protobuf and JSON),
header stamp vs log_time, and TF reading of a real ROS 2 recording (nav2_turtlebot, read in place)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from pointdata.errors import SessionError, SourceError
from pointdata.ingest import ingest
from pointdata.session import McapSourceConfig, load_session
from pointdata.sources import probe
from pointdata.sources.mcap import McapRecording, read_pose_track
from tests.source_factories import base_session, compare_to_truth, write_foxglove_mcap, write_ros2_tf_mcap

NAV2 = "mcap_evo_nav2_turtlebot/nav2_turtlebot.mcap"
TALKER = "mcap_rosbag2_talker/talker.mcap"


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    return base_session(tmp_path_factory.mktemp("mcaptf"), dropouts=1)


def _check(tmp_path, base, d, name):
    ingest([d], tmp_path / "ds", progress=False)
    r = compare_to_truth(tmp_path / "ds", base, name)
    assert r["frames"] == len(base.frames) and r["agree"] == 1.0 and r["both_ok"] == r["truth_ok"] > 0
    assert r["pos_mm"] < 1.0 and r["yaw_deg"] < 0.05 and r["pitch_deg"] < 0.05


def test_ros2_tf_ingest(base, tmp_path):
    d = write_ros2_tf_mcap(tmp_path / "tf", base)
    s = load_session(d)
    assert s.source.camera_child_frame == "cam_rig" and s.source.time_source == "header"
    _check(tmp_path, base, d, "tf")


@pytest.mark.parametrize("encoding", ["protobuf", "json"])
@pytest.mark.parametrize("pose, image", [("FrameTransform", "CompressedImage"), ("PoseInFrame", "RawImage")])
def test_foxglove_ingest(base, tmp_path, encoding, pose, image):
    d = write_foxglove_mcap(tmp_path / "fx", base, encoding=encoding, pose=pose, image=image)
    rep = {t.topic: (t.message_type, t.encoding) for t in probe(d / "recording.mcap").topics}
    assert rep["/camera/image"] == (f"foxglove.{image}", encoding)
    _check(tmp_path, base, d, "fx")


def test_log_time_instead_of_header_stamps(base, tmp_path):
    """Header stamps in another clock (sim time) ingest as well as true ones; log_time is chosen by a key."""
    shift = 1000 * 10**9
    d = write_ros2_tf_mcap(tmp_path / "lt", base, stamp_shift_ns=shift)
    _check(tmp_path / "a", base, d, "lt")  # poses and images share the shifted clock: same labels
    s = load_session(d)
    # log_time = stamp + 2 ms for poses, + 8 ms for images: 6 ms more latency in the log clock
    toml = (d / "session.toml").read_text().replace('finger_child_frame = "finger"',
                                                    'finger_child_frame = "finger"\ntime_source = "log_time"')
    toml = toml.replace(f"latency_s = {s.sync.latency_s!r}", f"latency_s = {s.sync.latency_s + 0.006!r}")
    (d / "session.toml").write_text(toml)
    assert load_session(d).source.time_source == "log_time"
    _check(tmp_path / "b", base, d, "lt")


def test_tf_topic_needs_frames_and_lists_pairs(base, tmp_path):
    d = write_ros2_tf_mcap(tmp_path / "e", base)
    good = load_session(d).source
    path = d / "recording.mcap"
    with pytest.raises(SourceError, match=r"finger pose topic '/tf' carries TF \(tf2_msgs/msg/TFMessage\)"):
        McapRecording(path, replace(good, finger_parent_frame=None, finger_child_frame=None))
    rec = McapRecording(path, replace(good, camera_parent_frame="world"))
    with pytest.raises(SourceError, match=r"no transform world -> cam_rig; parent -> child pairs on it: "
                                          r"cam_rig -> lens \(\d+\), mocap -> cam_rig \(\d+\), mocap -> finger"):
        rec.pose_track("camera")
    rec.close()


def test_session_tf_keys(base, tmp_path):
    d = write_ros2_tf_mcap(tmp_path / "k", base)
    toml = (d / "session.toml").read_text()
    assert 'camera_parent_frame = "mocap"\ncamera_child_frame = "cam_rig"' in toml
    (d / "session.toml").write_text(toml.replace('camera_child_frame = "cam_rig"\n', ""))
    with pytest.raises(SessionError, match=r"\[source.camera_child_frame\]: give both camera_parent_frame"):
        load_session(d)
    (d / "session.toml").write_text(toml.replace('camera_child_frame = "cam_rig"',
                                                 'camera_child_frame = "cam_rig"\ntime_source = "receive"'))
    with pytest.raises(SessionError, match=r"\[source.time_source\]: must be one of header, log_time"):
        load_session(d)


def test_plain_mcap_session_toml_unchanged(tmp_path):
    """The PoseStamped session.toml has exactly the core's keys (no new keys at their defaults)."""
    from tests.factories import make_session

    d = make_session(tmp_path, seconds=0.3)
    src = (d / "session.toml").read_text().split("[source]\n")[1].split("\n\n")[0].split("\n#")[0]
    keys = [line.split(" = ")[0] for line in src.strip().splitlines()]
    assert keys == ["kind", "path", "image_topic", "camera_pose_topic", "finger_pose_topic"]
    assert isinstance(load_session(d).source, McapSourceConfig)


# ------------------------------------------------------------------------------------------ real recordings

def test_nav2_tf_header_stamps_vs_log_time(fixtures_dir):
    path = fixtures_dir / NAV2
    head = read_pose_track(path, "/tf", parent_frame="odom", child_frame="base_link")
    log = read_pose_track(path, "/tf", parent_frame="/odom", child_frame="base_link", time_source="log_time")
    assert len(head) == 2639 and head.valid.all()
    assert 900e9 < head.t_ns[0] < 1000e9  # sim time, seconds ~928
    assert log.t_ns[0] > 1.7e18  # wall clock
    assert np.all(np.diff(head.t_ns) > 0) and np.all(np.diff(log.t_ns) > 0)
    # the same motion in either clock: the path length agrees
    lh = np.linalg.norm(np.diff(head.position_m, axis=0), axis=1).sum()
    ll = np.linalg.norm(np.diff(log.position_m, axis=0), axis=1).sum()
    assert lh == pytest.approx(ll, rel=0.02) and lh > 1.0
    np.testing.assert_allclose(np.linalg.norm(head.rotation_xyzw, axis=1), 1.0, atol=1e-9)


def test_nav2_tf_static_camera_optical_frame(fixtures_dir):
    t = read_pose_track(fixtures_dir / NAV2, "/tf_static", parent_frame="oakd_rgb_camera_frame",
                        child_frame="oakd_rgb_camera_optical_frame")
    assert len(t) == 1
    # the ROS optical-frame rotation (z forward, x right, y down in a x-forward body frame)
    np.testing.assert_allclose(np.abs(t.rotation_xyzw[0]), [0.5, 0.5, 0.5, 0.5], atol=1e-6)


def test_nav2_errors(fixtures_dir):
    path = fixtures_dir / NAV2
    with pytest.raises(SourceError, match=r"has no transform world -> base_link; parent -> child pairs on it: "
                                          r"base_link -> left_wheel \(1862\).*odom -> base_link \(2639\)"):
        read_pose_track(path, "/tf", parent_frame="world", child_frame="base_link")
    with pytest.raises(SourceError, match=r"'/odom' has type 'nav_msgs/msg/Odometry'; supported: "
                                          r"geometry_msgs/msg/PoseStamped"):
        read_pose_track(path, "/odom")
    rep = probe(path).to_dict()
    assert {t["topic"]: t["count"] for t in rep["topics"]}["/tf"] == 5422


def test_talker_has_no_usable_topics(fixtures_dir, tmp_path):
    path = fixtures_dir / TALKER
    cfg = McapSourceConfig(path=str(path), image_topic="/camera", camera_pose_topic="/topic",
                           finger_pose_topic="/topic")
    with pytest.raises(SourceError, match=r"camera pose topic '/topic' has type 'std_msgs/msg/String'"):
        McapRecording(path, cfg)
    with pytest.raises(SourceError, match=r"topic '/nope' not in the recording; topics: /parameter_events"):
        McapRecording(path, replace(cfg, camera_pose_topic="/nope"))
