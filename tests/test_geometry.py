"""Conventions of docs/CONVENTIONS.md pinned as tests, plus properties of the geometry module."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from pointdata.geometry import (
    Poses,
    angle_between_deg,
    direction_from_yaw_pitch,
    floor_target,
    label_from_poses,
    optical_in_world,
    pointing_error,
    project_optical,
    scale_intrinsics,
    to_camera,
    to_optical,
    yaw_pitch_from_direction,
)

IDENTITY = Poses(np.zeros((1, 3)), np.array([[0.0, 0.0, 0.0, 1.0]]))


def pose(t, q) -> Poses:
    return Poses(np.atleast_2d(np.asarray(t, float)), np.atleast_2d(np.asarray(q, float)))


def label(finger_t, finger_q, axis=(1, 0, 0), offset=(0, 0, 0), cam=IDENTITY, oic=IDENTITY):
    return label_from_poses(cam, pose(finger_t, finger_q), oic, np.array(offset, float), np.array(axis, float))


def test_convention_to_camera_axes():
    # optical: x right, y down, z forward -> camera: x forward, y left, z up
    assert to_camera([0, 0, 1]).tolist() == [1, 0, 0]  # forward
    assert to_camera([1, 0, 0]).tolist() == [0, -1, 0]  # right is -y (y is left)
    assert to_camera([0, 1, 0]).tolist() == [0, 0, -1]  # down is -z (z is up)
    v = np.random.default_rng(0).normal(size=(10, 3))
    np.testing.assert_allclose(to_optical(to_camera(v)), v)


def test_convention_yaw_pitch_signs():
    # yaw: rotation about camera z; +90 = pointing left (+y). pitch: positive = pointing down.
    assert yaw_pitch_from_direction(np.array([1.0, 0, 0])) == pytest.approx((0.0, 0.0))
    assert yaw_pitch_from_direction(np.array([0, 1.0, 0]))[0] == pytest.approx(90.0)
    assert yaw_pitch_from_direction(np.array([0, -1.0, 0]))[0] == pytest.approx(-90.0)
    assert yaw_pitch_from_direction(np.array([1.0, 0, -1.0]))[1] == pytest.approx(45.0)  # down
    assert yaw_pitch_from_direction(np.array([1.0, 0, 1.0]))[1] == pytest.approx(-45.0)  # up


def test_convention_yaw_range_is_half_open():
    yaw, _ = yaw_pitch_from_direction(np.array([[-1.0, 0.0, 0.0], [-1.0, -0.0, 0.0], [-1.0, -1e-12, 0.0]]))
    assert yaw[0] == 180.0 and yaw[1] == 180.0  # -0.0 must not give -180
    assert -180 < yaw[2] <= 180


def test_convention_label_in_camera_frame_from_optical_poses():
    # camera body = world, optical = camera body: a finger 2 m along the optical axis is x = 2 in O_c
    lab = label([0, 0, 2.0], [0, 0, 0, 1], axis=(0, 0, 1))
    np.testing.assert_allclose(lab.p, [[2.0, 0, 0]], atol=1e-12)
    assert lab.yaw_deg[0] == pytest.approx(0.0) and lab.pitch_deg[0] == pytest.approx(0.0)
    # finger axis along optical +y (image down) -> pitch +90 (pointing down)
    assert label([0, 0, 2.0], [0, 0, 0, 1], axis=(0, 1, 0)).pitch_deg[0] == pytest.approx(90.0)
    # finger axis along optical -x (image left) -> camera +y -> yaw +90
    assert label([0, 0, 2.0], [0, 0, 0, 1], axis=(-1, 0, 0)).yaw_deg[0] == pytest.approx(90.0)


def test_convention_fingertip_offset_is_in_finger_body_frame():
    # finger body rotated 90 deg about optical z: its x axis is optical +y
    q = Rotation.from_euler("z", 90, degrees=True).as_quat()
    lab = label([0, 0, 2.0], q, axis=(1, 0, 0), offset=(0.1, 0, 0))
    np.testing.assert_allclose(to_optical(lab.p), [[0, 0.1, 2.0]], atol=1e-12)
    assert lab.pitch_deg[0] == pytest.approx(90.0)


def test_convention_a_in_b_composition():
    # optical_in_camera_body translates by +1 m along camera-body x; camera body at world origin.
    oic = pose([1.0, 0, 0], [0, 0, 0, 1])
    lab = label([1.0, 0, 3.0], [0, 0, 0, 1], axis=(0, 0, 1), oic=oic)
    np.testing.assert_allclose(to_optical(lab.p), [[0, 0, 3.0]], atol=1e-12)
    # camera body rotated 180 deg about world y: optical z points along world -z
    cam = pose([0, 0, 0], Rotation.from_euler("y", 180, degrees=True).as_quat())
    lab = label([0, 0, -2.0], [0, 0, 0, 1], axis=(0, 0, -1), cam=cam)
    np.testing.assert_allclose(lab.p, [[2.0, 0, 0]], atol=1e-12)
    assert lab.yaw_deg[0] == pytest.approx(0.0)



def test_convention_optical_in_world_is_camera_body_then_extrinsic():
    """T_optical_in_world = T_camera_body_in_world @ optical_in_camera_body, in every form it takes."""
    from pointdata.calibrate.geometry import T_from_pose
    from pointdata.session import RigidTransform

    rng = np.random.default_rng(0)
    cam = Poses(rng.normal(size=(5, 3)), Rotation.random(5, random_state=1).as_quat())
    oic = RigidTransform((0.1, -0.02, 0.05), tuple(Rotation.from_euler("xz", [90, 10], degrees=True).as_quat()))
    ow = optical_in_world(cam, oic)
    # by hand: the optical origin is the camera body's position plus its rotation of the extrinsic translation
    np.testing.assert_allclose(ow.t, cam.t + cam.rotation.apply(oic.translation_m), atol=1e-12)
    assert (ow.rotation.inv() * cam.rotation * Rotation.from_quat(oic.rotation_xyzw)).magnitude().max() < 1e-12
    same = optical_in_world(cam, Poses.of(oic))  # a RigidTransform or Poses of 1: the same
    assert np.array_equal(same.t, ow.t) and np.array_equal(same.q, ow.q)
    T = optical_in_world(np.stack([T_from_pose(t, q) for t, q in zip(cam.t, cam.q)]),
                         T_from_pose(np.array(oic.translation_m), np.array(oic.rotation_xyzw)))
    np.testing.assert_allclose(T[:, :3, 3], ow.t, atol=1e-12)
    np.testing.assert_allclose(T[:, :3, :3], ow.rotation.as_matrix(), atol=1e-12)
    # the label's chain is this one: a fingertip at the optical origin + 2 m along optical z is at p = (2, 0, 0)
    tip = ow.t + ow.rotation.apply([0, 0, 2.0])
    lab = label_from_poses(cam, Poses(tip, np.tile([0, 0, 0, 1.0], (5, 1))), Poses.of(oic), np.zeros(3),
                           np.array([1.0, 0, 0]))
    np.testing.assert_allclose(lab.p, np.tile([2.0, 0, 0], (5, 1)), atol=1e-9)


unit = st.floats(-1, 1, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(st.floats(-179.9, 180), st.floats(-89.9, 89.9))
def test_yaw_pitch_round_trip(yaw, pitch):
    d = direction_from_yaw_pitch(yaw, pitch)
    assert np.linalg.norm(d) == pytest.approx(1.0)
    y2, p2 = yaw_pitch_from_direction(d)
    assert p2 == pytest.approx(pitch, abs=1e-9)
    assert ((y2 - yaw + 180) % 360 - 180) == pytest.approx(0.0, abs=1e-7)


@settings(max_examples=100, deadline=None)
@given(st.tuples(unit, unit, unit).filter(lambda v: np.linalg.norm(v) > 0.1))
def test_direction_round_trip(v):
    d = np.array(v) / np.linalg.norm(v)
    yaw, pitch = yaw_pitch_from_direction(d)
    np.testing.assert_allclose(direction_from_yaw_pitch(yaw, pitch), d, atol=1e-9)


def test_labels_do_not_depend_on_the_world_frame():
    rng = np.random.default_rng(1)
    n = 50
    cam = Poses(rng.normal(size=(n, 3)), Rotation.random(n, random_state=rng).as_quat())
    fin = Poses(rng.normal(size=(n, 3)) + 3, Rotation.random(n, random_state=rng).as_quat())
    oic = pose(rng.normal(size=3) * 0.05, Rotation.random(random_state=rng).as_quat())
    off, axis = rng.normal(size=3) * 0.05, rng.normal(size=3)
    a = label_from_poses(cam, fin, oic, off, axis)
    # re-express the world (e.g. Motive's Y-up vs Z-up): T_world'_from_world applied to both bodies
    w_r, w_t = Rotation.random(random_state=rng), rng.normal(size=3) * 10
    move = lambda p: Poses(w_r.apply(p.t) + w_t, (w_r * Rotation.from_quat(p.q)).as_quat())  # noqa: E731
    b = label_from_poses(move(cam), move(fin), oic, off, axis)
    np.testing.assert_allclose(a.p, b.p, atol=1e-9)
    np.testing.assert_allclose(a.yaw_deg, b.yaw_deg, atol=1e-7)
    np.testing.assert_allclose(a.pitch_deg, b.pitch_deg, atol=1e-7)


def test_floor_target_known_case_and_error_zero_on_the_ray():
    # finger 1 m up at (2, 0, 1) in O_c, camera on the floor at height H=0: pointing 45 deg down, straight ahead
    g = floor_target(np.array([2.0, 0.0, 1.0]), 0.0, 45.0, robot_height_m=0.0)
    np.testing.assert_allclose(g, [3.0, 0.0, 0.0], atol=1e-12)
    # robot height H: the floor is at z = -H in the camera frame
    g = floor_target(np.array([2.0, 0.0, 0.0]), 90.0, 45.0, robot_height_m=0.5)
    np.testing.assert_allclose(g, [2.0, 0.5, -0.5], atol=1e-12)
    assert np.isnan(floor_target(np.array([1.0, 0, 0]), 0.0, -10.0, 0.3)).all()  # pointing up: no floor hit
    p = np.array([2.0, 0.3, 1.0])
    v = direction_from_yaw_pitch(20.0, 30.0)
    assert pointing_error(floor_target(p, 20.0, 30.0, 0.4), p, v) == pytest.approx(0.0, abs=1e-12)


def test_floor_target_maps_through_a_rc():
    # A_rc: camera 1 m above the robot origin, axes aligned. Then H is measured in the robot frame.
    a = np.eye(4)
    a[2, 3] = 1.0
    g = floor_target(np.array([2.0, 0.0, 0.0]), 0.0, 45.0, robot_height_m=0.0, camera_in_robot=a)
    np.testing.assert_allclose(g, [3.0, 0.0, 0.0], atol=1e-12)


def test_pointing_error_known_case():
    # target 1 m to the side of a ray along x: error 1 m, whatever the length of v
    assert pointing_error(np.array([5.0, 1.0, 0]), np.zeros(3), np.array([3.0, 0, 0])) == pytest.approx(1.0)
    assert angle_between_deg(np.array([1.0, 0, 0]), np.array([0, 1.0, 0])) == pytest.approx(90.0)


def test_scale_intrinsics_maps_pixel_edges():
    fx, fy, cx, cy = scale_intrinsics(610.0, 612.0, 318.5, 242.25, (640, 480), (384, 288))
    assert (fx, fy) == pytest.approx((366.0, 367.2))
    # the image centre (319.5, 239.5) of 640x480 maps to the centre (191.5, 143.5) of 384x288
    _, _, c1, c2 = scale_intrinsics(1, 1, 319.5, 239.5, (640, 480), (384, 288))
    assert (c1, c2) == pytest.approx((191.5, 143.5))
    uv = project_optical(np.array([[0.0, 0.0, 2.0], [0, 0, -1.0]]), 500, 500, 10, 20)
    assert uv[0].tolist() == [10, 20] and np.isnan(uv[1]).all()


def test_project_points_matches_the_pinhole_and_handles_behind_and_nan():
    from pointdata.geometry import project_points

    k = np.array([[500.0, 0, 10], [0, 510.0, 20], [0, 0, 1]])
    p = np.array([[0.1, -0.2, 2.0], [0, 0, -1.0], [np.nan, 0, 1.0]])
    uv = project_points(p, k)
    np.testing.assert_allclose(uv[0], project_optical(p[:1], 500, 510, 10, 20)[0], atol=1e-9)
    assert np.isnan(uv[1:]).all()
    # barrel distortion (k1 < 0) pulls an off-axis point towards the centre
    assert abs(project_points(p[:1], k, (-0.3, 0, 0, 0, 0))[0, 0] - 10) < abs(uv[0, 0] - 10)


def test_convention_pitch_is_exact_near_the_pole():
    # found by hypothesis: asin lost 1.2e-8 here; the round trip must hold to 1e-9 at the pole too
    d = np.array([0.0, 1.2e-8, 1.0])
    d = d / np.linalg.norm(d)
    yaw, pitch = yaw_pitch_from_direction(d)
    assert pitch < -89.999999
    np.testing.assert_allclose(direction_from_yaw_pitch(yaw, pitch), d, atol=1e-12)


def test_body_points_in_optical_is_the_inverse_of_the_frame_chain():
    """A point fixed on a body lands in the optical frame at inv(T_optical_in_world) @ (T_body_in_world @ p)."""
    from scipy.spatial.transform import Rotation

    from pointdata.geometry import Poses, body_points_in_optical, optical_in_world

    rng = np.random.default_rng(4)
    cam = Poses(rng.normal(size=(5, 3)), Rotation.random(5, random_state=1).as_quat())
    oic = Poses(np.array([[0.01, -0.02, 0.03]]), Rotation.random(random_state=2).as_quat()[None])
    body = Poses(rng.normal(size=(5, 3)), Rotation.random(5, random_state=3).as_quat())
    pts = np.array([[0.1, 0.0, 0.0], [0.0, 0.0, -0.3]])
    got = body_points_in_optical(optical_in_world(cam, oic), body, pts)
    T_ow = optical_in_world(np.array([_matrix(c) for c in zip(cam.t, cam.q)]), _matrix((oic.t[0], oic.q[0])))
    T_bw = np.array([_matrix(b) for b in zip(body.t, body.q)])
    want = np.einsum("nij,kj->nki", np.linalg.inv(T_ow) @ T_bw, np.c_[pts, np.ones(len(pts))])[..., :3]
    assert got.shape == (5, 2, 3) and np.allclose(got, want, atol=1e-12)


def _matrix(pose) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    t, q = pose
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = Rotation.from_quat(q).as_matrix(), t
    return m
