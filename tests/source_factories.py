"""Write one synthetic session (pointdata synth: Rig + Renderer, exact truth) in every recording format.

``base_session`` synthesises a small MCAP session with ``truth.parquet``; the writers below
re-record its exact MoCap samples and frames as a Motive CSV + video, a C3D + video, a ROS 1 bag,
a ROS 2 TF MCAP and Foxglove MCAPs (protobuf and JSON), each with its own session.toml, so
ingest of any format can be checked against the same truth.
"""

from __future__ import annotations

import base64
import json
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
from scipy.spatial.transform import Rotation

from pointdata.session import (
    C3dSourceConfig,
    CameraIntrinsics,
    McapSourceConfig,
    MotiveSourceConfig,
    Rosbag1SourceConfig,
    Session,
    load_session,
    session_toml,
)
from pointdata.sources.mcap import McapRecording
from pointdata.synth import SynthConfig, synthesize
from pointdata.synth.session import EPOCH_NS

SMALL_CAMERA = CameraIntrinsics(320, 240, 305.0, 306.0, 159.25, 121.1, (0.0, 0.0, 0.0, 0.0, 0.0))


@dataclass
class Base:
    """A synthetic session's exact samples: MoCap at ``mocap_ns`` (NaN rows = untracked), frames."""

    dir: Path
    session: Session
    truth: pd.DataFrame
    mocap_ns: np.ndarray
    camera_p: np.ndarray
    camera_q: np.ndarray
    finger_p: np.ndarray
    finger_q: np.ndarray
    stamps_ns: np.ndarray
    frames: list[np.ndarray]  # BGR
    jpegs: list[bytes]


def base_session(root: Path, name: str = "base", **cfg) -> Base:
    cfg.setdefault("seconds", 1.5)
    cfg.setdefault("camera", SMALL_CAMERA)
    s = synthesize(root / name, SynthConfig(session=name, dropout_mode="nan", **cfg))
    rec = McapRecording(s.source_path, s.source)
    try:
        cam, fin = rec.pose_track("camera"), rec.pose_track("finger")
        assert np.array_equal(cam.t_ns, fin.t_ns)
        frames, jpegs, stamps = [], [], []
        for f in rec.frames():
            jpegs.append(bytes(f.data))
            frames.append(f.decode())
            stamps.append(f.t_ns)
    finally:
        rec.close()
    truth = pd.read_parquet(root / name / "truth.parquet")
    return Base(root / name, s, truth, cam.t_ns, cam.position_m, cam.rotation_xyzw, fin.position_m, fin.rotation_xyzw,
                np.array(stamps, np.int64), frames, jpegs)


def _write_session(out: Path, base: Base, source, **sync) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    s = replace(base.session, name=out.name, source=source, directory=out,
                sync=replace(base.session.sync, **sync))
    (out / "session.toml").write_text(session_toml(s), encoding="utf-8")
    load_session(out)  # the written session.toml must load back
    return out


def write_video(path: Path, frames: list[np.ndarray], fps: float) -> None:
    fourcc = "MJPG" if path.suffix == ".avi" else "mp4v"
    h, w = frames[0].shape[:2]
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), fps, (w, h))
    assert vw.isOpened(), f"OpenCV cannot write {path}"
    for f in frames:
        vw.write(f)
    vw.release()


def write_frame_times(path: Path, stamps_ns: np.ndarray) -> None:
    pd.DataFrame({"frame_index": np.arange(len(stamps_ns)), "t_ns": stamps_ns}).to_csv(path, index=False)


# ----------------------------------------------------------------------------------------------- Motive

Y_UP_TO_Z_UP = Rotation.from_euler("x", 90, degrees=True)


