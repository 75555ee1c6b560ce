"""The object a user drops into their robot's 1 kHz loop: observer + controller + integrator.

:class:`ServoLoop` is built from the controller (gains, strategy), the observer, the robot
model and the desired features ``s*``. Every control tick the user calls
:meth:`ServoLoop.tick` with the time, the measured features (or ``None`` between two camera
frames), ``q`` and ``q_dot``; it returns the joint acceleration ``q_ddot`` of [P] Eq.
(9)/(10), the velocity command obtained by integrating it (the robot "only accepts velocity
commands", [P] Sec. IV) and the diagnostics. The simulator uses the very same object.

Between camera frames (multi-rate, [P] Sec. IV: controller at 1 kHz, camera at 30 fps)
-------------------------------------------------------------------------------------
The loop keeps a *feature predictor* ``s_bar``. When a measurement arrives, ``s_bar`` is
reset to it; between frames it is propagated with the model of [P] Eq. (1) evaluated on the
current estimate, ``s_bar_dot = L_s(s_bar, chi_hat) u`` with ``u = J_C(q) q_dot`` the
measured camera twist. Both the observer (as its input ``s``) and the controller use
``s_bar``. Why: holding the last measurement would feed the controller a feature that is up
to 33 ms stale and would make the observer's innovation ``xi = s - s_hat`` grow between
frames from the staleness alone, which the ``alpha Omega xi`` term would misread as depth
error. With the predictor, between frames ``xi`` only decays (``xi_dot = -H xi``), and all
the depth information enters at the frames, through the prediction error of ``s_bar``.
A measurement captured ``meas_delay`` seconds before it arrives is moved forward over its age
with the same model (first-order latency compensation).

Velocity used by the law
------------------------
``velocity_feedback = "commanded"`` (default) evaluates the law on the integrated command
``q_dot_cmd`` (the state of the double integrator that (9)/(10) shape; a velocity-controlled
robot tracks it, with the 10 ms zero-order hold of a 100 Hz link);
``"measured"`` uses the ``q_dot`` passed in. The observer always uses the measured
``q_dot`` since it must see the camera motion that actually happened.

The compiled step
-----------------
:meth:`ServoLoop.tick` validates the shapes of its inputs and calls one compiled kernel,
:func:`vsasfm.core.kernels.loop_tick` (observer, predictor, command integration and the
controller of :mod:`vsasfm.control`, with ``J_C``, ``J_C_dot`` of the Afma6 or the free camera
compiled too), the very step the simulator engines run. The state lives in flat arrays
(pinocchio's Model/Data split: the frozen configuration is the controller, observer and
robot; :attr:`ServoLoop.state_vector` is the data). For a robot whose kinematics are not
compiled (a user's class satisfying :class:`vsasfm.robots.base.Robot`, or a URDF through
another library), ``J_C(q)`` and ``J_C_dot(q, q_dot_law)`` are taken from the robot each tick,
or from the caller: ``tick(..., J_C=..., J_C_dot=...)`` (as ViSP's ``vpServo::set_eJe``), with
``J_C_dot`` evaluated along :meth:`ServoLoop.law_velocity`.

``tick(..., reuse=True)`` returns views of the loop's output buffer (overwritten by the next
tick) instead of fresh copies: no array is allocated per tick.
"""

from __future__ import annotations

import logging
from typing import Literal, NamedTuple, overload

import numpy as np
from numpy.typing import ArrayLike

from .control.controller import Diagnostics, SecondOrderController
from .control.limits import JointLimitAvoidance
from .control.switching import PHASES, Phase
from .core import kernels as K
from .core.boxqp import limit_qp_workspace_size
from .core.limitstep import loop_limit_step
from .core.pack import pack_loop, robot_kind
from .errors import NumericalFault
from .estimation.observer import ActiveSfMObserver, ObserverState
from .features.points import FloatArray, as_inverse_depths, as_points
from .robots.base import Robot

_log = logging.getLogger("vsasfm")

DepthSource = Literal["observer", "true", "desired"]


class LoopOutput(NamedTuple):
    """What one tick returns."""

    q_ddot: FloatArray  # (n,) joint acceleration of (9)/(10)
    q_dot_cmd: FloatArray  # (n,) integrated velocity command to send
    diagnostics: Diagnostics
    phase: Phase
    chi_hat: FloatArray  # (N,) observer estimate
    s_bar: FloatArray  # (N, 2) features used this tick (measured or predicted)
    measured: bool


