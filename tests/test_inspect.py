"""pointdata inspect: the saved .rrd is read back with Rerun's own reader (rerun.chunk.RrdReader).

Nothing here starts a viewer or a server: the viewer commands are checked as argument lists.
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
from rerun.chunk import RrdReader
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

from pointdata.cli import app
from pointdata.errors import PointdataError
from pointdata.geometry import direction_from_yaw_pitch, floor_target
from pointdata.inspect import FrameSelection, InspectResult, inspect_dataset, inspect_session, save_rrd, viewer_command
from pointdata.session import load_session
from pointdata.sources import open_recording
from pointdata.sync import interpolate
from tests.factories import make_dataset



class Rrd:
    """Every chunk of an .rrd's first recording, grouped by entity: rows as python values."""

    def __init__(self, path: Path):
        reader = RrdReader(path)
        self.recordings = reader.recordings()
        self.blueprints = reader.blueprints()
        self.rows: dict[tuple[str, bool], list[dict]] = defaultdict(list)
        for chunk in reader.stream():
            d = chunk.to_record_batch().to_pydict()
            n = chunk.num_rows
            for i in range(n):
                self.rows[(chunk.entity_path, chunk.is_static)].append({k: v[i] for k, v in d.items()})
        for rows in self.rows.values():  # chunks may arrive in any order
            if rows and "frame" in rows[0]:
                rows.sort(key=lambda r: r["frame"])

    def entities(self) -> set[str]:
        return {e for e, _ in self.rows}

    def temporal(self, entity: str) -> list[dict]:
        return self.rows[(entity, False)]

    def static(self, entity: str) -> dict:
        merged: dict = {}
        for r in self.rows[(entity, True)]:
            merged.update({k: v for k, v in r.items() if v is not None})
        return merged

    def prop(self, name: str) -> dict:
        return {k: v[0] if isinstance(v, list) and len(v) == 1 else v
                for k, v in self.static(f"/__properties/{name}").items() if k != "rerun.controls.RowId"}


def _view_chunks(path: Path):
    """The blueprint's view chunks, each as python values (column name -> values)."""
    reader = RrdReader(path)
    (bp,) = reader.blueprints()
    for chunk in reader.stream(store=bp):
        d = chunk.to_record_batch().to_pydict()
        if "ViewBlueprint:class_identifier" in d:
            yield d


def views(path: Path) -> dict[str, str]:
    """The blueprint's views: space origin -> view class ("2D", "3D", "TimeSeries")."""
    return {d["ViewBlueprint:space_origin"][0][0]: d["ViewBlueprint:class_identifier"][0][0] for d in _view_chunks(path)}


def view_names(path: Path) -> dict[str, str]:
    """The blueprint's views: space origin -> the view's title."""
    return {d["ViewBlueprint:space_origin"][0][0]: (d.get("ViewBlueprint:display_name") or [[None]])[0][0]
            for d in _view_chunks(path)}


def blueprint_rows(path: Path) -> list[dict]:
    """Every blueprint row as python values (column name -> value)."""
    reader = RrdReader(path)
    (bp,) = reader.blueprints()
    rows = []
    for chunk in reader.stream(store=bp):
        d = chunk.to_record_batch().to_pydict()
        rows += [{k: v[i] for k, v in d.items()} for i in range(chunk.num_rows)]
    return rows


