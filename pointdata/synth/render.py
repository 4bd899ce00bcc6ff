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


def make_background(cam: CameraIntrinsics, rng: np.random.Generator, depth_out: list | None = None) -> np.ndarray:
    """A cluttered room-like background: gradient wall, floor tiles, random furniture blobs.

    ``depth_out``: if a list, the backdrop's depth (float32 metres along the optical axis) is appended:
    a wall at 5.5-8 m above the horizon row, a floor plane below it (camera 1.2 m above the floor), and
    the furniture blobs in front of the wall. Its randomness does not touch ``rng``.
    """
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
    depth = None
    if depth_out is not None:
        drng = np.random.default_rng(int(abs(top.sum()) * 1000) % (2**31))  # from drawn values: rng untouched
        wall = float(drng.uniform(5.5, 8.0))
        rows = np.arange(h, dtype=np.float32)
        k = 1.2 * cam.fy
        zrow = np.where(rows > horizon, k / np.maximum(rows - horizon + k / wall, 1e-3), wall).astype(np.float32)
        depth = np.repeat(zrow[:, None], w, axis=1)
    for _ in range(int(rng.integers(6, 14))):
        color = tuple(float(c) for c in rng.uniform(0, 255, 3))
        x0, y0 = int(rng.uniform(0, w)), int(rng.uniform(0, horizon + 20))
        if rng.uniform() < 0.5:
            pt2 = (x0 + int(rng.uniform(20, w / 3)), y0 + int(rng.uniform(20, h / 3)))
            cv2.rectangle(img, (x0, y0), pt2, color, -1)
            if depth is not None:
                cv2.rectangle(depth, (x0, y0), pt2, float(drng.uniform(0.8, 0.97) * wall), -1)
        else:
            axes = (int(rng.uniform(10, w / 6)), int(rng.uniform(10, h / 6)))
            ang = float(rng.uniform(0, 180))
            cv2.ellipse(img, (x0, y0), axes, ang, 0, 360, color, -1)
            if depth is not None:
                cv2.ellipse(depth, (x0, y0), axes, ang, 0, 360, float(drng.uniform(0.8, 0.97) * wall), -1)
    if depth_out is not None:
        depth_out.append(depth)
    img += rng.normal(0, 6, img.shape).astype(np.float32)
    return np.clip(img, 0, 255).astype(np.uint8)


# part ids in the label buffer of :meth:`Renderer.render` (truth=True)
BODY, MAIN_ARM, OTHER_ARM, BYSTANDER, OBJECT = 1, 2, 3, 4, 5


class _Canvas:
    """The image plus, when truth is asked, a part-id buffer and a depth buffer drawn by the same calls."""

    def __init__(self, img: np.ndarray, depth: np.ndarray | None):
        self.img = img
        self.truth = depth is not None
        self.label = np.zeros(img.shape[:2], np.uint8) if self.truth else None
        self.depth = depth

    def poly(self, pts: np.ndarray, color, part: int, z: float) -> None:
        cv2.fillConvexPoly(self.img, np.round(pts * 16).astype(np.int32), color, lineType=cv2.LINE_AA, shift=4)
        if self.truth:
            q = np.round(pts * 16).astype(np.int32)
            cv2.fillConvexPoly(self.label, q, part, lineType=cv2.LINE_8, shift=4)
            cv2.fillConvexPoly(self.depth, q, float(z), lineType=cv2.LINE_8, shift=4)

    def circle(self, c: np.ndarray, r: float, color, part: int, z: float) -> None:
        cv2.circle(self.img, tuple(np.round(c * 16).astype(int)), int(r * 16), color, -1, cv2.LINE_AA, shift=4)
        if self.truth:
            cc, rr = tuple(np.round(c * 16).astype(int)), int(r * 16)
            cv2.circle(self.label, cc, rr, part, -1, cv2.LINE_8, shift=4)
            cv2.circle(self.depth, cc, rr, float(z), -1, cv2.LINE_8, shift=4)

    def ellipse(self, c: np.ndarray, axes: tuple[int, int], color, part: int, z: float) -> None:
        cv2.ellipse(self.img, tuple(np.round(c * 16).astype(int)), axes, 0, 0, 360, color, -1, cv2.LINE_AA, shift=4)
        if self.truth:
            cv2.ellipse(self.label, tuple(np.round(c * 16).astype(int)), axes, 0, 0, 360, part, -1, cv2.LINE_8, shift=4)
            cv2.ellipse(self.depth, tuple(np.round(c * 16).astype(int)), axes, 0, 0, 360, float(z), -1, cv2.LINE_8, shift=4)


