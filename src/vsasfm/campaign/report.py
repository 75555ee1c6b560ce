"""Report of a sweep directory: ``report.md`` and ``figures/*.png``, from the results only.

Contents: the sweep (cases, domain, grid, base overrides), the run counts and redraws, the
success rate per case with its 95 % Wilson interval, the distributions of ``z_settle_s``
and ``nu_match_s`` per case, the end reasons per case, the metrics against every gridded
parameter (marginalized over the other grid keys) and every failed run with its reason,
seed and initial pose -- enough to replay it (``replay(out_dir, run_id)``).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..experiments.io import table_cell
from .store import load_results

#: Metrics summarized per case (when present).
SUMMARY_METRICS = ("z_settle_s", "nu_match_s", "nu_settle_1pct_s", "t_phase3_s", "nu_final",
                   "nu_overshoot_after_switch", "wall_s")
#: Metrics plotted against the gridded parameters.
GRID_METRICS = ("success", "z_settle_s", "nu_match_s", "nu_final")


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a proportion ``k / n``."""
    if n == 0:
        return (math.nan, math.nan)
    p = k / n
    d = 1.0 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return (max(0.0, c - h), min(1.0, c + h))


def _fmt(v: Any, nd: int = 4) -> str:
    return table_cell(v, nd)


def md_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(_fmt(v) for v in r) + " |" for r in rows]
    return "\n".join(out)


def _cases(df: Any, spec: dict[str, Any]) -> list[str]:
    listed = list(spec.get("sweep", {}).get("cases", []))
    return [c for c in listed if c in set(df["case"])] if len(df) else listed


def _box(ax: Any, df: Any, cases: list[str], col: str) -> None:
    data, labels = [], []
    for c in cases:
        v = df.loc[df["case"] == c, col].to_numpy(dtype=float) if col in df else np.array([])
        n_nan = int(np.sum(~np.isfinite(v)))
        v = v[np.isfinite(v)]
        data.append(v)
        labels.append(f"{c}\n(n={len(v)}, none={n_nan})")
    pos = np.arange(1, len(cases) + 1)
    ok = [i for i, d in enumerate(data) if len(d)]
    if ok:
        ax.boxplot([data[i] for i in ok], positions=pos[ok], widths=0.5, showfliers=True)
        rng = np.random.default_rng(0)
        for i in ok:
            d = data[i]
            if len(d) <= 300:
                ax.plot(pos[i] + rng.uniform(-0.15, 0.15, len(d)), d, ".", alpha=0.4, ms=3)
    ax.set_xticks(pos)
    ax.set_xticklabels(labels, fontsize=7)
    ax.set_xlim(0.4, len(cases) + 0.6)


