"""``vsasfm robot URDF``: what vsasfm makes of an arm, the first thing to run on a new one.

Prints the chain from the root link to the camera frame, the active joints (the order of
``q``, with their position, velocity and acceleration limits and where each acceleration
limit comes from), the locked joints with their values and why, the frames a camera can be
put on, and the camera Jacobian at the home configuration: its singular values, the
manipulability ``w = sqrt(det(J_C J_C^T))`` (Yoshikawa; ``sqrt(det(J_C^T J_C))`` for an arm
of fewer than 6 joints) and ``sigma_min / sigma_max``. A home whose ratio is below
:data:`NEAR_SINGULAR` (the ratio below which a run refuses a default home,
``vsasfm.sim.scene.HOME_SINGULAR_RATIO``) is flagged as near singular.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from .urdf_xml import UrdfError, UrdfJoint, read_urdf

#: A home with ``sigma_min / sigma_max`` below this is reported as near singular (the value
#: :func:`vsasfm.sim.scene.build_scene` refuses for a default home).
NEAR_SINGULAR = 1e-3


#: Link names that say "the tool end", best first (matched as substrings, lower case).
TOOL_NAMES = ("tcp", "tool0", "flange", "eef", "end_effector", "ee_link", "tool", "hand")


def default_camera_frame(urdf: str | Path) -> str:
    """Where a camera on the tool would be: among the links named like a tool end
    (:data:`TOOL_NAMES`) the one with the most moving joints above it (ties: the earlier
    name of the list); without such a link, the tip of the longest chain of moving joints.
    Links whose chain holds a joint that cannot be driven (a mimic joint, a joint without
    usable limits, ``velocity="0"``) are passed over when a link with a drivable chain is
    left."""
    desc = read_urdf(urdf)

    def moving(link: str) -> int:
        return sum(desc.joints[j].moving for j in desc.chain(link))

    def refused(j: UrdfJoint) -> bool:  # what UrdfRobot refuses on an active joint
        return j.moving and (j.mimic is not None or bool(j.fault)
                             or (j.velocity is not None and not j.velocity > 0.0))

    links = [ln for ln in desc.links
             if moving(ln) and not any(refused(desc.joints[j]) for j in desc.chain(ln))]
    links = links or desc.links
    named = [(moving(ln), -next(i for i, t in enumerate(TOOL_NAMES) if t in ln.lower()), ln)
             for ln in links if any(t in ln.lower() for t in TOOL_NAMES)]
    if named:
        return max(named)[2]
    return max(links, key=lambda ln: (moving(ln), len(desc.chain(ln))))


def _fmt(x: float) -> str:
    return "-" if not np.isfinite(x) else f"{x:.4g}"


def jacobian_report(J: np.ndarray) -> tuple[np.ndarray, float, float]:
    """``(singular values, manipulability, sigma_min / sigma_max)`` of a camera Jacobian."""
    sv = np.linalg.svd(J, compute_uv=False)
    n = J.shape[1]
    G = J @ J.T if n >= 6 else J.T @ J
    w = float(np.sqrt(max(np.linalg.det(G), 0.0)))
    ratio = float(sv[-1] / sv[0]) if sv[0] > 0 and sv.size >= min(6, n) else 0.0
    if n < 6:  # fewer joints than camera dofs: the camera cannot move freely
        ratio = 0.0
    return sv, w, ratio


def describe(urdf: str | Path, camera_frame: str | None = None,
             home_q: Sequence[float] | None = None,
             locked: dict[str, float] | None = None) -> str:
    """The report (module notes) as text; :class:`UrdfError` for a bad file or frame."""
    from .urdf import UrdfRobot, resolve_urdf_path

    path = resolve_urdf_path(urdf)
    chosen = camera_frame is None
    frame = default_camera_frame(path) if camera_frame is None else camera_frame
    robot = UrdfRobot(path, frame, locked_joints=locked)
    desc = robot.description
    lines = [f"robot {desc.name!r}: {path}",
             f"root link: {desc.root_link}; {len(desc.links)} links, {len(desc.joints)} joints",
             f"camera frame: {frame}" + (" (default: the tool end, see --help; choose with "
                                         "--camera-frame)" if chosen else "")]
    link = desc.link_of(frame) or frame
    chain = desc.chain(link)
    lines.append("chain: " + " -> ".join(
        [desc.root_link] + [f"{j} ({desc.joints[j].kind})" for j in chain]))
    lo, hi = robot.joint_limits()
    vm = robot.velocity_limits()
    am = robot.acceleration_limits()
    lines.append(f"active joints ({robot.n_dof}, the order of q and scene.home_q):")
    w = max(len(n) for n in robot.joint_names)
    lines.append(f"  {'#':>2}  {'name':<{w}}  {'type':<10} {'lower':>9} {'upper':>9} "
                 f"{'velocity':>9} {'accel':>7}  accel source")
    for i, name in enumerate(robot.joint_names):
        v = np.inf if vm is None else vm[i]
        lines.append(f"  {i:>2}  {name:<{w}}  {desc.joints[name].kind:<10} {_fmt(lo[i]):>9} "
                     f"{_fmt(hi[i]):>9} {_fmt(v):>9} {_fmt(am[i]):>7}  "
                     f"{robot.acceleration_source[i]}")
    if robot.locked_joints:
        lines.append(f"locked joints ({len(robot.locked_joints)}):")
        for name, val in robot.locked_joints.items():
            lines.append(f"  {name} = {val:g}  ({robot.lock_reasons.get(name, '')})")
    else:
        lines.append("locked joints: none")
    lines.append("frames: " + ", ".join(f for f in desc.frames() if f))
    if home_q is None:
        q = robot.middle_q()
        what = "home (scene.home_q not set: the middle of the joint ranges)"
    else:
        q = np.asarray(list(home_q), dtype=np.float64)
        if not np.all(np.isfinite(q)):
            raise ConfigError(f"--home-q: {list(home_q)} has a non-finite value (allowed: "
                              f"{robot.n_dof} finite joint values, m or rad)")
        if q.shape != (robot.n_dof,):
            raise ConfigError(f"--home-q: {q.size} values for {robot.n_dof} active joints "
                              f"({', '.join(robot.joint_names)})")
        what = "home (--home-q)"
        bad = robot.limits_violated(q)
        if bad:
            lo_, hi_ = robot.joint_limits()
            raise ConfigError("--home-q: joint(s) outside their limits (" + ", ".join(
                f"{robot.joint_names[i]} = {q[i]:g} not in [{lo_[i]:g}, {hi_[i]:g}]"
                for i in bad) + ")")
    sv, mw, ratio = jacobian_report(robot.camera_jacobian(q))
    M = robot.camera_pose(q)
    lines.append(f"{what}: q = {np.array2string(q, precision=4)}")
    lines.append(f"  camera position {np.array2string(M[:3, 3], precision=4)} m, optical "
                 f"axis {np.array2string(M[:3, 2], precision=3)} (root frame)")
    lines.append(f"  J_C singular values {np.array2string(sv, precision=4)}; manipulability "
                 f"{mw:.4g}; sigma_min/sigma_max {ratio:.3g}"
                 + (f" (near singular at any home: {robot.n_dof} active joints, fewer than "
                    "the 6 that move the camera in every direction)" if robot.n_dof < 6 else
                    " (near singular: choose another scene.home_q)" if ratio < NEAR_SINGULAR
                    else ""))
    if robot.parser_output:
        lines.append(f"parser output: {' '.join(robot.parser_output.split())[:200]}")
    return "\n".join(lines) + "\n"


def _floats(text: str, what: str) -> list[float]:
    try:
        return [float(x) for x in text.replace(",", " ").split()]
    except ValueError:
        raise ConfigError(f"{what}: expected numbers separated by commas, got {text!r}") \
            from None


def cmd_robot(args: argparse.Namespace) -> int:
    """``vsasfm robot URDF [--camera-frame NAME] [--home-q Q] [--lock JOINT=VALUE ...]``
    (registered by :mod:`vsasfm.cli`)."""
    locked = {}
    for item in args.lock:
        name, sep, val = item.partition("=")
        if not sep or not name.strip():
            raise ConfigError(f"--lock: expected JOINT=VALUE, got {item!r}")
        vals = _floats(val, "--lock")
        if len(vals) != 1:
            raise ConfigError(f"--lock: expected one value for {name.strip()!r}, got {val!r}")
        if name.strip() in locked:
            raise ConfigError(f"--lock: {name.strip()!r} is given twice (allowed: one value "
                              "per joint)")
        locked[name.strip()] = vals[0]
    home = None if args.home_q is None else _floats(args.home_q, "--home-q")
    try:
        text = describe(args.urdf, args.camera_frame, home, locked or None)
    except ImportError as exc:
        raise ConfigError(f"URDF: needs Pinocchio ({exc})") from None
    except UrdfError as exc:
        key = {"urdf_path": "URDF", "camera_frame": "--camera-frame",
               "locked_joints": "--lock"}.get(exc.arg, "URDF")
        raise ConfigError(f"{key}: {str(exc).split(': ', 1)[1]}") from None
    print(text, end="")
    return 0


__all__ = ["NEAR_SINGULAR", "TOOL_NAMES", "cmd_robot", "default_camera_frame", "describe",
           "jacobian_report"]
