"""Per-label quality columns and the [quality] thresholds folded into label_ok (docs/quality.md)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from pointdata.dataset.reader import read_samples
from pointdata.dataset.schema import COLUMNS
from pointdata.errors import SessionError
from pointdata.ingest import ingest
from pointdata.labels import label_frames
from pointdata.query import select
from pointdata.session import QualityConfig, load_session
from pointdata.sources import open_recording
from pointdata.sources.base import PoseTrack
from tests.factories import make_session

QUALITY_COLUMNS = ("finger_ang_speed_deg_s", "finger_speed_m_s", "mocap_error_m", "quasi_static")


@pytest.fixture(scope="module")
def sess(tmp_path_factory):
    root = tmp_path_factory.mktemp("q")
    return make_session(root, "q", seconds=3.0, seed=4, dropouts=1, dropout_s=0.3)


def _label(d, **quality):
    s = load_session(d)
    s = replace(s, quality=replace(s.quality, **quality))
    rec = open_recording(s)
    stamps = np.array([f.t_ns for f in rec.frames()], np.int64)
    return s, rec, label_frames(s, rec.pose_track("camera"), rec.pose_track("finger"), stamps)


def test_columns_are_in_the_contract_nullable_and_appended():
    names = list(COLUMNS)
    i = names.index(QUALITY_COLUMNS[0])  # one block, in order (later features append after it)
    assert names[i:i + len(QUALITY_COLUMNS)] == list(QUALITY_COLUMNS)
    assert all(COLUMNS[c][1] for c in QUALITY_COLUMNS)


def test_speeds_match_finite_differences_of_the_labels(sess):
    _, _, lab = _label(sess)
    ok = lab.label_ok
    t = lab.exposure_t_ns / 1e9
    p = np.column_stack([lab.x_m, lab.y_m, lab.z_m])
    i = np.flatnonzero(ok[:-2] & ok[1:-1] & ok[2:]) + 1  # interior frames with both neighbours labelled
    lin = np.linalg.norm(p[i + 1] - p[i - 1], axis=1) / (t[i + 1] - t[i - 1])
    # frame spacing (33 ms) vs the 10 ms central difference: smooth motion, so within 10 %
    assert np.median(np.abs(lab.finger_speed_m_s[i] - lin) / lin) < 0.1
    assert np.nanmax(lab.finger_ang_speed_deg_s) > 20  # the synthetic finger sweeps tens of deg/s
    assert np.isnan(lab.finger_speed_m_s[~ok]).all()  # no pose, no speed


def test_defaults_keep_core_behaviour_and_dropouts_keep_their_reason(sess):
    s, _, lab = _label(sess)
    assert s.quality == QualityConfig()
    dropped = ~lab.label_ok
    assert dropped.any()
    assert all("finger" in iss for iss in lab.label_issue[dropped])
    assert all(iss is None for iss in lab.label_issue[lab.label_ok])
    assert not lab.quasi_static[dropped].any()


def test_thresholds_make_fast_frames_not_ok_with_a_reason(sess):
    _, _, base = _label(sess)
    lim = float(np.nanmedian(base.finger_ang_speed_deg_s))
    _, _, lab = _label(sess, max_angular_speed_deg_s=lim)
    fast = base.label_ok & (base.finger_ang_speed_deg_s > lim)
    assert fast.any() and not lab.label_ok[fast].any()
    assert all(iss.startswith("fast angular_speed") for iss in lab.label_issue[fast])
    assert (lab.label_ok == (base.label_ok & ~fast)).all()


def test_range_and_view_checks(sess):
    _, _, lab = _label(sess, require_in_range=True, require_in_view=True)
    _, _, base = _label(sess)
    bad = base.label_ok & ~(base.in_range & base.in_view)
    assert (lab.label_ok == (base.label_ok & ~bad)).all()
    for i in np.flatnonzero(bad):
        assert "out_of_range" in lab.label_issue[i] or "out_of_view" in lab.label_issue[i]


def test_mocap_error_from_the_source(sess):
    s = load_session(sess)
    rec = open_recording(s)
    fin = rec.pose_track("finger")
    err = np.where(np.arange(len(fin)) % 8 == 0, 0.004, 0.0005)  # frames fall on every 4th sample here
    fin_e = replace(fin, error_m=err)  # PoseTrack.error_m: mean marker error / fit residual, m
    stamps = np.array([f.t_ns for f in rec.frames()], np.int64)
    s2 = replace(s, quality=replace(s.quality, max_mocap_error_m=0.002))
    lab = label_frames(s2, rec.pose_track("camera"), fin_e, stamps)
    ok = np.isfinite(lab.mocap_error_m)
    assert set(np.unique(lab.mocap_error_m[ok])) == {0.0005, 0.004}
    t = lab.exposure_t_ns[ok]
    i = np.searchsorted(fin.t_ns, t)  # on a sample: its error; between two: the larger
    on = fin.t_ns[np.minimum(i, len(fin) - 1)] == t
    assert (lab.mocap_error_m[ok][on] == err[i[on]]).all()
    high = lab.mocap_error_m > 0.002
    assert not lab.label_ok[high].any()
    assert all("mocap_error" in lab.label_issue[i] for i in np.flatnonzero(high & np.isfinite(lab.finger_speed_m_s)))


def test_quality_table_in_session_toml(tmp_path):
    d = make_session(tmp_path, "t", seconds=1.0)
    toml = (d / "session.toml").read_text()
    (d / "session.toml").write_text(toml + "\n[quality]\nmax_speed_m_s = 0.5\nquasi_static_deg_s = 8\n")
    q = load_session(d).quality
    assert q.max_speed_m_s == 0.5 and q.quasi_static_deg_s == 8.0 and q.max_angular_speed_deg_s is None
    (d / "session.toml").write_text(toml + "\n[quality]\nmax_speeed = 1\n")
    with pytest.raises(SessionError, match="quality.max_speeed"):
        load_session(d)


def test_quasi_static_filter_on_a_dataset(tmp_path):
    d = make_session(tmp_path, "qs", seconds=2.0, seed=5)
    toml = (d / "session.toml").read_text()
    (d / "session.toml").write_text(toml + "\n[quality]\nquasi_static_deg_s = 40\nquasi_static_m_s = 1.0\n")
    ingest([d], tmp_path / "ds", progress=False, jobs=1)
    df = read_samples(tmp_path / "ds")
    qs = df[df["quasi_static"]]
    assert 0 < len(qs) < len(df)
    assert (qs["finger_ang_speed_deg_s"] <= 40).all() and qs["label_ok"].all()
    same = select(df, "finger_ang_speed_deg_s <= 40 and finger_speed_m_s <= 1.0 and label_ok")
    assert set(same["sample_id"]) == set(qs["sample_id"])


def test_session_toml_round_trips_quality_and_auto_sync(tmp_path):
    from pointdata.session import session_toml

    d = make_session(tmp_path, "rt", seconds=1.0)
    s = load_session(d)
    s = replace(s, quality=QualityConfig(max_speed_m_s=1.5, require_in_range=True, quasi_static_deg_s=8.0),
                sync=replace(s.sync, latency_auto=True, search_s=(0.0, 0.3)))
    (d / "session.toml").write_text(session_toml(s))
    back = load_session(d)
    assert back.quality == s.quality
    assert back.sync.latency_auto and back.sync.search_s == (0.0, 0.3)
