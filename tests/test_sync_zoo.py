"""latency_s = "auto" on sessions the project did not render (tests/zoo.py): right within 5 ms, or refused.

The whole zoo (64 sessions) is a benchmark (tests/bench/bench_sync_zoo.py, figures in docs/sync.md);
here a small fixed subset keeps the zero-wrong bound through the CLI, plus the sync gesture with
``--sync-window`` and the drift standard on a drift-free session.
"""

from __future__ import annotations

import functools
import json
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from pointdata.cli import app
from pointdata.dataset.schema import DatasetInfo
from pointdata.errors import SyncError
from pointdata.session import load_session
from pointdata.sources import open_recording
from pointdata.sync.gates import CHECK_BAND_RADIUS_M, FINE_BAND_RADII_M
from tests import zoo
from tests.factories import make_session

SUBSET = (3, 9, 12, 18)  # gesture at 15 fps; sweeps (30 fps, sway); sweeps (JPEG 40, bent elbow); holds, hand only


def _ingest(d: Path, out: Path, *extra: str):
    return CliRunner().invoke(app, ["ingest", str(d), "--out", str(out), "-q", "--jobs", "1", "--sync-report", *extra])


def _short(cfg: zoo.ZooConfig) -> zoo.ZooConfig:
    return replace(cfg, seconds=min(cfg.seconds, 10.0))


@pytest.fixture(scope="module")
def zoo_dirs(tmp_path_factory) -> dict[int, Path]:
    root = tmp_path_factory.mktemp("zoo")
    cfgs = {c.seed: _short(c) for c in zoo.zoo_configs(64) if c.seed in SUBSET}
    return {s: zoo.generate(root / c.name, c) for s, c in cfgs.items()}


def test_zoo_subset_is_right_or_refused_never_wrong(zoo_dirs, tmp_path):
    right = 0
    for seed, d in zoo_dirs.items():
        truth = zoo.truth(d)["latency_s"]
        res = _ingest(d, tmp_path / f"ds{seed}")
        if res.exit_code == 0:
            est = DatasetInfo.load(tmp_path / f"ds{seed}").sessions[d.name]["sync_estimate"]
            assert abs(est["shift_s"] - truth) <= 0.005, (seed, est["shift_s"], truth)
            assert est["ci_s"] <= 0.005 and "(95 %)" in res.output and "none detected" in res.output
            if est["method"] == "hand":  # the fine fit kept is reported, and the band combined with it if any
                bands = {est["band_m"], est["combined_band_m"]} - {None}
                bands = {b for b in bands if b == b}  # NaN: no combination
                assert est["band_m"] in bands and bands <= set(FINE_BAND_RADII_M) | {CHECK_BAND_RADIUS_M}
            right += 1
        else:
            msg = res.output + str(res.exception or "")
            assert "cannot estimate the camera time shift" in msg, msg
            assert "sweeps" in msg and "--sync-window" in msg and "latency_s in seconds" in msg, msg
            assert not (tmp_path / f"ds{seed}" / "pointdata.json").exists()  # nothing half-written
    assert right >= 2  # the subset holds sessions that must be estimated, not only refused


def test_sync_gesture_with_sync_window(zoo_dirs, tmp_path):
    d = zoo_dirs[3]  # still, apart from three quick up-down flicks in the first 2.5 s
    truth = zoo.truth(d)["latency_s"]
    res = _ingest(d, tmp_path / "g", "--sync-window", "0:3")
    assert res.exit_code == 0, res.output
    est = DatasetInfo.load(tmp_path / "g").sessions[d.name]["sync_estimate"]
    assert abs(est["shift_s"] - truth) <= 0.005
    assert est["window_ns"][1] - est["window_ns"][0] <= 3.0e9  # only the window was used
    still = _ingest(d, tmp_path / "s", "--sync-window", "4:10")  # the still part: nothing to go by
    assert still.exit_code != 0 and "too little finger motion" in (still.output + str(still.exception))
    bad = _ingest(d, tmp_path / "b", "--sync-window", "5")
    assert bad.exit_code != 0 and "--sync-window must be START:END" in bad.output


def test_no_drift_claim_on_a_drift_free_session(tmp_path):
    d = make_session(tmp_path, "s2", seconds=6.0, seed=2, latency_s=0.062)
    toml = d / "session.toml"
    toml.write_text(re.sub(r"(?m)^latency_s = .*$", 'latency_s = "auto"', toml.read_text()))
    res = _ingest(d, tmp_path / "ds")
    assert res.exit_code == 0, res.output
    est = DatasetInfo.load(tmp_path / "ds").sessions["s2"]["sync_estimate"]
    assert not est["drift_detected"] and not est["drift_applied"] and est["drift_ppm"] == 0.0
    assert "none detected" in res.output and "ppm (detected" not in res.output
    json.dumps(est)  # the record is plain JSON


def _right_or_refused_by(d: Path, tmp_path: Path, *gate_words: str) -> dict | None:
    """Ingest ``d`` through the CLI: an estimate within 5 ms of the truth (returned), or a refusal whose message has
    ``gate_words`` (the gate that refused) and no dataset written (None)."""
    res = _ingest(d, tmp_path / "ds")
    if res.exit_code == 0:
        est = DatasetInfo.load(tmp_path / "ds").sessions[d.name]["sync_estimate"]
        assert abs(est["shift_s"] - zoo.truth(d)["latency_s"]) <= 0.005, est["shift_s"]
        return est
    msg = res.output + str(res.exception or "")
    assert "cannot estimate the camera time shift" in msg and "latency_s in seconds" in msg, msg
    assert all(w in msg for w in gate_words), msg
    assert not (tmp_path / "ds" / "pointdata.json").exists()
    return None


