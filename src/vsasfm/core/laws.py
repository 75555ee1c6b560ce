"""The laws of [P]: the classical law (9) (with the self-motion damping of a redundant
robot), the norm law (10) with its projector, and the guard of (10) near its singularity."""

from __future__ import annotations

import math

from .layout import (
    G_EPSNORM,
    G_EPSNU,
    G_KD1,
    G_KP,
    G_KV,
    G_MUG,
    G_MUGW,
    G_MULATCH,
    G_RCOND,
    jit,
    jit_inline,
)
from .linalg import pinv_solve_ws


@jit_inline
def classical_law_into(J, Jd, e, ed, qd, g, QA, rhs, qb, qv, Rinv, V, out):
    """[P] Eq. (9): ``q_ddot = J^+ (-k_v e_dot - k_p e - J_dot q_dot)``; returns the
    pseudo-inverse path (0: certified QR, 1: Jacobi SVD).

    ``J^+`` discards singular values below ``pinv_rcond * s_max`` (ViSP's convention), so a
    rank-deficient ``J`` gives the minimum-norm least-squares acceleration, never NaN.
    """
    m, n = J.shape
    for i in range(m):
        acc = 0.0
        for j in range(n):
            acc += Jd[i, j] * qd[j]
        rhs[i] = -g[G_KV] * ed[i] - g[G_KP] * e[i] - acc
    return pinv_solve_ws(J, rhs, g[G_RCOND], QA, qb, qv, Rinv, V, out)


@jit
def add_null_space_into(J, r, rcond, QA, Jr, qb, qv, Rinv, V, tmp, out):
    """``out += (I - J^+ J) r``: ``r`` projected on the null space of ``J`` (m x n).

    Used by (9) on a redundant robot (n > m), where ``J^+`` leaves a null space: the
    caller passes the damping ``r = -k_d1 q_dot`` so that self-motion does not persist.
    """
    m, n = J.shape
    for i in range(m):
        acc = 0.0
        for j in range(n):
            acc += J[i, j] * r[j]
        Jr[i] = acc
    pinv_solve_ws(J, Jr, rcond, QA, qb, qv, Rinv, V, tmp)
    for j in range(n):
        out[j] += r[j] - tmp[j]


@jit_inline
def classical_command_into(J, Jd, e, ed, qd, g, QA, rhs, qb, qv, Rinv, V, r, tmp, out):
    """The command of phase 3: (9) (:func:`classical_law_into`) and, for a redundant robot
    (``n > m``), the self-motion damping ``(I - J^+ J)(-k_d1 q_dot)`` of its null space.
    ``r``, ``tmp`` (n) are scratch."""
    m, n = J.shape
    classical_law_into(J, Jd, e, ed, qd, g, QA, rhs, qb, qv, Rinv, V, out)
    if m < n:
        for j in range(n):
            r[j] = -g[G_KD1] * qd[j]
        add_null_space_into(J, r, g[G_RCOND], QA, rhs, qb, qv, Rinv, V, tmp, out)


@jit_inline
def norm_jacobian_into(e, ed, J, Jd, qd, nu, g, Jnu, Jnud, eJ):
    """``J_nu = e^T J / nu`` and ``J_nu_dot = (e_dot^T J + e^T J_dot) / nu - nu_dot J_nu / nu``
    (n each; differentiating ``e^T J / |e|``) of the norm task ([P] Sec. III-B); returns
    ``nu_dot = J_nu q_dot``.

    At ``nu < eps_nu`` the gradient of ``|e|`` is undefined: ``J_nu = J_nu_dot = 0`` (the
    norm task is dropped; (10) then reduces to its null-space term).
    """
    m, n = J.shape
    if nu < g[G_EPSNU]:
        for j in range(n):
            Jnu[j] = 0.0
            Jnud[j] = 0.0
        return 0.0
    nu_dot = 0.0
    for j in range(n):
        a1 = 0.0
        a2 = 0.0
        a3 = 0.0
        for i in range(m):
            a1 += e[i] * J[i, j]
            a2 += ed[i] * J[i, j]
            a3 += e[i] * Jd[i, j]
        Jnu[j] = a1 / nu
        eJ[j] = a2 + a3
        nu_dot += Jnu[j] * qd[j]
    f = nu_dot / nu
    for j in range(n):
        Jnud[j] = eJ[j] / nu - f * Jnu[j]
    return nu_dot


