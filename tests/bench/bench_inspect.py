"""Inspect throughput and .rrd size, next to their floors, measured side by side in one run.

    .venv/bin/pytest -m bench tests/bench/bench_inspect.py -s      (BENCH_SECONDS=20 by default)

- frames/s of ``inspect_dataset`` (everything: image, overlays, 3D, series) against the floor of
  reading the same JPEG files from disk, and against logging only the images frame by frame with
  ``rr.log`` (the naive way, no ``send_columns`` batching);
- frames/s of ``inspect_session`` on the raw recording (labelling on the fly, MoCap bodies);
- .rrd bytes per frame against the stored JPEG bytes per frame (the overlays' overhead).
Absolute times are noise on shared machines; the ratios are the result.
"""

from __future__ import annotations

import os

import numpy as np
import pandas as pd
import pytest
import rerun as rr

from pointdata.inspect import inspect_dataset, inspect_session
from pointdata.inspect.scene import FRAME, IMAGE, TIME
from tests.bench.timing import best_of
from tests.factories import make_dataset

pytestmark = pytest.mark.bench



def test_inspect_vs_floor(tmp_path):
    seconds = float(os.environ.get("BENCH_SECONDS", "20"))
    ds = make_dataset(tmp_path, {"bench": {"seconds": seconds, "dropouts": 2}})
    s = pd.read_parquet(ds / "samples.parquet")
    paths = [ds / p for p in s["image"]]
    n = len(paths)
    jpeg = sum(p.stat().st_size for p in paths)
    k = [0]

    def run_inspect():
        k[0] += 1
        inspect_dataset(ds, out=tmp_path / f"d{k[0]}.rrd")

    def run_raw():
        k[0] += 1
        inspect_session(tmp_path / "bench", out=tmp_path / f"r{k[0]}.rrd")

    def floor_read():
        for p in paths:
            p.read_bytes()

    def naive_images():
        k[0] += 1
        rec = rr.RecordingStream("bench")
        rec.save(tmp_path / f"n{k[0]}.rrd")
        for p, fi, t in zip(paths, s["frame_index"], s["t_ns"]):
            rec.set_time(FRAME, sequence=int(fi))
            rec.set_time(TIME, timestamp=np.datetime64(int(t), "ns"))
            rec.log(IMAGE, rr.EncodedImage(contents=p.read_bytes(), media_type="image/jpeg"))
        rec.flush()
        rec.disconnect()

    t_floor = best_of(floor_read)
    t_inspect = best_of(run_inspect)
    t_naive = best_of(naive_images)
    t_raw = best_of(run_raw)
    rrd = (tmp_path / f"d{1}.rrd").stat().st_size
    raw_rrd = max((tmp_path / f"r{i}.rrd").stat().st_size for i in range(1, k[0] + 1) if (tmp_path / f"r{i}.rrd").exists())
    raw_src = (tmp_path / "bench" / "recording.mcap").stat().st_size
    print(f"\nframes: {n} (stored 288x384 JPEG, {jpeg / n / 1e3:.1f} kB/frame), cores: {len(os.sched_getaffinity(0))}")
    print(f"{'':44} {'frames/s':>9} {'time/inspect':>13}")
    for name, t in (("inspect DATASET (all overlays, 3D, series)", t_inspect),
                    ("floor: read the JPEG files", t_floor),
                    ("images only, rr.log per frame", t_naive),
                    ("inspect SESSION_DIR (raw MCAP, 640x480)", t_raw)):
        print(f"{name:44} {n / t:9.1f} {t / t_inspect:13.2f}")
    print(f"dataset .rrd: {rrd / n / 1e3:.1f} kB/frame = {rrd / jpeg:.3f} x the stored JPEG bytes")
    print(f"raw .rrd:     {raw_rrd / n / 1e3:.1f} kB/frame = {raw_rrd / raw_src:.3f} x the recording.mcap bytes")
    assert rrd > jpeg  # the images are in there, as stored
