"""The MediaPipe skeleton baseline: landmark axes -> camera-frame yaw / pitch (exact), the arm and
hand choice, predictions.parquet in the estimation schema, the missing-environment error, and (when
./run.sh baselines has made .venv-baselines/) the real model on a real photograph and rendered images."""

from __future__ import annotations

import json
import stat
import sys

import cv2
import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from pointdata.baselines import skeleton as sk
from pointdata.cli import app
from pointdata.geometry import direction_from_yaw_pitch, to_optical
from pointdata.splits import SplitConfig, make_split
from tests.factories import make_dataset

def _mediapipe_python():
    """The baselines interpreter if it is there and imports MediaPipe (a half-made env counts as absent)."""
    import subprocess

    try:
        py = sk.baselines_python()
    except sk.BaselineError:
        return None
    ok = subprocess.run([str(py), "-E", "-s", "-c", "import mediapipe"], capture_output=True).returncode == 0
    return py if ok else None


BASELINES_PY = _mediapipe_python()
needs_mediapipe = pytest.mark.skipif(BASELINES_PY is None, reason="MediaPipe's environment .venv-baselines/ is "
                                     "not set up, or does not import mediapipe (./run.sh baselines; ./run.sh test "
                                     "makes it)")
K = sk.Intrinsics(300.0, 300.0, 192.0, 144.0)


def _pose_result(d_optical: np.ndarray, *, side: str = "right", wrist_px=(192.0, 144.0), vis=0.9,
                 w: int = 384, h: int = 288) -> dict:
    """A pose result whose ``side`` forearm points along ``d_optical`` (MediaPipe axes) and is lifted;
    the other arm hangs down."""
    world = np.zeros((33, 3))
    lm = np.zeros((33, 4))
    lm[:, 3] = vis
    for s, j in sk.POSE.items():
        world[j["shoulder"]] = [0.2 if s == "left" else -0.2, -0.45, 0.0]
        if s == side:
            world[j["elbow"]] = world[j["shoulder"]] + [0.0, 0.05, -0.1]
            world[j["wrist"]] = world[j["elbow"]] + 0.26 * d_optical / np.linalg.norm(d_optical)
        else:
            world[j["elbow"]] = world[j["shoulder"]] + [0.0, 0.28, 0.0]
            world[j["wrist"]] = world[j["elbow"]] + [0.0, 0.26, 0.0]
    lm[sk.POSE[side]["wrist"], :2] = [wrist_px[0] / w, wrist_px[1] / h]
    lm[sk.POSE["left" if side == "right" else "right"]["wrist"], :2] = [0.9, 0.9]
    return {"id": "s", "width": w, "height": h, "error": None,
            "pose": {"landmarks": lm.tolist(), "world": world.tolist()}, "hands": []}


def _hand(d_optical: np.ndarray, wrist_px, mcp_px, score=0.9, w: int = 384, h: int = 288) -> dict:
    world = np.zeros((21, 3))
    world[sk.INDEX_MCP] = [0.01, -0.03, 0.0]
    world[sk.INDEX_TIP] = world[sk.INDEX_MCP] + 0.08 * d_optical / np.linalg.norm(d_optical)
    lm = np.zeros((21, 3))
    lm[sk.HAND_WRIST, :2] = [wrist_px[0] / w, wrist_px[1] / h]
    lm[sk.INDEX_MCP, :2] = [mcp_px[0] / w, mcp_px[1] / h]
    return {"score": score, "label": "Right", "landmarks": lm.tolist(), "world": world.tolist()}


@pytest.mark.parametrize("yaw, pitch", [(0.0, 0.0), (30.0, 10.0), (-120.0, -35.0), (175.0, 60.0)])
def test_forearm_direction_at_the_image_centre_is_exact(yaw, pitch):
    d_opt = to_optical(direction_from_yaw_pitch(yaw, pitch))
    c = sk.forearm(_pose_result(d_opt), K)
    assert c.reason is None and c.detail["side"] == "right"
    assert c.yaw_deg == pytest.approx(yaw, abs=1e-9) and c.pitch_deg == pytest.approx(pitch, abs=1e-9)


