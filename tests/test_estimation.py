"""The estimation task end to end on a tiny synthetic P set: depth + masks -> train -> evaluate; every metric
recomputed from predictions.parquet and samples.parquet alone; bad input."""

from __future__ import annotations

import json
import shutil
import tomllib
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

pytest.importorskip("torch")

from pointdata.cli import app  # noqa: E402
from pointdata.dataset import DatasetInfo, read_samples  # noqa: E402
from pointdata.dataset.writer import write_samples  # noqa: E402
from tests.factories import make_dataset  # noqa: E402

runner = CliRunner()
RECIPES = Path(__file__).resolve().parents[1] / "recipes"


def _recipe(tmp: Path, name: str, **over) -> Path:
    """A smoke recipe shrunk for the test (1 epoch, 36x48): the file under test is the real one."""
    from pointdata.train.recipe import dump_toml

    raw = tomllib.loads((RECIPES / f"{name}.toml").read_text())
    raw.update(epochs=1, batch=8)
    raw["input"].update(height=36, width=48)
    for k, v in over.items():
        raw.setdefault(k, {}).update(v) if isinstance(v, dict) else raw.update({k: v})
    p = tmp / f"{name}.toml"
    p.write_text(dump_toml(raw))
    return p


@pytest.fixture(scope="module")
def pset(tmp_path_factory):
    """Four participants, 9 frames each, with truth masks (COCO import), truth depth and a split."""
    from pointdata.curation.masks import import_masks
    from pointdata.depth import compute_depth

    root = tmp_path_factory.mktemp("est")
    ds = make_dataset(root, {f"e{i}": {"participant": f"P0{i}", "seed": i, "seconds": 0.3} for i in (1, 2, 3, 4)})
    from pointdata.curation.labels import import_labels

    for i in (1, 2, 3, 4):
        import_masks(ds, root / f"e{i}" / "truth" / "masks.json", fmt="coco")
        import_labels(ds, root / f"e{i}" / "truth" / "labels.csv", "csv")
    compute_depth(ds, "truth")
    r = runner.invoke(app, ["split", str(ds), "--name", "main", "--test-fraction", "0.25", "--val-fraction", "0.25",
                            "--seed", "0"])
    assert r.exit_code == 0, r.output
    return ds


