"""kind = "motive": Motive CSV parsing on every real export, and synthetic takes ingested end to end."""

from __future__ import annotations

import csv
import hashlib
import warnings
from pathlib import Path

import numpy as np
import pytest

from pointdata.errors import SessionError, SourceError
from pointdata.ingest import ingest
from pointdata.session import MotiveSourceConfig, load_session
from pointdata.sources import open_recording, probe
from pointdata.sources.motive import MotiveRecording, read_motive_csv
from tests.source_factories import base_session, compare_to_truth, motive_csv_text, write_motive

DATA = Path(__file__).parent / "data" / "motive"  # permissive copies (PROVENANCE.txt): run without shared/
CMU = DATA / "sample_optitrack_take.csv"
HA_DEFAULT = DATA / "test_default.csv"
HA_MARKERS = "motive_csv_ha5dzs/test_markers_enabled.csv"  # 800 kB: read in place from the shared fixtures


def _raw_rows(path):
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.reader(f))


# ------------------------------------------------------------------------------------------ real exports

def test_copies_are_byte_identical_to_the_fixtures(fixtures_dir):
    prov = (DATA / "PROVENANCE.txt").read_text()
    for f, src in ((CMU, "motive_csv_cmu_hmv"), (HA_DEFAULT, "motive_csv_ha5dzs")):
        digest = hashlib.sha256(f.read_bytes()).hexdigest()
        assert f"sha256: {digest}" in prov
        assert (fixtures_dir / src / f.name).read_bytes() == f.read_bytes()


def test_cmu_format_1_21_rigid_body_markers_and_error():
    path = CMU
    take = read_motive_csv(path)
    assert take.format_version == "1.21" and take.export_rate_hz == 120.0 and take.length_scale == 1.0
    assert take.rigid_bodies == ["Rigid Body 1"]
    assert take.names("Rigid Body Marker") == ["Rigid Body 1_1", "Rigid Body 1_2", "Rigid Body 1_3"]
    assert len(take.markers) == 9 and "Unlabeled:108" in take.markers
    rb = take.rigid_body("Rigid Body 1")
    assert len(rb) == 250 and rb.valid.all()  # the body never drops out in this take
    np.testing.assert_array_equal(rb.t_ns, np.round(np.arange(250) / 120 * 1e9).astype(np.int64))
    rows = _raw_rows(path)
    first = rows[7]  # line 8: frame 0
    assert first[0] == "0"
    # Rotation X,Y,Z,W then Position X,Y,Z then Error Per Marker, metres
    q = np.array([float(v) for v in first[2:6]])
    np.testing.assert_allclose(rb.rotation_xyzw[0], q / np.linalg.norm(q), atol=1e-9)
    np.testing.assert_allclose(rb.position_m[0], [float(v) for v in first[6:9]], atol=1e-12)
    assert rb.error_m is not None and rb.error_m[0] == pytest.approx(float(first[9]))
    assert np.allclose(np.abs(rb.rotation_xyzw[:, 3]), 1.0, atol=1e-3)  # near (0, 0, 0, -1), sign kept
    assert (rb.rotation_xyzw[:, 3] < 0).all()
    # unlabeled markers come and go: empty cells -> NaN
    seen = np.array([np.isfinite(take.marker(m)).all(axis=1).mean() for m in take.markers])
    assert seen.min() < 1.0 and seen.max() == 1.0


def test_ha5dzs_default_export_has_no_assets_and_rounded_time():
    take = read_motive_csv(HA_DEFAULT)
    assert take.format_version == "1.23" and take.export_rate_hz == 360.0 and take.length_scale == 0.001
    assert take.metadata["Capture Start Time"].endswith("DU.") and take.metadata["Take Notes"] == ""
    assert take.columns == [] and take.rigid_bodies == [] and take.markers == []
    assert len(take.t_ns) == 1353 and take.t_ns[-1] == round(1352 / 360 * 1e9)
    # Motive 3 rounds Time to 1 ms: the MoCap clock is Frame / rate, not that column
    dev = np.abs(take.time_s - take.t_ns / 1e9)
    assert 0.0002 < dev.max() <= 0.0005 + 1e-9
    with pytest.raises(SourceError, match=r"rigid body 'finger' not in the take; rigid bodies: none; it has 0 markers"):
        take.rigid_body("finger")


