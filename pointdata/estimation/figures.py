"""Figures of an estimation evaluation: error by distance (paper Figure 12) and polar plots of the yaw and
pitch error against the true angle (Figures 13-14). matplotlib, Agg backend, PNG."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .metrics import errors


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def estimation_figures(truth: np.ndarray, pred: np.ndarray, out: Path) -> list[tuple[Path, str]]:
    """Write estimation_distance.png, estimation_yaw_polar.png, estimation_pitch_polar.png under ``out``."""
    plt = _plt()
    e = errors(truth, pred)
    dist = np.linalg.norm(truth[:, :3], axis=1)
    made = []
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(6, 6), sharex=True)
    a1.scatter(dist, np.abs(e["yaw_deg"]), s=6, label="|yaw error|")
    a1.scatter(dist, np.abs(e["pitch_deg"]), s=6, label="|pitch error|")
    a1.set_ylabel("error (deg)")
    a1.legend()
    a2.scatter(dist, e["pos_mm"], s=6, color="tab:green")
    a2.set_ylabel("position error (mm)")
    a2.set_xlabel("true distance from the camera (m)")
    fig.suptitle("estimation error against distance (paper Figure 12)")
    fig.tight_layout()
    p = out / "estimation_distance.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    made.append((p, "yaw, pitch and position error against distance"))
    for k, name, fig_no in ((3, "yaw", 13), (4, "pitch", 14)):
        fig = plt.figure(figsize=(5, 5))
        ax = fig.add_subplot(projection="polar")
        ax.scatter(np.radians(truth[:, k]), np.abs(e[f"{name}_deg"]), s=6)
        ax.set_title(f"|{name} error| (deg, radius) against the true {name} (angle); paper Figure {fig_no}", fontsize=9)
        if name == "pitch":
            ax.set_thetamin(-90)
            ax.set_thetamax(90)
        p = out / f"estimation_{name}_polar.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        made.append((p, f"{name} error against the true {name}"))
    return made
