"""Small rigid-transform helpers for the calibration solvers (4x4 matrices, ``A_in_B`` naming).

Convention: ``T_A_in_B`` maps A coordinates to B coordinates, ``p_B = T_A_in_B @ p_A``; quaternions
x, y, z, w; metres.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def make_T(r: Rotation | np.ndarray, t: np.ndarray) -> np.ndarray:
    """(…, 4, 4) from rotations (Rotation or (…, 3, 3)) and translations (…, 3)."""
    rm = r.as_matrix() if isinstance(r, Rotation) else np.asarray(r, float)
    t = np.asarray(t, float)
    out = np.zeros(rm.shape[:-2] + (4, 4))
    out[..., :3, :3] = rm
    out[..., :3, 3] = t
    out[..., 3, 3] = 1.0
    return out


def inv_T(T: np.ndarray) -> np.ndarray:
    """Inverse of (…, 4, 4) rigid transforms: ``inv(T_A_in_B) = T_B_in_A``."""
    r = np.swapaxes(T[..., :3, :3], -1, -2)
    t = -np.einsum("...ij,...j->...i", r, T[..., :3, 3])
    return make_T(r, t)


def T_from_pose(t: np.ndarray, q_xyzw: np.ndarray) -> np.ndarray:
    return make_T(Rotation.from_quat(np.asarray(q_xyzw, float)), t)


def T_to_pose(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(translation (3,), quaternion xyzw (4,) with w >= 0) of one 4x4 transform."""
    q = Rotation.from_matrix(T[:3, :3]).as_quat()
    if q[3] < 0:
        q = -q
    return T[:3, 3].copy(), q


def T_from_vec(x: np.ndarray) -> np.ndarray:
    """6-vector (rotation vector rad, translation m) -> 4x4."""
    return make_T(Rotation.from_rotvec(x[:3]), x[3:6])


def vec_from_T(T: np.ndarray) -> np.ndarray:
    return np.concatenate([Rotation.from_matrix(T[:3, :3]).as_rotvec(), T[:3, 3]])


def mean_T(Ts: np.ndarray) -> np.ndarray:
    """Chordal mean of (N, 4, 4) rigid transforms (rotation mean, translation mean)."""
    return make_T(Rotation.from_matrix(Ts[:, :3, :3]).mean(), Ts[:, :3, 3].mean(axis=0))


def rotation_angle_deg(R: np.ndarray) -> np.ndarray:
    """Angles (deg) of (…, 3, 3) rotation matrices."""
    tr = np.clip((np.trace(R, axis1=-2, axis2=-1) - 1) / 2, -1.0, 1.0)
    return np.degrees(np.arccos(tr))


def rotation_spread_deg(rotations: Rotation) -> np.ndarray:
    """RMS spread (deg) of the rotations about their three principal axes, largest first.

    The rotation vectors of ``mean^-1 * R_i`` are decomposed (SVD); a motion that turns about one
    axis only has its second and third values near zero.
    """
    rv = (rotations.mean().inv() * rotations).as_rotvec()
    rv = rv - rv.mean(axis=0)
    s = np.linalg.svd(rv, compute_uv=False) / np.sqrt(max(len(rv), 1))
    return np.degrees(np.pad(s, (0, 3 - len(s))))
