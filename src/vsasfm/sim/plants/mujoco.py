"""MuJoCo physics plant of the Afma6 gantry: an alternative to :class:`KinematicPlant`.

Same interface as :class:`vsasfm.sim.plant.KinematicPlant` (``__init__(robot, q0)``, ``q``,
``command(q_dot)``, ``step(dt) -> q``), but the held joint-velocity command is the set point
of six simulated velocity servos driving a rigid-body model of the gantry (masses,
inertias, viscous friction, gravity, force limits, joint end stops) instead of being
integrated exactly.

Kinematic chain (built in memory as an MJCF string, :func:`afma6_mjcf`), world frame = the
Afma6 base frame ``f`` (``+z_f`` points down, so gravity is ``(0, 0, +g)``)::

    slide X (axis x_f) -> slide Y (y_f) -> slide Z (z_f) -> hinge A (z, joint 4)
      -> body at (long_56, 0, 0), hinge B (x, joint 5)
      -> flange body, rotation R0 = [[0,1,0],[0,0,1],[1,0,0]], hinge C (z, q5_eff)

so that the flange frame is ``fMe(q) = T(q0, q1, q2) Rz(q3) T(long_56, 0, 0) Rx(q4) R0
Rz(q5_eff)``, which is the closed form of :meth:`Afma6.fMe` (it factors exactly that way).
MuJoCo has no coupled joint, so the last hinge *is* ``q5_eff = q5 - coupl_56 q4``; the plant
converts in :attr:`q` (``q5 = q5_eff + c q4``), :attr:`q_vel` and :meth:`command`
(``q5eff_dot = q5_dot - c q4_dot``). The camera is a site at ``eMc`` in the flange body.

Servos: each joint has a PI velocity loop (:mod:`vsasfm.sim.plants.mujoco_servo`, shared
with the URDF arms of :mod:`vsasfm.sim.plants.mujoco_urdf`): ``f = kv (v_cmd - v) + ki
integral(v_cmd - v)``, a velocity actuator plus an integrated-velocity actuator whose
activation is the set point ``q_ref``, critically damped at ``omega_n`` for each joint's
inertia ``M_ii`` at the home configuration: ``kv = 2 omega_n M_ii``, ``ki = omega_n^2
M_ii``. The total actuator force of a joint is clamped by ``actuatorfrcrange`` (the drive's
peak force/torque); gravity is compensated by the drives (``gravcomp`` +
``actuatorgravcomp``, so it counts against the force limits) unless
``gravity_compensation=False`` (then the integral action holds the load with a static
position error ``m g / ki``). Tracking error of a smooth command: ``q_ref - q ~ (M a + d v)
/ ki = a / omega_n^2 + d v / ki`` (``d`` the viscous friction): ~10 um for 0.1 m/s^2 at 100
rad/s; the set point ``q_ref`` itself is the kinematic plant's ``q``.

Importing this module imports :mod:`mujoco`; it first calls
:func:`vsasfm.vision.backend.select_gl_backend` so that a later
:class:`~vsasfm.vision.render.TargetRenderer` still gets a headless OpenGL backend.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from vsasfm.vision.backend import select_gl_backend

select_gl_backend()

import mujoco  # noqa: E402  (MUJOCO_GL must be chosen before the first import)

from vsasfm.geometry import FloatArray, as_array  # noqa: E402
from vsasfm.robots.afma6 import Afma6  # noqa: E402
from vsasfm.sim.plants.mujoco_servo import (  # noqa: E402
    PiServoPlant,
    add_pi_velocity_servos,
    critical_gains,
)

__all__ = ["GantryDynamics", "MujocoGantryPlant", "afma6_mjcf"]

#: Joint names in MuJoCo (the last one is the hinge whose angle is ``q5_eff``).
JOINT_NAMES = ("X", "Y", "Z", "A", "B", "C")
#: Flange rotation in the B body: ``fRe(q = 0)`` of the Afma6 closed form.
_R0 = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])


@dataclass(frozen=True)
class GantryDynamics:
    """Physical parameters of the simulated gantry (SI units; per joint ``X, Y, Z, A, B, C``).

    Parameters
    ----------
    masses : tuple of 6 floats
        Mass (kg) of the body moved by each joint alone: X bridge, Y carriage, Z column,
        wrist A housing, wrist B housing, flange + camera. Joint ``X`` thus moves all six.
    armature : tuple of 6 floats
        Reflected rotor inertia of each drive (kg for the slides, kg m^2 for the hinges).
    damping : tuple of 6 floats
        Viscous friction (N s/m, N m s/rad).
    force_limit : tuple of 6 floats
        Peak force/torque of each drive (N, N m), clamp on the joint's total actuator force
        (servo + gravity compensation).
    servo_bandwidth : float
        ``omega_n`` (rad/s) of the critically damped PI velocity loops.
    timestep : float
        MuJoCo time step (s); a control tick ``dt`` must be an integer multiple.
    gravity : float
        Gravity (m/s^2), along ``+z_f`` (down).
    gravity_compensation : bool
        The drives feed forward the gravity load (exactly).
    end_stop_margin : float
        The integrated set point ``q_ref`` is clamped this far (fraction of the joint's
        travel) outside the joint range, so that a run hitting a limit still *crosses* it
        (and the simulator reports ``joint_limit``) instead of stalling just inside.
    """

    masses: tuple[float, ...] = (40.0, 25.0, 15.0, 4.0, 2.5, 1.2)
    armature: tuple[float, ...] = (5.0, 5.0, 5.0, 0.05, 0.05, 0.02)
    damping: tuple[float, ...] = (200.0, 150.0, 100.0, 1.0, 0.5, 0.2)
    force_limit: tuple[float, ...] = (2000.0, 1500.0, 1000.0, 60.0, 40.0, 15.0)
    servo_bandwidth: float = 100.0
    timestep: float = 5e-4
    gravity: float = 9.81
    gravity_compensation: bool = True
    end_stop_margin: float = 0.01

    def __post_init__(self) -> None:
        for name in ("masses", "armature", "damping", "force_limit"):
            v = tuple(float(x) for x in getattr(self, name))
            if len(v) != 6 or not all(math.isfinite(x) and x >= 0.0 for x in v):
                raise ValueError(f"GantryDynamics.{name} must be 6 finite values >= 0")
            object.__setattr__(self, name, v)
        if min(self.masses) <= 0.0 or min(self.force_limit) <= 0.0:
            raise ValueError("GantryDynamics: masses and force limits must be > 0")
        if not (self.servo_bandwidth > 0.0 and self.timestep > 0.0 and self.gravity >= 0.0):
            raise ValueError("GantryDynamics: servo_bandwidth, timestep > 0, gravity >= 0")


def _f(*v: float) -> str:
    return " ".join(repr(float(x)) for x in v)


def _quat(R: FloatArray) -> FloatArray:
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=np.float64).reshape(-1))
    return q


def _box_inertia(m: float, sx: float, sy: float, sz: float) -> tuple[float, float, float]:
    """Diagonal inertia of a solid box of mass ``m`` and full sides ``sx, sy, sz``."""
    return (m * (sy * sy + sz * sz) / 12.0, m * (sx * sx + sz * sz) / 12.0,
            m * (sx * sx + sy * sy) / 12.0)


@dataclass(frozen=True)
class _Body:
    name: str
    joint: str
    jtype: str
    axis: tuple[float, float, float]
    pos: tuple[float, float, float]
    quat: tuple[float, ...] | None
    com: tuple[float, float, float]
    box: tuple[float, float, float]  # full sides of the body's solid box (inertia, visual)


def afma6_mjcf(robot: Afma6, dyn: GantryDynamics | None = None) -> str:
    """MJCF of the Afma6 gantry without its servos (see the module docstring).

    :class:`MujocoGantryPlant` parses it into a :class:`mujoco.MjSpec` and adds the servos
    (:func:`~vsasfm.sim.plants.mujoco_servo.add_pi_velocity_servos`).

    Parameters
    ----------
    robot : Afma6
        Kinematic model (``eMc``, ``coupl_56``, ``long_56``, joint limits).
    dyn : GantryDynamics, optional
        Physical parameters (default :class:`GantryDynamics()`).
    """
    dyn = GantryDynamics() if dyn is None else dyn
    l56 = robot.long_56
    c = robot.coupl_56
    lo, hi = np.array(robot.q_min, dtype=float), np.array(robot.q_max, dtype=float)
    # the hinge is q5_eff = q5 - c q4: its range is the union over the q4 range
    lo[5] = robot.q_min[5] - c * (robot.q_max[4] if c > 0 else robot.q_min[4])
    hi[5] = robot.q_max[5] - c * (robot.q_min[4] if c > 0 else robot.q_max[4])
    m = dyn.masses
    bodies = [
        # gantry carriages: they only translate, so their COM/inertia do not matter
        _Body("x_bridge", "X", "slide", (1, 0, 0), (0, 0, 0), None, (0, 0, -0.6),
              (0.3, 1.6, 0.2)),
        _Body("y_carriage", "Y", "slide", (0, 1, 0), (0, 0, 0), None, (0, 0, -0.45),
              (0.3, 0.3, 0.2)),
        _Body("z_column", "Z", "slide", (0, 0, 1), (0, 0, 0), None, (0, 0, -0.35),
              (0.12, 0.12, 0.7)),
        # wrist: A about the vertical z_f; B about x, long_56 away; flange in e
        _Body("wrist_a", "A", "hinge", (0, 0, 1), (0, 0, 0), None, (0.5 * l56, 0, -0.04),
              (0.14, 0.1, 0.12)),
        _Body("wrist_b", "B", "hinge", (1, 0, 0), (l56, 0, 0), None, (0, 0.04, 0),
              (0.08, 0.12, 0.08)),
        _Body("flange", "C", "hinge", (0, 0, 1), (0, 0, 0), tuple(_quat(_R0)),
              (0.004, 0.0, 0.1), (0.07, 0.07, 0.2)),
    ]
    gc = ' gravcomp="1"' if dyn.gravity_compensation else ""
    agc = "true" if dyn.gravity_compensation else "false"
    lines = [
        '<mujoco model="afma6">',
        '  <compiler angle="radian" autolimits="true"/>',
        f'  <option timestep="{dyn.timestep!r}" gravity="{_f(0.0, 0.0, dyn.gravity)}" '
        'integrator="implicitfast">',
        '    <flag contact="disable"/>',
        "  </option>",
        "  <default>",
        '    <geom contype="0" conaffinity="0" group="1" rgba="0.7 0.7 0.75 1"/>',
        "  </default>",
        "  <worldbody>",
    ]
    indent = "    "
    for i, b in enumerate(bodies):
        q = f' quat="{_f(*b.quat)}"' if b.quat is not None else ""
        lines.append(f'{indent}<body name="{b.name}" pos="{_f(*b.pos)}"{q}{gc}>')
        ind = indent + "  "
        lines.append(
            f'{ind}<joint name="{b.joint}" type="{b.jtype}" axis="{_f(*b.axis)}" '
            f'limited="true" range="{_f(lo[i], hi[i])}" damping="{dyn.damping[i]!r}" '
            f'armature="{dyn.armature[i]!r}" actuatorfrclimited="true" '
            f'actuatorfrcrange="{_f(-dyn.force_limit[i], dyn.force_limit[i])}" '
            f'actuatorgravcomp="{agc}"/>')
        lines.append(f'{ind}<inertial pos="{_f(*b.com)}" mass="{m[i]!r}" '
                     f'diaginertia="{_f(*_box_inertia(m[i], *b.box))}"/>')
        lines.append(f'{ind}<geom type="box" pos="{_f(*b.com)}" '
                     f'size="{_f(*(0.5 * s for s in b.box))}"/>')
        indent = ind
    eMc = robot.eMc
    lines.append(f'{indent}<site name="end_effector" size="0.01"/>')
    lines.append(f'{indent}<site name="camera" pos="{_f(*eMc[:3, 3])}" '
                 f'quat="{_f(*_quat(eMc[:3, :3]))}" size="0.015" rgba="0.1 0.1 0.1 1"/>')
    for _ in bodies:
        indent = indent[:-2]
        lines.append(f"{indent}</body>")
    lines += ["  </worldbody>", "</mujoco>", ""]
    return "\n".join(lines)


@dataclass
class MujocoGantryPlant(PiServoPlant):
    """Afma6 gantry simulated by MuJoCo, driven by held joint-velocity commands.

    Parameters
    ----------
    robot : Afma6
        The kinematic model; the MuJoCo model reproduces its ``fMe`` and ``eMc``.
    q0 : array_like, shape (6,)
        Initial configuration ``[X, Y, Z, A, B, C]`` (Afma6 convention, ``q[5]`` the motor
        coordinate ``q5``, not ``q5_eff``); the robot starts at rest, set points at ``q0``.
    dyn : GantryDynamics, optional
        Physical parameters.

    Attributes
    ----------
    model, data : mujoco.MjModel, mujoco.MjData
    xml : str
        The MJCF of the gantry (:func:`afma6_mjcf`), without the servos.
    spec : mujoco.MjSpec
        The model's spec: ``xml`` plus the servos (compile it for a copy of the model).
    kv, ki : ndarray, shape (6,)
        Servo gains per MuJoCo joint (N s/m or N m s/rad; N/m or N m/rad).
    q_dot : ndarray, shape (6,)
        The held command (Afma6 convention).
    fault : str
        Empty, or why :attr:`q` is NaN (non-finite command, or the MuJoCo warning).

    The plant interface (:meth:`command`, :meth:`step`, :meth:`reset`, :attr:`q`,
    :attr:`q_vel`, :attr:`q_ref`, ...) is :class:`~vsasfm.sim.plants.mujoco_servo.PiServoPlant`'s,
    in the Afma6 convention (``q5``, not ``q5_eff``).
    """

    robot: Afma6
    q0: ArrayLike  # type: ignore[assignment]
    dyn: GantryDynamics = field(default_factory=GantryDynamics)
    model: mujoco.MjModel = field(init=False, repr=False)
    data: mujoco.MjData = field(init=False, repr=False)
    xml: str = field(init=False, repr=False)
    spec: mujoco.MjSpec = field(init=False, repr=False)
    kv: FloatArray = field(init=False)
    ki: FloatArray = field(init=False)
    q_dot: FloatArray = field(init=False)
    fault: str = field(init=False, default="")

    def __post_init__(self) -> None:
        if not isinstance(self.robot, Afma6):
            raise TypeError(f"MujocoGantryPlant needs an Afma6 robot, got {type(self.robot)}")
        q0 = as_array(self.q0, (6,), "q0").copy()
        if not np.all(np.isfinite(q0)):
            raise ValueError("q0 must be finite")
        self.xml = afma6_mjcf(self.robot, self.dyn)
        self.spec = mujoco.MjSpec.from_string(self.xml)
        add_pi_velocity_servos(self.spec, JOINT_NAMES, self.dyn.end_stop_margin)
        # gains from the mass matrix at the home configuration
        self.kv, self.ki, model = critical_gains(
            self.spec, JOINT_NAMES, self._to_mj(self.robot.default_q()),
            self.dyn.servo_bandwidth)
        self._site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "camera")
        self._ee = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "end_effector")
        self._init_servo_plant(model, q0)

    # ------------------------------------------------------------------ conversions
    def _to_mj(self, q: FloatArray) -> FloatArray:
        """Afma6 coordinates -> MuJoCo's: ``q5_eff = q5 - c q4`` (also for velocities)."""
        qm = np.array(q, dtype=np.float64)
        qm[5] = q[5] - self.robot.coupl_56 * q[4]
        return qm

    def _from_mj(self, qm: FloatArray) -> FloatArray:
        """MuJoCo coordinates -> Afma6's: ``q5 = q5_eff + c q4``."""
        q = np.array(qm, dtype=np.float64)
        q[5] = qm[5] + self.robot.coupl_56 * qm[4]
        return q

    # ------------------------------------------------------------------ poses
    def camera_pose(self) -> FloatArray:
        """``wMc`` of the camera site from MuJoCo (4x4; equals ``robot.camera_pose(q)``)."""
        return self._site_pose(self._site)

    def end_effector_pose(self) -> FloatArray:
        """``fMe`` of the flange from MuJoCo (4x4; equals ``robot.fMe(q)``)."""
        return self._site_pose(self._ee)
