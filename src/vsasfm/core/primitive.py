"""The paper's strategy on a primitive: the compiled loop for spheres, cylinders and points
under the spherical projection.

A *primitive* target is ``N`` blocks of ``m_b`` features with one unknown each: one sphere
(``m_b = 3``, :mod:`.sphere`), one cylinder (``m_b = 6``, :mod:`.cylinder`), or ``N`` points
under the spherical projection (``m_b = 3``, :mod:`.spoint`). Every formula of a block (its
``f_m``, ``Omega``, ``f_u`` of [P] Eq. (1), its interaction rows and their derivative, its
``sigma^2`` with ``J_v``, ``J_s`` of Eq. (3)-(4)) lives in that block's module; this module
dispatches on the kind and composes them with the generic kernels of
:mod:`vsasfm.core.kernels`, imported, not rewritten: the laws (9) and (10)
(``classical_command_into``, ``norm_jacobian_into``, ``norm_law_into``), the alignment of
(15) (``alignment_into``, ``r_align_into``), the switching of Fig. 1 and Sec. III-C
(``switching_lambda``, ``next_phase``), the guard of (10) (``norm_singularity``), the
observer gain (``observer_gain_pt``), the joint-limit avoidance, the limits' scalings and
the robot kinematics. What is written here is what depends on the block layout: the task
kinematics, the observer (2) over blocks, the active term (8) summed over the blocks, and
the tick; the scene (the exact features of a primitive seen from a pose, its image
extents) and the compiled run are in :mod:`.primitive_run`.

The observer (2) over a block, ``H = h I_(m_b)``. With ``xi = s - s_hat``, ``z = chi -
chi_hat`` and ``(s, u)`` given, the error obeys ``xi_dot = Omega^T z - h xi`` and ``z_dot =
-alpha Omega xi + f_u(s, chi, u) - f_u(s, chi_hat, u)``. For the sphere and the cylinder
``f_u = 0``; with ``sigma^2 = Omega Omega^T`` held, the component ``eta = Omega xi / sigma``
gives ``eta_dot = sigma z - h eta``, ``z_dot = -alpha sigma eta``, i.e.

    z_ddot + h z_dot + alpha sigma^2 z = 0,

the reference second-order system of the CDC 2013 framework with ``omega_n = sqrt(alpha)
sigma`` and ``h = 2 zeta omega_n``: ``h_mode = "critical"`` (``zeta = 1``, floored at
``h_min``) is the gain of the points (:func:`vsasfm.core.kernels.observer_gain_pt` with
``(sigma, 0)``), and the closed form ``z(t) = z0 (1 + omega_n t) exp(-omega_n t)`` holds
exactly whenever ``v`` is constant (``sigma^2 = |v|^2`` for a sphere), which
``tests/test_primitives.py`` checks. The components of ``xi`` orthogonal to ``Omega^T``
decay at the rate ``h`` and do not reach ``z``.

Only ``active.strategy = "paper"`` ([P] Eq. (8)) and ``"normalized"`` are compiled for
primitives. The robust profile's additions run here too: the estimation-aware switch's
excitation measure and its hold of phase 1 (:func:`excitation_rate_blocks`,
:func:`controller_core`; the points' gathering law, which regulates the image centroid of
point features, is not used) and the QP of law (9) under the joint limits
(``control.limits = "qp"``, :func:`vsasfm.core.boxqp.limit_qp_into` on the task's ``J``,
after each plant step as in the fused loop).
"""

from __future__ import annotations

import math

from numba import njit

from . import kernels as K
from .cylinder import (
    M_CYL,
    M_TASK_CYL,
    dot_rows_cyl,
    f_m_cyl,
    f_u_cyl,
    omega_cyl,
    rows_cyl,
    sigma2_cyl,
    task_basis_cyl,
)
from .layout import Layout, declare
from .sphere import (
    M_SPHERE,
    dot_rows_sph,
    f_m_sph,
    f_u_sph,
    omega_sph,
    rows_sph,
    sigma2_sph,
)
from .spoint import (
    M_SPOINT,
    M_TASK_SPOINT,
    dot_rows_spt,
    f_m_spt,
    f_u_spt,
    omega_spt,
    rows_spt,
    sigma2_spt,
    task_basis_spt,
)
from .terms import climb_into, joint_gradient_into

