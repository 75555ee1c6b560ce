"""Test oracles: the readable NumPy forms of the formulas that production computes once, in
the compiled kernels of :mod:`vsasfm.core.kernels`.

This is the NumPy implementation vsasfm shipped before the compiled core (same formulas,
same evaluation order, same docstrings), kept here, outside the package, as the independent
reference the kernels are checked against (``tests/test_core.py``: every kernel on random
states, whole runs to 1e-9). Production code never imports it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from vsasfm.control.controller import ControlOutput, Diagnostics
from vsasfm.control.switching import Phase
from vsasfm.geometry import quat_to_rot, rodrigues_coeffs

FloatArray = np.ndarray
ArrayLike = Any
Gains = Any
Robot = Any


def _as_points(s: Any, name: str = "s", n: int | None = None) -> np.ndarray:
    a = np.asarray(s, dtype=np.float64)
    return a.reshape(-1, 2) if a.ndim == 1 else a


as_points = _as_points


def as_inverse_depths(c: Any, n: int, name: str = "chi") -> np.ndarray:
    return np.asarray(c, dtype=np.float64)


class ObsState(NamedTuple):
    """``(s_hat, chi_hat)`` of the observer."""

    s_hat: np.ndarray
    chi_hat: np.ndarray


ObserverState = ObsState


# --------------------------------------------------------------------------- features
def _interaction_matrix(p: FloatArray, c: FloatArray) -> FloatArray:
    x, y = p[:, 0], p[:, 1]
    n = p.shape[0]
    L = np.zeros((n, 2, 6))
    L[:, 0, 0] = -c
    L[:, 0, 2] = x * c
    L[:, 0, 3] = x * y
    L[:, 0, 4] = -(1.0 + x * x)
    L[:, 0, 5] = y
    L[:, 1, 1] = -c
    L[:, 1, 2] = y * c
    L[:, 1, 3] = 1.0 + y * y
    L[:, 1, 4] = -x * y
    L[:, 1, 5] = -x
    return L.reshape(2 * n, 6)


def _interaction_matrix_dot(
    p: FloatArray, c: FloatArray, pd: FloatArray, cd: FloatArray
) -> FloatArray:
    x, y = p[:, 0], p[:, 1]
    xd, yd = pd[:, 0], pd[:, 1]
    n = p.shape[0]
    Ld = np.zeros((n, 2, 6))
    Ld[:, 0, 0] = -cd
    Ld[:, 0, 2] = xd * c + x * cd
    Ld[:, 0, 3] = xd * y + x * yd
    Ld[:, 0, 4] = -2.0 * x * xd
    Ld[:, 0, 5] = yd
    Ld[:, 1, 1] = -cd
    Ld[:, 1, 2] = yd * c + y * cd
    Ld[:, 1, 3] = 2.0 * y * yd
    Ld[:, 1, 4] = -(xd * y + x * yd)
    Ld[:, 1, 5] = -xd
    return Ld.reshape(2 * n, 6)


def _f_m(p: FloatArray, w: FloatArray) -> FloatArray:
    x, y = p[:, 0], p[:, 1]
    out = np.empty_like(p)
    out[:, 0] = x * y * w[0] - (1.0 + x * x) * w[1] + y * w[2]
    out[:, 1] = (1.0 + y * y) * w[0] - x * y * w[1] - x * w[2]
    return out


def _omega(p: FloatArray, v: FloatArray) -> FloatArray:
    return p * v[2] - v[None, :2]


def _f_u(p: FloatArray, c: FloatArray, u: FloatArray) -> FloatArray:
    return u[2] * c * c + (p[:, 1] * u[3] - p[:, 0] * u[4]) * c


def _s_dot(p: FloatArray, c: FloatArray, u: FloatArray) -> FloatArray:
    """``s_dot = f_m(s, w) + Omega(s, v)^T chi = L_s(s, chi) u`` (N, 2), no validation."""
    return _f_m(p, u[3:]) + _omega(p, u[:3]) * c[:, None]


def _jacobian_v(p: FloatArray, v: FloatArray) -> FloatArray:
    om = _omega(p, v)
    out = np.empty((p.shape[0], 3))
    out[:, 0] = -2.0 * om[:, 0]
    out[:, 1] = -2.0 * om[:, 1]
    out[:, 2] = 2.0 * (om[:, 0] * p[:, 0] + om[:, 1] * p[:, 1])
    return out


# --------------------------------------------------------------------------- robots
def afma6_fMe(robot, q):
    """End-effector pose in the base frame (ViSP ``vpAfma6::get_fMe``).

    Parameters
    ----------
    q : array_like, shape (6,)
        Joint positions (m, m, m, rad, rad, rad).

    Returns
    -------
    ndarray, shape (4, 4)
    """
    q0, q1, q2, q3, q4, q5 = list(map(float, q))
    q5e = q5 - robot.coupl_56 * q4
    c1, s1 = math.cos(q3), math.sin(q3)
    c2, s2 = math.cos(q4), math.sin(q4)
    c3, s3 = math.cos(q5e), math.sin(q5e)
    l56 = robot.long_56
    return np.array(
        [
            [s1 * s2 * c3 + c1 * s3, -s1 * s2 * s3 + c1 * c3, -s1 * c2, q0 + l56 * c1],
            [-c1 * s2 * c3 + s1 * s3, c1 * s2 * s3 + s1 * c3, c1 * c2, q1 + l56 * s1],
            [c2 * c3, -c2 * s3, s2, q2],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def afma6_eJe(robot, q):
    """Robot Jacobian in the end-effector frame (ViSP ``vpAfma6::get_eJe``).

    Parameters
    ----------
    q : array_like, shape (6,)

    Returns
    -------
    ndarray, shape (6, 6)
        Maps ``q_dot`` to the end-effector twist ``(v, w)`` expressed in ``e``.
    """
    _, _, _, q3, q4, q5 = list(map(float, q))
    k = robot.coupl_56
    l56 = robot.long_56
    q6 = q5 - k * q4
    s4, c4 = math.sin(q3), math.cos(q3)
    s5, c5 = math.sin(q4), math.cos(q4)
    s6, c6 = math.sin(q6), math.cos(q6)
    J = np.zeros((6, 6))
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
    return J


def afma6_eJe_dot(robot, q, q_dot):
    """Time derivative of :meth:`eJe` along ``q_dot`` (closed form, 6x6).

    Parameters
    ----------
    q : array_like, shape (6,)
    q_dot : array_like, shape (6,)
        Joint velocities (m/s, rad/s).

    Returns
    -------
    ndarray, shape (6, 6)
        ``sum_i deJe/dq_i * q_dot_i``.
    """
    _, _, _, q3, q4, q5 = list(map(float, q))
    _, _, _, d3, d4, d5 = list(map(float, q_dot))
    k = robot.coupl_56
    l56 = robot.long_56
    q6 = q5 - k * q4
    w6 = d5 - k * d4  # d/dt q5_eff
    s4, c4 = math.sin(q3), math.cos(q3)
    s5, c5 = math.sin(q4), math.cos(q4)
    s6, c6 = math.sin(q6), math.cos(q6)
    J00 = s4 * s5 * c6 + c4 * s6
    J01 = -c4 * s5 * c6 + s4 * s6
    J10 = -s4 * s5 * s6 + c4 * c6
    J11 = c4 * s5 * s6 + s4 * c6
    c5c6d4 = c5 * c6 * d4
    c5s6d4 = c5 * s6 * d4
    D = np.zeros((6, 6))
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
    return D


def afma6_camera_pose(robot, q):
    return afma6_fMe(robot, q) @ robot.eMc


def afma6_camera_jacobian(robot, q):
    return robot.cVe() @ afma6_eJe(robot, q)


def afma6_camera_jacobian_dot(robot, q, q_dot):
    return robot.cVe() @ afma6_eJe_dot(robot, q, q_dot)


def free_camera_pose(q):
    """Camera pose ``wMc`` (4x4); the quaternion ``q[3:]`` is normalized first.

    Parameters
    ----------
    q : array_like, shape (7,)

    Returns
    -------
    ndarray, shape (4, 4)
    """
    qa = np.asarray(q, dtype=float)
    M = np.eye(4)
    M[:3, :3] = quat_to_rot(qa[3:])
    M[:3, 3] = qa[:3]
    return M


def free_integrate(q, q_dot, dt):
    """Configuration after moving with the constant body twist ``q_dot`` for ``dt`` s.

    Exact: ``camera_pose(result) == camera_pose(q) @ se3_exp(q_dot * dt)``. The
    orientation is updated by the quaternion product ``q_rot * exp(w dt / 2)`` (so
    the quaternion stays continuous in time, no sign flips) and renormalized.

    Parameters
    ----------
    q : array_like, shape (7,)
    q_dot : array_like, shape (6,)
        Camera twist ``(v, w)`` in the camera frame (m/s, rad/s).
    dt : float
        Duration (s).

    Returns
    -------
    ndarray, shape (7,)
    """
    px, py, pz, qw, qx, qy, qz = list(map(float, q))
    vx, vy, vz, wx, wy, wz = list(map(float, np.asarray(q_dot, float) * float(dt)))
    n = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    if not n > 0.0:
        raise ValueError("q must hold a non-zero quaternion in q[3:]")
    qw, qx, qy, qz = qw / n, qx / n, qy / n, qz / n
    # Displacement in the camera frame: V(w) v (see geometry.se3_exp), scalar math
    # because this runs in the 1 kHz loop.
    theta = math.sqrt(wx * wx + wy * wy + wz * wz)
    _, b, c = rodrigues_coeffs(theta)
    c1x, c1y, c1z = wy * vz - wz * vy, wz * vx - wx * vz, wx * vy - wy * vx
    c2x, c2y, c2z = wy * c1z - wz * c1y, wz * c1x - wx * c1z, wx * c1y - wy * c1x
    dx, dy, dz = vx + b * c1x + c * c2x, vy + b * c1y + c * c2y, vz + b * c1z + c * c2z
    # Rotate (dx, dy, dz) to the world frame: d + 2 qv x (qv x d + qw d).
    tx = qy * dz - qz * dy + qw * dx
    ty = qz * dx - qx * dz + qw * dy
    tz = qx * dy - qy * dx + qw * dz
    px += dx + 2.0 * (qy * tz - qz * ty)
    py += dy + 2.0 * (qz * tx - qx * tz)
    pz += dz + 2.0 * (qx * ty - qy * tx)
    # Orientation: quat * (cos(theta/2), sin(theta/2)/theta * w).
    half = 0.5 * theta
    k = 0.5 - theta * theta / 48.0 if theta < 1e-4 else math.sin(half) / theta
    rw, rx, ry, rz = math.cos(half), k * wx, k * wy, k * wz
    nw = qw * rw - qx * rx - qy * ry - qz * rz
    nx = qw * rx + qx * rw + qy * rz - qz * ry
    ny = qw * ry - qx * rz + qy * rw + qz * rx
    nz = qw * rz + qx * ry - qy * rx + qz * rw
    m = math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
    return np.array([px, py, pz, nw / m, nx / m, ny / m, nz / m])


class OracleAfma6:
    """An Afma6 with the NumPy kinematics: a ``Robot`` whose kinematics are not compiled."""

    name = "afma6-oracle"
    n_dof = 6
    nq = 6

    def __init__(self, robot: Any) -> None:
        self.r = robot

    def camera_pose(self, q):
        return afma6_camera_pose(self.r, q)

    def camera_jacobian(self, q):
        return afma6_camera_jacobian(self.r, q)

    def camera_jacobian_dot(self, q, q_dot):
        return afma6_camera_jacobian_dot(self.r, q, q_dot)

    def integrate(self, q, q_dot, dt):
        return np.asarray(q, float) + np.asarray(q_dot, float) * float(dt)

    def joint_limits(self):
        return self.r.joint_limits()

    def limits_violated(self, q):
        return self.r.limits_violated(q)

    def inverse_kinematics(self, wMc, seed):
        return self.r.inverse_kinematics(wMc, seed)


# --------------------------------------------------------------------------- laws
@dataclass(frozen=True)
class TaskKinematics:
    """Everything the laws need at one instant, computed once by :func:`task_kinematics`."""

    s: FloatArray  # (N, 2) features
    chi_hat: FloatArray  # (N,) inverse depths used by the controller
    q_dot: FloatArray  # (n,)
    u: FloatArray  # (6,) camera twist in the camera frame, u = J_C q_dot
    s_dot: FloatArray  # (N, 2) feature rates, = e_dot reshaped
    e: FloatArray  # (m,)
    e_dot: FloatArray  # (m,)
    L: FloatArray  # (m, 6)
    L_dot: FloatArray  # (m, 6)
    J_C: FloatArray  # (6, n)
    J_C_dot: FloatArray  # (6, n)
    J: FloatArray  # (m, n)
    J_dot: FloatArray  # (m, n)

    @property
    def nu(self) -> float:
        return float(np.sqrt(self.e @ self.e))


# ----------------------------------------------------------------------------- (9)
def classical_law(tk: TaskKinematics, gains) -> FloatArray:
    """[P] Eq. (9): ``q_ddot = J^+ (-k_v e_dot - k_p e - J_dot q_dot)``.

    ``J^+`` is the SVD pseudo-inverse with singular values below ``pinv_rcond * s_max``
    discarded (ViSP's convention), so a rank-deficient ``J`` (degenerate point
    configuration) gives the minimum-norm least-squares acceleration, never NaN.
    """
    rhs = -gains.k_v * tk.e_dot - gains.k_p * tk.e - tk.J_dot @ tk.q_dot
    return np.linalg.pinv(tk.J, rcond=gains.pinv_rcond) @ rhs


# ----------------------------------------------------------------------------- (10)
def norm_jacobian(tk: TaskKinematics, gains) -> tuple[float, float, FloatArray, FloatArray]:
    """``(nu, nu_dot, J_nu (n,), J_nu_dot (n,))`` of the error-norm task ([P] Sec. III-B).

    At ``nu < eps_nu`` the gradient of ``|e|`` is undefined: ``J_nu = J_nu_dot = 0`` is
    returned (the norm task is dropped; (10) then reduces to its null-space term).
    """
    nu = tk.nu
    if nu < gains.eps_nu:
        z = np.zeros(tk.q_dot.shape[0])
        return nu, 0.0, z, z.copy()
    eJ = tk.e @ tk.J
    J_nu = eJ / nu
    nu_dot = float(J_nu @ tk.q_dot)
    J_nu_dot = (tk.e_dot @ tk.J + tk.e @ tk.J_dot) / nu - (nu_dot / nu) * J_nu
    return nu, nu_dot, J_nu, J_nu_dot


def norm_pinv_projector(J_nu: FloatArray, gains) -> tuple[FloatArray, FloatArray]:
    """``(J_nu^+ (n,), P_nu (n x n))`` of [P] Eq. (10).

    Exact formulas ``J_nu^+ = J_nu^T / |J_nu|^2`` (equal to the paper's
    ``|e| J^T e / (e^T J J^T e)``) and ``P_nu = I - J_nu^T J_nu / |J_nu|^2``.

    Singularity (``e -> 0`` or ``e in Ker J^T``, i.e. ``|J_nu|^2 -> 0``): the denominator
    is floored at ``eps_norm``. Below it ``J_nu^+`` is a damped inverse that vanishes with
    ``J_nu`` and ``P_nu`` tends continuously to the identity, so no NaN or blow-up occurs;
    above it both are exact and ``J_nu P_nu = 0``.
    """
    rho = float(J_nu @ J_nu)
    denom = max(rho, gains.eps_norm)
    J_pinv = J_nu / denom
    P = np.eye(J_nu.shape[0]) - np.outer(J_nu, J_nu) / denom
    return J_pinv, P


def norm_law(tk: TaskKinematics, gains, r: FloatArray) -> FloatArray:
    """[P] Eq. (10): ``J_nu^+ (-k_v nu_dot - k_p nu - J_nu_dot q_dot) + P_nu r``."""
    nu, nu_dot, J_nu, J_nu_dot = norm_jacobian(tk, gains)
    J_pinv, P = norm_pinv_projector(J_nu, gains)
    return J_pinv * (-gains.k_v * nu_dot - gains.k_p * nu - J_nu_dot @ tk.q_dot) + P @ r


# ----------------------------------------------------------------------------- guard
def classical_command(tk: TaskKinematics, gains) -> FloatArray:
    """Phase 3's command: (9), plus ``(I - J^+ J)(-k_d1 q_dot)`` for a redundant robot."""
    q = classical_law(tk, gains)
    m, n = tk.J.shape
    if m < n:
        Jp = np.linalg.pinv(tk.J, rcond=gains.pinv_rcond)
        q = q + (np.eye(n) - Jp @ tk.J) @ (-gains.k_d1 * tk.q_dot)
    return q


