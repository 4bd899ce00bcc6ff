"""session.toml: the public contract, with errors that name the key and the file."""

from __future__ import annotations

import numpy as np
import pytest

from pointdata.errors import SessionError
from pointdata.session import load_session, session_toml

EXAMPLE = """
participant = "P07"
environment = "lab-a"
tags = ["gloves"]

[camera]
width = 640
height = 480
fx = 610.0
fy = 612.0
cx = 318.5
cy = 242.25
distortion = [0.0, 0.0, 0.0, 0.0, 0.0]

[calibration]
fingertip_offset_m = [0.052, 0.004, -0.006]
finger_axis = [2.0, 0.0, 0.0]

[calibration.optical_in_camera_body]
translation_m = [0.031, -0.012, 0.045]
rotation_xyzw = [0.0, 0.0, 0.0, 1.0]

[sync]
clock_offset_s = 0.0
latency_s = 0.045
max_gap_s = 0.05

[source]
kind = "mcap"
path = "recording.mcap"
image_topic = "/camera/image/compressed"
camera_pose_topic = "/mocap/camera/pose"
finger_pose_topic = "/mocap/finger/pose"
"""


def write(tmp_path, text, name="P07-take1"):
    d = tmp_path / name
    d.mkdir()
    (d / "session.toml").write_text(text)
    return d


def test_example_from_the_contract_loads(tmp_path):
    s = load_session(write(tmp_path, EXAMPLE))
    assert s.name == "P07-take1"  # default: the folder name
    assert (s.participant, s.environment, s.tags) == ("P07", "lab-a", ("gloves",))
    assert s.camera.fx == 610.0 and s.camera.distortion == (0.0,) * 5
    assert s.calibration.finger_axis == (1.0, 0.0, 0.0)  # normalised on load
    assert s.sync.latency_s == 0.045 and s.source.image_topic == "/camera/image/compressed"
    assert s.source_path == (tmp_path / "P07-take1" / "recording.mcap").resolve()


def test_round_trip_through_session_toml(tmp_path):
    s = load_session(write(tmp_path, EXAMPLE))
    again = load_session(write(tmp_path, session_toml(s), name="copy"))
    assert again == s


def test_exposure_time_convention(tmp_path):
    s = load_session(write(tmp_path, EXAMPLE.replace("clock_offset_s = 0.0", "clock_offset_s = 0.5")))
    # t = t_stamp - latency - clock_offset
    assert s.sync.exposure_ns(np.array([10_000_000_000]))[0] == 10_000_000_000 - 45_000_000 - 500_000_000


@pytest.mark.parametrize(
    "old,new,item,words",
    [
        ('participant = "P07"\n', "", "participant", "missing"),
        ("fx = 610.0", 'fx = "610"', "camera.fx", "expected float"),
        ("width = 640", "width = 640.5", "camera.width", "expected int"),
        ("max_gap_s = 0.05", "max_gap_s = 0.05\nmax_gaps = 1", "sync.max_gaps", "unknown key"),
        ("rotation_xyzw = [0.0, 0.0, 0.0, 1.0]", "rotation_xyzw = [0.0, 0.0, 0.5, 1.0]",
         "calibration.optical_in_camera_body.rotation_xyzw", "not a unit quaternion"),
        ("finger_axis = [2.0, 0.0, 0.0]", "finger_axis = [0.0, 0.0]", "calibration.finger_axis", "list of 3"),
        ("finger_axis = [2.0, 0.0, 0.0]", "finger_axis = [0.0, 0.0, 0.0]", "calibration.finger_axis", "zero"),
        ('kind = "mcap"', 'kind = "zarr"', "source.kind", "unsupported source kind"),
        ("fx = 610.0", "fx = -1.0", "camera.fx", "> 0"),
        ("fx = 610.0", "fx = inf", "camera.fx", "finite"),
        ("cx = 318.5", "cx = nan", "camera.cx", "finite"),
        ("distortion = [0.0, 0.0, 0.0, 0.0, 0.0]", "distortion = [true, 0.0, 0.0, 0.0, 0.0]", "camera.distortion", "coefficients"),
        ("latency_s = 0.045", 'latency_s = "fast"', "sync.latency_s", "seconds"),
        ('participant = "P07"', "participant = true", "participant", "expected str"),
    ],
)
def test_bad_session_names_key_and_file(tmp_path, old, new, item, words):
    assert old in EXAMPLE
    d = write(tmp_path, EXAMPLE.replace(old, new))
    with pytest.raises(SessionError) as err:
        load_session(d)
    msg = str(err.value)
    assert str(d / "session.toml") in msg and f"[{item}]" in msg and words in msg
    assert "\n" not in msg


def test_not_toml_and_missing_file(tmp_path):
    d = write(tmp_path, "participant = ")
    with pytest.raises(SessionError, match="not valid TOML"):
        load_session(d)
    with pytest.raises(SessionError, match="no such session folder"):
        load_session(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(SessionError, match="no session.toml"):
        load_session(tmp_path / "empty")


def test_session_name_must_be_path_safe(tmp_path):
    d = write(tmp_path, 'session = "a/b"\n' + EXAMPLE)
    with pytest.raises(SessionError, match=r"\[session\]"):
        load_session(d)
