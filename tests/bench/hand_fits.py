"""The hand method's first fine fit (the 0.14 m band) of zoo sessions, with its truth (issue 12's fourteenth round,
docs/sync.md): which takes a change of the hand method's precision gate can touch, and how well its 95 % half-width
covers the truth, by kind of take.

    nice -n 5 .venv/bin/python tests/bench/hand_fits.py /tmp/w12/zoo0/z* --jsonl hand_fits.jsonl
    nice -n 5 .venv/bin/python tests/bench/hand_fits.py --rows hand_fits.jsonl

Per session: the wide pass and the first fine fit as the estimator makes them (``E._open_take``, the hand method's
``wide`` and ``fines``, ``E.fine_candidate``), before any gate: its shift, the share of its bootstrap draws at its
peak, whether the peak is inside its grid, its 95 % half-width, and the half-width with the block inflation measured
over pieces of 1, 2 and 4 s (``CentroidFit.standard_error(merge=...)``), and the spread of its bootstrap draws about
their median (1.96 x 1.4826 MAD of the draws within ``JUMP_S``; the draws are made again with fine_candidate's
generator, so they are its draws), and the jackknife's half-width (each 0.5 s piece with motion left out in turn,
``CentroidFit.jackknife_se``; fifteenth round). Sessions that the motion gate refuses are
skipped with its reason. ``--rows`` summarises rows written before: per kind of take, the fits whose draws agree and
whose truth lies outside their own 95 % interval at each piece length.
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from pointdata.errors import SyncError
from pointdata.session import load_session
from pointdata.sources import open_recording
from pointdata.sync import estimate as E
from pointdata.sync.correlation import peak, robust_scale
from pointdata.sync.gates import JACKKNIFE_MOTION_S
from pointdata.sync.methods import method_named
from tests import zoo

MERGE = (1, 2, 4, 8)  # pieces of 0.5, 1, 2 and 4 s


def first_fit(d: Path) -> dict:
    """The session's row: its first fine hand fit, or the refusal that came before it."""
    d = Path(d)
    truth = zoo.truth(d)
    row = {"session": str(d), "seed": truth["seed"], "truth_s": truth["latency_s"], "motion": truth["motion"],
           "sweep_s": truth["sweep_s"]}
    s = load_session(d)
    rec = open_recording(s)
    try:
        take = E._open_take(s, rec.pose_track("camera"), rec.pose_track("finger"), rec.frames, None, None)
    except SyncError as err:
        return {**row, "refused": str(err).split("shift: ", 1)[-1][:120]}
    meth = method_named("hand")
    wide = meth.wide(take)
    if not np.isfinite(wide.r).any():
        return {**row, "refused": E.NO_CHANGE}
    s1, _ = peak(wide.grid, wide.r)
    c = E.fine_candidate(take, meth.fines(take, s1)[0])  # the first band of gates.FINE_BAND_RADII_M (one: 0.14 m)
    if c is None:
        return {**row, "refused": "no fine peak"}
    fit, shift, j, present, stable, ci = c[0], c[3], c[4], c[5], c[6], c[7]
    halves = {str(m): 1.96 * fit.cfit.standard_error(shift, present, 0.0, m) for m in MERGE}
    # fine_candidate's bootstrap draws again: its generator (default_rng(0)), whose first use is these draws
    draws = E.bootstrap_shifts(c[1], fit.grid, present, np.random.default_rng(0)) - shift
    near = draws[np.isfinite(draws) & (np.abs(draws) <= E.JUMP_S)]
    boot = 1.96 * robust_scale(near) if len(near) else float("nan")  # the draws' spread about their own median (the
    # arm method's half-width, methods._draw_spread, is taken about the estimate instead)
    jack = 1.96 * fit.cfit.jackknife_se(fit.grid, present)  # leave-one-block-out (fifteenth round)
    return {**row, "shift_s": float(shift), "error_ms": (shift - truth["latency_s"]) * 1000, "stable": stable,
            "inside": bool(0 < j < len(fit.grid) - 1), "ci_ms": ci * 1000, "blocks": int(len(present)),
            "ci_merge_ms": {k: v * 1000 for k, v in halves.items()}, "ci_boot_ms": boot * 1000, "ci_jack_ms": jack * 1000,
            "motion_s": take.motion_s}


