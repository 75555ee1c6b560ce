"""From a study's rows (and its few traces) to numbers, tables and figures: one analysis per
part kind. Everything here reads data only (never simulates).

Each ``analyze_<kind>(ctx)`` returns ``values`` (name -> number or text, names prefixed
with the part's name: ``decomposition.case1.z_settle_s``) and ``tables`` (name -> a markdown
table) and draws its figures into ``ctx.fig_dir``. :func:`followups` names the runs whose
traces an analysis draws (re-simulated by the driver with ``traces``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..experiments.claims import (
    CLOSED_FORM_TOL_CAMERA,
    follows_closed_form,
    matches_earlier,
    reaches_only_at_end,
    settles_faster,
)
from ..experiments.io import table_cell
from .spec import Part

#: Metrics of the decomposition, in table order.
DECOMP_METRICS = ("z_settle_s", "nu_match_s", "path_length_m", "peak_speed_mps",
                  "sigma2_integral")
#: A case-2 run "converges" when its depth error settles (``z_settle_s`` not None).
NEVER = "never"


@dataclass
class Ctx:
    part: Part
    rows: list[dict[str, Any]]  # this part's rows
    traces: dict[str, dict[str, np.ndarray]]  # run_id -> trace (followups only)
    fig_dir: Path
    all_rows: list[dict[str, Any]] = field(default_factory=list)
    figures: list[str] = field(default_factory=list)
    #: figures an analysis has but could not draw from this data: name -> why
    undrawn: dict[str, str] = field(default_factory=dict)


# ----------------------------------------------------------------------------- helpers
def num(v: Any) -> float | None:
    """``v`` as a finite float, else ``None``."""
    if v is None or isinstance(v, bool) or isinstance(v, str):
        return None
    f = float(v)
    return f if math.isfinite(f) else None


def median(vals: Iterable[Any]) -> float | None:
    v = [x for x in (num(a) for a in vals) if x is not None]
    return float(np.median(v)) if v else None


def success_rate(rows: Sequence[dict[str, Any]]) -> float | None:
    rs = [r for r in rows if r.get("end_reason") != "infeasible"]
    return sum(1 for r in rs if r.get("success") is True) / len(rs) if rs else None


def sel(rows: Iterable[dict[str, Any]], **kv: Any) -> list[dict[str, Any]]:
    return [r for r in rows if all(_eq(r.get(k), v) for k, v in kv.items())]


def _eq(a: Any, b: Any) -> bool:
    fa, fb = num(a), num(b)
    if fa is not None and fb is not None:
        return abs(fa - fb) <= 1e-12 * max(1.0, abs(fb))
    return a == b


def one(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    return rows[0] if rows else {}


def fmt(v: Any, nd: int = 3) -> str:
    """A table cell: ``None`` -> "—", numbers with ``nd`` significant digits."""
    return table_cell(v, nd, empty="—")


def pct(v: float | None) -> str:
    return "—" if v is None else f"{100.0 * v:.0f} %"


def md_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(c.replace("|", "\\|") if isinstance(c, str) else fmt(c)
                              for c in r) + " |" for r in rows]
    return "\n".join(out)


def dim_values(part: Part, key: str) -> list[Any]:
    for d in part.dims:
        if d.key == key:
            return list(d.values)
    return []


def reference_point(part: Part) -> dict[str, Any]:
    """The point of the dimensions at the part's base values (``*`` dims: 1.0); a dimension
    without its base value among its values takes its first."""
    ref: dict[str, Any] = {}
    for d in part.dims:
        v = part.base[d.section][d.name]
        want = 1.0 if d.scale else (v[d.index] if d.index is not None else v)
        ref[d.key] = next((x for x in d.values if _eq(x, want)), d.values[0])
    return ref


def ratio(a: Any, b: Any) -> float | None:
    fa, fb = num(a), num(b)
    return None if fa is None or fb is None or fb == 0 else fa / fb


class _Figures:
    """``subplots``/``close`` on :class:`matplotlib.figure.Figure` objects, without pyplot (the
    caller's matplotlib backend is left alone)."""

    @staticmethod
    def subplots(nrows: int = 1, ncols: int = 1, figsize: Any = None, **kw: Any) -> Any:
        from matplotlib.figure import Figure

        fig = Figure(figsize=figsize)
        return fig, fig.subplots(nrows, ncols, **kw)

    @staticmethod
    def close(fig: Any) -> None:
        """Nothing to release: a Figure without pyplot is not registered anywhere."""


def _plt() -> Any:
    return _Figures


def save_fig(ctx: Ctx, fig: Any, name: str) -> None:
    plt = _plt()
    ctx.fig_dir.mkdir(parents=True, exist_ok=True)
    fig.savefig(ctx.fig_dir / f"{name}.png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    ctx.figures.append(name)


def _heat(ax: Any, M: np.ndarray, xs: Sequence[Any], ys: Sequence[Any], xlabel: str,
          ylabel: str, title: str, cells: np.ndarray | None = None, cmap: str = "viridis",
          vmin: float | None = None, vmax: float | None = None) -> Any:
    im = ax.imshow(M, origin="lower", aspect="auto", cmap=cmap, vmin=vmin, vmax=vmax)
    ax.set_xticks(range(len(xs)), [fmt(x) for x in xs])
    ax.set_yticks(range(len(ys)), [fmt(y) for y in ys])
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9)
    if cells is not None:
        for i in range(cells.shape[0]):
            for j in range(cells.shape[1]):
                dark = False
                if np.isfinite(M[i, j]):
                    r, g, b, _ = im.cmap(im.norm(M[i, j]))
                    dark = 0.299 * r + 0.587 * g + 0.114 * b < 0.5
                ax.text(j, i, cells[i, j], ha="center", va="center", fontsize=7,
                        color="white" if dark else "black")
    return im


# ----------------------------------------------------------------------------- followups
def followups(part: Part, rows: list[dict[str, Any]]) -> list[tuple[str, int, int]]:
    """``(start, pose_index, point)`` of the groups whose traces the analysis draws."""
    pts = part.points()
    ref = reference_point(part)
    g_ref = next((g for g, p in enumerate(pts) if all(_eq(p[k], v) for k, v in ref.items())),
                 0)
    if part.kind == "case2_map":
        return [("base", 0, g_ref)]
    if part.kind == "phase2_map":
        cand = [r for r in sel(rows, case="case1_no_phase2")
                if num(r.get("nu_overshoot_after_switch")) is not None
                and num(r.get("nu_at_switch"))]
        if not cand:
            return [("base", 0, g_ref)]
        best = max(cand, key=lambda r: r["nu_overshoot_after_switch"] / r["nu_at_switch"])
        return [(best["start"], int(best["pose_index"]), int(best["point"]))]
    if part.kind == "near_goal":
        fail = [r for r in sel(rows, case="case1", start="starts", point=g_ref)
                if r.get("success") is False and r.get("end_reason") == "completed"]
        fail = fail or [r for r in sel(rows, case="case1", start="starts")
                        if r.get("success") is False]
        return [("starts", int(fail[0]["pose_index"]), int(fail[0]["point"]))] if fail else []
    return []


def trace_of(ctx: Ctx, start: str, pose: int, point: int, case: str
             ) -> dict[str, np.ndarray] | None:
    r = one(sel(ctx.rows, start=start, pose_index=pose, point=point, case=case))
    return ctx.traces.get(r.get("run_id", ""))


# ----------------------------------------------------------------------------- kinds
def _point_label(part: Part, r: dict[str, Any]) -> list[str]:
    return [fmt(r.get(d.key)) for d in part.dims]


def generic(ctx: Ctx) -> tuple[dict[str, Any], dict[str, str]]:
    """Per point and case: the base start's metrics, the starts' success and medians."""
    part, rows = ctx.part, ctx.rows
    vals: dict[str, Any] = {}
    head = [d.key for d in part.dims] + ["case", "base: end", "z_settle_s", "nu_match_s",
                                         "path_length_m", "peak_speed_mps", "sigma2_integral"]
    body = []
    shead = [d.key for d in part.dims] + ["case", "starts", "success", "median z_settle_s",
                                          "median nu_match_s", "median path_length_m",
                                          "median peak_speed_mps", "median sigma2_integral"]
    sbody = []
    for g, point in enumerate(part.points()):
        for case in part.cases:
            b = one(sel(rows, start="base", point=g, case=case))
            lab = [fmt(point[d.key]) for d in part.dims]
            body.append(lab + [case, b.get("end_reason", "—")]
                        + [b.get(m) for m in DECOMP_METRICS])
            st = sel(rows, start="starts", point=g, case=case)
            if st:
                sr = success_rate(st)
                sbody.append(lab + [case, len(st), pct(sr)]
                             + [median(r.get(m) for r in st) for m in DECOMP_METRICS])
                vals[f"{part.name}.g{g}.{case}.success"] = sr
            for m in DECOMP_METRICS:
                vals[f"{part.name}.g{g}.{case}.{m}"] = b.get(m)
    tables = {f"{part.name}.base": md_table(head, body)}
    if sbody:
        tables[f"{part.name}.starts"] = md_table(shead, sbody)
    return vals, tables


def analyze_decomposition(ctx: Ctx) -> tuple[dict[str, Any], dict[str, str]]:
    """Case 1's advantage decomposed: the norm law alone (``case1_no_active``) against the
    paper's case 1 over the ``gains.k_sigma x gains.k_d1`` grid."""
    part, rows = ctx.part, ctx.rows
    vals, tables = generic(ctx)
    ks, kd = dim_values(part, "gains.k_sigma"), dim_values(part, "gains.k_d1")
    ref = reference_point(part)
    pts = part.points()

    def g_of(k_s: Any, k_d: Any) -> int:
        return next(g for g, p in enumerate(pts) if _eq(p.get("gains.k_sigma"), k_s)
                    and _eq(p.get("gains.k_d1"), k_d))

    p = part.name
    g0 = g_of(ref.get("gains.k_sigma"), ref.get("gains.k_d1")) if ks and kd else 0
    b1 = one(sel(rows, start="base", point=g0, case="case1"))
    bn = one(sel(rows, start="base", point=g0, case="case1_no_active"))
    b0 = one(sel(rows, start="base", point=g0, case="case0"))
    vals.update({f"{p}.k_sigma": ref.get("gains.k_sigma"), f"{p}.k_d1": ref.get("gains.k_d1")})
    for name, r in (("case1", b1), ("case1_no_active", bn), ("case0", b0)):
        for m in (*DECOMP_METRICS, "end_reason", "sigma2_mean_0_5s", "nu_final"):
            vals[f"{p}.{name}.{m}"] = r.get(m)
    sp = ratio(bn.get("z_settle_s"), b1.get("z_settle_s"))
    vals[f"{p}.speedup"] = sp
    vals[f"{p}.active_gain_pct"] = None if sp is None else 100.0 * (sp - 1.0)
    vals[f"{p}.sigma2_integral_ratio"] = ratio(b1.get("sigma2_integral"),
                                               bn.get("sigma2_integral"))
    st1 = sel(rows, start="starts", point=g0, case="case1")
    stn = sel(rows, start="starts", point=g0, case="case1_no_active")
    st0 = sel(rows, start="starts", point=g0, case="case0")
    vals[f"{p}.starts.n"] = len(st1)
    vals[f"{p}.starts.case1.success"] = success_rate(st1)
    vals[f"{p}.starts.case1_no_active.success"] = success_rate(stn)
    vals[f"{p}.starts.case0.success"] = success_rate(st0)
    vals[f"{p}.starts.case1.z_settle_s"] = median(r.get("z_settle_s") for r in st1)
    vals[f"{p}.starts.case1_no_active.z_settle_s"] = median(r.get("z_settle_s") for r in stn)
    # over the grid: speed-up of z at the base start and success on the starts
    best: tuple[float, int] | None = None
    any_best: tuple[float, int, str, float | None] | None = None
    low: tuple[float | None, Any, str, float | None] | None = None
    if ks and kd:
        S = np.full((len(kd), len(ks)), np.nan)
        R = np.full((len(kd), len(ks)), np.nan)
        cS = np.empty(S.shape, dtype=object)
        cR = np.empty(S.shape, dtype=object)
        grid_rows = []
        for i, k_d in enumerate(kd):
            for j, k_s in enumerate(ks):
                g = g_of(k_s, k_d)
                r1 = one(sel(rows, start="base", point=g, case="case1"))
                rn = one(sel(rows, start="base", point=g, case="case1_no_active"))
                s = ratio(rn.get("z_settle_s"), r1.get("z_settle_s"))
                ok1 = r1.get("success") is True
                S[i, j] = s if s is not None else np.nan
                why = "" if ok1 else str(r1.get("fail_reason") or "fail")
                cS[i, j] = (fmt(s, 3) + ("\n" + why if why else "") if s is not None
                            else why or NEVER)
                sr1 = success_rate(sel(rows, start="starts", point=g, case="case1"))
                srn = success_rate(sel(rows, start="starts", point=g, case="case1_no_active"))
                R[i, j] = np.nan if sr1 is None else sr1
                cR[i, j] = f"{pct(sr1)}\n({pct(srn)})"
                med1 = median(r.get("z_settle_s")
                              for r in sel(rows, start="starts", point=g, case="case1"))
                medn = median(r.get("z_settle_s") for r in
                              sel(rows, start="starts", point=g, case="case1_no_active"))
                grid_rows.append([k_d, k_s, r1.get("z_settle_s"), rn.get("z_settle_s"),
                                  fmt(s, 3), r1.get("end_reason", "—"), pct(sr1), pct(srn),
                                  med1, medn])
                if s is not None and ok1 and (sr1 or 0.0) >= (srn or 0.0) and (
                        best is None or s > best[0]):
                    best = (s, g)
                if s is not None and (any_best is None or s > any_best[0]):
                    any_best = (s, g, str(r1.get("end_reason")), sr1)
                if _eq(k_s, ref.get("gains.k_sigma")) and _eq(k_d, min(kd)):
                    low = (s, k_d, str(r1.get("end_reason")), sr1)
        tables[f"{p}.grid"] = md_table(
            ["k_d1", "k_sigma", "case 1 z_settle_s", "norm law alone z_settle_s",
             "speed-up", "case 1 end", "case 1 success (starts)",
             "norm law alone success (starts)", "case 1 median z_settle_s (starts)",
             "norm law alone median z_settle_s (starts)"], grid_rows)
        plt = _plt()
        fig, axs = plt.subplots(1, 2, figsize=(11, 3.8))
        im = _heat(axs[0], S, ks, kd, "k_sigma", "k_d1",
                   "z_settle(norm law alone) / z_settle(case 1), default start\n"
                   "(a failed case 1 run: its reason)", cS,
                   cmap="viridis")
        fig.colorbar(im, ax=axs[0])
        im = _heat(axs[1], R, ks, kd, "k_sigma", "k_d1",
                   f"success on {len(st1)} starts: case 1 (norm law alone)", cR,
                   cmap="RdYlGn", vmin=0.0, vmax=1.0)
        fig.colorbar(im, ax=axs[1])
        save_fig(ctx, fig, f"{p}_grid")
    vals[f"{p}.best.speedup"] = best[0] if best else None
    if best:
        bp = pts[best[1]]
        vals[f"{p}.best.k_sigma"] = bp.get("gains.k_sigma")
        vals[f"{p}.best.k_d1"] = bp.get("gains.k_d1")
        vals[f"{p}.best.case1.success"] = success_rate(
            sel(rows, start="starts", point=best[1], case="case1"))
    else:
        vals[f"{p}.best.k_sigma"] = vals[f"{p}.best.k_d1"] = None
        vals[f"{p}.best.case1.success"] = None
    vals[f"{p}.meets_1p5x"] = bool(best and best[0] >= 1.5)
    for key, tup in (("max_any", any_best), ("low_kd1", low)):
        if tup is None:
            for k in ("speedup", "k_sigma", "k_d1", "end", "case1.success"):
                vals[f"{p}.{key}.{k}"] = None
            continue
        vals[f"{p}.{key}.speedup"] = tup[0]
        if key == "max_any":
            vals[f"{p}.{key}.k_sigma"] = pts[tup[1]].get("gains.k_sigma")
            vals[f"{p}.{key}.k_d1"] = pts[tup[1]].get("gains.k_d1")
        else:
            vals[f"{p}.{key}.k_sigma"] = ref.get("gains.k_sigma")
            vals[f"{p}.{key}.k_d1"] = tup[1]
        vals[f"{p}.{key}.end"] = tup[2]
        vals[f"{p}.{key}.case1.success"] = tup[3]
    # the paper point, both laws, side by side
    tables[f"{p}.paper_point"] = md_table(
        ["run", *DECOMP_METRICS, "success (starts)", "median z_settle_s (starts)"],
        [[name, *[r.get(m) for m in DECOMP_METRICS], pct(success_rate(st)),
          median(x.get("z_settle_s") for x in st)]
         for name, r, st in (("case 1 (paper)", b1, st1), ("norm law alone", bn, stn),
                             ("case 0 (true depths)", b0, st0))])
    return vals, tables


def analyze_strategies(ctx: Ctx) -> tuple[dict[str, Any], dict[str, str]]:
    """The active strategies side by side: the generic tables per point and case, and per
    point (a strategy, with whatever other dimensions) how much faster case 1's z settles
    than the norm law alone's (``case1_no_active``) on the base start and, paired start by
    start, on the starts, with both success rates; ``best`` is the largest base-start
    speed-up among the points that keep case 1's success on the starts at least the norm
    law's (the issue's question: 1.5x without losing success rate)."""
    part, rows = ctx.part, ctx.rows
    p = part.name
    vals, tables = generic(ctx)
    body = []
    best: tuple[float, int] | None = None
    for g, point in enumerate(part.points()):
        r1 = one(sel(rows, start="base", point=g, case="case1"))
        rn = one(sel(rows, start="base", point=g, case="case1_no_active"))
        sp = ratio(rn.get("z_settle_s"), r1.get("z_settle_s"))
        s1 = sel(rows, start="starts", point=g, case="case1")
        paired = []
        for r in s1:
            q = one(sel(rows, start="starts", point=g, case="case1_no_active",
                        pose_index=r["pose_index"]))
            x = ratio(q.get("z_settle_s"), r.get("z_settle_s"))
            if x is not None:
                paired.append(x)
        sr1 = success_rate(s1)
        srn = success_rate(sel(rows, start="starts", point=g, case="case1_no_active"))
        vals[f"{p}.g{g}.speedup"] = sp
        vals[f"{p}.g{g}.speedup_starts_median"] = median(paired)
        body.append([fmt(point[d.key]) for d in part.dims]
                    + [sp, r1.get("end_reason", "—"), median(paired), pct(sr1), pct(srn)])
        if sp is not None and r1.get("success") is True and (sr1 or 0.0) >= (srn or 0.0) \
                and (best is None or sp > best[0]):
            best = (sp, g)
    tables[f"{p}.speedup"] = md_table(
        [d.key for d in part.dims] + ["speed-up of z over the norm law alone (base start)",
                                      "case 1 end", "median speed-up (starts, paired)",
                                      "case 1 success (starts)",
                                      "norm law alone success (starts)"], body)
    vals[f"{p}.best.speedup"] = best[0] if best else None
    vals[f"{p}.best.point"] = (", ".join(f"{k} = {fmt(v)}" for k, v in
                                         part.points()[best[1]].items()) if best else "—")
    vals[f"{p}.meets_1p5x"] = bool(best and best[0] >= 1.5)
    return vals, tables


def _cell_state(r: dict[str, Any]) -> tuple[float, str]:
    """``(log10 z_final / z0, label)`` of a case-2 map cell."""
    if not r or r.get("end_reason") == "infeasible":
        return np.nan, "–"
    z0, zf = num(r.get("z0_norm")), num(r.get("z_final"))
    v = math.log10(zf / z0) if z0 and zf else np.nan
    zs = num(r.get("z_settle_s"))
    if r.get("end_reason") not in ("completed", "converged"):
        return v, "fault"
    return v, fmt(zs, 2) if zs is not None else "×"


def analyze_case2_map(ctx: Ctx) -> tuple[dict[str, Any], dict[str, str]]:
    """Where case 2 converges: depth prior x rotation about the optical axis x translation
    amplitude, at the base start; and the mechanism on the reference run's trace."""
    part, rows = ctx.part, ctx.rows
    p = part.name
    keys = [d.key for d in part.dims]
    zk = next((k for k in keys if k.startswith("scene.z_hat0_m")), keys[0] if keys else "")
    rk = next((k for k in keys if k.startswith("scene.init_rotation_deg")), "")
    tk = next((k for k in keys if k.startswith("scene.init_translation_m")), "")
    zs, rs, ts = dim_values(part, zk), dim_values(part, rk), dim_values(part, tk) or [None]
    pts = part.points()
    vals: dict[str, Any] = {}
    tables: dict[str, str] = {}
    feas = [r for r in sel(rows, start="base", case="case2") if r.get("end_reason")
            != "infeasible"]
    conv = [r for r in feas if num(r.get("z_settle_s")) is not None
            and r.get("end_reason") in ("completed", "converged")]
    vals[f"{p}.n_feasible"] = len(feas)
    vals[f"{p}.n_converged"] = len(conv)
    vals[f"{p}.n_points"] = len(pts)
    both = []
    for r in conv:
        r1 = one(sel(rows, start="base", point=r["point"], case="case1"))
        q = ratio(r.get("z_settle_s"), r1.get("z_settle_s"))
        if q is not None:
            both.append(q)
    vals[f"{p}.ratio_where_converges"] = median(both)
    vals[f"{p}.ratio_min"] = min(both) if both else None
    vals[f"{p}.ratio_max"] = max(both) if both else None
    for z in zs:
        rz = [r for r in feas if _eq(r.get(zk), z)]
        vals[f"{p}.converged_at_zhat.{fmt(z)}"] = (
            f"{sum(1 for r in rz if r in conv)}/{len(rz)}")
    ref = reference_point(part)
    g_ref = next((g for g, pt in enumerate(pts) if all(_eq(pt[k], v) for k, v in ref.items())),
                 0)
    rr = one(sel(rows, start="base", point=g_ref, case="case2"))
    r1 = one(sel(rows, start="base", point=g_ref, case="case1"))
    for name, r in (("case2", rr), ("case1", r1)):
        for m in ("z_settle_s", "z0_norm", "z_final", "end_reason", "sigma2_integral"):
            vals[f"{p}.ref.{name}.{m}"] = r.get(m)
    vals[f"{p}.ref.sigma2_integral_ratio"] = ratio(r1.get("sigma2_integral"),
                                                   rr.get("sigma2_integral"))
    # the map: one table and one panel per translation amplitude
    plt = _plt()
    maps: list[str] = []
    fig, axs = plt.subplots(1, len(ts), figsize=(4.2 * len(ts), 3.6), squeeze=False)
    for k, tv in enumerate(ts):
        M = np.full((len(zs), len(rs) or 1), np.nan)
        C = np.empty(M.shape, dtype=object)
        trows = []
        for i, z in enumerate(zs):
            line = [fmt(z)]
            for j, rv in enumerate(rs or [None]):
                cand = [r for r in sel(rows, start="base", case="case2")
                        if _eq(r.get(zk), z) and (rv is None or _eq(r.get(rk), rv))
                        and (tv is None or _eq(r.get(tk), tv))]
                M[i, j], C[i, j] = _cell_state(one(cand))
                line.append(C[i, j])
            trows.append(line)
        title = f"{tk} = {fmt(tv)}" if tv is not None else "case 2"
        tables[f"{p}.map.{k}"] = md_table([f"{zk} \\ {rk}"] + [fmt(r) for r in rs], trows)
        maps.append(f"{title}:\n\n" + tables[f"{p}.map.{k}"])
        im = _heat(axs[0, k], M, rs or [0], zs, rk, zk, title, C, cmap="coolwarm",
                   vmin=-2.0, vmax=2.0)
    fig.colorbar(im, ax=axs[0, -1], label="log10 |z(T)| / |z(0)| (case 2)")
    fig.suptitle("Case 2: z_settle_s (s), × = never settles, fault = run ended early, "
                 "– = start infeasible", fontsize=9)
    save_fig(ctx, fig, f"{p}_map")
    tables[f"{p}.maps"] = "\n\n".join(maps)
    vals[f"{p}.converged_per_prior"] = "; ".join(
        f"{fmt(z)} m: {vals[f'{p}.converged_at_zhat.{fmt(z)}']}" for z in zs)
    vals[f"{p}.translation_scales"] = ", ".join(fmt(t) for t in ts if t is not None)
    # the mechanism on the reference run
    tr2 = trace_of(ctx, "base", 0, g_ref, "case2")
    tr1 = trace_of(ctx, "base", 0, g_ref, "case1")
    for k in ("t_zmin", "zmin", "z_end", "frac_growth_wins_after_zmin",  # type: ignore[assignment]
              "median_zrate_after_zmin", "median_obsrate_after_zmin",
              "median_chi_hat_over_chi_end", "case1_median_obsrate_0_5s",
              "case2_median_obsrate_0_5s"):
        vals[f"{p}.mech.{k}"] = None
    if tr2 is None:
        ctx.undrawn[f"{p}_mechanism"] = "no trace of the reference start (infeasible here)"
    if tr2 is not None:
        n = sum(1 for c in tr2 if c.startswith("zrate"))
        fig, axs = plt.subplots(4, 1, figsize=(7, 8.5), sharex=True)
        for tr, lab, col in ((tr2, "case 2", "tab:red"), (tr1, "case 1", "tab:blue")):
            if tr is None:
                continue
            t = tr["t"]
            axs[0].plot(t, tr["z_norm"], color=col, label=lab)
            axs[1].semilogy(t, np.maximum(tr["sigma2"], 1e-12), color=col, label=lab)
            fu = sum(tr[f"fu_hat{i}"] for i in range(n))
            axs[2].plot(t, fu, color=col, label=lab)
            zr = np.mean([tr[f"zrate{i}"] for i in range(n)], axis=0)
            ob = np.mean([tr[f"obsrate{i}"] for i in range(n)], axis=0)
            axs[3].plot(t, zr, color=col, label=f"{lab}: model growth rate of z")
            axs[3].plot(t, ob, color=col, ls=":", label=f"{lab}: alpha sigma_i^2")
        axs[0].set_ylabel("|z| = |chi - chi_hat|")
        axs[1].set_ylabel("sigma^2")
        axs[2].set_ylabel("sum_i f_u(s, chi_hat, u)")
        axs[3].set_ylabel("rate (1/s), mean over points")
        axs[3].set_yscale("symlog", linthresh=0.1)
        axs[3].set_xlabel("t (s)")
        for a in axs:
            a.grid(alpha=0.3)
            a.legend(fontsize=7)
        axs[0].set_title("The mechanism of case 2's divergence (reference start)", fontsize=9)
        save_fig(ctx, fig, f"{p}_mechanism")
        t = tr2["t"]
        zr = np.mean([tr2[f"zrate{i}"] for i in range(n)], axis=0)
        ob = np.mean([tr2[f"obsrate{i}"] for i in range(n)], axis=0)
        k_min = int(np.argmin(tr2["z_norm"]))
        vals[f"{p}.mech.t_zmin"] = float(t[k_min])
        vals[f"{p}.mech.zmin"] = float(tr2["z_norm"][k_min])
        vals[f"{p}.mech.z_end"] = float(tr2["z_norm"][-1])
        after = slice(k_min, None)
        vals[f"{p}.mech.frac_growth_wins_after_zmin"] = float(
            np.mean(zr[after] > ob[after])) if len(t[after]) else None
        vals[f"{p}.mech.median_zrate_after_zmin"] = float(np.median(zr[after]))
        vals[f"{p}.mech.median_obsrate_after_zmin"] = float(np.median(ob[after]))
        vals[f"{p}.mech.median_chi_hat_over_chi_end"] = float(np.median(
            [tr2[f"chi_hat{i}"][-1] / tr2[f"chi{i}"][-1] for i in range(n)]))
        if tr1 is not None:
            ob1 = np.mean([tr1[f"obsrate{i}"] for i in range(n)], axis=0)
            vals[f"{p}.mech.case1_median_obsrate_0_5s"] = float(np.median(ob1[tr1["t"] <= 5]))
            vals[f"{p}.mech.case2_median_obsrate_0_5s"] = float(np.median(ob[t <= 5]))
    return vals, tables


def analyze_phase2_map(ctx: Ctx) -> tuple[dict[str, Any], dict[str, str]]:
    """Where phase 2 lasts, and where skipping it makes nu overshoot or depart from (12)."""
    part, rows = ctx.part, ctx.rows
    p = part.name
    pts = part.points()
    vals: dict[str, Any] = {}
    body, sbody = [], []
    n_last = 0
    for g, pt in enumerate(pts):
        lab = [fmt(pt[d.key]) for d in part.dims]
        a = one(sel(rows, start="base", point=g, case="case1"))
        b = one(sel(rows, start="base", point=g, case="case1_no_phase2"))
        dur = num(a.get("phase2_duration_s"))
        n_last += 1 if dur and dur > 0 else 0
        rel_ov = ratio(b.get("nu_overshoot_after_switch"), b.get("nu_at_switch"))
        body.append(lab + [b.get("delta_sq_at_switch"), a.get("phase2_duration_s"),
                           b.get("nu_overshoot_after_switch"), fmt(rel_ov, 2),
                           a.get("nu_dev_after_switch"), b.get("nu_dev_after_switch"),
                           a.get("end_reason", "—"), b.get("end_reason", "—")])
        sa = sel(rows, start="starts", point=g, case="case1")
        sb = sel(rows, start="starts", point=g, case="case1_no_phase2")
        if sa:
            lasts = [r for r in sa if (num(r.get("phase2_duration_s")) or 0.0) > 0.0]
            sbody.append(lab + [len(sa), pct(len(lasts) / len(sa)),  # type: ignore[arg-type, list-item]
                                median(r.get("phase2_duration_s") for r in sa),  # type: ignore[list-item]
                                median(r.get("nu_overshoot_after_switch") for r in sb),  # type: ignore[list-item]
                                max((num(r.get("nu_overshoot_after_switch")) or 0.0  # type: ignore[list-item]
                                     for r in sb), default=None),
                                median(r.get("nu_dev_after_switch") for r in sa),  # type: ignore[list-item]
                                median(r.get("nu_dev_after_switch") for r in sb)])  # type: ignore[list-item]
    dn = [d.key for d in part.dims]
    tables = {f"{p}.base": md_table(
        dn + ["delta^T delta at nu_T (no phase 2)", "phase 2 lasts (s)",
              "overshoot without phase 2", "overshoot / nu(switch)", "dev. from (12) with",
              "dev. from (12) without", "end with", "end without"], body)}
    if sbody:
        tables[f"{p}.starts"] = md_table(
            dn + ["starts", "phase 2 lasts", "median phase 2 (s)",
                  "median overshoot without", "max overshoot without",
                  "median dev. from (12) with", "median dev. from (12) without"], sbody)
    vals[f"{p}.n_points"] = len(pts)
    vals[f"{p}.n_phase2_lasts"] = n_last
    cand = [r for r in sel(rows, case="case1_no_phase2")
            if num(r.get("nu_overshoot_after_switch")) is not None and num(r.get("nu_at_switch"))]
    best = max(cand, key=lambda r: r["nu_overshoot_after_switch"] / r["nu_at_switch"],
               default=None)
    vals[f"{p}.max_overshoot_rel"] = (best["nu_overshoot_after_switch"] / best["nu_at_switch"]
                                      if best else None)
    vals[f"{p}.max_overshoot"] = best["nu_overshoot_after_switch"] if best else None
    vals[f"{p}.max_overshoot_where"] = (
        ", ".join(f"{k} = {fmt(best.get(k))}" for k in dn)
        + (f", start {best['start']} #{int(best['pose_index'])}" if best else "")
        if best else "—")
    n_ov = sum(1 for r in cand if r["nu_overshoot_after_switch"] > 0.05 * r["nu_at_switch"])
    vals[f"{p}.n_overshoot_5pct"] = n_ov
    vals[f"{p}.n_runs_no_phase2"] = len(cand)
    devs = []
    for r in sel(rows, case="case1_no_phase2"):
        a = one(sel(rows, start=r["start"], pose_index=r["pose_index"], point=r["point"],
                    case="case1"))
        q = ratio(r.get("nu_dev_after_switch"), a.get("nu_dev_after_switch"))
        if q is not None and (num(a.get("phase2_duration_s")) or 0.0) > 0.0:
            devs.append(q)
    vals[f"{p}.dev_ratio_where_phase2_lasts"] = median(devs)
    vals[f"{p}.n_dev_pairs"] = len(devs)
    ok_switch = [r for r in sel(rows, case="case1")
                 if (num(r.get("phase2_duration_s")) or 0.0) > 0.0]
    dT = {g: part.config_at(pt)["gains"]["delta_T"] for g, pt in enumerate(pts)}
    n_below = sum(1 for r in ok_switch if (num(r.get("delta_sq_at_switch")) or 0.0)
                  <= dT[int(r["point"])] * (1 + 1e-9))
    vals[f"{p}.delta_below_T_where_lasts"] = f"{n_below}/{len(ok_switch)}"
    # figure: delta at nu_T against k_d1 / nu_T / k_sigma (starts and base), Fig. 5a replay
    plt = _plt()
    fkeys = [k for k in ("gains.k_d1", "gains.nu_T", "gains.k_sigma") if k in dn]
    if fkeys:
        fig, axs = plt.subplots(1, len(fkeys), figsize=(4.3 * len(fkeys), 3.4),
                                squeeze=False)
        jit = np.random.default_rng(0)
        for j, k in enumerate(fkeys):
            kv = dim_values(part, k)
            for start, mk, lab in (("starts", ".", "starts around it"),  # type: ignore[assignment]
                                   ("base", "o", "default start")):
                rs = [r for r in sel(rows, start=start, case="case1_no_phase2")
                      if num(r.get("delta_sq_at_switch")) is not None]
                xs = [kv.index(next(x for x in kv if _eq(x, r.get(k))))
                      + jit.uniform(-0.15, 0.15) for r in rs]
                axs[0, j].scatter(xs, [max(r["delta_sq_at_switch"], 1e-12) for r in rs],
                                  marker=mk, s=14 if mk == "." else 30, alpha=0.6, label=lab)
            axs[0, j].set_xticks(range(len(kv)), [fmt(x) for x in kv])
            axs[0, j].set_xlim(-0.5, len(kv) - 0.5)
            for v in sorted({part.config_at(pt)["gains"]["delta_T"] for pt in pts}):
                axs[0, j].axhline(v, color="k", ls=":", lw=0.8)
            axs[0, j].set_yscale("log")
            axs[0, j].set_xlabel(k)
            if j == 0:
                axs[0, j].set_ylabel("delta^T delta when nu reaches nu_T\n(no phase 2)")
            axs[0, j].legend(fontsize=7)
            axs[0, j].grid(alpha=0.3)
        fig.suptitle("Phase 2 lasts where delta^T delta > delta_T (dotted lines) at nu_T",
                     fontsize=9)
        save_fig(ctx, fig, f"{p}_delta")
    ctx.undrawn[f"{p}_fig5a"] = "no run switched to phase 3 without phase 2"
    if best is not None:
        ta = trace_of(ctx, best["start"], int(best["pose_index"]), int(best["point"]), "case1")
        tb = trace_of(ctx, best["start"], int(best["pose_index"]), int(best["point"]),
                      "case1_no_phase2")
        if ta is not None and tb is not None:
            fig, ax = plt.subplots(figsize=(7, 3.6))
            ax.plot(ta["t"], ta["nu"], color="tab:blue", label="case 1 (with phase 2)")
            ax.plot(tb["t"], tb["nu"], color="m", label="phase 1 -> 3 (no phase 2)")
            for tr, col in ((ta, "tab:blue"), (tb, "m")):
                i3 = np.nonzero(tr["phase"] >= 3)[0]
                i2 = np.nonzero(tr["phase"] >= 2)[0]
                for idx in (i2, i3):
                    if len(idx):
                        ax.axvline(tr["t"][idx[0]], color=col, ls=":", lw=0.8)
            ax.set_xlabel("t (s)")
            ax.set_ylabel("nu")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
            ax.set_title("Fig. 5a replayed on the run with the largest overshoot "
                         "without phase 2", fontsize=9)
            save_fig(ctx, fig, f"{p}_fig5a")
            ctx.undrawn.pop(f"{p}_fig5a")
    return vals, tables


def analyze_near_goal(ctx: Ctx) -> tuple[dict[str, Any], dict[str, str]]:
    """Starts near the goal: success and failure reasons per depth prior and case."""
    part, rows = ctx.part, ctx.rows
    p = part.name
    vals: dict[str, Any] = {}
    body = []
    for g, pt in enumerate(part.points()):
        lab = [fmt(pt[d.key]) for d in part.dims]
        for case in part.cases:
            st = sel(rows, start="starts", point=g, case=case)
            reasons: dict[str, int] = {}
            for r in st:
                if r.get("success") is not True:
                    reasons[r.get("fail_reason") or "?"] = reasons.get(
                        r.get("fail_reason") or "?", 0) + 1
            nu0 = [num(r.get("nu0")) for r in st]
            body.append(lab + [case, len(st), pct(success_rate(st)),  # type: ignore[arg-type, list-item]
                               ", ".join(f"{k} {v}" for k, v in sorted(reasons.items())) or "—",
                               median(ratio(r.get("nu_final"), r.get("nu0")) for r in st)])  # type: ignore[list-item]
            key = "_".join(fmt(pt[d.key]) for d in part.dims) or "all"
            vals[f"{p}.{key}.{case}.success"] = success_rate(st)
            vals[f"{p}.{key}.{case}.n"] = len(st)
            ok = [x for x in nu0 if x is not None]
            if ok:
                vals[f"{p}.nu0_p10"] = float(np.percentile(ok, 10))
                vals[f"{p}.nu0_p90"] = float(np.percentile(ok, 90))
    tables = {f"{p}.starts": md_table([d.key for d in part.dims] + [
        "case", "starts", "success", "failures", "median nu_final / nu0"], body)}
    for k in ("fail.pose", "fail.t_phase3_s", "fail.z_at_phase3", "fail.z0", "fail.z_end",
              "fail.nu_ratio_end"):
        vals[f"{p}.{k}"] = None
    vals.setdefault(f"{p}.nu0_p10", None)
    vals.setdefault(f"{p}.nu0_p90", None)
    fu = followups(part, rows)
    ctx.undrawn[f"{p}_failure"] = "no failing start of case 1"
    if fu:
        start, pose, g = fu[0]
        t1 = trace_of(ctx, start, pose, g, "case1")
        t0 = trace_of(ctx, start, pose, g, "case0")
        if t1 is not None:
            plt = _plt()
            fig, axs = plt.subplots(3, 1, figsize=(7, 6.5), sharex=True)
            axs[0].plot(t1["t"], t1["nu"], color="tab:blue", label="case 1")
            if t0 is not None:
                axs[0].plot(t0["t"], t0["nu"], "k--", label="case 0")
            axs[1].plot(t1["t"], t1["z_norm"], color="tab:blue", label="|z|, case 1")
            axs[2].plot(t1["t"], t1["lambda"], color="tab:blue", label="lambda(nu)")
            axs[2].plot(t1["t"], t1["phase"] / 3.0, color="tab:green", label="phase / 3")
            axs[0].set_ylabel("nu")
            axs[1].set_ylabel("|z|")
            axs[2].set_xlabel("t (s)")
            for a in axs:
                a.grid(alpha=0.3)
                a.legend(fontsize=7)
            axs[0].set_title(f"A failing near-goal start (#{pose}): the switch ignores the "
                             "estimate", fontsize=9)
            save_fig(ctx, fig, f"{p}_failure")
            ctx.undrawn.pop(f"{p}_failure")
            k = np.nonzero(t1["phase"] >= 3)[0]  # type: ignore[assignment]
            vals[f"{p}.fail.pose"] = pose
            vals[f"{p}.fail.t_phase3_s"] = float(t1["t"][k[0]]) if len(k) else None
            vals[f"{p}.fail.z_at_phase3"] = float(t1["z_norm"][k[0]]) if len(k) else None
            vals[f"{p}.fail.z0"] = float(t1["z_norm"][0])
            vals[f"{p}.fail.z_end"] = float(t1["z_norm"][-1])
            vals[f"{p}.fail.nu_ratio_end"] = float(t1["nu"][-1] / t1["nu"][0])
    return vals, tables


def analyze_claims(ctx: Ctx) -> tuple[dict[str, Any], dict[str, str]]:
    """The default scenario's six runs: every per-run metric, as values."""
    part, rows = ctx.part, ctx.rows
    vals: dict[str, Any] = {}
    keys = ("end_reason", "z_settle_s", "nu_match_s", "z_final", "nu_final", "nu0",
            "nu_peak_ratio", "t_phase2_s", "t_phase3_s", "phase2_duration_s",
            "delta_sq_at_switch", "nu_overshoot_after_switch", "nu_dev_after_switch",
            "phase1_planarity", "phase1_turn_deg", "phase1_straightness",
            "phase3_straightness", "sigma2_integral", "sigma2_mean_0_5s", "path_length_m",
            "peak_speed_mps", "nu_at_switch")
    for case in part.cases:
        r = one(sel(rows, start="base", case=case))
        for k in keys:
            vals[f"{part.name}.{case}.{k}"] = r.get(k)
    t0 = trace_of(ctx, "base", 0, 0, "case0")
    if t0 is not None:
        from ..experiments.metrics import closed_form_deviation
        from ..sim.scene import build_scene

        s_star = build_scene(part.base).s_star
        vals[f"{part.name}.case0.closed_form_dev"] = closed_form_deviation(
            t0, s_star, part.base["gains"], s_star.shape[0])
        for case in part.cases:
            tr = trace_of(ctx, "base", 0, 0, case)
            if tr is None or case == "case0":
                continue
            n = min(len(tr["t"]), len(t0["t"]))
            early = tr["t"][:n] <= 10.0
            exc = (tr["nu"][:n] - t0["nu"][:n])[early]
            vals[f"{part.name}.{case}.nu_excess_max"] = (
                float(max(0.0, np.max(exc)) / t0["nu"][0]) if len(exc) else None)
    else:
        vals[f"{part.name}.case0.closed_form_dev"] = None
        for case in part.cases:
            vals[f"{part.name}.{case}.nu_excess_max"] = None
    tables = {f"{part.name}.runs": md_table(
        ["run", "end", "z_settle_s", "nu_match_s", "z_final", "nu_peak_ratio", "t_phase3_s",
         "nu overshoot after switch", "dev. from (12)"],
        [[c, *[one(sel(rows, start="base", case=c)).get(k) for k in
               ("end_reason", "z_settle_s", "nu_match_s", "z_final", "nu_peak_ratio",
                "t_phase3_s", "nu_overshoot_after_switch", "nu_dev_after_switch")]]
         for c in part.cases])}
    return vals, tables


ANALYSES: dict[str, Callable[[Ctx], tuple[dict[str, Any], dict[str, str]]]] = {
    "decomposition": analyze_decomposition, "strategies": analyze_strategies,
    "case2_map": analyze_case2_map, "phase2_map": analyze_phase2_map,
    "near_goal": analyze_near_goal, "claims": analyze_claims,
}


# ----------------------------------------------------------------------------- Sec. IV
REPRODUCED = "reproduced"
CONDITIONAL = "reproduced under these conditions"
PARTLY = "partly reproduced"
NOT = "not reproduced"
UNTESTED = "not tested (part not run)"
#: the runs were made but do not decide the statement (claim 6: neither case matches case 0)
UNJUDGED = "not decided by these runs"


def statements(values: dict[str, Any], names: dict[str, str]) -> list[dict[str, str]]:
    """One line per statement of [P] Sec. IV: ``{"id", "statement", "verdict", "measured"}``.

    ``names`` maps a part kind to the part's name (the prefix of its values); a statement
    whose part did not run is ``UNTESTED``. The verdict rules are written next to each
    statement here, so the page's verdicts come from the data; the comparisons that are a
    claim of ``vsasfm paper`` too (case 1 settles faster, nu matches earlier or later, the
    closed form) are its rules (:mod:`vsasfm.experiments.claims`).
    """
    def v(kind: str, key: str) -> Any:
        n = names.get(kind)
        return None if n is None else values.get(f"{n}.{key}")

    def have(kind: str) -> bool:
        return kind in names

    out: list[dict[str, str]] = []

    def add(sid: str, text: str, verdict: str, measured: str) -> None:
        out.append({"id": sid, "statement": text, "verdict": verdict, "measured": measured})

    c = "claims"
    # S1: about 4 s (a settling within 5 s counts; faster is still the claim)
    z1, z2 = num(v(c, "case1.z_settle_s")), num(v(c, "case2.z_settle_s"))
    add("S1", "case 1: ||z|| converges to zero in about 4 s (Fig. 3)",
        UNTESTED if not have(c) else (REPRODUCED if z1 is not None and z1 <= 5.0 else NOT),
        f"z_settle_s (|z| < 5 % of |z(0)| for good) = {fmt(z1)} s")
    # S2: faster than case 2: on the default start, and where case 2 converges on the map
    m = "case2_map"
    q = num(v(m, "ratio_where_converges"))
    if not have(c):
        verdict2 = UNTESTED
    elif z2 is not None and settles_faster(z1, z2):
        verdict2 = REPRODUCED
    elif z1 is not None and z2 is None and q is not None and q >= 1.0:
        verdict2 = CONDITIONAL
    else:
        verdict2 = NOT
    add("S2", "case 1's ||z|| converges significantly faster than case 2's (Fig. 3)",
        verdict2,
        f"default start: case 2 z_settle_s = {fmt(z2) if z2 is not None else NEVER}; "
        f"on the case-2 map case 2 settles at {v(m, 'n_converged')} of {v(m, 'n_feasible')} "
        f"feasible starts, there case 1 is {fmt(q)}x faster (median; "
        f"{fmt(v(m, 'ratio_min'))}-{fmt(v(m, 'ratio_max'))})")
    zf1, zf2 = num(v(c, "case1.z_final")), num(v(c, "case2.z_final"))
    add("S3", "case 1 keeps a lower steady-state ||z|| than case 2 (Fig. 3)",
        UNTESTED if not have(c) else (REPRODUCED if zf1 is not None and zf2 is not None
                                      and zf1 < zf2 else NOT),
        f"||z|| at the end: case 1 {fmt(zf1)}, case 2 {fmt(zf2)}")
    m1, m2 = num(v(c, "case1.nu_match_s")), num(v(c, "case2.nu_match_s"))
    add("S4", "case 1's nu quickly matches case 0's (about 6 s, Fig. 2)",
        UNTESTED if not have(c) else (REPRODUCED if m1 is not None and m1 <= 10.0 else NOT),
        f"nu_match_s (|nu - nu_case0| < 2 % nu(0) for good) = {fmt(m1)} s")
    add("S5", "case 2's nu matches case 0's much later (about 10 s vs 6 s, Fig. 2)",
        UNTESTED if not have(c) else (REPRODUCED if matches_earlier(m1, m2) else NOT),
        f"nu_match_s case 2 = {fmt(m2) if m2 is not None else NEVER} vs case 1 {fmt(m1)}")
    p1, p2 = num(v(c, "case1.nu_peak_ratio")), num(v(c, "case2.nu_peak_ratio"))
    x1, x2 = num(v(c, "case1.nu_excess_max")), num(v(c, "case2.nu_excess_max"))
    add("S6", "case 2 has a higher initial overshoot of nu than case 1 (Fig. 2)",
        UNTESTED if not have(c) else (REPRODUCED if x1 is not None and x2 is not None
                                      and x2 > x1 else NOT),
        f"largest excess of nu over case 0's in the first 10 s, / nu(0): case 2 {fmt(x2)}, "
        f"case 1 {fmt(x1)}; max nu / nu(0): case 2 {fmt(p2, 4)}, case 1 {fmt(p1, 4)} "
        "(1: nu never rises above nu(0))")
    m3 = num(v(c, "case3.nu_match_s"))
    add("S7", "case 3 reaches case 0's behaviour only at the end of the motion (Fig. 2)",
        UNTESTED if not have(c) else {True: REPRODUCED, False: NOT,
                                      None: UNJUDGED}[reaches_only_at_end(m1, m3)],
        f"nu_match_s case 3 = {fmt(m3) if m3 is not None else NEVER} (case 1: {fmt(m1)})")
    pl, turn = num(v(c, "case1.phase1_planarity")), num(v(c, "case1.phase1_turn_deg"))
    planar, spiral = pl is not None and pl < 0.2, turn is not None and turn >= 360.0
    add("S8", "in phase 1 the camera moves along an almost planar spiral (Fig. 4a)",
        UNTESTED if not have(c) else (REPRODUCED if planar and spiral else
                                      PARTLY if planar or spiral else NOT),
        f"phase-1 path: thickness / extent = {fmt(pl, 2)} (planar below 0.2), turns by "
        f"{fmt(turn, 3)} deg about its centroid (a spiral: 360 or more)")
    s1, s3 = num(v(c, "case1.phase1_straightness")), num(v(c, "case1.phase3_straightness"))
    add("S9", "only in phase 3 do the points move in (almost) straight lines (Fig. 4b)",
        UNTESTED if not have(c) else (REPRODUCED if s1 is not None and s3 is not None
                                      and s3 <= 0.5 * s1 else NOT),
        f"largest distance of a point's image path from its chord / the chord: phase 3 "
        f"{fmt(s3, 2)}, phase 1 {fmt(s1, 2)} (reproduced: phase 3 at most half of phase 1)")
    p = "phase2_map"
    ov0 = num(v(c, "case1_no_phase2.nu_overshoot_after_switch"))
    ovr = num(v(p, "max_overshoot_rel"))
    if not have(p):
        verdict10 = UNTESTED
    elif ov0 is not None and ov0 > 0.05 * (num(v(c, "case1_no_phase2.nu_at_switch")) or 1e9):
        verdict10 = REPRODUCED
    elif ovr is not None and ovr > 0.05:
        verdict10 = CONDITIONAL
    else:
        verdict10 = NOT
    add("S10", "without phase 2, nu overshoots when switching to phase 3 (Fig. 5a)",
        verdict10,
        f"default start: overshoot {fmt(ov0)}; over the phase-2 map "
        f"({v(p, 'n_runs_no_phase2')} runs) the largest is {pct(ovr)} of nu at the switch "
        f"({v(p, 'max_overshoot_where')}); {v(p, 'n_overshoot_5pct')} runs above 5 %")
    dur = num(v(c, "case1.phase2_duration_s"))
    add("S11", "phase 2 makes ||delta|| negligible before phase 3 (Fig. 5b)",
        UNTESTED if not have(p) else (
            CONDITIONAL if (num(v(p, "n_phase2_lasts")) or 0) > 0 and (dur or 0.0) <= 0.0
            else REPRODUCED),
        f"default: phase 2 lasts {fmt(dur)} s (delta^T delta = "
        f"{fmt(v(c, 'case1_no_phase2.delta_sq_at_switch'))} already at nu_T); phase 2 lasts "
        f"at {v(p, 'n_phase2_lasts')} of {v(p, 'n_points')} map points, delta^T delta "
        f"<= delta_T at the switch in {v(p, 'delta_below_T_where_lasts')} runs where it lasts; "
        "departure from (12) without / with phase 2 there: "
        f"{fmt(v(p, 'dev_ratio_where_phase2_lasts'))}x (median)")
    d = "decomposition"
    gain = num(v(d, "active_gain_pct"))
    best = num(v(d, "best.speedup"))
    add("S12", "the active term (the optimization in the null space) makes z converge faster "
        "(Sec. IV, Conclusions (i))",
        UNTESTED if not have(d) else (
            REPRODUCED if gain is not None and gain >= 50.0 else
            CONDITIONAL if best is not None and best >= 1.5 else PARTLY
            if gain is not None and gain > 0 else NOT),
        f"paper gains: norm law alone / case 1 z_settle = {fmt(num(v(d, 'speedup')))} "
        f"({fmt(gain, 2)} %); best over the k_sigma x k_d1 grid without losing success: "
        f"{fmt(best)}x (k_sigma = {fmt(v(d, 'best.k_sigma'))}, k_d1 = {fmt(v(d, 'best.k_d1'))})")
    cf = num(v(c, "case0.closed_form_dev"))
    add("S13", "case 0 ((9) with the true depths) follows the ideal response "
        "e_ddot + k_v e_dot + k_p e = 0 (13) (Sec. III, the reference of Fig. 2)",
        UNTESTED if not have(c) else (
            REPRODUCED if follows_closed_form(cf, CLOSED_FORM_TOL_CAMERA) else NOT),
        f"max_t |e - e_(13)| / |e(0)| = {fmt(cf)} with camera sensing (30 fps, noise, latency; "
        f"reproduced below {CLOSED_FORM_TOL_CAMERA:g})")
    return out
