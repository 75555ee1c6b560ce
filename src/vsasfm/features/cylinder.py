"""The cylinder's image: from the features ``s = (h, a)`` to the two limb lines and back.

The formulas of the cylinder (``f_m``, ``Omega``, interaction matrix, ``sigma^2``) are the
kernels of :mod:`vsasfm.core.cylinder`; this module gives what is seen in the image: the
limb lines ``(rho, theta)`` (``x cos(theta) + y sin(theta) = rho``, ViSP's convention) and
the features they measure (derivation in ``docs/features.md``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def features(point_c: FloatArray, axis_c: FloatArray, radius: float) -> tuple[FloatArray, float]:
    """``(s, chi) = ((P / R, a), 1 / R)`` of the cylinder of axis ``point_c + t axis_c``
    (camera frame) and radius ``radius``; ``P`` the foot of the perpendicular from the
    camera centre to the axis."""
    if not radius > 0.0:
        raise ValueError(f"radius: must be > 0, got {radius}")
    A = np.asarray(point_c, dtype=np.float64).reshape(3)
    a = np.asarray(axis_c, dtype=np.float64).reshape(3)
    a = a / np.linalg.norm(a)
    P = A - (A @ a) * a
    return np.concatenate([P / radius, a]), 1.0 / radius


def limb_normals(s: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The unit normals ``n_(+-) = -cos(beta) q +- sin(beta) p`` of the two limb planes
    (``p = h / |h|``, ``q = a x p``, ``sin(beta) = 1 / |h|``); ``ValueError`` when ``|h| <= 1``
    (the camera inside the cylinder)."""
    s = np.asarray(s, dtype=np.float64).reshape(6)
    h, a = s[:3], s[3:]
    d = np.linalg.norm(h)
    if not d > 1.0:
        raise ValueError(f"s: |h| = {d:.6g} <= 1, the camera is inside the cylinder (no limbs)")
    p = h / d
    q = np.cross(a, p)
    sb = 1.0 / d
    cb = np.sqrt(1.0 - sb * sb)
    return -cb * q + sb * p, -cb * q - sb * p


def line_of_normal(n: FloatArray) -> tuple[float, float]:
    """``(rho, theta)`` of the image line ``n . (x, y, 1) = 0`` (``theta`` in ``(-pi, pi]``)."""
    e = np.hypot(n[0], n[1])
    if not e > 0.0:
        raise ValueError("n: the plane is parallel to the image plane (no image line)")
    return float(-n[2] / e), float(np.arctan2(n[1], n[0]))


def limb_lines(s: FloatArray) -> FloatArray:
    """``(rho_+, theta_+, rho_-, theta_-)`` of the two limb lines of the features ``s``."""
    n_p, n_m = limb_normals(s)
    return np.array([*line_of_normal(n_p), *line_of_normal(n_m)])


def features_from_lines(lines: FloatArray, s_prev: FloatArray) -> FloatArray:
    """The features ``s = (h, a)`` measured by two limb lines ``(rho_1, theta_1, rho_2,
    theta_2)`` (in either order, either orientation), the ambiguities (the sign of ``a``,
    which bisector is ``p``) resolved by the nearest to the prediction ``s_prev``:
    ``a = +- n_1 x n_2 / |.|``; ``p`` along ``n_1 - n_2`` or ``n_1 + n_2`` (the normals'
    signs are unknown) with ``sin(beta)`` half the norm of that combination, ``|h| = 1 /
    sin(beta)``."""
    r1, t1, r2, t2 = np.asarray(lines, dtype=np.float64).reshape(4)
    s_prev = np.asarray(s_prev, dtype=np.float64).reshape(6)
    n1 = np.array([np.cos(t1), np.sin(t1), -r1])
    n2 = np.array([np.cos(t2), np.sin(t2), -r2])
    n1 /= np.linalg.norm(n1)
    n2 /= np.linalg.norm(n2)
    a = np.cross(n1, n2)
    na = np.linalg.norm(a)
    if not na > 1e-12:
        raise ValueError("lines: the two limb lines coincide (no cylinder)")
    a /= na
    if a @ s_prev[3:] < 0.0:
        a = -a
    best, out = -np.inf, None
    for comb in (n1 - n2, n1 + n2, n2 - n1, -n1 - n2):
        sb = 0.5 * np.linalg.norm(comb)
        if not 0.0 < sb < 1.0:
            continue
        h = comb / (2.0 * sb) / sb
        score = -float(np.linalg.norm(h - s_prev[:3]))
        if score > best:
            best, out = score, np.concatenate([h, a])
    if out is None:
        raise ValueError("lines: not the limbs of a cylinder")
    return out
