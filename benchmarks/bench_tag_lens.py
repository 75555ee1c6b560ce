"""AprilTag corners behind a lens: corner error of the line-fit refinement with and without
the lens model, on rendered 640x480 frames; prints JSON (``--markdown``: the table).

    PYTHONPATH=src MUJOCO_GL=egl nice python3 benchmarks/bench_tag_lens.py [--frames 120]
        [--check] [--markdown]

The camera path of ``benchmarks/bench_vision.py`` (a decaying, oscillating approach to the
desired pose, 0.5 m in front of one 0.25 m AprilTag 36h11, id 0) rendered by
:class:`vsasfm.vision.render.TargetRenderer` through three cameras: the pinhole camera
(no lens), a mild barrel lens ``k1 = -0.12`` (the shipped intrinsics) and
``package:wide_lens.yaml`` (k1 = -0.28, k2 = 0.09, tangential 8e-4 / -5e-4). Each frame
is detected and refined by :class:`vsasfm.vision.apriltag.TagTracker` (``refine =
"lines"``) twice: as if pinhole (the sides fitted as straight lines in the distorted
image, the behaviour before the lens model) and with the lens
(:class:`~vsasfm.vision.apriltag.TagLens`: the sides fitted in the pinhole image). The
error is the distance of each corner to the exact distorted projection of the tag's corner
(:func:`vsasfm.core.kernels.distort_pt` of the pinhole projection), over every corner of
every frame. Bars (``--check`` exits 1 above them): median <= 0.02 px and max <= 0.2 px
with the lens model, on both lenses.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_vision import camera_pose  # noqa: E402  (the same camera path)

BAR_MEDIAN_PX = 0.02
BAR_MAX_PX = 0.2
MILD = (-0.12, 0.0, 0.0, 0.0, 0.0)


def lenses() -> dict[str, tuple[object, tuple[float, ...] | None]]:
    from vsasfm.vision.calibration import load_calibration
    from vsasfm.vision.intrinsics import CameraIntrinsics

    wide = load_calibration("package:wide_lens.yaml")
    return {"pinhole": (CameraIntrinsics(), None),
            "k1 = -0.12": (CameraIntrinsics(), MILD),
            "wide_lens.yaml": (wide.intrinsics, tuple(wide.dist_array))}


def run_lens(name: str, K: object, dc: tuple[float, ...] | None, frames: int) -> list[dict]:
    from vsasfm.vision.apriltag import TagLens, TagTracker, tag_textures, texels_per_cell_for
    from vsasfm.vision.render import TargetRenderer
    from vsasfm.vision.tags import TAG_CELLS, tag_corners

    size, ids = 0.25, [0]
    tpc = texels_per_cell_for(size / TAG_CELLS * K.px / 0.5)  # type: ignore[attr-defined]
    poses = [camera_pose(k, frames + 1) for k in range(frames + 1)]
    lens = None if dc is None else TagLens(K, dc)
    with TargetRenderer(K, points_o=tag_corners(ids, size, 0.0),
                        patches=tag_textures(ids, size, 0.0, tpc), rng=0,
                        distortion=dc) as r:
        imgs = [r.render(T) for T in poses]
        exact = [r.project_centers(T) for T in poses]
    if lens is not None:
        exact = [lens.to_image(e) for e in exact]
    out = []
    variants = [("as if pinhole", None)] + ([] if lens is None else [("lens model", lens)])
    for label, lm in variants:
        tr = TagTracker(ids, lens=lm)
        tr.initialize(imgs[0])
        err, cpu = [], []
        for img, ex in zip(imgs[1:], exact[1:], strict=True):
            c0 = time.process_time()
            uv = tr.track(img)
            cpu.append(time.process_time() - c0)
            err.append(np.linalg.norm(uv - ex, axis=1))
        e = np.concatenate(err)
        out.append({"camera": name, "refinement": label, "corners": int(e.size),
                    "median_px": round(float(np.median(e)), 4),
                    "p95_px": round(float(np.percentile(e, 95)), 4),
                    "max_px": round(float(e.max()), 4),
                    "cpu_median_ms": round(float(np.median(cpu) * 1e3), 3)})
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--check", action="store_true")
    ap.add_argument("--markdown", action="store_true")
    args = ap.parse_args(argv)
    rows = []
    for name, (K, dc) in lenses().items():
        rows += run_lens(name, K, dc, args.frames)
    if args.markdown:
        print("| camera | corners refined | median (px) | p95 (px) | max (px) | CPU / frame (ms) |")
        print("|---|---|---:|---:|---:|---:|")
        for r in rows:
            print(f"| {r['camera']} | {r['refinement']} | {r['median_px']} | {r['p95_px']} "
                  f"| {r['max_px']} | {r['cpu_median_ms']} |")
    else:
        print(json.dumps({"frames": args.frames, "rows": rows}, indent=1))
    bad = [r for r in rows if r["refinement"] == "lens model"
           and (r["median_px"] > BAR_MEDIAN_PX or r["max_px"] > BAR_MAX_PX)]
    return 1 if args.check and bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
