"""One smoke recipe trained and evaluated on a benchmark set, with overrides (how the "Measured" rows were made).

    python tests/bench/smoke_run.py --make-set DIR          # the benchmark set (BENCH_SET of bench_models.py)
    python tests/bench/smoke_run.py RECIPE DATASET OUT ['{"dotted.key": value, ...}']
    python tests/bench/smoke_run.py --val-rule RUN DATASET OUT     # an S run trained before: the rule only
    python tests/bench/smoke_run.py --val-blobs RUN DATASET        # S best.pt on val: blob size / confidence
    python tests/bench/smoke_run.py --margin DATASET EVAL...      # each evaluation's margin over its trivial predictor

Trains ``RECIPE`` (a recipes/*.toml path) with the overrides on split ``main`` of ``DATASET`` into ``OUT/run``
(``pointdata.train.engine.train``, as ``pointdata train``), evaluates best.pt and last.pt on the test side
(``pointdata.evaluate.evaluate_run``, as ``pointdata evaluate --side test [--checkpoint last]``), and prints
the test metric against the trivial predictor, the best epoch, the validation curve, and the training's
CPU seconds (this process) and wall seconds. The result is appended as a JSON line to ``OUT/results.jsonl``.

For S it also picks the prediction rule on the validation side (``choose_on_val``: the ``[task] threshold``
and ``min_area`` of S_GRID with the highest val ``iou_mean`` for best.pt) and evaluates best.pt on the test side
with it (``best_val_rule``: the run copied to ``OUT/run-NAME-val-rule`` with those two keys in its recipe.toml,
then ``evaluate_run`` as above). The same grid and criterion for every S recipe; nothing of it sees the test side.
"""
import json
import sys
import time
import tomllib
from pathlib import Path

import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository root: tests.* below

from pointdata.evaluate import evaluate_run  # noqa: E402
from pointdata.train.engine import train  # noqa: E402
from pointdata.train.recipe import recipe_from_dict  # noqa: E402
from tests.models_helpers import set_dotted  # noqa: E402


def _mask(path: Path):
    """A stored 0/255 mask PNG as booleans."""
    import cv2

    return cv2.imread(str(path), cv2.IMREAD_GRAYSCALE) > 127


def _image_iou(truth, pred) -> float:
    """One image's IoU as iou_mean counts it (the task's iou_counts; 1 when truth and prediction are both empty)."""
    from pointdata.tasks.segmentation import iou_counts

    inter, union = iou_counts(pred, truth)
    return inter / union if union else 1.0


def _best_on_val(run: Path, dataset: Path) -> tuple:
    """(recipe, task, model, samples, dataset) of a run's best.pt and split main's validation side."""
    from pointdata.evaluate import side_samples
    from pointdata.tasks import get_task
    from pointdata.train.data import TaskDataset
    from pointdata.train.engine import build_for, load_checkpoint, read_run

    recipe, _ = read_run(run)
    task = get_task(recipe.data.task)
    model = build_for(recipe, task)
    model.load_state_dict(load_checkpoint(run / "checkpoints" / "best.pt", recipe=recipe)["model"])
    samples = side_samples(task, dataset, "main", "val", recipe.data.where)
    return recipe, task, model, samples, TaskDataset(dataset, samples, recipe, task, train=False)


def s_parts(dataset: Path, ev: Path) -> dict:
    """iou_mean = share_empty * empty_right + (1 - share_empty) * iou_arm: the share of test images without an arm,
    the share of those predicted empty, and the mean IoU over the images with an arm (from the evaluation's files)."""
    import numpy as np

    samples = pd.read_parquet(dataset / "samples.parquet").set_index("sample_id")
    preds = pd.read_parquet(ev / "predictions.parquet")
    empty, arm = [], []
    for sid, mp in zip(preds["sample_id"], preds["mask_pred"]):
        t = _mask(dataset / samples.at[sid, "mask"])
        (arm if t.any() else empty).append(_image_iou(t, _mask(ev / mp)))
    return {"share_empty": round(len(empty) / len(preds), 3), "empty_right": round(float(np.mean(empty)), 3),
            "iou_arm": round(float(np.mean(arm)), 3)}