@jit_inline
def norm_projector_into(Jnu, g, P):
    """``P_nu = I - J_nu^T J_nu / max(|J_nu|^2, eps_norm)`` (n x n) of [P] Eq. (10); returns
    the floored denominator (``J_nu^+ = J_nu^T / denominator``).

    Singularity (``e -> 0`` or ``e in Ker J^T``, i.e. ``|J_nu|^2 -> 0``): below ``eps_norm``
    ``J_nu^+`` is a damped inverse that vanishes with ``J_nu`` and ``P_nu`` tends
    continuously to the identity, so no NaN or blow-up occurs; above it both are exact and
    ``J_nu P_nu = 0``.
    """
    n = Jnu.shape[0]
    rho = 0.0
    for j in range(n):
        rho += Jnu[j] * Jnu[j]
    den = rho if not (g[G_EPSNORM] > rho) else g[G_EPSNORM]
    for i in range(n):
        for j in range(n):
            P[i, j] = (1.0 if i == j else 0.0) - Jnu[i] * Jnu[j] / den
    return den


@jit_inline
def norm_task_rhs(Jnud, qd, nu, nu_dot, g):
    """``b = -k_v nu_dot - k_p nu - J_nu_dot q_dot``: the ``J_nu q_ddot`` that (10) imposes
    so that ``nu_ddot + k_v nu_dot + k_p nu = 0`` ([P] Eq. (12))."""
    jdq = 0.0
    for j in range(Jnud.shape[0]):
        jdq += Jnud[j] * qd[j]
    return -g[G_KV] * nu_dot - g[G_KP] * nu - jdq


@jit_inline
def norm_law_into(Jnu, Jnud, qd, nu, nu_dot, r, g, P, out):
    """[P] Eq. (10): ``q_ddot = J_nu^+ (-k_v nu_dot - k_p nu - J_nu_dot q_dot) + P_nu r``,
    ``J_nu^+ = J_nu^T / |J_nu|^2`` (the paper's ``|e| J^T e / (e^T J J^T e)``), with the
    singular case of :func:`norm_projector_into`. ``P`` (n x n) receives ``P_nu``."""
    n = Jnu.shape[0]
    scal = norm_task_rhs(Jnud, qd, nu, nu_dot, g)
    den = norm_projector_into(Jnu, g, P)
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += P[i, j] * r[j]
        out[i] = (Jnu[i] / den) * scal + acc


#: ``mu`` is reported capped here (it is ``+inf`` exactly on the singularity)
MU_CAP = 1e12