def norm_singularity(J_nu: FloatArray, J: FloatArray, b: float, q_e: FloatArray,
                     gains) -> tuple[float, float, float]:
    """``(rho, mu, h)`` of the guard of (10) (``vsasfm.core.kernels.norm_singularity``)::

        rho = |J_nu| / |J|_F,   mu = |b| / (|J_nu| |q_e|)  (+inf on Ker J^T, 0 if b = 0),
        h = S((mu - mu_guard) / mu_guard_width),  S(x) = 3x^2 - 2x^3 clipped to [0, 1]
    """
    jn = float(np.linalg.norm(J_nu))
    jf = float(np.linalg.norm(J))
    rho = jn / jf if jf > 0 else 0.0
    a = jn * float(np.linalg.norm(q_e))
    mu = abs(b) / a if a > 0 else (math.inf if b != 0 else 0.0)
    x = min(max((mu - gains.mu_guard) / gains.mu_guard_width, 0.0), 1.0)
    return rho, min(mu, 1e12), x * x * (3.0 - 2.0 * x)


# ----------------------------------------------------------------------------- (8)
def active_term(tk: TaskKinematics, gains) -> tuple[FloatArray, float]:
    """[P] Eq. (8) summed over the points (Sec. IV); returns ``(q_ddot_sigma, sigma^2)``.

    With ``A = (sum_i J_v,i) J_C,v`` (1 x n, ``J_C,v`` the linear-velocity rows of ``J_C``)
    and ``b = sum_i (J_v,i J_C_dot,v q_dot + J_s,i s_dot_i)``::

        q_ddot_sigma = k_sigma A^T - A^+ b,      A^+ = A^T / |A|^2

    so that ``d/dt sigma^2 = A q_ddot + b = k_sigma |A|^2 >= 0`` ([P] Eq. (7)).

    Singularity: ``A = 0`` whenever the camera does not translate (``v = 0``: how every
    run starts) since ``J_v`` is linear in ``v``; ``b`` vanishes with it. ``|A|^2`` is
    floored at ``eps_norm`` so that ``A^+ b`` goes continuously to 0, never NaN.
    """
    v = tk.u[:3]
    om = _omega(tk.s, v)
    sig2 = float(np.einsum("ij,ij->", om, om))
    Jv = _jacobian_v(tk.s, v).sum(axis=0)  # (3,)
    Js = 2.0 * om * v[2]  # (N, 2): J_s,i
    A = Jv @ tk.J_C[:3]
    b = float(Jv @ (tk.J_C_dot[:3] @ tk.q_dot) + np.einsum("ij,ij->", Js, tk.s_dot))
    denom = max(float(A @ A), gains.eps_norm)
    return gains.k_sigma * A - A * (b / denom), sig2


