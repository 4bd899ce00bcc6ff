"""``pointdata study``: the data-size study of the paper's Figures 15-17.

For every N_s in ``ns`` (ascending; ``0`` or a number >= the train side's S samples means all of them):
train the S recipe on a seeded subset of N_s S samples of the train side, store its masks
(``predict-masks --force``), then for every N_p in ``np_`` train the E recipe (``mask = "predicted"``)
on a seeded subset of N_p P samples of the train side and evaluate it on the test side. The subsets are
expressed as the recipes' ``[data] where`` (the other train samples are excluded; val and test sides stay
whole), so every cell is an ordinary run + evaluation under ``OUT/cells/``.

Writes ``OUT/study.csv`` (n_s, n_p, position_rmse_mm, yaw_mae_deg, pitch_mae_deg, run and eval paths),
``OUT/study.json`` and three heatmaps ``OUT/heatmap_{yaw,pitch,position}.png``: the error per (N_p, N_s)
cell, and, as the paper's black curve on the right axis, the error against N_p with the S model of the
largest N_s. The dataset is left holding the masks of the largest N_s.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..errors import PointdataError

METRICS = (("yaw", "yaw_mae_deg", "yaw MAE (deg)"), ("pitch", "pitch_mae_deg", "pitch MAE (deg)"),
           ("position", "position_rmse_mm", "position RMSE (mm)"))


class StudyError(PointdataError):
    """The study cannot be run as asked."""


def _exclude(all_ids: list[str], keep: list[str]) -> str:
    drop = sorted(set(all_ids) - set(keep))
    return "" if not drop else "not (sample_id in " + json.dumps(drop) + ")"


def _subset(ids: list[str], n: int, seed: int) -> list[str]:
    if n <= 0 or n >= len(ids):
        return list(ids)
    return sorted(np.random.default_rng(seed).choice(ids, size=n, replace=False).tolist())


def run_study(s_recipe: str | Path, e_recipe: str | Path, dataset: str | Path, split: str, *, ns: list[int],
              np_: list[int], out: str | Path, seed: int = 0, progress: bool = False) -> pd.DataFrame:
    from ..evaluate import evaluate_run
    from ..splits import load_split
    from ..train.engine import train
    from ..train.recipe import load_recipe
    from .predict_masks import predict_masks

    out, root = Path(out), Path(dataset)
    if out.exists() and any(out.iterdir()):
        raise StudyError("exists and is not empty; give a new folder", path=out)
    rs, re_ = load_recipe(s_recipe), load_recipe(e_recipe)
    if rs.data.task != "segmentation" or re_.data.task != "estimation":
        raise StudyError(f"needs a segmentation recipe and an estimation recipe, got {rs.data.task!r} and {re_.data.task!r}")
    if re_.task.get("mask", "predicted") != "predicted" or re_.task.get("inputs", "C") not in ("I+B", "C"):
        raise StudyError("the E recipe must read predicted masks (inputs I+B or C, mask = \"predicted\")", path=e_recipe,
                         item="task")
    if not ns or not np_:
        raise StudyError("give at least one N_s and one N_p")
    train_side = load_split(root, split).train
    from ..dataset.reader import sets

    m = sets(train_side)
    s_ids = train_side.loc[m["S"], "sample_id"].tolist()
    p_ids = train_side.loc[m["P"], "sample_id"].tolist()
    all_ids = train_side["sample_id"].tolist()
    ns = sorted({len(s_ids) if (n <= 0 or n >= len(s_ids)) else n for n in ns})
    np_ = sorted({len(p_ids) if (n <= 0 or n >= len(p_ids)) else n for n in np_})
    cells = out / "cells"
    cells.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    for n_s in ns:
        keep = _subset(s_ids, n_s, seed)
        rec_s = rs.replace(name=f"{rs.name}-ns{n_s}", data=dataclasses.replace(rs.data, where=_exclude(all_ids, keep)))
        run_s = cells / f"s-ns{n_s}"
        train(rec_s, root, split, run_s, progress=progress)
        predict_masks(run_s, root, force=True, progress=progress)
        for n_p in np_:
            keep_p = _subset(p_ids, n_p, seed)
            rec_e = re_.replace(name=f"{re_.name}-ns{n_s}-np{n_p}",
                                data=dataclasses.replace(re_.data, where=_exclude(all_ids, keep_p)))
            run_e, ev = cells / f"e-ns{n_s}-np{n_p}", cells / f"eval-ns{n_s}-np{n_p}"
            train(rec_e, root, split, run_e, progress=progress)
            res = evaluate_run(run_e, root, split, side="test", out=ev, progress=progress,
                               command=f"pointdata study (N_s={n_s}, N_p={n_p})")
            mt = json.loads((ev / "metrics.json").read_text())
            rows.append({"n_s": n_s, "n_p": n_p, **{k: mt.get(k) for _, k, _ in METRICS}, "run_s": str(run_s),
                         "run_e": str(run_e), "eval": str(ev)})
            del res
    table = pd.DataFrame(rows)
    table.to_csv(out / "study.csv", index=False)
    (out / "study.json").write_text(json.dumps({"dataset": str(root.resolve()), "split": split, "s_recipe": str(s_recipe),
                                                "e_recipe": str(e_recipe), "ns": ns, "np": np_, "seed": seed,
                                                "cells": rows}, indent=2) + "\n")
    heatmaps(table, out)
    return table


def heatmaps(table: pd.DataFrame, out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    made = []
    ns, nps = sorted(table["n_s"].unique()), sorted(table["n_p"].unique())
    for name, key, label in METRICS:
        grid = table.pivot(index="n_s", columns="n_p", values=key).reindex(index=ns, columns=nps).to_numpy(float)
        fig, ax = plt.subplots(figsize=(1.6 + 1.1 * len(nps), 1.4 + 0.9 * len(ns)))
        im = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis_r")
        for i in range(len(ns)):
            for j in range(len(nps)):
                if np.isfinite(grid[i, j]):
                    ax.text(j, i, f"{grid[i, j]:.1f}", ha="center", va="center", color="w", fontsize=8)
        ax.set_xticks(range(len(nps)), [str(n) for n in nps])
        ax.set_yticks(range(len(ns)), [str(n) for n in ns])
        ax.set_xlabel("N_p (P samples training E)")
        ax.set_ylabel("N_s (S samples training S)")
        fig.colorbar(im, ax=ax, label=label, pad=0.15)
        ax2 = ax.twinx()  # the paper's black curve: E against N_p with the S of the largest N_s
        ax2.plot(range(len(nps)), grid[-1], "k-o", ms=3)
        ax2.set_ylabel(f"{label}, S with N_s = {ns[-1]}")
        ax.set_title(f"{label} against the data sizes (paper Figures 15-17)", fontsize=9)
        fig.tight_layout()
        p = out / f"heatmap_{name}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        made.append(p)
    return made
