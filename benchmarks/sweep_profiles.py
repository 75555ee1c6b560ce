"""The two profiles side by side on a sweep whose grid is ``run.profile = ["paper",
"robust"]`` (``benchmarks/sweeps/profiles_*.toml``); prints a Markdown table.

    python3 benchmarks/sweep_profiles.py out/profiles_wide [out/profiles_near_goal ...]
        [--json FILE]

Per sweep, case and profile: runs, successes (the sweep's rule: the run ended
``completed``/``converged``, finite trace, ``nu_final < success_nu_ratio nu(0)``), the 95 %
Wilson interval, the failures by end reason (``numerical_fault`` gathers the non-finite
ends), and the median time to 1 % of nu(0) (``nu_settle_1pct_s``) over the poses where
**both** profiles succeed (so the two medians are over the same starts), with the worst
pose's ratio robust / paper. Reads ``runs/*.json`` of the sweep folder (one per run).
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
from collections import Counter, defaultdict
from pathlib import Path

from vsasfm.campaign.report import wilson

PROFILE_KEYS = ("run.profile", "profile")
FAULTS = ("nonfinite", "numerical", "singular")


def _reason(row: dict) -> str:
    r = str(row.get("end_reason", ""))
    if any(f in r for f in FAULTS):
        return "numerical_fault"
    if r in ("completed", "converged"):
        return "not_converged" if not row.get("success") else ""
    return r


def summarize(folder: Path) -> dict:
    rows = [json.loads(p.read_text()) for p in sorted((folder / "runs").glob("*.json"))]
    if not rows:
        raise SystemExit(f"{folder}: no runs/*.json")
    key = next((k for k in PROFILE_KEYS if k in rows[0]), None)
    if key is None:
        raise SystemExit(f"{folder}: the sweep's grid has no run.profile")
    by = defaultdict(dict)  # (case) -> profile -> pose -> row
    for r in rows:
        by[r["case"]].setdefault(r[key], {})[r["pose_index"]] = r
    out = {"sweep": folder.name, "cases": {}}
    for case, per in sorted(by.items()):
        both = set.intersection(*[{p for p, r in d.items() if r.get("success")}
                                  for d in per.values()]) if len(per) == 2 else set()
        res = {}
        for prof, d in sorted(per.items()):
            n = len(d)
            k = sum(bool(r.get("success")) for r in d.values())
            fails = Counter(_reason(r) for r in d.values() if not r.get("success"))
            ts = [d[p]["nu_settle_1pct_s"] for p in both
                  if d[p].get("nu_settle_1pct_s") is not None]
            res[prof] = {"runs": n, "success": k, "rate": k / n if n else math.nan,
                         "ci95": wilson(k, n), "failures": dict(fails),
                         "median_t1pct_both_s": statistics.median(ts) if ts else None,
                         "joint_limit": fails.get("joint_limit", 0),
                         "numerical_fault": fails.get("numerical_fault", 0),
                         "qp_runs": sum(1 for r in d.values() if r.get("qp_active_ticks"))}
        out["cases"][case] = {"profiles": res, "both_succeed": len(both)}
    return out


def markdown(summaries: list[dict]) -> str:
    lines = ["| sweep | case | profile | runs | success | 95 % CI | failures by reason | "
             "median t(1 % nu0), both succeed (s) |",
             "|---|---|---|---:|---:|---|---|---:|"]
    for s in summaries:
        for case, c in s["cases"].items():
            for prof, r in c["profiles"].items():
                lo, hi = r["ci95"]
                f = ", ".join(f"{k} {v}" for k, v in sorted(r["failures"].items())) or "-"
                t = r["median_t1pct_both_s"]
                ts = "-" if t is None else f"{t:.2f} (n = {c['both_succeed']})"
                lines.append(f"| {s['sweep']} | {case} | {prof} | {r['runs']} | "
                             f"{100 * r['rate']:.1f} % | {100 * lo:.1f}-{100 * hi:.1f} % | "
                             f"{f} | {ts} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", nargs="+", type=Path)
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args(argv)
    sums = [summarize(f) for f in a.folders]
    print(markdown(sums))
    if a.json is not None:
        a.json.write_text(json.dumps(sums, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