@pytest.fixture(scope="module")
def run_c(pset, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("run")
    rec = _recipe(tmp, "smoke-e-pointingnet-C")
    r = runner.invoke(app, ["train", str(rec), "--dataset", str(pset), "--split", "main", "--out", str(tmp / "run")])
    assert r.exit_code == 0, r.output
    return tmp / "run"


def test_train_evaluate_and_recompute_every_metric(pset, run_c, tmp_path):
    run, ev = run_c, tmp_path / "eval"
    r = runner.invoke(app, ["evaluate", str(run), "--dataset", str(pset), "--split", "main", "--side", "test",
                            "--out", str(ev)])
    assert r.exit_code == 0, r.output
    m = json.loads((ev / "metrics.json").read_text())
    pred = pd.read_parquet(ev / "predictions.parquet")
    assert list(pred.columns) == ["sample_id", "reason", "x_m_pred", "y_m_pred", "z_m_pred", "yaw_deg_pred",
                                  "pitch_deg_pred"]
    samples = read_samples(pset).set_index("sample_id")
    done = pred[pred["reason"].isna()]
    t = samples.loc[done["sample_id"]]
    assert m["n_predicted"] == len(done) > 0 and t["label_ok"].all()
    dp = (done[["x_m_pred", "y_m_pred", "z_m_pred"]].to_numpy() - t[["x_m", "y_m", "z_m"]].to_numpy()) * 1000
    e = np.sqrt((dp ** 2).sum(1))
    dyaw = np.abs((done["yaw_deg_pred"].to_numpy() - t["yaw_deg"].to_numpy() + 180) % 360 - 180)
    dpitch = np.abs(done["pitch_deg_pred"].to_numpy() - t["pitch_deg"].to_numpy())
    assert m["position_rmse_mm"] == pytest.approx(np.sqrt((e ** 2).mean()))
    assert m["position_std_mm"] == pytest.approx(e.std())
    assert m["yaw_mae_deg"] == pytest.approx(dyaw.mean()) and m["yaw_std_deg"] == pytest.approx(dyaw.std())
    assert m["pitch_mae_deg"] == pytest.approx(dpitch.mean()) and m["pitch_std_deg"] == pytest.approx(dpitch.std())
    assert m["combined_error"] == pytest.approx(np.sqrt((e ** 2).mean()) / 1000 + np.radians(dyaw.mean() + dpitch.mean()))
    assert sum(b["n"] for b in m["by_distance"]) == len(done)
    assert sum(b["n"] for b in m["by_yaw"]) == len(done)
    # predictions scored from the file alone give the same numbers (evaluate --predictions)
    r = runner.invoke(app, ["evaluate", "--predictions", str(ev / "predictions.parquet"), "--dataset", str(pset),
                            "--split", "main", "--side", "test", "--out", str(tmp_path / "again")])
    assert r.exit_code == 0, r.output
    again = json.loads((tmp_path / "again" / "metrics.json").read_text())
    for k in ("position_rmse_mm", "yaw_mae_deg", "pitch_std_deg", "combined_error", "by_distance", "by_tag"):
        assert again[k] == m[k]
    report = (ev / "report.md").read_text()
    for png in ("estimation_distance.png", "estimation_yaw_polar.png", "estimation_pitch_polar.png"):
        assert png in report and (ev / png).is_file()


def test_yaw_error_is_wrapped_and_missing_rows_keep_their_reason(pset):
    from pointdata.tasks import get_task

    samples = read_samples(pset)
    p = samples[samples["label_ok"]].head(3)
    preds = pd.DataFrame({"sample_id": p["sample_id"], "reason": [None, None, "no arm found"],
                          "x_m_pred": p["x_m"] + [0.003, -0.004, np.nan], "y_m_pred": p["y_m"], "z_m_pred": p["z_m"],
                          "yaw_deg_pred": p["yaw_deg"] + [359.0, -361.0, 0.0], "pitch_deg_pred": p["pitch_deg"] + [2.0, 0, 0]})
    m = get_task("estimation").metrics(preds, samples, root=pset, pred_root=None)
    assert m["n_missing"] == 1 and m["missing_reasons"] == {"no arm found": 1}
    assert m["yaw_mae_deg"] == pytest.approx(1.0)  # +359 and -361 are 1 degree off, not 359
    assert m["position_rmse_mm"] == pytest.approx(np.sqrt((9 + 16) / 2))
    assert m["pitch_mae_deg"] == pytest.approx(1.0)


def test_missing_depth_or_mask_names_samples_and_command(pset, tmp_path):
    ds = tmp_path / "ds"
    shutil.copytree(pset, ds)
    s = read_samples(ds)
    s.loc[s["frame_index"] < 2, "depth"] = None  # two samples of every session: every side lacks some
    write_samples(ds / "samples.parquet", s)
    rec = _recipe(tmp_path, "smoke-e-pointingnet-C")
    r = runner.invoke(app, ["train", str(rec), "--dataset", str(ds), "--split", "main", "--out", str(tmp_path / "r")])
    assert r.exit_code == 1
    assert "pointdata depth" in r.output and "no depth map" in r.output and not (tmp_path / "r").exists()
    out = " ".join(r.output.split())  # the error names how many lack it and the first of them
    assert any(f"(first: {sid})" in out for sid in s.loc[s["frame_index"] < 2, "sample_id"]), r.output
    rec = _recipe(tmp_path, "smoke-e-pointingnet-IB", task={"mask": "predicted"})
    r = runner.invoke(app, ["train", str(rec), "--dataset", str(ds), "--split", "main", "--out", str(tmp_path / "r")])
    assert r.exit_code == 1 and "pointdata predict-masks RUN_S" in r.output and "no predicted mask" in r.output
    rec = _recipe(tmp_path, "smoke-e-pointingnet-C", input={"channels": 4})
    r = runner.invoke(app, ["train", str(rec), "--dataset", str(ds), "--split", "main", "--out", str(tmp_path / "r")])
    assert r.exit_code == 1 and "input.channels" in r.output and "7 channels" in r.output


def test_depth_of_the_wrong_size(pset, tmp_path):
    ds = tmp_path / "ds"
    shutil.copytree(pset, ds)
    from pointdata.splits import load_split

    bad = load_split(ds, "main", set="P").train.iloc[0]
    cv2.imwrite(str(ds / bad["depth"]), np.full((100, 120), 1500, np.uint16))
    rec = _recipe(tmp_path, "smoke-e-pointingnet-ID")
    r = runner.invoke(app, ["train", str(rec), "--dataset", str(ds), "--split", "main", "--out", str(tmp_path / "r")])
    assert r.exit_code == 1
    assert bad["depth"] in r.output and "120x100" in r.output and "384x288" in r.output
    assert not (tmp_path / "r").exists()


def test_evaluate_on_a_side_without_p_samples(pset, run_c, tmp_path):
    from pointdata.splits import load_split

    ds = tmp_path / "ds"
    shutil.copytree(pset, ds)
    s = read_samples(ds)
    s.loc[s["participant"].isin(set(load_split(ds, "main").test["participant"])), "label_ok"] = False
    write_samples(ds / "samples.parquet", s)
    r = runner.invoke(app, ["evaluate", str(run_c), "--dataset", str(ds), "--split", "main", "--side", "test",
                            "--out", str(tmp_path / "ev")])
    assert r.exit_code == 1 and "holds no P samples" in r.output and not (tmp_path / "ev").exists()


def _train(pset, tmp, name, **over):
    run = tmp / name
    r = runner.invoke(app, ["train", str(_recipe(tmp, name, **over)), "--dataset", str(pset), "--split", "main",
                            "--out", str(run)])
    assert r.exit_code == 0, r.output
    return run


def test_predict_pipeline_on_a_dataset_and_a_video(pset, run_c, tmp_path):

    run_s = _train(pset, tmp_path, "smoke-s-unet")
    run_h = _train(pset, tmp_path, "smoke-h-cnn-seg")
    out = tmp_path / "pred.parquet"
    r = runner.invoke(app, ["predict", str(run_s), str(run_h), str(run_c), str(pset), "--out", str(out),
                            "--camera-height", "1.2", "--rrd", str(tmp_path / "p.rrd")])
    assert r.exit_code == 0, r.output
    t = pd.read_parquet(out)
    n = len(read_samples(pset))
    assert len(t) == n  # every frame is a row
    assert set(t.columns) >= {"frame", "time_s", "p_pointing", "x_m", "y_m", "z_m", "yaw_deg", "pitch_deg",
                              "target_x_m", "reason"}
    est = t["x_m"].notna()
    assert (t.loc[~est, "reason"].notna()).all() and t.loc[est, "reason"].isna().all()
    assert t.loc[t["reason"] == "no arm found", "p_pointing"].isna().all()
    assert t.loc[t["reason"] == "not pointing", "p_pointing"].lt(0.5).all()
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["fps"] > 0 and meta["frames"] == n and "frames/s" in r.output
    assert meta["score"]["recognition_n"] == n and (tmp_path / "p.rrd").stat().st_size > 0
    if est.any():  # the floor target is the existing geometry applied to the estimate
        from pointdata.geometry import floor_target

        row = t[est].iloc[0]
        g = floor_target(np.array([[row.x_m, row.y_m, row.z_m]]), np.array([row.yaw_deg]), np.array([row.pitch_deg]), 1.2)[0]
        assert np.allclose([row.target_x_m, row.target_y_m, row.target_z_m], g, equal_nan=True)
    # a video: the E run reads depth, a video has none stored -> a clear error; an unreadable video too
    video = tmp_path / "v.avi"
    w = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (384, 288))
    for _, row in read_samples(pset).head(4).iterrows():
        w.write(cv2.imread(str(pset / row["image"])))
    w.release()
    r = runner.invoke(app, ["predict", str(run_s), str(run_h), str(run_c), str(video), "--out", str(tmp_path / "v.parquet")])
    assert r.exit_code == 1 and "--depth-provider" in r.output and not (tmp_path / "v.parquet").exists()
    run_i = _train(pset, tmp_path, "smoke-e-pointingnet-IB")
    r = runner.invoke(app, ["predict", str(run_s), str(run_h), str(run_i), str(video), "--out", str(tmp_path / "v.parquet")])
    assert r.exit_code == 0, r.output
    assert len(pd.read_parquet(tmp_path / "v.parquet")) == 4
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"not a video at all")
    r = runner.invoke(app, ["predict", str(run_s), str(run_h), str(run_i), str(bad), "--out", str(tmp_path / "b.parquet")])
    assert r.exit_code == 1 and "OpenCV cannot read" in r.output and "bad.mp4" in r.output


