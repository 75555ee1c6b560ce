"""The task quantities of [P] Sec. III-A on the estimated depths: ``e``, ``e_dot``, ``L``,
``L_dot``, ``J``, ``J_dot``, the error products and the alignment ``delta = P_e e_dot``."""

from __future__ import annotations

from .layout import jit_inline
from .point import f_u_pt, interaction_dot_rows_pt, interaction_rows_pt, s_dot_pt


@jit_inline
def camera_twist_into(JC, qd, u):
    """``u = J_C q_dot``: the camera twist (6) of the joint velocity ``q_dot`` (n)."""
    n = qd.shape[0]
    for i in range(6):
        acc = 0.0
        for j in range(n):
            acc += JC[i, j] * qd[j]
        u[i] = acc


@jit_inline
def task_jacobians_into(L, Ld, JC, JCd, is_free, m, J, Jd):
    """``J = L J_C`` and ``J_dot = L_dot J_C + L J_C_dot`` on the first ``m`` rows of the task's
    interaction matrix ``L`` and its derivative ``L_dot`` (m x 6); ``is_free`` (``J_C = I``,
    ``J_C_dot = 0``): ``J = L``, ``J_dot = L_dot`` exactly. Every task (points, and the
    primitives' charts of :mod:`vsasfm.core.primitive`) composes its Jacobians here."""
    n = J.shape[1]
    if is_free:
        for i in range(m):
            for j in range(n):
                J[i, j] = L[i, j]
                Jd[i, j] = Ld[i, j]
    else:
        for i in range(m):
            for j in range(n):
                a1 = 0.0
                a2 = 0.0
                a3 = 0.0
                for k in range(6):
                    a1 += L[i, k] * JC[k, j]
                    a2 += Ld[i, k] * JC[k, j]
                    a3 += L[i, k] * JCd[k, j]
                J[i, j] = a1
                Jd[i, j] = a2 + a3


@jit_inline
def task_kinematics_into(s, chi, qd, s_star, JC, JCd, is_free, L, Ld, J, Jd, e, ed, chid, u):
    """The task quantities of [P] Sec. III-A on ``(s, chi_hat, q_dot)`` given ``J_C``,
    ``J_C_dot`` (6 x n)::

        u = J_C q_dot,  e = s - s*,  e_dot = s_dot = L_s(s, chi_hat) u,
        chi_hat_dot = f_u(s, chi_hat, u)   (the model rate of the estimate, [P] Eq. (1)),
        L = L_s,  L_dot along (e_dot, chi_hat_dot),  J = L J_C,  J_dot = L_dot J_C + L J_C_dot

    ``is_free`` (``J_C = I``, ``J_C_dot = 0``): ``J = L``, ``J_dot = L_dot`` exactly.
    """
    N = s.shape[0]
    m = 2 * N
    camera_twist_into(JC, qd, u)
    for i in range(N):
        x = s[i, 0]
        y = s[i, 1]
        c = chi[i]
        e[2 * i] = x - s_star[i, 0]
        e[2 * i + 1] = y - s_star[i, 1]
        xd, yd = s_dot_pt(x, y, c, u)
        ed[2 * i] = xd
        ed[2 * i + 1] = yd
        cdi = f_u_pt(x, y, c, u[2], u[3], u[4])
        chid[i] = cdi
        interaction_rows_pt(x, y, c, L, 2 * i)
        interaction_dot_rows_pt(x, y, c, xd, yd, cdi, Ld, 2 * i)
    task_jacobians_into(L, Ld, JC, JCd, is_free, m, J, Jd)


@jit_inline
def error_products(e, ed):
    """``(e^T e, e^T e_dot)``."""
    ee = 0.0
    eed = 0.0
    for i in range(e.shape[0]):
        ee += e[i] * e[i]
        eed += e[i] * ed[i]
    return ee, eed


@jit_inline
def alignment_into(e, ed, ee, eed, delta):
    """``delta = P_e e_dot``, ``P_e = I - e e^T / e^T e`` ([P] Sec. III-C); returns
    ``delta^T delta``. At ``e = 0`` the direction of ``e`` is undefined: ``P_e = I``."""
    if ee > 0.0:
        f = eed / ee
        for i in range(e.shape[0]):
            delta[i] = ed[i] - e[i] * f
    else:
        for i in range(e.shape[0]):
            delta[i] = ed[i]
    dsq = 0.0
    for i in range(e.shape[0]):
        dsq += delta[i] * delta[i]
    return dsq
