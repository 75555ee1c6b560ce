"""Any serial arm described by a URDF, its kinematics from Pinocchio (implements
:class:`vsasfm.robots.base.Robot`).

Frames: ``W`` (the world frame of vsasfm) is the URDF's root link, fixed (no root joint is
added); ``F`` is the URDF frame named ``camera_frame`` (a link, or the frame Pinocchio makes
of a fixed joint); the camera frame is ``C = F @ eMc`` (``eMc = I`` when not given). When
``eMc`` is given, ``C`` is added to the Pinocchio model as an operational frame
(``OP_FRAME``, named :data:`CAMERA_FRAME_NAME`) on ``F``'s joint, so that Pinocchio's
``LOCAL`` frame *is* the camera frame and no twist transform is applied per call.

Configuration: ``q`` has one entry per joint (m or rad), in Pinocchio's joint order
(depth-first from the root: the chain order for a serial arm; :attr:`UrdfRobot.joint_names`).
A continuous joint is an angle in rad here (``nq = n_dof``, ``q`` is Euclidean, as the loop
and :func:`vsasfm.robots.ik.dls_ik` assume); Pinocchio's ``(cos, sin)`` pair is made inside.

Kinematics per call (Pinocchio, ``LOCAL`` = the camera frame):

- ``camera_pose(q) = oMf(q)`` of the camera frame (4x4, ``W`` -> ``C``);
- ``J_C(q) = getFrameJacobian(..., LOCAL)``: camera twist ``u = (v, w)`` in ``C`` from
  ``q_dot``. Pinocchio orders its motions linear first, ``[v; w]``, as ViSP and vsasfm do,
  so no reordering is needed (checked against finite differences in ``tests/test_urdf.py``);
- ``J_C_dot(q, q_dot) = getFrameJacobianTimeVariation(..., LOCAL)`` after
  ``computeJointJacobiansTimeVariation(q, q_dot)``: the componentwise time derivative
  ``d/dt J_C(q + t q_dot)`` at ``t = 0``, the quantity the laws use
  (``u_dot = J_C q_ddot + J_C_dot q_dot``, ``u`` the camera-frame twist components).

Which acceleration: ``J_C_dot q_dot`` is the drift of the *spatial* acceleration of the
camera frame expressed in ``C`` (Featherstone's; Pinocchio's ``data.a`` convention):
``d/dt`` of the body-frame components ``(v, w)``. It is *not* the classical acceleration of
the camera origin, whose linear part is ``cR^T p_ddot = v_dot + w x v``
(Pinocchio's ``getFrameClassicalAcceleration``). The laws differentiate ``s_dot = L_s u``
with ``u`` the components of the twist in the moving camera frame, so they need
``d u / dt`` componentwise, i.e. the spatial one; adding ``w x v`` would be wrong there.
(The issue's wording asks for the "classical" term; the term the laws need is the one
defined by ``d/dt J_C``, checked by finite differences of ``J_C`` along ``q + t q_dot``.)

Cost (measured, 6-dof gantry URDF, 2-core machine): ``computeJointJacobians`` 0.4 us,
``computeJointJacobiansTimeVariation`` 0.6 us, each frame query 0.2-0.5 us. One forward
pass per new ``q`` gives pose and ``J_C``; a second (with velocities) gives ``J_C_dot``.
The last ``q`` (and ``(q, q_dot)``) is cached on its bytes, so ``camera_pose``,
``camera_jacobian`` and ``camera_jacobian_dot`` at the same ``q`` (one loop tick) cost
the two passes once. The cache is a memo of a pure function (results are copies), but it
lives in a mutable Pinocchio ``Data``: a :class:`UrdfRobot` is not thread-safe; give each
thread its own.

Reading (:mod:`vsasfm.robots.urdf_xml`): only the kinematic tree counts (``<transmission>``,
``<ros2_control>``, ``<gazebo>`` ... are dropped), a ``.xacro`` is expanded, the file's size
and faults are checked before Pinocchio parses it (its C++ ``stderr`` is captured into the
one-line message), the joints that do not move the camera are locked, more with
``locked_joints``. ``q`` holds the *active* joints only (:attr:`UrdfRobot.joint_names`);
:attr:`UrdfRobot.locked_joints` the others with their values. Refused with a
:class:`UrdfError` (a ``ValueError``) naming the argument: see
:mod:`~vsasfm.robots.urdf_xml`, and an unknown ``camera_frame``, a non-rigid ``eMc``, an
active joint with ``velocity="0"`` or a bad ``acceleration_limits``.

Limits by joint: position and velocity from the URDF; accelerations from
``acceleration_limits`` (one value per active joint, or a mapping joint name -> value),
else from the tables vsasfm knows matched by joint *name* (Franka's datasheet for
``panda_joint1..7``), else the generic default (10 rad/s^2, 2 m/s^2);
:attr:`UrdfRobot.acceleration_source` says which, per joint.
"""

