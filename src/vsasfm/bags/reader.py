"""Read a ROS bag into the in-memory sequence that :func:`vsasfm.experiments.sequence.estimate`
consumes (the same dictionary :func:`~vsasfm.experiments.sequence.read_sequence` builds from
a sequence folder, ``docs/sequences.md``).

Bags are read with ``rosbags`` (pure Python; it carries the ROS 2 message definitions, no ROS
installation): a rosbag2 folder (``metadata.yaml`` + MCAP or sqlite3 storage, Humble to
current), a bare ``.mcap`` or ``.db3`` file, or a ROS 1 ``.bag``. The topics (defaults in
:class:`BagTopics`):

- images: ``sensor_msgs/msg/Image`` (``mono8``, ``mono16``, ``rgb8``, ``bgr8``) or
  ``sensor_msgs/msg/CompressedImage`` (PNG, JPEG), decoded to 8-bit grey when the tracker
  asks for them (a frame is a :class:`BagImage`);
- the calibration: the first ``sensor_msgs/msg/CameraInfo`` (``plumb_bob``; ``rational_
  polynomial`` whose ``k4..k6`` are zero), unless a calibration file is given;
- the motion: ``sensor_msgs/msg/JointState`` matched by joint name to a robot
  (:mod:`vsasfm.bags.joints`; the twist is ``J_C(q) q_dot``, ``q_dot`` the message's
  velocities or, when it has none, the central differences of its positions), or
  ``geometry_msgs/msg/TwistStamped`` in the camera frame (ViSP's convention, as
  ``twists.csv``);
- vsasfm's own topics, when the bag has them (``vsasfm record --format rosbag2``):
  ``/vsasfm/sequence`` and ``/vsasfm/target`` (``std_msgs/msg/String``: the sequence
  manifest and ``target.toml``), ``/vsasfm/ground_truth`` and ``/vsasfm/live_estimates``
  (``std_msgs/msg/Float64MultiArray``: the true depths and the live run's estimates, at the
  bag's receive time: the message has no header).

Times are the header stamps (``stamps="receive"``: the bag's receive times), in seconds from
the earliest first stamp of the image and motion topics (kept as ``t0_ns``).

Faults, each a :class:`BagError` (a :class:`vsasfm.errors.ConfigError`, exit 2) on one line:
a topic the estimate needs is not in the bag (the message lists the bag's topics and
types); a topic of another type; an unsupported image encoding or distortion model; a
calibration the frames cannot use (a CameraInfo topic without messages, a non-finite ``k``
or ``d``, another image size than the frames', a CameraInfo that changes mid-bag); a
truncated or corrupt bag; a *time jump*: the stamps of a topic that do not increase, a
motion topic silent for longer than :data:`MAX_MOTION_GAP_S` (and 50 of its median periods):
the estimator integrates the motion, it cannot bridge it, or image and motion stamps that
never overlap (two clocks). A JointState with none of the robot's joints (another
publisher on the topic, a gripper's) is skipped. A gap between *frames* is not a
fault: as in a folder, the estimator predicts across it and the summary lists it.
"""

from __future__ import annotations

import math
import struct
import tempfile
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..experiments.sequence import SequenceError
from .cdr import JointStateDecoder, twist_stamped_le
from .joints import match_joints, robot_joint_names

__all__ = ["BAG_SUFFIXES", "BagError", "BagImage", "BagTopics", "MAX_MOTION_GAP_S",
           "VSASFM_TOPICS", "check_not_a_bag_without_metadata", "is_bag", "read_bag"]


class BagError(SequenceError):
    """A bag that cannot be read as a sequence (one line naming the bag and the topic)."""


#: File suffixes read as a bag (a folder holding ``metadata.yaml`` is a rosbag2 bag too).
BAG_SUFFIXES = (".mcap", ".db3", ".bag")

#: vsasfm's own topics in a bag it wrote.
VSASFM_TOPICS = {"sequence": "/vsasfm/sequence", "target": "/vsasfm/target",
                 "ground_truth": "/vsasfm/ground_truth",
                 "live_estimates": "/vsasfm/live_estimates"}

#: One decoded JointState: ``(stamp ns, names, positions, velocities)``.
_JointMsg = tuple[int, list[str], Sequence[float] | np.ndarray, Sequence[float] | np.ndarray]

