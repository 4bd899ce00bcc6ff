"""Calibration boards: parse a spec, give the 3D corner points, detect them, draw a texture.

Convention (board frame): the board plane is z = 0, x along the board's columns, y along its rows,
z = x cross y (pointing *into* the board, away from a camera that sees its printed face); metres.
- checkerboard ``COLSxROWS`` counts *inner* corners (OpenCV's patternSize); the origin is the first
  inner corner, corner k = (k % COLS, k // COLS) * square.
- ChArUco ``SXxSY`` counts *squares* (OpenCV's CharucoBoard size); the origin is the board's outer
  top-left corner (OpenCV's charuco object points), corner ids as OpenCV numbers them.
Image points use OpenCV's pixel convention: pixel centres at integer coordinates.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .errors import CalibrationError

DEFAULT_DICTIONARY = "DICT_5X5_100"


@dataclass(frozen=True)
class BoardSpec:
    """A calibration board. ``cols`` x ``rows``: inner corners (checkerboard) or squares (charuco)."""

    kind: str  # "checkerboard" | "charuco"
    cols: int
    rows: int
    square_m: float
    marker_m: float = 0.0  # charuco only
    dictionary: str = DEFAULT_DICTIONARY  # charuco only

    def __str__(self) -> str:
        if self.kind == "checkerboard":
            return f"checkerboard:{self.cols}x{self.rows}:{self.square_m:g}"
        return f"charuco:{self.cols}x{self.rows}:{self.square_m:g}:{self.marker_m:g}:{self.dictionary}"

    @property
    def corner_grid(self) -> tuple[int, int]:
        """(columns, rows) of inner corners."""
        return (self.cols, self.rows) if self.kind == "checkerboard" else (self.cols - 1, self.rows - 1)

    @property
    def n_corners(self) -> int:
        c, r = self.corner_grid
        return c * r

    @property
    def min_corners(self) -> int:
        """Fewest corners a usable view must show (all of them for a checkerboard)."""
        return self.n_corners if self.kind == "checkerboard" else max(6, self.n_corners // 4)

    def object_points(self) -> np.ndarray:
        """(n_corners, 3) corner positions in the board frame (metres), indexed by corner id."""
        if self.kind == "charuco":
            return np.asarray(self._cv_board().getChessboardCorners(), dtype=float).reshape(-1, 3)
        c, r = self.corner_grid
        k = np.arange(c * r)
        return np.column_stack([(k % c) * self.square_m, (k // c) * self.square_m, np.zeros(c * r)])

    def outline(self) -> np.ndarray:
        """(4, 3) outer corners of the printed pattern in the board frame (for drawing)."""
        s = self.square_m
        if self.kind == "checkerboard":
            x0, y0, x1, y1 = -s, -s, self.cols * s, self.rows * s
        else:
            x0, y0, x1, y1 = 0.0, 0.0, self.cols * s, self.rows * s
        return np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]], dtype=float)

    def _cv_board(self):
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard((self.cols, self.rows), self.square_m, self.marker_m, d)

    # ---- detection ------------------------------------------------------------------------------
    def detect(self, gray: np.ndarray) -> Detection | None:
        """Find the board's corners in a grayscale uint8 image; None when not found (or too few)."""
        if gray.ndim == 3:
            gray = cv2.cvtColor(gray, cv2.COLOR_BGR2GRAY)
        if self.kind == "checkerboard":
            ok, corners = cv2.findChessboardCornersSB(
                gray, self.corner_grid, flags=cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE
                | cv2.CALIB_CB_ACCURACY)
            if not ok or corners is None:
                return None
            return Detection(np.arange(self.n_corners), corners.reshape(-1, 2).astype(float))
        det = _charuco_detector(self)
        corners, ids, _, _ = det.detectBoard(gray)
        if ids is None or len(ids) < self.min_corners:
            return None
        return Detection(ids.ravel().astype(int), corners.reshape(-1, 2).astype(float))

    # ---- drawing (synthetic images) -------------------------------------------------------------
    def texture(self, px_per_square: int = 64) -> tuple[np.ndarray, float, np.ndarray]:
        """The printed board as a grayscale image: (image, px_per_m, origin_px).

        A board point (x, y) in metres sits at pixel-centre coordinates ``origin_px + px_per_m * (x, y)``.
        One square of white margin surrounds the pattern.
        """
        q = int(px_per_square)
        ppm = q / self.square_m
        if self.kind == "checkerboard":
            nx, ny = self.cols + 1, self.rows + 1  # squares
            img = np.full(((ny + 2) * q, (nx + 2) * q), 255, np.uint8)
            for j in range(ny):
                for i in range(nx):
                    if (i + j) % 2 == 0:
                        img[(j + 1) * q:(j + 2) * q, (i + 1) * q:(i + 2) * q] = 0
            origin = np.array([2 * q - 0.5, 2 * q - 0.5])  # first inner corner: two squares in
            return img, ppm, origin
        img = self._cv_board().generateImage((self.cols * q + 2 * q, self.rows * q + 2 * q), marginSize=q,
                                             borderBits=1)
        return img, ppm, np.array([q - 0.5, q - 0.5])


