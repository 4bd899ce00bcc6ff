"""Calibration reports: a JSON record and a PNG picture per tool (drawn with OpenCV, no plotting deps).

- intrinsics: the image area with the coverage grid (cells the board reached are tinted green,
  the others red), every used corner, and its residual drawn as a line magnified so the median
  residual is ~8 px long; below, the RMS of each view (green used, red outlier, grey rejected).
- extrinsic: per view, the reprojection RMS of the MoCap-placed corners (px) and the board-pose
  disagreement (mm); one view with detected corners (green) and MoCap-predicted corners (red).
- fingertip: pivot residual (mm) and aim residual (deg) over time.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from .intrinsics import COVERAGE_GRID, IntrinsicsResult, coverage_cells

GREEN, RED, GREY, BLUE, BLACK, WHITE = (60, 170, 60), (50, 50, 220), (150, 150, 150), (200, 120, 40), (0, 0, 0), \
    (255, 255, 255)
FONT = cv2.FONT_HERSHEY_SIMPLEX


def _text(img, s, org, scale=0.45, color=BLACK, thick=1):
    cv2.putText(img, s, (int(org[0]), int(org[1])), FONT, scale, color, thick, cv2.LINE_AA)


def bar_chart(values, colors, title: str, unit: str, width: int = 800, height: int = 200, labels=None,
              limit: float | None = None) -> np.ndarray:
    """A bar per value (NaN: an empty slot, labelled 'x'), y axis from 0 to max, optional limit line."""
    img = np.full((height, width, 3), 255, np.uint8)
    vals = np.asarray(values, float)
    top = float(np.nanmax(vals)) if np.isfinite(vals).any() else 1.0
    if limit is not None:
        top = max(top, limit)
    top = top * 1.15 if top > 0 else 1.0
    x0, x1, y0, y1 = 55, width - 10, 28, height - 22
    cv2.rectangle(img, (x0, y0), (x1, y1), GREY, 1)
    _text(img, f"{title} [{unit}]", (x0, 18))
    for k in range(3):
        v = top * k / 2
        y = y1 - (y1 - y0) * k / 2
        _text(img, f"{v:.2g}", (4, y + 4), 0.38)
    n = max(len(vals), 1)
    bw = (x1 - x0) / n
    for i, (v, c) in enumerate(zip(vals, colors)):
        xa, xb = int(x0 + i * bw + 1), int(x0 + (i + 1) * bw - 1)
        if np.isfinite(v):
            cv2.rectangle(img, (xa, int(y1 - (y1 - y0) * v / top)), (max(xa, xb), y1), c, -1)
        else:
            _text(img, "x", ((xa + xb) / 2 - 4, y1 - 4), 0.35, c)
        if labels is not None and n <= 40:
            _text(img, str(labels[i]), (xa, height - 6), 0.3)
    if limit is not None:
        y = int(y1 - (y1 - y0) * limit / top)
        cv2.line(img, (x0, y), (x1, y), RED, 1)
    return img


def line_plot(t: np.ndarray, y: np.ndarray, title: str, unit: str, width: int = 800, height: int = 200) -> np.ndarray:
    img = np.full((height, width, 3), 255, np.uint8)
    x0, x1, y0, y1 = 55, width - 10, 28, height - 22
    cv2.rectangle(img, (x0, y0), (x1, y1), GREY, 1)
    _text(img, f"{title} [{unit}]", (x0, 18))
    if len(t) == 0:
        return img
    top = float(np.max(y)) * 1.15 or 1.0
    for k in range(3):
        _text(img, f"{top * k / 2:.2g}", (4, y1 - (y1 - y0) * k / 2 + 4), 0.38)
    ts = (t - t[0]) / max(float(t[-1] - t[0]), 1e-9)
    pts = np.column_stack([x0 + ts * (x1 - x0), y1 - (y1 - y0) * y / top]).astype(np.int32)
    cv2.polylines(img, [pts], False, BLUE, 1, cv2.LINE_AA)
    _text(img, f"{(t[-1] - t[0]) / 1e9:.1f} s", (x1 - 50, height - 6), 0.38)
    return img


def _stack(panels: list[np.ndarray]) -> np.ndarray:
    w = max(p.shape[1] for p in panels)
    padded = [np.pad(p, ((0, 0), (0, w - p.shape[1]), (0, 0)), constant_values=255) for p in panels]
    return np.vstack(padded)


def intrinsics_figure(res: IntrinsicsResult) -> np.ndarray:
    c = res.camera
    scale = max(1.0, 800 / c.width)
    W, H = int(round(c.width * scale)), int(round(c.height * scale))
    img = np.full((H, W, 3), 245, np.uint8)
    used = res.used
    cells = coverage_cells([v.detection.uv for v in used], (c.width, c.height))
    gx, gy = COVERAGE_GRID
    tint = img.copy()
    for j in range(gy):
        for i in range(gx):
            col = (200, 235, 200) if cells[j, i] else (200, 200, 245)
            cv2.rectangle(tint, (int(i * W / gx), int(j * H / gy)), (int((i + 1) * W / gx), int((j + 1) * H / gy)),
                          col, -1)
    img = cv2.addWeighted(tint, 0.8, img, 0.2, 0)
    for i in range(1, gx):
        cv2.line(img, (int(i * W / gx), 0), (int(i * W / gx), H), GREY, 1)
    for j in range(1, gy):
        cv2.line(img, (0, int(j * H / gy)), (W, int(j * H / gy)), GREY, 1)
    res_all = np.concatenate([v.residuals for v in used]) if used else np.zeros((0, 2))
    med = float(np.median(np.linalg.norm(res_all, axis=1))) if len(res_all) else 0.0
    mag = 8.0 / med if med > 0 else 1.0
    for v in used:
        for (u, w_), r in zip(v.detection.uv, v.residuals):
            p = (int(round(u * scale)), int(round(w_ * scale)))
            q = (int(round((u + mag * r[0]) * scale)), int(round((w_ + mag * r[1]) * scale)))
            cv2.line(img, p, q, RED, 1, cv2.LINE_AA)
            cv2.circle(img, p, 2, BLUE, -1)
    _text(img, f"{len(used)} views, RMS {res.rms_px:.3f} px, coverage {100 * res.coverage:.0f}%, "
               f"residuals x{mag:.0f}", (8, 18), 0.5)
    colors = [GREEN if v.status == "used" else RED if v.status == "outlier" else GREY for v in res.views]
    rms = [v.rms_px for v in res.views]
    bars = bar_chart(rms, colors, "reprojection RMS per view (green used, red outlier, grey/x rejected)", "px",
                     width=W, labels=list(range(len(res.views))))
    return _stack([img, bars])


def extrinsic_figure(res, board, camera, frame_image: np.ndarray | None = None) -> np.ndarray:
    from .extrinsic import predicted_board_in_optical

    views = res.views
    panels = [
        bar_chart([v.rms_px for v in views], [GREEN] * len(views),
                  "reprojection of MoCap-placed board corners, per view", "px", labels=[v.frame for v in views]),
        bar_chart([v.board_err_mm for v in views], [BLUE] * len(views),
                  "board centre: camera chain vs MoCap, per view", "mm", labels=[v.frame for v in views]),
    ]
    if frame_image is not None and views:
        from .geometry import T_from_pose

        X = T_from_pose(np.array(res.optical_in_camera_body.translation_m),
                        np.array(res.optical_in_camera_body.rotation_xyzw))
        Z = T_from_pose(np.array(res.board_in_board_body.translation_m), np.array(res.board_in_board_body.rotation_xyzw))
        v = views[len(views) // 2]
        T = predicted_board_in_optical([v], X, Z)[0]
        obj = board.object_points()[v.detection.ids]
        proj, _ = cv2.projectPoints(obj, cv2.Rodrigues(T[:3, :3])[0], T[:3, 3], camera.matrix,
                                    np.array(camera.distortion, float))
        img = frame_image if frame_image.ndim == 3 else cv2.cvtColor(frame_image, cv2.COLOR_GRAY2BGR)
        s = max(1.0, 800 / img.shape[1])
        img = cv2.resize(img, None, fx=s, fy=s, interpolation=cv2.INTER_NEAREST)
        for (a, b), (c, d) in zip(v.detection.uv, proj.reshape(-1, 2)):
            cv2.circle(img, (int(a * s), int(b * s)), 4, GREEN, 1, cv2.LINE_AA)
            cv2.drawMarker(img, (int(c * s), int(d * s)), RED, cv2.MARKER_CROSS, 8, 1)
        _text(img, f"frame {v.frame}: detected (green) vs MoCap-predicted (red), RMS {v.rms_px:.2f} px", (8, 18),
              0.5, WHITE, 2)
        _text(img, f"frame {v.frame}: detected (green) vs MoCap-predicted (red), RMS {v.rms_px:.2f} px", (8, 18),
              0.5, BLACK, 1)
        panels.append(img)
    return _stack(panels)


def fingertip_figure(pivot=None, axis=None) -> np.ndarray:
    panels = []
    if pivot is not None:
        panels.append(line_plot(pivot.t_ns.astype(float), pivot.residuals_mm,
                                f"pivot residual |R p + t - c|, RMS {pivot.rms_mm:.3f} mm", "mm"))
    if axis is not None:
        panels.append(line_plot(axis.t_ns.astype(float), axis.residuals_deg,
                                f"aim residual (angle to the target), RMS {axis.rms_deg:.3f} deg", "deg"))
    return _stack(panels) if panels else np.full((10, 10, 3), 255, np.uint8)


def write_report(folder: str | Path, name: str, record: dict, figure: np.ndarray | None) -> list[Path]:
    """Write ``folder/name.json`` (and ``folder/name.png``); returns the paths written."""
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / f"{name}.json"]
    paths[0].write_text(json.dumps(record, indent=2, default=_json_default) + "\n", encoding="utf-8")
    if figure is not None:
        paths.append(out / f"{name}.png")
        cv2.imwrite(str(paths[1]), figure)
    return paths


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, tuple):
        return list(o)
    raise TypeError(type(o).__name__)
