"""The output directory of a sweep: atomic writes, manifest, resume checks, results table.

Output directory
----------------
``sweep.json`` (the normalized sweep), ``manifest.json`` (counts, redraws, sessions, the
resolved base configuration -- a resume refuses to mix runs of changed code defaults),
``runs/<run_id>.json`` (one per run, written atomically by the driver as its task
completes: identity, initial pose, seed, every metric, end reason, success and the full
resolved run configuration), ``results.parquet`` (or ``results.csv`` without pyarrow),
``report.md`` and ``figures/`` (resume: :mod:`vsasfm.campaign.driver`).
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from ..outdir import Target, check_output_folder
from ..sim.config import ConfigError, defaults
from .plan import run_id
from .schema import SWEEP_TABLES, Sweep, load_sweep


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def _write_json(path: Path, data: Any) -> None:
    from ..experiments.io import _clean

    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(json.dumps(_clean(data), indent=1) + "\n")
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _diff(cfg: Mapping[str, Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    d = defaults()
    out: dict[str, dict[str, Any]] = {}
    for sec, vals in cfg.items():
        for k, v in vals.items():
            if sec not in d or k not in d[sec] or d[sec][k] != v:
                out.setdefault(sec, {})[k] = v
    return out


def _resume_compatible(stored: Mapping[str, Any], spec: Mapping[str, Any]) -> list[str]:
    """Keys that differ between two normalized sweeps (n_runs/batch_size/retries may)."""
    free = {"n_runs", "batch_size", "retries"}
    diffs = []
    for tab in SWEEP_TABLES:
        a, b = stored.get(tab, {}), spec.get(tab, {})
        if tab == "sweep":
            a = {k: v for k, v in a.items() if k not in free}
            b = {k: v for k, v in b.items() if k not in free}
        if json.dumps(a, sort_keys=True) != json.dumps(b, sort_keys=True):
            keys = sorted(set(a) | set(b))
            diffs += [f"{tab}.{k}" for k in keys if json.dumps(a.get(k), sort_keys=True)
                      != json.dumps(b.get(k), sort_keys=True)]
    return diffs


#: The top-level entries of a sweep output folder (recorded in its marker).
SWEEP_ENTRIES = ("sweep.json", "manifest.json", "runs", "results.parquet", "results.csv",
                 "report.md", "figures")


def _read_json(path: Path, what: str,
               fix: str = "restore it, or delete it to run that run again") -> Any:
    """The JSON of a file vsasfm wrote, or a one-line :class:`ConfigError` if damaged."""
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ConfigError(f"{what}: {path} is damaged ({type(exc).__name__}); {fix}") from None


_NO_FIX = "restore it, or start a new folder"


def planned_ids(sweep: Sweep) -> list[str]:
    """The run ids of ``sweep`` in plan order (without drawing the poses)."""
    n_g = len(sweep.grid_points())
    order = sweep.case_order()
    return [run_id(i, g, c) for i in range(sweep.n_runs) for g in range(n_g) for c in order]


def _done_runs(runs_dir: Path, ids: list[str] | None = None) -> dict[str, str]:
    """``run_id -> end_reason`` of the run records present among ``ids`` (all ``*.json``
    when ``None``). A damaged record is a :class:`ConfigError` naming it; any other file
    in ``runs/`` (not a record of this sweep: a larger ``n_runs`` of before, a user's
    file) is left alone and not read; vsasfm's own leftover temporary files are removed."""
    out: dict[str, str] = {}
    if not runs_dir.exists():
        return out
    if not runs_dir.is_dir():
        raise ConfigError(f"out_dir: {runs_dir} is not a folder (allowed: the runs/ folder "
                          "of a sweep)")
    for p in runs_dir.glob(".*.tmp"):
        p.unlink(missing_ok=True)  # a write of ours cut short (the record was not replaced)
    names = ([f"{i}.json" for i in ids] if ids is not None
             else sorted(p.name for p in runs_dir.glob("*.json")))
    for name in names:
        p = runs_dir / name
        if not p.is_file():
            continue
        rec = _read_json(p, "run record")
        rid = name[:-5]
        if (not isinstance(rec, dict) or rec.get("run_id") != rid
                or not isinstance(rec.get("end_reason"), str)):
            raise ConfigError(f"run record: {p} is damaged (not the record of run {rid}); "
                              "delete it to run that run again")
        out[rid] = rec["end_reason"]
    return out


