"""The standalone depth estimator (observer (2) + between-frames feature predictor)."""

from __future__ import annotations

import numpy as np
import pytest

from vsasfm.control.controller import SecondOrderController
from vsasfm.estimation import ActiveSfMObserver, DepthEstimator
from vsasfm.geometry import pose_from_tu, pose_inv
from vsasfm.loop import ServoLoop
from vsasfm.robots import FreeCamera

PTS = np.array([[-0.125, -0.125, 0.0], [0.125, -0.125, 0.0], [0.125, 0.125, 0.0],
                [-0.125, 0.125, 0.0], [0.0, 0.05, 0.08]])  # 5 points, one off the plane


def _hand_motion(t: float) -> np.ndarray:
    """A persistently exciting hand motion: lateral sweeps with some rotation (m/s, rad/s)."""
    return np.array([0.15 * np.sin(2.1 * t), 0.12 * np.cos(1.3 * t), 0.03 * np.sin(0.7 * t),
                     0.1 * np.sin(1.7 * t), -0.1 * np.cos(1.1 * t), 0.2 * np.sin(0.5 * t)])


def _run(est_or_loop, T=6.0, fps=30.0, noise_px=0.0, seed=0):
    """Move a free camera by hand from 0.6 m in front of PTS; feed features at ``fps``."""
    cam = FreeCamera()
    rng = np.random.default_rng(seed)
    q = cam.q_from_pose(pose_from_tu([0.0, 0.0, -0.6], [0.0, 0.0, 0.0]))
    dt = 1e-3
    n_ticks = int(round(T / dt))
    every = int(round(1.0 / (fps * dt)))
    errs = []
    for k in range(n_ticks + 1):
        t = k * dt
        cMw = pose_inv(cam.camera_pose(q))
        P = PTS @ cMw[:3, :3].T + cMw[:3, 3]
        s = P[:, :2] / P[:, 2:3]
        chi = 1.0 / P[:, 2]
        u = _hand_motion(t)
        meas = s + rng.normal(0.0, noise_px / 600.0, s.shape) if k % every == 0 else None
        if isinstance(est_or_loop, ServoLoop):
            chi_hat = est_or_loop.tick(t, meas if k else s, q, u).chi_hat
        else:
            chi_hat = est_or_loop.update(t, meas if k else s, u)
        errs.append(float(np.linalg.norm(chi - chi_hat)))
        q = cam.integrate(q, u, dt)
    return np.array(errs)


def test_estimator_converges_under_exciting_motion():
    err = _run(DepthEstimator(5, z_hat0=0.2))
    assert err[0] > 3.0  # chi(0) ~ 1.7, chi_hat(0) = 5
    assert err[-1] < 1e-2 * err[0]
    noisy = _run(DepthEstimator(5, z_hat0=0.2), noise_px=0.25)
    assert noisy[-1] < 0.05 * noisy[0]


def test_predictor_beats_holding_the_last_frame():
    """The between-frames predictor: the depth error ends far smaller than when the last
    frame is held (measured: ~300x on this motion)."""
    pred = _run(DepthEstimator(5, z_hat0=0.2))
    hold = _run(DepthEstimator(5, z_hat0=0.2, predict=False))
    ratio = np.mean(hold[-1000:]) / np.mean(pred[-1000:])
    assert ratio > 30.0, ratio


def test_estimator_matches_servo_loop_estimates():
    """Fed the same frames and twists, the estimator and ServoLoop's observer agree exactly
    (the loop's own commands are ignored: the camera is moved by hand)."""
    cam = FreeCamera()
    cMw = pose_inv(pose_from_tu([0.0, 0.0, -0.6], [0.0, 0.0, 0.0]))
    P = PTS @ cMw[:3, :3].T + cMw[:3, 3]
    s_star = P[:, :2] / P[:, 2:3]
    loop = ServoLoop(cam, s_star, SecondOrderController(), ActiveSfMObserver(), z_hat0=0.2,
        profile="paper")
    a = _run(loop, T=2.0)
    b = _run(DepthEstimator(5, z_hat0=0.2), T=2.0)
    np.testing.assert_array_equal(a, b)


def test_estimator_bad_input():
    with pytest.raises(ValueError, match="n_points"):
        DepthEstimator(0)
    with pytest.raises(ValueError, match="z_hat0"):
        DepthEstimator(3, z_hat0=-1.0)
    est = DepthEstimator(3)
    with pytest.raises(ValueError, match="s_meas"):
        est.update(0.0, None, np.zeros(6))
    s = np.zeros((3, 2))
    est.update(0.0, s, np.zeros(6))
    with pytest.raises(ValueError, match="t: time must not go backwards"):
        est.update(-1.0, None, np.zeros(6))
    with pytest.raises(ValueError, match="u"):
        est.update(1.0, None, np.zeros(5))
    with pytest.raises(ValueError, match="s_meas"):
        est.update(1.0, np.full((3, 2), np.nan), np.zeros(6))
    chi = est.chi_hat.copy()
    with pytest.raises(ValueError):
        est.update(1.0, None, np.full(6, np.inf))
    np.testing.assert_array_equal(est.chi_hat, chi)  # a rejected update changes nothing
    assert np.all(np.isfinite(est.depths))
