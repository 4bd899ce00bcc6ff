"""Ingest through the CLI: labels against the synthetic truth, dropouts, re-ingest, safety."""

from __future__ import annotations

import subprocess
import sys
import tracemalloc
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from pointdata.cli import app
from pointdata.dataset import Dataset, validate
from pointdata.dataset.schema import COLUMNS
from pointdata.ingest import ingest
from pointdata.synth.compare import compare_to_truth
from tests.factories import make_session

runner = CliRunner()


def cli(*args: str, code: int = 0):
    res = runner.invoke(app, [str(a) for a in args])
    assert res.exit_code == code, res.output + (str(res.exception) if res.exception else "")
    return res


def synth_cli(out: Path, *args: str):
    cli("synth", out, *args)
    return out


@pytest.mark.parametrize("args", [
    ("--latency-s", "0.07", "--clock-offset-s", "0.3", "--jitter-s", "0.004"),
    ("--latency-s", "0.0", "--clock-offset-s", "-1.25", "--jitter-s", "0.002", "--seed", "5"),
    ("--latency-s", "0.15", "--dropout", "2", "--dropout-mode", "missing", "--dropout-s", "0.2", "--seed", "9"),
])
def test_labels_match_truth_through_the_cli(tmp_path, args):
    s = synth_cli(tmp_path / "s", "--seconds", "3", *args)
    cli("ingest", s, "--out", tmp_path / "ds", "-q")
    ds = Dataset.open(tmp_path / "ds")
    err = compare_to_truth(ds.samples, s)
    assert err.agree == err.frames == len(ds.samples) == 90  # no frame lost, label_ok as the truth says
    assert err.labelled > 0
    assert err.pos_max_mm < 1.0 and err.yaw_max_deg < 0.05 and err.pitch_max_deg < 0.05


def test_dropout_frames_are_kept_unlabelled_with_a_reason(tmp_path):
    s = synth_cli(tmp_path / "s", "--seconds", "3", "--dropout", "2", "--dropout-s", "0.3", "--jitter-s", "0.003")
    cli("ingest", s, "--out", tmp_path / "ds", "-q")
    df = Dataset.open(tmp_path / "ds").samples
    truth = pd.read_parquet(s / "truth.parquet")
    assert len(df) == len(truth) and df["frame_index"].tolist() == list(range(len(truth)))
    bad = df[~df["label_ok"]]
    assert len(bad) >= 2 * 8  # 0.3 s at 30 fps per dropout
    assert set(bad["frame_index"]) == set(truth.loc[~truth["label_ok"], "frame_index"])
    assert bad["label_issue"].str.contains("finger untracked").all()
    assert bad[["x_m", "yaw_deg", "pitch_deg"]].isna().all().all()
    assert df.loc[df["label_ok"], "label_issue"].isna().all()


def test_missing_mode_gap_is_reported(tmp_path):
    s = synth_cli(tmp_path / "s", "--seconds", "2", "--dropout", "1", "--dropout-s", "0.3", "--dropout-mode", "missing")
    cli("ingest", s, "--out", tmp_path / "ds", "-q")
    bad = Dataset.open(tmp_path / "ds").samples.query("not label_ok")
    assert len(bad) > 0 and bad["label_issue_detail"].str.match(r"finger gap 0\.3\d\ds > 0\.050s").all()
    assert (bad["label_issue"] == "finger gap").all()  # a fixed code: GROUP BY label_issue gives one row


def test_dataset_contract_columns_and_plain_readers(tmp_path):
    s = make_session(tmp_path, "sess", seconds=1.0)
    ingest([s], tmp_path / "ds", progress=False)
    df = pd.read_parquet(tmp_path / "ds" / "samples.parquet")
    assert list(df.columns)[: len(COLUMNS)] == list(COLUMNS)
    assert df["sample_id"].is_unique and df["mask"].isna().all() and df["pointing"].isna().all()
    assert (df["width"] == 384).all() and (df["height"] == 288).all()
    import duckdb

    n = duckdb.sql(f"SELECT count(*) FROM '{tmp_path / 'ds' / 'samples.parquet'}' WHERE label_ok").fetchall()[0][0]
    assert n == df["label_ok"].sum()
    img = Dataset.open(tmp_path / "ds").image(df.iloc[0]["sample_id"])
    assert img.shape == (288, 384, 3)


def test_stored_size_is_configurable_and_intrinsics_follow(tmp_path):
    s = make_session(tmp_path, "sess", seconds=0.5)
    cli("ingest", s, "--out", tmp_path / "ds", "--size", "240x320", "-q")
    df = Dataset.open(tmp_path / "ds").samples
    assert (df["width"] == 320).all() and df["fx"].iloc[0] == pytest.approx(610.0 / 2)
    truth = pd.read_parquet(s / "truth.parquet")
    m = df.merge(truth, on="frame_index", suffixes=("", "_t"))
    # the fingertip projects to the same place in the stored image: u' = (u + 0.5) / 2 - 0.5
    np.testing.assert_allclose(m["u_px"], (m["u_px_t"] + 0.5) / 2 - 0.5, atol=0.01)
    assert validate(tmp_path / "ds") == []


