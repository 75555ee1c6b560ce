"""``vsasfm node`` + ``vsasfm sim-node`` in real time over DDS on the loopback interface.

Each test starts the two commands as processes on a DDS domain of its own (random per run:
other test runs on this machine do not cross-talk) with ``CYCLONEDDS_URI`` restricted to
``lo``, 127.0.0.1, multicast off, and watches the node's ``~/state``, ``~/status`` and
commands from the test process (:class:`vsasfm.ros2.watch.NodeWatch`).

- case 1 converges (nu below 2 % of nu(0) within 20 s of the servo's start), with dots and
  with an AprilTag (the run ends as soon as the criterion is met);
- the stops, in one run: the sim-node's images stop (a camera unplugged), its joint states
  stop, an image whose stamp is not a time, a feature that leaves the image: each brings
  the command to zero by the braking ramp (within the acceleration limits, reaching zero
  within one command period of the ramp's end), the reason is published, and ``~/enable``
  resumes; a joint state with a joint missing, an image with too few bytes and a publisher
  of the wrong type on the joint states topic are ignored and reported.
"""

from __future__ import annotations

import math
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("cyclonedds")

from vsasfm.ros2.dds import LOOPBACK_URI  # noqa: E402

os.environ["CYCLONEDDS_URI"] = LOOPBACK_URI  # this process's participants: loopback only

SRC = Path(__file__).resolve().parents[1] / "src"
#: the processes import and warm up their kernels first (a minute on a loaded machine)
STARTUP_S = 240.0
CMD_PERIOD = 0.01
A_MAX = np.array([1.0, 1.0, 1.0, 2.0, 2.0, 2.0])  # the gantry's acceleration limits
#: timeouts above the defaults (0.25 s, 0.2 s): the machine running CI is shared and loaded;
#: a stall longer than them would be a (correct) stop, and a failed test
TIMEOUTS = ["node.image_timeout_s=0.5", "node.joint_timeout_s=0.4"]
#: a 320x240 camera with the same field of view as the default 640x480 one (the same
#: normalized features, the same servo): a quarter of the rendering and tracking work
SMALL = ["sensing.width=320", "sensing.height=240", "sensing.px=300", "sensing.py=300",
         "sensing.u0=159.5", "sensing.v0=119.5"]


@pytest.fixture(scope="module", autouse=True)
def _need_render_backend() -> None:
    """The sim-node renders its camera (MuJoCo offscreen): skip without a backend, as the
    other image tests do."""
    pytest.importorskip("mujoco")
    from vsasfm.vision.backend import choose_backend

    try:
        choose_backend()
    except Exception:  # noqa: BLE001
        pytest.skip("no offscreen OpenGL backend (see src/vsasfm/vision/README_backend.txt)")


def _domain() -> int:
    return random.Random(os.getpid() ^ time.time_ns()).randrange(20, 230)


