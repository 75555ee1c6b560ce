"""The sphere's image: from the features ``s = P0 / R`` to the ellipse and back.

The formulas of the sphere (its ``f_m``, ``Omega``, interaction matrix, ``sigma^2``) are
the kernels of :mod:`vsasfm.core.sphere`; the planar image, an ellipse, is
:func:`vsasfm.core.primitive_run.ellipse_of`. This module is what a sensor needs: the conic of
the image, points on its contour, a conic fitted to contour points, and the features a
conic gives (:func:`features_from_conic`, derivation in ``docs/features.md``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..core import primitive_run as KR

FloatArray = NDArray[np.float64]


def features(centre_c: FloatArray, radius: float) -> tuple[FloatArray, float]:
    """``(s, chi) = (P0 / R, 1 / R)`` of a sphere of centre ``centre_c`` (camera frame)."""
    if not radius > 0.0:
        raise ValueError(f"radius: must be > 0, got {radius}")
    P0 = np.asarray(centre_c, dtype=np.float64).reshape(3)
    return P0 / radius, 1.0 / radius


def ellipse(s: FloatArray) -> tuple[float, float, float, float, float]:
    """``(x_c, y_c, n20, n11, n02)`` of the sphere's image (normalized coordinates);
    ``ValueError`` unless ``s_z > 1`` (the sphere wholly in front of the image plane)."""
    s = np.ascontiguousarray(s, dtype=np.float64).reshape(3)
    if not s[2] > 1.0:
        raise ValueError(f"s: s_z = {s[2]:.6g} <= 1, the sphere is not wholly in front of the "
                         "image plane (its image is not an ellipse)")
    xc, yc, n20, n11, n02 = KR.ellipse_of(s)
    return float(xc), float(yc), float(n20), float(n11), float(n02)


def conic(s: FloatArray) -> FloatArray:
    """The 3 x 3 conic ``Q = s s^T - (|s|^2 - 1) I``: ``p^T Q p >= 0`` for the image points
    ``p = (x, y, 1)`` of the sphere."""
    s = np.asarray(s, dtype=np.float64).reshape(3)
    return np.outer(s, s) - (s @ s - 1.0) * np.eye(3)


def contour_points(s: FloatArray, n: int) -> FloatArray:
    """``n`` points (n, 2) on the contour of the ellipse (normalized coordinates)."""
    xc, yc, n20, n11, n02 = ellipse(s)
    N = np.array([[n20, n11], [n11, n02]])
    w, V = np.linalg.eigh(4.0 * N)
    t = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    circ = np.stack([np.cos(t), np.sin(t)], axis=1) * np.sqrt(np.maximum(w, 0.0))
    return np.array([xc, yc]) + circ @ V.T


def fit_conic(pts: FloatArray) -> FloatArray:
    """The conic (3 x 3, up to scale, unit Frobenius norm) through points ``pts`` (n >= 5, 2)
    by algebraic least squares on Hartley-normalized coordinates."""
    pts = np.asarray(pts, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 5:
        raise ValueError("pts: need at least 5 points (n, 2)")
    c = pts.mean(axis=0)
    d = np.sqrt(((pts - c) ** 2).sum(axis=1).mean())
    f = np.sqrt(2.0) / d if d > 0 else 1.0
    x, y = (pts[:, 0] - c[0]) * f, (pts[:, 1] - c[1]) * f
    D = np.stack([x * x, x * y, y * y, x, y, np.ones_like(x)], axis=1)
    a, b, cc, dd, e, g = np.linalg.svd(D)[2][-1]
    Cn = np.array([[a, b / 2, dd / 2], [b / 2, cc, e / 2], [dd / 2, e / 2, g]])
    T = np.array([[f, 0.0, -f * c[0]], [0.0, f, -f * c[1]], [0.0, 0.0, 1.0]])
    C = T.T @ Cn @ T
    return C / np.linalg.norm(C)


def features_from_conic(C: FloatArray) -> FloatArray:
    """The features ``s = P0 / R`` of the sphere whose image is the conic ``C`` (any scale or
    sign): ``C ~ s s^T - k I`` has the eigenvalues ``(1, -k, -k)`` up to a common factor,
    the single one's eigenvector is ``s / |s|`` (``s_z > 0``) and ``|s| = sqrt(1 + k)``.
    The two repeated eigenvalues of a noisy conic are averaged. ``ValueError`` if ``C`` is
    not the image of a sphere (no eigenvalue of the opposite sign of the two others)."""
    C = np.asarray(C, dtype=np.float64).reshape(3, 3)
    w, V = np.linalg.eigh(0.5 * (C + C.T))
    # the single eigenvalue has the sign opposite to the two others
    if w[0] < 0.0 < w[1]:  # one negative, two positive: flip the sign
        w, V = -w[::-1], V[:, ::-1]
    if not (w[2] > 0.0 > w[1]):
        raise ValueError("C: not the image of a sphere (eigenvalues "
                         f"{np.array2string(w, precision=3)})")
    k = -0.5 * (w[0] + w[1]) / w[2]
    d = V[:, 2] * np.sign(V[2, 2])
    return d * np.sqrt(1.0 + k)


def features_from_ellipse(xc: float, yc: float, n20: float, n11: float,
                          n02: float) -> FloatArray:
    """``s`` from the ellipse's centre and normalized centred moments (the inverse of
    :func:`ellipse`): the conic ``(x - x_c)^T M (x - x_c) = 1``, ``M = N^-1 / 4``."""
    N = np.array([[n20, n11], [n11, n02]], dtype=np.float64)
    M = np.linalg.inv(4.0 * N)
    c = np.array([xc, yc])
    Q = np.zeros((3, 3))
    Q[:2, :2] = M
    Q[:2, 2] = Q[2, :2] = -M @ c
    Q[2, 2] = c @ M @ c - 1.0
    return features_from_conic(Q)
