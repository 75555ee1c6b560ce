"""MuJoCo physics plant of a URDF arm: the URDF robots' alternative to :class:`KinematicPlant`.

Same interface as :class:`vsasfm.sim.plants.KinematicPlant` and
:class:`~vsasfm.sim.plants.mujoco.MujocoGantryPlant` (``q``, ``command(q_dot)``,
``step(dt) -> q``, ``reset``), the held joint-velocity command being the set point of one
PI velocity servo per joint (:mod:`vsasfm.sim.plants.mujoco_servo`, the gantry's servo
model and code) driving a rigid-body model of the arm.

Model: MuJoCo's own URDF import of the same file (:class:`mujoco.MjSpec`), so the joints,
their axes and origins, position limits (``range``), effort limits (``actuatorfrcrange``,
the clamp on each joint's total actuator force) and the links' masses and inertias are the
URDF's. Fixed joints are kept as bodies (``fusestatic`` off), so the camera frame is a body
and the plant reads its pose from a site ``camera`` on it (``camera_frame``, offset by
``eMc``). Added here (:class:`ArmDynamics`): reflected rotor inertia (``armature``),
viscous friction, the servo bandwidth, the time step (implicit-fast integrator, contacts
off: the URDFs have no collision geometry) and gravity ``(0, 0, -g)`` (URDF base frames
have ``z`` up).

Gravity: the drives compensate it exactly (``gravcomp`` on every body +
``actuatorgravcomp`` on every joint, so it counts against the effort limits); without it
(``gravity_compensation=False``) the integral action holds the arm with a static error
``tau_g / ki`` per joint (the real drives of both arms compensate gravity in their own
controllers: that is why it is on by default). Gains: critically damped at ``omega_n`` for the
diagonal of the mass matrix at ``q0`` (an arm's inertia varies with ``q``; the loop stays
well damped for the ratios of a 2 s run). Tracking error of a smooth command, per joint:
``q_ref - q ~ (M a + d v + c(q, q_dot)) / ki`` (``c`` the Coriolis/centrifugal and
off-diagonal inertia terms, not fed forward), the set point ``q_ref`` being the kinematic
plant's ``q``.

Joint order: MuJoCo's depth-first body order, which for a serial chain is the URDF's chain
order (and Pinocchio's): :attr:`MujocoUrdfPlant.joint_names`.

Importing this module imports :mod:`mujoco`; it first calls
:func:`vsasfm.vision.backend.select_gl_backend` (headless OpenGL for a later renderer).
"""

from __future__ import annotations

import logging
import math
import os
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from vsasfm.vision.backend import select_gl_backend

select_gl_backend()

import mujoco  # noqa: E402  (MUJOCO_GL must be chosen before the first import)

from vsasfm.geometry import FloatArray, as_array  # noqa: E402
from vsasfm.robots.urdf_xml import (  # noqa: E402
    UrdfDescription,
    kinematic_xml,
    plan_locks,
    read_urdf,
    resolve_package_uri,
)
from vsasfm.sim.plants.mujoco_servo import (  # noqa: E402
    PiServoPlant,
    add_pi_velocity_servos,
    critical_gains,
)

__all__ = ["MESH_FORMATS", "ArmDynamics", "MujocoUrdfPlant", "compile_model", "urdf_spec"]

_SUPPORTED = (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE)


def _per_joint(v: float | tuple[float, ...], n: int, name: str) -> tuple[float, ...]:
    t = (float(v),) * n if np.isscalar(v) else tuple(float(x) for x in v)  # type: ignore[union-attr, arg-type]
    if len(t) != n or not all(math.isfinite(x) and x >= 0.0 for x in t):
        raise ValueError(f"ArmDynamics.{name} must be one or {n} finite values >= 0")
    return t