def _figures(df: Any, spec: dict[str, Any], cases: list[str], fig_dir: Path) -> list[str]:
    from matplotlib.figure import Figure  # no pyplot: the caller's backend is left alone

    files = []
    for col, unit in (("z_settle_s", "s"), ("nu_match_s", "s")):
        cs = [c for c in cases if not (col == "nu_match_s" and c == "case0")]
        if not cs:
            continue
        fig = Figure(figsize=(max(4.0, 1.3 * len(cs) + 1.5), 3.6))
        ax = fig.subplots()
        _box(ax, df, cs, col)
        ax.set_ylabel(f"{col} ({unit})")
        none = "never settled" if col == "z_settle_s" else "no match / run or case0 failed"
        ax.set_title(f"{col} per case ('none': {none})", fontsize=9)
        ax.grid(alpha=0.3, axis="y")
        fig.tight_layout()
        name = f"{col}.png"
        fig.savefig(fig_dir / name, dpi=120)
        files.append(name)

    fig = Figure(figsize=(max(4.0, 1.1 * len(cases) + 1.5), 3.4))
    ax = fig.subplots()
    rates, lo, hi = [], [], []
    for c in cases:
        s = df.loc[df["case"] == c, "success"]
        k, n = int(s.sum()), len(s)
        r = k / n if n else math.nan
        a, b = wilson(k, n)
        rates.append(100 * r)
        lo.append(max(0.0, 100 * (r - a)) if n else 0.0)
        hi.append(max(0.0, 100 * (b - r)) if n else 0.0)
    x = np.arange(len(cases))
    ax.bar(x, rates, yerr=[lo, hi], capsize=4, color="tab:blue", alpha=0.8)
    ax.set_xticks(x)
    ax.set_xticklabels(cases, fontsize=8)
    ax.set_ylim(0, 105)
    ax.set_ylabel("success rate (%)")
    ax.set_title("success rate per case (95 % Wilson interval)", fontsize=9)
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    fig.savefig(fig_dir / "success_rate.png", dpi=120)
    files.append("success_rate.png")

    for key, values in spec.get("grid", {}).items():
        if key not in df:
            continue
        numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)
        xs = np.asarray(values, dtype=float) if numeric else np.arange(len(values))
        fig = Figure(figsize=(3.2 * len(GRID_METRICS), 3.2))
        axes = fig.subplots(1, len(GRID_METRICS))
        for ax, met in zip(axes, GRID_METRICS, strict=True):
            for c in cases:
                ys, q1, q3 = [], [], []
                for v in values:
                    sel = df[(df["case"] == c) & (df[key] == v)]
                    if met == "success":
                        y = 100 * sel["success"].mean() if len(sel) else math.nan
                        ys.append(y)
                        q1.append(y)
                        q3.append(y)
                        continue
                    col = sel[met].to_numpy(dtype=float) if met in sel else np.array([])  # type: ignore[assignment]
                    col = col[np.isfinite(col)]
                    ys.append(np.median(col) if len(col) else math.nan)  # type: ignore[call-overload]
                    q1.append(np.percentile(col, 25) if len(col) else math.nan)  # type: ignore[call-overload]
                    q3.append(np.percentile(col, 75) if len(col) else math.nan)  # type: ignore[call-overload]
                if met == "nu_match_s" and c == "case0":
                    continue
                color = f"C{cases.index(c) % 10}"
                ax.plot(xs, ys, "o-", label=c, ms=4, color=color)
                if met != "success":
                    ax.fill_between(xs, q1, q3, alpha=0.15, color=color)
            ax.set_xlabel(key)
            ax.set_ylabel("success (%)" if met == "success" else f"median {met}")
            if not numeric:
                ax.set_xticks(xs)
                ax.set_xticklabels([str(v) for v in values], fontsize=7)
            if met == "nu_final":
                ax.set_yscale("log")
            if met == "success":
                ax.set_ylim(-2, 102)
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize=7)
        fig.suptitle(f"metrics vs {key} (median, band: interquartile; other grid keys "
                     f"pooled)", fontsize=9)
        fig.tight_layout()
        name = f"grid_{key.replace('.', '_')}.png"
        fig.savefig(fig_dir / name, dpi=120)
        files.append(name)
    return files


