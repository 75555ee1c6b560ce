"""Numba kernels of the 1 kHz loop: the one production implementation of each formula.

Written as scalar loops (``@njit(cache=True)``, no fast-math), in a fixed evaluation order,
so that every caller -- the NumPy-facing API, :class:`vsasfm.loop.ServoLoop`, the stepped
and the fused simulator engines, the campaigns -- gets bit-identical results for the same
inputs. The readable NumPy forms of the same formulas are test oracles (``tests/oracle.py``;
``tests/test_core.py`` checks every kernel against them to 1e-12 and whole runs to 1e-9).

=====================================  =================================================
kernel                                 formula
=====================================  =================================================
:func:`interaction_matrix_into`        ``L_s`` of N points ([P] Sec. III-A)
:func:`interaction_matrix_dot_into`    ``L_s_dot`` along ``(s_dot, chi_dot)``
:func:`feature_rates_into`             ``s_dot = f_m + Omega^T chi``, ``chi_dot = f_u`` (1)
:func:`sfm_terms_into`                 ``f_m``, ``Omega``, ``sigma^2``, ``J_v``, ``J_s`` (1), (4)
:func:`project_into`, :func:`outside_image`  perspective projection, image-border test
:func:`distort_pt`, :func:`undistort_pt`  Brown-Conrady lens distortion and its inverse
:func:`camera_pose_into` ...           Afma6 / free-camera kinematics (``J_C``, ``J_C_dot``)
:func:`observer_step_into`             [P] Eq. (2), Euler / RK4
:func:`switching_lambda`, :func:`next_phase`  Fig. 1, Sec. III-C
:func:`pinv_solve_ws`                  ``J^+ rhs`` (QR with certificate, Jacobi SVD fallback)
:func:`task_kinematics_into`           ``e, e_dot, L, L_dot, J, J_dot`` on ``chi_hat``
:func:`classical_law_into`             [P] Eq. (9)
:func:`norm_jacobian_into`             ``nu, nu_dot, J_nu, J_nu_dot`` of Sec. III-B
:func:`norm_law_into`                  [P] Eq. (10)
:func:`norm_singularity`               the guard of (10) near its singularity (``mu``, ``h``)
:func:`active_term_into`               [P] Eq. (8) summed over the points (Sec. IV)
:func:`alignment_into`, :func:`r_align_into`  ``delta = P_e e_dot``, [P] Eq. (15)
:func:`joint_limit_term_into`          joint-limit avoidance in ``r`` of (10)
:func:`controller_core`                the controller of Sec. III-C (phase, law, r of (16))
:func:`loop_tick_core`                 one tick of :class:`vsasfm.loop.ServoLoop`
:func:`run_ticks`                      the fused multi-rate simulation (kinematic plant)
=====================================  =================================================

Conventions
-----------
Arrays are float64, C-contiguous; outputs are preallocated and passed in (``*_into``);
temporaries are carved from flat workspaces, so that nothing allocates in the loop.
Parameters travel as packed vectors built by :mod:`vsasfm.core.pack` (offsets below).
Sizes are general: N >= 1 points (m = 2N features), n joint velocities; ``J_C`` is 6 x n.

The pseudo-inverse of (9)
-------------------------
``numpy.linalg.pinv`` (LAPACK SVD) is far too slow for a 1 kHz tick. :func:`pinv_solve_ws`
computes the same ``J^+ rhs`` by Householder QR of ``J`` (m x n, m >= n) and back
substitution, which is the unique least-squares solution when ``J`` has full column rank.
Full rank *in the sense of the rcond cut-off* is certified cheaply: with ``R`` the
triangular factor, ``kappa_2(J) <= kappa_F(R) = |R|_F |R^-1|_F``; when
``kappa_F(R) * rcond < 0.1`` every singular value exceeds ``10 rcond s_max``, so NumPy
keeps all of them and both results are the same. Otherwise (near-singular or rank
deficient ``J``, or ``m < n``: a redundant robot) a one-sided Jacobi SVD (Hestenes) is used
with exactly NumPy's rule: singular values ``s_i > rcond * max(s)`` are inverted, the
others dropped.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .boxqp import limit_qp_into, limit_qp_workspace_size

_jit = njit(cache=True, error_model="numpy", nogil=True)
#: the composite steps, inlined at numba's IR level into their callers (the fused loop, the
#: Python-facing tick): passing the tuples of workspace views to a separate function costs
#: a reference-count update per array per call, about half the fused tick
_jit_inline = njit(cache=True, error_model="numpy", nogil=True, inline="always")

# ----------------------------------------------------------------------------- packing
#: robot kinds: compiled closed forms (Afma6, free camera) or kinematics given per tick
ROBOT_AFMA6, ROBOT_FREE, ROBOT_GIVEN = 0, 1, 2
R_KIND, R_COUPL, R_LONG, R_CVE, R_EMC, R_QMIN, R_QMAX, R_SIZE = 0, 1, 2, 3, 39, 55, 61, 67

(G_KP, G_KV, G_KD1, G_KD2, G_KSIGMA, G_NUT, G_NUBART, G_DELTAT, G_STEEP, G_EPSNORM,
 G_EPSNU, G_RCOND, G_MUG, G_MUGW, G_ASTRAT, G_SPEED, G_SPEEDK, G_EAW, G_EAMIN, G_EAFADE,
 G_MULATCH, G_EANU, G_XLO, G_XHI, G_YLO, G_YHI, G_VISM, G_TURN, G_CBW, G_FADET, G_ESPEED,
 G_SIZE) = range(32)
#: active strategies (``active.strategy``, ``g[G_ASTRAT]``): [P] (8); the normalized
#: gradient; the constant translational speed of Spica & Robuffo Giordano (CDC 2013)
ACTIVE_PAPER, ACTIVE_NORMALIZED, ACTIVE_CONSTANT_SPEED = 0, 1, 2

O_ALPHA, O_HMIN, O_HCONST, O_CHIMIN, O_CHIMAX, O_SIZE = range(6)

H_CRITICAL, H_CONSTANT = 0, 1
INT_EULER, INT_RK4 = 0, 1
STRAT_CLASSICAL, STRAT_THREE_PHASE = 0, 1
PHASE_NORM_ACTIVE, PHASE_ALIGN, PHASE_CLASSICAL = 1, 2, 3
#: the estimation-aware switch's information-gathering phase (not in the paper), before 1
PHASE_GATHER = 0
DEPTH_OBSERVER, DEPTH_TRUE, DEPTH_DESIRED = 0, 1, 2
VELFB_COMMANDED, VELFB_MEASURED = 0, 1

#: diagnostics vector written by the controller (the singularity guard of (10) last:
#: ``rho``, ``mu`` and the hand-over weight ``h`` of :func:`norm_singularity`)
(D_NU, D_NU_DOT, D_DELTA_SQ, D_SIGMA2, D_LAM, D_PHASE, D_RHO, D_MU, D_HANDOVER,
 D_VSCALE, D_ASCALE, D_JLW, D_EXCITE, D_GATHER, D_SIZE) = range(15)

#: loop constants ``cst``: gains, observer, codes, robot, then s* (2N), chi* (N), chi_hat0 (N),
#: the joint velocity limits (n; used when ``cst[C_VLIM] != 0``), the joint acceleration
#: limits (n; used when ``cst[C_ALIM] != 0``), the joint position limits ``q_min``, ``q_max``
#: (n each; read by the joint-limit avoidance, :func:`joint_limit_term_into`, whose gain
#: and thresholds are ``C_JLK, C_JLRHO, C_JLRHO1``; ``C_JLK = 0``: no avoidance)
C_G = 0
C_O = C_G + G_SIZE
(C_STRATEGY, C_SKIP2, C_HMODE, C_INTEG, C_DEPTH, C_VELFB, C_VLIM, C_ALIM, C_JLK, C_JLRHO,
 C_JLRHO1) = range(C_O + O_SIZE, C_O + O_SIZE + 11)
C_R = C_JLRHO1 + 1
C_VAR = C_R + R_SIZE

#: loop status codes (0: tick accepted)
(LS_OK, LS_NONFINITE_S, LS_NONFINITE_CHI, LS_NONFINITE_QDOT, LS_NONFINITE_QDD,
 LS_NONPOSITIVE_CHI, LS_NONFINITE_Q, LS_BAD_TIME) = range(8)

# fused simulation: integer configuration ``ic``
#: (``IC_LENS``: the camera's lens distorts, the image check is on the distorted pixels;
#: ``IC_LENS_MEAS``: the measurements go through the lens, ``LENS_MEAS_*``; ``IC_QP``: law (9)
#: under joint limits by a QP, control.limits = "qp")
(IC_CMD_EVERY, IC_HZ, IC_NTICKS, IC_LAT, IC_MODE, IC_NOISE, IC_VSTRICT, IC_LENS, IC_LENS_MEAS,
 IC_QP, IC_SIZE) = range(11)
# fused simulation: float configuration ``fc``
#: (``FC_K1`` ...: the lens's Brown-Conrady coefficients ``k1, k2, p1, p2, k3``, ``LENS_*``)
(FC_ZMIN, FC_MARGIN, FC_WLIM, FC_HLIM, FC_U0, FC_V0, FC_PX, FC_PY, FC_STOPNU, FC_DT,
 FC_K1, FC_K2, FC_P1, FC_P2, FC_K3, FC_QPMARGIN, FC_TCMD, FC_SIZE) = range(18)
# fused simulation: evolving integer state ``st_i`` (``SI_QP``: the ticks the QP was active)
SI_NEXT_FRAME, SI_NEXT_DELIVER, SI_QP, SI_SIZE = range(4)

MODE_IDEAL, MODE_CAMERA = 0, 1
#: what a distorting lens does to the measurements: nothing (no lens, or the image engine,
#: whose sensor applies it), distorted (no correction), distorted then undistorted
LENS_MEAS_NONE, LENS_MEAS_DISTORTED, LENS_MEAS_UNDISTORTED = 0, 1, 2
#: Brown-Conrady coefficients ``dc`` in OpenCV's order
LENS_K1, LENS_K2, LENS_P1, LENS_P2, LENS_K3, LENS_SIZE = range(6)
#: Newton iterations of :func:`undistort_pt` at most (it converges in 3-6 inside the image)
LENS_NEWTON_MAX = 30

# end codes returned by run_ticks
(END_NONE, END_COMPLETED, END_CONVERGED, END_BEHIND, END_OUT_OF_IMAGE, END_JOINT_LIMIT,
 END_NONFINITE_QDD, END_NONFINITE_Q, END_NONFINITE_S, END_NONFINITE_CHI,
 END_NONFINITE_QDOT, END_VELOCITY_LIMIT) = range(12)


# ----------------------------------------------------------------------------- one point
# The formulas of one point, [P] Eq. (1) and (4) with m = 2, p = 1. Every kernel below
# that needs them calls these (numba inlines them), so each is written exactly once.
@_jit_inline
def f_m_pt(x, y, wx, wy, wz):
    """``f_m(s, w)`` of one point, [P] Eq. (1): the rotational image motion."""
    return (x * y * wx - (1.0 + x * x) * wy + y * wz,
            (1.0 + y * y) * wx - x * y * wy - x * wz)


@_jit_inline
def omega_pt(x, y, vx, vy, vz):
    """``Omega_i(s_i, v) = [x v_z - v_x, y v_z - v_y]``, [P] Eq. (1)."""
    return x * vz - vx, y * vz - vy


@_jit_inline
def f_u_pt(x, y, c, vz, wx, wy):
    """``f_u(s, chi, u) = v_z chi^2 + (y w_x - x w_y) chi``, [P] Eq. (1)."""
    return vz * c * c + (y * wx - x * wy) * c


@_jit_inline
def s_dot_pt(x, y, c, u):
    """``s_dot = f_m(s, w) + Omega(s, v)^T chi = L_s(s, chi) u`` of one point."""
    fmx, fmy = f_m_pt(x, y, u[3], u[4], u[5])
    omx, omy = omega_pt(x, y, u[0], u[1], u[2])
    return fmx + omx * c, fmy + omy * c


@_jit_inline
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


@_jit_inline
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


# ----------------------------------------------------------------------------- features
@_jit
def interaction_matrix_into(s, chi, L):
    """Stacked ``L_s`` (2N x 6) of N points into ``L`` ([P] Sec. III-A)."""
    for i in range(s.shape[0]):
        interaction_rows_pt(s[i, 0], s[i, 1], chi[i], L, 2 * i)


@_jit
def interaction_matrix_dot_into(s, chi, s_dot, chi_dot, Ld):
    """``L_s_dot`` (2N x 6) along ``(s_dot, chi_dot)`` into ``Ld``."""
    for i in range(s.shape[0]):
        interaction_dot_rows_pt(s[i, 0], s[i, 1], chi[i], s_dot[i, 0], s_dot[i, 1],
                                chi_dot[i], Ld, 2 * i)


@_jit
def feature_rates_into(s, chi, u, s_dot, chi_dot):
    """``s_dot = f_m(s, w) + Omega(s, v)^T chi``, ``chi_dot = f_u(s, chi, u)`` ([P] Eq. (1))."""
    for i in range(s.shape[0]):
        x = s[i, 0]
        y = s[i, 1]
        xd, yd = s_dot_pt(x, y, chi[i], u)
        s_dot[i, 0] = xd
        s_dot[i, 1] = yd
        chi_dot[i] = f_u_pt(x, y, chi[i], u[2], u[3], u[4])


@_jit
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


@_jit_inline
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


@_jit_inline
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


@_jit_inline
def outside_image(x, y, u0, v0, px, py, margin, wlim, hlim):
    """Whether the normalized point ``(x, y)`` is outside the image: its pixel
    ``(u0 + px x, v0 + py y)`` closer than ``margin`` to the border of the
    ``[0, width-1] x [0, height-1]`` image (``wlim = width - 1 - margin``, likewise ``hlim``).
    """
    uu = u0 + px * x
    vv = v0 + py * y
    return uu < margin or uu > wlim or vv < margin or vv > hlim


@_jit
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


# ----------------------------------------------------------------------------- lens
# The Brown-Conrady ("plumb bob") model of OpenCV and ROS on normalized coordinates, once.
@_jit_inline
def distort_pt(x, y, dc):
    """Distorted normalized point of the pinhole point ``(x, y)``: with ``r^2 = x^2 + y^2``,
    ``x_d = x (1 + k1 r^2 + k2 r^4 + k3 r^6) + 2 p1 x y + p2 (r^2 + 2 x^2)``,
    ``y_d = y (1 + k1 r^2 + k2 r^4 + k3 r^6) + p1 (r^2 + 2 y^2) + 2 p2 x y``
    (``dc = (k1, k2, p1, p2, k3)``, OpenCV's ``distortion_coefficients`` order)."""
    k1 = dc[LENS_K1]
    k2 = dc[LENS_K2]
    p1 = dc[LENS_P1]
    p2 = dc[LENS_P2]
    k3 = dc[LENS_K3]
    xy = x * y
    r2 = x * x + y * y
    rad = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    return (x * rad + 2.0 * p1 * xy + p2 * (r2 + 2.0 * x * x),
            y * rad + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * xy)


@_jit_inline
def distort_jacobian_pt(x, y, dc):
    """``d(x_d, y_d) / d(x, y)`` of :func:`distort_pt` as ``(a, b, c, d)`` =
    ``[[dxd/dx, dxd/dy], [dyd/dx, dyd/dy]]``."""
    k1 = dc[LENS_K1]
    k2 = dc[LENS_K2]
    p1 = dc[LENS_P1]
    p2 = dc[LENS_P2]
    k3 = dc[LENS_K3]
    r2 = x * x + y * y
    rad = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    drad = k1 + r2 * (2.0 * k2 + 3.0 * r2 * k3)  # d rad / d r^2
    cross = 2.0 * x * y * drad + 2.0 * p1 * x + 2.0 * p2 * y
    return (rad + 2.0 * x * x * drad + 2.0 * p1 * y + 6.0 * p2 * x, cross, cross,
            rad + 2.0 * y * y * drad + 6.0 * p1 * y + 2.0 * p2 * x)


@_jit_inline
def undistort_pt(xd, yd, dc):
    """The pinhole point ``(x, y)`` whose :func:`distort_pt` is ``(xd, yd)``: Newton's method
    from ``(xd, yd)`` with :func:`distort_jacobian_pt`, to a residual of 1e-15 (OpenCV's
    ``undistortPoints`` iterates the fixed point instead). ``(nan, nan)`` when there is no
    such point inside the lens's valid region (the Jacobian's determinant turns <= 0, past
    the radius where the polynomial folds back, or no convergence)."""
    x = xd
    y = yd
    for _ in range(LENS_NEWTON_MAX):
        fx, fy = distort_pt(x, y, dc)
        fx -= xd
        fy -= yd
        if abs(fx) <= 1e-15 and abs(fy) <= 1e-15:
            return x, y
        a, b, c, d = distort_jacobian_pt(x, y, dc)
        det = a * d - b * c
        if not det > 0.0:
            break
        x -= (d * fx - b * fy) / det
        y -= (a * fy - c * fx) / det
    fx, fy = distort_pt(x, y, dc)
    if abs(fx - xd) <= 1e-12 and abs(fy - yd) <= 1e-12:
        a, b, c, d = distort_jacobian_pt(x, y, dc)
        if a * d - b * c > 0.0:
            return x, y
    return math.nan, math.nan


@_jit
def distort_points_into(s, dc, out):
    """:func:`distort_pt` of N points ``s`` (N, 2) into ``out``."""
    for i in range(s.shape[0]):
        out[i, 0], out[i, 1] = distort_pt(s[i, 0], s[i, 1], dc)


@_jit
def undistort_points_into(sd, dc, out):
    """:func:`undistort_pt` of N distorted points ``sd`` (N, 2) into ``out``; returns how many
    have no undistorted point (their rows are NaN)."""
    bad = 0
    for i in range(sd.shape[0]):
        x, y = undistort_pt(sd[i, 0], sd[i, 1], dc)
        out[i, 0] = x
        out[i, 1] = y
        if x != x:
            bad += 1
    return bad


@_jit_inline
def lens_measure_into(s, off, has_off, dc, undistort, out):
    """What a camera with a distorting lens measures of the pinhole features ``s`` (N, 2):
    the distorted points, plus the offsets ``off`` (pixel noise / focal, in the distorted
    image) when ``has_off``, then undistorted when ``undistort`` (the correction), else taken
    as they are (no correction)."""
    for i in range(s.shape[0]):
        xd, yd = distort_pt(s[i, 0], s[i, 1], dc)
        if has_off:
            xd += off[i, 0]
            yd += off[i, 1]
        if undistort:
            xd, yd = undistort_pt(xd, yd, dc)
        out[i, 0] = xd
        out[i, 1] = yd


@_jit
def lens_measure(s, off, has_off, dc, undistort, out):
    """:func:`lens_measure_into` for the Python sensors (the stepped engine)."""
    lens_measure_into(s, off, has_off, dc, undistort, out)


@_jit_inline
def lens_outside_image(x, y, dc, u0, v0, px, py, margin, wlim, hlim):
    """:func:`outside_image` of the pinhole point ``(x, y)`` seen through the lens: its
    distorted pixel, and outside the lens's valid region (the distortion's Jacobian
    determinant <= 0, where the polynomial folds back) counts as outside."""
    a, b, c, d = distort_jacobian_pt(x, y, dc)
    if not a * d - b * c > 0.0:
        return True
    xd, yd = distort_pt(x, y, dc)
    return outside_image(xd, yd, u0, v0, px, py, margin, wlim, hlim)


@_jit
def lens_outside_image_mask(s, dc, u0, v0, px, py, margin, width, height, out):
    """:func:`lens_outside_image` for N points into ``out``; returns the count."""
    wlim = width - 1 - margin
    hlim = height - 1 - margin
    cnt = 0
    for i in range(s.shape[0]):
        b = lens_outside_image(s[i, 0], s[i, 1], dc, u0, v0, px, py, margin, wlim, hlim)
        out[i] = b
        if b:
            cnt += 1
    return cnt


# ----------------------------------------------------------------------------- robots
@_jit_inline
def afma6_trig(q, rp):
    """``(sin, cos)`` of joints 4 and 5 and of the effective joint 6 angle
    ``q[5] - coupl_56 q[4]`` (ViSP's coupling of the Afma6's last two axes)."""
    q6 = q[5] - rp[R_COUPL] * q[4]
    return (math.sin(q[3]), math.cos(q[3]), math.sin(q[4]), math.cos(q[4]), math.sin(q6),
            math.cos(q6))


@_jit_inline
def afma6_fMe_into(q, rp, M):
    """``vpAfma6::get_fMe`` (closed form, see :mod:`vsasfm.robots.afma6`) into ``M`` (4x4)."""
    l56 = rp[R_LONG]
    s1, c1, s2, c2, s3, c3 = afma6_trig(q, rp)
    M[0, 0] = s1 * s2 * c3 + c1 * s3
    M[0, 1] = -s1 * s2 * s3 + c1 * c3
    M[0, 2] = -s1 * c2
    M[0, 3] = q[0] + l56 * c1
    M[1, 0] = -c1 * s2 * c3 + s1 * s3
    M[1, 1] = c1 * s2 * s3 + s1 * c3
    M[1, 2] = c1 * c2
    M[1, 3] = q[1] + l56 * s1
    M[2, 0] = c2 * c3
    M[2, 1] = -c2 * s3
    M[2, 2] = s2
    M[2, 3] = q[2]
    M[3, 0] = 0.0
    M[3, 1] = 0.0
    M[3, 2] = 0.0
    M[3, 3] = 1.0


@_jit_inline
def afma6_eJe_into(q, rp, J):
    """``vpAfma6::get_eJe`` into ``J`` (6x6)."""
    k = rp[R_COUPL]
    l56 = rp[R_LONG]
    s4, c4, s5, c5, s6, c6 = afma6_trig(q, rp)
    for i in range(6):
        for j in range(6):
            J[i, j] = 0.0
    J[0, 0] = s4 * s5 * c6 + c4 * s6
    J[0, 1] = -c4 * s5 * c6 + s4 * s6
    J[0, 2] = c5 * c6
    J[0, 3] = -l56 * s5 * c6
    J[1, 0] = -s4 * s5 * s6 + c4 * c6
    J[1, 1] = c4 * s5 * s6 + s4 * c6
    J[1, 2] = -c5 * s6
    J[1, 3] = l56 * s5 * s6
    J[2, 0] = -s4 * c5
    J[2, 1] = c4 * c5
    J[2, 2] = s5
    J[2, 3] = l56 * c5
    J[3, 3] = c5 * c6
    J[3, 4] = s6
    J[4, 3] = -c5 * s6
    J[4, 4] = c6
    J[5, 3] = s5
    J[5, 4] = -k
    J[5, 5] = 1.0


@_jit_inline
def afma6_eJe_dot_into(q, qd, rp, D):
    """Closed-form ``d/dt eJe`` along ``q_dot`` (``Afma6.eJe_dot``) into ``D`` (6x6)."""
    k = rp[R_COUPL]
    l56 = rp[R_LONG]
    d3 = qd[3]
    d4 = qd[4]
    d5 = qd[5]
    w6 = d5 - k * d4
    s4, c4, s5, c5, s6, c6 = afma6_trig(q, rp)
    J00 = s4 * s5 * c6 + c4 * s6
    J01 = -c4 * s5 * c6 + s4 * s6
    J10 = -s4 * s5 * s6 + c4 * c6
    J11 = c4 * s5 * s6 + s4 * c6
    c5c6d4 = c5 * c6 * d4
    c5s6d4 = c5 * s6 * d4
    for i in range(6):
        for j in range(6):
            D[i, j] = 0.0
    D[0, 0] = -d3 * J01 + s4 * c5c6d4 + w6 * J10
    D[0, 1] = d3 * J00 - c4 * c5c6d4 + w6 * J11
    D[0, 2] = -s5 * c6 * d4 - c5 * s6 * w6
    D[0, 3] = -l56 * (c5c6d4 - s5 * s6 * w6)
    D[1, 0] = -d3 * J11 - s4 * c5s6d4 - w6 * J00
    D[1, 1] = d3 * J10 + c4 * c5s6d4 - w6 * J01
    D[1, 2] = s5 * s6 * d4 - c5 * c6 * w6
    D[1, 3] = l56 * (c5s6d4 + s5 * c6 * w6)
    D[2, 0] = -c4 * c5 * d3 + s4 * s5 * d4
    D[2, 1] = -s4 * c5 * d3 - c4 * s5 * d4
    D[2, 2] = c5 * d4
    D[2, 3] = -l56 * s5 * d4
    D[3, 3] = D[0, 2]
    D[3, 4] = c6 * w6
    D[4, 3] = D[1, 2]
    D[4, 4] = -s6 * w6
    D[5, 3] = c5 * d4
    D[5, 4] = 0.0
    D[5, 5] = 0.0


@_jit_inline
def _cve_times(rp, E, out):
    """``out = cVe @ E`` (6x6) with ``cVe`` taken from the packed robot."""
    for i in range(6):
        for j in range(6):
            acc = 0.0
            for k in range(6):
                acc += rp[R_CVE + 6 * i + k] * E[k, j]
            out[i, j] = acc


@_jit
def free_camera_pose_into(q, M):
    """``FreeCamera.camera_pose``: position ``q[:3]``, unit quaternion ``q[3:]`` (w, x, y, z)."""
    n2 = q[3] * q[3] + q[4] * q[4] + q[5] * q[5] + q[6] * q[6]
    nn = math.sqrt(n2)
    w = q[3] / nn
    x = q[4] / nn
    y = q[5] / nn
    z = q[6] / nn
    xx = x * x
    yy = y * y
    zz = z * z
    xy = x * y
    xz = x * z
    yz = y * z
    wx = w * x
    wy = w * y
    wz = w * z
    M[0, 0] = 1.0 - 2.0 * (yy + zz)
    M[0, 1] = 2.0 * (xy - wz)
    M[0, 2] = 2.0 * (xz + wy)
    M[1, 0] = 2.0 * (xy + wz)
    M[1, 1] = 1.0 - 2.0 * (xx + zz)
    M[1, 2] = 2.0 * (yz - wx)
    M[2, 0] = 2.0 * (xz - wy)
    M[2, 1] = 2.0 * (yz + wx)
    M[2, 2] = 1.0 - 2.0 * (xx + yy)
    M[0, 3] = q[0]
    M[1, 3] = q[1]
    M[2, 3] = q[2]
    M[3, 0] = 0.0
    M[3, 1] = 0.0
    M[3, 2] = 0.0
    M[3, 3] = 1.0


@_jit_inline
def camera_pose_into(q, rp, tmp44, M):
    """Camera pose ``wMc`` (4x4) into ``M``; ``tmp44`` is scratch (Afma6 ``fMe``)."""
    if rp[R_KIND] == ROBOT_FREE:
        free_camera_pose_into(q, M)
        return
    afma6_fMe_into(q, rp, tmp44)
    for i in range(4):
        for j in range(4):
            acc = 0.0
            for k in range(4):
                acc += tmp44[i, k] * rp[R_EMC + 4 * k + j]
            M[i, j] = acc


@_jit_inline
def camera_jacobian_into(q, rp, tmp66, JC):
    """``J_C(q)`` (6x6): ``cVe @ eJe(q)`` for the Afma6, ``I`` for the free camera."""
    if rp[R_KIND] == ROBOT_FREE:
        for i in range(6):
            for j in range(6):
                JC[i, j] = 1.0 if i == j else 0.0
        return
    afma6_eJe_into(q, rp, tmp66)
    _cve_times(rp, tmp66, JC)


@_jit_inline
def camera_jacobian_dot_into(q, qd, rp, tmp66, JCd):
    """``dJ_C/dt`` (6x6): ``cVe @ eJe_dot(q, q_dot)`` for the Afma6, ``0`` for the free camera."""
    if rp[R_KIND] == ROBOT_FREE:
        for i in range(6):
            for j in range(6):
                JCd[i, j] = 0.0
        return
    afma6_eJe_dot_into(q, qd, rp, tmp66)
    _cve_times(rp, tmp66, JCd)


@_jit
def camera_pose(q, rp):
    M = np.empty((4, 4))
    camera_pose_into(q, rp, np.empty((4, 4)), M)
    return M


@_jit
def camera_jacobian(q, rp):
    JC = np.empty((6, 6))
    camera_jacobian_into(q, rp, np.empty((6, 6)), JC)
    return JC


@_jit
def camera_jacobian_dot(q, qd, rp):
    JCd = np.empty((6, 6))
    camera_jacobian_dot_into(q, qd, rp, np.empty((6, 6)), JCd)
    return JCd


@_jit
def free_integrate_into(q, qd, dt, out):
    """``FreeCamera.integrate``: exact motion with the constant body twist for ``dt``."""
    px = q[0]
    py = q[1]
    pz = q[2]
    qw = q[3]
    qx = q[4]
    qy = q[5]
    qz = q[6]
    vx = qd[0] * dt
    vy = qd[1] * dt
    vz = qd[2] * dt
    wx = qd[3] * dt
    wy = qd[4] * dt
    wz = qd[5] * dt
    n = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    qw = qw / n
    qx = qx / n
    qy = qy / n
    qz = qz / n
    theta = math.sqrt(wx * wx + wy * wy + wz * wz)
    if theta < 1e-4:  # geometry.rodrigues_coeffs
        t2 = theta * theta
        b = 0.5 - t2 / 24.0
        c = 1.0 / 6.0 - t2 / 120.0
    else:
        st = math.sin(theta)
        ct = math.cos(theta)
        b = (1.0 - ct) / (theta * theta)
        c = (theta - st) / math.pow(theta, 3.0)
    c1x = wy * vz - wz * vy
    c1y = wz * vx - wx * vz
    c1z = wx * vy - wy * vx
    c2x = wy * c1z - wz * c1y
    c2y = wz * c1x - wx * c1z
    c2z = wx * c1y - wy * c1x
    dx = vx + b * c1x + c * c2x
    dy = vy + b * c1y + c * c2y
    dz = vz + b * c1z + c * c2z
    tx = qy * dz - qz * dy + qw * dx
    ty = qz * dx - qx * dz + qw * dy
    tz = qx * dy - qy * dx + qw * dz
    px += dx + 2.0 * (qy * tz - qz * ty)
    py += dy + 2.0 * (qz * tx - qx * tz)
    pz += dz + 2.0 * (qx * ty - qy * tx)
    half = 0.5 * theta
    if theta < 1e-4:
        kk = 0.5 - theta * theta / 48.0
    else:
        kk = math.sin(half) / theta
    rw = math.cos(half)
    rx = kk * wx
    ry = kk * wy
    rz = kk * wz
    nw = qw * rw - qx * rx - qy * ry - qz * rz
    nx = qw * rx + qx * rw + qy * rz - qz * ry
    ny = qw * ry - qx * rz + qy * rw + qz * rx
    nz = qw * rz + qx * ry - qy * rx + qz * rw
    m = math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
    out[0] = px
    out[1] = py
    out[2] = pz
    out[3] = nw / m
    out[4] = nx / m
    out[5] = ny / m
    out[6] = nz / m




@_jit_inline
def integrate_into(q, qd, dt, rp, out):
    """Configuration after moving with the constant ``q_dot`` for ``dt``: the exponential map
    of the body twist for the free camera (:func:`free_integrate_into`), ``q + q_dot dt``
    for a joint-space robot (joints are prismatic or revolute, Euclidean coordinates)."""
    if rp[R_KIND] == ROBOT_FREE:
        free_integrate_into(q, qd, dt, out)
    else:
        for j in range(q.shape[0]):
            out[j] = q[j] + qd[j] * dt


@_jit_inline
def outside_limits(q, lo, hi):
    """Whether a joint is outside ``[lo, hi]``, or ``q`` is not finite (NaN compares false:
    checked explicitly)."""
    for j in range(q.shape[0]):
        if q[j] < lo[j] or q[j] > hi[j] or not math.isfinite(q[j]):
            return True
    return False


@_jit
def joint_state_fault(q, lo, hi):
    """:func:`outside_limits` for the stepped engine: 0 (fine), 1 (a joint outside its
    limits), 2 (non-finite configuration)."""
    for j in range(q.shape[0]):
        if not math.isfinite(q[j]):
            return 2
    return 1 if outside_limits(q, lo, hi) else 0


# ----------------------------------------------------------------------------- observer
@_jit_inline
def observer_gain_pt(omx, omy, op, h_mode):
    """``h_i`` with ``H_i = h_i I_2`` (see :mod:`vsasfm.estimation.observer` for the choice):
    ``max(h_min, 2 sqrt(alpha) sigma_i)`` (critical) or ``h_const`` (constant)."""
    if h_mode == H_CONSTANT:
        return op[O_HCONST]
    hv = 2.0 * math.sqrt(op[O_ALPHA]) * math.sqrt(omx * omx + omy * omy)
    return hv if (hv >= op[O_HMIN] or hv != hv) else op[O_HMIN]  # np.maximum


@_jit_inline
def observer_field_pt(x, y, omx, omy, fmx, fmy, h, alpha, vz, wx, wy, sx, sy, c):
    """[P] Eq. (2) for one point at the estimate ``(s_hat, chi_hat) = ((sx, sy), c)``::

        s_hat_dot   = f_m(s, w) + Omega^T chi_hat + H xi,          xi = s - s_hat
        chi_hat_dot = f_u(s, chi_hat, u) + alpha Omega xi
    """
    xix = x - sx
    xiy = y - sy
    return (fmx + omx * c + h * xix, fmy + omy * c + h * xiy,
            f_u_pt(x, y, c, vz, wx, wy) + alpha * (omx * xix + omy * xiy))


@_jit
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


@_jit_inline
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


# ----------------------------------------------------------------------------- switching
@_jit_inline
def switching_lambda(nu, g):
    """``lambda(nu)`` of Fig. 1 (Marey & Chaumette sigmoid, exponent clipped to +-700)."""
    a = g[G_STEEP]
    arg = -a * (nu - g[G_NUT]) / (g[G_NUBART] - g[G_NUT]) + 0.5 * a
    if -700.0 > arg:
        arg = -700.0
    if 700.0 < arg:
        arg = 700.0
    return 1.0 / (1.0 + math.exp(arg))


@_jit_inline
def next_phase(phase, nu, delta_sq, g, skip2):
    """Phase machine of [P] Sec. III-C: 1 -> 2 (or 3) at ``nu < nu_T``, 2 -> 3 at ``delta_T``."""
    if phase == PHASE_NORM_ACTIVE and nu < g[G_NUT]:
        phase = PHASE_CLASSICAL if skip2 else PHASE_ALIGN
    if phase == PHASE_ALIGN and delta_sq <= g[G_DELTAT]:
        phase = PHASE_CLASSICAL
    return phase


# ----------------------------------------------------------------------------- pinv of (9)
@_jit
def _qr_solve(J, rhs, rcond, A, b, v, Rinv, x):
    """Least squares by Householder QR; False when not certified full rank (see module)."""
    m, n = J.shape
    for i in range(m):
        b[i] = rhs[i]
        for j in range(n):
            A[i, j] = J[i, j]
    for k in range(n):
        nrm2 = 0.0
        for i in range(k, m):
            nrm2 += A[i, k] * A[i, k]
        nrm = math.sqrt(nrm2)
        if not (nrm > 0.0) or not math.isfinite(nrm):
            return False
        alpha = -nrm if A[k, k] >= 0.0 else nrm
        v[k] = A[k, k] - alpha
        vn2 = v[k] * v[k]
        for i in range(k + 1, m):
            v[i] = A[i, k]
            vn2 += v[i] * v[i]
        A[k, k] = alpha
        f0 = 2.0 / vn2
        for j in range(k + 1, n):
            d = 0.0
            for i in range(k, m):
                d += v[i] * A[i, j]
            f = f0 * d
            for i in range(k, m):
                A[i, j] -= f * v[i]
        d = 0.0
        for i in range(k, m):
            d += v[i] * b[i]
        f = f0 * d
        for i in range(k, m):
            b[i] -= f * v[i]
    # certificate: kappa_F(R) rcond < 0.1
    nR = 0.0
    nRi = 0.0
    for j in range(n):
        Rinv[j, j] = 1.0 / A[j, j]
        nR += A[j, j] * A[j, j]
        nRi += Rinv[j, j] * Rinv[j, j]
        for i in range(j - 1, -1, -1):
            acc = 0.0
            for k in range(i + 1, j + 1):
                acc += A[i, k] * Rinv[k, j]
            Rinv[i, j] = -acc / A[i, i]
            nR += A[i, j] * A[i, j]
            nRi += Rinv[i, j] * Rinv[i, j]
    if not (math.sqrt(nR * nRi) * rcond < 0.1):
        return False
    for i in range(n - 1, -1, -1):
        acc = b[i]
        for k in range(i + 1, n):
            acc -= A[i, k] * x[k]
        x[i] = acc / A[i, i]
    return True


@_jit
def _jacobi_pinv_solve(J, rhs, rcond, A, V, x):
    """``pinv(J, rcond) @ rhs`` by one-sided Jacobi SVD, NumPy's cut-off ``s > rcond s_max``."""
    m, n = J.shape
    for i in range(m):
        for j in range(n):
            A[i, j] = J[i, j]
    for i in range(n):
        for j in range(n):
            V[i, j] = 1.0 if i == j else 0.0
    for _sweep in range(80):
        rotated = False
        for p in range(n - 1):
            for qq in range(p + 1, n):
                a = 0.0
                bb = 0.0
                c = 0.0
                for i in range(m):
                    a += A[i, p] * A[i, p]
                    bb += A[i, qq] * A[i, qq]
                    c += A[i, p] * A[i, qq]
                if c == 0.0 or abs(c) <= 1e-15 * math.sqrt(a * bb):
                    continue
                rotated = True
                zeta = (bb - a) / (2.0 * c)
                t = (1.0 if zeta >= 0.0 else -1.0) / (abs(zeta) + math.sqrt(1.0 + zeta * zeta))
                cs = 1.0 / math.sqrt(1.0 + t * t)
                sn = cs * t
                for i in range(m):
                    ap = A[i, p]
                    aq = A[i, qq]
                    A[i, p] = cs * ap - sn * aq
                    A[i, qq] = sn * ap + cs * aq
                for i in range(n):
                    ap = V[i, p]
                    aq = V[i, qq]
                    V[i, p] = cs * ap - sn * aq
                    V[i, qq] = sn * ap + cs * aq
        if not rotated:
            break
    smax = 0.0
    for j in range(n):
        acc = 0.0
        for i in range(m):
            acc += A[i, j] * A[i, j]
        if acc > smax:
            smax = acc
    cutoff = rcond * math.sqrt(smax)
    for i in range(n):
        x[i] = 0.0
    for j in range(n):
        s2 = 0.0
        d = 0.0
        for i in range(m):
            s2 += A[i, j] * A[i, j]
            d += A[i, j] * rhs[i]
        if math.sqrt(s2) > cutoff:
            f = d / s2
            for i in range(n):
                x[i] += f * V[i, j]


@_jit
def pinv_solve_ws(J, rhs, rcond, A, b, v, Rinv, V, x):
    """``x = pinv(J, rcond) @ rhs``; returns 0 (QR path) or 1 (Jacobi SVD path)."""
    m, n = J.shape
    if m >= n and _qr_solve(J, rhs, rcond, A, b, v, Rinv, x):
        return 0
    _jacobi_pinv_solve(J, rhs, rcond, A, V, x)
    return 1


@_jit
def pinv_solve(J, rhs, rcond):
    """Allocating convenience form of :func:`pinv_solve_ws`: ``(x, path)``."""
    m, n = J.shape
    x = np.empty(n)
    path = pinv_solve_ws(J, rhs, rcond, np.empty((m, n)), np.empty(m), np.empty(m),
                         np.empty((n, n)), np.empty((n, n)), x)
    return x, path


# ----------------------------------------------------------------------------- the task
@_jit_inline
def sigma2_grads_pt(x, y, omx, omy, vz):
    """``J_v,i`` (3) and ``J_s,i`` (2) of one point, [P] Eq. (3)-(4) (derived, see
    :func:`sfm_terms_into`)."""
    return (-2.0 * omx, -2.0 * omy, 2.0 * (omx * x + omy * y), 2.0 * omx * vz,
            2.0 * omy * vz)


@_jit
def controller_workspace_size(n_points, n_dof):
    """Floats of the flat controller workspace (see :func:`carve_controller`)."""
    m = 2 * n_points
    n = n_dof
    return 2 * m * 6 + 3 * m * n + 6 * m + n_points + 6 + 6 * n + 3 * n * n + 36


@_jit
def carve_controller(wk, n_points, n_dof):
    """Named temporaries of the controller, views of the flat workspace ``wk``::

        L, L_dot (m x 6); J, J_dot, QR scratch (m x n); e, e_dot, delta, rhs of (9), two QR
        vectors (m); chi_hat_dot (N); u (6); r, J_nu, J_nu_dot, A of (8), e_dot^T J +
        e^T J_dot, q_ddot_sigma (n); P_nu, R^-1, V (n x n); 6 x 6 scratch.
    """
    m = 2 * n_points
    n = n_dof
    o = 0
    L = wk[o:o + 6 * m].reshape((m, 6))
    o += 6 * m
    Ld = wk[o:o + 6 * m].reshape((m, 6))
    o += 6 * m
    J = wk[o:o + m * n].reshape((m, n))
    o += m * n
    Jd = wk[o:o + m * n].reshape((m, n))
    o += m * n
    QA = wk[o:o + m * n].reshape((m, n))
    o += m * n
    Vm = wk[o:o + 6 * m].reshape((6, m))
    o += 6 * m
    chid = wk[o:o + n_points]
    o += n_points
    u = wk[o:o + 6]
    o += 6
    Vn = wk[o:o + 6 * n].reshape((6, n))
    o += 6 * n
    P = wk[o:o + n * n].reshape((n, n))
    o += n * n
    Rinv = wk[o:o + n * n].reshape((n, n))
    o += n * n
    V = wk[o:o + n * n].reshape((n, n))
    o += n * n
    T66 = wk[o:o + 36].reshape((6, 6))
    return L, Ld, J, Jd, QA, Vm, chid, u, Vn, P, Rinv, V, T66


@_jit_inline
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
    n = qd.shape[0]
    for i in range(6):
        acc = 0.0
        for j in range(n):
            acc += JC[i, j] * qd[j]
        u[i] = acc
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


@_jit_inline
def error_products(e, ed):
    """``(e^T e, e^T e_dot)``."""
    ee = 0.0
    eed = 0.0
    for i in range(e.shape[0]):
        ee += e[i] * e[i]
        eed += e[i] * ed[i]
    return ee, eed


@_jit_inline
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


# ----------------------------------------------------------------------------- laws
@_jit_inline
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


@_jit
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


@_jit_inline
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


@_jit_inline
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


@_jit_inline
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


@_jit_inline
def norm_task_rhs(Jnud, qd, nu, nu_dot, g):
    """``b = -k_v nu_dot - k_p nu - J_nu_dot q_dot``: the ``J_nu q_ddot`` that (10) imposes
    so that ``nu_ddot + k_v nu_dot + k_p nu = 0`` ([P] Eq. (12))."""
    jdq = 0.0
    for j in range(Jnud.shape[0]):
        jdq += Jnud[j] * qd[j]
    return -g[G_KV] * nu_dot - g[G_KP] * nu - jdq


@_jit_inline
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


@_jit_inline
def norm_singularity(Jnu, J, b, qe, g):
    """The guard of (10) near its singularity: ``(rho, mu, h)``.

    Law (10) reaches the 1-D task ``J_nu q_ddot = b`` (:func:`norm_task_rhs`) with the
    minimum-norm acceleration ``q_nu = J_nu^+ b``, ``|q_nu| = |b| / |J_nu|``, ``J_nu = e^T J /
    nu``. It is singular for ``e -> 0`` (handled by the phase switch at ``nu_T``) and for
    ``e -> Ker J^T`` at any ``nu`` ([P] Sec. III-B, [4]): there ``|J_nu| -> 0`` while ``b``
    does not, and ``q_nu`` grows without bound. With an estimated ``J_hat`` that is where
    (10) leads from starts near the goal with depths 3x wrong (issue 15): ``q_dot`` grows,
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


@_jit_inline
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


@_jit_inline
def sigma2_gradient_into(s, u, ed, JC, JCd, qd, A):
    """The joint-space gradient of (7): ``A = (sum_i J_v,i) J_C,v`` into ``A`` (n; ``J_C,v``
    the linear-velocity rows of ``J_C``), ``b = sum_i (J_v,i J_C_dot,v q_dot + J_s,i s_dot_i)``,
    so that ``d/dt sigma^2 = A q_ddot + b``; returns ``(sigma^2, b, |A|^2)``."""
    n = qd.shape[0]
    sig2, jv0, jv1, jv2, bs = sigma2_terms(s, u, ed)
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
    return sig2, bb, AA


@_jit_inline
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
    n = qd.shape[0]
    sig2, bb, AA = sigma2_gradient_into(s, u, ed, JC, JCd, qd, A)
    den = AA if not (g[G_EPSNORM] > AA) else g[G_EPSNORM]
    fb = bb / den
    for j in range(n):
        out[j] = g[G_KSIGMA] * A[j] - A[j] * fb
    return sig2


@_jit_inline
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
    n = qd.shape[0]
    sig2, bb, AA = sigma2_gradient_into(s, u, ed, JC, JCd, qd, A)
    den = AA if not (g[G_EPSNORM] > AA) else g[G_EPSNORM]
    fb = bb / den
    an = math.sqrt(den)
    for j in range(n):
        out[j] = g[G_KSIGMA] * A[j] / an - A[j] * fb
    return sig2


@_jit_inline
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


@_jit_inline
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


@_jit_inline
def active_r_into(s, u, ed, JC, JCd, qd, g, ws, out):
    """``r`` of (11) for the chosen ``active.strategy`` (``g[G_ASTRAT]``) into ``out`` (n):
    ``q_ddot_sigma - k_d1 q_dot`` with (8) (paper, :func:`active_term_into`) or the
    normalized gradient (:func:`active_normalized_into`); the constant-speed strategy's own
    command (:func:`active_constant_speed_into`, which damps the rotation only). Returns
    ``sigma^2``. Every strategy enters (10) through ``P_nu``: the null space of the norm task,
    so (12) holds whichever is chosen. ``k_sigma = 0`` (``case1_no_active``) means no active
    term whichever the strategy: the norm law alone, ``r = -k_d1 q_dot`` ((8) with
    ``k_sigma = 0``), so that the norm-law baseline is the same run for every strategy (the
    constant-speed command would otherwise still hold ``|v|``). ``ws`` is
    :func:`carve_controller`'s tuple."""
    n = qd.shape[0]
    _L, _Ld, _J, _Jd, QA, Vm, _chid, _u, Vn, _P, Rinv, V, _T66 = ws
    A = Vn[3]
    strat = g[G_ASTRAT]
    if strat == ACTIVE_CONSTANT_SPEED and g[G_KSIGMA] != 0.0:
        return active_constant_speed_into(s, u, ed, JC, JCd, qd, g, QA, Vm[3], Vm[4], Vm[5],
                                          Rinv, V, A, Vn[5], out)
    if strat == ACTIVE_NORMALIZED and g[G_KSIGMA] != 0.0:
        sig2 = active_normalized_into(s, u, ed, JC, JCd, qd, g, A, out)
    else:
        sig2 = active_term_into(s, u, ed, JC, JCd, qd, g, A, out)
    for j in range(n):
        out[j] = out[j] - g[G_KD1] * qd[j]  # r of (11)
    return sig2


# ----------------------------------------------------------------------------- excitation
@_jit_inline
def excitation_rate(s, u, alpha):
    """The rate of the estimation-aware switch's excitation measure, ``alpha sigma^2 / N``
    (1/s): for one point the observer error obeys ``z_dot = -alpha sigma_i^2 z + ...``
    ([P] Sec. II, CDC 2013 Sec. III), so ``alpha int sigma_i^2 dt`` counts the e-folds by
    which the estimation error has been reduced; the sum over the points divided by ``N``
    is their mean."""
    return alpha * sigma2_of(s, u) / s.shape[0]


@_jit_inline
def excitation_clock(rate, excite, g):
    """The rate at which the estimation-aware switch's excitation measure advances: the
    observer's :func:`excitation_rate` until it reaches ``switching.excitation_efolds``
    (``n_min``), then, during the fade (up to ``n_min (1 + excitation_fade)``), at least
    ``n_min excitation_fade / switching.fade_time_s``, so that the fade of
    :func:`gather_weight` ends within ``fade_time_s`` seconds: the fade itself slows the
    exploration, and a measure driven only by the excitation could then stall half-way
    (the two laws blended for good). Switch off: the rate unchanged."""
    if g[G_EAW] != 0.0 and g[G_EAMIN] <= excite < g[G_EAMIN] * (1.0 + g[G_EAFADE]):
        rmin = g[G_EAMIN] * g[G_EAFADE] / g[G_FADET]
        if rate < rmin:
            return rmin
    return rate


@_jit_inline
def gather_weight(excite, g):
    """The estimation-aware switch (``switching.estimation_aware``, not in the paper): the
    weight ``w`` of the information-gathering phase, from the accumulated excitation
    ``excite`` (e-folds, :func:`excitation_rate`). ``w = 1`` while ``excite <
    switching.excitation_efolds`` (``n_min``), then a smoothstep down to ``w = 0`` at
    ``n_min (1 + switching.excitation_fade)`` (within ``switching.fade_time_s``,
    :func:`excitation_clock`); always 0 when the switch is off. While ``w > 0`` the
    controller does not leave phase 1 (far from the goal: the paper's law, the active term
    on) and, once ``nu <= switching.explore_nu``, enters the gathering phase 0
    (:func:`gather_law_into`), which it leaves, faded out by ``w``, when ``w = 0``."""
    if g[G_EAW] == 0.0:
        return 0.0
    x = (excite - g[G_EAMIN]) / (g[G_EAMIN] * g[G_EAFADE])
    if not x > 0.0:
        return 1.0
    if x >= 1.0:
        return 0.0
    return 1.0 - x * x * (3.0 - 2.0 * x)


@_jit_inline
def visibility_weight(s, g):
    """The visibility weight of the gathering law's exploration speed in ``[0, 1]``: 1 while
    every point is at least ``2 m`` from the image border, a smoothstep to 0 within ``m =
    switching.visibility_margin_px`` of it (normalized: ``g[G_VISM]``; the border ``[x_lo,
    x_hi] x [y_lo, y_hi]`` in normalized coordinates); 1 when ``m = 0``. The gathering law
    holds the centroid, but the pattern still deforms as the camera circles (perspective):
    the margin slows the circle before a point is lost."""
    m = g[G_VISM]
    if not m > 0.0:
        return 1.0
    d = math.inf
    for i in range(s.shape[0]):
        di = min(s[i, 0] - g[G_XLO], g[G_XHI] - s[i, 0], s[i, 1] - g[G_YLO],
                 g[G_YHI] - s[i, 1])
        if di < d:
            d = di
    y = (d - m) / m
    if not y > 0.0:
        return 0.0
    return 1.0 if y >= 1.0 else y * y * (3.0 - 2.0 * y)


@_jit_inline
def gather_law_into(s, e, ed, qd, J, Jd, JC, JCd, u, g, vis, T, b, QA, qb, qv, Rinv, V, rn,
                    tmp, out, M):
    """The estimation-aware switch's information-gathering law into ``out`` (n); not in the
    paper (``switching.estimation_aware``, near the goal while the observer gathers).

    Why not (10) with an exploration in its null space: while ``chi_hat`` is wrong, the null
    space of the estimated ``J_nu`` is not the true one, the exploration leaks into the true
    task, and (10) itself is driven towards its singularity ``Ker J_hat^T`` (issue 15); both
    end runs near the goal before the estimate has converged. This law instead regulates a
    small task whose Jacobian stays well conditioned whatever ``chi_hat``, and spends the
    rest of the freedom on a bounded, informative translation:

    - the image centroid ``g = (1/N) sum_i s_i`` towards ``g* = (1/N) sum_i s*_i`` at the
      second order, ``J_g q_ddot = -2 w_c g_dot - w_c^2 (g - g*) - J_g_dot q_dot`` (critically
      damped at ``w_c = switching.centroid_bandwidth``, rad/s; faster than (9)'s gains,
      because the feedback must absorb the leak of the exploration through wrong depths), with
      ``J_g`` the mean of the rows of ``J = L_s J_C`` (its rotational block,
      ``[[xy, -(1+x^2), y], [1+y^2, -xy, -x]]`` averaged, does not depend on the depths
      and has rank 2: the points stay around ``g*`` however wrong ``chi_hat`` is, their
      drift corrected by feedback instead of leaking);
    - the translational acceleration of the camera ``J_C,v q_ddot = a_v - J_C_dot,v
      q_dot``, a circle in the camera's image plane at the speed ``V``
      (``switching.explore_speed_mps`` times the visibility weight ``vis`` of
      :func:`visibility_weight`) turning at
      ``omega_e = switching.explore_turn_rate`` (rad/s)::

          a_xy = -k_s (|v_xy| - V) v_xy / |v_xy| + omega_e (-v_y, v_x),   a_z = -k_s v_z

      (``k_s = active.speed_gain``): ``d|v_xy|/dt = -k_s (|v_xy| - V)``, the direction turns
      at ``omega_e``, the camera keeps its distance, and the excursion is bounded by the
      circle's radius ``V / omega_e``. ``sigma^2 = sum_i |x_i v_z - v_x|^2 + |y_i v_z -
      v_y|^2 = N V^2`` on it ([P] Sec. IV, ``v_z = 0``): the observer error contracts at
      ``alpha V^2`` e-folds per second (:func:`excitation_rate`), independently of the
      direction; from rest (``|v_xy| <= sqrt(eps_norm)``) the push ``k_s V`` along ``x``;
    - the remaining freedom (for n = 6 one rotation, about the optical axis mostly) given to
      the caller's secondary command ``rn``, ``(I - T^+ T) rn`` (the controller passes the
      classical law (9) with the joint-limit avoidance). ``T``'s null space is also the
      null space of the true task: its translational rows are exact kinematics and its
      centroid rows' rotational block does not depend on the depths, so ``rn`` never moves
      the true centroid.

    The two tasks stack into the 5 x n ``T = [J_g; J_C,v]`` (rank 5 wherever ``J_C`` has
    full rank), solved at minimum norm through the Cholesky factor of ``T T^T``
    (:func:`_min_norm_chol_into`; the pseudo-inverse of :func:`pinv_solve_ws` where ``T``
    loses rank). ``M`` (6 x 6) is scratch for the factor; ``T`` (5 x n),
    ``b`` (5), ``QA`` (at least 5 x n), ``qb``, ``qv`` (at least 5), ``Rinv``, ``V`` (n x n),
    ``tmp`` (n) are scratch; ``e``, ``ed``, ``J``, ``Jd`` as in
    :func:`controller_core`.
    """
    m, n = J.shape
    N = m // 2
    gx = 0.0
    gy = 0.0
    gdx = 0.0
    gdy = 0.0
    hx = 0.0
    hy = 0.0
    for i in range(N):
        gx += e[2 * i]
        gy += e[2 * i + 1]
        gdx += ed[2 * i]
        gdy += ed[2 * i + 1]
        for j in range(n):
            hx += Jd[2 * i, j] * qd[j]
            hy += Jd[2 * i + 1, j] * qd[j]
    kp = g[G_CBW] * g[G_CBW]
    kv = 2.0 * g[G_CBW]
    b[0] = (-kv * gdx - kp * gx - hx) / N
    b[1] = (-kv * gdy - kp * gy - hy) / N
    # T after b: T may share memory with Jd (the caller's scratch)
    for j in range(n):
        a0 = 0.0
        a1 = 0.0
        for i in range(N):
            a0 += J[2 * i, j]
            a1 += J[2 * i + 1, j]
        T[0, j] = a0 / N
        T[1, j] = a1 / N
        T[2, j] = JC[0, j]
        T[3, j] = JC[1, j]
        T[4, j] = JC[2, j]
    vx = u[0]
    vy = u[1]
    vset = g[G_ESPEED] * vis
    ks = g[G_SPEEDK]
    sv = math.sqrt(vx * vx + vy * vy)
    if sv > math.sqrt(g[G_EPSNORM]):
        rad = -ks * (sv - vset) / sv
        ax = rad * vx - g[G_TURN] * vy
        ay = rad * vy + g[G_TURN] * vx
    else:
        ax = ks * vset
        ay = 0.0
    b[2] = ax
    b[3] = ay
    b[4] = -ks * u[2]
    for i in range(3):
        acc = 0.0
        for j in range(n):
            acc += JCd[i, j] * qd[j]
        b[2 + i] -= acc
    # T^+ = T^T (T T^T)^-1 by a Cholesky factor of the 5 x 5 T T^T (T has full row rank
    # wherever J_C has: then this is the pseudo-inverse exactly, 20x cheaper than the SVD);
    # the pseudo-inverse of pinv_solve_ws where the factor is not certified
    if _min_norm_chol_into(T, b, g[G_RCOND], M, out):
        for i in range(5):
            acc = 0.0
            for j in range(n):
                acc += T[i, j] * rn[j]
            b[i] = acc
        _min_norm_chol_into(T, b, -1.0, M, tmp)  # M already factored
        for j in range(n):
            out[j] += rn[j] - tmp[j]
    else:
        pinv_solve_ws(T, b, g[G_RCOND], QA, qb, qv, Rinv, V, out)
        add_null_space_into(T, rn, g[G_RCOND], QA, b, qb, qv, Rinv, V, tmp, out)


@_jit_inline
def _min_norm_chol_into(T, b, rcond, M, x):
    """``x = T^T (T T^T)^-1 b`` (the minimum-norm solution of ``T x = b``, T m x n with
    m <= 5) through the Cholesky factor of ``T T^T`` kept in ``M`` (at least (m + 1) x m:
    the factor, then the intermediate vector in row m). ``rcond < 0``: ``M`` already holds
    the factor. Returns False (``x`` untouched) when a pivot falls below ``rcond^2`` times
    the largest diagonal entry: ``T`` is then (nearly) rank deficient and the caller uses
    the pseudo-inverse instead."""
    m, n = T.shape
    if rcond >= 0.0:
        dmax = 0.0
        for i in range(m):
            for k in range(i + 1):
                acc = 0.0
                for j in range(n):
                    acc += T[i, j] * T[k, j]
                M[i, k] = acc
            if M[i, i] > dmax:
                dmax = M[i, i]
        tol = rcond * rcond * dmax
        if not dmax > 0.0:
            return False
        for k in range(m):
            d = M[k, k]
            for p in range(k):
                d -= M[k, p] * M[k, p]
            if not d > tol:
                return False
            d = math.sqrt(d)
            M[k, k] = d
            for i in range(k + 1, m):
                acc = M[i, k]
                for p in range(k):
                    acc -= M[i, p] * M[k, p]
                M[i, k] = acc / d
    y = M[m]
    for i in range(m):  # L y = b
        acc = b[i]
        for p in range(i):
            acc -= M[i, p] * y[p]
        y[i] = acc / M[i, i]
    for i in range(m - 1, -1, -1):  # L^T y = y
        acc = y[i]
        for p in range(i + 1, m):
            acc -= M[p, i] * y[p]
        y[i] = acc / M[i, i]
    for j in range(n):
        acc = 0.0
        for i in range(m):
            acc += T[i, j] * y[i]
        x[j] = acc
    return True


@_jit_inline
def sigma2_of(s, u):
    """``sigma^2 = sum_i Omega_i Omega_i^T`` ([P] Sec. IV) for the twist ``u``."""
    sig2 = 0.0
    for i in range(s.shape[0]):
        omx, omy = omega_pt(s[i, 0], s[i, 1], u[0], u[1], u[2])
        sig2 += omx * omx + omy * omy
    return sig2


@_jit_inline
def r_align_into(J, delta, k_d2, out):
    """[P] Eq. (15): ``r = -k_d2 J^T P_e J q_dot = -k_d2 J^T delta`` into ``out`` (n)."""
    m, n = J.shape
    for j in range(n):
        acc = 0.0
        for i in range(m):
            acc += J[i, j] * delta[i]
        out[j] = -k_d2 * acc


@_jit_inline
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


# ----------------------------------------------------------------------------- controller
@_jit_inline
def controller_core(s, chi, qd, s_star, phase_in, strategy, skip2, g, JC, JCd, is_free, ws,
                    qdd, diag, q, jl, lims, excite):
    """The controller of [P] Sec. III-C on ``(s, chi_hat, q_dot)`` given ``J_C``, ``J_C_dot``.

    Phase transition (three-phase strategy only), then law (9) in phase 3, or law (10) with
    ``r`` of (16) (or of (11) alone with ``skip2``, Fig. 5's magenta case) in phases 1-2.
    With ``n > m`` (a redundant robot) (9) also damps the self-motion through its null
    space, ``(I - J^+ J)(-k_d1 q_dot)`` (the paper's n <= m makes this term vanish).

    With ``gains.mu_guard > 0`` (2 by default; 0: the paper's strategy as printed), in phases 1-2
    the guard of :func:`norm_singularity` hands (10) over to (9) as (10)
    approaches ``Ker J^T``: ``q_ddot = (1 - h) q_ddot_(10) + h q_ddot_(9)``, and phase 3
    from the tick where ``h = 1`` (a departure from the paper, which only switches at
    ``nu_T`` / ``delta_T``; ``h = 0``, the paper's law exactly, wherever ``mu <= mu_guard``).

    ``r`` of (11) comes from the chosen active strategy (``g[G_ASTRAT]``,
    :func:`active_r_into`). With the estimation-aware switch (``g[G_EAW]``, not in the
    paper), ``excite`` (the accumulated excitation, :func:`excitation_rate`) holds phase 1
    while the gathering weight ``w`` of :func:`gather_weight` is positive; from phase 1 with
    ``w = 1`` and ``nu <= switching.explore_nu`` the controller enters the gathering phase
    ``PHASE_GATHER = 0``: the command is the gathering law's (:func:`gather_law_into`, its
    secondary command (9) with the joint-limit avoidance), blended with (10) as ``q_ddot =
    w q_gather + (1 - w) q_ddot_(10)`` while ``w`` fades, and phase 1 again (the paper's
    switching) once ``w = 0``; the guard of (10) does not latch phase 3 in phase 0
    (``lambda`` reported as ``max(lambda, w)``). Switch off: ``w = 0``, ``excite`` unused.

    In phases 1-2, ``r`` also receives the joint-limit avoidance of
    :func:`joint_limit_term_into` (configuration ``q``, ``jl = (k_jl, rho, rho1)``, limits
    ``lims = (a_max, q_min, q_max)``, 3 x n; ``k_jl = 0``: none).

    Writes ``q_ddot`` into ``qdd`` and ``(nu, nu_dot, delta^T delta, sigma^2, lambda, phase,
    rho, mu, h)`` (then the avoidance's largest weight, ``excite`` and ``w`` at ``D_JLW``,
    ``D_EXCITE``, ``D_GATHER``) into ``diag`` (``rho = mu = h = 0`` where the guard is not
    evaluated: phase 3, the classical strategy, the guard disabled); returns the phase.
    ``ws`` is :func:`carve_controller`'s tuple.
    """
    n = qd.shape[0]
    L, Ld, J, Jd, QA, Vm, chid, u, Vn, P, Rinv, V, _T66 = ws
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
    task_kinematics_into(s, chi, qd, s_star, JC, JCd, is_free, L, Ld, J, Jd, e, ed, chid, u)
    ee, eed = error_products(e, ed)
    nu = math.sqrt(ee)
    nu_dot = eed / nu if nu > g[G_EPSNU] else 0.0
    dsq = alignment_into(e, ed, ee, eed, delta)
    ph = phase_in
    w = gather_weight(excite, g) if strategy == STRAT_THREE_PHASE else 0.0
    if strategy == STRAT_THREE_PHASE:
        if ph == PHASE_GATHER:
            if not w > 0.0:
                ph = PHASE_NORM_ACTIVE  # the fade is over: the paper's strategy resumes
        elif ph == PHASE_NORM_ACTIVE and w >= 1.0 and nu <= g[G_EANU]:
            ph = PHASE_GATHER  # near the goal, not yet excited: gather first
        if not (w > 0.0 and ph <= PHASE_NORM_ACTIVE):
            ph = next_phase(ph, nu, dsq, g, skip2)
    lam = switching_lambda(nu, g)
    rho = 0.0
    mu = 0.0
    h = 0.0
    jlw = 0.0
    wx = 0.0
    if ph == PHASE_CLASSICAL:
        classical_command_into(J, Jd, e, ed, qd, g, QA, rhs, qb, qv, Rinv, V, r, tmp, qdd)
        sig2 = sigma2_of(s, u)
    else:
        wx = w if ph == PHASE_GATHER else 0.0
        sig2 = 0.0
        have_qe = False  # (9)'s command already in A (the guard's), reused by phase 0
        if wx < 1.0:
            sig2 = active_r_into(s, u, ed, JC, JCd, qd, g, ws, r)  # r of (11)
            if skip2:
                lam_eff = 1.0
            else:
                lam_eff = lam
                r_align_into(J, delta, g[G_KD2], tmp)
                for j in range(n):
                    r[j] = lam * r[j] + (1.0 - lam) * tmp[j]  # r of (16)
            jlw = joint_limit_term_into(q, qd, jl, lims, r)  # + joint-limit avoidance
            nu_dot_n = norm_jacobian_into(e, ed, J, Jd, qd, nu, g, Jnu, Jnud, eJ)
            norm_law_into(Jnu, Jnud, qd, nu, nu_dot_n, r, g, P, qdd)
            lam = lam_eff
            if g[G_MUG] > 0.0:
                # the guard of (10) near its singularity (norm_singularity): qe = (9) into A
                classical_command_into(J, Jd, e, ed, qd, g, QA, rhs, qb, qv, Rinv, V, r, tmp,
                                       A)
                have_qe = True
                rho, mu, h = norm_singularity(Jnu, J,
                                              norm_task_rhs(Jnud, qd, nu, nu_dot_n, g), A, g)
                if h >= 1.0:
                    for j in range(n):
                        qdd[j] = A[j]
                    latch = g[G_MULATCH] if g[G_MULATCH] > 0.0 else g[G_MUG] + g[G_MUGW]
                    if mu >= latch and ph != PHASE_GATHER:
                        ph = PHASE_CLASSICAL  # the hand-over is complete: (9) until the end
                elif h > 0.0:
                    for j in range(n):
                        qdd[j] = (1.0 - h) * qdd[j] + h * A[j]
        if wx > 0.0:
            # the estimation-aware switch's gathering phase (gather_law_into), faded out by
            # the weight wx = w; its secondary command: (9) (+ joint-limit avoidance)
            if wx >= 1.0:
                sig2 = sigma2_of(s, u)
            if have_qe:
                for j in range(n):
                    Jnu[j] = A[j]
            else:
                classical_command_into(J, Jd, e, ed, qd, g, QA, rhs, qb, qv, Rinv, V, r, tmp,
                                       Jnu)
            jlw = joint_limit_term_into(q, qd, jl, lims, Jnu)
            gather_law_into(s, e, ed, qd, J, Jd, JC, JCd, u, g, visibility_weight(s, g),
                            Jd[:5], rhs[:5], QA[:5], qb[:5], qv[:5], Rinv, V, Jnu, tmp, A, _T66)
            if wx >= 1.0:
                for j in range(n):
                    qdd[j] = A[j]
            else:
                for j in range(n):
                    qdd[j] = (1.0 - wx) * qdd[j] + wx * A[j]
            if wx > lam:
                lam = wx
    diag[D_NU] = nu
    diag[D_NU_DOT] = nu_dot
    diag[D_DELTA_SQ] = dsq
    diag[D_SIGMA2] = sig2
    diag[D_LAM] = lam
    diag[D_PHASE] = ph
    diag[D_RHO] = rho
    diag[D_MU] = mu
    diag[D_HANDOVER] = h
    diag[D_JLW] = jlw
    diag[D_EXCITE] = excite
    diag[D_GATHER] = w
    return ph


@_jit
def controller_eval(s, chi, qd, s_star, phase_in, strategy, skip2, g, JC, JCd, is_free, q, jl,
                    lims, excite=0.0):
    """Allocating form of :func:`controller_core`: ``(q_ddot, phase, diag)`` (``excite``:
    the accumulated excitation of the estimation-aware switch; unused when it is off)."""
    n = qd.shape[0]
    wk = np.empty(controller_workspace_size(s.shape[0], n))
    ws = carve_controller(wk, s.shape[0], n)
    qdd = np.empty(n)
    diag = np.empty(D_SIZE)
    ph = controller_core(s, chi, qd, s_star, phase_in, strategy, skip2, g, JC, JCd, is_free,
                         ws, qdd, diag, q, jl, lims, excite)
    diag[D_VSCALE] = 1.0  # the controller alone does not integrate a command
    diag[D_ASCALE] = 1.0  # nor limit its acceleration
    return qdd, ph, diag


# ----------------------------------------------------------------------------- the loop
@_jit
def loop_state_size(n_points, n_dof):
    """Floats of the loop state ``xs`` (see :func:`carve_state`)."""
    return 5 * n_points + 2 * n_dof + 6 + 4


@_jit
def carve_state(xs, n_points, n_dof):
    """Evolving state of :class:`vsasfm.loop.ServoLoop`, views of ``xs``: ``s_hat`` (N, 2),
    ``chi_hat`` (N,), ``s_bar`` (N, 2) the feature predictor, ``q_dot_cmd`` (n,),
    ``q_ddot_prev`` (n,), ``u_prev`` (6,) the camera twist of the previous tick, and
    ``sc = (t_prev, phase, started, excitation)`` (``excitation``: the accumulated
    e-folds of the observer error, :func:`excitation_rate`)."""
    N = n_points
    n = n_dof
    o = 0
    s_hat = xs[o:o + 2 * N].reshape((N, 2))
    o += 2 * N
    chi_hat = xs[o:o + N]
    o += N
    s_bar = xs[o:o + 2 * N].reshape((N, 2))
    o += 2 * N
    qd_cmd = xs[o:o + n]
    o += n
    qdd_prev = xs[o:o + n]
    o += n
    u_prev = xs[o:o + 6]
    o += 6
    sc = xs[o:o + 4]
    return s_hat, chi_hat, s_bar, qd_cmd, qdd_prev, u_prev, sc


@_jit
def loop_workspace_size(n_points, n_dof):
    N = n_points
    n = n_dof
    return controller_workspace_size(N, n) + 5 * N + 2 * n + 6 + 12 * n + n + 16 + D_SIZE


@_jit
def carve_loop(wk, n_points, n_dof):
    """``(controller workspace, new-state temporaries, q_dot_law, u_now, J_C, J_C_dot,
    q_ddot, 4x4 scratch, diag)``: the loop's temporaries, views of ``wk``."""
    N = n_points
    n = n_dof
    o = controller_workspace_size(N, n)
    cws = carve_controller(wk[:o], N, n)
    s_hat1 = wk[o:o + 2 * N].reshape((N, 2))
    o += 2 * N
    chi_hat1 = wk[o:o + N]
    o += N
    s_bar1 = wk[o:o + 2 * N].reshape((N, 2))
    o += 2 * N
    qd_cmd1 = wk[o:o + n]
    o += n
    qd_law = wk[o:o + n]
    o += n
    u_now = wk[o:o + 6]
    o += 6
    JC = wk[o:o + 6 * n].reshape((6, n))
    o += 6 * n
    JCd = wk[o:o + 6 * n].reshape((6, n))
    o += 6 * n
    qdd = wk[o:o + n]
    o += n
    M44 = wk[o:o + 16].reshape((4, 4))
    o += 16
    diag = wk[o:o + D_SIZE]
    return cws, s_hat1, chi_hat1, s_bar1, qd_cmd1, qd_law, u_now, JC, JCd, qdd, M44, diag


@_jit
def cst_n_dof(cst, n_points):
    """The number of joint velocities ``n`` of the loop constants ``cst``."""
    return (cst.shape[0] - C_VAR - 4 * n_points) // 4


@_jit
def limit_views(cst, n_points):
    """``(amax, q_lo, q_hi, jl, lims)`` of the loop constants: the joint acceleration
    limits, the joint position limits (n each), ``jl = (k_jl, rho, rho1)`` of the avoidance
    and ``lims``, the three limit vectors as one 3 x n view."""
    n = cst_n_dof(cst, n_points)
    o = C_VAR + 4 * n_points + n
    return (cst[o:o + n], cst[o + n:o + 2 * n], cst[o + 2 * n:o + 3 * n],
            cst[C_JLK:C_JLRHO1 + 1], cst[o:o + 3 * n].reshape((3, n)))


@_jit
def cst_views(cst, n_points):
    """``(g, op, rp, s_star (N, 2), chi_star (N,), chi_hat0 (N,), vmax)`` of the loop
    constants (``vmax``: the joint velocity limits; the other limits: :func:`limit_views`)."""
    N = n_points
    n = cst_n_dof(cst, N)
    g = cst[C_G:C_G + G_SIZE]
    op = cst[C_O:C_O + O_SIZE]
    rp = cst[C_R:C_R + R_SIZE]
    o = C_VAR
    s_star = cst[o:o + 2 * N].reshape((N, 2))
    o += 2 * N
    chi_star = cst[o:o + N]
    o += N
    chi_hat0 = cst[o:o + N]
    o += N
    vmax = cst[o:o + n]
    return g, op, rp, s_star, chi_star, chi_hat0, vmax


@_jit_inline
def velocity_scale(qd, vmax):
    """The factor that brings the joint velocity ``qd`` inside ``|qd_j| <= vmax_j`` by a
    uniform scaling (the direction is kept, ViSP's ``vpRobot::saturateVelocities``):
    ``1 / max_j (|qd_j| / vmax_j)`` when that maximum exceeds 1, else 1."""
    r = 0.0
    for j in range(qd.shape[0]):
        a = abs(qd[j]) / vmax[j]
        if a > r:
            r = a
    return 1.0 / r if r > 1.0 else 1.0


@_jit_inline
def scale_into_limits(x, lim):
    """Scale ``x`` in place uniformly into ``|x_j| <= lim_j`` (:func:`velocity_scale`: the
    direction kept); returns the factor (1: inside). The velocity command and the
    acceleration of the loop both go through it."""
    k = velocity_scale(x, lim)
    if k < 1.0:
        for j in range(x.shape[0]):
            x[j] = x[j] * k
    return k


@_jit_inline
def qp_bounds_into(q, v, q_lo, q_hi, vmax, amax, margin, dt, t_cmd, lo, up):
    """The box ``lo <= q_ddot <= up`` of the QP of ``control.limits = "qp"``
    (:mod:`vsasfm.control.qp`, where the bounds are derived) at the configuration ``q`` and
    the velocity command ``v``: acceleration ``|a| <= amax``, velocity ``|v + dt a| <=
    vmax``, braking ``v + dt a <= sqrt(amax d_hi)``, ``>= -sqrt(amax d_lo)`` (``d``: the
    distance to the limits moved inwards by ``margin`` x the range; without an acceleration
    limit, ``d / t_cmd``). Infinite limits give ``-+QP_BIG``. An empty box (the state past
    a braking curve) becomes the acceleration limit that brakes."""
    for j in range(v.shape[0]):
        am = amax[j]
        la = -am if math.isfinite(am) else -QP_BIG
        ua = -la
        vm = vmax[j]
        lv = (-vm - v[j]) / dt if math.isfinite(vm) else -QP_BIG
        uv = (vm - v[j]) / dt if math.isfinite(vm) else QP_BIG
        a0 = q_lo[j]
        b0 = q_hi[j]
        if math.isfinite(a0) and math.isfinite(b0):
            w = b0 - a0
            d_hi = b0 - margin * w - q[j]
            d_lo = q[j] - (a0 + margin * w)
            d_hi = d_hi if d_hi > 0.0 else 0.0
            d_lo = d_lo if d_lo > 0.0 else 0.0
            if math.isfinite(am):
                cap_hi = math.sqrt(am * d_hi)
                cap_lo = math.sqrt(am * d_lo)
            else:
                cap_hi = d_hi / t_cmd
                cap_lo = d_lo / t_cmd
            upp = (cap_hi - v[j]) / dt
            lpp = (-cap_lo - v[j]) / dt
        else:
            upp = QP_BIG
            lpp = -QP_BIG
        uu = uv if uv < upp else upp
        ll = lv if lv > lpp else lpp
        hi_ = uu if uu < ua else ua
        lo_ = ll if ll > la else la
        if lo_ > hi_:  # past a braking curve: brake at the acceleration limit
            if uu < la:
                lo_ = la
                hi_ = la
            else:
                lo_ = ua
                hi_ = ua
        lo[j] = lo_
        up[j] = hi_


#: the bound standing for "none" in :func:`qp_bounds_into` (ProxQP takes finite bounds)
QP_BIG = 1e9


@_jit
def qp_bounds(q, v, q_lo, q_hi, vmax, amax, margin, dt, t_cmd, lo, up):
    """:func:`qp_bounds_into` for Python callers (:class:`vsasfm.control.qp.LimitQP`)."""
    qp_bounds_into(q, v, q_lo, q_hi, vmax, amax, margin, dt, t_cmd, lo, up)


@_jit_inline
def inside_box(a, lo, up):
    """Whether ``lo <= a <= up`` for every component."""
    for j in range(a.shape[0]):
        if not (a[j] >= lo[j] and a[j] <= up[j]):
            return False
    return True


@_jit
def loop_reset_core(t, sm, q, qd0, JC, cst, xs):
    """:meth:`ServoLoop.reset`: ``s_hat = s_bar = s(0)`` (so ``xi(0) = 0``),
    ``chi_hat = chi_hat0``, the initial phase, ``q_dot_cmd = q_dot(0)``, ``u = J_C q_dot(0)``.
    """
    N = sm.shape[0]
    n = qd0.shape[0]
    s_hat, chi_hat, s_bar, qd_cmd, qdd_prev, u_prev, sc = carve_state(xs, N, n)
    _g, _op, _rp, _ss, _cs, chi_hat0, _vm = cst_views(cst, N)
    for i in range(N):
        s_hat[i, 0] = sm[i, 0]
        s_hat[i, 1] = sm[i, 1]
        s_bar[i, 0] = sm[i, 0]
        s_bar[i, 1] = sm[i, 1]
        chi_hat[i] = chi_hat0[i]
    for j in range(n):
        qd_cmd[j] = qd0[j]
        qdd_prev[j] = 0.0
    for i in range(6):
        acc = 0.0
        for j in range(n):
            acc += JC[i, j] * qd0[j]
        u_prev[i] = acc
    sc[0] = t
    sc[1] = PHASE_CLASSICAL if cst[C_STRATEGY] == STRAT_CLASSICAL else PHASE_NORM_ACTIVE
    sc[2] = 1.0
    sc[3] = 0.0


@_jit_inline
def integrate_command_into(dt, qd_cmd, qdd_prev, cst, vmax, out):
    """The velocity command at ``t_prev + dt``: ``q_dot_cmd + dt q_ddot_prev`` (explicit
    Euler of the acceleration of (9)/(10)), scaled uniformly into the robot's joint velocity
    limits when it has them (:func:`velocity_scale`, applied to the integrator state itself:
    no wind-up); returns the scale (1: not limited)."""
    n = qd_cmd.shape[0]
    for j in range(n):
        out[j] = qd_cmd[j] + dt * qdd_prev[j] if dt > 0.0 else qd_cmd[j]
    return scale_into_limits(out, vmax) if cst[C_VLIM] != 0.0 else 1.0


@_jit
def law_velocity_into(t, qd_meas, cst, xs, out):
    """The joint velocity the law is evaluated on at time ``t``: the integrated command
    (:func:`integrate_command_into`, ``velocity_feedback = "commanded"``) or the measured
    ``q_dot``. ``J_C_dot`` is evaluated along it."""
    n = qd_meas.shape[0]
    N = (xs.shape[0] - 2 * n - 10) // 5
    _sh, _ch, _sb, qd_cmd, qdd_prev, _up, sc = carve_state(xs, N, n)
    if cst[C_VELFB] == VELFB_MEASURED:
        for j in range(n):
            out[j] = qd_meas[j]
    else:
        integrate_command_into(t - sc[0], qd_cmd, qdd_prev, cst, cst_views(cst, N)[6], out)


@_jit_inline
def estimator_propagate_into(dt, s_hat, chi_hat, s_bar, u, op, h_mode, integ, s_hat1, chi_hat1,
                             s_bar1):
    """The depth estimator between two instants ``dt`` apart, the twist ``u`` held: the
    observer (2) on the predicted features ``s_bar``, then the predictor
    ``s_bar1 = s_bar + dt L_s(s_bar, chi_hat1) u`` (see :mod:`vsasfm.loop` for why).
    In-place use (outputs aliasing inputs) is allowed."""
    observer_step_into(s_hat, chi_hat, s_bar, u, dt, op, h_mode, integ, s_hat1, chi_hat1)
    predict_features_into(s_bar, chi_hat1, u, dt, s_bar1)


@_jit_inline
def measurement_into(sm, delay, chi_hat, u, s_bar):
    """A measurement ``sm`` captured ``delay`` s ago resets the predictor: ``s_bar = sm``,
    first moved forward over its age with ``L_s(sm, chi_hat) u`` when ``delay > 0``."""
    if delay > 0.0:
        predict_features_into(sm, chi_hat, u, delay, s_bar)
    else:
        for i in range(sm.shape[0]):
            s_bar[i, 0] = sm[i, 0]
            s_bar[i, 1] = sm[i, 1]


@_jit_inline
def loop_tick_core(t, have, sm, delay, q, qd_meas, chi_true, given, cst, cv, st, lw):
    """One tick of :class:`vsasfm.loop.ServoLoop` ([P] Sec. III-IV); returns a ``LS_*`` code.

    1. observer (2) and feature predictor from the previous tick to ``t`` with the previous
       twist; explicit Euler of the velocity command ``q_dot_cmd += dt q_ddot_prev``;
    2. a measurement ``sm`` (``have``) resets the predictor; one captured ``delay`` s ago is
       first moved forward over its age with ``L_s(s, chi_hat) u`` (latency compensation);
    3. the controller on ``(s_bar, chi, q_dot_law)``: ``chi`` from the observer, the true
       ``chi_true`` or ``chi*`` (``cst[C_DEPTH]``), with the joint-limit avoidance on ``q``;
    4. the joint acceleration limits (``cst[C_ALIM]``): ``q_ddot`` scaled uniformly into
       them (:func:`velocity_scale`), the scale in ``diag[D_ASCALE]``.

    ``J_C(q)`` and ``J_C_dot(q, q_dot_law)`` are computed from the packed robot, or, with
    ``given``, read from the loop workspace where the caller wrote them (kinematics from
    another library or a Python robot). The new state is built in temporaries and committed
    only when the tick is accepted (code ``LS_OK``), so a rejected tick changes nothing.
    ``cv``, ``st``, ``lw``: the views of :func:`cst_views`, :func:`carve_state` and
    :func:`carve_loop`, carved once by the caller.
    """
    N = sm.shape[0]
    n = qd_meas.shape[0]
    g, op, rp, s_star, chi_star, _c0, vmax = cv
    s_hat, chi_hat, s_bar, qd_cmd, qdd_prev, u_prev, sc = st
    cws, s_hat1, chi_hat1, s_bar1, qd_cmd1, qd_law, u_now, JC, JCd, qdd, _M44, diag = lw
    for j in range(n):
        if not math.isfinite(qd_meas[j]):
            return LS_NONFINITE_QDOT
    for j in range(q.shape[0]):
        if not math.isfinite(q[j]):
            return LS_NONFINITE_Q
    dt = t - sc[0]
    if not (dt >= 0.0 and math.isfinite(t)):
        return LS_BAD_TIME
    for i in range(N):
        s_hat1[i, 0] = s_hat[i, 0]
        s_hat1[i, 1] = s_hat[i, 1]
        chi_hat1[i] = chi_hat[i]
        s_bar1[i, 0] = s_bar[i, 0]
        s_bar1[i, 1] = s_bar[i, 1]
    if dt > 0.0:
        estimator_propagate_into(dt, s_hat, chi_hat, s_bar, u_prev, op, int(cst[C_HMODE]),
                                 int(cst[C_INTEG]), s_hat1, chi_hat1, s_bar1)
    vscale = integrate_command_into(dt, qd_cmd, qdd_prev, cst, vmax, qd_cmd1)
    if not given:
        camera_jacobian_into(q, rp, cws[12], JC)
    for i in range(6):
        acc = 0.0
        for j in range(n):
            acc += JC[i, j] * qd_meas[j]
        u_now[i] = acc
    if have:
        measurement_into(sm, delay, chi_hat1, u_now, s_bar1)
    depth = int(cst[C_DEPTH])
    if depth == DEPTH_OBSERVER:
        chi_ctrl = chi_hat1
    elif depth == DEPTH_TRUE:
        chi_ctrl = chi_true
    else:
        chi_ctrl = chi_star
    for j in range(n):
        qd_law[j] = qd_cmd1[j] if cst[C_VELFB] == VELFB_COMMANDED else qd_meas[j]
    for i in range(N):
        if not (math.isfinite(s_bar1[i, 0]) and math.isfinite(s_bar1[i, 1])):
            return LS_NONFINITE_S
    for i in range(N):
        if not math.isfinite(chi_ctrl[i]):
            return LS_NONFINITE_CHI
        if not chi_ctrl[i] > 0.0:
            return LS_NONPOSITIVE_CHI
    for j in range(n):
        if not math.isfinite(qd_law[j]):
            return LS_NONFINITE_QDOT
    if not given:
        camera_jacobian_dot_into(q, qd_law, rp, cws[12], JCd)
    amax, _ql, _qh, jl, lims = limit_views(cst, N)
    excite = sc[3]
    if dt > 0.0:  # the excitation the observer received since the previous tick
        excite += dt * excitation_clock(excitation_rate(s_bar, u_prev, op[O_ALPHA]), excite, g)
    ph = controller_core(s_bar1, chi_ctrl, qd_law, s_star, int(sc[1]), int(cst[C_STRATEGY]),
                         cst[C_SKIP2] != 0.0, g, JC, JCd, rp[R_KIND] == ROBOT_FREE, cws, qdd,
                         diag, q, jl, lims, excite)
    for j in range(n):
        if not math.isfinite(qdd[j]):
            return LS_NONFINITE_QDD
    diag[D_VSCALE] = vscale
    # the joint acceleration limits: the same uniform scaling as the velocity's (the
    # direction of q_ddot kept), on the acceleration that the next tick integrates
    ascale = scale_into_limits(qdd, amax) if cst[C_ALIM] != 0.0 else 1.0
    diag[D_ASCALE] = ascale
    # commit
    for i in range(N):
        s_hat[i, 0] = s_hat1[i, 0]
        s_hat[i, 1] = s_hat1[i, 1]
        chi_hat[i] = chi_hat1[i]
        s_bar[i, 0] = s_bar1[i, 0]
        s_bar[i, 1] = s_bar1[i, 1]
    for j in range(n):
        qd_cmd[j] = qd_cmd1[j]
        qdd_prev[j] = qdd[j]
    for i in range(6):
        u_prev[i] = u_now[i]
    sc[0] = t
    sc[1] = ph
    sc[3] = excite
    return LS_OK


#: output vector of :func:`loop_tick`: q_ddot (n), q_dot_cmd (n), chi_hat (N), s_bar (2N),
#: diag (D_SIZE)
@_jit
def loop_output_size(n_points, n_dof):
    return 2 * n_dof + 3 * n_points + D_SIZE


@_jit
def loop_tick(t, have, sm, delay, q, qd_meas, chi_true, given, cst, xs, wk, out):
    """:func:`loop_tick_core` on flat arrays, for :meth:`ServoLoop.tick`; on ``LS_OK`` the
    output vector ``out`` receives ``q_ddot, q_dot_cmd, chi_hat, s_bar, diag``."""
    N = sm.shape[0]
    n = qd_meas.shape[0]
    lw = carve_loop(wk, N, n)
    code = loop_tick_core(t, have, sm, delay, q, qd_meas, chi_true, given, cst,
                          cst_views(cst, N), carve_state(xs, N, n), lw)
    if code != LS_OK:
        return code
    _cws, _sh1, chi_hat1, s_bar1, qd_cmd1, _ql, _un, _jc, _jcd, qdd, _m, diag = lw
    for j in range(n):
        out[j] = qdd[j]
        out[n + j] = qd_cmd1[j]
    o = 2 * n
    for i in range(N):
        out[o + i] = chi_hat1[i]
        out[o + N + 2 * i] = s_bar1[i, 0]
        out[o + N + 2 * i + 1] = s_bar1[i, 1]
    o += 3 * N
    for k in range(D_SIZE):
        out[o + k] = diag[k]
    return code


@_jit
def given_kinematics_views(wk, n_points, n_dof):
    """``(J_C, J_C_dot)`` slots of the loop workspace, where a caller writes given kinematics."""
    lw = carve_loop(wk, n_points, n_dof)
    return lw[7], lw[8]


@_jit
def estimator_step(t, have, sm, delay, u, op, h_mode, integ, predict, xs):
    """One update of the standalone depth estimator (:class:`vsasfm.estimation.DepthEstimator`):
    :func:`estimator_propagate_into` from the previous call with the previous twist, then the
    measurement, exactly as :func:`loop_tick_core` does; ``u`` is the camera twist from ``t``
    on. Without ``predict`` the features are held between frames (the observer alone).
    ``xs``: the loop state of :func:`carve_state` with no joints (``n = 0``).
    Returns ``LS_OK``, or ``LS_BAD_TIME`` / ``LS_NONFINITE_S`` (state unchanged)."""
    N = sm.shape[0]
    s_hat, chi_hat, s_bar, _qc, _qp, u_prev, sc = carve_state(xs, N, 0)
    dt = t - sc[0]
    if not (dt >= 0.0 and math.isfinite(t)):
        return LS_BAD_TIME
    for i in range(6):
        if not math.isfinite(u[i]):
            return LS_NONFINITE_QDOT
    if have:
        for i in range(N):
            if not (math.isfinite(sm[i, 0]) and math.isfinite(sm[i, 1])):
                return LS_NONFINITE_S
    if dt > 0.0:
        if predict:
            estimator_propagate_into(dt, s_hat, chi_hat, s_bar, u_prev, op, h_mode, integ,
                                     s_hat, chi_hat, s_bar)
        else:
            observer_step_into(s_hat, chi_hat, s_bar, u_prev, dt, op, h_mode, integ, s_hat,
                               chi_hat)
    if have:
        measurement_into(sm, delay, chi_hat, u, s_bar)
    for i in range(6):
        u_prev[i] = u[i]
    sc[0] = t
    return LS_OK


# ----------------------------------------------------------------------------- simulation
@_jit_inline
def trace_row_into(row, t, s, s_star, chi, chi_hat, diag, wMc, q, qd, last_meas):
    """One row of the trace (the columns of ``vsasfm.sim.types.trace_columns``), written by
    both engines; returns ``nu = |s - s*|`` of the true features ``s``."""
    N = s.shape[0]
    n = qd.shape[0]
    nq = q.shape[0]
    ee = 0.0
    zz = 0.0
    for i in range(N):
        ex = s[i, 0] - s_star[i, 0]
        ey = s[i, 1] - s_star[i, 1]
        ee += ex * ex + ey * ey
        zi = chi[i] - chi_hat[i]
        zz += zi * zi
    nu = math.sqrt(ee)
    row[0] = t
    row[1] = nu
    row[2] = diag[D_NU]
    row[3] = diag[D_NU_DOT]
    row[4] = math.sqrt(zz)
    row[5] = diag[D_PHASE]
    row[6] = diag[D_LAM]
    row[7] = diag[D_DELTA_SQ]
    row[8] = diag[D_SIGMA2]
    row[9] = wMc[0, 3]
    row[10] = wMc[1, 3]
    row[11] = wMc[2, 3]
    row[12] = wMc[0, 2]
    row[13] = wMc[1, 2]
    row[14] = wMc[2, 2]
    i_q = 15
    i_qd = i_q + n
    i_x = i_qd + n
    i_xm = i_x + 2 * N
    i_chi = i_xm + 2 * N
    i_ch = i_chi + N
    i_g = i_ch + N
    if nq == n:
        for j in range(n):
            row[i_q + j] = q[j]
    else:  # the free camera: its position, then zeros
        for j in range(n):
            row[i_q + j] = q[j] if j < 3 else 0.0
    for j in range(n):
        row[i_qd + j] = qd[j]
    for i in range(N):
        row[i_x + 2 * i] = s[i, 0]
        row[i_x + 2 * i + 1] = s[i, 1]
        row[i_xm + 2 * i] = last_meas[i, 0]
        row[i_xm + 2 * i + 1] = last_meas[i, 1]
        row[i_chi + i] = chi[i]
        row[i_ch + i] = chi_hat[i]
    row[i_g] = diag[D_RHO]
    row[i_g + 1] = diag[D_MU]
    row[i_g + 2] = diag[D_HANDOVER]
    row[i_g + 3] = diag[D_VSCALE]
    row[i_g + 4] = diag[D_ASCALE]
    row[i_g + 5] = diag[D_JLW]
    row[i_g + 6] = diag[D_EXCITE]
    row[i_g + 7] = diag[D_GATHER]
    return nu


@_jit
def trace_row(row, t, s, s_star, chi, chi_hat, diag, wMc, q, qd, last_meas):
    """:func:`trace_row_into` for the stepped engine (a Python-called entry point)."""
    return trace_row_into(row, t, s, s_star, chi, chi_hat, diag, wMc, q, qd, last_meas)


@_jit
def fused_given_views(wk, n_points, n_dof):
    """``(wMc (4x4), J_C, J_C_dot (6 x n))``: where the caller of :func:`run_ticks` with
    ``given`` writes the kinematics of the current tick (views of the workspace)."""
    o = loop_workspace_size(n_points, n_dof)
    lw = carve_loop(wk[:o], n_points, n_dof)
    return wk[o:o + 16].reshape((4, 4)), lw[7], lw[8]


@_jit
def sim_workspace_size(n_points, n_dof, nq):
    N = n_points
    return loop_workspace_size(N, n_dof) + 16 + 3 * N + N + 2 * N + 2 * N + n_dof + nq + \
        2 * n_dof + limit_qp_workspace_size(n_dof)


@_jit_inline
def exact_measurement_into(s, lens_meas, dc, undist, meas):
    """The measurement of the exact features ``s`` (ideal sensing, and the first tick of a
    run with latency): ``s`` itself, or ``s`` through the lens (:func:`lens_measure_into`,
    no noise) when the measurements go through one."""
    if lens_meas != LENS_MEAS_NONE:
        lens_measure_into(s, s, False, dc, undist, meas)
    else:
        for i in range(s.shape[0]):
            meas[i, 0] = s[i, 0]
            meas[i, 1] = s[i, 1]


@_jit
def run_ticks(k0, k1, ic, fc, cst, points_w, cap_ticks, noise, fb, q, qd_app, xs, last_meas,
              st_i, wk, buf, given, q_lo, q_hi):
    """Ticks ``k0 <= k < k1`` of the multi-rate simulation (kinematic plant, ideal or camera
    sensing); the stepped engine (:mod:`vsasfm.sim.engines.stepped`) runs the
    same schedule in Python.

    Per tick: camera pose and exact projections, the behind-camera and out-of-image checks,
    sensing (camera frames at ``cap_ticks``, offsets ``noise`` drawn beforehand, delivered
    ``ic[IC_LAT]`` ticks later), the :class:`vsasfm.loop.ServoLoop` tick
    (:func:`loop_tick_core`), the 100 Hz zero-order hold of the command, the trace row
    ``buf[k]``, the end checks, the plant step and the joint-limit check.

    ``given``: the robot's kinematics are not compiled; the caller runs one tick per call
    and writes the camera pose ``wMc(q)`` and ``J_C(q)``, ``J_C_dot(q, q_dot_law)`` into
    the workspace first (:func:`fused_given_views`). Joint limits: ``q_lo <= q <= q_hi``
    (``-inf``/``inf`` for none); joint-space robots integrate ``q + q_dot dt``.

    The evolving state (``q`` ... ``st_i``) is updated in place, so a run may be split into
    calls. Returns ``(k_end, code)``: ``code == END_NONE`` when ``k1`` was reached, else an
    ``END_*`` code with ``k_end`` the number of valid rows of ``buf``.
    """
    N = points_w.shape[0]
    n = qd_app.shape[0]
    nq = q.shape[0]
    cv = cst_views(cst, N)
    g, op, rp, s_star, chi_star, chi_hat0, _vmax = cv
    is_free = rp[R_KIND] == ROBOT_FREE
    cmd_every = ic[IC_CMD_EVERY]
    hz = ic[IC_HZ]
    n_ticks = ic[IC_NTICKS]
    lat = ic[IC_LAT]
    mode = ic[IC_MODE]
    has_noise = ic[IC_NOISE] != 0
    vstrict = ic[IC_VSTRICT] != 0
    F = cap_ticks.shape[0]
    zmin = fc[FC_ZMIN]
    margin = fc[FC_MARGIN]
    wlim = fc[FC_WLIM]
    hlim = fc[FC_HLIM]
    u0 = fc[FC_U0]
    v0 = fc[FC_V0]
    px = fc[FC_PX]
    py = fc[FC_PY]
    stop_nu = fc[FC_STOPNU]
    dt = fc[FC_DT]
    lens = ic[IC_LENS] != 0
    lens_meas = ic[IC_LENS_MEAS]
    dc = fc[FC_K1:FC_K1 + LENS_SIZE]
    undist = lens_meas == LENS_MEAS_UNDISTORTED
    o = loop_workspace_size(N, n)
    lw = carve_loop(wk[:o], N, n)
    JC = lw[7]
    M44 = lw[10]
    diag = lw[11]
    wMc = wk[o:o + 16].reshape((4, 4))
    o += 16
    P = wk[o:o + 3 * N].reshape((N, 3))
    o += 3 * N
    chi = wk[o:o + N]
    o += N
    s = wk[o:o + 2 * N].reshape((N, 2))
    o += 2 * N
    meas = wk[o:o + 2 * N].reshape((N, 2))
    o += 2 * N
    zeros_n = wk[o:o + n]
    o += n
    q_new = wk[o:o + nq]
    o += nq
    qp_lo = wk[o:o + n]
    qp_up = wk[o + n:o + 2 * n]
    qp_ws = wk[o + 2 * n:o + 2 * n + limit_qp_workspace_size(n)]
    qp_on = ic[IC_QP] != 0
    amax, lim_lo, lim_hi, _jl, _lims = limit_views(cst, N)
    for j in range(n):
        zeros_n[j] = 0.0
    st = carve_state(xs, N, n)
    _sh, chi_hat, _sb, qd_cmd, qdd_prev, _up, sc = st
    for k in range(k0, k1):
        t = k / hz
        # ---- true features (Scene.features) and the image checks
        if not given:
            camera_pose_into(q, rp, M44, wMc)
        if project_into(points_w, wMc, P, s, chi) <= zmin:
            return k, END_BEHIND
        for i in range(N):
            if lens:
                if lens_outside_image(s[i, 0], s[i, 1], dc, u0, v0, px, py, margin, wlim,
                                      hlim):
                    return k, END_OUT_OF_IMAGE
            elif outside_image(s[i, 0], s[i, 1], u0, v0, px, py, margin, wlim, hlim):
                return k, END_OUT_OF_IMAGE
        # ---- sensing
        have = False
        delay = 0.0
        got = -1
        if mode == MODE_IDEAL:
            exact_measurement_into(s, lens_meas, dc, undist, meas)
            have = True
        else:
            nf = st_i[SI_NEXT_FRAME]
            while nf < F and cap_ticks[nf] <= k:
                if lens_meas != LENS_MEAS_NONE:
                    lens_measure_into(s, noise[nf], has_noise, dc, undist, fb[nf])
                    nf += 1
                    continue
                for i in range(N):
                    if has_noise:
                        fb[nf, i, 0] = s[i, 0] + noise[nf, i, 0]
                        fb[nf, i, 1] = s[i, 1] + noise[nf, i, 1]
                    else:
                        fb[nf, i, 0] = s[i, 0]
                        fb[nf, i, 1] = s[i, 1]
                nf += 1
            st_i[SI_NEXT_FRAME] = nf
            nd = st_i[SI_NEXT_DELIVER]
            while nd < nf and cap_ticks[nd] + lat <= k:
                got = nd
                nd += 1
            st_i[SI_NEXT_DELIVER] = nd
            if got >= 0:
                for i in range(N):
                    meas[i, 0] = fb[got, i, 0]
                    meas[i, 1] = fb[got, i, 1]
                have = True
                delay = lat / hz
        if k == 0 and not have:
            # the run starts once the first frame is available: with latency, the loop is
            # initialized on the exact features of the first capture
            exact_measurement_into(s, lens_meas, dc, undist, meas)
            have = True
            delay = 0.0
        # ---- ServoLoop.tick
        if sc[2] == 0.0:
            if not given:
                camera_jacobian_into(q, rp, lw[0][12], JC)
            loop_reset_core(t, meas, q, zeros_n, JC, cst, xs)
        code = loop_tick_core(t, have, meas, delay, q, qd_app, chi, given, cst, cv, st, lw)
        if code != LS_OK:
            if code == LS_NONFINITE_S:
                return k, END_NONFINITE_S
            if code == LS_NONFINITE_QDD:
                return k, END_NONFINITE_QDD
            if code == LS_NONFINITE_QDOT:
                return k, END_NONFINITE_QDOT
            if code == LS_NONFINITE_Q:
                return k, END_NONFINITE_Q
            return k, END_NONFINITE_CHI
        if vstrict and diag[D_VSCALE] < 1.0:
            return k, END_VELOCITY_LIMIT  # strict limits: the command would exceed them
        if have:
            for i in range(N):
                last_meas[i, 0] = meas[i, 0]
                last_meas[i, 1] = meas[i, 1]
        if k % cmd_every == 0:
            for j in range(n):
                qd_app[j] = qd_cmd[j]
        # ---- trace row (vsasfm.sim.types.trace_columns)
        nu = trace_row_into(buf[k], t, s, s_star, chi, chi_hat, diag, wMc, q, qd_app,
                            last_meas)
        if stop_nu > 0.0 and nu < stop_nu and k > 0:
            return k + 1, END_CONVERGED
        if k == n_ticks:
            return k + 1, END_COMPLETED
        # ---- plant step (KinematicPlant) and limits
        integrate_into(q, qd_app, dt, rp, q_new)
        for j in range(nq):
            q[j] = q_new[j]
        for j in range(nq):
            if not math.isfinite(q[j]):
                return k + 1, END_NONFINITE_Q
        if not is_free and outside_limits(q, q_lo, q_hi):
            return k + 1, END_JOINT_LIMIT
        if qp_on:
            # control.limits = "qp": the acceleration the next tick integrates kept inside
            # the QP's box, compiled (vsasfm.core.boxqp; st_i[SI_QP] counts those ticks)
            qp_bounds_into(q, qd_cmd, lim_lo, lim_hi, _vmax, amax, fc[FC_QPMARGIN], dt,
                           fc[FC_TCMD], qp_lo, qp_up)
            if limit_qp_into(qdd_prev, diag[D_PHASE] == PHASE_CLASSICAL, lw[0][2], qp_lo,
                             qp_up, qp_ws):
                st_i[SI_QP] += 1
    return k1, END_NONE


# ----------------------------------------------------------------------------- benchmarks
@_jit
def bench_observer(n_iter, S_hat, Chi_hat, S, U, dt, op, h_mode, integrator, s_out, c_out):
    """Call :func:`observer_step_into` ``n_iter`` times cycling over K states; a checksum."""
    K = S.shape[0]
    acc = 0.0
    for it in range(n_iter):
        j = it % K
        observer_step_into(S_hat[j], Chi_hat[j], S[j], U[j], dt, op, h_mode, integrator,
                           s_out, c_out)
        acc += c_out[0]
    return acc


@_jit
def bench_controller(n_iter, S, Chi, Q, Qd, s_star, phase, strategy, skip2, g, rp, wk, qdd,
                     diag):
    """:func:`controller_core` with ``J_C(q)``, ``J_C_dot(q, q_dot)``, ``n_iter`` times
    cycling over K states; a checksum."""
    K = S.shape[0]
    n = Qd.shape[1]
    ws = carve_controller(wk, S.shape[1], n)
    JC = np.empty((6, n))
    JCd = np.empty((6, n))
    jl = np.zeros(3)  # no joint-limit avoidance
    lims = np.full((3, n), np.inf)
    acc = 0.0
    for it in range(n_iter):
        j = it % K
        camera_jacobian_into(Q[j], rp, ws[12], JC)
        camera_jacobian_dot_into(Q[j], Qd[j], rp, ws[12], JCd)
        controller_core(S[j], Chi[j], Qd[j], s_star, phase, strategy, skip2, g, JC, JCd,
                        rp[R_KIND] == ROBOT_FREE, ws, qdd, diag, Q[j], jl, lims, math.inf)
        acc += qdd[0]
    return acc
