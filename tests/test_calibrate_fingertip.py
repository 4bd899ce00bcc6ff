"""Fingertip offset (pivot, tip marker) and finger axis (pointing at a target): truth, noise, bad motion."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pointdata.calibrate import (
    CalibrationError,
    axis_from_pointing,
    offset_from_tip_marker,
    pivot_calibration,
    read_pose_topic,
)
from pointdata.geometry import angle_between_deg
from pointdata.synth.calibration import (
    FINGER_TOPIC,
    TARGET_TOPIC,
    CalibSynthConfig,
    load_truth,
    pivot_poses,
    pointing_poses,
    synthesize_calibration,
    track,
)
from pointdata.synth.rig import Rig

C = np.array([0.4, 0.9, -0.2])
TARGET = np.array([2.5, 1.4, 0.6])


def _pivot(seed=0, **kw):
    cfg = replace(CalibSynthConfig(seed=seed), **kw)
    rig = Rig.from_seed(seed)
    t, p, r = pivot_poses(cfg, np.random.default_rng(seed), rig.fingertip_offset_m, C)
    return track("finger", t, p, r), rig


def test_pivot_noise_free_exact():
    tr, rig = _pivot()
    res = pivot_calibration(tr)
    assert np.allclose(res.fingertip_offset_m, rig.fingertip_offset_m, atol=1e-9)
    assert np.allclose(res.pivot_point_m, C, atol=1e-9)
    assert res.rms_mm < 1e-6 and res.samples == len(tr)


def test_pivot_with_mocap_noise_within_02mm():
    tr, rig = _pivot(seed=1, mocap_noise_mm=0.2, mocap_noise_deg=0.1)
    res = pivot_calibration(tr)
    assert np.linalg.norm(np.array(res.fingertip_offset_m) - rig.fingertip_offset_m) < 0.2e-3
    assert 0.1 < res.rms_mm < 0.6  # residual reflects the noise (0.2 mm x sqrt 3 plus rotation noise)


def test_pivot_drops_slips():
    tr, rig = _pivot(seed=2)
    pos = tr.position_m.copy()
    pos[100:110] += [0.01, 0, 0]  # the tip slipped 1 cm out of the divot for 10 samples
    res = pivot_calibration(type(tr)(tr.name, tr.t_ns, pos, tr.rotation_xyzw))
    assert res.rejected >= 10
    assert np.linalg.norm(np.array(res.fingertip_offset_m) - rig.fingertip_offset_m) < 1e-4


def test_pivot_about_one_axis_is_degenerate():
    tr, _ = _pivot(motion="one-axis")
    with pytest.raises(CalibrationError, match=r"degenerate pivot.*one axis.*two directions"):
        pivot_calibration(tr)


def test_pivot_too_short():
    tr, _ = _pivot(pivot_seconds=0.1)
    with pytest.raises(CalibrationError, match=r"only 12 tracked finger poses.*record a pivot"):
        pivot_calibration(tr)


def test_tip_marker_gives_offset():
    tr, rig = _pivot(seed=3)
    r = Rotation.from_quat(tr.rotation_xyzw)
    tip = tr.position_m + r.apply(rig.fingertip_offset_m)
    res = offset_from_tip_marker(tr, type(tr)("tip", tr.t_ns, tip, np.tile([0, 0, 0, 1.0], (len(tip), 1))))
    assert np.allclose(res.fingertip_offset_m, rig.fingertip_offset_m, atol=1e-9)


@pytest.mark.parametrize("noise", [(0.0, 0.0, 0.0), (0.2, 0.1, 0.0), (0.2, 0.1, 1.0)])
def test_axis_from_pointing(noise):
    mm, deg, aim = noise
    cfg = replace(CalibSynthConfig(seed=4), mocap_noise_mm=mm, mocap_noise_deg=deg, pointing_noise_deg=aim)
    rig = Rig.from_seed(4)
    t, pf, rf, tg = pointing_poses(cfg, np.random.default_rng(4), rig, TARGET)
    res = axis_from_pointing(track("finger", t, pf, rf), track("target", t, tg, Rotation.identity(len(t))),
                             rig.fingertip_offset_m)
    err = float(angle_between_deg(np.array(res.finger_axis), rig.finger_axis))
    tol = 1e-6 if not any(noise) else 0.1  # stated: 0.1 deg with 0.2 mm / 0.1 deg MoCap and 1 deg aim noise
    assert err < tol, err
    assert res.median_distance_m > 1.0
    if aim:
        assert res.rms_deg == pytest.approx(aim * np.sqrt(2), rel=0.3)  # 2 of the 3 rotvec axes tilt the aim


def test_axis_needs_distance():
    rig = Rig.from_seed(5)
    t, pf, rf, _ = pointing_poses(CalibSynthConfig(seed=5), np.random.default_rng(5), rig, TARGET)
    near = pf + rf.apply(rig.fingertip_offset_m) + 0.3 * rf.apply(rig.finger_axis)  # a target 30 cm away
    with pytest.raises(CalibrationError, match="closer than 0.5 m.*point the finger at the target from 10"):
        axis_from_pointing(track("finger", t, pf, rf), track("target", t, near, Rotation.identity(len(t))),
                           rig.fingertip_offset_m)


def test_reads_synthetic_mcap_recordings(tmp_path):
    synthesize_calibration(tmp_path / "c", CalibSynthConfig(seed=6, pivot_seconds=3, pointing_seconds=3),
                           parts=("pivot", "pointing"))
    truth = load_truth(tmp_path / "c")
    piv = pivot_calibration(read_pose_topic(tmp_path / "c" / "pivot.mcap", FINGER_TOPIC))
    assert np.allclose(piv.fingertip_offset_m, truth["fingertip_offset_m"], atol=1e-6)
    pointing = tmp_path / "c" / "pointing.mcap"
    ax = axis_from_pointing(read_pose_topic(pointing, FINGER_TOPIC), read_pose_topic(pointing, TARGET_TOPIC),
                            piv.fingertip_offset_m)
    assert float(angle_between_deg(np.array(ax.finger_axis), np.array(truth["finger_axis"]))) < 1e-3
    with pytest.raises(CalibrationError, match=r"pose topic '/nope' not in the recording.*/mocap/finger/pose"):
        read_pose_topic(pointing, "/nope")
