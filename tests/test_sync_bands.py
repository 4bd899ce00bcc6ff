"""The hand method's combinations of two fits (pointdata.sync.estimate.combine_bands: two bands; the split centroid
with the ordinary one in pointdata.sync.estimate._fine_pass_at; the fine pass drawn again around its own shift, _fine_pass), and the arm method's cross-check against the hand fit
(_check_shape_free), the precision gate's share of draws at the peak (_check_constant), and the method line of
``--sync-report``, on hand-made fits: per-block sums
of the distances across the hand's line, d = b + v * (s - s0) + noise, as pointdata.sync.centroid keeps them."""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from pointdata.errors import SyncError
from pointdata.sync.centroid import centroid_score
from pointdata.sync.correlation import peak
from pointdata.sync.estimate import _check_constant, _check_shape_free, _Fit, _fine_pass, _fine_pass_at, combine_bands
from pointdata.sync.gates import COMBINED_MAX_CI_S, MAX_CI_S
from pointdata.sync.methods import FineFit

GRID = np.arange(0.040, 0.1205, 0.001)
N_BLOCKS, PER_BLOCK = 20, 15
V = 300.0 * np.sin(np.linspace(0, 12 * np.pi, N_BLOCKS * PER_BLOCK))  # the hand's speed across its line, px/s, both ways


def _candidate(s0: float, noise: np.ndarray, v: np.ndarray, ci: float, band_m: float, stable: float = 1.0,
               grid: np.ndarray = GRID) -> tuple:
    """A fine candidate as fine_candidate returns it: the fit, its score, curve, peak, blocks, agreement, half-width."""
    d = 2.0 + v[:, None] * (grid[None, :] - s0) + noise[:, None]  # (frames, candidates) px
    blk = np.repeat(np.arange(N_BLOCKS), PER_BLOCK)
    sums = np.zeros((N_BLOCKS, len(grid), 3))
    np.add.at(sums, blk, np.stack([np.ones_like(d), d, d * d], axis=-1))
    score = lambda bl=None: centroid_score(sums, bl)  # noqa: E731
    r = score()
    shift, j = peak(grid, r)
    fit = FineFit(grid, blk, N_BLOCKS, len(blk), None, None, band_m=band_m)
    return fit, score, r, shift, j, np.arange(N_BLOCKS), stable, ci, None


def _pair(s_narrow: float, s_wide: float, ci_narrow=0.003, ci_wide=0.006, stable=1.0):
    rng = np.random.default_rng(5)
    n = N_BLOCKS * PER_BLOCK
    v = V
    common = np.repeat(rng.normal(0, 0.8, N_BLOCKS), PER_BLOCK)  # what both bands see, going together in a block
    a = _candidate(s_narrow, common + rng.normal(0, 0.3, n), v, ci_narrow, 0.07, stable)
    b = _candidate(s_wide, common + rng.normal(0, 0.6, n), v, ci_wide, 0.14)
    return a, b


def test_agreeing_bands_are_combined_within_both_and_reported():
    a, b = _pair(0.0800, 0.0805)
    c = combine_bands(a, b)
    assert c is not None
    lo, hi = sorted((a[3], b[3]))
    assert lo - 1e-9 <= c[3] <= hi + 1e-9  # a convex combination: never outside the two fits
    assert c[7] <= max(a[7], b[7])  # no less precise than the less precise fit
    assert c[0].band_m == 0.07 and c[0].combined_band_m == 0.14  # the narrow fit weighs more here
    assert abs(c[3] - 0.080) < 0.001


def test_bands_that_disagree_are_not_combined():
    a, b = _pair(0.0800, 0.0880)  # one band biased by 8 ms (clutter let in): half-widths 3 and 6 ms do not see it
    assert combine_bands(a, b) is None


def test_a_band_whose_draws_jump_is_not_combined():
    a, b = _pair(0.0800, 0.0805, stable=0.5)
    assert combine_bands(a, b) is None


class _Take:
    """What pointdata.sync.estimate._fine_pass_at reads of a take: the blocks with motion, its seconds of informative
    motion (over gates.JACKKNIFE_MOTION_S: the jackknife gate is not what these tests look at), and the refusal."""

    motion_s = 10.0

    def motion_blocks(self):
        return np.arange(N_BLOCKS)

    def refuse(self, why):
        raise AssertionError(why)


def _fit(s0: float, noise: np.ndarray, v: np.ndarray, ci: float, band_m: float, grid: np.ndarray = GRID) -> FineFit:
    """A hand-made fine fit as CentroidMethod.fine gives it: its sums per block, and a fixed 95 % half-width."""
    c = _candidate(s0, noise, v, ci, band_m, grid=grid)
    return FineFit(grid, c[0].blocks, N_BLOCKS, len(c[0].blocks), lambda g, slope=0.0: c[1],
                   lambda at, blocks, slope, dev: ci, band_m=band_m)


