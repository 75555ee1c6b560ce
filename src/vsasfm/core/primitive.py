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
the tick.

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
from .boxqp import limit_qp_into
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

_jit = njit(cache=True, error_model="numpy", nogil=True)
_jit_inline = njit(cache=True, error_model="numpy", nogil=True, inline="always")

#: the kinds of primitive blocks
KIND_SPHERE, KIND_SPOINT, KIND_CYLINDER = 0, 1, 2
#: features per block of each kind
BLOCK_SIZE = (M_SPHERE, M_SPOINT, M_CYL)
#: coordinates of each kind's task error per block (the chart of :func:`task_basis_into`)
TASK_SIZE = (M_SPHERE, M_TASK_SPOINT, M_TASK_CYL)

#: end codes of :func:`run_segment` (beside ``kernels.END_*``): the camera inside the
#: primitive (or a point behind it) reuses ``END_BEHIND``
END_SEGMENT = -1  # the segment reached its last tick (not an end of the run)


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
    chi_max]``. ``ow`` (7 x m_b) is scratch."""
    alpha = op[K.O_ALPHA]
    fm = ow[0]
    om = ow[1]
    k1 = ow[2]
    k2 = ow[3]
    k3 = ow[4]
    k4 = ow[5]
    x = ow[6]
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
    offline estimation."""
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
    III-A) into the workspace ``ws`` (:func:`vsasfm.sim.engines.primitive.controller_workspace`)."""
    L, Ld, J, Jd, QA, Vm, chid, u, Vn, P, Rinv, V, sdb, Lf, Lfd, B, om = ws
    N, mb = s.shape
    mt = B.shape[2]
    e = Vm[0]
    ed = Vm[1]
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
    n = qd.shape[0]
    sig2, bs = sigma2_into(kind, s, u, sdb, jv)
    t0 = 0.0
    t1 = 0.0
    t2 = 0.0
    for j in range(n):
        t0 += JCd[0, j] * qd[j]
        t1 += JCd[1, j] * qd[j]
        t2 += JCd[2, j] * qd[j]
    bb = jv[0] * t0 + jv[1] * t1 + jv[2] * t2 + bs
    AA = 0.0
    for j in range(n):
        A[j] = jv[0] * JC[0, j] + jv[1] * JC[1, j] + jv[2] * JC[2, j]
        AA += A[j] * A[j]
    den = AA if not (g[K.G_EPSNORM] > AA) else g[K.G_EPSNORM]
    fb = bb / den
    ks = g[K.G_KSIGMA]
    if g[K.G_ASTRAT] == K.ACTIVE_NORMALIZED:
        ks = ks / math.sqrt(den)  # the climbing part of magnitude k_sigma
    for j in range(n):
        out[j] = ks * A[j] - A[j] * fb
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
    L, Ld, J, Jd, QA, Vm, chid, u, Vn, P, Rinv, V, sdb, Lf, Lfd, B, om = ws
    e = Vm[0]
    ed = Vm[1]
    delta = Vm[2]
    rhs = Vm[3]
    qb = Vm[4]
    qv = Vm[5]
    r = Vn[0]
    Jnu = Vn[1]
    Jnud = Vn[2]
    A = Vn[3]
    eJ = Vn[4]
    tmp = Vn[5]
    jv = Vn[6]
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
            classical_into(J, Jd, e, ed, qd, g, QA, rhs, qb, qv, Rinv, V, eJ, tmp, A)
            rho, mu, h = K.norm_singularity(Jnu, J, K.norm_task_rhs(Jnud, qd, nu, nu_dot_n, g),
                                            A, g)
            if h >= 1.0:
                for j in range(n):
                    qdd[j] = A[j]
                latch = g[K.G_MULATCH] if g[K.G_MULATCH] > 0.0 else g[K.G_MUG] + g[K.G_MUGW]
                if mu >= latch:
                    ph = K.PHASE_CLASSICAL
            elif h > 0.0:
                for j in range(n):
                    qdd[j] = (1.0 - h) * qdd[j] + h * A[j]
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


# ----------------------------------------------------------------------------- geometry
@_jit_inline
def _to_camera(wMc, X, Y, W):
    """Camera-frame coordinates ``cRw^T (X_w - t)`` of a world point."""
    dx = X - wMc[0, 3]
    dy = Y - wMc[1, 3]
    dz = W - wMc[2, 3]
    return (wMc[0, 0] * dx + wMc[1, 0] * dy + wMc[2, 0] * dz,
            wMc[0, 1] * dx + wMc[1, 1] * dy + wMc[2, 1] * dz,
            wMc[0, 2] * dx + wMc[1, 2] * dy + wMc[2, 2] * dz)


@_jit_inline
def _to_camera_dir(wMc, X, Y, W):
    return (wMc[0, 0] * X + wMc[1, 0] * Y + wMc[2, 0] * W,
            wMc[0, 1] * X + wMc[1, 1] * Y + wMc[2, 1] * W,
            wMc[0, 2] * X + wMc[1, 2] * Y + wMc[2, 2] * W)


@_jit
def true_features_into(kind, geo, wMc, s, chi, img):
    """The exact features ``s`` (N, m_b), unknowns ``chi`` (N,) and image extents of the
    primitive ``geo`` (world frame) seen from ``wMc``; returns 0, or 1 when the camera is
    inside the primitive or it is not in front of the image plane (no image).

    ``geo``: sphere ``(centre (3), R)``; spherical points ``(X_i (3) ...)``; cylinder
    ``(point on the axis (3), unit direction (3), R, half length)``. ``img`` (N, 4)
    receives per block an image point ``(x, y)`` (normalized; the ellipse's centre, the
    point, the projection of the axis' middle) and its half extents ``(hx, hy)`` (the
    ellipse's bounding box; 0 for a point and the cylinder), which the image-border test
    reads.
    """
    N = s.shape[0]
    if kind == KIND_SPHERE:
        R = geo[3]
        X, Y, Z = _to_camera(wMc, geo[0], geo[1], geo[2])
        if not Z > R:
            return 1
        s[0, 0] = X / R
        s[0, 1] = Y / R
        s[0, 2] = Z / R
        chi[0] = 1.0 / R
        xc, yc, n20, _n11, n02 = ellipse_of(s[0])
        img[0, 0] = xc
        img[0, 1] = yc
        img[0, 2] = 2.0 * math.sqrt(n20)
        img[0, 3] = 2.0 * math.sqrt(n02)
        return 0
    if kind == KIND_SPOINT:
        for i in range(N):
            X, Y, Z = _to_camera(wMc, geo[3 * i], geo[3 * i + 1], geo[3 * i + 2])
            if not Z > 1e-3:
                return 1
            d = math.sqrt(X * X + Y * Y + Z * Z)
            s[i, 0] = X / d
            s[i, 1] = Y / d
            s[i, 2] = Z / d
            chi[i] = 1.0 / d
            img[i, 0] = X / Z
            img[i, 1] = Y / Z
            img[i, 2] = 0.0
            img[i, 3] = 0.0
        return 0
    R = geo[6]
    Ax, Ay, Az = _to_camera(wMc, geo[0], geo[1], geo[2])
    ax, ay, az = _to_camera_dir(wMc, geo[3], geo[4], geo[5])
    aA = ax * Ax + ay * Ay + az * Az
    px = Ax - aA * ax
    py = Ay - aA * ay
    pz = Az - aA * az
    d = math.sqrt(px * px + py * py + pz * pz)
    if not (d > R and Az > 1e-3):
        return 1
    s[0, 0] = px / R
    s[0, 1] = py / R
    s[0, 2] = pz / R
    s[0, 3] = ax
    s[0, 4] = ay
    s[0, 5] = az
    chi[0] = 1.0 / R
    img[0, 0] = Ax / Az
    img[0, 1] = Ay / Az
    img[0, 2] = 0.0
    img[0, 3] = 0.0
    return 0


@_jit_inline
def ellipse_of(s):
    """The planar image of the sphere ``s = P0 / R`` (requires ``s_z > 1``): its centre
    ``(x_c, y_c)`` and normalized centred moments ``n20, n11, n02`` (``mu_ij / area``).

    The tangent cone: ``p = (x, y, 1)`` sees the sphere iff ``(p . s)^2 >= |p|^2 (|s|^2 - 1)``,
    the conic ``p^T Q p >= 0``, ``Q = s s^T - k I``, ``k = |s|^2 - 1``. With ``A = S S^T - k I_2``
    (``S = (s_x, s_y)``, negative definite when ``s_z > 1``), ``b = s_z S``, ``c = s_z^2 - k``:
    centre ``x_c = -A^-1 b``, the ellipse ``(x - x_c)^T M (x - x_c) <= 1`` with ``M = -A /
    kappa``, ``kappa = c - x_c^T A x_c``, and the moments ``N = M^-1 / 4``.
    """
    sx = s[0]
    sy = s[1]
    sz = s[2]
    k = sx * sx + sy * sy + sz * sz - 1.0
    a11 = sx * sx - k
    a12 = sx * sy
    a22 = sy * sy - k
    det = a11 * a22 - a12 * a12
    bx = sz * sx
    by = sz * sy
    xc = -(a22 * bx - a12 * by) / det
    yc = -(-a12 * bx + a11 * by) / det
    kappa = sz * sz - k - (a11 * xc * xc + 2.0 * a12 * xc * yc + a22 * yc * yc)
    # N = M^-1 / 4 = -kappa A^-1 / 4
    f = -kappa / (4.0 * det)
    return xc, yc, f * a22, -f * a12, f * a11


@_jit_inline
def outside_image_blocks(img, u0, v0, px, py, margin, wlim, hlim):
    """Whether some block's image (its point, or the ellipse's bounding box) leaves the
    image (:func:`vsasfm.core.kernels.outside_image` on its extreme pixels)."""
    for i in range(img.shape[0]):
        x = img[i, 0]
        y = img[i, 1]
        hx = img[i, 2]
        hy = img[i, 3]
        if (K.outside_image(x - hx, y - hy, u0, v0, px, py, margin, wlim, hlim)
                or K.outside_image(x + hx, y + hy, u0, v0, px, py, margin, wlim, hlim)):
            return True
    return False


# ----------------------------------------------------------------------------- the run
#: integer parameters ``ip`` of :func:`run_segment`
#: (``P_QP``: ``control.limits = "qp"``)
(P_KIND, P_STRATEGY, P_SKIP2, P_HMODE, P_INTEG, P_DEPTH, P_VELFB, P_VLIM, P_ALIM, P_CMD_EVERY,
 P_NTICKS, P_IDEAL, P_QP, P_SIZE) = range(14)
#: float parameters ``fp`` (``FP_QPMARGIN``: ``control.qp_margin``; ``FP_TCMD``: the
#: command period, s)
(FP_DT, FP_U0, FP_V0, FP_PX, FP_PY, FP_MARGIN, FP_WLIM, FP_HLIM, FP_STOPNU, FP_QPMARGIN,
 FP_TCMD, FP_SIZE) = range(12)
#: the slots of the scalar state ``sc`` of :func:`run_segment`
SC_TPREV, SC_PHASE, SC_STARTED, SC_EXCITE, SC_QP, SC_SIZE = range(6)


@_jit
def run_segment(k0, k1, have0, meas, delay0, ip, fp, g, op, rp, geo, s_star, chi_star,
                vmax, amax, jl, lims, q_lo, q_hi, q, qd_app, st, sc, ws, tw, buf):
    """Ticks ``k0 <= k < k1`` of a primitive's run (kinematic plant; the schedule of
    :func:`vsasfm.core.kernels.run_ticks`): the camera pose and the exact features, the
    fault checks, the measurement (ideal sensing: the exact features every tick; otherwise
    ``meas`` at the first tick when ``have0``, captured ``delay0`` s earlier: the caller
    delivers frames between segments), the tick of the loop (observer (2) and predictor from
    the previous tick, the command integrated, the controller, the acceleration limits),
    the 100 Hz zero-order hold of the command, the trace row ``buf[k]`` and the plant step.

    With ``control.limits = "qp"`` (``ip[P_QP]``, not on the free camera) the acceleration
    the next tick integrates is kept inside the QP's box after each plant step, as in
    :func:`vsasfm.core.kernels.run_ticks` (:func:`vsasfm.core.kernels.qp_bounds_into`,
    :func:`vsasfm.core.boxqp.limit_qp_into` on the task's ``J``).

    State (updated in place): ``q``, ``qd_app``; ``st = (s_hat, chi_hat, s_bar, qd_cmd,
    qdd_prev, u_prev, last)``; ``sc`` (``SC_*``: ``t_prev``, the phase, started, the
    estimation-aware switch's excitation, the ticks the QP was active). Returns ``(k_end, code)``:
    ``END_SEGMENT`` when ``k1`` was reached, else a ``kernels.END_*`` code.
    """
    kind = ip[P_KIND]
    s_hat, chi_hat, s_bar, qd_cmd, qdd_prev, u_prev, last = st
    wMc, M44, T66, JC, JCd, s, chi, img, qdd, diag, qd1, qlaw, unow, ow, qnew, imgm, qpb, qws = tw
    N, mb = s.shape
    n = qd_app.shape[0]
    nq = q.shape[0]
    is_free = rp[K.R_KIND] == K.ROBOT_FREE
    dt = fp[FP_DT]
    for k in range(k0, k1):
        t = k * dt
        K.camera_pose_into(q, rp, M44, wMc)
        if true_features_into(kind, geo, wMc, s, chi, img) != 0:
            return k, K.END_BEHIND
        if outside_image_blocks(img, fp[FP_U0], fp[FP_V0], fp[FP_PX], fp[FP_PY],
                                fp[FP_MARGIN], fp[FP_WLIM], fp[FP_HLIM]):
            return k, K.END_OUT_OF_IMAGE
        have = False
        delay = 0.0
        if ip[P_IDEAL] != 0:
            for i in range(N):
                for c in range(mb):
                    meas[i, c] = s[i, c]
            have = True
        elif k == k0 and have0:
            have = True
            delay = delay0
        K.camera_jacobian_into(q, rp, T66, JC)
        if sc[2] == 0.0:  # reset: s_hat = s_bar = s(0), chi_hat = chi_hat(0)
            for i in range(N):
                for c in range(mb):
                    s_hat[i, c] = meas[i, c]
                    s_bar[i, c] = meas[i, c]
            for j in range(n):
                qd_cmd[j] = qd_app[j]
                qdd_prev[j] = 0.0
            for i in range(6):
                acc = 0.0
                for j in range(n):
                    acc += JC[i, j] * qd_app[j]
                u_prev[i] = acc
            sc[SC_TPREV] = t
            sc[SC_PHASE] = (K.PHASE_CLASSICAL if ip[P_STRATEGY] == K.STRAT_CLASSICAL
                            else K.PHASE_NORM_ACTIVE)
            sc[SC_STARTED] = 1.0
            sc[SC_EXCITE] = 0.0
        dtt = t - sc[SC_TPREV]
        excite = sc[SC_EXCITE]
        # 1. the observer (2) on the predicted features, then the predictor, over dtt
        if dtt > 0.0:
            # the excitation the observer received since the previous tick
            excite += dtt * K.excitation_clock(
                excitation_rate_blocks(kind, s_bar, u_prev, op[K.O_ALPHA], ow[0]), excite, g)
            observer_step_into(kind, s_hat, chi_hat, s_bar, u_prev, dtt, op, ip[P_HMODE],
                               ip[P_INTEG], ow)
            predict_into(kind, s_bar, chi_hat, u_prev, dtt, ow[0], ow[1])
        vscale = _integrate(dtt, qd_cmd, qdd_prev, ip[P_VLIM] != 0, vmax, qd1)
        for i in range(6):
            acc = 0.0
            for j in range(n):
                acc += JC[i, j] * qd_app[j]
            unow[i] = acc
        # 2. a measurement resets the predictor (moved over its age first)
        if have:
            for i in range(N):
                for c in range(mb):
                    s_bar[i, c] = meas[i, c]
            if delay > 0.0:
                predict_into(kind, s_bar, chi_hat, unow, delay, ow[0], ow[1])
            for i in range(N):
                for c in range(mb):
                    last[i, c] = meas[i, c]
        depth = ip[P_DEPTH]
        chi_ctrl = chi_hat if depth == K.DEPTH_OBSERVER else (
            chi if depth == K.DEPTH_TRUE else chi_star)
        for j in range(n):
            qlaw[j] = qd1[j] if ip[P_VELFB] == K.VELFB_COMMANDED else qd_app[j]
        for i in range(N):
            if not math.isfinite(chi_ctrl[i]) or not chi_ctrl[i] > 0.0:
                return k, K.END_NONFINITE_CHI
            for c in range(mb):
                if not math.isfinite(s_bar[i, c]):
                    return k, K.END_NONFINITE_S
        K.camera_jacobian_dot_into(q, qlaw, rp, T66, JCd)
        # 3. the controller
        ph = controller_core(kind, s_bar, chi_ctrl, qlaw, s_star, int(sc[SC_PHASE]),
                             ip[P_STRATEGY], ip[P_SKIP2] != 0, g, JC, JCd, is_free, ws, qdd,
                             diag, q, jl, lims, excite)
        for j in range(n):
            if not math.isfinite(qdd[j]):
                return k, K.END_NONFINITE_QDD
        diag[K.D_VSCALE] = vscale
        diag[K.D_ASCALE] = K.scale_into_limits(qdd, amax) if ip[P_ALIM] != 0 else 1.0
        for j in range(n):
            qd_cmd[j] = qd1[j]
            qdd_prev[j] = qdd[j]
        for i in range(6):
            u_prev[i] = unow[i]
        sc[SC_TPREV] = t
        sc[SC_PHASE] = ph
        sc[SC_EXCITE] = excite
        if k % ip[P_CMD_EVERY] == 0:
            for j in range(n):
                qd_app[j] = qd_cmd[j]
        nu = trace_row_into(buf[k], t, kind, s, s_star, chi, chi_hat, diag, wMc, q, qd_app,
                            last, img, imgm, ws[15])
        if fp[FP_STOPNU] > 0.0 and nu < fp[FP_STOPNU] and k > 0:
            return k + 1, K.END_CONVERGED
        if k == ip[P_NTICKS]:
            return k + 1, K.END_COMPLETED
        K.integrate_into(q, qd_app, dt, rp, qnew)
        for j in range(nq):
            q[j] = qnew[j]
            if not math.isfinite(q[j]):
                return k + 1, K.END_NONFINITE_Q
        if not is_free and K.outside_limits(q, q_lo, q_hi):
            return k + 1, K.END_JOINT_LIMIT
        if ip[P_QP] != 0 and not is_free:
            # control.limits = "qp": the acceleration the next tick integrates kept inside
            # the QP's box (the fused loop's step, on the primitive's task J)
            K.qp_bounds_into(q, qd_cmd, lims[1], lims[2], vmax, lims[0], fp[FP_QPMARGIN], dt,
                             fp[FP_TCMD], qpb[0], qpb[1])
            if limit_qp_into(qdd_prev, diag[K.D_PHASE] == K.PHASE_CLASSICAL, ws[2], qpb[0],
                             qpb[1], qws):
                sc[SC_QP] += 1.0
    return k1, END_SEGMENT


@_jit_inline
def _integrate(dt, qd_cmd, qdd_prev, vlim, vmax, out):
    """``q_dot_cmd + dt q_ddot_prev``, scaled into the velocity limits (as
    :func:`vsasfm.core.kernels.integrate_command_into`)."""
    for j in range(qd_cmd.shape[0]):
        out[j] = qd_cmd[j] + dt * qdd_prev[j] if dt > 0.0 else qd_cmd[j]
    return K.scale_into_limits(out, vmax) if vlim else 1.0


@_jit_inline
def image_points_into(kind, sm, imgm):
    """The image point of each block of the features ``sm`` (as :func:`true_features_into`
    writes for the exact ones): the ellipse's centre, the point ``(s_x / s_z, s_y / s_z)``,
    the projection of the axis' foot ``h``."""
    for i in range(sm.shape[0]):
        if kind == KIND_SPHERE:
            if sm[i, 2] > 1.0:
                xc, yc, _a, _b, _c = ellipse_of(sm[i])
            else:
                xc = math.nan
                yc = math.nan
        else:
            xc = sm[i, 0] / sm[i, 2] if sm[i, 2] != 0.0 else math.nan
            yc = sm[i, 1] / sm[i, 2] if sm[i, 2] != 0.0 else math.nan
        imgm[i, 0] = xc
        imgm[i, 1] = yc


@_jit_inline
def trace_row_into(row, t, kind, s, s_star, chi, chi_hat, diag, wMc, q, qd, last, img, imgm,
                   B):
    """One trace row (:func:`vsasfm.sim.engines.primitive.trace_columns`); returns ``nu``,
    the norm of the true task error ``B^T (s - s*)`` (also written, after the features)."""
    N, mb = s.shape
    mt = B.shape[2]
    n = qd.shape[0]
    nq = q.shape[0]
    ee = 0.0
    zz = 0.0
    oe = row.shape[0] - N * mt
    for i in range(N):
        task_vec_into(B[i], s[i], s_star[i], row, oe + i * mt)
        for j in range(mt):
            ex = row[oe + i * mt + j]
            ee += ex * ex
        zi = chi[i] - chi_hat[i]
        zz += zi * zi
    nu = math.sqrt(ee)
    row[0] = t
    row[1] = nu
    row[2] = diag[K.D_NU]
    row[3] = diag[K.D_NU_DOT]
    row[4] = math.sqrt(zz)
    row[5] = diag[K.D_PHASE]
    row[6] = diag[K.D_LAM]
    row[7] = diag[K.D_DELTA_SQ]
    row[8] = diag[K.D_SIGMA2]
    row[9] = wMc[0, 3]
    row[10] = wMc[1, 3]
    row[11] = wMc[2, 3]
    row[12] = wMc[0, 2]
    row[13] = wMc[1, 2]
    row[14] = wMc[2, 2]
    o = 15
    for j in range(n):
        row[o + j] = q[j] if (nq == n or j < 3) else 0.0
    o += n
    for j in range(n):
        row[o + j] = qd[j]
    o += n
    image_points_into(kind, last, imgm)
    for i in range(N):
        row[o + 2 * i] = img[i, 0]
        row[o + 2 * i + 1] = img[i, 1]
        row[o + 2 * N + 2 * i] = imgm[i, 0]
        row[o + 2 * N + 2 * i + 1] = imgm[i, 1]
    o += 4 * N
    for i in range(N):
        row[o + i] = chi[i]
        row[o + N + i] = chi_hat[i]
    o += 2 * N
    row[o] = diag[K.D_RHO]
    row[o + 1] = diag[K.D_MU]
    row[o + 2] = diag[K.D_HANDOVER]
    row[o + 3] = diag[K.D_VSCALE]
    row[o + 4] = diag[K.D_ASCALE]
    row[o + 5] = diag[K.D_JLW]
    row[o + 6] = diag[K.D_EXCITE]
    row[o + 7] = diag[K.D_GATHER]
    o += 8
    for i in range(N):
        for c in range(mb):
            row[o + i * mb + c] = s[i, c]
    return nu