def test_reingest_replaces_and_adding_sessions_appends(tmp_path):
    a = make_session(tmp_path, "a", seconds=1.0)
    b = make_session(tmp_path, "b", seconds=1.0, participant="P02", seed=3)
    ds = tmp_path / "ds"
    cli("ingest", a, "--out", ds, "-q")
    first = Dataset.open(ds).samples
    # a user's annotation on one sample survives re-ingest of its session
    first.loc[0, "pointing"] = True
    first["tags"] = [["gloves"] if i == 1 else [] for i in range(len(first))]  # a tag added after ingest
    from pointdata.dataset.writer import write_samples

    write_samples(ds / "samples.parquet", first)
    cli("ingest", a, "--out", ds, "-q")
    again = Dataset.open(ds).samples
    assert again["sample_id"].tolist() == first["sample_id"].tolist()
    assert again.loc[0, "pointing"] == True and again["pointing"].iloc[1:].isna().all()  # noqa: E712
    assert list(again.loc[1, "tags"]) == ["gloves"] and list(again.loc[2, "tags"]) == []
    # a tag that came from session.toml follows session.toml
    (a / "session.toml").write_text((a / "session.toml").read_text().replace("tags = []", 'tags = ["sitting"]'))
    cli("ingest", a, "--out", ds, "-q")
    retagged = Dataset.open(ds).samples
    assert list(retagged.loc[1, "tags"]) == ["sitting", "gloves"] and list(retagged.loc[2, "tags"]) == ["sitting"]
    (a / "session.toml").write_text((a / "session.toml").read_text().replace('tags = ["sitting"]', "tags = []"))
    cli("ingest", a, "--out", ds, "-q")
    assert list(Dataset.open(ds).samples.loc[1, "tags"]) == ["gloves"]
    cli("ingest", b, "--out", ds, "-q")
    both = Dataset.open(ds)
    assert len(both.samples) == 60 and both.samples["sample_id"].is_unique
    assert set(both.info.sessions) == {"a", "b"}
    cli("ingest", a, b, "--out", ds, "-q")
    assert len(Dataset.open(ds).samples) == 60
    assert validate(ds) == []


def test_output_folder_with_other_content_is_refused(tmp_path):
    s = make_session(tmp_path, "s", seconds=0.3)
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    res = cli("ingest", s, "--out", other, code=1)
    assert "holds something other than a pointdata dataset" in res.output
    assert sorted(p.name for p in other.iterdir()) == ["notes.txt"]


def test_a_failing_session_writes_nothing(tmp_path):
    good = make_session(tmp_path, "good", seconds=0.5)
    bad = make_session(tmp_path, "bad", seconds=0.5)
    data = (bad / "recording.mcap").read_bytes()
    (bad / "recording.mcap").write_bytes(data[: int(len(data) * 0.6)])
    ds = tmp_path / "ds"
    res = cli("ingest", good, bad, "--out", ds, code=1)
    assert "truncated or corrupt MCAP" in res.output and "bad/recording.mcap" in res.output
    assert not ds.exists() and not list(tmp_path.glob(".ds.staging-*"))
    # into an existing dataset: unchanged
    cli("ingest", good, "--out", ds, "-q")
    before = (ds / "samples.parquet").read_bytes()
    cli("ingest", bad, "--out", ds, code=1)
    assert (ds / "samples.parquet").read_bytes() == before and not list(ds.glob(".staging-*"))


def test_image_size_mismatch_with_session_is_an_error(tmp_path):
    s = make_session(tmp_path, "s", seconds=0.3)
    toml = (s / "session.toml").read_text().replace("width = 640", "width = 1280")
    (s / "session.toml").write_text(toml)
    res = cli("ingest", s, "--out", tmp_path / "ds", code=1)
    assert "image is 640x480 but session.toml [camera] says 1280x480" in res.output and "frame 0" in res.output


def test_errors_are_one_line_without_traceback(tmp_path):
    s = make_session(tmp_path, "s", seconds=0.3)
    (s / "session.toml").write_text((s / "session.toml").read_text().replace("fx = 610.0", "fx = 'x'"))
    exe = Path(sys.executable).with_name("pointdata")
    p = subprocess.run([str(exe), "ingest", str(s), "--out", str(tmp_path / "ds")], capture_output=True, text=True)
    assert p.returncode == 1
    assert p.stderr.strip().count("\n") == 0 and "Traceback" not in p.stderr
    assert p.stderr.startswith("error: ") and "[camera.fx]" in p.stderr and "session.toml" in p.stderr


