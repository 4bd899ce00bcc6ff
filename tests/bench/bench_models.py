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


def measure_model(name: str, *, batch: int = 8, threads: int = 1) -> dict:
    """Parameters, forward time per image (batch 1, no grad) and one Adam train step on a batch of ``batch``
    at the recipe's input size, random init, ``threads`` torch threads. Each time as wall seconds and as
    this thread's CPU seconds (``time.thread_time``: with 1 torch thread the work runs on the calling thread,
    so on a shared machine it is the better estimate of what an idle core takes). Best of 2 after a warm-up."""
    from pointdata.models import count_parameters
    from pointdata.tasks import get_task
    from pointdata.train import load_recipe
    from pointdata.train.engine import build_for

    torch.set_num_threads(threads)
    dev = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    r = load_recipe(REPO / "recipes" / f"{name}.toml")
    r = r.replace(model=r.model.__class__(r.model.name, "", r.model.params))  # random init for timing
    task = get_task(r.data.task)
    torch.manual_seed(0)
    m = build_for(r, task).to(dev)
    x = torch.randn(batch, r.input.channels, r.input.height, r.input.width, device=dev)
    seg = task.name == "segmentation"
    out_shape = (batch, task.out_dim, r.input.height, r.input.width) if seg else (batch, task.out_dim)
    tgt = torch.zeros(out_shape, device=dev)

    def timed(fn, repeat):
        best_w = best_c = float("inf")
        for _ in range(repeat):
            w, c = time.perf_counter(), time.thread_time()
            fn()
            if dev.type == "cuda":
                torch.cuda.synchronize()
            best_w, best_c = min(best_w, time.perf_counter() - w), min(best_c, time.thread_time() - c)
        return best_w, best_c

    m.eval()
    with torch.no_grad():
        m(x[:1])  # warm-up
        fw, fc = timed(lambda: m(x[:1]), 2)
    m.train()
    opt = torch.optim.Adam(m.parameters(), 1e-4)

    def step():
        out = m(x)
        loss = torch.nn.functional.binary_cross_entropy_with_logits(out.reshape(tgt.shape), tgt)
        opt.zero_grad()
        loss.backward()
        opt.step()

    step()  # warm-up (allocates Adam's state)
    sw, sc = timed(step, 1 if r.input.height * r.input.width > 100_000 else 2)
    return {"recipe": name, "model": r.model.name, "params": count_parameters(m), "input": f"{r.input.height}x{r.input.width}",
            "device": str(dev), "threads": threads, "batch": batch, "fwd_wall_s": fw, "fwd_cpu_s": fc,
            "step_wall_s": sw, "step_cpu_s": sc}


def per_model_table(names: list[str], out: Path | None = None, **kw) -> list[dict]:
    """Measure every recipe of ``names`` in this process, one after the other; rows as markdown (and JSON
    lines appended to ``out`` as each finishes, so a bounded run keeps what it measured)."""
    rows = []
    for name in names:
        row = measure_model(name, **kw)
        rows.append(row)
        if out is not None:
            with out.open("a") as f:
                f.write(json.dumps(row) + "\n")
        print(f"| {name} | {row['model']} | {row['params']:,} | {row['input']} | {1000 * row['fwd_cpu_s']:.1f} "
              f"({1000 * row['fwd_wall_s']:.1f}) | {1000 * row['step_cpu_s']:.0f} ({1000 * row['step_wall_s']:.0f}) | "
              f"{row['step_cpu_s'] / row['batch'] / row['fwd_cpu_s']:.1f} |", flush=True)
    return rows


def test_per_model_parameters_forward_and_train_step():
    """Every recipe: ``pytest -m bench tests/bench/bench_models.py -k per_model -s`` (or, bounded, as a script:
    ``python -m tests.bench.bench_models per-model OUT.jsonl [RECIPE...]``)."""
    print("\n| recipe | model | parameters | input | forward ms / image, CPU (wall) | train step ms, batch 8, "
          "CPU (wall) | step per image / forward |")
    per_model_table(sorted(p.stem for p in (REPO / "recipes").glob("*.toml")))


BENCH_SET = dict(participants=192, seconds=6.67, fps=1.5, size_hw=(192, 256))  # + camera=small_camera(256, 192)
# 192 participants x 10 frames (96 / 48 / 48 participants = 960 / 480 / 480 images): every participant its own
# room and clothes, as the paper's S and H come from many environments; with 8 x 60 and 32 x 30 (16 training
# participants) the models learnt the training participants' backgrounds and clothes. Stored at 192x256, the
# renderer's own size (no downscaling), the nearest of the smoke sizes to the paper's 288x384, for every model
# alike: at 96x128 an arm at 3-5 m is 2-4 px wide and PointingNet-S's stride-32 latent 3x4 (docs/models.md).
# PointingNet-S trains at 192x256 (~4x the CPU per epoch of 96x128): 48 epochs (~32 CPU minutes; with 24 it stopped
# half-way, z 2.6-3.05; with 48, z 6.0 and 6.5 on seeds 0 and 1: docs/models.md round 24)
SMOKE_EPOCHS = {"smoke-s-pointingnet": 48, "smoke-s-unet": 24, "smoke-h-cnn-seg": 20, "smoke-h-cnn-noseg": 20}


def test_smoke_recipes_beat_the_trivial_predictors(tmp_path):
    """The smoke recipes on BENCH_SET with the epochs of SMOKE_EPOCHS (plateau patience 4), test participants,
    well above the trivial predictors: best.pt's difference over them at least 3 standard errors of its mean over
    the test participants (smoke_run.margin; docs/models.md "Measured"; one recipe: tests/bench/smoke_run.py)."""
    from pointdata.synth.sets import small_camera, synth_dataset
    from tests.bench.smoke_run import main as smoke_run

    sets = synth_dataset(tmp_path / "smoke", camera=small_camera(256, 192), **BENCH_SET)
    out = {}
    for name, epochs in SMOKE_EPOCHS.items():
        row = smoke_run(str(REPO / "recipes" / f"{name}.toml"), str(sets.dataset), str(tmp_path),
                        {"epochs": epochs, "optim.plateau_patience": 4})
        key = "iou_mean" if "iou_mean" in row["best"] else "accuracy"
        out[name] = (row["best"][key], row["best"]["trivial"][key], row["best"]["margin"]["z"], row["train_cpu_s"])
    (tmp_path / "smoke.json").write_text(json.dumps(out))
    assert all(v[2] >= 3 for v in out.values()), out


if __name__ == "__main__":  # python -m tests.bench.bench_models per-model OUT.jsonl [RECIPE ...]
    import sys

    if len(sys.argv) < 3 or sys.argv[1] != "per-model":
        raise SystemExit("usage: python -m tests.bench.bench_models per-model OUT.jsonl [RECIPE ...]")
    per_model_table(sys.argv[3:] or sorted(p.stem for p in (REPO / "recipes").glob("*.toml")), Path(sys.argv[2]))
