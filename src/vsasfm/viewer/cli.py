"""``vsasfm export RUN_DIR --mcap FILE`` (``vsasfm.cli`` registers it in a few lines)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

__all__ = ["add_export_parser", "cmd_export"]


def add_export_parser(sub: Any) -> None:
    pe = sub.add_parser("export", help="a run folder as an MCAP file for Foxglove",
                        description="Writes the camera images (image runs), the features as "
                                    "image annotations, the camera and target frames, the "
                                    "calibration and the time series of a `vsasfm run` folder "
                                    "into one MCAP file (docs/viewing.md).")
    pe.add_argument("run_dir", help="a `vsasfm run` output folder")
    pe.add_argument("--mcap", type=Path, required=True, help="the MCAP file (a new path)")
    pe.set_defaults(func=cmd_export)


def cmd_export(args: argparse.Namespace) -> int:
    from .mcap import export_mcap

    res = export_mcap(Path(args.run_dir), args.mcap)
    n = sum(res["messages"].values())
    print(f"{n} messages on {len(res['messages'])} topics in {res['seconds']:.1f} s -> "
          f"{res['mcap']}")
    return 0
