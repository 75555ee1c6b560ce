"""Figures of [P] Sec. IV from saved results (never re-simulates).

Each function takes traces (dicts of columns, as read from ``trace.csv``) and writes PNG and
PDF files. :func:`paper_figures` draws Fig. 1-5 from a ``vsasfm paper`` output directory.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..control.gains import Gains  # noqa: E402
from ..control.switching import switching_lambda  # noqa: E402
from ..features.points import FloatArray  # noqa: E402

PHASE_COLORS = {1: "tab:blue", 2: "tab:red", 3: "tab:green"}
CASE_STYLE = {
    "case0": dict(color="black", ls="--", label="case 0: (9), true $\\chi$"),
    "case1": dict(color="tab:blue", ls="-", label="case 1: three phases + observer"),
    "case2": dict(color="tab:red", ls="-", label="case 2: (9) + observer"),
    "case3": dict(color="tab:green", ls="-", label="case 3: (9), $\\hat\\chi=\\chi^*$"),
    "case1_no_phase2": dict(color="m", ls="-", label="phase 1 $\\to$ 3 (no phase 2)"),
    "case1_no_active": dict(color="tab:orange", ls="-.", label="case 1, $k_\\sigma=0$"),
}


def _save(fig: Any, out: Path, name: str) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for ext in ("png", "pdf"):
        p = out / f"{name}.{ext}"
        fig.savefig(p, dpi=130, bbox_inches="tight")
        paths.append(p)
    plt.close(fig)
    return paths


def fig1_lambda(gains: Gains, out: Path) -> list[Path]:
    nu = np.linspace(0.0, 2 * gains.nu_bar_T, 400)
    lam = [switching_lambda(v, gains) for v in nu]
    fig, ax = plt.subplots(figsize=(5, 3))
    ax.plot(nu, lam, "b")
    for v in (gains.nu_T, gains.nu_bar_T):
        ax.axvline(v, color="k", ls="--", lw=0.8)
    ax.set_xlabel("$\\nu$")
    ax.set_ylabel("$\\lambda(\\nu)$")
    ax.set_title("Fig. 1: switching function")
    return _save(fig, out, "fig1_lambda")


def fig2_nu(traces: dict[str, dict[str, FloatArray]], out: Path) -> list[Path]:
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for c in ("case1", "case2", "case3", "case0"):
        if c in traces:
            ax.plot(traces[c]["t"], traces[c]["nu"], **CASE_STYLE[c])
    ax.set_xlabel("t [s]")
    ax.set_ylabel("$\\nu = \\|e\\|$")
    ax.set_title("Fig. 2: error norm")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _save(fig, out, "fig2_nu")


def fig3_z(traces: dict[str, dict[str, FloatArray]], out: Path) -> list[Path]:
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for c in ("case1", "case2", "case1_no_active"):
        if c in traces:
            ax.plot(traces[c]["t"], traces[c]["z_norm"], **CASE_STYLE[c])
    ax.set_xlabel("t [s]")
    ax.set_ylabel("$\\|z\\| = \\|\\chi - \\hat\\chi\\|$ [1/m]")
    ax.set_yscale("log")
    ax.set_title("Fig. 3: structure estimation error")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _save(fig, out, "fig3_z")


def _phase_segments(ph: FloatArray) -> list[tuple[int, int, int]]:
    segs = []
    start = 0
    for k in range(1, len(ph) + 1):
        if k == len(ph) or ph[k] != ph[start]:
            segs.append((start, min(k + 1, len(ph)), int(ph[start])))
            start = k
    return segs


def fig4a_trajectory(tr: dict[str, FloatArray], out: Path, n_arrows: int = 25) -> list[Path]:
    fig = plt.figure(figsize=(5.5, 5))
    ax = fig.add_subplot(projection="3d")
    P = np.column_stack([tr["px"], tr["py"], tr["pz"]])
    A = np.column_stack([tr["ax"], tr["ay"], tr["az"]])
    ph = tr["phase"]
    for a, b, p in _phase_segments(ph):
        ax.plot(P[a:b, 0], P[a:b, 1], P[a:b, 2], color=PHASE_COLORS.get(p, "k"),
                label=f"phase {p}")
    idx = np.linspace(0, len(P) - 1, n_arrows).astype(int)
    span = float(np.max(np.ptp(P, axis=0))) or 0.1
    ax.quiver(P[idx, 0], P[idx, 1], P[idx, 2], A[idx, 0], A[idx, 1], A[idx, 2],
              length=0.15 * span, color="gray", lw=0.8)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title("Fig. 4a: camera trajectory (case 1)")
    h, lab = ax.get_legend_handles_labels()
    uniq = dict(zip(lab, h, strict=False))
    ax.legend(uniq.values(), uniq.keys(), fontsize=8)
    return _save(fig, out, "fig4a_trajectory")


def fig4b_features(tr: dict[str, FloatArray], out: Path, intr: dict[str, float],
                   s_star: FloatArray | None = None) -> list[Path]:
    fig, ax = plt.subplots(figsize=(5.5, 4.2))
    n = sum(1 for c in tr if c.startswith("x") and c[1:].isdigit())
    ph = tr["phase"]
    for i in range(n):
        u = intr["u0"] + intr["px"] * tr[f"x{i}"]
        v = intr["v0"] + intr["py"] * tr[f"y{i}"]
        for a, b, p in _phase_segments(ph):
            ax.plot(u[a:b], v[a:b], color=PHASE_COLORS.get(p, "k"), lw=1.2)
        ax.plot(u[0], v[0], "ko", ms=4)
        if s_star is not None:
            ax.plot(intr["u0"] + intr["px"] * s_star[i][0], intr["v0"] + intr["py"] * s_star[i][1],
                    "k*", ms=9)
    ax.set_xlim(0, intr["width"])
    ax.set_ylim(intr["height"], 0)
    ax.set_aspect("equal")
    ax.set_xlabel("u [px]")
    ax.set_ylabel("v [px]")
    ax.set_title("Fig. 4b: features in the image (case 1); o start, * desired")
    return _save(fig, out, "fig4b_features")


def fig5(traces: dict[str, dict[str, FloatArray]], summaries: dict[str, dict[str, Any]],
         out: Path, k_p: float = 0.16, k_v: float = 0.8) -> list[Path]:
    paths = []
    for key, ylabel, name, fn in (
        ("nu", "$\\nu$", "fig5a_nu_switch", lambda x: x),
        ("delta_sq", "$\\|\\delta\\|$", "fig5b_delta", np.sqrt),
    ):
        fig, ax = plt.subplots(figsize=(6, 3.5))
        for c in ("case1", "case1_no_phase2"):
            if c in traces:
                ax.plot(traces[c]["t"], fn(traces[c][key]), **CASE_STYLE[c])
                t3 = summaries.get(c, {}).get("t_phase3_s")
                if key == "nu" and t3 is not None:
                    _plot_nu12(ax, traces[c], t3, CASE_STYLE[c]["color"], k_p, k_v)
        s1 = summaries.get("case1", {})
        for k in ("t_phase2_s", "t_phase3_s"):
            if s1.get(k) is not None:
                ax.axvline(s1[k], color="tab:blue", lw=0.8)
        s2 = summaries.get("case1_no_phase2", {})
        if s2.get("t_phase3_s") is not None:
            ax.axvline(s2["t_phase3_s"], color="m", lw=0.8, ls=":")
        ax.set_xlabel("t [s]")
        ax.set_ylabel(ylabel)
        ax.set_title("Fig. 5" + ("a" if key == "nu" else "b") + ": with / without phase 2")
        ts = [v for v in (s1.get("t_phase2_s"), s2.get("t_phase3_s")) if v is not None]
        if ts:
            ax.set_xlim(max(0.0, min(ts) - 4.0), min(ts) + 10.0)
            if key == "nu":
                sel = traces["case1"]["t"] >= max(0.0, min(ts) - 4.0)
                ax.set_ylim(0, 1.5 * float(np.max(traces["case1"]["nu"][sel])))
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        paths += _save(fig, out, name)
    return paths


def fig5c_departure(traces: dict[str, dict[str, FloatArray]],
                    summaries: dict[str, dict[str, Any]], out: Path, k_p: float,
                    k_v: float) -> list[Path]:
    """``nu(t) - nu_12(t)`` after the switch to (9): the property of Lemma 1.1."""
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for c in ("case1", "case1_no_phase2"):
        t3 = summaries.get(c, {}).get("t_phase3_s")
        sol = None if c not in traces or t3 is None else _nu12_after(traces[c], t3, k_p, k_v)
        if sol is None:
            continue
        k, nu12 = sol
        t = traces[c]["t"]
        ax.plot(t[k:] - t[k], traces[c]["nu"][k:] - nu12, **CASE_STYLE[c])
    ax.axhline(0.0, color="k", lw=0.6, label="(12) followed exactly")
    ax.set_xlabel("time since the switch to (9) [s]")
    ax.set_ylabel("$\\nu - \\nu_{(12)}$")
    ax.set_title("Fig. 5c: departure of $\\nu$ from (12) after the switch")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _save(fig, out, "fig5c_departure")


def _nu12_after(tr: dict[str, FloatArray], t_sw: float, k_p: float,
                k_v: float) -> tuple[int, FloatArray] | None:
    """``(k, nu_12)``: the solution of [P] Eq. (12) from (nu, nu_dot) at the switch sample k."""
    from .metrics import derivative, second_order_response

    t = tr["t"]
    k = int(np.searchsorted(t, t_sw - 1e-9))
    if k >= len(t) - 1:
        return None
    return k, second_order_response(t[k:] - t[k], tr["nu"][k], derivative(t, tr["nu"], k),
                                    k_p, k_v)


def _plot_nu12(ax: Any, tr: dict[str, FloatArray], t_sw: float, color: str, k_p: float,
               k_v: float) -> None:
    """Dotted: the solution of [P] Eq. (12) from (nu, nu_dot) at the switch (Lemma 1.1)."""
    sol = _nu12_after(tr, t_sw, k_p, k_v)
    if sol is None:
        return
    k, nu12 = sol
    ax.plot(tr["t"][k:], nu12, color=color, ls=":", lw=1.2, label="(12) from the switch")


def paper_figures(out_dir: Path, traces: dict[str, dict[str, FloatArray]],
                  summaries: dict[str, dict[str, Any]], config: dict[str, Any],
                  s_star: FloatArray | None = None) -> list[Path]:
    """Fig. 1-5 into ``out_dir/figures`` from the traces of a ``vsasfm paper`` run."""
    fdir = Path(out_dir) / "figures"
    g = config["gains"]
    gains = Gains(**{k: g[k] for k in ("k_p", "k_v", "k_d1", "k_d2", "k_sigma", "nu_T",
                                        "nu_bar_T", "delta_T")})
    paths = fig1_lambda(gains, fdir)
    paths += fig2_nu(traces, fdir)
    paths += fig3_z(traces, fdir)
    if "case1" in traces:
        paths += fig4a_trajectory(traces["case1"], fdir)
        paths += fig4b_features(traces["case1"], fdir, config["sensing"], s_star)
    paths += fig5(traces, summaries, fdir, g["k_p"], g["k_v"])
    paths += fig5c_departure(traces, summaries, fdir, g["k_p"], g["k_v"])
    return paths


def run_figures(run_dir: Path) -> list[Path]:
    """Figures of one saved run (``vsasfm run`` / ``vsasfm plot RUN_DIR``)."""
    from .io import load_run

    run_dir = Path(run_dir)
    tr, summ, cfg = load_run(run_dir)
    fdir = run_dir / "figures"
    name = summ.get("case", "run")
    paths = fig2_nu({name: tr} if name in CASE_STYLE else {"case1": tr}, fdir)
    paths += fig3_z({name: tr} if name in CASE_STYLE else {"case1": tr}, fdir)
    if len(tr["t"]):
        paths += fig4a_trajectory(tr, fdir)
        paths += fig4b_features(tr, fdir, cfg["sensing"])
    return paths
