"""Offscreen CPU rendering of the N-dot (or textured) target with MuJoCo (what the camera sees).

The scene is built in memory as MJCF: a light-grey board whose front face is the target
plane ``z_o = 0``, one dark disk of radius ``dot_radius`` centred on each target point
(default: ``(-h,-h,0), (h,-h,0), (h,h,0), (-h,h,0)``, ``h = 0.125``, [P] Sec. IV: a 0.25 m
square; any ``points_o`` otherwise),
a flat grey background wall 1 m behind the board (a geom: with MSAA it renders ~2x faster
than a skybox on llvmpipe), ambient + head light, no shadows. The dots face ``-z_o``:
a camera at ``cMo = (R = I, t = (0, 0, 0.5))`` -- i.e. at ``z_o = -0.5`` looking along
``+z_o`` -- sees them, and so does any camera with its optical axis pointing into the board.

Non-coplanar targets. A point with ``z_o != 0`` gets its disk at the point, oriented like the
board (a disk parallel to the board, facing ``-z_o``), standing off the board: in front of
it for ``z_o < 0``. A point behind the board (``z_o > 0``) would be hidden, so the board is
moved back to ``z_o = max_i z_i`` (the choice that keeps every dot visible and leaves the
board at ``z_o = 0`` for every target with no point behind that plane, the square's
included: its MJCF, hence its pixels, are today's). A disk standing off the board can
occlude another one in an oblique view: that is what a real camera would see.

Textured targets. With ``patches`` (e.g. AprilTags, :mod:`vsasfm.vision.apriltag`) the
board carries textured squares instead of dots: each is a thin mesh whose front face lies
in ``z_o = 0`` with explicit texture coordinates (the image's row 0 along ``y_o = y0``, so
it is upright as seen from the desired pose), its texture written into the compiled model
before the GL context uploads it (MJCF has no in-memory texture data), modulated by the
board's albedo so that the tag's quiet zone and the board are one light region.

Camera frames. Ours (``C``, ViSP's): ``z`` forward, ``x`` right, ``y`` down. MuJoCo's camera
(``M``) looks along its ``-z`` axis with ``y`` up and ``x`` right, so ``cRm = diag(1, -1, -1)``
(a half turn about ``x``) and ``wRm = wRc @ diag(1, -1, -1)``; the positions coincide.

Intrinsics. With square pixels and the principal point at the exact image centre
(``((W-1)/2, (H-1)/2)``, see :mod:`vsasfm.vision.intrinsics`) the MuJoCo camera is set by
``fovy = 2 atan(H / (2 py))``. Otherwise the MJCF intrinsic attributes are used
(``sensorsize = resolution = (W, H)``, ``focalpixel = (px, py)`` and
``principalpixel = ((W-1)/2 - u0, (H-1)/2 - v0)``; the signs were measured on MuJoCo 4.0
and are covered by ``tests/test_vision.py``). OpenGL puts pixel ``i``'s centre at ``i + 0.5``;
the ``-1/2`` above converts to our pixel-centre-at-``i`` convention.

Backend. Rendering uses ``mujoco.Renderer`` on an offscreen OpenGL context; on a machine
without a GPU that is Mesa's llvmpipe software rasterizer, reached through EGL (preferred)
or OSMesa. ``MUJOCO_GL`` must be set before :mod:`mujoco` is first imported: importing this
module does it (:func:`vsasfm.vision.backend.select_gl_backend`: a value the user set is
kept, else EGL if it works, else OSMesa). If mujoco was imported earlier with ``MUJOCO_GL``
unset, :class:`TargetRenderer` raises :class:`RenderBackendError` saying so.
"""

from __future__ import annotations

import atexit
import os
import sys
import weakref
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vsasfm.vision.backend import (
    APT_PACKAGES,
    INSTALL_HINT,
    RenderBackendError,
    choose_backend,
    select_gl_backend,
)
from vsasfm.vision.intrinsics import CameraIntrinsics

__all__ = [
    "APT_PACKAGES",
    "DEFAULT_DOT_RADIUS",
    "GL_BACKEND",
    "TARGET_HALF_SIDE",
    "RenderBackendError",
    "TargetRenderer",
    "distortion_maps",
    "projected_disk_centers",
    "select_gl_backend",
    "target_points",
]

