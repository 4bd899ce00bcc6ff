"""``latency_s = "auto"`` on the bug report's own renderer (issue 12), re-created from CONVENTIONS.md and the report
alone by tests/issue_renderer.py: a straight arm line of fixed pixel width over a flat background, 30 Hz JPEG, 120 Hz
MoCap, 80 ms, 12 s, the finger sweeping yaw +-95 deg and pitch +-35 deg while the fingertip drifts. The report had the
three fast-drift cases silently wrong. Here each reported case is right within 5 ms or refused with no dataset
written; figures over more draws in docs/sync.md ("The bug report's renderer, re-created")."""

from __future__ import annotations

from dataclasses import replace

import pytest
from typer.testing import CliRunner

from pointdata.cli import app
from pointdata.dataset.schema import DatasetInfo
from pointdata.errors import SyncError
from pointdata.session import load_session
from pointdata.sources import open_recording
from tests import issue_renderer as lines


@pytest.fixture(scope="module")
def reported(tmp_path_factory):
    root = tmp_path_factory.mktemp("lines")
    return [lines.generate(root / c.name, c) for c in lines.line_configs(4)]


def test_the_reported_cases_are_right_or_refused_never_wrong(reported, tmp_path):
    outcomes = []
    for d in reported:
        out = tmp_path / d.name
        res = CliRunner().invoke(app, ["ingest", str(d), "--out", str(out), "-q", "--jobs", "1", "--sync-report"])
        truth = lines.truth(d)["latency_s"]
        if res.exit_code == 0:
            est = DatasetInfo.load(out).sessions[d.name]["sync_estimate"]
            assert abs(est["shift_s"] - truth) <= 0.005, (d.name, est["shift_s"], truth)
            assert est["ci_s"] <= 0.005 and "(95 %)" in res.output
            outcomes.append("right")
        else:
            msg = res.output + str(res.exception or "")
            assert "cannot estimate the camera time shift" in msg and "latency_s in seconds" in msg, msg
            assert not (out / "pointdata.json").exists()
            outcomes.append("too little motion" if "too little finger motion in view" in msg else "refused")
    # 14, 24 and 34 px with the faster drift: right (measured within 1.61 ms, the hand method); 14 px with the slow
    # drift: the fingertip nearly still in the image while the finger turns about it, refused for too little motion
    assert outcomes == ["right", "right", "right", "too little motion"]


def test_an_arm_as_bright_as_the_background_is_refused_as_not_seen(tmp_path):
    # a skin tone whose grey level (126) is the background's (128): the hand method finds no image change where the
    # MoCap puts the hand, and says so (not "the hand is never in view", which it is)
    cfg = replace(lines.line_config(0), arm_tone="isoluminant", seconds=6.0)
    d = lines.generate(tmp_path / cfg.name, cfg)
    s = load_session(d)
    rec = open_recording(s)
    from pointdata.sync import estimate_shift

    with pytest.raises(SyncError, match="no image change stands out from the noise where the MoCap puts the hand"):
        estimate_shift(s, rec.pose_track("camera"), rec.pose_track("finger"), rec.frames, method="hand")


def test_the_renderers_truth_is_what_ingest_labels_with_the_true_latency(tmp_path):
    # the renderer follows the contract: with the true latency given, the dataset's labels are its ground truth
    # (measured over whole sessions: 0.02 mm, 0.003 px, 0.003 deg), so the zoo's "right / wrong" is about the time
    import numpy as np
    import pandas as pd

    cfg = replace(lines.line_config(0), seconds=4.0)
    d = lines.generate(tmp_path / cfg.name, cfg)
    toml = d / "session.toml"
    toml.write_text(toml.read_text().replace('latency_s = "auto"', f"latency_s = {cfg.latency_s}"))
    out = tmp_path / "ds"
    res = CliRunner().invoke(app, ["ingest", str(d), "--out", str(out), "-q", "--jobs", "1"])
    assert res.exit_code == 0, res.output + str(res.exception or "")
    got = pd.read_parquet(out / "samples.parquet").sort_values("frame_index").reset_index(drop=True)
    want = pd.read_csv(d / "truth_frames.csv")
    assert len(got) == len(want) and (got.frame_index.values == want.frame_index.values).all()
    assert (got.exposure_t_ns.values - want.exposure_ns.values == 0).all()
    tip_mm = np.linalg.norm(got[["x_m", "y_m", "z_m"]].values - want[["x_m", "y_m", "z_m"]].values, axis=1) * 1000
    assert tip_mm.max() < 0.1
    assert np.abs((got.yaw_deg - want.yaw_deg + 180) % 360 - 180).max() < 0.01
    assert np.abs(got.pitch_deg - want.pitch_deg).max() < 0.01
    sc = got.width.values / cfg.width  # the stored image's pixels (the dataset's size) from the source's
    assert np.abs(got.u_px - ((want.u_px + 0.5) * sc - 0.5)).max() < 0.01
    assert np.abs(got.v_px - ((want.v_px + 0.5) * sc - 0.5)).max() < 0.01
