"""Bags and viewer: reading a 30 s bag against estimating on it; an MCAP export against the run.

    python3 benchmarks/bench_bags.py [--seconds 30] [--repeats 3] [--no-export] [--out DIR]

1. A 30 s bag like a real robot's (rosbag2, MCAP storage, written with ``rosbags``): 900
   images 640x480 ``mono8`` (four dark dots, the gantry moving sinusoidally), 900 CameraInfo,
   30 000 ``JointState`` (1 kHz, the gantry's six joints shuffled among eight names) and
   3 000 ``TwistStamped`` (100 Hz). Timed, medians over ``--repeats``:
   ``raw_iterate_s`` (``rosbags`` iterating every message, no deserialization: the floor),
   ``read_s`` (:func:`vsasfm.bags.reader.read_bag`: the messages deserialized, joints
   matched by name, ``J_C(q) q_dot`` for every sample, everything validated; images kept
   encoded), ``estimate_s`` (:func:`vsasfm.experiments.sequence.estimate` on what was read:
   decoding, the dot tracker on every frame, the estimator at every motion sample; once).
2. A 30 s image run (the default scenario, ``sensing.mode = "image"``, 640x480): ``run_s``
   (``vsasfm run`` with its files and figures) against ``export_s``
   (:func:`vsasfm.viewer.mcap.export_mcap` of that folder), once each.

Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), os.pardir, "src"))

from vsasfm.bags.joints import AFMA6_JOINT_NAMES  # noqa: E402
from vsasfm.robots import make_robot  # noqa: E402

W, H, F = 640, 480, 450.0


def write_bag(path: Path, seconds: float) -> dict:
    import cv2
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    robot = make_robot("gantry")
    q0 = np.array([0.0, 0.0, 0.0, 0.2, 0.9, 0.1])
    amp = np.array([0.08, 0.06, 0.02, 0.05, 0.04, 0.05])
    om = 2 * np.pi * np.array([0.35, 0.45, 0.3, 0.4, 0.33, 0.5])
    M0 = robot.camera_pose(q0)
    h = 0.125
    Pc = np.array([[-h, -h, 0.6], [h, -h, 0.62], [h, h, 0.64], [-h, h, 0.6]])
    Pw = (M0[:3, :3] @ Pc.T).T + M0[:3, 3]
    names = ["joint_a", "gripper", "joint_x", "joint_c", "joint_y", "rail", "joint_b", "joint_z"]
    cols = [3, -1, 0, 5, 1, -1, 4, 2]
    base = 1_766_275_200 * 10**9

    def hdr(n: int, frame: str) -> object:
        return Header(stamp=Time(sec=n // 10**9, nanosec=n % 10**9), frame_id=frame)

    def q_of(t: float) -> np.ndarray:
        return q0 + amp * np.sin(om * t)

    msgs = []
    n_img = int(seconds * 30)
    uv0 = None
    roi = T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0,
                                                  do_rectify=False)
    for k in range(n_img):
        t = k / 30
        M = robot.camera_pose(q_of(t))
        P = (M[:3, :3].T @ (Pw - M[:3, 3]).T).T
        uv = np.column_stack([F * P[:, 0] / P[:, 2] + (W - 1) / 2,
                              F * P[:, 1] / P[:, 2] + (H - 1) / 2])
        uv0 = uv if uv0 is None else uv0
        img = np.full((H, W), 220, np.uint8)
        for u, v in uv:
            cv2.circle(img, (int(round(u * 16)), int(round(v * 16))), 12 * 16, 30, -1,
                       cv2.LINE_AA, shift=4)
        n = base + round(t * 1e9)
        msgs.append((n, "img", T["sensor_msgs/msg/Image"](
            header=hdr(n, "camera"), height=H, width=W, encoding="mono8", is_bigendian=0,
            step=W, data=img.ravel())))
        msgs.append((n, "info", T["sensor_msgs/msg/CameraInfo"](
            header=hdr(n, "camera"), height=H, width=W, distortion_model="plumb_bob",
            d=np.zeros(5), k=np.array([F, 0, (W - 1) / 2, 0, F, (H - 1) / 2, 0, 0, 1.0]),
            r=np.eye(3).ravel(), p=np.zeros(12), binning_x=0, binning_y=0, roi=roi)))
    V3 = T["geometry_msgs/msg/Vector3"]
    for k in range(int(seconds * 1000)):
        t = k / 1000
        q, qd = q_of(t), amp * om * np.cos(om * t)
        n = base + round(t * 1e9)
        msgs.append((n, "js", T["sensor_msgs/msg/JointState"](
            header=hdr(n, "base"), name=names,
            position=np.array([q[c] if c >= 0 else 0.0 for c in cols]),
            velocity=np.array([qd[c] if c >= 0 else 0.0 for c in cols]),
            effort=np.zeros(0))))
        if k % 10 == 0:
            u = robot.camera_jacobian(q) @ qd
            msgs.append((n, "tw", T["geometry_msgs/msg/TwistStamped"](
                header=hdr(n, "camera"), twist=T["geometry_msgs/msg/Twist"](
                    linear=V3(x=u[0], y=u[1], z=u[2]), angular=V3(x=u[3], y=u[4], z=u[5])))))
    msgs.sort(key=lambda m: m[0])
    topics = {"img": ("/camera/image_raw", "sensor_msgs/msg/Image"),
              "info": ("/camera/camera_info", "sensor_msgs/msg/CameraInfo"),
              "js": ("/joint_states", "sensor_msgs/msg/JointState"),
              "tw": ("/camera/twist", "geometry_msgs/msg/TwistStamped")}
    t0 = time.perf_counter()
    w = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    w.open()
    conns = {k: w.add_connection(tp, mt, typestore=ts) for k, (tp, mt) in topics.items()}
    counts = dict.fromkeys(topics, 0)
    for n, key, m in msgs:
        w.write(conns[key], n, ts.serialize_cdr(m, topics[key][1]))
        counts[key] += 1
    w.close()
    target = path.parent / "target.toml"
    target.write_text('[scene]\ntarget = "square"\nside_m = 0.25\n\n[first_frame]\nuv_px = ['
                      + ", ".join(f"[{u:.2f}, {v:.2f}]" for u, v in uv0) + "]\n")
    size = sum(f.stat().st_size for f in path.iterdir())
    return {"write_s": time.perf_counter() - t0, "messages": {topics[k][0]: c for k, c in
                                                               counts.items()},
            "bag_mb": size / 2**20, "target": str(target)}


def raw_iterate(path: Path) -> float:
    from rosbags.highlevel import AnyReader

    t0 = time.perf_counter()
    with AnyReader([path]) as rd:
        n = sum(1 for _ in rd.messages())
    assert n > 0
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    from vsasfm.bags.reader import read_bag
    from vsasfm.experiments.sequence import estimate

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-export", action="store_true", help="skip the MCAP export part")
    ap.add_argument("--out", type=Path, default=None, help="keep the files here (new folder)")
    a = ap.parse_args(argv)
    work = a.out or Path(tempfile.mkdtemp(prefix="bench_bags_"))
    work.mkdir(parents=True, exist_ok=True)
    res: dict = {"seconds": a.seconds, "repeats": a.repeats}
    try:
        bag = work / "bag"
        res["bag"] = write_bag(bag, a.seconds)
        robot = make_robot("gantry")
        raw, rd = [], []
        sq = None
        for _ in range(a.repeats):
            raw.append(raw_iterate(bag))
            tm: dict = {}
            sq = read_bag(bag, robot=robot, target=res["bag"]["target"], timings=tm)
            rd.append(tm["read_s"])
        assert sq is not None and tuple(sq["joint_names"]) == AFMA6_JOINT_NAMES
        res["raw_iterate_s"] = statistics.median(raw)
        res["read_s"] = statistics.median(rd)
        res["read_over_raw"] = res["read_s"] / res["raw_iterate_s"]
        t0 = time.perf_counter()
        s = estimate(sq, work / "est", figure=False, warn=lambda m: None)
        res["estimate_s"] = time.perf_counter() - t0
        res["estimate_over_read"] = res["estimate_s"] / res["read_s"]
        res["frames_used"] = s["frames_used"]
        if not a.no_export:
            from vsasfm.cli import main as cli
            from vsasfm.viewer.mcap import export_mcap

            run = work / "run"
            t0 = time.perf_counter()
            cli(["run", "--scenario", "default", "--set", 'sensing.mode="image"', "--set",
                 f"run.duration_s={a.seconds}", "--out", str(run)])
            res["run_s"] = time.perf_counter() - t0
            ex = export_mcap(run, work / "run.mcap")
            res["export_s"] = ex["seconds"]
            res["export_over_run"] = res["export_s"] / res["run_s"]
            res["export_messages"] = ex["messages"]
            res["export_mb"] = (work / "run.mcap").stat().st_size / 2**20
    finally:
        if a.out is None:
            shutil.rmtree(work, ignore_errors=True)
    print(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
