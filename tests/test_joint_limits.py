"""Joint limits: the avoidance term in the null space of (10), the QP of
``control.limits = "qp"``, the acceleration limits and their configuration."""

from __future__ import annotations

import numpy as np
import pytest

from vsasfm.control.gains import Gains, pack_gains
from vsasfm.control.laws import task_kinematics
from vsasfm.control.limits import JointLimitAvoidance
from vsasfm.control.qp import LimitQP
from vsasfm.core import kernels as K
from vsasfm.core.pack import strategy_code
from vsasfm.robots import Afma6
from vsasfm.robots.afma6 import AFMA6_A_MAX, AFMA6_V_MAX
from vsasfm.sim.config import ConfigError, load
from vsasfm.sim.scene import build_scene
from vsasfm.sim.simulator import simulate

LO = np.array([-1.0, -2.0, 0.0])
HI = np.array([1.0, 2.0, 0.5])
AMAX = np.array([2.0, 4.0, 1.0])
JL = np.array([100.0, 0.1, 0.05])


def _lims(amax=AMAX, lo=LO, hi=HI):
    return np.ascontiguousarray(np.stack([amax, lo, hi]))


def _term(q, qd, jl=JL, lims=None):
    out = np.zeros(q.shape[0])
    w = K.joint_limit_term_into(q, qd, jl, _lims() if lims is None else lims, out)
    return out, w


# ----------------------------------------------------------------------------- the term
def test_avoidance_is_exactly_zero_away_from_the_limits():
    rng = np.random.default_rng(0)
    w = HI - LO
    for _ in range(200):
        q = rng.uniform(LO + 0.11 * w, HI - 0.11 * w)
        qd = rng.uniform(-0.05, 0.05, 3)  # too slow to widen the zones past 0.11 w
        out, wmax = _term(q, qd)
        assert wmax == 0.0
        assert np.all(out == 0.0)
    out, wmax = _term(np.array([0.99, 1.99, 0.49]), np.zeros(3), jl=np.array([0.0, 0.1, 0.05]))
    assert wmax == 0.0 and np.all(out == 0.0)  # k_jl = 0: off


@pytest.mark.parametrize("j", [0, 1, 2])
def test_avoidance_pushes_each_joint_away_from_its_limit(j):
    w = HI - LO
    mid = 0.5 * (LO + HI)
    for side, sign in ((LO[j] + 0.02 * w[j], 1.0), (HI[j] - 0.02 * w[j], -1.0)):
        q = mid.copy()
        q[j] = side
        out, wmax = _term(q, np.zeros(3))
        assert wmax == 1.0  # inside the full-strength zone
        assert np.sign(out[j]) == sign
        assert np.all(np.delete(out, j) == 0.0)
        assert abs(out[j]) <= 0.5 * AMAX[j] + 1e-15  # saturated at a_max / 2


def test_moving_towards_a_limit_widens_the_zone():
    q = 0.5 * (LO + HI)
    q[0] = LO[0] + 0.15 * (HI[0] - LO[0])  # outside the static zone (rho = 0.1)
    out, w = _term(q, np.array([0.0, 0.0, 0.0]))
    assert w == 0.0
    out, w = _term(q, np.array([-1.0, 0.0, 0.0]))  # braking distance 1 / (2 * 1) = 0.5
    assert w > 0.0 and out[0] > 0.0
    out, w = _term(q, np.array([+1.0, 0.0, 0.0]))  # moving away: nothing
    assert w == 0.0 and out[0] == 0.0


def test_avoidance_is_c1_finite_differences():
    """The term of one joint along ``q`` through the activation border and the
    full-strength border: continuous, and its finite-difference slope continuous (0 at the
    activation border, where the term starts)."""
    w = HI[0] - LO[0]
    a_border = LO[0] + 0.1 * w
    f_border = LO[0] + 0.05 * w

    def f(x):
        q = np.array([x, 0.0, 0.25])
        return _term(q, np.zeros(3))[0][0]

    h = 1e-7
    for x0 in (a_border, f_border):
        left = (f(x0 - h) - f(x0 - 2 * h)) / h
        right = (f(x0 + 2 * h) - f(x0 + h)) / h
        assert abs(f(x0 + h) - f(x0 - h)) < 1e-4
        assert abs(left - right) < 1e-3 * max(1.0, abs(left))
    slope = (f(a_border - h) - f(a_border - 2 * h)) / h
    assert abs(slope) < 1e-3
    assert f(a_border + 1e-9) == 0.0
    # and along q_dot (the braking widening), at a point inside the zone
    q = np.array([LO[0] + 0.08 * w, 0.0, 0.25])

    def g(v):
        return _term(q, np.array([v, 0.0, 0.0]))[0][0]

    for v0 in (0.0, -0.3):
        left = (g(v0 - h) - g(v0 - 2 * h)) / h
        right = (g(v0 + 2 * h) - g(v0 + h)) / h
        assert abs(left - right) < 1e-3 * max(1.0, abs(left))


