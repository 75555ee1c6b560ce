"""One-point formulas of [P] and the features of N points: ``f_m``, ``Omega``, ``f_u``, the
interaction matrix ``L_s`` and its derivative, the feature rates (1), the SfM terms (1), (4),
the feature predictor, the perspective projection and the image-border test.

Each one-point formula cites its equation, is written once and composed everywhere.
"""

from __future__ import annotations

import math

from .layout import jit, jit_inline


# The formulas of one point, [P] Eq. (1) and (4) with m = 2, p = 1. Every kernel below
# that needs them calls these (numba inlines them), so each is written exactly once.
@jit_inline
def f_m_pt(x, y, wx, wy, wz):
    """``f_m(s, w)`` of one point, [P] Eq. (1): the rotational image motion."""
    return (x * y * wx - (1.0 + x * x) * wy + y * wz,
            (1.0 + y * y) * wx - x * y * wy - x * wz)


@jit_inline
def omega_pt(x, y, vx, vy, vz):
    """``Omega_i(s_i, v) = [x v_z - v_x, y v_z - v_y]``, [P] Eq. (1)."""
    return x * vz - vx, y * vz - vy


@jit_inline
def f_u_pt(x, y, c, vz, wx, wy):
    """``f_u(s, chi, u) = v_z chi^2 + (y w_x - x w_y) chi``, [P] Eq. (1)."""
    return vz * c * c + (y * wx - x * wy) * c


@jit_inline
def s_dot_pt(x, y, c, u):
    """``s_dot = f_m(s, w) + Omega(s, v)^T chi = L_s(s, chi) u`` of one point."""
    fmx, fmy = f_m_pt(x, y, u[3], u[4], u[5])
    omx, omy = omega_pt(x, y, u[0], u[1], u[2])
    return fmx + omx * c, fmy + omy * c


@jit_inline
def interaction_rows_pt(x, y, c, L, r):
    """Rows ``r, r+1`` of ``L_s``: ``L_x, L_y`` of one point (ViSP's ``vpFeaturePoint``)."""
    L[r, 0] = -c
    L[r, 1] = 0.0
    L[r, 2] = x * c
    L[r, 3] = x * y
    L[r, 4] = -(1.0 + x * x)
    L[r, 5] = y
    L[r + 1, 0] = 0.0
    L[r + 1, 1] = -c
    L[r + 1, 2] = y * c
    L[r + 1, 3] = 1.0 + y * y
    L[r + 1, 4] = -x * y
    L[r + 1, 5] = -x


@jit_inline
def interaction_dot_rows_pt(x, y, c, xd, yd, cd, Ld, r):
    """Rows ``r, r+1`` of ``L_s_dot``: each entry of ``L_i`` differentiated along
    ``(x_dot, y_dot, chi_dot)``."""
    Ld[r, 0] = -cd
    Ld[r, 1] = 0.0
    Ld[r, 2] = xd * c + x * cd
    Ld[r, 3] = xd * y + x * yd
    Ld[r, 4] = -2.0 * x * xd
    Ld[r, 5] = yd
    Ld[r + 1, 0] = 0.0
    Ld[r + 1, 1] = -cd
    Ld[r + 1, 2] = yd * c + y * cd
    Ld[r + 1, 3] = 2.0 * y * yd
    Ld[r + 1, 4] = -(xd * y + x * yd)
    Ld[r + 1, 5] = -xd


@jit
def interaction_matrix_into(s, chi, L):
    """Stacked ``L_s`` (2N x 6) of N points into ``L`` ([P] Sec. III-A)."""
    for i in range(s.shape[0]):
        interaction_rows_pt(s[i, 0], s[i, 1], chi[i], L, 2 * i)


@jit
def interaction_matrix_dot_into(s, chi, s_dot, chi_dot, Ld):
    """``L_s_dot`` (2N x 6) along ``(s_dot, chi_dot)`` into ``Ld``."""
    for i in range(s.shape[0]):
        interaction_dot_rows_pt(s[i, 0], s[i, 1], chi[i], s_dot[i, 0], s_dot[i, 1],
                                chi_dot[i], Ld, 2 * i)


@jit
def feature_rates_into(s, chi, u, s_dot, chi_dot):
    """``s_dot = f_m(s, w) + Omega(s, v)^T chi``, ``chi_dot = f_u(s, chi, u)`` ([P] Eq. (1))."""
    for i in range(s.shape[0]):
        x = s[i, 0]
        y = s[i, 1]
        xd, yd = s_dot_pt(x, y, chi[i], u)
        s_dot[i, 0] = xd
        s_dot[i, 1] = yd
        chi_dot[i] = f_u_pt(x, y, chi[i], u[2], u[3], u[4])


@jit_inline
def sigma2_grads_pt(x, y, omx, omy, vz):
    """``J_v,i`` (3) and ``J_s,i`` (2) of one point, [P] Eq. (3)-(4) (derived, see
    :func:`sfm_terms_into`)."""
    return (-2.0 * omx, -2.0 * omy, 2.0 * (omx * x + omy * y), 2.0 * omx * vz,
            2.0 * omy * vz)


