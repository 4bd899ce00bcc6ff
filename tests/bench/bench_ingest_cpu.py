"""Ingest against the codec floor in CPU seconds (user + sys, all threads), side by side in one run.

    nice -n 15 .venv/bin/python tests/bench/bench_ingest_cpu.py SESSION_DIR --rounds 3 [--baseline OTHER_CHECKOUT]

Floor: OpenCV alone decoding, resizing (288x384, INTER_AREA) and JPEG-encoding (q95) the session's
frames, held in memory, in a pool of 3 threads. Ingest: ``ingest([SESSION], ..., workers=3, jobs=1)``
of this checkout (and of ``--baseline``, another checkout, e.g. the main branch), each in its own
process, its own CPU time (start-up excluded). Rounds are interleaved; the best of each is kept.
CPU time is what a shared machine cannot blur (wall-clock ratios on a loaded 2-core machine are
noise); with the cores to itself, ingest's throughput / the floor's is about floor CPU / ingest CPU.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

FLOOR = """
import sys, time, cv2, numpy as np
from concurrent.futures import ThreadPoolExecutor
from pointdata.session import load_session
from pointdata.sources import open_recording
frames = [bytes(f.data) for f in open_recording(load_session(sys.argv[1])).frames()]
def codec(b):
    img = cv2.imdecode(np.frombuffer(b, np.uint8), cv2.IMREAD_UNCHANGED)
    small = cv2.resize(img, (384, 288), interpolation=cv2.INTER_AREA)
    return len(cv2.imencode('.jpg', small, [cv2.IMWRITE_JPEG_QUALITY, 95])[1])
c = time.process_time(); t = time.perf_counter()
with ThreadPoolExecutor(3) as p: list(p.map(codec, frames))
print(time.process_time() - c, time.perf_counter() - t, len(frames))
"""
INGEST = """
import sys, time, shutil
from pointdata.ingest import ingest
o = sys.argv[2]; shutil.rmtree(o, ignore_errors=True)
c = time.process_time(); t = time.perf_counter()
ingest([sys.argv[1]], o, progress=False, workers=3, jobs=1)
print(time.process_time() - c, time.perf_counter() - t)
"""


def _run(code: str, checkout: Path, *args: str) -> list[float]:
    env = {**os.environ, "PYTHONPATH": str(checkout), "PYTHONDONTWRITEBYTECODE": "1"}
    r = subprocess.run([sys.executable, "-c", code, *args], env=env, capture_output=True, text=True, cwd="/tmp")
    if r.returncode:
        raise RuntimeError(r.stderr[-2000:])
    return [float(x) for x in r.stdout.split()]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("session", type=Path)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--baseline", type=Path, help="another checkout to measure next to this one")
    ap.add_argument("--work", type=Path, default=Path("/tmp/pointdata-bench-cpu"))
    a = ap.parse_args()
    runs = [("floor", FLOOR, ROOT, (str(a.session),)), ("this checkout", INGEST, ROOT, (str(a.session), str(a.work / "new")))]
    if a.baseline:
        runs.append(("baseline", INGEST, a.baseline, (str(a.session), str(a.work / "old"))))
    best: dict[str, list[float]] = {}
    n = 0
    for _ in range(a.rounds):
        for name, code, checkout, args in runs:
            v = _run(code, checkout, *args)
            if len(v) > 2:
                n = int(v[2])
            b = best.setdefault(name, [float("inf"), float("inf")])
            b[0], b[1] = min(b[0], v[0]), min(b[1], v[1])
    print(json.dumps({"frames": n, "cpu_s": {k: round(v[0], 2) for k, v in best.items()},
                      "wall_s": {k: round(v[1], 2) for k, v in best.items()}}))
    for k in best:
        if k != "floor":
            print(f"{k}: floor CPU / ingest CPU = {best['floor'][0] / best[k][0]:.2f} "
                  f"(wall, noisy when shared: {best['floor'][1] / best[k][1]:.2f})")


if __name__ == "__main__":
    main()
