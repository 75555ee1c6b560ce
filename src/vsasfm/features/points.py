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

The arithmetic is the compiled kernels' of :mod:`vsasfm.core.kernels` (the one
implementation, per point, that the loop and the simulator run); these functions validate
their inputs and call them.

[P] Eq. (4) is garbled in the extracted text. Derived here from ``sigma^2 = Omega Omega^T``
(and verified against central differences in ``tests/test_features.py``)::

    sigma_i^2 = (x v_z - v_x)^2 + (y v_z - v_y)^2
    J_v,i = d sigma_i^2 / d v = 2 [v_x - x v_z,  v_y - y v_z,  (x v_z - v_x) x + (y v_z - v_y) y]
    J_s,i = d sigma_i^2 / d s = 2 [(x v_z - v_x) v_z,  (y v_z - v_y) v_z]
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

# the compiled core is imported inside the functions that call it: importing this module
# (as the configuration does, through the observer) loads no numba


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
    if np.any(~np.isfinite(P)):
        raise ValueError("P_c: contains NaN or infinite values")
    if np.any(P[:, 2] <= 0.0):
        raise ValueError("P_c: point at or behind the camera (Z <= 0)")
    n = P.shape[0]
    s, chi = np.empty((n, 2)), np.empty(n)
    from ..core import kernels as K
    K.project_into(np.ascontiguousarray(P), np.eye(4), np.empty((n, 3)), s, chi)
    return s, chi


# --------------------------------------------------------------------------- interaction
def interaction_matrix(s: ArrayLike, chi: ArrayLike) -> FloatArray:
    """Stacked interaction matrix ``L_s`` (2N x 6) of N points ([P] Sec. III-A, IV).

    Rows ``2i, 2i+1`` are ``L_x, L_y`` of point ``i`` (ViSP's ``vpFeaturePoint``), so that
    ``s_dot = L_s u`` with ``u = (v, w)`` in the camera frame.
    """
    p = _c(as_points(s))
    c = _c(as_inverse_depths(chi, p.shape[0]))
    L = np.empty((2 * p.shape[0], 6))
    from ..core import kernels as K
    K.interaction_matrix_into(p, c, L)
    return L


def interaction_matrix_dot(
    s: ArrayLike, chi: ArrayLike, s_dot: ArrayLike, chi_dot: ArrayLike
) -> FloatArray:
    """Time derivative ``L_s_dot`` (2N x 6) of the stacked interaction matrix.

    Obtained by differentiating each entry of ``L_i`` along ``(x_dot, y_dot, chi_dot)``::

        L_x_dot = [-chi_dot, 0, x_dot chi + x chi_dot, x_dot y + x y_dot, -2 x x_dot,  y_dot]
        L_y_dot = [0, -chi_dot, y_dot chi + y chi_dot, 2 y y_dot, -(x_dot y + x y_dot), -x_dot]
    """
    p = _c(as_points(s))
    n = p.shape[0]
    c = _c(as_inverse_depths(chi, n))
    pd = _c(as_points(s_dot, "s_dot", n))
    cd = _c(as_vector(chi_dot, "chi_dot", n))
    Ld = np.empty((2 * n, 6))
    from ..core import kernels as K
    K.interaction_matrix_dot_into(p, c, pd, cd, Ld)
    return Ld


# --------------------------------------------------------------------------- SfM form
def _c(a: FloatArray) -> FloatArray:
    return np.ascontiguousarray(a, dtype=np.float64)


def sfm_terms(s: ArrayLike, u: ArrayLike) -> dict[str, FloatArray]:
    """All per-point terms of [P] Eq. (1), (4) for the twist ``u = (v, w)``: ``f_m`` (N, 2),
    ``omega`` (N, 2), ``sigma2`` (N,), ``J_v`` (N, 3), ``J_s`` (N, 2)."""
    p = _c(as_points(s))
    uu = _c(as_twist(u))
    n = p.shape[0]
    out = {"f_m": np.empty((n, 2)), "omega": np.empty((n, 2)), "sigma2": np.empty(n),
           "J_v": np.empty((n, 3)), "J_s": np.empty((n, 2))}
    from ..core import kernels as K
    K.sfm_terms_into(p, uu, out["f_m"], out["omega"], out["sigma2"], out["J_v"], out["J_s"])
    return out


def _twist(v: ArrayLike | None = None, w: ArrayLike | None = None) -> FloatArray:
    u = np.zeros(6)
    if v is not None:
        u[:3] = as_vector(v, "v", 3)
    if w is not None:
        u[3:] = as_vector(w, "w", 3)
    return u


def f_m(s: ArrayLike, w: ArrayLike) -> FloatArray:
    """Known part ``f_m(s, w)`` (N, 2) of [P] Eq. (1): the rotational feature motion."""
    return sfm_terms(s, _twist(w=w))["f_m"]


def omega(s: ArrayLike, v: ArrayLike) -> FloatArray:
    """``Omega_i(s_i, v) = [x v_z - v_x, y v_z - v_y]`` for each point, shape (N, 2).

    The full ``Omega`` of [P] Eq. (1) for N points is block diagonal (N x 2N) with these
    rows as blocks; ``Omega(s, 0) = 0``.
    """
    return sfm_terms(s, _twist(v=v))["omega"]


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
    return feature_rates(s, chi, u)[1]


def feature_rates(s: ArrayLike, chi: ArrayLike, u: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """``(s_dot (N, 2), chi_dot (N,))`` of [P] Eq. (1) for the true depths ``chi``."""
    p = _c(as_points(s))
    c = _c(as_inverse_depths(chi, p.shape[0]))
    uu = _c(as_twist(u))
    sd, cd = np.empty_like(p), np.empty_like(c)
    from ..core import kernels as K
    K.feature_rates_into(p, c, uu, sd, cd)
    return sd, cd


# --------------------------------------------------------------------------- eq. (4)
def sigma2(s: ArrayLike, v: ArrayLike) -> FloatArray:
    """Per-point ``sigma_{1,i}^2 = Omega_i Omega_i^T`` (N,), [P] Eq. (4)."""
    return sfm_terms(s, _twist(v=v))["sigma2"]


def jacobian_v(s: ArrayLike, v: ArrayLike) -> FloatArray:
    """Per-point ``J_v,i = d sigma_i^2 / d v`` (N, 3), [P] Eq. (3)-(4) (derived, see module)."""
    return sfm_terms(s, _twist(v=v))["J_v"]


def jacobian_s(s: ArrayLike, v: ArrayLike) -> FloatArray:
    """Per-point ``J_s,i = d sigma_i^2 / d s_i`` (N, 2), [P] Eq. (3)-(4) (derived)."""
    return sfm_terms(s, _twist(v=v))["J_s"]
