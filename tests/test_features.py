"""Point features: interaction matrix, its derivative, the SfM form and Eq. (4) ([P] Sec. II).

Finite-difference twins (central differences) of every derivative, ViSP 3.5.0 reference
values of the interaction matrix, and bad-input checks.
"""

from __future__ import annotations

import numpy as np
import pytest

from conftest import load_visp, offset_pose, square_scene, visp_array
from vsasfm.features.points import (
    f_m,
    f_u,
    feature_rates,
    interaction_matrix,
    interaction_matrix_dot,
    jacobian_s,
    jacobian_v,
    omega,
    omega_block,
    project,
    sigma2,
)
from vsasfm.geometry import se3_exp


def random_features(rng, n=4):
    s = rng.uniform(-0.4, 0.4, size=(n, 2))
    chi = 1.0 / rng.uniform(0.3, 1.5, size=n)
    return s, chi


def random_twist(rng, scale=0.2):
    return rng.uniform(-scale, scale, size=6)


# ----------------------------------------------------------------------------- ViSP
def test_interaction_matrix_matches_visp_point_cases():
    data = load_visp("interaction_cases.json")
    cases = data["point_cases"]
    assert len(cases) > 0
    for c in cases:
        L = interaction_matrix([[c["x"], c["y"]]], [1.0 / c["Z"]])
        np.testing.assert_allclose(L, visp_array(c["L"]), rtol=1e-12, atol=1e-12, err_msg=c["name"])


def test_stacked_interaction_matrix_matches_visp_servo_cases():
    data = load_visp("interaction_cases.json")
    for c in data["servo_cases"]:
        cur = visp_array(c["current"])
        des = visp_array(c["desired"])
        L_cur = interaction_matrix(cur[:, :2], 1.0 / cur[:, 2])
        L_des = interaction_matrix(des[:, :2], 1.0 / des[:, 2])
        np.testing.assert_allclose(
            L_cur, visp_array(c["CURRENT"]["L"]), rtol=1e-12, atol=1e-12, err_msg=c["name"]
        )
        np.testing.assert_allclose(
            L_des, visp_array(c["DESIRED"]["L"]), rtol=1e-12, atol=1e-12, err_msg=c["name"]
        )
        np.testing.assert_allclose(
            0.5 * (L_cur + L_des), visp_array(c["MEAN"]["L"]), rtol=1e-12, atol=1e-12
        )
        e = (cur[:, :2] - des[:, :2]).ravel()
        np.testing.assert_allclose(e, visp_array(c["CURRENT"]["e"]), atol=1e-15)


def test_reference_scene_matches_visp_setup():
    data = load_visp("interaction_cases.json")
    sc = square_scene()
    np.testing.assert_allclose(np.asarray(data["setup"]["object_points"], float), sc.P_w, atol=0.0)
    des = visp_array(data["servo_cases"][0]["desired"])
    np.testing.assert_allclose(sc.s_star, des[:, :2], atol=1e-15)
    np.testing.assert_allclose(1.0 / sc.chi_star, des[:, 2], atol=1e-15)
    # cMo of the ViSP cases reproduces the stored current features
    for c in data["servo_cases"]:
        if "cMo" not in c:
            continue
        cMo = visp_array(c["cMo"]["matrix"])
        s, chi = project(sc.P_w @ cMo[:3, :3].T + cMo[:3, 3])
        cur = visp_array(c["current"])
        np.testing.assert_allclose(s, cur[:, :2], atol=1e-12, err_msg=c["name"])
        np.testing.assert_allclose(1.0 / chi, cur[:, 2], atol=1e-12, err_msg=c["name"])


# ----------------------------------------------------------------------------- eq. (1)
def test_interaction_matrix_predicts_projected_motion(rng):
    """s_dot = L_s u and chi_dot = f_u: central differences of a real rigid motion."""
    sc = square_scene()
    wMc = offset_pose(sc, [0.05, -0.03, -0.1], [0.1, -0.2, 0.3])
    for _ in range(5):
        u = random_twist(rng, 0.3)
        h = 1e-5
        s_p, chi_p = sc.features(wMc @ se3_exp(u * h))
        s_m, chi_m = sc.features(wMc @ se3_exp(-u * h))
        s, chi = sc.features(wMc)
        s_dot_fd = (s_p - s_m) / (2 * h)
        chi_dot_fd = (chi_p - chi_m) / (2 * h)
        L = interaction_matrix(s, chi)
        np.testing.assert_allclose(L @ u, s_dot_fd.ravel(), atol=1e-9)
        sd, cd = feature_rates(s, chi, u)
        np.testing.assert_allclose(sd, s_dot_fd, atol=1e-9)
        np.testing.assert_allclose(cd, chi_dot_fd, atol=1e-9)
        np.testing.assert_allclose(f_u(s, chi, u), chi_dot_fd, atol=1e-9)