def _phase1_state():
    cfg = load(None, ['sensing.mode="ideal"'], profile="paper")
    scene = build_scene(cfg)
    robot = scene.robot
    q = np.array(scene.q0, dtype=np.float64)
    s, chi, _ = scene.features(robot.camera_pose(q))
    qd = np.array([0.01, -0.02, -0.05, 0.03, 0.01, -0.02])
    return scene, robot, q, np.ascontiguousarray(s), np.ascontiguousarray(chi), qd


def test_norm_dynamics_12_hold_with_the_avoidance():
    """Phase 1 with the avoidance on (every joint inside a zone): ``q_ddot`` changes, but
    ``J_nu q_ddot`` -- hence ``nu_ddot`` of (12) -- does not."""
    scene, robot, q, s, chi, qd = _phase1_state()
    JC = np.ascontiguousarray(robot.camera_jacobian(q))
    JCd = np.ascontiguousarray(robot.camera_jacobian_dot(q, qd))
    g = pack_gains(Gains())
    strat, _ = strategy_code(type("C", (), {"strategy": "three_phase", "skip_phase2": False}))
    s_star = np.ascontiguousarray(scene.s_star)
    lims = _lims(np.array(AFMA6_A_MAX), q - 0.01, q + 10.0)  # every joint 1 cm from q_min
    outs = []
    for jl in (np.zeros(3), np.array([100.0, 0.1, 0.05])):
        qdd, ph, diag = K.controller_eval(s, chi, qd, s_star, K.PHASE_NORM_ACTIVE, strat,
                                          False, g, JC, JCd, False, q, jl, lims)
        assert ph == K.PHASE_NORM_ACTIVE
        outs.append((qdd, diag))
    (q0, d0), (q1, d1) = outs
    assert d0[K.D_JLW] == 0.0 and d1[K.D_JLW] == 1.0
    dq = q1 - q0
    assert np.linalg.norm(dq) > 1e-2  # the avoidance acts
    tk = task_kinematics(s, chi, q, qd, robot, s_star)
    J_nu = tk.e @ tk.J / np.linalg.norm(tk.e)
    assert abs(J_nu @ dq) < 1e-9 * np.linalg.norm(J_nu) * np.linalg.norm(dq)


# ----------------------------------------------------------------------------- the QP
def _qp(n=6, seed=0):
    rng = np.random.default_rng(seed)
    lo = -rng.uniform(0.3, 1.0, n)
    hi = rng.uniform(0.3, 1.0, n)
    vmax = rng.uniform(0.2, 0.6, n)
    amax = rng.uniform(0.5, 2.0, n)
    return LimitQP(lo, hi, vmax, amax, 1e-3, 1e-2, margin=0.01), rng


def test_qp_respects_every_bound_on_random_states():
    qp, rng = _qp()
    n = qp.n
    out = np.empty(n)
    w = qp.q_hi - qp.q_lo
    for _ in range(300):
        q = rng.uniform(qp.q_lo + 0.011 * w, qp.q_hi - 0.011 * w)
        v = rng.uniform(-1.0, 1.0, n) * qp.v_max
        J = rng.standard_normal((8, n))
        a_law = rng.standard_normal(n) * 5.0
        lo, up = (x.copy() for x in qp.bounds(q, v))
        qp.solve(a_law, J if rng.uniform() < 0.7 else None, q, v, out)
        assert np.all(out >= lo) and np.all(out <= up)
        assert np.all(np.abs(out) <= qp.a_max * (1 + 1e-12))
        v1 = v + 1e-3 * out
        # velocity bound, and the braking bound: the joint can still stop before its
        # (margin-shrunk) limit with half its acceleration budget, unless the state was
        # already past it (then it brakes at a_max)
        feasible = (lo < up) | (np.abs(lo) < qp.a_max)
        assert np.all((np.abs(v1) <= qp.v_max * (1 + 1e-9)) | ~feasible)
        lim_hi = qp.q_hi - qp.margin * (qp.q_hi - qp.q_lo)
        stop = v1 * np.abs(v1) / (2 * 0.5 * qp.a_max)
        ok = (np.maximum(v1, 0) ** 2 / qp.a_max <= (lim_hi - q) * (1 + 1e-9) + 1e-12)
        assert np.all(ok | (np.abs(out + qp.a_max) < 1e-12) | (stop <= 0))


