"""A run as one Rerun recording (``.rrd``) for the Rerun viewer (the ``rerun`` extra,
``rerun-sdk``, a ~190 MB wheel: not in ``all``).

The entities (timeline ``time``: the run's clock, s):

- ``world/camera``: the camera pose (``Transform3D``, every trace row) with its
  ``Pinhole`` (the intrinsics; the lens is not modelled by Rerun's pinhole);
- ``world/camera/image``: the camera's view with the tracking overlay (``camera.mp4`` of an
  image run, JPEG), with ``features`` (the measured features, green) and ``desired``
  (``s*``, red) as 2D points in its pixels;
- ``world/target``: the target's frame (static);
- ``series/...``: ``nu``, ``nu_meas``, ``z_norm``, ``sigma2``, ``lambda``, ``phase``,
  ``Z/i``, ``Z_hat/i``, ``e/j``, ``q/j``, ``qd/j`` as scalar columns (one call per series:
  ``send_columns``).

The same data as the MCAP export (:mod:`vsasfm.viewer.mcap`), read by
:func:`vsasfm.viewer.run_data.load_run_view`. Staged and renamed into place when complete
(:func:`vsasfm.viewer.run_data.export_file`).
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError
from .run_data import RunView, export_file, load_run_view

__all__ = ["export_rrd"]


def export_rrd(run_dir: str | Path, out: str | Path, timings: dict[str, float] | None = None,
               staged: bool = True) -> dict[str, Any]:
    """Write the run folder ``run_dir`` as the Rerun recording ``out`` (a new path or one
    vsasfm wrote; ``staged``: see :func:`~vsasfm.viewer.run_data.export_file`). Returns
    ``{"rrd", "entities", "frames", "seconds"}``."""
    # the SDK's own log lines on a failed write (a full disk): vsasfm says it in one line
    os.environ.setdefault("RUST_LOG", "re_log_encoding=off,re_sdk=off")
    try:
        import rerun as rr
    except ImportError:
        raise ConfigError("--rrd: needs the rerun extra (pip install vsasfm[rerun]: "
                          "rerun-sdk)") from None
    t_start = time.perf_counter()
    with export_file(out, "--rrd", staged) as tmp:
        entities, n_frames = _write_rrd(rr, load_run_view(run_dir), tmp)
    secs = time.perf_counter() - t_start
    if timings is not None:
        timings["export_s"] = secs
    return {"rrd": str(out), "entities": entities, "frames": n_frames, "seconds": secs}


def _write_rrd(rr: Any, v: RunView, path: Path) -> tuple[list[str], int]:
    """Write the recording ``path`` of ``v``; its entities and its number of frames."""
    import cv2

    from ..geometry import rot_to_quat

    Ki = v.intrinsics
    entities: list[str] = []
    rec = rr.RecordingStream("vsasfm", recording_id=f"vsasfm-{v.run_dir.name}")
    try:
        rec.save(path)
        qo = rot_to_quat(v.wMo[:3, :3])
        rec.log("world/target", rr.Transform3D(translation=v.wMo[:3, 3],
                                               quaternion=[qo[1], qo[2], qo[3], qo[0]]),
                static=True)
        rec.log("world/camera/image", rr.Pinhole(
            image_from_camera=[[Ki.px, 0, Ki.u0], [0, Ki.py, Ki.v0], [0, 0, 1]],
            resolution=[Ki.width, Ki.height]), static=True)
        rec.log("world/camera/image/desired", rr.Points2D(v.uv_star, colors=[240, 40, 30],
                                                          radii=4.0), static=True)
        entities += ["world/target", "world/camera/image", "world/camera/image/desired"]
        n_frames = 0
        for tk, frame in v.frames():
            ok, jpg = cv2.imencode(".jpg", np.ascontiguousarray(frame[:, :, ::-1]),
                                   [cv2.IMWRITE_JPEG_QUALITY, 90])
            if not ok:
                raise ConfigError(f"{v.video}: frame {n_frames} cannot be encoded")
            rec.set_time("time", duration=tk)
            rec.log("world/camera/image", rr.EncodedImage(contents=jpg.tobytes(),
                                                          media_type="image/jpeg"))
            n_frames += 1
        quats = np.array([rot_to_quat(M[:3, :3]) for M in v.poses])
        idx = [rr.TimeColumn("time", duration=v.t)]
        rr.send_columns("world/camera", indexes=idx, columns=rr.Transform3D.columns(
            translation=v.poses[:, :3, 3], quaternion=quats[:, [1, 2, 3, 0]]), recording=rec)
        entities.append("world/camera")
        for k in range(v.t.size):
            if np.all(np.isfinite(v.uv_meas[k])):
                rec.set_time("time", duration=float(v.t[k]))
                rec.log("world/camera/image/features", rr.Points2D(
                    v.uv_meas[k], colors=[30, 230, 50], radii=5.0))
        entities.append("world/camera/image/features")
        tr = v.trace
        with np.errstate(divide="ignore"):
            cols: dict[str, np.ndarray] = {k: tr[k] for k in (
                "nu", "nu_meas", "z_norm", "sigma2", "lambda", "phase")}
            for i in range(v.chi.shape[1]):
                cols[f"Z/{i}"] = 1.0 / v.chi[:, i]
                cols[f"Z_hat/{i}"] = 1.0 / v.chi_hat[:, i]
        e = (v.s - v.s_star).reshape(v.t.size, -1)
        for j in range(e.shape[1]):
            cols[f"e/{j}"] = e[:, j]
        for j in range(v.q.shape[1]):
            cols[f"q/{j}"] = v.q[:, j]
            cols[f"qd/{j}"] = v.qd[:, j]
        for name, y in cols.items():
            y = np.where(np.isfinite(y), y, np.nan)
            rr.send_columns(f"series/{name}", indexes=idx,
                            columns=rr.Scalars.columns(scalars=y), recording=rec)
            entities.append(f"series/{name}")
        rec.flush()
    finally:
        rec.disconnect()
    return entities, n_frames
