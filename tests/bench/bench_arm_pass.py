"""The arm method's pass (pointdata.sync.arm.arm_pass): its per-pair sums in OpenCV calls against the same sums
spelled out pixel by pixel (the pass before, kept as tests/test_sync_arm.py's reference), side by side in one run.

    nice -n 15 .venv/bin/python tests/bench/bench_arm_pass.py /tmp/zoo12/z053 /tmp/zoo12/z000 --frames 300

Each session: one pass over its first ``--frames`` frames with the grid the windows use (+-3 frame periods at 1 ms
around the middle of the search range), first with the reference, then as the estimator runs it; the sums must agree
to float rounding. Prints the seconds of each and their ratio.
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from pointdata.session import load_session
from pointdata.sources import open_recording
from pointdata.sync import arm
from pointdata.sync import estimate as E
from tests.test_sync_arm import _reference_sums


def _one(d: Path, frames: int) -> tuple[float, float, float]:
    s = load_session(d)
    rec = open_recording(s)
    cam, fin = rec.pose_track("camera"), rec.pose_track("finger")
    take = E._open_take(s, cam, fin, rec.frames, None, None)
    geo = arm.ArmGeometry(s, cam, fin)
    mid = 0.5 * (take.lo + take.hi)
    grid = np.arange(mid - 3 * take.period, mid + 3 * take.period + 0.0005, 0.001)
    out, secs = [], []
    fast = arm.pair_sums
    for pair in (lambda ch, seg, rad: _reference_sums(ch // 255, seg, rad), fast):
        arm.pair_sums = pair
        try:
            t = time.perf_counter()
            out.append(arm.arm_pass(itertools.islice(take.frames(), frames), geo, grid, take.block_of, take.n_blocks,
                                    take.keep)[0])
            secs.append(time.perf_counter() - t)
        finally:
            arm.pair_sums = fast
    rel = float(np.max(np.abs(out[1] - out[0]) / np.maximum(np.abs(out[0]), 1e-9)))
    return secs[0], secs[1], rel


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("sessions", nargs="+", type=Path)
    ap.add_argument("--frames", type=int, default=300)
    a = ap.parse_args()
    print("| session | reference s | arm_pass s | ratio | largest relative difference of the sums |")
    print("| --- | --- | --- | --- | --- |")
    for d in a.sessions:
        ref, new, rel = _one(d, a.frames)
        print(f"| {d.name} | {ref:.1f} | {new:.1f} | {ref / new:.2f} | {rel:.1e} |", flush=True)


if __name__ == "__main__":
    main()
