"""``latency_s = "auto"`` over the test zoo (tests/zoo.py): share within 5 ms / refused / wrong.

    nice -n 15 .venv/bin/python tests/bench/bench_sync_zoo.py --count 64 --root /tmp/zoo12 --estimator new
    nice -n 15 .venv/bin/python tests/bench/bench_sync_zoo.py --count 64 --root /tmp/zoo12 --estimator legacy

or ``pytest -m bench tests/bench/bench_sync_zoo.py -s`` (the whole zoo, new estimator: no wrong estimate).
Sessions are generated once under ``--root`` and reused. Environment knobs, each giving back one earlier round's
estimator (or one tried and not kept):

- ZOO_NO_BAND_CHECK=1: every combination of the hand method's fits off (the estimator before the fourth round);
- ZOO_NO_BANDS=1: only the two bands' combination off (sixteenth round, tried; the split centroid's combinations kept);
- ZOO_SPLIT_FIRST=0: the order before the sixteenth round (the two bands' combination before the split centroid's);
- ZOO_NO_SPLIT_CHECK=1: the split-centroid check off (fifth round);
- ZOO_NO_ARM_CHECK=1: the arm method's cross-check against the hand fit off (sixth round; with it the arm's jackknife
  gate of the seventeenth, as every arm estimate would then stand alone);
- ZOO_NO_PRECISE_STABLE=1: the precision gate's 95 % of the draws at the peak off (seventh round);
- ZOO_NO_ROBUST=1: the biweight agreement gate off (ninth round); ZOO_NO_OFFSET=1: the offset gate off (tenth);
- ZOO_JACKKNIFE_MOTION=0: the jackknife gate off (fifteenth round; 1e9: on every take, not only under 4 s of motion);
- ZOO_NO_ARM_JACKKNIFE=1: the arm's jackknife gate where it stands alone off (seventeenth round);
- ZOO_ARM_JACKKNIFE_MOTION=4: that gate only on takes with under 4 s of motion (the rounds before the twentieth);
- ZOO_ARM_CHECK_WIDEN=1: the arm's cross-check against the hand fit's own 95 % interval, the rounds before the
  eighteenth (1.38 since: that interval widened, the arm standing alone between the two);
- ZOO_RECENTRE=0: the hand method's fine band drawn only around the wide pass's shift, the rounds before the
  nineteenth (4 since: drawn again around the fit's own shift, up to 4 times, where it passes the precision gate);
- ZOO_BAND_SLOPE=0: the hand fit's half-widths not widened by its band's slope (nineteenth round; the step in s, 0.01
  by default);
- ZOO_WIDENED_CHECKS=0: a hand fit that the band slope's widening makes fail the precision gate not checked again with
  the split centroid and the narrower band (twentieth round);
- ZOO_NO_JOINT=1: the hand+arm combination off (eleventh round; ZOO_JOINT_MAX_CI=0.006 sets its half-width);
- ZOO_ARM_RADII=0.045: the arm method's one capsule of the rounds before the twelfth (0.045,0.09: the twelfth round's
  two; 0.03,0.045,0.0675,0.09: four, tried in the thirteenth);
- ZOO_MAX_CI=0.005: the hand method's precision gate before the fourteenth round (4 ms since);
- ZOO_NO_CENTROID_MEMO=1: every centroid pass of the hand method made again where the same band was drawn before on
  the take (the rounds before the twenty-first; the same outcomes, to measure the memo's saving);
- ZOO_RETRIM_MADS=4: the hand method's second trim at the fitted shift (eighth round, not the default).

Each row lists the ``combinations`` that ``combine_bands`` made (weights, half-width, the two fits' errors); ``--rows``
and every run print the calibration table (:func:`calibration`). An estimate is *right* when it is within 5 ms of the
true latency, *wrong* otherwise; a refusal (SyncError) is counted apart. ``--jobs`` sessions run in parallel
processes.
"""

from __future__ import annotations

import argparse
import functools
import gzip
import json
import math
import sys
import os
import re
import subprocess
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository root: tests.zoo below

from pointdata.errors import SyncError
from pointdata.session import load_session
from pointdata.sources import open_recording
from tests import zoo

TOLERANCE_S = 0.005


def estimator_constants() -> dict:
    """The estimator's module constants (UPPER_CASE names), which the knobs below set: :func:`run_one` puts them back
    after each session, so that a long-lived process whose knobs change runs each session as its knobs say."""
    from pointdata.sync import estimate, gates, methods

    return {m: {k: v for k, v in vars(m).items() if k.isupper()} for m in (estimate, gates, methods)}