def _jack(r: dict) -> float:
    """A row's jackknife half-width (ms); infinite where it has none (rows from before the fifteenth round) or it is
    NaN, so such a fit counts as outside and is not accepted."""
    x = r.get("ci_jack_ms", float("inf"))
    return x if x == x else float("inf")


def coverage(rows: list[dict]) -> str:
    """Per kind of take: fits with 95 % of their draws at their peak and the peak inside, and how many hold their
    truth outside their 95 % interval: the hand method's half-width at each piece length for the block inflation,
    the draws' spread about their median, the larger of that and the half-width, and the jackknife's; and of the
    fits that the half-width, the spread, the larger of the two, the larger of the half-width and the jackknife, and
    that only on takes with under 4 s of motion (``JACKKNIFE_MOTION_S``) would accept at 4 ms, how many are over 5 ms
    off (before the other gates). Rows written before the fifteenth round have no jackknife (outside, and not accepted)."""
    out = ["| take | fits | " + " | ".join(f"outside, {m * 0.5:g} s pieces" for m in MERGE) +
           " | outside, draws' spread | outside, the larger | outside, the jackknife | accepted at 4 ms and over 5 ms "
           "off: half-width; draws' spread; the larger; the half-width and the jackknife; the same, the jackknife "
           "under 4 s of motion |",
           "| --- | --- | " + " | ".join("---" for _ in MERGE) + " | --- | --- | --- | --- |"]
    by = collections.defaultdict(list)
    for r in rows:
        if "ci_ms" in r and r["stable"] >= E.PRECISE_MIN_STABLE and r["inside"]:
            by[r["motion"]].append(r)
    for kind, v in sorted(by.items()):
        cells = []
        for m in MERGE:
            n = sum(not abs(r["error_ms"]) <= r["ci_merge_ms"][str(m)] for r in v)
            cells.append(f"{n} ({100 * n / len(v):.0f} %)")
        for half in (lambda r: r["ci_boot_ms"], lambda r: max(r["ci_ms"], r["ci_boot_ms"]),
                     _jack):
            n = sum(not abs(r["error_ms"]) <= half(r) for r in v)
            cells.append(f"{n} ({100 * n / len(v):.0f} %)")
        acc = []
        for h in (lambda r: r["ci_ms"], lambda r: r["ci_boot_ms"], lambda r: max(r["ci_ms"], r["ci_boot_ms"]),
                  lambda r: max(r["ci_ms"], _jack(r)),
                  lambda r: r["ci_ms"] if r.get("motion_s", 0.0) >= JACKKNIFE_MOTION_S else max(r["ci_ms"], _jack(r))):
            kept = [r for r in v if h(r) <= 4.0]
            acc.append(f"{sum(abs(r['error_ms']) > 5 for r in kept)} of {len(kept)}")
        out.append(f"| {kind} | {len(v)} | " + " | ".join(cells) + " | " + "; ".join(acc) + " |")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("sessions", type=Path, nargs="*")
    ap.add_argument("--jsonl", type=Path, default=None, help="append a row per session here")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--rows", type=Path, nargs="+", default=None, help="summarise rows written before instead")
    a = ap.parse_args()
    if a.rows:
        by_session = {}  # a later row of a session replaces an earlier one (--jsonl appends)
        for f in a.rows:
            for line in f.read_text().splitlines():
                if line.strip():
                    r = json.loads(line)
                    by_session[r["session"]] = r
        rows = list(by_session.values())
        print(coverage(rows))
        return
    rows = []
    with ProcessPoolExecutor(a.jobs) as ex:
        for r in ex.map(first_fit, a.sessions, chunksize=4):
            rows.append(r)
            print(r["session"], r.get("refused") or f"{r['error_ms']:+.2f} ms off, +-{r['ci_ms']:.2f} ms, "
                  f"{r['stable']:.0%} at the peak", flush=True)
            if a.jsonl:
                with a.jsonl.open("a") as f:
                    f.write(json.dumps(r) + "\n")
    print(coverage(rows))


if __name__ == "__main__":
    main()
