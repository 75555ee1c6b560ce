"""Spheres, cylinders and points under the spherical projection: the formulas.

Every dynamic against central differences of the true geometry moved by the camera twist
(the camera pose ``wMc(t) = wMc(0) exp(t u)``); the projections against ViSP's formulas
(``vpSphere::projection``, ``vpCylinder::projection``), written here independently of the
production code; the observer with ``sigma^2`` held constant against the closed form of
the reference second-order system.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from vsasfm.core import primitive as KP
from vsasfm.core import primitive_run as KR
from vsasfm.features import cylinder as FC
from vsasfm.features import sphere as FS
from vsasfm.geometry import pose_from_tu, se3_exp

KINDS = (KP.KIND_SPHERE, KP.KIND_SPOINT, KP.KIND_CYLINDER)


def random_geo(kind, rng):
    """A world-frame primitive in front of the identity camera pose, and that pose."""
    if kind == KP.KIND_SPHERE:
        return np.array([*rng.uniform(-0.1, 0.1, 2), rng.uniform(0.5, 0.9),
                         rng.uniform(0.05, 0.15)])
    if kind == KP.KIND_SPOINT:
        P = np.column_stack([rng.uniform(-0.2, 0.2, (4, 2)), rng.uniform(0.4, 1.0, 4)])
        return P.reshape(-1)
    a = rng.normal(size=3)
    a[2] *= 0.3
    a /= np.linalg.norm(a)
    return np.array([*rng.uniform(-0.1, 0.1, 2), rng.uniform(0.5, 0.9), *a,
                     rng.uniform(0.04, 0.1), 0.3])


def true_features(kind, geo, wMc):
    N = geo.size // 3 if kind == KP.KIND_SPOINT else 1
    mb = KP.BLOCK_SIZE[kind]
    s, chi, img = np.empty((N, mb)), np.empty(N), np.empty((N, 4))
    assert KR.true_features_into(kind, geo, np.ascontiguousarray(wMc), s, chi, img) == 0
    return s, chi


def along(kind, geo, M0, u, t):
    return true_features(kind, geo, M0 @ se3_exp(np.asarray(u) * t))


def rates(kind, s, chi, u):
    sd, cd, om = np.empty_like(s), np.empty_like(chi), np.empty(s.shape[1])
    KP.feature_rates_into(kind, s, chi, np.asarray(u, dtype=np.float64), sd, cd, om)
    return sd, cd


def L_of(kind, s, chi):
    L = np.empty((s.size, 6))
    KP.interaction_matrix_into(kind, s, chi, L)
    return L


def start_pose(rng):
    return pose_from_tu(rng.uniform(-0.02, 0.02, 3), rng.uniform(-0.1, 0.1, 3))


@pytest.mark.parametrize("kind", KINDS)
def test_feature_rates_match_geometry(kind):
    """[P] Eq. (1): ``s_dot = f_m + Omega^T chi`` and ``chi_dot = f_u`` against central
    differences of the true features; ``L_s u = s_dot``."""
    rng = np.random.default_rng(10 + kind)
    for _ in range(5):
        geo = random_geo(kind, rng)
        M0 = start_pose(rng)
        u = rng.uniform(-0.3, 0.3, 6)
        s, chi = along(kind, geo, M0, u, 0.0)
        h = 1e-5
        sp, cp = along(kind, geo, M0, u, h)
        sm, cm = along(kind, geo, M0, u, -h)
        sd, cd = rates(kind, s, chi, u)
        np.testing.assert_allclose(sd, (sp - sm) / (2 * h), atol=1e-7 * max(1, abs(s).max()))
        np.testing.assert_allclose(cd, (cp - cm) / (2 * h), atol=1e-7 * chi.max() ** 2)
        np.testing.assert_allclose(L_of(kind, s, chi) @ u, sd.reshape(-1), atol=1e-12 * abs(
            sd).max() + 1e-14)


@pytest.mark.parametrize("kind", KINDS)
def test_interaction_matrix_dot_matches_geometry(kind):
    """``L_s_dot`` along ``(s_dot, chi_dot)`` against central differences of ``L_s`` on
    the true trajectory."""
    rng = np.random.default_rng(20 + kind)
    geo = random_geo(kind, rng)
    M0 = start_pose(rng)
    u = rng.uniform(-0.3, 0.3, 6)
    s, chi = along(kind, geo, M0, u, 0.0)
    sd, cd = rates(kind, s, chi, u)
    Ld = np.empty((s.size, 6))
    KP.interaction_matrix_dot_into(kind, s, chi, sd, cd, Ld)
    h = 1e-5
    num = (L_of(kind, *along(kind, geo, M0, u, h)) - L_of(kind, *along(kind, geo, M0, u, -h)))
    np.testing.assert_allclose(Ld, num / (2 * h), atol=1e-6 * max(1.0, abs(Ld).max()))


@pytest.mark.parametrize("kind", KINDS)
def test_sigma2_and_its_rate(kind):
    """``sigma^2 = Omega Omega^T``; ``J_v = d sigma^2 / d v``; along a true trajectory with
    ``v(t) = v0 + a t`` (``w`` constant), ``d/dt sigma^2 = J_v a + J_s s_dot`` ([P] Eq. (3))."""
    rng = np.random.default_rng(30 + kind)
    geo = random_geo(kind, rng)
    M0 = start_pose(rng)
    u = rng.uniform(-0.3, 0.3, 6)
    acc = rng.uniform(-0.5, 0.5, 3)
    s, chi = along(kind, geo, M0, u, 0.0)
    N = s.shape[0]
    # Omega Omega^T from the SfM form: Omega^T = (s_dot - f_m) / chi
    sd, _ = rates(kind, s, chi, u)
    u0 = u.copy()
    u0[:3] = 0.0
    fm, _ = rates(kind, s, chi, u0)  # v = 0: s_dot = f_m
    total = float(sum(np.sum(((sd[i] - fm[i]) / chi[i]) ** 2) for i in range(N)))
    jv = np.zeros(3)
    sig2, bs = KP.sigma2_into(kind, s, u, sd, jv)
    assert sig2 == pytest.approx(total, rel=1e-10)
    # J_v by central differences in v
    num = np.zeros(3)
    for k in range(3):
        d = np.zeros(6)
        d[k] = 1e-6
        num[k] = (KP.sigma2_into(kind, s, u + d, sd, np.zeros(3))[0]
                  - KP.sigma2_into(kind, s, u - d, sd, np.zeros(3))[0]) / 2e-6
    np.testing.assert_allclose(jv, num, atol=1e-7)

    # d/dt sigma^2 on the true trajectory of a camera accelerating by ``acc``
    def sig_at(t):
        # the pose under u(t) = (v0 + acc t, w): integrate finely (RK-free: small steps)
        M = M0.copy()
        n = 200
        for j in range(n):
            tj = (j + 0.5) * t / n
            uj = u.copy()
            uj[:3] += acc * tj
            M = M @ se3_exp(uj * (t / n))
        sj, _ = true_features(kind, geo, M)
        ut = u.copy()
        ut[:3] += acc * t
        return KP.sigma2_into(kind, sj, ut, sj, np.zeros(3))[0]

    h = 1e-4
    rate = (sig_at(h) - sig_at(-h)) / (2 * h)
    assert jv @ acc + bs == pytest.approx(rate, rel=1e-5, abs=1e-8)


def test_sphere_ellipse_matches_visp():
    """The sphere's image (centre, n20, n11, n02) against ``vpSphere::projection``."""

    def visp(X0, Y0, Z0, r):  # ViSP's formulas, transcribed independently
        s = Z0 * Z0 - r * r
        xc, yc = X0 * Z0 / s, Y0 * Z0 / s
        if abs(X0) > 1e-6:
            e = Y0 / X0
            b = r / math.sqrt(s)
            a = r * math.sqrt(X0 * X0 + Y0 * Y0 + Z0 * Z0 - r * r) / s
            E, A, B = (e, a, b) if abs(e) <= 1 else (-1 / e, b, a)
        else:
            E, A, B = 0.0, r / math.sqrt(s), r * math.sqrt(Y0 * Y0 + Z0 * Z0 - r * r) / s
        det = 4 * (1 + E * E)
        return (xc, yc, (A * A + (B * E) ** 2) / det, (A * A - B * B) * E / det,
                (B * B + (A * E) ** 2) / det)

    rng = np.random.default_rng(1)
    for _ in range(50):
        P0 = np.array([*rng.uniform(-0.3, 0.3, 2), rng.uniform(0.4, 1.5)])
        r = rng.uniform(0.02, 0.3)
        s, _ = FS.features(P0, r)
        np.testing.assert_allclose(FS.ellipse(s), visp(*P0, r), rtol=1e-9, atol=1e-12)
        # and back: the ellipse gives s, the conic of the contour gives s
        np.testing.assert_allclose(FS.features_from_ellipse(*FS.ellipse(s)), s, rtol=1e-8)
        np.testing.assert_allclose(FS.features_from_conic(FS.fit_conic(
            FS.contour_points(s, 12))), s, rtol=1e-7)
        np.testing.assert_allclose(FS.features_from_conic(-3.0 * FS.conic(s)), s, rtol=1e-9)