_jit = njit(cache=True, error_model="numpy", nogil=True)
_jit_inline = njit(cache=True, error_model="numpy", nogil=True, inline="always")

#: the kinds of primitive blocks
KIND_SPHERE, KIND_SPOINT, KIND_CYLINDER = 0, 1, 2
#: features per block of each kind
BLOCK_SIZE = (M_SPHERE, M_SPOINT, M_CYL)
#: coordinates of each kind's task error per block (the chart of :func:`task_basis_into`)
TASK_SIZE = (M_SPHERE, M_TASK_SPOINT, M_TASK_CYL)



#: the observer's scratch per block (:func:`observer_step_into`; ``m_b`` floats each)
OBSERVER_WORK = declare(Layout("PrimObserverWork", "mb", [
    ("f_m", "mb", "f_m of [P] Eq. (1) of the block"),
    ("omega", "mb", "Omega of Eq. (1) of the block"),
    ("k1", "mb", "the field at the step's start (RK4 stage 1)"),
    ("k2", "mb", "RK4 stage 2"),
    ("k3", "mb", "RK4 stage 3"),
    ("k4", "mb", "RK4 stage 4"),
    ("x", "mb", "the features where a stage is evaluated"),
], "observer_work_size", "carve_observer_work"), globals())

#: the controller's temporaries on a primitive (:func:`controller_core`): ``m = N m_t``
#: task coordinates, ``n`` joint velocities
CONTROLLER_WORK = declare(Layout("PrimControllerWork", "N mb mt n", [
    ("L", "N * mt, 6", "task matrix L = B^T L_s"),
    ("L_dot", "N * mt, 6", "its derivative"),
    ("J", "N * mt, n", "task Jacobian L J_C"),
    ("J_dot", "N * mt, n", "its derivative"),
    ("qr_a", "N * mt, n", "QR scratch of the pseudo-inverse"),
    ("e", "N * mt", "task error B^T (s - s*)"),
    ("e_dot", "N * mt", "its rate B^T s_dot"),
    ("delta", "N * mt", "delta of (15)"),
    ("qr_rhs", "N * mt", "QR right-hand side"),
    ("qr_b", "N * mt", "QR scratch"),
    ("qr_v", "N * mt", "QR Householder vector"),
    ("chi_hat_dot", "N", "f_u of each block"),
    ("u", "6", "camera twist J_C q_dot"),
    ("r", "n", "secondary term r of (10)"),
    ("J_nu", "n", "J_nu of (10)"),
    ("J_nu_dot", "n", "its derivative"),
    ("A", "n", "the active term's gradient A = J_v J_C,v"),
    ("eJ", "n", "e^T J"),
    ("tmp", "n", "scratch"),
    ("jv", "3", "J_v = d sigma^2 / d v of the blocks"),
    ("q_classical", "n", "(9)'s command, for the guard of (10)"),
    ("r_classical", "n", "(9)'s null-space damping, for the guard of (10)"),
    ("P", "n, n", "projector of (10)"),
    ("R_inv", "n, n", "R^-1 of the QR"),
    ("V", "n, n", "Jacobi SVD's V"),
    ("s_dot_bar", "N, mb", "the features' rate"),
    ("L_s", "N * mb, 6", "the blocks' interaction rows"),
    ("L_s_dot", "N * mb, 6", "their derivative"),
    ("basis", "N, mb, mt", "the task error's chart B (:func:`task_basis_into`)"),
    ("om", "mb", "Omega scratch"),
], "controller_work_size", "carve_controller_work"), globals())


# ----------------------------------------------------------------------------- dispatch
@_jit_inline
def block_fm(kind, s, u, out, o):
    """``f_m`` of one block into ``out[o:o+m_b]``."""
    if kind == KIND_SPHERE:
        f_m_sph(s, u, out, o)
    elif kind == KIND_SPOINT:
        f_m_spt(s, u, out, o)
    else:
        f_m_cyl(s, u, out, o)


@_jit_inline
def block_omega(kind, s, u, out, o):
    """``Omega^T`` (the column of [P] Eq. (1)) of one block into ``out[o:o+m_b]``."""
    if kind == KIND_SPHERE:
        omega_sph(s, u, out, o)
    elif kind == KIND_SPOINT:
        omega_spt(s, u, out, o)
    else:
        omega_cyl(s, u, out, o)


