"""The node's camera process: images from DDS, decoded, tracked, handed over as features.

``vsasfm node`` keeps its 1 kHz tick and its command writer in one process and does
everything image-sized in another (this module, started with the ``spawn`` method):
decoding and tracking hold the interpreter for milliseconds per frame, and in the same
process they delayed the ticks by tens of milliseconds (measured: 49 % of the ticks more
than 2 ms late, the command rate 2.5 % low). Here they cannot: the two processes share no
interpreter lock.

This process has its own DDS participant (same domain, loopback unless ``CYCLONEDDS_URI``
says otherwise) with the image reader (``sensor_msgs/Image`` or ``CompressedImage``) and the
``camera_info`` reader, so that no image crosses a process boundary. For each newest image
(older ones queued behind it are dropped and counted) it checks the stamp, decodes,
tracks, converts the pixels to normalized (undistorted) coordinates and sends the tick
process one small message over a pipe:

- ``("frame", gen, s, stamp, recv_m, sent_m, n_images, n_dropped)``: the features ``s``
  (N, 2) of an image stamped ``stamp`` (s since the epoch) that arrived at ``recv_m``
  (``time.monotonic()``, one clock for both processes: the instant the reader's wait set
  woke with it, before it was taken from DDS and deserialized), sent at ``sent_m``;
- ``("image", gen, recv_m, n_images, n_dropped)``: a valid image that gave no features yet
  (no camera_info, the target not yet identified): it still counts for the image timeout;
- ``("fault", gen, reason)``: a stop (stamp not a time or too old, feature lost or leaving
  the image, non-finite features, an exception); the process then pauses until the tick
  process resumes it;
- ``("reject", gen, topic, why)``, ``("log", gen, text)``, ``("camera_info", gen, text)``.

The tick process sends ``("run", gen)`` (track, re-identifying the target first),
``("pause", gen)`` and ``("status", level, text, values, state)``, which this process
publishes on ``~/status`` and ``~/state`` (with a watch, once a second, of the discovered
publishers: one of another type on a subscribed topic is reported). ``gen`` numbers the
runs, so that a message of an earlier run (a fault sent just before a resume) is
recognized and dropped. The measured joint positions (to identify dots by where the
configured target should appear) are read from a shared array the tick process writes.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import signal
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import SensingError

if TYPE_CHECKING:
    from ..vision.intrinsics import CameraIntrinsics

__all__ = ["CameraProcess", "camera_main"]


class CameraProcess:
    """The tick process's handle on the camera process: start, the pipe, the shared joints."""

    def __init__(self, cfg_dict: dict[str, Any], n_joints: int) -> None:
        ctx = mp.get_context("spawn")  # never fork a process that runs DDS threads
        self.q_shared = ctx.RawArray("d", max(1, n_joints))
        self.q_view = np.frombuffer(self.q_shared, dtype=np.float64)
        self.q_view[:] = math.nan
        self.conn, child = ctx.Pipe(duplex=True)
        self.proc = ctx.Process(target=camera_main, args=(cfg_dict, child, self.q_shared),
                                name="vsasfm-camera", daemon=True)
        self._child = child

    def start(self, timeout: float) -> None:
        """Start the process and wait until it is warm and its readers are open; a
        :class:`~vsasfm.errors.SensingError` (the command line: one line, exit 1) when it
        ends first, says it cannot start, or is not ready within ``timeout`` s."""
        self.proc.start()
        self._child.close()
        end = time.monotonic() + timeout
        said = ""  # what it logged before it ended
        while time.monotonic() < end:
            try:
                if self.conn.poll(0.2):
                    msg = self.conn.recv()
                    if msg[0] == "ready":
                        return
                    if msg[0] == "error":
                        raise SensingError(f"camera process: {msg[2]}")
                    if msg[0] == "log":
                        said = f": {msg[2]}"
            except (EOFError, OSError):  # it ended: the pipe's end
                self.proc.join(timeout=2.0)
            if not self.proc.is_alive():
                raise SensingError(f"camera process ended at start (exit code "
                                       f"{self.proc.exitcode}){said}")
        raise SensingError(f"camera process: not ready within {timeout:.0f} s")

    def alive(self) -> bool:
        return self.proc.is_alive()

    def close(self) -> None:
        try:
            self.conn.send(("stop", 0))
        except (OSError, ValueError):
            pass
        self.proc.join(timeout=3.0)
        if self.proc.is_alive():
            self.proc.terminate()
            self.proc.join(timeout=2.0)
        self.conn.close()


