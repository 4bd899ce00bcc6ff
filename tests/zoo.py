"""A zoo of test sessions for ``latency_s = "auto"``, independent of the estimator's arm model.

This is a TEST GENERATOR (not part of the package): it writes ordinary session folders
(session.toml with ``latency_s = "auto"``, recording.mcap in the ROS 2 format that ``pointdata synth``
writes, reusing only its MCAP message helpers) and ``zoo.json`` with the true latency and the seconds of sweeping
(``sweep_s``; ``sweep_view_s``: those with the hand in the image). Its renderer
is written from CONVENTIONS.md alone and shares nothing with pointdata.synth's renderer or with the
estimator: people are drawn as flat 2D shapes (torso ellipse, head, arm polylines of some pixel
width) over a textured background, with the nuisances real recordings have:

- arm width 0.5-3x a nominal forearm, straight arm / bent elbow / only the hand visible,
  sleeves of the background's colour, a second person walking through, whole-body sway,
  auto-exposure gain steps, motion blur, JPEG quality 40, sensor noise;
- 15 / 30 / 60 Hz cameras, 100 / 120 / 240 Hz MoCap, latency 0-200 ms, optional clock drift;
- pointing as people do it: quick movements between targets and long holds, or a still take with only
  the sync gesture (docs/sync.md: three quick up-down flicks at the start); 10 s to 120 s.

    python -m tests.zoo /tmp/zoo12 --count 64      # writes /tmp/zoo12/z000 ... (skips existing ones)
    python -m tests.zoo /tmp/zoo12b --count 64 --seed-offset 1000   # the held-out zoo: z1000 ...
"""

from __future__ import annotations

import argparse
import json
import shutil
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
from pointdata.synth import SynthConfig, msgdefs
from pointdata.synth.session import CAMERA_TOPIC, EPOCH_NS, FINGER_TOPIC, IMAGE_TOPIC, write_image as _write_image, write_pose as _write_pose

ARM_STYLES = ("straight", "bent", "hand")
MOTIONS = ("sweeps", "holds", "gesture")  # continuous sweeping / point-and-hold / still + sync gesture only


@dataclass(frozen=True)
class ZooConfig:
    seed: int = 0
    seconds: float = 10.0
    fps: float = 30.0
    mocap_hz: float = 120.0
    latency_s: float = 0.08
    drift_ppm: float = 0.0
    width: int = 320
    height: int = 240
    arm_scale: float = 1.0  # arm width relative to a 7 cm forearm
    arm_style: str = "straight"
    sleeve_matches_background: bool = False
    second_person: bool = False
    sway_m: float = 0.0  # amplitude of whole-body sway
    exposure_steps: int = 0
    motion_blur: bool = False
    jpeg_quality: int = 90
    motion: str = "sweeps"
    camera_motion: bool = False

    @property
    def name(self) -> str:
        return f"z{self.seed:03d}"


HELD_OUT = 1000  # seed offset of the held-out zoo: thresholds are set on zoo 0, reported on both (docs/sync.md)


