"""Shared helpers for the core tests (features, observer, control, loop).

The reference scene is the one of [P] Sec. IV and of the ViSP reference values: a square of
side 0.25 m, object points ``(-h,-h,0), (h,-h,0), (h,h,0), (-h,h,0)`` with ``h = 0.125``,
stacked in that order; the desired camera pose is 0.5 m in front of the square, optical
axis through its centre, no rotation (ViSP ``cdMo`` = translation ``(0, 0, 0.5)``).

The world frame is the object frame, so ``wMo = I`` unless a scene is built with another
``wMo`` (used to put the square in front of the Afma6 camera).

These are plain functions (imported as ``from conftest import ...``; the tests directory
has no ``__init__.py`` so pytest puts it on ``sys.path``) plus a few fixtures.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from vsasfm.features.points import project
from vsasfm.geometry import pose_from_tu, pose_inv, rot_to_quat

H = 0.125
Z_STAR = 0.5


def square_points(h: float = H) -> np.ndarray:
    """Object points (4, 3) of the square in the object frame, [P] Sec. IV / ViSP order."""
    return np.array([[-h, -h, 0.0], [h, -h, 0.0], [h, h, 0.0], [-h, h, 0.0]])


@dataclass(frozen=True)
class Scene:
    """Points ``P_w`` (N, 3) in the world frame and the desired features."""

    P_w: np.ndarray
    wMc_star: np.ndarray
    s_star: np.ndarray  # (N, 2)
    chi_star: np.ndarray  # (N,)

    @property
    def n(self) -> int:
        return int(self.P_w.shape[0])

    def camera_points(self, wMc: np.ndarray) -> np.ndarray:
        """Points (N, 3) in the camera frame of pose ``wMc``."""
        cMw = pose_inv(wMc)
        return self.P_w @ cMw[:3, :3].T + cMw[:3, 3]

    def features(self, wMc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(s (N, 2), chi (N,))`` seen from the camera pose ``wMc``."""
        return project(self.camera_points(wMc))

    def features_q(self, robot, q) -> tuple[np.ndarray, np.ndarray]:
        """``(s, chi)`` seen by ``robot`` at configuration ``q``."""
        return self.features(robot.camera_pose(q))


def square_scene(wMo: np.ndarray | None = None, z_star: float = Z_STAR) -> Scene:
    """The 4-point square scene; desired camera pose ``wMo @ inv(cdMo)``, cdMo = (0,0,z*)."""
    wMo = np.eye(4) if wMo is None else np.asarray(wMo, float)
    P_o = square_points()
    P_w = P_o @ wMo[:3, :3].T + wMo[:3, 3]
    cdMo = pose_from_tu([0.0, 0.0, z_star], [0.0, 0.0, 0.0])
    wMc_star = wMo @ pose_inv(cdMo)
    s_star, chi_star = project(P_o @ cdMo[:3, :3].T + cdMo[:3, 3])
    return Scene(P_w, wMc_star, s_star, chi_star)


def triangle_scene() -> Scene:
    """Three non-collinear points (m = n = 6: J square and invertible near the goal)."""
    P_w = np.array([[-0.12, -0.10, 0.0], [0.13, -0.08, 0.02], [0.01, 0.14, -0.03]])
    wMc_star = pose_from_tu([0.0, 0.0, -0.5], [0.0, 0.0, 0.0])
    cMw = pose_inv(wMc_star)
    s_star, chi_star = project(P_w @ cMw[:3, :3].T + cMw[:3, 3])
    return Scene(P_w, wMc_star, s_star, chi_star)