def test_qp_matches_law_9_when_no_bound_is_active_and_is_optimal_otherwise():
    from scipy.optimize import lsq_linear

    qp, rng = _qp(seed=1)
    n = qp.n
    out = np.empty(n)
    inside = active = 0
    for _ in range(200):
        q = 0.5 * (qp.q_lo + qp.q_hi) + rng.uniform(-0.05, 0.05, n)
        v = rng.uniform(-0.5, 0.5, n) * qp.v_max
        J = rng.standard_normal((8, n))
        a_law = rng.standard_normal(n) * rng.choice([0.05, 3.0])
        lo, up = (x.copy() for x in qp.bounds(q, v))
        moved = qp.solve(a_law, J, q, v, out)
        if np.all((a_law >= lo) & (a_law <= up)):
            inside += 1
            assert not moved
            np.testing.assert_array_equal(out, a_law)  # (9) itself, bit for bit
        else:
            active += 1
            assert moved
            eps = LimitQP.EPS_REL * np.trace(J.T @ J) / n
            A = np.vstack([J, np.sqrt(eps) * np.eye(n)])
            b = np.concatenate([J @ a_law, np.sqrt(eps) * a_law])
            ref = lsq_linear(A, b, bounds=(lo, up), method="bvls", tol=1e-14).x
            cost = np.sum((A @ out - b) ** 2)
            cost_ref = np.sum((A @ ref - b) ** 2)
            assert cost <= cost_ref * (1 + 1e-6) + 1e-12
    assert inside > 20 and active > 20


# ----------------------------------------------------------------------------- runs
def test_default_run_never_enters_the_avoidance_zone():
    a = simulate(load(None, ["run.duration_s=8.0"], profile="paper"))
    b = simulate(load(None, ["run.duration_s=8.0", 'control.joint_limits="off"'], profile="paper"))
    assert np.all(a.trace["jl_weight"] == 0.0)
    for c in a.trace:
        np.testing.assert_array_equal(a.trace[c], b.trace[c])


#: A start of the wide sweep (configs/sweeps/wide.toml, pose 2): 139 deg about the optical
#: axis; law (9) retreats the camera until the gantry's vertical axis ends (joint 2 at
#: t = 2.6 s); under the QP it rides the limits and converges.
WIDE_POSE_2 = ["scene.init_translation_m=[-0.13609111330184603, -0.17059344991920922, "
               "-0.1924650192174041]",
               "scene.init_rotation_deg=[20.405561508228303, 19.43285244120309, "
               "138.59092519800794]",
               'sensing.mode="camera"', "sensing.noise_px=0.5", "run.seed=3696874065",
               "run.stop_nu=0.005", 'run.case="case0"']


def test_a_start_that_hit_a_joint_limit_converges_under_the_qp():
    before = simulate(load(None, WIDE_POSE_2, profile="paper"))
    assert before.summary["end_reason"] == "joint_limit"
    assert "joint(s) [2]" in before.summary["end_detail"]
    after = simulate(load(None, [*WIDE_POSE_2, 'control.limits="qp"'], profile="paper"))
    assert after.summary["end_reason"] == "converged"
    assert after.extras["qp_active_ticks"] > 0
    robot = Afma6()
    lo, hi = robot.joint_limits()
    q = np.stack([after.trace[f"q{j}"] for j in range(6)], axis=1)
    assert np.all(q >= lo) and np.all(q <= hi)
    qd = np.stack([after.trace[f"qd{j}"] for j in range(6)], axis=1)
    assert np.all(np.abs(qd) <= np.array(AFMA6_V_MAX) * (1 + 1e-9))


