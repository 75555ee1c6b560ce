"""A sphere of radius ``R`` under the spherical projection: the formulas of [P] Eq. (1), (4).

The feature type of a sphere, beside the point of :mod:`vsasfm.core.kernels` (``f_m_pt``,
``omega_pt``, ...), written once and composed by :mod:`vsasfm.core.primitive`.

Parametrization (derivation in ``docs/features.md``, checked by finite differences of the
true geometry in ``tests/test_primitives.py``). ``P0`` is the sphere's centre in the camera
frame, ``u = (v, w)`` the camera twist in the camera frame. The image of the sphere on the
unit sphere is a circle of centre direction ``P0 / |P0|`` and angular radius ``beta``,
``sin beta = R / |P0|``; both are measured (from the planar image, an ellipse, through the
conic of :func:`vsasfm.features.sphere.conic_of`), so

    s = P0 / R = (P0 / |P0|) / sin(beta)     (m = 3, measured without knowing R)
    chi = 1 / R                               (p = 1, the one unknown)

and the whole structure follows from ``chi``: ``P0 = s / chi``. A static scene has
``P0_dot = -v + P0 x w``, hence

    s_dot   = s x w - chi v      f_m = s x w,   Omega^T = -v   (3 x 1)
    chi_dot = 0                  f_u = 0
    sigma^2 = Omega Omega^T = |v|^2,   J_v = 2 v^T,   J_s = 0

and the interaction matrix ``L_s = [-chi I_3, [s]_x]`` (3 x 6, rank 3: the 3-feature task
leaves the 3 rotations about the sphere's centre free, the null space of the task).
Singular configurations: none for the features (the spherical projection is defined at any
pose with ``|P0| > R``, the camera outside the sphere); the planar image (an ellipse) needs
``Z0 > R`` (the sphere wholly in front of the image plane). ``sigma^2 = 0`` iff ``v = 0``.
Since ``chi`` is constant, ``chi* = chi``: case 3 of [P] Sec. IV (``chi_hat = chi*``) is
case 0 on a sphere.
"""

from __future__ import annotations

from numba import njit

_jit_inline = njit(cache=True, error_model="numpy", nogil=True, inline="always")

#: features per sphere
M_SPHERE = 3


@_jit_inline
def cross_into(a0, a1, a2, b0, b1, b2, out, o):
    """``out[o:o+3] = a x b``."""
    out[o] = a1 * b2 - a2 * b1
    out[o + 1] = a2 * b0 - a0 * b2
    out[o + 2] = a0 * b1 - a1 * b0


@_jit_inline
def skew_rows(a0, a1, a2, L, r, c):
    """``L[r:r+3, c:c+3] = [a]_x`` (so that ``[a]_x w = a x w``)."""
    L[r, c] = 0.0
    L[r, c + 1] = -a2
    L[r, c + 2] = a1
    L[r + 1, c] = a2
    L[r + 1, c + 1] = 0.0
    L[r + 1, c + 2] = -a0
    L[r + 2, c] = -a1
    L[r + 2, c + 1] = a0
    L[r + 2, c + 2] = 0.0


@_jit_inline
def f_m_sph(s, u, out, o):
    """``f_m(s, w) = s x w`` of one sphere into ``out[o:o+3]``."""
    cross_into(s[0], s[1], s[2], u[3], u[4], u[5], out, o)


@_jit_inline
def omega_sph(s, u, out, o):
    """``Omega^T(s, v) = -v`` of one sphere into ``out[o:o+3]``."""
    out[o] = -u[0]
    out[o + 1] = -u[1]
    out[o + 2] = -u[2]


@_jit_inline
def f_u_sph(s, c, u):
    """``f_u = chi_dot = 0``: the radius of a static sphere does not change."""
    return 0.0


@_jit_inline
def rows_sph(s, c, L, r):
    """Rows ``r .. r+2`` of ``L_s``: ``[-chi I_3, [s]_x]``."""
    for i in range(3):
        for j in range(3):
            L[r + i, j] = -c if i == j else 0.0
    skew_rows(s[0], s[1], s[2], L, r, 3)


@_jit_inline
def dot_rows_sph(s, c, sd, cd, Ld, r):
    """Rows ``r .. r+2`` of ``L_s_dot`` along ``(s_dot, chi_dot)``: ``[-chi_dot I, [s_dot]_x]``."""
    for i in range(3):
        for j in range(3):
            Ld[r + i, j] = -cd if i == j else 0.0
    skew_rows(sd[0], sd[1], sd[2], Ld, r, 3)


@_jit_inline
def sigma2_sph(s, u, sd, jv):
    """``sigma^2 = |v|^2``; ``J_v = 2 v`` added into ``jv`` (3); returns ``(sigma^2, J_s s_dot)``
    with ``J_s = 0``."""
    jv[0] += 2.0 * u[0]
    jv[1] += 2.0 * u[1]
    jv[2] += 2.0 * u[2]
    return u[0] * u[0] + u[1] * u[1] + u[2] * u[2], 0.0
