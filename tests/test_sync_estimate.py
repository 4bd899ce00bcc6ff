"""latency_s / clock_offset_s / clock_drift_ppm = "auto": estimated from image change at the projected arm."""

from __future__ import annotations

import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pointdata.dataset.reader import read_samples
from pointdata.dataset.schema import DatasetInfo
from pointdata.errors import SessionError, SyncError
from pointdata.ingest import ingest
from pointdata.session import load_session
from pointdata.sources import open_recording
from pointdata.sources.base import PoseTrack
from pointdata.sync import SyncEstimate, estimate_shift, resolve_sync
from pointdata.synth.compare import compare_to_truth
from tests.factories import make_session


def _auto(d: Path, **keys: str) -> Path:
    toml = (d / "session.toml").read_text()
    for k, v in keys.items():
        if re.search(rf"(?m)^{k} = ", toml):
            toml = re.sub(rf"(?m)^{k} = .*$", f"{k} = {v}", toml)
        else:
            toml = toml.replace("max_gap_s =", f"{k} = {v}\nmax_gap_s =")
    (d / "session.toml").write_text(toml)
    return d


@pytest.mark.parametrize("seed,latency", [(0, 0.0), (1, 0.15), (2, 0.062)])
def test_auto_latency_lands_within_5ms_and_labels_within_3mm_half_degree(tmp_path, seed, latency):
    d = _auto(make_session(tmp_path, f"s{seed}", seconds=6.0, seed=seed, latency_s=latency), latency_s='"auto"')
    from typer.testing import CliRunner

    from pointdata.cli import app

    res = CliRunner().invoke(app, ["ingest", str(d), "--out", str(tmp_path / "ds"), "-q", "--jobs", "1", "--sync-report"])
    assert res.exit_code == 0, res.output
    assert f"s{seed}: latency_s" in res.output and "(estimated)" in res.output and "= latency + offset" in res.output
    info = DatasetInfo.load(tmp_path / "ds").sessions[f"s{seed}"]
    est = info["sync_estimate"]
    assert abs(est["shift_s"] - latency) < 0.005, est
    err = compare_to_truth(read_samples(tmp_path / "ds"), d, f"s{seed}")
    assert err.pos_max_mm < 3.0 and err.dir_max_deg < 0.5, err
    assert info["sync_estimate"]["window_ns"][1] > info["sync_estimate"]["window_ns"][0]
    assert info["sync"]["latency_s"] == pytest.approx(est["shift_s"]) and info["sync"]["estimated"]
    ev = pd.read_parquet(tmp_path / "ds" / "sync" / f"s{seed}.parquet")
    assert list(ev.columns) == ["t_ns", "image_motion", "mocap_speed"] and len(ev) > 100
    assert ev[["image_motion", "mocap_speed"]].corr().iloc[0, 1] > 0.2  # the evidence shows the relation


def test_clock_offset_auto_with_known_latency(tmp_path):
    d = make_session(tmp_path, "off", seconds=6.0, seed=5, latency_s=0.03, clock_offset_s=0.2)
    _auto(d, clock_offset_s='"auto"')
    rep = ingest([d], tmp_path / "ds", progress=False, jobs=1)
    sync = rep.sessions[0].sync
    assert sync["latency_s"] == 0.03
    assert abs(sync["clock_offset_s"] - 0.2) < 0.005


def test_too_little_motion_is_a_clear_error_not_a_guess(tmp_path):
    d = _auto(make_session(tmp_path, "still", seconds=3.0, seed=0), latency_s='"auto"')
    s = load_session(d)
    rec = open_recording(s)
    cam = rec.pose_track("camera")
    fin = rec.pose_track("finger")
    k = len(fin) // 2  # the finger frozen at one pose for the whole take
    still = PoseTrack(fin.name, fin.t_ns, np.repeat(fin.position_m[k:k + 1], len(fin), 0),
                      np.repeat(fin.rotation_xyzw[k:k + 1], len(fin), 0))
    cam_still = PoseTrack(cam.name, cam.t_ns, np.repeat(cam.position_m[k:k + 1], len(cam), 0),
                          np.repeat(cam.rotation_xyzw[k:k + 1], len(cam), 0))
    with pytest.raises(SyncError) as err:
        estimate_shift(s, cam_still, still, rec.frames)
    msg = str(err.value)
    assert "too little finger motion" in msg and "latency_s" in msg and "session.toml" in msg


def test_resolve_sync_splits_the_sum_as_documented(tmp_path):
    d = make_session(tmp_path, "r", seconds=1.0)
    base = load_session(d).sync
    est = SyncEstimate(0.1, 0.0, 0, 0.2, 0.2, 0.3, 0.001, (0, 1), 10, (0.0, 0.5))
    only_lat = resolve_sync(replace(base, latency_auto=True, clock_offset_s=0.02), est)
    assert only_lat.latency_s == pytest.approx(0.08) and only_lat.clock_offset_s == 0.02
    only_off = resolve_sync(replace(base, clock_offset_auto=True, latency_s=0.03), est)
    assert only_off.clock_offset_s == pytest.approx(0.07) and only_off.latency_s == 0.03
    both = resolve_sync(replace(base, latency_auto=True, clock_offset_auto=True), est)
    assert (both.latency_s, both.clock_offset_s) == (0.0, 0.1)
    assert not both.needs_estimate and both.estimated


def test_unresolved_auto_is_never_used_silently(tmp_path):
    d = _auto(make_session(tmp_path, "u", seconds=1.0), latency_s='"auto"')
    s = load_session(d)
    assert s.sync.latency_auto and s.sync.needs_estimate
    with pytest.raises(SyncError):
        s.sync.exposure_ns(np.array([0, 1], np.int64))


