"""``vsasfm sim-node``: the simulator as the robot and the camera, on the topics of a real one.

It publishes what a camera driver and a ros2_control arm publish: rendered images
(``sensor_msgs/Image`` mono8 at ``sensing.fps``, or with ``node.compressed`` JPEG
``CompressedImage`` on ``image_topic/compressed``, stamped at capture and sent
``sensing.latency_ms`` later, as a driver's exposure-to-publish delay), ``camera_info``
with each image, and ``joint_states`` at ``node.sim_joint_hz``; and it integrates the
commands it receives (``Float64MultiArray`` joint velocities, or with ``node.output =
"twist"`` a ``TwistStamped`` camera twist) with the kinematic or MuJoCo plant of
``robot.plant``, in real time, holding each command until the next (a forward command
controller). ``vsasfm node`` pointed at it runs the paper's experiment over DDS; pointed at a
real robot, nothing changes but the topic names.

Faults to rehearse the node's stops (``--fault KIND:START[:DURATION]``, seconds from the
start): ``images`` (no images: a camera unplugged), ``joints`` (no joint states), ``stamp``
(one image whose stamp is not a time), ``leave`` (the target slides sideways at 1.5 m/s,
faster than the servo follows, until a feature leaves the image), ``badsize`` (one joint
state with a missing joint and one image whose data is too short), ``wrongtype`` (a
publisher of another type on the joint states topic).

A command of the wrong size or with a non-finite value is ignored and reported (stderr).
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..sim.config import CfgLike, typed
from . import msgs as M
from .dds import Bus
from .safety import default_joint_names

__all__ = ["FAULT_KINDS", "Fault", "SimNode", "parse_fault"]

FAULT_KINDS = ("images", "joints", "stamp", "leave", "badsize", "wrongtype")


@dataclass(frozen=True)
class Fault:
    kind: str
    start: float
    duration: float

    def active(self, t: float) -> bool:
        return self.start <= t < self.start + self.duration


def parse_fault(text: str) -> Fault:
    """``KIND:START[:DURATION]`` (seconds); a :class:`ConfigError` naming ``--fault``."""
    parts = text.split(":")
    ok = 2 <= len(parts) <= 3 and parts[0] in FAULT_KINDS
    try:
        start = float(parts[1]) if ok else math.nan
        dur = float(parts[2]) if ok and len(parts) == 3 else math.inf
    except ValueError:
        ok = False
    if not ok or not (start >= 0 and dur > 0) or not math.isfinite(start):
        raise ConfigError(f"--fault: {text!r} (allowed: KIND:START[:DURATION] with KIND one of "
                          f"{', '.join(FAULT_KINDS)}, START >= 0 and DURATION > 0 seconds)")
    return Fault(parts[0], start, dur)


class SimNode:
    """The robot and camera of ``vsasfm sim-node`` (see the module docstring)."""

    def __init__(self, cfg: CfgLike, faults: list[Fault] | None = None,
                 log: Callable[[str], None] | None = None,
                 on_frame: Callable[[float], None] | None = None) -> None:
        from ..sim.engines.setup import make_plant
        from ..sim.scene import build_scene, intrinsics_of
        from ..sim.sensing import ImageSensor

        cfg = typed(cfg)
        self.cfg = cfg
        self.nd = cfg.node
        self.log = log if log is not None else (lambda m: print(f"vsasfm sim-node: {m}",
                                                                 file=sys.stderr, flush=True))
        self.faults = list(faults or [])
        self.on_frame = on_frame
        self.scene = build_scene(cfg)
        self.robot = self.scene.robot
        self.twist = self.nd.output == "twist"
        if self.twist and self.robot.name != "free":
            raise ConfigError("node.output: 'twist' goes with robot.name = 'free'")
        from .node import check_node_topics

        check_node_topics(self.nd, sim=True)
        self.n = int(self.robot.n_dof)
        self.names = list(default_joint_names(self.robot, self.nd.joint_names))
        if not self.twist and len(self.names) != self.n:
            raise ConfigError(f"node.joint_names: {len(self.names)} names for the robot's "
                              f"{self.n} joints")
        self.plant = make_plant(cfg, self.scene)
        self.K = intrinsics_of(cfg)
        # the renderer's OpenGL context belongs to the thread that makes it: the camera
        # thread (this one is checked here, so that a configuration error shows at once)
        self._make_sensor = lambda: ImageSensor(cfg, self.scene, self.K, 0,
                                                np.random.default_rng(cfg.run.seed))
        self._make_sensor().close()
        self.plant.step(0.0)  # compiled kinematics warmed before the clock starts
        self.robot.camera_pose(self.plant.q)
        self.sensor: Any = None
        self.latency = float(cfg.sensing.latency_ms) * 1e-3
        self.fps = float(cfg.sensing.fps)
        self._lock = threading.Lock()
        self._q = np.asarray(self.plant.q, dtype=np.float64).copy()
        self._cmd = np.zeros(self.n)
        self._stop = threading.Event()
        self._go = threading.Event()
        self._threads: list[threading.Thread] = []
        self.t0 = 0.0
        self.frames = 0
        self.commands = 0
        self.rejected = 0
        self._done_once: set[int] = set()
        self._reported: set[str] = set()
        from ..sim.scene import calibration_of

        cal = calibration_of(cfg)
        self.dist = [0.0] * 5 if cal is None else [float(x) for x in cal.dist_array]

    # ------------------------------------------------------------------ setup
    def start(self) -> None:
        nd = self.nd
        self.bus = bus = Bus(nd.domain_id, "vsasfm_sim")
        if nd.compressed:  # as image_transport's compressed publisher: JPEG
            self._img_wr = bus.writer(nd.image_topic + "/compressed", M.CompressedImage,
                                      nd.image_qos)
        else:
            self._img_wr = bus.writer(nd.image_topic, M.Image, nd.image_qos)
        self._info_wr = bus.writer(nd.camera_info_topic, M.CameraInfo, "sensor_data")
        self._js_wr = bus.writer(nd.joint_states_topic, M.JointState, "sensor_data")
        if self.twist:
            self._cmd_rd = bus.reader(nd.twist_topic, M.TwistStamped, nd.command_qos)
        else:
            self._cmd_rd = bus.reader(nd.command_topic, M.Float64MultiArray, nd.command_qos)
        self._ready = threading.Event()
        cam = threading.Thread(target=self._camera_loop, name="vsasfm-sim-camera", daemon=True)
        cam.start()
        self._threads.append(cam)
        if not self._ready.wait(120.0):  # the renderer is up and warm before the clock starts
            self._stop.set()
            raise RuntimeError("sim-node: the renderer did not start within 120 s")
        sys.setswitchinterval(5e-4)  # the camera thread is not kept waiting for the GIL
        self.t0 = time.monotonic()
        self._go.set()
        th = threading.Thread(target=self._plant_loop, name="vsasfm-sim-plant", daemon=True)
        th.start()
        self._threads.append(th)
        self.log(f"up: domain {nd.domain_id}, {self.robot.name} ({self.cfg.robot.plant} plant), "
                 f"camera {self.K.width}x{self.K.height} at {self.fps:g} fps on "
                 f"{nd.image_topic}, joint_states at {nd.sim_joint_hz:g} Hz")

    def stop(self) -> None:
        self._stop.set()
        for th in self._threads:
            th.join(timeout=2.0)
        self._threads.clear()

    def spin(self, duration: float | None = None) -> None:
        self.start()
        try:
            end = math.inf if duration is None else time.monotonic() + duration
            while not self._stop.wait(0.2) and time.monotonic() < end:
                pass
        finally:
            self.stop()

    def _fault(self, kind: str, t: float) -> Fault | None:
        for f in self.faults:
            if f.kind == kind and f.active(t):
                return f
        return None

    def _once(self, f: Fault) -> bool:
        """True the first time a one-shot fault fires."""
        if id(f) in self._done_once:
            return False
        self._done_once.add(id(f))
        return True

    def _reject(self, why: str) -> None:
        self.rejected += 1
        if why not in self._reported:
            self._reported.add(why)
            self.log(f"ignored a command: {why}")

    @property
    def q(self) -> np.ndarray:
        with self._lock:
            return self._q.copy()

    # ------------------------------------------------------------------ the plant
    def _take_commands(self) -> None:
        for m in self._cmd_rd.take(N=20):
            if self.twist:
                if not isinstance(m, M.TwistStamped):
                    continue
                v = np.array([m.twist.linear.x, m.twist.linear.y, m.twist.linear.z,
                              m.twist.angular.x, m.twist.angular.y, m.twist.angular.z])
            else:
                if not isinstance(m, M.Float64MultiArray):
                    continue
                v = np.asarray(m.data, dtype=np.float64)
                if v.shape != (self.n,):
                    self._reject(f"data: {v.size} values (the robot has {self.n} joints)")
                    continue
            if not np.all(np.isfinite(v)):
                self._reject("data: non-finite value")
                continue
            self._cmd = v
            self.plant.command(v)
            self.commands += 1

    #: the plant's integration rate (Hz): it integrates over the measured elapsed time, so a
    #: late step only samples the held command later
    PLANT_HZ = 250.0

    def _plant_loop(self) -> None:
        dt = 1.0 / self.PLANT_HZ
        js_every = max(1, int(round(self.PLANT_HZ / self.nd.sim_joint_hz)))
        k = 0
        last = time.monotonic()
        t0 = self.t0
        while not self._stop.is_set():
            deadline = t0 + k * dt
            now = time.monotonic()
            if now < deadline:
                time.sleep(deadline - now)
                now = time.monotonic()
            else:  # behind: skip the missed slots (never a busy catch-up holding the GIL)
                k = int((now - t0) / dt)
                time.sleep(1e-4)
            self._take_commands()
            step = min(now - last, 1.0)  # the elapsed time (a stall: the robot moved on)
            last = now
            if step > 0:
                q = np.asarray(self.plant.step(step), dtype=np.float64)
                with self._lock:
                    self._q = q.copy()
            t = now - self.t0
            if (k % js_every == 0 and not self.twist  # a free camera has no joints
                    and self._fault("joints", t) is None):
                self._publish_joints(t)
            k += 1

    def _publish_joints(self, t: float) -> None:
        q = self.q
        qd = np.asarray(getattr(self.plant, "q_dot", self._cmd), dtype=np.float64)
        names = self.names
        bad = self._fault("badsize", t)
        if bad is not None and self._once(bad):
            names = names[:-1]  # a joint missing (and one value short)
            q, qd = q[:-1], qd[:-1]
        wt = self._fault("wrongtype", t)
        if wt is not None and self._once(wt):
            self._wrong_type_publisher()
        n = len(names)
        self._js_wr.write(M.JointState(header=M.Header(stamp=M.stamp_of(time.time())),
                                       name=names, position=[float(x) for x in q[:n]],
                                       velocity=[float(x) for x in qd[:n]], effort=[]))

    def _wrong_type_publisher(self) -> None:
        """A second participant writing ``std_msgs/Float64MultiArray`` on the joint states
        topic (a misconfigured driver)."""
        bus = Bus(self.nd.domain_id, "vsasfm_sim_wrong")
        self._wrong = (bus, bus.writer(self.nd.joint_states_topic, M.Float64MultiArray,
                                       "sensor_data"))
        for _ in range(3):
            self._wrong[1].write(M.Float64MultiArray(data=[0.0] * self.n))
        self.log("fault: a Float64MultiArray publisher on the joint states topic")

    # ------------------------------------------------------------------ the camera
    def _camera_loop(self) -> None:
        self.sensor = self._make_sensor()
        self.renderer = self.sensor.renderer
        try:
            for _ in range(3):  # the first renders of a context are slow
                self.renderer.render(self.robot.camera_pose(self.q))
            self._ready.set()
            self._go.wait()
            self._frames()
        finally:
            self.sensor.close()

    def _frames(self) -> None:
        period = 1.0 / self.fps
        f = 0
        K = self.K
        info = M.CameraInfo(height=K.height, width=K.width, distortion_model="plumb_bob",
                            d=self.dist, k=[K.px, 0.0, K.u0, 0.0, K.py, K.v0, 0.0, 0.0, 1.0],
                            r=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                            p=[K.px, 0.0, K.u0, 0.0, 0.0, K.py, K.v0, 0.0, 0.0, 0.0, 1.0, 0.0])
        wMo0 = np.array(self.scene.wMo, dtype=np.float64)
        while not self._stop.is_set():
            cap = self.t0 + f * period
            now = time.monotonic()
            if now < cap:
                time.sleep(cap - now)
            elif now - cap > 0.5:  # far behind (suspended): skip ahead
                f = int((now - self.t0) / period) + 1
                continue
            t = time.monotonic() - self.t0
            stamp = time.time()
            lv = self._fault("leave", t)
            if lv is not None:  # the target slides along the world x axis at 1.5 m/s
                wMo = wMo0.copy()
                wMo[0, 3] += 1.5 * (t - lv.start)
                self.renderer.set_target_pose(wMo)
            img = self.renderer.render(self.robot.camera_pose(self.q))
            f += 1
            if self._fault("images", t) is not None:
                continue
            wait = cap + self.latency - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            msg = M.image_message(img, stamp, "camera")
            st = self._fault("stamp", t)
            if st is not None and self._once(st):
                msg.header.stamp = M.Time(sec=int(stamp), nanosec=2_000_000_000)
            bad = self._fault("badsize", t)
            if bad is not None and id(bad) not in getattr(self, "_bad_img", set()):
                self._bad_img = {id(bad)}
                msg.data = msg.data[:-K.width]
            info.header = M.Header(stamp=msg.header.stamp, frame_id="camera")
            self._info_wr.write(info)
            self._img_wr.write(self._compress(msg, img) if self.nd.compressed else msg)
            self.frames += 1
            if self.on_frame is not None:
                self.on_frame(stamp)


    @staticmethod
    def _compress(msg: M.Image, img: np.ndarray) -> M.CompressedImage:
        """``msg`` as a JPEG ``CompressedImage`` (quality 95; a ``badsize`` fault's short
        data stays short: an undecodable payload)."""
        import cv2

        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 95])
        data = buf.tobytes()
        if len(msg.data) != img.size:
            data = data[:len(data) // 4]
        return M.CompressedImage(header=msg.header, format="mono8; jpeg compressed mono8",
                                 data=data)


def run_sim_node(cfg: Any, faults: list[Fault], duration: float | None) -> int:
    node = SimNode(cfg, faults)
    try:
        node.spin(duration)
    except KeyboardInterrupt:
        node.log("interrupted")
        return 130
    return 0