#: A motion topic silent for longer than this (and than 50 median periods) is a time jump.
MAX_MOTION_GAP_S = 0.1

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
JOINT_STATE = "sensor_msgs/msg/JointState"
TWIST = "geometry_msgs/msg/TwistStamped"
STRING = "std_msgs/msg/String"
F64_ARRAY = "std_msgs/msg/Float64MultiArray"

#: Raw image encodings read (``sensor_msgs/image_encodings``): bytes per pixel.
ENCODINGS = {"mono8": 1, "mono16": 2, "rgb8": 3, "bgr8": 3}


@dataclass(frozen=True)
class BagTopics:
    """The topics read from a bag. ``twist = None`` with ``joints`` present in the bag: the
    joint states are the motion; ``camera_info = None``: the calibration comes from a file."""

    image: str = "/camera/image_raw"
    camera_info: str | None = "/camera/camera_info"
    joints: str = "/joint_states"
    twist: str | None = None


def is_bag(path: str | Path) -> bool:
    """Whether ``path`` is read as a bag: a folder with ``metadata.yaml``, or a file ending
    in one of :data:`BAG_SUFFIXES`."""
    p = Path(path)
    if p.is_dir():
        return (p / "metadata.yaml").is_file()
    return p.suffix.lower() in BAG_SUFFIXES


def check_not_a_bag_without_metadata(path: str | Path, arg: str) -> None:
    """A folder that holds a bag's storage file (``.mcap``, ``.db3``) but neither
    ``metadata.yaml`` nor ``sequence.toml`` (a copied or half-moved bag): a :class:`BagError`
    naming the storage file, which is read as a bag by itself."""
    p = Path(path)
    if not p.is_dir() or (p / "metadata.yaml").exists() or (p / "sequence.toml").exists():
        return
    files = sorted(f for f in p.iterdir() if f.suffix.lower() in (".mcap", ".db3"))
    if files:
        raise BagError(f"{arg}: {p} holds {files[0].name} but no metadata.yaml (a rosbag2 "
                       f"folder needs it): give the storage file itself, {files[0]}")


class BagImage:
    """One frame of a bag: its label (bag, topic, index, stamp; what an error names) and its
    encoded data, decoded to 8-bit grey by :attr:`image` when the tracker reads it."""

    __slots__ = ("label", "kind", "data", "encoding", "height", "width", "step", "big",
                 "expect")

    def __init__(self, label: str, kind: str, data: Any, encoding: str, height: int = 0,
                 width: int = 0, step: int = 0, big: bool = False,
                 expect: tuple[int, int] | None = None) -> None:
        self.label, self.kind, self.data, self.encoding = label, kind, data, encoding
        self.height, self.width, self.step, self.big = height, width, step, big
        self.expect = expect  # (width, height) of the calibration: a compressed frame's check

    def __str__(self) -> str:
        return self.label

    __repr__ = __str__

    @property
    def image(self) -> np.ndarray:
        """The frame as an 8-bit grey image (H, W)."""
        import cv2

        buf = np.frombuffer(memoryview(self.data), dtype=np.uint8)
        if self.kind == "compressed":
            img = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)
            if img is None:
                raise BagError(f"{self.label}: a {self.encoding!r} CompressedImage that does "
                               "not decode (allowed: PNG, JPEG)")
            if self.expect is not None and (img.shape[1], img.shape[0]) != self.expect:
                raise BagError(_size_mismatch(self.label, img.shape[1], img.shape[0],
                                              self.expect))
            return img
        h, w, step = self.height, self.width, self.step
        rows = buf[:h * step].reshape(h, step)
        enc = self.encoding
        if enc == "mono8":
            return np.ascontiguousarray(rows[:, :w])
        if enc == "mono16":
            px = rows[:, :2 * w].copy().view(">u2" if self.big else "<u2")
            return ((px.astype(np.uint32) + 128) // 257).astype(np.uint8)
        rgb = np.ascontiguousarray(rows[:, :3 * w]).reshape(h, w, 3)
        return cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY if enc == "rgb8" else cv2.COLOR_BGR2GRAY)


# ----------------------------------------------------------------------------- helpers
def _stamp_ns(msg: Any) -> int:
    st = msg.header.stamp
    return int(st.sec) * 1_000_000_000 + int(st.nanosec)


def _size_mismatch(label: str, w: int, h: int, expect: tuple[int, int]) -> str:
    return (f"{label}: a {w}x{h} image, the calibration is for {expect[0]}x{expect[1]} "
            "(its intrinsics are pixels of that size: allowed, a calibration of the images' "
            "own size, e.g. --calibration FILE)")


