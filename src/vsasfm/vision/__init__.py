"""Vision layer: MuJoCo offscreen rendering of the N-dot target and OpenCV dot tracking.

- :mod:`vsasfm.vision.intrinsics` -- :class:`CameraIntrinsics` (numpy only, imported here)
- :mod:`vsasfm.vision.render`     -- :class:`TargetRenderer` (needs mujoco + an OpenGL backend)
- :mod:`vsasfm.vision.tracker`    -- :class:`DotTracker`, :class:`FeatureLostError` (OpenCV)
- :mod:`vsasfm.vision.video`      -- MP4/GIF/PNG output with overlays
- :mod:`vsasfm.vision.tags`       -- AprilTag 36h11 board geometry (numpy only)
- :mod:`vsasfm.vision.apriltag`   -- :class:`TagTracker`: tag textures, detection by id,
  line-fit corner refinement (OpenCV)

Only the intrinsics are imported eagerly, so ``import vsasfm.vision`` works without the
optional ``vision`` dependencies; the other names are loaded on first access.
"""

from __future__ import annotations

import importlib
from typing import Any

from vsasfm.vision.intrinsics import CameraIntrinsics

_LAZY = {
    "TargetRenderer": "render",
    "RenderBackendError": "render",
    "projected_disk_centers": "render",
    "target_points": "render",
    "DotTracker": "tracker",
    "FeatureLostError": "tracker",
    "TagTracker": "apriltag",
    "TagLostError": "apriltag",
    "tag_textures": "apriltag",
    "tag_corners": "tags",
    "VideoWriter": "video",
    "draw_overlay": "video",
    "write_video": "video",
}

__all__ = ["CameraIntrinsics", *_LAZY]


def __getattr__(name: str) -> Any:
    mod = _LAZY.get(name)
    if mod is None:
        raise AttributeError(f"module 'vsasfm.vision' has no attribute {name!r}")
    return getattr(importlib.import_module(f"vsasfm.vision.{mod}"), name)
