"""Task ``segmentation`` (set S): a mask of any lifted arm per image; IoU.

Prediction columns: ``mask_pred``, the path (relative to the evaluation folder, or to the predictions
file's folder for ``evaluate --predictions``) of a single-channel 0/255 PNG of the stored image's size.

Metrics (metrics.json):
    iou_mean     mean over images of |pred & truth| / |pred | truth|; an image whose truth and prediction
                 are both empty counts 1 (a correct "no arm")
    iou_pooled   sum of intersections / sum of unions over all images (empty/empty images add 0 / 0)
    n_empty_truth, trivial.iou_mean / trivial.iou_pooled: the all-background predictor on the same images
    by_tag       the same per edge-case tag
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pandas as pd

from . import Stored, Task, TaskError, coverage, finite, predictions_frame, register_task, stored_image, tag_groups


@dataclass(frozen=True)
class SegmentationOptions:
    threshold: float = 0.5  # sigmoid probability at which a pixel is arm
    min_area: float = 0.0  # predicted blobs smaller than this fraction of the image are dropped (0 = keep all)


def drop_small(mask: np.ndarray, min_px: int) -> np.ndarray:
    """``mask`` (0/255) without the 8-connected components of fewer than ``min_px`` pixels."""
    if min_px <= 0 or not mask.any():
        return mask
    n, lab, stats, _ = cv2.connectedComponentsWithStats((mask > 0).astype(np.uint8), connectivity=8)
    keep = np.zeros(n, bool)
    keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= min_px
    return np.where(keep[lab], 255, 0).astype(np.uint8)


def read_binary(path: Path, what: str, sample_id: str) -> np.ndarray:
    m = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if m is None:
        raise TaskError(f"{what} missing or unreadable", path=path, item=sample_id)
    return m > 127


def soft_dice_loss(logits, target, smooth: float = 1.0):
    """Mean over the batch of 1 - (2 |p t| + smooth) / (|p| + |t| + smooth), p = sigmoid(logits), per image.

    Per image, as ``iou_mean`` scores: an image with no arm is only right when its prediction is empty
    (its loss is then |p| / (|p| + smooth)), and a small arm weighs as much as a large one."""
    import torch

    p = torch.sigmoid(logits).flatten(1)
    t = target.flatten(1)
    inter = (p * t).sum(1)
    return (1 - (2 * inter + smooth) / (p.sum(1) + t.sum(1) + smooth)).mean()


def iou_counts(pred: np.ndarray, truth: np.ndarray) -> tuple[int, int]:
    return int(np.logical_and(pred, truth).sum()), int(np.logical_or(pred, truth).sum())


def iou_summary(inter: np.ndarray, union: np.ndarray) -> dict[str, Any]:
    if len(inter) == 0:
        return {"n": 0, "iou_mean": None, "iou_pooled": None}
    per = np.where(union > 0, inter / np.maximum(union, 1), 1.0)
    return {"n": int(len(inter)), "iou_mean": finite(per.mean()),
            "iou_pooled": finite(inter.sum() / union.sum()) if union.sum() > 0 else 1.0}


@register_task
class Segmentation(Task):
    name = "segmentation"
    set = "S"
    out_dim = 1
    prediction_columns = ("mask_pred",)
    metric = "iou_mean"
    metric_mode = "max"
    # best.pt by pooled IoU: the all-background predictor scores 0 on it (but ~0.2 on iou_mean, from the
    # images without an arm, so an epoch that predicts nothing beat every epoch that had started to find
    # arms), and a false-positive blob on an image without an arm still costs (it grows the union)
    select_metric = "iou_pooled"
    default_loss = "bce"
    losses = ("bce", "bce_dice")
    options = SegmentationOptions
    table = "Table 3: arm segmentation (PointingNet-S and baselines), IoU on the test participants"

    def loss_params(self, loss, *, path=None):
        from ..train.recipe import RecipeError, from_dict

        @dataclass(frozen=True)
        class BCE:
            pos_weight: float = 1.0  # weight of the arm pixels' BCE term

        @dataclass(frozen=True)
        class BCEDice(BCE):
            dice_weight: float = 1.0  # weight of the soft Dice term (per image, averaged over the batch)
            smooth: float = 1.0  # added to numerator and denominator: an empty truth wants an empty prediction

        cls = BCEDice if (loss.name or self.default_loss) == "bce_dice" else BCE
        params = from_dict(cls, loss.params, path=path, prefix="loss.params").__dict__
        for k, v in params.items():
            if v < 0 or (k == "smooth" and v == 0):
                raise RecipeError("must be > 0" if k == "smooth" else "must be >= 0", path=path, item=f"loss.params.{k}")
        return params

    def unusable(self, frame, root, recipe):
        return pd.Series([None if isinstance(m, str) else "no mask" for m in frame["mask"]], index=frame.index, dtype=object)

    def load(self, root, row, recipe, options):
        out = {"image": stored_image(root, row)}  # decoded by the loader (into the batch when it can)
        if isinstance(row.get("mask"), str):
            out["mask"] = Stored(f"{root}/{row['mask']}", cv2.IMREAD_GRAYSCALE, "mask", str(row["sample_id"]), ndim=2)
        return out

    def targets(self, row, arrays, *, flipped, options):
        import torch

        m = arrays.get("mask")
        if m is None:
            m = np.zeros(arrays["image"].shape[:2], np.uint8)
        if m.flags.writeable and m.flags.c_contiguous:  # in place: the loader's batch row becomes the target, uncopied
            return {"target": torch.from_numpy(cv2.threshold(m, 127, 1, cv2.THRESH_BINARY, dst=m)[1])[None]}
        return {"target": torch.from_numpy(cv2.threshold(m, 127, 1, cv2.THRESH_BINARY)[1])[None]}  # 0/1 uint8; the loss casts it

    def loss(self, outputs, batch, recipe):
        import torch
        import torch.nn.functional as F

        params = recipe.loss.params
        pw = float(params.get("pos_weight", 1.0))
        target = batch["target"].to(outputs.dtype)
        loss = F.binary_cross_entropy_with_logits(outputs, target, pos_weight=torch.tensor(pw, device=outputs.device))
        if (recipe.loss.name or self.default_loss) == "bce_dice":
            loss = loss + float(params.get("dice_weight", 1.0)) * soft_dice_loss(outputs, target, float(params.get("smooth", 1.0)))
        return loss

    def predict(self, outputs, batch, frame, options):
        import torch

        prob = torch.sigmoid(outputs.float()).cpu().numpy()[:, 0]
        rows = []
        for k, i in enumerate(batch["index"].tolist()):
            r = frame.iloc[i]
            w, h = int(r["width"]), int(r["height"])
            m = (prob[k] >= options.threshold).astype(np.uint8) * 255
            if m.shape != (h, w):
                m = cv2.resize(m, (w, h), interpolation=cv2.INTER_NEAREST)
            m = drop_small(m, int(round(options.min_area * w * h)))
            rows.append({"sample_id": r["sample_id"], "reason": None, "_mask": m, "_image": str(r["image"])})
        return rows

    def write(self, rows, out):
        for r in rows:
            if r.get("_mask") is None:
                continue
            rel = Path(r["_image"]).with_suffix(".png")
            rel = Path("masks", *(rel.parts[1:] if rel.parts and rel.parts[0] == "images" else rel.parts))
            (out / rel).parent.mkdir(parents=True, exist_ok=True)
            if not cv2.imwrite(str(out / rel), r["_mask"]):
                raise TaskError("cannot write predicted mask", path=out / rel)
            r["mask_pred"] = rel.as_posix()
        return predictions_frame(rows, self.prediction_columns)

    def counts(self, predictions, samples, *, root, pred_root, arrays=None):
        """Per predicted sample: (sample_id, intersection, union, truth empty)."""
        truth_path = samples.set_index("sample_id")["mask"]
        out = []
        for sid, mp in zip(predictions["sample_id"], predictions["mask_pred"]):
            tp = truth_path.get(sid)
            if not isinstance(tp, str):
                raise TaskError("sample has no mask (not in S)", path=root, item=str(sid))
            truth = read_binary(root / tp, "mask", sid)
            if arrays is not None and sid in arrays:
                pred = arrays[sid] > 127
            else:
                if not isinstance(mp, str):
                    raise TaskError("predicted row has no mask_pred", item=str(sid))
                pred = read_binary(Path(mp) if pred_root is None else pred_root / mp, "predicted mask", sid)
            if pred.shape != truth.shape:
                raise TaskError(f"predicted mask is {pred.shape[1]}x{pred.shape[0]}, the sample's "
                                f"{truth.shape[1]}x{truth.shape[0]}", item=str(sid))
            i, u = iou_counts(pred, truth)
            out.append((sid, i, u, not truth.any()))
        return pd.DataFrame(out, columns=["sample_id", "inter", "union", "truth_empty"])

    def metrics(self, predictions, samples, *, root, pred_root, arrays=None):
        done, head = coverage(predictions)
        c = self.counts(done, samples, root=root, pred_root=pred_root, arrays=arrays)
        inter, union = c["inter"].to_numpy(np.int64), c["union"].to_numpy(np.int64)
        summ = iou_summary(inter, union)
        empty = c["truth_empty"].to_numpy(bool)
        res = {"task": self.name, "set": self.set, **head, "iou_mean": summ["iou_mean"], "iou_pooled": summ["iou_pooled"],
               "n_empty_truth": int(empty.sum()),
               "trivial": {"predictor": "all background", "iou_mean": finite(empty.mean()) if len(empty) else None,
                           "iou_pooled": 0.0 if union.sum() > 0 else None}}
        by_tag = {}
        for tag, ids in tag_groups(samples, c["sample_id"]).items():
            sel = c["sample_id"].isin(ids).to_numpy()
            by_tag[tag] = iou_summary(inter[sel], union[sel])
        res["by_tag"] = by_tag
        return res

    def report(self, metrics, predictions, samples, *, root, out):
        from ..evaluate.figures import segmentation_figure

        lines = [f"- IoU mean **{_pct(metrics['iou_mean'])}**, pooled {_pct(metrics['iou_pooled'])} over "
                 f"{metrics['n_predicted']} images ({metrics['n_missing']} without a prediction); all-background "
                 f"predictor: mean {_pct(metrics['trivial']['iou_mean'])}"]
        if metrics["by_tag"]:
            lines += ["", "| tag | n | IoU mean | IoU pooled |", "| --- | --- | --- | --- |"]
            lines += [f"| {t} | {m['n']} | {_pct(m['iou_mean'])} | {_pct(m['iou_pooled'])} |" for t, m in metrics["by_tag"].items()]
        png = segmentation_figure(predictions, samples, root=root, pred_root=out, out=out / "segmentation.png")
        if png:
            lines += ["", f"![examples: image, truth, prediction]({png.name})"]
        return lines

    def table_row(self, doc):
        m = doc["metrics"]
        return {"model": doc.get("label", ""), "IoU mean": _pct(m.get("iou_mean")), "IoU pooled": _pct(m.get("iou_pooled")),
                "n": m.get("n_predicted"), "missing": m.get("n_missing")}


def _pct(x: Any) -> str:
    return "-" if x is None else f"{100 * float(x):.1f}%"