def test_a_second_person_in_the_band_gets_a_refusal_not_a_wrong_shift(tmp_path):
    # z5029 (issue 12's ninth round): 10 s at 30 fps, the hand only, a second person waving near it and a turning
    # camera. Least squares put the shift 9.0 ms off with +-4.1 ms; the same frames under Tukey's biweight put it
    # 0.2 ms off, so the robustness gate (gates.ROBUST_AGREE_S) refuses it. Right within 5 ms would pass too.
    cfg = next(c for c in zoo.zoo_configs(30, 5000) if c.seed == 5029)
    assert cfg.second_person and cfg.seconds == 10.0
    _right_or_refused_by(zoo.generate(tmp_path / cfg.name, cfg), tmp_path, "Tukey's biweight", "keep other people")


def test_a_hand_fit_that_rests_on_the_arms_offset_is_refused_not_a_wrong_shift(tmp_path):
    # z7010 (issue 12's tenth round): 12 s at 60 fps of holds with under a second of sweeps, a bent arm 1.8x wide whose
    # change lies 2.2 px beside the hand's line. Least squares put the shift 10.3 ms off with +-3.4 ms; with the offset
    # taken as 0 the same frames move it 14 ms, so the offset gate (gates.OFFSET_AGREE_S) refuses the hand fit, and
    # the arm method, no longer checked against that biased fit, is right (0.02 ms off). A refusal would pass too.
    cfg = next(c for c in zoo.zoo_configs(11, 7000) if c.seed == 7010)
    assert cfg.motion == "holds" and cfg.fps == 60.0 and cfg.arm_style == "bent"
    est = _right_or_refused_by(zoo.generate(tmp_path / cfg.name, cfg), tmp_path,
                               "rests on the arm's offset from the finger axis", "sweeps that go both ways")
    if est is not None and est["method"] == "arm":  # the hand fit was refused by the offset gate, as the arm knows
        assert est["hand_biased"] == "offset", est


def test_a_hand_fit_and_an_arm_fit_too_imprecise_alone_are_combined(tmp_path, monkeypatch):
    # z9012 (issue 12's eleventh round): 12 s of sweeps at 15 fps, a straight arm 0.6x wide in a sleeve that matches the
    # background, 100 Hz MoCap, JPEG 40. The hand fit alone is +-6.4 ms (the hand method asks 4) and the arm's +-5.4 ms
    # (the arm method asks 4); the two agree, and combined they are +-4.1 ms and 2.0 ms off
    cfg = next(c for c in zoo.zoo_configs(13, 9000) if c.seed == 9012)
    assert cfg.motion == "sweeps" and cfg.seconds == 12.0 and cfg.sleeve_matches_background
    d = zoo.generate(tmp_path / cfg.name, cfg)
    est = _right_or_refused_by(d, tmp_path)
    assert est is not None and est["method"] == "hand+arm", est
    assert est["hand_ci_s"] > 0.005 and est["arm_ci_s"] > 0.004 and est["ci_s"] <= 0.005, est
    assert est["arm_radius_m"] == 0.045, est  # a 0.6x arm: the narrowest of the three capsules peaks highest
    lo, hi = sorted((est["hand_shift_s"], est["arm_shift_s"]))
    assert lo < est["shift_s"] < hi  # a combination: both weights inside (0, 1)
    # a combination that does not pass is named in the refusal, with how near it came
    from pointdata.sync import estimate as E
    from pointdata.sync import gates as G

    monkeypatch.setattr(G, "JOINT_MAX_CI_S", 0.004)  # the combination's precision gate (max_ci_s), 4 ms
    s = load_session(d)
    rec = open_recording(s)
    with pytest.raises(SyncError) as err:
        E.estimate_shift(s, rec.pose_track("camera"), rec.pose_track("finger"), rec.frames)
    assert (f"(the arm's fit combined with the take's hand fit: {est['shift_s'] * 1000:.1f} ms "
            f"+-{est['ci_s'] * 1000:.1f} ms, 100% of its draws at its peak; need +-4 ms and 95%); "
            in str(err.value)), str(err.value)  # (then the third method's refusal, hand-connected: not precise either)


def test_the_change_connected_to_the_hand_estimates_a_take_the_first_two_methods_refuse(tmp_path, monkeypatch):
    # zoo 0's z36 (issue 12's twenty-third round): 10 s of sweeps at 30 fps, a straight arm, 5.6 s of sweeping (3.4 s
    # in view). The hand and the arm methods both refuse it; the hand method on only the change connected to the
    # hand's line ("hand-connected") is 1.8 ms off, and the method line of --sync-report says which method it was
    cfg = next(c for c in zoo.zoo_configs(37) if c.seed == 36)
    assert cfg.motion == "sweeps" and cfg.seconds == 10.0 and cfg.arm_style == "straight"
    d = zoo.generate(tmp_path / cfg.name, cfg)
    res = _ingest(d, tmp_path / "ds")
    assert res.exit_code == 0, res.output
    est = DatasetInfo.load(tmp_path / "ds").sessions[d.name]["sync_estimate"]
    assert est["method"] == "hand-connected" and abs(est["shift_s"] - zoo.truth(d)["latency_s"]) <= 0.005, est
    assert "method hand-connected (shape-free; only the image change connected to the hand's predicted line" in res.output
    from pointdata.sync import estimate as E

    monkeypatch.setattr(E, "METHOD", "hand,arm")  # the estimator before: a refusal
    assert _right_or_refused_by(d, tmp_path / "two") is None