FloatArray = NDArray[np.float64]

#: Half side ``h`` of the target square ([P] Sec. IV: 0.25 m square).
TARGET_HALF_SIDE = 0.125

#: Default dot radius (m). 2 cm disks on a 25 cm square: at the 0.5 m desired distance with a
#: 600 px focal a dot is ~48 px across, the usual size of ViSP ``vpDot2`` targets (big enough
#: for a sub-0.1 px centroid, small enough to stay separated and inside the image).
DEFAULT_DOT_RADIUS = 0.02

#: True when mujoco was imported before this module with MUJOCO_GL unset: mujoco then
#: picked GLFW, which cannot work headless (and retrying a failed context can abort).
_MUJOCO_PRELOADED_WITHOUT_GL = "mujoco" in sys.modules and not os.environ.get("MUJOCO_GL")
#: The backend this process uses ("" when mujoco chose before us: see _adopt_offscreen_context).
GL_BACKEND = select_gl_backend()
_BACKEND_FAILURE: str | None = None  # first context-creation failure, reported again after

import cv2  # noqa: E402
import mujoco  # noqa: E402

# --------------------------------------------------------------------------- geometry helpers
_CRM = np.diag([1.0, -1.0, -1.0])  # our camera frame -> MuJoCo camera frame (rotation)


def target_points(half_side: float = TARGET_HALF_SIDE) -> FloatArray:
    """The 4 target points in the target frame, ``(4, 3)``, in the project's order."""
    h = float(half_side)
    return np.array([[-h, -h, 0.0], [h, -h, 0.0], [h, h, 0.0], [-h, h, 0.0]])


def _check_pose(M: ArrayLike, name: str) -> FloatArray:
    T = np.asarray(M, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"{name} must be a 4x4 homogeneous matrix, got shape {T.shape}")
    R = T[:3, :3]
    if not np.all(np.isfinite(T)) or np.abs(R @ R.T - np.eye(3)).max() > 1e-6 \
            or np.linalg.det(R) < 0:
        raise ValueError(f"{name} rotation block is not a rotation matrix")
    return T


def _inv_pose(T: FloatArray) -> FloatArray:
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out


def _mat2quat(R: FloatArray) -> FloatArray:
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=np.float64).ravel())
    return q


def projected_disk_centers(cMo: ArrayLike, intrinsics: CameraIntrinsics,
                           centers_o: ArrayLike, radius: float) -> FloatArray:
    """Pixel centroid of the *image* of each disk (centre ``centers_o``, parallel to z_o=0).

    A disk centred at ``(cx, cy, cz)`` lies in the plane ``z_o = cz``, which maps to the image
    through ``H = K [r1 r2 t + cz r3]`` (``cz = 0``: the board plane, ``H = K [r1 r2 t]``).
    A circle maps through that plane-to-image homography to a conic
    ``C = H^-T Q H^-1``; when the whole disk is in front of the camera that conic is an
    ellipse, whose area centroid is its centre ``-A^-1 b`` (``C = [[A, b], [b^T, c]]``). This
    is what a perfect area-weighted centroid measures: it differs from the projection of the
    disk centre by ``O(r^2)`` for oblique views (perspective bias) and equals it for a
    fronto-parallel plane. Returns ``(N, 2)``.
    """
    T = np.asarray(cMo, dtype=np.float64)
    P = np.asarray(centers_o, dtype=np.float64).reshape(-1, 3)
    H = intrinsics.K @ np.column_stack([T[:3, 0], T[:3, 1], T[:3, 3]])
    Hinv0 = np.linalg.inv(H)
    out = np.empty((P.shape[0], 2))
    r2 = float(radius) ** 2
    for i, (cx, cy, cz) in enumerate(P):
        if cz == 0.0:
            Hinv = Hinv0
        else:
            Hinv = np.linalg.inv(intrinsics.K @ np.column_stack(
                [T[:3, 0], T[:3, 1], T[:3, 3] + cz * T[:3, 2]]))
        Q = np.array([[1.0, 0.0, -cx], [0.0, 1.0, -cy], [-cx, -cy, cx * cx + cy * cy - r2]])
        C = Hinv.T @ Q @ Hinv
        A, b = C[:2, :2], C[:2, 2]
        if np.linalg.det(A) <= 0.0:
            raise ValueError(f"disk {i} does not project to an ellipse (not fully in front)")
        out[i] = -np.linalg.solve(A, b)
    return out