class _Hand:
    """A hand method whose ordinary fits in both bands are imprecise (6 ms) and whose split-centroid fit in the 0.14 m
    band is precise (2.5 ms), at ``split_s``."""

    name = "centroid"

    def __init__(self, split_s: float):
        rng = np.random.default_rng(7)
        n = N_BLOCKS * PER_BLOCK
        v = V
        common = np.repeat(rng.normal(0, 0.8, N_BLOCKS), PER_BLOCK)
        self.f14 = _fit(0.0800, common + rng.normal(0, 1.5, n), v, 0.006, 0.14)
        self.f07 = _fit(0.0802, common + rng.normal(0, 1.5, n), v, 0.006, 0.07)
        self.s14 = replace(_fit(split_s, common + rng.normal(0, 0.3, n), v, 0.0025, 0.14), split=True)

    def fines(self, take, s1):
        return [self.f14]

    def check_band(self, take, s1):
        return self.f07

    def split_check(self, take, s1, radius_m):
        return self.s14 if radius_m == 0.14 else self.f07


def test_a_split_centroid_that_agrees_makes_an_imprecise_fit_precise():
    c = _fine_pass_at(_Take(), _Hand(0.0803), 0.08)
    assert c[0].combined_split and c[7] <= COMBINED_MAX_CI_S
    assert abs(c[3] - 0.0803) < 0.001


def test_a_split_centroid_that_disagrees_is_not_used():
    c = _fine_pass_at(_Take(), _Hand(0.0880), 0.08)  # 8 ms from the ordinary fits: a bias, not a gain in precision
    assert not c[0].combined_split and c[7] > MAX_CI_S  # the 0.14 m fit, which the precision gate then refuses


class _PreciseHand(_Hand):
    """As :class:`_Hand`, but its 0.14 m fit passes the precision gate on its own (3 ms)."""

    def __init__(self, split_s: float):
        super().__init__(split_s)
        self.f14 = replace(self.f14, half_width=lambda at, blocks, slope, dev: 0.003)


@pytest.mark.parametrize("split_first", [True, False])
def test_a_fit_that_fails_its_jackknife_goes_on_to_the_combinations(monkeypatch, split_first):
    # issue 12's fifteenth round: on a take with under gates.JACKKNIFE_MOTION_S of motion a fit precise by its own
    # half-width but not with each piece left out in turn is treated as a fit refused for precision; the combinations
    # follow in gates.SPLIT_FIRST's order (True, the default: the split centroid's first; False: the two bands' first)
    from pointdata.sync import estimate

    monkeypatch.setattr(estimate, "SPLIT_FIRST", split_first)
    hand, take = _PreciseHand(0.0803), _Take()
    take.motion_s = 2.0
    # CentroidMethod's 3 ms fit, as the precision gate sees it: passes, and without the jackknife it is kept
    monkeypatch.setattr(estimate, "_jackknife_ok", lambda take, c: True)
    kept = _fine_pass_at(take, hand, 0.08)
    assert kept[0] is hand.f14 and not kept[0].parts

    def is_split(c):
        return any(p.split for p, _ in c[0].parts)

    # the single fits fail their jackknife, the combinations pass theirs: the first combination of the order is kept
    seen = []
    monkeypatch.setattr(estimate, "_jackknife_ok", lambda take, c: seen.append(c[0]) or bool(c[0].parts))
    c = _fine_pass_at(take, hand, 0.08)
    assert seen[0] is hand.f14  # the kept fit was judged first
    assert c[0].parts and c[7] <= COMBINED_MAX_CI_S and is_split(c) == split_first
    assert c[0].combined_split == split_first and (split_first or c[0].combined_band_m in (0.07, 0.14))
    # the first kind fails its jackknife too: the other is kept
    monkeypatch.setattr(estimate, "_jackknife_ok", lambda take, c: bool(c[0].parts) and is_split(c) != split_first)
    c = _fine_pass_at(take, hand, 0.08)
    assert c[0].parts and c[7] <= COMBINED_MAX_CI_S and c[0].combined_split != split_first
    if c[0].combined_split:
        assert abs(c[3] - 0.0803) < 0.001
    # nothing passes its jackknife: the most precise single fit comes back, for the gates to refuse
    monkeypatch.setattr(estimate, "_jackknife_ok", lambda take, c: False)
    assert _fine_pass_at(take, hand, 0.08)[0] is hand.f14


class _BandsHand(_Hand):
    """As :class:`_Hand`, but its 0.07 m fit is precise (3 ms), so the two bands' combination passes; its split
    centroid's fit in the 0.14 m band is precise too (2.5 ms) and reads other evidence than the bands do."""

    def __init__(self, split_s: float):
        super().__init__(split_s)
        self.f07 = _fit(0.0806, np.random.default_rng(11).normal(0, 0.5, len(V)), V, 0.003, 0.07)


