"""``pointdata predict-masks RUN_S DATASET``: PointingNet-S masks stored beside the annotated ones.

Writes ``DATASET/masks-predicted/<session>/<frame_index:06d>.png`` (0/255, the stored image's size,
what the S task's threshold gives), sets the ``mask_predicted`` column and records the run in
pointdata.json ``predicted_masks`` (run, checkpoint, model sha256, threshold, count). The estimation
task reads them with ``mask = "predicted"`` (the paper's B: the mask PointingNet-S predicts).
Re-running with the same checkpoint skips done samples; another run needs ``--force`` (all masks
of the dataset then come from one run). Staged: files move into place first, samples.parquet and
pointdata.json are replaced last.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

from ..dataset.lock import locks_dataset
from ..dataset.reader import read_samples
from ..dataset.schema import DatasetInfo
from ..dataset.writer import StagedWrite, now_iso
from ..errors import DatasetError
from ..query import select
from .runs import load_run

PRED_DIR = "masks-predicted"


def predicted_mask_rel(session: str, frame_index: int) -> str:
    return f"{PRED_DIR}/{session}/{int(frame_index):06d}.png"


@dataclass
class PredictMasksReport:
    dataset: Path
    run: Path
    computed: int
    skipped: int
    arm_pixels_mean: float

    def summary(self) -> str:
        return (f"{self.dataset}: predicted masks from {self.run}: {self.computed} written, {self.skipped} already done "
                f"-> {PRED_DIR}/<session>/<frame>.png (column mask_predicted); mean arm fraction "
                f"{self.arm_pixels_mean:.3f}")


@locks_dataset("predict-masks")
def predict_masks(run_s: str | Path, dataset: str | Path, *, where: str | None = None, force: bool = False,
                  checkpoint: str = "best", device: str | None = None, batch: int | None = None,
                  progress: bool = False) -> PredictMasksReport:
    from ..train.data import TaskDataset
    from ..train.engine import predict_frame

    root = Path(dataset)
    info = DatasetInfo.load(root)
    samples = read_samples(root)
    run = load_run(run_s, task="segmentation", checkpoint=checkpoint, device=device)
    record = {"run": str(run.path.resolve()), "checkpoint": str(run.checkpoint.resolve()), "model_sha256": run.model_sha256,
              "epoch": run.epoch, "recipe": run.recipe.name,
              "threshold": float(run.task.parse_options(run.recipe.task).threshold)}
    prev = dict(info.predicted_masks or {})
    if prev and not force and prev.get("model_sha256") != run.model_sha256:
        raise DatasetError(f"the dataset holds masks predicted by {prev.get('run')} (model {str(prev.get('model_sha256'))[:12]}); "
                           f"give --force to replace them with this run's", path=root / "pointdata.json",
                           item="predicted_masks")
    col = samples["mask_predicted"] if "mask_predicted" in samples else pd.Series(None, index=samples.index, dtype=object)
    if force:
        col = pd.Series([None] * len(samples), index=samples.index, dtype=object)
    chosen = select(samples, where) if where else samples
    sel = samples.index.isin(chosen.index)
    done = sel & np.array([isinstance(p, str) and (root / p).is_file() for p in col])
    todo = samples[sel & ~done]
    if not len(todo) and not force:
        return PredictMasksReport(root, run.path, 0, int(done.sum()), float("nan"))
    with StagedWrite(root, command="predict-masks") as staged:
        stage = staged.stage
        recipe = run.recipe if batch is None else run.recipe.replace(batch=batch)
        ds = TaskDataset(root, todo, recipe, run.task, train=False)
        rows, _ = predict_frame(run.model, run.task, ds, recipe, run.device, progress=progress, desc="predict-masks")
        by_id = dict(zip(todo["sample_id"], todo.index))
        new: dict[int, str] = {}
        frac = []
        for r in rows:
            idx = by_id[r["sample_id"]]
            s = samples.loc[idx]
            m = r["_mask"]
            if m.shape != (int(s["height"]), int(s["width"])):
                m = cv2.resize(m, (int(s["width"]), int(s["height"])), interpolation=cv2.INTER_NEAREST_EXACT)
            rel = predicted_mask_rel(s["session"], s["frame_index"])
            (stage / rel).parent.mkdir(parents=True, exist_ok=True)
            if not cv2.imwrite(str(stage / rel), m):
                raise DatasetError("cannot write predicted mask", path=stage / rel)
            new[idx] = rel
            frac.append(float((m > 127).mean()))
        col = col.copy()
        for idx, rel in new.items():
            col.loc[idx] = rel
        samples = samples.assign(mask_predicted=col.astype(object))
        info.predicted_masks = {**record, "created_at": now_iso(), "samples": int(samples["mask_predicted"].notna().sum())}
        # publish (journalled, dataset/writer.py): the new masks (--force: the whole folder), table, info
        if force:
            (stage / PRED_DIR).mkdir(exist_ok=True)
        staged.commit(samples, info, replace=[PRED_DIR] if force else list(new.values()))
    return PredictMasksReport(root, run.path, len(new), int(done.sum()), float(np.mean(frac)) if frac else float("nan"))
