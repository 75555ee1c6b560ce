"""The dot tracker's region-first search gives the window search's measurements exactly.

:class:`DotTracker` looks for each dot in a small region around its predicted blob before
its search window (``roi_first``); where that region settles it, the measurement must be
the window's to the last bit, and where it does not, the window decides (its diagnoses
included). Checked on frames rendered by MuJoCo (noise and blur, a servo-like path with a
sudden jump that the region cannot follow) against ``roi_first=False``; and
:func:`refine_centroid` against its plain NumPy form (masks by repeated 3x3 morphology,
``np.median``), kept here as the oracle.
"""

from __future__ import annotations

import importlib.util
import math

import cv2
import numpy as np
import pytest

from vsasfm.vision.tracker import DotTracker, FeatureLostError, refine_centroid


def _rot(axis: str, a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    if axis == "x":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _pose(k: int) -> np.ndarray:
    """Camera pose (wMc) of frame ``k``: closing in and turning; a jump at frame 12."""
    s = k / 60.0
    R = _rot("y", 0.25 * math.sin(3 * s)) @ _rot("x", 0.2 * math.sin(2 * s))
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = -R[:, 2] * (0.6 - 0.2 * s) + [0.03 * s + (0.012 if k >= 12 else 0.0), -0.02 * s, 0.0]
    return T


@pytest.fixture(scope="module")
def frames():
    if importlib.util.find_spec("mujoco") is None:
        pytest.skip("mujoco is not installed (pip install 'vsasfm[vision]')")
    from vsasfm.vision import render

    try:
        r = render.TargetRenderer(noise_std=3.0, blur_sigma=0.8,
                                  rng=np.random.default_rng(7))
    except render.RenderBackendError as exc:  # pragma: no cover - depends on machine
        pytest.skip(f"no offscreen OpenGL backend on this machine: {exc}")
    try:
        imgs = [r.render(_pose(k)) for k in range(31)]
        exp = r.project_centers(_pose(0))
    finally:
        r.close()
    return imgs, exp


def _track(imgs, exp, **kw):
    t = DotTracker(**kw)
    out = [t.initialize(imgs[0], exp)]
    for im in imgs[1:]:
        out.append(t.track(im))
    return t, np.array(out)


def test_region_first_gives_the_window_search_centroids(frames):
    imgs, exp = frames
    fast, uv_fast = _track(imgs, exp)
    full, uv_full = _track(imgs, exp, roi_first=False)
    assert np.array_equal(uv_fast, uv_full)  # bit for bit
    assert np.array_equal(fast.areas, full.areas)
    for a, b in zip(fast._states, full._states, strict=True):  # the next frame starts here
        assert np.array_equal(a.uv, b.uv) and np.array_equal(a.vel, b.vel)
        assert (a.area, a.half_size, a.gray_dot, a.gray_bg) == (
            b.area, b.half_size, b.gray_dot, b.gray_bg)
    # most dot-frames settled in the region; the jump sent some to the window
    assert fast.roi_hits > 0.8 * 30 * 4
    assert fast.window_searches > 0
    assert full.roi_hits == 0


def test_region_first_keeps_the_window_diagnoses(frames):
    imgs, exp = frames
    lost = imgs[5].copy()
    lost[:, 320:] = 200  # two dots gone
    errs = []
    for roi_first in (True, False):
        t = DotTracker(roi_first=roi_first)
        t.initialize(imgs[0], exp)
        for im in imgs[1:5]:
            t.track(im)
        with pytest.raises(FeatureLostError) as ei:
            t.track(lost)
        errs.append((ei.value.index, ei.value.frame, ei.value.reason))
    assert errs[0] == errs[1]


def _refine_oracle(image, mask, x0, y0, edge_band=2):
    """:func:`refine_centroid` in its plain NumPy form (weighted)."""
    K3 = np.ones((3, 3), np.uint8)
    H, W = image.shape
    h, w = mask.shape
    pad = edge_band + 3
    ax0, ay0 = max(x0 - pad, 0), max(y0 - pad, 0)
    ax1, ay1 = min(x0 + w + pad, W), min(y0 + h + pad, H)
    m = np.zeros((ay1 - ay0, ax1 - ax0), dtype=np.uint8)
    m[y0 - ay0:y0 - ay0 + h, x0 - ax0:x0 - ax0 + w] = mask != 0
    roi = image[ay0:ay1, ax0:ax1]
    support = cv2.dilate(m, K3, iterations=edge_band)
    core = cv2.erode(m, K3, iterations=edge_band)
    bg = roi[cv2.dilate(support, K3, iterations=1) == 0]
    core_px = roi[core != 0]
    gd = float(np.median(core_px)) if core_px.size else float(roi[m != 0].min())
    gb = float(np.median(bg)) if bg.size else float(roi.max())
    wgt = (np.float32(gb) - roi.astype(np.float32)) * np.float32(1.0 / (gb - gd))
    np.clip(wgt, 0.0, 1.0, out=wgt)
    wgt[support == 0] = 0.0
    wgt[core != 0] = 1.0
    s = float(wgt.sum(dtype=np.float64))
    u = float(wgt.sum(axis=0, dtype=np.float64) @ np.arange(ax0, ax1, dtype=np.float64)) / s
    v = float(wgt.sum(axis=1, dtype=np.float64) @ np.arange(ay0, ay1, dtype=np.float64)) / s
    return np.array([u, v]), gd, gb


@pytest.mark.parametrize("band", [1, 2, 3])
def test_refine_centroid_matches_its_numpy_form(band):
    rng = np.random.default_rng(band)
    for trial in range(20):
        H, W = 60, 70
        r = rng.uniform(3.0, 12.0)
        cu, cv = rng.uniform(-2.0, W + 2.0), rng.uniform(-2.0, H + 2.0)  # some at the border
        yy, xx = np.mgrid[0:H, 0:W]
        img = np.clip(200 - 170 * (np.hypot(xx - cu, yy - cv) < r)
                      + rng.normal(0, 4, (H, W)), 0, 255).astype(np.uint8)
        bw = (img < 115).astype(np.uint8)
        n, lab, st, _ = cv2.connectedComponentsWithStats(bw, connectivity=8)
        if n < 2:
            continue
        k = 1 + int(np.argmax(st[1:, cv2.CC_STAT_AREA]))
        x, y, w, h = (int(a) for a in st[k, :4])
        mask = (lab[y:y + h, x:x + w] == k).astype(np.uint8)
        uv, gd, gb = refine_centroid(img, mask, x, y, edge_band=band)
        uv_o, gd_o, gb_o = _refine_oracle(img, mask, x, y, edge_band=band)
        assert (gd, gb) == (gd_o, gb_o), trial
        assert np.array_equal(uv, uv_o), trial
