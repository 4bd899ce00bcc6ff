"""How the hand method's fine band was chosen (docs/sync.md "How the gates were set"): per zoo session, the fine
fit's error, 95 % half-width and bootstrap agreement for several band radii, and what each rule would accept.

    nice -n 10 .venv/bin/python tests/bench/bench_sync_bands.py --root /tmp/zoo12 --count 64 --out bands0.jsonl

Only the hand method is run (the arm method, tried after it, is not), with the wide pass as in the estimator and
the fine pass once per radius; the rules are applied afterwards to the rows (``--rules-only`` reads them back).
A rule *accepts* a session when the hand method's gates pass (fit, ambiguity, edge of the search range as in
pointdata.sync.estimate; agreement MIN_STABLE and the precision gate MAX_CI_S on the kept fit).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository root: tests.zoo below

from pointdata.errors import SyncError
from pointdata.session import load_session
from pointdata.sources import open_recording
from pointdata.sync import estimate as E
from pointdata.sync.correlation import peak, robust_scale
from pointdata.sync.gates import MAX_CI_S, MIN_PEAK_R, MIN_STABLE, SECOND_PEAK_RATIO
from pointdata.sync.methods import CentroidMethod
from tests import zoo

RADII = (0.05, 0.07, 0.1, 0.14, 0.2)
INFO = ("seed", "seconds", "fps", "width", "arm_style", "arm_scale", "motion", "sweep_s", "sleeve_matches_background",
        "second_person", "jpeg_quality", "latency_s")


def diagnostics(cf, shift: float, blocks: np.ndarray, slope: float = 0.0) -> dict:
    """The pieces of a CentroidFit's standard error at ``shift``, and a block sandwich standard error."""
    h = 0.001
    d3, perp = cf.residuals(np.array([shift - h, shift, shift + h]), slope)
    d, perp = d3[:, 1], perp[:, 1]
    ok = cf.use & np.isfinite(d3).all(axis=1) & np.isin(cf.block, blocks)
    sigma = max(robust_scale(d[ok]), 0.1)
    v = perp[ok] / ((cf.tc - cf.tp)[ok] / 1e9)
    g = (d3[ok, 2] - d3[ok, 0]) / (2 * h)  # dd/ds, px/s
    gc = g - g.mean()
    r = d[ok] - d[ok].mean()
    blk = cf.block[ok]
    sb = np.array([np.sum(gc[blk == b] * r[blk == b]) for b in np.unique(blk)])
    sand = float(np.sqrt(np.sum(sb**2)) / np.sum(gc * gc))
    rob = np.clip(r, -3 * sigma, 3 * sigma)
    sbr = np.array([np.sum(gc[blk == b] * rob[blk == b]) for b in np.unique(blk)])
    sand_r = float(np.sqrt(np.sum(sbr**2)) / np.sum(gc * gc))
    return dict(n=int(ok.sum()), sigma_px=sigma, info=float(np.sum(v * v)), gg=float(np.sum(gc * gc)),
                se_ms=1e3 * cf.standard_error(shift, blocks, slope), sand_ms=1e3 * sand, sand_r_ms=1e3 * sand_r,
                naive_ms=1e3 * sigma / np.sqrt(float(np.sum(gc * gc))))


def wide_pass(d: Path) -> tuple[dict, tuple | None]:
    """One zoo session: its truth (``INFO``) and the hand method's wide pass as in the estimator (best shift, the fit
    and ambiguity gates' inputs, the search range) in a row, and (take, method, best shift); the row says why, and
    None, when the take does not open. (bench_sync_confidence.py measures from it too.)"""
    tr = zoo.truth(d)
    row = {k: tr[k] for k in INFO}
    s = load_session(d)
    rec = open_recording(s)
    try:
        take = E._open_take(s, rec.pose_track("camera"), rec.pose_track("finger"), rec.frames, None, None)
    except SyncError as e:
        row["open"] = str(e).split("shift: ", 1)[-1][:100]
        return row, None
    m = CentroidMethod()
    wide = m.wide(take)
    s1, i1 = peak(wide.grid, wide.r)
    amb = E._ambiguity(take, wide, s1)
    row.update(r_wide=float(wide.r[i1]), second=max(E._second_peak(wide, i1, take.period), amb or 0.0),
               period=take.period, lo=take.lo, hi=take.hi)
    return row, (take, m, s1)