def run_one(session_dir: str | Path, estimator: str = "new", window: tuple[float, float] | None = None,
            method: str | None = None) -> dict:
    saved = estimator_constants()
    try:
        return _run_one(session_dir, estimator, window, method)
    finally:
        for m, consts in saved.items():
            vars(m).update(consts)


@functools.cache
def code_commit() -> str | None:
    """The commit of the estimator the rows are made with (``git rev-parse HEAD`` in this checkout, "+" appended where
    pointdata/ has uncommitted changes; None outside a git checkout): a round can then run again every row older than
    the fields or the code it relies on."""
    root = Path(__file__).resolve().parents[2]
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, check=True)
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "pointdata"], cwd=root, capture_output=True,
                               text=True, check=True)
    except (OSError, subprocess.CalledProcessError):
        return None
    return head.stdout.strip() + ("+" if dirty.stdout.strip() else "")


def _run_one(session_dir: str | Path, estimator: str, window: tuple[float, float] | None, method: str | None) -> dict:
    d = Path(session_dir)
    truth = zoo.truth(d)
    s = load_session(d)
    rec = open_recording(s)
    cam, fin = rec.pose_track("camera"), rec.pose_track("finger")
    row = {k: truth[k] for k in ("seed", "seconds", "fps", "mocap_hz", "latency_s", "width", "arm_scale", "arm_style",
                                 "sleeve_matches_background", "second_person", "sway_m", "exposure_steps", "motion_blur",
                                 "jpeg_quality", "motion", "camera_motion", "sweep_s", "sweep_view_s",
                                 "drift_ppm")}
    row["commit"] = code_commit()
    t0 = time.perf_counter()
    try:
        if estimator == "legacy":
            from tests.bench.legacy_sync_estimate import estimate_shift as legacy

            est, _ = legacy(s, cam, fin, rec.frames)
        else:
            from pointdata.sync import estimate as E
            from pointdata.sync import estimate_shift

            if os.environ.get("ZOO_NO_BAND_CHECK"):  # the estimator before issue 12's fourth round: no band combination
                E.COMBINED_MAX_CI_S = -1.0
            if os.environ.get("ZOO_NO_SPLIT_CHECK"):  # the estimator before issue 12's fifth round: no split centroid
                E.SPLIT_CHECK = False
            if os.environ.get("ZOO_NO_ARM_CHECK"):  # the estimator before issue 12's sixth round: no arm cross-check
                E.ARM_CROSS_CHECK = False  # (and so no jackknife gate for an arm that stands alone, seventeenth round:
                E.ARM_JACKKNIFE = False  # without the cross-check every arm estimate would stand alone)
            if os.environ.get("ZOO_NO_PRECISE_STABLE"):  # before issue 12's seventh round: 75 % of the draws suffice
                E.PRECISE_MIN_STABLE = 0.0
            if os.environ.get("ZOO_NO_ROBUST"):  # before issue 12's ninth round: no biweight agreement gate
                E.ROBUST_AGREE_S = 0.0
            if os.environ.get("ZOO_NO_OFFSET"):  # before issue 12's tenth round: no offset gate
                E.OFFSET_AGREE_S = 0.0
            if os.environ.get("ZOO_JACKKNIFE_MOTION"):  # the leave-one-piece-out gate below this many seconds of
                from pointdata.sync import gates as G  # motion (issue 12's fifteenth round: 4; 0: off, the rounds
                # before; 1e9: every take)

                E.JACKKNIFE_MOTION_S = G.JACKKNIFE_MOTION_S = float(os.environ["ZOO_JACKKNIFE_MOTION"])
            if os.environ.get("ZOO_SPLIT_FIRST"):  # the split centroid's combination before the bands' (issue 12's
                E.SPLIT_FIRST = os.environ["ZOO_SPLIT_FIRST"] == "1"  # sixteenth round; 0: the rounds before)
            if os.environ.get("ZOO_NO_BANDS"):  # no bands' combination, the split centroid's only (sixteenth round)
                E.BAND_CHECK = os.environ["ZOO_NO_BANDS"] != "1"
            if os.environ.get("ZOO_ARM_JACKKNIFE_MOTION"):  # the arm's jackknife gate under this much motion only (s;
                E.ARM_JACKKNIFE_MOTION_S = float(os.environ["ZOO_ARM_JACKKNIFE_MOTION"])  # 4: before the twentieth)
            if os.environ.get("ZOO_NO_ARM_JACKKNIFE"):  # before issue 12's seventeenth round: an arm estimate that
                E.ARM_JACKKNIFE = False  # stands alone is not gated on its jackknife (it is still reported)
            if os.environ.get("ZOO_ARM_CHECK_WIDEN"):  # the arm's cross-check against the hand fit's interval
                from pointdata.sync import gates as G  # widened this much (1: before the eighteenth round)

                E.ARM_CHECK_WIDEN = G.ARM_CHECK_WIDEN = float(os.environ["ZOO_ARM_CHECK_WIDEN"])
            if os.environ.get("ZOO_RECENTRE"):  # the fine band re-centred on the fit this many times at most (issue
                E.RECENTRE_PASSES = int(os.environ["ZOO_RECENTRE"])  # 12's nineteenth round; 0: the rounds before)
            if os.environ.get("ZOO_BAND_SLOPE"):  # the band slope's step (s; 0: its widening off, nineteenth round)
                E.BAND_SLOPE_STEP_S = float(os.environ["ZOO_BAND_SLOPE"])
            if os.environ.get("ZOO_WIDENED_CHECKS"):  # 0: a fit widened past the gate not checked again (the
                E.WIDENED_CHECKS = os.environ["ZOO_WIDENED_CHECKS"] != "0"  # nineteenth round)
            if os.environ.get("ZOO_NO_JOINT"):  # before issue 12's eleventh round: no hand+arm combination
                E.JOINT_MAX_CI_S = 0.0
            if os.environ.get("ZOO_JOINT_MAX_CI"):  # the hand+arm combination's half-width (s), e.g. looser, to
                from pointdata.sync import gates as G  # read off what a threshold accepts from one run

                E.JOINT_MAX_CI_S = G.JOINT_MAX_CI_S = float(os.environ["ZOO_JOINT_MAX_CI"])
            if os.environ.get("ZOO_MAX_CI"):  # the hand method's required half-width (s): 0.005, the gate before
                from pointdata.sync import gates as G  # issue 12's fourteenth round (0.004 since)

                G.MAX_CI_S = float(os.environ["ZOO_MAX_CI"])
            if os.environ.get("ZOO_ARM_RADII"):  # the arm method's capsule radii (m), e.g. "0.045": the arm method
                from pointdata.sync import methods as M  # before issue 12's twelfth round

                M.ARM_RADII_M = tuple(float(x) for x in os.environ["ZOO_ARM_RADII"].split(","))
            if os.environ.get("ZOO_NO_CENTROID_MEMO"):  # every centroid pass made again, as before issue 12's
                from pointdata.sync import methods as M  # twenty-first round (the same outcomes; its cost)

                M.MEMO_CENTROIDS = False
            if os.environ.get("ZOO_RETRIM_MADS"):  # issue 12's eighth round (not the default): a second trim at the
                from pointdata.sync import methods as M  # fitted shift, frames beyond this many MADs dropped

                M.RETRIM_MADS = float(os.environ["ZOO_RETRIM_MADS"])

            combos = row["combinations"] = []  # each combination that combine_bands made: its weights, its
            plain = E.combine_bands  # half-width and its two fits' errors (what a rule on the weights would change)

            def logged(a, b, different_evidence=False):
                c = plain(a, b, different_evidence)
                if c is not None:
                    (fa, w), (fb, _) = c[0].parts
                    combos.append(dict(w=w, ci_ms=c[7] * 1000, error_ms=(c[3] - truth["latency_s"]) * 1000,
                                       joint=different_evidence, bands=[fa.band_m, fb.band_m],
                                       split=[fa.split, fb.split], errors_ms=[(x[3] - truth["latency_s"]) * 1000
                                                                              for x in (a, b)],
                                       cis_ms=[a[7] * 1000, b[7] * 1000]))
                return c

            E.combine_bands = logged
            try:
                est, _ = estimate_shift(s, cam, fin, rec.frames, time_range_s=window, method=method)
            finally:
                E.combine_bands = plain
        err = est.shift_s - truth["latency_s"]
        row.update(outcome="right" if abs(err) <= TOLERANCE_S else "wrong", estimate_s=est.shift_s, error_ms=err * 1000,
                   drift_claimed=bool(est.drift_detected or est.drift_applied), drift_ppm=est.drift_ppm)
        if hasattr(est, "ci_s"):
            row.update(ci_ms=est.ci_s * 1000, stable=est.stable, method=est.method, motion_s=est.motion_s,
                       band_m=getattr(est, "band_m", None), combined_band_m=getattr(est, "combined_band_m", None),
                       combined_split=getattr(est, "combined_split", None),
                       hand_shift_s=getattr(est, "hand_shift_s", None), hand_ci_ms=getattr(est, "hand_ci_s", np.nan) * 1000,
                       hand_stable=getattr(est, "hand_stable", None), hand_biased=getattr(est, "hand_biased", ""),
                       hand_band_slope=getattr(est, "hand_band_slope", np.nan),
                       robust_ms=(getattr(est, "robust_shift_s", np.nan) - truth["latency_s"]) * 1000,
                       offset_free_ms=(getattr(est, "offset_free_shift_s", np.nan) - truth["latency_s"]) * 1000,
                       offset_px=getattr(est, "offset_px", np.nan),
                       jackknife_ci_ms=getattr(est, "jackknife_ci_s", np.nan) * 1000,
                       arm_shift_s=getattr(est, "arm_shift_s", np.nan), arm_ci_ms=getattr(est, "arm_ci_s", np.nan) * 1000,
                       arm_radius_m=getattr(est, "arm_radius_m", np.nan), arm_alone=getattr(est, "arm_alone", None),
                       arm_outside_hand=getattr(est, "arm_outside_hand", None),
                       wide_ms=(getattr(est, "wide_shift_s", np.nan) - truth["latency_s"]) * 1000,
                       band_centre_ms=(getattr(est, "band_centre_s", np.nan) - truth["latency_s"]) * 1000,
                       band_slope=getattr(est, "band_slope", np.nan))
    except SyncError as e:
        row.update(outcome="refused", reason=str(e).split("shift: ", 1)[-1][:400])
    row["cpu_s"] = time.perf_counter() - t0
    log = os.environ.get("ZOO_ROWS")  # optional: append each row as it is done (JSON lines)
    if log:
        with open(log, "a") as f:
            f.write(json.dumps(row) + "\n")
    return row


