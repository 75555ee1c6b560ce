"""Small SE(3) / SO(3) helpers (numpy, float64).

Conventions (ViSP's, used throughout the package):

- ``aMb`` is the 4x4 homogeneous transform of frame ``b`` expressed in frame ``a``:
  ``p_a = aMb @ p_b`` (points in homogeneous coordinates). Translations in metres.
- A *twist* is ``(v, w)`` = ``[vx, vy, vz, wx, wy, wz]`` (m/s, rad/s): linear velocity
  of the frame origin and angular velocity, **both expressed in the moving frame** (body
  twist). A frame ``wMc`` moving with constant body twist ``u`` for ``dt`` seconds ends
  at ``wMc @ se3_exp(u * dt)``.
- ``thetau`` is the rotation vector (axis ``u`` times angle ``theta`` in rad).
- Quaternions are ``(w, x, y, z)`` (scalar first), Hamilton product, and represent the
  same rotation as ``quat_to_rot``; :func:`rot_to_quat` returns the one with ``w >= 0``.

All functions validate the shapes of their inputs and raise :class:`ValueError` naming
the offending argument. They return new float64 arrays.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

__all__ = [
    "FloatArray",
    "as_array",
    "skew",
    "rodrigues_coeffs",
    "so3_exp",
    "so3_log",
    "se3_hat",
    "se3_exp",
    "se3_log",
    "pose",
    "pose_inv",
    "pose_from_tu",
    "velocity_twist_matrix",
    "quat_to_rot",
    "rot_to_quat",
    "quat_multiply",
    "quat_from_rotvec",
    "look_at",
]

# Below this angle (rad) the Taylor expansions of the Rodrigues coefficients are used.
# At 1e-4 the neglected terms are O(theta^4) ~ 1e-16 relative: exact to machine precision.
_SMALL_ANGLE = 1e-4


def as_array(x: ArrayLike, shape: tuple[int, ...], name: str) -> FloatArray:
    """Convert ``x`` to a float64 array of the given ``shape`` or raise ``ValueError``.

    Parameters
    ----------
    x : array_like
        Input.
    shape : tuple of int
        Required shape.
    name : str
        Argument name used in the error message.

    Returns
    -------
    ndarray
        ``x`` as float64 (no copy when it already is a float64 array of that shape).
    """
    a = np.asarray(x, dtype=np.float64)
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    return a


def _check_finite(a: FloatArray, name: str) -> None:
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must contain only finite values")


def skew(w: ArrayLike) -> FloatArray:
    """Skew-symmetric (cross-product) matrix ``[w]x`` such that ``[w]x @ p = w x p``.

    Parameters
    ----------
    w : array_like, shape (3,)

    Returns
    -------
    ndarray, shape (3, 3)
    """
    x, y, z = as_array(w, (3,), "w").tolist()
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def rodrigues_coeffs(theta: float) -> tuple[float, float, float]:
    """Rodrigues coefficients ``(sin t / t, (1 - cos t) / t^2, (t - sin t) / t^3)``.

    Parameters
    ----------
    theta : float
        Rotation angle ``t >= 0`` (rad); Taylor-expanded below 1e-4 (safe at 0).

    Returns
    -------
    tuple of float
    """
    if theta < _SMALL_ANGLE:
        t2 = theta * theta
        return 1.0 - t2 / 6.0, 0.5 - t2 / 24.0, 1.0 / 6.0 - t2 / 120.0
    s = math.sin(theta)
    c = math.cos(theta)
    return s / theta, (1.0 - c) / (theta * theta), (theta - s) / (theta**3)


def so3_exp(w: ArrayLike) -> FloatArray:
    """Rotation matrix ``exp([w]x)`` of the rotation vector ``w`` (Rodrigues' formula).

    Parameters
    ----------
    w : array_like, shape (3,)
        Rotation vector ``theta * u`` (rad). Exact (Taylor-expanded) near 0.

    Returns
    -------
    ndarray, shape (3, 3)
        ``R = I + sin(t)/t [w]x + (1 - cos t)/t^2 [w]x^2``.
    """
    wv = as_array(w, (3,), "w")
    theta = math.sqrt(float(wv @ wv))
    a, b, _ = rodrigues_coeffs(theta)
    K = skew(wv)
    return np.eye(3) + a * K + b * (K @ K)


def so3_log(R: ArrayLike) -> FloatArray:
    """Rotation vector ``theta * u`` of a rotation matrix (inverse of :func:`so3_exp`).

    Parameters
    ----------
    R : array_like, shape (3, 3)
        Rotation matrix (orthonormality is assumed, not checked).

    Returns
    -------
    ndarray, shape (3,)
        ``theta * u`` with ``theta`` in ``[0, pi]``. The angle is computed with
        ``atan2(|vee(R - R^T)| / 2, (tr R - 1) / 2)``, accurate over the whole range; near
        ``theta = pi`` the axis is taken from the symmetric part ``R + R^T`` (the
        antisymmetric part vanishes there), its sign from the antisymmetric part. At
        exactly ``pi`` the sign of ``u`` is arbitrary (both are valid logarithms).
    """
    Rm = as_array(R, (3, 3), "R")
    vee = np.array([Rm[2, 1] - Rm[1, 2], Rm[0, 2] - Rm[2, 0], Rm[1, 0] - Rm[0, 1]])
    s = 0.5 * math.sqrt(float(vee @ vee))  # sin(theta) >= 0
    c = 0.5 * (Rm[0, 0] + Rm[1, 1] + Rm[2, 2] - 1.0)  # cos(theta)
    theta = math.atan2(s, c)
    if c > -0.9:
        # theta < ~2.69 rad: sin(theta) well away from 0 except near theta = 0.
        if theta < _SMALL_ANGLE:
            factor = 0.5 * (1.0 + theta * theta / 6.0)
        else:
            factor = 0.5 * theta / s
        return factor * vee
    # Near pi: u u^T = (R + R^T - 2 c I) / (2 (1 - c)).
    B = (Rm + Rm.T - 2.0 * c * np.eye(3)) / (2.0 * (1.0 - c))
    i = int(np.argmax(np.diag(B)))
    u = B[:, i] / math.sqrt(max(B[i, i], 0.0))
    u /= math.sqrt(float(u @ u))
    if float(u @ vee) < 0.0:
        u = -u
    return theta * u


def se3_hat(twist: ArrayLike) -> FloatArray:
    """4x4 matrix ``[[ [w]x, v ], [0, 0]]`` of the twist ``(v, w)`` (Lie algebra se(3)).

    Parameters
    ----------
    twist : array_like, shape (6,)
        ``[vx, vy, vz, wx, wy, wz]``.

    Returns
    -------
    ndarray, shape (4, 4)
    """
    u = as_array(twist, (6,), "twist")
    X = np.zeros((4, 4))
    X[:3, :3] = skew(u[3:])
    X[:3, 3] = u[:3]
    return X


def se3_exp(twist: ArrayLike) -> FloatArray:
    """Displacement ``exp(se3_hat(twist))`` produced by a constant body twist in unit time.

    Parameters
    ----------
    twist : array_like, shape (6,)
        Body twist ``(v, w)`` (m, rad: the twist already multiplied by the duration),
        expressed in the moving frame.

    Returns
    -------
    ndarray, shape (4, 4)
        ``[[R, V v], [0, 1]]`` with ``R = so3_exp(w)`` and
        ``V = I + (1 - cos t)/t^2 [w]x + (t - sin t)/t^3 [w]x^2`` (closed form, Taylor
        expanded near ``w = 0``). Same as ViSP's ``vpExponentialMap::direct(v, 1)``.
        A frame ``aMb`` moving with body twist ``u`` for ``dt`` ends at
        ``aMb @ se3_exp(u * dt)``.
    """
    u = as_array(twist, (6,), "twist")
    w = u[3:]
    theta = math.sqrt(float(w @ w))
    a, b, c = rodrigues_coeffs(theta)
    K = skew(w)
    K2 = K @ K
    M = np.eye(4)
    M[:3, :3] += a * K + b * K2
    M[:3, 3] = u[:3] + (b * K + c * K2) @ u[:3]
    return M


def se3_log(M: ArrayLike) -> FloatArray:
    """Twist ``(v, w)`` with ``se3_exp((v, w)) == M`` (inverse of :func:`se3_exp`).

    Parameters
    ----------
    M : array_like, shape (4, 4)
        Homogeneous transform (the bottom row is not checked).

    Returns
    -------
    ndarray, shape (6,)
        ``w = so3_log(R)`` (``|w| <= pi``) and ``v = V(w)^-1 t``.
    """
    Mm = as_array(M, (4, 4), "M")
    w = so3_log(Mm[:3, :3])
    theta = math.sqrt(float(w @ w))
    if theta < _SMALL_ANGLE:
        d = 1.0 / 12.0 + theta * theta / 720.0
    else:
        d = (1.0 - theta * math.sin(theta) / (2.0 * (1.0 - math.cos(theta)))) / (theta * theta)
    K = skew(w)
    Vinv = np.eye(3) - 0.5 * K + d * (K @ K)
    out = np.empty(6)
    out[:3] = Vinv @ Mm[:3, 3]
    out[3:] = w
    return out


def pose(R: ArrayLike, t: ArrayLike) -> FloatArray:
    """Homogeneous transform ``[[R, t], [0, 1]]``.

    Parameters
    ----------
    R : array_like, shape (3, 3)
        Rotation matrix (not checked for orthonormality).
    t : array_like, shape (3,)
        Translation (m).

    Returns
    -------
    ndarray, shape (4, 4)
    """
    M = np.eye(4)
    M[:3, :3] = as_array(R, (3, 3), "R")
    M[:3, 3] = as_array(t, (3,), "t")
    return M


def pose_inv(M: ArrayLike) -> FloatArray:
    """Inverse of a rigid transform: ``bMa`` from ``aMb`` (``[[R^T, -R^T t], [0, 1]]``).

    Parameters
    ----------
    M : array_like, shape (4, 4)

    Returns
    -------
    ndarray, shape (4, 4)
    """
    Mm = as_array(M, (4, 4), "M")
    Rt = Mm[:3, :3].T
    out = np.eye(4)
    out[:3, :3] = Rt
    out[:3, 3] = -(Rt @ Mm[:3, 3])
    return out


def pose_from_tu(t: ArrayLike, thetau: ArrayLike) -> FloatArray:
    """Homogeneous transform from a translation and a rotation vector.

    Same as ViSP's ``vpHomogeneousMatrix(tx, ty, tz, tux, tuy, tuz)``.

    Parameters
    ----------
    t : array_like, shape (3,)
        Translation (m).
    thetau : array_like, shape (3,)
        Rotation vector (rad).

    Returns
    -------
    ndarray, shape (4, 4)
        ``[[so3_exp(thetau), t], [0, 1]]``.
    """
    tt = as_array(t, (3,), "t")
    tu = as_array(thetau, (3,), "thetau")
    return pose(so3_exp(tu), tt)


def velocity_twist_matrix(aMb: ArrayLike) -> FloatArray:
    """Twist transform ``aVb`` (ViSP's ``vpVelocityTwistMatrix(aMb)``).

    Parameters
    ----------
    aMb : array_like, shape (4, 4)
        Pose of frame ``b`` in frame ``a``.

    Returns
    -------
    ndarray, shape (6, 6)
        ``[[R, [t]x R], [0, R]]``: maps a twist ``(v, w)`` of a body expressed in
        (and with its reference point at the origin of) ``b`` to the same motion
        expressed in ``a``: ``u_a = aVb @ u_b``.
    """
    M = as_array(aMb, (4, 4), "aMb")
    R = M[:3, :3]
    V = np.zeros((6, 6))
    V[:3, :3] = R
    V[3:, 3:] = R
    V[:3, 3:] = skew(M[:3, 3]) @ R
    return V


def quat_to_rot(q: ArrayLike) -> FloatArray:
    """Rotation matrix of a quaternion ``(w, x, y, z)``; the quaternion is normalized.

    Parameters
    ----------
    q : array_like, shape (4,)
        Non-zero quaternion, scalar first.

    Returns
    -------
    ndarray, shape (3, 3)
    """
    qa = as_array(q, (4,), "q")
    n2 = float(qa @ qa)
    if not n2 > 1e-300 or not math.isfinite(n2):
        raise ValueError(f"q must be a finite non-zero quaternion, got {qa.tolist()}")
    w, x, y, z = (qa / math.sqrt(n2)).tolist()
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    return np.array(
        [
            [1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy)],
            [2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx)],
            [2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy)],
        ]
    )


def rot_to_quat(R: ArrayLike) -> FloatArray:
    """Unit quaternion ``(w, x, y, z)`` with ``w >= 0`` of a rotation matrix (Shepperd).

    Parameters
    ----------
    R : array_like, shape (3, 3)
        Rotation matrix.

    Returns
    -------
    ndarray, shape (4,)
        Unit quaternion; for a rotation by exactly pi (``w = 0``) the sign is the one
        given by the largest-diagonal branch.
    """
    Rm = as_array(R, (3, 3), "R")
    m00, m01, m02 = Rm[0].tolist()
    m10, m11, m12 = Rm[1].tolist()
    m20, m21, m22 = Rm[2].tolist()
    tr = m00 + m11 + m22
    if tr > max(m00, m11, m22):
        s = 2.0 * math.sqrt(max(1.0 + tr, 0.0))
        q = [0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s]
    elif m00 >= m11 and m00 >= m22:
        s = 2.0 * math.sqrt(max(1.0 + m00 - m11 - m22, 0.0))
        q = [(m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s]
    elif m11 >= m22:
        s = 2.0 * math.sqrt(max(1.0 + m11 - m00 - m22, 0.0))
        q = [(m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s]
    else:
        s = 2.0 * math.sqrt(max(1.0 + m22 - m00 - m11, 0.0))
        q = [(m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s]
    qa = np.array(q)
    qa /= math.sqrt(float(qa @ qa))
    if qa[0] < 0.0:
        qa = -qa
    return qa


def quat_multiply(q1: ArrayLike, q2: ArrayLike) -> FloatArray:
    """Hamilton product ``q1 * q2`` of quaternions ``(w, x, y, z)``.

    ``quat_to_rot(q1 * q2) == quat_to_rot(q1) @ quat_to_rot(q2)``.

    Parameters
    ----------
    q1, q2 : array_like, shape (4,)

    Returns
    -------
    ndarray, shape (4,)
    """
    w1, x1, y1, z1 = as_array(q1, (4,), "q1").tolist()
    w2, x2, y2, z2 = as_array(q2, (4,), "q2").tolist()
    return np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


def quat_from_rotvec(w: ArrayLike) -> FloatArray:
    """Unit quaternion ``(cos(t/2), sin(t/2) u)`` of the rotation vector ``w = t u``.

    Parameters
    ----------
    w : array_like, shape (3,)
        Rotation vector (rad); safe at 0.

    Returns
    -------
    ndarray, shape (4,)
        Quaternion with ``quat_to_rot(result) == so3_exp(w)`` (``w`` component may be
        negative when ``|w| > pi``).
    """
    wv = as_array(w, (3,), "w")
    theta = math.sqrt(float(wv @ wv))
    half = 0.5 * theta
    if theta < _SMALL_ANGLE:
        k = 0.5 - theta * theta / 48.0  # sin(t/2)/t
    else:
        k = math.sin(half) / theta
    out = np.empty(4)
    out[0] = math.cos(half)
    out[1:] = k * wv
    return out


def look_at(eye: ArrayLike, target: ArrayLike, up: ArrayLike) -> FloatArray:
    """Pose ``wMc`` of a camera at ``eye`` whose optical axis points at ``target``.

    The camera frame follows the image convention: ``z`` is the optical axis (from
    ``eye`` toward ``target``), ``x`` points right and ``y`` down in the image. ``y`` is
    chosen as close as possible to ``-up`` (``-up`` projected onto the image plane and
    normalized), so that ``up`` appears upward in the image; then ``x = y x z``
    (right-handed frame).

    Parameters
    ----------
    eye : array_like, shape (3,)
        Camera position in the world frame (m).
    target : array_like, shape (3,)
        Point the camera looks at, world frame (m).
    up : array_like, shape (3,)
        World direction that should appear upward in the image; need not be unit nor
        orthogonal to the viewing direction, but must not be parallel to it.

    Returns
    -------
    ndarray, shape (4, 4)
        ``wMc``; its columns 0, 1, 2 are the camera ``x, y, z`` axes in world
        coordinates, column 3 is ``eye``.

    Raises
    ------
    ValueError
        If ``eye == target`` or ``up`` is (nearly) parallel to the viewing direction.
    """
    e = as_array(eye, (3,), "eye")
    tg = as_array(target, (3,), "target")
    u = as_array(up, (3,), "up")
    for a, n in ((e, "eye"), (tg, "target"), (u, "up")):
        _check_finite(a, n)
    d = tg - e
    nd = math.sqrt(float(d @ d))
    if nd < 1e-12:
        raise ValueError("target must differ from eye")
    z = d / nd
    nu = math.sqrt(float(u @ u))
    if nu < 1e-12:
        raise ValueError("up must be a non-zero vector")
    y = -(u - float(u @ z) * z) / nu
    ny = math.sqrt(float(y @ y))
    if ny < 1e-9:
        raise ValueError("up must not be parallel to the viewing direction (target - eye)")
    y /= ny
    x = np.cross(y, z)
    M = np.eye(4)
    M[:3, 0] = x
    M[:3, 1] = y
    M[:3, 2] = z
    M[:3, 3] = e
    return M
