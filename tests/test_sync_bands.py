"""The hand method's two-band combination (pointdata.sync.estimate.combine_bands), on hand-made fits: per-block sums
of the distances across the hand's line, d = b + v * (s - s0) + noise, as pointdata.sync.centroid keeps them."""

from __future__ import annotations

import numpy as np

from pointdata.sync.centroid import centroid_score
from pointdata.sync.correlation import peak
from pointdata.sync.estimate import combine_bands
from pointdata.sync.methods import FineFit

GRID = np.arange(0.040, 0.1205, 0.001)
N_BLOCKS, PER_BLOCK = 20, 15


def _candidate(s0: float, noise: np.ndarray, v: np.ndarray, ci: float, band_m: float, stable: float = 1.0) -> tuple:
    """A fine candidate as fine_candidate returns it: the fit, its score, curve, peak, blocks, agreement, half-width."""
    d = 2.0 + v[:, None] * (GRID[None, :] - s0) + noise[:, None]  # (frames, candidates) px
    blk = np.repeat(np.arange(N_BLOCKS), PER_BLOCK)
    sums = np.zeros((N_BLOCKS, len(GRID), 3))
    np.add.at(sums, blk, np.stack([np.ones_like(d), d, d * d], axis=-1))
    score = lambda bl=None: centroid_score(sums, bl)  # noqa: E731
    r = score()
    shift, j = peak(GRID, r)
    fit = FineFit(GRID, blk, N_BLOCKS, len(blk), None, None, band_m=band_m)
    return fit, score, r, shift, j, np.arange(N_BLOCKS), stable, ci, None


def _pair(s_narrow: float, s_wide: float, ci_narrow=0.003, ci_wide=0.006, stable=1.0):
    rng = np.random.default_rng(5)
    n = N_BLOCKS * PER_BLOCK
    v = 300.0 * np.sin(np.linspace(0, 12 * np.pi, n))  # px/s across the line, both ways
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
