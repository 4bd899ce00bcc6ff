"""The evidence an estimate is shown with: per frame pair, the image change near the hand and the MoCap motion.

Written to ``DATASET/sync/<session>.parquet`` by ingest and drawn by ``pointdata inspect``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from ..sources.base import Frame
from .correlation import MotionModel
from .hand_track import HandTrack
from .images import hand_roi, roi_pass


@dataclass
class Evidence:
    """Per-frame signals at the estimated shift (written to DATASET/sync/<session>.parquet).

    ``image_motion``: how much the image changed in the ROI around the hand since the previous
    frame (brightness-normalised mean absolute difference, minus the whole image's median);
    ``mocap_speed``: how far the MoCap says the hand moved in the image, full-resolution px per frame.
    """

    t_ns: np.ndarray
    image_motion: np.ndarray
    mocap_speed: np.ndarray

    def to_frame(self):
        import pandas as pd

        return pd.DataFrame({"t_ns": self.t_ns, "image_motion": self.image_motion, "mocap_speed": self.mocap_speed})


def measure_evidence(frames: Iterable[Frame], hand: HandTrack, keep: Callable[[int], bool], t0: int, shift_s: float,
                     slope: float = 0.0) -> Evidence:
    """One streaming pass: the :class:`Evidence` at ``shift_s`` (+ ``slope`` x (stamp - ``t0``) of drift)."""
    sig = roi_pass(frames, hand, hand_roi(hand, np.array([shift_s, shift_s])), keep, with_flow=False)
    disp, _ = MotionModel(hand, sig, t0).motion(np.array([shift_s]), slope)
    return Evidence(sig.t_cur.copy(), sig.diff.copy(), disp[:, 0].copy())


def write_evidence(path: Path, evidence: Evidence) -> None:
    """DATASET/sync/<session>.parquet: t_ns, image_motion, mocap_speed (one row per frame)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    evidence.to_frame().to_parquet(tmp, index=False)
    tmp.replace(path)
