"""``vsasfm node`` against a robot and a camera played by this test over DDS (loopback).

The test process is the robot and the camera (:class:`FakeRobot`: a static image of the
target's four dots as the camera sees them from the home pose, ``camera_info``, joint
states at 125 Hz, and, when asked, the received commands integrated as a forward command
controller would), while ``vsasfm node`` runs as its own process; a
:class:`vsasfm.ros2.watch.NodeWatch` records the node's commands, state and status.

- ``CompressedImage`` input: JPEG, then PNG frames are decoded and tracked (the servo runs,
  the same error from both), a payload that decodes to nothing is ignored and reported;
- the camera process killed: a stop, published; it is started again and ``~/enable``
  resumes;
- a NaN in a joint state and a joint driven toward its limit (it moves on its own, on top
  of the commands), end to end: the command brakes at once (the first command after the
  stop) to zero within the acceleration limits (zero within one command period of the
  ramp's end), the reason is published, ``~/enable`` resumes, and the limit stop comes
  before the joint reaches its limit.

DDS stays on the loopback interface (``CYCLONEDDS_URI``: ``lo``, 127.0.0.1, multicast off),
on a random domain per run.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("cyclonedds")

from test_ros2_loop import (  # noqa: E402
    CMD_PERIOD,
    SMALL,
    STARTUP_S,
    TIMEOUTS,
    _check_stop,
    _domain,
    _spawn,
    _stop,
    _watch,
)
from vsasfm.ros2 import msgs as M  # noqa: E402
from vsasfm.ros2.dds import Bus  # noqa: E402


def _dots_image(cfg, radius: int = 6) -> tuple[np.ndarray, np.ndarray, object]:
    """The target's dots (``radius`` px) as the camera sees them from the home pose
    (anti-aliased); the image, the home joints, the robot."""
    import cv2

    from vsasfm.sim.scene import build_scene, intrinsics_of

    sc = build_scene(cfg)
    K = intrinsics_of(cfg)
    s, _, _ = sc.features(sc.robot.camera_pose(sc.q0))
    uv = K.normalized_to_pixel(s)
    img = np.full((K.height, K.width), 200, np.uint8)
    for u, v in uv:
        cv2.circle(img, (int(round(u * 16)), int(round(v * 16))), radius * 16, 30, -1,
                   lineType=cv2.LINE_AA, shift=4)
    return img, np.asarray(sc.q0, dtype=np.float64), sc.robot


class FakeRobot:
    """The camera and the arm on DDS, from a thread of this process (see the module
    docstring). ``fmt``: ``None`` (``sensor_msgs/Image`` mono8), ``"jpeg"`` or ``"png"``
    (``CompressedImage`` on ``/camera/image_raw/compressed``; may be switched live)."""

    HZ = 250.0

    def __init__(self, domain: int, cfg, fmt: str | None = None) -> None:
        from vsasfm.robots.afma6 import AFMA6_JOINT_NAMES
        from vsasfm.sim.scene import intrinsics_of

        self.img, self.q, self.robot = _dots_image(cfg)
        self.K = intrinsics_of(cfg)
        self.names = list(AFMA6_JOINT_NAMES)
        self.fmt = fmt
        self.bus = Bus(domain, "fake_robot")
        if fmt is None:
            self.img_wr = self.bus.writer("/camera/image_raw", M.Image, "sensor_data")
        else:
            self.img_wr = self.bus.writer("/camera/image_raw/compressed", M.CompressedImage,
                                          "sensor_data")
        self.info_wr = self.bus.writer("/camera/camera_info", M.CameraInfo, "sensor_data")
        self.js_wr = self.bus.writer("/joint_states", M.JointState, "sensor_data")
        self.cmd_rd = self.bus.reader("/forward_velocity_controller/commands",
                                      M.Float64MultiArray)
        self.v = np.zeros(6)
        self.integrate = False
        self.drift: tuple[int, float] | None = None  # (joint, velocity): moves on its own
        self.hist: list[tuple[float, np.ndarray]] = []  # (wall time, q)
        self.nan_once = False
        self.corrupt_once = False
        self.lock = threading.Lock()
        self._stop = threading.Event()
        self._enc: dict[str, bytes] = {}
        self._th = threading.Thread(target=self._run, daemon=True)
        self._th.start()

    def _payload(self) -> M.CompressedImage | M.Image:
        import cv2

        stamp = M.stamp_of(time.time())
        if self.fmt is None:
            msg = M.image_message(self.img, 0.0)
            msg.header.stamp = stamp
            return msg
        if self.fmt not in self._enc:
            ext = ".jpg" if self.fmt == "jpeg" else ".png"
            params = [cv2.IMWRITE_JPEG_QUALITY, 95] if self.fmt == "jpeg" else []
            ok, buf = cv2.imencode(ext, self.img, params)
            assert ok
            self._enc[self.fmt] = buf.tobytes()
        data = self._enc[self.fmt]
        if self.corrupt_once:
            self.corrupt_once = False
            data = b"\x00not an image"
        return M.CompressedImage(header=M.Header(stamp=stamp, frame_id="camera"),
                                 format=f"mono8; {self.fmt} compressed mono8", data=data)

    def _run(self) -> None:
        K = self.K
        info = M.CameraInfo(height=K.height, width=K.width, distortion_model="plumb_bob",
                            d=[0.0] * 5, k=[K.px, 0.0, K.u0, 0.0, K.py, K.v0, 0.0, 0.0, 1.0])
        dt = 1.0 / self.HZ
        t0 = time.monotonic()
        last = t0
        k = 0
        while not self._stop.is_set():
            time.sleep(max(0.0, t0 + k * dt - time.monotonic()))
            now = time.monotonic()
            for m in self.cmd_rd.take(N=20):
                if isinstance(m, M.Float64MultiArray) and len(m.data) == 6:
                    self.v = np.asarray(m.data, dtype=np.float64)
            qd = self.v.copy() if self.integrate else np.zeros(6)
            if self.drift is not None:
                qd[self.drift[0]] += self.drift[1]
            with self.lock:
                if self.integrate:
                    self.q = self.q + qd * (now - last)
                    self.hist.append((time.time(), self.q.copy()))
                q = self.q.copy()
            last = now
            if k % 2 == 0:  # joint states at 125 Hz
                pos = [float(x) for x in q]
                if self.nan_once:
                    self.nan_once = False
                    pos[2] = float("nan")
                self.js_wr.write(M.JointState(
                    header=M.Header(stamp=M.stamp_of(time.time())), name=self.names,
                    position=pos, velocity=[float(x) for x in qd], effort=[]))
            if k % 8 == 0:  # the camera at ~31 fps
                msg = self._payload()
                info.header = msg.header
                self.info_wr.write(info)
                self.img_wr.write(msg)
            k += 1

    def set_joint(self, j: int, value: float) -> None:
        with self.lock:
            self.q = self.q.copy()
            self.q[j] = value

    def q_at(self, wall: float) -> np.ndarray:
        """The joint positions at the wall time ``wall`` (the last integrated before it)."""
        with self.lock:
            before = [q for t, q in self.hist if t <= wall]
        return before[-1] if before else self.q.copy()

    def close(self) -> None:
        self._stop.set()
        self._th.join(timeout=2.0)
        self.bus.close()


def _start(tmp_path: Path, sets: list[str], fmt: str | None):
    from vsasfm.sim.config import load

    domain = int(sets[0].split("=")[1])
    w = _watch(domain)
    node = _spawn("node", sets, tmp_path / "node.log")
    assert w.wait_for(lambda: bool(w.rec.status), STARTUP_S), \
        (tmp_path / "node.log").read_text()[-2000:]
    robot = FakeRobot(domain, load(None, sets), fmt)
    return w, node, robot


def _camera_pid(node_pid: int) -> int | None:
    """The pid of the node's camera process (its child started by multiprocessing's
    spawn, not the resource tracker)."""
    try:
        kids = Path(f"/proc/{node_pid}/task/{node_pid}/children").read_text().split()
    except OSError:
        return None
    for k in kids:
        try:
            cmd = Path(f"/proc/{k}/cmdline").read_bytes().replace(b"\0", b" ")
        except OSError:
            continue
        if b"spawn_main" in cmd and b"resource_tracker" not in cmd:
            return int(k)
    return None


def _nonzero_commands(w, since: float) -> list[np.ndarray]:
    return [np.array(c) for t, c in w.rec.commands if t > since and np.any(c)]


@pytest.mark.slow
def test_compressed_images_jpeg_and_png(tmp_path):
    sets = [f"node.domain_id={_domain()}", 'sensing.mode="image"', "node.compressed=true"]
    sets += TIMEOUTS + SMALL
    w, node, robot = _start(tmp_path, sets, "jpeg")
    try:
        assert w.wait_for(w.servoing, 60.0), w.status_message()
        t1 = time.time()
        assert w.wait_for(lambda: len(_nonzero_commands(w, t1)) >= 30, 10.0)
        f1 = int(w.status_value("frames"))
        nu_jpeg = w.last_state()[1]
        robot.fmt = "png"
        time.sleep(1.5)
        t2 = time.time()
        assert w.wait_for(lambda: len(_nonzero_commands(w, t2)) >= 30, 10.0)
        f2 = int(w.status_value("frames"))
        nu_png = w.last_state()[1]
        robot.corrupt_once = True
        assert w.wait_for(lambda: int(w.status_value("rejected") or 0) >= 1, 5.0)
        last_rejected = w.status_value("last_rejected")
        time.sleep(0.5)
        servoing = w.servoing()
        f3 = int(w.status_value("frames"))
    finally:
        _stop(node)  # first: a robot gone before the node would be a (true) joint timeout
        robot.close()
        w.close()
    log = (tmp_path / "node.log").read_text()
    assert "safety stop" not in log, log[-2000:]
    assert servoing, log[-2000:]
    assert f2 - f1 >= 20 and f3 > f2, (f1, f2, f3)  # both formats tracked, frame by frame
    assert np.isfinite(nu_jpeg) and nu_jpeg > 0
    assert nu_png == pytest.approx(nu_jpeg, rel=0.02)  # the same features from both
    assert "/camera/image_raw/compressed" in last_rejected
    assert "data: not a decodable image" in last_rejected, last_rejected
    assert "ignored a message on /camera/image_raw/compressed: data: not a decodable" in log


@pytest.mark.slow
def test_nan_joint_state_joint_limit_camera_process_over_dds(tmp_path):
    from vsasfm.sim.config import load

    sets = [f"node.domain_id={_domain()}", 'sensing.mode="image"'] + TIMEOUTS + SMALL
    w, node, robot = _start(tmp_path, sets, None)
    out = []
    try:
        assert w.wait_for(w.servoing, 60.0), w.status_message()
        t1 = time.time()
        assert w.wait_for(lambda: len(_nonzero_commands(w, t1)) >= 20, 10.0)
        # a NaN in one joint state: a stop, braking from the last command
        robot.nan_once = True
        out.append(_check_stop(w, "joint_states: position: non-finite value", time.time(),
                               0.0))
        w.enable()
        assert w.wait_for(w.servoing, 5.0), w.status_message()
        t2 = time.time()
        assert w.wait_for(lambda: len(_nonzero_commands(w, t2)) >= 20, 10.0)
        # the robot follows the commands, and one translation joint also moves on its
        # own toward its limit (a lagging driver, a push): from 2 cm short of it at 5 cm/s
        j = 1
        lo, hi = (np.asarray(a) for a in robot.robot.joint_limits())
        robot.set_joint(j, hi[j] - 0.02)
        robot.drift = (j, 0.05)
        robot.integrate = True
        name = robot.names[j]
        out.append(_check_stop(w, f"joint limit: joint(s) ['{name}'] would be crossed",
                               time.time(), out[-1]["fw"], timeout=6.0))
        q_at_stop = robot.q_at(out[-1]["fw"])[j]
        # the camera process killed: a stop, it is started again, ~/enable resumes
        robot.drift, robot.integrate = None, False
        robot.set_joint(j, float(_dots_image(load(None, sets))[1][j]))
        time.sleep(0.3)
        w.enable()
        assert w.wait_for(w.servoing, 5.0), w.status_message()
        cam = _camera_pid(node.pid)
        os.kill(cam, signal.SIGKILL)
        out.append(_check_stop(w, "camera process ended", time.time(), out[-1]["fw"],
                               timeout=5.0))
        assert w.wait_for(lambda: _camera_pid(node.pid) not in (None, cam), STARTUP_S)
        up = (tmp_path / "node.log")
        assert w.wait_for(lambda: "camera process is up again" in up.read_text(), STARTUP_S)
        w.enable()
        assert w.wait_for(w.servoing, 10.0), w.status_message()
        rec = w.rec
    finally:
        _stop(node)  # first: a robot gone before the node would be a (true) joint timeout
        robot.close()
        w.close()
    log = (tmp_path / "node.log").read_text()
    assert log.count("safety stop") == 3, log[-3000:]
    assert "safety stop: joint_states: position: non-finite value" in log
    # detected before the joint reached its limit (the ramp is then what braking needs)
    assert hi[j] - 0.02 < q_at_stop < hi[j], (q_at_stop, hi[j])
    for o in out:
        # the ramp begins with the next command slot after the stop (two periods at most,
        # a slot taken early by a frame; + the delivery on a loaded machine) and ends at
        # zero within one command period of its end (_check_stop)
        first = min(t for t, _ in rec.commands if t > o["fw"])
        assert first - o["fw"] <= 2 * CMD_PERIOD + 0.05, (first - o["fw"], o)
        assert o["zero_after_s"] <= o["ramp_s"] + CMD_PERIOD + 0.1, o
