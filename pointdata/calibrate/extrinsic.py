"""``optical_in_camera_body`` from a board that the camera sees and the MoCap tracks.

Model (docs/CONVENTIONS.md naming, ``A_in_B`` maps A coordinates into B). For every view i:

    T_camera_body_in_world(i) @ X @ B_i = T_board_body_in_world(i) @ Z
    X = optical_in_camera_body (unknown), Z = board_in_board_body (unknown, or known),
    B_i = board_in_optical (PnP of the detected corners), A_i = inv(T_board_body_in_world) @ T_camera_body_in_world

so ``A_i @ X @ B_i = Z``: OpenCV's eye-in-hand problem (``calibrateHandEye``: gripper = camera body,
base = board body, cam = optical frame, target = board). The best hand-eye solution initialises a
bundle adjustment (Levenberg-Marquardt, Huber loss) of X and Z that minimises the reprojection of
the board corners, placed through the MoCap chain (``inv(X) @ inv(A_i) @ Z``), into the images,
together with a small correction of each MoCap pose A_i weighed by the MoCap's noise (errors in
variables: 0.1 deg of MoCap rotation noise moves the board by ~1 px, and would otherwise be
forced into X). With ``board_in_body`` known (a board whose markers sit at surveyed board points), Z is
fixed and only X is solved (then one rotation axis is enough). A board fixed in the world with no
track of its own is the same problem with board body = world.

Frames are used only while camera and board hold still relative to each other (``max_speed_*``),
so latency errors do not matter; exposure times follow docs/CONVENTIONS.md "Time alignment".
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Iterable

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from ..geometry import optical_in_world
from ..session import CameraIntrinsics, RigidTransform, SyncConfig
from ..sources.base import Frame, PoseTrack
from ..sync import interpolate
from .board import BoardSpec, Detection
from .errors import CalibrationError
from .geometry import T_from_pose, T_from_vec, T_to_pose, inv_T, make_T, mean_T, rotation_angle_deg, \
    rotation_spread_deg, vec_from_T

RECORD_HINT = ("record {n}+ still views: hold the camera still for a second at each of 8-15 places around the "
               "board, turning it about two different axes (left-right and up-down) by 20-40 degrees, the whole "
               "board in view")
HANDEYE_METHODS = {"park": cv2.CALIB_HAND_EYE_PARK, "tsai": cv2.CALIB_HAND_EYE_TSAI,
                   "horaud": cv2.CALIB_HAND_EYE_HORAUD, "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS,
                   "andreff": cv2.CALIB_HAND_EYE_ANDREFF}


@dataclass(frozen=True)
class ExtrinsicConfig:
    """Options of :func:`calibrate_extrinsic`. Times in seconds (docs/CONVENTIONS.md "Time alignment")."""

    latency_s: float = 0.0
    clock_offset_s: float = 0.0
    max_gap_s: float = 0.05
    clock_drift_ppm: float = 0.0  # camera clock rate - MoCap clock rate, as [sync] clock_drift_ppm
    drift_ref_ns: int | None = None  # stamp where the drift term is zero (None: the first frame's)
    max_speed_deg_s: float = 5.0  # relative camera / board turn rate above which a frame is not used
    max_speed_m_s: float = 0.02
    speed_window_s: float = 0.2  # speeds from the poses 0.1 s before and after (long enough to beat MoCap noise)
    every: int = 1  # look at every n-th frame
    max_views: int = 40
    min_views: int = 4
    board_in_body: RigidTransform | None = None  # known board_in_board_body: solve X only
    min_spread_deg: float = 3.0  # RMS rotation spread needed about the 2nd axis (unknown Z)
    corner_sigma_px: float = 0.3  # noise model of the refinement: detected corners,
    mocap_sigma_mm: float = 0.2  # ... MoCap rigid-body positions
    mocap_sigma_deg: float = 0.1  # ... MoCap rigid-body rotations (0 and 0: trust the MoCap exactly)

    def exposure_ns(self, stamps_ns: np.ndarray) -> np.ndarray:
        """Camera stamps -> exposure times in the MoCap clock, by the one rule of ingest
        (:meth:`pointdata.session.SyncConfig.exposure_ns`: latency, clock offset and drift)."""
        return SyncConfig(clock_offset_s=self.clock_offset_s, latency_s=self.latency_s, max_gap_s=self.max_gap_s,
                          clock_drift_ppm=self.clock_drift_ppm, drift_ref_ns=self.drift_ref_ns).exposure_ns(stamps_ns)


@dataclass
class ExtrinsicView:
    frame: int
    t_ns: int  # exposure time, MoCap clock
    detection: Detection = field(repr=False)
    A: np.ndarray = field(repr=False)  # camera_body_in_board_body (4, 4)
    B: np.ndarray = field(repr=False)  # board_in_optical from PnP (4, 4)
    rms_px: float = float("nan")  # MoCap-predicted corners vs detected, final solution
    pnp_rms_px: float = float("nan")
    board_err_mm: float = float("nan")  # board centre: camera chain vs MoCap
    board_err_deg: float = float("nan")


@dataclass
class ExtrinsicResult:
    optical_in_camera_body: RigidTransform
    board_in_board_body: RigidTransform
    rms_px: float  # reprojection of MoCap-placed board corners into the images
    pnp_rms_px: float  # the board's own PnP fit (lower bound on rms_px)
    board_rms_mm: float  # RMS over views of the board-centre disagreement (camera chain vs MoCap)
    board_rms_deg: float
    std_mm: float  # 1-sigma of the optical centre position (from the refinement's Jacobian)
    std_deg: float  # 1-sigma of the rotation (largest axis)
    views: list[ExtrinsicView]
    frames_seen: int
    skipped: dict[str, int]
    spread_deg: tuple[float, float, float]
    board_known: bool
    warnings: list[str]

    def summary(self) -> str:
        t, q = self.optical_in_camera_body.translation_m, self.optical_in_camera_body.rotation_xyzw
        sk = ", ".join(f"{k}: {v}" for k, v in sorted(self.skipped.items())) or "none"
        lines = [
            f"frames: {self.frames_seen}, views used: {len(self.views)} (not used: {sk})",
            f"rotation spread about principal axes: {self.spread_deg[0]:.1f} / {self.spread_deg[1]:.1f} / "
            f"{self.spread_deg[2]:.1f} deg RMS",
            f"optical_in_camera_body: translation_m [{t[0]:.5f}, {t[1]:.5f}, {t[2]:.5f}] "
            f"rotation_xyzw [{q[0]:.6f}, {q[1]:.6f}, {q[2]:.6f}, {q[3]:.6f}]",
            f"  1-sigma {self.std_mm:.2f} mm, {self.std_deg:.3f} deg",
            f"board_in_board_body{' (given)' if self.board_known else ''}: translation_m "
            + "[" + ", ".join(f"{v:.5f}" for v in self.board_in_board_body.translation_m) + "]",
            f"reprojection of MoCap-placed board corners: RMS {self.rms_px:.3f} px (board PnP alone: "
            f"{self.pnp_rms_px:.3f} px)",
            f"board pose, camera chain vs MoCap: RMS {self.board_rms_mm:.2f} mm, {self.board_rms_deg:.3f} deg",
        ]
        lines += [f"warning: {w}" for w in self.warnings]
        return "\n".join(lines)

    def to_dict(self) -> dict:
        def rt(x: RigidTransform) -> dict:
            return {"translation_m": list(x.translation_m), "rotation_xyzw": list(x.rotation_xyzw)}

        return {
            "optical_in_camera_body": rt(self.optical_in_camera_body),
            "board_in_board_body": rt(self.board_in_board_body), "board_known": self.board_known,
            "rms_px": self.rms_px, "pnp_rms_px": self.pnp_rms_px, "board_rms_mm": self.board_rms_mm,
            "board_rms_deg": self.board_rms_deg, "std_mm": self.std_mm, "std_deg": self.std_deg,
            "frames_seen": self.frames_seen, "skipped": self.skipped, "spread_deg": list(self.spread_deg),
            "warnings": self.warnings,
            "views": [{"frame": v.frame, "t_ns": v.t_ns, "corners": len(v.detection.ids), "rms_px": v.rms_px,
                       "pnp_rms_px": v.pnp_rms_px, "board_err_mm": v.board_err_mm,
                       "board_err_deg": v.board_err_deg} for v in self.views],
        }


def _track_T(track: PoseTrack, t_ns: np.ndarray, max_gap_s: float) -> tuple[np.ndarray, np.ndarray]:
    it = interpolate(track, t_ns, max_gap_s)
    T = np.full((len(t_ns), 4, 4), np.nan)
    if it.ok.any():
        T[it.ok] = T_from_pose(it.poses.t[it.ok], it.poses.q[it.ok])
    return T, it.ok


def relative_poses(camera: PoseTrack, board: PoseTrack | None, t_ns: np.ndarray, max_gap_s: float
                   ) -> tuple[np.ndarray, np.ndarray]:
    """A = camera_body_in_board_body at times t_ns (board None: board body = world). (N,4,4), ok (N,)."""
    Tc, okc = _track_T(camera, t_ns, max_gap_s)
    if board is None:
        return Tc, okc
    Tb, okb = _track_T(board, t_ns, max_gap_s)
    ok = okc & okb
    A = np.full_like(Tc, np.nan)
    A[ok] = inv_T(Tb[ok]) @ Tc[ok]
    return A, ok


def _speeds(camera: PoseTrack, board: PoseTrack | None, t_ns: np.ndarray, cfg: ExtrinsicConfig):
    dt = int(cfg.speed_window_s * 1e9 / 2)  # poses this far before and after the frame
    a0, ok0 = relative_poses(camera, board, t_ns - dt, cfg.max_gap_s)
    a1, ok1 = relative_poses(camera, board, t_ns + dt, cfg.max_gap_s)
    ok = ok0 & ok1
    deg = np.full(len(t_ns), np.inf)
    m = np.full(len(t_ns), np.inf)
    if ok.any():
        rel = inv_T(a0[ok]) @ a1[ok]
        deg[ok] = rotation_angle_deg(rel[:, :3, :3]) / (2 * dt / 1e9)
        m[ok] = np.linalg.norm(a1[ok][:, :3, 3] - a0[ok][:, :3, 3], axis=1) / (2 * dt / 1e9)
    return deg, m


def pnp(board: BoardSpec, det: Detection, camera: CameraIntrinsics) -> tuple[np.ndarray, float]:
    """board_in_optical (4, 4) from one detection, and the fit's RMS (px)."""
    obj = board.object_points()[det.ids].astype(np.float64)
    k, dist = camera.matrix, np.array(camera.distortion, float)
    ok, rvec, tvec = cv2.solvePnP(obj, det.uv, k, dist, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        ok, rvec, tvec = cv2.solvePnP(obj, det.uv, k, dist)
    rvec, tvec = cv2.solvePnPRefineLM(obj, det.uv, k, dist, rvec, tvec)
    proj, _ = cv2.projectPoints(obj, rvec, tvec, k, dist)
    rms = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - det.uv) ** 2, axis=1))))
    return make_T(cv2.Rodrigues(rvec)[0], tvec.ravel()), rms