def test_line_of_sight_correction():
    # a forearm pointing straight away along the line of sight, seen 20 deg right of the optical axis
    # and 10 deg below it, points 20 deg to the camera's right (yaw -20) and down
    u = K.cx + K.fx * np.tan(np.radians(20.0))
    v = K.cy + K.fy * np.tan(np.radians(10.0))
    c = sk.forearm(_pose_result(np.array([0.0, 0.0, 1.0]), wrist_px=(u, v)), K)
    ray = np.array([(u - K.cx) / K.fx, (v - K.cy) / K.fy, 1.0])
    ray_cam = np.array([ray[2], -ray[0], -ray[1]])
    assert c.yaw_deg == pytest.approx(-20.0, abs=1e-9)
    assert c.pitch_deg == pytest.approx(np.degrees(np.arcsin(-ray_cam[2] / np.linalg.norm(ray_cam))), abs=1e-9)
    # without intrinsics the correction is skipped: straight away from the camera
    c0 = sk.forearm(_pose_result(np.array([0.0, 0.0, 1.0]), wrist_px=(u, v)), None)
    assert (c0.yaw_deg, c0.pitch_deg) == pytest.approx((0.0, 0.0), abs=1e-9)


def test_arm_and_hand_choice_and_reasons():
    d = to_optical(direction_from_yaw_pitch(40.0, 5.0))
    left = sk.forearm(_pose_result(d, side="left"), K)
    assert left.detail["side"] == "left" and left.yaw_deg == pytest.approx(40.0)
    assert sk.forearm(_pose_result(d, vis=0.2), K).reason.startswith("no forearm visible")
    assert sk.forearm({"pose": None, "hands": []}, K).reason == "no person found (pose)"
    # two hands: the one at the lifted arm's wrist is used, however confident the other is
    r = _pose_result(d, wrist_px=(100.0, 80.0))
    near = to_optical(direction_from_yaw_pitch(-60.0, 20.0))
    r["hands"] = [_hand(d, (300.0, 250.0), (300.0, 240.0), score=0.99), _hand(near, (104.0, 78.0), (110.0, 70.0), 0.6)]
    c = sk.index_finger(r, None)
    assert (c.yaw_deg, c.pitch_deg) == pytest.approx((-60.0, 20.0))
    r["pose"] = None  # no pose: the most confident hand
    assert sk.index_finger(r, None).yaw_deg == pytest.approx(40.0)
    r["hands"] = []
    assert sk.index_finger(r, None).reason == "no hand found"


def test_predictions_table_schema():
    d = to_optical(direction_from_yaw_pitch(10.0, -5.0))
    ok = _pose_result(d)
    ok["hands"] = [_hand(d, (192.0, 144.0), (192.0, 144.0))]
    lms = {"results": [ok, {**_pose_result(d), "id": "t", "pose": None},
                       {"id": "u", "width": 0, "height": 0, "error": "image could not be read", "pose": None,
                        "hands": []}]}
    for m in sk.METHODS:
        t = sk.predictions_table(lms, {"s": K, "t": K, "u": K}, m)
        assert tuple(t.columns) == sk.PRED_COLUMNS and list(t["sample_id"]) == ["s", "t", "u"]
        assert t[["x_m_pred", "y_m_pred", "z_m_pred"]].isna().all().all()  # no position from a skeleton
        assert t["yaw_deg_pred"].notna().tolist() == t["reason"].isna().tolist() == [True, False, False]
        assert t.loc[2, "reason"] == "image not read: image could not be read"
        assert t.loc[0, "yaw_deg_pred"] == pytest.approx(10.0) and t.loc[0, "pitch_deg_pred"] == pytest.approx(-5.0)


def test_missing_environment_is_a_one_line_error(tmp_path, monkeypatch):
    monkeypatch.setenv(sk.ENV_VAR, str(tmp_path / "nope" / "python"))
    with pytest.raises(sk.BaselineError, match=r"\./run\.sh baselines"):
        sk.baselines_python()
    r = CliRunner().invoke(app, ["baseline", "skeleton", str(tmp_path / "ds"), "--split", "s", "--out",
                                 str(tmp_path / "o")])
    assert r.exit_code != 0 and not (tmp_path / "o").exists()
    last = [ln for ln in r.output.splitlines() if ln.strip()][-1]
    assert last.startswith("error: ") and "./run.sh baselines" in last and "MediaPipe" in last


