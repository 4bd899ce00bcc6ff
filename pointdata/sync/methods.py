"""The estimator's methods, each as two passes over the frames: a wide search, then a fine fit.

- :class:`CentroidMethod` ("hand", shape-free, primary): centroid of the image change across the
  hand's predicted line (:mod:`pointdata.sync.centroid`);
- :class:`ArmMethod` ("arm", the estimator before issue 12): a drawn capsule's change correlated with
  the frame difference (:mod:`pointdata.sync.arm`);
- :class:`CorrelationMethod` ("diff", "flow", "flow+diff"): ROI motion correlated with the MoCap motion
  (:mod:`pointdata.sync.correlation`), kept for the comparison in docs/sync.md.

A method's wide pass gives a curve over the whole search range (and, for the ambiguity test, a score
of any set of blocks); its fine pass gives ``prepare(grid, slope, blocks) -> score(blocks)`` around the first
estimate and a 95 % half-width of the shift.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Callable

import numpy as np

from .arm import ArmGeometry, arm_pass
from .centroid import CentroidFit, centroid_score, coarse_score
from .correlation import Curve, MotionModel, combined_r, curves, peak
from .gates import (ARM_RADII_M, ARM_STEP_S, BLOCK_S, CENTROID_HALF_RANGE_S, CHECK_BAND_RADIUS_M, CLIP_FRACTION, FINE_BAND_RADII_M, FINE_HALF_RANGE_S,
                    GRID_STEP_S, HAND_RADIUS_M, RETRIM_MADS)
from .images import centroid_pass, hand_roi, roi_pass

if TYPE_CHECKING:
    from .estimate import Take

Score = Callable[..., np.ndarray]  # score(blocks=None) -> curve over a grid (higher is better)

MEMO_CENTROIDS = True  # CentroidMethod.fine reuses a take's centroid pass for the same centre, band and split (the outcome
# is the same either way; tests/bench/bench_sync_side_by_side.py ZOO_NO_CENTROID_MEMO=1 measures what it saves)


@dataclass
class WideCurve:
    """Pass 1: the curve over the whole search range."""

    grid: np.ndarray
    r: np.ndarray
    blocks: np.ndarray  # block of each frame pair
    score: Callable[[np.ndarray], np.ndarray] | None  # the curve of a set of blocks (None: no ambiguity test)


@dataclass
class FineFit:
    """Pass 2: around the first estimate."""

    grid: np.ndarray
    blocks: np.ndarray  # block of each frame pair
    n_blocks: int
    frames_used: int
    prepare: Callable[..., Score]  # prepare(grid, slope=0.0, blocks=None) -> score; with blocks, a score of those
    # blocks only (the arm method then skips the other frames: its passes cost a capsule pair per frame and candidate)
    half_width: Callable[[float, np.ndarray, float, np.ndarray], float]  # (at, blocks, slope, |draws - at|)
    cfit: CentroidFit | None = None  # the hand method's fit (diagnostics)
    band_m: float = float("nan")  # the hand method: the band's radius around the hand segments
    combined_band_m: float = float("nan")  # the hand method: the other band whose fit was combined with this one
    split: bool = False  # the hand method: the split centroid (mean of the brightening and darkening change's centroids)
    combined_split: bool = False  # the hand method: combined with the split-centroid fit of the same band
    parts: tuple = ()  # the hand method, a combination of two fits: ((fit, weight), (fit, weight)), for its jackknife
    centre_s: float = float("nan")  # the hand method: the shift its band was drawn around (gates.RECENTRE_PASSES)
    band_slope: float = 0.0  # the hand method: how far its shift moves per unit the band's centre moves (measured
    # where it passes the precision gate, gates.BAND_SLOPE_STEP_S; its half-widths are widened by 1 / (1 - this))


def _blocks(t_cur: np.ndarray, t0: int) -> tuple[np.ndarray, int]:
    blk = ((t_cur - t0) / 1e9 // BLOCK_S).astype(int)
    return blk, int(blk.max()) + 1 if len(blk) else 1


def _draw_spread(dev: np.ndarray) -> float:
    """95 % half-width from the bootstrap draws' robust spread (1.96 x 1.4826 MAD)."""
    return float(1.96 * 1.4826 * np.nanmedian(dev)) if np.isfinite(dev).any() else float("inf")


