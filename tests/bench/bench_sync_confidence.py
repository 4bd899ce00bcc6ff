"""How the hand method's confidence was chosen (docs/sync.md "How the gates were set"): per zoo session, the hand
method's fine fit kept (its per-block sums over the fine grid and its per-frame residuals), so that confidence
rules can be compared on the error they promise without running the image passes again.

    nice -n 10 .venv/bin/python tests/bench/bench_sync_confidence.py --root /tmp/zoo12 --count 64 --out conf0

writes ``conf0/zNNN.npz`` per session (skips existing ones) and prints, per confidence rule, what it accepts
(``--rules-only`` reads the files back). Only the hand method is run (the arm method, tried after it, is not),
with the wide pass as in the estimator. A rule *accepts* a session when the hand method's fit, ambiguity and
edge gates pass (as in pointdata.sync.estimate) and the rule's agreement and precision pass.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository root: tests.zoo below

from pointdata.sync import estimate as E
from pointdata.sync.correlation import peak
from pointdata.sync.centroid import centroid_score
from pointdata.sync.gates import BOOTSTRAP, CENTROID_HALF_RANGE_S, MIN_PEAK_R, MIN_STABLE, SECOND_PEAK_RATIO
from pointdata.sync.images import centroid_pass
from pointdata.sync.methods import FineFit
from tests import zoo
from tests.bench.bench_sync_bands import wide_pass

HAND_GATE_S = 0.005  # the hand method's precision gate when these rules were compared (gates.MAX_CI_S, 5 ms until
# issue 12's fourteenth round, 4 ms since): the rows' labels say 5 ms, and docs/sync.md's tables were made with it
VARIANTS = ((0.07, None), (0.14, None))  # (band radius m, model point: None = the hand's line at mid-exposure (the
# estimator), else the mean of the two exposures' hand point this far from the tip to the back point)
MODEL_POINTS = ((0.14, 0.0), (0.14, 0.5), (0.14, 1.0), (0.07, 0.5))  # --model-points: the mean-of-exposures model


def measure(d: Path, variants=VARIANTS, saturate: float | None = None, split: bool = False) -> dict:
    """The hand method's wide pass and one fine fit per radius; arrays for the rules. ``saturate``: the fine passes'
    change weights capped at this (pointdata.sync.images.centroid_pass; None: as they are); ``split``: the centroid
    as the mean of the brightening and the darkening change's centroids."""
    t0 = time.perf_counter()
    row, opened = wide_pass(d)
    if opened is None:
        return {"row": row}
    take, m, s1 = opened
    row.update(s1=s1, motion_s=take.motion_s)
    arrays = {"motion_blocks": take.motion_blocks()}
    passes = {}
    for rad, point in variants:
        if rad not in passes:
            near = s1 + np.linspace(-CENTROID_HALF_RANGE_S, CENTROID_HALF_RANGE_S, 7)
            passes[rad] = centroid_pass(take.frames(), take.hand, take.keep, near, rad, saturate, split)
        fit = m.fine_from(take, s1, passes[rad], rad, point)
        c = E.fine_candidate(take, fit)
        key = f"r{int(round(rad * 100)):02d}" + ("" if point is None else f"p{int(round(point * 10)):02d}")
        if c is None:
            continue
        _, _, _, shift, j, present, st, ci, _ = c
        cf = fit.cfit
        row[key] = dict(shift=shift, j=int(j), stable=st, ci=ci, n_blocks=int(len(present)))
        d_all, perp_all = cf.residuals(fit.grid)
        arrays.update({f"{key}_grid": fit.grid, f"{key}_sums": cf.sums(fit.grid), f"{key}_present": present,
                       f"{key}_d": d_all[cf.use], f"{key}_perp": perp_all[cf.use], f"{key}_block": cf.block[cf.use],
                       f"{key}_dt": ((cf.tc - cf.tp) / 1e9)[cf.use], f"{key}_tc": ((cf.tc - take.t0) / 1e9)[cf.use]})
    row["cpu_s"] = time.perf_counter() - t0
    return {"row": row, **arrays}


def _candidate(r: dict, key: str) -> tuple:
    """The estimator's fine candidate (pointdata.sync.estimate.fine_candidate) rebuilt from the cached sums."""
    A, f = r["arrays"], r[key]
    sums = A[f"{key}_sums"]
    fit = FineFit(A[f"{key}_grid"], None, len(sums), 0, None, None, band_m=float(key[1:3]) / 100)
    score = lambda bl=None: centroid_score(sums, bl)  # noqa: E731
    return fit, score, score(), f["shift"], f["j"], A[f"{key}_present"], f["stable"], f["ci"], None


