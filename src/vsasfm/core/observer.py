"""The active structure-from-motion observer, [P] Eq. (2): its gain and vector field per
point, one Euler / RK4 step."""

from __future__ import annotations

import math

from .layout import (
    H_CONSTANT,
    INT_EULER,
    O_ALPHA,
    O_CHIMAX,
    O_CHIMIN,
    O_HCONST,
    O_HMIN,
    jit,
    jit_inline,
)
from .point import f_m_pt, f_u_pt, omega_pt


@jit_inline
def observer_gain_pt(omx, omy, op, h_mode):
    """``h_i`` with ``H_i = h_i I_2`` (see :mod:`vsasfm.estimation.observer` for the choice):
    ``max(h_min, 2 sqrt(alpha) sigma_i)`` (critical) or ``h_const`` (constant)."""
    if h_mode == H_CONSTANT:
        return op[O_HCONST]
    hv = 2.0 * math.sqrt(op[O_ALPHA]) * math.sqrt(omx * omx + omy * omy)
    return hv if (hv >= op[O_HMIN] or hv != hv) else op[O_HMIN]  # np.maximum


@jit_inline
def observer_field_pt(x, y, omx, omy, fmx, fmy, h, alpha, vz, wx, wy, sx, sy, c):
    """[P] Eq. (2) for one point at the estimate ``(s_hat, chi_hat) = ((sx, sy), c)``::

        s_hat_dot   = f_m(s, w) + Omega^T chi_hat + H xi,          xi = s - s_hat
        chi_hat_dot = f_u(s, chi_hat, u) + alpha Omega xi
    """
    xix = x - sx
    xiy = y - sy
    return (fmx + omx * c + h * xix, fmy + omy * c + h * xiy,
            f_u_pt(x, y, c, vz, wx, wy) + alpha * (omx * xix + omy * xiy))


@jit
def observer_field_into(s_hat, chi_hat, s, u, op, h_mode, sd, cd):
    """The vector field of [P] Eq. (2): ``s_hat_dot`` (N, 2), ``chi_hat_dot`` (N,)."""
    for i in range(s.shape[0]):
        x = s[i, 0]
        y = s[i, 1]
        omx, omy = omega_pt(x, y, u[0], u[1], u[2])
        fmx, fmy = f_m_pt(x, y, u[3], u[4], u[5])
        h = observer_gain_pt(omx, omy, op, h_mode)
        a, b, c = observer_field_pt(x, y, omx, omy, fmx, fmy, h, op[O_ALPHA], u[2], u[3],
                                    u[4], s_hat[i, 0], s_hat[i, 1], chi_hat[i])
        sd[i, 0] = a
        sd[i, 1] = b
        cd[i] = c


@jit_inline
def observer_step_into(s_hat, chi_hat, s, u, dt, op, h_mode, integrator, s_out, c_out):
    """One step of [P] Eq. (2) with ``(s, u)`` (and ``H``) held over the step.

    The points are decoupled (``Omega`` block diagonal, ``H_i = h_i I``), so each point is
    integrated with scalars: explicit Euler, or classical RK4 on the frozen inputs. The
    result is projected on ``[chi_min, chi_max]`` (NaN stays NaN, as ``np.clip``).
    In-place use (``s_out is s_hat``) is allowed.
    """
    alpha = op[O_ALPHA]
    vz = u[2]
    wx = u[3]
    wy = u[4]
    lo = op[O_CHIMIN]
    hi = op[O_CHIMAX]
    for i in range(s.shape[0]):
        x = s[i, 0]
        y = s[i, 1]
        omx, omy = omega_pt(x, y, u[0], u[1], vz)
        h = observer_gain_pt(omx, omy, op, h_mode)
        fmx, fmy = f_m_pt(x, y, wx, wy, u[5])
        s0x = s_hat[i, 0]
        s0y = s_hat[i, 1]
        c0 = chi_hat[i]
        k1x, k1y, k1c = observer_field_pt(x, y, omx, omy, fmx, fmy, h, alpha, vz, wx, wy,
                                          s0x, s0y, c0)
        if integrator == INT_EULER:
            s1x = s0x + dt * k1x
            s1y = s0y + dt * k1y
            c1 = c0 + dt * k1c
        else:
            hdt = 0.5 * dt
            k2x, k2y, k2c = observer_field_pt(x, y, omx, omy, fmx, fmy, h, alpha, vz, wx, wy,
                                              s0x + hdt * k1x, s0y + hdt * k1y,
                                              c0 + hdt * k1c)
            k3x, k3y, k3c = observer_field_pt(x, y, omx, omy, fmx, fmy, h, alpha, vz, wx, wy,
                                              s0x + hdt * k2x, s0y + hdt * k2y,
                                              c0 + hdt * k2c)
            k4x, k4y, k4c = observer_field_pt(x, y, omx, omy, fmx, fmy, h, alpha, vz, wx, wy,
                                              s0x + dt * k3x, s0y + dt * k3y, c0 + dt * k3c)
            d6 = dt / 6.0
            s1x = s0x + d6 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x)
            s1y = s0y + d6 * (k1y + 2.0 * k2y + 2.0 * k3y + k4y)
            c1 = c0 + d6 * (k1c + 2.0 * k2c + 2.0 * k3c + k4c)
        if c1 < lo:
            c1 = lo
        elif c1 > hi:
            c1 = hi
        s_out[i, 0] = s1x
        s_out[i, 1] = s1y
        c_out[i] = c1
