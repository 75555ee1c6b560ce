"""Sensing models: what the loop receives as measured features.

Every sensor implements ``measure(tick, wMc, s_true) -> Measurement | None``: it is called
once per control tick with the true camera pose and the exact projections, and returns a
measurement when one *arrives* at this tick.

- :class:`IdealSensor`: exact features every tick, no noise, no latency.
- :class:`CameraSensor`: a camera at ``fps`` (frames captured at integer ticks
  ``ceil(k control_hz / fps)``, exact integer arithmetic, no drifting clock), Gaussian pixel
  noise of std ``noise_px`` through the pinhole intrinsics, delivered ``latency`` ticks after
  capture.
- :class:`vsasfm.vision.sensor.ImageSensor` (vision extra): rendered images + dot tracking.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from ..features.points import FloatArray
from ..vision.intrinsics import CameraIntrinsics


@dataclass(frozen=True)
class Measurement:
    s: FloatArray  # (N, 2) normalized features
    delay_s: float  # age of the measurement at delivery (s)
    frame: int  # frame index (-1 for the ideal sensor)


class IdealSensor:
    """Exact features at every control tick."""

    def __init__(self) -> None:
        pass

    def measure(self, tick: int, wMc: FloatArray, s_true: FloatArray) -> Measurement | None:
        return Measurement(s_true.copy(), 0.0, -1)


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
    ) -> None:
        super().__init__(control_hz, fps, latency_ticks)
        self.K = intrinsics
        self.noise_px = float(noise_px)
        self.rng = rng

    def capture(self, frame: int, wMc: FloatArray, s_true: FloatArray) -> FloatArray:
        s = s_true.copy()
        if self.noise_px > 0.0:
            n = self.rng.standard_normal(s.shape) * self.noise_px
            s[:, 0] += n[:, 0] / self.K.px
            s[:, 1] += n[:, 1] / self.K.py
        return s