def margin(dataset: Path, ev: Path) -> dict:
    """How far an evaluation is above its trivial predictor, against the spread of the test participants.

    Per image, the task's score (S: IoU, 1 when truth and prediction are both empty; H: 1 when right) minus the
    trivial predictor's (all background: 1 on an image without an arm, else 0; the majority class of the
    evaluated samples, as metrics.json's ``trivial``: 1 when the label is that class); averaged per participant,
    then over participants: ``diff`` (= the metric's difference when every participant has as many images),
    its standard error ``se`` over the ``n_participants``, and ``z`` = diff / se. docs/models.md calls a row
    "well above" its trivial predictor at z >= 3."""
    import numpy as np

    samples = pd.read_parquet(dataset / "samples.parquet").set_index("sample_id")
    preds = pd.read_parquet(ev / "predictions.parquet")
    preds = preds[preds["reason"].isna()] if "reason" in preds else preds
    who = samples.loc[preds["sample_id"], "participant"].to_numpy()
    if "mask_pred" in preds:
        score, trivial = [], []
        for sid, mp in zip(preds["sample_id"], preds["mask_pred"]):
            t = _mask(dataset / samples.at[sid, "mask"])
            score.append(_image_iou(t, _mask(ev / mp)))
            trivial.append(float(not t.any()))
        score, trivial = np.array(score), np.array(trivial)
    else:
        y = samples.loc[preds["sample_id"], "pointing"].astype(bool).to_numpy()
        score = (preds["pred_pointing"].astype(bool).to_numpy() == y).astype(float)
        trivial = (y == (y.mean() >= 0.5)).astype(float)
    d = pd.Series(score - trivial).groupby(who).mean()
    se = float(d.std(ddof=1) / np.sqrt(len(d)))
    return {"diff": round(float(d.mean()), 4), "se": round(se, 4), "z": round(float(d.mean()) / se, 1) if se else None,
            "n_participants": len(d), "metric": round(float(score.mean()), 4), "trivial": round(float(trivial.mean()), 4)}


# the prediction rule chosen on the validation side: sigmoid threshold x smallest kept blob (share of the image).
# A larger min_area empties more images without an arm (they count 1 in iou_mean) and loses small, far arms
S_GRID = {"threshold": (0.3, 0.4, 0.5, 0.6, 0.7), "min_area": (0.0, 0.002, 0.004, 0.008, 0.016, 0.032)}


def choose_on_val(run: Path, dataset: Path, grid: dict = S_GRID) -> dict:
    """The (threshold, min_area) of ``grid`` with the highest val iou_mean for best.pt (ties: the smaller
    min_area, then the threshold nearer 0.5), with that val iou_mean / iou_pooled."""
    import dataclasses

    import numpy as np
    import torch

    from pointdata.tasks.segmentation import drop_small, iou_summary
    from pointdata.train.engine import predict_frame

    recipe, task, model, samples, ds = _best_on_val(run, dataset)
    base = ds.options
    tmask = {sid: _mask(dataset / m) for sid, m in zip(samples["sample_id"], samples["mask"])}
    scores = []
    for t in grid["threshold"]:
        ds.options = dataclasses.replace(base, threshold=t, min_area=0.0)
        rows, _ = predict_frame(model, task, ds, recipe, torch.device("cpu"))
        for a in grid["min_area"]:
            inter, union = [], []
            for r in rows:
                m = drop_small(r["_mask"], int(round(a * r["_mask"].size))) > 127
                tr = tmask[r["sample_id"]]
                inter.append(int((m & tr).sum()))
                union.append(int((m | tr).sum()))
            s = iou_summary(np.array(inter), np.array(union))
            scores.append((round(s["iou_mean"], 6), -a, -abs(t - 0.5), t, a, s["iou_pooled"]))
    best = max(scores)
    return {"threshold": best[3], "min_area": best[4], "val_iou_mean": round(best[0], 3), "val_iou_pooled": round(best[5], 3)}


def with_rule(run: Path, out: Path, rule: dict) -> Path:
    """A copy of ``run`` (recipe.toml with the rule's threshold and min_area; the same run.json and checkpoints)."""
    import shutil

    from pointdata.train.engine import read_run

    recipe, _ = read_run(run)
    shutil.rmtree(out, ignore_errors=True)
    shutil.copytree(run, out)
    task = {**recipe.task, "threshold": rule["threshold"], "min_area": rule["min_area"]}
    (out / "recipe.toml").write_text(recipe.replace(task=task).to_toml(), encoding="utf-8")
    return out


def val_rule(run: Path, dataset: Path, out: Path, name: str) -> dict:
    """The rule chosen on val (choose_on_val) and best.pt's test metrics with it (OUT/ev-NAME-best-val-rule)."""
    rule = choose_on_val(run, dataset)
    ev = out / f"ev-{name}-best-val-rule"
    m = evaluate_run(with_rule(run, out / f"run-{name}-val-rule", rule), dataset, "main", side="test", out=ev,
                     checkpoint="best", progress=False).metrics
    return {"val_rule": rule, "best_val_rule": {k: m[k] for k in ("iou_mean", "iou_pooled")} | s_parts(dataset, ev)}