# ----------------------------------------------------------------------------- r vectors
def r_active(tk: TaskKinematics, gains) -> FloatArray:
    """[P] Eq. (11): ``r = q_ddot_sigma - k_d1 q_dot``."""
    qs, _ = active_term(tk, gains)
    return qs - gains.k_d1 * tk.q_dot


def alignment(tk: TaskKinematics) -> tuple[FloatArray, float]:
    """``delta = P_e e_dot`` and ``delta^T delta`` ([P] Sec. III-C), ``P_e = I - e e^T/e^T e``.

    At ``e = 0`` the direction of ``e`` is undefined; ``P_e = I`` is used (``delta = e_dot``).
    """
    ee = float(tk.e @ tk.e)
    if ee > 0.0:
        delta = tk.e_dot - tk.e * (float(tk.e @ tk.e_dot) / ee)
    else:
        delta = tk.e_dot.copy()
    return delta, float(delta @ delta)


def r_align(tk: TaskKinematics, gains, delta: FloatArray | None = None) -> FloatArray:
    """[P] Eq. (15): ``r = -k_d2 J^T P_e J q_dot = -k_d2 J^T delta``.

    ``delta`` may be passed when :func:`alignment` was already evaluated on ``tk``.
    """
    if delta is None:
        delta, _ = alignment(tk)
    return -gains.k_d2 * (tk.J.T @ delta)