def test_the_split_centroids_combination_comes_before_the_bands(monkeypatch):
    from pointdata.sync import estimate

    hand = _BandsHand(0.0803)
    monkeypatch.setattr(estimate, "SPLIT_FIRST", False)
    c = _fine_pass_at(_Take(), hand, 0.08)  # the rounds before the sixteenth: the two bands' combination first
    assert c[0].parts and not c[0].combined_split and c[0].combined_band_m in (0.07, 0.14)
    monkeypatch.setattr(estimate, "SPLIT_FIRST", True)  # the default
    c = _fine_pass_at(_Take(), hand, 0.08)  # the split centroid's, which reads other evidence, first
    assert c[0].combined_split and c[7] <= COMBINED_MAX_CI_S and abs(c[3] - 0.0803) < 0.001
    # a split centroid that disagrees is not used: the bands' combination follows, as before
    c = _fine_pass_at(_Take(), _BandsHand(0.0880), 0.08)
    assert c[0].parts and not c[0].combined_split


def test_without_the_bands_combination_only_the_split_centroids_are_tried(monkeypatch):
    # gates.BAND_CHECK = False (issue 12's sixteenth round, tried, not the default): the two bands are not combined,
    # and the 0.07 m fit is still made for the split centroid's combination in that band
    from pointdata.sync import estimate

    made = []
    plain = estimate.combine_bands
    monkeypatch.setattr(estimate, "combine_bands", lambda a, b, **kw: made.append((a[0], b[0])) or plain(a, b, **kw))
    monkeypatch.setattr(estimate, "BAND_CHECK", False)
    hand = _BandsHand(0.0880)  # the split centroid disagrees (8 ms): with the bands, their combination would be kept
    hand.split_check = lambda take, s1, radius_m: hand.s14  # ... in both bands
    c = _fine_pass_at(_Take(), hand, 0.08)
    assert not c[0].parts and c[0] is hand.f14  # nothing combined: the 0.14 m fit, for the gates to refuse
    assert all(a.split for a, _ in made)  # only split centroid's combinations were made, in both bands
    assert {b.band_m for _, b in made} == {0.14, 0.07}


class _ArmTake:
    """What pointdata.sync.estimate._check_shape_free reads of a take: the hand method's refused fit, and the refusal."""

    def __init__(self, hand_fit, inside: bool = True, biased: str = ""):
        self.hand_fit, self.hand_inside, self.hand_biased = hand_fit, inside, biased

    def refuse(self, why):
        return SyncError(why)


def _hand(shift: float, ci: float, stable: float = 0.95):
    return _Fit(shift, stable, ci, [], float("nan"))


def test_an_arm_estimate_outside_the_hand_fits_interval_is_refused():
    arm = _hand(0.0930, 0.0027)  # the arm method: 15 ms off, +-2.7 ms (z3060: a sleeve that matches the background)
    with pytest.raises(SyncError, match=r"outside the 95 % interval.*nor inside it widened 1\.38x \(\+- 9\.7 ms\)"):
        _check_shape_free(_ArmTake(_hand(0.0790, 0.0070)), arm)  # the hand fit, refused for precision: +-7 ms
    assert _check_shape_free(_ArmTake(_hand(0.0890, 0.0070)), arm) == "checked"  # inside its interval: its precision stands
    # no shape-free evidence either way (it stands alone): the hand fit's draws disagree, its peak is on its grid's
    # edge, or no hand fit
    assert _check_shape_free(_ArmTake(_hand(0.0790, 0.0070, stable=0.5)), arm) == "alone"
    assert _check_shape_free(_ArmTake(_hand(0.0790, 0.0070), inside=False), arm) == "alone"
    assert _check_shape_free(_ArmTake(None), arm) == "alone"
    # the hand fit refused as biased by the biweight or the offset gate: no reference either (tenth round; z7010's
    # arm estimate is right, its hand fit 10.3 ms off)
    assert _check_shape_free(_ArmTake(_hand(0.0790, 0.0070), biased="offset"), arm) == "alone"
    assert _check_shape_free(_ArmTake(_hand(0.0790, 0.0070), biased="biweight"), arm) == "alone"


