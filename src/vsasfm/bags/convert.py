"""``vsasfm convert SRC DST``: a sequence folder to a bag and a bag to a sequence folder;
``vsasfm record --format rosbag2``: a simulated run straight into a bag.

Both directions keep what the estimate needs: the frames (lossless: PNG in a folder, raw
``mono8`` / ``bgr8`` in a bag), the stamps, the calibration, the motion (the camera twists;
the gantry's joints too), the target, the ground truth and the live estimates. A bag read
from joint states becomes a folder with the twists ``J_C(q) q_dot`` (and ``joints.csv`` for
the gantry). Every output is a vsasfm output folder (:mod:`vsasfm.outdir`): checked before
anything is read, staged, swapped into place complete, locked while written; a rerun
replaces only the files vsasfm wrote, never a user's.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError
from .reader import BagTopics, check_not_a_bag_without_metadata, is_bag, read_bag
from .writer import BAG_KIND, bag_entries, bag_into, check_bag_out, write_sequence_bag

__all__ = ["bag_to_folder", "convert", "record_bag"]

_WRITTEN_BY = "vsasfm convert"


#: The output kind of a sequence folder written from a bag (:mod:`vsasfm.outdir`).
CONVERT_KIND = "convert"
#: Its top-level entries.
CONVERT_FILES = ("sequence.toml", "calibration.yaml", "target.toml", "images.csv", "images",
                 "twists.csv", "joints.csv", "ground_truth.csv", "live_estimates.csv")


def bag_to_folder(bag: str | Path, out: str | Path, **read_kw: Any) -> dict[str, Any]:
    """Write the sequence of ``bag`` (read as :func:`vsasfm.bags.reader.read_bag` with
    ``read_kw``) as a sequence folder ``out``: a new or empty folder, or one this command
    wrote (its files replaced, a user's kept); staged and swapped into place complete
    (:func:`vsasfm.outdir.output_folder`, kind ``convert``). Returns a small summary."""
    from ..outdir import check_output_folder, output_folder

    out = Path(out)
    check_output_folder(out, CONVERT_KIND, entries=CONVERT_FILES, arg="DST",
                        force_opt=None)  # before reading
    sq = read_bag(bag, **read_kw)
    with output_folder(out, CONVERT_KIND, entries=CONVERT_FILES, arg="DST",
                       force_opt=None) as stage:
        _sequence_into(stage, sq, bag)
    return {"sequence": str(out), "frames": len(sq["files"]),
            "motion_samples": int(sq["t_motion"].size)}


def _sequence_into(tmp: Path, sq: dict[str, Any], bag: str | Path) -> None:
    """Write the sequence ``sq`` read from ``bag`` into the folder ``tmp``."""
    from ..experiments.io import write_image, write_text_atomic
    from ..experiments.sequence import _write_csv, write_image_index, write_manifest
    from ..vision.calibration import write_opencv_yaml

    N = sq["n_points"]
    (tmp / "images").mkdir()
    rows = []
    for i, (t, f) in enumerate(zip(sq["t_frames"], sq["files"], strict=True)):
        name = f"images/{i:06d}.png"
        write_image(tmp / name, f.image)
        rows.append((float(t), name))
    write_image_index(tmp, rows)
    _write_csv(tmp / "twists.csv", ["t", "vx", "vy", "vz", "wx", "wy", "wz"],
               np.column_stack([sq["t_motion"], sq["twists"]]))
    if "q" in sq and tuple(sq["joint_names"]) == _gantry_names():
        n = sq["q"].shape[1]
        _write_csv(tmp / "joints.csv", ["t"] + [f"q{j}" for j in range(n)]
                   + [f"qd{j}" for j in range(n)],
                   np.column_stack([sq["t_motion"], sq["q"], sq["qd"]]))
    write_opencv_yaml(tmp / "calibration.yaml", sq["calibration"])
    write_text_atomic(tmp / "target.toml", str(sq["target_text"]))
    seq_tab: dict[str, Any] = {"description": f"converted from the bag {bag}",
                               "latency_s": float(sq["latency_s"])}
    if "max_gap_s" in sq["manifest"]["sequence"]:
        seq_tab["max_gap_s"] = float(sq["manifest"]["sequence"]["max_gap_s"])
    tables: dict[str, dict[str, Any]] = {
        "sequence": seq_tab, "camera": {"undistort": bool(sq["undistort"])},
        "features": {"kind": "images", "index": "images.csv"},
        "motion": {"kind": "twists", "file": "twists.csv"}}
    if "gt_t" in sq:
        _write_csv(tmp / "ground_truth.csv", ["t"] + [f"Z{i}" for i in range(N)],
                   np.column_stack([sq["gt_t"], sq["gt_Z"]]))
        tables["ground_truth"] = {"file": "ground_truth.csv"}
    if "live_t" in sq:
        _write_csv(tmp / "live_estimates.csv", ["t"] + [f"Z_hat{i}" for i in range(N)],
                   np.column_stack([sq["live_t"], sq["live_Z"]]))
        tables["live"] = {"file": "live_estimates.csv"}
    est = dict(sq["bag_manifest"].get("estimator", {}))
    est.setdefault("z_hat0_m", float(sq["z_hat0"]))
    tables["estimator"] = est
    write_manifest(tmp, tables, _WRITTEN_BY, "from a bag")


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
        return write_sequence_bag(src, dst, storage, arg="DST")
    check_not_a_bag_without_metadata(src, "SRC")
    raise ConfigError(f"SRC: {src} is neither a bag (a rosbag2 folder with metadata.yaml, a "
                      ".mcap / .db3 / .bag file) nor a sequence folder (sequence.toml)")


def record_bag(cfg: Any, out: str | Path, storage: str = "mcap",
               progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """Simulate ``cfg`` (image sensing) and write the run as a bag ``out`` (a new path, an
    empty folder or a bag vsasfm wrote: :func:`~vsasfm.bags.writer.check_bag_out`): the
    sequence :func:`vsasfm.experiments.sequence.record` writes, as a bag, staged and swapped
    into place complete. Returns the run's summary."""
    from ..experiments.sequence import record
    from ..outdir import output_folder
    from ..sim.config import typed

    out = Path(out)
    check_bag_out(out, storage)
    if typed(cfg).sensing.mode != "image":
        raise ConfigError(f"sensing.mode: {typed(cfg).sensing.mode!r}: --format rosbag2 "
                          "records images (allowed: 'image'; --sensing image)")
    with output_folder(out, BAG_KIND, entries=bag_entries(out, storage),
                       force_opt=None) as stage:
        seq = stage / ".sequence"  # the recorded sequence, then its bag, in the one stage
        summ = record(cfg, seq, progress=progress)
        bag_into(seq, stage, out.name, storage)
        shutil.rmtree(seq)
    return summ


def topics_of(args: Any) -> BagTopics:
    """The :class:`BagTopics` of the command-line options."""
    return BagTopics(image=args.image_topic, camera_info=args.camera_info_topic,
                     joints=args.joints_topic, twist=args.twist_topic)