def r_blend(tk: TaskKinematics, gains, lam: float) -> FloatArray:
    """[P] Eq. (16): ``lambda (q_ddot_sigma - k_d1 q_dot) - (1 - lambda) k_d2 J^T P_e J q_dot``."""
    return lam * r_active(tk, gains) + (1.0 - lam) * r_align(tk, gains)



# --------------------------------------------------------------------------- switching
def switching_lambda(nu: float, gains: Gains) -> float:
    """``lambda(nu)`` of Fig. 1: a sigmoid with ``lambda(nu_T) ~ 0``, ``lambda(nu_bar_T) ~ 1``.

    The paper shows the shape but not the formula; we use the function of Marey &
    Chaumette 2010 ([P] ref. [4])::

        lambda(nu) = 1 / (1 + exp(-a (nu - nu_T) / (nu_bar_T - nu_T) + a / 2)),  a = 12

    so ``lambda(nu_T) = 1/(1 + e^6) = 0.0025`` and ``lambda(nu_bar_T) = 0.9975``.
    The exponent is clipped so that no overflow occurs for any ``nu`` (also ``+inf``).

    Raises ``ValueError`` if ``nu`` is NaN or negative (``nu = |e|``).
    """
    if math.isnan(nu) or nu < 0.0:
        raise ValueError(f"nu: must be a number >= 0 (an error norm), got {nu!r}")
    a = gains.lambda_steepness
    arg = -a * (nu - gains.nu_T) / (gains.nu_bar_T - gains.nu_T) + 0.5 * a
    arg = min(max(arg, -700.0), 700.0)
    return 1.0 / (1.0 + math.exp(arg))


