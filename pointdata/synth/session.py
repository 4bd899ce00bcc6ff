"""``pointdata synth``: write a recording session with known ground truth.

OUT_DIR/session.toml, OUT_DIR/recording.mcap (ROS 2 CDR: PoseStamped for both bodies at
``mocap_hz``, CompressedImage JPEG or raw Image frames at ``fps``) and OUT_DIR/truth.parquet
(the exact label of every frame, from the continuous motion at its exposure time).

With ``truth`` (default), the truth of the other sets, in the formats users import:

    OUT_DIR/truth/masks.json        COCO instances (compressed RLE, category "arm") of every lifted arm, at the
                                    recording's image size; file_name ``<session>/<frame_index:06d>.jpg`` (what
                                    ``pointdata masks import DATASET masks.json --format coco`` matches)
    OUT_DIR/truth/labels.csv        sample_id, pointing (1/0), tags (multi-user; sitting; dual-arm; gloves;
                                    out-of-frame), phase, posture (``pointdata labels import ... --format csv``)
    OUT_DIR/truth/depth/NNNNNN.png  the true depth per frame: uint16 millimetres along the optical axis, at the
                                    recording's image size, 0 = no depth (``pointdata depth --provider truth``)

``scenes`` scripts the person: phases (pointing, pointing with the other arm up, waving, holding an
object, both arms up, arm down), postures (standing, walking, sitting, crouching), a bystander in
some segments, body size, gloves and sleeves per session, distance 0.6-4.8 m, yaw up to +-122 deg.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

import cv2
import numpy as np
import pandas as pd
from mcap_ros2.writer import Writer
from scipy.spatial.transform import Rotation

from .. import _fs
from ..errors import PointdataError
from ..geometry import Poses, label_from_poses, to_optical
from ..session import (
    Calibration,
    CameraIntrinsics,
    McapSourceConfig,
    RigidTransform,
    Session,
    SyncConfig,
    session_toml,
)
from . import msgdefs
from .render import Renderer
from .rig import Rig

EPOCH_NS = 1_765_000_000_000_000_000  # recordings start in Dec 2025 (MoCap clock)
IMAGE_ENCODINGS = ("jpeg", "png", "rgb8", "bgr8", "mono8")
DROPOUT_MODES = ("nan", "zero", "missing")


@dataclass(frozen=True)
class SynthConfig:
    """Parameters of a synthetic session. Times in seconds; noise as 1-sigma."""

    seconds: float = 10.0
    fps: float = 30.0
    mocap_hz: float = 120.0
    latency_s: float = 0.045
    clock_offset_s: float = 0.0
    drift_ppm: float = 0.0  # camera clock runs fast by this much: stamps gain drift_ppm * 1e-6 * (t - first exposure)
    jitter_s: float = 0.0  # 1-sigma irregularity of the frame exposure times (stamps follow exactly)
    mocap_noise_mm: float = 0.0
    mocap_noise_deg: float = 0.0
    dropouts: int = 0  # finger-body dropout windows
    dropout_s: float = 0.3
    dropout_mode: str = "nan"  # "nan": PoseStamped with NaN values; "zero": all-zero pose (lost tracking); "missing": no messages
    max_gap_s: float = 0.05
    camera_motion: float = 1.0  # 0: static camera
    seed: int = 0
    image_encoding: str = "jpeg"
    jpeg_quality: int = 90
    participant: str = "P01"
    environment: str = "synth-lab"
    tags: tuple[str, ...] = ()
    session: str | None = None
    scenes: bool = False  # scripted phases: pointing / lifted not pointing / arm down, postures, a second person
    truth: bool = True  # write SESSION/truth/: masks.json (COCO), labels.csv, depth/*.png
    camera: CameraIntrinsics = field(
        default_factory=lambda: CameraIntrinsics(640, 480, 610.0, 612.0, 318.5, 242.25, (0.0, 0.0, 0.0, 0.0, 0.0))
    )

    def validate(self) -> None:
        checks = [
            (self.seconds * self.fps >= 1, f"seconds * fps must give at least one frame (got {self.seconds} s at {self.fps} fps)"),
            (self.fps > 0 and self.mocap_hz > 0, "fps and mocap_hz must be > 0"),
            (self.latency_s >= 0, "latency_s must be >= 0"),
            (self.jitter_s >= 0 and self.mocap_noise_mm >= 0 and self.mocap_noise_deg >= 0, "noise must be >= 0"),
            (self.dropouts >= 0 and self.dropout_s > 0, "dropouts must be >= 0 and dropout_s > 0"),
            (self.dropout_mode in DROPOUT_MODES, f"dropout_mode must be one of {DROPOUT_MODES}, not {self.dropout_mode!r}"),
            (self.image_encoding in IMAGE_ENCODINGS, f"image_encoding must be one of {IMAGE_ENCODINGS}"),
        ]
        for ok, msg in checks:
            if not ok:
                raise PointdataError(msg, item="synth")


IMAGE_TOPIC = {"compressed": "/camera/image/compressed", "raw": "/camera/image_raw"}
CAMERA_TOPIC = "/mocap/camera/pose"
FINGER_TOPIC = "/mocap/finger/pose"


def _exposure_times(cfg: SynthConfig, rng: np.random.Generator) -> np.ndarray:
    """Exposure times (s from start, MoCap clock): ~fps with jitter, strictly increasing."""
    n = int(np.floor(cfg.seconds * cfg.fps))
    base = 0.5 + np.arange(n) / cfg.fps  # MoCap starts 0.5 s before the first frame
    if cfg.jitter_s > 0:
        base = base + np.clip(rng.normal(0, cfg.jitter_s, n), -0.4 / cfg.fps, 0.4 / cfg.fps)
    return base


def _dropout_windows(cfg: SynthConfig, rng: np.random.Generator) -> list[tuple[float, float]]:
    out = []
    for k in range(cfg.dropouts):  # spread over the session, one per slot
        slot = (cfg.seconds - cfg.dropout_s) / max(cfg.dropouts, 1)
        start = 0.5 + k * slot + rng.uniform(0.1, 0.9) * max(slot - cfg.dropout_s, 0.0)
        out.append((start, start + cfg.dropout_s))
    return out


def _truth_ok(t_exp: np.ndarray, mocap_t: np.ndarray, tracked: np.ndarray, published: np.ndarray, max_gap_s: float):
    """Which frames can be labelled, decided from the published MoCap samples (independent of sync.py)."""
    t_pub, tr_pub = mocap_t[published], tracked[published]
    ok = np.zeros(len(t_exp), bool)
    for i, t in enumerate(t_exp):
        at = np.flatnonzero(np.isclose(t_pub, t, atol=1e-10, rtol=0))
        if at.size:
            ok[i] = bool(tr_pub[at[0]])
            continue
        before, after = np.flatnonzero(t_pub < t), np.flatnonzero(t_pub > t)
        if before.size and after.size:
            a, b = before[-1], after[0]
            ok[i] = bool(tr_pub[a] and tr_pub[b] and t_pub[b] - t_pub[a] <= max_gap_s + 1e-12)
    return ok


def synthesize(out_dir: str | Path, cfg: SynthConfig = SynthConfig(), *, progress: Callable | None = None) -> Session:
    """Write a synthetic session to ``out_dir`` (created; must be empty or absent). Returns the Session.

    The steps, in the order their random draws are made: the session's description, the clocks (exposure
    times, MoCap dropouts, integer-ns stamps), the MoCap poses (with noise), the exact label at every
    exposure, then the recording, the truth files and session.toml, staged and moved into place."""
    cfg.validate()
    out = Path(out_dir)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise PointdataError("output folder exists and is not empty", path=out)
    rng = np.random.default_rng(cfg.seed)
    rig = Rig.from_seed(cfg.seed, camera_motion=cfg.camera_motion, scenes=cfg.scenes)
    raw = cfg.image_encoding in ("rgb8", "bgr8", "mono8")
    session = _session_of(cfg, rig, out, raw)
    clock = _clocks(cfg, rng)
    poses = _mocap_poses(cfg, rig, rng, clock.mocap_t)
    truth = _exposure_truth(cfg, rig, clock)

    tmp = Path(_fs.mkdtemp(prefix=".synth-", dir=out.parent if out.parent.exists() else None))
    try:
        _write_recording(tmp, session, cfg, rig, clock, poses, truth, raw, progress)
        (tmp / "session.toml").write_text(session_toml(session) + _synth_comment(cfg), encoding="utf-8")
        _truth_frame(cfg, clock, truth).to_parquet(tmp / "truth.parquet", index=False)
        out.mkdir(parents=True, exist_ok=True)
        for p in tmp.iterdir():
            shutil.move(str(p), out / p.name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return replace(session, directory=out.resolve())


def _session_of(cfg: SynthConfig, rig: Rig, out: Path, raw: bool) -> Session:
    """The session.toml of the synthetic recording: the rig's true calibration, cfg's sync values."""
    return Session(
        name=cfg.session or out.resolve().name,
        participant=cfg.participant,
        environment=cfg.environment,
        tags=tuple(cfg.tags),
        camera=cfg.camera,
        calibration=Calibration(
            fingertip_offset_m=tuple(rig.fingertip_offset_m),
            finger_axis=tuple(rig.finger_axis),
            optical_in_camera_body=RigidTransform(
                tuple(rig.optical_in_camera_body_t), tuple(rig.optical_in_camera_body_q)
            ),
        ),
        sync=SyncConfig(clock_offset_s=cfg.clock_offset_s, latency_s=cfg.latency_s, max_gap_s=cfg.max_gap_s),
        source=McapSourceConfig(
            path="recording.mcap",
            image_topic=IMAGE_TOPIC["raw" if raw else "compressed"],
            camera_pose_topic=CAMERA_TOPIC,
            finger_pose_topic=FINGER_TOPIC,
        ),
        directory=out.resolve(),
    )


@dataclass(frozen=True)
class _Clocks:
    """Integer-ns clocks of one synthetic session: MoCap samples, exposures and camera stamps."""

    mocap_t: np.ndarray          # MoCap sample times, s from the start
    mocap_ns: np.ndarray
    finger_tracked: np.ndarray   # the finger body is tracked at this MoCap sample
    finger_published: np.ndarray  # a message is sent (tracked, or NaN / zero pose while lost)
    t_exp: np.ndarray            # exposure times, s, exactly what the stamps imply
    exp_ns: np.ndarray
    stamp_ns: np.ndarray         # camera stamps: exposure + latency + clock offset, with drift


def _clocks(cfg: SynthConfig, rng: np.random.Generator) -> _Clocks:
    t_exp = _exposure_times(cfg, rng)
    n_mocap = int(np.floor((cfg.seconds + 1.0) * cfg.mocap_hz)) + 1
    mocap_t = np.arange(n_mocap) / cfg.mocap_hz
    windows = _dropout_windows(cfg, rng)
    finger_tracked = np.ones(n_mocap, bool)
    for a, b in windows:
        finger_tracked &= ~((mocap_t >= a) & (mocap_t <= b))
    finger_published = finger_tracked | (cfg.dropout_mode in ("nan", "zero"))
    mocap_ns = EPOCH_NS + np.round(mocap_t * 1e9).astype(np.int64)
    exp_ns = EPOCH_NS + np.round(t_exp * 1e9).astype(np.int64)
    stamp_ns = exp_ns + int(round((cfg.latency_s + cfg.clock_offset_s) * 1e9))
    stamp_ns = stamp_ns + np.round((exp_ns - exp_ns[0]) * (cfg.drift_ppm * 1e-6)).astype(np.int64)
    return _Clocks(mocap_t, mocap_ns, finger_tracked, finger_published, (exp_ns - EPOCH_NS) / 1e9, exp_ns, stamp_ns)


def _mocap_poses(cfg: SynthConfig, rig: Rig, rng: np.random.Generator, mocap_t: np.ndarray) -> dict[str, np.ndarray]:
    """The published MoCap samples of both bodies (position, quaternion), with cfg's noise."""
    cam_p, cam_r = rig.camera_body_in_world(mocap_t)
    fin_p, fin_r = rig.finger_body_in_world(mocap_t)
    if cfg.mocap_noise_mm > 0 or cfg.mocap_noise_deg > 0:
        n = len(mocap_t)
        s_p, s_r = cfg.mocap_noise_mm / 1000.0, np.radians(cfg.mocap_noise_deg)
        cam_p = cam_p + rng.normal(0, s_p, cam_p.shape)
        fin_p = fin_p + rng.normal(0, s_p, fin_p.shape)
        cam_r = Rotation.from_rotvec(rng.normal(0, s_r, (n, 3))) * cam_r
        fin_r = Rotation.from_rotvec(rng.normal(0, s_r, (n, 3))) * fin_r
    return {"cam_p": cam_p, "cam_q": cam_r.as_quat(), "fin_p": fin_p, "fin_q": fin_r.as_quat()}


