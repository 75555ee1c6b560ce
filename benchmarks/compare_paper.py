"""Compare two `vsasfm paper` output directories metric by metric; prints a Markdown table.

    python3 benchmarks/compare_paper.py REFERENCE_DIR OTHER_DIR [--tol 0.03]

For every run of the reference and every metric of its summary (the timing, phase and
depth-convergence metrics of :func:`vsasfm.experiments.metrics.run_metrics`, ``nu_match_s``)
the relative difference ``|other - ref| / |ref|`` is printed, with the worst per metric and
whether each paper claim holds in both. Two kinds of metric are reported apart: the *end
residuals* (``nu_final``, ``z_final``, ``nu_rise_after_switch``), values at 1e-4 .. 1e-2 of
their initial value set by the measurement errors (pixel noise, tracking error) rather than
by the dynamics, are also given relative to their initial value (``nu0``, ``z0_norm``).
Exit status 1 when a non-residual metric differs by more than ``--tol`` or a claim differs.
Used for the AprilTag table of README.md (image sensing on tag corners vs camera sensing).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

METRICS = ("z_settle_s", "nu_match_s", "t_phase2_s", "t_phase3_s", "phase2_duration_s",
           "nu_settle_1pct_s", "sigma2_mean_0_5s", "sigma2_max", "z0_norm", "nu_at_switch",
           "delta_sq_at_switch", "nu_dev_after_switch", "nu_overshoot_after_switch")
RESIDUALS = {"nu_final": "nu0", "z_final": "z0_norm", "nu_rise_after_switch": "nu0"}


def _rel(a: float, b: float) -> float:
    if a == b:
        return 0.0
    return abs(b - a) / abs(a) if a else math.inf


def compare(ref: dict, other: dict, tol: float) -> tuple[list[str], bool]:
    lines = ["| run | metric | reference | other | rel. diff |", "|---|---|---|---|---|"]
    worst: dict[str, float] = {}
    ok = True
    for run, ra in ref["runs"].items():
        rb = other["runs"].get(run)
        if rb is None:
            lines.append(f"| {run} | (missing in other) | | | |")
            ok = False
            continue
        if ra["end_reason"] != rb["end_reason"]:
            ok = False
            lines.append(f"| {run} | end_reason | {ra['end_reason']} | {rb['end_reason']} | |")
        for k in (*METRICS, *RESIDUALS):
            va, vb = ra.get(k), rb.get(k)
            if va is None and vb is None:
                continue
            if va is None or vb is None:
                ok &= k in RESIDUALS
                lines.append(f"| {run} | {k} | {va} | {vb} | (one is None) |")
                continue
            r = _rel(va, vb)
            if k in RESIDUALS:
                scale = abs(ra.get(RESIDUALS[k]) or 1.0)
                d = abs(vb - va) / scale
                worst[k] = max(worst.get(k, 0.0), d)
                lines.append(f"| {run} | {k} | {va:.4g} | {vb:.4g} | {100 * r:.1f} % "
                             f"({100 * d:.3f} % of {RESIDUALS[k]}) |")
            else:
                worst[k] = max(worst.get(k, 0.0), r)
                ok &= r <= tol
                lines.append(f"| {run} | {k} | {va:.4g} | {vb:.4g} | {100 * r:.2f} % |")
    lines += ["", "| metric | worst rel. diff |", "|---|---|"]
    for k, v in worst.items():
        note = f" of {RESIDUALS[k]} (end residual)" if k in RESIDUALS else ""
        lines.append(f"| {k} | {100 * v:.2f} %{note} |")
    ca = {c["id"]: c["holds"] for c in ref["claims"]}
    cb = {c["id"]: c["holds"] for c in other["claims"]}
    lines += ["", "claims (reference / other): " + ", ".join(
        f"{i}: {ca[i]} / {cb.get(i)}" for i in ca)]
    ok &= ca == cb
    return lines, ok


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("reference", type=Path)
    ap.add_argument("other", type=Path)
    ap.add_argument("--tol", type=float, default=0.03)
    a = ap.parse_args(argv)
    ref = json.loads((a.reference / "summary.json").read_text())
    other = json.loads((a.other / "summary.json").read_text())
    lines, ok = compare(ref, other, a.tol)
    print("\n".join(lines))
    print(f"\nwithin {100 * a.tol:g} % on every non-residual metric, same claims: {ok}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