def test_ha5dzs_markers_millimetres_and_dropouts(fixtures_dir):
    path = fixtures_dir / HA_MARKERS
    take = read_motive_csv(path)
    assert len(take.markers) == 18 and take.markers[0] == "Unlabeled 1036" and take.rigid_bodies == []
    assert take.columns[0].id == "1A2A8F984BAAD11EE"  # quoted hex id, unquoted
    rows = _raw_rows(path)
    assert rows[6][:2] == ["Frame", "Time (Seconds)"]
    m = take.marker("Unlabeled 1036")
    np.testing.assert_allclose(m[0], [float(v) / 1000 for v in rows[7][2:5]], rtol=0, atol=1e-12)
    allm = np.stack([take.marker(n) for n in take.markers], axis=1)
    empty = sum(c == "" for r in rows[7:] for c in r[2:]) / sum(len(r) - 2 for r in rows[7:])
    assert np.isnan(allm).mean() == pytest.approx(empty, abs=1e-9) and empty > 0.05


@pytest.mark.parametrize("name", ["motive_csv_cmu_hmv/sample_optitrack_take.csv", "motive_csv_ha5dzs/test_default.csv",
                                  HA_MARKERS])
def test_probe_every_export(fixtures_dir, name):
    rep = probe(fixtures_dir / name).to_dict()
    assert rep["format"].startswith("motive csv (format 1.2")
    take = read_motive_csv(fixtures_dir / name)
    assert rep["message_count"] == len(take.t_ns)
    assert [t["topic"] for t in rep["topics"] if t["message_type"] == "Marker"] == take.markers
    assert rep["details"]["Export Frame Rate"] in ("120.000000", "360.000000")


def test_missing_rigid_body_lists_those_in_the_take(tmp_path):
    cfg = MotiveSourceConfig(csv=str(CMU), video="none.mp4", camera_body="Rigid Body 1", finger_body="Finger")
    with pytest.raises(SourceError, match=r"rigid body 'Finger' not in the take; rigid bodies: 'Rigid Body 1'"):
        MotiveRecording(CMU, cfg, directory=tmp_path)


# ------------------------------------------------------------------------------------------ synthetic

@pytest.fixture(scope="module")
def base(tmp_path_factory):
    return base_session(tmp_path_factory.mktemp("motive"), dropouts=1)


@pytest.mark.parametrize("units, up, rotation, version, frame_times", [
    ("Millimeters", "Y", "Quaternion", "1.23", True),
    ("Meters", "Z", "ZXY", "1.21", True),
    ("Centimeters", "Y", "XYZ", "1.23", False),  # container timestamps of an mp4
])
def test_ingest_matches_truth(base, tmp_path, units, up, rotation, version, frame_times):
    d = write_motive(tmp_path / "take1", base, units=units, up=up, rotation=rotation, version=version,
                     frame_times=frame_times, video="camera.avi" if frame_times else "camera.mp4")
    s = load_session(d)
    assert isinstance(s.source, MotiveSourceConfig) and s.source_path == d / "take.csv"
    ingest([d], tmp_path / "ds", progress=False)
    r = compare_to_truth(tmp_path / "ds", base, "take1")
    assert r["frames"] == len(base.frames) and r["agree"] == 1.0
    assert r["both_ok"] == r["truth_ok"] > 0 and r["ok"] < r["frames"]  # the dropout left frames unlabelled
    assert r["pos_mm"] < 1.0 and r["yaw_deg"] < 0.05 and r["pitch_deg"] < 0.05


def test_tracks_have_nan_dropouts_and_mean_marker_error(base, tmp_path):
    d = write_motive(tmp_path / "t", base)
    rec = open_recording(load_session(d))
    fin = rec.pose_track("finger")
    assert not fin.valid.all() and fin.valid.any()
    assert np.isnan(fin.position_m[~fin.valid]).all()
    np.testing.assert_allclose(fin.error_m[fin.valid], 0.0004, atol=1e-9)  # 0.4 mm written in mm -> metres
    assert np.isnan(fin.error_m[~fin.valid]).all()
    assert rec.frame_count() == len(base.frames)
    frames = rec.frames()
    first = next(frames)  # streamed: a generator, one decoded frame at a time
    assert first.index == 0 and first.decode().shape == (240, 320, 3)


# ------------------------------------------------------------------------------------------ bad input

def _tiny(**kw) -> str:
    p = np.zeros((3, 3))
    q = np.tile([0.0, 0.0, 0.0, 1.0], (3, 1))
    return motive_csv_text({"a": (p, q)}, 3, **kw)


def test_unsupported_rotation_type(tmp_path):
    f = tmp_path / "t.csv"
    f.write_text(_tiny().replace("Rotation Type,Quaternion", "Rotation Type,Axis Angle"))
    with pytest.raises(SourceError, match=r"t.csv \[Rotation Type\]: unsupported Rotation Type 'Axis Angle' "
                                          r"\(supported: Quaternion, XYZ"):
        read_motive_csv(f)


def test_unsupported_length_units(tmp_path):
    f = tmp_path / "t.csv"
    f.write_text(_tiny().replace("Length Units,Millimeters", "Length Units,Inches"))
    with pytest.raises(SourceError, match=r"unsupported Length Units 'Inches' \(supported: Meters"):
        read_motive_csv(f)


