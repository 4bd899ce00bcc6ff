"""``pointdata evaluate``: score a trained run, or an external predictions file, on one split side.

EVAL layout (staged in a sibling folder and renamed into place: never half-written)::

    EVAL/metrics.json          the task's metrics (pointdata.tasks.<task> documents each key)
    EVAL/predictions.parquet   one row per evaluated sample: sample_id, reason (null when predicted), the
                               task's columns (S: mask_pred; H: p_pointing, pred_pointing; P: issue 16's)
    EVAL/masks/...             S: the predicted masks (0/255 PNG, stored image size), named in mask_pred
    EVAL/eval.json             what was evaluated: run / predictions file, checkpoint, dataset, split, side,
                               label, command, recipe (for ``pointdata report``)
    EVAL/report.md + *.png     the numbers and figures

Every number in metrics.json is a function of predictions.parquet and the dataset alone:
:func:`score` recomputes it (the tests do, independently).
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from ..dataset.reader import read_samples
from ..errors import DatasetError, PointdataError
from ..tasks import BASE_COLUMNS, Task, TaskError, get_task, infer_task, missing_rows, predictions_frame

EVAL_FORMAT = "pointdata-eval"


class EvaluateError(PointdataError):
    """An evaluation that cannot be done as asked."""


@dataclass
class EvalResult:
    out: Path
    task: str
    metrics: dict[str, Any]

    def summary(self) -> str:
        m = self.metrics
        key = {"segmentation": ("iou_mean", "iou_pooled"), "recognition": ("accuracy", "precision", "recall", "f1")}.get(
            self.task, tuple(k for k, v in m.items() if isinstance(v, float))[:4])
        nums = ", ".join(f"{k} {m[k]:.4f}" if isinstance(m.get(k), float) else f"{k} -" for k in key)
        return (f"{self.task}: {nums} over {m.get('n_predicted')} samples ({m.get('n_missing')} missing)"
                f" -> {self.out}/metrics.json, predictions.parquet, report.md")


def _stage(out: Path, overwrite: bool) -> Path:
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        if not overwrite or not (out / "eval.json").is_file():
            raise EvaluateError("output folder exists and is not empty"
                                + (" and is not an evaluation" if overwrite else " (--overwrite replaces an evaluation)"),
                                path=out)
    out.parent.mkdir(parents=True, exist_ok=True)
    return Path(tempfile.mkdtemp(prefix=f".{out.name}.staging-", dir=out.parent))


def _commit(stage: Path, out: Path) -> None:
    old = None
    if out.exists():
        old = out.parent / f".{out.name}.old-{os.getpid()}"
        os.rename(out, old)
    os.rename(stage, out)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def side_samples(task: Task, dataset: Path, split: str, side: str, where: str = "") -> pd.DataFrame:
    from ..splits import SIDES, load_split

    if side not in SIDES:
        raise EvaluateError(f"no side {side!r} (sides: {', '.join(SIDES)})", item="--side")
    frames = load_split(dataset, split)
    if getattr(frames, side).empty:
        raise EvaluateError(f"split {split!r} has no samples on side {side!r}", path=dataset, item="--side")
    f = task.select(getattr(load_split(dataset, split, where=where or None), side)).reset_index(drop=True)
    if f.empty:
        raise DatasetError(f"side {side!r} of split {split!r} holds no {task.set} samples", path=dataset, item=side)
    return f


def score(task: Task | str, predictions: pd.DataFrame, dataset: str | Path, *, pred_root: Path | None) -> dict[str, Any]:
    """metrics.json of ``predictions`` against ``dataset`` (the function evaluate itself uses)."""
    task = get_task(task) if isinstance(task, str) else task
    root = Path(dataset)
    return task.metrics(predictions, read_samples(root), root=root, pred_root=pred_root)


def _finish(stage: Path, out: Path, task: Task, preds: pd.DataFrame, samples: pd.DataFrame, root: Path,
            doc: dict[str, Any]) -> EvalResult:
    preds.to_parquet(stage / "predictions.parquet", index=False)
    metrics = task.metrics(preds, samples, root=root, pred_root=stage)
    (stage / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n", encoding="utf-8")
    doc = {"format": EVAL_FORMAT, "version": 1, "task": task.name, "set": task.set, **doc,
           "created_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    (stage / "eval.json").write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    lines = [f"# Evaluation: {doc.get('label', '')}", "",
             f"- task **{task.name}** (set {task.set}); dataset `{doc['dataset']}`, split `{doc['split']}`, side "
             f"`{doc['side']}`", f"- made by: `{doc.get('command') or '(library call)'}`", ""]
    lines += task.report(metrics, preds, samples, root=root, out=stage)
    (stage / "report.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    _commit(stage, out)
    return EvalResult(out, task.name, metrics)


def evaluate_run(run: str | Path, dataset: str | Path, split: str, *, side: str = "test", out: str | Path,
                 checkpoint: str = "best", device: str | None = None, progress: bool = True, command: str = "",
                 label: str = "", overwrite: bool = False) -> EvalResult:
    """Predict every sample of ``side`` with the run's ``checkpoint`` (best / last / a .pt path) and score it."""
    import torch

    from ..train.data import TaskDataset
    from ..train.engine import build_for, fingerprint, load_checkpoint, predict_frame, read_run

    run, root, out = Path(run), Path(dataset), Path(out)
    recipe, run_doc = read_run(run)
    task = get_task(recipe.data.task)
    ck_path = run / "checkpoints" / f"{checkpoint}.pt" if checkpoint in ("best", "last") else Path(checkpoint)
    ck = load_checkpoint(ck_path, recipe=recipe)
    samples_side = side_samples(task, root, split, side, recipe.data.where)
    if Path(run_doc["dataset"]) == root.resolve() and run_doc["split"] == split:
        role = next((r for r, s in run_doc.get("sides", {}).items() if s == side), None)
        then = run_doc.get("fingerprints", {}).get(role) if role else None
        if then is not None:
            now = fingerprint(root, samples_side)
            if now != then:
                raise DatasetError(f"side {side!r} changed since the run (fingerprint {then[:12]} at training, "
                                   f"{now[:12]} now): retrain, or evaluate on a new split", path=root, item=side)
    why = task.unusable(samples_side, root, recipe)
    usable = samples_side[why.isna()]
    stage = _stage(out, overwrite)
    try:
        dev = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
        model = build_for(recipe, task).to(dev)
        try:
            model.load_state_dict(ck["model"])
        except RuntimeError as err:
            raise EvaluateError(f"checkpoint does not fit the model: {str(err).splitlines()[0]}", path=ck_path) from err
        rows = []
        if len(usable):
            ds = TaskDataset(root, usable, recipe, task, train=False)
            rows, _ = predict_frame(model, task, ds, recipe, dev, progress=progress, desc=f"evaluate {side}")
        rows += missing_rows(samples_side, why)
        order = {sid: k for k, sid in enumerate(samples_side["sample_id"])}
        rows.sort(key=lambda r: order[r["sample_id"]])
        preds = task.write(rows, stage)
        doc = {"label": label or recipe.name, "run": str(run.resolve()), "checkpoint": str(ck_path.resolve()),
               "checkpoint_epoch": int(ck["epoch"]), "model_sha256": ck["model_sha256"], "recipe": recipe.to_dict(),
               "dataset": str(root.resolve()), "split": split, "side": side, "command": command}
        return _finish(stage, out, task, preds, read_samples(root), root, doc)
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise


