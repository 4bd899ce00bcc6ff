"""The ROS 2 MCAP source: real files, image encodings, and every bad-input error."""

from __future__ import annotations

import shutil

import cv2
import numpy as np
import pytest
from mcap_ros2.writer import Writer

from pointdata.errors import DamagedRecordingError, SourceError
from pointdata.session import load_session
from pointdata.sources import open_recording, probe
from pointdata.synth import msgdefs
from tests.factories import make_session

T0 = 1_765_000_000_000_000_000


def write_mcap(path, *, n_pose=20, quat=(0, 0, 0, 1.0), image_encoding="rgb8", n_img=3, image_topic="/cam/image"):
    """A tiny hand-made ROS 2 MCAP: two pose topics at 100 Hz and raw images at 10 Hz."""
    with open(path, "wb") as f:
        w = Writer(f)
        ps = w.register_msgdef("geometry_msgs/msg/PoseStamped", msgdefs.POSE_STAMPED)
        im = w.register_msgdef("sensor_msgs/msg/Image", msgdefs.IMAGE)
        for i in range(n_pose):
            t = T0 + i * 10_000_000
            for topic, z in (("/cam/pose", 0.0), ("/finger/pose", 2.0)):
                w.write_message(topic, ps, {"header": msgdefs.header(t, "world"), "pose": {
                    "position": {"x": 0.0, "y": 0.0, "z": z},
                    "orientation": dict(zip("xyzw", map(float, quat)))}}, log_time=t, publish_time=t)
        for k in range(n_img):
            t = T0 + 50_000_000 + k * 100_000_000
            w.write_message(image_topic, im, {"header": msgdefs.header(t, "cam"), "height": 4, "width": 6,
                                              "encoding": image_encoding, "is_bigendian": 0, "step": 18,
                                              "data": bytes(range(72))}, log_time=t, publish_time=t)
        w.finish()


def hand_dir(tmp_path):
    d = tmp_path / "hand"
    d.mkdir(exist_ok=True)
    return d


def session_for(tmp_path, mcap_name="rec.mcap", image_topic="/cam/image", width=6, height=4):
    d = hand_dir(tmp_path)
    (d / "session.toml").write_text(f"""
participant = "P01"
environment = "bench"
[camera]
width = {width}
height = {height}
fx = 5.0
fy = 5.0
cx = 2.5
cy = 1.5
[calibration]
fingertip_offset_m = [0.0, 0.0, 0.0]
finger_axis = [1.0, 0.0, 0.0]
[calibration.optical_in_camera_body]
translation_m = [0.0, 0.0, 0.0]
rotation_xyzw = [0.0, 0.0, 0.0, 1.0]
[sync]
clock_offset_s = 0.0
latency_s = 0.0
max_gap_s = 0.05
[source]
kind = "mcap"
path = "{mcap_name}"
image_topic = "{image_topic}"
camera_pose_topic = "/cam/pose"
finger_pose_topic = "/finger/pose"
""")
    return d


def test_probe_real_rosbag2_talker(fixtures_dir):
    rep = probe(fixtures_dir / "mcap_rosbag2_talker" / "talker.mcap")
    topics = {t.topic: t for t in rep.topics}
    assert rep.format == "mcap (profile ros2)"
    assert topics["/topic"].message_type == "std_msgs/msg/String" and topics["/topic"].count == 10
    assert topics["/topic"].rate_hz == pytest.approx(2.0, rel=0.02)
    assert topics["/parameter_events"].count == 0 and topics["/parameter_events"].rate_hz is None
    assert rep.message_count == 20


def test_probe_real_nav2_bag(fixtures_dir):
    rep = probe(fixtures_dir / "mcap_evo_nav2_turtlebot" / "nav2_turtlebot.mcap")
    topics = {t.topic: t for t in rep.topics}
    assert topics["/tf"].count == 5422 and topics["/tf"].message_type == "tf2_msgs/msg/TFMessage"
    assert topics["/tf"].rate_hz == pytest.approx(56, abs=1.0)
    assert rep.to_dict()["duration_s"] == pytest.approx(97.4, abs=0.1)


def test_session_on_a_bag_without_pose_topics_lists_the_topics(tmp_path, fixtures_dir):
    d = session_for(tmp_path, mcap_name="talker.mcap")
    shutil.copy(fixtures_dir / "mcap_rosbag2_talker" / "talker.mcap", d / "talker.mcap")
    with pytest.raises(SourceError) as err:
        open_recording(load_session(d))
    msg = str(err.value)
    assert "talker.mcap" in msg and "'/cam/pose' not in the recording" in msg
    assert "/topic (std_msgs/msg/String)" in msg and "/rosout (rcl_interfaces/msg/Log)" in msg


