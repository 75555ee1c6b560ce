"""A cylinder of radius ``R`` seen by its two limbs: the formulas of [P] Eq. (1), (4).

Parametrization (derivation in ``docs/features.md``, finite-difference checks in
``tests/test_primitives.py``). In the camera frame the axis has the unit direction ``a``
and passes through ``A``; ``P = (I - a a^T) A`` is the foot of the perpendicular from the
camera centre to the axis (``d = |P|`` the distance of the axis). The two limb planes (the
planes through the camera centre tangent to the cylinder, whose images are the two limb
lines ``(rho_i, theta_i)`` of ViSP's ``vpCylinder``) have the unit normals

    n_(+-) = -cos(beta) q +- sin(beta) p,   p = P / d,  q = a x p,  sin(beta) = R / d,

so the limb lines measure ``a`` (``n_+ x n_-``), ``p`` (``n_+ - n_-``) and ``d / R``
(``1 / sin beta``): 4 dof, and nothing of the scale. The features and the unknown are

    s = (h, a),   h = P / R  (3),  a (3)         (m = 6, 4 dof: |a| = 1, h . a = 0)
    chi = 1 / R                                   (p = 1; the axis then is P = h / chi)

A static cylinder has ``a_dot = a x w`` and ``P_dot = -(I - a a^T) v + P x w`` (a
translation along the axis changes nothing), hence, with ``Pi_a = I - a a^T``,

    h_dot = h x w - chi Pi_a v,   a_dot = a x w,   chi_dot = 0
    f_m = (h x w, a x w),   Omega^T = (-Pi_a v, 0)   (6 x 1),   f_u = 0
    sigma^2 = |Pi_a v|^2,   J_v = 2 Pi_a^T Pi_a v,   J_s = (0, -2 [(a.v) (Pi_a v) + ((Pi_a v).a) v])

and ``L_s = [[-chi Pi_a, [h]_x], [0, [a]_x]]`` (6 x 6, rank 4: the translation along the
axis and the rotation about the axis are the 2-dof null space of the task). This form is
better conditioned than the four ``(rho, theta)``: no angle wraps, no ``rho``-``theta``
coupling far from the principal point, no degeneracy of a limb through the principal point,
and it stays defined when a limb line leaves the image plane. Singular configurations:
``d <= R`` (the camera inside the cylinder: no limbs), and ``sigma^2 = 0`` iff ``v`` is
parallel to the axis.

The servo runs on a 4-coordinate task error, a chart of the features' manifold
(:func:`task_basis_cyl`): ``e = B^T (s - s*)``, ``L_e = B^T L_s`` of full row rank 4, so
that law (9) makes all of ``e`` follow (13) and law (10) is singular only at ``e = 0``.
"""

from __future__ import annotations

import math

from numba import njit

from .sphere import cross_into, skew_rows

_jit_inline = njit(cache=True, error_model="numpy", nogil=True, inline="always")

#: features per cylinder
M_CYL = 6
#: coordinates of the cylinder's task error (the chart of ``docs/features.md``)
M_TASK_CYL = 4


@_jit_inline
def f_m_cyl(s, u, out, o):
    """``f_m(s, w) = (h x w, a x w)`` into ``out[o:o+6]``."""
    cross_into(s[0], s[1], s[2], u[3], u[4], u[5], out, o)
    cross_into(s[3], s[4], s[5], u[3], u[4], u[5], out, o + 3)


@_jit_inline
def omega_cyl(s, u, out, o):
    """``Omega^T(s, v) = (-(I - a a^T) v, 0)`` into ``out[o:o+6]``."""
    av = s[3] * u[0] + s[4] * u[1] + s[5] * u[2]
    out[o] = -(u[0] - s[3] * av)
    out[o + 1] = -(u[1] - s[4] * av)
    out[o + 2] = -(u[2] - s[5] * av)
    out[o + 3] = 0.0
    out[o + 4] = 0.0
    out[o + 5] = 0.0


@_jit_inline
def f_u_cyl(s, c, u):
    """``f_u = chi_dot = 0`` (a static cylinder keeps its radius)."""
    return 0.0


