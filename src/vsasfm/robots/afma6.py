"""The paper's 6-dof Afma6 gantry, modelled exactly as ViSP's ``vpAfma6`` (ViSP 3.5.0).

Joints ``q = [X, Y, Z, A, B, C]``: ``q[0..2]`` prismatic translations along the base
axes (m), ``q[3..5]`` revolute (rad). Joint 5 is mechanically coupled to joint 4: the
model uses ``q5_eff = q[5] - coupl_56 * q[4]``. With ``c1, s1 = cos/sin q[3]``,
``c2, s2 = cos/sin q[4]``, ``c3, s3 = cos/sin q5_eff`` the end-effector pose in the base
frame ``f`` (= the world frame ``W`` of :mod:`vsasfm.robots.base`) is::

    fRe = [[ s1 s2 c3 + c1 s3, -s1 s2 s3 + c1 c3, -s1 c2],
           [-c1 s2 c3 + s1 s3,  c1 s2 s3 + s1 c3,  c1 c2],
           [ c2 c3,            -c2 s3,             s2   ]]
    fte = [q0 + long_56 c1, q1 + long_56 s1, q2]

and the camera pose is ``fMc = fMe @ eMc`` (``eMc``: camera mounting, by default ViSP's
``TOOL_CCMOP`` calibration). ``eJe`` maps ``q_dot`` to the end-effector twist expressed
in the end-effector frame; the camera twist in the camera frame is
``v_c = cVe @ eJe(q) @ q_dot`` with ``cVe = vpVelocityTwistMatrix(inverse(eMc))``.

Sources of the constants: ViSP 3.5.0 ``vpAfma6`` / ``vpSimulatorAfma6`` defaults, as
recorded in ``shared/reference/visp/afma6_cases.json`` (``parameters`` and
``tools_eMc[0]``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike

from vsasfm.core import kernels as K
from vsasfm.core.pack import pack_robot
from vsasfm.geometry import FloatArray, as_array, pose_inv, so3_log, velocity_twist_matrix

__all__ = [
    "AFMA6_COUPL_56",
    "AFMA6_LONG_56",
    "AFMA6_A_MAX",
    "AFMA6_Q_MAX",
    "AFMA6_Q_MIN",
    "AFMA6_V_MAX",
    "TOOL_CCMOP_EMC",
    "Afma6",
]

#: Coupling factor between joints 5 and 6 (ViSP ``vpAfma6::_coupl_56``).
AFMA6_COUPL_56 = 0.009091
#: Offset between axes 5 and 6, m (ViSP ``vpAfma6::_long_56``).
AFMA6_LONG_56 = -0.06924
#: Software joint limits (ViSP ``vpAfma6::_joint_min`` / ``_joint_max``), m and rad.
AFMA6_Q_MIN = (-0.6501, -0.6001, -0.5001, -2.7301, -0.1001, -1.5901)
AFMA6_Q_MAX = (0.7001, 0.5201, 0.4601, 2.7301, 2.4801, 1.5901)
#: Joint velocity limits (m/s for the 3 prismatic joints, rad/s for the 3 revolute ones).
#: Rotations: ViSP's ``vpRobot::maxRotationVelocityDefault`` (0.7 rad/s), the saturation
#: ``vpRobotAfma6`` applies by default. Translations: 0.5 m/s, above ViSP's 0.2 m/s default
#: software saturation, which the paper's own case 1 exceeds (0.30 m/s on the vertical axis
#: from the default start) on this very robot: the hardware allows at least that much.
AFMA6_V_MAX = (0.5, 0.5, 0.5, 0.7, 0.7, 0.7)
#: Joint acceleration limits (m/s^2, rad/s^2): ViSP publishes none for the Afma6; 1 m/s^2
#: and 2 rad/s^2 are plausible for a gantry of its size, and more than twice what the
#: paper's scenarios ask (README, "Joint limits").
AFMA6_A_MAX = (1.0, 1.0, 1.0, 2.0, 2.0, 2.0)

#: Camera mounting ``eMc`` of ViSP's ``vpAfma6::TOOL_CCMOP`` (projection without
#: distortion): ``t = (0.0117, 0.0033, 0.2272)`` m, ``vpRxyzVector`` rotation
#: ``Rx(164.35 deg) Ry(89.64 deg) Rz(-73.05 deg)``. Doubles copied from
#: ``afma6_cases.json`` ``tools_eMc[0].eMc.matrix`` (ViSP 3.5.0 output).
TOOL_CCMOP_EMC = (
    (0.0018317693203412728, 0.006010201265265396, 0.9999802608561371, 0.0117),
    (0.9997410569356338, -0.02269242709552799, -0.0016949423990506207, 0.0033),
    (0.02268179222149358, 0.9997244276465715, -0.00605021225708998, 0.2272),
    (0.0, 0.0, 0.0, 1.0),
)

_TWO_PI = 2.0 * math.pi
# |cos q4| below which the wrist is treated as singular in the inverse kinematics.
_IK_SINGULAR_C2 = 1e-9


def _readonly(a: FloatArray) -> FloatArray:
    a.setflags(write=False)
    return a


def _default_emc() -> FloatArray:
    return np.array(TOOL_CCMOP_EMC, dtype=np.float64)


def _default_qmin() -> FloatArray:
    return np.array(AFMA6_Q_MIN, dtype=np.float64)


def _default_qmax() -> FloatArray:
    return np.array(AFMA6_Q_MAX, dtype=np.float64)


#: The gantry's joint names, in ``q`` order: the three prismatic axes ``X, Y, Z`` (m) and the
#: three revolute wrist axes ``A, B, C`` (rad) of ViSP's ``vpAfma6``, named as in the
#: package's URDF of the same robot (``package:afma6.urdf``), so that one ``JointState``
#: stream (a bag, a ROS 2 topic) matches either model.
AFMA6_JOINT_NAMES: tuple[str, ...] = ("joint_x", "joint_y", "joint_z", "joint_a", "joint_b",
                                      "joint_c")


@dataclass(frozen=True, eq=False)
class Afma6:
    """Kinematic model of the Afma6 gantry carrying a camera (implements :class:`Robot`).

    Parameters
    ----------
    eMc : array_like, shape (4, 4), optional
        Camera pose in the end-effector frame. Default: ViSP's ``TOOL_CCMOP``
        (:data:`TOOL_CCMOP_EMC`); pass ``np.eye(4)`` for the bare end effector.
    coupl_56 : float, optional
        Coupling factor between joints 5 and 6 (default ViSP value).
    long_56 : float, optional
        Offset between axes 5 and 6, m (default ViSP value).
    q_min, q_max : array_like, shape (6,), optional
        Joint limits (m, rad); default ViSP's software limits.
    v_max : array_like, shape (6,) or None, optional
        Joint velocity limits (m/s, rad/s) that the simulator enforces on the command
        (``robot.velocity_limits``); default :data:`AFMA6_V_MAX`; ``None``: none.
    a_max : array_like, shape (6,) or None, optional
        Joint acceleration limits (m/s^2, rad/s^2) enforced on ``q_ddot``
        (``robot.acceleration_limits``); default :data:`AFMA6_A_MAX`; ``None``: none.
        Neither default is reached by the paper's scenarios (README, "Joint limits").

    Notes
    -----
    Frames: ``f`` is the robot base frame, used as the world frame ``W``; ``e`` the end
    effector; ``c`` the camera (z optical axis, x right, y down in the image).

    Home configuration :meth:`default_q` is ``q = 0``. There, with ``TOOL_CCMOP``::

        fMc(0) ~ [[ 0.99974, -0.02269, -0.00169, -0.06594],
                  [ 0.02268,  0.99972, -0.00605,  0.22720],
                  [ 0.00183,  0.00601,  0.99998,  0.01170],
                  [ 0,        0,        0,        1      ]]

    i.e. the camera sits at ``(-0.066, 0.227, 0.012)`` m in ``f`` and looks along ``+z_f``
    (within 0.36 deg), with image ``x`` ~ ``+x_f`` and image ``y`` ~ ``+y_f``. A target
    placed at ``fMc(0)[:3, 3] + d * fMc(0)[:3, 2]`` (``d > 0``) is on the optical axis at
    depth ``d``. ``+z_f`` is the downward vertical of the real gantry (ViSP's
    ``vpSimulatorAfma6`` external view shows ``z_f`` pointing down), so at home the
    camera looks down, e.g. at a target on the floor/table. With ``eMc = I`` the
    "camera" at ``q = 0`` looks along ``+x_f`` instead (``fMe(0)`` has z axis ``+x_f``).

    Margins at home: joint 4 (``B``, mostly a rotation about the camera ``x`` axis at
    home) has only 0.1 rad of travel below 0 (``q_min[4] = -0.1001``).

    Array results of :meth:`cVe`, :meth:`cMe`, :meth:`joint_limits` and the attributes
    are shared read-only arrays; the per-``q`` methods return fresh arrays.
    """

    eMc: FloatArray = field(default_factory=_default_emc)
    coupl_56: float = AFMA6_COUPL_56
    long_56: float = AFMA6_LONG_56
    q_min: FloatArray = field(default_factory=_default_qmin)
    q_max: FloatArray = field(default_factory=_default_qmax)
    v_max: FloatArray | None = field(default_factory=lambda: np.array(AFMA6_V_MAX))
    a_max: FloatArray | None = field(default_factory=lambda: np.array(AFMA6_A_MAX))
    name: str = field(default="afma6", init=False)
    n_dof: int = field(default=6, init=False)
    nq: int = field(default=6, init=False)
    joint_names: tuple[str, ...] = field(default=AFMA6_JOINT_NAMES, init=False)
    _cMe: FloatArray = field(init=False, repr=False)
    _cVe: FloatArray = field(init=False, repr=False)
    _rp: FloatArray = field(init=False, repr=False, compare=False)
    #: the kernels have this robot's kinematics compiled (:func:`vsasfm.core.pack.robot_kind`)
    compiled_kind: ClassVar[str] = "afma6"

    def __post_init__(self) -> None:
        eMc = np.array(as_array(self.eMc, (4, 4), "eMc"), dtype=np.float64)
        if not np.all(np.isfinite(eMc)):
            raise ValueError("eMc must contain only finite values")
        R = eMc[:3, :3]
        if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0.0:
            raise ValueError("eMc must be a rigid transform (its 3x3 block a rotation)")
        if np.abs(eMc[3] - np.array([0.0, 0.0, 0.0, 1.0])).max() > 0.0:
            raise ValueError("eMc must have bottom row [0, 0, 0, 1]")
        q_min = np.array(as_array(self.q_min, (6,), "q_min"), dtype=np.float64)
        q_max = np.array(as_array(self.q_max, (6,), "q_max"), dtype=np.float64)
        if not np.all(q_min < q_max):
            raise ValueError("q_min must be strictly below q_max for every joint")
        cMe = pose_inv(eMc)
        set_ = object.__setattr__
        set_(self, "eMc", _readonly(eMc))
        set_(self, "coupl_56", float(self.coupl_56))
        set_(self, "long_56", float(self.long_56))
        set_(self, "q_min", _readonly(q_min))
        set_(self, "q_max", _readonly(q_max))
        set_(self, "_cMe", _readonly(cMe))
        set_(self, "_cVe", _readonly(velocity_twist_matrix(cMe)))
        if self.v_max is not None:
            v = np.array(as_array(self.v_max, (6,), "v_max"), dtype=np.float64)
            if not np.all(v > 0.0):
                raise ValueError("v_max must be > 0 for every joint")
            set_(self, "v_max", _readonly(v))
        if self.a_max is not None:
            a = np.array(as_array(self.a_max, (6,), "a_max"), dtype=np.float64)
            if not np.all(a > 0.0):
                raise ValueError("a_max must be > 0 for every joint")
            set_(self, "a_max", _readonly(a))
        set_(self, "_rp", pack_robot(self))

    # ------------------------------------------------------------------ constants
    @staticmethod
    def default_q() -> FloatArray:
        """Home configuration ``q = 0`` (inside the limits; see the class notes).

        Returns
        -------
        ndarray, shape (6,)
        """
        return np.zeros(6)

    def cMe(self) -> FloatArray:
        """End-effector pose in the camera frame, ``inverse(eMc)`` (read-only 4x4)."""
        return self._cMe

    def cVe(self) -> FloatArray:
        """Twist transform ``cVe`` (6x6, read-only) from end-effector to camera frame.

        ``[[cRe, [cte]x cRe], [0, cRe]]`` built from ``cMe``; constant.
        """
        return self._cVe

    # ------------------------------------------------------------------ geometry
    def _qa(self, q: ArrayLike, name: str = "q") -> FloatArray:
        return np.ascontiguousarray(as_array(q, (6,), name), dtype=np.float64)

    def fMe(self, q: ArrayLike) -> FloatArray:
        """End-effector pose in the base frame (ViSP ``vpAfma6::get_fMe``), the closed form
        of :func:`vsasfm.core.kernels.afma6_fMe_into`.

        Parameters
        ----------
        q : array_like, shape (6,)
            Joint positions (m, m, m, rad, rad, rad).

        Returns
        -------
        ndarray, shape (4, 4)
        """
        M = np.empty((4, 4))
        K.afma6_fMe_into(self._qa(q), self._rp, M)
        return M

    def camera_pose(self, q: ArrayLike) -> FloatArray:
        """Camera pose ``fMc = fMe(q) @ eMc`` in the base (world) frame (4x4)."""
        return K.camera_pose(self._qa(q), self._rp)

    # ------------------------------------------------------------------ differential
    def eJe(self, q: ArrayLike) -> FloatArray:
        """Robot Jacobian in the end-effector frame (ViSP ``vpAfma6::get_eJe``;
        :func:`vsasfm.core.kernels.afma6_eJe_into`).

        Parameters
        ----------
        q : array_like, shape (6,)

        Returns
        -------
        ndarray, shape (6, 6)
            Maps ``q_dot`` to the end-effector twist ``(v, w)`` expressed in ``e``.
        """
        J = np.empty((6, 6))
        K.afma6_eJe_into(self._qa(q), self._rp, J)
        return J

    def eJe_dot(self, q: ArrayLike, q_dot: ArrayLike) -> FloatArray:
        """Time derivative of :meth:`eJe` along ``q_dot`` (closed form, 6x6;
        :func:`vsasfm.core.kernels.afma6_eJe_dot_into`, checked by central differences).

        Parameters
        ----------
        q : array_like, shape (6,)
        q_dot : array_like, shape (6,)
            Joint velocities (m/s, rad/s).

        Returns
        -------
        ndarray, shape (6, 6)
            ``sum_i deJe/dq_i * q_dot_i``.
        """
        D = np.empty((6, 6))
        K.afma6_eJe_dot_into(self._qa(q), self._qa(q_dot, "q_dot"), self._rp, D)
        return D

    def camera_jacobian(self, q: ArrayLike) -> FloatArray:
        """``J_C(q) = cVe @ eJe(q)`` (6x6): camera twist in the camera frame from ``q_dot``."""
        return K.camera_jacobian(self._qa(q), self._rp)

    def camera_jacobian_dot(self, q: ArrayLike, q_dot: ArrayLike) -> FloatArray:
        """``dJ_C/dt = cVe @ eJe_dot(q, q_dot)`` (6x6; ``cVe`` is constant)."""
        return K.camera_jacobian_dot(self._qa(q), self._qa(q_dot, "q_dot"), self._rp)

    def integrate(self, q: ArrayLike, q_dot: ArrayLike, dt: float) -> FloatArray:
        """``q + q_dot * dt`` (joint space is Euclidean). Limits are not enforced."""
        out = np.empty(6)
        K.integrate_into(self._qa(q), self._qa(q_dot, "q_dot"), float(dt), self._rp, out)
        return out

    # ------------------------------------------------------------------ limits
    def velocity_limits(self) -> FloatArray | None:
        """Joint velocity limits ``v_max`` (m/s, rad/s) or ``None`` (no limits)."""
        return self.v_max

    def acceleration_limits(self) -> FloatArray | None:
        """Joint acceleration limits ``a_max`` (m/s^2, rad/s^2) or ``None`` (no limits)."""
        return self.a_max

    def joint_limits(self) -> tuple[FloatArray, FloatArray]:
        """``(q_min, q_max)`` (read-only arrays, m and rad)."""
        return self.q_min, self.q_max

    def limits_violated(self, q: ArrayLike) -> list[int]:
        """Indices ``i`` with ``q[i] < q_min[i]`` or ``q[i] > q_max[i]`` (ascending)."""
        qa = as_array(q, (6,), "q")
        return np.flatnonzero((qa < self.q_min) | (qa > self.q_max)).tolist()

    # ------------------------------------------------------------------ inverse kinematics
    def _pose_error(self, q: FloatArray, target: FloatArray) -> FloatArray:
        """Body error ``e`` (camera frame) with ``fMc(q) exp(e) ~ target`` to first order."""
        M = self.camera_pose(q)
        R = M[:3, :3]
        e = np.empty(6)
        e[:3] = R.T @ (target[:3, 3] - M[:3, 3])
        e[3:] = so3_log(R.T @ target[:3, :3])
        return e

    def _ik_closed_form(self, fMe: FloatArray, seed: FloatArray) -> list[FloatArray]:
        """Candidate solutions (before wrapping / limit checks) for an end-effector pose."""
        R = fMe[:3, :3]
        t = fMe[:3, 3]
        k = self.coupl_56
        s2 = float(R[2, 2])
        c2abs = 0.5 * (math.hypot(R[0, 2], R[1, 2]) + math.hypot(R[2, 0], R[2, 1]))
        rot: list[tuple[float, float, float]] = []  # (q3, q4, q5)
        if c2abs > _IK_SINGULAR_C2:
            for sg in (1.0, -1.0):
                q4 = math.atan2(s2, sg * c2abs)
                q3 = math.atan2(-sg * R[0, 2], sg * R[1, 2])
                q5e = math.atan2(-sg * R[2, 1], sg * R[2, 0])
                rot.append((q3, q4, q5e + k * q4))
        else:
            # Wrist singularity (cos q4 = 0): only q3 + q5_eff (s2 = +1) or q5_eff - q3
            # (s2 = -1) is determined. Choose q3 minimizing the distance of (q3, q5) to
            # the seed, clipped so that both joints stay inside their limits.
            sg = 1.0 if s2 >= 0.0 else -1.0
            q4 = sg * 0.5 * math.pi
            ang = math.atan2(R[0, 0], R[0, 1])  # q3 + q5e (sg=+1) or q5e - q3 (sg=-1)
            m = -sg  # q5 = C + m * q3
            a, b = float(seed[3]), float(seed[5])
            for n in (-1, 0, 1):
                C = ang + k * q4 + n * _TWO_PI
                q3 = (a + m * (b - C)) / 2.0
                lo3, hi3 = float(self.q_min[3]), float(self.q_max[3])
                lo5, hi5 = float(self.q_min[5]), float(self.q_max[5])
                if m < 0.0:
                    lo, hi = max(lo3, C - hi5), min(hi3, C - lo5)
                else:
                    lo, hi = max(lo3, lo5 - C), min(hi3, hi5 - C)
                if lo <= hi:
                    q3 = min(max(q3, lo), hi)
                rot.append((q3, q4, C + m * q3))
        out = []
        for q3, q4, q5 in rot:
            q = np.array(
                [
                    t[0] - self.long_56 * math.cos(q3),
                    t[1] - self.long_56 * math.sin(q3),
                    t[2],
                    q3,
                    q4,
                    q5,
                ]
            )
            out.append(q)
        return out

    def inverse_kinematics(
        self,
        wMc: ArrayLike,
        q_seed: ArrayLike | None = None,
        *,
        tol: float = 1e-9,
        max_iter: int = 20,
    ) -> FloatArray:
        """Joint configuration placing the camera at ``wMc``, nearest to ``q_seed``.

        Closed-form candidates (both wrist branches, as ViSP's
        ``vpAfma6::getInverseKinematics``; ``2 pi`` wraps of the revolute joints) are
        polished by Gauss-Newton iterations on the camera-frame pose error with
        :meth:`camera_jacobian`; among the converged candidates inside the joint limits
        the one nearest to the seed (Euclidean norm over the 6 joints) is returned. At
        the wrist singularity ``cos q4 = 0`` the free combination of ``q3`` and ``q5`` is
        chosen nearest to the seed.

        Parameters
        ----------
        wMc : array_like, shape (4, 4)
            Desired camera pose in the base (world) frame.
        q_seed : array_like, shape (6,), optional
            Reference configuration (default :meth:`default_q`).
        tol : float, optional
            Convergence threshold on the pose error norm (m and rad).
        max_iter : int, optional
            Maximum Gauss-Newton iterations per candidate.

        Returns
        -------
        ndarray, shape (6,)

        Raises
        ------
        ValueError
            If no candidate converges to ``wMc`` or every solution violates the joint
            limits (the message lists the joints and values of the nearest solution).
        """
        target = as_array(wMc, (4, 4), "wMc")
        if not np.all(np.isfinite(target)):
            raise ValueError("wMc must contain only finite values")
        seed = self.default_q() if q_seed is None else as_array(q_seed, (6,), "q_seed")
        fMe = target @ self._cMe
        converged: list[FloatArray] = []
        best_err = math.inf
        for q in self._ik_closed_form(fMe, seed):
            err = math.inf
            for _ in range(max_iter + 1):
                e = self._pose_error(q, target)
                err = float(np.linalg.norm(e))
                if err <= 0.01 * tol:
                    break
                dq = np.linalg.lstsq(self.camera_jacobian(q), e, rcond=1e-12)[0]
                q = q + dq
            best_err = min(best_err, err)
            if err <= tol:
                converged.append(q)
        if not converged:
            raise ValueError(
                f"inverse_kinematics did not converge for wMc (pose error {best_err:.3g} "
                f"> tol {tol:.3g})"
            )
        # 2 pi wraps of the revolute joints 3 and 5 (joint 4 wraps change nothing else).
        solutions: list[FloatArray] = []
        for q in converged:
            for n3 in (-1, 0, 1):
                for n4 in (-1, 0, 1):
                    for n5 in (-1, 0, 1):
                        qq = q.copy()
                        qq[3] += n3 * _TWO_PI
                        qq[4] += n4 * _TWO_PI
                        qq[5] += n5 * _TWO_PI + self.coupl_56 * n4 * _TWO_PI
                        solutions.append(qq)
        solutions.sort(key=lambda s: float(np.sum((s - seed) ** 2)))
        for s in solutions:
            if not self.limits_violated(s):
                return s
        nearest = solutions[0]
        bad = self.limits_violated(nearest)
        detail = ", ".join(
            f"q[{i}]={nearest[i]:.4g} not in [{self.q_min[i]:.4g}, {self.q_max[i]:.4g}]"
            for i in bad
        )
        raise ValueError(
            f"inverse_kinematics: wMc is reachable only outside the joint limits "
            f"(nearest solution: {detail})"
        )