@pytest.mark.parametrize("encoding", ["rgb8", "bgr8", "mono8"])
def test_raw_image_encodings_decode_to_the_same_picture(tmp_path, encoding):
    ref = make_session(tmp_path, "jpeg", seconds=0.2, image_encoding="png")  # lossless reference
    raw = make_session(tmp_path, encoding, seconds=0.2, image_encoding=encoding)
    a = [f.decode() for f in open_recording(load_session(ref)).frames()]
    b = [f.decode() for f in open_recording(load_session(raw)).frames()]
    assert len(a) == len(b) == 6
    for x, y in zip(a, b):
        if encoding == "mono8":
            x = cv2.cvtColor(x, cv2.COLOR_BGR2GRAY)
        assert x.shape == y.shape and np.abs(x.astype(int) - y.astype(int)).max() <= 1


def test_raw_image_step_and_channel_order(tmp_path):
    write_mcap(hand_dir(tmp_path) / "rec.mcap", image_encoding="rgb8")
    rec = open_recording(load_session(session_for(tmp_path)))
    img = next(iter(rec.frames())).decode()
    assert img.shape == (4, 6, 3)
    assert img[0, 0].tolist() == [2, 1, 0]  # RGB bytes 0,1,2 -> BGR


def test_unknown_image_encoding_is_a_clear_error(tmp_path):
    write_mcap(hand_dir(tmp_path) / "rec.mcap", image_encoding="yuv422")
    rec = open_recording(load_session(session_for(tmp_path)))
    with pytest.raises(SourceError, match=r"unknown image encoding 'yuv422'.*rgb8") as err:
        next(iter(rec.frames())).decode()
    assert "frame 0" in str(err.value) and "rec.mcap" in str(err.value)


def test_non_unit_quaternion_is_an_error_naming_the_message(tmp_path):
    write_mcap(hand_dir(tmp_path) / "rec.mcap", quat=(0, 0, 0, 2.0))
    rec = open_recording(load_session(session_for(tmp_path)))
    with pytest.raises(SourceError, match=r"\[/cam/pose message 0\].*non-unit quaternion"):
        rec.pose_track("camera")


def test_wrong_message_type_for_a_topic(tmp_path):
    write_mcap(hand_dir(tmp_path) / "rec.mcap")
    d = session_for(tmp_path)
    text = (d / "session.toml").read_text().replace('image_topic = "/cam/image"', 'image_topic = "/cam/pose"')
    (d / "session.toml").write_text(text)
    with pytest.raises(SourceError, match="has type 'geometry_msgs/msg/PoseStamped'"):
        open_recording(load_session(d))


def test_truncated_and_corrupt_mcap_are_clear_errors(tmp_path):
    s = make_session(tmp_path, "s", seconds=0.5)
    data = (s / "recording.mcap").read_bytes()
    cut_at = int(len(data) * 0.9)  # the first of its two chunks stays whole
    (s / "recording.mcap").write_bytes(data[:cut_at])
    with pytest.raises(DamagedRecordingError, match="truncated or corrupt MCAP") as cut:
        rec = open_recording(load_session(s))
        rec.pose_track("camera")
        list(rec.frames())
    # the typed error carries the source's salvage: the readable start, as a well-formed MCAP
    where = cut.value.salvage(tmp_path / "salvaged.mcap")
    assert cut.value.format == "MCAP" and 0 < where["stopped_at_byte"] <= cut_at and where["messages"] > 0
    assert probe(tmp_path / "salvaged.mcap").topics
    (s / "recording.mcap").write_bytes(b"\x89MCAP0\r\n" + b"garbage" * 50)
    with pytest.raises(DamagedRecordingError, match="truncated or corrupt MCAP") as bad:
        open_recording(load_session(s))
    assert bad.value.salvage(tmp_path / "nothing.mcap")["messages"] == 0  # corrupt from the start: nothing kept


def test_poses_use_header_stamps_not_log_time(tmp_path):
    s = make_session(tmp_path, "s", seconds=0.5, latency_s=0.1)
    rec = open_recording(load_session(s))
    cam = rec.pose_track("camera")
    # synth writes log_time = stamp + 2 ms; the track must carry the stamps (exact multiples of 1/120 s)
    steps = np.diff(cam.t_ns)
    assert np.all(np.abs(steps - 1e9 / 120) <= 1)
    assert (cam.t_ns[0] - T0) % 1_000_000 == 0