def test_an_arm_estimate_between_the_hand_fits_interval_and_its_calibration_stands_alone():
    # issue 12's eighteenth round: the refused hand fits' 95 % intervals held their truth 88 % of the time on the zoos
    # (95 % at 1.38x); z25057's arm estimate, 0.1 ms off, lay 3.1 ms from its hand fit's +-2.8 ms and was refused
    arm = _hand(0.0930, 0.0015)
    take = _ArmTake(_hand(0.0850, 0.0070))  # 8 ms away: outside +-7 ms, inside +-9.66 ms
    assert _check_shape_free(take, arm) == "between"  # alone: the arm's jackknife judges it
    with pytest.raises(SyncError, match=r"combined with the hand fit's\) lies outside the 95 % interval 85\.0 \+- 7\.0 ms.*"
                                        r"agree \(95%\): the arm"):
        _check_shape_free(take, arm, combined=True)  # hand+arm weighs the hand fit by its own half-width
    take = _ArmTake(_hand(0.0900, 0.0070))  # hand+arm inside the own interval: checked, and not between the two
    assert _check_shape_free(take, arm, combined=True) == "checked" and _check_shape_free(take, arm) == "checked"
    take = _ArmTake(_hand(0.0810, 0.0070))  # 12 ms away: beyond the widened interval too
    with pytest.raises(SyncError, match="nor inside it widened"):
        _check_shape_free(take, arm)


class _GateTake(_ArmTake):
    """What pointdata.sync.estimate._check_constant reads of a take: its refusal and whether the drift is estimated."""

    def __init__(self):
        super().__init__(None)
        self.session = SimpleNamespace(sync=SimpleNamespace(drift_auto=False))


@pytest.mark.parametrize("method", ["centroid", "arm"])
def test_a_precise_estimate_needs_95_percent_of_its_draws_at_the_peak(method):
    # issue 12's seventh round: z4009 was 8.0 ms off with +-4.66 ms and 88 % of the draws at its peak (the agreement
    # gate asks 75 %); the half-width describes those 88 %, so it is not a 95 % interval of the take's shift
    _check_constant(_GateTake(), method, _hand(0.080, 0.0030, stable=0.96), 3)
    with pytest.raises(SyncError, match="only at the peak where 88% of the bootstrap draws stay.*needs 95%"):
        _check_constant(_GateTake(), method, _hand(0.080, 0.0030, stable=0.88), 3)
    with pytest.raises(SyncError, match="not stable over the take"):  # under 75 %: the agreement gate, as before
        _check_constant(_GateTake(), method, _hand(0.080, 0.0030, stable=0.60), 3)


def test_the_sync_report_names_the_method_and_its_check():
    from pointdata.ingest.report import _method_line

    nan = float("nan")
    assert "hand (shape-free), 0.14 m band" in _method_line(dict(method="hand", band_m=0.14, combined_band_m=nan))
    assert "combined with the 0.07 m band" in _method_line(dict(method="hand", band_m=0.14, combined_band_m=0.07))
    assert "split centroid" in _method_line(dict(method="hand", band_m=0.14, combined_band_m=nan, combined_split=True))
    line = _method_line(dict(method="arm", hand_shift_s=0.0790, hand_ci_s=0.0070, hand_stable=0.9))
    assert "79.00 +- 7.00 ms, 90% of its draws agree" in line
    assert "no shape-free hand fit" in _method_line(dict(method="arm", hand_shift_s=nan, hand_ci_s=nan))
    alone = dict(method="arm", hand_shift_s=nan, hand_ci_s=nan, jackknife_ci_s=0.0031, arm_alone=True, motion_s=1.1)
    line = _method_line(alone)
    assert "no shape-free hand fit" in line and "left out in turn: +- 3.10 ms" in line and ": required" in line
    assert "reported;" in _method_line(dict(alone, motion_s=6.0))  # 4 s of motion or more: not gated
    checked = _method_line(dict(alone, hand_shift_s=0.079, hand_ci_s=0.007, hand_stable=0.9, arm_alone=False))
    assert "79.00 +- 7.00 ms" in checked and "reported;" in checked and "widened 1.38x, when they do" in checked
    between = _method_line(dict(alone, hand_shift_s=0.079, hand_ci_s=0.007, hand_stable=0.9, arm_outside_hand=True))
    assert "outside that interval but inside it widened 1.38x (+- 9.66 ms" in between and "stands alone" in between
    assert ": required" in between  # alone on 1.1 s of motion: its jackknife is gated
    assert "left out" not in _method_line(dict(alone, jackknife_ci_s=nan))  # a drift applied: none