def read_predictions(path: Path) -> pd.DataFrame:
    if not path.is_file():
        raise EvaluateError("no such predictions file", path=path)
    try:
        df = pd.read_csv(path) if path.suffix.lower() == ".csv" else pd.read_parquet(path)
    except Exception as err:  # noqa: BLE001 - pyarrow raises many types
        raise EvaluateError(f"cannot read predictions ({type(err).__name__}: {err})", path=path) from err
    if "sample_id" not in df:
        raise EvaluateError("predictions need a sample_id column", path=path, item="sample_id")
    if "reason" not in df:
        df["reason"] = None
    df["reason"] = df["reason"].astype(object).where(df["reason"].notna(), None)
    dup = df["sample_id"][df["sample_id"].duplicated()]
    if len(dup):
        raise EvaluateError(f"sample_id {dup.iloc[0]!r} has {int((df['sample_id'] == dup.iloc[0]).sum())} rows", path=path,
                            item="sample_id")
    return df


def evaluate_predictions(predictions: str | Path, dataset: str | Path, split: str, *, side: str = "test",
                         out: str | Path, task: str | None = None, label: str = "", command: str = "",
                         where: str = "", overwrite: bool = False) -> EvalResult:
    """Score an external predictions file (parquet or CSV: sample_id, [reason], the task's columns).

    Samples of the side that the file does not list count as missing ("not in the predictions file");
    rows naming samples that are not on the side are an error. Relative ``mask_pred`` paths start at the
    file's folder (the predicted masks are copied under EVAL/masks/).
    """
    path, root, out = Path(predictions), Path(dataset), Path(out)
    df = read_predictions(path)
    t = get_task(task) if task else infer_task(list(df.columns), path=path)
    missing_cols = [c for c in t.prediction_columns if c not in df]
    if missing_cols:
        raise EvaluateError(f"task {t.name!r} needs column {missing_cols[0]!r}", path=path, item=missing_cols[0])
    samples_side = side_samples(t, root, split, side, where)
    ids = set(samples_side["sample_id"])
    extra = df[~df["sample_id"].isin(ids)]
    if len(extra):
        raise EvaluateError(f"{len(extra)} rows name samples that are not {t.set} samples on side {side!r} of split "
                            f"{split!r} (first: {extra['sample_id'].iloc[0]!r})", path=path, item="sample_id")
    listed = set(df["sample_id"])
    absent = [{"sample_id": s, "reason": "not in the predictions file"} for s in samples_side["sample_id"] if s not in listed]
    rows = df[[*BASE_COLUMNS, *t.prediction_columns]].to_dict("records") + absent
    stage = _stage(out, overwrite)
    try:
        if "mask_pred" in t.prediction_columns:
            for r in rows:
                if r.get("reason") is None and isinstance(r.get("mask_pred"), str):
                    src = Path(r["mask_pred"]) if Path(r["mask_pred"]).is_absolute() else path.parent / r["mask_pred"]
                    if not src.is_file():
                        raise EvaluateError("predicted mask not found", path=src, item=str(r["sample_id"]))
                    rel = Path("masks") / (str(r["sample_id"]).replace(":", "_") + ".png")
                    (stage / rel).parent.mkdir(parents=True, exist_ok=True)
                    shutil.copyfile(src, stage / rel)
                    r["mask_pred"] = rel.as_posix()
        order = {sid: k for k, sid in enumerate(samples_side["sample_id"])}
        rows.sort(key=lambda r: order[r["sample_id"]])
        preds = predictions_frame(rows, t.prediction_columns)
        preds = t.write(preds.to_dict("records"), stage) if "mask_pred" not in t.prediction_columns else preds
        doc = {"label": label or path.stem, "predictions": str(path.resolve()), "dataset": str(root.resolve()),
               "split": split, "side": side, "command": command, "recipe": None}
        return _finish(stage, out, t, preds, read_samples(root), root, doc)
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise


__all__ = ["EVAL_FORMAT", "EvalResult", "EvaluateError", "TaskError", "evaluate_predictions", "evaluate_run",
           "read_predictions", "score", "side_samples"]
