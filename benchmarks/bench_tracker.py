"""Dot tracking time per 640x480 frame on synthetic images (no rendering); prints JSON.

    python3 benchmarks/bench_tracker.py [--frames 200] [--repeats 5] [--check]

Four anti-aliased dark disks (radius 24 px) drift by (0.5, 0.3) px per frame, as in
``tests/test_vision.py``; :class:`vsasfm.vision.tracker.DotTracker` tracks them. Reports the
median time per ``track`` call over the frames of each repeat, the median over repeats, and
the 1-minute load average before the run. The baseline, measured in the same run on the
same frames (repeats interleaved, so that the machine's load falls on both alike): the
tracker searching its whole window every frame (``roi_first=False``, what it did before it
looked in the region around the predicted blob first); ``ratio`` is the tracker's time over
the baseline's, and the two give the same centroids (checked here, exit 1 otherwise). The
bar is 10 ms per frame; ``--check`` exits 1 above it. This replaces the wall-time
assertion that used to sit in the tests (tests assert behaviour, benchmarks measure speed).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), os.pardir, "src"))

from vsasfm.vision.tracker import DotTracker  # noqa: E402

BAR_MS = 10.0
W, H = 640, 480
SQUARE_UV = np.array([[200.0, 140.0], [440.0, 140.0], [440.0, 340.0], [200.0, 340.0]])


def disks(centers: np.ndarray, radius: float, ss: int = 4) -> np.ndarray:
    """Grey image (uint8) with dark disks at sub-pixel ``centers`` (``ss x ss`` supersampled
    coverage)."""
    img = np.full((H, W), 200.0)
    off = (np.arange(ss) + 0.5) / ss - 0.5
    for cu, cv in centers:
        u0, u1 = int(cu - radius - 2), int(cu + radius + 3)
        v0, v1 = int(cv - radius - 2), int(cv + radius + 3)
        uu = np.arange(u0, u1)[None, :, None, None] + off[None, None, None, :]
        vv = np.arange(v0, v1)[:, None, None, None] + off[None, None, :, None]
        cov = (((uu - cu) ** 2 + (vv - cv) ** 2) <= radius**2).mean(axis=(2, 3))
        img[v0:v1, u0:u1] = 200.0 - 170.0 * cov
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def _track_ms(imgs: list[np.ndarray], roi_first: bool) -> tuple[float, np.ndarray]:
    t = DotTracker(roi_first=roi_first)
    t.initialize(imgs[0], SQUARE_UV)
    times, uv = [], []
    for im in imgs[1:]:
        t0 = time.perf_counter()
        uv.append(t.track(im))
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times)), np.array(uv)


def run(frames: int, repeats: int) -> dict:
    imgs = [disks(SQUARE_UV + [0.5 * k, 0.3 * k], 24.0) for k in range(frames + 1)]
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    per_repeat, base = [], []
    same = True
    for _ in range(repeats):
        ms, uv = _track_ms(imgs, True)
        ms_b, uv_b = _track_ms(imgs, False)
        per_repeat.append(ms)
        base.append(ms_b)
        same = same and bool(np.array_equal(uv, uv_b))
    med, med_b = float(np.median(per_repeat)), float(np.median(base))
    return {"frames": frames, "repeats": repeats, "track_ms_median": med,
            "track_ms_per_repeat": per_repeat, "baseline_window_search_ms_median": med_b,
            "baseline_ms_per_repeat": base, "ratio": med / med_b,
            "same_centroids_as_baseline": same, "bar_ms": BAR_MS, "loadavg_1min": load}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--check", action="store_true", help="exit 1 above the bar")
    a = ap.parse_args(argv)
    out = run(a.frames, a.repeats)
    print(json.dumps(out, indent=1))
    if not out["same_centroids_as_baseline"]:
        print("the region-first tracker gave other centroids than the window search",
              file=sys.stderr)
        return 1
    return int(a.check and out["track_ms_median"] > BAR_MS)


if __name__ == "__main__":
    sys.exit(main())