@_jit_inline
def block_fu(kind, s, c, u):
    """``f_u(s, chi, u)`` of one block."""
    if kind == KIND_SPHERE:
        return f_u_sph(s, c, u)
    if kind == KIND_SPOINT:
        return f_u_spt(s, c, u)
    return f_u_cyl(s, c, u)


@_jit_inline
def block_rows(kind, s, c, L, r):
    """The block's rows of ``L_s`` from row ``r``."""
    if kind == KIND_SPHERE:
        rows_sph(s, c, L, r)
    elif kind == KIND_SPOINT:
        rows_spt(s, c, L, r)
    else:
        rows_cyl(s, c, L, r)


@_jit_inline
def block_dot_rows(kind, s, c, sd, cd, Ld, r):
    """The block's rows of ``L_s_dot`` along ``(s_dot, chi_dot)`` from row ``r``."""
    if kind == KIND_SPHERE:
        dot_rows_sph(s, c, sd, cd, Ld, r)
    elif kind == KIND_SPOINT:
        dot_rows_spt(s, c, sd, cd, Ld, r)
    else:
        dot_rows_cyl(s, c, sd, cd, Ld, r)


@_jit_inline
def block_sigma2(kind, s, u, sd, jv):
    """``(sigma_i^2, J_s,i s_dot_i)`` of one block; ``J_v,i`` added into ``jv`` (3)."""
    if kind == KIND_SPHERE:
        return sigma2_sph(s, u, sd, jv)
    if kind == KIND_SPOINT:
        return sigma2_spt(s, u, sd, jv)
    return sigma2_cyl(s, u, sd, jv)


# ----------------------------------------------------------------------------- features
@_jit
def feature_rates_into(kind, s, chi, u, sd, cd, om):
    """[P] Eq. (1) per block: ``s_dot = f_m + Omega^T chi`` (N, m_b), ``chi_dot = f_u`` (N,).
    ``om`` (m_b) is scratch."""
    N, mb = s.shape
    for i in range(N):
        block_fm(kind, s[i], u, sd[i], 0)
        block_omega(kind, s[i], u, om, 0)
        for k in range(mb):
            sd[i, k] += om[k] * chi[i]
        cd[i] = block_fu(kind, s[i], chi[i], u)


@_jit
def interaction_matrix_into(kind, s, chi, L):
    """Stacked ``L_s`` (N m_b x 6)."""
    N, mb = s.shape
    for i in range(N):
        block_rows(kind, s[i], chi[i], L, i * mb)


@_jit
def interaction_matrix_dot_into(kind, s, chi, sd, cd, Ld):
    """Stacked ``L_s_dot`` (N m_b x 6) along ``(s_dot, chi_dot)``."""
    N, mb = s.shape
    for i in range(N):
        block_dot_rows(kind, s[i], chi[i], sd[i], cd[i], Ld, i * mb)


@_jit
def sigma2_into(kind, s, u, sd, jv):
    """``sigma^2 = sum_i Omega_i Omega_i^T`` ([P] Sec. IV), ``J_v = sum_i J_v,i`` into ``jv``
    and ``sum_i J_s,i s_dot_i``: ``d/dt sigma^2 = J_v v_dot + sum_i J_s,i s_dot_i`` (Eq. (3))."""
    jv[0] = 0.0
    jv[1] = 0.0
    jv[2] = 0.0
    sig2 = 0.0
    bs = 0.0
    for i in range(s.shape[0]):
        a, b = block_sigma2(kind, s[i], u, sd[i], jv)
        sig2 += a
        bs += b
    return sig2, bs


@_jit_inline
def excitation_rate_blocks(kind, s, u, alpha, om):
    """The rate of the estimation-aware switch's excitation measure on a primitive,
    ``alpha sum_i sigma_i^2 / N`` (1/s), as :func:`vsasfm.core.gathering.excitation_rate`
    for the points: with ``sigma_i^2 = Omega_i Omega_i^T`` held the block's error obeys the
    reference system of the module docstring, ``omega_n^2 = alpha sigma_i^2``, so ``alpha
    int sigma_i^2 dt`` counts its e-folds. ``om`` (m_b) is scratch."""
    N, mb = s.shape
    acc = 0.0
    for i in range(N):
        block_omega(kind, s[i], u, om, 0)
        for k in range(mb):
            acc += om[k] * om[k]
    return alpha * acc / N