def test_study_grid_writes_cells_and_heatmaps(pset, tmp_path):
    s = _recipe(tmp_path, "smoke-s-unet")
    e = _recipe(tmp_path, "smoke-e-pointingnet-IB", task={"mask": "predicted"})
    ds = tmp_path / "ds"
    shutil.copytree(pset, ds)
    out = tmp_path / "study"
    r = runner.invoke(app, ["study", str(s), str(e), "--dataset", str(ds), "--split", "main", "--ns", "3,0", "--np",
                            "4", "--out", str(out)])
    assert r.exit_code == 0, r.output
    t = pd.read_csv(out / "study.csv")
    from pointdata.splits import load_split

    n_train_s = len(load_split(ds, "main", set="S").train)
    assert list(t["n_s"]) == [3, n_train_s] and list(t["n_p"]) == [4, 4]
    assert t["position_rmse_mm"].notna().all()
    for name in ("yaw", "pitch", "position"):
        assert (out / f"heatmap_{name}.png").stat().st_size > 0
    # each cell trained on exactly its subset (the run records its sides' sizes)
    run = json.loads((Path(t["run_e"][0]) / "run.json").read_text())
    assert run["counts"]["train"] == 4
    assert DatasetInfo.load(ds).predicted_masks["run"].endswith(f"s-ns{n_train_s}")