def test_a_wide_arm_is_read_with_the_wider_capsule(tmp_path, monkeypatch):
    # zoo 0's z8 (issue 12's twelfth round): 10 s of sweeps at 15 fps, only the hand visible, 2.9x the 7 cm forearm
    # wide. The hand fit is +-9.2 ms (the hand method asks 4); the arm method's 4.5 cm capsule finds no agreeing peak
    # (50 % of its draws); of the three widths the 9 cm capsule peaks highest (r 0.39; 4.5 and 6.75 cm: 0.21 and
    # 0.35) and is 0.6 ms off with +-2.0 ms
    cfg = next(c for c in zoo.zoo_configs(9) if c.seed == 8)
    assert cfg.motion == "sweeps" and cfg.arm_style == "hand" and cfg.arm_scale > 2.5
    d = zoo.generate(tmp_path / cfg.name, cfg)
    est = _right_or_refused_by(d, tmp_path / "three")
    assert est is not None and est["method"] == "arm" and est["arm_radius_m"] == 0.09, est
    from pointdata.sync import methods as M

    monkeypatch.setattr(M, "ARM_RADII_M", (0.045,))  # the arm method before: one 4.5 cm capsule
    s = load_session(d)
    rec = open_recording(s)
    from pointdata.sync import estimate_shift

    with pytest.raises(SyncError, match="not stable over the take"):
        estimate_shift(s, rec.pose_track("camera"), rec.pose_track("finger"), rec.frames)


def test_a_capsule_narrower_than_the_arm_is_not_tried(tmp_path, monkeypatch):
    # zoo 0's z46 (issue 12's thirteenth round): 10 s of holds at 15 fps, a bent arm 1.16x wide, body sway 12 cm. The
    # hand fit is 5.5 ms off with +-6.1 ms. A 3 cm capsule peaks highest of four widths and is 5.8 ms off with +-2.8 ms
    # (its half-width scaled by 1.5, it is combined with the hand fit instead: 5.7 ms off with +-3.4 ms). With the
    # default widths (4.5, 6.75, 9 cm) the 4.5 cm one is kept, +-16.4 ms: refused, not wrong
    cfg = next(c for c in zoo.zoo_configs(47) if c.seed == 46)
    assert cfg.motion == "holds" and cfg.fps == 15.0 and cfg.arm_style == "bent"
    d = zoo.generate(tmp_path / cfg.name, cfg)
    assert _right_or_refused_by(d, tmp_path, "134.9 ms is not precise enough (95 % +-16.4 ms, need +-4 ms)") is None
    from pointdata.sync import methods as M
    from pointdata.sync import estimate_shift

    # a record of the configuration tried and dropped (if a later gate makes a 3 cm capsule safe, this part goes)
    monkeypatch.setattr(M, "ARM_RADII_M", (0.03, 0.045, 0.0675, 0.09))  # tried in the thirteenth round
    s = load_session(d)
    rec = open_recording(s)
    est, _ = estimate_shift(s, rec.pose_track("camera"), rec.pose_track("finger"), rec.frames)
    assert est.method == "arm" and est.arm_radius_m == 0.03 and est.ci_s < 0.004, est
    assert abs(est.shift_s - zoo.truth(d)["latency_s"]) > 0.005  # confidently wrong with the 3 cm capsule


def test_an_arm_twice_the_forearm_is_read_with_the_middle_capsule(tmp_path, monkeypatch):
    # z7012 (issue 12's thirteenth round): 10 s of sweeps at 15 fps, a straight arm 2.23x the 7 cm forearm in a sleeve
    # that matches the background, body sway 12 cm, motion blur, JPEG 40. The 6.75 cm capsule peaks highest of the
    # three (r 0.45; 4.5 and 9 cm: 0.37 and 0.32) and is 0.5 ms off with +-1.2 ms; with the twelfth round's two widths
    # the 4.5 cm fit was +-4.3 ms (the arm method asks 4) and its combination with the hand fit had 91 % of its draws at
    # its peak: refused
    cfg = next(c for c in zoo.zoo_configs(13, 7000) if c.seed == 7012)
    assert cfg.motion == "sweeps" and cfg.seconds == 10.0 and 2.0 < cfg.arm_scale < 2.5
    d = zoo.generate(tmp_path / cfg.name, cfg)
    est = _right_or_refused_by(d, tmp_path / "three")
    assert est is not None and est["method"] == "arm" and est["arm_radius_m"] == 0.0675, est
    from pointdata.sync import methods as M

    monkeypatch.setattr(M, "ARM_RADII_M", (0.045, 0.09))  # the twelfth round's two widths
    assert _right_or_refused_by(d, tmp_path / "two", "need +-4 ms") is None