@pytest.fixture(scope="module")
def split_dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("skeleton")
    ds = make_dataset(root, {f"s{i}": {"participant": f"P0{i}", "seed": i, "seconds": 1.0} for i in range(1, 3)})
    make_split(ds, "s", SplitConfig(test_participants=("P02",)))
    return ds


def test_dataset_to_predictions_through_a_landmark_process(split_dataset, tmp_path, monkeypatch):
    """The whole command with a stand-in landmark process that answers with each sample's *true*
    direction in MediaPipe's axes (seen along the line of sight to the fingertip): the predictions
    must give back the labels exactly, so axes, ray correction and the schema agree with the labels."""
    from pointdata.splits import load_split

    test = load_split(split_dataset, "s", set="P").test
    answers = {}
    for r in test.itertuples():
        u = r.fx * (-r.y_m / r.x_m) + r.cx  # the fingertip's pixel (camera -> optical -> project)
        v = r.fy * (-r.z_m / r.x_m) + r.cy
        d_opt = to_optical(direction_from_yaw_pitch(r.yaw_deg, r.pitch_deg))
        d_local = sk.ray_rotation(u, v, r.fx, r.fy, r.cx, r.cy).inv().apply(d_opt)
        res = _pose_result(d_local, wrist_px=(u, v))
        res["hands"] = [_hand(d_local, (u, v), (u, v))]
        answers[r.sample_id] = res
    answers[test.sample_id.iloc[0]] = {"width": 384, "height": 288, "error": None, "pose": None, "hands": []}
    (tmp_path / "answers.json").write_text(json.dumps(answers))
    fake = tmp_path / "python"
    fake.write_text(f"#!{sys.executable}\nimport json, sys\nreq, out = sys.argv[-2:]\n"
                    f"ans = json.load(open({str(tmp_path / 'answers.json')!r}))\n"
                    "ims = json.load(open(req))['images']\n"
                    "json.dump({'mediapipe': 'stand-in', 'results': [dict(ans[i['id']], id=i['id']) for i in ims]}, "
                    "open(out, 'w'))\n")
    fake.chmod(fake.stat().st_mode | stat.S_IEXEC)
    monkeypatch.setenv(sk.ENV_VAR, str(fake))
    out = tmp_path / "eval"
    r = CliRunner().invoke(app, ["baseline", "skeleton", str(split_dataset), "--split", "s", "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "no person found (pose): 1" in r.output
    truth = test.set_index("sample_id")
    for m in sk.METHODS:
        p = pd.read_parquet(out / "predictions" / f"{m}.parquet")
        assert tuple(p.columns) == sk.PRED_COLUMNS and len(p) == len(test)
        assert set(p["sample_id"]) == set(test["sample_id"])
        ok = p[p["reason"].isna()].set_index("sample_id")
        assert len(ok) == len(test) - 1
        yaw_err = (ok["yaw_deg_pred"] - truth.loc[ok.index, "yaw_deg"] + 180.0) % 360.0 - 180.0
        assert np.abs(yaw_err).max() < 1e-6
        assert np.abs(ok["pitch_deg_pred"] - truth.loc[ok.index, "pitch_deg"]).max() < 1e-6
    doc = json.loads((out / "baseline.json").read_text())
    assert doc["samples"] == len(test) and doc["predicted"]["mediapipe-forearm"] == len(test) - 1
    assert doc["command"].startswith("pointdata baseline skeleton")
    if sk._evaluator() is None:  # an install without `pointdata evaluate`: the commands to score them
        assert "pointdata evaluate --predictions" in r.output
    else:  # scored into one evaluation folder per method, the missing detection counted with its reason
        for m in sk.METHODS:
            metrics = json.loads((out / m / "metrics.json").read_text())
            assert metrics["yaw_mae_deg"] < 1e-6 and metrics["pitch_mae_deg"] < 1e-6
            assert metrics["n_predicted"] == len(test) - 1 and metrics["n_missing"] == 1
            scored = pd.read_parquet(out / m / "predictions.parquet")
            why = "no person found (pose)" if m == "mediapipe-forearm" else "no hand found"
            assert scored["reason"].dropna().tolist() == [why]


# ------------------------------------------------------------------------- the real model (MediaPipe)

def _photo() -> np.ndarray:
    """Grace Hopper's portrait, shipped with matplotlib (a dependency of both environments)."""
    from matplotlib import cbook

    img = cv2.imread(str(cbook.get_sample_data("grace_hopper.jpg", asfileobj=False)), cv2.IMREAD_COLOR)
    assert img is not None
    return img


@needs_mediapipe
def test_real_photograph_landmarks_and_axes(tmp_path):
    cv2.imwrite(str(tmp_path / "hopper.png"), _photo())
    (tmp_path / "broken.jpg").write_bytes(b"not a jpeg")
    lms = sk.run_mediapipe([("hopper", tmp_path / "hopper.png"), ("broken", tmp_path / "broken.jpg")])
    assert lms["mediapipe"] == "0.10.21"
    hop, broken = lms["results"]
    assert broken["error"] == "image could not be read"
    assert hop["pose"] is not None and (hop["width"], hop["height"]) == (512, 600)
    lm, world = np.asarray(hop["pose"]["landmarks"]), np.asarray(hop["pose"]["world"])
    nose, l_sh, r_sh, l_hip, r_hip = 0, 11, 12, 23, 24
    # a head-and-shoulders portrait: the nose in the upper half, between the shoulders, above them
    assert 0.3 < lm[nose, 0] < 0.7 and lm[nose, 1] < 0.5 and lm[r_sh, 0] < lm[nose, 0] < lm[l_sh, 0]
    assert lm[nose, 1] < lm[l_sh, 1] and lm[nose, 1] < lm[r_sh, 1]
    # the world axes the baseline relies on: x right (her left shoulder is on the image's right and
    # at +x), y down (the nose above the hips), z away from the camera (the face in front of the hips)
    assert world[l_sh, 0] > 0 > world[r_sh, 0]
    assert world[nose, 1] < world[l_sh, 1] < (world[l_hip, 1] + world[r_hip, 1]) / 2 + 0.05
    assert world[nose, 2] < (world[l_hip, 2] + world[r_hip, 2]) / 2
    t = sk.predictions_table(lms, {}, "mediapipe-index-finger")
    assert list(t["reason"]) == ["no hand found", "image not read: image could not be read"]


@needs_mediapipe
def test_rendered_scenes_follow_the_person(tmp_path):
    """The photo pasted into rendered backgrounds at two places: the landmarks move with it; an
    empty rendered scene gives no person, with a reason."""
    from pointdata.session import CameraIntrinsics
    from pointdata.synth.render import make_background

    cam = CameraIntrinsics(width=960, height=720, fx=800.0, fy=800.0, cx=480.0, cy=360.0)
    rng = np.random.default_rng(0)
    person = cv2.resize(_photo(), (256, 300))
    images, offsets = [], [(40, 60), (620, 380)]
    for k, (x, y) in enumerate(offsets):
        bg = make_background(cam, rng)
        bg[y:y + 300, x:x + 256] = person
        cv2.imwrite(str(tmp_path / f"scene{k}.jpg"), bg)
        images.append((f"scene{k}", tmp_path / f"scene{k}.jpg"))
    cv2.imwrite(str(tmp_path / "empty.jpg"), make_background(cam, rng))
    images.append(("empty", tmp_path / "empty.jpg"))
    res = sk.run_mediapipe(images)["results"]
    noses = []
    for r, (x, y) in zip(res[:2], offsets):
        assert r["pose"] is not None, r["id"]
        lm = np.asarray(r["pose"]["landmarks"])
        noses.append((lm[0, 0] * 960 - x, lm[0, 1] * 720 - y))
    # the same nose in the person's own pixels (the copies are 580 px apart; the model jitters a few px)
    assert np.hypot(*np.subtract(noses[0], noses[1])) < 15.0
    assert all(100 < x < 170 and 80 < y < 150 for x, y in noses)  # her nose: (135, 112) in the 256x300 copy
    assert res[2]["pose"] is None and res[2]["hands"] == []
    assert sk.forearm(res[2], None).reason == "no person found (pose)"
