"""Ingest throughput next to the codec floor, and peak memory against recording length (1x, 4x, 16x).

    .venv/bin/python tests/bench/bench_ingest_scale.py --base-seconds 4
    pytest -m bench tests/bench/bench_ingest_scale.py -s

For each length a synthetic session (640x480 JPEG in ROS 2 MCAP, 30 fps, MoCap 120 Hz) is ingested
by a fresh ``pointdata ingest`` process (``--jobs 1``), whose peak RSS is its VmHWM (polled).
The codec floor is the same frames decoded, resized to 288x384 and JPEG-encoded by OpenCV alone,
on the same thread count: what ingest cannot beat. Ratios are measured side by side.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import cv2
import numpy as np
import pytest

from pointdata.session import load_session
from pointdata.sources import open_recording
from pointdata.synth import SynthConfig, synthesize

ROOT = Path(__file__).resolve().parents[2]


def codec_floor(session_dir: Path, workers: int) -> tuple[int, float]:
    """(frames, seconds) to decode + resize + encode every frame with OpenCV alone (frames read first)."""
    rec = open_recording(load_session(session_dir))
    blobs = [bytes(f.data) for f in rec.frames()]

    def one(b: bytes) -> int:
        img = cv2.imdecode(np.frombuffer(b, np.uint8), cv2.IMREAD_COLOR)
        img = cv2.resize(img, (384, 288), interpolation=cv2.INTER_AREA)
        return len(cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 95])[1])

    t0 = time.perf_counter()
    with ThreadPoolExecutor(workers) as pool:
        list(pool.map(one, blobs))
    return len(blobs), time.perf_counter() - t0


def _hwm_kib(pid: int) -> int:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1])
    except OSError:
        pass
    return 0


def ingest_child(session_dir: Path, out: Path) -> tuple[float, float]:
    """(wall seconds, peak RSS MiB) of one ``pointdata ingest`` child process.

    The peak is the child's VmHWM, polled every 20 ms (the high-water mark of its own address
    space; ``ru_maxrss`` would include the forked copy of this benchmark process before exec).
    """
    code = "from pointdata.cli import main; main()"
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-c", code, "ingest", str(session_dir), "--out", str(out), "--jobs", "1",
                             "-q"], cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)},
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    peak = 0
    while proc.poll() is None:
        peak = max(peak, _hwm_kib(proc.pid))
        time.sleep(0.02)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"ingest failed with exit code {proc.returncode}")
    return wall, peak / 1024


def run(base_seconds: float, factors=(1, 4, 16)) -> list[dict]:
    workers = min(8, (len(os.sched_getaffinity(0)) or 1) + 1)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        for k in factors:
            d = root / f"x{k}"
            synthesize(d, SynthConfig(seconds=base_seconds * k, session=f"x{k}", seed=k))
            n, floor_s = codec_floor(d, workers)
            wall, rss = ingest_child(d, root / f"ds{k}")
            rows.append({"factor": k, "seconds": base_seconds * k, "frames": n, "mcap_mb": (d / "recording.mcap").stat().st_size / 1e6,
                         "floor_fps": n / floor_s, "ingest_fps": n / wall, "ratio": (n / wall) / (n / floor_s),
                         "peak_rss_mib": rss})
    return rows


def table(rows: list[dict]) -> str:
    out = ["| length | frames | MCAP MB | codec floor fps | ingest fps (process wall) | ingest / floor | peak RSS MiB |",
           "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        out.append(f"| {r['factor']}x ({r['seconds']:.0f} s) | {r['frames']} | {r['mcap_mb']:.0f} | {r['floor_fps']:.0f} | "
                   f"{r['ingest_fps']:.0f} | {r['ratio']:.2f} | {r['peak_rss_mib']:.0f} |")
    return "\n".join(out)


@pytest.mark.bench
def test_bench_ingest_scale():
    rows = run(2.0)
    print("\n" + table(rows))
    # flat memory: 16x the frames must not cost anywhere near 16x the memory
    assert rows[-1]["peak_rss_mib"] < 2.0 * rows[0]["peak_rss_mib"]


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--base-seconds", type=float, default=4.0)
    a = ap.parse_args()
    print(table(run(a.base_seconds)))