def test_an_estimate_that_the_biweight_fit_does_not_share_is_refused():
    # issue 12's ninth round: the gate refits the kept fit's frames under Tukey's biweight and refuses beyond 3 ms
    # from that fit's own least-squares peak (a combination's shift also rests on the other fit's frames)
    from pointdata.sync.estimate import _check_robust
    from pointdata.sync.gates import ROBUST_AGREE_S

    class _Robust:
        def __init__(self, s, j=None):
            self.s, self.j, self.calls = s, j, []

        def robust_shift(self, grid, at, slope=0.0):
            self.calls.append((grid, at, slope))
            return self.s, int(np.argmin(np.abs(grid - self.s))) if self.j is None else self.j

    curve = -np.abs(GRID - 0.0790)  # the kept fit's own least-squares curve: its peak at 79.0 ms
    rob = _Robust(0.0815)
    fit = FineFit(GRID, None, N_BLOCKS, 0, None, None, cfit=rob, band_m=0.14)
    combined = _hand(0.0800, 0.003)  # the estimate: a combination with another fit, 1 ms from this fit's peak
    assert _check_robust(_GateTake(), fit, curve, combined) == pytest.approx(0.0815)
    grid, at, slope = rob.calls[-1]
    assert at == pytest.approx(0.0790) and slope == 0.0 and grid is GRID  # this fit's frames, its own shift
    far = replace(fit, cfit=_Robust(0.0790 + ROBUST_AGREE_S + 0.0005))  # 3.5 ms from 79.0 (2.5 ms from 80.0)
    with pytest.raises(SyncError, match="rests on a few frame pairs.*least-squares shift is 79.0 ms.*Tukey's "
                                        "biweight.* 82.5 ms"):
        _check_robust(take := _GateTake(), far, curve, combined)
    assert take.hand_biased == "biweight"  # then no reference for the arm method (tenth round)
    with pytest.raises(SyncError, match="the edge of its 80 ms grid"):  # the biweight's optimum beyond the fine grid
        _check_robust(_GateTake(), replace(fit, cfit=_Robust(GRID[0])), curve, combined)
    with pytest.raises(SyncError, match="biweight\\) no shift"):  # no frame pair seen at any candidate
        _check_robust(_GateTake(), replace(fit, cfit=_Robust(float("nan"), -1)), curve, combined)
    # a drift applied: the drifting model's shift at the take's start, the slope, and the grid moved around it
    drifting = replace(_hand(0.1100, 0.003), drift_ppm=400.0, applied=True)
    rob = _Robust(0.1110)
    assert _check_robust(_GateTake(), replace(fit, cfit=rob), curve, drifting) == pytest.approx(0.1110)
    grid, at, slope = rob.calls[-1]
    assert at == pytest.approx(0.1100) and slope == pytest.approx(400e-6)
    assert grid[0] == pytest.approx(0.0700) and grid[-1] == pytest.approx(0.1500)
    line = __import__("pointdata.ingest.report", fromlist=["_method_line"])._method_line(
        dict(method="hand", band_m=0.14, combined_band_m=float("nan"), robust_shift_s=0.0815))
    assert "Tukey's biweight: 81.50 ms (must lie within 3 ms)" in line


def test_an_estimate_that_rests_on_the_arms_offset_is_refused():
    # issue 12's tenth round (z7010): the gate refits the kept fit's frames with the offset from the line taken as 0
    # and refuses beyond 5 ms from that fit's own least-squares shift (both from one set of sums), marking the hand fit
    # biased (then no reference for the arm method)
    from pointdata.sync.estimate import _check_offset
    from pointdata.sync.gates import OFFSET_AGREE_S

    class _Offset:
        def __init__(self, free, ls=0.0790, b=2.2, j0=None, j=None):
            self.free, self.ls, self.b, self.j0, self.j, self.calls = free, ls, b, j0, j, []

        def offset_free_shift(self, grid, slope=0.0):
            self.calls.append((grid, slope))
            at = lambda x, k: int(np.argmin(np.abs(grid - x))) if k is None else k  # noqa: E731
            return self.free, at(self.free, self.j0), self.ls, self.b, at(self.ls, self.j)

    off = _Offset(0.0830)
    fit = FineFit(GRID, None, N_BLOCKS, 0, None, None, cfit=off, band_m=0.14)
    combined = _hand(0.0800, 0.003)
    take = _GateTake()
    assert _check_offset(take, fit, combined) == (pytest.approx(0.0830), pytest.approx(2.2))
    assert take.hand_biased == ""
    grid, slope = off.calls[-1]
    assert slope == 0.0 and grid is GRID
    assert _check_offset(take, replace(fit, cfit=_Offset(0.0790, b=-0.01)), combined)[1] == pytest.approx(-0.01)  # kept
    far = replace(fit, cfit=_Offset(0.0790 + OFFSET_AGREE_S + 0.0005))  # 5.5 ms from this fit's 79.0 ms
    with pytest.raises(SyncError, match=r"rests on the arm's offset from the finger axis \(\+2.2 px.*taken as 0 the "
                                        r"same frames put the shift at 84.5 ms, need within 5 ms of 79.0 ms"):
        _check_offset(take, far, combined)
    assert take.hand_biased == "offset"
    with pytest.raises(SyncError, match="on the edge of its 80 ms grid"):
        _check_offset(_GateTake(), replace(fit, cfit=_Offset(GRID[-1])), combined)
    with pytest.raises(SyncError, match="its frames give no shift over the 80 ms grid"):
        _check_offset(_GateTake(), replace(fit, cfit=_Offset(float("nan"), float("nan"), float("nan"), -1, -1)),
                      combined)
    drifting = replace(_hand(0.1100, 0.003), drift_ppm=400.0, applied=True)
    off = _Offset(0.1110, ls=0.1100)
    _check_offset(_GateTake(), replace(fit, cfit=off), drifting)
    grid, slope = off.calls[-1]
    assert slope == pytest.approx(400e-6) and grid[0] == pytest.approx(0.0700) and grid[-1] == pytest.approx(0.1500)
    with pytest.raises(SyncError, match="with its drift its frames' least-squares shift lies on the edge"):
        _check_offset(_GateTake(), replace(fit, cfit=_Offset(0.1110, ls=0.0700, j=0)), drifting)
    report = __import__("pointdata.ingest.report", fromlist=["_method_line"])
    line = report._method_line(dict(method="hand", band_m=0.14, combined_band_m=float("nan"),
                                    offset_free_shift_s=0.0830, offset_px=2.2))
    assert "with the arm's offset from the finger axis (+2.2 px) taken as 0: 83.00 ms (must lie within 5 ms)" in line
    line = report._method_line(dict(method="hand", band_m=0.14, offset_free_shift_s=0.0790, offset_px=-0.01))
    assert "offset from the finger axis (+0.0 px) taken as 0: 79.00 ms" in line  # rounded for the report only
    line = report._method_line(dict(method="arm", hand_shift_s=0.0807, hand_ci_s=0.0034, hand_stable=1.0,
                                    hand_biased="offset"))
    assert "hand fit of the take (80.70 ms) was refused as biased by the offset gate, so it was not checked" in line