def collect_views(frames: Iterable[Frame], camera_track: PoseTrack, board_track: PoseTrack | None,
                  board: BoardSpec, camera: CameraIntrinsics, cfg: ExtrinsicConfig,
                  progress: Callable[[int], None] | None = None) -> tuple[list[ExtrinsicView], int, dict[str, int]]:
    """Still, tracked frames with the board found: (views, frames seen, skipped counts by reason)."""
    frames = [f for i, f in enumerate(frames) if i % cfg.every == 0]
    skipped: dict[str, int] = {}

    def skip(reason: str) -> None:
        skipped[reason] = skipped.get(reason, 0) + 1

    if not frames:
        raise CalibrationError("the recording has no image frames")
    stamps = np.array([f.t_ns for f in frames], np.int64)
    t_exp = cfg.exposure_ns(stamps)
    A, ok = relative_poses(camera_track, board_track, t_exp, cfg.max_gap_s)
    deg, mps = _speeds(camera_track, board_track, t_exp, cfg)
    views = []
    for i, f in enumerate(frames):
        if progress:
            progress(1)
        if not ok[i]:
            skip("untracked")
            continue
        if deg[i] > cfg.max_speed_deg_s or mps[i] > cfg.max_speed_m_s:
            skip("moving")
            continue
        img = f.decode()
        if (img.shape[1], img.shape[0]) != (camera.width, camera.height):
            raise CalibrationError(f"image is {img.shape[1]}x{img.shape[0]} but the intrinsics are for "
                                   f"{camera.width}x{camera.height}", path=f.origin or None, item=f"frame {f.index}")
        det = board.detect(img)
        if det is None:
            skip("no board")
            continue
        B, rms = pnp(board, det, camera)
        views.append(ExtrinsicView(f.index, int(t_exp[i]), det, A[i], B, pnp_rms_px=rms))
    if len(views) > cfg.max_views:
        keep = np.round(np.linspace(0, len(views) - 1, cfg.max_views)).astype(int)
        skipped["not needed"] = len(views) - len(keep)
        views = [views[k] for k in keep]
    return views, len(frames), skipped


