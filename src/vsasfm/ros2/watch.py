"""A bystander on the bus: records what a ``vsasfm node`` publishes (its state, status and
commands, with the wall time each arrived) and publishes ``~/enable``. The tests, the
benchmark and a user's own checks use it."""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from . import msgs as M
from .dds import Bus


@dataclass
class Record:
    """``(arrival wall time, message)`` lists, appended by the watch's thread."""

    state: list[tuple[float, list[float]]] = field(default_factory=list)
    status: list[tuple[float, Any]] = field(default_factory=list)
    commands: list[tuple[float, list[float]]] = field(default_factory=list)
    camera_info: list[tuple[float, float]] = field(default_factory=list)  # (arrival, stamp)


class NodeWatch:
    """Subscribes ``node``'s ``~/state``, ``~/status``, its command topic and the camera_info
    topic on ``domain_id``; :meth:`enable` publishes on ``~/enable``."""

    def __init__(self, domain_id: int, node: str = "vsasfm",
                 command_topic: str = "/forward_velocity_controller/commands",
                 camera_info_topic: str = "/camera/camera_info") -> None:
        self.bus = Bus(domain_id, node)
        self._rd = {"state": self.bus.reader("~/state", M.Float64MultiArray),
                    "status": self.bus.reader("~/status", M.DiagnosticArray),
                    "commands": self.bus.reader(command_topic, M.Float64MultiArray),
                    "camera_info": self.bus.reader(camera_info_topic, M.CameraInfo,
                                                   "sensor_data")}
        self._en = self.bus.writer("~/enable", M.Bool)
        self.rec = Record()
        self._stop = threading.Event()
        self._th = threading.Thread(target=self._run, daemon=True)
        self._th.start()

    def _run(self) -> None:
        r = self.rec
        while not self._stop.wait(0.002):
            now = time.time()
            for m in self._rd["commands"].take(N=100):
                if isinstance(m, M.Float64MultiArray):
                    r.commands.append((now, list(m.data)))
            for m in self._rd["state"].take(N=100):
                if isinstance(m, M.Float64MultiArray):
                    r.state.append((now, list(m.data)))
            for m in self._rd["status"].take(N=100):
                if isinstance(m, M.DiagnosticArray):
                    r.status.append((now, m))
            for m in self._rd["camera_info"].take(N=100):
                if isinstance(m, M.CameraInfo):
                    r.camera_info.append((now, M.time_of(m.header.stamp)))

    def enable(self, on: bool = True) -> None:
        self._en.write(M.Bool(data=on))

    def wait_for(self, pred: Any, timeout: float, poll: float = 0.05) -> bool:
        """Wait until ``pred()`` is true (``False`` after ``timeout`` seconds)."""
        end = time.time() + timeout
        while time.time() < end:
            if pred():
                return True
            time.sleep(poll)
        return bool(pred())

    def last_state(self) -> list[float] | None:
        return self.rec.state[-1][1] if self.rec.state else None

    def servoing(self) -> bool:
        s = self.last_state()
        return s is not None and math.isfinite(s[1]) and s[6] == 0.0 and s[5] == 1.0

    def status_message(self) -> str:
        return self.rec.status[-1][1].status[0].message if self.rec.status else ""

    def status_value(self, key: str) -> str:
        if not self.rec.status:
            return ""
        for kv in self.rec.status[-1][1].status[0].values:
            if kv.key == key:
                return kv.value
        return ""

    def close(self) -> None:
        self._stop.set()
        self._th.join(timeout=1.0)
        self.bus.close()
