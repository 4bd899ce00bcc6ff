"""One smoke recipe trained and evaluated on a benchmark set, with overrides (how the "Measured" rows were made).

    python tests/bench/smoke_run.py --make-set DIR          # the benchmark set (BENCH_SET of bench_models.py)
    python tests/bench/smoke_run.py RECIPE DATASET OUT ['{"dotted.key": value, ...}']

Trains ``RECIPE`` (a recipes/*.toml path) with the overrides on split ``main`` of ``DATASET`` into ``OUT/run``
(``pointdata.train.engine.train``, as ``pointdata train``), evaluates best.pt and last.pt on the test side
(``pointdata.evaluate.evaluate_run``, as ``pointdata evaluate --side test [--checkpoint last]``), and prints
the test metric against the trivial predictor, the best epoch, the validation curve, and the training's
CPU seconds (this process) and wall seconds. The result is appended as a JSON line to ``OUT/results.jsonl``.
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


def s_parts(dataset: Path, ev: Path) -> dict:
    """iou_mean = share_empty * empty_right + (1 - share_empty) * iou_arm: the share of test images without an arm,
    the share of those predicted empty, and the mean IoU over the images with an arm (from the evaluation's files)."""
    import cv2
    import numpy as np

    samples = pd.read_parquet(dataset / "samples.parquet").set_index("sample_id")
    preds = pd.read_parquet(ev / "predictions.parquet")
    empty, arm = [], []
    for sid, mp in zip(preds["sample_id"], preds["mask_pred"]):
        t = cv2.imread(str(dataset / samples.at[sid, "mask"]), cv2.IMREAD_GRAYSCALE) > 127
        p = cv2.imread(str(ev / mp), cv2.IMREAD_GRAYSCALE) > 127
        (arm if t.any() else empty).append((t & p).sum() / (t | p).sum() if t.any() else float(not p.any()))
    return {"share_empty": round(len(empty) / len(preds), 3), "empty_right": round(float(np.mean(empty)), 3),
            "iou_arm": round(float(np.mean(arm)), 3)}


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
        if m["task"] == "segmentation":
            try:
                row[ck] |= s_parts(Path(dataset), out / f"ev-{r.name}-{ck}")
            except Exception as e:  # a diagnosis: keep the trained run's figures
                row[ck]["parts_error"] = repr(e)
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
    main(sys.argv[1], sys.argv[2], sys.argv[3], json.loads(sys.argv[4]) if len(sys.argv) > 4 else {})
