"""The secondary terms ``r`` of (10): the active term (8) and its variants (the
normalized gradient, the constant translational speed), ``sigma^2``, the alignment term
(15) and the joint-limit avoidance."""

from __future__ import annotations

import math

import numpy as np

from .laws import add_null_space_into
from .layout import (
    ACTIVE_CONSTANT_SPEED,
    ACTIVE_NORMALIZED,
    G_ASTRAT,
    G_EPSNORM,
    G_KD1,
    G_KSIGMA,
    G_RCOND,
    G_SPEED,
    G_SPEEDK,
    carve_controller,
    controller_workspace_size,
    jit,
    jit_inline,
)
from .linalg import pinv_solve_ws
from .point import omega_pt, sigma2_grads_pt


@jit_inline
def sigma2_terms(s, u, ed):
    """``(sigma^2, J_v (3 values), sum_i J_s,i s_dot_i)`` of the twist ``u`` summed over the
    points ([P] Eq. (4), Sec. IV), ``J_v = d sigma^2 / d v``, with ``s_dot = ed``."""
    vx = u[0]
    vy = u[1]
    vz = u[2]
    sig2 = 0.0
    jv0 = 0.0
    jv1 = 0.0
    jv2 = 0.0
    bs = 0.0
    for i in range(s.shape[0]):
        x = s[i, 0]
        y = s[i, 1]
        omx, omy = omega_pt(x, y, vx, vy, vz)
        sig2 += omx * omx + omy * omy
        a0, a1, a2, js0, js1 = sigma2_grads_pt(x, y, omx, omy, vz)
        jv0 += a0
        jv1 += a1
        jv2 += a2
        bs += js0 * ed[2 * i] + js1 * ed[2 * i + 1]
    return sig2, jv0, jv1, jv2, bs


@jit_inline
def joint_gradient_into(jv0, jv1, jv2, bs, JC, JCd, qd, A):
    """The feature-space gradient of (7) mapped to the joints, for any features: with
    ``J_v = (jv0, jv1, jv2) = d sigma^2 / d v`` and ``bs = sum_i J_s,i s_dot_i``, ``A = J_v
    J_C,v`` into ``A`` (n; ``J_C,v`` the linear-velocity rows of ``J_C``) and ``b = J_v
    J_C_dot,v q_dot + bs``, so that ``d/dt sigma^2 = A q_ddot + b``; returns ``(b, |A|^2)``."""
    n = qd.shape[0]
    t0 = 0.0
    t1 = 0.0
    t2 = 0.0
    for j in range(n):
        t0 += JCd[0, j] * qd[j]
        t1 += JCd[1, j] * qd[j]
        t2 += JCd[2, j] * qd[j]
    bb = jv0 * t0 + jv1 * t1 + jv2 * t2 + bs
    AA = 0.0
    for j in range(n):
        A[j] = jv0 * JC[0, j] + jv1 * JC[1, j] + jv2 * JC[2, j]
        AA += A[j] * A[j]
    return bb, AA


@jit_inline
def climb_into(A, bb, AA, g, normalized, out):
    """The active term from ``A``, ``b`` of :func:`joint_gradient_into` into ``out`` (n):
    [P] Eq. (8) ``k_sigma A^T - A^+ b`` (``A^+ = A^T / |A|^2``), or with ``normalized``
    ``k_sigma A^T / |A| - A^+ b``; ``|A|^2`` floored at ``eps_norm``
    (:func:`active_term_into`, :func:`active_normalized_into`)."""
    den = AA if not (g[G_EPSNORM] > AA) else g[G_EPSNORM]
    fb = bb / den
    if normalized:
        an = math.sqrt(den)
        for j in range(A.shape[0]):
            out[j] = g[G_KSIGMA] * A[j] / an - A[j] * fb
    else:
        for j in range(A.shape[0]):
            out[j] = g[G_KSIGMA] * A[j] - A[j] * fb


