"""Accuracy of ``latency_s = "auto"`` over synthetic seeds (the table in docs/sync.md).

    .venv/bin/python tests/bench/bench_sync_accuracy.py --seeds 0-11 --seconds 10

or as a bench test: ``pytest -m bench tests/bench/bench_sync_accuracy.py -s``. Each row: a synthetic
session (seed s, latency drawn uniformly in [0, 150] ms), ingested with latency_s = "auto"; the
estimate's error and the label error against truth.parquet (pointdata.synth.compare_to_truth).
"""

from __future__ import annotations

import argparse
import re
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from pointdata.dataset.reader import read_samples
from pointdata.errors import SyncError
from pointdata.ingest import ingest
from pointdata.synth import SynthConfig, synthesize
from pointdata.synth.compare import compare_to_truth


def run(seeds: list[int], seconds: float, drift_ppm: float = 0.0) -> list[dict]:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        for seed in seeds:
            latency = float(np.random.default_rng(1000 + seed).uniform(0.0, 0.15))
            d = root / f"s{seed}"
            synthesize(d, SynthConfig(seconds=seconds, latency_s=latency, seed=seed, session=f"s{seed}",
                                      drift_ppm=drift_ppm))
            toml = (d / "session.toml").read_text()
            toml = re.sub(r"(?m)^latency_s = .*$", 'latency_s = "auto"', toml)
            if drift_ppm:
                toml = toml.replace("max_gap_s =", 'clock_drift_ppm = "auto"\nmax_gap_s =')
            (d / "session.toml").write_text(toml)
            t0 = time.perf_counter()
            try:
                rep = ingest([d], root / f"ds{seed}", progress=False, jobs=1)
            except SyncError as err:
                rows.append({"seed": seed, "latency_ms": latency * 1000, "error": str(err).split(": ", 1)[-1]})
                continue
            e = rep.sessions[0].sync_estimate
            le = compare_to_truth(read_samples(root / f"ds{seed}"), d, f"s{seed}")
            rows.append({"seed": seed, "latency_ms": latency * 1000, "estimate_ms": e["shift_s"] * 1000,
                         "error_ms": (e["shift_s"] - latency) * 1000, "peak_r": e["peak_r"],
                         "spread_ms": e["spread_s"] * 1000, "drift_ppm": e["drift_ppm"],
                         "pos_max_mm": le.pos_max_mm, "dir_max_deg": le.dir_max_deg,
                         "seconds": time.perf_counter() - t0})
    return rows


def table(rows: list[dict]) -> str:
    out = ["| seed | latency ms | estimate ms | error ms | peak r | spread ms | drift ppm | label pos max mm | "
           "label dir max deg |", "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        if "error" in r:
            out.append(f"| {r['seed']} | {r['latency_ms']:.1f} | refused: {r['error'][:60]} | | | | | | |")
        else:
            out.append(f"| {r['seed']} | {r['latency_ms']:.1f} | {r['estimate_ms']:.1f} | {r['error_ms']:+.2f} | "
                       f"{r['peak_r']:.3f} | {r['spread_ms']:.2f} | {r['drift_ppm']:.0f} | {r['pos_max_mm']:.2f} | {r['dir_max_deg']:.3f} |")
    return "\n".join(out)


@pytest.mark.bench
def test_bench_sync_accuracy():
    rows = run(list(range(6)), 10.0)
    print("\n" + table(rows))
    ok = [r for r in rows if "error_ms" in r]
    assert ok and np.median(np.abs([r["error_ms"] for r in ok])) < 5.0


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="0-11")
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--drift-ppm", type=float, default=0.0)
    a = ap.parse_args()
    lo, _, hi = a.seeds.partition("-")
    seeds = list(range(int(lo), int(hi or lo) + 1))
    print(table(run(seeds, a.seconds, a.drift_ppm)))