def _topics_line(conns: dict[str, str]) -> str:
    return ", ".join(f"{t} ({m})" for t, m in sorted(conns.items())) or "none"


def _need(bag: Path, conns: dict[str, str], topic: str, types: tuple[str, ...], what: str,
          hint: str) -> str:
    if topic not in conns:
        raise BagError(f"{bag}: no topic {topic!r} ({what}; {hint}); the bag has: "
                       f"{_topics_line(conns)}")
    if conns[topic] not in types:
        raise BagError(f"{bag}: topic {topic!r} is {conns[topic]} (allowed for {what}: "
                       f"{', '.join(types)})")
    return conns[topic]


def _increasing(bag: Path, topic: str, t_ns: np.ndarray, stamps: str) -> None:
    if t_ns.size == 0:
        raise BagError(f"{bag}: topic {topic!r} has no messages")
    if stamps == "header" and t_ns.size > 1 and not np.any(t_ns):
        raise BagError(f"{bag}: {topic}: every header stamp is zero (the publisher does not "
                       "stamp its messages; use --stamps receive for the bag's receive times)")
    bad = np.flatnonzero(np.diff(t_ns) <= 0)
    if bad.size:
        i = int(bad[0])
        raise BagError(f"{bag}: {topic}: time jump: message {i + 1} is stamped "
                       f"{t_ns[i + 1] * 1e-9:.9f} s after {t_ns[i] * 1e-9:.9f} s (the {stamps} "
                       "stamps must increase strictly"
                       + ("; --stamps receive uses the bag's receive times)" if stamps == "header"
                          else ")"))


def _motion_gaps(bag: Path, topic: str, t_ns: np.ndarray) -> None:
    d = np.diff(t_ns) * 1e-9
    if d.size == 0:
        raise BagError(f"{bag}: {topic}: one message; the motion needs at least two")
    lim = max(MAX_MOTION_GAP_S, 50.0 * float(np.median(d)))
    bad = np.flatnonzero(d > lim)
    if bad.size:
        i = int(bad[0])
        raise BagError(f"{bag}: {topic}: time jump: no motion for {d[i]:.4g} s after "
                       f"{t_ns[i] * 1e-9:.9f} s (at most {lim:.4g} s: the estimator integrates "
                       "the motion and cannot bridge a longer silence)")


def calibration_from_camera_info(msg: Any, where: str) -> Any:
    """The :class:`vsasfm.vision.calibration.Calibration` of a ``CameraInfo`` message
    (``plumb_bob``, or ``rational_polynomial`` without its rational terms ``k4..k6``)."""
    from ..vision.calibration import Calibration
    from ..vision.intrinsics import CameraIntrinsics

    # ROS 1 spells the matrices D, K (ROS 2: d, k)
    K = np.asarray(msg.k if hasattr(msg, "k") else msg.K,
                   dtype=np.float64).reshape(3, 3)
    if not np.all(np.isfinite(K)):
        raise BagError(f"{where}: k = {K.ravel().tolist()} (allowed: finite values)")
    if not (K[0, 0] > 0 and K[1, 1] > 0) or K[0, 1] != 0.0:
        raise BagError(f"{where}: k = {K.ravel().tolist()} (allowed: fx, fy > 0, zero skew)")
    if not (int(msg.width) > 0 and int(msg.height) > 0):
        raise BagError(f"{where}: width x height = {msg.width} x {msg.height} (allowed: > 0)")
    model = str(msg.distortion_model)
    D = [float(x) for x in (msg.d if hasattr(msg, "d") else msg.D)]
    if not all(math.isfinite(x) for x in D):
        raise BagError(f"{where}: d = {D} (allowed: finite values)")
    if model in ("plumb_bob", "radtan", "") and len(D) <= 5:
        D = D + [0.0] * (5 - len(D))
    elif model == "rational_polynomial" and len(D) in (5, 8, 12, 14):
        if any(D[5:8]):
            raise BagError(f"{where}: distortion_model 'rational_polynomial' with k4..k6 = "
                           f"{D[5:8]} is not supported (allowed: plumb_bob, or "
                           "rational_polynomial with k4 = k5 = k6 = 0)")
        if any(D[8:]):
            raise BagError(f"{where}: distortion_model {model!r}: thin-prism / tilt terms "
                           f"{D[8:]} are not supported")
        D = D[:5]
    else:
        raise BagError(f"{where}: distortion_model {model!r} with {len(D)} coefficients is "
                       "not supported (allowed: plumb_bob (5), rational_polynomial (8) with "
                       "k4 = k5 = k6 = 0)")
    intr = CameraIntrinsics(int(msg.width), int(msg.height), float(K[0, 0]), float(K[1, 1]),
                            float(K[0, 2]), float(K[1, 2]))
    return Calibration(intr, (D[0], D[1], D[2], D[3], D[4]), where, "ros-camera_info")