@dataclass(frozen=True)
class SwitchingOracle:
    gains: Any
    skip_phase2: bool = False

    def next_phase(self, phase, nu, delta_sq):
        if phase == Phase.NORM_ACTIVE and nu < self.gains.nu_T:
            phase = Phase.CLASSICAL if self.skip_phase2 else Phase.ALIGN
        if phase == Phase.ALIGN and delta_sq <= self.gains.delta_T:
            phase = Phase.CLASSICAL
        return phase


def task_kinematics(s, chi_hat, q, q_dot, robot, s_star) -> TaskKinematics:
    """The task quantities of [P] Sec. III-A (the robot provides ``J_C``, ``J_C_dot``)."""
    p = _as_points(s)
    ps = _as_points(s_star)
    c = np.asarray(chi_hat, dtype=np.float64)
    qv = np.asarray(q, dtype=np.float64)
    qd = np.asarray(q_dot, dtype=np.float64)
    J_C = np.asarray(robot.camera_jacobian(qv), dtype=np.float64)
    J_C_dot = np.asarray(robot.camera_jacobian_dot(qv, qd), dtype=np.float64)
    u = J_C @ qd
    L = _interaction_matrix(p, c)
    e = (p - ps).reshape(-1)
    s_dot = _s_dot(p, c, u)
    chi_dot = _f_u(p, c, u)
    L_dot = _interaction_matrix_dot(p, c, s_dot, chi_dot)
    J = L @ J_C
    J_dot = L_dot @ J_C + L @ J_C_dot
    return TaskKinematics(p, c, qd, u, s_dot, e, s_dot.reshape(-1), L, L_dot, J_C, J_C_dot, J,
                          J_dot)