class CentroidMethod:
    """The hand method. ``connected``: its third form, "hand-connected", which counts only the change connected to the
    hand's predicted segments (:func:`pointdata.sync.images.centroid_pass`); the estimator tries it where the hand and
    the arm methods both refused, with the hand method's gates."""

    name = "centroid"

    def __init__(self, fine_radii_m: tuple[float, ...] = FINE_BAND_RADII_M, connected: bool = False) -> None:
        self.fine_radii_m = fine_radii_m  # the fine passes' bands around the hand segments
        self.connected = connected

    @property
    def public(self) -> str:
        """The estimate's method."""
        return "hand-connected" if self.connected else "hand"

    def wide(self, take: Take) -> WideCurve:
        grid = np.arange(take.lo, take.hi + GRID_STEP_S / 2, GRID_STEP_S)
        clip_px = CLIP_FRACTION * take.hand.width
        probe = np.linspace(take.lo, take.hi, int(np.ceil((take.hi - take.lo) / 0.02)) + 1)
        tp, tc, cen, wts = centroid_pass(take.frames(), take.hand, take.keep, probe, HAND_RADIUS_M,
                                         connected=self.connected)
        blk, nb = _blocks(tc, take.t0)
        coarse = CentroidFit(take.hand, tp, tc, cen, wts, take.t0, None, nb).coarse_sums(grid, clip_px)
        return WideCurve(grid, coarse_score(coarse, clip_px), blk, lambda bl: coarse_score(coarse, clip_px, bl))

    def fines(self, take: Take, s1: float) -> list[FineFit]:
        """One fine fit per band radius of ``fine_radii_m`` (the estimator keeps the most precise)."""
        return [self.fine(take, s1, r) for r in self.fine_radii_m]

    def check_band(self, take: Take, s1: float) -> FineFit:
        """The fine fit in the narrower band that the estimator combines with the kept one when they agree."""
        return self.fine(take, s1, CHECK_BAND_RADIUS_M)

    def split_check(self, take: Take, s1: float, radius_m: float) -> FineFit:
        """The fine fit in the band ``radius_m`` with the split centroid (the mean of the brightening and the darkening
        change's centroids, :func:`pointdata.sync.images.centroid_pass`), which the estimator combines with the fit of
        the ordinary centroid in the same band when the two agree."""
        return self.fine(take, s1, radius_m, split=True)

    def fine(self, take: Take, s1: float, radius_m: float = HAND_RADIUS_M, point: float | None = None,
             split: bool = False) -> FineFit:
        key = (float(s1), float(radius_m), bool(split), self.connected)  # the pass depends on nothing else of the call
        cen = take.centroids.get(key) if MEMO_CENTROIDS else None
        if cen is None:  # the frames decoded and the band drawn once per take (Take.centroids)
            near = s1 + np.linspace(-CENTROID_HALF_RANGE_S, CENTROID_HALF_RANGE_S, 7)
            cen = take.centroids[key] = centroid_pass(take.frames(), take.hand, take.keep, near, radius_m, split=split,
                                                      connected=self.connected)
        fit = self.fine_from(take, s1, cen, radius_m, point)
        return replace(fit, split=split)

    def fine_from(self, take: Take, s1: float, centroids: tuple, radius_m: float, point: float | None) -> FineFit:
        """The fine fit from one centroid pass (the bench fits several models to one pass)."""
        tp, tc, cen, wts = centroids
        blk, nb = _blocks(tc, take.t0)
        cfit = CentroidFit(take.hand, tp, tc, cen, wts, take.t0, s1, nb, point)

        def prepare(g: np.ndarray, slope: float = 0.0, blocks: np.ndarray | None = None) -> Score:
            sums = cfit.sums(g, slope)  # (all blocks: from the kept centroids, cheap)
            return lambda bl=None: centroid_score(sums, bl)

        grid = np.arange(s1 - CENTROID_HALF_RANGE_S, s1 + CENTROID_HALF_RANGE_S + GRID_STEP_S / 2, GRID_STEP_S)
        if RETRIM_MADS > 0:  # the fit once, then without the frames far from its line (gates.RETRIM_MADS)
            s_fit, j = peak(grid, prepare(grid)())
            if j >= 0:
                cfit.retrim(s_fit, RETRIM_MADS)
        return FineFit(grid, blk, nb, int(cfit.use.sum()), prepare,
                       lambda at, blocks, slope, dev: 1.96 * cfit.standard_error(at, blocks, slope), cfit, radius_m,
                       centre_s=float(s1))


class _OneFineFit:
    """A method with one fine fit (the arm and correlation methods; the hand method has one per band radius)."""

    def fines(self, take: Take, s1: float) -> list[FineFit]:
        return [self.fine(take, s1)]