def _info_key(msg: Any) -> tuple[Any, ...]:
    """What a CameraInfo says of the calibration (the fields
    :func:`calibration_from_camera_info` reads)."""
    return (int(msg.width), int(msg.height), str(msg.distortion_model),
            tuple(float(x) for x in (msg.k if hasattr(msg, "k") else msg.K)),
            tuple(float(x) for x in (msg.d if hasattr(msg, "d") else msg.D)))


def _info_tail(raw: Any) -> bytes | None:
    """The bytes of a little-endian CDR CameraInfo after its header (equal tails: the same
    calibration, nothing to deserialize); ``None`` for another encoding."""
    try:
        if bytes(raw[:2]) != b"\x00\x01":
            return None
        (n,) = struct.unpack_from("<I", raw, 12)  # the frame_id's length
        return bytes(raw[16 + n:])
    except struct.error:
        return None


def _image_entry(bag: Path, topic: str, i: int, t_s: float, msg: Any, msgtype: str,
                 size: tuple[int, int]) -> BagImage:
    """The frame ``i``; ``size``: the calibration's ``(width, height)`` it must have."""
    label = f"{bag}: {topic}[{i}] (t = {t_s:.6f} s)"
    if msgtype == COMPRESSED:
        fmt = str(msg.format).lower()
        if "compresseddepth" in fmt or not ("png" in fmt or "jpeg" in fmt or "jpg" in fmt):
            raise BagError(f"{label}: CompressedImage format {msg.format!r} is not supported "
                           "(allowed: png, jpeg)")
        return BagImage(label, "compressed", msg.data, str(msg.format), expect=size)
    enc = str(msg.encoding)
    if enc not in ENCODINGS:
        raise BagError(f"{label}: image encoding {enc!r} is not supported (allowed: "
                       f"{', '.join(ENCODINGS)}; or a CompressedImage)")
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    if h <= 0 or w <= 0 or step < w * ENCODINGS[enc] or len(msg.data) < h * step:
        raise BagError(f"{label}: a {w}x{h} {enc} image with step {step} and {len(msg.data)} "
                       "bytes of data (truncated or inconsistent)")
    if (w, h) != size:
        raise BagError(_size_mismatch(label, w, h, size))
    return BagImage(label, "raw", msg.data, enc, h, w, step, bool(msg.is_bigendian))


def _open(bag: Path) -> Any:
    from rosbags.highlevel import AnyReader

    if not bag.exists():
        raise BagError(f"{bag}: no such bag (allowed: a rosbag2 folder with metadata.yaml, a "
                       ".mcap / .db3 file, or a ROS 1 .bag)")
    return AnyReader([bag])


def _mcap_header(path: Path) -> tuple[str, str] | None:
    """``(profile, library)`` of the MCAP file ``path`` (its Header record), ``None`` when it
    does not start with one."""
    try:
        with open(path, "rb") as f:
            b = f.read(4096)
        if b[:8] != b"\x89MCAP0\r\n" or b[8] != 0x01:
            return None
        (n,) = struct.unpack_from("<I", b, 17)
        profile = b[21:21 + n].decode()
        (m,) = struct.unpack_from("<I", b, 21 + n)
        return profile, b[25 + n:25 + n + m].decode()
    except (OSError, IndexError, struct.error, UnicodeDecodeError):
        return None


def _corrupt(bag: Path, exc: BaseException) -> BagError:
    msg = " ".join(str(exc).split()) or type(exc).__name__
    if "Profile is not ros2" in msg:  # a valid MCAP file of other messages (Foxglove's)
        files = [bag] if bag.is_file() else sorted(bag.glob("*.mcap"))
        head = _mcap_header(files[0]) if files else None
        what = (f"an MCAP file of profile {head[0]!r} written by {head[1]!r}" if head
                else "an MCAP file whose profile is not 'ros2'")
        return BagError(f"{bag}: not a ROS 2 bag: {what} (its channels are not ROS messages, "
                        "e.g. the Foxglove file of `vsasfm export`; allowed: a rosbag2 "
                        "folder, a ROS 2 .mcap or .db3 file, a ROS 1 .bag)")
    return BagError(f"{bag}: truncated or corrupt bag ({msg})")


