"""Render a simple person with a pointing arm and index finger, projected through the intrinsics.

Not photorealistic: the point is that every pixel agrees with the label (the finger is where the
label says, pointing where it says), over a varied background, so wrong labels are visible and
image-based methods have real signal.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from ..session import CameraIntrinsics


def make_background(cam: CameraIntrinsics, rng: np.random.Generator) -> np.ndarray:
    """A cluttered room-like background: gradient wall, floor tiles, random furniture blobs."""
    h, w = cam.height, cam.width
    top = rng.uniform(90, 220, 3)
    bottom = rng.uniform(40, 160, 3)
    ramp = np.linspace(0, 1, h)[:, None, None]
    img = (top * (1 - ramp) + bottom * ramp).repeat(w, axis=1).astype(np.float32)
    horizon = int(h * rng.uniform(0.55, 0.7))
    floor = rng.uniform(50, 150, 3)
    tile = max(8, int(w / rng.uniform(10, 24)))
    yy, xx = np.mgrid[horizon:h, 0:w]
    checker = ((xx // tile + (yy - horizon) // max(4, tile // 2)) % 2)[..., None]
    img[horizon:] = floor * (0.85 + 0.3 * checker)
    for _ in range(int(rng.integers(6, 14))):
        color = tuple(float(c) for c in rng.uniform(0, 255, 3))
        x0, y0 = int(rng.uniform(0, w)), int(rng.uniform(0, horizon + 20))
        if rng.uniform() < 0.5:
            cv2.rectangle(img, (x0, y0), (x0 + int(rng.uniform(20, w / 3)), y0 + int(rng.uniform(20, h / 3))), color, -1)
        else:
            cv2.ellipse(img, (x0, y0), (int(rng.uniform(10, w / 6)), int(rng.uniform(10, h / 6))),
                        float(rng.uniform(0, 180)), 0, 360, color, -1)
    img += rng.normal(0, 6, img.shape).astype(np.float32)
    return np.clip(img, 0, 255).astype(np.uint8)


class Renderer:
    """Draws the rig's person into frames of one camera."""

    def __init__(self, cam: CameraIntrinsics, seed: int):
        rng = np.random.default_rng(seed + 7919)
        self.cam = cam
        self.k = cam.matrix
        self.dist = np.array(cam.distortion, dtype=float)
        self.background = make_background(cam, rng)
        self.shirt = tuple(float(c) for c in rng.uniform(30, 230, 3))
        self.skin = tuple(float(c) for c in np.array([120, 160, 210]) * rng.uniform(0.6, 1.1))
        self.trousers = tuple(float(c) for c in rng.uniform(20, 120, 3))
        self.rng = rng

    def _project(self, pts_world: np.ndarray, p_ow: np.ndarray, r_ow: Rotation) -> tuple[np.ndarray, np.ndarray]:
        """World points -> (pixels (N, 2), depth (N,)). Depth <= 0 means behind the camera."""
        p_opt = r_ow.inv().apply(np.atleast_2d(pts_world) - p_ow)
        z = p_opt[:, 2]
        safe = p_opt.copy()
        safe[:, 2] = np.maximum(z, 1e-3)
        px, _ = cv2.projectPoints(safe.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), self.k, self.dist)
        return px.reshape(-1, 2), z

    def _limb(self, img, a, b, za, zb, radius_m: float, color) -> None:
        if min(za, zb) < 0.05:
            return
        f = self.cam.fx
        ra, rb = max(1.5, radius_m * f / za), max(1.5, radius_m * f / zb)
        d = b - a
        n = np.array([-d[1], d[0]]) / (np.linalg.norm(d) + 1e-9)
        poly = np.array([a + n * ra, b + n * rb, b - n * rb, a - n * ra])
        cv2.fillConvexPoly(img, np.round(poly * 16).astype(np.int32), color, lineType=cv2.LINE_AA, shift=4)
        for p, r in ((a, ra), (b, rb)):
            cv2.circle(img, tuple(np.round(p * 16).astype(int)), int(round(r * 16)), color, -1, cv2.LINE_AA, shift=4)

    def _blob(self, img, c, z, radius_m: float, color, aspect: float = 1.0) -> None:
        if z < 0.05:
            return
        r = max(1.5, radius_m * self.cam.fx / z)
        cv2.ellipse(img, tuple(np.round(c * 16).astype(int)), (int(r * 16), int(r * aspect * 16)), 0, 0, 360, color, -1,
                    cv2.LINE_AA, shift=4)

    def render(self, person: dict[str, np.ndarray], p_ow: np.ndarray, r_ow: Rotation, finger_origin: np.ndarray) -> np.ndarray:
        """One BGR frame. ``person``: the body parts of :meth:`Rig.person` at one instant (row vectors)."""
        img = self.background.copy()
        u = person["u"]
        tip = person["tip"]
        knuckle = tip - 0.085 * u
        wrist = tip - 0.16 * u
        elbow = person["shoulder"] + (wrist - person["shoulder"]) * 0.5
        names = ["head", "chest", "hip", "shoulder", "other_shoulder", "other_hand", "tip"]
        pts = np.vstack([person[k] for k in names] + [knuckle, wrist, elbow, finger_origin])
        px, z = self._project(pts, p_ow, r_ow)
        P = dict(zip(names + ["knuckle", "wrist", "elbow", "origin"], zip(px, z)))
        hip_l = P["hip"][0] + np.array([-0.1, 0.0]) * self.cam.fx / max(P["hip"][1], 0.05)
        hip_r = P["hip"][0] + np.array([0.1, 0.0]) * self.cam.fx / max(P["hip"][1], 0.05)
        down = np.array([0.0, 0.85]) * self.cam.fy / max(P["hip"][1], 0.05)
        self._limb(img, hip_l, hip_l + down, P["hip"][1], P["hip"][1], 0.07, self.trousers)
        self._limb(img, hip_r, hip_r + down, P["hip"][1], P["hip"][1], 0.07, self.trousers)
        self._limb(img, P["chest"][0], P["hip"][0], P["chest"][1], P["hip"][1], 0.17, self.shirt)
        self._blob(img, *P["head"], 0.11, self.skin, aspect=1.25)
        self._limb(img, P["other_shoulder"][0], P["other_hand"][0], P["other_shoulder"][1], P["other_hand"][1], 0.045,
                   self.shirt)  # hanging arm
        # the pointing arm: upper arm + forearm (sleeve), hand, index finger
        self._limb(img, P["shoulder"][0], P["elbow"][0], P["shoulder"][1], P["elbow"][1], 0.05, self.shirt)
        self._limb(img, P["elbow"][0], P["wrist"][0], P["elbow"][1], P["wrist"][1], 0.042, self.shirt)
        self._blob(img, *P["wrist"], 0.05, self.skin)
        self._limb(img, P["wrist"][0], P["knuckle"][0], P["wrist"][1], P["knuckle"][1], 0.035, self.skin)
        self._limb(img, P["knuckle"][0], P["tip"][0], P["knuckle"][1], P["tip"][1], 0.009, self.skin)
        # MoCap markers on the finger rigid body: small bright dots
        o, zo = P["origin"]
        if zo > 0.05:
            r = max(1.0, 0.006 * self.cam.fx / zo)
            cv2.circle(img, tuple(np.round(o * 16).astype(int)), int(r * 16), (250, 250, 250), -1, cv2.LINE_AA, shift=4)
        noise = self.rng.normal(0, 2, img.shape[:2])[..., None]
        return np.clip(img.astype(np.float32) + noise, 0, 255).astype(np.uint8)