from __future__ import annotations

import math
import numbers
import os
import sys
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from ..geometry import as_array
from .base import FloatArray
from .urdf_xml import UrdfError, kinematic_xml, plan_locks, read_urdf

try:  # optional dependency: the ``robots`` extra (PyPI ``pin``)
    import pinocchio as pin
except ImportError:  # pragma: no cover - exercised only without pinocchio
    pin = None

__all__ = ["CAMERA_FRAME_NAME", "KNOWN_AMAX", "URDF_DIR", "UrdfError", "UrdfRobot",
           "resolve_urdf_path", "shipped_urdfs"]

#: Folder of the URDFs shipped with vsasfm (``robot.urdf = "package:NAME.urdf"``).
URDF_DIR = Path(__file__).resolve().parent / "urdf"
#: Name of the operational frame added for ``camera_frame @ eMc``.
CAMERA_FRAME_NAME = "vsasfm_camera"
_PACKAGE = "package:"


def shipped_urdfs() -> list[Path]:
    """The ``*.urdf`` files of :data:`URDF_DIR`, sorted by name."""
    return sorted(URDF_DIR.glob("*.urdf"))


def resolve_urdf_path(spec: str | Path, base_dir: str | Path | None = None) -> Path:
    """The file a ``robot.urdf`` value names.

    ``"package:NAME.urdf"`` is ``URDF_DIR / NAME.urdf`` (a shipped URDF); an absolute path
    is itself; a relative path is taken against ``base_dir`` (the configuration file's
    folder; :func:`vsasfm.sim.config.load` already rewrites a file's relative paths so) or,
    when ``None``, the current directory. Existence is not checked here.
    """
    text = str(spec)
    if text.startswith(_PACKAGE):
        return URDF_DIR / text[len(_PACKAGE):]
    p = Path(text).expanduser()
    if not p.is_absolute() and base_dir is not None:
        p = Path(base_dir) / p
    return p


#: Published joint acceleration limits (rad/s^2), by joint name: Franka Emika's datasheet
#: for the Panda (the joint names of Franka's description and of the shipped panda.urdf).
KNOWN_AMAX = {f"panda_joint{i + 1}": v
              for i, v in enumerate((15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0))}
_KNOWN_SOURCE = "Franka Emika datasheet"
#: Generic joint acceleration limits (revolute rad/s^2, prismatic m/s^2), by "is prismatic".
_GENERIC_AMAX = {False: 10.0, True: 2.0}


def _is_prismatic(shortname: str) -> bool:
    return shortname.startswith("JointModelP")


def _parse(xml: str, path: Path) -> tuple[pin.Model, str]:
    """Pinocchio's model of a URDF text, with what its C++ parser (urdfdom) prints captured:
    file descriptors 1 and 2 are redirected around the call. ``(model, output)``; a
    :class:`UrdfError` whose one line carries the parser's words when it fails or reports an
    ``Error`` (urdfdom skips an element it cannot parse, e.g. a malformed ``<inertial>``, and
    goes on: vsasfm does not run on such a partly read file)."""
    with tempfile.TemporaryFile() as tmp:
        sys.stdout.flush()
        sys.stderr.flush()
        saved = (os.dup(1), os.dup(2))
        os.dup2(tmp.fileno(), 1)
        os.dup2(tmp.fileno(), 2)
        err: Exception | None = None
        try:
            model = pin.buildModelFromXML(xml)
        except Exception as exc:  # the parser's own errors (RuntimeError, ValueError, ...)
            err = exc
        finally:
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])
        tmp.seek(0)
        noise = " ".join(tmp.read().decode("utf-8", "replace").split())
    if err is not None or "error" in noise.lower():
        detail = " ".join(f"{err or ''} {noise}".split())[:300]
        raise UrdfError("urdf_path", f"{str(path)!r}: Pinocchio cannot read it ({detail})")
    return model, noise


