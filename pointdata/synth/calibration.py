"""``pointdata synth-calibration``: calibration recordings with known truth.

Writes into OUT_DIR:

- ``intrinsics/view_NNN.png``: a board seen from varied poses (distorted through the true intrinsics);
- ``extrinsic.mcap``: the camera (tracked by MoCap as ``/mocap/camera/pose``) looks at a board that the
  MoCap also tracks (``/mocap/board/pose``), holding still at stations and moving between them;
  images on ``/camera/image/compressed`` (ROS 2 CDR, as ``pointdata synth`` writes);
- ``pivot.mcap``: the finger body (``/mocap/finger/pose``) pivoting about its fingertip in a divot;
- ``pointing.mcap``: the finger pointing at a tracked target (``/mocap/target/pose``) from many places;
- ``session.toml``: a session with placeholder calibration, for the tools to fill in;
- ``truth.json``: the true intrinsics, ``optical_in_camera_body``, ``board_in_board_body``,
  ``fingertip_offset_m`` and ``finger_axis``.

The rig's constants are those of :meth:`pointdata.synth.rig.Rig.from_seed` with the same seed, so a
calibration written with ``--seed S`` calibrates the pointing session ``pointdata synth --seed S``.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np
from mcap_ros2.writer import Writer
from scipy.spatial.transform import Rotation, Slerp

from .. import _fs
from ..calibrate.board import BoardSpec, Detection, parse_board
from ..errors import PointdataError
from ..session import (
    Calibration,
    CameraIntrinsics,
    McapSourceConfig,
    RigidTransform,
    Session,
    SyncConfig,
    session_toml,
)
from ..sources.base import PoseTrack
from . import msgdefs
from .rig import Rig
from .session import EPOCH_NS, write_image, write_pose

IMAGE_TOPIC = "/camera/image/compressed"
CAMERA_TOPIC = "/mocap/camera/pose"
BOARD_TOPIC = "/mocap/board/pose"
FINGER_TOPIC = "/mocap/finger/pose"
TARGET_TOPIC = "/mocap/target/pose"
MOTIONS = ("full", "one-axis")


@dataclass(frozen=True)
class CalibSynthConfig:
    """Parameters of the synthetic calibration recordings. Noise values are 1-sigma."""

    seed: int = 0
    board: str = "charuco:7x5:0.04:0.03:DICT_5X5_100"
    camera: CameraIntrinsics = field(
        default_factory=lambda: CameraIntrinsics(640, 480, 610.0, 612.0, 318.5, 242.25, (-0.12, 0.05, 0.0, 0.0, 0.0))
    )
    intrinsic_views: int = 12
    blurred_views: int = 0  # extra intrinsics views blurred with sigma 3 px (to be rejected)
    extrinsic_stations: int = 10  # places where the camera holds still in front of the board
    hold_s: float = 0.6
    move_s: float = 0.6
    fps: float = 5.0
    mocap_hz: float = 120.0
    latency_s: float = 0.03  # camera stamp - exposure (written to session.toml [sync])
    mocap_noise_mm: float = 0.0
    mocap_noise_deg: float = 0.0
    image_noise: float = 2.0  # grey levels
    motion: str = "full"  # "one-axis": extrinsic and pivot motion rotate about one axis only (degenerate)
    pivot_seconds: float = 6.0
    pointing_seconds: float = 6.0
    pointing_noise_deg: float = 0.0  # how far the person's aim wanders off the target
    image_encoding: str = "png"  # png or jpeg (CompressedImage)
    jpeg_quality: int = 92

    def validate(self) -> None:
        checks = [
            (self.intrinsic_views >= 0 and self.blurred_views >= 0, "views must be >= 0"),
            (self.extrinsic_stations >= 1, "extrinsic_stations must be >= 1"),
            (self.fps > 0 and self.mocap_hz > 0 and self.hold_s > 0 and self.move_s > 0, "rates and times must be > 0"),
            (self.mocap_noise_mm >= 0 and self.mocap_noise_deg >= 0 and self.image_noise >= 0, "noise must be >= 0"),
            (self.motion in MOTIONS, f"motion must be one of {MOTIONS}"),
            (self.image_encoding in ("png", "jpeg"), "image_encoding must be png or jpeg"),
        ]
        for ok, msg in checks:
            if not ok:
                raise PointdataError(msg, item="synth-calibration")


class BoardRenderer:
    """Renders a planar board through a distorted pinhole camera (exact, per pixel, supersampled).

    ``render(R, t)`` takes ``board_in_optical`` (rotation matrix (3, 3), translation (3,) metres) and
    returns a grayscale uint8 image of ``cam.height x cam.width``.
    """

    def __init__(self, cam: CameraIntrinsics, spec: BoardSpec, *, supersample: int = 2, seed: int = 0):
        self.cam, self.spec, self.ss = cam, spec, supersample
        self.tex, self.ppm, self.origin = spec.texture(48)
        self.tex = (30 + self.tex.astype(np.float32) * (190 / 255)).astype(np.float32)  # print contrast
        h, w = cam.height * supersample, cam.width * supersample
        uu, vv = np.meshgrid((np.arange(w) + 0.5) / supersample - 0.5, (np.arange(h) + 0.5) / supersample - 0.5)
        pts = np.stack([uu, vv], -1).reshape(-1, 1, 2).astype(np.float64)
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-9)
        und = cv2.undistortPoints(pts, cam.matrix, np.array(cam.distortion, float), None, None, None, crit)
        self.rays = np.concatenate([und.reshape(h, w, 2), np.ones((h, w, 1))], axis=2).astype(np.float32)
        rng = np.random.default_rng(seed + 104729)
        bg = cv2.resize(rng.uniform(60, 200, (h // 24 + 2, w // 24 + 2)).astype(np.float32), (w, h),
                        interpolation=cv2.INTER_CUBIC)
        self.background = bg

    def render(self, r_bo: np.ndarray, t_bo: np.ndarray, rng: np.random.Generator, *, noise: float = 2.0,
               blur_sigma: float = 0.0) -> np.ndarray:
        n = r_bo[:, 2].astype(np.float32)
        t = np.asarray(t_bo, np.float32)
        denom = self.rays @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (n @ t) / denom
        p = self.rays * s[..., None] - t
        pb = p @ r_bo.astype(np.float32)  # rows: R^T (s d - t), board coordinates
        mapx = (self.origin[0] + self.ppm * pb[..., 0]).astype(np.float32)
        mapy = (self.origin[1] + self.ppm * pb[..., 1]).astype(np.float32)
        bad = ~(s > 0)
        mapx[bad] = -10
        mapy[bad] = -10
        img = cv2.remap(self.tex, mapx, mapy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=-1.0)
        img = np.where(img < 0, self.background, img)
        img = cv2.resize(img, (self.cam.width, self.cam.height), interpolation=cv2.INTER_AREA)
        if blur_sigma > 0:
            img = cv2.GaussianBlur(img, (0, 0), blur_sigma)
        if noise > 0:
            img = img + rng.normal(0, noise, img.shape).astype(np.float32)
        return np.clip(img, 0, 255).astype(np.uint8)


def board_centre(spec: BoardSpec) -> np.ndarray:
    return spec.outline().mean(axis=0)


def _look_at(cam_pos: np.ndarray, target: np.ndarray, down: np.ndarray, roll_deg: float) -> Rotation:
    """optical_in_world looking from cam_pos at target, image 'down' close to ``down``, rolled about z."""
    z = target - cam_pos
    z = z / np.linalg.norm(z)
    x = np.cross(down, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return Rotation.from_matrix(np.column_stack([x, y, z])) * Rotation.from_euler("z", roll_deg, degrees=True)


def _visible(spec: BoardSpec, cam: CameraIntrinsics, r_bo: Rotation, t_bo: np.ndarray, margin: float) -> bool:
    pts = spec.outline()
    p = r_bo.apply(pts) + t_bo
    if (p[:, 2] <= 0.05).any():
        return False
    uv, _ = cv2.projectPoints(pts, r_bo.as_rotvec(), t_bo, cam.matrix, np.array(cam.distortion, float))
    uv = uv.reshape(-1, 2)
    return bool(((uv[:, 0] > margin) & (uv[:, 0] < cam.width - 1 - margin)
                 & (uv[:, 1] > margin) & (uv[:, 1] < cam.height - 1 - margin)).all())


def intrinsic_view_poses(spec: BoardSpec, cam: CameraIntrinsics, n: int, rng: np.random.Generator):
    """``n`` poses board_in_optical (Rotation, t) that tilt the board 15-45 deg and cover the image."""
    size = float(np.ptp(spec.outline()[:, 0]))
    aspect = float(np.ptp(spec.outline()[:, 1])) / size
    out = []
    tries = 0
    while len(out) < n:
        tries += 1
        if tries > 200 * max(n, 1):
            raise PointdataError("could not place the board in view; use a smaller board or larger image")
        k = len(out)
        # spread target pixels over a 3x3 grid of the image, then jitter
        gx, gy = (k % 3, (k // 3) % 3)
        fill = rng.uniform(0.45, 0.7)
        hw = 0.5 * fill * cam.width + 4
        hh = hw * aspect
        u = np.interp(gx / 2 + rng.uniform(-0.1, 0.1), [0, 1], [hw, cam.width - hw]) if hw < cam.width / 2 \
            else cam.width / 2
        v = np.interp(gy / 2 + rng.uniform(-0.1, 0.1), [0, 1], [hh, cam.height - hh]) if hh < cam.height / 2 \
            else cam.height / 2
        depth = cam.fx * size / (fill * cam.width)
        ray = np.array([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, 1.0])
        centre = ray * depth
        tilt_axis = rng.normal(size=2)
        tilt_axis = np.append(tilt_axis / np.linalg.norm(tilt_axis), 0.0)
        tilt = np.radians(rng.uniform(15, 45))
        roll = np.radians(rng.uniform(-25, 25))
        r_bo = Rotation.from_rotvec(tilt_axis * tilt) * Rotation.from_rotvec([0, 0, roll])
        t_bo = centre - r_bo.apply(board_centre(spec))
        if _visible(spec, cam, r_bo, t_bo, margin=6):
            out.append((r_bo, t_bo))
    return out


def _noisy(p: np.ndarray, r: Rotation, cfg: CalibSynthConfig, rng: np.random.Generator):
    if cfg.mocap_noise_mm > 0:
        p = p + rng.normal(0, cfg.mocap_noise_mm / 1000.0, p.shape)
    if cfg.mocap_noise_deg > 0:
        r = Rotation.from_rotvec(rng.normal(0, np.radians(cfg.mocap_noise_deg), (len(p), 3))) * r
    return p, r


def _stations_trajectory(times: np.ndarray, station_p: np.ndarray, station_r: Rotation, hold_s: float, move_s: float):
    """Hold at each station for hold_s, move to the next in move_s (smoothstep, SLERP)."""
    period = hold_s + move_s
    n = len(station_p)
    k = np.clip(np.floor(times / period).astype(int), 0, n - 1)
    phase = times - k * period
    a = np.clip((phase - hold_s) / move_s, 0, 1)
    a = np.where(k >= n - 1, 0.0, a * a * (3 - 2 * a))
    k2 = np.minimum(k + 1, n - 1)
    pos = station_p[k] * (1 - a[:, None]) + station_p[k2] * a[:, None]
    rots = []
    for i in range(len(times)):
        if a[i] == 0:
            rots.append(station_r[k[i]].as_quat())
        else:
            s = Slerp([0, 1], Rotation.concatenate([station_r[k[i]], station_r[k2[i]]]))
            rots.append(s([a[i]]).as_quat()[0])
    return pos, Rotation.from_quat(np.array(rots))


@dataclass(frozen=True)
class CalibTruth:
    camera: CameraIntrinsics
    board: BoardSpec
    optical_in_camera_body: RigidTransform
    board_in_board_body: RigidTransform
    fingertip_offset_m: tuple[float, float, float]
    finger_axis: tuple[float, float, float]
    pivot_point_world_m: tuple[float, float, float]
    target_world_m: tuple[float, float, float]

    def to_dict(self) -> dict:
        c = self.camera
        return {
            "camera": {"width": c.width, "height": c.height, "fx": c.fx, "fy": c.fy, "cx": c.cx, "cy": c.cy,
                       "distortion": list(c.distortion)},
            "board": str(self.board),
            "optical_in_camera_body": {"translation_m": list(self.optical_in_camera_body.translation_m),
                                       "rotation_xyzw": list(self.optical_in_camera_body.rotation_xyzw)},
            "board_in_board_body": {"translation_m": list(self.board_in_board_body.translation_m),
                                    "rotation_xyzw": list(self.board_in_board_body.rotation_xyzw)},
            "fingertip_offset_m": list(self.fingertip_offset_m),
            "finger_axis": list(self.finger_axis),
            "pivot_point_world_m": list(self.pivot_point_world_m),
            "target_world_m": list(self.target_world_m),
        }


def load_truth(path: str | Path) -> dict:
    """Read ``truth.json`` of a synthetic calibration folder (or the file itself)."""
    p = Path(path)
    return json.loads((p / "truth.json" if p.is_dir() else p).read_text())


def synthesize_calibration(out_dir: str | Path, cfg: CalibSynthConfig = CalibSynthConfig(), *,
                           parts: tuple[str, ...] = ("intrinsics", "extrinsic", "pivot", "pointing")) -> CalibTruth:
    """Write the calibration recordings named in ``parts`` (see module docstring) to a new folder."""
    cfg.validate()
    out = Path(out_dir)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise PointdataError("output folder exists and is not empty", path=out)
    spec = parse_board(cfg.board)
    cam = cfg.camera
    rng = np.random.default_rng(cfg.seed + 31337)
    rig = Rig.from_seed(cfg.seed)
    r_oc = Rotation.from_quat(rig.optical_in_camera_body_q)
    t_oc = np.asarray(rig.optical_in_camera_body_t, float)
    r_bb = Rotation.from_rotvec(rng.normal(0, 0.4, 3))  # board in board body: arbitrary mounting
    t_bb = rng.normal(0, 0.05, 3)
    pivot_c = np.array([0.4, 0.9, -0.2])
    target = np.array([2.5, 1.4, 0.6])
    truth = CalibTruth(
        camera=cam, board=spec,
        optical_in_camera_body=RigidTransform(tuple(t_oc), tuple(r_oc.as_quat())),
        board_in_board_body=RigidTransform(tuple(t_bb), tuple(r_bb.as_quat())),
        fingertip_offset_m=tuple(float(v) for v in rig.fingertip_offset_m),
        finger_axis=tuple(float(v) for v in rig.finger_axis),
        pivot_point_world_m=tuple(pivot_c), target_world_m=tuple(target),
    )
    tmp = Path(_fs.mkdtemp(prefix=".synth-cal-", dir=out.parent if out.parent.exists() else None))
    try:
        if "intrinsics" in parts:
            _write_intrinsics(tmp / "intrinsics", spec, cfg, rng)
        if "extrinsic" in parts:
            _write_extrinsic(tmp / "extrinsic.mcap", spec, cfg, rng, r_oc, t_oc, r_bb, t_bb)
        if "pivot" in parts:
            _write_pivot(tmp / "pivot.mcap", cfg, rng, rig, pivot_c)
        if "pointing" in parts:
            _write_pointing(tmp / "pointing.mcap", cfg, rng, rig, target)
        (tmp / "truth.json").write_text(json.dumps(truth.to_dict(), indent=2) + "\n")
        (tmp / "session.toml").write_text(_placeholder_session(out, cfg), encoding="utf-8")
        out.mkdir(parents=True, exist_ok=True)
        for p in tmp.iterdir():
            shutil.move(str(p), out / p.name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return truth


def _placeholder_session(out: Path, cfg: CalibSynthConfig) -> str:
    c = cfg.camera
    s = Session(
        name=out.resolve().name if out.resolve().name else "calibration", participant="P01",
        environment="synth-lab", tags=("calibration",),
        camera=CameraIntrinsics(c.width, c.height, float(c.width), float(c.width), (c.width - 1) / 2,
                                (c.height - 1) / 2),
        calibration=Calibration((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), RigidTransform((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))),
        sync=SyncConfig(clock_offset_s=0.0, latency_s=cfg.latency_s, max_gap_s=0.05),
        source=McapSourceConfig("recording.mcap", IMAGE_TOPIC, CAMERA_TOPIC, FINGER_TOPIC),
        directory=out.resolve(),
    )
    return ("# placeholder camera and calibration: fill in with `pointdata calibrate intrinsics|extrinsic|fingertip`\n"
            + session_toml(s))


def _write_intrinsics(folder: Path, spec: BoardSpec, cfg: CalibSynthConfig, rng: np.random.Generator) -> None:
    folder.mkdir()
    renderer = BoardRenderer(cfg.camera, spec, seed=cfg.seed)
    poses = intrinsic_view_poses(spec, cfg.camera, cfg.intrinsic_views + cfg.blurred_views, rng)
    for i, (r, t) in enumerate(poses):
        blur = 3.0 if i >= cfg.intrinsic_views else 0.0
        img = renderer.render(r.as_matrix(), t, rng, noise=cfg.image_noise, blur_sigma=blur)
        cv2.imwrite(str(folder / f"view_{i:03d}.png"), img)


def _extrinsic_stations(spec: BoardSpec, cfg: CalibSynthConfig, rng: np.random.Generator, board_w: Rotation,
                        board_t: np.ndarray):
    """Optical-in-world poses of the stations: views of the board from a 70 deg cone (or one arc)."""
    cam = cfg.camera
    centre_w = board_w.apply(board_centre(spec)) + board_t
    normal = board_w.apply([0.0, 0.0, -1.0])  # towards the viewer
    size = float(np.ptp(spec.outline()[:, 0]))
    down = np.array([0.0, -1.0, 0.0])
    ps, rs = [], []
    tries = 0
    while len(ps) < cfg.extrinsic_stations:
        tries += 1
        if tries > 500 * cfg.extrinsic_stations:
            raise PointdataError("could not place the camera stations; use a smaller board or larger image")
        k = len(ps)
        depth = cam.fx * size / (rng.uniform(0.45, 0.7) * cam.width)
        if cfg.motion == "one-axis":  # orbit about the world vertical through the board centre
            az = np.radians(-30 + 60 * k / max(cfg.extrinsic_stations - 1, 1))
            view = Rotation.from_euler("y", az).apply(normal)
            roll = 0.0
        else:
            az, el = np.radians(rng.uniform(-35, 35)), np.radians(rng.uniform(-30, 30))
            view = (Rotation.from_euler("y", az) * Rotation.from_rotvec(np.cross(normal, down) /
                                                                         np.linalg.norm(np.cross(normal, down)) * el)
                    ).apply(normal)
            roll = rng.uniform(-25, 25)
        pos = centre_w + view * depth
        aim = centre_w + rng.normal(0, 0.02, 3) * (cfg.motion != "one-axis")
        r_ow = _look_at(pos, aim, down, roll)
        r_bo = r_ow.inv() * board_w
        t_bo = r_ow.inv().apply(board_t - pos)
        if _visible(spec, cam, r_bo, t_bo, margin=8):
            ps.append(pos)
            rs.append(r_ow.as_quat())
    return np.array(ps), Rotation.from_quat(np.array(rs))


def _write_extrinsic(path: Path, spec: BoardSpec, cfg: CalibSynthConfig, rng: np.random.Generator, r_oc: Rotation,
                     t_oc: np.ndarray, r_bb: Rotation, t_bb: np.ndarray) -> None:
    cam = cfg.camera
    # board in world: upright, printed face towards -X (the camera side), centre ~1 m up
    board_w = Rotation.from_matrix(np.column_stack([[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]]))
    board_t = np.array([1.0, 1.1, 0.0]) - board_w.apply(board_centre(spec))
    st_p, st_r = _extrinsic_stations(spec, cfg, rng, board_w, board_t)
    seconds = cfg.extrinsic_stations * (cfg.hold_s + cfg.move_s) - cfg.move_s
    mocap_t = np.arange(int(np.floor((seconds + 1.0) * cfg.mocap_hz)) + 1) / cfg.mocap_hz - 0.5
    exp_t = np.arange(int(np.floor(seconds * cfg.fps)) + 1) / cfg.fps
    exp_t = exp_t[exp_t <= seconds]

    def optical_at(t):
        return _stations_trajectory(np.clip(t, 0, seconds), st_p, st_r, cfg.hold_s, cfg.move_s)

    # board body in world: T_board_in_world = T_board_body_in_world @ board_in_board_body
    r_bbw = board_w * r_bb.inv()
    t_bbw = board_t - r_bbw.apply(t_bb)
    mp, mr = optical_at(mocap_t)
    cam_r = mr * r_oc.inv()  # camera_body_in_world = optical_in_world @ inverse(optical_in_camera_body)
    cam_p = mp - cam_r.apply(t_oc)
    cam_p, cam_r = _noisy(cam_p, cam_r, cfg, rng)
    n_m = len(mocap_t)
    bb_p, bb_r = _noisy(np.tile(t_bbw, (n_m, 1)), Rotation.from_quat(np.tile(r_bbw.as_quat(), (n_m, 1))), cfg, rng)
    mocap_ns = EPOCH_NS + np.round(mocap_t * 1e9).astype(np.int64)
    exp_ns = EPOCH_NS + np.round(exp_t * 1e9).astype(np.int64)
    stamp_ns = exp_ns + int(round(cfg.latency_s * 1e9))
    ep, er = optical_at(exp_t)
    renderer = BoardRenderer(cam, spec, seed=cfg.seed)
    with open(path, "wb") as f:
        w = Writer(f)
        pose_schema = w.register_msgdef("geometry_msgs/msg/PoseStamped", msgdefs.POSE_STAMPED)
        img_schema = w.register_msgdef("sensor_msgs/msg/CompressedImage", msgdefs.COMPRESSED_IMAGE)
        events = [(int(mocap_ns[i]) + 2_000_000, 0, i) for i in range(n_m)]
        events += [(int(stamp_ns[k]) + 8_000_000, 1, k) for k in range(len(exp_t))]
        events.sort()
        cq, bq = cam_r.as_quat(), bb_r.as_quat()
        for log_ns, kind, i in events:
            if kind == 0:
                write_pose(w, pose_schema, CAMERA_TOPIC, "mocap", int(mocap_ns[i]), cam_p[i], cq[i], log_ns)
                write_pose(w, pose_schema, BOARD_TOPIC, "mocap", int(mocap_ns[i]), bb_p[i], bq[i], log_ns)
            else:
                r_bo = er[i].inv() * board_w
                t_bo = er[i].inv().apply(board_t - ep[i])
                gray = renderer.render(r_bo.as_matrix(), t_bo, rng, noise=cfg.image_noise)
                write_image(w, img_schema, IMAGE_TOPIC, int(stamp_ns[i]), cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR),
                            cfg, log_ns)  # type: ignore[arg-type]
        w.finish()


def _pose_writer(path: Path, topics: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]) -> None:
    """topics: name -> (t_s (N,), position (N, 3), quaternion xyzw (N, 4)); written in time order."""
    with open(path, "wb") as f:
        w = Writer(f)
        schema = w.register_msgdef("geometry_msgs/msg/PoseStamped", msgdefs.POSE_STAMPED)
        events = sorted((int(EPOCH_NS + round(t[i] * 1e9)), name, i) for name, (t, _, _) in topics.items()
                        for i in range(len(t)))
        for t_ns, name, i in events:
            _, p, q = topics[name]
            write_pose(w, schema, name, "mocap", t_ns, p[i], q[i], t_ns + 2_000_000)
        w.finish()


def pivot_poses(cfg: CalibSynthConfig, rng: np.random.Generator, offset_m: np.ndarray, c: np.ndarray):
    """Finger body poses (t_s, position (N, 3), Rotation) pivoting about the fingertip resting at c.

    The hand rocks about two axes (``motion="full"``) or one (``"one-axis"``, degenerate); noisy per cfg.
    """
    t = np.arange(int(cfg.pivot_seconds * cfg.mocap_hz)) / cfg.mocap_hz
    base = Rotation.from_euler("xyz", rng.uniform(-30, 30, 3), degrees=True)
    a = 30 * np.sin(2 * np.pi * 0.4 * t)
    b = 25 * np.sin(2 * np.pi * 0.27 * t + 1.0) if cfg.motion == "full" else np.zeros_like(t)
    r = base * Rotation.from_euler("xy", np.column_stack([a, b]), degrees=True)
    p = c - r.apply(offset_m)
    p, r = _noisy(p, r, cfg, rng)
    return t, p, r


def pointing_poses(cfg: CalibSynthConfig, rng: np.random.Generator, rig: Rig, target: np.ndarray):
    """(t_s, finger position, finger Rotation, target position (N, 3)): pointing at ``target`` from 1-2 m."""
    t = np.arange(int(cfg.pointing_seconds * cfg.mocap_hz)) / cfg.mocap_hz
    ph = rng.uniform(0, 2 * np.pi, 4)
    tip = np.column_stack([0.9 + 0.35 * np.sin(2 * np.pi * 0.11 * t + ph[0]),
                           1.2 + 0.3 * np.sin(2 * np.pi * 0.17 * t + ph[1]),
                           -0.3 + 0.6 * np.sin(2 * np.pi * 0.07 * t + ph[2])])
    u = target - tip
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    if cfg.pointing_noise_deg > 0:
        u = Rotation.from_rotvec(rng.normal(0, np.radians(cfg.pointing_noise_deg), (len(t), 3))).apply(u)
    up = np.array([0.0, 1.0, 0.0])
    y = np.cross(up, u)
    y /= np.linalg.norm(y, axis=1, keepdims=True)
    z = np.cross(u, y)
    roll = 40 * np.sin(2 * np.pi * 0.23 * t + ph[3])
    canon = Rotation.from_matrix(np.stack([u, y, z], axis=2)) * Rotation.from_euler("x", roll[:, None], degrees=True)
    r_f = canon * rig.body_from_canonical.inv()  # r_f @ finger_axis = u
    p_f = tip - r_f.apply(rig.fingertip_offset_m)
    p_f, r_f = _noisy(p_f, r_f, cfg, rng)
    tgt_p, _ = _noisy(np.tile(target, (len(t), 1)), Rotation.identity(len(t)), cfg, rng)
    return t, p_f, r_f, tgt_p


def _write_pivot(path: Path, cfg: CalibSynthConfig, rng: np.random.Generator, rig: Rig, c: np.ndarray) -> None:
    t, p, r = pivot_poses(cfg, rng, rig.fingertip_offset_m, c)
    _pose_writer(path, {FINGER_TOPIC: (t, p, r.as_quat())})


def _write_pointing(path: Path, cfg: CalibSynthConfig, rng: np.random.Generator, rig: Rig, target: np.ndarray) -> None:
    t, p_f, r_f, tgt_p = pointing_poses(cfg, rng, rig, target)
    q_id = np.tile([0.0, 0.0, 0.0, 1.0], (len(t), 1))
    _pose_writer(path, {FINGER_TOPIC: (t, p_f, r_f.as_quat()), TARGET_TOPIC: (t, tgt_p, q_id)})


def track(name: str, t_s: np.ndarray, p: np.ndarray, r: Rotation | np.ndarray) -> PoseTrack:
    """A :class:`PoseTrack` from seconds, positions and rotations (for tests and notebooks)."""
    q = r.as_quat() if isinstance(r, Rotation) else np.asarray(r, float)
    return PoseTrack(name, (EPOCH_NS + np.round(np.asarray(t_s) * 1e9)).astype(np.int64), np.asarray(p, float), q)


# ---- geometry-level simulation (no images): controlled corner noise, for accuracy studies ----------

def _project_noisy(spec: BoardSpec, cam: CameraIntrinsics, r_bo: Rotation, t_bo: np.ndarray, noise_px: float,
                   rng: np.random.Generator) -> Detection:
    obj = spec.object_points()
    uv, _ = cv2.projectPoints(obj, r_bo.as_rotvec(), np.asarray(t_bo, float), cam.matrix,
                              np.array(cam.distortion, float))
    uv = uv.reshape(-1, 2)
    if noise_px > 0:
        uv = uv + rng.normal(0, noise_px, uv.shape)
    return Detection(np.arange(len(obj)), uv)


def simulate_intrinsic_views(spec: BoardSpec, cam: CameraIntrinsics, n: int, rng: np.random.Generator, *,
                             corner_noise_px: float = 0.0, tilt: bool = True) -> list:
    """``n`` screened views (status 'used') with the board's corners projected exactly (+ Gaussian noise).

    ``tilt=False`` puts every board face-on to the camera (a degenerate set, for tests).
    """
    from ..calibrate.intrinsics import ViewResult

    views = []
    for i, (r, t) in enumerate(intrinsic_view_poses(spec, cam, n, rng)):
        if not tilt:
            c = r.apply(board_centre(spec)) + t
            r = Rotation.identity()
            t = c - board_centre(spec)
        det = _project_noisy(spec, cam, r, t, corner_noise_px, rng)
        views.append(ViewResult(f"sim_{i:03d}", "used", corners=len(det.ids), detection=det))
    return views


def simulate_extrinsic_views(spec: BoardSpec, cfg: CalibSynthConfig, rng: np.random.Generator, *,
                             corner_noise_px: float = 0.0) -> tuple[list, dict]:
    """Views (camera body pose in board body from noisy MoCap, board PnP from noisy corners) and the truth.

    Same rig as :func:`synthesize_calibration` (seeded); ``cfg.mocap_noise_*`` perturb each MoCap pose.
    Returns (views, {"X": optical_in_camera_body 4x4, "Z": board_in_board_body 4x4}).
    """
    from ..calibrate.extrinsic import ExtrinsicView, pnp
    from ..calibrate.geometry import inv_T, make_T

    cam = cfg.camera
    rig = Rig.from_seed(cfg.seed)
    r_oc = Rotation.from_quat(rig.optical_in_camera_body_q)
    t_oc = np.asarray(rig.optical_in_camera_body_t, float)
    r_bb = Rotation.from_rotvec(rng.normal(0, 0.4, 3))
    t_bb = rng.normal(0, 0.05, 3)
    board_w = Rotation.from_matrix(np.column_stack([[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]]))
    board_t = np.array([1.0, 1.1, 0.0]) - board_w.apply(board_centre(spec))
    st_p, st_r = _extrinsic_stations(spec, cfg, rng, board_w, board_t)
    X = make_T(r_oc, t_oc)
    Z = make_T(r_bb, t_bb)
    views = []
    for k in range(len(st_p)):
        r_cw = st_r[k] * r_oc.inv()
        p_cw = st_p[k] - r_cw.apply(t_oc)
        r_bbw = board_w * r_bb.inv()
        t_bbw = board_t - r_bbw.apply(t_bb)
        (p_cw,), r_cw = _noisy(p_cw[None], Rotation.from_quat(r_cw.as_quat()[None]), cfg, rng)
        (t_bbw,), r_bbw = _noisy(t_bbw[None], Rotation.from_quat(r_bbw.as_quat()[None]), cfg, rng)
        A = inv_T(make_T(r_bbw[0], t_bbw)) @ make_T(r_cw[0], p_cw)
        r_bo = st_r[k].inv() * board_w
        t_bo = st_r[k].inv().apply(board_t - st_p[k])
        det = _project_noisy(spec, cam, r_bo, t_bo, corner_noise_px, rng)
        B, rms = pnp(spec, det, cam)
        views.append(ExtrinsicView(k, k, det, A, B, pnp_rms_px=rms))
    return views, {"X": X, "Z": Z}


def with_camera(cfg: CalibSynthConfig, width: int, height: int) -> CalibSynthConfig:
    """The same config with the camera scaled to ``width x height`` (same field of view)."""
    c = cfg.camera
    s = width / c.width
    cam = CameraIntrinsics(width, height, c.fx * s, c.fy * height / c.height, (c.cx + 0.5) * s - 0.5,
                           (c.cy + 0.5) * height / c.height - 0.5, c.distortion)
    return replace(cfg, camera=cam)
