"""Results as data: a run directory holds ``trace.csv``, ``summary.json`` and ``config.toml``."""

from __future__ import annotations

import errno
import json
import math
import os
import tomllib
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..features.points import FloatArray
from ..sim.config import to_toml


def _clean(obj: Any) -> Any:
    """JSON-safe copy: numpy scalars to Python, NaN/inf to None."""
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def write_text_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def write_image(path: Path, img: Any) -> None:
    """Write the image ``img`` (PNG, OpenCV); an :class:`OSError` naming ``path`` when
    OpenCV cannot (a full disk: OpenCV says only that it failed)."""
    import cv2

    if not cv2.imwrite(str(path), img):
        raise OSError(errno.EIO, "cannot write the image (a full disk?)", str(path))


def write_json(path: Path, data: Any) -> None:
    write_text_atomic(path, json.dumps(_clean(data), indent=2, sort_keys=False) + "\n")


def decimate(trace: dict[str, FloatArray], every: int) -> dict[str, FloatArray]:
    """Every ``every``-th row, always keeping the last one."""
    n = len(next(iter(trace.values())))
    idx = np.arange(0, n, every)
    if n and idx[-1] != n - 1:
        idx = np.append(idx, n - 1)
    return {k: v[idx] for k, v in trace.items()}


def write_trace_csv(path: Path, trace: dict[str, FloatArray]) -> None:
    cols = list(trace)
    data = np.column_stack([trace[c] for c in cols]) if cols else np.zeros((0, 0))
    tmp = path.with_name(path.name + ".tmp")
    np.savetxt(tmp, data, delimiter=",", header=",".join(cols), comments="", fmt="%.10g")
    os.replace(tmp, path)


def read_trace_csv(path: Path) -> dict[str, FloatArray]:
    with open(path) as fh:
        header = fh.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    if data.size == 0:
        return {c: np.zeros(0) for c in header}
    return {c: data[:, i] for i, c in enumerate(header)}


def save_run(run_dir: Path, trace: dict[str, FloatArray], summary: dict[str, Any],
             config: dict[str, Any], log_every: int) -> None:
    from ..sim.scene import camera_as_used  # the intrinsics and the lens actually used

    run_dir.mkdir(parents=True, exist_ok=True)
    write_trace_csv(run_dir / "trace.csv", decimate(trace, log_every))
    write_json(run_dir / "summary.json", summary)
    write_text_atomic(run_dir / "config.toml", to_toml(camera_as_used(config)))


def load_run(run_dir: Path) -> tuple[dict[str, FloatArray], dict[str, Any], dict[str, Any]]:
    """``(trace, summary, config)`` of a saved run directory."""
    run_dir = Path(run_dir)
    for f in ("trace.csv", "summary.json", "config.toml"):
        if not (run_dir / f).is_file():
            raise FileNotFoundError(f"{run_dir}: missing {f} (not a vsasfm run directory)")
    trace = read_trace_csv(run_dir / "trace.csv")
    summary = json.loads((run_dir / "summary.json").read_text())
    config = tomllib.loads((run_dir / "config.toml").read_text())
    return trace, summary, config


def _bad(d: Path, what: str) -> ConfigError:
    return ConfigError(f"run_dir: {d}: {what} (allowed: a `vsasfm paper` or `vsasfm run` "
                       "output folder)")


def _check_run_folder(d: Path) -> None:
    """A run folder whose three files are present and readable, with a trace to draw."""
    for f in ("trace.csv", "summary.json", "config.toml"):
        if not (d / f).is_file():
            raise _bad(d, f"missing {f}")
    try:
        summary = json.loads((d / "summary.json").read_text(encoding="utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:
        raise _bad(d, f"summary.json is damaged ({type(exc).__name__})") from None
    if not isinstance(summary, dict):
        raise _bad(d, "summary.json is not a JSON object")
    try:
        tomllib.loads((d / "config.toml").read_text(encoding="utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise _bad(d, f"config.toml is damaged ({type(exc).__name__})") from None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # numpy's "input contained no data": said below
            trace = read_trace_csv(d / "trace.csv")
    except (UnicodeDecodeError, ValueError, IndexError) as exc:
        raise _bad(d, f"trace.csv is damaged ({type(exc).__name__})") from None
    if "t" not in trace or ("nu" not in trace and "nu_meas" not in trace):
        raise _bad(d, "trace.csv has no 't' and 'nu' (or 'nu_meas') columns")
    if len(trace["t"]) < 2:
        raise _bad(d, f"trace.csv has {len(trace['t'])} row(s), nothing to draw (the run "
                   "ended at its start)")


def check_results_folder(d: Path) -> str:
    """``"paper"`` or ``"run"``: the kind of a results folder that can be plotted, checked
    (files present and readable, traces numeric) before anything is drawn; otherwise a
    one-line :class:`~vsasfm.errors.ConfigError` naming the folder and what is wrong."""
    d = Path(d)
    if not d.exists():
        raise ConfigError(f"run_dir: no such folder {str(d)!r}")
    if not d.is_dir():
        raise _bad(d, "is a file")
    from ..outdir import read_marker

    m = read_marker(d)
    kind = m["kind"] if m else ("paper" if (d / "case1").is_dir() else "run")
    if kind not in ("paper", "run"):
        raise _bad(d, f"a vsasfm {kind} output has no such figures")
    if kind == "run":
        _check_run_folder(d)
        return kind
    try:
        top = json.loads((d / "summary.json").read_text(encoding="utf-8"))
        tomllib.loads((d / "config.toml").read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise _bad(d, f"missing {Path(str(exc.filename)).name}") from None
    except (UnicodeDecodeError, ValueError) as exc:
        raise _bad(d, f"summary.json or config.toml is damaged ({type(exc).__name__})") from None
    if not isinstance(top, dict) or not isinstance(top.get("runs"), dict) or not top["runs"]:
        raise _bad(d, "summary.json has no 'runs'")
    for name in top["runs"]:
        if not isinstance(name, str) or "/" in name or name in (".", ".."):
            raise _bad(d, f"summary.json names a bad run {name!r}")
        _check_run_folder(d / name)
    return kind


def table_cell(v: Any, nd: int = 4, empty: str = "") -> str:
    """A Markdown table cell of a result: ``empty`` for ``None`` or a non-finite number,
    ``yes``/``no`` for booleans, integers as they are, floats with ``nd`` significant digits,
    anything else as text with ``|`` escaped and newlines flattened (the reports of the
    campaigns and the studies)."""
    if v is None:
        return empty
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        f = float(v)
        if not math.isfinite(f):
            return empty
        return f"{f:.{nd}g}"
    return str(v).replace("|", "\\|").replace("\n", " ")
