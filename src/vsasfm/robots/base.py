"""The robot interface used by the controllers, the loop and the simulator.

A robot model is a constant object (pinocchio's *model*): it holds geometry and
limits, never evolving state. Configuration ``q`` and velocity ``q_dot`` go in as
arguments.

Frames: ``W`` is the robot base / world frame, ``C`` the camera frame (z along the
optical axis, x right, y down in the image). The camera twist ``u = (v, w)`` is
expressed in the camera frame ``C`` (ViSP's convention), so ``u = J_C(q) q_dot``.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@runtime_checkable
class Robot(Protocol):
    """Kinematic model of a camera-carrying robot.

    Attributes
    ----------
    name : str
        Short identifier (``"free"``, ``"afma6"``).
    n_dof : int
        Dimension ``n`` of ``q_dot`` (and of ``q`` for a joint-space robot).
    nq : int
        Dimension of the configuration vector ``q`` (7 for the free camera: position +
        unit quaternion; equal to ``n_dof`` for the gantry).
    """

    name: str
    n_dof: int
    nq: int

    def camera_pose(self, q: FloatArray) -> FloatArray:
        """Homogeneous transform ``wMc`` (4x4) of the camera in the world frame."""
        ...

    def camera_jacobian(self, q: FloatArray) -> FloatArray:
        """``J_C(q)`` (6 x n): camera twist in the camera frame from ``q_dot``."""
        ...

    def camera_jacobian_dot(self, q: FloatArray, q_dot: FloatArray) -> FloatArray:
        """``d/dt J_C(q(t))`` along ``q_dot`` (6 x n)."""
        ...

    def integrate(self, q: FloatArray, q_dot: FloatArray, dt: float) -> FloatArray:
        """Configuration after moving with constant ``q_dot`` for ``dt`` seconds."""
        ...

    def joint_limits(self) -> tuple[FloatArray, FloatArray] | None:
        """``(q_min, q_max)`` or ``None`` when the robot has no joint limits."""
        ...

    def limits_violated(self, q: FloatArray) -> list[int]:
        """Indices of the joints outside their limits (empty list when none)."""
        ...