def run(root: Path, count: int, estimator: str, jobs: int = 1, only: set[int] | None = None,
        seed_offset: int = 0, method: str | None = None) -> list[dict]:
    cfgs = [c for c in zoo.zoo_configs(count, seed_offset) if only is None or c.seed in only]
    built = zoo.build(root, cfgs, jobs)  # (in the order of cfgs)
    dirs = [d for _, d in sorted(zip(cfgs, built), key=lambda cd: -cd[0].seconds)]  # long sessions first: the parallel
    # run ends together (read from the configs: zoo.truth would replay old sessions' scenes for sweep_view_s)
    if jobs <= 1:
        return [run_one(d, estimator, None, method) for d in dirs]
    with ProcessPoolExecutor(jobs) as ex:
        return list(ex.map(run_one, dirs, [estimator] * len(dirs), [None] * len(dirs), [method] * len(dirs)))


def summary(rows: list[dict]) -> dict:
    n = len(rows)
    c = {k: sum(r["outcome"] == k for r in rows) for k in ("right", "refused", "wrong")}
    swept = [r for r in rows if r["sweep_s"] >= 3.0]
    seen = [r for r in rows if view_sweep_s(r) >= 3.0]
    swept_refused = sum(r["outcome"] == "refused" for r in swept)
    seen_refused = sum(r["outcome"] == "refused" for r in seen)
    return {"sessions": n, **c, "right_pct": 100 * c["right"] / n, "refused_pct": 100 * c["refused"] / n,
            "wrong_pct": 100 * c["wrong"] / n, "swept_sessions": len(swept), "swept_refused": swept_refused,
            "swept_refused_pct": 100 * swept_refused / max(1, len(swept)),
            "view_swept_sessions": len(seen), "view_swept_refused": seen_refused,
            "view_swept_refused_pct": 100 * seen_refused / max(1, len(seen)),
            "drift_claims": sum(bool(r.get("drift_claimed")) for r in rows)}


