"""``latency_s = "auto"`` on the bug report's simple renderer (tests/issue_renderer.py): right / refused / wrong.

    .venv/bin/python -m tests.issue_renderer /tmp/lines --count 32          # the 4 reported cases + 28 draws
    .venv/bin/python tests/bench/bench_sync_lines.py --root /tmp/lines --count 32 --jobs 2 --json lines.json

The renderer was written from CONVENTIONS.md and the report alone (a straight arm line of fixed pixel width over a
flat background, the fingertip drifting in distance and azimuth): a second generator beside tests/zoo.py that
shares nothing with the estimator. An estimate is *right* within 5 ms of the true latency, *wrong* otherwise; a
refusal (SyncError) is counted apart, with its reason.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from pointdata.errors import SyncError  # noqa: E402
from pointdata.session import load_session  # noqa: E402
from pointdata.sources import open_recording  # noqa: E402
from tests import issue_renderer  # noqa: E402

TOLERANCE_S = 0.005


def run_one(session_dir: str | Path) -> dict:
    from pointdata.sync import estimate_shift

    d = Path(session_dir)
    truth = issue_renderer.truth(d)
    cfg = truth.get("config", {})
    row = {"name": d.name, "latency_s": truth["latency_s"], **{k: cfg.get(k) for k in (
        "width_px", "arm_tone", "drift", "fps", "mocap_hz", "jpeg_quality", "seconds")}}
    s = load_session(d)
    rec = open_recording(s)
    t0 = time.perf_counter()
    try:
        est, _ = estimate_shift(s, rec.pose_track("camera"), rec.pose_track("finger"), rec.frames)
        err = est.shift_s - truth["latency_s"]
        row.update(outcome="right" if abs(err) <= TOLERANCE_S else "wrong", estimate_s=est.shift_s,
                   error_ms=err * 1000, ci_ms=est.ci_s * 1000, stable=est.stable, method=est.method,
                   motion_s=est.motion_s)
    except SyncError as e:
        row.update(outcome="refused", reason=str(e).split("shift: ", 1)[-1][:300])
    row["cpu_s"] = time.perf_counter() - t0
    return row


def summary(rows: list[dict]) -> dict:
    n = len(rows)
    out = {k: sum(r["outcome"] == k for r in rows) for k in ("right", "refused", "wrong")}
    return {"sessions": n, **out, **{f"{k}_pct": 100 * v / max(n, 1) for k, v in out.items()}}


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--root", type=Path, required=True)
    ap.add_argument("--count", type=int, default=32)
    ap.add_argument("--seed-offset", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()
    cfgs = issue_renderer.line_configs(a.count, a.seed_offset)
    dirs = [a.root / c.name for c in cfgs]
    missing = [d for d in dirs if not d.exists()]
    if missing:
        sys.exit(f"{len(missing)} sessions missing under {a.root} (first: {missing[0].name}): "
                 f"python -m tests.issue_renderer {a.root} --count {a.count} --seed-offset {a.seed_offset}")
    with ProcessPoolExecutor(a.jobs) as ex:
        rows = list(ex.map(run_one, dirs))
    for r in rows:
        tail = (f"{r['error_ms']:+.2f} ms +-{r['ci_ms']:.2f} {r['method']}" if r["outcome"] != "refused"
                else r["reason"][:160])
        print(f"| {r['name']} | {r['width_px']} px {r['arm_tone']} | {r['drift']} | {r['fps']:g} fps | "
              f"{r['latency_s'] * 1000:.0f} ms | {r['outcome']} | {tail} |")
    print(json.dumps(summary(rows)))
    if a.json:
        a.json.write_text(json.dumps(rows, indent=1))