def test_not_a_motive_file(tmp_path):
    f = tmp_path / "t.csv"
    f.write_text("a,b,c\n1,2,3\n")
    with pytest.raises(SourceError, match="not a Motive CSV export"):
        read_motive_csv(f)


def test_time_column_far_from_frame_rate_warns(tmp_path):
    f = tmp_path / "t.csv"
    text = _tiny().replace("\n2,0.016667,", "\n2,0.030000,")
    assert text != _tiny()
    f.write_text(text)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        take = read_motive_csv(f)
    assert any("Frame / Export Frame Rate" in str(x.message) for x in w)
    assert take.t_ns[2] == round(2 / 120 * 1e9)


def test_session_keys(tmp_path, base):
    d = write_motive(tmp_path / "k", base)
    toml = (d / "session.toml").read_text()
    assert 'kind = "motive"\ncsv = "take.csv"\nvideo = "camera.avi"\nframe_times = "frames.csv"' in toml
    (d / "session.toml").write_text(toml.replace('camera_body = "CamRig"\n', ""))
    with pytest.raises(SessionError, match=r"\[source.camera_body\]: give either camera_body \(a rigid body of the "
                                           r"take\) or camera_markers \(marker labels\), not neither"):
        load_session(d)
    (d / "session.toml").write_text(toml.replace('camera_body = "CamRig"', 'camera_body = "CamRig"\nimage_topic = "x"'))
    with pytest.raises(SessionError, match=r"\[source.image_topic\]: unknown key"):
        load_session(d)


def _insert_column(text: str, header: list[str], values: str) -> str:
    """Insert a column at index 2 of every header and data row (like a TimeCode column)."""
    lines = text.splitlines()
    out = lines[:2]
    for i, line in enumerate(lines[2:]):
        cells = line.split(",")
        cells.insert(2, header[i] if i < len(header) else values)
        out.append(",".join(cells))
    return "\n".join(out) + "\n"


def test_header_variants_parent_row_and_timecode_column(tmp_path):
    p = np.array([[0.1, 0.2, 0.3]] * 3)
    q = np.tile([0.0, 0.0, 0.6, 0.8], (3, 1))
    base_text = motive_csv_text({"a": (p, q)}, 3, version="1.25")
    lines = base_text.splitlines()
    # Format 1.25 (Motive 3.1+): an extra labelled Parent row after ID
    with_parent = "\n".join(lines[:5] + [",Parent," + ",".join(["-1"] * (lines[4].count(",") - 1))] + lines[5:]) + "\n"
    # a TimeCode column after Time (3rd-party 1.24 exports)
    with_tc = _insert_column(base_text, ["", "", "", "", "TimeCode"], "00:00:01:02")
    for text in (with_parent, with_tc):
        f = tmp_path / "v.csv"
        f.write_text(text)
        take = read_motive_csv(f)
        assert take.rigid_bodies == ["a"]
        rb = take.rigid_body("a")
        np.testing.assert_allclose(rb.position_m, p, atol=1e-12)  # metres, written in mm
        np.testing.assert_allclose(rb.rotation_xyzw, q, atol=1e-9)
        np.testing.assert_allclose(rb.error_m, 0.0004, atol=1e-12)


def test_partly_tracked_body_and_crlf(tmp_path):
    p = np.array([[0.1, 0.2, 0.3], [np.nan] * 3, [0.1, 0.2, 0.4]])
    q = np.array([[0.0, 0.0, 0.0, -1.0], [np.nan] * 4, [0.0, 0.0, 0.0, -1.0]])
    f = tmp_path / "crlf.csv"
    f.write_bytes(motive_csv_text({"a": (p, q)}, 3).replace("\n", "\r\n").encode())
    rb = read_motive_csv(f).rigid_body("a")
    assert rb.valid.tolist() == [True, False, True]
    assert (rb.rotation_xyzw[rb.valid, 3] == -1.0).all()  # W < 0 kept: no re-signing


def test_truncated_export_reads_up_to_the_damage(tmp_path):
    p = np.tile([[0.1, 0.2, 0.3]], (5, 1))
    q = np.tile([0.0, 0.0, 0.0, 1.0], (5, 1))
    text = motive_csv_text({"a": (p, q)}, 5)
    f = tmp_path / "cut.csv"
    f.write_text(text[: text.rindex("\n4,") + 12])  # stop inside the last row
    with pytest.warns(UserWarning, match=r"cut.csv: truncated: the last row \(line 12\) is incomplete .* read 4 frames"):
        take = read_motive_csv(f)
    assert len(take.t_ns) == 4 and take.rigid_body("a").valid.all()
    f.write_text(text)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a complete file: no warning
        assert len(read_motive_csv(f).t_ns) == 5


