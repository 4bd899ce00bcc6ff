"""The loader against the decode floor, shared by bench_models.py (S, H) and bench_estimation_loader.py (E).

- floor: decoding the files the task reads for each sample (cv2.imread, the same flags as the task) and
  resizing each decoded array to the recipe's input size, as a loader must; in this thread (workers = 0)
  or in ``workers`` threads (the engine's loader threads), nothing batched or kept.
- loader: the engine's own ``make_loader(TaskDataset(..., train=True))`` with ``workers`` loader threads,
  the recipe's augmentations (the flip, and the photometric parameters the items carry), batched.
- model_input: the same batches turned into the model's input by ``pointdata.train.data.model_input`` on the
  CPU (RGB float, photometric augmentation on the batch, normalisation): the work a GPU does in training,
  reported beside the loader (not part of the ratio).

CPU time of this process and its reaped workers (``resource.getrusage``), so that other jobs on a shared
machine do not enter the ratio; interleaved rounds, the smallest time of each. One OpenCV / torch thread.
"""

from __future__ import annotations

import resource
from concurrent.futures import ThreadPoolExecutor
import time
from dataclasses import dataclass, replace
from pathlib import Path

import cv2

ROUNDS = 5


def cpu_seconds() -> float:
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def task_files(task, options, row: dict) -> list[tuple[str, int]]:
    """(relative path, cv2.imread flag) of every file the task's load reads for ``row``."""
    files = [(row["image"], cv2.IMREAD_COLOR)]
    if task.name == "segmentation":
        files.append((row["mask"], cv2.IMREAD_GRAYSCALE))
    elif task.name == "recognition":
        if options.crop == "arm":
            files.append((row["mask"], cv2.IMREAD_GRAYSCALE))
    elif task.name == "estimation":
        from pointdata.estimation.channels import mask_column, parse_inputs

        use_d, use_b = parse_inputs(options.inputs)
        if use_d:
            files.append((row["depth"], cv2.IMREAD_UNCHANGED))
        if use_b:
            files.append((row[mask_column(options.mask)], cv2.IMREAD_GRAYSCALE))
    else:  # pragma: no cover - a new task: say so rather than time a wrong floor
        raise NotImplementedError(task.name)
    return files


class FloorDataset:
    """Item i: decode sample i's files and resize each array to (w, h); returns the bytes decoded."""

    def __init__(self, root: Path, files: list[list[tuple[str, int]]], w: int, h: int):
        self.root, self.files, self.w, self.h = str(root), files, w, h

    def __len__(self) -> int:
        return len(self.files)

    def __getitem__(self, i: int) -> int:
        n = 0
        for rel, flag in self.files[i]:
            a = cv2.imread(f"{self.root}/{rel}", flag)
            if a.shape[1] != self.w or a.shape[0] != self.h:
                a = cv2.resize(a, (self.w, self.h), interpolation=cv2.INTER_AREA)
            n += a.nbytes
        return n


@dataclass
class LoaderRate:
    label: str
    n: int
    workers: int
    floor_cpu: float
    loader_cpu: float
    floor_wall: float
    loader_wall: float
    input_cpu: float  # model_input on the CPU for the same batches

    @property
    def ratio(self) -> float:
        """Loader throughput / floor throughput, by CPU time."""
        return self.floor_cpu / self.loader_cpu

    @property
    def wall_ratio(self) -> float:
        return self.floor_wall / self.loader_wall

    def line(self) -> str:
        n = self.n
        return (f"{self.label:34s} w={self.workers} n={n}: floor {n / self.floor_cpu:6.0f}/s, loader {n / self.loader_cpu:6.0f}/s"
                f" (CPU time), ratio {self.ratio:.2f} (wall {self.wall_ratio:.2f}); model_input on CPU "
                f"{1000 * self.input_cpu / n:.2f} ms/img")


def loader_rate(root: Path, frame, recipe, task, *, label: str, workers: int = 0, rounds: int = ROUNDS) -> LoaderRate:
    import torch
    from torch.utils.data import DataLoader

    from pointdata.train.data import TaskDataset, model_input
    from pointdata.train.engine import make_loader

    cv2.setNumThreads(1)
    torch.set_num_threads(1)
    recipe = replace(recipe, workers=workers)
    data = TaskDataset(root, frame, recipe, task, train=True)
    opts = data.options
    floor_ds = FloorDataset(root, [task_files(task, opts, r) for r in data.rows], recipe.input.width, recipe.input.height)
    order = list(range(len(data)))
    cpu = torch.device("cpu")

    def floor():
        if workers:  # the same number of decoding threads (cv2.imread releases the GIL), no batching
            with ThreadPoolExecutor(workers) as ex:
                sum(ex.map(floor_ds.__getitem__, order, chunksize=recipe.batch))
        else:
            for _ in DataLoader(floor_ds, batch_size=recipe.batch, num_workers=0, collate_fn=sum):
                pass

    def loader():
        for _ in make_loader(data, recipe, order):
            pass

    batches = list(make_loader(data, replace(recipe, workers=0), order))

    def inputs():
        for b in batches:
            model_input(b, recipe, cpu)

    def timed(fn):
        c, t = cpu_seconds(), time.perf_counter()
        fn()
        return cpu_seconds() - c, time.perf_counter() - t

    fc, lc, fw, lw, ic = [], [], [], [], []
    timed(floor), timed(loader)  # warm the page cache and the code paths
    for _ in range(rounds):  # interleaved
        c, w = timed(floor)
        fc.append(c), fw.append(w)
        c, w = timed(loader)
        lc.append(c), lw.append(w)
        if len(ic) < 2:
            ic.append(timed(inputs)[0])
    return LoaderRate(label, len(data), workers, min(fc), min(lc), min(fw), min(lw), min(ic))

