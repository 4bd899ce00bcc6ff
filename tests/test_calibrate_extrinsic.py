"""optical_in_camera_body: truth recovered from MCAP board recordings; frame conventions; bad motion."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pointdata.calibrate import CalibrationError, ExtrinsicConfig, calibrate_extrinsic, parse_board, read_pose_topic
from pointdata.calibrate.extrinsic import solve_extrinsic
from pointdata.calibrate.geometry import T_from_pose, inv_T, rotation_angle_deg
from pointdata.calibrate.recording import topic_frames
from pointdata.geometry import Poses, label_from_poses
from pointdata.session import CameraIntrinsics, RigidTransform
from pointdata.synth.calibration import (
    BOARD_TOPIC,
    CAMERA_TOPIC,
    CalibSynthConfig,
    load_truth,
    simulate_extrinsic_views,
    synthesize_calibration,
    with_camera,
)
from pointdata.synth.rig import Rig

BOARD = "charuco:5x4:0.05:0.037:DICT_4X4_50"


def _cfg(**kw) -> CalibSynthConfig:
    return with_camera(CalibSynthConfig(board=BOARD, extrinsic_stations=6, fps=4.0, **kw), 320, 240)


def _camera(truth: dict) -> CameraIntrinsics:
    c = truth["camera"]
    return CameraIntrinsics(c["width"], c["height"], c["fx"], c["fy"], c["cx"], c["cy"], tuple(c["distortion"]))


def _run(folder, **cfg):
    truth = load_truth(folder)
    mcap = folder / "extrinsic.mcap"
    res = calibrate_extrinsic(topic_frames(mcap, None), read_pose_topic(mcap, CAMERA_TOPIC),
                              read_pose_topic(mcap, BOARD_TOPIC), parse_board(BOARD), _camera(truth),
                              ExtrinsicConfig(latency_s=0.03, **cfg))
    return res, truth


def _err(rt: RigidTransform, truth: dict) -> tuple[float, float]:
    a = T_from_pose(np.array(rt.translation_m), np.array(rt.rotation_xyzw))
    b = T_from_pose(np.array(truth["translation_m"]), np.array(truth["rotation_xyzw"]))
    return 1000 * float(np.linalg.norm(a[:3, 3] - b[:3, 3])), float(rotation_angle_deg(a[:3, :3].T @ b[:3, :3]))


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    out = tmp_path_factory.mktemp("ext") / "cal"
    synthesize_calibration(out, _cfg(), parts=("extrinsic",))
    return out


def test_recovers_optical_in_camera_body_within_1mm_01deg(recording):
    res, truth = _run(recording)
    mm, deg = _err(res.optical_in_camera_body, truth["optical_in_camera_body"])
    assert mm < 1.0 and deg < 0.1, (mm, deg)
    mm, deg = _err(res.board_in_board_body, truth["board_in_board_body"])
    assert mm < 1.0 and deg < 0.2, (mm, deg)
    assert res.rms_px < 0.3 and res.board_rms_mm < 2.0
    # moving frames (between stations) were skipped, still ones used
    assert res.skipped.get("moving", 0) > 0 and len(res.views) >= 12


def test_known_board_in_body_solves_x_only(recording):
    truth = load_truth(recording)
    bib = truth["board_in_board_body"]
    res, _ = _run(recording, board_in_body=RigidTransform(tuple(bib["translation_m"]), tuple(bib["rotation_xyzw"])))
    assert res.board_known
    mm, deg = _err(res.optical_in_camera_body, truth["optical_in_camera_body"])
    assert mm < 1.0 and deg < 0.1, (mm, deg)


def test_convention_result_is_optical_in_camera_body_not_its_inverse(recording):
    """Labelling a point the camera sees through the calibrated X puts it where the board says."""
    res, truth = _run(recording)
    x = res.optical_in_camera_body
    t_true = np.array(truth["optical_in_camera_body"]["translation_m"])
    assert np.linalg.norm(np.array(x.translation_m) - t_true) < 1e-3
    inv = inv_T(T_from_pose(t_true, np.array(truth["optical_in_camera_body"]["rotation_xyzw"])))
    assert np.linalg.norm(np.array(x.translation_m) - inv[:3, 3]) > 1e-2  # the inverse is far off
    # and label_from_poses with it puts a point on the optical axis at x_camera > 0, y = z = 0
    cam = Poses(np.zeros((1, 3)), np.array([[0.0, 0.0, 0.0, 1.0]]))
    oic = Poses(np.array([x.translation_m]), np.array([x.rotation_xyzw]))
    r = Rotation.from_quat(x.rotation_xyzw)
    tip = np.array(x.translation_m) + r.apply([0, 0, 2.0])  # 2 m along the optical axis, camera body frame
    lab = label_from_poses(cam, Poses(tip[None], np.array([[0.0, 0.0, 0.0, 1.0]])), oic, np.zeros(3),
                           np.array([1.0, 0.0, 0.0]))
    assert np.allclose(lab.p[0], [2.0, 0.0, 0.0], atol=1e-9)


def test_one_axis_motion_is_degenerate_with_advice(tmp_path):
    synthesize_calibration(tmp_path / "c", _cfg(motion="one-axis"), parts=("extrinsic",))
    with pytest.raises(CalibrationError, match=r"degenerate motion.*one axis.*two different axes"):
        _run(tmp_path / "c")
    truth = load_truth(tmp_path / "c")  # the same recording is fine when the board's mounting is known
    bib = truth["board_in_board_body"]
    res, _ = _run(tmp_path / "c", board_in_body=RigidTransform(tuple(bib["translation_m"]),
                                                               tuple(bib["rotation_xyzw"])))
    mm, deg = _err(res.optical_in_camera_body, truth["optical_in_camera_body"])
    assert mm < 1.0 and deg < 0.1


def test_too_few_views_says_what_to_record(recording):
    with pytest.raises(CalibrationError, match=r"only \d+ usable views .*moving: \d+.*hold the camera still"):
        _run(recording, min_views=100)


def test_noise_02mm_01deg_and_03px_within_stated_tolerance():
    """Geometry-level (no rendering): 20 views, MoCap 0.2 mm / 0.1 deg, corners 0.3 px -> < 4 mm, < 0.5 deg."""
    cfg0 = replace(CalibSynthConfig(), extrinsic_stations=20, mocap_noise_mm=0.2, mocap_noise_deg=0.1)
    spec = parse_board(cfg0.board)
    views, truth = simulate_extrinsic_views(spec, cfg0, np.random.default_rng(0), corner_noise_px=0.3)
    res = solve_extrinsic(views, spec, cfg0.camera)
    X = T_from_pose(np.array(res.optical_in_camera_body.translation_m),
                    np.array(res.optical_in_camera_body.rotation_xyzw))
    mm = 1000 * np.linalg.norm(X[:3, 3] - truth["X"][:3, 3])
    deg = rotation_angle_deg(X[:3, :3].T @ truth["X"][:3, :3])
    assert mm < 4.0 and deg < 0.5, (mm, deg)
    assert mm < 4 * res.std_mm  # the reported 1-sigma is of the right size
    rig = Rig.from_seed(0)
    assert np.allclose(truth["X"][:3, 3], rig.optical_in_camera_body_t)  # same rig as `pointdata synth --seed 0`


def test_checkerboard_detected_upside_down_is_fixed():
    cfg = replace(CalibSynthConfig(board="checkerboard:7x5:0.04"), extrinsic_stations=12)
    spec = parse_board(cfg.board)
    views, truth = simulate_extrinsic_views(spec, cfg, np.random.default_rng(0), corner_noise_px=0.1)
    from pointdata.calibrate.board import Detection
    from pointdata.calibrate.extrinsic import pnp

    for v in views[:3]:  # corner order reversed = the board seen rotated by 180 degrees
        v.detection = Detection(v.detection.ids, v.detection.uv[::-1].copy())
        v.B, v.pnp_rms_px = pnp(spec, v.detection, cfg.camera)
    res = solve_extrinsic(views, spec, cfg.camera)
    assert any("3 views had the checkerboard detected rotated by 180" in w for w in res.warnings)
    assert np.linalg.norm(np.array(res.optical_in_camera_body.translation_m) - truth["X"][:3, 3]) < 2e-3


def test_static_board_without_its_own_track(recording):
    """The synthetic board never moves: solved with board body = world, Z is then board_in_world."""
    truth = load_truth(recording)
    mcap = recording / "extrinsic.mcap"
    res = calibrate_extrinsic(topic_frames(mcap, None), read_pose_topic(mcap, CAMERA_TOPIC), None,
                              parse_board(BOARD), _camera(truth), ExtrinsicConfig(latency_s=0.03))
    mm, deg = _err(res.optical_in_camera_body, truth["optical_in_camera_body"])
    assert mm < 1.0 and deg < 0.1, (mm, deg)
    bb = read_pose_topic(mcap, BOARD_TOPIC)
    board_in_world = T_from_pose(bb.position_m[0], bb.rotation_xyzw[0]) @ T_from_pose(
        np.array(truth["board_in_board_body"]["translation_m"]), np.array(truth["board_in_board_body"]["rotation_xyzw"]))
    z = res.board_in_board_body
    assert np.linalg.norm(np.array(z.translation_m) - board_in_world[:3, 3]) < 2e-3


def test_exposure_times_follow_the_sessions_sync_rule_drift_included(recording):
    """The extrinsic computed its exposure times as stamp - latency - offset and dropped [sync]
    clock_drift_ppm; it now uses SyncConfig.exposure_ns, the rule of ingest."""
    from pointdata.calibrate.extrinsic import collect_views
    from pointdata.session import SyncConfig

    mcap = recording / "extrinsic.mcap"
    frames = list(topic_frames(mcap, None))
    stamps = np.array([f.t_ns for f in frames], np.int64)
    cfg = ExtrinsicConfig(latency_s=0.03, clock_offset_s=0.002, clock_drift_ppm=2000.0, max_speed_deg_s=1e9,
                          max_speed_m_s=1e9, max_views=10**6)
    want = SyncConfig(clock_offset_s=0.002, latency_s=0.03, max_gap_s=0.05, clock_drift_ppm=2000.0).exposure_ns(stamps)
    assert np.array_equal(cfg.exposure_ns(stamps), want) and (want != stamps - 32_000_000).any()
    views, seen, _ = collect_views(frames, read_pose_topic(mcap, CAMERA_TOPIC), read_pose_topic(mcap, BOARD_TOPIC),
                                   parse_board(BOARD), _camera(load_truth(recording)), cfg)
    assert seen == len(frames) and views
    assert [v.t_ns for v in views] == [int(want[v.frame]) for v in views]
