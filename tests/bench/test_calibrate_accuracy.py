"""Calibration accuracy against known truth under MoCap and corner noise (the table in docs/calibration.md).

Run: ``.venv/bin/pytest -m bench tests/bench/test_calibrate_accuracy.py -s`` (about a minute).
Geometry-level runs project the board exactly and add Gaussian noise (corners 0.3 px per axis, MoCap
0.2 mm per axis and 0.1 deg per rotation-vector axis, one MoCap sample per view); the rendered run
goes through images, the MCAP file and the detector.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pointdata.calibrate import axis_from_pointing, parse_board, pivot_calibration
from pointdata.calibrate.extrinsic import solve_extrinsic
from pointdata.calibrate.geometry import T_from_pose, rotation_angle_deg
from pointdata.calibrate.intrinsics import calibrate_views
from pointdata.geometry import angle_between_deg
from pointdata.synth.calibration import (
    CalibSynthConfig,
    pivot_poses,
    pointing_poses,
    simulate_extrinsic_views,
    simulate_intrinsic_views,
    track,
)
from pointdata.synth.rig import Rig

SEEDS = range(5)


def _fmt(e):
    e = np.asarray(e)
    return " | ".join(f"{m:.3g} / {x:.3g}" for m, x in zip(e.mean(0), e.max(0)))


@pytest.mark.bench
def test_accuracy_table():
    cfg0 = CalibSynthConfig()
    cam, spec = cfg0.camera, parse_board(cfg0.board)
    print("\nintrinsics (640x480, charuco 7x5), mean / max over 5 seeds")
    print("| views | corner noise px | fx err px | cx err px | cy err px | RMS px |")
    for n in (12, 30):
        for noise in (0.0, 0.3):
            errs = []
            for s in SEEDS:
                views = simulate_intrinsic_views(spec, cam, n, np.random.default_rng(s), corner_noise_px=noise)
                c = calibrate_views(views, spec, (cam.width, cam.height), max_views=60)
                errs.append((abs(c.camera.fx - cam.fx), abs(c.camera.cx - cam.cx), abs(c.camera.cy - cam.cy),
                             c.rms_px))
            print(f"| {n} | {noise} | {_fmt(errs)} |")
    print("\nextrinsic optical_in_camera_body (board_in_board_body unknown), mean / max over 5 seeds")
    print("| views | corner px | MoCap mm / deg | translation err mm | rotation err deg |")
    for n in (10, 30):
        for cn, mm, deg in ((0, 0, 0), (0.3, 0, 0), (0, 0.2, 0.1), (0.3, 0.2, 0.1)):
            errs = []
            for s in SEEDS:
                cfg = replace(cfg0, seed=s, extrinsic_stations=n, mocap_noise_mm=mm, mocap_noise_deg=deg)
                views, truth = simulate_extrinsic_views(spec, cfg, np.random.default_rng(s), corner_noise_px=cn)
                res = solve_extrinsic(views, spec, cam)
                X = T_from_pose(np.array(res.optical_in_camera_body.translation_m),
                                np.array(res.optical_in_camera_body.rotation_xyzw))
                errs.append((1000 * np.linalg.norm(X[:3, 3] - truth["X"][:3, 3]),
                             rotation_angle_deg(X[:3, :3].T @ truth["X"][:3, :3])))
            print(f"| {n} | {cn} | {mm} / {deg} | {_fmt(errs)} |")
    print("\nfingertip (6 s pivot, 6 s pointing at 120 Hz), mean / max over 5 seeds")
    print("| MoCap mm / deg | aim noise deg | offset err mm | axis err deg |")
    for mm, deg, aim in ((0, 0, 0), (0.2, 0.1, 0), (0.2, 0.1, 1.0)):
        errs = []
        for s in SEEDS:
            cfg = replace(cfg0, seed=s, mocap_noise_mm=mm, mocap_noise_deg=deg, pointing_noise_deg=aim)
            rng, rig = np.random.default_rng(s), Rig.from_seed(s)
            t, p, r = pivot_poses(cfg, rng, rig.fingertip_offset_m, np.array([0.4, 0.9, -0.2]))
            piv = pivot_calibration(track("f", t, p, r))
            t, pf, rf, tg = pointing_poses(cfg, rng, rig, np.array([2.5, 1.4, 0.6]))
            ax = axis_from_pointing(track("f", t, pf, rf), track("t", t, tg, Rotation.identity(len(t))),
                                    piv.fingertip_offset_m)
            errs.append((1000 * np.linalg.norm(np.array(piv.fingertip_offset_m) - rig.fingertip_offset_m),
                         float(angle_between_deg(np.array(ax.finger_axis), rig.finger_axis))))
        print(f"| {mm} / {deg} | {aim} | {_fmt(errs)} |")
