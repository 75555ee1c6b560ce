"""``vsasfm node``: IBVS + active SfM as a ROS 2 node on DDS, at 1 kHz, with safety stops.

Subscribes the camera (``sensor_msgs/Image`` or ``CompressedImage``, ``CameraInfo``) and the
robot (``sensor_msgs/JointState``, matched by joint name to the configured robot); tracks
the target (dots, or AprilTag corners identified by id); runs :class:`vsasfm.loop.ServoLoop`
(observer [P] Eq. (2), law (9)/(10), command integration) on its own 1 kHz clock; publishes
the joint velocity command (``std_msgs/Float64MultiArray``, ros2_control's forward command
controller) or the camera twist (``geometry_msgs/TwistStamped``, MoveIt Servo) at
``node.command_hz``, and its state on ``~/status`` and ``~/state``.

Two processes (image-sized work and the 1 kHz loop do not share an interpreter lock:
decoding and tracking in the tick's process delayed ticks by tens of milliseconds):

- the *camera process* (:mod:`vsasfm.ros2.camera_proc`): its own DDS participant with the
  image and camera_info readers; takes the newest image (older ones queued behind it are
  dropped and counted), decodes and tracks it, converts the pixels to normalized
  (undistorted) coordinates with the camera_info intrinsics, and sends the features over a
  pipe;
- this process, the *tick* thread at ``run.control_hz`` on absolute deadlines (it sleeps to
  just before each one, then spins the rest; under ``SCHED_FIFO`` with ``node.rt_priority``,
  the camera process one priority below): takes the joint states, ``~/enable`` and the
  camera process's features, checks the stops, ticks the loop (between frames the loop
  predicts the features, [P] Sec. IV; a frame is moved forward over its age, the time from
  its header stamp to the tick that uses it) and publishes the command. Commands follow a
  ``1 / command_hz`` schedule of its clock with one command per slot (a late tick does not
  lower the rate; a slot missed by up to two periods is caught up by the next tick, beyond
  that slots are skipped rather than sent in a burst); the tick that first uses a new
  frame publishes the next slot's command at once instead of at its slot (the slot after
  it keeps its time), so that a frame's features reach the robot within a tick while every
  slot still carries exactly one command. The thread sleeps on the camera process's pipe:
  features that arrive more than :data:`FRAME_TICK_MARGIN_S` before the next deadline are
  used at once, by a tick of their own between two of the clock's (the loop integrates
  over the actual interval), instead of waiting up to a period for the clock's tick;
- the *supervisor* thread: a look at the camera process once a second (restarted if it
  ends). Nothing else runs Python in this process: any thread that holds the interpreter
  lock when the scheduler preempts it delays the tick until it runs again (measured: the
  status publication in a thread of its own made ticks 16 ms late on a loaded machine).

``~/status`` and ``~/state`` (at ``node.status_hz``) are assembled by the tick thread and
published by the camera process, which also watches the discovered publishers: one of
another type on a subscribed topic, whose messages DDS does not deliver, is reported.

Stops (:mod:`vsasfm.ros2.safety`): no valid image for ``node.image_timeout_s``, no joint
state for ``node.joint_timeout_s``, an image stamp that is not a time or is older than
``node.max_image_age_s``, a feature lost or leaving the image (``sensing.margin_px``), a
non-finite value (joint state, loop output), a joint limit that braking could no longer
avoid (at the commanded or the measured velocity), the camera process ended, ``~/enable``
false. The command then ramps to zero within the acceleration limits,
the reason is published and logged, the node stays up, and ``true`` on ``~/enable``
resumes: the tracker re-identifies the target and the loop restarts from rest with the
depth estimate it had. A message that cannot be used (wrong size, missing joints, an
unknown image encoding) is ignored, counted, and reported on ``~/status``; it does not
count as a message for the timeouts.
"""

from __future__ import annotations

import gc
import math
import select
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
from .camera_proc import CameraProcess
from .clock import CommandSlots, fine_timer, realtime, sleep_until
from .dds import Bus
from .safety import BrakeRamp, JointMatcher, clip_to_limits, default_joint_names, limit_ahead

__all__ = ["NodeStats", "ServoNode", "check_node_config", "check_node_topics"]

#: a frame's features that arrive earlier than this before the next tick of the clock are
#: used at once, by a tick of their own (s); later ones by the clock's tick (about what a
#: tick that publishes costs, so that the clock's next tick is not delayed by it)
FRAME_TICK_MARGIN_S = 3e-4

#: how long :meth:`ServoNode.start` waits for the camera process to be warm (first imports
#: and numba cache loads on a loaded machine)
CAMERA_START_S = 600.0


