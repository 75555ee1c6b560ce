"""``vsasfm node``: IBVS + active SfM as a ROS 2 node on DDS, at 1 kHz, with safety stops.

Subscribes the camera (``sensor_msgs/Image`` or ``CompressedImage``, ``CameraInfo``) and the
robot (``sensor_msgs/JointState``, matched by joint name to the configured robot); tracks
the target (dots, or AprilTag corners identified by id); runs :class:`vsasfm.loop.ServoLoop`
(observer [P] Eq. (2), law (9)/(10), command integration) on its own 1 kHz clock; publishes
the joint velocity command (``std_msgs/Float64MultiArray``, ros2_control's forward command
controller) or the camera twist (``geometry_msgs/TwistStamped``, MoveIt Servo) at
``node.command_hz``, and its state on ``~/status`` and ``~/state``.

Threads (the 1 kHz loop is in-process: DDS round trips from Python cost milliseconds):

- the *tick* thread, at ``run.control_hz``: takes the joint states and ``~/enable``, picks
  up the latest tracked frame, checks the stops, ticks the loop (between frames the loop
  predicts the features, [P] Sec. IV; a frame is moved forward over its age, the time from
  its header stamp to the tick that uses it) and publishes the current command every
  ``1 / command_hz`` seconds of its clock (not every N ticks: a late tick does not lower the
  rate; a slot missed by up to two periods is caught up by the next tick, beyond that slots
  are skipped rather than sent in a burst);
- the *image* thread: takes the newest image (older ones queued behind it are dropped and
  counted), decodes and tracks it, converts the pixels to normalized (undistorted)
  coordinates with the camera_info intrinsics, and hands the features to the tick thread;
- the *status* thread, at ``node.status_hz``: camera_info, ``~/status``, ``~/state``, and
  a watch of the discovered publishers: one of another type on a subscribed topic (DDS
  does not deliver its messages) is reported.

Stops (:mod:`vsasfm.ros2.safety`): no valid image for ``node.image_timeout_s``, no joint
state for ``node.joint_timeout_s``, an image stamp that is not a time or is older than
``node.max_image_age_s``, a feature lost or leaving the image (``sensing.margin_px``), a
non-finite value (joint state, loop output), a joint limit that braking could no longer
avoid, ``~/enable`` false. The command then ramps to zero within the acceleration limits,
the reason is published and logged, the node stays up, and ``true`` on ``~/enable``
resumes: the tracker re-identifies the target and the loop restarts from rest with the
depth estimate it had. A message that cannot be used (wrong size, missing joints, an
unknown image encoding) is ignored, counted, and reported on ``~/status``; it does not
count as a message for the timeouts.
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

from ..errors import ConfigError, NumericalFault
from ..features.points import FloatArray
from ..sim.config import CfgLike, typed
from . import msgs as M
from .dds import Bus, dds_topic
from .safety import BrakeRamp, JointMatcher, clip_to_limits, default_joint_names, limit_ahead

__all__ = ["NodeStats", "ServoNode", "check_node_config"]


def check_node_config(cfg: CfgLike) -> None:
    """Cross-key checks of ``node.*`` (a :class:`ConfigError` naming the key)."""
    cfg = typed(cfg)
    nd, run = cfg.node, cfg.run
    if run.control_hz % nd.command_hz:
        raise ConfigError(f"node.command_hz: must divide run.control_hz = {run.control_hz} "
                          f"(got {nd.command_hz})")
    if nd.output == "twist" and cfg.robot.name != "free":
        raise ConfigError("node.output: 'twist' (the camera twist for MoveIt Servo) goes with "
                          f"robot.name = 'free' (got {cfg.robot.name!r}; allowed with it: "
                          "'joints')")
    if cfg.sensing.mode == "ideal":
        raise ConfigError("sensing.mode: the node measures features from images; 'ideal' "
                          "has none (allowed: 'camera' or 'image': the same for the node)")


@dataclass
class NodeStats:
    """Counters and timings a benchmark or a test reads (the tick thread writes them)."""

    ticks: int = 0
    late_max_s: float = 0.0
    busy_s: float = 0.0  # time spent in the ticks (their work, not the sleeps)
    cost_max_s: float = 0.0
    commands: int = 0
    images: int = 0  # images taken from DDS
    frames: int = 0  # images tracked and handed to the loop
    frames_dropped: int = 0
    rejected: int = 0


class _Frame:
    __slots__ = ("s", "stamp", "recv_m", "recv_wall", "uv")

    def __init__(self, s: FloatArray, stamp: float, recv_m: float, recv_wall: float,
                 uv: FloatArray) -> None:
        self.s, self.stamp, self.recv_m, self.recv_wall, self.uv = s, stamp, recv_m, recv_wall, uv


class ServoNode:
    """The node of ``vsasfm node`` (see the module docstring).

    ``cfg``: a resolved configuration (``node.*`` and the run's robot, target, gains).
    ``log``: where stops and rejected messages are written (one line each; stderr).
    ``latency_probe``: ``f(recv_wall, computed_wall, publish_wall)`` called at the first
    command published after each frame: when the image was received, when the loop tick
    that used it ended (its command computed), when that command was published (the
    benchmark's image -> command latency). ``tick_probe``: ``f(late_s)`` every tick.
    """

    def __init__(self, cfg: CfgLike, log: Callable[[str], None] | None = None,
                 latency_probe: Callable[[float, float, float], None] | None = None,
                 tick_probe: Callable[[float], None] | None = None) -> None:
        from ..sim.engines.setup import make_loop
        from ..sim.scene import build_scene, intrinsics_of, lens_of

        cfg = typed(cfg)
        check_node_config(cfg)
        self.cfg = cfg
        self.nd = cfg.node
        self.log = log if log is not None else (lambda m: print(f"vsasfm node: {m}",
                                                                 file=sys.stderr, flush=True))
        self.latency_probe = latency_probe
        self.tick_probe = tick_probe
        self.scene = build_scene(cfg)
        self.robot = self.scene.robot
        self._make_loop = lambda: make_loop(cfg, self.scene)
        self.twist = self.nd.output == "twist"
        self.n = int(self.robot.n_dof)
        self.N = int(self.scene.s_star.shape[0])
        self.names = default_joint_names(self.robot, self.nd.joint_names)
        if not self.twist and len(self.names) != self.n:
            raise ConfigError(f"node.joint_names: {len(self.names)} names for the robot's "
                              f"{self.n} joints")
        self.matcher = JointMatcher(self.names)
        self.hz = int(cfg.run.control_hz)
        self.cmd_period = 1.0 / self.nd.command_hz
        vmax = self.robot.velocity_limits() if hasattr(self.robot, "velocity_limits") else None
        amax = (self.robot.acceleration_limits()
                if hasattr(self.robot, "acceleration_limits") else None)
        self.v_max = None if vmax is None else np.asarray(vmax, dtype=np.float64)
        if self.nd.brake_decel > 0:
            decel = np.full(self.n, self.nd.brake_decel)
        elif amax is not None:
            decel = np.asarray(amax, dtype=np.float64)
        else:
            decel = np.ones(self.n)
        self.decel = decel
        self.ramp = BrakeRamp(decel)
        lim = self.robot.joint_limits()
        self.q_lo = None if lim is None else np.asarray(lim[0], dtype=np.float64)
        self.q_hi = None if lim is None else np.asarray(lim[1], dtype=np.float64)
        # camera: from [sensing] or, with node.camera_info = "topic", from camera_info
        self.K = intrinsics_of(cfg) if self.nd.camera_info == "config" else None
        lens = lens_of(cfg)
        self.dist = None if (lens is None or self.nd.camera_info != "config") else lens[0]
        self.margin = float(cfg.sensing.margin_px)
        self.tags = cfg.scene.target == "apriltag"
        self.tracker = self._new_tracker()
        self._warm_up()
        self.loop = self._make_loop()
        self._loop_started = False
        # state shared between the threads (single writers; reads of a reference are atomic)
        self.enabled = bool(self.nd.enabled)
        self.fault: str | None = None
        self.fault_wall: float = math.nan
        self.stats = NodeStats()
        self.last_reject = ""
        self._frame: _Frame | None = None
        self._img_fault: str | None = None
        self._reinit = threading.Event()
        self._q: FloatArray | None = None
        self._qd = np.zeros(self.n)
        self._q_m = -math.inf
        self._img_m = -math.inf
        self._running_since_m = -math.inf
        self._cmd = np.zeros(self.n)
        self._initialized = False
        self._chi_keep: FloatArray | None = None
        self._out_diag = np.zeros(0)
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._reported: set[str] = set()
        self.bus: Bus | None = None
        self._pending_latency: tuple[float, float] | None = None

    # ------------------------------------------------------------------ setup
    def _warm_up(self) -> None:
        """Compile the loop's kernels now (the first tick of a cold numba cache takes
        minutes under load, and holds the interpreter meanwhile), not in the tick thread."""
        sc = self.scene
        loop = self._make_loop()
        q0 = np.ascontiguousarray(sc.q0, dtype=np.float64)
        nd = int(self.robot.n_dof)
        loop.reset(0.0, sc.s_star, q0, np.zeros(nd))
        loop.tick(1e-3, None, q0, np.zeros(nd), reuse=True)
        loop.tick(2e-3, sc.s_star, q0, np.zeros(nd), meas_delay=1e-3, reuse=True)
        self.robot.camera_pose(q0)
        # the tracker's first call imports and compiles too (OpenCV, SciPy's assignment)
        import cv2

        from ..sim.scene import intrinsics_of

        K = intrinsics_of(self.cfg)
        s, _, _ = sc.features(self.robot.camera_pose(q0))
        uv = K.normalized_to_pixel(s)
        img = np.full((K.height, K.width), 200, np.uint8)
        for u, v in uv:
            cv2.circle(img, (int(u), int(v)), 8, 30, -1)
        tr = self._new_tracker()
        try:
            if self.tags:
                tr.detect(img)
            else:
                tr.initialize(img, uv)
                tr.track(img)
        except (ValueError, RuntimeError):
            pass  # a target drawn off the image: only the warm-up is lost

    def _new_tracker(self) -> Any:
        if self.tags:
            from ..vision.apriltag import TagTracker

            return TagTracker(list(self.cfg.scene.tag_ids))
        from ..vision.tracker import DotTracker

        return DotTracker(self.N)

    def _open(self) -> None:
        nd = self.nd
        bus = self.bus = Bus(nd.domain_id, nd.name)
        if nd.compressed:
            self._img_rd = bus.reader(nd.image_topic + "/compressed", M.CompressedImage,
                                      nd.image_qos)
        else:
            self._img_rd = bus.reader(nd.image_topic, M.Image, nd.image_qos)
        self._info_rd = bus.reader(nd.camera_info_topic, M.CameraInfo, "sensor_data")
        self._js_rd = bus.reader(nd.joint_states_topic, M.JointState, "sensor_data")
        self._en_rd = bus.reader(nd.enable_topic, M.Bool, "reliable")
        if self.twist:
            self._cmd_wr = bus.writer(nd.twist_topic, M.TwistStamped, nd.command_qos)
        else:
            self._cmd_wr = bus.writer(nd.command_topic, M.Float64MultiArray, nd.command_qos)
        self._status_wr = bus.writer(nd.status_topic, M.DiagnosticArray, "reliable")
        self._state_wr = bus.writer(nd.state_topic, M.Float64MultiArray, "reliable")
        img_type = "CompressedImage" if nd.compressed else "Image"
        img_topic = nd.image_topic + ("/compressed" if nd.compressed else "")
        self._expected = {
            dds_topic(img_topic, nd.name): f"sensor_msgs::msg::dds_::{img_type}_",
            dds_topic(nd.camera_info_topic, nd.name): "sensor_msgs::msg::dds_::CameraInfo_",
            dds_topic(nd.joint_states_topic, nd.name): "sensor_msgs::msg::dds_::JointState_",
            dds_topic(nd.enable_topic, nd.name): "std_msgs::msg::dds_::Bool_",
        }

    def start(self) -> None:
        """Open the DDS endpoints and start the three threads."""
        self._open()
        sys.setswitchinterval(2e-4)  # the tick thread gets the GIL back within ~0.2 ms
        for name, fn in (("tick", self._tick_loop), ("image", self._image_loop),
                         ("status", self._status_loop)):
            th = threading.Thread(target=fn, name=f"vsasfm-{name}", daemon=True)
            th.start()
            self._threads.append(th)
        self.log(f"up: domain {self.nd.domain_id}, {self.hz} Hz loop, commands at "
                 f"{self.nd.command_hz} Hz on "
                 f"{self.nd.twist_topic if self.twist else self.nd.command_topic}"
                 + ("" if self.enabled else " (disabled: waiting for ~/enable)"))

    def stop(self) -> None:
        """Stop the threads (the last command published is zero) and close the bus."""
        self._stop.set()
        for th in self._threads:
            th.join(timeout=2.0)
        self._threads.clear()
        if self.bus is not None:
            try:
                self._publish(np.zeros(self.n), time.time())
            except Exception:  # noqa: BLE001  (closing: nothing more to do)
                pass
            self.bus.close()
            self.bus = None

    def spin(self) -> None:
        """Run until Ctrl-C (``vsasfm node``)."""
        self.start()
        try:
            while not self._stop.wait(0.5):
                pass
        except KeyboardInterrupt:
            self.log("interrupted: stopping (zero command sent)")
            raise
        finally:
            self.stop()

    # ------------------------------------------------------------------ reporting
    def _reject(self, what: str, why: str) -> None:
        self.stats.rejected += 1
        self.last_reject = f"{what}: {why}"
        key = f"{what}: {why.split(' (')[0]}"
        if key not in self._reported:  # each kind of message once in the log
            self._reported.add(key)
            self.log(f"ignored a message on {what}: {why}")

    def _set_fault(self, reason: str) -> None:
        if self.fault is None and self.enabled:
            self.fault = reason
            self.fault_wall = time.time()
            T = self.ramp.start(time.monotonic(), self._cmd)
            self.log(f"safety stop: {reason} (braking to zero in {T * 1e3:.0f} ms); publish "
                     f"true on {self.nd.enable_topic} to resume")

    # ------------------------------------------------------------------ the tick thread
    def _tick_loop(self) -> None:
        dt = 1.0 / self.hz
        t0 = time.monotonic()
        k = 0
        st = self.stats
        # commands on their own clock (every cmd_period of wall time, not every N ticks):
        # the rate holds when ticks are late or dropped, as long as one tick runs per period
        next_cmd = t0
        while not self._stop.is_set():
            deadline = t0 + k * dt
            now = time.monotonic()
            if now < deadline:
                time.sleep(deadline - now)
                now = time.monotonic()
            late = now - deadline
            if late > 0.05:  # a stall (suspended process): re-anchor, do not burst
                t0, k, deadline = now, 0, now
            elif late > st.late_max_s:
                st.late_max_s = late
            if self.tick_probe is not None:
                self.tick_probe(late)
            send = now >= next_cmd
            if send:
                next_cmd += self.cmd_period
                if next_cmd + self.cmd_period <= now:  # > 2 periods behind: skip, no burst
                    next_cmd = now + self.cmd_period
            try:
                self._tick(now, send, k)
            except Exception as exc:  # noqa: BLE001  (the node stays up: a stop, reported)
                self._set_fault(f"internal error: {type(exc).__name__}: {exc}")
            cost = time.monotonic() - now
            st.busy_s += cost
            if cost > st.cost_max_s:
                st.cost_max_s = cost
            st.ticks += 1
            k += 1

    def _take_inputs(self, now: float, k: int) -> None:
        for m in (self._en_rd.take(N=10) if k % 10 == 0 else ()):  # ~/enable at 100 Hz
            if not isinstance(m, M.Bool):
                continue
            if m.data and not (self.enabled and self.fault is None):
                self.enabled, self.fault = True, None
                self._initialized = False
                self._reinit.set()
                self._running_since_m = now
                self._img_m = -math.inf
                self.log("enabled: tracking and servoing")
            elif not m.data and self.enabled:
                self._set_fault("disabled on ~/enable")
                self.enabled = False
        msgs = self._js_rd.take(N=20)
        for m in msgs:
            if not isinstance(m, M.JointState):
                continue
            try:
                q, qd = self.matcher.extract(m.name, m.position, m.velocity)
            except ValueError as exc:
                if "non-finite" in str(exc):
                    self._set_fault(f"joint_states: {exc}")
                else:
                    self._reject(self.nd.joint_states_topic, str(exc))
                continue
            self._q = q
            self._qd = np.where(np.isfinite(qd), qd, self._cmd)
            self._q_m = now

    def _tick(self, now: float, send: bool, k: int = 0) -> None:
        self._take_inputs(now, k)
        wall = time.time()
        frame, self._frame = self._frame, None
        if self._img_fault is not None:
            reason, self._img_fault = self._img_fault, None
            self._set_fault(reason)
        running = self.enabled and self.fault is None
        if running and now - self._running_since_m > 0.0:
            started = self._initialized
            if started and now - self._img_m > self.nd.image_timeout_s:
                self._set_fault(f"no image for {now - self._img_m:.3f} s "
                                f"(node.image_timeout_s = {self.nd.image_timeout_s})")
            elif started and not self.twist and now - self._q_m > self.nd.joint_timeout_s:
                self._set_fault(f"no joint state for {now - self._q_m:.3f} s "
                                f"(node.joint_timeout_s = {self.nd.joint_timeout_s})")
            running = self.fault is None
        if running:
            cmd = self._servo(now, wall, frame, send)  # the limit look-ahead per command
        elif self.fault is not None:
            cmd = self.ramp.command(now)
            self._initialized = False
        else:
            cmd = np.zeros(self.n)
        self._cmd = cmd
        if send:
            self._publish(cmd, wall)
            if self._pending_latency is not None and self.latency_probe is not None:
                self.latency_probe(*self._pending_latency, time.time())
            self._pending_latency = None
            self.stats.commands += 1

    def _servo(self, now: float, wall: float, frame: _Frame | None,
               check_limits: bool = True) -> FloatArray:
        loop = self.loop
        if self.twist:
            q = self.scene.q0 if self._q is None else self._q
            qd = self._cmd
        else:
            if self._q is None:
                return np.zeros(self.n)
            # the joint state moved forward over its age with its velocity (<= joint timeout)
            age = min(now - self._q_m, self.nd.joint_timeout_s)
            q = self._q + self._qd * age
            qd = self._qd
        t = now
        if not self._initialized:
            if frame is None:
                return np.zeros(self.n)
            chi = loop.chi_hat if self._loop_started else None
            self._loop_started = True
            loop.reset(t, frame.s, q, np.zeros(self.n))
            if chi is not None and self._chi_keep is None:
                self._chi_keep = chi
            if self._chi_keep is not None:
                from ..core import kernels as K

                K.carve_state(loop.state_vector, self.N, self.n).chi_hat[:] = self._chi_keep
            self._initialized = True
            self._running_since_m = now
        delay = 0.0
        s = None
        if frame is not None:
            s = frame.s
            delay = min(max(0.0, wall - frame.stamp), self.nd.max_image_age_s)
        try:
            out = loop.tick(t, s, q, qd, meas_delay=delay, reuse=True)
        except (ValueError, NumericalFault, FloatingPointError, np.linalg.LinAlgError) as exc:
            self._set_fault(f"numerical fault: {exc}")
            return self.ramp.command(now)
        if frame is not None:
            self._pending_latency = (frame.recv_wall, time.time())
        self._chi_keep = out.chi_hat.copy()
        self._out_diag = out.diag_vector
        cmd = clip_to_limits(np.array(out.q_dot_cmd), self.v_max)
        if not np.all(np.isfinite(out.q_dot_cmd)):
            self._set_fault("numerical fault: non-finite command")
            return self.ramp.command(now)
        if self.q_lo is not None and not self.twist and check_limits:
            bad = limit_ahead(q, cmd, self.decel, 2.0 * self.cmd_period, self.q_lo, self.q_hi)
            if bad:
                self._cmd = cmd
                self._set_fault(f"joint limit: joint(s) {[self.names[j] for j in bad]} would "
                                "be crossed")
                return self.ramp.command(now)
        return cmd

    def _publish(self, cmd: FloatArray, wall: float) -> None:
        if self.twist:
            v = [float(x) for x in cmd]
            msg = M.TwistStamped(header=M.Header(stamp=M.stamp_of(wall),
                                                 frame_id=self.nd.twist_frame),
                                 twist=M.Twist(M.Vector3(*v[:3]), M.Vector3(*v[3:6])))
        else:
            msg = M.Float64MultiArray(data=[float(x) for x in cmd])
        self._cmd_wr.write(msg)

    # ------------------------------------------------------------------ the image thread
    def _image_loop(self) -> None:
        from cyclonedds.core import InstanceState, ReadCondition, SampleState, ViewState, WaitSet
        from cyclonedds.util import duration

        ws = WaitSet(self.bus.participant)
        ws.attach(ReadCondition(self._img_rd, SampleState.Any | ViewState.Any
                                | InstanceState.Any))
        while not self._stop.is_set():
            ws.wait(duration(milliseconds=50))
            # samples that only say a writer left (InvalidSample, no data) are skipped
            got = [m for m in self._img_rd.take(N=10)
                   if isinstance(m, (M.Image, M.CompressedImage))]
            if not got:
                continue
            self.stats.images += len(got)
            self.stats.frames_dropped += len(got) - 1
            try:
                self._on_image(got[-1])
            except Exception as exc:  # noqa: BLE001  (a bad frame must not end the thread)
                self._img_fault = f"image processing: {type(exc).__name__}: {exc}"

    def _decode(self, msg: Any) -> np.ndarray:
        if isinstance(msg, M.CompressedImage):
            import cv2

            img = cv2.imdecode(np.frombuffer(msg.data, dtype=np.uint8), cv2.IMREAD_GRAYSCALE)
            if img is None:
                raise ValueError(f"data: not a decodable {msg.format!r} image")
            return img
        return M.image_array(msg)

    def _on_image(self, msg: Any) -> None:
        from ..vision.tracker import FeatureLostError

        recv_m, recv_wall = time.monotonic(), time.time()
        topic = self.nd.image_topic
        if not (self.enabled and self.fault is None):
            return
        if self._reinit.is_set():
            self._reinit.clear()
            self.tracker = self._new_tracker()
        stamp = M.time_of(msg.header.stamp)
        if not math.isfinite(stamp):
            self._img_fault = (f"image stamp: not a valid time (sec={msg.header.stamp.sec}, "
                               f"nanosec={msg.header.stamp.nanosec})")
            return
        age = recv_wall - stamp
        if abs(age) > self.nd.max_image_age_s:
            self._img_fault = (f"image stamp: {age:+.3f} s from now (allowed: within "
                               f"node.max_image_age_s = {self.nd.max_image_age_s} s)")
            return
        try:
            img = self._decode(msg)
        except ValueError as exc:
            self._reject(topic, str(exc))
            return
        self._img_m = recv_m  # a valid image arrived (what the image timeout watches)
        K = self.K
        if K is None:
            return  # no camera_info yet
        if img.shape != (K.height, K.width):
            self._reject(topic, f"height, width: {img.shape[0]} x {img.shape[1]} (camera_info "
                         f"says {K.height} x {K.width})")
            return
        tr = self.tracker
        try:
            if not tr.initialized:
                uv = tr.initialize(img) if self.tags else tr.initialize(img, self._expected_uv())
            else:
                uv = tr.track(img)
        except FeatureLostError as exc:
            if tr.initialized:
                self._img_fault = f"feature lost: {exc}"
            else:
                self._tracker_wait(str(exc))
            return
        except ValueError as exc:  # the first image: no dots, or not the right number
            self._tracker_wait(str(exc))
            return
        u, v = uv[:, 0], uv[:, 1]
        m = self.margin
        out = np.flatnonzero((u < m) | (v < m) | (u > K.width - 1 - m) | (v > K.height - 1 - m))
        if out.size:
            self._img_fault = f"feature out of the image: point(s) {out.tolist()}"
            return
        if self.dist is not None:
            from ..vision.calibration import undistort_pixels

            s = undistort_pixels(uv, K, self.dist)
        else:
            s = K.pixel_to_normalized(uv)
        if not np.all(np.isfinite(s)):
            self._img_fault = "features: non-finite after undistortion"
            return
        self.stats.frames += 1
        self._frame = _Frame(np.ascontiguousarray(s), stamp, recv_m, recv_wall, uv)

    def _tracker_wait(self, why: str) -> None:
        self.tracker = self._new_tracker()
        key = f"tracker: {why[:40]}"
        if key not in self._reported:
            self._reported.add(key)
            self.log(f"waiting for the target: cannot identify it in the image ({why})")

    def _expected_uv(self) -> FloatArray:
        """Where the target's points should be in the image: the configured target seen from
        the camera pose of the measured joints (the dots are identified by this geometry)."""
        q = self.scene.q0 if self._q is None else self._q
        if self.twist:
            q = self.scene.q0
        s, _, _ = self.scene.features(self.robot.camera_pose(q))
        if self.dist is not None:
            from ..core import kernels as K

            sd = np.empty_like(s)
            K.distort_points_into(np.ascontiguousarray(s), self.dist, sd)
            s = sd
        return self.K.normalized_to_pixel(s)  # type: ignore[union-attr]

    # ------------------------------------------------------------------ the status thread
    def _on_camera_info(self, msg: Any) -> None:
        from ..vision.intrinsics import CameraIntrinsics

        k = list(msg.k)
        try:
            K = CameraIntrinsics(px=float(k[0]), py=float(k[4]), u0=float(k[2]),
                                 v0=float(k[5]), width=int(msg.width), height=int(msg.height))
        except (ValueError, TypeError) as exc:
            self._reject(self.nd.camera_info_topic, f"k, width, height: {exc}")
            return
        d = [float(x) for x in msg.d]
        dist = None
        if any(x != 0.0 for x in d):
            if msg.distortion_model not in ("plumb_bob", "rational_polynomial") or len(d) < 5:
                self._reject(self.nd.camera_info_topic, f"distortion_model: "
                             f"{msg.distortion_model!r} with {len(d)} coefficients (allowed: "
                             "plumb_bob k1, k2, p1, p2, k3)")
                return
            dist = np.array(d[:5])
        if self.K is None:
            self.log(f"camera_info: {K.width}x{K.height}, px={K.px:g}, py={K.py:g}"
                     + ("" if dist is None else f", distortion {np.round(dist, 4).tolist()}"))
        self.dist = dist
        self.K = K

    def _status_loop(self) -> None:
        period = 1.0 / self.nd.status_hz
        n_watch = 0
        while not self._stop.wait(period):
            if self.nd.camera_info == "topic":
                infos = [m for m in self._info_rd.take(N=5) if isinstance(m, M.CameraInfo)]
                for m in infos[-1:]:
                    self._on_camera_info(m)
            n_watch += 1
            if n_watch % max(1, int(self.nd.status_hz)) == 1:
                self._watch_types()
            try:
                self._publish_status()
            except Exception as exc:  # noqa: BLE001
                self.log(f"status: {type(exc).__name__}: {exc}")

    def _watch_types(self) -> None:
        assert self.bus is not None
        for topic, tname in self.bus.publications():
            want = self._expected.get(topic)
            if want is not None and tname != want:
                ros_topic = "/" + topic[3:]
                self._reject(ros_topic, f"a publisher of type {tname} (expected {want}): its "
                             "messages are not received")

    def state_text(self) -> tuple[int, str]:
        """``(diagnostic level, message)`` of the node's current state."""
        if self.fault is not None:
            return 2, f"stopped: {self.fault}"
        if not self.enabled:
            return 1, "disabled"
        if self.K is None:
            return 1, "waiting for camera_info"
        if not self._initialized:
            return 1, "waiting for the first tracked image" + (
                "" if self.twist or self._q is not None else " and joint states")
        return 0, "servoing"

    def state_vector(self) -> list[float]:
        """What ``~/state`` carries: ``t, nu, phase, lambda, sigma2, enabled, stopped,
        stop_wall_time, Z_hat_0 .. Z_hat_{N-1}`` (nan where not yet known)."""
        from ..core import kernels as K

        d = self._out_diag
        have = d.size > 0
        chi = self._chi_keep
        z = [math.nan] * self.N if chi is None else (1.0 / chi).tolist()
        return [time.time(), float(d[K.D_NU]) if have else math.nan,
                float(d[K.D_PHASE]) if have else math.nan,
                float(d[K.D_LAM]) if have else math.nan,
                float(d[K.D_SIGMA2]) if have else math.nan,
                1.0 if self.enabled else 0.0, 0.0 if self.fault is None else 1.0,
                self.fault_wall if self.fault is not None else math.nan] + z

    def _publish_status(self) -> None:
        level, text = self.state_text()
        sv = self.state_vector()
        st = self.stats
        values = [M.KeyValue("nu", f"{sv[1]:.6g}"), M.KeyValue("phase", f"{sv[2]:.0f}"),
                  M.KeyValue("lambda", f"{sv[3]:.6g}"), M.KeyValue("sigma2", f"{sv[4]:.6g}"),
                  M.KeyValue("depths_m", ", ".join(f"{z:.4f}" for z in sv[8:])),
                  M.KeyValue("tracker", "tracking" if self._initialized else "searching"),
                  M.KeyValue("ticks", str(st.ticks)),
                  M.KeyValue("images", str(st.images)), M.KeyValue("frames", str(st.frames)),
                  M.KeyValue("frames_dropped", str(st.frames_dropped)),
                  M.KeyValue("rejected", str(st.rejected)),
                  M.KeyValue("last_rejected", self.last_reject),
                  M.KeyValue("tick_late_max_ms", f"{st.late_max_s * 1e3:.3f}"),
                  M.KeyValue("tick_cost_mean_us",
                             f"{st.busy_s / max(st.ticks, 1) * 1e6:.1f}")]
        status = M.DiagnosticStatus(level=level, name=f"{self.nd.name}: servo", message=text,
                                    hardware_id=self.cfg.robot.name, values=values)
        self._status_wr.write(M.DiagnosticArray(header=M.Header(stamp=M.stamp_of(sv[0])),
                                                status=[status]))
        self._state_wr.write(M.Float64MultiArray(
            layout=M.MultiArrayLayout(dim=[M.MultiArrayDimension("state", len(sv), 1)]),
            data=sv))