# ----------------------------------------------------------------------------- observer
@_jit_inline
def _field(kind, s, u, alpha, h, fm, om, sh, ch, out):
    """[P] Eq. (2) for one block at ``(s_hat, chi_hat) = (sh, ch)`` into ``out`` (m_b);
    returns ``chi_hat_dot``: ``s_hat_dot = f_m + Omega^T chi_hat + h xi``, ``chi_hat_dot =
    f_u(s, chi_hat, u) + alpha Omega xi``."""
    acc = 0.0
    for k in range(s.shape[0]):
        xi = s[k] - sh[k]
        out[k] = fm[k] + om[k] * ch + h * xi
        acc += om[k] * xi
    return block_fu(kind, s, ch, u) + alpha * acc


@_jit_inline
def observer_step_into(kind, s_hat, chi_hat, s, u, dt, op, h_mode, integrator, ow):
    """One step of [P] Eq. (2) with ``(s, u)`` held, in place on ``(s_hat, chi_hat)``;
    ``H = h_i I``, ``h_i`` of :func:`vsasfm.core.kernels.observer_gain_pt` on ``sigma_i``
    (see the module docstring). Euler or RK4; ``chi_hat`` projected on ``[chi_min,
    chi_max]``. ``ow``: the scratch of :data:`OBSERVER_WORK`."""
    alpha = op[K.O_ALPHA]
    fm = ow.f_m
    om = ow.omega
    k1 = ow.k1
    k2 = ow.k2
    k3 = ow.k3
    k4 = ow.k4
    x = ow.x
    N, mb = s.shape
    for i in range(N):
        si = s[i]
        block_fm(kind, si, u, fm, 0)
        block_omega(kind, si, u, om, 0)
        sg = 0.0
        for k in range(mb):
            sg += om[k] * om[k]
        h = K.observer_gain_pt(math.sqrt(sg), 0.0, op, h_mode)
        c0 = chi_hat[i]
        c1k = _field(kind, si, u, alpha, h, fm, om, s_hat[i], c0, k1)
        if integrator == K.INT_EULER:
            for k in range(mb):
                s_hat[i, k] += dt * k1[k]
            c1 = c0 + dt * c1k
        else:
            hdt = 0.5 * dt
            for k in range(mb):
                x[k] = s_hat[i, k] + hdt * k1[k]
            c2k = _field(kind, si, u, alpha, h, fm, om, x, c0 + hdt * c1k, k2)
            for k in range(mb):
                x[k] = s_hat[i, k] + hdt * k2[k]
            c3k = _field(kind, si, u, alpha, h, fm, om, x, c0 + hdt * c2k, k3)
            for k in range(mb):
                x[k] = s_hat[i, k] + dt * k3[k]
            c4k = _field(kind, si, u, alpha, h, fm, om, x, c0 + dt * c3k, k4)
            d6 = dt / 6.0
            for k in range(mb):
                s_hat[i, k] += d6 * (k1[k] + 2.0 * k2[k] + 2.0 * k3[k] + k4[k])
            c1 = c0 + d6 * (c1k + 2.0 * c2k + 2.0 * c3k + c4k)
        if c1 < op[K.O_CHIMIN]:
            c1 = op[K.O_CHIMIN]
        elif c1 > op[K.O_CHIMAX]:
            c1 = op[K.O_CHIMAX]
        chi_hat[i] = c1


@_jit
def observer_run(kind, s_hat, chi_hat, S, U, dt, op, h_mode, integrator, ow, chi_log):
    """:func:`observer_step_into` over a sequence of measurements ``S`` (T, N, m_b) and
    twists ``U`` (T, 6); ``chi_hat`` after each step into ``chi_log`` (T, N). For tests and
    offline estimation. ``ow``: a buffer of :data:`OBSERVER_WORK` (``m_b`` = ``S.shape[2]``)."""
    ow = carve_observer_work(ow, S.shape[2])  # noqa: F821 - declared above
    for t in range(S.shape[0]):
        observer_step_into(kind, s_hat, chi_hat, S[t], U[t], dt, op, h_mode, integrator, ow)
        for i in range(chi_hat.shape[0]):
            chi_log[t, i] = chi_hat[i]