def test_motion_counts_where_the_hand_is_in_view_though_the_fingertip_is_not():
    # issue 12's tenth round ("seconds of arm motion"): a fingertip 20 px beyond the right edge of a 320 px image
    # sweeping up and down while its back point is in view: the motion counts; with the whole hand out of view it
    # does not (z9061: 0.0 s counted with the fingertip only, the arm in view)
    from pointdata.sync.estimate import _informative_motion

    class _Hand:
        width, height, fx = 320, 240, 300.0

        def __init__(self, tip_x, back_x):
            self.tip_x, self.back_x = tip_x, back_x

        def at(self, t_ns):
            t = np.asarray(t_ns, float) / 1e9
            uv = np.empty(t.shape + (2, 2))
            y = 120.0 + 80.0 * np.sin(2 * np.pi * t)  # 0.5 m/s at 2 m: about 1.7 rad/s in the image
            uv[..., 0, 0], uv[..., 0, 1] = self.tip_x, y
            uv[..., 1, 0], uv[..., 1, 1] = self.back_x, y
            return uv, np.full(t.shape, 2.0)

    stamps = (np.arange(300) * 33_333_333).astype(np.int64)  # 10 s at 30 fps
    _, seen = _informative_motion(_Hand(340.0, 250.0), stamps, 0.0, 0.2)
    _, tip_only = _informative_motion(_Hand(340.0, 250.0 + 400.0), stamps, 0.0, 0.2)
    _, in_view = _informative_motion(_Hand(200.0, 110.0), stamps, 0.0, 0.2)
    assert seen == pytest.approx(in_view) and seen > 8.0  # as if the fingertip were in view
    assert tip_only == 0.0  # the tip, the middle and the back point all out of the image


def test_hand_and_arm_fits_of_different_evidence_are_combined_by_their_agreement():
    # issue 12's eleventh round: the arm's fit (+-4.3 ms, the arm method asks 4) and the take's hand fit (+-11 ms) of
    # z7012 agree; the weak hand fit's shift lies outside the combined interval, which the bands' rule refuses
    rng = np.random.default_rng(11)
    n = N_BLOCKS * PER_BLOCK
    v = 300.0 * np.sin(np.linspace(0, 12 * np.pi, n))
    # noise as the half-widths say (95 % +-4.3 and +-11.4 ms over sum v^2), independent: different evidence
    arm_noise, hand_noise = rng.normal(0, 8.0, n), rng.normal(0, 21.0, n)
    arm = _candidate(0.0800, arm_noise, v, 0.0043, float("nan"))
    hand = _candidate(0.0860, hand_noise, v, 0.0114, 0.14, stable=0.80)  # the lighter fit: 80 % of its draws at it
    assert combine_bands(hand, arm) is None  # same-evidence rule: the hand's 86 ms outside the combined interval
    c = combine_bands(hand, arm, different_evidence=True)
    assert c is not None
    assert arm[3] < c[3] < hand[3] and c[7] <= arm[7]  # between the two, no less precise than either
    assert c[6] >= 0.95  # the combined estimate's own draws at its shift: the lighter fit's jumps weigh little
    heavy80 = arm[:6] + (0.80,) + arm[7:]  # the heavier fit with 80 % of its own draws at its peak: no more than that
    assert combine_bands(hand, heavy80, different_evidence=True)[6] == pytest.approx(0.80)
    # two fits that go together (the same noise: correlation 1): the weight clips to one fit, no combination
    same = _candidate(0.0800, arm_noise, v, 0.0060, 0.14)
    assert combine_bands(same, arm, different_evidence=True) is None
    far = _candidate(0.1100, rng.normal(0, 21.0, n), v, 0.0114, 0.14)  # 30 ms apart: they disagree
    assert combine_bands(far, arm, different_evidence=True) is None


