"""The objects of one run, built from its resolved configuration: gains, loop, sensor,
plant, intrinsics, and the per-tick checks of the true features. Shared by the engines."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from ...control.controller import SecondOrderController
from ...control.gains import ActiveTerm, EstimationAwareSwitch, Gains, ImageBounds
from ...control.limits import JointLimitAvoidance
from ...core import kernels as K
from ...estimation.observer import ActiveSfMObserver
from ...features.points import FloatArray
from ...loop import ServoLoop
from ..config import CfgLike, ConfigError, typed
from ..plants import KinematicPlant
from ..scene import Scene, intrinsics_of, lens_of
from ..sensing import CameraSensor, IdealSensor, Lens
from ..types import CASE_SPECS, Z_MIN, CaseSpec


def make_gains(cfg: CfgLike, spec: CaseSpec) -> Gains:
    """The gains of the run (``[gains]``, the gains of ``[active]`` and the thresholds of
    ``[switching]``; ``k_sigma = 0`` for the case without the active term)."""
    cfg = typed(cfg)
    g = dataclasses.asdict(cfg.gains)
    if spec.k_sigma_zero:
        g["k_sigma"] = 0.0
    a, sw, se = cfg.active, cfg.switching, cfg.sensing
    return Gains(**g, speed_mps=a.speed_mps, speed_gain=a.speed_gain,
                 excitation_efolds=sw.excitation_efolds, excitation_fade=sw.excitation_fade,
                 explore_nu=sw.explore_nu,
                 visibility_margin=sw.visibility_margin_px / min(se.px, se.py),
                 explore_turn_rate=sw.explore_turn_rate,
                 centroid_bandwidth=sw.centroid_bandwidth, fade_time_s=sw.fade_time_s,
                 explore_speed_mps=sw.explore_speed_mps,
                 explore_rate_fraction=sw.explore_rate_fraction)


def make_controller(cfg: CfgLike, spec: CaseSpec) -> SecondOrderController:
    """The controller of the run: its gains, the case's strategy, ``active.strategy``,
    ``switching.estimation_aware`` and the bounds of the camera's image."""
    cfg = typed(cfg)
    se = cfg.sensing
    return SecondOrderController(
        make_gains(cfg, spec), spec.strategy, spec.skip_phase2,  # type: ignore[arg-type]
        active=ActiveTerm(cfg.active.strategy),
        switch=EstimationAwareSwitch(cfg.switching.estimation_aware),
        image=ImageBounds.of_image(se.width, se.height, se.px, se.py, se.u0, se.v0))


def make_loop(cfg: CfgLike, scene: Scene) -> ServoLoop:
    cfg = typed(cfg)
    spec = CASE_SPECS[cfg.run.case]
    ob = cfg.observer
    observer = ActiveSfMObserver(alpha=ob.alpha, h_mode=ob.h_mode, h_min=ob.h_min,
                                 h_const=ob.h_const, integrator=ob.integrator)
    return ServoLoop(scene.robot, scene.s_star, make_controller(cfg, spec), observer,
                     z_hat0=cfg.scene.z_hat0_m, depth_source=spec.depth_source,  # type: ignore[arg-type]
                     chi_star=scene.chi_star,
                     velocity_feedback=cfg.run.velocity_feedback,  # type: ignore[arg-type]
                     velocity_limits=cfg.robot.velocity_limits != "off",
                     acceleration_limits=cfg.robot.acceleration_limits != "off",
                     joint_limit_avoidance=avoidance_of(cfg),
                     hard_limits=cfg.control.limits == "qp",
                     limit_margin=cfg.control.qp_margin,
                     control_period=1.0 / cfg.run.control_hz,
                     command_period=1.0 / cfg.run.command_hz,
                     profile=cfg.run.profile)  # type: ignore[arg-type]


def avoidance_of(cfg: CfgLike) -> JointLimitAvoidance | None:
    """The joint-limit avoidance of ``control.*`` (``None``: ``control.joint_limits = 'off'``
    or a case without the norm law (10), which alone has a null space to put it in)."""
    cfg = typed(cfg)
    c = cfg.control
    if c.joint_limits == "off" or CASE_SPECS[cfg.run.case].strategy == "classical":
        return None
    return JointLimitAvoidance(c.k_jl, c.jl_rho, c.jl_rho1)


def latency_ticks(cfg: CfgLike) -> int:
    cfg = typed(cfg)
    return int(round(cfg.sensing.latency_ms * 1e-3 * cfg.run.control_hz))


def make_sensor(cfg: CfgLike, scene: Scene, video_path: Any = None,
                frame_hook: Any = None) -> Any:
    cfg = typed(cfg)
    se = cfg.sensing
    mode = se.mode
    rng = np.random.default_rng(cfg.run.seed)
    lens = lens_of(cfg)
    lens_model = None if lens is None else Lens(*lens)
    if mode == "ideal":
        return IdealSensor(lens_model)
    if mode == "camera":
        return CameraSensor(intrinsics_of(cfg), cfg.run.control_hz, se.fps,
                            se.noise_px, latency_ticks(cfg), rng, lens_model)
    from ..sensing import ImageSensor  # imports the vision parts lazily

    return ImageSensor(cfg, scene, intrinsics_of(cfg), latency_ticks(cfg), rng,
                       video_path=video_path, frame_hook=frame_hook)