class LoopView:
    """The output of ``ServoLoop.tick(..., reuse=True)``: the fields of :class:`LoopOutput` as
    views of the loop's output buffer, updated in place by every tick. Nothing is allocated
    per tick; copy what must outlive the next tick. ``diagnostics`` builds a
    :class:`Diagnostics` on access."""

    __slots__ = ("_d", "chi_hat", "measured", "q_ddot", "q_dot_cmd", "s_bar")

    def __init__(self, q_ddot: FloatArray, q_dot_cmd: FloatArray, chi_hat: FloatArray,
                 s_bar: FloatArray, diag: FloatArray) -> None:
        self.q_ddot = q_ddot
        self.q_dot_cmd = q_dot_cmd
        self.chi_hat = chi_hat
        self.s_bar = s_bar
        self._d = diag
        self.measured = False

    @property
    def diagnostics(self) -> Diagnostics:
        return Diagnostics.from_vector(self._d)

    @property
    def phase(self) -> Phase:
        return PHASES[int(self._d[5])]

    @property
    def diag_vector(self) -> FloatArray:
        """The diagnostics as the kernels' vector (offsets ``vsasfm.core.kernels.D_*``), a
        view."""
        return self._d


class _NoLimits:
    """A robot without ``joint_limits()`` (or ``nq``) seen as one without limits by the
    packing of the loop's constants; every other attribute is the robot's."""

    def __init__(self, robot: object) -> None:
        self._robot = robot
        self.nq = getattr(robot, "nq", getattr(robot, "n_dof", 0))

    def joint_limits(self) -> None:
        return None

    def __getattr__(self, name: str) -> object:
        return getattr(self._robot, name)


def _with_limits(robot: Robot) -> Robot:
    """``robot``, or a :class:`_NoLimits` view of it when it lacks ``joint_limits``/``nq``."""
    if callable(getattr(robot, "joint_limits", None)) and hasattr(robot, "nq"):
        return robot
    return _NoLimits(robot)  # type: ignore[return-value]


_MESSAGES = {
    K.LS_NONFINITE_QDOT: "q_dot: expected a finite vector of shape ({n},)",
    K.LS_NONFINITE_Q: "q: expected a finite vector of shape ({nq},)",
    K.LS_BAD_TIME: "t: time must not go backwards (t={t}, previous={t_prev})",
}


def _has_joint_limits(robot: Robot) -> bool:
    """Whether ``robot`` has a finite joint limit (the free camera has none)."""
    if robot_kind(robot) == K.ROBOT_FREE:
        return False
    lim = getattr(robot, "joint_limits", None)
    got = lim() if callable(lim) else None
    if got is None:
        return False
    lo, hi = (np.asarray(x, dtype=np.float64) for x in got)
    return bool(np.any(np.isfinite(lo)) or np.any(np.isfinite(hi)))


