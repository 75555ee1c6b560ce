"""AprilTag 36h11 targets: geometry, textures, detection and frame-to-frame tracking.

Geometry (the one definition used by the scene, the renderer and the tracker)
-----------------------------------------------------------------------------
A tag of *size* ``s`` is the square of its **black border**, outer edge to outer edge: the
8 x 8-cell square (6 x 6 data cells inside a 1-cell black border) whose outer corners are
the four corners OpenCV's detector returns. Its white quiet zone lies outside that square
and is not counted in ``s``. A tag lies in the target plane ``z_o = 0``, its image upright
when the target frame is seen as the camera sees it at the desired pose (``x_o`` right,
``y_o`` down): the marker image's top-left corner is at ``(-s/2, -s/2)``.

Points. Tag ``k`` of the list ``ids`` (in the order given) contributes the 4 points
``4k .. 4k + 3``, in OpenCV's corner order (the marker's own top-left, top-right,
bottom-right, bottom-left, i.e. clockwise as seen by the camera):
``c_k + (-s/2, -s/2), (s/2, -s/2), (s/2, s/2), (-s/2, s/2)`` -- for one tag of size
0.25 m centred on the origin these are exactly [P]'s square (``scene.side_m = 0.25``).

Board. ``k`` tags are laid out row-major on a grid of ``cols = ceil(sqrt(k))`` columns and
``ceil(k / cols)`` rows (tag ``j`` at column ``j % cols``, row ``j // cols``; rows go down,
``+y_o``), neighbours ``s + spacing`` apart (``spacing``: the gap between two black
borders), the grid centred on the origin.

Texture. Each tag is drawn by MuJoCo as its own textured square (the marker image from
``cv2.aruco.generateImageMarker`` with ``DICT_APRILTAG_36h11``, ``texels_per_cell`` texels
per cell, surrounded by a white quiet zone of ``min(2 cells, spacing / 2)``, rounded down
to whole texels), so each tag's corners are exact in the target frame whatever the spacing.
The resolution follows the image (:func:`texels_per_cell_for`: about one texel per pixel
at the desired pose; the cell edges fall on texel edges, so they are sharp in the
texture).

Detection and tracking (:class:`TagTracker`)
-------------------------------------------
``cv2.aruco.ArucoDetector`` (AprilTag 36h11 dictionary, no corner refinement of its own)
finds the tags and their ids; each corner is identified by (tag id, corner index), never by
geometry. The corners are then refined by :func:`refine_tag_corners`: each side of the
black border is located to sub-pixel precision along perpendicular intensity profiles
(the coverage-integral edge position of an anti-aliased step), a line is fitted to each
side and the corners are the intersections of consecutive lines (a line stays a line
through a pinhole camera). Measured on rendered 640x480 frames
(``benchmarks/bench_vision.py --target apriltag``, corner error median / max, CPU time):
the line fit 0.004 / 0.06 px, 2.8 ms per frame with the detection; OpenCV's
``CORNER_REFINE_SUBPIX`` 0.15 / 0.37 px (biased ~0.07 px per axis toward the inside of the
corner's wedge), 1.4 ms; its ``CORNER_REFINE_APRILTAG`` 0.08 / 0.72 px once its
half-pixel convention is undone, 2.8 ms, 56 ms with image noise (table in README.md).

Between frames the detector runs on a crop around the prediction (previous corners +
their last displacement, plus a margin); when a tag is not found there, on the whole
frame. A tag found nowhere raises :class:`TagLostError` (a
:class:`vsasfm.vision.tracker.FeatureLostError`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vsasfm.vision.tags import (
    TAG36H11_COUNT,
    TAG_CELLS,
    check_tag_ids,
    tag_centers,
    tag_corners,
)
from vsasfm.vision.tracker import FeatureLostError

__all__ = ["TAG36H11_COUNT", "TagLens", "TagLostError", "TagTracker", "refine_tag_corners",
           "tag_centers", "tag_corners", "tag_textures", "texels_per_cell_for"]

FloatArray = NDArray[np.float64]
U8Image = NDArray[np.uint8]

def tag_textures(ids: Sequence[int], size: float, spacing: float,
                 texels_per_cell: int = 32) -> list[tuple[U8Image, tuple[float, float, float,
                                                                         float]]]:
    """One ``(image, (x0, y0, x1, y1))`` per tag: the marker with its white quiet zone and
    the target-frame square it covers (image row 0 at ``y0``, column 0 at ``x0``)."""
    import cv2

    ids = check_tag_ids(ids)
    tpc = int(texels_per_cell)
    cell = float(size) / TAG_CELLS
    texel = cell / tpc
    quiet = min(2.0 * cell, 0.5 * float(spacing)) if len(ids) > 1 else 2.0 * cell
    qt = int(math.floor(quiet / texel + 1e-9))
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    side = TAG_CELLS * tpc
    out = []
    for (cx, cy), tid in zip(tag_centers(len(ids), size, spacing), ids, strict=True):
        img = np.full((side + 2 * qt, side + 2 * qt), 255, dtype=np.uint8)
        img[qt:qt + side, qt:qt + side] = cv2.aruco.generateImageMarker(d, tid, side,
                                                                        borderBits=1)
        half = 0.5 * float(size) + qt * texel
        out.append((img, (cx - half, cy - half, cx + half, cy + half)))
    return out


def texels_per_cell_for(cell_px: float) -> int:
    """Texture resolution for tags whose cells span ``cell_px`` pixels at the working
    distance: the largest power of 2 not above ``cell_px``, in ``[4, 64]``.

    Measured (rendered frames, line-fit corners): a texture much finer than the image
    (minified several times, e.g. 32 texels per 6 px cell) biases the rendered edges by
    up to ~0.3 px, one texel per pixel or a little coarser keeps them within ~0.05 px.
    """
    if not cell_px > 0.0:
        return 4
    return int(min(64, max(4, 2 ** math.floor(math.log2(cell_px)))))


# --------------------------------------------------------------------------- refinement
def _bilinear(img: U8Image, x: FloatArray, y: FloatArray) -> FloatArray:
    """Bilinear interpolation of ``img`` at ``(x, y)`` (pixel centres at integers)."""
    H, W = img.shape
    x = np.clip(x, 0.0, W - 1.000001)
    y = np.clip(y, 0.0, H - 1.000001)
    x0 = np.floor(x).astype(np.intp)
    y0 = np.floor(y).astype(np.intp)
    fx, fy = x - x0, y - y0
    i00 = img[y0, x0].astype(np.float64)  # gather first: never convert the whole image
    i01 = img[y0, x0 + 1].astype(np.float64)
    i10 = img[y0 + 1, x0].astype(np.float64)
    i11 = img[y0 + 1, x0 + 1].astype(np.float64)
    a = i00 + (i01 - i00) * fx
    b = i10 + (i11 - i10) * fx
    return a + (b - a) * fy


class TagLens:
    """A distorting lens for :func:`refine_tag_corners`: pinhole pixels <-> image pixels.

    ``intrinsics`` (``px, py, u0, v0``) and ``dc = (k1, k2, p1, p2, k3)`` (the Brown-Conrady
    model of :func:`vsasfm.core.kernels.distort_pt`, the one used by the renderer and the
    loop). The refinement works in the *pinhole* image (pixels of the undistorted camera),
    where a tag's sides are straight lines, and samples the distorted image through
    :meth:`to_image`."""

    def __init__(self, intrinsics: Any, dc: ArrayLike) -> None:
        self.px, self.py = float(intrinsics.px), float(intrinsics.py)
        self.u0, self.v0 = float(intrinsics.u0), float(intrinsics.v0)
        self.dc = np.ascontiguousarray(dc, dtype=np.float64).reshape(5)

    def to_image(self, uv: FloatArray) -> FloatArray:
        """Image (distorted) pixels of pinhole pixels ``uv`` (..., 2)."""
        from vsasfm.core import kernels as K

        flat = np.ascontiguousarray(uv, dtype=np.float64).reshape(-1, 2)
        x = np.empty_like(flat)
        x[:, 0] = (flat[:, 0] - self.u0) / self.px
        x[:, 1] = (flat[:, 1] - self.v0) / self.py
        xd = np.empty_like(x)
        K.distort_points_into(x, self.dc, xd)
        xd[:, 0] = xd[:, 0] * self.px + self.u0
        xd[:, 1] = xd[:, 1] * self.py + self.v0
        return xd.reshape(np.shape(uv))

    def to_pinhole(self, uv: FloatArray) -> FloatArray:
        """Pinhole pixels of image pixels ``uv`` (N, 2); ``ValueError`` outside the lens's
        valid region."""
        from vsasfm.core import kernels as K

        flat = np.ascontiguousarray(uv, dtype=np.float64).reshape(-1, 2)
        x = np.empty_like(flat)
        x[:, 0] = (flat[:, 0] - self.u0) / self.px
        x[:, 1] = (flat[:, 1] - self.v0) / self.py
        out = np.empty_like(x)
        if K.undistort_points_into(x, self.dc, out):
            raise ValueError("tag corner outside the lens's valid region")
        out[:, 0] = out[:, 0] * self.px + self.u0
        out[:, 1] = out[:, 1] * self.py + self.v0
        return out


def refine_tag_corners(image: U8Image, corners: ArrayLike, *, iterations: int = 2,
                       half_profile: float = 3.0, step: float = 0.25,
                       stations: int = 40, lens: TagLens | None = None) -> FloatArray:
    """Sub-pixel corners ``(4, 2)`` of one tag from rough ones (within ~1 px), by line fits.

    For each side (corner ``i`` to ``i + 1``, the black border on its inner side), profiles
    perpendicular to the side are sampled (bilinear, ``step`` px apart, ``+-half_profile``
    px, capped at 0.3 of a cell so no data cell is crossed) at ``stations`` points spread
    over the middle 70 % of the side. Along a profile the dark level ``I_b`` and the light
    level ``I_w`` are the medians over the side of its first and last samples, and the edge
    sits where the integral of the light coverage ``clip((I - I_b) / (I_w - I_b), 0, 1)``
    says: ``e = end - step * sum(coverage)`` (exact for an anti-aliased or symmetrically
    blurred step). A total-least-squares line is fitted to each side's edge points; corner
    ``i`` is the intersection of the lines of sides ``i - 1`` and ``i``. Repeated
    ``iterations`` times from the refined corners; the 4 sides are processed together.

    Behind a lens (``lens``, :class:`TagLens`) the sides are curves: the same is done in
    the pinhole image, where they are lines. The rough corners are undistorted, the
    stations and profiles laid out there, and each profile sample read from the image at
    its distorted position (:meth:`TagLens.to_image`; over a profile of a few pixels the
    lens is affine, so the coverage integral still gives the edge in the profile's own
    parameter); the edge points, the lines and their intersections are pinhole pixels,
    and the corners are distorted back at the end (image pixels, as the detector's).

    Raises ``ValueError`` for a tag too small (a side under 8 px), without contrast, or
    degenerate (parallel consecutive sides).
    """
    c = np.asarray(corners, dtype=np.float64).reshape(4, 2).copy()
    img = np.asarray(image)
    if lens is not None:
        c = lens.to_pinhole(c)
    centre = c.mean(axis=0)
    t_st = np.linspace(0.15, 0.85, int(stations))
    for _ in range(int(iterations)):
        a = c
        t_vec = np.roll(c, -1, axis=0) - a                       # (4, 2)
        L = np.hypot(t_vec[:, 0], t_vec[:, 1])
        if L.min() < 8.0:
            raise ValueError("tag too small to refine (side < 8 px)")
        t_vec = t_vec / L[:, None]
        n_vec = np.column_stack([-t_vec[:, 1], t_vec[:, 0]])
        inward = np.einsum("ij,ij->i", n_vec, centre - a) > 0.0
        n_vec[inward] *= -1.0                                     # outward: light outside
        hp = min(half_profile, 0.3 * float(L.min()) / TAG_CELLS)
        offs = np.arange(-hp, hp + 1e-9, step)                    # (P,)
        base = a[:, None, :] + (t_st[None, :, None] * L[:, None, None]) * t_vec[:, None, :]
        pts = base[:, :, None, :] + offs[None, None, :, None] * n_vec[:, None, None, :]
        if lens is not None:
            pts = lens.to_image(pts)                              # samples in the image
        prof = _bilinear(img, pts[..., 0].ravel(), pts[..., 1].ravel()).reshape(
            pts.shape[:3])                                        # (4, S, P)
        k = max(1, offs.size // 6)
        ib = np.median(prof[:, :, :k].reshape(4, -1), axis=1)
        iw = np.median(prof[:, :, -k:].reshape(4, -1), axis=1)
        if (iw - ib).min() < 10.0:
            raise ValueError(f"no contrast across a tag side ({(iw - ib).min():.0f} levels)")
        cov = np.clip((prof - ib[:, None, None]) / (iw - ib)[:, None, None], 0.0, 1.0)
        # the samples are the centres of step-wide bins: light from e to the profile's end
        e = (offs[-1] + 0.5 * step) - step * cov.sum(axis=2)      # (4, S)
        edge = base + e[:, :, None] * n_vec[:, None, :]           # (4, S, 2)
        m = edge.mean(axis=1)
        dev = edge - m[:, None, :]
        # direction of each side's total-least-squares line: principal axis of its points
        sxx = np.einsum("ij,ij->i", dev[..., 0], dev[..., 0])
        syy = np.einsum("ij,ij->i", dev[..., 1], dev[..., 1])
        sxy = np.einsum("ij,ij->i", dev[..., 0], dev[..., 1])
        ang = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)
        d = np.column_stack([np.cos(ang), np.sin(ang)])
        # corner i = line(i - 1) x line(i)
        p1, d1 = np.roll(m, 1, axis=0), np.roll(d, 1, axis=0)
        det = d1[:, 0] * (-d[:, 1]) - (-d[:, 0]) * d1[:, 1]
        if np.abs(det).min() < 1e-9:
            raise ValueError("tag sides are parallel: degenerate quadrilateral")
        r = m - p1
        s1 = (r[:, 0] * (-d[:, 1]) - (-d[:, 0]) * r[:, 1]) / det
        c = p1 + s1[:, None] * d1
    if lens is not None:
        c = lens.to_image(c)
    return c


class TagLostError(FeatureLostError):
    """A tag (all its 4 points) could not be measured; ``index`` is its first point."""

    def __init__(self, index: int, frame: int, reason: str, tag_id: int = -1) -> None:
        self.tag_id = int(tag_id)
        super().__init__(index, frame, reason)
        RuntimeError.__init__(self, f"tag {self.tag_id} (points {self.index}-{self.index + 3})"
                                    f" lost at frame {self.frame}: {self.reason}")

    def __reduce__(self):  # picklable across processes
        return (TagLostError, (self.index, self.frame, self.reason, self.tag_id))


class TagTracker:
    """Detects the tags ``ids`` each frame and returns their ``4 k`` refined corners.

    Parameters
    ----------
    ids : tag ids, in the target's order (tag ``j`` gives points ``4j .. 4j+3``).
    search_margin : pixels added around the predicted tags' bounding box, on top of
        ``margin_scale`` x the largest predicted tag side, for the crop searched first.
    crop : search the predicted region first (False: always the whole frame).
    refine : ``"lines"`` (:func:`refine_tag_corners`, default), ``"subpix"`` (OpenCV's
        ``CORNER_REFINE_SUBPIX``), ``"apriltag"`` (OpenCV's ``CORNER_REFINE_APRILTAG``,
        half-pixel convention undone) or ``"none"``: the choices measured by the benchmark.
    border_px : a tag with a corner closer than this to the image border is lost ("left
        the image"): its quiet zone is no longer seen.
    lens : the camera's distorting lens (:class:`TagLens`), for ``refine = "lines"``: the
        sides are fitted in the pinhole image (:func:`refine_tag_corners`); the corners
        returned are image (distorted) pixels either way.
    """

    REFINE = ("lines", "subpix", "apriltag", "none")

    def __init__(self, ids: Sequence[int], *, search_margin: float = 24.0,
                 margin_scale: float = 0.25, crop: bool = True, refine: str = "lines",
                 border_px: float = 2.0, lens: TagLens | None = None) -> None:
        import cv2

        self.lens = lens

        self.ids = check_tag_ids(ids)
        if refine not in self.REFINE:
            raise ValueError(f"refine must be one of {self.REFINE}, got {refine!r}")
        self.refine = refine
        self.search_margin = float(search_margin)
        self.margin_scale = float(margin_scale)
        self.crop = bool(crop)
        self.border_px = float(border_px)
        p = cv2.aruco.DetectorParameters()
        p.cornerRefinementMethod = {
            "subpix": cv2.aruco.CORNER_REFINE_SUBPIX,
            "apriltag": cv2.aruco.CORNER_REFINE_APRILTAG,
        }.get(refine, cv2.aruco.CORNER_REFINE_NONE)
        if refine == "subpix":
            p.cornerRefinementMinAccuracy = 0.001
            p.cornerRefinementMaxIterations = 100
        self._detector = cv2.aruco.ArucoDetector(
            cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11), p)
        self._index = {tid: j for j, tid in enumerate(self.ids)}
        self._uv: FloatArray | None = None
        self._vel = np.zeros((len(self.ids) * 4, 2))
        self.frame = -1
        self.shape: tuple[int, int] | None = None
        self.full_frame_searches = 0  # frames where the crop did not suffice (diagnostics)

    @property
    def n_points(self) -> int:
        return 4 * len(self.ids)

    @property
    def initialized(self) -> bool:
        return self._uv is not None

    @property
    def uv(self) -> FloatArray:
        if self._uv is None:
            raise RuntimeError("tracker not initialized")
        return self._uv.copy()

    def reset(self) -> None:
        self._uv = None
        self._vel[:] = 0.0
        self.frame = -1
        self.shape = None

    # ------------------------------------------------------------------ detection
    def detect(self, image: ArrayLike, roi: tuple[int, int, int, int] | None = None
               ) -> dict[int, FloatArray]:
        """``{id: (4, 2) corners}`` of the tags of our list found in ``image`` (or in the
        ``roi = (x0, y0, x1, y1)`` crop), refined, in full-image pixels."""
        from vsasfm.vision.tracker import _as_gray

        img = _as_gray(image)
        x0 = y0 = 0
        sub = img
        if roi is not None:
            x0, y0, x1, y1 = roi
            sub = img[y0:y1, x0:x1]
        corners, ids, _ = self._detector.detectMarkers(sub)
        found: dict[int, FloatArray] = {}
        if ids is None or len(corners) == 0:
            return found
        for c, tid in zip(corners, np.asarray(ids).ravel(), strict=True):
            t = int(tid)
            if t not in self._index or t in found:
                continue
            uv = np.asarray(c, dtype=np.float64).reshape(4, 2) + (x0, y0)
            if self.refine == "apriltag":
                uv = uv - 0.5  # its corners use the pixel-centre-at-(i + 0.5) convention
            elif self.refine == "lines":
                try:
                    uv = refine_tag_corners(img, uv, lens=self.lens)
                except ValueError:
                    continue  # too small / no contrast: as if not detected
            found[t] = uv
        return found

    def _collect(self, found: dict[int, FloatArray], frame: int) -> FloatArray:
        H, W = self.shape if self.shape is not None else (0, 0)
        out = np.empty((self.n_points, 2))
        for j, tid in enumerate(self.ids):
            uv = found.get(tid)
            if uv is None:
                raise TagLostError(4 * j, frame, "not detected", tid)
            b = self.border_px
            if (uv[:, 0].min() < b or uv[:, 1].min() < b or uv[:, 0].max() > W - 1 - b
                    or uv[:, 1].max() > H - 1 - b):
                raise TagLostError(4 * j, frame, "left the image", tid)
            out[4 * j:4 * j + 4] = uv
        return out

    def initialize(self, image: ArrayLike) -> FloatArray:
        """Detect every tag on the whole frame; ``(4 k, 2)`` corners in the target's order.

        Raises :class:`TagLostError` when a tag of the list is not found (the ids tell
        which corner is which: no expected positions are needed)."""
        from vsasfm.vision.tracker import _as_gray

        img = _as_gray(image)
        self.shape = img.shape
        uv = self._collect(self.detect(img), 0)
        self._uv = uv
        self._vel[:] = 0.0
        self.frame = 0
        return uv.copy()

    def track(self, image: ArrayLike) -> FloatArray:
        """Detect the tags in the next frame, the predicted region first; ``(4 k, 2)``."""
        from vsasfm.vision.tracker import _as_gray

        if self._uv is None:
            raise RuntimeError("TagTracker.track called before initialize")
        img = _as_gray(image)
        if img.shape != self.shape:
            raise ValueError(f"image shape {img.shape} differs from the initialization "
                             f"image {self.shape}")
        frame = self.frame + 1
        found: dict[int, FloatArray] = {}
        if self.crop:
            found = self.detect(img, self._predicted_roi())
        if len(found) < len(self.ids):
            self.full_frame_searches += 1
            found = self.detect(img)
        uv = self._collect(found, frame)
        self._vel = uv - self._uv
        self._uv = uv
        self.frame = frame
        return uv.copy()

    def _predicted_roi(self) -> tuple[int, int, int, int]:
        assert self._uv is not None and self.shape is not None
        H, W = self.shape
        pred = self._uv + self._vel
        sides = np.linalg.norm(pred - np.roll(pred.reshape(-1, 4, 2), -1, axis=1).reshape(-1, 2),
                               axis=1)
        m = self.search_margin + self.margin_scale * float(sides.max())
        x0 = max(int(math.floor(pred[:, 0].min() - m)), 0)
        y0 = max(int(math.floor(pred[:, 1].min() - m)), 0)
        x1 = min(int(math.ceil(pred[:, 0].max() + m)) + 1, W)
        y1 = min(int(math.ceil(pred[:, 1].max() + m)) + 1, H)
        return x0, y0, x1, y1

    def stats(self) -> dict[str, Any]:
        return {"full_frame_searches": self.full_frame_searches}
