"""Second-order IBVS laws, active term, null-space vectors and switching ([P] Sec. III).

- finite-difference twins of J, J_dot, J_nu, J_nu_dot and of the active term's
  d sigma^2/dt = A q_ddot + b, on the free camera and on the Afma6 gantry (J_C_dot != 0);
- ViSP 3.5.0 reference values of the first-order law (5) and of the large projection
  operator;
- closed-loop properties on the free camera with true depths (RK4 on (pose, twist));
- singularities, switching strategy, bad input.
"""

from __future__ import annotations

import numpy as np
import pytest

from conftest import (
    critically_damped,
    load_visp,
    offset_pose,
    q_free,
    rk4_free_camera,
    square_scene,
    triangle_scene,
    visp_array,
)
from vsasfm.control import (
    Gains,
    Phase,
    SecondOrderController,
    SwitchingStrategy,
    active_term,
    alignment,
    classical_law,
    first_order_law,
    norm_jacobian,
    norm_law,
    norm_pinv_projector,
    r_active,
    r_align,
    r_blend,
    switching_lambda,
    task_kinematics,
)
from vsasfm.features.points import interaction_matrix, jacobian_s, jacobian_v, omega
from vsasfm.geometry import pose_from_tu
from vsasfm.robots.afma6 import Afma6
from vsasfm.robots.free import FreeCamera

G = Gains()
FREE = FreeCamera()


# ----------------------------------------------------------------------------- set-ups
def free_setup(rng=None):
    """Square scene, free camera at a generic pose with a generic twist."""
    sc = square_scene()
    M = offset_pose(sc, [0.04, -0.03, -0.12], [0.12, -0.08, 0.35])
    q = q_free(M)
    qd = np.array([0.03, -0.02, 0.04, 0.05, -0.08, 0.1])
    if rng is not None:
        qd = rng.uniform(-0.1, 0.1, size=6)
    return sc, FREE, q, qd


def afma6_setup(rng=None):
    """Square scene 0.6 m in front of the Afma6 camera at a generic configuration."""
    robot = Afma6()
    q = np.array([0.1, -0.05, 0.1, 0.3, 0.4, -0.2])
    wMo = robot.camera_pose(q) @ pose_from_tu([0.02, -0.01, 0.6], [0.1, -0.1, 0.05])
    sc = square_scene(wMo)
    # start away from the desired pose: move the joints a bit
    q = q + np.array([0.03, -0.02, -0.05, 0.05, -0.04, 0.2])
    qd = np.array([0.02, -0.03, 0.01, 0.1, -0.05, 0.15])
    if rng is not None:
        qd = rng.uniform(-0.1, 0.1, size=6)
    return sc, robot, q, qd


SETUPS = {"free": free_setup, "afma6": afma6_setup}


def tk_at(sc, robot, q, qd, s_star=None):
    s, chi = sc.features_q(robot, q)
    return task_kinematics(s, chi, q, qd, robot, sc.s_star if s_star is None else s_star)


def move(robot, q, qd, t):
    """Configuration after time t with constant q_dot."""
    return robot.integrate(q, qd, t)


# ----------------------------------------------------------------------------- FD twins
@pytest.mark.parametrize("which", ["free", "afma6"])
def test_task_jacobian_and_its_derivative_central_differences(which, rng):
    """e_dot = J q_dot, nu_dot = J_nu q_dot, and J_dot, J_nu_dot along q(t) with chi = true."""
    sc, robot, q, _ = SETUPS[which]()
    h = 1e-5
    for _ in range(3):
        qd = rng.uniform(-0.15, 0.15, size=6)
        tk = tk_at(sc, robot, q, qd)
        tp = tk_at(sc, robot, move(robot, q, qd, h), qd)
        tm = tk_at(sc, robot, move(robot, q, qd, -h), qd)
        # first order: e and nu
        np.testing.assert_allclose(tk.J @ qd, (tp.e - tm.e) / (2 * h), atol=1e-9)
        np.testing.assert_allclose(tk.e_dot, (tp.e - tm.e) / (2 * h), atol=1e-9)
        nu, nu_dot, J_nu, J_nu_dot = norm_jacobian(tk, G)
        assert nu == pytest.approx(np.linalg.norm(tk.e))
        assert nu_dot == pytest.approx(J_nu @ qd, abs=1e-15)
        assert nu_dot == pytest.approx((tp.nu - tm.nu) / (2 * h), abs=1e-9)
        # second order: J_dot and J_nu_dot
        np.testing.assert_allclose(tk.J_dot, (tp.J - tm.J) / (2 * h), atol=1e-7)
        Jn_p = norm_jacobian(tp, G)[2]
        Jn_m = norm_jacobian(tm, G)[2]
        np.testing.assert_allclose(J_nu_dot, (Jn_p - Jn_m) / (2 * h), atol=1e-7)
        # and the paper's closed forms of J_nu^+ and P_nu
        J_pinv, P = norm_pinv_projector(J_nu, G)
        e, J = tk.e, tk.J
        np.testing.assert_allclose(J_pinv, nu / (e @ J @ J.T @ e) * (J.T @ e), rtol=1e-12)
        np.testing.assert_allclose(
            P, np.eye(6) - np.outer(J.T @ e, J.T @ e) / (e @ J @ J.T @ e), atol=1e-13
        )