def test_sfm_form_decomposition(rng):
    """s_dot = f_m(s, w) + Omega(s, v)^T chi, and Omega(s, 0) = 0 ([P] Eq. (1))."""
    for _ in range(5):
        s, chi = random_features(rng)
        u = random_twist(rng)
        L = interaction_matrix(s, chi)
        om = omega(s, u[:3])
        sd = f_m(s, u[3:]) + om * chi[:, None]
        np.testing.assert_allclose(sd.ravel(), L @ u, atol=1e-14)
        np.testing.assert_allclose(omega(s, np.zeros(3)), 0.0)
        # f_m is the rotational part: L with zero translation
        np.testing.assert_allclose(f_m(s, u[3:]).ravel(), L @ np.r_[0, 0, 0, u[3:]], atol=1e-14)
        # block diagonal Omega
        Ob = omega_block(s, u[:3])
        assert Ob.shape == (4, 8)
        np.testing.assert_allclose(Ob @ s.ravel(), np.einsum("ij,ij->i", om, s), atol=1e-14)
        np.testing.assert_allclose((Ob.T @ chi), (om * chi[:, None]).ravel(), atol=1e-14)


def test_flat_and_stacked_inputs_agree(rng):
    s, chi = random_features(rng, 3)
    np.testing.assert_array_equal(interaction_matrix(s, chi), interaction_matrix(s.ravel(), chi))
    u = random_twist(rng)
    a = feature_rates(s, chi, u)
    b = feature_rates(s.ravel(), chi, u)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


