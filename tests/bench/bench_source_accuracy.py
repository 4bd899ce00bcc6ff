"""Label accuracy of every recording format against the synthetic truth (the table in docs/sources.md).

    .venv/bin/pytest -m bench tests/bench/bench_source_accuracy.py -s

One synthetic session per seed (3 s, 30 fps, 120 Hz MoCap, 2 ms frame jitter, one finger dropout)
is re-recorded in each format by tests/source_factories.py, ingested, and compared with the exact
labels. The error left is the interpolation between MoCap samples, which is the same for every
format when the readers lose nothing.
"""

from __future__ import annotations

import pytest

from pointdata.ingest import ingest
from tests.source_factories import (
    base_session,
    compare_to_truth,
    write_c3d,
    write_foxglove_mcap,
    write_motive,
    write_ros2_tf_mcap,
    write_rosbag1,
)

pytestmark = pytest.mark.bench

FORMATS = {
    "motive (mm, quaternion, frames.csv)": lambda o, b: write_motive(o, b),
    "motive (m, Z-up, Euler ZXY, 1.21)": lambda o, b: write_motive(o, b, units="Meters", up="Z", rotation="ZXY",
                                                                   version="1.21"),
    "c3d (4-marker clusters, mm)": lambda o, b: write_c3d(o, b),
    "rosbag1 (/tf TFMessage)": lambda o, b: write_rosbag1(o, b),
    "mcap ROS 2 /tf": lambda o, b: write_ros2_tf_mcap(o, b),
    "mcap foxglove protobuf": lambda o, b: write_foxglove_mcap(o, b),
    "mcap foxglove json": lambda o, b: write_foxglove_mcap(o, b, encoding="json"),
}


def test_source_accuracy_table(tmp_path):
    rows: dict[str, list[dict]] = {}
    for seed in range(3):
        base = base_session(tmp_path / f"s{seed}", seconds=3.0, seed=seed, dropouts=1, jitter_s=0.002)
        for k, (name, write) in enumerate(FORMATS.items()):
            d = write(tmp_path / f"s{seed}" / f"f{k}", base)
            ingest([d], tmp_path / f"s{seed}" / f"ds{k}", progress=False)
            rows.setdefault(name, []).append(compare_to_truth(tmp_path / f"s{seed}" / f"ds{k}", base, f"f{k}"))
    print("\n| source | frames labelled / truth | max position error | max yaw error | max pitch error |")
    print("| --- | --- | --- | --- | --- |")
    for name, rs in rows.items():
        print(f"| {name} | {sum(r['both_ok'] for r in rs)} / {sum(r['truth_ok'] for r in rs)} "
              f"| {max(r['pos_mm'] for r in rs):.4f} mm | {max(r['yaw_deg'] for r in rs):.5f} deg "
              f"| {max(r['pitch_deg'] for r in rs):.5f} deg |")
        assert all(r["agree"] == 1.0 for r in rs)
        assert max(r["pos_mm"] for r in rs) < 1.0 and max(r["yaw_deg"] for r in rs) < 0.05