def _exposure_truth(cfg: SynthConfig, rig: Rig, clock: _Clocks) -> dict:
    """The exact label at every exposure time (from the continuous rig, not the published samples)."""
    t_exp = clock.t_exp
    oic = Poses(rig.optical_in_camera_body_t[None], rig.optical_in_camera_body_q[None])
    tc_p, tc_r = rig.camera_body_in_world(t_exp)
    tf_p, tf_r = rig.finger_body_in_world(t_exp)
    label = label_from_poses(Poses(tc_p, tc_r.as_quat()), Poses(tf_p, tf_r.as_quat()), oic,
                             rig.fingertip_offset_m, rig.finger_axis)
    ok = _truth_ok(t_exp, clock.mocap_t, clock.finger_tracked, clock.finger_published, cfg.max_gap_s)
    uv, _ = cv2.projectPoints(to_optical(label.p).reshape(-1, 1, 3), np.zeros(3), np.zeros(3), cfg.camera.matrix,
                              np.array(cfg.camera.distortion))
    return {"label": label, "ok": ok, "uv": uv.reshape(-1, 2), "design": rig.design(t_exp),
            "person": rig.person(t_exp), "finger_p": tf_p}


def _write_recording(tmp: Path, session: Session, cfg: SynthConfig, rig: Rig, clock: _Clocks, poses: dict,
                     truth: dict, raw: bool, progress: Callable | None) -> None:
    """recording.mcap (poses and rendered frames merged by log time) and, with cfg.truth, truth/."""
    renderer = Renderer(cfg.camera, cfg.seed)
    t_exp = clock.t_exp
    opt_p, opt_r = rig.optical_in_world(t_exp)
    person, tf_p = truth["person"], truth["finger_p"]
    truth_w = _TruthWriter(tmp / "truth", session.name, cfg, rig) if cfg.truth else None
    look = {"gloves": bool(rig.scenes and rig.scenes.gloves), "short_sleeves": bool(rig.scenes and rig.scenes.short_sleeves)}
    with open(tmp / "recording.mcap", "wb") as f:
        w = Writer(f)
        pose_schema = w.register_msgdef("geometry_msgs/msg/PoseStamped", msgdefs.POSE_STAMPED)
        img_schema = (w.register_msgdef("sensor_msgs/msg/Image", msgdefs.IMAGE) if raw
                      else w.register_msgdef("sensor_msgs/msg/CompressedImage", msgdefs.COMPRESSED_IMAGE))
        # merge the two streams by log time (receive time): poses +2 ms, images +8 ms after stamp
        events = [(int(clock.mocap_ns[i]) + 2_000_000, 0, i) for i in range(len(clock.mocap_ns))]
        events += [(int(clock.stamp_ns[k]) + 8_000_000, 1, k) for k in range(len(t_exp))]
        events.sort()
        for log_ns, kind, i in events:
            if kind == 0:
                _write_mocap_sample(w, pose_schema, cfg, clock, poses, i, log_ns)
                continue
            pp = {k: v[i] for k, v in person.items()}
            if truth_w is not None:
                img, mask, depth = renderer.render(pp, opt_p[i], opt_r[i], tf_p[i], truth=True, **look)
                hp, hz = renderer._project(pp["head"], opt_p[i], opt_r[i])
                pp["_head_in_view"] = bool(hz[0] > 0 and 0 <= hp[0, 0] < cfg.camera.width
                                           and 0 <= hp[0, 1] < cfg.camera.height)
                truth_w.add(i, pp, mask, depth)
            else:
                img = renderer.render(pp, opt_p[i], opt_r[i], tf_p[i], **look)
            write_image(w, img_schema, session.source.image_topic, int(clock.stamp_ns[i]), img, cfg, log_ns)
            if progress:
                progress(1)
        w.finish()
    if truth_w is not None:
        truth_w.finish()


