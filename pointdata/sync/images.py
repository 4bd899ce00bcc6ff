"""What the images say, frame pair by frame pair: the change near the projected hand.

Frames are decoded grey at about :data:`WORK_WIDTH` pixels wide and divided by their mean (an
auto-exposure gain step cancels). :func:`roi_pass` measures the change (and optionally the optical
flow) in a region that follows the hand; :func:`centroid_pass` the centroid of the change in a band
along the hand's predicted line (the hand method's evidence). Both stream: memory flat in the length.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Iterable

import cv2
import numpy as np

from ..sources.base import Frame
from .gates import CONNECTED_LINE_SHARE, HAND_RADIUS_M
from .hand_track import HandTrack

WORK_WIDTH = 320  # frames are analysed at about this width (JPEG decodes directly at 1/2, 1/4, 1/8)
SPLIT_MIN_SHARE = 0.1  # centroid_pass(split=True): each sign of the change needs this share of its weight


def decode_gray(frame: Frame, width: int) -> tuple[np.ndarray, float]:
    """A frame as float32 gray at about WORK_WIDTH wide, and its scale (working px per full px)."""
    red = 1
    while width // (red * 2) >= WORK_WIDTH and red < 8:
        red *= 2
    img = None
    if frame.encoding == "compressed" and red > 1:
        flag = {2: cv2.IMREAD_REDUCED_GRAYSCALE_2, 4: cv2.IMREAD_REDUCED_GRAYSCALE_4, 8: cv2.IMREAD_REDUCED_GRAYSCALE_8}[red]
        img = cv2.imdecode(np.frombuffer(frame.data, np.uint8), flag)
    if img is None:
        img = frame.decode()
        if img.ndim == 3:
            img = cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY)
        if red > 1:
            img = cv2.resize(img, (img.shape[1] // red, img.shape[0] // red), interpolation=cv2.INTER_AREA)
    return img.astype(np.float32), img.shape[1] / float(width)


@dataclass
class Signals:
    """Per frame pair k (frame k-1 -> k): stamps and the image signals in the ROI."""

    t_prev: np.ndarray  # (n,) int64 stamps of frame k-1
    t_cur: np.ndarray  # (n,) stamps of frame k
    diff: np.ndarray  # (n,) image change in the ROI (NaN: no ROI)
    flow: np.ndarray  # (n, 2) mean optical flow in the ROI, full-resolution px per frame (NaN: none)


def frame_pairs(frames: Iterable[Frame], width: int, keep: Callable[[int], bool], *, blur: bool):
    """Consecutive kept frames as (t_prev, t, prev, cur, scale): grey, working width, divided by their mean
    (auto-exposure steps: a gain change cancels), optionally 3x3-blurred. A frame outside ``keep`` breaks the
    chain; a size change restarts it."""
    prev: np.ndarray | None = None
    prev_t = 0
    for frame in frames:
        t = int(frame.t_ns)
        if not keep(t):
            prev = None
            continue
        img, scale = decode_gray(frame, width)
        norm = img / max(float(img.mean()), 1.0)
        if blur:
            norm = cv2.GaussianBlur(norm, (3, 3), 0)
        if prev is not None and prev.shape == norm.shape:
            yield prev_t, t, prev, norm, scale
        prev, prev_t = norm, t


def roi_pass(frames: Iterable[Frame], hand: HandTrack, centre_of: Callable[[int, int], np.ndarray | None],
              keep: Callable[[int], bool], with_flow: bool) -> Signals:
    """One streaming pass: the image signals of each consecutive frame pair in the ROI given by ``centre_of``.

    ``centre_of(t_prev, t_cur)``: full-resolution hand points (m, 2) and radii (m,) that the ROI must cover."""
    tp, tc, dif, flo = [], [], [], []
    for prev_t, t, prev, norm, scale in frame_pairs(frames, hand.width, keep, blur=False):
        d_val, f_val = np.nan, (np.nan, np.nan)
        roi = centre_of(prev_t, t)
        if roi is not None:
            pts, rad = roi
            h, w = norm.shape
            x0 = int(max(0, np.floor(((pts[:, 0] - rad).min() + 0.5) * scale - 0.5)))
            x1 = int(min(w, np.ceil(((pts[:, 0] + rad).max() + 0.5) * scale - 0.5) + 1))
            y0 = int(max(0, np.floor(((pts[:, 1] - rad).min() + 0.5) * scale - 0.5)))
            y1 = int(min(h, np.ceil(((pts[:, 1] + rad).max() + 0.5) * scale - 0.5) + 1))
            if x1 - x0 >= 4 and y1 - y0 >= 4:
                ad = np.abs(norm - prev)
                d_val = float(ad[y0:y1, x0:x1].mean() - np.median(ad[::2, ::2]))
                if with_flow:
                    a8 = np.clip(prev[y0:y1, x0:x1] * 128, 0, 255).astype(np.uint8)
                    b8 = np.clip(norm[y0:y1, x0:x1] * 128, 0, 255).astype(np.uint8)
                    fl = cv2.calcOpticalFlowFarneback(a8, b8, None, 0.5, 3, 9, 3, 5, 1.1, 0)
                    f_val = tuple(fl.reshape(-1, 2).mean(axis=0) / scale)
        tp.append(prev_t)
        tc.append(t)
        dif.append(d_val)
        flo.append(f_val)
    return Signals(np.asarray(tp, np.int64), np.asarray(tc, np.int64), np.asarray(dif, float),
                    np.asarray(flo, float).reshape(-1, 2))


def centroid_pass(frames: Iterable[Frame], hand: HandTrack, keep: Callable[[int], bool], shifts: np.ndarray,
                   radius_m: float = HAND_RADIUS_M, saturate: float | None = None, split: bool = False,
                   connected: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One streaming pass: per frame pair, the centroid (full-resolution px) of the image change inside a band
    of ``radius_m`` (in the image at the hand's depth) along the hand segments predicted at ``shifts``, and the
    change's total weight.

    The change between two frames lies between the arm's two positions, whatever its width or colour; its
    centroid, across the hand's line, is where the hand was half-way between the two exposures.

    ``split``: the centroid is the mean of two centroids, that of the change where the image got brighter and that of
    the change where it got darker (each at least ``SPLIT_MIN_SHARE`` of the change; else the one centroid). An arm
    darker (or brighter) than the background makes one sign at its leading edge and the other at its trailing edge,
    so the mean lies half-way between the edges however unequal their contrast against a textured background: the
    weight of the change no longer pulls the centroid towards one edge by up to half the arm's width.
    ``connected``: only the change in the connected parts (8-neighbours) of the band's thresholded change that touch
    the hand segments drawn :data:`~pointdata.sync.gates.CONNECTED_LINE_SHARE` of the band's width: the pointing arm's
    change lies on its predicted line, while a second person or another moving thing that enters the band apart from it
    makes a part of its own, which then does not pull the centroid.
    ``saturate``: each pixel's weight capped at this (the change's extent rather than its contrast; the bench only,
    docs/sync.md "Approaches compared")."""
    tp, tc, cen, wts = [], [], [], []
    for prev_t, t, prev, norm, scale in frame_pairs(frames, hand.width, keep, blur=True):
        c_val, w_val = (np.nan, np.nan), 0.0
        s_mid = float(np.mean(shifts)) * 1e9
        hom = hand.homography(prev_t - s_mid, t - s_mid, scale)
        if hom is not None:  # the camera turned: bring the previous frame's background into place
            prev = cv2.warpPerspective(prev, hom, (prev.shape[1], prev.shape[0]), flags=cv2.INTER_LINEAR,
                                       borderMode=cv2.BORDER_REPLICATE)
        ts = np.concatenate([prev_t - shifts * 1e9, t - shifts * 1e9])
        uv, z = hand.at(ts)
        good = np.isfinite(z)
        if good.sum() >= 2:
            h, w = norm.shape
            seg = (uv[good] + 0.5) * scale - 0.5  # (m, 2 points, 2) working px
            rad = radius_m * hand.fx * scale / z[good]
            x0 = int(max(0, np.floor((seg[..., 0].min() - rad.max()))))
            x1 = int(min(w, np.ceil(seg[..., 0].max() + rad.max()) + 1))
            y0 = int(max(0, np.floor(seg[..., 1].min() - rad.max())))
            y1 = int(min(h, np.ceil(seg[..., 1].max() + rad.max()) + 1))
            if x1 - x0 >= 4 and y1 - y0 >= 4:
                local = seg - (x0, y0)
                mask = _segments((y1 - y0, x1 - x0), local, 2 * rad)
                change = norm - prev
                ad = np.abs(change)
                thr = 3.0 * float(np.median(ad[::2, ::2])) + 0.02
                wgt = np.maximum(ad[y0:y1, x0:x1] - thr, 0.0) * (mask > 0)
                if connected:
                    wgt = _connected_to_line(wgt, local, rad)
                if saturate is not None:
                    wgt = np.minimum(wgt, saturate)
                tot = float(wgt.sum())
                if tot > 0:
                    yy, xx = np.mgrid[y0:y1, x0:x1]
                    cx, cy = float((wgt * xx).sum() / tot), float((wgt * yy).sum() / tot)
                    if split:
                        pos = change[y0:y1, x0:x1] > 0
                        wp, wn = wgt * pos, wgt * ~pos
                        tp_, tn_ = float(wp.sum()), float(wn.sum())
                        if tp_ > SPLIT_MIN_SHARE * tot and tn_ > SPLIT_MIN_SHARE * tot:
                            cx = 0.5 * (float((wp * xx).sum()) / tp_ + float((wn * xx).sum()) / tn_)
                            cy = 0.5 * (float((wp * yy).sum()) / tp_ + float((wn * yy).sum()) / tn_)
                    c_val, w_val = ((cx + 0.5) / scale - 0.5, (cy + 0.5) / scale - 0.5), tot / (scale * scale)
        tp.append(prev_t)
        tc.append(t)
        cen.append(c_val)
        wts.append(w_val)
    return (np.asarray(tp, np.int64), np.asarray(tc, np.int64), np.asarray(cen, float).reshape(-1, 2),
            np.asarray(wts, float))


