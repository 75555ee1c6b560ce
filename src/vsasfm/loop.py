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
Measurement latency is not compensated (the measurement is used as the feature at its
arrival time), as in a plain ViSP loop.

Velocity used by the law
------------------------
``velocity_feedback = "commanded"`` (default) evaluates the law on the integrated command
``q_dot_cmd`` (the state of the double integrator that (9)/(10) shape; a velocity-controlled
robot tracks it, with the 10 ms zero-order hold of a 100 Hz link);
``"measured"`` uses the ``q_dot`` passed in. The observer always uses the measured
``q_dot`` since it must see the camera motion that actually happened.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from .control.controller import Diagnostics, SecondOrderController
from .control.switching import Phase
from .estimation.observer import ActiveSfMObserver, ObserverState
from .features.points import (
    FloatArray,
    _s_dot,
    as_inverse_depths,
    as_points,
)
from .robots.base import Robot

DepthSource = Literal["observer", "true", "desired"]


@dataclass(frozen=True)
class LoopOutput:
    """What one tick returns."""

    q_ddot: FloatArray  # (n,) joint acceleration of (9)/(10)
    q_dot_cmd: FloatArray  # (n,) integrated velocity command to send
    diagnostics: Diagnostics
    phase: Phase
    chi_hat: FloatArray  # (N,) observer estimate
    s_bar: FloatArray  # (N, 2) features used this tick (measured or predicted)
    measured: bool


class ServoLoop:
    """IBVS + active SfM, one tick at a time ([P] Sec. III-IV).

    Parameters
    ----------
    robot : Robot
        Kinematic model (``J_C``, ``J_C_dot``).
    s_star : (N, 2) desired features.
    controller : SecondOrderController
    observer : ActiveSfMObserver
    z_hat0 : float or (N,)
        Initial depth estimate (m), [P] Sec. IV uses 0.2 m.
    depth_source : {"observer", "true", "desired"}
        Inverse depths used by the controller: the observer's ``chi_hat`` (cases 1, 2),
        the true ``chi`` passed to :meth:`tick` (case 0), or ``chi_star`` (case 3).
    chi_star : (N,) inverse depths at the desired pose (needed for ``"desired"``).
    velocity_feedback : {"commanded", "measured"}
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
    ) -> None:
        self.robot = robot
        self.s_star = as_points(s_star, "s_star")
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
        self._started = False

    @property
    def n_points(self) -> int:
        return int(self.s_star.shape[0])

    # ------------------------------------------------------------------ state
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
        self._started = True

    @property
    def chi_hat(self) -> FloatArray:
        return self.state.chi_hat

    # ------------------------------------------------------------------ one tick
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
        if dt > 0.0:
            u = self._u_prev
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
        self.phase = out.phase
        self._q_ddot_prev = out.q_ddot
        self.t = float(t)
        self._u_prev = u_now
        return LoopOutput(
            out.q_ddot,
            self.q_dot_cmd.copy(),
            out.diagnostics,
            out.phase,
            self.state.chi_hat.copy(),
            self.s_bar.copy(),
            measured,
        )