def _sigma2_A_b(tk):
    """Independent evaluation of sigma^2, A = sum J_v,i J_C,v, b of [P] Eq. (7), Sec. IV."""
    v = tk.u[:3]
    sig2 = float(np.sum(omega(tk.s, v) ** 2))
    Jv = jacobian_v(tk.s, v).sum(axis=0)
    Js = jacobian_s(tk.s, v)
    A = Jv @ tk.J_C[:3]
    b = float(Jv @ tk.J_C_dot[:3] @ tk.q_dot + np.sum(Js * tk.s_dot))
    return sig2, A, b


def _sigma2_along(sc, robot, q, qd, qdd, t):
    """sigma^2 at time t of the motion with constant joint acceleration qdd (true features)."""
    if isinstance(robot, FreeCamera):
        # body twist u(t) = qd + t qdd; Lie midpoint step, local error O(t^3)
        q_t = robot.integrate(q, qd + 0.5 * t * qdd, t)
    else:
        q_t = q + t * qd + 0.5 * t * t * qdd
    qd_t = qd + t * qdd
    s, _ = sc.features_q(robot, q_t)
    v = (robot.camera_jacobian(q_t) @ qd_t)[:3]
    return float(np.sum(omega(s, v) ** 2))


@pytest.mark.parametrize("which", ["free", "afma6"])
def test_active_term_sigma2_rate_central_differences(which, rng):
    """d sigma^2/dt = A q_ddot + b along the motion, and = k_sigma |A|^2 under (8)."""
    sc, robot, q, _ = SETUPS[which]()
    h = 1e-4
    for _ in range(3):
        qd = rng.uniform(-0.15, 0.15, size=6)
        tk = tk_at(sc, robot, q, qd)
        sig2, A, b = _sigma2_A_b(tk)
        qs, sig2_law = active_term(tk, G)
        assert sig2_law == pytest.approx(sig2, rel=1e-14)
        for qdd in (rng.normal(size=6), qs):
            fd = (
                _sigma2_along(sc, robot, q, qd, qdd, h) - _sigma2_along(sc, robot, q, qd, qdd, -h)
            ) / (2 * h)
            assert fd == pytest.approx(A @ qdd + b, rel=1e-6, abs=1e-10)
        fd = (_sigma2_along(sc, robot, q, qd, qs, h) - _sigma2_along(sc, robot, q, qd, qs, -h)) / (
            2 * h
        )
        assert fd == pytest.approx(G.k_sigma * (A @ A), rel=1e-6, abs=1e-10)
        assert A @ qs + b == pytest.approx(G.k_sigma * (A @ A), rel=1e-10, abs=1e-14)


# ----------------------------------------------------------------------------- algebra
@pytest.mark.parametrize("which", ["free", "afma6"])
def test_norm_law_imposes_eq12_whatever_r(which, rng):
    """nu_ddot = J_nu q_ddot + J_nu_dot q_dot = -k_v nu_dot - k_p nu, J_nu P_nu r = 0."""
    sc, robot, q, qd = SETUPS[which](rng)
    tk = tk_at(sc, robot, q, qd)
    nu, nu_dot, J_nu, J_nu_dot = norm_jacobian(tk, G)
    J_pinv, P = norm_pinv_projector(J_nu, G)
    np.testing.assert_allclose(P, P.T, atol=1e-15)
    np.testing.assert_allclose(P @ P, P, atol=1e-13)
    assert np.linalg.matrix_rank(P) == 5
    assert J_nu @ J_pinv == pytest.approx(1.0)
    for r in (rng.normal(size=6) * 10, r_active(tk, G), r_align(tk, G), r_blend(tk, G, 0.3)):
        np.testing.assert_allclose(J_nu @ (P @ r), 0.0, atol=1e-12 * (1 + np.abs(r).max()))
        qdd = norm_law(tk, G, r)
        nu_ddot = J_nu @ qdd + J_nu_dot @ qd
        assert nu_ddot == pytest.approx(-G.k_v * nu_dot - G.k_p * nu, rel=1e-9, abs=1e-13)


def test_classical_law_imposes_eq13_when_J_is_invertible(rng):
    """3 points (m = n = 6): e_ddot = -k_v e_dot - k_p e exactly."""
    sc = triangle_scene()
    M = offset_pose(sc, [0.03, -0.02, -0.1], [0.1, -0.05, 0.15])
    q = q_free(M)
    qd = rng.uniform(-0.1, 0.1, size=6)
    tk = tk_at(sc, FREE, q, qd)
    assert np.linalg.cond(tk.J) < 1e4
    qdd = classical_law(tk, G)
    e_ddot = tk.J @ qdd + tk.J_dot @ qd
    np.testing.assert_allclose(e_ddot, -G.k_v * tk.e_dot - G.k_p * tk.e, atol=1e-12)