@jit_inline
def norm_singularity(Jnu, J, b, qe, g):
    """The guard of (10) near its singularity: ``(rho, mu, h)``.

    Law (10) reaches the 1-D task ``J_nu q_ddot = b`` (:func:`norm_task_rhs`) with the
    minimum-norm acceleration ``q_nu = J_nu^+ b``, ``|q_nu| = |b| / |J_nu|``, ``J_nu = e^T J /
    nu``. It is singular for ``e -> 0`` (handled by the phase switch at ``nu_T``) and for
    ``e -> Ker J^T`` at any ``nu`` ([P] Sec. III-B, [4]): there ``|J_nu| -> 0`` while ``b``
    does not, and ``q_nu`` grows without bound. With an estimated ``J_hat`` that is where
    (10) leads from starts near the goal with depths 3x wrong: ``q_dot`` grows,
    ``J_nu_dot q_dot`` (quadratic in ``q_dot``) grows, ``b / |J_nu|`` feeds back into
    ``q_dot``, and the command escapes in finite time.

    Measures (``qe`` = the command of the classical law (9), :func:`classical_command_into`):

    - ``rho = |J^T e| / (|J|_F nu) = |J_nu| / |J|_F`` in ``[0, 1]``, the geometric distance
      to ``Ker J^T`` (diagnostic only: the paper's own runs pass ``rho ~ 0.07`` without
      harm, the diverging starts blow up at ``rho ~ 0.08``, so no threshold on it separates
      them);
    - ``mu = |q_nu| / |qe| = |b| / (|J_nu| |qe|)``: how much more acceleration the norm law
      needs for its 1-D task than (9) needs for the whole error vector. Away from the
      singularity ``mu <= 1`` when ``e_dot`` is parallel to ``e``: (9) imposes
      ``J_nu qe = b + |delta|^2 / nu`` (``delta = P_e e_dot``), which is ``b`` at alignment,
      and ``q_nu`` is the smallest acceleration with ``J_nu q_ddot = b``. Misalignment moves
      it a little (``mu <= 1.33`` over the default, lateral, phase2 and depth_prior runs).
      ``mu = +inf`` on ``Ker J^T`` (``|J_nu| = 0``, ``b != 0``), where (9) is still well
      defined (``2N >= 6``, ``J`` of full rank). ``mu = 0`` where ``b = 0``.

    Hand-over weight of (9): ``h = S((mu - mu_guard) / mu_guard_width)``, ``S(x) = 3x^2 -
    2x^3`` on ``[0, 1]`` (0 below, 1 above): ``C^1`` in the state, exactly 0 for ``mu <=
    mu_guard`` (so (10) is then the paper's, bit for bit). The controller commands
    ``(1 - h) q_ddot_(10) + h qe`` and, once ``h = 1``, switches to phase 3 for good (the
    command is then already ``qe``: no jump). Bound: ``h < 1`` only while ``|q_nu| <
    (mu_guard + mu_guard_width) |qe|`` and ``|P_nu r| <= |r|``, so at every tick

        |q_ddot| <= (mu_guard + mu_guard_width) |q_ddot_(9)| + |r|,

    ``r`` of (16): the norm law can never ask more than a fixed multiple of what the
    classical law asks in the same state (tested in ``tests/test_singularity.py``).
    ``mu`` is returned capped at :data:`MU_CAP`.
    """
    n = Jnu.shape[0]
    m = J.shape[0]
    jn = 0.0
    qn = 0.0
    for j in range(n):
        jn += Jnu[j] * Jnu[j]
        qn += qe[j] * qe[j]
    jf = 0.0
    for i in range(m):
        for j in range(n):
            jf += J[i, j] * J[i, j]
    jn = math.sqrt(jn)
    rho = jn / math.sqrt(jf) if jf > 0.0 else 0.0
    a = jn * math.sqrt(qn)
    ab = abs(b)
    if a > 0.0:
        mu = ab / a
    elif ab > 0.0:
        mu = math.inf
    else:
        mu = 0.0
    x = (mu - g[G_MUG]) / g[G_MUGW]
    if not x > 0.0:
        h = 0.0
    elif x >= 1.0:
        h = 1.0
    else:
        h = x * x * (3.0 - 2.0 * x)
    return rho, (MU_CAP if mu > MU_CAP else mu), h


@jit_inline
def guard_handover_into(h, mu, g, qe, qdd):
    """The guard's hand-over (:func:`norm_singularity`'s weight ``h`` of (9)): ``q_ddot = (1 -
    h) q_ddot_(10) + h qe`` in place in ``qdd`` (which holds ``q_ddot_(10)``); returns whether
    the hand-over is complete, ``h = 1`` and ``mu`` at the latch (``gains.mu_guard_latch``, or
    ``mu_guard + mu_guard_width`` when it is 0): phase 3 from this tick. Shared by the points'
    and the primitives' controllers."""
    n = qdd.shape[0]
    if h >= 1.0:
        for j in range(n):
            qdd[j] = qe[j]
        latch = g[G_MULATCH] if g[G_MULATCH] > 0.0 else g[G_MUG] + g[G_MUGW]
        return mu >= latch
    if h > 0.0:
        for j in range(n):
            qdd[j] = (1.0 - h) * qdd[j] + h * qe[j]
    return False
