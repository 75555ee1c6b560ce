"""ServoLoop: the 1 kHz tick (observer + controller + velocity integration), [P] Sec. IV.

The robot is simulated here as an ideal velocity-controlled free camera: each tick the
loop receives the exact features of the current pose and the velocity the camera is
moving with, returns ``q_dot_cmd`` and the camera moves with it for one tick (exact
exponential map).
"""

from __future__ import annotations

import numpy as np
import pytest

from conftest import critically_damped, offset_pose, q_free, square_scene
from vsasfm.control import Gains, Phase, SecondOrderController, classical_law, task_kinematics
from vsasfm.estimation.observer import ActiveSfMObserver
from vsasfm.geometry import se3_exp
from vsasfm.loop import ServoLoop
from vsasfm.robots.free import FreeCamera

DT = 1e-3
FREE = FreeCamera()


def simulate(loop, sc, M0, t_end, frame_every=1, dt=DT):
    """Run the loop on an ideal free camera; returns a list of per-tick records."""
    M = np.array(M0, float)
    qd = np.zeros(6)
    log = []
    s_last = None
    for k in range(int(round(t_end / dt)) + 1):
        t = k * dt
        s, chi = sc.features(M)
        meas = s if k % frame_every == 0 else None
        if meas is not None:
            s_last = s
        out = loop.tick(t, meas, q_free(M), qd, chi_true=chi)
        log.append(
            {
                "t": t,
                "out": out,
                "s": s,
                "chi": chi,
                "s_last": s_last,
                "M": M.copy(),
                "qd": qd.copy(),
            }
        )
        assert np.all(np.isfinite(out.q_ddot)) and np.all(np.isfinite(out.q_dot_cmd))
        qd = np.array(out.q_dot_cmd, float)
        M = M @ se3_exp(qd * dt)
    return log


def classical_loop(sc, **kw):
    return ServoLoop(FREE, sc.s_star, SecondOrderController(strategy="classical"), **kw,
        profile="paper")


# ----------------------------------------------------------------------------- closed loop
def test_classical_true_depth_follows_closed_form():
    """Exact features every tick at 1 kHz, true depths, (9): nu(t) = nu0 (1 + 0.4 t) e^-0.4t.

    The displacement is along / about the optical axis so that e stays in range(J) and
    (13) holds exactly in continuous time; the residual is the 1 kHz discretization.
    """
    sc = square_scene()
    loop = classical_loop(sc, depth_source="true")
    log = simulate(loop, sc, offset_pose(sc, [0.0, 0.0, -0.25], [0.0, 0.0, 0.6]), 2.5)
    t = np.array([r["t"] for r in log])
    nu = np.array([r["out"].diagnostics.nu for r in log])
    np.testing.assert_allclose(nu, critically_damped(nu[0], 0.0, t), atol=1e-3 * nu[0])
    assert all(r["out"].phase == Phase.CLASSICAL for r in log)
    assert all(r["out"].measured for r in log)
    # nu decreases monotonically (critically damped from rest)
    assert np.all(np.diff(nu) <= 0.0)
    # the command is the Euler integral of the returned accelerations
    for a, b in zip(log[100:110], log[101:111], strict=True):
        np.testing.assert_allclose(b["out"].q_dot_cmd, a["out"].q_dot_cmd + DT * a["out"].q_ddot)


def test_classical_true_depth_generic_pose_converges():
    sc = square_scene()
    loop = classical_loop(sc, depth_source="true")
    log = simulate(loop, sc, offset_pose(sc, [0.04, -0.03, -0.1], [0.1, -0.08, 0.3]), 2.0)
    t = np.array([r["t"] for r in log])
    nu = np.array([r["out"].diagnostics.nu for r in log])
    # m = 8 > n = 6: only approximately (13); still close to the ideal norm behaviour
    assert np.max(np.abs(nu - critically_damped(nu[0], 0.0, t))) < 0.05 * nu[0]