@jit_inline
def sigma2_gradient_into(s, u, ed, JC, JCd, qd, A):
    """:func:`joint_gradient_into` of the points' ``sigma^2`` (:func:`sigma2_terms`): ``A``
    into ``A``; returns ``(sigma^2, b, |A|^2)``."""
    sig2, jv0, jv1, jv2, bs = sigma2_terms(s, u, ed)
    bb, AA = joint_gradient_into(jv0, jv1, jv2, bs, JC, JCd, qd, A)
    return sig2, bb, AA


@jit_inline
def active_term_into(s, u, ed, JC, JCd, qd, g, A, out):
    """[P] Eq. (8) summed over the points (Sec. IV) into ``out`` (n); returns ``sigma^2``
    (``active.strategy = "paper"``).

    With ``A``, ``b`` of :func:`sigma2_gradient_into`::

        q_ddot_sigma = k_sigma A^T - A^+ b,      A^+ = A^T / |A|^2

    so that ``d/dt sigma^2 = A q_ddot + b = k_sigma |A|^2 >= 0`` ([P] Eq. (7)).

    Singularity: ``A = 0`` whenever the camera does not translate (``v = 0``: how every run
    starts) since ``J_v`` is linear in ``v``; ``b`` vanishes with it. ``|A|^2`` is floored
    at ``eps_norm`` so that ``A^+ b`` goes continuously to 0, never NaN.
    """
    sig2, bb, AA = sigma2_gradient_into(s, u, ed, JC, JCd, qd, A)
    climb_into(A, bb, AA, g, False, out)
    return sig2


@jit_inline
def active_normalized_into(s, u, ed, JC, JCd, qd, g, A, out):
    """The normalized gradient (``active.strategy = "normalized"``) into ``out`` (n); returns
    ``sigma^2``::

        q_ddot_sigma = k_sigma A^T / |A| - A^+ b,      so   d/dt sigma^2 = k_sigma |A| >= 0

    (``A``, ``b`` of :func:`sigma2_gradient_into`). The climbing part has the magnitude
    ``k_sigma`` (a joint acceleration: m/s^2 for the free camera and the gantry's
    translation joints) whatever the units of the features and whatever ``sigma^2``:
    (8)'s ``k_sigma A^T`` grows linearly with ``|v|`` (``J_v`` is linear in ``v``), so the
    paper's term feeds back on the speed it creates and ``k_d1`` must hold it; here the
    null-space damping ``-k_d1 q_dot`` of (11) balances a constant push, a terminal speed of
    about ``k_sigma / k_d1``. Same compensation ``- A^+ b`` as (8) (the paper's idea of
    inverting (7), [P] Sec. II). Assumes ``v != 0``: at ``|A| < sqrt(eps_norm)`` the
    direction of ``A`` is undefined and the climbing part is damped to ``k_sigma A^T /
    sqrt(eps_norm)`` (continuous, 0 at ``v = 0``)."""
    sig2, bb, AA = sigma2_gradient_into(s, u, ed, JC, JCd, qd, A)
    climb_into(A, bb, AA, g, True, out)
    return sig2


@jit_inline
def top_direction(s):
    """The unit ``d`` maximizing ``sigma^2(v) = v^T M v`` over ``|v| = 1``, ``M = sum_i
    P_i^T P_i``, ``P_i = [[-1, 0, x_i], [0, -1, y_i]]`` ([P] Eq. (4)): the top eigenvector of
    the 3 x 3 ``M`` by power iteration from ``(1, 1, 1)`` (deterministic; only used from
    rest, where ``v`` gives no direction)."""
    N = s.shape[0]
    sx = 0.0
    sy = 0.0
    sr = 0.0
    for i in range(N):
        sx += s[i, 0]
        sy += s[i, 1]
        sr += s[i, 0] * s[i, 0] + s[i, 1] * s[i, 1]
    d0 = 1.0
    d1 = 1.0
    d2 = 1.0
    for _it in range(60):
        e0 = N * d0 - sx * d2
        e1 = N * d1 - sy * d2
        e2 = -sx * d0 - sy * d1 + sr * d2
        nn = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        if not nn > 0.0:
            break
        d0 = e0 / nn
        d1 = e1 / nn
        d2 = e2 / nn
    nn = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    return d0 / nn, d1 / nn, d2 / nn


