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
    with pytest.raises(SourceError, match=r"no transform world -> cam_rig, and no chain .*; parent -> child pairs on it: "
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


def test_nav2_tf_chain_map_odom_base_link(fixtures_dir):
    """A real ROS 2 TF tree: base_link is no child of map; the chain map -> odom -> base_link composes,
    stamped at odom -> base_link's samples, map -> odom interpolated (the two publish at other rates),
    and /tf_static links extend it (base_link -> ... -> oakd_rgb_camera_optical_frame)."""
    from scipy.spatial.transform import Rotation

    path = fixtures_dir / NAV2
    odom = read_pose_track(path, "/tf", parent_frame="map", child_frame="odom")
    base = read_pose_track(path, "/tf", parent_frame="odom", child_frame="base_link")
    chain = read_pose_track(path, "/tf", parent_frame="map", child_frame="base_link")
    assert "map -> odom -> base_link" in chain.name
    np.testing.assert_array_equal(chain.t_ns, base.t_ns)
    # independently: map -> odom interpolated by scipy's Slerp at a base_link stamp, times odom -> base_link
    from scipy.spatial.transform import Slerp

    k = len(chain) // 2
    t = chain.t_ns[k]
    i = np.searchsorted(odom.t_ns, t) - 1
    a = (t - odom.t_ns[i]) / (odom.t_ns[i + 1] - odom.t_ns[i])
    R = Slerp([0.0, 1.0], Rotation.from_quat(odom.rotation_xyzw[i:i + 2]))([a])[0]
    p = odom.position_m[i] + a * (odom.position_m[i + 1] - odom.position_m[i])
    np.testing.assert_allclose(chain.position_m[k], p + R.apply(base.position_m[k]), atol=1e-9)
    assert abs(np.dot(chain.rotation_xyzw[k], (R * Rotation.from_quat(base.rotation_xyzw[k])).as_quat())) > 1 - 1e-12
    # no pose exactly where map -> odom (published irregularly here) has no samples within CHAIN_MAX_GAP_S
    from pointdata.sources.tf import CHAIN_MAX_GAP_S

    r = np.clip(np.searchsorted(odom.t_ns, chain.t_ns), 1, len(odom) - 1)
    inside = (chain.t_ns >= odom.t_ns[0]) & (chain.t_ns <= odom.t_ns[-1])
    close = (odom.t_ns[r] - odom.t_ns[r - 1]) <= CHAIN_MAX_GAP_S * 1e9
    exact = np.isin(chain.t_ns, odom.t_ns)
    np.testing.assert_array_equal(chain.valid, inside & (close | exact))
    assert chain.valid.mean() > 0.5
    cam = read_pose_track(path, "/tf", parent_frame="odom", child_frame="oakd_rgb_camera_optical_frame")
    assert len(cam) == len(base) and cam.valid.all()


def test_nav2_errors(fixtures_dir):
    path = fixtures_dir / NAV2
    with pytest.raises(SourceError, match=r"has no transform world -> base_link, and no chain .*; parent -> child pairs on it: "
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


def _write_tf_chain(out, base, *, inverted_static: bool):
    """/tf_static: world -> mocap (or mocap -> world, walked backwards); /tf: mocap -> camera_marker and
    mocap -> finger_marker, plus a moving link camera_marker -> lens. The bodies are named by frame:
    world -> camera_marker, world -> finger_marker; neither is a child of world."""
    from mcap_ros2.writer import Writer
    from scipy.spatial.transform import Rotation

    from pointdata.synth import msgdefs
    from tests.source_factories import ROS2_TF_MSGDEF, _events, _write_session, _xyz, _xyzw

    S_p, S_r = np.array([1.0, 2.0, 0.5]), Rotation.from_euler("zyx", [30, 10, -5], degrees=True)  # mocap in world

    def in_mocap(p, q):
        if not np.isfinite(p).all():
            return p, q
        return S_r.inv().apply(p - S_p), (S_r.inv() * Rotation.from_quat(q)).as_quat()

    out.mkdir(parents=True, exist_ok=True)
    with open(out / "recording.mcap", "wb") as f:
        w = Writer(f)
        s_tf = w.register_msgdef("tf2_msgs/msg/TFMessage", ROS2_TF_MSGDEF)
        s_img = w.register_msgdef("sensor_msgs/msg/CompressedImage", msgdefs.COMPRESSED_IMAGE)
        if inverted_static:
            inv = S_r.inv()
            static = ("mocap", "world", -inv.apply(S_p), inv.as_quat())
        else:
            static = ("world", "mocap", S_p, S_r.as_quat())
        t0 = int(base.mocap_ns[0]) - 10**9
        w.write_message("/tf_static", s_tf, {"transforms": [{"header": msgdefs.header(0, static[0]), "child_frame_id": static[1],
                        "transform": {"translation": _xyz(static[2]), "rotation": _xyzw(static[3])}}]},
                        log_time=t0, publish_time=t0)
        for log_ns, kind, i in _events(base):
            if kind == 0:
                t = int(base.mocap_ns[i])
                cp, cq = in_mocap(base.camera_p[i], base.camera_q[i])
                fp, fq = in_mocap(base.finger_p[i], base.finger_q[i])
                tfs = [{"header": msgdefs.header(t, parent), "child_frame_id": child,
                        "transform": {"translation": _xyz(p), "rotation": _xyzw(q)}}
                       for parent, child, p, q in (("mocap", "camera_marker", cp, cq), ("mocap", "finger_marker", fp, fq),
                                                   ("camera_marker", "lens", (0.0, 0.0, 0.01), (0.0, 0.0, 0.0, 1.0)))]
                w.write_message("/tf", s_tf, {"transforms": tfs}, log_time=log_ns, publish_time=log_ns)
            else:
                w.write_message("/camera/image/compressed", s_img,
                                {"header": msgdefs.header(int(base.stamps_ns[i]), "camera"), "format": "jpeg",
                                 "data": base.jpegs[i]}, log_time=log_ns, publish_time=log_ns)
        w.finish()
    src = McapSourceConfig(path="recording.mcap", image_topic="/camera/image/compressed", camera_pose_topic="/tf",
                           finger_pose_topic="/tf", camera_parent_frame="world", camera_child_frame="camera_marker",
                           finger_parent_frame="/world", finger_child_frame="finger_marker")
    return _write_session(out, base, src)


@pytest.mark.parametrize("inverted_static", [False, True])
def test_tf_chain_through_tf_static_names_bodies_by_frame(base, tmp_path, inverted_static):
    """Issue 10: world -> mocap (/tf_static) -> camera_marker (/tf) composes to the body's pose in the world."""
    d = _write_tf_chain(tmp_path / "chain", base, inverted_static=inverted_static)
    rec = McapRecording(load_session(d).source_path, load_session(d).source)
    try:
        cam = rec.pose_track("camera")
    finally:
        rec.close()
    assert "world -> mocap -> camera_marker" in cam.name
    ok = np.isfinite(base.camera_p).all(axis=1)
    np.testing.assert_allclose(cam.position_m[ok], base.camera_p[ok], atol=1e-9)
    dots = np.abs((cam.rotation_xyzw[ok] * base.camera_q[ok]).sum(axis=1))
    assert dots.min() > 1 - 1e-9
    _check(tmp_path, base, d, "chain")


def test_no_chain_is_a_clear_error_listing_the_links(base, tmp_path):
    d = _write_tf_chain(tmp_path / "chain", base, inverted_static=False)
    toml = (d / "session.toml").read_text().replace('camera_child_frame = "camera_marker"', 'camera_child_frame = "nowhere"')
    (d / "session.toml").write_text(toml)
    rec = McapRecording(load_session(d).source_path, load_session(d).source)
    try:
        with pytest.raises(SourceError, match=r"no transform world -> nowhere, and no chain.*mocap -> camera_marker"):
            rec.pose_track("camera")
    finally:
        rec.close()