# --------------------------------------------------------------------------- in the child
class _Camera:
    def __init__(self, cfg_dict: dict[str, Any], conn: Any, q_shared: Any) -> None:
        from ..sim.config import typed
        from ..sim.scene import build_scene, intrinsics_of, lens_of

        cfg = self.cfg = typed(cfg_dict)
        self.nd = cfg.node
        self.conn = conn
        self.q = np.frombuffer(q_shared, dtype=np.float64)
        self.scene = build_scene(cfg)
        self.robot = self.scene.robot
        self.N = int(self.scene.s_star.shape[0])
        self.twist = self.nd.output == "twist"
        self.tags = cfg.scene.target == "apriltag"
        self.margin = float(cfg.sensing.margin_px)
        self.K = intrinsics_of(cfg) if self.nd.camera_info == "config" else None
        lens = lens_of(cfg)
        self.dist = None if (lens is None or self.nd.camera_info != "config") else lens[0]
        self.gen = 0
        self.active = False
        self.tracker = self._new_tracker()
        self.images = 0
        self.dropped = 0
        self._reported: set[str] = set()
        self._status: tuple | None = None
        self._warm_up()

    def _new_tracker(self) -> Any:
        if self.tags:
            from ..vision.apriltag import TagTracker

            return TagTracker(list(self.cfg.scene.tag_ids))
        from ..vision.tracker import DotTracker

        return DotTracker(self.N)

    def _warm_up(self) -> None:
        """The tracker's first call imports and compiles (OpenCV, SciPy's assignment)."""
        import cv2

        from ..sim.scene import intrinsics_of
        from . import msgs as M

        K = intrinsics_of(self.cfg)
        sc = self.scene
        s, _, _ = sc.features(self.robot.camera_pose(np.asarray(sc.q0, dtype=np.float64)))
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
        ok, enc = cv2.imencode(".png", img)
        cv2.imdecode(enc, cv2.IMREAD_GRAYSCALE)
        M.Image.deserialize(M.image_message(img, 1.0).serialize())

    def send(self, *msg: Any) -> None:
        self.conn.send(msg)

    def _fault(self, reason: str) -> None:
        self.active = False  # paused until the tick process resumes (a new gen)
        self.send("fault", self.gen, reason)

    def _reject(self, what: str, why: str) -> None:
        self.send("reject", self.gen, what, why)

    # ----------------------------------------------------------------- the loop
    def run(self) -> None:
        from cyclonedds.core import InstanceState, ReadCondition, SampleState, ViewState, WaitSet
        from cyclonedds.util import duration

        from . import msgs as M
        from .dds import Bus, dds_topic

        nd = self.nd
        bus = Bus(nd.domain_id, nd.name)
        if nd.compressed:
            img_rd = bus.reader(nd.image_topic + "/compressed", M.CompressedImage,
                                nd.image_qos)
        else:
            img_rd = bus.reader(nd.image_topic, M.Image, nd.image_qos)
        info_rd = bus.reader(nd.camera_info_topic, M.CameraInfo, "sensor_data")
        self._status_wr = bus.writer(nd.status_topic, M.DiagnosticArray, "reliable")
        self._state_wr = bus.writer(nd.state_topic, M.Float64MultiArray, "reliable")
        self.bus = bus
        img_type = "CompressedImage" if nd.compressed else "Image"
        img_topic = nd.image_topic + ("/compressed" if nd.compressed else "")
        self._expected = {
            dds_topic(img_topic, nd.name): f"sensor_msgs::msg::dds_::{img_type}_",
            dds_topic(nd.camera_info_topic, nd.name): "sensor_msgs::msg::dds_::CameraInfo_",
            dds_topic(nd.joint_states_topic, nd.name): "sensor_msgs::msg::dds_::JointState_",
            dds_topic(nd.enable_topic, nd.name): "std_msgs::msg::dds_::Bool_",
        }
        from .clock import realtime

        if nd.rt_priority > 1:  # one below the tick thread's; refused, the tick says so
            realtime(nd.rt_priority - 1)
        ws = WaitSet(bus.live())
        ws.attach(ReadCondition(img_rd, SampleState.Any | ViewState.Any | InstanceState.Any))
        import gc

        gc.collect()
        gc.freeze()  # as the tick process: what setup allocated is never scanned again
        self.send("ready", 0)
        last_info = last_watch = 0.0

        def take_info() -> None:
            infos = [m for m in info_rd.take(N=5) if isinstance(m, M.CameraInfo)]
            for m in infos[-1:]:
                self._on_camera_info(m)

        while True:
            ws.wait(duration(milliseconds=20))
            recv_m, recv_wall = time.monotonic(), time.time()
            if not self._control():
                return
            if nd.camera_info == "topic" and self.K is None:
                take_info()  # no intrinsics yet: before the image
            # the image first (its latency), then the rest of the work: the status the
            # tick process sent, the camera_info, the watch of the publishers' types
            # (samples that only say a writer left, InvalidSample without data, skipped)
            got = [m for m in img_rd.take(N=10) if isinstance(m, (M.Image, M.CompressedImage))]
            if got:
                self.images += len(got)
                self.dropped += len(got) - 1
                if self.active:
                    try:
                        self._on_image(got[-1], recv_m, recv_wall)
                    except Exception as exc:  # noqa: BLE001  (a bad frame must not end us)
                        self._fault(f"image processing: {type(exc).__name__}: {exc}")
            if self._status is not None:
                status, self._status = self._status, None
                self._publish_status(*status)
            now = time.monotonic()
            if nd.camera_info == "topic" and now - last_info > 0.1:
                last_info = now
                take_info()
            if now - last_watch > 1.0:
                last_watch = now
                self._watch_types()

    def _control(self) -> bool:
        """Take the tick process's orders; False to stop."""
        c = self.conn
        while c.poll():
            try:
                msg = c.recv()
            except (EOFError, OSError):
                return False
            kind, gen = msg[0], msg[1]
            if kind == "stop":
                return False
            if kind == "status":  # published after this wake-up's image (the newest)
                self._status = msg[1:]
                continue
            if kind == "run":
                self.gen, self.active = gen, True
                self.tracker = self._new_tracker()  # the target re-identified
            elif kind == "pause":
                self.gen, self.active = gen, False
        return True

    def _publish_status(self, level: int, text: str, values: list[tuple[str, str]],
                        sv: list[float]) -> None:
        from . import msgs as M

        status, state = M.status_messages(self.nd.name, self.cfg.robot.name, level, text,
                                          values, sv)
        self._status_wr.write(status)
        self._state_wr.write(state)

    def _watch_types(self) -> None:
        """A discovered publisher of another type on a subscribed topic (DDS does not
        deliver its messages): reported (once per kind by the node)."""
        for topic, tname in self.bus.publications():
            want = self._expected.get(topic)
            if want is not None and tname != want:
                self._reject("/" + topic[3:], f"a publisher of type {tname} (expected "
                             f"{want}): its messages are not received")

    def _decode(self, msg: Any) -> np.ndarray:
        from . import msgs as M

        if isinstance(msg, M.CompressedImage):
            import cv2

            buf = np.frombuffer(msg.data, dtype=np.uint8)
            img = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE) if buf.size else None
            if img is None:
                raise ValueError(f"data: not a decodable image ({len(msg.data)} bytes, "
                                 f"format {msg.format!r}; allowed: JPEG or PNG)")
            return img
        return M.image_array(msg)

    def _on_image(self, msg: Any, recv_m: float, recv_wall: float) -> None:
        from ..vision.tracker import FeatureLostError
        from . import msgs as M

        topic = self.nd.image_topic + ("/compressed" if self.nd.compressed else "")
        stamp = M.time_of(msg.header.stamp)
        if not math.isfinite(stamp):
            self._fault(f"image stamp: not a valid time (sec={msg.header.stamp.sec}, "
                        f"nanosec={msg.header.stamp.nanosec})")
            return
        age = recv_wall - stamp
        if abs(age) > self.nd.max_image_age_s:
            self._fault(f"image stamp: {age:+.3f} s from now (allowed: within "
                        f"node.max_image_age_s = {self.nd.max_image_age_s} s)")
            return
        try:
            img = self._decode(msg)
        except ValueError as exc:
            self._reject(topic, str(exc))
            return
        K = self.K
        if K is None:  # no camera_info yet: the image counts as arrived, gives no features
            self.send("image", self.gen, recv_m, self.images, self.dropped)
            return
        if img.shape != (K.height, K.width):
            self._reject(topic, f"height, width: {img.shape[0]} x {img.shape[1]} (camera_info "
                         f"says {K.height} x {K.width})")
            return
        tr = self.tracker
        try:
            if not tr.initialized:
                uv = tr.initialize(img) if self.tags else tr.initialize(img, self._expected_uv(K))
            else:
                uv = tr.track(img)
        except FeatureLostError as exc:
            if tr.initialized:
                self._fault(f"feature lost: {exc}")
            else:
                self._tracker_wait(str(exc), recv_m)
            return
        except ValueError as exc:  # the first image: no dots, or not the right number
            self._tracker_wait(str(exc), recv_m)
            return
        u, v = uv[:, 0], uv[:, 1]
        m = self.margin
        out = np.flatnonzero((u < m) | (v < m) | (u > K.width - 1 - m) | (v > K.height - 1 - m))
        if out.size:
            self._fault(f"feature out of the image: point(s) {out.tolist()}")
            return
        if self.dist is not None:
            from ..vision.calibration import undistort_pixels

            s = undistort_pixels(uv, K, self.dist)
        else:
            s = K.pixel_to_normalized(uv)
        if not np.all(np.isfinite(s)):
            self._fault("features: non-finite after undistortion")
            return
        self.send("frame", self.gen, np.ascontiguousarray(s, dtype=np.float64), stamp, recv_m,
                  time.monotonic(), self.images, self.dropped)

    def _tracker_wait(self, why: str, recv_m: float) -> None:
        self.tracker = self._new_tracker()
        self.send("image", self.gen, recv_m, self.images, self.dropped)
        key = f"tracker: {why[:40]}"
        if key not in self._reported:
            self._reported.add(key)
            self.send("log", self.gen, "waiting for the target: cannot identify it in the "
                      f"image ({why})")

    def _expected_uv(self, K: CameraIntrinsics) -> np.ndarray:
        """Where the target's points should be in the image of intrinsics ``K``: the
        configured target seen from the camera pose of the measured joints (the dots are
        identified by this geometry)."""
        q = np.array(self.q, dtype=np.float64)  # a copy of the shared array
        if self.twist or q.size != int(self.robot.n_dof) or not np.all(np.isfinite(q)):
            q = np.asarray(self.scene.q0, dtype=np.float64)
        s, _, _ = self.scene.features(self.robot.camera_pose(q))
        if self.dist is not None:
            from ..core import kernels as Kk

            sd = np.empty_like(s)
            Kk.distort_points_into(np.ascontiguousarray(s), self.dist, sd)
            s = sd
        return K.normalized_to_pixel(s)

    def _on_camera_info(self, msg: Any) -> None:
        from ..vision.intrinsics import CameraIntrinsics

        topic = self.nd.camera_info_topic
        k = list(msg.k)
        try:
            K = CameraIntrinsics(px=float(k[0]), py=float(k[4]), u0=float(k[2]),
                                 v0=float(k[5]), width=int(msg.width), height=int(msg.height))
        except (ValueError, TypeError) as exc:
            self._reject(topic, f"k, width, height: {exc}")
            return
        d = [float(x) for x in msg.d]
        if not all(math.isfinite(x) for x in d):
            self._reject(topic, f"d: {d} (allowed: finite values)")
            return
        dist = None
        if any(x != 0.0 for x in d):
            if msg.distortion_model not in ("plumb_bob", "rational_polynomial") or len(d) < 5:
                self._reject(topic, f"distortion_model: {msg.distortion_model!r} with "
                             f"{len(d)} coefficients (allowed: plumb_bob k1, k2, p1, p2, k3)")
                return
            if any(x != 0.0 for x in d[5:]):  # rational k4..k6 (thin prism, tilt): not modeled
                self._reject(topic, f"distortion_model: {msg.distortion_model!r} with k4..k6 "
                             f"and beyond = {d[5:]} (allowed: plumb_bob, or "
                             "rational_polynomial with k4 = k5 = k6 = 0)")
                return
            dist = np.array(d[:5])
        if self.K is None:
            self.send("camera_info", self.gen, f"camera_info: {K.width}x{K.height}, "
                      f"px={K.px:g}, py={K.py:g}"
                      + ("" if dist is None else f", distortion {np.round(dist, 4).tolist()}"))
        self.dist = dist
        self.K = K


def camera_main(cfg_dict: dict[str, Any], conn: Any, q_shared: Any) -> None:
    """The camera process's entry point (see the module docstring)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C goes to the node, which stops us
    try:
        import cv2

        # one thread: a frame's OpenCV calls are on 50-100 px regions, where waking a
        # worker pool costs more than it gains, and the pool's threads would compete with
        # the tick process for the cores
        cv2.setNumThreads(1)
        cam = _Camera(cfg_dict, conn, q_shared)
    except Exception as exc:  # noqa: BLE001  (reported to the node, which fails to start)
        conn.send(("error", 0, f"{type(exc).__name__}: {exc}"))
        return
    code = 0
    try:
        cam.run()
    except (EOFError, BrokenPipeError):
        pass  # the node went away
    except Exception as exc:  # noqa: BLE001  (said to the node, which starts us again)
        code = 1
        try:
            conn.send(("log", 0, f"camera process: {type(exc).__name__}: {exc}"))
        except OSError:
            pass
    finally:
        conn.close()
        os._exit(code)  # no DDS teardown races at exit (the participant dies with us)