def write_report(out_dir: str | Path, df: Any = None) -> Path:
    """Write ``out_dir/report.md`` and ``out_dir/figures/*.png``; returns the report path."""
    out = Path(out_dir)
    spec = json.loads((out / "sweep.json").read_text())
    manifest = (json.loads((out / "manifest.json").read_text())
                if (out / "manifest.json").is_file() else {})
    if df is None:
        df = load_results(out)
    fig_dir = out / "figures"
    fig_dir.mkdir(exist_ok=True)
    cases = _cases(df, spec)
    sw = spec["sweep"]
    grid = spec.get("grid", {})
    L: list[str] = [f"# Sweep `{sw['name']}`", ""]
    n_grid = int(np.prod([len(v) for v in grid.values()])) if grid else 1
    total = sw["n_runs"] * n_grid * len(sw["cases"])
    L += [f"- pose draws: {sw['n_runs']} (seed {sw['seed']}), grid points: {n_grid}, "
          f"cases: {', '.join(sw['cases'])} -> {total} runs; results present: {len(df)}",
          f"- infeasible draws redrawn: {manifest.get('n_redraws_total', 'n/a')} "
          f"{manifest.get('redraws', {})}"]
    for s in manifest.get("sessions", [])[-3:]:
        wall = s.get("wall_s")
        L.append(f"- session {s.get('started')}: {s.get('status')}, executed "
                 f"{s.get('executed')} runs on {s.get('workers')} worker(s) "
                 f"({s.get('scheduler')}), task errors {s.get('task_errors')}"
                 + (f", wall {wall:.1f} s" if isinstance(wall, (int, float)) else ""))
    L += ["", f"Success: run ended `completed`/`converged`, finite trace, "
          f"`nu_final < {sw['success_nu_ratio']} * nu0`.", ""]
    L += ["## Setup", "", "Base overrides:", "", "```json",
          json.dumps(spec.get("base", {}), indent=1), "```", "",
          "Initial-pose domain (offsets added to the base pose, uniform per axis; rotation "
          "offsets added to the theta-u components):", "",
          md_table(["", "x", "y", "z"],
                   [[k] + [str(v[a]) for a in ("x", "y", "z")]
                    for k, v in spec.get("domain", {}).items()]), ""]
    if grid:
        L += ["Grid:", "", md_table(["key", "values"],
                                    [[k, ", ".join(map(str, v))] for k, v in grid.items()]),
              ""]
    if not len(df):
        L += ["No results yet.", ""]
        (out / "report.md").write_text("\n".join(L) + "\n")
        return out / "report.md"

    files = _figures(df, spec, cases, fig_dir)

    L += ["## Success rate per case", ""]
    rows = []
    for c in cases:
        s = df.loc[df["case"] == c, "success"]
        k, n = int(s.sum()), len(s)
        a, b = wilson(k, n)
        rows.append([c, n, k, f"{100 * k / n:.2f} %" if n else "",
                     f"[{100 * a:.2f}, {100 * b:.2f}] %"])
    L += [md_table(["case", "runs", "successes", "rate", "95 % CI"], rows), "",
          "![success rate](figures/success_rate.png)", ""]

    L += ["## Metrics per case", "",
          "Median [5th, 95th percentile] over the runs where the metric is defined; "
          "`n` = runs where it is defined.", ""]
    mets = [m for m in SUMMARY_METRICS if m in df]
    rows = []
    for c in cases:
        sel = df[df["case"] == c]
        r: list[Any] = [c]
        for m in mets:
            v = sel[m].to_numpy(dtype=float)
            v = v[np.isfinite(v)]
            r.append(f"{np.median(v):.4g} [{np.percentile(v, 5):.4g}, "
                     f"{np.percentile(v, 95):.4g}] (n={len(v)})" if len(v) else "")
        rows.append(r)
    L += [md_table(["case"] + mets, rows), ""]
    for name in ("z_settle_s.png", "nu_match_s.png"):
        if name in files:
            L += [f"![{name[:-4]}](figures/{name})", ""]

    L += ["## End reasons", ""]
    reasons = sorted(set(df["end_reason"]))
    L += [md_table(["case"] + reasons,
                   [[c] + [int(((df["case"] == c) & (df["end_reason"] == r)).sum())
                           for r in reasons] for c in cases]), ""]
    fr = sorted(set(df["fail_reason"]) - {""})
    if fr:
        L += ["Failure reasons:", "",
              md_table(["case"] + fr,
                       [[c] + [int(((df["case"] == c) & (df["fail_reason"] == r)).sum())
                               for r in fr] for c in cases]), ""]

    if grid:
        L += ["## Metrics vs gridded parameters", ""]
        for key, values in grid.items():
            if key not in df:
                continue
            rows = []
            for v in values:
                for c in cases:
                    sel = df[(df["case"] == c) & (df[key] == v)]
                    if not len(sel):
                        continue
                    med = {m: (np.nanmedian(sel[m].to_numpy(dtype=float))
                               if m in sel and np.isfinite(sel[m].to_numpy(dtype=float)).any()
                               else None) for m in ("z_settle_s", "nu_match_s", "nu_final")}
                    rows.append([v, c, len(sel), f"{100 * sel['success'].mean():.1f} %",
                                 med["z_settle_s"], med["nu_match_s"], med["nu_final"]])
            L += [f"### `{key}`", "",
                  md_table([key, "case", "runs", "success", "median z_settle_s",
                            "median nu_match_s", "median nu_final"], rows), "",
                  f"![{key}](figures/grid_{key.replace('.', '_')}.png)", ""]

    fails = df[~df["success"].astype(bool)]
    if len(fails):
        order = {c: k for k, c in enumerate(cases)}
        fails = fails.assign(_o=fails["case"].map(order)).sort_values(
            ["_o", "pose_index", "grid_index"], kind="stable")
    L += [f"## Failures ({len(fails)})", ""]
    if len(fails):
        gk = [k for k in grid if k in df]
        L += ["Replay one with `replay(out_dir, run_id)`.", ""]
        rows = []
        for _, r in fails.iterrows():
            t = [r.get("init_tx_m"), r.get("init_ty_m"), r.get("init_tz_m")]
            a = [r.get("init_rx_deg"), r.get("init_ry_deg"), r.get("init_rz_deg")]  # type: ignore[assignment]
            rows.append([r["run_id"], r["case"], int(r["pose_index"])]
                        + [r[k] for k in gk]
                        + [int(r["seed"]), r["fail_reason"], r["end_reason"],
                           str(r.get("end_detail", ""))[:160],
                           r.get("t_end_s"), r.get("nu0"), r.get("nu_final"),
                           "[" + ", ".join(_fmt(x, 4) for x in t) + "]",
                           "[" + ", ".join(_fmt(x, 4) for x in a) + "]"])  # type: ignore[attr-defined]
        L += [md_table(["run_id", "case", "pose"] + gk
                       + ["seed", "fail_reason", "end_reason", "detail", "t_end_s", "nu0",
                          "nu_final", "init t (m)", "init theta-u (deg)"], rows), ""]
    else:
        L += ["None.", ""]
    path = out / "report.md"
    tmp = path.with_name("report.md.tmp")
    tmp.write_text("\n".join(L) + "\n")
    tmp.replace(path)
    return path
