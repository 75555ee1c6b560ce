"""The live commands' parsers: ``vsasfm node``, ``vsasfm sim-node`` and ``vsasfm track``
(argument parsing only here; the DDS, OpenCV and numba parts are imported when a command
runs, so ``vsasfm --help`` needs neither ``cyclonedds`` nor numba)."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..errors import ConfigError

ConfigOf = Callable[[argparse.Namespace], dict[str, Any]]


def _need_cyclonedds() -> None:
    try:
        import cyclonedds  # noqa: F401
    except ImportError:
        raise ConfigError("vsasfm node / sim-node: the Python package 'cyclonedds' is not "
                          "installed (allowed: pip install 'vsasfm[ros]')") from None


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("config", nargs="?", type=Path, help="configuration TOML file ([node] and "
                   "the run's robot, target, gains, camera)")
    p.add_argument("--scenario", default=None, help="a shipped scenario instead of a file")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a key, e.g. --set node.domain_id=7")


def add_parsers(sub: Any, config_of: ConfigOf) -> None:
    """Register ``node`` and ``sim-node`` on the subparsers ``sub`` of ``vsasfm``."""
    pn = sub.add_parser("node", help="run the servo as a ROS 2 node over DDS (ros extra)",
                        description="Subscribes the camera and the joint states, tracks the "
                                    "target, runs observer + controller at run.control_hz and "
                                    "publishes the velocity command (docs/howto/ros2.md). "
                                    "DDS stays on the loopback interface unless "
                                    "CYCLONEDDS_URI is set.")
    _common(pn)
    pn.add_argument("--duration", type=float, default=None,
                    help="stop after this many seconds (default: until Ctrl-C)")
    pn.set_defaults(func=lambda a: cmd_node(a, config_of))
    ps = sub.add_parser("sim-node", help="the simulated robot and camera on ROS 2 topics "
                        "(ros extra)", description="Publishes rendered images, camera_info "
                        "and joint_states, integrates the received commands in real time.")
    _common(ps)
    ps.add_argument("--duration", type=float, default=None,
                    help="stop after this many seconds (default: until Ctrl-C)")
    ps.add_argument("--fault", action="append", default=[], metavar="KIND:START[:DURATION]",
                    help="inject a fault to rehearse the node's stops: images, joints, stamp, "
                         "leave, badsize, wrongtype (seconds from the start)")
    ps.set_defaults(func=lambda a: cmd_sim_node(a, config_of))


def _duration(v: float | None) -> float | None:
    if v is not None and not (v > 0 and math.isfinite(v)):
        raise ConfigError(f"--duration: {v} (allowed: a finite number of seconds > 0; without "
                          "--duration the node runs until Ctrl-C)")
    return v


def cmd_node(args: argparse.Namespace, config_of: ConfigOf) -> int:
    dur = _duration(args.duration)
    cfg = config_of(args)
    _need_cyclonedds()
    from .node import ServoNode

    node = ServoNode(cfg)
    if dur is None:
        node.spin()
        return 0
    import time

    node.start()
    try:
        time.sleep(dur)
    finally:
        node.stop()
    return 0


def cmd_sim_node(args: argparse.Namespace, config_of: ConfigOf) -> int:
    from .sim_node import parse_fault

    dur = _duration(args.duration)
    faults = [parse_fault(f) for f in args.fault]
    cfg = config_of(args)
    _need_cyclonedds()
    from .sim_node import run_sim_node

    return run_sim_node(cfg, faults, dur)


def add_track_parser(sub: Any, config_of: ConfigOf) -> None:
    """Register ``vsasfm track`` (:mod:`vsasfm.experiments.track`, imported when it runs)."""
    p = sub.add_parser("track", help="track the target and estimate its depths live on a "
                       "video file or a camera", description="Writes a sequence folder "
                       "(docs/sequences.md) with the frames, tracked.mp4 (the frames with "
                       "the tracked points and depths drawn) and, with --twists, "
                       "estimates.csv and summary.json.")
    p.add_argument("config", nargs="?", type=Path, help="configuration TOML file (camera, "
                   "target, observer)")
    p.add_argument("--scenario", default=None, help="a shipped scenario instead of a file")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a key")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--video", type=Path, default=None, help="a video file (MP4, AVI, ...)")
    g.add_argument("--camera", type=int, default=None, help="a camera index (OpenCV)")
    p.add_argument("--twists", type=Path, default=None, help="the camera twists, "
                   "t,vx,vy,vz,wx,wy,wz (camera frame, m/s, rad/s) on the video's clock")
    p.add_argument("--frame-times", type=Path, default=None, help="a CSV whose first column "
                   "is each frame's capture time (s), header row first")
    p.add_argument("--max-frames", type=int, default=None, help="stop after N frames "
                   "(a camera: default until Ctrl-C)")
    p.add_argument("--every", type=int, default=10, help="write every N-th motion sample to "
                   "estimates.csv (default 10)")
    p.add_argument("--out", required=True, help="the sequence folder (new, empty, or one "
                   "vsasfm track wrote: its files are replaced, yours kept)")
    p.set_defaults(func=lambda a: _cmd_track(a, config_of))


def _cmd_track(args: argparse.Namespace, config_of: ConfigOf) -> int:
    from ..experiments.track import cmd_track

    return cmd_track(args, config_of)
