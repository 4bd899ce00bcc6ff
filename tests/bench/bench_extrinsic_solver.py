"""The extrinsic bundle adjustment: the hand-written Levenberg-Marquardt vs scipy.optimize.least_squares.

    .venv/bin/pytest -m bench tests/bench/bench_extrinsic_solver.py -s

Same problems (simulate_extrinsic_views: corners 0.3 px, MoCap 0.2 mm / 0.1 deg, seeds 0-4, 10 and 30
stations), same start (the hand-eye initialisation), same residuals, Jacobian and Huber loss (delta 3);
only the minimiser differs. Reports the time ratio (measured side by side, best of 3), the final
robust cost and the error of X against the truth. The table is in docs/calibration.md.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.optimize import least_squares

from pointdata.calibrate import extrinsic, parse_board
from pointdata.calibrate.extrinsic import ExtrinsicConfig, _handeye_init, _refine
from pointdata.calibrate.geometry import rotation_angle_deg
from pointdata.synth.calibration import CalibSynthConfig, simulate_extrinsic_views
from tests.bench.timing import best_of

pytestmark = pytest.mark.bench

HUBER = 3.0


def _cost(r: np.ndarray) -> float:
    a = np.abs(r)
    return float(np.sum(np.where(a <= HUBER, 0.5 * r * r, HUBER * (a - 0.5 * HUBER))))


def scipy_trf(fun, jac, x0, *, huber: float = HUBER, iters: int = 50):
    """The same contract as extrinsic._levenberg_marquardt: (x, J at x, residuals at x)."""
    res = least_squares(fun, x0, jac=jac, loss="huber", f_scale=huber, method="trf", x_scale="jac")
    return res.x, jac(res.x), fun(res.x)


def _run(views, spec, cam, solver):
    A = np.stack([v.A for v in views])
    B = np.stack([v.B for v in views])
    X0, Z0 = _handeye_init(A, B, spec, views, cam)
    calls = {"fun": 0}
    orig = extrinsic._levenberg_marquardt

    def counted(fun, jac, x0, **kw):
        def f(x):
            calls["fun"] += 1
            return fun(x)
        x, J, r = solver(f, jac, x0, **kw)
        out["cost"] = _cost(r)
        return x, J, r

    out: dict = {}
    extrinsic._levenberg_marquardt = counted
    try:
        X, Z, _, _ = _refine(views, spec, cam, X0, Z0, False, ExtrinsicConfig())
    finally:
        extrinsic._levenberg_marquardt = orig
    return X, out["cost"], calls["fun"]


def test_lm_vs_least_squares():
    cfg0 = CalibSynthConfig()
    cam, spec = cfg0.camera, parse_board(cfg0.board)
    print("\n| stations | solver | time (ratio to hand-written LM) | robust cost | X err mm | X err deg | residual evals |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for n in (10, 30):
        rows = {"hand-written LM": [], "scipy least_squares (trf)": []}
        for s in range(5):
            cfg = replace(cfg0, seed=s, extrinsic_stations=n, mocap_noise_mm=0.2, mocap_noise_deg=0.1)
            views, truth = simulate_extrinsic_views(spec, cfg, np.random.default_rng(s), corner_noise_px=0.3)
            for name, solver in (("hand-written LM", extrinsic._levenberg_marquardt),
                                 ("scipy least_squares (trf)", scipy_trf)):
                X, cost, nfev = _run(views, spec, cam, solver)
                t = best_of(lambda: _run(views, spec, cam, solver), repeat=3)
                rows[name].append((t, cost, 1000 * np.linalg.norm(X[:3, 3] - truth["X"][:3, 3]),
                                   rotation_angle_deg(X[:3, :3].T @ truth["X"][:3, :3]), nfev))
        base = np.array([r[0] for r in rows["hand-written LM"]])
        for name, r in rows.items():
            a = np.array(r)
            ratio = a[:, 0] / base
            print(f"| {n} | {name} | {ratio.mean():.2f} (min {ratio.min():.2f}, max {ratio.max():.2f}) | "
                  f"{a[:, 1].mean():.2f} | {a[:, 2].mean():.3f} | {a[:, 3].mean():.4f} | {a[:, 4].mean():.0f} |")
