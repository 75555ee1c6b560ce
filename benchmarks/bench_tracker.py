"""Dot tracking time per 640x480 frame on synthetic images (no rendering); prints JSON.

    python3 benchmarks/bench_tracker.py [--frames 200] [--repeats 5] [--check]

Four anti-aliased dark disks (radius 24 px) drift by (0.5, 0.3) px per frame, as in
``tests/test_vision.py``; :class:`vsasfm.vision.tracker.DotTracker` tracks them. Reports the
median time per ``track`` call over the frames of each repeat, the median over repeats, and
the 1-minute load average before the run. The bar is 10 ms per frame (measured ~1 ms on the
project's 2-core machine); ``--check`` exits 1 above it. This replaces the wall-time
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


def run(frames: int, repeats: int) -> dict:
    imgs = [disks(SQUARE_UV + [0.5 * k, 0.3 * k], 24.0) for k in range(frames + 1)]
    per_repeat = []
    for _ in range(repeats):
        t = DotTracker()
        t.initialize(imgs[0], SQUARE_UV)
        times = []
        for im in imgs[1:]:
            t0 = time.perf_counter()
            t.track(im)
            times.append(time.perf_counter() - t0)
        per_repeat.append(1e3 * float(np.median(times)))
    return {"frames": frames, "repeats": repeats, "track_ms_median": float(np.median(per_repeat)),
            "track_ms_per_repeat": per_repeat, "bar_ms": BAR_MS,
            "loadavg_1min": os.getloadavg()[0] if hasattr(os, "getloadavg") else None}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--check", action="store_true", help="exit 1 above the bar")
    a = ap.parse_args(argv)
    out = run(a.frames, a.repeats)
    print(json.dumps(out, indent=1))
    return int(a.check and out["track_ms_median"] > BAR_MS)


if __name__ == "__main__":
    sys.exit(main())
