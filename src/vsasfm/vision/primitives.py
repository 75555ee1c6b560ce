"""Rendering and measuring a sphere or a cylinder: the ellipse by moments, the limbs by edges.

:class:`PrimitiveRenderer` renders, with MuJoCo (the camera conventions and the GL backend
of :mod:`vsasfm.vision.render`), a dark sphere or cylinder in front of a light wall 1 m
behind it, lit by the head light. Two measurements, each giving the features of
:mod:`vsasfm.core.sphere` / :mod:`vsasfm.core.cylinder`:

- :func:`measure_ellipse`: the sphere's image is a filled ellipse; Otsu's threshold, the
  largest dark blob, its image moments (``cv2.moments``): the centroid is the ellipse's
  centre and ``mu_ij / m00`` its normalized centred moments, converted to normalized
  coordinates (``n20 / px^2``, ``n11 / (px py)``, ``n02 / py^2``);
- :func:`measure_limbs`: the cylinder's limbs are its two long edges; Canny edges, each edge
  pixel assigned to the nearer predicted limb line within a band of ``band_px``, a total
  least-squares line per limb (the principal axis of its pixels), then ``(rho, theta)`` in
  normalized coordinates.

The prediction (the lines a tracker expects, e.g. from the previous frame) only selects the
pixels; the measured line is the fit's.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .intrinsics import CameraIntrinsics
from .render import _CRM, _check_pose, _make_renderer, _mat2quat, cv2, mujoco

FloatArray = NDArray[np.float64]


class PrimitiveRenderer:
    """Renders a sphere (``kind = "sphere"``, centre at the target frame's origin) or a
    cylinder (``"cylinder"``, axis the target frame's x axis, ``length``) of radius
    ``radius`` posed at ``target_wMo``, as 8-bit grayscale seen by the pinhole camera
    ``intrinsics``."""

    def __init__(self, intrinsics: CameraIntrinsics, target_wMo: ArrayLike, kind: str,
                 radius: float, length: float = 0.6, gray: float = 0.1,
                 background_gray: float = 0.85, multisample: int = 4) -> None:
        if kind not in ("sphere", "cylinder"):
            raise ValueError(f"kind: must be 'sphere' or 'cylinder', got {kind!r}")
        if not radius > 0.0 or not length > 0.0:
            raise ValueError("radius, length: must be > 0")
        self.intrinsics = K = intrinsics
        T = _check_pose(target_wMo, "target_wMo")
        p = T[:3, 3]
        q = _mat2quat(T[:3, :3])
        if K.px == K.py and K.is_centered:
            cam = f'fovy="{K.fovy_deg:.12g}"'
        else:
            cam = (f'resolution="{K.width} {K.height}" sensorsize="{K.width} {K.height}" '
                   f'focalpixel="{K.px:.12g} {K.py:.12g}" principalpixel='
                   f'"{(K.width - 1) / 2.0 - K.u0:.12g} {(K.height - 1) / 2.0 - K.v0:.12g}"')
        if kind == "sphere":
            geom = f'<geom type="sphere" size="{radius:.12g}" rgba="{gray} {gray} {gray} 1"/>'
        else:  # MuJoCo's cylinder axis is its local z: turn it onto the target's x
            geom = (f'<geom type="cylinder" size="{radius:.12g} {length / 2:.12g}" '
                    f'quat="0.7071067811865476 0 0.7071067811865476 0" '
                    f'rgba="{gray} {gray} {gray} 1"/>')
        bg = background_gray
        self.mjcf = f"""<mujoco model="vsasfm_primitive">
  <statistic extent="1" center="0 0 0"/>
  <visual>
    <global offwidth="{K.width}" offheight="{K.height}"/>
    <quality offsamples="{multisample}" shadowsize="0" numslices="256" numstacks="128"/>
    <headlight active="1" ambient="0.5 0.5 0.5" diffuse="0.5 0.5 0.5" specular="0 0 0"/>
    <map znear="0.005" zfar="50"/>
  </visual>
  <worldbody>
    <body name="target" pos="{p[0]:.12g} {p[1]:.12g} {p[2]:.12g}"
          quat="{q[0]:.12g} {q[1]:.12g} {q[2]:.12g} {q[3]:.12g}">
      {geom}
      <geom type="box" size="50 50 0.01" pos="0 0 1" rgba="{bg} {bg} {bg} 1"/>
    </body>
    <camera name="cam" mode="fixed" pos="0 0 -1" quat="0 1 0 0" {cam}/>
  </worldbody>
</mujoco>
"""
        self.model = mujoco.MjModel.from_xml_string(self.mjcf)
        self.data = mujoco.MjData(self.model)
        mujoco.mj_forward(self.model, self.data)
        self._cam = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, "cam")
        self._renderer: Any = _make_renderer(self.model, K.height, K.width)
        self._rgb = np.empty((K.height, K.width, 3), dtype=np.uint8)

    def render(self, wMc: ArrayLike) -> NDArray[np.uint8]:
        """Grayscale image ``(H, W)`` seen from the camera pose ``wMc``."""
        if self._renderer is None:
            raise RuntimeError("render called after close()")
        T = _check_pose(wMc, "wMc")
        self.model.cam_pos[self._cam] = T[:3, 3]
        self.model.cam_quat[self._cam] = _mat2quat(T[:3, :3] @ _CRM)
        mujoco.mj_camlight(self.model, self.data)
        self._renderer.update_scene(self.data, camera=self._cam)
        rgb = self._renderer.render(out=self._rgb)
        return cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __enter__(self) -> PrimitiveRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def measure_ellipse(img: NDArray[np.uint8], K: CameraIntrinsics
                    ) -> tuple[float, float, float, float, float] | None:
    """``(x_c, y_c, n20, n11, n02)`` (normalized coordinates) of the largest dark blob by its
    image moments, or ``None`` when there is none or it touches the image border."""
    _t, mask = cv2.threshold(img, 0, 255, cv2.THRESH_BINARY_INV + cv2.THRESH_OTSU)
    n, lab, stats, _c = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if n < 2:
        return None
    i = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    x, y, w, h = stats[i, :4]
    if x == 0 or y == 0 or x + w >= img.shape[1] or y + h >= img.shape[0]:
        return None
    m = cv2.moments((lab == i).astype(np.uint8), binaryImage=True)
    a = m["m00"]
    uc, vc = m["m10"] / a, m["m01"] / a
    return ((uc - K.u0) / K.px, (vc - K.v0) / K.py, m["mu20"] / a / K.px ** 2,
            m["mu11"] / a / (K.px * K.py), m["mu02"] / a / K.py ** 2)


def _pixel_line(rho: float, theta: float, K: CameraIntrinsics) -> FloatArray:
    """The normalized line ``x cos + y sin = rho`` as a pixel line ``(a, b, c)``,
    ``a u + b v + c = 0`` with ``a^2 + b^2 = 1``."""
    a, b = np.cos(theta) / K.px, np.sin(theta) / K.py
    c = -np.cos(theta) * K.u0 / K.px - np.sin(theta) * K.v0 / K.py - rho
    n = np.hypot(a, b)
    return np.array([a, b, c]) / n


def measure_limbs(img: NDArray[np.uint8], K: CameraIntrinsics, predicted: ArrayLike,
                  band_px: float = 6.0) -> FloatArray | None:
    """The two limb lines ``(rho_1, theta_1, rho_2, theta_2)`` (normalized coordinates) fitted
    to the Canny edges near the ``predicted`` lines (same layout), or ``None`` when a limb has
    fewer than 20 edge pixels in its band."""
    pr = np.asarray(predicted, dtype=np.float64).reshape(4)
    edges = cv2.Canny(img, 40, 120)
    v, u = np.nonzero(edges)
    P = np.column_stack([u, v, np.ones(len(u))]).astype(np.float64)
    lines = [_pixel_line(pr[0], pr[1], K), _pixel_line(pr[2], pr[3], K)]
    d = np.abs(np.column_stack([P @ ln for ln in lines]))
    out = []
    for j in range(2):
        sel = (d[:, j] < band_px) & (d[:, j] <= d[:, 1 - j])
        if np.count_nonzero(sel) < 20:
            return None
        X = P[sel, :2]
        c = X.mean(axis=0)
        w, V = np.linalg.eigh(np.cov((X - c).T))
        nrm = V[:, 0]  # the normal: the direction of least spread
        # back to normalized coordinates: n . ((u, v) - c) = 0 with u = u0 + px x
        a, b = nrm[0] * K.px, nrm[1] * K.py
        cc = nrm[0] * (K.u0 - c[0]) + nrm[1] * (K.v0 - c[1])
        e = np.hypot(a, b)
        out += [-cc / e, float(np.arctan2(b, a))]
    return np.array(out)


def line_errors(measured: ArrayLike, exact: ArrayLike, K: CameraIntrinsics
                ) -> tuple[float, float]:
    """``(angle error (rad), offset error (px))`` of a measured line against the exact one,
    as image lines (orientation-free): the angle between them and the distance from the
    measured line of the exact line's point nearest the principal point."""
    r1, t1 = (float(v) for v in np.asarray(measured, dtype=np.float64))
    r2, t2 = (float(v) for v in np.asarray(exact, dtype=np.float64))
    ang = abs((t1 - t2 + np.pi / 2) % np.pi - np.pi / 2)
    l1 = _pixel_line(r1, t1, K)
    l2 = _pixel_line(r2, t2, K)
    c0 = np.array([K.u0, K.v0])
    p = c0 - (l2[:2] @ c0 + l2[2]) * l2[:2]  # the exact line's point nearest (u0, v0)
    return float(ang), float(abs(l1[:2] @ p + l1[2]))


__all__ = ["PrimitiveRenderer", "line_errors", "measure_ellipse", "measure_limbs"]