def motive_csv_text(bodies: dict[str, tuple[np.ndarray, np.ndarray]], n_frames: int, *, rate: float = 120.0,
                    units: str = "Millimeters", rotation: str = "Quaternion", version: str = "1.23",
                    error_m: float | None = 0.0004, markers: dict[str, np.ndarray] | None = None,
                    time_round_ms: bool = False) -> str:
    """A Motive CSV export as Motive writes it (1.23 labelled header rows; 1.21: no row labels).

    ``bodies``: name -> (positions (N, 3) metres, quaternions (N, 4) xyzw), NaN rows = untracked.
    """
    scale = {"Meters": 1.0, "Millimeters": 1000.0, "Centimeters": 100.0}.get(units, 1.0)
    markers = markers or {}
    meta = [("Format Version", version), ("Take Name", "synth take"), ("Take Notes", ""),
            ("Capture Frame Rate", f"{rate:.6f}"), ("Export Frame Rate", f"{rate:.6f}"),
            ("Capture Start Time", "2025-12-06 03.04.05.678 PM"), ("Capture Start Frame", "1234"),
            ("Total Frames in Take", str(n_frames)), ("Total Exported Frames", str(n_frames)),
            ("Rotation Type", rotation), ("Length Units", units), ("Coordinate Space", "Global")]
    types, names, ids, comps, axes = [], [], [], [], []
    cols: list[np.ndarray] = []
    euler = rotation != "Quaternion"
    for k, (name, (p, q)) in enumerate(bodies.items()):
        rid = f"{k + 1}"
        if euler:
            ok = np.isfinite(q).all(axis=1)
            ang = np.full((len(q), 3), np.nan)
            ang[ok] = Rotation.from_quat(q[ok]).as_euler(rotation.upper(), degrees=True)
            by_axis = np.empty_like(ang)
            for j, a in enumerate(rotation.upper()):
                by_axis[:, "XYZ".index(a)] = ang[:, j]
            rot_cols, rot_axes = [by_axis[:, j] for j in range(3)], "XYZ"
        else:
            rot_cols, rot_axes = [q[:, j] for j in range(4)], "XYZW"
        for a, c in zip(rot_axes, rot_cols):
            types.append("Rigid Body"), names.append(name), ids.append(rid), comps.append("Rotation"), axes.append(a)
            cols.append(c)
        for j, a in enumerate("XYZ"):
            types.append("Rigid Body"), names.append(name), ids.append(rid), comps.append("Position"), axes.append(a)
            cols.append(p[:, j] * scale)
        if error_m is not None:
            types.append("Rigid Body"), names.append(name), ids.append(rid)
            comps.append("Mean Marker Error" if version != "1.21" else "Error Per Marker"), axes.append("")
            cols.append(np.where(np.isfinite(p[:, 0]), error_m * scale, np.nan))
    for name, m in markers.items():
        for j, a in enumerate("XYZ"):
            types.append("Marker"), names.append(name), ids.append('"A1B2"'), comps.append("Position"), axes.append(a)
            cols.append(m[:, j] * scale)
    if version == "1.21":
        meta = [kv for kv in meta if kv[0] not in ("Take Notes", "Capture Start Frame")]
    lines = [",".join(f"{k},{v}" for k, v in meta), ""]
    lab = (lambda s: "," + s) if version != "1.21" else (lambda s: ",")  # noqa: E731
    lines += [lab("Type") + "," + ",".join(types), lab("Name") + "," + ",".join(names),
              lab("ID") + "," + ",".join(ids), "," + "," + ",".join(comps)]
    lines.append(("Frame,Time (Seconds)," if version != "1.21" else "Frame,Time,") + ",".join(axes))
    for i in range(n_frames):
        t = i / rate
        t_txt = f"{round(t, 3):.6f}" if time_round_ms else f"{t:.6f}"
        vals = ["" if not np.isfinite(c[i]) else f"{c[i]:.6f}" for c in cols]
        lines.append(f"{i},{t_txt}," + ",".join(vals))
    return "\n".join(lines) + "\n"


