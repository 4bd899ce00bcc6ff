"""session.toml updated in place; the CLI end to end on synthetic recordings; one-line errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from pointdata.calibrate import CalibrationError, update_session_toml
from pointdata.cli import app
from pointdata.geometry import angle_between_deg
from pointdata.session import CameraIntrinsics, RigidTransform, load_session, session_toml
from pointdata.synth.calibration import load_truth
from tests.factories import make_session

BOARD = "charuco:5x4:0.05:0.037:DICT_4X4_50"
runner = CliRunner()


def test_update_keeps_comments_and_other_keys(tmp_path):
    folder = make_session(tmp_path, seconds=0.2)
    toml = folder / "session.toml"
    before = load_session(folder)
    toml.write_text("# my lab notes\n" + toml.read_text().replace('participant = "P01"',
                                                                   'participant = "P01"  # consent form 17'))
    cam = CameraIntrinsics(640, 480, 600.5, 601.5, 320.1, 240.2, (-0.1, 0.01, 0.0, 0.0, 0.0))
    update_session_toml(folder, camera=cam, note="test")
    update_session_toml(folder, optical_in_camera_body=RigidTransform((0.01, 0.02, 0.03), (0.0, 0.0, 0.0, 1.0)))
    update_session_toml(folder, fingertip_offset_m=(0.0, 0.0, 0.04))
    text = toml.read_text()
    assert "# my lab notes" in text and "# consent form 17" in text and "intrinsics by `pointdata calibrate`" in text
    after = load_session(folder)
    assert after.camera == cam
    assert after.calibration.optical_in_camera_body.translation_m == (0.01, 0.02, 0.03)
    assert after.calibration.fingertip_offset_m == (0.0, 0.0, 0.04)
    assert after.calibration.finger_axis == before.calibration.finger_axis  # untouched
    assert after.sync == before.sync and after.source == before.source


def test_update_refuses_to_break_a_valid_session(tmp_path):
    folder = make_session(tmp_path, seconds=0.2)
    text = (folder / "session.toml").read_text()
    with pytest.raises(CalibrationError, match="would not load.*nothing written"):
        update_session_toml(folder, camera=CameraIntrinsics(0, 480, 600.0, 600.0, 320.0, 240.0))
    assert (folder / "session.toml").read_text() == text
    assert not list(folder.glob(".session-*"))


def test_update_creates_a_partial_file(tmp_path):
    f = update_session_toml(tmp_path, fingertip_offset_m=(0.0, 0.01, 0.0), finger_axis=(1.0, 0.0, 0.0))
    assert "[calibration]" in f.read_text()


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "cal"
    r = runner.invoke(app, ["synth-calibration", str(out), "--size", "240x320", "--board", BOARD, "--views", "9",
                            "--stations", "5", "--fps", "4", "--image-encoding", "jpeg"])
    assert r.exit_code == 0, r.output
    return out


def test_cli_end_to_end_writes_session_toml(synth, tmp_path):
    out = synth
    r = runner.invoke(app, ["calibrate", "intrinsics", str(out / "intrinsics"), "--board", BOARD, "--session", str(out)])
    assert r.exit_code == 0, r.output
    assert "wrote camera to" in r.output and (out / "calibration" / "intrinsics.png").is_file()
    r = runner.invoke(app, ["calibrate", "extrinsic", str(out / "extrinsic.mcap"), "--board", BOARD,
                            "--session", str(out)])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["calibrate", "fingertip", str(out / "pivot.mcap"), "--axis-recording",
                            str(out / "pointing.mcap"), "--target-topic", "/mocap/target/pose", "--session", str(out)])
    assert r.exit_code == 0, r.output
    s = load_session(out)
    truth = load_truth(out)
    assert abs(s.camera.fx - truth["camera"]["fx"]) < 0.01 * truth["camera"]["fx"]
    oic = s.calibration.optical_in_camera_body
    # with intrinsics estimated from 9 small views, the extrinsic is good to a few mm
    assert np.linalg.norm(np.array(oic.translation_m) - truth["optical_in_camera_body"]["translation_m"]) < 5e-3
    assert np.allclose(s.calibration.fingertip_offset_m, truth["fingertip_offset_m"], atol=1e-6)
    assert float(angle_between_deg(np.array(s.calibration.finger_axis), np.array(truth["finger_axis"]))) < 1e-3
    report = json.loads((out / "calibration" / "extrinsic.json").read_text())
    assert report["rms_px"] < 1.0 and len(report["views"]) >= 8
    # session.toml holds exactly what the three reports measured, and is a complete session
    cam = json.loads((out / "calibration" / "intrinsics.json").read_text())["camera"]
    assert s.camera == CameraIntrinsics(**{**cam, "distortion": tuple(cam["distortion"])})
    ext = report["optical_in_camera_body"]
    assert np.allclose(oic.translation_m, ext["translation_m"], rtol=0, atol=1e-12)
    assert np.allclose(oic.rotation_xyzw, ext["rotation_xyzw"], rtol=0, atol=1e-12)
    tip = json.loads((out / "calibration" / "fingertip.json").read_text())
    assert np.allclose(s.calibration.fingertip_offset_m, tip["pivot"]["fingertip_offset_m"], rtol=0, atol=1e-12)
    assert np.allclose(s.calibration.finger_axis, tip["axis"]["finger_axis"], rtol=0, atol=1e-12)
    (tmp_path / "again").mkdir()
    (tmp_path / "again" / "session.toml").write_text(session_toml(s), encoding="utf-8")
    assert load_session(tmp_path / "again") == s


def test_cli_errors_are_one_line(tmp_path, synth):
    import cv2

    for i in range(3):
        cv2.imwrite(str(tmp_path / f"b{i}.png"), np.full((60, 80), 100, np.uint8))
    r = runner.invoke(app, ["calibrate", "intrinsics", str(tmp_path), "--board", BOARD, "--no-write"])
    assert r.exit_code == 1
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert lines[-1].startswith("error: ") and "no board: 3" in lines[-1] and "Traceback" not in r.output
    r = runner.invoke(app, ["calibrate", "extrinsic", str(synth / "extrinsic.mcap"), "--board", BOARD])
    assert r.exit_code == 1 and "error: " in r.output and "--intrinsics" in r.output
    r = runner.invoke(app, ["calibrate", "intrinsics", str(tmp_path), "--board", "charuco:7x5"])
    assert r.exit_code == 1 and "bad board spec" in r.output
    # a mistyped --session is an error, not a new folder
    r = runner.invoke(app, ["calibrate", "intrinsics", str(synth / "intrinsics"), "--board", BOARD,
                            "--session", str(tmp_path / "typo" / "s01")])
    assert r.exit_code == 1 and "no such session folder" in r.output and not (tmp_path / "typo").exists()


def test_non_mcap_session_gives_its_camera_and_finger_bodies(tmp_path):
    """A Motive CSV + video session reaches the tools through open_recording (its two bodies, its frames)."""
    from pointdata.calibrate import pivot_calibration
    from pointdata.calibrate.recording import CalibrationRecording
    from tests.source_factories import base_session, write_motive

    base = base_session(tmp_path)
    folder = write_motive(tmp_path / "motive", base)
    rec = CalibrationRecording(folder)
    finger = rec.pose(None, "finger")
    assert len(finger) == len(base.mocap_ns)
    assert np.allclose(finger.position_m[finger.valid], base.finger_p[np.isfinite(base.finger_p).all(axis=1)],
                       atol=1e-4)  # the CSV stores millimetres with limited digits
    assert sum(1 for _ in rec.frames()) == len(base.frames)
    with pytest.raises(CalibrationError, match="gives only the session's camera and finger bodies"):
        rec.pose("/mocap/board/pose", "board")
    # a pointing session is no pivot: the solver says so instead of returning nonsense
    with pytest.raises(CalibrationError, match=r"pivot residual \d+\.\d mm RMS: the fingertip did not stay"):
        pivot_calibration(finger)
    rec.close()


def test_extrinsic_reads_auto_sync_through_the_session_module(tmp_path, synth):
    """`latency_s = "auto"` died with "could not convert string to float: 'auto'" (a second, hand-written reader)."""
    cam = load_truth(synth)["camera"]
    toml = tmp_path / "session.toml"
    toml.write_text(
        "[camera]\n" + "".join(f"{k} = {cam[k]!r}\n" for k in ("width", "height", "fx", "fy", "cx", "cy"))
        + f"distortion = {list(map(float, cam['distortion']))}\n"
        + '\n[sync]\nclock_offset_s = 0.0\nlatency_s = "auto"\nmax_gap_s = 0.05\n')
    r = runner.invoke(app, ["calibrate", "extrinsic", str(synth / "extrinsic.mcap"), "--board", BOARD,
                            "--intrinsics", str(toml), "--no-write", "--report-dir", str(tmp_path / "rep")])
    assert r.exit_code == 0, r.output
    assert 'latency_s is "auto" in [sync]: using 0 s' in r.output
    rep = json.loads((tmp_path / "rep" / "extrinsic.json").read_text())
    truth = load_truth(synth)["optical_in_camera_body"]["translation_m"]
    assert np.linalg.norm(np.array(rep["optical_in_camera_body"]["translation_m"]) - truth) < 5e-3
    # a bad [sync] value is the session module's one-line error naming the key
    toml.write_text(toml.read_text().replace('"auto"', '"soon"'))
    r = runner.invoke(app, ["calibrate", "extrinsic", str(synth / "extrinsic.mcap"), "--board", BOARD,
                            "--intrinsics", str(toml), "--no-write", "--report-dir", str(tmp_path / "rep")])
    assert r.exit_code == 1 and "Traceback" not in r.output
    assert r.output.strip().splitlines()[-1].startswith(f"error: {toml} [sync.latency_s]: expected a number")


def test_error_wrapper_turns_library_value_errors_into_one_line(capsys):
    import typer

    from pointdata.cli._common import friendly

    @friendly
    def bad():
        raise ValueError("could not convert string to float: 'auto'")

    with pytest.raises(typer.Exit) as exc:
        bad()
    assert exc.value.exit_code == 1
    assert capsys.readouterr().err == "error: could not convert string to float: 'auto'\n"


def test_tf_session_with_log_time_and_a_bag_are_read_with_the_session_readers_rules(tmp_path):
    """Calibration read a session's pose topics as PoseStamped with header stamps (a /tf or Foxglove session
    failed, ``time_source = "log_time"`` was ignored) and took no ROS 1 bag; it now reads through open_topics."""
    from dataclasses import replace

    from pointdata.calibrate.images import iter_images
    from pointdata.calibrate.recording import CalibrationRecording
    from pointdata.sources import open_recording
    from tests.source_factories import base_session, write_foxglove_mcap, write_ros2_tf_mcap, write_rosbag1

    base = base_session(tmp_path, seconds=0.4)
    d = write_ros2_tf_mcap(tmp_path / "tf", base, stamp_shift_ns=10**9)  # header stamps 1 s off the log times
    s = load_session(d)
    (d / "session.toml").write_text(session_toml(replace(s, source=replace(s.source, time_source="log_time"))))
    with CalibrationRecording(d) as rec, open_recording(load_session(d)) as want:
        for body in ("camera", "finger"):
            got, ref = rec.pose(None, body), want.pose_track(body)
            assert np.array_equal(got.t_ns, base.mocap_ns + 2_000_000) and np.array_equal(got.t_ns, ref.t_ns)
            assert np.array_equal(got.position_m, ref.position_m, equal_nan=True)
        stamps = [f.t_ns for f in rec.frames()]
        assert stamps == [f.t_ns for f in want.frames()] == list(base.stamps_ns + 8_000_000)
    fox = write_foxglove_mcap(tmp_path / "fox", base, encoding="json", image="RawImage")  # Foxglove schemas
    with CalibrationRecording(fox) as rec, open_recording(load_session(fox)) as want:
        got, ref = rec.pose(None, "finger"), want.pose_track("finger")
        assert np.array_equal(got.t_ns, ref.t_ns) and np.array_equal(got.position_m, ref.position_m, equal_nan=True)
        assert [f.t_ns for f in rec.frames()] == [f.t_ns for f in want.frames()] == list(base.stamps_ns)
    bag = write_rosbag1(tmp_path / "bag", base) / "recording.bag"
    assert [name for name, _ in iter_images(bag)] == [f"recording.bag#{i}" for i in range(len(base.frames))]
    with CalibrationRecording(bag) as rec:  # a topic by name, from a bag
        with pytest.raises(CalibrationError, match=r"pose topic '/nope' not in the recording \(pose topics: /tf"):
            rec.pose("/nope", "board")
