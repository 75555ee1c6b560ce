"""A run as one MCAP file for Foxglove, written with the Foxglove SDK (``foxglove-sdk``).

What a ``vsasfm run`` folder holds becomes these channels (Foxglove's own schemas, so the
app shows them with nothing else installed):

======================== ============================ =========================================
topic                    schema                       content
======================== ============================ =========================================
``/camera/image``        ``foxglove.CompressedImage`` the camera's view with the tracking
                                                      overlay (``camera.mp4`` of an image run;
                                                      JPEG), at the capture times
``/camera/calibration``  ``foxglove.CameraCalibration`` the intrinsics (and ``plumb_bob`` lens)
``/camera/features``     ``foxglove.ImageAnnotations`` the measured features (green circles)
                                                      and the desired ones ``s*`` (red crosses),
                                                      in pixels of the (distorted) image
``/tf``                  ``foxglove.FrameTransforms`` ``world -> camera`` and ``world ->
                                                      target``
``/vsasfm/series``       JSON                         per trace row: ``nu``, ``nu_meas``, ``e``
                                                      (s - s*), ``Z``, ``Z_hat``, ``chi``,
                                                      ``chi_hat``, ``z_norm``, ``sigma2``,
                                                      ``lambda``, ``phase``, ``q``, ``qd``
                                                      (the commanded joint velocities)
``/vsasfm/summary``      JSON                         the run's ``summary.json`` (once)
======================== ============================ =========================================

Times: the run's clock (0 at the start) as log and publish times. The camera pose is the
robot's forward kinematics of the logged joints (``q``); the free camera logs only its
position and optical axis, so its roll about that axis is not shown (the frame is built from
the axis with the world's ``z`` as up). Annotations and transforms are at the trace's rate
(``run.log_hz``); images at the camera's. The file is staged and renamed into place when
complete (:func:`vsasfm.viewer.run_data.export_file`).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError
from .run_data import RunView, export_file, load_run_view

__all__ = ["TOPICS", "export_mcap"]

TOPICS = ("/camera/image", "/camera/calibration", "/camera/features", "/tf", "/vsasfm/series",
          "/vsasfm/summary")

_SERIES_SCHEMA = {
    "type": "object",
    "properties": {k: {"type": "number"} for k in ("t", "nu", "nu_meas", "z_norm", "sigma2",
                                                     "lambda", "phase")}
    | {k: {"type": "array", "items": {"type": "number"}}
       for k in ("e", "Z", "Z_hat", "chi", "chi_hat", "q", "qd")},
}


def _ns(t: float) -> int:
    return int(round(float(t) * 1e9))


def _f(x: float) -> float | None:
    x = float(x)
    return x if np.isfinite(x) else None


def _inv(c: float) -> float | None:
    return _f(1.0 / c) if c else None


def series_row(v: RunView, k: int) -> dict[str, Any]:
    """The ``/vsasfm/series`` message of trace row ``k``."""
    tr = v.trace
    return {"t": float(v.t[k]), "nu": _f(tr["nu"][k]), "nu_meas": _f(tr["nu_meas"][k]),
            "z_norm": _f(tr["z_norm"][k]), "sigma2": _f(tr["sigma2"][k]),
            "lambda": _f(tr["lambda"][k]), "phase": _f(tr["phase"][k]),
            "e": [_f(x) for x in (v.s[k] - v.s_star).ravel()],
            "Z": [_inv(c) for c in v.chi[k]], "Z_hat": [_inv(c) for c in v.chi_hat[k]],
            "chi": [_f(c) for c in v.chi[k]], "chi_hat": [_f(c) for c in v.chi_hat[k]],
            "q": [_f(x) for x in v.q[k]], "qd": [_f(x) for x in v.qd[k]]}


def export_mcap(run_dir: str | Path, out: str | Path, timings: dict[str, float] | None = None,
                staged: bool = True) -> dict[str, Any]:
    """Write the run folder ``run_dir`` (``vsasfm run``'s output) as the MCAP file ``out``
    (a new path or one vsasfm wrote; ``staged``: see
    :func:`~vsasfm.viewer.run_data.export_file`). Returns ``{"mcap", "messages": {topic:
    count}, "seconds"}``."""
    t_start = time.perf_counter()
    with export_file(out, "--mcap", staged) as tmp:
        counts = _write_mcap(load_run_view(Path(run_dir)), tmp)
    secs = time.perf_counter() - t_start
    if timings is not None:
        timings["export_s"] = secs
    return {"mcap": str(out), "messages": counts, "seconds": secs}


def _write_mcap(v: RunView, path: Path) -> dict[str, int]:
    """Write the MCAP file ``path`` of ``v``; the message count of each topic."""
    import cv2
    import foxglove
    from foxglove.channels import (
        CameraCalibrationChannel,
        CompressedImageChannel,
        FrameTransformsChannel,
        ImageAnnotationsChannel,
    )
    from foxglove.messages import (
        CameraCalibration,
        CircleAnnotation,
        Color,
        CompressedImage,
        FrameTransform,
        FrameTransforms,
        ImageAnnotations,
        Point2,
        PointsAnnotation,
        PointsAnnotationType,
        Quaternion,
        Timestamp,
        Vector3,
    )

    from ..geometry import rot_to_quat

    Ki = v.intrinsics

    def stamp(ts: float) -> Timestamp:
        n = _ns(ts)
        return Timestamp(sec=n // 1_000_000_000, nsec=n % 1_000_000_000)

    counts: dict[str, int] = {}
    ctx = foxglove.Context()
    writer = foxglove.open_mcap(str(path), context=ctx)
    try:
        ch_img = CompressedImageChannel("/camera/image", context=ctx)
        ch_cal = CameraCalibrationChannel("/camera/calibration", context=ctx)
        ch_ann = ImageAnnotationsChannel("/camera/features", context=ctx)
        ch_tf = FrameTransformsChannel("/tf", context=ctx)
        ch_ser = foxglove.Channel("/vsasfm/series", message_encoding="json", context=ctx,
                                  schema=foxglove.Schema(
                                      name="vsasfm.Series", encoding="jsonschema",
                                      data=json.dumps(_SERIES_SCHEMA).encode()))
        ch_sum = foxglove.Channel("/vsasfm/summary", message_encoding="json", context=ctx,
                                  schema=foxglove.Schema(
                                      name="vsasfm.Summary", encoding="jsonschema",
                                      data=b'{"type": "object"}'))

        def log(ch: Any, topic: str, msg: Any, ts: float) -> None:
            ch.log(msg, log_time=_ns(ts))
            counts[topic] = counts.get(topic, 0) + 1

        t0 = float(v.t[0])
        log(ch_sum, "/vsasfm/summary", json.loads(json.dumps(v.summary, default=str)), t0)
        Kmat = [Ki.px, 0.0, Ki.u0, 0.0, Ki.py, Ki.v0, 0.0, 0.0, 1.0]
        P = [Ki.px, 0.0, Ki.u0, 0.0, 0.0, Ki.py, Ki.v0, 0.0, 0.0, 0.0, 1.0, 0.0]
        D = [float(x) for x in v.dist]

        def calibration(ts: float) -> None:
            log(ch_cal, "/camera/calibration", CameraCalibration(
                timestamp=stamp(ts), frame_id="camera", width=Ki.width, height=Ki.height,
                distortion_model="plumb_bob", D=D, K=Kmat, R=[1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0],
                P=P), ts)

        n_frames = 0
        for tk, frame in v.frames():
            ok, jpg = cv2.imencode(".jpg", np.ascontiguousarray(frame[:, :, ::-1]),
                                   [cv2.IMWRITE_JPEG_QUALITY, 90])
            if not ok:
                raise ConfigError(f"{v.video}: frame {n_frames} cannot be encoded")
            log(ch_img, "/camera/image", CompressedImage(
                timestamp=stamp(tk), frame_id="camera", data=jpg.tobytes(), format="jpeg"), tk)
            calibration(tk)
            n_frames += 1
        if n_frames == 0:
            calibration(t0)
        wMo = v.wMo
        qo = rot_to_quat(wMo[:3, :3])
        green, red = Color(r=0.1, g=0.9, b=0.2, a=1.0), Color(r=0.95, g=0.15, b=0.1, a=1.0)
        clear = Color(r=0.0, g=0.0, b=0.0, a=0.0)
        star_pts = [Point2(x=float(u), y=float(w)) for u, w in v.uv_star]
        for k in range(v.t.size):
            tk = float(v.t[k])
            M = v.poses[k]
            qc = rot_to_quat(M[:3, :3]) if np.all(np.isfinite(M)) else None
            if qc is not None:  # (a row with a non-finite pose: no transform, never a NaN)
                log(ch_tf, "/tf", FrameTransforms(transforms=[
                    FrameTransform(timestamp=stamp(tk), parent_frame_id="world",
                                   child_frame_id="camera",
                                   translation=Vector3(x=M[0, 3], y=M[1, 3], z=M[2, 3]),
                                   rotation=Quaternion(x=qc[1], y=qc[2], z=qc[3], w=qc[0])),
                    FrameTransform(timestamp=stamp(tk), parent_frame_id="world",
                                   child_frame_id="target",
                                   translation=Vector3(x=wMo[0, 3], y=wMo[1, 3], z=wMo[2, 3]),
                                   rotation=Quaternion(x=qo[1], y=qo[2], z=qo[3], w=qo[0]))]),
                    tk)
            uv = v.uv_meas[k]
            circles = [] if not np.all(np.isfinite(uv)) else [
                CircleAnnotation(timestamp=stamp(tk), position=Point2(x=float(a), y=float(b)),
                                 diameter=12.0, thickness=2.0, outline_color=green,
                                 fill_color=clear) for a, b in uv]
            log(ch_ann, "/camera/features", ImageAnnotations(circles=circles, points=[
                PointsAnnotation(timestamp=stamp(tk), type=PointsAnnotationType.Points,
                                 points=star_pts, outline_color=red, thickness=8.0)]), tk)
            log(ch_ser, "/vsasfm/series", series_row(v, k), tk)
    finally:
        writer.close()
    return counts
