"""Spheres, cylinders and points under the spherical projection: the scene and the engine.

``scene.target = "sphere"`` (radius ``scene.radius_m``, its centre at the target frame's
origin), ``"cylinder"`` (radius ``scene.radius_m``, its axis the target frame's x axis,
length ``scene.axis_length_m``), or a point target with ``scene.projection = "spherical"``
(the square's, rectangle's or given points on the unit sphere). The desired and the initial
poses are the point targets' (:mod:`vsasfm.sim.scene`): the target frame ``z_star_m`` in
front of the desired camera, the start ``init_translation_m`` / ``init_rotation_deg`` from
it. The features, unknowns and formulas are those of :mod:`vsasfm.core.sphere`,
:mod:`vsasfm.core.cylinder`, :mod:`vsasfm.core.spoint`; the run is the compiled
:func:`vsasfm.core.primitive_run.run_segment` (the schedule of the fused engine: 1 kHz loop,
100 Hz command hold, frames at ``sensing.fps`` delivered after the latency).

The initial estimate: ``chi_hat(0)`` is that of a structure at the distance ``z_hat0_m``,
as for the points (``chi_hat(0) = |s(0)| / z_hat0_m`` for the sphere, whose centre is then
estimated at ``z_hat0_m``; ``|h(0)| / z_hat0_m`` for the cylinder's axis; ``1 / z_hat0_m``
for a point).

Sensing: ``ideal`` (the exact features every tick) and ``camera``: at the frame rate, after
the latency, with ``sensing.noise_px`` of pixel noise on what is measured in the image:
for the sphere, 32 points of its contour, through which a conic is fitted
(:func:`vsasfm.features.sphere.fit_conic`) and inverted; for a point, its pixel. Camera
sensing of the cylinder: each limb the line through two noisy pixels; ``image``: the frame
rendered and measured (:class:`_Image`).

Both profiles run here: the paper's strategy, and the robust profile's estimation-aware
switch (its hold of phase 1 until the estimate has had its e-folds of excitation) and the QP
of law (9) under the joint limits (``control.limits = "qp"``, ``extras["qp_active_ticks"]``);
the start and the gains of a sphere or a cylinder come from
:mod:`vsasfm.sim.target_defaults` where the configuration leaves them at their defaults.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ...core import kernels as K
from ...core import primitive as KP
from ...core import primitive_run as KR
from ...core.pack import pack_loop
from ...errors import ConfigError
from ...estimation.observer import ActiveSfMObserver
from ...features import cylinder as FC
from ...features import sphere as FS
from ...geometry import pose, pose_from_tu
from ...robots import make_robot
from ..config import CfgLike, typed
from ..scene import PoseInfeasible, intrinsics_of, target_points
from ..types import CASE_SPECS, RunResult, summary_of
from ..types import trace_columns as point_trace_columns
from .setup import avoidance_of, make_controller

#: the targets run by this engine (beside the point targets with the spherical projection)
PRIMITIVE_TARGETS = ("sphere", "cylinder")


def is_primitive(cfg: CfgLike) -> bool:
    """Whether this engine runs the configuration (a sphere, a cylinder, or points under
    the spherical projection)."""
    sc = typed(cfg).scene
    return sc.target in PRIMITIVE_TARGETS or sc.projection == "spherical"


def kind_of(cfg: CfgLike) -> int:
    sc = typed(cfg).scene
    if sc.target == "sphere":
        return KP.KIND_SPHERE
    if sc.target == "cylinder":
        return KP.KIND_CYLINDER
    return KP.KIND_SPOINT


@dataclass(frozen=True)
class PrimitiveScene:
    """A primitive target with its desired and initial poses (see the module docstring).

    ``s_star`` (N, 2): the desired *image points* of the blocks (the ellipse's centre, the
    points, the projection of the axis' middle), what the figures draw; ``f_star`` (N, m_b)
    the desired features, ``chi_star`` (N,) their unknowns; ``geo`` the packed world
    geometry of :func:`vsasfm.core.primitive_run.true_features_into`; ``basis`` (N, m_b, m_t)
    the chart of the task error ``e = B^T (s - s*)`` (:func:`vsasfm.core.primitive.task_basis_into`:
    the identity but for the cylinder, whose 6 features have 4 dof)."""

    kind: int
    robot: Any
    geo: np.ndarray
    wMo: np.ndarray
    wMc_star: np.ndarray
    wMc0: np.ndarray
    q_star: np.ndarray
    q0: np.ndarray
    f_star: np.ndarray
    chi_star: np.ndarray
    s_star: np.ndarray
    basis: np.ndarray

    def features(self, wMc: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """``(s (N, m_b), chi (N,), img (N, 4))`` seen from ``wMc``; ``None`` when the camera
        is inside the primitive or it is behind the image plane."""
        N, mb = self.f_star.shape
        s, chi, img = np.empty((N, mb)), np.empty(N), np.empty((N, 4))
        code = KR.true_features_into(self.kind, self.geo, np.ascontiguousarray(wMc), s, chi,
                                     img)
        return None if code else (s, chi, img)

    def feature_columns(self) -> list[str]:
        """The trace columns of the true features, in the order of ``f_star`` flattened."""
        N, mb = self.f_star.shape
        return [f"s{i}_{k}" for i in range(N) for k in range(mb)]

    def task_columns(self) -> list[str]:
        """The trace columns of the true task error ``e{i}_{j}`` (its goal: 0)."""
        N, _mb, mt = self.basis.shape
        return [f"e{i}_{j}" for i in range(N) for j in range(mt)]

    def task_error(self, s: np.ndarray) -> np.ndarray:
        """The task error ``B^T (s - s*)`` (N m_t) of the features ``s`` (N, m_b)."""
        N, _mb, mt = self.basis.shape
        e = np.empty(N * mt)
        KP.task_error_into(np.ascontiguousarray(s, dtype=np.float64), self.f_star, self.basis,
                           e)
        return e


def _robot_and_home(cfg: CfgLike) -> tuple[Any, np.ndarray]:
    cfg = typed(cfg)
    if cfg.robot.name not in ("gantry", "free"):
        raise ConfigError(f"robot.name: {cfg.robot.name!r} with scene.target = "
                          f"{cfg.scene.target!r} (allowed for spheres, cylinders and "
                          "spherical points: 'gantry', 'free')")
    robot = make_robot(cfg.robot.name)
    if robot.name == "free":
        return robot, np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    q = np.asarray(cfg.scene.home_q, dtype=np.float64)
    if q.shape != (robot.nq,):
        raise ConfigError(f"scene.home_q: has {q.size} values but the {robot.name} has "
                          f"nq = {robot.nq} (allowed: a list of {robot.nq} floats)")
    return robot, q


def image_points(kind: int, f: np.ndarray) -> np.ndarray:
    """The image point (N, 2) of each block of the features ``f`` (N, m_b)."""
    out = np.empty((f.shape[0], 2))
    KP_image_points(kind, np.ascontiguousarray(f), out)
    return out


def KP_image_points(kind: int, f: np.ndarray, out: np.ndarray) -> None:
    for i in range(f.shape[0]):
        if kind == KP.KIND_SPHERE:
            out[i] = FS.ellipse(f[i])[:2]
        else:
            out[i] = f[i, :2] / f[i, 2]


def build_primitive_scene(cfg: CfgLike) -> PrimitiveScene:
    """The :class:`PrimitiveScene` of a resolved configuration; :class:`PoseInfeasible` when
    the primitive is not seen whole from the desired pose or the camera starts inside it."""
    cfg = typed(cfg)
    sc = cfg.scene
    kind = kind_of(cfg)
    robot, q_star = _robot_and_home(cfg)
    wMc_star = robot.camera_pose(q_star)
    wMo = wMc_star @ pose(np.eye(3), [0.0, 0.0, sc.z_star_m])
    if kind == KP.KIND_SPHERE:
        geo = np.array([*wMo[:3, 3], sc.radius_m])
    elif kind == KP.KIND_CYLINDER:
        geo = np.array([*wMo[:3, 3], *wMo[:3, 0], sc.radius_m, 0.5 * sc.axis_length_m])
    else:
        pts = target_points(sc)
        geo = (pts @ wMo[:3, :3].T + wMo[:3, 3]).reshape(-1)
    N = 1 if kind != KP.KIND_SPOINT else geo.size // 3
    mb = KP.BLOCK_SIZE[kind]
    mt = KP.TASK_SIZE[kind]
    base = PrimitiveScene(kind, robot, np.ascontiguousarray(geo), wMo, wMc_star, wMc_star,
                          q_star, q_star, np.zeros((N, mb)), np.zeros(N), np.zeros((N, 2)),
                          np.zeros((N, mb, mt)))
    Kc = intrinsics_of(cfg)
    seen = base.features(wMc_star)
    where = f"scene.target = {sc.target!r} / scene.z_star_m"
    if seen is None:
        raise PoseInfeasible(f"{where}: the camera is inside the target or it is not in front "
                             "of the camera at the desired pose (allowed: a target wholly in "
                             "front of the camera, z_star_m > radius_m)", "desired",
                             "behind_camera")
    f_star, chi_star, img = seen
    wlim, hlim = Kc.width - 1.0, Kc.height - 1.0
    if KR.outside_image_blocks(img, Kc.u0, Kc.v0, Kc.px, Kc.py, 0.0, wlim, hlim):
        raise PoseInfeasible(f"{where}: the target's image leaves the {Kc.width}x{Kc.height} "
                             "image at the desired pose (allowed: a smaller radius_m or a "
                             "larger z_star_m)", "desired", "out_of_image")
    cdMc0 = pose_from_tu(sc.init_translation_m, np.radians(sc.init_rotation_deg))
    wMc0 = wMc_star @ cdMc0
    if robot.name == "free":
        q0 = np.asarray(robot.q_from_pose(wMc0), dtype=np.float64)
    else:
        try:
            q0 = np.asarray(robot.inverse_kinematics(wMc0, q_star), dtype=np.float64)
        except ValueError as exc:
            raise PoseInfeasible("scene.init_translation_m / scene.init_rotation_deg: the "
                                 f"initial camera pose is not reachable ({exc})", "initial",
                                 "unreachable") from None
    seen0 = base.features(wMc0)
    if seen0 is None:
        raise PoseInfeasible("scene.init_translation_m: the camera starts inside the target "
                             "or the target is behind it", "initial", "behind_camera")
    geo = base.geo
    if kind == KP.KIND_CYLINDER and seen0[0][0, 3:] @ f_star[0, 3:] < 0.0:
        # the axis is unoriented: its direction is the one that starts nearest the goal
        geo = geo.copy()
        geo[3:6] = -geo[3:6]
        f_star = f_star.copy()
        f_star[0, 3:] = -f_star[0, 3:]
    f_star = np.ascontiguousarray(f_star)
    basis = np.zeros((N, mb, mt))
    KP.task_basis_into(kind, f_star, basis)
    return PrimitiveScene(kind, robot, geo, wMo, wMc_star, wMc0, q_star, q0, f_star,
                          chi_star.copy(), image_points(kind, f_star), basis)


def chi_hat0_of(kind: int, f0: np.ndarray, z_hat0: float) -> np.ndarray:
    """``chi_hat(0)`` of a structure at the distance ``z_hat0`` (module docstring)."""
    if kind == KP.KIND_SPOINT:
        return np.full(f0.shape[0], 1.0 / z_hat0)
    return np.linalg.norm(f0[:, :3], axis=1) / z_hat0


def trace_columns(n_blocks: int, n_dof: int, mb: int, mt: int) -> list[str]:
    """The trace of a primitive's run: the columns of :func:`vsasfm.sim.types.trace_columns`
    (``x_i, y_i``: the block's image point, ``xm_i, ym_i``: that of the last measurement;
    ``nu``: the norm of the true task error), then the true features ``s{i}_{k}`` and the
    true task error ``e{i}_{j}`` (``m_t`` per block)."""
    cols = point_trace_columns(n_blocks, n_dof)
    cols += [f"s{i}_{k}" for i in range(n_blocks) for k in range(mb)]
    cols += [f"e{i}_{j}" for i in range(n_blocks) for j in range(mt)]
    return cols


def controller_workspace(basis: np.ndarray, n: int) -> Any:
    """The controller's named temporaries (:data:`vsasfm.core.primitive.CONTROLLER_WORK`,
    views of one zeroed buffer) for the chart ``basis`` (N, m_b, m_t), written into its
    field ``basis``, and ``n`` joint velocities."""
    N, mb, mt = basis.shape
    lay = KP.CONTROLLER_WORK
    ws = lay.views(np.zeros(lay.size(N, mb, mt, n)), N, mb, mt, n)
    ws.basis[...] = basis
    return ws


def _check_supported(cfg: CfgLike) -> None:
    cfg = typed(cfg)
    if cfg.robot.plant != "kinematic":
        raise ConfigError(f"robot.plant: {cfg.robot.plant!r} with scene.target = "
                          f"{cfg.scene.target!r} (allowed for primitives: 'kinematic')")
    if cfg.active.strategy not in ("paper", "normalized"):
        raise ConfigError(f"active.strategy: {cfg.active.strategy!r} with scene.target = "
                          f"{cfg.scene.target!r} (allowed for primitives: 'paper', "
                          "'normalized')")
    if cfg.sensing.calibration.strip():
        raise ConfigError("sensing.calibration: a lens is not modelled for primitives "
                          "(allowed: '')")
    if cfg.sensing.mode == "image" and kind_of(cfg) == KP.KIND_SPOINT:
        raise ConfigError("sensing.mode: 'image' is not implemented for points under the "
                          "spherical projection (allowed: 'ideal', 'camera')")


class _Camera:
    """Camera sensing of a primitive (module docstring): the measurement of a frame from the
    true features ``s`` (N, m_b) and the camera pose ``wMc``."""

    def __init__(self, cfg: CfgLike, kind: int, rng: np.random.Generator) -> None:
        cfg = typed(cfg)
        self.kind = kind
        self.noise = cfg.sensing.noise_px
        self.Kc = intrinsics_of(cfg)
        self.rng = rng

    def _px_noise(self, shape: tuple[int, ...]) -> np.ndarray:
        Kc = self.Kc
        return self.rng.standard_normal(shape) * self.noise / np.array([Kc.px, Kc.py])

    def measure(self, s: np.ndarray, wMc: np.ndarray, last: np.ndarray) -> np.ndarray:
        if self.kind == KP.KIND_SPHERE:
            pts = FS.contour_points(s[0], 32)
            if self.noise > 0.0:
                pts = pts + self._px_noise(pts.shape)
            return FS.features_from_conic(FS.fit_conic(pts))[None, :]
        if self.kind == KP.KIND_CYLINDER:
            # each limb: the line through two noisy pixels 150 px either side of its point
            # nearest the principal point
            out = []
            f = 150.0 / self.Kc.px
            for n in FC.limb_normals(s[0]):
                e = np.hypot(n[0], n[1])
                nn, rho = n[:2] / e, -n[2] / e
                p0 = rho * nn
                tg = np.array([-nn[1], nn[0]])
                ends = np.stack([p0 - f * tg, p0 + f * tg])
                if self.noise > 0.0:
                    ends = ends + self._px_noise(ends.shape)
                d = ends[1] - ends[0]
                m = np.array([-d[1], d[0]]) / np.hypot(*d)
                out += [float(m @ ends[0]), float(np.arctan2(m[1], m[0]))]
            return FC.features_from_lines(np.array(out), last[0])[None, :]
        x = s[:, :2] / s[:, 2:3]
        if self.noise > 0.0:
            x = x + self._px_noise(x.shape)
        p = np.column_stack([x, np.ones(len(x))])
        return p / np.linalg.norm(p, axis=1)[:, None]


class _Image(_Camera):
    """Image sensing (sphere, cylinder): the frame rendered by MuJoCo, the ellipse measured
    by its moments, the limbs by edge-fitted lines around the lines the last measurement
    predicts (:mod:`vsasfm.vision.primitives`); a lost measurement ends the run
    (``feature_lost``)."""

    def __init__(self, cfg: CfgLike, kind: int, rng: np.random.Generator,
                 scene: PrimitiveScene) -> None:
        super().__init__(cfg, kind, rng)
        from ...vision.primitives import PrimitiveRenderer

        c = typed(cfg)
        self.renderer = PrimitiveRenderer(self.Kc, scene.wMo, c.scene.target,
                                          c.scene.radius_m, c.scene.axis_length_m)
        self.errors: list[float] = []

    def measure(self, s: np.ndarray, wMc: np.ndarray, last: np.ndarray) -> np.ndarray:
        from ...vision.primitives import measure_ellipse, measure_limbs

        img = self.renderer.render(wMc)
        if self.kind == KP.KIND_SPHERE:
            m = measure_ellipse(img, self.Kc)
            if m is None:
                raise _Lost()
            return FS.features_from_ellipse(*m)[None, :]
        lines = measure_limbs(img, self.Kc, FC.limb_lines(last[0]))
        if lines is None:
            raise _Lost()
        return FC.features_from_lines(lines, last[0])[None, :]


class _Lost(Exception):
    """The image measurement failed (the ellipse or a limb not found)."""


#: the image measurement was lost (the run's ``end_reason`` is ``feature_lost``)
END_LOST = -2

_END_REASON = {
    END_LOST: "feature_lost",
    K.END_COMPLETED: "completed", K.END_CONVERGED: "converged",
    K.END_BEHIND: "point_behind_camera", K.END_OUT_OF_IMAGE: "feature_out_of_image",
    K.END_JOINT_LIMIT: "joint_limit", K.END_NONFINITE_QDD: "numerical_fault",
    K.END_NONFINITE_Q: "numerical_fault", K.END_NONFINITE_S: "numerical_fault",
    K.END_NONFINITE_CHI: "numerical_fault"}


def simulate_primitive(cfg: CfgLike, name: str | None = None,
                       progress: Callable[[int, int], None] | None = None,
                       scene: PrimitiveScene | None = None) -> RunResult:
    """One closed-loop run on a primitive target (see the module docstring)."""
    cfg = typed(cfg)
    _check_supported(cfg)
    sc = build_primitive_scene(cfg) if scene is None else scene
    kind = sc.kind
    spec = CASE_SPECS[cfg.run.case]
    ob = cfg.observer
    observer = ActiveSfMObserver(alpha=ob.alpha, h_mode=ob.h_mode, h_min=ob.h_min,
                                 h_const=ob.h_const, integrator=ob.integrator)
    controller = make_controller(cfg, spec)
    robot = sc.robot
    N, mb = sc.f_star.shape
    n = int(robot.n_dof)
    # the packed gains, observer, robot and limits of the point loop (one packing)
    cst = pack_loop(controller, observer, robot, spec.depth_source, cfg.run.velocity_feedback,
                    np.zeros((1, 2)), None, np.ones(1),
                    cfg.robot.velocity_limits != "off", cfg.robot.acceleration_limits != "off",
                    avoidance_of(cfg))
    g, op, rp, _ss, _cs, _c0, vmax = K.cst_views(cst, 1)
    amax, q_lo, q_hi, jl, lims = K.limit_views(cst, 1)
    hz = cfg.run.control_hz
    n_ticks = int(round(cfg.run.duration_s * hz))
    ip = np.zeros(KR.P_SIZE, dtype=np.int64)
    ip[KR.P_KIND] = kind
    ip[KR.P_STRATEGY] = int(cst[K.C_STRATEGY])
    ip[KR.P_SKIP2] = int(cst[K.C_SKIP2])
    ip[KR.P_HMODE] = int(cst[K.C_HMODE])
    ip[KR.P_INTEG] = int(cst[K.C_INTEG])
    ip[KR.P_DEPTH] = int(cst[K.C_DEPTH])
    ip[KR.P_VELFB] = int(cst[K.C_VELFB])
    ip[KR.P_VLIM] = int(cst[K.C_VLIM])
    ip[KR.P_ALIM] = int(cst[K.C_ALIM])
    ip[KR.P_CMD_EVERY] = hz // cfg.run.command_hz
    ip[KR.P_NTICKS] = n_ticks
    ip[KR.P_IDEAL] = int(cfg.sensing.mode == "ideal")
    qp_on = cfg.control.limits == "qp" and robot.name != "free"
    ip[KR.P_QP] = int(qp_on)
    Kc = intrinsics_of(cfg)
    se = cfg.sensing
    fp = np.zeros(KR.FP_SIZE)
    fp[KR.FP_DT] = 1.0 / hz
    fp[KR.FP_U0], fp[KR.FP_V0], fp[KR.FP_PX], fp[KR.FP_PY] = Kc.u0, Kc.v0, Kc.px, Kc.py
    fp[KR.FP_MARGIN] = se.margin_px
    fp[KR.FP_WLIM] = Kc.width - 1.0 - se.margin_px
    fp[KR.FP_HLIM] = Kc.height - 1.0 - se.margin_px
    fp[KR.FP_STOPNU] = cfg.run.stop_nu
    fp[KR.FP_QPMARGIN] = cfg.control.qp_margin
    fp[KR.FP_TCMD] = 1.0 / int(cfg.run.command_hz)
    q = np.array(sc.q0, dtype=np.float64)
    qd_app = np.zeros(n)
    s0, _chi0, _img0 = sc.features(sc.wMc0)  # type: ignore[misc]
    chi_hat0 = chi_hat0_of(kind, s0, cfg.scene.z_hat0_m)
    st = KR.LOOP_STATE.views(np.zeros(KR.LOOP_STATE.size(N, mb, n)), N, mb, n)
    st.chi_hat[...] = chi_hat0
    scs = np.zeros(KR.SC_SIZE)
    ws = controller_workspace(sc.basis, n)
    tw = KR.RUN_WORK.views(np.zeros(KR.RUN_WORK.size(N, mb, n, robot.nq)), N, mb, n, robot.nq)
    cols = trace_columns(N, n, mb, sc.basis.shape[2])
    buf = np.zeros((n_ticks + 1, len(cols)))
    meas = np.ascontiguousarray(s0.copy())
    geo = sc.geo
    f_star = sc.f_star
    chi_star = np.ascontiguousarray(sc.chi_star)

    def seg(k0: int, k1: int, have: bool, delay: float) -> tuple[int, int]:
        return KR.run_segment(k0, k1, have, meas, delay, ip, fp, g, op, rp, geo, f_star,
                              chi_star, vmax, amax, jl, lims, q_lo, q_hi, q, qd_app, st, scs,
                              ws, tw, buf)

    k, code = 0, KR.END_SEGMENT
    if se.mode == "ideal":
        while code == KR.END_SEGMENT:
            k, code = seg(k, min(k + 1000, n_ticks + 1), False, 0.0)
            if progress is not None:
                progress(min(k, n_ticks), n_ticks)
    else:
        from fractions import Fraction

        rng = np.random.default_rng(cfg.run.seed)
        cam = _Image(cfg, kind, rng, sc) if se.mode == "image" else _Camera(cfg, kind, rng)
        lat = int(round(se.latency_ms * 1e-3 * hz))

        def cap(i: int) -> int:
            r = Fraction(i * hz) / Fraction(se.fps)
            return -((-r.numerator) // r.denominator)

        frame, pending = 0, []  # (delivery tick, measurement)
        tracked = s0.copy()  # the last measurement: what the limbs are searched around
        have, delay = True, 0.0  # the run starts on the exact features of the first capture
        while code == KR.END_SEGMENT:
            while cap(frame) <= k:  # capture: the true features at tick k
                wMc = _pose(robot, q)
                seen = sc.features(wMc)
                if seen is None:
                    code = K.END_BEHIND
                    break
                try:
                    pending.append((cap(frame) + lat, cam.measure(seen[0], wMc, tracked)))
                except (_Lost, ValueError):
                    code = END_LOST
                    break
                tracked = pending[-1][1]
                frame += 1
            if code != KR.END_SEGMENT:
                break
            while pending and pending[0][0] <= k:
                meas[:] = pending.pop(0)[1]
                have, delay = True, lat / hz
            k_next = min(cap(frame), pending[0][0] if pending else n_ticks + 1, n_ticks + 1)
            k_next = max(k_next, k + 1)
            k, code = seg(k, k_next, have, delay)
            have, delay = False, 0.0
            if progress is not None and k % 1000 < (k_next - k + 1):
                progress(min(k, n_ticks), n_ticks)
    if se.mode == "image":
        cam.renderer.close()  # type: ignore[attr-defined]
    n_rows = k
    trace = {c: buf[:n_rows, j].copy() for j, c in enumerate(cols)}
    reason = _END_REASON.get(code, "numerical_fault")
    summary = summary_of(name or cfg.run.case, cfg.run.case, cfg.scene.z_hat0_m, trace, reason,
                         "", chi_hat0, target=cfg.scene.target, feature_kind=_KIND_NAME[kind],
                         chi_true=chi_star.tolist(),
                         chi_hat_final=(trace[f"chi_hat{0}"][-1:].tolist() if n_rows else []),
                         chi_rel_err_final=_rel_err(trace, N))
    extras: dict[str, Any] = {"scene": sc, "engine": "primitive"}
    if qp_on:
        extras["qp_active_ticks"] = int(scs[KR.SC_QP])
    return RunResult(name or cfg.run.case, trace, summary, cfg.to_dict(), extras)


_KIND_NAME = {KP.KIND_SPHERE: "sphere", KP.KIND_SPOINT: "spherical_point",
              KP.KIND_CYLINDER: "cylinder"}


def _rel_err(trace: dict[str, np.ndarray], N: int) -> float | None:
    """``max_i |chi_hat_i - chi_i| / chi_i`` at the end of the run."""
    if len(trace["t"]) == 0:
        return None
    return float(max(abs(trace[f"chi_hat{i}"][-1] - trace[f"chi{i}"][-1])
                     / trace[f"chi{i}"][-1] for i in range(N)))


def _pose(robot: Any, q: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(robot.camera_pose(q), dtype=np.float64)


__all__ = ["PRIMITIVE_TARGETS", "PrimitiveScene", "build_primitive_scene", "is_primitive",
           "simulate_primitive", "trace_columns"]
