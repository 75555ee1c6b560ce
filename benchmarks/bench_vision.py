"""Render + track time per 640x480 frame along a moving camera pose; prints JSON.

    python3 benchmarks/bench_vision.py [--frames 200] [--noise 3] [--blur 0.8] [--check]

The camera follows a smooth approach to the desired pose (0.5 m in front of the target)
with rotations of up to ~20 deg, like a servoing transient. Each frame is rendered by
:class:`vsasfm.vision.render.TargetRenderer` (MuJoCo, offscreen CPU) and measured by
:class:`vsasfm.vision.tracker.DotTracker`; the tracking error is against the exact centroid
of the projected disks. The bar is a median render+track time of at most 15 ms
(``--check`` exits 1 above it). Wall time depends on what else runs: llvmpipe rasterizes on
every core, so ``cpu_ms_per_frame`` (process CPU time, all threads) and the 1-minute load
average before the run are printed too.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), os.pardir, "src"))

from vsasfm.vision.render import GL_BACKEND, TargetRenderer  # noqa: E402
from vsasfm.vision.tracker import DotTracker  # noqa: E402

BAR_MS = 15.0


def _rot(axis: str, a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    if axis == "x":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def camera_pose(k: int, n: int) -> np.ndarray:
    """wMc along a decaying, oscillating approach to the desired pose (target frame = world)."""
    s = k / max(n - 1, 1)
    g = math.exp(-2.5 * s)
    R = (_rot("z", 0.35 * g * math.cos(4 * s)) @ _rot("y", 0.3 * g * math.sin(5 * s))
         @ _rot("x", -0.25 * g * math.cos(3 * s)))
    dist = 0.5 + 0.25 * g
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = -R[:, 2] * dist + np.array([0.03 * g * math.sin(7 * s),
                                           0.02 * g * math.cos(6 * s), 0.0])
    return T


def run(frames: int, noise: float, blur: float, multisample: int) -> dict:
    poses = [camera_pose(k, frames + 1) for k in range(frames + 1)]
    with TargetRenderer(noise_std=noise, blur_sigma=blur, multisample=multisample,
                        rng=0) as r:
        tr = DotTracker()
        tr.initialize(r.render(poses[0]), r.project_centers(poses[0]))
        t_render, t_track, err = [], [], []
        cpu0 = time.process_time()  # all threads of the process, llvmpipe's included
        for T in poses[1:]:
            t0 = time.perf_counter()
            img = r.render(T)
            t1 = time.perf_counter()
            uv = tr.track(img)
            t2 = time.perf_counter()
            t_render.append(t1 - t0)
            t_track.append(t2 - t1)
            err.append(np.abs(uv - r.expected_centroids(T)).max())
        cpu_ms = (time.process_time() - cpu0) * 1e3 / frames
    tot = (np.array(t_render) + np.array(t_track)) * 1e3
    return {
        "frames": frames,
        "noise_std": noise,
        "blur_sigma": blur,
        "multisample": multisample,
        "median_ms": round(float(np.median(tot)), 3),
        "p90_ms": round(float(np.percentile(tot, 90)), 3),
        "max_ms": round(float(tot.max()), 3),
        "render_median_ms": round(float(np.median(t_render) * 1e3), 3),
        "track_median_ms": round(float(np.median(t_track) * 1e3), 3),
        "cpu_ms_per_frame": round(float(cpu_ms), 3),
        "track_err_median_px": round(float(np.median(err)), 4),
        "track_err_max_px": round(float(np.max(err)), 4),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--noise", type=float, default=None,
                    help="image noise std (gray levels); default: run 0 and 3")
    ap.add_argument("--blur", type=float, default=0.0)
    ap.add_argument("--multisample", type=int, default=4)
    ap.add_argument("--check", action="store_true", help=f"exit 1 if median > {BAR_MS} ms")
    args = ap.parse_args(argv)
    noises = [0.0, 3.0] if args.noise is None else [args.noise]
    load = round(os.getloadavg()[0], 2) if hasattr(os, "getloadavg") else None
    runs = [run(args.frames, n, args.blur, args.multisample) for n in noises]
    out = {
        "benchmark": "vision render+track per frame, 640x480",
        "backend": GL_BACKEND,
        "cpus": os.cpu_count(),
        "loadavg_1min_before": load,
        "python": platform.python_version(),
        "bar_ms": BAR_MS,
        "runs": runs,
        "pass": all(r["median_ms"] <= BAR_MS for r in runs),
    }
    print(json.dumps(out, indent=2))
    return 0 if (out["pass"] or not args.check) else 1


if __name__ == "__main__":
    raise SystemExit(main())
