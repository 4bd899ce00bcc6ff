"""Each capsule width's wide curve of the arm method on zoo sessions (issue 12's thirteenth round, docs/sync.md):
where each width's curve peaks, how high, its second peak and its ambiguity, for the sessions' shift search.

    nice -n 5 .venv/bin/python tests/bench/arm_widths.py /tmp/w12/zoo0/z046 /tmp/w12/zoo0/z008 --jsonl widths.jsonl

One arm-method wide pass per session with every radius of ``--radii`` (``ArmMethod(radii).wide``, the pass the
estimator runs, all widths drawn from one projection per frame pair); sessions that the motion gate refuses are
skipped with its reason. Prints per session and width the peak's shift (ms) and r; ``--jsonl`` appends a row per
session (the curves too).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from pointdata.errors import SyncError
from pointdata.session import load_session
from pointdata.sources import open_recording
from pointdata.sync import estimate as E
from pointdata.sync.correlation import peak
from pointdata.sync.methods import ArmMethod
from tests import zoo


def widths(d: Path, radii: tuple[float, ...]) -> dict:
    """The session's row: per radius the wide curve's peak (s), its r, the second peak's ratio and the ambiguity."""
    s = load_session(d)
    rec = open_recording(s)
    take = E._open_take(s, rec.pose_track("camera"), rec.pose_track("finger"), rec.frames, None, None)
    meth = ArmMethod(radii)
    meth.wide(take)
    out = []
    for k, rad in enumerate(radii):
        wc = meth.width_curve(k)
        r = wc.r
        if not np.isfinite(r).any():
            out.append({"radius_m": rad, "shift_s": None})
            continue
        s1, i1 = peak(wc.grid, r)
        amb = E._ambiguity(take, wc, s1)
        out.append({"radius_m": rad, "shift_s": float(s1), "r": float(r[i1]), "second": float(E._second_peak(wc, i1, take.period)),
                    "ambiguity": None if amb is None else float(amb),
                    "curve": [None if not np.isfinite(x) else round(float(x), 5) for x in r]})
    truth = zoo.truth(d)["latency_s"] if (d / "zoo.json").exists() else None
    return {"session": str(d), "truth_s": truth, "period_s": take.period, "search_s": [take.lo, take.hi], "widths": out}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("sessions", type=Path, nargs="+")
    ap.add_argument("--radii", default="0.03,0.045,0.0675,0.09", help="capsule radii, m (comma-separated)")
    ap.add_argument("--jsonl", type=Path, default=None, help="append a row per session here")
    a = ap.parse_args()
    radii = tuple(float(x) for x in a.radii.split(","))
    for d in a.sessions:
        t = time.perf_counter()
        try:
            row = widths(d, radii)
        except SyncError as err:
            print(f"{d.name}: skipped ({str(err).split(': ', 2)[-1][:90]})")
            continue
        if a.jsonl:
            with a.jsonl.open("a") as f:
                f.write(json.dumps(row) + "\n")
        cells = ", ".join(f"{w['radius_m'] * 100:g} cm: " + ("-" if w["shift_s"] is None else
                                                            f"{w['shift_s'] * 1000:.1f} ms r {w['r']:.3f}")
                          for w in row["widths"])
        truth = "" if row["truth_s"] is None else f" (truth {row['truth_s'] * 1000:.1f} ms)"
        print(f"{d.name}{truth}: {cells}  [{time.perf_counter() - t:.1f} s]")


if __name__ == "__main__":
    main()