# --------------------------------------------------------------------------- observer
@dataclass(frozen=True)
class ObserverOracle:
    """``ActiveSfMObserver`` in NumPy; ``step`` takes and returns ``(s_hat, chi_hat)``."""

    alpha: float = 1500.0
    h_mode: str = "critical"
    h_min: float = 2.0
    h_const: float = 10.0
    integrator: str = "euler"
    chi_min: float = 0.01
    chi_max: float = 100.0

    def init(self, s, chi_hat0):
        return ObsState(_as_points(s).copy(), np.asarray(chi_hat0, float).copy())

    def gain(self, s: FloatArray, v: FloatArray) -> FloatArray:
        """Per-point scalar gains ``h_i`` with ``H_i = h_i I_2`` (N,)."""
        p = _as_points(s)
        if self.h_mode == "constant":
            return np.full(p.shape[0], self.h_const)
        om = _omega(p, np.asarray(v, dtype=np.float64))
        sig = np.sqrt(np.einsum("ij,ij->i", om, om))
        return np.maximum(self.h_min, 2.0 * np.sqrt(self.alpha) * sig)

    def _field(
        self,
        s_hat: FloatArray,
        chi_hat: FloatArray,
        p: FloatArray,
        u: FloatArray,
        h: FloatArray,
    ) -> tuple[FloatArray, FloatArray]:
        om = _omega(p, u[:3])
        xi = p - s_hat
        sd = _f_m(p, u[3:]) + om * chi_hat[:, None] + h[:, None] * xi
        cd = _f_u(p, chi_hat, u) + self.alpha * np.einsum("ij,ij->i", om, xi)
        return sd, cd

    def step(self, state: ObserverState, s: FloatArray, u: FloatArray, dt: float) -> ObserverState:
        """Advance the observer by ``dt`` with ``(s, u)`` held over the step.

        ``integrator = "euler"``: explicit Euler; ``"rk4"``: classical Runge-Kutta 4 on the
        vector field with the inputs frozen (zero-order hold). The result is projected on
        ``[chi_min, chi_max]``.
        """
        if not (np.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt: must be a finite number > 0, got {dt!r}")
        p = _as_points(s)
        uu = np.asarray(u, float)
        h = self.gain(p, uu[:3])
        s0, c0 = state
        if self.integrator == "euler":
            sd, cd = self._field(s0, c0, p, uu, h)
            s1 = s0 + dt * sd
            c1 = c0 + dt * cd
        else:
            k1s, k1c = self._field(s0, c0, p, uu, h)
            k2s, k2c = self._field(s0 + 0.5 * dt * k1s, c0 + 0.5 * dt * k1c, p, uu, h)
            k3s, k3c = self._field(s0 + 0.5 * dt * k2s, c0 + 0.5 * dt * k2c, p, uu, h)
            k4s, k4c = self._field(s0 + dt * k3s, c0 + dt * k3c, p, uu, h)
            s1 = s0 + dt / 6.0 * (k1s + 2.0 * k2s + 2.0 * k3s + k4s)
            c1 = c0 + dt / 6.0 * (k1c + 2.0 * k2c + 2.0 * k3c + k4c)
        np.clip(c1, self.chi_min, self.chi_max, out=c1)
        return ObsState(s1, c1)


# --------------------------------------------------------------------------- controller
@dataclass(frozen=True)
class ControllerOracle:
    """``SecondOrderController`` in NumPy."""

    gains: Any
    strategy: str = "three_phase"
    skip_phase2: bool = False

    def initial_phase(self):
        return Phase.CLASSICAL if self.strategy == "classical" else Phase.NORM_ACTIVE

    @property
    def switching(self):
        return SwitchingOracle(self.gains, self.skip_phase2)

    def compute(
        self,
        s: ArrayLike,
        chi_hat: ArrayLike,
        q: ArrayLike,
        q_dot: ArrayLike,
        robot: Robot,
        s_star: ArrayLike,
        phase: Phase | int | None = None,
    ) -> ControlOutput:
        """Phase transition then ``q_ddot`` for ``(s, chi_hat, q, q_dot)``.

        ``phase`` is the phase of the previous tick (``None``: :meth:`initial_phase`).
        """
        g = self.gains
        try:
            ph = self.initial_phase() if phase is None else Phase(int(phase))
        except (TypeError, ValueError):
            raise ValueError(f"phase: must be a Phase (1, 2 or 3) or None, got {phase!r}") from None
        tk = task_kinematics(s, chi_hat, q, q_dot, robot, s_star)
        nu = tk.nu
        nu_dot = float(tk.e @ tk.e_dot) / nu if nu > g.eps_nu else 0.0
        delta, delta_sq = alignment(tk)
        if self.strategy == "three_phase":
            ph = self.switching.next_phase(ph, nu, delta_sq)
        lam = switching_lambda(nu, g)
        rho = mu = h = 0.0
        if ph == Phase.CLASSICAL:
            q_ddot = classical_command(tk, g)
            om = _omega(tk.s, tk.u[:3])
            sig2 = float(np.einsum("ij,ij->", om, om))
        else:
            qs, sig2 = active_term(tk, g)
            r_act = qs - g.k_d1 * tk.q_dot
            if self.skip_phase2:
                lam_eff = 1.0
                r = r_act
            else:
                lam_eff = lam
                r = lam * r_act + (1.0 - lam) * r_align(tk, g, delta)
            q_ddot = norm_law(tk, g, r)
            lam = lam_eff
            if g.mu_guard > 0.0:  # the guard (0: off)
                q_e = classical_command(tk, g)
                nu_n, nud_n, J_nu, J_nu_dot = norm_jacobian(tk, g)
                b = -g.k_v * nud_n - g.k_p * nu_n - float(J_nu_dot @ tk.q_dot)
                rho, mu, h = norm_singularity(J_nu, tk.J, b, q_e, g)
                if h >= 1.0:
                    q_ddot, ph = q_e, Phase.CLASSICAL
                elif h > 0.0:
                    q_ddot = (1.0 - h) * q_ddot + h * q_e
        if not np.all(np.isfinite(q_ddot)):
            raise FloatingPointError("controller produced a non-finite q_ddot")
        return ControlOutput(q_ddot, ph, Diagnostics(nu, nu_dot, delta_sq, sig2, lam, int(ph),
                                                     rho, mu, h))


# --------------------------------------------------------------------------- loop
@dataclass(frozen=True)
class LoopOut:
    q_ddot: np.ndarray
    q_dot_cmd: np.ndarray
    diagnostics: Any
    phase: Any
    chi_hat: np.ndarray
    s_bar: np.ndarray
    measured: bool


LoopOutput = LoopOut


class LoopOracle:
    """``ServoLoop`` in NumPy (the shipped implementation before the compiled core)."""

    def __init__(self, robot, s_star, controller, observer, z_hat0=0.2, depth_source="observer",
                 chi_star=None, velocity_feedback="commanded"):
        self.robot = robot
        self.s_star = _as_points(s_star)
        self.n_points = self.s_star.shape[0]
        self.controller = controller
        self.observer = observer
        self.chi_hat0 = 1.0 / np.broadcast_to(np.asarray(z_hat0, float), (self.n_points,))
        self.depth_source = depth_source
        self.chi_star = None if chi_star is None else np.asarray(chi_star, float)
        self.velocity_feedback = velocity_feedback
        self._started = False

    def reset(
        self, t: float, s: ArrayLike, q: ArrayLike, q_dot: ArrayLike | None = None
    ) -> None:
        """Start at ``t`` with the first measurement ``s``, the robot at rest or at ``q_dot``."""
        p = as_points(s, "s", self.n_points)
        self.state: ObserverState = self.observer.init(p, self.chi_hat0)
        self.s_bar = p.copy()
        self.phase = self.controller.initial_phase()
        qd = np.zeros(self.robot.n_dof) if q_dot is None else np.asarray(q_dot, float).copy()
        self.q_dot_cmd = qd
        self.t = float(t)
        self._u_prev = self.robot.camera_jacobian(np.asarray(q, float)) @ qd
        self._q_ddot_prev = np.zeros(self.robot.n_dof)
        self._excite = 0.0
        self._started = True

    def tick(
        self,
        t: float,
        s_meas: ArrayLike | None,
        q: ArrayLike,
        q_dot: ArrayLike,
        chi_true: ArrayLike | None = None,
        meas_delay: float = 0.0,
    ) -> LoopOutput:
        """One control tick at time ``t``.

        1. propagate the observer ([P] Eq. (2)) and the feature predictor from the previous
           tick to ``t`` with the previous inputs, and integrate the velocity command over
           the same interval with the previous acceleration (explicit Euler):
           ``q_dot_cmd(t) = q_dot_cmd(t_prev) + dt q_ddot(t_prev)``;
        2. if ``s_meas`` is given, reset the predictor to it; a measurement captured
           ``meas_delay`` seconds ago is first moved forward over its age with the model
           ``L_s(s, chi_hat) u`` and the current twist (first-order latency compensation);
        3. evaluate the controller on ``(s_bar, chi, q, q_dot)`` and return ``q_ddot(t)``
           with the command ``q_dot_cmd(t)`` that the caller sends from ``t`` on.
        """
        if not self._started:
            if s_meas is None:
                raise ValueError("s_meas: the first tick needs a measurement")
            self.reset(t, s_meas, q, None)
        qv = np.asarray(q, dtype=np.float64)
        qd_meas = np.asarray(q_dot, dtype=np.float64)
        if qd_meas.shape != (self.robot.n_dof,) or not np.all(np.isfinite(qd_meas)):
            raise ValueError(f"q_dot: expected a finite vector of shape ({self.robot.n_dof},)")
        if not (np.isfinite(meas_delay) and meas_delay >= 0.0):
            raise ValueError(f"meas_delay: must be a finite number >= 0, got {meas_delay!r}")
        dt = float(t) - self.t
        if dt < 0.0 or not np.isfinite(dt):
            raise ValueError(f"t: time must not go backwards (t={t}, previous={self.t})")
        # The new state is built in locals and committed only once every input has been
        # accepted, so a tick rejected with ValueError leaves the loop unchanged.
        state, s_bar, q_dot_cmd = self.state, self.s_bar, self.q_dot_cmd
        excite = self._excite
        if dt > 0.0:
            u = self._u_prev
            # the excitation of the estimation-aware switch: alpha sigma^2 / N over dt
            om = s_bar * u[2] - u[:2]
            excite += dt * self.observer.alpha * float(np.sum(om * om)) / self.n_points
            state = self.observer.step(state, s_bar, u, dt)
            s_bar = s_bar + dt * _s_dot(s_bar, state.chi_hat, u)
            # explicit Euler of the velocity command: q_dot_cmd(t) = q_dot_cmd(t-) + dt q_ddot(t-)
            q_dot_cmd = q_dot_cmd + dt * self._q_ddot_prev
        u_now = self.robot.camera_jacobian(qv) @ qd_meas  # measured camera twist
        measured = s_meas is not None
        if measured:
            sm = as_points(s_meas, "s_meas", self.n_points)
            if meas_delay > 0.0:
                sm = sm + meas_delay * _s_dot(sm, state.chi_hat, u_now)
            s_bar = sm.copy()
        if self.depth_source == "observer":
            chi_ctrl = state.chi_hat
        elif self.depth_source == "true":
            if chi_true is None:
                raise ValueError("chi_true: required every tick when depth_source='true'")
            chi_ctrl = as_inverse_depths(chi_true, self.n_points, "chi_true")
        else:
            assert self.chi_star is not None
            chi_ctrl = self.chi_star
        qd_law = q_dot_cmd if self.velocity_feedback == "commanded" else qd_meas
        out = self.controller.compute(
            s_bar, chi_ctrl, qv, qd_law, self.robot, self.s_star, self.phase
        )
        self.state, self.s_bar, self.q_dot_cmd = state, s_bar, q_dot_cmd
        self._excite = excite
        self.phase = out.phase
        self._q_ddot_prev = out.q_ddot
        self.t = float(t)
        self._u_prev = u_now
        return LoopOutput(
            out.q_ddot,
            self.q_dot_cmd.copy(),
            out.diagnostics._replace(excitation=excite),  # the oracle covers the switch off
            out.phase,
            self.state.chi_hat.copy(),
            self.s_bar.copy(),
            measured,
        )


def loop_from(cfg: dict, scene: Any) -> LoopOracle:
    """The NumPy oracle of the loop that ``vsasfm.sim.engines.setup.make_loop`` builds for
    ``cfg`` (same gains, observer, depth source; NumPy kinematics for the Afma6)."""
    from vsasfm.sim.engines.setup import make_loop

    ref = make_loop(cfg, scene)
    ob = ref.observer
    c = ref.controller
    robot = OracleAfma6(scene.robot) if scene.robot.name == "afma6" else scene.robot
    return LoopOracle(robot, scene.s_star, ControllerOracle(c.gains, c.strategy, c.skip_phase2),
                      ObserverOracle(alpha=ob.alpha, h_mode=ob.h_mode, h_min=ob.h_min,
                                     h_const=ob.h_const, integrator=ob.integrator),
                      z_hat0=cfg["scene"]["z_hat0_m"], depth_source=ref.depth_source,
                      chi_star=scene.chi_star, velocity_feedback=ref.velocity_feedback)
