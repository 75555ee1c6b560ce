"""Compiled robot kinematics: the Afma6 gantry (``fMe``, ``eJe``, ``eJe_dot``), the free
camera, the camera pose ``wMc``, ``J_C``, ``J_C_dot``, the plant's integration and the
joint-limit checks."""

from __future__ import annotations

import math

import numpy as np

from .layout import R_COUPL, R_CVE, R_EMC, R_KIND, R_LONG, ROBOT_FREE, jit, jit_inline


@jit_inline
def afma6_trig(q, rp):
    """``(sin, cos)`` of joints 4 and 5 and of the effective joint 6 angle
    ``q[5] - coupl_56 q[4]`` (ViSP's coupling of the Afma6's last two axes)."""
    q6 = q[5] - rp[R_COUPL] * q[4]
    return (math.sin(q[3]), math.cos(q[3]), math.sin(q[4]), math.cos(q[4]), math.sin(q6),
            math.cos(q6))


@jit_inline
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


@jit_inline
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


@jit_inline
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


@jit_inline
def _cve_times(rp, E, out):
    """``out = cVe @ E`` (6x6) with ``cVe`` taken from the packed robot."""
    for i in range(6):
        for j in range(6):
            acc = 0.0
            for k in range(6):
                acc += rp[R_CVE + 6 * i + k] * E[k, j]
            out[i, j] = acc


@jit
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


@jit_inline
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


@jit_inline
def camera_jacobian_into(q, rp, tmp66, JC):
    """``J_C(q)`` (6x6): ``cVe @ eJe(q)`` for the Afma6, ``I`` for the free camera."""
    if rp[R_KIND] == ROBOT_FREE:
        for i in range(6):
            for j in range(6):
                JC[i, j] = 1.0 if i == j else 0.0
        return
    afma6_eJe_into(q, rp, tmp66)
    _cve_times(rp, tmp66, JC)


@jit_inline
def camera_jacobian_dot_into(q, qd, rp, tmp66, JCd):
    """``dJ_C/dt`` (6x6): ``cVe @ eJe_dot(q, q_dot)`` for the Afma6, ``0`` for the free camera."""
    if rp[R_KIND] == ROBOT_FREE:
        for i in range(6):
            for j in range(6):
                JCd[i, j] = 0.0
        return
    afma6_eJe_dot_into(q, qd, rp, tmp66)
    _cve_times(rp, tmp66, JCd)


@jit
def camera_jacobian_call(q, rp, tmp66, JC):
    """:func:`camera_jacobian_into` as a call (not inlined: for what runs once per run, such
    as a loop's reset, which need not be compiled into its caller again)."""
    camera_jacobian_into(q, rp, tmp66, JC)


@jit
def camera_pose(q, rp):
    M = np.empty((4, 4))
    camera_pose_into(q, rp, np.empty((4, 4)), M)
    return M


@jit
def camera_jacobian(q, rp):
    JC = np.empty((6, 6))
    camera_jacobian_into(q, rp, np.empty((6, 6)), JC)
    return JC


@jit
def camera_jacobian_dot(q, qd, rp):
    JCd = np.empty((6, 6))
    camera_jacobian_dot_into(q, qd, rp, np.empty((6, 6)), JCd)
    return JCd


@jit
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


@jit_inline
def integrate_into(q, qd, dt, rp, out):
    """Configuration after moving with the constant ``q_dot`` for ``dt``: the exponential map
    of the body twist for the free camera (:func:`free_integrate_into`), ``q + q_dot dt``
    for a joint-space robot (joints are prismatic or revolute, Euclidean coordinates)."""
    if rp[R_KIND] == ROBOT_FREE:
        free_integrate_into(q, qd, dt, out)
    else:
        for j in range(q.shape[0]):
            out[j] = q[j] + qd[j] * dt


@jit_inline
def outside_limits(q, lo, hi):
    """Whether a joint is outside ``[lo, hi]``, or ``q`` is not finite (NaN compares false:
    checked explicitly)."""
    for j in range(q.shape[0]):
        if q[j] < lo[j] or q[j] > hi[j] or not math.isfinite(q[j]):
            return True
    return False


@jit
def joint_state_fault(q, lo, hi):
    """:func:`outside_limits` for the stepped engine: 0 (fine), 1 (a joint outside its
    limits), 2 (non-finite configuration)."""
    for j in range(q.shape[0]):
        if not math.isfinite(q[j]):
            return 2
    return 1 if outside_limits(q, lo, hi) else 0