def test_a_hand_fit_over_4_ms_goes_on_to_the_other_checks(tmp_path, monkeypatch):
    # z12008 (issue 12's fourteenth round): 20 s of sweeps at 30 fps, only the hand visible (1.4x the forearm), a second
    # person, 12 cm sway, 100 Hz MoCap. Its hand fit in the 0.14 m band is 5.1 ms off with +-4.48 ms: under the hand
    # method's precision gate before this round (5 ms) it was accepted, confidently wrong. At 4 ms it goes on to the
    # band check, whose combination the biweight refuses, and the arm method, right within 0.1 ms with +-0.44 ms. Since
    # the nineteenth round the hand fit's band is drawn again around its own shift (gates.RECENTRE_PASSES), and the
    # hand method's own estimate is right
    cfg = next(c for c in zoo.zoo_configs(9, 12000) if c.seed == 12008)
    assert cfg.motion == "sweeps" and cfg.arm_style == "hand" and cfg.second_person
    d = zoo.generate(tmp_path / cfg.name, cfg)
    est = _right_or_refused_by(d, tmp_path)
    assert est is not None and (est["method"] == "hand" or est["hand_biased"] == "biweight"), est
    from pointdata.sync import estimate as E
    from pointdata.sync import estimate_shift
    from pointdata.sync import gates as G

    monkeypatch.setattr(G, "MAX_CI_S", 0.005)  # the gate before (a record of why it went), in the fourteenth round's
    monkeypatch.setattr(E, "RECENTRE_PASSES", 0)  # estimator: the band drawn around the wide pass's shift only,
    monkeypatch.setattr(E, "BAND_SLOPE_STEP_S", 0.0)  # its half-width not widened
    s = load_session(d)
    rec = open_recording(s)
    old, _ = estimate_shift(s, rec.pose_track("camera"), rec.pose_track("finger"), rec.frames)
    assert old.method == "hand" and 0.004 < old.ci_s <= 0.005, old
    assert abs(old.shift_s - zoo.truth(d)["latency_s"]) > 0.005  # confidently wrong with the 5 ms gate


def test_a_hand_fit_that_rests_on_a_few_moves_is_refused_and_the_arm_checked_against_the_wider_interval(
        tmp_path, monkeypatch):
    # z10038 (issue 12's fifteenth round): 12 s of holds at 60 fps, only the hand visible (1.33x the forearm) in a
    # sleeve that matches the background, 100 Hz MoCap; its hand fit rests on 53 frame pairs in 4 half-second moves.
    # It is 5.1 ms off with +-2.06 ms and every draw at its peak, and passes every other gate: confidently wrong until
    # this round. With each piece left out in turn (the jackknife) it is +-7.1 ms: refused, and the arm method's
    # estimate (0.3 ms off), which lies outside the hand fit's own +-2.06 ms, is checked against the +-7.1 ms instead
    cfg = next(c for c in zoo.zoo_configs(39, 10000) if c.seed == 10038)
    assert cfg.motion == "holds" and cfg.fps == 60.0 and cfg.arm_style == "hand"
    d = zoo.generate(tmp_path / cfg.name, cfg)
    est = _right_or_refused_by(d, tmp_path)
    assert est is not None and est["method"] == "arm" and est["hand_ci_s"] > 0.006, est
    from pointdata.sync import estimate as E
    from pointdata.sync import estimate_shift

    monkeypatch.setattr(E, "JACKKNIFE_MOTION_S", 0.0)  # the estimator before (a record of why the gate came)
    s = load_session(d)
    rec = open_recording(s)
    old, _ = estimate_shift(s, rec.pose_track("camera"), rec.pose_track("finger"), rec.frames)
    assert old.method == "hand" and old.ci_s <= 0.004 and old.stable >= 0.95, old
    assert abs(old.shift_s - zoo.truth(d)["latency_s"]) > 0.005  # confidently wrong without the jackknife


def test_the_split_centroids_combination_comes_before_the_two_bands(tmp_path, monkeypatch):
    # z7054 (issue 12's sixteenth round): 10 s of holds at 15 fps, JPEG 40, 5 exposure steps, a straight arm 1.43x
    # the forearm. Its 0.14 m fit is +-4.25 ms; the two bands' combination (the 0.07 m fit with all the weight: the two
    # read nearly the same pixels) is 5.28 ms off with +-3.16 ms, and its jackknife +-3.36 ms passes. The split
    # centroid's combination with the 0.14 m fit, tried first since this round, is right. (Since the nineteenth round
    # the hand fit's band is re-centred on its own shift and its half-width widened by the band's slope; the split
    # centroid's combination then fails the precision gate and the arm method is right. The order is checked with the
    # band drawn around the wide pass's shift only, the sixteenth round's fit.)
    cfg = next(c for c in zoo.zoo_configs(55, 7000) if c.seed == 7054)
    assert cfg.motion == "holds" and cfg.fps == 15.0 and cfg.jpeg_quality == 40
    d = zoo.generate(tmp_path / cfg.name, cfg)
    assert _right_or_refused_by(d, tmp_path / "default") is not None
    from pointdata.sync import estimate as E
    from pointdata.sync import estimate_shift

    monkeypatch.setattr(E, "RECENTRE_PASSES", 0)
    monkeypatch.setattr(E, "BAND_SLOPE_STEP_S", 0.0)
    est = _right_or_refused_by(d, tmp_path)
    assert est is not None and est["method"] == "hand" and est["combined_split"], est
    monkeypatch.setattr(E, "SPLIT_FIRST", False)  # the order before (a record of why it changed)
    s = load_session(d)
    rec = open_recording(s)
    old, _ = estimate_shift(s, rec.pose_track("camera"), rec.pose_track("finger"), rec.frames)
    assert old.method == "hand" and CHECK_BAND_RADIUS_M in (old.band_m, old.combined_band_m), old
    assert not old.combined_split, old  # the two bands' combination
    assert old.ci_s <= 0.004 and abs(old.shift_s - zoo.truth(d)["latency_s"]) > 0.005  # confidently wrong