def zoo_configs(count: int = 64, seed_offset: int = 0) -> list[ZooConfig]:
    """The zoo: ``count`` sessions drawn from seed 1000 + seed_offset + i, covering every factor of issue 12.

    ``seed_offset`` gives another zoo of the same design (the same mix of lengths, arm styles and takes)
    with other draws and other renderings: :data:`HELD_OUT` is the one the gates were not tuned on."""
    out = []
    for i in range(count):
        r = np.random.default_rng(1000 + seed_offset + i)
        long = i % 16 == 5  # 4 of 64 are 120 s long
        big = i % 5 == 0
        out.append(ZooConfig(
            seed=seed_offset + i,
            seconds=120.0 if long else float(r.choice([10.0, 10.0, 12.0, 20.0])),
            fps=float(r.choice([15.0, 30.0, 30.0, 60.0])) if not long else 15.0,
            mocap_hz=float(r.choice([100.0, 120.0, 240.0])),
            latency_s=float(np.round(r.uniform(0.0, 0.2), 4)),
            drift_ppm=0.0,
            width=640 if big else 320,
            height=480 if big else 240,
            arm_scale=float(np.round(np.exp(r.uniform(np.log(0.5), np.log(3.0))), 2)),
            arm_style=str(ARM_STYLES[i % 3]),
            sleeve_matches_background=bool(r.uniform() < 0.3),
            second_person=bool(r.uniform() < 0.3),
            sway_m=float(r.choice([0.0, 0.05, 0.12])),
            exposure_steps=int(r.choice([0, 0, 2, 5])),
            motion_blur=bool(r.uniform() < 0.4),
            jpeg_quality=int(r.choice([40, 75, 90])),
            motion=str(MOTIONS[0] if i % 4 in (0, 1) else MOTIONS[1] if i % 4 == 2 else MOTIONS[2]) if i % 8 != 7
            else "gesture",
            camera_motion=bool(r.uniform() < 0.3),
        ))
    return out


# ------------------------------------------------------------------------------------------ motion
def _min_jerk(a: np.ndarray, b: np.ndarray, x: np.ndarray) -> np.ndarray:
    s = 10 * x**3 - 15 * x**4 + 6 * x**5
    return a + (b - a) * s[:, None]  # rows: a[i] -> b[i] at phase x[i]


