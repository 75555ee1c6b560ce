"""The command-line side of bags: the options of ``vsasfm estimate BAG`` and ``vsasfm convert``,
and the commands themselves (``vsasfm.cli`` registers them in a few lines). Imports nothing
heavy at module level: ``vsasfm --help`` stays fast."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

__all__ = ["add_bag_options", "add_convert_parser", "check_no_bag_options", "cmd_convert",
           "estimate_bag", "is_bag"]

#: The bag options of ``estimate`` / ``convert`` and their defaults.
_DEFAULTS: dict[str, Any] = {"image_topic": "/camera/image_raw",
                             "camera_info_topic": "/camera/camera_info",
                             "joints_topic": "/joint_states", "twist_topic": None,
                             "calibration": None, "robot": None, "target": None,
                             "stamps": "header", "latency_s": None, "set": None}


def is_bag(path: str | Path) -> bool:
    """Whether ``path`` is read as a bag (see :func:`vsasfm.bags.reader.is_bag`)."""
    from .reader import is_bag as _is_bag

    return _is_bag(path)


def add_bag_options(p: argparse.ArgumentParser, with_set: bool = True) -> None:
    """The options that read a bag (docs/bags.md)."""
    g = p.add_argument_group("bags (SEQUENCE is a rosbag2 folder, a .mcap / .db3 file or a "
                             "ROS 1 .bag; docs/bags.md)")
    g.add_argument("--image-topic", default=_DEFAULTS["image_topic"],
                   help="sensor_msgs/msg/Image (mono8, mono16, rgb8, bgr8) or "
                        "CompressedImage (default: /camera/image_raw)")
    g.add_argument("--camera-info-topic", default=_DEFAULTS["camera_info_topic"],
                   help="sensor_msgs/msg/CameraInfo (plumb_bob; default: /camera/camera_info)")
    g.add_argument("--calibration", type=Path, default=None,
                   help="a calibration file (OpenCV or ROS YAML) replacing the CameraInfo topic")
    g.add_argument("--joints-topic", default=_DEFAULTS["joints_topic"],
                   help="sensor_msgs/msg/JointState matched by joint name to --robot "
                        "(default: /joint_states)")
    g.add_argument("--twist-topic", default=None,
                   help="geometry_msgs/msg/TwistStamped in the camera frame: the motion, "
                        "instead of the joint states")
    g.add_argument("--robot", default=None, help="the robot of the joint states: 'gantry' "
                   "or a configuration TOML whose [robot] names it (e.g. a URDF)")
    if with_set:
        g.add_argument("--set", action="append", metavar="KEY=VALUE",
                       help="override a robot key, e.g. --set robot.urdf=arm.urdf")
    g.add_argument("--target", type=Path, default=None,
                   help="the target.toml of the sequence format (default: the bag's "
                        "/vsasfm/target, written by vsasfm)")
    g.add_argument("--stamps", choices=["header", "receive"], default="header",
                   help="header: the messages' header stamps (default); receive: the bag's "
                        "receive times")
    g.add_argument("--latency-s", type=float, default=None,
                   help="age of a frame when it is used, s (default: the bag's, else 0)")


def check_no_bag_options(args: argparse.Namespace, what: str) -> None:
    """A bag option given with a sequence folder: a one-line error."""
    from ..errors import ConfigError
    from .reader import check_not_a_bag_without_metadata

    check_not_a_bag_without_metadata(getattr(args, "sequence", getattr(args, "src", "")), what)
    for k, v in _DEFAULTS.items():
        if hasattr(args, k) and getattr(args, k) != v:
            opt = "--" + k.replace("_", "-")
            raise ConfigError(f"{opt}: reads a bag; {what} is a sequence folder (its "
                              "sequence.toml gives the topics' equivalents)")


def _read_kw(args: argparse.Namespace) -> dict[str, Any]:
    from .convert import topics_of
    from .reader import robot_from_options

    return {"topics": topics_of(args), "target": args.target,
            "calibration": args.calibration,
            "robot": robot_from_options(args.robot, getattr(args, "set", None)),
            "stamps": args.stamps, "latency_s": args.latency_s}


def estimate_bag(args: argparse.Namespace, timings: dict[str, float] | None = None
                 ) -> dict[str, Any]:
    """``vsasfm estimate BAG``: read the bag, then the estimate of a sequence folder."""
    import time

    from ..experiments.sequence import ESTIMATE_FILES, estimate
    from ..outdir import check_output_folder
    from .reader import read_bag

    # the output folder checked before the bag is read (estimate() checks it again)
    check_output_folder(args.out, "estimate", False, entries=ESTIMATE_FILES,
                        force_opt=None)
    timings = timings if timings is not None else {}
    sq = read_bag(args.sequence, timings=timings, **_read_kw(args))
    t0 = time.perf_counter()
    s = estimate(sq, Path(args.out), every=args.every)
    timings["estimate_s"] = time.perf_counter() - t0
    return s


def add_convert_parser(sub: Any) -> None:
    """``vsasfm convert SRC DST``."""
    pc = sub.add_parser("convert", help="a sequence folder to a ROS 2 bag, or a bag to a "
                        "sequence folder", description="SRC a sequence folder (sequence.toml): "
                        "DST a new rosbag2 bag (MCAP or sqlite3 storage). SRC a bag (rosbag2, "
                        ".mcap, .db3, ROS 1 .bag): DST a new or empty sequence folder "
                        "(docs/bags.md).")
    pc.add_argument("src", help="a sequence folder or a bag")
    pc.add_argument("dst", help="the bag or the sequence folder: a new path, an empty folder or "
                    "one vsasfm convert wrote (its files replaced, yours kept)")
    pc.add_argument("--storage", choices=["mcap", "sqlite3"], default="mcap",
                    help="the bag's storage (folder -> bag; default mcap)")
    add_bag_options(pc)
    pc.set_defaults(func=cmd_convert)


def cmd_convert(args: argparse.Namespace) -> int:
    from .convert import convert

    src = Path(args.src)
    if is_bag(src):
        if args.storage != "mcap":
            from ..errors import ConfigError

            raise ConfigError("--storage: the storage of a bag written from a folder; SRC is "
                              "a bag, DST a sequence folder")
        res = convert(src, args.dst, **_read_kw(args))
        print(f"{res['frames']} frames, {res['motion_samples']} motion samples -> "
              f"{args.dst}/ (sequence)")
    else:
        check_no_bag_options(args, "SRC")
        res = convert(src, args.dst, args.storage)
        n = sum(res["topics"].values())
        print(f"{n} messages on {len(res['topics'])} topics -> {args.dst}/ (rosbag2, "
              f"{res['storage']})")
    return 0
