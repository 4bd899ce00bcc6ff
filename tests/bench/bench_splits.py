"""Split building over 200,000 samples, next to reading the same samples table, side by side.

    .venv/bin/pytest -m bench tests/bench/bench_splits.py -s

Table: synthetic_samples(200_000) with 48 participants x 4 sessions in 6 environments (no images).
Timed (best of 5, wall and process CPU time): ``build_split`` for the main configurations, ``write_split`` + ``check_split``
(no images) on a dataset folder, against ``pandas.read_parquet`` of the samples table (the cost
any split has to pay) and a frame-level random permutation (what a leaky split costs).
Absolute times are noise on shared machines; the ratios are the result.
"""

from __future__ import annotations

import json
import time

import numpy as np
import pandas as pd
import pytest

from pointdata.splits import SplitConfig, build_split, check_split, write_split
from tests.factories import synthetic_samples

pytestmark = pytest.mark.bench
N = 200_000


def best_of(fn, repeat: int = 5) -> tuple[float, float]:
    """(best wall time, best CPU time of this process) in seconds. CPU time is what a shared machine distorts least."""
    wall, cpu = [], []
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    return min(wall), min(cpu)


def test_split_200k(tmp_path):
    df = synthetic_samples(N, participants=48, sessions_per=4, environments=6, seed=0)
    df["tags"] = [[] for _ in range(N)]
    rng = np.random.default_rng(0)
    df["pointing"] = pd.array(np.where(rng.uniform(size=N) < 0.5, rng.uniform(size=N) < 0.7, None), dtype=object)
    ds = tmp_path / "ds"
    (ds).mkdir()
    df.drop(columns=["tags"]).assign(tags=[[] for _ in range(N)]).to_parquet(ds / "samples.parquet", index=False)
    t_read = best_of(lambda: pd.read_parquet(ds / "samples.parquet"))
    t_perm = best_of(lambda: pd.DataFrame({"sample_id": df["sample_id"], "side": np.where(rng.permutation(N) < N // 4, "test", "train")}))
    configs = {
        "participant, test 0.25": SplitConfig(),
        "participant, test 0.25 + val 0.1": SplitConfig(val_fraction=0.1),
        "participant, 5 folds": SplitConfig(folds=5),
        "participant, leave-one-out": SplitConfig(leave_one_out=True),
        "participant+environment, --drop-crossing": SplitConfig(by=("participant", "environment"), drop_crossing=True),
    }
    rows = {}
    for name, cfg in configs.items():
        rows[name] = best_of(lambda cfg=cfg: build_split(df, cfg, name="bench"))
    res = build_split(df, SplitConfig(val_fraction=0.1), name="bench")
    t_write = best_of(lambda: write_split(ds, res))
    t_check = best_of(lambda: check_split(ds, "bench"), repeat=3)
    assert check_split(ds, "bench") == []
    print(f"\nsplits over {N} samples (48 participants, 192 sessions, 6 environments), best of 5, wall / CPU:")

    def line(label: str, t: tuple[float, float]) -> None:
        print(f"  {label:<52} {t[0] * 1000:7.1f} / {t[1] * 1000:7.1f} ms   ({t[0] / t_read[0]:.2f}x / {t[1] / t_read[1]:.2f}x)")

    line("read samples.parquet", t_read)
    line("frame-level random permutation", t_perm)
    for name, t in rows.items():
        line(f"build_split {name}", t)
    line("write_split (parquet + json)", t_write)
    line("check_split (no images)", t_check)
    print("  balance of the val 0.1 split (pp):", json.dumps(res.balance["max_pp"]))
    assert max(t[0] for t in rows.values()) < 1.0