def test_ingest_is_streaming(tmp_path):
    """Python-heap peak does not grow with the number of frames (images are never all in memory)."""
    peaks = []
    for seconds in (1.0, 4.0):
        s = make_session(tmp_path, f"s{seconds}", seconds=seconds)
        tracemalloc.start()
        # one encoding thread: with two, how many decoded 640x480 frames (0.9 MB each) overlap at the peak
        # depends on scheduling (1.0-2.1 MB of growth measured under load), not on the number of frames
        ingest([s], tmp_path / f"ds{seconds}", progress=False, workers=1)
        peaks.append(tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
    frame_bytes = 60_000  # one 640x480 JPEG frame is ~60-90 kB: 90 more frames would add > 5 MB
    assert peaks[1] - peaks[0] < 30 * frame_bytes, peaks


def test_a_different_recording_with_the_same_session_name_is_refused(tmp_path):
    a = make_session(tmp_path / "labA", "take1", seconds=0.5, participant="P07")
    b = make_session(tmp_path / "labB", "take1", seconds=0.5, participant="P08", seed=4)
    ds = tmp_path / "ds"
    cli("ingest", a, "--out", ds, "-q")
    res = cli("ingest", b, "--out", ds, "-q", code=1)
    assert "already holds a session 'take1'" in res.output and "labA" in res.output
    assert set(Dataset.open(ds).samples["participant"]) == {"P07"}
    # the same recording, moved to another folder, is re-ingested as before
    moved = tmp_path / "moved" / "take1"
    moved.parent.mkdir()
    a.rename(moved)
    cli("ingest", moved, "--out", ds, "-q")
    assert len(Dataset.open(ds).samples) == 15


def test_the_same_path_holding_another_take_is_refused_by_content(tmp_path):
    """Issue 10: the rule is content, not the path: another take written over take1/ must not inherit
    take1's masks and labels (they follow the frame index)."""
    import shutil

    a = make_session(tmp_path / "lab", "take1", seconds=0.5, participant="P07")
    ds = tmp_path / "ds"
    cli("ingest", a, "--out", ds, "-q")
    cli("ingest", a, "--out", ds, "-q")  # the same take again: fine (sync values may have been edited)
    before = Dataset.open(ds).samples
    other = make_session(tmp_path / "other", "take1", seconds=0.5, participant="P07", seed=9)
    shutil.copy(other / "recording.mcap", a / "recording.mcap")
    res = cli("ingest", a, "--out", ds, "-q", code=1)
    assert "same path now holds another recording" in res.output
    pd.testing.assert_frame_equal(Dataset.open(ds).samples, before)


def test_a_recording_cannot_take_an_image_collections_name(tmp_path):
    import cv2

    shots = tmp_path / "take1"
    shots.mkdir()
    cv2.imwrite(str(shots / "a.png"), np.zeros((8, 8, 3), np.uint8))
    ds = tmp_path / "ds"
    cli("add-images", shots, "--dataset", ds, "--participant", "P01", "--environment", "lab")
    s = make_session(tmp_path / "rec", "take1", seconds=0.3)
    res = cli("ingest", s, "--out", ds, "-q", code=1)
    assert "image collection (add-images) named 'take1'" in res.output


def test_skip_policy_with_no_storable_frame_is_a_clear_error(tmp_path):
    s = make_session(tmp_path, "s", seconds=0.3)
    (s / "session.toml").write_text((s / "session.toml").read_text().replace("width = 640", "width = 1280"))
    res = cli("ingest", s, "--out", tmp_path / "ds", "--on-error", "skip", code=1)
    assert "none of the 9 frames could be stored" in res.output and "1280x480" in res.output
    assert not (tmp_path / "ds").exists()


def test_bit_flips_in_an_mcap_are_caught_by_its_crcs(tmp_path):
    s = make_session(tmp_path, "s", seconds=0.5)
    data = bytearray((s / "recording.mcap").read_bytes())
    data[len(data) // 2] ^= 0x10
    (s / "recording.mcap").write_bytes(bytes(data))
    res = cli("ingest", s, "--out", tmp_path / "ds", code=1)
    assert "corrupt MCAP" in res.output


@pytest.mark.parametrize("mode, reason", [("zero", "finger untracked (zero quaternion)"), ("nan", "finger untracked")])
def test_lost_tracking_poses_are_untracked_samples_not_errors(tmp_path, mode, reason):
    """Issue 10: a (0, 0, 0, 0) quaternion (lost tracking, as several MoCap bridges send it) and a NaN
    pose are untracked samples with their own label_issue; the rest of the take is labelled as before."""
    s = make_session(tmp_path, "s", seconds=2.0, dropouts=1, dropout_s=0.3, dropout_mode=mode, seed=5)
    rep = ingest([s], tmp_path / "ds", progress=False)
    df = Dataset.open(tmp_path / "ds").samples
    lost = df[~df["label_ok"]]
    assert len(lost) >= 8 and set(lost["label_issue"]) == {reason}
    assert rep.sessions[0].issues == {reason: len(lost)}
    assert df.loc[lost.index, "x_m"].isna().all()
    truth = pd.read_parquet(s / "truth.parquet")
    assert (df.sort_values("frame_index")["label_ok"].to_numpy() == truth["label_ok"].to_numpy()).all()
    assert validate(tmp_path / "ds") == []
