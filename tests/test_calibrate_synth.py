"""`pointdata synth-calibration` (the one command for synthetic calibration data) writes the calibration
recordings of the rig of `pointdata synth` with the same seed."""

from __future__ import annotations

import json

import numpy as np
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

from pointdata.calibrate import parse_board
from pointdata.calibrate.recording import CalibrationRecording
from pointdata.cli import app
from pointdata.session import load_session
from pointdata.synth.calibration import CalibSynthConfig
from pointdata.synth.rig import Rig

runner = CliRunner()


def test_synth_calibration_writes_the_recordings_of_the_same_rig(tmp_path):
    res = runner.invoke(app, ["synth-calibration", str(tmp_path / "cal"), "--seed", "3"])
    assert res.exit_code == 0, res.output
    for name in ("extrinsic.mcap", "pivot.mcap", "pointing.mcap", "truth.json"):
        assert (tmp_path / "cal" / name).is_file()
    assert any((tmp_path / "cal" / "intrinsics").iterdir())
    truth = json.loads((tmp_path / "cal" / "truth.json").read_text())
    # every named field of the truth is the rig of `pointdata synth --seed 3` (its session.toml) and the config
    res = runner.invoke(app, ["synth", str(tmp_path / "rec"), "--seed", "3", "--seconds", "0.2"])
    assert res.exit_code == 0, res.output
    cal = load_session(tmp_path / "rec").calibration
    rig = Rig.from_seed(3)
    assert np.allclose(truth["fingertip_offset_m"], cal.fingertip_offset_m, rtol=0, atol=1e-12)
    assert np.allclose(truth["fingertip_offset_m"], rig.fingertip_offset_m, rtol=0, atol=1e-12)
    assert np.allclose(truth["finger_axis"], cal.finger_axis, rtol=0, atol=1e-12)
    oic = truth["optical_in_camera_body"]
    assert np.allclose(oic["translation_m"], cal.optical_in_camera_body.translation_m, rtol=0, atol=1e-12)
    q, q_rec = np.array(oic["rotation_xyzw"]), np.array(cal.optical_in_camera_body.rotation_xyzw)
    assert min(np.abs(q - q_rec).max(), np.abs(q + q_rec).max()) < 1e-12  # the same rotation (q and -q)
    cfg = CalibSynthConfig(seed=3)
    assert truth["camera"] == {"width": cfg.camera.width, "height": cfg.camera.height, "fx": cfg.camera.fx,
                               "fy": cfg.camera.fy, "cx": cfg.camera.cx, "cy": cfg.camera.cy,
                               "distortion": list(cfg.camera.distortion)}
    assert truth["board"] == str(parse_board(cfg.board))
    bb = truth["board_in_board_body"]
    assert len(bb["translation_m"]) == 3 and abs(np.linalg.norm(bb["rotation_xyzw"]) - 1) < 1e-12
    # the pivot point and the target are where the recordings put the fingertip and the finger's aim
    with CalibrationRecording(tmp_path / "cal" / "pivot.mcap") as rec:
        finger = rec.pose(None, "finger")
    ok = finger.valid
    tip = finger.position_m[ok] + Rotation.from_quat(finger.rotation_xyzw[ok]).apply(truth["fingertip_offset_m"])
    assert np.abs(tip - truth["pivot_point_world_m"]).max() < 1e-6
    with CalibrationRecording(tmp_path / "cal" / "pointing.mcap") as rec:
        finger = rec.pose(None, "finger")
    r, ok = Rotation.from_quat(finger.rotation_xyzw[finger.valid]), finger.valid
    tip = finger.position_m[ok] + r.apply(truth["fingertip_offset_m"])
    aim = np.array(truth["target_world_m"]) - tip
    cos = np.sum(r.apply(truth["finger_axis"]) * aim, axis=1) / np.linalg.norm(aim, axis=1)
    assert cos.min() > np.cos(np.radians(0.01))
    assert set(truth) == {"camera", "board", "optical_in_camera_body", "board_in_board_body", "fingertip_offset_m",
                          "finger_axis", "pivot_point_world_m", "target_world_m"}
    res = runner.invoke(app, ["synth", str(tmp_path / "x"), "--mode", "calibration"])  # one command, not two
    assert res.exit_code == 2 and "'calibration' is not one of" in res.output, res.output
    assert not (tmp_path / "x").exists()
    res = runner.invoke(app, ["synth", "--help"], env={"COLUMNS": "250"})
    assert "pointdata synth-calibration" in res.output, res.output

