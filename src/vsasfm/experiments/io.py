"""Results as data: a run directory holds ``trace.csv``, ``summary.json`` and ``config.toml``."""

from __future__ import annotations

import json
import math
import os
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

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
    run_dir.mkdir(parents=True, exist_ok=True)
    write_trace_csv(run_dir / "trace.csv", decimate(trace, log_every))
    write_json(run_dir / "summary.json", summary)
    write_text_atomic(run_dir / "config.toml", to_toml(config))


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