def calibrate_extrinsic(frames: Iterable[Frame], camera_track: PoseTrack, board_track: PoseTrack | None,
                        board: BoardSpec, camera: CameraIntrinsics, cfg: ExtrinsicConfig = ExtrinsicConfig(), *,
                        progress: Callable[[int], None] | None = None) -> ExtrinsicResult:
    """Solve ``optical_in_camera_body`` (and ``board_in_board_body``) from a board recording.

    ``board_track`` None: the board is fixed in the MoCap world. Raises :class:`CalibrationError`
    with what to record when there are too few still views, or the motion cannot determine X.
    """
    views, seen, skipped = collect_views(frames, camera_track, board_track, board, camera, cfg, progress)
    return solve_extrinsic(views, board, camera, cfg, frames_seen=seen, skipped=skipped)


def solve_extrinsic(views: list[ExtrinsicView], board: BoardSpec, camera: CameraIntrinsics,
                    cfg: ExtrinsicConfig = ExtrinsicConfig(), *, frames_seen: int | None = None,
                    skipped: dict[str, int] | None = None) -> ExtrinsicResult:
    """The solver of :func:`calibrate_extrinsic` on views already collected (each with A, B, detection)."""
    seen = len(views) if frames_seen is None else frames_seen
    skipped = dict(skipped or {})
    known = cfg.board_in_body is not None
    if len(views) < cfg.min_views:
        sk = ", ".join(f"{k}: {v}" for k, v in sorted(skipped.items())) or "none"
        raise CalibrationError(f"only {len(views)} usable views of {board} in {seen} frames (not used: {sk}); "
                               + RECORD_HINT.format(n=max(cfg.min_views, 8)))
    A = np.stack([v.A for v in views])
    B = np.stack([v.B for v in views])
    spread = rotation_spread_deg(Rotation.from_matrix(A[:, :3, :3]))
    if not known and spread[1] < cfg.min_spread_deg:
        raise CalibrationError(
            f"degenerate motion: the camera turned about one axis only relative to the board (rotation spread "
            f"{spread[0]:.1f} / {spread[1]:.1f} / {spread[2]:.1f} deg RMS about the principal axes); X is not "
            "determined along that axis. " + RECORD_HINT.format(n=8)
            + " (or give the board's pose in its rigid body with --board-in-body)")
    warnings: list[str] = []
    if known:
        bib = cfg.board_in_body
        Z0 = T_from_pose(np.array(bib.translation_m), np.array(bib.rotation_xyzw))
        X0 = mean_T(inv_T(A) @ Z0 @ inv_T(B))
    else:
        X0, Z0 = _handeye_init(A, B, board, views, camera)
    X, Z, std_mm, std_deg = _refine(views, board, camera, X0, Z0, known, cfg)
    if board.kind == "checkerboard":  # a symmetric-looking board may be detected rotated by 180 deg
        flipped = _fix_flips(views, board, camera, X, Z)
        if flipped:
            warnings.append(f"{flipped} views had the checkerboard detected rotated by 180 degrees (fixed); a "
                            "ChArUco board avoids this")
            B = np.stack([v.B for v in views])
            if not known:
                X, Z = _handeye_init(A, B, board, views, camera)
            X, Z, std_mm, std_deg = _refine(views, board, camera, X, Z, known, cfg)
    _residuals(views, board, camera, X, Z)
    all_res = np.array([v.rms_px for v in views])
    n_c = np.array([len(v.detection.ids) for v in views])
    rms = float(np.sqrt(np.sum(all_res ** 2 * n_c) / n_c.sum()))
    pnp_rms = float(np.sqrt(np.sum(np.array([v.pnp_rms_px for v in views]) ** 2 * n_c) / n_c.sum()))
    bmm = float(np.sqrt(np.mean([v.board_err_mm ** 2 for v in views])))
    bdeg = float(np.sqrt(np.mean([v.board_err_deg ** 2 for v in views])))
    # what the stated noise explains: the board fit plus MoCap rotation noise of both bodies seen at f pixels
    expected = float(np.hypot(pnp_rms, 2 * camera.fx * np.radians(cfg.mocap_sigma_deg)))
    if rms > 2 * max(expected, 0.3):
        warnings.append(f"MoCap-placed corners reproject {rms:.2f} px off (board fit alone {pnp_rms:.2f} px, stated "
                        f"MoCap noise explains ~{expected:.2f} px): check the intrinsics, the latency (hold still "
                        "longer) and that the board body is rigid")
    if not known and spread[1] < 10:
        warnings.append(f"little rotation about a second axis ({spread[1]:.1f} deg RMS): add views turned up-down")
    tx, qx = T_to_pose(X)
    tz, qz = T_to_pose(Z)
    return ExtrinsicResult(
        optical_in_camera_body=RigidTransform(tuple(float(v) for v in tx), tuple(float(v) for v in qx)),
        board_in_board_body=RigidTransform(tuple(float(v) for v in tz), tuple(float(v) for v in qz)),
        rms_px=rms, pnp_rms_px=pnp_rms, board_rms_mm=bmm, board_rms_deg=bdeg, std_mm=std_mm, std_deg=std_deg,
        views=views, frames_seen=seen, skipped=skipped, spread_deg=tuple(float(s) for s in spread),
        board_known=known, warnings=warnings,
    )


