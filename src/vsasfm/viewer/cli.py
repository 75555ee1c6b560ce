"""``vsasfm export RUN_DIR --mcap FILE [--rrd FILE]`` (``vsasfm.cli`` registers it in a few
lines)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

__all__ = ["add_export_parser", "cmd_export", "export_run_files"]


def add_export_parser(sub: Any) -> None:
    pe = sub.add_parser("export", help="a run folder as an MCAP file for Foxglove (or an .rrd "
                        "for Rerun)",
                        description="Writes the camera images (image runs), the features as "
                                    "image annotations, the camera and target frames, the "
                                    "calibration and the time series of a `vsasfm run` folder "
                                    "into one MCAP file (docs/viewing.md); --rrd: the same as "
                                    "a Rerun recording (the rerun extra).")
    pe.add_argument("run_dir", help="a `vsasfm run` output folder")
    pe.add_argument("--mcap", type=Path, default=None, help="the MCAP file (a new path, or one "
                    "vsasfm exported: replaced; a file vsasfm did not write is refused)")
    pe.add_argument("--rrd", type=Path, default=None,
                    help="a Rerun recording (a new path, or one vsasfm exported; needs the "
                         "rerun extra)")
    pe.set_defaults(func=cmd_export)


def export_run_files(run_dir: Path, mcap: Path | None, rrd: Path | None, staged: bool = True
                     ) -> list[str]:
    """Write the requested exports of ``run_dir``; one line of report each. ``staged``:
    each file checked, staged and renamed into place (:func:`~vsasfm.viewer.run_data.
    export_file`); ``False`` for files inside an output being staged (``vsasfm run``)."""
    lines = []
    if not staged and (run_dir / "config.toml").is_file():  # inside `vsasfm run`: its option
        from ..sim.config import load
        from .run_data import check_exportable

        opt = " / ".join(o for o, p in (("--mcap", mcap), ("--rrd", rrd)) if p is not None)
        check_exportable(load(run_dir / "config.toml"), f"{opt}: this is a run")
    if mcap is not None:
        from .mcap import export_mcap

        res = export_mcap(run_dir, mcap, staged=staged)
        n = sum(res["messages"].values())
        lines.append(f"{n} messages on {len(res['messages'])} topics in "
                     f"{res['seconds']:.1f} s -> {res['mcap']}")
    if rrd is not None:
        from .rerun import export_rrd

        r = export_rrd(run_dir, rrd, staged=staged)
        lines.append(f"{len(r['entities'])} entities, {r['frames']} frames in "
                     f"{r['seconds']:.1f} s -> {r['rrd']}")
    return lines


def cmd_export(args: argparse.Namespace) -> int:
    from ..errors import ConfigError
    from ..outdir import check_output_file, recover

    if args.mcap is None and args.rrd is None:
        raise ConfigError("--mcap FILE or --rrd FILE: at least one is required")
    outs = [(o, p) for o, p in (("--mcap", args.mcap), ("--rrd", args.rrd)) if p is not None]
    paths = [check_output_file(p, o).path for o, p in outs]  # both before either is written
    if len(set(paths)) < len(paths):
        raise ConfigError(f"--mcap, --rrd: the same file {paths[0]} (allowed: two paths)")
    if Path(args.run_dir).is_dir():
        recover(args.run_dir)  # a swap a killed vsasfm run left half done is finished first
    done: list[Path] = []
    try:
        for (o, p), path in zip(outs, paths, strict=True):  # each file whole, in turn
            for line in export_run_files(Path(args.run_dir), p if o == "--mcap" else None,
                                         p if o == "--rrd" else None):
                print(line, flush=True)
            done.append(path)
    except KeyboardInterrupt:
        if not done:
            raise  # nothing written: the command line's "interrupted; no output was changed"
        left = [str(q) for q in paths if q not in done]
        print(f"vsasfm: interrupted; {', '.join(map(str, done))} written, {', '.join(left)} "
              "not (left as it was)", file=sys.stderr)
        return 130
    return 0
