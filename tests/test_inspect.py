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


def views(path: Path) -> dict[str, str]:
    """The blueprint's views: space origin -> view class ("2D", "3D", "TimeSeries")."""
    reader = RrdReader(path)
    (bp,) = reader.blueprints()
    out = {}
    for chunk in reader.stream(store=bp):
        d = chunk.to_record_batch().to_pydict()
        if "ViewBlueprint:class_identifier" in d:
            out[d["ViewBlueprint:space_origin"][0][0]] = d["ViewBlueprint:class_identifier"][0][0]
    return out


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
    want = {"world/camera/image": "2D", "world": "3D", "plot/angles": "TimeSeries", "plot/distance": "TimeSeries",
            "plot/quality": "TimeSeries"}
    if "finger_speed_m_s" in s:  # label quality columns, where ingest writes them
        want.update({"plot/speed": "TimeSeries", "plot/angular_speed": "TimeSeries"})
        speed = rrd.temporal("/plot/speed/finger_speed_m_s")
        assert len(speed) == s["finger_speed_m_s"].notna().sum() and speed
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


def test_label_ok_by_colour(rrd_a):
    rrd, _, s = rrd_a
    red, green, orange = 0xE62828FF, 0x28C85AFF, 0xFFAA00FF
    for r, (_, row) in zip(rrd.temporal("/world/camera/image/label_ok"), s.iterrows()):
        (color,) = r["LineStrips2D:colors"]
        (text,) = r["LineStrips2D:labels"]
        if not row.label_ok:
            assert color == red and row.label_issue in text
        else:
            assert color == (green if row.in_range else orange)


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
    assert [r["frame"] for r in rows] == [3]
    buf = np.frombuffer(bytes(rows[0]["SegmentationImage:buffer"][0]), np.uint8).reshape(mask.shape)
    np.testing.assert_array_equal(buf, mask)
    ctx = rrd.static("/world/camera/image/arm_mask")["AnnotationContext:context"][0]
    assert {c["class_id"]: c["class_description"]["info"]["label"] for c in ctx} == {0: "background", 255: "arm"}


def test_latency_evidence_when_present(tmp_path):
    ds = make_dataset(tmp_path, {"e": {"seconds": 0.5}})
    t = np.arange(5, dtype=np.int64) * 10_000_000 + 1_765_000_000_000_000_000
    (ds / "sync").mkdir()
    pd.DataFrame({"t_ns": t, "image_motion": [0.0, 1, 2, np.nan, 4], "mocap_speed": [5.0, 6, 7, 8, 9]}).to_parquet(
        ds / "sync" / "e.parquet")
    rrd = Rrd(save_rrd(ds, tmp_path / "e.rrd").rrd)
    v = views(tmp_path / "e.rrd")
    assert v["plot/sync/image_motion"] == v["plot/sync/mocap_speed"] == "TimeSeries"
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
    started = []
    monkeypatch.setattr("pointdata.inspect.subprocess.Popen", lambda cmd, **kw: started.append(cmd) or _Proc())
    r = runner.invoke(app, ["inspect", str(ds), "--session", "s-a", "--max-frames", "3", "--serve",
                            "--save", str(tmp_path / "s.rrd")])
    assert r.exit_code == 0, r.output
    (cmd,) = started
    assert cmd[cmd.index("--bind") + 1] == "127.0.0.1" and "--serve-web" in cmd and cmd[-1] == str(tmp_path / "s.rrd")


class _Proc:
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
    monkeypatch.setattr("pointdata.inspect.subprocess.Popen", lambda cmd, **kw: started.append((cmd, kw)) or _Proc())
    r = CliRunner().invoke(app, ["inspect", str(ds), "--all-sessions", "--where", "participant == 'P02'",
                                 "--max-frames", "2", "--save", str(tmp_path / "p2"), "--spawn"])
    assert r.exit_code == 0, r.output
    ((cmd, kw),) = started
    assert cmd[-1] == str(tmp_path / "p2" / "s-b.rrd") and "s-a.rrd" not in " ".join(cmd)
    assert cmd[cmd.index("--bind") + 1] == "127.0.0.1" and kw.get("start_new_session") is True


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


def test_still_image_sessions_are_refused_clearly_and_skipped_among_others(tmp_path):
    import cv2
    import numpy as np
    from typer.testing import CliRunner

    from pointdata.cli import app
    from tests.factories import make_dataset

    ds = make_dataset(tmp_path, {"rec": {"seconds": 0.3}})
    shots = tmp_path / "shots"
    shots.mkdir()
    cv2.imwrite(str(shots / "a.jpg"), np.full((48, 64, 3), 128, np.uint8))
    runner = CliRunner()
    res = runner.invoke(app, ["add-images", str(shots), "--dataset", str(ds), "--participant", "P9", "--environment", "park"])
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["inspect", str(ds), "--session", "shots", "--save", str(tmp_path / "s.rrd")])
    assert res.exit_code == 1 and "hold still images" in res.output and "Traceback" not in res.output
    res = runner.invoke(app, ["inspect", str(ds), "--all-sessions", "--save", str(tmp_path / "all")])
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in (tmp_path / "all").iterdir()) == ["rec.rrd"]
