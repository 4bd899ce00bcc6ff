"""Interpolation at exposure times: linear positions, SLERP rotations, gaps, dropouts, edges."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pointdata.sources.base import PoseTrack
from pointdata.sync import interpolate

S = 1_000_000_000


def track(times_s, pos=None, rot=None):
    t = (np.asarray(times_s, float) * S).astype(np.int64)
    n = len(t)
    pos = np.column_stack([np.asarray(times_s, float), np.zeros(n), np.zeros(n)]) if pos is None else np.asarray(pos, float)
    rot = np.tile([0, 0, 0, 1.0], (n, 1)) if rot is None else np.asarray(rot, float)
    return PoseTrack("body", t, pos, rot)


def at(times_s):
    return (np.asarray(times_s, float) * S).astype(np.int64)


def test_positions_are_linear_between_samples():
    iv = interpolate(track([0.0, 0.01, 0.02]), at([0.0025, 0.015]), max_gap_s=0.05)
    assert iv.ok.all()
    np.testing.assert_allclose(iv.poses.t[:, 0], [0.0025, 0.015], atol=1e-12)
    np.testing.assert_allclose(iv.gap_s, [0.01, 0.01])


def test_rotations_are_slerped_on_the_short_arc():
    r0 = Rotation.identity()
    r1 = Rotation.from_euler("z", 80, degrees=True)
    q1 = -r1.as_quat()  # the same rotation with the other sign: SLERP must still take the 80 deg path
    iv = interpolate(track([0, 0.01], rot=[r0.as_quat(), q1]), at([0.0025, 0.005]), 0.05)
    angles = Rotation.from_quat(iv.poses.q).as_euler("zyx", degrees=True)[:, 0]
    np.testing.assert_allclose(angles, [20.0, 40.0], atol=1e-9)


def test_slerp_agrees_with_scipy_slerp():
    from scipy.spatial.transform import Slerp

    rng = np.random.default_rng(3)
    rots = Rotation.random(5, random_state=rng)
    times = np.array([0, 0.01, 0.02, 0.03, 0.04])
    q = np.linspace(0, 0.04, 37)
    iv = interpolate(track(times, rot=rots.as_quat()), at(q), 0.05)
    ref = Slerp(times, rots)(at(q) / S)  # the same integer-ns query times
    assert (Rotation.from_quat(iv.poses.q) * ref.inv()).magnitude().max() < 1e-7


def test_exact_sample_time_uses_that_sample():
    pos = [[0, 0, 0], [1, 1, 1], [np.nan] * 3]
    iv = interpolate(track([0.0, 0.01, 0.02], pos=pos), at([0.01]), 0.05)
    assert iv.ok[0] and iv.gap_s[0] == 0.0
    np.testing.assert_allclose(iv.poses.t[0], [1, 1, 1])


def test_untracked_neighbour_gap_and_outside():
    pos = [[0, 0, 0], [np.nan, 0, 0], [2, 0, 0], [3, 0, 0], [4, 0, 0]]
    iv = interpolate(track([0.0, 0.01, 0.02, 0.03, 0.2], pos=pos), at([-0.001, 0.005, 0.015, 0.025, 0.1, 0.3]), 0.05)
    assert iv.ok.tolist() == [False, False, False, True, False, False]
    assert iv.issue[0] == "outside_recording" and iv.issue[5] == "outside_recording"
    assert iv.issue[1] == iv.issue[2] == "untracked"
    assert iv.issue[4].startswith("gap 0.170s > 0.050s")
    assert np.isnan(iv.poses.t[~iv.ok]).all()


def test_gap_exactly_max_gap_is_allowed():
    iv = interpolate(track([0.0, 0.05]), at([0.025]), max_gap_s=0.05)
    assert iv.ok[0]


@pytest.mark.parametrize("n", [1, 7])
def test_vectorised_shapes(n):
    iv = interpolate(track([0.0, 0.01]), at(np.full(n, 0.005)), 0.05)
    assert iv.poses.t.shape == (n, 3) and iv.poses.q.shape == (n, 4) and iv.ok.shape == (n,)
