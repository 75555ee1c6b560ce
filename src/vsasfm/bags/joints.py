"""Joint states matched to a robot by joint name.

A ``sensor_msgs/msg/JointState`` lists ``name[]``, ``position[]`` and ``velocity[]`` in the
publisher's order, often with joints the camera does not depend on (a gripper, a second
arm). :func:`match_joints` maps each of the robot's joints to its column in the message,
by name; the order of the message and any extra joint do not matter.

The robot's names: :attr:`vsasfm.robots.urdf.UrdfRobot.joint_names` (the URDF's, in the
model's order) for a URDF arm. The gantry (:class:`vsasfm.robots.afma6.Afma6`, ViSP's
``vpAfma6``) is not built from a URDF and names its joints only in prose (``q = [X, Y, Z, A,
B, C]``): it carries the names of the package's URDF of the same robot
(``package:afma6.urdf``), :data:`vsasfm.robots.afma6.AFMA6_JOINT_NAMES`, so one bag matches
either model. They
are what ``vsasfm record --format rosbag2`` writes and what ``vsasfm estimate BAG --robot
gantry`` expects.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from ..errors import ConfigError
from ..robots.afma6 import AFMA6_JOINT_NAMES

__all__ = ["AFMA6_JOINT_NAMES", "match_joints", "robot_joint_names"]



def robot_joint_names(robot: Any) -> tuple[str, ...]:
    """The joint names of ``robot`` in its ``q`` order (:data:`AFMA6_JOINT_NAMES` for the
    gantry); a :class:`ConfigError` for a robot without joints (the free camera)."""
    names = getattr(robot, "joint_names", None)
    if names is None:
        raise ConfigError(f"robot.name: {getattr(robot, 'name', robot)!r} has no joints to "
                          "match joint_states against (allowed: 'gantry', 'urdf' with "
                          "robot.urdf; a free camera's motion is a twist topic)")
    names = tuple(str(n) for n in names)
    if len(names) != int(robot.nq):
        raise ConfigError(f"robot.name: {robot.name!r} names {len(names)} joints but has "
                          f"nq = {robot.nq}")
    return names


def match_joints(robot_names: Sequence[str], msg_names: Sequence[str], where: str
                 ) -> list[int]:
    """The column of each of ``robot_names`` in ``msg_names`` (a JointState's ``name``).

    ``where`` names the source in the error (e.g. ``"BAG: /joint_states"``). A robot joint
    absent from the message is a :class:`ConfigError` listing both name lists; joints of
    the message the robot does not have are ignored.
    """
    pos = {}
    for i, n in enumerate(msg_names):
        if n in pos:
            raise ConfigError(f"{where}: joint {n!r} appears twice in a message's name list")
        pos[n] = i
    missing = [n for n in robot_names if n not in pos]
    if missing:
        raise ConfigError(f"{where}: the robot's joint(s) {', '.join(map(repr, missing))} are "
                          f"not in the messages' names [{', '.join(msg_names)}] (the robot "
                          f"has [{', '.join(robot_names)}])")
    return [pos[n] for n in robot_names]
