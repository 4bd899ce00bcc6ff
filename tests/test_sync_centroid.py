"""The hand method's evidence (pointdata.sync.images.centroid_pass): the centroid of the image change in a band
along the hand's predicted line, on hand-made frames."""

from __future__ import annotations

import numpy as np
import pytest

from pointdata.sources.base import Frame
from pointdata.sync.images import _connected_to_line, centroid_pass

W, H, FX, Z = 320, 240, 300.0, 2.0  # image, focal length (px), hand depth (m): 1 cm = 1.5 px


class _StillHand:
    """A hand line that the MoCap puts at x = 100 px (vertical, y 60..180), at depth Z, the camera still."""

    width, height, fx = W, H, FX

    def homography(self, *_):
        return None

    def at(self, t_ns):
        t = np.asarray(t_ns, float)
        uv = np.empty(t.shape + (2, 2))
        uv[..., 0, :] = (100.0, 60.0)
        uv[..., 1, :] = (100.0, 180.0)
        return uv, np.full(t.shape, Z)


def _frame(i: int, bar_x: float, blob_x: float) -> Frame:
    img = np.full((H, W), 90, np.uint8)
    img[60:181, int(bar_x) - 3:int(bar_x) + 4] = 200  # the arm: a 7 px bar across the hand's line
    img[80:161, int(blob_x) - 4:int(blob_x) + 5] = 20  # something else that moves (another person's hand)
    return Frame(i, i * 33_000_000, "mono8", img.tobytes(), W, H, W)


def test_the_fine_band_keeps_out_motion_beside_the_hand():
    # the arm moves 98 -> 104 px (centroid of the change: 101 px); a blob 13 cm (19 px) to the side moves too
    frames = [_frame(0, 98, 116), _frame(1, 104, 122)]
    shifts = np.array([0.0])
    keep = lambda t: True  # noqa: E731
    _, _, wide, _ = centroid_pass(frames, _StillHand(), keep, shifts, radius_m=0.14)
    _, _, narrow, _ = centroid_pass(frames, _StillHand(), keep, shifts, radius_m=0.06)
    assert abs(narrow[0, 0] - 101.0) < 0.6  # only the arm's change: half-way between its two positions
    assert wide[0, 0] - 101.0 > 2.0  # the wider band takes the blob's change in too


def test_the_connected_change_keeps_out_motion_apart_from_the_hand_in_the_same_band():
    # the blob 16 cm (24 px) beside the hand's line: in the 0.14 m band (+-21 px) its change pulls the centroid;
    # counting only the change connected to the hand's line (drawn half the band's width, +-10.5 px) leaves the arm's
    frames = [_frame(0, 98, 120), _frame(1, 104, 126)]
    keep = lambda t: True  # noqa: E731
    _, _, plain, w_plain = centroid_pass(frames, _StillHand(), keep, np.array([0.0]), radius_m=0.14)
    _, _, conn, w_conn = centroid_pass(frames, _StillHand(), keep, np.array([0.0]), radius_m=0.14, connected=True)
    assert plain[0, 0] - 101.0 > 2.0
    assert abs(conn[0, 0] - 101.0) < 0.6
    assert 0 < w_conn[0] < w_plain[0]


def test_the_connected_change_keeps_all_of_a_part_that_touches_the_hand():
    # the filter drops parts apart from the hand's line, never pieces of a part on it: an L-shaped change that crosses
    # the line (x = 20, drawn 10 px wide) and runs 30 px away from it is kept whole, a part 15 px off is dropped
    wgt = np.zeros((60, 80))
    wgt[10:50, 18:23] = 1.0  # on the line
    wgt[45:50, 23:55] = 2.0  # the same part, running away from the line
    wgt[10:30, 35:40] = 3.0  # apart from it
    seg = np.array([[[20.0, 5.0], [20.0, 55.0]]])
    out = _connected_to_line(wgt, seg, np.array([10.0]))
    assert np.array_equal(out[:, :35], wgt[:, :35]) and np.array_equal(out[45:50], wgt[45:50])
    assert not out[10:30, 35:40].any()


def _wide_bar_frame(i: int, bar_x: int) -> Frame:
    img = np.full((H, W), 200, np.uint8)
    img[:, 101:] = 120  # the background is brighter left of x = 101 than right of it
    img[60:181, bar_x - 10:bar_x + 11] = 20  # a dark arm 21 px wide (14 cm) across the hand's line
    return Frame(i, i * 33_000_000, "mono8", img.tobytes(), W, H, W)


def test_the_split_centroid_weighs_both_edges_of_a_wide_arm_alike():
    # the arm moves 98 -> 104 px: its trailing edge uncovers the bright background (change 180), its leading edge
    # covers the darker one (change 100). The change's centroid leans to the trailing edge; the mean of the
    # brightening and the darkening change's centroids lies half-way between the two positions.
    frames = [_wide_bar_frame(0, 98), _wide_bar_frame(1, 104)]
    keep = lambda t: True  # noqa: E731
    _, _, plain, _ = centroid_pass(frames, _StillHand(), keep, np.array([0.0]), radius_m=0.14)
    _, _, split, _ = centroid_pass(frames, _StillHand(), keep, np.array([0.0]), radius_m=0.14, split=True)
    assert abs(split[0, 0] - 101.0) < 0.6
    assert 101.0 - plain[0, 0] > 2.0


