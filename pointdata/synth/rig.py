"""The synthetic rig: a person pointing in front of a (slightly moving) camera, tracked by MoCap.

Everything is a smooth function of time, so the exact label at any exposure time is known.
World frame: Y-up (Motive's default), to show that labels never depend on the world frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..geometry import R_OPTICAL_TO_CAMERA, direction_from_yaw_pitch

ARM_LENGTH_M = 0.62  # shoulder to fingertip
FINGER_LENGTH_M = 0.085


@dataclass(frozen=True)
class Rig:
    """The constants of one synthetic session (drawn from a seed)."""

    optical_in_camera_body_t: np.ndarray  # (3,)
    optical_in_camera_body_q: np.ndarray  # (4,) xyzw
    fingertip_offset_m: np.ndarray  # (3,) finger body frame
    finger_axis: np.ndarray  # (3,) unit, finger body frame
    body_from_canonical: Rotation  # R0^-1: canonical finger frame (x = pointing) -> body frame
    camera_motion: float  # 0 = static camera
    phases: np.ndarray  # random phases of the motion sinusoids
    distance_m: tuple[float, float]  # range of the person's distance
    yaw_amp_deg: float
    yaw_rate_hz: float  # yaw oscillation frequency
    side: float  # +1: the arm on the camera's left (person's right), -1: the other

    @staticmethod
    def from_seed(seed: int, *, camera_motion: float = 1.0, yaw_amp_deg: float = 95.0, yaw_rate_hz: float = 0.18,
                  distance_m: tuple[float, float] = (1.2, 3.6)) -> Rig:
        rng = np.random.default_rng(seed)
        r0 = Rotation.random(random_state=rng)  # canonical -> body mounting, arbitrary
        axis = r0.apply([1.0, 0.0, 0.0])
        offset = r0.apply([0.035, 0.0, 0.0]) + rng.normal(0, 0.006, 3)
        return Rig(
            optical_in_camera_body_t=rng.normal(0, 0.03, 3),
            optical_in_camera_body_q=Rotation.random(random_state=rng).as_quat(),
            fingertip_offset_m=offset,
            finger_axis=axis / np.linalg.norm(axis),
            body_from_canonical=r0,
            camera_motion=camera_motion,
            phases=rng.uniform(0, 2 * np.pi, 12),
            distance_m=distance_m,
            yaw_amp_deg=yaw_amp_deg,
            yaw_rate_hz=yaw_rate_hz,
            side=float(rng.choice([-1.0, 1.0])),
        )

    # ---- the optical frame in the world --------------------------------------------------------
    def optical_in_world(self, t: np.ndarray) -> tuple[np.ndarray, Rotation]:
        """Pose of the camera's optical frame at times t (s): a robot-mounted camera that sways."""
        ph, k = self.phases, self.camera_motion
        # nominal: at (0, 1.2, 0), looking along world +X, tilted 5 deg down; world Y up.
        # optical axes in world: z (forward) = +X, x (right) = -Z... (right-handed: x = y_opt cross z_opt)
        base = Rotation.from_matrix(np.array([[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]]).T)
        base = base * Rotation.from_euler("x", -5.0, degrees=True)  # tilt the optical axis down 5 deg
        sway = Rotation.from_euler(
            "xyz",
            np.column_stack([
                2.0 * k * np.sin(2 * np.pi * 0.21 * t + ph[0]),
                3.0 * k * np.sin(2 * np.pi * 0.13 * t + ph[1]),
                1.5 * k * np.sin(2 * np.pi * 0.17 * t + ph[2]),
            ]),
            degrees=True,
        )
        pos = np.column_stack([
            0.03 * k * np.sin(2 * np.pi * 0.11 * t + ph[3]),
            1.2 + 0.02 * k * np.sin(2 * np.pi * 0.23 * t + ph[4]),
            0.04 * k * np.sin(2 * np.pi * 0.07 * t + ph[5]),
        ])
        return pos, base * sway

    def camera_body_in_world(self, t: np.ndarray) -> tuple[np.ndarray, Rotation]:
        """T_camera_body_in_world = T_optical_in_world @ inverse(optical_in_camera_body)."""
        p_ow, r_ow = self.optical_in_world(t)
        r_oc = Rotation.from_quat(self.optical_in_camera_body_q)
        r_cw = r_ow * r_oc.inv()
        return p_ow - r_cw.apply(self.optical_in_camera_body_t), r_cw

    # ---- the person -----------------------------------------------------------------------------
    def design(self, t: np.ndarray) -> dict[str, np.ndarray]:
        """Designed motion, in the *nominal* camera frame (x fwd, y left, z up) at t=0."""
        ph = self.phases
        lo, hi = self.distance_m
        dist = lo + (hi - lo) * 0.5 * (1 + np.sin(2 * np.pi * 0.045 * t + ph[6]))
        lateral = 0.45 * np.sin(2 * np.pi * 0.06 * t + ph[7])
        yaw = self.yaw_amp_deg * np.sin(2 * np.pi * self.yaw_rate_hz * t + ph[8]) * (
            0.8 + 0.2 * np.sin(2 * np.pi * 0.05 * t + ph[11]))
        pitch = 22.0 + 22.0 * np.sin(2 * np.pi * 0.23 * t + ph[9])
        roll = 25.0 * np.sin(2 * np.pi * 0.31 * t + ph[10])
        side = np.full_like(t, self.side)  # one pointing arm per session: motion stays continuous
        return {"distance": dist, "lateral": lateral, "yaw": yaw, "pitch": pitch, "roll": roll, "side": side}

    def nominal_camera_in_world(self) -> tuple[np.ndarray, Rotation]:
        p, r = self.optical_in_world(np.zeros(1))
        r_cam = r[0] * Rotation.from_matrix(R_OPTICAL_TO_CAMERA.T)  # camera frame -> world
        return p[0], r_cam

    def person(self, t: np.ndarray) -> dict[str, np.ndarray]:
        """World positions of the body parts and the finger direction at times t."""
        d = self.design(t)
        p0, r_cam = self.nominal_camera_in_world()
        n = len(t)
        # torso centre in nominal camera coordinates: in front, at chest height (camera at 1.2 m)
        chest = np.column_stack([d["distance"], d["lateral"], np.full(n, 0.15)])
        shoulder = chest + np.column_stack([np.zeros(n), 0.19 * d["side"], np.full(n, 0.18)])
        u_cam = direction_from_yaw_pitch(d["yaw"], d["pitch"])
        tip = shoulder + ARM_LENGTH_M * u_cam
        w = lambda v: p0 + r_cam.apply(v)  # noqa: E731
        u_world = r_cam.apply(u_cam)
        other = chest + np.column_stack([np.zeros(n), -0.19 * d["side"], np.full(n, 0.18)])
        return {
            "chest": w(chest),
            "head": w(chest + np.array([0.0, 0.0, 0.45])),
            "hip": w(chest + np.array([0.0, 0.0, -0.35])),
            "shoulder": w(shoulder),
            "other_shoulder": w(other),
            "other_hand": w(other + np.array([0.0, 0.0, -0.62])),
            "tip": w(tip),
            "u": u_world,
            "roll": d["roll"],
        }

    def finger_body_in_world(self, t: np.ndarray) -> tuple[np.ndarray, Rotation]:
        """Finger body pose such that R_f @ finger_axis = u and origin + R_f @ offset = fingertip."""
        pp = self.person(t)
        u = pp["u"]
        up = np.array([0.0, 1.0, 0.0])
        y = np.cross(up, u)
        y /= np.linalg.norm(y, axis=1, keepdims=True)
        z = np.cross(u, y)
        canon = Rotation.from_matrix(np.stack([u, y, z], axis=2)) * Rotation.from_euler(
            "x", pp["roll"][:, None], degrees=True)
        r_f = canon * self.body_from_canonical.inv()
        origin = pp["tip"] - r_f.apply(self.fingertip_offset_m)
        return origin, r_f
