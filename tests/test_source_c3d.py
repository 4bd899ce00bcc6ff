"""kind = "c3d": every real C3D fixture parsed, the Kabsch fit, and synthetic marker takes end to end."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pointdata.errors import SessionError, SourceError
from pointdata.ingest import ingest
from pointdata.session import C3dSourceConfig, load_session
from pointdata.sources import open_recording, probe
from pointdata.sources.c3d import read_c3d, rigid_fit
from tests.source_factories import CLUSTER_M, base_session, compare_to_truth, write_c3d

C3D = "c3d_ezc3d_testfiles"


# ------------------------------------------------------------------------------------------ real files

@pytest.mark.parametrize("name, points, frames, rate, maker", [
    ("Vicon.c3d", 51, 580, 100.0, "Vicon Nexus"),
    ("Qualisys.c3d", 55, 340, 200.0, "Qualisys Track Manager"),
    ("BTS.c3d", 22, 675, 100.0, ""),
    ("C3DRotationExample.c3d", 0, 340, 85.0, "THEIA3D"),
])
def test_every_fixture_parses(fixtures_dir, name, points, frames, rate, maker):
    take = read_c3d(fixtures_dir / C3D / name)
    assert len(take.labels) == points and take.n_frames == frames and take.rate_hz == rate
    assert take.manufacturer == maker and take.length_scale == 0.001  # all in mm
    assert take.t_ns[0] == 0 and take.t_ns[-1] == round((frames - 1) / rate * 1e9)
    rep = probe(fixtures_dir / C3D / name).to_dict()
    assert rep["message_count"] == frames and rep["format"].startswith("c3d")


def test_qualisys_clock_starts_at_zero_despite_first_frame(fixtures_dir):
    take = read_c3d(fixtures_dir / C3D / "Qualisys.c3d")
    assert take.first_frame == 704 and take.t_ns[0] == 0
    assert np.isfinite(take.points).all()  # no gaps in this file
    assert 0.05 < np.nanmedian(np.abs(take.points)) < 3.0  # metres, not millimetres


def test_bts_heavy_dropout_is_nan(fixtures_dir):
    take = read_c3d(fixtures_dir / C3D / "BTS.c3d")
    assert "r should" in take.labels
    frac = np.isnan(take.points[..., 0]).mean()
    assert 0.3 < frac < 0.6
    assert np.isnan(take.residuals[np.isnan(take.points[..., 0])]).all()


def test_vicon_box_markers_fit_as_a_rigid_body(fixtures_dir):
    take = read_c3d(fixtures_dir / C3D / "Vicon.c3d")
    box = tuple(lab for lab in take.labels if lab.startswith("boite:"))
    assert len(box) == 8
    tr = take.cluster(box, None, "box")
    assert tr.valid.mean() > 0.95
    # the box is rigid: the fit residual (the quality column) is sub-millimetre
    assert np.nanmedian(tr.error_m) < 0.001 and np.nanmax(tr.error_m) < 0.003
    # body markers of a person are not a rigid body: the residual says so
    person = tuple(lab for lab in take.labels if lab.startswith("Daphnee:"))[:6]
    assert np.nanmedian(take.cluster(person, None, "p").error_m) > 5 * np.nanmedian(tr.error_m)


def test_theia_rotation_group_rigid_bodies(fixtures_dir):
    take = read_c3d(fixtures_dir / C3D / "C3DRotationExample.c3d")
    assert len(take.rotation_labels) == 21 and take.rotation_labels[1] == "pelvis_4X4"
    pelvis = take.rigid_body("pelvis")  # the _4X4 suffix is optional
    assert pelvis.name == "pelvis_4X4" and 0.95 < pelvis.valid.mean() < 1.0
    np.testing.assert_allclose(np.linalg.norm(pelvis.rotation_xyzw[pelvis.valid], axis=1), 1.0, atol=1e-9)
    i = int(np.flatnonzero(pelvis.valid)[0])
    m = take.rotations[i, 1]
    np.testing.assert_allclose(pelvis.position_m[i], m[:3, 3], atol=1e-12)
    np.testing.assert_allclose(Rotation.from_quat(pelvis.rotation_xyzw[i]).as_matrix(), m[:3, :3], atol=1e-5)
    assert 0.5 < pelvis.position_m[i, 2] < 1.5  # pelvis height in metres (file: mm)


def test_missing_names_list_what_exists(fixtures_dir):
    vicon = read_c3d(fixtures_dir / C3D / "Vicon.c3d")
    with pytest.raises(SourceError, match=r"rigid body 'pelvis' not in the C3D ROTATION group; rigid bodies: none"):
        vicon.rigid_body("pelvis")
    with pytest.raises(SourceError, match=r"marker 'nose' not in the C3D file; markers: 'boite:gauche_ext'"):
        vicon.marker("nose")
    theia = read_c3d(fixtures_dir / C3D / "C3DRotationExample.c3d")
    with pytest.raises(SourceError, match=r"rigid bodies: 'worldbody_4X4', 'pelvis_4X4'"):
        theia.rigid_body("finger")


# ------------------------------------------------------------------------------------------ the fit

def test_rigid_fit_recovers_poses_and_residual():
    rng = np.random.default_rng(3)
    ref = rng.normal(0, 0.05, (5, 3))
    rot = Rotation.random(20, random_state=rng)
    t = rng.normal(0, 1, (20, 3))
    obs = np.einsum("nij,kj->nki", rot.as_matrix(), ref) + t[:, None, :]
    pos, quat, rms = rigid_fit(ref, obs)
    np.testing.assert_allclose(pos, t, atol=1e-12)
    assert (Rotation.from_quat(quat) * rot.inv()).magnitude().max() < 1e-9
    assert rms.max() < 1e-12
    noisy = obs + rng.normal(0, 0.001, obs.shape)
    _, _, rms = rigid_fit(ref, noisy)
    assert 0.0005 < np.median(rms) < 0.0015  # about the 1 mm noise


def test_rigid_fit_untracked_when_too_few_or_collinear():
    ref = np.array([[0, 0, 0], [0.1, 0, 0], [0.2, 0, 0], [0, 0.1, 0]], float)
    obs = np.tile(ref, (3, 1, 1))
    obs[0, [1, 2]] = np.nan  # 2 seen
    obs[1, 3] = np.nan  # 3 seen, collinear
    pos, quat, rms = rigid_fit(ref, obs)
    assert np.isnan(pos[:2]).all() and np.isnan(quat[:2]).all() and np.isnan(rms[:2]).all()
    np.testing.assert_allclose(pos[2], 0, atol=1e-12)


# ------------------------------------------------------------------------------------------ synthetic

@pytest.fixture(scope="module")
def base(tmp_path_factory):
    return base_session(tmp_path_factory.mktemp("c3d"), dropouts=1)


def test_ingest_marker_clusters_matches_truth(base, tmp_path):
    d = write_c3d(tmp_path / "c1", base)
    s = load_session(d)
    assert isinstance(s.source, C3dSourceConfig) and s.source.camera_marker_positions_m is not None
    rec = open_recording(s)
    fin = rec.pose_track("finger")
    assert fin.valid[5:9].all()  # one finger marker occluded there: fitted from the other 3
    assert np.nanmax(fin.error_m) < 1e-6  # exact markers (float32 in the file): ~zero residual
    ingest([d], tmp_path / "ds", progress=False)
    r = compare_to_truth(tmp_path / "ds", base, "c1")
    assert r["agree"] == 1.0 and r["both_ok"] == r["truth_ok"] > 0
    assert r["pos_mm"] < 1.0 and r["yaw_deg"] < 0.05 and r["pitch_deg"] < 0.05


def test_default_cluster_frame_is_centroid_with_world_axes(base, tmp_path):
    d = write_c3d(tmp_path / "c2", base, give_positions=False)
    cam = open_recording(load_session(d)).pose_track("camera")
    # the fitted frame differs from the rig's body frame by one constant transform: centroid, world axes at frame 0
    r_true = Rotation.from_quat(base.camera_q)
    r_fit = Rotation.from_quat(cam.rotation_xyzw)
    assert (r_fit[0]).magnitude() < 1e-6  # identity in the first fully seen frame
    rel = r_true.inv() * r_fit
    assert (rel * rel[0].inv()).magnitude().max() < 1e-5
    centroid = r_true.apply(CLUSTER_M.mean(axis=0)) + base.camera_p
    assert np.abs(cam.position_m - centroid).max() < 1e-6


@pytest.mark.parametrize("edit, item, words", [
    ('camera_markers = ["cam:M1", "cam:M2", "cam:M3", "cam:M4"]', "source.camera_body", "give either camera_body"),
    ('camera_markers = ["cam:M1", "cam:M2", "cam:M3", "cam:M4"]\ncamera_body = "x"', "source.camera_body", "not both"),
    ('camera_markers = ["cam:M1", "cam:M2", "cam:M3", "cam:M4"]\ncamera_markers_x = 1', "source.camera_markers_x",
     "unknown key"),
])
def test_session_errors(base, tmp_path, edit, item, words):
    d = write_c3d(tmp_path / "c3", base)
    toml = (d / "session.toml").read_text()
    old = 'camera_markers = ["cam:M1", "cam:M2", "cam:M3", "cam:M4"]'
    assert old in toml
    new = edit.replace(old, "") if "give either" in words else edit
    (d / "session.toml").write_text(toml.replace(old, new))
    with pytest.raises(SessionError) as err:
        load_session(d)
    assert f"[{item}]" in str(err.value) and words in str(err.value)


def test_session_too_few_markers_and_position_count(base, tmp_path):
    d = write_c3d(tmp_path / "c4", base)
    toml = (d / "session.toml").read_text()
    (d / "session.toml").write_text(toml.replace('"cam:M1", "cam:M2", "cam:M3", "cam:M4"', '"cam:M1", "cam:M2"'))
    with pytest.raises(SessionError, match=r"\[source.camera_markers\]: a rigid fit needs at least 3 markers"):
        load_session(d)
    (d / "session.toml").write_text(toml.replace('"cam:M1", "cam:M2", "cam:M3", "cam:M4"', '"cam:M1", "cam:M2", "cam:M3"'))
    with pytest.raises(SessionError, match=r"\[source.camera_marker_positions_m\]: expected 3 points"):
        load_session(d)