@dataclass(frozen=True)
class ArmDynamics:
    """Physical parameters the URDF does not give (SI units).

    Parameters
    ----------
    armature : float or tuple
        Reflected rotor inertia of each drive (kg m^2; one value for all joints, or one per
        joint). Default 0.1, the order of a harmonic-drive joint (rotor ~1e-5 kg m^2 behind
        a ~100:1 gear; MuJoCo Menagerie's Panda and UR5e use 0.1 too).
    damping : float or tuple
        Viscous joint friction (N m s/rad); default 0.1.
    force_limit : tuple, optional
        Peak torque per joint (N m), clamp on the joint's total actuator force; default the
        URDF's ``<limit effort>``.
    servo_bandwidth : float
        ``omega_n`` (rad/s) of the critically damped PI velocity loops. Default 300 rad/s
        (48 Hz, a plausible velocity-loop bandwidth for these drives): the tracking error
        ``~ a / omega_n^2`` is then ~1e-5 rad for the 1-2 rad/s^2 of a smooth visual
        servoing command, i.e. sub-0.1 mm at the camera (at 100 rad/s, the gantry's value,
        it is ~5e-4 rad and 0.5 mm on these arms).
    timestep : float
        MuJoCo time step (s); a control tick ``dt`` must be an integer multiple.
    gravity : float
        Gravity (m/s^2), along ``-z`` of the URDF base.
    gravity_compensation : bool
        The drives feed forward the gravity load (exactly).
    end_stop_margin : float
        The integrated set point is clamped this far (fraction of the joint's travel)
        outside the joint range (see
        :func:`~vsasfm.sim.plants.mujoco_servo.add_pi_velocity_servos`).
    """

    armature: float | tuple[float, ...] = 0.1
    damping: float | tuple[float, ...] = 0.1
    force_limit: tuple[float, ...] | None = None
    servo_bandwidth: float = 300.0
    timestep: float = 5e-4
    gravity: float = 9.81
    gravity_compensation: bool = True
    end_stop_margin: float = 0.01

    def __post_init__(self) -> None:
        if not (self.servo_bandwidth > 0.0 and self.timestep > 0.0 and self.gravity >= 0.0):
            raise ValueError("ArmDynamics: servo_bandwidth, timestep > 0, gravity >= 0")


#: Mesh formats MuJoCo reads; a URDF mesh in another (Collada ``.dae``) is left out.
MESH_FORMATS = (".stl", ".obj", ".msh")
#: The inertia given to a moving link that has none (a kinematic-only URDF): a 1 g point
#: of 1e-6 kg m^2 (negligible beside the drives' 0.1 kg m^2 armature, and MuJoCo needs
#: ``mass, inertia > mjMINVAL`` on every moving body).
MIN_MASS, MIN_INERTIA = 1e-3, 1e-6
log = logging.getLogger("vsasfm")


