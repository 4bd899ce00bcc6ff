"""The MoCap world in the Rerun scene: the camera's pose and the rigid bodies, shared by the view of a raw
recording (:mod:`.recording`) and the ``--world-up`` view of a dataset session (:mod:`.dataset`)."""

from __future__ import annotations

import numpy as np
import rerun as rr

from ..errors import PointdataError
from ..geometry import R_OPTICAL_TO_CAMERA, Poses, optical_in_world
from ..session import Session
from ..sources import PoseTrack
from ..sync import interpolate
from .scene import FRAME, MOCAP, MOCAP_TIME, TIME, Scene

WORLD_UP = {"y": "y_up", "z": "z_up"}  # --world-up: the MoCap world's up axis -> the Rerun view coordinates


def check_world_up(world_up: str) -> None:
    if world_up not in WORLD_UP:
        raise PointdataError(f"--world-up must be one of {', '.join(WORLD_UP)}, got {world_up!r}")


def camera_in_world(session: Session, camera: PoseTrack, exposure_ns: np.ndarray) -> np.ndarray:
    """(N, 4, 4) pose of O_c in the world at the exposure times (NaN where the camera body has no pose).

    T_optical_in_world = T_camera_body_in_world(t) @ optical_in_camera_body; O_c shares the optical
    origin, rotated: T_camera_in_world = T_optical_in_world @ [R^T | 0] with p_camera = R p_optical.
    """
    iv = interpolate(camera, exposure_ns, session.sync.max_gap_s)
    n = len(exposure_ns)
    T = np.full((n, 4, 4), np.nan)
    ok = iv.ok
    if ok.any():
        ow = optical_in_world(Poses(iv.poses.t[ok], iv.poses.q[ok]), session.calibration.optical_in_camera_body)
        T[ok] = np.eye(4)
        T[ok, :3, :3] = ow.rotation.as_matrix() @ R_OPTICAL_TO_CAMERA.T
        T[ok, :3, 3] = ow.t
    return T


def log_bodies(scene: Scene, tracks: dict[str, PoseTrack], stamps_ns: np.ndarray, exposure_ns: np.ndarray,
                frame_index: np.ndarray) -> None:
    """Each rigid body's pose at every MoCap sample, in the world frame.

    Timelines: ``mocap_time`` (MoCap clock); ``camera_time`` = t + latency + clock offset, the camera
    stamp of a frame exposed at t, so the bodies line up with the images; ``frame``: the first logged
    frame exposed at or after t.
    """
    # the stamp - exposure shift the labels used (latency + clock offset; median, in case of a drift)
    shift = int(np.median(np.asarray(stamps_ns, np.int64) - np.asarray(exposure_ns, np.int64)))
    order = np.argsort(exposure_ns, kind="stable")
    exp_sorted, fi_sorted = exposure_ns[order], frame_index[order]
    for name, track in tracks.items():
        ent = f"{MOCAP}/{name}"
        scene.rec.log(ent, rr.TransformAxes3D(0.1), static=True)
        v = track.valid
        t = track.t_ns[v]
        if not len(t):
            continue
        pos = np.searchsorted(exp_sorted, t, side="left")
        inside = pos < len(exp_sorted)
        t, p, q = t[inside], track.position_m[v][inside], track.rotation_xyzw[v][inside]
        idx = [
            rr.TimeColumn(MOCAP_TIME, timestamp=t.astype("datetime64[ns]")),
            rr.TimeColumn(TIME, timestamp=(t + shift).astype("datetime64[ns]")),
            rr.TimeColumn(FRAME, sequence=fi_sorted[pos[inside]]),
        ]
        scene.rec.send_columns(ent, indexes=idx, columns=rr.Transform3D.columns(translation=p, quaternion=q))
        if len(t) >= 2:
            speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / (np.diff(t) / 1e9)
            scene.log_series(f"plot/speed/{name}_m_s", None, t[1:] + shift, speed)