@pytest.mark.parametrize("which", ["free", "afma6"])
def test_classical_law_is_least_squares_when_m_gt_n(which, rng):
    """4 points (m = 8 > n = 6): (9) is the least-squares solution of e_ddot = target."""
    sc, robot, q, qd = SETUPS[which](rng)
    tk = tk_at(sc, robot, q, qd)
    qdd = classical_law(tk, G)
    target = -G.k_v * tk.e_dot - G.k_p * tk.e
    resid = tk.J @ qdd + tk.J_dot @ qd - target
    np.testing.assert_allclose(tk.J.T @ resid, 0.0, atol=1e-12)


def test_alignment_and_r_align(rng):
    sc, robot, q, qd = free_setup(rng)
    tk = tk_at(sc, robot, q, qd)
    delta, dd = alignment(tk)
    e = tk.e
    P_e = np.eye(8) - np.outer(e, e) / (e @ e)
    np.testing.assert_allclose(delta, P_e @ tk.J @ qd, atol=1e-15)
    assert dd == pytest.approx(delta @ delta)
    assert delta @ e == pytest.approx(0.0, abs=1e-15)
    np.testing.assert_allclose(r_align(tk, G), -G.k_d2 * tk.J.T @ P_e @ tk.J @ qd, atol=1e-14)
    # r_align = -k_d2/2 d(delta^T delta)/d q_dot  ([P] Eq. (15))
    h = 1e-6
    grad = np.empty(6)
    for k in range(6):
        dq = np.zeros(6)
        dq[k] = h
        d_p = alignment(tk_at(sc, robot, q, qd + dq))[1]
        d_m = alignment(tk_at(sc, robot, q, qd - dq))[1]
        grad[k] = (d_p - d_m) / (2 * h)
    np.testing.assert_allclose(r_align(tk, G), -G.k_d2 / 2 * grad, atol=1e-8)
    # e_dot parallel to e (3 points, J invertible): delta = 0
    tri = triangle_scene()
    q3 = q_free(offset_pose(tri, [0.03, -0.02, -0.1], [0.1, -0.05, 0.15]))
    tk3 = tk_at(tri, robot, q3, np.zeros(6))
    tk_par = tk_at(tri, robot, q3, np.linalg.solve(tk3.J, 0.3 * tk3.e))
    d_par, dd_par = alignment(tk_par)
    np.testing.assert_allclose(d_par, 0.0, atol=1e-14)
    assert dd_par < 1e-28


def test_r_vectors(rng):
    sc, robot, q, qd = free_setup(rng)
    tk = tk_at(sc, robot, q, qd)
    qs, _ = active_term(tk, G)
    np.testing.assert_allclose(r_active(tk, G), qs - G.k_d1 * qd)
    np.testing.assert_allclose(r_blend(tk, G, 1.0), r_active(tk, G))
    np.testing.assert_allclose(r_blend(tk, G, 0.0), r_align(tk, G))
    np.testing.assert_allclose(r_blend(tk, G, 0.25), 0.25 * r_active(tk, G) + 0.75 * r_align(tk, G))


# ----------------------------------------------------------------------------- ViSP
def test_first_order_law_matches_visp():
    """ViSP vpServo EYEINHAND_CAMERA, CURRENT L, lambda = 0.5: v = -lambda L^+ e."""
    data = load_visp("interaction_cases.json")
    q = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    for c in data["servo_cases"]:
        cur = visp_array(c["current"])
        des = visp_array(c["desired"])
        ref = c["CURRENT"]
        v = first_order_law(cur[:, :2], 1.0 / cur[:, 2], q, FREE, des[:, :2], lam=c["lambda"])
        np.testing.assert_allclose(
            v, visp_array(ref["v"]), rtol=1e-9, atol=1e-12, err_msg=c["name"]
        )
        tk = task_kinematics(cur[:, :2], 1.0 / cur[:, 2], q, np.zeros(6), FREE, des[:, :2])
        np.testing.assert_allclose(tk.e, visp_array(ref["e"]), atol=1e-15)
        assert tk.nu == pytest.approx(ref["e_norm"], rel=1e-14, abs=1e-300)
        np.testing.assert_allclose(
            np.linalg.svd(tk.J, compute_uv=False), visp_array(ref["singular_values"]), rtol=1e-10
        )
        np.testing.assert_allclose(
            np.linalg.pinv(tk.J, rcond=1e-6), visp_array(ref["J1_pinv"]), rtol=1e-9, atol=1e-11
        )


def _visp_lambda(e_norm):
    """ViSP's switching of the large projection operator (fixed values 0.1 / 0.7): our
    lambda(nu) with nu_T = 0.1, nu_bar_T = 0.7, a = 12 in between, 0 below, 1 above."""
    if e_norm <= 0.1:
        return 0.0
    if e_norm >= 0.7:
        return 1.0
    return switching_lambda(e_norm, Gains(nu_T=0.1, nu_bar_T=0.7))


