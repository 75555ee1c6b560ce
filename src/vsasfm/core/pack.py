"""Packed parameter vectors of the kernels, from the frozen parameter objects.

Duck-typed on purpose (this module is the lowest floor and imports no other part of
vsasfm): a gains object has the fields of :class:`vsasfm.control.gains.Gains`, an observer
those of :class:`vsasfm.estimation.observer.ActiveSfMObserver`, a robot is an
:class:`vsasfm.robots.Afma6`, a :class:`vsasfm.robots.FreeCamera` (compiled kinematics) or
anything else satisfying the ``Robot`` protocol (kinematics given per tick).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from . import kernels as K


def robot_kind(robot: Any) -> int:
    """``ROBOT_AFMA6`` / ``ROBOT_FREE`` for the robots with compiled kinematics, else
    ``ROBOT_GIVEN`` (the loop calls the robot's own ``camera_jacobian*`` methods)."""
    compiled = getattr(robot, "compiled_kind", None)
    if compiled == "afma6":
        return K.ROBOT_AFMA6
    if compiled == "free":
        return K.ROBOT_FREE
    return K.ROBOT_GIVEN


def pack_robot(robot: Any) -> np.ndarray:
    """Packed robot vector ``rp`` (:data:`kernels.R_SIZE`)."""
    rp = np.zeros(K.R_SIZE)
    kind = robot_kind(robot)
    rp[K.R_KIND] = kind
    if kind == K.ROBOT_AFMA6:
        rp[K.R_COUPL] = robot.coupl_56
        rp[K.R_LONG] = robot.long_56
        rp[K.R_CVE:K.R_CVE + 36] = np.asarray(robot.cVe(), dtype=np.float64).ravel()
        rp[K.R_EMC:K.R_EMC + 16] = np.asarray(robot.eMc, dtype=np.float64).ravel()
        rp[K.R_QMIN:K.R_QMIN + 6] = robot.q_min
        rp[K.R_QMAX:K.R_QMAX + 6] = robot.q_max
    return rp


#: ``active.strategy`` names -> kernel codes (:func:`vsasfm.core.kernels.active_r_into`)
ACTIVE_STRATEGIES = {"paper": K.ACTIVE_PAPER, "normalized": K.ACTIVE_NORMALIZED,
                     "constant_speed": K.ACTIVE_CONSTANT_SPEED}


def pack_gains(gains: Any, active: Any, switch: Any, image: Any) -> np.ndarray:
    """Packed gains ``g`` (:data:`kernels.G_SIZE`) of a :class:`vsasfm.control.gains.Gains`
    and the controller's choices beside them: an :class:`~vsasfm.control.gains.ActiveTerm`,
    an :class:`~vsasfm.control.gains.EstimationAwareSwitch` and
    :class:`~vsasfm.control.gains.ImageBounds` (their defaults are the only ones: none are
    repeated here)."""
    g = np.empty(K.G_SIZE)
    g[K.G_KP] = gains.k_p
    g[K.G_KV] = gains.k_v
    g[K.G_KD1] = gains.k_d1
    g[K.G_KD2] = gains.k_d2
    g[K.G_KSIGMA] = gains.k_sigma
    g[K.G_NUT] = gains.nu_T
    g[K.G_NUBART] = gains.nu_bar_T
    g[K.G_DELTAT] = gains.delta_T
    g[K.G_STEEP] = gains.lambda_steepness
    g[K.G_EPSNORM] = gains.eps_norm
    g[K.G_EPSNU] = gains.eps_nu
    g[K.G_RCOND] = gains.pinv_rcond
    g[K.G_MUG] = gains.mu_guard
    g[K.G_MUGW] = gains.mu_guard_width
    g[K.G_ASTRAT] = ACTIVE_STRATEGIES[active.strategy]
    g[K.G_SPEED] = gains.speed_mps
    g[K.G_SPEEDK] = gains.speed_gain
    g[K.G_EAW] = 1.0 if switch.enabled else 0.0
    g[K.G_EAMIN] = gains.excitation_efolds
    g[K.G_EAFADE] = gains.excitation_fade
    g[K.G_MULATCH] = gains.mu_guard_latch
    g[K.G_EANU] = gains.explore_nu
    g[K.G_XLO], g[K.G_XHI], g[K.G_YLO], g[K.G_YHI] = image.x_lo, image.x_hi, image.y_lo, image.y_hi
    g[K.G_VISM] = gains.visibility_margin
    g[K.G_TURN] = gains.explore_turn_rate
    g[K.G_CBW] = gains.centroid_bandwidth
    g[K.G_FADET] = gains.fade_time_s
    g[K.G_ESPEED] = gains.explore_speed_mps
    g[K.G_EARATE] = gains.explore_rate_fraction
    return g


def pack_observer(observer: Any) -> tuple[np.ndarray, int, int]:
    """``(op, h_mode, integrator)`` of an observer."""
    op = np.empty(K.O_SIZE)
    op[K.O_ALPHA] = observer.alpha
    op[K.O_HMIN] = observer.h_min
    op[K.O_HCONST] = observer.h_const
    op[K.O_CHIMIN] = observer.chi_min
    op[K.O_CHIMAX] = observer.chi_max
    h_mode = K.H_CONSTANT if observer.h_mode == "constant" else K.H_CRITICAL
    integ = K.INT_RK4 if observer.integrator == "rk4" else K.INT_EULER
    return op, h_mode, integ


def strategy_code(controller: Any) -> tuple[int, bool]:
    """``(strategy, skip_phase2)`` codes of a controller."""
    strat = K.STRAT_CLASSICAL if controller.strategy == "classical" else K.STRAT_THREE_PHASE
    return strat, bool(controller.skip_phase2)


_DEPTH = {"observer": K.DEPTH_OBSERVER, "true": K.DEPTH_TRUE, "desired": K.DEPTH_DESIRED}


def _joint_limit_vector(robot: Any, method: str) -> np.ndarray | None:
    """The robot's limits (n,) from its optional ``method()``, ``None`` when it has none;
    checked: shape (n,), values > 0 (inf for none)."""
    fn = getattr(robot, method, None)
    v = fn() if callable(fn) else None
    if v is None:
        return None
    v = np.asarray(v, dtype=np.float64)
    if v.shape != (robot.n_dof,) or not np.all(v > 0.0):
        raise ValueError(f"robot.{method}(): expected ({robot.n_dof},) values > 0 "
                         f"(inf for none), got {v!r}")
    return v


def velocity_limits(robot: Any) -> np.ndarray | None:
    """The robot's joint velocity limits (n,) from its optional ``velocity_limits()`` method,
    ``None`` when it has none (the free camera, a user's robot without the method)."""
    return _joint_limit_vector(robot, "velocity_limits")


def acceleration_limits(robot: Any) -> np.ndarray | None:
    """The robot's joint acceleration limits (n,) from its optional ``acceleration_limits()``
    method, ``None`` when it has none (the free camera, a user's robot without the method)."""
    return _joint_limit_vector(robot, "acceleration_limits")


def position_limits(robot: Any) -> tuple[np.ndarray, np.ndarray]:
    """``(q_min, q_max)`` (n,) of a joint-space robot (``nq == n_dof``), ``-inf, inf`` for a
    robot without limits or whose configuration is not its joint vector (the free camera)."""
    n = int(robot.n_dof)
    lim = robot.joint_limits() if int(robot.nq) == n else None
    if lim is None:
        return np.full(n, -np.inf), np.full(n, np.inf)
    return (np.asarray(lim[0], dtype=np.float64).reshape(n),
            np.asarray(lim[1], dtype=np.float64).reshape(n))


def pack_loop(controller: Any, observer: Any, robot: Any, depth_source: str,
              velocity_feedback: str, s_star: np.ndarray, chi_star: np.ndarray | None,
              chi_hat0: np.ndarray, velocity_limits_on: bool = True,
              acceleration_limits_on: bool = True, avoidance: Any = None) -> np.ndarray:
    """Loop constants ``cst`` of :func:`kernels.loop_tick`
    (:data:`~vsasfm.core.layout.LOOP_CONSTANTS`).

    ``avoidance``: ``None`` (no joint-limit avoidance) or an object with ``k_jl``, ``rho``,
    ``rho1`` (:class:`vsasfm.control.limits.JointLimitAvoidance`)."""
    N = s_star.shape[0]
    n = int(robot.n_dof)
    cst = np.zeros(K.LOOP_CONSTANTS.size(N, n))
    c = K.LOOP_CONSTANTS.views(cst, N, n)
    c.g[:] = pack_gains(controller.gains, controller.active, controller.switch, controller.image)
    op, h_mode, integ = pack_observer(observer)
    c.op[:] = op
    strat, skip2 = strategy_code(controller)
    c.strategy[0] = strat
    c.skip2[0] = float(skip2)
    c.h_mode[0] = h_mode
    c.integrator[0] = integ
    c.depth[0] = _DEPTH[depth_source]
    c.velocity_feedback[0] = (K.VELFB_MEASURED if velocity_feedback == "measured"
                              else K.VELFB_COMMANDED)
    c.n_points[0] = N
    c.n_dof[0] = n
    c.rp[:] = pack_robot(robot)
    c.s_star[:] = np.asarray(s_star, dtype=np.float64).reshape(N, 2)
    c.chi_star[:] = 1.0 if chi_star is None else chi_star
    c.chi_hat0[:] = chi_hat0
    vmax = velocity_limits(robot) if velocity_limits_on else None
    c.velocity_limits[0] = 0.0 if vmax is None or not np.any(np.isfinite(vmax)) else 1.0
    c.vmax[:] = np.inf if vmax is None else vmax
    amax = acceleration_limits(robot) if acceleration_limits_on else None
    c.acceleration_limits[0] = 0.0 if amax is None or not np.any(np.isfinite(amax)) else 1.0
    c.lims[0] = np.inf if amax is None else amax
    lo, hi = position_limits(robot)
    c.lims[1] = lo
    c.lims[2] = hi
    if avoidance is not None and np.any(np.isfinite(lo) & np.isfinite(hi)):
        c.jl[:] = (float(avoidance.k_jl), float(avoidance.rho), float(avoidance.rho1))
    return cst


__all__ = ["ACTIVE_STRATEGIES", "acceleration_limits", "pack_gains", "pack_loop", "pack_observer",
           "pack_robot", "position_limits", "robot_kind", "strategy_code"]
