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
(``run.log_hz``); images at the camera's. The file is written beside its destination and
renamed when complete.
"""

from __future__ import annotations

import json
import os
import time
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError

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


def _rot_from_axis(z: np.ndarray) -> np.ndarray:
    z = z / np.linalg.norm(z)
    up = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(up, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def _poses(robot: Any, tr: dict[str, np.ndarray], n: int) -> np.ndarray:
    T = tr["t"].size
    out = np.empty((T, 4, 4))
    joint_space = getattr(robot, "name", "") != "free"
    for k in range(T):
        if joint_space:
            out[k] = robot.camera_pose(np.array([tr[f"q{j}"][k] for j in range(robot.nq)]))
        else:
            M = np.eye(4)
            M[:3, 3] = [tr["px"][k], tr["py"][k], tr["pz"][k]]
            M[:3, :3] = _rot_from_axis(np.array([tr["ax"][k], tr["ay"][k], tr["az"][k]]))
            out[k] = M
    return out


def _video_frames(path: Path) -> Any:
    import imageio.v2 as iio

    rd = iio.get_reader(str(path), format="FFMPEG")
    try:
        yield from rd
    finally:
        rd.close()


def export_mcap(run_dir: str | Path, out: str | Path, timings: dict[str, float] | None = None
                ) -> dict[str, Any]:
    """Write the run folder ``run_dir`` (``vsasfm run``'s output) as the MCAP file ``out``
    (a new path). Returns ``{"mcap", "messages": {topic: count}, "seconds"}``."""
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

    from ..core import kernels as K
    from ..experiments.io import check_results_folder, read_trace_csv
    from ..geometry import rot_to_quat
    from ..sim.config import typed
    from ..sim.scene import build_scene, calibration_of, intrinsics_of

    t_start = time.perf_counter()
    run_dir, out = Path(run_dir), Path(out)
    if check_results_folder(run_dir) != "run":
        raise ConfigError(f"RUN_DIR: {run_dir} is a paper folder (allowed: a `vsasfm run` "
                          "output folder; export one of its runs, e.g. RUN_DIR/case1)")
    if out.exists():
        raise ConfigError(f"--mcap: {out} exists (allowed: a new file; vsasfm never "
                          "overwrites a file)")
    if not out.parent.is_dir():
        raise ConfigError(f"--mcap: {out.parent} is not a folder")
    cfg = typed(tomllib.loads((run_dir / "config.toml").read_text()))
    summary = json.loads((run_dir / "summary.json").read_text())
    tr = read_trace_csv(run_dir / "trace.csv")
    scene = build_scene(cfg)
    robot = scene.robot
    Ki = intrinsics_of(cfg)
    cal = calibration_of(cfg)
    dist = cal.dist_array if cal is not None else np.zeros(5)
    N = scene.points_w.shape[0]
    t = tr["t"]
    poses = _poses(robot, tr, robot.n_dof)

    def stamp(ts: float) -> Timestamp:
        n = _ns(ts)
        return Timestamp(sec=n // 1_000_000_000, nsec=n % 1_000_000_000)

    def pixels(s: np.ndarray) -> np.ndarray:
        sd = np.empty_like(s)
        K.distort_points_into(np.ascontiguousarray(s, dtype=np.float64), dist, sd)
        return Ki.normalized_to_pixel(sd)

    uv_star = pixels(np.ascontiguousarray(scene.s_star))
    counts: dict[str, int] = {}
    tmp = out.with_name(f".{out.name}.partial")
    if tmp.exists():
        tmp.unlink()  # vsasfm's own leftover of an interrupted export
    try:
        ctx = foxglove.Context()
        writer = foxglove.open_mcap(str(tmp), context=ctx)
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

        log(ch_sum, "/vsasfm/summary", json.loads(json.dumps(summary, default=str)), float(t[0]))
        Kmat = [Ki.px, 0.0, Ki.u0, 0.0, Ki.py, Ki.v0, 0.0, 0.0, 1.0]
        P = [Ki.px, 0.0, Ki.u0, 0.0, 0.0, Ki.py, Ki.v0, 0.0, 0.0, 0.0, 1.0, 0.0]
        wMo = scene.wMo
        qo = rot_to_quat(wMo[:3, :3])
        green, red = Color(r=0.1, g=0.9, b=0.2, a=1.0), Color(r=0.95, g=0.15, b=0.1, a=1.0)
        has_meas = all(f"xm{i}" in tr for i in range(N))
        video = run_dir / "camera.mp4"
        fps = float(cfg.sensing.fps)
        hz = int(cfg.run.control_hz)
        if video.is_file():
            for k, frame in enumerate(_video_frames(video)):
                tk = _capture_t(k, hz, fps)
                ok, jpg = cv2.imencode(".jpg", np.ascontiguousarray(frame[:, :, ::-1]),
                                       [cv2.IMWRITE_JPEG_QUALITY, 90])
                if not ok:
                    raise ConfigError(f"{video}: frame {k} cannot be encoded")
                log(ch_img, "/camera/image", CompressedImage(
                    timestamp=stamp(tk), frame_id="camera", data=jpg.tobytes(), format="jpeg"),
                    tk)
                log(ch_cal, "/camera/calibration", CameraCalibration(
                    timestamp=stamp(tk), frame_id="camera", width=Ki.width, height=Ki.height,
                    distortion_model="plumb_bob", D=[float(x) for x in dist], K=Kmat,
                    R=[1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0], P=P), tk)
        else:
            log(ch_cal, "/camera/calibration", CameraCalibration(
                timestamp=stamp(t[0]), frame_id="camera", width=Ki.width, height=Ki.height,
                distortion_model="plumb_bob", D=[float(x) for x in dist], K=Kmat,
                R=[1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0], P=P), float(t[0]))
        star_pts = [Point2(x=float(u), y=float(v)) for u, v in uv_star]
        for k in range(t.size):
            tk = float(t[k])
            M = poses[k]
            qc = rot_to_quat(M[:3, :3])
            log(ch_tf, "/tf", FrameTransforms(transforms=[
                FrameTransform(timestamp=stamp(tk), parent_frame_id="world",
                               child_frame_id="camera",
                               translation=Vector3(x=M[0, 3], y=M[1, 3], z=M[2, 3]),
                               rotation=Quaternion(x=qc[1], y=qc[2], z=qc[3], w=qc[0])),
                FrameTransform(timestamp=stamp(tk), parent_frame_id="world",
                               child_frame_id="target",
                               translation=Vector3(x=wMo[0, 3], y=wMo[1, 3], z=wMo[2, 3]),
                               rotation=Quaternion(x=qo[1], y=qo[2], z=qo[3], w=qo[0]))]), tk)
            s = np.array([[tr[f"x{i}"][k], tr[f"y{i}"][k]] for i in range(N)])
            sm = (np.array([[tr[f"xm{i}"][k], tr[f"ym{i}"][k]] for i in range(N)])
                  if has_meas else s)
            circles = []
            if np.all(np.isfinite(sm)):
                circles = [CircleAnnotation(timestamp=stamp(tk), position=Point2(x=u, y=v),
                                            diameter=12.0, thickness=2.0, outline_color=green,
                                            fill_color=Color(r=0, g=0, b=0, a=0))
                           for u, v in pixels(sm)]
            log(ch_ann, "/camera/features", ImageAnnotations(circles=circles, points=[
                PointsAnnotation(timestamp=stamp(tk), type=PointsAnnotationType.Points,
                                 points=star_pts, outline_color=red, thickness=8.0)]), tk)
            chi = np.array([tr[f"chi{i}"][k] for i in range(N)])
            chih = np.array([tr[f"chi_hat{i}"][k] for i in range(N)])
            log(ch_ser, "/vsasfm/series", {
                "t": tk, "nu": _f(tr["nu"][k]), "nu_meas": _f(tr["nu_meas"][k]),
                "z_norm": _f(tr["z_norm"][k]), "sigma2": _f(tr["sigma2"][k]),
                "lambda": _f(tr["lambda"][k]), "phase": _f(tr["phase"][k]),
                "e": [_f(x) for x in (s - scene.s_star).ravel()],
                "Z": [_f(1.0 / c) if c else None for c in chi],
                "Z_hat": [_f(1.0 / c) if c else None for c in chih],
                "chi": [_f(c) for c in chi], "chi_hat": [_f(c) for c in chih],
                "q": [_f(tr[f"q{j}"][k]) for j in range(robot.n_dof)],
                "qd": [_f(tr[f"qd{j}"][k]) for j in range(robot.n_dof)]}, tk)
        writer.close()
        os.replace(tmp, out)
    except BaseException:
        if tmp.exists():
            tmp.unlink()
        raise
    secs = time.perf_counter() - t_start
    if timings is not None:
        timings["export_s"] = secs
    return {"mcap": str(out), "messages": counts, "seconds": secs}


def _capture_t(k: int, hz: int, fps: float) -> float:
    """Capture time of frame ``k``: tick ``ceil(k hz / fps)`` (the sensor's rule)."""
    from fractions import Fraction

    r = Fraction(k * hz) / Fraction(fps).limit_denominator(10_000)
    return float(-((-r.numerator) // r.denominator)) / hz


def _f(x: float) -> float | None:
    x = float(x)
    return x if np.isfinite(x) else None
