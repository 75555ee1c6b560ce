"""vsasfm.ros2 without a running bus: the wire format of the messages (against rosbags' CDR
serializer), the image helpers, the braking ramp, joint-name matching, the limit
look-ahead, the node's configuration section and the commands' one-line errors.
The real-time runs over DDS are in tests/test_ros2_loop.py."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

pytest.importorskip("cyclonedds")

from vsasfm.cli import main  # noqa: E402
from vsasfm.errors import ConfigError  # noqa: E402
from vsasfm.ros2 import msgs as M  # noqa: E402
from vsasfm.ros2.dds import LOOPBACK_URI, dds_topic, ensure_loopback  # noqa: E402
from vsasfm.ros2.safety import (  # noqa: E402
    BrakeRamp,
    JointMatcher,
    clip_to_limits,
    default_joint_names,
    limit_ahead,
)
from vsasfm.sim.config import load  # noqa: E402


# ----------------------------------------------------------------------------- wire format
def _rosbags():
    rb = pytest.importorskip("rosbags.typesys")
    return rb.get_typestore(rb.Stores.ROS2_JAZZY)


def _ros_header(ts, sec, ns, frame):
    T = ts.types
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=ns),
                                    frame_id=frame)


def test_image_bytes_equal_rosbags_cdr():
    ts = _rosbags()
    img = (np.arange(12 * 10) % 251).astype(np.uint8).reshape(12, 10)
    ours = M.image_message(img, 12.25, "cam")
    ref = ts.types["sensor_msgs/msg/Image"](
        header=_ros_header(ts, 12, 250_000_000, "cam"), height=12, width=10, encoding="mono8",
        is_bigendian=0, step=10, data=img.reshape(-1))
    assert ours.serialize() == bytes(ts.serialize_cdr(ref, "sensor_msgs/msg/Image"))
    back = M.Image.deserialize(ours.serialize())
    assert isinstance(back.data, bytes)  # one buffer, not a list of integers
    np.testing.assert_array_equal(M.image_array(back), img)


def test_other_messages_equal_rosbags_cdr():
    ts = _rosbags()
    T = ts.types
    js = M.JointState(header=M.Header(stamp=M.Time(3, 4), frame_id=""), name=["a", "b"],
                      position=[0.5, -1.0], velocity=[0.1, 0.2], effort=[])
    rjs = T["sensor_msgs/msg/JointState"](header=_ros_header(ts, 3, 4, ""), name=["a", "b"],
                                          position=np.array([0.5, -1.0]),
                                          velocity=np.array([0.1, 0.2]), effort=np.array([]))
    assert js.serialize() == bytes(ts.serialize_cdr(rjs, "sensor_msgs/msg/JointState"))
    fa = M.Float64MultiArray(data=[1.0, 2.0, 3.0])
    rfa = T["std_msgs/msg/Float64MultiArray"](
        layout=T["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0),
        data=np.array([1.0, 2.0, 3.0]))
    assert fa.serialize() == bytes(ts.serialize_cdr(rfa, "std_msgs/msg/Float64MultiArray"))
    tw = M.TwistStamped(header=M.Header(stamp=M.Time(1, 2), frame_id="camera"),
                        twist=M.Twist(M.Vector3(1, 2, 3), M.Vector3(4, 5, 6)))
    V = T["geometry_msgs/msg/Vector3"]
    rtw = T["geometry_msgs/msg/TwistStamped"](
        header=_ros_header(ts, 1, 2, "camera"),
        twist=T["geometry_msgs/msg/Twist"](linear=V(x=1.0, y=2.0, z=3.0),
                                            angular=V(x=4.0, y=5.0, z=6.0)))
    assert tw.serialize() == bytes(ts.serialize_cdr(rtw, "geometry_msgs/msg/TwistStamped"))
    ci = M.CameraInfo(header=M.Header(stamp=M.Time(5, 6), frame_id="c"), height=480, width=640,
                      distortion_model="plumb_bob", d=[0.1, 0, 0, 0, 0],
                      k=[600.0, 0, 319.5, 0, 600, 239.5, 0, 0, 1])
    rci = T["sensor_msgs/msg/CameraInfo"](
        header=_ros_header(ts, 5, 6, "c"), height=480, width=640, distortion_model="plumb_bob",
        d=np.array([0.1, 0, 0, 0, 0.0]), k=np.array([600.0, 0, 319.5, 0, 600, 239.5, 0, 0, 1]),
        r=np.zeros(9), p=np.zeros(12), binning_x=0, binning_y=0,
        roi=T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0,
                                                  do_rectify=False))
    assert ci.serialize() == bytes(ts.serialize_cdr(rci, "sensor_msgs/msg/CameraInfo"))
    da = M.DiagnosticArray(header=M.Header(stamp=M.Time(7, 8)), status=[M.DiagnosticStatus(
        level=2, name="n", message="m", hardware_id="h", values=[M.KeyValue("k", "v")])])
    rda = T["diagnostic_msgs/msg/DiagnosticArray"](
        header=_ros_header(ts, 7, 8, ""), status=[T["diagnostic_msgs/msg/DiagnosticStatus"](
            level=2, name="n", message="m", hardware_id="h",
            values=[T["diagnostic_msgs/msg/KeyValue"](key="k", value="v")])])
    assert da.serialize() == bytes(ts.serialize_cdr(rda, "diagnostic_msgs/msg/DiagnosticArray"))


def test_ros2_type_names_on_the_wire():
    assert M.Image.__idl_typename__ == "sensor_msgs::msg::dds_::Image_"
    assert M.Float64MultiArray.__idl_typename__ == "std_msgs::msg::dds_::Float64MultiArray_"
    assert dds_topic("/camera/image_raw", "vsasfm") == "rt/camera/image_raw"
    assert dds_topic("~/enable", "vsasfm") == "rt/vsasfm/enable"


def test_idl_members_are_the_sequences_and_arrays_of_ros2():
    """The members declared ``Annotated[<Python type>, <IDL type>]`` (for the type checker)
    are, for the binding, the IDL types ``sequence[...]``/``array[...]`` build."""
    from cyclonedds.idl._type_normalize import get_extended_type_hints
    from cyclonedds.idl.types import array, float64, sequence, uint8

    members = get_extended_type_hints

    def idl(t: Any) -> object:  # what the binding keeps of sequence[...] / array[...]
        return t.__metadata__[0]

    assert members(M.Image)["data"] == idl(sequence[uint8])
    assert members(M.CompressedImage)["data"] == idl(sequence[uint8])
    ci = members(M.CameraInfo)
    assert ci["d"] == idl(sequence[float64])
    assert ci["k"] == ci["r"] == idl(array[float64, 9])
    assert ci["p"] == idl(array[float64, 12])
    js = members(M.JointState)
    assert js["name"] == idl(sequence[str])
    assert js["position"] == js["velocity"] == js["effort"] == idl(sequence[float64])
    assert members(M.Float64MultiArray)["data"] == idl(sequence[float64])
    assert members(M.MultiArrayLayout)["dim"] == idl(sequence[M.MultiArrayDimension])
    assert members(M.DiagnosticStatus)["values"] == idl(sequence[M.KeyValue])
    assert members(M.DiagnosticArray)["status"] == idl(sequence[M.DiagnosticStatus])
    # received, a sequence is a list and the image payload one buffer
    js_back = M.JointState.deserialize(M.JointState(name=["a"], position=[1.0]).serialize())
    assert type(js_back.name) is list and type(js_back.position) is list
    im = M.Image.deserialize(M.image_message(np.zeros((2, 3), np.uint8), 1.0).serialize())
    assert type(im.data) is bytes and len(im.data) == 6


def test_image_array_rejects_bad_messages():
    img = np.zeros((4, 5), np.uint8)
    msg = M.image_message(img, 1.0)
    msg.data = msg.data[:-1]
    with pytest.raises(ValueError, match="data: 19 bytes"):
        M.image_array(msg)
    msg = M.image_message(img, 1.0)
    msg.encoding = "yuv422"
    with pytest.raises(ValueError, match="encoding"):
        M.image_array(msg)
    rgb = M.Image(height=1, width=2, encoding="rgb8", step=6, data=bytes([255, 0, 0, 0, 0, 255]))
    assert M.image_array(rgb).shape == (1, 2)


def test_stamps():
    assert M.time_of(M.stamp_of(1234.5)) == pytest.approx(1234.5)
    assert math.isnan(M.time_of(M.Time(sec=1, nanosec=2_000_000_000)))  # not a time


def test_loopback_default(monkeypatch):
    monkeypatch.delenv("CYCLONEDDS_URI", raising=False)
    assert ensure_loopback() == LOOPBACK_URI
    assert 'NetworkInterface name="lo"' in LOOPBACK_URI and "127.0.0.1" in LOOPBACK_URI
    assert "<AllowMulticast>false</AllowMulticast>" in LOOPBACK_URI
    monkeypatch.setenv("CYCLONEDDS_URI", "<CycloneDDS/>")
    assert ensure_loopback() == "<CycloneDDS/>"  # the user's choice is kept


# ----------------------------------------------------------------------------- safety pieces
def test_brake_ramp_within_the_acceleration_limits():
    a = np.array([1.0, 1.0, 1.0, 2.0, 2.0, 2.0])
    ramp = BrakeRamp(a)
    v0 = np.array([0.05, -0.02, 0.0, 0.1, 0.0, -0.3])
    T = ramp.start(10.0, v0)
    assert T == pytest.approx(max(np.abs(v0) / a))
    ts = np.arange(10.0, 10.0 + T + 0.02, 0.01)
    V = np.array([ramp.command(t) for t in ts])
    acc = np.abs(np.diff(V, axis=0)) / 0.01
    assert np.all(acc <= a * (1 + 1e-9))  # never more than the limits
    assert np.all(V[-1] == 0.0) and np.all(ramp.command(10.0 + T) == 0.0)
    d = V / np.where(v0 == 0, 1, v0)  # the direction is kept (uniform scaling)
    assert np.allclose(d[:, [0, 1, 3, 5]], d[:, [0]])
    assert np.all(BrakeRamp(a).command(0.0) == 0)
    assert np.all(ramp.start(0.0, np.full(6, np.nan)) == 0.0)


def test_clip_and_limit_look_ahead():
    vmax = np.array([0.5, 0.5])
    np.testing.assert_allclose(clip_to_limits(np.array([1.0, 0.25]), vmax), [0.5, 0.125])
    assert np.all(clip_to_limits(np.array([np.nan, 0.1]), vmax) == 0)
    q, lo, hi, a = np.array([0.0, 0.0]), np.array([-1.0, -1.0]), np.array([0.1, 1.0]), np.ones(2)
    assert limit_ahead(q, np.array([0.2, 0.2]), a, 0.02, lo, hi) == []  # stops at 0.024
    assert limit_ahead(q, np.array([0.5, 0.2]), a, 0.02, lo, hi) == [0]  # 0.01 + 0.125


def test_joint_matching_by_name():
    m = JointMatcher(["j1", "j2", "j3"])
    q, qd = m.extract(["gripper", "j3", "j1", "j2"], [9.0, 3.0, 1.0, 2.0], [0, 0.3, 0.1, 0.2])
    np.testing.assert_array_equal(q, [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(qd, [0.1, 0.2, 0.3])
    with pytest.raises(ValueError, match=r"joints \['j3'\] missing"):
        m.extract(["j1", "j2"], [1.0, 2.0], [])
    with pytest.raises(ValueError, match="position: 2 values for 3 names"):
        m.extract(["j1", "j2", "j3"], [1.0, 2.0], [])
    with pytest.raises(ValueError, match="non-finite"):
        m.extract(["j1", "j2", "j3"], [1.0, np.nan, 2.0], [])
    q, qd = m.extract(["j1", "j2", "j3"], [1.0, 2.0, 3.0], [])  # drivers without velocity
    assert np.all(np.isnan(qd))


def test_joint_names_of_the_robots():
    from vsasfm.robots import make_robot
    from vsasfm.robots.afma6 import AFMA6_JOINT_NAMES

    assert default_joint_names(make_robot("gantry")) == AFMA6_JOINT_NAMES
    assert default_joint_names(make_robot("gantry"), "a, b,c,d,e,f") == tuple("abcdef")
    r = make_robot("urdf", urdf_path="package:ur5e.urdf", camera_frame="flange")
    assert default_joint_names(r) == tuple(r.joint_names)


# ----------------------------------------------------------------------------- configuration
def test_node_section_validation():
    cfg = load(None, ["node.command_hz=50", 'node.image_topic="/cam/image"'])
    assert cfg["node"]["command_hz"] == 50 and cfg["node"]["name"] == "vsasfm"
    with pytest.raises(ConfigError, match=r"node\.image_topic: 'bad topic' is not allowed"):
        load(None, ['node.image_topic="bad topic"'])
    with pytest.raises(ConfigError, match=r"node\.output: .*allowed: one of 'joints', 'twist'"):
        load(None, ['node.output="effort"'])
    with pytest.raises(ConfigError, match=r"node\.domain_id"):
        load(None, ["node.domain_id=300"])


def test_node_config_cross_checks():
    from vsasfm.ros2.node import check_node_config

    with pytest.raises(ConfigError, match="node.command_hz: must divide run.control_hz"):
        check_node_config(load(None, ["node.command_hz=300"]))
    with pytest.raises(ConfigError, match="node.output: 'twist'"):
        check_node_config(load(None, ['node.output="twist"']))
    with pytest.raises(ConfigError, match="sensing.mode"):
        check_node_config(load(None, ['sensing.mode="ideal"']))


def test_commands_fail_in_one_line(capsys):
    assert main(["node", "--scenario", "default", "--set", 'node.state_topic="a b"']) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "node.state_topic" in err[0]
    assert main(["sim-node", "--scenario", "default", "--fault", "power:1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--fault" in err[0] and "images" in err[0]
    assert main(["node", "--scenario", "default", "--duration", "0"]) == 2
    assert "--duration" in capsys.readouterr().err


# ----------------------------------------------------------------------------- command slots
def _run_slots(ticks, frames, period=0.01):
    """Drive :class:`CommandSlots` as the node's tick does: at each tick time, a command is
    sent when a slot is due, or early when a frame arrived since the last tick and the
    next slot may be pulled. Returns the send times and, per frame, its send delay."""
    from vsasfm.ros2.clock import CommandSlots

    slots = CommandSlots(ticks[0], period)
    sent, delays = [], []
    fi = 0
    pending = None
    for now in ticks:
        while fi < len(frames) and frames[fi] <= now:
            pending, fi = frames[fi], fi + 1
        fresh = pending is not None
        if slots.due(now) or (fresh and slots.may_pull(now)):
            slots.sent(now)
            sent.append(now)
            if fresh:
                delays.append(now - pending)
                pending = None
    return np.array(sent), np.array(delays)


def test_command_slots_one_per_period_and_frames_at_once():
    ticks = np.arange(0.0, 10.0, 1e-3)  # 1 kHz for 10 s
    frames = np.arange(0.0123, 10.0, 1 / 30)  # a 30 fps camera, out of phase
    sent, delays = _run_slots(ticks, frames)
    assert abs(len(sent) - 1000) <= 1  # 100 Hz exactly: one command per slot
    assert np.all(delays <= 1e-3 + 1e-12)  # every frame sent by the tick that first has it
    gaps = np.diff(sent)
    assert gaps.min() >= 0 and gaps.max() <= 0.02 + 1e-9  # between 0 and two periods
    # without frames: the plain schedule
    sent0, _ = _run_slots(ticks, [])
    np.testing.assert_allclose(np.diff(sent0), 0.01, atol=1.5e-3)
    # a camera faster than the commands takes slots early but never more than one ahead
    sent2, _ = _run_slots(ticks, np.arange(0.0, 10.0, 1 / 200))
    assert abs(len(sent2) - 1000) <= 2
    assert np.all(sent2 >= np.arange(len(sent2)) * 0.01 - 0.01 - 1e-9)


def test_command_slots_late_ticks_catch_up_or_skip():
    from vsasfm.ros2.clock import CommandSlots

    s = CommandSlots(0.0, 0.01)
    assert s.due(0.0)
    s.sent(0.0)
    assert not s.due(0.005) and s.may_pull(0.005)
    s.sent(0.005)  # the slot of 0.01 taken early
    assert not s.may_pull(0.006)  # the slot of 0.02 is more than one period ahead
    assert s.due(0.035)  # a late tick: the slot of 0.02 sent late ...
    s.sent(0.035)
    assert s.due(0.036)  # ... and the one of 0.03 caught up by the next tick
    s.sent(0.036)
    assert s.next == pytest.approx(0.04)
    assert s.due(0.1)  # a stall of 6 periods: one command, then the missed slots skipped
    s.sent(0.1)
    assert s.next == pytest.approx(0.11) and not s.due(0.101)
    with pytest.raises(ValueError, match="period"):
        CommandSlots(0.0, 0.0)