def _passes_peak(r: dict, c: tuple) -> bool:
    """The fit, ambiguity and edge gates of pointdata.sync.estimate._check_peak."""
    edge = c[3] <= r["lo"] + r["period"] / 2 or c[3] >= r["hi"] - r["period"] / 2 or not 0 < c[4] < len(c[0].grid) - 1
    return r["r_wide"] >= MIN_PEAK_R and r["second"] < SECOND_PEAK_RATIO and not edge


def outcomes(r: dict, rs: dict | None = None) -> dict:
    """Per rule: (accepted?, shift) of the hand method on one cached session; ``rs``: the same session's cache with the
    split centroid (``--split``), for the split rules."""
    if "open" in r or "r14" not in r:
        return {}
    c14 = _candidate(r, "r14")
    out = {}
    base = _passes_peak(r, c14) and c14[6] >= MIN_STABLE and c14[7] <= HAND_GATE_S
    out["0.14 m band, analytic half-width <= 5 ms"] = (base, c14[3])
    comb = E.combine_bands(_candidate(r, "r07"), c14) if "r07" in r else None
    for t in (0.003, 0.004, 0.005):
        ok = comb is not None and _passes_peak(r, comb) and comb[7] <= t
        name = f"and else the 0.07 m and 0.14 m bands combined when they agree, half-width <= {t * 1e3:g} ms"
        out[name] = (True, c14[3]) if base else (ok, comb[3] if comb is not None else np.nan)
    if rs is not None and "r14" in rs:
        default = out["and else the 0.07 m and 0.14 m bands combined when they agree, half-width <= 4 ms"]
        cs = _candidate(rs, "r14")
        out["split centroid alone: 0.14 m band <= 5 ms, else the bands combined <= 4 ms"] = (
            (True, cs[3]) if _passes_peak(rs, cs) and cs[6] >= MIN_STABLE and cs[7] <= HAND_GATE_S else
            _combined(rs, E.combine_bands(_candidate(rs, "r07"), cs) if "r07" in rs else None, 0.004))
        for t in (0.004, 0.005):
            got = default
            for key in ("r14", "r07"):  # as pointdata.sync.estimate._fine_pass: the 0.14 m band, then 0.07 m
                if got[0] or key not in rs or key not in r:
                    continue
                got = _combined(r, E.combine_bands(_candidate(rs, key), _candidate(r, key)), t)
            out[f"default (bands <= 4 ms), and else the split centroid combined with the ordinary one of the same band "
                f"when they agree, half-width <= {t * 1e3:g} ms"] = got
    A = r["arrays"]
    sums, present, grid = A["r14_sums"], A["r14_present"], A["r14_grid"]
    rng = np.random.default_rng(0)
    dev = []
    for _ in range(BOOTSTRAP):
        w = np.bincount(rng.choice(present, len(present)), minlength=len(sums)).astype(float)
        t = np.tensordot(w, sums, axes=(0, 0))
        with np.errstate(invalid="ignore", divide="ignore"):
            sc = -np.sqrt(np.maximum(t[..., 2] - t[..., 1] ** 2 / t[..., 0], 0) / t[..., 0])
        dev.append(peak(grid, sc)[0] - c14[3])
    dev = np.abs(np.array(dev))
    mad = 1.96 * 1.4826 * float(np.nanmedian(dev))
    pct = float(np.nanpercentile(dev, 95))
    for t in (0.004, 0.005, 0.006):
        out[f"0.14 m band, whole-fit bootstrap (constant refitted per draw), 1.96 x 1.4826 MAD <= {t * 1e3:g} ms"] = (
            _passes_peak(r, c14) and c14[6] >= MIN_STABLE and mad <= t, c14[3])
        out[f"0.14 m band, whole-fit bootstrap (constant refitted per draw), 95th percentile of the draws' distance from the shift <= {t * 1e3:g} ms"] = (
            _passes_peak(r, c14) and c14[6] >= MIN_STABLE and pct <= t, c14[3])
    return out


def _combined(r: dict, c: tuple | None, need: float) -> tuple[bool, float]:
    """(accepted?, shift) of a combination (None: not combined) under the half-width ``need``."""
    return (c is not None and _passes_peak(r, c) and c[7] <= need, c[3] if c is not None else np.nan)


