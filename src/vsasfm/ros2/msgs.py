"""ROS 2 message types declared for Cyclone DDS under their ROS 2 names on the wire.

A ROS 2 node (rmw over DDS) publishes ``sensor_msgs/msg/Image`` on topic ``/camera/image_raw``
as the DDS type ``sensor_msgs::msg::dds_::Image_`` on the DDS topic ``rt/camera/image_raw``,
serialized as XCDR1 with final extensibility and no key. The structs below declare exactly
those layouts with :class:`cyclonedds.idl.IdlStruct` (``typename=`` the DDS name), so that a
node of ROS 2's own client library and vsasfm exchange messages without any ROS
installation (``/work`` notes: the bytes equal ``rosbags``' CDR serializer).

The image payload (``uint8[] data``) is declared ``sequence<uint8>`` (the type object
other participants see) and then serialized by the binding's machine for ``bytes``: the same
wire format (a 4-byte length then the raw bytes) handled as one buffer, where the
sequence's own machine packs and unpacks a list of integers (a 640x480 frame: well under a
millisecond instead of tens). :func:`_as_buffer` swaps the machine.

Only the messages vsasfm reads or writes are declared; field names and order follow the
``.msg`` files of ROS 2 Jazzy (``builtin_interfaces``, ``std_msgs``, ``sensor_msgs``,
``geometry_msgs``, ``diagnostic_msgs``).
"""

# no ``from __future__ import annotations``: cyclonedds reads the field annotations as types
import math
from dataclasses import dataclass, field
from typing import Annotated

import numpy as np
from cyclonedds.idl import IdlStruct
from cyclonedds.idl._machinery import BytesMachine, StructMachine
from cyclonedds.idl.annotations import final
from cyclonedds.idl.types import array, float64, int32, sequence, uint8, uint32

from ..features.points import FloatArray

__all__ = ["Bool", "CameraInfo", "CompressedImage", "DiagnosticArray", "DiagnosticStatus",
           "Float64MultiArray", "Header", "Image", "JointState", "KeyValue",
           "MultiArrayDimension", "MultiArrayLayout", "RegionOfInterest", "Time", "Twist",
           "TwistStamped", "Vector3", "ROS_TYPES", "image_array", "image_message", "stamp_of",
           "status_messages", "time_of"]


#: The IDL sequences and arrays are declared ``Annotated[<Python type>, <IDL type>]``: the
#: binding reads only the IDL metadata (``sequence(float64)`` is the object
#: ``sequence[float64]`` builds, so the type objects and the wire format are those of
#: ``sequence[float64]``), and a type checker sees the Python type a message holds: the list
#: the binding deserializes, or the ``bytes`` of a buffer (:func:`_as_buffer`).
Float64Seq = Annotated[list[float], sequence(float64)]
Buffer = Annotated[bytes, sequence(uint8)]


def _dds(pkg: str, name: str) -> str:
    return f"{pkg}::msg::dds_::{name}_"


# ----------------------------------------------------------------------------- builtin / std
@final
@dataclass
class Time(IdlStruct, typename=_dds("builtin_interfaces", "Time")):
    sec: int32 = 0
    nanosec: uint32 = 0


@final
@dataclass
class Header(IdlStruct, typename=_dds("std_msgs", "Header")):
    stamp: Time = field(default_factory=Time)
    frame_id: str = ""


@final
@dataclass
class Bool(IdlStruct, typename=_dds("std_msgs", "Bool")):
    data: bool = False


@final
@dataclass
class MultiArrayDimension(IdlStruct, typename=_dds("std_msgs", "MultiArrayDimension")):
    label: str = ""
    size: uint32 = 0
    stride: uint32 = 0


@final
@dataclass
class MultiArrayLayout(IdlStruct, typename=_dds("std_msgs", "MultiArrayLayout")):
    dim: Annotated[list[MultiArrayDimension], sequence(MultiArrayDimension)] = field(
        default_factory=list)
    data_offset: uint32 = 0


@final
@dataclass
class Float64MultiArray(IdlStruct, typename=_dds("std_msgs", "Float64MultiArray")):
    layout: MultiArrayLayout = field(default_factory=MultiArrayLayout)
    data: Float64Seq = field(default_factory=list)