@pytest.fixture(scope="module")
def ds(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("inspect")
    return make_dataset(root, {"s-a": {"participant": "P01", "dropouts": 1, "tags": ("sunlight",)},
                               "s-b": {"participant": "P02", "seed": 1}})


@pytest.fixture(scope="module")
def rrd_a(ds, tmp_path_factory) -> tuple[Rrd, InspectResult, pd.DataFrame]:
    out = tmp_path_factory.mktemp("rrd") / "a.rrd"
    res = inspect_dataset(ds, session="s-a", out=out, floor_height_m=1.2)
    samples = pd.read_parquet(ds / "samples.parquet")
    return Rrd(out), res, samples[samples["session"] == "s-a"].sort_values("frame_index").reset_index(drop=True)


def test_entities_timelines_and_row_counts(rrd_a):
    rrd, res, s = rrd_a
    n = len(s)
    assert res.frames == {"s-a": n} and res.rrd.stat().st_size > 0
    assert len(rrd.recordings) == 1 and rrd.recordings[0].application_id == "pointdata"
    assert len(rrd.blueprints) == 1
    for e in ("/world/camera/image", "/world/camera/image/fingertip", "/world/camera/image/pointing_ray",
              "/world/camera/image/label_ok", "/world/pointing/fingertip", "/world/pointing/arrow",
              "/world/pointing/floor_target", "/world/camera/image/floor_target"):
        rows = rrd.temporal(e)
        assert len(rows) == n, e
        assert [r["frame"] for r in rows] == s["frame_index"].tolist(), e
        assert [r["camera_time"].value for r in rows] == s["t_ns"].tolist(), e
    assert "/world/pointing/trajectory" in rrd.entities()
    assert "/world/mocap/finger_body" not in rrd.entities()  # no world frame in a dataset
    assert "/world/camera/image/arm_mask" in rrd.entities()  # its annotation context, static
    assert not rrd.temporal("/world/camera/image/arm_mask")  # but no masks were set
    # one plot per series (its title names it, no legend), grouped in tabs
    want = {"world/camera/image": "2D", "world": "3D"}
    want.update({f"plot/{e}": "TimeSeries" for e in ("angles/yaw_deg", "angles/pitch_deg", "distance/distance_m",
                                                      "quality/gap_s", "quality/label_ok")})
    if "finger_speed_m_s" in s:  # label quality columns, where ingest writes them
        want.update({"plot/speed/finger_speed_m_s": "TimeSeries",
                     "plot/angular_speed/finger_ang_speed_deg_s": "TimeSeries"})
        speed = rrd.temporal("/plot/speed/finger_speed_m_s")
        assert len(speed) == s["finger_speed_m_s"].notna().sum() and speed
    if "quasi_static" in s:
        want["plot/quality/quasi_static"] = "TimeSeries"
    assert views(res.rrd) == want


def test_images_are_the_stored_jpeg_bytes(rrd_a, ds):
    rrd, res, s = rrd_a
    rows = rrd.temporal("/world/camera/image")
    for r, rel in zip(rows, s["image"]):
        assert bytes(r["EncodedImage:blob"][0]) == (ds / rel).read_bytes()
        assert r["EncodedImage:media_type"] == ["image/jpeg"]
    assert res.image_bytes == sum((ds / rel).stat().st_size for rel in s["image"])


def test_pinhole_is_the_stored_intrinsics_in_the_optical_frame(rrd_a):
    rrd, _, s = rrd_a
    pin = rrd.static("/world/camera/image")
    K = np.array(pin["Pinhole:image_from_camera"][0]).reshape(3, 3).T  # arrow stores column-major
    r = s.iloc[0]
    np.testing.assert_allclose(K, [[r.fx, 0, r.cx], [0, r.fy, r.cy], [0, 0, 1]], rtol=1e-6)
    assert pin["Pinhole:resolution"][0] == [r.width, r.height]
    # world = O_c; world/camera maps optical (x right, y down, z fwd) into it: z_opt -> x_c, x_opt -> -y_c
    m = np.array(rrd.static("/world/camera")["Transform3D:mat3x3"][0]).reshape(3, 3).T
    np.testing.assert_allclose(m @ [0, 0, 1], [1, 0, 0], atol=1e-7)
    np.testing.assert_allclose(m @ [1, 0, 0], [0, -1, 0], atol=1e-7)
    np.testing.assert_allclose(m @ [0, 1, 0], [0, 0, -1], atol=1e-7)


def test_convention_2d_fingertip_is_the_projection_of_the_stored_label(rrd_a):
    rrd, _, s = rrd_a
    rows = rrd.temporal("/world/camera/image/fingertip")
    ok = s["label_ok"].to_numpy(bool)
    assert (~ok).sum() > 0  # the dropout leaves unlabelled frames: they must be drawn empty
    for r, (_, row) in zip(rows, s.iterrows()):
        if not row.label_ok:
            assert r["Points2D:positions"] == []
            continue
        (uv,) = r["Points2D:positions"]
        # the stored projection, and our own: optical = (-y, -z, x) of O_c, then the pinhole
        np.testing.assert_allclose(uv, [row.u_px, row.v_px], atol=1e-3)
        own = [row.fx * -row.y_m / row.x_m + row.cx, row.fy * -row.z_m / row.x_m + row.cy]
        np.testing.assert_allclose(uv, own, atol=1e-3)


def test_3d_fingertip_arrow_and_floor_target(rrd_a):
    rrd, _, s = rrd_a
    tips = rrd.temporal("/world/pointing/fingertip")
    arrows = rrd.temporal("/world/pointing/arrow")
    floor = rrd.temporal("/world/pointing/floor_target")
    for t, a, g, (_, row) in zip(tips, arrows, floor, s.iterrows()):
        if not row.label_ok:
            assert t["Points3D:positions"] == [] and a["Arrows3D:vectors"] == []
            continue
        p = np.array([row.x_m, row.y_m, row.z_m])
        np.testing.assert_allclose(t["Points3D:positions"][0], p, atol=1e-5)
        np.testing.assert_allclose(a["Arrows3D:origins"][0], p, atol=1e-5)
        v = np.array(a["Arrows3D:vectors"][0])
        np.testing.assert_allclose(v / np.linalg.norm(v), direction_from_yaw_pitch(row.yaw_deg, row.pitch_deg),
                                   atol=1e-5)
        want = floor_target(p, row.yaw_deg, row.pitch_deg, 1.2)
        if np.isfinite(want).all():
            np.testing.assert_allclose(g["Points3D:positions"][0], want, atol=1e-4)
            assert abs(g["Points3D:positions"][0][2] + 1.2) < 1e-5  # on the floor, 1.2 m below the camera
            np.testing.assert_allclose(np.linalg.norm(v), np.linalg.norm(want - p), rtol=1e-4)  # arrow ends at g


def test_ray_starts_at_the_fingertip_pixel(rrd_a):
    rrd, _, s = rrd_a
    for r, (_, row) in zip(rrd.temporal("/world/camera/image/pointing_ray"), s.iterrows()):
        if row.label_ok:
            (strip,) = r["LineStrips2D:strips"]
            np.testing.assert_allclose(strip[0], [row.u_px, row.v_px], atol=1e-3)
            assert len(strip) >= 2
        else:
            assert r["LineStrips2D:strips"] == []


def test_label_ok_by_colour_and_status_text_in_the_top_border(rrd_a):
    rrd, _, s = rrd_a
    red, green, orange = 0xE62828FF, 0x28C85AFF, 0xFFAA00FF
    border, status = rrd.temporal("/world/camera/image/label_ok"), rrd.temporal("/world/camera/image/status")
    assert len(border) == len(status) == len(s)
    for b, t, (_, row) in zip(border, status, s.iterrows()):
        (color,) = b["LineStrips2D:colors"]
        assert "LineStrips2D:labels" not in b or not b["LineStrips2D:labels"]  # no text mid-image
        (text,) = t["Points2D:labels"]
        assert t["Points2D:colors"] == [color]
        if not row.label_ok:
            assert color == red and row.label_issue in text
        else:
            assert color == (green if row.in_range else orange) and text.startswith("label_ok")
        assert "sunlight" in text  # the session's tag
    anchor = rrd.static("/world/camera/image/status")
    (xy,) = anchor["Points2D:positions"]
    assert xy[1] <= 12 and abs(xy[0] - s.width.iloc[0] / 2) < 1  # on the top border, out of the picture's middle
    assert anchor["Points2D:show_labels"] == [True]


def test_time_series(rrd_a):
    rrd, _, s = rrd_a
    ok = s["label_ok"].to_numpy(bool)
    yaw = rrd.temporal("/plot/angles/yaw_deg")
    assert [r["frame"] for r in yaw] == s.loc[ok, "frame_index"].tolist()  # gaps, not zeros, where unlabelled
    np.testing.assert_allclose([r["Scalars:scalars"][0] for r in yaw], s.loc[ok, "yaw_deg"], atol=1e-9)
    lab = rrd.temporal("/plot/quality/label_ok")
    assert [r["Scalars:scalars"][0] for r in lab] == ok.astype(float).tolist()
    for e in ("/plot/angles/pitch_deg", "/plot/distance/distance_m", "/plot/quality/gap_s"):
        assert rrd.temporal(e), e
    assert not any(e.startswith("/plot/sync") for e in rrd.entities())  # no latency evidence file: nothing


def test_recording_properties(rrd_a, ds):
    rrd, _, _ = rrd_a
    meta = json.loads((ds / "pointdata.json").read_text())["sessions"]["s-a"]
    sess = rrd.prop("session")
    assert sess["participant"] == "P01" and sess["environment"] == meta["environment"]
    assert rrd.static("/__properties/session")["tags"] == ["sunlight"]
    cal = rrd.prop("calibration")
    np.testing.assert_allclose(cal["fingertip_offset_m"], meta["calibration"]["fingertip_offset_m"])
    np.testing.assert_allclose(cal["optical_in_camera_body_rotation_xyzw"],
                               meta["calibration"]["optical_in_camera_body"]["rotation_xyzw"])
    assert rrd.prop("sync")["latency_s"] == meta["sync"]["latency_s"]
    assert rrd.static("/__properties")["RecordingInfo:name"] == ["s-a"]


def test_where_selects_rows_and_one_session_at_a_time(ds, tmp_path):
    res = inspect_dataset(ds, where="label_ok and frame_index % 3 == 0", out=tmp_path / "w.rrd")
    assert res.sessions == ["s-a"] and res.skipped_sessions == ["s-b"]
    s = pd.read_parquet(ds / "samples.parquet")
    want = s[(s.session == "s-a") & s.label_ok & (s.frame_index % 3 == 0)]["frame_index"].tolist()
    assert [r["frame"] for r in Rrd(tmp_path / "w.rrd").temporal("/world/camera/image")] == want
    assert "--session" in res.message()
    with pytest.raises(PointdataError, match="no session 'nope'"):
        inspect_dataset(ds, session="nope", out=tmp_path / "x.rrd")
    with pytest.raises(PointdataError, match="no samples match"):
        inspect_dataset(ds, where="frame_index < 0", out=tmp_path / "x.rrd")


def test_frame_selection():
    t = (np.arange(100) * 33_333_333).astype(np.int64)  # 30 fps
    assert FrameSelection(every=10).indices(t).tolist() == list(range(0, 100, 10))
    assert FrameSelection(rate_hz=10).indices(t).tolist() == list(range(0, 100, 3))
    assert FrameSelection(every=2, max_frames=4).indices(t).tolist() == [0, 2, 4, 6]
    for sel in (FrameSelection(every=3, rate_hz=7, max_frames=9), FrameSelection(rate_hz=4.5)):
        keep = sel.streaming()
        streamed = []
        for i, ti in enumerate(t):
            k = keep(i, int(ti))
            if k is None:
                break
            if k:
                streamed.append(i)
        assert streamed == sel.indices(t).tolist()
    with pytest.raises(PointdataError, match="--every"):
        FrameSelection(every=0)


def test_masks_as_segmentation_image(tmp_path):
    ds = make_dataset(tmp_path, {"m": {"seconds": 0.5}})
    s = pd.read_parquet(ds / "samples.parquet")
    (ds / "masks" / "m").mkdir(parents=True)
    mask = np.zeros((int(s.height[0]), int(s.width[0])), np.uint8)
    mask[100:200, 50:120] = 255
    cv2.imwrite(str(ds / "masks/m/000003.png"), mask)
    s.loc[s.frame_index == 3, "mask"] = "masks/m/000003.png"
    s.to_parquet(ds / "samples.parquet")
    rrd = Rrd(save_rrd(ds, tmp_path / "m.rrd").rrd)
    rows = rrd.temporal("/world/camera/image/arm_mask")
    assert [r["frame"] for r in rows] == [3, 4]  # the mask, then a clear: it does not linger on frame 4
    buf = np.frombuffer(bytes(rows[0]["SegmentationImage:buffer"][0]), np.uint8).reshape(mask.shape)
    np.testing.assert_array_equal(buf, mask)
    assert rows[0]["SegmentationImage:opacity"] == [pytest.approx(0.55)]
    assert "SegmentationImage:buffer" not in rows[1] or not rows[1]["SegmentationImage:buffer"]
    ctx = rrd.static("/world/camera/image/arm_mask")["AnnotationContext:context"][0]
    assert {c["class_id"]: c["class_description"]["info"]["label"] for c in ctx} == {0: "background", 255: "arm"}
    arm = next(c for c in ctx if c["class_id"] == 255)["class_description"]["info"]["color"]
    assert arm == 0xFF00FFFF  # opaque magenta, drawn at the overlay's opacity: not a faint tint


def test_latency_evidence_when_present(tmp_path):
    ds = make_dataset(tmp_path, {"e": {"seconds": 0.5}})
    t = np.arange(5, dtype=np.int64) * 10_000_000 + 1_765_000_000_000_000_000
    (ds / "sync").mkdir()
    pd.DataFrame({"t_ns": t, "image_motion": [0.0, 1, 2, np.nan, 4], "mocap_speed": [5.0, 6, 7, 8, 9]}).to_parquet(
        ds / "sync" / "e.parquet")
    rrd = Rrd(save_rrd(ds, tmp_path / "e.rrd").rrd)
    v = views(tmp_path / "e.rrd")
    assert v["plot/sync/image_motion"] == v["plot/sync/mocap_speed"] == "TimeSeries"
    names = view_names(tmp_path / "e.rrd")
    assert names["plot/sync/image_motion"] == "image motion" and names["plot/sync/mocap_speed"].startswith("MoCap")
    im = rrd.rows[("/plot/sync/image_motion", False)]
    assert [r["Scalars:scalars"][0] for r in im] == [0.0, 1, 2, 4]  # NaN left out
    assert [r["camera_time"].value for r in rrd.rows[("/plot/sync/mocap_speed", False)]] == t.tolist()
    assert "frame" not in rrd.rows[("/plot/sync/mocap_speed", False)][0]  # stamps that are not samples' stamps
    # stamps of the session's frames: on the frame timeline too
    s = pd.read_parquet(ds / "samples.parquet").sort_values("frame_index")
    pd.DataFrame({"t_ns": s["t_ns"].to_numpy()[2:6], "image_motion": 1.0, "mocap_speed": 2.0}).to_parquet(
        ds / "sync" / "e.parquet")
    rrd = Rrd(save_rrd(ds, tmp_path / "f.rrd").rrd)
    assert [r["frame"] for r in rrd.temporal("/plot/sync/image_motion")] == s["frame_index"].tolist()[2:6]


def test_raw_session_labels_and_world_frame(ds, tmp_path):
    """A raw recording: same labels as ingest, and the 3D scene in the MoCap world agrees with the poses."""
    sdir = ds.parent / "s-a"
    res = inspect_session(sdir, out=tmp_path / "raw.rrd", selection=FrameSelection(every=2))
    rrd = Rrd(res.rrd)
    session = load_session(sdir)
    s = pd.read_parquet(ds / "samples.parquet")
    s = s[s.session == "s-a"].set_index("frame_index")
    assert res.frames == {"s-a": 30}
    assert {"/world/mocap/camera_body", "/world/mocap/finger_body", "/world/camera"} <= rrd.entities()
    tips2d = rrd.temporal("/world/camera/image/fingertip")
    assert [r["frame"] for r in tips2d] == list(range(0, 60, 2))
    # 2D fingertip at the recorded size equals the dataset's (stored size), rescaled
    sx = s.width.iloc[0] / session.camera.width
    for r in tips2d:
        row = s.loc[r["frame"]]
        if row.label_ok:
            u, v = r["Points2D:positions"][0]
            np.testing.assert_allclose([(u + 0.5) * sx - 0.5, (v + 0.5) * sx - 0.5], [row.u_px, row.v_px], atol=2e-3)
    # 3D fingertip in the world = finger body pose (interpolated at exposure) applied to the fingertip offset
    src = open_recording(session)
    finger, camera = src.pose_track("finger"), src.pose_track("camera")
    cams = {r["frame"]: r for r in rrd.temporal("/world/camera")}
    checked = 0
    for r in rrd.temporal("/world/pointing/fingertip"):
        if not r["Points3D:positions"]:
            continue
        exp = np.array([s.loc[r["frame"], "exposure_t_ns"]])
        iv = interpolate(finger, exp, session.sync.max_gap_s)
        want = iv.poses.t[0] + Rotation.from_quat(iv.poses.q[0]).apply(session.calibration.fingertip_offset_m)
        np.testing.assert_allclose(r["Points3D:positions"][0], want, atol=1e-4)
        # and the logged optical pose = camera body pose @ optical_in_camera_body
        c = cams[r["frame"]]
        ic = interpolate(camera, exp, session.sync.max_gap_s)
        oic = session.calibration.optical_in_camera_body
        r_cb = Rotation.from_quat(ic.poses.q[0])
        np.testing.assert_allclose(c["Transform3D:translation"][0], ic.poses.t[0] + r_cb.apply(oic.translation_m),
                                   atol=1e-4)
        got = Rotation.from_quat(c["Transform3D:quaternion"][0])
        assert (got.inv() * r_cb * Rotation.from_quat(oic.rotation_xyzw)).magnitude() < 1e-5
        checked += 1
    assert checked > 20
    body = rrd.temporal("/world/mocap/finger_body")
    valid = finger.valid
    assert 0 < len(body) <= valid.sum()
    assert {"mocap_time", "camera_time", "frame"} <= set(body[0])
    shift = round((session.sync.latency_s + session.sync.clock_offset_s) * 1e9)
    assert {r["camera_time"].value - r["mocap_time"].value for r in body} == {shift}  # bodies line up with images
    assert any(e.startswith("/plot/speed/") for e in rrd.entities())
    assert rrd.static("/world")["ViewCoordinates:xyz"]  # Y-up world declared


def test_cli_inspect(ds, tmp_path, monkeypatch):
    import subprocess

    real_popen = subprocess.Popen
    runner = CliRunner()
    out = tmp_path / "c.rrd"
    r = runner.invoke(app, ["inspect", str(ds), "--session", "s-b", "--save", str(out), "--every", "4"])
    assert r.exit_code == 0, r.output
    assert "open it with" in r.output and out.is_file()
    assert len(Rrd(out).temporal("/world/camera/image")) == 15
    # without --save: ./<session>.rrd, the session that is shown
    monkeypatch.chdir(tmp_path)
    r = runner.invoke(app, ["inspect", str(ds), "--where", "participant == 'P02'", "--max-frames", "2"])
    assert r.exit_code == 0 and (tmp_path / "s-b.rrd").is_file(), r.output
    assert len(Rrd(tmp_path / "s-b.rrd").temporal("/world/camera/image")) == 2  # session s-b, --max-frames 2
    r = runner.invoke(app, ["inspect", str(ds), "--session", "nope", "--save", str(out)])
    assert r.exit_code == 1 and "error:" in r.output and "no session 'nope'" in r.output
    r = runner.invoke(app, ["inspect", str(tmp_path / "missing")])
    assert r.exit_code == 1 and "error:" in r.output
    r = runner.invoke(app, ["inspect", str(ds.parent / "s-a"), "--session", "x"])
    assert r.exit_code == 1 and "apply to datasets" in r.output
    # --spawn / --serve: the viewer command is built, never run here
    started, stopped = [], []
    monkeypatch.setattr("pointdata.inspect.subprocess.Popen",
                        lambda cmd, **kw: started.append((cmd, kw)) or _Proc())
    monkeypatch.setattr("pointdata.inspect.stop_viewer", lambda proc: stopped.append(proc))
    r = runner.invoke(app, ["inspect", str(ds), "--session", "s-a", "--max-frames", "3", "--serve",
                            "--save", str(tmp_path / "s.rrd"), "--web-port", "9191", "--grpc-port", "9977"])
    assert r.exit_code == 0, r.output
    ((cmd, kw),) = started
    assert cmd[cmd.index("--bind") + 1] == "127.0.0.1" and "--serve-web" in cmd and cmd[-1] == str(tmp_path / "s.rrd")
    # the printed address opens the data (the proxy in ?url=), not Rerun's empty welcome page
    assert "http://127.0.0.1:9191/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A9977%2Fproxy" in r.output
    assert kw["start_new_session"] is True and len(stopped) == 1  # its own process group, stopped as a whole
    assert kw["env"]["CI"] == "1" and "FORCE_RERUN_ANALYTICS" not in kw["env"]  # Rerun's analytics off
    # without --save: a private temporary folder per run, not a shared fixed name; removed when the server stops
    started.clear()
    seen = []
    monkeypatch.setattr("pointdata.inspect.subprocess.Popen", lambda cmd, **kw: started.append((cmd, kw)) or seen.append(
        (Path(cmd[-1]).is_file(), Path(cmd[-1]).parent.stat().st_mode & 0o777)) or _Proc())
    r = runner.invoke(app, ["inspect", str(ds), "--session", "s-a", "--max-frames", "2", "--serve"])
    assert r.exit_code == 0, r.output
    first = Path(started[0][0][-1])
    r = runner.invoke(app, ["inspect", str(ds), "--session", "s-a", "--max-frames", "2", "--serve"])
    second = Path(started[1][0][-1])
    assert first.name == second.name == "s-a.rrd" and first.parent != second.parent
    assert seen == [(True, 0o700), (True, 0o700)]  # there while served
    assert not first.parent.exists() and not second.parent.exists()  # gone once the server stopped
    monkeypatch.setattr("pointdata.inspect.subprocess.Popen", real_popen)  # rrd merge runs for real
    served = []
    monkeypatch.setattr("pointdata.inspect.open_viewer", lambda rrd, mode, **kw: served.append((Path(rrd), Path(rrd).is_file())))
    r = runner.invoke(app, ["inspect", str(ds), "--session", "s-b", "--session", "s-a", "--max-frames", "2", "--serve"])
    assert r.exit_code == 0 and served[-1][1] and not served[-1][0].parent.exists(), r.output  # several sessions too
    r = runner.invoke(app, ["inspect", str(ds), "--session", "s-a", "--max-frames", "2", "--serve",
                            "--save", str(tmp_path / "kept.rrd")])
    assert r.exit_code == 0 and (tmp_path / "kept.rrd").is_file()  # a file the user named stays
    # analytics left as configured on request
    monkeypatch.setenv("POINTDATA_RERUN_ANALYTICS", "1")
    monkeypatch.setenv("FORCE_RERUN_ANALYTICS", "1")
    from pointdata.inspect import viewer_env

    assert viewer_env()["FORCE_RERUN_ANALYTICS"] == "1"


def test_spawn_without_a_display_is_refused_before_any_work(ds, tmp_path, monkeypatch):
    monkeypatch.setattr("sys.platform", "linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    started = []
    monkeypatch.setattr("pointdata.inspect.subprocess.Popen", lambda cmd, **kw: started.append(cmd) or _Proc())
    r = CliRunner().invoke(app, ["inspect", str(ds), "--session", "s-a", "--spawn", "--save", str(tmp_path / "n.rrd")])
    assert r.exit_code == 1 and "no display" in r.output and "--save" in r.output and "--serve" in r.output
    assert not started and not (tmp_path / "n.rrd").exists()
    monkeypatch.setenv("DISPLAY", ":0")
    r = CliRunner().invoke(app, ["inspect", str(ds), "--session", "s-a", "--spawn", "--max-frames", "2",
                                 "--save", str(tmp_path / "n.rrd")])
    assert r.exit_code == 0 and len(started) == 1, r.output


def test_stop_viewer_stops_the_whole_process_group():
    import os
    import subprocess
    import time

    from pointdata.inspect import stop_viewer

    # a wrapper whose child does the work, as `python -m rerun` runs the viewer binary
    proc = subprocess.Popen(["sh", "-c", "sleep 60 & echo $!; wait"], stdout=subprocess.PIPE, text=True,
                            start_new_session=True)
    child = int(proc.stdout.readline())
    stop_viewer(proc)
    for _ in range(50):
        try:
            os.kill(child, 0)
        except ProcessLookupError:
            break
        time.sleep(0.1)
    else:
        pytest.fail("the wrapper's child survived")
    assert proc.poll() is not None


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGHUP"])
def test_served_viewer_stops_when_pointdata_is_killed(tmp_path, sig):
    """The served viewer has its own process group: kill (SIGTERM) or a closed terminal (SIGHUP) of
    pointdata must stop it and its child too, as Ctrl-C does."""
    import os
    import signal
    import subprocess
    import sys
    import time

    pid_file = tmp_path / "child.pid"
    script = (
        "import pointdata.inspect as pi\n"
        f"pi.viewer_command = lambda *a, **k: ['sh', '-c', 'sleep 60 & echo $! > {pid_file}; wait']\n"
        "pi.open_viewer('x.rrd', 'serve')\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", script], cwd=Path(__file__).resolve().parents[1])
    try:
        for _ in range(300):
            if pid_file.is_file() and pid_file.read_text().strip():
                break
            time.sleep(0.1)
        else:
            pytest.fail("the fake viewer did not start")
        child = int(pid_file.read_text())
        proc.send_signal(getattr(signal, sig))
        rc = proc.wait(timeout=30)
        for _ in range(50):
            try:
                os.kill(child, 0)
            except ProcessLookupError:
                break
            time.sleep(0.1)
        else:
            os.kill(child, signal.SIGKILL)
            pytest.fail(f"the viewer's child survived {sig} to pointdata")
        assert rc == 0  # stopped as by Ctrl-C
    finally:
        if proc.poll() is None:
            proc.kill()


def test_a_served_viewer_that_fails_to_start_is_an_error(ds, tmp_path, monkeypatch):
    """Rerun exits 1 when a port is in use: --serve must not end with exit 0 after 'serving ...'."""
    from pointdata.inspect import open_viewer

    monkeypatch.setattr("pointdata.inspect.viewer_command",
                        lambda *a, **k: ["sh", "-c", "echo 'Address already in use' >&2; exit 1"])
    with pytest.raises(PointdataError, match=r"exited with code 1 .*127\.0\.0\.1:9097 \(web\)"):
        open_viewer(tmp_path / "x.rrd", "serve", web_port=9097)
    r = CliRunner().invoke(app, ["inspect", str(ds), "--session", "s-a", "--max-frames", "2", "--serve",
                                 "--save", str(tmp_path / "s.rrd")])
    assert r.exit_code == 1 and "error: the Rerun viewer exited with code 1" in r.output, r.output
    monkeypatch.setattr("pointdata.inspect.viewer_command", lambda *a, **k: ["sh", "-c", "exit 0"])
    assert open_viewer(tmp_path / "x.rrd", "serve").returncode == 0  # ended cleanly: no error


def test_a_signal_while_the_viewer_starts_is_held_until_it_can_be_stopped():
    """SIGTERM inside subprocess.Popen (seen under load) must not escape before open_viewer holds the process."""
    import os
    import signal

    from pointdata.inspect import _stop_on_term, _Terminated

    with _stop_on_term() as term:
        os.kill(os.getpid(), signal.SIGTERM)  # delivered now, before arm(): held
        with pytest.raises(_Terminated):
            term.arm()


class _Proc:
    pid = -1
    returncode = 0

    def wait(self, timeout=None):
        return 0


def test_viewer_commands_bind_localhost(tmp_path):
    for mode in ("spawn", "serve"):
        cmd = viewer_command(tmp_path / "x.rrd", mode)
        assert cmd[cmd.index("--bind") + 1] == "127.0.0.1"
        assert ("--serve-web" in cmd) == (mode == "serve")
    with pytest.raises(PointdataError):
        viewer_command(tmp_path / "x.rrd", "publish")  # type: ignore[arg-type]
    with pytest.raises(PointdataError, match=".rrd"):
        save_rrd(tmp_path, tmp_path / "x.txt")


class _VideoRecording:
    """An MCAP session whose frames come from an H.264 MP4 (as the video-based sources yield them)."""

    def __init__(self, inner, mp4: Path):
        self.inner, self.mp4, self.path = inner, mp4, inner.path

    def pose_track(self, body):
        return self.inner.pose_track(body)

    def frame_count(self):
        return self.inner.frame_count()

    def close(self):
        self.inner.close()

    def frames(self):
        import dataclasses

        for f in self.inner.frames():
            img = f.decode()
            yield dataclasses.replace(f, encoding="bgr8", data=img.data, width=img.shape[1], height=img.shape[0],
                                      step=img.shape[1] * 3, origin=str(self.mp4))


def test_video_source_as_asset_video(tmp_path, monkeypatch):
    av = pytest.importorskip("av", reason="PyAV writes the H.264 test video (pip install av)")
    from tests.factories import make_session

    sdir = make_session(tmp_path, "v", seconds=0.5)
    session = load_session(sdir)
    inner = open_recording(session)
    mp4 = tmp_path / "v.mp4"
    with av.open(str(mp4), "w") as c:
        st = c.add_stream("libx264", rate=30)
        st.width, st.height, st.pix_fmt = session.camera.width, session.camera.height, "yuv420p"
        n = 0
        for f in inner.frames():
            for pkt in st.encode(av.VideoFrame.from_ndarray(f.decode(), format="bgr24")):
                c.mux(pkt)
            n += 1
        for pkt in st.encode():
            c.mux(pkt)
    monkeypatch.setattr("pointdata.inspect.recording.open_recording", lambda s: _VideoRecording(open_recording(s), mp4))
    res = inspect_session(sdir, out=tmp_path / "v.rrd", selection=FrameSelection(every=2))
    rrd = Rrd(res.rrd)
    asset = rrd.static("/world/camera/image")
    assert bytes(asset["AssetVideo:blob"][0]) == mp4.read_bytes()  # the file once, not a JPEG per frame
    refs = rrd.temporal("/world/camera/image")
    assert [r["frame"] for r in refs] == list(range(0, n, 2))
    assert [r["VideoFrameReference:timestamp"][0] for r in refs] == [round(i * 1e9 / 30) for i in range(0, n, 2)]
    assert "EncodedImage:blob" not in refs[0]
    # --no-video: JPEG frames instead
    res = inspect_session(sdir, out=tmp_path / "j.rrd", video=False, selection=FrameSelection(max_frames=3))
    rows = Rrd(res.rrd).temporal("/world/camera/image")
    assert len(rows) == 3 and rows[0]["EncodedImage:media_type"] == ["image/jpeg"]


def test_unplayable_video_falls_back_to_jpeg(tmp_path, monkeypatch):
    from tests.factories import make_session

    sdir = make_session(tmp_path, "w", seconds=0.2)
    mp4 = tmp_path / "w.mp4"  # MPEG-4 Part 2: OpenCV writes it, Rerun cannot play it
    writer = cv2.VideoWriter(str(mp4), cv2.VideoWriter_fourcc(*"mp4v"), 30, (64, 48))
    for i in range(3):
        writer.write(np.full((48, 64, 3), 40 * i, np.uint8))
    writer.release()
    monkeypatch.setattr("pointdata.inspect.recording.open_recording", lambda s: _VideoRecording(open_recording(s), mp4))
    res = inspect_session(sdir, out=tmp_path / "w.rrd")
    assert any("cannot play" in n for n in res.notes) and "cannot play" in res.message()
    rows = Rrd(res.rrd).temporal("/world/camera/image")
    assert rows and rows[0]["EncodedImage:media_type"] == ["image/jpeg"]


def test_all_sessions_one_rrd_each(ds, tmp_path, monkeypatch):
    from pointdata.inspect import inspect_all_sessions

    results = inspect_all_sessions(ds, tmp_path / "all", selection=FrameSelection(max_frames=5))
    assert [r.sessions for r in results] == [["s-a"], ["s-b"]]
    for r, name in zip(results, ("s-a", "s-b")):
        assert r.rrd == tmp_path / "all" / f"{name}.rrd"
        rrd = Rrd(r.rrd)
        assert rrd.static("/__properties")["RecordingInfo:name"] == [name]
        assert len(rrd.temporal("/world/camera/image")) == 5
    started = []
    monkeypatch.setenv("DISPLAY", ":0")
    monkeypatch.setattr("pointdata.inspect.subprocess.Popen", lambda cmd, **kw: started.append((cmd, kw)) or _Proc())
    r = CliRunner().invoke(app, ["inspect", str(ds), "--all-sessions", "--where", "participant == 'P02'",
                                 "--max-frames", "2", "--save", str(tmp_path / "p2"), "--spawn"])
    assert r.exit_code == 0, r.output
    ((cmd, kw),) = started
    assert cmd[-1] == str(tmp_path / "p2" / "s-b.rrd") and "s-a.rrd" not in " ".join(cmd)
    assert cmd[cmd.index("--bind") + 1] == "127.0.0.1" and kw.get("start_new_session") is True


def test_all_sessions_into_a_folder_keeps_world_up(ds, tmp_path):
    """--all-sessions --save FOLDER --world-up y: each .rrd shows the MoCap world (the option is not dropped)."""
    r = CliRunner().invoke(app, ["inspect", str(ds), "--all-sessions", "--save", str(tmp_path / "w"), "--world-up", "y",
                                 "--max-frames", "2"])
    assert r.exit_code == 0, r.output
    for name in ("s-a", "s-b"):
        assert "/world/mocap/finger_body" in Rrd(tmp_path / "w" / f"{name}.rrd").entities(), name


def test_missing_image_names_the_file_and_leaves_no_partial_rrd(tmp_path):
    ds = make_dataset(tmp_path, {"x": {"seconds": 0.3}})
    victim = ds / "images" / "x" / "000004.jpg"
    victim.unlink()
    out = tmp_path / "x.rrd"
    with pytest.raises(PointdataError, match="000004.jpg"):
        inspect_dataset(ds, out=out)
    assert not out.exists()


def test_logs_into_a_callers_stream(ds):
    import rerun as rr

    rec = rr.RecordingStream("pointdata-test")
    mem = rec.memory_recording()
    res = inspect_dataset(ds, session="s-b", recording=rec, selection=FrameSelection(max_frames=4))
    assert res.rrd is None and res.frames == {"s-b": 4} and "wrote" not in res.message()
    assert len(mem.drain_as_bytes()) > res.image_bytes


def test_ray_towards_the_camera_stops_in_front_of_it(tmp_path):
    import rerun as rr

    from pointdata.inspect.scene import NEAR_M, RAY_2D, STATUS_2D, FrameBatch, Intrinsics, Scene

    k = Intrinsics(384, 288, 300.0, 300.0, 191.5, 143.5)
    rec = rr.RecordingStream("pointdata-test")
    rec.save(tmp_path / "r.rrd")
    scene = Scene(rec, k)
    scene.setup(world="camera", camera_fixed=True, session="t", properties={})
    p = np.array([[1.0, 0.1, 0.0], [2.0, 0.0, 0.2]])
    scene.log_batch(FrameBatch(
        frame_index=np.array([0, 1]), t_ns=np.array([10, 20]), images=[b"\xff\xd8", b"\xff\xd8"],
        media_types=["image/jpeg"] * 2, label_ok=np.array([True, True]), label_issue=[None, None],
        in_range=np.array([True, True]), p_camera=p, yaw_deg=np.array([180.0, 0.0]), pitch_deg=np.array([0.0, 0.0]),
        uv=np.full((2, 2), np.nan)))
    rec.flush()
    rec.disconnect()
    rrd = Rrd(tmp_path / "r.rrd")
    back, away = (r["LineStrips2D:strips"][0] for r in rrd.temporal("/" + RAY_2D))
    # pointing back at the camera (yaw 180): drawn up to x = NEAR_M, never behind the camera
    end = p[0] + (p[0, 0] - NEAR_M) * np.array([-1.0, 0, 0])
    np.testing.assert_allclose(back[-1], k.project_camera(end[None])[0], atol=1e-3)
    np.testing.assert_allclose(back[0], k.project_camera(p[:1])[0], atol=1e-3)
    assert len(away) == len(back) and np.isfinite(away).all()
    (border,) = rrd.static("/" + STATUS_2D)["LineStrips2D:strips"]
    np.testing.assert_allclose(border, [[-0.5, -0.5], [383.5, -0.5], [383.5, 287.5], [-0.5, 287.5], [-0.5, -0.5]])


def test_raw_session_with_auto_sync_shows_the_estimate_and_its_evidence(tmp_path):
    import re

    from tests.factories import make_session

    sdir = make_session(tmp_path, "au", seconds=2.0)
    toml = sdir / "session.toml"
    toml.write_text(re.sub(r"latency_s = [0-9.e-]+", 'latency_s = "auto"', toml.read_text()))
    res = inspect_session(sdir, out=tmp_path / "au.rrd", selection=FrameSelection(every=3))
    assert any(n.startswith("sync estimated") for n in res.notes)
    rrd = Rrd(res.rrd)
    latency = rrd.prop("sync")["latency_s"]
    assert 0.02 < latency < 0.07  # the synthetic truth is 0.045 s
    im = rrd.temporal("/plot/sync/image_motion")
    assert len(im) > 2 * res.total_frames and {"frame", "camera_time"} <= set(im[0])  # all frames, not only logged ones
    assert views(res.rrd)["plot/sync/mocap_speed"] == "TimeSeries"


def test_rerun_cli_verifies_the_file(rrd_a):
    """`rerun rrd verify`: Rerun's own loader accepts every chunk (no viewer, no server)."""
    import subprocess
    import sys

    _, res, _ = rrd_a
    run = subprocess.run([sys.executable, "-m", "rerun", "rrd", "verify", str(res.rrd)], capture_output=True,
                         text=True, timeout=60)
    assert run.returncode == 0, run.stderr[-2000:]
    assert "verified without error" in run.stdout + run.stderr


def test_dataset_in_the_mocap_world_matches_the_raw_recording(ds, tmp_path):
    sel = FrameSelection(every=5)
    world = Rrd(inspect_dataset(ds, session="s-a", out=tmp_path / "w.rrd", selection=sel, world_up="y").rrd)
    raw = Rrd(inspect_session(ds.parent / "s-a", out=tmp_path / "r.rrd", selection=sel).rrd)
    for e in ("/world/pointing/fingertip", "/world/camera"):
        a, b = world.temporal(e), raw.temporal(e)
        assert [r["frame"] for r in a] == [r["frame"] for r in b] and a, e
        col = "Points3D:positions" if "fingertip" in e else "Transform3D:translation"
        for ra, rb in zip(a, b):
            np.testing.assert_allclose(np.array(ra[col], float).reshape(-1), np.array(rb[col], float).reshape(-1),
                                       atol=1e-4)
    assert len(world.temporal("/world/mocap/finger_body")) == len(raw.temporal("/world/mocap/finger_body"))
    assert world.static("/world")["ViewCoordinates:xyz"] == raw.static("/world")["ViewCoordinates:xyz"]
    with pytest.raises(PointdataError, match="--world-up must be"):
        inspect_dataset(ds, session="s-a", out=tmp_path / "x.rrd", world_up="up")


def test_world_view_needs_the_recording(tmp_path):
    import shutil

    ds = make_dataset(tmp_path, {"gone": {"seconds": 0.3}})
    shutil.rmtree(tmp_path / "gone")
    with pytest.raises(PointdataError, match="folder .* is gone"):
        inspect_dataset(ds, out=tmp_path / "g.rrd", world_up="y")
    assert not (tmp_path / "g.rrd").exists()
    assert inspect_dataset(ds, out=tmp_path / "g.rrd").total_frames == 9  # the camera-frame view needs only the dataset


def test_several_sessions_in_one_rrd_with_one_blueprint(ds, tmp_path, monkeypatch):
    from pointdata.inspect import inspect_sessions

    res = inspect_sessions(ds, tmp_path / "both.rrd", selection=FrameSelection(max_frames=4), floor_height_m=1.2)
    assert res.sessions == ["s-a", "s-b"] and res.frames == {"s-a": 4, "s-b": 4}
    reader = RrdReader(res.rrd)
    recs = reader.recordings()
    assert len(recs) == 2 and {r.application_id for r in recs} == {"pointdata"}
    names = set()
    for rec in recs:
        rows = [c for c in reader.stream(store=rec) if c.entity_path == "/world/camera/image" and not c.is_static]
        assert sum(c.num_rows for c in rows) == 4
        for c in reader.stream(store=rec):
            d = c.to_record_batch().to_pydict()
            if "RecordingInfo:name" in d and d["RecordingInfo:name"][0]:
                names.add(d["RecordingInfo:name"][0][0])
    assert names == {"s-a", "s-b"}  # the viewer's recording list is the session selector
    assert len(reader.blueprints()) == 1  # one layout for all of them
    # the CLI: several --session, or --all-sessions, into one file
    monkeypatch.chdir(tmp_path)
    r = CliRunner().invoke(app, ["inspect", str(ds), "--session", "s-b", "--session", "s-a", "--max-frames", "2",
                                 "--save", str(tmp_path / "two.rrd")])
    assert r.exit_code == 0, r.output
    assert "recording list" in r.output and len(RrdReader(tmp_path / "two.rrd").recordings()) == 2
    r = CliRunner().invoke(app, ["inspect", str(ds), "--all-sessions", "--max-frames", "2"])
    assert r.exit_code == 0 and (tmp_path / "ds-sessions.rrd").is_file(), r.output
    r = CliRunner().invoke(app, ["inspect", str(ds), "--session", "s-a", "--session", "nope", "--save",
                                 str(tmp_path / "x.rrd")])
    assert r.exit_code == 1 and "no session 'nope'" in r.output and not (tmp_path / "x.rrd").exists()


def _eye(path: Path) -> dict:
    rows = blueprint_rows(path)
    (eye,) = [r for r in rows if any(k.startswith("EyeControls3D:") for k in r)]
    return {k.split(":")[1]: v for k, v in eye.items() if k.startswith("EyeControls3D:")}


def test_default_3d_view_frames_the_camera_and_the_trajectory(rrd_a, ds, tmp_path):
    from pointdata.inspect.scene import VIEW_HALF_ANGLE_DEG

    rrd, res, s = rrd_a
    eye = _eye(res.rrd)
    pos, target = np.array(eye["position"][0], float), np.array(eye["look_target"][0], float)
    axis = (target - pos) / np.linalg.norm(target - pos)
    tips = s.loc[s.label_ok, ["x_m", "y_m", "z_m"]].to_numpy(float)
    for p in np.vstack([tips, [[0.0, 0.0, 0.0]]]):  # every fingertip and the camera (origin of O_c)
        v = (p - pos) / np.linalg.norm(p - pos)
        assert np.degrees(np.arccos(np.clip(v @ axis, -1, 1))) <= VIEW_HALF_ANGLE_DEG + 1e-6
    assert pos[0] < 0 and pos[2] > 0  # behind the camera and above it (O_c: x forward, z up)
    # raw recording, MoCap world (y up): the camera moves; its positions are framed too
    raw = inspect_session(ds.parent / "s-a", out=tmp_path / "raw.rrd", selection=FrameSelection(every=4))
    eye = _eye(raw.rrd)
    pos, target = np.array(eye["position"][0], float), np.array(eye["look_target"][0], float)
    axis = (target - pos) / np.linalg.norm(target - pos)
    cams = np.array([r["Transform3D:translation"][0] for r in Rrd(raw.rrd).temporal("/world/camera")])
    for p in cams:
        v = (p - pos) / np.linalg.norm(p - pos)
        assert np.degrees(np.arccos(np.clip(v @ axis, -1, 1))) <= VIEW_HALF_ANGLE_DEG + 1e-6
    assert eye["eye_up"][0] == [0.0, 1.0, 0.0]


def test_floor_plane_with_floor_height(rrd_a, ds, tmp_path):
    rrd, res, s = rrd_a
    floor = rrd.static("/world/camera/floor")
    pts = np.concatenate([np.array(strip, float) for strip in floor["LineStrips3D:strips"]])
    # logged in the optical frame of world/camera: y_opt = -z_c = H, i.e. the plane z = -1.2 m of O_c
    np.testing.assert_allclose(pts[:, 1], 1.2)
    assert pts[:, 2].min() == 0 and pts[:, 2].max() >= 2.0 and pts[:, 0].min() < 0 < pts[:, 0].max()
    # it spans every fingertip and most floor targets (rays almost level meet the floor 100s of m away:
    # those are not drawn to; the grid stays <= 10 m)
    g = np.array([r["Points3D:positions"][0] for r in rrd.temporal("/world/pointing/floor_target")
                  if r["Points3D:positions"]])
    inside = (g[:, 0] <= pts[:, 2].max()) & (np.abs(g[:, 1]) <= pts[:, 0].max())
    tips = s.loc[s.label_ok, ["x_m", "y_m"]].to_numpy(float)
    assert (tips[:, 0] <= pts[:, 2].max()).all() and (np.abs(tips[:, 1]) <= pts[:, 0].max()).all()
    assert len(g) and inside.mean() >= 0.7 and pts[:, 2].max() <= 10.0
    assert any("LineGrid3D:visible" in r and r["LineGrid3D:visible"] == [False] for r in blueprint_rows(res.rrd))
    # no floor height: no floor, Rerun's own grid stays
    plain = inspect_dataset(ds, session="s-b", out=tmp_path / "p.rrd", selection=FrameSelection(max_frames=3))
    assert "/world/camera/floor" not in Rrd(plain.rrd).entities()


def test_add_images_sessions_show_image_mask_h_and_tags(tmp_path):
    import cv2
    import numpy as np
    from typer.testing import CliRunner

    from pointdata.cli import app
    from tests.factories import make_dataset

    ds = make_dataset(tmp_path, {"rec": {"seconds": 0.3}})
    shots = tmp_path / "shots"
    shots.mkdir()
    for name in ("a", "b", "c"):
        cv2.imwrite(str(shots / f"{name}.jpg"), np.full((48, 64, 3), 128, np.uint8))
    runner = CliRunner()
    res = runner.invoke(app, ["add-images", str(shots), "--dataset", str(ds), "--participant", "P9",
                              "--environment", "park", "--tags", "glove"])
    assert res.exit_code == 0, res.output
    s = pd.read_parquet(ds / "samples.parquet")
    still = s[s.session == "shots"].sort_values("frame_index")
    h, w = int(still.height.iloc[0]), int(still.width.iloc[0])
    mask = np.zeros((h, w), np.uint8)
    mask[: h // 2] = 255
    (ds / "masks" / "shots").mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(ds / "masks/shots/m0.png"), mask)
    first = still.index[0]
    s.loc[first, "mask"] = "masks/shots/m0.png"
    s.loc[first, "pointing"] = True
    s.loc[still.index[1], "pointing"] = False
    s.to_parquet(ds / "samples.parquet")
    res = runner.invoke(app, ["inspect", str(ds), "--session", "shots", "--save", str(tmp_path / "s.rrd")])
    assert res.exit_code == 0, res.output
    rrd = Rrd(tmp_path / "s.rrd")
    images = rrd.temporal("/world/camera/image")
    assert [r["frame"] for r in images] == still["frame_index"].tolist()
    assert bytes(images[0]["EncodedImage:blob"][0]) == (ds / still["image"].iloc[0]).read_bytes()
    texts = [r["Points2D:labels"][0] for r in rrd.temporal("/world/camera/image/status")]
    assert "H: pointing" in texts[0] and "H: not pointing" in texts[1] and "H:" not in texts[2]
    assert all("glove" in t for t in texts) and "a.jpg" in texts[0]
    masks = rrd.temporal("/world/camera/image/arm_mask")
    assert [r["frame"] for r in masks] == still["frame_index"].tolist()[:2]  # the mask, then cleared
    np.testing.assert_array_equal(
        np.frombuffer(bytes(masks[0]["SegmentationImage:buffer"][0]), np.uint8).reshape(h, w), mask)
    assert "/world/pointing/fingertip" not in rrd.entities() and views(tmp_path / "s.rrd") == {
        "world/camera/image": "2D"}
    # among recorded sessions, in one file
    res = runner.invoke(app, ["inspect", str(ds), "--all-sessions", "--save", str(tmp_path / "all.rrd")])
    assert res.exit_code == 0, res.output
    assert len(RrdReader(tmp_path / "all.rrd").recordings()) == 2
    res = runner.invoke(app, ["inspect", str(ds), "--session", "shots", "--rate", "5", "--save",
                              str(tmp_path / "r.rrd")])
    assert res.exit_code == 1 and "--rate needs camera stamps" in res.output