def test_an_arm_estimate_that_stands_alone_on_a_few_moves_is_refused_by_its_jackknife(tmp_path, monkeypatch):
    # z22031 (issue 12's seventeenth round): a 10 s gesture take at 15 fps, a thin bent arm (0.53x the forearm) in a
    # sleeve of the background's colour, a second person; 1.1 s of motion in 3 half-second pieces. The hand fit's
    # draws do not agree, so the arm stands alone: the 4.5 cm capsule is 5.35 ms off with +-1.46 ms (a bootstrap over
    # 3 pieces). With each piece left out in turn it is +-4.7 ms: refused
    cfg = next(c for c in zoo.zoo_configs(32, 22000) if c.seed == 22031)
    assert cfg.motion == "gesture" and cfg.fps == 15.0 and cfg.arm_style == "bent"
    d = zoo.generate(tmp_path / cfg.name, cfg)
    assert _right_or_refused_by(d, tmp_path, "no shape-free hand fit", "left out in turn", "3 pieces") is None
    from pointdata.sync import estimate as E
    from pointdata.sync import estimate_shift

    monkeypatch.setattr(E, "ARM_JACKKNIFE", False)  # the estimator before (a record of why the gate came)
    s = load_session(d)
    rec = open_recording(s)
    old, _ = estimate_shift(s, rec.pose_track("camera"), rec.pose_track("finger"), rec.frames)
    assert old.method == "arm" and old.arm_alone and old.ci_s <= 0.004 and old.stable >= 0.95, old
    assert old.jackknife_ci_s > 0.004
    assert abs(old.shift_s - zoo.truth(d)["latency_s"]) > 0.005  # confidently wrong without the gate


def test_an_arm_estimate_just_outside_a_refused_hand_fits_interval_stands_alone(tmp_path, monkeypatch):
    # z25057 (issue 12's eighteenth round): a 12 s sweeps take at 15 fps, a straight arm 2.18x the forearm, a second
    # person. The hand fit (3.2 ms off, +-2.8 ms) is refused: only 94 % of its draws stay at its peak. The arm's
    # estimate (0.1 ms off) lies 3.1 ms from it: outside the hand fit's own interval, so refused until this round, but
    # inside it widened 1.38x (gates.ARM_CHECK_WIDEN: the refused hand fits' intervals are that much too narrow on the
    # zoos), where the hand fit is no evidence either way and the arm stands alone. (Since the nineteenth round the hand
    # fit's band is re-centred on its own shift, and the hand method is right itself; the check is exercised with the
    # band drawn around the wide pass's shift only, the eighteenth round's fit.)
    cfg = next(c for c in zoo.zoo_configs(58, 25000) if c.seed == 25057)
    assert cfg.motion == "sweeps" and cfg.fps == 15.0 and cfg.second_person
    d = zoo.generate(tmp_path / cfg.name, cfg)
    assert _right_or_refused_by(d, tmp_path / "default") is not None
    from pointdata.sync import estimate as E
    from pointdata.sync import estimate_shift

    monkeypatch.setattr(E, "RECENTRE_PASSES", 0)
    monkeypatch.setattr(E, "BAND_SLOPE_STEP_S", 0.0)
    res = _ingest(d, tmp_path / "ds")
    assert res.exit_code == 0, res.output + str(res.exception or "")
    est = DatasetInfo.load(tmp_path / "ds").sessions[d.name]["sync_estimate"]
    assert abs(est["shift_s"] - zoo.truth(d)["latency_s"]) <= 0.005, est["shift_s"]
    assert est["method"] == "arm" and est["arm_outside_hand"] and est["arm_alone"], est
    assert est["hand_ci_s"] < abs(est["shift_s"] - est["hand_shift_s"]) <= 1.38 * est["hand_ci_s"], est
    assert "hand_band_slope" in est and est["hand_band_slope"] != est["hand_band_slope"], est  # NaN: widening off
    assert "inside it widened 1.38x" in res.output and "the arm stands alone" in res.output, res.output
    monkeypatch.setattr(E, "ARM_CHECK_WIDEN", 1.0)  # the estimator before: the hand fit's own interval
    s = load_session(d)
    rec = open_recording(s)
    with pytest.raises(SyncError, match="lies outside the 95 % interval"):
        estimate_shift(s, rec.pose_track("camera"), rec.pose_track("finger"), rec.frames)


def test_the_calibration_table_counts_what_the_intervals_predict():
    # tests/bench/bench_sync_zoo.py --rows prints it (docs/sync.md, sixteenth round): recomputable from saved rows
    from tests.bench.bench_sync_zoo import calibration, p_off

    assert p_off(4.0) == pytest.approx(0.0143, abs=2e-4)  # 5 ms is 2.45 standard errors at +-4 ms
    assert p_off(2.0) < 1e-6 and p_off(5.1) > 0.05
    row = dict(sweep_s=4.0, method="hand", combined_split=False, combined_band_m=float("nan"))
    rows = [dict(row, outcome="right", error_ms=1.0, ci_ms=2.0),
            dict(row, outcome="right", error_ms=-3.6, ci_ms=3.5),  # outside its own interval
            dict(row, outcome="wrong", error_ms=5.3, ci_ms=3.9, combined_band_m=0.07),
            dict(row, outcome="right", error_ms=0.5, ci_ms=1.0, method="arm", sweep_s=1.0),
            dict(row, outcome="refused", reason="...")]
    text = calibration(rows, thresholds=(4.0, 3.0))
    lines = {ln.split(" | ")[0].strip("| "): ln for ln in text.splitlines()}
    assert lines["hand, one fit"].startswith("| hand, one fit | 2 | 1 (50.0 %) |")
    assert lines["hand, two bands' combination"].endswith(f"| {p_off(3.9):.2f} | 1 |")
    assert lines["all"].startswith("| all | 4 | 2 (50.0 %) |")
    # at 3 ms two sweeping estimates are cut: with the refused one, 3 of the 4 sweeping takes at most
    assert lines["3 ms"] == f"| 3 ms | 2 | {p_off(2.0) + p_off(1.0):.2f} | 0 | 3 of 4 (75.0 %) |"
    assert lines["4 ms"].endswith("| 1 of 4 (25.0 %) |")