def test_large_projection_operator_matches_visp():
    """ViSP's P = lam (I - J^T e e^T J / e^T J J^T e) + (1 - lam)(I - J^+ J); at lam = 1 it
    is our P_nu. Checked with our P_nu and our lambda(nu) on the ViSP cases, plus
    ViSP's secondaryTask(de2dt) = P de2dt and secondaryTask(e2, de2dt) = -lambda P e2 + P de2dt."""
    data = load_visp("interaction_cases.json")
    de2dt = visp_array(data["setup"]["de2dt"])
    e2 = visp_array(data["setup"]["e2"])
    q = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    n_checked = n_full = 0
    for c in data["servo_cases"]:
        ref = c["CURRENT"]
        P_ref = visp_array(ref["large_P"])
        if not np.all(np.isfinite(P_ref)):
            assert ref["e_norm"] == 0.0  # ViSP divides by zero at e = 0
            continue
        cur = visp_array(c["current"])
        des = visp_array(c["desired"])
        tk = task_kinematics(cur[:, :2], 1.0 / cur[:, 2], q, np.zeros(6), FREE, des[:, :2])
        _, _, J_nu, _ = norm_jacobian(tk, G)
        _, P_nu = norm_pinv_projector(J_nu, G)
        lam = _visp_lambda(tk.nu)
        Q = np.eye(6) - np.linalg.pinv(tk.J, rcond=1e-6) @ tk.J
        P = lam * P_nu + (1.0 - lam) * Q
        np.testing.assert_allclose(P, P_ref, atol=1e-12, err_msg=c["name"])
        np.testing.assert_allclose(P @ de2dt, visp_array(ref["secondary_large_de2dt"]), atol=1e-12)
        np.testing.assert_allclose(
            -c["lambda"] * P @ e2 + P @ de2dt,
            visp_array(ref["secondary_large_e2_de2dt"]),
            atol=1e-12,
        )
        n_checked += 1
        if lam == 1.0:
            np.testing.assert_allclose(P_nu, P_ref, atol=1e-12)
            n_full += 1
    assert n_checked >= 30 and n_full >= 5


# ----------------------------------------------------------------------------- closed loop
def _law_accel(sc, law):
    def accel(s, chi, q, u, t):
        tk = task_kinematics(s, chi, q, u, FREE, sc.s_star)
        return law(tk, t)

    return accel


def _record_into(store, sc):
    def rec(t, s, chi, q, u):
        tk = task_kinematics(s, chi, q, u, FREE, sc.s_star)
        store.append((t, tk))

    return rec


