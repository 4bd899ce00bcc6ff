"""Training and evaluation machinery: recipes, engine (checkpoints, resume, determinism, DDP), evaluate, report."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from pointdata.cli import app
from tests.models_helpers import RECIPES, shrunk_recipe, tiny_dataset

torch = pytest.importorskip("torch")
runner = CliRunner()
REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    return tiny_dataset(tmp_path_factory.mktemp("models-ds"))


@pytest.fixture(scope="module")
def runs(ds, tmp_path_factory):
    """One trained S run and two H runs (w/ and w/o segmentation) shared by the tests below."""
    base = tmp_path_factory.mktemp("runs")
    out = {}
    for name in ("smoke-s-pointingnet", "smoke-h-cnn-seg", "smoke-h-cnn-noseg"):
        rec = shrunk_recipe(name, base / f"{name}.toml")
        res = runner.invoke(app, ["train", str(rec), "--dataset", str(ds), "--split", "main", "--out", str(base / name), "-q"])
        assert res.exit_code == 0, res.output
        out[name] = base / name
    return out


def _recompute_s(preds: pd.DataFrame, ds: Path, eval_dir: Path) -> dict:
    import cv2

    samples = pd.read_parquet(ds / "samples.parquet").set_index("sample_id")
    done = preds[preds["reason"].isna()]
    ious, inter_sum, union_sum = [], 0, 0
    for sid, mp in zip(done["sample_id"], done["mask_pred"]):
        t = cv2.imread(str(ds / samples.at[sid, "mask"]), cv2.IMREAD_GRAYSCALE) > 127
        p = cv2.imread(str(eval_dir / mp), cv2.IMREAD_GRAYSCALE) > 127
        i, u = int((t & p).sum()), int((t | p).sum())
        ious.append(1.0 if u == 0 else i / u)
        inter_sum += i
        union_sum += u
    return {"iou_mean": float(np.mean(ious)), "iou_pooled": inter_sum / union_sum if union_sum else 1.0,
            "n_missing": int(preds["reason"].notna().sum())}


def _recompute_h(preds: pd.DataFrame, ds: Path) -> dict:
    samples = pd.read_parquet(ds / "samples.parquet").set_index("sample_id")
    done = preds[preds["reason"].isna()]
    y = samples.loc[done["sample_id"], "pointing"].astype(bool).to_numpy()
    p = done["pred_pointing"].astype(bool).to_numpy()
    tp, tn = int((y & p).sum()), int((~y & ~p).sum())
    fp, fn = int((~y & p).sum()), int((y & ~p).sum())
    return {"accuracy": (tp + tn) / len(y), "confusion": [[tn, fp], [fn, tp]],
            "precision": tp / (tp + fp) if tp + fp else None, "recall": tp / (tp + fn) if tp + fn else None}


def test_train_writes_the_run_and_evaluate_scores_it(runs, ds, tmp_path):
    from pointdata.train.recipe import load_recipe

    s = runs["smoke-s-pointingnet"]
    assert load_recipe(s / "recipe.toml").model.name == "pointingnet-s"
    m = pd.read_csv(s / "metrics.csv")
    assert list(m["epoch"]) == [1, 2] and {"train_loss", "val_loss", "val_iou_mean", "val_iou_pooled", "lr"} <= set(m.columns)
    doc = json.loads((s / "run.json").read_text())  # best.pt by val iou_pooled (all background scores 0 on it)
    assert doc["metric"] == "iou_pooled" and doc["best_epoch"] == int(m["epoch"][m["val_iou_pooled"].idxmax()])
    ck = torch.load(s / "checkpoints" / "best.pt", weights_only=True)
    assert ck["recipe"]["model"]["name"] == "pointingnet-s" and set(ck["fingerprints"]) == {"train", "val", "test"}
    assert (s / "checkpoints" / "last.pt").is_file() and json.loads((s / "run.json").read_text())["status"] == "done"

    ev = tmp_path / "eval-s"
    res = runner.invoke(app, ["evaluate", str(s), "--dataset", str(ds), "--split", "main", "--side", "test", "--out", str(ev), "-q"])
    assert res.exit_code == 0, res.output
    metrics = json.loads((ev / "metrics.json").read_text())
    preds = pd.read_parquet(ev / "predictions.parquet")
    test_ids = pd.read_parquet(ds / "splits" / "main.parquet").query("side == 'test'")["sample_id"]
    assert set(preds["sample_id"]) == set(test_ids) and preds["mask_pred"].notna().all()
    again = _recompute_s(preds, ds, ev)  # every number from predictions.parquet + the dataset alone
    assert metrics["iou_mean"] == pytest.approx(again["iou_mean"]) and metrics["iou_pooled"] == pytest.approx(again["iou_pooled"])
    assert metrics["n_missing"] == 0 and (ev / "report.md").read_text().count("IoU") >= 1
    assert (ev / "segmentation.png").stat().st_size > 1000

    for name in ("smoke-h-cnn-seg", "smoke-h-cnn-noseg"):
        ev = tmp_path / f"eval-{name}"
        res = runner.invoke(app, ["evaluate", str(runs[name]), "--dataset", str(ds), "--split", "main", "--out", str(ev), "-q"])
        assert res.exit_code == 0, res.output
        metrics = json.loads((ev / "metrics.json").read_text())
        preds = pd.read_parquet(ev / "predictions.parquet")
        again = _recompute_h(preds, ds)
        assert metrics["accuracy"] == pytest.approx(again["accuracy"]) and metrics["confusion"] == again["confusion"]
        assert metrics["precision"] == (pytest.approx(again["precision"]) if again["precision"] is not None else None)
        assert sum(r["n"] for r in metrics["by_distance"]) == metrics["n_predicted"]
        p = preds.set_index("sample_id")
        for tag, tm in metrics["by_tag"].items():  # per-tag breakdown, recomputed
            samples = pd.read_parquet(ds / "samples.parquet")
            ids = samples[samples["tags"].apply(lambda t, tag=tag: tag in list(t))]["sample_id"]
            sub = preds[preds["sample_id"].isin(ids)]
            assert tm["n"] == len(sub) and tm["accuracy"] == pytest.approx(_recompute_h(sub, ds)["accuracy"])
        assert ((p["p_pointing"] >= 0.5) == p["pred_pointing"]).all()

    rep = runner.invoke(app, ["report", str(tmp_path / "eval-s"), str(tmp_path / "eval-smoke-h-cnn-seg"),
                              str(tmp_path / "eval-smoke-h-cnn-noseg"), "--out", str(tmp_path / "report")])
    assert rep.exit_code == 0, rep.output
    text = (tmp_path / "report" / "report.md").read_text()
    assert "Table 3" in text and "Table 4" in text and "pointdata evaluate" in text
    assert "smoke-h-cnn-seg" in text and (tmp_path / "report" / "table-recognition.png").is_file()


def test_same_seed_same_numbers_and_resume_after_kill9(ds, tmp_path):
    rec = shrunk_recipe("smoke-h-cnn-seg", tmp_path / "r.toml", epochs=3)
    from pointdata.train.engine import train

    a = train(rec, ds, "main", tmp_path / "a", progress=False)
    # a separate process killed with SIGKILL as soon as its first checkpoint is on disk
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen([sys.executable, "-m", "pointdata.cli", "train", str(rec), "--dataset", str(ds), "--split",
                             "main", "--out", str(tmp_path / "b"), "-q"], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    t0 = time.time()
    while not (tmp_path / "b" / "checkpoints" / "last.pt").exists() and proc.poll() is None and time.time() - t0 < 120:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not list(tmp_path.glob(".b.staging-*"))
    res = runner.invoke(app, ["train", "--resume", str(tmp_path / "b"), "-q"])
    assert res.exit_code == 0, res.output
    ma, mb = pd.read_csv(tmp_path / "a" / "metrics.csv"), pd.read_csv(tmp_path / "b" / "metrics.csv")
    cols = ["epoch", "train_loss", "val_loss", "val_accuracy", "lr"]
    pd.testing.assert_frame_equal(ma[cols], mb[cols])
    wa = torch.load(tmp_path / "a" / "checkpoints" / "last.pt", weights_only=True)["model"]
    wb = torch.load(tmp_path / "b" / "checkpoints" / "last.pt", weights_only=True)["model"]
    assert all(torch.equal(wa[k], wb[k]) for k in wa)


def test_ddp_under_torchrun_gloo_two_processes(ds, tmp_path):
    rec = shrunk_recipe("smoke-h-cnn-seg", tmp_path / "r.toml", epochs=1)
    env = dict(os.environ, PYTHONPATH=str(REPO), OMP_NUM_THREADS="1")
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc-per-node", "2", "--master-port", "29517",
           "-m", "pointdata.cli", "train", str(rec), "--dataset", str(ds), "--split", "main", "--out", str(tmp_path / "ddp"), "-q"]
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    doc = json.loads((tmp_path / "ddp" / "run.json").read_text())
    assert doc["world_size"] == 2 and doc["status"] == "done"
    assert len(pd.read_csv(tmp_path / "ddp" / "metrics.csv")) == 1
    assert p.stdout.count("trained 1 epochs") == 1  # rank 0 reports


def test_bad_inputs_are_one_line_errors_and_leave_no_run(runs, ds, tmp_path):
    rec = shrunk_recipe("smoke-s-unet", tmp_path / "r.toml")

    def train_err(recipe, *extra, out="x"):
        res = runner.invoke(app, ["train", str(recipe), "--dataset", str(ds), "--split", "main", "--out", str(tmp_path / out), "-q", *extra])
        assert res.exit_code == 1, res.output
        assert not (tmp_path / out).exists() and not list(tmp_path.glob(f".{out}.staging-*"))
        return res.output.strip()

    bad = tmp_path / "bad.toml"
    bad.write_text(rec.read_text().replace("[optim]", "[optim]\nlearning_rate = 0.1"))
    assert "bad.toml [optim.learning_rate]: unknown key" in train_err(bad)
    bad.write_text(rec.read_text().replace("epochs = 2", 'epochs = "two"'))
    assert "bad.toml [epochs]: expected int, got str" in train_err(bad)
    bad.write_text(rec.read_text().replace('"depth" = 3', '"depth" = 3\nheads = 2'))
    assert "[model.params.heads]: unknown parameter of model 'unet'" in train_err(bad)
    bad.write_text(rec.read_text().replace('task = "segmentation"', 'task = "counting"'))
    assert "[data.task]: unknown task 'counting'" in train_err(bad)
    bad.write_text(rec.read_text().replace('name = "unet"', 'name = "unet"\npretrained = "/nonexistent/unet.pth"'))
    assert "has no pretrained backbone" in train_err(bad)
    bad.write_text(rec.read_text().replace('task = "segmentation"', 'task = "segmentation"\nval = "holdout"'))
    assert "[data.val]: no side 'holdout'" in train_err(bad)

    # a set with no samples on a side (here: none matching [data] where): names the set and what makes it
    bad.write_text(rec.read_text().replace('task = "segmentation"', 'task = "segmentation"\nwhere = "participant == \'nobody\'"'))
    msg = train_err(bad)
    assert "[data.train]: side 'train' of split 'main' holds no S samples: no masks (pointdata masks import)" in msg

    # the same for H: a side with no pointing labels names the labels import
    hrec = shrunk_recipe("smoke-h-cnn-seg", tmp_path / "h.toml")
    bad.write_text(hrec.read_text().replace('task = "recognition"', 'task = "recognition"\nwhere = "participant == \'nobody\'"'))
    assert "holds no H samples: no pointing labels (pointdata labels import)" in train_err(bad)
    # loss parameters are checked against the loss: bce has no dice weight, bce_dice's must be >= 0
    bad.write_text(rec.read_text().replace('name = "bce_dice"', 'name = "bce"').replace("[loss.params]", "[loss.params]\ndice_weight = 1.0"))
    assert "[loss.params.dice_weight]: unknown key" in train_err(bad)
    bad.write_text(rec.read_text().replace('name = "bce"', 'name = "bce_dice"').replace("[loss.params]", "[loss.params]\ndice_weight = -1.0"))
    assert "[loss.params.dice_weight]: must be >= 0" in train_err(bad)

    # a split without the side the recipe names: a split with no validation participants
    from pointdata.splits import make_split

    make_split(ds, "noval", test_fraction=0.25, val_fraction=0.0, seed=0)
    res = runner.invoke(app, ["train", str(rec), "--dataset", str(ds), "--split", "noval", "--out", str(tmp_path / "y"), "-q"])
    assert res.exit_code == 1 and "[data.val]: split 'noval'" in res.output and "no samples on side 'val'" in res.output
    assert not (tmp_path / "y").exists()

    # a run folder that exists is not overwritten
    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / "keep").write_text("x")
    res = runner.invoke(app, ["train", str(rec), "--dataset", str(ds), "--split", "main", "--out", str(tmp_path / "taken"), "-q"])
    assert res.exit_code == 1 and "not empty" in res.output and (tmp_path / "taken" / "keep").read_text() == "x"

    # checkpoints: tampered, garbage, of another model
    import shutil

    run = tmp_path / "run-copy"
    shutil.copytree(runs["smoke-s-pointingnet"], run)
    ck = torch.load(run / "checkpoints" / "best.pt", weights_only=True)
    k = next(k for k, v in ck["model"].items() if v.dtype == torch.float32)
    ck["model"][k] = ck["model"][k] + 1.0
    torch.save(ck, run / "checkpoints" / "best.pt")
    ev = ["--dataset", str(ds), "--split", "main", "--out", str(tmp_path / "ev"), "-q"]
    res = runner.invoke(app, ["evaluate", str(run), *ev])
    assert res.exit_code == 1 and "best.pt [model_sha256]: checkpoint weights do not match" in res.output
    (run / "checkpoints" / "best.pt").write_bytes(b"not a zip")
    res = runner.invoke(app, ["evaluate", str(run), *ev])
    assert res.exit_code == 1 and "best.pt: not a readable checkpoint" in res.output
    shutil.copyfile(runs["smoke-h-cnn-seg"] / "checkpoints" / "best.pt", run / "checkpoints" / "best.pt")
    res = runner.invoke(app, ["evaluate", str(run), *ev])
    assert res.exit_code == 1 and "checkpoint is of model 'pointing-cnn'" in res.output
    assert not (tmp_path / "ev").exists()
    # an arbitrary pickle is never unpickled (weights_only): a class instance in the file is refused
    import pickle

    (run / "checkpoints" / "best.pt").write_bytes(pickle.dumps(Path("x")))
    res = runner.invoke(app, ["evaluate", str(run), *ev])
    assert res.exit_code == 1 and "not a readable checkpoint" in res.output


def test_dataset_changed_since_the_run_is_refused(runs, ds, tmp_path):
    import shutil

    import cv2

    copy = tmp_path / "ds"
    shutil.copytree(ds, copy)
    run = tmp_path / "run"
    shutil.copytree(runs["smoke-s-pointingnet"], run)
    doc = json.loads((run / "run.json").read_text())
    doc["dataset"] = str(copy.resolve())
    (run / "run.json").write_text(json.dumps(doc))
    samples = pd.read_parquet(copy / "samples.parquet")
    test_ids = pd.read_parquet(copy / "splits" / "main.parquet").query("side == 'test'")["sample_id"]
    row = samples[samples["sample_id"].isin(test_ids) & samples["mask"].notna()].iloc[0]
    m = cv2.imread(str(copy / row["mask"]), cv2.IMREAD_GRAYSCALE)
    cv2.imwrite(str(copy / row["mask"]), 255 - m)  # a corrected mask, after the run
    res = runner.invoke(app, ["evaluate", str(run), "--dataset", str(copy), "--split", "main", "--out", str(tmp_path / "ev"), "-q"])
    assert res.exit_code == 1 and "[test]: side 'test' changed since the run" in res.output
    assert not (tmp_path / "ev").exists()

    # resuming a run whose training samples changed is refused before anything in RUN is touched
    train_ids = pd.read_parquet(copy / "splits" / "main.parquet").query("side == 'train'")["sample_id"]
    row = samples[samples["sample_id"].isin(train_ids) & samples["mask"].notna()].iloc[0]
    cv2.imwrite(str(copy / row["mask"]), 255 - cv2.imread(str(copy / row["mask"]), cv2.IMREAD_GRAYSCALE))
    before = {f: f.read_bytes() for f in run.rglob("*") if f.is_file()}
    res = runner.invoke(app, ["train", "--resume", str(run), "-q"])
    assert res.exit_code == 1 and "[data.train]: the train samples changed since the run started" in res.output
    assert {f: f.read_bytes() for f in run.rglob("*") if f.is_file()} == before


def test_s_evaluated_at_another_input_size_is_scored_at_the_stored_size(runs, ds, tmp_path):
    """An S run whose [input] differs from the stored size (larger and smaller): its predicted masks are written at
    the stored size and scored against the stored truth (as docs/models.md's smoke rows at 96x128 on a set stored
    at 192x256)."""
    import dataclasses
    import shutil

    import cv2

    from pointdata.evaluate import evaluate_run
    from pointdata.train.engine import read_run

    samples = pd.read_parquet(ds / "samples.parquet").set_index("sample_id")
    for h, w in ((96, 128), (32, 32)):
        run = tmp_path / f"run-{h}x{w}"
        shutil.copytree(runs["smoke-s-pointingnet"], run)
        recipe, _ = read_run(run)
        (run / "recipe.toml").write_text(recipe.replace(input=dataclasses.replace(recipe.input, height=h, width=w)).to_toml())
        ev = tmp_path / f"eval-{h}x{w}"
        metrics = evaluate_run(run, ds, "main", side="test", out=ev, progress=False).metrics
        preds = pd.read_parquet(ev / "predictions.parquet")
        assert len(preds) and preds["mask_pred"].notna().all()
        for sid, mp in zip(preds["sample_id"], preds["mask_pred"]):
            shape = cv2.imread(str(ev / mp), cv2.IMREAD_GRAYSCALE).shape
            assert shape == (samples.at[sid, "height"], samples.at[sid, "width"]) != (h, w)
        again = _recompute_s(preds, ds, ev)
        assert metrics["iou_mean"] == pytest.approx(again["iou_mean"]) and metrics["iou_pooled"] == pytest.approx(again["iou_pooled"])


def test_s_prediction_min_area_counts_stored_pixels():
    """min_area is a share of the stored image, applied after the prediction is resized to the stored size: a 2x2
    blob at half size is 16 stored pixels, kept by a 10-pixel floor and dropped by a 17-pixel one."""
    from pointdata.tasks import get_task
    from pointdata.tasks.segmentation import SegmentationOptions

    task = get_task("segmentation")
    out = torch.full((1, 1, 24, 32), -10.0)
    out[0, 0, 5:7, 9:11] = 10.0
    frame = pd.DataFrame([{"sample_id": "s0", "width": 64, "height": 48, "image": "images/a.jpg"}])
    batch = {"index": torch.tensor([0])}
    for px, kept in ((10, 16), (17, 0)):
        (row,) = task.predict(out, batch, frame, SegmentationOptions(threshold=0.5, min_area=px / (64 * 48)))
        assert row["_mask"].shape == (48, 64) and int((row["_mask"] > 0).sum()) == kept
        if kept:
            assert (row["_mask"][10:14, 18:22] == 255).all()


def test_evaluate_external_predictions_counts_missing(ds, tmp_path):
    split = pd.read_parquet(ds / "splits" / "main.parquet")
    samples = pd.read_parquet(ds / "samples.parquet").merge(split, on="sample_id")
    test = samples[(samples["side"] == "test") & samples["pointing"].notna()].reset_index(drop=True)
    rng = np.random.default_rng(0)
    p = rng.uniform(size=len(test))
    df = pd.DataFrame({"sample_id": test["sample_id"], "p_pointing": p, "pred_pointing": pd.array(p >= 0.5, dtype="boolean"),
                       "reason": None})
    df.loc[:2, "p_pointing"] = np.nan
    df.loc[:2, "pred_pointing"] = pd.NA
    df.loc[:2, "reason"] = "no hand found"
    df = df.iloc[:-2]  # two samples the baseline never listed
    f = tmp_path / "baseline.parquet"
    df.to_parquet(f)
    out = tmp_path / "ev"
    res = runner.invoke(app, ["evaluate", "--predictions", str(f), "--dataset", str(ds), "--split", "main", "--side", "test",
                              "--out", str(out), "--label", "coin flip"])
    assert res.exit_code == 0, res.output
    m = json.loads((out / "metrics.json").read_text())
    assert m["task"] == "recognition" and m["n"] == len(test) and m["n_missing"] == 5
    assert m["missing_reasons"] == {"no hand found": 3, "not in the predictions file": 2}
    kept = df.iloc[3:]
    y = test.set_index("sample_id").loc[kept["sample_id"], "pointing"].astype(bool).to_numpy()
    assert m["accuracy"] == pytest.approx(float((y == kept["pred_pointing"].astype(bool).to_numpy()).mean()))
    # a row for a sample that is not on the side is an error
    other = samples[samples["side"] == "train"]["sample_id"].iloc[0]
    pd.concat([df, pd.DataFrame([{"sample_id": other, "p_pointing": 0.1, "pred_pointing": False}])]).to_parquet(f)
    res = runner.invoke(app, ["evaluate", "--predictions", str(f), "--dataset", str(ds), "--split", "main", "--out",
                              str(tmp_path / "ev2")])
    assert res.exit_code == 1 and "not H samples on side 'test'" in res.output and not (tmp_path / "ev2").exists()
    pd.DataFrame({"sample_id": ["a"], "score": [1.0]}).to_parquet(f)
    res = runner.invoke(app, ["evaluate", "--predictions", str(f), "--dataset", str(ds), "--split", "main", "--out",
                              str(tmp_path / "ev3")])
    assert res.exit_code == 1 and "matches no task" in res.output


def test_channel_shuffle_permutes_rgb_per_item_and_leaves_the_other_draws_as_they_were():
    from pointdata.train.data import CHANNEL_PERMS, PHOTO_LEN, draws, photo_params, photometric
    from pointdata.train.recipe import AugmentConfig

    u = draws(3, 1, 64)
    assert u.shape == (64, 11) and np.array_equal(u[:, :9], np.random.default_rng([3, 1, 11]).random((64, 9)))
    assert photo_params(AugmentConfig(color_jitter=0.2), u[0], 8, 8)[8] == 0  # off: no permutation
    photo = np.stack([photo_params(AugmentConfig(channel_shuffle=1.0), r, 8, 8) for r in u])
    assert photo.shape[1] == PHOTO_LEN and set(photo[:, 8].astype(int)) == {1, 2, 3, 4, 5} and (photo[:, :8] == [1, 0, 1, 0, 0, 0, 0, 0]).all()
    x = torch.rand(64, 3, 8, 8)
    y = photometric(x.clone(), torch.from_numpy(photo))
    for i in range(64):
        assert torch.equal(y[i], x[i, list(CHANNEL_PERMS[int(photo[i, 8])])])
    half = np.stack([photo_params(AugmentConfig(channel_shuffle=0.5), r, 8, 8) for r in draws(0, 0, 400)])
    assert 0.4 < (half[:, 8] > 0).mean() < 0.6


def test_resume_of_a_run_that_picked_best_on_another_metric(ds, tmp_path):
    """An older run picked best.pt on another validation metric: resume takes its best on today's metric from the
    logged history, or refuses (naming best_metric) when the history did not log it; best.pt is never compared
    across metrics."""
    from pointdata.train.engine import RunError, load_checkpoint, save_checkpoint, train

    rec = shrunk_recipe("smoke-h-cnn-seg", tmp_path / "r.toml", epochs=2)
    run = tmp_path / "run"
    first = train(rec, ds, "main", run, progress=False, stop_after_epochs=1)
    ck = load_checkpoint(run / "checkpoints" / "last.pt")
    assert ck["best_metric"] == "accuracy" and first.best_epoch == 1
    old = dict(ck, best_metric="position_rmse_mm", best=-1e9)  # as an older version wrote it, on another scale
    save_checkpoint(run / "checkpoints" / "last.pt", old)
    done = train(None, None, None, run, resume=True, progress=False)
    assert done.best_epoch in (1, 2) and done.best_metric == max(r["val_accuracy"] for r in done.history)

    run2 = tmp_path / "run2"
    train(rec, ds, "main", run2, progress=False, stop_after_epochs=1)
    ck = load_checkpoint(run2 / "checkpoints" / "last.pt")
    hist = [{k: v for k, v in r.items() if k != "val_accuracy"} for r in ck["history"]]
    save_checkpoint(run2 / "checkpoints" / "last.pt", dict(ck, best_metric="position_rmse_mm", history=hist))
    with pytest.raises(RunError, match=r"\[best_metric\].*picked best.pt on val position_rmse_mm.*start a new run"):
        train(None, None, None, run2, resume=True, progress=False)


def test_smoke_margin_is_per_participant_against_the_trivial_predictor(tmp_path):
    """tests/bench/smoke_run.py's margin: per-image score minus the trivial predictor's, averaged per participant,
    then its mean and standard error over participants (S: all background; H: the majority class)."""
    import cv2

    from tests.bench.smoke_run import margin

    ds, ev = tmp_path / "ds", tmp_path / "ev"
    (ds / "masks").mkdir(parents=True)
    (ev / "masks").mkdir(parents=True)
    boxes = {"a1": ((0, 0), None), "a2": ((4, 0), (4, 0)), "b1": ((0, 0), (2, 1)), "b2": ((4, 0), (2, 0))}
    for sid, (t, p) in boxes.items():  # (truth, prediction): (n pixels of row 0, start) or None (empty)
        for root, spec in ((ds, t), (ev, p)):
            m = np.zeros((4, 8), np.uint8)
            if spec and spec[0]:
                m[0, spec[1]:spec[1] + spec[0]] = 255
            cv2.imwrite(str(root / "masks" / f"{sid}.png"), m)
    pd.DataFrame({"sample_id": list(boxes), "participant": ["A", "A", "B", "B"], "mask": [f"masks/{s}.png" for s in boxes],
                  "pointing": [True, True, True, False]}).to_parquet(ds / "samples.parquet")
    pd.DataFrame({"sample_id": list(boxes), "reason": None, "mask_pred": [f"masks/{s}.png" for s in boxes]}).to_parquet(
        ev / "predictions.parquet")
    # A: empty/empty (1 vs 1), exact arm (1 vs 0) -> +0.5; B: false blob (0 vs 1), half the arm (0.5 vs 0) -> -0.25
    m = margin(ds, ev)
    assert m["diff"] == pytest.approx(0.125) and m["se"] == pytest.approx(np.std([0.5, -0.25], ddof=1) / np.sqrt(2), abs=1e-4)
    assert m["n_participants"] == 2 and m["metric"] == pytest.approx(0.625) and m["trivial"] == pytest.approx(0.5)
    pd.DataFrame({"sample_id": list(boxes), "reason": None, "pred_pointing": [True, False, True, False]}).to_parquet(
        ev / "predictions.parquet")  # H: majority class True (3 of 4); A: (1, 0) vs (1, 1), B: (1, 1) vs (1, 0)
    m = margin(ds, ev)
    assert m["diff"] == 0 and m["se"] == pytest.approx(0.5) and m["metric"] == 0.75 and m["trivial"] == 0.75