def _write_mocap_sample(w, pose_schema, cfg: SynthConfig, clock: _Clocks, poses: dict, i: int, log_ns: int) -> None:
    """One MoCap sample: the camera body always; the finger when published (NaN or zero pose when lost)."""
    t_ns = int(clock.mocap_ns[i])
    write_pose(w, pose_schema, CAMERA_TOPIC, "mocap", t_ns, poses["cam_p"][i], poses["cam_q"][i], log_ns)
    if clock.finger_published[i]:
        lost = not clock.finger_tracked[i]
        bad = 0.0 if cfg.dropout_mode == "zero" else np.nan  # (0,0,0,0): what bridges send
        write_pose(w, pose_schema, FINGER_TOPIC, "mocap", t_ns,
                   np.full(3, bad) if lost else poses["fin_p"][i], np.full(4, bad) if lost else poses["fin_q"][i],
                   log_ns)


def _truth_frame(cfg: SynthConfig, clock: _Clocks, truth: dict) -> pd.DataFrame:
    """truth.parquet: the exact label of every frame, and the scripted phases of a scenes session."""
    label, person, uv = truth["label"], truth["person"], truth["uv"]
    return pd.DataFrame({
        "frame_index": np.arange(len(clock.t_exp)),
        "t_ns": clock.stamp_ns,
        "exposure_t_ns": clock.exp_ns,
        "x_m": label.p[:, 0],
        "y_m": label.p[:, 1],
        "z_m": label.p[:, 2],
        "yaw_deg": label.yaw_deg,
        "pitch_deg": label.pitch_deg,
        "distance_m": label.distance_m,
        "label_ok": truth["ok"],
        "u_px": uv[:, 0],
        "v_px": uv[:, 1],
        "design_yaw_deg": truth["design"]["yaw"],
        "design_pitch_deg": truth["design"]["pitch"],
        **({"pointing": person["pointing"].astype(bool), "phase": person["phase"].astype(str),
            "posture": person["posture"].astype(str), "second_person": person["second"].astype(bool)}
           if cfg.scenes else {}),
    })