def _handeye_init(A: np.ndarray, B: np.ndarray, board: BoardSpec, views, camera) -> tuple[np.ndarray, np.ndarray]:
    """Best of OpenCV's hand-eye methods (by reprojection): X, then Z = mean(A X B)."""
    best = None
    for name, method in HANDEYE_METHODS.items():
        try:
            r, t = cv2.calibrateHandEye(list(A[:, :3, :3]), list(A[:, :3, 3]), list(B[:, :3, :3]),
                                        list(B[:, :3, 3]), method=method)
        except cv2.error:
            continue
        if not np.all(np.isfinite(r)) or not np.all(np.isfinite(t)) or np.linalg.det(r) <= 0:
            continue  # some methods return a reflection on inconsistent data
        X = make_T(Rotation.from_matrix(r).as_matrix(), np.ravel(t))
        Z = mean_T(optical_in_world(A, X) @ B)
        cost = float(np.sum(_reproj(views, board, camera, X, Z) ** 2))
        if best is None or cost < best[0]:
            best = (cost, X, Z)
    if best is None:
        raise CalibrationError("hand-eye calibration failed; " + RECORD_HINT.format(n=8))
    return best[1], best[2]


def predicted_board_in_optical(views, X: np.ndarray, Z: np.ndarray, deltas: np.ndarray | None = None) -> np.ndarray:
    """board_in_optical predicted through the MoCap chain, inv(A_i @ D_i @ X) @ Z (D_i: pose corrections):
    the optical frame in the board body by :func:`pointdata.geometry.optical_in_world`, inverted."""
    A = np.stack([v.A for v in views])
    if deltas is not None:
        A = A @ np.stack([T_from_vec(d) for d in deltas])
    return inv_T(optical_in_world(A, X[None])) @ Z[None]