class _SweepingHand:
    """A vertical hand line (y 60..180) sweeping x = 160 + 60 sin(2 pi t / 1 s) at depth Z, the camera still."""

    width, height, fx = W, H, FX

    def homography(self, *_):
        return None

    def at(self, t_ns):
        t = np.asarray(t_ns, float) / 1e9
        x = 160.0 + 60.0 * np.sin(2 * np.pi * t)
        uv = np.empty(t.shape + (2, 2))
        uv[..., 0, 0], uv[..., 1, 0] = x, x
        uv[..., 0, 1], uv[..., 1, 1] = 60.0, 180.0
        return uv, np.full(t.shape, Z)


def _pulled_fit(with_other: bool):
    """10 s at 30 fps, the change's centroid where the hand was at mid-exposure for the true shift of 80 ms (0.5 px
    noise); ``with_other``: in 1 of 6 frame pairs with fast motion another moving thing in the band pulls it 20 px
    ahead of the hand (a second person's change next to the arm's). The fit's first trim at a reference shift 15 ms
    off, 0.5 s blocks. Returns (fit, true shift, the pulled pairs)."""
    from pointdata.sync.centroid import CentroidFit

    hand, truth, rng = _SweepingHand(), 0.080, np.random.default_rng(0)
    tc = np.arange(1, 300) * 33_333_333
    tp = tc - 33_333_333
    tm = 0.5 * (tp + tc)
    x = hand.at(tm - truth * 1e9)[0][:, 0, 0]
    vel = np.cos(2 * np.pi * (tm / 1e9 - truth))
    other = (np.abs(vel) > 0.7) & (np.arange(len(tc)) % 6 == 0) & with_other
    cen = np.column_stack([x + rng.normal(0, 0.5, len(tc)) + 20.0 * np.sign(vel) * other, np.full(len(tc), 120.0)])
    return CentroidFit(hand, tp, tc, cen, np.ones(len(tc)), 0, truth + 0.015, 20), truth, other


PULLED_GRID = np.arange(0.040, 0.1205, 0.001)  # candidate shifts around the true 80 ms


def _least_squares(fit) -> float:
    """The fit's least-squares shift over PULLED_GRID (as the fine pass finds it)."""
    from pointdata.sync.centroid import centroid_score
    from pointdata.sync.correlation import peak

    return peak(PULLED_GRID, centroid_score(fit.sums(PULLED_GRID)))[0]


def test_the_second_trim_drops_change_that_is_not_the_arms():
    # issue 12's eighth round (z5001, z5029, z6060): the first trim (at a reference shift 15 ms off) must allow for the
    # motion across the line and keeps the pulled frame pairs; the fit is pulled off. Trimmed again at the fitted shift
    # at 4 MADs (what gates.RETRIM_MADS = 4 does in the fine pass; not the default) the fit is back at the truth.
    fit, truth, other = _pulled_fit(with_other=True)
    assert fit.use[other].mean() > 0.8  # the first trim keeps most of them
    first = _least_squares(fit)
    assert abs(first - truth) > 0.003
    fit.retrim(first, 4.0)
    assert not fit.use[other].any() and fit.use[~other].mean() > 0.9
    assert abs(_least_squares(fit) - truth) <= 0.001


def test_the_biweight_fit_is_not_carried_by_a_few_frame_pairs():
    # issue 12's ninth round (z5001, z5029, z6060): least squares is pulled by the few frame pairs with change that is
    # not the arm's; the same frames under Tukey's biweight are not, so the two shifts part (the robustness gate)
    fit, truth, _ = _pulled_fit(with_other=True)
    ls = _least_squares(fit)
    rob, j = fit.robust_shift(PULLED_GRID, ls)
    assert abs(ls - truth) > 0.003 and 0 < j < len(PULLED_GRID) - 1
    assert abs(rob - truth) <= 0.001
    assert abs(rob - ls) > 0.003  # what gates.ROBUST_AGREE_S refuses
    clean, _, _ = _pulled_fit(with_other=False)  # nothing else moves: the two agree to a fraction of a millisecond
    ls = _least_squares(clean)
    rob, _ = clean.robust_shift(PULLED_GRID, ls)
    assert abs(ls - truth) <= 0.001 and abs(rob - ls) <= 0.0005


