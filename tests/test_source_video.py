"""Video frames for the motive and c3d sources: frame-times CSV, container timestamps, streaming, probe CLI."""

from __future__ import annotations

import types

import numpy as np
import pytest
from typer.testing import CliRunner

from pointdata.cli import app
from pointdata.errors import SourceError
from pointdata.sources import probe
from pointdata.sources.video import VideoFrames, read_frame_times
from tests.source_factories import base_session, write_c3d, write_frame_times, write_motive, write_rosbag1, write_video


def _frames(n=6, h=24, w=32):
    return [np.full((h, w, 3), 20 * i, np.uint8) for i in range(n)]


@pytest.mark.parametrize("suffix", [".mp4", ".avi"])
def test_container_timestamps_and_count(tmp_path, suffix):
    p = tmp_path / f"v{suffix}"
    write_video(p, _frames(), 25.0)
    v = VideoFrames(p)
    assert v.count() == 6 and (v.width, v.height) == (32, 24) and v.fps == pytest.approx(25.0)
    it = iter(v)
    assert isinstance(it, types.GeneratorType)  # streamed, never a list of all frames
    frames = list(it)
    assert [f.index for f in frames] == list(range(6))
    np.testing.assert_allclose([f.t_ns for f in frames], np.arange(6) * 40e6, atol=1e3)
    img = frames[3].decode()
    assert img.shape == (24, 32, 3) and abs(int(img.mean()) - 60) <= 3


def test_frame_times_csv(tmp_path):
    p = tmp_path / "v.avi"
    write_video(p, _frames(), 25.0)
    stamps = np.array([5, 40, 81, 120, 161, 200]) * 1_000_000 + 1_765_000_000_000_000_000
    write_frame_times(tmp_path / "t.csv", stamps)
    frames = list(VideoFrames(p, tmp_path / "t.csv"))
    assert [f.t_ns for f in frames] == stamps.tolist()  # int64 ns kept exactly
    write_frame_times(tmp_path / "short.csv", stamps[:4])
    with pytest.raises(SourceError, match=r"short.csv \[frame 4\]: the video has more frames than short.csv has rows"):
        list(VideoFrames(p, tmp_path / "short.csv"))


@pytest.mark.parametrize("text, words", [
    ("index,time\n0,1\n", "expected the header 'frame_index,t_ns'"),
    ("frame_index,t_ns\n0,10\n2,20\n", "no row for frame index 1"),
    ("frame_index,t_ns\n0,10\n0,20\n", "frame index 0 appears twice"),
    ("frame_index,t_ns\n0,10\n1,10\n", "t_ns must strictly increase"),
    ("frame_index,t_ns\n0,1.5e9\n", "[line 2]: expected two integers"),
])
def test_bad_frame_times(tmp_path, text, words):
    f = tmp_path / "ft.csv"
    f.write_text(text)
    with pytest.raises(SourceError) as err:
        read_frame_times(f)
    assert words in str(err.value) and "ft.csv" in str(err.value)


def test_unreadable_video(tmp_path):
    p = tmp_path / "x.mp4"
    p.write_bytes(b"not a video")
    with pytest.raises(SourceError, match="OpenCV cannot open this video"):
        VideoFrames(p)
    with pytest.raises(SourceError, match="video file not found"):
        VideoFrames(tmp_path / "none.mp4")


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    return base_session(tmp_path_factory.mktemp("vid"), seconds=0.5)


def test_probe_cli_on_every_new_format(base, tmp_path):
    runner = CliRunner()
    m = write_motive(tmp_path / "m", base)
    c = write_c3d(tmp_path / "c", base)
    b = write_rosbag1(tmp_path / "b", base)
    for path, words in [(m / "take.csv", ["motive csv (format 1.23)", "CamRig", "Rigid Body"]),
                        (c / "take.c3d", ["c3d", "cam:M1", "marker"]),
                        (b / "recording.bag", ["rosbag1", "/tf", "tf2_msgs/msg/TFMessage"]),
                        (m / "camera.avi", ["video (avi)", "320x240 video"])]:
        res = runner.invoke(app, ["probe", str(path)])
        assert res.exit_code == 0, res.output
        for w in words:
            assert w in res.output
    assert probe(m).format.startswith("motive")  # a session folder probes its MoCap file


def test_ingest_cli_missing_body_is_one_line_error(base, tmp_path):
    d = write_motive(tmp_path / "m", base)
    toml = (d / "session.toml").read_text()
    (d / "session.toml").write_text(toml.replace('finger_body = "Index Finger"', 'finger_body = "Finger"'))
    res = CliRunner().invoke(app, ["ingest", str(d), "--out", str(tmp_path / "ds"), "-q"])
    assert res.exit_code == 1
    lines = [ln for ln in res.output.strip().splitlines() if ln]
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in res.output
    assert "rigid body 'Finger' not in the take; rigid bodies: 'CamRig', 'Index Finger', 'Spare'" in lines[0]