# ----------------------------------------------------------------------------- sensor_msgs
@final
@dataclass
class Image(IdlStruct, typename=_dds("sensor_msgs", "Image")):
    header: Header = field(default_factory=Header)
    height: uint32 = 0
    width: uint32 = 0
    encoding: str = ""
    is_bigendian: uint8 = 0
    step: uint32 = 0
    data: Buffer = b""


@final
@dataclass
class CompressedImage(IdlStruct, typename=_dds("sensor_msgs", "CompressedImage")):
    header: Header = field(default_factory=Header)
    format: str = ""
    data: Buffer = b""


@final
@dataclass
class RegionOfInterest(IdlStruct, typename=_dds("sensor_msgs", "RegionOfInterest")):
    x_offset: uint32 = 0
    y_offset: uint32 = 0
    height: uint32 = 0
    width: uint32 = 0
    do_rectify: bool = False


@final
@dataclass
class CameraInfo(IdlStruct, typename=_dds("sensor_msgs", "CameraInfo")):
    header: Header = field(default_factory=Header)
    height: uint32 = 0
    width: uint32 = 0
    distortion_model: str = ""
    d: Float64Seq = field(default_factory=list)
    k: Annotated[list[float], array(float64, 9)] = field(default_factory=lambda: [0.0] * 9)
    r: Annotated[list[float], array(float64, 9)] = field(default_factory=lambda: [0.0] * 9)
    p: Annotated[list[float], array(float64, 12)] = field(default_factory=lambda: [0.0] * 12)
    binning_x: uint32 = 0
    binning_y: uint32 = 0
    roi: RegionOfInterest = field(default_factory=RegionOfInterest)


@final
@dataclass
class JointState(IdlStruct, typename=_dds("sensor_msgs", "JointState")):
    header: Header = field(default_factory=Header)
    name: Annotated[list[str], sequence(str)] = field(default_factory=list)
    position: Float64Seq = field(default_factory=list)
    velocity: Float64Seq = field(default_factory=list)
    effort: Float64Seq = field(default_factory=list)


# ----------------------------------------------------------------------------- geometry_msgs
@final
@dataclass
class Vector3(IdlStruct, typename=_dds("geometry_msgs", "Vector3")):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@final
@dataclass
class Twist(IdlStruct, typename=_dds("geometry_msgs", "Twist")):
    linear: Vector3 = field(default_factory=Vector3)
    angular: Vector3 = field(default_factory=Vector3)


@final
@dataclass
class TwistStamped(IdlStruct, typename=_dds("geometry_msgs", "TwistStamped")):
    header: Header = field(default_factory=Header)
    twist: Twist = field(default_factory=Twist)


# ----------------------------------------------------------------------------- diagnostic_msgs
@final
@dataclass
class KeyValue(IdlStruct, typename=_dds("diagnostic_msgs", "KeyValue")):
    key: str = ""
    value: str = ""


@final
@dataclass
class DiagnosticStatus(IdlStruct, typename=_dds("diagnostic_msgs", "DiagnosticStatus")):
    level: uint8 = 0  # OK = 0, WARN = 1, ERROR = 2, STALE = 3
    name: str = ""
    message: str = ""
    hardware_id: str = ""
    values: Annotated[list[KeyValue], sequence(KeyValue)] = field(default_factory=list)


@final
@dataclass
class DiagnosticArray(IdlStruct, typename=_dds("diagnostic_msgs", "DiagnosticArray")):
    header: Header = field(default_factory=Header)
    status: Annotated[list[DiagnosticStatus], sequence(DiagnosticStatus)] = field(
        default_factory=list)


def _as_buffer(cls: type[IdlStruct], name: str) -> None:
    """Serialize the ``sequence<uint8>`` member ``name`` of ``cls`` as one buffer (``bytes``
    in, ``bytes`` out; identical bytes on the wire)."""
    idl = cls.__idl__
    idl.populate()
    for machine in (idl.v1_machine, idl.v2_machine):
        if not isinstance(machine, StructMachine):  # a final struct's machine is one
            raise TypeError(f"{cls.__name__}: {type(machine).__name__} is not a struct's "
                            "machine (the struct must be final)")
        machine.members_machines[name] = BytesMachine()


_as_buffer(Image, "data")
_as_buffer(CompressedImage, "data")