@pytest.mark.parametrize("value,words", [('"fast"', 'number of seconds or "auto"'), ("nan", "finite")])
def test_bad_sync_values_name_the_key(tmp_path, value, words):
    d = _auto(make_session(tmp_path, "b", seconds=1.0), latency_s=value)
    with pytest.raises(SessionError) as err:
        load_session(d)
    assert "[sync.latency_s]" in str(err.value) and words in str(err.value)


def test_drift_auto_requires_a_shift_to_estimate(tmp_path):
    d = _auto(make_session(tmp_path, "dr", seconds=1.0), clock_drift_ppm='"auto"')
    with pytest.raises(SessionError, match="sync.clock_drift_ppm"):
        load_session(d)


def test_explicit_drift_follows_the_documented_formula(tmp_path):
    d = _auto(make_session(tmp_path, "x", seconds=1.0), clock_drift_ppm="1000.0")
    s = load_session(d).sync
    s = replace(s, latency_s=0.01, clock_offset_s=0.0, drift_ref_ns=1_000_000_000)
    t = s.exposure_ns(np.array([1_000_000_000, 11_000_000_000], np.int64))
    # t = stamp - latency - offset - ppm * 1e-6 * (stamp - ref): 10 s at 1000 ppm = 10 ms
    assert list(t) == [990_000_000, 11_000_000_000 - 10_000_000 - 10_000_000]


def test_drift_is_estimated_and_applied(tmp_path):
    # 10 s at 4000 ppm: the camera clock gains 40 ms over the take (docs/sync.md has a table)
    d = make_session(tmp_path, "drift", seconds=10.0, seed=1, latency_s=0.05, drift_ppm=4000.0)
    _auto(d, latency_s='"auto"', clock_drift_ppm='"auto"')
    rep = ingest([d], tmp_path / "ds", progress=False, jobs=1)
    est = rep.sessions[0].sync_estimate
    assert est["drift_applied"] and est["drift_ppm"] == pytest.approx(4000.0, rel=0.4)
    assert abs(est["shift_s"] - 0.05) < 0.010
    assert rep.sessions[0].sync["clock_drift_ppm"] == pytest.approx(est["drift_ppm"])
    assert "clock drift" in rep.sync_report() and "applied" in rep.sync_report()
    # without clock_drift_ppm = "auto" one shift does not fit the take (40 ms apart at its ends): refused,
    # and the refusal names the drift and the setting (issue 12: never a constant shift that is wrong somewhere)
    _auto(d, clock_drift_ppm="0.0")
    s = load_session(d)
    rec = open_recording(s)
    with pytest.raises(SyncError, match=r'drifts \(\+\d+ \+- \d+ ppm over the take\): set clock_drift_ppm = "auto"'):
        estimate_shift(s, rec.pose_track("camera"), rec.pose_track("finger"), rec.frames)


def test_the_methods_are_tried_in_turn_and_the_third_only_where_the_first_two_refused(tmp_path, monkeypatch):
    # pointdata.sync.METHOD: "hand", then "arm", then "hand-connected" (issue 12's twenty-third round); an estimate that
    # a method gives ends the chain, so a take the hand or the arm method estimates is estimated exactly as before
    from pointdata.sync import METHOD
    from pointdata.sync import estimate as E

    assert METHOD.split(",") == ["hand", "arm", "hand-connected"]
    d = _auto(make_session(tmp_path, "s", seconds=6.0, seed=2, latency_s=0.06), latency_s='"auto"')
    s = load_session(d)
    rec = open_recording(s)
    tried: list[str] = []

    def fake(take, name, window_s, refuse=()):
        tried.append(name)
        if name in refuse:
            raise take.refuse(f"{name} refused")
        return name, None

    for refuse, used in [((), "hand"), (("hand",), "arm"), (("hand", "arm"), "hand-connected")]:
        tried.clear()
        monkeypatch.setattr(E, "_estimate_with", lambda t, n, w, r=refuse: fake(t, n, w, r))
        assert E.estimate_shift(s, rec.pose_track("camera"), rec.pose_track("finger"), rec.frames)[0] == used
        assert tried == METHOD.split(",")[:len(refuse) + 1]
    tried.clear()
    monkeypatch.setattr(E, "_estimate_with", lambda t, n, w: fake(t, n, w, ("hand", "arm", "hand-connected")))
    with pytest.raises(SyncError) as err:
        E.estimate_shift(s, rec.pose_track("camera"), rec.pose_track("finger"), rec.frames)
    assert "hand refused; arm refused; hand-connected refused" in str(err.value)


def test_hand_connected_estimates_a_synthetic_take_as_the_hand_method_does(tmp_path):
    # one arm and nothing else moving: every part of the change touches the hand's line, and the third method reads
    # the same shift as the first
    d = _auto(make_session(tmp_path, "s", seconds=6.0, seed=2, latency_s=0.062), latency_s='"auto"')
    s = load_session(d)
    rec = open_recording(s)
    args = (s, rec.pose_track("camera"), rec.pose_track("finger"), rec.frames)
    hand, _ = estimate_shift(*args, method="hand")
    conn, _ = estimate_shift(*args, method="hand-connected")
    assert hand.method == "hand" and conn.method == "hand-connected"
    assert abs(conn.shift_s - 0.062) < 0.005 and abs(conn.shift_s - hand.shift_s) < 0.002, (hand.shift_s, conn.shift_s)