def test_cylinder_limbs_match_visp():
    """The two limb lines of ``s = (h, a)`` against ``vpCylinder::projection`` (as image
    lines: equal up to the orientation ``(rho, theta) ~ (-rho, theta + pi)``), and back."""

    def visp(A, B, C, X0, Y0, Z0, R):  # ViSP's formulas, transcribed independently
        zero = A * X0 + B * Y0 + C * Z0
        s = 1 / math.sqrt(X0 * X0 + Y0 * Y0 + Z0 * Z0 - R * R - zero * zero)
        a, b, c = X0 - A * zero, Y0 - B * zero, Z0 - C * zero
        x0, y0, z0 = C * Y0 - B * Z0, A * Z0 - C * X0, B * X0 - A * Y0
        out = []
        for sg in (-1, 1):
            co, si = R * a * s + sg * x0, R * b * s + sg * y0
            e = math.hypot(co, si)
            out += [-(R * c * s + sg * z0) / e, math.atan2(si, co)]
        return out

    def homog(rho, th):
        v = np.array([math.cos(th), math.sin(th), -rho])
        return v / np.linalg.norm(v)

    rng = np.random.default_rng(2)
    for _ in range(50):
        a = rng.normal(size=3)
        a /= np.linalg.norm(a)
        X = np.array([*rng.uniform(-0.3, 0.3, 2), rng.uniform(0.5, 1.5)])
        R = rng.uniform(0.02, 0.2)
        s, _ = FC.features(X, a, R)
        mine = FC.limb_lines(s)
        ref = visp(*a, *X, R)
        # ViSP's first line is n_-, its second n_+
        for (r1, t1), (r2, t2) in (((mine[2], mine[3]), (ref[0], ref[1])),
                                   ((mine[0], mine[1]), (ref[2], ref[3]))):
            h1, h2 = homog(r1, t1), homog(r2, t2)
            assert min(np.linalg.norm(h1 - h2), np.linalg.norm(h1 + h2)) < 1e-9
        # back from the lines, in either order and orientation
        lines = np.array([-ref[0], ref[1] + math.pi, ref[2], ref[3]])
        prev = s + rng.normal(scale=0.02, size=6)
        np.testing.assert_allclose(FC.features_from_lines(lines, prev), s, rtol=1e-8,
                                   atol=1e-9)