def make_plant(cfg: CfgLike, scene: Scene) -> Any:
    cfg = typed(cfg)
    if cfg.robot.plant == "mujoco" and cfg.robot.name == "urdf":
        from ..plants.mujoco_urdf import MujocoUrdfPlant  # vision extra

        r = scene.robot
        try:
            plant = MujocoUrdfPlant(r.urdf_path, scene.q0,  # type: ignore[attr-defined]
                                    camera_frame=r.camera_frame, eMc=r.eMc,  # type: ignore[attr-defined]
                                    locked_joints=r.locked_joints,  # type: ignore[attr-defined]
                                    package_dirs=cfg.robot.package_dirs,
                                    meshes=cfg.robot.meshes)
        except (ValueError, FileNotFoundError) as exc:  # one line naming the link or file
            msg = " ".join(str(exc).split())
            raise ConfigError(msg if msg.startswith("robot.") else f"robot.urdf: {msg}") \
                from None
        if plant.joint_names != r.joint_names:  # type: ignore[attr-defined]
            raise ConfigError(f"robot.plant: the MuJoCo model's joints {plant.joint_names} "
                              f"differ from the robot's {r.joint_names}")  # type: ignore[attr-defined]
        return plant
    if cfg.robot.plant == "mujoco":
        from ..plants.mujoco import MujocoGantryPlant  # vision extra

        return MujocoGantryPlant(scene.robot, scene.q0)  # type: ignore[arg-type]
    return KinematicPlant(scene.robot, scene.q0)


class FeatureChecks:
    """The true features seen from a camera pose and the two image faults, with the kernels
    of the fused engine (:func:`kernels.project_into`, :func:`kernels.outside_image_mask`;
    :func:`kernels.lens_outside_image_mask` through a distorting lens)."""

    def __init__(self, cfg: CfgLike, scene: Scene) -> None:
        cfg = typed(cfg)
        self.K = intrinsics_of(cfg)
        self.margin = float(cfg.sensing.margin_px)
        self.points_w = np.ascontiguousarray(scene.points_w, dtype=np.float64)
        N = self.points_w.shape[0]
        self._P = np.empty((N, 3))
        self._out = np.zeros(N, dtype=np.bool_)
        Ki = self.K
        self._im = (Ki.u0, Ki.v0, Ki.px, Ki.py, self.margin, float(Ki.width), float(Ki.height))
        lens = lens_of(cfg)
        #: a distorting lens: the border test is on the distorted pixels
        self.lens_dc = None if lens is None else lens[0]

    def features(self, wMc: FloatArray) -> tuple[FloatArray, FloatArray, float]:
        """``(s (N, 2), chi (N,), min Z)`` of the points seen from ``wMc``."""
        N = self.points_w.shape[0]
        s = np.empty((N, 2))
        chi = np.empty(N)
        zmin = K.project_into(self.points_w, np.ascontiguousarray(wMc), self._P, s, chi)
        return s, chi, float(zmin)

    def behind(self) -> list[int]:
        """Indices of the points of the last :meth:`features` at or behind ``Z_MIN``."""
        return np.flatnonzero(self._P[:, 2] <= Z_MIN).tolist()

    def outside(self, s: FloatArray) -> list[int]:
        """Indices of the points outside the image (closer than the margin to the border)."""
        if self.lens_dc is not None:
            if K.lens_outside_image_mask(s, self.lens_dc, *self._im, self._out) == 0:
                return []
        elif K.outside_image_mask(s, *self._im, self._out) == 0:
            return []
        return np.flatnonzero(self._out).tolist()


def finite_rows(buf: FloatArray, k: int) -> int:
    """The rows of ``buf[:k]`` before the first one holding a non-finite value: a run that
    ends in a numerical fault keeps no NaN row (a robot's non-finite camera pose reaches the
    loop only with the next camera frame, the rows between carry NaN features). A column
    already non-finite in the first row (none is in the engines' traces) is not looked at."""
    if k <= 1:
        return k
    fin = np.isfinite(buf[:k])
    bad = ~fin[:, fin[0]].all(axis=1)
    return int(np.argmax(bad)) if bad.any() else k


def robot_fault(robot: Any, q: FloatArray) -> str:
    """``" (the robot's camera_pose(q) is not finite at q = ...)"`` (or its
    ``camera_jacobian``) when a robot's kinematics at ``q`` are the cause of a numerical
    fault, else ``""`` (the loop itself only sees what they made non-finite; a non-finite
    ``q`` is a fault of its own)."""
    if not np.all(np.isfinite(np.asarray(q, dtype=np.float64))):
        return ""
    for what in ("camera_pose", "camera_jacobian"):
        try:
            ok = bool(np.all(np.isfinite(np.asarray(getattr(robot, what)(q),
                                                    dtype=np.float64))))
        except (ValueError, TypeError, FloatingPointError, np.linalg.LinAlgError):
            ok = False
        if not ok:
            return (f" (the robot's {what}(q) is not finite at q = "
                    f"{np.array2string(np.asarray(q), precision=4)})")
    return ""


def velocity_limit_detail(t: float) -> str:
    """The end detail of a run stopped by strict joint velocity limits."""
    return (f"the command exceeded a joint velocity limit at t={t:.3f}s "
            "(robot.velocity_limits = 'strict')")
