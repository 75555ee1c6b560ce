"""``vsasfm track``: the tracker and the depth estimator live on a video file or a camera.

Each frame is read (OpenCV ``VideoCapture``: a file, or a camera by index), tracked (the dot
tracker, or the AprilTag tracker with ``scene.target = "apriltag"``), converted to
normalized coordinates with the configuration's camera (``sensing.*`` or
``sensing.calibration``, undistorted when ``sensing.undistort``), and, when the camera's
motion is given (``--twists FILE``: ``t,vx,vy,vz,wx,wy,wz`` in the camera frame on the
video's clock), fed to the standalone :class:`vsasfm.estimation.DepthEstimator` as it
arrives. The frames are drawn with the tracked points and the current depth estimates
(``tracked.mp4``) and everything is written as a sequence folder (docs/sequences.md):
``images/``, ``images.csv``, ``calibration.yaml``, ``target.toml``, ``sequence.toml`` (and
``twists.csv``), so that ``vsasfm estimate`` on it replays the same frames and gives the
same estimates (``estimates.csv``, ``summary.json``).

The estimator follows :func:`vsasfm.experiments.sequence.estimate`'s schedule exactly, but
incrementally: it steps at every motion sample; a frame captured at ``t`` is used at the
first sample at or after ``t + sensing.latency_ms`` and moved forward over its age; samples
are stepped as soon as no later frame can still arrive at them.

Frame times: ``--frame-times FILE`` (a CSV whose first column is the capture time of each
frame, e.g. a sequence's ``images.csv``), else ``frame / fps`` of the video file, or the
time since the first frame for a camera. The first image identifies the dots by the
configured scene (the target seen from the initial pose, as ``vsasfm record`` writes it);
AprilTag corners are identified by tag id.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..features.points import FloatArray
from ..sim.config import CfgLike, to_toml, typed
from .io import write_image, write_json, write_text_atomic
from .sequence import _write_csv, write_image_index, write_sequence_files

__all__ = ["cmd_track", "track"]

_WRITTEN_BY = "vsasfm track"


def cmd_track(args: argparse.Namespace, config_of: Callable[[argparse.Namespace],
                                                             dict[str, Any]]) -> int:
    if args.every < 1:
        raise ConfigError(f"--every: {args.every} (allowed: an integer >= 1)")
    if args.max_frames is not None and args.max_frames < 1:
        raise ConfigError(f"--max-frames: {args.max_frames} (allowed: an integer >= 1)")
    cfg = config_of(args)
    s = track(cfg, Path(args.out), video=args.video, camera=args.camera, twists=args.twists,
              frame_times=args.frame_times, max_frames=args.max_frames, every=args.every)
    z = ", ".join(f"{v:.4f}" for v in s.get("Z_hat_end", []))
    est = f"  Z_hat(t={s['t_end']:.3f}s) = [{z}] m" if z else "  (no --twists: no depths)"
    print(f"{s['frames']} frames tracked{est}  -> {args.out}/")
    return 0


def _read_column(path: Path, what: str) -> FloatArray:
    if not path.is_file():
        raise ConfigError(f"{what}: no such file {str(path)!r}")
    with open(path, newline="") as fh:
        rd = csv.reader(fh)
        next(rd, None)
        vals = []
        for i, r in enumerate(rd, start=2):
            if not r:
                continue
            try:
                vals.append(float(r[0]))
            except ValueError:
                raise ConfigError(f"{what}: {path}: line {i}: not a time {r[0]!r}") from None
    t = np.array(vals)
    if t.size == 0 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise ConfigError(f"{what}: {path}: times must be finite and increase strictly")
    return t


def _read_twists(path: Path) -> tuple[FloatArray, FloatArray]:
    from .sequence import _increasing, _read_csv

    _, d = _read_csv(path, ["t", "vx", "vy", "vz", "wx", "wy", "wz"])
    _increasing(path, d[:, 0])
    if not np.all(np.isfinite(d[:, 1:])):
        raise ConfigError(f"--twists: {path}: a non-finite twist")
    return d[:, 0].copy(), np.ascontiguousarray(d[:, 1:7])


class _LiveEstimator:
    """The schedule of ``vsasfm estimate``, fed one frame at a time (module docstring)."""

    def __init__(self, est: Any, tm: FloatArray, U: FloatArray, latency: float,
                 every: int) -> None:
        self.est, self.tm, self.U, self.lat, self.every = est, tm, U, latency, every
        self.k = -1  # next motion sample to step (-1: not started)
        self.k_first = 0
        self.pending: list[tuple[int, float, FloatArray]] = []  # (arrival sample, t, s)
        self.rows: list[FloatArray] = []
        self.first: tuple[float, FloatArray] | None = None
        self.used = 0
        self.outside = 0

    def _step_to(self, k_end: int) -> None:
        tm = self.tm
        last = tm.shape[0] - 1
        while self.k < k_end and self.k <= last:
            k = self.k
            sm, delay = None, 0.0
            if k == self.k_first and self.first is not None:
                sm = self.first[1]
            while self.pending and self.pending[0][0] <= k:
                _, tf, s = self.pending.pop(0)
                sm, delay = s, max(0.0, float(tm[k] - tf))
            chi = self.est.update(float(tm[k]), sm, self.U[k], meas_delay=delay)
            if (k - self.k_first) % self.every == 0 or k == last:
                self.rows.append(np.concatenate([[tm[k]], 1.0 / chi, chi]))
            self.k += 1

    def frame(self, tf: float, s: FloatArray) -> FloatArray | None:
        """Take the frame captured at ``tf``; the current estimate (``None`` before the
        estimator starts or for a frame outside the motion's time span)."""
        tm = self.tm
        if not (tf >= tm[0] - 1e-9 and tf + self.lat <= tm[-1] + 1e-9):
            self.outside += 1
            return None
        arrive = int(np.searchsorted(tm, tf + self.lat - 1e-9, side="left"))
        if self.k < 0:
            self.k = self.k_first = int(np.searchsorted(tm, tf - 1e-9, side="left"))
            self.first = (tf, s)
        self._step_to(arrive)  # samples before this frame's arrival can no longer change
        self.pending.append((arrive, tf, s))
        self.used += 1
        return self.est.chi_hat

    def finish(self) -> None:
        if self.k >= 0:
            self._step_to(self.tm.shape[0])


#: The top-level entries of a ``vsasfm track`` output (a sequence folder and the estimates).
TRACK_FILES = ("sequence.toml", "calibration.yaml", "target.toml", "images.csv", "images",
               "twists.csv", "tracked.mp4", "estimates.csv", "config.toml", "summary.json")


def track(cfg: CfgLike, out: Path, video: Path | None = None, camera: int | None = None,
          twists: Path | None = None, frame_times: Path | None = None,
          max_frames: int | None = None, every: int = 10,
          warn: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Track (and estimate) live on ``video`` or ``camera``; write the sequence ``out`` (a
    vsasfm output, kind ``track``: staged and swapped into place complete,
    :func:`vsasfm.outdir.output_folder`; Ctrl-C during the capture ends it and what was
    tracked is written, a second one leaves ``out`` as it was). Returns the summary (also
    ``out/summary.json``)."""
    from ..outdir import output_folder

    with output_folder(out, "track", entries=TRACK_FILES, force_opt=None) as stage:
        return _track_into(stage, cfg, video, camera, twists, frame_times, max_frames, every,
                           warn)


def _track_into(out: Path, cfg: CfgLike, video: Path | None, camera: int | None,
                twists: Path | None, frame_times: Path | None, max_frames: int | None,
                every: int, warn: Callable[[str], None] | None) -> dict[str, Any]:
    import cv2

    from ..estimation.estimator import DepthEstimator
    from ..estimation.observer import ActiveSfMObserver
    from ..sim.scene import build_scene, calibration_of, intrinsics_of
    from ..vision.calibration import Calibration, undistort_pixels, write_opencv_yaml
    from ..vision.tracker import DotTracker, FeatureLostError
    from ..vision.video import VideoWriter

    warn = warn if warn is not None else (lambda m: print(f"vsasfm: warning: {m}",
                                                           file=sys.stderr))
    cfg = typed(cfg)
    if (video is None) == (camera is None):
        raise ConfigError("--video, --camera: give exactly one")
    if video is not None and not Path(video).is_file():
        raise ConfigError(f"--video: no such file {str(video)!r}")
    tm: FloatArray | None = None
    U: FloatArray | None = None
    if twists is not None:
        tm, U = _read_twists(Path(twists))
    ft = _read_column(Path(frame_times), "--frame-times") if frame_times is not None else None
    scene = build_scene(cfg)
    Ki = intrinsics_of(cfg)
    cal = calibration_of(cfg)
    dist = None if cal is None else cal.dist_array
    undistort = cal is not None and cal.distorts and cfg.sensing.undistort
    N = int(scene.points_w.shape[0])
    tags = cfg.scene.target == "apriltag"
    tracker: Any
    if tags:
        from ..vision.apriltag import TagTracker

        tracker = TagTracker(list(cfg.scene.tag_ids))
    else:
        tracker = DotTracker(N)
    s0, _, _ = scene.features(scene.robot.camera_pose(scene.q0))
    if dist is not None:
        from ..core import kernels as K

        sd = np.empty_like(s0)
        K.distort_points_into(np.ascontiguousarray(s0), dist, sd)
        s0 = sd
    uv_expected = Ki.normalized_to_pixel(s0)
    level = cv2.utils.logging.getLogLevel()
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)  # our one line instead
    try:
        cap = cv2.VideoCapture(str(video) if video is not None else int(camera))  # type: ignore[arg-type]
    finally:
        cv2.utils.logging.setLogLevel(level)
    if not cap.isOpened():
        what = f"--video: {video}: cannot be read by OpenCV" if video is not None else \
            f"--camera: camera {camera} cannot be opened"
        raise ConfigError(f"{what} (allowed: a video file OpenCV reads, a camera index)")
    fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0) if video is not None else 0.0
    if video is not None and ft is None and not fps > 0:
        raise ConfigError(f"--video: {video}: the file gives no frame rate (allowed: give "
                          "--frame-times)")
    ob = cfg.observer
    observer = ActiveSfMObserver(alpha=ob.alpha, h_mode=ob.h_mode, h_min=ob.h_min,
                                 h_const=ob.h_const, integrator=ob.integrator)
    latency = float(cfg.sensing.latency_ms) * 1e-3
    live = None
    if tm is not None and U is not None:
        live = _LiveEstimator(DepthEstimator(N, observer, z_hat0=cfg.scene.z_hat0_m), tm, U,
                              latency, every)
    (out / "images").mkdir()
    rows: list[tuple[float, str]] = []
    first_uv: FloatArray | None = None
    writer = VideoWriter(out / "tracked.mp4", fps=fps if fps > 0 else 30.0)
    desired = Ki.normalized_to_pixel(scene.s_star)
    t_start = time.monotonic()
    f = 0
    try:
        while max_frames is None or f < max_frames:
            ok, frame = cap.read()
            if not ok:
                break
            t_cap = time.monotonic() - t_start
            img = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY) if frame.ndim == 3 else frame
            if img.shape != (Ki.height, Ki.width):
                raise ConfigError(f"frame {f}: {img.shape[1]}x{img.shape[0]} px, the camera "
                                  f"of the configuration is {Ki.width}x{Ki.height} (allowed: "
                                  "frames of the calibrated camera)")
            if ft is not None:
                if f >= ft.size:
                    warn(f"--frame-times: {ft.size} times for more frames: the rest is "
                         "not used")
                    break
                t = float(ft[f])
            else:
                t = f / fps if video is not None else t_cap
            try:
                if f == 0:
                    uv = tracker.initialize(img) if tags else tracker.initialize(img,
                                                                                 uv_expected)
                    first_uv = uv.copy()
                else:
                    uv = tracker.track(img)
            except FeatureLostError as exc:
                raise ConfigError(f"frame {f} (t = {t:.4f} s): "
                                  f"{'a tag' if tags else 'a dot'} is lost ({exc})") from None
            except ValueError as exc:
                raise ConfigError(f"frame {f}: cannot identify the {N} points of the target "
                                  f"({exc})") from None
            name = f"images/{f:06d}.png"
            write_image(out / name, img)
            rows.append((t, name))
            s = (undistort_pixels(uv, Ki, dist) if undistort
                 else Ki.pixel_to_normalized(uv))
            text = [f"frame {f}  t={t:.3f}s"]
            if live is not None:
                chi = live.frame(t, np.ascontiguousarray(s))
                if chi is not None:
                    text.append("Z_hat = " + " ".join(f"{1.0 / c:.3f}" for c in chi) + " m")
            writer.add(img, tracked_uv=uv, desired_uv=desired, text=text)
            f += 1
    except KeyboardInterrupt:
        if f == 0:  # nothing tracked yet: an interrupt, the old output stays
            raise
        warn("interrupted: writing what was tracked")
    finally:
        cap.release()
        writer.close()
    if f == 0:
        raise ConfigError(f"{'--video' if video is not None else '--camera'}: no frame could "
                          "be read")
    write_image_index(out, rows)
    write_opencv_yaml(out / "calibration.yaml",
                      cal if cal is not None else Calibration(Ki, (0.0, 0.0, 0.0, 0.0, 0.0)))
    assert first_uv is not None
    tables: dict[str, dict[str, Any]] = {"sequence": {"latency_s": latency},
                                         "features": {"kind": "images", "index": "images.csv"}}
    src = f"video {video}" if video is not None else f"camera {camera}"
    origin = f"from {src}"
    if tm is not None and U is not None:
        _write_csv(out / "twists.csv", ["t", "vx", "vy", "vz", "wx", "wy", "wz"],
                   np.column_stack([tm, U]))
        tables["motion"] = {"kind": "twists", "file": "twists.csv"}
    else:
        origin += ("; no camera motion was given (--twists): add [motion] and its file to run "
                   "vsasfm estimate")
    write_sequence_files(out, cfg, first_uv, tables, _WRITTEN_BY, origin, "the tracked points")
    summ: dict[str, Any] = {"source": src, "frames": f, "n_points": N,
                            "t_first": rows[0][0], "t_last": rows[-1][0]}
    if live is not None:
        live.finish()
        summ.update(frames_used=live.used, frames_outside_motion=live.outside)
        if live.outside:
            warn(f"{live.outside} frame(s) outside the motion's time span were not used")
        if live.rows:
            R = np.array(live.rows)
            _write_csv(out / "estimates.csv", ["t"] + [f"Z_hat{i}" for i in range(N)]
                       + [f"chi_hat{i}" for i in range(N)], R, fmt="%.12g")
            summ.update(t_end=float(R[-1, 0]), Z_hat_end=R[-1, 1:1 + N].tolist())
    write_text_atomic(out / "config.toml", to_toml(cfg.to_dict()))
    write_json(out / "summary.json", summ)
    if not math.isfinite(summ.get("t_end", 0.0)):
        raise ConfigError("track: the estimate became non-finite")
    return summ