def val_blobs(run: Path, dataset: Path) -> dict:
    """best.pt on the validation side, images without / with an arm: percentiles (10, 25, 50, 75, 90) of the
    predicted area (px at p >= 0.5) and of the highest pixel probability (can a size or confidence cut tell
    a false blob from an arm?)."""
    import numpy as np
    import torch

    from pointdata.train.data import model_input
    from pointdata.train.engine import make_loader

    recipe, _, model, samples, ds = _best_on_val(run, dataset)
    model.eval()
    with torch.no_grad():
        prob = np.concatenate([torch.sigmoid(model(model_input(b, recipe, torch.device("cpu")))).numpy()[:, 0]
                               for b in make_loader(ds, recipe, None)]).reshape(len(samples), -1)
    empty = np.array([not _mask(dataset / m).any() for m in samples["mask"]])
    q = [10, 25, 50, 75, 90]
    return {k: {"n": int(sel.sum()), "area_px": np.percentile((prob[sel] >= 0.5).sum(1), q).round(1).tolist(),
                "max_p": np.percentile(prob[sel].max(1), q).round(2).tolist()}
            for k, sel in (("no_arm", empty), ("arm", ~empty))}


def main(recipe: str, dataset: str, out: str, overrides: dict) -> dict:
    raw = set_dotted(tomllib.loads(Path(recipe).read_text()), overrides)
    r = recipe_from_dict(raw, path=recipe)
    out = Path(out)
    run = out / f"run-{r.name}"
    c0, w0 = time.process_time(), time.perf_counter()
    res = train(r, dataset, "main", run, progress=False)
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    row = {"recipe": r.name, "overrides": overrides, "best_epoch": res.best_epoch, "train_cpu_s": round(cpu, 1),
           "train_wall_s": round(wall, 1)}
    for ck in ("best", "last"):
        m = evaluate_run(run, dataset, "main", side="test", out=out / f"ev-{r.name}-{ck}", checkpoint=ck, progress=False).metrics
        keys = ("iou_mean", "iou_pooled") if m["task"] == "segmentation" else ("accuracy", "f1", "confusion")
        row[ck] = {k: m[k] for k in keys} | {"trivial": m["trivial"]}
        try:
            row[ck]["margin"] = margin(Path(dataset), out / f"ev-{r.name}-{ck}")
        except Exception as e:  # a diagnosis: keep the trained run's figures
            row[ck]["margin_error"] = repr(e)
        if m["task"] == "segmentation":
            try:
                row[ck] |= s_parts(Path(dataset), out / f"ev-{r.name}-{ck}")
            except Exception as e:  # a diagnosis: keep the trained run's figures
                row[ck]["parts_error"] = repr(e)
    if r.data.task == "segmentation":
        row |= val_rule(run, Path(dataset), out, r.name)
    hist = pd.read_csv(run / "metrics.csv")
    for c in hist.columns:
        if c.startswith("val_") and c != "val_loss":
            row[c] = [round(float(v), 3) for v in hist[c]]
    row["train_loss"] = [round(float(v), 3) for v in hist["train_loss"]]
    print(json.dumps(row), flush=True)
    with (out / "results.jsonl").open("a") as f:
        f.write(json.dumps(row) + "\n")
    return row


def make_set(out: str) -> Path:
    from pointdata.synth.sets import small_camera, synth_dataset
    from tests.bench.bench_models import BENCH_SET

    return synth_dataset(out, camera=small_camera(256, 192), **BENCH_SET).dataset


if __name__ == "__main__":
    if sys.argv[1] == "--make-set":
        sys.exit(print(make_set(sys.argv[2])))
    if sys.argv[1] == "--val-blobs":
        sys.exit(print(json.dumps(val_blobs(Path(sys.argv[2]), Path(sys.argv[3])))))
    if sys.argv[1] == "--margin":  # --margin DATASET EVAL...: each evaluation against its trivial predictor
        sys.exit(print("\n".join(json.dumps({"eval": e} | margin(Path(sys.argv[2]), Path(e))) for e in sys.argv[3:])))
    if sys.argv[1] == "--val-rule":
        run_, out_ = Path(sys.argv[2]), Path(sys.argv[4])
        out_.mkdir(parents=True, exist_ok=True)
        row_ = {"run": str(run_)} | val_rule(run_, Path(sys.argv[3]), out_, run_.name.removeprefix("run-"))
        print(json.dumps(row_))
        with (out_ / "results.jsonl").open("a") as f:
            f.write(json.dumps(row_) + "\n")
        sys.exit()
    main(sys.argv[1], sys.argv[2], sys.argv[3], json.loads(sys.argv[4]) if len(sys.argv) > 4 else {})
