"""Sensing models: what the loop receives as measured features.

Every sensor implements ``measure(tick, wMc, s_true) -> Measurement | None``: it is called
once per control tick with the true camera pose and the exact projections, and returns a
measurement when one *arrives* at this tick.

- :class:`IdealSensor`: exact features every tick, no noise, no latency.
- :class:`CameraSensor`: a camera at ``fps`` (frames captured at integer ticks
  ``ceil(k control_hz / fps)``, exact integer arithmetic, no drifting clock), Gaussian pixel
  noise of std ``noise_px`` through the pinhole intrinsics, delivered ``latency`` ticks after
  capture.
- :class:`ImageSensor` (vision extra): rendered images + dot tracking, one dot per target
  point (or, with ``scene.target = "apriltag"``, the tags detected and their corners
  refined, :mod:`vsasfm.vision.apriltag`).

The image sensor lives here, with the other sensors, rather than in :mod:`vsasfm.vision`: it
is a simulation component built on :class:`FrameSensor`, while ``vision`` (renderer,
tracker, intrinsics) stays a lower library that imports nothing of ``vsasfm.sim``. Its
OpenCV/MuJoCo parts are imported when an image sensor is built, so this module works
without the vision extra.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError, FeatureLost, SensingError
from ..features.points import FloatArray
from ..vision.intrinsics import CameraIntrinsics
from .config import CfgLike, typed


@dataclass(frozen=True)
class Measurement:
    s: FloatArray  # (N, 2) normalized features
    delay_s: float  # age of the measurement at delivery (s)
    frame: int  # frame index (-1 for the ideal sensor)


class Lens:
    """A distorting lens in front of the ideal / camera sensors: ``dc = (k1, k2, p1, p2, k3)``
    and whether the measurements are undistorted (``sensing.undistort``). :meth:`measure` is
    :func:`vsasfm.core.kernels.lens_measure_into`, the step the fused engine runs."""

    def __init__(self, dc: FloatArray, undistort: bool) -> None:
        self.dc = np.ascontiguousarray(dc, dtype=np.float64)
        self.undistort = bool(undistort)

    def measure(self, s: FloatArray, offsets: FloatArray | None = None) -> FloatArray:
        """Distort ``s`` (N, 2), add ``offsets`` (normalized, in the distorted image), undistort
        if :attr:`undistort`; a new array."""
        from ..core import kernels as K

        s = np.ascontiguousarray(s, dtype=np.float64)
        out = np.empty_like(s)
        off = s if offsets is None else np.ascontiguousarray(offsets, dtype=np.float64)
        K.lens_measure(s, off, offsets is not None, self.dc, self.undistort, out)
        return out

    def distort(self, s: FloatArray) -> FloatArray:
        """The distorted normalized points of ``s`` (N, 2) (:func:`kernels.distort_pt`)."""
        from ..core import kernels as K

        s = np.ascontiguousarray(s, dtype=np.float64)
        out = np.empty_like(s)
        K.distort_points_into(s, self.dc, out)
        return out

    def undistort_pixels(self, uv: FloatArray, intrinsics: CameraIntrinsics) -> FloatArray:
        """Normalized undistorted points of distorted pixels ``uv`` (N, 2):
        ``cv2.undistortPoints`` iterated to convergence (its default, 5 fixed-point
        iterations, leaves ~0.01 px near the corners of a k1 = -0.28 lens)."""
        from ..vision.calibration import undistort_pixels

        return undistort_pixels(uv, intrinsics, self.dc)



class IdealSensor:
    """Exact features at every control tick (``s_true`` itself: the engines pass a fresh
    array each tick and never modify it); through ``lens`` when the camera has one."""

    def __init__(self, lens: Lens | None = None) -> None:
        self.lens = lens

    def measure(self, tick: int, wMc: FloatArray, s_true: FloatArray) -> Measurement | None:
        if self.lens is not None:
            return Measurement(self.lens.measure(s_true), 0.0, -1)
        return Measurement(s_true, 0.0, -1)


class FrameSensor:
    """Base of the frame-based sensors: the capture schedule and the latency queue.

    Frames are captured at the integer ticks ``ceil(k control_hz / fps)`` (exact rational
    arithmetic, no drifting clock); each is delivered ``latency_ticks`` later. Subclasses
    implement :meth:`capture` (the features seen in frame ``k``).
    """

    def __init__(self, control_hz: int, fps: float, latency_ticks: int) -> None:
        self.control_hz = int(control_hz)
        self.fps = Fraction(fps).limit_denominator(10_000)
        self.latency_ticks = int(latency_ticks)
        self._next_frame = 0
        self._queue: deque[tuple[int, Measurement]] = deque()

    def capture_tick(self, k: int) -> int:
        """Control tick of the k-th frame capture: ``ceil(k control_hz / fps)`` (exact)."""
        r = Fraction(k * self.control_hz) / self.fps
        return -((-r.numerator) // r.denominator)

    def capture(self, frame: int, wMc: FloatArray, s_true: FloatArray) -> FloatArray:
        raise NotImplementedError

    def measure(self, tick: int, wMc: FloatArray, s_true: FloatArray) -> Measurement | None:
        while self.capture_tick(self._next_frame) <= tick:
            s = self.capture(self._next_frame, wMc, s_true)
            m = Measurement(s, self.latency_ticks / self.control_hz, self._next_frame)
            self._queue.append((tick + self.latency_ticks, m))
            self._next_frame += 1
        out = None
        while self._queue and self._queue[0][0] <= tick:
            out = self._queue.popleft()[1]
        return out


class CameraSensor(FrameSensor):
    """Projected features at the camera rate with pixel noise and latency."""

    def __init__(
        self,
        intrinsics: CameraIntrinsics,
        control_hz: int,
        fps: float,
        noise_px: float,
        latency_ticks: int,
        rng: np.random.Generator,
        lens: Lens | None = None,
    ) -> None:
        super().__init__(control_hz, fps, latency_ticks)
        self.K = intrinsics
        self.noise_px = float(noise_px)
        self.rng = rng
        self.lens = lens

    def capture(self, frame: int, wMc: FloatArray, s_true: FloatArray) -> FloatArray:
        if self.lens is not None:  # the noise is in the (distorted) image
            off = None
            if self.noise_px > 0.0:
                n = self.rng.standard_normal(s_true.shape) * self.noise_px
                off = np.empty_like(n)
                off[:, 0] = n[:, 0] / self.K.px
                off[:, 1] = n[:, 1] / self.K.py
            return self.lens.measure(s_true, off)
        s = s_true.copy()
        if self.noise_px > 0.0:
            n = self.rng.standard_normal(s.shape) * self.noise_px
            s[:, 0] += n[:, 0] / self.K.px
            s[:, 1] += n[:, 1] / self.K.py
        return s


class ImageSensor(FrameSensor):
    """Image sensing in the loop: MuJoCo renders the camera's view, OpenCV tracks the dots.

    At each camera frame (same integer schedule as :class:`CameraSensor`) it renders the
    image seen from the true camera pose (one dark disk per target point,
    ``scene.points_o``, see :class:`vsasfm.vision.render.TargetRenderer`), tracks the N dots
    (identified at the first frame by matching the detections to the projections of the
    target points, i.e. by geometry; search windows after), converts the centroids to
    normalized coordinates with the intrinsics, and delivers them after the latency.

    With ``scene.target = "apriltag"`` the renderer draws the tags' textures and
    :class:`vsasfm.vision.apriltag.TagTracker` detects them in every frame: each corner is
    identified by its tag id and corner index (no matching by geometry), a tag missing
    from the first frame is a :class:`vsasfm.errors.SensingError`, a tag lost later ends the
    run with ``feature_lost`` like a lost dot.

    It records, per frame, the distance in pixels between each tracked centroid and the
    exact projection of the disk centre (the centroid of a projected disk is not the
    projection of its centre: perspective shifts it), reported by :meth:`stats`. A lost dot
    raises :class:`vsasfm.errors.FeatureLost` with the frame number; the simulator then ends
    the run with ``end_reason = "feature_lost"`` and keeps everything up to it.
    """

    def __init__(self, cfg: CfgLike, scene: Any, intrinsics: CameraIntrinsics,
                 latency_ticks: int, rng: np.random.Generator,
                 video_path: str | Path | None = None,
                 frame_hook: Callable[[int, int, Any], None] | None = None) -> None:
        cfg = typed(cfg)
        from ..vision.render import TargetRenderer
        from ..vision.tracker import DotTracker
        from .scene import lens_of

        se = cfg.sensing
        super().__init__(int(cfg.run.control_hz), se.fps, latency_ticks)
        self.K = intrinsics
        #: ``frame_hook(frame, capture_tick, image)``: sees every rendered image (recording)
        self.frame_hook = frame_hook
        lens = lens_of(cfg)
        #: a distorting lens (``sensing.calibration``): images are distorted, the tracked
        #: centroids undistorted by ``cv2.undistortPoints`` when ``sensing.undistort`` (not
        #: ``lens``: the engines start image runs on the exact pinhole features)
        self.image_lens = None if lens is None else Lens(*lens)
        pts = np.asarray(scene.points_o, dtype=np.float64)
        self.scene_wMo = scene.wMo
        self.tags = cfg.scene.target == "apriltag"
        self.tracker: Any
        dist = None if lens is None else lens[0]
        if self.tags:
            self.renderer, self.tracker = self._tag_target(cfg, pts, rng, dist)
        else:
            try:
                self.renderer = TargetRenderer(intrinsics, scene.wMo,
                                               half_side=0.5 * cfg.scene.side_m,
                                               points_o=pts, noise_std=se.image_noise,
                                               blur_sigma=se.blur_px, rng=rng,
                                               distortion=dist)
            except ValueError as exc:  # overlapping dots: the target cannot be drawn
                key = "scene.points_m" if cfg.scene.target == "points" else "scene"
                raise ConfigError(f"{key}: cannot draw the target for sensing.mode='image' "
                                  f"({exc}); allowed: dot centres more than 2 dot radii "
                                  "apart") from None
            self.tracker = DotTracker(pts.shape[0])
        self.scene = scene
        self.errors_px: list[FloatArray] = []  # per frame (N,) |tracked - projected centre|
        self.errors_disk_px: list[FloatArray] = []  # per frame |tracked - disk's centroid|
        self.status_text = ""
        self.desired_uv = intrinsics.normalized_to_pixel(
            scene.s_star if self.image_lens is None else self.image_lens.distort(scene.s_star))
        self.video = None
        if video_path is not None:
            from ..vision.video import VideoWriter

            self.video = VideoWriter(video_path, fps=float(se.fps),
                                     snapshot_frames=(0, 30, 90, 150, -1))

    def _tag_target(self, cfg: Any, pts: FloatArray, rng: np.random.Generator,
                    distortion: Any = None) -> tuple[Any, Any]:
        """Renderer and tracker of an AprilTag target (:mod:`vsasfm.vision.apriltag`)."""
        from ..vision.apriltag import TagLens, TagTracker, tag_textures, texels_per_cell_for
        from ..vision.render import TargetRenderer
        from ..vision.tags import TAG_CELLS, board_spacing

        sc, se = cfg.scene, cfg.sensing
        spacing = board_spacing(sc.tag_size_m, sc.tag_spacing_m)
        cell_px = sc.tag_size_m / TAG_CELLS * min(self.K.px, self.K.py) / sc.z_star_m
        patches = tag_textures(sc.tag_ids, sc.tag_size_m, spacing,
                               texels_per_cell_for(cell_px))
        renderer = TargetRenderer(self.K, self.scene_wMo, points_o=pts, patches=patches,
                                  noise_std=se.image_noise, blur_sigma=se.blur_px, rng=rng,
                                  distortion=distortion)
        lens = None if distortion is None else TagLens(self.K, distortion)
        return renderer, TagTracker(sc.tag_ids, lens=lens)

    def capture(self, frame: int, wMc: FloatArray, s_true: FloatArray) -> FloatArray:
        """Render frame ``frame`` from ``wMc``, track the dots (or detect the tags);
        normalized features (N, 2).

        Raises :class:`vsasfm.errors.FeatureLost` when a dot is lost, and
        :class:`vsasfm.errors.SensingError` when, at the first frame, the dots cannot all be
        found and identified.
        """
        from ..vision.tracker import FeatureLostError

        img = self.renderer.render(wMc)
        if self.frame_hook is not None:
            self.frame_hook(frame, self.capture_tick(frame), img)
        exact_uv = self.K.normalized_to_pixel(s_true)
        lens = self.image_lens
        seen_uv = exact_uv if lens is None else self.K.normalized_to_pixel(lens.distort(s_true))
        what = "tag" if self.tags else "dot"
        try:
            if frame == 0:
                uv = (self.tracker.initialize(img) if self.tags
                      else self.tracker.initialize(img, seen_uv))
            else:
                uv = self.tracker.track(img)
        except FeatureLostError as exc:
            if frame == 0:  # a tag not found in the first image
                quads = seen_uv.reshape(-1, 4, 2)
                side = float(np.linalg.norm(quads - np.roll(quads, 1, axis=1), axis=2).min())
                raise SensingError(f"image sensing: cannot initialize the tag tracker on the "
                                   f"first frame ({exc}); the shortest tag side there is "
                                   f"{side:.3g} px, {side / 8:.2g} px per cell (allowed: "
                                   "scene.tag_size_m, scene.z_star_m and "
                                   "scene.init_translation_m that show each tag large "
                                   "enough to be decoded)") from None
            if self.video is not None:
                self.video.add(img, tracked_uv=None, desired_uv=self.desired_uv,
                               text=[f"frame {frame}: {what} lost", self.status_text])
            raise FeatureLost(frame, str(exc)) from None
        except ValueError as exc:  # no dots, or the wrong number, in the first image
            raise SensingError(
                f"image sensing: cannot initialize the dot tracker on the first frame ({exc})"
            ) from None
        if lens is None:
            s = self.K.pixel_to_normalized(uv)
            uv_p = uv
        else:
            s = lens.undistort_pixels(uv, self.K) if lens.undistort \
                else self.K.pixel_to_normalized(uv)
            uv_p = self.K.normalized_to_pixel(s)  # in the pinhole image
        err = np.linalg.norm(uv_p - exact_uv, axis=1)
        self.errors_px.append(err)
        # a tag corner is a point: its exact image is its projection (a disk's centroid is
        # not the projection of its centre)
        self.errors_disk_px.append(err if self.tags else np.linalg.norm(
            uv_p - self.renderer.expected_centroids(wMc), axis=1))
        if self.video is not None:
            self.video.add(img, tracked_uv=uv, desired_uv=self.desired_uv,
                           text=[f"frame {frame}  {self.status_text}"])
        return s

    def stats(self) -> dict[str, Any]:
        """Distances (px, in the pinhole image: undistorted centroids with a lens; without
        correction, the distorted ones taken as pinhole) of the tracked centroids to the
        projections of the dot centres
        (``centroid_err_*``: what the loop sees as measurement error, perspective bias
        included) and to the exact centroids of the projected disks (``tracker_err_*``: the
        tracker's own accuracy). For an AprilTag target both are the distances of the
        detected corners to their exact projections, plus ``corner_err_median_px`` (over
        every corner of every frame) and ``full_frame_searches`` (frames where the predicted
        crop did not contain every tag)."""
        if not self.errors_px:
            return {"centroid_err_mean_px": None, "centroid_err_max_px": None, "frames": 0}
        e = np.concatenate(self.errors_px)
        d = np.concatenate(self.errors_disk_px)
        out = {"centroid_err_mean_px": float(e.mean()), "centroid_err_max_px": float(e.max()),
               "tracker_err_mean_px": float(d.mean()), "tracker_err_max_px": float(d.max()),
               "frames": len(self.errors_px)}
        if self.tags:  # corners vs their exact projections, over the whole run
            out["corner_err_median_px"] = float(np.median(e))
            out["full_frame_searches"] = int(self.tracker.full_frame_searches)
        return out

    def close(self) -> None:
        if self.video is not None:
            self.video.close()
            self.video = None
        self.renderer.close()
