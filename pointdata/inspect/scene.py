"""What an inspection logs to Rerun, shared by datasets and raw recordings.

Entity layout (after Rerun's ``structure_from_motion`` example, so the 2D overlays and the 3D
scene agree by construction)::

    world                               ViewCoordinates of the 3D scene's root frame
    world/camera                        Transform3D: the optical frame in ``world`` (per frame)
    world/camera/image                  Pinhole (RDF = OpenCV optical) + EncodedImage (stored JPEG)
    world/camera/image/fingertip        Points2D: the labelled fingertip (u_px, v_px)
    world/camera/image/pointing_ray     LineStrips2D: the pointing ray, projected
    world/camera/image/floor_target     Points2D: the floor target g, projected (with a floor height)
    world/camera/image/arm_mask         SegmentationImage (0 background, 255 arm) + AnnotationContext
    world/camera/image/label_ok         LineStrips2D: image border, green = labelled, red = no label
    world/camera/image/status           Points2D on the top border: the status text (label, H, tags)
    world/camera/floor                  LineStrips3D (static): the floor plane z = -H of O_c (with a floor height)
    world/pointing/fingertip            Points3D       world/pointing/arrow   Arrows3D
    world/pointing/trajectory           LineStrips3D (static, the whole session)
    world/pointing/floor_target         Points3D (with a floor height)
    world/mocap/camera_body, .../finger_body   Transform3D per MoCap sample (when world is the MoCap world)
    plot/angles/{yaw_deg,pitch_deg}  plot/distance/distance_m  plot/quality/{gap_s,label_ok,quasi_static}
    plot/speed/<name> (m/s)  plot/angular_speed/<name> (deg/s)  plot/sync/{image_motion,mocap_speed}

Frames (docs/CONVENTIONS.md): labels are in the paper's camera frame O_c (x forward, y left,
z up); Rerun's Pinhole uses the optical frame (``camera_xyz=RDF``), and ``p_optical =
to_optical(p_camera)``. For a dataset, ``world`` *is* O_c by default (the camera pose in the MoCap
world is not stored), so ``world/camera`` holds the fixed rotation optical -> O_c. For a raw
recording (or a dataset with ``world_up``), ``world`` is the MoCap world frame and ``world/camera``
is ``T_optical_in_world`` at each exposure.

Timelines: ``camera_time`` (the frame's camera stamp ``t_ns``, camera clock) and ``frame``
(``frame_index``). Raw recordings add ``mocap_time`` (MoCap clock) for the rigid bodies.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from scipy.spatial.transform import Rotation

from ..geometry import R_OPTICAL_TO_CAMERA, floor_target, project_points, to_optical
from ..session import CameraIntrinsics

APPLICATION_ID = "pointdata"
TIME = "camera_time"
FRAME = "frame"
MOCAP_TIME = "mocap_time"

WORLD = "world"
CAMERA = "world/camera"
IMAGE = "world/camera/image"
TIP_2D = f"{IMAGE}/fingertip"
RAY_2D = f"{IMAGE}/pointing_ray"
FLOOR_2D = f"{IMAGE}/floor_target"
MASK_2D = f"{IMAGE}/arm_mask"
STATUS_2D = f"{IMAGE}/label_ok"
STATUS_TEXT_2D = f"{IMAGE}/status"
FLOOR_GRID = f"{CAMERA}/floor"
TIP_3D = "world/pointing/fingertip"
ARROW_3D = "world/pointing/arrow"
TRAJ_3D = "world/pointing/trajectory"
FLOOR_3D = "world/pointing/floor_target"
MOCAP = "world/mocap"

# colours (RGBA): labelled and in the paper's ranges / labelled but out of range / no label
OK = (40, 200, 90, 255)
OUT_OF_RANGE = (255, 170, 0, 255)
NO_LABEL = (230, 40, 40, 255)
ARM_CLASS = 255  # mask value of the arm (CONVENTIONS.md "Images"); used directly as the class id
ARM_COLOR = (255, 0, 255, 255)  # saturated magenta: the mask is drawn at MASK_OPACITY over the image
MASK_OPACITY = 0.55
STATUS_TOP_PX = 12.0  # the status text hangs from the image's top border, centred (Rerun centres labels)
FLOOR_SPACING_M = 0.5
FLOOR_MAX_M = 10.0
TRAJECTORY_COLOR = (90, 160, 255, 255)
VIEW_HALF_ANGLE_DEG = 19.0  # the default 3D eye sees everything framed within this angle of its axis
DEFAULT_RAY_M = 3.0  # length of the drawn ray when no floor height is given
RAY_SAMPLES = 24  # points along the projected ray (a straight line bends under lens distortion)
NEAR_M = 0.05  # the 2D ray stops this far in front of the camera


@dataclass(frozen=True)
class Intrinsics(CameraIntrinsics):
    """Pinhole intrinsics of the logged image (the session's CameraIntrinsics, scaled to the stored size)."""

    def project_camera(self, p_camera: np.ndarray) -> np.ndarray:
        """(M, 3) points in O_c -> (M, 2) pixels (with distortion when given); NaN behind the camera."""
        return project_points(to_optical(np.asarray(p_camera, dtype=float).reshape(-1, 3)), self.matrix,
                              self.distortion)


@dataclass
class FrameBatch:
    """N consecutive frames to log. Label arrays are NaN where ``label_ok`` is False.

    ``p_camera``: (N, 3) fingertip in O_c, m. ``uv``: (N, 2) fingertip pixel as stored (NaN: project
    ``p_camera``). ``camera_in_world``: (N, 4, 4) pose of O_c in ``world`` (NaN rows: camera pose
    unknown), or None when ``world`` is O_c itself. ``images``: encoded bytes, ``media_types`` their
    MIME types (both empty when ``video_pts_ns`` gives the frames' presentation times in a video
    asset logged at ``IMAGE``). ``masks``: per frame a 0/255 uint8 array or None.
    """

    frame_index: np.ndarray
    t_ns: np.ndarray
    images: list[bytes]
    media_types: list[str]
    label_ok: np.ndarray
    label_issue: list[str | None]
    in_range: np.ndarray
    p_camera: np.ndarray
    yaw_deg: np.ndarray
    pitch_deg: np.ndarray
    uv: np.ndarray
    camera_in_world: np.ndarray | None = None
    masks: list[np.ndarray | None] | None = None
    video_pts_ns: np.ndarray | None = None  # (N,) when the images are frames of an AssetVideo at IMAGE
    pointing: list[bool | None] | None = None  # H per frame (None: not set)
    tags: list[list[str]] | None = None  # edge-case tags per frame

    def __len__(self) -> int:
        return len(self.frame_index)


def media_type(data: bytes | memoryview) -> str | None:
    """MIME type of encoded image bytes by their magic number (JPEG, PNG), else None."""
    head = bytes(data[:8])
    if head.startswith(b"\xff\xd8"):
        return "image/jpeg"
    if head.startswith(b"\x89PNG\r\n\x1a\n"):
        return "image/png"
    return None


def time_columns(frame_index: np.ndarray, t_ns: np.ndarray) -> list[rr.TimeColumn]:
    return [
        rr.TimeColumn(FRAME, sequence=np.asarray(frame_index, dtype=np.int64)),
        rr.TimeColumn(TIME, timestamp=np.asarray(t_ns, dtype=np.int64).astype("datetime64[ns]")),
    ]


def _colors(label_ok: np.ndarray, in_range: np.ndarray) -> np.ndarray:
    c = np.tile(np.array(NO_LABEL, dtype=np.uint8), (len(label_ok), 1))
    c[label_ok & in_range] = OK
    c[label_ok & ~in_range] = OUT_OF_RANGE
    return c


def status_text(label_ok: bool | None, in_range: bool, issue: str | None, pointing: bool | None = None,
                tags=None) -> str:
    """One line for the image's corner: the label (P), the pointing label (H) when set, the tags."""
    if label_ok is None:
        parts = []
    elif label_ok:
        parts = ["label_ok" if in_range else "label_ok, outside the paper's ranges"]
    else:
        parts = [f"no label: {issue}"]
    if pointing is not None and not (isinstance(pointing, float) and np.isnan(pointing)):
        parts.append("H: pointing" if bool(pointing) else "H: not pointing")
    tags = [str(t) for t in (tags if tags is not None else [])]
    if tags:
        parts.append("tags: " + ", ".join(tags))
    return " | ".join(parts) or "-"


def _apply(T: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(N, 4, 4) poses applied to (N, 3) points."""
    return np.einsum("nij,nj->ni", T[:, :3, :3], p) + T[:, :3, 3]


@dataclass
class Scene:
    """Logs one session into a RecordingStream: static setup, frame batches, series, blueprint.

    Keeps only the fingertip trajectory (3 floats per frame) between batches: memory is bounded
    by the batch size, not the session length.
    """

    rec: rr.RecordingStream
    intrinsics: Intrinsics
    floor_height_m: float | None = None
    image_plane_m: float = 0.25
    mask_opacity: float = MASK_OPACITY
    trajectory: list[np.ndarray] = field(default_factory=list)
    has: set[str] = field(default_factory=set)  # which optional parts were logged (for the blueprint)
    series: list[str] = field(default_factory=list)  # the plot/... entities logged, in order
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)  # the world's up axis
    camera_positions: list[np.ndarray] = field(default_factory=list)  # (k, 3) optical centres in world
    camera_forward: list[np.ndarray] = field(default_factory=list)  # (k, 3) optical axes in world
    bounds: np.ndarray | None = None  # (2, 3) min/max of the camera positions and the fingertip trajectory
    reach_m: list[np.ndarray] = field(default_factory=list)  # per frame: how far its fingertip / floor target lies
    _mask_shown: bool = False
    frames: int = 0
    image_bytes: int = 0
    notes: list[str] = field(default_factory=list)

    # ------------------------------------------------------------------ static
    def setup(self, *, world: str, camera_fixed: bool, session: str, properties: dict[str, dict]) -> None:
        """``world``: "camera" (O_c, x fwd y left z up), "y_up" or "z_up" (a MoCap world frame)."""
        rec, k = self.rec, self.intrinsics
        rec.send_recording_name(session)
        for name, values in properties.items():
            rec.send_property(name, rr.AnyValues(**property_values(values)))
        coords = {"camera": rr.ViewCoordinates.FLU, "y_up": rr.ViewCoordinates.RIGHT_HAND_Y_UP,
                  "z_up": rr.ViewCoordinates.RIGHT_HAND_Z_UP}[world]
        rec.log(WORLD, coords, static=True)
        self.up = (0.0, 1.0, 0.0) if world == "y_up" else (0.0, 0.0, 1.0)
        if camera_fixed:  # world = O_c: the optical frame is a fixed rotation in it (p_c = R p_opt)
            rec.log(CAMERA, rr.Transform3D(mat3x3=R_OPTICAL_TO_CAMERA), static=True)
            self.camera_positions.append(np.zeros((1, 3)))
            self.camera_forward.append(np.array([[1.0, 0.0, 0.0]]))
        rec.log(IMAGE, rr.Pinhole(
            focal_length=[k.fx, k.fy], principal_point=[k.cx, k.cy], resolution=[k.width, k.height],
            camera_xyz=rr.ViewCoordinates.RDF, image_plane_distance=self.image_plane_m,
        ), static=True)
        log_mask_context(rec)
        rec.log(TIP_2D, rr.Points2D.from_fields(radii=4.0), static=True)
        w, h = k.width - 0.5, k.height - 0.5  # the image border; its colour changes per frame
        rec.log(STATUS_2D, rr.LineStrips2D([[(-0.5, -0.5), (w, -0.5), (w, h), (-0.5, h), (-0.5, -0.5)]], radii=2.0),
                static=True)
        log_status_anchor(rec, k.width)
        rec.log(TIP_3D, rr.Points3D.from_fields(radii=0.02), static=True)

    # ------------------------------------------------------------------ frames
    def log_batch(self, b: FrameBatch) -> None:
        n = len(b)
        if n == 0:
            return
        idx = time_columns(b.frame_index, b.t_ns)
        self._log_images(b, idx)
        ok = np.asarray(b.label_ok, dtype=bool)
        in_range = np.asarray(b.in_range, dtype=bool)
        colors = _colors(ok, in_range)
        to_world = self._log_camera_pose(b)
        self._log_status_2d(b, idx, ok, in_range, colors)
        p = np.asarray(b.p_camera, dtype=float)
        d = _direction(b.yaw_deg, b.pitch_deg)
        g, length = self._ray_extent(b, p, ok)
        self._log_ray_2d(idx, p, d, length, ok, colors)
        self._log_pointing_3d(idx, p, d, g, length, ok, colors, to_world)
        self.log_masks(b.masks, b.frame_index, b.t_ns)
        self.frames += n

    def _log_images(self, b: FrameBatch, idx: list[rr.TimeColumn]) -> None:
        """Log the frames' images (video frame references, else the encoded images) on IMAGE."""
        rec = self.rec
        if b.video_pts_ns is not None:
            rec.send_columns(IMAGE, indexes=idx, columns=rr.VideoFrameReference.columns_nanos(b.video_pts_ns))
        else:
            rec.send_columns(IMAGE, indexes=idx,
                             columns=rr.EncodedImage.columns(blob=b.images, media_type=b.media_types))
            self.image_bytes += sum(len(x) for x in b.images)

    def _log_camera_pose(self, b: FrameBatch):
        """Log the camera pose in the world (raw recordings) and return the camera -> world map."""
        rec = self.rec
        if b.camera_in_world is not None:
            T = b.camera_in_world
            known = np.isfinite(T).all(axis=(1, 2))
            if known.any():
                # optical in world = (O_c in world) @ (optical in O_c)
                t_opt = T[known, :3, 3]
                r_opt = Rotation.from_matrix(T[known, :3, :3] @ R_OPTICAL_TO_CAMERA)
                rec.send_columns(CAMERA, indexes=time_columns(b.frame_index[known], b.t_ns[known]),
                                 columns=rr.Transform3D.columns(translation=t_opt, quaternion=r_opt.as_quat()))
                self.camera_positions.append(t_opt[:: max(1, len(t_opt) // 16)])
                self.camera_forward.append(r_opt.apply([0.0, 0.0, 1.0])[:: max(1, len(t_opt) // 16)])
            to_world = lambda p: np.where(known[:, None], _apply(np.nan_to_num(T), p), np.nan)  # noqa: E731
        else:
            to_world = lambda p: p  # noqa: E731
        return to_world

    def _log_status_2d(self, b: FrameBatch, idx: list[rr.TimeColumn], ok: np.ndarray, in_range: np.ndarray,
                       colors: np.ndarray) -> None:
        """Log the 2D fingertip (as stored, else projected), the label_ok border and the status text."""
        rec, k = self.rec, self.intrinsics
        uv = np.array(b.uv, dtype=float)
        miss = ~np.isfinite(uv).all(axis=1) & ok
        if miss.any():
            uv[miss] = k.project_camera(b.p_camera[miss])
        # Rows with no item get an empty list, which clears the previous frame's overlay.
        has_uv = ok & np.isfinite(uv).all(axis=1)
        rec.send_columns(TIP_2D, indexes=idx, columns=[
            *rr.Points2D.columns(positions=uv[has_uv], colors=colors[has_uv]).partition(has_uv.astype(np.int32)),
        ])
        texts = [status_text(o, r, iss, None if b.pointing is None else b.pointing[i],
                             None if b.tags is None else b.tags[i])
                 for i, (o, r, iss) in enumerate(zip(ok, in_range, b.label_issue))]
        rec.send_columns(STATUS_2D, indexes=idx, columns=rr.LineStrips2D.columns(colors=colors))
        rec.send_columns(STATUS_TEXT_2D, indexes=idx, columns=rr.Points2D.columns(colors=colors, labels=texts))

    def _ray_extent(self, b: FrameBatch, p: np.ndarray, ok: np.ndarray) -> tuple[np.ndarray | None, np.ndarray]:
        """The floor targets g (None without a floor height) and the ray lengths L (to g when there is one)."""
        length = np.full(len(b), DEFAULT_RAY_M)
        g = None
        if self.floor_height_m is not None:
            g = np.full((len(b), 3), np.nan)
            if ok.any():
                g[ok] = floor_target(p[ok], b.yaw_deg[ok], b.pitch_deg[ok], self.floor_height_m)
            reach = np.linalg.norm(g - p, axis=1)
            length = np.where(np.isfinite(reach), reach, DEFAULT_RAY_M)
        return g, length

    def _log_ray_2d(self, idx: list[rr.TimeColumn], p: np.ndarray, d: np.ndarray, length: np.ndarray,
                    ok: np.ndarray, colors: np.ndarray) -> None:
        """Log the pointing ray p + s d, s in [0, L], projected to 2D (only the part in front of the camera)."""
        rec, k = self.rec, self.intrinsics
        # In 2D, only the part in front of the camera (optical z = camera x > NEAR_M) is drawn.
        with np.errstate(divide="ignore", invalid="ignore"):
            to_near = np.where(d[:, 0] < 0, (p[:, 0] - NEAR_M) / -d[:, 0], np.inf)
        drawn = np.minimum(length, to_near)
        ray = ok & np.isfinite(drawn) & (drawn > 1e-3)
        m = int(ray.sum())
        s = np.linspace(0.0, 1.0, RAY_SAMPLES)
        pts = p[ray, None, :] + (drawn[ray, None] * s)[:, :, None] * d[ray, None, :]  # (m, K, 3)
        uv_ray = k.project_camera(pts.reshape(-1, 3)).reshape(m, RAY_SAMPLES, 2)
        good = np.isfinite(uv_ray).all(axis=(1, 2))
        ray[np.flatnonzero(ray)[~good]] = False
        rec.send_columns(RAY_2D, indexes=idx, columns=rr.LineStrips2D.columns(
            strips=uv_ray[good], colors=colors[ray], radii=np.full(int(ray.sum()), 1.5, np.float32),
        ).partition(ray.astype(np.int32)))

    def _log_pointing_3d(self, idx: list[rr.TimeColumn], p: np.ndarray, d: np.ndarray, g: np.ndarray | None,
                         length: np.ndarray, ok: np.ndarray, colors: np.ndarray, to_world) -> None:
        """Log the 3D fingertip, arrow and floor target (in world, the target also in 2D); keep trajectory and reach."""
        rec, k = self.rec, self.intrinsics
        pw = to_world(p)
        dw = to_world(p + d) - pw
        has3 = ok & np.isfinite(pw).all(axis=1)
        rec.send_columns(TIP_3D, indexes=idx, columns=rr.Points3D.columns(
            positions=pw[has3], colors=colors[has3]).partition(has3.astype(np.int32)))
        rec.send_columns(ARROW_3D, indexes=idx, columns=rr.Arrows3D.columns(
            origins=pw[has3], vectors=dw[has3] * length[has3, None], colors=colors[has3]).partition(has3.astype(np.int32)))
        self.trajectory.append(np.where(has3[:, None], pw, np.nan).astype(np.float32))
        reach = [p[ok]]
        if g is not None:
            gw = to_world(g)
            hasg = has3 & np.isfinite(gw).all(axis=1)
            guv = k.project_camera(g)
            hasg2 = ok & np.isfinite(guv).all(axis=1)
            rec.send_columns(FLOOR_3D, indexes=idx, columns=rr.Points3D.columns(
                positions=gw[hasg], colors=colors[hasg], radii=np.full(int(hasg.sum()), 0.04, np.float32),
            ).partition(hasg.astype(np.int32)))
            rec.send_columns(FLOOR_2D, indexes=idx, columns=rr.Points2D.columns(
                positions=guv[hasg2], colors=colors[hasg2], radii=np.full(int(hasg2.sum()), 6.0, np.float32),
            ).partition(hasg2.astype(np.int32)))
            self.has.add("floor")
            reach.append(g[np.isfinite(g).all(axis=1)])
        flat = np.concatenate(reach)
        flat = flat[np.isfinite(flat).all(axis=1)]
        self.reach_m.append(np.abs(flat[:, :2]).max(axis=1).astype(np.float32))

    def log_masks(self, masks: list[np.ndarray | None] | None, frame_index: np.ndarray,
                  t_ns: np.ndarray | None) -> None:
        """Masks (S) as a SegmentationImage, 0/255 values as class ids; a frame without one clears the last."""
        if masks is None and not self._mask_shown:
            return
        for i in range(len(frame_index)):
            m = None if masks is None else masks[i]
            if m is None and not self._mask_shown:
                continue
            self.rec.set_time(FRAME, sequence=int(frame_index[i]))
            if t_ns is not None:
                self.rec.set_time(TIME, timestamp=np.datetime64(int(t_ns[i]), "ns"))
            if m is None:
                self.rec.log(MASK_2D, rr.Clear(recursive=False))
            else:
                self.rec.log(MASK_2D, rr.SegmentationImage(m, opacity=self.mask_opacity))
                self.has.add("mask")
            self._mask_shown = m is not None
        self.rec.reset_time()

    # ------------------------------------------------------------------ series
    def log_series(self, path: str, frame_index: np.ndarray | None, t_ns: np.ndarray, values: np.ndarray) -> None:
        """Scalars under ``plot/...``; NaN rows are left out (a gap, not a zero)."""
        v = np.asarray(values, dtype=float)
        keep = np.isfinite(v)
        if not keep.any():
            return
        idx = [rr.TimeColumn(TIME, timestamp=np.asarray(t_ns, dtype=np.int64)[keep].astype("datetime64[ns]"))]
        if frame_index is not None:
            idx.append(rr.TimeColumn(FRAME, sequence=np.asarray(frame_index, dtype=np.int64)[keep]))
        self.rec.send_columns(path, indexes=idx, columns=rr.Scalars.columns(scalars=v[keep]))
        self.has.add(path.split("/")[1])
        if path not in self.series:
            self.series.append(path)

    def finish_trajectory(self) -> None:
        """The whole fingertip trajectory as static strips, broken where there is no label."""
        pts = np.concatenate(self.trajectory) if self.trajectory else np.zeros((0, 3), np.float32)
        good = np.isfinite(pts).all(axis=1)
        framed = [pts[good].astype(float), *self.camera_positions]
        framed = np.concatenate(framed) if framed else np.zeros((0, 3))
        if len(framed):
            self.bounds = np.stack([framed.min(axis=0), framed.max(axis=0)])
            size = float(np.linalg.norm(self.bounds[1] - self.bounds[0]))
            # a frustum big enough to see next to a scene of this size
            self.rec.log(IMAGE, rr.Pinhole.from_fields(image_plane_distance=float(np.clip(0.12 * size, 0.25, 1.0))),
                         static=True)
        if self.floor_height_m is not None:
            self.log_floor()
        strips, start = [], None
        for i, g in enumerate(np.append(good, False)):
            if g and start is None:
                start = i
            elif not g and start is not None:
                if i - start >= 2:
                    strips.append(pts[start:i])
                start = None
        if strips:
            self.rec.log(TRAJ_3D, rr.LineStrips3D(strips, radii=0.008, colors=TRAJECTORY_COLOR), static=True)
        self.trajectory = []

    def log_floor(self) -> None:
        """The floor z = -H of O_c as a grid, logged under the camera (so it moves with it in a MoCap world).

        In the optical frame of ``world/camera`` (x right, y down, z forward) the plane z_c = -H is y = +H.
        """
        h, r, step = float(self.floor_height_m), self.floor_extent(), FLOOR_SPACING_M
        n = int(np.ceil(r / step))
        xs = np.arange(-n, n + 1) * step  # sideways (optical x = -y_c)
        zs = np.arange(0, n + 1) * step  # forward (optical z = x_c), the floor in front of the camera
        lines = [[(x, h, zs[0]), (x, h, zs[-1])] for x in xs] + [[(xs[0], h, z), (xs[-1], h, z)] for z in zs]
        self.rec.log(FLOOR_GRID, rr.LineStrips3D(lines, radii=0.002, colors=(170, 170, 170, 160)), static=True)

    def floor_extent(self) -> float:
        """How far the drawn floor reaches, m: past 90 % of the fingertips and floor targets, 2 to 10 m.

        (A ray almost level with the floor meets it hundreds of metres away; those are not drawn to.)
        """
        reach = np.concatenate(self.reach_m) if self.reach_m else np.zeros(0)
        if not len(reach):
            return 2.0
        return float(np.clip(np.ceil((np.percentile(reach, 90) + 0.5) / FLOOR_SPACING_M) * FLOOR_SPACING_M,
                             2.0, FLOOR_MAX_M))

    def eye(self) -> rrb.EyeControls3D | None:
        """A 3D eye that sees the camera and the whole fingertip trajectory: behind the camera, above, aside.

        Everything framed (``bounds``) lies within ``VIEW_HALF_ANGLE_DEG`` of the eye's axis.
        """
        if self.bounds is None:
            return None
        lo, hi = self.bounds
        center = (lo + hi) / 2
        radius = max(float(np.linalg.norm(hi - lo)) / 2, 0.5)
        up = np.asarray(self.up, float)
        fwd = np.concatenate(self.camera_forward).mean(axis=0) if self.camera_forward else np.array([1.0, 0, 0])
        fwd = fwd - up * (fwd @ up)  # the camera's heading, horizontal
        if np.linalg.norm(fwd) < 1e-6:
            fwd = np.cross(up, [1.0, 0, 0]) if abs(up[0]) < 0.9 else np.cross(up, [0, 1.0, 0])
        fwd /= np.linalg.norm(fwd)
        side = np.cross(up, fwd)
        away = -1.5 * fwd + 0.8 * side + 0.9 * up
        away /= np.linalg.norm(away)
        dist = radius / np.sin(np.radians(VIEW_HALF_ANGLE_DEG))
        return rrb.EyeControls3D(position=center + dist * away, look_target=center, eye_up=up)

    def blueprint(self) -> rrb.Blueprint:
        """Camera image with overlays | 3D scene | time series in tabs, laid out without the user arranging panels.

        One series per plot, named in its title, so no legend covers a plot; the plots are grouped in
        tabs of at most four (label, quality, speed, sync) so each is tall enough to read.
        """
        groups: dict[str, list[str]] = {}
        for path in self.series:
            groups.setdefault(_tab_of(path), []).append(path)
        tabs = []
        for tab in ("label", "quality", "speed", "sync"):
            views = [rrb.TimeSeriesView(origin=p, name=series_title(p), plot_legend=rrb.PlotLegend(visible=False))
                     for p in groups.get(tab, [])]
            if views:
                tabs.append(rrb.Vertical(*views, name=tab))
        floor = self.floor_height_m is not None
        view3d = rrb.Spatial3DView(origin=WORLD, name="3D", eye_controls=self.eye(),
                                   line_grid=rrb.LineGrid3D(visible=False) if floor else None)
        columns = [rrb.Spatial2DView(origin=IMAGE, name="camera"), view3d]
        if tabs:
            columns.append(rrb.Tabs(*tabs, active_tab=0, name="plots"))
        return rrb.Blueprint(
            rrb.Horizontal(*columns, column_shares=[3, 3, 2][: len(columns)]),
            rrb.TimePanel(timeline=TIME),
            collapse_panels=False,
        )


SERIES_TITLES = {
    "yaw_deg": "yaw (deg)", "pitch_deg": "pitch (deg)", "distance_m": "distance (m)",
    "label_ok": "label_ok (0/1)", "gap_s": "MoCap gap (s)", "quasi_static": "quasi-static (0/1)",
    "finger_speed_m_s": "fingertip (m/s)", "finger_ang_speed_deg_s": "direction (deg/s)",
    "camera_body_m_s": "camera body (m/s)", "finger_body_m_s": "finger body (m/s)",
    "image_motion": "image motion", "mocap_speed": "MoCap motion (px/frame)",
}


def series_title(path: str) -> str:
    """A plot's short title: what its one series is, with its unit."""
    leaf = path.rsplit("/", 1)[-1]
    return SERIES_TITLES.get(leaf, leaf)


def _tab_of(path: str) -> str:
    group = path.split("/")[1]
    return {"angles": "label", "distance": "label", "quality": "quality", "speed": "speed",
            "angular_speed": "speed", "sync": "sync"}.get(group, "quality")


def log_mask_context(rec: rr.RecordingStream) -> None:
    """The mask's classes: 0 background (transparent), 255 arm (magenta)."""
    rec.log(MASK_2D, rr.AnnotationContext([(0, "background", (0, 0, 0, 0)), (ARM_CLASS, "arm", ARM_COLOR)]),
            static=True)


def log_status_anchor(rec: rr.RecordingStream, width: float) -> None:
    """The status text's place: on the image's top border, centred, its label always shown."""
    rec.log(STATUS_TEXT_2D, rr.Points2D.from_fields(positions=[(width / 2, STATUS_TOP_PX)], radii=0.5,
                                                     show_labels=True), static=True)


def _direction(yaw_deg: np.ndarray, pitch_deg: np.ndarray) -> np.ndarray:
    from ..geometry import direction_from_yaw_pitch

    return direction_from_yaw_pitch(np.asarray(yaw_deg, dtype=float), np.asarray(pitch_deg, dtype=float))


def property_values(values: dict) -> dict:
    """Recording-property values Rerun accepts: no None, no empty lists, tuples as lists."""
    out = {}
    for key, v in values.items():
        if v is None:
            continue
        if isinstance(v, tuple):
            v = list(v)
        if isinstance(v, list) and not v:
            continue
        out[key] = v
    return out