def _check_out_dir(out: Path, sweep: Sweep, resume: bool, force: bool = False) -> Target:
    """Check the output folder of a sweep before anything is planned or written
    (:func:`vsasfm.outdir.check_output_folder`; with ``resume``: the stored sweep, manifest
    and run records too). Returns the checked :class:`~vsasfm.outdir.Target`."""
    t = check_output_folder(out, "sweep", force, "keep" if resume else "refuse",
                            entries=SWEEP_ENTRIES)
    if not (resume and t.state == "own"):
        return t
    out = t.path
    sj = out / "sweep.json"
    if not sj.is_file():
        if any((out / "runs").glob("*.json")):
            raise ConfigError(f"sweep.json: missing in {out}, which holds run records; "
                              "restore it, or start a new folder")
        return t  # a start that wrote nothing yet: a fresh start
    stored = _read_json(sj, "sweep.json", _NO_FIX)
    if not isinstance(stored, dict):
        raise ConfigError(f"sweep.json: {sj} is damaged (not a JSON object); restore it, or "
                          "start a new folder")
    diffs = _resume_compatible(stored, json.loads(json.dumps(sweep.spec)))
    if diffs:
        raise ConfigError(f"out_dir: {out} holds a different sweep ({', '.join(diffs)} "
                          f"differ); only sweep.n_runs, sweep.batch_size and "
                          f"sweep.retries may change on resume")
    mp = out / "manifest.json"
    man = _read_json(mp, "manifest.json", _NO_FIX) if mp.is_file() else {}
    old = man.get("base_config", {}) if isinstance(man, dict) else None
    if not isinstance(old, dict) or not all(isinstance(v, dict) for v in old.values()) \
            or not isinstance(man.get("sessions", []), list):
        raise ConfigError(f"manifest.json: {mp} is damaged (no base_config/sessions); "
                          "restore it, or start a new folder")
    now = json.loads(json.dumps(sweep.base_config))
    changed = [f"{sec}.{k}" for sec, vals in old.items() for k, v in vals.items()
               if k not in now.get(sec, {}) or now[sec][k] != v]
    if changed:
        raise ConfigError(f"out_dir: the resolved base configuration of {out} differs from "
                          f"this code's ({', '.join(changed)}: the defaults changed since "
                          f"the sweep started); resume it with the same code, or start a "
                          f"new directory")
    _done_runs(out / "runs", planned_ids(sweep))  # damaged records: refused now
    return t


def write_run(runs_dir: Path, row: Mapping[str, Any], config: Any) -> None:
    """Write ``runs_dir/<run_id>.json`` (the row and the resolved run configuration)."""
    _write_json(runs_dir / f"{row['run_id']}.json", {**row, "config": config})


def open_session(out: Path, sweep: Sweep, redraws: dict[str, int], n_done: int, n_todo: int,
                 scheduler: str | None) -> tuple[dict[str, Any], dict[str, Any]]:
    """Write ``sweep.json`` and ``manifest.json`` with a new ``running`` session.

    Returns ``(manifest, session)``; the driver updates ``session`` in place and writes the
    manifest again with :func:`close_session`.
    """
    (out / "runs").mkdir(parents=True, exist_ok=True)
    _write_json(out / "sweep.json", sweep.spec)
    manifest_path = out / "manifest.json"
    manifest = (_read_json(manifest_path, "manifest.json", _NO_FIX) if manifest_path.is_file()
                else {"name": sweep.name, "created": _now(), "sessions": []})
    manifest.update({
        "n_pose_draws": sweep.n_runs, "n_grid_points": len(sweep.grid_points()),
        "cases": list(sweep.cases), "n_runs_total": sweep.n_total,
        "redraws": redraws, "n_redraws_total": sum(redraws.values()),
        "success_nu_ratio": sweep.success_nu_ratio,
        "base_config": sweep.base_config,
    })
    session: dict[str, Any] = {"started": _now(), "already_done": n_done, "to_run": n_todo,
                               "executed": 0, "task_errors": 0, "status": "running",
                               "scheduler": scheduler or "local", "workers": None}
    manifest["sessions"].append(session)  # type: ignore[union-attr]
    _write_json(manifest_path, manifest)
    return manifest, session


def close_session(out: Path, manifest: dict[str, Any], session: dict[str, Any],
                  wall_s: float) -> None:
    """Stamp the session's end and wall time and write ``manifest.json``."""
    session["finished"] = _now()
    session["wall_s"] = wall_s
    _write_json(out / "manifest.json", manifest)