@jit
def active_constant_speed_into(s, u, ed, JC, JCd, qd, g, QA, rhs, qb, qv, Rinv, V, rn, tmp,
                               out):
    """The constant-speed strategy (``active.strategy = "constant_speed"``) into ``out``
    (n); returns ``sigma^2``.

    Spica & Robuffo Giordano (CDC 2013, Sec. IV) and Spica, Robuffo Giordano, Chaumette
    (T-RO 2014, Sec. III): the convergence rate of the estimation error is set by
    ``sigma^2 = v^T M(s) v``, quadratic in the translational velocity ``v``, so with ``|v|``
    bounded the best one can do is to steer its direction. The camera acceleration
    (linear ``a_v``, angular ``a_w``)::

        a_v = -k_s (|v| - V) v_hat + k_sigma |v| (J_v - (J_v . v_hat) v_hat) / |J_v|
        a_w = -k_d1 w,        q_ddot = J_C^+ ((a_v, a_w) - J_C_dot q_dot)
                                       [+ (I - J_C^+ J_C)(-k_d1 q_dot) for n > 6]

    with ``V = active.speed_mps``, ``k_s = active.speed_gain`` (1/s), ``J_v = d sigma^2 /
    d v`` (:func:`sigma2_terms`). Where ``J_C`` has full row rank (the gantry, the free
    camera, an arm away from its singularities) ``v_dot = a_v`` exactly, so:

    - ``d|v|/dt = -k_s (|v| - V)``: the speed converges to ``V`` and stays there;
    - ``d v_hat/dt = k_sigma (J_v)_perp / |J_v|``: the direction turns towards the gradient
      of ``sigma^2`` on the sphere ``|v| = const`` at the rate ``k_sigma sin(theta)``
      (1/s), ``theta`` the angle between ``v`` and ``J_v = 2 M v``; it stops at the top
      eigenvector of ``M`` (the most informative direction);
    - at ``|v| = V``, ``J_v . v_dot = k_sigma V |J_v_perp|^2 / |J_v| >= 0``: ``sigma^2`` does
      not decrease through ``v`` (the features' own motion, ``J_s s_dot``, is not
      compensated: with ``|v|`` held there is no freedom left for it).

    No ``-k_d1 q_dot`` on the translation (it would fight the set speed); the rotation is
    damped. From rest (``|v| < sqrt(eps_norm)``), ``v_hat`` is undefined: the push
    ``k_s V d`` along the top eigenvector ``d`` of ``M`` (:func:`top_direction`).
    ``QA``, ``rhs``, ``qb``, ``qv`` (at least 6 rows), ``Rinv``, ``V`` (n x n), ``rn`` and
    ``tmp`` (n) are scratch.
    """
    n = qd.shape[0]
    sig2, jv0, jv1, jv2, _bs = sigma2_terms(s, u, ed)
    vx = u[0]
    vy = u[1]
    vz = u[2]
    sv = math.sqrt(vx * vx + vy * vy + vz * vz)
    vset = g[G_SPEED]
    ks = g[G_SPEEDK]
    if sv > math.sqrt(g[G_EPSNORM]):
        d0 = vx / sv
        d1 = vy / sv
        d2 = vz / sv
        rad = -ks * (sv - vset)
        gd = jv0 * d0 + jv1 * d1 + jv2 * d2
        p0 = jv0 - gd * d0
        p1 = jv1 - gd * d1
        p2 = jv2 - gd * d2
        gn = math.sqrt(jv0 * jv0 + jv1 * jv1 + jv2 * jv2)
        f = g[G_KSIGMA] * sv / gn if gn > 0.0 else 0.0
        a0 = rad * d0 + f * p0
        a1 = rad * d1 + f * p1
        a2 = rad * d2 + f * p2
    else:
        d0, d1, d2 = top_direction(s)
        a0 = ks * vset * d0
        a1 = ks * vset * d1
        a2 = ks * vset * d2
    JC6 = QA[:6]
    r6 = rhs[:6]
    for i in range(6):
        acc = 0.0
        for j in range(n):
            acc += JCd[i, j] * qd[j]
        r6[i] = -acc
    r6[0] += a0
    r6[1] += a1
    r6[2] += a2
    for i in range(3):
        r6[3 + i] += -g[G_KD1] * u[3 + i]
    pinv_solve_ws(JC, r6, g[G_RCOND], JC6, qb[:6], qv[:6], Rinv, V, out)
    if n > 6:
        for j in range(n):
            rn[j] = -g[G_KD1] * qd[j]
        add_null_space_into(JC, rn, g[G_RCOND], JC6, r6, qb[:6], qv[:6], Rinv, V, tmp, out)
    return sig2


