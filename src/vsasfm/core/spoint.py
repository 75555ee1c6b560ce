"""A point under the spherical projection: the formulas of [P] Eq. (1), (4).

The planar point of :mod:`vsasfm.core.kernels` measures ``(x, y) = (X / Z, Y / Z)`` with the
unknown ``chi = 1 / Z``; on the unit sphere the same point ``P`` gives (derivation in
``docs/features.md``, finite-difference checks in ``tests/test_primitives.py``)

    s = P / |P|    (m = 3, |s| = 1: 2 dof),     chi = 1 / |P|

and, with ``P_dot = -v + P x w`` and the projector ``Pi = I - s s^T``,

    s_dot   = s x w - chi Pi v      f_m = s x w,   Omega^T = -Pi v
    chi_dot = (s . v) chi^2         f_u = (s . v) chi^2
    sigma^2 = |Pi v|^2 = |v|^2 - (s . v)^2
    J_v = 2 Pi^T Pi v,   J_s = -2 [(s . v) (Pi v)^T + ((Pi v) . s) v^T]   (exact for any s)

``L_s = [-chi Pi, [s]_x]`` (3 x 6 per point, rank 2). Against the planar point: ``sigma^2``
does not depend on where the point is in the image once ``v`` is taken perpendicular to
the line of sight (the planar ``(x v_z - v_x)^2 + (y v_z - v_y)^2`` grows with ``|p|^2``
for the same physical motion), and the features are defined for any ``P != 0`` (the
planar ones need ``Z > 0``). ``sigma^2 = 0`` iff ``v`` is parallel to the line of sight.
"""

from __future__ import annotations

import math

from numba import njit

from .sphere import cross_into, skew_rows

_jit_inline = njit(cache=True, error_model="numpy", nogil=True, inline="always")

#: features per point under the spherical projection
M_SPOINT = 3
#: coordinates of a point's task error (the chart of ``docs/features.md``)
M_TASK_SPOINT = 2


@_jit_inline
def f_m_spt(s, u, out, o):
    """``f_m(s, w) = s x w`` into ``out[o:o+3]``."""
    cross_into(s[0], s[1], s[2], u[3], u[4], u[5], out, o)


@_jit_inline
def omega_spt(s, u, out, o):
    """``Omega^T(s, v) = -(I - s s^T) v`` into ``out[o:o+3]``."""
    sv = s[0] * u[0] + s[1] * u[1] + s[2] * u[2]
    out[o] = -(u[0] - s[0] * sv)
    out[o + 1] = -(u[1] - s[1] * sv)
    out[o + 2] = -(u[2] - s[2] * sv)


@_jit_inline
def f_u_spt(s, c, u):
    """``f_u(s, chi, u) = (s . v) chi^2``."""
    return (s[0] * u[0] + s[1] * u[1] + s[2] * u[2]) * c * c


@_jit_inline
def rows_spt(s, c, L, r):
    """Rows ``r .. r+2`` of ``L_s``: ``[-chi (I - s s^T), [s]_x]``."""
    for i in range(3):
        for j in range(3):
            L[r + i, j] = -c * ((1.0 if i == j else 0.0) - s[i] * s[j])
    skew_rows(s[0], s[1], s[2], L, r, 3)


@_jit_inline
def dot_rows_spt(s, c, sd, cd, Ld, r):
    """Rows ``r .. r+2`` of ``L_s_dot``: ``[-chi_dot Pi + chi (s_dot s^T + s s_dot^T),
    [s_dot]_x]``."""
    for i in range(3):
        for j in range(3):
            Ld[r + i, j] = (-cd * ((1.0 if i == j else 0.0) - s[i] * s[j])
                            + c * (sd[i] * s[j] + s[i] * sd[j]))
    skew_rows(sd[0], sd[1], sd[2], Ld, r, 3)


@_jit_inline
def sigma2_spt(s, u, sd, jv):
    """``sigma^2 = |Pi v|^2``; ``J_v = 2 Pi^T Pi v`` added into ``jv``; returns
    ``(sigma^2, J_s s_dot)`` (``J_s`` of the module docstring)."""
    sv = s[0] * u[0] + s[1] * u[1] + s[2] * u[2]
    p0 = u[0] - s[0] * sv
    p1 = u[1] - s[1] * sv
    p2 = u[2] - s[2] * sv
    ps = p0 * s[0] + p1 * s[1] + p2 * s[2]
    # Pi^T Pi v = Pi (Pi v) = Pi v - s (s . Pi v)
    jv[0] += 2.0 * (p0 - s[0] * ps)
    jv[1] += 2.0 * (p1 - s[1] * ps)
    jv[2] += 2.0 * (p2 - s[2] * ps)
    js_sd = 0.0
    for i in range(3):
        pi = p0 if i == 0 else (p1 if i == 1 else p2)
        js_sd += -2.0 * (sv * pi + ps * u[i]) * sd[i]
    return p0 * p0 + p1 * p1 + p2 * p2, js_sd


@_jit_inline
def task_basis_spt(s_star, B):
    """The chart of a point's task error into ``B`` (3 x 2): ``e = B^T (s - s*) = B^T s``.

    ``t1 = (s*_z, 0, -s*_x) / |.|`` and ``t2 = s* x t1``, an orthonormal basis of the plane
    tangent to the unit sphere at ``s*`` (defined for ``s*_z > 0``): ``e`` is the projection
    of ``s`` on that plane, a chart of the sphere over ``s . s* > 0`` (``e = 0`` iff
    ``s = s*`` there; ``B^T L_s`` has rank 2 iff ``s . s* != 0``; ``docs/features.md``).
    """
    n = math.sqrt(s_star[0] * s_star[0] + s_star[2] * s_star[2])
    t1x = s_star[2] / n
    t1z = -s_star[0] / n
    B[0, 0] = t1x
    B[1, 0] = 0.0
    B[2, 0] = t1z
    B[0, 1] = s_star[1] * t1z
    B[1, 1] = s_star[2] * t1x - s_star[0] * t1z
    B[2, 1] = -s_star[1] * t1x