def view_sweep_s(row: dict) -> float:
    """The row's seconds of sweeping with the hand in the image (``zoo.sweep_seconds_in_view``; replayed from the
    row's config for rows written before the bench recorded it)."""
    if "sweep_view_s" not in row:
        row["sweep_view_s"] = zoo.sweep_seconds_in_view(zoo.config_from(row))
    return row["sweep_view_s"]


def table(rows: list[dict]) -> str:
    out = ["| seed | s | fps | MoCap Hz | px | arm | width x | motion | sweep s | latency ms | outcome | error ms |",
           "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        err = f"{r['error_ms']:+.1f}" if "error_ms" in r else r.get("reason", "")[:70]
        out.append(f"| {r['seed']} | {r['seconds']:.0f} | {r['fps']:.0f} | {r['mocap_hz']:.0f} | {r['width']} | "
                   f"{r['arm_style']}{' sleeve=bg' if r['sleeve_matches_background'] else ''}"
                   f"{' +person' if r['second_person'] else ''} | {r['arm_scale']:.2f} | {r['motion']} | "
                   f"{r['sweep_s']:.1f} | {r['latency_s'] * 1000:.0f} | {r['outcome']} | {err} |")
    return "\n".join(out)


GATES = (("two shifts", "ambiguity"), ("not stable", "agreement"), ("not precise", "precision"),
         ("only at the peak", "precision: draws at the peak"), ("rests on a few", "biweight"),
         ("offset from the finger axis", "offset"), ("left out in turn", "jackknife"), ("too little", "motion"),
         ("on the edge", "edge"), ("does not change", "fit"))


def refusals(rows: list[dict]) -> str:
    """Are the refusals needed? Per gate that refused the hand method (the first clause of the reason), how many
    refused sweeping takes (>= 3 s) had a point estimate, how many of those lie over 5 ms from the truth (wrong had the
    gate let them through) and how many inside their own 95 % interval (where the reason gives one). Read from the reason's wording ("the estimate
    X ms", "+-Y ms"), as pointdata.sync.estimate words it."""
    tab: dict[str, list[int]] = {}
    for r in rows:
        if r["outcome"] != "refused" or r["sweep_s"] < 3.0:
            continue
        first = r.get("reason", "").split("; ")[0]
        gate = next((name for key, name in GATES if key in first), "other")
        t = tab.setdefault(gate, [0, 0, 0, 0, 0])
        t[0] += 1
        m = re.search(r"the estimate (-?[0-9.]+) ms", first)
        if m:
            err = float(m.group(1)) - r["latency_s"] * 1000
            t[1] += 1
            t[2] += abs(err) > TOLERANCE_S * 1000
            ci = re.search(r"\+-([0-9.]+) ms", first)
            if ci:
                t[3] += 1
                t[4] += abs(err) <= float(ci.group(1))
    out = ["| hand gate that refused | sweeping takes refused | with a point estimate | of those over 5 ms off | "
           "inside their own 95 % interval |", "| --- | --- | --- | --- | --- |"]
    for gate, (n, est, off, with_ci, inside) in sorted(tab.items(), key=lambda kv: -kv[1][0]):
        out.append(f"| {gate} | {n} | {est} | {off} | {f'{inside} of {with_ci}' if with_ci else '-'} |")
    return "\n".join(out)


def kind(r: dict) -> str:
    """What an accepted estimate is: the hand method's single fit, its two bands' or its split centroid's
    combination, the arm method, or the hand and arm fits combined."""
    if r.get("method") != "hand":
        return str(r.get("method"))
    if r.get("combined_split"):
        return "hand, split centroid's combination"
    cb = r.get("combined_band_m")
    return "hand, two bands' combination" if cb is not None and cb == cb else "hand, one fit"


def p_off(ci_ms: float) -> float:
    """The chance that an estimate is more than 5 ms off if its error is normal with the 95 % half-width ``ci_ms``."""
    return math.erfc(TOLERANCE_S * 1000 / (ci_ms / 1.96) / math.sqrt(2)) if ci_ms > 0 else 0.0


def calibration(rows: list[dict], thresholds=(4.0, 3.75, 3.5, 3.25, 3.0)) -> str:
    """Are the accepted estimates' own 95 % intervals honest, and how many wrong estimates do they predict? Per kind
    of estimate: how many lie outside their own interval (5 % should), the wrong estimates the intervals predict
    (the sum of :func:`p_off`) and those there are. Then, per half-width a tighter gate would ask of every method,
    the accepted estimates it keeps, the wrong ones they predict and hold, and the sweeping takes it would refuse
    at most (the estimates it cuts all refused; some would fall to another method)."""
    acc = [r for r in rows if r["outcome"] != "refused" and r.get("ci_ms") is not None]
    out = ["| estimate | accepted | outside their own 95 % interval | wrong predicted by the intervals | wrong |",
           "| --- | --- | --- | --- | --- |"]
    by: dict[str, list[dict]] = {}
    for r in acc:
        by.setdefault(kind(r), []).append(r)
    for k, v in sorted(by.items(), key=lambda kv: -len(kv[1])) + [("all", acc)]:
        outside = sum(abs(r["error_ms"]) > r["ci_ms"] for r in v)
        out.append(f"| {k} | {len(v)} | {outside} ({100 * outside / max(len(v), 1):.1f} %) | "
                   f"{sum(p_off(r['ci_ms']) for r in v):.2f} | {sum(r['outcome'] == 'wrong' for r in v)} |")
    swept = [r for r in rows if r["sweep_s"] >= 3.0]
    refused = sum(r["outcome"] == "refused" for r in swept)
    out += ["", "| every method's half-width at most | accepted | wrong predicted | wrong | sweeping takes refused, "
            "at most |", "| --- | --- | --- | --- | --- |"]
    for t in thresholds:
        keep = [r for r in acc if r["ci_ms"] <= t]
        cut = sum(r["ci_ms"] > t for r in swept if r["outcome"] != "refused")
        out.append(f"| {t:g} ms | {len(keep)} | {sum(p_off(r['ci_ms']) for r in keep):.2f} | "
                   f"{sum(r['outcome'] == 'wrong' for r in keep)} | {refused + cut} of {len(swept)} "
                   f"({100 * (refused + cut) / max(len(swept), 1):.1f} %) |")
    return "\n".join(out)


CHECK_REFUSED = re.compile(r"arm method's estimate (-?[0-9.]+) ms lies outside the 95 % interval (-?[0-9.]+) \+- "
                           r"([0-9.]+) ms of the shape-free hand fit, whose draws agree \(([0-9]+)%\)")  # (the arm's
# own estimate: the hand+arm combination's check says "ms (its own fit, combined with the hand fit's) lies outside")


def checked_hand_fits(rows: list[dict]) -> list[tuple[float, float, float]]:
    """The hand fits that an arm estimate past its own gates was checked against (``ARM_CROSS_CHECK``), as (hand
    error, hand half-width, arm - hand), ms: the accepted arm estimates that did not stand alone (draws agreeing,
    not refused as biased, the arm inside the hand fit's own interval or, since the eighteenth round, between it and
    the widened one), and the refusals by the check of the arm's own estimate (read from the reason's wording). The
    hand+arm combination, checked against the own interval only, is left out on both sides. Recomputes
    ``gates.ARM_CHECK_WIDEN`` (:func:`check_calibration`; rows of other zoos, e.g. a partial z3000, change it)."""
    from pointdata.sync.gates import MIN_STABLE

    out = []
    for r in rows:
        t = r["latency_s"] * 1000
        if r["outcome"] != "refused" and r.get("method") == "arm":
            st, ci, h = r.get("hand_stable"), r.get("hand_ci_ms"), r.get("hand_shift_s")
            if st is None or h is None or not (st >= MIN_STABLE and ci is not None and math.isfinite(ci)) or \
                    r.get("hand_biased") or (r.get("arm_alone") and not r.get("arm_outside_hand")):
                continue
            a, h = r["estimate_s"] * 1000, h * 1000
            if abs(a - h) > ci and not r.get("arm_outside_hand"):  # (rows without arm_alone: the hand fit's peak
                continue  # on its grid's edge, so it stood alone)
            out.append((h - t, ci, a - h))
        elif r["outcome"] == "refused":
            m = CHECK_REFUSED.search(r.get("reason", ""))
            if m:
                a, h, ci, _ = map(float, m.groups())
                out.append((h - t, ci, a - h))
    return out


def check_calibration(rows: list[dict], widen=(1.0, 1.25, 1.37, 1.38, 1.5, 1.75, 2.0)) -> str:
    """How often the hand fits that the arm is checked against hold their truth, inside their own 95 % interval and
    inside it widened: ``gates.ARM_CHECK_WIDEN`` is the 95th percentile of |error| / half-width (issue 12's eighteenth
    round), and the arm estimates (nearly all right) that lie outside each."""
    fits = checked_hand_fits(rows)
    if not fits:
        return "no hand fit that an arm estimate was checked against"
    ratio = np.array([abs(e) / ci for e, ci, _ in fits])
    out = [f"hand fits an arm estimate was checked against: {len(fits)}; the 95th percentile of |error| / half-width: "
           f"{np.quantile(ratio, 0.95):.2f}", "", "| interval widened | hand fits holding their truth | arm estimates "
           "outside |", "| --- | --- | --- |"]
    for k in widen:
        out.append(f"| {k:g}x | {np.mean(ratio <= k):.1%} | {sum(abs(d) > k * ci for _, ci, d in fits)} |")
    return "\n".join(out)


FIGURES = ("sessions", "right", "refused", "wrong", "swept_sessions", "swept_refused", "view_swept_sessions",
           "view_swept_refused")  # the counts tests/bench/zoo_rows/figures.json quotes


def figures(paths: list[Path]) -> dict:
    """The counts (``FIGURES``) of each rows file and of them all: what ``--rows ... --figures`` writes as
    tests/bench/zoo_rows/figures.json, and what tests/test_sync_zoo.py checks the kept rows against."""
    per = {p.name: read_rows([p]) for p in paths}

    def pick(rows: list[dict]) -> dict:
        s = summary(rows)
        return {k: s[k] for k in FIGURES}

    return {"zoos": {name: pick(rows) for name, rows in per.items()}, "all": pick([r for v in per.values() for r in v])}


def read_rows(paths: list[Path]) -> list[dict]:
    """Rows written by ``--json`` (a list) or ``ZOO_ROWS`` (JSON lines), either gzipped (``.gz``: the rows kept in
    tests/bench/zoo_rows/); a later row of a seed replaces an earlier."""
    by_seed: dict[int, dict] = {}
    for p in paths:
        text = gzip.decompress(p.read_bytes()).decode() if p.suffix == ".gz" else p.read_text()
        rows = json.loads(text) if text.lstrip().startswith("[") else [json.loads(x) for x in text.splitlines() if x]
        by_seed.update({r["seed"]: r for r in rows})
    return [by_seed[k] for k in sorted(by_seed)]


@pytest.mark.bench
def test_bench_sync_zoo():
    rows = run(Path("/tmp/zoo12"), 64, "new", jobs=2)
    s = summary(rows)
    print("\n" + table(rows) + "\n" + json.dumps(s))
    assert s["wrong"] == 0 and s["drift_claims"] == 0
    assert s["swept_refused_pct"] < 15


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--root", type=Path, default=Path("/tmp/zoo12"))
    ap.add_argument("--count", type=int, default=64)
    ap.add_argument("--estimator", choices=("new", "legacy"), default="new")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--only", default="")
    ap.add_argument("--method", default=None, help="new estimator's methods, e.g. diff or flow+diff (default: hand,arm)")
    ap.add_argument("--seed-offset", type=int, default=0, help=f"{zoo.HELD_OUT}: the held-out zoo (other seeds)")
    ap.add_argument("--json", type=Path, default=None, help="also write the rows here")
    ap.add_argument("--rows", type=Path, nargs="+", default=None,
                    help="summarise rows written before (--json or ZOO_ROWS files; later files replace a seed's row) "
                         "instead of running: the summary, the refusals table, the calibration table and the arm's "
                         "cross-check's (check_calibration)")
    ap.add_argument("--figures", type=Path, default=None,
                    help="with --rows: also write each file's counts and their sum here (tests/bench/zoo_rows/figures.json)")
    a = ap.parse_args()
    if a.rows:
        rows = read_rows(a.rows)
        print(json.dumps(summary(rows)))
        made = Counter(r.get("commit") or "unrecorded" for r in rows)
        print("rows by the commit they were made with: " + ", ".join(f"{k[:12]} {v}" for k, v in made.items()))
        print(refusals(rows))
        print("\n" + calibration(rows))
        print("\n" + check_calibration(rows))
        if a.figures:
            a.figures.write_text(json.dumps(figures(a.rows), indent=1) + "\n")
        sys.exit(0)
    only = {int(x) for x in a.only.split(",")} if a.only else None
    rows = run(a.root, a.count, a.estimator, a.jobs, only, a.seed_offset, a.method)
    rows.sort(key=lambda r: r["seed"])
    print(table(rows))
    print(json.dumps(summary(rows)))
    print(refusals(rows))
    print("\n" + calibration(rows))
    print("\n" + check_calibration(rows))
    if a.json:
        a.json.write_text(json.dumps(rows, indent=1))