def _spawn(cmd: str, sets: list[str], log: Path, extra: list[str] | None = None
           ) -> subprocess.Popen:
    env = dict(os.environ, CYCLONEDDS_URI=LOOPBACK_URI,
               PYTHONPATH=os.pathsep.join([str(SRC), os.environ.get("PYTHONPATH", "")]),
               MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    args = [sys.executable, "-m", "vsasfm.cli", cmd, "--scenario", "default"]
    for s in sets:
        args += ["--set", s]
    args += extra or []
    return subprocess.Popen(args, env=env, stdout=open(log, "w"), stderr=subprocess.STDOUT)


def _stop(*procs: subprocess.Popen) -> None:
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    for p in procs:
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()


def _watch(domain: int):
    from vsasfm.ros2.watch import NodeWatch

    return NodeWatch(domain)


def _start_pair(tmp_path: Path, sets: list[str], faults: list[str] | None = None):
    """The node first (its status topic shows it is up), then the sim-node."""
    w = _watch(int(sets[0].split("=")[1]))
    node = _spawn("node", sets, tmp_path / "node.log")
    assert w.wait_for(lambda: bool(w.rec.status), STARTUP_S), \
        (tmp_path / "node.log").read_text()[-2000:]
    extra = [a for f in (faults or []) for a in ("--fault", f)]
    sim = _spawn("sim-node", sets, tmp_path / "sim.log", extra)
    return w, node, sim


@pytest.mark.slow
@pytest.mark.parametrize("target", ["dots", "apriltag"])
def test_case1_converges_over_dds(target, tmp_path):
    sets = [f"node.domain_id={_domain()}", 'sensing.mode="image"'] + TIMEOUTS + SMALL
    if target == "apriltag":
        sets.append('scene.target="apriltag"')
    w, node, sim = _start_pair(tmp_path, sets)
    try:
        assert w.wait_for(w.servoing, STARTUP_S), (tmp_path / "sim.log").read_text()[-2000:]
        t0 = time.time()
        nu0 = w.last_state()[1]
        ok = w.wait_for(lambda: w.last_state()[1] < 0.02 * nu0 or not w.servoing(), 20.0,
                        poll=0.1)
        ticks = w.status_value("ticks")
        st = w.last_state()
        elapsed = time.time() - t0
    finally:
        _stop(node, sim)
        w.close()
    log = (tmp_path / "node.log").read_text()
    assert "safety stop" not in log, log[-2000:]
    assert ok and st[1] < 0.02 * nu0, (f"nu {st[1]:.4g} vs nu0 {nu0:.4g} after {elapsed:.1f} s"
                                       f" ({ticks} ticks)\n{log[-2000:]}")
    assert np.all(np.isfinite(st[8:])) and np.all(np.array(st[8:]) > 0)  # depth estimates


def _check_stop(w, reason: str, t_from: float, after: float, timeout: float = 3.0) -> dict:
    """Wait for a stop whose status message contains ``reason`` (the fault starts about
    ``t_from``; the previous stop was detected at ``after``); check the braking ramp."""
    timeout += max(0.0, t_from - time.time())
    assert w.wait_for(lambda: reason in w.status_message(), timeout), \
        f"expected a stop '{reason}', status: {w.status_message()!r}"
    assert w.wait_for(lambda: any(s[6] == 1.0 and s[7] > after for _, s in w.rec.state), 1.0)
    st = [s for _, s in w.rec.state if s[6] == 1.0 and s[7] > after]
    assert st, "no stopped state published"
    fw = st[0][7]  # the wall time the stop was detected
    assert w.wait_for(lambda: any(t > fw + 0.05 and all(c == 0.0 for c in cmd)
                                  for t, cmd in w.rec.commands), 3.0)
    cmds = [(t, np.array(c)) for t, c in w.rec.commands]
    i_zero = next(i for i, (t, c) in enumerate(cmds) if t > fw and not np.any(c))
    t_zero = cmds[i_zero][0]
    k = next(i for i, (t, _) in enumerate(cmds) if t > fw)  # the first received after fw
    # a watcher starved by a loaded machine takes the messages of a stretch at once, once it
    # is scheduled again (5 or more within 5 ms, where the node sends one per CMD_PERIOD):
    # servo commands sent before the stop then arrive after fw and precede the ramp. Only
    # then is the ramp found by the order of the commands (one writer's messages arrive in
    # order): those received after fw, up to the zero, that keep one direction, not growing.
    near = [t for t, _ in cmds if fw - 0.5 <= t <= fw + 0.5]
    starved = any(near[i + 4] - near[i] < 0.005 for i in range(len(near) - 4))
    if starved:
        k = i_zero
        while k >= 1 and cmds[k - 1][0] > fw and np.any(cmds[k - 1][1]):
            c, nxt = cmds[k - 1][1], cmds[k][1]
            if np.any(nxt) and (float(nxt @ c) / np.linalg.norm(nxt) / np.linalg.norm(c) <= 0.999
                                or np.linalg.norm(nxt) > np.linalg.norm(c) + 1e-12):
                break
            k -= 1
    after = cmds[k:]
    v0 = cmds[k - 1][1] if k > 0 else np.zeros(6)  # the last command before the ramp
    T = float(np.max(np.abs(v0) / A_MAX))  # the ramp within the acceleration limits
    norms = [float(np.linalg.norm(c)) for _, c in after]
    assert np.all(np.diff(norms) <= 1e-12), norms  # only decreasing
    # the ramp starts from the last command sent, no jump: the first command received after
    # fw (the ramp's first, or one more servo command sent before the stop and still on its
    # way: a loaded machine delivers late) is within the acceleration limits of v0 over two
    # command periods
    step = np.abs(after[0][1] - v0)
    assert np.all(step <= A_MAX * 2 * CMD_PERIOD + 1e-6), (after[0][1], v0, starved)
    # zero within one command period of the ramp's end (+ the delivery on a loaded machine)
    assert t_zero - fw <= T + CMD_PERIOD + 0.1, (t_zero - fw, T)
    # a ramp, not a jump: along one direction (uniform scaling), and no shorter than the
    # deceleration at the limits allows (a tick delayed by the machine makes a larger step
    # between two messages, never a faster deceleration in time)
    ramp = [c for _, c in after if np.any(c)]
    if ramp:
        d0 = ramp[0] / np.linalg.norm(ramp[0])
        assert all(float(c @ d0) / np.linalg.norm(c) > 0.999 for c in ramp)
    assert t_zero - fw >= T - 2 * CMD_PERIOD - 0.02, (t_zero - fw, T)
    return {"reason": reason, "ramp_s": T, "zero_after_s": t_zero - fw, "fw": fw}


@pytest.mark.slow
def test_safety_stops_and_resume(tmp_path):
    sets = [f"node.domain_id={_domain()}", 'sensing.mode="image"'] + TIMEOUTS + SMALL
    faults = ["images:3:1.5", "joints:7:1.0", "badsize:9", "wrongtype:9", "stamp:10.5",
              "leave:13.5"]
    w, node, sim = _start_pair(tmp_path, sets, faults)
    out = []
    try:
        assert w.wait_for(lambda: bool(w.rec.camera_info), STARTUP_S)
        # the sim-node's clock, about (its first frame seen here, discovery may delay it)
        t_sim = w.rec.camera_info[0][1]

        def at(t: float) -> None:  # wait until the sim-node's time t
            time.sleep(max(0.0, t_sim + t - time.time()))

        assert w.wait_for(w.servoing, 10.0)
        out.append(_check_stop(w, "no image", t_sim + 3.0, 0.0))
        at(4.8)
        w.enable()
        assert w.wait_for(w.servoing, 3.0), w.status_message()
        out.append(_check_stop(w, "no joint state", t_sim + 7.0, out[-1]["fw"]))
        at(8.3)
        w.enable()
        assert w.wait_for(w.servoing, 3.0), w.status_message()
        out.append(_check_stop(w, "image stamp: not a valid time", t_sim + 10.5, out[-1]["fw"]))
        at(11.0)
        w.enable()
        assert w.wait_for(w.servoing, 3.0), w.status_message()
        out.append(_check_stop(w, "feature", t_sim + 13.5, out[-1]["fw"], timeout=6.0))
        rejected = int(w.status_value("rejected") or 0)
    finally:
        _stop(node, sim)
        w.close()
    log = (tmp_path / "node.log").read_text()
    assert rejected >= 3, log[-3000:]
    assert "ignored a message on /joint_states: name: joints ['joint_c'] missing" in log
    assert "ignored a message on /camera/image_raw: data:" in log
    assert "a publisher of type std_msgs::msg::dds_::Float64MultiArray_" in log
    assert log.count("safety stop") == 4, log[-3000:]
    print(out)
    assert all(math.isfinite(o["zero_after_s"]) for o in out)
