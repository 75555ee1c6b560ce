"""Robot kinematics: the :class:`Robot` protocol, a free-flying camera, the Afma6 gantry, and
any URDF arm (:mod:`vsasfm.robots.urdf`, imported on demand: it needs Pinocchio)."""

from __future__ import annotations

from typing import Any

from vsasfm.robots.afma6 import TOOL_CCMOP_EMC, Afma6
from vsasfm.robots.base import Robot
from vsasfm.robots.free import FreeCamera

__all__ = ["ROBOT_NAMES", "TOOL_CCMOP_EMC", "Afma6", "FreeCamera", "Robot", "make_robot"]

#: Names accepted by :func:`make_robot`.
ROBOT_NAMES = ("free", "gantry", "afma6", "urdf")


def make_robot(name: str, **kw: Any) -> Robot:
    """Build a robot model by name.

    Parameters
    ----------
    name : str
        ``"free"`` (:class:`FreeCamera`), ``"gantry"`` / ``"afma6"`` (:class:`Afma6`) or
        ``"urdf"`` (:class:`vsasfm.robots.urdf.UrdfRobot`: ``urdf_path``, ``camera_frame``,
        ``eMc``); case-insensitive.
    **kw
        Keyword arguments of the constructor (e.g. ``eMc=np.eye(4)`` for the gantry).

    Returns
    -------
    Robot

    Raises
    ------
    ValueError
        For an unknown name.
    """
    key = name.strip().lower() if isinstance(name, str) else name
    if key == "free":
        return FreeCamera(**kw)  # type: ignore[return-value]
    if key in ("gantry", "afma6"):
        return Afma6(**kw)  # type: ignore[return-value]
    if key == "urdf":
        from vsasfm.robots.urdf import UrdfRobot  # Pinocchio is imported only for it

        return UrdfRobot(**kw)
    raise ValueError(
        f"unknown robot {name!r}: robot must be one of {', '.join(map(repr, ROBOT_NAMES))}"
    )