# ----------------------------------------------------------------------------- the reader
def bag_topics(bag: str | Path) -> dict[str, str]:
    """``topic -> message type`` of a bag."""
    bag = Path(bag)
    try:
        with _open(bag) as rd:
            return {c.topic: c.msgtype for c in rd.connections}
    except BagError:
        raise
    except Exception as exc:
        raise _corrupt(bag, exc) from None


def read_bag(bag: str | Path, topics: BagTopics | None = None, *, target: str | Path | None
             = None, calibration: str | Path | None = None, robot: Any = None,
             stamps: str = "header", latency_s: float | None = None,
             timings: dict[str, float] | None = None) -> dict[str, Any]:
    """The sequence of ``bag`` (the dictionary :func:`vsasfm.experiments.sequence.estimate`
    consumes). ``target``: a ``target.toml`` (else the bag's ``/vsasfm/target``);
    ``calibration``: a calibration file replacing the CameraInfo topic; ``robot``: the robot
    whose joints the joint states drive (a :class:`vsasfm.robots.base.Robot`; else the one
    the bag's ``/vsasfm/sequence`` names); ``stamps``: ``"header"`` or ``"receive"``;
    ``latency_s``: the frames' age when used (else the bag's manifest, else 0).
    ``timings``, if given, receives ``read_s`` (the bag read and deserialized)."""
    import time

    t_start = time.perf_counter()
    bag = Path(bag)
    topics = topics or BagTopics()
    if stamps not in ("header", "receive"):
        raise ConfigError(f"--stamps: {stamps!r} (allowed: 'header', 'receive')")
    try:
        rd = _open(bag)
        rd.open()
    except BagError:
        raise
    except Exception as exc:
        raise _corrupt(bag, exc) from None
    try:
        out = _read(bag, rd, topics, target, calibration, robot, stamps, latency_s)
    except (ConfigError, MemoryError):
        raise
    except Exception as exc:  # a message cut short, a broken chunk: rosbags' own errors
        raise _corrupt(bag, exc) from None
    finally:
        rd.close()
    if timings is not None:
        timings["read_s"] = time.perf_counter() - t_start
    return out