def rules(rows: list[dict], arm_ok: set[int] = frozenset(), split_rows: list[dict] | None = None) -> str:
    """What each rule accepts over the cached sessions; ``arm_ok``: sessions the arm method (tried after a refusal of
    the hand method) is known to estimate right, counted as accepted when the rule refuses; ``split_rows``: the
    sessions' caches with the split centroid (``--split``)."""
    split = {r["seed"]: r for r in split_rows or []}
    per = {r["seed"]: outcomes(r, split.get(r["seed"]) if split_rows is not None else None) for r in rows}
    names = max((list(v) for v in per.values()), key=len, default=[])
    swept = {r["seed"] for r in rows if r["sweep_s"] >= 3.0}
    truth = {r["seed"]: r["latency_s"] for r in rows}
    out = ["| rule (hand method) | accepted | wrong | worst accepted error ms | refused among >= 3 s sweeping |",
           "| --- | --- | --- | --- | --- |"]
    for name in names:
        acc = {s for s, v in per.items() if v and name in v and v[name][0]}
        errs = {s: (per[s][name][1] - truth[s]) * 1e3 for s in acc}
        wrong = sorted(s for s, e in errs.items() if abs(e) > 5.0)
        ref = sorted(s for s in swept if s not in acc and s not in arm_ok)
        worst = max(errs.items(), key=lambda kv: abs(kv[1])) if errs else (None, float("nan"))
        out.append(f"| {name} | {len(acc | (set(arm_ok) & set(truth)))} of {len(rows)} | {len(wrong)} {wrong if wrong else ''} | "
                   f"{worst[1]:+.1f} ({worst[0]}) | {len(ref)} of {len(swept)} {ref} |")
    return "\n".join(out)


def scatter(rows: list[dict], split_rows: list[dict]) -> str:
    """The residual scatter across the line at the true shift (1.4826 MAD, 0.14 m band) by arm width: the ordinary
    centroid against the split one (median over the sessions cached in both)."""
    def sig(r: dict) -> float:
        A = r["arrays"]
        d = A["r14_d"][:, int(np.argmin(np.abs(A["r14_grid"] - r["latency_s"])))]
        d = d[np.isfinite(d)]
        return float(1.4826 * np.median(np.abs(d - np.median(d))))

    split = {r["seed"]: r for r in split_rows if "r14" in r}
    pairs = [(r["arm_scale"], sig(r), sig(split[r["seed"]])) for r in rows if "r14" in r and r["seed"] in split]
    out = ["| arm width | sessions | ordinary centroid | split centroid |", "| --- | --- | --- | --- |"]
    for lo, hi in ((0.0, 1.0), (1.0, 2.0), (2.0, 3.1)):
        sel = [(a, b) for w, a, b in pairs if lo <= w < hi]
        if sel:
            a, b = np.median(np.array(sel), axis=0)
            out.append(f"| {lo:g}-{min(hi, 3):g}x | {len(sel)} | {a:.2f} px | {b:.2f} px |")
    return "\n".join(out)


def load(out: Path) -> list[dict]:
    res = []
    for p in sorted(out.glob("z*.npz")):
        z = np.load(p, allow_pickle=False)
        r = json.loads(str(z["row"]))
        r["arrays"] = {k: z[k] for k in z.files if k != "row"}
        res.append(r)
    return res


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--root", type=Path, default=Path("/tmp/zoo12"))
    ap.add_argument("--count", type=int, default=64)
    ap.add_argument("--seed-offset", type=int, default=0)
    ap.add_argument("--only", default="")
    ap.add_argument("--model-points", action="store_true", help="also fit the mean-of-exposures model (MODEL_POINTS)")
    ap.add_argument("--out", type=Path, required=True, help="a folder: one zNNN.npz per session (done ones skipped)")
    ap.add_argument("--saturate", type=float, default=None, help="cap the fine passes' change weights at this")
    ap.add_argument("--split", action="store_true", help="fine passes: mean of the brightening and darkening centroids")
    ap.add_argument("--rules-only", action="store_true", help="only apply the rules to the sessions in --out")
    ap.add_argument("--split-out", type=Path, default=None, help="with --rules-only: the split centroid's cache (--split)")
    ap.add_argument("--arm-ok", default="", help="seeds the arm method estimates right (counted as accepted on refusal)")
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    arm_ok = {int(x) for x in a.arm_ok.split(",")} if a.arm_ok else set()
    if a.rules_only:
        rows = load(a.out)
        print(rules(rows, arm_ok, load(a.split_out) if a.split_out else None))
        if a.split_out:
            print(scatter(rows, load(a.split_out)))
        raise SystemExit
    only = {int(x) for x in a.only.split(",")} if a.only else None
    cfgs = [c for c in zoo.zoo_configs(a.count, a.seed_offset) if only is None or c.seed in only]
    todo = [c for c in cfgs if not (a.out / f"z{c.seed:03d}.npz").exists()]
    for d in zoo.build(a.root, todo):
        res = measure(d, VARIANTS + (MODEL_POINTS if a.model_points else ()), a.saturate, a.split)
        row = res.pop("row")
        np.savez_compressed(a.out / f"z{row['seed']:03d}.npz", row=json.dumps(row), **res)
        print(row["seed"], f"{row.get('cpu_s', 0):.1f} s", flush=True)
    print(rules(load(a.out), arm_ok))
