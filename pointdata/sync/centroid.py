"""The hand method's fit: the centroid of the image change against the hand's predicted line.

For a candidate shift ``s`` the signed distance of each frame pair's centroid from the hand's line at
mid-exposure ``t_mid - s`` is a constant (the arm need not be centred on the finger axis) plus noise at
the true shift, and follows the hand's motion across its line elsewhere. Sums are kept per bootstrap
block, so any set of blocks (a bootstrap draw, a window) is scored without touching the frames again.
"""

from __future__ import annotations

import warnings

import numpy as np

from .correlation import chunks, interior_peak, peak, robust_scale
from .gates import BLOCK_S, TUKEY_C
from .hand_track import HandTrack


class CentroidFit:
    """Least squares across the hand's line: d_k(s) = n_k(s) . (c_k - tip_k(s)) = b + noise at the true s.

    Sums per (block, candidate) of 1, d, d^2 (frames chosen once, at the reference shift), so the cost
    sum(d^2) - sum(d)^2 / n of any set of blocks is a sum of sums (bootstrap, windows)."""

    def __init__(self, hand: HandTrack, tp: np.ndarray, tc: np.ndarray, cen: np.ndarray, wts: np.ndarray,
                 t0: int, s_ref: float | None, n_blocks: int, point: float | None = None):
        self.hand, self.tp, self.tc, self.cen, self.t0, self.nb = hand, tp, tc, cen, t0, n_blocks
        self.point = point  # None: the line at mid-exposure; else the mean of the two exposures' hand point at this
        # fraction of the way from the tip to the back point, across the mid line
        self.block = ((tc - t0) / 1e9 // BLOCK_S).astype(int)
        self.active = np.isfinite(cen).all(axis=1) & (wts > 0)
        self.use = self.active.copy()
        if s_ref is not None:
            self.trim(s_ref, wts)

    def trim(self, s_ref: float, wts: np.ndarray) -> None:
        """Choose the frames for the least-squares fit: moving across the line at ``s_ref``, no outliers."""
        d, perp = self.residuals(np.array([s_ref]))
        d, perp = d[:, 0], perp[:, 0]
        ok = np.isfinite(d) & (wts > 0) & (np.abs(perp) >= 1.0)
        if ok.sum() >= 5:
            med = np.median(d[ok])
            ok &= np.abs(d - med) <= max(3.0, 4 * robust_scale(d[ok])) + 2 * np.abs(perp)
        self.use = ok

    def retrim(self, shift: float, mads: float) -> None:
        """Drop from the fit the frames whose distance from the line at the fitted ``shift`` lies more than ``mads``
        (1.4826) MADs from the median: at the fitted shift a frame of the arm is near the constant whatever its
        motion, so what is far is change that is not the arm's (a second person in the band, a shadow)."""
        d, _ = self.residuals(np.array([shift]))
        d = d[:, 0]
        ok = self.use & np.isfinite(d)
        if ok.sum() < 5:
            return
        keep = ok & (np.abs(d - np.median(d[ok])) <= mads * robust_scale(d[ok]))
        if keep.sum() >= 5:
            self.use = keep

    def residuals(self, shifts: np.ndarray, slope: float = 0.0, rows: slice = slice(None)):
        """(n, s) signed distance of the centroid from the predicted hand line at mid-exposure, and (n, s) the
        predicted motion across the line (px per frame)."""
        tm = 0.5 * (self.tp[rows] + self.tc[rows]).astype(float)
        sh = np.asarray(shifts, float)[None, :] * 1e9 + slope * (tm - self.t0)[:, None]
        mid, _ = self.hand.at(tm[:, None] - sh)
        a, _ = self.hand.at(self.tp[rows][:, None] - sh)
        b, _ = self.hand.at(self.tc[rows][:, None] - sh)
        axis = mid[..., 0, :] - mid[..., 1, :]
        length = np.linalg.norm(axis, axis=-1)
        nrm = np.stack([-axis[..., 1], axis[..., 0]], axis=-1) / np.where(length > 3.0, length, np.nan)[..., None]
        d = ((self.cen[rows][:, None, :] - mid[..., 0, :]) * nrm).sum(-1)
        if self.point is not None:
            lam = self.point
            pa = a[..., 0, :] + lam * (a[..., 1, :] - a[..., 0, :])
            pb = b[..., 0, :] + lam * (b[..., 1, :] - b[..., 0, :])
            pm = mid[..., 0, :] + lam * (mid[..., 1, :] - mid[..., 0, :])
            d = d - ((0.5 * (pa + pb) - pm) * nrm).sum(-1)
        perp = ((b[..., 0, :] - a[..., 0, :]) * nrm).sum(-1)
        return d, perp

    def robust_shift(self, grid: np.ndarray, at: float, slope: float = 0.0, c: float = TUKEY_C) -> tuple[float, int]:
        """The shift of the same frames under Tukey's biweight instead of least squares, and its grid index (-1: none).

        Per candidate the offset across the line is the biweight location (iteratively reweighted from the median)
        and the cost the mean of rho(residual / scale) over the frames that candidate sees (as the least-squares RMS), the scale fixed at 1.4826 MAD of the residuals at ``at`` (the
        least-squares shift), c = 4.685 (95 % efficiency on Gaussian noise). A few frame pairs far from the line (a
        second person's change in the band, a shadow) pull least squares by their squared distance; here they weigh
        nothing beyond c scales, so the two shifts part when such frames carry the fit."""
        grid = np.asarray(grid, float)
        parts = []
        for sl in chunks(len(self.tc)):
            d, _ = self.residuals(grid, slope, sl)
            parts.append(d[self.use[sl]])
        d = np.concatenate(parts) if parts else np.zeros((0, len(grid)))
        if len(d) < 5:
            return float("nan"), -1
        ok = np.isfinite(d)
        j_at = int(np.argmin(np.abs(grid - at)))
        ref = d[ok[:, j_at], j_at]
        if len(ref) < 5:
            return float("nan"), -1
        scale = max(robust_scale(ref), 0.1)
        x = np.where(ok, d, 0.0)
        with np.errstate(invalid="ignore", divide="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a candidate that no frame sees: NaN, skipped by peak()
            loc = np.nanmedian(np.where(ok, d, np.nan), axis=0)
            for _ in range(20):
                u = (x - loc) / (c * scale)
                w = np.where(ok & (np.abs(u) < 1), (1 - u * u) ** 2, 0.0)
                new = (w * x).sum(axis=0) / w.sum(axis=0)
                new = np.where(np.isfinite(new), new, loc)
                done = np.allclose(new, loc, atol=1e-4, equal_nan=True)
                loc = new
                if done:
                    break
            u = np.minimum(np.abs(x - loc) / (c * scale), 1.0)
            rho = np.where(ok, 1 - (1 - u * u) ** 3, 0.0)
            cost = rho.sum(axis=0) / ok.sum(axis=0)  # mean over the frames each candidate sees
        return peak(grid, -cost)

    def offset_free_shift(self, grid: np.ndarray, slope: float = 0.0) -> tuple[float, int, float, float, int]:
        """The shift of the same frames with the offset b taken as 0 (the centroid on the hand's line) instead of
        fitted: (that shift, its grid index (-1: none), the least-squares shift with b fitted, that fit's b in px, and
        its grid index), both from one set of sums over all blocks."""
        tot = self.sums(np.asarray(grid, float), slope).sum(axis=0)
        n, s1, s2 = tot[..., 0], tot[..., 1], tot[..., 2]
        with np.errstate(invalid="ignore", divide="ignore"):
            free, j0 = peak(grid, -np.sqrt(s2 / n))
        ls, j = peak(grid, _least_squares_score(tot))
        return free, j0, ls, float(s1[j] / n[j]) if j >= 0 else float("nan"), j

    def standard_error(self, shift: float, blocks: np.ndarray, slope: float = 0.0, merge: int = 1) -> float:
        """Standard error of the shift (s) from the residual scatter and the motion across the line, inflated
        by how much the residuals of one 0.5 s block go together (robust to a few outliers). ``merge``: the
        inflation measured over pieces of that many blocks (tests/bench/hand_fits.py: residuals that go together
        for longer than a block; pieces of consecutive block indices, of the motion blocks only)."""
        if merge < 1:
            raise ValueError(f"merge must be at least 1, got {merge}")
        d, perp = self.residuals(np.array([shift]), slope)
        d, perp = d[:, 0], perp[:, 0]
        ok = self.use & np.isfinite(d) & np.isin(self.block, blocks)
        if ok.sum() < 5:
            return float("inf")
        res = d[ok] - np.median(d[ok])
        sigma = max(robust_scale(res), 0.1)
        v = perp[ok] / ((self.tc - self.tp)[ok] / 1e9)  # px/s across the line
        info = float(np.sum(v * v))
        blk = self.block[ok] // merge
        means = np.array([res[blk == b].mean() for b in np.unique(blk)])
        counts = np.array([(blk == b).sum() for b in np.unique(blk)])
        inflation = max(1.0, float(np.mean(counts * means**2) / sigma**2))
        return float(sigma / np.sqrt(info) * np.sqrt(inflation)) if info > 0 else float("inf")

    def loo_shifts(self, grid: np.ndarray, blocks: np.ndarray, slope: float = 0.0) -> np.ndarray:
        """The least-squares shift (offset and shift fitted again) with each of ``blocks`` left out in turn, one per
        block (NaN where that fit peaks on the grid's edge or has none): the jackknife's pieces (:meth:`jackknife_se`,
        and for a combination of fits, ``pointdata.sync.estimate._jackknife_half``)."""
        grid = np.asarray(grid, float)
        a = self.sums(grid, slope)
        tot = a.sum(axis=0)
        return np.array([interior_peak(grid, _least_squares_score(tot - a[k])) for k in np.asarray(blocks, int)])

    def jackknife_se(self, grid: np.ndarray, blocks: np.ndarray, slope: float = 0.0) -> float:
        """Leave-one-block-out (jackknife) standard error of the least-squares shift (s): the fit made again, offset and
        shift, with each of ``blocks`` (0.5 s) left out in turn, and sqrt((K - 1) / K * sum((s_k - mean)^2))
        (:func:`jackknife`). Unlike :meth:`standard_error` it sees a move whose offset across the line is not the
        take's: where a block's motion goes one way the offset and the shift trade against each other, so the residuals
        at the fitted shift hide it, but leaving that block out moves the shift."""
        return jackknife(self.loo_shifts(grid, blocks, slope))

    def sums(self, grid: np.ndarray, slope: float = 0.0) -> np.ndarray:
        a = np.zeros((self.nb, len(grid), 3))
        for sl in chunks(len(self.tc)):
            d, _ = self.residuals(grid, slope, sl)
            ok = np.isfinite(d) & self.use[sl][:, None]
            d = np.where(ok, d, 0.0)
            np.add.at(a, self.block[sl], np.stack([ok.astype(float), d, d * d], axis=-1))
        return a

    def coarse_sums(self, grid: np.ndarray, clip_px: float) -> np.ndarray:
        """Per (block, candidate): frames, and sum of min(d^2, clip^2) (the hand's line through the centroid, b = 0)."""
        a = np.zeros((self.nb, len(grid), 2))
        for sl in chunks(len(self.tc)):
            d, perp = self.residuals(grid, 0.0, sl)
            ok = np.isfinite(d) & self.active[sl][:, None]
            c = np.where(ok, np.minimum(d * d, clip_px**2), 0.0)
            np.add.at(a, self.block[sl], np.stack([ok.astype(float), c], axis=-1))
        return a


def _least_squares_score(t: np.ndarray) -> np.ndarray:
    """-(RMS residual across the line) per candidate from summed (frames, sum d, sum d^2) ``t`` (..., 3), the offset
    fitted on those same sums: the least-squares fit of one set of blocks."""
    n, s1, s2 = t[..., 0], t[..., 1], t[..., 2]
    with np.errstate(invalid="ignore", divide="ignore"):
        return -np.sqrt(np.maximum(s2 - s1 * s1 / n, 0) / n)


def jackknife(loo: np.ndarray) -> float:
    """The jackknife standard error from the K leave-one-out estimates: sqrt((K - 1) / K * sum((x_k - mean)^2));
    infinite with fewer than 2, or where one of them is NaN (a fit without that piece has no shift inside its grid)."""
    loo = np.asarray(loo, float)
    if len(loo) < 2 or not np.isfinite(loo).all():
        return float("inf")
    return float(np.sqrt((len(loo) - 1) / len(loo) * np.sum((loo - loo.mean()) ** 2)))


def coarse_score(a: np.ndarray, clip_px: float, blocks: np.ndarray | None = None) -> np.ndarray:
    """Higher is better: 1 - mean truncated squared distance / clip^2 (0: nothing explained, 1: every centroid on
    the line)."""
    t = (a if blocks is None else a[blocks]).sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return 1.0 - t[..., 1] / (t[..., 0] * clip_px**2)


def centroid_score(a: np.ndarray, blocks: np.ndarray | None = None) -> np.ndarray:
    """-(RMS residual across the line), px: higher is better (peaks at the true shift).

    The offset b of the centroid from the line (the arm is not exactly centred on the finger axis) is one
    constant of the rig, fitted on all the frames; a subset of blocks (bootstrap draw, window) is scored with it,
    so a piece of the take with motion in one direction only still pins the shift."""
    tot = a.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        off = tot[..., 1] / tot[..., 0]
        t = tot if blocks is None else a[blocks].sum(axis=0)
        n, s1, s2 = t[..., 0], t[..., 1], t[..., 2]
        return -np.sqrt(np.maximum(s2 - 2 * off * s1 + n * off * off, 0) / n)