def distortion_maps(intrinsics: CameraIntrinsics, dc: ArrayLike
                    ) -> tuple[CameraIntrinsics, NDArray[np.float32], NDArray[np.float32]]:
    """The pinhole camera to render and the ``cv2.remap`` maps that distort its image.

    For each pixel ``(u, v)`` of the distorted ``W x H`` image, its normalized point
    ``((u - u0) / px, (v - v0) / py)`` is undistorted
    (:func:`vsasfm.core.kernels.undistort_points_into`, the inverse of
    :func:`~vsasfm.core.kernels.distort_pt`) and mapped to the pinhole pixel it comes from
    (the inverse of the maps ``cv2.initUndistortRectifyMap`` builds to undistort an image).
    The pinhole camera has the same focal lengths, enlarged by a border (shifted principal
    point) so that every source pixel lies inside it with 2 px to spare. Raises
    ``ValueError`` when a pixel of the image has no undistorted point (the polynomial folds
    back inside the image: the coefficients are not valid over the whole sensor).
    """
    from ..core import kernels as K

    Ki = intrinsics
    W, H = Ki.width, Ki.height
    uu, vv = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    sd = np.empty((H * W, 2))
    sd[:, 0] = (uu.ravel() - Ki.u0) / Ki.px
    sd[:, 1] = (vv.ravel() - Ki.v0) / Ki.py
    s = np.empty_like(sd)
    dca = np.ascontiguousarray(dc, dtype=np.float64)
    bad = K.undistort_points_into(sd, dca, s)
    if bad:
        raise ValueError(f"distortion {dca.tolist()}: {bad} pixels of the {W}x{H} image have "
                         "no undistorted point (the lens model folds back inside the image)")
    mu = Ki.u0 + Ki.px * s[:, 0]
    mv = Ki.v0 + Ki.py * s[:, 1]
    left = max(0, int(np.ceil(-mu.min())) + 2)
    top = max(0, int(np.ceil(-mv.min())) + 2)
    right = max(0, int(np.ceil(mu.max() - (W - 1))) + 2)
    bottom = max(0, int(np.ceil(mv.max() - (H - 1))) + 2)
    Kr = CameraIntrinsics(W + left + right, H + top + bottom, Ki.px, Ki.py, Ki.u0 + left,
                          Ki.v0 + top)
    mx = (mu + left).reshape(H, W).astype(np.float32)
    my = (mv + top).reshape(H, W).astype(np.float32)
    return Kr, mx, my


# --------------------------------------------------------------------------- renderer
def _adopt_offscreen_context() -> bool:
    """Switch mujoco's classic renderer from GLFW to an offscreen context, in-process.

    Only for the case where mujoco was imported with ``MUJOCO_GL`` unset on a headless
    machine, before PyOpenGL was loaded (PyOpenGL fixes its platform at import). Relies on
    ``mujoco.rendering.classic.gl_context.GLContext`` (MuJoCo >= 3.x layout), looked up by
    ``mujoco.Renderer`` at construction; returns False if that layout is not found.
    """
    global GL_BACKEND
    if "OpenGL" in sys.modules:
        return False
    try:
        import importlib

        import mujoco.glfw as mglfw
        from mujoco.rendering.classic import gl_context as glc
    except ImportError:
        return False
    if getattr(glc, "GLContext", None) is not getattr(mglfw, "GLContext", None):
        return False
    chosen = choose_backend()
    os.environ["MUJOCO_GL"] = chosen
    os.environ.setdefault("PYOPENGL_PLATFORM", chosen)
    try:
        glc.GLContext = importlib.import_module(f"mujoco.{chosen}").GLContext
    except (ImportError, AttributeError):
        return False
    GL_BACKEND = chosen
    return True


