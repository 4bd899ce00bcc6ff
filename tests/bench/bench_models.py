"""Benchmarks of the training machinery (``pytest -m bench tests/bench/bench_models.py -s``).

- the loader (decode, resize, augment, batch) against the decode floor of the same files, same cores and
  worker count (tests/bench/loader_timing.py; with bench_estimation_loader.py for E's 7 channels)
- per model: parameters, forward time per image on CPU (GPU when present), train step time, at the recipe's size
- the smoke recipes on the synthetic sets: S IoU and H accuracy against the trivial predictors, test participants

Ratios are measured side by side in one run; absolute times depend on the machine (and its load).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest

from tests.bench.timing import best_of

pytestmark = pytest.mark.bench
torch = pytest.importorskip("torch")
REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def demo_ds(tmp_path_factory):
    """A 288x384 dataset of 4 participants (the paper's stored size) with masks and labels."""
    from pointdata.synth.sets import synth_dataset

    return synth_dataset(tmp_path_factory.mktemp("bench-ds"), participants=4, seconds=6.0, fps=10).dataset


LOADER_RECIPES = ("h-cnn-noseg", "h-cnn-seg", "s-unet", "smoke-s-unet")


def _loader_rates(ds: Path, workers: int):
    from pointdata.splits import load_split
    from pointdata.tasks import get_task
    from pointdata.train import load_recipe
    from tests.bench.loader_timing import loader_rate

    out = []
    for name in LOADER_RECIPES:
        r = load_recipe(REPO / "recipes" / f"{name}.toml")
        task = get_task(r.data.task)
        frame = load_split(ds, "main", set=task.set).train
        aug = r.augment
        label = f"{name} {r.input.height}x{r.input.width}" + (" +photo" if aug.color_jitter or aug.blur or aug.cutout else "")
        out.append(loader_rate(ds, frame, r, task, label=label, workers=workers))
        print(out[-1].line())
    return out


@pytest.mark.parametrize("workers", [0, 2])
def test_loader_keeps_up_with_the_decode_floor(demo_ds, workers):
    """S and H loaders (decode, resize, flip, photometric parameters, batch; IPC with workers) >= 0.9x the
    decode floor of the same files on the same worker count, by CPU time."""
    print()
    rows = _loader_rates(demo_ds, workers)
    assert all(r.ratio >= 0.9 for r in rows), [(r.label, round(r.ratio, 2)) for r in rows]


def test_per_model_parameters_forward_and_train_step():
    from pointdata.models import count_parameters
    from pointdata.tasks import get_task
    from pointdata.train import load_recipe
    from pointdata.train.engine import build_for

    torch.set_num_threads(2)
    dev = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    names = sorted(p.stem for p in (REPO / "recipes").glob("*.toml"))
    print(f"\n{'recipe':22s} {'model':14s} {'params':>10s} {'fwd ms/img':>11s} {'step ms (b=2)':>14s}  device={dev}")
    for name in names:
        r = load_recipe(REPO / "recipes" / f"{name}.toml")
        r = r.replace(model=r.model.__class__(r.model.name, "", r.model.params))  # random init for timing
        task = get_task(r.data.task)
        m = build_for(r, task).to(dev)
        x = torch.randn(2, r.input.channels, r.input.height, r.input.width, device=dev)
        m.eval()
        with torch.no_grad():
            fwd = best_of(lambda: m(x[:1]), 2)
        m.train()
        opt = torch.optim.Adam(m.parameters(), 1e-4)
        tgt = torch.zeros(2, 1, r.input.height, r.input.width, device=dev) if task.name == "segmentation" else torch.zeros(2, 1, device=dev)

        def step():
            out = m(x)
            loss = torch.nn.functional.binary_cross_entropy_with_logits(out, tgt)
            opt.zero_grad()
            loss.backward()
            opt.step()

        st = best_of(step, 2)
        print(f"{name:22s} {r.model.name:14s} {count_parameters(m):10,d} {fwd * 1000:11.1f} {st * 1000:14.1f}")
        del m, opt


def test_smoke_recipes_beat_the_trivial_predictors(tmp_path):
    from pointdata.evaluate import evaluate_run
    from pointdata.synth.sets import small_camera, synth_dataset
    from pointdata.train.engine import train

    sets = synth_dataset(tmp_path / "smoke", participants=8, seconds=40.0, fps=1.5, camera=small_camera(256, 192),
                         size_hw=(96, 128))
    out = {}
    for name in ("smoke-s-pointingnet", "smoke-s-unet", "smoke-h-cnn-seg", "smoke-h-cnn-noseg"):
        t0 = time.perf_counter()
        train(REPO / "recipes" / f"{name}.toml", sets.dataset, "main", tmp_path / name, progress=False)
        dt = time.perf_counter() - t0
        m = evaluate_run(tmp_path / name, sets.dataset, "main", side="test", out=tmp_path / f"ev-{name}", progress=False).metrics
        key = "iou_mean" if m["task"] == "segmentation" else "accuracy"
        out[name] = (m[key], m["trivial"][key], dt)
        extra = f" (pooled {m['iou_pooled']:.3f})" if key == "iou_mean" else f" (f1 {m['f1']})"
        print(f"{name:22s} trained in {dt:5.1f} s; test {key} {m[key]:.3f}{extra}, trivial {m['trivial'][key]:.3f}")
    (tmp_path / "smoke.json").write_text(json.dumps(out))
    assert all(v[0] > v[1] for v in out.values()), out