def test_loader_flips_every_plane_with_the_image_and_jitters_i_only(pset, tmp_path):
    """The engine's loader on C at the stored size (decoded straight into the batch) and resized: a flipped item
    has its image, depth and mask planes mirrored together and y / yaw negated; the photometric augmentation
    (on the batch, in model_input) leaves D and B exactly as without it; D / B equal the CPU rendering; a batch
    is the same built in place, item by item, or in loader threads, and for the same seed."""
    import torch
    from torch.utils.data import default_collate

    from pointdata.depth import depth_to_u8
    from pointdata.estimation.channels import INFERNO_NORM
    from pointdata.splits import load_split
    from pointdata.tasks import Stored, TaskError, get_task
    from pointdata.train.data import TaskDataset, model_input
    from pointdata.train.engine import make_loader
    from pointdata.train.recipe import AugmentConfig, load_recipe

    def same(a, b):
        if isinstance(a, dict):
            return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
        if isinstance(a, torch.Tensor):
            return a.dtype == b.dtype and a.shape == b.shape and bool((a == b).all())
        return a == b

    frame = load_split(pset, "main", set="P").train
    h0, w0 = int(frame["height"].iloc[0]), int(frame["width"].iloc[0])
    task, cpu = get_task("estimation"), torch.device("cpu")
    enc = DatasetInfo.load(pset).depth["encoding"]
    for hw in ((h0, w0), (h0 // 2, w0 // 2)):
        r = load_recipe(RECIPES / "smoke-e-pointingnet-C.toml").replace(task={"inputs": "C", "mask": "annotated"})
        r = r.replace(input=r.input.__class__(height=hw[0], width=hw[1], channels=7),
                      augment=AugmentConfig(hflip=1.0, color_jitter=0.3, blur=1.0, cutout=1.0))
        tr, ev = TaskDataset(pset, frame, r, task, train=True), TaskDataset(pset, frame, r, task, train=False)
        idx = list(range(min(6, len(tr))))
        b, e = tr.batch(idx), ev.batch(idx)
        assert same(b, default_collate([tr[i] for i in idx]))
        assert same(b, TaskDataset(pset, frame, r, task, train=True).batch(idx))  # same seed, same batch
        assert torch.equal(b["image"], e["image"].flip(2))
        for k in ("depth", "b"):
            assert torch.equal(b["planes"][k], e["planes"][k].flip(2)), k
        assert torch.allclose(b["target"][:, [1, 3]], -e["target"][:, [1, 3]]) and torch.equal(b["target"][:, [0, 2, 4]],
                                                                                              e["target"][:, [0, 2, 4]])
        xt, xe = model_input(b, r, cpu), model_input(e, r, cpu)
        assert torch.equal(xt[:, 3:], xe[:, 3:].flip(3))  # photometric: I only
        assert not torch.allclose(xt[:, :3], xe[:, :3].flip(3), atol=1e-3)
        if hw == (h0, w0):
            row = ev.rows[0]
            d = INFERNO_NORM[depth_to_u8(cv2.imread(str(pset / row["depth"]), cv2.IMREAD_UNCHANGED), enc)]
            assert np.array_equal(xe[0, 3:6].permute(1, 2, 0).numpy(), d)
            m = cv2.imread(str(pset / row["mask"]), cv2.IMREAD_GRAYSCALE) > 127
            assert np.array_equal(xe[0, 6].numpy(), m.astype(np.float32))
        threaded = list(make_loader(tr, r.replace(workers=2), idx[::-1], batch=4))
        assert all(same(x, y) for x, y in zip(threaded, make_loader(tr, r, idx[::-1], batch=4)))
    # a stored file that cannot be decoded into the batch is read the usual way, whose error names it
    bad = tmp_path / "bad.jpg"
    bad.write_bytes(b"not a jpeg")
    s = Stored(bad, cv2.IMREAD_COLOR, "image", "x", size=(w0, h0))
    assert not s.read_into(np.empty((h0, w0, 3), np.uint8))
    with pytest.raises(TaskError, match="image missing or unreadable") as err:
        s.read()
    assert str(bad) in str(err.value)


def test_segmentation_loader_flips_the_mask_target_with_the_image(pset, tmp_path):
    """The S loader: the mask decoded straight into the batch (stored size) or resized into it, flipped there with
    the image, thresholded in place into the target (no copy); every array equal to the item-by-item path's
    (decode, resize, flip, threshold, default_collate). A mask file of another size than the batch's row is not
    decoded into it."""
    import torch
    from torch.utils.data import default_collate

    from pointdata.splits import load_split
    from pointdata.tasks import Stored, get_task
    from pointdata.train.data import TaskDataset
    from pointdata.train.recipe import AugmentConfig, load_recipe

    frame = load_split(pset, "main", set="S").train
    h0, w0 = int(frame["height"].iloc[0]), int(frame["width"].iloc[0])
    task = get_task("segmentation")
    idx = list(range(min(4, len(frame))))
    for hw in ((h0, w0), (h0 // 2, w0 // 2 + 3)):
        r = load_recipe(RECIPES / "smoke-s-unet.toml")
        r = r.replace(input=r.input.__class__(height=hw[0], width=hw[1]), augment=AugmentConfig(hflip=0.5, color_jitter=0.3))
        tr = TaskDataset(pset, frame, r, task, train=True)
        flips = [bool(tr.uniforms(i)[0] < 0.5) for i in idx]
        assert any(flips) and not all(flips)  # both paths of the batch: flipped and not
        b, items = tr.batch(idx), default_collate([tr[i] for i in idx])
        assert b.keys() == items.keys()
        for k in b:
            assert b[k].dtype == items[k].dtype and torch.equal(b[k], items[k]), (hw, k)
        assert b["target"].shape == (len(idx), 1, *hw) and b["target"].dtype == torch.uint8 and int(b["target"].max()) == 1
        r1 = r.replace(augment=AugmentConfig(hflip=1.0))
        f, e = TaskDataset(pset, frame, r1, task, train=True).batch(idx), TaskDataset(pset, frame, r1, task, train=False).batch(idx)
        assert torch.equal(f["image"], e["image"].flip(2)) and torch.equal(f["target"], e["target"].flip(3))
        m = cv2.imread(str(pset / frame["mask"].iloc[0]), cv2.IMREAD_GRAYSCALE)
        m = cv2.resize(m, hw[::-1], interpolation=cv2.INTER_NEAREST) if m.shape != hw else m
        assert np.array_equal(e["target"][0, 0].numpy(), (m > 127).astype(np.uint8))
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), np.zeros((h0 // 2, w0 // 2), np.uint8))
    assert not Stored(small, cv2.IMREAD_GRAYSCALE, "mask", "x", ndim=2).read_into(np.empty((h0, w0), np.uint8))


def test_a_trained_smoke_e_learns_past_the_constant_predictor(pset, tmp_path):
    """The failure this guards against: a model that ends at the mean (targets, flips or scaling broken) scores
    like the constant predictor. Scored on the samples it trained on: the fixture is too small to generalise."""
    run = _train(pset, tmp_path, "smoke-e-pointingnet-C", epochs=12, data={"val": ""})  # no validation: cheaper
    r = runner.invoke(app, ["evaluate", str(run), "--dataset", str(pset), "--split", "main", "--side", "train",
                            "--out", str(tmp_path / "ev")])
    assert r.exit_code == 0, r.output
    m = json.loads((tmp_path / "ev" / "metrics.json").read_text())
    t = m["trivial"]
    assert m["yaw_mae_deg"] < 0.5 * t["yaw_mae_deg"], (m["yaw_mae_deg"], t)
    assert m["position_rmse_mm"] < 0.5 * t["position_rmse_mm"], (m["position_rmse_mm"], t)
    assert m["pitch_mae_deg"] < 0.5 * t["pitch_mae_deg"], (m["pitch_mae_deg"], t)
