"""Ingest throughput for a Motive CSV + video session, next to the video codec floor, side by side.

    .venv/bin/pytest -m bench tests/bench/bench_ingest_motive.py -s

The session: the synthetic rig's MoCap at 120 Hz written as a Motive 1.23 CSV (mm, quaternions)
plus an MJPG .avi of the frames (640x480) and a frame-times CSV. The floor: the same video decoded
frame by frame with cv2.VideoCapture, each frame resized to 288x384 and JPEG-encoded (quality 95),
with encoding on as many threads as ingest uses; no CSV, no labels, no files written. Best of
interleaved rounds; the ratio is the result (absolute times are noise on shared machines).
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import cv2
import pytest

from pointdata.ingest import ingest
from tests.bench.timing import best_of
from tests.source_factories import base_session, write_motive

pytestmark = pytest.mark.bench


def _encode(img):
    small = cv2.resize(img, (384, 288), interpolation=cv2.INTER_AREA)
    return len(cv2.imencode(".jpg", small, [cv2.IMWRITE_JPEG_QUALITY, 95])[1])


def test_motive_csv_video_ingest_vs_floor(tmp_path):
    from pointdata.synth.session import SynthConfig

    seconds = float(os.environ.get("BENCH_SECONDS", "20"))
    base = base_session(tmp_path, "base", seconds=seconds, camera=SynthConfig().camera)
    s = write_motive(tmp_path / "motive", base)
    video = next(p for p in s.iterdir() if p.suffix == ".avi")
    workers = min(8, len(os.sched_getaffinity(0)) + 1)
    k = [0]

    def run_ingest():
        k[0] += 1
        ingest([s], tmp_path / f"ds{k[0]}", progress=False, workers=workers)

    def floor():
        cap = cv2.VideoCapture(str(video))
        with ThreadPoolExecutor(workers) as pool:
            futs = []
            while True:
                ok, img = cap.read()
                if not ok:
                    break
                futs.append(pool.submit(_encode, img))
            n = sum(1 for f in futs if f.result())
        cap.release()
        return n

    n = floor()
    rounds = int(os.environ.get("BENCH_ROUNDS", "3"))
    t_floor = t_ingest = float("inf")
    for _ in range(rounds):
        t_floor = min(t_floor, best_of(floor, 1))
        t_ingest = min(t_ingest, best_of(run_ingest, 1))
    print(f"\nMotive CSV + MJPG video: {n} frames 640x480 -> 288x384, {len(base.mocap_ns)} MoCap rows, "
          f"{workers} workers, best of {rounds} rounds")
    print(f"{'':34} {'frames/s':>9}  ingest time / floor time")
    print(f"{'ingest (CSV + video -> dataset)':34} {n / t_ingest:9.1f}  {1.0:12.2f}")
    print(f"{'floor: VideoCapture + resize + JPEG':34} {n / t_floor:9.1f}  {t_ingest / t_floor:12.2f}")
    assert n == len(base.frames)
