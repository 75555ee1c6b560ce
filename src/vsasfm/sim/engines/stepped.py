"""The stepped engine: the multi-rate schedule of [P] Sec. IV in Python, tick by tick, around
the compiled :class:`vsasfm.loop.ServoLoop`.

It runs every configuration: any sensor (ideal, camera, rendered images), any plant
(kinematic, MuJoCo) and any robot satisfying :class:`vsasfm.robots.base.Robot`, including a
user's own class whose kinematics are called each tick (the default engine for the MuJoCo
plant, image sensing with such a robot, and ``run.engine = "reference"``). The fused engine
(:mod:`vsasfm.sim.engines.fused`) runs the same schedule in one compiled loop where it can.

Schedule (integer ticks ``k``, ``t = k / control_hz``; no float clock accumulates):

- every tick (1 kHz): true features from the camera pose, the image faults, sensing,
  :meth:`ServoLoop.tick` (observer + controller + integration of ``q_ddot`` into the velocity
  command), logging, plant step over ``dt`` with the *held* command;
- every ``control_hz / command_hz`` ticks (100 Hz): the robot receives the current integrated
  command and holds it (zero-order hold);
- camera frames at ``ceil(k control_hz / fps)`` (30 fps), delivered after the latency.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from ...core import kernels as K
from ...errors import FeatureLost
from ...loop import ServoLoop
from ..config import CfgLike, typed
from ..scene import Scene, build_scene
from ..sensing import Measurement
from ..types import Z_MIN, RunResult, summary_of, trace_columns
from .setup import (
    FeatureChecks,
    finite_rows,
    make_loop,
    make_plant,
    make_sensor,
    robot_fault,
    velocity_limit_detail,
)


def simulate_stepped(
    cfg: CfgLike,
    name: str | None = None,
    progress: Callable[[int, int], None] | None = None,
    scene: Scene | None = None,
    video_path: Any = None,
    loop: Any = None,
    frame_hook: Callable[[int, int, Any], None] | None = None,
) -> RunResult:
    """One closed-loop run, tick by tick (see the module docstring).

    ``loop``: an object with :class:`~vsasfm.loop.ServoLoop`'s ``tick`` to run instead of the
    one built from ``cfg`` (the tests run the NumPy oracle of the loop through the very same
    schedule).
    """
    cfg = typed(cfg)
    run = cfg.run
    scene = build_scene(cfg) if scene is None else scene
    robot = scene.robot
    loop = make_loop(cfg, scene) if loop is None else loop
    sensor = make_sensor(cfg, scene, video_path, frame_hook)
    plant = make_plant(cfg, scene)
    checks = FeatureChecks(cfg, scene)
    hz = run.control_hz
    dt = 1.0 / hz
    cmd_every = hz // run.command_hz
    n_ticks = int(round(run.duration_s * hz))
    N = scene.points_w.shape[0]
    n = robot.n_dof
    cols = trace_columns(N, n)
    buf = np.full((n_ticks + 1, len(cols)), np.nan)
    end_reason = "completed"
    end_detail = ""
    q = plant.q.copy()
    q_dot_applied = np.zeros(n)
    stop_nu = run.stop_nu
    lim = robot.joint_limits()
    q_lo = np.full(robot.nq, -np.inf) if lim is None else np.asarray(lim[0], dtype=np.float64)
    q_hi = np.full(robot.nq, np.inf) if lim is None else np.asarray(lim[1], dtype=np.float64)
    k = 0
    last_meas = None
    has_status = hasattr(sensor, "status_text")
    reuse = isinstance(loop, ServoLoop)  # zero-allocation ticks (the trace copies what it keeps)
    tick_kw = {"reuse": True} if reuse else {}
    s_star = np.ascontiguousarray(scene.s_star, dtype=np.float64)
    strict = cfg.robot.velocity_limits == "strict"
    try:
        for k in range(n_ticks + 1):
            t = k / hz
            wMc = robot.camera_pose(q)
            s, chi, zmin = checks.features(wMc)
            if zmin <= Z_MIN:
                end_reason = "point_behind_camera"
                end_detail = f"point(s) {checks.behind()}"
                break
            out_img = checks.outside(s)
            if out_img:
                end_reason = "feature_out_of_image"
                end_detail = f"point(s) {out_img}"
                break
            try:
                meas = sensor.measure(k, wMc, s)
            except FeatureLost as exc:
                end_reason, end_detail = "feature_lost", f"frame {exc.frame}: {exc.reason}"
                break
            if k == 0 and meas is None:
                # the run starts once the first frame is available: with latency, the loop
                # is initialized on the exact features of the first capture
                lens = getattr(sensor, "lens", None)
                meas = Measurement(s.copy() if lens is None else lens.measure(s), 0.0, 0)
            try:
                out = loop.tick(t, None if meas is None else meas.s, q, q_dot_applied,
                                chi_true=chi, meas_delay=0.0 if meas is None else meas.delay_s,
                                **tick_kw)
            except (FloatingPointError, np.linalg.LinAlgError, ValueError) as exc:
                end_reason, end_detail = "numerical_fault", str(exc)
                break
            if strict and out.diagnostics.vel_scale < 1.0:
                end_reason, end_detail = "velocity_limit", velocity_limit_detail(t)
                break
            if meas is not None:
                last_meas = meas.s
            if has_status and k % 33 == 0:
                sensor.status_text = (f"t={t:.2f}s phase {int(out.phase)} "
                                      f"nu={out.diagnostics.nu:.3f}")
            if k % cmd_every == 0:
                q_dot_applied = np.array(out.q_dot_cmd, dtype=np.float64)
                plant.command(q_dot_applied)
            d = out._d if reuse else np.array(out.diagnostics, dtype=np.float64)
            nu = K.trace_row(buf[k], t, s, s_star, chi, np.ascontiguousarray(out.chi_hat), d,
                             np.ascontiguousarray(wMc), q, q_dot_applied,
                             last_meas if last_meas is not None else s)
            if progress is not None and k % 1000 == 0:
                progress(k, n_ticks)
            if stop_nu > 0.0 and nu < stop_nu and k > 0:
                end_reason = "converged"
                k += 1
                break
            if k == n_ticks:
                k += 1
                break
            q = np.ascontiguousarray(plant.step(dt), dtype=np.float64)
            fault = K.joint_state_fault(q, q_lo, q_hi)
            if fault == 2:
                end_reason, end_detail = "numerical_fault", "non-finite joint configuration"
                k += 1
                break
            if fault == 1 and lim is not None:
                bad = robot.limits_violated(q)
                if bad:
                    end_reason = "joint_limit"
                    end_detail = f"joint(s) {bad} at t={(k + 1) / hz:.3f}s"
                    k += 1
                    break
    finally:
        sensor_stats = sensor.stats() if hasattr(sensor, "stats") else {}
        if hasattr(sensor, "close"):
            sensor.close()
    if end_reason == "numerical_fault":  # a user robot's non-finite pose is seen by the
        k = finite_rows(buf, k)              # loop at the next frame: no NaN row is kept
        end_detail += robot_fault(robot, q)
    trace = {c: buf[:k, i].copy() for i, c in enumerate(cols)}
    summary = summary_of(name or run.case, run.case, cfg.scene.z_hat0_m, trace, end_reason,
                         end_detail, loop.chi_hat0, **sensor_stats)
    if progress is not None:
        progress(n_ticks, n_ticks)
    extras: dict[str, Any] = {"engine": "stepped"}
    if getattr(loop, "hard_limits", False):
        extras["qp_active_ticks"] = int(loop.qp_active_ticks)
    return RunResult(name or run.case, trace, summary, cfg.to_dict(), extras=extras)
