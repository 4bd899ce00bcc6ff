"""Ingest throughput next to the codec floor, measured side by side in one run.

    ./run.sh bench -k ingest_vs_floor        (or: .venv/bin/pytest -m bench tests/bench/bench_ingest.py -s)

Floor: the same JPEG frames decoded, resized to 288x384 and re-encoded (quality 95) by OpenCV
alone, from bytes already in memory, no MCAP, no labels, no files written; once in a plain loop
and once in a thread pool of the same size as ingest's. Report: frames/s of each and the ratios.
Absolute times are noise on shared machines; the ratios are the result.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import cv2
import pytest

from pointdata.ingest import ingest
from pointdata.session import load_session
from pointdata.sources import open_recording
from tests.bench.timing import best_of
from tests.factories import make_session

pytestmark = pytest.mark.bench


def _codec(data: bytes) -> int:
    import numpy as np

    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    small = cv2.resize(img, (384, 288), interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".jpg", small, [cv2.IMWRITE_JPEG_QUALITY, 95])
    return len(buf)



def test_ingest_vs_floor(tmp_path):
    seconds = float(os.environ.get("BENCH_SECONDS", "20"))
    s = make_session(tmp_path, "bench", seconds=seconds)
    frames = [bytes(f.data) for f in open_recording(load_session(s)).frames()]
    n = len(frames)
    workers = min(8, len(os.sched_getaffinity(0)) + 1)
    k = [0]

    def run_ingest():
        k[0] += 1
        ingest([s], tmp_path / f"ds{k[0]}", progress=False, workers=workers)

    def floor_serial():
        for f in frames:
            _codec(f)

    def floor_threads():
        with ThreadPoolExecutor(workers) as pool:
            list(pool.map(_codec, frames))

    # interleaved rounds share the machine's noise fairly; the best of each is kept
    rounds = int(os.environ.get("BENCH_ROUNDS", "5"))
    t_floor1 = t_ingest = t_floorn = float("inf")
    for _ in range(rounds):
        t_floor1 = min(t_floor1, best_of(floor_serial, 1))
        t_ingest = min(t_ingest, best_of(run_ingest, 1))
        t_floorn = min(t_floorn, best_of(floor_threads, 1))
    print(f"\nframes: {n} (640x480 JPEG -> 288x384), cores: {len(os.sched_getaffinity(0))}, ingest workers: {workers}")
    print(f"{'':28} {'frames/s':>9}  ingest time / floor time  (best of {rounds} interleaved rounds)")
    for name, t in (("ingest (MCAP -> dataset)", t_ingest), ("floor: OpenCV, one thread", t_floor1),
                    (f"floor: OpenCV, {workers} threads", t_floorn)):
        print(f"{name:28} {n / t:9.1f} {t_ingest / t:24.2f}")
    assert n > 0