def test_joint_needs_a_hand_fit_past_its_gates_and_leaves_the_cross_check_as_it_was(monkeypatch):
    from pointdata.sync import estimate as E

    rng = np.random.default_rng(12)
    n = N_BLOCKS * PER_BLOCK
    v = 300.0 * np.sin(np.linspace(0, 12 * np.pi, n))
    arm = _candidate(0.0800, rng.normal(0, 0.4, n), v, 0.0043, float("nan"))
    hand = _candidate(0.0810, rng.normal(0, 1.2, n), v, 0.0114, 0.14)
    take = _GateTake()
    take.hand_candidate, take.hand_fit, take.hand_peak_ok, take.hand_biased = hand, _hand(0.0810, 0.0114), True, ""
    assert E._joint(take, arm) is not None
    h60 = hand[:6] + (0.60,) + hand[7:]  # 60 % of the hand's draws at its peak: its pieces disagree (MIN_STABLE)
    take.hand_candidate = h60
    assert E._joint(take, arm) is None
    take.hand_candidate = hand
    take.hand_peak_ok = False  # the hand fit failed its edge, fit or ambiguity gate
    assert E._joint(take, arm) is None
    take.hand_peak_ok = True
    take.hand_fit = replace(_hand(0.0810, 0.0114), detected=True)  # a drift claimed: not combined
    assert E._joint(take, arm) is None
    take.hand_fit = replace(_hand(0.0810, 0.0114), applied=True, drift_ppm=300.0)  # or applied
    assert E._joint(take, arm) is None
    take.hand_fit = _hand(0.0810, 0.0114)

    class _OffsetBiased:  # the biweight agrees, but with the offset taken as 0 the shift moves 8 ms
        def robust_shift(self, grid, at, slope=0.0):
            return at, int(np.argmin(np.abs(grid - at)))

        def offset_free_shift(self, grid, slope=0.0):
            ls = float(grid[len(grid) // 2])
            return ls + 0.008, len(grid) // 2 + 8, ls, 2.0, len(grid) // 2

    take.hand_candidate = (replace(hand[0], cfit=_OffsetBiased()),) + hand[1:]
    assert E._joint(take, arm) is None and take.hand_biased == ""

    class _Biased:  # the hand fit's frames under the biweight put the shift 6 ms away
        def robust_shift(self, grid, at, slope=0.0):
            return at + 0.006, int(np.argmin(np.abs(grid - at - 0.006)))

    take.hand_candidate = (replace(hand[0], cfit=_Biased()),) + hand[1:]  # (its offset check would pass)
    assert E._joint(take, arm) is None
    assert take.hand_biased == ""  # the arm's cross-check against the hand fit stays as without the combination
    monkeypatch.setattr(E, "JOINT_MAX_CI_S", 0.0)  # off
    take.hand_candidate = hand
    assert E._joint(take, arm) is None
    line = __import__("pointdata.ingest.report", fromlist=["_method_line"])._method_line(
        dict(method="hand+arm", hand_shift_s=0.0810, hand_ci_s=0.0114, arm_shift_s=0.0800, arm_ci_s=0.0043,
             arm_radius_m=0.09))
    assert ("arm method's fit (a drawn capsule of 9.0 cm radius; 80.00 +- 4.30 ms) and the shape-free hand fit of the "
            "take (81.00 +- 11.40 ms)") in line


class _FollowingHand:
    """A hand method whose fine fit follows its band: drawn around ``c`` its shift is truth + slope * (c - truth) (the
    change in the band that is not the arm's has its centroid on the band's line), with a fixed 95 % half-width."""

    name = "centroid"

    def __init__(self, truth: float, slope: float, ci: float = 0.002):
        self.truth, self.slope, self.ci, self.centres = truth, slope, ci, []

    def fine(self, take, s1, radius_m=0.14, split=False):
        self.centres.append(s1)
        s0 = self.truth + self.slope * (s1 - self.truth)
        fit = _fit(s0, np.zeros(len(V)), V, self.ci, radius_m, grid=np.arange(s1 - 0.040, s1 + 0.0405, 0.001))
        return replace(fit, split=split, centre_s=float(s1))

    def fines(self, take, s1):
        return [self.fine(take, s1)]

    def check_band(self, take, s1):
        return self.fine(take, s1, 0.07)

    def split_check(self, take, s1, radius_m):
        return self.fine(take, s1, radius_m, split=True)


def test_the_fine_pass_is_drawn_again_around_its_own_shift_and_widened_by_its_bands_slope(monkeypatch):
    # issue 12's nineteenth round: a fit that moves 0.3 ms per ms its band is drawn off, first drawn 20 ms off the
    # truth (the wide pass's shift), is 6 ms off; drawn again around its own shift until it moves by at most 1 ms
    # (gates.RECENTRE_TOL_S), it settles within 0.5 ms; its half-width is divided by 1 - 0.3 (gates.BAND_SLOPE_STEP_S)
    from pointdata.sync import estimate

    truth = 0.080
    hand = _FollowingHand(truth, 0.3)
    first = _fine_pass_at(_Take(), hand, truth + 0.020)
    assert abs(first[3] - (truth + 0.006)) < 0.0006 and first[7] == pytest.approx(0.002)
    hand = _FollowingHand(truth, 0.3)
    c = _fine_pass(_Take(), hand, truth + 0.020)
    assert abs(c[3] - truth) < 0.0006
    assert abs(c[0].centre_s - c[3]) <= 0.001 and c[0].centre_s != truth + 0.020  # drawn around its own shift
    assert c[0].band_slope == pytest.approx(0.3, abs=0.05) and c[7] == pytest.approx(0.002 / (1 - c[0].band_slope))
    assert len(hand.centres) <= 1 + estimate.RECENTRE_PASSES + 2  # the passes, and the slope's two
    # off: the band drawn around the first shift only, the half-width as the one band shows it
    monkeypatch.setattr(estimate, "RECENTRE_PASSES", 0)
    monkeypatch.setattr(estimate, "BAND_SLOPE_STEP_S", 0.0)
    c = _fine_pass(_Take(), _FollowingHand(truth, 0.3), truth + 0.020)
    assert abs(c[3] - (truth + 0.006)) < 0.0006 and c[7] == pytest.approx(0.002)


def test_a_fit_that_does_not_follow_its_band_is_not_widened():
    c = _fine_pass(_Take(), _FollowingHand(0.080, 0.0), 0.085)
    assert abs(c[3] - 0.080) < 0.0006 and c[0].band_slope == pytest.approx(0.0, abs=0.01)
    assert c[7] == pytest.approx(0.002, rel=0.02)


class _BandsFollowingHand(_FollowingHand):
    """A hand method whose fits follow their band by a slope that depends on the band's radius: a second person in
    the 0.14 m band, less of them in the 0.07 m one."""

    def __init__(self, truth: float, slopes: dict, ci: float = 0.002):
        super().__init__(truth, slopes[0.14], ci)
        self.slopes = slopes

    def fine(self, take, s1, radius_m=0.14, split=False):
        self.slope = self.slopes[radius_m]
        return super().fine(take, s1, radius_m, split)


def test_a_fit_widened_past_the_gate_goes_on_to_the_checks_judged_widened(monkeypatch):
    # issue 12's twentieth round: the 0.14 m fit passes the precision gate (+-2 ms) but moves 0.6 ms per ms its band is
    # drawn off, so widened (2 / 0.4 = 5 ms) it fails; the checks are made around its band's centre, each judged by its
    # own band's slope: the split centroid's in 0.14 m fails so (5 ms), the two bands' combination (weights 0.5 and
    # 0.5, slope 0.325) passes
    from pointdata.sync import estimate

    truth = 0.080
    slopes = {0.14: 0.6, 0.07: 0.05}
    c = _fine_pass(_Take(), _BandsFollowingHand(truth, slopes), truth + 0.020)
    assert c[0].parts and {p.band_m for p, _ in c[0].parts} == {0.07, 0.14} and not c[0].combined_split
    assert c[0].band_slope == pytest.approx(sum(w * slopes[p.band_m] for p, w in c[0].parts), abs=0.02)
    assert c[7] <= 0.004 and c[7] > 0.002  # widened, and past the gate
    assert abs(c[3] - truth) < 0.001 and abs(c[0].centre_s - c[3]) <= 0.001  # re-centred on its own shift
    # off (the nineteenth round): the widened 0.14 m fit, which the precision gate refuses
    monkeypatch.setattr(estimate, "WIDENED_CHECKS", False)
    c = _fine_pass(_Take(), _BandsFollowingHand(truth, {0.14: 0.6, 0.07: 0.05}), truth + 0.020)
    assert not c[0].parts and c[0].band_m == 0.14 and c[7] > 0.004
    # where every check is widened past the gate too, the widened 0.14 m fit is kept, and refused
    monkeypatch.setattr(estimate, "WIDENED_CHECKS", True)
    c = _fine_pass(_Take(), _BandsFollowingHand(truth, {0.14: 0.6, 0.07: 0.6}), truth + 0.020)
    assert not c[0].parts and c[0].band_m == 0.14 and c[7] > 0.004