def _segments(shape: tuple[int, int], seg: np.ndarray, widths: np.ndarray) -> np.ndarray:
    """A uint8 mask of ``shape`` with the segments ``seg`` ((m, 2 points, 2) px, quarter-pixel precision) drawn
    ``widths`` (m,) px wide (at least 1)."""
    mask = np.zeros(shape, np.uint8)
    for (p, q), wd in zip(np.round(seg * 4).astype(np.int64), widths):
        cv2.line(mask, (int(p[0]), int(p[1])), (int(q[0]), int(q[1])), 255, max(1, int(round(wd))), cv2.LINE_8, 2)
    return mask


def _connected_to_line(wgt: np.ndarray, seg: np.ndarray, rad: np.ndarray) -> np.ndarray:
    """``wgt`` without its connected parts (8-neighbours of the non-zero change) that do not touch the segments ``seg``
    ((m, 2 points, 2) px in ``wgt``'s frame) drawn ``CONNECTED_LINE_SHARE`` of their band's width ``2 rad``."""
    n_parts, parts = cv2.connectedComponents((wgt > 0).astype(np.uint8), connectivity=8)
    if n_parts <= 2:  # the background and at most one part: nothing to drop
        return wgt
    line = _segments(wgt.shape, seg, 2 * rad * CONNECTED_LINE_SHARE)
    touching = np.unique(parts[(line > 0) & (parts > 0)])
    return wgt * np.isin(parts, touching)


def hand_roi(hand: HandTrack, shifts: np.ndarray) -> Callable[[int, int], tuple[np.ndarray, np.ndarray] | None]:
    """``centre_of(t_prev, t_cur)`` for :func:`roi_pass`: the hand points of both frames at every shift in
    ``shifts`` (full-resolution px) and their radii; None when the hand is nowhere near the image."""
    def centre_of(tp: int, tc: int):
        ts = np.concatenate([tp - shifts * 1e9, tc - shifts * 1e9])
        uv, z = hand.at(ts)
        good = np.isfinite(z)
        if good.sum() < 2:
            return None
        pts = uv[good].reshape(-1, 2)
        rad = np.repeat(HAND_RADIUS_M * hand.fx / z[good], 2)
        inside_img = (pts[:, 0] + rad > 0) & (pts[:, 0] - rad < hand.width) & (pts[:, 1] + rad > 0) & (
            pts[:, 1] - rad < hand.height)
        if not inside_img.any():
            return None
        return pts, rad
    return centre_of
