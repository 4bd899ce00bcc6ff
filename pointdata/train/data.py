"""From samples to batches: decode, crop, resize, augment, normalise (imports torch).

:class:`TaskDataset` is a map-style torch Dataset over the rows of one split side. Per item it asks
the task for the arrays of the sample (:meth:`pointdata.tasks.Task.load`), crops them to ``box`` when
the task gives one, resizes to the recipe's ``[input]`` size (image: area / linear; masks: nearest),
augments training items, and asks the task for the targets. Augmentation randomness comes from
``numpy.random.default_rng([seed, epoch, index])``, so an item is the same whatever the worker, the
process (DDP) or a resume.

Item: ``image`` uint8 (H, W, 3) BGR as decoded (made RGB, channels-first on the device), optional ``channels`` float32 (k, H, W) (the task's extra input
channels), ``index`` int64 (row of the side's frame), and the task's targets. :func:`model_input` turns a
batch into the model's input on its device: RGB as float in [0, 1], normalised with the ImageNet
mean/std when ``[input] normalize``, then the extra channels as they are (uint8 travels to the GPU,
normalising happens there).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pandas as pd
import torch
from torch.utils.data import Dataset

from ..tasks import Task
from .recipe import AugmentConfig, Recipe

MEAN = np.array([0.485, 0.456, 0.406], np.float32)
STD = np.array([0.229, 0.224, 0.225], np.float32)


def _resize(a: np.ndarray, w: int, h: int, nearest: bool) -> np.ndarray:
    if a.shape[1] == w and a.shape[0] == h:
        return a
    if nearest:
        return cv2.resize(a, (w, h), interpolation=cv2.INTER_NEAREST)
    shrink = a.shape[1] > w and a.shape[0] > h
    out = cv2.resize(a, (w, h), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)
    return out if out.ndim == a.ndim else out[..., None]


def augment(arrays: dict[str, Any], aug: AugmentConfig, rng: np.random.Generator) -> bool:
    """In place; returns whether the item was flipped. Geometric: every spatial array; photometric: image."""
    flipped = bool(aug.hflip and rng.uniform() < aug.hflip)
    if flipped:
        for k in ("image", "mask", "channels"):
            if k in arrays:
                arrays[k] = np.ascontiguousarray(arrays[k][:, ::-1])
    img = arrays["image"]
    if aug.color_jitter:
        j = aug.color_jitter
        b, c, s = rng.uniform(1 - j, 1 + j, 3)
        mean = float(np.mean(cv2.mean(img)[:3]))
        img = cv2.convertScaleAbs(img, alpha=b * c, beta=mean * b * (1 - c))  # brightness, then contrast about the mean
        grey = cv2.cvtColor(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), cv2.COLOR_GRAY2BGR)
        img = cv2.addWeighted(img, s, grey, 1 - s, 0)  # saturation
    if aug.blur and rng.uniform() < aug.blur:
        img = cv2.GaussianBlur(img, (0, 0), float(rng.uniform(0.5, 1.5)))
    if aug.cutout and rng.uniform() < aug.cutout:
        h, w = img.shape[:2]
        ch, cw = max(1, int(h * aug.cutout_size)), max(1, int(w * aug.cutout_size))
        y, x = int(rng.integers(0, h - ch + 1)), int(rng.integers(0, w - cw + 1))
        img = img.copy()
        img[y:y + ch, x:x + cw] = 0
    arrays["image"] = img
    return flipped


class TaskDataset(Dataset):
    def __init__(self, root: str | Path, frame: pd.DataFrame, recipe: Recipe, task: Task, *, train: bool):
        self.root = Path(root)
        self.frame = frame.reset_index(drop=True)
        self.rows = self.frame.to_dict("records")  # plain dicts: pandas row access costs ~1 ms an item
        self.recipe = recipe
        self.task = task
        self.options = task.parse_options(recipe.task)
        self.train = train
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.frame)

    def arrays(self, i: int) -> dict[str, Any]:
        """Decoded, cropped and resized arrays of item i (before augmentation)."""
        row = self.rows[i]
        a = self.task.load(self.root, row, self.recipe, self.options)
        box = a.pop("box", None)
        if box is not None:
            x0, y0, x1, y1 = box
            for k in ("image", "mask", "channels"):
                if k in a:
                    a[k] = a[k][y0:y1, x0:x1]
        w, h = self.recipe.input.width, self.recipe.input.height
        a["image"] = np.ascontiguousarray(_resize(np.ascontiguousarray(a["image"]), w, h, False))
        if "mask" in a:
            a["mask"] = _resize(np.ascontiguousarray(a["mask"]), w, h, True)
        if "channels" in a:
            a["channels"] = _resize(np.ascontiguousarray(a["channels"], dtype=np.float32), w, h, False)
        return a

    def __getitem__(self, i: int) -> dict[str, Any]:
        a = self.arrays(i)
        flipped = False
        if self.train:
            rng = np.random.default_rng([self.recipe.seed, self.epoch, i])
            flipped = augment(a, self.recipe.augment, rng)
        img = a["image"]
        n = 3 + (a["channels"].reshape(img.shape[0], img.shape[1], -1).shape[2] if "channels" in a else 0)
        if n != self.recipe.input.channels:
            from ..tasks import TaskError

            raise TaskError(f"the task built {n} input channels but [input] channels = {self.recipe.input.channels}",
                            item=str(self.rows[i]["sample_id"]))
        item = {"image": torch.from_numpy(np.ascontiguousarray(img)),  # (H, W, 3) BGR: made RGB CHW on the device
                "index": torch.tensor(i, dtype=torch.int64)}
        if "channels" in a:
            ch = a["channels"].reshape(img.shape[0], img.shape[1], -1)
            item["channels"] = torch.from_numpy(np.ascontiguousarray(ch.transpose(2, 0, 1), dtype=np.float32))
        item.update(self.task.targets(self.rows[i], a, flipped=flipped, options=self.options))
        return item


def model_input(batch: dict[str, Any], recipe: Recipe, device: Any) -> torch.Tensor:
    """The model's input for a batch, on ``device``: normalised RGB, then the extra channels."""
    x = batch["image"].to(device, non_blocking=True).permute(0, 3, 1, 2)[:, [2, 1, 0]].float().div_(255.0)
    if recipe.input.normalize:
        mean = torch.tensor(MEAN, device=device).view(1, 3, 1, 1)
        std = torch.tensor(STD, device=device).view(1, 3, 1, 1)
        x = (x - mean) / std
    if "channels" in batch:
        x = torch.cat([x, batch["channels"].to(device, non_blocking=True).float()], 1)
    if device.type == "cuda":
        x = x.contiguous(memory_format=torch.channels_last)
    return x


def epoch_order(n: int, seed: int, epoch: int, rank: int = 0, world: int = 1, shuffle: bool = True) -> list[int]:
    """The items one process sees in one epoch: a seeded permutation, padded to a multiple of ``world``
    (so every DDP rank runs the same number of steps), taken every ``world``-th from ``rank``."""
    order = np.random.default_rng([seed, epoch, 7]).permutation(n) if shuffle else np.arange(n)
    if world > 1:
        pad = (-n) % world
        order = np.concatenate([order, order[:pad]])
        order = order[rank::world]
    return order.tolist()