def _reproj(views, board: BoardSpec, camera: CameraIntrinsics, X: np.ndarray, Z: np.ndarray,
            deltas: np.ndarray | None = None) -> np.ndarray:
    """Stacked (detected - projected) residuals (px) of every corner of every view."""
    P = predicted_board_in_optical(views, X, Z, deltas)
    obj = board.object_points()
    pts = []
    for v, T in zip(views, P):
        o = obj[v.detection.ids]
        pts.append(o @ T[:3, :3].T + T[:3, 3])
    allp = np.concatenate(pts)
    z = allp[:, 2:3]
    allp = np.where(z > 1e-6, allp, np.nan)
    proj, _ = cv2.projectPoints(allp.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), camera.matrix,
                                np.array(camera.distortion, float))
    uv = np.concatenate([v.detection.uv for v in views])
    r = (uv - proj.reshape(-1, 2)).ravel()
    return np.nan_to_num(r, nan=1e3)


def _refine(views, board, camera, X0, Z0, known: bool, cfg: ExtrinsicConfig):
    """Bundle adjustment of X (and Z) with a correction D_i of every MoCap pose A_i (errors in variables).

    Residuals: corner reprojection / corner_sigma_px, and each correction's rotation / rotation sigma and
    translation / translation sigma (the MoCap's noise, as seen in A_i = inv(board body) @ camera body).
    Without the corrections, MoCap rotation noise (0.1 deg is ~1 px at f = 600 px) would be forced into X.
    """
    n = len(views)
    k0 = 6 if known else 12
    s_px = cfg.corner_sigma_px
    s_rot = np.radians(cfg.mocap_sigma_deg) * np.sqrt(2)  # two bodies in A (or world and one body)
    dist = np.median([np.linalg.norm(v.A[:3, 3]) for v in views])
    s_t = np.sqrt(2 * (cfg.mocap_sigma_mm / 1000) ** 2 + (dist * np.radians(cfg.mocap_sigma_deg)) ** 2)
    use_d = s_rot > 0 or s_t > 0
    s_rot, s_t = max(s_rot, 1e-9), max(s_t, 1e-9)
    counts = [len(v.detection.ids) for v in views]
    x0 = vec_from_T(X0) if known else np.concatenate([vec_from_T(X0), vec_from_T(Z0)])
    if use_d:
        x0 = np.concatenate([x0, np.zeros(6 * n)])

    def unpack(x):
        X = T_from_vec(x[:6])
        Z = Z0 if known else T_from_vec(x[6:12])
        d = x[k0:].reshape(n, 6) if use_d else None
        return X, Z, d

    def fun(x):
        X, Z, d = unpack(x)
        r = _reproj(views, board, camera, X, Z, d) / s_px
        if d is None:
            return r
        prior = np.concatenate([d[:, :3] / s_rot, d[:, 3:] / s_t], axis=1).ravel()
        return np.concatenate([r, prior])

    # Jacobian by forward differences, grouped: every correction D_i touches only view i's rows
    view_rows = []
    r0 = 0
    prior0 = 2 * sum(counts)
    for i, c in enumerate(counts):
        view_rows.append(np.concatenate([np.arange(r0, r0 + 2 * c), prior0 + 6 * i + np.arange(6)]))
        r0 += 2 * c

    def jac(x):
        f0 = fun(x)
        J = np.zeros((len(f0), len(x)))
        for c in range(k0):
            h = 1e-7 * (1 + abs(x[c]))
            xp = x.copy()
            xp[c] += h
            J[:, c] = (fun(xp) - f0) / h
        if use_d:
            for j in range(6):
                h = 1e-7
                xp = x.copy()
                xp[k0 + j::6] += h
                d = (fun(xp) - f0) / h
                for i, rows in enumerate(view_rows):
                    J[rows, k0 + 6 * i + j] = d[rows]
        return J

    x, J, r = _levenberg_marquardt(fun, jac, x0)
    X, Z, _ = unpack(x)
    # 1-sigma of X from the Jacobian (Gauss-Newton covariance, scaled by the fit's residual variance)
    try:
        dof = max(len(r) - len(x), 1)
        s2 = max(float(np.sum(r ** 2) / dof), 1.0)
        cov = np.linalg.pinv(J.T @ J)[:6, :6] * s2
        std_deg = float(np.degrees(np.sqrt(np.max(np.diag(cov)[:3]))))
        std_mm = float(1000 * np.sqrt(np.sum(np.diag(cov)[3:6])))
    except (np.linalg.LinAlgError, ValueError):
        std_mm = std_deg = float("nan")
    return X, Z, std_mm, std_deg