def _offset_fit(both_ways: bool):
    """10 s at 30 fps of the sweeping hand, the change's centroid 3 px beside the hand's line (an arm not centred on
    the finger axis) at the true shift of 80 ms (0.5 px noise); ``both_ways``: every frame pair, else only those where
    the hand moves to the right (the other half weigh nothing). Returns (fit, true shift)."""
    from pointdata.sync.centroid import CentroidFit

    hand, truth, rng = _SweepingHand(), 0.080, np.random.default_rng(1)
    tc = np.arange(1, 300) * 33_333_333
    tp = tc - 33_333_333
    tm = 0.5 * (tp + tc)
    x = hand.at(tm - truth * 1e9)[0][:, 0, 0]
    # the line's normal (the tip - back point axis, here -y, turned left) is +x: 3 px to the left is d = -3
    cen = np.column_stack([x - 3.0 + rng.normal(0, 0.5, len(tc)), np.full(len(tc), 120.0)])
    right = np.cos(2 * np.pi * (tm / 1e9 - truth)) > 0
    wts = np.ones(len(tc)) if both_ways else right.astype(float)
    return CentroidFit(hand, tp, tc, cen, wts, 0, truth, 20), truth


def test_the_offset_free_shift_parts_from_the_fit_when_the_hand_crosses_its_line_one_way():
    # issue 12's tenth round (z7010): the offset b and the shift are fitted together. With the hand crossing its line
    # both ways they are apart: b = 0 moves the shift by a fraction of a millisecond. With one way only they trade:
    # b = 0 moves it by about b x mean(v) / mean(v^2) (3 px x 4 / (pi x 377 px/s) = 10 ms), which is how much an
    # offset that is not one constant can move it (what gates.OFFSET_AGREE_S refuses)
    for both_ways, apart in ((True, False), (False, True)):
        fit, truth = _offset_fit(both_ways)
        free, j0, ls, b, j = fit.offset_free_shift(PULLED_GRID)
        assert abs(ls - truth) <= 0.001 and abs(ls - _least_squares(fit)) <= 1e-9  # the fit's own peak, right
        assert b == pytest.approx(-3.0, abs=0.2) and 0 < j0 < len(PULLED_GRID) - 1 and PULLED_GRID[j] == pytest.approx(ls, abs=0.001)
        assert (abs(free - ls) > 0.007) if apart else (abs(free - ls) <= 0.0005), (both_ways, free, ls)


def test_the_jackknife_is_the_fit_made_again_without_each_block():
    # issue 12's fifteenth round (gates.JACKKNIFE_MOTION_S): CentroidFit.loo_shifts leaves each 0.5 s block out of the fit,
    # offset and shift fitted again, as a fit of the other blocks' frames alone finds them; jackknife() combines them
    # as sqrt((K - 1) / K * sum((s_k - mean)^2))
    from pointdata.sync.centroid import CentroidFit, jackknife

    fit, truth = _offset_fit(True)
    blocks = np.arange(20)
    loo = fit.loo_shifts(PULLED_GRID, blocks)
    for k in (0, 7, 19):
        alone = CentroidFit(fit.hand, fit.tp, fit.tc, fit.cen, np.ones(len(fit.tc)), 0, None, 20)
        alone.use = fit.use & (fit.block != k)  # the same frames, block k's left out
        assert loo[k] == pytest.approx(_least_squares(alone), abs=1e-9)
    assert fit.jackknife_se(PULLED_GRID, blocks) == pytest.approx(np.sqrt(19 / 20 * np.sum((loo - loo.mean()) ** 2)))
    # 20 blocks of sweeps both ways, one offset over the take: the jackknife and the fit's own standard error agree
    se = fit.standard_error(_least_squares(fit), blocks)
    assert 0.5 < fit.jackknife_se(PULLED_GRID, blocks) / se < 2.0
    assert jackknife(np.array([0.08])) == np.inf and jackknife(np.array([0.08, np.nan, 0.081])) == np.inf


def test_a_combinations_jackknife_leaves_each_block_out_of_both_fits():
    # issue 12's fifteenth round: a combination of two fits (combine_bands' parts, with its weights) is left out block
    # by block in both fits, the two shifts combined with the combination's weights (estimate._jackknife_half)
    from dataclasses import replace

    from pointdata.sync.centroid import CentroidFit, jackknife
    from pointdata.sync.estimate import _Fit, _jackknife_half
    from pointdata.sync.methods import FineFit

    a, truth = _offset_fit(True)
    cen = a.cen + np.column_stack([np.random.default_rng(5).normal(0, 0.5, len(a.tc)), np.zeros(len(a.tc))])
    b = CentroidFit(a.hand, a.tp, a.tc, cen, np.ones(len(a.tc)), 0, truth, 20)  # other noise: another band's fit
    fa, fb = (FineFit(PULLED_GRID, c.block, 20, int(c.use.sum()), None, None, cfit=c) for c in (a, b))
    blocks = np.arange(20)
    f = _Fit(truth, 1.0, 0.002, [], float("nan"))
    combo = replace(fa, parts=((fa, 0.7), (fb, 0.3)))
    loo = 0.7 * a.loo_shifts(PULLED_GRID, blocks) + 0.3 * b.loo_shifts(PULLED_GRID, blocks)
    assert np.isfinite(loo).all()
    assert _jackknife_half(combo, f, blocks) == pytest.approx(1.96 * jackknife(loo))
    assert _jackknife_half(fa, f, blocks) == pytest.approx(1.96 * a.jackknife_se(PULLED_GRID, blocks))
    assert _jackknife_half(combo, f, blocks) != pytest.approx(_jackknife_half(fa, f, blocks), rel=1e-3)