@jit_inline
def active_r_into(s, u, ed, JC, JCd, qd, g, ws, out):
    """``r`` of (11) for the chosen ``active.strategy`` (``g[G_ASTRAT]``) into ``out`` (n):
    ``q_ddot_sigma - k_d1 q_dot`` with (8) (paper, :func:`active_term_into`) or the
    normalized gradient (:func:`active_normalized_into`); the constant-speed strategy's own
    command (:func:`active_constant_speed_into`, which damps the rotation only). Returns
    ``sigma^2``. Every strategy enters (10) through ``P_nu``: the null space of the norm task,
    so (12) holds whichever is chosen. ``k_sigma = 0`` (``case1_no_active``) means no active
    term whichever the strategy: the norm law alone, ``r = -k_d1 q_dot`` ((8) with
    ``k_sigma = 0``), so that the norm-law baseline is the same run for every strategy (the
    constant-speed command would otherwise still hold ``|v|``). ``ws``: the
    named temporaries of :data:`~vsasfm.core.layout.CONTROLLER_WORK`."""
    n = qd.shape[0]
    A = ws.A
    strat = g[G_ASTRAT]
    if strat == ACTIVE_CONSTANT_SPEED and g[G_KSIGMA] != 0.0:
        return active_constant_speed_into(s, u, ed, JC, JCd, qd, g, ws.qr_a, ws.qr_rhs,
                                          ws.qr_b, ws.qr_v, ws.R_inv, ws.V, A, ws.tmp, out)
    if strat == ACTIVE_NORMALIZED and g[G_KSIGMA] != 0.0:
        sig2 = active_normalized_into(s, u, ed, JC, JCd, qd, g, A, out)
    else:
        sig2 = active_term_into(s, u, ed, JC, JCd, qd, g, A, out)
    for j in range(n):
        out[j] = out[j] - g[G_KD1] * qd[j]  # r of (11)
    return sig2


@jit_inline
def sigma2_of(s, u):
    """``sigma^2 = sum_i Omega_i Omega_i^T`` ([P] Sec. IV) for the twist ``u``."""
    sig2 = 0.0
    for i in range(s.shape[0]):
        omx, omy = omega_pt(s[i, 0], s[i, 1], u[0], u[1], u[2])
        sig2 += omx * omx + omy * omy
    return sig2


@jit_inline
def r_align_into(J, delta, k_d2, out):
    """[P] Eq. (15): ``r = -k_d2 J^T P_e J q_dot = -k_d2 J^T delta`` into ``out`` (n)."""
    m, n = J.shape
    for j in range(n):
        acc = 0.0
        for i in range(m):
            acc += J[i, j] * delta[i]
        out[j] = -k_d2 * acc


