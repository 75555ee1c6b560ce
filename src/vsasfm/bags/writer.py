"""Write a sequence as a rosbag2 bag (MCAP or sqlite3 storage), with ``rosbags``.

The topics (what :mod:`vsasfm.bags.reader` reads back with its defaults):

=========================== ================================ ==================================
topic                       type                             content
=========================== ================================ ==================================
``/camera/image_raw``       ``sensor_msgs/msg/Image``        the frames (``mono8`` / ``bgr8``),
                                                             stamped at capture
``/camera/camera_info``     ``sensor_msgs/msg/CameraInfo``   the calibration (``plumb_bob``),
                                                             with every frame
``/camera/twist``           ``geometry_msgs/msg/TwistStamped`` the camera twist in the camera
                                                             frame (``twists.csv``)
``/joint_states``           ``sensor_msgs/msg/JointState``   the gantry's ``q``, ``q_dot``
                                                             (``joints.csv``; names
                                                             :data:`~vsasfm.bags.joints.AFMA6_JOINT_NAMES`)
``/tf``                     ``tf2_msgs/msg/TFMessage``       ``world -> camera`` at every frame
``/vsasfm/ground_truth``    ``std_msgs/msg/Float64MultiArray`` the true depths ``Z_i`` (m)
``/vsasfm/live_estimates``  ``std_msgs/msg/Float64MultiArray`` the live run's ``Z_hat_i`` (m)
``/vsasfm/sequence``        ``std_msgs/msg/String``          the manifest: latency, estimator,
                                                             the motion topic (TOML)
``/vsasfm/target``          ``std_msgs/msg/String``          ``target.toml``
=========================== ================================ ==================================

Stamps are the sequence's clock (a simulated run starts at 0 s); the receive time of every
message is its stamp. ``metadata.yaml`` carries the type hashes (``RIHS01_...``) of the
Humble-and-later type store, so ``ros2 bag info`` and Foxglove open the bag. The bag folder is
a vsasfm output (:mod:`vsasfm.outdir`, kind ``bag``): staged and swapped into place complete,
locked while written; a rerun replaces only the files vsasfm wrote there.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..features.points import FloatArray
from .joints import AFMA6_JOINT_NAMES
from .reader import VSASFM_TOPICS, BagError

__all__ = ["BAG_KIND", "STORAGES", "bag_entries", "bag_into", "check_bag_out",
           "write_sequence_bag"]

#: ``--storage`` values.
STORAGES = ("mcap", "sqlite3")

CAMERA_FRAME = "camera"
WORLD_FRAME = "world"


def _typestore() -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_HUMBLE)


def _ns(t: float) -> int:
    return int(round(float(t) * 1e9))


#: The output kind of a bag folder vsasfm writes (:mod:`vsasfm.outdir`).
BAG_KIND = "bag"


def bag_entries(out: Path, storage: str) -> tuple[str, str]:
    """The top-level files of the rosbag2 folder ``out``."""
    return ("metadata.yaml", f"{out.name}_0.{'mcap' if storage == 'mcap' else 'db3'}")


def check_bag_out(out: Path, storage: str = "mcap", arg: str = "--out") -> None:
    """``out`` may receive a bag: a new path, an empty folder or a bag vsasfm wrote (its
    files are replaced, a user's file in it is kept); a :class:`ConfigError` otherwise
    (:func:`vsasfm.outdir.check_output_folder`). Nothing is written."""
    from ..outdir import check_output_folder

    check_output_folder(out, BAG_KIND, False, entries=bag_entries(out, storage), arg=arg,
                        force_opt=None)


def camera_poses(seq: Path, sq: dict[str, Any], t: FloatArray) -> FloatArray | None:
    """``wMc`` (len(t), 4, 4) at the times ``t``: the gantry's forward kinematics of
    ``joints.csv``, else the run's initial pose (``config.toml``) moved with the twists
    (``wMc <- wMc exp(u dt)``, each twist held over its tick); ``None`` without either."""
    from ..experiments.sequence import _read_csv

    jp = seq / "joints.csv"
    cfgp = seq / "config.toml"
    if jp.is_file() and "gantry" in (seq / "sequence.toml").read_text() + (
            cfgp.read_text() if cfgp.is_file() else ""):
        from ..robots import make_robot

        robot = make_robot("gantry")
        _, d = _read_csv(jp)
        idx = np.clip(np.searchsorted(d[:, 0], t - 1e-9), 0, d.shape[0] - 1)
        return np.array([robot.camera_pose(d[i, 1:1 + robot.nq]) for i in idx])
    if not cfgp.is_file():
        return None
    from ..geometry import se3_exp
    from ..sim.config import load
    from ..sim.scene import build_scene

    try:
        scene = build_scene(load(cfgp))
    except ConfigError:
        return None
    M = scene.robot.camera_pose(scene.q0)
    tm, U = sq["t_motion"], sq["twists"]
    out = np.empty((t.size, 4, 4))
    j = 0
    for k in range(tm.size):
        while j < t.size and t[j] <= tm[k] + 1e-9:
            out[j] = M
            j += 1
        if k + 1 < tm.size:
            M = M @ se3_exp(U[k + 1] * (tm[k + 1] - tm[k]))
    out[j:] = M
    return out


def write_sequence_bag(seq: str | Path, out: str | Path, storage: str = "mcap",
                       arg: str = "--out") -> dict[str, Any]:
    """Write the sequence folder ``seq`` (an ``images`` sequence) as a rosbag2 bag ``out``
    (:func:`check_bag_out`; staged and swapped into place complete,
    :func:`vsasfm.outdir.output_folder`). Returns ``{"bag", "topics": {topic: count},
    "storage"}``."""
    from ..outdir import output_folder

    seq, out = Path(seq), Path(out)
    if storage not in STORAGES:
        raise ConfigError(f"--storage: {storage!r} (allowed: {', '.join(STORAGES)})")
    with output_folder(out, BAG_KIND, entries=bag_entries(out, storage), arg=arg,
                       force_opt=None) as stage:
        counts = bag_into(seq, stage, out.name, storage)
    return {"bag": str(out), "topics": counts, "storage": storage}


def bag_into(seq: Path, stage: Path, name: str, storage: str) -> dict[str, int]:
    """Write the bag of the sequence folder ``seq`` into the (empty) folder ``stage`` as the
    rosbag2 bag named ``name`` (its storage file ``NAME_0.mcap``); the message count of
    each topic."""
    import cv2
    from rosbags.rosbag2 import StoragePlugin, Writer

    from ..experiments.sequence import read_sequence

    sq = read_sequence(seq)
    if sq["kind"] != "images":
        raise ConfigError(f"{seq}: features.kind = {sq['kind']!r}: a bag carries images "
                          "(allowed: an 'images' sequence; record it with --sensing image)")
    ts = _typestore()
    T = ts.types
    Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]

    def header(t: float, frame: str = CAMERA_FRAME) -> Any:
        n = _ns(t)
        return Header(stamp=Time(sec=n // 1_000_000_000, nanosec=n % 1_000_000_000),
                      frame_id=frame)

    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    counts: dict[str, int] = {}
    msgs: list[tuple[int, int, str, Any]] = []  # (time, order, topic, message) then sorted

    def put(t: float, topic: str, msg: Any) -> None:
        msgs.append((_ns(t), len(msgs), topic, msg))

    cal = sq["calibration"]
    K = cal.intrinsics
    Kmat = np.array([[K.px, 0.0, K.u0], [0.0, K.py, K.v0], [0.0, 0.0, 1.0]])
    P = np.hstack([Kmat, np.zeros((3, 1))])
    roi = T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0,
                                                  do_rectify=False)
    types = {"/camera/image_raw": "sensor_msgs/msg/Image",
             "/camera/camera_info": "sensor_msgs/msg/CameraInfo",
             "/camera/twist": "geometry_msgs/msg/TwistStamped",
             "/joint_states": "sensor_msgs/msg/JointState", "/tf": "tf2_msgs/msg/TFMessage",
             VSASFM_TOPICS["ground_truth"]: "std_msgs/msg/Float64MultiArray",
             VSASFM_TOPICS["live_estimates"]: "std_msgs/msg/Float64MultiArray",
             VSASFM_TOPICS["sequence"]: "std_msgs/msg/String",
             VSASFM_TOPICS["target"]: "std_msgs/msg/String"}
    t_first = float(min(sq["t_frames"][0], sq["t_motion"][0]))
    put(t_first, VSASFM_TOPICS["sequence"], T["std_msgs/msg/String"](data=_manifest(seq, sq)))
    tgt = Path(sq["manifest"]["target"].get("file", "target.toml"))
    put(t_first, VSASFM_TOPICS["target"], T["std_msgs/msg/String"](
        data=(tgt if tgt.is_absolute() else seq / tgt).read_text()))
    Image, CameraInfo = T["sensor_msgs/msg/Image"], T["sensor_msgs/msg/CameraInfo"]
    for t, f in zip(sq["t_frames"], sq["files"], strict=True):
        img = cv2.imread(str(f), cv2.IMREAD_UNCHANGED)
        if img is not None and img.dtype == np.uint16 and img.ndim == 2:  # 16-bit grey
            enc, bpp = "mono16", 2
            data = np.ascontiguousarray(img.astype("<u2")).view(np.uint8).ravel()
        elif img is None or img.dtype != np.uint8 or img.ndim not in (2, 3):
            raise BagError(f"{f}: not an 8-bit grey or colour image, nor a 16-bit grey one")
        else:
            if img.ndim == 3 and img.shape[2] == 4:
                img = cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
            enc, bpp = ("mono8", 1) if img.ndim == 2 else ("bgr8", 3)
            data = np.ascontiguousarray(img, dtype=np.uint8).ravel()
        h, w = img.shape[:2]
        put(t, "/camera/image_raw", Image(
            header=header(t), height=h, width=w, encoding=enc, is_bigendian=0,
            step=w * bpp, data=data))
        put(t, "/camera/camera_info", CameraInfo(
            header=header(t), height=K.height, width=K.width, distortion_model="plumb_bob",
            d=cal.dist_array.copy(), k=Kmat.ravel().copy(), r=np.eye(3).ravel(),
            p=P.ravel().copy(), binning_x=0, binning_y=0, roi=roi))
    Twist, TwistStamped, V3 = (T["geometry_msgs/msg/Twist"], T["geometry_msgs/msg/TwistStamped"],
                               T["geometry_msgs/msg/Vector3"])
    for t, u in zip(sq["t_motion"], sq["twists"], strict=True):
        put(t, "/camera/twist", TwistStamped(header=header(t), twist=Twist(
            linear=V3(x=float(u[0]), y=float(u[1]), z=float(u[2])),
            angular=V3(x=float(u[3]), y=float(u[4]), z=float(u[5])))))
    jp = seq / "joints.csv"
    if jp.is_file() and sq["manifest"].get("motion", {}).get("robot", "gantry") == "gantry":
        from ..experiments.sequence import _read_csv

        _, d = _read_csv(jp)
        n = (d.shape[1] - 1) // 2
        if n == len(AFMA6_JOINT_NAMES):
            JS = T["sensor_msgs/msg/JointState"]
            for row in d:
                put(row[0], "/joint_states", JS(header=header(row[0], "base"),
                                                name=list(AFMA6_JOINT_NAMES),
                                                position=row[1:1 + n].copy(),
                                                velocity=row[1 + n:].copy(),
                                                effort=np.zeros(0)))
    poses = camera_poses(seq, sq, sq["t_frames"])
    if poses is not None:
        from ..geometry import rot_to_quat

        TS, TF = T["geometry_msgs/msg/TransformStamped"], T["tf2_msgs/msg/TFMessage"]
        Tr, Q = T["geometry_msgs/msg/Transform"], T["geometry_msgs/msg/Quaternion"]
        for t, M in zip(sq["t_frames"], poses, strict=True):
            q = rot_to_quat(M[:3, :3])
            put(t, "/tf", TF(transforms=[TS(
                header=header(t, WORLD_FRAME), child_frame_id=CAMERA_FRAME,
                transform=Tr(translation=V3(x=float(M[0, 3]), y=float(M[1, 3]),
                                            z=float(M[2, 3])),
                             rotation=Q(x=float(q[1]), y=float(q[2]), z=float(q[3]),
                                        w=float(q[0]))))]))
    F64 = T["std_msgs/msg/Float64MultiArray"]
    Layout = T["std_msgs/msg/MultiArrayLayout"]
    for key, pre in (("ground_truth", "gt"), ("live_estimates", "live")):
        if f"{pre}_t" in sq:
            for t, z in zip(sq[f"{pre}_t"], sq[f"{pre}_Z"], strict=True):
                put(t, VSASFM_TOPICS[key], F64(layout=Layout(dim=[], data_offset=0),
                                               data=np.asarray(z, dtype=np.float64)))
    msgs.sort(key=lambda m: (m[0], m[1]))
    # rosbags makes the bag's folder itself and names the storage file after it: the bag
    # named NAME is written below the stage, then its files are moved up into the stage
    tmp = stage / ".bag" / name
    tmp.parent.mkdir()
    w = Writer(tmp, version=9, storage_plugin=plugin)
    w.open()
    try:
        used = {m[2] for m in msgs}
        conns = {tp: w.add_connection(tp, types[tp], typestore=ts) for tp in types if tp in used}
        ser = ts.serialize_cdr
        for t_ns, _, topic, msg in msgs:
            w.write(conns[topic], t_ns, ser(msg, types[topic]))
            counts[topic] = counts.get(topic, 0) + 1
    finally:
        w.close()
    for f in tmp.iterdir():
        f.rename(stage / f.name)
    shutil.rmtree(tmp.parent)
    return counts


def _manifest(seq: Path, sq: dict[str, Any]) -> str:
    """The ``/vsasfm/sequence`` text: the values of ``sequence.toml`` a bag still needs."""
    from ..sim.config import to_toml

    m = sq["manifest"]
    tab: dict[str, dict[str, Any]] = {
        "sequence": {"format": "vsasfm-sequence-bag", "version": 1,
                     "latency_s": float(sq["latency_s"])},
        "camera": {"undistort": bool(sq["undistort"])},
        "motion": {"kind": "twists", "topic": "/camera/twist"},
    }
    if "max_gap_s" in m.get("sequence", {}):
        tab["sequence"]["max_gap_s"] = float(m["sequence"]["max_gap_s"])
    if "description" in m.get("sequence", {}):
        tab["sequence"]["description"] = str(m["sequence"]["description"])
    if isinstance(m.get("estimator"), dict):
        tab["estimator"] = dict(m["estimator"])
    return to_toml(tab)