def _read(bag: Path, rd: Any, topics: BagTopics, target: str | Path | None,
          calibration: str | Path | None, robot: Any, stamps: str,
          latency_s: float | None) -> dict[str, Any]:
    from ..estimation.observer import ActiveSfMObserver
    from ..experiments.sequence import _target
    from ..vision.calibration import load_calibration

    conns = {c.topic: c.msgtype for c in rd.connections}
    man = _embedded_manifest(bag, rd, conns)
    m_seq, m_mot = man.get("sequence", {}), man.get("motion", {})
    _need(bag, conns, topics.image, (IMAGE, COMPRESSED), "the camera images", "--image-topic")
    twist_topic = topics.twist
    if twist_topic is None and m_mot.get("kind") == "twists" and (
            robot is None or topics.joints not in conns):  # vsasfm's bag: its twists
        twist_topic = m_mot.get("topic")
    if twist_topic is not None:
        _need(bag, conns, twist_topic, (TWIST,), "the camera twist", "--twist-topic")
        motion = ("twists", twist_topic)
    else:
        _need(bag, conns, topics.joints, (JOINT_STATE,), "the motion: joint states",
              "--joints-topic, or --twist-topic for a TwistStamped in the camera frame")
        motion = ("joints", topics.joints)
        if robot is None:
            robot = _embedded_robot(m_mot)
        if robot is None:
            raise ConfigError(f"--robot: the motion is the joint states of {topics.joints}: "
                              "give the robot they drive (--robot gantry, --robot CONFIG.toml, "
                              "or --set robot.name=\"urdf\" --set robot.urdf=PATH --set "
                              "robot.camera_frame=NAME), or --twist-topic")
    if calibration is None:
        if topics.camera_info is None:
            raise ConfigError("--calibration: required without a camera_info topic")
        _need(bag, conns, topics.camera_info, (CAMERA_INFO,), "the calibration",
              "--camera-info-topic, or --calibration FILE")
    if target is None and VSASFM_TOPICS["target"] not in conns:
        raise ConfigError(f"--target: required ({bag} has no {VSASFM_TOPICS['target']} "
                          "topic): the sequence format's target.toml (docs/sequences.md)")
    wanted = {topics.image, motion[1]}
    if calibration is None:
        wanted.add(str(topics.camera_info))
    for own in ("target", "ground_truth", "live_estimates"):
        if VSASFM_TOPICS[own] in conns:
            wanted.add(VSASFM_TOPICS[own])
    sel = [c for c in rd.connections if c.topic in wanted]
    frames: list[tuple[int, Any, str]] = []
    mot_t: list[int] = []
    mot: list[Any] = []
    cam_info = None
    info_tail: bytes | None = None
    n_info = 0
    target_text = None
    series: dict[str, tuple[list[int], list[Any]]] = {"ground_truth": ([], []),
                                                       "live_estimates": ([], [])}
    jt_cols: list[int] | None = None
    jt_names: tuple[str, ...] = ()
    jt_names_msg: list[str] = []
    if motion[0] == "joints":
        jt_names = robot_joint_names(robot)
    robot_set = set(jt_names)
    other_names: list[str] | None = None  # of a message without any of the robot's joints
    deser = rd.deserialize
    js_decoder = JointStateDecoder()
    for c, t_log, raw in rd.messages(connections=sel):
        topic = c.topic
        if topic == topics.image:
            msg = deser(raw, c.msgtype)
            frames.append((t_log if stamps == "receive" else _stamp_ns(msg), msg, c.msgtype))
        elif topic == motion[1]:
            if motion[0] == "twists":
                fast_t = twist_stamped_le(raw) if rd.is2 else None
                if fast_t is None:
                    msg = deser(raw, c.msgtype)
                    lin, ang = msg.twist.linear, msg.twist.angular
                    fast_t = (_stamp_ns(msg), (lin.x, lin.y, lin.z, ang.x, ang.y, ang.z))
                mot_t.append(t_log if stamps == "receive" else fast_t[0])
                mot.append(fast_t[1])
            else:
                fast_j: _JointMsg | None = js_decoder.decode(raw) if rd.is2 else None
                if fast_j is None:
                    msg = deser(raw, c.msgtype)
                    fast_j = (_stamp_ns(msg), list(msg.name),
                              np.asarray(msg.position, dtype=np.float64),
                              np.asarray(msg.velocity, dtype=np.float64))
                stamp, names, pos, vel = fast_j
                if jt_cols is None or (names is not jt_names_msg and names != jt_names_msg):
                    if robot_set.isdisjoint(names):
                        other_names = other_names or list(names)
                        continue  # another publisher on the topic (a gripper's driver)
                    jt_names_msg = names
                    jt_cols = match_joints(jt_names, names, f"{bag}: {topic}")
                mot_t.append(t_log if stamps == "receive" else stamp)
                n_names = len(names)
                if len(pos) != n_names or len(vel) not in (0, n_names):
                    raise BagError(f"{bag}: {topic}: message {len(mot)}: {n_names} names, "
                                   f"{len(pos)} positions, {len(vel)} velocities (allowed: as "
                                   "many positions as names; velocities as many or none)")
                mot.append((jt_cols, pos, vel))  # columns picked once, after the loop
        elif topic == topics.camera_info:
            if cam_info is None:
                cam_info = deser(raw, c.msgtype)
                info_tail = _info_tail(raw)
            elif info_tail is None or _info_tail(raw) != info_tail:
                # another header, or another calibration: only the second is refused
                msg = deser(raw, c.msgtype)
                if _info_key(msg) != _info_key(cam_info):
                    raise BagError(
                        f"{bag}: {topic}: message {n_info} (stamp {_stamp_ns(msg) * 1e-9:.9f}"
                        f" s) changes the calibration ({_info_change(cam_info, msg)}); one "
                        "calibration per bag is read (--calibration FILE gives it, or split "
                        "the bag)")
            n_info += 1
        elif topic == VSASFM_TOPICS["target"]:
            if target_text is None:
                target_text = str(deser(raw, c.msgtype).data)
        else:
            key = "ground_truth" if topic == VSASFM_TOPICS["ground_truth"] else "live_estimates"
            series[key][0].append(t_log)
            series[key][1].append(np.asarray(deser(raw, c.msgtype).data, dtype=np.float64))
    # --- times
    tf_ns = np.array([f[0] for f in frames], dtype=np.int64)
    tm_ns = np.array(mot_t, dtype=np.int64)
    if not mot_t and other_names is not None:  # only other publishers' joints: name them
        match_joints(jt_names, other_names, f"{bag}: {motion[1]}")
    _increasing(bag, topics.image, tf_ns, stamps)
    _increasing(bag, motion[1], tm_ns, stamps)
    _motion_gaps(bag, motion[1], tm_ns)
    if tf_ns[-1] < tm_ns[0] or tf_ns[0] > tm_ns[-1]:
        raise BagError(f"{bag}: the {stamps} stamps of {topics.image} "
                       f"[{tf_ns[0] * 1e-9:.9f}, {tf_ns[-1] * 1e-9:.9f}] s and of {motion[1]} "
                       f"[{tm_ns[0] * 1e-9:.9f}, {tm_ns[-1] * 1e-9:.9f}] s do not overlap (two "
                       "clocks?" + ("; --stamps receive uses the bag's receive times)"
                                    if stamps == "header" else ")"))
    t0 = int(min(tf_ns[0], tm_ns[0]))
    tf = (tf_ns - t0) * 1e-9
    tm = (tm_ns - t0) * 1e-9
    # --- calibration (the frames must have its size)
    if calibration is not None:
        cal = load_calibration(calibration)
    else:
        if cam_info is None:
            raise BagError(f"{bag}: topic {topics.camera_info!r} has no messages (the "
                           "calibration; --calibration FILE gives it)")
        cal = calibration_from_camera_info(cam_info, f"{bag}: {topics.camera_info}")
    size = (int(cal.intrinsics.width), int(cal.intrinsics.height))
    files = [_image_entry(bag, topics.image, i, float(tf[i]), msg, mt, size)
             for i, (_, msg, mt) in enumerate(frames)]
    # --- motion -> camera twists
    if motion[0] == "twists":
        U = np.ascontiguousarray(np.array(mot, dtype=np.float64).reshape(-1, 6))
    else:
        Q, QD = _joint_arrays(mot)
        if QD is None:
            QD = np.gradient(Q, tm, axis=0)  # no velocities: central differences
        U = np.empty((Q.shape[0], 6))
        for k in range(Q.shape[0]):
            U[k] = robot.camera_jacobian(Q[k]) @ QD[k]
    if not np.all(np.isfinite(U)):
        k = int(np.flatnonzero(~np.all(np.isfinite(U), axis=1))[0])
        raise BagError(f"{bag}: {motion[1]}: message {k}: a non-finite value")
    # --- target
    if target is not None:
        N, uv0, scene = _target(Path(target))
    else:
        with tempfile.TemporaryDirectory() as td:
            p = Path(td) / "target.toml"
            p.write_text(str(target_text))
            try:
                N, uv0, scene = _target(p)
            except SequenceError as exc:
                raise BagError(f"{bag}: {VSASFM_TOPICS['target']}: "
                               f"{str(exc).split(': ', 1)[-1]}") from None
    # --- manifest values (the bag's own, when vsasfm wrote it)
    lat = latency_s if latency_s is not None else m_seq.get("latency_s", 0.0)
    if isinstance(lat, bool) or not isinstance(lat, (int, float)) or not (
            lat >= 0 and math.isfinite(lat)):
        raise ConfigError(f"--latency-s: {lat!r} (allowed: a number >= 0, seconds)")
    undistort = man.get("camera", {}).get("undistort", True)
    est = man.get("estimator", {})
    try:
        observer = ActiveSfMObserver(**{k: est[k] for k in (
            "alpha", "h_mode", "h_min", "h_const", "integrator") if k in est})
    except (TypeError, ValueError) as exc:
        raise BagError(f"{bag}: {VSASFM_TOPICS['sequence']}: [estimator]: {exc}") from None
    seq_tab = {k: m_seq[k] for k in ("max_gap_s",) if k in m_seq}
    out: dict[str, Any] = {
        "dir": bag, "manifest": {"sequence": seq_tab}, "latency_s": float(lat),
        "calibration": cal, "undistort": bool(undistort), "n_points": N, "first_uv": uv0,
        "scene": scene, "skipped_missing": [], "kind": "images", "t_frames": tf,
        "files": files, "t_motion": tm, "twists": U, "observer": observer,
        "z_hat0": float(est.get("z_hat0_m", 0.2)), "t0_ns": t0, "stamps": stamps,
        "topics": {"image": topics.image, "motion": motion[1], "motion_kind": motion[0],
                   "camera_info": None if calibration is not None else topics.camera_info},
        "target_text": target_text if target is None else Path(target).read_text(),
        "bag_manifest": man,
    }
    if motion[0] == "joints":
        out["joint_names"] = jt_names
        out["q"] = Q
        out["qd"] = QD
    for key, pre in (("ground_truth", "gt"), ("live_estimates", "live")):
        ts, vals = series[key]
        if ts and all(v.shape == (N,) for v in vals):
            out[f"{pre}_t"] = (np.array(ts, dtype=np.int64) - t0) * 1e-9
            out[f"{pre}_Z"] = np.array(vals)
    return out