class _TruthWriter:
    """Streams the S / H / depth truth of each frame to OUT/truth/ (masks as RLE, so memory stays small)."""

    def __init__(self, folder: Path, session: str, cfg: SynthConfig, rig: Rig):
        self.folder, self.session, self.cfg = folder, session, cfg
        (folder / "depth").mkdir(parents=True)
        sc = rig.scenes
        self.look = {"gloves": bool(sc and sc.gloves), "short_sleeves": bool(sc and sc.short_sleeves)}
        self.images: list[dict] = []
        self.anns: list[dict] = []
        self.labels: list[tuple] = []

    def add(self, i: int, person: dict, mask: np.ndarray, depth: np.ndarray) -> None:
        from ..curation.masks.coco import mask_to_rle

        h, w = mask.shape
        iid = len(self.images) + 1
        self.images.append({"id": iid, "file_name": f"{self.session}/{i:06d}.jpg", "width": int(w), "height": int(h)})
        if mask.any():
            ys, xs = np.nonzero(mask)
            self.anns.append({"id": len(self.anns) + 1, "image_id": iid, "category_id": 1, "iscrowd": 0,
                              "segmentation": mask_to_rle(mask > 0),
                              "area": int((mask > 0).sum()),
                              "bbox": [int(xs.min()), int(ys.min()), int(xs.max() - xs.min() + 1), int(ys.max() - ys.min() + 1)]})
        mm = np.where(np.isfinite(depth) & (depth > 0), np.round(depth * 1000.0), 0).clip(0, 65535).astype(np.uint16)
        if not cv2.imwrite(str(self.folder / "depth" / f"{i:06d}.png"), mm):
            raise PointdataError("cannot write depth PNG", path=self.folder / "depth" / f"{i:06d}.png")
        scenes = "scale" in person
        pointing = bool(person["pointing"]) if scenes else True
        tags = []
        if scenes:
            if bool(person["second"]):
                tags.append("multi-user")
            if person["posture"] == "sit":
                tags.append("sitting")
            if bool(person["main_lifted"]) and bool(person["other_lifted"]):
                tags.append("dual-arm")
            if self.look["gloves"]:
                tags.append("gloves")
            # out-of-frame: the head is not in the image (only the arm is seen)
            if not bool(person.get("_head_in_view", True)):
                tags.append("out-of-frame")
        self.labels.append((f"{self.session}:{i:06d}", int(pointing), ";".join(tags),
                            str(person["phase"]) if scenes else "point", str(person["posture"]) if scenes else "stand"))

    def finish(self) -> None:
        import csv
        import json

        doc = {"info": {"description": "synthetic arm masks (pointdata synth): every lifted arm"}, "licenses": [],
               "images": self.images, "annotations": self.anns,
               "categories": [{"id": 1, "name": "arm", "supercategory": ""}]}
        (self.folder / "masks.json").write_text(json.dumps(doc) + "\n", encoding="utf-8")
        with open(self.folder / "labels.csv", "w", newline="", encoding="utf-8") as f:
            wr = csv.writer(f)
            wr.writerow(["sample_id", "pointing", "tags", "phase", "posture"])
            wr.writerows(self.labels)


