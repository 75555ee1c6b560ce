"""The node's safety pieces: the braking ramp, the limit look-ahead, joint-name matching.

A stop (no image, no joint state, a lost feature, a non-finite value, a joint limit about
to be crossed, ``~/enable`` false) must bring the command to zero at once without asking
the robot for more than it can do: an instant jump from ``v`` to 0 is an infinite
deceleration, which a ros2_control hardware interface either refuses or turns into a jerk.
:class:`BrakeRamp` therefore decelerates every joint along the current direction (uniform
scaling, so the camera keeps its path while it stops) at the largest rate the acceleration
limits allow: ``v(t) = v0 (1 - t / T)`` with ``T = max_j |v0_j| / a_j``. The ramp starts at
the first command period after the stop is detected and reaches exactly zero at ``T``
(rounded up to whole command periods); from then on zeros are sent.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from ..features.points import FloatArray

if TYPE_CHECKING:
    from ..robots.base import Robot

__all__ = ["BrakeRamp", "JointMatcher", "clip_to_limits", "limit_ahead"]


class BrakeRamp:
    """Linear deceleration of a velocity command to zero within acceleration limits.

    Parameters
    ----------
    decel : (n,) the deceleration of each joint (m/s^2, rad/s^2), > 0.
    """

    def __init__(self, decel: FloatArray) -> None:
        a = np.asarray(decel, dtype=np.float64)
        if a.ndim != 1 or not np.all(np.isfinite(a)) or np.any(a <= 0):
            raise ValueError(f"decel: expected positive finite decelerations, got {a!r}")
        self.decel = a
        self._v0 = np.zeros(a.size)
        self._t0 = 0.0
        self._T = 0.0

    def start(self, t: float, v0: FloatArray) -> float:
        """Begin braking at ``t`` from the command ``v0``; the time to stop ``T`` (s)."""
        v = np.where(np.isfinite(v0), v0, 0.0)
        self._v0 = v.astype(np.float64)
        self._t0 = float(t)
        self._T = float(np.max(np.abs(v) / self.decel)) if v.size else 0.0
        return self._T

    @property
    def duration(self) -> float:
        return self._T

    def command(self, t: float) -> FloatArray:
        """The braking command at ``t`` (zero from ``t0 + T`` on)."""
        if self._T <= 0.0:
            return np.zeros_like(self._v0)
        f = 1.0 - (t - self._t0) / self._T
        return self._v0 * min(1.0, f) if f > 0.0 else np.zeros_like(self._v0)


def clip_to_limits(v: FloatArray, v_max: FloatArray | None) -> FloatArray:
    """``v`` scaled uniformly into ``|v_j| <= v_max_j`` (a non-finite ``v``: zeros)."""
    if not np.all(np.isfinite(v)):
        return np.zeros_like(v)
    if v_max is None:
        return v
    r = float(np.max(np.abs(v) / v_max))
    return v / r if r > 1.0 else v


def limit_ahead(q: FloatArray, v: FloatArray, decel: FloatArray, horizon: float,
                q_lo: FloatArray, q_hi: FloatArray) -> list[int]:
    """Joints that would cross a limit if braking started after ``horizon`` seconds: the
    position ``q + v horizon + v |v| / (2 a)`` outside ``[q_lo, q_hi]``."""
    stop = q + v * horizon + v * np.abs(v) / (2.0 * decel)
    return np.flatnonzero((stop < q_lo) | (stop > q_hi)).tolist()


class JointMatcher:
    """Picks the configured robot's joints, by name, out of ``sensor_msgs/JointState``.

    ``names``: the robot's joints in its (and the command's) order. A message may list
    more joints (a gripper, another arm) in any order; the matching indices are cached per
    name list, so a driver that always sends the same list costs one lookup.
    """

    def __init__(self, names: Sequence[str]) -> None:
        if len(set(names)) != len(names) or not names:
            raise ValueError(f"joint names: expected distinct names, got {list(names)!r}")
        self.names = tuple(names)
        self._cache: dict[tuple[str, ...], np.ndarray] = {}
        self._set = frozenset(self.names)
        self._matched = False

    def other_publisher(self, msg_names: Sequence[str]) -> bool:
        """Whether a message is another publisher's on the same topic (a gripper's driver
        beside the arm's): none of the robot's joints, after messages with them were seen
        (before, it is a message that cannot be used: the caller says what it holds)."""
        return self._matched and self._set.isdisjoint(msg_names)

    def indices(self, msg_names: Sequence[str]) -> np.ndarray:
        key = tuple(msg_names)
        idx = self._cache.get(key)
        if idx is None:
            pos = {n: i for i, n in enumerate(key)}
            missing = [n for n in self.names if n not in pos]
            if missing:
                raise ValueError(f"name: joints {missing} missing (the message lists "
                                 f"{list(key)[:12]})")
            idx = self._cache[key] = np.array([pos[n] for n in self.names], dtype=np.intp)
            self._matched = True
        return idx

    def extract(self, msg_names: Sequence[str], position: Sequence[float],
                velocity: Sequence[float]) -> tuple[FloatArray, FloatArray]:
        """``(q, q_dot)`` of the robot's joints; ``ValueError`` naming the field for a
        message of the wrong size, a missing joint or a non-finite value. An empty
        ``velocity`` (drivers that publish none) gives ``None`` for ``q_dot``."""
        n = len(msg_names)
        if len(position) != n:
            raise ValueError(f"position: {len(position)} values for {n} names")
        if len(velocity) not in (0, n):
            raise ValueError(f"velocity: {len(velocity)} values for {n} names")
        idx = self.indices(msg_names)
        q = np.asarray(position, dtype=np.float64)[idx]
        qd = (np.asarray(velocity, dtype=np.float64)[idx] if len(velocity)
              else np.full(idx.size, math.nan))
        if not np.all(np.isfinite(q)):
            raise ValueError("position: non-finite value")
        return q, qd


def default_joint_names(robot: Robot, text: str = "") -> tuple[str, ...]:
    """``node.joint_names`` (comma-separated; a name listed twice is a :class:`ConfigError`)
    or the robot's own: ``robot.joint_names`` (a URDF's movable joints, the gantry's
    ``joint_x .. joint_c``), else ``joint1 .. jointN`` for a user's robot object that names
    none."""
    if text.strip():
        names = tuple(n.strip() for n in text.split(",") if n.strip())
        twice = sorted({n for n in names if names.count(n) > 1})
        if twice:
            from ..errors import ConfigError

            raise ConfigError(f"node.joint_names: {', '.join(map(repr, twice))} listed twice "
                              f"in {text!r} (allowed: distinct names, comma-separated, one per "
                              "joint of the robot in its order)")
        return names
    own = getattr(robot, "joint_names", None)
    if own:
        return tuple(own)
    return tuple(f"joint{j + 1}" for j in range(int(robot.n_dof)))
