"""The arm method's evidence (pointdata.sync.arm): its per-pair sums, checked against the sums written out pixel by
pixel, and its block-restricted pass (the windows' pass scores only the blocks they use)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pointdata.session import load_session
from pointdata.sources import open_recording
from pointdata.sync import estimate as E
from pointdata.sync.arm import DIFF_THRESHOLD, ArmGeometry, arm_pass, changed_pixels, pair_sums
from pointdata.sync.gates import ARM_MAX_CI_S
from tests.factories import make_session


def _reference_sums(changed01: np.ndarray, seg: np.ndarray, rad: float) -> np.ndarray:
    """The same sums, spelled out: the capsules drawn as the estimator draws them, then every pixel of the ROI (the
    widened capsules) counted with its prediction |capsule now - capsule before| / 255 and its 0/1 observation."""
    h, w = changed01.shape
    thick = max(1, int(round(2 * rad)))
    out = np.zeros((len(seg), 6))
    for k, s in enumerate(seg):
        x0 = int(max(0, np.floor(s[:, 0].min() - rad - 4)))
        x1 = int(min(w, np.ceil(s[:, 0].max() + rad + 4)))
        y0 = int(max(0, np.floor(s[:, 1].min() - rad - 4)))
        y1 = int(min(h, np.ceil(s[:, 1].max() + rad + 4)))
        if x1 <= x0 or y1 <= y0:
            continue
        fixed = np.round((s - (x0, y0)) * 16).astype(np.int64)
        m1, m2, roi = (np.zeros((y1 - y0, x1 - x0), np.uint8) for _ in range(3))
        for mask, (p, q), t in ((m1, fixed[:2], thick), (m2, fixed[2:], thick), (roi, fixed[:2], thick + 4),
                                (roi, fixed[2:], thick + 4)):
            cv2.line(mask, (int(p[0]), int(p[1])), (int(q[0]), int(q[1])), 255, t, cv2.LINE_AA, 4)
        sel = roi > 0
        pred = np.abs(m1.astype(float) - m2)[sel] / 255.0
        obs = changed01[y0:y1, x0:x1][sel].astype(float)
        out[k] = (pred.size, pred.sum(), obs.sum(), (pred * pred).sum(), (obs * obs).sum(), (pred * obs).sum())
    return out


def test_pair_sums_are_the_pixel_sums():
    rng = np.random.default_rng(3)
    h, w = 120, 160
    changed01 = (rng.random((h, w)) < 0.3).astype(np.uint8)
    tip = rng.uniform([-10, -10], [w + 10, h + 10], (40, 1, 2))  # some ends outside the image, clipped boxes
    seg = np.concatenate([tip, tip + rng.normal(0, 25, (40, 1, 2)), tip + rng.normal(0, 3, (40, 1, 2)),
                          tip + rng.normal(0, 25, (40, 1, 2))], axis=1)
    seg[5] = (-80, -80)  # a candidate wholly outside the image: no pixels
    seg[6, 2:] = seg[6, :2]  # no motion: the prediction is 0 everywhere
    seg[7] = seg[7, 0]  # all four ends at one point: two dots
    for rad in (1.0, 1.4, 3.4, 7.0, 20.0):
        got = pair_sums(changed01 * np.uint8(255), seg, rad)
        want = _reference_sums(changed01, seg, rad)
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-9)
        assert got[5].sum() == 0 and got[6, 1] == 0 and got[7, 1] == 0 and got[:, 0].min() >= 0
        assert (got[:, 5] > 0).sum() > 30  # the test has teeth: predicted change meets observed change


def test_changed_pixels_thresholds_the_summed_colour_difference():
    a = np.zeros((2, 3, 3), np.uint8)
    b = a.copy()
    b[0, 0] = (10, 10, DIFF_THRESHOLD - 20 + 1)  # sum threshold + 1: changed
    b[0, 1] = (10, 10, DIFF_THRESHOLD - 20)  # sum at the threshold: not changed
    b[1, 2] = (255, 255, 255)  # darker or brighter alike (|difference|), no uint8 overflow
    got = changed_pixels(a, b)
    assert got.dtype == np.uint8
    assert got.tolist() == [[255, 0, 0], [0, 0, 255]]
    assert (changed_pixels(b, a) == got).all()


def test_a_pass_over_some_blocks_scores_them_as_the_whole_pass_does(tmp_path):
    d = make_session(tmp_path, seed=2, seconds=3.0)
    s = load_session(d)
    rec = open_recording(s)
    cam, fin = rec.pose_track("camera"), rec.pose_track("finger")
    take = E._open_take(s, cam, fin, rec.frames, None, None)
    geo = ArmGeometry(s, cam, fin)
    grid = np.arange(0.0, 0.1, 0.01)
    full = arm_pass(take.frames(), geo, grid, take.block_of, take.n_blocks, take.keep)[0]
    some = np.array([1, 3])
    part = arm_pass(take.frames(), geo, grid, take.block_of, take.n_blocks, take.keep, blocks=some)[0]
    assert take.n_blocks >= 5 and full[some, :, 0].min() > 0  # pixels were scored in those blocks
    np.testing.assert_array_equal(part[some], full[some])
    rest = np.setdiff1d(np.arange(take.n_blocks), some)
    assert not part[rest].any()


def test_the_arm_method_keeps_the_capsule_whose_wide_curve_peaks_highest(monkeypatch):
    from types import SimpleNamespace

    from pointdata.sync import methods as M

    grid_n = 17
    take = SimpleNamespace(session=None, camera=None, finger=None, lo=-0.05, hi=0.5, period=0.0667, n_blocks=4,
                           frames=lambda: [], block_of=lambda t: 0, keep=lambda t: True, t0=0)

    def sums_with_peak(at: int, r_scale: float) -> np.ndarray:
        """(B, S, 6) sums whose Pearson r over the candidates peaks at index ``at``, as high as ``r_scale`` says."""
        rng = np.random.default_rng(at)
        a = np.zeros((take.n_blocks, grid_n, 6))
        for j in range(grid_n):
            obs = rng.random(400) < 0.3
            pred = np.where(obs, r_scale * (1.0 - abs(j - at) / grid_n), 0.0) + rng.random(400) * 0.1
            a[0, j] = (400, pred.sum(), obs.sum(), (pred * pred).sum(), obs.sum(), (pred * obs).sum())
        return a

    def fake_pass(frames, geo, shifts, block_of, n_blocks, keep, slope=0.0, t_ref_ns=0, blocks=None, radii_m=()):
        assert len(shifts) == grid_n
        by = {0.03: np.full((n_blocks, grid_n, 6), np.nan), 0.045: sums_with_peak(5, 0.5), 0.09: sums_with_peak(9, 2.0)}
        return np.stack([by[r] for r in radii_m])

    monkeypatch.setattr(M, "arm_pass", fake_pass)
    monkeypatch.setattr(M, "ArmGeometry", lambda *a: None)
    for radii, want, peak_at in (((0.045, 0.09), 0.09, 9), ((0.09, 0.045), 0.09, 9), ((0.045,), 0.045, 5),
                                 ((0.03, 0.045), 0.045, 5)):  # a curve with no finite r never wins
        m = M.ArmMethod(radii)
        wide = m.wide(take)
        assert m.radius_m == want and int(np.nanargmax(wide.r)) == peak_at, (radii, m.radius_m)


def _arm_candidate(peaks_s: list[float]) -> tuple:
    """A fine candidate of the arm method as :func:`pointdata.sync.estimate._fine_pass` returns it, whose score of a set
    of blocks is the sum of each block's parabola peaked at its ``peaks_s`` (the Pearson sums add over blocks)."""
    from pointdata.sync.methods import FineFit

    grid = np.arange(-0.03, 0.0301, 0.002)
    per_block = np.array([-((grid - p) / 0.01) ** 2 for p in peaks_s])
    present = np.arange(len(peaks_s))

    def score(bl=None):
        return per_block[present if bl is None else bl].sum(axis=0)

    fit = FineFit(grid, present, len(present), 100, None, None)
    r = score()
    shift, j = E.peak(grid, r)
    return fit, score, r, shift, j, present, 1.0, 0.001, None