def _acceleration_limits(names: list[str], prismatic: list[bool],
                         given: Sequence[float] | Mapping[str, float] | None
                         ) -> tuple[FloatArray, tuple[str, ...]]:
    """Per active joint: the given value, else the known table's (by name), else the generic
    default; with the source of each."""
    n = len(names)
    vals = [KNOWN_AMAX.get(jn, _GENERIC_AMAX[pr]) for jn, pr in zip(names, prismatic, strict=True)]
    src = [_KNOWN_SOURCE if jn in KNOWN_AMAX else
           f"generic default ({_GENERIC_AMAX[pr]:g} {'m/s^2' if pr else 'rad/s^2'})"
           for jn, pr in zip(names, prismatic, strict=True)]
    if given is not None:
        if isinstance(given, Mapping):
            items = list(given.items())
            for k, _ in items:
                if k not in names:
                    raise UrdfError("acceleration_limits", f"{k!r} is not an active joint "
                                                           f"(allowed: {', '.join(names)})")
        else:
            seq = list(given)
            if len(seq) != n:
                raise UrdfError("acceleration_limits", f"{len(seq)} values for {n} active "
                                                       f"joints ({', '.join(names)})")
            items = list(zip(names, seq, strict=True))
        for k, v in items:
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Real) \
                    or not v > 0.0 \
                    or not math.isfinite(v):
                raise UrdfError("acceleration_limits", f"{k}: {v!r} (allowed: a finite "
                                                       "number > 0)")
            i = names.index(k)
            vals[i], src[i] = float(v), "given"
    return np.array(vals, dtype=np.float64), tuple(src)