def _pointing_track(cfg: ZooConfig, t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(N, 2) yaw, pitch (deg, person's frame: yaw 0 = towards the camera's right side) over time t (s)."""
    keys_t, keys_v = [0.0], [np.array([rng.uniform(-40, 40), rng.uniform(-10, 25)])]
    tt = 0.0
    end = t[-1] + 1.0
    if cfg.motion == "gesture":
        # still, apart from the sync gesture at the start: three quick up-down flicks
        tt = 0.8
        keys_t.append(tt)
        keys_v.append(keys_v[0])
        for _ in range(3):
            for dp in (-35.0, 0.0):
                tt += 0.22
                keys_t.append(tt)
                keys_v.append(keys_v[0] + np.array([0.0, dp]))
        keys_t.append(end)
        keys_v.append(keys_v[0] + rng.normal(0, 1.0, 2))
    else:
        while tt < end:
            if cfg.motion == "holds" or rng.uniform() < 0.25:
                hold = rng.uniform(1.0, 4.0) if cfg.motion == "holds" else rng.uniform(0.2, 1.0)
                tt += hold
                keys_t.append(tt)
                keys_v.append(keys_v[-1] + rng.normal(0, 0.7, 2))
            move = rng.uniform(0.35, 1.4)
            tt += move
            keys_t.append(tt)
            keys_v.append(np.array([rng.uniform(-95, 95), rng.uniform(-35, 35)]))
    keys_t, keys_v = np.array(keys_t), np.array(keys_v)
    k = np.clip(np.searchsorted(keys_t, t, side="right") - 1, 0, len(keys_t) - 2)
    x = np.clip((t - keys_t[k]) / (keys_t[k + 1] - keys_t[k]), 0, 1)
    out = _min_jerk(keys_v[k], keys_v[k + 1], x)
    tremor = 0.4 * np.sin(2 * np.pi * 5.3 * t[:, None] + np.array([0.0, 1.3]))
    return out + tremor


class _Person:
    """A person standing in front of the camera (camera-at-rest optical frame: x right, y down, z forward)."""

    def __init__(self, cfg: ZooConfig, rng: np.random.Generator):
        self.cfg = cfg
        self.dist = rng.uniform(1.6, 3.4)
        self.lateral = rng.uniform(-0.4, 0.4)
        self.side = float(rng.choice([-1.0, 1.0]))
        self.upper, self.fore, self.hand = 0.30, 0.26, 0.18  # m; the hand includes the finger
        self.ph = rng.uniform(0, 2 * np.pi, 6)
        self.rng = rng

    def parts(self, t: np.ndarray, yp: np.ndarray) -> dict[str, np.ndarray]:
        cfg, ph = self.cfg, self.ph
        sway = cfg.sway_m * np.column_stack([np.sin(2 * np.pi * 0.37 * t + ph[0]), 0.3 * np.sin(2 * np.pi * 0.29 * t + ph[1]),
                                             np.sin(2 * np.pi * 0.23 * t + ph[2])])
        drift = np.column_stack([self.lateral + 0.3 * np.sin(2 * np.pi * 0.03 * t + ph[3]), np.zeros_like(t),
                                 self.dist + 0.5 * np.sin(2 * np.pi * 0.02 * t + ph[4])])
        chest = drift + sway + np.array([0.0, 0.1, 0.0])
        shoulder = chest + np.array([0.2 * self.side, -0.18, 0.0])
        yaw, pitch = np.radians(yp[:, 0]), np.radians(yp[:, 1])
        # pointing direction: yaw about the vertical (y down), 0 = sideways away from the body's centre
        u = np.column_stack([self.side * np.cos(pitch) * np.cos(yaw), np.sin(pitch), -np.cos(pitch) * np.sin(yaw)])
        if cfg.arm_style == "bent":
            elbow = shoulder + self.upper * _unit(np.column_stack([0.3 * u[:, 0], np.full_like(t, 0.9), 0.3 * u[:, 2]]))
            wrist = elbow + self.fore * u
        else:
            elbow = shoulder + self.upper * u
            wrist = elbow + self.fore * u
        tip = wrist + self.hand * u
        return {"chest": chest, "shoulder": shoulder, "elbow": elbow, "wrist": wrist, "tip": tip, "u": u}


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


class _Painter:
    def __init__(self, cfg: ZooConfig, k: np.ndarray, rng: np.random.Generator):
        self.cfg, self.k = cfg, k
        h, w = cfg.height, cfg.width
        base = rng.uniform(60, 200, 3)
        yy, xx = np.mgrid[0:h, 0:w] / max(h, w)
        bg = base[None, None] + 40 * (xx[..., None] * rng.normal(0, 1, 3) + yy[..., None] * rng.normal(0, 1, 3))
        for _ in range(25):  # furniture: rectangles and blobs
            c = base + rng.normal(0, 45, 3)
            x0, y0 = int(rng.uniform(0, w)), int(rng.uniform(0, h))
            cv2.rectangle(bg, (x0, y0), (x0 + int(rng.uniform(5, w / 4)), y0 + int(rng.uniform(5, h / 4))), c.tolist(), -1)
        self.bg = np.clip(bg + rng.normal(0, 4, bg.shape), 0, 255).astype(np.float32)
        self.bg_mean = self.bg.reshape(-1, 3).mean(0)
        self.shirt = rng.uniform(30, 220, 3)
        self.sleeve = self.bg_mean.copy() if cfg.sleeve_matches_background else self.shirt
        self.skin = np.array([120, 150, 200]) + rng.normal(0, 20, 3)
        self.other = rng.uniform(30, 220, 3)

    def proj(self, p: np.ndarray) -> tuple[np.ndarray, float]:
        z = max(float(p[2]), 0.2)
        return np.array([self.k[0, 0] * p[0] / z + self.k[0, 2], self.k[1, 1] * p[1] / z + self.k[1, 2]]), z

    def line(self, img, a, b, width_m, colour):
        (pa, za), (pb, zb) = self.proj(a), self.proj(b)
        th = max(1, int(round(width_m * self.k[0, 0] / (0.5 * (za + zb)))))
        cv2.line(img, tuple(int(v) for v in np.round(pa * 8)), tuple(int(v) for v in np.round(pb * 8)), colour.tolist(),
                 th, cv2.LINE_AA, 3)

    def ellipse(self, img, c, axes_m, colour):
        pc, z = self.proj(c)
        ax = (max(1, int(axes_m[0] * self.k[0, 0] / z * 8)), max(1, int(axes_m[1] * self.k[0, 0] / z * 8)))
        cv2.ellipse(img, tuple(int(v) for v in np.round(pc * 8)), ax, 0, 0, 360, colour.tolist(), -1, cv2.LINE_AA, 3)

    def draw(self, parts: dict, i: int, cam_rot: Rotation, other: dict | None) -> np.ndarray:
        """One sub-exposure: the scene seen by the camera rotated by ``cam_rot`` (optical frame)."""
        img = self.bg.copy()
        rinv = cam_rot.inv()

        def P(name, src=parts):  # noqa: N802
            return rinv.apply(src[name][i])

        if other is not None:
            self.ellipse(img, P("chest", other), (0.2, 0.35), self.other)
            self.ellipse(img, P("chest", other) + np.array([0, -0.45, 0]), (0.1, 0.12), self.skin)
            self.line(img, P("shoulder", other), P("tip", other), 0.08, self.other)
        if self.cfg.arm_style != "hand":
            self.ellipse(img, P("chest"), (0.21, 0.36), self.shirt)
            self.ellipse(img, P("chest") + np.array([0, -0.45, 0]), (0.1, 0.12), self.skin)
        w = 0.07 * self.cfg.arm_scale
        if self.cfg.arm_style != "hand":
            self.line(img, P("shoulder"), P("elbow"), 1.2 * w, self.sleeve)
            self.line(img, P("elbow"), P("wrist"), w, self.sleeve)
        self.line(img, P("wrist"), P("tip"), 0.8 * w, self.skin)
        return img


@dataclass
class _Scene:
    """What a session's motion is made of, drawn from its seed in a fixed order (``generate`` goes on from here,
    ``sweep_seconds_in_view`` needs no more)."""

    rng: np.random.Generator
    cam: CameraIntrinsics
    person: _Person
    painter: _Painter
    oic_q: Rotation
    oic_t: np.ndarray
    mount: Rotation
    axis: np.ndarray
    offset: np.ndarray
    world_from_rest: Rotation
    world_t: np.ndarray
    t_exp: np.ndarray
    mocap_t: np.ndarray
    dense_t: np.ndarray
    parts: dict


def _scene(cfg: ZooConfig) -> _Scene:
    rng = np.random.default_rng(cfg.seed)
    f = 0.95 * cfg.width
    cam = CameraIntrinsics(cfg.width, cfg.height, f, f, cfg.width / 2 - 0.5, cfg.height / 2 - 0.5, (0.0,) * 5)
    k = cam.matrix
    person = _Person(cfg, rng)
    painter = _Painter(cfg, k, rng)
    # the rig's calibration constants (arbitrary rigid body mountings)
    oic_q = Rotation.random(random_state=rng)
    oic_t = rng.normal(0, 0.04, 3)
    mount = Rotation.random(random_state=rng)  # finger body frame -> hand frame (x along the finger)
    axis = mount.inv().apply([1.0, 0.0, 0.0])
    offset = mount.inv().apply([0.03, 0.0, 0.0]) + rng.normal(0, 0.005, 3)
    world_from_rest = Rotation.random(random_state=rng)  # the MoCap world frame, arbitrary
    world_t = rng.normal(0, 1.0, 3)

    n_frames = int(cfg.seconds * cfg.fps)
    t_exp = 0.5 + np.arange(n_frames) / cfg.fps + rng.normal(0, 0.0005, n_frames)
    mocap_t = np.arange(int((cfg.seconds + 1.0) * cfg.mocap_hz) + 1) / cfg.mocap_hz
    # dense motion timeline; everything else is interpolated from it (sub-exposures for blur too)
    dense_t = np.arange(0, cfg.seconds + 1.0 + 0.01, 0.002)
    yp = _pointing_track(cfg, dense_t, rng)
    parts = person.parts(dense_t, yp)
    return _Scene(rng, cam, person, painter, oic_q, oic_t, mount, axis, offset, world_from_rest, world_t, t_exp, mocap_t,
                  dense_t, parts)


def _cam_rot(cfg: ZooConfig, tq: np.ndarray) -> Rotation:
    """The camera's rotation from its rest pose (optical frame) at times ``tq``: a slow wobble with camera_motion."""
    if not cfg.camera_motion:
        return Rotation.identity(len(tq))
    e = np.column_stack([1.5 * np.sin(2 * np.pi * 0.11 * tq), 2.0 * np.sin(2 * np.pi * 0.07 * tq + 1), np.zeros_like(tq)])
    return Rotation.from_euler("xyz", e, degrees=True)


