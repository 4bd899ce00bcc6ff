"""Scoring pointing estimates (paper Table 5, Figures 12-14, Table 6) from a predictions table alone.

Per predicted sample i (truth from samples.parquet, prediction from predictions.parquet):

    e_pos_i   = |p_i - p~_i| (Euclidean, mm)
    e_yaw_i   = wrap(yaw~_i - yaw_i) into [-180, 180) deg;  e_pitch_i = pitch~_i - pitch_i
    e_dir_i   = angle between the true and predicted pointing directions (deg)

    position_rmse_mm = sqrt(mean e_pos^2)        position_std_mm = std(e_pos)   (population std)
    yaw_mae_deg      = mean |e_yaw|               yaw_std_deg     = std(|e_yaw|)
    pitch_mae_deg    = mean |e_pitch|             pitch_std_deg   = std(|e_pitch|)
    x/y/z_mae_mm     = mean |dx| ... (the paper's real-time session reports per axis)
    direction_mae_deg = mean e_dir

The paper's "a ± b" is read as (metric, std of the per-sample absolute error).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from ..geometry import angle_between_deg, direction_from_yaw_pitch

PRED_COLUMNS = ("x_m_pred", "y_m_pred", "z_m_pred", "yaw_deg_pred", "pitch_deg_pred")
TRUTH_COLUMNS = ("x_m", "y_m", "z_m", "yaw_deg", "pitch_deg")


def wrap_deg(a: np.ndarray) -> np.ndarray:
    """Angles into [-180, 180)."""
    return np.mod(np.asarray(a, dtype=float) + 180.0, 360.0) - 180.0


def _num(x: float) -> float | None:
    x = float(x)
    return x if np.isfinite(x) else None


def errors(truth: np.ndarray, pred: np.ndarray) -> dict[str, np.ndarray]:
    """(N, 5) truth and prediction [x, y, z (m), yaw, pitch (deg)] -> per-sample errors."""
    truth, pred = np.asarray(truth, float), np.asarray(pred, float)
    dp = (pred[:, :3] - truth[:, :3]) * 1000.0
    return {
        "pos_mm": np.linalg.norm(dp, axis=1), "dx_mm": dp[:, 0], "dy_mm": dp[:, 1], "dz_mm": dp[:, 2],
        "yaw_deg": wrap_deg(pred[:, 3] - truth[:, 3]), "pitch_deg": pred[:, 4] - truth[:, 4],
        "dir_deg": angle_between_deg(direction_from_yaw_pitch(truth[:, 3], truth[:, 4]),
                                     direction_from_yaw_pitch(pred[:, 3], pred[:, 4])),
    }


def constant_prediction(truth: np.ndarray) -> np.ndarray:
    """The trivial predictor of (N, 5) truth: every row its mean position, circular-mean yaw and mean pitch."""
    truth = np.asarray(truth, float)
    yaw = np.degrees(np.arctan2(np.sin(np.radians(truth[:, 3])).mean(), np.cos(np.radians(truth[:, 3])).mean()))
    return np.tile(np.r_[truth[:, :3].mean(0), yaw, truth[:, 4].mean()], (len(truth), 1))


def summarize(e: dict[str, np.ndarray]) -> dict[str, Any]:
    n = len(e["pos_mm"])
    if n == 0:
        return {"n": 0}
    ay, ap = np.abs(e["yaw_deg"]), np.abs(e["pitch_deg"])
    return {
        "n": int(n),
        "position_rmse_mm": _num(np.sqrt(np.mean(e["pos_mm"] ** 2))), "position_std_mm": _num(np.std(e["pos_mm"])),
        "position_mean_mm": _num(np.mean(e["pos_mm"])),
        "x_mae_mm": _num(np.mean(np.abs(e["dx_mm"]))), "y_mae_mm": _num(np.mean(np.abs(e["dy_mm"]))),
        "z_mae_mm": _num(np.mean(np.abs(e["dz_mm"]))),
        "yaw_mae_deg": _num(ay.mean()), "yaw_std_deg": _num(ay.std()),
        "pitch_mae_deg": _num(ap.mean()), "pitch_std_deg": _num(ap.std()),
        "direction_mae_deg": _num(np.mean(e["dir_deg"])),
    }


def join_truth(done: pd.DataFrame, samples: pd.DataFrame) -> tuple[np.ndarray, np.ndarray, pd.DataFrame]:
    """(truth (N, 5), prediction (N, 5), the samples' rows in the predictions' order). Predicted samples
    must be in P (label_ok)."""
    s = samples.set_index("sample_id")
    ids = done["sample_id"].tolist()
    unknown = [i for i in ids if i not in s.index]
    if unknown:
        raise ValueError(f"{len(unknown)} predicted samples are not in the dataset, e.g. {unknown[0]}")
    rows = s.loc[ids]
    not_p = rows.index[~rows["label_ok"].astype(bool).to_numpy()]
    if len(not_p):
        raise ValueError(f"{len(not_p)} predicted samples have no valid pointing label (not in P), e.g. {not_p[0]}")
    truth = rows[list(TRUTH_COLUMNS)].apply(pd.to_numeric, errors="coerce").to_numpy(float)
    pred = done[list(PRED_COLUMNS)].apply(pd.to_numeric, errors="coerce").to_numpy(float)
    return truth, pred, rows.reset_index()