_ID_COLS = ["run_id", "pose_index", "grid_index", "case", "seed", "n_redraws"]


def consolidate(out_dir: str | Path, sweep: Sweep | None = None) -> Any:
    """Gather ``runs/*.json`` into a DataFrame, written to ``results.parquet`` (or ``.csv``)."""
    import pandas as pd

    out = Path(out_dir)
    if sweep is None:
        sweep = _stored_sweep(out)
    recs = []
    for rid in planned_ids(sweep):  # records of a larger n_runs of before are not rows
        p = out / "runs" / f"{rid}.json"
        if not p.is_file():
            continue
        rec = _read_json(p, "run record")
        if not isinstance(rec, dict):
            raise ConfigError(f"run record: {p} is damaged (not a JSON object); delete it "
                              "to run that run again")
        cfg = rec.pop("config", None)
        rec["overrides"] = json.dumps(_diff(cfg), sort_keys=True) if cfg else ""
        recs.append(rec)
    df = pd.DataFrame.from_records(recs)
    if len(df):
        order = {c: k for k, c in enumerate(sweep.cases)}
        df["_o"] = df["case"].map(order)
        df = df.sort_values(["pose_index", "grid_index", "_o"]).drop(columns="_o")
        df = df.reset_index(drop=True)
        text = {"run_id", "case", "end_reason", "end_detail", "fail_reason", "error",
                "overrides"} | {k for k in sweep.grid_keys
                                if isinstance(sweep.grid_points()[0][k], str)}
        for c in df.columns:
            if c in text:
                df[c] = df[c].fillna("").astype(str)
            elif c == "success":
                df[c] = df[c].fillna(False).astype(bool)
            else:
                try:
                    df[c] = pd.to_numeric(df[c])
                except (ValueError, TypeError):
                    pass
        first = [c for c in _ID_COLS + sweep.grid_keys if c in df.columns]
        df = df[first + [c for c in df.columns if c not in first]]
    try:
        _write_table(out, "results.parquet",
                     lambda p: df.to_parquet(p, engine="pyarrow", index=False))
    except ImportError:
        _write_table(out, "results.csv", lambda p: df.to_csv(p, index=False))
    return df


def _write_table(out: Path, name: str, write: Any) -> None:
    """``write(tmp)`` then rename it to ``out/name``; the temporary file is removed on any
    failure (a full disk, an interrupt), so the old table stays and nothing is left."""
    tmp = out / f".{name}.{os.getpid()}.tmp"
    try:
        write(tmp)
        os.replace(tmp, out / name)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _stored_sweep(out: Path) -> Sweep:
    """The sweep stored in ``out/sweep.json`` (a :class:`ConfigError` if missing/damaged)."""
    sj = out / "sweep.json"
    if not sj.is_file():
        raise ConfigError(f"out_dir: {out} holds no sweep.json (allowed: a sweep output "
                          "folder)")
    spec = _read_json(sj, "sweep.json", _NO_FIX)
    try:
        return load_sweep(spec if isinstance(spec, dict) else {"": spec})
    except ConfigError as exc:
        raise ConfigError(f"sweep.json: {sj} is damaged ({exc})") from None


def load_results(out_dir: str | Path) -> Any:
    """The consolidated results table of a sweep directory."""
    import pandas as pd

    out = Path(out_dir)
    if (out / "results.parquet").is_file():
        return pd.read_parquet(out / "results.parquet")
    if (out / "results.csv").is_file():
        return pd.read_csv(out / "results.csv")
    return consolidate(out)


def run_record(out_dir: str | Path, run_id: str) -> dict[str, Any]:
    """The saved JSON of one run (row + resolved configuration)."""
    d = Path(out_dir)
    if not (d / "sweep.json").is_file():
        raise ConfigError(f"--from-sweep: {d} is not a sweep output folder (no sweep.json)")
    p = d / "runs" / f"{run_id}.json"
    if "/" in run_id or run_id.startswith(".") or not p.is_file():
        raise ConfigError(f"run_id: no run {run_id!r} in {out_dir} (allowed: the names of "
                          f"{Path(out_dir) / 'runs'}/*.json)")
    rec = _read_json(p, "run record")
    if not isinstance(rec, dict) or not isinstance(rec.get("config"), dict):
        raise ConfigError(f"run record: {p} is damaged (no resolved configuration)")
    return rec