#: ROS 2 type name (as ``ros2 topic info`` shows it) -> the declared class.
ROS_TYPES: dict[str, type] = {
    "sensor_msgs/msg/Image": Image, "sensor_msgs/msg/CompressedImage": CompressedImage,
    "sensor_msgs/msg/CameraInfo": CameraInfo, "sensor_msgs/msg/JointState": JointState,
    "std_msgs/msg/Float64MultiArray": Float64MultiArray, "std_msgs/msg/Bool": Bool,
    "geometry_msgs/msg/TwistStamped": TwistStamped,
    "diagnostic_msgs/msg/DiagnosticArray": DiagnosticArray,
}


# ----------------------------------------------------------------------------- helpers
def stamp_of(t: float) -> Time:
    """The ``builtin_interfaces/Time`` of ``t`` seconds (since the epoch)."""
    sec = math.floor(t)
    ns = int(round((t - sec) * 1e9))
    if ns >= 1_000_000_000:
        sec, ns = sec + 1, ns - 1_000_000_000
    return Time(sec=int(sec), nanosec=ns)


def time_of(stamp: Time) -> float:
    """Seconds of a ``builtin_interfaces/Time`` (``nan`` for a nanosecond field out of range,
    which ROS 2 never sends)."""
    if not 0 <= stamp.nanosec < 1_000_000_000:
        return math.nan
    return stamp.sec + 1e-9 * stamp.nanosec


#: Encodings of ``sensor_msgs/Image`` the node reads, and their channels.
ENCODINGS = {"mono8": 1, "8UC1": 1, "rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4}


def image_array(msg: Image) -> np.ndarray:
    """The grey-level image (H, W) uint8 of a ``sensor_msgs/Image`` (a view when mono8).

    Raises ``ValueError`` naming the field for an encoding other than :data:`ENCODINGS` or a
    ``step``/``data`` size that does not match ``height x width``.
    """
    ch = ENCODINGS.get(msg.encoding)
    if ch is None:
        raise ValueError(f"encoding: {msg.encoding!r} (allowed: {', '.join(ENCODINGS)})")
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    if h < 1 or w < 1 or step < w * ch:
        raise ValueError(f"height, width, step: {h} x {w}, step {step} (allowed: >= 1 and "
                         f"step >= width x {ch})")
    if len(msg.data) != h * step:
        raise ValueError(f"data: {len(msg.data)} bytes (expected height x step = {h * step})")
    a = np.frombuffer(msg.data, dtype=np.uint8).reshape(h, step)[:, :w * ch]
    if ch == 1:
        return a
    import cv2

    a = a.reshape(h, w, ch)
    code = {"rgb8": cv2.COLOR_RGB2GRAY, "bgr8": cv2.COLOR_BGR2GRAY,
            "rgba8": cv2.COLOR_RGBA2GRAY, "bgra8": cv2.COLOR_BGRA2GRAY}[msg.encoding]
    return cv2.cvtColor(np.ascontiguousarray(a), code)


def image_message(img: np.ndarray, t: float, frame_id: str = "camera") -> Image:
    """A ``mono8`` ``sensor_msgs/Image`` of a grey-level image (H, W) uint8 stamped ``t``."""
    a = np.ascontiguousarray(img, dtype=np.uint8)
    if a.ndim != 2:
        raise ValueError(f"img: expected a grey-level image (H, W), got shape {a.shape}")
    h, w = a.shape
    return Image(header=Header(stamp=stamp_of(t), frame_id=frame_id), height=h, width=w,
                 encoding="mono8", is_bigendian=0, step=w, data=a.tobytes())


def as_vector(values: object, n: int | None = None) -> FloatArray:
    """A float64 vector of a message's ``sequence<double>`` (``n``: required length)."""
    a = np.asarray(values, dtype=np.float64)
    if a.ndim != 1 or (n is not None and a.shape[0] != n):
        raise ValueError(f"expected {n} values, got {a.shape}")
    return a


def status_messages(node: str, hardware_id: str, level: int, text: str,
                    values: list[tuple[str, str]], state: list[float]
                    ) -> tuple[DiagnosticArray, Float64MultiArray]:
    """The node's ``~/status`` (one ``DiagnosticStatus`` named ``"<node>: servo"``, stamped
    ``state[0]``) and ``~/state`` messages."""
    status = DiagnosticStatus(level=level, name=f"{node}: servo", message=text,
                              hardware_id=hardware_id,
                              values=[KeyValue(k, v) for k, v in values])
    return (DiagnosticArray(header=Header(stamp=stamp_of(state[0])), status=[status]),
            Float64MultiArray(layout=MultiArrayLayout(
                dim=[MultiArrayDimension("state", len(state), 1)]), data=state))