def _inertia_of(link: ET.Element) -> tuple[float, np.ndarray] | None:
    """``(mass, 3x3 inertia)`` of a link's ``<inertial>``, ``None`` without one."""
    el = link.find("inertial")
    if el is None:
        return None
    m = el.find("mass")
    mass = float(m.get("value", "0")) if m is not None else 0.0
    i = el.find("inertia")
    g = {k: float(i.get(k, "0")) if i is not None else 0.0
         for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
    tensor = np.array([[g["ixx"], g["ixy"], g["ixz"]], [g["ixy"], g["iyy"], g["iyz"]],
                       [g["ixz"], g["iyz"], g["izz"]]])
    return mass, tensor


def _prepare(desc: UrdfDescription, locked: dict[str, float], package_dirs: tuple[str, ...],
             meshes: bool, notes: list[str]) -> tuple[str, bool]:
    """The URDF text MuJoCo compiles: the kinematic tree with the locked joints fixed, the
    visuals dropped (MuJoCo discards them anyway), the collision meshes resolved to absolute
    paths (or dropped, ``meshes=False``), a minimal inertia on the moving links that have
    none. One-line ``ValueError`` naming the link: a missing mesh, a negative mass, a
    non-positive-definite inertia. Returns ``(xml, balance)``: ``balance`` when an inertia
    violates the triangle inequality (MuJoCo's ``balanceinertia`` fixes it, noted)."""
    root = ET.fromstring(kinematic_xml(desc, locked))
    moving_children = {j.child for j in desc.joints.values()
                       if j.moving and j.name not in locked}
    where = repr(str(desc.path))
    dropped: list[str] = []
    fixed_inertia: list[str] = []
    balance = False
    for link in root.findall("link"):
        name = link.get("name", "")
        for v in link.findall("visual"):
            link.remove(v)
        for c in link.findall("collision"):
            mesh = c.find("geometry/mesh")
            if mesh is None:
                continue
            if not meshes:
                link.remove(c)
                continue
            uri = mesh.get("filename", "")
            f = resolve_package_uri(uri, desc.path, package_dirs)
            if f is None:
                raise ValueError(f"robot.urdf: {where}: link {name!r}: mesh {uri!r} not found "
                                 "(searched robot.package_dirs, ROS_PACKAGE_PATH, "
                                 "AMENT_PREFIX_PATH and the folders above the URDF; allowed: "
                                 "a folder holding it in robot.package_dirs, or robot.meshes "
                                 "= false)")
            if f.suffix.lower() not in MESH_FORMATS:
                link.remove(c)
                dropped.append(f.name)
                continue
            mesh.set("filename", str(f))
        inert = _inertia_of(link)
        if inert is not None:
            mass, tensor = inert
            if not (math.isfinite(mass) and np.all(np.isfinite(tensor))) or mass < 0.0:
                raise ValueError(f"robot.urdf: {where}: link {name!r} has mass {mass:g} "
                                 "(allowed: a finite mass >= 0 kg)")
            ev = np.linalg.eigvalsh(tensor)
            if ev[0] < -1e-12 * max(1.0, abs(ev[-1])):
                raise ValueError(f"robot.urdf: {where}: link {name!r} has an inertia that "
                                 f"is not positive semi-definite (principal moments "
                                 f"{np.array2string(ev, precision=3)} kg m^2)")
            if ev[0] + ev[1] < ev[2] * (1.0 - 1e-9):
                balance = True
        if name in moving_children and (inert is None or inert[0] <= MIN_MASS * 1e-6
                                        or np.linalg.eigvalsh(inert[1])[0] <= 1e-12):
            for old in link.findall("inertial"):
                link.remove(old)
            m = inert[0] if inert is not None and inert[0] > MIN_MASS * 1e-6 else MIN_MASS
            el = ET.SubElement(link, "inertial")  # at the link origin
            ET.SubElement(el, "mass", {"value": repr(float(m))})
            ET.SubElement(el, "inertia", {"ixx": repr(MIN_INERTIA), "iyy": repr(MIN_INERTIA),
                                          "izz": repr(MIN_INERTIA), "ixy": "0", "ixz": "0",
                                          "iyz": "0"})
            fixed_inertia.append(name)
    if fixed_inertia:
        notes.append(f"MuJoCo plant: moving link(s) {', '.join(fixed_inertia)} of {where} "
                     f"have no mass or inertia; given a minimal one ({MIN_MASS:g} kg, "
                     f"{MIN_INERTIA:g} kg m^2)")
    if dropped:
        kinds = sorted({Path(d).suffix or "(no extension)" for d in dropped})
        notes.append(f"MuJoCo plant: {len(dropped)} collision mesh(es) in {', '.join(kinds)} "
                     f"(a format MuJoCo does not read) left out, e.g. {dropped[0]!r}; contacts "
                     "are off, the inertias are the URDF's")
    if balance:
        notes.append(f"MuJoCo plant: an inertia of {where} violates the triangle inequality; "
                     "balanced by MuJoCo (compiler balanceinertia)")
    return ET.tostring(root, encoding="unicode"), balance


def urdf_spec(urdf_path: str | os.PathLike[str], dyn: ArmDynamics | None = None,
              camera_frame: str = "camera", eMc: ArrayLike | None = None,
              locked_joints: Mapping[str, float] | None = None,
              package_dirs: tuple[str, ...] = (), meshes: bool = True,
              notes: list[str] | None = None) -> mujoco.MjSpec:
    """The :class:`mujoco.MjSpec` of a URDF arm with ``dyn``'s physics, without servos.

    The URDF is read as :class:`vsasfm.robots.urdf.UrdfRobot` reads it
    (:mod:`vsasfm.robots.urdf_xml`: the kinematic tree only, the joints off the camera chain
    and ``locked_joints`` made fixed), its ``package://`` meshes resolved
    (:func:`~vsasfm.robots.urdf_xml.resolve_package_uri` with ``package_dirs``; none with
    ``meshes=False``). A site ``camera`` is added to the body of ``camera_frame`` at ``eMc``
    (default identity). ``FileNotFoundError`` for a missing file, a one-line ``ValueError``
    naming the link, joint or frame otherwise; ``notes`` (a list) receives what was supplied
    (a minimal inertia, a mesh left out).
    """
    dyn = ArmDynamics() if dyn is None else dyn
    path = os.fspath(urdf_path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"URDF file not found: {path!r}")
    desc = read_urdf(path)
    link = desc.link_of(camera_frame)
    if link is None:
        raise ValueError(f"camera_frame {camera_frame!r} is not a link of {path!r} "
                         f"(links: {desc.links})")
    plan = plan_locks(desc, camera_frame, locked_joints)
    out: list[str] = [] if notes is None else notes
    xml, balance = _prepare(desc, plan.locked, tuple(package_dirs), meshes, out)
    try:
        spec = mujoco.MjSpec.from_string(xml)
    except ValueError as exc:
        raise ValueError(f"robot.urdf: {path!r}: MuJoCo cannot read it "
                         f"({' '.join(str(exc).split())})") from None
    spec.compiler.fusestatic = False  # keep fixed-joint children (flange, camera) as bodies
    spec.compiler.balanceinertia = balance
    spec.option.timestep = dyn.timestep
    spec.option.gravity = [0.0, 0.0, -dyn.gravity]
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    joints = list(spec.joints)
    if not joints:
        raise ValueError(f"URDF {path!r} has no movable joint")
    for j in joints:
        if j.type not in _SUPPORTED:
            raise ValueError(f"URDF joint {j.name!r}: type {j.type.name} is not supported "
                             "(revolute, continuous and prismatic joints only)")
    if len(spec.equalities):
        raise ValueError(f"URDF {path!r}: mimic joints are not supported "
                         f"({[e.name1 for e in spec.equalities]})")
    n = len(joints)
    arm = _per_joint(dyn.armature, n, "armature")
    damp = _per_joint(dyn.damping, n, "damping")
    flim = None if dyn.force_limit is None else _per_joint(dyn.force_limit, n, "force_limit")
    for i, j in enumerate(joints):
        j.armature = arm[i]
        j.damping[0] = damp[i]
        j.actgravcomp = dyn.gravity_compensation
        if flim is not None:
            j.actfrclimited = mujoco.mjtLimited.mjLIMITED_TRUE
            j.actfrcrange = [-flim[i], flim[i]]
    for b in spec.bodies[1:]:
        b.gravcomp = 1.0 if dyn.gravity_compensation else 0.0
    M = np.eye(4) if eMc is None else as_array(eMc, (4, 4), "eMc")
    if link != camera_frame:  # a joint's frame: its child link's origin (Pinocchio's too)
        camera_frame = link
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(M[:3, :3], dtype=np.float64).reshape(-1))
    site = spec.body(camera_frame).add_site()
    site.name = "camera"
    site.pos = M[:3, 3]
    site.quat = quat
    return spec