def write_motive(out: Path, base: Base, *, units: str = "Millimeters", rotation: str = "Quaternion",
                 up: str = "Y", version: str = "1.23", frame_times: bool = True, video: str = "camera.avi",
                 names: tuple[str, str] = ("CamRig", "Index Finger"), as_markers: bool = False) -> Path:
    """A motive session: take.csv (the base's MoCap samples, MoCap clock 0 at frame 0) + video.

    ``as_markers``: export the two bodies as labelled 4-marker clusters (``Name:Marker1..4``, the
    cluster of :data:`CLUSTER_M`) instead of rigid bodies, with the cluster geometry in session.toml.
    """
    out.mkdir(parents=True, exist_ok=True)
    cam_p, cam_q, fin_p, fin_q = base.camera_p, base.camera_q, base.finger_p, base.finger_q
    if up == "Z":  # the same motion in a Z-up world: labels must not change
        w = Y_UP_TO_Z_UP
        def tr(p, q):  # noqa: E306
            ok = np.isfinite(q).all(axis=1)
            q2 = np.full_like(q, np.nan)
            q2[ok] = (w * Rotation.from_quat(q[ok])).as_quat()
            return w.apply(np.nan_to_num(p)) + np.where(np.isfinite(p), 0, np.nan), q2
        cam_p, cam_q = tr(cam_p, cam_q)
        fin_p, fin_q = tr(fin_p, fin_q)
    rate = 1e9 / np.median(np.diff(base.mocap_ns))
    bodies = {names[0]: (cam_p, cam_q), names[1]: (fin_p, fin_q), "Spare": (cam_p + 1.0, cam_q)}
    markers: dict[str, np.ndarray] = {}
    if as_markers:
        for name in names:
            p, q = bodies.pop(name)
            ok = np.isfinite(q).all(axis=1)
            for k, m in enumerate(CLUSTER_M):
                w = np.full((len(p), 3), np.nan)
                w[ok] = Rotation.from_quat(q[ok]).apply(m) + p[ok]
                markers[f"{name.split()[0]}:Marker{k + 1}"] = w
    (out / "take.csv").write_text(motive_csv_text(bodies, len(base.mocap_ns), rate=round(rate, 6), units=units,
                                                  rotation=rotation, version=version, markers=markers),
                                  encoding="utf-8")
    write_video(out / video, base.frames, round(1e9 / np.median(np.diff(base.stamps_ns)), 6))
    mocap0 = int(base.mocap_ns[0])
    if frame_times:
        write_frame_times(out / "frames.csv", base.stamps_ns - mocap0)
        sync = {}
    else:  # container clock: 0 at the first frame; camera clock = MoCap clock + (stamp0 - mocap0)
        sync = {"clock_offset_s": -((int(base.stamps_ns[0]) - mocap0) / 1e9 - base.session.sync.latency_s
                                    - base.session.sync.clock_offset_s) - base.session.sync.latency_s}
    if as_markers:
        pos = tuple(tuple(float(v) for v in r) for r in CLUSTER_M)
        cam_m, fin_m = (tuple(f"{n.split()[0]}:Marker{k + 1}" for k in range(len(CLUSTER_M))) for n in names)
        src = MotiveSourceConfig(csv="take.csv", video=video, frame_times="frames.csv" if frame_times else None,
                                 camera_markers=cam_m, finger_markers=fin_m, camera_marker_positions_m=pos,
                                 finger_marker_positions_m=pos)
    else:
        src = MotiveSourceConfig(csv="take.csv", video=video, camera_body=names[0], finger_body=names[1],
                                 frame_times="frames.csv" if frame_times else None)
    return _write_session(out, base, src, **sync)


# ----------------------------------------------------------------------------------------------- C3D

CLUSTER_M = np.array([[0.0, 0.0, 0.0], [0.06, 0.0, 0.0], [0.0, 0.045, 0.0], [0.02, 0.01, 0.035]])