def offset_pose(scene: Scene, t=(0.0, 0.0, 0.0), thetau=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Camera pose displaced from the desired one by ``(t, thetau)`` in the desired frame."""
    return scene.wMc_star @ pose_from_tu(t, thetau)


def q_free(wMc: np.ndarray) -> np.ndarray:
    """FreeCamera configuration (position + quaternion) of the pose ``wMc``."""
    q = np.empty(7)
    q[:3] = wMc[:3, 3]
    q[3:] = rot_to_quat(wMc[:3, :3])
    return q


# ----------------------------------------------------------------------------- integration
def rk4_free_camera(scene: Scene, wMc0, u0, accel, t_end: float, dt: float, record=None):
    """RK4 on the free camera's ``(R, p, u)``: ``R_dot = R [w]x``, ``p_dot = R v``,
    ``u_dot = accel(s, chi, q, u, t)`` with ``(s, chi)`` the true features of the pose.

    ``record(t, s, chi, q, u)`` is called at every step (including t = 0 and t_end).
    Returns ``(wMc, u)`` at ``t_end``. The rotation is re-orthonormalized after each step.
    """

    def skew(w):
        return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])

    def unpack(x):
        R = x[:9].reshape(3, 3)
        M = np.eye(4)
        M[:3, :3] = R
        M[:3, 3] = x[9:12]
        return M, x[12:]

    def q_of(M):
        U, _, Vt = np.linalg.svd(M[:3, :3])
        Mo = M.copy()
        Mo[:3, :3] = U @ Vt
        return q_free(Mo)

    def f(x, t):
        M, u = unpack(x)
        s, chi = scene.features(M)
        a = accel(s, chi, q_of(M), u, t)
        R = M[:3, :3]
        return np.concatenate([(R @ skew(u[3:])).ravel(), R @ u[:3], a])

    M0 = np.asarray(wMc0, float)
    x = np.concatenate([M0[:3, :3].ravel(), M0[:3, 3], np.asarray(u0, float)])
    n_steps = int(round(t_end / dt))
    t = 0.0
    for k in range(n_steps + 1):
        M, u = unpack(x)
        if record is not None:
            s, chi = scene.features(M)
            record(t, s, chi, q_of(M), u.copy())
        if k == n_steps:
            break
        k1 = f(x, t)
        k2 = f(x + 0.5 * dt * k1, t + 0.5 * dt)
        k3 = f(x + 0.5 * dt * k2, t + 0.5 * dt)
        k4 = f(x + dt * k3, t + dt)
        x = x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        U, _, Vt = np.linalg.svd(x[:9].reshape(3, 3))
        x[:9] = (U @ Vt).ravel()
        t = (k + 1) * dt
    return unpack(x)


def critically_damped(x0, x0_dot, t, rate: float = 0.4):
    """Solution of ``x_ddot + 2 r x_dot + r^2 x = 0`` (``k_v = 0.8, k_p = 0.16``: r = 0.4).

    ``x(t) = (x0 + (x0_dot + r x0) t) exp(-r t)`` (componentwise; ``t`` may be an array).
    """
    t = np.asarray(t, float)
    x0 = np.asarray(x0, float)
    x0_dot = np.asarray(x0_dot, float)
    tt = t.reshape(t.shape + (1,) * x0.ndim)
    return (x0 + (x0_dot + rate * x0) * tt) * np.exp(-rate * tt)


# ----------------------------------------------------------------------------- ViSP data
def ideal_sim_scene(robot_name: str):
    """The simulator's default scene on ``robot_name`` with ideal sensing."""
    from vsasfm.sim.config import load
    from vsasfm.sim.scene import build_scene

    return build_scene(load(None, [f'robot.name="{robot_name}"', 'sensing.mode="ideal"'],
        profile="paper"))


def moving_state(scene, rng, chi_scale: tuple[float, float]):
    """A random moving state ``(s, chi_hat, q, q_dot)`` near the desired pose of a simulator
    scene, ``chi_hat = chi* x U(chi_scale)``."""
    robot = scene.robot
    q = scene.q0.copy()
    if robot.nq == 6:
        q = q + rng.normal(0.0, 0.03, 6)
    s = scene.s_star + rng.normal(0.0, 0.05, scene.s_star.shape)
    chi = scene.chi_star * rng.uniform(chi_scale[0], chi_scale[1], scene.chi_star.shape)
    qd = rng.normal(0.0, 0.05, robot.n_dof)
    return s, chi, q, qd


def visp_reference_dir() -> Path:
    env = os.environ.get("VSASFM_VISP_REF")
    if env:
        return Path(env)
    return Path(__file__).resolve().parent / "data" / "visp"  # copied from shared/reference


def load_visp(name: str) -> dict:
    path = visp_reference_dir() / name
    if not path.is_file():
        pytest.fail(f"ViSP reference values not found: {path} (they ship in tests/data/visp; "
                    "VSASFM_VISP_REF overrides the folder)")
    with path.open() as fh:
        return json.load(fh)


def visp_array(a) -> np.ndarray:
    """JSON nested list -> float array (``null`` -> NaN)."""
    return np.array(a, dtype=np.float64)


# ----------------------------------------------------------------------------- fixtures
@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20240601)


@pytest.fixture
def scene() -> Scene:
    return square_scene()


def example_robot_data_dir() -> Path | None:
    """The robots folder of the installed ``example-robot-data`` package (the URDFs of the
    ROS world the tests read), ``None`` when the package is absent."""
    import importlib.metadata

    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        return None
    d = Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots")))
    return d if d.is_dir() else None