@pytest.mark.parametrize(
    "scene_name, t_off, tu_off, u0",
    [
        # 4 points, displacement along / about the optical axis: e stays in range(J)
        ("square", [0.0, 0.0, -0.25], [0.0, 0.0, 0.6], [0.0, 0.0, 0.03, 0.0, 0.0, -0.1]),
        ("square", [0.0, 0.0, 0.1], [0.0, 0.0, -0.4], [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
        # 3 points (m = n): any displacement
        ("triangle", [0.03, -0.02, -0.1], [0.1, -0.05, 0.15], [0.01, 0.02, -0.02, 0.05, 0.0, 0.03]),
    ],
)
def test_closed_loop_classical_law_follows_eq13(scene_name, t_off, tu_off, u0):
    """Under (9) with true depths e(t) = (e0 + (e0_dot + 0.4 e0) t) exp(-0.4 t)."""
    sc = square_scene() if scene_name == "square" else triangle_scene()
    log = []
    rk4_free_camera(
        sc,
        offset_pose(sc, t_off, tu_off),
        u0,
        _law_accel(sc, lambda tk, t: classical_law(tk, G)),
        t_end=4.0,
        dt=0.01,
        record=_record_into(log, sc),
    )
    t = np.array([x[0] for x in log])
    e = np.array([x[1].e for x in log])
    e0, e0_dot = log[0][1].e, log[0][1].e_dot
    e_ref = critically_damped(e0, e0_dot, t)
    np.testing.assert_allclose(e, e_ref, atol=1e-6 * np.abs(e0).max())


def test_closed_loop_classical_law_generic_pose_is_only_approximate():
    """4 points, generic displacement: e is not in range(J) (m = 8 > n = 6), so (13) is
    obeyed only approximately; the error still converges and nu stays close to (12)."""
    sc = square_scene()
    log = []
    rk4_free_camera(
        sc,
        offset_pose(sc, [0.03, -0.02, -0.08], [0.08, -0.05, 0.2]),
        np.zeros(6),
        _law_accel(sc, lambda tk, t: classical_law(tk, G)),
        t_end=4.0,
        dt=0.02,
        record=_record_into(log, sc),
    )
    t = np.array([x[0] for x in log])
    nu = np.array([x[1].nu for x in log])
    nu_ref = critically_damped(nu[0], 0.0, t)
    assert np.max(np.abs(nu - nu_ref)) < 0.05 * nu[0]
    assert nu[-1] < 0.6 * nu[0]


# r choices and the RK4 step: k_d2 J^T J reaches ~160 1/s on this scene, so (15) needs a
# finer step than the others for the integration error to stay below the tolerance.
R_CHOICES = {
    "random": (lambda rnd: lambda tk, t: rnd - 2.0 * tk.q_dot, 0.01),
    "random_time_varying": (
        lambda rnd: lambda tk, t: rnd * np.sin(3 * t) - 1.0 * tk.q_dot,
        0.01,
    ),
    "r_active": (lambda rnd: lambda tk, t: r_active(tk, G), 0.01),
    "r_align": (lambda rnd: lambda tk, t: r_align(tk, G), 0.004),
    "r_blend": (lambda rnd: lambda tk, t: r_blend(tk, G, 0.5), 0.004),
}


@pytest.mark.parametrize("r_name", list(R_CHOICES))
def test_closed_loop_norm_law_follows_eq12_whatever_r(r_name, rng):
    """Under (10) with true depths nu(t) = (nu0 + (nu0_dot + 0.4 nu0) t) exp(-0.4 t)."""
    sc = square_scene()
    make_r, dt = R_CHOICES[r_name]
    r_fun = make_r(rng.normal(scale=0.05, size=6))
    u0 = np.array([0.01, -0.02, 0.01, 0.02, 0.03, -0.05])
    log = []
    rk4_free_camera(
        sc,
        offset_pose(sc, [0.04, -0.03, -0.12], [0.12, -0.08, 0.35]),
        u0,
        _law_accel(sc, lambda tk, t: norm_law(tk, G, r_fun(tk, t))),
        t_end=2.5,
        dt=dt,
        record=_record_into(log, sc),
    )
    t = np.array([x[0] for x in log])
    nu = np.array([x[1].nu for x in log])
    tk0 = log[0][1]
    nu0_dot = norm_jacobian(tk0, G)[1]
    np.testing.assert_allclose(nu, critically_damped(nu[0], nu0_dot, t), atol=2e-5 * nu[0])
    if r_name != "r_align":
        # the null-space motion is not the straight one of (9): e is not kept parallel
        assert max(alignment(x[1])[1] for x in log) > 1e-6


def test_closed_loop_active_term_alone_increases_sigma2():
    """q_ddot = q_ddot_sigma (8) on the moving free camera: sigma^2_dot = k_sigma |J_v J_C|^2."""
    sc = square_scene()
    log = []
    rk4_free_camera(
        sc,
        offset_pose(sc, [0.02, -0.01, -0.1], [0.05, 0.02, 0.1]),
        [0.02, -0.01, 0.01, 0.05, -0.02, 0.03],
        _law_accel(sc, lambda tk, t: active_term(tk, G)[0]),
        t_end=0.2,
        dt=0.002,
        record=_record_into(log, sc),
    )
    t = np.array([x[0] for x in log])
    sig2 = np.array([active_term(x[1], G)[1] for x in log])
    rate = np.array([G.k_sigma * float(_sigma2_A_b(x[1])[1] @ _sigma2_A_b(x[1])[1]) for x in log])
    assert np.all(np.diff(sig2) > 0.0)
    assert sig2[-1] > 2.0 * sig2[0]
    integral = np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(t))])
    np.testing.assert_allclose(sig2 - sig2[0], integral, rtol=1e-4, atol=1e-12)


def test_closed_loop_alignment_term_reduces_misalignment():
    """(10) with r of (15): delta^T delta decreases (e_dot is turned parallel to e), while
    nu keeps following (12); without r it does not."""
    sc = square_scene()
    M0 = offset_pose(sc, [0.04, -0.03, -0.12], [0.12, -0.08, 0.35])
    u0 = np.array([0.03, -0.04, 0.0, 0.1, 0.08, -0.1])  # e_dot far from parallel to e

    def run(r_fun):
        log = []
        rk4_free_camera(
            sc,
            M0,
            u0,
            _law_accel(sc, lambda tk, t: norm_law(tk, G, r_fun(tk))),
            t_end=1.0,
            dt=0.004,
            record=_record_into(log, sc),
        )
        return np.array([x[0] for x in log]), log

    t, log = run(lambda tk: r_align(tk, G))
    dd = np.array([alignment(x[1])[1] for x in log])
    _, log0 = run(lambda tk: np.zeros(6))
    dd0 = np.array([alignment(x[1])[1] for x in log0])
    # fast monotone decrease over the first 0.3 s, by three orders of magnitude overall;
    # it then stalls at ~1e-4 (with m = 8 > n = 6 e_dot cannot be made exactly parallel
    # to e while the camera moves), far below the paper's delta_T = 0.02
    assert np.all(np.diff(dd[t <= 0.3]) < 0.0)
    assert dd[-1] < 2e-3 * dd[0]
    assert np.max(dd[t >= 0.3]) < Gains().delta_T
    assert dd[-1] < 1e-2 * dd0[-1]
    nu = np.array([x[1].nu for x in log])
    nu0_dot = norm_jacobian(log[0][1], G)[1]
    np.testing.assert_allclose(nu, critically_damped(nu[0], nu0_dot, t), atol=2e-5 * nu[0])


