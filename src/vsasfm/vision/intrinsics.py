"""Pinhole camera intrinsics (no distortion), numpy only.

Conventions (ViSP's, used everywhere in :mod:`vsasfm`):

- camera frame ``C``: ``z`` along the optical axis, ``x`` right and ``y`` down in the image;
- normalized coordinates ``x = X/Z``, ``y = Y/Z``;
- pixel coordinates ``u = u0 + px * x``, ``v = v0 + py * y``, where the pixel *index*
  ``(col, row)`` has its centre at ``(u, v) = (col, row)`` (OpenCV / ViSP convention: the
  top-left pixel covers ``[-0.5, 0.5] x [-0.5, 0.5]``).

With that convention the exact image centre of a ``W x H`` image is
``((W - 1) / 2, (H - 1) / 2)`` = ``(319.5, 239.5)`` for 640x480, which is the default
principal point. The default focal length, 600 px, gives a 56.1 deg x 43.6 deg field of
view: a typical 1/3" sensor behind a ~3.6 mm lens, the class of camera used in [P] Sec. IV.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["MIN_FOCAL_PER_SIDE", "CameraIntrinsics", "min_focal_px"]

#: The smallest focal length a camera is given, as a fraction of its larger image side:
#: 1/100 is a pinhole field of view of 2 atan(50) = 177.7 deg across that side, beyond any
#: lens the pinhole + plumb_bob model describes. (A focal length given in mm instead of px,
#: e.g. 3.6, is refused by it; a focal length near 0 maps the pixel noise to huge normalized
#: errors and the run ends in a numerical fault.)
MIN_FOCAL_PER_SIDE = 0.01


def min_focal_px(width: int, height: int) -> float:
    """The smallest focal length (px) allowed for a ``width x height`` image
    (:data:`MIN_FOCAL_PER_SIDE`)."""
    return MIN_FOCAL_PER_SIDE * max(width, height)

FloatArray = NDArray[np.float64]


def _as_points(a: ArrayLike, name: str) -> FloatArray:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim == 1 and arr.shape[0] == 2:
        arr = arr.reshape(1, 2)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name} must have shape (N, 2) or (2,), got {arr.shape}")
    return arr


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics ``(px, py, u0, v0)`` of a ``width x height`` camera.

    Parameters
    ----------
    width, height : int
        Image size in pixels (positive integers).
    px, py : float
        Focal length in pixels along ``u`` and ``v`` (positive, finite).
    u0, v0 : float
        Principal point in pixels (finite; it may lie outside the image, as for a shifted
        lens, but normally it is close to the centre).

    Raises
    ------
    ValueError
        Naming the offending field.
    """

    width: int = 640
    height: int = 480
    px: float = 600.0
    py: float = 600.0
    u0: float = 319.5
    v0: float = 239.5

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            val = getattr(self, name)
            if isinstance(val, (float, np.floating)) and float(val).is_integer():
                val = int(val)  # 640.0 from a config file
            if isinstance(val, bool) or not isinstance(val, (int, np.integer)):
                raise ValueError(f"{name} must be an integer, got {val!r}")
            if val <= 0:
                raise ValueError(f"{name} must be positive, got {val}")
            object.__setattr__(self, name, int(val))
        for name in ("px", "py", "u0", "v0"):
            val = getattr(self, name)
            try:
                fval = float(val)
            except (TypeError, ValueError):
                raise ValueError(f"{name} must be a real number, got {val!r}") from None
            if not math.isfinite(fval):
                raise ValueError(f"{name} must be finite, got {val!r}")
            object.__setattr__(self, name, fval)
        for name in ("px", "py"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"{name} (focal length in pixels) must be positive, "
                                 f"got {getattr(self, name)}")

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_fovy(cls, fovy_deg: float, width: int = 640, height: int = 480) -> CameraIntrinsics:
        """Square pixels, principal point at the image centre, vertical FOV ``fovy_deg``."""
        if not 0.0 < float(fovy_deg) < 180.0:
            raise ValueError(f"fovy_deg must be in (0, 180), got {fovy_deg}")
        f = 0.5 * height / math.tan(math.radians(float(fovy_deg)) / 2.0)
        return cls(width=width, height=height, px=f, py=f,
                   u0=(width - 1) / 2.0, v0=(height - 1) / 2.0)

    # ------------------------------------------------------------------ properties
    @property
    def K(self) -> FloatArray:
        """3x3 calibration matrix ``[[px, 0, u0], [0, py, v0], [0, 0, 1]]``."""
        return np.array([[self.px, 0.0, self.u0], [0.0, self.py, self.v0], [0.0, 0.0, 1.0]])

    @property
    def fovy_deg(self) -> float:
        """Vertical field of view in degrees, ``2 atan(H / (2 py))`` (full sensor height).

        This is what MuJoCo's ``camera/fovy`` means. It ignores any principal-point offset:
        with ``v0`` off-centre the frustum is asymmetric (see :mod:`vsasfm.vision.render`).
        """
        return math.degrees(2.0 * math.atan(0.5 * self.height / self.py))

    @property
    def fovx_deg(self) -> float:
        """Horizontal field of view in degrees, ``2 atan(W / (2 px))``."""
        return math.degrees(2.0 * math.atan(0.5 * self.width / self.px))

    @property
    def is_centered(self) -> bool:
        """True when the principal point is the exact image centre (to 1e-9 px)."""
        return (abs(self.u0 - (self.width - 1) / 2.0) < 1e-9
                and abs(self.v0 - (self.height - 1) / 2.0) < 1e-9)

    # ------------------------------------------------------------------ conversions
    def pixel_to_normalized(self, uv: ArrayLike) -> FloatArray:
        """``(N, 2)`` pixels ``(u, v)`` -> ``(N, 2)`` normalized ``(x, y)``."""
        p = _as_points(uv, "uv")
        out = np.empty_like(p)
        out[:, 0] = (p[:, 0] - self.u0) / self.px
        out[:, 1] = (p[:, 1] - self.v0) / self.py
        return out

    def normalized_to_pixel(self, xy: ArrayLike) -> FloatArray:
        """``(N, 2)`` normalized ``(x, y)`` -> ``(N, 2)`` pixels ``(u, v)``."""
        p = _as_points(xy, "xy")
        out = np.empty_like(p)
        out[:, 0] = self.u0 + self.px * p[:, 0]
        out[:, 1] = self.v0 + self.py * p[:, 1]
        return out

    def project(self, cP: ArrayLike) -> FloatArray:
        """``(N, 3)`` points in the camera frame -> ``(N, 2)`` pixels. Needs ``Z > 0``."""
        P = np.asarray(cP, dtype=np.float64).reshape(-1, 3)
        if np.any(P[:, 2] <= 0.0):
            raise ValueError("project: every point needs Z > 0 (in front of the camera)")
        return self.normalized_to_pixel(P[:, :2] / P[:, 2:3])

    def contains(self, uv: ArrayLike, margin: float = 0.0) -> NDArray[np.bool_]:
        """Which pixels lie inside the image, at least ``margin`` px from its border."""
        p = _as_points(uv, "uv")
        lo = -0.5 + margin
        return ((p[:, 0] >= lo) & (p[:, 0] <= self.width - 0.5 - margin)
                & (p[:, 1] >= lo) & (p[:, 1] <= self.height - 0.5 - margin))