def write_c3d(out: Path, base: Base, *, units: str = "mm", give_positions: bool = True,
              drop_marker: int | None = 1) -> Path:
    """A c3d session: markers of two 4-marker clusters (poses exact), frame times CSV, video."""
    import ezc3d

    out.mkdir(parents=True, exist_ok=True)
    scale = {"mm": 1000.0, "m": 1.0}[units]
    pts, labels = [], []
    for body, (p, q) in {"cam": (base.camera_p, base.camera_q), "fing": (base.finger_p, base.finger_q)}.items():
        ok = np.isfinite(q).all(axis=1)
        for k, m in enumerate(CLUSTER_M):
            w = np.full((len(p), 3), np.nan)
            w[ok] = Rotation.from_quat(q[ok]).apply(m) + p[ok]
            if drop_marker is not None and k == drop_marker and body == "fing":
                w[5:9] = np.nan  # one marker occluded: the fit goes on with 3
            pts.append(w)
            labels.append(f"{body}:M{k + 1}")
    arr = np.ones((4, len(labels), len(base.mocap_ns)))
    arr[:3] = np.stack(pts, axis=0).transpose(2, 0, 1) * scale
    c = ezc3d.c3d()
    rate = round(1e9 / np.median(np.diff(base.mocap_ns)), 6)
    c["parameters"]["POINT"]["RATE"]["value"] = [rate]
    c["parameters"]["POINT"]["LABELS"]["value"] = tuple(labels)
    c.add_parameter("POINT", "UNITS", units)
    c["data"]["points"] = arr
    c.write(str(out / "take.c3d"))
    write_video(out / "camera.avi", base.frames, round(1e9 / np.median(np.diff(base.stamps_ns)), 6))
    write_frame_times(out / "frames.csv", base.stamps_ns - int(base.mocap_ns[0]))
    pos = tuple(tuple(float(v) for v in r) for r in CLUSTER_M) if give_positions else None
    src = C3dSourceConfig(c3d="take.c3d", video="camera.avi", frame_times="frames.csv",
                          camera_markers=tuple(f"cam:M{k + 1}" for k in range(4)),
                          finger_markers=tuple(f"fing:M{k + 1}" for k in range(4)),
                          camera_marker_positions_m=pos, finger_marker_positions_m=pos)
    return _write_session(out, base, src)


# ----------------------------------------------------------------------------------------------- ROS 1

TF_MSGDEF = "geometry_msgs/TransformStamped[] transforms\n"