# ----------------------------------------------------------------------------- singularities
def test_norm_law_at_zero_error_is_finite(rng):
    sc = square_scene()
    q = q_free(sc.wMc_star)
    for qd in (np.zeros(6), rng.normal(scale=0.1, size=6)):
        tk = tk_at(sc, FREE, q, qd)
        assert tk.nu == pytest.approx(0.0, abs=1e-15)
        nu, nu_dot, J_nu, J_nu_dot = norm_jacobian(tk, G)
        assert np.all(np.isfinite(J_nu)) and np.all(np.isfinite(J_nu_dot))
        r = rng.normal(size=6)
        qdd = norm_law(tk, G, r)
        assert np.all(np.isfinite(qdd))
        np.testing.assert_allclose(qdd, r)  # the norm task is dropped at e = 0
        for fn in (r_active, r_align):
            assert np.all(np.isfinite(norm_law(tk, G, fn(tk, G))))
        delta, dd = alignment(tk)
        assert np.all(np.isfinite(delta)) and np.isfinite(dd)


def test_norm_law_with_e_in_kernel_of_J_transpose_is_finite(rng):
    """Build s* so that e = s - s* lies in Ker(J^T): J_nu = 0, [P] Sec. III-B singularity."""
    sc, robot, q, qd = free_setup()
    s, chi = sc.features_q(robot, q)
    J = interaction_matrix(s, chi)
    U, sv, _ = np.linalg.svd(J)
    e_ker = U[:, 6]  # left null vector: J^T e_ker = 0
    assert np.abs(J.T @ e_ker).max() < 1e-14
    for eps in (0.0, 1e-9, 1e-6, 1e-5, 1e-3):
        e = 0.05 * e_ker + eps * U[:, 0]
        tk = task_kinematics(s, chi, q, qd, robot, s - e.reshape(4, 2))
        nu, nu_dot, J_nu, J_nu_dot = norm_jacobian(tk, G)
        assert nu == pytest.approx(np.linalg.norm(e))
        J_pinv, P = norm_pinv_projector(J_nu, G)
        assert np.all(np.isfinite(J_pinv)) and np.all(np.isfinite(P))
        for r in (rng.normal(size=6), r_active(tk, G), r_align(tk, G)):
            qdd = norm_law(tk, G, r)
            assert np.all(np.isfinite(qdd))
        if eps == 0.0:
            np.testing.assert_allclose(P, np.eye(6), atol=1e-12)


def test_norm_pinv_is_bounded_near_singularity():
    """The floored inverse never exceeds 1/sqrt(eps_norm) and P_nu is continuous."""
    d = np.array([1.0, -2.0, 0.5, 0.3, 0.0, 1.0])
    d /= np.linalg.norm(d)
    bound = 1.0 / np.sqrt(G.eps_norm)
    for scale in np.logspace(-12, 1, 60):
        J_pinv, P = norm_pinv_projector(scale * d, G)
        assert np.linalg.norm(J_pinv) <= bound * (1 + 1e-12)
        assert np.all(np.isfinite(P))
    J_pinv, P = norm_pinv_projector(np.zeros(6), G)
    np.testing.assert_array_equal(J_pinv, 0.0)
    np.testing.assert_array_equal(P, np.eye(6))


def test_active_term_at_zero_translation_is_zero(rng):
    sc, robot, q, _ = free_setup()
    for qd in (np.zeros(6), np.r_[0.0, 0.0, 0.0, rng.normal(size=3)]):
        tk = tk_at(sc, robot, q, qd)
        qs, sig2 = active_term(tk, G)
        assert sig2 == 0.0
        np.testing.assert_array_equal(qs, 0.0)
        assert np.all(np.isfinite(r_active(tk, G)))
    # tiny translation: continuous, no blow-up
    tk = tk_at(sc, robot, q, np.r_[1e-9, -1e-9, 1e-9, 0.1, 0.2, -0.1])
    qs, _ = active_term(tk, G)
    assert np.all(np.isfinite(qs)) and np.abs(qs).max() < 1e-6


@pytest.mark.parametrize("which", ["free", "afma6"])
def test_active_term_at_zero_translation_on_robot(which):
    sc, robot, q, _ = SETUPS[which]()
    # joint velocity producing a pure camera rotation
    J_C = robot.camera_jacobian(q)
    qd = np.linalg.solve(J_C, np.r_[0.0, 0.0, 0.0, 0.1, -0.2, 0.05])
    tk = tk_at(sc, robot, q, qd)
    qs, sig2 = active_term(tk, G)
    assert sig2 == pytest.approx(0.0, abs=1e-28)
    assert np.all(np.isfinite(qs)) and np.abs(qs).max() < 1e-9


