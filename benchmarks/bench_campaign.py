"""Campaign benchmarks: sweep throughput on 1 vs 2 workers, and the robustness sweep.

    python3 benchmarks/bench_campaign.py throughput [--n 1000] [--workers 1 2] [--out DIR]
    python3 benchmarks/bench_campaign.py robustness [--n 1000] [--workers 2] [--out DIR]

throughput: ``n`` runs of case1, ideal sensing, 30 s each, all from the default scenario's
initial pose (every run lasts the full 30 s), on an embedded LocalCluster; prints the wall
time of ``run_sweep`` (cluster start, planning, runs, consolidation, report) and of the
execution alone, and runs/s. robustness: ``configs/sweeps/robustness.toml`` (optionally with
fewer poses), prints the success rate per case and the failures.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import time
from pathlib import Path

from vsasfm.campaign import run_sweep
from vsasfm.campaign.schema import _read_spec

ROOT = Path(__file__).resolve().parents[1]


def throughput(n: int, workers: list[int], out: Path, cases: list[str]) -> list[dict]:
    res = []
    for w in workers:
        spec = {"sweep": {"name": f"throughput_w{w}", "n_runs": n, "seed": 1, "cases": cases,
                          "batch_size": 8},
                "base": {"sensing": {"mode": "ideal"}, "run": {"duration_s": 30.0}}}
        d = out / f"throughput_w{w}"
        shutil.rmtree(d, ignore_errors=True)
        t0 = time.perf_counter()
        df = run_sweep(spec, d, workers=w, progress=True)
        wall = time.perf_counter() - t0
        s = json.loads((d / "manifest.json").read_text())["sessions"][-1]
        r = {"workers": w, "runs": len(df), "wall_s": wall, "exec_wall_s": s["wall_s"],
             "runs_per_s": len(df) / s["wall_s"], "median_run_s": float(df["wall_s"].median()),
             "end_reasons": df["end_reason"].value_counts().to_dict(),
             "loadavg_after": os.getloadavg()}
        print(json.dumps(r))
        res.append(r)
    return res


def robustness(n: int | None, workers: int, out: Path) -> dict:
    spec = _read_spec(ROOT / "configs/sweeps/robustness.toml")
    if n is not None:
        spec["sweep"]["n_runs"] = n
    d = out / "robustness"
    shutil.rmtree(d, ignore_errors=True)
    t0 = time.perf_counter()
    df = run_sweep(spec, d, workers=workers, progress=True)
    wall = time.perf_counter() - t0
    man = json.loads((d / "manifest.json").read_text())
    per_case = {c: {"runs": int(len(g)), "success": int(g["success"].sum()),
                    "rate": float(g["success"].mean()),
                    "fail_reasons": g.loc[~g["success"], "fail_reason"].value_counts().to_dict()}
                for c, g in df.groupby("case")}
    r = {"wall_s": wall, "runs": len(df), "redraws": man["redraws"], "per_case": per_case}
    print(json.dumps(r, indent=1))
    return r


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("what", choices=["throughput", "robustness"])
    ap.add_argument("--n", type=int, default=None)
    ap.add_argument("--workers", type=int, nargs="+", default=None)
    ap.add_argument("--cases", nargs="+", default=["case1"])
    ap.add_argument("--out", type=Path, default=Path("out/bench_campaign"))
    a = ap.parse_args()
    if a.what == "throughput":
        throughput(a.n or 1000, a.workers or [1, 2], a.out, a.cases)
    else:
        robustness(a.n, (a.workers or [2])[0], a.out)