def generate(out: Path, cfg: ZooConfig) -> Path:
    """Write one zoo session folder ``out`` (replaced if incomplete). Returns it."""
    done = out / "zoo.json"
    if done.is_file():
        return out
    if out.exists():
        shutil.rmtree(out)
    sc = _scene(cfg)
    rng, cam, k, person, painter = sc.rng, sc.cam, sc.cam.matrix, sc.person, sc.painter
    oic_q, oic_t, mount, axis, offset = sc.oic_q, sc.oic_t, sc.mount, sc.axis, sc.offset
    world_from_rest, world_t, t_exp, mocap_t, dense_t, parts = (sc.world_from_rest, sc.world_t, sc.t_exp, sc.mocap_t,
                                                                  sc.dense_t, sc.parts)
    n_frames = len(t_exp)
    roll = 30 * np.sin(2 * np.pi * 0.2 * dense_t + rng.uniform(0, 6))
    cam_rot_dense = _cam_rot(cfg, dense_t)
    other = None
    if cfg.second_person:  # walks across the room behind or beside, waving
        o_yp = np.column_stack([40 * np.sin(2 * np.pi * 0.7 * dense_t), 30 * np.sin(2 * np.pi * 0.45 * dense_t)])
        op = _Person(replace_cfg(cfg, arm_style="straight", sway_m=0.1), np.random.default_rng(cfg.seed + 99))
        op.dist, op.lateral = person.dist + rng.uniform(-0.3, 1.0), 0.0
        other = op.parts(dense_t, o_yp)
        walk = 1.5 * np.sin(2 * np.pi * dense_t / max(cfg.seconds, 8.0))
        for key in ("chest", "shoulder", "elbow", "wrist", "tip"):
            other[key] = other[key] + np.column_stack([walk, np.zeros_like(walk), np.zeros_like(walk)])

    def at(arr: np.ndarray, tq: np.ndarray) -> np.ndarray:
        return np.stack([np.interp(tq, dense_t, arr[:, j]) for j in range(arr.shape[1])], axis=1)

    def hand_rot(tq: np.ndarray) -> Rotation:
        u = _unit(at(parts["u"], tq))
        down = np.array([0.0, 1.0, 0.0])
        y = _unit(np.cross(down, u))
        z = np.cross(u, y)
        r = Rotation.from_matrix(np.stack([u, y, z], axis=2)) * Rotation.from_euler("x", np.interp(tq, dense_t, roll)[:, None],
                                                                                     degrees=True)
        return r

    # MoCap samples (world frame): camera body and finger body
    r_opt = world_from_rest * _cam_rot(cfg, mocap_t)  # optical -> world
    t_opt = np.repeat(world_t[None], len(mocap_t), 0)
    r_cb = r_opt * oic_q.inv()
    t_cb = t_opt - r_cb.apply(oic_t)
    r_f_rest = hand_rot(mocap_t) * mount  # finger body -> rest frame
    tip_rest = at(parts["tip"], mocap_t)
    r_f = world_from_rest * r_f_rest
    t_f = world_t + world_from_rest.apply(tip_rest) - r_f.apply(offset)
    mocap_noise = rng.normal(0, 0.0002, t_f.shape)
    t_f = t_f + mocap_noise

    # camera stamps: exposure + latency (+ drift)
    exp_ns = EPOCH_NS + np.round(t_exp * 1e9).astype(np.int64)
    stamp_ns = exp_ns + int(round(cfg.latency_s * 1e9))
    stamp_ns = stamp_ns + np.round((exp_ns - exp_ns[0]) * cfg.drift_ppm * 1e-6).astype(np.int64)
    mocap_ns = EPOCH_NS + np.round(mocap_t * 1e9).astype(np.int64)

    gains = np.ones(n_frames)
    for _ in range(cfg.exposure_steps):
        gains[int(rng.uniform(0, n_frames)):] *= rng.uniform(0.7, 1.35)
    blur_dt = np.linspace(-0.008, 0.008, 5) if cfg.motion_blur else np.zeros(1)

    session = Session(
        name=cfg.name, participant=f"Z{cfg.seed:03d}", environment="zoo", tags=("zoo",), camera=cam,
        calibration=Calibration(fingertip_offset_m=tuple(offset), finger_axis=tuple(axis / np.linalg.norm(axis)),
                                optical_in_camera_body=RigidTransform(tuple(oic_t), tuple(oic_q.as_quat()))),
        sync=SyncConfig(clock_offset_s=0.0, latency_s=0.0, max_gap_s=0.05),
        source=McapSourceConfig(path="recording.mcap", image_topic=IMAGE_TOPIC["compressed"],
                                camera_pose_topic=CAMERA_TOPIC, finger_pose_topic=FINGER_TOPIC),
        directory=out.resolve(),
    )
    wcfg = SynthConfig(image_encoding="jpeg", jpeg_quality=cfg.jpeg_quality)
    tmp = out.with_name(out.name + ".part")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    with open(tmp / "recording.mcap", "wb") as fh:
        w = Writer(fh)
        pose_schema = w.register_msgdef("geometry_msgs/msg/PoseStamped", msgdefs.POSE_STAMPED)
        img_schema = w.register_msgdef("sensor_msgs/msg/CompressedImage", msgdefs.COMPRESSED_IMAGE)
        events = [(int(mocap_ns[i]) + 2_000_000, 0, i) for i in range(len(mocap_t))]
        events += [(int(stamp_ns[j]) + 8_000_000, 1, j) for j in range(n_frames)]
        events.sort()
        cb_q, f_q = r_cb.as_quat(), r_f.as_quat()
        for log_ns, kind, i in events:
            if kind == 0:
                _write_pose(w, pose_schema, CAMERA_TOPIC, "mocap", int(mocap_ns[i]), t_cb[i], cb_q[i], log_ns)
                _write_pose(w, pose_schema, FINGER_TOPIC, "mocap", int(mocap_ns[i]), t_f[i], f_q[i], log_ns)
                continue
            acc = np.zeros((cfg.height, cfg.width, 3), np.float32)
            for dt in blur_dt:
                tq = t_exp[i] + dt
                j = int(round(tq / 0.002))
                acc += painter.draw(parts, j, cam_rot_dense[j], other)
            img = acc / len(blur_dt) * gains[i] + rng.normal(0, 2.0, acc.shape)
            _write_image(w, img_schema, IMAGE_TOPIC["compressed"], int(stamp_ns[i]),
                         np.clip(img, 0, 255).astype(np.uint8), wcfg, log_ns)
        w.finish()
    toml = session_toml(session).replace("latency_s = 0.0", 'latency_s = "auto"', 1)
    (tmp / "session.toml").write_text(toml + "\n# written by tests/zoo.py (a test generator)\n", encoding="utf-8")
    sweep = {"sweep_s": _sweep_seconds(sc), "sweep_view_s": sweep_seconds_in_view(cfg, sc)}
    (tmp / "zoo.json").write_text(json.dumps({**asdict(cfg), **sweep}, indent=1))
    tmp.rename(out)
    return out