@_jit_inline
def predict_into(kind, s, chi, u, dt, om, fm):
    """One explicit-Euler step of the feature model in place: ``s += dt (f_m + Omega^T
    chi)`` (the between-frames predictor, as for the points, :mod:`vsasfm.loop`)."""
    N, mb = s.shape
    for i in range(N):
        block_fm(kind, s[i], u, fm, 0)
        block_omega(kind, s[i], u, om, 0)
        for k in range(mb):
            s[i, k] += dt * (fm[k] + om[k] * chi[i])


# ----------------------------------------------------------------------------- controller
@_jit_inline
def task_rows_into(B, Lf, r0, mb, L, t0):
    """Rows ``t0 .. t0+m_t`` of the task's matrix: ``B^T`` (m_t x m_b) times the block's
    rows ``r0 .. r0+m_b`` of ``Lf`` (the chart is constant: ``d/dt (B^T L_s) = B^T
    L_s_dot``)."""
    mt = B.shape[1]
    for j in range(mt):
        for c in range(L.shape[1]):
            acc = 0.0
            for k in range(mb):
                acc += B[k, j] * Lf[r0 + k, c]
            L[t0 + j, c] = acc


@_jit_inline
def task_vec_into(B, x, y, out, t0):
    """``out[t0 .. t0+m_t] = B^T (x - y)`` for one block (``y`` may be ``x`` minus a rate:
    pass a zero ``y`` for ``B^T x``)."""
    mt = B.shape[1]
    for j in range(mt):
        acc = 0.0
        for k in range(B.shape[0]):
            acc += B[k, j] * (x[k] - y[k])
        out[t0 + j] = acc


@_jit
def task_basis_into(kind, s_star, B):
    """The chart of the task error of each block into ``B`` (N, m_b, m_t): ``e_i = B_i^T
    (s_i - s*_i)``: the identity for the sphere (``e = s - s*``, 3 features of 3 dof); the
    cylinder's 4 coordinates of :func:`vsasfm.core.cylinder.task_basis_cyl` (6 features of
    4 dof); a spherical point's 2 of :func:`vsasfm.core.spoint.task_basis_spt` (3 of 2)."""
    N, mb, mt = B.shape
    for i in range(N):
        if kind == KIND_CYLINDER:
            task_basis_cyl(s_star[i], B[i])
        elif kind == KIND_SPOINT:
            task_basis_spt(s_star[i], B[i])
        else:
            for k in range(mb):
                for j in range(mt):
                    B[i, k, j] = 1.0 if k == j else 0.0


@_jit
def task_error_into(s, s_star, B, e):
    """The task error ``e`` (N m_t) of the features ``s`` (N, m_b) in the chart ``B``."""
    mt = B.shape[2]
    for i in range(s.shape[0]):
        task_vec_into(B[i], s[i], s_star[i], e, i * mt)


@_jit
def task_interaction_into(kind, s, chi, B, Lf, L):
    """The task's interaction matrix ``L_e = B^T L_s`` (N m_t x 6); ``Lf`` (N m_b x 6)
    receives ``L_s``."""
    N, mb = s.shape
    mt = B.shape[2]
    for i in range(N):
        block_rows(kind, s[i], chi[i], Lf, i * mb)
        task_rows_into(B[i], Lf, i * mb, mb, L, i * mt)


@_jit
def task_interaction_dot_into(kind, s, chi, sd, cd, B, Lfd, Ld):
    """``L_e_dot = B^T L_s_dot`` (N m_t x 6) along ``(s_dot, chi_dot)``; ``Lfd`` scratch."""
    N, mb = s.shape
    mt = B.shape[2]
    for i in range(N):
        block_dot_rows(kind, s[i], chi[i], sd[i], cd[i], Lfd, i * mb)
        task_rows_into(B[i], Lfd, i * mb, mb, Ld, i * mt)


