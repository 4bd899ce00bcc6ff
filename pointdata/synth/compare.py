"""Compare ingested labels with a synthetic session's truth.parquet."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..geometry import angle_between_deg, direction_from_yaw_pitch


@dataclass(frozen=True)
class LabelError:
    """Label error of one session's samples against its truth (over frames labelled in both)."""

    frames: int
    truth_labelled: int
    labelled: int
    agree: int  # frames where label_ok equals the truth's
    pos_mean_mm: float
    pos_max_mm: float
    yaw_max_deg: float
    pitch_max_deg: float
    dir_mean_deg: float
    dir_max_deg: float

    def as_row(self) -> dict:
        return self.__dict__.copy()


def compare_to_truth(samples: pd.DataFrame, session_dir: str | Path, session: str | None = None) -> LabelError:
    truth = pd.read_parquet(Path(session_dir) / "truth.parquet")
    s = samples if session is None else samples[samples["session"] == session]
    m = s.merge(truth, on="frame_index", suffixes=("", "_truth"), how="outer", indicator=True)
    both = (m["_merge"] == "both").to_numpy()
    ok = both & m["label_ok"].fillna(False).to_numpy(bool) & m["label_ok_truth"].fillna(False).to_numpy(bool)
    p = m.loc[ok, ["x_m", "y_m", "z_m"]].to_numpy(float)
    pt = m.loc[ok, ["x_m_truth", "y_m_truth", "z_m_truth"]].to_numpy(float)
    e = np.linalg.norm(p - pt, axis=1) * 1000
    d = direction_from_yaw_pitch(m.loc[ok, "yaw_deg"], m.loc[ok, "pitch_deg"])
    dt = direction_from_yaw_pitch(m.loc[ok, "yaw_deg_truth"], m.loc[ok, "pitch_deg_truth"])
    ang = angle_between_deg(d, dt)
    dyaw = (m.loc[ok, "yaw_deg"] - m.loc[ok, "yaw_deg_truth"] + 180) % 360 - 180
    dpitch = m.loc[ok, "pitch_deg"] - m.loc[ok, "pitch_deg_truth"]

    def mx(a) -> float:
        return float(np.max(np.abs(a))) if len(a) else float("nan")

    return LabelError(
        frames=int(len(truth)),
        truth_labelled=int(truth["label_ok"].sum()),
        labelled=int(s["label_ok"].sum()),
        agree=int((both & (m["label_ok"] == m["label_ok_truth"]).to_numpy()).sum()),
        pos_mean_mm=float(e.mean()) if len(e) else float("nan"),
        pos_max_mm=mx(e),
        yaw_max_deg=mx(dyaw),
        pitch_max_deg=mx(dpitch),
        dir_mean_deg=float(ang.mean()) if len(ang) else float("nan"),
        dir_max_deg=mx(ang),
    )