def _make_renderer(model: Any, height: int, width: int) -> Any:
    """``mujoco.Renderer`` or :class:`RenderBackendError` (never retries a broken backend:
    a second context creation after a failed one can abort the interpreter)."""
    global _BACKEND_FAILURE
    if _BACKEND_FAILURE is not None:
        raise RenderBackendError(_BACKEND_FAILURE)
    headless = not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    if _MUJOCO_PRELOADED_WITHOUT_GL and headless and GL_BACKEND == "":
        if not _adopt_offscreen_context():
            _BACKEND_FAILURE = (
                "mujoco was imported before vsasfm.vision.render while MUJOCO_GL was unset, "
                "so it chose GLFW, which needs a display (and PyOpenGL was already loaded, so "
                "the context class could not be switched). Export MUJOCO_GL=egl (or osmesa) "
                "before starting Python, or call vsasfm.vision.backend.select_gl_backend() "
                "before the first `import mujoco`.\n" + INSTALL_HINT)
            raise RenderBackendError(_BACKEND_FAILURE)
    try:
        return mujoco.Renderer(model, height=height, width=width)
    except ValueError:  # argument errors (image larger than the framebuffer): not the backend
        raise
    except Exception as exc:  # GL context creation: ImportError, RuntimeError, FatalError...
        _BACKEND_FAILURE = (
            f"cannot create an offscreen OpenGL context with MUJOCO_GL="
            f"{os.environ.get('MUJOCO_GL', '')!r}: {type(exc).__name__}: {exc}\n"
            + INSTALL_HINT)
        raise RenderBackendError(_BACKEND_FAILURE) from exc


_LIVE: weakref.WeakSet[TargetRenderer] = weakref.WeakSet()


@atexit.register
def _close_all() -> None:
    """Free GL contexts before interpreter teardown (OSMesa's free() fails noisily after)."""
    for r in list(_LIVE):
        try:
            r.close()
        except Exception:
            pass


