"""Normalized point features: interaction matrix and the SfM form of [P] Eq. (1), (4).

All functions take ``N`` points at once:

- ``s``   : (N, 2) normalized image coordinates ``(x, y) = (X/Z, Y/Z)``, or the stacked
            vector of length ``2N`` (``x1, y1, x2, y2, ...``);
- ``chi`` : (N,) inverse depths ``chi = 1/Z`` (1/m), ``Z > 0`` in front of the camera;
- ``u``   : (6,) camera twist ``(v, w)`` in the camera frame (m/s, rad/s), ViSP's order
            ``[vx, vy, vz, wx, wy, wz]``.

Interaction matrix of one point ([P] Sec. III-A, Chaumette & Hutchinson 2006)::

    L_i = [[-chi, 0,   x chi, x y,    -(1 + x^2),  y],
           [0,   -chi, y chi, 1 + y^2, -x y,      -x]]

SfM form ([P] Eq. (1) with m = 2, p = 1 per point)::

    s_dot   = f_m(s, w) + Omega(s, v)^T chi
    chi_dot = f_u(s, chi, u) = v_z chi^2 + (y w_x - x w_y) chi

with ``Omega(s, v) = [x v_z - v_x, y v_z - v_y]`` (1 x 2) and
``f_m = [x y w_x - (1 + x^2) w_y + y w_z, (1 + y^2) w_x - x y w_y - x w_z]``.

[P] Eq. (4) is garbled in the extracted text. Derived here from ``sigma^2 = Omega Omega^T``
(and verified against central differences in ``tests/test_features.py``)::

    sigma_i^2 = (x v_z - v_x)^2 + (y v_z - v_y)^2
    J_v,i = d sigma_i^2 / d v = 2 [v_x - x v_z,  v_y - y v_z,  (x v_z - v_x) x + (y v_z - v_y) y]
    J_s,i = d sigma_i^2 / d s = 2 [(x v_z - v_x) v_z,  (y v_z - v_y) v_z]
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


# --------------------------------------------------------------------------- validation
def as_points(s: ArrayLike, name: str = "s", n: int | None = None) -> FloatArray:
    """Return ``s`` as a finite (N, 2) float array; accept (N, 2) or a flat (2N,) vector."""
    a = np.asarray(s, dtype=np.float64)
    if a.ndim == 1:
        if a.size % 2 != 0 or a.size == 0:
            raise ValueError(f"{name}: expected shape (N, 2) or (2N,), got {a.shape}")
        a = a.reshape(-1, 2)
    elif a.ndim != 2 or a.shape[1] != 2 or a.shape[0] == 0:
        raise ValueError(f"{name}: expected shape (N, 2) or (2N,), got {a.shape}")
    if n is not None and a.shape[0] != n:
        raise ValueError(f"{name}: expected {n} points, got {a.shape[0]}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: contains NaN or infinite values")
    return a


def as_vector(a: ArrayLike, name: str, size: int) -> FloatArray:
    """Return ``a`` as a finite float vector of the given size."""
    v = np.asarray(a, dtype=np.float64)
    if v.shape != (size,):
        raise ValueError(f"{name}: expected shape ({size},), got {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{name}: contains NaN or infinite values")
    return v


def as_inverse_depths(chi: ArrayLike, n: int, name: str = "chi") -> FloatArray:
    """Return ``chi`` as a finite (N,) vector of strictly positive inverse depths."""
    c = as_vector(chi, name, n)
    if np.any(c <= 0.0):
        raise ValueError(f"{name}: inverse depths must be > 0 (point in front of the camera)")
    return c


def as_twist(u: ArrayLike, name: str = "u") -> FloatArray:
    """Return the camera twist ``(v, w)`` as a finite (6,) vector."""
    return as_vector(u, name, 6)


# --------------------------------------------------------------------------- projection
def project(P_c: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Perspective projection of camera-frame points.

    Parameters
    ----------
    P_c : (N, 3) points ``(X, Y, Z)`` in the camera frame (m).

    Returns
    -------
    s : (N, 2) normalized coordinates ``(X/Z, Y/Z)``.
    chi : (N,) inverse depths ``1/Z``.

    Raises
    ------
    ValueError
        If a point is at or behind the camera (``Z <= 0``): there is no projection.
    """
    P = np.asarray(P_c, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(f"P_c: expected shape (N, 3), got {P.shape}")
    Z = P[:, 2]
    if np.any(~np.isfinite(P)):
        raise ValueError("P_c: contains NaN or infinite values")
    if np.any(Z <= 0.0):
        raise ValueError("P_c: point at or behind the camera (Z <= 0)")
    chi = 1.0 / Z
    return P[:, :2] * chi[:, None], chi


# --------------------------------------------------------------------------- interaction
def interaction_matrix(s: ArrayLike, chi: ArrayLike) -> FloatArray:
    """Stacked interaction matrix ``L_s`` (2N x 6) of N points ([P] Sec. III-A, IV).

    Rows ``2i, 2i+1`` are ``L_x, L_y`` of point ``i`` (ViSP's ``vpFeaturePoint``), so that
    ``s_dot = L_s u`` with ``u = (v, w)`` in the camera frame.
    """
    p = as_points(s)
    c = as_inverse_depths(chi, p.shape[0])
    return _interaction_matrix(p, c)


def _interaction_matrix(p: FloatArray, c: FloatArray) -> FloatArray:
    x, y = p[:, 0], p[:, 1]
    n = p.shape[0]
    L = np.zeros((n, 2, 6))
    L[:, 0, 0] = -c
    L[:, 0, 2] = x * c
    L[:, 0, 3] = x * y
    L[:, 0, 4] = -(1.0 + x * x)
    L[:, 0, 5] = y
    L[:, 1, 1] = -c
    L[:, 1, 2] = y * c
    L[:, 1, 3] = 1.0 + y * y
    L[:, 1, 4] = -x * y
    L[:, 1, 5] = -x
    return L.reshape(2 * n, 6)


def interaction_matrix_dot(
    s: ArrayLike, chi: ArrayLike, s_dot: ArrayLike, chi_dot: ArrayLike
) -> FloatArray:
    """Time derivative ``L_s_dot`` (2N x 6) of the stacked interaction matrix.

    Obtained by differentiating each entry of ``L_i`` along ``(x_dot, y_dot, chi_dot)``::

        L_x_dot = [-chi_dot, 0, x_dot chi + x chi_dot, x_dot y + x y_dot, -2 x x_dot,  y_dot]
        L_y_dot = [0, -chi_dot, y_dot chi + y chi_dot, 2 y y_dot, -(x_dot y + x y_dot), -x_dot]
    """
    p = as_points(s)
    n = p.shape[0]
    c = as_inverse_depths(chi, n)
    pd = as_points(s_dot, "s_dot", n)
    cd = as_vector(chi_dot, "chi_dot", n)
    return _interaction_matrix_dot(p, c, pd, cd)


def _interaction_matrix_dot(
    p: FloatArray, c: FloatArray, pd: FloatArray, cd: FloatArray
) -> FloatArray:
    x, y = p[:, 0], p[:, 1]
    xd, yd = pd[:, 0], pd[:, 1]
    n = p.shape[0]
    Ld = np.zeros((n, 2, 6))
    Ld[:, 0, 0] = -cd
    Ld[:, 0, 2] = xd * c + x * cd
    Ld[:, 0, 3] = xd * y + x * yd
    Ld[:, 0, 4] = -2.0 * x * xd
    Ld[:, 0, 5] = yd
    Ld[:, 1, 1] = -cd
    Ld[:, 1, 2] = yd * c + y * cd
    Ld[:, 1, 3] = 2.0 * y * yd
    Ld[:, 1, 4] = -(xd * y + x * yd)
    Ld[:, 1, 5] = -xd
    return Ld.reshape(2 * n, 6)


# --------------------------------------------------------------------------- SfM form
def f_m(s: ArrayLike, w: ArrayLike) -> FloatArray:
    """Known part ``f_m(s, w)`` (N, 2) of [P] Eq. (1): the rotational feature motion."""
    p = as_points(s)
    wv = as_vector(w, "w", 3)
    return _f_m(p, wv)


def _f_m(p: FloatArray, w: FloatArray) -> FloatArray:
    x, y = p[:, 0], p[:, 1]
    out = np.empty_like(p)
    out[:, 0] = x * y * w[0] - (1.0 + x * x) * w[1] + y * w[2]
    out[:, 1] = (1.0 + y * y) * w[0] - x * y * w[1] - x * w[2]
    return out


def omega(s: ArrayLike, v: ArrayLike) -> FloatArray:
    """``Omega_i(s_i, v) = [x v_z - v_x, y v_z - v_y]`` for each point, shape (N, 2).

    The full ``Omega`` of [P] Eq. (1) for N points is block diagonal (N x 2N) with these
    rows as blocks; ``Omega(s, 0) = 0``.
    """
    p = as_points(s)
    vv = as_vector(v, "v", 3)
    return _omega(p, vv)


def _omega(p: FloatArray, v: FloatArray) -> FloatArray:
    return p * v[2] - v[None, :2]


def omega_block(s: ArrayLike, v: ArrayLike) -> FloatArray:
    """Block-diagonal ``Omega`` (N x 2N) of [P] Eq. (1)-(2) for N points."""
    om = omega(s, v)
    n = om.shape[0]
    out = np.zeros((n, 2 * n))
    for i in range(n):
        out[i, 2 * i : 2 * i + 2] = om[i]
    return out


def f_u(s: ArrayLike, chi: ArrayLike, u: ArrayLike) -> FloatArray:
    """``f_u(s, chi, u) = v_z chi^2 + (y w_x - x w_y) chi`` (N,), [P] Eq. (1)."""
    p = as_points(s)
    c = as_inverse_depths(chi, p.shape[0])
    uu = as_twist(u)
    return _f_u(p, c, uu)


def _f_u(p: FloatArray, c: FloatArray, u: FloatArray) -> FloatArray:
    return u[2] * c * c + (p[:, 1] * u[3] - p[:, 0] * u[4]) * c


def _s_dot(p: FloatArray, c: FloatArray, u: FloatArray) -> FloatArray:
    """``s_dot = f_m(s, w) + Omega(s, v)^T chi = L_s(s, chi) u`` (N, 2), no validation."""
    return _f_m(p, u[3:]) + _omega(p, u[:3]) * c[:, None]


def feature_rates(s: ArrayLike, chi: ArrayLike, u: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """``(s_dot (N, 2), chi_dot (N,))`` of [P] Eq. (1) for the true depths ``chi``."""
    p = as_points(s)
    c = as_inverse_depths(chi, p.shape[0])
    uu = as_twist(u)
    return _s_dot(p, c, uu), _f_u(p, c, uu)


# --------------------------------------------------------------------------- eq. (4)
def sigma2(s: ArrayLike, v: ArrayLike) -> FloatArray:
    """Per-point ``sigma_{1,i}^2 = Omega_i Omega_i^T`` (N,), [P] Eq. (4)."""
    om = omega(s, v)
    return np.einsum("ij,ij->i", om, om)


def jacobian_v(s: ArrayLike, v: ArrayLike) -> FloatArray:
    """Per-point ``J_v,i = d sigma_i^2 / d v`` (N, 3), [P] Eq. (3)-(4) (derived, see module)."""
    p = as_points(s)
    vv = as_vector(v, "v", 3)
    return _jacobian_v(p, vv)


def _jacobian_v(p: FloatArray, v: FloatArray) -> FloatArray:
    om = _omega(p, v)
    out = np.empty((p.shape[0], 3))
    out[:, 0] = -2.0 * om[:, 0]
    out[:, 1] = -2.0 * om[:, 1]
    out[:, 2] = 2.0 * (om[:, 0] * p[:, 0] + om[:, 1] * p[:, 1])
    return out


def jacobian_s(s: ArrayLike, v: ArrayLike) -> FloatArray:
    """Per-point ``J_s,i = d sigma_i^2 / d s_i`` (N, 2), [P] Eq. (3)-(4) (derived)."""
    p = as_points(s)
    vv = as_vector(v, "v", 3)
    return 2.0 * _omega(p, vv) * vv[2]