@dataclass(frozen=True)
class Detection:
    """Corners found in one image: ``ids`` (K,) index :meth:`BoardSpec.object_points`; ``uv`` (K, 2) px."""

    ids: np.ndarray
    uv: np.ndarray


_DETECTORS: dict[str, object] = {}


def _charuco_detector(spec: BoardSpec):
    key = str(spec)
    if key not in _DETECTORS:
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        _DETECTORS[key] = cv2.aruco.CharucoDetector(spec._cv_board(), cv2.aruco.CharucoParameters(), params)
    return _DETECTORS[key]


def parse_board(text: str) -> BoardSpec:
    """``checkerboard:9x6:0.025`` (inner corners, square m) or ``charuco:7x5:0.04:0.03[:DICT_5X5_100]``
    (squares, square m, marker m, OpenCV dictionary name)."""
    parts = text.strip().split(":")
    example = "checkerboard:9x6:0.025 or charuco:7x5:0.04:0.03:DICT_5X5_100"
    try:
        kind = parts[0].lower()
        cols, rows = (int(v) for v in parts[1].lower().split("x"))
        square = float(parts[2])
        if kind == "checkerboard" and len(parts) == 3:
            spec = BoardSpec("checkerboard", cols, rows, square)
        elif kind == "charuco" and len(parts) in (4, 5):
            spec = BoardSpec("charuco", cols, rows, square, float(parts[3]),
                             parts[4].upper() if len(parts) == 5 else DEFAULT_DICTIONARY)
        else:
            raise ValueError
    except (ValueError, IndexError):
        raise CalibrationError(f"bad board spec {text!r}; expected {example}", item="--board") from None
    if cols < 2 or rows < 2 or not square > 0:
        raise CalibrationError(f"bad board spec {text!r}: need at least 2x2 and a square size > 0", item="--board")
    if spec.kind == "charuco":
        if not 0 < spec.marker_m < spec.square_m:
            raise CalibrationError(f"bad board spec {text!r}: marker size must be > 0 and < square size",
                                   item="--board")
        if not hasattr(cv2.aruco, spec.dictionary):
            raise CalibrationError(f"unknown ArUco dictionary {spec.dictionary!r} (e.g. DICT_4X4_50, DICT_5X5_100)",
                                   item="--board")
        if cols < 3 or rows < 3:
            raise CalibrationError(f"bad board spec {text!r}: a ChArUco board needs at least 3x3 squares",
                                   item="--board")
    return spec


def blur_width_px(gray: np.ndarray, det: Detection) -> float:
    """Median edge width (px) around the detected corners: contrast / steepest gradient.

    A sharp edge gives about 1-1.5 px; a Gaussian blur of sigma s adds about 2.5 s. Works for both
    board kinds (no full grid needed).
    """
    g = gray.astype(np.float32)
    gx = cv2.Scharr(g, cv2.CV_32F, 1, 0) / 32.0  # Scharr responds 32 to a unit (1 per px) gradient
    gy = cv2.Scharr(g, cv2.CV_32F, 0, 1) / 32.0
    mag = np.sqrt(gx * gx + gy * gy)
    uv = det.uv
    if len(uv) >= 2:
        dmin = np.sort(np.linalg.norm(uv[:, None] - uv[None], axis=2), axis=1)[:, 1]
        spacing = float(np.median(dmin))
    else:
        spacing = 20.0
    r = int(np.clip(0.35 * spacing, 3, 25))
    h, w = g.shape
    widths = []
    for u, v in uv:
        x, y = int(round(u)), int(round(v))
        x0, x1, y0, y1 = max(0, x - r), min(w, x + r + 1), max(0, y - r), min(h, y + r + 1)
        patch, gpatch = g[y0:y1, x0:x1], mag[y0:y1, x0:x1]
        if patch.size < 9:
            continue
        lo, hi = np.percentile(patch, [5, 95])
        gmax = float(np.percentile(gpatch, 98))
        if gmax > 1e-3 and hi - lo > 10:
            widths.append((hi - lo) / gmax)
    return float(np.median(widths)) if widths else float("nan")
