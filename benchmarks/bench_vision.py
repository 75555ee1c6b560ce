"""Render + track time per 640x480 frame along a moving camera pose; prints JSON.

    python3 benchmarks/bench_vision.py [--frames 200] [--noise 3] [--blur 0.8] [--check]
    python3 benchmarks/bench_vision.py --target apriltag [--frames 200] [--check]

The camera follows a smooth approach to the desired pose (0.5 m in front of the target)
with rotations of up to ~20 deg, like a servoing transient. Each frame is rendered by
:class:`vsasfm.vision.render.TargetRenderer` (MuJoCo, offscreen CPU) and measured by
:class:`vsasfm.vision.tracker.DotTracker`; the tracking error is against the exact centroid
of the projected disks. The bar is a median render+track time of at most 15 ms
(``--check`` exits 1 above it). Wall time depends on what else runs: llvmpipe rasterizes on
every core, so ``cpu_ms_per_frame`` (process CPU time, all threads) and the 1-minute load
average before the run are printed too.

``--target apriltag``: the same camera path in front of one 0.25 m AprilTag 36h11 (id 0,
the corners of [P]'s square), rendered with the texture resolution the image sensor uses;
each frame is detected + refined by :class:`vsasfm.vision.apriltag.TagTracker` with every
corner refinement (``lines``: the default line fit; OpenCV's ``subpix`` and ``apriltag``;
``none``) and with the predicted crop on and off, against the exact projections of the tag
corners. Only the detection + refinement is timed (the frames are rendered once, before).
Bars: corner error median <= 0.2 px and max <= 1 px over the run, detection + refinement
median <= 5 ms per frame, for the default (``lines``, crop on). The time bar is checked on
the process CPU time per frame (``cpu_median_ms``: every thread of the process, so OpenCV's
own threads count; it does not grow when other processes share the cores, as the wall time
``median_ms`` printed beside does).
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
TAG_BAR_MS = 5.0
TAG_BAR_MEDIAN_PX = 0.2
TAG_BAR_MAX_PX = 1.0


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


def run_apriltag(frames: int, noise: float, repeats: int = 3) -> dict:
    """Detection + refinement of one 0.25 m tag along the camera path (see the docstring)."""
    from vsasfm.vision.apriltag import TagTracker, tag_textures, texels_per_cell_for
    from vsasfm.vision.intrinsics import CameraIntrinsics
    from vsasfm.vision.tags import TAG_CELLS, tag_corners

    K = CameraIntrinsics()
    size, ids = 0.25, [0]
    tpc = texels_per_cell_for(size / TAG_CELLS * K.px / 0.5)  # as the image sensor: z* = 0.5
    poses = [camera_pose(k, frames + 1) for k in range(frames + 1)]
    with TargetRenderer(K, points_o=tag_corners(ids, size, 0.0),
                        patches=tag_textures(ids, size, 0.0, tpc), noise_std=noise,
                        rng=0) as r:
        imgs = [r.render(T) for T in poses]
        exact = [r.project_centers(T) for T in poses]
    out = []
    for refine, crop in (("lines", True), ("lines", False), ("subpix", True),
                         ("apriltag", True), ("none", True)):
        times, cpu, err = [], [], None
        for _ in range(repeats):  # timing: the median over repeats of every frame
            tr = TagTracker(ids, refine=refine, crop=crop)
            tr.initialize(imgs[0])
            e = []
            for img, uv_ex in zip(imgs[1:], exact[1:], strict=True):
                c0, t0 = time.process_time(), time.perf_counter()
                uv = tr.track(img)
                times.append(time.perf_counter() - t0)
                cpu.append(time.process_time() - c0)
                e.append(np.linalg.norm(uv - uv_ex, axis=1))
            err = np.concatenate(e)
        assert err is not None
        out.append({
            "refine": refine, "crop": crop,
            "median_ms": round(float(np.median(times) * 1e3), 3),
            "p90_ms": round(float(np.percentile(times, 90) * 1e3), 3),
            "cpu_median_ms": round(float(np.median(cpu) * 1e3), 3),
            "corner_err_median_px": round(float(np.median(err)), 4),
            "corner_err_p95_px": round(float(np.percentile(err, 95)), 4),
            "corner_err_max_px": round(float(err.max()), 4),
            "full_frame_searches": tr.full_frame_searches,
        })
    return {"frames": frames, "noise_std": noise, "texels_per_cell": tpc, "methods": out}


def main_apriltag(args: argparse.Namespace) -> int:
    noises = [0.0, 3.0] if args.noise is None else [args.noise]
    load = round(os.getloadavg()[0], 2) if hasattr(os, "getloadavg") else None
    runs = [run_apriltag(args.frames, n) for n in noises]
    ok = True
    for r in runs:
        d = r["methods"][0]  # lines, crop on: the default
        ok &= (d["cpu_median_ms"] <= TAG_BAR_MS
               and d["corner_err_median_px"] <= TAG_BAR_MEDIAN_PX
               and d["corner_err_max_px"] <= TAG_BAR_MAX_PX)
    out = {
        "benchmark": "AprilTag detection + refinement per frame, 640x480, one 0.25 m tag",
        "backend": GL_BACKEND, "cpus": os.cpu_count(), "loadavg_1min_before": load,
        "python": platform.python_version(),
        "bars": {"median_ms": TAG_BAR_MS, "corner_err_median_px": TAG_BAR_MEDIAN_PX,
                 "corner_err_max_px": TAG_BAR_MAX_PX},
        "runs": runs, "pass": bool(ok),
    }
    print(json.dumps(out, indent=2))
    return 0 if (ok or not args.check) else 1


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--noise", type=float, default=None,
                    help="image noise std (gray levels); default: run 0 and 3")
    ap.add_argument("--blur", type=float, default=0.0)
    ap.add_argument("--multisample", type=int, default=4)
    ap.add_argument("--check", action="store_true", help="exit 1 if a bar is missed")
    ap.add_argument("--target", choices=["dots", "apriltag"], default="dots",
                    help="dots (default): render + dot tracking; apriltag: tag detection + "
                         "corner refinement")
    args = ap.parse_args(argv)
    if args.target == "apriltag":
        return main_apriltag(args)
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
