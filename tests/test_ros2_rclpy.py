"""Interop with ROS 2's own client library: an rclpy node (the ``ros-jazzy-rclpy`` wheels
from PyPI, Fast DDS) publishes the camera (``sensor_msgs/Image`` of the target's four dots,
``CameraInfo``) and the joint states, and receives ``vsasfm node``'s commands
(``std_msgs/Float64MultiArray``) and status (``diagnostic_msgs/DiagnosticArray``).

Skipped unless ``rclpy``, ``sensor_msgs``, ``std_msgs`` and ``diagnostic_msgs`` import (CI
installs them only with ``VSASFM_CI_ROS=1``, see ``.ci/run``). Both sides stay on this
machine: Cyclone DDS on the loopback interface (``CYCLONEDDS_URI``), Fast DDS with
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``; a random domain id per run.
"""

from __future__ import annotations

import array
import gc
import os
import random
import time
from pathlib import Path

import numpy as np
import pytest

from vsasfm.robots.afma6 import AFMA6_JOINT_NAMES

pytest.importorskip("cyclonedds")
if os.environ.get("VSASFM_ROS_INTEROP") != "1":
    # run on its own (.ci/run does, with VSASFM_CI_ROS=1): inside the whole suite on the 2-core
    # machine its fake robot, an rclpy node in pytest's process, stalled its joint states for
    # 0.6 s in 3 of 3 runs (alone it passes)
    pytest.skip("the rclpy interop test runs on its own: VSASFM_ROS_INTEROP=1",
                allow_module_level=True)
try:  # the third-party rclpy wheels (and their message packages)
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import CameraInfo, Image, JointState
    from std_msgs.msg import Float64MultiArray
except Exception as exc:  # noqa: BLE001  (ImportError, or a missing shared library)
    pytest.skip(f"rclpy wheels not importable ({type(exc).__name__}: {exc})",
                allow_module_level=True)

from test_ros2_loop import STARTUP_S, _spawn, _stop  # noqa: E402
from test_ros2_robot import _dots_image  # noqa: E402


@pytest.mark.slow
def test_rclpy_node_drives_vsasfm_node(tmp_path: Path):
    from vsasfm.sim.config import load

    domain = random.Random(os.getpid() ^ time.time_ns()).randrange(20, 230)
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ["ROS_LOCALHOST_ONLY"] = "1"
    # an interop test (the messages flow both ways), not a timeout test: this loop publishes
    # 640x480 images from Python beside the joints, and on a busy machine one of its turns
    # can outlast the default 0.2 s joint timeout
    sets = [f"node.domain_id={domain}", 'sensing.mode="image"', "node.joint_timeout_s=0.6",
            "node.image_timeout_s=1.0"]
    cfg = load(None, sets)
    img, q0, _ = _dots_image(cfg, radius=9)
    node_proc = _spawn("node", sets, tmp_path / "node.log")
    # the fake robot runs in pytest's process, whose heap after the whole suite makes a full
    # garbage collection pause it for longer than the joint timeout: no collection meanwhile
    gc.collect()
    gc.disable()
    rclpy.init()
    rn = rclpy.create_node("fake_robot")
    got_cmd: list[list[float]] = []
    got_status: list[str] = []
    try:
        from rclpy.qos import qos_profile_sensor_data

        pub_img = rn.create_publisher(Image, "/camera/image_raw", qos_profile_sensor_data)
        pub_info = rn.create_publisher(CameraInfo, "/camera/camera_info",
                                       qos_profile_sensor_data)
        pub_js = rn.create_publisher(JointState, "/joint_states", qos_profile_sensor_data)
        rn.create_subscription(Float64MultiArray, "/forward_velocity_controller/commands",
                               lambda m: got_cmd.append(list(m.data)), 10)
        rn.create_subscription(DiagnosticArray, "/vsasfm/status",
                               lambda m: got_status.append(m.status[0].message), 10)
        data = array.array("B", img.tobytes())
        K = cfg["sensing"]
        t_end = time.time() + STARTUP_S
        k = 0
        while time.time() < t_end:
            now = rn.get_clock().now().to_msg()
            js = JointState(name=list(AFMA6_JOINT_NAMES),
                            position=[float(x) for x in q0], velocity=[0.0] * 6)
            js.header.stamp = now
            pub_js.publish(js)
            if k % 3 == 0:  # ~30 fps against joint states at ~100 Hz
                im = Image(height=img.shape[0], width=img.shape[1], encoding="mono8",
                           is_bigendian=0, step=img.shape[1], data=data)
                im.header.stamp = now
                im.header.frame_id = "camera"
                info = CameraInfo(height=img.shape[0], width=img.shape[1],
                                  distortion_model="plumb_bob", d=[0.0] * 5,
                                  k=[K["px"], 0.0, K["u0"], 0.0, K["py"], K["v0"], 0.0, 0.0,
                                     1.0])
                info.header = im.header
                pub_info.publish(info)
                pub_img.publish(im)
            rclpy.spin_once(rn, timeout_sec=0.01)
            k += 1
            nonzero = [c for c in got_cmd if any(abs(x) > 1e-9 for x in c)]
            if len(nonzero) >= 20 and "servoing" in got_status:
                break
    finally:
        _stop(node_proc)  # first: the camera and joints gone before it would be a timeout
        rn.destroy_node()
        rclpy.shutdown()
        gc.enable()
    log = (tmp_path / "node.log").read_text()
    assert got_status, f"no status reached rclpy\n{log[-2000:]}"
    assert "servoing" in got_status, (got_status[-5:], log[-2000:])
    nonzero = np.array([c for c in got_cmd if any(abs(x) > 1e-9 for x in c)])
    assert nonzero.shape[0] >= 20 and nonzero.shape[1] == 6, log[-2000:]
    assert np.all(np.isfinite(nonzero))
    assert np.all(np.abs(nonzero) <= np.array([0.5, 0.5, 0.5, 0.7, 0.7, 0.7]))
    assert "safety stop" not in log, log[-2000:]