@_jit_inline
def task_kinematics_into(kind, s, chi, qd, s_star, JC, JCd, is_free, ws):
    """``u = J_C q_dot``, the task error ``e = B^T (s - s*)`` in the chart ``B`` of
    :func:`task_basis_into`, ``e_dot = B^T s_dot``, ``chi_hat_dot = f_u``, ``L = B^T L_s``,
    ``L_dot = B^T L_s_dot``, ``J = L J_C``, ``J_dot = L_dot J_C + L J_C_dot`` ([P] Sec.
    III-A) into the workspace ``ws`` (:data:`CONTROLLER_WORK`)."""
    L = ws.L
    Ld = ws.L_dot
    J = ws.J
    Jd = ws.J_dot
    chid = ws.chi_hat_dot
    u = ws.u
    sdb = ws.s_dot_bar
    Lf = ws.L_s
    Lfd = ws.L_s_dot
    B = ws.basis
    om = ws.om
    N, mb = s.shape
    mt = B.shape[2]
    e = ws.e
    ed = ws.e_dot
    K.camera_twist_into(JC, qd, u)
    feature_rates_into(kind, s, chi, u, sdb, chid, om)
    for i in range(N):
        block_rows(kind, s[i], chi[i], Lf, i * mb)
        block_dot_rows(kind, s[i], chi[i], sdb[i], chid[i], Lfd, i * mb)
        task_rows_into(B[i], Lf, i * mb, mb, L, i * mt)
        task_rows_into(B[i], Lfd, i * mb, mb, Ld, i * mt)
        task_vec_into(B[i], s[i], s_star[i], e, i * mt)
        for j in range(mt):
            acc = 0.0
            for k in range(mb):
                acc += B[i, k, j] * sdb[i, k]
            ed[i * mt + j] = acc
    m = N * mt
    K.task_jacobians_into(L, Ld, JC, JCd, is_free, m, J, Jd)


@_jit_inline
def active_term_into(kind, s, u, sdb, JC, JCd, qd, g, A, jv, out):
    """[P] Eq. (8) summed over the blocks (Sec. IV) into ``out`` (n); returns ``sigma^2``.

    ``A = J_v J_C,v`` (``J_C,v``: the linear-velocity rows), ``b = J_v J_C_dot,v q_dot +
    sum_i J_s,i s_dot_i``; ``q_ddot_sigma = k_sigma A^T - A^+ b`` so that ``d/dt sigma^2 =
    k_sigma |A|^2`` (Eq. (7)); ``|A|^2`` floored at ``eps_norm`` (``A = 0`` at ``v = 0``),
    as :func:`vsasfm.core.kernels.active_term_into` does for the points. With
    ``active.strategy = "normalized"`` the climbing part is ``k_sigma A^T / |A|`` (as
    :func:`vsasfm.core.kernels.active_normalized_into`: a push of constant magnitude, which
    the damping ``-k_d1 q_dot`` of (11) balances at a speed of about ``k_sigma / k_d1``)."""
    sig2, bs = sigma2_into(kind, s, u, sdb, jv)
    bb, AA = joint_gradient_into(jv[0], jv[1], jv[2], bs, JC, JCd, qd, A)
    climb_into(A, bb, AA, g, g[K.G_ASTRAT] == K.ACTIVE_NORMALIZED, out)
    return sig2


@_jit_inline
def classical_into(J, Jd, e, ed, qd, g, QA, rhs, qb, qv, Rinv, V, r, tmp, out):
    """Law (9) and the self-motion damping ``(I - J^+ J)(-k_d1 q_dot)`` of its null space,
    whatever the shape of ``J``: a primitive's ``J`` has a null space by construction (the
    cylinder's 6 x 6 ``J`` has rank 4), where ``q_dot`` would otherwise keep what it
    gathered in phases 1-2 (:func:`vsasfm.core.kernels.add_null_space_into`; 0 when ``J``
    has full column rank)."""
    n = qd.shape[0]
    K.classical_law_into(J, Jd, e, ed, qd, g, QA, rhs, qb, qv, Rinv, V, out)
    for j in range(n):
        r[j] = -g[K.G_KD1] * qd[j]
    K.add_null_space_into(J, r, g[K.G_RCOND], QA, rhs, qb, qv, Rinv, V, tmp, out)