def _info_change(first: Any, msg: Any) -> str:
    """The calibration fields of ``msg`` that differ from ``first``'s, both values."""
    a, b = _info_key(first), _info_key(msg)
    out = []
    if a[:2] != b[:2]:
        out.append(f"{a[0]}x{a[1]} -> {b[0]}x{b[1]}")
    for i, name in ((2, "distortion_model"), (3, "k"), (4, "d")):
        if a[i] != b[i]:
            out.append(f"{name} {list(a[i]) if i > 2 else a[i]} -> "
                       f"{list(b[i]) if i > 2 else b[i]}")
    return "; ".join(out)


def _joint_arrays(mot: list[Any]) -> tuple[np.ndarray, np.ndarray | None]:
    """``(q, q_dot or None)`` (K, n) of ``(columns, positions, velocities)`` per message; one
    gather when the publisher's name list never changed (the usual case)."""
    cols = mot[0][0]
    if all(m[0] is cols and len(m[1]) == len(mot[0][1]) for m in mot):
        Q = np.array([m[1] for m in mot], dtype=np.float64)[:, cols]
        if any(len(m[2]) == 0 for m in mot):
            return Q, None
        return Q, np.array([m[2] for m in mot], dtype=np.float64)[:, cols]
    Q = np.array([np.asarray(m[1], dtype=np.float64)[m[0]] for m in mot])
    if any(len(m[2]) == 0 for m in mot):
        return Q, None
    return Q, np.array([np.asarray(m[2], dtype=np.float64)[m[0]] for m in mot])


