"""Generic inverse kinematics on the :class:`vsasfm.robots.base.Robot` protocol.

:func:`dls_ik` needs only ``camera_pose``, ``camera_jacobian``, ``integrate`` and
``joint_limits``, so it serves any user robot that has no ``inverse_kinematics`` of its own
(the built-in robots have exact ones: the Afma6's closed form, the free camera's
``q_from_pose``).

Choice: damped least squares (Levenberg-Marquardt with a fixed damping, Wampler 1986;
Siciliano et al., *Robotics*, Sec. 3.7) on the body pose error, rather than Gauss-Newton
with a plain pseudo-inverse: near a singularity of ``J_C`` the damped step stays bounded
instead of exploding, at the price of slower convergence there. The error is the one of
``Afma6._pose_error``: ``e = (cR^T (t* - t), theta u(cR^T R*))``, expressed in the camera
frame like the twist ``u = J_C(q) q_dot``, so ``J_C`` is its Jacobian to first order and a
step ``dq`` is applied through ``robot.integrate(q, dq, 1)`` (which handles non-Euclidean
configurations such as a quaternion). Joint limits, when the robot has some, are enforced
by clipping after each step (projected iterations): a solution on a limit is accepted, one
that would need to cross it is not found and reported.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ..geometry import so3_log
from .base import FloatArray, Robot


def pose_error(robot: Robot, q: FloatArray, wMc_target: FloatArray) -> FloatArray:
    """Body error ``e`` (6,) with ``camera_pose(q) exp(e) ~ wMc_target`` to first order."""
    M = robot.camera_pose(q)
    R = M[:3, :3]
    e = np.empty(6)
    e[:3] = R.T @ (wMc_target[:3, 3] - M[:3, 3])
    e[3:] = so3_log(R.T @ wMc_target[:3, :3])
    return e


def dls_ik(
    robot: Robot,
    wMc: ArrayLike,
    q_seed: ArrayLike,
    *,
    damping: float = 1e-3,
    tol: float = 1e-10,
    max_iter: int = 500,
    max_step: float = 0.2,
) -> FloatArray:
    """Configuration ``q`` with ``robot.camera_pose(q) = wMc``, iterated from ``q_seed``.

    ``dq = J^T (J J^T + damping^2 I)^-1 e`` (the damped pseudo-inverse of ``J_C``), scaled
    down to a norm of at most ``max_step`` (m and rad mixed: a trust region that keeps the
    first-order model valid), applied with ``robot.integrate(q, dq, 1)``, clipped to the
    joint limits. Converges to the solution of the seed's basin (the one nearest the seed
    for a seed close to the target pose).

    Raises
    ------
    ValueError
        When ``|e|`` is still above ``tol`` after ``max_iter`` iterations (unreachable pose,
        or reachable only across a joint limit); the message gives the residual.
    """
    target = np.asarray(wMc, dtype=np.float64)
    if target.shape != (4, 4) or not np.all(np.isfinite(target)):
        raise ValueError("wMc must be a finite 4x4 homogeneous matrix")
    q = np.array(q_seed, dtype=np.float64)
    lim = robot.joint_limits()
    lam2 = damping * damping
    err = np.inf
    n = int(getattr(robot, "n_dof", len(q)))
    for _ in range(max_iter):
        e = pose_error(robot, q, target)
        err = float(np.linalg.norm(e))
        if err <= tol:
            return q
        J = np.asarray(robot.camera_jacobian(q), dtype=np.float64)
        if J.shape != (6, n):
            raise ValueError(f"the robot's camera_jacobian(q) has shape {J.shape} (allowed: "
                             f"(6, n_dof) = (6, {n}))")
        if not (np.isfinite(err) and np.all(np.isfinite(J))):
            raise ValueError(f"the robot's camera_pose / camera_jacobian returned non-finite "
                             f"values at q = {np.array2string(q, precision=4)}")
        dq = J.T @ np.linalg.solve(J @ J.T + lam2 * np.eye(J.shape[0]), e)
        step = float(np.linalg.norm(dq))
        if step > max_step:
            dq *= max_step / step
        q = robot.integrate(q, dq, 1.0)
        if lim is not None:
            q = np.clip(q, lim[0], lim[1])
    e = pose_error(robot, q, target)
    err = float(np.linalg.norm(e))
    if err <= tol:
        return q
    raise ValueError(f"dls_ik did not converge within {max_iter} iterations (pose error "
                     f"{err:.3g} > tol {tol:.3g}; unreachable, or only across a joint limit"
                     f"{_where_it_stalled(robot, q, lim)})")


def _where_it_stalled(robot: Robot, q: FloatArray,
                      lim: tuple[FloatArray, FloatArray] | None) -> str:
    """Where the iterations ended, for the message: the joints held at a limit by the
    clipping, and ``sigma_min / sigma_max`` of ``J_C`` there when it is below 1e-2 (a
    singular configuration the damped steps cannot cross)."""
    out = ""
    if lim is not None:
        at = np.flatnonzero((q <= lim[0]) | (q >= lim[1]))
        if at.size:
            names = getattr(robot, "joint_names", None)
            which = [names[i] for i in at] if names is not None else at.tolist()
            out += f"; stopped with joint(s) {which} at their limits"
    try:
        sv = np.linalg.svd(np.asarray(robot.camera_jacobian(q)), compute_uv=False)
    except (np.linalg.LinAlgError, ValueError):
        return out
    ratio = float(sv[-1] / sv[0]) if sv.size and sv[0] > 0.0 else 0.0
    if sv.size < 6:
        out += (f"; the robot has {sv.size} joint(s) driving the camera, fewer than the 6 "
                "a pose needs")
    elif ratio < 1e-2:
        out += (f"; stopped near a singular configuration (J_C sigma_min / sigma_max = "
                f"{ratio:.2g})")
    return out