class TargetRenderer:
    """Renders the N-dot target seen by a pinhole camera, as 8-bit grayscale.

    Parameters
    ----------
    intrinsics : CameraIntrinsics
        The camera (image size and pinhole parameters, no distortion).
    target_wMo : (4, 4) array
        Pose of the target frame in the world frame.
    dot_radius : float
        Radius of the dark disks in metres (default 0.02, see :data:`DEFAULT_DOT_RADIUS`).
    half_side : float
        Half side of the square formed by the dot centres (default 0.125); used when
        ``points_o`` is not given.
    points_o : (N, 3) array, optional
        Dot centres in the target frame (any N >= 1; default: the square of ``half_side``).
        Dots must be more than ``2 dot_radius`` apart (they would overlap).
    board_size : float, optional
        Side of the square board carrying the dots (m); default 0.6 m, enlarged to hold the
        dots with a 5 cm border when they do not fit.
    board_gray, dot_gray, background_gray : float
        Albedo in [0, 1] of the board, the dots and the background wall (100 m x 100 m,
        parallel to the board, 1 m behind it; outside it MuJoCo's clear colour is black).
    ambient, diffuse : float
        Head-light ambient and diffuse intensity (the head light sits at the camera, so a
        fronto-parallel board renders at ``board_gray * (ambient + diffuse)``).
    multisample : int
        MSAA samples (anti-aliasing; 0 or 1 disables it). 4 (default) gives the partial-
        coverage edges a real sensor integrates, which the sub-pixel centroid relies on.
    noise_std : float
        Standard deviation of additive Gaussian noise in gray levels (0 = none).
    blur_sigma : float
        Standard deviation (px) of a Gaussian blur, applied before the noise (0 = none).
    rng : numpy Generator or int or None
        Source of the image noise (seeded generator -> reproducible images).
    distortion : 5 floats, optional
        Brown-Conrady coefficients ``(k1, k2, p1, p2, k3)`` of the lens (OpenCV's order,
        :mod:`vsasfm.vision.calibration`): the image is the pinhole render warped by
        ``cv2.remap`` (bilinear) with the inverse map ``distorted pixel -> where its ray
        meets the pinhole image`` (:func:`distortion_maps`, the kernels'
        :func:`~vsasfm.core.kernels.undistort_pt`), before the blur and the noise (which
        belong to the sensor). The pinhole render is enlarged to hold every source pixel
        (a barrel lens sees more than its pinhole). ``None`` or all zeros: no distortion.
    patches : list of ``(image, (x0, y0, x1, y1))``, optional
        Textured squares drawn on the board face ``z_o = 0`` (e.g. AprilTags,
        :func:`vsasfm.vision.apriltag.tag_textures`): ``image`` (uint8, gray) covers the
        target-frame rectangle ``[x0, x1] x [y0, y1]``, its row 0 along ``y = y0`` and its
        column 0 along ``x = x0`` (so an image seen upright at the desired pose, where
        ``x_o`` is right and ``y_o`` down, is rendered upright). Each is a thin textured
        mesh (a 2-triangle front face with explicit texture coordinates, facing ``-z_o``).
        The texture is modulated by ``board_gray`` (its white renders as the board does,
        so a tag's quiet zone and the board around it make one light region: a step between
        them would be a second, concentric quad that the ArUco detector merges with the tag
        and fails to decode). With patches the dots are not drawn (``points_o`` are then
        only the points the projection helpers use); patches must not overlap.

    Notes
    -----
    The camera is placed by writing ``model.cam_pos`` / ``model.cam_quat`` of a fixed camera
    attached to the world body and recomputing camera poses with ``mj_camlight``; nothing is
    simulated. Not thread-safe: one renderer per thread / process. Call :meth:`close` (or use
    it as a context manager) to free the GL context deterministically.
    """

    def __init__(
        self,
        intrinsics: CameraIntrinsics | None = None,
        target_wMo: ArrayLike | None = None,
        dot_radius: float = DEFAULT_DOT_RADIUS,
        *,
        half_side: float = TARGET_HALF_SIDE,
        points_o: ArrayLike | None = None,
        board_size: float | None = None,
        board_gray: float = 0.85,
        dot_gray: float = 0.08,
        background_gray: float = 0.35,
        ambient: float = 0.45,
        diffuse: float = 0.55,
        multisample: int = 4,
        noise_std: float = 0.0,
        blur_sigma: float = 0.0,
        rng: np.random.Generator | int | None = None,
        distortion: ArrayLike | None = None,
        patches: Sequence[tuple[NDArray[np.uint8], tuple[float, float, float, float]]]
        | None = None,
    ) -> None:
        self.intrinsics = intrinsics if intrinsics is not None else CameraIntrinsics()
        if not isinstance(self.intrinsics, CameraIntrinsics):
            raise TypeError("intrinsics must be a CameraIntrinsics")
        #: the pinhole camera MuJoCo renders (the intrinsics, enlarged behind a barrel lens)
        self.render_intrinsics = self.intrinsics
        self.distortion: FloatArray | None = None
        self._maps: tuple[NDArray[np.float32], NDArray[np.float32]] | None = None
        if distortion is not None:
            dc = np.asarray(distortion, dtype=np.float64).reshape(-1)
            if dc.shape != (5,) or not np.all(np.isfinite(dc)):
                raise ValueError("distortion must be 5 finite numbers (k1, k2, p1, p2, k3)")
            if np.any(dc != 0.0):
                self.distortion = dc
                self.render_intrinsics, mx, my = distortion_maps(self.intrinsics, dc)
                self._maps = (mx, my)
        self.target_wMo = _check_pose(np.eye(4) if target_wMo is None else target_wMo,
                                      "target_wMo").copy()
        if not dot_radius > 0.0:
            raise ValueError(f"dot_radius must be positive, got {dot_radius}")
        if points_o is None:
            if not half_side > dot_radius:
                raise ValueError("half_side must exceed dot_radius")
            pts = target_points(half_side)
        else:
            pts = np.array(points_o, dtype=np.float64).reshape(-1, 3)
            if pts.shape[0] < 1 or not np.all(np.isfinite(pts)):
                raise ValueError("points_o must be a finite (N, 3) array, N >= 1")
            if pts.shape[0] > 1 and not patches:
                d = np.linalg.norm(pts[:, None, :2] - pts[None, :, :2], axis=2)
                d[np.diag_indices_from(d)] = np.inf
                i, j = np.unravel_index(int(np.argmin(d)), d.shape)
                if not d[i, j] > 2.0 * dot_radius:
                    raise ValueError(
                        f"dots {min(i, j)} and {max(i, j)} overlap: their centres are "
                        f"{d[i, j]:.4g} m apart across the board, at most 2 dot_radius = "
                        f"{2.0 * dot_radius:.4g} m")
        self.patches = [] if patches is None else [
            (np.ascontiguousarray(img, dtype=np.uint8), tuple(float(v) for v in ext))
            for img, ext in patches]
        for img, (x0, y0, x1, y1) in self.patches:
            if img.ndim != 2 or min(img.shape) < 2 or not (x1 > x0 and y1 > y0):
                raise ValueError("patches: each needs a 2-D uint8 image and x1 > x0, y1 > y0")
        reach = float(np.abs(pts[:, :2]).max()) + dot_radius
        if self.patches:
            pz = pts[:, 2]
            if np.any(pz != 0.0):
                raise ValueError("patches: the points of a textured target lie on z_o = 0")
            reach = max(max(abs(v) for v in ext) for _, ext in self.patches)
        if board_size is None:
            board_size = 0.6 if 0.6 > 2.0 * reach else 2.0 * reach + 0.1
        if not board_size > 2.0 * reach:
            raise ValueError("board_size must contain the dots: > 2 (max |x|, |y| of the "
                             "centres + dot_radius)")
        for name, val in (("board_gray", board_gray), ("dot_gray", dot_gray),
                          ("background_gray", background_gray), ("ambient", ambient),
                          ("diffuse", diffuse)):
            if not 0.0 <= val <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {val}")
        if noise_std < 0.0:
            raise ValueError(f"noise_std must be >= 0, got {noise_std}")
        if blur_sigma < 0.0:
            raise ValueError(f"blur_sigma must be >= 0, got {blur_sigma}")
        self.dot_radius = float(dot_radius)
        self.half_side = float(half_side)
        self.points_o = pts
        self.noise_std = float(noise_std)
        self.blur_sigma = float(blur_sigma)
        self.rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        self.mjcf = self._build_mjcf(board_size, board_gray, dot_gray, background_gray,
                                     ambient, diffuse, int(multisample))
        self._renderer: Any = None
        self.model = mujoco.MjModel.from_xml_string(self.mjcf)
        self.data = mujoco.MjData(self.model)
        self._upload_patches()
        mujoco.mj_forward(self.model, self.data)
        self._cam_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, "cam")
        self._target_body = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "target")
        W, H = self.render_intrinsics.width, self.render_intrinsics.height
        self._renderer = _make_renderer(self.model, H, W)
        _LIVE.add(self)
        self._rgb = np.empty((H, W, 3), dtype=np.uint8)
        self._noise_lut: NDArray[np.int16] | None = None
        self._noise_lut_std = -1.0
        self._gray = np.empty((H, W), dtype=np.uint8)

    # ------------------------------------------------------------------ scene
    def _build_mjcf(self, board_size: float, board_gray: float, dot_gray: float,
                    background_gray: float, ambient: float, diffuse: float,
                    multisample: int) -> str:
        K = self.render_intrinsics
        p = self.target_wMo[:3, 3]
        q = _mat2quat(self.target_wMo[:3, :3])
        dz = 5e-5  # dot half thickness: dots span z_o in [0, 1e-4], board face at z_o = dz
        bt = 0.005  # board half thickness
        zb = max(0.0, float(self.points_o[:, 2].max()))  # board behind every dot (see top)
        board_z = f"{dz + bt:.12g}" if zb == 0.0 else f"{zb + dz + bt:.12g}"
        wz = "1" if zb == 0.0 else f"{zb + 1.0:.12g}"
        if K.px == K.py and K.is_centered:
            cam_intr = f'fovy="{K.fovy_deg:.12g}"'
        else:
            ppx = (K.width - 1) / 2.0 - K.u0
            ppy = (K.height - 1) / 2.0 - K.v0
            cam_intr = (f'resolution="{K.width} {K.height}" '
                        f'sensorsize="{K.width} {K.height}" '
                        f'focalpixel="{K.px:.12g} {K.py:.12g}" '
                        f'principalpixel="{ppx:.12g} {ppy:.12g}"')
        def g(x: float) -> str:
            return f"{x:.6g} {x:.6g} {x:.6g}"
        dots = "\n".join(
            f'      <geom name="dot{i}" type="cylinder" size="{self.dot_radius:.12g} {dz}" '
            f'pos="{X:.12g} {Y:.12g} {dz if Z == 0.0 else f"{Z + dz:.12g}"}" '
            f'rgba="{g(dot_gray)} 1"/>'
            for i, (X, Y, Z) in enumerate(self.points_o)) if not self.patches else ""
        assets = ""
        for i, (img, (x0, y0, x1, y1)) in enumerate(self.patches):
            # front face (z_o = 0, normal -z_o: triangles wound clockwise in x-y) and a
            # back face dz behind it, on the board (MuJoCo needs non-coplanar vertices for
            # the mesh's convex hull); no side faces: seen edge-on, unlit, they put dark
            # specks on the patch's border under MSAA. texcoord (0, 0) is the image's
            # first row and column
            v = (f"{x0:.12g} {y0:.12g} 0 {x1:.12g} {y0:.12g} 0 {x1:.12g} {y1:.12g} 0 "
                 f"{x0:.12g} {y1:.12g} 0 {x0:.12g} {y0:.12g} {dz} {x1:.12g} {y0:.12g} {dz} "
                 f"{x1:.12g} {y1:.12g} {dz} {x0:.12g} {y1:.12g} {dz}")
            assets += (
                f'    <texture name="patch{i}" type="2d" builtin="flat" width="{img.shape[1]}"'
                f' height="{img.shape[0]}" rgb1="1 1 1" rgb2="1 1 1"/>\n'
                f'    <material name="patch{i}" texture="patch{i}" rgba="{g(board_gray)} 1" '
                f'specular="0" shininess="0"/>\n'
                f'    <mesh name="patch{i}" vertex="{v}" face="0 2 1 0 3 2 4 5 6 4 6 7" '
                f'texcoord="0 0 1 0 1 1 0 1 0 0 1 0 1 1 0 1"/>\n')
            dots += (f'\n      <geom name="patch{i}" type="mesh" mesh="patch{i}" '
                     f'material="patch{i}" contype="0" conaffinity="0"/>')
        if assets:
            assets = f"  <asset>\n{assets}  </asset>\n"
        return f"""<mujoco model="vsasfm_target">
  <statistic extent="1" center="0 0 0"/>
  <visual>
    <global offwidth="{K.width}" offheight="{K.height}"/>
    <quality offsamples="{multisample}" shadowsize="0"/>
    <headlight active="1" ambient="{g(ambient)}" diffuse="{g(diffuse)}" specular="0 0 0"/>
    <map znear="0.005" zfar="50"/>
  </visual>
{assets}  <worldbody>
    <body name="target" pos="{p[0]:.12g} {p[1]:.12g} {p[2]:.12g}"
          quat="{q[0]:.12g} {q[1]:.12g} {q[2]:.12g} {q[3]:.12g}">
      <geom name="board" type="box" size="{board_size / 2:.12g} {board_size / 2:.12g} {bt}"
            pos="0 0 {board_z}" rgba="{g(board_gray)} 1"/>
{dots}
      <geom name="wall" type="box" size="50 50 0.01" pos="0 0 {wz}" rgba="{g(background_gray)} 1"/>
    </body>
    <camera name="cam" mode="fixed" pos="0 0 -1" quat="0 1 0 0" {cam_intr}/>
  </worldbody>
</mujoco>
"""

    def _upload_patches(self) -> None:
        """Write the patch images into the model's textures (before the GL context is made,
        which uploads them): MJCF has no in-memory texture data."""
        for i, (img, _) in enumerate(self.patches):
            t = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_TEXTURE, f"patch{i}")
            adr, nc = int(self.model.tex_adr[t]), int(self.model.tex_nchannel[t])
            n = img.size * nc
            self.model.tex_data[adr:adr + n] = np.repeat(img.reshape(-1), nc) if nc != 4 \
                else np.column_stack([np.repeat(img.reshape(-1, 1), 3, axis=1),
                                      np.full((img.size, 1), 255, np.uint8)]).reshape(-1)

    # ------------------------------------------------------------------ poses
    def set_target_pose(self, target_wMo: ArrayLike) -> None:
        """Move the target (world pose of its frame)."""
        T = _check_pose(target_wMo, "target_wMo")
        self.target_wMo = T.copy()
        self.model.body_pos[self._target_body] = T[:3, 3]
        self.model.body_quat[self._target_body] = _mat2quat(T[:3, :3])
        mujoco.mj_kinematics(self.model, self.data)

    def cMo(self, wMc: ArrayLike) -> FloatArray:
        """Pose of the target in the camera frame for camera pose ``wMc``."""
        return _inv_pose(_check_pose(wMc, "wMc")) @ self.target_wMo

    def project_centers(self, wMc: ArrayLike) -> FloatArray:
        """Pinhole projection of the N dot centres, ``(N, 2)`` pixels."""
        T = self.cMo(wMc)
        cP = self.points_o @ T[:3, :3].T + T[:3, 3]
        return self.intrinsics.project(cP)

    def expected_centroids(self, wMc: ArrayLike) -> FloatArray:
        """Exact area centroids of the N projected disks (see :func:`projected_disk_centers`)."""
        return projected_disk_centers(self.cMo(wMc), self.intrinsics, self.points_o,
                                      self.dot_radius)

    # ------------------------------------------------------------------ rendering
    def render_rgb(self, wMc: ArrayLike) -> NDArray[np.uint8]:
        """Noise-free, blur-free RGB image ``(H, W, 3)`` (a view on an internal buffer); the
        pinhole render of :attr:`render_intrinsics` (not distorted) when there is a lens."""
        if self._renderer is None:
            raise RuntimeError("render called after close()")
        T = _check_pose(wMc, "wMc")
        m, d = self.model, self.data
        m.cam_pos[self._cam_id] = T[:3, 3]
        m.cam_quat[self._cam_id] = _mat2quat(T[:3, :3] @ _CRM)
        mujoco.mj_camlight(m, d)
        self._renderer.update_scene(d, camera=self._cam_id)
        return self._renderer.render(out=self._rgb)

    def render(self, wMc: ArrayLike) -> NDArray[np.uint8]:
        """Grayscale image ``(H, W)`` uint8 seen from camera pose ``wMc`` (a new array)."""
        rgb = self.render_rgb(wMc)
        gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY, dst=self._gray)
        if self._maps is not None:  # the lens
            gray = cv2.remap(gray, self._maps[0], self._maps[1], cv2.INTER_LINEAR,
                             borderMode=cv2.BORDER_REPLICATE)
        if self.blur_sigma > 0.0:
            gray = cv2.GaussianBlur(gray, (0, 0), self.blur_sigma)
        if self.noise_std > 0.0:
            return self._add_noise(gray)  # type: ignore[arg-type]
        return gray.copy()  # type: ignore[return-value]

    def _add_noise(self, gray: NDArray[np.uint8]) -> NDArray[np.uint8]:
        """``clip(round(gray + noise_std * n), 0, 255)``, ``n ~ N(0, 1)`` i.i.d. per pixel.

        ``n`` is drawn by inverse-CDF sampling of 16-bit uniform integers from ``self.rng``
        (quantile resolution 2^-16, tails cut at 4.3 sigma), with ``round(noise_std * n)``
        tabulated: since ``gray`` is an integer, ``round(gray + x) = gray + round(x)``. That is
        5x faster than ``Generator.standard_normal`` for a 640x480 frame (0.6 vs 3 ms).
        """
        if self._noise_lut is None or self._noise_lut_std != self.noise_std:
            from scipy.special import ndtri

            q = (np.arange(65536, dtype=np.float64) + 0.5) / 65536.0
            self._noise_lut = np.rint(self.noise_std * ndtri(q)).astype(np.int16)
            self._noise_lut_std = self.noise_std
        idx = self.rng.integers(0, 65536, size=gray.shape, dtype=np.uint16)
        noisy = self._noise_lut.take(idx)
        noisy += gray
        np.clip(noisy, 0, 255, out=noisy)
        return noisy.astype(np.uint8)

    def render_many(self, poses: Sequence[ArrayLike]) -> list[NDArray[np.uint8]]:
        """Render a sequence of camera poses."""
        return [self.render(T) for T in poses]

    # ------------------------------------------------------------------ lifetime
    def close(self) -> None:
        """Free the GL context (idempotent)."""
        r, self._renderer = self._renderer, None
        if r is not None:
            r.close()

    def __enter__(self) -> TargetRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # interpreter shutdown: GL libraries may be gone
            pass
