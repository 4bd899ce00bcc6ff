"""The estimator's cost with and without one of the zoo bench's knobs, side by side in one run (a benchmark).

    .venv/bin/python tests/bench/bench_sync_side_by_side.py ZOO_WIDENED_CHECKS=0 /tmp/w12/zoo16000/z16012 ...

Each session is estimated ``--repeat`` times (default 2) with the knob and as many without it, alternating, so that
the ratio (default / knob) is measured on the same machine at the same time; absolute times on a shared machine are
noise. The knobs are tests/bench/bench_sync_zoo.py's; they set the estimator's module constants, which its run_one puts
back after each run, so that the default's runs are the default's. The last line also names the sessions whose estimate or
refusal the knob changes (for a knob that should change only the cost, e.g. ZOO_NO_CENTROID_MEMO=1: none).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from tests.bench.bench_sync_zoo import run_one  # noqa: E402


SAME = ("outcome", "method", "estimate_s", "ci_ms", "band_m", "combined_band_m", "band_slope", "reason")


def side_by_side(knob: str, sessions: list[str], repeat: int = 2) -> dict:
    """{"knob": seconds, "default": seconds, "ratio": default / knob, "differ": the sessions whose estimate or refusal
    (the row's ``SAME`` fields) the knob changes} over ``sessions``, printing each run."""
    name, _, value = knob.partition("=")
    if not name or not value:
        raise SystemExit(f"the knob must be NAME=VALUE, got {knob!r}")
    total = {"knob": 0.0, "default": 0.0}
    differ = []
    for d in sessions:
        rows = {}
        for _ in range(repeat):
            for which in ("knob", "default"):
                if which == "knob":
                    os.environ[name] = value
                else:
                    os.environ.pop(name, None)
                t = time.perf_counter()
                row = run_one(d)  # (which puts the knob's constants back)
                dt = time.perf_counter() - t
                total[which] += dt
                rows[which] = {k: row.get(k) for k in SAME}
                print(f"{Path(d).name} {which} {row['outcome']} {row.get('method')} {dt:.2f} s", flush=True)
        if json.dumps(rows["knob"]) != json.dumps(rows["default"]):  # (NaN as NaN: not equal to itself)
            differ.append(Path(d).name)
    os.environ.pop(name, None)
    return {**total, "ratio": total["default"] / total["knob"], "differ": differ}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("knob", help="a bench_sync_zoo.py knob, NAME=VALUE (e.g. ZOO_WIDENED_CHECKS=0)")
    ap.add_argument("sessions", nargs="+", help="zoo session folders (python -m tests.zoo)")
    ap.add_argument("--repeat", type=int, default=2)
    a = ap.parse_args()
    t = side_by_side(a.knob, a.sessions, a.repeat)
    print(f"with {a.knob}: {t['knob']:.1f} s; the default: {t['default']:.1f} s; ratio {t['ratio']:.2f}; "
          f"outcome changed on {len(t['differ'])} of {len(a.sessions)}{': ' + ', '.join(t['differ']) if t['differ'] else ''}")


if __name__ == "__main__":
    main()
