"""The Brown-Conrady lens: distortion, its Jacobian, its inverse (Newton), the measurement
through the lens and the image-border test on distorted pixels."""

from __future__ import annotations

import math

from .layout import LENS_K1, LENS_K2, LENS_K3, LENS_NEWTON_MAX, LENS_P1, LENS_P2, jit, jit_inline
from .point import outside_image


# The Brown-Conrady ("plumb bob") model of OpenCV and ROS on normalized coordinates, once.
@jit_inline
def distort_pt(x, y, dc):
    """Distorted normalized point of the pinhole point ``(x, y)``: with ``r^2 = x^2 + y^2``,
    ``x_d = x (1 + k1 r^2 + k2 r^4 + k3 r^6) + 2 p1 x y + p2 (r^2 + 2 x^2)``,
    ``y_d = y (1 + k1 r^2 + k2 r^4 + k3 r^6) + p1 (r^2 + 2 y^2) + 2 p2 x y``
    (``dc = (k1, k2, p1, p2, k3)``, OpenCV's ``distortion_coefficients`` order)."""
    k1 = dc[LENS_K1]
    k2 = dc[LENS_K2]
    p1 = dc[LENS_P1]
    p2 = dc[LENS_P2]
    k3 = dc[LENS_K3]
    xy = x * y
    r2 = x * x + y * y
    rad = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    return (x * rad + 2.0 * p1 * xy + p2 * (r2 + 2.0 * x * x),
            y * rad + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * xy)


@jit_inline
def distort_jacobian_pt(x, y, dc):
    """``d(x_d, y_d) / d(x, y)`` of :func:`distort_pt` as ``(a, b, c, d)`` =
    ``[[dxd/dx, dxd/dy], [dyd/dx, dyd/dy]]``."""
    k1 = dc[LENS_K1]
    k2 = dc[LENS_K2]
    p1 = dc[LENS_P1]
    p2 = dc[LENS_P2]
    k3 = dc[LENS_K3]
    r2 = x * x + y * y
    rad = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    drad = k1 + r2 * (2.0 * k2 + 3.0 * r2 * k3)  # d rad / d r^2
    cross = 2.0 * x * y * drad + 2.0 * p1 * x + 2.0 * p2 * y
    return (rad + 2.0 * x * x * drad + 2.0 * p1 * y + 6.0 * p2 * x, cross, cross,
            rad + 2.0 * y * y * drad + 6.0 * p1 * y + 2.0 * p2 * x)


@jit_inline
def undistort_pt(xd, yd, dc):
    """The pinhole point ``(x, y)`` whose :func:`distort_pt` is ``(xd, yd)``: Newton's method
    from ``(xd, yd)`` with :func:`distort_jacobian_pt`, to a residual of 1e-15 (OpenCV's
    ``undistortPoints`` iterates the fixed point instead). ``(nan, nan)`` when there is no
    such point inside the lens's valid region (the Jacobian's determinant turns <= 0, past
    the radius where the polynomial folds back, or no convergence)."""
    x = xd
    y = yd
    for _ in range(LENS_NEWTON_MAX):
        fx, fy = distort_pt(x, y, dc)
        fx -= xd
        fy -= yd
        if abs(fx) <= 1e-15 and abs(fy) <= 1e-15:
            return x, y
        a, b, c, d = distort_jacobian_pt(x, y, dc)
        det = a * d - b * c
        if not det > 0.0:
            break
        x -= (d * fx - b * fy) / det
        y -= (a * fy - c * fx) / det
    fx, fy = distort_pt(x, y, dc)
    if abs(fx - xd) <= 1e-12 and abs(fy - yd) <= 1e-12:
        a, b, c, d = distort_jacobian_pt(x, y, dc)
        if a * d - b * c > 0.0:
            return x, y
    return math.nan, math.nan


@jit
def distort_points_into(s, dc, out):
    """:func:`distort_pt` of N points ``s`` (N, 2) into ``out``."""
    for i in range(s.shape[0]):
        out[i, 0], out[i, 1] = distort_pt(s[i, 0], s[i, 1], dc)


@jit
def undistort_points_into(sd, dc, out):
    """:func:`undistort_pt` of N distorted points ``sd`` (N, 2) into ``out``; returns how many
    have no undistorted point (their rows are NaN)."""
    bad = 0
    for i in range(sd.shape[0]):
        x, y = undistort_pt(sd[i, 0], sd[i, 1], dc)
        out[i, 0] = x
        out[i, 1] = y
        if x != x:
            bad += 1
    return bad


@jit_inline
def lens_measure_into(s, off, has_off, dc, undistort, out):
    """What a camera with a distorting lens measures of the pinhole features ``s`` (N, 2):
    the distorted points, plus the offsets ``off`` (pixel noise / focal, in the distorted
    image) when ``has_off``, then undistorted when ``undistort`` (the correction), else taken
    as they are (no correction)."""
    for i in range(s.shape[0]):
        xd, yd = distort_pt(s[i, 0], s[i, 1], dc)
        if has_off:
            xd += off[i, 0]
            yd += off[i, 1]
        if undistort:
            xd, yd = undistort_pt(xd, yd, dc)
        out[i, 0] = xd
        out[i, 1] = yd


@jit
def lens_measure(s, off, has_off, dc, undistort, out):
    """:func:`lens_measure_into` as a call: for the Python sensors (the stepped engine) and
    the fused run (per frame, or with a lens only, not inlined into it)."""
    lens_measure_into(s, off, has_off, dc, undistort, out)


@jit
def lens_outside_image(x, y, dc, u0, v0, px, py, margin, wlim, hlim):
    """:func:`outside_image` of the pinhole point ``(x, y)`` seen through the lens: its
    distorted pixel, and outside the lens's valid region (the distortion's Jacobian
    determinant <= 0, where the polynomial folds back) counts as outside."""
    a, b, c, d = distort_jacobian_pt(x, y, dc)
    if not a * d - b * c > 0.0:
        return True
    xd, yd = distort_pt(x, y, dc)
    return outside_image(xd, yd, u0, v0, px, py, margin, wlim, hlim)


@jit
def lens_outside_image_mask(s, dc, u0, v0, px, py, margin, width, height, out):
    """:func:`lens_outside_image` for N points into ``out``; returns the count."""
    wlim = width - 1 - margin
    hlim = height - 1 - margin
    cnt = 0
    for i in range(s.shape[0]):
        b = lens_outside_image(s[i, 0], s[i, 1], dc, u0, v0, px, py, margin, wlim, hlim)
        out[i] = b
        if b:
            cnt += 1
    return cnt