def _levenberg_marquardt(fun, jac, x0: np.ndarray, *, huber: float = 3.0, iters: int = 50):
    """Minimise sum(huber(fun(x))) by Levenberg-Marquardt on IRLS-weighted normal equations.

    Small dense problems (<= 12 + 6 x views parameters): normal equations instead of an SVD per step,
    which keeps it fast on busy machines. Returns (x, J at x, residuals at x).
    """

    def cost(r):
        a = np.abs(r)
        return float(np.sum(np.where(a <= huber, 0.5 * r * r, huber * (a - 0.5 * huber))))

    x = x0.copy()
    r = fun(x)
    c = cost(r)
    lam = 1e-3
    J = jac(x)
    for _ in range(iters):
        w = np.where(np.abs(r) <= huber, 1.0, huber / np.maximum(np.abs(r), 1e-12))
        H = J.T @ (J * w[:, None])
        g = J.T @ (w * r)
        diag = np.diag(H).copy()
        improved = False
        for _ in range(10):
            try:
                step = -np.linalg.solve(H + lam * np.diag(np.maximum(diag, 1e-12)), g)
            except np.linalg.LinAlgError:
                lam *= 10
                continue
            r_new = fun(x + step)
            c_new = cost(r_new)
            if c_new < c:
                converged = c - c_new < 1e-10 * max(c, 1e-30) or np.linalg.norm(step) < 1e-12 * (1 + np.linalg.norm(x))
                x, r, c = x + step, r_new, c_new
                lam = max(lam / 3, 1e-9)
                improved = True
                break
            lam *= 10
        if not improved:
            break
        J = jac(x)
        if converged:
            break
    return x, J, r