def _embedded_manifest(bag: Path, rd: Any, conns: dict[str, str]) -> dict[str, Any]:
    """The ``/vsasfm/sequence`` manifest of a bag vsasfm wrote ({} when there is none)."""
    topic = VSASFM_TOPICS["sequence"]
    if conns.get(topic) != STRING:
        return {}
    sel = [c for c in rd.connections if c.topic == topic]
    for c, _, raw in rd.messages(connections=sel):
        text = str(rd.deserialize(raw, c.msgtype).data)
        try:
            return tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise BagError(f"{bag}: {topic}: not valid TOML ({exc})") from None
    return {}


def _embedded_robot(m_mot: dict[str, Any]) -> Any:
    if m_mot.get("robot") in ("gantry", "afma6"):
        from ..robots import make_robot

        return make_robot("gantry")
    return None


def robot_from_options(robot: str | None, sets: list[str] | None) -> Any:
    """The robot of ``--robot NAME|CONFIG.toml`` and ``--set robot.*=...`` (``None`` when
    neither is given): a shipped name (``gantry``) or a configuration file whose ``[robot]``
    is used (``robot.name = "urdf"``: the URDF arm of ``robot.urdf``, ``robot.camera_frame``)."""
    if robot is None and not sets:
        return None
    from ..robots import make_robot
    from ..sim.config import load, typed
    from ..sim.scene import urdf_robot

    path = None
    over = list(sets or [])
    if robot is not None:
        if robot in ("gantry", "afma6"):
            over.insert(0, 'robot.name="gantry"')
        elif Path(robot).suffix == ".toml":
            path = Path(robot)
        else:
            raise ConfigError(f"--robot: {robot!r} (allowed: 'gantry', or a configuration "
                              "TOML file whose [robot] names the robot, e.g. robot.name = "
                              "\"urdf\" with robot.urdf and robot.camera_frame)")
    cfg = typed(load(path, over))
    name = cfg.robot.name
    if name == "urdf":
        return urdf_robot(cfg)
    if name in ("gantry", "afma6"):
        return make_robot("gantry")
    raise ConfigError(f"robot.name: {name!r} has no joints to match joint_states against "
                      "(allowed: 'gantry', 'urdf'; a free camera's motion is --twist-topic)")