def test_classical_law_degenerate_configuration_is_finite():
    """All points at the same image location: rank(J) = 2 < 6, pinv gives a finite answer."""
    s = np.tile([[0.1, -0.05]], (4, 1))
    chi = np.full(4, 2.0)
    q = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    s_star = s + 0.01
    tk = task_kinematics(s, chi, q, np.full(6, 0.01), FREE, s_star)
    assert np.linalg.matrix_rank(tk.J) == 2
    for qdd in (classical_law(tk, G), norm_law(tk, G, np.zeros(6))):
        assert np.all(np.isfinite(qdd))
    assert np.all(np.isfinite(first_order_law(s, chi, q, FREE, s_star)))


def test_controller_never_produces_nan_at_singularities(rng):
    sc = square_scene()
    q = q_free(sc.wMc_star)
    ctrl = SecondOrderController()
    for phase in Phase:
        for qd in (np.zeros(6), rng.normal(scale=0.05, size=6)):
            s, chi = sc.features_q(FREE, q)
            out = ctrl.compute(s, chi, q, qd, FREE, sc.s_star, phase)
            assert np.all(np.isfinite(out.q_ddot))


# ----------------------------------------------------------------------------- switching
def test_switching_lambda_shape():
    g = G
    assert switching_lambda(g.nu_T, g) == pytest.approx(0.0, abs=3e-3)
    assert switching_lambda(g.nu_bar_T, g) == pytest.approx(1.0, abs=3e-3)
    nus = np.linspace(0.0, 1.0, 2001)
    lam = np.array([switching_lambda(float(x), g) for x in nus])
    assert np.all(np.diff(lam) >= 0.0)
    assert np.all((lam >= 0.0) & (lam <= 1.0))
    assert switching_lambda(0.5 * (g.nu_T + g.nu_bar_T), g) == pytest.approx(0.5)
    for big in (1e3, 1e10, 1e300, np.inf):
        with np.errstate(all="raise"):
            assert switching_lambda(big, g) == pytest.approx(1.0)
    assert switching_lambda(0.0, g) < 1e-5


def test_switching_strategy_transitions():
    g = G
    st = SwitchingStrategy(g)
    above, below = g.nu_T + 0.01, g.nu_T - 0.01
    big_d, small_d = 10 * g.delta_T, 0.5 * g.delta_T
    P1, P2, P3 = Phase.NORM_ACTIVE, Phase.ALIGN, Phase.CLASSICAL
    assert st.next_phase(P1, above, big_d) == P1
    assert st.next_phase(P1, above, small_d) == P1  # alignment alone does not leave phase 1
    assert st.next_phase(P1, below, big_d) == P2
    assert st.next_phase(P2, below, big_d) == P2
    assert st.next_phase(P2, below, small_d) == P3
    # never back
    assert st.next_phase(P2, 10.0, big_d) == P2
    assert st.next_phase(P3, 10.0, big_d) == P3
    assert st.next_phase(P3, below, big_d) == P3
    # skip_phase2: 1 -> 3 directly, at nu_T
    sk = SwitchingStrategy(g, skip_phase2=True)
    assert sk.next_phase(P1, above, big_d) == P1
    assert sk.next_phase(P1, below, big_d) == P3
    assert sk.next_phase(P3, 10.0, big_d) == P3
    # a sequence of ticks: monotone phases
    seq = [(0.3, 1.0), (0.13, 1.0), (0.119, 1.0), (0.2, 1.0), (0.1, 0.03), (0.1, 0.01), (0.5, 1.0)]
    ph, phases = P1, []
    for nu, d in seq:
        ph = st.next_phase(ph, nu, d)
        phases.append(int(ph))
    assert phases == [1, 1, 2, 2, 2, 3, 3]


def test_controller_strategies(rng):
    sc, robot, q, qd = free_setup(rng)
    s, chi = sc.features_q(robot, q)
    tk = task_kinematics(s, chi, q, qd, robot, sc.s_star)
    # classical: (9) for the whole run
    out = SecondOrderController(G, "classical").compute(s, chi, q, qd, robot, sc.s_star)
    assert out.phase == Phase.CLASSICAL
    np.testing.assert_allclose(out.q_ddot, classical_law(tk, G))
    # three-phase, far from the goal: (10) with r of (16)
    assert tk.nu > G.nu_bar_T
    out = SecondOrderController(G).compute(s, chi, q, qd, robot, sc.s_star)
    assert out.phase == Phase.NORM_ACTIVE
    lam = switching_lambda(tk.nu, G)
    np.testing.assert_allclose(out.q_ddot, norm_law(tk, G, r_blend(tk, G, lam)))
    assert out.diagnostics.lam == pytest.approx(lam)
    assert out.diagnostics.nu == pytest.approx(tk.nu)
    assert out.diagnostics.sigma2 == pytest.approx(active_term(tk, G)[1])
    # skip_phase2: r of (11) alone
    out = SecondOrderController(G, skip_phase2=True).compute(s, chi, q, qd, robot, sc.s_star)
    np.testing.assert_allclose(out.q_ddot, norm_law(tk, G, r_active(tk, G)))
    # with nu < nu_T the controller leaves phase 1
    g_hi = Gains(nu_T=10.0, nu_bar_T=11.0, delta_T=1e-12)
    out = SecondOrderController(g_hi).compute(s, chi, q, qd, robot, sc.s_star, Phase.NORM_ACTIVE)
    assert out.phase == Phase.ALIGN
    np.testing.assert_allclose(
        out.q_ddot, norm_law(tk, g_hi, r_blend(tk, g_hi, switching_lambda(tk.nu, g_hi)))
    )
    out = SecondOrderController(g_hi, skip_phase2=True).compute(
        s, chi, q, qd, robot, sc.s_star, Phase.NORM_ACTIVE
    )
    assert out.phase == Phase.CLASSICAL
    np.testing.assert_allclose(out.q_ddot, classical_law(tk, g_hi))


