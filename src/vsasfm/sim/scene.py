"""The scene: a target of N points, a desired and an initial pose.

[P] Sec. IV uses 4 points at the corners of a 0.25 m square (``scene.target = "square"``,
the default); ``"rectangle"`` (``scene.size_m``) and ``"points"`` (``scene.points_m``, any
N >= 3 points, coplanar or not) generalize it (:func:`target_points`); ``"apriltag"``
(``scene.tag_size_m``, ``scene.tag_ids``, ``scene.tag_spacing_m``) takes the corners of
AprilTag 36h11 tags, rendered and detected by image sensing.

The paper gives neither the initial nor the desired pose. A scenario fixes them as:

- desired camera pose ``wMc*``: the robot's home configuration (gantry: ``scene.home_q``;
  free camera: the world frame; a URDF arm, ``robot.name = "urdf"``, and a user's robot:
  see :func:`home_configuration`, i.e. ``scene.home_q`` with one value per active joint, or
  for a URDF arm without ``scene.home_q`` the middle of its joint ranges, checked), the target
  frame placed ``z_star_m`` in front of it, fronto-parallel (``c*Mo = transl(0, 0, z_star)``,
  the convention of the ViSP references);
- initial camera pose ``wMc0 = wMc* @ c*Mc0`` with ``c*Mc0`` given by ``init_translation_m``
  (m) and ``init_rotation_deg`` (theta-u, deg) in the desired camera frame; for the gantry
  ``q0`` is obtained by inverse kinematics seeded at the home configuration (the robot's
  own ``inverse_kinematics`` when it has one, else :func:`vsasfm.robots.ik.dls_ik`: a URDF
  arm's, damped least squares within its joint limits; unreachable is a
  :class:`PoseInfeasible` naming ``scene.init_translation_m / scene.init_rotation_deg``).

Visibility (:func:`visibility_issue`, the one check used here and by
:func:`vsasfm.campaign.plan.pose_infeasibility`): at the desired pose every target point
must be in front of the camera and inside the image (``[0, size - 1]``, intrinsics of
``[sensing]``), else the configuration is an error (nothing could be servoed to it); at the
initial pose a point behind the camera is an error (there is no feature to start from).
An initial pose whose features are in front but outside the image (or inside the
``sensing.margin_px`` band) is *not* an error here: such a run starts and ends at its first
tick with ``end_reason = "feature_out_of_image"`` (tests rely on that end), while a campaign
rejects and redraws it through the same function with the margin.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..core import kernels as K
from ..features.points import FloatArray, interaction_matrix, project
from ..geometry import pose, pose_from_tu, pose_inv
from ..robots import make_robot
from ..robots.base import Robot
from ..robots.ik import dls_ik
from ..vision.intrinsics import CameraIntrinsics

if TYPE_CHECKING:
    from ..vision.calibration import Calibration
from ..vision.tags import board_spacing, tag_corners
from .config import TARGET_KEYS, CfgLike, ConfigError, SceneSection, typed
from .types import Z_MIN


class PoseInfeasible(ConfigError):
    """A target not visible from a pose of the scene; ``pose`` is ``"desired"`` or
    ``"initial"``, ``reason`` one of ``"behind_camera"``, ``"out_of_image"``,
    ``"unreachable"``."""

    def __init__(self, message: str, pose: str, reason: str) -> None:
        super().__init__(message)
        self.pose = pose
        self.reason = reason


def square_points(side: float) -> FloatArray:
    """Target-frame corners ``(-h,-h,0), (h,-h,0), (h,h,0), (-h,h,0)``, ``h = side/2``."""
    h = 0.5 * side
    return np.array([[-h, -h, 0.0], [h, -h, 0.0], [h, h, 0.0], [-h, h, 0.0]])


def rectangle_points(width: float, height: float) -> FloatArray:
    """Corners of a ``width x height`` rectangle in the order of :func:`square_points`."""
    a, b = 0.5 * width, 0.5 * height
    return np.array([[-a, -b, 0.0], [a, -b, 0.0], [a, b, 0.0], [-a, b, 0.0]])


def target_points(sc: SceneSection) -> FloatArray:
    """``(N, 3)`` target-frame points of a resolved ``[scene]`` section.

    ``square``: :func:`square_points` of ``side_m`` (exactly [P]'s points, bit for bit);
    ``rectangle``: :func:`rectangle_points` of ``size_m``; ``points``: ``points_m`` as given
    (validated by :func:`vsasfm.sim.config.check_target`); ``apriltag``: the corners of the
    tags ``tag_ids`` (:func:`vsasfm.vision.tags.tag_corners`: tag ``j`` gives points
    ``4j .. 4j+3`` in OpenCV's corner order; one 0.25 m tag gives exactly the square's
    points).
    """
    kind = sc.target
    if kind in ("sphere", "cylinder"):
        raise ConfigError(f"scene.target: {kind!r} has no points (it runs on the primitive "
                          "engine, vsasfm.sim.engines.primitive: vsasfm run / vsasfm paper)")
    if kind == "square":
        return square_points(sc.side_m)
    if kind == "rectangle":
        return rectangle_points(*sc.size_m)
    if kind == "apriltag":
        return tag_corners(sc.tag_ids, sc.tag_size_m,
                           board_spacing(sc.tag_size_m, sc.tag_spacing_m))
    return np.array(sc.points_m, dtype=np.float64).reshape(-1, 3)


def visibility_issue(P_c: FloatArray, K_: CameraIntrinsics, margin_px: float = 0.0,
                     z_min: float = Z_MIN, lens: FloatArray | None = None
                     ) -> tuple[str, list[int]] | None:
    """Why camera-frame points ``P_c`` (N, 3) are not all seen (``None`` if they are).

    ``("behind_camera", idx)`` when a depth is ``<= z_min``; ``("out_of_image", idx)`` when
    a projection is outside ``[margin, size - 1 - margin]`` (the simulator's loss test; its
    distorted pixel when ``lens``, the coefficients of :func:`lens_of`, is given).
    """
    Z = P_c[:, 2]
    bad = np.flatnonzero(Z <= z_min)
    if bad.size:
        return "behind_camera", bad.tolist()
    s = np.ascontiguousarray(P_c[:, :2] / Z[:, None])
    out = np.zeros(s.shape[0], dtype=np.bool_)
    if lens is not None:
        K.lens_outside_image_mask(s, np.ascontiguousarray(lens, dtype=np.float64), K_.u0,
                                  K_.v0, K_.px, K_.py, float(margin_px), float(K_.width),
                                  float(K_.height), out)
    else:
        K.outside_image_mask(s, K_.u0, K_.v0, K_.px, K_.py, float(margin_px), float(K_.width),
                             float(K_.height), out)
    bad = np.flatnonzero(out)
    if bad.size:
        return "out_of_image", bad.tolist()
    return None


_INTRINSIC_KEYS = ("width", "height", "px", "py", "u0", "v0")


def calibration_of(cfg: CfgLike) -> Calibration | None:
    """The :class:`vsasfm.vision.calibration.Calibration` of ``sensing.calibration``, or
    ``None`` when it is not set (the pinhole camera of ``sensing.width ... v0``).

    The file's intrinsics replace ``sensing.width ... v0``: each of those keys must be left
    at its default or agree with the file, else a :class:`ConfigError` names it (a
    configuration never carries a value that is silently ignored)."""
    cfg = typed(cfg)
    se = cfg.sensing
    if not se.calibration.strip():
        return None
    from ..vision.calibration import load_calibration

    cal = load_calibration(se.calibration)
    from .config import SCHEMA

    for k in _INTRINSIC_KEYS:
        mine, theirs = getattr(se, k), getattr(cal.intrinsics, k)
        if mine != SCHEMA["sensing"][k].default and mine != theirs:
            raise ConfigError(f"sensing.{k}: {mine} disagrees with {theirs} of "
                              f"sensing.calibration = {se.calibration!r} (allowed: leave it "
                              f"at its default, the calibration file sets it, or {theirs})")
    return cal


def camera_as_used(cfg: Mapping[str, Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    """The configuration as written beside a result (``config.toml``): with
    ``sensing.calibration`` set, ``sensing.width ... v0`` hold the calibration file's
    intrinsics (the ones the run used; they agree with the file, so the file loads back
    the same) and a ``[meta]`` table records the lens's distortion ``(k1, k2, p1, p2, k3)``
    and the file read (``[meta]`` is ignored when a configuration is loaded). Without a
    calibration: ``cfg`` unchanged (a copy)."""
    out = {sec: dict(vals) for sec, vals in cfg.items()}
    se = out.get("sensing", {})
    if not str(se.get("calibration", "")).strip():
        return out
    cal = calibration_of(cfg)
    assert cal is not None
    for k in _INTRINSIC_KEYS:
        se[k] = getattr(cal.intrinsics, k)
    from ..vision.calibration import calibration_path

    meta = dict(out.get("meta", {}))
    meta["calibration_file"] = str(calibration_path(se["calibration"]))
    meta["distortion_k1_k2_p1_p2_k3"] = [float(x) for x in cal.dist_array]
    out["meta"] = meta
    return out


def intrinsics_of(cfg: CfgLike) -> CameraIntrinsics:
    """The pinhole intrinsics of the ``[sensing]`` section (of its calibration file when
    ``sensing.calibration`` is set, :func:`calibration_of`)."""
    cfg = typed(cfg)
    se = cfg.sensing
    if se.calibration.strip():
        cal = calibration_of(cfg)
        assert cal is not None
        return cal.intrinsics
    return CameraIntrinsics(se.width, se.height, se.px, se.py, se.u0, se.v0)


def lens_of(cfg: CfgLike) -> tuple[FloatArray, bool] | None:
    """``(dc, undistort)``: the lens's coefficients ``(k1, k2, p1, p2, k3)`` and
    ``sensing.undistort``, or ``None`` for a distortion-free camera (no calibration file, or
    one whose coefficients are all zero: the pinhole path, bit-identical to no file)."""
    cal = calibration_of(cfg)
    if cal is None or not cal.distorts:
        return None
    return cal.dist_array, bool(typed(cfg).sensing.undistort)


def _names(robot: Robot) -> str:
    names = getattr(robot, "joint_names", None)
    return f" ({', '.join(names)})" if names else ""


def _is_shipped_gantry(robot: Robot) -> bool:
    """The shipped gantry URDF (``package:afma6.urdf``, or a copy of it), whose home is the
    gantry's."""
    from .. import robots

    p = getattr(robot, "urdf_path", None)
    ref = Path(robots.__file__).resolve().parent / "urdf" / "afma6.urdf"
    try:
        return p is not None and (Path(p).resolve() == ref
                                  or Path(p).read_bytes() == ref.read_bytes())
    except OSError:
        return False


def home_unset(robot: Robot, sc: SceneSection) -> bool:
    """``scene.home_q`` counts as not set for a URDF arm (a robot with ``middle_q()``) when it
    is left at its default, the gantry's 6 values (except on the shipped gantry URDF, whose
    home they are)."""
    from .config import SCHEMA

    return (callable(getattr(robot, "middle_q", None))
            and list(sc.home_q) == SCHEMA["scene"]["home_q"].default
            and not _is_shipped_gantry(robot))


def home_configuration(robot: Robot, sc: SceneSection) -> FloatArray:
    """Home (desired) configuration of a URDF arm or a user's robot: ``robot.default_q()``
    if it has one; for a URDF arm (:class:`vsasfm.robots.urdf.UrdfRobot`) whose
    ``scene.home_q`` is not set (:func:`home_unset`), the middle of its joint ranges,
    checked by :func:`build_scene` (a near-singular camera Jacobian there is an error
    naming ``scene.home_q``); else ``scene.home_q``, which must have one value per active
    joint: any other length is a :class:`ConfigError` naming ``scene.home_q``, the number
    of joints and their names (a value is never silently replaced).

    (The built-in robots keep their own rule, see :func:`build_scene`: ``scene.home_q`` for
    the gantry, the identity pose for the free camera.)
    """
    if callable(getattr(robot, "default_q", None)):
        return np.asarray(robot.default_q(), dtype=np.float64)  # type: ignore[attr-defined]
    if home_unset(robot, sc):
        return np.asarray(robot.middle_q(), dtype=np.float64)  # type: ignore[attr-defined]
    q = np.asarray(sc.home_q, dtype=np.float64)
    nq = int(getattr(robot, "nq", getattr(robot, "n_dof", 0)))
    if q.shape == (nq,):
        return q
    raise ConfigError(f"scene.home_q: has {q.size} values but robot {robot.name!r} has "
                      f"{nq} active joints{_names(robot)} (allowed: a list of {nq} "
                      "floats" + (", or leave it unset for the middle of the joint ranges)"
                                  if callable(getattr(robot, "middle_q", None)) else ")"))


#: Below this ratio of the smallest to the largest singular value of ``J_C`` the default home
#: configuration (the middle of the joint ranges) is refused as near singular.
HOME_SINGULAR_RATIO = 1e-3


#: The ``robot.*`` key of each :class:`vsasfm.robots.urdf.UrdfError` argument.
_URDF_KEYS = {"urdf_path": "robot.urdf", "camera_frame": "robot.camera_frame",
              "eMc": "robot.eMc", "locked_joints": "robot.locked_joints",
              "acceleration_limits": "robot.acceleration_limits",
              "package_dirs": "robot.package_dirs"}


def urdf_robot(cfg: CfgLike) -> Robot:
    """The :class:`vsasfm.robots.urdf.UrdfRobot` of ``robot.urdf``, ``robot.camera_frame``,
    ``robot.eMc`` (translation m + theta-u deg; all zeros: the frame is the camera),
    ``robot.locked_joints`` and ``robot.acceleration_limits`` (when it gives values).

    Raises :class:`ConfigError` naming the key: a missing, malformed or unsupported URDF
    (``robot.urdf``), an unknown frame (``robot.camera_frame``), Pinocchio not installed
    (``robot.name``).
    """
    rb = typed(cfg).robot
    e = np.asarray(rb.eMc, dtype=np.float64)
    eMc = None if not np.any(e) else pose_from_tu(e[:3], np.radians(e[3:]))
    try:
        amax = None if isinstance(rb.acceleration_limits, str) else rb.acceleration_limits
        return make_robot("urdf", urdf_path=rb.urdf, camera_frame=rb.camera_frame, eMc=eMc,
                          locked_joints=dict(rb.locked_joints), acceleration_limits=amax)
    except ImportError as exc:
        raise ConfigError(f"robot.name: 'urdf' needs Pinocchio ({exc})") from None
    except ValueError as exc:
        key = _URDF_KEYS.get(getattr(exc, "arg", ""), "robot.urdf")
        msg = str(exc).split(": ", 1)[1] if getattr(exc, "arg", None) else str(exc)
        raise ConfigError(f"{key}: {msg}") from None


def _check_home(robot: Robot, sc: SceneSection, q_star: FloatArray) -> None:
    """A home configuration taken by default (``scene.home_q`` not set: the middle of the
    joint ranges) must not be near singular (:data:`HOME_SINGULAR_RATIO`); the target's
    visibility there is checked with every home by :func:`build_scene`."""
    if not home_unset(robot, sc):
        _warn_singular_home(robot, q_star)
        return
    sv = np.linalg.svd(np.asarray(robot.camera_jacobian(q_star)), compute_uv=False)
    if sv.size < 6:  # no home of such an arm lets the camera move in every direction
        raise ConfigError(f"scene.home_q: not set, and the robot has {sv.size} active "
                          f"joint(s){_names(robot)}, fewer than the 6 that move a camera in "
                          "every direction: no default home is taken (allowed: a list of "
                          f"{robot.nq} joint values where the camera sees the target)")
    if sv[-1] <= HOME_SINGULAR_RATIO * sv[0]:
        raise ConfigError(f"scene.home_q: not set, and the default home (the middle of the "
                          f"joint ranges, {np.array2string(q_star, precision=3)}) is a "
                          f"singular configuration of the camera Jacobian (singular values "
                          f"{np.array2string(sv, precision=3)}); allowed: a list of "
                          f"{robot.nq} joint values{_names(robot)} where the camera moves "
                          "freely and sees the target")


_WARNED: set[str] = set()


def _warn_singular_home(robot: Robot, q_star: FloatArray) -> None:
    """A ``scene.home_q`` given for a URDF arm that is near singular
    (:data:`HOME_SINGULAR_RATIO`) is the user's choice, and runs (a run from a wide start
    may converge there): it is not refused, but said once per process on the ``vsasfm``
    logger, since the camera cannot move in every direction at the goal (a start near it
    may leave the image at once)."""
    if not callable(getattr(robot, "middle_q", None)):
        return
    sv = np.linalg.svd(np.asarray(robot.camera_jacobian(q_star)), compute_uv=False)
    if sv.size < 6 or sv[-1] > HOME_SINGULAR_RATIO * sv[0]:
        return
    msg = (f"scene.home_q: {np.array2string(q_star, precision=3)} is near a singular "
           f"configuration of the camera Jacobian of {robot.name!r} (sigma_min / sigma_max = "
           f"{sv[-1] / sv[0]:.2g} <= {HOME_SINGULAR_RATIO:g}): the camera cannot move in every "
           "direction at the goal, a run may end early")
    if msg not in _WARNED:
        _WARNED.add(msg)
        logging.getLogger("vsasfm").warning("vsasfm: %s", msg)


def _singular_home_hint(robot: Robot, q_star: FloatArray) -> str:
    """Why an initial pose near the home may not be reachable from it: a home configuration
    where ``J_C`` is near singular (:data:`HOME_SINGULAR_RATIO`; a stretched elbow, aligned
    wrist axes), from which the camera cannot move in every direction ("" otherwise)."""
    try:
        sv = np.linalg.svd(np.asarray(robot.camera_jacobian(q_star)), compute_uv=False)
    except (np.linalg.LinAlgError, ValueError):
        return ""
    if sv.size < 6:  # said by dls_ik's message
        return ""
    if sv[-1] > HOME_SINGULAR_RATIO * sv[0]:
        return ""
    return (f"; the home configuration {np.array2string(q_star, precision=3)} is singular "
            f"(J_C singular values {np.array2string(sv, precision=3)}), the camera cannot "
            "move in every direction from it (allowed: a scene.home_q away from singular "
            "configurations)")


def _solve_ik(robot: Robot, wMc: FloatArray, seed: FloatArray) -> FloatArray:
    """The robot's own IK (``inverse_kinematics``, or ``q_from_pose`` for a free camera),
    else the generic damped least squares of :func:`vsasfm.robots.ik.dls_ik`."""
    ik = getattr(robot, "inverse_kinematics", None)
    if callable(ik):
        return np.asarray(ik(wMc, seed), dtype=np.float64)
    q_from_pose = getattr(robot, "q_from_pose", None)
    if callable(q_from_pose):
        return np.asarray(q_from_pose(wMc), dtype=np.float64)
    return dls_ik(robot, wMc, seed)


@dataclass(frozen=True)
class Scene:
    robot: Robot
    points_o: FloatArray  # (N, 3) target frame
    points_w: FloatArray  # (N, 3) world frame
    wMo: FloatArray
    wMc_star: FloatArray
    wMc0: FloatArray
    q_star: FloatArray
    q0: FloatArray
    s_star: FloatArray  # (N, 2)
    chi_star: FloatArray  # (N,)

    def features(self, wMc: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(s (N,2), chi (N,), Z (N,))`` of the points seen from ``wMc``; Z may be <= 0."""
        pw = np.ascontiguousarray(self.points_w, dtype=np.float64)
        n = pw.shape[0]
        P, s, chi = np.empty((n, 3)), np.empty((n, 2)), np.empty(n)
        K.project_into(pw, np.ascontiguousarray(wMc, dtype=np.float64), P, s, chi)
        return s, chi, P[:, 2].copy()


def build_scene(cfg: CfgLike, robot: Robot | None = None) -> Scene:
    """Build the scene of a resolved configuration (see module docstring).

    ``robot``: a model satisfying :class:`vsasfm.robots.base.Robot` (e.g. a user's own
    class), used instead of ``cfg.robot.name``; its home configuration is
    :func:`home_configuration`.

    Raises :class:`PoseInfeasible` (a :class:`ConfigError`) when the target is not seen from
    the desired pose, the initial pose is unreachable, or a target point is behind the
    initial camera; :class:`ConfigError` for a home configuration outside the joint limits
    or a singular interaction matrix at the desired pose.
    """
    cfg = typed(cfg)
    sc = cfg.scene
    if sc.projection == "spherical":
        raise ConfigError("scene.projection: 'spherical' points run on the primitive engine "
                          "(vsasfm.sim.engines.primitive: vsasfm run / vsasfm paper), not here")
    label = cfg.robot.name if robot is None else getattr(robot, "name", "robot")
    if robot is None and cfg.robot.name == "urdf":
        robot = urdf_robot(cfg)
        label = f"robot {robot.name!r}"
        q_star = home_configuration(robot, sc)
    elif robot is None:
        robot = make_robot(cfg.robot.name)
        if robot.name == "free":
            q_star = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
        else:
            q_star = np.asarray(sc.home_q, dtype=np.float64)
    else:
        if not isinstance(robot, Robot):
            raise TypeError(f"robot: {robot!r} does not satisfy the vsasfm.robots.base.Robot "
                            "protocol")
        q_star = home_configuration(robot, sc)
    if q_star.shape != (robot.nq,):
        raise ConfigError(f"scene.home_q: has {q_star.size} values but the {label} has "
                          f"nq = {robot.nq} (allowed: a list of {robot.nq} floats)")
    bad = robot.limits_violated(q_star)
    if bad:
        names = getattr(robot, "joint_names", None)
        lim = robot.joint_limits() if names else None
        what = "" if lim is None or not names else " (" + ", ".join(
            f"{names[i]} = {q_star[i]:g} not in [{lim[0][i]:g}, {lim[1][i]:g}]"
            for i in bad) + ")"
        raise ConfigError(f"scene.home_q: joint(s) {bad} outside the {label}'s joint "
                          f"limits{what}")
    _check_home(robot, sc, q_star)
    K = intrinsics_of(cfg)
    wMc_star = robot.camera_pose(q_star)
    wMo = wMc_star @ pose(np.eye(3), [0.0, 0.0, sc.z_star_m])
    pts_o = target_points(sc)
    pts_w = pts_o @ wMo[:3, :3].T + wMo[:3, 3]
    geom_key = f"scene.{TARGET_KEYS[sc.target]}"
    cMo_star = pose_inv(wMc_star) @ wMo
    Ps = pts_o @ cMo_star[:3, :3].T + cMo_star[:3, 3]
    lens = lens_of(cfg)
    issue = visibility_issue(Ps, K, lens=None if lens is None else lens[0])
    if issue is not None and lens is not None and issue[0] != "behind_camera" \
            and visibility_issue(Ps, K, lens=None) is None:
        raise PoseInfeasible(
            f"sensing.calibration: the lens of {cfg.sensing.calibration!r} (distortion "
            f"k1, k2, p1, p2, k3 = {', '.join(f'{c:g}' for c in lens[0])}) puts target "
            f"point(s) {issue[1]} outside the image at the desired pose, where the same "
            "camera without distortion sees them (allowed: the coefficients of a real lens)",
            "desired", issue[0])
    if issue is not None:
        where = "behind the camera" if issue[0] == "behind_camera" else "outside the image"
        if home_unset(robot, sc):
            geom_key = "scene.home_q (not set: the middle of the joint ranges) / " + geom_key
        raise PoseInfeasible(
            f"{geom_key} / scene.z_star_m: target point(s) {issue[1]} are {where} at the "
            f"desired pose (allowed: a target seen whole from the desired pose, whose z axis "
            f"points away from the camera at z_star_m = {sc.z_star_m} m, with the "
            f"{K.width}x{K.height} image of [sensing])", "desired", issue[0])
    s_star, chi_star = project(Ps)
    sv = np.linalg.svd(interaction_matrix(s_star, chi_star), compute_uv=False)
    if sv[-1] <= 1e-6 * sv[0]:
        uv = s_star * np.array([K.px, K.py])
        span = float(np.max(np.linalg.norm(uv[:, None, :] - uv[None, :, :], axis=2)))
        raise ConfigError(f"{geom_key}: the interaction matrix at the desired pose is singular "
                          f"(singular values {np.array2string(sv, precision=3)}; the target "
                          f"spans {span:.3g} px of the image there); allowed: a target whose "
                          "points are not collinear, large enough in the image at "
                          "scene.z_star_m, and, for N = 3, a desired pose off the cylinder "
                          "through them (the P3P singularity)")
    cdMc0 = pose_from_tu(sc.init_translation_m, np.radians(sc.init_rotation_deg))
    wMc0 = wMc_star @ cdMc0
    try:
        q0 = _solve_ik(robot, wMc0, q_star)
    except ValueError as exc:
        raise PoseInfeasible(
            f"scene.init_translation_m / scene.init_rotation_deg: the initial camera pose "
            f"is not reachable by the {label} ({exc}){_singular_home_hint(robot, q_star)}",
            "initial", "unreachable") from None
    cMo0 = pose_inv(wMc0) @ wMo
    P0 = pts_o @ cMo0[:3, :3].T + cMo0[:3, 3]
    issue = visibility_issue(P0, K, z_min=0.0)
    if issue is not None and issue[0] == "behind_camera":
        raise PoseInfeasible(
            f"scene.init_translation_m: target point(s) {issue[1]} are behind the initial "
            "camera", "initial", "behind_camera")
    return Scene(robot, pts_o, pts_w, wMo, wMc_star, wMc0, q_star, np.asarray(q0), s_star,
                 chi_star)