def _ros_time(t_ns: int):
    return int(t_ns // 1_000_000_000), int(t_ns % 1_000_000_000)


def write_rosbag1(out: Path, base: Base, *, pose: str = "tf", raw: bool = False) -> Path:
    """A rosbag1 session: poses as ``pose`` = "tf" (one /tf with both bodies), "pose" (PoseStamped)
    or "transform" (TransformStamped); images CompressedImage (or raw Image)."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    ts.register(get_types_from_msg(TF_MSGDEF, "tf2_msgs/msg/TFMessage"))
    T = ts.types
    out.mkdir(parents=True, exist_ok=True)
    path = out / "recording.bag"

    def header(t_ns: int, frame: str, seq: int = 0):
        return T["std_msgs/msg/Header"](seq=seq, stamp=T["builtin_interfaces/msg/Time"](*_ros_time(t_ns)),
                                        frame_id=frame)

    def tfs(t_ns, child, p, q):
        return T["geometry_msgs/msg/TransformStamped"](
            header=header(t_ns, "/world"), child_frame_id=child,
            transform=T["geometry_msgs/msg/Transform"](translation=T["geometry_msgs/msg/Vector3"](*p),
                                                       rotation=T["geometry_msgs/msg/Quaternion"](*q)))

    with Writer(path) as w:
        if pose == "tf":
            c_tf = w.add_connection("/tf", "tf2_msgs/msg/TFMessage", typestore=ts)
        else:
            mtype = "geometry_msgs/msg/PoseStamped" if pose == "pose" else "geometry_msgs/msg/TransformStamped"
            c_cam = w.add_connection("/mocap/camera", mtype, typestore=ts)
            c_fin = w.add_connection("/mocap/finger", mtype, typestore=ts)
        img_type = "sensor_msgs/msg/Image" if raw else "sensor_msgs/msg/CompressedImage"
        c_img = w.add_connection("/camera/image", img_type, typestore=ts)
        events = [(int(t) + 2_000_000, 0, i) for i, t in enumerate(base.mocap_ns)]
        events += [(int(t) + 8_000_000, 1, k) for k, t in enumerate(base.stamps_ns)]
        for log_ns, kind, i in sorted(events):
            if kind == 0:
                t = int(base.mocap_ns[i])
                cam = (base.camera_p[i], base.camera_q[i])
                fin = (base.finger_p[i], base.finger_q[i])
                if pose == "tf":
                    msg = T["tf2_msgs/msg/TFMessage"](transforms=[tfs(t, "cam_rig", *cam), tfs(t, "finger", *fin)])
                    w.write(c_tf, log_ns, ts.serialize_ros1(msg, "tf2_msgs/msg/TFMessage"))
                    continue
                for conn, (p, q), child in ((c_cam, cam, "cam_rig"), (c_fin, fin, "finger")):
                    if pose == "pose":
                        msg = T["geometry_msgs/msg/PoseStamped"](
                            header=header(t, "world"), pose=T["geometry_msgs/msg/Pose"](
                                position=T["geometry_msgs/msg/Point"](*p),
                                orientation=T["geometry_msgs/msg/Quaternion"](*q)))
                    else:
                        msg = tfs(t, child, p, q)
                    w.write(conn, log_ns, ts.serialize_ros1(msg, msg.__msgtype__))
            else:
                t = int(base.stamps_ns[i])
                if raw:
                    img = base.frames[i]
                    msg = T["sensor_msgs/msg/Image"](header=header(t, "camera", i), height=img.shape[0],
                                                     width=img.shape[1], encoding="bgr8", is_bigendian=0,
                                                     step=img.shape[1] * 3, data=img.reshape(-1))
                else:
                    msg = T["sensor_msgs/msg/CompressedImage"](header=header(t, "camera", i), format="jpeg",
                                                               data=np.frombuffer(base.jpegs[i], np.uint8))
                w.write(c_img, log_ns, ts.serialize_ros1(msg, img_type))
    tf_keys = {}
    if pose == "tf":
        tf_keys = dict(camera_parent_frame="world", camera_child_frame="cam_rig", finger_parent_frame="world",
                       finger_child_frame="finger")
    topics = ("/tf", "/tf") if pose == "tf" else ("/mocap/camera", "/mocap/finger")
    src = Rosbag1SourceConfig(path="recording.bag", image_topic="/camera/image", camera_pose_topic=topics[0],
                              finger_pose_topic=topics[1], **tf_keys)
    return _write_session(out, base, src)


# ----------------------------------------------------------------------------------------------- MCAP

ROS2_TF_MSGDEF = (
    "geometry_msgs/TransformStamped[] transforms\n"
    "================================================================================\n"
    "MSG: geometry_msgs/TransformStamped\nstd_msgs/Header header\nstring child_frame_id\n"
    "geometry_msgs/Transform transform\n"
    "================================================================================\n"
    "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
    "================================================================================\n"
    "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
    "================================================================================\n"
    "MSG: geometry_msgs/Transform\nVector3 translation\nQuaternion rotation\n"
    "================================================================================\n"
    "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n"
    "================================================================================\n"
    "MSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"
)


def _xyz(p):
    return {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])}


def _xyzw(q):
    return {"x": float(q[0]), "y": float(q[1]), "z": float(q[2]), "w": float(q[3])}


def _events(base: Base):
    ev = [(int(t) + 2_000_000, 0, i) for i, t in enumerate(base.mocap_ns)]
    ev += [(int(t) + 8_000_000, 1, k) for k, t in enumerate(base.stamps_ns)]
    return sorted(ev)


def write_ros2_tf_mcap(out: Path, base: Base, *, stamp_shift_ns: int = 0) -> Path:
    """A ROS 2 MCAP with /tf (TFMessage, both bodies plus an unrelated transform) and CompressedImage.

    ``stamp_shift_ns``: header stamps = true stamps - shift (like sim time); log_time stays true.
    """
    from mcap_ros2.writer import Writer

    from pointdata.synth import msgdefs

    out.mkdir(parents=True, exist_ok=True)
    with open(out / "recording.mcap", "wb") as f:
        w = Writer(f)
        s_tf = w.register_msgdef("tf2_msgs/msg/TFMessage", ROS2_TF_MSGDEF)
        s_img = w.register_msgdef("sensor_msgs/msg/CompressedImage", msgdefs.COMPRESSED_IMAGE)
        for log_ns, kind, i in _events(base):
            if kind == 0:
                t = int(base.mocap_ns[i]) - stamp_shift_ns
                tfs = [{"header": msgdefs.header(t, parent), "child_frame_id": child,
                        "transform": {"translation": _xyz(p), "rotation": _xyzw(q)}}
                       for parent, child, p, q in (("mocap", "cam_rig", base.camera_p[i], base.camera_q[i]),
                                                   ("mocap", "finger", base.finger_p[i], base.finger_q[i]),
                                                   ("cam_rig", "lens", (0.0, 0.0, 0.01), (0.0, 0.0, 0.0, 1.0)))]
                w.write_message("/tf", s_tf, {"transforms": tfs}, log_time=log_ns, publish_time=log_ns)
            else:
                t = int(base.stamps_ns[i]) - stamp_shift_ns
                w.write_message("/camera/image/compressed", s_img,
                                {"header": msgdefs.header(t, "camera"), "format": "jpeg", "data": base.jpegs[i]},
                                log_time=log_ns, publish_time=log_ns)
        w.finish()
    src = McapSourceConfig(path="recording.mcap", image_topic="/camera/image/compressed", camera_pose_topic="/tf",
                           finger_pose_topic="/tf", camera_parent_frame="mocap", camera_child_frame="cam_rig",
                           finger_parent_frame="mocap", finger_child_frame="finger")
    return _write_session(out, base, src)


def write_foxglove_mcap(out: Path, base: Base, *, encoding: str = "protobuf", pose: str = "FrameTransform",
                        image: str = "CompressedImage") -> Path:
    """An MCAP with Foxglove schemas: poses as foxglove.FrameTransform (one /tf topic, both bodies) or
    foxglove.PoseInFrame (a topic per body); images foxglove.CompressedImage or foxglove.RawImage (bgr8).
    ``encoding``: "protobuf" (the foxglove-schemas-protobuf classes) or "json"."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / "recording.mcap"

    def ts(t_ns):
        return {"sec": int(t_ns // 1_000_000_000), "nsec": int(t_ns % 1_000_000_000)}

    def pose_msgs(i):
        t = int(base.mocap_ns[i])
        bodies = (("cam_rig", "/mocap/camera", base.camera_p[i], base.camera_q[i]),
                  ("finger", "/mocap/finger", base.finger_p[i], base.finger_q[i]))
        for child, topic, p, q in bodies:
            if not np.isfinite(p).all():  # untracked: nothing published (and JSON has no NaN)
                continue
            if pose == "FrameTransform":
                yield "/tf", {"timestamp": ts(t), "parent_frame_id": "world", "child_frame_id": child,
                              "translation": _xyz(p), "rotation": _xyzw(q)}
            else:
                yield topic, {"timestamp": ts(t), "frame_id": "world",
                              "pose": {"position": _xyz(p), "orientation": _xyzw(q)}}

    def image_msg(k):
        t = int(base.stamps_ns[k])
        if image == "CompressedImage":
            return {"timestamp": ts(t), "frame_id": "camera", "data": base.jpegs[k], "format": "jpeg"}
        img = base.frames[k]
        return {"timestamp": ts(t), "frame_id": "camera", "width": img.shape[1], "height": img.shape[0],
                "encoding": "bgr8", "step": img.shape[1] * 3, "data": img.tobytes()}

    if encoding == "protobuf":
        from google.protobuf import json_format
        from mcap_protobuf.writer import Writer

        import foxglove_schemas_protobuf as fx  # noqa: F401
        from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
        from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
        from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
        from foxglove_schemas_protobuf.RawImage_pb2 import RawImage

        cls = {"FrameTransform": FrameTransform, "PoseInFrame": PoseInFrame, "CompressedImage": CompressedImage,
               "RawImage": RawImage}

        def pb(kind, d):
            d = dict(d)
            t = d.pop("timestamp")
            data = d.pop("data", None)
            m = json_format.ParseDict(d, cls[kind]())
            m.timestamp.seconds, m.timestamp.nanos = t["sec"], t["nsec"]
            if data is not None:
                m.data = data
            return m

        with open(path, "wb") as f:
            w = Writer(f)
            for log_ns, kind, i in _events(base):
                if kind == 0:
                    for topic, d in pose_msgs(i):
                        w.write_message(topic, pb(pose, d), log_time=log_ns, publish_time=log_ns)
                else:
                    w.write_message("/camera/image", pb(image, image_msg(i)), log_time=log_ns, publish_time=log_ns)
            w.finish()
    else:
        from mcap.writer import Writer

        with open(path, "wb") as f:
            w = Writer(f)
            w.start(profile="", library="pointdata tests")
            chans = {}

            def channel(topic, kind):
                if topic not in chans:
                    sid = w.register_schema(name=f"foxglove.{kind}", encoding="jsonschema",
                                            data=json.dumps(FOXGLOVE_JSONSCHEMA[kind]).encode())
                    chans[topic] = w.register_channel(topic=topic, message_encoding="json", schema_id=sid)
                return chans[topic]

            def enc(d):
                d = dict(d)
                if "data" in d:
                    d["data"] = base64.b64encode(d["data"]).decode()
                return json.dumps(d).encode()

            for log_ns, kind, i in _events(base):
                if kind == 0:
                    for topic, d in pose_msgs(i):
                        w.add_message(channel(topic, pose), log_time=log_ns, data=enc(d), publish_time=log_ns)
                else:
                    w.add_message(channel("/camera/image", image), log_time=log_ns, data=enc(image_msg(i)),
                                  publish_time=log_ns)
            w.finish()
    if pose == "FrameTransform":
        src = McapSourceConfig(path="recording.mcap", image_topic="/camera/image", camera_pose_topic="/tf",
                               finger_pose_topic="/tf", camera_parent_frame="world", camera_child_frame="cam_rig",
                               finger_parent_frame="world", finger_child_frame="finger")
    else:
        src = McapSourceConfig(path="recording.mcap", image_topic="/camera/image", camera_pose_topic="/mocap/camera",
                               finger_pose_topic="/mocap/finger")
    return _write_session(out, base, src)


# The fields of Foxglove's JSON schemas that these messages use (foxglove/schemas, jsonschema).
_TIME = {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}}
_VEC = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
_QUAT = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}
FOXGLOVE_JSONSCHEMA = {
    "FrameTransform": {"title": "foxglove.FrameTransform", "type": "object", "properties": {
        "timestamp": _TIME, "parent_frame_id": {"type": "string"}, "child_frame_id": {"type": "string"},
        "translation": _VEC, "rotation": _QUAT}},
    "PoseInFrame": {"title": "foxglove.PoseInFrame", "type": "object", "properties": {
        "timestamp": _TIME, "frame_id": {"type": "string"},
        "pose": {"type": "object", "properties": {"position": _VEC, "orientation": _QUAT}}}},
    "CompressedImage": {"title": "foxglove.CompressedImage", "type": "object", "properties": {
        "timestamp": _TIME, "frame_id": {"type": "string"},
        "data": {"type": "string", "contentEncoding": "base64"}, "format": {"type": "string"}}},
    "RawImage": {"title": "foxglove.RawImage", "type": "object", "properties": {
        "timestamp": _TIME, "frame_id": {"type": "string"}, "width": {"type": "integer"},
        "height": {"type": "integer"}, "encoding": {"type": "string"}, "step": {"type": "integer"},
        "data": {"type": "string", "contentEncoding": "base64"}}},
}


# ----------------------------------------------------------------------------------------------- checks

def compare_to_truth(dataset: Path, base: Base, session: str) -> dict[str, float]:
    """Max label errors of one ingested session against the base's truth, on frames labelled in both."""
    from pointdata.dataset.reader import read_samples

    df = read_samples(dataset)
    df = df[df["session"] == session].sort_values("frame_index").reset_index(drop=True)
    tr = base.truth.set_index("frame_index").loc[df["frame_index"]].reset_index()
    both = df["label_ok"].to_numpy(bool) & tr["label_ok"].to_numpy(bool)
    pos = np.abs(df.loc[both, ["x_m", "y_m", "z_m"]].to_numpy(float) - tr.loc[both, ["x_m", "y_m", "z_m"]].to_numpy())
    dyaw = (df.loc[both, "yaw_deg"].to_numpy(float) - tr.loc[both, "yaw_deg"].to_numpy() + 180) % 360 - 180
    dpitch = df.loc[both, "pitch_deg"].to_numpy(float) - tr.loc[both, "pitch_deg"].to_numpy()
    return {
        "frames": len(df), "both_ok": int(both.sum()), "truth_ok": int(tr["label_ok"].sum()),
        "ok": int(df["label_ok"].sum()), "pos_mm": float(pos.max() * 1000) if both.any() else np.nan,
        "yaw_deg": float(np.abs(dyaw).max()) if both.any() else np.nan,
        "pitch_deg": float(np.abs(dpitch).max()) if both.any() else np.nan,
        "agree": float((df["label_ok"].to_numpy(bool) == tr["label_ok"].to_numpy(bool)).mean()),
    }
