"""Score curves over candidate shifts, and the correlation ("diff", "flow") methods' sums.

A curve is kept as sums per (bootstrap block, candidate), so the curve of the whole take, of a window
or of a bootstrap draw is a sum over blocks. The correlation methods correlate the image motion in a
region following the hand (:func:`pointdata.sync.images.roi_pass`) with the motion the MoCap predicts
there (:class:`MotionModel`); they are kept for the comparison in docs/sync.md.
"""

from __future__ import annotations

import numpy as np
from scipy.stats import median_abs_deviation

from .hand_track import HandTrack
from .images import Signals

CHUNK = 256  # frame pairs per chunk when building sums (bounded memory)


def chunks(n: int):
    """Slices of ``CHUNK`` rows covering ``range(n)`` (the sums are built a chunk at a time: bounded memory)."""
    return (slice(i, min(n, i + CHUNK)) for i in range(0, n, CHUNK))


def robust_scale(x: np.ndarray) -> float:
    """The normal-consistent MAD of ``x`` (1.4826 x the median absolute deviation from the median): the standard
    deviation of Gaussian noise, unmoved by a few outliers."""
    return float(median_abs_deviation(x, scale="normal"))


def ranks(x: np.ndarray, axis: int = 0) -> np.ndarray:
    """Ranks along ``axis`` (ties broken by order); NaN stays NaN."""
    out = np.argsort(np.argsort(np.where(np.isfinite(x), x, np.inf), axis=axis), axis=axis).astype(float)
    out[~np.isfinite(x)] = np.nan
    return out


class Curve:
    """Pearson sums per (block, candidate): r(s) of the whole take, of windows, of bootstrap draws."""

    def __init__(self, n_blocks: int, n_candidates: int):
        self.a = np.zeros((n_blocks, n_candidates, 6))

    def add(self, obs: np.ndarray, pred: np.ndarray, block: np.ndarray) -> None:
        """obs (n, c) or (n,), pred (n, c, s) or (n, s): c components pooled; block (n,) index."""
        if obs.ndim == 1:
            obs, pred = obs[:, None], pred[:, None, :]
        ok = np.isfinite(obs)[:, :, None] & np.isfinite(pred)
        o = np.where(ok, obs[:, :, None], 0.0)
        p = np.where(ok, pred, 0.0)
        terms = np.stack([ok.astype(float), p, o, p * p, o * o, p * o], axis=-1).sum(axis=1)  # (n, s, 6)
        np.add.at(self.a, block, terms)

    @staticmethod
    def r_of(a: np.ndarray) -> np.ndarray:
        n, sp, so, spp, soo, spo = np.moveaxis(a, -1, 0)
        with np.errstate(invalid="ignore", divide="ignore"):
            cov = spo / n - sp * so / n**2
            return cov / np.sqrt((spp / n - (sp / n) ** 2) * (soo / n - (so / n) ** 2))

    def r(self, blocks: np.ndarray | None = None) -> np.ndarray:
        a = self.a if blocks is None else self.a[blocks]
        return self.r_of(a.sum(axis=0))


def peak(grid: np.ndarray, r: np.ndarray) -> tuple[float, int]:
    """The best candidate (parabola-refined between grid points) and its index; (nan, -1) when none is finite."""
    if not np.isfinite(r).any():
        return float("nan"), -1
    i = int(np.nanargmax(r))
    x = float(grid[i])
    if 0 < i < len(r) - 1 and np.isfinite(r[i - 1:i + 2]).all():
        y0, y1, y2 = r[i - 1], r[i], r[i + 1]
        den = y0 - 2 * y1 + y2
        if den < 0:
            x += 0.5 * (y0 - y2) / den * (grid[1] - grid[0])
    return x, i


def interior_peak(grid: np.ndarray, r: np.ndarray) -> float:
    """:func:`peak`'s candidate where it lies inside the grid; NaN on the grid's edge (the optimum may lie beyond it) or
    with none: a jackknife's leave-one-out shift (``CentroidFit.loo_shifts``, the arm method's jackknife)."""
    x, j = peak(grid, r)
    return x if 0 < j < len(grid) - 1 else float("nan")




class MotionModel:
    """MoCap predictions for the frame pairs of a pass, at candidate shifts (+ a drift slope)."""

    def __init__(self, hand: HandTrack, sig: Signals, t0: int):
        self.hand, self.sig, self.t0 = hand, sig, t0

    def motion(self, shifts: np.ndarray, slope: float = 0.0, rows: slice = slice(None)) -> tuple[np.ndarray, np.ndarray]:
        """(n, s) hand displacement (px per frame, mean of the hand points) and (n, 2, s) its vector."""
        tc, tp = self.sig.t_cur[rows], self.sig.t_prev[rows]
        sh = np.asarray(shifts, float)[None, :] * 1e9
        d_c = slope * (tc - self.t0)[:, None]
        d_p = slope * (tp - self.t0)[:, None]
        a, _ = self.hand.at(tp[:, None] - sh - d_p)
        b, _ = self.hand.at(tc[:, None] - sh - d_c)
        v = (b - a)  # (n, s, 2 points, 2)
        disp = np.linalg.norm(v, axis=3).mean(axis=2)
        vec = v.mean(axis=2)  # (n, s, 2)
        return disp, np.moveaxis(vec, 2, 1)


def curves(model: MotionModel, sig: Signals, grid: np.ndarray, block: np.ndarray, n_blocks: int, method: str,
            slope: float = 0.0) -> dict[str, Curve]:
    """Per signal of ``method`` ("diff", "flow"): the curve correlating it with the MoCap motion over ``grid``."""
    n = len(sig.t_cur)
    out = {m: Curve(n_blocks, len(grid)) for m in ("diff", "flow") if m in method}
    disp = np.empty((n, len(grid))) if "diff" in out else None
    for sl in chunks(n):
        d, vec = model.motion(grid, slope, sl)
        if disp is not None:
            disp[sl] = d
        if "flow" in out:
            out["flow"].add(sig.flow[sl], vec, block[sl])
    if disp is not None:  # ranks: the image change grows with the motion, not in proportion
        obs, pred = ranks(sig.diff), ranks(disp, axis=0)
        for sl in chunks(n):
            out["diff"].add(obs[sl], pred[sl], block[sl])
    return out


def combined_r(by_signal: dict[str, Curve], blocks: np.ndarray | None = None) -> np.ndarray:
    """The mean of the curves of :func:`curves` (one per signal)."""
    return np.mean([c.r(blocks) for c in by_signal.values()], axis=0)