def _observer(kind, S, U, chi_hat0, alpha, integ, dt):
    N, mb = S.shape[1:]
    op = np.array([alpha, 1e-9, 10.0, 1e-6, 1e6])
    s_hat = S[0].copy()
    chi_hat = np.full(N, chi_hat0)
    log = np.empty((S.shape[0], N))
    KP.observer_run(kind, s_hat, chi_hat, S, U, dt, op, 0, integ,
                    np.zeros(KP.OBSERVER_WORK.size(mb)), log)
    return log


@pytest.mark.parametrize("integ", [0, 1])
def test_sphere_observer_follows_the_reference_system(integ):
    """With ``v`` constant ``sigma^2 = |v|^2`` is held and the estimation error of (2) with
    the critical gain ``h = 2 sqrt(alpha) sigma`` is the reference system's: ``z(t) = z0 (1 +
    omega_n t) exp(-omega_n t)``, ``omega_n = sqrt(alpha) |v|`` (CDC 2013 framework)."""
    kind = KP.KIND_SPHERE
    geo = np.array([0.05, -0.02, 0.8, 0.1])
    u = np.array([0.03, -0.02, 0.01, 0.2, -0.1, 0.3])
    dt, T = 1e-3, 5000
    S = np.stack([along(kind, geo, np.eye(4), u, k * dt)[0] for k in range(T + 1)])
    U = np.tile(u, (T + 1, 1))
    alpha = 1500.0
    chi, z0 = 10.0, -12.0
    log = _observer(kind, S[:-1], U[:-1], chi - z0, alpha, integ, dt)
    z = chi - log[:, 0]
    wn = math.sqrt(alpha) * np.linalg.norm(u[:3])
    t = (np.arange(T) + 1) * dt
    ref = z0 * (1 + wn * t) * np.exp(-wn * t)
    # the measurement is held over each step: first order in dt whatever the integrator
    assert np.max(np.abs(z - ref)) < 2e-3 * abs(z0)
    assert abs(z[-1]) < 0.01 * abs(z0)