def test_fast_pose_decoding_equals_the_generic_decoder(tmp_path):
    from pointdata.sources.mcap import collect_track

    s = make_session(tmp_path, "s", seconds=0.5, mocap_noise_mm=0.5, mocap_noise_deg=0.2, dropouts=1, dropout_s=0.1)
    rec = open_recording(load_session(s))
    for body in ("camera", "finger"):
        fast = rec.pose_track(body)
        slow = collect_track(rec._mcap.iter_typed(rec._topics[body]), body, rec._topics[body], rec.config, rec.path)
        np.testing.assert_array_equal(fast.t_ns, slow.t_ns)
        np.testing.assert_array_equal(fast.position_m, slow.position_m)  # NaN rows included
        np.testing.assert_array_equal(fast.rotation_xyzw, slow.rotation_xyzw)
    # frame_id strings of every length pad differently: check the alignment rule on hand-made messages
    for frame in ("", "w", "wo", "wor", "worl", "world", "world_", "world_0", "world_00"):
        path = hand_dir(tmp_path) / "rec.mcap"
        with open(path, "wb") as f:
            w = Writer(f)
            ps = w.register_msgdef("geometry_msgs/msg/PoseStamped", msgdefs.POSE_STAMPED)
            for topic in ("/cam/pose", "/finger/pose"):
                w.write_message(topic, ps, {"header": msgdefs.header(T0 + 123, frame), "pose": {
                    "position": {"x": 1.5, "y": -2.0, "z": 3.25}, "orientation": {"x": 0.0, "y": 0.6, "z": 0.0, "w": 0.8}}},
                    log_time=T0, publish_time=T0)
            im = w.register_msgdef("sensor_msgs/msg/Image", msgdefs.IMAGE)
            w.write_message("/cam/image", im, {"header": msgdefs.header(T0, "c"), "height": 1, "width": 1,
                                               "encoding": "mono8", "is_bigendian": 0, "step": 1, "data": b"\0"},
                            log_time=T0, publish_time=T0)
            w.finish()
        tr = open_recording(load_session(session_for(tmp_path, width=1, height=1))).pose_track("finger")
        assert tr.t_ns.tolist() == [T0 + 123]
        np.testing.assert_allclose(tr.position_m, [[1.5, -2.0, 3.25]])
        np.testing.assert_allclose(tr.rotation_xyzw, [[0.0, 0.6, 0.0, 0.8]])


def test_fast_frame_reading_equals_the_library(tmp_path):
    """Issue 10 (throughput): CompressedImage frames split from the chunks with struct are the library's
    frames: same order, stamps, formats and bytes (frame_id and format strings of every padding)."""
    from pointdata.sources.mcap import fast_frames, frames_from

    s = make_session(tmp_path, "s", seconds=0.5)
    rec = open_recording(load_session(s))
    try:
        fast = fast_frames(rec._mcap, rec.config.image_topic, rec.config, rec.path)
        assert fast is not None
        a = list(fast)
        b = list(frames_from(rec._mcap.iter_typed(rec.config.image_topic), rec.config, rec.path))
    finally:
        rec.close()
    assert len(a) == len(b) == 15
    for x, y in zip(a, b):
        assert (x.index, x.t_ns, x.fmt, x.encoding, x.origin) == (y.index, y.t_ns, y.fmt, y.encoding, y.origin)
        assert bytes(x.data) == bytes(y.data)
    from pointdata.sources.mcap import _compressed_image_cdr
    from mcap_ros2._dynamic import serialize_dynamic  # the encoder mcap_ros2.writer uses

    from pointdata.synth import msgdefs

    enc = serialize_dynamic("sensor_msgs/msg/CompressedImage", msgdefs.COMPRESSED_IMAGE)["sensor_msgs/msg/CompressedImage"]
    for frame in ("", "c", "ca", "cam", "came", "camer", "camera", "camera_"):
        for fmt in ("jpeg", "png", "rgb8; jpeg compressed bgr8", ""):
            data = enc({"header": msgdefs.header(1_700_000_000_123_456_789, frame), "format": fmt, "data": b"\xff\xd8abc"})
            t, f, blob = _compressed_image_cdr(data)
            assert (t, f, bytes(blob)) == (1_700_000_000_123_456_789, fmt, b"\xff\xd8abc")
