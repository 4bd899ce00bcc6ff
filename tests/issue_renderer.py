"""The "different, simple renderer" of the latency bug report, re-created to test ``latency_s = "auto"``.

The report: on sessions rendered as a straight arm line of fixed pixel width from the fingertip back
along the finger, over a flat background (30 Hz JPEG, 120 Hz MoCap, true latency 80 ms, 12 s, yaw
sweeping +-95 deg and pitch +-35 deg while the fingertip drifts in distance and azimuth), ingest printed
an estimate with a confidence and the labels were silently wrong (14 px / 24 px / 34 px with faster
drift, 14 px with slow drift).

Written from the contract (docs/CONVENTIONS.md) and that report alone, without reading the estimator or any
other renderer of the project, so that it shares no modelling assumptions with them (by a helper of issue
12's eighteenth round). Added afterwards by the estimator's author: the arm's tone (``ARM_TONES``), after
the first run showed that the one skin tone drawn was as bright in grey as the background (docs/sync.md). What it shares
with the project is only the file format: the session.toml dataclasses and writer
(:mod:`pointdata.session`) and the ROS 2 MCAP writing helpers of :mod:`pointdata.synth.session`
(topics, ``write_pose``, ``write_image``, ``EPOCH_NS``, the message definitions).

Scene (CONVENTIONS.md frames): a static camera rigid body at an arbitrary pose in the MoCap world, the
optical frame at ``optical_in_camera_body`` in it, pinhole intrinsics without distortion. The motion is
scripted in the label frame ``camera`` (x forward, y left, z up): the fingertip at 1-3 m, drifting in
distance and azimuth; the pointing direction d = (cos yaw cos pitch, sin yaw cos pitch, -sin pitch)
sweeping in yaw / pitch by minimum-jerk moves between random way points (so not one frequency), with a
slow roll about the finger. The finger rigid body's pose follows from the rig constants
(``fingertip_offset_m``, ``finger_axis``). MoCap samples that motion at ``mocap_hz``; each image shows the
scene at its exposure time t and is stamped ``t + latency_s`` (one clock, ``clock_offset_s = 0``).

Image: uniform mid grey with Gaussian sensor noise; the arm is a band of fixed width ``width_px`` with
flat ends (anti-aliased by signed distance) along the projection of the segment from the fingertip to a
point ``arm_m`` back along the finger direction, clipped at a near plane; where that projection is
shorter than a pixel (pointing along the line of sight) a disc of the same width at the fingertip.

    python -m tests.issue_renderer ROOT --count N [--seed-offset K] [--only NAME,NAME]

writes ROOT/<name>/ (session.toml, recording.mcap, truth.json, truth_frames.csv) for each config,
skipping folders that exist. Config i (i = seed_offset .. seed_offset + count - 1) is the i-th reported
case for i < 4, otherwise a draw seeded by i.
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np
from mcap_ros2.writer import Writer
from scipy.spatial.transform import Rotation

from pointdata.session import (
    Calibration,
    CameraIntrinsics,
    McapSourceConfig,
    RigidTransform,
    Session,
    SyncConfig,
    session_toml,
)
from pointdata.synth import msgdefs
from pointdata.synth.session import CAMERA_TOPIC, EPOCH_NS, FINGER_TOPIC, IMAGE_TOPIC, write_image, write_pose

# p_optical = CAM_TO_OPT @ p_camera (CONVENTIONS.md: p_camera = (z, -x, -y) of p_optical)
CAM_TO_OPT = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
MOCAP_MARGIN_S = 0.25  # MoCap starts this long before the camera and stops this long after it
NEAR_M = 0.05  # the arm segment is clipped where it comes closer than this to the camera plane
# the arm's colour (BGR) over the mid-grey (128) background: luma (0.114 B + 0.587 G + 0.299 R) 90, 183, 40 and 126
ARM_TONES = {"dark": (60.0, 80.0, 120.0), "light": (150.0, 170.0, 220.0), "sleeve": (40.0, 40.0, 40.0),
             "isoluminant": (70.0, 105.0, 190.0)}  # the last: a skin tone nearly as bright as the background


@dataclass(frozen=True)
class LineConfig:
    seed: int
    seconds: float = 12.0
    fps: float = 30.0
    mocap_hz: float = 120.0
    latency_s: float = 0.08
    width_px: int = 14
    arm_tone: str = "dark"  # a key of ARM_TONES
    drift: str = "fast"  # "fast": tens of cm / ~10 deg over a few s; "slow": a few cm / deg over 12 s
    width: int = 640
    height: int = 480
    jpeg_quality: int = 90
    yaw_max_deg: float = 95.0
    pitch_max_deg: float = 35.0
    arm_m: float = 0.6  # the line goes from the fingertip this far back along the finger
    noise_sigma: float = 2.0  # sensor noise, grey levels
    max_gap_s: float = 0.05
    image_encoding: str = "jpeg"  # what pointdata.synth.session.write_image reads

    @property
    def name(self) -> str:
        return (f"line-s{self.seed:04d}-w{self.width_px}-{self.arm_tone[:3]}-{self.drift}-f{self.fps:g}"
                f"-m{self.mocap_hz:g}-l{round(self.latency_s * 1000):03d}-q{self.jpeg_quality}")


REPORTED = ((14, "fast"), (24, "fast"), (34, "fast"), (14, "slow"))


def line_config(i: int) -> LineConfig:
    """Config number i: the reported cases for i < 4 (latency 80 ms), then seeded draws."""
    if i < len(REPORTED):
        w, drift = REPORTED[i]
        return LineConfig(seed=i, width_px=w, drift=drift)
    rng = np.random.default_rng([20250, i])
    return LineConfig(
        seed=i,
        width_px=int(rng.integers(8, 41)),
        drift=str(rng.choice(["fast", "slow"])),
        arm_tone=str(rng.choice(list(ARM_TONES))),
        latency_s=round(float(rng.uniform(0.0, 0.2)), 4),
        fps=float(rng.choice([15.0, 30.0, 60.0])),
        mocap_hz=float(rng.choice([100.0, 120.0, 240.0])),
        jpeg_quality=int(rng.integers(40, 96)),
    )


def line_configs(count: int, seed_offset: int = 0) -> list[LineConfig]:
    return [line_config(i) for i in range(seed_offset, seed_offset + count)]


# --------------------------------------------------------------------------- the rig and the motion


class Scene:
    """The rig constants and the continuous motion of one config (everything drawn from its seed)."""

    def __init__(self, cfg: LineConfig):
        rng = np.random.default_rng([7, cfg.seed])
        self.cfg = cfg
        f = rng.uniform(500, 560)
        self.camera = CameraIntrinsics(
            width=cfg.width, height=cfg.height, fx=f, fy=f * rng.uniform(0.995, 1.005),
            cx=(cfg.width - 1) / 2 + rng.uniform(-6, 6), cy=(cfg.height - 1) / 2 + rng.uniform(-6, 6))
        # camera body: arbitrary pose in the world; optical frame: body x forward, y left, z up, tilted a little
        self.cb_R = Rotation.random(random_state=rng)
        self.cb_t = rng.uniform([-1, 1, -3], [1, 2, -1])
        base = Rotation.from_matrix(CAM_TO_OPT.T)  # optical axes in a body that is x forward, y left, z up
        self.oc_R = base * Rotation.from_rotvec(rng.normal(0, np.radians(3), 3))
        self.oc_t = rng.uniform(-0.05, 0.05, 3)
        # the label frame in the world: R_cam_in_world = R_optical_in_world @ CAM_TO_OPT
        self.opt_R = self.cb_R * self.oc_R
        self.opt_t = self.cb_R.apply(self.oc_t) + self.cb_t
        self.cam_R = self.opt_R * Rotation.from_matrix(CAM_TO_OPT)
        # the finger body: the labelled point and the pointing axis in its frame
        self.offset = np.array([rng.uniform(0.03, 0.05), rng.uniform(-0.01, 0.01), rng.uniform(-0.012, 0.0)])
        axis = np.array([1.0, *rng.normal(0, 0.12, 2)])
        self.axis = axis / np.linalg.norm(axis)
        self.axis_R = Rotation.align_vectors([self.axis], [[1.0, 0.0, 0.0]])[0]  # e_x -> axis
        # the motion
        self.yaw = _sweeps(rng, cfg.seconds, cfg.yaw_max_deg, 0.75, (2.0, 3.5))
        self.pitch = _sweeps(rng, cfg.seconds, cfg.pitch_max_deg, 0.4, (1.3, 3.0))
        fast = cfg.drift == "fast"
        self.r0 = rng.uniform(1.6, 2.4) if fast else rng.uniform(1.3, 2.7)
        self.az0 = rng.uniform(-5, 5) if fast else rng.uniform(-12, 12)
        self.el0 = rng.uniform(-8, 2)
        self.drift_r = _wobble(rng, [0.3, 0.15], [3.5, 2.2]) if fast else _wobble(rng, [0.12], [30.0])
        self.drift_az = _wobble(rng, [11.0, 4.0], [4.5, 2.7]) if fast else _wobble(rng, [3.0], [40.0])
        self.drift_el = _wobble(rng, [2.0], [5.0]) if fast else _wobble(rng, [1.0], [35.0])
        self.roll = _wobble(rng, [25.0], [rng.uniform(4, 7)])
        self.roll0 = rng.uniform(-180, 180)

    def label_frame(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Fingertip p (camera frame, m), direction d (unit), yaw and pitch (deg) at times t (s)."""
        r = self.r0 + self.drift_r(t)
        az, el = np.radians(self.az0 + self.drift_az(t)), np.radians(self.el0 + self.drift_el(t))
        p = np.stack([r * np.cos(el) * np.cos(az), r * np.cos(el) * np.sin(az), r * np.sin(el)], axis=1)
        yaw, pitch = self.yaw(t), self.pitch(t)
        y, q = np.radians(yaw), np.radians(pitch)
        d = np.stack([np.cos(y) * np.cos(q), np.sin(y) * np.cos(q), -np.sin(q)], axis=1)
        return p, d, yaw, pitch

    def finger_in_world(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The finger rigid body's pose in the world at times t: position (n, 3) and quaternion xyzw (n, 4)."""
        p, _, yaw, pitch = self.label_frame(t)
        # finger body in the camera frame: axis -> d(yaw, pitch) (Rz(yaw) Ry(pitch) maps e_x to d), with roll
        R_fc = (Rotation.from_euler("ZY", np.stack([yaw, pitch], 1), degrees=True)
                * Rotation.from_euler("X", (self.roll0 + self.roll(t))[:, None], degrees=True) * self.axis_R.inv())
        R_fw = self.cam_R * R_fc
        tip_w = self.cam_R.apply(p) + self.opt_t
        q = R_fw.as_quat()
        q *= np.where(np.cumprod(np.sign(np.r_[1.0, np.sum(q[1:] * q[:-1], 1)])) < 0, -1.0, 1.0)[:, None]
        return tip_w - R_fw.apply(self.offset), q

    def project(self, p_cam: np.ndarray) -> np.ndarray:
        """Pixel (u, v) of camera-frame points (OpenCV: integer coordinates are pixel centres)."""
        o = p_cam @ CAM_TO_OPT.T
        c = self.camera
        return np.stack([c.fx * o[:, 0] / o[:, 2] + c.cx, c.fy * o[:, 1] / o[:, 2] + c.cy], axis=1)


def _sweeps(rng, seconds: float, amp: float, low: float, dur: tuple[float, float]):
    """Minimum-jerk moves between way points alternating in sign (+-amp first, then +-[low, 1] * amp),
    each lasting dur s, with short holds: smooth, with a spread of sweep speeds and lengths."""
    sign = rng.choice([-1.0, 1.0])
    times, values = [0.0], [rng.uniform(-0.3, 0.3) * amp]
    k = 0
    while times[-1] < seconds + 1:
        target = sign * amp * (1.0 if k < 2 else rng.uniform(low, 1.0))
        times.append(times[-1] + rng.uniform(*dur))
        values.append(target)
        hold = rng.uniform(0.0, 0.4)
        if hold > 0.15:
            times.append(times[-1] + hold)
            values.append(target)
        sign, k = -sign, k + 1
    times, values = np.array(times), np.array(values)

    def f(t):
        t = np.asarray(t, float)
        j = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
        s = np.clip((t - times[j]) / (times[j + 1] - times[j]), 0.0, 1.0)
        return values[j] + (values[j + 1] - values[j]) * s**3 * (10 - 15 * s + 6 * s**2)

    return f


def _wobble(rng, amps, periods):
    """A sum of sinusoids with random phases (and periods jittered by +-15 %)."""
    parts = [(a, 2 * np.pi / (T * rng.uniform(0.85, 1.15)), rng.uniform(0, 2 * np.pi)) for a, T in zip(amps, periods)]
    return lambda t: sum(a * np.sin(w * np.asarray(t, float) + ph) for a, w, ph in parts)


# --------------------------------------------------------------------------- drawing


def arm_ends(scene: Scene, p: np.ndarray, d: np.ndarray) -> np.ndarray | None:
    """Pixels (2, 2) of the arm line's two ends: the fingertip p and the point arm_m back along -d, that
    one moved along the segment to the near plane if it is closer; None if the fingertip is not in front."""
    a, b = p, p - scene.cfg.arm_m * d
    za, zb = a[0], b[0]  # camera x = depth along the optical axis
    if za <= NEAR_M:
        return None
    if zb < NEAR_M:
        b = a + (b - a) * (za - NEAR_M) / (za - zb)
    return scene.project(np.stack([a, b]))


def draw(scene: Scene, ends: np.ndarray | None) -> np.ndarray:
    """One BGR image: grey background with noise, the arm a band of width width_px with flat ends at
    ``ends`` (a disc at the fingertip where they are under a pixel apart). Anti-aliased by each pixel's
    signed distance d to the shape's outline (coverage clip(0.5 - d, 0, 1), exact for straight edges;
    pixel centres at integer coordinates). The noise comes from OpenCV's RNG (``generate`` seeds it)."""
    cfg = scene.cfg
    img = np.full((cfg.height, cfg.width, 3), 128.0, np.float32)
    if ends is not None:
        tip, back = ends
        r = cfg.width_px / 2
        lo = np.clip(np.floor(np.minimum(tip, back) - r - 2), 0, [cfg.width, cfg.height]).astype(int)
        hi = np.clip(np.ceil(np.maximum(tip, back) + r + 2), 0, [cfg.width, cfg.height]).astype(int)
        ys, xs = np.mgrid[lo[1]:hi[1], lo[0]:hi[0]].astype(np.float64)
        x, y = xs - tip[0], ys - tip[1]
        length = float(np.hypot(*(back - tip)))
        if length >= 1.0:
            ax, ay = (back - tip) / length
            s, c = x * ax + y * ay, y * ax - x * ay  # along the arm from the tip, and across it
            dist = np.maximum(np.abs(c) - r, np.maximum(-s, s - length))
        else:
            dist = np.hypot(x, y) - r
        alpha = np.clip(0.5 - dist, 0.0, 1.0)[..., None].astype(np.float32)
        colour = np.array(ARM_TONES[cfg.arm_tone], np.float32)
        box = img[lo[1]:hi[1], lo[0]:hi[0]]
        box[:] = box * (1 - alpha) + colour * alpha
    noise = cv2.randn(np.empty(img.shape, np.int16), (0.0,) * 3, (cfg.noise_sigma,) * 3)
    return np.clip(np.round(img) + noise, 0, 255).astype(np.uint8)


# --------------------------------------------------------------------------- the session


def _times(cfg: LineConfig, rng) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """MoCap sample times, exposure times and stamps (int64 ns, one clock). The camera runs for
    ``seconds`` from EPOCH_NS (first exposure a random fraction of a frame later); MoCap from
    MOCAP_MARGIN_S before to MOCAP_MARGIN_S after, so that every shift in 0-0.25 s keeps all frames."""
    n_mocap = int((cfg.seconds + 2 * MOCAP_MARGIN_S) * cfg.mocap_hz) + 1
    mocap_ns = EPOCH_NS + np.round((np.arange(n_mocap) / cfg.mocap_hz - MOCAP_MARGIN_S) * 1e9).astype(np.int64)
    first = rng.uniform(0.0, 1.0 / cfg.fps)
    n = int((cfg.seconds - first) * cfg.fps)
    exp_ns = EPOCH_NS + np.round((first + np.arange(n) / cfg.fps) * 1e9).astype(np.int64)
    return mocap_ns, exp_ns, exp_ns + round(cfg.latency_s * 1e9)


def _session(cfg: LineConfig, scene: Scene, out: Path) -> Session:
    return Session(
        name=cfg.name, participant=f"L{cfg.seed:04d}", environment="flat-grey", tags=("issue-renderer",),
        camera=scene.camera,
        calibration=Calibration(
            fingertip_offset_m=tuple(float(v) for v in scene.offset),
            finger_axis=tuple(float(v) for v in scene.axis),
            optical_in_camera_body=RigidTransform(tuple(float(v) for v in scene.oc_t),
                                                  tuple(float(v) for v in scene.oc_R.as_quat())),
        ),
        sync=SyncConfig(clock_offset_s=0.0, latency_s=0.0, max_gap_s=cfg.max_gap_s, latency_auto=True),
        source=McapSourceConfig(path="recording.mcap", image_topic=IMAGE_TOPIC["compressed"],
                                camera_pose_topic=CAMERA_TOPIC, finger_pose_topic=FINGER_TOPIC),
        directory=out.resolve(),
    )


def generate(out: Path, cfg: LineConfig) -> Path:
    """Write the session folder ``out`` (replaced if it exists): session.toml, recording.mcap, truth.json,
    truth_frames.csv (per frame: stamp and exposure ns, the true label, and the pixels, in the source image's size,
    of the fingertip and of the arm line's other end)."""
    out = Path(out)
    tmp = out.with_name(out.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    scene = Scene(cfg)
    rng = np.random.default_rng([11, cfg.seed])
    cv2.setRNGSeed(cfg.seed)  # the sensor noise of draw()
    mocap_ns, exp_ns, stamp_ns = _times(cfg, rng)
    fin_p, fin_q = scene.finger_in_world((mocap_ns - EPOCH_NS) / 1e9)
    cam_q = scene.cb_R.as_quat()
    t_exp = (exp_ns - EPOCH_NS) / 1e9
    p, d, yaw, pitch = scene.label_frame(t_exp)
    ends = [arm_ends(scene, p[k], d[k]) for k in range(len(exp_ns))]
    nan2 = np.full((2, 2), np.nan)
    uv = np.array([nan2 if e is None else e for e in ends])  # (frames, tip / back, u / v)
    with open(tmp / "recording.mcap", "wb") as f:
        w = Writer(f)
        pose_schema = w.register_msgdef("geometry_msgs/msg/PoseStamped", msgdefs.POSE_STAMPED)
        img_schema = w.register_msgdef("sensor_msgs/msg/CompressedImage", msgdefs.COMPRESSED_IMAGE)
        # merged by receive (log) time: poses 2 ms, images 8 ms after their stamps
        events = sorted([(int(t) + 2_000_000, 0, i) for i, t in enumerate(mocap_ns)]
                        + [(int(t) + 8_000_000, 1, k) for k, t in enumerate(stamp_ns)])
        for log_ns, kind, i in events:
            if kind == 0:
                write_pose(w, pose_schema, CAMERA_TOPIC, "mocap", int(mocap_ns[i]), scene.cb_t, cam_q, log_ns)
                write_pose(w, pose_schema, FINGER_TOPIC, "mocap", int(mocap_ns[i]), fin_p[i], fin_q[i], log_ns)
            else:
                write_image(w, img_schema, IMAGE_TOPIC["compressed"], int(stamp_ns[i]), draw(scene, ends[i]),
                            cfg, log_ns)
        w.finish()
    (tmp / "session.toml").write_text(
        f"# written by tests/issue_renderer.py ({cfg.name}); truth in truth.json\n"
        + session_toml(_session(cfg, scene, out)), encoding="utf-8")
    (tmp / "truth.json").write_text(json.dumps({
        "latency_s": cfg.latency_s, "clock_offset_s": 0.0, "config": asdict(cfg), "name": cfg.name,
        "frames": len(exp_ns), "mocap_samples": len(mocap_ns),
    }, indent=2), encoding="utf-8")
    with open(tmp / "truth_frames.csv", "w", newline="") as f:
        wr = csv.writer(f)
        wr.writerow(["frame_index", "stamp_ns", "exposure_ns", "x_m", "y_m", "z_m", "yaw_deg", "pitch_deg", "u_px", "v_px",
                     "arm_back_u_px", "arm_back_v_px"])
        for k in range(len(exp_ns)):
            wr.writerow([k, int(stamp_ns[k]), int(exp_ns[k]), *(f"{v:.9f}" for v in p[k]), f"{yaw[k]:.9f}",
                         f"{pitch[k]:.9f}", *(f"{v:.6f}" for v in uv[k].ravel())])
    shutil.rmtree(out, ignore_errors=True)
    tmp.rename(out)
    return out


def truth(session_dir) -> dict:
    return json.loads((Path(session_dir) / "truth.json").read_text(encoding="utf-8"))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.issue_renderer", description=__doc__.split("\n\n")[0])
    ap.add_argument("root", type=Path)
    ap.add_argument("--count", type=int, default=4)
    ap.add_argument("--seed-offset", type=int, default=0)
    ap.add_argument("--only", default="", help="comma-separated session names or config numbers")
    args = ap.parse_args(argv)
    only = {s.strip() for s in args.only.split(",") if s.strip()}
    for cfg in line_configs(args.count, args.seed_offset):
        if only and cfg.name not in only and str(cfg.seed) not in only:
            continue
        dest = args.root / cfg.name
        if dest.exists():
            print(f"{dest}: exists, skipped")
            continue
        t0 = time.perf_counter()
        generate(dest, cfg)
        print(f"{dest}: {truth(dest)['frames']} frames, latency {cfg.latency_s * 1000:.1f} ms "
              f"({time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