@pytest.mark.parametrize("integ", [0, 1])
def test_cylinder_observer_follows_the_reference_system(integ):
    """A pure translation (``w = 0``) keeps the cylinder's axis direction ``a`` and
    ``sigma^2 = |(I - a a^T) v|^2``: the estimation error of (2) is again the reference
    system's, ``omega_n = sqrt(alpha) |(I - a a^T) v|``; the component of ``v`` along the
    axis carries no information and does not enter ``omega_n``."""
    kind = KP.KIND_CYLINDER
    a = np.array([1.0, 0.2, 0.1]) / np.linalg.norm([1.0, 0.2, 0.1])
    geo = np.array([0.02, -0.03, 0.7, *a, 0.05, 0.3])
    u = np.array([0.04, -0.02, 0.015, 0.0, 0.0, 0.0])
    dt, T = 1e-3, 5000
    S = np.stack([along(kind, geo, np.eye(4), u, k * dt)[0] for k in range(T + 1)])
    U = np.tile(u, (T + 1, 1))
    alpha = 5000.0
    chi, z0 = 20.0, -15.0
    log = _observer(kind, S[:-1], U[:-1], chi - z0, alpha, integ, dt)
    z = chi - log[:, 0]
    v_perp = u[:3] - (u[:3] @ a) * a
    wn = math.sqrt(alpha) * np.linalg.norm(v_perp)
    t = (np.arange(T) + 1) * dt
    ref = z0 * (1 + wn * t) * np.exp(-wn * t)
    assert np.max(np.abs(z - ref)) < 2e-3 * abs(z0)
    assert abs(z[-1]) < 0.01 * abs(z0)
    # the axis' direction in the camera frame is held by the pure translation
    np.testing.assert_allclose(S[-1, 0, 3:], S[0, 0, 3:], atol=1e-12)


def _cylinder_chart(rng):
    """A cylinder, a goal pose and a start: the goal's features, its chart, the start's."""
    geo = random_geo(KP.KIND_CYLINDER, rng)
    s_star, _ = true_features(KP.KIND_CYLINDER, geo, np.eye(4))
    B = np.zeros((1, 6, KP.TASK_SIZE[KP.KIND_CYLINDER]))
    KP.task_basis_into(KP.KIND_CYLINDER, s_star, B)
    return geo, s_star, B