def _rk4_features(s, chi, u, t, n_steps=50):
    """Integrate (s, chi) with feature_rates under the constant twist u for time t."""
    dt = t / n_steps
    x = np.concatenate([np.asarray(s, float).ravel(), chi])
    n = len(chi)

    def f(x):
        sd, cd = feature_rates(x[: 2 * n], x[2 * n :], u)
        return np.concatenate([sd.ravel(), cd])

    for _ in range(n_steps):
        k1 = f(x)
        k2 = f(x + 0.5 * dt * k1)
        k3 = f(x + 0.5 * dt * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x[: 2 * n].reshape(n, 2), x[2 * n :]


def test_interaction_matrix_dot_central_differences(rng):
    """L_s_dot along the trajectory (s(t), chi(t)) generated by feature_rates under a twist."""
    h = 1e-4
    for _ in range(5):
        s, chi = random_features(rng)
        u = random_twist(rng, 0.5)
        s_p, chi_p = _rk4_features(s, chi, u, h, 4)
        s_m, chi_m = _rk4_features(s, chi, u, -h, 4)
        L_dot_fd = (interaction_matrix(s_p, chi_p) - interaction_matrix(s_m, chi_m)) / (2 * h)
        sd, cd = feature_rates(s, chi, u)
        L_dot = interaction_matrix_dot(s, chi, sd, cd)
        np.testing.assert_allclose(L_dot, L_dot_fd, atol=1e-7)


def test_interaction_matrix_dot_along_arbitrary_rates(rng):
    """L_s_dot is the directional derivative of L_s along any (s_dot, chi_dot)."""
    s, chi = random_features(rng)
    sd = rng.normal(size=(4, 2))
    cd = rng.normal(size=4)
    h = 1e-6
    fd = interaction_matrix(s + h * sd, chi + h * cd) - interaction_matrix(s - h * sd, chi - h * cd)
    np.testing.assert_allclose(interaction_matrix_dot(s, chi, sd, cd), fd / (2 * h), atol=1e-8)


# ----------------------------------------------------------------------------- eq. (3)-(4)
def test_sigma2_is_omega_omega_T(rng):
    s, _ = random_features(rng)
    v = rng.normal(size=3)
    om = omega(s, v)
    np.testing.assert_allclose(sigma2(s, v), np.sum(om**2, axis=1))
    x, y = s[:, 0], s[:, 1]
    np.testing.assert_allclose(
        sigma2(s, v), (x * v[2] - v[0]) ** 2 + (y * v[2] - v[1]) ** 2, rtol=1e-14
    )
    np.testing.assert_allclose(sigma2(s, np.zeros(3)), 0.0)


def test_jacobian_v_central_differences(rng):
    h = 1e-6
    for _ in range(5):
        s, _ = random_features(rng)
        v = rng.normal(scale=0.2, size=3)
        Jv = jacobian_v(s, v)
        fd = np.empty_like(Jv)
        for k in range(3):
            dv = np.zeros(3)
            dv[k] = h
            fd[:, k] = (sigma2(s, v + dv) - sigma2(s, v - dv)) / (2 * h)
        np.testing.assert_allclose(Jv, fd, atol=1e-9)


def test_jacobian_s_central_differences(rng):
    h = 1e-6
    for _ in range(5):
        s, _ = random_features(rng)
        v = rng.normal(scale=0.2, size=3)
        Js = jacobian_s(s, v)
        assert Js.shape == (4, 2)
        for k in range(2):
            ds = np.zeros_like(s)
            ds[:, k] = h
            fd = (sigma2(s + ds, v) - sigma2(s - ds, v)) / (2 * h)
            np.testing.assert_allclose(Js[:, k], fd, atol=1e-9)


def test_jacobians_vanish_without_translation(rng):
    s, _ = random_features(rng)
    np.testing.assert_array_equal(jacobian_v(s, np.zeros(3)), 0.0)
    np.testing.assert_array_equal(jacobian_s(s, np.zeros(3)), 0.0)


# ----------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    "call, name",
    [
        (lambda: interaction_matrix(np.zeros(3), [1.0]), "s"),
        (lambda: interaction_matrix(np.zeros((2, 3)), [1.0, 1.0]), "s"),
        (lambda: interaction_matrix(np.zeros((0, 2)), []), "s"),
        (lambda: interaction_matrix(np.zeros((2, 2)), [1.0]), "chi"),
        (lambda: interaction_matrix([[np.nan, 0.0]], [1.0]), "s"),
        (lambda: interaction_matrix([[0.0, 0.0]], [np.nan]), "chi"),
        (lambda: interaction_matrix([[0.0, 0.0]], [0.0]), "chi"),
        (lambda: interaction_matrix([[0.0, 0.0]], [-1.0]), "chi"),
        (lambda: interaction_matrix_dot([[0.0, 0.0]], [1.0], [[0.0]], [0.0]), "s_dot"),
        (lambda: interaction_matrix_dot([[0.0, 0.0]], [1.0], [[0.0, 0.0]], [0.0, 1.0]), "chi_dot"),
        (lambda: interaction_matrix_dot([[0.0, 0.0]], [-1.0], [[0.0, 0.0]], [0.0]), "chi"),
        (lambda: f_m([[0.0, 0.0]], [0.0, 0.0]), "w"),
        (lambda: f_u([[0.0, 0.0]], [1.0], np.zeros(5)), "u"),
        (lambda: f_u([[0.0, 0.0]], [0.0], np.zeros(6)), "chi"),
        (lambda: feature_rates([[0.0, 0.0]], [-2.0], np.zeros(6)), "chi"),
        (lambda: feature_rates([[0.0, 0.0]], [1.0], [np.nan] * 6), "u"),
        (lambda: omega([[0.0, 0.0]], [0.0, 0.0]), "v"),
        (lambda: sigma2([[0.0, 0.0]], [np.inf, 0.0, 0.0]), "v"),
        (lambda: jacobian_v([[0.0, 0.0]], [0.0, 0.0, 0.0, 0.0]), "v"),
        (lambda: jacobian_s([[0.0, np.nan]], [0.0, 0.0, 0.0]), "s"),
        (lambda: project([[0.0, 0.0, 0.0]]), "P_c"),
        (lambda: project([[0.0, 0.0, -1.0]]), "P_c"),
        (lambda: project([[0.0, np.nan, 1.0]]), "P_c"),
        (lambda: project([0.0, 0.0, 1.0]), "P_c"),
    ],
)
def test_bad_input_raises_value_error_naming_argument(call, name):
    with pytest.raises(ValueError, match=rf"^{name}\b"):
        call()