def test_capture_start_time_with_localised_am_pm():
    from datetime import datetime

    from pointdata.sources.motive import parse_capture_start

    assert read_motive_csv(CMU).capture_start == datetime(2016, 1, 5, 15, 49, 50, 755000)
    assert read_motive_csv(HA_DEFAULT).capture_start == datetime(2023, 11, 28, 22, 27, 58, 765000)  # "DU." = p.m.
    assert parse_capture_start("2023-11-28 12.01.02.003 下午") == datetime(2023, 11, 28, 12, 1, 2, 3000)
    assert parse_capture_start("2023-11-28 12.01.02.003 AM") == datetime(2023, 11, 28, 0, 1, 2, 3000)
    assert parse_capture_start("2023-11-28 10.00.00.000 xyz") is None  # unknown token: no guess
    assert parse_capture_start("") is None


def test_markers_only_take_fits_clusters(base, tmp_path):
    """Motive 3 exports no rigid bodies by default: fit the labelled markers instead."""
    d = write_motive(tmp_path / "mk", base, as_markers=True)
    s = load_session(d)
    assert s.source.camera_body is None and s.source.camera_markers == ("CamRig:Marker1", "CamRig:Marker2",
                                                                         "CamRig:Marker3", "CamRig:Marker4")
    rec = open_recording(s)
    assert rec.take.rigid_bodies == ["Spare"]
    fin = rec.pose_track("finger")
    assert not fin.valid.all() and np.nanmax(fin.error_m) < 1e-5  # 6-decimal mm: ~micrometre residual
    ingest([d], tmp_path / "ds", progress=False)
    r = compare_to_truth(tmp_path / "ds", base, "mk")
    assert r["agree"] == 1.0 and r["both_ok"] == r["truth_ok"] > 0
    assert r["pos_mm"] < 1.0 and r["yaw_deg"] < 0.05 and r["pitch_deg"] < 0.05


def test_reading_only_the_needed_assets():
    full = read_motive_csv(CMU)
    part = read_motive_csv(CMU, assets=["Rigid Body 1"])
    assert part.values.shape == (250, 2 + 8) and full.values.shape == (250, 49)
    assert part.rigid_bodies == full.rigid_bodies and part.markers == full.markers  # the header is all there
    np.testing.assert_array_equal(part.rigid_body("Rigid Body 1").position_m, full.rigid_body("Rigid Body 1").position_m)
    with pytest.raises(SourceError, match="marker 'Unlabeled:108' was not loaded"):
        part.marker("Unlabeled:108")


def test_marker_fit_agrees_with_motives_own_rigid_body_solve():
    """Real data: the 3 labelled markers of 'Rigid Body 1', fitted as a cluster, move with Motive's solve."""
    from scipy.spatial.transform import Rotation

    take = read_motive_csv(CMU)
    markers = tuple(m for m in take.markers if m.startswith("Rigid Body 1:"))
    assert markers == ("Rigid Body 1:Marker1", "Rigid Body 1:Marker2", "Rigid Body 1:Marker3")
    fit, rb = take.cluster(markers, None, "rb"), take.rigid_body("Rigid Body 1")
    assert fit.valid.all() and np.nanmax(fit.error_m) < 0.0001  # residual < 0.1 mm
    # the two body frames differ by one constant transform
    r_rb, r_fit = Rotation.from_quat(rb.rotation_xyzw), Rotation.from_quat(fit.rotation_xyzw)
    rel = r_rb.inv() * r_fit
    assert np.degrees((rel * rel[0].inv()).magnitude()).max() < 0.05
    off = r_rb.inv().apply(fit.position_m - rb.position_m)
    assert np.abs(off - off[0]).max() < 0.0001


def test_probe_gives_the_capture_rate_and_each_bodys_tracked_share(fixtures_dir, tmp_path):
    """Issue 10: the rate is the take's (e.g. 240 Hz), not (tracked frames - 1) / tracked span."""
    from typer.testing import CliRunner

    from pointdata.cli import app

    path = fixtures_dir / HA_MARKERS
    take = read_motive_csv(path)
    rep = probe(path).to_dict()
    shares = {t["topic"]: t["tracked_share"] for t in rep["topics"]}
    assert all(t["rate_hz"] == take.export_rate_hz for t in rep["topics"])
    for t in rep["topics"]:
        assert t["tracked_share"] == pytest.approx(t["count"] / len(take.t_ns))
    assert min(shares.values()) < 0.9  # some markers are lost part of the take
    out = CliRunner().invoke(app, ["probe", str(path)]).output
    name = min(shares, key=shares.get)
    line = next(x for x in out.splitlines() if x.startswith(name + " "))
    assert f"{take.export_rate_hz:.2f} Hz" in line and f"{shares[name] * 100:.1f} %" in line
