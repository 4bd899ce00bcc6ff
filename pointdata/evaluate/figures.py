"""PNG figures of report.md (matplotlib, Agg backend; no display needed)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pandas as pd


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def segmentation_figure(predictions: pd.DataFrame, samples: pd.DataFrame, *, root: Path, pred_root: Path, out: Path,
                        n: int = 4) -> Path | None:
    """Rows of (image, truth, prediction) for up to ``n`` predicted samples, spread over the side."""
    done = predictions[predictions["reason"].isna() & predictions["mask_pred"].notna()]
    if done.empty:
        return None
    plt = _plt()
    pick = done.iloc[np.linspace(0, len(done) - 1, min(n, len(done))).round().astype(int)]
    s = samples.set_index("sample_id")
    fig, axes = plt.subplots(len(pick), 3, figsize=(9, 2.4 * len(pick)), squeeze=False)
    for ax_row, (_, r) in zip(axes, pick.iterrows()):
        row = s.loc[r["sample_id"]]
        img = cv2.imread(str(root / row["image"]))[:, :, ::-1]
        truth = cv2.imread(str(root / row["mask"]), cv2.IMREAD_GRAYSCALE)
        pred = cv2.imread(str(pred_root / r["mask_pred"]), cv2.IMREAD_GRAYSCALE)
        inter, union = np.logical_and(pred > 127, truth > 127).sum(), np.logical_or(pred > 127, truth > 127).sum()
        iou = inter / union if union else 1.0
        for ax, im, title in zip(ax_row, (img, truth, pred), (r["sample_id"], "truth", f"prediction (IoU {iou:.2f})")):
            ax.imshow(im, cmap=None if im.ndim == 3 else "gray")
            ax.set_title(title, fontsize=8)
            ax.axis("off")
    fig.tight_layout()
    fig.savefig(out, dpi=80)
    plt.close(fig)
    return out


def recognition_figure(metrics: dict[str, Any], out: Path) -> Path:
    """Confusion matrix, and success rate / certainty by distance (the paper's Figure 11)."""
    plt = _plt()
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.6))
    cm = np.array(metrics["confusion"])
    a.imshow(cm, cmap="Blues")
    for (i, j), v in np.ndenumerate(cm):
        a.text(j, i, str(v), ha="center", va="center", color="black")
    a.set_xticks([0, 1], ["not pointing", "pointing"])
    a.set_yticks([0, 1], ["not pointing", "pointing"])
    a.set_xlabel("predicted")
    a.set_ylabel("truth")
    a.set_title("confusion matrix")
    rows = [r for r in metrics.get("by_distance", []) if r["bin"] != "unknown"]
    if rows:
        x = np.arange(len(rows))
        b.bar(x, [r["success_rate"] or 0 for r in rows], color="#8ab", label="success rate")
        b.plot(x, [np.nan if r["certainty_correct"] is None else r["certainty_correct"] for r in rows], "go-",
               label="certainty (correct)")
        b.plot(x, [np.nan if r["certainty_incorrect"] is None else r["certainty_incorrect"] for r in rows], "rx--",
               label="certainty (incorrect)")
        b.set_xticks(x, [r["bin"] for r in rows], rotation=45, fontsize=7)
        b.set_ylim(0, 1.05)
        b.set_xlabel("distance (m)")
        b.legend(fontsize=7, loc="lower left")
    b.set_title("by distance of the arm from the camera")
    fig.tight_layout()
    fig.savefig(out, dpi=80)
    plt.close(fig)
    return out


def table_figure(title: str, header: list[str], rows: list[list[str]], out: Path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(max(6, 1.6 * len(header)), 0.5 + 0.35 * (len(rows) + 1)))
    ax.axis("off")
    t = ax.table(cellText=rows or [["-"] * len(header)], colLabels=header, loc="center", cellLoc="center")
    t.auto_set_font_size(False)
    t.set_fontsize(8)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out