class _Take:
    def __init__(self, motion_s: float):
        self.motion_s = motion_s

    def refuse(self, why: str):
        return E.SyncError(why)


def test_an_arm_fit_that_stands_alone_on_a_few_moves_is_refused_by_its_jackknife(monkeypatch):
    # issue 12's seventeenth round (gates.ARM_JACKKNIFE): three pieces of motion, one of which puts the peak 12 ms
    # from the others'. The jackknife (each piece's sums left out in turn) sees it; standing alone the arm is refused
    # (on 1.1 s of motion, and since the twentieth round on 12 s too), checked against a hand fit it is reported, not
    # gated
    from pointdata.sync.centroid import jackknife

    c = _arm_candidate([0.0, 0.001, 0.012])
    f = E._Fit(c[3], 1.0, 0.001, [], float("nan"))
    loo = [E.peak(c[0].grid, c[1](np.delete(c[5], i)))[0] for i in range(3)]
    assert loo[2] == pytest.approx(0.0005, abs=1e-4) and loo[0] == pytest.approx(0.0065, abs=1e-4)
    half = 1.96 * jackknife(loo)
    assert half > ARM_MAX_CI_S
    with pytest.raises(E.SyncError, match=r"no shape-free hand fit.*jackknife over 3 pieces.*here 1\.1 s"):
        E._check_arm_jackknife(_Take(1.1), c, f, "alone")
    # alone because its shift lay between the hand fit's interval and the widened one (eighteenth round): said so
    with pytest.raises(E.SyncError, match=r"outside the shape-free hand fit's 95 % interval but inside it widened "
                                          r"1\.38x, so standing alone, is not precise enough.*3 pieces"):
        E._check_arm_jackknife(_Take(1.1), c, f, "between")
    assert E._check_arm_jackknife(_Take(1.1), c, f, "checked") == pytest.approx(half)
    with pytest.raises(E.SyncError, match=r"where it stands alone, here 12\.0 s of motion"):  # every take (twentieth
        E._check_arm_jackknife(_Take(12.0), c, f, "alone")  # round)
    monkeypatch.setattr(E, "ARM_JACKKNIFE_MOTION_S", E.JACKKNIFE_MOTION_S)  # the rounds before: under 4 s only
    assert E._check_arm_jackknife(_Take(E.JACKKNIFE_MOTION_S), c, f, "alone") == pytest.approx(half)
    with pytest.raises(E.SyncError, match=r"with under 4 s of motion, here 1\.1 s of motion"):
        E._check_arm_jackknife(_Take(1.1), c, f, "alone")
    monkeypatch.setattr(E, "ARM_JACKKNIFE_MOTION_S", float("inf"))
    monkeypatch.setattr(E, "ARM_JACKKNIFE", False)  # the rounds before: reported only
    assert E._check_arm_jackknife(_Take(1.1), c, f, "alone") == pytest.approx(half)
    monkeypatch.setattr(E, "ARM_JACKKNIFE", True)
    # three pieces that agree: passes alone
    near = _arm_candidate([0.0, 0.001, 0.0005])
    assert E._check_arm_jackknife(_Take(1.1), near, f, "alone") <= ARM_MAX_CI_S
    # a piece without which the fit peaks on its grid's edge: infinite (no shift inside the grid), refused alone
    edge = _arm_candidate([0.0, 0.001, 0.2])  # the third piece's parabola dominates: without piece 0 or 1 still there
    assert E._check_arm_jackknife(_Take(1.1), edge, f, "checked") == np.inf
    with pytest.raises(E.SyncError, match=r"\+-inf ms"):
        E._check_arm_jackknife(_Take(1.1), edge, f, "alone")
    # a drift applied: not computed (the grid is the drifting model's)
    assert np.isnan(E._check_arm_jackknife(_Take(1.1), c, E._Fit(c[3], 1.0, 0.001, [], 0.0, applied=True), "alone"))