def test_cylinder_task_error_is_a_chart_with_its_interaction_matrix():
    """The cylinder's 4-coordinate task error ``e = B^T (s - s*)``: its rate along a true
    trajectory is ``L_e u`` (central differences), ``L_e_dot`` against central differences
    of ``L_e``, ``L_e`` has full row rank 4 (``L_s``: 4 of 6), ``e = 0`` at the goal and at
    the same axis with ``-a``, not at a pose moved within the manifold."""
    rng = np.random.default_rng(41)
    kind = KP.KIND_CYLINDER

    def task(s, chi):
        e = np.empty(4)
        KP.task_error_into(s, s_star, B, e)
        Le, Lf = np.empty((4, 6)), np.empty((6, 6))
        KP.task_interaction_into(kind, s, chi, B, Lf, Le)
        return e, Le

    for _ in range(4):
        geo, s_star, B = _cylinder_chart(rng)
        M0 = start_pose(rng)
        u = rng.uniform(-0.3, 0.3, 6)
        s, chi = along(kind, geo, M0, u, 0.0)
        e, Le = task(s, chi)
        h = 1e-5
        ep, Lp = task(*along(kind, geo, M0, u, h))
        em, Lm = task(*along(kind, geo, M0, u, -h))
        np.testing.assert_allclose(Le @ u, (ep - em) / (2 * h), atol=1e-7 * max(1, abs(s).max()))
        sv = np.linalg.svd(Le, compute_uv=False)
        assert sv[3] > 1e-3 * sv[0]
        assert np.linalg.matrix_rank(L_of(kind, s, chi), tol=1e-9 * sv[0]) == 4
        sd, cd = rates(kind, s, chi, u)
        Led, Lfd = np.empty((4, 6)), np.empty((6, 6))
        KP.task_interaction_dot_into(kind, s, chi, sd, cd, B, Lfd, Led)
        np.testing.assert_allclose(Led, (Lp - Lm) / (2 * h), atol=1e-6 * max(1.0, abs(Led).max()))
        e0, _ = task(s_star, chi)
        np.testing.assert_allclose(e0, 0.0, atol=1e-14)
        flip = s_star.copy()
        flip[0, 3:] *= -1.0
        np.testing.assert_allclose(task(flip, chi)[0], 0.0, atol=1e-14)
        assert np.linalg.norm(e) > 1e-3


def test_spherical_point_task_error_is_a_chart_with_its_interaction_matrix():
    """The spherical point's 2-coordinate task error ``e_i = B_i^T (s_i - s*_i)`` (the
    tangent plane at ``s*_i``): ``L_e u`` and ``L_e_dot`` against central differences,
    ``B_i`` orthonormal and orthogonal to ``s*_i``, rank 2 per point (6 for the four),
    ``e = 0`` at the goal."""
    rng = np.random.default_rng(43)
    kind = KP.KIND_SPOINT
    geo = random_geo(kind, rng)
    s_star, _ = true_features(kind, geo, np.eye(4))
    N = s_star.shape[0]
    B = np.zeros((N, 3, KP.TASK_SIZE[kind]))
    KP.task_basis_into(kind, s_star, B)
    for i in range(N):
        np.testing.assert_allclose(B[i].T @ B[i], np.eye(2), atol=1e-14)
        np.testing.assert_allclose(B[i].T @ s_star[i], 0.0, atol=1e-14)

    def task(s, chi):
        e = np.empty(2 * N)
        KP.task_error_into(s, s_star, B, e)
        Le, Lf = np.empty((2 * N, 6)), np.empty((3 * N, 6))
        KP.task_interaction_into(kind, s, chi, B, Lf, Le)
        return e, Le

    M0 = start_pose(rng)
    u = rng.uniform(-0.3, 0.3, 6)
    s, chi = along(kind, geo, M0, u, 0.0)
    e, Le = task(s, chi)
    h = 1e-5
    ep, Lp = task(*along(kind, geo, M0, u, h))
    em, Lm = task(*along(kind, geo, M0, u, -h))
    np.testing.assert_allclose(Le @ u, (ep - em) / (2 * h), atol=1e-8)
    for i in range(N):
        assert np.linalg.matrix_rank(Le[2 * i:2 * i + 2], tol=1e-6) == 2
    assert np.linalg.matrix_rank(Le, tol=1e-6) == 6
    sd, cd = rates(kind, s, chi, u)
    Led, Lfd = np.empty((2 * N, 6)), np.empty((3 * N, 6))
    KP.task_interaction_dot_into(kind, s, chi, sd, cd, B, Lfd, Led)
    np.testing.assert_allclose(Led, (Lp - Lm) / (2 * h), atol=1e-6 * max(1.0, abs(Led).max()))
    np.testing.assert_allclose(task(s_star, chi)[0], 0.0, atol=1e-14)