def test_the_arms_cross_check_calibration_is_recomputed_from_the_rows():
    # gates.ARM_CHECK_WIDEN is the 95th percentile of |error| / half-width of the hand fits the arm was checked
    # against (tests/bench/bench_sync_zoo.py --rows prints it): the accepted arm estimates checked against a hand fit
    # (not those that stood alone) and the refusals by the check, read from their wording
    from tests.bench.bench_sync_zoo import check_calibration, checked_hand_fits

    arm = dict(outcome="right", method="arm", latency_s=0.100, sweep_s=4.0, hand_stable=0.9, hand_biased="")
    rows = [dict(arm, estimate_s=0.1005, hand_shift_s=0.102, hand_ci_ms=4.0, arm_alone=False),  # inside: 2 ms off
            dict(arm, estimate_s=0.1005, hand_shift_s=0.106, hand_ci_ms=5.0, arm_alone=True, arm_outside_hand=True),
            dict(arm, estimate_s=0.1005, hand_shift_s=0.130, hand_ci_ms=9.0, arm_alone=True),  # alone: not checked
            dict(arm, estimate_s=0.1005, hand_shift_s=0.090, hand_ci_ms=5.0, hand_stable=0.5),  # draws disagree
            dict(arm, estimate_s=0.1005, hand_shift_s=0.090, hand_ci_ms=5.0, hand_biased="offset"),
            dict(outcome="refused", latency_s=0.050, sweep_s=5.0, reason=(
                "the estimate 58.0 ms is not precise enough (95 % +-5.0 ms, need +-4 ms); the arm method's estimate "
                "50.3 ms lies outside the 95 % interval 58.0 +- 5.0 ms of the shape-free hand fit, whose draws agree "
                "(97%): the arm's assumed shape, or the hand fit, is biased; record ..."))]
    fits = checked_hand_fits(rows)
    assert [(round(e, 3), ci) for e, ci, _ in fits] == [(2.0, 4.0), (6.0, 5.0), (8.0, 5.0)]
    text = check_calibration(rows, widen=(1.0, 1.5))
    assert "checked against: 3;" in text and "| 1x | 33.3% | 2 |" in text and "| 1.5x | 66.7% | 1 |" in text


def test_the_hand_fit_is_drawn_again_around_its_own_shift(tmp_path, monkeypatch):
    # z27057 (issue 12's nineteenth round): a 10 s sweeps take at 30 fps, a straight arm, a second person and 12 cm of
    # whole-body sway. The wide pass put the shift 14.1 ms off; the fine band drawn around it let in change that is not
    # the arm's, whose centroid lies near the line the band is drawn around, and the fit (one fit, 0.14 m band) was
    # pulled 6.26 ms off with +-2.33 ms, every window on the same side: confidently wrong. Drawn again around its own
    # shift (gates.RECENTRE_PASSES) it settles 4.3 ms off, inside its interval of the truth
    cfg = next(c for c in zoo.zoo_configs(58, 27000) if c.seed == 27057)
    assert cfg.motion == "sweeps" and cfg.second_person and cfg.sway_m == 0.12
    d = zoo.generate(tmp_path / cfg.name, cfg)
    truth = zoo.truth(d)["latency_s"]
    res = _ingest(d, tmp_path / "ds")
    assert res.exit_code == 0, res.output + str(res.exception or "")
    est = DatasetInfo.load(tmp_path / "ds").sessions[d.name]["sync_estimate"]
    assert abs(est["shift_s"] - truth) <= 0.005 and est["method"] == "hand", est
    assert abs(est["wide_shift_s"] - truth) > 0.010, est  # the first estimate, the band's first centre
    assert abs(est["band_centre_s"] - est["shift_s"]) <= 0.001, est  # settled: drawn around (nearly) its own shift
    assert "then the fit's own shift" in res.output and "its half-widths widened" in res.output, res.output
    assert 0.0 < est["band_slope"] < 0.5 and est["ci_s"] <= 0.004, est  # its half-width widened by 1 / (1 - slope)
    from pointdata.sync import estimate as E
    from pointdata.sync import estimate_shift

    monkeypatch.setattr(E, "RECENTRE_PASSES", 0)  # the estimator before: the band drawn around the first estimate only,
    monkeypatch.setattr(E, "BAND_SLOPE_STEP_S", 0.0)  # its half-width as that one band shows it
    s = load_session(d)
    rec = open_recording(s)
    old = estimate_shift(s, rec.pose_track("camera"), rec.pose_track("finger"), rec.frames)[0]
    assert abs(old.shift_s - truth) > 0.005 and old.ci_s < 0.004  # confidently wrong without it
    assert old.band_centre_s == old.wide_shift_s


