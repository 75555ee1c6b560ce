"""Dark-dot detection and frame-to-frame tracking with sub-pixel centroids (ViSP vpDot2-like).

Pipeline
--------
*Detection* (:meth:`DotTracker.detect`, used by :meth:`DotTracker.initialize`): a global Otsu
threshold selects dark pixels, 8-connected components are labelled, and a component is a dot
when its pixel area is in ``[min_area, max_area]``, it does not touch the image border and
its circularity ``4 pi A / P^2`` (``P`` the perimeter of its outer contour) is at least
``min_circularity`` -- a disk seen obliquely is an ellipse (axis ratio 0.5 -> 0.84), two
merged disks score ~0.5.

*Sub-pixel centroid* (:func:`refine_centroid`): the centroid is the first-order image moment
of a coverage weight, not of the binary mask. Around the blob, pixels of the eroded mask
("core") have weight 1, background pixels weight 0, and the pixels of the edge band (``+-
edge_band`` px around the thresholded contour) the fraction ``(I_bg - I) / (I_bg - I_dot)``
clipped to ``[0, 1]``, where ``I_dot`` / ``I_bg`` are the median gray levels of the core and
of a ring of background around the band. With an anti-aliased (or optically blurred) image
that fraction is the pixel's area coverage, so the centroid is that of the continuous dot
region; the binary centroid instead snaps every edge pixel to 0 or 1. Measured in
``tests/test_vision.py`` on 16x16-supersampled synthetic disks of radius 6-24 px, no noise:
weighted max error 0.002-0.004 px, binary 0.05-0.12 px; with Gaussian noise of sigma 2 / 5 /
10 gray levels (contrast 170, blur 0.7 px, r = 12 px) the weighted rms error is 0.005 / 0.010
/ 0.019 px.

*Tracking* (:meth:`DotTracker.track`): each dot is searched in a window centred on its
predicted position (previous position + previous displacement; constant velocity), of half
size ``window_scale * (blob half size) + search_margin``, thresholded at the mid-gray level
``(I_dot + I_bg) / 2`` learnt at the previous frame (adapts to illumination, as vpDot2's gray
level interval does). The component nearest the prediction is kept; it must have an area
within a factor ``max_area_ratio`` of the previous one, the circularity bound, and must not
touch the image border. Otherwise :class:`FeatureLostError` says which dot, at which frame,
and why (not found / left the image / merged / shape / contrast). Two dots whose windows
select the same blob are reported as merged.

*The region of interest first* (``roi_first``, default on): before that window, the dot is
looked for in a small region around its predicted blob (the previous blob's half size plus
``4 + half size / 4`` px all around, 4-5x fewer pixels). When the edge of that region is
all background, every blob of the search window lies either wholly inside the region or
wholly outside it, so a plausible blob inside it is measured exactly as the search window
would measure it (same pixels, same mask, same centroid, same checks); the window is
searched only when the region does not settle it (a blob crossing its edge, none of
plausible area inside it: fast motion, a merge, an occlusion, the first frames), and every
diagnosis then comes from the window. The one case where the window could keep another
blob: a dark blob of plausible area lying wholly outside the region whose centroid falls
nearer the prediction than the dot's (a ring around the dot); the region keeps the dot.
On frames rendered along the default scenario's servo every dot was measured in its region
with the same centroids to the last bit (``tests/test_tracker_fast.py`` checks it on
rendered frames, a jump the region cannot follow included); ``benchmarks/bench_tracker.py``
gives the time against the window search.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import cast

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["Blob", "DotTracker", "FeatureLostError", "refine_centroid"]

FloatArray = NDArray[np.float64]
U8Image = NDArray[np.uint8]

_K3 = np.ones((3, 3), dtype=np.uint8)


class FeatureLostError(RuntimeError):
    """A tracked dot could not be measured.

    Attributes
    ----------
    index : int
        Index of the dot (its target point) in ``0 .. n_dots-1``.
    frame : int
        Index of the frame (``0`` = the initialization image, then ``1, 2, ...``).
    reason : str
        Human-readable cause: ``"not found in search window"``, ``"left the image"``,
        ``"merged with dot j"``, ``"shape"``, ``"area"``, ``"contrast"``.
    """

    def __init__(self, index: int, frame: int, reason: str) -> None:
        self.index = int(index)
        self.frame = int(frame)
        self.reason = str(reason)
        super().__init__(f"dot {self.index} lost at frame {self.frame}: {self.reason}")

    def __reduce__(self):  # picklable across processes
        return (FeatureLostError, (self.index, self.frame, self.reason))


@dataclass
class Blob:
    """One measured dot."""

    uv: FloatArray                      # sub-pixel centroid (u, v)
    area: float                         # pixel count of the thresholded blob
    bbox: tuple[int, int, int, int]     # x, y, w, h of the thresholded blob (image coords)
    circularity: float                  # 4 pi A / P^2
    gray_dot: float                     # median gray level inside the dot
    gray_bg: float                      # median gray level of the surrounding background


def _as_gray(image: ArrayLike) -> U8Image:
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] in (3, 4):
        img = cv2.cvtColor(np.ascontiguousarray(img[..., :3]), cv2.COLOR_RGB2GRAY)
    if img.ndim != 2:
        raise ValueError(f"image must be (H, W) grayscale or (H, W, 3) RGB, got {img.shape}")
    if img.dtype != np.uint8:
        if np.issubdtype(img.dtype, np.floating) and img.size and float(np.nanmax(img)) <= 1.0:
            img = img * 255.0
        img = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    return np.ascontiguousarray(img)


def _circularity(mask: U8Image, area: float) -> float:
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return 0.0
    c = max(contours, key=len)
    if len(c) < 3:
        return 1.0  # 1-2 pixel blob: no meaningful perimeter (filtered by min_area anyway)
    # Perimeter through the pixel centres underestimates the blob boundary by ~ half a pixel
    # all around; the area is the pixel count. Using the contour area instead keeps both
    # measured on the same polygon, which is what the 4 pi A / P^2 bound is meant for.
    poly_area = cv2.contourArea(c)
    per = cv2.arcLength(c, True)
    if per <= 0.0:
        return 0.0
    return float(min(1.0, 4.0 * math.pi * max(poly_area, 0.5 * area) / (per * per)))


_SQUARES: dict[int, U8Image] = {}


def _square(k: int) -> U8Image:
    sq = _SQUARES.get(k)
    if sq is None:
        sq = _SQUARES[k] = np.ones((k, k), dtype=np.uint8)
    return sq


def _median_u8(img: U8Image, mask: U8Image) -> float | None:
    """``np.median(img[mask != 0])`` (the mean of the two middle values for an even count)
    from the masked histogram; ``None`` for an empty mask."""
    cum = cv2.calcHist([img], [0], mask, [256], [0, 256]).ravel().cumsum()  # exact counts
    n = int(cum[-1])
    if n == 0:
        return None
    # the values of sorted indices (n - 1) // 2 and n // 2
    lo, hi = np.searchsorted(cum, ((n - 1) // 2 + 1, n // 2 + 1))
    return 0.5 * (int(lo) + int(hi))


def refine_centroid(image: U8Image, mask: U8Image, x0: int, y0: int, *, edge_band: int = 2,
                    weighted: bool = True) -> tuple[FloatArray, float, float]:
    """Sub-pixel centroid of a dark blob.

    Parameters
    ----------
    image : (H, W) uint8
        Full image.
    mask : (h, w) uint8
        Blob mask (non-zero = blob) of the window whose top-left pixel is ``(x0, y0)``.
    edge_band : int
        Half width (px) of the band around the thresholded edge where the coverage weight is
        read from the intensity (>= the blur radius of the image).
    weighted : bool
        Coverage-weighted centroid (True) or binary-mask centroid (False).

    Returns
    -------
    uv : (2,) centroid in image pixels; gray_dot, gray_bg : median gray levels.
    """
    H, W = image.shape
    h, w = mask.shape
    pad = edge_band + 3
    # window with padding, clipped to the image
    ax0, ay0 = max(x0 - pad, 0), max(y0 - pad, 0)
    ax1, ay1 = min(x0 + w + pad, W), min(y0 + h + pad, H)
    m = np.zeros((ay1 - ay0, ax1 - ax0), dtype=np.uint8)
    np.not_equal(mask, 0, out=m[y0 - ay0:y0 - ay0 + h, x0 - ax0:x0 - ax0 + w].view(np.bool_))
    roi = image[ay0:ay1, ax0:ax1]
    # a 3x3 square applied k times is one (2k+1) square (OpenCV does the same internally)
    kb = _square(2 * edge_band + 1)
    support = cv2.dilate(m, kb)
    core = cast(U8Image, cv2.erode(m, kb))
    bgmask = cast(U8Image, cv2.threshold(cv2.dilate(m, _square(2 * edge_band + 3)), 0, 1,
                                         cv2.THRESH_BINARY_INV)[1])  # 1 off the dilated blob
    gd = _median_u8(roi, core)
    gray_dot = gd if gd is not None else float(cv2.minMaxLoc(roi, m)[0])
    gb = _median_u8(roi, bgmask)
    gray_bg = gb if gb is not None else float(roi.max())
    xs = np.arange(ax0, ax1, dtype=np.float64)
    ys = np.arange(ay0, ay1, dtype=np.float64)
    if weighted and gray_bg - gray_dot > 1.0:
        wgt = (np.float32(gray_bg) - roi.astype(np.float32)) * np.float32(
            1.0 / (gray_bg - gray_dot))
        np.maximum(wgt, np.float32(0.0), out=wgt)  # clipped to [0, 1] ...
        np.minimum(wgt, np.float32(1.0), out=wgt)
        np.multiply(wgt, support, out=wgt)  # ... 0 off the support (0/1), 1 on the core
        np.maximum(wgt, core, out=wgt)
    else:
        wgt = m.astype(np.float32)
    s = float(wgt.sum(dtype=np.float64))
    if s <= 0.0:
        return np.array([np.nan, np.nan]), gray_dot, gray_bg
    u = float(wgt.sum(axis=0, dtype=np.float64) @ xs) / s
    v = float(wgt.sum(axis=1, dtype=np.float64) @ ys) / s
    return np.array([u, v]), gray_dot, gray_bg


@dataclass
class _DotState:
    uv: FloatArray
    vel: FloatArray
    area: float
    half_size: float
    gray_dot: float
    gray_bg: float


class DotTracker:
    """Detects ``n_dots`` dark dots, identifies them, then tracks them frame to frame.

    Parameters
    ----------
    n_dots : int
        Number of dots (4 for [P]'s target).
    min_area, max_area : float
        Pixel-area bounds of a dot at detection (``max_area`` default: 5 % of the image).
    min_circularity : float
        Lower bound on ``4 pi A / P^2`` (1 for a disk).
    search_margin : float
        Pixels added to the search half window on top of ``window_scale`` x the blob half size
        (the largest image motion expected between two frames, beyond the prediction).
    window_scale : float
        Search half window in units of the blob half size.
    max_area_ratio : float
        Largest frame-to-frame change factor of a dot's area.
    edge_band : int
        See :func:`refine_centroid`.
    weighted : bool
        Coverage-weighted (default) or binary centroids.
    predict : bool
        Constant-velocity prediction of the search-window centre.
    min_contrast : float
        Smallest ``I_bg - I_dot`` (gray levels) for a dot to count as seen.
    roi_first : bool
        Look for each dot in a small region around its predicted blob before the search
        window (the module docstring: the same measurement, faster); False searches the
        window every frame.
    """

    def __init__(self, n_dots: int = 4, *, min_area: float = 12.0,
                 max_area: float | None = None, min_circularity: float = 0.6,
                 search_margin: float = 20.0, window_scale: float = 1.5,
                 max_area_ratio: float = 1.8, edge_band: int = 2, weighted: bool = True,
                 predict: bool = True, min_contrast: float = 15.0,
                 roi_first: bool = True) -> None:
        if int(n_dots) < 1:
            raise ValueError(f"n_dots must be >= 1, got {n_dots}")
        if min_area <= 0:
            raise ValueError(f"min_area must be positive, got {min_area}")
        if max_area is not None and max_area <= min_area:
            raise ValueError("max_area must exceed min_area")
        if not 0.0 <= min_circularity <= 1.0:
            raise ValueError(f"min_circularity must be in [0, 1], got {min_circularity}")
        if search_margin < 0 or window_scale <= 0:
            raise ValueError("search_margin must be >= 0 and window_scale > 0")
        if max_area_ratio <= 1.0:
            raise ValueError(f"max_area_ratio must be > 1, got {max_area_ratio}")
        if int(edge_band) < 1:
            raise ValueError(f"edge_band must be >= 1, got {edge_band}")
        self.n_dots = int(n_dots)
        self.min_area = float(min_area)
        self.max_area = None if max_area is None else float(max_area)
        self.min_circularity = float(min_circularity)
        self.search_margin = float(search_margin)
        self.window_scale = float(window_scale)
        self.max_area_ratio = float(max_area_ratio)
        self.edge_band = int(edge_band)
        self.weighted = bool(weighted)
        self.predict = bool(predict)
        self.min_contrast = float(min_contrast)
        self.roi_first = bool(roi_first)
        #: frames where a dot was measured in its region / needed the search window
        self.roi_hits = 0
        self.window_searches = 0
        self._states: list[_DotState] | None = None
        self.frame = -1
        self.shape: tuple[int, int] | None = None

    # ------------------------------------------------------------------ state
    @property
    def initialized(self) -> bool:
        return self._states is not None

    @property
    def uv(self) -> FloatArray:
        """Last measured centroids ``(n_dots, 2)``."""
        if self._states is None:
            raise RuntimeError("tracker not initialized")
        return np.array([s.uv for s in self._states])

    @property
    def areas(self) -> FloatArray:
        if self._states is None:
            raise RuntimeError("tracker not initialized")
        return np.array([s.area for s in self._states])

    def reset(self) -> None:
        self._states = None
        self.frame = -1
        self.shape = None

    # ------------------------------------------------------------------ detection
    def detect(self, image: ArrayLike) -> list[Blob]:
        """All dot-like dark blobs of ``image`` (area, border and circularity filters)."""
        img = _as_gray(image)
        H, W = img.shape
        max_area = self.max_area if self.max_area is not None else 0.05 * H * W
        _, bw = cv2.threshold(img, 0, 255, cv2.THRESH_BINARY_INV | cv2.THRESH_OTSU)
        n, labels, stats, _ = cv2.connectedComponentsWithStats(bw, connectivity=8)
        blobs: list[Blob] = []
        for k in range(1, n):
            x, y, w, h, area = (int(a) for a in stats[k])
            if area < self.min_area or area > max_area:
                continue
            if x == 0 or y == 0 or x + w == W or y + h == H:
                continue
            mask = (labels[y:y + h, x:x + w] == k).astype(np.uint8)
            circ = _circularity(mask, area)
            if circ < self.min_circularity:
                continue
            uv, gd, gb = refine_centroid(img, mask, x, y, edge_band=self.edge_band,
                                         weighted=self.weighted)
            if gb - gd < self.min_contrast or not np.all(np.isfinite(uv)):
                continue
            blobs.append(Blob(uv=uv, area=float(area), bbox=(x, y, w, h), circularity=circ,
                              gray_dot=gd, gray_bg=gb))
        return blobs

    # ------------------------------------------------------------------ identification
    def initialize(self, image: ArrayLike, expected_uv: ArrayLike) -> FloatArray:
        """Detect the dots in ``image`` and match each to its target point.

        Parameters
        ----------
        image : (H, W) uint8 (or RGB)
        expected_uv : (n_dots, 2)
            Approximate pixel positions of the target points, in the target's order (e.g.
            the projection through a rough initial pose). The matching is invariant to a
            translation and, through an iterated similarity fit, to moderate rotation and
            scale errors of this guess (rotation about the optical axis up to ~40 deg for
            the square), and it checks that the matched polygon keeps the orientation of
            the expected one (a mirrored match is rejected).

        Returns
        -------
        (n_dots, 2) centroids, row ``i`` being target point ``i``.

        Raises
        ------
        ValueError
            If the number of detected dots differs from ``n_dots``, or the matching is
            inconsistent (mirrored).
        """
        from scipy.optimize import linear_sum_assignment

        img = _as_gray(image)
        exp = np.asarray(expected_uv, dtype=np.float64)
        if exp.shape != (self.n_dots, 2) or not np.all(np.isfinite(exp)):
            raise ValueError(f"expected_uv must be a finite ({self.n_dots}, 2) array, "
                             f"got shape {exp.shape}")
        blobs = self.detect(img)
        if len(blobs) != self.n_dots:
            desc = ", ".join(f"({b.uv[0]:.1f}, {b.uv[1]:.1f}) area {b.area:.0f}"
                             for b in blobs[:10])
            raise ValueError(
                f"expected {self.n_dots} dots at initialization, detected {len(blobs)}"
                + (f": {desc}" if desc else "")
                + ". Check that every dot is fully inside the image, not merged with another "
                "dot, and contrasted (or adjust min_area / max_area / min_circularity).")
        det = np.array([b.uv for b in blobs])
        perm = self._match(exp, det, linear_sum_assignment)
        if self.n_dots >= 3:
            a_exp, a_det = _signed_area(exp), _signed_area(det[perm])
            if abs(a_exp) > 1e-6 and a_exp * a_det < 0:
                raise ValueError("dot identification failed: the detected dots form a "
                                 "mirrored polygon w.r.t. expected_uv (target seen from "
                                 "behind, or expected_uv in the wrong order)")
        self.shape = img.shape
        self._states = []
        for j in perm:
            b = blobs[j]
            self._states.append(_DotState(uv=b.uv.copy(), vel=np.zeros(2), area=b.area,
                                          half_size=0.5 * max(b.bbox[2], b.bbox[3]),
                                          gray_dot=b.gray_dot, gray_bg=b.gray_bg))
        self.frame = 0
        return self.uv

    @staticmethod
    def _match(exp: FloatArray, det: FloatArray, lsa) -> NDArray[np.intp]:
        """perm such that det[perm[i]] is target point i (Hungarian + similarity ICP)."""
        n = exp.shape[0]
        if n == 1:
            return np.array([0])
        ce, cd = exp.mean(axis=0), det.mean(axis=0)
        guess = exp - ce + cd  # translation removed
        perm = None
        for _ in range(5):
            cost = np.linalg.norm(guess[:, None, :] - det[None, :, :], axis=2)
            _, cols = lsa(cost)
            if perm is not None and np.array_equal(cols, perm):
                break
            perm = cols
            # least-squares similarity exp -> det[perm] (Umeyama, no reflection)
            a, b = exp - ce, det[perm] - det[perm].mean(axis=0)
            za = a[:, 0] + 1j * a[:, 1]
            zb = b[:, 0] + 1j * b[:, 1]
            den = float(np.vdot(za, za).real)
            if den <= 0.0:
                break
            s = np.vdot(za, zb) / den  # complex scale*rotation
            zg = s * za
            guess = np.column_stack([zg.real, zg.imag]) + det[perm].mean(axis=0)
        assert perm is not None
        return perm

    # ------------------------------------------------------------------ tracking
    def track(self, image: ArrayLike) -> FloatArray:
        """Measure the dots in the next frame; ``(n_dots, 2)`` centroids.

        Raises
        ------
        FeatureLostError
            When a dot cannot be measured (the tracker state is left at the previous frame,
            so the caller may re-initialize).
        RuntimeError
            If :meth:`initialize` was not called.
        """
        if self._states is None:
            raise RuntimeError("DotTracker.track called before initialize")
        img = _as_gray(image)
        if img.shape != self.shape:
            raise ValueError(f"image shape {img.shape} differs from the initialization "
                             f"image {self.shape}")
        frame = self.frame + 1
        H, W = img.shape
        new: list[_DotState] = []
        keys: list[tuple[int, int, int, int]] = []
        for i, st in enumerate(self._states):
            pred = st.uv + st.vel if self.predict else st.uv
            hw = self.window_scale * st.half_size + self.search_margin
            r = st.half_size
            if (pred[0] < -r or pred[1] < -r or pred[0] > W - 1 + r or pred[1] > H - 1 + r):
                raise FeatureLostError(i, frame, "left the image (predicted outside)")
            blob = self._search(img, i, frame, st, pred, hw)
            w, h = blob.bbox[2], blob.bbox[3]
            uv = blob.uv
            new.append(_DotState(uv=uv, vel=uv - st.uv, area=blob.area,
                                 half_size=0.5 * max(w, h), gray_dot=blob.gray_dot,
                                 gray_bg=blob.gray_bg))
            keys.append(blob.bbox)
        # two windows selecting the same (merged) blob
        for i in range(len(new)):
            for j in range(i):
                if keys[i] == keys[j] or np.hypot(*(new[i].uv - new[j].uv)) < 0.5 * (
                        new[i].half_size + new[j].half_size):
                    raise FeatureLostError(i, frame, f"merged with dot {j}")
        self._states = new
        self.frame = frame
        return self.uv

    def _search(self, img: U8Image, i: int, frame: int, st: _DotState, pred: FloatArray,
                hw: float) -> Blob:
        thr = 0.5 * (st.gray_dot + st.gray_bg)
        if self.roi_first:
            blob = self._search_roi(img, i, frame, st, pred, hw, thr)
            if blob is not None:
                self.roi_hits += 1
                return blob
        self.window_searches += 1
        return self._search_window(img, i, frame, st, pred, hw, thr)

    def _window(self, pred: FloatArray, hw: float, W: int, H: int
                ) -> tuple[int, int, int, int]:
        x0 = max(int(math.floor(pred[0] - hw)), 0)
        y0 = max(int(math.floor(pred[1] - hw)), 0)
        x1 = min(int(math.ceil(pred[0] + hw)) + 1, W)
        y1 = min(int(math.ceil(pred[1] + hw)) + 1, H)
        return x0, y0, x1, y1

    def _search_roi(self, img: U8Image, i: int, frame: int, st: _DotState, pred: FloatArray,
                    hw: float, thr: float) -> Blob | None:
        """The dot in the small region around its predicted blob, or ``None`` when that
        region does not settle it (see the module docstring); inside the search window."""
        H, W = img.shape
        x0, y0, x1, y1 = self._window(pred, hw, W, H)
        hr = st.half_size + 4.0 + 0.25 * st.half_size
        rx0 = max(int(math.floor(pred[0] - hr)), x0)
        ry0 = max(int(math.floor(pred[1] - hr)), y0)
        rx1 = min(int(math.ceil(pred[0] + hr)) + 1, x1)
        ry1 = min(int(math.ceil(pred[1] + hr)) + 1, y1)
        t = math.ceil(thr) - 1  # integer pixels: p < thr <=> p <= ceil(thr) - 1
        if rx1 - rx0 < 3 or ry1 - ry0 < 3 or not 0 <= t < 255:
            return None
        _, bw = cv2.threshold(img[ry0:ry1, rx0:rx1], t, 1, cv2.THRESH_BINARY_INV)
        cnz = cv2.countNonZero
        if cnz(bw[:1]) or cnz(bw[-1:]) or cnz(bw[:, :1]) or cnz(bw[:, -1:]):
            return None  # a blob crosses the region's edge
        lo, hi = st.area / self.max_area_ratio, st.area * self.max_area_ratio
        # 16-bit labels (faster) hold the at most size / 4 blobs of a smaller region
        lt = cv2.CV_16U if bw.size < 4 * 65535 else cv2.CV_32S
        n, _ = cv2.connectedComponents(bw, connectivity=8, ltype=lt)
        if n == 2:  # one blob (the usual case): its pixels are the foreground
            area = cv2.countNonZero(bw)
            if not (lo <= area <= hi and area >= min(self.min_area, lo)):
                return None
            bx, by, bwid, bhei = cv2.boundingRect(bw)
            return self._measure(img, i, frame, st, cast(U8Image, bw[by:by + bhei, bx:bx + bwid]),
                                 (bx + rx0, by + ry0, bwid, bhei), area)
        if n < 2:
            return None
        n, labels, stats, cents = cv2.connectedComponentsWithStats(bw, connectivity=8)
        areas = stats[1:, cv2.CC_STAT_AREA].astype(np.float64)
        big = areas >= min(self.min_area, lo)
        plausible = big & (areas <= hi) & (areas >= lo)
        if not np.any(plausible):
            return None
        d = np.hypot(cents[1:, 0] + rx0 - pred[0], cents[1:, 1] + ry0 - pred[1])
        d[~plausible] = np.inf
        k = int(np.argmin(d)) + 1
        return self._measure_label(img, i, frame, st, labels, stats, k, rx0, ry0)

    def _search_window(self, img: U8Image, i: int, frame: int, st: _DotState,
                       pred: FloatArray, hw: float, thr: float) -> Blob:
        H, W = img.shape
        for attempt in range(2):
            x0, y0, x1, y1 = self._window(pred, hw, W, H)
            if x1 - x0 < 2 or y1 - y0 < 2:
                raise FeatureLostError(i, frame, "left the image (window outside)")
            win = img[y0:y1, x0:x1]
            bw = (win < thr).astype(np.uint8)
            n, labels, stats, cents = cv2.connectedComponentsWithStats(bw, connectivity=8)
            if n <= 1:
                raise FeatureLostError(i, frame, "not found in search window")
            areas = stats[1:, cv2.CC_STAT_AREA].astype(np.float64)
            big = areas >= min(self.min_area, st.area / self.max_area_ratio)
            if not np.any(big):
                raise FeatureLostError(i, frame, "not found in search window")
            d = np.hypot(cents[1:, 0] + x0 - pred[0], cents[1:, 1] + y0 - pred[1])
            # nearest blob of plausible area; if there is none, the nearest one (diagnosed
            # below as merged / shrinking)
            plausible = big & (areas <= st.area * self.max_area_ratio) & (
                areas >= st.area / self.max_area_ratio)
            d[~(plausible if np.any(plausible) else big)] = np.inf
            k = int(np.argmin(d)) + 1
            bx, by, bwid, bhei, area = (int(a) for a in stats[k])
            touches_win = ((bx == 0 and x0 > 0) or (by == 0 and y0 > 0)
                           or (bx + bwid == x1 - x0 and x1 < W)
                           or (by + bhei == y1 - y0 and y1 < H))
            if touches_win and attempt == 0:
                hw = 2.0 * hw + max(bwid, bhei)  # blob larger than the window: enlarge once
                continue
            break
        if touches_win:
            raise FeatureLostError(i, frame, "merged (blob larger than the search window)")
        return self._measure_label(img, i, frame, st, labels, stats, k, x0, y0)

    def _measure_label(self, img: U8Image, i: int, frame: int, st: _DotState,
                       labels: NDArray, stats: NDArray, k: int, x0: int, y0: int) -> Blob:
        """:meth:`_measure` of component ``k`` of a window whose top-left pixel is
        ``(x0, y0)``."""
        bx, by, bwid, bhei, area = (int(a) for a in stats[k])
        mask = (labels[by:by + bhei, bx:bx + bwid] == k).view(np.uint8)
        return self._measure(img, i, frame, st, mask, (bx + x0, by + y0, bwid, bhei), area)

    def _measure(self, img: U8Image, i: int, frame: int, st: _DotState, mask: U8Image,
                 bbox: tuple[int, int, int, int], area: int) -> Blob:
        """The checks and the sub-pixel centroid of a blob: its ``mask`` (0/1) on its
        bounding box ``bbox`` (image pixels), of ``area`` pixels."""
        H, W = img.shape
        ax, ay, bwid, bhei = bbox
        ratio = area / st.area
        touches_img = ax == 0 or ay == 0 or ax + bwid == W or ay + bhei == H
        if touches_img:
            raise FeatureLostError(i, frame, "left the image (touches the border)")
        if ratio > self.max_area_ratio:
            raise FeatureLostError(i, frame, f"merged or occluded (area x{ratio:.2f})")
        if ratio < 1.0 / self.max_area_ratio:
            raise FeatureLostError(i, frame, f"area (x{ratio:.2f}: occluded or vanishing)")
        circ = _circularity(mask, area)
        if circ < self.min_circularity:
            raise FeatureLostError(i, frame, f"shape (circularity {circ:.2f}: merged or "
                                             "occluded)")
        uv, gd, gb = refine_centroid(img, mask, ax, ay, edge_band=self.edge_band,
                                     weighted=self.weighted)
        if (gb - gd < self.min_contrast or not math.isfinite(uv[0])
                or not math.isfinite(uv[1])):
            raise FeatureLostError(i, frame, f"contrast ({gb - gd:.0f} gray levels)")
        return Blob(uv=uv, area=float(area), bbox=(ax, ay, bwid, bhei), circularity=circ,
                    gray_dot=gd, gray_bg=gb)


def _signed_area(p: FloatArray) -> float:
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
