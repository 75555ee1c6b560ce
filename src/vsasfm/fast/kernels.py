"""Numba kernels of the hot path, written as scalar loops (``@njit(cache=True)``).

Every kernel mirrors one function of the readable NumPy reference, *same formulas in the
same evaluation order* so that, where the reference does not go through BLAS/LAPACK, the
results are bit-identical (the scalar field of the observer, the feature rates, the Afma6
closed forms, the schedule); elsewhere (matrix products, the SVD pseudo-inverse) they agree
to roundoff (``tests/test_fast.py``: relative difference <= 1e-9).

=================================  ===============================================
kernel                             reference
=================================  ===============================================
:func:`interaction_matrix_into`    ``features.points._interaction_matrix``
:func:`interaction_matrix_dot_into` ``features.points._interaction_matrix_dot``
:func:`camera_pose_into`           ``Afma6.camera_pose`` / ``FreeCamera.camera_pose``
:func:`camera_jacobian_into`       ``Robot.camera_jacobian``
:func:`camera_jacobian_dot_into`   ``Robot.camera_jacobian_dot``
:func:`free_integrate_into`        ``FreeCamera.integrate``
:func:`observer_step_into`         ``ActiveSfMObserver.step`` (Euler and RK4)
:func:`switching_lambda`           ``control.switching.switching_lambda``
:func:`next_phase`                 ``SwitchingStrategy.next_phase``
:func:`pinv_solve`                 ``np.linalg.pinv(J, rcond) @ rhs`` of (9)
:func:`controller_core`            ``SecondOrderController.compute``
:func:`run_ticks`                  the tick loop of ``sim.simulator.simulate``
=================================  ===============================================

Conventions
-----------
Arrays are float64, C-contiguous and writable; outputs are preallocated and passed in
(``*_into``), temporaries are carved from one flat workspace ``wk`` so that no kernel
allocates in the loop. Parameters travel as packed vectors built by :mod:`vsasfm.fast`:

- robot ``rp`` (:data:`R_SIZE`): kind (0 Afma6, 1 free camera), ``coupl_56``, ``long_56``,
  ``cVe`` (36, row-major), ``eMc`` (16), ``q_min`` (6), ``q_max`` (6);
- gains ``g``: ``G_*`` indices, in the order of :class:`vsasfm.control.gains.Gains`;
- observer ``op``: ``alpha, h_min, h_const, chi_min, chi_max`` (``O_*``).

The pseudo-inverse of (9)
-------------------------
``numpy.linalg.pinv`` (LAPACK SVD) is far too slow for a 1 kHz tick. :func:`pinv_solve`
computes the same ``J^+ rhs`` by Householder QR of ``J`` (m x n, m >= n) and back
substitution, which is the unique least-squares solution when ``J`` has full column rank.
Full rank *in the sense of the rcond cut-off* is certified cheaply: with ``R`` the
triangular factor, ``kappa_2(J) <= kappa_F(R) = |R|_F |R^-1|_F``; when
``kappa_F(R) * rcond < 0.1`` every singular value exceeds ``10 rcond s_max``, so NumPy
keeps all of them and both results are the same. Otherwise (near-singular or rank
deficient ``J``, or ``m < n``) a one-sided Jacobi SVD (Hestenes) is used with exactly
NumPy's rule: singular values ``s_i > rcond * max(s)`` are inverted, the others dropped.

All numba functions live in this one module on purpose: numba's on-disk cache is keyed on
the source file of each function only, so a fused kernel in another file would keep a
stale copy of these callees after they are edited.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_jit = njit(cache=True, error_model="numpy", nogil=True)

# ----------------------------------------------------------------------------- packing
ROBOT_AFMA6 = 0
ROBOT_FREE = 1
R_KIND, R_COUPL, R_LONG, R_CVE, R_EMC, R_QMIN, R_QMAX, R_SIZE = 0, 1, 2, 3, 39, 55, 61, 67

(G_KP, G_KV, G_KD1, G_KD2, G_KSIGMA, G_NUT, G_NUBART, G_DELTAT, G_STEEP, G_EPSNORM,
 G_EPSNU, G_RCOND, G_SIZE) = range(13)

O_ALPHA, O_HMIN, O_HCONST, O_CHIMIN, O_CHIMAX, O_SIZE = range(6)

H_CRITICAL, H_CONSTANT = 0, 1
INT_EULER, INT_RK4 = 0, 1
STRAT_CLASSICAL, STRAT_THREE_PHASE = 0, 1
PHASE_NORM_ACTIVE, PHASE_ALIGN, PHASE_CLASSICAL = 1, 2, 3

#: diagnostics vector written by the controller
D_NU, D_NU_DOT, D_DELTA_SQ, D_SIGMA2, D_LAM, D_PHASE, D_SIZE = range(7)

# simulation: integer configuration ``ic``
(IC_KIND, IC_STRATEGY, IC_SKIP2, IC_HMODE, IC_INTEG, IC_DEPTH, IC_VELFB, IC_CMD_EVERY,
 IC_HZ, IC_NTICKS, IC_LAT, IC_MODE, IC_NOISE, IC_SIZE) = range(14)
# simulation: float configuration ``fc``
(FC_ZMIN, FC_MARGIN, FC_WLIM, FC_HLIM, FC_U0, FC_V0, FC_PX, FC_PY, FC_STOPNU, FC_DT,
 FC_SIZE) = range(11)
# simulation: evolving integer state ``st_i`` (float state ``st_f`` holds only t_prev)
SI_PHASE, SI_NEXT_FRAME, SI_NEXT_DELIVER, SI_STARTED, SI_SIZE = range(5)

DEPTH_OBSERVER, DEPTH_TRUE, DEPTH_DESIRED = 0, 1, 2
VELFB_COMMANDED, VELFB_MEASURED = 0, 1
MODE_IDEAL, MODE_CAMERA = 0, 1

# end codes returned by run_ticks
(END_NONE, END_COMPLETED, END_CONVERGED, END_BEHIND, END_OUT_OF_IMAGE, END_JOINT_LIMIT,
 END_NONFINITE_QDD, END_NONFINITE_Q, END_NONFINITE_S, END_NONFINITE_CHI,
 END_NONFINITE_QDOT) = range(11)


# ----------------------------------------------------------------------------- features
@_jit
def interaction_matrix_into(s, chi, L):
    """Stacked ``L_s`` (2N x 6) of N points into ``L`` ([P] Sec. III-A)."""
    for i in range(s.shape[0]):
        x = s[i, 0]
        y = s[i, 1]
        c = chi[i]
        r = 2 * i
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


@_jit
def interaction_matrix_dot_into(s, chi, s_dot, chi_dot, Ld):
    """``L_s_dot`` (2N x 6) along ``(s_dot, chi_dot)`` into ``Ld``."""
    for i in range(s.shape[0]):
        x = s[i, 0]
        y = s[i, 1]
        c = chi[i]
        xd = s_dot[i, 0]
        yd = s_dot[i, 1]
        cd = chi_dot[i]
        r = 2 * i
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


@_jit
def feature_rates_into(s, chi, u, s_dot, chi_dot):
    """``s_dot = f_m(s, w) + Omega(s, v)^T chi``, ``chi_dot = f_u(s, chi, u)`` ([P] Eq. (1))."""
    for i in range(s.shape[0]):
        x = s[i, 0]
        y = s[i, 1]
        c = chi[i]
        fmx = x * y * u[3] - (1.0 + x * x) * u[4] + y * u[5]
        fmy = (1.0 + y * y) * u[3] - x * y * u[4] - x * u[5]
        s_dot[i, 0] = fmx + (x * u[2] - u[0]) * c
        s_dot[i, 1] = fmy + (y * u[2] - u[1]) * c
        chi_dot[i] = u[2] * c * c + (y * u[3] - x * u[4]) * c


@_jit
def interaction_matrix(s, chi):
    L = np.empty((2 * s.shape[0], 6))
    interaction_matrix_into(s, chi, L)
    return L


@_jit
def interaction_matrix_dot(s, chi, s_dot, chi_dot):
    Ld = np.empty((2 * s.shape[0], 6))
    interaction_matrix_dot_into(s, chi, s_dot, chi_dot, Ld)
    return Ld


@_jit
def feature_rates(s, chi, u):
    sd = np.empty((s.shape[0], 2))
    cd = np.empty(s.shape[0])
    feature_rates_into(s, chi, u, sd, cd)
    return sd, cd


# ----------------------------------------------------------------------------- robots
@_jit
def afma6_fMe_into(q, rp, M):
    """``vpAfma6::get_fMe`` (closed form, see :mod:`vsasfm.robots.afma6`) into ``M`` (4x4)."""
    k = rp[R_COUPL]
    l56 = rp[R_LONG]
    q5e = q[5] - k * q[4]
    c1 = math.cos(q[3])
    s1 = math.sin(q[3])
    c2 = math.cos(q[4])
    s2 = math.sin(q[4])
    c3 = math.cos(q5e)
    s3 = math.sin(q5e)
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


@_jit
def afma6_eJe_into(q, rp, J):
    """``vpAfma6::get_eJe`` into ``J`` (6x6)."""
    k = rp[R_COUPL]
    l56 = rp[R_LONG]
    q6 = q[5] - k * q[4]
    s4 = math.sin(q[3])
    c4 = math.cos(q[3])
    s5 = math.sin(q[4])
    c5 = math.cos(q[4])
    s6 = math.sin(q6)
    c6 = math.cos(q6)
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


@_jit
def afma6_eJe_dot_into(q, qd, rp, D):
    """Closed-form ``d/dt eJe`` along ``q_dot`` (``Afma6.eJe_dot``) into ``D`` (6x6)."""
    k = rp[R_COUPL]
    l56 = rp[R_LONG]
    d3 = qd[3]
    d4 = qd[4]
    d5 = qd[5]
    q6 = q[5] - k * q[4]
    w6 = d5 - k * d4
    s4 = math.sin(q[3])
    c4 = math.cos(q[3])
    s5 = math.sin(q[4])
    c5 = math.cos(q[4])
    s6 = math.sin(q6)
    c6 = math.cos(q6)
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


@_jit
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


@_jit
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


@_jit
def camera_jacobian_into(q, rp, tmp66, JC):
    """``J_C(q)`` (6x6): ``cVe @ eJe(q)`` for the Afma6, ``I`` for the free camera."""
    if rp[R_KIND] == ROBOT_FREE:
        for i in range(6):
            for j in range(6):
                JC[i, j] = 1.0 if i == j else 0.0
        return
    afma6_eJe_into(q, rp, tmp66)
    _cve_times(rp, tmp66, JC)


@_jit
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


# ----------------------------------------------------------------------------- observer
@_jit
def observer_step_into(s_hat, chi_hat, s, u, dt, op, h_mode, integrator, s_out, c_out):
    """One step of [P] Eq. (2) with ``(s, u)`` held (``ActiveSfMObserver.step``).

    The points are decoupled (``Omega`` block diagonal, ``H_i = h_i I``), so each point is
    integrated with scalars. In-place use (``s_out is s_hat``) is allowed.
    """
    alpha = op[O_ALPHA]
    two_sqrt_alpha = 2.0 * math.sqrt(alpha)
    vx = u[0]
    vy = u[1]
    vz = u[2]
    wx = u[3]
    wy = u[4]
    wz = u[5]
    lo = op[O_CHIMIN]
    hi = op[O_CHIMAX]
    for i in range(s.shape[0]):
        x = s[i, 0]
        y = s[i, 1]
        omx = x * vz - vx
        omy = y * vz - vy
        if h_mode == H_CONSTANT:
            h = op[O_HCONST]
        else:
            hv = two_sqrt_alpha * math.sqrt(omx * omx + omy * omy)
            h = hv if (hv >= op[O_HMIN] or hv != hv) else op[O_HMIN]  # np.maximum
        fmx = x * y * wx - (1.0 + x * x) * wy + y * wz
        fmy = (1.0 + y * y) * wx - x * y * wy - x * wz
        fu_a = y * wx - x * wy
        s0x = s_hat[i, 0]
        s0y = s_hat[i, 1]
        c0 = chi_hat[i]
        # k1
        xix = x - s0x
        xiy = y - s0y
        k1x = fmx + omx * c0 + h * xix
        k1y = fmy + omy * c0 + h * xiy
        k1c = vz * c0 * c0 + fu_a * c0 + alpha * (omx * xix + omy * xiy)
        if integrator == INT_EULER:
            s1x = s0x + dt * k1x
            s1y = s0y + dt * k1y
            c1 = c0 + dt * k1c
        else:
            hdt = 0.5 * dt
            ax = s0x + hdt * k1x
            ay = s0y + hdt * k1y
            ac = c0 + hdt * k1c
            xix = x - ax
            xiy = y - ay
            k2x = fmx + omx * ac + h * xix
            k2y = fmy + omy * ac + h * xiy
            k2c = vz * ac * ac + fu_a * ac + alpha * (omx * xix + omy * xiy)
            ax = s0x + hdt * k2x
            ay = s0y + hdt * k2y
            ac = c0 + hdt * k2c
            xix = x - ax
            xiy = y - ay
            k3x = fmx + omx * ac + h * xix
            k3y = fmy + omy * ac + h * xiy
            k3c = vz * ac * ac + fu_a * ac + alpha * (omx * xix + omy * xiy)
            ax = s0x + dt * k3x
            ay = s0y + dt * k3y
            ac = c0 + dt * k3c
            xix = x - ax
            xiy = y - ay
            k4x = fmx + omx * ac + h * xix
            k4y = fmy + omy * ac + h * xiy
            k4c = vz * ac * ac + fu_a * ac + alpha * (omx * xix + omy * xiy)
            d6 = dt / 6.0
            s1x = s0x + d6 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x)
            s1y = s0y + d6 * (k1y + 2.0 * k2y + 2.0 * k3y + k4y)
            c1 = c0 + d6 * (k1c + 2.0 * k2c + 2.0 * k3c + k4c)
        # np.clip(c1, lo, hi) (NaN stays NaN)
        if c1 < lo:
            c1 = lo
        elif c1 > hi:
            c1 = hi
        s_out[i, 0] = s1x
        s_out[i, 1] = s1y
        c_out[i] = c1


@_jit
def observer_step(s_hat, chi_hat, s, u, dt, op, h_mode, integrator):
    s1 = np.empty_like(s_hat)
    c1 = np.empty_like(chi_hat)
    observer_step_into(s_hat, chi_hat, s, u, dt, op, h_mode, integrator, s1, c1)
    return s1, c1


# ----------------------------------------------------------------------------- switching
@_jit
def switching_lambda(nu, g):
    """``lambda(nu)`` of Fig. 1 (Marey & Chaumette sigmoid, exponent clipped to +-700)."""
    a = g[G_STEEP]
    arg = -a * (nu - g[G_NUT]) / (g[G_NUBART] - g[G_NUT]) + 0.5 * a
    if -700.0 > arg:
        arg = -700.0
    if 700.0 < arg:
        arg = 700.0
    return 1.0 / (1.0 + math.exp(arg))


@_jit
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


# ----------------------------------------------------------------------------- controller
@_jit
def controller_workspace_size(n_points, n_dof):
    """Floats of the flat controller workspace (``n_dof`` must be 6: ``J_C`` is 6 x 6)."""
    m = 2 * n_points
    return 5 * m * 6 + 8 * m + 8 * 6 + 6 * 36


@_jit
def _carve_controller(wk, n_points, n_dof):
    """Workspace tuple ``(W2, Wv, Wn, Wnn)`` of stacked temporaries (views of ``wk``).

    ``W2[0..4]`` (m x 6): ``L, L_dot, J, J_dot``, QR scratch; ``Wv[0..6]`` (m): ``e, e_dot,
    delta, rhs``, two QR vectors, ``chi_dot``; ``Wn[0..5]`` (6): ``u, r, J_nu, J_nu_dot, A``,
    scratch; ``Wnn[0..5]`` (6 x 6): ``P, R^-1, V, J_C, J_C_dot``, scratch. Few arrays on
    purpose: passing a tuple of many arrays to a compiled function costs ~1 us per call.
    """
    m = 2 * n_points
    o = 0
    W2 = wk[o:o + 5 * m * 6].reshape((5, m, 6))
    o += 5 * m * 6
    Wv = wk[o:o + 8 * m].reshape((8, m))
    o += 8 * m
    Wn = wk[o:o + 48].reshape((8, 6))
    o += 48
    Wnn = wk[o:o + 216].reshape((6, 6, 6))
    return W2, Wv, Wn, Wnn


@_jit
def controller_core(s, chi, qd, s_star, phase_in, strategy, skip2, g, JC, JCd, is_free, ws,
                    qdd, diag):
    """``SecondOrderController.compute`` on ``(s, chi_hat, q_dot)`` given ``J_C``, ``J_C_dot``.

    Phase transition (three-phase strategy only), then law (9) in phase 3 or law (10) with
    ``r`` of (16) (or (11) alone with ``skip2``) in phases 1-2. Writes ``q_ddot`` into
    ``qdd`` and ``(nu, nu_dot, delta^T delta, sigma^2, lambda, phase)`` into ``diag``;
    returns the phase. ``ws`` is the workspace tuple of :func:`_carve_controller`, carved once
    by the caller (carving many views per call cost more than half a microsecond).
    """
    N = s.shape[0]
    m = 2 * N
    n = qd.shape[0]
    W2, Wv, Wn, Wnn = ws
    # Symbols -> workspace rows (indexed directly: views would cost refcount traffic):
    #   W2[0] L, W2[1] L_dot, W2[2] J = L J_C, W2[3] J_dot = L_dot J_C + L J_C_dot,
    #   Wv[0] e, Wv[1] e_dot, Wv[2] delta, Wv[3] rhs of (9), Wv[6] chi_hat_dot,
    #   Wn[0] u = J_C q_dot, Wn[1] r, Wn[2] J_nu, Wn[3] J_nu_dot, Wn[4] A of (8),
    #   Wn[5] e_dot^T J + e^T J_dot, Wnn[0] P_nu.
    # --- task kinematics (laws.task_kinematics)
    for i in range(6):
        acc = 0.0
        for j in range(n):
            acc += JC[i, j] * qd[j]
        Wn[0, i] = acc
    for i in range(N):
        x = s[i, 0]
        y = s[i, 1]
        c = chi[i]
        Wv[0, 2 * i] = x - s_star[i, 0]
        Wv[0, 2 * i + 1] = y - s_star[i, 1]
        fmx = x * y * Wn[0, 3] - (1.0 + x * x) * Wn[0, 4] + y * Wn[0, 5]
        fmy = (1.0 + y * y) * Wn[0, 3] - x * y * Wn[0, 4] - x * Wn[0, 5]
        xd = fmx + (x * Wn[0, 2] - Wn[0, 0]) * c
        yd = fmy + (y * Wn[0, 2] - Wn[0, 1]) * c
        Wv[1, 2 * i] = xd
        Wv[1, 2 * i + 1] = yd
        cdi = Wn[0, 2] * c * c + (y * Wn[0, 3] - x * Wn[0, 4]) * c
        Wv[6, i] = cdi
        r0 = 2 * i
        W2[0, r0, 0] = -c
        W2[0, r0, 1] = 0.0
        W2[0, r0, 2] = x * c
        W2[0, r0, 3] = x * y
        W2[0, r0, 4] = -(1.0 + x * x)
        W2[0, r0, 5] = y
        W2[0, r0 + 1, 0] = 0.0
        W2[0, r0 + 1, 1] = -c
        W2[0, r0 + 1, 2] = y * c
        W2[0, r0 + 1, 3] = 1.0 + y * y
        W2[0, r0 + 1, 4] = -x * y
        W2[0, r0 + 1, 5] = -x
        W2[1, r0, 0] = -cdi
        W2[1, r0, 1] = 0.0
        W2[1, r0, 2] = xd * c + x * cdi
        W2[1, r0, 3] = xd * y + x * yd
        W2[1, r0, 4] = -2.0 * x * xd
        W2[1, r0, 5] = yd
        W2[1, r0 + 1, 0] = 0.0
        W2[1, r0 + 1, 1] = -cdi
        W2[1, r0 + 1, 2] = yd * c + y * cdi
        W2[1, r0 + 1, 3] = 2.0 * y * yd
        W2[1, r0 + 1, 4] = -(xd * y + x * yd)
        W2[1, r0 + 1, 5] = -xd
    if is_free:  # J_C = I, J_C_dot = 0: J = L, J_dot = L_dot exactly
        for i in range(m):
            for j in range(n):
                W2[2, i, j] = W2[0, i, j]
                W2[3, i, j] = W2[1, i, j]
    else:
        for i in range(m):
            for j in range(n):
                a1 = 0.0
                a2 = 0.0
                a3 = 0.0
                for k in range(6):
                    a1 += W2[0, i, k] * JC[k, j]
                    a2 += W2[1, i, k] * JC[k, j]
                    a3 += W2[0, i, k] * JCd[k, j]
                W2[2, i, j] = a1
                W2[3, i, j] = a2 + a3
    # --- nu, nu_dot, alignment (controller.compute, laws.alignment)
    ee = 0.0
    eed = 0.0
    for i in range(m):
        ee += Wv[0, i] * Wv[0, i]
        eed += Wv[0, i] * Wv[1, i]
    nu = math.sqrt(ee)
    nu_dot = eed / nu if nu > g[G_EPSNU] else 0.0
    if ee > 0.0:
        f = eed / ee
        for i in range(m):
            Wv[2, i] = Wv[1, i] - Wv[0, i] * f
    else:
        for i in range(m):
            Wv[2, i] = Wv[1, i]
    dsq = 0.0
    for i in range(m):
        dsq += Wv[2, i] * Wv[2, i]
    ph = phase_in
    if strategy == STRAT_THREE_PHASE:
        ph = next_phase(ph, nu, dsq, g, skip2)
    lam = switching_lambda(nu, g)
    vx = Wn[0, 0]
    vy = Wn[0, 1]
    vz = Wn[0, 2]
    sig2 = 0.0
    if ph == PHASE_CLASSICAL:
        # (9): q_ddot = J^+ (-k_v e_dot - k_p e - J_dot q_dot)
        for i in range(m):
            acc = 0.0
            for j in range(n):
                acc += W2[3, i, j] * qd[j]
            Wv[3, i] = -g[G_KV] * Wv[1, i] - g[G_KP] * Wv[0, i] - acc
        pinv_solve_ws(W2[2], Wv[3], g[G_RCOND], W2[4], Wv[4], Wv[5], Wnn[1], Wnn[2], qdd)
        for i in range(N):
            omx = s[i, 0] * vz - vx
            omy = s[i, 1] * vz - vy
            sig2 += omx * omx + omy * omy
    else:
        # active term (8) summed over the points
        jv0 = 0.0
        jv1 = 0.0
        jv2 = 0.0
        bs = 0.0
        for i in range(N):
            x = s[i, 0]
            y = s[i, 1]
            omx = x * vz - vx
            omy = y * vz - vy
            sig2 += omx * omx + omy * omy
            jv0 += -2.0 * omx
            jv1 += -2.0 * omy
            jv2 += 2.0 * (omx * x + omy * y)
            bs += 2.0 * omx * vz * Wv[1, 2 * i] + 2.0 * omy * vz * Wv[1, 2 * i + 1]
        # b = Jv @ (J_C_dot[:3] @ q_dot) + sum_i J_s,i s_dot_i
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
            Wn[4, j] = jv0 * JC[0, j] + jv1 * JC[1, j] + jv2 * JC[2, j]
            AA += Wn[4, j] * Wn[4, j]
        den = AA if not (g[G_EPSNORM] > AA) else g[G_EPSNORM]
        fb = bb / den
        for j in range(n):
            Wn[1, j] = (g[G_KSIGMA] * Wn[4, j] - Wn[4, j] * fb) - g[G_KD1] * qd[j]  # r of (11)
        if skip2:
            lam_eff = 1.0
        else:
            lam_eff = lam
            # r of (16): lam r_act + (1 - lam) (-k_d2 J^T delta)
            for j in range(n):
                acc = 0.0
                for i in range(m):
                    acc += W2[2, i, j] * Wv[2, i]
                Wn[1, j] = lam * Wn[1, j] + (1.0 - lam) * (-g[G_KD2] * acc)
        # norm task (10)
        if nu < g[G_EPSNU]:
            nu_dot_n = 0.0
            for j in range(n):
                Wn[2, j] = 0.0
                Wn[3, j] = 0.0
        else:
            nu_dot_n = 0.0
            for j in range(n):
                a1 = 0.0
                a2 = 0.0
                a3 = 0.0
                for i in range(m):
                    a1 += Wv[0, i] * W2[2, i, j]
                    a2 += Wv[1, i] * W2[2, i, j]
                    a3 += Wv[0, i] * W2[3, i, j]
                Wn[2, j] = a1 / nu
                Wn[5, j] = a2 + a3
                nu_dot_n += Wn[2, j] * qd[j]
            f = nu_dot_n / nu
            for j in range(n):
                Wn[3, j] = Wn[5, j] / nu - f * Wn[2, j]
        rho = 0.0
        jdq = 0.0
        for j in range(n):
            rho += Wn[2, j] * Wn[2, j]
            jdq += Wn[3, j] * qd[j]
        den = rho if not (g[G_EPSNORM] > rho) else g[G_EPSNORM]
        scal = -g[G_KV] * nu_dot_n - g[G_KP] * nu - jdq
        for i in range(n):
            for j in range(n):
                Wnn[0, i, j] = (1.0 if i == j else 0.0) - Wn[2, i] * Wn[2, j] / den
        for i in range(n):
            acc = 0.0
            for j in range(n):
                acc += Wnn[0, i, j] * Wn[1, j]
            qdd[i] = (Wn[2, i] / den) * scal + acc
        lam = lam_eff
    diag[D_NU] = nu
    diag[D_NU_DOT] = nu_dot
    diag[D_DELTA_SQ] = dsq
    diag[D_SIGMA2] = sig2
    diag[D_LAM] = lam
    diag[D_PHASE] = ph
    return ph


@_jit
def _controller_step(s, chi, q, qd, s_star, phase_in, strategy, skip2, g, rp, ws, qdd, diag):
    Wnn = ws[3]
    JC = Wnn[3]
    JCd = Wnn[4]
    T66 = Wnn[5]
    camera_jacobian_into(q, rp, T66, JC)
    camera_jacobian_dot_into(q, qd, rp, T66, JCd)
    return controller_core(s, chi, qd, s_star, phase_in, strategy, skip2, g, JC, JCd,
                           rp[R_KIND] == ROBOT_FREE, ws, qdd, diag)


@_jit
def controller_step_ws(s, chi, q, qd, s_star, phase_in, strategy, skip2, g, rp, wk, qdd, diag):
    """:func:`controller_core` including ``J_C(q)`` and ``J_C_dot(q, q_dot)``.

    ``wk``: flat workspace of :func:`controller_workspace_size` floats.
    """
    ws = _carve_controller(wk, s.shape[0], qd.shape[0])
    return _controller_step(s, chi, q, qd, s_star, phase_in, strategy, skip2, g, rp, ws, qdd,
                            diag)


@_jit
def controller_step(s, chi, q, qd, s_star, phase_in, strategy, skip2, g, rp):
    """Allocating form: ``(q_ddot, phase, diag)``."""
    n = qd.shape[0]
    wk = np.empty(controller_workspace_size(s.shape[0], n))
    qdd = np.empty(n)
    diag = np.empty(D_SIZE)
    ph = controller_step_ws(s, chi, q, qd, s_star, phase_in, strategy, skip2, g, rp, wk, qdd,
                            diag)
    return qdd, ph, diag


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
    """Call :func:`controller_step_ws` ``n_iter`` times cycling over K states; a checksum."""
    K = S.shape[0]
    ws = _carve_controller(wk, S.shape[1], Qd.shape[1])  # once, as run_ticks does
    acc = 0.0
    for it in range(n_iter):
        j = it % K
        _controller_step(S[j], Chi[j], Q[j], Qd[j], s_star, phase, strategy, skip2, g, rp, ws,
                         qdd, diag)
        acc += qdd[0]
    return acc


# ----------------------------------------------------------------------------- simulation
@_jit
def sim_workspace_size(n_points, n_dof, nq):
    return controller_workspace_size(n_points, n_dof) + 16 + 16 + 5 * n_points + 4 * n_points \
        + 4 * n_dof + 6 + 2 * nq + 8


@_jit
def _carve_sim(wk, n_points, n_dof, nq):
    N = n_points
    o = controller_workspace_size(N, n_dof)
    wMc = wk[o:o + 16].reshape((4, 4))
    o += 16
    T44 = wk[o:o + 16].reshape((4, 4))
    o += 16
    P = wk[o:o + 3 * N].reshape((N, 3))
    o += 3 * N
    chi = wk[o:o + N]
    o += N
    Z = wk[o:o + N]
    o += N
    s = wk[o:o + 2 * N].reshape((N, 2))
    o += 2 * N
    meas = wk[o:o + 2 * N].reshape((N, 2))
    o += 2 * N
    qdd = wk[o:o + n_dof]
    o += n_dof
    qd_law = wk[o:o + n_dof]
    o += n_dof
    qdd_tmp = wk[o:o + n_dof]
    o += n_dof
    diag = wk[o:o + 8]
    o += 8
    u_now = wk[o:o + 6]
    o += 6
    q_new = wk[o:o + nq]
    return wMc, T44, P, chi, Z, s, meas, qdd, qd_law, qdd_tmp, diag, u_now, q_new


@_jit
def run_ticks(k0, k1, ic, fc, rp, g, op, points_w, s_star, chi_star, chi_hat0, cap_ticks,
              noise, fb, q, qd_app, s_hat, chi_hat, s_bar, qd_cmd, u_prev, qdd_prev,
              last_meas, st_f, st_i, wk, buf):
    """Ticks ``k0 <= k < k1`` of ``sim.simulator.simulate`` (kinematic plant, ideal/camera).

    Per tick, in the reference order: camera pose and exact projections, the
    behind-camera and out-of-image checks, sensing (camera frames at ``cap_ticks``, noise
    ``noise`` drawn beforehand, delivered ``ic[IC_LAT]`` ticks later), the
    :class:`vsasfm.loop.ServoLoop` tick (observer (2) and feature predictor over the
    elapsed time, Euler integration of the velocity command, latency compensation of a
    new measurement, controller), the 100 Hz zero-order hold of the command, the trace row
    ``buf[k]``, the end checks, the plant step and the joint-limit check.

    The evolving state (``q`` ... ``st_i``) is updated in place, so a run may be split into
    calls. Returns ``(k_end, code)``: ``code == END_NONE`` when ``k1`` was reached, else an
    ``END_*`` code with ``k_end`` the number of valid rows of ``buf``.
    """
    N = points_w.shape[0]
    n = qd_app.shape[0]
    nq = q.shape[0]
    kind = ic[IC_KIND]
    is_free = kind == ROBOT_FREE
    strategy = ic[IC_STRATEGY]
    skip2 = ic[IC_SKIP2] != 0
    h_mode = ic[IC_HMODE]
    integ = ic[IC_INTEG]
    depth = ic[IC_DEPTH]
    velfb = ic[IC_VELFB]
    cmd_every = ic[IC_CMD_EVERY]
    hz = ic[IC_HZ]
    n_ticks = ic[IC_NTICKS]
    lat = ic[IC_LAT]
    mode = ic[IC_MODE]
    has_noise = ic[IC_NOISE] != 0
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
    cws = _carve_controller(wk, N, n)
    JC = cws[3][3]
    JCd = cws[3][4]
    T66 = cws[3][5]
    wMc, T44, P, chi, Z, s, meas, qdd, qd_law, _qt, diag, u_now, q_new = _carve_sim(wk, N, n, nq)
    i_q = 15
    i_qd = i_q + n
    i_x = i_qd + n
    i_xm = i_x + 2 * N
    i_chi = i_xm + 2 * N
    i_ch = i_chi + N
    for k in range(k0, k1):
        t = k / hz
        # ---- true features (Scene.features)
        camera_pose_into(q, rp, T44, wMc)
        tc0 = -(wMc[0, 0] * wMc[0, 3] + wMc[1, 0] * wMc[1, 3] + wMc[2, 0] * wMc[2, 3])
        tc1 = -(wMc[0, 1] * wMc[0, 3] + wMc[1, 1] * wMc[1, 3] + wMc[2, 1] * wMc[2, 3])
        tc2 = -(wMc[0, 2] * wMc[0, 3] + wMc[1, 2] * wMc[1, 3] + wMc[2, 2] * wMc[2, 3])
        behind = False
        for i in range(N):
            X = points_w[i, 0]
            Y = points_w[i, 1]
            W = points_w[i, 2]
            P[i, 0] = X * wMc[0, 0] + Y * wMc[1, 0] + W * wMc[2, 0] + tc0
            P[i, 1] = X * wMc[0, 1] + Y * wMc[1, 1] + W * wMc[2, 1] + tc1
            Zi = X * wMc[0, 2] + Y * wMc[1, 2] + W * wMc[2, 2] + tc2
            P[i, 2] = Zi
            Z[i] = Zi
            if Zi <= zmin:
                behind = True
        if behind:
            return k, END_BEHIND
        out_img = False
        for i in range(N):
            ci = 1.0 / Z[i]
            chi[i] = ci
            s[i, 0] = P[i, 0] * ci
            s[i, 1] = P[i, 1] * ci
            uu = u0 + px * s[i, 0]
            vv = v0 + py * s[i, 1]
            if uu < margin or uu > wlim or vv < margin or vv > hlim:
                out_img = True
        if out_img:
            return k, END_OUT_OF_IMAGE
        # ---- sensing
        have = False
        delay = 0.0
        got = -1
        if mode == MODE_IDEAL:
            for i in range(N):
                meas[i, 0] = s[i, 0]
                meas[i, 1] = s[i, 1]
            have = True
        else:
            nf = st_i[SI_NEXT_FRAME]
            while nf < F and cap_ticks[nf] <= k:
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
            for i in range(N):
                meas[i, 0] = s[i, 0]
                meas[i, 1] = s[i, 1]
            have = True
            delay = 0.0
        # ---- ServoLoop.tick
        if st_i[SI_STARTED] == 0:
            for i in range(N):
                s_hat[i, 0] = meas[i, 0]
                s_hat[i, 1] = meas[i, 1]
                s_bar[i, 0] = meas[i, 0]
                s_bar[i, 1] = meas[i, 1]
                chi_hat[i] = chi_hat0[i]
            st_i[SI_PHASE] = PHASE_CLASSICAL if strategy == STRAT_CLASSICAL else PHASE_NORM_ACTIVE
            for j in range(n):
                qd_cmd[j] = 0.0
                qdd_prev[j] = 0.0
            for j in range(6):
                u_prev[j] = 0.0
            st_f[0] = t
            st_i[SI_STARTED] = 1
        dtl = t - st_f[0]
        if dtl > 0.0:
            observer_step_into(s_hat, chi_hat, s_bar, u_prev, dtl, op, h_mode, integ, s_hat,
                               chi_hat)
            for i in range(N):
                x = s_bar[i, 0]
                y = s_bar[i, 1]
                ch = chi_hat[i]
                fmx = x * y * u_prev[3] - (1.0 + x * x) * u_prev[4] + y * u_prev[5]
                fmy = (1.0 + y * y) * u_prev[3] - x * y * u_prev[4] - x * u_prev[5]
                s_bar[i, 0] = x + dtl * (fmx + (x * u_prev[2] - u_prev[0]) * ch)
                s_bar[i, 1] = y + dtl * (fmy + (y * u_prev[2] - u_prev[1]) * ch)
            for j in range(n):
                qd_cmd[j] = qd_cmd[j] + dtl * qdd_prev[j]
        camera_jacobian_into(q, rp, T66, JC)
        if have:
            if delay > 0.0:
                for i in range(6):
                    acc = 0.0
                    for j in range(n):
                        acc += JC[i, j] * qd_app[j]
                    u_now[i] = acc
                for i in range(N):
                    x = meas[i, 0]
                    y = meas[i, 1]
                    ch = chi_hat[i]
                    fmx = x * y * u_now[3] - (1.0 + x * x) * u_now[4] + y * u_now[5]
                    fmy = (1.0 + y * y) * u_now[3] - x * y * u_now[4] - x * u_now[5]
                    s_bar[i, 0] = x + delay * (fmx + (x * u_now[2] - u_now[0]) * ch)
                    s_bar[i, 1] = y + delay * (fmy + (y * u_now[2] - u_now[1]) * ch)
            else:
                for i in range(N):
                    s_bar[i, 0] = meas[i, 0]
                    s_bar[i, 1] = meas[i, 1]
        if depth == DEPTH_OBSERVER:
            chi_ctrl = chi_hat
        elif depth == DEPTH_TRUE:
            chi_ctrl = chi
        else:
            chi_ctrl = chi_star
        for j in range(n):
            qd_law[j] = qd_cmd[j] if velfb == VELFB_COMMANDED else qd_app[j]
        # validation of task_kinematics (ValueError -> numerical_fault)
        for i in range(N):
            if not (math.isfinite(s_bar[i, 0]) and math.isfinite(s_bar[i, 1])):
                return k, END_NONFINITE_S
        for i in range(N):
            if not math.isfinite(chi_ctrl[i]):
                return k, END_NONFINITE_CHI
        for j in range(n):
            if not math.isfinite(qd_law[j]):
                return k, END_NONFINITE_QDOT
        camera_jacobian_dot_into(q, qd_law, rp, T66, JCd)
        ph = controller_core(s_bar, chi_ctrl, qd_law, s_star, st_i[SI_PHASE], strategy, skip2,
                             g, JC, JCd, is_free, cws, qdd, diag)
        for j in range(n):
            if not math.isfinite(qdd[j]):
                return k, END_NONFINITE_QDD
        st_i[SI_PHASE] = ph
        for j in range(n):
            qdd_prev[j] = qdd[j]
        st_f[0] = t
        for i in range(6):
            acc = 0.0
            for j in range(n):
                acc += JC[i, j] * qd_app[j]
            u_prev[i] = acc
        if have:
            for i in range(N):
                last_meas[i, 0] = meas[i, 0]
                last_meas[i, 1] = meas[i, 1]
        if k % cmd_every == 0:
            for j in range(n):
                qd_app[j] = qd_cmd[j]
        # ---- trace row
        ee = 0.0
        zz = 0.0
        for i in range(N):
            ex = s[i, 0] - s_star[i, 0]
            ey = s[i, 1] - s_star[i, 1]
            ee += ex * ex + ey * ey
            zi = chi[i] - chi_hat[i]
            zz += zi * zi
        nu = math.sqrt(ee)
        row = buf[k]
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
        if nq == n:
            for j in range(n):
                row[i_q + j] = q[j]
        else:
            for j in range(n):
                row[i_q + j] = q[j] if j < 3 else 0.0
        for j in range(n):
            row[i_qd + j] = qd_app[j]
        for i in range(N):
            row[i_x + 2 * i] = s[i, 0]
            row[i_x + 2 * i + 1] = s[i, 1]
            row[i_xm + 2 * i] = last_meas[i, 0]
            row[i_xm + 2 * i + 1] = last_meas[i, 1]
            row[i_chi + i] = chi[i]
            row[i_ch + i] = chi_hat[i]
        if stop_nu > 0.0 and nu < stop_nu and k > 0:
            return k + 1, END_CONVERGED
        if k == n_ticks:
            return k + 1, END_COMPLETED
        # ---- plant step (KinematicPlant) and limits
        if is_free:
            free_integrate_into(q, qd_app, dt, q_new)
            for j in range(nq):
                q[j] = q_new[j]
        else:
            for j in range(nq):
                q[j] = q[j] + qd_app[j] * dt
        for j in range(nq):
            if not math.isfinite(q[j]):
                return k + 1, END_NONFINITE_Q
        if not is_free:
            for j in range(nq):
                if q[j] < rp[R_QMIN + j] or q[j] > rp[R_QMAX + j]:
                    return k + 1, END_JOINT_LIMIT
    return k1, END_NONE