def test_a_hand_fit_that_follows_its_band_has_its_half_width_widened(tmp_path, monkeypatch):
    # z9001 (issue 12's nineteenth round): a 10 s sweeps take at 30 fps, JPEG 40, a bent arm, a second person. In the
    # 0.07 m band its fit moves 0.30 ms per ms the band is drawn off (gates.BAND_SLOPE_STEP_S): change in the band that
    # is not the arm's. Re-centred on its own shift it settles 5.7 ms off with +-2.85 ms, confidently wrong; that
    # half-width, from one band, is (1 - 0.30) times what the re-centred fit's noise is, and widened by the slope it
    # fails the precision gate
    cfg = next(c for c in zoo.zoo_configs(2, 9000) if c.seed == 9001)
    assert cfg.motion == "sweeps" and cfg.second_person and cfg.jpeg_quality == 40
    d = zoo.generate(tmp_path / cfg.name, cfg)
    assert _right_or_refused_by(d, tmp_path, "widened", "per ms its band is drawn off") is None
    from pointdata.sync import estimate as E
    from pointdata.sync import estimate_shift

    monkeypatch.setattr(E, "BAND_SLOPE_STEP_S", 0.0)  # re-centred, not widened
    s = load_session(d)
    rec = open_recording(s)
    old = estimate_shift(s, rec.pose_track("camera"), rec.pose_track("finger"), rec.frames)[0]
    assert old.method == "hand" and old.ci_s <= 0.004, old
    assert abs(old.shift_s - zoo.truth(d)["latency_s"]) > 0.005  # confidently wrong without the widening


def test_a_hand_fit_widened_past_the_gate_goes_on_to_the_narrower_bands_check(tmp_path, monkeypatch):
    # z16012 (issue 12's twentieth round): a 10 s sweeps take at 30 fps, a straight arm, a second person. Its 0.14 m fit
    # passes the precision gate as one band shows it, but follows its band (0.24 ms per ms it is drawn off), and widened
    # by that (1.31x, +-4.8 ms) the gate refused it. Made again around that fit's band, the two bands' combination (the
    # 0.07 m band weighs most, and lets in less of the second person) is judged widened by its own slope, and passes
    cfg = next(c for c in zoo.zoo_configs(13, 16000) if c.seed == 16012)
    assert cfg.motion == "sweeps" and cfg.second_person and cfg.arm_style == "straight"
    d = zoo.generate(tmp_path / cfg.name, cfg)
    from pointdata.sync import methods as M

    fits, passes = [], []  # the widened checks draw the 0.14 m band again at its centre: one centroid pass (the memo)
    real_fine, real_pass = M.CentroidMethod.fine, M.centroid_pass

    def fine(self, take, s1, radius_m=0.14, point=None, split=False):
        fits.append((s1, radius_m, split))
        return real_fine(self, take, s1, radius_m, point, split)

    def centroid_pass(frames, hand, keep, shifts, radius_m=0.14, saturate=None, split=False, connected=False):
        passes.append((len(shifts), float(np.mean(shifts)), radius_m, split, connected))
        return real_pass(frames, hand, keep, shifts, radius_m, saturate, split, connected)

    monkeypatch.setattr(M.CentroidMethod, "fine", fine)
    monkeypatch.setattr(M, "centroid_pass", centroid_pass)
    est = _right_or_refused_by(d, tmp_path / "default")
    monkeypatch.undo()
    assert len(set(fits)) < len(fits) and len(set(passes)) == len(passes), (fits, passes)
    assert est is not None and est["method"] == "hand", est
    assert est["band_m"] == CHECK_BAND_RADIUS_M and est["combined_band_m"] == 0.14, est  # the two bands' combination
    assert 0.0 < est["band_slope"] < 0.24 and est["ci_s"] <= 0.004, est  # widened by its own slope, and past the gate
    from pointdata.sync import estimate as E

    monkeypatch.setattr(E, "WIDENED_CHECKS", False)  # the nineteenth round: the widened 0.14 m fit, refused
    assert _right_or_refused_by(d, tmp_path / "before", "need +-4 ms", "widened", "per ms its band is drawn off") is None


def test_an_arm_estimate_that_stands_alone_on_a_long_take_is_judged_by_its_jackknife_too(tmp_path, monkeypatch):
    # z31022 (issue 12's twentieth round, a fresh zoo): a 12 s holds take at 30 fps, a bent arm 1.86x the forearm,
    # 12 cm of whole-body sway, a turning camera, JPEG 40; 4.2 s of informative motion. The hand fit's draws do not
    # agree, so the arm stands alone: the 4.5 cm capsule is 7.0 ms off with +-3.0 ms, confidently wrong while its
    # jackknife gate judged only takes with under 4 s of motion. With each piece left out in turn it is +-13 ms
    cfg = next(c for c in zoo.zoo_configs(23, 31000) if c.seed == 31022)
    assert cfg.motion == "holds" and cfg.arm_style == "bent" and cfg.sway_m == 0.12
    d = zoo.generate(tmp_path / cfg.name, cfg)
    assert _right_or_refused_by(d, tmp_path / "default", "arm method's estimate", "no shape-free hand fit",
                                "where it stands alone") is None
    from pointdata.sync import estimate as E
    from pointdata.sync import estimate_shift

    monkeypatch.setattr(E, "ARM_JACKKNIFE_MOTION_S", E.JACKKNIFE_MOTION_S)  # the rounds before: under 4 s only
    s = load_session(d)
    rec = open_recording(s)
    # the arm method alone: the same fit, alone as with the hand fit whose draws do not agree (and half the time)
    old = estimate_shift(s, rec.pose_track("camera"), rec.pose_track("finger"), rec.frames, method="arm")[0]
    assert old.method == "arm" and old.arm_alone and old.motion_s >= E.JACKKNIFE_MOTION_S, old
    assert old.ci_s <= 0.004 and old.jackknife_ci_s > 0.004, old
    assert abs(old.shift_s - zoo.truth(d)["latency_s"]) > 0.005  # confidently wrong with the gate under 4 s only