def measure(d: Path, radii=RADII) -> dict:
    t0 = time.perf_counter()
    row, opened = wide_pass(d)
    if opened is None:
        return row
    take, m, s1 = opened
    truth = row["latency_s"]
    row["s1_err"] = (s1 - truth) * 1e3
    for rad in radii:
        c = E.fine_candidate(take, m.fine(take, s1, rad))
        if c is None:  # no peak on the fine grid: the estimator skips such a fit, and so does every rule here
            continue
        fit, _, _, shift, j, present, st, ci, _ = c
        row[str(rad)] = dict(err=(shift - truth) * 1e3, ci=ci * 1e3, stable=st, j=int(j), last=len(fit.grid) - 1,
                             n_blocks=int(len(present)),
                             shift=shift, **diagnostics(fit.cfit, shift, present))
    row["cpu_s"] = time.perf_counter() - t0
    return row


def _passes_peak(r: dict, f: dict) -> bool:
    edge = f["shift"] <= r["lo"] + r["period"] / 2 or f["shift"] >= r["hi"] - r["period"] / 2 or not 0 < f["j"] < f.get("last", 80)
    return r["r_wide"] >= MIN_PEAK_R and r["second"] < SECOND_PEAK_RATIO and not edge


def kept(r: dict, radii: tuple[str, ...]) -> dict | None:
    """The fit the estimator keeps among ``radii``: the most precise of those whose draws agree (else of all)."""
    if "open" in r:
        return None
    cands = [r[k] for k in radii if k in r]
    if not cands:
        return None
    return min(cands, key=lambda f: (not f["stable"] >= MIN_STABLE, not 0 < f["j"] < f.get("last", 80), f["ci"]))


def outcome(r: dict, radii: tuple[str, ...], gate_ms: float = MAX_CI_S * 1e3) -> str:
    f = kept(r, radii)
    if f is None or not _passes_peak(r, f) or not (f["stable"] >= MIN_STABLE and f["ci"] <= gate_ms):
        return "refused"
    return "right" if abs(f["err"]) <= 5.0 else "wrong"


def rules(rows: list[dict]) -> str:
    out = ["| bands (m) | precision gate | hand: accepted | wrong | refused by the hand method among >= 3 s sweeping |",
           "| --- | --- | --- | --- | --- |"]
    swept = [r for r in rows if r["sweep_s"] >= 3.0]
    sets = [(str(v),) for v in RADII] + [("0.07", "0.14"), ("0.07", "0.1", "0.14"), tuple(str(v) for v in RADII)]
    measured = {k for r in rows for k in r if k.replace(".", "", 1).isdigit()}
    for radii in sets:
        if not set(radii) <= measured:
            continue
        for g in (4.0, 5.0, 6.0):
            oc = {r["seed"]: outcome(r, radii, g) for r in rows}
            wrong = sorted(s for s, o in oc.items() if o == "wrong")
            ref = sorted(r["seed"] for r in swept if oc[r["seed"]] == "refused")
            acc = sum(o != "refused" for o in oc.values())
            out.append(f"| {', '.join(radii)} | {g:g} ms | {acc} of {len(rows)} | {len(wrong)} {wrong if wrong else ''} | "
                       f"{len(ref)} of {len(swept)} {ref} |")
    return "\n".join(out)


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--root", type=Path, default=Path("/tmp/zoo12"))
    ap.add_argument("--count", type=int, default=64)
    ap.add_argument("--seed-offset", type=int, default=0)
    ap.add_argument("--only", default="")
    ap.add_argument("--out", type=Path, required=True, help="JSON lines, one per session (appended; done ones skipped)")
    ap.add_argument("--rules-only", action="store_true", help="only apply the rules to the rows in --out")
    ap.add_argument("--radii", default=",".join(str(v) for v in RADII), help="band radii measured (m)")
    a = ap.parse_args()
    if not a.rules_only:
        only = {int(x) for x in a.only.split(",")} if a.only else None
        cfgs = [c for c in zoo.zoo_configs(a.count, a.seed_offset) if only is None or c.seed in only]
        done = {json.loads(x)["seed"] for x in a.out.read_text().splitlines()} if a.out.exists() else set()
        for d in zoo.build(a.root, [c for c in cfgs if c.seed not in done]):
            row = measure(d, tuple(float(x) for x in a.radii.split(",")))
            with a.out.open("a") as f:
                f.write(json.dumps(row) + "\n")
    print(rules([json.loads(x) for x in a.out.read_text().splitlines()]))