def _synth_comment(cfg: SynthConfig) -> str:
    return (
        f"\n# written by `pointdata synth`: seed={cfg.seed} seconds={cfg.seconds} fps={cfg.fps} mocap_hz={cfg.mocap_hz}"
        f" jitter_s={cfg.jitter_s} mocap_noise_mm={cfg.mocap_noise_mm} mocap_noise_deg={cfg.mocap_noise_deg}"
        f" dropouts={cfg.dropouts}x{cfg.dropout_s}s ({cfg.dropout_mode}); truth in truth.parquet\n"
    )


def write_pose(w: Writer, schema, topic: str, frame_id: str, t_ns: int, p, q, log_ns: int) -> None:
    """One geometry_msgs/PoseStamped message (position ``p`` m, quaternion ``q`` x,y,z,w) on ``topic``."""
    w.write_message(topic, schema, {
        "header": msgdefs.header(t_ns, frame_id),
        "pose": {"position": {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])},
                 "orientation": {"x": float(q[0]), "y": float(q[1]), "z": float(q[2]), "w": float(q[3])}},
    }, log_time=log_ns, publish_time=log_ns)


def write_image(w: Writer, schema, topic: str, t_ns: int, bgr: np.ndarray, cfg: SynthConfig, log_ns: int) -> None:
    """One image message: sensor_msgs/CompressedImage (jpeg/png) or sensor_msgs/Image, as ``cfg.image_encoding``."""
    head = msgdefs.header(t_ns, "camera_optical")
    if cfg.image_encoding in ("jpeg", "png"):
        ext, params = (".jpg", [cv2.IMWRITE_JPEG_QUALITY, cfg.jpeg_quality]) if cfg.image_encoding == "jpeg" else (".png", [])
        ok, buf = cv2.imencode(ext, bgr, params)
        msg = {"header": head, "format": cfg.image_encoding, "data": buf.tobytes()}
    else:
        if cfg.image_encoding == "rgb8":
            arr = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        elif cfg.image_encoding == "mono8":
            arr = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
        else:
            arr = bgr
        ch = 1 if arr.ndim == 2 else 3
        msg = {"header": head, "height": arr.shape[0], "width": arr.shape[1], "encoding": cfg.image_encoding,
               "is_bigendian": 0, "step": arr.shape[1] * ch, "data": arr.tobytes()}
    w.write_message(topic, schema, msg, log_time=log_ns, publish_time=log_ns)
