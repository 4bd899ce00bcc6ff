"""kind = "rosbag1": ROS 1 bags written with rosbags, every pose and image message type, end to end."""

from __future__ import annotations

import pytest

from pointdata.errors import SourceError
from pointdata.ingest import ingest
from pointdata.session import Rosbag1SourceConfig, load_session
from pointdata.sources import probe
from pointdata.sources.rosbag1 import Rosbag1Recording
from tests.source_factories import base_session, compare_to_truth, write_rosbag1


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    return base_session(tmp_path_factory.mktemp("bag"), dropouts=1)


@pytest.mark.parametrize("pose, raw", [("tf", False), ("pose", True), ("transform", False)])
def test_ingest_matches_truth(base, tmp_path, pose, raw):
    d = write_rosbag1(tmp_path / f"bag-{pose}", base, pose=pose, raw=raw)
    s = load_session(d)
    assert isinstance(s.source, Rosbag1SourceConfig)
    ingest([d], tmp_path / "ds", progress=False)
    r = compare_to_truth(tmp_path / "ds", base, f"bag-{pose}")
    assert r["frames"] == len(base.frames) and r["agree"] == 1.0 and r["both_ok"] == r["truth_ok"] > 0
    assert r["pos_mm"] < 1.0 and r["yaw_deg"] < 0.05 and r["pitch_deg"] < 0.05


def test_probe_lists_topics_and_counts(base, tmp_path):
    d = write_rosbag1(tmp_path / "b", base)
    rep = probe(d / "recording.bag").to_dict()
    assert rep["format"] == "rosbag1"
    topics = {t["topic"]: (t["message_type"], t["count"]) for t in rep["topics"]}
    assert topics == {"/tf": ("tf2_msgs/msg/TFMessage", len(base.mocap_ns)),
                      "/camera/image": ("sensor_msgs/msg/CompressedImage", len(base.frames))}
    tf = next(t for t in rep["topics"] if t["topic"] == "/tf")  # receive times: stamp + 2 ms in the writer
    assert (tf["start_ns"], tf["end_ns"]) == (int(base.mocap_ns[0]) + 2_000_000, int(base.mocap_ns[-1]) + 2_000_000)
    assert probe(d).path == str(d / "recording.bag")  # a session folder probes its recording


def test_errors_name_topics_and_frames(base, tmp_path):
    d = write_rosbag1(tmp_path / "e", base)
    path = d / "recording.bag"
    good = load_session(d).source
    from dataclasses import replace

    with pytest.raises(SourceError, match=r"image topic '/cam' not in the recording; topics: /camera/image "
                                          r"\(sensor_msgs/msg/CompressedImage\), /tf \(tf2_msgs/msg/TFMessage\)"):
        Rosbag1Recording(path, replace(good, image_topic="/cam"))
    with pytest.raises(SourceError, match=r"camera pose topic '/tf' carries TF .*set camera_parent_frame"):
        Rosbag1Recording(path, replace(good, camera_parent_frame=None, camera_child_frame=None))
    rec = Rosbag1Recording(path, replace(good, finger_child_frame="hand"))
    with pytest.raises(SourceError, match=r"no transform world -> hand, and no chain .*; parent -> child pairs on it: "
                                          r"world -> cam_rig \(\d+\), world -> finger \(\d+\)"):
        rec.pose_track("finger")
    rec.close()
    with pytest.raises(SourceError, match=r"image topic '/tf' has type 'tf2_msgs/msg/TFMessage'; supported"):
        Rosbag1Recording(path, replace(good, image_topic="/tf"))


def test_corrupt_bag_is_one_line_error(tmp_path):
    f = tmp_path / "bad.bag"
    f.write_bytes(b"#ROSBAG V2.0\n" + b"\0" * 100)
    with pytest.raises(SourceError, match=r"bad.bag: truncated or corrupt ROS 1 bag"):
        probe(f)


def test_log_time_is_the_bag_receive_time(base, tmp_path):
    d = write_rosbag1(tmp_path / "bag-lt", base)
    s = load_session(d)
    toml = (d / "session.toml").read_text()
    toml = toml.replace('finger_child_frame = "finger"', 'finger_child_frame = "finger"\ntime_source = "log_time"')
    # the writer receives poses 2 ms and images 8 ms after their stamps: 6 ms more latency in that clock
    toml = toml.replace(f"latency_s = {s.sync.latency_s!r}", f"latency_s = {s.sync.latency_s + 0.006!r}")
    (d / "session.toml").write_text(toml)
    assert load_session(d).source.time_source == "log_time"
    ingest([d], tmp_path / "ds", progress=False)
    r = compare_to_truth(tmp_path / "ds", base, "bag-lt")
    assert r["agree"] == 1.0 and r["pos_mm"] < 1.0 and r["yaw_deg"] < 0.05