class ServoLoop:
    """IBVS + active SfM, one tick at a time ([P] Sec. III-IV).

    Parameters
    ----------
    robot : Robot
        Kinematic model (``J_C``, ``J_C_dot``); compiled for :class:`~vsasfm.robots.Afma6` and
        :class:`~vsasfm.robots.FreeCamera`, called per tick for any other class.
    s_star : (N, 2) desired features (N >= 1).
    controller : SecondOrderController
    observer : ActiveSfMObserver
    z_hat0 : float or (N,)
        Initial depth estimate (m), [P] Sec. IV uses 0.2 m.
    depth_source : {"observer", "true", "desired"}
        Inverse depths used by the controller: the observer's ``chi_hat`` (cases 1, 2),
        the true ``chi`` passed to :meth:`tick` (case 0), or ``chi_star`` (case 3).
    chi_star : (N,) inverse depths at the desired pose (needed for ``"desired"``).
    velocity_feedback : {"commanded", "measured"}
    velocity_limits : bool
        Scale the integrated command uniformly into the robot's joint velocity limits
        (``robot.velocity_limits()``, when it has them; ViSP's ``saturateVelocities``).
    acceleration_limits : bool
        Scale ``q_ddot`` uniformly into the robot's joint acceleration limits
        (``robot.acceleration_limits()``, when it has them).
    joint_limit_avoidance : JointLimitAvoidance, None or "profile"
        The joint-limit avoidance in the null space of (10)
        (:func:`vsasfm.core.kernels.joint_limit_term_into`; needs ``q`` at each tick and a
        robot with finite ``joint_limits()``); ``None``: none; ``"profile"`` (default):
        the profile's (robust: on for a robot with finite joint limits; paper: none).
    hard_limits : bool or None
        Hard joint limits: law (9) under the robot's position, velocity and acceleration
        limits, the QP of ``control.limits = "qp"`` (:mod:`vsasfm.control.qp`, compiled:
        :mod:`vsasfm.core.limitstep`), applied at each tick to the acceleration the tick
        integrates, with the ``q`` passed in; ``None`` (default): the profile's (robust: on
        for a robot with finite joint limits; paper: off).
    limit_margin : float
        The QP's position bounds are the joint limits moved inwards by this fraction of
        each range (``control.qp_margin``).
    control_period, command_period : float or None
        The QP's tick ``dt`` (``None``: the time since the previous tick) and the command
        hold (s; the braking bound of a joint without an acceleration limit).
    profile : {"robust", "paper"}
        Where ``controller``, ``joint_limit_avoidance`` and ``hard_limits`` are left at
        their defaults: the robust profile (:mod:`vsasfm.sim.profiles`: the
        estimation-aware switch, the avoidance, hard limits) or the paper's strategy as
        printed.
    """

    def __init__(
        self,
        robot: Robot,
        s_star: ArrayLike,
        controller: SecondOrderController | None = None,
        observer: ActiveSfMObserver | None = None,
        z_hat0: float | ArrayLike = 0.2,
        depth_source: DepthSource = "observer",
        chi_star: ArrayLike | None = None,
        velocity_feedback: Literal["commanded", "measured"] = "commanded",
        velocity_limits: bool = True,
        acceleration_limits: bool = True,
        joint_limit_avoidance: JointLimitAvoidance | None | Literal["profile"] = "profile",
        hard_limits: bool | None = None,
        limit_margin: float = 0.01,
        control_period: float | None = None,
        command_period: float = 0.01,
        profile: Literal["robust", "paper"] = "robust",
    ) -> None:
        if profile not in ("robust", "paper"):
            raise ValueError(f"profile: must be 'robust' or 'paper', got {profile!r}")
        robust = profile == "robust"
        limited = _has_joint_limits(robot)
        if controller is None and robust:
            from .control.gains import EstimationAwareSwitch

            controller = SecondOrderController(switch=EstimationAwareSwitch(enabled=True))
        if isinstance(joint_limit_avoidance, str):
            if joint_limit_avoidance != "profile":
                raise ValueError("joint_limit_avoidance: a JointLimitAvoidance, None or "
                                 f"'profile', got {joint_limit_avoidance!r}")
            joint_limit_avoidance = JointLimitAvoidance() if robust and limited else None
        if hard_limits is None:
            hard_limits = robust and limited
        if not 0.0 <= float(limit_margin) < 0.5:
            raise ValueError(f"limit_margin: must be >= 0 and < 0.5, got {limit_margin!r}")
        if control_period is not None and not float(control_period) > 0.0:
            raise ValueError(f"control_period: must be > 0 (s), got {control_period!r}")
        if not float(command_period) > 0.0:
            raise ValueError(f"command_period: must be > 0 (s), got {command_period!r}")
        self.profile = profile
        # the smallest robot: ``name`` and ``n_dof`` (``nq`` defaults to ``n_dof``) when the
        # caller passes J_C and J_C_dot to every tick; limits are optional
        for name in ("n_dof", "nq"):
            v = getattr(robot, name, getattr(robot, "n_dof", None))
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"robot.{name}: must be an integer >= 1, got {v!r}")
        self.robot = robot
        self.s_star = np.ascontiguousarray(as_points(s_star, "s_star"))
        n = self.s_star.shape[0]
        self.controller = controller if controller is not None else SecondOrderController()
        self.observer = observer if observer is not None else ActiveSfMObserver()
        try:
            z0 = np.broadcast_to(np.asarray(z_hat0, dtype=np.float64), (n,))
        except ValueError:
            raise ValueError(
                f"z_hat0: expected a scalar or a vector of {n} depths, got {np.shape(z_hat0)}"
            ) from None
        if not np.all(np.isfinite(z0)) or np.any(z0 <= 0):
            raise ValueError("z_hat0: initial depth estimates must be finite and > 0 (m)")
        self.chi_hat0 = 1.0 / z0
        if depth_source not in ("observer", "true", "desired"):
            raise ValueError(
                f"depth_source: must be 'observer', 'true' or 'desired', got {depth_source!r}"
            )
        self.depth_source = depth_source
        if depth_source == "desired":
            if chi_star is None:
                raise ValueError("chi_star: required when depth_source='desired'")
            self.chi_star: FloatArray | None = as_inverse_depths(chi_star, n, "chi_star")
        else:
            self.chi_star = None if chi_star is None else as_inverse_depths(chi_star, n, "chi_star")
        if velocity_feedback not in ("commanded", "measured"):
            raise ValueError(
                "velocity_feedback: must be 'commanded' or 'measured', "
                f"got {velocity_feedback!r}"
            )
        self.velocity_feedback = velocity_feedback
        nd = int(robot.n_dof)
        self._n, self._nq, self._N = nd, int(getattr(robot, "nq", nd)), n
        self._compiled = robot_kind(robot) != K.ROBOT_GIVEN
        #: optional fast hook of a robot without compiled kinematics:
        #: ``camera_kinematics_into(q, q_dot, J_C_out, J_C_dot_out)``
        hook = getattr(robot, "camera_kinematics_into", None)
        self._kin_into = hook if callable(hook) else None
        self._cst = pack_loop(self.controller, self.observer, _with_limits(robot), depth_source,
                              velocity_feedback, self.s_star, self.chi_star, self.chi_hat0,
                              velocity_limits, acceleration_limits,
                              joint_limit_avoidance)
        self._xs = np.zeros(K.LOOP_STATE.size(n, nd))
        self._wk = np.zeros(K.LOOP_WORK.size(n, nd))
        lw = K.LOOP_WORK.views(self._wk, n, nd)
        self._JC, self._JCd = lw.J_C, lw.J_C_dot
        self._out = np.zeros(K.LOOP_OUTPUT.size(n, nd))
        ov = K.LOOP_OUTPUT.views(self._out, n, nd)
        self._o_qdd, self._o_qdc, self._o_chi = ov.q_ddot, ov.q_dot_cmd, ov.chi_hat
        self._o_sbar, self._o_diag = ov.s_bar, ov.diag
        self._view = LoopView(self._o_qdd, self._o_qdc, self._o_chi, self._o_sbar, self._o_diag)
        self._qd_law = np.zeros(nd)
        self._s_none = np.zeros((n, 2))
        self._chi_none = np.ones(n)
        st = K.LOOP_STATE.views(self._xs, n, nd)
        self._v_shat, self._v_chi, self._v_sbar, self._v_qdc = (st.s_hat, st.chi_hat, st.s_bar,
                                                                 st.q_dot_cmd)
        self._v_t, self._v_phase, self._v_started = st.t_prev, st.phase, st.started
        self._started = False
        #: hard limits (the QP): on, its box (2 x n), workspace, margin, periods, and the
        #: number of ticks where a bound was active
        self.hard_limits = bool(hard_limits) and limited
        self._qp_box = np.zeros((2, nd))
        self._qp_ws = np.zeros(limit_qp_workspace_size(nd))
        self._qp_margin = float(limit_margin)
        self._qp_dt = None if control_period is None else float(control_period)
        self._qp_tcmd = float(command_period)
        self.qp_active_ticks = 0

    def warmup(self) -> None:
        """Load (or compile) every kernel :meth:`reset` and :meth:`tick` call, on scratch
        copies of the loop's buffers: the loop's state is unchanged, and the first
        :meth:`tick` runs at the speed of the next ones (the first call of a kernel in a
        process loads it from the cache, 40-60 ms). Call it before a real-time loop starts;
        calling it again costs microseconds. (The constructor does not: the simulator's fused
        engine builds a loop for its parameters only and never ticks it.)"""
        n, nq = self._n, self._nq
        xs, wk, out = self._xs.copy(), self._wk.copy(), self._out.copy()
        q, qd = np.zeros(nq), np.zeros(n)
        if self._compiled:
            K.camera_jacobian(q, self._cst[K.C_R:K.C_R + K.R_SIZE])
        K.loop_reset_core(0.0, self._s_none, q, qd, np.zeros((6, n)), self._cst, xs)
        if not self._compiled or self._kin_into is not None:
            K.law_velocity_into(0.0, qd, self._cst, xs, np.empty(n))
        for given in (True, False) if self._compiled else (True,):
            K.loop_tick(0.0, True, self.s_star, 0.0, q, qd, self._chi_none, given, self._cst,
                        xs, wk, out)

    @property
    def n_points(self) -> int:
        return self._N

    # ------------------------------------------------------------------ state
    def reset(
        self, t: float, s: ArrayLike, q: ArrayLike, q_dot: ArrayLike | None = None,
        J_C: ArrayLike | None = None,
    ) -> None:
        """Start at ``t`` with the first measurement ``s``, the robot at rest or at ``q_dot``
        (``J_C`` (6 x n): the camera Jacobian at ``q``, else the robot model's)."""
        p = np.ascontiguousarray(as_points(s, "s", self._N))
        qv = self._as_q(q)
        qd = np.zeros(self._n) if q_dot is None else self._as_qd(q_dot)
        if not np.all(np.isfinite(qd)):
            raise ValueError(f"q_dot: expected a finite vector of shape ({self._n},)")
        if not np.isfinite(t):
            raise ValueError(f"t: must be a finite number, got {t!r}")
        if J_C is not None:
            JC = np.ascontiguousarray(J_C, dtype=np.float64)
            if JC.shape != (6, self._n) or not np.all(np.isfinite(JC)):
                raise ValueError(f"J_C: expected a finite array of shape (6, {self._n}), got "
                                 f"{JC.shape}")
        elif self._compiled:
            JC = K.camera_jacobian(qv, self._cst[K.C_R:K.C_R + K.R_SIZE])
        else:
            JC = np.ascontiguousarray(self.robot.camera_jacobian(qv), dtype=np.float64)
        self._warn_outside_limits(qv)
        K.loop_reset_core(float(t), p, qv, qd, JC, self._cst, self._xs)
        self._started = True

    def _warn_outside_limits(self, q: FloatArray) -> None:
        """A warning on the ``vsasfm`` logger when the loop starts with joints outside the
        robot's limits: a real arm may report a joint slightly past them (encoder noise,
        the limits of its URDF tighter than its controller's), so the start is kept, but the
        joint-limit term and the QP then push from outside their box."""
        check = getattr(self.robot, "limits_violated", None)
        lims = getattr(self.robot, "joint_limits", None)
        if check is None or lims is None:
            return
        bad = check(q)
        box = lims() if bad else None
        if box is None:  # inside the limits, or none
            return
        lo, hi = box
        j = int(bad[0])
        past = float(lo[j] - q[j]) if q[j] < lo[j] else float(q[j] - hi[j])
        _log.warning("vsasfm: ServoLoop.reset: joint %d at q = %.6g is %.3g past its limits "
                     "[%.6g, %.6g] (%d joint(s) outside); the loop starts there", j,
                     float(q[j]), past, float(lo[j]), float(hi[j]), len(bad))

    @property
    def state(self) -> ObserverState:
        """The observer's state ``(s_hat, chi_hat)`` (copies)."""
        return ObserverState(self._v_shat.copy(), self._v_chi.copy())

    @property
    def state_vector(self) -> FloatArray:
        """The loop's whole evolving state as one flat array (see
        :data:`vsasfm.core.layout.LOOP_STATE`); copy it to checkpoint, assign to restore."""
        return self._xs

    @property
    def chi_hat(self) -> FloatArray:
        return self._v_chi.copy()

    @property
    def s_bar(self) -> FloatArray:
        return self._v_sbar.copy()

    @property
    def q_dot_cmd(self) -> FloatArray:
        return self._v_qdc.copy()

    @property
    def phase(self) -> Phase:
        return PHASES[int(self._v_phase[0])]

    @property
    def t(self) -> float:
        return float(self._v_t[0])

    @property
    def last_output(self) -> LoopView:
        """The last tick's output as views of the loop's buffer (what ``tick(...,
        reuse=True)`` returns, ``measured`` aside), overwritten by the next tick."""
        return self._view

    def law_velocity(self, t: float, q_dot: ArrayLike) -> FloatArray:
        """The joint velocity the law will be evaluated on at ``t`` (the integrated command,
        or ``q_dot`` with ``velocity_feedback = "measured"``): ``J_C_dot`` is taken along it."""
        qd = self._as_qd(q_dot)
        out = np.empty(self._n)
        K.law_velocity_into(float(t), qd, self._cst, self._xs, out)
        return out

    def _as_q(self, q: ArrayLike) -> FloatArray:
        qv = np.asarray(q, dtype=np.float64)
        if qv.shape != (self._nq,):
            raise ValueError(f"q: expected a finite vector of shape ({self._nq},), got "
                             f"{qv.shape}")
        return qv if qv.flags.c_contiguous else np.ascontiguousarray(qv)

    def _as_qd(self, q_dot: ArrayLike) -> FloatArray:
        qd = np.asarray(q_dot, dtype=np.float64)
        if qd.shape != (self._n,):
            raise ValueError(f"q_dot: expected a finite vector of shape ({self._n},), got "
                             f"{qd.shape}")
        return qd if qd.flags.c_contiguous else np.ascontiguousarray(qd)

    # ------------------------------------------------------------------ one tick
    # the output's type follows ``reuse``: a LoopOutput of copies, or the loop's LoopView
    @overload
    def tick(
        self,
        t: float,
        s_meas: ArrayLike | None,
        q: ArrayLike,
        q_dot: ArrayLike,
        chi_true: ArrayLike | None = None,
        meas_delay: float = 0.0,
        J_C: ArrayLike | None = None,
        J_C_dot: ArrayLike | None = None,
        reuse: Literal[False] = False,
    ) -> LoopOutput: ...

    @overload
    def tick(
        self,
        t: float,
        s_meas: ArrayLike | None,
        q: ArrayLike,
        q_dot: ArrayLike,
        chi_true: ArrayLike | None = None,
        meas_delay: float = 0.0,
        J_C: ArrayLike | None = None,
        J_C_dot: ArrayLike | None = None,
        *,
        reuse: Literal[True],
    ) -> LoopView: ...

    @overload
    def tick(
        self,
        t: float,
        s_meas: ArrayLike | None,
        q: ArrayLike,
        q_dot: ArrayLike,
        chi_true: ArrayLike | None = None,
        meas_delay: float = 0.0,
        J_C: ArrayLike | None = None,
        J_C_dot: ArrayLike | None = None,
        reuse: bool = False,
    ) -> LoopOutput | LoopView: ...

    def tick(
        self,
        t: float,
        s_meas: ArrayLike | None,
        q: ArrayLike,
        q_dot: ArrayLike,
        chi_true: ArrayLike | None = None,
        meas_delay: float = 0.0,
        J_C: ArrayLike | None = None,
        J_C_dot: ArrayLike | None = None,
        reuse: bool = False,
    ) -> LoopOutput | LoopView:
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

        ``J_C`` (6 x n) and ``J_C_dot`` (6 x n, along :meth:`law_velocity`) may be given to
        use kinematics from another library; otherwise the robot model provides them.
        ``reuse=True`` returns views of an internal buffer, overwritten by the next tick.
        A rejected tick (``ValueError``, :class:`~vsasfm.errors.NumericalFault`) leaves the
        loop unchanged.
        """
        if not self._started:
            if s_meas is None:
                raise ValueError("s_meas: the first tick needs a measurement")
            self.reset(t, s_meas, q, None, J_C=J_C)
        N = self._N
        if s_meas is None:
            sm = self._s_none
            have = False
        else:
            sm = s_meas if type(s_meas) is np.ndarray else np.asarray(s_meas, dtype=np.float64)
            if sm.shape != (N, 2) or sm.dtype != np.float64 or not sm.flags.c_contiguous:
                sm = np.ascontiguousarray(as_points(sm, "s_meas", N))
            have = True
        qv = q if type(q) is np.ndarray else np.asarray(q, dtype=np.float64)
        if qv.shape != (self._nq,) or qv.dtype != np.float64 or not qv.flags.c_contiguous:
            qv = self._as_q(q)
        qd = q_dot if type(q_dot) is np.ndarray else np.asarray(q_dot, dtype=np.float64)
        if qd.shape != (self._n,) or qd.dtype != np.float64 or not qd.flags.c_contiguous:
            qd = self._as_qd(q_dot)
        if type(t) is not float:
            t = float(t)
        if type(meas_delay) is not float:
            meas_delay = float(meas_delay)
        if not 0.0 <= meas_delay < np.inf:
            raise ValueError(f"meas_delay: must be a finite number >= 0, got {meas_delay!r}")
        if self.depth_source == "true":
            if chi_true is None:
                raise ValueError("chi_true: required every tick when depth_source='true'")
            chi = np.ascontiguousarray(chi_true, dtype=np.float64)
            if chi.shape != (N,):
                raise ValueError(f"chi_true: expected shape ({N},), got {chi.shape}")
        else:
            chi = self._chi_none
        given = J_C is not None or J_C_dot is not None or not self._compiled
        if given:
            self._given_kinematics(t, qv, qd, J_C, J_C_dot)
        if self.hard_limits and self._v_started[0] != 0.0 and t > self._v_t[0]:
            # the acceleration this tick integrates, kept inside the QP's box at q (as the
            # fused loop does after its plant step)
            dt = t - self._v_t[0] if self._qp_dt is None else self._qp_dt
            if loop_limit_step(qv, self._cst, self._xs, self._wk, N, self._qp_margin, dt,
                               self._qp_tcmd, self._qp_box, self._qp_ws) == 1:
                self.qp_active_ticks += 1
        code = K.loop_tick(t, have, sm, meas_delay, qv, qd, chi, given, self._cst, self._xs,
                           self._wk, self._out)
        if code:
            self._raise(code, t, have)
        if reuse:
            v = self._view
            v.measured = have
            return v
        d = self._o_diag
        diag = Diagnostics.from_vector(d)
        return LoopOutput(self._o_qdd.copy(), self._o_qdc.copy(), diag, PHASES[diag.phase],
                          self._o_chi.copy(), self._o_sbar.copy(), have)

    def _given_kinematics(self, t: float, q: FloatArray, qd: FloatArray,
                          J_C: ArrayLike | None, J_C_dot: ArrayLike | None) -> None:
        n = self._n
        if (J_C is None) != (J_C_dot is None):
            raise ValueError("J_C, J_C_dot: give both or neither")
        if J_C is None and self._kin_into is not None:
            # the robot's fast hook writes both straight into the loop's buffers; a NaN
            # there ends in the kernel's non-finite q_ddot check
            K.law_velocity_into(float(t), qd, self._cst, self._xs, self._qd_law)
            self._kin_into(q, self._qd_law, self._JC, self._JCd)
            return
        if J_C is None:
            J_C = self.robot.camera_jacobian(q)
            K.law_velocity_into(float(t), qd, self._cst, self._xs, self._qd_law)
            J_C_dot = self.robot.camera_jacobian_dot(q, self._qd_law)
        for name, val, dst in (("J_C", J_C, self._JC), ("J_C_dot", J_C_dot, self._JCd)):
            a = np.asarray(val, dtype=np.float64)
            if a.shape != (6, n):
                raise ValueError(f"{name}: expected shape (6, {n}), got {a.shape}")
            if not np.all(np.isfinite(a)):
                raise ValueError(f"{name}: contains NaN or infinite values")
            dst[...] = a

    def _raise(self, code: int, t: float, have: bool) -> None:
        if code in _MESSAGES:
            raise ValueError(_MESSAGES[code].format(n=self._n, nq=self._nq, t=t,
                                                    t_prev=self.t))
        if code == K.LS_NONFINITE_S:
            if have:
                raise ValueError("s_meas: contains NaN or infinite values")
            raise NumericalFault("s: the feature predictor became non-finite")
        if code in (K.LS_NONFINITE_CHI, K.LS_NONPOSITIVE_CHI):
            name = {"true": "chi_true", "desired": "chi_star"}.get(self.depth_source, "chi_hat")
            raise ValueError(f"{name}: inverse depths must be finite and > 0")
        raise NumericalFault("controller produced a non-finite q_ddot")
