"""How far the hand method's fit follows its band (issue 12's nineteenth round, docs/sync.md "How the gates were set").

    .venv/bin/python tests/bench/bench_band_slope.py /tmp/w12/zoo27000/z27057 /tmp/w12/zoo9000/z9001 --at -10 0 10

For each zoo session: the fine fit of each band (0.14 m, 0.07 m) and centroid (ordinary, split) with the band drawn
around the truth plus each offset of ``--at`` (ms), the error of its shift (ms) and its 95 % half-width, and the slope
of the 0.14 m fit's shift against the band's centre (the share of the change in the band that follows the band, not
the arm: ``gates.BAND_SLOPE_STEP_S`` widens the half-widths by 1 / (1 - slope)). Not a test: a table for the docs.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository root: tests.zoo below

from pointdata.session import load_session  # noqa: E402
from pointdata.sources import open_recording  # noqa: E402
from pointdata.sync import estimate as E  # noqa: E402
from pointdata.sync.methods import method_named  # noqa: E402
from tests import zoo  # noqa: E402


def band_table(session_dir: Path, offsets_ms: list[float]) -> list[dict]:
    truth = zoo.truth(session_dir)["latency_s"]
    s = load_session(session_dir)
    rec = open_recording(s)
    take = E._open_take(s, rec.pose_track("camera"), rec.pose_track("finger"), rec.frames, None, None)
    meth = method_named("centroid")
    rows = []
    for off in offsets_ms:
        row = {"at_ms": off}
        for radius in (0.14, 0.07):
            for split in (False, True):
                c = E.fine_candidate(take, meth.fine(take, truth + off / 1000, radius, split=split))
                key = f"{radius}{' split' if split else ''}"
                row[key] = (float("nan"), float("nan")) if c is None else ((c[3] - truth) * 1000, c[7] * 1000)
        rows.append(row)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("sessions", nargs="+", type=Path)
    ap.add_argument("--at", nargs="+", type=float, default=[-10.0, 0.0, 10.0], help="band centres, ms off the truth")
    a = ap.parse_args()
    for d in a.sessions:
        rows = band_table(d, a.at)
        for r in rows:
            print(d.name, f"band at {r['at_ms']:+.0f} ms:",
                  " | ".join(f"{k}: {v[0]:+.2f} +-{v[1]:.2f}" for k, v in r.items() if k != "at_ms"))
        lo, hi = rows[0], rows[-1]
        if hi["at_ms"] > lo["at_ms"]:
            print(d.name, "slope (0.14 m):", f"{(hi['0.14'][0] - lo['0.14'][0]) / (hi['at_ms'] - lo['at_ms']):.2f}")


if __name__ == "__main__":
    main()