class ArmMethod(_OneFineFit):
    """The drawn arm: a capsule per radius of ``ARM_RADII_M`` in the wide pass; the radius whose wide curve peaks
    highest (the capsule that explains the image change best) is the one its fine fit and windows use."""

    name = "arm"

    def __init__(self, radii_m: tuple[float, ...] | None = None) -> None:
        self.geo: ArmGeometry | None = None
        self.radii_m = tuple(radii_m if radii_m is not None else ARM_RADII_M)
        self.radius_m = self.radii_m[0]
        self.grid: np.ndarray | None = None  # the wide pass's candidates, its sums (R, B, S, 6) and curves per radius
        self.sums: np.ndarray | None = None
        self.curves: list[np.ndarray] = []

    def wide(self, take: Take) -> WideCurve:
        self.geo = ArmGeometry(take.session, take.camera, take.finger)
        self.grid = np.arange(take.lo, take.hi + take.period / 4, take.period / 2)
        self.sums = arm_pass(take.frames(), self.geo, self.grid, take.block_of, take.n_blocks, take.keep,
                             radii_m=self.radii_m)
        self.curves = [Curve.r_of(c.sum(axis=0)) for c in self.sums]
        k = int(np.argmax([np.nanmax(r) if np.isfinite(r).any() else -np.inf for r in self.curves]))  # first on a tie
        self.radius_m = self.radii_m[k]
        return self.width_curve(k)

    def width_curve(self, k: int) -> WideCurve:
        """The wide pass's curve of the capsule radius ``radii_m[k]``, with its score of any set of blocks (after
        :meth:`wide`; tests/bench/arm_widths.py reads every width's)."""
        c = self.sums[k]
        return WideCurve(self.grid, self.curves[k], np.arange(c.shape[0]), lambda bl: Curve.r_of(c[bl].sum(axis=0)))

    def fine(self, take: Take, s1: float) -> FineFit:
        geo = self.geo or ArmGeometry(take.session, take.camera, take.finger)
        radius = (self.radius_m,)

        def prepare(g: np.ndarray, slope: float = 0.0, blocks: np.ndarray | None = None) -> Score:
            sums = arm_pass(take.frames(), geo, g, take.block_of, take.n_blocks, take.keep, slope, take.t0, blocks,
                            radius)[0]
            return lambda bl=None: Curve.r_of((sums if bl is None else sums[bl]).sum(axis=0))

        grid = np.arange(s1 - 1.5 * take.period, s1 + 1.5 * take.period + ARM_STEP_S / 2, ARM_STEP_S)
        return FineFit(grid, np.arange(take.n_blocks), take.n_blocks, len(take.stamps), prepare,
                       lambda at, blocks, slope, dev: _draw_spread(dev))


class CorrelationMethod(_OneFineFit):
    def __init__(self, name: str):
        self.name = name  # "diff", "flow" or "flow+diff"
        self.grid: np.ndarray | None = None

    def wide(self, take: Take) -> WideCurve:
        grid = np.arange(take.lo, take.hi + GRID_STEP_S / 2, GRID_STEP_S)
        sig = roi_pass(take.frames(), take.hand, hand_roi(take.hand, np.linspace(take.lo, take.hi, 12)), take.keep,
                       with_flow=False)
        blk, nb = _blocks(sig.t_cur, take.t0)
        self.grid = grid
        return WideCurve(grid, curves(MotionModel(take.hand, sig, take.t0), sig, grid, blk, nb, "diff")["diff"].r(),
                         blk, None)

    def fine(self, take: Take, s1: float) -> FineFit:
        near = np.linspace(s1 - FINE_HALF_RANGE_S, s1 + FINE_HALF_RANGE_S, 7)
        sig = roi_pass(take.frames(), take.hand, hand_roi(take.hand, near), take.keep, with_flow="flow" in self.name)
        blk, nb = _blocks(sig.t_cur, take.t0)
        model = MotionModel(take.hand, sig, take.t0)

        def prepare(g: np.ndarray, slope: float = 0.0, blocks: np.ndarray | None = None) -> Score:
            cv = curves(model, sig, g, blk, nb, self.name, slope)
            return lambda bl=None: combined_r(cv, bl)

        grid = self.grid if self.grid is not None else np.arange(take.lo, take.hi + GRID_STEP_S / 2, GRID_STEP_S)
        return FineFit(grid, blk, nb, int(np.isfinite(sig.diff).sum()), prepare,
                       lambda at, blocks, slope, dev: _draw_spread(dev))


def method_named(name: str):
    """"centroid" (or its public name "hand"), "hand-connected", "arm", "diff", "flow", "flow+diff"."""
    if name in ("centroid", "hand"):
        return CentroidMethod()
    if name == "hand-connected":
        return CentroidMethod(connected=True)
    if name == "arm":
        return ArmMethod()
    return CorrelationMethod(name)