@jit
def sfm_terms_into(s, u, fm, om, sig2, Jv, Js):
    """Per point: ``f_m`` (N, 2), ``Omega_i`` (N, 2), ``sigma_i^2`` (N,), ``J_v,i`` (N, 3),
    ``J_s,i`` (N, 2) of [P] Eq. (1), (4).

    [P] Eq. (4) is garbled in the extracted text; derived from ``sigma^2 = Omega Omega^T``
    (central differences in ``tests/test_features.py``)::

        sigma_i^2 = (x v_z - v_x)^2 + (y v_z - v_y)^2
        J_v,i = 2 [v_x - x v_z,  v_y - y v_z,  (x v_z - v_x) x + (y v_z - v_y) y]
        J_s,i = 2 [(x v_z - v_x) v_z,  (y v_z - v_y) v_z]
    """
    for i in range(s.shape[0]):
        x = s[i, 0]
        y = s[i, 1]
        a, b = f_m_pt(x, y, u[3], u[4], u[5])
        fm[i, 0] = a
        fm[i, 1] = b
        omx, omy = omega_pt(x, y, u[0], u[1], u[2])
        om[i, 0] = omx
        om[i, 1] = omy
        sig2[i] = omx * omx + omy * omy
        Jv[i, 0], Jv[i, 1], Jv[i, 2], Js[i, 0], Js[i, 1] = sigma2_grads_pt(x, y, omx, omy, u[2])


@jit_inline
def predict_features_into(s, chi, u, dt, out):
    """One explicit-Euler step of the feature model: ``out = s + dt L_s(s, chi) u``.

    The between-frames predictor of :class:`vsasfm.loop.ServoLoop` and the first-order
    latency compensation of a measurement. In-place use (``out is s``) is allowed.
    """
    for i in range(s.shape[0]):
        x = s[i, 0]
        y = s[i, 1]
        xd, yd = s_dot_pt(x, y, chi[i], u)
        out[i, 0] = x + dt * xd
        out[i, 1] = y + dt * yd


@jit_inline
def project_into(points_w, wMc, P, s, chi):
    """Camera-frame points ``P`` (N, 3) of world points seen from ``wMc``, their normalized
    projections ``s`` (N, 2) and inverse depths ``chi`` (N,); returns ``min Z``.

    ``P = cRw^T (X_w - t)``; ``s`` and ``chi`` are only meaningful where ``Z > 0`` (the
    caller checks ``min Z`` first: a point at or behind the camera has no projection).
    """
    tc0 = -(wMc[0, 0] * wMc[0, 3] + wMc[1, 0] * wMc[1, 3] + wMc[2, 0] * wMc[2, 3])
    tc1 = -(wMc[0, 1] * wMc[0, 3] + wMc[1, 1] * wMc[1, 3] + wMc[2, 1] * wMc[2, 3])
    tc2 = -(wMc[0, 2] * wMc[0, 3] + wMc[1, 2] * wMc[1, 3] + wMc[2, 2] * wMc[2, 3])
    zmin = math.inf
    for i in range(points_w.shape[0]):
        X = points_w[i, 0]
        Y = points_w[i, 1]
        W = points_w[i, 2]
        P[i, 0] = X * wMc[0, 0] + Y * wMc[1, 0] + W * wMc[2, 0] + tc0
        P[i, 1] = X * wMc[0, 1] + Y * wMc[1, 1] + W * wMc[2, 1] + tc1
        Zi = X * wMc[0, 2] + Y * wMc[1, 2] + W * wMc[2, 2] + tc2
        P[i, 2] = Zi
        if Zi < zmin or Zi != Zi:
            zmin = Zi
    for i in range(points_w.shape[0]):
        ci = 1.0 / P[i, 2] if P[i, 2] != 0.0 else math.inf
        chi[i] = ci
        s[i, 0] = P[i, 0] * ci
        s[i, 1] = P[i, 1] * ci
    return zmin


@jit_inline
def outside_image(x, y, u0, v0, px, py, margin, wlim, hlim):
    """Whether the normalized point ``(x, y)`` is outside the image: its pixel
    ``(u0 + px x, v0 + py y)`` closer than ``margin`` to the border of the
    ``[0, width-1] x [0, height-1]`` image (``wlim = width - 1 - margin``, likewise ``hlim``).
    """
    uu = u0 + px * x
    vv = v0 + py * y
    return uu < margin or uu > wlim or vv < margin or vv > hlim


@jit
def outside_image_mask(s, u0, v0, px, py, margin, width, height, out):
    """:func:`outside_image` for N points into the boolean vector ``out``; returns the count."""
    wlim = width - 1 - margin
    hlim = height - 1 - margin
    cnt = 0
    for i in range(s.shape[0]):
        b = outside_image(s[i, 0], s[i, 1], u0, v0, px, py, margin, wlim, hlim)
        out[i] = b
        if b:
            cnt += 1
    return cnt