def check_node_topics(nd: Any, sim: bool = False) -> None:
    """The topics of ``node.*`` that the node (``sim``: the sim-node) reads or writes must be
    distinct (each carries its own message type): a :class:`ConfigError` naming both keys."""
    from .dds import dds_topic

    keys = [("node.image_topic", nd.image_topic + ("/compressed" if nd.compressed else "")),
            ("node.camera_info_topic", nd.camera_info_topic),
            ("node.joint_states_topic", nd.joint_states_topic)]
    if not sim:
        keys += [("node.status_topic", nd.status_topic), ("node.state_topic", nd.state_topic),
                 ("node.enable_topic", nd.enable_topic)]
    keys.append(("node.twist_topic", nd.twist_topic) if nd.output == "twist"
                else ("node.command_topic", nd.command_topic))
    seen: dict[str, str] = {}
    for key, name in keys:
        t = dds_topic(name, nd.name)
        if t in seen:
            raise ConfigError(f"{key}: {name!r} is also {seen[t]} (/{t[3:]}; allowed: a topic "
                              "of its own, the two carry different messages)")
        seen[t] = key


def check_node_config(cfg: CfgLike) -> None:
    """Cross-key checks of ``node.*`` (a :class:`ConfigError` naming the key)."""
    cfg = typed(cfg)
    nd, run = cfg.node, cfg.run
    check_node_topics(nd)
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
    images: int = 0  # images taken from DDS (by the camera process)
    frames: int = 0  # images tracked and handed to the loop
    pulled: int = 0  # commands published at the tick that first used a frame
    frame_ticks: int = 0  # ticks run at once for a frame (between the clock's ticks)
    frames_dropped: int = 0
    rejected: int = 0


class _Frame:
    __slots__ = ("s", "stamp", "recv_m", "sent_m")

    def __init__(self, s: FloatArray, stamp: float, recv_m: float, sent_m: float) -> None:
        self.s, self.stamp, self.recv_m, self.sent_m = s, stamp, recv_m, sent_m