@jit_inline
def joint_limit_term_into(q, qd, jl, lims, out):
    """Joint-limit avoidance at the acceleration level, added into ``out`` (n): the ``r`` of
    (10), so it acts in the null space of the error norm only; returns the largest
    activation weight (0: no joint in its zone, ``out`` untouched).

    ``jl = (k_jl, rho, rho1)`` (``cst[C_JLK:C_JLRHO1 + 1]``; ``k_jl = 0``: off); ``lims``
    (3 x n): the joint acceleration limits ``a_max``, ``q_min``, ``q_max`` (joints with
    finite position limits only). As in ViSP's ``vpServo::secondaryTaskJointLimitAvoidance``
    (Marey & Chaumette 2010) joint ``j``, of range ``w = q_max - q_min``, has an activation
    threshold ``rho w`` from each limit and a full-strength threshold ``rho1 w`` (``0 <=
    rho1 < rho < 1/2``). At the acceleration level a joint must start braking before it is
    near: with ``d`` the distance to the limit the joint moves towards, ``v_t >= 0`` its
    speed towards it, ``a_b = a_max / 2`` (half the acceleration budget; no braking term
    without an acceleration limit) the penetration into the zone is::

        p = rho w - d + v_t^2 / (2 a_b)            (the zone widened by the braking distance)

        r_jl = +- S(x) a_b tanh(k_jl p / a_b),     x = p / ((rho - rho1) w),

    ``S(x) = 3x^2 - 2x^3`` on ``[0, 1]`` (1 above), ``+`` near the lower limit (pushes
    ``q_j`` up), ``-`` near the upper one: a spring of stiffness ``k_jl`` (1/s^2) towards
    the border of the zone, saturated smoothly at ``a_b`` (a start already deep in a zone
    is not kicked), switched on smoothly. ``r_jl`` is ``C^1`` in ``(q, q_dot)`` (value and
    slope 0 at the border: ``S(x) p`` there) and exactly 0 outside the zones, so away from
    the limits the controller is the paper's bit for bit. The spring's damping is the
    ``-k_d1 q_dot`` of (11), already in ``r``.

    How it is combined with the active term and the alignment term of (16): summed, with
    weight 1, after ``r = lambda (q_ddot_sigma - k_d1 q_dot) + (1 - lambda) r_align``.
    It is not weighted by ``lambda`` because a joint limit matters in phase 2 as much as in
    phase 1; it needs no explicit priority because it grows with the penetration while the
    active term is bounded, so deep in the zone it dominates ``r``. The sum is then
    projected by ``P_nu`` in (10): ``J_nu P_nu = 0``, so the error norm still follows (12)
    whatever ``r_jl`` is (tested); the avoidance only uses the n - 1 directions that (12)
    leaves free. Law (9) on a 6-dof robot with 2N >= 6 has no null space: there the limits
    are kept by the QP (``control.limits = "qp"``, :mod:`vsasfm.control.qp`).
    """
    k = jl[0]
    if not k > 0.0:
        return 0.0
    rho = jl[1]
    rho1 = jl[2]
    wmax = 0.0
    for j in range(out.shape[0]):
        lo = lims[1, j]
        hi = lims[2, j]
        if not (math.isfinite(lo) and math.isfinite(hi)):
            continue
        w = hi - lo
        a_b = 0.5 * lims[0, j]
        brake = math.isfinite(a_b)
        d_lo = q[j] - lo
        d_hi = hi - q[j]
        if d_lo <= d_hi:
            v_t = -qd[j] if qd[j] < 0.0 else 0.0
            p = rho * w - d_lo
            sgn = 1.0
        else:
            v_t = qd[j] if qd[j] > 0.0 else 0.0
            p = rho * w - d_hi
            sgn = -1.0
        if brake:
            p += v_t * v_t / (2.0 * a_b)
        if not p > 0.0:
            continue
        x = p / ((rho - rho1) * w)
        a = 1.0 if x >= 1.0 else x * x * (3.0 - 2.0 * x)
        f = a_b * math.tanh(k * p / a_b) if brake else k * p
        out[j] += sgn * a * f
        if a > wmax:
            wmax = a
    return wmax


@jit
def active_r(s, u, ed, JC, JCd, qd, g, out):
    """:func:`active_r_into` for Python callers (:func:`vsasfm.control.laws.r_active`), its
    workspace allocated here; returns ``sigma^2``."""
    N = s.shape[0]
    n = qd.shape[0]
    ws = carve_controller(np.empty(controller_workspace_size(N, n)), N, n)
    return active_r_into(s, u, ed, JC, JCd, qd, g, ws, out)