class Renderer:
    """Draws the rig's person into frames of one camera (and, on request, the arm mask and depth truth)."""

    def __init__(self, cam: CameraIntrinsics, seed: int):
        rng = np.random.default_rng(seed + 7919)
        self.cam = cam
        self.k = cam.matrix
        self.dist = np.array(cam.distortion, dtype=float)
        bg_depth: list = []
        self.background = make_background(cam, rng, bg_depth)
        self.background_depth = bg_depth[0]
        self.shirt = tuple(float(c) for c in rng.uniform(30, 230, 3))
        self.skin = tuple(float(c) for c in np.array([120, 160, 210]) * rng.uniform(0.6, 1.1))
        self.trousers = tuple(float(c) for c in rng.uniform(20, 120, 3))
        self.rng = rng
        arng = np.random.default_rng([seed, 7927])  # appearance of scenes: never touches rng (same images as before)
        self.glove = tuple(float(c) for c in ([200, 90, 40] if arng.uniform() < 0.5 else [30, 30, 30]))
        self.p2 = {"shirt": tuple(float(c) for c in arng.uniform(30, 230, 3)),
                   "skin": tuple(float(c) for c in np.array([120, 160, 210]) * arng.uniform(0.5, 1.1)),
                   "trousers": tuple(float(c) for c in arng.uniform(20, 120, 3))}
        self.object_color = tuple(float(c) for c in arng.uniform(40, 250, 3))

    def _project(self, pts_world: np.ndarray, p_ow: np.ndarray, r_ow: Rotation) -> tuple[np.ndarray, np.ndarray]:
        """World points -> (pixels (N, 2), depth (N,)). Depth <= 0 means behind the camera."""
        p_opt = r_ow.inv().apply(np.atleast_2d(pts_world) - p_ow)
        z = p_opt[:, 2]
        safe = p_opt.copy()
        safe[:, 2] = np.maximum(z, 1e-3)
        px, _ = cv2.projectPoints(safe.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), self.k, self.dist)
        return px.reshape(-1, 2), z

    def _limb(self, cv: _Canvas, a, b, za, zb, radius_m: float, color, part: int = BODY) -> None:
        if min(za, zb) < 0.05:
            return
        f = self.cam.fx
        ra, rb = max(1.5, radius_m * f / za), max(1.5, radius_m * f / zb)
        d = b - a
        n = np.array([-d[1], d[0]]) / (np.linalg.norm(d) + 1e-9)
        poly = np.array([a + n * ra, b + n * rb, b - n * rb, a - n * ra])
        cv2.fillConvexPoly(cv.img, np.round(poly * 16).astype(np.int32), color, lineType=cv2.LINE_AA, shift=4)
        for p, r in ((a, ra), (b, rb)):
            cv2.circle(cv.img, tuple(np.round(p * 16).astype(int)), int(round(r * 16)), color, -1, cv2.LINE_AA, shift=4)
        if cv.truth:  # the part id of the whole limb; its depth piecewise (4 pieces, far to near)
            q = np.round(poly * 16).astype(np.int32)
            cv2.fillConvexPoly(cv.label, q, part, lineType=cv2.LINE_8, shift=4)
            for p, r in ((a, ra), (b, rb)):
                cv2.circle(cv.label, tuple(np.round(p * 16).astype(int)), int(round(r * 16)), part, -1, cv2.LINE_8, shift=4)
            ks = np.linspace(0, 1, 5)
            pieces = sorted(range(4), key=lambda i: -(za + (zb - za) * (ks[i] + ks[i + 1]) / 2))
            for i in pieces:
                p0, p1 = a + d * ks[i], a + d * ks[i + 1]
                r0, r1 = ra + (rb - ra) * ks[i], ra + (rb - ra) * ks[i + 1]
                z = za + (zb - za) * (ks[i] + ks[i + 1]) / 2
                pq = np.round(np.array([p0 + n * r0, p1 + n * r1, p1 - n * r1, p0 - n * r0]) * 16).astype(np.int32)
                cv2.fillConvexPoly(cv.depth, pq, float(z), lineType=cv2.LINE_8, shift=4)
            for p, r, z in ((a, ra, za), (b, rb, zb)):
                cv2.circle(cv.depth, tuple(np.round(p * 16).astype(int)), int(round(r * 16)), float(z), -1, cv2.LINE_8, shift=4)

    def _blob(self, cv: _Canvas, c, z, radius_m: float, color, aspect: float = 1.0, part: int = BODY) -> None:
        if z < 0.05:
            return
        r = max(1.5, radius_m * self.cam.fx / z)
        cv.ellipse(c, (int(r * 16), int(r * aspect * 16)), color, part, z)

    def _bystander(self, cv: _Canvas, person: dict, p_ow, r_ow) -> None:
        names = ["chest", "head", "hip", "shoulder_l", "shoulder_r", "hand_l", "hand_r", "foot_l", "foot_r"]
        px, z = self._project(np.vstack([person[f"p2_{k}"] for k in names]), p_ow, r_ow)
        P = dict(zip(names, zip(px, z)))
        c = self.p2
        for a, b in (("hip", "foot_l"), ("hip", "foot_r")):
            self._limb(cv, P[a][0], P[b][0], P[a][1], P[b][1], 0.07, c["trousers"], BYSTANDER)
        self._limb(cv, P["chest"][0], P["hip"][0], P["chest"][1], P["hip"][1], 0.17, c["shirt"], BYSTANDER)
        self._blob(cv, *P["head"], 0.11, c["skin"], aspect=1.25, part=BYSTANDER)
        for a, b in (("shoulder_l", "hand_l"), ("shoulder_r", "hand_r")):
            self._limb(cv, P[a][0], P[b][0], P[a][1], P[b][1], 0.045, c["shirt"], BYSTANDER)

    def render(self, person: dict[str, np.ndarray], p_ow: np.ndarray, r_ow: Rotation, finger_origin: np.ndarray, *,
               truth: bool = False, gloves: bool = False, short_sleeves: bool = False):
        """One BGR frame. ``person``: the body parts of :meth:`Rig.person` at one instant (row vectors).

        ``truth=True``: also the mask of the lifted arms (uint8 0/255: the pointing arm when
        ``person["main_lifted"]``, the other arm when ``person["other_lifted"]``, as far as they are
        visible) and the depth (float32 metres along the optical axis, every pixel) -> (img, mask, depth).
        """
        img = self.background.copy()
        cv = _Canvas(img, self.background_depth.copy() if truth else None)
        scenes = "scale" in person
        s = float(person["scale"]) if scenes else 1.0
        second = scenes and bool(person.get("second", False))
        main_z = float(self._project(person["chest"], p_ow, r_ow)[1][0])
        p2_z = float(self._project(person["p2_chest"], p_ow, r_ow)[1][0]) if second else 0.0
        if second and p2_z > main_z:
            self._bystander(cv, person, p_ow, r_ow)
        u = person["u"]
        tip = person["tip"]
        knuckle = tip - 0.085 * s * u
        wrist = tip - 0.16 * s * u
        elbow = person["shoulder"] + (wrist - person["shoulder"]) * 0.5
        names = ["head", "chest", "hip", "shoulder", "other_shoulder", "other_hand", "tip"]
        pts = np.vstack([person[k] for k in names] + [knuckle, wrist, elbow, finger_origin])
        px, z = self._project(pts, p_ow, r_ow)
        P = dict(zip(names + ["knuckle", "wrist", "elbow", "origin"], zip(px, z)))
        if scenes:
            legs = ["knee_l", "knee_r", "foot_l", "foot_r"]
            lp, lz = self._project(np.vstack([person[k] for k in legs]), p_ow, r_ow)
            L = dict(zip(legs, zip(lp, lz)))
            hz = P["hip"][1]
            for side in ("l", "r"):
                hip_s = P["hip"][0] + np.array([0.1 if side == "r" else -0.1, 0.0]) * self.cam.fx / max(hz, 0.05)
                self._limb(cv, hip_s, L[f"knee_{side}"][0], hz, L[f"knee_{side}"][1], 0.07 * s, self.trousers)
                self._limb(cv, L[f"knee_{side}"][0], L[f"foot_{side}"][0], L[f"knee_{side}"][1], L[f"foot_{side}"][1],
                           0.06 * s, self.trousers)
        else:
            hip_l = P["hip"][0] + np.array([-0.1, 0.0]) * self.cam.fx / max(P["hip"][1], 0.05)
            hip_r = P["hip"][0] + np.array([0.1, 0.0]) * self.cam.fx / max(P["hip"][1], 0.05)
            down = np.array([0.0, 0.85]) * self.cam.fy / max(P["hip"][1], 0.05)
            self._limb(cv, hip_l, hip_l + down, P["hip"][1], P["hip"][1], 0.07, self.trousers)
            self._limb(cv, hip_r, hip_r + down, P["hip"][1], P["hip"][1], 0.07, self.trousers)
        self._limb(cv, P["chest"][0], P["hip"][0], P["chest"][1], P["hip"][1], 0.17 * s, self.shirt)
        self._blob(cv, *P["head"], 0.11 * s, self.skin, aspect=1.25)
        other_part = OTHER_ARM if scenes and bool(person["other_lifted"]) else BODY
        self._limb(cv, P["other_shoulder"][0], P["other_hand"][0], P["other_shoulder"][1], P["other_hand"][1], 0.045 * s,
                   self.shirt, other_part)  # the other arm (hanging, or lifted in some scenes)
        if scenes:
            self._blob(cv, *P["other_hand"], 0.045 * s, self.glove if gloves else self.skin, part=other_part)
        # the pointing arm: upper arm + forearm (sleeve), hand, index finger
        arm = MAIN_ARM if (not scenes or bool(person["main_lifted"])) else BODY
        hand = self.glove if gloves else self.skin
        self._limb(cv, P["shoulder"][0], P["elbow"][0], P["shoulder"][1], P["elbow"][1], 0.05 * s, self.shirt, arm)
        self._limb(cv, P["elbow"][0], P["wrist"][0], P["elbow"][1], P["wrist"][1], 0.042 * s,
                   self.skin if short_sleeves else self.shirt, arm)
        self._blob(cv, *P["wrist"], 0.05 * s, hand, part=arm)
        self._limb(cv, P["wrist"][0], P["knuckle"][0], P["wrist"][1], P["knuckle"][1], 0.035 * s, hand, arm)
        self._limb(cv, P["knuckle"][0], P["tip"][0], P["knuckle"][1], P["tip"][1], 0.009 * s, hand, arm)
        if scenes and bool(person.get("holding", False)):  # an object in the hand (a box)
            c, zc = P["knuckle"]
            if zc > 0.05:
                r = 0.07 * self.cam.fx / zc
                cv.poly(np.array([c + [-r, -r], c + [r, -r], c + [r, r], c + [-r, r]]), self.object_color, OBJECT, zc - 0.02)
        # MoCap markers on the finger rigid body: small bright dots
        o, zo = P["origin"]
        if zo > 0.05:
            r = max(1.0, 0.006 * self.cam.fx / zo)
            cv.circle(o, r, (250, 250, 250), arm, zo)
        if second and p2_z <= main_z:
            self._bystander(cv, person, p_ow, r_ow)
        noise = self.rng.normal(0, 2, img.shape[:2])[..., None]
        out = np.clip(img.astype(np.float32) + noise, 0, 255).astype(np.uint8)
        if not truth:
            return out
        mask = (cv.label == MAIN_ARM) | (cv.label == OTHER_ARM)
        return out, (mask.astype(np.uint8) * 255), cv.depth
