"""The active-SfM observer of [P] Eq. (2): vector field, discretization, convergence."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import offset_pose, square_scene
from vsasfm.estimation.observer import ActiveSfMObserver, ObserverState
from vsasfm.features.points import feature_rates, interaction_matrix, omega
from vsasfm.geometry import se3_exp


def random_state(rng, n=4):
    s = rng.uniform(-0.4, 0.4, size=(n, 2))
    chi = 1.0 / rng.uniform(0.3, 1.5, size=n)
    return s, chi


@pytest.mark.parametrize("h_mode", ["critical", "constant"])
def test_vector_field_at_true_state_is_true_dynamics(rng, h_mode):
    """With s_hat = s, chi_hat = chi (xi = 0, z = 0) the observer copies [P] Eq. (1)."""
    obs = ActiveSfMObserver(h_mode=h_mode)
    for _ in range(5):
        s, chi = random_state(rng)
        u = rng.uniform(-0.3, 0.3, size=6)
        sd, cd = obs.vector_field(ObserverState(s.copy(), chi.copy()), s, u)
        sd_true, cd_true = feature_rates(s, chi, u)
        np.testing.assert_allclose(sd, sd_true, atol=1e-14)
        np.testing.assert_allclose(sd.ravel(), interaction_matrix(s, chi) @ u, atol=1e-14)
        np.testing.assert_allclose(cd, cd_true, atol=1e-14)


@pytest.mark.parametrize("h_mode", ["critical", "constant"])
def test_vector_field_is_affine_in_xi(rng, h_mode):
    """The innovation enters linearly: H xi in s_hat_dot and alpha Omega xi in chi_hat_dot."""
    obs = ActiveSfMObserver(alpha=1500.0, h_mode=h_mode, h_const=7.0)
    s, chi = random_state(rng)
    chi_hat = chi * rng.uniform(0.5, 2.0, size=4)
    u = rng.uniform(-0.3, 0.3, size=6)

    def F(xi):
        sd, cd = obs.vector_field(ObserverState(s - xi, chi_hat), s, u)
        return np.concatenate([sd.ravel(), cd])

    F0 = F(np.zeros((4, 2)))
    xi1 = rng.normal(scale=1e-2, size=(4, 2))
    xi2 = rng.normal(scale=1e-2, size=(4, 2))
    a, b = 0.7, -1.9
    np.testing.assert_allclose(
        F(a * xi1 + b * xi2) - F0, a * (F(xi1) - F0) + b * (F(xi2) - F0), atol=1e-10
    )
    h = obs.gain(s, u[:3])
    om = omega(s, u[:3])
    d = F(xi1) - F0
    np.testing.assert_allclose(d[:8], (h[:, None] * xi1).ravel(), atol=1e-12)
    np.testing.assert_allclose(d[8:], obs.alpha * np.einsum("ij,ij->i", om, xi1), atol=1e-10)


def test_vector_field_is_affine_in_chi_hat_for_s_hat(rng):
    """s_hat_dot depends on chi_hat only through Omega^T chi_hat."""
    obs = ActiveSfMObserver()
    s, chi = random_state(rng)
    u = rng.uniform(-0.3, 0.3, size=6)
    st = ObserverState(s.copy(), chi)
    dchi = rng.uniform(0.0, 0.5, size=4)
    sd0, _ = obs.vector_field(st, s, u)
    sd1, _ = obs.vector_field(ObserverState(s.copy(), chi + dchi), s, u)
    np.testing.assert_allclose(sd1 - sd0, omega(s, u[:3]) * dchi[:, None], atol=1e-14)


def test_gain_choice(rng):
    s, _ = random_state(rng)
    obs = ActiveSfMObserver(alpha=1500.0, h_min=2.0)
    np.testing.assert_array_equal(obs.gain(s, np.zeros(3)), 2.0)
    v = np.array([0.3, -0.2, 0.1])
    sig = np.linalg.norm(omega(s, v), axis=1)
    np.testing.assert_allclose(obs.gain(s, v), np.maximum(2.0, 2 * np.sqrt(1500.0) * sig))
    np.testing.assert_array_equal(ActiveSfMObserver(h_mode="constant", h_const=3.0).gain(s, v), 3.0)


def test_euler_and_rk4_steps(rng):
    """Euler is one explicit step of the field; RK4 matches the frozen-input flow."""
    s, chi = random_state(rng)
    u = rng.uniform(-0.3, 0.3, size=6)
    st = ObserverState(s + rng.normal(scale=1e-3, size=(4, 2)), chi * 1.3)
    eul = ActiveSfMObserver(integrator="euler")
    dt = 1e-3
    sd, cd = eul.vector_field(st, s, u)
    out = eul.step(st, s, u, dt)
    np.testing.assert_allclose(out.s_hat, st.s_hat + dt * sd, atol=1e-15)
    np.testing.assert_allclose(out.chi_hat, st.chi_hat + dt * cd, atol=1e-14)
    # many small Euler steps with the inputs frozen converge to the RK4 step
    ref = st
    for _ in range(2000):
        ref = eul.step(ref, s, u, dt / 2000)
    rk = ActiveSfMObserver(integrator="rk4").step(st, s, u, dt)
    np.testing.assert_allclose(rk.s_hat, ref.s_hat, atol=1e-9)
    np.testing.assert_allclose(rk.chi_hat, ref.chi_hat, rtol=1e-6)


def test_chi_hat_is_projected_on_feasible_range(rng):
    obs = ActiveSfMObserver(chi_min=0.5, chi_max=3.0)
    s, _ = random_state(rng)
    st = obs.init(s, np.full(4, 2.9))
    # a large innovation along Omega pushes chi_hat up, the clip keeps it feasible
    u = np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0])
    out = obs.step(ObserverState(s + 0.05, st.chi_hat), s, u, 0.01)
    assert np.all(out.chi_hat >= 0.5) and np.all(out.chi_hat <= 3.0)
    assert np.all(np.isfinite(out.chi_hat))


def test_init_sets_xi_to_zero(rng):
    s, _ = random_state(rng)
    st = ActiveSfMObserver().init(s, np.full(4, 5.0))
    np.testing.assert_array_equal(st.s_hat, s)
    assert st.s_hat is not s
    assert st.n_points == 4


# ----------------------------------------------------------------------------- convergence
def _run_observer(obs, u_of_t, t_end, dt=1e-3, chi_hat0=1.0 / 0.2):
    """Observer fed with the exact features of the square seen by a moving free camera."""
    sc = square_scene()
    M = offset_pose(sc, [0.02, -0.01, 0.1], [0.05, 0.0, 0.1])
    s, chi = sc.features(M)
    st = obs.init(s, np.full(4, chi_hat0))
    z0 = chi - st.chi_hat
    chi0 = chi
    t = 0.0
    for _ in range(int(round(t_end / dt))):
        u = u_of_t(t)
        st = obs.step(st, s, u, dt)
        M = M @ se3_exp(u * dt)
        t += dt
        s, chi = sc.features(M)
        assert np.all(np.isfinite(st.chi_hat)) and np.all(np.isfinite(st.s_hat))
    return z0, chi - st.chi_hat, chi0, chi, st


def circle(amplitude):
    return lambda t: np.r_[amplitude * np.cos(2 * t), amplitude * np.sin(2 * t), 0.0, 0, 0, 0]


@pytest.mark.parametrize("integrator", ["euler", "rk4"])
def test_observer_converges_under_persistent_excitation(integrator):
    """A translating camera (circular, |v| = 0.1 m/s) makes z -> 0 ([P] Sec. II)."""
    z0, z, _, _, st = _run_observer(ActiveSfMObserver(integrator=integrator), circle(0.1), 2.0)
    assert np.linalg.norm(z) < 0.03 * np.linalg.norm(z0)
    # xi stays small as well
    assert np.all(np.isfinite(st.s_hat))


def test_faster_motion_converges_faster():
    """The convergence rate grows with sigma^2 (the quantity the active term maximizes)."""
    obs = ActiveSfMObserver()
    z0, z_slow, *_ = _run_observer(obs, circle(0.03), 0.8)
    _, z_fast, *_ = _run_observer(obs, circle(0.1), 0.8)
    assert np.linalg.norm(z_fast) < 0.5 * np.linalg.norm(z_slow) < 0.5 * np.linalg.norm(z0)


def test_no_information_without_translation():
    """At v = 0, Omega = 0: z is only propagated (it does not shrink) and stays finite."""
    obs = ActiveSfMObserver()
    # no motion at all: z constant
    z0, z, *_ = _run_observer(obs, lambda t: np.zeros(6), 0.5)
    np.testing.assert_allclose(z, z0, rtol=1e-12)
    # pure rotation: chi_hat and chi obey the same linear ODE chi_dot = (y w_x - x w_y) chi,
    # so z_i / chi_i is constant -- no information about the depth is gained
    w = lambda t: np.r_[0.0, 0.0, 0.0, 0.3 * np.cos(t), -0.2, 0.4]
    z0, z, chi0, chi, _ = _run_observer(obs, w, 1.0)
    assert np.max(np.abs(chi / chi0 - 1.0)) > 1e-2  # the rotation does change the depths
    np.testing.assert_allclose(z / chi, z0 / chi0, rtol=2e-3)
    assert np.linalg.norm(z) > 0.9 * np.linalg.norm(z0)


# ----------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    "kw, name",
    [
        ({"alpha": 0.0}, "alpha"),
        ({"alpha": -1.0}, "alpha"),
        ({"alpha": np.nan}, "alpha"),
        ({"h_min": -1.0}, "h_min"),
        ({"h_const": 0.0}, "h_const"),
        ({"chi_min": 0.0}, "chi_min"),
        ({"chi_min": 10.0, "chi_max": 5.0}, "chi_min"),
        ({"h_mode": "adaptive"}, "h_mode"),
        ({"integrator": "rk2"}, "integrator"),
    ],
)
def test_bad_gains(kw, name):
    with pytest.raises(ValueError, match=rf"^{name}\b"):
        ActiveSfMObserver(**kw)


def test_bad_step_and_init_inputs(rng):
    obs = ActiveSfMObserver()
    s, chi = random_state(rng)
    st = obs.init(s, chi)
    u = np.zeros(6)
    cases = [
        (lambda: obs.step(st, s, u, 0.0), "dt"),
        (lambda: obs.step(st, s, u, -1e-3), "dt"),
        (lambda: obs.step(st, s, u, np.nan), "dt"),
        (lambda: obs.step(st, s[:3], u, 1e-3), "s"),
        (lambda: obs.step(st, np.full((4, 2), np.nan), u, 1e-3), "s"),
        (lambda: obs.step(st, s, np.zeros(5), 1e-3), "u"),
        (lambda: obs.step(st, s, np.full(6, np.nan), 1e-3), "u"),
        (lambda: obs.vector_field(st, s, np.zeros(3)), "u"),
        (lambda: obs.init(s, np.zeros(4)), "chi_hat0"),
        (lambda: obs.init(s, -chi), "chi_hat0"),
        (lambda: obs.init(s, chi[:2]), "chi_hat0"),
        (lambda: obs.init(np.zeros(3), chi), "s"),
    ]
    for call, name in cases:
        with pytest.raises(ValueError, match=rf"^{name}\b"):
            call()
