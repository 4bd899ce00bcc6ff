"""End to end from Python: synthesise two participants' sessions, ingest, validate, score, query.

    .venv/bin/python examples/quickstart.py [OUT_DIR]
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import pointdata as pdt
from pointdata.query import select
from pointdata.synth.compare import compare_to_truth


def main(out: Path) -> None:
    sessions = []
    for i, participant in enumerate(["P01", "P02"]):
        d = out / f"{participant}-take1"
        pdt.synthesize(d, pdt.SynthConfig(seconds=5, latency_s=0.03 + 0.02 * i, clock_offset_s=0.1,
                                          jitter_s=0.002, dropouts=1, participant=participant, seed=i))
        sessions.append(d)
    report = pdt.ingest(sessions, out / "dataset", progress=False)
    print(report.summary())
    assert pdt.validate(out / "dataset") == []
    ds = pdt.Dataset.open(out / "dataset")
    for d in sessions:
        e = compare_to_truth(ds.samples, d, session=d.name)
        print(f"{d.name}: position max {e.pos_max_mm:.4f} mm, direction max {e.dir_max_deg:.4f} deg")
    near = select(ds.samples, "P and distance_m < 3 and abs(yaw_deg) < 60")
    print(f"{len(near)} P samples closer than 3 m with |yaw| < 60 deg")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp(prefix="pointdata-")))
