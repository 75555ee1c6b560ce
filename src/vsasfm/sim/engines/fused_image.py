"""Image sensing on the fast engine: the fused numba loop runs between camera frames.

At each frame capture tick the fused run (:class:`vsasfm.sim.engines.fused.FastRun`, in camera mode)
is stopped, the image seen from the current pose is rendered and tracked by
:class:`vsasfm.sim.sensing.ImageSensor`, and the tracked features are handed to the
kernel through its per-frame measurement-offset table (``measured = exact + offset``, the
same table the camera mode uses for pixel noise), so the kernel delivers exactly the tracked
centroids, with the configured latency. Everything else (1 kHz control, 100 Hz hold, faults)
is the fused loop, so an image-in-the-loop run costs little more than its rendering.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from ...core import kernels as K
from ...errors import FeatureLost
from ..config import CfgLike, typed
from ..scene import Scene, build_scene
from ..sensing import ImageSensor
from ..types import Z_MIN, RunResult
from .fused import FastRun
from .setup import FeatureChecks, intrinsics_of


def simulate_image_fast(
    cfg: CfgLike,
    name: str | None = None,
    progress: Callable[[int, int], None] | None = None,
    scene: Scene | None = None,
    video_path: Any = None,
    frame_hook: Callable[[int, int, Any], None] | None = None,
) -> RunResult:
    cfg = typed(cfg)
    scene = build_scene(cfg) if scene is None else scene
    c = cfg.replace(sensing={"mode": "camera", "noise_px": 0.0})
    fr = FastRun(c, scene)
    fr.cfg = cfg  # summaries and configuration of the image run
    ic, noise, cap = fr.ic, fr.meas_offsets, fr.capture_ticks
    ic[K.IC_NOISE] = 1  # use the offsets table, filled frame by frame below
    ic[K.IC_LENS_MEAS] = K.LENS_MEAS_NONE  # a lens: the image sensor applies it (remap, undistort)
    rng = np.random.default_rng(cfg.run.seed)
    sensor = ImageSensor(cfg, scene, intrinsics_of(cfg), int(ic[K.IC_LAT]), rng, video_path,
                         frame_hook)
    robot = scene.robot
    checks = FeatureChecks(cfg, scene)
    lost: tuple[int, str] | None = None
    n = fr.n_ticks
    try:
        for f in range(cap.shape[0]):
            fr.advance(int(cap[f]) - fr.k)
            if fr.done:
                break
            wMc = robot.camera_pose(fr.q)
            s, _, zmin = checks.features(wMc)
            if zmin <= Z_MIN:
                break  # the kernel reports point_behind_camera at this tick
            try:
                noise[f] = sensor.capture(f, wMc, s) - s
            except FeatureLost as exc:
                lost = (exc.frame, exc.reason)
                break
            if sensor.video is not None:
                row = fr.buf[fr.k - 1] if fr.k else None
                if row is not None:
                    sensor.status_text = (f"t={fr.k / fr.hz:.2f}s phase {int(row[5])} "
                                          f"nu={row[1]:.3f}")
            if progress is not None:
                progress(fr.k, n)
        if lost is None and not fr.done:
            fr.advance(n + 1 - fr.k)
    finally:
        stats = sensor.stats()
        sensor.close()
    res = fr.result(name)
    res.summary.update(stats)
    if lost is not None:
        res.summary["end_reason"] = "feature_lost"
        res.summary["end_detail"] = f"frame {lost[0]}: {lost[1]}"
    res.extras["engine"] = "fast+image"
    if progress is not None:
        progress(n, n)
    return res