class ServoNode:
    """The node of ``vsasfm node`` (see the module docstring).

    ``cfg``: a resolved configuration (``node.*`` and the run's robot, target, gains).
    ``log``: where stops and rejected messages are written (one line each; stderr).
    ``latency_probe``: ``f(recv, sent, computed, published)`` (``time.monotonic()``, one
    clock for both processes) at the first command published that used each frame's
    features: when the camera process's reader woke with the image (before it was taken
    from DDS), when that process sent its features, when the loop tick that used them
    ended (its command computed), when that command was written (the benchmark's
    image -> command latency). ``tick_probe``:
    ``f(late_s)`` every tick.
    """

    def __init__(self, cfg: CfgLike, log: Callable[[str], None] | None = None,
                 latency_probe: Callable[[float, float, float, float], None] | None = None,
                 tick_probe: Callable[[float], None] | None = None) -> None:
        from ..sim.engines.setup import make_loop
        from ..sim.scene import build_scene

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
        self._have_info = self.nd.camera_info == "config"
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
        self._cam: CameraProcess | None = None
        self._cam_gen = 0  # numbers the camera process's runs (its stale messages dropped)
        self._cam_seen: CameraProcess | None = None
        self._cam_poll: Any = None
        self._cam_dead = False
        self._pending_fault: str | None = None
        self._status_wr: Any = None
        self._state_wr: Any = None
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
        self._pending_latency: tuple[float, float, float] | None = None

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

    def _open(self) -> None:
        nd = self.nd
        bus = self.bus = self.bus or Bus(nd.domain_id, nd.name)
        self._js_rd = bus.reader(nd.joint_states_topic, M.JointState, "sensor_data")
        self._en_rd = bus.reader(nd.enable_topic, M.Bool, "reliable")
        if self.twist:
            self._cmd_wr = bus.writer(nd.twist_topic, M.TwistStamped, nd.command_qos)
        else:
            self._cmd_wr = bus.writer(nd.command_topic, M.Float64MultiArray, nd.command_qos)

    def _start_camera(self) -> CameraProcess:
        cam = CameraProcess(self.cfg.to_dict(), self.n)
        cam.start(CAMERA_START_S)
        return cam

    def start(self) -> None:
        """Start the camera process (waits until it is warm), open the DDS endpoints and
        start the tick and supervisor threads. The camera process is started by
        multiprocessing's ``spawn``: a script that makes a node at its top level must do so
        under ``if __name__ == "__main__":``."""
        # the participant first: a DDS configuration this machine cannot follow is one line
        # here (the camera process would fail the same way, out of sight)
        self.bus = Bus(self.nd.domain_id, self.nd.name)
        self._cam = self._start_camera()
        self._open()
        sys.setswitchinterval(2e-4)  # the tick thread gets the GIL back within ~0.2 ms
        gc.collect()
        gc.freeze()  # what setup allocated is never scanned again (no long collections)
        for name, fn in (("tick", self._tick_loop), ("supervisor", self._status_loop)):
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
        if self._cam is not None:
            self._cam.close()
            self._cam = None

    def spin(self) -> None:
        """Run until Ctrl-C (``vsasfm node``)."""
        self.start()
        try:
            while not self._stop.wait(5.0):  # (Ctrl-C interrupts the wait)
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
            self._camera_order("pause")
            self.log(f"safety stop: {reason} (braking to zero in {T * 1e3:.0f} ms); publish "
                     f"true on {self.nd.enable_topic} to resume")

    # ------------------------------------------------------------------ the camera process
    def _camera_order(self, kind: str) -> None:
        """``run`` (track, re-identifying the target) or ``pause`` the camera process, as
        a new run: its messages of earlier runs are dropped from now on."""
        self._cam_gen += 1
        cam = self._cam
        if cam is None:
            return
        try:
            cam.conn.send((kind, self._cam_gen))
        except (OSError, ValueError):
            self._cam_dead = True

    def _take_camera(self, now: float) -> None:
        cam = self._cam
        if cam is None:
            return
        if cam is not self._cam_seen:  # started, or restarted by the status thread
            self._cam_seen = cam
            self._cam_poll = select.poll()
            self._cam_poll.register(cam.conn.fileno(), select.POLLIN)
            self._cam_dead = False
            self._camera_order("run" if self.enabled and self.fault is None else "pause")
        if self._cam_dead:
            return
        try:
            while self._cam_poll.poll(0):
                self._on_camera(cam.conn.recv())
        except (EOFError, OSError):
            self._cam_dead = True
            self._set_fault("camera process ended")

    def _on_camera(self, msg: tuple) -> None:
        kind, gen = msg[0], msg[1]
        if kind == "reject":
            self._reject(msg[2], msg[3])
            return
        if kind == "log":
            self.log(msg[2])
            return
        if kind == "camera_info":
            self._have_info = True
            self.log(msg[2])
            return
        if gen != self._cam_gen:
            return  # of a run before the last stop or resume
        st = self.stats
        if kind == "frame":
            _, _, s, stamp, recv_m, sent_m, st.images, st.frames_dropped = msg
            st.frames += 1
            self._frame = _Frame(s, stamp, recv_m, sent_m)
            self._img_m = recv_m  # a valid image arrived (what the image timeout watches)
        elif kind == "image":
            _, _, recv_m, st.images, st.frames_dropped = msg
            self._img_m = max(self._img_m, recv_m)
        elif kind == "fault":
            self._set_fault(msg[2])

    # ------------------------------------------------------------------ the tick thread
    def _tick_loop(self) -> None:
        fine_timer()
        why = realtime(self.nd.rt_priority)
        if why is not None:
            self.log(f"node.rt_priority: {why}: the node runs at normal priority (it needs "
                     "CAP_SYS_NICE or an rtprio limit; node.rt_priority = 0 asks for none)")
        dt = 1.0 / self.hz
        period = self.cmd_period
        status_every = max(1, int(round(self.hz / self.nd.status_hz)))
        t0 = time.monotonic()
        k = 0
        st = self.stats
        slots = CommandSlots(t0, period)
        while not self._stop.is_set():
            deadline = t0 + k * dt
            if self._wait_frame(deadline):  # a frame's features, before the deadline
                now = time.monotonic()
                try:
                    sent = self._tick(now, slots.due(now), slots.may_pull(now), k, clock=False)
                except Exception as exc:  # noqa: BLE001  (as below)
                    self._set_fault(f"internal error: {type(exc).__name__}: {exc}")
                    sent = False
                if sent:
                    slots.sent(now)
                st.busy_s += time.monotonic() - now
                st.frame_ticks += 1
                continue  # the clock's tick at the deadline still runs
            now = sleep_until(deadline)
            late = now - deadline
            if late > 0.05:  # a stall (suspended process): re-anchor, do not burst
                t0, k, deadline = now, 0, now
            elif late > st.late_max_s:
                st.late_max_s = late
            if self.tick_probe is not None:
                self.tick_probe(late)
            try:
                sent = self._tick(now, slots.due(now), slots.may_pull(now), k)
                if k % status_every == status_every // 2:  # between command slots
                    self._send_status()
            except Exception as exc:  # noqa: BLE001  (the node stays up: a stop, reported)
                self._set_fault(f"internal error: {type(exc).__name__}: {exc}")
                sent = False
            if sent:
                slots.sent(now)
            cost = time.monotonic() - now
            st.busy_s += cost
            if cost > st.cost_max_s:
                st.cost_max_s = cost
            st.ticks += 1
            k += 1

    def _wait_frame(self, deadline: float) -> bool:
        """Sleep until :data:`FRAME_TICK_MARGIN_S` before ``deadline``, waking at once for
        a message of the camera process (taken, as a tick takes them); True when it brought
        a frame's features: the tick thread then ticks at once (:meth:`_tick_loop`), not at
        the deadline. (A frame later than that waits for the deadline's tick: a tick run
        then would make the deadline's late.)"""
        cam = self._cam
        if cam is None or cam is not self._cam_seen or self._cam_dead:
            return False
        while True:
            wait = deadline - time.monotonic() - FRAME_TICK_MARGIN_S
            if wait <= 0.0:
                return False
            try:
                ready = select.select([cam.conn], [], [], wait)[0]
            except (OSError, ValueError):  # closed (a restart under way): the tick sees it
                return False
            if not ready:
                return False
            self._take_camera(time.monotonic())
            if self._frame is not None or self._cam_dead:
                return self._frame is not None

    def _take_inputs(self, now: float, k: int, clock: bool = True) -> None:
        if self._pending_fault is not None:
            reason, self._pending_fault = self._pending_fault, None
            self._set_fault(reason)
        # ~/enable at 100 Hz, on the clock's ticks
        for m in (self._en_rd.take(N=10) if clock and k % 10 == 0 else ()):
            if not isinstance(m, M.Bool):
                continue
            if m.data and not (self.enabled and self.fault is None):
                self.enabled, self.fault = True, None
                self._initialized = False
                self._frame = None
                self._camera_order("run")
                self._running_since_m = now
                self._img_m = -math.inf
                self.log("enabled: tracking and servoing")
            elif not m.data and self.enabled:
                self._set_fault("disabled on ~/enable")
                self.enabled = False
        msgs = self._js_rd.take(N=20)
        for m in msgs:
            if not isinstance(m, M.JointState) or self.matcher.other_publisher(m.name):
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
        if self._q is not None and self._cam is not None:
            self._cam.q_view[:] = self._q  # where the camera process identifies the dots
        self._take_camera(now)

    def _tick(self, now: float, due: bool, may_pull: bool = False, k: int = 0,
              clock: bool = True) -> bool:
        """One tick; ``due``: a command slot has come; ``may_pull``: the next slot may be
        taken now by a new frame; ``clock``: a tick of the clock (else one run at once for a
        frame that arrived between two). True when a command was published."""
        self._take_inputs(now, k, clock)
        wall = time.time()
        frame, self._frame = self._frame, None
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
        send = due
        if running:
            pull = may_pull and frame is not None and self._initialized
            send = due or pull
            cmd = self._servo(now, wall, frame, send)  # the limit look-ahead per command
            if pull and not due:
                self.stats.pulled += 1
        elif self.fault is not None:
            cmd = self.ramp.command(now)
            self._initialized = False
        else:
            cmd = np.zeros(self.n)
        self._cmd = cmd
        if send:
            self._publish(cmd, wall)
            if self._pending_latency is not None and self.latency_probe is not None:
                self.latency_probe(*self._pending_latency, time.monotonic())
            self._pending_latency = None
            self.stats.commands += 1
        return send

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
            self._pending_latency = (frame.recv_m, frame.sent_m, time.monotonic())
        self._chi_keep = out.chi_hat.copy()
        self._out_diag = out.diag_vector
        cmd = clip_to_limits(np.array(out.q_dot_cmd), self.v_max)
        if not np.all(np.isfinite(out.q_dot_cmd)):
            self._set_fault("numerical fault: non-finite command")
            return self.ramp.command(now)
        lo, hi = self.q_lo, self.q_hi  # both None (a robot without limits) or both set
        if lo is not None and hi is not None and not self.twist and check_limits:
            # at the commanded velocity, and at the measured one (a joint that moves on its
            # own: a lagging driver, an external push)
            h = 2.0 * self.cmd_period
            bad = sorted(set(limit_ahead(q, cmd, self.decel, h, lo, hi))
                         | set(limit_ahead(q, self._qd, self.decel, h, lo, hi)))
            if bad:
                self._cmd = cmd
                self._set_fault(f"joint limit: joint(s) {[self.names[j] for j in bad]} would "
                                "be crossed")
                return self.ramp.command(now)
        return cmd

    def _publish(self, cmd: FloatArray, wall: float) -> None:
        if self.twist:
            v = [float(x) for x in cmd]
            self._cmd_wr.write(M.TwistStamped(
                header=M.Header(stamp=M.stamp_of(wall), frame_id=self.nd.twist_frame),
                twist=M.Twist(M.Vector3(*v[:3]), M.Vector3(*v[3:6]))))
        else:
            self._cmd_wr.write(M.Float64MultiArray(data=[float(x) for x in cmd]))

    # ------------------------------------------------------------------ the status thread
    def _status_loop(self) -> None:
        """The supervisor: nothing but a check of the camera process once a second (any
        Python work here would hold the interpreter lock the tick thread needs; under
        ``node.rt_priority`` it runs at the tick's priority, so that it is never preempted
        while it holds the lock)."""
        realtime(self.nd.rt_priority)  # refused: the tick thread has said so
        while not self._stop.wait(1.0):
            self._watch_camera()

    def _watch_camera(self) -> None:
        """A camera process that ended (killed, out of memory) is a stop (the tick thread
        reads the end of its pipe) and is started again; ``~/enable`` then resumes. While
        it is down, this thread publishes the status itself."""
        cam = self._cam
        if cam is None or cam.alive() or self._stop.is_set():
            return
        if self.fault is None and self.enabled:
            self._pending_fault = "camera process ended"
        self.log(f"the camera process ended (exit code {cam.proc.exitcode}): starting it "
                 "again")
        done = threading.Event()
        restart = threading.Thread(target=self._restart_camera, args=(done,), daemon=True)
        restart.start()
        while not done.wait(1.0 / self.nd.status_hz) and not self._stop.is_set():
            try:
                level, text, values, sv = self._status_payload()
                self._status_here(level, text, values, sv)
            except Exception as exc:  # noqa: BLE001
                self.log(f"status: {type(exc).__name__}: {exc}")

    def _restart_camera(self, done: threading.Event) -> None:
        old = self._cam
        try:
            self._cam = self._start_camera()
            self.log("the camera process is up again: publish true on "
                     f"{self.nd.enable_topic} to resume")
        except RuntimeError as exc:
            self.log(str(exc))
        finally:
            done.set()
        if old is not None and old is not self._cam:
            old.close()

    def _status_here(self, level: int, text: str, values: list[tuple[str, str]],
                     sv: list[float]) -> None:
        if self._status_wr is None:
            bus = self.bus
            if bus is None:
                raise RuntimeError("the node is stopped (no DDS bus)")
            self._status_wr = bus.writer(self.nd.status_topic, M.DiagnosticArray)
            self._state_wr = bus.writer(self.nd.state_topic, M.Float64MultiArray)
        status, state = M.status_messages(self.nd.name, self.cfg.robot.name, level, text,
                                          values, sv)
        self._status_wr.write(status)
        self._state_wr.write(state)

    def state_text(self) -> tuple[int, str]:
        """``(diagnostic level, message)`` of the node's current state."""
        if self.fault is not None:
            return 2, f"stopped: {self.fault}"
        if not self.enabled:
            return 1, "disabled"
        if not self._have_info:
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

    def _send_status(self) -> None:
        """Hand ``~/status`` and ``~/state`` to the camera process, which publishes them
        (their serialization stays out of this process)."""
        cam = self._cam
        if cam is None or self._cam_dead:
            return
        try:
            cam.conn.send(("status", *self._status_payload()))
        except (OSError, ValueError):
            self._cam_dead = True

    def _status_payload(self) -> tuple[int, str, list[tuple[str, str]], list[float]]:
        level, text = self.state_text()
        sv = self.state_vector()
        st = self.stats
        values = [("nu", f"{sv[1]:.6g}"), ("phase", f"{sv[2]:.0f}"),
                  ("lambda", f"{sv[3]:.6g}"), ("sigma2", f"{sv[4]:.6g}"),
                  ("depths_m", ", ".join(f"{z:.4f}" for z in sv[8:])),
                  ("tracker", "tracking" if self._initialized else "searching"),
                  ("ticks", str(st.ticks)), ("images", str(st.images)),
                  ("frames", str(st.frames)), ("frames_dropped", str(st.frames_dropped)),
                  ("commands", str(st.commands)), ("commands_on_frame", str(st.pulled)),
                  ("rejected", str(st.rejected)), ("last_rejected", self.last_reject),
                  ("tick_late_max_ms", f"{st.late_max_s * 1e3:.3f}"),
                  ("tick_cost_mean_us", f"{st.busy_s / max(st.ticks, 1) * 1e6:.1f}")]
        return level, text, values, sv