def _residuals(views, board, camera, X, Z) -> None:
    P = predicted_board_in_optical(views, X, Z)
    obj = board.object_points()
    centre = board.outline().mean(axis=0)
    for v, T in zip(views, P):
        o = obj[v.detection.ids]
        rvec = cv2.Rodrigues(T[:3, :3])[0]
        proj, _ = cv2.projectPoints(o, rvec, T[:3, 3], camera.matrix, np.array(camera.distortion, float))
        v.rms_px = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - v.detection.uv) ** 2, axis=1))))
        # board in the camera body's frame two ways: by the camera (X @ B) and by the MoCap (inv(A) @ Z)
        via_cam = X @ v.B
        via_mocap = inv_T(v.A) @ Z
        c1 = via_cam[:3, :3] @ centre + via_cam[:3, 3]
        c2 = via_mocap[:3, :3] @ centre + via_mocap[:3, 3]
        v.board_err_mm = float(1000 * np.linalg.norm(c1 - c2))
        v.board_err_deg = float(rotation_angle_deg(via_cam[:3, :3].T @ via_mocap[:3, :3]))


def _fix_flips(views, board: BoardSpec, camera, X, Z) -> int:
    """Reverse the corner order of views that fit the model far better that way; returns how many."""
    n = 0
    P = predicted_board_in_optical(views, X, Z)
    obj = board.object_points()
    for v, T in zip(views, P):
        rvec = cv2.Rodrigues(T[:3, :3])[0]
        proj, _ = cv2.projectPoints(obj[v.detection.ids], rvec, T[:3, 3], camera.matrix,
                                    np.array(camera.distortion, float))
        proj = proj.reshape(-1, 2)
        e = np.mean(np.sum((proj - v.detection.uv) ** 2, axis=1))
        e_flip = np.mean(np.sum((proj - v.detection.uv[::-1]) ** 2, axis=1))
        if e_flip < 0.1 * e:
            v.detection = Detection(v.detection.ids, v.detection.uv[::-1].copy())
            v.B, v.pnp_rms_px = pnp(board, v.detection, camera)
            n += 1
    return n