def _sweeping(sc: _Scene) -> np.ndarray:
    """The samples of the dense timeline inside the take (first to last exposure) in which the tip moves faster than
    0.5 m/s."""
    v = np.linalg.norm(np.gradient(sc.parts["tip"], sc.dense_t, axis=0), axis=1)
    return (v > 0.5) & (sc.dense_t >= sc.t_exp[0]) & (sc.dense_t <= sc.t_exp[-1])


def _sweep_seconds(sc: _Scene) -> float:
    """Seconds of the take in which the hand moves faster than 0.5 m/s (the truth's sweeping time, ``sweep_s``)."""
    return float(np.sum(_sweeping(sc)) * (sc.dense_t[1] - sc.dense_t[0]))


def sweep_seconds_in_view(cfg: ZooConfig, sc: _Scene | None = None) -> float:
    """Seconds of sweeping (as ``sweep_s``) in which the hand is in the image: its tip, its wrist or the middle of the
    two projects inside the frame in front of the camera. A sweep out of the frame is in no image; ``sweep_s`` counts
    it. Without the session's scene ``sc``, replays its seed (no image drawn)."""
    sc = sc if sc is not None else _scene(cfg)
    k, dense_t, parts = sc.cam.matrix, sc.dense_t, sc.parts
    rinv = _cam_rot(cfg, dense_t).inv()
    seen = np.zeros(len(dense_t), bool)
    for p in (parts["tip"], parts["wrist"], 0.5 * (parts["tip"] + parts["wrist"])):
        q = rinv.apply(p)
        z = q[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u, w = k[0, 0] * q[:, 0] / z + k[0, 2], k[1, 1] * q[:, 1] / z + k[1, 2]
        seen |= (z > 0.2) & (u >= 0) & (u < cfg.width) & (w >= 0) & (w < cfg.height)
    return float(np.sum(_sweeping(sc) & seen) * (dense_t[1] - dense_t[0]))


def replace_cfg(cfg: ZooConfig, **kw) -> ZooConfig:
    from dataclasses import replace

    return replace(cfg, **kw)


def build(root: Path, configs: list[ZooConfig], jobs: int = 1) -> list[Path]:
    root.mkdir(parents=True, exist_ok=True)
    if jobs <= 1:
        return [generate(root / c.name, c) for c in configs]
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(jobs) as ex:
        return list(ex.map(generate, [root / c.name for c in configs], configs))


def truth(session_dir: Path) -> dict:
    """The session's zoo.json: its ZooConfig, ``sweep_s`` and ``sweep_view_s`` (computed here where a session was
    rendered before the zoo wrote it)."""
    t = json.loads((Path(session_dir) / "zoo.json").read_text())
    if "sweep_view_s" not in t:
        t["sweep_view_s"] = sweep_seconds_in_view(config_from(t))
    return t


def config_from(fields: dict) -> ZooConfig:
    """The ZooConfig in a zoo.json or a bench row (a row has no height: the zoo's frames are 4:3)."""
    names = ZooConfig.__dataclass_fields__
    kw = {k: fields[k] for k in names if k in fields}
    kw.setdefault("height", int(fields["width"]) * 3 // 4)
    return ZooConfig(**kw)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("root", type=Path)
    ap.add_argument("--count", type=int, default=64)
    ap.add_argument("--only", default="", help="comma-separated seeds")
    ap.add_argument("--seed-offset", type=int, default=0, help=f"{HELD_OUT}: the held-out zoo")
    ap.add_argument("--jobs", type=int, default=1)
    a = ap.parse_args()
    cfgs = zoo_configs(a.count, a.seed_offset)
    if a.only:
        keep = {int(s) for s in a.only.split(",")}
        cfgs = [c for c in cfgs if c.seed in keep]
    for p in build(a.root, cfgs, a.jobs):
        print(p)