@_jit_inline
def controller_core(kind, s, chi, qd, s_star, phase_in, strategy, skip2, g, JC, JCd, is_free,
                    ws, qdd, diag, q, jl, lims, excite):
    """The controller of [P] Sec. III-C on a primitive: the phase machine, then (9) in phase
    3, or (10) with ``r`` of (16) (of (11) alone with ``skip2``) in phases 1-2, with the
    guard of (10) (``gains.mu_guard``) and the joint-limit avoidance in ``r``, exactly as
    :func:`vsasfm.core.kernels.controller_core` does for the points (whose docstring gives
    the details). With the estimation-aware switch (``g[G_EAW]``) the accumulated
    excitation ``excite`` (:func:`excitation_rate_blocks`) holds phase 1 while the
    gathering weight of :func:`vsasfm.core.kernels.gather_weight` is positive (the phase
    machine does not move to (9) before the estimate has had ``switching.excitation_efolds``
    e-folds); the points' gathering phase 0 is not entered. Writes ``q_ddot`` into ``qdd``
    and the ``D_*`` diagnostics into ``diag``; returns the phase."""
    n = qd.shape[0]
    J = ws.J
    Jd = ws.J_dot
    QA = ws.qr_a
    u = ws.u
    P = ws.P
    Rinv = ws.R_inv
    V = ws.V
    sdb = ws.s_dot_bar
    e = ws.e
    ed = ws.e_dot
    delta = ws.delta
    rhs = ws.qr_rhs
    qb = ws.qr_b
    qv = ws.qr_v
    r = ws.r
    Jnu = ws.J_nu
    Jnud = ws.J_nu_dot
    A = ws.A
    eJ = ws.eJ
    tmp = ws.tmp
    jv = ws.jv
    qe = ws.q_classical
    task_kinematics_into(kind, s, chi, qd, s_star, JC, JCd, is_free, ws)
    ee, eed = K.error_products(e, ed)
    nu = math.sqrt(ee)
    nu_dot = eed / nu if nu > g[K.G_EPSNU] else 0.0
    dsq = K.alignment_into(e, ed, ee, eed, delta)
    ph = phase_in
    w = K.gather_weight(excite, g) if strategy == K.STRAT_THREE_PHASE else 0.0
    if strategy == K.STRAT_THREE_PHASE and not (w > 0.0 and ph <= K.PHASE_NORM_ACTIVE):
        ph = K.next_phase(ph, nu, dsq, g, skip2)
    lam = K.switching_lambda(nu, g)
    rho = 0.0
    mu = 0.0
    h = 0.0
    jlw = 0.0
    if ph == K.PHASE_CLASSICAL:
        classical_into(J, Jd, e, ed, qd, g, QA, rhs, qb, qv, Rinv, V, r, tmp, qdd)
        sig2, _bs = sigma2_into(kind, s, u, sdb, jv)
    else:
        sig2 = active_term_into(kind, s, u, sdb, JC, JCd, qd, g, A, jv, r)
        for j in range(n):
            r[j] = r[j] - g[K.G_KD1] * qd[j]  # r of (11)
        if not skip2:
            K.r_align_into(J, delta, g[K.G_KD2], tmp)
            for j in range(n):
                r[j] = lam * r[j] + (1.0 - lam) * tmp[j]  # r of (16)
        else:
            lam = 1.0
        jlw = K.joint_limit_term_into(q, qd, jl, lims, r)
        nu_dot_n = K.norm_jacobian_into(e, ed, J, Jd, qd, nu, g, Jnu, Jnud, eJ)
        K.norm_law_into(Jnu, Jnud, qd, nu, nu_dot_n, r, g, P, qdd)
        if g[K.G_MUG] > 0.0:
            classical_into(J, Jd, e, ed, qd, g, QA, rhs, qb, qv, Rinv, V, ws.r_classical, tmp,
                           qe)
            rho, mu, h = K.norm_singularity(Jnu, J, K.norm_task_rhs(Jnud, qd, nu, nu_dot_n, g),
                                            qe, g)
            if K.guard_handover_into(h, mu, g, qe, qdd):
                ph = K.PHASE_CLASSICAL
    diag[K.D_NU] = nu
    diag[K.D_NU_DOT] = nu_dot
    diag[K.D_DELTA_SQ] = dsq
    diag[K.D_SIGMA2] = sig2
    diag[K.D_LAM] = lam
    diag[K.D_PHASE] = ph
    diag[K.D_RHO] = rho
    diag[K.D_MU] = mu
    diag[K.D_HANDOVER] = h
    diag[K.D_JLW] = jlw
    diag[K.D_EXCITE] = excite
    diag[K.D_GATHER] = w
    return ph


@_jit
def controller_eval(kind, s, chi, qd, s_star, phase_in, strategy, skip2, g, JC, JCd, is_free,
                    ws, q, jl, lims, qdd, diag, excite=0.0):
    """:func:`controller_core` as a callable kernel (tests, the Python API)."""
    return controller_core(kind, s, chi, qd, s_star, phase_in, strategy, skip2, g, JC, JCd,
                           is_free, ws, qdd, diag, q, jl, lims, excite)
