"""The fused engine: one whole multi-rate run in one compiled loop (kinematic plant).

:func:`simulate_fast` runs what :func:`vsasfm.sim.engines.stepped.simulate_stepped` runs, for
``robot.plant = "kinematic"``, ``sensing.mode in ("ideal", "camera")`` and a robot with
compiled kinematics (the Afma6 gantry, the free camera), with the same schedule and results
(trace columns, summary keys, end reasons):

- integer ticks ``k``, ``t = k / control_hz``; the velocity command is held for
  ``control_hz / command_hz`` ticks (100 Hz zero-order hold);
- camera frames captured at ``ceil(k control_hz / fps)`` (exact integer arithmetic, via
  :meth:`vsasfm.sim.sensing.CameraSensor.capture_tick`), delivered ``latency`` ticks later.
  The pixel noise of every frame of the run is drawn *beforehand* by NumPy from the very
  Generator the stepped engine's sensor uses (``default_rng(run.seed)``, one ``(N, 2)``
  standard normal block per frame, the same stream as frame-by-frame draws), so the
  measurements are bit-identical;
- the loop tick is :func:`vsasfm.core.kernels.loop_tick_core`, the step
  :class:`vsasfm.loop.ServoLoop` runs;
- the same fault checks: ``point_behind_camera``, ``feature_out_of_image``,
  ``joint_limit``, ``numerical_fault``; otherwise ``completed`` / ``converged``.

Parameters are taken from the objects built by :func:`vsasfm.sim.engines.setup.make_loop`
(same validation, same defaults). The per-tick work is
:func:`vsasfm.core.kernels.run_ticks`; :class:`FastRun` keeps its state so that a run can also
be advanced in pieces (the image engine renders between pieces; the benchmark times ticks).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from ...core import kernels as K
from ...core.pack import pack_loop, robot_kind
from ..config import CfgLike, typed
from ..scene import Scene, build_scene, lens_of
from ..types import Z_MIN, RunResult, summary_of, trace_columns
from .setup import (
    FeatureChecks,
    avoidance_of,
    finite_rows,
    intrinsics_of,
    make_loop,
    make_sensor,
    robot_fault,
    velocity_limit_detail,
)

_END_REASON = {
    K.END_COMPLETED: "completed",
    K.END_CONVERGED: "converged",
    K.END_BEHIND: "point_behind_camera",
    K.END_OUT_OF_IMAGE: "feature_out_of_image",
    K.END_JOINT_LIMIT: "joint_limit",
    K.END_VELOCITY_LIMIT: "velocity_limit",
    K.END_NONFINITE_QDD: "numerical_fault",
    K.END_NONFINITE_Q: "numerical_fault",
    K.END_NONFINITE_S: "numerical_fault",
    K.END_NONFINITE_CHI: "numerical_fault",
    K.END_NONFINITE_QDOT: "numerical_fault",
}
_FAULT_DETAIL = {
    K.END_NONFINITE_QDD: "controller produced a non-finite q_ddot",
    K.END_NONFINITE_Q: "non-finite joint configuration",
    K.END_NONFINITE_S: "s: contains NaN or infinite values",
    K.END_NONFINITE_CHI: "chi_hat: contains NaN or infinite values",
}


def eligible(cfg: CfgLike, robot: Any = None) -> bool:
    """Whether :func:`simulate_fast` covers this configuration (engine choice aside): the
    kinematic plant, ideal or camera sensing, and a joint-space robot or the free camera (a
    robot without compiled kinematics is called once per tick for its pose, ``J_C`` and
    ``J_C_dot``; everything else stays compiled)."""
    cfg = typed(cfg)
    if cfg.robot.plant != "kinematic" or cfg.sensing.mode not in ("ideal", "camera"):
        return False
    if robot is None or robot_kind(robot) != K.ROBOT_GIVEN:
        return True
    return int(robot.nq) == int(robot.n_dof)  # q + q_dot dt is the robot's integration


def _f64(a: Any) -> np.ndarray:
    return np.array(a, dtype=np.float64, order="C")  # writable C-contiguous copy


class FastRun:
    """State and constants of one fused run; :meth:`advance` runs ticks in place."""

    def __init__(self, cfg: CfgLike, scene: Scene | None = None) -> None:
        cfg = typed(cfg)
        self.scene = scene = build_scene(cfg) if scene is None else scene
        robot = scene.robot
        if not eligible(cfg, robot):
            raise ValueError("fused engine: needs robot.plant='kinematic', sensing.mode in "
                             "('ideal', 'camera') and a robot with compiled kinematics")
        run = cfg.run
        self.cfg = cfg
        loop = make_loop(cfg, scene)  # the reference objects: validated parameters
        self.loop = loop
        se = cfg.sensing
        hz = int(run.control_hz)
        self.hz = hz
        self.n_ticks = n_ticks = int(round(run.duration_s * hz))
        N = scene.points_w.shape[0]
        n = robot.n_dof
        self.columns = trace_columns(N, n)
        # ---- sensing schedule and noise (drawn beforehand from the reference Generator)
        mode = se.mode
        sensor = make_sensor(cfg, scene)
        if mode == "camera":
            caps = []
            f = 0
            while True:
                c = sensor.capture_tick(f)
                if c > n_ticks:
                    break
                caps.append(c)
                f += 1
            cap = np.array(caps, dtype=np.int64)
            F = cap.shape[0]
            lat = int(sensor.latency_ticks)
            has_noise = sensor.noise_px > 0.0
            noise = np.zeros((F, N, 2))
            if has_noise:
                nz = sensor.rng.standard_normal((F, N, 2)) * sensor.noise_px
                noise[:, :, 0] = nz[:, :, 0] / sensor.K.px
                noise[:, :, 1] = nz[:, :, 1] / sensor.K.py
        else:
            cap = np.zeros(0, dtype=np.int64)
            F = 0
            lat = 0
            has_noise = False
            noise = np.zeros((0, N, 2))
        K_int = intrinsics_of(cfg)
        margin = float(se.margin_px)
        # ---- packed constants
        chi_star = loop.chi_star if loop.chi_star is not None else scene.chi_star
        self.cst = pack_loop(loop.controller, loop.observer, robot, loop.depth_source,
                             loop.velocity_feedback, scene.s_star, chi_star, loop.chi_hat0,
                             cfg.robot.velocity_limits != "off",
                             cfg.robot.acceleration_limits != "off", avoidance_of(cfg))
        ic = np.zeros(K.IC_SIZE, dtype=np.int64)
        ic[K.IC_CMD_EVERY] = hz // int(run.command_hz)
        ic[K.IC_HZ] = hz
        ic[K.IC_NTICKS] = n_ticks
        ic[K.IC_LAT] = lat
        ic[K.IC_MODE] = K.MODE_CAMERA if mode == "camera" else K.MODE_IDEAL
        ic[K.IC_NOISE] = int(has_noise)
        ic[K.IC_VSTRICT] = int(cfg.robot.velocity_limits == "strict")
        ic[K.IC_QP] = int(cfg.control.limits == "qp")
        fc = np.zeros(K.FC_SIZE)
        fc[K.FC_ZMIN] = Z_MIN
        fc[K.FC_MARGIN] = margin
        fc[K.FC_WLIM] = K_int.width - 1 - margin
        fc[K.FC_HLIM] = K_int.height - 1 - margin
        fc[K.FC_U0] = K_int.u0
        fc[K.FC_V0] = K_int.v0
        fc[K.FC_PX] = K_int.px
        fc[K.FC_PY] = K_int.py
        fc[K.FC_STOPNU] = float(run.stop_nu)
        fc[K.FC_DT] = 1.0 / hz
        lens = lens_of(cfg)
        if lens is not None:  # a distorting lens (sensing.calibration)
            ic[K.IC_LENS] = 1
            ic[K.IC_LENS_MEAS] = (K.LENS_MEAS_UNDISTORTED if lens[1]
                                  else K.LENS_MEAS_DISTORTED)
            fc[K.FC_K1:K.FC_K1 + K.LENS_SIZE] = lens[0]
        fc[K.FC_QPMARGIN] = float(cfg.control.qp_margin)
        fc[K.FC_TCMD] = 1.0 / int(run.command_hz)
        self.ic, self.fc = ic, fc
        self.points_w = _f64(scene.points_w)
        #: frame capture ticks (F,) and per-frame measurement offsets (F, N, 2): the kernel
        #: delivers ``exact projection + offset`` (pixel noise, or tracked - exact for images)
        self.capture_ticks = cap
        self.meas_offsets = noise
        # ---- evolving state
        self.fb = np.zeros((F, N, 2))
        self.q = _f64(scene.q0)
        self.qd_app = np.zeros(n)
        self.xs = np.zeros(K.LOOP_STATE.size(N, n))
        self.last_meas = np.zeros((N, 2))
        self.st_i = np.zeros(K.SI_SIZE, dtype=np.int64)
        self.wk = np.zeros(K.SIM_WORK.size(N, n, robot.nq))
        self.buf = np.full((n_ticks + 1, len(self.columns)), np.nan)
        self.k = 0
        self.code = K.END_NONE
        # ---- joint limits and, for a robot without compiled kinematics, its per-tick hook
        lim = robot.joint_limits() if robot_kind(robot) != K.ROBOT_FREE else None
        self.q_lo = np.full(robot.nq, -np.inf) if lim is None else _f64(lim[0])
        self.q_hi = np.full(robot.nq, np.inf) if lim is None else _f64(lim[1])
        self.given = robot_kind(robot) == K.ROBOT_GIVEN
        #: ``control.limits = "qp"``: law (9) under the joint limits, compiled into the
        #: loop (vsasfm.core.boxqp; ``st_i[SI_QP]`` counts the ticks a bound was active)
        self.qp_on = cfg.control.limits == "qp"
        if self.given:
            sw = K.SIM_WORK.views(self.wk, N, n, robot.nq)
            self._wMc, self._JC, self._JCd = sw.wMc, sw.loop.J_C, sw.loop.J_C_dot
            self._qd_law = np.zeros(n)
            hook = getattr(robot, "camera_kinematics_into", None)
            self._kin_into = hook if callable(hook) else None

    @property
    def chi_hat(self) -> np.ndarray:
        """The observer's current estimate (a view of the loop state)."""
        N = self.points_w.shape[0]
        return K.LOOP_STATE.views(self.xs, N, self.qd_app.shape[0]).chi_hat

    @property
    def done(self) -> bool:
        return self.code != K.END_NONE

    def advance(self, n_ticks: int) -> int:
        """Run up to ``n_ticks`` more ticks (fewer if the run ends); returns the new ``k``."""
        if self.done:
            return self.k
        k1 = min(self.k + int(n_ticks), self.n_ticks + 1)
        if self.given:
            return self._advance_given(k1)
        k, code = self.k, K.END_NONE
        while k < k1:
            k_end, code = K.run_ticks(k, k1, self.ic, self.fc, self.cst, self.points_w,
                                      self.capture_ticks, self.meas_offsets, self.fb, self.q,
                                      self.qd_app, self.xs, self.last_meas, self.st_i,
                                      self.wk, self.buf, False, self.q_lo, self.q_hi)
            k = int(k_end)
            if code != K.END_NONE:
                break
        self.k = k
        self.code = int(code)
        return self.k

    def _advance_given(self, k1: int) -> int:
        """One compiled tick per call, the robot's own kinematics evaluated before each: the
        camera pose at ``q``, ``J_C(q)`` and ``J_C_dot(q, q_dot_law)`` (the velocity the law
        will use, :func:`vsasfm.core.kernels.law_velocity_into`)."""
        robot = self.scene.robot
        run, law_velocity = K.run_ticks, K.law_velocity_into
        args = (self.ic, self.fc, self.cst, self.points_w, self.capture_ticks,
                self.meas_offsets, self.fb, self.q, self.qd_app, self.xs, self.last_meas,
                self.st_i, self.wk, self.buf, True, self.q_lo, self.q_hi)
        q, qd_app, xs, cst, qd_law = self.q, self.qd_app, self.xs, self.cst, self._qd_law
        wMc, JC, JCd, kin_into = self._wMc, self._JC, self._JCd, self._kin_into
        hz = float(self.hz)
        k, code = self.k, K.END_NONE
        while k < k1:
            wMc[...] = robot.camera_pose(q)
            law_velocity(k / hz, qd_app, cst, xs, qd_law)
            if kin_into is not None:
                kin_into(q, qd_law, JC, JCd)
            else:
                JC[...] = robot.camera_jacobian(q)
                JCd[...] = robot.camera_jacobian_dot(q, qd_law)
            k_end, code = run(k, k + 1, *args)
            k = int(k_end)
            if code != K.END_NONE:
                break
        self.k = k
        self.code = int(code)
        return self.k

    def end_detail(self) -> str:
        code = self.code
        if code in _FAULT_DETAIL:
            return _FAULT_DETAIL[code] + (robot_fault(self.scene.robot, self.q)
                                          if self.given else "")
        if code == K.END_NONFINITE_QDOT:
            n = self.loop.robot.n_dof
            return f"q_dot: expected a finite vector of shape ({n},)"
        robot = self.scene.robot
        if code in (K.END_BEHIND, K.END_OUT_OF_IMAGE):
            checks = FeatureChecks(self.cfg, self.scene)
            s, _, _ = checks.features(robot.camera_pose(self.q))
            if code == K.END_BEHIND:
                return f"point(s) {checks.behind()}"
            return f"point(s) {checks.outside(s)}"
        if code == K.END_JOINT_LIMIT:
            return f"joint(s) {robot.limits_violated(self.q)} at t={self.k / self.hz:.3f}s"
        if code == K.END_VELOCITY_LIMIT:
            return velocity_limit_detail(self.k / self.hz)
        return ""

    def result(self, name: str | None = None) -> RunResult:
        run = self.cfg.run
        n_rows = self.k
        if self.code in _FAULT_DETAIL or self.code == K.END_NONFINITE_QDOT:
            # the rows logged before the kernel saw the fault (a robot's non-finite pose is
            # seen at the next camera frame) end the trace where it becomes non-finite
            n_rows = finite_rows(self.buf, n_rows)
        trace = {c: self.buf[:n_rows, i].copy() for i, c in enumerate(self.columns)}
        summary = summary_of(name or run.case, run.case, self.cfg.scene.z_hat0_m, trace,
                             _END_REASON.get(self.code, "completed"), self.end_detail(),
                             self.loop.chi_hat0)
        extras: dict[str, Any] = {"engine": "fast+kinematics" if self.given else "fast"}
        if self.qp_on:
            extras["qp_active_ticks"] = int(self.st_i[K.SI_QP])
        return RunResult(name or run.case, trace, summary, self.cfg.to_dict(), extras=extras)


def simulate_fast(
    cfg: CfgLike,
    name: str | None = None,
    progress: Callable[[int, int], None] | None = None,
    scene: Scene | None = None,
) -> RunResult:
    """One closed-loop run with the fused kernel (see the module docstring)."""
    cfg = typed(cfg)
    fr = FastRun(cfg, scene)
    n = fr.n_ticks
    if progress is None:
        fr.advance(n + 1)
    else:
        while not fr.done:
            k0 = fr.k
            fr.advance(1000 - k0 % 1000)
            if fr.k > k0:  # row k0 was logged (the reference reports after logging)
                progress(k0, n)
        progress(n, n)
    return fr.result(name)
