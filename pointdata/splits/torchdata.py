"""torch Datasets over a split (imports torch; reached through :func:`pointdata.splits.torch_datasets`).

Each item is a dict (default-collatable)::

    image      float32 (3, H, W), RGB in [0, 1], the stored image
    v          float32 (5,): x_m, y_m, z_m, pitch_deg, yaw_deg in the camera frame O_c
               (docs/CONVENTIONS.md); NaN when label_ok is false
    label_ok   bool ()          (set P)
    pointing   float32 ()       1 pointing, 0 not, NaN unknown (set H)
    mask       float32 (1, H, W) 0/1 arm mask; zeros when there is none (see has_mask)
    has_mask   bool ()          (set S)
    index      int64 ()         row in ``dataset.frame``
    sample_id  str              (collated into a list of str)

``transform(item) -> item`` runs last (augmentations, resizing).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pandas as pd
import torch
from torch.utils.data import Dataset

from ..errors import DatasetError
from .store import load_split

V_COLUMNS = ("x_m", "y_m", "z_m", "pitch_deg", "yaw_deg")


class PointingDataset(Dataset):
    """Samples of one side of a split. ``frame``: their rows of samples.parquet (pandas)."""

    def __init__(self, root: str | Path, frame: pd.DataFrame, *, transform: Callable[[dict], dict] | None = None,
                 masks: bool = True):
        self.root = Path(root)
        self.frame = frame.reset_index(drop=True)
        self.transform = transform
        self.masks = masks
        self._v = self.frame[list(V_COLUMNS)].apply(pd.to_numeric, errors="coerce").to_numpy(np.float32, copy=True)
        self._ok = self.frame["label_ok"].to_numpy(bool)
        self._v[~self._ok] = np.nan
        p = self.frame["pointing"]
        known = p.notna().to_numpy(bool)
        self._pointing = np.full(len(p), np.nan, np.float32)
        self._pointing[known] = p[known].astype(bool).to_numpy(np.float32)

    def __len__(self) -> int:
        return len(self.frame)

    def __getitem__(self, i: int) -> dict[str, Any]:
        row = self.frame.iloc[i]
        path = self.root / str(row["image"])
        img = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if img is None:
            raise DatasetError("image missing or unreadable", path=path, item=str(row["sample_id"]))
        image = torch.from_numpy(np.ascontiguousarray(img[:, :, ::-1].transpose(2, 0, 1))).float().div_(255.0)
        h, w = img.shape[:2]
        has_mask = bool(self.masks and isinstance(row["mask"], str))
        mask = torch.zeros((1, h, w), dtype=torch.float32)
        if has_mask:
            mpath = self.root / row["mask"]
            m = cv2.imread(str(mpath), cv2.IMREAD_GRAYSCALE)
            if m is None:
                raise DatasetError("mask missing or unreadable", path=mpath, item=str(row["sample_id"]))
            mask = torch.from_numpy((m > 127).astype(np.float32))[None]
        item = {
            "image": image, "v": torch.from_numpy(self._v[i].copy()), "label_ok": torch.tensor(bool(self._ok[i])),
            "pointing": torch.tensor(float(self._pointing[i])), "mask": mask, "has_mask": torch.tensor(has_mask),
            "index": torch.tensor(i, dtype=torch.int64), "sample_id": str(row["sample_id"]),
        }
        return self.transform(item) if self.transform else item


@dataclass
class SplitDatasets:
    train: PointingDataset
    val: PointingDataset
    test: PointingDataset

    def __iter__(self):
        return iter((self.train, self.val, self.test))


def torch_datasets(dataset: str | Path, name: str, *, set: str | None = None, where: str | None = None,
                   transform: Callable[[dict], dict] | None = None, masks: bool = True) -> SplitDatasets:
    """(train, val, test) :class:`PointingDataset` of split ``name``; ``set``/``where`` as in load_split."""
    frames = load_split(dataset, name, set=set, where=where)
    return SplitDatasets(*(PointingDataset(dataset, f, transform=transform, masks=masks) for f in frames))
