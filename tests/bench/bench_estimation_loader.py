"""Benchmark: the estimation loader (7 channels C = I + D + B from the stored files, resize, augment, batch)
against the decode floor of the same files (JPEG + 16-bit depth PNG + mask PNG, cv2.imread alone), on one
core, best of interleaved rounds.

    .venv/bin/pytest -m bench tests/bench/bench_estimation_loader.py -s
"""

from __future__ import annotations

import os

import cv2
import pytest

from tests.bench.timing import best_of

pytestmark = pytest.mark.bench


def test_estimation_loader_vs_decode_floor(tmp_path):
    import torch

    from pointdata.curation.masks import import_masks
    from pointdata.depth import compute_depth
    from pointdata.splits import load_split
    from pointdata.tasks import get_task
    from pointdata.train.data import TaskDataset
    from pointdata.train.engine import make_loader
    from pointdata.train.recipe import load_recipe
    from tests.factories import make_dataset
    from typer.testing import CliRunner

    from pointdata.cli import app

    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    ds = make_dataset(tmp_path, {f"b{i}": {"participant": f"P0{i}", "seed": i, "seconds": 1.0} for i in (1, 2, 3, 4)})
    for i in (1, 2, 3, 4):
        import_masks(ds, tmp_path / f"b{i}" / "truth" / "masks.json", fmt="coco")
    compute_depth(ds, "truth")
    assert CliRunner().invoke(app, ["split", str(ds), "--name", "main", "--test-fraction", "0.25", "--val-fraction",
                                    "0.25"]).exit_code == 0
    frame = load_split(ds, "main", set="P").train
    root = os.fspath(ds)
    files = [(os.path.join(root, r["image"]), os.path.join(root, r["depth"]), os.path.join(root, r["mask"]))
             for _, r in frame.iterrows()]

    def floor():
        for a, b, c in files:
            cv2.imread(a, cv2.IMREAD_COLOR)
            cv2.imread(b, cv2.IMREAD_UNCHANGED)
            cv2.imread(c, cv2.IMREAD_GRAYSCALE)

    task = get_task("estimation")
    for name, size in (("paper size 288x384", None), ("smoke 72x96", (72, 96))):
        recipe = load_recipe("recipes/e-pointingnet-C.toml")
        recipe = recipe.replace(task={"inputs": "C", "mask": "annotated"}, batch=16)
        if size:
            recipe = recipe.replace(input=recipe.input.__class__(height=size[0], width=size[1], channels=7))
        dsx = TaskDataset(ds, frame, recipe, task, train=True)

        def load():
            for _ in make_loader(dsx, recipe, list(range(len(dsx)))):
                pass

        t_floor, t_load = [], []
        for _ in range(3):  # interleaved rounds
            t_floor.append(best_of(floor, 1))
            t_load.append(best_of(load, 1))
        n = len(files)
        f, l_ = n / min(t_floor), n / min(t_load)
        print(f"\n{name}: {n} samples; decode floor {f:.0f}/s, loader {l_:.0f}/s, loader / floor = {l_ / f:.2f}")
