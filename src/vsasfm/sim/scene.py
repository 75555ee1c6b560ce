"""The scene of [P] Sec. IV: 4 points at the corners of a square, a desired and an initial pose.

The paper gives neither the initial nor the desired pose. A scenario fixes them as:

- desired camera pose ``wMc*``: the robot's home configuration (gantry: ``Afma6.default_q()``;
  free camera: the world frame), the target square placed ``z_star_m`` in front of it,
  fronto-parallel (``c*Mo = transl(0, 0, z_star)``, the convention of the ViSP references);
- initial camera pose ``wMc0 = wMc* @ c*Mc0`` with ``c*Mc0`` given by ``init_translation_m``
  (m) and ``init_rotation_deg`` (theta-u, deg) in the desired camera frame; for the gantry
  ``q0`` is obtained by inverse kinematics seeded at the home configuration.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..features.points import FloatArray, project
from ..geometry import pose, pose_from_tu, pose_inv
from ..robots import make_robot
from ..robots.base import Robot
from .config import ConfigError


def square_points(side: float) -> FloatArray:
    """Target-frame corners ``(-h,-h,0), (h,-h,0), (h,h,0), (-h,h,0)``, ``h = side/2``."""
    h = 0.5 * side
    return np.array([[-h, -h, 0.0], [h, -h, 0.0], [h, h, 0.0], [-h, h, 0.0]])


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
        cMw = pose_inv(wMc)
        P = self.points_w @ cMw[:3, :3].T + cMw[:3, 3]
        Z = P[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            chi = 1.0 / Z
        return P[:, :2] * chi[:, None], chi, Z


def build_scene(cfg: dict[str, dict[str, Any]]) -> Scene:
    """Build the scene of a resolved configuration (see module docstring)."""
    sc = cfg["scene"]
    robot = make_robot(cfg["robot"]["name"])
    if robot.name == "free":
        q_star = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    else:
        q_star = np.asarray(sc["home_q"], dtype=np.float64)
        bad = robot.limits_violated(q_star)
        if bad:
            raise ConfigError(f"scene.home_q: joint(s) {bad} outside the gantry's joint limits")
    wMc_star = robot.camera_pose(q_star)
    wMo = wMc_star @ pose(np.eye(3), [0.0, 0.0, sc["z_star_m"]])
    pts_o = square_points(sc["side_m"])
    pts_w = pts_o @ wMo[:3, :3].T + wMo[:3, 3]
    cdMc0 = pose_from_tu(sc["init_translation_m"], np.radians(sc["init_rotation_deg"]))
    wMc0 = wMc_star @ cdMc0
    if robot.name == "free":
        q0 = robot.q_from_pose(wMc0)  # type: ignore[attr-defined]
    else:
        try:
            q0 = robot.inverse_kinematics(wMc0, q_star)  # type: ignore[attr-defined]
        except ValueError as exc:
            raise ConfigError(
                f"scene.init_translation_m / scene.init_rotation_deg: the initial camera pose "
                f"is not reachable by the gantry ({exc})"
            ) from None
    cMo_star = pose_inv(wMc_star) @ wMo
    Ps = pts_o @ cMo_star[:3, :3].T + cMo_star[:3, 3]
    s_star, chi_star = project(Ps)
    cMo0 = pose_inv(wMc0) @ wMo
    P0 = pts_o @ cMo0[:3, :3].T + cMo0[:3, 3]
    if np.any(P0[:, 2] <= 0):
        raise ConfigError("scene.init_translation_m: a target point is behind the initial camera")
    return Scene(robot, pts_o, pts_w, wMo, wMc_star, wMc0, q_star, np.asarray(q0), s_star,
                 chi_star)
