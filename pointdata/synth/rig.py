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
    scenes: Scenes | None = None  # scripted phases (pointing, lifted not pointing, arm down, postures, 2nd person)

    @staticmethod
    def from_seed(seed: int, *, camera_motion: float = 1.0, yaw_amp_deg: float = 95.0, yaw_rate_hz: float = 0.18,
                  distance_m: tuple[float, float] = (1.2, 3.6), scenes: bool = False) -> Rig:
        if scenes:
            yaw_amp_deg, distance_m = 122.0, (0.6, 4.8)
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
            scenes=Scenes.from_seed(seed) if scenes else None,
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
        if self.scenes is not None:  # wander over the whole image width at every distance
            lateral = (0.1 + 0.3 * dist) * np.sin(2 * np.pi * 0.06 * t + ph[7])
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
        t = np.asarray(t, dtype=float)
        d = self.design(t)
        p0, r_cam = self.nominal_camera_in_world()
        n = len(t)
        sc = self.scenes.at(t, d, self.side) if self.scenes is not None else None
        # torso centre in nominal camera coordinates: in front, at chest height (camera at 1.2 m)
        chest = np.column_stack([d["distance"], d["lateral"], np.full(n, 0.15)])
        scale = 1.0
        if sc is not None:
            scale = self.scenes.scale
            chest[:, 2] += sc["chest_dz"]
        shoulder = chest + np.column_stack([np.zeros(n), 0.19 * scale * d["side"], np.full(n, 0.18 * scale)])
        u_cam = direction_from_yaw_pitch(d["yaw"], d["pitch"]) if sc is None else sc["u"]
        tip = shoulder + ARM_LENGTH_M * scale * u_cam
        w = lambda v: p0 + r_cam.apply(v)  # noqa: E731
        u_world = r_cam.apply(u_cam)
        other = chest + np.column_stack([np.zeros(n), -0.19 * scale * d["side"], np.full(n, 0.18 * scale)])
        if sc is not None:
            hip = chest + np.array([0.0, 0.0, -0.35 * scale])
            out = {
                "chest": w(chest), "head": w(chest + np.array([0.0, 0.0, 0.45 * scale])), "hip": w(hip),
                "shoulder": w(shoulder), "other_shoulder": w(other),
                "other_hand": w(other + ARM_LENGTH_M * scale * sc["u_other"]), "tip": w(tip), "u": u_world,
                "roll": d["roll"], "scale": np.full(n, scale),
                "knee_l": w(hip + sc["knee"] * scale + np.array([0.0, 0.1, 0.0])),
                "knee_r": w(hip + sc["knee"] * scale + np.array([0.0, -0.1, 0.0])),
                "foot_l": w(hip + sc["foot_l"] * scale + np.array([0.0, 0.1, 0.0])),
                "foot_r": w(hip + sc["foot_r"] * scale + np.array([0.0, -0.1, 0.0])),
                "main_lifted": sc["main_lifted"], "other_lifted": sc["other_lifted"], "pointing": sc["pointing"],
                "phase": sc["phase"], "posture": sc["posture"], "holding": sc["holding"], "second": sc["second"],
            }
            c2 = sc["second_chest"]
            for k, v in second_person(c2).items():
                out[f"p2_{k}"] = w(v)
            return out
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


# ---- scripted scenes (synth --scenes) ------------------------------------------------------------
PHASES = ("point", "point-dual", "wave", "hold", "both-up", "down")
PHASE_P = (0.36, 0.12, 0.14, 0.12, 0.1, 0.16)
POSTURES = ("stand", "walk", "sit", "crouch")
POSTURE_P = (0.45, 0.2, 0.2, 0.15)
POINTING_PHASES = ("point", "point-dual")
LIFTED_MAX_PITCH_DEG = 55.0  # an arm pitched down less than this (from horizontal) counts as lifted (in S)
BLEND_S = 1.0