@_jit_inline
def rows_cyl(s, c, L, r):
    """Rows ``r .. r+5`` of ``L_s``: ``[[-chi Pi_a, [h]_x], [0, [a]_x]]``."""
    for i in range(3):
        for j in range(3):
            L[r + i, j] = -c * ((1.0 if i == j else 0.0) - s[3 + i] * s[3 + j])
            L[r + 3 + i, j] = 0.0
    skew_rows(s[0], s[1], s[2], L, r, 3)
    skew_rows(s[3], s[4], s[5], L, r + 3, 3)


@_jit_inline
def dot_rows_cyl(s, c, sd, cd, Ld, r):
    """Rows ``r .. r+5`` of ``L_s_dot`` along ``(s_dot, chi_dot)``."""
    for i in range(3):
        for j in range(3):
            Ld[r + i, j] = (-cd * ((1.0 if i == j else 0.0) - s[3 + i] * s[3 + j])
                            + c * (sd[3 + i] * s[3 + j] + s[3 + i] * sd[3 + j]))
            Ld[r + 3 + i, j] = 0.0
    skew_rows(sd[0], sd[1], sd[2], Ld, r, 3)
    skew_rows(sd[3], sd[4], sd[5], Ld, r + 3, 3)


@_jit_inline
def sigma2_cyl(s, u, sd, jv):
    """``sigma^2 = |Pi_a v|^2``; ``J_v`` added into ``jv``; returns ``(sigma^2, J_s s_dot)``."""
    av = s[3] * u[0] + s[4] * u[1] + s[5] * u[2]
    p0 = u[0] - s[3] * av
    p1 = u[1] - s[4] * av
    p2 = u[2] - s[5] * av
    pa = p0 * s[3] + p1 * s[4] + p2 * s[5]
    jv[0] += 2.0 * (p0 - s[3] * pa)
    jv[1] += 2.0 * (p1 - s[4] * pa)
    jv[2] += 2.0 * (p2 - s[5] * pa)
    js_sd = 0.0
    for i in range(3):
        pi = p0 if i == 0 else (p1 if i == 1 else p2)
        js_sd += -2.0 * (av * pi + pa * u[i]) * sd[3 + i]
    return p0 * p0 + p1 * p1 + p2 * p2, js_sd


@_jit_inline
def task_basis_cyl(s_star, B):
    """The chart of the task error into ``B`` (6 x 4): ``e = B^T (s - s*)``.

    With ``u1 = h* / |h*|`` and ``u2 = a* x u1`` (an orthonormal basis of the plane
    orthogonal to ``a*``), ``e = (u1 . (h - h*) / |h*|, u2 . (h - h*) / |h*|, u1 . a, u2 .
    a)``: the projection of ``(h, a)`` on that plane, ``h`` in units of the goal's distance
    ``|h*| = d* / R`` (as a planar point's ``x`` is in units of its depth), a chart of the
    4-dof manifold ``|a| = 1``, ``h . a = 0`` over ``a . a* > 0`` (``e = 0`` iff the axis is
    the goal's, either sign of ``a``; ``B^T L_s`` has rank 4 iff ``a . a* != 0``; the
    derivation in ``docs/features.md``).
    """
    n = math.sqrt(s_star[0] * s_star[0] + s_star[1] * s_star[1] + s_star[2] * s_star[2])
    u1x = s_star[0] / n
    u1y = s_star[1] / n
    u1z = s_star[2] / n
    ax = s_star[3]
    ay = s_star[4]
    az = s_star[5]
    u2x = ay * u1z - az * u1y
    u2y = az * u1x - ax * u1z
    u2z = ax * u1y - ay * u1x
    for k in range(6):
        for j in range(4):
            B[k, j] = 0.0
    B[0, 0] = u1x / n
    B[1, 0] = u1y / n
    B[2, 0] = u1z / n
    B[0, 1] = u2x / n
    B[1, 1] = u2y / n
    B[2, 1] = u2z / n
    B[3, 2] = u1x
    B[4, 2] = u1y
    B[5, 2] = u1z
    B[3, 3] = u2x
    B[4, 3] = u2y
    B[5, 3] = u2z