# ----------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    "kw, name",
    [
        ({"k_p": -0.1}, "k_p"),
        ({"k_p": 0.0}, "k_p"),
        ({"k_v": -1.0}, "k_v"),
        ({"k_d1": -27.0}, "k_d1"),
        ({"k_d2": 0.0}, "k_d2"),
        ({"k_sigma": -0.85}, "k_sigma"),
        ({"k_v": np.nan}, "k_v"),
        ({"k_p": np.inf}, "k_p"),
        ({"delta_T": -0.02}, "delta_T"),
        ({"nu_T": 0.14, "nu_bar_T": 0.14}, "nu_T"),
        ({"nu_T": 0.2, "nu_bar_T": 0.14}, "nu_T"),
        ({"nu_T": -0.1}, "nu_T"),
        ({"eps_norm": 0.0}, "eps_norm"),
        ({"pinv_rcond": -1e-6}, "pinv_rcond"),
        ({"k_p": "0.16"}, "k_p"),
    ],
)
def test_bad_gains(kw, name):
    with pytest.raises(ValueError, match=rf"^{name}\b"):
        Gains(**kw)


def test_zero_k_sigma_is_allowed():
    assert Gains(k_sigma=0.0).k_sigma == 0.0


def test_bad_task_inputs():
    sc, robot, q, qd = free_setup()
    s, chi = sc.features_q(robot, q)
    ss = sc.s_star
    cases = [
        (lambda: task_kinematics(s[:3], chi, q, qd, robot, ss), "s_star"),
        (lambda: task_kinematics(s, chi, q, qd, robot, ss[:3]), "s_star"),
        (lambda: task_kinematics(np.zeros(7), chi, q, qd, robot, ss), "s"),
        (lambda: task_kinematics(s, chi[:3], q, qd, robot, ss), "chi_hat"),
        (lambda: task_kinematics(s, -chi, q, qd, robot, ss), "chi_hat"),
        (lambda: task_kinematics(s, np.zeros(4), q, qd, robot, ss), "chi_hat"),
        (lambda: task_kinematics(s, np.r_[chi[:3], np.nan], q, qd, robot, ss), "chi_hat"),
        (lambda: task_kinematics(np.where(s > 0, np.nan, s), chi, q, qd, robot, ss), "s"),
        (lambda: task_kinematics(s, chi, q[:6], qd, robot, ss), "q"),
        (lambda: task_kinematics(s, chi, np.r_[q[:6], np.nan], qd, robot, ss), "q"),
        (lambda: task_kinematics(s, chi, q, qd[:5], robot, ss), "q_dot"),
        (lambda: task_kinematics(s, chi, q, np.full(6, np.nan), robot, ss), "q_dot"),
        (lambda: first_order_law(s, chi, q, robot, ss, lam=0.0), "lam"),
        (lambda: first_order_law(s, chi, q, robot, ss, lam=-0.5), "lam"),
        (lambda: first_order_law(s, chi, q, robot, ss, lam=np.nan), "lam"),
        (lambda: first_order_law(s, chi, q, robot, ss, r=np.zeros(5)), "r"),
        (lambda: first_order_law(s, chi, q, robot, ss, r=np.full(6, np.nan)), "r"),
        (lambda: SecondOrderController(strategy="norm"), "strategy"),
        (lambda: SecondOrderController().compute(s, chi, q, qd, robot, ss, phase=7), "phase"),
        (lambda: SecondOrderController().compute(s, -chi, q, qd, robot, ss), "chi_hat"),
        (lambda: switching_lambda(np.nan, G), "nu"),
        (lambda: switching_lambda(-1.0, G), "nu"),
        (lambda: SwitchingStrategy(G).next_phase(Phase.NORM_ACTIVE, np.nan, 1.0), "nu"),
        (lambda: SwitchingStrategy(G).next_phase(Phase.ALIGN, 0.1, np.nan), "delta_sq"),
    ]
    for call, name in cases:
        with pytest.raises(ValueError, match=rf"^{name}\b"):
            call()