def test_sweeping_out_of_the_frame_is_not_counted_as_sweeping_in_view(tmp_path, monkeypatch):
    # the zoo's goal counts sessions with 3 s of sweeping (docs/sync.md); sweep_s counts the hand faster than 0.5 m/s
    # wherever it is, sweep_view_s only where it is in the image. z5057 sweeps for 5 s, nearly all of it out of the
    # frame: the estimator, which reads the MoCap and the calibration, not the zoo's geometry, finds the same and
    # refuses for too little motion in view
    cfg = next(c for c in zoo.zoo_configs(58, 5000) if c.seed == 5057)
    d = zoo.generate(tmp_path / cfg.name, cfg)
    t = zoo.truth(d)
    assert t["sweep_s"] > 4.5 and t["sweep_view_s"] < 0.2
    assert zoo.sweep_seconds_in_view(zoo.config_from(t)) == t["sweep_view_s"]  # replayed from a bench row's fields
    res = _ingest(d, tmp_path / "ds")
    assert res.exit_code != 0 and "too little finger motion in view" in res.output
    from pointdata.sync import estimate as E
    from pointdata.sync import methods as M
    from tests.bench.bench_sync_zoo import run_one

    monkeypatch.setenv("ZOO_WIDENED_CHECKS", "0")  # the bench's row: both seconds; its knobs' constants put back
    monkeypatch.setenv("ZOO_NO_CENTROID_MEMO", "1")
    row = run_one(d)
    assert row["outcome"] == "refused" and (row["sweep_s"], row["sweep_view_s"]) == (t["sweep_s"], t["sweep_view_s"])
    assert E.WIDENED_CHECKS is True and M.MEMO_CENTROIDS is True
    repo = Path(__file__).resolve().parents[1]
    if (repo / ".git").exists():  # the row names the code it was made with (a clean clone: no "+")
        import subprocess

        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=repo, capture_output=True, text=True).stdout.strip()
        assert re.fullmatch(re.escape(head) + r"\+?", row["commit"]), row["commit"]
    both = []
    for c in zoo.zoo_configs(5, 5000):  # 10 s and 20 s takes
        sc = zoo._scene(c)
        both.append((zoo._sweep_seconds(sc), zoo.sweep_seconds_in_view(c)))
    assert all(v <= s + 1e-9 for s, v in both)  # never more than sweep_s
    assert sum(v == s for s, v in both) >= 2 and sum(v < s - 1 for s, v in both) >= 2  # z5002: in view; z5004: not


KEPT_ROWS = Path(__file__).resolve().parent / "bench" / "zoo_rows"


def test_the_kept_zoo_rows_give_the_figures_docs_quote():
    # tests/bench/zoo_rows: the bench's rows behind docs/sync.md's zoo figures (from the twenty-second round on), each
    # outcome recomputed from the row's estimate and its truth, not read off its "outcome" field
    from tests.bench.bench_sync_zoo import TOLERANCE_S, figures, read_rows

    quoted = json.loads((KEPT_ROWS / "figures.json").read_text())
    files = sorted(KEPT_ROWS.glob("*.jsonl.gz"))
    assert sorted(f.name for f in files) == sorted(quoted["zoos"])
    for f in files:
        rows = read_rows([f])
        assert len({r["seed"] for r in rows}) == len(rows) == 64, f.name
        for r in rows:
            est = r.get("estimate_s")
            if est is None or est != est:
                assert r["outcome"] == "refused" and r["reason"], (f.name, r["seed"])
            else:
                assert r["outcome"] == ("right" if abs(est - r["latency_s"]) <= TOLERANCE_S else "wrong"), r["seed"]
            assert re.fullmatch(r"[0-9a-f]{40}", r["commit"]), (f.name, r["seed"], r["commit"])  # clean code, named
            if r["outcome"] == "refused" or r.get("method") == "hand-connected":  # the third method was tried on it
                assert _has_third_method(r["commit"]), (f.name, r["seed"], r["commit"])
    assert figures(files) == quoted


THIRD_METHOD = "1ae6d7d06859dc0fda2c948fd645e41a69efef6a"  # the commit that made "hand-connected" the third method


@functools.cache  # a few commits name hundreds of rows
def _has_third_method(commit: str) -> bool:
    """Whether ``commit`` is THIRD_METHOD or comes after it (True outside a git checkout with the history: a user's
    copy of the files cannot tell). A row the hand or arm method estimated is the same at any commit since the
    twenty-second round (the third method is tried only after both refused); a refused row must have tried it."""
    import subprocess

    root = Path(__file__).resolve().parents[1]
    try:
        known = subprocess.run(["git", "cat-file", "-e", f"{THIRD_METHOD}^{{commit}}"], cwd=root, capture_output=True)
        if known.returncode != 0:
            return True
        res = subprocess.run(["git", "merge-base", "--is-ancestor", THIRD_METHOD, commit], cwd=root, capture_output=True)
    except OSError:
        return True
    return res.returncode == 0


def test_read_rows_takes_gzipped_and_plain_rows_the_later_replacing_the_earlier(tmp_path):
    import gzip

    from tests.bench.bench_sync_zoo import read_rows

    with gzip.open(tmp_path / "a.jsonl.gz", "wt") as f:
        f.write('{"seed": 1, "outcome": "refused"}\n{"seed": 2, "outcome": "right"}\n')
    (tmp_path / "b.json").write_text(json.dumps([{"seed": 1, "outcome": "right"}]))
    rows = read_rows([tmp_path / "a.jsonl.gz", tmp_path / "b.json"])
    assert [(r["seed"], r["outcome"]) for r in rows] == [(1, "right"), (2, "right")]