class UrdfRobot:
    """A camera-carrying arm from a URDF file (Pinocchio kinematics; see the module notes).

    Parameters
    ----------
    urdf_path : str or Path
        The URDF file (``"package:NAME.urdf"`` for a shipped one,
        :func:`resolve_urdf_path`).
    camera_frame : str
        A link or frame of the URDF carrying the camera.
    eMc : array_like, shape (4, 4), optional
        Camera pose in ``camera_frame`` (hand-eye transform); default identity (the frame
        is the camera: z optical axis, x right, y down in the image).
    name : str, optional
        Robot name; default ``"urdf:" + the URDF's robot name``.
    locked_joints : mapping, optional
        More joints to lock, name -> value (m, rad), besides those off the camera chain.
    acceleration_limits : sequence or mapping, optional
        Joint acceleration limits (rad/s^2, m/s^2, > 0): one per active joint, or by joint
        name (the others from the known tables or the generic default).

    Attributes
    ----------
    joint_names : tuple of str
        The active joints, in the order of ``q``.
    locked_joints : dict
        The locked joints, name -> value; :attr:`lock_reasons` says why each is locked.
    acceleration_source : tuple of str
        Where each active joint's acceleration limit comes from.
    model : pinocchio.Model
        The constant model of the active joints (with the camera frame added when ``eMc``
        is given).
    parser_output : str
        What Pinocchio's parser printed (captured), usually empty.

    Raises
    ------
    UrdfError
        (a ``ValueError``) naming the argument: see the module notes.
    ImportError
        When Pinocchio is not installed (``pip install vsasfm[robots]``).
    """

    def __init__(self, urdf_path: str | Path, camera_frame: str,
                 eMc: ArrayLike | None = None, name: str | None = None,
                 locked_joints: Mapping[str, float] | None = None,
                 acceleration_limits: Sequence[float] | Mapping[str, float] | None = None
                 ) -> None:
        if pin is None:
            raise ImportError("UrdfRobot needs Pinocchio: pip install 'vsasfm[robots]' "
                              "(PyPI package pin)")
        path = resolve_urdf_path(urdf_path)
        if not isinstance(camera_frame, str) or not camera_frame:
            raise UrdfError("camera_frame", f"expected a link or frame name, got "
                                            f"{camera_frame!r}")
        desc = read_urdf(path)
        plan = plan_locks(desc, camera_frame, locked_joints)
        for jn in plan.active:
            v = desc.joints[jn].velocity
            if v is not None and not v > 0.0:
                raise UrdfError("urdf_path", f"{str(path)!r}: joint {jn!r} has velocity="
                                             f"\"{v:g}\" (a joint that cannot move; allowed: "
                                             "its velocity limit > 0, or lock it with "
                                             "robot.locked_joints)")
        model, noise = _parse(kinematic_xml(desc, plan.locked), path)
        if model.nv == 0:
            raise UrdfError("urdf_path", f"{str(path)!r}: the robot has no movable joint")
        if not model.existFrame(camera_frame):
            frames = sorted({f.name for f in model.frames} - {"universe"})
            raise UrdfError("camera_frame", f"{camera_frame!r} is not a frame of "
                                            f"{str(path)!r} (frames: {', '.join(frames)})")
        body = pin.FrameType.BODY  # a link and a joint of the same name: the link
        fid = (model.getFrameId(camera_frame, body) if model.existFrame(camera_frame, body)
               else next(i for i, f in enumerate(model.frames) if f.name == camera_frame))
        if eMc is not None:
            E = np.array(as_array(eMc, (4, 4), "eMc"), dtype=np.float64)
            R = E[:3, :3]
            if (not np.all(np.isfinite(E)) or np.abs(R.T @ R - np.eye(3)).max() > 1e-9
                    or np.linalg.det(R) < 0.0
                    or np.abs(E[3] - np.array([0.0, 0.0, 0.0, 1.0])).max() > 0.0):
                raise UrdfError("eMc", "must be a finite rigid transform (rotation block, "
                                       "bottom row [0, 0, 0, 1])")
            parent = model.frames[fid]
            placement = parent.placement * pin.SE3(R.copy(), E[:3, 3].copy())
            fid = model.addFrame(pin.Frame(CAMERA_FRAME_NAME, parent.parentJoint, fid,
                                           placement, pin.FrameType.OP_FRAME))
        # q (one value per dof) -> Pinocchio's q: continuous joints are (cos, sin) there
        idx_q = []
        rub_q = []  # Pinocchio q index of the cos of each continuous joint
        rub_v = []  # its index in vsasfm's q
        lo = np.full(model.nv, -np.inf)
        hi = np.full(model.nv, np.inf)
        joint_names = []
        for j in range(1, model.njoints):
            jm = model.joints[j]
            if jm.nv != 1 or jm.nq not in (1, 2):
                raise UrdfError("urdf_path", f"{str(path)!r}: joint {model.names[j]!r} "
                                             f"({jm.shortname()}) is not a 1-dof joint")
            joint_names.append(model.names[j])
            iv, iq = jm.idx_v, jm.idx_q
            if jm.nq == 2:
                rub_q.append(iq)
                rub_v.append(iv)
            else:
                idx_q.append((iv, iq))
                a, b = float(model.lowerPositionLimit[iq]), float(model.upperPositionLimit[iq])
                if not a < b:
                    raise UrdfError("urdf_path", f"{str(path)!r}: joint {model.names[j]!r} "
                                                 f"has limits [{a}, {b}] (need lower < "
                                                 "upper)")
                lo[iv], hi[iv] = a, b
        prism = [_is_prismatic(model.joints[j].shortname()) for j in range(1, model.njoints)]
        amax, asrc = _acceleration_limits(joint_names, prism, acceleration_limits)
        vmax = np.array(model.velocityLimit, dtype=np.float64)
        vmax[~(vmax > 0.0)] = np.inf  # absent (a continuous joint without <limit>): none
        self.name = name if name is not None else f"urdf:{model.name}"
        self.n_dof = int(model.nv)
        self.nq = int(model.nv)
        self.urdf_path = path
        self.camera_frame = camera_frame
        self.eMc = None if eMc is None else np.array(eMc, dtype=np.float64)
        self.joint_names = tuple(joint_names)
        self.locked_joints = dict(plan.locked)
        self.lock_reasons = dict(plan.reasons)
        self.acceleration_source = asrc
        self.parser_output = noise
        self.description = desc
        self.model = model
        self._data = model.createData()
        self._fid = fid
        self._euclid = not rub_q and all(iv == iq for iv, iq in idx_q)
        self._iv = np.array([iv for iv, _ in idx_q], dtype=np.intp)
        self._iq = np.array([iq for _, iq in idx_q], dtype=np.intp)
        self._rub_q = np.array(rub_q, dtype=np.intp)
        self._rub_v = np.array(rub_v, dtype=np.intp)
        self._q_min = lo
        self._q_max = hi
        for a in (self._q_min, self._q_max):  # type: ignore[assignment]
            a.setflags(write=False)  # type: ignore[attr-defined]
        self._amax = amax
        self._amax.setflags(write=False)
        self._vmax = None if np.all(np.isinf(vmax)) else vmax
        if self._vmax is not None:
            self._vmax.setflags(write=False)
        self._key_q = b""
        self._key_qd = b""
        self._M = np.eye(4)
        self._J = np.zeros((6, self.n_dof))
        self._Jd = np.zeros((6, self.n_dof))
        self._LOCAL = pin.ReferenceFrame.LOCAL
        self._shape = (self.n_dof,)

    def joint_report(self) -> dict[str, object]:
        """The active and locked joints (what a run's summary records)."""
        return {"active_joints": list(self.joint_names),
                "locked_joints": {k: float(v) for k, v in self.locked_joints.items()},
                "acceleration_limits_source": list(self.acceleration_source)}

    def __repr__(self) -> str:
        return (f"UrdfRobot({str(self.urdf_path)!r}, camera_frame={self.camera_frame!r}, "
                f"n_dof={self.n_dof})")

    # ------------------------------------------------------------------ helpers
    def _q(self, q: ArrayLike, name: str = "q") -> FloatArray:
        if type(q) is np.ndarray and q.dtype == np.float64 and q.shape == self._shape:
            return q  # the per-tick path: no conversion
        return np.asarray(as_array(q, self._shape, name), dtype=np.float64)

    def pin_q(self, q: ArrayLike) -> FloatArray:
        """Pinocchio's configuration (``model.nq``) of vsasfm's ``q`` (``(cos, sin)`` for
        the continuous joints)."""
        qa = self._q(q)
        if self._euclid:
            return qa
        out = np.empty(self.model.nq)
        out[self._iq] = qa[self._iv]
        a = qa[self._rub_v]
        out[self._rub_q] = np.cos(a)
        out[self._rub_q + 1] = np.sin(a)
        return out

    def _update(self, qa: FloatArray) -> None:
        """Pose and ``J_C`` at ``qa`` (one ``computeJointJacobians``), unless cached."""
        key = qa.tobytes()
        if key == self._key_q:
            return
        m, d = self.model, self._data
        pin.computeJointJacobians(m, d, self.pin_q(qa))
        self._M = pin.updateFramePlacement(m, d, self._fid).homogeneous
        self._J = pin.getFrameJacobian(m, d, self._fid, self._LOCAL).reshape(6, -1)
        self._key_q = key
        self._key_qd = b""

    # ------------------------------------------------------------------ Robot protocol
    def camera_pose(self, q: ArrayLike) -> FloatArray:
        """Camera pose ``wMc`` (4x4): ``oMf`` of the camera frame in the root link's frame."""
        self._update(self._q(q))
        return self._M.copy()

    def camera_jacobian(self, q: ArrayLike) -> FloatArray:
        """``J_C(q)`` (6 x n): camera twist ``(v, w)`` in the camera frame from ``q_dot``
        (Pinocchio's ``LOCAL`` frame Jacobian of the camera frame)."""
        self._update(self._q(q))
        return self._J.copy()

    def camera_jacobian_dot(self, q: ArrayLike, q_dot: ArrayLike) -> FloatArray:
        """``dJ_C/dt`` along ``q_dot`` (6 x n; ``LOCAL`` frame Jacobian time variation):
        ``J_C_dot q_dot`` is the spatial (not classical) acceleration drift, see the
        module notes."""
        self._update_dot(self._q(q), self._q(q_dot, "q_dot"))
        return self._Jd.copy()

    def _update_dot(self, qa: FloatArray, qd: FloatArray) -> None:
        """``J_C`` and ``J_C_dot`` at ``(qa, qd)`` (one ``computeJointJacobiansTimeVariation``,
        which computes ``J`` too), unless cached."""
        kq, kd = qa.tobytes(), qd.tobytes()
        if kq != self._key_q or kd != self._key_qd:
            m, d = self.model, self._data
            pin.computeJointJacobiansTimeVariation(m, d, self.pin_q(qa), qd)
            if kq != self._key_q:
                self._M = pin.updateFramePlacement(m, d, self._fid).homogeneous
                self._J = pin.getFrameJacobian(m, d, self._fid, self._LOCAL).reshape(6, -1)
                self._key_q = kq
            self._Jd = pin.getFrameJacobianTimeVariation(m, d, self._fid,
                                                     self._LOCAL).reshape(6, -1)
            self._key_qd = kd

    def camera_kinematics_into(self, q: FloatArray, q_dot: FloatArray, J_C: FloatArray,
                               J_C_dot: FloatArray) -> None:
        """``J_C(q)`` and ``J_C_dot(q, q_dot)`` written into the given (6 x n) arrays: the
        optional fast hook :class:`vsasfm.loop.ServoLoop` uses each tick (one
        ``computeJointJacobiansTimeVariation``, no copies; ``q``, ``q_dot`` float64 (n,))."""
        self._update_dot(q, q_dot)
        J_C[...] = self._J
        J_C_dot[...] = self._Jd

    def integrate(self, q: ArrayLike, q_dot: ArrayLike, dt: float) -> FloatArray:
        """``q + q_dot * dt`` (every joint is a scalar: ``q`` is Euclidean). Limits are not
        enforced."""
        return self._q(q) + self._q(q_dot, "q_dot") * float(dt)

    def joint_limits(self) -> tuple[FloatArray, FloatArray]:
        """``(q_min, q_max)`` from the URDF ``<limit lower upper>`` (m, rad; read-only);
        ``-inf, +inf`` for a continuous joint."""
        return self._q_min, self._q_max

    def velocity_limits(self) -> FloatArray | None:
        """Max ``|q_dot|`` per joint from the URDF ``<limit velocity>`` (m/s, rad/s;
        read-only, ``inf`` for a joint without one), or ``None`` when no joint has one."""
        return self._vmax

    def acceleration_limits(self) -> FloatArray:
        """Max ``|q_ddot|`` per joint (rad/s^2, m/s^2; read-only). URDF has no acceleration
        limit: the given ``acceleration_limits``, else by joint name Franka's published ones
        for ``panda_joint1..7`` (15, 7.5, 10, 12.5, 15, 20, 20 rad/s^2: the shipped Panda and
        Franka's own description), else generic values, 10 rad/s^2 per revolute and 2 m/s^2
        per prismatic joint (the shipped UR5e and Afma6); :attr:`acceleration_source`."""
        return self._amax

    def limits_violated(self, q: ArrayLike) -> list[int]:
        """Indices ``i`` with ``q[i] < q_min[i]`` or ``q[i] > q_max[i]`` (ascending)."""
        qa = self._q(q)
        bad = (qa < self._q_min) | (qa > self._q_max)
        return np.flatnonzero(bad).tolist() if bad.any() else []

    # ------------------------------------------------------------------ configurations
    def middle_q(self) -> FloatArray:
        """The middle of the joint ranges (0 for a continuous joint): the home
        configuration of a URDF arm when ``scene.home_q`` is not set
        (:func:`vsasfm.sim.scene.home_configuration`, which checks it)."""
        lo, hi = self._q_min, self._q_max
        finite = np.isfinite(lo) & np.isfinite(hi)
        return np.where(finite, 0.5 * (np.where(finite, lo, 0.0) + np.where(finite, hi, 0.0)),
                        0.0)

    def random_q(self, rng: np.random.Generator, margin: float = 0.0) -> FloatArray:
        """A configuration drawn uniformly inside the joint ranges shrunk by ``margin``
        (fraction of each range; a continuous joint in ``[-pi, pi]``)."""
        lo = np.where(np.isfinite(self._q_min), self._q_min, -math.pi)
        hi = np.where(np.isfinite(self._q_max), self._q_max, math.pi)
        w = hi - lo
        return rng.uniform(lo + margin * w, hi - margin * w)