def test_observer_estimate_moves_towards_true_depth():
    """Classical law with the observer's chi_hat (case 2): the estimate improves."""
    sc = square_scene()
    loop = classical_loop(sc, depth_source="observer", z_hat0=0.8)
    log = simulate(loop, sc, offset_pose(sc, [0.12, -0.1, -0.05], [0.0, 0.0, 0.1]), 2.0)
    z = np.array([np.linalg.norm(r["chi"] - r["out"].chi_hat) for r in log])
    assert z[-1] < 0.75 * z[0]
    assert np.all(np.diff(z[len(z) // 2 :]) < 0.0)
    np.testing.assert_allclose(log[0]["out"].chi_hat, 1.0 / 0.8)
    # the controller used chi_hat: its first command equals (9) evaluated on chi_hat
    r = log[1]
    tk = task_kinematics(
        r["s"], r["out"].chi_hat, q_free(r["M"]), r["out"].q_dot_cmd, FREE, sc.s_star
    )
    # (chi_hat of the output is the state after this tick's observer step)
    np.testing.assert_allclose(r["out"].q_ddot, classical_law(tk, Gains()), rtol=1e-12)


def test_predictor_between_frames():
    """Camera at 30 Hz (s_meas = None in between): the loop predicts s_bar with the model;
    with a good depth estimate the prediction is far better than holding the last frame."""
    sc = square_scene()
    M0 = offset_pose(sc, [0.05, -0.04, -0.15], [0.1, -0.05, 0.3])
    Z0 = 1.0 / sc.features(M0)[1]
    loop = classical_loop(sc, depth_source="observer", z_hat0=Z0)
    log = simulate(loop, sc, M0, 1.5, frame_every=33)
    measured = np.array([r["out"].measured for r in log])
    assert measured.sum() == len(range(0, len(log), 33))
    assert measured[0] and not measured[1] and measured[33]
    pred_err = max(np.abs(r["out"].s_bar - r["s"]).max() for r in log)
    hold_err = max(np.abs(r["s_last"] - r["s"]).max() for r in log)
    assert pred_err < 1e-4
    assert pred_err < 0.05 * hold_err
    for r in log:
        if r["out"].measured:
            np.testing.assert_array_equal(r["out"].s_bar, r["s"])
    # the estimate stays on the truth and the task behaves as with every-tick frames
    z = max(np.linalg.norm(r["chi"] - r["out"].chi_hat) for r in log)
    assert z < 1e-2
    t = np.array([r["t"] for r in log])
    nu = np.array([r["out"].diagnostics.nu for r in log])
    assert np.max(np.abs(nu - critically_damped(nu[0], 0.0, t))) < 0.05 * nu[0]


def test_predictor_true_depth_multirate_tracks_closed_form():
    sc = square_scene()
    loop = classical_loop(sc, depth_source="true")
    log = simulate(loop, sc, offset_pose(sc, [0.0, 0.0, -0.25], [0.0, 0.0, 0.6]), 2.0, 33)
    t = np.array([r["t"] for r in log])
    nu = np.array([r["out"].diagnostics.nu for r in log])
    np.testing.assert_allclose(nu, critically_damped(nu[0], 0.0, t), atol=2e-2 * nu[0])


def test_three_phase_loop_phases_are_monotone_and_nu_follows_eq12():
    """Full strategy with true depths: phases only increase and, until phase 3, nu(t)
    follows the ideal norm dynamics (12)."""
    sc = square_scene()
    loop = ServoLoop(FREE, sc.s_star, SecondOrderController(), depth_source="true", profile="paper")
    log = simulate(loop, sc, offset_pose(sc, [0.03, -0.03, -0.08], [0.05, -0.05, 0.15]), 5.0)
    t = np.array([r["t"] for r in log])
    nu = np.array([r["out"].diagnostics.nu for r in log])
    ph = np.array([int(r["out"].phase) for r in log])
    assert ph[0] == 1 and ph[-1] == 3
    assert np.all(np.diff(ph) >= 0)
    k3 = int(np.argmax(ph == 3))
    assert nu[k3] < Gains().nu_T <= nu[k3 - 1]
    ref = critically_damped(nu[0], 0.0, t)
    np.testing.assert_allclose(nu[:k3], ref[:k3], atol=1e-3 * nu[0])
    # e and e_dot aligned at the switch (Lemma 1.1): no jump of nu afterwards
    assert np.max(np.abs(nu - ref)) < 5e-3 * nu[0]


def test_depth_source_desired_uses_chi_star():
    sc = square_scene()
    loop = classical_loop(sc, depth_source="desired", chi_star=sc.chi_star)
    M = offset_pose(sc, [0.04, -0.03, -0.1], [0.1, -0.08, 0.3])
    s, chi = sc.features(M)
    qd = np.array([0.01, 0.0, 0.02, 0.0, -0.01, 0.0])
    loop.reset(0.0, s, q_free(M), qd)
    out = loop.tick(0.0, s, q_free(M), qd)
    tk = task_kinematics(s, sc.chi_star, q_free(M), qd, FREE, sc.s_star)
    np.testing.assert_allclose(out.q_ddot, classical_law(tk, Gains()), rtol=1e-12)
    np.testing.assert_allclose(out.q_dot_cmd, qd)


def test_velocity_feedback_measured_uses_given_q_dot():
    sc = square_scene()
    M = offset_pose(sc, [0.04, -0.03, -0.1], [0.1, -0.08, 0.3])
    s, chi = sc.features(M)
    qd = np.array([0.01, 0.0, 0.02, 0.0, -0.01, 0.0])
    loop = classical_loop(sc, depth_source="true", velocity_feedback="measured")
    out = loop.tick(0.0, s, q_free(M), qd, chi_true=chi)
    tk = task_kinematics(s, chi, q_free(M), qd, FREE, sc.s_star)
    np.testing.assert_allclose(out.q_ddot, classical_law(tk, Gains()), rtol=1e-12)
    # commanded feedback starts from rest on the first tick
    loop2 = classical_loop(sc, depth_source="true")
    out2 = loop2.tick(0.0, s, q_free(M), qd, chi_true=chi)
    tk0 = task_kinematics(s, chi, q_free(M), np.zeros(6), FREE, sc.s_star)
    np.testing.assert_allclose(out2.q_ddot, classical_law(tk0, Gains()), rtol=1e-12)


def test_repeated_time_is_a_no_op_step():
    sc = square_scene()
    loop = classical_loop(sc, depth_source="true")
    M = offset_pose(sc, [0.04, -0.03, -0.1], [0.1, -0.08, 0.3])
    s, chi = sc.features(M)
    a = loop.tick(0.0, s, q_free(M), np.zeros(6), chi_true=chi)
    b = loop.tick(0.0, s, q_free(M), np.zeros(6), chi_true=chi)
    np.testing.assert_allclose(a.q_ddot, b.q_ddot)
    np.testing.assert_allclose(a.chi_hat, b.chi_hat)


# ----------------------------------------------------------------------------- bad input
def test_bad_constructor_inputs():
    sc = square_scene()
    cases = [
        (lambda: ServoLoop(FREE, sc.s_star[:, :1], profile="paper"), "s_star"),
        (lambda: ServoLoop(FREE, np.full((4, 2), np.nan), profile="paper"), "s_star"),
        (lambda: ServoLoop(FREE, sc.s_star, z_hat0=0.0, profile="paper"), "z_hat0"),
        (lambda: ServoLoop(FREE, sc.s_star, z_hat0=-0.2, profile="paper"), "z_hat0"),
        (lambda: ServoLoop(FREE, sc.s_star, z_hat0=np.nan, profile="paper"), "z_hat0"),
        (lambda: ServoLoop(FREE, sc.s_star, z_hat0=[0.2, 0.3], profile="paper"), "z_hat0"),
        (lambda: ServoLoop(FREE, sc.s_star, depth_source="oracle",
            profile="paper"), "depth_source"),
        (lambda: ServoLoop(FREE, sc.s_star, depth_source="desired", profile="paper"), "chi_star"),
        (
            lambda: ServoLoop(FREE, sc.s_star, depth_source="desired", chi_star=-sc.chi_star,
                profile="paper"),
            "chi_star",
        ),
        (lambda: ServoLoop(FREE, sc.s_star, chi_star=sc.chi_star[:3], profile="paper"), "chi_star"),
        (lambda: ServoLoop(FREE, sc.s_star, velocity_feedback="estimated",
            profile="paper"), "velocity_feedback"),
    ]
    for call, name in cases:
        with pytest.raises(ValueError, match=rf"^{name}\b"):
            call()


def test_bad_tick_inputs():
    sc = square_scene()
    M = offset_pose(sc, [0.04, -0.03, -0.1], [0.1, -0.08, 0.3])
    s, chi = sc.features(M)
    q = q_free(M)
    z = np.zeros(6)
    loop = classical_loop(sc, depth_source="true")
    with pytest.raises(ValueError, match=r"^s_meas\b"):
        loop.tick(0.0, None, q, z, chi_true=chi)
    loop.tick(0.0, s, q, z, chi_true=chi)
    cases = [
        (lambda: loop.tick(-1.0, s, q, z, chi_true=chi), "t"),
        (lambda: loop.tick(np.nan, s, q, z, chi_true=chi), "t"),
        (lambda: loop.tick(1e-3, s, q, z[:5], chi_true=chi), "q_dot"),
        (lambda: loop.tick(1e-3, s, q, np.full(6, np.nan), chi_true=chi), "q_dot"),
        (lambda: loop.tick(1e-3, s[:3], q, z, chi_true=chi), "s_meas"),
        (lambda: loop.tick(1e-3, np.full((4, 2), np.nan), q, z, chi_true=chi), "s_meas"),
        (lambda: loop.tick(1e-3, s, q, z), "chi_true"),
        (lambda: loop.tick(1e-3, s, q, z, chi_true=-chi), "chi_true"),
        (lambda: loop.tick(1e-3, s, q, z, chi_true=chi[:2]), "chi_true"),
        (lambda: loop.tick(1e-3, s, q[:6], z, chi_true=chi), "q"),
        (lambda: loop.tick(1e-3, s, q, z, chi_true=chi, meas_delay=-0.01), "meas_delay"),
        (lambda: loop.tick(1e-3, s, q, z, chi_true=chi, meas_delay=np.nan), "meas_delay"),
    ]
    for call, name in cases:
        with pytest.raises(ValueError, match=rf"^{name}\b"):
            call()
    # the loop is still usable after rejected inputs
    out = loop.tick(1e-3, s, q, z, chi_true=chi)
    assert np.all(np.isfinite(out.q_ddot))


def test_rejected_tick_leaves_the_loop_unchanged():
    """A tick that raises ValueError must not advance the observer, the predictor or the
    velocity command (else the next valid tick integrates the same interval twice)."""
    sc = square_scene()
    M = offset_pose(sc, [0.04, -0.03, -0.1], [0.1, -0.08, 0.3])
    s, chi = sc.features(M)
    q = q_free(M)
    qd = np.array([0.02, -0.01, 0.03, 0.05, 0.0, -0.04])

    def fresh():
        lp = ServoLoop(FREE, sc.s_star, SecondOrderController(strategy="classical"), z_hat0=0.3,
            profile="paper")
        lp.tick(0.0, s, q, qd)
        return lp

    ref = fresh().tick(1e-2, None, q, qd)
    loop = fresh()
    for bad in (
        lambda: loop.tick(1e-2, s[:3], q, qd),
        lambda: loop.tick(1e-2, None, q[:6], qd),
        lambda: loop.tick(1e-2, np.full((4, 2), np.nan), q, qd),
    ):
        with pytest.raises(ValueError):
            bad()
    out = loop.tick(1e-2, None, q, qd)
    np.testing.assert_array_equal(out.q_dot_cmd, ref.q_dot_cmd)
    np.testing.assert_array_equal(out.q_ddot, ref.q_ddot)
    np.testing.assert_array_equal(out.chi_hat, ref.chi_hat)
    np.testing.assert_array_equal(out.s_bar, ref.s_bar)
    assert np.any(out.q_dot_cmd != 0.0)
    # the returned command is a copy: mutating it does not touch the loop
    out.q_dot_cmd[:] = 1e3
    assert np.all(np.abs(loop.tick(1e-2, None, q, qd).q_dot_cmd) < 1.0)


def test_observer_is_configurable():
    sc = square_scene()
    obs = ActiveSfMObserver(alpha=500.0, integrator="rk4")
    loop = ServoLoop(FREE, sc.s_star, SecondOrderController(), observer=obs, profile="paper")
    assert loop.observer is obs
    assert loop.n_points == 4


def test_readme_own_loop_example_runs_and_converges():
    """The README's "own 1 kHz loop" example (examples/own_loop.py) is real and converges."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "examples" / "own_loop.py"
    spec = importlib.util.spec_from_file_location("own_loop", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.main(duration_s=12.0) < 0.1


@pytest.mark.slow
def test_own_robot_example_runs_and_converges():
    """examples/own_robot.py: a user's robot class, a 6-point target, given kinematics and
    the standalone estimator, all converging."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "examples" / "own_robot.py"
    spec = importlib.util.spec_from_file_location("own_robot", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = mod.main()
    assert out["nu_ratio"] < 0.01
    assert out["z_ratio"] < 0.01
    assert out["tick_nu_2s"] < out["nu0"]
    assert out["depth_err_m"] < 5e-3


def test_warmup_loads_the_tick_and_changes_nothing():
    """``warmup()`` leaves the loop's state and output untouched, and every kernel the tick
    calls is loaded afterwards (nothing left to load or compile at the first tick)."""
    from vsasfm.core import kernels as K
    from vsasfm.robots import Afma6

    robot = Afma6()
    s_star = np.array([[-0.1, -0.1], [0.1, -0.1], [0.1, 0.1], [-0.1, 0.1]])
    loop = ServoLoop(robot, s_star, SecondOrderController(Gains(), "three_phase"))
    xs, out = loop.state_vector.copy(), loop.last_output.q_ddot.copy()
    loop.warmup()
    np.testing.assert_array_equal(loop.state_vector, xs)
    np.testing.assert_array_equal(loop.last_output.q_ddot, out)
    for kern in (K.loop_tick, K.loop_reset_core, K.camera_jacobian):
        assert kern.signatures, kern
    q = np.array([0.0, -0.1, 0.4, 0.0, 0.15, 0.0])
    n_sig = len(K.loop_tick.signatures)
    loop.tick(0.0, s_star * 1.1, q, np.zeros(6))
    assert len(K.loop_tick.signatures) == n_sig  # the tick compiled no new specialization


def test_reset_outside_the_joint_limits_warns_and_starts_there(caplog) -> None:
    """A real arm may report a joint slightly past its limits: ``reset`` keeps the start
    (no refusal) and says so on the ``vsasfm`` logger, naming the joint and by how much;
    inside the limits, nothing is said."""
    import logging

    from vsasfm.robots.afma6 import Afma6

    robot = Afma6()
    sc = square_scene()
    q_in = 0.5 * (robot.q_min + robot.q_max)
    loop = ServoLoop(robot, sc.s_star, profile="paper")
    s0 = sc.s_star + 0.01
    with caplog.at_level(logging.WARNING, logger="vsasfm"):
        loop.reset(0.0, s0, q_in)
    assert not [r for r in caplog.records if "limits" in r.getMessage()]
    q_out = q_in.copy()
    q_out[4] = robot.q_min[4] - 0.002
    with caplog.at_level(logging.WARNING, logger="vsasfm"):
        loop.reset(0.0, s0, q_out)
    msgs = [r.getMessage() for r in caplog.records if "limits" in r.getMessage()]
    assert len(msgs) == 1 and "joint 4" in msgs[0] and "0.002 past its limits" in msgs[0]
    out = loop.tick(0.001, s0, q_out, np.zeros(6))
    assert np.all(np.isfinite(out.q_dot_cmd))  # the loop runs from there
