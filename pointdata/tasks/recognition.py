"""Task ``recognition`` (set H): pointing or not, from the arm crop (``crop = "arm"``) or the whole image.

Prediction columns: ``p_pointing`` (the model's sigmoid output) and ``pred_pointing`` (p >= threshold).

Metrics (metrics.json), over the predicted rows (positive class = pointing):
    accuracy, precision, recall, f1; confusion [[tn, fp], [fn, tp]] (rows: truth, columns: prediction)
    trivial.accuracy: the majority class of the evaluated samples
    by_distance: per 0.5 m bin of ``distance_m`` (paper Figure 11): n, success_rate (accuracy), certainty
        (the probability given to the predicted class: p if pred else 1 - p) mean, and mean of the correct /
        incorrect ones
    by_tag: accuracy, precision, recall, f1 per edge-case tag
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np
import pandas as pd

from ..curation.crops import CropConfig, expand_box, mask_box, predicted_mask_path
from . import (Task, TaskError, bin_order, coverage, distance_bin, finite, predictions_frame, register_task,
               stored_image, tag_groups)


@dataclass(frozen=True)
class RecognitionOptions:
    crop: Literal["arm", "none"] = "arm"  # "arm": the box of the arm mask (the paper's "w/ segmentation")
    masks: str = "annotated"  # "annotated" (the S mask) or a folder of predicted masks (EVAL/masks of an S run)
    margin: float = 0.15  # crop box margin, fraction of the mask box (pointdata crops)
    square: bool = False
    no_arm: Literal["full", "skip"] = "full"  # a mask with no arm: the whole image, or not usable
    threshold: float = 0.5


def confusion(truth: np.ndarray, pred: np.ndarray) -> list[list[int]]:
    t, p = truth.astype(bool), pred.astype(bool)
    return [[int((~t & ~p).sum()), int((~t & p).sum())], [int((t & ~p).sum()), int((t & p).sum())]]


def classification(truth: np.ndarray, pred: np.ndarray) -> dict[str, Any]:
    (tn, fp), (fn, tp) = confusion(truth, pred)
    n = tn + fp + fn + tp
    prec = tp / (tp + fp) if tp + fp else None
    rec = tp / (tp + fn) if tp + fn else None
    f1 = 2 * prec * rec / (prec + rec) if prec is not None and rec is not None and prec + rec > 0 else (
        0.0 if prec is not None and rec is not None else None)
    return {"n": n, "accuracy": finite((tp + tn) / n) if n else None, "precision": finite(prec), "recall": finite(rec),
            "f1": finite(f1), "confusion": [[tn, fp], [fn, tp]]}


@register_task
class Recognition(Task):
    name = "recognition"
    set = "H"
    out_dim = 1
    prediction_columns = ("p_pointing", "pred_pointing")
    metric = "accuracy"
    metric_mode = "max"
    default_loss = "bce"
    losses = ("bce",)
    options = RecognitionOptions
    table = "Table 4: pointing recognition accuracy on the test participants, without / with arm segmentation"

    def loss_params(self, loss, *, path=None):
        from ..train.recipe import from_dict

        @dataclass(frozen=True)
        class BCE:
            pos_weight: float = 1.0

        return from_dict(BCE, loss.params, path=path, prefix="loss.params").__dict__

    def parse_options(self, raw, *, path=None):
        opts = super().parse_options(raw, path=path)
        if opts.masks != "annotated" and not Path(opts.masks).is_dir():
            from ..train.recipe import RecipeError

            raise RecipeError("not a folder of predicted masks (or \"annotated\")", path=path, item="task.masks")
        return opts

    # ------------------------------------------------------------------ samples
    def _mask_file(self, root: Path, row: pd.Series, opts: RecognitionOptions) -> Path | None:
        if opts.masks == "annotated":
            return root / row["mask"] if isinstance(row.get("mask"), str) else None
        return predicted_mask_path(Path(opts.masks), row)

    def _box(self, root, row, opts):
        """(box or None for the whole image, or a reason string)."""
        if opts.crop == "none":
            return None
        f = self._mask_file(root, row, opts)
        if f is None:
            return ("no mask for the arm crop (pointdata masks import)" if opts.masks == "annotated"
                    else f"no predicted mask in {opts.masks}")
        m = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
        if m is None:
            raise TaskError("mask missing or unreadable", path=f, item=str(row["sample_id"]))
        cfg = CropConfig(margin=opts.margin, square=opts.square)
        box = mask_box(m, cfg.threshold)
        if box is None:
            return None if opts.no_arm == "full" else "mask holds no arm"
        return expand_box(box, m.shape[1], m.shape[0], cfg)

    def unusable(self, frame, root, recipe):
        opts = self.parse_options(recipe.task)
        out = []
        for _, row in frame.iterrows():
            if opts.crop == "none":
                out.append(None)
                continue
            if opts.masks == "annotated":
                out.append(None if isinstance(row.get("mask"), str) else "no mask for the arm crop (pointdata masks import)")
            else:
                out.append(None if predicted_mask_path(Path(opts.masks), row) else f"no predicted mask in {opts.masks}")
        return pd.Series(out, index=frame.index, dtype=object)

    def load(self, root, row, recipe, options):
        out: dict[str, Any] = {"image": stored_image(root, row)}  # decoded by the loader (into the batch when it can)
        box = self._box(root, row, options)
        if isinstance(box, str):
            raise TaskError(box, item=str(row["sample_id"]))
        if box is not None:
            out["box"] = box
        return out

    def targets(self, row, arrays, *, flipped, options):
        import torch

        return {"target": torch.tensor([1.0 if bool(row["pointing"]) else 0.0])}

    def loss(self, outputs, batch, recipe):
        import torch
        import torch.nn.functional as F

        pw = float(recipe.loss.params.get("pos_weight", 1.0))
        return F.binary_cross_entropy_with_logits(outputs.float(), batch["target"].float(),
                                                  pos_weight=torch.tensor(pw, device=outputs.device))

    def predict(self, outputs, batch, frame, options):
        import torch

        p = torch.sigmoid(outputs.float()).cpu().numpy()[:, 0]
        return [{"sample_id": frame.iloc[i]["sample_id"], "reason": None, "p_pointing": float(p[k]),
                 "pred_pointing": bool(p[k] >= options.threshold)} for k, i in enumerate(batch["index"].tolist())]

    def write(self, rows, out):
        df = predictions_frame(rows, self.prediction_columns)
        df["p_pointing"] = pd.to_numeric(df["p_pointing"], errors="coerce").astype("float64")
        df["pred_pointing"] = df["pred_pointing"].astype("boolean")
        return df

    # ------------------------------------------------------------------ scoring
    def joined(self, predictions, samples):
        done, head = coverage(predictions)
        s = samples.set_index("sample_id")
        missing = [sid for sid in done["sample_id"] if sid not in s.index or pd.isna(s.at[sid, "pointing"])]
        if missing:
            raise TaskError(f"{len(missing)} predicted samples have no pointing label (not in H), e.g. {missing[0]}")
        truth = s.loc[done["sample_id"], "pointing"].astype(bool).to_numpy()
        pred = done["pred_pointing"].astype(bool).to_numpy()
        p = pd.to_numeric(done["p_pointing"], errors="coerce").to_numpy(float)
        dist = pd.to_numeric(s.loc[done["sample_id"], "distance_m"], errors="coerce").to_numpy(float) \
            if "distance_m" in s else np.full(len(done), np.nan)
        return done, head, truth, pred, p, dist

    def metrics(self, predictions, samples, *, root, pred_root, arrays=None):
        done, head, truth, pred, p, dist = self.joined(predictions, samples)
        res = {"task": self.name, "set": self.set, **head, **{k: v for k, v in classification(truth, pred).items() if k != "n"}}
        maj = truth.mean() if len(truth) else np.nan
        res["trivial"] = {"predictor": "majority class", "accuracy": finite(max(maj, 1 - maj)) if len(truth) else None}
        cert = np.where(pred, p, 1 - p)
        correct = truth == pred
        bins = np.array([distance_bin(d) for d in dist], dtype=object)
        rows = []
        for b in bin_order():
            sel = bins == b
            if not sel.any():
                continue
            rows.append({"bin": b, "n": int(sel.sum()), "success_rate": finite(correct[sel].mean()),
                         "certainty_mean": finite(np.nanmean(cert[sel])),
                         "certainty_correct": finite(np.nanmean(cert[sel & correct])) if (sel & correct).any() else None,
                         "certainty_incorrect": finite(np.nanmean(cert[sel & ~correct])) if (sel & ~correct).any() else None})
        res["by_distance"] = rows
        res["by_tag"] = {}
        for tag, ids in tag_groups(samples, done["sample_id"]).items():
            sel = done["sample_id"].isin(ids).to_numpy()
            res["by_tag"][tag] = classification(truth[sel], pred[sel])
        return res

    def report(self, metrics, predictions, samples, *, root, out):
        from ..evaluate.figures import recognition_figure

        (tn, fp), (fn, tp) = metrics["confusion"]
        lines = [f"- accuracy **{_pct(metrics['accuracy'])}**, precision {_pct(metrics['precision'])}, recall "
                 f"{_pct(metrics['recall'])}, F1 {_pct(metrics['f1'])} over {metrics['n_predicted']} images "
                 f"({metrics['n_missing']} without a prediction); majority class: {_pct(metrics['trivial']['accuracy'])}",
                 "", "| | predicted not pointing | predicted pointing |", "| --- | --- | --- |",
                 f"| not pointing | {tn} | {fp} |", f"| pointing | {fn} | {tp} |"]
        if metrics["by_distance"]:
            lines += ["", "| distance (m) | n | success | certainty | certainty correct | certainty incorrect |",
                      "| --- | --- | --- | --- | --- | --- |"]
            lines += [f"| {r['bin']} | {r['n']} | {_pct(r['success_rate'])} | {_f(r['certainty_mean'])} | "
                      f"{_f(r['certainty_correct'])} | {_f(r['certainty_incorrect'])} |" for r in metrics["by_distance"]]
        if metrics["by_tag"]:
            lines += ["", "| tag | n | accuracy | precision | recall |", "| --- | --- | --- | --- | --- |"]
            lines += [f"| {t} | {m['n']} | {_pct(m['accuracy'])} | {_pct(m['precision'])} | {_pct(m['recall'])} |"
                      for t, m in metrics["by_tag"].items()]
        png = recognition_figure(metrics, out / "recognition.png")
        lines += ["", f"![confusion matrix and success / certainty by distance]({png.name})"]
        return lines

    def table_row(self, doc):
        m = doc["metrics"]
        recipe = doc.get("recipe") or {}
        crop = recipe.get("task", {}).get("crop", "arm")
        return {"model": recipe.get("model", {}).get("name") or doc.get("label", ""), "label": doc.get("label", ""), "segmentation": "w/" if crop == "arm" else "w/o",
                "accuracy": _pct(m.get("accuracy")), "precision": _pct(m.get("precision")), "recall": _pct(m.get("recall")),
                "n": m.get("n_predicted"), "missing": m.get("n_missing")}


def _pct(x: Any) -> str:
    return "-" if x is None else f"{100 * float(x):.1f}%"


def _f(x: Any) -> str:
    return "-" if x is None else f"{float(x):.3f}"
