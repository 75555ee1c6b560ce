"""``vsasfm convert SRC DST``: a sequence folder to a bag and a bag to a sequence folder;
``vsasfm record --format rosbag2``: a simulated run straight into a bag.

Both directions keep what the estimate needs: the frames (lossless: PNG in a folder, raw
``mono8`` / ``bgr8`` in a bag), the stamps, the calibration, the motion (the camera twists;
the gantry's joints too), the target, the ground truth and the live estimates. A bag read
from joint states becomes a folder with the twists ``J_C(q) q_dot`` (and ``joints.csv`` for
the gantry). Every output is written into a temporary sibling and renamed when complete.
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError
from .reader import BagTopics, is_bag, read_bag
from .writer import check_bag_out, write_sequence_bag

__all__ = ["bag_to_folder", "convert", "record_bag"]

_WRITTEN_BY = "vsasfm convert"


def _check_folder_out(out: Path) -> None:
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ConfigError(f"DST: {out} exists and is not an empty folder (allowed: a new or "
                          "empty folder for the sequence)")
    if not out.parent.is_dir():
        raise ConfigError(f"DST: {out.parent} is not a folder")


def bag_to_folder(bag: str | Path, out: str | Path, **read_kw: Any) -> dict[str, Any]:
    """Write the sequence of ``bag`` (read as :func:`vsasfm.bags.reader.read_bag` with
    ``read_kw``) as a sequence folder ``out`` (new or empty). Returns a small summary."""
    import cv2

    from ..experiments.io import write_text_atomic
    from ..experiments.sequence import FORMAT, VERSION, _write_csv
    from ..sim.config import to_toml
    from ..vision.calibration import write_opencv_yaml

    out = Path(out)
    _check_folder_out(out)
    sq = read_bag(bag, **read_kw)
    N = sq["n_points"]
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        (tmp / "images").mkdir()
        rows = []
        for i, (t, f) in enumerate(zip(sq["t_frames"], sq["files"], strict=True)):
            name = f"images/{i:06d}.png"
            if not cv2.imwrite(str(tmp / name), f.image):
                raise ConfigError(f"DST: {tmp / name}: cannot write the image")
            rows.append(f"{float(t)!r},{name}\n")
        write_text_atomic(tmp / "images.csv", "t,file\n" + "".join(rows))
        _write_csv(tmp / "twists.csv", ["t", "vx", "vy", "vz", "wx", "wy", "wz"],
                   np.column_stack([sq["t_motion"], sq["twists"]]))
        motion = {"kind": "twists", "file": "twists.csv"}
        if "q" in sq and tuple(sq["joint_names"]) == _gantry_names():
            n = sq["q"].shape[1]
            _write_csv(tmp / "joints.csv", ["t"] + [f"q{j}" for j in range(n)]
                       + [f"qd{j}" for j in range(n)],
                       np.column_stack([sq["t_motion"], sq["q"], sq["qd"]]))
        write_opencv_yaml(tmp / "calibration.yaml", sq["calibration"])
        write_text_atomic(tmp / "target.toml", str(sq["target_text"]))
        if "gt_t" in sq:
            _write_csv(tmp / "ground_truth.csv", ["t"] + [f"Z{i}" for i in range(N)],
                       np.column_stack([sq["gt_t"], sq["gt_Z"]]))
        if "live_t" in sq:
            _write_csv(tmp / "live_estimates.csv", ["t"] + [f"Z_hat{i}" for i in range(N)],
                       np.column_stack([sq["live_t"], sq["live_Z"]]))
        bm = sq["bag_manifest"]
        seq_tab: dict[str, Any] = {"format": FORMAT, "version": VERSION,
                                   "written_by": _WRITTEN_BY,
                                   "description": f"converted from the bag {bag}",
                                   "latency_s": float(sq["latency_s"])}
        if "max_gap_s" in sq["manifest"]["sequence"]:
            seq_tab["max_gap_s"] = float(sq["manifest"]["sequence"]["max_gap_s"])
        man: dict[str, dict[str, Any]] = {
            "sequence": seq_tab,
            "camera": {"calibration": "calibration.yaml", "undistort": bool(sq["undistort"])},
            "features": {"kind": "images", "index": "images.csv"},
            "motion": motion, "target": {"file": "target.toml"}}
        if "gt_t" in sq:
            man["ground_truth"] = {"file": "ground_truth.csv"}
        if "live_t" in sq:
            man["live"] = {"file": "live_estimates.csv"}
        est = dict(bm.get("estimator", {}))
        est.setdefault("z_hat0_m", float(sq["z_hat0"]))
        man["estimator"] = est
        write_text_atomic(tmp / "sequence.toml", f"# A vsasfm sequence (docs/sequences.md), "
                          f"written by {_WRITTEN_BY} from a bag.\n" + to_toml(man))
        if out.exists():
            out.rmdir()  # empty (checked above)
        tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return {"sequence": str(out), "frames": len(sq["files"]),
            "motion_samples": int(sq["t_motion"].size)}


def _gantry_names() -> tuple[str, ...]:
    from .joints import AFMA6_JOINT_NAMES

    return AFMA6_JOINT_NAMES


def convert(src: str | Path, dst: str | Path, storage: str = "mcap", **read_kw: Any
            ) -> dict[str, Any]:
    """A bag ``src`` to a sequence folder ``dst``, or a sequence folder to a bag (``storage``
    ``"mcap"`` or ``"sqlite3"``); which way is decided by ``src``."""
    src, dst = Path(src), Path(dst)
    if is_bag(src):
        return bag_to_folder(src, dst, **read_kw)
    if (src / "sequence.toml").is_file():
        return write_sequence_bag(src, dst, storage)
    raise ConfigError(f"SRC: {src} is neither a bag (a rosbag2 folder with metadata.yaml, a "
                      ".mcap / .db3 / .bag file) nor a sequence folder (sequence.toml)")


def record_bag(cfg: Any, out: str | Path, storage: str = "mcap",
               progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """Simulate ``cfg`` (image sensing) and write the run as a bag ``out`` (a new path):
    the sequence :func:`vsasfm.experiments.sequence.record` writes, as a bag. Returns the
    run's summary."""
    from ..experiments.sequence import record
    from ..sim.config import typed

    out = Path(out)
    check_bag_out(out)
    if typed(cfg).sensing.mode != "image":
        raise ConfigError(f"sensing.mode: {typed(cfg).sensing.mode!r}: --format rosbag2 "
                          "records images (allowed: 'image'; --sensing image)")
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.seq.", dir=out.parent))
    try:
        summ = record(cfg, tmp, progress=progress)
        write_sequence_bag(tmp, out, storage)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return summ


def topics_of(args: Any) -> BagTopics:
    """The :class:`BagTopics` of the command-line options."""
    return BagTopics(image=args.image_topic, camera_info=args.camera_info_topic,
                     joints=args.joints_topic, twist=args.twist_topic)
