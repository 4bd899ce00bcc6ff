"""Camera intrinsics from views of a calibration board (OpenCV calibrateCamera), with view screening.

Each image is screened before it is used: board not found, too few corners (ChArUco), blurred
(edge width above ``max_blur_px``), board too small in the image. After a first calibration,
views whose reprojection RMS is far above the others are dropped and the calibration is redone.
The result reports the RMS per view, the coverage of the image by board corners, and the
standard deviations OpenCV estimates for fx, fy, cx, cy.

Convention: OpenCV pinhole + distortion (k1 k2 p1 p2 k3 [k4 k5 k6]), pixel centres at integers;
the intrinsics are those of the images as given (the recorded size), as session.toml [camera] wants.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Iterable

import cv2
import numpy as np

from ..session import CameraIntrinsics
from .board import BoardSpec, Detection, blur_width_px
from .errors import CalibrationError

MODELS = {
    "pinhole": cv2.CALIB_FIX_K1 | cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST,
    "k1": cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST,
    "k1k2": cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST,
    "k1k2p1p2": cv2.CALIB_FIX_K3,
    "k1k2p1p2k3": 0,
    "rational": cv2.CALIB_RATIONAL_MODEL,
}
COVERAGE_GRID = (8, 6)  # cells across, down
RECORD_HINT = ("record {n}+ sharp views of the whole board, tilted 20-45 degrees in different directions, "
               "at different distances, with the board reaching every part of the image (corners included)")


@dataclass
class ViewResult:
    """One input image. ``status``: 'used', or why not: 'no board', 'too few corners', 'blurred',
    'too small', 'outlier', 'not needed' (beyond max_views)."""

    name: str
    status: str
    corners: int = 0
    blur_px: float = float("nan")
    area_frac: float = float("nan")  # board hull area / image area
    rms_px: float = float("nan")  # reprojection RMS with the final intrinsics (used and outlier views)
    tilt_deg: float = float("nan")  # angle between board normal and optical axis
    detection: Detection | None = field(default=None, repr=False)
    residuals: np.ndarray | None = field(default=None, repr=False)  # (K, 2) detected - projected, px

    def to_dict(self) -> dict:
        f = lambda v: None if v is None or not np.isfinite(v) else round(float(v), 4)  # noqa: E731
        return {"name": self.name, "status": self.status, "corners": self.corners, "blur_px": f(self.blur_px),
                "area_frac": f(self.area_frac), "rms_px": f(self.rms_px), "tilt_deg": f(self.tilt_deg)}


@dataclass
class IntrinsicsResult:
    camera: CameraIntrinsics
    rms_px: float  # over all corners of the used views
    views: list[ViewResult]
    coverage: float  # fraction of COVERAGE_GRID cells holding at least one used corner
    std: dict[str, float]  # 1-sigma of fx, fy, cx, cy (px) as OpenCV estimates them
    board: BoardSpec
    model: str
    warnings: list[str]

    @property
    def used(self) -> list[ViewResult]:
        return [v for v in self.views if v.status == "used"]

    def counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for v in self.views:
            out[v.status] = out.get(v.status, 0) + 1
        return out

    def summary(self) -> str:
        c = self.camera
        counts = ", ".join(f"{k}: {v}" for k, v in sorted(self.counts().items()))
        lines = [
            f"board {self.board}, model {self.model}, {c.width}x{c.height} px",
            f"views: {len(self.views)} ({counts})",
            f"fx {c.fx:.2f} fy {c.fy:.2f} cx {c.cx:.2f} cy {c.cy:.2f} "
            f"(1-sigma {self.std['fx']:.2f} {self.std['fy']:.2f} {self.std['cx']:.2f} {self.std['cy']:.2f} px)",
            "distortion " + " ".join(f"{v:.5f}" for v in c.distortion),
            f"reprojection RMS {self.rms_px:.3f} px; coverage {100 * self.coverage:.0f}% of the image "
            f"({COVERAGE_GRID[0]}x{COVERAGE_GRID[1]} cells)",
        ]
        lines += [f"warning: {w}" for w in self.warnings]
        return "\n".join(lines)

    def to_dict(self) -> dict:
        c = self.camera
        return {
            "board": str(self.board), "model": self.model, "rms_px": self.rms_px, "coverage": self.coverage,
            "camera": {"width": c.width, "height": c.height, "fx": c.fx, "fy": c.fy, "cx": c.cx, "cy": c.cy,
                       "distortion": list(c.distortion)},
            "std_px": self.std, "warnings": self.warnings, "counts": self.counts(),
            "views": [v.to_dict() for v in self.views],
        }


def _hull_area(uv: np.ndarray) -> float:
    return float(cv2.contourArea(cv2.convexHull(uv.astype(np.float32)))) if len(uv) >= 3 else 0.0


def screen_view(name: str, img: np.ndarray, board: BoardSpec, *, max_blur_px: float, min_area_frac: float
                ) -> ViewResult:
    """Detect the board in one image and decide whether the view is usable (status 'used' if so)."""
    gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.ndim == 3 else img
    det = board.detect(gray)
    if det is None:
        return ViewResult(name, "no board")
    v = ViewResult(name, "used", corners=len(det.ids), detection=det)
    v.area_frac = _hull_area(det.uv) / float(gray.shape[0] * gray.shape[1])
    v.blur_px = blur_width_px(gray, det)
    if len(det.ids) < board.min_corners or (board.kind == "charuco" and _collinear(board, det)):
        v.status = "too few corners"
    elif np.isfinite(v.blur_px) and v.blur_px > max_blur_px:
        v.status = "blurred"
    elif v.area_frac < min_area_frac:
        v.status = "too small"
    return v


def _collinear(board: BoardSpec, det: Detection) -> bool:
    obj = board.object_points()[det.ids][:, :2]
    if len(obj) < 4:
        return True
    s = np.linalg.svd(obj - obj.mean(axis=0), compute_uv=False)
    return bool(s[1] < 1e-6 * max(s[0], 1e-12) or s[1] / np.sqrt(len(obj)) < 0.5 * board.square_m)


def calibrate_intrinsics(
    images: Iterable[tuple[str, np.ndarray]],
    board: BoardSpec,
    *,
    model: str = "k1k2p1p2",
    max_blur_px: float = 3.0,
    min_area_frac: float = 0.01,
    min_views: int = 6,
    max_views: int = 40,
    outlier_factor: float = 3.0,
    progress: Callable[[int], None] | None = None,
) -> IntrinsicsResult:
    """Calibrate from ``(name, image)`` pairs (see :func:`pointdata.calibrate.images.iter_images`).

    Raises :class:`CalibrationError` when fewer than ``min_views`` views are usable, when every view
    faces the camera squarely (focal length undetermined), or when the images differ in size.
    """
    if model not in MODELS:
        raise CalibrationError(f"unknown distortion model {model!r} (known: {', '.join(MODELS)})", item="--model")
    views: list[ViewResult] = []
    size: tuple[int, int] | None = None
    for name, img in images:
        wh = (img.shape[1], img.shape[0])
        if size is None:
            size = wh
        elif wh != size:
            raise CalibrationError(f"image is {wh[0]}x{wh[1]} but the first was {size[0]}x{size[1]}; "
                                   "calibrate one camera resolution at a time", item=name)
        views.append(screen_view(name, img, board, max_blur_px=max_blur_px, min_area_frac=min_area_frac))
        if progress:
            progress(1)
    if size is None:
        raise CalibrationError("no images given")
    return calibrate_views(views, board, size, model=model, min_views=min_views, max_views=max_views,
                           outlier_factor=outlier_factor)


def calibrate_views(views: list[ViewResult], board: BoardSpec, size: tuple[int, int], *, model: str = "k1k2p1p2",
                    min_views: int = 6, max_views: int = 40, outlier_factor: float = 3.0) -> IntrinsicsResult:
    """Calibrate from screened views (status 'used' ones are used); ``size`` is (width, height) px.

    The second half of :func:`calibrate_intrinsics`, for detections made elsewhere.
    """
    if model not in MODELS:
        raise CalibrationError(f"unknown distortion model {model!r} (known: {', '.join(MODELS)})", item="--model")
    usable = [v for v in views if v.status == "used"]
    if len(usable) > max_views:  # keep an even spread through the recording
        keep = set(np.round(np.linspace(0, len(usable) - 1, max_views)).astype(int).tolist())
        for i, v in enumerate(usable):
            if i not in keep:
                v.status = "not needed"
        usable = [v for v in views if v.status == "used"]
    if len(usable) < min_views:
        counts = ", ".join(f"{k}: {n}" for k, n in sorted(_count(views).items()))
        raise CalibrationError(f"only {len(usable)} of {len(views)} images are usable views of {board} ({counts}); "
                               + RECORD_HINT.format(n=max(min_views, 10)))

    flags = MODELS[model]
    res = _run(usable, board, size, flags)
    per = res["per_view"]
    limit = max(outlier_factor * float(np.median(per)), 1.0)
    bad = [v for v, e in zip(usable, per) if e > limit]
    if bad and len(usable) - len(bad) >= min_views:
        for v in bad:
            v.status = "outlier"
        usable = [v for v in usable if v.status == "used"]
        res = _run(usable, board, size, flags)

    k, dist = res["K"], res["dist"]
    # residuals and tilts of used and outlier views with the final model
    all_res = []
    for v in views:
        if v.status not in ("used", "outlier"):
            continue
        obj = board.object_points()[v.detection.ids].astype(np.float64)
        ok, rvec, tvec = cv2.solvePnP(obj, v.detection.uv, k, dist)
        proj, _ = cv2.projectPoints(obj, rvec, tvec, k, dist)
        v.residuals = v.detection.uv - proj.reshape(-1, 2)
        v.rms_px = float(np.sqrt(np.mean(np.sum(v.residuals ** 2, axis=1))))
        normal = cv2.Rodrigues(rvec)[0][:, 2]
        v.tilt_deg = float(np.degrees(np.arccos(min(1.0, abs(normal[2])))))
        if v.status == "used":
            all_res.append(v.residuals)
    used = [v for v in views if v.status == "used"]
    tilts = np.array([v.tilt_deg for v in used])
    if np.nanmax(tilts) < 10.0:
        raise CalibrationError(f"every usable view faces the camera squarely (largest tilt {np.nanmax(tilts):.1f} "
                               "degrees): the focal length is not determined; " + RECORD_HINT.format(n=10))
    n_dist = 8 if model == "rational" else 5
    d = tuple(float(x) for x in np.asarray(dist).ravel()[:n_dist])
    cam = CameraIntrinsics(size[0], size[1], float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2]), d)
    coverage = image_coverage([v.detection.uv for v in used], size)
    std = {key: float(s) for key, s in zip(("fx", "fy", "cx", "cy"), res["std"][:4])}
    rms = float(np.sqrt(np.mean(np.sum(np.concatenate(all_res) ** 2, axis=1))))
    warnings = []
    if coverage < 0.6:
        warnings.append(f"the board covered only {100 * coverage:.0f}% of the image: distortion near the edges is "
                        "extrapolated; add views with the board in the image corners")
    if np.nanmedian(tilts) < 15.0:
        warnings.append(f"median board tilt {np.nanmedian(tilts):.0f} degrees: tilt the board more (20-45) for "
                        "a well-determined focal length")
    if rms > 1.0:
        warnings.append(f"reprojection RMS {rms:.2f} px is high: check the board spec (square size, inner corners) "
                        "and that the board is flat")
    if std["fx"] > 0.01 * cam.fx:
        warnings.append(f"focal length uncertain (1-sigma {std['fx']:.1f} px): add tilted views")
    return IntrinsicsResult(cam, rms, views, coverage, std, board, model, warnings)


def _count(views: list[ViewResult]) -> dict[str, int]:
    out: dict[str, int] = {}
    for v in views:
        out[v.status] = out.get(v.status, 0) + 1
    return out


def _run(views: list[ViewResult], board: BoardSpec, size: tuple[int, int], flags: int) -> dict:
    obj_all = board.object_points()
    obj = [obj_all[v.detection.ids].astype(np.float32).reshape(-1, 1, 3) for v in views]
    img = [v.detection.uv.astype(np.float32).reshape(-1, 1, 2) for v in views]
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-10)
    try:
        rms, k, dist, rvecs, tvecs, std_int, _, per = cv2.calibrateCameraExtended(
            obj, img, size, None, None, flags=flags, criteria=crit)
    except cv2.error as err:
        raise CalibrationError(f"OpenCV calibration failed ({err.msg.strip() if hasattr(err, 'msg') else err}); "
                               + RECORD_HINT.format(n=10)) from err
    return {"K": k, "dist": dist, "std": np.asarray(std_int).ravel(), "per_view": np.asarray(per).ravel()}


def image_coverage(uvs: list[np.ndarray], size: tuple[int, int], grid: tuple[int, int] = COVERAGE_GRID) -> float:
    """Fraction of a ``grid`` (cells across, down) of the image that holds at least one corner."""
    occ = coverage_cells(uvs, size, grid)
    return float(occ.mean())


def coverage_cells(uvs: list[np.ndarray], size: tuple[int, int], grid: tuple[int, int] = COVERAGE_GRID) -> np.ndarray:
    """(down, across) bool: which cells of the image hold at least one corner."""
    occ = np.zeros((grid[1], grid[0]), bool)
    w, h = size
    for uv in uvs:
        cx = np.clip((uv[:, 0] + 0.5) / w * grid[0], 0, grid[0] - 1).astype(int)
        cy = np.clip((uv[:, 1] + 0.5) / h * grid[1], 0, grid[1] - 1).astype(int)
        occ[cy, cx] = True
    return occ