def compile_model(spec: mujoco.MjSpec, path: str | os.PathLike[str]) -> mujoco.MjModel:
    """``spec.compile()``, MuJoCo's error as one line naming the URDF."""
    try:
        return spec.compile()
    except ValueError as exc:
        raise ValueError(f"robot.urdf: {os.fspath(path)!r}: MuJoCo cannot compile it "
                         f"({' '.join(str(exc).split())})") from None


@dataclass
class MujocoUrdfPlant(PiServoPlant):
    """A URDF arm simulated by MuJoCo, driven by held joint-velocity commands.

    Parameters
    ----------
    urdf_path : str or path
        The URDF (e.g. ``vsasfm/robots/urdf/panda.urdf``).
    q0 : array_like, shape (n,)
        Initial configuration (URDF joint order, :attr:`joint_names`); the arm starts at
        rest, set points at ``q0``; the servo gains are sized on the inertia at ``q0``.
    dyn : ArmDynamics, optional
        Physical parameters the URDF does not give.
    camera_frame : str
        Link carrying the camera (default ``"camera"``, the shipped URDFs' camera link).
    eMc : array_like, shape (4, 4), optional
        Camera pose in ``camera_frame`` (default identity).
    locked_joints : mapping, optional
        Joints held fixed besides those off the camera chain (:func:`urdf_spec`).
    package_dirs : tuple of str
        Folders searched first for ``package://`` meshes.
    meshes : bool
        Load the collision meshes (``False``: the primitive shapes only).

    Attributes
    ----------
    spec : mujoco.MjSpec
        The model's spec (URDF + physics + servos; compile it for a copy of the model).
    model, data : mujoco.MjModel, mujoco.MjData
    joint_names : tuple of str
    notes : list of str
        What the plant supplied (a minimal inertia, meshes left out), also logged.
    kv, ki : ndarray, shape (n,)
        Servo gains (N m s/rad, N m/rad).

    The plant interface (:meth:`command`, :meth:`step`, :meth:`reset`, :attr:`q`,
    :attr:`q_vel`, :attr:`q_ref`, :attr:`fault`, ...) is
    :class:`~vsasfm.sim.plants.mujoco_servo.PiServoPlant`'s.
    """

    urdf_path: str | os.PathLike[str]
    q0: ArrayLike  # type: ignore[assignment]
    dyn: ArmDynamics = field(default_factory=ArmDynamics)
    camera_frame: str = "camera"
    eMc: ArrayLike | None = None
    locked_joints: Mapping[str, float] | None = None
    package_dirs: tuple[str, ...] = ()
    meshes: bool = True
    notes: list[str] = field(init=False, default_factory=list)
    spec: mujoco.MjSpec = field(init=False, repr=False)
    model: mujoco.MjModel = field(init=False, repr=False)
    data: mujoco.MjData = field(init=False, repr=False)
    joint_names: tuple[str, ...] = field(init=False)
    kv: FloatArray = field(init=False)
    ki: FloatArray = field(init=False)
    q_dot: FloatArray = field(init=False)
    fault: str = field(init=False, default="")

    def __post_init__(self) -> None:
        self.spec = urdf_spec(self.urdf_path, self.dyn, self.camera_frame, self.eMc,
                              self.locked_joints, tuple(self.package_dirs), self.meshes,
                              self.notes)
        compile_model(self.spec, self.urdf_path)  # MuJoCo's faults as one line first
        for note in self.notes:
            log.warning("vsasfm: %s", note)
        self.joint_names = tuple(j.name for j in self.spec.joints)
        n = len(self.joint_names)
        q0 = np.array(as_array(self.q0, (n,), "q0"), dtype=np.float64)
        if not np.all(np.isfinite(q0)):
            raise ValueError("q0 must be finite")
        # actearly=False: no v h lead of q over q_ref (see add_pi_velocity_servos)
        add_pi_velocity_servos(self.spec, self.joint_names, self.dyn.end_stop_margin,
                               actearly=False)
        self.kv, self.ki, model = critical_gains(self.spec, self.joint_names, q0,
                                                 self.dyn.servo_bandwidth)
        self._site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "camera")
        self._init_servo_plant(model, q0)

    def camera_pose(self) -> FloatArray:
        """``wMc`` of the camera site (4x4, URDF base frame) at the current ``qpos``."""
        return self._site_pose(self._site)

    def joint_limits(self) -> tuple[FloatArray, FloatArray]:
        """``(q_min, q_max)`` of the MuJoCo joints (the URDF's; ``+-inf`` if unlimited)."""
        r = self.model.jnt_range.copy()
        r[self.model.jnt_limited == 0] = (-np.inf, np.inf)
        return r[:, 0].copy(), r[:, 1].copy()