def test_a_poor_depth_prior_completes_within_the_limits():
    """``scene.z_hat0_m = 0.05``: without limits and without the guard of (10) the command
    reaches 8 m/s and the run ends in a numerical fault at 3.8 s (with the guard, on by
    default, it hands over to (9) and ends at a joint limit at 4.2 s instead); with the
    gantry's limits it is slower and converges."""
    nolim = ["scene.z_hat0_m=0.05", 'robot.velocity_limits="off"',
             'robot.acceleration_limits="off"']
    free = simulate(load(None, [*nolim, "gains.mu_guard=0.0"], profile="paper"))
    assert free.summary["end_reason"] == "numerical_fault"
    guarded = simulate(load(None, nolim, profile="paper")).summary
    assert guarded["end_reason"] == "joint_limit" and guarded["singular_switches"] == 1
    r = simulate(load(None, ["scene.z_hat0_m=0.05"], profile="paper"))
    s = r.summary
    assert s["end_reason"] == "completed"
    assert r.trace["nu"][-1] < 0.01 * s["nu0"]
    assert s["acceleration_saturations"] > 0 and s["acceleration_scale_min"] < 1.0
    qd = np.stack([r.trace[f"qd{j}"] for j in range(6)], axis=1)
    assert np.all(np.abs(qd) <= np.array(AFMA6_V_MAX) * (1 + 1e-12))


def test_acceleration_limits_bound_the_command():
    amax = np.array([0.05, 0.05, 0.05, 0.1, 0.1, 0.1])
    cfg = load(None, ["run.duration_s=3.0", 'sensing.mode="ideal"'], profile="paper")
    r = simulate(cfg, scene=build_scene(cfg, robot=Afma6(a_max=amax, v_max=None)))
    assert r.summary["acceleration_saturations"] > 0
    assert np.min(r.trace["acc_scale"]) < 1.0
    qd = np.stack([r.trace[f"qd{j}"] for j in range(6)], axis=1)
    step = np.abs(np.diff(qd[::10], axis=0))  # the 100 Hz command's increments
    assert np.all(step <= 0.01 * amax * (1 + 1e-9))
    off = simulate(load(None, ["run.duration_s=3.0", 'sensing.mode="ideal"',
                               'robot.acceleration_limits="off"'], profile="paper"),
                   scene=build_scene(cfg, robot=Afma6(a_max=amax, v_max=None)))
    assert off.summary["acceleration_saturations"] == 0


# ----------------------------------------------------------------------------- config
@pytest.mark.parametrize("sets, key", [
    (["control.jl_rho=0.6"], "control.jl_rho"),
    (["control.jl_rho=0.0"], "control.jl_rho"),
    (["control.jl_rho1=-0.1"], "control.jl_rho1"),
    (["control.jl_rho=0.1", "control.jl_rho1=0.2"], "control.jl_rho1"),
    (["control.jl_rho=0.1", "control.jl_rho1=0.1"], "control.jl_rho1"),
    (["control.k_jl=0.0"], "control.k_jl"),
    (['control.joint_limits="on"'], "control.joint_limits"),
    (['control.limits="clip"'], "control.limits"),
    (["control.qp_margin=0.5"], "control.qp_margin"),
    (['robot.acceleration_limits="strict"'], "robot.acceleration_limits"),
])
def test_bad_limit_settings_are_config_errors(sets, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        load(None, sets, profile="paper")


def test_bad_avoidance_parameters():
    with pytest.raises(ValueError, match="rho1"):
        JointLimitAvoidance(100.0, 0.1, 0.1)
    with pytest.raises(ValueError, match="rho"):
        JointLimitAvoidance(100.0, 0.5, 0.1)
    with pytest.raises(ValueError, match="k_jl"):
        JointLimitAvoidance(0.0, 0.1, 0.05)
    with pytest.raises(ValueError, match="a_max"):
        Afma6(a_max=[1.0, 1.0, 1.0, 1.0, 1.0, 0.0])


def test_qp_runs_on_the_stepped_engine_too():
    """The QP is in ServoLoop, so every engine has it (bit for bit against the fused loop:
    tests/test_hard_limits.py)."""
    r = simulate(load(None, ['control.limits="qp"', 'run.engine="reference"',
                             "run.duration_s=0.1"], profile="paper"))
    assert r.extras["engine"] == "stepped" and r.extras["qp_active_ticks"] == 0


def test_bench_reports_the_qp_step_with_its_baseline():
    pytest.importorskip("proxsuite")
    from vsasfm.bench import _bench_qp

    r = _bench_qp(1, n_states=5)
    assert r["qp_step_us"] > 0.0 and r["qp_check_us"] > 0.0
    assert r["qp_solve_us"] > 0.0 and r["qp_proxsuite_us"] > 0.0
    assert r["qp_step_cpu_us"] > 0.0 and r["qp_proxsuite_cpu_us"] > 0.0
