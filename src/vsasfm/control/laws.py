"""Second-order IBVS laws of [P] Sec. III-B, the active term (8) and the null-space vectors.

Symbols (``N`` points, ``m = 2N`` features, ``n`` joint velocities):

- ``e = s - s*`` (m,), ``J = L_s(s, chi_hat) J_C(q)`` (m x n), ``e_dot = J q_dot``;
- ``J_dot = L_s_dot J_C + L_s J_C_dot`` with ``L_s_dot`` evaluated on
  ``s_dot = e_dot`` and ``chi_hat_dot = f_u(s, chi_hat, u)`` (the model rate of the
  depths along the current motion, [P] Eq. (1), evaluated on the estimate);
- ``nu = |e|``, ``J_nu = e^T J / nu`` (1 x n), ``nu_dot = J_nu q_dot``,
  ``J_nu_dot = (e_dot^T J + e^T J_dot) / nu - nu_dot J_nu / nu`` (derived by
  differentiating ``e^T J / |e|``; checked by finite differences in the tests).

All functions are pure: they take a :class:`TaskKinematics` and gains, return arrays. Their
bodies are the compiled kernels of :mod:`vsasfm.core.kernels` (the one implementation of each
formula, which the loop and the simulator run); this module validates and names them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..core import kernels as K
from ..core.pack import robot_kind
from ..features.points import FloatArray, as_inverse_depths, as_points
from ..robots.base import Robot
from .gains import ActiveTerm, Gains, pack_gains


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


def _c(a: ArrayLike) -> FloatArray:
    """A C-contiguous, writable float64 array (the kernels' argument type)."""
    arr = np.ascontiguousarray(a, dtype=np.float64)
    return arr if arr.flags.writeable else arr.copy()


def task_inputs(
    s: ArrayLike, chi_hat: ArrayLike, q: ArrayLike, q_dot: ArrayLike, robot: Robot,
    s_star: ArrayLike,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """Validated ``(s (N, 2), s* (N, 2), chi_hat (N,), q_dot (n,), J_C, J_C_dot (6 x n))``.

    Raises ``ValueError`` naming the argument on wrong shapes, NaN or non-positive depth.
    """
    p = as_points(s, "s")
    n_pts = p.shape[0]
    ps = as_points(s_star, "s_star", n_pts)
    c = as_inverse_depths(chi_hat, n_pts, "chi_hat")
    qv = np.asarray(q, dtype=np.float64)
    if qv.shape != (robot.nq,) or not np.all(np.isfinite(qv)):
        raise ValueError(f"q: expected a finite vector of shape ({robot.nq},), got {qv.shape}")
    qd = np.asarray(q_dot, dtype=np.float64)
    if qd.shape != (robot.n_dof,) or not np.all(np.isfinite(qd)):
        raise ValueError(
            f"q_dot: expected a finite vector of shape ({robot.n_dof},), got {qd.shape}"
        )
    JC = _c(robot.camera_jacobian(qv))
    JCd = _c(robot.camera_jacobian_dot(qv, qd))
    for name, a in (("J_C", JC), ("J_C_dot", JCd)):
        if a.shape != (6, robot.n_dof) or not np.all(np.isfinite(a)):
            raise ValueError(f"{name}: the robot returned a non-finite matrix or shape "
                             f"{a.shape} instead of (6, {robot.n_dof})")
    return _c(p), _c(ps), _c(c), _c(qd), JC, JCd


def task_kinematics(
    s: ArrayLike,
    chi_hat: ArrayLike,
    q: ArrayLike,
    q_dot: ArrayLike,
    robot: Robot,
    s_star: ArrayLike,
) -> TaskKinematics:
    """Evaluate the task quantities of [P] Sec. III-A on ``(s, chi_hat, q, q_dot)``
    (:func:`vsasfm.core.kernels.task_kinematics_into`).

    Raises ``ValueError`` naming the argument on wrong shapes, NaN or non-positive depth.
    """
    p, ps, c, qd, JC, JCd = task_inputs(s, chi_hat, q, q_dot, robot, s_star)
    N, n = p.shape[0], qd.shape[0]
    m = 2 * N
    L, Ld, J, Jd = np.empty((m, 6)), np.empty((m, 6)), np.empty((m, n)), np.empty((m, n))
    e, ed, chid, u = np.empty(m), np.empty(m), np.empty(N), np.empty(6)
    K.task_kinematics_into(p, c, qd, ps, JC, JCd, robot_kind(robot) == K.ROBOT_FREE, L, Ld, J,
                           Jd, e, ed, chid, u)
    return TaskKinematics(p, c, qd, u, ed.reshape(N, 2), e, ed, L, Ld, JC, JCd, J, Jd)


def _pinv_ws(m: int, n: int) -> tuple[FloatArray, ...]:
    return (np.empty((m, n)), np.empty(m), np.empty(m), np.empty(m), np.empty((n, n)),
            np.empty((n, n)))


# ----------------------------------------------------------------------------- (9)
def classical_law(tk: TaskKinematics, gains: Gains) -> FloatArray:
    """[P] Eq. (9): ``q_ddot = J^+ (-k_v e_dot - k_p e - J_dot q_dot)``.

    ``J^+`` is the pseudo-inverse with singular values below ``pinv_rcond * s_max``
    discarded (ViSP's convention), so a rank-deficient ``J`` (degenerate point
    configuration) gives the minimum-norm least-squares acceleration, never NaN.
    """
    m, n = tk.J.shape
    QA, rhs, qb, qv, Rinv, V = _pinv_ws(m, n)
    out = np.empty(n)
    K.classical_law_into(tk.J, tk.J_dot, tk.e, tk.e_dot, tk.q_dot, gains.packed, QA, rhs, qb,
                         qv, Rinv, V, out)
    return out


# ----------------------------------------------------------------------------- (10)
def norm_jacobian(tk: TaskKinematics, gains: Gains) -> tuple[float, float, FloatArray, FloatArray]:
    """``(nu, nu_dot, J_nu (n,), J_nu_dot (n,))`` of the error-norm task ([P] Sec. III-B).

    ``J_nu = e^T J / nu``, ``J_nu_dot = (e_dot^T J + e^T J_dot) / nu - nu_dot J_nu / nu``. At
    ``nu < eps_nu`` the gradient of ``|e|`` is undefined: ``J_nu = J_nu_dot = 0`` is
    returned (the norm task is dropped; (10) then reduces to its null-space term).
    """
    n = tk.q_dot.shape[0]
    nu = tk.nu
    Jnu, Jnud, eJ = np.empty(n), np.empty(n), np.empty(n)
    nu_dot = K.norm_jacobian_into(tk.e, tk.e_dot, tk.J, tk.J_dot, tk.q_dot, nu, gains.packed,
                                  Jnu, Jnud, eJ)
    return nu, float(nu_dot), Jnu, Jnud


def norm_pinv_projector(J_nu: FloatArray, gains: Gains) -> tuple[FloatArray, FloatArray]:
    """``(J_nu^+ (n,), P_nu (n x n))`` of [P] Eq. (10).

    Exact formulas ``J_nu^+ = J_nu^T / |J_nu|^2`` (equal to the paper's
    ``|e| J^T e / (e^T J J^T e)``) and ``P_nu = I - J_nu^T J_nu / |J_nu|^2``.

    Singularity (``e -> 0`` or ``e in Ker J^T``, i.e. ``|J_nu|^2 -> 0``): the denominator
    is floored at ``eps_norm``. Below it ``J_nu^+`` is a damped inverse that vanishes with
    ``J_nu`` and ``P_nu`` tends continuously to the identity, so no NaN or blow-up occurs;
    above it both are exact and ``J_nu P_nu = 0``.
    """
    Jn = _c(J_nu)
    n = Jn.shape[0]
    P = np.empty((n, n))
    den = K.norm_projector_into(Jn, gains.packed, P)
    return Jn / den, P


def norm_law(tk: TaskKinematics, gains: Gains, r: FloatArray) -> FloatArray:
    """[P] Eq. (10): ``J_nu^+ (-k_v nu_dot - k_p nu - J_nu_dot q_dot) + P_nu r``."""
    nu, nu_dot, J_nu, J_nu_dot = norm_jacobian(tk, gains)
    n = J_nu.shape[0]
    out = np.empty(n)
    K.norm_law_into(J_nu, J_nu_dot, tk.q_dot, nu, nu_dot, _c(r), gains.packed,
                    np.empty((n, n)), out)
    return out


# ----------------------------------------------------------------------------- (8)
def active_term(tk: TaskKinematics, gains: Gains) -> tuple[FloatArray, float]:
    """[P] Eq. (8) summed over the points (Sec. IV); returns ``(q_ddot_sigma, sigma^2)``.

    With ``A = (sum_i J_v,i) J_C,v`` (1 x n, ``J_C,v`` the linear-velocity rows of ``J_C``)
    and ``b = sum_i (J_v,i J_C_dot,v q_dot + J_s,i s_dot_i)``::

        q_ddot_sigma = k_sigma A^T - A^+ b,      A^+ = A^T / |A|^2

    so that ``d/dt sigma^2 = A q_ddot + b = k_sigma |A|^2 >= 0`` ([P] Eq. (7)).

    Singularity: ``A = 0`` whenever the camera does not translate (``v = 0``: how every
    run starts) since ``J_v`` is linear in ``v``; ``b`` vanishes with it. ``|A|^2`` is
    floored at ``eps_norm`` so that ``A^+ b`` goes continuously to 0, never NaN.
    """
    n = tk.q_dot.shape[0]
    out = np.empty(n)
    sig2 = K.active_term_into(tk.s, tk.u, tk.e_dot, tk.J_C, tk.J_C_dot, tk.q_dot, gains.packed,
                              np.empty(n), out)
    return out, float(sig2)


# ----------------------------------------------------------------------------- r vectors
def r_active(tk: TaskKinematics, gains: Gains, active: ActiveTerm | None = None) -> FloatArray:
    """[P] Eq. (11): ``r = q_ddot_sigma - k_d1 q_dot``, with the active term of ``active``
    (default: (8) as printed) exactly as the compiled controller computes it
    (:func:`vsasfm.core.terms.active_r_into`): (8) (``"paper"``, :func:`active_term`), the
    normalized gradient, or the constant-speed strategy's own command."""
    out = np.empty(tk.q_dot.shape[0])
    g = gains.packed if active is None else pack_gains(gains, active)
    K.active_r(_c(tk.s), _c(tk.u), _c(tk.e_dot), _c(tk.J_C), _c(tk.J_C_dot), _c(tk.q_dot),
               g, out)
    return out


def alignment(tk: TaskKinematics) -> tuple[FloatArray, float]:
    """``delta = P_e e_dot`` and ``delta^T delta`` ([P] Sec. III-C), ``P_e = I - e e^T/e^T e``.

    At ``e = 0`` the direction of ``e`` is undefined; ``P_e = I`` is used (``delta = e_dot``).
    """
    ee, eed = K.error_products(tk.e, tk.e_dot)
    delta = np.empty_like(tk.e)
    dsq = K.alignment_into(tk.e, tk.e_dot, ee, eed, delta)
    return delta, float(dsq)


def r_align(tk: TaskKinematics, gains: Gains, delta: FloatArray | None = None) -> FloatArray:
    """[P] Eq. (15): ``r = -k_d2 J^T P_e J q_dot = -k_d2 J^T delta``.

    ``delta`` may be passed when :func:`alignment` was already evaluated on ``tk``.
    """
    if delta is None:
        delta, _ = alignment(tk)
    out = np.empty(tk.J.shape[1])
    K.r_align_into(tk.J, _c(delta), gains.k_d2, out)
    return out


def r_blend(tk: TaskKinematics, gains: Gains, lam: float) -> FloatArray:
    """[P] Eq. (16): ``lambda (q_ddot_sigma - k_d1 q_dot) - (1 - lambda) k_d2 J^T P_e J q_dot``."""
    return lam * r_active(tk, gains) + (1.0 - lam) * r_align(tk, gains)


# ----------------------------------------------------------------------------- (5)
def first_order_law(
    s: ArrayLike,
    chi_hat: ArrayLike,
    q: ArrayLike,
    robot: Robot,
    s_star: ArrayLike,
    lam: float = 0.5,
    r: ArrayLike | None = None,
    rcond: float = 1e-6,
) -> FloatArray:
    """[P] Eq. (5), the velocity-level baseline: ``q_dot = -lam J^+ e + (I - J^+ J) r``.

    With ``robot = FreeCamera()`` and ``r = None`` this is ViSP's
    ``vpServo::computeControlLaw()`` (EYEINHAND_CAMERA, current interaction matrix).
    """
    if not (np.isfinite(lam) and lam > 0.0):
        raise ValueError(f"lam: must be a finite number > 0, got {lam!r}")
    n = robot.n_dof
    tk = task_kinematics(s, chi_hat, q, np.zeros(n), robot, s_star)
    m = tk.J.shape[0]
    QA, rhs, qb, qv, Rinv, V = _pinv_ws(m, n)
    q_dot = np.empty(n)
    K.pinv_solve_ws(tk.J, _c(-lam * tk.e), rcond, QA, qb, qv, Rinv, V, q_dot)
    if r is not None:
        rv = np.asarray(r, dtype=np.float64)
        if rv.shape != (n,) or not np.all(np.isfinite(rv)):
            raise ValueError(f"r: expected a finite vector of shape ({n},), got {rv.shape}")
        K.add_null_space_into(tk.J, _c(rv), rcond, QA, rhs, qb, qv, Rinv, V, np.empty(n),
                              q_dot)
    return q_dot