def _smooth(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


@dataclass(frozen=True)
class Scenes:
    """A script of segments (1.2-2.6 s): phase of the pointing arm, posture, and whether a second person
    stands in the scene. Transitions blend over 1 s so the MoCap motion stays smooth."""

    starts: np.ndarray
    phase: np.ndarray  # index into PHASES
    posture: np.ndarray  # index into POSTURES
    second: np.ndarray  # bool
    second_pos: np.ndarray  # (n, 2): distance, lateral of the second person
    scale: float  # body size
    gloves: bool
    short_sleeves: bool

    @staticmethod
    def from_seed(seed: int, horizon_s: float = 900.0) -> Scenes:
        rng = np.random.default_rng([seed, 104729])
        durs = rng.uniform(1.2, 2.6, int(horizon_s / 1.2) + 2)
        starts = np.concatenate([[-1e9], np.cumsum(durs)[:-1]])
        n = len(starts)
        d2 = rng.uniform(1.0, 5.0, n)
        return Scenes(
            starts=starts, phase=rng.choice(len(PHASES), n, p=PHASE_P), posture=rng.choice(len(POSTURES), n, p=POSTURE_P),
            second=rng.uniform(size=n) < 0.25, second_pos=np.column_stack([d2, rng.uniform(-1, 1, n) * (0.15 + 0.35 * d2)]),
            scale=float(rng.uniform(0.85, 1.12)), gloves=bool(rng.uniform() < 0.2),
            short_sleeves=bool(rng.uniform() < 0.4))

    def _arm(self, kind: np.ndarray, t: np.ndarray, d: dict[str, np.ndarray], side: float) -> np.ndarray:
        """Direction of the main arm for phase indices ``kind`` at times t (nominal camera frame)."""
        yaw = np.array(d["yaw"], dtype=float)
        pitch = np.array(d["pitch"], dtype=float)
        wave = np.sin(2 * np.pi * 0.8 * t)
        for k, (y, p) in {
            "wave": (25.0 * side + 0 * t, -52.0 + 14.0 * wave),
            "hold": (180.0 - 30.0 * side + 0 * t, 28.0 + 0 * t),
            "both-up": (18.0 * side + 0 * t, -62.0 + 0 * t),
            "down": (180.0 - 12.0 * side + 0 * t, 72.0 + 0 * t),
        }.items():
            m = kind == PHASES.index(k)
            yaw[m], pitch[m] = y[m], p[m]
        return direction_from_yaw_pitch(yaw, pitch)

    def at(self, t: np.ndarray, d: dict[str, np.ndarray], side: float) -> dict[str, np.ndarray]:
        seg = np.clip(np.searchsorted(self.starts, t, side="right") - 1, 1, len(self.starts) - 1)
        w = _smooth((t - self.starts[seg]) / BLEND_S)[:, None]
        cur, prev = self.phase[seg], self.phase[seg - 1]
        u = _unit((1 - w) * self._arm(prev, t, d, side) + w * self._arm(cur, t, d, side))
        dominant = np.where(w[:, 0] >= 0.5, cur, prev)
        pitch_main = np.degrees(np.arcsin(np.clip(-u[:, 2], -1, 1)))
        # the other arm: up (waving) in both-up / point-dual, else hanging
        up_other = np.isin(cur, [PHASES.index("both-up"), PHASES.index("point-dual")]).astype(float)
        up_prev = np.isin(prev, [PHASES.index("both-up"), PHASES.index("point-dual")]).astype(float)
        a = (1 - w[:, 0]) * up_prev + w[:, 0] * up_other
        hang = direction_from_yaw_pitch(np.full(len(t), 180.0 + 10 * side), np.full(len(t), 84.0))
        lift = direction_from_yaw_pitch(np.full(len(t), -20.0 * side), -58.0 + 12.0 * np.sin(2 * np.pi * 1.4 * t))
        u_other = _unit((1 - a)[:, None] * hang + a[:, None] * lift)
        pitch_other = np.degrees(np.arcsin(np.clip(-u_other[:, 2], -1, 1)))
        # posture: chest height and legs (hip-relative, nominal camera frame: x away from the camera)
        post, post_prev = self.posture[seg], self.posture[seg - 1]
        dz = np.array([0.0, 0.0, -0.42, -0.58])
        chest_dz = (1 - w[:, 0]) * dz[post_prev] + w[:, 0] * dz[post]
        dom_post = np.where(w[:, 0] >= 0.5, post, post_prev)
        walk = np.sin(2 * np.pi * 0.9 * t) * (dom_post == 1)
        knee = np.zeros((len(t), 3))
        foot_l, foot_r = np.zeros((len(t), 3)), np.zeros((len(t), 3))
        stand = np.isin(dom_post, [0, 1])
        knee[stand] = [0.0, 0.0, -0.43]
        foot_l[stand] = np.column_stack([0.15 * walk[stand], np.zeros(stand.sum()), np.full(stand.sum(), -0.85)])
        foot_r[stand] = np.column_stack([-0.15 * walk[stand], np.zeros(stand.sum()), np.full(stand.sum(), -0.85)])
        sit = dom_post == 2
        knee[sit] = [-0.45, 0.0, 0.0]
        foot_l[sit] = foot_r[sit] = [-0.45, 0.0, -0.43]
        cr = dom_post == 3
        knee[cr] = [-0.35, 0.0, -0.12]
        foot_l[cr] = foot_r[cr] = [-0.1, 0.0, -0.27]
        second = self.second[seg] & (w[:, 0] >= 0.5) | self.second[seg - 1] & (w[:, 0] < 0.5)
        sp = np.where((w[:, 0] >= 0.5)[:, None], self.second_pos[seg], self.second_pos[seg - 1])
        second_chest = np.column_stack([sp[:, 0], sp[:, 1], np.full(len(t), 0.15)])
        return {
            "u": u, "u_other": u_other, "chest_dz": chest_dz, "knee": knee, "foot_l": foot_l, "foot_r": foot_r,
            "main_lifted": pitch_main < LIFTED_MAX_PITCH_DEG, "other_lifted": pitch_other < LIFTED_MAX_PITCH_DEG,
            "pointing": np.isin(dominant, [PHASES.index(p) for p in POINTING_PHASES]),
            "phase": np.array(PHASES, dtype=object)[dominant], "posture": np.array(POSTURES, dtype=object)[dom_post],
            "holding": dominant == PHASES.index("hold"), "second": second,
            "second_chest": np.where(second[:, None], second_chest, np.nan),
        }


def second_person(chest: np.ndarray) -> dict[str, np.ndarray]:
    """Body points of a bystander (arms down, facing the camera), nominal camera frame."""
    z = np.array
    return {"chest": chest, "head": chest + z([0.0, 0.0, 0.45]), "hip": chest + z([0.0, 0.0, -0.35]),
            "shoulder_l": chest + z([0.0, 0.19, 0.18]), "shoulder_r": chest + z([0.0, -0.19, 0.18]),
            "hand_l": chest + z([-0.05, 0.24, -0.42]), "hand_r": chest + z([-0.05, -0.24, -0.42]),
            "foot_l": chest + z([0.0, 0.1, -1.2]), "foot_r": chest + z([0.0, -0.1, -1.2])}
